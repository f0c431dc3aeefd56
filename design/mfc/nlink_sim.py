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

The straight tool-point line (:func:`line_command`, like Sec. 3.5): the tool point moves
along a line with a minimum-jerk path parameter; every 2 ms (the command period of Table 2.1)
the joint angles come from damped-Newton inverse kinematics (:func:`inverse_kinematics`,
warm-started from the previous point) with the tool orientation held for n >= 6 (position
only below), refused near a singularity; the successive interpolator of
:mod:`servoforge.design.interp` brings them to the servo rate, as for the 2-link arm.

The coupling verdict (:func:`coupling_verdicts`): an axis passes when its compensated coupling
deviation is below :data:`COUPLING_RATIO_MAX` of the uncompensated one. An axis whose
uncompensated deviation is below :data:`QUANT_FLOOR` load-side encoder quanta
(``2 pi / counts_per_rev / N``) is reported *at the quantization floor* instead: there the
encoders' limit cycles, not the coupling, set both deviations, and their ratio says nothing
about the decoupling (the UR5's wrist_3 on a tool line: 2 quanta uncompensated).

The robot file's ``[design]`` and ``[move]`` tables drive :func:`run_robot_file` (what
``servoforge simulate mfc --robot`` runs).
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
from .simulation import SimResult, _settle

__all__ = [
    "RobotSimOptions",
    "RobotSimResult",
    "ptp_command",
    "robot_closed_loop_tick",
    "simulate_robot",
    "coupling_deviations",
    "line_coupling_deviations",
    "RobotCaseResult",
    "run_robot_case",
    "robot_case_metrics",
    "robot_metrics_table",
    "tool_kinematics",
    "inverse_kinematics",
    "line_command",
    "QUANT_FLOOR",
    "COUPLING_RATIO_MAX",
    "coupling_verdicts",
    "robot_coupling_table",
    "design_from_file",
    "run_robot_file",
]

#: An axis whose uncompensated coupling deviation is below this many load-side encoder quanta
#: is at the quantization floor (its ratio is not judged).
QUANT_FLOOR = 10
#: Largest compensated / uncompensated coupling deviation that passes.
COUPLING_RATIO_MAX = 0.1


@dataclass(frozen=True)
class RobotSimOptions:
    """Settings of an n-axis closed-loop simulation.

    All SI: ``duration`` [s], ``Ts`` [s], RK4 ``substeps`` per tick,
    computation ``delay`` (0 or 1 tick), encoder ``quantize``.
    """

    duration: float = 1.0
    Ts: float = 125e-6
    substeps: int = 4
    delay: int = 1
    quantize: bool = True


@dataclass
class RobotSimResult(SimResult):
    """One n-axis closed-loop run.

    ``t`` (ticks) [s], plant ``theta_a``, ``theta_m`` [rad] at the
    tick's start, applied torque ``T`` [N m], controller ``diag`` (``diag_names``) and the
    references ``ref`` [rad], each ``(len(t), n)`` (``diag``: its width): the fields of the
    2-link :class:`.SimResult`, with ``n`` columns.
    """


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


def _plant_angles(plant: Robot, x) -> tuple[list, list]:
    """Load and motor angles of the plant state ``x`` (a rigid joint's motor: ``N theta_a``)."""
    q, th = [], []
    i = 0
    for js in plant.joints:
        if js.rigid:
            q.append(x[i])
            th.append(js.N * x[i])
            i += 2
        else:
            q.append(x[i + 2])
            th.append(x[i])
            i += 4
    return q, th


def _quanta(robot: Robot) -> list[float]:
    return [0.0 if js.drive is None else js.drive.resolution for js in robot.joints]


def robot_closed_loop_tick(
    plant: Robot, ctrl: RobotController, opts: RobotSimOptions, quanta: Sequence[float]
) -> ca.Function:
    """Build one servo tick of plant and controller as a CasADi Function.

    ``tick(z, theta_aref) -> (z_next, y)``, ``z = [plant x; state]`` (the plant's states of
    :func:`~servoforge.models.chain.plant_state_names`: 4 per flexible joint, 2 per rigid
    one), ``y = [theta_a (n), theta_m (n), T applied (n), diag]`` at the tick's start (a
    rigid joint's motor angle is ``N theta_a``).
    """
    n = plant.n
    if [js.rigid for js in plant.joints] != [js.rigid for js in ctrl.design.robot.joints]:
        raise ValueError("the plant's rigid joints must be the controller design's")
    f = chain_plant_function(plant)
    nx = f.numel_in(0)
    z = ca.SX.sym("z", nx + ctrl.n_state)
    r = ca.SX.sym("theta_aref", n)
    xp, s = z[:nx], z[nx:]
    q_a, th = _plant_angles(plant, xp)
    th_true = list(th)
    if opts.quantize:
        th = [t if q == 0 else q * ca.floor(t / q + 0.5) for t, q in zip(th, quanta, strict=True)]
    s_next, T_ref, diag = ctrl.step(s, r, ca.vertcat(*th))
    n_cont = ctrl.n_cont
    T_on = s[n_cont : n_cont + n] if ctrl.delay else T_ref
    x = rk4(lambda xx: f(xx, T_on), xp, opts.Ts / opts.substeps, opts.substeps)
    y = ca.vertcat(*q_a, *th_true, T_on, diag)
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
    th0 = np.array(_plant_angles(plant, x0)[1], float)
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


@dataclass
class RobotCaseResult:
    """A move with and without the decoupling compensation.

    Attributes
    ----------
    move
        ``"ptp"`` or ``"line"``.
    runs
        ``{"compensated": [all, alone_0, ..., alone_{n-1}], "uncompensated": [...]}``: the run
        with every reference moving, then each joint alone.
    metrics
        :func:`robot_case_metrics`.
    names
        Joint names.
    line
        ``(p0, p1)`` of the tool line [m] (None for ``"ptp"``).
    """

    move: str
    runs: dict[str, list[RobotSimResult]]
    metrics: dict[str, dict[str, dict[str, float]]]
    names: tuple[str, ...]
    line: tuple[np.ndarray, np.ndarray] | None = None


def _run_variants(d: RobotMFCDesign, commands, opts: RobotSimOptions, plant: Robot):
    runs = {}
    for key, comp in (("compensated", d.compensation), ("uncompensated", False)):
        ctrl = robot_controller(replace(d, compensation=comp), opts.Ts, delay=opts.delay)
        tick = robot_closed_loop_tick(plant, ctrl, opts, _quanta(d.robot))
        runs[key] = [simulate_robot(plant, ctrl, t, th, opts, tick=tick) for t, th in commands]
    return runs


def _deviations_of(runs) -> dict[str, np.ndarray]:
    out = {}
    for key, rs in runs.items():
        all_run, own = rs[0], rs[1:]
        out[key] = np.array(
            [np.max(np.abs(all_run.theta_a[:, i] - r.theta_a[:, i])) for i, r in enumerate(own)]
        )
    return out


#: A reference change below this [rad] is no move (overshoot and 1 % settling are 0).
_NO_MOVE = 1e-9


def robot_case_metrics(
    runs, t_end: float, robot: Robot | None = None, line=None
) -> dict[str, dict[str, dict[str, float]]]:
    """Compute the metrics of a case per variant and axis.

    Per variant and axis (SI: rad, s, N m, %): coupling deviation, overshoot, settling to
    1 % of the move and to 1 urad after ``t_end``, steady-state error (mean of the last
    20 ms), peak torque, tracking peak; with ``robot`` also ``tool``: ``ff_dev_mm``, the tool
    point's largest distance from the FF model's tool point (where the model following puts
    it), and with ``line`` its largest distance from the commanded line and its end error
    [mm] (forward kinematics of ``robot``).
    """
    dev = _deviations_of(runs)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for key, rs in runs.items():
        b = rs[0]
        last = b.t >= b.t[-1] - 0.02
        m: dict[str, dict[str, float]] = {}
        names = robot.joint_names if robot is not None else range(b.ref.shape[1])
        for i, name in enumerate(names):
            th, goal = b.theta_a[:, i], b.ref[-1, i]
            move = goal - b.ref[0, i]
            if abs(move) <= _NO_MOVE:
                move = 0.0  # an axis the move leaves at rest (IK round-off)
            err = th - goal
            over = max(0.0, float(np.max(np.sign(move) * err))) / abs(move) * 100 if move else 0.0
            m[str(name)] = {
                "coupling_dev_rad": float(dev[key][i]),
                "overshoot_pct": over,
                "settle_1pct_s": _settle(b.t, err, 0.01 * abs(move), t_end) if move else 0.0,
                "settle_1urad_s": _settle(b.t, err, 1e-6, t_end),
                "ss_error_rad": float(np.mean(err[last])),
                "peak_torque_Nm": float(np.max(np.abs(b.T[:, i]))),
                "tracking_peak_rad": float(np.max(np.abs(th - b.ref[:, i]))),
            }
        if robot is not None:
            from ...models.chain import chain_functions

            tool = chain_functions(robot)["tool"].map(b.t.size)
            p = np.array(tool(b.theta_a.T)[0]).T
            p_ref = np.array(tool(b.ref.T)[0]).T
            # the FF model's load angles: where the model following puts the arm
            ff = np.column_stack([b.d(f"theta_aFF_{nm}") for nm in robot.joint_names])
            p_ff = np.array(tool(ff.T)[0]).T
            m["tool"] = {"ff_dev_mm": float(np.max(np.linalg.norm(p - p_ff, axis=1)) * 1e3)}
        if line is not None and robot is not None:
            p0, p1 = p_ref[0], p_ref[-1]
            u = (p1 - p0) / np.linalg.norm(p1 - p0)
            rel = p - p0[None, :]
            off = rel - np.outer(rel @ u, u)
            m["tool"]["line_dev_mm"] = float(np.max(np.linalg.norm(off, axis=1)) * 1e3)
            m["tool"]["end_error_mm"] = float(np.linalg.norm(p[-1] - p1) * 1e3)
        out[key] = m
    return out


def robot_metrics_table(res: RobotCaseResult) -> str:
    """Format the case's metrics as a fixed-width text table (one line per variant and axis)."""
    head = (
        f"{'variant':<14} {'axis':<20} {'coup.dev':>10} {'overshoot':>9} {'t_1%':>7} "
        f"{'t_1urad':>8} {'ss.err':>10} {'T_peak':>7}"
    )
    units = (
        f"{'':<14} {'':<20} {'[urad]':>10} {'[%]':>9} {'[ms]':>7} {'[ms]':>8} {'[urad]':>10} "
        f"{'[N m]':>7}"
    )

    def ms(v):
        return "   never" if not math.isfinite(v) else f"{v * 1e3:7.1f}"

    lines = [head, units]
    for key, m in res.metrics.items():
        for name in res.names:
            a = m[name]
            lines.append(
                f"{key:<14} {name:<20} {a['coupling_dev_rad'] * 1e6:10.3f} "
                f"{a['overshoot_pct']:9.2f} {ms(a['settle_1pct_s']):>7} "
                f"{ms(a['settle_1urad_s']):>8} {a['ss_error_rad'] * 1e6:10.3f} "
                f"{a['peak_torque_Nm']:7.3f}"
            )
        if "line_dev_mm" in m.get("tool", {}):
            lines.append(
                f"{key:<14} {'tool point':<20} line deviation {m['tool']['line_dev_mm']:.4f} mm, "
                f"end error {m['tool']['end_error_mm']:.4f} mm"
            )
        elif "tool" in m:
            lines.append(
                f"{key:<14} {'tool point':<20} {m['tool']['ff_dev_mm']:.4f} mm from the FF model's"
            )
    return "\n".join(lines)


def coupling_deviations(
    d: RobotMFCDesign,
    goal: Sequence[float],
    *,
    t_move: float = 0.4,
    opts: RobotSimOptions | None = None,
    plant: Robot | None = None,
) -> dict[str, np.ndarray]:
    """Coupling deviation per axis of the joint-space move, with and without the decoupling.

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
    res = run_robot_case(d, "ptp", goal, t_move=t_move, opts=opts, plant=plant)
    return {k: np.array([res.metrics[k][n]["coupling_dev_rad"] for n in res.names])
            for k in res.metrics}  # fmt: skip


def line_coupling_deviations(
    d: RobotMFCDesign,
    displacement: Sequence[float],
    *,
    t_move: float = 0.4,
    opts: RobotSimOptions | None = None,
    plant: Robot | None = None,
) -> dict[str, np.ndarray]:
    """Compute the coupling deviations of a straight tool-point line.

    As :func:`coupling_deviations` for the straight tool-point line of
    :func:`line_command` from ``d.pose`` by ``displacement`` [m] (servo period 125 us).
    """
    res = run_robot_case(d, "line", displacement, t_move=t_move, opts=opts, plant=plant)
    return {k: np.array([res.metrics[k][n]["coupling_dev_rad"] for n in res.names])
            for k in res.metrics}  # fmt: skip


def run_robot_case(
    d: RobotMFCDesign,
    move: str,
    target: Sequence[float],
    *,
    t_move: float = 0.4,
    opts: RobotSimOptions | None = None,
    plant: Robot | None = None,
    start: Sequence[float] | None = None,
) -> RobotCaseResult:
    """Run a move with and without the decoupling compensation, and its metrics.

    The move starts at ``start`` (default ``d.pose``).

    Parameters
    ----------
    move
        ``"ptp"`` (``target``: goal load angles [rad], :func:`ptp_command`) or ``"line"``
        (``target``: tool-point displacement [m], :func:`line_command`, Ts = 125 us).
    plant
        The plant's robot (default: the design's, the nominal case).
    start
        The start pose [rad] (default: the design pose).
    """
    opts = opts or RobotSimOptions()
    plant = plant or d.robot
    start = np.array(d.pose if start is None else start, float)
    if move == "ptp":
        goal = np.asarray(target, float)
        cmds = [ptp_command(start, goal, t_move=t_move, duration=opts.duration, Ts=opts.Ts)]
        for i in range(d.n):
            g_i = start.copy()
            g_i[i] = goal[i]
            cmds.append(ptp_command(start, g_i, t_move=t_move, duration=opts.duration, Ts=opts.Ts))
        t_end, line = t_move, None
    elif move == "line":
        if opts.Ts != 125e-6:
            raise ValueError("the line command is interpolated to Ts = 125 us")
        kw = {"t_move": t_move, "duration": opts.duration}
        cmds = [line_command(d.robot, start, target, **kw)[:2]]
        cmds += [line_command(d.robot, start, target, joints=[i], **kw)[:2] for i in range(d.n)]
        t_end, line = t_move + 3 * 2e-3, True  # the interpolator rests 2 Tsu after the last point
    else:
        raise ValueError(f"move must be 'ptp' or 'line', not {move!r}")
    runs = _run_variants(d, cmds, opts, plant)
    metrics = robot_case_metrics(runs, t_end, d.robot, line)
    p_line = None
    if line:
        from ...models.chain import chain_functions

        tool = chain_functions(d.robot)["tool"]
        ref = runs["compensated"][0].ref
        p_line = tuple(np.array(tool(ref[k])[0]).ravel() for k in (0, -1))
    return RobotCaseResult(move, runs, metrics, d.robot.joint_names, p_line)


# --- the straight tool-point line -------------------------------------------------------------
#: Smallest ``sigma_min / sigma_max`` of the IK task Jacobian accepted (below: near a
#: singularity, where a small line step needs large joint steps).
SINGULAR_RATIO = 1e-3


def tool_kinematics(robot: Robot) -> ca.Function:
    """Build the tool point's kinematics as a CasADi Function.

    ``tool_kin(q) -> (p, R, Jp, dR)``: tool point [m], orientation, position Jacobian
    (3 x n) and ``d vec(R) / dq`` (9 x n, for the angular Jacobian ``vee(dR/dq_j R^T)``).
    """
    from ...models.chain import chain_functions

    q = ca.SX.sym("q", robot.n)
    p, R = chain_functions(robot)["tool"](q)
    return ca.Function(
        "tool_kin",
        [q],
        [p, R, ca.jacobian(p, q), ca.jacobian(ca.vec(R), q)],
        ["q"],
        ["p", "R", "Jp", "dR"],
    )


def _task(kin: ca.Function, q: np.ndarray, orient: bool):
    p, R, Jp, dR = (np.array(v, float) for v in kin(q))
    p = p.ravel()
    if not orient:
        return p, R, Jp
    n = q.size
    Jw = np.empty((3, n))
    for j in range(n):
        W = dR[:, j].reshape(3, 3, order="F") @ R.T  # skew(omega_j)
        Jw[:, j] = (W[2, 1], W[0, 2], W[1, 0])
    return p, R, np.vstack([Jp, Jw])


def _rotvec(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def inverse_kinematics(
    kin: ca.Function,
    p_goal: np.ndarray,
    R_goal: np.ndarray | None,
    q0: np.ndarray,
    *,
    tol: float = 1e-12,
    max_iter: int = 50,
    damping: float = 1e-6,
) -> np.ndarray:
    """Damped Newton (Levenberg-Marquardt) steps from ``q0`` to the tool pose.

    ``R_goal`` None: position only. The step solves ``(J^T J + lambda^2 I) dq = J^T e``
    (``e``: position error [m] and, with ``R_goal``, the rotation vector of ``R_goal R^T``
    [rad]); converged when ``|e| <= tol``.

    Raises
    ------
    ValueError
        Near a singularity (``sigma_min/sigma_max`` of the task Jacobian below
        :data:`SINGULAR_RATIO`) or without convergence.
    """
    q = np.array(q0, float)
    orient = R_goal is not None
    for _ in range(max_iter):
        p, R, J = _task(kin, q, orient)
        e = p_goal - p
        if orient:
            e = np.r_[e, _rotvec(R_goal @ R.T)]
        sv = np.linalg.svd(J, compute_uv=False)[: min(J.shape)]
        if not sv[-1] > SINGULAR_RATIO * sv[0]:
            raise ValueError(
                f"near a singularity at q = {np.round(q, 4).tolist()} rad (sigma_min/sigma_max "
                f"= {sv[-1] / sv[0]:.2g} < {SINGULAR_RATIO:g}): the line cannot be followed"
            )
        if np.linalg.norm(e) <= tol:
            return q
        q = q + np.linalg.solve(J.T @ J + damping**2 * np.eye(q.size), J.T @ e)
    raise ValueError(f"inverse kinematics did not converge (|e| = {np.linalg.norm(e):.2g})")


def line_command(
    robot: Robot,
    pose: Sequence[float],
    displacement: Sequence[float],
    *,
    t_move: float = 0.4,
    duration: float = 1.0,
    joints: Sequence[int] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the straight tool-point line from ``pose`` by ``displacement`` [m], at the servo rate.

    ``joints``: only these joints follow their IK angles, the others hold ``pose`` (the
    own-reference runs of the coupling deviation). The servo and command periods are those of
    :class:`~servoforge.design.interp.InterpConfig` (125 us, 2 ms).

    Returns
    -------
    (t, theta, q_points)
        Servo times, ``(K, n)`` references [rad], and the 2 ms IK points ``(P, n)``.

    Raises
    ------
    ValueError
        From :func:`inverse_kinematics` (a singularity on the line).
    """
    from ..interp import InterpConfig, interpolate

    cfg = InterpConfig()
    kin = tool_kinematics(robot)
    q0 = np.asarray(pose, float)
    p0, R0 = (np.array(v, float) for v in kin(q0)[:2])
    p0 = p0.ravel()
    p1 = p0 + np.asarray(displacement, float)
    n_pts = int(round(t_move / cfg.Tsu))
    sgrid = np.linspace(0.0, 1.0, n_pts + 1)
    prof = 10 * sgrid**3 - 15 * sgrid**4 + 6 * sgrid**5
    R_goal = R0 if robot.n >= 6 else None
    qs = [q0]
    for k in range(1, n_pts + 1):
        qs.append(inverse_kinematics(kin, p0 + prof[k] * (p1 - p0), R_goal, qs[-1]))
    q = np.array(qs)
    if joints is not None:
        keep = [i for i in range(robot.n) if i not in set(joints)]
        q[:, keep] = q0[keep]
    n_total = int(round(duration / cfg.Ts))
    res = interpolate(q, cfg, hold=max(0, n_total))
    return np.arange(n_total) * cfg.Ts, res.x[:n_total], q


# --- the coupling verdict and the robot file's [move] ------------------------------------------
def coupling_verdicts(
    res: RobotCaseResult, robot: Robot, *, quantized: bool = True
) -> dict[str, dict[str, float | str]]:
    """Per axis: the coupling deviations, their ratio, the floor and the verdict.

    ``quantized`` False (a run with ideal encoders): no floor.

    Returns
    -------
    dict
        ``{axis: {"compensated_rad", "uncompensated_rad", "ratio", "floor_rad", "verdict"}}``,
        ``verdict`` one of ``"pass"`` (ratio below :data:`COUPLING_RATIO_MAX`), ``"FAIL"``,
        ``"floor"`` (uncompensated below :data:`QUANT_FLOOR` load-side quanta; not judged).
    """
    out: dict[str, dict[str, float | str]] = {}
    for name, js in zip(res.names, robot.joints, strict=True):
        co = res.metrics["compensated"][name]["coupling_dev_rad"]
        un = res.metrics["uncompensated"][name]["coupling_dev_rad"]
        q = 0.0 if js.drive is None or not quantized else js.drive.resolution / js.N
        floor = QUANT_FLOOR * q
        ratio = co / un if un > 0 else math.inf
        if un < floor:
            verdict = "floor"
        else:
            verdict = "pass" if ratio < COUPLING_RATIO_MAX else "FAIL"
        out[name] = {
            "compensated_rad": co,
            "uncompensated_rad": un,
            "ratio": ratio,
            "floor_rad": floor,
            "verdict": verdict,
        }
    return out


def robot_coupling_table(res: RobotCaseResult, robot: Robot, *, quantized: bool = True) -> str:
    """Format the coupling summary of a case.

    Per axis both deviations, the ratio and the verdict,
    then the tool point's deviation (from the line, and from the FF model's tool point).
    """
    v = coupling_verdicts(res, robot, quantized=quantized)
    w = max(20, *(len(n) + 1 for n in res.names))
    lines = [
        f"{'axis':<{w}} {'comp.':>10} {'uncomp.':>10} {'ratio':>7} {'floor':>8}  verdict",
        f"{'':<{w}} {'[urad]':>10} {'[urad]':>10} {'[-]':>7} {'[urad]':>8}",
    ]
    words = {
        "pass": f"pass (< {COUPLING_RATIO_MAX:g})",
        "FAIL": f"FAIL (>= {COUPLING_RATIO_MAX:g})",
        "floor": f"at the quantization floor (< {QUANT_FLOOR} quanta uncompensated)",
    }
    for name, a in v.items():
        lines.append(
            f"{name:<{w}} {a['compensated_rad'] * 1e6:10.4f} {a['uncompensated_rad'] * 1e6:10.4f}"
            f" {a['ratio']:7.4f} {a['floor_rad'] * 1e6:8.3f}  {words[str(a['verdict'])]}"
        )
    for key in ("compensated", "uncompensated"):
        t = res.metrics[key].get("tool", {})
        if "line_dev_mm" in t:
            lines.append(
                f"tool point, {key}: {t['line_dev_mm']:.4f} mm off the line, end error "
                f"{t['end_error_mm']:.4f} mm, {t['ff_dev_mm']:.4f} mm from the FF model's"
            )
        elif t:
            lines.append(f"tool point, {key}: {t['ff_dev_mm']:.4f} mm from the FF model's")
    return "\n".join(lines)


def design_from_file(robot: Robot) -> RobotMFCDesign:
    """Return the n-axis MFC design of the robot file's ``[design]`` table.

    Raises
    ------
    ParameterError
        Without a ``[design]`` table, or from :func:`.nlink.design_mfc_robot` (located at the
        table's line).
    """
    from ...models.errors import ParameterError
    from .nlink import design_mfc_robot

    spec = robot.design
    if spec is None:
        raise ParameterError(
            "the robot file has no [design] table",
            path=robot.path,
            line=1,
            field="design",
            hint="add [design] with pose = [rad per joint], f_gFF, f_gFB, f_gOB [Hz] (README, "
            "'Your own arm')",
        )
    try:
        return design_mfc_robot(robot, spec.frequencies, spec.pose)
    except ParameterError as err:
        if err.line is None:
            key = "pose" if err.field == "pose" else "design"
            err.line = spec.lines.get(key) or spec.lines.get("design")
            err.field = "design.pose" if key == "pose" else err.field
            err.args = (str(err),)
        raise


def run_robot_file(
    robot: Robot,
    *,
    moves: Sequence[str] = ("line", "ptp"),
    opts: RobotSimOptions | None = None,
) -> dict[str, RobotCaseResult]:
    """Run the robot file's ``[move]`` with the ``[design]`` controller.

    The ``[move]`` is its tool line and/or joint move; both are run compensated and
    uncompensated.

    Parameters
    ----------
    moves
        Which of the file's moves to run (those it gives).
    opts
        Simulation options; ``duration`` is replaced by the file's.

    Returns
    -------
    dict
        ``{"line": RobotCaseResult, "ptp": RobotCaseResult}`` (the moves run).

    Raises
    ------
    ParameterError
        Without ``[design]`` or ``[move]``, or a line through a singularity (located at
        ``move.line_end``).
    """
    from ...models.errors import ParameterError

    d = design_from_file(robot)
    mv = robot.move
    if mv is None:
        raise ParameterError(
            "the robot file has no [move] table",
            path=robot.path,
            line=1,
            field="move",
            hint="add [move] with goal = [rad per joint] and/or line_end = [x, y, z] m, t_move",
        )
    opts = replace(opts or RobotSimOptions(), duration=mv.duration)
    start = np.array(mv.start if mv.start is not None else d.pose, float)
    out: dict[str, RobotCaseResult] = {}
    for move in moves:
        if move == "line" and mv.line_end is not None:
            p0 = np.array(tool_kinematics(robot)(start)[0]).ravel()
            disp = np.asarray(mv.line_end) - p0
            if not np.linalg.norm(disp) > 0:
                raise ParameterError(
                    "line_end is the start pose's tool point: the line has no length",
                    path=robot.path,
                    line=mv.lines.get("line_end"),
                    field="move.line_end",
                )
            try:
                out["line"] = run_robot_case(
                    d, "line", disp, t_move=mv.t_move, opts=opts, start=start
                )
            except ValueError as err:
                raise ParameterError(
                    f"the tool line from {np.round(p0, 4).tolist()} m to "
                    f"{list(mv.line_end)} m cannot be run: {err}",
                    path=robot.path,
                    line=mv.lines.get("line_end"),
                    field="move.line_end",
                    hint="choose an end point the arm reaches without passing a singularity",
                ) from None
        elif move == "ptp" and mv.goal is not None:
            out["ptp"] = run_robot_case(d, "ptp", mv.goal, t_move=mv.t_move, opts=opts, start=start)
    return out
