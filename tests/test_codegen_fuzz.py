"""The controller API fuzzed under ASan + UBSan (the thesis-2link MFC, single precision as on
the M4): 10^5 seeded random-sequence steps, and a libFuzzer smoke where clang has it.
``benchmarks/fuzz_codegen.py`` runs 10^7 steps in both precisions."""

from __future__ import annotations

import os
import shutil

import pytest

from servoforge.codegen import fuzz
from servoforge.codegen.verify import library_for
from servoforge.models.paramset import load_preset


def _need_sanitizers() -> None:
    if shutil.which("clang") is None and shutil.which("gcc") is None:
        msg = "no C compiler with sanitizers (apt-get install clang; .ci/run does)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + " -- required under CI=true")
        pytest.skip(msg)


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    _need_sanitizers()
    return library_for(load_preset("thesis-2link"), tmp_path_factory.mktemp("lib"),
                       precision="single")  # fmt: skip


def test_random_sequences_1e5_steps_clean(lib, tmp_path):
    exe = fuzz.build_random_driver(lib, tmp_path)
    r = fuzz.run_random(exe, 100_000, seed=17)
    assert r.clean, r.output[-3000:]
    assert r.steps >= 100_000
    c = r.counters
    # the sequence reaches every operation: faults (encoder jumps, non-finite state), resets,
    # injections, uninitialised structs, points; most steps run the controller
    for key in ("encjump", "nonfinite", "resets", "injections", "uninit", "points", "jumps"):
        assert c[key] > 100, (key, c)
    assert c["faulted"] < 0.2 * c["steps"], c


def test_the_harness_finds_the_old_count_arithmetic(lib, tmp_path):
    """The API layer's former |a - b| (``v < 0 ? -v : v`` on the signed difference, measured
    case 2: undefined for a difference of -2^31) put back: UBSan must stop the run (a fuzzer
    that cannot fail is no test)."""
    from dataclasses import replace

    bad = tmp_path / "bad"
    shutil.copytree(lib.directory, bad)
    src = bad / "sf_ctrl.c"
    text = src.read_text()
    new = "return (d <= (uint32_t)INT32_MAX) ? d : 0u - d;"
    assert text.count(new) == 1
    old = "int32_t v = sf_diff(a, b);\n  (void)d;\n  return (uint32_t)(v < 0 ? -v : v);"
    src.write_text(text.replace(new, old))
    exe = fuzz.build_random_driver(replace(lib, directory=bad), tmp_path / "b")
    r = fuzz.run_random(exe, 100_000, seed=17)
    assert not r.clean and "negation of -2147483648" in r.output, r.output[-2000:]


def test_libfuzzer_smoke(lib, tmp_path):
    if not fuzz.libfuzzer_available():
        pytest.skip("clang without -fsanitize=fuzzer: the seeded driver above stands in")
    exe = fuzz.build_libfuzzer(lib, tmp_path)
    r = fuzz.run_libfuzzer(exe, 3000, seed=5, workdir=tmp_path)
    assert r.clean, r.output[-3000:]
