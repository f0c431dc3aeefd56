"""Generated C of the streaming interpolator: strict gcc, ctypes and executable, vs Python."""

from __future__ import annotations

import numpy as np
import pytest

from servoforge.codegen.build import (
    CodegenError,
    build_executable,
    build_shared,
    compile_c,
    verify,
)
from servoforge.design.interp import InterpConfig, build_stream

CFG = InterpConfig()
NA = 2


@pytest.fixture(scope="module")
def stream():
    return build_stream(CFG, NA)


@pytest.fixture(scope="module")
def lib(stream, tmp_path_factory):
    return build_shared(stream.functions, "sf_interp", tmp_path_factory.mktemp("cg"))


def _run(fns, X, rest):
    """Drive init/update/sample with ``fns`` (Python Functions or C wrappers)."""
    init, update, sample = fns
    st = np.array(init(X[0])[0] if isinstance(init(X[0]), tuple) else init(X[0]))
    outs = []
    for k in range(1, X.shape[0] + 3):
        end = 1.0 if k >= X.shape[0] else 0.0
        xk = X[min(k, X.shape[0] - 1)]
        r = update(st, xk, rest[min(k, X.shape[0] - 1)], end)
        st = np.array(r[0] if isinstance(r, tuple) else r)
        for i in range(CFG.n):
            outs.append(np.hstack([np.array(q).ravel() for q in sample(st, float(i))]))
    return np.array(outs)


def test_stream_in_c_matches_python(stream, lib):
    rng = np.random.default_rng(42)
    X = np.cumsum(rng.normal(scale=1e-3, size=(25, NA)), axis=0)
    X[10:13] = X[10]  # a rest run
    rest = np.zeros_like(X)
    rest[20] = 1.0  # and a user-flagged rest point
    py = _run((stream.init, stream.update, stream.sample), X, rest)
    c = _run((lib["interp_init_2"], lib["interp_update_2"], lib["interp_sample_2"]), X, rest)
    scale = np.maximum(1.0, np.abs(py))
    assert np.max(np.abs(py - c) / scale) <= 1e-12  # the criterion; gcc -O2 reorders


def test_each_function_on_random_states(stream, lib):
    rng = np.random.default_rng(7)
    S = rng.normal(size=(NA, stream.n_state))
    S[:, 6:8] = rng.integers(0, 2, size=(NA, 2))  # started/ended flags
    cases_u = [(S, rng.normal(size=NA), rng.integers(0, 2, NA), e) for e in (0.0, 1.0)]
    cases_s = [(S, i) for i in (0.0, 3.0, 15.5, 16.0)]
    for name, f, cases in (
        ("interp_update_2", stream.update, cases_u),
        ("interp_sample_2", stream.sample, cases_s),
        ("interp_sample_jerk_2", stream.sample_jerk, cases_s),
        ("interp_init_2", stream.init, [(rng.normal(size=NA),)]),
    ):
        rep = verify(lib[name], f, cases)
        assert rep.max_rel <= 1e-12, name  # relative to max(1, |value|)


def test_executable_matches_python(stream, tmp_path):
    exe = build_executable([stream.sample], "sf_interp_exe", tmp_path)
    rng = np.random.default_rng(1)
    S = rng.normal(size=(NA, stream.n_state))
    rep = verify((exe, stream.sample), stream.sample, [(S, 4.0), (S, 11.0)])
    assert rep.max_rel <= 1e-12  # %.16e round trip through stdout


def test_single_precision_far_from_origin(tmp_path):
    # positions relative to the segment start: float32 C is as accurate at 100 m as at 0
    fs = build_stream(CFG, 1)
    libf = build_shared(fs.functions, "sf_interp_f32", tmp_path, real="float")
    errs = {}
    for off in (0.0, 100.0):
        X = (off + 1e-2 * np.arange(12.0) ** 1.5)[:, None].astype(np.float32).astype(float)
        rest = np.zeros_like(X)
        py = _run((fs.init, fs.update, fs.sample), X, rest)
        c = _run((libf["interp_init"], libf["interp_update"], libf["interp_sample"]), X, rest)
        errs[off] = [np.max(np.abs(py[:, k] - c[:, k])) for k in range(3)]
        errs[off][1:] = [e / np.max(np.abs(py[:, k])) for k, e in enumerate(errs[off][1:], 1)]
    ulp = float(np.spacing(np.float32(100.0)))  # 7.6e-6: float resolution at 100 m
    assert errs[100.0][0] <= 4 * ulp  # position: a few ulp of the absolute value
    for k in (1, 2):  # v, a: float Horner of a degree-11 polynomial, ~1e-4 relative anywhere
        assert errs[100.0][k] <= 5e-4
        assert errs[100.0][k] <= 2 * errs[0.0][k]  # the offset costs nothing


def test_strict_flags_reject_warnings(tmp_path):
    src = tmp_path / "bad.c"
    src.write_text("int f(void) { int unused; return 0; }\n", encoding="utf-8")
    with pytest.raises(CodegenError, match="unused"):
        compile_c(src, tmp_path / "libbad.so")
