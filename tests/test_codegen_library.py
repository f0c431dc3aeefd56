"""The generated controller library on a fixture controller: API logic, safety, precision, builds.

The controller here is a test fixture with the MFC's signature (reference filter + PD + a
``sin`` term + internal saturation), not a design; the real MFC runs in test_codegen_sil.py.
Every C result is compared with the library's Python twin (:class:`ReferenceController`),
which evaluates the Python kernel Functions.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from servoforge.codegen.build import build_shared
from servoforge.codegen.floatclean import (
    SINCOSF_SOURCE,
    double_literals,
    explicit_truth,
    float_clean,
)
from servoforge.codegen.library import (
    CORTEX_M4_FLAGS,
    DEFAULT_MAX_SPEED,
    CompileError,
    ControllerFunctions,
    LibraryConfig,
    compile_library,
    generate_library,
    servoforge_version,
)
from servoforge.codegen.sil import (
    FAULT_ENC_JUMP,
    FAULT_NONFINITE,
    FAULT_NOT_INITIALIZED,
    FL_CMD_JUMP,
    FL_OVERRUN,
    FL_UNDERRUN,
    ST_AT_REST,
    ST_BRAKE,
    ST_RUNNING,
    ST_SAFE,
    ST_SAT_L,
    ST_SAT_U,
    CLibrary,
    Point,
    ReferenceController,
)
from servoforge.design.interp import InterpConfig, build_stream

TS = 125e-6
GEAR = (120.0, 80.0)
N_SUB = 16


def fixture_controller(poison: float | None = None, tmax: float = 2.0) -> ControllerFunctions:
    """Fixture with the MFC signature; ``poison``: NaN torque L when theta_m[0] > poison,
    +Inf torque U when theta_m[1] > poison + 1. Like the MFC it limits its torque at ``tmax``
    itself and reports the unlimited command in ``diag`` (``T_cmdL``, ``T_cmdU``)."""
    th = ca.SX.sym("theta_m", 2)
    s = ca.SX.sym("state", 4)
    ar = ca.SX.sym("theta_aref", 2)
    N = ca.DM(list(GEAR))
    ref = s[2:4] + 0.2 * (N * ar - s[2:4])
    vel = (th - s[0:2]) / TS
    T_cmd = 2e-2 * (ref - th) - 2e-4 * vel + 0.05 * ca.sin(ar)
    T = ca.fmin(ca.fmax(T_cmd, -tmax), tmax)
    if poison is not None:
        T[0] = T[0] + 1e-12 * ca.sqrt(poison - th[0])  # NaN beyond poison
        T[1] = T[1] + ca.if_else(th[1] > poison + 1, ca.inf, 0)
    step = ca.Function(
        "mfc_step",
        [s, ar, th],
        [ca.vertcat(th, ref), T, ca.vertcat(ref, vel, T_cmd)],
        ["state", "theta_aref", "theta_m"],
        ["next_state", "T_ref", "diag"],
    )
    init = ca.Function("mfc_init", [th], [ca.vertcat(th, th)], ["theta_m"], ["state"])
    names = ("ref_L", "ref_U", "vel_L", "vel_U", "T_cmdL", "T_cmdU")
    return ControllerFunctions(init, step, 4, names, "fixture", unsat_diag=("T_cmdL", "T_cmdU"))


def need(compiler: str) -> str:
    """Path of ``compiler``; skip with the reason if absent, but fail under CI=true."""
    path = shutil.which(compiler)
    if path is None:
        msg = f"{compiler} not installed (apt-get install it; .ci/run does)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + " -- required under CI=true")
        pytest.skip(msg)
    return path


def make(tmp, prec="double", ctrl=None, **kw):
    cfg = LibraryConfig(precision=prec, gear=GEAR, torque_limit=kw.pop("tl", (1.5, 1.5)), **kw)
    lib = generate_library(ctrl or fixture_controller(), cfg, tmp)
    so = compile_library(lib, tmp / "libsf.so")
    return lib, CLibrary(so, lib)


@pytest.fixture(scope="module")
def libs(tmp_path_factory):
    return {p: make(tmp_path_factory.mktemp(f"lib_{p}"), p) for p in ("double", "single")}


def scenario(lib, n_ticks=45 * N_SUB, seed=3):
    """Points with a ramp, a missing point (underrun), a restart, an overrun, a jump, an end."""
    rng = np.random.default_rng(seed)
    c = np.array([5000, -7000])
    pts = {}
    for j in range(40):
        if j in (12, 30):  # missing: underrun at 12; stream resumes at 16 from rest
            continue
        c = c + rng.integers(-300, 300, 2)
        if 12 < j < 16:
            continue  # coming to rest: nothing sent
        pts[j * N_SUB] = Point((int(c[0]), int(c[1])), rest=(0, int(j == 20)), end=int(j == 39))
    pts[5 * N_SUB + 3] = Point((0, 0))  # a second point within a period: overrun
    pts[25 * N_SUB] = Point((int(c[0]) + 10**7, int(c[1])))  # jump: refused
    enc = np.cumsum(rng.integers(-40, 40, (n_ticks, 2)), axis=0) + np.array([10**6, -(10**6)])
    return enc, pts


def run(ctrl, enc, pts, cmd0=(5000, -7000)):
    ctrl.init(enc[0], cmd0)
    return [ctrl.step(enc[m], pts.get(m)) for m in range(len(enc))]


def test_double_build_equals_python_twin_tick_by_tick(libs):
    lib, cl = libs["double"]
    enc, pts = scenario(lib)
    c_out = run(cl.new(), enc, pts)
    py = run(ReferenceController(lib), enc, pts)
    for a, b in zip(c_out, py, strict=True):
        # same operations in the same order in IEEE double (no -ffast-math, no FMA on x86-64)
        np.testing.assert_allclose(a.torque, b.torque, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.vel_ref, b.vel_ref, rtol=1e-12, atol=1e-12)
        assert (a.status, a.flags, a.faults) == (b.status, b.flags, b.faults)
    last = c_out[-1]
    assert last.flags & FL_UNDERRUN and last.flags & FL_OVERRUN and last.flags & FL_CMD_JUMP
    assert last.status & ST_AT_REST and not last.faults
    assert any(o.status & ST_RUNNING for o in c_out[17 * N_SUB : 20 * N_SUB])  # restarted


def test_underrun_comes_to_rest_without_a_jump(libs):
    lib, cl = libs["double"]
    enc = np.zeros((30 * N_SUB, 2), dtype=np.int64)
    pts = {j * N_SUB: Point((2000 * j, -1000 * j)) for j in range(10)}  # then nothing
    out = run(cl.new(), enc, pts, cmd0=(0, 0))
    x = np.array([o.theta_aref for o in out])
    v = np.array([o.vel_ref for o in out])
    dx = np.abs(np.diff(x, axis=0))
    rpc = np.array(lib.config.cmd_resolution)
    ramp_step = np.array([2000, 1000]) * rpc / N_SUB  # per tick while ramping
    # stopping at the underrun is the mirror of the start transient (peak 1.78 ramp steps):
    # no tick moves more than the start did, none more than 2 ramp steps
    start, stop = dx[: 4 * N_SUB].max(axis=0), dx[9 * N_SUB :].max(axis=0)
    assert np.all(stop <= start * (1 + 1e-9)) and np.all(dx <= 2 * ramp_step)
    assert np.all(np.abs(v[-N_SUB:]) == 0)  # at rest
    assert out[10 * N_SUB].flags & FL_UNDERRUN and not out[10 * N_SUB - 1].flags
    # at rest on the last point: counts times resolution, up to double rounding
    np.testing.assert_allclose(x[-1], [18000 * rpc[0], -9000 * rpc[1]], rtol=1e-12)


def test_two_instances_side_by_side(libs):
    lib, cl = libs["single"]
    enc, pts = scenario(lib)
    enc2, pts2 = scenario(lib, seed=9)
    alone = run(cl.new(), enc, pts)
    a, b = cl.new(), cl.new()
    a.init(enc[0], (5000, -7000))
    b.init(enc2[0], (5000, -7000))
    for m in range(len(enc)):
        oa = a.step(enc[m], pts.get(m))
        b.step(enc2[m], pts2.get(m))  # interleaved: no shared state
        assert np.array_equal(oa.torque, alone[m].torque)


@pytest.mark.parametrize("action", ["zero", "hold"])
def test_nonfinite_gives_safe_action_and_latched_fault(tmp_path, action):
    lib, cl = make(tmp_path, ctrl=fixture_controller(poison=1.0), safe_action=action)
    rpc = lib.config.rad_per_count_motor[0]
    c = cl.new()
    c.init([0, 0], [0, 0])
    good = c.step([0, 0])
    bad_counts = int(1.5 / rpc)  # theta_m[0] = 1.5 rad > poison: NaN
    for enc in ([100, 0], [100 + 10, 0]):  # approach in plausible encoder steps
        c.step(enc)
    steps = [c.step([int(bad_counts * k / 50), 0]) for k in range(1, 51)]
    o = steps[-1]
    assert np.all(np.isfinite(o.torque)) and o.faults & FAULT_NONFINITE and o.status & ST_SAFE
    if action == "zero":
        assert np.all(o.torque == 0) and not o.status & ST_BRAKE
    else:
        assert o.status & ST_BRAKE and np.all(np.isfinite(o.torque)) and np.any(o.torque != 0)
    o2 = c.step([0, 0])  # back to a good measurement: still latched
    assert o2.faults & FAULT_NONFINITE
    c.reset([0, 0], [0, 0])
    o3 = c.step([0, 0])
    assert o3.faults == 0 and np.allclose(o3.torque, good.torque)
    # +Inf on U
    c.reset([0, 0], [0, 0])
    inf_counts = int(2.5 / lib.config.rad_per_count_motor[1])
    for k in range(1, 60):
        o = c.step([0, int(inf_counts * k / 59)])
    assert o.faults & FAULT_NONFINITE and np.all(np.isfinite(o.torque))
    ref = ReferenceController(lib)  # the twin agrees
    ref.reset([0, 0], [0, 0])
    for k in range(1, 60):
        r = ref.step([0, int(inf_counts * k / 59)])
    assert r.faults == o.faults and np.array_equal(r.torque, o.torque)


def test_encoder_jump_fault_and_saturation(tmp_path):
    """Measured case 4: the controller limits at the library's limit itself (as the MFC
    does), so the API layer's clamp never fires; the flag comes from its diagnostics."""
    lib, cl = make(tmp_path, ctrl=fixture_controller(tmax=0.05), tl=(0.05, 0.05),
                   max_enc_step=1000)  # fmt: skip
    c = cl.new()
    c.init([0, 0], [0, 0])
    o = c.step([900, 0])
    assert abs(o.diag[4]) > 0.05  # the unlimited command is beyond the limit
    assert o.faults == 0 and o.status & ST_SAT_L and abs(o.torque[0]) == np.float64(0.05)
    assert not o.status & ST_SAT_U
    ref = ReferenceController(lib)  # the twin flags it the same way
    ref.init([0, 0], [0, 0])
    assert ref.step([900, 0]).status == o.status
    o = c.step([2000, 0])  # 1100 counts in a tick
    assert o.faults & FAULT_ENC_JUMP and np.all(o.torque == 0)
    c.reset([2000, 0], [0, 0])
    assert c.step([2000, 0]).faults == 0


def test_counter_wraparound_is_harmless(libs):
    lib, cl = libs["double"]
    top = 2**31 - 1
    enc = np.array([[top - 500 + 7 * m, -(2**31) + 100 - 3 * m] for m in range(20 * N_SUB)])
    pts = {j * N_SUB: Point((top - 20000 + 3000 * j, top - 3000 * j)) for j in range(1, 20)}
    # the same motion without wrap (shifted by 2^31 counts) gives the same torques, except the
    # absolute angles the controller sees: compare relative outputs instead
    out = run(cl.new(), enc, pts, cmd0=(top - 20000, top))
    v = np.array([o.vel_ref for o in out])
    rpc = lib.config.cmd_resolution
    # on a ramp the segment polynomial's velocity is the constant slope; 1e-9: the degree-11
    # Horner sum in double, relative positions of a few thousand counts
    np.testing.assert_allclose(v[8 * N_SUB :, 0], 3000 * rpc[0] / 2e-3, rtol=1e-9)
    np.testing.assert_allclose(v[8 * N_SUB :, 1], -3000 * rpc[1] / 2e-3, rtol=1e-9)
    assert all(o.faults == 0 for o in out)


def test_float_clean_text():
    src = "a=5.0000000000000000e-01; b=fabs(a)+casadi_fabs(x)+tan(2.); /* 3.5 */ i=3; c=1e-3;"
    out = float_clean(src)
    assert out == (
        "a=5.0000000000000000e-01f; b=fabsf(a)+casadi_fabs(x)+tanf(2.f); /* 3.5 */ i=3; c=1e-3f;"
    )
    # sin/cos (like exp) become the errno-free versions defined after <math.h>
    trig = float_clean("#include <math.h>\nb=sin(a)+cos(a);")
    assert trig == "#include <math.h>\n" + SINCOSF_SOURCE + "b=fc_sinf(a)+fc_cosf(a);"
    # only the wrappers called: an unused static function fails clang's -Werror build
    assert "fc_cosf" not in float_clean("#include <math.h>\nb=sin(a);")
    with pytest.raises(ValueError, match="math.h"):
        float_clean("b=sin(a);")
    # only in the SX functions named (the tick), libm's elsewhere
    head = "static int casadi_f{}(const casadi_real** arg, casadi_real** res, casadi_int* iw, "
    two = "".join(
        head.format(k) + "casadi_real* w, int mem) {\n  a=sin(b);\n  return 0;\n}\n" for k in (0, 1)
    )
    sel = float_clean("#include <math.h>\n" + two, fast_trig_in=("casadi_f1",))
    assert sel.count("=fc_sinf(b)") == 1 and sel.count("=sinf(b)") == 1
    assert sel.index("=sinf(b)") < sel.index("casadi_f1(") < sel.index("=fc_sinf(b)")
    assert double_literals(out) == [] and double_literals(src) == [
        "5.0000000000000000e-01",
        "2.",
        "1e-3",
    ]
    assert explicit_truth("a1=(a2?a3:0); a4=(!a5); a6=(a7||a8);") == (
        "a1=(a2!=0?a3:0); a4=(a5==0); a6=(a7!=0||a8!=0);"
    )


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
@pytest.mark.parametrize("prec", ["double", "single"])
def test_strict_builds(libs, tmp_path, compiler, prec):
    """-std=c99 -Wall -Wextra -Wpedantic -Werror -Wshadow -Wdouble-promotion
    -Wfloat-conversion; kernels add only -Wno-unused-parameter."""
    need(compiler)
    lib, _ = libs[prec]
    objs = compile_library(lib, tmp_path / "o", compiler=compiler, kind="objects")
    assert len(list(objs.glob("*.o"))) == 2


def test_unclean_float_code_fails_the_strict_flags(tmp_path):
    # the check can fail: CasADi's own float output does not pass -Wdouble-promotion
    fs = build_stream(InterpConfig(), 2)
    gen = ca.CodeGenerator("raw.c", {"casadi_real": "float"})
    for f in fs.functions:
        gen.add(f)
    gen.generate(str(tmp_path) + "/")
    cmd = ["gcc", "-std=c99", "-Wdouble-promotion", "-Wfloat-conversion", "-Werror", "-c"]
    proc = subprocess.run([*cmd, str(tmp_path / "raw.c"), "-o", str(tmp_path / "raw.o")],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode != 0 and "double-promotion" in proc.stderr
    clean = tmp_path / "clean.c"
    clean.write_text(explicit_truth(float_clean((tmp_path / "raw.c").read_text())))
    subprocess.run([*cmd, str(clean), "-o", str(tmp_path / "c.o")], check=True)


def test_no_heap_no_mutable_statics(libs, tmp_path):
    for prec in ("double", "single"):
        lib, _ = libs[prec]
        objs = compile_library(lib, tmp_path / prec, kind="objects")
        for o in objs.glob("*.o"):
            und = subprocess.run(["nm", "-u", str(o)], capture_output=True, text=True).stdout
            for sym in ("malloc", "calloc", "realloc", "free"):
                assert sym not in und.split(), (o.name, sym)
            sz = subprocess.run(["size", "-A", str(o)], capture_output=True, text=True).stdout
            rows = {ln.split()[0]: int(ln.split()[1]) for ln in sz.splitlines()[2:] if ln.split()}
            assert rows.get(".data", 0) == 0 and rows.get(".bss", 0) == 0, (o.name, rows)


def test_params_header_provenance(tmp_path):
    cfg = LibraryConfig(precision="single", provenance=("preset: test-preset",), gear=GEAR)
    lib = generate_library(fixture_controller(), cfg, tmp_path)
    h = (tmp_path / "sf_params.h").read_text()
    assert f"servoforge {servoforge_version()}" in h and "preset: test-preset" in h
    assert "#define SF_REAL float" in h and "#define SF_DIAG_VEL_U 3" in h
    assert {p.name for p in lib.files} >= {"sf_ctrl.c", "sf_ctrl.h", "sf_kernels.c", "sf_params.h"}


def test_single_precision_far_from_origin(tmp_path):
    """Ramp around 1e4 rad: single-precision velocity within 1e-3 of double after the first
    segment (the points enter as counts; the interpolator works relative to the last point).
    CasADi's float interpolator fed absolute float positions is far off there."""
    rpc = 2 * math.pi / 2**20  # 1e4 rad = 1.67e9 counts, inside int32
    c0 = int(1e4 / rpc)
    step = 333  # 1 rad/s
    pts = {j * N_SUB: Point((c0 + step * (j + 1), c0 - step * (j + 1))) for j in range(30)}
    enc = np.zeros((30 * N_SUB, 2), dtype=np.int64)
    v = {}
    for prec in ("double", "single"):
        _, cl = make(tmp_path / prec, prec, rad_per_count_cmd=(rpc, rpc))
        out = run(cl.new(), enc, pts, cmd0=(c0, c0))
        v[prec] = np.array([o.vel_ref for o in out])
    ok = slice(2 * N_SUB, None)  # after the first (start-processed) segment
    rel = np.max(np.abs(v["single"][ok] - v["double"][ok])) / np.max(np.abs(v["double"][ok]))
    assert rel <= 1e-3  # the criterion
    # contrast: the interpolator's own float build with absolute float32 positions
    fs = build_stream(InterpConfig(), 1)
    raw = build_shared(fs.functions, "raw_f32", tmp_path, real="float")
    X = (c0 + step * np.arange(31.0)) * rpc
    st = raw["interp_init"](np.float32(X[0]))[0]
    vs = []
    for j in range(1, 31):
        st = raw["interp_update"](st, np.float32(X[j]), 0.0, 0.0)[0]
        vs += [float(raw["interp_sample"](st, float(i))[1].item()) for i in range(N_SUB)]
    vs = np.array(vs[2 * N_SUB :])
    contrast = np.max(np.abs(vs - step * rpc / 2e-3)) / (step * rpc / 2e-3)
    assert contrast > 1e-2  # observed 0.74 (ours: 1.5e-4)


def test_sanitizer_replay_and_two_instances_in_c(libs, tmp_path):
    """ASan/UBSan build of the library + replay driver on the scenario; same torques."""
    need("gcc")
    lib, cl = libs["double"]
    enc, pts = scenario(lib)
    ref = run(ReferenceController(lib), enc, pts)
    lines = [f"{enc[0, 0]} {enc[0, 1]} 5000 -7000"]
    for m in range(len(enc)):
        p = pts.get(m)
        pl = (
            "0 0 0 0 0 0"
            if p is None
            else f"1 {p.counts[0]} {p.counts[1]} {p.rest[0]} {p.rest[1]} {p.end}"
        )
        lines.append(f"{enc[m, 0]} {enc[m, 1]} {pl}")
    san = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g"]
    exe = compile_library(lib, tmp_path / "sil", kind="exe", opt=("-O1",), extra=san,
                          extra_sources=[lib.sil_main])  # fmt: skip
    proc = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    T = np.array([[float(v) for v in ln.split()[:2]] for ln in proc.stdout.splitlines()])
    # -O1 with sanitizers: same IEEE operations; %.17g round-trips doubles exactly
    np.testing.assert_allclose(T, [o.torque for o in ref], rtol=1e-12, atol=1e-15)


def test_cortex_m4_cross_build(libs, tmp_path):
    need("arm-none-eabi-gcc")
    lib, _ = libs["single"]
    objs = compile_library(lib, tmp_path / "m4", compiler="arm-none-eabi-gcc", kind="objects",
                           opt=(), extra=CORTEX_M4_FLAGS)  # fmt: skip
    for o in objs.glob("*.o"):
        out = subprocess.run(["arm-none-eabi-size", str(o)], capture_output=True, text=True)
        text, data, bss = (int(v) for v in out.stdout.splitlines()[1].split()[:3])
        assert text > 0 and data == 0 and bss == 0
        und = subprocess.run(["arm-none-eabi-nm", "-u", str(o)], capture_output=True, text=True)
        # single precision: no soft-float double routines (__aeabi_d*) are called
        assert "__aeabi_d" not in und.stdout, und.stdout


def test_compile_error_is_reported(tmp_path):
    lib, _ = make(tmp_path / "a")
    lib.sources[0].write_text(
        lib.sources[0].read_text() + "\nstatic int unused_fn(void) { return 0; }\n"
    )
    with pytest.raises(CompileError, match="unused"):
        compile_library(lib, tmp_path / "b.so")


# -- the measured cases 2, 3, 5 (count arithmetic, step before init, jump limit) ----
def test_jumps_of_exactly_2_31_counts_are_detected(libs):
    """Measured case 2: |INT32_MIN| was undefined (sf_iabs) and in practice negative, so an
    encoder jump of exactly 2^31 counts passed and a point 2^31 counts away was accepted."""
    for prec in ("double", "single"):
        lib, cl = libs[prec]
        c = cl.new()
        c.init([0, 0], [0, 0])
        o = c.step([-(2**31), 0])
        assert o.faults & FAULT_ENC_JUMP and np.all(o.torque == 0)
        c.reset([5, 7], [0, 0])
        o = c.step([5, 7], Point((-(2**31), 0)))
        assert o.flags & FL_CMD_JUMP and not o.faults
        for twin in (ReferenceController(lib),):  # the twin agrees
            twin.init([0, 0], [0, 0])
            assert twin.step([-(2**31), 0]).faults & FAULT_ENC_JUMP


def test_command_counter_wrap_keeps_the_reference_continuous(libs):
    """Measured case 2: the command origin was absolute (counts x rad/count), so the
    reference jumped by 2^32 counts (-1715.7 rad) where the command counter wrapped."""
    lib, cl = libs["double"]
    top = 2**31 - 1
    rpc = np.array(lib.config.cmd_resolution)
    step = np.array([3000, -2000])
    start = np.array([top - 20000, -(2**31) + 15000])  # L wraps up, U wraps down
    out = {}
    for name, base in (("wrap", start), ("low", start - np.array([2**30, -(2**30)]))):
        pts = {j * N_SUB: Point(tuple(int(x) for x in base + j * step)) for j in range(1, 20)}
        enc = np.tile(base, (20 * N_SUB, 1))  # the encoders stand still (fixture: any motion)
        out[name] = np.array([o.theta_aref for o in run(cl.new(), enc, pts, cmd0=base)])
    x = out["wrap"]
    # the reference moves by at most the ramp's step per tick: no jump at the wrap
    assert np.max(np.abs(np.diff(x, axis=0))) <= 1.1 * np.max(np.abs(step) * rpc) / N_SUB
    # and it is the same motion as 2^30 counts away, shifted by exactly that angle; 1e-9 rad:
    # double rounding of angles of ~900 rad (2e-13 each), far below one count (4e-7 rad)
    shift = np.array([2**30, -(2**30)]) * rpc
    np.testing.assert_allclose(x - out["low"], np.tile(shift, (len(x), 1)), rtol=0, atol=1e-9)


@pytest.mark.parametrize("fill", ["zeroed", "garbage"])
def test_step_before_init_is_refused(libs, fill):
    """Measured case 3: a zeroed (static) struct stepped without init gave (-2.23, -2.23)-like
    torques with faults 0; garbage memory gave garbage fault bits."""
    import ctypes

    for prec in ("double", "single"):
        lib, cl = libs[prec]
        c = cl.new()  # zero-filled memory, as a static struct
        if fill == "garbage":
            rng = np.random.default_rng(4)
            raw = rng.integers(0, 256, ctypes.sizeof(c.buf), dtype=np.uint8).tobytes()
            ctypes.memmove(c.buf, raw, len(raw))
        for _ in range(3):
            o = c.step([123, -456], Point((7, 8)))
            assert o.faults == FAULT_NOT_INITIALIZED and np.all(o.torque == 0)
            assert np.all(np.isfinite(o.diag)) and np.all(o.theta_aref == 0)
        assert c.init([123, -456], [7, 8]) == 0 and c.step([123, -456]).faults == 0


def test_encoder_jump_limit_from_max_speed(tmp_path):
    """Measured case 5: the default limit was 100 000 counts per tick (~366 000 rpm) and a
    single-bit glitch of 2^16 counts passed. Now 2 x max_speed x Ts in counts; default
    6000 rpm."""
    rpc = 2 * math.pi / 2**17
    default = LibraryConfig()
    assert (
        default.max_enc_counts
        == (math.ceil(2 * DEFAULT_MAX_SPEED * TS / rpc),) * 2
        == (
            3277,
            3277,
        )
    )
    cfg = LibraryConfig(max_speed=(300.0, 150.0))
    assert cfg.max_enc_counts == (math.ceil(2 * 300 * TS / rpc), math.ceil(2 * 150 * TS / rpc))
    lib, cl = make(tmp_path, max_speed=(300.0, 150.0))
    assert f"#define SF_MAX_ENC_STEP_U {cfg.max_enc_counts[1]}u" in (
        (tmp_path / "sf_params.h").read_text()
    )
    c = cl.new()
    c.init([0, 0], [0, 0])
    lim = cfg.max_enc_counts
    assert c.step([lim[0], -lim[1]]).faults == 0  # at the limit: plausible
    c.reset([0, 0], [0, 0])
    assert c.step([0, lim[1] + 1]).faults & FAULT_ENC_JUMP  # one count more: a fault
    c.reset([0, 0], [0, 0])
    assert c.step([2**16, 0]).faults & FAULT_ENC_JUMP  # the single-bit glitch
