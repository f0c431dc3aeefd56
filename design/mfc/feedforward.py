"""MFC feed-forward of the 2-link flexible-joint arm (thesis Sec. 3.3).

The **FF model** (``inertia="M"``, default) is the nominal arm of Eq. 3.26 at the FF state
driven through the two springs and motors of :mod:`servoforge.models.joint`:
``theta_a'' = M(theta_aFF)^-1 (K_c theta_s - C theta_aFF' - G(theta_aFF))`` (the mass
matrix follows the FF pose and the Coriolis/centripetal terms are kept; with a frozen
mass matrix and no Coriolis the plant left the model by mrad in the Sec. 3.5 move). With
``inertia="preset"`` it is Eq. 3.30 with the given J_a and the ratios frozen at
``MFCDesign.pose``, plus ``a_g = W G(theta_aFF)`` (Eq. 3.41), as the thesis writes it.
The oscillation-suppression torques (Eqs. 3.38-3.39, dots restored: ``K_V [K_P
(theta_ref - theta_a) - theta_a'] - K_a2 theta_a'' - K_a3 theta_a'''``) use the FF load
angle's derivatives **from the model's states** (Eqs. 3.40-3.45): ``theta_a''`` is the
model's load row, ``theta_a'''`` its exact time derivative along the model (``theta_s'``
from the model's own rates, no backward difference; the gravity term's derivative
**taken exactly**, where the thesis sets it to zero).
The **decoupling compensation** (Eqs. 3.49-3.63) is derived from its definition, not from
the garbled Eqs. 3.62-3.63: with ``T_i = T_iiFF + T_iCFF`` each FF load angle must obey the
isolated-link equation ``theta_ai'''' = -omega_mi theta_ai'' + omega_ai/(J_mi N_i)
T_iiFF`` (so that with Eq. 3.48's gains Eq. 3.49 holds with self-states only).
``theta_ai''''`` of the FF model is computed symbolically (Lie derivatives, gravity
included); the two conditions are affine in ``(T_LCFF, T_UCFF)`` and are solved (the 2x2
solve is the algebraic loop behind 3.62-3.63's prefactor
``omega_LL omega_UU / (omega_LL omega_UU - omega_LU omega_UL)``). Without compensation
(``compensation=False``) ``T_iCFF`` is the FF model's static gravity torque ``G_i/N_i``.

The controller of :mod:`.controllers` builds its FF torques from :func:`_ff_pieces`.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from ...models.arm import arm_functions
from .._sxgraph import sx_graph, sx_rebuild
from .design import LinkDesign, MFCDesign

__all__ = [
    "compensation_loop_matrix",
    "ff_model_function",
    "ff_open_loop_function",
]


def angle_sum_trig(exprs: list[ca.SX]) -> list[ca.SX]:
    """Rewrite ``sin(a + b)``/``cos(a + b)`` by the angle-sum identities where that is cheaper.

    The same expressions with ``sin(a + b)``/``cos(a + b)`` written by the angle-sum
    identities wherever sines or cosines of both ``a`` and ``b`` are computed anyway.

    The arm's ``G``, ``M``, ``C`` need ``theta_aL``, ``theta_aU`` and ``theta_aL +
    theta_aU``: 6 sin/cos per evaluation, 4 this way (``sin(a + b) = sin a cos b + cos a
    sin b``, ``cos(a + b) = cos a cos b - sin a sin b``); exact identities, the rounding
    differs by an ulp or two. Applied before differentiating, so the FF model's derivatives
    need no other sines either. A sum whose parts have no trig of their own (``y + c``, an
    angle and its origin) is left as it is.
    """
    trig_arg: set[int] = set()

    def note_trig(op: int, a: tuple[int, ...], ops: dict[int, int]) -> None:
        if op in (ca.OP_SIN, ca.OP_COS):
            trig_arg.add(a[0])

    g = sx_graph(exprs, "angle_sum", note_trig)
    ops, ins = g.ops, g.ins

    def by_identities(op: int, a: tuple[int, ...], val: dict[int, ca.SX]) -> ca.SX | None:
        if (
            op in (ca.OP_SIN, ca.OP_COS)
            and ops[a[0]] == ca.OP_ADD
            and all(j in trig_arg for j in ins[a[0]])
        ):
            u, v = (val[j] for j in ins[a[0]])
            su, cu, sv, cv = ca.sin(u), ca.cos(u), ca.sin(v), ca.cos(v)
            return su * cv + cu * sv if op == ca.OP_SIN else cu * cv - su * sv
        return None

    return sx_rebuild(g, by_identities)


def _ff_law(
    links: Sequence[LinkDesign], r: ca.SX, y: ca.SX, y1: ca.SX, y2: ca.SX, y3: ca.SX
) -> ca.SX:
    """Return each link's own FF torque ``T_ii`` (Eqs. 3.38-3.39, dots restored), a row a link.

    ``y``..``y3``: the FF load angles and their first three derivatives; ``r``: the reference.
    Shared by the 2-link (:func:`_ff_pieces`) and the n-joint FF model (``nlink``).
    """
    T_ii = []
    for i, ld in enumerate(links):
        T_ii.append(
            ld.N
            * ld.J_T
            * (
                ld.K_VFF * (ld.K_PFF * (r[i] - y[i]) - y1[i])
                - ld.K_a2FF * y2[i]
                - ld.K_a3FF * y3[i]
            )
        )
    return ca.vertcat(*T_ii)


def _ff_result(
    J: ca.SX,
    f_T: ca.SX,
    Tsym: ca.SX,
    T_ii: ca.SX,
    T_c: ca.SX,
    y2: ca.SX,
    y3: ca.SX,
    G: ca.SX,
) -> dict[str, ca.SX]:
    """Return the FF pieces: the total FF torque (own plus compensation) and the model it drives.

    Shared by the 2-link (:func:`_ff_pieces`) and the n-joint FF model (``nlink``).
    """
    T_ff = T_ii + T_c
    return {
        "J_loop": J,
        "f_T": f_T,
        "T_sym": Tsym,
        "dx": ca.substitute(f_T, Tsym, T_ff),
        "T_ii": T_ii,
        "T_c": T_c,
        "T_ff": T_ff,
        "y2": y2,
        "y3": y3,
        "G": G,
    }


def _ff_pieces(d: MFCDesign, x: ca.SX, r: ca.SX, c: ca.SX | None = None) -> dict[str, ca.SX]:
    """FF model drift, derivatives of the FF load angles and all FF torques (symbolic in x).

    ``c``: link-side origin of the angle states (``x``'s angles and ``r`` relative to
    ``(N c, c)``, see :func:`discrete_controller`); None: absolute angles.
    """
    A, B = ca.DM(d.A_ff), ca.DM(d.B_ff)
    y = ca.vertcat(x[2], x[6])  # FF load angles (relative to c if given)
    q = y if c is None else y + c  # absolute: gravity and M(q) need them
    p_arm = ca.DM(list(d.p_arm))
    G = arm_functions()["G"](q, p_arm)
    if d.ff_nonlinear:
        # load rows: theta_a'' = M^-1 (K_c theta_s - C theta_a' - G) at the FF state (Eq. 3.26)
        dq = ca.vertcat(x[3], x[7])
        M = arm_functions()["M"](q, p_arm)
        Cdq = arm_functions()["Cdq"](q, dq, p_arm)
        # 4 sin/cos instead of 6 per evaluation (theta_aL + theta_aU by the identities)
        G, M, Cdq = angle_sum_trig([G, M, Cdq])
        tau = ca.vertcat(d.L.K_c * (x[0] / d.L.N - x[2]), d.U.K_c * (x[4] / d.U.N - x[6]))
        Minv = ca.inv(M)
        b = tau - Cdq - G
        acc = ca.mtimes(Minv, b)
    else:
        # load rows of Eq. 3.30 (ratios and J_a frozen at the pose) minus a_g of Eq. 3.41
        W = ca.DM([[1 / d.L.J_a, -d.r_LU / d.L.J_a], [-d.r_UL / d.U.J_a, 1 / d.U.J_a]])
        acc = None

    def f(T):
        lin = ca.mtimes(A, x) + ca.mtimes(B, T)
        if acc is None:
            a_g = ca.mtimes(W, G)
            return lin - ca.vertcat(0, 0, 0, a_g[0], 0, 0, 0, a_g[1])
        return ca.vertcat(lin[0:3], acc[0], lin[4:7], acc[1])

    Tsym = ca.SX.sym("T_ff", 2)
    f_T = f(Tsym)
    f0 = f(ca.DM.zeros(2))
    y1 = ca.vertcat(x[3], x[7])
    y2 = ca.vertcat(f0[3], f0[7])  # Eqs. 3.42-3.43 (torque-free)
    if acc is None:
        y3 = ca.jtimes(y2, x, f0)  # Eqs. 3.44-3.45, a_g' exact
    else:
        # Eqs. 3.44-3.45 and the 4th derivative by differentiating M theta_a'' = b (= tau -
        # C theta_a' - G) along the model: M y3 = b' - M' y2 and M y4 = b'' - M'' y2 -
        # 2 M' y3, with the accelerations as symbols (a2, a3) while differentiating: M^-1 is
        # applied, never differentiated (the derivatives of AD through M^-1 b, in a fraction
        # of the flops)
        a2, a3 = ca.SX.sym("a2", 2), ca.SX.sym("a3", 2)
        v = ca.vertcat(f_T[0:3], a2[0], f_T[4:7], a2[1])  # x' with theta_a'' as a symbol

        def ddt(e: ca.SX) -> ca.SX:
            ev = ca.vec(e)
            return ca.reshape(ca.jtimes(ev, x, v) + ca.jtimes(ev, a2, a3), e.shape)

        b1, M1 = ddt(b), ddt(M)
        y3 = ca.substitute(ca.mtimes(Minv, b1 - ca.mtimes(M1, a2)), a2, y2)
        # M y4, affine in the FF torque
        My4 = ddt(b1) - ca.mtimes(ddt(M1), a2) - 2 * ca.mtimes(M1, a3)
        My4 = ca.substitute(ca.substitute(My4, a3, y3), a2, y2)
    T_ii = _ff_law(d.links, r, y, y1, y2, y3)
    if d.compensation:
        c = ca.vertcat(*[ld.omega_a / (ld.J_m * ld.N) for ld in d.links])
        w_m = ca.vertcat(d.L.omega_m, d.U.omega_m)
        target = -w_m * y2 + c * T_ii
        if acc is None:
            y4 = ca.jtimes(y3, x, f_T)  # affine in the FF torque
            Tc = ca.SX.sym("T_c", 2)
            res = ca.substitute(y4, Tsym, T_ii + Tc) - target
            J = ca.jacobian(res, Tc)
            T_c = -ca.solve(J, ca.substitute(res, Tc, ca.DM.zeros(2)))
        else:
            # y4 = M^-1 (My4(T_ii) + J_b T_c) = target with J_b = dMy4/dT constant (the torque
            # enters b'' through the springs' twist only): T_c = -J_b^-1 (My4(T_ii) - M target),
            # the loop matrix M^-1 J_b without inverting it
            J_b = ca.jacobian(My4, Tsym)
            if not J_b.is_constant():
                raise ValueError("the FF model's torque must enter its 4th derivative linearly")
            J_b = np.array(ca.DM(J_b))
            J = ca.mtimes(Minv, ca.DM(J_b))
            res_M = ca.substitute(My4, Tsym, T_ii) - ca.mtimes(M, target)
            T_c = -ca.mtimes(ca.DM(np.linalg.inv(J_b)), res_M)
    else:
        J = ca.SX.eye(2)
        # no decoupling: only the FF model's static gravity holding torque G_i / N_i
        T_c = ca.vertcat(G[0] / d.L.N, G[1] / d.U.N)
    return _ff_result(J, f_T, Tsym, T_ii, T_c, y2, y3, G)


def compensation_loop_matrix(d: MFCDesign) -> np.ndarray:
    """Return the 2x2 matrix of the decoupling conditions' solve, at rest at the design pose.

    ``J[i, j]`` is the derivative of link i's 4th-derivative condition with respect to
    ``T_jCFF``; normalized by its diagonal, the inverse of its determinant is the prefactor
    of Eqs. 3.62-3.63.

    Parameters
    ----------
    d
        The design (without the decoupling compensation the matrix is the identity).

    Returns
    -------
    np.ndarray
        ``J``, shape (2, 2).
    """
    x = ca.SX.sym("x", 8)
    r = ca.SX.sym("r", 2)
    J = _ff_pieces(d, x, r)["J_loop"]
    x0 = np.zeros(8)
    x0[2], x0[6] = d.pose
    return np.array(ca.Function("mfc_jloop", [x, r], [J])(x0, list(d.pose)))


def ff_model_function(d: MFCDesign) -> ca.Function:
    """Build the closed FF loop (continuous) as a CasADi Function.

    Parameters
    ----------
    d
        The design.

    Returns
    -------
    ca.Function
        ``mfc_ff(x_ff[8], theta_aref[2]) -> (dx, T_ii, T_c, T_ff)``: the FF state's derivative,
        each link's own FF torque ``T_ii``, the decoupling compensation ``T_c`` (without
        compensation: the static gravity holding torque) and their sum ``T_ff`` [N m].
    """
    x = ca.SX.sym("x_ff", 8)
    r = ca.SX.sym("theta_aref", 2)
    ff = _ff_pieces(d, x, r)
    return ca.Function(
        "mfc_ff",
        [x, r],
        [ff["dx"], ff["T_ii"], ff["T_c"], ff["T_ff"]],
        ["x_ff", "theta_aref"],
        ["dx", "T_ii", "T_c", "T_ff"],
    )


def ff_open_loop_function(d: MFCDesign) -> ca.Function:
    """Build the FF model alone, driven by a given motor torque, as a CasADi Function.

    The model the FF torques are computed for (Eq. 3.26 at the FF state with
    ``d.ff_nonlinear``, else Eq. 3.30 frozen at ``d.pose`` plus ``a_g = W G``, Eq. 3.41),
    without its FF law: for comparing the two forms and the plant.

    Parameters
    ----------
    d
        The design.

    Returns
    -------
    ca.Function
        ``mfc_ff_open(x_ff[8], T_ff[2]) -> dx``.
    """
    x = ca.SX.sym("x_ff", 8)
    T = ca.SX.sym("T_ff", 2)
    ff = _ff_pieces(d, x, ca.DM(list(d.pose)))
    dx = ca.substitute(ff["f_T"], ff["T_sym"], T)
    return ca.Function("mfc_ff_open", [x, T], [dx], ["x_ff", "T_ff"], ["dx"])
