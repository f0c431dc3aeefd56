"""``servoforge codegen --robot``'s verification gate (codegen/nlink_verify.py).

The robustness route (the Jacobian of the n-axis tick map) against the 2-link one on the
thesis robot file, against the nonlinear loop's own growth for an unstable design, the scaled
plant against the scaled robot's own plant; the shipped 3-axis file passes (exit 0,
VERIFIED); an absurd FB/observer design fails ``stable`` (exit 3, NOT-VERIFIED marks), with
``--accept-unverified`` and ``--no-verify`` marked as for the 2-link package.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.cli import main
from servoforge.codegen import nlink_verify as nv
from servoforge.codegen.nlink_kernel import _plant_tick
from servoforge.design.mfc import nlink
from servoforge.design.mfc.nlink import state_slices
from servoforge.models.chain import chain_equilibrium, plant_layout
from servoforge.models.errors import ParameterError
from servoforge.models.params import VerifyParams
from servoforge.models.robot import load_robot

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
SLU = ROBOTS / "slu-3axis-dh.toml"
THESIS = ROBOTS / "thesis-2link.toml"
UR5_RIGID = ROBOTS / "ur5-rigid-wrist.toml"

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def _controller(robot, freqs=None):
    freqs = robot.design.frequencies if freqs is None else freqs
    d = nlink.design_mfc_robot(robot, freqs, robot.design.pose)
    return d, nlink.robot_controller(d, 125e-6, delay=1)


@pytest.mark.parametrize("path", [SLU, UR5_RIGID], ids=["slu-3axis", "ur5-rigid-wrist"])
def test_scaled_plant_tick_is_the_scaled_robots_plant(path):
    """The robustness set's plant, built once from the nominal M, Cdq, G, against the SIL's
    plant tick of the scaled robot (its chain rebuilt from the scaled bodies); on the rigid
    UR5 wrist too, whose rotors (N^2 J_m = 0.41 kg m^2, far above the wrist links') the
    scaled robot keeps: e_J on them would move the wrist's accelerations by ~20 %."""
    r = load_robot(path)
    n, lay = r.n, plant_layout(r)
    rng = np.random.default_rng(19)
    x = np.zeros(lay.nx)
    x[list(lay.load)] = r.design.pose
    dev = rng.uniform(-1e-3, 1e-3, n)  # spring deflections of the flexible joints
    w_m, w_a = rng.uniform(-50, 50, n), rng.uniform(-0.5, 0.5, n)
    for i, (im, ia) in enumerate(zip(lay.motor, lay.load, strict=True)):
        x[ia + 1] = w_a[i]
        if im is not None:
            x[im], x[im + 1] = r.joints[i].N * (x[ia] + dev[i]), w_m[i]
    T = rng.uniform(-5, 5, n)
    pt = nv.scaled_plant_tick(r, 125e-6)
    # the nominal point: the same operations but for multiplications by an exact 1
    assert_allclose(
        np.array(pt(x, T, 0.0, 0.0)).ravel(),
        np.array(_plant_tick(r, 125e-6)(x, T)).ravel(),
        rtol=1e-15,
        atol=0,
    )
    for e_K, e_J in ((0.2, -0.2), (-0.15, 0.1)):
        ref = np.array(_plant_tick(nv.scaled_robot(r, e_K, e_J), 125e-6)(x, T)).ravel()
        got = np.array(pt(x, T, e_K, e_J)).ravel()
        # two constructions of the same ODE: rounding only (one tick changes the velocities
        # by up to ~1e-2 of their size, the angles much less); measured 2e-15 relative
        assert_allclose(got, ref, rtol=1e-12, atol=1e-14)
        assert not np.allclose(got, np.array(pt(x, T, 0.0, 0.0)).ravel(), rtol=1e-9)


def test_robustness_agrees_with_the_2link_route_on_the_thesis_robot_file():
    """Thesis robot file vs :func:`.verify.robustness` on the thesis preset (the same arm).

    The 2-link route linearizes the plant analytically at rest at the design pose, ZOH by
    expm, and the 2-link controller; this one differentiates the SIL's RK4 tick (4 substeps)
    composed with the n-axis controller. About the same point (``about="pose"``) they agree
    to the RK4's truncation, O((w Ts/4)^4) per tick (measured 7e-11 over the grid); about the
    equilibrium the loop settles to (the gate's), they differ where the loop rests off the pose
    (the FB supplies the holding-torque error of the scaled plant: up to 16 mrad; measured
    7e-6), and agree at the design point, where the loop rests at the pose.
    """
    from servoforge.codegen.verify import robustness
    from servoforge.design.mfc import design_mfc, discrete_controller
    from servoforge.design.mfc.analysis import robustness_grid
    from servoforge.models.paramset import load_preset

    vp = VerifyParams()
    d, c = _controller(load_robot(THESIS))
    ps = load_preset("thesis-2link")
    two = robustness(ps, vp)
    c2 = discrete_controller(design_mfc(ps), 125e-6, delay=1)
    grid2 = robustness_grid(ps, c2, np.array(two["e_K"]), np.array(two["e_J"])).rho
    pose = nv.robot_robustness(d, c, vp, about="pose")
    assert_allclose(np.array(pose["rho"]), grid2, rtol=0, atol=1e-9)
    assert pose["at"] == two["at"] and pose["max"] == pytest.approx(two["max"], abs=1e-9)
    settled = nv.robot_robustness(d, c, vp)
    assert settled["notes"] == [] and settled["linearization"] == "settled"
    assert settled["design"] == pytest.approx(two["design"], abs=1e-9)
    assert 1e-3 < settled["pose_offset_max"] < 0.05  # the loop does rest off the pose
    assert_allclose(np.array(settled["rho"]), grid2, rtol=0, atol=2e-5)
    assert settled["at"] == two["at"] and settled["max"] < 1.0


def test_robustness_fails_an_unstable_design_as_the_nonlinear_loop_grows():
    """f_gFB 60 Hz with observers at 40 Hz on the thesis arm: rho > 1, and a perturbation of
    the nonlinear (unquantized) loop from its rest grows by rho per tick."""
    r = load_robot(THESIS)
    d, c = _controller(r, [(8.0, 60.0, 40.0), (19.0, 60.0, 40.0)])
    rob = nv.robot_robustness(d, c, VerifyParams(robust_grid=3))
    rho = rob["design"]
    assert rho > 1.0 and rob["max"] > 1.0
    # the loop's tick map, plant and controller as the SIL runs them (without the encoders)
    n, n_cont = 2, state_slices(2)["corr"].stop
    x0 = np.asarray(chain_equilibrium(r, d.pose)[0], float).ravel()
    org = x0[[0, 4]]
    r_rel = ca.DM(list(np.asarray(d.pose) - org / np.array([js.N for js in r.joints])))
    z0 = np.r_[x0, np.asarray(c.init_rel(org), float).ravel()]
    z = ca.SX.sym("z", z0.size)
    s1 = c.step_rel(z[8:], r_rel, ca.vertcat(z[0], z[4]) - ca.DM(org), ca.DM(org))[0]
    T_on = z[8 + n_cont : 8 + n_cont + n]
    F = ca.Function("F", [z], [ca.vertcat(_plant_tick(r, 125e-6)(z[:8], T_on), s1)])
    assert np.max(np.abs(np.array(F(z0)).ravel() - z0)) < 1e-9  # z0 is the loop's rest
    z1 = z0.copy()
    z1[2] += 1e-7  # rad on the lower link's load angle
    K = 60000
    dev = np.abs(np.array(F.mapaccum(K)(z1))[2] - z0[2])
    a, b = dev[K // 2 - 2000 : K // 2].max(), dev[K - 2000 :].max()  # envelopes 3.75 s apart
    rate = (b / a) ** (1.0 / (K // 2))
    # the envelope's peaks sample the mode's oscillation to ~1 %: 1e-2 / 30000 in the rate
    assert rate == pytest.approx(rho, abs=1e-6)
    assert b > 2 * a  # it does grow


def test_robustness_refuses_a_rest_beyond_the_torque_limit(tmp_path):
    """A drive whose T_max cannot hold the arm at the pose: no spectral radius (NaN), said."""
    from dataclasses import replace

    r = load_robot(THESIS)
    js = r.joints[0]
    weak = replace(r, joints=(replace(js, drive=replace(js.drive, T_max=0.01)), r.joints[1]))
    d, c = _controller(weak)
    rob = nv.robot_robustness(d, c, VerifyParams(robust_grid=3))
    assert np.isnan(rob["design"]) and np.isnan(rob["max"])
    assert "holding needs" in rob["notes"][0] and "joint_L > T_max" in rob["notes"][0]
    crit = nv.robot_gate(weak, _FakeSil(), rob).criteria
    assert not crit[0].passed and not crit[1].passed and "holding needs" in crit[1].note


class _FakeSil:
    """A SIL result that passes everything (the gate's robustness part alone is tested)."""

    T_c = np.zeros((10, 2))
    saturated_ticks = 0
    track_err_final = (0.0, 0.0)
    single_angle_diff = single_tick_abs = single_loop_abs = double_rel = 0.0
    ticks_differ = 0
    torque_noise_rest = (0.0, 0.0)
    noise_window = 0.2


def test_verify_table_of_a_robot_file_is_validated(tmp_path):
    text = SLU.read_text(encoding="utf-8")
    p = tmp_path / "r.toml"
    p.write_text(text + "\n[verify]\nrobust_grid = 3\ntrack_err_max = 2e-4\n", encoding="utf-8")
    vp = nv.robot_verify_params(load_robot(p))
    assert (vp.robust_grid, vp.track_err_max, vp.robust_Kc) == (3, 2e-4, 0.2)
    assert nv.robot_verify_params(load_robot(SLU)) == VerifyParams()
    for bad, what in (("robust_Kc = 2.0", "out of range"), ("robust_grid = 4.5", "whole"),
                      ("tracking = 1e-4", "unknown key 'tracking'")):  # fmt: skip
        p.write_text(text + f"\n[verify]\n{bad}\n", encoding="utf-8")
        with pytest.raises(ParameterError, match=what) as ei:
            load_robot(p)
        assert ei.value.line == len(text.splitlines()) + 3  # the key's line


def _thesis_copy(tmp_path, freqs: str) -> Path:
    """The thesis robot file with other [design] frequencies, a 0.2 s move, a 3 x 3 set."""
    text = THESIS.read_text(encoding="utf-8")
    text = text.replace("f_gFB = [6.0, 7.0]            # Hz\nf_gOB = 100.0", freqs)
    assert freqs in text
    text = text.replace("t_move = 0.4                  # s\nduration = 1.0", "t_move = 0.1\n"
                        "duration = 0.2")  # fmt: skip
    assert "duration = 0.2" in text
    shutil.copy(ROBOTS / "thesis-2link.urdf", tmp_path / "thesis-2link.urdf")
    p = tmp_path / "thesis.toml"
    p.write_text(text + "\n[verify]\nrobust_grid = 3\n", encoding="utf-8")
    return p


def _marks(out: Path):
    m = json.loads((out / "verification.json").read_text(encoding="utf-8"))
    readme = (out / "README.md").read_text(encoding="utf-8").splitlines()[0]
    files = [f"{p}/sf_{f}" for p in ("double", "single") for f in ("ctrl.c", "ctrl.h", "params.h")]
    # the verdict line of each API-layer file's header comment
    heads = [next(ln for ln in (out / f).read_text(encoding="utf-8").splitlines()
                  if ln.startswith(" * Verification:")) for f in files]  # fmt: skip
    return m, readme, heads, (out / "verification.md").read_text(encoding="utf-8")


@needs_gcc
def test_shipped_3axis_robot_file_passes_the_gate(tmp_path, capsys):
    out = tmp_path / "pkg"
    assert main(["codegen", "--robot", str(SLU), "--out", str(out), "--quiet"]) == 0
    m, readme, heads, vmd = _marks(out)
    assert m["verified"] is True and m["skipped"] is False and m["mark"] == "VERIFIED"
    names = [c["name"] for c in m["criteria"]]
    assert names == ["stable", "robust", "no-saturation", "tracking", "single-vs-double",
                     "single-tick", "c-vs-python", "loop-vs-loop", "noise-S", "noise-L",
                     "noise-U"]  # fmt: skip
    assert all(c["passed"] for c in m["criteria"] if c["gated"])
    assert readme.startswith("> **VERIFIED") and all("Verification: VERIFIED" in h for h in heads)
    for c in m["criteria"]:
        assert f"| {c['name']}: " in vmd
    rob = m["robustness"]
    assert len(rob["rho"]) == 9 and rob["max"] == max(max(r) for r in rob["rho"])
    assert rob["max"] < 1.0 and rob["notes"] == []
    assert "VERIFIED: all 7 acceptance criteria passed" in capsys.readouterr().out


@needs_gcc
def test_absurd_design_fails_stable_exits_3_and_is_marked(tmp_path, capsys):
    p = _thesis_copy(tmp_path, "f_gFB = 60.0\nf_gOB = 40.0")
    out = tmp_path / "pkg"
    assert main(["codegen", "--robot", str(p), "--out", str(out), "--quiet"]) == 3
    cap = capsys.readouterr()
    assert "FAIL stable" in cap.err and "exit 3" in cap.err
    m, readme, heads, vmd = _marks(out)
    failed = {c["name"] for c in m["criteria"] if c["gated"] and not c["passed"]}
    assert {"stable", "robust"} <= failed
    assert m["verified"] is False and m["skipped"] is False and not m["accepted_unverified"]
    assert readme.startswith("> **NOT-VERIFIED:") and "stable" in readme
    assert all("Verification: NOT-VERIFIED:" in h for h in heads)
    assert "| stable: " in vmd and "| FAIL |" in vmd

    out2 = tmp_path / "pkg2"
    args = ["codegen", "--robot", str(p), "--out", str(out2), "--quiet", "--accept-unverified"]
    assert main(args) == 0
    m, readme, heads, _ = _marks(out2)
    assert m["verified"] is False and m["accepted_unverified"] is True
    assert readme.startswith("> **NOT-VERIFIED:") and "Accepted with --accept-unverified" in readme
    assert all("Accepted with --accept-unverified" in h for h in heads)

    out3 = tmp_path / "pkg3"
    assert main(["codegen", "--robot", str(p), "--out", str(out3), "--quiet", "--no-verify"]) == 0
    m, readme, heads, _ = _marks(out3)
    assert m["verified"] is False and m["skipped"] is True and m["criteria"] == []
    assert readme.startswith("> **NOT-VERIFIED (skipped)")
    assert all("Verification: NOT-VERIFIED (skipped)" in h for h in heads)


@needs_gcc
def test_noise_limit_of_a_drive_is_gated(tmp_path):
    """``T_noise_max`` gates its joint's rest noise (the file's own move, 1 s).

    Measured rest noise (std of T_ref over the last 0.2 s): joint_L 0.018, joint_U 0.031 N m;
    a limit of 0.025 N m on both passes L and fails U.
    """
    text = THESIS.read_text(encoding="utf-8")
    for marker in ("max_speed = 628.3             # rad/s\n", "max_speed = 628.3\n"):
        assert text.count(marker) == 1
        text = text.replace(marker, marker + "T_noise_max = 0.025\n")
    shutil.copy(ROBOTS / "thesis-2link.urdf", tmp_path / "thesis-2link.urdf")
    p = tmp_path / "thesis.toml"
    p.write_text(text + "\n[verify]\nrobust_grid = 3\n", encoding="utf-8")
    out = tmp_path / "pkg"
    assert main(["codegen", "--robot", str(p), "--out", str(out), "--quiet"]) == 3
    m = json.loads((out / "verification.json").read_text(encoding="utf-8"))
    crit = {c["name"]: c for c in m["criteria"]}
    assert crit["noise-joint_L"]["gated"] and crit["noise-joint_L"]["passed"]
    assert crit["noise-joint_U"]["gated"] and not crit["noise-joint_U"]["passed"]
    failed = [c["name"] for c in m["criteria"] if c["gated"] and not c["passed"]]
    assert failed == ["noise-joint_U"]
