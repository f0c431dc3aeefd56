"""The 2-inertia link of thesis Section 3.2.2 (Fig. 3.5, Eqs. 3.27-3.29).

A servomotor (inertia ``J_m``, gear inertia included), a gear transmission modelled as a
torsion spring ``K_c`` on the load side of a reduction ``N``, and a rigid load ``J_a``:

- twist (Eq. 3.29): ``theta_s = theta_m / N - theta_a``
- motor (Eq. 3.27): ``J_m theta_m'' = -K_c theta_s / N + T_ref (- T_fr)``
- load  (Eq. 3.28): ``J_a theta_a'' = K_c theta_s (+ coupling torques)``

The spring torque on the load is ``K_c theta_s``; seen from the motor it is ``K_c theta_s / N``.
These pieces are shared by the coupling model and the nonlinear plant, so the joint is written
once. Parameters enter as the vector ``p_joint`` = (J_m, K_c, N) (:data:`JOINT_P`); the load
inertia is a separate input because it comes either from a table or from the arm's M.
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from .errors import ParameterError
from .params import JointParams

__all__ = [
    "JOINT_P",
    "JOINT_STATES",
    "joint_vector",
    "twist",
    "spring_torque",
    "motor_acceleration",
    "load_acceleration",
    "joint_function",
    "joint_state_space",
    "resonance_hz",
    "antiresonance_hz",
]

#: Names of the joint (drive) parameter vector ``p_joint``.
JOINT_P: tuple[str, str, str] = ("J_m", "K_c", "N")
#: State order of one isolated link.
JOINT_STATES: tuple[str, str, str, str] = ("theta_m", "dtheta_m", "theta_a", "dtheta_a")


def joint_vector(joint: JointParams) -> np.ndarray:
    """Numeric ``p_joint`` = (J_m, K_c, N) of a ``[joint_*]`` section."""
    return np.array(joint.vector(list(JOINT_P)), dtype=float)


def twist(theta_m, theta_a, p_joint):
    """Gear twist, Eq. 3.29: ``theta_s = theta_m / N - theta_a`` (load-side radians)."""
    return theta_m / p_joint[2] - theta_a


def spring_torque(theta_s, p_joint):
    """Torque of the gear spring on the load, ``K_c theta_s`` [N m]."""
    return p_joint[1] * theta_s


def motor_acceleration(theta_s, t_ref, p_joint, t_fr=0):
    """Eq. 3.27: ``theta_m'' = (-K_c theta_s / N + T_ref - T_fr) / J_m``."""
    J_m, K_c, N = p_joint[0], p_joint[1], p_joint[2]
    return (-K_c * theta_s / N + t_ref - t_fr) / J_m


def load_acceleration(theta_s, J_a, p_joint, t_load=0):
    """Eq. 3.28 of an isolated link: ``theta_a'' = (K_c theta_s + T_load) / J_a``."""
    return (spring_torque(theta_s, p_joint) + t_load) / J_a


@lru_cache(maxsize=1)
def joint_function() -> ca.Function:
    """Return the isolated 2-inertia link as an ODE Function.

    Returns
    -------
    casadi.Function
        ``joint(x, T_ref, p_joint, J_a) -> (dx, theta_s)`` with ``x`` in
        :data:`JOINT_STATES` order.
    """
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("T_ref")
    p = ca.SX.sym("p_joint", 3)
    J_a = ca.SX.sym("J_a")
    th_s = twist(x[0], x[2], p)
    dx = ca.vertcat(x[1], motor_acceleration(th_s, u, p), x[3], load_acceleration(th_s, J_a, p))
    return ca.Function(
        "joint", [x, u, p, J_a], [dx, th_s], ["x", "T_ref", "p_joint", "J_a"], ["dx", "theta_s"]
    )


def _j_a(joint: JointParams, J_a: float | None) -> float:
    if J_a is not None:
        return float(J_a)
    if joint.J_a is None:
        raise ParameterError(
            "this joint has no load inertia J_a",
            field=f"{joint.section}.J_a",
            hint="give J_a in the parameter set or pass the value derived from the arm's M",
        )
    return float(joint.J_a)


def joint_state_space(joint: JointParams, J_a: float | None = None) -> tuple[np.ndarray, ...]:
    """Linear state space (A 4x4, B 4x1) of an isolated link, by CasADi's jacobian.

    Parameters
    ----------
    joint
        The ``[joint_*]`` section.
    J_a
        Load inertia; default ``joint.J_a``.

    Returns
    -------
    (A, B)
        A (4x4) and B (4x1) of the states ``(theta_m, dtheta_m, theta_a, dtheta_a)``.
    """
    f = joint_function()
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u")
    dx = f(x, u, joint_vector(joint), _j_a(joint, J_a))[0]
    jac = ca.Function("joint_lin", [x, u], [ca.jacobian(dx, x), ca.jacobian(dx, u)])
    A, B = jac(np.zeros(4), 0.0)
    return np.array(A), np.array(B)


def resonance_hz(joint: JointParams, J_a: float | None = None) -> float:
    """Resonance of the isolated link, Eq. 3.37: ``sqrt(K_c/(J_m N^2) + K_c/J_a) / 2 pi``."""
    ja = _j_a(joint, J_a)
    return math.sqrt(joint.K_c / (joint.J_m * joint.N**2) + joint.K_c / ja) / (2 * math.pi)


def antiresonance_hz(joint: JointParams, J_a: float | None = None) -> float:
    """Anti-resonance (locked motor) of the isolated link: ``sqrt(K_c / J_a) / 2 pi``."""
    return math.sqrt(joint.K_c / _j_a(joint, J_a)) / (2 * math.pi)
