"""The friction-velocity (Stribeck) map from constant-speed runs and its Eq. 4.3 fit.

Each constant-speed log gives one point of the map: at constant velocity the motor's
acceleration is zero, so on a free axis (Eq. 4.11, K_C = 0) the mean torque equals the mean
friction. The velocity is the mean logged velocity, or, for position logs, the slope of a
straight line through the position (exact for any encoder quantum over a long run).

Per direction the points are fitted by least squares with the magnitude form of Eq. 4.3:

    |T| = T_C + (T_S - T_C) exp(-(|v|/v_s)^2) + sigma_2 |v|,

with T_C >= 0, T_S - T_C >= 0, sigma_2 >= 0, v_s > 0 (so the result is a valid
:class:`~servoforge.models.params.StribeckParams`). The fit is started from several v_s
over the measured speed range and the best local solution kept; uncertainties are the
usual linearized ones, s^2 (J^T J)^-1. When T_S - T_C is not resolved (the map has no
Stribeck dip) v_s is not identifiable and is flagged so.

The thesis reads v_s as the speed of minimum friction (Fig. 4.19, Table 4.4); that reading is
reported too. It is not the v_s of Eq. 4.3: the minimum of the curve lies where
2 (v/v_s^2) (T_S - T_C) exp(-(v/v_s)^2) = sigma_2, above v_s whenever sigma_2 is small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, least_squares

from ..models.errors import InputError
from ..models.params import StribeckParams
from .logs import Log

__all__ = [
    "MapPoint",
    "DirectionFit",
    "StribeckFit",
    "map_point",
    "fit_direction",
    "fit_stribeck",
    "stribeck_magnitude",
    "min_friction_speed",
]


@dataclass(frozen=True)
class MapPoint:
    """One constant-speed run: mean velocity [rad/s] and mean torque [N m]."""

    file: str
    v: float
    T: float
    T_sem: float  # standard error of the mean torque [N m]
    v_std: float  # spread of the logged velocity over the run [rad/s]
    n: int
    skipped: int = 0


def map_point(log: Log) -> MapPoint:
    """Return the (velocity, friction) point of one constant-speed log.

    Raises
    ------
    InputError
        If the run does not move (mean velocity below the logged resolution), or its
        velocity changes sign (not a constant-speed run).
    """
    t, tq = log.t, log["torque"]
    if log.has("velocity"):
        v = log["velocity"]
        vm, vstd = float(np.mean(v)), float(np.std(v))
        res = log.resolution.get("velocity", 0.0)
    else:
        th = log["position"]
        slope, icpt = np.polyfit(t - t[0], th, 1)
        vm = float(slope)
        v = np.gradient(th, t)
        vstd = float(np.std(th - (icpt + slope * (t - t[0]))) / max(t[-1] - t[0], 1e-12))
        res = log.resolution.get("position", 0.0) / (t[-1] - t[0])
    if abs(vm) <= max(res / len(t), 1e-12):
        raise InputError(
            "constant-speed log without motion: the mean velocity is zero",
            path=log.path,
            line=int(log.lines[0]),
            field="velocity",
            hint="a constant-speed run must move; check the column mapping or drop the file",
        )
    # A run whose mean velocity is smaller than its own spread is not at constant speed.
    same = np.mean(np.sign(v) == np.sign(vm)) if log.has("velocity") else 1.0
    if same < 0.5:
        raise InputError(
            f"not a constant-speed run: the velocity has the sign of its mean in only "
            f"{100 * same:.0f} % of the samples",
            path=log.path,
            line=int(log.lines[0]),
            field="velocity",
            hint="log a steady run, or declare the file as start_stop",
        )
    n = len(tq)
    return MapPoint(
        file=str(log.path),
        v=vm,
        T=float(np.mean(tq)),
        T_sem=float(np.std(tq, ddof=1) / math.sqrt(n)),
        v_std=vstd,
        n=n,
        skipped=log.skipped,
    )


def stribeck_magnitude(speed, Tc, D, vs, sigma2):
    """|T| = T_C + D exp(-(|v|/v_s)^2) + sigma_2 |v| with D = T_S - T_C (numpy)."""
    s = np.abs(np.asarray(speed, dtype=float))
    return Tc + D * np.exp(-((s / vs) ** 2)) + sigma2 * s


def min_friction_speed(Tc: float, D: float, vs: float, sigma2: float) -> float | None:
    """Return the speed of the fitted curve's minimum (v_s), or None.

    Speed where the fitted curve has its minimum (the thesis's reading of v_s); None if
    the curve rises monotonically (no Stribeck dip).
    """
    if D <= 0:
        return None

    def g(s):
        return 2 * s / vs**2 * D * math.exp(-((s / vs) ** 2)) - sigma2

    # g > 0 just above 0 when D > 0; its maximum is at s = vs/sqrt(2).
    smax = vs / math.sqrt(2)
    if g(smax) <= 0:
        return None
    hi = smax
    while g(hi) > 0:
        hi *= 2
        if hi > 1e3 * vs:
            return None
    return float(brentq(g, smax, hi))


@dataclass
class DirectionFit:
    """Eq. 4.3 fitted to the points of one direction (magnitudes)."""

    direction: int
    Tc: float
    Ts: float
    sigma2: float
    vs: float
    stderr: dict[str, float]
    rms: float
    n: int
    speeds: np.ndarray
    torques: np.ndarray
    vs_identified: bool
    min_speed_data: float  # the speed of the smallest measured |T|
    min_speed_fit: float | None  # the minimum of the fitted curve
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        """JSON-safe summary."""
        return {
            "direction": self.direction,
            "Tc": self.Tc,
            "Ts": self.Ts,
            "sigma2": self.sigma2,
            "vs": self.vs,
            "stderr": self.stderr,
            "rms_residual": self.rms,
            "points": self.n,
            "vs_identified": self.vs_identified,
            "min_friction_speed_data": self.min_speed_data,
            "min_friction_speed_fit": self.min_speed_fit,
            "notes": self.notes,
        }


def fit_direction(speeds, torques, direction: int) -> DirectionFit:
    """Least-squares fit of the Eq. 4.3 magnitude curve to one direction's points.

    ``speeds`` and ``torques`` are signed; they are folded to magnitudes with ``direction``.
    """
    s = np.abs(np.asarray(speeds, dtype=float))
    y = direction * np.asarray(torques, dtype=float)
    if s.size < 4:
        raise InputError(
            f"{s.size} constant-speed points in the {'positive' if direction > 0 else 'negative'}"
            " direction; Eq. 4.3 has 4 parameters",
            hint="log at least 4 speeds per direction (better 10+, dense below the Stribeck speed)",
        )
    order = np.argsort(s)
    s, y = s[order], y[order]
    scale_t = max(float(np.max(np.abs(y))), 1e-12)
    scale_v = float(np.max(s))

    def resid(p):
        tc, d, lvs, s2 = p
        return (stribeck_magnitude(s, tc, d, math.exp(lvs), s2) - y) / scale_t

    best = None
    lo_v, hi_v = max(float(s.min()) * 0.3, 1e-6), float(s.max()) * 2
    # slope and intercept of the fast half give a start for T_C and sigma_2
    half = s >= np.median(s)
    k, c = np.polyfit(s[half], y[half], 1) if half.sum() >= 2 else (0.0, float(np.mean(y)))
    tc0, s20 = max(c, 0.0), max(k, 0.0)
    d0 = max(float(y[0]) - tc0 - s20 * s[0], 0.0)
    for vs0 in np.geomspace(lo_v, hi_v, 9):
        r = least_squares(
            resid,
            [tc0, d0, math.log(vs0), s20],
            bounds=(
                [0.0, 0.0, math.log(lo_v * 0.1), 0.0],
                [np.inf, np.inf, math.log(hi_v * 10), np.inf],
            ),
            x_scale=[scale_t, scale_t, 1.0, scale_t / scale_v],
            method="trf",
        )
        if best is None or r.cost < best.cost:
            best = r
    tc, d, lvs, s2 = best.x
    vs = math.exp(lvs)
    res = best.fun * scale_t
    dof = max(s.size - 4, 1)
    s_2 = float(res @ res) / dof
    jac = best.jac * scale_t  # d resid[N m] / d p
    notes = []
    try:
        cov = np.linalg.pinv(jac.T @ jac) * s_2
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(4, np.nan)
    se_vs = float(se[2] * vs)  # through d vs = vs d(log vs)
    resolved = d > 2 * se[1] and d > 0.01 * tc
    if not resolved:
        notes.append(
            "no Stribeck dip resolved (T_S - T_C within its uncertainty): v_s is not "
            "identifiable from this map; T_S ~ T_C"
        )
    if vs < s.min() or vs > s.max():
        notes.append(f"v_s = {vs:.3g} rad/s lies outside the measured speeds")
    return DirectionFit(
        direction=direction,
        Tc=float(tc),
        Ts=float(tc + d),
        sigma2=float(s2),
        vs=float(vs),
        stderr={
            "Tc": float(se[0]),
            "Ts_minus_Tc": float(se[1]),
            "vs": se_vs,
            "sigma2": float(se[3]),
        },
        rms=float(math.sqrt(np.mean(res**2))),
        n=int(s.size),
        speeds=s,
        torques=y,
        vs_identified=bool(resolved),
        min_speed_data=float(s[int(np.argmin(y))]),
        min_speed_fit=min_friction_speed(tc, d, vs, s2),
        notes=notes,
    )


@dataclass
class StribeckFit:
    """Both directions of one rig's map, and the parameter set they make."""

    label: str
    points: list[MapPoint]
    pos: DirectionFit
    neg: DirectionFit | None

    @property
    def asymmetry(self) -> float | None:
        """Return the offset, (T_C+ - T_C-)/2 [N m].

        (T_C+ - T_C-)/2 [N m]: a torque acting the same way in both directions
        (gravity on the payload of an inclined screw), None with one direction.
        """
        return None if self.neg is None else 0.5 * (self.pos.Tc - self.neg.Tc)

    def params(self) -> StribeckParams:
        """Return the fit as Eq. 4.3 parameters (``*_neg`` for the negative direction)."""
        kw = {"Tc": self.pos.Tc, "Ts": self.pos.Ts, "sigma2": self.pos.sigma2, "vs": self.pos.vs}
        if self.neg is not None:
            kw.update(
                Tc_neg=self.neg.Tc,
                Ts_neg=self.neg.Ts,
                sigma2_neg=self.neg.sigma2,
                vs_neg=self.neg.vs,
            )
        return StribeckParams(**kw)

    def to_json(self) -> dict:
        """JSON-safe summary with the points."""
        return {
            "label": self.label,
            "positive": self.pos.to_json(),
            "negative": None if self.neg is None else self.neg.to_json(),
            "asymmetry_Tc": self.asymmetry,
            "points": [
                {"file": p.file, "v": p.v, "T": p.T, "T_sem": p.T_sem, "n": p.n}
                for p in self.points
            ],
        }


def fit_stribeck(label: str, points: list[MapPoint]) -> StribeckFit:
    """Fit each direction of a map.

    Fit each direction of a map (a direction needs >= 4 points; the positive one is
    required, or the negative one is reported as the positive set's mirror).
    """
    v = np.array([p.v for p in points])
    T = np.array([p.T for p in points])
    pos_m, neg_m = v > 0, v < 0
    if pos_m.sum() >= 4:
        pos = fit_direction(v[pos_m], T[pos_m], +1)
        neg = fit_direction(v[neg_m], T[neg_m], -1) if neg_m.sum() >= 4 else None
    elif neg_m.sum() >= 4:
        pos, neg = fit_direction(v[neg_m], T[neg_m], -1), None
        pos.notes.append("only negative-direction runs: their fit stands for both directions")
    else:
        raise InputError(
            f"constant-speed map '{label}' has {pos_m.sum()} positive and {neg_m.sum()} negative"
            " points; a direction needs at least 4",
            hint="log more speeds",
        )
    return StribeckFit(label, points, pos, neg)
