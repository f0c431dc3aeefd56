"""Inverse dynamic identification model (IDIM): start values from the data, no hand start.

The torque balance of a rigid axis (or of the fixed-load rig with its known spring) is linear
in the parameters once the sign of the velocity is known (the IDIM of robot identification,
Gautier, Khalil and others; sign convention of the issue 16 notes):

    F - K_C x = M x'' + F_v x' + F_c sgn(x') + OF        (one rig; M, OF per rig)

IDIM-LS
    Position is low-passed by a zero-phase Butterworth filter (``scipy.signal.filtfilt``,
    order 4, cut-off ``cutoff``) and differentiated twice by central differences; the force
    goes through the same filter (parallel filtering keeps the equation consistent). Samples
    near zero velocity (|x'| below ``v_min``, where stiction and presliding break the sgn
    model), within two filter lengths 2 / ``cutoff`` of them (the filter spreads the stick's
    mismatch that far: a bias, mostly of the mass, if it reaches the rows used) and near the
    log's ends (filter transients) are left out; the rest is solved by linear least squares.

IDIM-IV
    In closed loop the drive reacts to the encoder's noise, so the measured force and the
    regressor built from the same noisy position are correlated and IDIM-LS is biased
    (errors in variables; on the mass most). IDIM-IV replaces the regressor by instruments
    built from the model simulated in closed loop with the previous estimate (Gautier,
    Janot, Vandanjon, "A new closed-loop output error method for parameter identification of
    robot dynamics", IEEE TCST 21(2), 2013; Janot, Vandanjon, Gautier, "A generic
    instrumental variable approach for industrial robot identification", IEEE TCST 22(1),
    2014): Z (instruments) from the noise-free simulation, beta = (Z^T W)^-1 Z^T y, iterated
    to convergence. The loop gains are not declared: the drive's control law is fitted from
    the logged reference, position and force first (linear least squares of
    F = a1 (r - x) + a2 v_m + a3 int(r - x) + a4 (x - x0) + a5 dr/dt + a6, which holds every
    P/PI cascade and PID with a backward-difference velocity), and the closed loop is then
    simulated with the logged reference, the fitted law and the current estimate (the
    simulation with the logged reference and the estimated loop; no prediction-error fit of
    the loop gains to the position). It needs the reference (``position_ref``) in the log.

Standard errors: heteroscedasticity and autocorrelation consistent (Newey-West, Bartlett
weights, lag 3 x the filter's correlation length fs/cutoff), for LS (W^T W)^-1 S (W^T W)^-1
and IV (Z^T W)^-1 S_Z (W^T Z)^-1, because filtered residuals are correlated.

Stribeck: a column sgn(v) exp(-(v/v_s)^2) is tried over a grid of v_s inside the velocity
range; when its coefficient T_S - T_C is not positive at 3 standard errors the data show no
Stribeck drop and the start values are T_S = T_C, v_s = the lowest speed used (the drop, if
any, lies below the data), flagged not determined.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, filtfilt

from ..models.errors import InputError

__all__ = [
    "IdimResult",
    "idim_ls",
    "idim_iv",
    "fit_control_law",
    "start_values",
    "derivatives",
]

_ORDER = 4
#: Samples within _REACH / cutoff of a slow one (|v| <= v_min) are left out. The friction of
#: a reversal is not F_c sgn(v) (the axis sticks: anything in [-F_c, F_c]), and the zero-phase
#: filter carries that mismatch, a step of up to 2 F_c, into its neighbours: the filtfilt step
#: response of the order-4 Butterworth is still 2 % off beyond 1 / cutoff, 0.16 % beyond
#: 2 / cutoff and 0.012 % beyond 3 / cutoff. The mismatch there lines up with the reversal's
#: acceleration and velocity, so it is a bias, of the same sign in every log of one
#: trajectory, not noise: with 1 / cutoff the rotary test axis's inertia came out +0.024 %
#: (+1.0 SE) and the linear axis's F_v +0.05 % (+0.65 SE) even from a noise-free force;
#: with 2 / cutoff -0.004 % (-0.19 SE) and +0.003 % (+0.03 SE). The price: 14 % of the rows,
#: standard errors up 3-9 % on the mass and offset and 20-25 % on F_v and F_c.
_REACH = 2.0


def derivatives(x: np.ndarray, dt: float, cutoff: float) -> tuple[np.ndarray, ...]:
    """Zero-phase low-passed position and its first two derivatives.

    Fourth-order central differences (relative error (w dt)^4 / 30 and / 90): the plain
    second difference's (w dt)^2 / 12 is 0.8 % at a 50 Hz cut-off and 1 kHz, and an error on
    the acceleration goes one for one into the mass. The two samples at each end take
    second-order differences (they lie in the filter's edge, which the fit leaves out).
    """
    b, a = butter(_ORDER, cutoff * 2 * dt)
    xf = filtfilt(b, a, x)
    v = np.gradient(xf, dt)
    acc = np.gradient(v, dt)
    if xf.size >= 5:
        m2, m1, p1, p2 = xf[:-4], xf[1:-3], xf[3:-1], xf[4:]
        c = xf[2:-2]
        v[2:-2] = (m2 - 8 * m1 + 8 * p1 - p2) / (12 * dt)
        acc[2:-2] = (-m2 + 16 * m1 - 30 * c + 16 * p1 - p2) / (12 * dt * dt)
    return xf, v, acc


def _lowpass(y: np.ndarray, dt: float, cutoff: float) -> np.ndarray:
    b, a = butter(_ORDER, cutoff * 2 * dt)
    return filtfilt(b, a, y)


@dataclass
class IdimResult:
    """One IDIM solve: parameter names, estimates, covariance and what it used."""

    method: str
    names: list[str]
    beta: np.ndarray
    cov: np.ndarray
    n: int
    residual_rms: float
    cutoff: float
    v_min: float
    iterations: int = 0
    delay: float = 0.0
    failed: str | None = None
    stribeck: dict | None = None
    notes: list[str] = field(default_factory=list)
    control_law: dict | None = None

    @property
    def se(self) -> np.ndarray:
        """Standard errors."""
        return np.sqrt(np.diag(self.cov))

    def value(self, name: str) -> float:
        """Estimate of ``name``."""
        return float(self.beta[self.names.index(name)])

    def stderr(self, name: str) -> float:
        """Return the standard error of ``name``."""
        return float(self.se[self.names.index(name)])

    def to_json(self) -> dict:
        """JSON-ready summary."""
        return {
            "method": self.method,
            "estimates": {n: float(b) for n, b in zip(self.names, self.beta, strict=True)},
            "stderr": {n: float(s) for n, s in zip(self.names, self.se, strict=True)},
            "samples": self.n,
            "residual_rms": self.residual_rms,
            "cutoff_hz": self.cutoff,
            "v_min": self.v_min,
            "iterations": self.iterations,
            "force_delay_s": self.delay,
            "failed": self.failed,
            "stribeck": self.stribeck,
            "notes": list(self.notes),
        }


@dataclass
class _Segment:
    """One log prepared for the IDIM: filtered signals and the rows it contributes."""

    rig: str
    dt: float
    x: np.ndarray  # measured position
    force: np.ndarray  # measured force (K_C x not removed)
    k_c: float
    ref: np.ndarray | None
    cascade: object | None = None  # a declared CascadeSpec ([rig.NAME.loop] type = "p-pi")
    j_declared: float | None = None  # the manifest's J_m of the rig
    xf: np.ndarray = None  # type: ignore[assignment]
    v: np.ndarray = None  # type: ignore[assignment]
    a: np.ndarray = None  # type: ignore[assignment]
    y: np.ndarray = None  # type: ignore[assignment]
    rows: np.ndarray = None  # type: ignore[assignment]
    sgn: np.ndarray = None  # type: ignore[assignment]
    ff: np.ndarray = None  # type: ignore[assignment]

    def shift(self, delay: float) -> None:
        """Observation y with the filtered force taken ``delay`` seconds later."""
        n = self.ff.size
        t = np.arange(n) * self.dt
        self.y = np.interp(t + delay, t, self.ff) - self.k_c * self.xf


def _prepare(seg: _Segment, cutoff: float, v_min: float) -> None:
    seg.xf, seg.v, seg.a = derivatives(seg.x, seg.dt, cutoff)
    seg.ff = _lowpass(seg.force, seg.dt, cutoff)
    seg.y = seg.ff - seg.k_c * seg.xf
    # parallel filtering: the sgn(v) column goes through the filter the force went through
    # (the filtered force's Coulomb step at a reversal is smeared over ~1/cutoff; an
    # unfiltered sgn column there would trade F_c against F_v)
    seg.sgn = _lowpass(np.sign(seg.v), seg.dt, cutoff)
    edge = int(math.ceil(3.0 / (cutoff * seg.dt)))  # filter transients at both ends
    # near a reversal the axis may stick (friction anywhere in [-F_c, F_c], not F_c sgn v),
    # and the filter spreads that mismatch over its impulse response: samples within
    # _REACH / cutoff of a slow one are left out, not only the slow ones (see _REACH)
    slow = np.abs(seg.v) <= v_min
    reach = int(math.ceil(_REACH / (cutoff * seg.dt)))
    near = np.convolve(slow.astype(float), np.ones(2 * reach + 1), mode="same") > 0
    keep = ~near
    keep[:edge] = False
    keep[-edge:] = False
    seg.rows = np.flatnonzero(keep)


def _columns(segs: Sequence[_Segment], rigs: list[str], stribeck_vs: float | None = None):
    """Regressor W, observation y, and names: M_rig, Fv, Fc, OF_rig (+ dS)."""
    names = [f"M[{r}]" for r in rigs] + ["Fv", "Fc"] + [f"OF[{r}]" for r in rigs]
    if stribeck_vs is not None:
        names.append("dS")
    blocks, ys = [], []
    for s in segs:
        k = s.rows
        v = s.v[k]
        w = np.zeros((k.size, len(names)))
        j = rigs.index(s.rig)
        w[:, j] = s.a[k]
        w[:, len(rigs)] = v
        w[:, len(rigs) + 1] = s.sgn[k]
        w[:, len(rigs) + 2 + j] = 1.0
        if stribeck_vs is not None:
            w[:, -1] = np.sign(v) * np.exp(-((v / stribeck_vs) ** 2))
        blocks.append(w)
        ys.append(s.y[k])
    return np.vstack(blocks), np.concatenate(ys), names


def _hac(z: np.ndarray, e: np.ndarray, lag: int) -> np.ndarray:
    """Newey-West long-run covariance of the scores z_k e_k (Bartlett weights)."""
    g = z * e[:, None]
    s = g.T @ g
    for ell in range(1, lag + 1):
        w = 1.0 - ell / (lag + 1.0)
        c = g[ell:].T @ g[:-ell]
        s += w * (c + c.T)
    return s


def _solve(w, y, z, lag):
    """Beta = (Z^T W)^-1 Z^T y (Z = W: least squares) with the HAC covariance."""
    scale = np.linalg.norm(w, axis=0)
    scale[scale == 0] = 1.0
    ws, zs = w / scale, z / scale
    a = zs.T @ ws
    beta_s = np.linalg.solve(a, zs.T @ y)
    e = y - ws @ beta_s
    ainv = np.linalg.inv(a)
    cov_s = ainv @ _hac(zs, e, lag) @ ainv.T
    return beta_s / scale, cov_s / np.outer(scale, scale), e


def _defaults(segs, cutoff, v_min):
    dt = float(np.median([s.dt for s in segs]))
    if cutoff is None:
        cutoff = min(50.0, 0.05 / dt)  # 50 Hz at 1 kHz: 10x the excitation, 1/10 of Nyquist
    if v_min is None:
        q = min(_quantum(s.x) for s in segs)
        vmax = max(np.percentile(np.abs(np.gradient(s.x, s.dt)), 99) for s in segs)
        v_min = max(5 * q / dt, 0.03 * vmax)
    return cutoff, v_min


def _quantum(x: np.ndarray) -> float:
    d = np.abs(np.diff(x))
    d = d[d > 1e-15 * max(np.max(np.abs(x)), 1e-300)]
    return float(np.min(d)) if d.size else 0.0


def _lag(segs, cutoff) -> int:
    dt = float(np.median([s.dt for s in segs]))
    return int(math.ceil(3.0 / (cutoff * dt)))


def idim_ls(
    segs: Sequence[_Segment], *, cutoff=None, v_min=None, stribeck=True, delay=None
) -> IdimResult:
    """IDIM-LS over prepared log segments (see the module docstring)."""
    cutoff, v_min = _defaults(segs, cutoff, v_min)
    for s in segs:
        _prepare(s, cutoff, v_min)
    rigs = sorted({s.rig for s in segs})
    w, y, names = _columns(segs, rigs)
    if y.size < 10 * len(names):
        raise InputError(
            f"the IDIM has {y.size} usable samples (|v| > {v_min:.3g}) for {len(names)} parameters",
            hint="log longer runs that move in both directions",
        )
    w, y, names, keep = _drop_empty(w, y, names)
    lag = _lag(segs, cutoff)
    fitted = delay is None
    delay = _fit_delay(segs, rigs, lag) if fitted else float(delay)
    for s in segs:
        s.shift(delay)
    w, y, names = _columns(segs, rigs)
    w, y, names, _ = _drop_empty(w, y, names)
    beta, cov, e = _solve(w, y, w, lag)
    if fitted and delay != 0.0:
        # the fitted alignment is a parameter too: its uncertainty (correlated with the mass,
        # d y / d delay ~ F_v x'') enters the covariance through the linearized column
        d = _delay_column(segs)
        _, cov_aug, _ = _solve(np.column_stack([w, d]), y, np.column_stack([w, d]), lag)
        cov = cov_aug[:-1, :-1]
    rms = float(np.sqrt(np.mean(e**2)))
    res = IdimResult("IDIM-LS", names, beta, cov, y.size, rms, cutoff, v_min)
    res.delay = delay
    res.notes.extend(keep)
    res.notes.append(
        f"force-to-position alignment: the force taken {delay * 1e3:+.3f} ms later (fitted; "
        "0 where the logs do not determine it)"
    )
    if stribeck:
        _stribeck(res, segs, rigs, lag)
    return res


def _delay_column(segs) -> np.ndarray:
    """-d y / d delay at the used rows: minus the time derivative of the shifted force."""
    cols = []
    for s in segs:
        ff = s.y + s.k_c * s.xf
        cols.append(-np.gradient(ff, s.dt)[s.rows])
    return np.concatenate(cols)


def _fit_delay(segs, rigs, lag) -> float:
    """Return the time shift of the force against the position that minimizes the LS residual.

    A drive logs its force at the sample instant while the force acting around it is held
    or lagging (zero-order hold, current loop): half a sample of misalignment looks like
    F_v x 0.5 dt of extra mass. The shift is searched over +-1.5 samples (a fraction of a
    sample: linear interpolation of the filtered force, smooth at the cut-off) and refined
    by a parabola through the best three.
    """
    dt = float(np.median([s.dt for s in segs]))
    grid = np.linspace(-1.5 * dt, 1.5 * dt, 31)
    sse = []
    for d in grid:
        for s in segs:
            s.shift(d)
        w, y, _ = _columns(segs, rigs)
        beta, *_ = np.linalg.lstsq(w, y, rcond=None)
        e = y - w @ beta
        sse.append(float(e @ e))
    i = int(np.argmin(sse))
    if 0 < i < grid.size - 1:
        a, b, c = sse[i - 1], sse[i], sse[i + 1]
        den = a - 2 * b + c
        if den > 0:
            return float(grid[i] + 0.5 * (a - c) / den * (grid[1] - grid[0]))
    # a minimum on the edge of +-1.5 samples is no alignment of a held force: the logs do
    # not determine it (e.g. little acceleration), and none is applied
    return 0.0


def _drop_empty(w, y, names):
    """Columns the data cannot see (a rig without acceleration: no mass) are left out."""
    notes = []
    norms = np.linalg.norm(w, axis=0)
    ok = norms > 1e-9 * np.max(norms)
    for n, good in zip(names, ok, strict=True):
        if not good:
            notes.append(f"{n} not determined: no excitation in the logs")
    return w[:, ok], y, [n for n, g in zip(names, ok, strict=True) if g], notes


def _stribeck(res: IdimResult, segs, rigs, lag) -> None:
    """Try a Stribeck drop column over a grid of v_s; record the verdict in ``res``."""
    speeds = np.concatenate([np.abs(s.v[s.rows]) for s in segs])
    lo, hi = max(res.v_min, np.percentile(speeds, 1)), np.percentile(speeds, 50)
    best = None
    if hi > 1.5 * lo:
        for vs in np.geomspace(lo, hi, 16):
            w, y, names = _columns(segs, rigs, stribeck_vs=vs)
            w, y, names, _ = _drop_empty(w, y, names)
            beta, cov, e = _solve(w, y, w, lag)
            sse = float(e @ e)
            if best is None or sse < best[0]:
                fit = {n: float(b) for n, b in zip(names, beta, strict=True)}
                best = (sse, vs, beta[-1], math.sqrt(cov[-1, -1]), fit)
    res.stribeck = None
    if best is not None and best[2] > 3 * best[3]:
        res.stribeck = {
            "vs": float(best[1]),
            "Ts_minus_Tc": float(best[2]),
            "se": float(best[3]),
            "estimates": best[4],  # every parameter of the fit with the drop
        }
        res.notes.append(
            f"Stribeck drop seen: T_S - T_C = {best[2]:.4g} +- {best[3]:.2g} at v_s = {best[1]:.4g}"
        )
    else:
        res.notes.append(
            "no Stribeck drop in the data (T_S - T_C not positive at 3 SE): start T_S = T_C, "
            f"v_s = {res.v_min:.4g} (the lowest speed used), not determined"
        )


# -- the drive's control law and the closed-loop simulation ------------------------------------
def fit_control_law(seg: _Segment) -> dict:
    """Least-squares fit of the drive's linear control law from r, x_m and F (see module)."""
    if seg.ref is None:
        raise InputError("IDIM-IV needs the logged position reference", field="position_ref")
    dt, x, r, f = seg.dt, seg.x, seg.ref, seg.force
    phi = _law_regressors(x, r, dt)
    coef, *_ = np.linalg.lstsq(phi, f, rcond=None)
    e = f - phi @ coef
    return {
        "coef": coef,
        "rms": float(np.sqrt(np.mean(e**2))),
        "rel_rms": float(np.sqrt(np.mean(e**2)) / np.sqrt(np.mean(f**2))),
    }


def _law_regressors(x, r, dt):
    vm = np.concatenate([[0.0], np.diff(x) / dt])
    err = r - x
    # the integral up to the previous sample (the drive integrates after applying)
    ierr = np.concatenate([[0.0], np.cumsum(err)[:-1]]) * dt
    dr = np.concatenate([[0.0], np.diff(r) / dt])
    return np.column_stack([err, vm, ierr, x - x[0], dr, np.ones_like(x)])


def _simulate(seg: _Segment, law: dict, m, fv, fc, of) -> np.ndarray:
    """Return the axis with the estimate under the fitted law, driven by the logged reference.

    Exact zero-order-hold steps of m v' = F - OF - F_c s - F_v v (s = sgn(v) constant in a
    step; at a zero crossing the body sticks while |F - OF - K_C x| <= F_c, else it slips the
    other way), no quantization, no noise: the noise-free positions of the instruments.
    """
    c = law["coef"]
    dt, r = seg.dt, seg.ref
    n = r.size
    x = np.empty(n)
    xk, vk = float(seg.x[0]), 0.0
    x0 = xk
    ierr, xprev = 0.0, xk
    lam = max(fv, 0.0) / m
    kc = seg.k_c
    for k in range(n):
        x[k] = xk
        vm = (xk - xprev) / dt if k else 0.0
        err = r[k] - xk
        drk = (r[k] - r[k - 1]) / dt if k else 0.0
        f = c[0] * err + c[1] * vm + c[2] * ierr + c[3] * (xk - x0) + c[4] * drk + c[5]
        ierr += err * dt
        xprev = xk
        xk, vk = _zoh(xk, vk, f - of - kc * xk, m, lam, fc, dt)
    return x


def _declared_law(seg: _Segment) -> dict:
    """Return the declared cascade, its integrator started at the held force.

    The declared cascade: its integrator's start is the force the drive held at rest (the
    mean logged force over the first 10 ms, the axis still on its reference).
    """
    if seg.ref is None:
        raise InputError("IDIM-IV needs the logged position reference", field="position_ref")
    k = max(1, int(round(0.01 / seg.dt)))
    return {"cascade": seg.cascade, "f0": float(np.mean(seg.force[:k])), "rel_rms": 0.0}


def _simulate_cascade(seg: _Segment, law: dict, m, fv, fc, of) -> np.ndarray:
    """Return the axis with the estimate under the declared P/PI cascade.

    The axis with the estimate under the declared P/PI cascade (see
    :class:`servoforge.identify.manifest.CascadeSpec`), driven by the logged reference.
    """
    c = law["cascade"]
    dt, r = seg.dt, seg.ref
    n = r.size
    x = np.empty(n)
    xk, vk = float(seg.x[0]), 0.0
    integ = law["f0"] * c.ti / c.kv
    xprev, vf = xk, 0.0
    a_f = 0.0 if c.tf <= 0 else math.exp(-dt / c.tf)
    lam = max(fv, 0.0) / m
    for k in range(n):
        x[k] = xk
        vm = (xk - xprev) / dt if k else 0.0
        vf = a_f * vf + (1 - a_f) * vm
        xprev = xk
        drk = (r[k] - r[k - 1]) / dt if k else 0.0
        e = c.kp * (r[k] - xk) + c.kff * drk - vf
        f = c.kv * e + c.kv / c.ti * integ
        integ += e * dt
        xk, vk = _zoh(xk, vk, f - of - seg.k_c * xk, m, lam, fc, dt)
    return x


def _zoh(x, v, fnet, m, lam, fc, dt):
    """One held-force step with Coulomb friction (sticks at a zero crossing if it can)."""
    t_left = dt
    for _ in range(3):
        if v == 0.0:
            if abs(fnet) <= fc:
                return x, 0.0
            s = math.copysign(1.0, fnet)
        else:
            s = math.copysign(1.0, v)
        acc0 = (fnet - fc * s) / m
        if lam > 0:
            vinf = acc0 / lam
            decay = math.exp(-lam * t_left)
            v1 = vinf + (v - vinf) * decay
            x1 = x + vinf * t_left + (v - vinf) * (-math.expm1(-lam * t_left)) / lam
        else:
            vinf = None
            v1 = v + acc0 * t_left
            x1 = x + v * t_left + 0.5 * acc0 * t_left**2
        if v1 * s >= 0:
            return x1, v1
        # crosses zero: find the time, stop there, and go on from rest
        if lam > 0:
            tc = -math.log(vinf / (vinf - v)) / lam
            xc = x + vinf * tc + (v - vinf) * (-math.expm1(-lam * tc)) / lam
        else:
            tc = -v / acc0
            xc = x + v * tc + 0.5 * acc0 * tc**2
        x, v, t_left = xc, 0.0, t_left - tc
    return x, v


def idim_iv(
    segs: Sequence[_Segment],
    *,
    cutoff=None,
    v_min=None,
    max_iterations: int = 20,
    tol: float = 1e-5,
) -> tuple[IdimResult, IdimResult]:
    """IDIM-IV (see the module docstring); returns (the LS start, the IV result)."""
    ls = idim_ls(segs, cutoff=cutoff, v_min=v_min, stribeck=False)
    rigs = sorted({s.rig for s in segs})
    laws = [fit_control_law(s) if s.cascade is None else _declared_law(s) for s in segs]
    w, y, names = _columns(segs, rigs)
    w, y, names, _ = _drop_empty(w, y, names)
    lag = _lag(segs, ls.cutoff)
    beta = ls.beta.copy()
    cov, e = ls.cov, y - w @ beta
    it, failed, converged = 0, None, False
    for it in range(1, max_iterations + 1):
        zs = []
        for s, law in zip(segs, laws, strict=True):
            p = _params_for(beta, names, s.rig)
            with np.errstate(all="ignore"):
                xs = _simulate(s, law, *p) if s.cascade is None else _simulate_cascade(s, law, *p)
            if not np.all(np.isfinite(xs)) or np.max(np.abs(xs)) > 1e3 * np.ptp(s.x) + 1:
                failed = (
                    f"the closed loop simulated with the estimate of iteration {it - 1} "
                    "diverges (the estimate is too far off for the fitted control law)"
                )
                break
            _, vs, accs = derivatives(xs, s.dt, ls.cutoff)
            sgn = _lowpass(np.sign(vs), s.dt, ls.cutoff)
            k = s.rows
            z = np.zeros((k.size, len(names)))
            for j, n in enumerate(names):
                z[:, j] = _instrument(n, s.rig, accs[k], vs[k], sgn[k])
            zs.append(z)
        if failed:
            break
        z = np.vstack(zs)
        new, cov_new, e_new = _solve(w, y, z, lag)
        if ls.delay != 0.0:  # the alignment's uncertainty, as in IDIM-LS
            d = _delay_column(segs)
            _, cov_aug, _ = _solve(np.column_stack([w, d]), y, np.column_stack([z, d]), lag)
            cov_new = cov_aug[:-1, :-1]
        if not np.all(np.isfinite(new)):
            failed = f"iteration {it}: singular instrument matrix"
            break
        step = np.max(np.abs(new - beta) / np.maximum(np.abs(new), 1e-300))
        beta, cov, e = new, cov_new, e_new
        if step < tol:
            converged = True
            break
    iv = IdimResult(
        "IDIM-IV",
        names,
        beta,
        cov,
        y.size,
        float(np.sqrt(np.mean(e**2))),
        ls.cutoff,
        ls.v_min,
        iterations=it,
        delay=ls.delay,
        control_law={"rel_rms": [law["rel_rms"] for law in laws]},
    )
    iv.notes.extend(ls.notes)
    iv.failed = failed or (None if converged else f"not converged in {it} iterations")
    if iv.failed:
        iv.notes.append(f"IDIM-IV failed: {iv.failed}; the last finite estimate is kept")
    declared = all(s.cascade is not None for s in segs)
    how = (
        "the declared p-pi cascade"
        if declared
        else f"the fitted control law (relative RMS residual "
        f"{max(law['rel_rms'] for law in laws):.3g})"
    )
    iv.notes.append(
        f"instruments: the closed loop simulated with the logged reference, {how} and the "
        f"previous estimate; {it} iterations"
    )
    return ls, iv


def _instrument(name: str, rig: str, acc, v, sgn):
    if name == f"M[{rig}]":
        return acc
    if name == "Fv":
        return v
    if name == "Fc":
        return sgn
    if name == f"OF[{rig}]":
        return np.ones_like(v)
    return np.zeros_like(v)


def _params_for(beta, names, rig):
    d = dict(zip(names, beta, strict=True))
    return (
        max(d.get(f"M[{rig}]", 0.0), 1e-300),
        max(d["Fv"], 0.0),
        max(d["Fc"], 0.0),
        d.get(f"OF[{rig}]", 0.0),
    )


# -- manifests -----------------------------------------------------------------------------------
_KINDS = (
    "closed_loop_run",
    "position_square_accel",
    "sine_torque",
    "step_torque",
    "constant_speed",
)


def segments(logs: Sequence) -> list[_Segment]:
    """Return the IDIM segments of read logs.

    IDIM segments of read logs (:class:`servoforge.identify.logs.Log`) that hold position and
    torque/force; the spring K_C x of a fixed-load rig is taken from the rig.
    """
    out = []
    for lg in logs:
        sig = lg.signals
        if lg.entry.kind not in _KINDS or "position" not in sig or "torque" not in sig:
            continue
        rig = lg.entry.rig
        out.append(
            _Segment(
                rig=rig.name,
                dt=float(np.median(np.diff(lg.t))),
                x=np.asarray(sig["position"], float),
                force=np.asarray(sig["torque"], float),
                k_c=float(rig.K_C or 0.0),
                ref=None if "position_ref" not in sig else np.asarray(sig["position_ref"], float),
                cascade=getattr(rig, "cascade", None),
                j_declared=rig.J_m,
            )
        )
    return out


def start_values(
    manifest_logs: Sequence | Mapping,
    model: str = "classical",
    *,
    instruments: bool = True,
) -> dict:
    """Start values of the NLS from the data alone (no ``[fit] start``, no declared loop).

    ``manifest_logs``: the read logs of a manifest (or a manifest, whose logs are read).
    ``model``: ``"classical"`` gives Tc, Ts, sigma2, vs, offset and J_m per rig; ``"lugre"``
    adds sigma0 (a bristle deflection of 20 position quanta carries T_C, i.e. the presliding
    range of a few tens of counts, unless a rig's stiffness K_C says more: sigma0 >= 100 K_C)
    and sigma1 (the bristle's critical damping 2 sqrt(sigma0 J_m)).

    Returns
    -------
    dict
        ``{"Tc", "Ts", "sigma2", "vs", "vs_determined", "offset", "J_m": {rig: value},
        "offset_by_rig", ("sigma0", "sigma1"), "method", "notes", "result"}``; ``result`` is
        the :class:`IdimResult`. ``J_m`` holds only the rigs whose inertia (mass) is
        positive at 3 standard errors; ``notes`` say what was not determined and why.
    """
    if model not in ("classical", "lugre"):
        raise InputError(f"unknown model {model!r}", field="model", hint="classical or lugre")
    logs = manifest_logs
    if hasattr(manifest_logs, "logs") and hasattr(manifest_logs, "rigs"):
        from .logs import read_log

        logs = [read_log(e) for e in manifest_logs.logs if e.role == "fit"]
    segs = segments(list(logs))
    if not segs:
        raise InputError(
            "no log with position and torque for the inverse-model start values",
            hint="the IDIM needs logs with position and torque (or force) columns",
        )
    notes = []
    if instruments and all(s.ref is not None for s in segs):
        ls0, res = idim_iv(segs)
        if res.failed:
            notes.append(f"IDIM-IV failed ({res.failed}): IDIM-LS start values")
            res = ls0
    else:
        res = idim_ls(segs)
        if instruments:
            notes.append("no position_ref in every log: IDIM-LS (no instruments)")
    d = {n: float(b) for n, b in zip(res.names, res.beta, strict=True)}
    ls = res if res.method == "IDIM-LS" else idim_ls(segs, cutoff=res.cutoff, v_min=res.v_min)
    strib = ls.stribeck
    if strib:  # a drop in the data: the Coulomb and viscous values of the fit that has it
        d.update({k: v for k, v in strib["estimates"].items() if k in ("Fc", "Fv")})
    notes.extend(n for n in ls.notes if "Stribeck" in n and n not in res.notes)
    tc = max(d["Fc"], 0.0)
    out: dict = {
        "Tc": tc,
        "Ts": tc + (strib["Ts_minus_Tc"] if strib else 0.0),
        "sigma2": max(d["Fv"], 0.0),
        "vs": float(strib["vs"] if strib else res.v_min),
        "vs_determined": bool(strib),
        "J_m": {},  # the mass on a linear rig
        "offset_by_rig": {k[3:-1]: v for k, v in d.items() if k.startswith("OF[")},
        "method": res.method,
        "result": res,
        "notes": notes + list(res.notes),
    }
    for name in res.names:
        if name.startswith("M["):
            rig, m, se = name[2:-1], res.value(name), res.stderr(name)
            if m > 3 * se:
                out["J_m"][rig] = m
            else:  # not positive at 3 SE: the logs do not determine this rig's inertia
                out["notes"].append(
                    f"J_m of rig '{rig}' not determined by the data ({m:.4g} +- {se:.2g}): "
                    "no start value from the IDIM (keep the manifest's)"
                )
    offs = list(out["offset_by_rig"].values())
    out["offset"] = float(np.mean(offs)) if offs else 0.0
    if model == "lugre":
        q = min(_quantum(s.x) for s in segs) or 1e-6
        kc = max(s.k_c for s in segs)
        sigma0 = max(out["Ts"] / (20 * q), 100 * kc)
        j = max(out["J_m"].values()) if out["J_m"] else 0.0
        if j == 0.0:  # the rigs' declared inertia (the manifest's J_m), if any
            j = max((float(s.j_declared or 0.0) for s in segs), default=0.0)
        out["sigma0"] = sigma0
        out["sigma1"] = 2 * math.sqrt(sigma0 * j) if j > 0 else 0.0
    return out
