"""Perfect tracking control of ``1/(M s^2)`` with interpolated commands (thesis Sec. 2.4.2).

Plant (Eq. 2.30): ``M x'' = F``. A feedback ``F_FB = M (K1 (x_ref - x) - K2 x')`` gives the
closed loop of Eq. 2.31, ``X/X_ref = K1/(s^2 + K2 s + K1)``. The feed-forward that makes
``X = X_ref`` (Eq. 2.32, missing from the text; derived in :func:`derive_ptc`) is

    F_FF(s) = M (s^2 + K2 s) X_ref(s),

and in discrete time, at servo sample ``k`` (the equation after 2.32, also missing),

    F_FF(k) = M (a_ref(k) + K2 v_ref(k)),

with ``v_ref``, ``a_ref`` the velocity and acceleration commands that the interpolation
provides directly (for a spline: its derivatives). The controller runs at ``Ts``, its force is
held over the sample (ZOH), and the plant is integrated exactly over each sample, so even with
the model mass the tracking is perfect only up to the force being piecewise constant; with a
mass error (``M_plant != M``) the residual is ``(1 - M/M_plant) a_ref`` filtered by the loop.

Defaults (the thesis prints no values): ``M = 1 kg``, closed-loop poles ``(s + 2 pi 30 Hz)^2``
so ``K1 = (2 pi 30)^2 = 3.553e4 1/s^2`` and ``K2 = 2 (2 pi 30) = 377 1/s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from .interp import InterpConfig

__all__ = [
    "PTCConfig",
    "PTCResult",
    "derive_ptc",
    "ptc_step_function",
    "simulate_ptc",
    "ptc_command",
    "tracking_metrics",
]


@dataclass(frozen=True)
class PTCConfig:
    """Plant and controller of the PTC study.

    Parameters
    ----------
    M
        Model mass used by the controller [kg], > 0.
    M_plant
        True plant mass [kg], > 0 (``1.2 M`` for the 20 % mass-error case).
    K1
        Position feedback gain [1/s^2], > 0.
    K2
        Velocity feedback gain [1/s], > 0.
    Ts
        Controller sample period [s], > 0.
    feedforward
        Apply ``F_FF`` (Eq. 2.32); False gives the feedback loop of Eq. 2.31 alone.
    ff_accel
        ``"sampled"`` (the thesis: ``a_ref(k)`` read from the interpolation at the sample) or
        ``"average"`` (``(v_ref(k+1) - v_ref(k))/Ts``, the mean acceleration over the coming
        sample, matched to the ZOH: removes the half-sample lag the sampled form leaves).
    """

    M: float = 1.0
    M_plant: float = 1.0
    K1: float = (2 * math.pi * 30.0) ** 2
    K2: float = 2 * (2 * math.pi * 30.0)
    Ts: float = 125e-6
    feedforward: bool = True
    ff_accel: str = "sampled"

    def __post_init__(self) -> None:
        if self.ff_accel not in ("sampled", "average"):
            raise ValueError(f"ff_accel must be 'sampled' or 'average', got {self.ff_accel!r}")
        for name in ("M", "M_plant", "K1", "K2", "Ts"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")

    def with_mass_error(self, rel: float) -> PTCConfig:
        """Return the same controller on a plant of mass ``M (1 + rel)``."""
        return replace(self, M_plant=self.M * (1 + rel))


def _solve_linear(expr: ca.SX, v: ca.SX) -> ca.SX:
    """Root of ``expr`` (affine in ``v``) for ``v``."""
    a = ca.jacobian(expr, v)
    b = ca.substitute(expr, v, ca.SX(0))
    return -b / a


def _at(expr: ca.SX, values: dict) -> ca.SX:
    for sym, val in values.items():
        expr = ca.substitute(expr, sym, ca.SX(val))
    return expr


def derive_ptc() -> dict[str, ca.SX]:
    """Derive Eq. 2.31 from the feedback law and Eq. 2.32 (the FF law), symbolically in ``s``.

    Returns the SX symbols ``s, M, K1, K2`` and: ``closed_loop`` (``X/X_ref`` with feedback
    only), ``ff_over_xref`` (``F_FF/X_ref`` that makes ``X = X_ref``), ``closed_loop_ff``
    (``X/X_ref`` with feedback and that FF; identically 1).

    Returns
    -------
    dict of str to casadi.SX
        The symbols and transfer functions named above.
    """
    s, M, K1, K2 = (ca.SX.sym(n) for n in ("s", "M", "K1", "K2"))
    X, Xr, Fff = ca.SX.sym("X"), ca.SX.sym("Xr"), ca.SX.sym("Fff")
    fb = M * (K1 * (Xr - X) - K2 * s * X)
    # plant M s^2 X = F_FB + F_FF: linear in X, solve it
    resid = M * s**2 * X - fb - Fff
    X_sol = _solve_linear(resid, X)
    one = {Xr: 1}  # everything is linear in X_ref: the transfer functions are at X_ref = 1
    closed_loop = _at(ca.substitute(X_sol, Fff, ca.SX(0)) / Xr, one)
    ff = _solve_linear(ca.substitute(resid, X, Xr), Fff)  # F_FF that makes X = X_ref
    ff_over_xref = _at(ff / Xr, one)
    closed_loop_ff = _at(ca.substitute(X_sol, Fff, ff) / Xr, one)
    return dict(
        s=s,
        M=M,
        K1=K1,
        K2=K2,
        closed_loop=closed_loop,
        ff_over_xref=ff_over_xref,
        closed_loop_ff=closed_loop_ff,
    )


def ptc_step_function(cfg: PTCConfig) -> ca.Function:
    """One servo sample of controller and plant: ``(x, v, x_ref, v_ref, a_ref) -> (x+, v+, F)``.

    ``F = M (K1 (x_ref - x) - K2 v) + F_FF`` held over ``Ts``; the plant ``M_plant x'' = F`` is
    integrated exactly (ZOH discretization of the double integrator).
    """
    x, v, xr, vr, ar = (ca.SX.sym(n) for n in ("x", "v", "x_ref", "v_ref", "a_ref"))
    F = cfg.M * (cfg.K1 * (xr - x) - cfg.K2 * v)
    if cfg.feedforward:
        F = F + cfg.M * (ar + cfg.K2 * vr)  # discrete Eq. 2.32
    acc = F / cfg.M_plant
    Ts = cfg.Ts
    xn = x + Ts * v + Ts**2 / 2 * acc
    vn = v + Ts * acc
    return ca.Function(
        "ptc_step",
        [ca.vertcat(x, v), ca.vertcat(xr, vr, ar)],
        [ca.vertcat(xn, vn), F],
        ["xv", "ref"],
        ["xv_next", "F"],
    )


@dataclass(frozen=True)
class PTCResult:
    """Response of the PTC loop to one reference.

    Attributes
    ----------
    t
        Sample times [s].
    x_ref, v_ref, a_ref
        The reference commands.
    x, v, F
        Plant position, velocity and the force applied during each sample.
    """

    t: np.ndarray
    x_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    x: np.ndarray
    v: np.ndarray
    F: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``x_ref - x``."""
        return self.x_ref - self.x


def simulate_ptc(
    t: np.ndarray,
    x_ref: np.ndarray,
    v_ref: np.ndarray,
    a_ref: np.ndarray,
    cfg: PTCConfig | None = None,
) -> PTCResult:
    """Run the loop at ``Ts`` over 1-D reference samples (one axis).

    It starts at rest on ``x_ref[0]`` and uses :func:`ptc_step_function` through
    ``mapaccum``.

    Parameters
    ----------
    t
        Sample times [s] at ``Ts``.
    x_ref, v_ref, a_ref
        Reference position [m], velocity and acceleration at ``t``.
    cfg
        The loop (default :class:`PTCConfig`).

    Returns
    -------
    PTCResult
        The response and the tracking error.
    """
    cfg = cfg or PTCConfig()
    xr, vr, ar = (np.asarray(q, dtype=float).reshape(-1) for q in (x_ref, v_ref, a_ref))
    n = xr.size
    if cfg.ff_accel == "average":  # mean acceleration over [k, k+1]: ZOH-matched FF
        ar = np.r_[np.diff(vr) / cfg.Ts, ar[-1]]
    step = ptc_step_function(cfg)
    # mapaccum feeds the first output back; the force output is mapped alongside
    acc = step.mapaccum("ptc_run", n)
    xv, F = acc(ca.DM([xr[0], 0.0]), np.vstack([xr, vr, ar]))
    xv = np.hstack([np.array([[xr[0]], [0.0]]), np.array(xv)[:, :-1]])
    return PTCResult(np.asarray(t, float), xr, vr, ar, xv[0], xv[1], np.array(F).reshape(-1))


def ptc_command(config: InterpConfig | None = None, goal: float = 0.05) -> np.ndarray:
    """Return the PTC study's 2 ms command.

    The PTC study's 2 ms command: rest at 0 until 16 ms, a ramp to ``goal`` [m] reaching it
    at 80 ms, rest until 100 ms (51 points at Table 2.1's ``Tsu``), like Fig. 2.8 (a) stretched
    to the thesis's Figs. 2.10-2.17 time windows (initial 16-24 ms, transient 49-55 ms,
    steady state 79-100 ms).
    """
    cfg = config or InterpConfig()
    tk = np.arange(0.0, 0.1 + cfg.Tsu / 2, cfg.Tsu)
    return np.interp(tk, [0.0, 0.016, 0.080, 0.1], [0.0, 0.0, goal, goal])


def tracking_metrics(res: PTCResult, goal: float, t_goal: float) -> dict[str, float]:
    """Return the tracking errors and the overshoots.

    Max and RMS tracking error, and overshoot beyond ``goal`` of the reference and of the
    response after ``t_goal`` (the time the reference first reaches the goal) [m].
    """
    e = res.error
    after = res.t >= t_goal - 1e-12
    sgn = 1.0 if goal >= res.x_ref[0] else -1.0
    return dict(
        max_abs_error=float(np.max(np.abs(e))),
        rms_error=float(np.sqrt(np.mean(e**2))),
        ref_overshoot=float(max(0.0, np.max(sgn * (res.x_ref[after] - goal)))),
        overshoot=float(max(0.0, np.max(sgn * (res.x[after] - goal)))),
        final_error=float(abs(res.x[-1] - goal)),
    )
