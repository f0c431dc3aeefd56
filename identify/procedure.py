"""The identification procedure of thesis Sec. 4.3.4, one function per step.

Each step works on the logs of its experiment kind (SI, from :mod:`.logs`) and the rig
configuration they were recorded on, and returns a result dataclass that records the
estimate, the data it used, and the approximation it makes (``approximation``).

1. :func:`coulomb_viscous_integral` - T_C and sigma_2 by the integral method (Eqs.
   4.14-4.26), generalized to least squares over many windows, on the velocity filtered as
   Eqs. 4.27-4.29 say; the thesis's own three-point formula (Eqs. 4.24-4.26) is reported too.
2. :func:`static_breakaway` - T_S at break-away in the same run.
3. :func:`stribeck_from_map` - v_s (and T_C, T_S, sigma_2 again) from the constant-speed map,
   by least squares on Eq. 4.3 (:mod:`.stribeck`), with the thesis's reading (speed of minimum
   friction) for comparison.
4. :func:`sigma0_hysteresis` - sigma_0 per amplitude from a sine-torque log (Eqs. 4.31-4.32),
   and :func:`fit_sigma0_z` - the coefficients of Eq. 4.33 by least squares on those points.
5. :func:`sigma1_step` - sigma_1 from a step response, by a least-squares fit of the
   second-order response of Eqs. 4.34-4.36.

Derived equations the OCR lost (the thesis's numbering):

- 4.16/4.17: int_{t0}^{ti} T_fr dt = int T_ref dt - K_C int theta dt - J_m (w_i - w_0).
- 4.21/4.22: C_i = int_{t0}^{ti} T_ref dt - K_C int_{t0}^{ti} theta dt - J_m (w_i - w_0), so
  that with T_fr = T_C + sigma_2 w (4.18) C_i = T_C (t_i - t0) + sigma_2 (theta_i - theta_0).
- 4.23: alpha = (theta_2 - theta_0) / (theta_1 - theta_0) (4.24 is beta = (t2-t0)/(t1-t0)).
- 4.35: s^2 + 2 zeta omega s + omega^2 = 0 with omega^2 = sigma_0/J_m and
  2 zeta omega = (sigma_1 + sigma_2)/J_m; 4.36: sigma_1 = 2 zeta sqrt(sigma_0 J_m) - sigma_2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..models.errors import InputError
from ..models.friction import stiction_step_response as step_response
from .filters import backward_difference, fb_average, forward_pass
from .logs import Log, UnusableLog
from .stribeck import MapPoint, StribeckFit, fit_stribeck, map_point

__all__ = [
    "IntegralResult",
    "BreakAwayResult",
    "HysteresisResult",
    "Sigma0Fit",
    "StepResult",
    "StartStopResult",
    "coulomb_viscous_integral",
    "static_breakaway",
    "stribeck_from_map",
    "sigma0_hysteresis",
    "fit_sigma0_z",
    "sigma1_step",
    "start_stop_breakaway",
    "sigma0_z",
    "step_response",
    "TABLE_4_6",
]

#: Table 4.6: (T0 in % of the 0.095 N m rated torque, sigma_0 [N m/rad]).
TABLE_4_6 = ((2, 9.50), (5, 5.93), (8, 4.75), (10, 5.59), (15, 3.65), (20, 2.60), (25, 2.06))


def _need_fixed(log: Log, step: str) -> None:
    if log.entry.rig.J_m is None:
        raise InputError(
            f"{step} needs the motor inertia J_m of rig '{log.entry.rig.name}'",
            path=log.path,
            field=f"rig.{log.entry.rig.name}.J_m",
            hint="add J_m [kg m^2] to the rig configuration in the manifest",
        )


# -- step 1: T_C and sigma_2 by the integral method ----------------------------------------
@dataclass
class IntegralResult:
    """T_C, sigma_2 from one position-control run (Eqs. 4.14-4.26)."""

    file: str
    direction: int
    Tc: float
    sigma2: float
    stderr: dict[str, float]
    rms: float  # residual of the window equations [N m s]
    windows: list[tuple[float, float]]
    segment: tuple[float, float]  # time span of the sliding part used [s]
    three_point: dict[str, float]  # Eqs. 4.24-4.26 with t0, t1, t2 spread over the segment
    tau: float
    t: np.ndarray = field(repr=False)
    v_raw: np.ndarray = field(repr=False)
    v_f: np.ndarray = field(repr=False)
    approximation: str = (
        "sliding friction T_fr = sgn(v) T_C + sigma_2 v (Eq. 4.18): the Stribeck term "
        "(T_S - T_C) exp(-(v/v_s)^2) and the bristle dynamics are neglected, so only the part "
        "of the run faster than a fraction of its peak speed is used; the filtered velocity "
        "enters only through J_m (w_j - w_i)."
    )


def coulomb_viscous_integral(
    log: Log,
    *,
    tau: float = 0.01,
    speed_fraction: float = 0.5,
    n_points: int = 25,
    slide_limit: float = 0.02,
) -> IntegralResult:
    """T_C and sigma_2 by least squares over windows of one square-wave-acceleration run.

    For every window [t_i, t_j] inside the sliding part (|v_f| >= ``speed_fraction`` of its
    peak, contiguous around the peak, spanning the accelerating and the decelerating half),
    Eq. 4.13 integrated over the window gives

        C_ij = int T dt - K_C int theta dt - J_m (v_f(t_j) - v_f(t_i))
             = s T_C (t_j - t_i) + sigma_2 (theta_j - theta_i),   s = direction of motion,

    one linear equation in (T_C, sigma_2). ``n_points`` grid points give up to
    n(n-1)/2 windows (those shorter than a tenth of the segment are dropped). The velocity is
    the backward difference of the position filtered by Eqs. 4.27-4.29 with ``tau``. A run
    whose fastest part moves less than ``slide_limit`` never left presliding and is refused.
    """
    _need_fixed(log, "the integral method")
    rig = log.entry.rig
    t, th, tq = log.t, log["position"], log["torque"]
    dt = log.dt
    v_raw = backward_difference(t, th)
    v_f = fb_average(v_raw, dt, tau)
    k_far = _farthest(th)
    s = 1 if th[k_far] >= th[0] else -1
    sv = v_f if s > 0 else -v_f  # s v_f, without a copy for s = 1
    k_pk = int(np.argmax(sv))
    peak = sv[k_pk]
    q = log.resolution.get("position", 0.0)
    if peak <= 0 or peak * (t[-1] - t[0]) < 20 * max(q, 1e-12):
        raise InputError(
            "position-control log without the motion the integral method needs",
            path=log.path,
            line=int(log.lines[0]),
            field="position",
            hint="the run must slide: raise the goal displacement or check the column",
        )
    thr = speed_fraction * peak
    ka = k_pk
    while ka > 0 and sv[ka - 1] >= thr:
        ka -= 1
    kb = k_pk
    while kb < len(t) - 1 and sv[kb + 1] >= thr:
        kb += 1
    if abs(th[kb] - th[ka]) < slide_limit:
        raise InputError(
            f"position-control log without sliding: its fastest part moves only "
            f"{abs(th[kb] - th[ka]):.3g} rad (presliding stays below {slide_limit:g} rad)",
            path=log.path,
            line=int(log.lines[ka]),
            field="position",
            hint="the integral method needs the motor to slide: raise the goal displacement",
        )
    if kb - ka < 10:
        raise InputError(
            f"the sliding part of the run has only {kb - ka + 1} samples",
            path=log.path,
            line=int(log.lines[ka]),
            hint="sample faster or slide longer",
        )
    grid = np.unique(np.linspace(ka, kb, n_points).round().astype(int))
    k0, k1, k2 = ka, (ka + k_pk) // 2, k_pk
    need = np.unique(np.r_[grid, k0, k1, k2])
    cT = _cumtrapz_at(t, tq, need)  # the trapezoid integrals at the indices used only
    cth = _cumtrapz_at(t, th, need)
    min_len = 0.1 * (t[kb] - t[ka])
    rows, rhs, wins = [], [], []
    for a_i, i in enumerate(grid):
        for j in grid[a_i + 1 :]:
            if t[j] - t[i] < min_len:
                continue
            c = (cT[j] - cT[i]) - rig.K_C * (cth[j] - cth[i]) - rig.J_m * (v_f[j] - v_f[i])
            rows.append([s * (t[j] - t[i]), th[j] - th[i]])
            rhs.append(c)
            wins.append((float(t[i]), float(t[j])))
    A, b = np.array(rows), np.array(rhs)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    res = b - A @ sol
    dof = max(len(b) - 2, 1)
    cov = np.linalg.inv(A.T @ A) * float(res @ res) / dof
    se = np.sqrt(np.diag(cov))

    def c_of(i, j):
        return (cT[j] - cT[i]) - rig.K_C * (cth[j] - cth[i]) - rig.J_m * (v_f[j] - v_f[i])

    # The thesis takes t0, t1, t2 in the accelerating part: across the peak the two
    # equations become nearly collinear (alpha ~ beta).
    c1, c2 = c_of(k0, k1), c_of(k0, k2)
    alpha = (th[k2] - th[k0]) / (th[k1] - th[k0])  # Eq. 4.23 (derived)
    beta = (t[k2] - t[k0]) / (t[k1] - t[k0])  # Eq. 4.24
    tc3 = s * (c2 - alpha * c1) / ((t[k2] - t[k0]) - alpha * (t[k1] - t[k0]))  # Eq. 4.25
    s23 = (c2 - beta * c1) / ((th[k2] - th[k0]) - beta * (th[k1] - th[k0]))  # Eq. 4.26
    return IntegralResult(
        file=str(log.path),
        direction=s,
        Tc=float(sol[0]),
        sigma2=float(sol[1]),
        stderr={"Tc": float(se[0]), "sigma2": float(se[1])},
        rms=float(math.sqrt(np.mean(res**2))),
        windows=wins,
        segment=(float(t[ka]), float(t[kb])),
        three_point={
            "t0": float(t[k0]),
            "t1": float(t[k1]),
            "t2": float(t[k2]),
            "Tc": float(tc3),
            "sigma2": float(s23),
        },
        tau=tau,
        t=_for_plot(t),
        v_raw=_for_plot(v_raw),
        v_f=_for_plot(v_f),
    )


#: Longest velocity trace a result keeps for its plot; longer logs keep every k-th sample.
PLOT_SAMPLES = 200_000


def _for_plot(x: np.ndarray) -> np.ndarray:
    if x.size <= PLOT_SAMPLES:
        return x
    return np.ascontiguousarray(x[:: -(-x.size // PLOT_SAMPLES)])  # a copy: frees the log's


def _farthest(x: np.ndarray) -> int:
    """``argmax(|x - x[0]|)`` from the extremes, without a full-length temporary."""
    k_hi, k_lo = int(np.argmax(x)), int(np.argmin(x))
    up, down = abs(x[k_hi] - x[0]), abs(x[k_lo] - x[0])
    if up != down:
        return k_hi if up > down else k_lo
    return min(k_hi, k_lo)


def _cumtrapz_at(t: np.ndarray, y: np.ndarray, idx: np.ndarray, block: int = 1 << 20):
    """Return the cumulative trapezoid of ``y`` over ``t``.

    The cumulative trapezoid ``[0, cumsum(0.5 (y[1:] + y[:-1]) diff(t))]`` at the sorted
    indices ``idx`` only (a dict index -> value): the same sequential sums, block by block.
    """
    out = {}
    want = [int(i) for i in idx]
    carry = 0.0
    w = 0
    while w < len(want) and want[w] == 0:
        out[0] = 0.0
        w += 1
    for s in range(0, t.size - 1, block):
        if w == len(want):
            break
        e = min(s + block, t.size - 1)
        inc = y[s + 1 : e + 1] + y[s:e]
        inc *= 0.5
        inc *= t[s + 1 : e + 1] - t[s:e]
        inc[0] += carry  # continue the running sum: the same additions in the same order
        c = np.cumsum(inc)
        while w < len(want) and want[w] <= e:
            out[want[w]] = float(c[want[w] - 1 - s])
            w += 1
        carry = float(c[-1])
    return out


# -- step 2: T_S at break-away ---------------------------------------------------------------
@dataclass
class BreakAwayResult:
    """T_S read at break-away."""

    file: str
    Ts: float
    t_break: float
    v_threshold: float
    approximation: str = (
        "break-away is the first sample where the causally filtered (Eq. 4.27) velocity "
        "exceeds v_b = max(5 encoder counts per sample, 5 % of the run's peak speed); T_S is "
        "the largest friction torque T - K_C theta (torque smoothed by the causal pass of Eq. "
        "4.27 with tau = 3 samples) up to that sample; the inertia torque J_m dv/dt before "
        "break-away is neglected."
    )


def static_breakaway(log: Log, *, tau: float = 0.01) -> BreakAwayResult:
    """T_S from the torque at break-away of a run that starts at rest (see ``approximation``)."""
    _need_fixed(log, "the break-away reading")
    rig = log.entry.rig
    t, th, tq = log.t, log["position"], log["torque"]
    dt = log.dt
    v_c = forward_pass(backward_difference(t, th), dt, tau)
    s = 1 if th[_farthest(th)] >= th[0] else -1
    q = log.resolution.get("position", 0.0)
    # max(s v_c) and the first s v_c > v_b, without the full-length product s * v_c
    vb = max(5 * q / dt, 0.05 * float(np.max(v_c) if s > 0 else -np.min(v_c)))
    over = np.flatnonzero(v_c > vb if s > 0 else v_c < -vb)
    del v_c
    if over.size == 0 or over[0] == 0:
        raise InputError(
            "no break-away from rest in this run",
            path=log.path,
            line=int(log.lines[0]),
            hint="the run must start at rest and then slide",
        )
    kb = int(over[0])
    # causal smoothing: an acausal pass would pull the peak down with the drop after it
    # the causal pass up to the break-away is the prefix of the pass over the whole log
    fr = forward_pass(tq[: kb + 1], dt, 3 * dt) - rig.K_C * th[: kb + 1]
    ts = float(np.max(s * fr))
    return BreakAwayResult(str(log.path), ts, float(t[kb]), float(vb))


# -- step 3: the constant-speed map --------------------------------------------------------
def stribeck_from_map(label: str, logs: list[Log]) -> StribeckFit:
    """Map points of the constant-speed logs of one rig/label and their Eq. 4.3 fit."""
    pts: list[MapPoint] = []
    for lg in logs:
        if not lg.entry.rig.free:
            raise InputError(
                "constant-speed runs are read as friction = torque only on a free axis "
                f"(K_C = 0); rig '{lg.entry.rig.name}' has K_C = {lg.entry.rig.K_C}",
                path=lg.path,
                field=f"rig.{lg.entry.rig.name}.K_C",
                hint="record the Stribeck curve with the load removed (Sec. 4.3.4 (2))",
            )
        pts.append(map_point(lg))
    return fit_stribeck(label, pts)


# -- step 4: sigma_0 from hysteresis -------------------------------------------------------
@dataclass
class HysteresisResult:
    """sigma_0 from one sine-torque log."""

    file: str
    frequency: float
    T0: float  # torque amplitude [N m] (least-squares sine fit)
    theta_pp: float  # peak-to-peak displacement [rad]
    z: float  # deflection amplitude theta_pp / 2 [rad]
    sigma0: float  # Eq. 4.32: 2 T0 / theta_pp
    sigma0_spring: float  # with the spring: 2 T0 / theta_pp - K_C
    sliding: bool
    peak_displacement: float
    t: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)
    torque: np.ndarray = field(repr=False)
    approximation: str = (
        "Eq. 4.32: sigma_0 ~ T/theta from the extreme displacements, "
        "sigma_0 = 2 T0 / (theta_max - theta_min): neglects the spring K_C theta (also shown "
        "corrected), the velocity terms (the bristle damping sigma_1 dz/dt is omega sigma_1 / "
        "sigma_0 of the stiffness term: 0.12 to 0.37 for axis B at 2 Hz), and z != theta (the "
        "|v| term of Eq. 4.5 lets z lag theta as T0 approaches T_S). The secant of "
        "T = sigma_0(z) z at z = theta_pp/2 is sigma_0(z) itself, so these points fit Eq. 4.33 "
        "directly."
    )


#: Above this many samples the sine fit accumulates its normal equations block by block.
_BIG = 1 << 20


def sine_coefficients(t: np.ndarray, tq: np.ndarray, f: float) -> tuple[float, float, float]:
    """Least-squares (a, b, c) of tq ~ a sin(2 pi f t) + b cos(2 pi f t) + c."""
    w = 2 * math.pi * f
    if len(t) <= _BIG:
        A = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
        c, *_ = np.linalg.lstsq(A, tq, rcond=None)
        return float(c[0]), float(c[1]), float(c[2])
    # A long log: the 3x3 normal equations, block by block (sin, cos and 1 are nearly
    # orthogonal over the many periods of such a log, so they are well conditioned).
    G, h = np.zeros((3, 3)), np.zeros(3)
    for s in range(0, len(t), _BIG):
        tb = t[s : s + _BIG]
        A = np.column_stack([np.sin(w * tb), np.cos(w * tb), np.ones_like(tb)])
        G += A.T @ A
        h += A.T @ tq[s : s + _BIG]
    c = np.linalg.solve(G, h)
    return float(c[0]), float(c[1]), float(c[2])


def _sine_amplitude(t, tq, f):
    a, b, _ = sine_coefficients(t, tq, f)
    return float(math.hypot(a, b))


def sine_frequency(log: Log) -> float:
    """Return the sine-torque log's frequency: declared in the manifest, else the FFT peak."""
    return log.entry.frequency or _estimate_frequency(log.t, log["torque"], log.dt)


def _estimate_frequency(t, tq, dt: float | None = None):
    n = len(t)
    # zero-padding to 8 n gives a short log a fine frequency grid; a long one has it already
    nfft = 8 * n if 8 * n <= 8 * _BIG else n
    spec = np.abs(np.fft.rfft(tq - np.mean(tq), n=nfft))
    freqs = np.fft.rfftfreq(nfft, d=float(np.median(np.diff(t))) if dt is None else dt)
    return float(freqs[int(np.argmax(spec[1:])) + 1])


def sigma0_hysteresis(
    log: Log, *, Ts: float | None = None, slide_limit: float = 0.02
) -> HysteresisResult:
    """sigma_0 of one sine-torque log (Eqs. 4.30-4.32).

    The amplitude T0 is the least-squares sine (at the declared or the FFT frequency) through
    the logged torque, so torque noise averages out; the displacement extremes are those of
    the last full period (of the whole log if it is shorter than 1.25 periods). The log
    counts as *sliding* (rolling behaviour D-D' of Fig. 4.20, no sigma_0) if its displacement
    amplitude exceeds
    ``slide_limit`` (presliding deflection is bounded by T_S / sigma_0, micro-radians to a few
    milliradians), or if T0 >= ``Ts`` when ``Ts`` is given.
    """
    t, th, tq = log.t, log["position"], log["torque"]
    f = sine_frequency(log)
    T0 = _sine_amplitude(t - t[0], tq, f)
    # The extremes of the last full loop: the first quarter period is the virgin curve from
    # z = 0, and near T_S the loop creeps from period to period.
    last = t >= t[-1] - 1.0 / f if t[-1] - t[0] >= 1.25 / f else np.ones_like(t, dtype=bool)
    pp = float(np.max(th[last]) - np.min(th[last]))
    q = log.resolution.get("position", 0.0)
    if pp <= q:
        raise UnusableLog(
            "the motion is below the encoder resolution: over the last period the position "
            f"changes by {pp:.3g} rad, at most one count ({q:.3g} rad)",
            path=log.path,
            line=int(log.lines[0]),
            field="position",
            hint="valid data at the resolution limit, but no sigma_0 from it: raise the "
            "amplitude or use a finer encoder",
        )
    z = pp / 2
    sliding = z > slide_limit or (Ts is not None and T0 >= Ts)
    return HysteresisResult(
        file=str(log.path),
        frequency=f,
        T0=T0,
        theta_pp=pp,
        z=z,
        sigma0=2 * T0 / pp,
        sigma0_spring=2 * T0 / pp - log.entry.rig.K_C,
        sliding=bool(sliding),
        peak_displacement=float(np.max(np.abs(th - th[0]))),
        # for the loop plot; a long log keeps its last period (the loop measured)
        t=_for_plot(t if t.size <= PLOT_SAMPLES else t[last]),
        theta=_for_plot(th if t.size <= PLOT_SAMPLES else th[last]),
        torque=_for_plot(tq if t.size <= PLOT_SAMPLES else tq[last]),
    )


def sigma0_z(z, k1, k2, k3):
    """Eq. 4.33: sigma_0(z) = k1 + k2 exp(-(z/k3)^2)."""
    return k1 + k2 * np.exp(-((np.asarray(z, dtype=float) / k3) ** 2))


@dataclass
class Sigma0Fit:
    """Eq. 4.33 fitted to (z, sigma_0) points."""

    k1: float
    k2: float
    k3: float
    stderr: dict[str, float]
    rms: float
    z: np.ndarray
    sigma0: np.ndarray

    def to_json(self) -> dict:
        """JSON-safe summary."""
        return {
            "k1": self.k1,
            "k2": self.k2,
            "k3": self.k3,
            "stderr": self.stderr,
            "rms": self.rms,
            "points": [[float(a), float(b)] for a, b in zip(self.z, self.sigma0, strict=True)],
        }


def fit_sigma0_z(z, s0) -> Sigma0Fit:
    """Least squares of Eq. 4.33 on (z, sigma_0) points (relative residuals, k >= 0).

    Relative residuals weight every amplitude alike (the table spans 2-10 N m/rad); several
    starts of k3 across the z range, best kept.
    """
    z = np.abs(np.asarray(z, dtype=float))
    s0 = np.asarray(s0, dtype=float)
    if z.size < 3:
        raise InputError(
            f"{z.size} sigma_0 points; Eq. 4.33 has 3 coefficients",
            hint="log sine tests at 3 or more amplitudes below T_S",
        )

    def resid(p):
        return sigma0_z(z, p[0], p[1], math.exp(p[2])) / s0 - 1.0

    best = None
    lo = max(float(z.min()) * 0.1, 1e-9)
    hi = float(z.max()) * 10
    for k30 in np.geomspace(float(z.min()), float(z.max()), 6):
        r = least_squares(
            resid,
            [float(s0.min()), float(s0.max() - s0.min()), math.log(k30)],
            bounds=([0.0, 0.0, math.log(lo)], [np.inf, np.inf, math.log(hi)]),
        )
        if best is None or r.cost < best.cost:
            best = r
    k1, k2, lk3 = best.x
    k3 = math.exp(lk3)
    dof = max(z.size - 3, 1)
    s2 = float(best.fun @ best.fun) / dof
    try:
        cov = np.linalg.pinv(best.jac.T @ best.jac) * s2
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(3, np.nan)
    return Sigma0Fit(
        float(k1),
        float(k2),
        float(k3),
        {"k1": float(se[0]), "k2": float(se[1]), "k3": float(se[2] * k3)},
        float(math.sqrt(np.mean((sigma0_z(z, k1, k2, k3) - s0) ** 2))),
        z,
        s0,
    )


# -- step 5: sigma_1 from the step response ------------------------------------------------
@dataclass
class StepResult:
    """sigma_1 (and the response's sigma_0, zeta, omega) from one step-torque log."""

    file: str
    amplitude: float  # [N m]
    t_step: float
    k: float  # fitted stiffness sigma_0 + K_C [N m/rad]
    c: float  # fitted damping sigma_1 + sigma_2 [N m s/rad]
    sigma0: float  # k - K_C
    sigma1: float  # Eq. 4.36 with the spring: c - sigma_2
    sigma1_thesis: float  # Eq. 4.36 as printed: 2 zeta sqrt(k J) - sigma_2 (same c)
    zeta: float
    omega: float
    rms: float
    t: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)
    fitted: np.ndarray = field(repr=False)
    approximation: str = (
        "linearized stiction, Eq. 4.10/4.34: J_m theta'' + (sigma_1 + sigma_2) theta' + "
        "(sigma_0 + K_C) theta = T with sigma_0 constant and z = theta; valid while the step "
        "stays well below T_S. J_m is taken from the rig (not fitted): with it the fit finds "
        "sigma_0 from the final displacement and sigma_1 + sigma_2 from the rise time."
    )


def sigma1_step(log: Log, *, sigma2: float) -> StepResult:
    """sigma_1 by least squares of the second-order step response to a step-torque log."""
    _need_fixed(log, "the step-response fit")
    rig = log.entry.rig
    J = rig.J_m
    t, th, tq = log.t, log["position"], log["torque"]
    base = float(np.median(tq[: max(3, len(tq) // 50)]))
    late = float(np.median(tq[len(tq) // 2 :]))
    jump = late - base
    on = np.nonzero(np.sign(jump) * (tq - base) > 0.5 * abs(jump))[0]
    if on.size == 0 or on[0] < 2 or abs(jump) <= 3 * float(np.std(tq[: max(3, len(tq) // 50)])):
        raise InputError(
            "no torque step found (the log must start at zero torque, then step)",
            path=log.path,
            line=int(log.lines[0]),
            field="torque",
            hint="log a few samples before the step",
        )
    k_on = int(on[0])
    if float(np.std(tq[k_on:])) > 0.25 * abs(jump):
        raise InputError(
            "no torque step found: after its first crossing the torque does not stay at a "
            f"level (spread {np.std(tq[k_on:]):.3g} N m against a jump of {abs(jump):.3g} N m)",
            path=log.path,
            line=int(log.lines[k_on]),
            field="torque",
            hint="a step_torque log holds one constant torque after the step",
        )
    t_s = float(t[k_on] - 0.5 * log.dt)  # the step happened within the sample period before
    amp = float(np.mean(tq[k_on:]) - base)
    th0 = float(np.mean(th[:k_on]))
    y = th - th0
    final = float(np.mean(y[-max(5, len(y) // 10) :]))
    if abs(final) <= 2 * log.resolution.get("position", 0.0):
        # valid data at the resolution limit: skipped with a warning (refused in strict mode)
        raise UnusableLog(
            "the step response moves less than two encoder counts",
            path=log.path,
            line=int(log.lines[k_on]),
            field="position",
            hint="valid data at the resolution limit, but no sigma_1 from it: raise the step "
            "amplitude (still below T_S) or use a finer encoder",
        )
    k0 = amp / final
    # initial damping guess: 63 % rise time of a first-order response, c = k tau
    k63 = int(np.argmax(np.abs(y) >= 0.63 * abs(final)))
    c0 = max(k0 * max(t[k63] - t_s, log.dt), 2 * math.sqrt(k0 * J) * 0.2)

    def resid(p):
        k, c, ts = math.exp(p[0]), math.exp(p[1]), p[2]
        return (step_response(t - ts, amp, J, c, k) - y) / abs(final)

    r = least_squares(
        resid,
        [math.log(k0), math.log(c0), t_s],
        bounds=([-np.inf, -np.inf, t_s - log.dt], [np.inf, np.inf, t_s + log.dt]),
    )
    k, c = math.exp(r.x[0]), math.exp(r.x[1])
    fit = step_response(t - r.x[2], amp, J, c, k)
    omega = math.sqrt(k / J)
    zeta = c / (2 * math.sqrt(k * J))
    return StepResult(
        file=str(log.path),
        amplitude=amp,
        t_step=float(r.x[2]),
        k=k,
        c=c,
        sigma0=k - rig.K_C,
        sigma1=c - sigma2,
        sigma1_thesis=2 * zeta * math.sqrt(k * J) - sigma2,
        zeta=zeta,
        omega=omega,
        rms=float(math.sqrt(np.mean((fit - y) ** 2))),
        t=t,
        theta=y,
        fitted=fit,
    )


# -- start-stop transients -----------------------------------------------------------------
@dataclass
class StartStopResult:
    """Break-away in the starts of a start-stop log, where the sampling resolves it."""

    file: str
    starts: list[dict]
    approximation: str = (
        "a start is a rise of |v| from below 5 % to above 50 % of the following plateau; it "
        "is resolved if it takes at least 3 samples, and then T_S is the largest |T| during "
        "the rise (inertia torque neglected); otherwise only the sample period is reported."
    )


def start_stop_breakaway(log: Log) -> StartStopResult:
    """Find the starts of a start-stop log and read break-away where it is resolved."""
    t, tq = log.t, log["torque"]
    v = log["velocity"] if log.has("velocity") else backward_difference(t, log["position"])
    vmax = float(np.max(np.abs(v)))
    starts = []
    rest = np.abs(v) < 0.05 * vmax
    k = 1
    while k < len(v):
        if rest[k - 1] and not rest[k]:
            j = k
            while j < len(v) - 1 and abs(v[j]) < 0.5 * vmax:
                j += 1
            plateau = float(np.median(v[j : j + 10]))
            n_rise = j - k + 1
            entry = {
                "t": float(t[k]),
                "line": int(log.lines[k]),
                "plateau": plateau,
                "samples": int(n_rise),
                "dt": log.dt,
                "resolved": bool(n_rise >= 3),
            }
            if n_rise >= 3:
                entry["Ts"] = float(np.max(np.abs(tq[k - 1 : j + 1])))
            starts.append(entry)
            k = j + 1
        else:
            k += 1
    return StartStopResult(str(log.path), starts)
