"""The check registry: verdict helpers, failures reported as rows, id bookkeeping."""

from __future__ import annotations

import ast
import importlib
import math
import re
from pathlib import Path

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


def test_register_refuses_duplicates_in_a_fresh_registry(monkeypatch):
    monkeypatch.setattr(checks, "_REGISTRY", [])
    register("zz.one", "zz.two")(lambda: [])
    with pytest.raises(ValueError, match=r"check ids registered twice: \['zz.two'\]"):
        register("zz.two", "zz.three")(lambda: [])
    with pytest.raises(ValueError, match=r"check ids registered twice: \['zz.four'\]"):
        register("zz.four", "zz.four")(lambda: [])  # twice in one declaration
    assert [e.ids for e in checks._REGISTRY] == [("zz.one", "zz.two")]  # nothing half-added


def _declared_ids() -> dict[str, list[str]]:
    """Row ids of every ``@register(...)`` in the checks' source, read with ast (not through
    ``register``, whose own refusal is what is being tested): id -> modules declaring it."""
    out: dict[str, list[str]] = {}
    for path in sorted(Path(checks.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id == "register"
            ):
                for arg in node.args:
                    if isinstance(arg, ast.Starred):  # ids generated from a module table
                        ns = vars(importlib.import_module(f"servoforge.checks.{path.stem}"))
                        ids = list(eval(ast.unparse(arg.value), ns))
                    else:
                        ids = [arg.value]
                    for i in ids:
                        out.setdefault(i, []).append(f"{path.name}:{arg.lineno}")
    return out


def test_every_registered_id_is_unique_and_dotted():
    declared = _declared_ids()
    dups = {i: where for i, where in declared.items() if len(where) > 1}
    assert not dups, dups
    registered = [i for e in checks.collect() for i in e.ids]
    assert sorted(registered) == sorted(declared)  # every declaration is registered, once
    assert len(declared) > 100  # the scan found the rows (about 150 today)
    assert all(re.fullmatch(r"[a-z0-9]+(\.[A-Za-z0-9_.+-]+)+", i) for i in declared), [
        i for i in declared if "." not in i
    ]
