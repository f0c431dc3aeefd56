"""The n-axis controller library (codegen/nlink_library.py, the n-axis generalization of
codegen/library.py): strict builds, closed loop through the C API against the Python twin,
the count API's wrap and jump checks per axis, the per-axis saturation mask, the refusal of a
zeroed struct, and the thesis robot file's n = 2 library against the 2-link library."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from servoforge.codegen.library import STRICT_API_FLAGS, compile_library, find_compiler
from servoforge.codegen.nlink_library import library_sil, robot_library
from servoforge.codegen.sil import (
    FAULT_ENC_JUMP,
    FAULT_NOT_INITIALIZED,
    FL_CMD_JUMP,
    ST_SAFE,
    ST_SAT_L,
    ST_SAT_U,
    CInstance,
    CLibrary,
    Point,
    ReferenceController,
)
from servoforge.design.mfc import nlink, nlink_sim
from servoforge.models.params import VerifyParams
from servoforge.models.robot import load_robot

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
SLU = ROBOTS / "slu-3axis-dh.toml"


@pytest.fixture(scope="module")
def lib3(tmp_path_factory):
    """The slu-3axis library in both precisions, host shared objects (strict gcc)."""
    tmp = tmp_path_factory.mktemp("nlib3")
    robot = load_robot(SLU)
    libs, sos, ctrl = {}, {}, None
    for p in ("double", "single"):
        libs[p], ctrl = robot_library(robot, tmp / p, precision=p, ctrl=ctrl)
        sos[p] = compile_library(libs[p], tmp / p / "libsf_ctrl.so")
    return robot, ctrl, libs, sos


def test_n3_header_and_strict_builds(lib3, tmp_path):
    """SF_N_AXES = 3, one macro per axis from the drives; gcc and clang strict, both precisions."""
    robot, _, libs, _ = lib3
    h = (libs["double"].directory / "sf_params.h").read_text(encoding="utf-8")
    assert "#define SF_N_AXES 3" in h and "#define SF_REF_ORG_COUNTS 1" in h
    for k, js in enumerate(robot.joints):
        assert f"#define SF_TORQUE_MAX_{k} {js.drive.T_max:.17e}" in h
    assert "SF_TORQUE_MAX_L " not in h and "SF_TORQUE_MAX_U " not in h  # L/U: two axes only
    assert "-Werror" in STRICT_API_FLAGS
    for cc in ("gcc", "clang"):
        if not find_compiler(cc):
            continue
        for p, lib in libs.items():  # CompileError on any warning
            compile_library(lib, tmp_path / f"{cc}-{p}", compiler=cc, kind="objects")


def test_n3_closed_loop_through_the_api_matches_the_twin(lib3):
    """Double C bit-identical to the Python twin; single within the 2-link gate's limits."""
    robot, ctrl, libs, sos = lib3
    d = ctrl.design
    _, th = nlink_sim.ptp_command(d.pose, [0.5, -1.2, 1.7], t_move=0.1, duration=0.12)
    res = library_sil(libs, sos, robot, th)
    assert res.bit_identical
    assert res.T_c.shape == (len(th), 3) and np.all(res.loops["double"].faults == 0)
    # the move does move every axis (a SIL that holds still cannot fail)
    assert np.all(np.ptp(res.theta_a_c, axis=0) > 0.05)
    vp = VerifyParams()
    assert res.single_tick_abs <= vp.single_tick_torque_max
    assert res.single_angle_diff <= vp.single_double_angle_max
    assert res.single_tick_abs > 0  # float arithmetic does differ (the check is not empty)


def _run(inst, enc, pts, cmd0):
    inst.init(enc[0], cmd0)
    return [inst.step(e, pts.get(m)) for m, e in enumerate(enc)]


def test_counts_wrap_per_axis_bit_identical_to_the_twin(lib3):
    """Each axis in turn ramps through the int32 wrap (encoder and command): the C layer and
    its twin agree bit for bit, and the wrapping axis's velocity is the ramp's slope."""
    _, _, libs, sos = lib3
    lib = libs["double"]
    cl = CLibrary(sos["double"], lib)
    ns = lib.config.interp.n
    rpc = lib.config.cmd_resolution
    top = 2**31 - 1
    for k in range(3):
        base = np.array([1000, -2000, 3000])
        base[k] = top - 4000
        enc = np.tile(base, (20 * ns, 1))
        enc[:, k] = top - 4000 + 25 * np.arange(20 * ns)  # wraps at tick 160 of 320
        pts = {}
        for j in range(1, 20):
            c = base.copy()
            c[k] = top - 4000 + 400 * j  # 400 counts per point: wraps at point 10
            c[k] = ((c[k] + 2**31) % 2**32) - 2**31
            pts[j * ns] = Point(tuple(int(v) for v in c), None)
        enc = ((enc + 2**31) % 2**32) - 2**31
        assert np.any(enc[:, k] < 0) and np.any(enc[:, k] > 0)  # the counter did wrap
        out_c = _run(cl.new(), enc, pts, tuple(int(v) for v in base))
        out_p = _run(ReferenceController(lib), enc, pts, tuple(int(v) for v in base))
        for a, b in zip(out_c, out_p, strict=True):
            assert np.array_equal(a.torque, b.torque) and a.faults == 0 == b.faults
        v = np.array([o.vel_ref for o in out_c])
        # on the ramp the segment polynomial's velocity is the constant slope; 1e-9: the
        # degree-11 Horner sum in double on relative positions of a few thousand counts
        np.testing.assert_allclose(v[8 * ns : 18 * ns, k], 400 * rpc[k] / 2e-3, rtol=1e-9)
        others = [i for i in range(3) if i != k]
        assert np.all(v[:, others] == 0)


def test_jump_checks_per_axis(lib3):
    """A point one count beyond SF_MAX_CMD_STEP_k on axis k alone is refused, one at the limit
    accepted; an encoder step beyond SF_MAX_ENC_STEP_k on axis k alone faults (zero torque),
    one at the limit does not."""
    _, _, libs, sos = lib3
    lib = libs["double"]
    cl = CLibrary(sos["double"], lib)
    mc, me = lib.config.max_cmd_counts, lib.config.max_enc_counts
    enc0, cmd0 = (100, 200, 300), (100, 200, 300)
    for k in range(3):
        for extra, refused in ((0, False), (1, True)):
            c = cl.new()
            c.init(enc0, cmd0)
            p = list(cmd0)
            p[k] += mc[k] + extra
            o = c.step(enc0, Point(tuple(p), None))
            assert bool(o.flags & FL_CMD_JUMP) is refused
        for extra, fault in ((0, False), (1, True)):
            c = cl.new()
            c.init(enc0, cmd0)
            e = list(enc0)
            e[k] -= me[k] + extra
            o = c.step(e)
            assert bool(o.faults & FAULT_ENC_JUMP) is fault
            if fault:
                assert o.status & ST_SAFE and np.all(o.torque == 0)


def test_zeroed_struct_is_not_initialized(lib3):
    _, _, libs, sos = lib3
    c = CInstance(CLibrary(sos["single"], libs["single"]))  # zeroed memory, no init
    o = c.step([1, 2, 3], Point((1, 2, 3), None))
    assert o.faults == FAULT_NOT_INITIALIZED and o.status == ST_SAFE
    assert np.all(o.torque == 0) and o.sat == 0


def test_saturation_mask_per_axis(lib3, tmp_path):
    """Torque limits just above the holding torques at rest: an encoder offset on axis k alone
    (one tick, below the jump limit) pushes that axis's torque past its limit: bit k of sat
    (SF_ST_SAT_L/U only for axes 0/1), the torque clamped, as the twin does; the other axes
    keep their rest torque below their limits."""
    import dataclasses

    from servoforge.codegen.library import ControllerFunctions, generate_library

    _, ctrl, libs, sos = lib3
    lib = libs["double"]
    me = lib.config.max_enc_counts
    c = CLibrary(sos["double"], lib).new()
    c.init([0, 0, 0], [0, 0, 0])
    rest = c.step([0, 0, 0]).torque
    # measured: a +0.99 max_enc_step offset raises |T_k| by 0.26-0.37 N m in one tick (the
    # feedback through the observer), so 0.05 N m above |rest| is crossed on axis k only
    lim = tuple(float(abs(v)) + 0.05 for v in rest)
    cfg = dataclasses.replace(lib.config, torque_limit=lim)
    lib_s = generate_library(ControllerFunctions.from_discrete(ctrl), cfg, tmp_path / "sat")
    cl = CLibrary(compile_library(lib_s, tmp_path / "sat.so"), lib_s)
    for k in range(3):
        e = [0, 0, 0]
        e[k] = int(0.99 * me[k])
        outs = []
        for inst in (cl.new(), ReferenceController(lib_s)):
            inst.init([0, 0, 0], [0, 0, 0])
            assert inst.step([0, 0, 0]).sat == 0  # at rest: below every limit
            outs.append(inst.step(e))
        oc, op = outs
        assert oc.faults == 0 and oc.sat == op.sat == 1 << k and oc.status == op.status
        assert bool(oc.status & ST_SAT_L) is (k == 0) and bool(oc.status & ST_SAT_U) is (k == 1)
        assert abs(oc.torque[k]) == lim[k] and np.array_equal(oc.torque, op.torque)
        others = [i for i in range(3) if i != k]
        assert np.all(np.abs(oc.torque[others]) < np.array(lim)[others])


def test_thesis_robot_file_library_gives_the_2link_library_torques(tmp_path):
    """n = 2: the library of the thesis robot file (the n-axis MFC at the preset's frequencies
    and pose) against the 2-link library of the preset, double, on the nominal move.

    Compared: (1) tick by tick, the n-axis library's tick kernel on the 2-link twin's recorded
    tick inputs (the same state layout) against the 2-link torque; (2) each library in its own
    closed loop on the 2-link plant: the interpolated references bit-identical, the load
    angles within 1e-6 rad. Not compared: the two loops' torques tick by tick: the
    controller's own dynamics (observers and feedback with the plant's answer held, as in a
    replay) amplify a 1e-12 difference 1.8 times per tick, to 8e-3 N m in 36 ticks, and the
    loops then part on single encoder counts (0.16 N m, as the single and double loops do).
    """
    from servoforge.codegen.sil import closed_loop, plant_tick_function
    from servoforge.codegen.verify import SilCase, _loop_setup, library_for, weld_points
    from servoforge.design import mfc
    from servoforge.models.paramset import load_preset

    ps = load_preset("thesis-2link")
    lib2 = library_for(ps, tmp_path / "two")
    g = ps.gains
    robot = load_robot(ROBOTS / "thesis-2link.toml")
    freqs = [(g.f_gLFF, g.f_gLFB, g.f_gLOB), (g.f_gUFF, g.f_gUFB, g.f_gUOB)]
    dn = nlink.design_mfc_robot(robot, freqs, mfc.DEFAULT_POSE)
    ctrl = nlink.robot_controller(dn, 125e-6, delay=1)
    libn, _ = robot_library(robot, tmp_path / "n", ctrl=ctrl)
    for a in ("torque_limit", "rad_per_count_motor", "gear", "max_enc_counts", "max_cmd_counts"):
        np.testing.assert_array_equal(getattr(lib2.config, a), getattr(libn.config, a))
    x0, pts, kw = _loop_setup(lib2, ps, weld_points(ps, 0.3), SilCase("nominal", preset=ps.name))
    plant = plant_tick_function(ps, 125e-6)
    twin2 = ReferenceController(lib2, record=True)
    run2 = closed_loop(twin2, plant, x0, pts, **kw)
    Tmax = np.max(np.abs(run2.torque))
    assert Tmax > 0.1 and np.all(run2.faults == 0)  # the move loads the drives
    gear = np.array(lib2.config.gear)
    tick_n = libn.kernels.tick
    worst = 0.0
    for m, args in enumerate(twin2.trace):
        ref_org = args[2] - args[5] / gear  # the n-axis tick's 7th input, in double
        Tn = np.array(tick_n(*args, ref_org)[1]).ravel()
        worst = max(worst, float(np.max(np.abs(Tn - run2.torque[m]))))
    # the steps agree to 1e-12 relative (check row robot.thesis-*: the chain's M, C, G
    # rounding; ref_org to ~1e-16 rad); measured 4e-14 of the largest torque
    assert worst <= 1e-12 * Tmax
    cn = CLibrary(compile_library(libn, tmp_path / "n.so"), libn)
    runn = closed_loop(cn.new(), plant, x0, pts, **kw)
    assert np.all(runn.faults == 0)
    np.testing.assert_array_equal(runn.theta_aref, run2.theta_aref)  # the same interpolator
    # measured 1.7e-7 rad over the full move; 1e-6 rad: about 2 encoder quanta at the link
    # (2 pi / 2^17 / N), where two loops parting on single counts stay
    np.testing.assert_allclose(runn.x[:, [2, 6]], run2.x[:, [2, 6]], rtol=0, atol=1e-6)


@pytest.mark.skipif(
    not (shutil.which("arm-none-eabi-gcc") and shutil.which("make")), reason="no ARM toolchain"
)
def test_n3_firmware_kit_builds_and_runs_in_the_loop(lib3, tmp_path):
    """The Cortex-M4 kit of the n = 3 single library: make, make firmware, CMake; and the PIL
    build under qemu-system-arm in closed loop with the n-axis plant, against the host single
    build (the same arithmetic but newlib's sinf/cosf/expf)."""
    from servoforge.codegen import firmware
    from servoforge.codegen.nlink_library import library_pil
    from servoforge.codegen.pil import pil_unavailable

    robot, ctrl, libs, _ = lib3
    kit = firmware.build_kit(libs["single"], tmp_path / "kit")
    assert kit["fw_elf"]["text"] > 0 and kit["isr_stack"]["total"] <= firmware.MIN_STACK
    if pil_unavailable():
        pytest.skip(pil_unavailable())
    _, th = nlink_sim.ptp_command(ctrl.design.pose, [0.5, -1.2, 1.7], t_move=0.1, duration=0.12)
    res = library_pil(libs["single"], robot, th[:320], tmp_path / "pil")
    assert res.ticks == 320 and res.faults == 0 and res.exit_code == 0
    # measured 2e-8 rad (the two loops see the same encoder counts almost every tick); the
    # 2-link PIL's limit is 1e-5 rad (pil.LOAD_ANGLE_LIMIT), 1e-6 is 10 times tighter
    assert res.load_angle_diff <= 1e-6
    moved = res.loops["pil"].x[-1, 2] - res.loops["pil"].x[0, 2]
    assert abs(moved) > 1e-3  # the arm moved under the firmware's torques


def test_n3_fuzz_harness_finds_nothing(lib3, tmp_path):
    """The ASan/UBSan fuzz harness (codegen/fuzz.py, SF_N_AXES loops) on the n = 3 library:
    10^5 seeded steps per precision, every API promise held, every kind of abuse exercised."""
    from servoforge.codegen import fuzz

    _, _, libs, _ = lib3
    for p, lib in libs.items():
        exe = fuzz.build_random_driver(lib, tmp_path / p)
        res = fuzz.run_random(exe, 100_000, seed=19)
        assert res.clean, res.output[-2000:]
        c = res.counters
        # the run did reach each operation (a harness that never faults cannot find anything)
        assert min(c["nonfinite"], c["encjump"], c["uninit"], c["injections"], c["jumps"]) > 0
        assert c["steps"] >= 100_000
