"""The LuGre demonstration cases of thesis Section 4.2.2 (Table 4.1, Figs. 4.3-4.8).

Each case simulates the rig ODE of :mod:`servoforge.models.rig` (with ``K_C = 0`` for Table
4.1's free slider) with CVODES (see :mod:`servoforge.models.integrate` for why BDF) and returns
its time series and the numbers that the thesis states:

1. constant velocity (Figs. 4.3-4.4): steady friction 1.4 N m at 1 rad/s, and the LuGre steady
   state against the Stribeck curve of Eq. 4.7 from 0.1 v_s to 100 v_s;
2. break-away under a slow torque ramp: at T_S with the corrected Eq. 4.6, far above it with
   the printed one (erratum 2);
3. micro-displacement below T_S (Figs. 4.5-4.7): presliding, no break-away, partial return;
4. linearized stiction (Eq. 4.10, Fig. 4.8): omega and zeta from the formula and fitted to a
   simulated small step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from ..models.friction import (
    friction_vector,
    lugre_function,
    lugre_steady_state_function,
    stiction_step_response,
    stribeck_function,
)
from ..models.integrate import integrate_ode
from ..models.params import LuGreParams, RigParams
from ..models.rig import rig_karnopp_function, rig_lugre_function, rig_vector

__all__ = [
    "ConstantVelocity",
    "SteadyCurve",
    "BreakAway",
    "MicroDisplacement",
    "StictionStep",
    "constant_velocity",
    "steady_curve",
    "break_away",
    "micro_displacement",
    "stiction_step",
    "linearized_stiction",
]

# Integrator tolerances for the demos: z is ~1e-5 rad, so atol 1e-13 resolves it to 1e-8 relative.
_RTOL, _ATOL = 1e-9, 1e-13


@dataclass
class ConstantVelocity:
    """Case 1: the slider driven at constant velocity ``v`` from z = 0."""

    t: np.ndarray
    z: np.ndarray
    friction: np.ndarray
    stribeck: float  # Eq. 4.7 at v
    v: float

    @property
    def steady_friction(self) -> float:
        """LuGre friction at the end of the run [N m]."""
        return float(self.friction[-1])


def constant_velocity(fric: LuGreParams, v: float = 1.0, t_end: float = 0.05) -> ConstantVelocity:
    """Integrate the bristle state at a prescribed constant velocity ``v`` [rad/s]."""
    lugre = lugre_function()
    p = friction_vector(fric)
    z, vv = ca.SX.sym("z"), ca.SX.sym("v")
    rhs = ca.Function("zdot", [z, vv], [lugre(z, vv, p)[0]])
    t = np.linspace(0.0, t_end, 501)
    zs = integrate_ode(rhs, [0.0], t, u=v, rtol=_RTOL, atol=_ATOL)[:, 0]
    tf = np.array([float(lugre(zi, v, p)[1]) for zi in zs])
    return ConstantVelocity(t, zs, tf, float(stribeck_function()(v, p)), v)


@dataclass
class SteadyCurve:
    """LuGre steady state (simulated to rest of z) against Eq. 4.7, over velocity."""

    v: np.ndarray
    lugre: np.ndarray  # simulated
    eq47: np.ndarray  # Stribeck curve, Eq. 4.7
    printed: np.ndarray  # steady state with the printed Eq. 4.6 (Ts + Tc)

    @property
    def max_rel_error(self) -> float:
        """Max |LuGre - Eq. 4.7| / |Eq. 4.7|."""
        return float(np.max(np.abs(self.lugre - self.eq47) / np.abs(self.eq47)))

    @property
    def printed_max_rel_error(self) -> float:
        """Same for the printed Eq. 4.6."""
        return float(np.max(np.abs(self.printed - self.eq47) / np.abs(self.eq47)))


def steady_curve(
    fric: LuGreParams,
    n: int = 31,
    lo: float = 0.1,
    hi: float = 100.0,
    *,
    both_directions: bool = False,
) -> SteadyCurve:
    """Steady LuGre friction at ``n`` velocities from ``lo`` v_s to ``hi`` v_s (log spaced).

    Each point integrates dz/dt at fixed v for 40 relaxation times S(v) / (sigma0 |v|) of the
    bristle state (e^-40 of the initial transient is left), then reads the friction.
    ``both_directions=True`` adds the same speeds negated (2n points, negative first).
    """
    lugre = lugre_function()
    p = friction_vector(fric)
    s0 = fric.sigma0_at(0.0)
    v = fric.vs * np.logspace(math.log10(lo), math.log10(hi), n)
    if both_directions:
        v = np.concatenate([-v[::-1], v])
    z, vv = ca.SX.sym("z"), ca.SX.sym("v")
    rhs = ca.Function("zdot", [z, vv], [lugre(z, vv, p)[0]])
    out = np.empty(v.size)
    for i, vi in enumerate(v):
        tau = fric.Ts / (s0 * abs(vi))
        zs = integrate_ode(rhs, [0.0], [0.0, 40 * tau], u=float(vi), rtol=1e-11, atol=1e-15)
        out[i] = float(lugre(zs[-1, 0], vi, p)[1])
    eq47 = np.array(stribeck_function()(ca.DM(v).T, p)).ravel()
    printed = np.array(lugre_steady_state_function(printed_eq46=True)(ca.DM(v).T, p)).ravel()
    return SteadyCurve(v, out, eq47, printed)


@dataclass
class BreakAway:
    """Case 2: torque ramp from rest; break-away when velocity first exceeds the threshold."""

    t: np.ndarray
    torque: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    friction: np.ndarray
    threshold: float
    breakaway_torque: float  # NaN if no break-away in the run
    printed_eq46: bool


def break_away(
    fric: LuGreParams,
    rig: RigParams,
    *,
    rate: float = 1.0,
    t_end: float = 4.0,
    printed_eq46: bool = False,
) -> BreakAway:
    """Apply ``T = rate * t`` from rest; break-away is the first |omega| > 10 v_s.

    The torque at that instant is returned: the thesis's "static friction read from the input
    torque when the velocity suddenly changes" (Sec. 4.3.4 (1)).
    """
    f = rig_lugre_function(printed_eq46=printed_eq46)
    p, pr = friction_vector(fric), rig_vector(rig)
    t = np.linspace(0.0, t_end, int(t_end * 10000) + 1)  # 0.1 ms: resolves T to rate*1e-4
    x = integrate_ode(
        f, [0.0, 0.0, 0.0], t, u=lambda s: rate * s, params=[pr, p], rtol=_RTOL, atol=_ATOL
    )
    torque = rate * t
    tf = np.array(f.map(t.size)(x.T, torque, pr, p)[1]).ravel()
    thr = 10.0 * fric.vs
    above = np.nonzero(np.abs(x[:, 1]) > thr)[0]
    tb = float(torque[above[0]]) if above.size else math.nan
    return BreakAway(t, torque, x[:, 0], x[:, 1], tf, thr, tb, printed_eq46)


@dataclass
class MicroDisplacement:
    """Case 3: torque ramped to ``peak`` < T_S, held, then removed."""

    t: np.ndarray
    torque: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    z: np.ndarray
    friction: np.ndarray
    theta_classical: np.ndarray  # Karnopp-simulated classical model (c), for comparison
    t_ramp: float
    t_off: float
    peak: float

    @property
    def max_displacement(self) -> float:
        """Largest |theta| [rad]."""
        return float(np.max(np.abs(self.theta)))

    @property
    def final_displacement(self) -> float:
        """|theta| at the end of the run [rad]."""
        return float(abs(self.theta[-1]))

    @property
    def held_displacement(self) -> float:
        """Theta just before the torque is removed [rad]."""
        return float(self.theta[np.searchsorted(self.t, self.t_off) - 1])


def micro_displacement(
    fric: LuGreParams,
    rig: RigParams,
    *,
    peak: float = 1.3,
    t_ramp: float = 1.0,
    t_off: float = 2.0,
    t_end: float = 3.0,
) -> MicroDisplacement:
    """Ramp the torque to ``peak`` over ``t_ramp`` s, hold until ``t_off``, then remove it."""
    f = rig_lugre_function()
    p, pr = friction_vector(fric), rig_vector(rig)

    def torque_of(s):
        return ca.if_else(s < t_ramp, peak * s / t_ramp, ca.if_else(s < t_off, peak, 0.0))

    t = np.linspace(0.0, t_end, int(t_end * 2000) + 1)
    breaks = [t_ramp, t_off]
    x = integrate_ode(
        f, [0.0, 0.0, 0.0], t, u=torque_of, params=[pr, p], breaks=breaks, rtol=_RTOL, atol=_ATOL
    )
    torque = np.where(t < t_ramp, peak * t / t_ramp, np.where(t < t_off, peak, 0.0))
    tf = np.array(f.map(t.size)(x.T, torque, pr, p)[1]).ravel()
    fk = rig_karnopp_function()
    band = [1e-3 * fric.vs, 1e-3]  # dv = 1e-3 v_s, tau_stick = 1 ms
    xk = integrate_ode(
        fk, [0.0, 0.0], t, u=torque_of, params=[pr, p, band], breaks=breaks, rtol=_RTOL, atol=_ATOL
    )
    return MicroDisplacement(
        t, torque, x[:, 0], x[:, 1], x[:, 2], tf, xk[:, 0], t_ramp, t_off, peak
    )


def linearized_stiction(fric: LuGreParams, rig: RigParams) -> tuple[float, float]:
    """Eq. 4.10: omega = sqrt(sigma0/J), zeta = (sigma1 + sigma2) / (2 sqrt(sigma0 J))."""
    s0 = fric.sigma0_at(0.0)
    omega = math.sqrt(s0 / rig.J_m)
    zeta = (fric.sigma1 + fric.sigma2) / (2.0 * math.sqrt(s0 * rig.J_m))
    return omega, zeta


@dataclass
class StictionStep:
    """Case 4: a small torque step in stiction and the fitted second-order response."""

    t: np.ndarray
    theta: np.ndarray
    fit: np.ndarray
    omega: float  # fitted natural frequency [rad/s]
    zeta: float  # fitted damping ratio [-]
    gain: float  # fitted static displacement [rad]
    omega_formula: float
    zeta_formula: float
    step: float
    extra: dict = field(default_factory=dict)


def _second_order_step(t, gain, omega, zeta):
    """Step response with static ``gain``, natural frequency ``omega`` and damping ``zeta``."""
    return stiction_step_response(t, gain * omega**2, 1.0, 2.0 * zeta * omega, omega**2)


def stiction_step(fric: LuGreParams, rig: RigParams, *, step: float = 0.01) -> StictionStep:
    """Step ``step`` N m (small against T_S, so the response is nearly linear) from rest.

    The response is fitted by least squares with a second-order step response (gain, omega,
    zeta free) over ten formula time constants; the formula values only seed the fit.
    """
    f = rig_lugre_function()
    p, pr = friction_vector(fric), rig_vector(rig)
    w0, z0 = linearized_stiction(fric, rig)
    t_end = 10.0 / (z0 * w0) if z0 < 1 else 10.0 * 2 * z0 / w0
    t = np.linspace(0.0, t_end, 2001)
    x = integrate_ode(f, [0.0, 0.0, 0.0], t, u=step, params=[pr, p], rtol=1e-10, atol=1e-16)
    theta = x[:, 0]
    g0 = step / fric.sigma0_at(0.0)

    def resid(q):
        return (_second_order_step(t, q[0] * g0, q[1] * w0, q[2] * z0) - theta) / g0

    sol = least_squares(resid, [1.0, 1.0, 1.0], x_scale=[1.0, 1.0, 1.0], xtol=1e-12, ftol=1e-12)
    gain, omega, zeta = sol.x[0] * g0, sol.x[1] * w0, sol.x[2] * z0
    fit = _second_order_step(t, gain, omega, zeta)
    rms = float(np.sqrt(np.mean((fit - theta) ** 2)) / g0)
    return StictionStep(t, theta, fit, omega, zeta, gain, w0, z0, step, {"rms_rel": rms})
