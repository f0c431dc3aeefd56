"""The interpolation study of thesis Section 2.4: demo commands, metrics, comparisons.

Demo commands (2 ms points, goal ``0.05 m`` as in Fig. 2.1):

``ramp``, ``parabola``, ``random``
    Fig. 2.7: uniform motion, uniformly accelerated motion, random motion (seeded).
``ramp-rest``, ``step-rest``
    Figs. 2.8-2.9: a ramp with rest time on [0, 2] ms and [10, 12] ms, and a step with rest
    time, interpolated before (``auto_rest=False``, no flags) and after the rest rule.

Metrics: error at the points, overshoot beyond the held goal (signed in the approach
direction, from the moment the output passes the last point different from the goal), peak
jerk, excursion outside the segments' end-point ranges, delay.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .interp import InterpConfig, InterpResult, interpolate
from .ptc import PTCConfig, PTCResult, ptc_command, simulate_ptc, tracking_metrics
from .spline import SplineResult, spline_interpolate

__all__ = [
    "DEMOS",
    "GOAL",
    "demo_points",
    "demo_rest_flags",
    "Metrics",
    "metrics",
    "goal_overshoot",
    "compare_methods",
    "random_overshoot_stats",
    "ptc_study",
    "METHODS",
]

#: The three interpolations compared throughout.
METHODS = ("successive", "spline-not-a-knot", "spline-clamped")

GOAL = 0.05  #: [m] goal of the demo commands (Fig. 2.1's 0.05 m)
DEMOS = ("ramp", "parabola", "random", "ramp-rest", "step-rest")


def demo_points(name: str, goal: float = GOAL, seed: int = 7) -> np.ndarray:
    """Return the 2 ms points of demo ``name`` (see the module docstring), shape ``(K,)``."""
    j = np.arange(7) / 6.0
    if name == "ramp":
        return goal * j
    if name == "parabola":
        return goal * j**2
    if name == "random":
        rng = np.random.default_rng(seed)
        return np.concatenate([[0.0], goal * rng.uniform(0.0, 1.0, 9)])
    if name == "ramp-rest":  # rest on [0, 2] ms and [10, 12] ms (Fig. 2.8 (a))
        return goal * np.array([0.0, 0.0, 0.25, 0.5, 0.75, 1.0, 1.0])
    if name == "step-rest":  # Fig. 2.8 (b)
        return goal * np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0])
    raise ValueError(f"unknown demo {name!r}; choose from {', '.join(DEMOS)}")


def demo_rest_flags(points: np.ndarray) -> np.ndarray:
    """Return the rest flags 'known in advance' (Eqs. 2.28-2.29).

    Rest time 'known in advance' (Eqs. 2.28-2.29): the runs of equal points at the start
    and at the end of the command. (Automatic detection finds more in general.)
    """
    X = np.asarray(points, float)
    flags = np.zeros(X.shape[0], bool)
    k = 0
    while k + 1 < X.size and X[k + 1] == X[0]:
        flags[: k + 2] = True
        k += 1
    k = X.size - 1
    while k - 1 >= 0 and X[k - 1] == X[-1]:
        flags[k - 1 :] = True
        k -= 1
    return flags


@dataclass(frozen=True)
class Metrics:
    """Numbers of one interpolated command (positions in the points' units).

    Attributes
    ----------
    point_error
        Max ``|x - X(j)|`` at the samples where the output should pass the points.
    overshoot
        Beyond the held goal (>= 0), see :func:`goal_overshoot`.
    peak_jerk
        Max ``|jerk|``.
    excursion
        Max distance outside ``[min, max]`` of each segment's two end points.
    delay
        Time from a point's arrival until the output passes it [s] (spline: until the spline
        can be computed at all, i.e. the last point's arrival, plus 0).
    """

    point_error: float
    overshoot: float
    peak_jerk: float
    excursion: float
    delay: float


def goal_overshoot(x: np.ndarray, points: np.ndarray, pidx: np.ndarray) -> float:
    """Overshoot of ``x`` beyond the last point (the held goal) [>= 0].

    Measured from the sample ``pidx[jd]`` where the output passes ``X(jd)``, the last point
    different from the goal, in the direction ``sign(goal - X(jd))``; 0 if all points equal.
    """
    X = np.asarray(points, float).reshape(-1)
    goal = X[-1]
    diff = np.nonzero(X != goal)[0]
    if diff.size == 0:
        return 0.0
    jd = diff[-1]
    sgn = np.sign(goal - X[jd])
    return float(max(0.0, np.max(sgn * (np.asarray(x).reshape(-1)[pidx[jd] :] - goal))))


def _excursion(x: np.ndarray, points: np.ndarray, pidx: np.ndarray) -> float:
    worst = 0.0
    for k in range(len(points) - 1):
        lo, hi = sorted((points[k], points[k + 1]))
        seg = x[pidx[k] : pidx[k + 1] + 1]
        worst = max(worst, float(np.max(seg - hi)), float(np.max(lo - seg)))
    return worst


def metrics(res: InterpResult | SplineResult, points: np.ndarray) -> Metrics:
    """:class:`Metrics` of one axis (the first) of a successive or a spline result."""
    X = np.asarray(points, float).reshape(len(points), -1)[:, 0]
    x = res.x[:, 0]
    pidx = np.asarray(res.point_index)
    if isinstance(res, InterpResult):
        # the successive output reaches X(0) at Tsu (held before), X(j) at (j + 2) Tsu
        pidx = pidx.copy()
        pidx[0] = res.config.n
        delay = res.config.delay
    else:
        delay = res.latency
    return Metrics(
        point_error=float(np.max(np.abs(x[pidx] - X))),
        overshoot=goal_overshoot(x, X, pidx),
        peak_jerk=float(np.max(np.abs(res.j[:, 0]))),
        excursion=_excursion(x, X, pidx),
        delay=delay,
    )


def compare_methods(
    points: np.ndarray,
    config: InterpConfig | None = None,
    *,
    rest_rule: bool = True,
    rest: np.ndarray | None = None,
) -> dict[str, tuple[InterpResult | SplineResult, Metrics]]:
    """Successive interpolation (with or without the rest rule) against both splines.

    ``rest_rule=False`` turns automatic detection off and ignores ``rest`` (the thesis's
    method before Eqs. 2.28-2.29). Keys: ``successive``, ``spline-not-a-knot``,
    ``spline-clamped``.
    """
    cfg = config or InterpConfig()
    cfg = replace(cfg, auto_rest=cfg.auto_rest and rest_rule)
    out: dict[str, tuple[InterpResult | SplineResult, Metrics]] = {}
    r = interpolate(points, cfg, rest=rest if rest_rule else None)
    out["successive"] = (r, metrics(r, points))
    for bc in ("not-a-knot", "clamped"):
        s = spline_interpolate(points, cfg, bc=bc, hold=3 * cfg.n)
        out[f"spline-{bc}"] = (s, metrics(s, points))
    return out


def random_overshoot_stats(
    trials: int = 100,
    n_moving: int = 8,
    n_hold: int = 3,
    seed: int = 2024,
    config: InterpConfig | None = None,
    goal: float = GOAL,
) -> dict[str, dict[str, float]]:
    """Overshoot beyond a held goal for random commands: new method vs the splines.

    Each trial: ``X(0) = 0``, ``n_moving`` points uniform in ``[0, goal]``, then the last of them
    held for ``n_hold`` more points (rest time, found by the automatic rest rule). Overshoot is
    divided by the command range ``goal``. Returns per method: ``fraction`` of trials with
    overshoot > 1e-9 of the range, ``mean``, ``p95`` and ``max`` of the relative overshoot.
    """
    rng = np.random.default_rng(seed)
    cfg = config or InterpConfig()
    rel: dict[str, list[float]] = {"successive": [], "spline-not-a-knot": [], "spline-clamped": []}
    for _ in range(trials):
        moving = goal * rng.uniform(0.0, 1.0, n_moving)
        X = np.concatenate([[0.0], moving, np.repeat(moving[-1], n_hold)])
        for key, (_, m) in compare_methods(X, cfg).items():
            rel[key].append(m.overshoot / goal)
    stats = {}
    for key, vals in rel.items():
        a = np.asarray(vals)
        stats[key] = dict(
            fraction=float(np.mean(a > 1e-9)),
            mean=float(np.mean(a)),
            p95=float(np.percentile(a, 95)),
            max=float(np.max(a)),
        )
    return stats


def ptc_study(
    points: np.ndarray | None = None,
    config: InterpConfig | None = None,
    ptc: PTCConfig | None = None,
    *,
    mass_errors: tuple[float, ...] = (0.0, 0.2),
    tail: float = 0.01,
) -> dict[tuple[str, float], tuple[PTCResult, dict[str, float]]]:
    """Figs. 2.10-2.17: PTC driven by each interpolation, with and without a plant mass error.

    ``points`` defaults to :func:`~servoforge.design.ptc.ptc_command`. The successive commands
    run on their real-time base and are then shown on the points' time base (``t - 2 Tsu``);
    every run ends ``tail`` seconds after the last point. Keys ``(method, mass_error)``;
    values: the response and :func:`~servoforge.design.ptc.tracking_metrics` (overshoot from
    the last point different from the goal on).
    """
    cfg = config or InterpConfig()
    pc = ptc or PTCConfig(Ts=cfg.Ts)
    if pc.Ts != cfg.Ts:
        raise ValueError("the PTC must run at the servo period of the interpolation")
    X = ptc_command(cfg) if points is None else np.asarray(points, float).reshape(-1)
    goal = X[-1]
    diff = np.nonzero(X != goal)[0]
    t_from = float(diff[-1] * cfg.Tsu) if diff.size else 0.0
    n_tail = int(round(tail / cfg.Ts))
    refs = {}
    r = interpolate(X, cfg, hold=max(0, n_tail - cfg.n))
    refs["successive"] = (r.t_aligned, r.x[:, 0], r.v[:, 0], r.a[:, 0])
    for bc in ("not-a-knot", "clamped"):
        s = spline_interpolate(X, cfg, bc=bc, hold=n_tail)
        refs[f"spline-{bc}"] = (s.t, s.x[:, 0], s.v[:, 0], s.a[:, 0])
    out = {}
    for me in mass_errors:
        pcm = pc.with_mass_error(me)
        for key, (t, x, v, a) in refs.items():
            res = simulate_ptc(t, x, v, a, pcm)
            out[(key, me)] = (res, tracking_metrics(res, goal, t_from))
    return out
