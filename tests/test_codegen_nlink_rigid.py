"""``servoforge codegen --robot`` for a robot file with a rigid joint (codegen's plant layout).

The shipped 3-axis file with joint U rigid (``rigid = true``, no ``K_c``): its plant has 4
states per flexible joint and 2 for U, whose motor angle is ``N theta_a``. The layout helper
against :func:`~servoforge.models.chain.plant_state_names`; the kernel SIL and the library
SIL (through the C API) with the double build bit-identical to the Python twin and the
rigid motor's encoder counts those of ``N theta_a``; the gate's spectral radius against the
Jacobian of the design simulation's own closed-loop tick (:mod:`.nlink_sim`, an independent
build of plant and controller) on scaled plants; and the whole package (exit 0, VERIFIED).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from servoforge.cli import main
from servoforge.codegen import nlink_kernel as nk
from servoforge.codegen import nlink_verify as nv
from servoforge.codegen.library import compile_library
from servoforge.codegen.nlink_library import library_pil, library_sil, robot_library
from servoforge.design.mfc import nlink, nlink_sim
from servoforge.models.chain import (
    chain_equilibrium,
    chain_plant_function,
    plant_layout,
    plant_state_names,
)
from servoforge.models.params import VerifyParams
from servoforge.models.robot import load_robot

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
SLU = ROBOTS / "slu-3axis-dh.toml"

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


@pytest.fixture(scope="module")
def rigid_file(tmp_path_factory) -> Path:
    """slu-3axis-dh.toml with joint U rigid and a shortened move (0.1 s, then 0.2 s rest)."""
    text = SLU.read_text(encoding="utf-8")
    flex = 'name = "U"\nN = 101\nK_c = 15000\n'
    assert text.count(flex) == 1
    text = text.replace(flex, 'name = "U"\nN = 101\nrigid = true\n')
    text = text[: text.index("\n[move]")] + (
        "\n[move]\ngoal = [0.5, -1.2, 1.7]\nt_move = 0.1\nduration = 0.3\n"
    )
    p = tmp_path_factory.mktemp("rigid") / "slu-rigid.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def rigid(rigid_file):
    """The rigid-U robot, its design and controller (Ts = 125 us, one tick of delay)."""
    r = load_robot(rigid_file)
    assert [js.rigid for js in r.joints] == [False, False, True]
    d = nlink_sim.design_from_file(r)
    return r, d, nlink.robot_controller(d, 125e-6, delay=1)


@pytest.mark.parametrize("which", ["rigid-U", "ur5-rigid-wrist", "slu-3axis"])
def test_plant_layout_is_the_plant_state_names(which, rigid_file):
    r = load_robot({"rigid-U": rigid_file, "slu-3axis": SLU}.get(which, ROBOTS / f"{which}.toml"))
    names = plant_state_names(r)
    lay = plant_layout(r)
    assert lay.nx == len(names) == chain_plant_function(r).numel_in(0)
    for js, im, ia, g in zip(r.joints, lay.motor, lay.load, lay.gear, strict=True):
        assert names[ia : ia + 2] == (f"theta_a_{js.name}", f"dtheta_a_{js.name}")
        assert g == js.N
        if js.rigid:
            assert im is None and f"theta_m_{js.name}" not in names
        else:
            assert names[im : im + 2] == (f"theta_m_{js.name}", f"dtheta_m_{js.name}")
    x = np.arange(1.0, lay.nx + 1.0)  # distinct entries: every index shows
    th_m = [js.N * x[ia] if js.rigid else x[im] for js, im, ia in zip(r.joints, lay.motor,
            lay.load, strict=True)]  # fmt: skip
    assert lay.motor_angles(x) == th_m and lay.load_angles(x) == list(x[list(lay.load)])
    # the design simulation's own reading of the layout (nlink_sim): the same angles
    q, th = nlink_sim._plant_angles(r, x)
    assert list(q) == lay.load_angles(x) and list(th) == th_m
    if which == "slu-3axis":  # all flexible: the 4-per-joint layout the 2-link code assumes
        assert lay.motor == (0, 4, 8) and lay.load == (2, 6, 10)


@needs_gcc
def test_kernel_and_library_sil_of_a_rigid_joint(rigid, tmp_path):
    """Kernel SIL and library SIL on 0.1 s of the move: double C bit-identical to Python
    (torques and the whole plant state), single within the gate's limits, and the rigid
    motor's encoder counts round(N theta_a / resolution); the PIL on 40 ms of it."""
    r, d, c = rigid
    _, th = nlink_sim.ptp_command(d.pose, r.move.goal, t_move=0.1, duration=0.1)
    kd = nk.generate_nlink_kernels(c, tmp_path / "k", precision="double")
    ks = nk.generate_nlink_kernels(c, tmp_path / "k", precision="single")
    res = nk.kernel_sil(c, kd, th, single=ks, noise_window=0.0)
    assert res.bit_identical and res.ticks_differ == 0
    vp = VerifyParams()
    assert res.single_tick_abs <= vp.single_tick_torque_max
    assert res.single_angle_diff <= vp.single_double_angle_max
    # every axis moves, U by 0.2 rad (a SIL that holds still cannot fail)
    assert np.all(np.ptp(res.theta_a_c, axis=0) > 0.05)
    # the design simulation's loop (nlink_sim: its own reading of the plant's motor angles,
    # absolute controller angles) follows the same load angles: the two round differently, so
    # the encoder counts part now and then (the torques by up to 0.08 N m of chatter), but the
    # loads stay within about one load-side count (2 pi / 2^20 / 101 = 5.9e-8 rad; measured
    # 7e-8 rad); U's encoder read from theta_a instead of N theta_a would be off by radians
    t = np.arange(len(th)) * c.Ts
    sim = nlink_sim.simulate_robot(
        r, c, t, th, nlink_sim.RobotSimOptions(duration=t[-1]), plan_from_estimate=False
    )
    assert np.max(np.abs(sim.theta_a - res.theta_a_c)) < 1e-6
    libs, sos = {}, {}
    for p in ("double", "single"):
        libs[p], _ = robot_library(r, tmp_path / p, precision=p, ctrl=c)
        sos[p] = compile_library(libs[p], tmp_path / p / "libsf_ctrl.so")
    lres = library_sil(libs, sos, r, th, noise_window=0.0)
    assert lres.bit_identical and lres.ticks_differ == 0
    assert lres.single_tick_abs <= vp.single_tick_torque_max
    assert lres.single_angle_diff <= vp.single_double_angle_max
    loop = lres.loops["double"]
    assert np.all(loop.faults == 0)
    names = plant_state_names(r)
    rpc = np.array([js.drive.resolution for js in r.joints])
    for k, js in enumerate(r.joints):
        if js.rigid:
            th_m = js.N * loop.x[:-1, names.index(f"theta_a_{js.name}")]
        else:
            th_m = loop.x[:-1, names.index(f"theta_m_{js.name}")]
        assert np.array_equal(loop.enc[:, k], np.round(th_m / rpc[k]).astype(np.int64))
        # the load angles the SIL reports are the plant's theta_a
        assert np.array_equal(lres.theta_a_c[:, k], loop.x[:-1, names.index(f"theta_a_{js.name}")])
    assert np.ptp(loop.enc[:, 2]) > 1e6  # U's encoder does turn (N 0.2 rad: 3.4e6 counts)
    from servoforge.codegen.pil import pil_unavailable

    if pil_unavailable():
        pytest.skip(pil_unavailable())
    # the firmware under qemu-system-arm against the host single build, the same plant:
    # the n = 3 flexible PIL's limit (tests/test_codegen_nlink_library.py)
    pil = library_pil(libs["single"], r, th[:320], tmp_path / "pil")
    assert pil.ticks == 320 and pil.faults == 0 and pil.exit_code == 0
    assert pil.load_angle_diff <= 1e-6
    ia = plant_layout(r).load[2]
    assert abs(pil.loops["pil"].x[-1, ia] - pil.loops["pil"].x[0, ia]) > 1e-3  # U moved


def _twin_rho(r, c, e_K: float, e_J: float) -> float:
    """Spectral radius of nlink_sim's closed-loop tick (unquantized) at its own rest.

    nlink_sim builds the loop from the scaled robot's chain_plant_function and the absolute
    step (controller angles not relative to an encoder origin: another coordinate chart of the
    same loop, the same eigenvalues); its rest by Newton's method on z = F(z).
    """
    d = c.design
    plant = nv.scaled_robot(r, e_K, e_J)
    tick = nlink_sim.robot_closed_loop_tick(
        plant, c, nlink_sim.RobotSimOptions(quantize=False), [0.0] * r.n
    )
    nx = plant_layout(plant).nx
    x0 = np.asarray(chain_equilibrium(plant, d.pose)[0], float).ravel()
    th_m = np.array(plant_layout(plant).motor_angles(x0))
    z = ca.SX.sym("z", nx + c.n_state)
    Fz = tick(z, ca.DM(list(d.pose)))[0]
    FJ = ca.Function("FJ", [z], [Fz, ca.jacobian(Fz, z)])
    zk = np.r_[x0, np.asarray(c.init(th_m), float).ravel()]
    for _ in range(12):
        F, J = (np.array(v) for v in FJ(zk))
        res = np.max(np.abs(F.ravel() - zk)) / (1 + np.max(np.abs(zk)))
        if res < 1e-12:
            break
        zk = zk - np.linalg.solve(J - np.eye(zk.size), F.ravel() - zk)
    assert res < 1e-12
    return float(np.max(np.abs(np.linalg.eigvals(J))))


def test_robustness_of_a_rigid_joint_is_the_simulations_loop(rigid):
    """The gate's tick map (scaled_plant_tick, the rigid motor's N theta_a column, n_cont of
    the 3-state rigid observer) against the design simulation's loop on the scaled robot.

    The two build the same map differently (the plant: one Function with e_K, e_J against the
    scaled robot's own chain; the controller: step_rel with the unsaturated stored torque
    against step with the clamp, inside the limits); rounding only (measured up to 6e-13); the
    slowest modes sit 1e-3 from 1, so an error in one Jacobian entry of the rigid column
    (say N for 1) would move them by far more.
    """
    r, d, c = rigid
    rob = nv.robot_robustness(d, c, VerifyParams(robust_grid=3))
    assert rob["notes"] == [] and rob["e_K"] == [-0.2, 0.0, 0.2]
    rho = np.array(rob["rho"])  # rows e_J, columns e_K
    assert 0.99 < rob["design"] < 1.0
    for jj, kk in ((1, 1), (0, 2), (2, 0)):
        twin = _twin_rho(r, c, rob["e_K"][kk], rob["e_J"][jj])
        assert rho[jj, kk] == pytest.approx(twin, abs=1e-10)


@needs_gcc
def test_codegen_robot_with_a_rigid_joint_is_verified(rigid_file, tmp_path, capsys):
    out = tmp_path / "pkg"
    assert main(["codegen", "--robot", str(rigid_file), "--out", str(out), "--quiet"]) == 0
    rep = json.loads((out / "verification.json").read_text(encoding="utf-8"))
    assert rep["verified"] and rep["n"] == 3 and rep["ticks"] == 2400
    crit = {c["name"]: c for c in rep["criteria"]}
    assert crit["c-vs-python"]["value"] == 0 and rep["sil"]["double_bit_identical"]
    assert all(c["passed"] for c in rep["criteria"] if c["gated"])
    assert "every flexible joint's K_c" in crit["robust"]["what"]
    assert "not the rigid joints' rotors" in (out / "verification.md").read_text("utf-8")
    assert "VERIFIED: all 7 acceptance criteria passed" in capsys.readouterr().out
