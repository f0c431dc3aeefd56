"""Closed-loop simulations of thesis Sec. 3.5: the MFC against the nonlinear plant.

The plant is :func:`servoforge.models.plant.plant_function` (arm with gravity and
Coriolis/centripetal terms, springs, motors; never the controller's linear FF model) plus an
external load torque ``T_ext`` on each link (a step for the contact friction of Sec. 3.5),
which enters as ``M(theta_a)^-1 T_ext`` in the load accelerations. Between two controller
ticks the plant is integrated by classical RK4 with ``substeps`` fixed sub-steps (default 4,
31.25 us; the plant's fastest mode is about 15 Hz, so the sub-step error is ~1e-11 rad), the
torque held (ZOH). One tick = encoder quantization of the motor angles, one controller step,
the plant's sub-steps; it is a CasADi Function and the whole run is its ``mapaccum``.

Options a control engineer expects: torque limits (inside the controller, from
``[drive_*].T_max``), encoder quantization (``[drive_*].counts_per_rev``, rounding to the
nearest count), a one-tick computation delay (default on). Motor friction is off (the
thesis's simulations have none; the LuGre axis B of Ch. 4 is a different, 30 W motor).

The move: a spot-welding-like straight line of the end effector, ``MOVE_MM`` = 40 mm
downwards (-Y) from the tip position at :data:`~servoforge.design.mfc.DEFAULT_POSE`, with a
smooth (minimum-jerk) profile over ``T_MOVE`` = 0.4 s: tip (0.4214, -0.2356) m ->
(0.4214, -0.2756) m, joints (theta_aL, theta_aU) = (1.0000, -2.0000) -> (0.8515, -1.9166)
rad. The 2 ms points are joint angles by 2-link inverse kinematics (elbow sign of the start
pose), interpolated to 125 us by the successive interpolator of
:mod:`servoforge.design.interp` (which delays them by 2 Tsu; the command rests from 0.406 s).
The disturbance case adds, from 0.7 s, -10 % of each link's gravity torque at the end pose
(G = 12.00 / 4.28 N m, so -1.200 / -0.428 N m on the loads), the contact friction of Sec. 3.5
as a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ...models.arm import arm_functions, arm_vector
from ...models.integrate import rk4
from ...models.paramset import ParameterSet, load_preset
from ...models.plant import equilibrium, plant_args, plant_function
from ..interp import InterpConfig, interpolate
from .controllers import N_CONT, DiscreteController, discrete_controller
from .design import DEFAULT_POSE, design_mfc

__all__ = [
    "MOVE_MM",
    "T_MOVE",
    "T_REST_WINDOW",
    "SimOptions",
    "Command",
    "spot_weld_command",
    "forward_tip",
    "closed_loop_tick",
    "SimResult",
    "simulate_closed_loop",
    "simulate_continuous",
    "CASES",
    "CaseResult",
    "run_case",
    "metrics_table",
]

MOVE_MM = 40.0
T_MOVE = 0.4
#: Window at the end of a case over which the torque chatter at rest is measured [s].
T_REST_WINDOW = 0.2


@dataclass(frozen=True)
class SimOptions:
    """Simulation settings (SI).

    Attributes
    ----------
    duration
        Simulated time [s].
    Ts
        Servo period [s].
    substeps
        RK4 sub-steps of the plant per tick.
    delay
        Computation delay in ticks (0 or 1).
    quantize
        Round the measured motor angles to the encoder counts of ``[drive_*]``.
    t_dist, dist_fraction
        Step load torque on each link from ``t_dist`` [s], ``dist_fraction`` of the link's
        gravity torque at the end pose (negative: against gravity's sign); 0 = none.
    """

    duration: float = 1.0
    Ts: float = 125e-6
    substeps: int = 4
    delay: int = 1
    quantize: bool = True
    t_dist: float = 0.7
    dist_fraction: float = 0.0


@dataclass(frozen=True)
class Command:
    """Joint-angle command at the servo rate and the Cartesian line it comes from.

    Attributes
    ----------
    t
        Servo times [s].
    theta
        ``(len(t), 2)`` load-angle references [rad].
    p0, p1
        Start and end of the straight line [m].
    t_end
        Time when the command comes to rest [s].
    """

    t: np.ndarray
    theta: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    t_end: float


def forward_tip(q: np.ndarray, p_arm: np.ndarray) -> np.ndarray:
    """Tip positions ``(n, 2)`` [m] of joint angles ``(n, 2)`` (the arm's kinematics)."""
    a = dict(zip(("l_L", "l_U"), (p_arm[2], p_arm[3]), strict=True))
    q = np.atleast_2d(q)
    tL, tLU = q[:, 0], q[:, 0] + q[:, 1]
    return np.c_[
        a["l_L"] * np.cos(tL) + a["l_U"] * np.cos(tLU),
        a["l_L"] * np.sin(tL) + a["l_U"] * np.sin(tLU),
    ]


def _ik(p: np.ndarray, l_L: float, l_U: float, elbow: float) -> np.ndarray:
    """2-link inverse kinematics, ``theta_aU`` with the sign ``elbow``."""
    x, y = p[:, 0], p[:, 1]
    c = (x**2 + y**2 - l_L**2 - l_U**2) / (2 * l_L * l_U)
    if np.any(np.abs(c) > 1):
        raise ValueError("the line leaves the arm's workspace")
    tU = elbow * np.arccos(c)
    tL = np.arctan2(y, x) - np.arctan2(l_U * np.sin(tU), l_L + l_U * np.cos(tU))
    return np.c_[tL, tU]


def spot_weld_command(
    ps: ParameterSet,
    *,
    pose: tuple[float, float] = DEFAULT_POSE,
    move_mm: float = MOVE_MM,
    t_move: float = T_MOVE,
    duration: float = 1.0,
    links: str = "both",
) -> Command:
    """Return the straight-line command, interpolated to the servo rate.

    ``links="L"`` (or ``"U"``) keeps the other link's reference at its start angle: the
    own-reference-only runs that define the coupling deviation.
    """
    cfg = InterpConfig()
    p_arm = arm_vector(ps.arm)
    p0 = forward_tip(np.array([pose]), p_arm)[0]
    p1 = p0 + np.array([0.0, -move_mm * 1e-3])
    n_pts = int(round(t_move / cfg.Tsu))
    s = np.linspace(0.0, 1.0, n_pts + 1)
    prof = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum-jerk path parameter
    line = p0[None, :] + prof[:, None] * (p1 - p0)[None, :]
    q = _ik(line, p_arm[2], p_arm[3], math.copysign(1.0, pose[1]))
    q[0] = pose  # exact start (IK round-off)
    if links in ("L", "U"):
        q[:, 1 if links == "L" else 0] = pose[1 if links == "L" else 0]
    elif links != "both":
        raise ValueError(f"links must be 'both', 'L' or 'U', not {links!r}")
    n_total = int(round(duration / cfg.Ts)) + 1
    res = interpolate(q, cfg, hold=max(0, n_total))
    theta = res.x[:n_total]
    t = np.arange(n_total) * cfg.Ts
    t_end = (n_pts + 3) * cfg.Tsu
    return Command(t, theta, p0, p1, t_end)


def _plant_rhs(ps: ParameterSet) -> ca.Function:
    """Plant ODE with external load torques: ``(x, u, T_ext) -> dx`` (parameters baked in)."""
    x, u, T_ext = ca.SX.sym("x", 8), ca.SX.sym("u", 2), ca.SX.sym("T_ext", 2)
    args = [ca.DM(a) for a in plant_args(ps)]
    dx = plant_function()(x, u, *args)
    M = arm_functions()["M"](ca.vertcat(x[2], x[6]), args[0])
    acc = ca.solve(M, T_ext)
    dx = dx + ca.vertcat(0, 0, 0, acc[0], 0, 0, 0, acc[1])
    return ca.Function("plant_ext", [x, u, T_ext], [dx], ["x", "u", "T_ext"], ["dx"])


def closed_loop_tick(
    plant_ps: ParameterSet, ctrl: DiscreteController, opts: SimOptions, quantum=(0.0, 0.0)
) -> ca.Function:
    """One servo tick: ``tick(z, theta_aref, T_ext) -> (z_next, y)``.

    ``z = [plant state (8); controller state]``; ``y = [theta_aL, theta_aU, theta_mL,
    theta_mU, T_appliedL, T_appliedU, diag...]`` (plant angles at the start of the tick, the
    torque applied during it).
    """
    f = _plant_rhs(plant_ps)
    ns = ctrl.n_state
    z = ca.SX.sym("z", 8 + ns)
    r = ca.SX.sym("theta_aref", 2)
    T_ext = ca.SX.sym("T_ext", 2)
    xp, s = z[:8], z[8:]
    th = ca.vertcat(xp[0], xp[4])
    if opts.quantize:
        th = ca.vertcat(
            *[
                th[i] if quantum[i] == 0 else quantum[i] * ca.floor(th[i] / quantum[i] + 0.5)
                for i in (0, 1)
            ]
        )
    s_next, T_ref, diag = ctrl.step(s, r, th)
    T_on = s[N_CONT : N_CONT + 2] if ctrl.delay else T_ref
    h = opts.Ts / opts.substeps
    x = rk4(lambda xx: f(xx, T_on, T_ext), xp, h, opts.substeps)
    y = ca.vertcat(xp[2], xp[6], xp[0], xp[4], T_on, diag)
    return ca.Function(
        "mfc_tick",
        [z, r, T_ext],
        [ca.vertcat(x, s_next), y],
        ["z", "theta_aref", "T_ext"],
        ["z_next", "y"],
    )


@dataclass
class SimResult:
    """One closed-loop run.

    Attributes
    ----------
    t
        Tick times [s].
    theta_a, theta_m, T
        ``(n, 2)`` plant load angles [rad], motor angles [rad], applied torques [N m].
    diag
        ``(n, len(diag_names))`` controller diagnostics.
    diag_names
        Their names.
    ref
        ``(n, 2)`` references [rad].
    """

    t: np.ndarray
    theta_a: np.ndarray
    theta_m: np.ndarray
    T: np.ndarray
    diag: np.ndarray
    diag_names: list[str]
    ref: np.ndarray

    def d(self, name: str) -> np.ndarray:
        """Return a diagnostic column by name."""
        return self.diag[:, self.diag_names.index(name)]


def _quantum(ps: ParameterSet) -> tuple[float, float]:
    out = []
    for link in ("L", "U"):
        dr = ps.get(f"drive_{link}")
        out.append(0.0 if dr is None else dr.resolution)
    return out[0], out[1]


#: The last tick's ``mapaccum`` per run length (building one costs ~0.5 s; the three runs of
#: a case share their tick and length).
_RUNS: dict[int, tuple[ca.Function, ca.Function]] = {}


def _run_of(tick: ca.Function, n: int) -> ca.Function:
    """``tick.mapaccum`` over ``n`` ticks, reused while the same tick is asked for."""
    hit = _RUNS.get(n)
    if hit is None or hit[0] is not tick:
        hit = (tick, tick.mapaccum("mfc_run", n))
        _RUNS[n] = hit
    return hit[1]


def simulate_closed_loop(
    plant_ps: ParameterSet,
    ctrl: DiscreteController,
    cmd: Command,
    opts: SimOptions,
    *,
    quantum_ps: ParameterSet | None = None,
    plan_from_estimate: bool = True,
    tick: ca.Function | None = None,
) -> SimResult:
    """Run the closed loop from rest at the command's start pose.

    The plant starts at its own equilibrium (springs carrying its gravity) at the start pose;
    the controller is initialized from the (quantized) measured motor angles (bumpless). With
    ``plan_from_estimate`` the command is shifted to start at the controller's own estimate of
    the load angles (``SimResult.ref`` is the shifted command). ``tick``: a prebuilt
    :func:`closed_loop_tick` of the same plant, controller and options (reused across runs).
    """
    n = cmd.t.size
    pose = tuple(cmd.theta[0])
    x0, _ = equilibrium(plant_ps, pose)
    q = _quantum(quantum_ps or plant_ps)
    th0 = np.array([x0[0], x0[4]])
    if opts.quantize:
        th0 = np.array(
            [th0[i] if q[i] == 0 else q[i] * np.floor(th0[i] / q[i] + 0.5) for i in (0, 1)]
        )
    s0 = np.array(ctrl.init(th0)).ravel()
    if plan_from_estimate:
        # the robot plans its move from where its model says the load is (theta_aFF at
        # init), not from the true pose, which it cannot know with a spring or inertia error
        start = s0[[2, 6]]
        cmd = replace(cmd, theta=cmd.theta + (start - cmd.theta[0])[None, :])
    if tick is None:
        tick = closed_loop_tick(plant_ps, ctrl, opts, q)
    T_ext = np.zeros((2, n))
    if opts.dist_fraction:
        G = np.array(arm_functions()["G"](list(cmd.theta[-1]), arm_vector(plant_ps.arm))).ravel()
        on = cmd.t >= opts.t_dist
        T_ext[:, on] = (-opts.dist_fraction * np.abs(G))[:, None]
    run = _run_of(tick, n)
    _, Y = run(np.r_[x0, s0], cmd.theta.T, T_ext)
    Y = np.array(Y).T
    return SimResult(cmd.t, Y[:, 0:2], Y[:, 2:4], Y[:, 4:6], Y[:, 6:], ctrl.diag_names, cmd.theta)


def simulate_continuous(
    plant_ps: ParameterSet, ctrl: DiscreteController, cmd: Command, *, substeps: int = 8
) -> SimResult:
    """Run the same closed loop with the *continuous* controller (no quantization, no delay).

    Plant and continuous controller (:func:`~servoforge.design.mfc.continuous_controller`) are
    integrated together as one ODE by RK4 with ``substeps`` per servo period, the torque
    computed continuously (limits applied), the reference held per tick like the discrete
    run's. For measuring the discretization of the controller.
    """
    cc = ctrl.continuous
    f = _plant_rhs(plant_ps)
    nc = cc.n_state
    z = ca.SX.sym("z", 8 + nc)
    r = ca.SX.sym("theta_aref", 2)

    def rhs(zz):
        xp, xc = zz[:8], zz[8:]
        th = ca.vertcat(xp[0], xp[4])
        T, _ = cc.output(xc, r, th)
        return ca.vertcat(f(xp, T, ca.DM.zeros(2)), cc.rhs(xc, r, th, T))

    h = ctrl.Ts / substeps
    zz = rk4(rhs, z, h, substeps)
    T0, diag0 = cc.output(z[8:], r, ca.vertcat(z[0], z[4]))
    y = ca.vertcat(z[2], z[6], z[0], z[4], T0, diag0)
    tick = ca.Function("mfc_cont_tick", [z, r], [zz, y])
    x0, _ = equilibrium(plant_ps, tuple(cmd.theta[0]))
    s0 = np.array(ctrl.init([x0[0], x0[4]])).ravel()[:nc]
    start = s0[[2, 6]]
    theta = cmd.theta + (start - cmd.theta[0])[None, :]
    _, Y = tick.mapaccum("mfc_cont_run", cmd.t.size)(np.r_[x0, s0], theta.T)
    Y = np.array(Y).T
    return SimResult(cmd.t, Y[:, 0:2], Y[:, 2:4], Y[:, 4:6], Y[:, 6:], ctrl.diag_names, theta)


# --- cases of Sec. 3.5 -------------------------------------------------------------------
CASES: tuple[str, ...] = (
    "nominal",
    "uncompensated",
    "disturbance",
    "spring-error",
    "inertia-error",
    "thesis-inertias",
)

_CASE_DOC = {
    "nominal": "no parameter error, T_refCFF on (Figs. 3.8-3.9 'after')",
    "uncompensated": "T_refCFF off (gravity holding torque only), Figs. 3.8-3.9 'before'",
    "disturbance": "step load torque -10 % of each link's gravity torque at 0.7 s "
    "(Figs. 3.10-3.11)",
    "spring-error": "plant K_cL, K_cU +20 % (Figs. 3.12-3.13)",
    "inertia-error": "plant masses +5 % (J_a +5 % at every pose; gravity +5 %), Table 3.5 "
    "gains (Figs. 3.14-3.15)",
    "thesis-inertias": "controller with Table 3.3's J_a (inertia='preset'), plant from masses",
}


@dataclass
class CaseResult:
    """A case: the runs with both references and with each link's own reference only."""

    name: str
    doc: str
    variant: str
    both: SimResult
    own: dict[str, SimResult]
    cmd: Command
    p_arm: np.ndarray
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)


def _plant_for(case: str, ps: ParameterSet) -> ParameterSet:
    if case == "spring-error":
        return ps.replace(
            joint_L=replace(ps.joint("L"), K_c=1.2 * ps.joint("L").K_c),
            joint_U=replace(ps.joint("U"), K_c=1.2 * ps.joint("U").K_c),
        )
    if case == "inertia-error":
        a = ps.arm
        return ps.replace(
            arm=replace(a, m_L=1.05 * a.m_L, m_U=1.05 * a.m_U, I_L=1.05 * a.I_L, I_U=1.05 * a.I_U)
        )
    return ps


def run_case(
    case: str,
    *,
    variant: str = "dc-on",
    opts: SimOptions | None = None,
    ps: ParameterSet | None = None,
    own_runs: bool = True,
) -> CaseResult:
    """Run one Sec. 3.5 case (three runs: both references, L only, U only).

    ``variant``: ``"dc-on"`` (disturbance compensation applied) or ``"dc-off"``.
    ``own_runs=False`` skips the own-reference runs (the coupling deviation is then NaN).
    """
    if case not in CASES:
        raise ValueError(f"unknown case {case!r}; one of {', '.join(CASES)}")
    opts = opts or SimOptions()
    if case == "disturbance" and not opts.dist_fraction:
        opts = replace(opts, dist_fraction=0.10, duration=max(opts.duration, 2.0))
    if ps is None:
        ps = load_preset("thesis-2link-inertia" if case == "inertia-error" else "thesis-2link")
    d = design_mfc(
        ps,
        inertia="preset" if case == "thesis-inertias" else "M",
        compensation=case != "uncompensated",
        disturbance_comp=variant == "dc-on",
    )
    ctrl = discrete_controller(d, opts.Ts, delay=opts.delay)
    plant_ps = _plant_for(case, ps)
    tick = closed_loop_tick(plant_ps, ctrl, opts, _quantum(ps))
    runs = {}
    cmd_both = None
    for links in ("both", "L", "U") if own_runs else ("both",):
        cmd = spot_weld_command(ps, duration=opts.duration, links=links)
        cmd_both = cmd if links == "both" else cmd_both
        runs[links] = simulate_closed_loop(plant_ps, ctrl, cmd, opts, quantum_ps=ps, tick=tick)
    res = CaseResult(
        case,
        _CASE_DOC[case],
        variant,
        runs["both"],
        {k: runs[k] for k in ("L", "U") if k in runs},
        cmd_both,
        arm_vector(plant_ps.arm),
    )
    res.metrics = case_metrics(res, opts)
    return res


def _settle(t, err, band, t0) -> float:
    """Last time after ``t0`` that ``|err|`` exceeds ``band``, minus ``t0`` (nan: never in)."""
    idx = np.nonzero((np.abs(err) > band) & (t >= t0))[0]
    if idx.size == 0:
        return 0.0
    if idx[-1] >= t.size - 1:
        return math.nan
    return float(t[idx[-1] + 1] - t0)


def _line_deviation(tip, p0, p1) -> np.ndarray:
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    d = tip - p0[None, :]
    return d[:, 0] * u[1] - d[:, 1] * u[0]


def case_metrics(res: CaseResult, opts: SimOptions) -> dict[str, dict[str, float]]:
    """Metrics per link (and the end effector) of a case.

    Per link (SI: rad, s, N m, %): coupling deviation, overshoot, settling times, steady-state
    error, peak torque, tracking peak, and the torque chatter at rest: ``T_rest_std`` and
    ``T_rest_pp`` [N m], the standard deviation and the peak-to-peak range of the applied
    torque reference over the last :data:`T_REST_WINDOW` (0.2 s) of the case. The end
    effector (``tip``): deviation from the commanded line and end error [mm].
    """
    b, cmd = res.both, res.cmd
    out: dict[str, dict[str, float]] = {}
    t_end = cmd.t_end
    last = b.t >= b.t[-1] - 0.02
    # the last T_REST_WINDOW of the case, as a tick count (no float comparison at the edge)
    n_rest = min(b.t.size, int(round(T_REST_WINDOW / opts.Ts)))
    for i, link in enumerate(("L", "U")):
        th = b.theta_a[:, i]
        goal = b.ref[-1, i]
        start = b.ref[0, i]
        move = goal - start
        err = th - goal
        coup = th - res.own[link].theta_a[:, i] if link in res.own else np.full_like(th, np.nan)
        if opts.dist_fraction:
            # with a disturbance, settle/steady-state are measured after the step
            t0 = opts.t_dist
        else:
            t0 = t_end
        over = max(0.0, float(np.max(np.sign(move) * err))) / abs(move) * 100 if move else 0.0
        out[link] = {
            "coupling_dev_rad": float(np.max(np.abs(coup))),
            "overshoot_pct": over,
            "settle_1pct_s": _settle(b.t, err, 0.01 * abs(move), t0),
            "settle_1urad_s": _settle(b.t, err, 1e-6, t0),
            "ss_error_rad": float(np.mean(err[last])),
            "peak_torque_Nm": float(np.max(np.abs(b.T[:, i]))),
            "tracking_peak_rad": float(np.max(np.abs(th - b.ref[:, i]))),
            # torque chatter at rest (encoder quantization): std and peak to peak of the
            # torque reference as applied to the motor (SimResult.T) over the last 0.2 s
            "T_rest_std": float(np.std(b.T[-n_rest:, i])),
            "T_rest_pp": float(np.ptp(b.T[-n_rest:, i])),
        }
    tip = forward_tip(b.theta_a, res.p_arm)
    # the commanded line (shifted with the plan, see simulate_closed_loop)
    p0, p1 = forward_tip(b.ref[[0, -1]], res.p_arm)
    dev = _line_deviation(tip, p0, p1)
    out["tip"] = {
        "line_dev_mm": float(np.max(np.abs(dev)) * 1e3),
        "end_error_mm": float(np.linalg.norm(tip[-1] - p1) * 1e3),
    }
    return out


def metrics_table(results: list[CaseResult]) -> str:
    """Format the metrics of several cases as a fixed-width text table."""
    head = (
        f"{'case':<16} {'DC':<6} {'link':<4} {'coup.dev':>10} {'overshoot':>9} "
        f"{'t_1%':>7} {'t_1urad':>8} {'ss.err':>10} {'T_peak':>7} {'line dev':>9}"
    )
    units = (
        f"{'':<16} {'':<6} {'':<4} {'[urad]':>10} {'[%]':>9} {'[ms]':>7} {'[ms]':>8} "
        f"{'[urad]':>10} {'[N m]':>7} {'[mm]':>9}"
    )
    lines = [head, units]
    for r in results:
        for link in ("L", "U"):
            m = r.metrics[link]
            dev = f"{r.metrics['tip']['line_dev_mm']:9.3f}" if link == "L" else ""

            def ms(v):
                return "   never" if not math.isfinite(v) else f"{v * 1e3:7.1f}"

            lines.append(
                f"{r.name:<16} {r.variant[3:]:<6} {link:<4} {m['coupling_dev_rad'] * 1e6:10.1f} "
                f"{m['overshoot_pct']:9.2f} {ms(m['settle_1pct_s']):>7} "
                f"{ms(m['settle_1urad_s']):>8} {m['ss_error_rad'] * 1e6:10.2f} "
                f"{m['peak_torque_Nm']:7.3f} {dev}"
            )
    return "\n".join(lines)
