"""The verification gate of ``servoforge codegen --robot``: the 2-link gate for n axes.

The criteria are those of the 2-link package (:func:`.verify.evaluate_gate`, the same
:class:`.verify.Criterion`/:class:`.verify.Gate` and the same :func:`.verify.mark_package`),
measured on the robot file's ``[move]`` by :func:`.nlink_kernel.kernel_sil` and by
:func:`robot_robustness`, with the limits of the robot file's ``[verify]`` table
(:class:`~servoforge.models.params.VerifyParams`, its defaults without one) and each joint's
``[joint.drive] T_noise_max``.

:func:`robot_robustness` is the spectral radius of the sampled closed loop at rest at the
design pose, one tick of computation delay: the Jacobian (CasADi AD) of the exact discrete
tick map, the n-axis plant tick as the SIL runs it (RK4, :data:`.nlink_kernel.PLANT_SUBSTEPS`
substeps per tick, the torque of the last tick applied) composed with the controller's step.
The plant of the robustness set has every joint's ``K_c`` scaled by ``1 + e_K`` and every
link's mass and inertia tensor by ``1 + e_J`` (so ``M``, the Coriolis terms and gravity scale
by ``1 + e_J``, exactly, at every pose: the 2-link set of :func:`.verify.robustness`); the
controller keeps its design. A rigid joint (``rigid = true``) has no spring to scale, and its
reflected rotor inertia ``N^2 J_m`` on ``M``'s diagonal is a motor's, not a link's: unscaled.
With gravity held by a plant that is not the design's, the loop does not come to rest
exactly at the design pose (its FB supplies the holding-torque error through a proportional
path): it is linearized about the equilibrium it settles to, found by Newton's method on the
tick map (``F(z) = z``). The loop is analysed inside the torque limits (the unsaturated
command, as the 2-link analysis does); an equilibrium that needs more than a drive's
``T_max`` has no spectral radius (NaN: the criterion fails).
"""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np

from ..models.params import VerifyParams
from .verify import Criterion, Gate, robustness_criteria

__all__ = [
    "scaled_robot",
    "scaled_plant_tick",
    "robot_robustness",
    "robot_gate",
    "robot_verify_params",
]

#: Newton iterations for the loop's rest equilibrium, and its tolerance: the largest residual
#: ``|F(z) - z|`` relative to ``1 + max |z|`` (the map is as well conditioned as the slowest
#: mode allows: 1 - rho ~ 5e-4 loses three to four digits of the 16).
NEWTON_ITERATIONS = 12
NEWTON_TOL = 1e-10


def robot_verify_params(robot) -> VerifyParams:
    """Return the robot file's ``[verify]`` limits, or the defaults (:class:`VerifyParams`)."""
    v = getattr(robot, "verify", None)
    return v if isinstance(v, VerifyParams) else VerifyParams()


def scaled_robot(robot, e_K: float = 0.0, e_J: float = 0.0):
    """Return the plant of one point of the robustness set.

    Every ``K_c`` x ``1 + e_K``, every link's mass and inertia x ``1 + e_J``. Scaling every
    body's mass and centroidal inertia scales the mass matrix, the Coriolis terms and
    gravity by the same factor at every pose (the centres of mass stay); a rigid joint has
    no ``K_c``, and its motor's ``N^2 J_m`` (the plant adds it to ``M``) stays.
    """
    from ..models.robot import Body

    s = 1.0 + e_J
    links = tuple(
        replace(lk, body=Body(s * lk.body.mass, lk.body.com, s * lk.body.inertia))
        for lk in robot.links
    )
    joints = tuple(
        js if js.K_c is None else replace(js, K_c=(1.0 + e_K) * js.K_c) for js in robot.joints
    )
    return replace(robot, links=links, joints=joints)


def scaled_plant_tick(robot, Ts: float, substeps: int | None = None) -> ca.Function:
    """Return the plant tick with the robustness set's errors as inputs.

    ``plant_tick_s(x, T, e_K, e_J) -> x_next``: :func:`.nlink_kernel.kernel_sil`'s plant tick
    (RK4 of :func:`~servoforge.models.chain.chain_plant_function`) for
    :func:`scaled_robot` ``(robot, e_K, e_J)``, built once from the nominal chain's ``M``,
    ``Cdq`` and ``G``: ``(M + D / (1 + e_J)) ddq = tau / (1 + e_J) - Cdq - G`` with ``tau``
    the springs' torques at ``(1 + e_K) K_c`` (flexible joints) and ``N T`` (rigid joints),
    and ``D`` the rigid joints' reflected rotor inertias ``N^2 J_m`` on the diagonal (a
    rotor is not a link: ``e_J`` does not scale it). A test checks it against the scaled
    robot's own plant.
    """
    from ..models.chain import chain_functions, plant_layout
    from ..models.integrate import rk4
    from .nlink_kernel import PLANT_SUBSTEPS

    f = chain_functions(robot)
    lay = plant_layout(robot)
    x, u = ca.SX.sym("x", lay.nx), ca.SX.sym("T", robot.n)
    e_K, e_J = ca.SX.sym("e_K"), ca.SX.sym("e_J")

    def rhs(xx):
        q = ca.vertcat(*lay.load_angles(xx))
        dq = ca.vertcat(*[xx[a + 1] for a in lay.load])
        M = f["M"](q)
        tau, motor = [], []
        for i, (js, im) in enumerate(zip(robot.joints, lay.motor, strict=True)):
            if im is None:  # rigid: the motor turns with the link
                M[i, i] = M[i, i] + js.N**2 * js.J_m / (1.0 + e_J)
                tau.append(js.N * u[i])
                motor.append([])
                continue
            th_s = xx[im] / js.N - q[i]
            t_s = (1.0 + e_K) * js.K_c * th_s + js.D_c * (xx[im + 1] / js.N - dq[i])
            tau.append(t_s)
            motor.append([xx[im + 1], (-t_s / js.N + u[i]) / js.J_m])
        ddq = ca.solve(M, ca.vertcat(*tau) / (1.0 + e_J) - f["Cdq"](q, dq) - f["G"](q))
        return ca.vertcat(*[ca.vertcat(*motor[i], dq[i], ddq[i]) for i in range(robot.n)])

    m = PLANT_SUBSTEPS if substeps is None else substeps
    return ca.Function(
        "plant_tick_s",
        [x, u, e_K, e_J],
        [rk4(rhs, x, Ts / m, m)],
        ["x", "T", "e_K", "e_J"],
        ["x_next"],
    )


def _tick_jacobians(d, ctrl):
    """Build the plant's and the controller's parts of the tick map and their Jacobians.

    Returns ``(plant, ctrl_lin, n_cont)``: ``plant(x, T, e_K, e_J) -> (x_next, dx/dx,
    dx/dT)``; ``ctrl_lin(s, dtheta_m, origin) -> (s_next, ds/ds, ds/dtheta_m)`` at the
    design pose's reference, with the stored torque the unsaturated command.
    """
    from ..models.chain import plant_layout

    n = d.n
    if ctrl.delay != 1:
        raise ValueError("the gate analyses the loop with its one-tick delay (delay=1)")
    n_cont = ctrl.n_cont  # 5 observer states per flexible joint, 3 per rigid one
    pt = scaled_plant_tick(d.robot, ctrl.Ts)
    x, u = ca.SX.sym("x", plant_layout(d.robot).nx), ca.SX.sym("T", n)
    e_K, e_J = ca.SX.sym("e_K"), ca.SX.sym("e_J")
    x1 = pt(x, u, e_K, e_J)
    plant = ca.Function("plant_lin", [x, u, e_K, e_J], [x1, ca.jacobian(x1, x), ca.jacobian(x1, u)])
    s = ca.SX.sym("s", ctrl.n_state)
    th, o = ca.SX.sym("dtheta_m", n), ca.SX.sym("origin", n)
    N = ca.DM([ld.N for ld in d.joints])
    s1, _, diag = ctrl.step_rel(s, ca.DM(list(d.pose)) - o / N, th, o)
    icmd = [ctrl.diag_names.index(f"T_cmd_{nm}") for nm in d.names]
    # inside the limits: the torque stored for the next tick is the unsaturated command
    s1 = ca.vertcat(s1[:n_cont], diag[icmd], s1[n_cont + n :])
    lin = ca.Function(
        "ctrl_lin", [s, th, o], [s1, ca.jacobian(s1, s), ca.jacobian(s1, th), diag[icmd]]
    )
    return plant, lin, n_cont


def _loop_at(d, ctrl, parts, e_K: float, e_J: float, about: str) -> dict:
    """Spectral radius of the loop linearized at rest for one plant error (see the module)."""
    from ..models.chain import chain_equilibrium, plant_layout

    plant, lin, n_cont = parts
    n = d.n
    lay = plant_layout(d.robot)
    nx = lay.nx
    x0, _ = chain_equilibrium(scaled_robot(d.robot, e_K, e_J), d.pose)
    x0 = np.asarray(x0, float).ravel()
    if about == "pose":  # the 2-link analysis' point: the controller at its nominal rest
        org = np.array(lay.motor_angles(np.asarray(chain_equilibrium(d.robot, d.pose)[0])))
    else:
        org = np.array(lay.motor_angles(x0))
    z = np.r_[x0, np.asarray(ctrl.init_rel(org), float).ravel()]
    nz = z.size

    def tick(z):
        xx, ss = z[:nx], z[nx:]
        x1, Ax, Bu = (np.array(v) for v in plant(xx, ss[n_cont : n_cont + n], e_K, e_J))
        s1, Cs, Cth, T = (np.array(v) for v in lin(ss, np.array(lay.motor_angles(xx)) - org, org))
        J = np.zeros((nz, nz))
        J[:nx, :nx] = Ax
        J[:nx, nx + n_cont : nx + n_cont + n] = Bu
        J[nx:, nx:] = Cs
        # d theta_m / dx: 1 at theta_m (flexible), N at theta_a (rigid: theta_m = N theta_a)
        for i, (im, ia, g) in enumerate(zip(lay.motor, lay.load, lay.gear, strict=True)):
            if im is None:
                J[nx:, ia] = g * Cth[:, i]
            else:
                J[nx:, im] = Cth[:, i]
        return np.r_[x1.ravel(), s1.ravel()], J, T.ravel()

    F, J, T = tick(z)
    res = float(np.max(np.abs(F - z))) / (1.0 + float(np.max(np.abs(z))))
    it = 0
    while about == "settled" and res > NEWTON_TOL and it < NEWTON_ITERATIONS:
        try:
            z = z - np.linalg.solve(J - np.eye(nz), F - z)
        except np.linalg.LinAlgError:  # a mode at exactly 1: the least-squares step
            z = z - np.linalg.lstsq(J - np.eye(nz), F - z, rcond=None)[0]
        F, J, T = tick(z)
        res = float(np.max(np.abs(F - z))) / (1.0 + float(np.max(np.abs(z))))
        it += 1
    q = z[list(lay.load)]
    out = {
        "rho": float(np.max(np.abs(np.linalg.eigvals(J)))),
        "pose_offset": float(np.max(np.abs(q - np.asarray(d.pose)))),
        "residual": res,
        "note": "",
    }
    lim = np.array([ld.T_max for ld in d.joints])
    if about == "settled" and not res <= NEWTON_TOL:
        out.update(rho=math.nan, note=f"no rest equilibrium found (residual {res:.1e})")
    elif np.any(np.abs(T) > lim):
        k = int(np.argmax(np.abs(T) / lim))
        out.update(rho=math.nan, note=f"holding needs {T[k]:.3g} N m on {d.names[k]} > T_max")
    return out


def robot_robustness(d, ctrl, vp: VerifyParams | None = None, *, about: str = "settled") -> dict:
    """Compute the sampled loop's spectral radius at the design point and over the set.

    Parameters
    ----------
    d
        The n-axis design (:class:`~servoforge.design.mfc.nlink.RobotMFCDesign`); its robot
        is the nominal plant.
    ctrl
        Its controller (:func:`~servoforge.design.mfc.nlink.robot_controller`, delay 1).
    vp
        The robustness set (``robust_Kc``, ``robust_Ja``, ``robust_grid``; default
        :class:`VerifyParams`).
    about
        ``"settled"``: linearize about the equilibrium the loop settles to (the gate);
        ``"pose"``: the plant at rest at the design pose and the controller at its nominal
        rest there, the point of the 2-link :func:`.verify.robustness` (for comparison).

    Returns
    -------
    dict
        ``{"design", "max", "at": [e_K, e_J], "e_K", "e_J", "rho": [[...]] (rows e_J,
        columns e_K), "pose_offset_max", "delay_ticks", "linearization", "notes"}``
        (``max`` NaN if a point has no spectral radius; ``notes`` say why).
    """
    if about not in ("settled", "pose"):
        raise ValueError(f"about must be 'settled' or 'pose', got {about!r}")
    vp = vp or VerifyParams()
    parts = _tick_jacobians(d, ctrl)
    g = int(vp.robust_grid)
    e_K = np.linspace(-vp.robust_Kc, vp.robust_Kc, g)
    e_J = np.linspace(-vp.robust_Ja, vp.robust_Ja, g)
    nominal = _loop_at(d, ctrl, parts, 0.0, 0.0, about)
    pts = [[_loop_at(d, ctrl, parts, float(k), float(j), about) for k in e_K] for j in e_J]
    rho = np.array([[p["rho"] for p in row] for row in pts])
    if np.any(np.isnan(rho)):
        j, k = np.argwhere(np.isnan(rho))[0]
        worst = math.nan
    else:
        j, k = np.unravel_index(int(np.argmax(rho)), rho.shape)
        worst = float(rho[j, k])
    notes = [
        f"e_K {e_K[kk]:+.2g}, e_J {e_J[jj]:+.2g}: {pts[jj][kk]['note']}"
        for jj in range(g)
        for kk in range(g)
        if pts[jj][kk]["note"]
    ]
    if nominal["note"]:
        notes.insert(0, f"design point: {nominal['note']}")
    return {
        "design": nominal["rho"],
        "max": worst,
        "at": [float(e_K[k]), float(e_J[j])],
        "e_K": [float(v) for v in e_K],
        "e_J": [float(v) for v in e_J],
        "rho": [[float(v) for v in row] for row in rho],
        "pose_offset_max": max(p["pose_offset"] for row in pts for p in row),
        "delay_ticks": int(ctrl.delay),
        "linearization": about,
        "notes": notes,
    }


def robot_gate(robot, sil, rob: dict, vp: VerifyParams | None = None) -> Gate:
    """Evaluate the acceptance criteria of a robot file's package.

    Parameters
    ----------
    robot
        The robot file (its joints' ``[joint.drive] T_noise_max``).
    sil
        The closed loop on the file's ``[move]`` with the single build:
        :func:`.nlink_library.library_sil`'s result (the package's, through the C API) or
        :func:`.nlink_kernel.kernel_sil`'s (the kernels alone; the same fields).
    rob
        :func:`robot_robustness`'s result.
    vp
        The limits (default: the file's ``[verify]``, :func:`robot_verify_params`).

    Returns
    -------
    Gate
        Every criterion with its value, limit and verdict (the 2-link gate's criteria).
    """
    vp = vp or robot_verify_params(robot)
    names = robot.joint_names
    kt = int(np.argmax(sil.track_err_final))
    if any(js.rigid for js in robot.joints):  # no spring to scale, the rotors not links
        cs = robustness_criteria(
            rob, vp, "every flexible joint's K_c", "link masses and inertias (not the rotors)"
        )
    else:
        cs = robustness_criteria(rob, vp, "every joint's K_c", "link masses and inertias")
    if rob["notes"]:  # a point without a spectral radius (NaN): say why
        cs[1] = replace(cs[1], note=cs[1].note + "; " + "; ".join(rob["notes"][:3]))
    cs += [
        Criterion("no-saturation", "ticks with a saturated torque command (double loop)",
                  sil.saturated_ticks, vp.saturated_ticks_max, "<=", "ticks",
                  note=f"of {len(sil.T_c)}"),
        Criterion("tracking", "final tracking error (load angle - last reference at the end "
                  "of the run), max over the joints (double loop)",
                  float(np.max(sil.track_err_final)), vp.track_err_max, "<=", "rad",
                  note=f"worst: {names[kt]}"),
        Criterion("single-vs-double", "max load-angle difference, single loop vs double loop",
                  sil.single_angle_diff, vp.single_double_angle_max, "<=", "rad"),
        Criterion("single-tick", "one-tick torque error of the single kernel on the double "
                  "loop's inputs", sil.single_tick_abs, vp.single_tick_torque_max, "<=", "N m"),
        Criterion("c-vs-python", "double C build vs the Python step in closed loop, relative "
                  "torque", sil.double_rel, vp.double_rel_max, "<=", "",
                  note=f"{sil.ticks_differ} of {len(sil.T_c)} ticks not bit-identical"),
        Criterion("loop-vs-loop", "max torque difference single loop vs double loop (encoder "
                  "chatter amplifies the rounding; not a measure of the arithmetic)",
                  sil.single_loop_abs, None, "<=", "N m", gated=False),
    ]  # fmt: skip
    for name, js, val in zip(names, robot.joints, sil.torque_noise_rest, strict=True):
        lim = None if js.drive is None else js.drive.T_noise_max
        cs.append(
            Criterion(
                f"noise-{name}",
                f"torque-reference noise at rest, std of T_ref of {name} over the last "
                f"{sil.noise_window:g} s of the run (encoder quantization)",
                val,
                lim,
                "<=",
                "N m",
                gated=lim is not None,
                note="gated by its [joint.drive] T_noise_max"
                if lim is not None
                else "reported; gated when its [joint.drive] T_noise_max is set",
            )
        )
    return Gate(tuple(cs), skipped=False, robustness=rob)
