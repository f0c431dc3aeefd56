"""Friction models of thesis Section 4.2, built symbolically in CasADi.

All friction Functions take one parameter vector ``p`` with the layout :data:`FRICTION_P`
(build it with :func:`friction_vector`). One layout for every model keeps the Functions
structurally fixed, so they compose, differentiate and code-generate without branches on the
parameter set:

``(Tc, Ts, sigma2, vs, k1, k2, k3, sigma1, offset, Tc_neg, Ts_neg, sigma2_neg, vs_neg)``

A constant bristle stiffness sigma0 is stored as ``k1 = sigma0, k2 = 0, k3 = 1`` so that
sigma0(z) = k1 + k2 exp(-(z/k3)^2) (Eq. 4.33) covers both cases. Direction-dependent values
(``*_neg``) apply for v < 0; :func:`friction_vector` fills them with the v >= 0 values when
the parameter set has none.

Models
------
- Eq. 4.1 Coulomb + viscous, Eq. 4.2 with static friction, Eq. 4.3 (= 4.7) Stribeck curve.
- Karnopp's stick-slip treatment for simulating the classical models (velocity band ``dv``).
- LuGre, Eqs. 4.4-4.6 with (T_S - T_C) in g(v) (erratum 2); with sigma0(z) the steady state is
  still the Stribeck curve because g uses the same sigma0(z):
  dz/dt = v - |v| sigma0(z) z / S(v),  S(v) = T_C + (T_S - T_C) exp(-(v/v_s)^2).
- The thesis's printed Eq. 4.6, (T_S + T_C), is available (``printed_eq46=True``) only so that
  ``servoforge check`` can show what it would predict.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .errors import ParameterError
from .params import LuGreParams, StribeckParams

__all__ = [
    "FRICTION_P",
    "friction_vector",
    "directional",
    "stribeck_level",
    "stribeck_expr",
    "stribeck_smooth_expr",
    "coulomb_viscous_expr",
    "static_coulomb_viscous_expr",
    "sigma0_expr",
    "lugre_expr",
    "lugre_steady_state_expr",
    "karnopp_expr",
    "stribeck_function",
    "coulomb_viscous_function",
    "static_coulomb_viscous_function",
    "lugre_function",
    "lugre_steady_state_function",
    "karnopp_function",
    "stiction_step_response",
    "rest_deflection",
]

FRICTION_P: tuple[str, ...] = (
    "Tc",
    "Ts",
    "sigma2",
    "vs",
    "k1",
    "k2",
    "k3",
    "sigma1",
    "offset",
    "Tc_neg",
    "Ts_neg",
    "sigma2_neg",
    "vs_neg",
)
_IX = {n: i for i, n in enumerate(FRICTION_P)}


def friction_vector(p: StribeckParams) -> np.ndarray:
    """Numeric parameter vector (layout :data:`FRICTION_P`) of a classical or LuGre set.

    For classical (Stribeck) parameters the LuGre entries are k1 = k2 = 0, k3 = 1, sigma1 = 0.
    """
    if isinstance(p, LuGreParams):
        if p.deflection_dependent:
            k1, k2, k3 = p.k1, p.k2, p.k3
        else:
            k1, k2, k3 = p.sigma0, 0.0, 1.0
        sigma1 = p.sigma1
    else:
        k1, k2, k3, sigma1 = 0.0, 0.0, 1.0, 0.0
    values = {
        "Tc": p.Tc,
        "Ts": p.Ts,
        "sigma2": p.sigma2,
        "vs": p.vs,
        "k1": k1,
        "k2": k2,
        "k3": k3,
        "sigma1": sigma1,
        "offset": p.offset,
        "Tc_neg": p.negative("Tc"),
        "Ts_neg": p.negative("Ts"),
        "sigma2_neg": p.negative("sigma2"),
        "vs_neg": p.negative("vs"),
    }
    return np.array([values[n] for n in FRICTION_P], dtype=float)


def _get(p, name):
    return p[_IX[name]]


def directional(v, p, name: str):
    """Parameter ``name`` for the sign of ``v`` (``name_neg`` when v < 0)."""
    pos, neg = _get(p, name), _get(p, f"{name}_neg")
    if (
        isinstance(pos, ca.SX)
        and pos.is_constant()
        and neg.is_constant()
        and float(pos) == float(neg)
    ):
        # numeric and symmetric (generated code): no sign test, the same value either way
        return pos
    return ca.if_else(v >= 0, pos, neg)


def stribeck_level(v, p, *, printed_eq46: bool = False):
    """S(v) = T_C + (T_S -/+ T_C) exp(-(v/v_s)^2) > 0, the magnitude of the Stribeck curve.

    ``printed_eq46=True`` uses the thesis's printed (T_S + T_C) (erratum 2).
    """
    tc, ts, vs = (directional(v, p, n) for n in ("Tc", "Ts", "vs"))
    drop = ts + tc if printed_eq46 else ts - tc
    return tc + drop * ca.exp(-((v / vs) ** 2))


def stribeck_expr(v, p):
    """Eq. 4.3 / 4.7: T_fr = sgn(v) S(v) + sigma2 v + offset (0 at v = 0 besides offset)."""
    return ca.sign(v) * stribeck_level(v, p) + directional(v, p, "sigma2") * v + _get(p, "offset")


def stribeck_smooth_expr(v, p, v_eps):
    """Eq. 4.3 with sgn(v) smoothed: tanh(v / v_eps) S(v) + sigma2 v + offset.

    sgn(v) has no derivative at v = 0 and the least-squares fit of the classical model needs
    one; tanh(v / v_eps) equals sgn(v) to 1e-4 for |v| > 5 v_eps. ``v_eps`` > 0 [rad/s or
    m/s] is the velocity below which the model treats the motion as stiction; the NLS fit
    chooses it from the logs' velocity resolution (:mod:`servoforge.identify.nls.classical`).
    """
    return (
        ca.tanh(v / v_eps) * stribeck_level(v, p)
        + directional(v, p, "sigma2") * v
        + _get(p, "offset")
    )


def coulomb_viscous_expr(v, p):
    """Eq. 4.1: T_fr = sgn(v) T_C + sigma2 v (+ offset)."""
    tc = directional(v, p, "Tc")
    return ca.sign(v) * tc + directional(v, p, "sigma2") * v + _get(p, "offset")


def static_coulomb_viscous_expr(v, p):
    """Eq. 4.2: T_S at v = 0 (the value reported at rest), Eq. 4.1 otherwise."""
    return ca.if_else(v == 0, _get(p, "Ts") + _get(p, "offset"), coulomb_viscous_expr(v, p))


def sigma0_expr(z, p):
    """Eq. 4.33: sigma0(z) = k1 + k2 exp(-(z/k3)^2) (constant when k2 = 0)."""
    return _get(p, "k1") + _get(p, "k2") * ca.exp(-((z / _get(p, "k3")) ** 2))


def lugre_expr(z, v, p, *, printed_eq46: bool = False):
    """LuGre, Eqs. 4.4-4.6: return (dz/dt, T_fr).

    dz/dt = v - |v| sigma0(z) z / S(v);  T_fr = sigma0(z) z + sigma1 dz/dt + sigma2 v + offset.
    Eq. 4.6's g(v) = S(v)/sigma0 is written out so that sigma0(z) enters once.
    """
    s0 = sigma0_expr(z, p)
    dz = v - ca.fabs(v) * s0 * z / stribeck_level(v, p, printed_eq46=printed_eq46)
    t_fr = s0 * z + _get(p, "sigma1") * dz + directional(v, p, "sigma2") * v + _get(p, "offset")
    return dz, t_fr


def lugre_steady_state_expr(v, p, *, printed_eq46: bool = False):
    """Friction at constant velocity: dz/dt = 0 gives sigma0(z) z = sgn(v) S(v).

    The friction is then sgn(v) S(v) + sigma2 v + offset, whatever sigma0(z) is: with the
    corrected Eq. 4.6 this is the Stribeck curve of Eq. 4.7.
    """
    level = stribeck_level(v, p, printed_eq46=printed_eq46)
    return ca.sign(v) * level + directional(v, p, "sigma2") * v + _get(p, "offset")


def karnopp_expr(v, t_ext, p, dv, *, slip: str = "stribeck"):
    """Karnopp's stick-slip friction for simulating a classical model.

    Inside the velocity band ``|v| < dv`` the body sticks: friction balances the other
    torques ``t_ext`` up to the static level T_S (so the acceleration is zero while
    ``|t_ext| <= T_S``) and saturates at T_S beyond it (break-away). Outside the band the slip
    law applies: ``"stribeck"`` (Eq. 4.3), ``"coulomb"`` (Eq. 4.1).
    """
    slip_law = {"stribeck": stribeck_expr, "coulomb": coulomb_viscous_expr}[slip]
    ts = ca.if_else(t_ext >= 0, _get(p, "Ts"), _get(p, "Ts_neg"))
    off = _get(p, "offset")
    # In the band the offset acts like the other torques on the body.
    stick = ca.fmin(ca.fmax(t_ext - off, -ts), ts) + off
    return ca.if_else(ca.fabs(v) < dv, stick, slip_law(v, p))


def _sym(name: str, n: int = 1):
    return ca.SX.sym(name, n)


def stribeck_function() -> ca.Function:
    """``stribeck: (v, p) -> (T_fr)``, Eq. 4.3.

    Returns
    -------
    casadi.Function
        ``stribeck(v, p) -> T_fr``.
    """
    v, p = _sym("v"), _sym("p", len(FRICTION_P))
    return ca.Function("stribeck", [v, p], [stribeck_expr(v, p)], ["v", "p"], ["T_fr"])


def coulomb_viscous_function() -> ca.Function:
    """``coulomb_viscous: (v, p) -> (T_fr)``, Eq. 4.1.

    Returns
    -------
    casadi.Function
        ``coulomb_viscous(v, p) -> T_fr``.
    """
    v, p = _sym("v"), _sym("p", len(FRICTION_P))
    return ca.Function(
        "coulomb_viscous", [v, p], [coulomb_viscous_expr(v, p)], ["v", "p"], ["T_fr"]
    )


def static_coulomb_viscous_function() -> ca.Function:
    """``static_coulomb_viscous: (v, p) -> (T_fr)``, Eq. 4.2.

    Returns
    -------
    casadi.Function
        ``static_coulomb_viscous(v, p) -> T_fr``.
    """
    v, p = _sym("v"), _sym("p", len(FRICTION_P))
    return ca.Function(
        "static_coulomb_viscous",
        [v, p],
        [static_coulomb_viscous_expr(v, p)],
        ["v", "p"],
        ["T_fr"],
    )


def lugre_function(*, printed_eq46: bool = False) -> ca.Function:
    """``lugre: (z, v, p) -> (dz, T_fr)``, Eqs. 4.4-4.6 (corrected unless ``printed_eq46``).

    Parameters
    ----------
    printed_eq46
        Use Eq. 4.6 as printed (``T_S + T_C``) instead of the corrected ``T_S - T_C``.

    Returns
    -------
    casadi.Function
        ``lugre(z, v, p) -> (dz, T_fr)``.
    """
    z, v, p = _sym("z"), _sym("v"), _sym("p", len(FRICTION_P))
    dz, t_fr = lugre_expr(z, v, p, printed_eq46=printed_eq46)
    name = "lugre_printed_eq46" if printed_eq46 else "lugre"
    return ca.Function(name, [z, v, p], [dz, t_fr], ["z", "v", "p"], ["dz", "T_fr"])


def lugre_steady_state_function(*, printed_eq46: bool = False) -> ca.Function:
    """``lugre_steady: (v, p) -> (T_fr)``: the LuGre friction at constant velocity.

    Parameters
    ----------
    printed_eq46
        As for :func:`lugre_function`.

    Returns
    -------
    casadi.Function
        ``lugre_steady(v, p) -> T_fr``.
    """
    v, p = _sym("v"), _sym("p", len(FRICTION_P))
    t = lugre_steady_state_expr(v, p, printed_eq46=printed_eq46)
    return ca.Function("lugre_steady", [v, p], [t], ["v", "p"], ["T_fr"])


def karnopp_function(*, slip: str = "stribeck") -> ca.Function:
    """``karnopp: (v, T_ext, p, dv) -> (T_fr)``: see :func:`karnopp_expr`.

    Parameters
    ----------
    slip
        The slip law outside the stick band (see :func:`karnopp_expr`).

    Returns
    -------
    casadi.Function
        ``karnopp(v, T_ext, p, dv) -> T_fr``.
    """
    v, t_ext, p, dv = _sym("v"), _sym("T_ext"), _sym("p", len(FRICTION_P)), _sym("dv")
    return ca.Function(
        "karnopp",
        [v, t_ext, p, dv],
        [karnopp_expr(v, t_ext, p, dv, slip=slip)],
        ["v", "T_ext", "p", "dv"],
        ["T_fr"],
    )


def rest_deflection(p: LuGreParams, torque: float) -> float:
    """Bristle deflection z at rest that carries ``torque`` [N m]: sigma0(z) z = torque.

    At v = 0 LuGre's dz/dt is 0 for every z, so a body at rest is in equilibrium only where
    the bristles carry the net torque on it. A rig started at rest under T_ref(0) with a
    constant offset starts at torque = T_ref(0) - K_C theta(0) - offset (Eq. 4.13 with the
    offset), not at z = 0 (which would set it moving at t = 0). For sigma0(z) (Eq. 4.33) the
    root of sigma0(z) z = torque nearest 0 is returned (sigma0(z) z rises from 0 there).

    Raises
    ------
    ParameterError
        ``|torque|`` reaches the static friction of its direction (the body cannot start at
        rest), or sigma0(z) z never reaches it.
    """
    from scipy.optimize import brentq

    if torque == 0.0:
        return 0.0
    sgn = 1.0 if torque > 0 else -1.0
    ts = p.Ts if torque > 0 else p.negative("Ts")
    if abs(torque) >= ts:
        raise ParameterError(
            f"the net torque at rest ({torque:.4g} N m: T_ref(0) - K_C theta(0) - offset) "
            f"reaches the static friction T_S = {ts:.4g} N m: the body cannot start at rest",
            field=p._qual("offset"),
            hint="give an offset below T_S (and below T_S_neg)",
        )
    if not p.deflection_dependent:
        return torque / p.sigma0
    f = abs(torque)

    def g(z: float) -> float:
        return p.sigma0_at(z) * z - f

    # walk out from rest in steps of k3 / 4 to the first z with sigma0(z) z >= f (with
    # k1 > 0 it is reached by z = f / k1, since sigma0(z) z >= k1 z), then bisect that step
    z_max = f / p.k1 if p.k1 > 0 else 10 * p.k3
    step = min(p.k3 / 4, z_max)
    z = 0.0
    while g(z) < 0:
        if z >= z_max:
            raise ParameterError(
                f"sigma0(z) z never reaches the net torque at rest {torque:.4g} N m",
                field=p._qual("k1"),
                hint="check k1, k2, k3 and the offset",
            )
        z = min(z + step, z_max)
    lo = max(z - step, 0.0)
    return sgn * brentq(g, lo, z, xtol=1e-300, rtol=4 * np.finfo(float).eps)


def stiction_step_response(t, amp: float, J: float, c: float, k: float) -> np.ndarray:
    """Closed-form step response of the linearized stiction model, Eq. 4.10 / 4.34.

    Solves J x'' + c x' + k x = amp H(t), x(0) = x'(0) = 0, for any damping, t >= 0
    (c = sigma1 + sigma2, k = sigma0, plus K_C on the fixed-load rig). Numeric (numpy).
    """
    t = np.clip(np.asarray(t, dtype=float), 0.0, None)
    disc = complex(c * c - 4 * J * k)
    r1 = (-c + np.sqrt(disc)) / (2 * J)
    r2 = (-c - np.sqrt(disc)) / (2 * J)
    if abs(r1 - r2) < 1e-9 * abs(r1):
        r2 = r1 * (1 + 1e-7)  # critical damping: the limit, numerically
    with np.errstate(over="ignore", invalid="ignore"):
        h = 1 + (r2 * np.exp(r1 * t) - r1 * np.exp(r2 * t)) / (r1 - r2)
    return amp / k * np.real(h)
