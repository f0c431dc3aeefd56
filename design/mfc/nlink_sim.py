"""Closed loop of the n-axis MFC (:mod:`.nlink`) on the nonlinear n-axis plant.

The plant is :func:`servoforge.models.chain.chain_plant_function` (the robot file's arm with
gravity and Coriolis/centripetal terms, springs with their damping, motors), integrated
between two controller ticks by classical RK4 with ``substeps`` fixed sub-steps, the torque
held (ZOH). One tick = encoder quantization of the motor angles (``[joint.drive]
counts_per_rev``, to the nearest count), one controller step (torque limits inside it), the
plant's sub-steps, with the one-tick computation delay of the controller (default on); the
whole run is the tick's ``mapaccum``, as :mod:`.simulation` does for the 2-link arm.

The move (issue 19 item 5, joint-space part): a point-to-point move of every joint from the
start pose to a goal with a minimum-jerk profile (:func:`ptp_command`). The coupling
deviation of an axis is, as in Sec. 3.5, its load angle with every reference moving minus its
load angle with only its own reference moving (:func:`coupling_deviations`).

Not yet here (item 5's rest): the straight tool-point line by inverse kinematics, the
robot file's ``[move]`` table and ``simulate mfc --robot``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ...models.chain import chain_equilibrium, chain_plant_function
from ...models.integrate import rk4
from ...models.robot import Robot
from .nlink import RobotController, RobotMFCDesign, robot_controller

__all__ = [
    "RobotSimOptions",
    "RobotSimResult",
    "ptp_command",
    "robot_closed_loop_tick",
    "simulate_robot",
    "coupling_deviations",
]


@dataclass(frozen=True)
class RobotSimOptions:
    """Simulation settings (SI): ``duration`` [s], ``Ts`` [s], RK4 ``substeps`` per tick,
    computation ``delay`` (0 or 1 tick), encoder ``quantize``."""

    duration: float = 1.0
    Ts: float = 125e-6
    substeps: int = 4
    delay: int = 1
    quantize: bool = True


@dataclass
class RobotSimResult:
    """One closed-loop run: ``t`` (ticks) [s], plant ``theta_a``, ``theta_m`` [rad] at the
    tick's start, applied torque ``T`` [N m], controller ``diag`` (``diag_names``) and the
    references ``ref`` [rad], each ``(len(t), n)`` (``diag``: its width)."""

    t: np.ndarray
    theta_a: np.ndarray
    theta_m: np.ndarray
    T: np.ndarray
    diag: np.ndarray
    diag_names: list[str]
    ref: np.ndarray

    def d(self, name: str) -> np.ndarray:
        """A diagnostic column by name."""
        return self.diag[:, self.diag_names.index(name)]


def ptp_command(
    start: Sequence[float],
    goal: Sequence[float],
    *,
    t_move: float,
    duration: float,
    Ts: float = 125e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk joint-space move ``start -> goal`` over ``t_move`` [s], then rest.

    ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` (zero rate and acceleration at both ends).

    Returns
    -------
    (t, theta)
        Servo times ``(K,)`` [s] and references ``(K, n)`` [rad].
    """
    if not (t_move > 0 and duration >= t_move and Ts > 0):
        raise ValueError("need 0 < t_move <= duration and Ts > 0")
    a, b = np.asarray(start, float), np.asarray(goal, float)
    t = np.arange(int(round(duration / Ts))) * Ts
    u = np.clip(t / t_move, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    return t, a[None, :] + s[:, None] * (b - a)[None, :]


def _quanta(robot: Robot) -> list[float]:
    return [0.0 if js.drive is None else js.drive.resolution for js in robot.joints]


def robot_closed_loop_tick(
    plant: Robot, ctrl: RobotController, opts: RobotSimOptions, quanta: Sequence[float]
) -> ca.Function:
    """One servo tick ``tick(z, theta_aref) -> (z_next, y)``, ``z = [plant x (4n); state]``,
    ``y = [theta_a (n), theta_m (n), T applied (n), diag]`` at the tick's start."""
    n = plant.n
    if any(js.rigid for js in plant.joints):
        raise ValueError("the n-axis MFC drives flexible joints only")
    f = chain_plant_function(plant)
    z = ca.SX.sym("z", 4 * n + ctrl.n_state)
    r = ca.SX.sym("theta_aref", n)
    xp, s = z[: 4 * n], z[4 * n :]
    th = [xp[4 * i] for i in range(n)]
    if opts.quantize:
        th = [t if q == 0 else q * ca.floor(t / q + 0.5) for t, q in zip(th, quanta, strict=True)]
    s_next, T_ref, diag = ctrl.step(s, r, ca.vertcat(*th))
    n_cont = 19 * n
    T_on = s[n_cont : n_cont + n] if ctrl.delay else T_ref
    x = rk4(lambda xx: f(xx, T_on), xp, opts.Ts / opts.substeps, opts.substeps)
    y = ca.vertcat(*[xp[4 * i + 2] for i in range(n)], *[xp[4 * i] for i in range(n)], T_on, diag)
    return ca.Function(
        "mfc_tick_n", [z, r], [ca.vertcat(x, s_next), y], ["z", "theta_aref"], ["z_next", "y"]
    )


def simulate_robot(
    plant: Robot,
    ctrl: RobotController,
    t: np.ndarray,
    theta: np.ndarray,
    opts: RobotSimOptions,
    *,
    tick: ca.Function | None = None,
    plan_from_estimate: bool = True,
) -> RobotSimResult:
    """Run the closed loop from rest at ``theta[0]`` (plant at its own equilibrium there).

    The controller starts from the quantized measured motor angles (bumpless); with
    ``plan_from_estimate`` the command is shifted to start at the FF model's load angles
    (what the robot believes), as :func:`.simulation.simulate_closed_loop` does.
    """
    n = plant.n
    x0, _ = chain_equilibrium(plant, theta[0])
    q = _quanta(ctrl.design.robot)
    th0 = np.array([x0[4 * i] for i in range(n)])
    if opts.quantize:
        th0 = np.array(
            [v if qq == 0 else qq * math.floor(v / qq + 0.5) for v, qq in zip(th0, q, strict=True)]
        )
    s0 = np.array(ctrl.init(th0)).ravel()
    if plan_from_estimate:
        start = s0[[4 * i + 2 for i in range(n)]]
        theta = theta + (start - theta[0])[None, :]
    if tick is None:
        tick = robot_closed_loop_tick(plant, ctrl, opts, q)
    run = tick.mapaccum("mfc_run_n", t.size)
    _, Y = run(np.r_[x0, s0], theta.T)
    Y = np.array(Y).T
    return RobotSimResult(
        t, Y[:, :n], Y[:, n : 2 * n], Y[:, 2 * n : 3 * n], Y[:, 3 * n :], ctrl.diag_names, theta
    )


def coupling_deviations(
    d: RobotMFCDesign,
    goal: Sequence[float],
    *,
    t_move: float = 0.4,
    opts: RobotSimOptions | None = None,
    plant: Robot | None = None,
) -> dict[str, np.ndarray]:
    """Coupling deviation per axis, with and without the decoupling compensation.

    For each of ``compensated`` (the design as given) and ``uncompensated``
    (``compensation=False``: only the FF model's static gravity torque), ``n + 1`` runs of the
    :func:`ptp_command` from ``d.pose`` to ``goal``: every joint moving, and each joint alone
    (the others hold). Axis i's deviation is ``max_t |theta_ai(all) - theta_ai(i alone)|``
    [rad].

    Returns
    -------
    dict
        ``{"compensated": (n,), "uncompensated": (n,)}`` [rad].
    """
    opts = opts or RobotSimOptions()
    plant = plant or d.robot
    n = d.n
    start = np.array(d.pose)
    goal = np.asarray(goal, float)
    out = {}
    for key, comp in (("compensated", d.compensation), ("uncompensated", False)):
        dd = replace(d, compensation=comp)
        ctrl = robot_controller(dd, opts.Ts, delay=opts.delay)
        tick = robot_closed_loop_tick(plant, ctrl, opts, _quanta(d.robot))
        t, th_all = ptp_command(start, goal, t_move=t_move, duration=opts.duration, Ts=opts.Ts)
        all_run = simulate_robot(plant, ctrl, t, th_all, opts, tick=tick)
        dev = np.zeros(n)
        for i in range(n):
            g_i = start.copy()
            g_i[i] = goal[i]
            _, th_i = ptp_command(start, g_i, t_move=t_move, duration=opts.duration, Ts=opts.Ts)
            own = simulate_robot(plant, ctrl, t, th_i, opts, tick=tick)
            dev[i] = float(np.max(np.abs(all_run.theta_a[:, i] - own.theta_a[:, i])))
        out[key] = dev
    return out
