"""The preset rows fail on a mistyped value and on an undocumented reading of a table."""

from __future__ import annotations

import dataclasses

import pytest

from servoforge.checks import presets as rows
from servoforge.models.paramset import load_preset


def _row(monkeypatch, ps, rid="presets.2link.table3.3"):
    monkeypatch.setattr(rows, "load_preset", lambda name: ps)
    spec = next(t for t in rows._TABLES if t[0] == rid)
    return rows._table_row(*spec)


def test_bundled_presets_pass():
    got = rows._presets()
    assert got and all(r.verdict == "PASS" for r in got), [r.id for r in got if r.verdict != "PASS"]


def test_a_mistyped_value_fails_and_is_named(monkeypatch):
    ps = load_preset("thesis-2link")
    bad = ps.replace(arm=dataclasses.replace(ps.arm, m_U=3.30))
    r = _row(monkeypatch, bad)
    assert r.verdict == "FAIL"
    assert r.value == pytest.approx(0.1, rel=1e-12)  # 3.30 vs 3.00
    assert "arm.m_U = 3.3" in r.detail


def test_a_reading_the_preset_does_not_document_fails(monkeypatch):
    ps = load_preset("thesis-2link")
    meta = dict(ps.meta)
    meta["sources"] = [s for s in meta["sources"] if "erratum 1" not in s]
    meta["assumptions"] = [s for s in meta["assumptions"] if "erratum 1" not in s]
    r = _row(monkeypatch, dataclasses.replace(ps, meta=meta))
    assert r.verdict == "FAIL" and "does not cite 'erratum 1'" in r.detail
