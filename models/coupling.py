"""The 8-state linear coupling model of thesis Section 3.2.3 (Eqs. 3.26 and 3.30).

Two 2-inertia links (:mod:`servoforge.models.joint`) whose loads are coupled through the arm's
mass matrix. With gravity and Coriolis/centripetal terms left out, as the thesis does, Eq. 3.26
reads ``theta_a'' = M^-1 tau`` with the spring torques ``tau_i = K_ci theta_si``. Writing

    M^-1 = [[ 1/J_aL,          -(M_LU/M_UU)/J_aL ],
            [ -(M_UL/M_LL)/J_aU,  1/J_aU          ]],
    J_aL = det M / M_UU,   J_aU = det M / M_LL     (erratum 4: not det M / M_UU)

gives the non-zero entries listed under Eq. 3.30 (a21 ... a87). The thesis then uses Table 3.3's
load inertias J_aL, J_aU together with the ratios M_LU/M_UU, M_UL/M_LL; since those J_a do not
follow from the table's masses (erratum 8), the choice is explicit here:

- ``inertia="M"``: J_aL, J_aU from M at the pose (the model is then exactly the linearized
  gravity-free plant at that pose);
- ``inertia="preset"``: J_aL, J_aU given (Table 3.3), ratios from M at the pose.

State order (shared with the nonlinear plant and the MFC design)::

    x = [theta_mL, dtheta_mL, theta_aL, dtheta_aL, theta_mU, dtheta_mU, theta_aU, dtheta_aU]
    u = [T_refL, T_refU]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .arm import arm_functions, arm_vector
from .errors import ParameterError
from .joint import joint_vector, motor_acceleration, spring_torque, twist
from .paramset import ParameterSet

__all__ = [
    "COUPLING_STATES",
    "COUPLING_INPUTS",
    "INERTIA_SOURCES",
    "load_inertias",
    "coupling_matrices",
    "coupling_function",
    "CouplingModel",
    "coupling_model",
    "eq330_entries",
    "modes_hz",
]

COUPLING_STATES: tuple[str, ...] = (
    "theta_mL",
    "dtheta_mL",
    "theta_aL",
    "dtheta_aL",
    "theta_mU",
    "dtheta_mU",
    "theta_aU",
    "dtheta_aU",
)
COUPLING_INPUTS: tuple[str, str] = ("T_refL", "T_refU")
#: Where the load inertias of the coupling model come from.
INERTIA_SOURCES: tuple[str, str] = ("M", "preset")


def load_inertias(M):
    """Effective load inertias and coupling ratios of a 2x2 mass matrix (Eq. 3.26).

    Parameters
    ----------
    M
        2x2 mass matrix (numpy array or CasADi SX/DM).

    Returns
    -------
    (J_aL, J_aU, r_LU, r_UL)
        ``det M / M_UU``, ``det M / M_LL``, ``M_LU / M_UU``, ``M_UL / M_LL``.
    """
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    return det / M[1, 1], det / M[0, 0], M[0, 1] / M[1, 1], M[1, 0] / M[0, 0]


def coupling_matrices(p_jL, p_jU, J_aL, J_aU, r_LU, r_UL) -> tuple[ca.SX, ca.SX]:
    """Return A (8x8) and B (8x2) of Eq. 3.30 from the joint equations and the load inverse inertia.

    The right-hand side is written from :mod:`~servoforge.models.joint` (Eqs. 3.27-3.29) and
    ``theta_a'' = W tau`` with ``W = [[1/J_aL, -r_LU/J_aL], [-r_UL/J_aU, 1/J_aU]]``; A and B
    are its (exact) jacobians. Arguments may be numbers or SX symbols (the printer uses
    symbols ``J_aL``, ``M_LU``, ...).
    """
    x = ca.SX.sym("x", 8)
    u = ca.SX.sym("u", 2)
    thL = twist(x[0], x[2], p_jL)
    thU = twist(x[4], x[6], p_jU)
    tauL, tauU = spring_torque(thL, p_jL), spring_torque(thU, p_jU)
    dx = ca.vertcat(
        x[1],
        motor_acceleration(thL, u[0], p_jL),
        x[3],
        (tauL - r_LU * tauU) / J_aL,
        x[5],
        motor_acceleration(thU, u[1], p_jU),
        x[7],
        (tauU - r_UL * tauL) / J_aU,
    )
    # dx is linear in (x, u): the jacobians do not depend on them; substitute zeros so that
    # the result has no x, u symbols left.
    zero = ca.DM.zeros(10)
    A = ca.substitute(ca.jacobian(dx, x), ca.vertcat(x, u), zero)
    B = ca.substitute(ca.jacobian(dx, u), ca.vertcat(x, u), zero)
    return A, B


@lru_cache(maxsize=2)
def coupling_function(inertia: str) -> ca.Function:
    """Return the coupling model at a pose as a CasADi Function.

    Parameters
    ----------
    inertia
        ``"M"``: ``coupling_M(q, p_arm, p_jL, p_jU) -> (A, B, J_a_used, r)`` with J_a
        derived from M(q). ``"preset"``: ``coupling_preset(q, p_arm, p_jL, p_jU, J_a) ->
        (A, B, J_a_used, r)`` with the given J_a = [J_aL, J_aU]. In both, the ratios
        ``r = [M_LU/M_UU, M_UL/M_LL]`` come from M(q).
    """
    if inertia not in INERTIA_SOURCES:
        raise ValueError(f"inertia must be one of {INERTIA_SOURCES}, not {inertia!r}")
    q = ca.SX.sym("q", 2)
    p = ca.SX.sym("p_arm", arm_functions()["M"].size1_in(1))
    pL, pU = ca.SX.sym("p_jL", 3), ca.SX.sym("p_jU", 3)
    M = arm_functions()["M"](q, p)
    J_aL, J_aU, r_LU, r_UL = load_inertias(M)
    ins, names = [q, p, pL, pU], ["q", "p_arm", "p_jL", "p_jU"]
    if inertia == "preset":
        J_a = ca.SX.sym("J_a", 2)
        J_aL, J_aU = J_a[0], J_a[1]
        ins.append(J_a)
        names.append("J_a")
    A, B = coupling_matrices(pL, pU, J_aL, J_aU, r_LU, r_UL)
    return ca.Function(
        f"coupling_{inertia}",
        ins,
        [A, B, ca.vertcat(J_aL, J_aU), ca.vertcat(r_LU, r_UL)],
        names,
        ["A", "B", "J_a_used", "r"],
    )


def modes_hz(A: np.ndarray) -> np.ndarray:
    """Undamped natural frequencies [Hz] of the oscillatory modes of ``A``, ascending.

    The eigenvalues of the conservative coupling model are 0 (twice: the rigid-body mode) and
    pairs ``+-j omega``; the positive imaginary parts divided by 2 pi are returned.
    """
    ev = np.linalg.eigvals(np.asarray(A, dtype=float))
    w = np.sort(np.abs(ev.imag[ev.imag > 1e-6 * max(1.0, np.max(np.abs(ev)))]))
    return w / (2 * math.pi)


@dataclass(frozen=True)
class CouplingModel:
    """Numeric coupling model (Eq. 3.30) at a pose.

    Attributes
    ----------
    A, B
        8x8 and 8x2 arrays, state order :data:`COUPLING_STATES`.
    J_aL, J_aU
        Load inertias used [kg m^2].
    r_LU, r_UL
        ``M_LU/M_UU`` and ``M_UL/M_LL`` at the pose.
    pose
        ``(theta_aL, theta_aU)`` [rad] where M was evaluated.
    inertia
        ``"M"`` or ``"preset"``.
    """

    A: np.ndarray
    B: np.ndarray
    J_aL: float
    J_aU: float
    r_LU: float
    r_UL: float
    pose: tuple[float, float]
    inertia: str

    def modes_hz(self) -> np.ndarray:
        """Natural frequencies of the two oscillatory modes [Hz]."""
        return modes_hz(self.A)


def coupling_model(
    ps: ParameterSet, pose: tuple[float, float] = (0.0, 0.0), *, inertia: str
) -> CouplingModel:
    """Return the coupling model of a parameter set at ``pose``.

    Parameters
    ----------
    ps
        Needs ``[arm]``, ``[joint_L]``, ``[joint_U]`` (and J_a in both joints for
        ``inertia="preset"``).
    pose
        ``(theta_aL, theta_aU)`` [rad]; only theta_aU matters for M.
    inertia
        ``"preset"`` (J_a from the joints' sections, as the thesis) or ``"M"`` (derived).
        Required: the two differ a lot for Table 3.3 (erratum 8), so there is no default.

    Returns
    -------
    CouplingModel
        A (8x8), B (8x2) and the inertias used, at ``pose``.

    Raises
    ------
    ParameterError
        If ``inertia="preset"`` and a joint has no J_a.
    """
    jL, jU = ps.joint("L"), ps.joint("U")
    args = [list(pose), arm_vector(ps.arm), joint_vector(jL), joint_vector(jU)]
    if inertia == "preset":
        for j in (jL, jU):
            if j.J_a is None:
                raise ParameterError(
                    "no load inertia J_a for the coupling model",
                    path=ps.path or ps.name,
                    field=f"{j.section}.J_a",
                    hint="give J_a, or use the M-derived inertias (inertia='M')",
                )
        args.append([jL.J_a, jU.J_a])
    A, B, J_a, r = coupling_function(inertia)(*args)
    J_a, r = np.array(J_a).ravel(), np.array(r).ravel()
    return CouplingModel(
        np.array(A),
        np.array(B),
        float(J_a[0]),
        float(J_a[1]),
        float(r[0]),
        float(r[1]),
        (float(pose[0]), float(pose[1])),
        inertia,
    )


def eq330_entries(p_jL, p_jU, M, *, printed_J_aU: bool = False) -> dict[str, float]:
    """Return the non-zero entries of A listed under Eq. 3.30, as printed (for checking only).

    ``N_L^{2^2}`` in the OCR is read ``N_L^2``. J_aL and J_aU are computed from ``M`` by the
    formulas printed there; ``printed_J_aU=False`` uses the corrected ``det M / M_LL``
    (erratum 4), ``True`` the printed ``det M / M_UU``. Keys are ``"a21"`` ... ``"a87"``
    (1-based row, column) and ``"b21"``, ``"b62"``.
    """
    J_mL, K_cL, N_L = (float(v) for v in p_jL)
    J_mU, K_cU, N_U = (float(v) for v in p_jU)
    M = np.asarray(M, dtype=float)
    M_LL, M_LU, M_UL, M_UU = M[0, 0], M[0, 1], M[1, 0], M[1, 1]
    J_aL = (M_LL * M_UU - M_LU * M_UL) / M_UU
    J_aU = (M_LL * M_UU - M_LU * M_UL) / (M_UU if printed_J_aU else M_LL)
    return {
        "a21": -K_cL / (J_mL * N_L**2),
        "a23": K_cL / (J_mL * N_L),
        "a41": K_cL / (J_aL * N_L),
        "a43": -K_cL / J_aL,
        "a45": -K_cU * M_LU / (J_aL * M_UU * N_U),
        "a47": K_cU * M_LU / (J_aL * M_UU),
        "a65": -K_cU / (J_mU * N_U**2),
        "a67": K_cU / (J_mU * N_U),
        "a81": -K_cL * M_UL / (J_aU * M_LL * N_L),
        "a83": K_cL * M_UL / (J_aU * M_LL),
        "a85": K_cU / (J_aU * N_U),
        "a87": -K_cU / J_aU,
        "b21": 1.0 / J_mL,
        "b62": 1.0 / J_mU,
    }
