"""Smoke subset of the mutation harness (benchmarks/mutations.py): check rows and tests that
can fail.

The full run (several minutes on 2 cores) is ``python benchmarks/mutations.py``; here five
check-kind mutations that the issues name (the joint's K_c/N, Eq. 2.26's /4, LuGre's |v|, a
preset value, the MFC's K_P = K_V/4) and four test-kind ones (Holm's break, the JSON NaN
policy, the batch VM's <=, Sec. 4.4's detrending) run on copies of the tree, each with its
unmutated baseline.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "mutations.py"
_spec = importlib.util.spec_from_file_location("sf_mutations", _PATH)
mut = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = mut  # dataclasses look their module up while the class is built
_spec.loader.exec_module(mut)

SMOKE = ("joint-KcN", "eq2.26-quarter", "lugre-abs-v", "preset-mU", "mfc-fb-quarter")
SMOKE_TESTS = ("fleet-holm-continue", "json-nan-string", "batch-op-le", "sec44-no-detrend")


def test_every_target_occurs_exactly_once():
    # a refactor that moves a mutated line must break the harness, not silence a mutation
    mut.check_targets(mut.MUTATIONS + mut.TEST_MUTATIONS)  # names unique across both kinds
    assert len(mut.MUTATIONS) >= 15
    # issue 20: the nine survivors plus at least ten more of our own
    assert len(mut.TEST_MUTATIONS) >= 19
    assert all(m.tests and not m.about for m in mut.TEST_MUTATIONS)


def test_a_missing_target_is_refused(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "x.py").write_text("a = 1\na = 1\n")
    twice = mut.Mutation("m", "models/x.py", "a = 1", "a = 2", ("r",), "w")
    with pytest.raises(AssertionError, match="occurs 2 times"):
        mut.check_targets([twice], root=tmp_path)


def test_verdicts_name_the_holes():
    m = mut.Mutation("m", "models/x.py", "a", "b", ("lugre.*",), "w")
    assert mut.Outcome(m, failed=["lugre.steady-curve"]).verdict() == "caught"
    # caught only by a row about something else is a hole, as is no row at all
    assert mut.Outcome(m, failed=["presets.2link.table3.3"]).verdict() == "UNRELATED"
    assert mut.Outcome(m, failed=[]).verdict() == "MISSED"
    m_all = mut.Mutation("m", "models/x.py", "a", "b", ("x.one", "x.two"), "w", require="all")
    assert mut.Outcome(m_all, failed=["x.one"]).verdict() == "PARTIAL"
    assert not mut.ok(mut.Outcome(None), [mut.Outcome(m, failed=[])])
    # a test-kind mutation is caught iff its tests fail (pytest exit 1)
    m_t = mut.Mutation("m", "models/x.py", "a", "b", (), "w", tests=("tests/test_x.py",))
    assert mut.Outcome(m_t, failed=["pytest exit 1"]).verdict() == "caught"
    assert mut.Outcome(m_t, failed=[]).verdict() == "MISSED"
    assert mut.Outcome(m_t, error="pytest exited 4").verdict() == "ERROR"


def test_smoke_subset_is_caught_by_the_rows_about_it():
    chosen = [m for m in mut.MUTATIONS if m.name in SMOKE]
    assert len(chosen) == len(SMOKE)
    # only the rows about these mutations run (the full harness runs all of check)
    about = sorted({a for m in chosen for a in m.about})
    base, outs = mut.run_all(chosen, rows=about)
    assert set(about) <= set(base.ids)  # every row named exists and ran
    table = mut.format_table(base, outs)
    assert base.verdict() == "baseline ok", table
    assert all(o.verdict() == "caught" for o in outs), table
    # the K_c/N mutation turns all three resonance rows FAIL (the 9.80 -> 8.84 Hz)
    kcn = next(o for o in outs if o.mutation.name == "joint-KcN")
    assert {"coupling.resonance-L", "coupling.resonance-U", "coupling.erratum1-KcU"} <= set(
        kcn.failed
    )


def test_smoke_subset_is_caught_by_the_tests_about_it():
    # the copied tests import the copy: run_tests refuses (ERROR) if servoforge resolves to
    # the editable install, and the installed, unmutated code would pass these tests
    chosen = [m for m in mut.TEST_MUTATIONS if m.name in SMOKE_TESTS]
    assert len(chosen) == len(SMOKE_TESTS)
    base, outs = mut.run_all_tests(chosen)
    table = mut.format_table(base, outs)
    assert base.verdict() == "baseline ok", table
    assert all(o.verdict() == "caught" for o in outs), table
