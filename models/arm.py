"""Planar 2-link arm of thesis Section 3.2.1: energies -> Euler-Lagrange -> M, C, G.

Nothing here is typed in from the thesis's closed forms. The kinetic and potential energies
of the two rigid links (Table 3.1, with the centroidal inertias I_L, I_U that Eq. 3.23 adds)
are written from the kinematics of Fig. 3.4; CasADi differentiates them:

- ``M(q) = d^2 K / d qdot^2`` (K is quadratic in qdot),
- the Euler-Lagrange residual ``d/dt(dL/dqdot) - dL/dq`` (Eq. 3.15) by the chain rule,
- ``C(q, qdot)`` from the Christoffel symbols of M, so that ``dM/dt - 2 C`` is skew-symmetric
  (the passivity identity) and ``C qdot`` equals the velocity terms of the residual,
- ``G(q) = dP/dq``.

Coordinates: ``theta_aL`` is the angle of link L from the horizontal X axis, ``theta_aU`` the
angle of link U relative to link L (Fig. 3.4); gravity acts along -Y. The printed closed form
of Eq. 3.23 (corrected for errata 5 and 6) is kept in :func:`closed_form_eq323` only as a
check oracle.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .params import ArmParams

__all__ = [
    "ARM_P",
    "Q_NAMES",
    "DQ_NAMES",
    "arm_vector",
    "arm_symbols",
    "kinematics",
    "energies",
    "lagrange",
    "christoffel_c",
    "ArmExpressions",
    "arm_expressions",
    "arm_functions",
    "closed_form_eq323",
    "printed_eq321_velocity_terms",
    "printed_eq316_mass_matrix",
]

#: Names of the arm parameter vector ``p_arm`` (order of :class:`ArmParams`' fields).
ARM_P: tuple[str, ...] = tuple(ArmParams.quantity_names())
#: Joint coordinates of the arm (load side) and their rates.
Q_NAMES: tuple[str, str] = ("theta_aL", "theta_aU")
DQ_NAMES: tuple[str, str] = ("dtheta_aL", "dtheta_aU")


def arm_vector(arm: ArmParams) -> np.ndarray:
    """Numeric ``p_arm`` vector in :data:`ARM_P` order.

    Parameters
    ----------
    arm
        The ``[arm]`` section of a parameter set.

    Returns
    -------
    numpy.ndarray
        Shape ``(len(ARM_P),)``, SI units.
    """
    return np.array(arm.vector(list(ARM_P)), dtype=float)


def arm_symbols(named: bool = False) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Symbols ``q`` (2), ``dq`` (2) and ``p_arm`` (len(ARM_P)).

    Parameters
    ----------
    named
        If True, every scalar is its own named symbol (``theta_aL``, ``m_U``, ...), which is
        what the printer needs; otherwise vector symbols ``q``, ``dq``, ``p_arm``.
    """
    if named:
        q = ca.vertcat(*[ca.SX.sym(n) for n in Q_NAMES])
        dq = ca.vertcat(*[ca.SX.sym(n) for n in DQ_NAMES])
        p = ca.vertcat(*[ca.SX.sym(n) for n in ARM_P])
        return q, dq, p
    return ca.SX.sym("q", 2), ca.SX.sym("dq", 2), ca.SX.sym("p_arm", len(ARM_P))


def _unpack(p: ca.SX) -> dict[str, ca.SX]:
    return {name: p[i] for i, name in enumerate(ARM_P)}


def kinematics(q: ca.SX, p: ca.SX) -> dict[str, ca.SX]:
    """Positions (X, Y) of the centres of mass and of the two link ends (Fig. 3.4).

    Returns
    -------
    dict
        ``"gL"``, ``"gU"`` (centres of mass), ``"elbow"``, ``"tip"``: 2-vectors in m.
    """
    a = _unpack(p)
    tL, tU = q[0], q[1]
    tLU = tL + tU
    elbow = ca.vertcat(a["l_L"] * ca.cos(tL), a["l_L"] * ca.sin(tL))
    return {
        "gL": ca.vertcat(a["l_gL"] * ca.cos(tL), a["l_gL"] * ca.sin(tL)),
        "gU": elbow + ca.vertcat(a["l_gU"] * ca.cos(tLU), a["l_gU"] * ca.sin(tLU)),
        "elbow": elbow,
        "tip": elbow + ca.vertcat(a["l_U"] * ca.cos(tLU), a["l_U"] * ca.sin(tLU)),
    }


def energies(q: ca.SX, dq: ca.SX, p: ca.SX, *, form: str = "joint") -> tuple[ca.SX, ca.SX]:
    """Kinetic and potential energy of the arm (Eqs. 3.16-3.19, with I_L, I_U).

    Parameters
    ----------
    q, dq, p
        Joint angles, rates and ``p_arm``.
    form
        ``"joint"`` (default, used by the model): the speed of link U's centre of mass by the
        law of cosines over the two rotating vectors of lengths ``l_L`` and ``l_gU`` (angle
        ``theta_aU`` between them), as Eq. 3.18 does; this keeps the derived expressions
        free of ``sin^2 + cos^2`` pairs so that they print readably.
        ``"cartesian"``: velocities obtained by differentiating the positions of
        :func:`kinematics` (``v = J(q) qdot``); an independent twin for the checks.

    Returns
    -------
    (K, P)
        Scalar SX expressions in J.
    """
    a = _unpack(p)
    pos = kinematics(q, p)
    w_L = dq[0]
    w_U = dq[0] + dq[1]  # absolute angular rate of link U
    if form == "cartesian":
        v_gL = ca.jtimes(pos["gL"], q, dq)
        v_gU = ca.jtimes(pos["gU"], q, dq)
        vL2 = ca.dot(v_gL, v_gL)
        vU2 = ca.dot(v_gU, v_gU)
    elif form == "joint":
        vL2 = (a["l_gL"] * w_L) ** 2
        vU2 = (
            (a["l_L"] * w_L) ** 2
            + (a["l_gU"] * w_U) ** 2
            + 2 * a["l_L"] * a["l_gU"] * w_L * w_U * ca.cos(q[1])
        )
    else:
        raise ValueError(f"form must be 'joint' or 'cartesian', not {form!r}")
    K = 0.5 * (a["m_L"] * vL2 + a["I_L"] * w_L**2 + a["m_U"] * vU2 + a["I_U"] * w_U**2)
    P = a["g"] * (a["m_L"] * pos["gL"][1] + a["m_U"] * pos["gU"][1])
    return K, P


def lagrange(
    K: ca.SX, P: ca.SX, q: ca.SX, dq: ca.SX, ddq: ca.SX
) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Euler-Lagrange equations (Eq. 3.15) of ``L = K - P`` by CasADi differentiation.

    ``tau = d/dt(dL/dqdot) - dL/dq`` with ``d/dt f(q, qdot) = df/dq qdot + df/dqdot qddot``.

    Returns
    -------
    (tau, M, n, G)
        Generalized forces (the residual), mass matrix ``d^2 K/d qdot^2``, the
        acceleration-free part ``n = tau(qddot = 0)`` (= C qdot + G) and ``G = dP/dq``.
    """
    L = K - P
    p_mom = ca.gradient(L, dq)
    tau = ca.jtimes(p_mom, q, dq) + ca.jtimes(p_mom, dq, ddq) - ca.gradient(L, q)
    M = ca.hessian(K, dq)[0]
    n = ca.substitute(tau, ddq, ca.DM.zeros(ddq.shape))
    G = ca.gradient(P, q)
    return tau, M, n, G


def christoffel_c(M: ca.SX, q: ca.SX, dq: ca.SX) -> ca.SX:
    """Coriolis/centripetal matrix from the Christoffel symbols of the first kind.

    ``C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qdot_k``. With this choice
    ``dM/dt - 2C`` is skew-symmetric.
    """
    n = q.numel()
    dM = [ca.jacobian(M[:, :], q[k]) for k in range(n)]  # dM/dq_k, each n*n column-major
    dMk = [ca.reshape(d, n, n) for d in dM]
    C = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(n):
            acc = 0
            for k in range(n):
                acc += 0.5 * (dMk[k][i, j] + dMk[j][i, k] - dMk[i][j, k]) * dq[k]
            C[i, j] = acc
    return C


class ArmExpressions:
    """Symbolic arm model for given symbols (see :func:`arm_expressions`).

    Attributes
    ----------
    q, dq, ddq, p
        The symbols.
    K, P
        Energies.
    tau
        Euler-Lagrange residual (inverse dynamics) ``M ddq + C dq + G``.
    M, C, Cdq, G
        Mass matrix, Christoffel Coriolis/centripetal matrix, ``C dq``, gravity.
    n
        Velocity and gravity terms of the Lagrange residual (equals ``Cdq + G``).
    """

    def __init__(self, q: ca.SX, dq: ca.SX, ddq: ca.SX, p: ca.SX) -> None:
        self.q, self.dq, self.ddq, self.p = q, dq, ddq, p
        self.K, self.P = energies(q, dq, p)
        self.tau, self.M, self.n, self.G = lagrange(self.K, self.P, q, dq, ddq)
        self.C = christoffel_c(self.M, q, dq)
        self.Cdq = ca.mtimes(self.C, dq)


def arm_expressions(named: bool = False) -> ArmExpressions:
    """Build the arm model on fresh symbols (``named=True`` for the printer).

    Parameters
    ----------
    named
        Name the symbols for the LaTeX printer (``theta_aL``, ...) instead of plain ones.

    Returns
    -------
    ArmExpressions
        M, C, G, the energies and their symbols, as SX expressions.
    """
    q, dq, p = arm_symbols(named)
    ddq = ca.vertcat(*[ca.SX.sym("dd" + n) for n in Q_NAMES]) if named else ca.SX.sym("ddq", 2)
    return ArmExpressions(q, dq, ddq, p)


@lru_cache(maxsize=1)
def arm_functions() -> dict[str, ca.Function]:
    """Named CasADi Functions of the arm, built once.

    Returns
    -------
    dict
        - ``"M"``: ``arm_M(q, p_arm) -> M`` (2x2)
        - ``"C"``: ``arm_C(q, dq, p_arm) -> C`` (2x2, Christoffel form)
        - ``"Cdq"``: ``arm_Cdq(q, dq, p_arm) -> Cdq``
        - ``"G"``: ``arm_G(q, p_arm) -> G``
        - ``"tau"``: ``arm_tau(q, dq, ddq, p_arm) -> tau`` (inverse dynamics, Lagrange)
        - ``"n"``: ``arm_n(q, dq, p_arm) -> n`` (Lagrange residual at ddq = 0)
        - ``"fd"``: ``arm_fd(q, dq, tau, p_arm) -> ddq`` (forward dynamics, Eq. 3.26)
        - ``"energy"``: ``arm_energy(q, dq, p_arm) -> (K, P)``
        - ``"rhs"``: ``arm_rhs(x, tau, p_arm) -> dx`` with ``x = [q; dq]``
    """
    e = arm_expressions()
    q, dq, ddq, p = e.q, e.dq, e.ddq, e.p
    tau_in = ca.SX.sym("tau", 2)
    acc = ca.solve(e.M, tau_in - e.Cdq - e.G)
    x = ca.vertcat(q, dq)  # a vertcat of pure symbols is a valid Function input
    return {
        "M": ca.Function("arm_M", [q, p], [e.M], ["q", "p_arm"], ["M"]),
        "C": ca.Function("arm_C", [q, dq, p], [e.C], ["q", "dq", "p_arm"], ["C"]),
        "Cdq": ca.Function("arm_Cdq", [q, dq, p], [e.Cdq], ["q", "dq", "p_arm"], ["Cdq"]),
        "G": ca.Function("arm_G", [q, p], [e.G], ["q", "p_arm"], ["G"]),
        "tau": ca.Function(
            "arm_tau", [q, dq, ddq, p], [e.tau], ["q", "dq", "ddq", "p_arm"], ["tau"]
        ),
        "n": ca.Function("arm_n", [q, dq, p], [e.n], ["q", "dq", "p_arm"], ["n"]),
        "fd": ca.Function(
            "arm_fd", [q, dq, tau_in, p], [acc], ["q", "dq", "tau", "p_arm"], ["ddq"]
        ),
        "energy": ca.Function(
            "arm_energy", [q, dq, p], [e.K, e.P], ["q", "dq", "p_arm"], ["K", "P"]
        ),
        "rhs": ca.Function(
            "arm_rhs",
            [x, tau_in, p],
            [ca.vertcat(dq, acc)],
            ["x", "tau", "p_arm"],
            ["dx"],
        ),
    }


# -- the thesis's printed forms, for checking only -------------------------------------------
def closed_form_eq323(q, dq, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 3.23 as printed, read with errata 5 and 6 (numeric or symbolic inputs).

    Returns ``(M, h, G)`` where ``h`` is the velocity vector read from 3.23's ``h_LU`` and
    ``h_UL`` *as the whole terms* (they already contain the velocities; erratum 6):
    ``h = [h_LU, h_UL]`` with
    ``h_LU = -m_U l_L l_gU (2 dtheta_aL + dtheta_aU) dtheta_aU sin(theta_aU)`` and
    ``h_UL = m_U l_L l_gU dtheta_aL^2 sin(theta_aU)``.
    """
    m_L, m_U, l_L, _l_U, l_gL, l_gU, I_L, I_U, g = (p[i] for i in range(len(ARM_P)))
    tL, tU = q[0], q[1]
    dL, dU = dq[0], dq[1]
    c, s = np.cos, np.sin
    if isinstance(tU, ca.SX | ca.MX):
        c, s = ca.cos, ca.sin
    M_LL = m_L * l_gL**2 + m_U * (l_L**2 + l_gU**2 + 2 * l_L * l_gU * c(tU)) + I_L + I_U
    M_LU = m_U * (l_gU**2 + l_L * l_gU * c(tU)) + I_U
    M_UU = m_U * l_gU**2 + I_U
    h_LU = -m_U * l_L * l_gU * (2 * dL + dU) * dU * s(tU)
    h_UL = m_U * l_L * l_gU * dL**2 * s(tU)
    G_L = (m_L * g * l_gL + m_U * g * l_L) * c(tL) + m_U * g * l_gU * c(tL + tU)
    G_U = m_U * g * l_gU * c(tL + tU)
    if isinstance(tU, ca.SX | ca.MX):
        return (
            ca.blockcat([[M_LL, M_LU], [M_LU, M_UU]]),
            ca.vertcat(h_LU, h_UL),
            ca.vertcat(G_L, G_U),
        )
    return (
        np.array([[M_LL, M_LU], [M_LU, M_UU]], dtype=float),
        np.array([h_LU, h_UL], dtype=float),
        np.array([G_L, G_U], dtype=float),
    )


def printed_eq321_velocity_terms(q, dq, p) -> np.ndarray:
    """Velocity terms as Eqs. 3.21-3.22 print them, with 3.23's ``h_LU``, ``h_UL`` inserted.

    ``d_L = h_LU dtheta_aU^2 + 2 h_LU dtheta_aL dtheta_aU``, ``d_U = h_UL dtheta_aL^2``
    (gravity excluded): quartic in the rates, which is what erratum 6 is about.
    """
    _, h, _ = closed_form_eq323(q, dq, p)
    dL, dU = float(dq[0]), float(dq[1])
    return np.array([h[0] * dU**2 + 2 * h[0] * dL * dU, h[1] * dL**2])


def printed_eq316_mass_matrix(q, p) -> np.ndarray:
    """Mass matrix of the arm with Eq. 3.16 as printed, ``K_aL = 1/2 m_L l_gL qdot_L^2``.

    Differentiated by CasADi like the correct model (I_L, I_U added as in Eq. 3.23), so that
    erratum 5 can be shown: the dropped square changes M_LL (and its unit).
    """
    qs, dqs, ps = arm_symbols()
    a = _unpack(ps)
    pos = kinematics(qs, ps)
    v_gU = ca.jtimes(pos["gU"], qs, dqs)
    K = (
        0.5 * a["m_L"] * a["l_gL"] * dqs[0] ** 2
        + 0.5 * a["I_L"] * dqs[0] ** 2
        + 0.5 * a["m_U"] * ca.dot(v_gU, v_gU)
        + 0.5 * a["I_U"] * (dqs[0] + dqs[1]) ** 2
    )
    M = ca.Function("m316", [qs, ps], [ca.hessian(K, dqs)[0]])
    return np.array(M(np.asarray(q, float), np.asarray(p, float)))
