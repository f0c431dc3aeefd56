"""The check registry: verdict helpers, failures reported as rows, id bookkeeping."""

from __future__ import annotations

import math

import pytest

from servoforge import checks
from servoforge.checks import compare, erratum, note, register, run_checks, within


def test_within():
    assert within(1.0 + 1e-9, 1.0, 1e-8, 0.0)
    assert not within(1.1, 1.0, 1e-2, 0.0)
    assert not within(math.nan, 1.0, 1.0, 1.0)


def test_compare_and_erratum_verdicts():
    assert compare("a", "r", "s", expected=1.0, value=1.01, rtol=0.02).verdict == "PASS"
    assert compare("a", "r", "s", expected=1.0, value=1.1, rtol=0.02).verdict == "FAIL"
    e = erratum(
        "e",
        "r",
        "s",
        printed="x",
        expected=1.5,
        value=1.48,
        printed_value=3.3,
        rtol=0.02,
        number="2",
    )
    assert e.verdict == "ERRATUM" and e.erratum == "2"
    # the printed version agreeing as well means the "erratum" is not one
    e2 = erratum(
        "e",
        "r",
        "s",
        printed="x",
        expected=1.5,
        value=1.48,
        printed_value=1.49,
        rtol=0.02,
        number="2",
    )
    assert e2.verdict == "FAIL"
    # the correction not explaining the statement is a failure, not an erratum
    assert (
        erratum("e", "r", "s", printed="x", expected=1.5, value=2.0, rtol=0.02, number="2").verdict
        == "FAIL"
    )
    assert note("n", "r", "s", value=4.9).verdict == "NOTE"


@pytest.fixture
def registry(monkeypatch):
    monkeypatch.setattr(checks, "_REGISTRY", list(checks.collect()))
    return checks._REGISTRY


def test_exception_becomes_fail_rows(registry):
    @register("zz.boom1", "zz.boom2")
    def _boom():
        raise RuntimeError("broken derivation")

    rows = run_checks("zz.*")
    assert [r.id for r in rows] == ["zz.boom1", "zz.boom2"]
    assert all(r.verdict == "FAIL" and "broken derivation" in r.detail for r in rows)


def test_missing_and_undeclared_rows_fail(registry):
    @register("zz.a", "zz.b")
    def _partial():
        return [
            compare("zz.a", "r", "s", expected=1, value=1, rtol=0),
            compare("zz.c", "r", "s", expected=1, value=1, rtol=0),
        ]

    rows = {r.id: r for r in run_checks("zz.")}
    assert rows["zz.a"].verdict == "PASS"
    assert rows["zz.b"].verdict == "FAIL"  # declared, not returned
    assert rows["zz.c"].verdict == "FAIL"  # returned, not declared


def test_duplicate_ids_refused(registry):
    with pytest.raises(ValueError, match="twice"):
        register("lugre.breakaway")(lambda: [])


def test_every_registered_id_is_unique_and_dotted():
    ids = [i for e in checks.collect() for i in e.ids]
    assert len(ids) == len(set(ids))
    assert all("." in i for i in ids)
