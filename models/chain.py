"""The n-joint serial arm of a robot file: M(q), C(q, qdot) qdot, G(q), and the flexible plant.

Method (the n-link version of :mod:`~servoforge.models.arm`): the forward kinematics of the
chain are composed symbolically in CasADi SX, ``T_k = T_{k-1} A_k Rot(axis_k, q_k) B_k``
(:class:`~servoforge.models.robot.ChainLink`), and the energies are written through the link
Jacobians:

- ``M(q) = sum_k m_k Jv_k^T Jv_k + Jw_k^T I_k Jw_k`` with ``Jv_k = d p_k / dq`` (CasADi's
  jacobian of the centre-of-mass position) and ``Jw_k`` the body-frame angular Jacobian
  (the joint axes seen from body k), i.e. ``K = qdot^T M qdot / 2``;
- ``C`` from the Christoffel symbols of M, written as
  ``C = (dM/dt + J - J^T) / 2`` with ``J = d(M qdot)/dq`` (the three Christoffel sums are
  ``dM/dt``, ``J`` and ``J^T``), so ``dM/dt - 2C`` is skew-symmetric (also
  ``C qdot = dM/dt qdot - J^T qdot / 2``, kept as ``Cdq_christoffel``);
- ``G(q) = dP/dq`` with ``P = -sum_k m_k g . p_k``.

M and G are the same derivation as the 2-link model (energies, then CasADi differentiation).
The velocity terms ``C qdot`` that the Functions return are computed by a symbolic recursive
Newton-Euler pass instead (:func:`_rnea_velocity_terms`): differentiating M costs 5 to 9 times
the SX operations (UR5: 6660 against 1216, Panda: 15967 against 1840; thesis arm: 240
against 56), which matters for a controller that evaluates them every tick. The two are
compared in the tests and by ``benchmarks/bench_chain.py`` (rounding-level agreement), which
prints the costs (``Function.n_instructions`` less inputs and outputs). The numbers of the
robot file are constants of the expressions (a rotation entry within 1e-14 of 0 or +-1 is
made exact in :mod:`~servoforge.models.robot`, so dead terms vanish).

The flexible plant has the form of :mod:`~servoforge.models.plant` for n joints: per flexible
joint ``i`` the states ``[theta_mi, dtheta_mi, theta_ai, dtheta_ai]`` with
``theta_si = theta_mi / N_i - theta_ai``, spring torque ``tau_si = K_ci theta_si + D_ci
theta_si'``, load side ``M theta_a'' + C theta_a' + G = tau_s`` and motor side
``J_mi theta_mi'' = -tau_si / N_i + T_refi``. A rigid joint (``rigid = true``) has only
``[theta_ai, dtheta_ai]``: its motor turns with the link, adding ``N_i^2 J_mi`` to ``M_ii``
and driving it with ``N_i T_refi``. As in the thesis, the motor rotors' gyroscopic coupling
to the moving links is neglected (each ``J_m`` is a pure rotor + gear inertia about its own
axis; Spong's reduced model). Friction files of the joints are read and validated by the robot
file but not yet part of this plant.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .robot import Robot

__all__ = [
    "ChainExpressions",
    "chain_expressions",
    "chain_functions",
    "plant_state_names",
    "PlantLayout",
    "plant_layout",
    "chain_plant_function",
    "chain_plant_energy_function",
    "chain_equilibrium",
    "op_counts",
]


# -- symbolic 4x4 algebra with exact zeros --------------------------------------------------------
# Entries are Python floats where constant, SX scalars otherwise, so that products with the
# 0 and 1 of the (snapped) constant transforms cost nothing.
def _mul(a, b):
    if isinstance(a, float) and isinstance(b, float):
        return a * b
    if (isinstance(a, float) and a == 0.0) or (isinstance(b, float) and b == 0.0):
        return 0.0
    if isinstance(a, float) and a == 1.0:
        return b
    if isinstance(b, float) and b == 1.0:
        return a
    return a * b


def _add(a, b):
    if isinstance(a, float) and a == 0.0:
        return b
    if isinstance(b, float) and b == 0.0:
        return a
    return a + b


def _matmul(A, B):
    n, m, p = len(A), len(B), len(B[0])
    out = []
    for i in range(n):
        row = []
        for j in range(p):
            acc = 0.0
            for k in range(m):
                acc = _add(acc, _mul(A[i][k], B[k][j]))
            row.append(acc)
        out.append(row)
    return out


def _const(T: np.ndarray):
    return [[float(v) for v in row] for row in np.asarray(T, float)]


def _rot(axis: np.ndarray, q: ca.SX):
    """4x4 rotation about a unit ``axis`` by ``q``: ``k k^T + cos q (I - k k^T) + sin q [k]x``."""
    k = [float(v) for v in axis]
    c, s = ca.cos(q), ca.sin(q)
    K = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]]
    R = [[0.0] * 4 for _ in range(4)]
    for i in range(3):
        for j in range(3):
            a0 = k[i] * k[j]
            a1 = (1.0 if i == j else 0.0) - a0
            R[i][j] = _add(_add(a0, _mul(a1, c)), _mul(K[i][j], s))
    R[3][3] = 1.0
    return R


def _to_sx(rows) -> ca.SX:
    return ca.vertcat(
        *[ca.horzcat(*[ca.SX(v) if isinstance(v, float) else v for v in r]) for r in rows]
    )


class ChainExpressions:
    """Symbolic model of a :class:`~servoforge.models.robot.Robot` on given symbols.

    Attributes
    ----------
    q, dq, ddq
        Joint angles, rates and accelerations (SX, n).
    frames
        Body frame transforms ``T_k(q)`` (SX 4x4 each), base to tip.
    coms
        Centre-of-mass positions in the base frame (SX 3 each).
    tool
        Tool-point transform (SX 4x4).
    M, C, Cdq, G
        Mass matrix, Christoffel Coriolis/centripetal matrix, ``C dq``, gravity torques.
    K, P
        Kinetic and potential energy.
    tau
        Inverse dynamics ``M ddq + C dq + G``.
    """

    def __init__(self, robot: Robot, q: ca.SX, dq: ca.SX, ddq: ca.SX) -> None:
        self.robot, self.q, self.dq, self.ddq = robot, q, dq, ddq
        n = robot.n
        T = _const(np.eye(4))
        frames, axes_world, origins = [], [], []
        for k, lk in enumerate(robot.links):
            TA = _matmul(T, _const(lk.A))
            axes_world.append([_dot3(TA, i, lk.axis) for i in range(3)])
            origins.append(ca.vertcat(*[_sx(TA[i][3]) for i in range(3)]))
            T = _matmul(
                _matmul(TA, _rot(lk.axis, q[k] + lk.offset if lk.offset else q[k])), _const(lk.B)
            )
            frames.append(T)
        self.frames = [_to_sx(F) for F in frames]
        self.tool = _to_sx(_matmul(frames[-1], _const(robot.tool_T)))
        self.coms = []
        M = ca.SX.zeros(n, n)
        P = 0
        g = [float(v) for v in robot.gravity]
        for k, lk in enumerate(robot.links):
            b = lk.body
            F = frames[k]
            com = [
                _add(
                    _add(
                        _add(_mul(F[i][0], float(b.com[0])), _mul(F[i][1], float(b.com[1]))),
                        _mul(F[i][2], float(b.com[2])),
                    ),
                    F[i][3],
                )
                for i in range(3)
            ]
            p = ca.vertcat(*[ca.SX(v) if isinstance(v, float) else v for v in com])
            self.coms.append(p)
            if b.mass > 0:
                Jv = ca.jacobian(p, q)
                M += b.mass * ca.mtimes(Jv.T, Jv)
                P -= b.mass * sum(_mul(g[i], com[i]) for i in range(3) if g[i] != 0.0)
            if np.any(b.inertia):
                # Body-frame angular Jacobian: column j is joint j's world axis seen in frame k.
                Rt = [[F[r][c] for r in range(3)] for c in range(3)]  # R_k^T
                cols = []
                for j in range(n):
                    if j > k:
                        cols.append(ca.SX.zeros(3, 1))
                        continue
                    z = axes_world[j]
                    cols.append(ca.vertcat(*[_sx(_sum3(Rt[r], z)) for r in range(3)]))
                Jw = ca.horzcat(*cols)
                M += ca.mtimes([Jw.T, ca.DM(b.inertia), Jw])
        self.M = M
        self.P = ca.SX(P) if isinstance(P, float | int) else P
        Mdq = ca.mtimes(M, dq)
        Mdot = ca.reshape(ca.jtimes(ca.vec(M), q, dq), n, n)
        J = ca.jacobian(Mdq, q)
        self.C = 0.5 * (Mdot + J - J.T)
        self.Cdq_christoffel = ca.mtimes(Mdot, dq) - 0.5 * ca.gradient(ca.dot(dq, Mdq), q)
        axes = [ca.vertcat(*[_sx(v) for v in z]) for z in axes_world]
        self.Cdq = _rnea_velocity_terms(robot, self.frames, self.coms, origins, axes, dq)
        self.G = ca.gradient(self.P, q)
        self.K = 0.5 * ca.dot(dq, Mdq)
        self.tau = ca.mtimes(M, ddq) + self.Cdq + self.G


def _rnea_velocity_terms(robot: Robot, frames, coms, origins, axes, dq) -> ca.SX:
    """``C(q, dq) dq`` by the recursive Newton-Euler equations in the base frame.

    Outward: angular velocity ``w_k = w_{k-1} + z_k dq_k``, angular acceleration
    ``al_k = al_{k-1} + w_{k-1} x z_k dq_k`` and the acceleration of joint k's origin and of
    body k's centre of mass (rigid-body transport); inward: force and moment about joint k's
    origin, ``tau_k = z_k . n_k``. With qddot = 0 and no gravity this is exactly the velocity
    part of the Euler-Lagrange residual, at a fraction of the operations of differentiating M.
    """
    n = robot.n
    w = ca.SX.zeros(3)
    al = ca.SX.zeros(3)
    a_o = ca.SX.zeros(3)
    o_prev = origins[0]
    acc_c, ws, als, Iws = [], [], [], []
    for k, lk in enumerate(robot.links):
        r = origins[k] - o_prev
        a_o = a_o + ca.cross(al, r) + ca.cross(w, ca.cross(w, r))
        al = al + ca.cross(w, axes[k] * dq[k])
        w = w + axes[k] * dq[k]
        c = coms[k] - origins[k]
        acc_c.append(a_o + ca.cross(al, c) + ca.cross(w, ca.cross(w, c)))
        R = frames[k][:3, :3]
        ws.append(w)
        als.append(al)
        Iws.append(ca.mtimes([R, ca.DM(lk.body.inertia), R.T]))
        o_prev = origins[k]
    tau = [None] * n
    f_next, n_next = ca.SX.zeros(3), ca.SX.zeros(3)
    for k in reversed(range(n)):
        m = robot.links[k].body.mass
        lever = origins[k + 1] - origins[k] if k + 1 < n else ca.SX.zeros(3)
        n_k = (
            n_next
            + ca.cross(lever, f_next)
            + ca.cross(coms[k] - origins[k], m * acc_c[k])
            + ca.mtimes(Iws[k], als[k])
            + ca.cross(ws[k], ca.mtimes(Iws[k], ws[k]))
        )
        f_next = m * acc_c[k] + f_next
        n_next = n_k
        tau[k] = ca.dot(axes[k], n_k)
    return ca.vertcat(*tau)


def _dot3(TA, i, axis):
    acc = 0.0
    for j in range(3):
        acc = _add(acc, _mul(TA[i][j], float(axis[j])))
    return acc


def _sum3(row, z):
    acc = 0.0
    for a, b in zip(row, z, strict=True):
        acc = _add(acc, _mul(a, b))
    return acc


def _sx(v):
    return ca.SX(v) if isinstance(v, float) else v


def chain_expressions(robot: Robot, names: Sequence[str] | None = None) -> ChainExpressions:
    """Build the chain model on fresh symbols (named per joint if ``names`` is given)."""
    n = robot.n
    if names is None:
        q, dq, ddq = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("ddq", n)
    else:
        q = ca.vertcat(*[ca.SX.sym(f"q{s}") for s in names])
        dq = ca.vertcat(*[ca.SX.sym(f"dq{s}") for s in names])
        ddq = ca.vertcat(*[ca.SX.sym(f"ddq{s}") for s in names])
    return ChainExpressions(robot, q, dq, ddq)


def chain_functions(robot: Robot) -> dict[str, ca.Function]:
    """Named CasADi Functions of the rigid chain, built once per robot.

    Parameters
    ----------
    robot
        The chain (:func:`load_robot`).

    Returns
    -------
    dict
        - ``"M"``: ``chain_M(q) -> M`` (n x n)
        - ``"C"``: ``chain_C(q, dq) -> C`` (Christoffel form)
        - ``"Cdq"``: ``chain_Cdq(q, dq) -> Cdq``
        - ``"G"``: ``chain_G(q) -> G``
        - ``"tau"``: ``chain_tau(q, dq, ddq) -> tau`` (inverse dynamics)
        - ``"fd"``: ``chain_fd(q, dq, tau) -> ddq`` (forward dynamics)
        - ``"energy"``: ``chain_energy(q, dq) -> (K, P)``
        - ``"Mdot"``: ``chain_Mdot(q, dq) -> Mdot`` (dM/dt along dq)
        - ``"tool"``: ``chain_tool(q) -> (p, R)`` tool point [m] and orientation
        - ``"rhs"``: ``chain_rhs(x, tau) -> dx`` with ``x = [q; dq]``
    """
    cached = robot.__dict__.get("_chain_functions")
    if cached is not None:
        return cached
    e = chain_expressions(robot)
    q, dq, ddq = e.q, e.dq, e.ddq
    tau = ca.SX.sym("tau", robot.n)
    acc = ca.solve(e.M, tau - e.Cdq - e.G)
    x = ca.vertcat(q, dq)
    Mdot = ca.reshape(ca.jtimes(ca.vec(e.M), q, dq), robot.n, robot.n)
    out = {
        "M": ca.Function("chain_M", [q], [e.M], ["q"], ["M"]),
        "C": ca.Function("chain_C", [q, dq], [e.C], ["q", "dq"], ["C"]),
        "Cdq": ca.Function("chain_Cdq", [q, dq], [e.Cdq], ["q", "dq"], ["Cdq"]),
        "G": ca.Function("chain_G", [q], [e.G], ["q"], ["G"]),
        "tau": ca.Function("chain_tau", [q, dq, ddq], [e.tau], ["q", "dq", "ddq"], ["tau"]),
        "fd": ca.Function("chain_fd", [q, dq, tau], [acc], ["q", "dq", "tau"], ["ddq"]),
        "energy": ca.Function("chain_energy", [q, dq], [e.K, e.P], ["q", "dq"], ["K", "P"]),
        "Mdot": ca.Function("chain_Mdot", [q, dq], [Mdot], ["q", "dq"], ["Mdot"]),
        "tool": ca.Function("chain_tool", [q], [e.tool[:3, 3], e.tool[:3, :3]], ["q"], ["p", "R"]),
        "rhs": ca.Function("chain_rhs", [x, tau], [ca.vertcat(dq, acc)], ["x", "tau"], ["dx"]),
    }
    object.__setattr__(robot, "_chain_functions", out)
    return out


def op_counts(robot: Robot) -> dict[str, int]:
    """SX operation counts (``n_instructions`` less inputs and outputs) of M, C dq and G."""
    f = chain_functions(robot)
    out = {}
    for key in ("M", "Cdq", "G"):
        fn = f[key]
        out[key] = int(fn.n_instructions() - fn.nnz_in() - fn.nnz_out())
    return out


# -- the flexible plant ------------------------------------------------------------------------
def plant_state_names(robot: Robot) -> tuple[str, ...]:
    """States of :func:`chain_plant_function`, per joint in chain order."""
    out: list[str] = []
    for js in robot.joints:
        if js.rigid:
            out += [f"theta_a_{js.name}", f"dtheta_a_{js.name}"]
        else:
            out += [f"theta_m_{js.name}", f"dtheta_m_{js.name}"]
            out += [f"theta_a_{js.name}", f"dtheta_a_{js.name}"]
    return tuple(out)


@dataclass(frozen=True)
class PlantLayout:
    """Where each joint's angles are in the state of :func:`chain_plant_function`.

    ``motor[i]``: the index of ``theta_mi`` (its rate follows it), ``None`` for a rigid joint
    (its motor angle is ``N_i theta_ai``); ``load[i]``: the index of ``theta_ai`` (its rate
    follows it); ``gear[i]`` = ``N_i``; ``nx`` the state's size.
    """

    motor: tuple[int | None, ...]
    load: tuple[int, ...]
    gear: tuple[float, ...]
    nx: int

    def motor_angles(self, x) -> list:
        """Return the motor angles of the state ``x`` (NumPy or CasADi), one per joint."""
        return [
            g * x[a] if m is None else x[m]
            for m, a, g in zip(self.motor, self.load, self.gear, strict=True)
        ]

    def load_angles(self, x) -> list:
        """Return the load angles of the state ``x`` (NumPy or CasADi), one per joint."""
        return [x[a] for a in self.load]


def plant_layout(robot: Robot) -> PlantLayout:
    """Return the state layout of :func:`chain_plant_function` (:func:`plant_state_names`)."""
    motor: list[int | None] = []
    load: list[int] = []
    i = 0
    for js in robot.joints:
        motor.append(None if js.rigid else i)
        i += 0 if js.rigid else 2
        load.append(i)
        i += 2
    return PlantLayout(tuple(motor), tuple(load), tuple(float(js.N) for js in robot.joints), i)


def _plant_parts(robot: Robot, x: ca.SX):
    """Return the indices and load-side quantities of the plant state ``x``."""
    lay = plant_layout(robot)
    q = ca.vertcat(*[x[a] for a in lay.load])
    dq = ca.vertcat(*[x[a + 1] for a in lay.load])
    return q, dq, list(zip(lay.motor, lay.load, strict=True))


def chain_plant_function(robot: Robot) -> ca.Function:
    """Return the flexible-joint plant ODE ``chain_plant(x, u) -> dx`` (see the module doc).

    ``u`` are the motor torque references ``T_ref`` [N m], one per joint.

    Parameters
    ----------
    robot
        The chain with its joints' gears, stiffnesses and motor inertias.

    Returns
    -------
    casadi.Function
        ``chain_plant(x, u) -> dx``.
    """
    cached = robot.__dict__.get("_chain_plant")
    if cached is not None:
        return cached
    x, u = ca.SX.sym("x", plant_layout(robot).nx), ca.SX.sym("u", robot.n)
    f = chain_functions(robot)
    q, dq, idx = _plant_parts(robot, x)
    M, Cdq, G = f["M"](q), f["Cdq"](q, dq), f["G"](q)
    tau, motor_acc = [], []
    for i, (js, (im, _ia)) in enumerate(zip(robot.joints, idx, strict=True)):
        if js.rigid:
            M[i, i] = M[i, i] + js.N**2 * js.J_m
            tau.append(js.N * u[i])
            motor_acc.append(None)
        else:
            th_s = x[im] / js.N - q[i]
            dth_s = x[im + 1] / js.N - dq[i]
            t_s = js.K_c * th_s + js.D_c * dth_s
            tau.append(t_s)
            motor_acc.append((-t_s / js.N + u[i]) / js.J_m)
    ddq = ca.solve(M, ca.vertcat(*tau) - Cdq - G)
    dx = []
    for i, (js, (im, ia)) in enumerate(zip(robot.joints, idx, strict=True)):
        if not js.rigid:
            dx += [x[im + 1], motor_acc[i]]
        dx += [x[ia + 1], ddq[i]]
    fn = ca.Function("chain_plant", [x, u], [ca.vertcat(*dx)], ["x", "u"], ["dx"])
    object.__setattr__(robot, "_chain_plant", fn)
    return fn


def chain_plant_energy_function(robot: Robot) -> ca.Function:
    """Build the stored energy ``chain_plant_energy(x) -> (E, K_arm, P_arm, E_motor, E_spring)``.

    With ``T_ref = 0`` and no spring damping ``E`` is constant along the plant's solutions.
    """
    x = ca.SX.sym("x", plant_layout(robot).nx)
    q, dq, idx = _plant_parts(robot, x)
    K, P = chain_functions(robot)["energy"](q, dq)
    e_mot = e_spr = 0
    for i, (js, (im, _ia)) in enumerate(zip(robot.joints, idx, strict=True)):
        if js.rigid:
            e_mot += 0.5 * js.J_m * (js.N * dq[i]) ** 2
        else:
            e_mot += 0.5 * js.J_m * x[im + 1] ** 2
            e_spr += 0.5 * js.K_c * (x[im] / js.N - q[i]) ** 2
    return ca.Function(
        "chain_plant_energy",
        [x],
        [K + P + e_mot + e_spr, K, P, e_mot, e_spr],
        ["x"],
        ["E", "K_arm", "P_arm", "E_motor", "E_spring"],
    )


def chain_equilibrium(robot: Robot, pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Rest state and holding torques at a load pose (springs carry gravity).

    Returns
    -------
    (x0, u0)
        ``theta_mi = N_i (theta_ai + G_i / K_ci)``, ``T_refi = G_i / N_i``.
    """
    pose = np.asarray(pose, float)
    G = np.array(chain_functions(robot)["G"](pose)).ravel()
    x0 = []
    for i, js in enumerate(robot.joints):
        if js.rigid:
            x0 += [pose[i], 0.0]
        else:
            x0 += [js.N * (pose[i] + G[i] / js.K_c), 0.0, pose[i], 0.0]
    u0 = np.array([G[i] / js.N for i, js in enumerate(robot.joints)])
    return np.array(x0), u0
