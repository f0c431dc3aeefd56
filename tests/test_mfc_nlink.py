"""The n-axis MFC (design/mfc/nlink.py): decoupling, 4th-order laws, observers, the thesis
arm as the 2-link special case, refusals, and ``servoforge design --robot``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from servoforge.checks import nlink as nlink_checks
from servoforge.cli import main
from servoforge.design import mfc
from servoforge.design.mfc import nlink
from servoforge.models import coupling
from servoforge.models.chain import chain_functions
from servoforge.models.errors import ParameterError
from servoforge.models.paramset import load_preset
from servoforge.models.robot import JointSpec, bundled_robot_path, load_robot, robot_from_dh

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"


@pytest.fixture(scope="module", params=[3, 6], ids=["n3", "n6"])
def design(request):
    return nlink_checks.scenario_design(request.param)


def test_bundled_nlink_robot_files_equal_the_examples():
    """The check rows read the bundled copies; users copy the examples."""
    for name in ("slu-3axis-dh.toml", "ur5.toml", "ur5-rigid-wrist.toml"):
        assert (bundled_robot_path("ur5").parent / name).read_bytes() == (
            ROBOTS / name
        ).read_bytes()
    urdf = "example-robot-data/ur5_robot.urdf"
    assert (bundled_robot_path("ur5").parent / urdf).read_bytes() == (ROBOTS / urdf).read_bytes()


def test_load_inertia_is_one_over_the_inverse_mass_matrix_diagonal(design):
    """J_a,i = 1/(M^-1)_ii: the inertia joint i accelerates when the others are free."""
    Minv = np.linalg.inv(design.M0)
    J_a = np.array([ld.J_a for ld in design.joints])
    # both are 1/(M^-1)_ii from the same M: a few roundings
    np.testing.assert_allclose(J_a * np.diag(Minv), 1.0, rtol=1e-14, atol=0)
    # and I - R = diag(M^-1)^-1 M^-1 (the cross-correction's matrix, by its definition)
    np.testing.assert_allclose(
        np.eye(design.n) - design.R, Minv / np.diag(Minv)[:, None], rtol=0, atol=1e-14
    )


def test_thesis_robot_load_inertias_are_det_M_over_M_jj():
    """For two links J_a,i = det M / M_jj (coupling model, erratum 4)."""
    ps = load_preset("thesis-2link")
    cm = coupling.coupling_model(ps, mfc.DEFAULT_POSE, inertia="M")
    for name in ("thesis-2link", "thesis-2link-dh"):
        robot = load_robot(bundled_robot_path(name))
        d = nlink.design_mfc_robot(robot, [(8, 6, 100), (19, 7, 100)], mfc.DEFAULT_POSE)
        # the chain's M equals the 2-link arm's to rounding (check row robot.thesis-*)
        np.testing.assert_allclose(
            [ld.J_a for ld in d.joints], [cm.J_aL, cm.J_aU], rtol=1e-14, atol=0
        )
        np.testing.assert_allclose(d.R, [[0, cm.r_LU], [cm.r_UL, 0]], rtol=0, atol=1e-14)


def test_cross_transfer_functions_vanish_and_diagonals_are_the_4th_order_law(design):
    cross, diag = nlink_checks.decoupling_errors(design)
    # exact in exact arithmetic; the balanced 4n-state solve leaves rounding (~1e-15)
    assert cross <= 1e-10
    assert diag <= 1e-10
    # with gravity the decoupling is exact too (gravity is in the conditions)
    H = nlink.ff_frequency_response(design, [0.5, 5.0, 50.0], gravity=True)
    off = np.abs(H) / np.abs(np.einsum("kii->ki", H))[:, :, None]
    for i in range(design.n):
        off[:, i, i] = 0
    assert off.max() <= 1e-10


def test_decoupling_fails_without_the_compensation(design):
    """The cross-TF oracle can fail: without T_CFF the FF model is coupled."""
    from dataclasses import replace

    cross, _ = nlink_checks.decoupling_errors(replace(design, compensation=False))
    assert cross > 1e-3


def test_nonlinear_step_follows_its_own_law_and_moves_no_other_joint():
    """Independent twin: the nonlinear FF model with gravity, integrated in time, after a step
    of one joint's reference. Each FF load angle obeys its own linear 4th-order law exactly,
    so joint j follows 1 - e^{-wt} sum_{k<4} (wt)^k/k! and the others stay at rest."""
    d = nlink_checks.scenario_design(3)
    f = nlink.robot_ff_model_function(d)
    # rest state at the pose: theta_m from the springs carrying gravity
    G = np.array(chain_functions(d.robot)["G"](list(d.pose))).ravel()
    x0 = np.zeros(12)
    for i, ld in enumerate(d.joints):
        x0[4 * i] = ld.N * (d.pose[i] + G[i] / ld.K_c)
        x0[4 * i + 2] = d.pose[i]
    # at rest: the motor rows balance terms of ~1e3 rad/s^2 (K_c theta_s / (N J_m)): rounding
    np.testing.assert_allclose(np.array(f(x0, list(d.pose))[0]).ravel(), 0, rtol=0, atol=1e-7)
    j, step = 1, 0.05
    r = np.array(d.pose)
    r[j] += step
    sol = solve_ivp(
        lambda t, x: np.array(f(x, r)[0]).ravel(),
        (0, 0.3),
        x0,
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
        dense_output=True,
    )
    t = np.linspace(0, 0.3, 61)
    y = sol.sol(t)[[2, 6, 10]]
    w = 2 * math.pi * d.joints[j].f_gFF
    wt = w * t
    law = step * (1 - np.exp(-wt) * (1 + wt + wt**2 / 2 + wt**3 / 6))
    # integrator tolerance 1e-11 relative on states of ~1e2 (motor angles): ~1e-9 rad
    np.testing.assert_allclose(y[j] - d.pose[j], law, rtol=0, atol=1e-8)
    for i in (0, 2):
        np.testing.assert_allclose(y[i] - d.pose[i], 0, rtol=0, atol=1e-8)


def test_observer_poles(design):
    e_c, e_d = nlink.observer_pole_errors(design)
    # continuous: affine solve of the char. polynomial; discrete: Ackermann in delta form
    assert e_c <= 1e-8 and e_d <= 1e-6


@pytest.mark.parametrize("name", ["thesis-2link", "thesis-2link-dh"])
def test_thesis_robot_file_gives_the_2link_controller(name):
    """n = 2: the controller from the robot file (URDF and DH) is the 2-link one."""
    e_step, e_init = nlink_checks.thesis_controller_difference(n_states=8, robot_name=name)
    # the same arithmetic up to the chain's M, C, G (rounding, robot.thesis-* rows) and more
    # fixed-point iterations of the rest state (12 in the 2-link form, to rounding here)
    assert e_step <= 1e-12 and e_init <= 1e-12


def test_n6_controller_runs_bumpless_at_rest():
    """At rest at the measured angles, with the reference at the rest pose, the torque is the
    holding torque G/N and the state does not move (delay 1)."""
    d = nlink_checks.scenario_design(6)
    c = nlink.robot_controller(d, delay=1)
    G = np.array(chain_functions(d.robot)["G"](list(d.pose))).ravel()
    th = [ld.N * (q + g / ld.K_c) for ld, q, g in zip(d.joints, d.pose, G, strict=True)]
    s0 = np.array(c.init(th)).ravel()
    s1, T, diag = (np.array(v).ravel() for v in c.step(s0, list(d.pose), th))
    hold = np.array([g / ld.N for g, ld in zip(G, d.joints, strict=True)])
    # fixed point to rounding; the torques are sums of terms up to ~1e2 N m
    np.testing.assert_allclose(T, hold, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(s1, s0, rtol=1e-9, atol=1e-9)
    assert len(c.diag_names) == diag.size == 9 * 6
    assert c.step.name_in() == ["state", "theta_aref", "theta_m"]


def _two_link(mass1: float, offset2: float):
    js = [JointSpec(name=n, J_m=2e-5, N=100.0, K_c=500.0, drive=None) for n in ("a", "b")]
    rows = [
        {"a": 0.3, "mass": mass1, "com": (-0.15, 0, 0)},
        {"a": 0.3, "mass": 2.0, "com": (0.0, 0, 0), "theta_offset": offset2},
    ]
    return robot_from_dh(rows, js, convention="standard", gravity=(0, -9.81, 0))


def test_singular_cross_correction_is_refused():
    """A tip point mass on a massless link 1: M is singular with the arm stretched."""
    robot = _two_link(0.0, math.pi / 2)
    nlink.design_mfc_robot(robot, [(20, 10, 200)] * 2, (0.0, 0.0))  # bent: fine
    with pytest.raises(ParameterError, match=r"\(I - R\) T_ext = d is singular"):
        nlink.design_mfc_robot(robot, [(20, 10, 200)] * 2, (0.0, -math.pi / 2))


def test_bad_inputs_are_refused():
    robot = _two_link(1.0, 0.0)
    with pytest.raises(ParameterError, match="2 joints"):
        nlink.design_mfc_robot(robot, [(20, 10, 200)], (0.0, 0.5))
    with pytest.raises(ParameterError, match="three positive"):
        nlink.design_mfc_robot(robot, [(20, 10, 200), (20, -1, 200)], (0.0, 0.5))
    with pytest.raises(ParameterError, match="missing: b"):
        nlink.design_mfc_robot(robot, {"a": (20, 10, 200)}, (0.0, 0.5))
    with pytest.raises(ParameterError, match="2 finite"):
        nlink.design_mfc_robot(robot, [(20, 10, 200)] * 2, (0.0,))


def test_design_command_with_a_robot_file(capsys, tmp_path):
    robot = str(ROBOTS / "slu-3axis-dh.toml")
    bare = tmp_path / "slu.toml"  # without its [design] and [move] tables
    text = (ROBOTS / "slu-3axis-dh.toml").read_text(encoding="utf-8")
    bare.write_text(text[: text.index("\n# The MFC design and the move")], encoding="utf-8")
    assert main(["design", "--robot", str(bare), "--pose", "0.3", "-1", "1.5"]) == 2
    args = ["design", "--robot", robot, "--pose", "0.3", "-1", "1.5"]
    err = capsys.readouterr().err
    assert "--f-ff" in err and "anti-resonances" in err and "Traceback" not in err
    full = args + ["--f-ff", "33", "35", "47", "--f-fb", "22", "24", "32", "--f-ob", "200"]
    assert main(full + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    d = nlink_checks.scenario_design(3)
    assert out["n"] == 3 and list(out["joints"]) == ["S", "L", "U"]
    for name, ld in zip(d.names, d.joints, strict=True):
        assert out["joints"][name]["K_PFF"] == ld.K_PFF
    assert main(full) == 0
    assert "cross-correction R_ij" in capsys.readouterr().out
    assert main(["design", "--robot", robot, "--f-ff", "1", "2"]) == 2
    assert main(["design", "--pose", "1", "2"]) == 2
    # the file's [design] gives what the options do not: its f_gFF 33 Hz on every joint, and
    # an option overrides it
    capsys.readouterr()
    assert main(["design", "--robot", robot, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pose_rad"] == [0.3, -1.0, 1.5]
    assert [out["joints"][n]["f_gFF"] for n in "SLU"] == [33.0] * 3
    assert main([*args, "--f-ff", "30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [out["joints"][n]["f_gFF"] for n in "SLU"] == [30.0] * 3
    assert [out["joints"][n]["f_gOB"] for n in "SLU"] == [200.0] * 3
    assert main(["design", "--robot", robot, "--preset", "thesis-2link"]) == 2


# --- closed loop on the nonlinear n-axis plant (issue 19 item 5, joint-space move) -------------
def test_ptp_command_is_minimum_jerk():
    from servoforge.design.mfc.nlink_sim import ptp_command

    t, th = ptp_command([0.0, 1.0], [1.0, 0.0], t_move=0.4, duration=0.5, Ts=1e-3)
    u = 0.2 / 0.4
    # s(1/2) = 1/2 by symmetry; rests at the goal after t_move
    np.testing.assert_allclose(th[200], [u, 1 - u], rtol=0, atol=1e-15)
    np.testing.assert_allclose(th[-1], [1.0, 0.0], rtol=0, atol=0)
    # zero rate at both ends: the first difference is O(h^3)
    assert np.max(np.abs(th[1] - th[0])) < 1e-6


def test_n3_closed_loop_tracks_and_the_compensation_removes_the_coupling():
    """Nonlinear 3-axis plant with quantization, torque limits and the one-tick delay: the
    move ends on the goal, and the decoupling compensation cuts each axis's coupling deviation
    (all joints moving minus the joint alone) to below 0.1 of the uncompensated one."""
    from servoforge.design.mfc import nlink_sim

    d = nlink_checks.scenario_design(3)
    goal = np.array(d.pose) + [0.3, -0.3, 0.3]
    opts = nlink_sim.RobotSimOptions(duration=0.8)
    ctrl = nlink.robot_controller(d, delay=1)
    t, th = nlink_sim.ptp_command(d.pose, goal, t_move=0.4, duration=opts.duration)
    res = nlink_sim.simulate_robot(d.robot, ctrl, t, th, opts)
    # at rest 0.4 s after the move: within a few encoder quanta (2 pi / 2^20 / N = 6e-8 rad)
    np.testing.assert_allclose(res.theta_a[-1], res.ref[-1], rtol=0, atol=5e-7)
    assert np.all(np.abs(res.T) <= 12.0)
    dev = nlink_sim.coupling_deviations(d, goal, opts=opts)
    # measured: ratios 0.004-0.008 and uncompensated deviations of 1.5e-5 to 2.8e-5 rad
    assert np.all(dev["uncompensated"] > 5e-6)
    assert np.all(dev["compensated"] < 0.1 * dev["uncompensated"])


def test_line_case_metrics_table_and_plot(tmp_path):
    """The tool line on the 3-axis arm: metrics per axis and variant, the table, the figure."""
    pytest.importorskip("matplotlib")
    from servoforge.design.mfc import nlink_plots, nlink_sim

    d = nlink_checks.scenario_design(3)
    opts = nlink_sim.RobotSimOptions(duration=0.6)
    res = nlink_sim.run_robot_case(d, "line", [0.0, 0.0, -0.04], opts=opts)
    m = res.metrics
    assert set(m) == {"compensated", "uncompensated"}
    for key in m:
        assert set(m[key]) == {"S", "L", "U", "tool"}
        # the plant ends on the line's end (a few encoder quanta: 6e-8 rad on the load)
        assert m[key]["tool"]["end_error_mm"] < 1e-3
        # S does not move for a vertical line: no overshoot is computed for it
        assert m[key]["S"]["overshoot_pct"] == 0.0
    # the moving axes' coupling (measured 2.6e-6 and 3.8e-6 rad uncompensated, ratio < 0.02)
    for ax in ("L", "U"):
        un, co = (m[k][ax]["coupling_dev_rad"] for k in ("uncompensated", "compensated"))
        assert un > 1e-6 and co < 0.1 * un
    text = nlink_sim.robot_metrics_table(res)
    assert text.count("\n") == 2 + 2 * 4 - 1 and "tool point" in text
    png = nlink_plots.plot_robot_case(res, tmp_path / "line.png")
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("n", [3, 6])
def test_line_command_follows_the_line_with_the_orientation_held(n):
    from servoforge.design.mfc import nlink_sim

    d = nlink_checks.scenario_design(n)
    kin = nlink_sim.tool_kinematics(d.robot)
    p0, R0 = (np.array(v) for v in kin(list(d.pose))[:2])
    disp = np.array([0.01, -0.02, -0.04])
    t, th, q = nlink_sim.line_command(d.robot, d.pose, disp, duration=0.5)
    s = np.linspace(0, 1, q.shape[0])
    prof = 10 * s**3 - 15 * s**4 + 6 * s**5
    for k in range(q.shape[0]):
        p, R = (np.array(v) for v in kin(q[k])[:2])
        # the IK's convergence tolerance is 1e-12 on the task error
        np.testing.assert_allclose(p.ravel(), p0.ravel() + prof[k] * disp, rtol=0, atol=1e-12)
        if n >= 6:
            np.testing.assert_allclose(R, R0, rtol=0, atol=1e-12)
    assert th.shape == (4000, n) and t[1] - t[0] == pytest.approx(125e-6, rel=1e-12)
    # the interpolator ends on the last IK point
    np.testing.assert_allclose(th[-1], q[-1], rtol=0, atol=1e-12)
    # own-reference runs: the other joints hold the start pose
    _, th1, _ = nlink_sim.line_command(d.robot, d.pose, disp, duration=0.5, joints=[1])
    np.testing.assert_array_equal(th1[:, 0], d.pose[0])
    np.testing.assert_allclose(th1[:, 1], th[:, 1], rtol=0, atol=0)


def test_line_command_is_refused_near_a_singularity():
    """The S-L-U arm stretched (U = 0): the position Jacobian loses rank."""
    from servoforge.design.mfc import nlink_sim

    d = nlink_checks.scenario_design(3)
    with pytest.raises(ValueError, match="near a singularity"):
        nlink_sim.line_command(d.robot, (0.3, -1.0, 0.0), [0.0, 0.0, -0.04], duration=0.5)


def test_panda_7_axes_is_decoupled():
    """n = 7 (the Panda URDF): the same statements hold beyond the check's n = 3 and 6."""
    robot = load_robot(ROBOTS / "panda.toml")
    pose = (0.2, -0.5, 0.3, -2.0, 0.2, 1.6, 0.5)
    d = nlink.design_mfc_robot(robot, nlink_checks.scenario_frequencies(robot, pose), pose)
    cross, diag = nlink_checks.decoupling_errors(d)
    # measured 3.6e-14 and 1.1e-14 (balanced 28-state solve)
    assert cross <= 1e-10 and diag <= 1e-10
    e_c, e_d = nlink.observer_pole_errors(d)
    assert e_c <= 1e-8 and e_d <= 1e-6


def test_torque_limit_per_joint():
    """A joint without [joint.drive] has no limit; the other is clamped at its T_max."""
    from servoforge.models.robot import DriveSpec

    drive = DriveSpec(T_max=0.5, counts_per_rev=4096, max_speed=300.0)
    js = [
        JointSpec(name="a", J_m=2e-5, N=100.0, K_c=500.0, drive=drive),
        JointSpec(name="b", J_m=2e-5, N=100.0, K_c=500.0),
    ]
    rows = [{"a": 0.3, "mass": 1.0, "com": (-0.15, 0, 0)}, {"a": 0.3, "mass": 2.0}]
    robot = robot_from_dh(rows, js, convention="standard", gravity=(0, -9.81, 0))
    d = nlink.design_mfc_robot(robot, [(20, 10, 200)] * 2, (0.3, 0.5))
    c = nlink.robot_controller(d)
    s0 = c.init([30.0, 50.0])
    # a reference 1 rad away: FF torques far beyond 0.5 N m on both joints
    _, T, diag = c.step(s0, [1.3, 1.5], [30.0, 50.0])
    T_cmd = np.array(diag).ravel()[-2:]
    assert abs(T_cmd[0]) > 0.5 and abs(T_cmd[1]) > 0.5
    assert float(T[0]) == pytest.approx(np.sign(T_cmd[0]) * 0.5, abs=0)
    assert float(T[1]) == float(T_cmd[1])


# --- the robot file's [design] and [move] tables (issue 19 item 5) ----------------------------
SLU = ROBOTS / "slu-3axis-dh.toml"


def _slu_with(tmp_path, tables: str) -> Path:
    """The shipped 3-axis file with its [design]/[move] replaced by ``tables``."""
    text = SLU.read_text(encoding="utf-8")
    head = text[: text.index("\n# The MFC design and the move")]
    p = tmp_path / "arm.toml"
    p.write_text(head + "\n" + tables, encoding="utf-8")
    return p


def _line_of(path: Path, needle: str) -> int:
    lines = path.read_text(encoding="utf-8").splitlines()
    return next(k + 1 for k, ln in enumerate(lines) if ln.startswith(needle))


def test_design_and_move_tables_are_read():
    r = load_robot(SLU)
    assert r.design.pose == (0.3, -1.0, 1.5)
    # a common f_gFF on every joint, per-joint f_gFB, common f_gOB
    assert r.design.frequencies == ((33.0, 22.0, 200.0), (33.0, 24.0, 200.0), (33.0, 32.0, 200.0))
    assert r.move.start is None and r.move.goal == (0.6, -1.3, 1.8)
    assert r.move.t_move == 0.4 and r.move.duration == 0.6
    # the shipped line end is the design pose's tool point moved by (0.03, 0.02, -0.04) m
    from servoforge.design.mfc import nlink_sim

    p0 = np.array(nlink_sim.tool_kinematics(r)(list(r.design.pose))[0]).ravel()
    # 1e-6 m: the file gives the end point to 6 decimals
    np.testing.assert_allclose(np.array(r.move.line_end) - p0, [0.03, 0.02, -0.04], atol=1e-6)
    # the file's design is the check scenario's controller law, the frequencies aside
    d = nlink_sim.design_from_file(r)
    assert d.pose == r.design.pose and [ld.f_gFF for ld in d.joints] == [33.0] * 3
    # a robot file without the tables has none
    assert load_robot(ROBOTS / "thesis-2link-dh.toml").design is None
    for name in ("thesis-2link", "ur5"):
        rr = load_robot(ROBOTS / f"{name}.toml")
        assert rr.design is not None and rr.move is not None and rr.move.line_end is not None


def test_move_defaults(tmp_path):
    p = _slu_with(
        tmp_path,
        "[design]\npose = [0.3, -1.0, 1.5]\nf_gFF = 30\nf_gFB = 20\nf_gOB = 200\n"
        "[move]\nstart = [0.2, -1.0, 1.4]\ngoal = [0.3, -1.1, 1.6]\nt_move = 0.3\n",
    )
    r = load_robot(p)
    assert r.move.start == (0.2, -1.0, 1.4) and r.move.line_end is None
    assert r.move.duration == pytest.approx(0.3 + 0.2, abs=1e-15)  # t_move + MOVE_REST


_DESIGN = "[design]\npose = [0.3, -1.0, 1.5]\nf_gFF = 33\nf_gFB = [22, 24, 32]\nf_gOB = 200\n"
_MOVE = "[move]\ngoal = [0.6, -1.3, 1.8]\nt_move = 0.4\n"


@pytest.mark.parametrize(
    ("tables", "needle", "match"),
    [
        (_DESIGN.replace("[0.3, -1.0, 1.5]", "[0.3, -1.0]"), "pose =", "list of 3 finite"),
        (_DESIGN.replace("[22, 24, 32]", "[22, 24]"), "f_gFB =", "2 frequencies for 3 joints"),
        (_DESIGN.replace("f_gOB = 200", "f_gOB = -200"), "f_gOB =", "must be > 0"),
        (_DESIGN.replace("f_gFF = 33", "f_gFF = true"), "f_gFF =", "finite number"),
        (_DESIGN.replace("f_gOB = 200\n", ""), "[design]", "missing f_gOB"),
        (_DESIGN + "f_gXY = 1\n", "f_gXY =", "unknown key 'f_gXY'"),
        (_DESIGN + _MOVE.replace("goal", "target"), "target =", "unknown key 'target'"),
        (_DESIGN + "[move]\nt_move = 0.4\n", "[move]", "goal .* and/or line_end"),
        (_DESIGN + _MOVE + "duration = 0.3\n", "duration =", r"must be in \[0.4, 60"),
        (_DESIGN + _MOVE.replace("t_move = 0.4", "t_move = 0"), "t_move =", "must be > 0"),
        (_DESIGN + _MOVE + "line_end = [0.1, 0.2]\n", "line_end =", "list of 3 finite"),
        (_DESIGN + _MOVE + "start = [0, 0, 0, 0]\n", "start =", "list of 3 finite"),
        (_DESIGN + "[moves]\nx = 1\n", "[moves]", "unknown table 'moves'"),
    ],
)
def test_design_and_move_errors_are_located(tmp_path, tables, needle, match):
    p = _slu_with(tmp_path, tables)
    with pytest.raises(ParameterError, match=match) as ei:
        load_robot(p)
    assert ei.value.path == p and ei.value.line == _line_of(p, needle)


def test_line_through_a_singularity_is_refused_at_line_end(tmp_path):
    """A line to a point beyond the arm's reach (0.82 m) stretches it: refused at its line."""
    from servoforge.design.mfc import nlink_sim

    p = _slu_with(tmp_path, _DESIGN + "[move]\nline_end = [-1.2, -0.3, 0.3]\nt_move = 0.4\n")
    with pytest.raises(ParameterError, match="cannot be run: .*singularity|did not converge") as e:
        nlink_sim.run_robot_file(load_robot(p))
    assert e.value.field == "move.line_end" and e.value.line == _line_of(p, "line_end =")


def test_a_singular_design_pose_is_refused_at_the_pose(tmp_path):
    """A [design] pose where (I - R) is singular is refused at the pose's line (the 2-link DH
    arm of test_singular_cross_correction_is_refused, bent to -pi/2)."""
    from servoforge.design.mfc import nlink_sim

    r = _two_link(0.0, math.pi / 2)  # the 2-link DH arm of test_singular_cross_correction
    spec_pose = (0.0, -math.pi / 2)
    from dataclasses import replace

    from servoforge.models.robot import DesignSpec

    r = replace(r, design=DesignSpec(spec_pose, ((20.0, 10.0, 200.0),) * 2, {"pose": 7}))
    with pytest.raises(ParameterError, match="singular") as e:
        nlink_sim.design_from_file(r)
    assert e.value.line == 7 and e.value.field == "design.pose"


def test_coupling_verdicts_floor_rule():
    """pass / FAIL by the ratio, 'floor' below QUANT_FLOOR load-side quanta uncompensated."""
    from servoforge.design.mfc import nlink_sim

    r = load_robot(SLU)
    q = r.joints[0].drive.resolution / r.joints[0].N  # 2 pi / 2^20 / 101 rad
    floor = nlink_sim.QUANT_FLOOR * q
    un = {"S": 100 * q, "L": 100 * q, "U": 0.9 * floor}
    co = {"S": 0.05 * 100 * q, "L": 0.2 * 100 * q, "U": 0.8 * floor}
    res = nlink_sim.RobotCaseResult(
        "ptp",
        {},
        {
            "compensated": {k: {"coupling_dev_rad": v} for k, v in co.items()},
            "uncompensated": {k: {"coupling_dev_rad": v} for k, v in un.items()},
        },
        ("S", "L", "U"),
    )
    v = nlink_sim.coupling_verdicts(res, r)
    assert [v[k]["verdict"] for k in "SLU"] == ["pass", "FAIL", "floor"]
    assert v["S"]["ratio"] == pytest.approx(0.05, rel=1e-12)
    assert v["U"]["floor_rad"] == pytest.approx(10 * 2 * math.pi / 2**20 / 101, rel=1e-12)
    text = nlink_sim.robot_coupling_table(res, r)
    assert "at the quantization floor" in text and "FAIL" in text
    # ideal encoders: no floor, U judged by its ratio (0.8 / 0.9 >= 0.1)
    v = nlink_sim.coupling_verdicts(res, r, quantized=False)
    assert v["U"]["verdict"] == "FAIL" and v["U"]["floor_rad"] == 0.0


# --- rigid joints (dynamic extension of their FF torques) ---------------------------------------
def _mixed_two_link(rigid: tuple[bool, bool]):
    """The 2-link arm of :func:`_two_link` (bent) with the joints flagged rigid as given."""
    js = [
        JointSpec(name=n, J_m=2e-5, N=100.0, K_c=None if r else 500.0, rigid=r)
        for n, r in zip("ab", rigid, strict=True)
    ]
    rows = [
        {"a": 0.3, "mass": 1.0, "com": (-0.15, 0, 0)},
        {"a": 0.3, "mass": 2.0, "com": (0.0, 0, 0), "theta_offset": math.pi / 2},
    ]
    return robot_from_dh(rows, js, convention="standard", gravity=(0, -9.81, 0))


_MIXED = [(False, True), (True, False), (True, True)]
_POSE2 = (0.3, 0.5)


@pytest.fixture(scope="module")
def rigid_design():
    return nlink_checks.rigid_scenario_design()


def test_rigid_inertias_are_the_mass_matrix_with_the_rigid_motors():
    """J_tot,j = 1/(M'^-1)_jj with M' = M + diag(N^2 J_m) on the rigid joints (their motors
    turn with the links), J_a,j = J_tot,j - N^2 J_m; for two links J_tot = det M' / M'_kk."""
    for rig in _MIXED:
        robot = _mixed_two_link(rig)
        d = nlink.design_mfc_robot(robot, [(20, 10, 200)] * 2, _POSE2)
        M = np.array(chain_functions(robot)["M"](list(_POSE2)), float)
        Mp = M + np.diag([100.0**2 * 2e-5 if r else 0.0 for r in rig])
        for j, ld in enumerate(d.joints):
            k = 1 - j
            J = np.linalg.det(Mp) / Mp[k, k]  # the 2x2 cofactor form, not the code's inverse
            # two roundings of a 2x2 determinant of entries ~0.5 kg m^2
            if rig[j]:
                assert isinstance(ld, nlink.RigidJointDesign)
                np.testing.assert_allclose(ld.J_tot, J, rtol=1e-13, atol=0)
                np.testing.assert_allclose(ld.J_a, J - 100.0**2 * 2e-5, rtol=1e-12, atol=0)
                np.testing.assert_allclose(ld.J_T * 100.0**2, ld.J_tot, rtol=1e-15, atol=0)
            else:
                np.testing.assert_allclose(ld.J_a, J, rtol=1e-13, atol=0)


def test_rigid_robot_is_decoupled_and_follows_its_laws(rigid_design):
    """The shipped rigid-wrist UR5 and 2-link arms with any mix of rigid joints: no cross
    transfer functions, every diagonal its 4th-order law, a rigid joint's load angle the rigid
    body N / (J_tot s^2) in its own FF torque; without the compensation the cross-TF oracle
    fails."""
    from dataclasses import replace

    for d in [rigid_design] + [
        nlink.design_mfc_robot(_mixed_two_link(r), [(20, 10, 200)] * 2, _POSE2) for r in _MIXED
    ]:
        cross, diag = nlink_checks.decoupling_errors(d)
        e4, e2 = nlink_checks.rigid_law_errors(d)
        # exact in exact arithmetic; the balanced solve leaves rounding (~1e-15; e2 ~1e-12
        # from V_jj ~ s^4 cancelling at f_gFF/10)
        assert cross <= 1e-10 and diag <= 1e-10 and e4 <= 1e-10 and e2 <= 1e-10, (cross, diag)
        assert nlink_checks.decoupling_errors(replace(d, compensation=False))[0] > 1e-3


def test_rigid_nonlinear_step_follows_its_own_law_and_moves_no_other_joint():
    """Independent twin with gravity: the nonlinear FF model integrated in time after a step of
    one joint's reference; the joint follows 1 - e^{-wt} sum_{k<4} (wt)^k/k!, the other stays
    at rest (rigid and flexible joints alike)."""
    t = np.linspace(0, 0.4, 41)
    for rig in _MIXED:
        robot = _mixed_two_link(rig)
        d = nlink.design_mfc_robot(robot, [(20, 10, 200), (25, 10, 200)], _POSE2)
        f = nlink.robot_ff_model_function(d)
        G = np.array(chain_functions(robot)["G"](list(_POSE2))).ravel()
        x0 = np.zeros(8)
        for i, (r, q) in enumerate(zip(rig, _POSE2, strict=True)):
            x0[4 * i] = G[i] / 100.0 if r else 100.0 * (q + G[i] / 500.0)
            x0[4 * i + 2] = q
        # at rest: rounding of terms up to ~1e4 (K_c theta_s / (N J_m))
        np.testing.assert_allclose(np.array(f(x0, list(_POSE2))[0]).ravel(), 0, atol=1e-8)
        for j in (0, 1):
            ref = np.array(_POSE2)
            ref[j] += 0.05
            sol = solve_ivp(
                lambda _t, x, ref=ref, f=f: np.array(f(x, ref)[0]).ravel(),
                (0, 0.4),
                x0,
                method="DOP853",
                rtol=1e-11,
                atol=1e-12,
                dense_output=True,
            )
            y = sol.sol(t)[[2, 6]]
            wt = 2 * math.pi * d.joints[j].f_gFF * t
            law = 0.05 * (1 - np.exp(-wt) * (1 + wt + wt**2 / 2 + wt**3 / 6))
            # integrator tolerance 1e-11 relative on states up to ~1e2: ~1e-9 rad
            np.testing.assert_allclose(y[j] - _POSE2[j], law, rtol=0, atol=1e-8)
            np.testing.assert_allclose(y[1 - j] - _POSE2[1 - j], 0, rtol=0, atol=1e-8)


def test_rigid_observer_poles_and_its_disturbance_estimate(rigid_design):
    """The 3-state observer's poles, and its estimate of a constant load torque on the rigid
    body (an exact sampled double integrator as the twin): T_d-hat = J_tot u_d-hat -> T_d."""
    e_c, e_d = nlink.observer_pole_errors(rigid_design)
    assert e_c <= 1e-8 and e_d <= 1e-6
    d = rigid_design
    j = 4  # wrist_2: rigid
    ld = d.joints[j]
    c = nlink.robot_controller(d)
    h, T, T_d = 125e-6, 0.01, -0.02  # N m motor torque, N m load torque
    acc = T / ld.J_T + ld.N * T_d / ld.J_tot  # theta_m'' of J_tot q'' = N T + T_d
    sizes = [3 if isinstance(x, nlink.RigidJointDesign) else 5 for x in d.joints]
    off = int(np.sum(sizes[:j]))
    xo = np.zeros(sum(sizes))
    th, w = 0.0, 0.0
    Tn = np.zeros(d.n)
    Tn[j] = T
    for _ in range(400):  # 50 ms: 10 time constants of the 200 Hz triple pole
        thv = np.zeros(d.n)
        thv[j] = th
        xo = np.array(c.observers(xo, Tn, thv)).ravel()
        th, w = th + h * w + h**2 / 2 * acc, w + h * acc
    # the estimate's error decays like (1 + eta t)^2 e^{-eta t} ~ 1e-53 after 50 ms: rounding
    np.testing.assert_allclose(ld.J_tot * xo[off + 2], T_d, rtol=1e-9, atol=0)
    np.testing.assert_allclose(xo[off + 1], w, rtol=1e-9, atol=0)


@pytest.mark.parametrize("delay", [0, 1])
def test_rigid_controller_runs_bumpless_at_rest(rigid_design, delay):
    """At rest at the measured angles the torque is the holding torque G/N (a rigid joint's
    from its T state), the state does not move, and each observer sees gravity as T_d."""
    d = rigid_design
    c = nlink.robot_controller(d, delay=delay)
    G = np.array(chain_functions(d.robot)["G"](list(d.pose))).ravel()
    th = [
        ld.N * q if isinstance(ld, nlink.RigidJointDesign) else ld.N * (q + g / ld.K_c)
        for ld, q, g in zip(d.joints, d.pose, G, strict=True)
    ]
    s0 = np.array(c.init(th)).ravel()
    r0 = list(s0[[4 * i + 2 for i in range(d.n)]])  # the FF load angles at rest
    s1, T, diag = (np.array(v).ravel() for v in c.step(s0, r0, th))
    # fixed point to rounding; the torques are sums of terms up to ~1e2 N m
    np.testing.assert_allclose(T, G / np.array([ld.N for ld in d.joints]), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(s1, s0, rtol=1e-9, atol=1e-9)
    # 3 x (3 + 3 + 5 + 5 + ...) observer states: 4 n + 3 (5 n_F + 3 n_R)
    assert c.n_cont == 24 + 3 * (3 * 5 + 3 * 3)
    assert c.n_state == c.n_cont + 6 * (1 + 2 * delay)
    td = diag[[c.diag_names.index(f"T_d_hat_{n}") for n in d.names]]
    np.testing.assert_allclose(td, -G, rtol=0, atol=1e-9)


def test_rigid_plant_follows_the_ff_model():
    """Nominal 2-link closed loop, ideal encoders: the plant follows the FF model (the FB sees
    nothing to correct) and the compensation removes the coupling (ratio < 0.1 both axes)."""
    from servoforge.design.mfc import nlink_sim as ns

    robot = _mixed_two_link((False, True))
    d = nlink.design_mfc_robot(robot, [(20, 8, 200), (20, 8, 200)], _POSE2)
    opts = ns.RobotSimOptions(duration=0.3, quantize=False)
    res = ns.run_robot_case(d, "ptp", (0.6, 0.9), t_move=0.2, opts=opts)
    run = res.runs["compensated"][0]
    names = run.diag_names
    for i, n in enumerate(d.names):
        ff = run.diag[:, names.index(f"theta_aFF_{n}")]
        follow = np.max(np.abs(run.theta_a[:, i] - ff))
        moved = np.max(np.abs(ff - ff[0]))
        # measured 8e-7 (flexible a) and 8e-8 (rigid b) of the move; a rigid FB on the
        # observer's lagging rate estimate instead of the FF copy's: 2.7e-5 (rigid b)
        assert follow < 3e-6 * moved, (n, follow, moved)
    v = ns.coupling_verdicts(res, robot, quantized=False)
    for n in d.names:
        assert v[n]["ratio"] < 0.1, (n, v[n])


def test_design_command_with_a_rigid_robot_file(capsys):
    robot = str(ROBOTS / "ur5-rigid-wrist.toml")
    assert main(["design", "--robot", robot, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    d = nlink_checks.rigid_scenario_design()
    for name, ld in zip(d.names, d.joints, strict=True):
        j = out["joints"][name]
        if isinstance(ld, nlink.RigidJointDesign):
            assert j["rigid"] is True and j["J_tot"] == ld.J_tot and "K_c" not in j
            assert len(out["observer_discrete_L_d"][name]) == 3
        else:
            assert "rigid" not in j and len(out["observer_discrete_L_d"][name]) == 5
    assert main(["design", "--robot", robot]) == 0
    assert "rigid joints (wrist_1_joint, wrist_2_joint, wrist_3_joint)" in capsys.readouterr().out
