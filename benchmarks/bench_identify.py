"""Benchmark: the CasADi NLS fit against scipy least_squares over solve_ivp (a script).

    python benchmarks/bench_identify.py [--per-iteration | --scaling]

Same logs (virtual axis B: sine torque at 2, 5, 10, 15 % and a 10 % step, CVODES-simulated,
rounded and noisy as bundled), same start point (the truth with sigma_1, k1, k2, k3 off by
+20 %, -15 %, +15 %, +10 %), same free parameters (sigma_1, k1, k2, k3; T_C, T_S, sigma_2,
v_s held at the truth, which these stiction logs hardly determine), same weights (1 per
count). Baseline: scipy ``least_squares`` ('trf', 2-point finite differences) over
``solve_ivp`` ('Radau', rtol 1e-6, atol 1e-9, max_step = the sample period because the input
is piecewise linear), with the LuGre right-hand side as a numpy twin. Prints wall time, final
cost and parameter errors of both, the ratio, and the CasADi fit's time at 1x, 2x and 4x the
log length (more sine periods). ``--per-iteration`` times one residual and Jacobian of
each method on two logs only (the full baseline fit takes tens of minutes on 2 cores).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from servoforge.identify.logs import read_log
from servoforge.identify.manifest import FitSpec, load_manifest
from servoforge.identify.nls import fit_lugre, prepare_logs
from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
from servoforge.models.paramset import load_preset

FREE = ("sigma1", "k1", "k2", "k3")
OFF = {"sigma1": 1.2, "k1": 0.85, "k2": 1.15, "k3": 1.1}


def _data(periods: float, tmp: Path):
    ps = load_preset("axis-b")
    st = RigSettings(amplitudes_pct=(2, 5, 10, 15), step_pct=(10.0,), sine_periods=periods)
    out = write_rig_dataset(ps, tmp / f"p{periods:g}", st, only=("sine_torque", "step_torque"))
    man = load_manifest(out / "manifest.toml")
    return ps, [read_log(e) for e in man.logs]


def _rhs_numpy(fr, J, K):
    def f(t, x, tt, tq, p):
        s1, k1, k2, k3 = p
        th, w, z = x
        u = np.interp(t, tt, tq)
        s0 = k1 + k2 * math.exp(-((z / k3) ** 2))
        S = fr.Tc + (fr.Ts - fr.Tc) * math.exp(-((w / fr.vs) ** 2))
        dz = w - abs(w) * s0 * z / S
        tfr = s0 * z + s1 * dz + fr.sigma2 * w
        return [w, (u - K * th - tfr) / J, dz]

    return f


def _baseline(ps, logs, p0):
    fr, J, K = ps.friction, ps.rig.J_m, ps.rig.K_C
    f = _rhs_numpy(fr, J, K)
    q = 2 * math.pi / ps.rig.counts_per_rev

    def resid(p):
        out = []
        for lg in logs:
            t, tq, th = lg.t, lg["torque"], lg["position"]
            sol = solve_ivp(
                f,
                (t[0], t[-1]),
                [0.0, 0.0, 0.0],
                method="Radau",
                t_eval=t,
                rtol=1e-6,
                atol=1e-9,
                max_step=float(np.median(np.diff(t))),
                args=(t, tq, p),
            )
            out.append((sol.y[0][1:] - (th[1:] - th[0])) / q)
        return np.concatenate(out)

    t0 = time.perf_counter()
    sol = least_squares(resid, p0, method="trf", jac="2-point", x_scale=np.abs(p0))
    return sol.x, 0.5 * float(sol.fun @ sol.fun), time.perf_counter() - t0


def _casadi(ps, logs, start):
    spec = FitSpec(sigma0="z", free=FREE)
    probs = prepare_logs(logs, spec)
    rigs = {pb.rig.name: pb.rig for pb in probs}
    q = 2 * math.pi / ps.rig.counts_per_rev
    w = np.full(len(probs), 1.0 / q)
    t0 = time.perf_counter()
    fit = fit_lugre(probs, start, rigs, spec, "z", weights=w)
    return fit, time.perf_counter() - t0


def _per_iteration(ps, logs, start):
    """One residual + Jacobian of each method on the same logs (the cost of an iteration)."""
    from servoforge.identify.nls import _Builder, _internal_value, _pars

    spec = FitSpec(sigma0="z", free=FREE)
    probs = prepare_logs(logs, spec)
    from servoforge.identify.nls import _friction_values

    values = _friction_values(start)
    for pb in probs:
        values[f"K_C@{pb.rig.name}"] = pb.rig.K_C
        values[f"J_m@{pb.rig.name}"] = pb.rig.J_m
        values[f"offset@{pb.rig.name}"] = 0.0
    pars = _pars(list(FREE), spec)
    b = _Builder(probs, pars, values, "z", spec)
    y = np.array([_internal_value(p.name, values) for p in pars]) / b.scale
    w = np.ones(len(probs))
    b.evaluate(y, w)  # build the Functions once
    t0 = time.perf_counter()
    b.evaluate(y, w)
    t_ca = time.perf_counter() - t0
    fr, J, K = ps.friction, ps.rig.J_m, ps.rig.K_C
    f = _rhs_numpy(fr, J, K)
    p0 = np.array([getattr(start, n) for n in FREE])
    t0 = time.perf_counter()
    for k in range(len(FREE) + 1):  # 2-point differences: 1 + n_free residuals
        p = p0.copy()
        if k:
            p[k - 1] *= 1 + 1e-6
        for lg in logs:
            t, tq = lg.t, lg["torque"]
            solve_ivp(
                f,
                (t[0], t[-1]),
                [0.0, 0.0, 0.0],
                method="Radau",
                t_eval=t,
                rtol=1e-6,
                atol=1e-9,
                max_step=float(np.median(np.diff(t))),
                args=(t, tq, p),
            )
    t_b = time.perf_counter() - t0
    print(
        f"one residual + Jacobian ({sum(lg.t.size for lg in logs)} samples): CasADi "
        f"{t_ca:.3f} s, scipy 2-point over solve_ivp Radau {t_b:.2f} s: {t_b / t_ca:.0f}x"
    )


def main() -> int:
    import sys

    if "--scaling" in sys.argv:
        with tempfile.TemporaryDirectory() as tmp:
            base = None
            for k in (1, 2, 4):
                psk, lk = _data(3.0 * k, Path(tmp))
                truth = psk.friction
                st = dataclasses.replace(truth, **{n: getattr(truth, n) * OFF[n] for n in FREE})
                fit, tk = _casadi(psk, lk, st)
                base = base or tk
                n = sum(lg.t.size for lg in lk)
                print(
                    f"CasADi fit at {k}x log length ({n} samples): {tk:.2f} s ({tk / base:.2f}x), "
                    f"{fit.iterations} iterations, {tk / fit.iterations:.3f} s per iteration"
                )
        return 0
    if "--per-iteration" in sys.argv:
        with tempfile.TemporaryDirectory() as tmp:
            ps, logs = _data(3.0, Path(tmp))
            truth = ps.friction
            start = dataclasses.replace(truth, **{n: getattr(truth, n) * OFF[n] for n in FREE})
            _per_iteration(ps, logs[:2], start)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        ps, logs = _data(3.0, Path(tmp))
        truth = ps.friction
        start = dataclasses.replace(truth, **{n: getattr(truth, n) * OFF[n] for n in FREE})
        p0 = np.array([getattr(start, n) for n in FREE])
        fit, t_ca = _casadi(ps, logs, start)
        print(
            f"CasADi NLS (Radau IIA + IFT sensitivities, LM): {t_ca:.2f} s, cost {fit.ssr / 2:.6g}"
        )
        print(
            "  errors: "
            + ", ".join(
                f"{n} {100 * (fit.estimate[n] / getattr(truth, n) - 1):+.2f} %" for n in FREE
            )
        )
        xb, cb, t_b = _baseline(ps, logs, p0)
        print(f"scipy least_squares trf 2-point over solve_ivp Radau: {t_b:.2f} s, cost {cb:.6g}")
        print(
            "  errors: "
            + ", ".join(
                f"{n} {100 * (xb[i] / getattr(truth, n) - 1):+.2f} %" for i, n in enumerate(FREE)
            )
        )
        print(f"speed-up: {t_b / t_ca:.1f}x (target >= 20x)")
        base = None
        for k in (1, 2, 4):
            psk, lk = _data(3.0 * k, Path(tmp))
            _, tk = _casadi(psk, lk, start)
            base = base or tk
            n = sum(lg.t.size for lg in lk)
            print(f"CasADi fit at {k}x log length ({n} samples): {tk:.2f} s ({tk / base:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
