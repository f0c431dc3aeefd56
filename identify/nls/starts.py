"""Where the NLS start values come from when the procedure gives none: the data (IDIM).

The procedure's estimates start the fit where it has them; ``[fit] start`` and ``[fit] fixed``
override them. What is still missing (closed-loop-only data: no constant-speed map, no step
logs) is taken from the inverse dynamic model fitted to the same logs
(:func:`servoforge.identify.idim.start_values`: IDIM-IV where every log holds the reference,
else IDIM-LS), so no hand start is needed. The LuGre bristle values come with it: sigma_0 from
the encoder resolution and the rig's stiffness, sigma_1 the bristle's critical damping
2 sqrt(sigma_0 J_m). Every start value's origin is recorded (``record["sources"]``) and shown
in the report and summary.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...models.errors import InputError

__all__ = ["fill_from_data", "SOURCE_PROCEDURE", "SOURCE_START", "SOURCE_FIXED"]

SOURCE_PROCEDURE = "procedure"
SOURCE_START = "[fit] start"
SOURCE_FIXED = "[fit] fixed"


def _source(name: str, sv: dict) -> str:
    method = sv["method"]
    if name == "sigma0":
        return f"{method} T_S over 20 position quanta (at least 100 K_C)"
    if name == "sigma1":
        return "critical damping 2 sqrt(sigma0 J_m) of the bristle"
    if name in ("Ts", "vs") and not sv["vs_determined"]:
        return f"{method} (no Stribeck drop in the data: T_S = T_C, v_s = lowest speed used)"
    return f"{method} inverse model"


def fill_from_data(
    proc: Any,
    manifest: Any,
    model: str,
    vals: dict[str, float],
    need: tuple[str, ...],
    record: dict | None,
) -> None:
    """Fill the names of ``need`` missing from ``vals`` with the IDIM's start values.

    ``record`` (if given) receives ``"idim"``: the :func:`~servoforge.identify.idim.
    start_values` dict, and ``"sources"`` entries for the names filled. Nothing is filled
    (and the caller's own refusal stands) when the logs hold no position and torque.
    """
    missing = [n for n in need if n not in vals]
    if not missing:
        return
    from ..idim import start_values

    logs = [lg for lg in proc.logs if lg.entry.role == "fit"]
    try:
        sv = start_values(logs, model=model)
    except (InputError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        # no usable log, or a numerical failure of the inverse model: no start from the
        # data, and the caller's refusal (which names [fit] start) stands
        if record is not None:
            record["idim_error"] = f"{type(exc).__name__}: {exc}"
        return
    for n in missing:
        if n in sv and (n != "sigma1" or sv[n] > 0):
            vals[n] = float(sv[n])
            if record is not None:
                record.setdefault("sources", {})[n] = _source(n, sv)
    if record is not None:
        record["idim"] = sv
        spec = manifest.fit
        rig_start = {}
        for rig, j in sv["J_m"].items():
            if rig in spec.inertia:  # a start only: a held J_m stays the manifest's
                rig_start[f"J_m@{rig}"] = float(j)
        for rig, off in sv["offset_by_rig"].items():
            if rig in spec.offset and "offset" not in spec.start and "offset" not in spec.fixed:
                rig_start[f"offset@{rig}"] = float(off)
        record["rig_start"] = rig_start
        for k in rig_start:
            record.setdefault("sources", {})[k] = f"{sv['method']} inverse model"
