"""Speed pieces of the single-precision kernels (issue item 7), each against an oracle:
the errno-free ``expf`` of :mod:`servoforge.codegen.floatclean` against double ``exp``, its
``sinf``/``cosf`` against double ``sin``/``cos``, the
NaN-aware compare helpers against C99's ``fmaxf``/``fminf``."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from servoforge.codegen.floatclean import EXPF_SOURCE, SINCOSF_SOURCE, float_clean

_FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wshadow",
          "-Wdouble-promotion", "-Wfloat-conversion", "-ffp-contract=off"]  # fmt: skip


def _exe(tmp_path, body: str):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    src = tmp_path / "t.c"
    src.write_text(body, encoding="utf-8")
    exe = tmp_path / "t"
    subprocess.run(["gcc", *_FLAGS, str(src), "-o", str(exe), "-lm"], check=True)
    return exe


def test_errno_free_expf_within_1_2_ulp(tmp_path):
    exe = _exe(tmp_path, "#include <math.h>\n#include <stdio.h>\n" + EXPF_SOURCE + r"""
int main(void)
{
  float x, y;
  while (fread(&x, sizeof x, 1, stdin) == 1) {
    y = fc_expf(x);
    fwrite(&y, sizeof y, 1, stdout);
  }
  return 0;
}
""")  # fmt: skip
    rng = np.random.default_rng(20261218)
    special = [0.0, -0.0, 1e-30, -1e-30, 88.72283, 88.8, -87.3, -103.9, -104.0, -150.0,
               np.inf, -np.inf, np.nan]  # fmt: skip
    x = np.concatenate(
        [rng.uniform(-104, 89, 400_000), np.linspace(-1, 1, 20_001), special]
    ).astype(np.float32)
    out = subprocess.run([str(exe)], input=x.tobytes(), capture_output=True, check=True).stdout
    y = np.frombuffer(out, dtype=np.float32).astype(np.float64)
    with np.errstate(over="ignore"):
        ref = np.exp(x.astype(np.float64))
    ok = np.isfinite(ref) & (ref > 0) & (ref < 3.4e38)
    ulp = np.spacing(ref[ok].astype(np.float32)).astype(np.float64)
    # 1.19 ulp measured (numpy's own float32 exp: 2.4 ulp); a wrong polynomial coefficient or
    # reduction constant gives thousands
    assert np.max(np.abs(y[ok] - ref[ok]) / ulp) <= 1.25
    tail = dict(zip(special, y[-len(special) :], strict=True))
    assert tail[0.0] == 1.0 and tail[np.inf] == np.inf and tail[-np.inf] == 0.0
    assert tail[88.8] == np.inf and tail[-150.0] == 0.0 and np.isnan(y[-1])
    assert 0 < tail[-103.9] < 1.2e-38  # subnormal, as C99 expf


def test_errno_free_sincosf_against_double(tmp_path):
    exe = _exe(tmp_path, "#include <math.h>\n#include <stdio.h>\n" + SINCOSF_SOURCE + r"""
int main(void)
{
  float x, y[2];
  while (fread(&x, sizeof x, 1, stdin) == 1) {
    y[0] = fc_sinf(x);
    y[1] = fc_cosf(x);
    fwrite(y, sizeof y[0], 2, stdout);
  }
  return 0;
}
""")  # fmt: skip
    rng = np.random.default_rng(20261224)
    special = [0.0, -0.0, 1e-30, np.pi / 4, np.pi / 2, np.pi, 1023.99, -1023.99, 1024.0,
               -1e6, np.inf, -np.inf, np.nan]  # fmt: skip
    x = np.concatenate(
        [rng.uniform(-4, 4, 300_000), rng.uniform(-1024, 1024, 200_000),
         np.linspace(-0.8, 0.8, 20_001), special]
    ).astype(np.float32)  # fmt: skip
    out = subprocess.run([str(exe)], input=x.tobytes(), capture_output=True, check=True).stdout
    y = np.frombuffer(out, dtype=np.float32).reshape(-1, 2).astype(np.float64)
    xd = x.astype(np.float64)
    fin = np.isfinite(xd)
    for j, ref in enumerate((np.sin(xd[fin]), np.cos(xd[fin]))):
        err = np.abs(y[fin, j] - ref)
        big = np.abs(ref) >= 2.0**-10
        ulp = np.spacing(np.abs(ref[big]).astype(np.float32)).astype(np.float64)
        # away from the zeros: 1.6 ulp (measured 1.46 sin, 1.54 cos: the float reduction
        # of r, the polynomial's and the final rounding);
        # near a zero of sin/cos (x ~ k pi/2) plus the absolute error of the reduced
        # argument, below 2^-24 |x| (the float x's own spacing is 2^-23 |x|); a wrong
        # coefficient, reduction constant or quadrant gives 1e-3 and more
        assert np.max(err[big] / ulp) <= 1.6, j
        tol = 1.6 * np.spacing(np.abs(ref).astype(np.float32)) + 2.0**-24 * np.abs(xd[fin])
        assert np.all(err <= tol), j
    # sin(+-0) = +0 (C99's -0 for -0 is the one difference: the same value), cos(0) = 1
    assert y[-13, 0] == 0.0 and y[-12, 0] == 0.0 and y[-13, 1] == 1.0
    assert np.all(np.isnan(y[-3:]))  # Inf and NaN: NaN (newlib's path)


def test_expf_fast_path_is_the_full_path_on_its_range(tmp_path):
    """fc_expf's branch-free path for -87 < x <= 0 (the compensation's arguments) gives the
    full range-reduced expf's bits, subnormal-bordering k = -126 included."""
    exe = _exe(tmp_path, "#include <math.h>\n#include <stdio.h>\n" + EXPF_SOURCE + r"""
int main(void)
{
  float x, y[2];
  while (fread(&x, sizeof x, 1, stdin) == 1) {
    y[0] = fc_expf(x);
    y[1] = fc_expf_all(x);
    fwrite(y, sizeof y[0], 2, stdout);
  }
  return 0;
}
""")  # fmt: skip
    rng = np.random.default_rng(20261224)
    x = np.concatenate([rng.uniform(-87, 0, 200_000), np.linspace(-87, -86, 10_001),
                        [0.0, -0.0, -1e-30, -86.99999]]).astype(np.float32)  # fmt: skip
    out = subprocess.run([str(exe)], input=x.tobytes(), capture_output=True, check=True).stdout
    y = np.frombuffer(out, dtype=np.uint32).reshape(-1, 2)
    assert np.array_equal(y[:, 0], y[:, 1])


def test_compare_helpers_are_nan_aware_like_c99(tmp_path):
    helpers = float_clean(
        "casadi_real casadi_fmax(casadi_real x, casadi_real y) {\n  return fmax(x, y);\n}\n"
        "casadi_real casadi_fmin(casadi_real x, casadi_real y) {\n  return fmin(x, y);\n}\n"
    )
    assert "fmaxf(" not in helpers and "fminf(" not in helpers
    exe = _exe(tmp_path, "#include <math.h>\n#include <stdio.h>\ntypedef float casadi_real;\n"
               + helpers + r"""
int main(void)
{
  const float v[] = {1.0f, -2.0f, 0.0f, NAN, INFINITY, -INFINITY};
  int i, j, bad = 0;
  for (i = 0; i < 6; ++i) {
    for (j = 0; j < 6; ++j) {
      float a = casadi_fmax(v[i], v[j]), b = fmaxf(v[i], v[j]);
      float c = casadi_fmin(v[i], v[j]), d = fminf(v[i], v[j]);
      bad += !((a == b) || (a != a && b != b));
      bad += !((c == d) || (c != c && d != d));
    }
  }
  printf("%d\n", bad);
  return 0;
}
""")  # fmt: skip
    assert subprocess.run([str(exe)], capture_output=True, text=True).stdout.strip() == "0"


def test_single_kernels_call_no_expf(tmp_path):
    """The LuGre compensation's exps go through the static fc_expf (no errno wrapper)."""
    from servoforge.codegen.verify import library_for
    from servoforge.models.paramset import load_preset

    fr = load_preset("axis-b").friction
    lib = library_for(load_preset("thesis-2link"), tmp_path, precision="single",
                      friction=(fr, fr))  # fmt: skip
    text = (lib.directory / "sf_kernels.c").read_text()
    assert "fc_expf(" in text
    assert " expf(" not in text and "=expf(" not in text and "(expf(" not in text


@pytest.mark.parametrize("real", ["float", "double"])
def test_finite_guard_kernel_returns_1_exactly_when_an_output_is_not_finite(tmp_path, real):
    """The kernels check their own outputs (the API layer's per-tick NaN/Inf check, where
    the values are still in registers): each output made NaN or +-Inf in turn gives 1, every
    finite input 0 (finite outputs whose sum overflows too: the exact read-back path), and
    the outputs are the unguarded kernel's."""
    import casadi as ca

    from servoforge.codegen.floatclean import explicit_truth, finite_guard

    x = ca.SX.sym("x", 3)
    # outputs non-finite through one input each: log(0) = -Inf, log(-1) = NaN, 2 x Inf,
    # 1/0 = Inf (and a constant output)
    f = ca.Function("g", [x], [ca.vertcat(ca.log(x[0]), 2 * x[1]), ca.vertcat(1 / x[2], 3.0)])
    gen = ca.CodeGenerator("g.c", {"casadi_real": real, "casadi_int": "int"})
    gen.add(f)
    gen.generate(str(tmp_path) + "/")
    text = (tmp_path / "g.c").read_text(encoding="utf-8")
    if real == "float":
        text = float_clean(text)
    guarded = finite_guard(explicit_truth(text))
    # every output, the constant's too: the fast sum and the exact read-back
    assert guarded.count("fc_fin+=a") == 4 and guarded.count("fc_fin+=(res[") == 4
    lit = ".0f" if real == "float" else ".0"
    big = "3e38f" if real == "float" else "1e308"  # 2 x big overflows to +Inf
    # 2 x half and 1 / tiny are finite (near the largest real), their sum overflows: the
    # fast sum is +Inf, the exact path finds every output finite
    half, tiny = ("1.5e38f", "3.4e-39f") if real == "float" else ("8e307", "6.3e-309")
    main = f"""
#include <stdio.h>
int main(void)
{{
  const {real} cases[][3] = {{{{1{lit}, 2{lit}, 4{lit}}}, {{0{lit}, 2{lit}, 4{lit}}},
      {{1{lit}, {big}, 4{lit}}}, {{1{lit}, 2{lit}, 0{lit}}},
      {{-1{lit}, 2{lit}, 4{lit}}}, {{1{lit}, {half}, {tiny}}}}};
  int k, rc;
  for (k = 0; k < 6; ++k) {{
    const {real} *arg[1];
    {real} o0[2] = {{0}}, o1[2] = {{0}};
    {real} *res[2];
    {real} w[16];
    int iw[4];
    arg[0] = cases[k];
    res[0] = o0;
    res[1] = o1;
    /* the call first: printf's arguments are evaluated in an unspecified order */
    rc = g(arg, res, iw, w, 0);
    printf("%d %.9g %.9g %.9g %.9g\\n", rc, (double)o0[0], (double)o0[1], (double)o1[0],
           (double)o1[1]);
  }}
  return 0;
}}
"""
    outs = {}
    for name, body in (("plain", text), ("guarded", guarded)):
        d = tmp_path / name
        d.mkdir()
        src = d / "g.c"
        src.write_text(body + main, encoding="utf-8")
        exe = d / "g"
        if shutil.which("gcc") is None:
            pytest.skip("gcc not installed")
        subprocess.run(["gcc", *_FLAGS, "-Wno-unused-parameter", str(src), "-o", str(exe),
                        "-lm"], check=True)  # fmt: skip
        outs[name] = subprocess.run([str(exe)], capture_output=True, text=True).stdout.split("\n")
    # finite, log(0) = -Inf, 2 x Inf, 1/0 = Inf, log(-1) = NaN, finite with an overflowing sum
    assert [ln.split()[0] for ln in outs["guarded"][:6]] == ["0", "1", "1", "1", "1", "0"]
    assert [ln.split()[0] for ln in outs["plain"][:6]] == ["0"] * 6
    big_outs = [float(v) for v in outs["guarded"][5].split()[1:]]
    assert np.all(np.isfinite(big_outs)) and big_outs[1] + big_outs[2] > float(
        np.finfo(np.float32 if real == "float" else np.float64).max
    )  # the case overflows the sum
    # the outputs themselves are the unguarded kernel's
    assert [ln.split()[1:] for ln in outs["guarded"]] == [ln.split()[1:] for ln in outs["plain"]]


def test_m4_count_breakdown_sums_to_the_tick(tmp_path):
    """The Cortex-M4F count's per-function and per-class cycles are a partition of the
    tick's cycles (the same trace, each instruction counted once), every instruction falls
    in a named function (none before the first symbol), and the tick kernel is the largest
    share."""
    from servoforge.codegen import bench
    from servoforge.codegen.verify import library_for
    from servoforge.models.paramset import load_preset

    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-arm") is None:
        pytest.skip("arm-none-eabi-gcc or qemu-arm not installed")
    lib = library_for(load_preset("thesis-2link"), tmp_path / "lib", precision="single")
    c = bench.m4_count(lib, tmp_path / "m4", steps=4)
    # sums of integers over the same steps: equal up to the float rounding of the sums
    assert sum(c.by_function.values()) == pytest.approx(c.cycles, rel=1e-12)
    assert sum(c.by_class.values()) == pytest.approx(c.cycles, rel=1e-12)
    assert "?" not in c.by_function
    assert max(c.by_function, key=c.by_function.get) == "sf_k_tick"
    assert {"sf_ctrl_step", "_start"} <= set(c.by_function)
    # the kernel multiplies by constants from its literal pool (a class of its own)
    assert c.by_class.get("vldr pc", 0.0) > 0.0
