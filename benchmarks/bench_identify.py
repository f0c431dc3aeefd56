"""Benchmark: the CasADi NLS fit against a scipy baseline fit, both to the end (a script).

    python benchmarks/bench_identify.py                 # fit speed-up, both fits, scaling
    python benchmarks/bench_identify.py --fit-only      # the speed-up of the default fit only
    python benchmarks/bench_identify.py --per-iteration # one residual + Jacobian of each only
    python benchmarks/bench_identify.py --smoke         # tiny logs, capped baseline (CI)

The default fit, before and after compiling its step Functions (issue 16, item 7)
-----------------------------------------------------------------------------------
The NLS fit of the bundled 47-log axis-B manifest (``examples/axis-b-virtual``, default
``[fit]``: both sigma_0 laws, the selection, the weights), from the procedure's start, run
four times in this process: as the fit was (per-sample Functions interpreted by CasADi's SX
virtual machine, every evaluation as before: ``compiled.set_enabled(False)``,
``engine.REUSE_EVALUATIONS = False``), interpreted with the evaluations it now saves, compiled
to C with an empty cache (the compile's CPU, in child processes, counted), and compiled from
the warm cache (every later run). Printed side by side:
CPU (process + children), wall, Gauss-Newton iterations per law, every estimate, and the
largest relative difference of the estimates (target: CPU >= 3x less, estimates within
0.05 %).

Problem (the same for both methods)
-----------------------------------
- Logs: virtual axis B (``servoforge.identify.virtual_rig``, CVODES at rtol 1e-9, rounded to
  counts and with the bundled torque noise), ``sine_torque`` at 5, 10, 15 and 20 % of rated
  torque, **one period** (0.5 s at 1 ms) each: 1996 position residuals. This is a smaller
  set than the bundled one so that the baseline fit finishes (about 5 min of CPU here). It
  determines every free parameter (standard errors below 0.5 %): the 20 % sine passes T_C
  (19.7 % of rated) but not T_S (22.6 %), so z reaches about 2 k3. A log that slides through a
  reversal (25 % over a whole period) is left out: from this start its cost is 1e5 times the
  optimum's, trf then needs ~250 residual sweeps (~20 min of CPU; measured with trf on the
  NLS's own residual as a stand-in), and there the NLS's default 0.25 ms sub-steps differ
  from the tight solution by up to 7 counts (0.08 count at 62.5 us; see the test).
- Free: sigma_1, k1, k2, k3, started at +20 %, -15 %, +15 %, +10 % off the truth; T_C, T_S,
  sigma_2, v_s held at the truth. Lower bounds 0 (k3: 1e-9), as the NLS has them. Both
  methods work on the parameters divided by their start values.
- Residual: simulated minus logged position, from rest at the first sample, with the logged
  torque as input (first-order hold between samples, as the NLS uses for sine logs), weight 1
  per encoder count for every log. Cost = 0.5 sum(r^2) [counts^2] for both, evaluated by both
  models at both estimates.

Methods
-------
- CasADi: ``servoforge.identify.nls.fit_law`` with these weights (2-stage Radau IIA
  sub-steps, exact sensitivities, projected Levenberg-Marquardt). Its wall time includes
  building the CasADi Functions for the logs' lengths (the cache is cleared first).
- Baseline: scipy ``least_squares(method="trf", jac="2-point")`` over ``solve_ivp(method=
  "Radau", rtol=1e-6, atol=1e-9)`` on a numpy twin of the rig right-hand side (Eq. 4.13 with
  LuGre, as :func:`servoforge.models.rig.rig_lugre_function`). Fair speed-ups a competent
  user would take: the analytic state Jacobian of the twin (``jac=``), and integration
  **sample by sample** (one ``solve_ivp`` per sample period, started from the previous end
  state), so that each call sees a smooth, linear input and no step straddles an input kink
  (faster than one call with ``max_step`` = the period and ``t_eval``, and exact in the
  input). Stopping: ``ftol = xtol = 1e-6`` (the CasADi fit stops at a predicted decrease of
  1e-3 counts^2, about 1e-5 of this cost; scipy's default 1e-8 asks for far less than a
  standard error), ``max_nfev = 50``; ``diff_step`` and ``x_scale`` default (on a 5/15/25 %
  set the 2-point Jacobian at the start was within 0.5 % of the exact one, column by column;
  ``x_scale="jac"`` wandered off there, to 1e5 times the optimal cost).

The model check prints the largest difference of the two simulated positions at the truth,
in counts. Times: wall and process CPU time (the machine is shared; ratios in one run
count). The scaling part times the CasADi fit on the same set with 1, 2 and 4 sine periods
(its iteration count varies with the data, so the time per iteration is printed too).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, least_squares

from servoforge.identify.logs import read_log
from servoforge.identify.manifest import FitSpec, load_manifest
from servoforge.identify.nls import (
    LogProblem,
    fit_law,
    get_model,
    log_residual,
    lugre,
    prepare_logs,
)
from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
from servoforge.models.friction import FRICTION_P, friction_vector
from servoforge.models.params import LuGreParams
from servoforge.models.paramset import ParameterSet, load_preset

FREE = ("sigma1", "k1", "k2", "k3")
OFF = {"sigma1": 1.2, "k1": 0.85, "k2": 1.15, "k3": 1.1}
LOWER = {"sigma1": 0.0, "k1": 0.0, "k2": 0.0, "k3": 1e-9}  # as identify.nls bounds them
AMPLITUDES = (5.0, 10.0, 15.0, 20.0)  # % of rated torque
PERIODS = 1.0  # sine periods per log (2 Hz, 1 ms sampling)
RTOL, ATOL = 1e-6, 1e-9  # the baseline's solve_ivp tolerances (the issue's)
_IX = {n: i for i, n in enumerate(FRICTION_P)}


# -- data ---------------------------------------------------------------------------------------
def make_problems(
    tmp: Path,
    periods: float = PERIODS,
    amplitudes: Sequence[float] = AMPLITUDES,
    max_substep: float | None = None,
) -> tuple[ParameterSet, list[LogProblem]]:
    """Simulate the sine logs of virtual axis B and prepare them as NLS position problems.

    ``max_substep`` [s]: the NLS discretization's largest Radau sub-step (default: the
    fit's own default); the baseline does not use it.
    """
    ps = load_preset("axis-b")
    st = RigSettings(amplitudes_pct=tuple(amplitudes), step_pct=(), sine_periods=periods)
    out = tmp / f"p{periods:g}"
    if not (out / "manifest.toml").exists():
        write_rig_dataset(ps, out, st, only=("sine_torque",))
    logs = [read_log(e) for e in load_manifest(out / "manifest.toml").logs]
    probs = prepare_logs(logs, _spec(max_substep))
    for pb in probs:
        if pb.residual != "position" or pb.loop is not None or np.any(pb.data["anchor"][0]):
            raise ValueError(f"{pb.name}: the baseline simulates open-loop logs from rest only")
    return ps, probs


def _spec(max_substep: float | None = None) -> FitSpec:
    spec = FitSpec(sigma0="z", free=FREE)
    return spec if max_substep is None else dataclasses.replace(spec, max_substep=max_substep)


def start_point(truth: LuGreParams) -> LuGreParams:
    """The truth with the free parameters off by ``OFF``."""
    return dataclasses.replace(truth, **{n: getattr(truth, n) * OFF[n] for n in FREE})


def quantum(ps: ParameterSet) -> float:
    """One encoder count [rad]."""
    return 2 * math.pi / ps.rig.counts_per_rev


# -- the baseline: numpy twin of the rig ODE, scipy solve_ivp and least_squares -----------------
def twin(pr: np.ndarray, pf: np.ndarray):
    """``(f, jac)`` of x' = f(x, u): Eq. 4.13 with LuGre, a numpy copy of ``rig_lugre``.

    x = [theta, omega, z]; the input is ``u(s) = ua + du s`` on a sample period (``args``).
    Direction-dependent values are taken for omega >= 0 / < 0 as ``models.friction`` does.
    """
    J, K = float(pr[0]), float(pr[1])
    p = {n: float(pf[i]) for n, i in _IX.items()}
    k1, k2, k3, s1, off = p["k1"], p["k2"], p["k3"], p["sigma1"], p["offset"]
    pos = (p["Tc"], p["Ts"], p["vs"], p["sigma2"])
    neg = (p["Tc_neg"], p["Ts_neg"], p["vs_neg"], p["sigma2_neg"])

    def f(s, x, ua, du):
        th, w, z = x.tolist()  # Python floats: math.* on them is faster than numpy scalars
        tc, ts, vs, s2 = pos if w >= 0 else neg
        s0 = k1 + k2 * math.exp(-((z / k3) ** 2))
        S = tc + (ts - tc) * math.exp(-((w / vs) ** 2))
        dz = w - abs(w) * s0 * z / S
        tfr = s0 * z + s1 * dz + s2 * w + off
        return [w, (ua + du * s - K * th - tfr) / J, dz]

    def jac(s, x, ua, du):
        th, w, z = x.tolist()
        tc, ts, vs, s2 = pos if w >= 0 else neg
        e = math.exp(-((z / k3) ** 2))
        s0 = k1 + k2 * e
        ds0 = -2.0 * k2 * e * z / k3**2
        g = math.exp(-((w / vs) ** 2))
        S = tc + (ts - tc) * g
        dS = -2.0 * (ts - tc) * g * w / vs**2
        sg = 1.0 if w > 0 else (-1.0 if w < 0 else 0.0)
        dzw = 1.0 - sg * s0 * z / S + abs(w) * s0 * z * dS / S**2
        dzz = -abs(w) * (ds0 * z + s0) / S
        tw = s1 * dzw + s2
        tz = ds0 * z + s0 + s1 * dzz
        return np.array([[0.0, 1.0, 0.0], [-K / J, -tw / J, -tz / J], [0.0, dzw, dzz]])

    return f, jac


def rest_deflection_twin(pb: LogProblem, pr: np.ndarray, pf: np.ndarray) -> float:
    """Bristle deflection at the log's start: 0, or where it starts at rest (``T0`` in its
    data, as the NLS starts it) the root of sigma0(z) z = T0 - K_C theta0 - offset, by
    brentq on the twin's own sigma0 (not the NLS's Newton iteration)."""
    if "T0" not in pb.data:
        return 0.0
    p = {n: float(pf[i]) for n, i in _IX.items()}
    k1, k2, k3 = p["k1"], p["k2"], p["k3"]
    net = float(pb.data["T0"]) - float(pr[1]) * float(pb.data["theta0"][0]) - p["offset"]
    if net == 0.0:
        return 0.0

    def g(z: float) -> float:
        return (k1 + k2 * math.exp(-((z / k3) ** 2))) * z - net

    # sigma0(z) z >= k1 z (k2 >= 0) grows through the root: it lies between 0 and net / k1
    lo, hi = sorted((0.0, net / k1))
    return float(brentq(g, lo, hi, xtol=1e-16, rtol=1e-14))


def simulate_twin(pb: LogProblem, pr: np.ndarray, pf: np.ndarray) -> np.ndarray:
    """Position at the residual samples of ``pb`` by solve_ivp Radau, one call per sample."""
    f, jac = twin(pr, pf)
    u, dts = pb.data["u"], pb.data["dt"][0]
    x = np.array([pb.data["theta0"][0], 0.0, rest_deflection_twin(pb, pr, pf)])
    out = np.empty(dts.size)
    for k, h in enumerate(dts):
        du = 0.0 if pb.hold == "zoh" else (u[1, k] - u[0, k]) / h
        sol = solve_ivp(
            f, (0.0, h), x, method="Radau", rtol=RTOL, atol=ATOL, jac=jac, args=(u[0, k], du)
        )
        if not sol.success:
            raise RuntimeError(f"{pb.name}: solve_ivp failed at sample {k + 1}: {sol.message}")
        x = sol.y[:, -1]
        out[k] = x[0]
    return out


class Baseline:
    """Weighted residual (counts) of the free parameters / their start values, by the twin."""

    def __init__(self, probs: list[LogProblem], ps: ParameterSet, start: LuGreParams):
        self.probs, self.q = probs, quantum(ps)
        self.pr = np.array([ps.rig.J_m, ps.rig.K_C], dtype=float)
        self.pf0 = friction_vector(start)
        self.scale = np.array([self.pf0[_IX[n]] for n in FREE])
        self.sweeps = 0  # residual evaluations (each simulates every log)

    def pf(self, y: np.ndarray) -> np.ndarray:
        """Friction vector at scaled free parameters ``y``."""
        pf = self.pf0.copy()
        for i, n in enumerate(FREE):
            pf[_IX[n]] = y[i] * self.scale[i]
        return pf

    def residual(self, y: np.ndarray) -> np.ndarray:
        """(simulated - logged position) / count over every log."""
        self.sweeps += 1
        pf = self.pf(y)
        return np.concatenate(
            [(simulate_twin(pb, self.pr, pf) - pb.data["y"]) / self.q for pb in self.probs]
        )


def casadi_residual(probs: list[LogProblem], ps: ParameterSet, fric: LuGreParams) -> np.ndarray:
    """(simulated - logged position) / count by the NLS fit's own discretization."""
    pv = np.concatenate([[ps.rig.J_m, ps.rig.K_C], friction_vector(fric)])
    return np.concatenate([log_residual(pb, pv, jac=False)[1] for pb in probs]) / quantum(ps)


def _cost(r: np.ndarray) -> float:
    return 0.5 * float(r @ r)


# -- the two fits -------------------------------------------------------------------------------
def fit_casadi(probs: list[LogProblem], ps: ParameterSet, start: LuGreParams):
    """The CasADi NLS fit, cold (its Function cache cleared): (fit, wall s, CPU s)."""
    spec = _spec()  # fit_law reads the sub-steps from the problems
    rigs = {pb.rig.name: pb.rig for pb in probs}
    w = np.full(len(probs), 1.0 / quantum(ps))
    lugre._FUN_CACHE.clear()  # the Functions for these log lengths are part of the fit's time
    t0, c0 = time.perf_counter(), time.process_time()
    fit = fit_law(get_model("lugre"), probs, start, rigs, spec, "z", weights=w)
    return fit, time.perf_counter() - t0, time.process_time() - c0


def fit_baseline(base: Baseline, max_nfev: int = 50):
    """scipy least_squares trf, 2-point differences, on the twin: (result, wall s, CPU s)."""
    y0 = np.ones(len(FREE))
    lo = np.array([LOWER[n] for n in FREE]) / base.scale
    t0, c0 = time.perf_counter(), time.process_time()
    sol = least_squares(
        base.residual,
        y0,
        jac="2-point",
        method="trf",
        bounds=(lo, np.inf),
        ftol=1e-6,
        xtol=1e-6,
        max_nfev=max_nfev,
    )
    return sol, time.perf_counter() - t0, time.process_time() - c0


# -- printing -----------------------------------------------------------------------------------
def _header(probs: list[LogProblem], amplitudes: Sequence[float], periods: float) -> None:
    n = sum(pb.t.size for pb in probs)
    amps = ", ".join(f"{a:g}" for a in amplitudes)
    print(
        f"logs: virtual axis B, sine_torque {amps} % of rated, {periods:g} period(s) at 1 ms "
        f"each ({n} position residuals, weight 1 per count)"
    )
    print(
        "free: sigma1, k1, k2, k3 from +20/-15/+15/+10 % off the truth; Tc, Ts, sigma2, vs at "
        "the truth; cost = 0.5 sum(((theta_model - theta_log) / count)^2)"
    )


def model_check(probs: list[LogProblem], ps: ParameterSet, fric: LuGreParams) -> float:
    """Largest |theta_CasADi - theta_scipy| over the logs at ``fric`` [counts]; prints it."""
    pr = np.array([ps.rig.J_m, ps.rig.K_C], dtype=float)
    pf = friction_vector(fric)
    pv = np.concatenate([pr, pf])
    q = quantum(ps)
    worst, sq, n = 0.0, 0.0, 0
    for pb in probs:
        d = (log_residual(pb, pv, jac=False)[0] - simulate_twin(pb, pr, pf)) / q
        worst = max(worst, float(np.max(np.abs(d))))
        sq += float(d @ d)
        n += d.size
    print(
        f"model check at the truth: CasADi Radau IIA ({probs[0].substeps} sub-steps/sample) vs "
        f"solve_ivp Radau rtol {RTOL:g}: max |d theta| {worst:.4f} counts, "
        f"RMS {math.sqrt(sq / n):.4f} counts"
    )
    return worst


def _errors_table(truth: LuGreParams, est: dict[str, dict[str, float]], se) -> None:
    cols = list(est)
    print(f"  {'':8s}{'truth':>10s}" + "".join(f"{c:>13s}" for c in cols) + f"{'CasADi SE':>11s}")
    for n in FREE:
        tv = getattr(truth, n)
        cells = "".join(f"{100 * (est[c][n] / tv - 1):+12.3f}%" for c in cols)
        s = se.get(n)
        s_txt = f"{100 * s / tv:10.3f}%" if s is not None else "       n/a"
        print(f"  {n:8s}{tv:10.4g}{cells}{s_txt}")


def _jacobian_time(probs: list[LogProblem], ps: ParameterSet, fric: LuGreParams) -> float:
    """CPU time of one residual + exact Jacobian over every log (warm, best of 3) [s]."""
    pv = np.concatenate([[ps.rig.J_m, ps.rig.K_C], friction_vector(fric)])
    for pb in probs:
        log_residual(pb, pv, jac=True)  # built by the fit already; this only warms up
    best = math.inf
    for _ in range(3):
        c0 = time.process_time()
        for pb in probs:
            log_residual(pb, pv, jac=True)
        best = min(best, time.process_time() - c0)
    return best


def scaling(tmp: Path, amplitudes: Sequence[float], periods: float, factors=(1, 2, 4)) -> None:
    """The CasADi fit on the same set with 1x, 2x, 4x the sine periods.

    Per fit: cold wall and CPU time, iterations, CPU per iteration (includes building the
    Functions and the rejected Levenberg-Marquardt trials, so it varies with the data), and
    the warm CPU time of one residual + Jacobian, the cost of an iteration proper.
    """
    base = None
    for k in factors:
        psk, pk = make_problems(tmp, periods * k, amplitudes)
        start = start_point(psk.friction)
        fit, wall, cpu = fit_casadi(pk, psk, start)
        t_j = _jacobian_time(pk, psk, start)
        n = sum(pb.t.size for pb in pk)
        per_it = cpu / max(fit.iterations, 1)
        base = base or (cpu, per_it, t_j, n)
        print(
            f"CasADi fit at {k}x log length ({n} samples, {n / base[3]:.2f}x): wall {wall:.2f} s, "
            f"CPU {cpu:.2f} s ({cpu / base[0]:.2f}x), {fit.iterations} iterations, "
            f"{per_it:.3f} s CPU per iteration ({per_it / base[1]:.2f}x); one residual + "
            f"Jacobian {t_j:.3f} s CPU ({t_j / base[2]:.2f}x)"
        )


def per_iteration(probs: list[LogProblem], ps: ParameterSet, start: LuGreParams) -> None:
    """One residual + Jacobian of each method (the cost of one iteration), warm."""
    pv = np.concatenate([[ps.rig.J_m, ps.rig.K_C], friction_vector(start)])
    for pb in probs:
        log_residual(pb, pv, jac=True)  # build the Functions
    c0 = time.process_time()
    for pb in probs:
        log_residual(pb, pv, jac=True)
    t_ca = time.process_time() - c0
    base = Baseline(probs, ps, start)
    c0 = time.process_time()
    y0 = np.ones(len(FREE))
    r0 = base.residual(y0)
    for i in range(len(FREE)):  # 2-point differences: 1 + n_free residuals
        y = y0.copy()
        y[i] += 1e-6
        base.residual(y)
    t_b = time.process_time() - c0
    print(
        f"one residual + Jacobian ({r0.size} samples): CasADi {t_ca:.3f} s CPU, scipy 2-point "
        f"over solve_ivp Radau {t_b:.2f} s CPU: {t_b / t_ca:.0f}x"
    )


def run(
    tmp: Path,
    amplitudes: Sequence[float] = AMPLITUDES,
    periods: float = PERIODS,
    max_nfev: int = 50,
    factors: Sequence[int] = (1, 2, 4),
) -> dict[str, float]:
    """Both fits, the comparison and the scaling; returns the main numbers."""
    ps, probs = make_problems(tmp, periods, amplitudes)
    truth = ps.friction
    start = start_point(truth)
    _header(probs, amplitudes, periods)
    fit, wall_ca, cpu_ca = fit_casadi(probs, ps, start)  # first: nothing cached yet
    worst = model_check(probs, ps, truth)
    base = Baseline(probs, ps, start)
    sol, wall_b, cpu_b = fit_baseline(base, max_nfev)
    sweeps = base.sweeps
    est = {
        "CasADi": {n: fit.estimate[n] for n in FREE},
        "scipy": {n: float(sol.x[i] * base.scale[i]) for i, n in enumerate(FREE)},
    }
    # the same cost, 0.5 sum(r^2) in counts, of each estimate under each model
    cost = {
        ("CasADi", "CasADi"): _cost(
            casadi_residual(probs, ps, dataclasses.replace(truth, **est["CasADi"]))
        ),
        ("CasADi", "scipy"): _cost(
            casadi_residual(probs, ps, dataclasses.replace(truth, **est["scipy"]))
        ),
        ("scipy", "CasADi"): _cost(base.residual(_scaled(est["CasADi"], base))),
        ("scipy", "scipy"): _cost(sol.fun),
    }
    print(
        f"CasADi NLS ({probs[0].substeps} Radau IIA sub-steps/sample, exact sensitivities, "
        f"projected LM): wall {wall_ca:.2f} s, CPU {cpu_ca:.2f} s, {fit.iterations} iterations "
        f"(Jacobians), cost {cost['CasADi', 'CasADi']:.4f}; {fit.message}"
    )
    print(
        f"scipy least_squares trf 2-point over solve_ivp Radau (rtol {RTOL:g}, atol {ATOL:g}): "
        f"wall {wall_b:.1f} s, CPU {cpu_b:.1f} s, {sol.nfev} iterations (nfev), {sol.njev} "
        f"Jacobians, {sweeps} residual sweeps, cost {cost['scipy', 'scipy']:.4f}; "
        f"status {sol.status}: {sol.message}"
    )
    print(
        "cost of each estimate under each model: CasADi model: CasADi est "
        f"{cost['CasADi', 'CasADi']:.4f}, scipy est {cost['CasADi', 'scipy']:.4f}; scipy "
        f"model: CasADi est {cost['scipy', 'CasADi']:.4f}, scipy est {cost['scipy', 'scipy']:.4f}"
    )
    print("parameter errors vs truth:")
    _errors_table(truth, est, fit.se)
    err = {k: max(abs(v[n] / getattr(truth, n) - 1) for n in FREE) for k, v in est.items()}
    print(
        f"speed-up scipy/CasADi: wall {wall_b / wall_ca:.0f}x, CPU {cpu_b / cpu_ca:.0f}x "
        f"(target >= 20x); largest |error| CasADi {100 * err['CasADi']:.2f} %, scipy "
        f"{100 * err['scipy']:.2f} %"
    )
    scaling(tmp, amplitudes, periods, factors)
    return {
        "model_check_counts": worst,
        "cpu_casadi": cpu_ca,
        "cpu_scipy": cpu_b,
        "cost_casadi": cost["scipy", "CasADi"],
        "cost_scipy": cost["scipy", "scipy"],
    }


def _scaled(est: dict[str, float], base: Baseline) -> np.ndarray:
    return np.array([est[n] for n in FREE]) / base.scale


def _cpu() -> float:
    """Process CPU time plus that of finished child processes (the C compiler)."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def fit_speedup(manifest: Path | None = None) -> dict[str, float]:
    """The default NLS fit interpreted, compiled (cold cache) and compiled (warm), side by side."""
    import os

    from servoforge.identify.nls import compiled, engine
    from servoforge.identify.nls.engine import fit_nls
    from servoforge.identify.nls.report import nls_start
    from servoforge.identify.report import run_procedure

    manifest = manifest or Path(__file__).resolve().parents[1] / "examples/axis-b-virtual"
    man = load_manifest(manifest / "manifest.toml" if manifest.is_dir() else manifest)
    proc = run_procedure(man)
    start = nls_start(proc, man)
    saved = os.environ.get("SERVOFORGE_CACHE")
    rows = {}
    with tempfile.TemporaryDirectory() as cache:
        os.environ["SERVOFORGE_CACHE"] = cache  # an empty cache: the compile is timed
        try:
            modes = (
                ("before", False, False),
                ("interpreted", False, True),
                ("compiled", True, True),
                ("cached", True, True),
            )
            for label, on, reuse in modes:
                compiled.set_enabled(on)
                engine.REUSE_EVALUATIONS = reuse
                lugre._FUN_CACHE.clear()  # the Functions are part of each fit's time
                compiled._LOADED.clear()
                c0, w0 = _cpu(), time.perf_counter()
                res = fit_nls(man, proc.logs, start)
                rows[label] = (_cpu() - c0, time.perf_counter() - w0, res)
        finally:
            compiled.set_enabled(True)
            engine.REUSE_EVALUATIONS = True
            if saved is None:
                os.environ.pop("SERVOFORGE_CACHE", None)
            else:
                os.environ["SERVOFORGE_CACHE"] = saved
    ref = rows["before"][2]
    print(
        f"default NLS fit of {man.name} ({len(ref.problems)} logs, "
        f"{sum(pb.t.size for pb in ref.problems)} residuals; sigma0 laws "
        f"{', '.join(ref.fits)}; chosen {ref.chosen}):"
    )
    head = f"  {'':<34}" + "".join(f"{k:>16}" for k in rows)
    print(head)
    print(
        f"  {'CPU [s] (process + compiler)':<34}" + "".join(f"{v[0]:>16.2f}" for v in rows.values())
    )
    print(f"  {'wall [s]':<34}" + "".join(f"{v[1]:>16.2f}" for v in rows.values()))
    for law in ref.fits:
        print(
            f"  {'iterations, sigma0 ' + law:<34}"
            + "".join(f"{v[2].fits[law].iterations:>16d}" for v in rows.values())
        )
    worst = 0.0
    for law, f in ref.fits.items():
        for n in f.names:
            vals = [v[2].fits[law].estimate[n] for v in rows.values()]
            d = max(abs(x / vals[0] - 1) if vals[0] else abs(x) for x in vals)
            worst = max(worst, d)
            print(f"  {law + ' ' + n:<34}" + "".join(f"{x:>16.10g}" for x in vals))
    ratio = {k: rows["before"][0] / v[0] for k, v in rows.items()}
    print(
        f"  CPU ratio before/now: {ratio['interpreted']:.2f}x interpreted (fewer evaluations "
        f"only), {ratio['compiled']:.2f}x compiled with the compile counted, "
        f"{ratio['cached']:.2f}x from the cache (target >= 3x); largest relative difference "
        f"of the estimates {worst:.2e} (target <= 5e-4)"
    )
    return {"ratio_cold": ratio["compiled"], "ratio_cached": ratio["cached"], "worst": worst}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-iteration", action="store_true", help="one residual + Jacobian only")
    ap.add_argument("--smoke", action="store_true", help="tiny logs, baseline capped (CI)")
    ap.add_argument("--fit-only", action="store_true", help="the default fit's speed-up only")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if args.fit_only:
            fit_speedup()
        elif args.per_iteration:
            ps, probs = make_problems(Path(tmp))
            per_iteration(probs, ps, start_point(ps.friction))
        elif args.smoke:
            run(Path(tmp), amplitudes=(5.0, 25.0), periods=0.1, max_nfev=2, factors=(1, 2))
        else:
            fit_speedup()
            run(Path(tmp))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
