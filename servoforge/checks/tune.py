"""Check rows of ``servoforge tune``: the quantization-noise model and the stability margins.

The noise objective of the tuning problem is the discrete Lyapunov solution of the sampled
feedback block (:mod:`servoforge.design.mfc_tune`). The PASS row confirms it against a seeded
linear simulation of the same loop driven by uniform rounding errors through the real
controller's measurement Jacobian (not through the tuner's own noise input matrix). The NOTE
rows put the thesis's Table 3.5 frequencies beside the default (Table 3.4) ones and the tuned
set shipped as the preset ``thesis-2link-tuned`` (written by ``servoforge tune`` with its
default options; its ``[meta]`` says so).
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np

from ..design import mfc
from ..design.mfc import tuning as mfc_tune
from ..models.paramset import load_preset
from . import Row, compare, note, register

_TS = 125e-6


@lru_cache(maxsize=1)
def _models() -> tuple[mfc_tune.LoopModels, np.ndarray]:
    # the controller as servoforge tune tunes it and ships it ([gains] pd_rate_copy = 1:
    # the PD's rate reference from the FF-copy observer); the feedback block, hence the
    # noise and the margins, is the same without it (the copy never sees the encoders),
    # and the noise row's simulation uses this controller's own measurement Jacobian
    ps0 = load_preset("thesis-2link")
    ps = ps0.replace(gains=replace(ps0.gains, pd_rate_copy=1.0))
    d = mfc.design_mfc(ps)
    return mfc_tune.LoopModels(d, ps, _TS), mfc_tune.quantization_cov(ps)


def _margins(models: mfc_tune.LoopModels, f4) -> tuple[float, float, float]:
    """Nominal decay rate, worst over the 13 x 13 grid, worst over the 16 per-link vertices."""
    g = mfc_tune.scan_decay(models, f4, mfc_tune.grid_points(0.3, 13))
    v = mfc_tune.scan_decay(models, f4, mfc_tune.link_vertices(0.3))
    nom = mfc_tune.scan_decay(models, f4, [(0.0, 0.0, 0.0, 0.0)])[0]
    return float(nom), float(g.min()), float(v.min())


@register("tune.noise-lyapunov-vs-sim-L", "tune.noise-lyapunov-vs-sim-U")
def _noise_sim() -> list[Row]:
    models, Q = _models()
    d = models.d
    f4 = [d.L.f_gFB, d.U.f_gFB, d.L.f_gOB, d.U.f_gOB]
    r = mfc_tune.noise_check(models, f4, Q)
    rows = []
    for i, link in enumerate("LU"):
        rows.append(
            compare(
                f"tune.noise-lyapunov-vs-sim-{link}",
                "Sec. 3.5 (ours)",
                f"link {link}: torque-noise std from encoder quantization, discrete Lyapunov "
                "equation vs seeded linear simulation (Table 3.4 frequencies)",
                expected=float(r.simulated[i]),
                value=float(r.predicted[i]),
                # 5 %: the simulation's own sampling error is <= 1 % (1 sigma) by its length
                rtol=0.05,
                detail=f"{r.n_ticks} ticks ({r.n_ticks * _TS:.2f} s), sampling error "
                f"{r.sampling_error[i] * 100:.2f} %, uniform errors of one count",
            )
        )
    return rows


@register("tune.noise-table3.5", "tune.stability-table3.5")
def _table35() -> list[Row]:
    models, Q = _models()
    d = models.d
    tg = load_preset("thesis-2link-tuned").gains
    sets = {
        "Table 3.4 (default)": [d.L.f_gFB, d.U.f_gFB, d.L.f_gOB, d.U.f_gOB],
        "Table 3.5": [5.0, 15.0, 100.0, 100.0],
        "tuned (preset thesis-2link-tuned)": [tg.f_gLFB, tg.f_gUFB, tg.f_gLOB, tg.f_gUOB],
    }
    txt_n, txt_s = [], []
    for name, f4 in sets.items():
        s = mfc_tune.noise_std(models, f4, Q)
        txt_n.append(f"{name}: {s[0]:.4g} / {s[1]:.4g} N m")
        nom, g, v = _margins(models, f4)
        txt_s.append(
            f"{name}: decay rate {nom:.2f} 1/s nominal, worst {g:.2f} 1/s on the +-30 % grid, "
            f"{v:.2f} 1/s at the 16 per-link vertices"
        )
    return [
        note(
            "tune.noise-table3.5",
            "Table 3.5",
            "torque-noise std at rest from 17-bit quantization (L / U), Lyapunov",
            value="; ".join(txt_n),
        ),
        note(
            "tune.stability-table3.5",
            "Table 3.5",
            "decay rate -ln(rho)/Ts of the sampled loop (negative: unstable)",
            value="; ".join(txt_s),
        ),
    ]
