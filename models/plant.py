"""The full nonlinear flexible-joint 2-link plant: arm + springs + motors (+ friction).

Load side (the rigid arm of :mod:`~servoforge.models.arm`, driven by the gear springs)::

    M(theta_a) theta_a'' + C(theta_a, theta_a') theta_a' + G(theta_a) = K_c theta_s  (per link)

Motor side (Eq. 3.27 for each link, :mod:`~servoforge.models.joint`)::

    J_mi theta_mi'' = -K_ci theta_si / N_i + T_refi - T_fri(z_i, theta_mi')

with ``theta_si = theta_mi / N_i - theta_ai`` (Eq. 3.29). Friction is optional
(``friction=None`` or ``"lugre"``): with LuGre (:func:`servoforge.models.friction.lugre_expr`,
parameters of the ``[friction_L]``/``[friction_U]`` sections) one bristle state per motor is
appended, acting on the motor speed. As in the thesis, the motor rotors' own gyroscopic
coupling to the moving links is neglected (J_m is a pure rotor + gear inertia).

State order (the coupling model's, plus the bristle states)::

    [theta_mL, dtheta_mL, theta_aL, dtheta_aL, theta_mU, dtheta_mU, theta_aU, dtheta_aU(, z_L, z_U)]

Input ``u = [T_refL, T_refU]``; parameters ``p_arm`` (:data:`~servoforge.models.arm.ARM_P`),
``p_jL``, ``p_jU`` (:data:`~servoforge.models.joint.JOINT_P`) and, with LuGre, ``p_frL``,
``p_frU`` (:data:`servoforge.models.friction.FRICTION_P`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from functools import lru_cache

import casadi as ca
import numpy as np

from .arm import ARM_P, arm_functions, arm_vector
from .coupling import COUPLING_STATES
from .errors import ParameterError
from .joint import JOINT_P, joint_vector, motor_acceleration, spring_torque, twist
from .paramset import ParameterSet

__all__ = [
    "FRICTION_MODELS",
    "state_names",
    "plant_expr",
    "plant_function",
    "plant_jacobian_function",
    "plant_energy_function",
    "plant_args",
    "equilibrium",
    "linearize",
    "simulate",
]

FRICTION_MODELS: tuple[str | None, ...] = (None, "lugre")


def _check_friction(friction: str | None) -> None:
    if friction not in FRICTION_MODELS:
        raise ValueError(f"friction must be one of {FRICTION_MODELS}, not {friction!r}")


def state_names(friction: str | None = None) -> tuple[str, ...]:
    """Names of the plant states, in order.

    Parameters
    ----------
    friction
        None (no friction states) or the friction model, which adds its states.

    Returns
    -------
    tuple of str
        The state names.
    """
    _check_friction(friction)
    return COUPLING_STATES + (("z_L", "z_U") if friction == "lugre" else ())


def plant_expr(x, u, p_arm, p_jL, p_jU, p_frL=None, p_frU=None, *, friction=None) -> ca.SX:
    """State derivative of the nonlinear plant as an SX expression.

    Parameters
    ----------
    x
        State (8, or 10 with LuGre), see :func:`state_names`.
    u
        Motor torque references ``[T_refL, T_refU]`` [N m].
    p_arm, p_jL, p_jU
        Arm and joint parameter vectors (SX or numeric).
    p_frL, p_frU
        Friction vectors (13 each) when ``friction="lugre"``.
    friction
        None or ``"lugre"``.
    """
    _check_friction(friction)
    fa = arm_functions()
    q, dq = ca.vertcat(x[2], x[6]), ca.vertcat(x[3], x[7])
    M, Cdq, G = fa["M"](q, p_arm), fa["Cdq"](q, dq, p_arm), fa["G"](q, p_arm)
    thL, thU = twist(x[0], x[2], p_jL), twist(x[4], x[6], p_jU)
    tau = ca.vertcat(spring_torque(thL, p_jL), spring_torque(thU, p_jU))
    ddq = ca.solve(M, tau - Cdq - G)
    t_fr = [0, 0]
    extra = []
    if friction == "lugre":
        from .friction import lugre_expr  # the foundation's friction models

        dzL, t_fr[0] = lugre_expr(x[8], x[1], p_frL)
        dzU, t_fr[1] = lugre_expr(x[9], x[5], p_frU)
        extra = [dzL, dzU]
    return ca.vertcat(
        x[1],
        motor_acceleration(thL, u[0], p_jL, t_fr[0]),
        x[3],
        ddq[0],
        x[5],
        motor_acceleration(thU, u[1], p_jU, t_fr[1]),
        x[7],
        ddq[1],
        *extra,
    )


def _symbols(friction: str | None) -> tuple[list[ca.SX], list[str]]:
    nx = len(state_names(friction))
    ins = [
        ca.SX.sym("x", nx),
        ca.SX.sym("u", 2),
        ca.SX.sym("p_arm", len(ARM_P)),
        ca.SX.sym("p_jL", len(JOINT_P)),
        ca.SX.sym("p_jU", len(JOINT_P)),
    ]
    names = ["x", "u", "p_arm", "p_jL", "p_jU"]
    if friction == "lugre":
        from .friction import FRICTION_P

        ins += [ca.SX.sym("p_frL", len(FRICTION_P)), ca.SX.sym("p_frU", len(FRICTION_P))]
        names += ["p_frL", "p_frU"]
    return ins, names


@lru_cache(maxsize=2)
def plant_function(friction: str | None = None) -> ca.Function:
    """Return the plant ODE ``plant(x, u, p_arm, p_jL, p_jU[, p_frL, p_frU]) -> dx``.

    Named ``"plant"`` (or ``"plant_lugre"``); SX, so it can be code-generated or composed.
    """
    ins, names = _symbols(friction)
    dx = plant_expr(*ins, friction=friction)
    name = "plant" if friction is None else f"plant_{friction}"
    return ca.Function(name, ins, [dx], names, ["dx"])


@lru_cache(maxsize=2)
def plant_jacobian_function(friction: str | None = None) -> ca.Function:
    """Linearization ``plant_jac(x, u, params...) -> (A, B)`` by ``ca.jacobian`` of the RHS."""
    ins, names = _symbols(friction)
    dx = plant_expr(*ins, friction=friction)
    name = "plant_jac" if friction is None else f"plant_{friction}_jac"
    return ca.Function(
        name, ins, [ca.jacobian(dx, ins[0]), ca.jacobian(dx, ins[1])], names, ["A", "B"]
    )


@lru_cache(maxsize=1)
def plant_energy_function() -> ca.Function:
    """Build the stored energy Function.

    ``plant_energy(x, p_arm, p_jL, p_jU) -> (E, K_arm, P_arm, E_motor, E_spring)``.

    ``E`` is the arm's kinetic and potential energy, the motors' kinetic energy and the
    springs' ``K_c theta_s^2 / 2``; its rate is ``sum(T_refi - T_fri) theta_mi'``. Only the
    first 8 states are used (bristle energy is not included).
    """
    x = ca.SX.sym("x", 8)
    p = ca.SX.sym("p_arm", len(ARM_P))
    pL, pU = ca.SX.sym("p_jL", len(JOINT_P)), ca.SX.sym("p_jU", len(JOINT_P))
    K, P = arm_functions()["energy"](ca.vertcat(x[2], x[6]), ca.vertcat(x[3], x[7]), p)
    e_mot = 0.5 * pL[0] * x[1] ** 2 + 0.5 * pU[0] * x[5] ** 2
    thL, thU = twist(x[0], x[2], pL), twist(x[4], x[6], pU)
    e_spr = 0.5 * pL[1] * thL**2 + 0.5 * pU[1] * thU**2
    return ca.Function(
        "plant_energy",
        [x, p, pL, pU],
        [K + P + e_mot + e_spr, K, P, e_mot, e_spr],
        ["x", "p_arm", "p_jL", "p_jU"],
        ["E", "K_arm", "P_arm", "E_motor", "E_spring"],
    )


def plant_args(
    ps: ParameterSet, friction: str | None = None, *, gravity: bool = True
) -> list[np.ndarray]:
    """Numeric parameter vectors in the plant Functions' order (after ``x`` and ``u``).

    Parameters
    ----------
    ps
        Needs ``[arm]``, ``[joint_L]``, ``[joint_U]``; with ``friction="lugre"`` also
        ``[friction_L]`` and ``[friction_U]``.
    gravity
        False sets g = 0 (the thesis's coupling model leaves gravity out).
    """
    _check_friction(friction)
    arm = ps.arm if gravity else replace(ps.arm, g=0.0)
    out = [arm_vector(arm), joint_vector(ps.joint("L")), joint_vector(ps.joint("U"))]
    if friction == "lugre":
        from .friction import friction_vector

        for link in ("L", "U"):
            sec = f"friction_{link}"
            if sec not in ps:
                raise ParameterError(
                    "the LuGre plant needs motor friction parameters",
                    path=ps.path or ps.name,
                    field=sec,
                    hint=f"add a [{sec}] section (LuGre parameters of the motor of link {link})",
                )
            out.append(friction_vector(ps[sec]))
    return out


def equilibrium(
    ps: ParameterSet,
    pose: Sequence[float] = (0.0, 0.0),
    *,
    friction: str | None = None,
    gravity: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Rest state and holding torques at a load pose.

    The springs carry gravity, ``K_ci theta_si = G_i(pose)``, so ``theta_mi = N_i (theta_ai +
    G_i / K_ci)``; the motor torques balance the springs (and the friction at rest, z = 0).

    Parameters
    ----------
    ps
        Needs ``[arm]``, ``[joint_L]`` and ``[joint_U]`` (and the friction sections of
        ``friction``).
    pose
        ``(theta_aL, theta_aU)`` [rad].
    friction
        None (no friction states) or the friction model of the plant's states.
    gravity
        Whether the springs carry gravity.

    Returns
    -------
    (x0, u0)
        State (bristle states 0) and input [N m].
    """
    args = plant_args(ps, friction, gravity=gravity)
    G = np.array(arm_functions()["G"](list(pose), args[0])).ravel()
    x0 = np.zeros(len(state_names(friction)))
    for i, link in enumerate(("L", "U")):
        j = ps.joint(link)
        x0[2 + 4 * i] = pose[i]
        x0[4 * i] = j.N * (pose[i] + G[i] / j.K_c)
    f = plant_function(friction)
    acc0 = np.array(f(x0, [0.0, 0.0], *args)).ravel()
    # The motor acceleration is affine in T_ref with slope 1/J_m: cancel it.
    u0 = np.array([-ps.joint("L").J_m * acc0[1], -ps.joint("U").J_m * acc0[5]])
    return x0, u0


def linearize(
    ps: ParameterSet,
    pose: Sequence[float] = (0.0, 0.0),
    *,
    friction: str | None = None,
    gravity: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Jacobians of the plant at the rest state of ``pose`` (:func:`equilibrium`).

    Parameters
    ----------
    ps, pose, friction, gravity
        As for :func:`equilibrium`.

    Returns
    -------
    (A, B, x0, u0)
        ``A = d dx/dx``, ``B = d dx/du`` at ``(x0, u0)``.
    """
    x0, u0 = equilibrium(ps, pose, friction=friction, gravity=gravity)
    A, B = plant_jacobian_function(friction)(x0, u0, *plant_args(ps, friction, gravity=gravity))
    return np.array(A), np.array(B), x0, u0


def simulate(
    ps: ParameterSet,
    x0: Sequence[float],
    t: Sequence[float],
    u: Sequence[float] = (0.0, 0.0),
    *,
    friction: str | None = None,
    gravity: bool = True,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "cvodes",
) -> np.ndarray:
    """Integrate the plant under constant motor torques ``u`` with SUNDIALS.

    Returns
    -------
    numpy.ndarray
        ``(len(t), nx)`` states at the times ``t`` (``t[0]`` is the initial time).
    """
    t = np.asarray(t, dtype=float)
    f = plant_function(friction)
    x = ca.SX.sym("x", f.size1_in(0))
    ode = f(x, ca.DM(list(u)), *[ca.DM(a) for a in plant_args(ps, friction, gravity=gravity)])
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 1_000_000}
    integ = ca.integrator("plant_sim", method, {"x": x, "ode": ode}, t[0], list(t[1:]), opts)
    xf = np.array(integ(x0=np.asarray(x0, dtype=float))["xf"]).T
    return np.vstack([np.asarray(x0, dtype=float)[None, :], xf])
