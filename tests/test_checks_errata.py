"""The notation and unit errata rows give their verdicts for the stated reasons."""

from __future__ import annotations

import pytest

from servoforge.checks import run_checks


@pytest.fixture(scope="module")
def rows():
    ids = ("arm.eq3.17-theta_gL", "units.table4.7-KV", "pd.eq4.37-stiffness")
    return {r.id: r for rid in ids for r in run_checks(rid) if r.id == rid}


def test_theta_gl_is_an_erratum(rows):
    r = rows["arm.eq3.17-theta_gL"]
    assert r.verdict == "ERRATUM" and r.erratum.startswith("11")
    assert r.value < 1e-12  # theta_aL reproduces Eq. 3.23 to rounding
    assert "deviation" in r.printed


def test_kv_unit_and_pd_stiffness(rows):
    assert rows["units.table4.7-KV"].verdict == "ERRATUM"
    # J_m K_V K_P with the axis-b J_m and Table 4.7's gains
    assert rows["pd.eq4.37-stiffness"].value == pytest.approx(1.66e-6 * 160 * 40, rel=1e-12)
