"""MFC gains of thesis Secs. 3.3.1 and 3.4 derived from the 2-inertia link model.

Nothing here is typed in from Eqs. 3.48, 3.67 or 3.78-3.79. Each gain set is obtained the way
the thesis says it was chosen, by matching a characteristic polynomial:

- **FF loop** (Eqs. 3.38-3.39, 3.46-3.48): the isolated link of
  :func:`servoforge.models.joint.joint_function` driven by
  ``T = N J_T {K_V [K_P (theta_ref - theta_a) - theta_a'] - K_a2 theta_a'' - K_a3 theta_a'''}``
  with ``theta_a''`` and ``theta_a'''`` expressed in the link's states (the model's own
  derivatives). ``det(sI - A_cl)`` is computed symbolically; its coefficients are affine in
  ``(K_V K_P, K_V, K_a2, K_a3)`` and are solved to equal those of ``(s + w_g)^4`` (Eq. 3.47).
- **observer** (Eqs. 3.64-3.67): the link model augmented by a constant load-disturbance
  acceleration ``u_d`` and measured motor angle; ``det(sI - (A_o - l C))`` is affine in ``l`` and
  is solved to equal ``(s + eta)^5``.
- **FB loop** (Eqs. 3.76-3.79): ``K_V = 2 pi f_gFB`` is given; ``K_P`` is solved so that the PD
  loop on the *rigid* total inertia ``J_T`` has a double pole, ``(s + K_V/2)^2``. This is the
  only reading of ``K_P = K_V/4`` as a pole placement; on the flexible link it is not one
  (see :func:`fb_flexible_poles`).

``J_T = J_m + J_a / N^2`` is the total inertia seen from the motor (so ``N J_T theta_a''`` is
the motor torque that accelerates the rigid link, Eq. 3.38); ``J_min``/``omega_min`` of the OCR
text are ``J_mn`` and ``omega_mn`` (erratum 7). All quantities are SI: rad, s, kg m^2, N m.
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from ...models.joint import joint_function

__all__ = [
    "LINK_P",
    "char_poly_coeffs",
    "ff_law",
    "ff_gain_function",
    "observer_matrices",
    "observer_gain_function",
    "fb_gain_function",
    "printed_eq348",
    "printed_eq367",
    "total_inertia",
    "link_ff_closed_loop",
    "observer_error_matrix",
    "fb_flexible_poles",
]

#: Link parameters the gain Functions take: motor inertia, spring, ratio, load inertia.
LINK_P: tuple[str, ...] = ("J_m", "K_c", "N", "J_a")


def total_inertia(J_m, N, J_a):
    """``J_T = J_m + J_a / N^2`` [kg m^2], motor side."""
    return J_m + J_a / N**2


def char_poly_coeffs(A: ca.SX, s: ca.SX | None = None) -> list[ca.SX]:
    """Coefficients ``[c_0, ..., c_{n-1}]`` of ``det(sI - A) = s^n + c_{n-1} s^{n-1} + ...``.

    Symbolic: the determinant is expanded by CasADi and ``c_k = (1/k!) d^k det / ds^k`` at 0.
    """
    n = A.shape[0]
    s = ca.SX.sym("s") if s is None else s
    d = ca.det(s * ca.SX.eye(n) - A)
    out, dk = [], d
    for k in range(n):
        out.append(ca.simplify(ca.substitute(dk, s, 0) / math.factorial(k)))
        dk = ca.jacobian(dk, s)
    return out


def _link_symbols():
    J_m, K_c, N, J_a = (ca.SX.sym(n) for n in LINK_P)
    return J_m, K_c, N, J_a


def _link_rhs(x, T, J_m, K_c, N, J_a):
    return joint_function()(x, T, ca.vertcat(J_m, K_c, N), J_a)[0]


def ff_law(x, theta_ref, gains, J_m, K_c, N, J_a):
    """Eq. 3.38 on the isolated link: the oscillation-suppression torque from load states.

    ``theta_a''`` and ``theta_a'''`` are the link model's own (the first is the load row of the
    model, the second its time derivative along the drift; the torque does not enter either).
    ``gains = (K_P, K_V, K_a2, K_a3)``.
    """
    K_P, K_V, K_a2, K_a3 = gains
    f0 = _link_rhs(x, 0, J_m, K_c, N, J_a)
    dd = f0[3]
    ddd = ca.jtimes(dd, x, f0)
    J_T = total_inertia(J_m, N, J_a)
    return N * J_T * (K_V * (K_P * (theta_ref - x[2]) - x[3]) - K_a2 * dd - K_a3 * ddd)


def link_ff_closed_loop(gains, J_m, K_c, N, J_a) -> tuple[ca.SX, ca.SX]:
    """``(A_cl, B_cl)`` of one link under the FF law (4 states, input theta_ref)."""
    x, r = ca.SX.sym("x", 4), ca.SX.sym("r")
    T = ff_law(x, r, gains, J_m, K_c, N, J_a)
    dx = _link_rhs(x, T, J_m, K_c, N, J_a)
    z = ca.DM.zeros(5)
    A = ca.substitute(ca.jacobian(dx, x), ca.vertcat(x, r), z)
    B = ca.substitute(ca.jacobian(dx, r), ca.vertcat(x, r), z)
    return A, B


def _solve_affine(coeffs: list[ca.SX], unknowns: ca.SX, targets: list[ca.SX]) -> ca.SX:
    """Solve ``coeffs(unknowns) = targets`` for coefficients affine in the unknowns."""
    res = ca.vertcat(*coeffs) - ca.vertcat(*targets)
    J = ca.jacobian(res, unknowns)
    r0 = ca.substitute(res, unknowns, ca.DM.zeros(unknowns.shape))
    return ca.simplify(-ca.solve(J, r0))


def _binomial_targets(w, n: int) -> list:
    """Coefficients c_0..c_{n-1} of ``(s + w)^n``."""
    return [math.comb(n, k) * w ** (n - k) for k in range(n)]


@lru_cache(maxsize=1)
def ff_gain_function() -> ca.Function:
    """``ff_gains(J_m, K_c, N, J_a, w_g) -> (K_P, K_V, K_a2, K_a3)`` (Eq. 3.48, derived).

    Units: ``K_P`` [1/s], ``K_V`` [1/s] (times K_P: 1/s^2 on the angle error), ``K_a2`` [-],
    ``K_a3`` [s]; ``w_g = 2 pi f_gFF`` [rad/s].
    """
    J_m, K_c, N, J_a = _link_symbols()
    w = ca.SX.sym("w_g")
    # unknowns k = (K_V K_P, K_V, K_a2, K_a3): the closed-loop coefficients are affine in them
    k = ca.SX.sym("k", 4)
    K_V = k[1]
    gains = (k[0] / K_V, K_V, k[2], k[3])
    A, _ = link_ff_closed_loop(gains, J_m, K_c, N, J_a)
    sol = _solve_affine(char_poly_coeffs(A), k, _binomial_targets(w, 4))
    K_P = sol[0] / sol[1]
    return ca.Function(
        "ff_gains",
        [J_m, K_c, N, J_a, w],
        [K_P, sol[1], sol[2], sol[3]],
        [*LINK_P, "w_g"],
        ["K_P", "K_V", "K_a2", "K_a3"],
    )


def observer_matrices(J_m, K_c, N, J_a) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``(A_o, B_o, C_o)`` of Eq. 3.64: link states + disturbance acceleration ``u_d``.

    States ``[theta_m, theta_m', theta_a, theta_a', u_d]``, input ``u_ref = T_ref / J_m``
    (Eq. 3.65), output ``theta_m``; ``u_d = T_d / J_a`` (Eq. 3.66) is constant in the model
    and acts on the load (``J_a theta_a'' = K_c theta_s + T_d``).
    """
    x, T = ca.SX.sym("x", 4), ca.SX.sym("T")
    dx = _link_rhs(x, T, J_m, K_c, N, J_a)
    z = ca.DM.zeros(5)
    A = ca.substitute(ca.jacobian(dx, x), ca.vertcat(x, T), z)
    Bt = ca.substitute(ca.jacobian(dx, T), ca.vertcat(x, T), z)
    A_o = ca.SX.zeros(5, 5)
    A_o[:4, :4] = A
    A_o[3, 4] = 1.0
    B_o = ca.vertcat(Bt * J_m, 0)  # per unit of u_ref
    C_o = ca.SX.zeros(1, 5)
    C_o[0, 0] = 1.0
    return A_o, B_o, C_o


def observer_error_matrix(l, J_m, K_c, N, J_a) -> ca.SX:
    """``A_o - l C_o``: the observer's error dynamics."""
    A_o, _, C_o = observer_matrices(J_m, K_c, N, J_a)
    return A_o - ca.mtimes(l, C_o)


@lru_cache(maxsize=1)
def observer_gain_function() -> ca.Function:
    """``ob_gains(J_m, K_c, N, J_a, eta) -> l`` (5), Eq. 3.67 derived; ``eta = 2 pi f_gOB``.

    Units: ``l_1`` [1/s], ``l_2`` [1/s^2], ``l_3`` [1/s^3 * rad_load/rad_motor ...]: each ``l_k``
    maps the motor-angle error [rad] to the rate of the k-th state.
    """
    J_m, K_c, N, J_a = _link_symbols()
    eta = ca.SX.sym("eta")
    l = ca.SX.sym("l", 5)
    A = observer_error_matrix(l, J_m, K_c, N, J_a)
    sol = _solve_affine(char_poly_coeffs(A), l, _binomial_targets(eta, 5))
    return ca.Function("ob_gains", [J_m, K_c, N, J_a, eta], [sol], [*LINK_P, "eta"], ["l"])


@lru_cache(maxsize=1)
def fb_gain_function() -> ca.Function:
    """``fb_gains(w_fb) -> (K_P, K_V)``: ``K_V = w_fb``; K_P for a double pole on rigid J_T.

    The PD of Eq. 3.76 on a rigid inertia ``J_T`` closes ``s^2 + K_V s + K_V K_P``; its
    discriminant ``K_V^2 - 4 K_V K_P`` is linear in ``K_P`` and is solved for zero.
    """
    w = ca.SX.sym("w_fb")
    K_P = ca.SX.sym("K_P")
    s = ca.SX.sym("s")
    # rigid-J_T loop as a 2-state matrix: x = [e, e'], J_T e'' = -J_T K_V (K_P e + e')
    A = ca.SX.zeros(2, 2)
    A[0, 1] = 1
    A[1, 0] = -w * K_P
    A[1, 1] = -w
    c0, c1 = char_poly_coeffs(A, s)
    disc = c1**2 - 4 * c0
    sol = ca.simplify(-ca.substitute(disc, K_P, 0) / ca.jacobian(disc, K_P))
    return ca.Function("fb_gains", [w], [sol, w], ["w_fb"], ["K_P", "K_V"])


# --- the thesis's printed forms, as oracles for the check rows only ----------------------
def printed_eq348(J_m, K_c, N, J_a, w):
    """Eq. 3.48 as printed, read with erratum 7 (J_min -> J_mn, omega_min -> omega_mn)."""
    J_T = J_m + J_a / N**2
    w_a = K_c / J_a
    w_m = K_c / (J_m * N**2) + K_c / J_a
    q = J_m / (J_T * w_a)
    return w / 4, 4 * w**3 * q, (6 * w**2 - w_m) * q, 4 * w * q


def printed_eq367(J_m, K_c, N, J_a, eta):
    """Eq. 3.67 as printed, read with erratum 7 (omega_an = K_cn/J_an)."""
    w_a = K_c / J_a
    w_m = K_c / (J_m * N**2) + K_c / J_a
    f = J_m * N / K_c
    return np.array(
        [
            5 * eta,
            10 * eta**2 - w_m,
            (10 * eta**3 - 5 * eta * w_a) * f,
            (5 * eta**4 - (10 * eta**2 - w_m) * w_a) * f,
            eta**5 * f,
        ]
    )


def fb_flexible_poles(J_m, K_c, N, J_a, K_P, K_V) -> np.ndarray:
    """Poles of the PD loop of Eq. 3.76 alone on the flexible link (ideal velocity).

    ``T = -J_T K_V (K_P theta_m + theta_m')`` on the isolated 2-inertia link.
    """
    x = ca.SX.sym("x", 4)
    J_T = total_inertia(J_m, N, J_a)
    T = -J_T * K_V * (K_P * x[0] + x[1])
    dx = _link_rhs(x, T, J_m, K_c, N, J_a)
    A = np.array(ca.Function("fbcl", [x], [ca.jacobian(dx, x)])(np.zeros(4)))
    return np.linalg.eigvals(A)
