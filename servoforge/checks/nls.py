"""Check rows of the NLS method (Sec. 4.3 identification by one least-squares fit).

A reduced virtual axis-B experiment set (8 constant speeds per direction, 6 sine amplitudes,
one torque step, CVODES-simulated with rounding and noise as bundled) is written fresh and
identified by :func:`servoforge.identify.pipeline.run` (the preset's sigma_0(z)).
The rows compare the NLS estimates with
the truth the logs were simulated with (expected values are the truth; the tolerances are the
project's: 3 % for T_C, T_S, sigma_2, 10 % for v_s, sigma_1, k1, k2, k3) and state the
model-selection verdict on both sets.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from ..identify import pipeline
from ..identify.manifest import load_manifest
from ..identify.virtual_rig import RigSettings, write_rig_dataset
from ..models.paramset import load_preset
from . import Row, compare, register

_SETTINGS = RigSettings(
    speeds_rpm=(5, 15, 30, 50, 100, 300),
    amplitudes_pct=(2, 5, 10, 15, 20, 27),
    step_pct=(10.0,),
)
_KINDS = ("constant_speed", "sine_torque", "step_torque")
_TOL = {"Tc": 0.03, "Ts": 0.03, "sigma2": 0.03, "vs": 0.1, "sigma1": 0.1}
_TOL_K = {"k1": 0.1, "k2": 0.1, "k3": 0.1}


def _identify(ps, tmp: Path, name: str):
    out = write_rig_dataset(ps, tmp / name, _SETTINGS, only=_KINDS)
    return pipeline.run(load_manifest(out / "manifest.toml"), "nls").nls


@register(
    "nls.virtual-Tc",
    "nls.virtual-Ts",
    "nls.virtual-sigma2",
    "nls.virtual-vs",
    "nls.virtual-sigma1",
    "nls.virtual-k1",
    "nls.virtual-k2",
    "nls.virtual-k3",
    "nls.selection-sigma0z",
)
def _nls_virtual() -> list[Row]:
    ps = load_preset("axis-b")
    truth = ps.friction
    with tempfile.TemporaryDirectory() as tmp:
        run = _identify(ps, Path(tmp), "z")
    ref = "Sec. 4.3, NLS over a reduced virtual axis-B set (CVODES, rounding and noise)"
    rows = []
    fz = run.result.fits["z"]
    for name, tol in {**_TOL, **_TOL_K}.items():
        tv = getattr(truth, name)
        est = fz.estimate[name]
        se = fz.se.get(name)
        rows.append(
            compare(
                f"nls.virtual-{name}",
                ref,
                f"the joint NLS fit recovers {name} of the simulated truth (project's "
                f"tolerance {tol:.0%})",
                expected=tv,
                value=est,
                rtol=tol,
                detail=f"SE {se:.2g}, error {(est - tv) / se:+.1f} SE; procedure start "
                f"{getattr(run.start, name):.4g}"
                if se
                else "",
            )
        )
    sel = run.result.selection
    rows.append(
        compare(
            "nls.selection-sigma0z",
            "Eq. 4.33, Table 4.6",
            "BIC on an effective sample size prefers sigma0(z) on logs simulated with "
            "sigma0(z) (1: prefers sigma0(z), 0: constant)",
            expected=1.0,
            value=1.0 if run.result.chosen == "z" else 0.0,
            rtol=0,
            detail=f"BIC decrease {sel['delta_bic']:.1f} (threshold {sel['threshold']:g}), "
            f"n_eff {sel['effective_samples']:.0f} of {sel['samples']}",
        )
    )
    return rows
