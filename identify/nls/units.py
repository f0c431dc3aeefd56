"""Linear axes in the NLS fit: unit labels and the unit system of the result.

A rig with ``units = "linear"`` (manifest) is the same Eq. 4.13 in m, N, kg: the fit runs
unchanged and only the labels change (residuals in N and m, parameters in N, N s/m, m/s, kg;
:data:`servoforge.models.paramset.LINEAR_UNITS`); the parameter file written says
``[meta] units = "linear"`` so that no rotary reader takes it (the manifest refuses mixed
rigs, so a fit is all linear or all rotary).
"""

from __future__ import annotations

from ...models.paramset import LINEAR_UNITS

__all__ = ["unit_system", "apply_unit_labels"]


def unit_system(probs) -> str:
    """``"linear"`` if the fitted logs are on linear rigs, else ``"rotary"``."""
    return "linear" if any(pb.rig.units == "linear" for pb in probs) else "rotary"


def apply_unit_labels(probs) -> None:
    """Relabel the residual units of problems on linear rigs (N m -> N, rad -> m)."""
    for pb in probs:
        if pb.rig.units == "linear":
            pb.unit = LINEAR_UNITS.get(pb.unit, pb.unit)
