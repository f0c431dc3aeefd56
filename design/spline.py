"""Cubic-spline baselines for the command interpolation (thesis Section 2.1, Figs. 2.1, 2.7-2.9).

The thesis compares its successive interpolation with a cubic spline through *all* points. A
spline is a global fit: every segment depends on every point, so nothing can be output before
the last point has arrived (latency ``(K - 1) Tsu`` for ``K`` points, against the constant
``2 Tsu`` of the successive method), and it overshoots a held goal (Fig. 2.1). Two end
conditions are offered, both through :class:`scipy.interpolate.CubicSpline`:

``not-a-knot``
    scipy's default (third derivative continuous at the second and second-to-last knots).
``clamped``
    zero end velocities, what a user would pick for a move that starts and ends at rest.

Output is sampled at ``Ts`` on the points' own time base (the spline passes ``X(j)`` at
``t0 + j Tsu``) and, if asked, held on the last point with zero velocity and acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.interpolate import CubicSpline

from .interp import InterpConfig

__all__ = ["SplineResult", "spline_interpolate", "spline_sample_function", "BOUNDARY"]

#: Accepted end conditions and their scipy ``bc_type``.
BOUNDARY = {"not-a-knot": "not-a-knot", "clamped": "clamped"}


@dataclass(frozen=True)
class SplineResult:
    """A cubic spline through all points, sampled at the servo period.

    Attributes
    ----------
    t
        Sample times [s] on the points' time base.
    x, v, a, j
        ``(len(t), n_axes)`` position, velocity, acceleration and jerk.
    point_index
        Sample index of point ``j``: ``j n``.
    latency
        Time from the first point's arrival until the spline can be built: ``(K - 1) Tsu``.
    bc
        The end condition.
    spline
        The scipy object (for evaluation anywhere).
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    point_index: np.ndarray
    latency: float
    bc: str
    spline: CubicSpline


def spline_interpolate(
    points: np.ndarray,
    config: InterpConfig | None = None,
    *,
    bc: str = "not-a-knot",
    t0: float = 0.0,
    hold: int = 0,
) -> SplineResult:
    """Cubic spline through ``points`` (``(K,)`` or ``(K, n_axes)``) at ``t0 + j Tsu``.

    Parameters
    ----------
    points
        Positions, ``K >= 2`` (``not-a-knot`` with 2 or 3 points degrades as scipy documents).
    config
        Only ``Tsu`` and ``Ts`` are used.
    bc
        ``"not-a-knot"`` or ``"clamped"``.
    t0
        Time of the first point [s].
    hold
        Extra samples after the last point, holding it with zero velocity and acceleration.

    Returns
    -------
    SplineResult
        Positions, velocities and accelerations at ``Ts``.
    """
    if bc not in BOUNDARY:
        raise ValueError(f"bc must be one of {sorted(BOUNDARY)}, got {bc!r}")
    cfg = config or InterpConfig()
    X = np.asarray(points, dtype=float)
    if X.ndim == 1:
        X = X[:, None]
    if X.shape[0] < 2 or not np.all(np.isfinite(X)):
        raise ValueError("need at least 2 finite points")
    K = X.shape[0]
    n = cfg.n
    tk = t0 + np.arange(K) * cfg.Tsu
    cs = CubicSpline(tk, X, axis=0, bc_type=BOUNDARY[bc])
    m = np.arange((K - 1) * n + 1)
    t = t0 + m * cfg.Ts
    t[-1] = tk[-1]  # no rounding past the last knot
    x, v, a, j = (cs(t, nu) for nu in range(4))
    if hold > 0:
        th = t[-1] + np.arange(1, hold + 1) * cfg.Ts
        zeros = np.zeros((hold, X.shape[1]))
        t = np.concatenate([t, th])
        x = np.vstack([x, np.repeat(X[-1:], hold, axis=0)])
        v, a, j = (np.vstack([q, zeros]) for q in (v, a, j))
    return SplineResult(
        t, x, v, a, j, np.arange(K) * n, latency=(K - 1) * cfg.Tsu, bc=bc, spline=cs
    )


def spline_sample_function() -> ca.Function:
    """One servo sample of a cubic piece, ``x = ((c3 s + c2) s + c1) s + c0`` with ``v, a``.

    The per-sample cost of a spline once its coefficients are known (the interval lookup and
    the global tridiagonal solve come on top); used for the instruction-count comparison.
    """
    c = ca.SX.sym("c", 4)
    s = ca.SX.sym("s")
    x = ((c[3] * s + c[2]) * s + c[1]) * s + c[0]
    v = (3 * c[3] * s + 2 * c[2]) * s + c[1]
    a = 6 * c[3] * s + 2 * c[2]
    return ca.Function("spline_sample", [c, s], [x, v, a], ["c", "s"], ["x", "v", "a"])
