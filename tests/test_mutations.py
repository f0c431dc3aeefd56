"""Smoke subset of the mutation harness (benchmarks/mutations.py): check rows that can fail.

The full run (33 mutations, several minutes on 2 cores) is ``python benchmarks/mutations.py``;
here five mutations that the issues name (the joint's K_c/N, Eq. 2.26's /4, LuGre's |v|, a
preset value, the MFC's K_P = K_V/4) run on a copy of the tree, plus the unmutated baseline.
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


def test_every_target_occurs_exactly_once():
    # a refactor that moves a mutated line must break the harness, not silence a mutation
    mut.check_targets()
    assert len(mut.MUTATIONS) >= 15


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


def test_smoke_subset_is_caught_by_the_rows_about_it():
    chosen = [m for m in mut.MUTATIONS if m.name in SMOKE]
    assert len(chosen) == len(SMOKE)
    base, outs = mut.run_all(chosen)
    table = mut.format_table(base, outs)
    assert base.verdict() == "baseline ok", table
    assert all(o.verdict() == "caught" for o in outs), table
    # the K_c/N mutation turns all three resonance rows FAIL (the 9.80 -> 8.84 Hz)
    kcn = next(o for o in outs if o.mutation.name == "joint-KcN")
    assert {"coupling.resonance-L", "coupling.resonance-U", "coupling.erratum1-KcU"} <= set(
        kcn.failed
    )
