"""Model-based LuGre friction compensation for the servo-rate controller (thesis future work).

Feed-forward of the friction the identified LuGre model (Eqs. 4.4-4.6, 4.33;
:func:`servoforge.models.friction.lugre_expr`) predicts at the commanded motor speed
``v = N theta_aref'`` (the interpolator's velocity command, not a difference of measured
angles), added to the controller's torque on each motor.

The bristle state needs a discrete update that stays stable at the servo period for any
stiffness. With ``v`` held over a tick (zero-order hold) and ``sigma_0`` frozen at the tick's
start, LuGre's bristle equation is *linear* in ``z``::

    dz/dt = b - a z,   b = v,   a = |v| sigma_0(z_k) / S(v) >= 0

(``a`` and ``b`` are taken from the model expression itself: ``b`` its value at ``z = 0``,
``a`` minus its derivative in ``z``). Its exact solution over ``Ts`` is::

    z_{k+1} = z_k exp(-a Ts) + b Ts phi(a Ts),   phi(x) = (1 - exp(-x)) / x

whose multiplier ``exp(-a Ts)`` lies in ``(0, 1]`` for every ``a``: unconditionally stable,
and exact for a constant ``sigma_0`` (Table 4.1). For a deflection-dependent ``sigma_0(z)``
(Eq. 4.33) an implicit-Euler predictor (multiplier ``1/(1 + a Ts)`` in ``(0, 1]``, no exp)
gives the midpoint, and the exact step is taken with ``sigma_0`` there (still a multiplier
``exp(-a Ts)`` in ``(0, 1]``). ``b Ts phi(a Ts)`` is evaluated as ``(b/a)(1 - exp(-a Ts))``
(``b/a`` the steady deflection): one exp per step and no small-x branch.
Explicit Euler (``method="euler"``, kept to show the point) multiplies by ``1 - a Ts``,
unstable once ``a Ts > 2``: for Table 4.1's ``sigma_0 = 1e5`` N m/rad that is any speed
above ``2 S(v) / (sigma_0 Ts)`` = 0.16 rad/s.
The friction torque is the model's ``T_fr`` at the updated state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca

from ..models.friction import FRICTION_P, friction_vector, lugre_expr, sigma0_expr
from ..models.params import LuGreParams
from ._sxgraph import sx_graph, sx_rebuild

__all__ = [
    "FrictionCompensation",
    "bristle_update_expr",
    "friction_comp_function",
    "shared_reciprocals",
]

_K1, _K2 = FRICTION_P.index("k1"), FRICTION_P.index("k2")


def _linear_coeffs(s0, v, p):
    """Return ``(a, b)`` of the bristle equation ``dz/dt = b - a z``.

    Return ``(a, b)`` of the bristle equation ``dz/dt = b - a z`` with sigma_0 frozen at the value
    ``s0``, taken from the model expression.
    """
    # the same parameter vector with k1 = s0, k2 = 0: sigma_0 constant
    pf = ca.vertcat(p[:_K1], s0, 0, p[_K2 + 1 :])
    zeta = ca.SX.sym("zeta")
    dz_lin, _ = lugre_expr(zeta, v, pf)
    a = ca.substitute(-ca.jacobian(dz_lin, zeta), zeta, 0)  # affine: slope independent of zeta
    b = ca.substitute(dz_lin, zeta, 0)
    return a, b


def _exact_step(z, z_sigma, v, p, Ts: float):
    """Step the bristle state exactly (sigma_0 frozen).

    Exact solution over ``Ts`` of the bristle equation with sigma_0 frozen at
    ``sigma0(z_sigma)`` (linear in z): ``z e + (b/a) (1 - e)``, ``e = exp(-a Ts)``.

    ``b/a = sgn(v) S(v)/sigma_0`` is the steady deflection, bounded for every v != 0; at
    ``a = 0`` (v = 0) ``e = 1`` and the step is ``z`` (``a`` replaced by 1 in the unused
    quotient). The same value as ``z e + b Ts phi(a Ts)``, ``phi(x) = (1 - e^-x)/x``, without
    its small-x series branch: ``1 - e`` carries an absolute error of one ulp, i.e. one ulp of
    the steady deflection in ``z``.
    """
    a, b = _linear_coeffs(sigma0_expr(z_sigma, p), v, p)
    e = ca.exp(-a * Ts)
    return z * e + b / ca.if_else(a > 0, a, 1) * (1 - e)


def _implicit_step(z, s0, v, p, Ts: float):
    """Step the bristle state by implicit Euler (sigma_0 frozen).

    Implicit Euler over ``Ts`` with sigma_0 = ``s0``: ``(z + b Ts) / (1 + a Ts)``, a convex
    combination of ``z`` and the steady deflection (multiplier ``1/(1 + a Ts)`` in (0, 1]);
    the predictor of the midpoint, one exp cheaper than the exact step.
    """
    a, b = _linear_coeffs(s0, v, p)
    return (z + b * Ts) / (1 + a * Ts)


def _constant_sigma0(p) -> bool:
    k2 = p[_K2]
    return bool(k2.is_constant() and float(k2) == 0.0)


def bristle_update_expr(z, v, p, Ts: float, method: str = "exact", s0=None):
    """One tick of the bristle state: returns ``(z_next, T_fr(z_next, v))`` as SX.

    ``p`` is a friction vector (:data:`~servoforge.models.friction.FRICTION_P` layout);
    ``method`` ``"exact"`` (see the module docstring) or ``"euler"``; ``s0``: ``sigma0(z)``
    if known (the value cached from the last tick; computed when None).
    """
    if method not in ("exact", "euler"):
        raise ValueError(f"method must be 'exact' or 'euler', got {method!r}")
    p = ca.SX(ca.DM(p)) if not isinstance(p, ca.SX) else p
    if method == "euler":
        dz, _ = lugre_expr(z, v, p)
        z1 = z + Ts * dz
    else:
        if _constant_sigma0(p):  # sigma_0 constant: one exact step is the exact solution
            z1 = _exact_step(z, z, v, p, Ts)
        else:
            s0 = sigma0_expr(z, p) if s0 is None else s0
            zp = _implicit_step(z, s0, v, p, Ts)  # predictor, sigma_0 at z_k
            z1 = _exact_step(z, (z + zp) / 2, v, p, Ts)  # exact, sigma_0 at the midpoint
    _, t_fr = lugre_expr(z1, v, p)
    return z1, t_fr


@dataclass(frozen=True)
class FrictionCompensation:
    """LuGre friction feed-forward on the two motors (``None``: no compensation on that one).

    Attributes
    ----------
    params
        ``(L, U)`` identified :class:`~servoforge.models.params.LuGreParams` (motor side).
    Ts
        Servo period [s].
    method
        Bristle update, ``"exact"`` (default) or ``"euler"`` (to show its instability).
    """

    params: tuple[LuGreParams | None, LuGreParams | None]
    Ts: float = 125e-6
    method: str = "exact"

    @property
    def n_state(self) -> int:
        """Return the state size, 4: both deflections and their sigma_0.

        ``[z_L, z_U, sigma0(z_L), sigma0(z_U)]``: the deflections and their sigma_0, kept
        from the last tick (the next tick's predictor needs it: one exp less per motor).
        """
        return 4

    def init_state(self) -> ca.DM:
        """Relaxed bristles, ``z = 0``, and ``sigma0(0)`` (0 for an axis without)."""
        s0 = [
            0.0 if prm is None else float(sigma0_expr(0.0, ca.DM(friction_vector(prm))))
            for prm in self.params
        ]
        return ca.DM([0.0, 0.0, *s0])

    @property
    def diag_names(self) -> tuple[str, ...]:
        """Return the names of the compensation's diagnostic outputs."""
        return ("T_frL_comp", "T_frU_comp", "z_L", "z_U")

    def function(self) -> ca.Function:
        """Return the compensation Function: one tick for both motors.

        ``friction_comp(x[4], v_m[2]) -> (x_next[4], T_comp[2])``: one tick for both motors
        (``x`` see :attr:`n_state`, start at :meth:`init_state`; ``v_m`` motor speed commands
        [rad/s], ``T_comp`` the predicted friction [N m]).
        """
        return friction_comp_function(self.params, self.Ts, self.method)


def shared_reciprocals(exprs: list[ca.SX]) -> list[ca.SX]:
    """Rewrite divisions by a shared divisor as one reciprocal and multiplications.

    ``x/d``, ``y/d`` -> ``r = 1/d``, ``x r``, ``y r`` where several divisions share ``d``.

    LuGre divides by the Stribeck level ``S(v)`` three times per motor and tick (the
    predictor's and the exact step's ``a = |v| sigma_0 / S``, ``dz/dt`` in ``T_fr``): one
    division (14 cycles on the Cortex-M4F) and three multiplications instead. Each quotient
    moves by at most an ulp or so (``x * fl(1/d)`` instead of ``fl(x/d)``). Divisions by a
    constant are left alone (the compilers fold them). The reciprocal is ``2/(2d)``, exactly
    ``fl(1/d)`` for ``|d| < FLT_MAX/2`` (CasADi would fold ``x * (1/d)`` back into ``x/d``).
    """
    uses: dict[int, int] = {}

    def count_divisors(op: int, a: tuple[int, ...], ops: dict[int, int]) -> None:
        if op == ca.OP_DIV and ops[a[1]] != ca.OP_CONST:
            uses[a[1]] = uses.get(a[1], 0) + 1

    recip: dict[int, ca.SX] = {}

    def by_reciprocal(op: int, a: tuple[int, ...], val: dict[int, ca.SX]) -> ca.SX | None:
        if op == ca.OP_DIV and uses.get(a[1], 0) > 1:
            if a[1] not in recip:
                # 2/(2d): exactly fl(1/d) (2d is exact); written so because CasADi folds
                # x * (1/d) back into x/d
                recip[a[1]] = 2 / (2 * val[a[1]])
            return val[a[0]] * recip[a[1]]
        return None

    return sx_rebuild(sx_graph(exprs, "recip", count_divisors), by_reciprocal)


def friction_comp_function(
    params: Sequence[LuGreParams | None], Ts: float, method: str = "exact"
) -> ca.Function:
    """See :meth:`FrictionCompensation.function`.

    Divisions by a shared divisor are one reciprocal (:func:`shared_reciprocals`).

    Parameters
    ----------
    params
        The LuGre parameters of the two motors (None: no compensation on that motor).
    Ts
        The tick [s].
    method
        ``"exact"`` or ``"euler"`` (implicit Euler) bristle step.

    Returns
    -------
    casadi.Function
        ``friction_comp(x[4], v_m[2]) -> (x_next[4], T_comp[2])``.
    """
    x = ca.SX.sym("x", 4)
    v = ca.SX.sym("v_m", 2)
    zn, sn, tc = [], [], []
    for i, prm in enumerate(params):
        if prm is None:
            zn.append(ca.SX(0))
            sn.append(ca.SX(0))
            tc.append(ca.SX(0))
            continue
        if not isinstance(prm, LuGreParams):
            raise TypeError("friction compensation needs LuGre parameters ([friction] section)")
        p = ca.SX(ca.DM(friction_vector(prm)))
        z1, t = bristle_update_expr(x[i], v[i], p, Ts, method, s0=x[2 + i])
        zn.append(z1)
        sn.append(sigma0_expr(z1, p))  # the same subexpression as in T_fr (merged by CSE)
        tc.append(t)
    x_next, t_comp = shared_reciprocals([ca.vertcat(*zn, *sn), ca.vertcat(*tc)])
    return ca.Function(
        "friction_comp",
        [x, v],
        [x_next, t_comp],
        ["x", "v_m"],
        ["x_next", "T_comp"],
    )
