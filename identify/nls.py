"""LuGre friction by nonlinear least squares: one CasADi fit over every log of a manifest.

The model is the Eq. 4.13 rig with LuGre friction (Eqs. 4.4-4.6, sigma_0 constant or
sigma_0(z) of Eq. 4.33) exactly as :mod:`servoforge.models.rig` builds it; the discretization
is :mod:`servoforge.identify.nls_steps` (2-stage Radau IIA sub-steps, L-stable, exact
derivatives by CasADi). Every log with ``role = "fit"`` enters one weighted least-squares
problem, each on its own rig configuration.

Residuals, and why they cannot drift
------------------------------------
- Logs on a rig with a fixed load (``K_C > 0``: sine_torque, step_torque,
  position_square_accel, closed_loop_run) give a **position residual** (output error): the rig
  is simulated from the log's first sample at rest (theta measured, omega = 0, z = 0) with the
  logged torque as input, and the simulated position is compared with the logged one. The gear
  spring K_C holds the motor near T/K_C, so the simulation cannot wander off even under a
  position loop; with ``[fit] horizon = H`` the simulation is restarted every H seconds from
  the measured position and its central-difference velocity while the bristle state is carried
  on (multiple shooting anchored on the measured position, for logs that do not start at rest
  or are too long to trust one simulation).
- Logs on a free rig (``K_C = 0``: the constant-speed runs on the link without its load,
  closed-loop runs of a free axis) give a **torque residual** along the measured motion: the
  velocity and acceleration are central differences of the logged position, the bristle
  state is integrated along that velocity by the same Radau step, and the residual is
  J_m a + K_C theta + T_fr(z, v) - T_logged. Nothing integrates position, so nothing can drift;
  an output-error simulation of a free link is not usable: below v_s the Stribeck slope makes
  the open-loop axis unstable (about 600 1/s for axis B) and the logged loop is not part of
  the model. The bristle state is first integrated for ``preroll`` seconds (0.25 s) along
  the log's first velocity, so that it starts near its steady state (from z = 0 a 5 rpm run
  of axis B needs ~20 ms, 10x the torque noise at its start), and the first ``burn_in``
  seconds are dropped while z forgets what is left of its start.
- A sine_torque log is driven by the least-squares sine (and offset) at its frequency
  through the logged torque (``[fit] sine_input = "fitted"``), not by the logged samples,
  whose noise would be an input error integrated by the sliding rig; the RMS of what the sine
  leaves of the logged torque is reported per log.

- Closed-loop logs (closed_loop_run, position_square_accel) on a rig whose manifest declares
  its loop (``[rig.NAME.loop]``, a PD loop on the logged ``position_ref``) give a **position
  residual through the loop** (prediction error): the rig is simulated whole from rest under
  T = K_P (theta_ref - theta) + K_D (dtheta_ref/dt - omega); the loop holds the simulation on
  the reference, so it cannot drift, and no differentiated position enters a regressor (the
  torque residual's acceleration noise biases J low: errors in variables).

Weights: the residual of log i is divided by s_i, its own noise level. Rule: s_i is the RMS of
the log's residual (floored at the larger of the quantum / sqrt(12) of the residual's signal
and 1e-4 of that signal's RMS over the log, so that a log fitted to round-off cannot outweigh
the others). s_i is set at the start point, reset after a first (loose) solve and the problem
solved again; then s_i is reset at each solution and the problem re-solved until no weight
changes by more than 25 % (at most 4 times: iteratively reweighted least squares).
Stopping after the first reset kept a sliding sine, tens of counts off at
the procedure's start, at a weight ~1000x below its fitted residual's (4,096-count set: k1
-19 %, sigma_1 -32 %; iterated: +0.2 %, -0.6 %). The same weights are used by both sigma_0
laws, so their costs compare. Last, from the converged residuals, the weight of each
output-error (position) residual also counts its correlation, s_i -> s_i sqrt(tau_i) with
tau_i its integrated autocorrelation time in samples, and the problem is solved once more.
A sliding sine's output error is a filtered random walk of what drives the rig unlogged
(process noise): correlated over ~100-190 samples, its 1,500 samples carry ~10 independent
ones, and counted as white they outweighed the constant-speed runs on T_C, T_S, sigma_2,
v_s (coverage study: NLS mean |error| of T_S 0.12-0.15 % against the procedure's 0.025 %).
Applied from the first pass instead, this weighting locked a log still systematically
misfitted (long-correlated) at a weight too small to correct it (T_S = 2 T_C set: k1 +23 %,
sigma_1 -89 %). An AR(p) whitening (GLS) was tried and rejected: errors of 3-7 SE (slip
onsets are heavy-tailed timing errors, not Gaussian AR noise).

Solver: projected Levenberg-Marquardt (damped Gauss-Newton, :func:`gauss_newton`) on the exact
CasADi Jacobian of the weighted residual with respect to scaled variables (each parameter
divided by its start magnitude, so the solver sees O(1) variables); converged when the
Gauss-Newton predicted cost decrease is below 1e-3
(a step of ~0.05 standard errors). T_S >= T_C is the bound
T_S - T_C >= 0 on an internal variable; k3 > 0, positivity and user bounds are boxes.

Uncertainty: the residuals of quantized, filtered logs are correlated (an input-noise
residual in position is a filtered random walk), so the covariance is the **sandwich
(cluster-robust) estimator** in its jackknife form (:func:`cluster_jackknife`, CR3) over
blocks within each log, each block ``BLOCK_TAUS`` (10)
integrated autocorrelation times of its log's residual long and at least ``block`` seconds
(default 0.1 s; a sliding sine's output error is correlated over 0.1-0.2 s, so its blocks
are ~1-2 s, the whole log): Cov = (B - 1)/B sum_b (d_b - mean d)(d_b - mean d)^T with
d_b = (H - H_b)^-1 g_b, H = J^T J, H_b = J_b^T J_b, g_b = J_b^T r_b. 95 % intervals are
estimate +- 1.96 SE. A parameter at an active bound is named and gets no interval.
A parameter is **undetermined** when its relative SE exceeds
0.5 or when it loads (|v| > 0.5) on a right singular vector of the column-normalized Jacobian
with singular value below 1e-4 of the largest, and k3 (a deflection scale) when it is below
5 counts of the finest encoder of the position logs (``K3_COUNTS``): sigma_0(z) would then
change within a few counts, and the fit would read it from the rounding pattern.

Model selection (constant sigma_0 against sigma_0(z)): **BIC on an effective sample size**.
With correlated residuals the Gaussian log-likelihood of N samples counts each correlation
time once: n_eff = sum_i N_i / tau_i, tau_i the integrated autocorrelation time of log i's
weighted residual (initial positive sequence). BIC = n_eff ln(SSR/N) + k ln(n_eff);
sigma_0(z) is kept when it lowers BIC by more than ``bic_threshold`` (10: "very strong" on the
Kass-Raftery scale). BIC needs no chi-square limit, so k2 = 0 on its bound (where k3 is not
identified and a likelihood-ratio test would lose its chi-square law) does not invalidate it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..models.errors import InputError
from ..models.friction import FRICTION_P
from ..models.params import LuGreParams, RigParams
from .logs import Log
from .manifest import FitSpec, Manifest, RigConfig
from .nls_steps import position_log_function, substeps_for, torque_log_function
from .nls_units import apply_unit_labels

__all__ = [
    "LogProblem",
    "NLSFit",
    "prepare_logs",
    "fit_lugre",
    "fit_nls",
    "check_validation_rigs",
    "NLSResult",
    "POSITION_KINDS",
    "TORQUE_KINDS",
]

#: Kinds fitted by the position residual on a fixed-load rig.
POSITION_KINDS = ("sine_torque", "step_torque", "position_square_accel", "closed_loop_run")
#: Kinds fitted by the torque residual (always, or on a free rig).
TORQUE_KINDS = ("constant_speed", "closed_loop_run", "position_square_accel")
#: Iteration cap of the first (weight-setting) pass: its solution only sets the weights and
#: starts the second pass.
PASS1_CAP = 6
#: Weight updates after the second pass, at most (iteratively reweighted least squares) ...
MAX_REWEIGHTS = 4
#: ... until no log's weight changes by more than this factor.
REWEIGHT_TOL = 1.25
#: Iteration cap of each law's first solve in a selection (the kept law then converges).
ALTERNATIVE_CAP = 8
#: Kinds run under a loop: restarted from the measured position every ``[fit] horizon``.
CLOSED_LOOP_KINDS = ("position_square_accel", "closed_loop_run")
_IX = {n: i for i, n in enumerate(FRICTION_P)}
#: k3 below this many counts of the finest position log is flagged undetermined.
K3_COUNTS = 5.0
#: Blocks of the sandwich covariance span at least this many integrated autocorrelation
#: times of their log's residual (and at least ``[fit] block`` seconds).
BLOCK_TAUS = 10.0
_Z = 1.959963984540054  # 97.5 % normal quantile (used when level = 0.95)


def require_inertia(lg: Log, spec: FitSpec, what: str) -> None:
    """Refuse a log whose rig has no inertia when ``[fit]`` does not fit it either."""
    rig = lg.entry.rig
    if rig.J_m is None and rig.name not in spec.inertia:
        raise InputError(
            f"the {what} of a {lg.entry.kind} log needs the rig's inertia",
            path=lg.path,
            field=f"rig.{rig.name}.J_m",
            hint="give J_m in the manifest, or fit it: [fit] inertia = true",
        )


def _quantile(level: float) -> float:
    from scipy.stats import norm

    return float(norm.ppf(0.5 + level / 2))


@dataclass
class LogProblem:
    """One log prepared for the fit: its residual type and data."""

    log: Log
    rig: RigConfig
    residual: str  # "position" or "torque"
    t: np.ndarray  # times of the residual samples [s]
    data: dict[str, np.ndarray]
    substeps: int
    hold: str
    unit: str  # unit of the residual
    floor: float  # quantum / sqrt(12) of the residual's signal
    loop: tuple[float, float] | None = None  # (K_P, K_D) of a declared PD loop

    @property
    def name(self) -> str:
        """Log file name relative to the manifest folder, or its name."""
        return self.log.name

    @property
    def kind(self) -> str:
        """Experiment kind."""
        return self.log.entry.kind


def _central(theta: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference velocity and acceleration at the interior samples (non-uniform t)."""
    h1 = t[1:-1] - t[:-2]
    h2 = t[2:] - t[1:-1]
    d1 = (theta[1:-1] - theta[:-2]) / h1
    d2 = (theta[2:] - theta[1:-1]) / h2
    v = (d1 * h2 + d2 * h1) / (h1 + h2)
    a = 2 * (d2 - d1) / (h1 + h2)
    return v, a


def prepare_logs(logs: list[Log], spec: FitSpec) -> list[LogProblem]:
    """Turn logs into fit problems (position or torque residual, see the module docstring).

    Raises
    ------
    InputError
        A log without the signals its residual needs, or a rig without J_m.
    """
    out: list[LogProblem] = []
    for lg in logs:
        kind, rig = lg.entry.kind, lg.entry.rig
        if kind in ("square_torque_pd", "start_stop"):
            continue
        require_inertia(lg, spec, "NLS fit")
        t = np.asarray(lg.t, dtype=float)
        tq = np.asarray(lg["torque"], dtype=float)
        dtmax = float(np.max(np.diff(t)))
        m = substeps_for(dtmax, spec.max_substep)
        res_t = lg.resolution.get("torque", 0.0) or 0.0
        res_p = lg.resolution.get("position", 0.0) or 0.0
        output_error = kind in ("sine_torque", "step_torque") or (
            kind in CLOSED_LOOP_KINDS and spec.closed_loop == "position"
        )
        if rig.loop is not None and kind in CLOSED_LOOP_KINDS and "position_ref" in lg.signals:
            # prediction error through the declared loop (manifest [rig.NAME.loop])
            out.append(_loop_problem(lg, rig, t, m, res_p))
            continue
        if not rig.free and output_error:
            th = np.asarray(lg["position"], dtype=float)
            anchor = np.zeros((3, len(t) - 1))
            if spec.horizon > 0 and kind in CLOSED_LOOP_KINDS:
                v, _ = _central(th, t)
                vfull = np.concatenate([[0.0], v, [v[-1] if len(v) else 0.0]])
                k_reset = np.floor((t[:-1] - t[0]) / spec.horizon + 1e-9).astype(int)
                first = np.concatenate([[True], k_reset[1:] != k_reset[:-1]])
                anchor[0] = first
                anchor[1] = th[:-1]
                anchor[2] = vfull[:-1]
            u, input_rms = _model_input(lg, t, tq, spec)
            data = {
                "theta0": np.array([th[0] - th[0]]),  # positions relative to the first sample
                "theta_ref": th[0],
                "u": np.vstack([u[:-1], u[1:]]),
                "input_rms": input_rms,
                "dt": np.diff(t)[None, :],
                "anchor": anchor - np.array([[0.0], [th[0]], [0.0]]),
                "y": th[1:] - th[0],
            }
            hold = "zoh" if kind == "step_torque" else "foh"
            out.append(
                LogProblem(lg, rig, "position", t[1:], data, m, hold, "rad", res_p / math.sqrt(12))
            )
            continue
        if "position" in lg.signals:
            th = np.asarray(lg["position"], dtype=float)
            v, a = _central(th, t)
            th_i = th[1:-1] - (th[0] if rig.free else 0.0)
        else:
            vel = np.asarray(lg["velocity"], dtype=float)
            if not rig.free:
                raise InputError(
                    f"a {kind} log on a rig with a fixed load needs the position",
                    path=lg.path,
                    field="position",
                )
            v = vel[1:-1]
            a = (vel[2:] - vel[:-2]) / (t[2:] - t[:-2])
            th_i = np.zeros_like(v)
        ti = t[1:-1]
        keep = ti - ti[0] >= spec.burn_in
        if keep.sum() < 5:
            keep[:] = True
        T = tq[1:-1]
        dts = np.diff(ti)
        n_pre = _preroll_samples(ti, spec.preroll)
        if n_pre:
            # pre-roll: the bristle state is integrated along the log's first velocity for
            # spec.preroll seconds before the first sample, so that z starts near its steady
            # state (from z = 0, the transient lasts ~ g(v) / (sigma_0 |v|): 20 ms at 5 rpm
            # on axis B, 10x the torque noise). The pre-roll samples are not residuals.
            v0 = float(np.mean(v[: min(5, v.size)]))
            th_i = np.concatenate([np.full(n_pre, th_i[0]), th_i])
            v = np.concatenate([np.full(n_pre, v0), v])
            a = np.concatenate([np.zeros(n_pre), a])
            T = np.concatenate([np.full(n_pre, T[0]), T])
            dts = np.concatenate([np.full(n_pre, dts[0]), dts])
            keep = np.concatenate([np.zeros(n_pre, dtype=bool), keep])
        data = {
            "theta": th_i,
            "v": v,
            "a": a,
            "T": T,
            "dt": dts[None, :],
            "keep": keep,
        }
        out.append(
            LogProblem(
                lg, rig, "torque", ti[keep[n_pre:]], data, m, "foh", "N m", res_t / math.sqrt(12)
            )
        )
    return out


def _model_input(lg: Log, t: np.ndarray, tq: np.ndarray, spec: FitSpec):
    """Torque input of an output-error log and the RMS of (logged - input) (None: logged).

    A sine_torque log is an open-loop excitation of one known frequency: with ``[fit]
    sine_input = "fitted"`` (default) the model is driven by the least-squares sine (and
    offset) through the logged torque at that frequency, not by the logged samples. The
    logged torque's noise and rounding would otherwise enter the simulation as an input error
    (errors in variables): while the rig slides, the Stribeck dip integrates it into a
    random walk of the simulated position that biases the fit and is ~100 samples
    correlated. The RMS of what the sine leaves of the log is reported per log: it is
    the torque noise when the drive tracks the sine; more says the excitation was not one.
    """
    if lg.entry.kind != "sine_torque" or spec.sine_input != "fitted":
        return tq, None
    from .procedure import sine_coefficients, sine_frequency

    f = sine_frequency(lg)
    tt = t - t[0]
    a, b, c = sine_coefficients(tt, tq, f)
    w = 2 * math.pi * f
    u = a * np.sin(w * tt) + b * np.cos(w * tt) + c
    return u, float(np.sqrt(np.mean((tq - u) ** 2)))


def _preroll_samples(ti: np.ndarray, preroll: float) -> int:
    """Number of pre-roll samples (at the log's first sample period) covering ``preroll`` s."""
    if preroll <= 0 or ti.size < 2:
        return 0
    return int(math.ceil(preroll / float(ti[1] - ti[0]) - 1e-9))


def _loop_problem(lg: Log, rig: RigConfig, t: np.ndarray, m: int, res_p: float) -> LogProblem:
    """Position residual of a log simulated under its declared PD loop, whole, from rest.

    The loop's input is its reference torque K_P theta_ref + K_D dtheta_ref/dt (central
    differences of the logged reference); the loop keeps the simulated axis on the
    reference, so a whole-log simulation does not drift, and the logged torque is not used:
    the position residual carries only the encoder's rounding, not a differentiated
    position in the regressor (no errors-in-variables bias on J).
    """
    kp, kd = rig.loop
    th = np.asarray(lg["position"], dtype=float)
    ref = np.asarray(lg["position_ref"], dtype=float)
    dref = np.gradient(ref, t)
    u = kp * (ref - th[0]) + kd * dref  # positions relative to the first sample
    data = {
        "theta0": np.array([0.0]),
        "theta_ref": th[0],
        "u": np.vstack([u[:-1], u[1:]]),
        "dt": np.diff(t)[None, :],
        "anchor": np.zeros((3, len(t) - 1)),
        "y": th[1:] - th[0],
    }
    return LogProblem(
        lg, rig, "position", t[1:], data, m, "foh", "rad", res_p / math.sqrt(12), rig.loop
    )


# -- parameters: names, internal variables, bounds ---------------------------------------------
@dataclass(frozen=True)
class _Par:
    name: str  # reported name (Ts, offset@fixed, J_m@free, ...)
    internal: str  # internal variable (Ts -> Ts_minus_Tc)
    lo: float
    hi: float


def _free_list(spec: FitSpec, law: str, rigs: list[str]) -> list[str]:
    if law == "classical":  # Eq. 4.3 (identify/nls_classical.py)
        base = ["Tc", "Ts", "sigma2", "vs"]
    elif law == "constant":
        base = ["Tc", "Ts", "sigma2", "vs", "sigma0", "sigma1"]
    else:
        base = ["Tc", "Ts", "sigma2", "vs", "k1", "k2", "k3", "sigma1"]
    if spec.per_direction:
        base += ["Tc_neg", "Ts_neg", "sigma2_neg", "vs_neg"]
    if spec.free is not None:
        declared = set(spec.free)
        if law == "constant" and {"k1"} & declared:
            declared.add("sigma0")
        base = [n for n in base if n in declared]
    base = [n for n in base if n not in spec.fixed]
    base += [f"offset@{r}" for r in spec.offset if r in rigs]
    base += [f"J_m@{r}" for r in spec.inertia if r in rigs]
    return base


_LOWER = {
    "Tc": 0.0,
    "Ts": 0.0,
    "sigma2": 0.0,
    "vs": 1e-6,
    "sigma0": 1e-9,
    "k1": 0.0,
    "k2": 0.0,
    "k3": 1e-9,
    "sigma1": 0.0,
}


def _pars(names: list[str], spec: FitSpec) -> list[_Par]:
    out = []
    for n in names:
        base = n.split("@")[0]
        internal = base.replace("Ts", "Ts_minus_Tc") if base in ("Ts", "Ts_neg") else base
        key = "Ts_minus_Tc" if base == "Ts" else base
        lo = _LOWER.get(base.replace("_neg", ""), -np.inf)
        if base == "J_m":
            lo = 1e-12
        hi = np.inf
        if key in spec.bounds:
            lo, hi = spec.bounds[key]
        out.append(_Par(n, internal, lo, hi))
    return out


def _internal_value(name: str, values: dict[str, float]) -> float:
    base = name.split("@")[0]
    if base == "Ts":
        return values["Ts"] - values["Tc"]
    if base == "Ts_neg":
        return values["Ts_neg"] - values.get("Tc_neg", values["Tc"])
    return values[name]


# -- the fit ---------------------------------------------------------------------------------
@dataclass
class NLSFit:
    """One solved NLS problem (one sigma_0 law)."""

    law: str  # "z" or "constant"
    names: list[str]
    estimate: dict[str, float]
    se: dict[str, float | None]
    interval: dict[str, tuple[float, float] | None]
    at_bound: list[str]
    correlation: np.ndarray
    undetermined: dict[str, str]
    determined_by: dict[str, list[str]]
    singular_values: list[float]
    ssr: float
    n: int
    n_eff: float
    bic: float
    rms: dict[str, dict[str, Any]]
    rms_kind: dict[str, dict[str, Any]]
    status: int
    message: str
    success: bool
    iterations: int
    seconds: float
    values: dict[str, float]  # all friction/rig values (free and held)
    weights: np.ndarray = field(repr=False)
    cov: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))
    predicted_decrease: float = 0.0
    residuals: list[np.ndarray] = field(repr=False, default_factory=list)
    predictions: list[np.ndarray] = field(repr=False, default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "sigma0_law": self.law,
            "parameters": {
                n: {
                    "estimate": self.estimate[n],
                    "standard_error": self.se.get(n),
                    "interval": self.interval.get(n),
                    "at_bound": n in self.at_bound,
                    "undetermined": self.undetermined.get(n),
                    "determined_by": self.determined_by.get(n, []),
                }
                for n in self.names
            },
            "correlation": {"names": self.names, "matrix": self.correlation.tolist()},
            "singular_values": self.singular_values,
            "residual_rms_by_log": self.rms,
            "residual_rms_by_kind": self.rms_kind,
            "weighted_ssr": self.ssr,
            "samples": self.n,
            "effective_samples": self.n_eff,
            "bic": self.bic,
            "solver": {
                "method": "projected Levenberg-Marquardt (damped Gauss-Newton) on exact "
                "CasADi Jacobians",
                "status": self.status,
                "message": self.message,
                "success": self.success,
                "iterations": self.iterations,
                "seconds": self.seconds,
            },
            "covariance": "cluster jackknife (CR3 sandwich) over blocks within each log, "
            "each >= 10 integrated autocorrelation times of the log's residual",
        }


def _friction_values(p: LuGreParams) -> dict[str, float]:
    vals = {
        "Tc": p.Tc,
        "Ts": p.Ts,
        "sigma2": p.sigma2,
        "vs": p.vs,
        "sigma1": p.sigma1,
        "offset": p.offset,
        "Tc_neg": p.negative("Tc"),
        "Ts_neg": p.negative("Ts"),
        "sigma2_neg": p.negative("sigma2"),
        "vs_neg": p.negative("vs"),
    }
    if p.deflection_dependent:
        vals.update(k1=p.k1, k2=p.k2, k3=p.k3, sigma0=p.k1 + p.k2)
    else:
        vals.update(k1=p.sigma0, k2=0.0, k3=1e-3, sigma0=p.sigma0)
    return vals


class _Builder:
    """Weighted residual and its exact Jacobian with respect to the scaled variables y.

    Each log has a CasADi Function of its rig's [p_rig; p_fric] returning the residual and its
    derivative (forward sensitivities of the Radau steps); the map y -> [p_rig; p_fric] per
    rig is a small CasADi Function whose Jacobian chains them to y.
    """

    def __init__(self, probs: list[LogProblem], pars: list[_Par], values: dict, law: str, spec):
        self.probs, self.pars, self.law, self.spec = probs, pars, law, spec
        self.scale = np.array(
            [max(abs(_internal_value(p.name, values)), 1e-3 * _typ(p.name, values)) for p in pars]
        )
        y = ca.SX.sym("y", len(pars))
        internal = {p.name: y[i] * self.scale[i] for i, p in enumerate(pars)}
        self.rigs = sorted({pb.rig.name for pb in probs})
        self.pmap = {}
        for rig in self.rigs:
            pr, pf = self._vectors(internal, values, rig)
            pv = ca.vertcat(pr, pf)
            self.pmap[rig] = ca.Function(f"p_{rig}", [y], [pv, ca.jacobian(pv, y)])
        self._funs: dict = {}
        self.sizes = [pb.t.size for pb in probs]

    def _vectors(self, internal: dict, values: dict, rig: str):
        def val(n):
            key = f"{n}@{rig}" if n in ("offset", "J_m") else n
            if key in internal:
                return internal[key]
            return values[key] if key in values else values[n]

        tc = val("Tc")
        ts = tc + internal["Ts"] if "Ts" in internal else values["Ts"]
        if self.spec.per_direction:
            tcn = val("Tc_neg")
            tsn = tcn + internal["Ts_neg"] if "Ts_neg" in internal else values["Ts_neg"]
            s2n, vsn = val("sigma2_neg"), val("vs_neg")
        else:
            tcn, tsn, s2n, vsn = tc, ts, val("sigma2"), val("vs")
        if self.law == "constant":
            k1, k2, k3 = val("sigma0"), 0.0, 1.0
        else:
            k1, k2, k3 = val("k1"), val("k2"), val("k3")
        comp = {
            "Tc": tc,
            "Ts": ts,
            "sigma2": val("sigma2"),
            "vs": val("vs"),
            "k1": k1,
            "k2": k2,
            "k3": k3,
            "sigma1": val("sigma1"),
            "offset": val("offset"),
            "Tc_neg": tcn,
            "Ts_neg": tsn,
            "sigma2_neg": s2n,
            "vs_neg": vsn,
        }
        pf = ca.vertcat(*[comp[n] for n in FRICTION_P])
        pr = ca.vertcat(val("J_m"), values[f"K_C@{rig}"])
        return pr, pf

    def log_eval(self, pb: LogProblem, pv: np.ndarray, *, jac: bool = True):
        """(prediction, raw residual, d residual / d[p_rig; p_fric] or None) of one log."""
        return log_residual(pb, pv, jac=jac)

    def evaluate(self, y: np.ndarray, w: np.ndarray, *, jac: bool = True):
        """Weighted residual (and Jacobian in y), raw residual, predictions."""
        pvs = {}
        for rig in self.rigs:
            pv, dp = self.pmap[rig](y)
            pvs[rig] = (np.array(pv).ravel(), np.array(dp))
        rs, raws, Js, preds = [], [], [], []
        for i, pb in enumerate(self.probs):
            pv, dp = pvs[pb.rig.name]
            pred, raw, dr = self.log_eval(pb, pv, jac=jac)
            raws.append(raw)
            preds.append(pred)
            rs.append(w[i] * raw)
            if jac:
                Js.append(w[i] * (dr @ dp))
        r = np.concatenate(rs)
        J = np.vstack(Js) if jac else None
        return r, J, np.concatenate(raws), preds


_FUN_CACHE: dict = {}


def _log_function(pb: LogProblem, jac: bool) -> ca.Function:
    if pb.residual == "position":
        key = ("pos", pb.data["u"].shape[1], pb.substeps, pb.hold, jac, pb.loop)
        if key not in _FUN_CACHE:
            _FUN_CACHE[key] = position_log_function(key[1], key[2], key[3], sens=jac, loop=pb.loop)
    else:
        key = ("tq", pb.data["v"].size, pb.substeps, jac)
        if key not in _FUN_CACHE:
            _FUN_CACHE[key] = torque_log_function(key[1], key[2], sens=jac)
    return _FUN_CACHE[key]


def log_residual(pb: LogProblem, pv: np.ndarray, *, jac: bool = True):
    """Prediction, raw residual and (with ``jac``) its derivative in [p_rig; p_fric].

    The prediction is the simulated position (position residual) or the model torque J_m a +
    K_C theta + T_fr (torque residual) at the residual's samples ``pb.t``.
    """
    if pb.residual == "static":  # classical model, Eq. 4.3
        from .nls_classical import classical_residual

        return classical_residual(pb, pv, jac=jac)
    d = pb.data
    pr, pf = pv[:2], pv[2:]
    f = _log_function(pb, jac)
    if pb.residual == "position":
        th, dth = f([d["theta0"][0], 0, 0], d["u"], d["dt"], d["anchor"], pr, pf)
        th = np.array(th).ravel()
        return th, th - d["y"], (np.array(dth) if jac else None)
    r, dr = f(d["theta"][None], d["v"][None], d["a"][None], d["T"][None], d["dt"], pr, pf)
    keep = d["keep"]
    r = np.array(r).ravel()[keep]
    return d["T"][keep] + r, r, (np.array(dr)[keep] if jac else None)


def _typ(name: str, values: dict) -> float:
    base = name.split("@")[0]
    if base in ("Ts", "Ts_neg", "offset"):
        return max(abs(values["Tc"]), 1e-9)
    return 1.0


def _signal_std(pb: LogProblem) -> float:
    """RMS of the measured signal the residual compares with."""
    d = pb.data
    x = d["y"] if pb.residual == "position" else d["T"][d["keep"]]
    return float(np.sqrt(np.mean(x**2)))


def _iat(r: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time (initial positive sequence of pair sums)."""
    r = r - r.mean()
    n = r.size
    if n < 4 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: min(n, max_lag)]
    acf = acf / acf[0]
    tau = 1.0
    for k in range(1, acf.size - 1, 2):
        pair = acf[k] + acf[k + 1]
        if pair <= 0:
            break
        tau += 2 * pair
    return float(min(tau, n))


@dataclass
class GNSolution:
    """Result of :func:`gauss_newton` (fields named as scipy's ``OptimizeResult``)."""

    x: np.ndarray
    status: int  # 1: converged; 0: iteration limit; -1: no descent; -2: non-finite
    message: str
    njev: int
    active_mask: np.ndarray
    predicted_decrease: float


def gauss_newton(
    fun: Callable[[np.ndarray], np.ndarray],
    fun_jac: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    y0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    max_iterations: int = 50,
    tol: float = 1e-4,
    progress: Callable[[int, float], None] | None = None,
) -> GNSolution:
    """Projected Levenberg-Marquardt (Gauss-Newton with damping) on box bounds.

    Step: (J^T J + lam diag(J^T J)) d = -J^T r on the variables not held at a bound (a bound
    holds a variable when the gradient pushes it outward); the step is clipped to the box,
    accepted when the cost falls (lam / 4) and retried with lam * 8 otherwise. Converged when
    the Gauss-Newton predicted decrease of the cost 0.5 |r|^2 is below ``tol`` (the step is
    then a few hundredths of a standard error: 0.5 d^T J^T J d < tol).
    """
    y = np.clip(np.asarray(y0, dtype=float), lo, hi)
    r, J = fun_jac(y)
    cost = 0.5 * float(r @ r)
    lam = 1e-3
    active = np.zeros(y.size, dtype=bool)
    pred = np.inf
    for k in range(1, max_iterations + 1):
        if progress:
            progress(k, cost)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
            return GNSolution(
                y, -2, "non-finite residual or Jacobian (model unstable here)", k, active, np.inf
            )
        g = J.T @ r
        active = ((y <= lo) & (g > 0)) | ((y >= hi) & (g < 0))
        free = ~active
        H = J[:, free].T @ J[:, free]
        # undamped Gauss-Newton decrease (what a full step would gain)
        d_gn = np.linalg.lstsq(J[:, free], -r, rcond=1e-12)[0]
        pred = 0.5 * float(np.sum((J[:, free] @ d_gn) ** 2))
        if pred < tol:
            return GNSolution(
                y, 1, "converged: predicted decrease below tolerance", k, active, pred
            )
        accepted = False
        for _ in range(12):
            D = np.diag(np.diag(H)) + 1e-12 * np.eye(H.shape[0])
            d = np.linalg.solve(H + lam * D, -g[free])
            y_try = y.copy()
            y_try[free] = np.clip(y[free] + d, lo[free], hi[free])
            r_try = fun(y_try)
            c_try = 0.5 * float(r_try @ r_try)
            if np.isfinite(c_try) and c_try < cost:
                y, lam = y_try, max(lam / 4, 1e-9)
                r, J = fun_jac(y)
                cost = 0.5 * float(r @ r)
                accepted = True
                break
            lam *= 8
        if not accepted:
            ok = pred < max(100 * tol, 1e-5 * cost)  # at the round-off of the residual
            return GNSolution(
                y,
                1 if ok else -1,
                "converged: no further decrease at round-off"
                if ok
                else "no descent: the damped Gauss-Newton step does not lower the cost",
                k,
                active,
                pred,
            )
    return GNSolution(
        y, 0, f"iteration limit {max_iterations} reached", max_iterations, active, pred
    )


def fit_lugre(
    probs: list[LogProblem],
    start: LuGreParams,
    rigs: dict[str, RigConfig],
    spec: FitSpec,
    law: str,
    *,
    weights: np.ndarray | None = None,
    max_iterations: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> NLSFit:
    """Solve the weighted NLS for one sigma_0 law (``"z"`` or ``"constant"``).

    ``weights`` (1/s_i per log) are estimated by the two-pass rule when not given;
    ``max_iterations`` caps this solve (default ``spec.max_iterations``).
    """
    values = _friction_values(start)
    values.update({k: v for k, v in spec.start.items()})
    values.update({k: v for k, v in spec.fixed.items()})
    if "sigma0" in spec.fixed or "sigma0" in spec.start:
        values["k1"] = values["sigma0"]
    for name, rig in rigs.items():
        values[f"K_C@{name}"] = rig.K_C
        values[f"J_m@{name}"] = rig.J_m if rig.J_m is not None else 1e-6
        values[f"offset@{name}"] = values.get("offset", 0.0)
    used = sorted({pb.rig.name for pb in probs})
    names = _free_list(spec, law, used)
    pars = _pars(names, spec)
    b = _Builder(probs, pars, values, law, spec)
    y0 = np.array([_internal_value(p.name, values) for p in pars]) / b.scale
    lo = np.array([p.lo for p in pars]) / b.scale
    hi = np.array([p.hi for p in pars]) / b.scale
    y0 = np.clip(y0, lo, hi)
    t0 = time.perf_counter()
    sizes = np.array(b.sizes)
    idx = np.repeat(np.arange(len(probs)), sizes)
    floors = np.array([max(pb.floor, 1e-4 * _signal_std(pb), 1e-15) for pb in probs])

    def rms_per_log(r_raw: np.ndarray) -> np.ndarray:
        s = np.bincount(idx, weights=r_raw**2, minlength=len(probs))
        return np.sqrt(s / np.maximum(sizes, 1))

    ones = np.ones(len(probs))
    iters = 0
    cache: dict = {}

    def noise(r_raw):
        # 1 / s_i per log: the residual's RMS, floored
        return 1.0 / np.maximum(rms_per_log(r_raw), floors)

    def rj(y, w):
        key = (y.tobytes(), w.tobytes())
        if key not in cache:
            cache.clear()
            cache[key] = b.evaluate(y, w)
        return cache[key][:2]

    def raw_at(y):
        return b.evaluate(y, ones, jac=False)[2]

    def solve(w, label, tol=1e-3, cap=None):
        nonlocal iters
        sol = gauss_newton(
            lambda y: b.evaluate(y, w, jac=False)[0],
            lambda y: rj(y, w),
            y0_cur[0],
            lo,
            hi,
            max_iterations=cap or spec.max_iterations,
            tol=tol,
            progress=(lambda k, c: progress(f"NLS {label}: iteration {k}, cost {c:.8g}"))
            if progress
            else None,
        )
        iters += sol.njev or 0
        return sol

    y0_cur = [y0]
    if weights is None:
        r0 = raw_at(y0)
        w = noise(r0)
        # pass 1 only sets the weights: a loose tolerance (a cost decrease below 1)
        sol = solve(w, f"sigma0 {law}, pass 1 (weights)", tol=1.0, cap=PASS1_CAP)
        y0_cur[0] = sol.x
        r1 = raw_at(sol.x)
        w = noise(r1)
    else:
        w = np.asarray(weights, dtype=float)
    sol = solve(w, f"sigma0 {law}", cap=max_iterations)
    # iterate the weights to a fixed point (iteratively reweighted least squares): the first
    # pass's residuals are those of an unconverged start, where a sliding sine can be
    # tens of counts off and would keep a weight that its fitted residual no longer has
    reweights = 0
    while weights is None and sol.status >= 0 and reweights < MAX_REWEIGHTS:
        w_new = noise(raw_at(sol.x))
        if np.max(np.abs(np.log(w_new / w))) < math.log(REWEIGHT_TOL):
            break
        reweights += 1
        w = w_new
        y0_cur[0] = sol.x
        sol = solve(w, f"sigma0 {law}, reweighted {reweights}", cap=max_iterations)
    if weights is None and sol.status >= 0:
        # last stage: an output-error residual's correlation counts in its weight, from
        # the converged fit's residuals (from the start it would lock a log whose misfit is
        # still systematic, and so long-correlated, at a weight too small to correct it)
        raw1 = raw_at(sol.x)
        w = noise(raw1)
        off = 0
        for i, n in enumerate(sizes):
            if probs[i].residual == "position":
                w[i] /= math.sqrt(_iat(raw1[off : off + n]))
            off += n
        y0_cur[0] = sol.x
        sol = solve(w, f"sigma0 {law}, correlation-weighted", cap=max_iterations)
    seconds = time.perf_counter() - t0
    r, J, raw, preds = b.evaluate(sol.x, w)
    return _statistics(
        b, probs, pars, values, law, spec, sol, r, J, raw, w, preds, iters, seconds, sizes
    )


def cluster_jackknife(J: np.ndarray, r: np.ndarray, blocks: list[np.ndarray], H=None):
    """Cluster jackknife covariance of a least-squares estimate (CR3 / CV3).

    Leaving block b out moves the Gauss-Newton solution by d_b = (H - H_b)^-1 g_b, with
    H = J^T J, H_b = J_b^T J_b and g_b = J_b^T r_b (one Newton step from the full solution,
    where sum_b g_b = 0); Cov = (B - 1) / B sum_b (d_b - mean d)(d_b - mean d)^T. Unlike
    the plain sandwich H^-1 (sum_b g_b g_b^T) H^-1, it does not shrink when a few blocks
    dominate a parameter (their residuals at the fit are pulled toward them): with one block
    per sliding sine and a handful of sliding sines determining T_S, the plain sandwich
    covered the truth in 9 of 15 realizations, the jackknife in 15.
    """
    H = J.T @ J if H is None else H
    d = np.array(
        [np.linalg.pinv(H - J[ix].T @ J[ix], rcond=1e-12) @ (J[ix].T @ r[ix]) for ix in blocks]
    )
    nb = len(blocks)
    dc = d - d.mean(axis=0)
    return (nb - 1) / nb * (dc.T @ dc)


def _statistics(b, probs, pars, values, law, spec, sol, r, J, raw, w, preds, iters, seconds, sizes):
    p = len(pars)
    names = [q.name for q in pars]
    s = b.scale
    est_int = sol.x * s
    # reported values: Ts = Tc + (Ts - Tc)
    T = np.eye(p)
    for i, q in enumerate(pars):
        if q.internal in ("Ts_minus_Tc",) and "Tc" in names:
            T[i, names.index("Tc")] = 1.0
        if q.name == "Ts_neg" and "Tc_neg" in names:
            T[i, names.index("Tc_neg")] = 1.0
    est = T @ est_int
    for i, q in enumerate(pars):
        if q.internal == "Ts_minus_Tc" and "Tc" not in names:
            est[i] += values["Tc"]
        if q.name == "Ts_neg" and "Tc_neg" not in names:
            est[i] += values.get("Tc_neg", values["Tc"])
    active = np.asarray(sol.active_mask) != 0
    at_bound = [n for n, a in zip(names, active, strict=True) if a]
    # sandwich over blocks
    free = ~active
    Jf = J[:, free]
    H = Jf.T @ Jf
    cov_y = np.full((p, p), np.nan)
    blocks = []
    off = 0
    for pb, n in zip(probs, sizes, strict=True):
        tt = pb.t - pb.t[0]
        # a block spans BLOCK_TAUS correlation times of the log's residual (a slow
        # output-error residual gets long blocks), and at least spec.block seconds
        dt = float(np.median(np.diff(pb.t))) if n > 1 else spec.block
        span = max(spec.block, BLOCK_TAUS * _iat(r[off : off + n]) * dt)
        bid = np.floor(tt / span + 1e-9).astype(int)
        for k in np.unique(bid):
            blocks.append(off + np.flatnonzero(bid == k))
        off += n
    try:
        cov_y[np.ix_(free, free)] = cluster_jackknife(Jf, r, blocks, H)
    except np.linalg.LinAlgError:
        pass
    cov_int = cov_y * np.outer(s, s)
    cov_int = np.where(np.isnan(cov_int), 0.0, cov_int)
    cov = T @ cov_int @ T.T
    for i in np.flatnonzero(active):
        cov[i, :] = np.nan
        cov[:, i] = np.nan
    se = np.sqrt(np.abs(np.diag(cov)))
    zq = _quantile(spec.level)
    d = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(d, d)
    # determinedness
    undet: dict[str, str] = {}
    cn = np.linalg.norm(Jf, axis=0)
    sv_list: list[float] = []
    if Jf.size:
        U, sv, Vt = np.linalg.svd(Jf / np.where(cn > 0, cn, 1.0), full_matrices=False)
        sv_list = [float(x) for x in sv]
        fnames = [n for n, f in zip(names, free, strict=True) if f]
        for k, val in enumerate(sv):
            if val < 1e-4 * sv[0]:
                for j in np.flatnonzero(np.abs(Vt[k]) > 0.5):
                    undet[fnames[j]] = f"small singular value {val / sv[0]:.1e} of the Jacobian"
        for j, nm in enumerate(fnames):
            if cn[j] == 0:
                undet[nm] = "no log is sensitive to it"
    # k3 is a deflection scale: sigma_0(z) changes over a few k3. Below K3_COUNTS encoder
    # counts of the position logs that change lies within a few counts, and what the fit
    # reads of it comes from the rounding pattern, not from resolved motion.
    qs = [pb.floor * math.sqrt(12) for pb in probs if pb.residual == "position" and pb.floor > 0]
    if "k3" in names and qs and "k3" not in undet:
        i3 = names.index("k3")
        if not active[i3] and est[i3] < K3_COUNTS * min(qs):
            undet["k3"] = (
                f"k3 = {est[i3]:.3g} rad is below {K3_COUNTS:g} encoder counts "
                f"({K3_COUNTS * min(qs):.3g} rad): sigma_0(z) would change within a few counts"
            )
    for i, nm in enumerate(names):
        if not active[i] and est[i] != 0 and se[i] > 0.5 * abs(est[i]) and nm not in undet:
            undet[nm] = f"relative standard error {se[i] / abs(est[i]):.2f} > 0.5"
    # which kinds determine each parameter: share of the Fisher diagonal
    kinds = [pb.kind for pb in probs]
    det_by: dict[str, list[str]] = {}
    off = 0
    share = {}
    for pb, n in zip(probs, sizes, strict=True):
        share.setdefault(pb.kind, np.zeros(p))
        share[pb.kind] += np.sum(J[off : off + n] ** 2, axis=0)
        off += n
    tot = sum(share.values())
    for i, nm in enumerate(names):
        det_by[nm] = [k for k in dict.fromkeys(kinds) if tot[i] > 0 and share[k][i] / tot[i] >= 0.1]
    # rms
    rms, rms_kind = {}, {}
    off = 0
    resid = []
    for pb, n in zip(probs, sizes, strict=True):
        rr = raw[off : off + n]
        resid.append(rr)
        key = str(pb.log.path.name)
        rms[key] = {"kind": pb.kind, "rms": float(np.sqrt(np.mean(rr**2))), "unit": pb.unit}
        if pb.data.get("input_rms") is not None:
            rms[key]["fitted_sine_input_rms"] = pb.data["input_rms"]
        rk = rms_kind.setdefault(pb.kind, {"sum": 0.0, "n": 0, "unit": pb.unit})
        rk["sum"] += float(rr @ rr)
        rk["n"] += n
        off += n
    rms_kind = {
        k: {"rms": math.sqrt(v["sum"] / v["n"]), "unit": v["unit"], "samples": v["n"]}
        for k, v in rms_kind.items()
    }
    N = int(r.size)
    off = 0
    n_eff = 0.0
    for n in sizes:
        n_eff += n / _iat(r[off : off + n])
        off += n
    ssr = float(r @ r)
    k = p
    bic = n_eff * math.log(ssr / N) + k * math.log(n_eff)
    estimate = {n: float(e) for n, e in zip(names, est, strict=True)}
    se_d = {n: (None if active[i] else float(se[i])) for i, n in enumerate(names)}
    interval = {
        n: (None if active[i] else (float(est[i] - zq * se[i]), float(est[i] + zq * se[i])))
        for i, n in enumerate(names)
    }
    vals = dict(values)
    vals.update(estimate)
    if law == "constant":
        s0 = vals.get("sigma0", values["k1"])
        vals.update(k1=s0, k2=0.0, k3=values.get("k3", 1e-3), sigma0=s0)
    return NLSFit(
        law=law,
        names=names,
        estimate=estimate,
        se=se_d,
        interval=interval,
        at_bound=at_bound,
        correlation=corr,
        undetermined=undet,
        determined_by=det_by,
        singular_values=sv_list,
        ssr=ssr,
        n=N,
        n_eff=n_eff,
        bic=bic,
        rms=rms,
        rms_kind=rms_kind,
        status=int(sol.status),
        message=str(sol.message),
        success=bool(sol.status > 0),
        iterations=int(iters),
        seconds=seconds,
        values=vals,
        weights=w,
        cov=cov,
        predicted_decrease=float(sol.predicted_decrease),
        residuals=resid,
        predictions=preds,
    )


@dataclass
class NLSResult:
    """The NLS method's result over a manifest: one or two sigma_0 laws and the selection."""

    fits: dict[str, NLSFit]
    chosen: str
    selection: dict[str, Any] | None
    problems: list[LogProblem]
    params: LuGreParams | None
    rigs: dict[str, RigParams]
    failed: bool
    notes: list[str] = field(default_factory=list)
    #: classical model only: the sgn(v) smoothing (rule and v_eps)
    smoothing: dict[str, Any] | None = None

    @property
    def fit(self) -> NLSFit:
        """The fit of the chosen sigma_0 law."""
        return self.fits[self.chosen]


def stribeck_fields(fit: NLSFit) -> dict[str, Any]:
    """The Stribeck-curve fields of a solved fit (shared by the LuGre and classical models):
    T_C, T_S (at least T_C), sigma_2, v_s, the offset (one rig's, or the common one) and the
    negative-direction values where they were fitted."""
    v = fit.values
    kw: dict[str, Any] = dict(Tc=v["Tc"], Ts=max(v["Ts"], v["Tc"]), sigma2=v["sigma2"], vs=v["vs"])
    off = [v[k] for k in v if k.startswith("offset@") and k in fit.names]
    kw["offset"] = float(off[0]) if len(off) == 1 else float(v.get("offset", 0.0))
    if any(n.endswith("_neg") for n in fit.names):
        kw.update(
            Tc_neg=v["Tc_neg"],
            Ts_neg=max(v["Ts_neg"], v["Tc_neg"]),
            sigma2_neg=v["sigma2_neg"],
            vs_neg=v["vs_neg"],
        )
    return kw


def _lugre_from(fit: NLSFit, law: str) -> LuGreParams:
    v = fit.values
    kw = stribeck_fields(fit) | {"sigma1": v["sigma1"]}
    if law == "z":
        kw.update(k1=v["k1"], k2=v["k2"], k3=v["k3"])
    else:
        kw.update(sigma0=v["sigma0"])
    return LuGreParams(**kw)


def fit_nls(
    manifest: Manifest,
    logs: list[Log],
    start: LuGreParams,
    *,
    progress: Callable[[str], None] | None = None,
) -> NLSResult:
    """Fit every ``role = "fit"`` log of ``manifest`` at once (see the module docstring).

    Raises
    ------
    InputError
        A manifest that cannot support the fit (named field), before anything is solved.
    """
    spec = manifest.fit
    if spec.model == "classical":
        from .nls_classical import fit_classical

        return fit_classical(manifest, logs, start, progress=progress)
    fit_logs = [lg for lg in logs if lg.entry.role == "fit"]
    probs = prepare_logs(fit_logs, spec)
    apply_unit_labels(probs)  # linear axes: N, m (identify/nls_units.py)
    check_supports(manifest, probs)
    rigs = {pb.rig.name: pb.rig for pb in probs}
    laws = ["z", "constant"] if spec.sigma0 == "select" else [spec.sigma0]
    fits: dict[str, NLSFit] = {}
    w = None
    select = len(laws) == 2
    for law in laws:
        # In a selection both laws are first solved to at most ALTERNATIVE_CAP iterations:
        # a cost only has to rank a law; the law that is kept is then solved to convergence.
        fits[law] = fit_lugre(
            probs,
            start,
            rigs,
            spec,
            law,
            weights=w,
            max_iterations=ALTERNATIVE_CAP if select else None,
            progress=progress,
        )
        w = fits[law].weights
    selection = None
    chosen = laws[0]
    if select:
        n_eff = fits["z"].n_eff

        def bic(f, lower=False):
            ssr = f.ssr
            if lower and not f.success:  # ranked at its Gauss-Newton predicted minimum
                ssr = max(f.ssr - 2 * f.predicted_decrease, 1e-300)
            return n_eff * math.log(ssr / f.n) + len(f.names) * math.log(n_eff)

        def verdict():
            # sigma0(z) kept only if even the most favourable constant fit loses by the
            # threshold; constant kept only if even the most favourable sigma0(z) fit does
            # not win by it
            d_hi = bic(fits["constant"]) - bic(fits["z"], lower=True)
            d_lo = bic(fits["constant"], lower=True) - bic(fits["z"])
            if d_lo > spec.bic_threshold:
                return "z"
            if d_hi <= spec.bic_threshold:
                return "constant"
            return None

        def refit(law):
            # solved to convergence from where the capped solve stopped, same weights
            return fit_lugre(
                probs, _lugre_from(fits[law], law), rigs, spec, law, weights=w, progress=progress
            )

        chosen = verdict()
        for law in ("z", "constant"):
            if chosen is not None:
                break
            if not fits[law].success:
                fits[law] = refit(law)
                chosen = verdict()
        if chosen is None:
            chosen = (
                "z" if bic(fits["constant"]) - bic(fits["z"]) > spec.bic_threshold else "constant"
            )
        if not fits[chosen].success:
            fits[chosen] = refit(chosen)
        fz, fc = fits["z"], fits["constant"]
        d = bic(fc, lower=True) - bic(fz, lower=True)
        fz.bic, fc.bic = bic(fz), bic(fc)
        alt = fits["constant" if chosen == "z" else "z"]
        selection = {
            "alternative": "converged"
            if alt.success
            else f"the rejected law's fit stopped at {ALTERNATIVE_CAP} iterations; ranked at "
            "its Gauss-Newton predicted minimum (a lower cost than it reached)",
            "test": "BIC on an effective sample size (n_eff = sum N_i / tau_i, tau_i the "
            "integrated autocorrelation time of log i's weighted residual)",
            "bic_constant": fc.bic,
            "bic_sigma0_z": fz.bic,
            "delta_bic": d,
            "threshold": spec.bic_threshold,
            "effective_samples": fz.n_eff,
            "samples": fz.n,
            "prefers": "sigma0(z) (Eq. 4.33)" if chosen == "z" else "constant sigma0",
        }
    failed = not fits[chosen].success
    params = None
    rig_params: dict[str, RigParams] = {}
    if not failed:
        params = _lugre_from(fits[chosen], chosen)
        for name, rig in rigs.items():
            J = fits[chosen].values.get(f"J_m@{name}", rig.J_m)
            rig_params[name] = RigParams(
                J_m=J, K_C=rig.K_C, rated_torque=rig.rated_torque, counts_per_rev=rig.counts_per_rev
            )
    return NLSResult(fits, chosen, selection, probs, params, rig_params, failed)


def check_supports(manifest: Manifest, probs: list[LogProblem]) -> None:
    """Refuse, before solving, a manifest whose logs cannot determine a free parameter.

    The rule is per parameter actually fitted: the free set of each law that will be solved
    (``[fit] sigma0 = "select"``: both; the classical model: Eq. 4.3's) after ``[fit] free``
    and ``[fit] fixed``, plus the offsets and inertias ``[fit]`` asks for. Each needs a fitted
    log of a kind that moves it (:data:`SUPPORT_KINDS`): the Stribeck parameters a sliding
    motion (constant_speed, position_square_accel, closed_loop_run), the bristle parameters
    (sigma0 or k1, k2, k3, and sigma1) presliding dynamics (sine_torque, step_torque,
    position_square_accel, closed_loop_run), a fitted J_m an accelerated log on its own rig
    (any kind but constant_speed), the ``*_neg`` values of ``[fit] per_direction`` a sliding
    log moving in v < 0 (in at least 5 % of its samples). A parameter held in ``[fit] fixed``
    (or left out of ``[fit] free``) needs nothing: constant-speed runs alone fit the Stribeck
    curve with the bristle parameters fixed.

    Raises
    ------
    InputError
        No fitted log; every parameter held (``fit.fixed``); or a free parameter without a log
        of a kind it needs, naming the field that makes it free: ``fit.free`` when listed
        there, ``fit.inertia`` for J_m, ``fit.per_direction`` for the ``*_neg`` values,
        ``fit.sigma0`` for a bristle parameter of a selection whose other law is supported
        (fitting that law alone would do), ``fit.model`` for the other bristle parameters
        (the LuGre model needs them), ``log`` for the Stribeck parameters (add the logs).
    """
    spec = manifest.fit
    if not probs:
        raise InputError(
            "the NLS fit has no log to fit",
            path=manifest.path,
            field="log",
            hint='add [[log]] tables with role = "fit" (the default)',
        )
    rigs = sorted({pb.rig.name for pb in probs})
    kinds_on = {r: {pb.kind for pb in probs if pb.rig.name == r} for r in rigs}
    kinds = set().union(*kinds_on.values())
    kinds_on["v<0"] = {pb.kind for pb in probs if _moves_negative(pb)}  # for the *_neg values
    if spec.model == "classical":
        laws = ["classical"]
    else:
        laws = ["z", "constant"] if spec.sigma0 == "select" else [spec.sigma0]
    free_by_law = {law: _free_list(spec, law, rigs) for law in laws}
    for law, names in free_by_law.items():
        if not names:
            raise InputError(
                f"every parameter is held ({_law_label(law)}): nothing to fit",
                path=manifest.path,
                field="fit.free" if spec.free is not None else "fit.fixed",
                hint="free at least one parameter (remove it from [fit] fixed), or fit an "
                "offset or the inertia ([fit] offset / inertia = true)",
            )
    unsupported = {
        law: [n for n in names if not _supported(n, kinds, kinds_on)]
        for law, names in free_by_law.items()
    }
    for law in laws:
        if not unsupported[law]:
            continue
        # a selection whose other law is supported: fitting that law alone would do
        alone = len(laws) == 2 and not unsupported[next(x for x in laws if x != law)]
        groups: dict[tuple[str, tuple[str, ...]], list[str]] = {}
        for n in unsupported[law]:
            base = n.partition("@")[0]
            fld = _support_field(spec, base, law, alone)
            groups.setdefault((fld, SUPPORT_KINDS[base]), []).append(n)
        (fld, alts), missing = next(iter(groups.items()))
        on = f" on rig '{missing[0].partition('@')[2]}'" if fld == "fit.inertia" else ""
        if fld == "fit.per_direction" or missing[0].endswith("_neg"):
            on = " moving in v < 0"
        # what to hold so that every law of the fit is supported, not only this one
        held = list(dict.fromkeys(m for ms in unsupported.values() for m in ms))
        held = [m for m in held if "@" not in m and SUPPORT_KINDS[m] is alts]
        hint = f"add a {' or '.join(alts)} log{on}"
        if held and fld != "fit.inertia":
            hint += f", or hold {', '.join(held)} in [fit] fixed"
        if alone:
            other = next(x for x in laws if x != law)
            hint += f', or fit one law: [fit] sigma0 = "{other}"'
        if fld == "fit.inertia":
            hint += ", or give the rig's J_m and drop it from [fit] inertia"
        if fld == "fit.per_direction":
            hint += ", or fit one set for both directions: [fit] per_direction = false"
        raise InputError(
            f"{', '.join(missing)} ({_law_label(law)}) "
            f"{'needs' if len(missing) == 1 else 'need'} a fitted log of kind "
            f"{' or '.join(alts)}{on}; the fitted logs are {', '.join(sorted(kinds))}",
            path=manifest.path,
            field=fld,
            hint=hint,
        )
    check_validation_rigs(manifest, set(rigs))


def check_validation_rigs(manifest: Manifest, fitted_rigs: set[str] | None = None) -> None:
    """Refuse a validation log on a rig that no fitted log calibrates (names the field)."""
    if fitted_rigs is None:
        fitted_rigs = {e.rig.name for e in manifest.logs if e.role == "fit"}
    for e in manifest.logs:
        if e.role == "validation" and e.rig.name not in fitted_rigs:
            raise InputError(
                f"validation log {e.path.name} is on rig '{e.rig.name}', which no fitted log "
                "calibrates",
                path=manifest.path,
                field=f"log[{e.table}].rig",
                hint="fit at least one log on that rig, or move the log to a fitted rig",
            )


_SLIDING = ("constant_speed", "position_square_accel", "closed_loop_run")
_PRESLIDING = ("sine_torque", "step_torque", "position_square_accel", "closed_loop_run")
_ACCELERATED = _PRESLIDING  # a constant-speed run holds a = 0: J_m a says nothing there
#: The experiment kinds of which a fitted log must exist for each free parameter to be
#: determined (:func:`check_supports`; an offset needs only a log on its rig).
SUPPORT_KINDS: dict[str, tuple[str, ...]] = {
    **{n: _SLIDING for n in ("Tc", "Ts", "sigma2", "vs")},
    **{f"{n}_neg": _SLIDING for n in ("Tc", "Ts", "sigma2", "vs")},
    **{n: _PRESLIDING for n in ("sigma0", "k1", "k2", "k3", "sigma1")},
    "J_m": _ACCELERATED,
}


def _law_label(law: str) -> str:
    if law == "classical":
        return "classical model, Eq. 4.3"
    return "LuGre model, " + {"z": "sigma0(z) law", "constant": "constant-sigma0 law"}[law]


def _moves_negative(pb: LogProblem) -> bool:
    """The log moves in v < 0 for at least 5 % of its samples (the negative direction)."""
    d = pb.data
    v = np.diff(d["y"]) if pb.residual == "position" else np.asarray(d["v"])
    return bool(v.size and np.mean(v < 0) >= 0.05)


def _supported(name: str, kinds: set[str], kinds_on: dict[str, set[str]]) -> bool:
    """A free parameter has a fitted log of a kind that determines it (an offset: any log;
    a J_m: on its rig; a ``*_neg`` value: moving in v < 0)."""
    base, _, rig = name.partition("@")
    alts = SUPPORT_KINDS.get(base)
    if alts is None:
        return True
    have = kinds_on[rig] if base == "J_m" else kinds_on["v<0"] if base.endswith("_neg") else kinds
    return bool(have & set(alts))


def _support_field(spec: FitSpec, base: str, law: str, alone: bool) -> str:
    """The manifest field that makes ``base`` free (see :func:`check_supports`)."""
    declared = set(spec.free or ())
    if law == "constant" and "k1" in declared:
        declared.add("sigma0")  # [fit] free = ["k1", ...] frees sigma0 of the constant law
    if base == "J_m":
        return "fit.inertia"
    if base in declared:
        return "fit.free"
    if base.endswith("_neg"):
        return "fit.per_direction"
    if SUPPORT_KINDS[base] is _SLIDING:
        return "log"
    return "fit.sigma0" if alone else "fit.model"


def check_manifest_supports(manifest: Manifest, logs: list[Log]) -> None:
    """:func:`check_supports` on the problems the manifest's model would fit.

    For callers that need a start point first (:func:`servoforge.identify.nls_report.run_nls`):
    a manifest whose logs cannot determine a free parameter is refused for that, not for the
    start value the missing logs would have given.
    """
    fit_logs = [lg for lg in logs if lg.entry.role == "fit"]
    if manifest.fit.model == "classical":
        from .nls_classical import prepare_classical

        probs = prepare_classical(fit_logs, manifest.fit)
    else:
        probs = prepare_logs(fit_logs, manifest.fit)
    check_supports(manifest, probs)
