"""The notation and unit errata rows give their verdicts for the stated reasons."""

from __future__ import annotations

import pytest

from servoforge.checks import run_checks


@pytest.fixture(scope="module")
def rows():
    ids = ("arm.eq3.17-theta_gL", "units.table4.7-KV")
    return {r.id: r for rid in ids for r in run_checks(rid) if r.id == rid}


def test_theta_gl_is_a_reading_not_an_erratum(rows):
    r = rows["arm.eq3.17-theta_gL"]
    # Fig. 3.4 is lost: theta_gL = theta_aL is a reading, so the row is a NOTE
    assert r.verdict == "NOTE" and r.erratum is None
    assert "reading" in r.detail and "Table 3.1" not in r.detail + r.statement
    # the model's G_L reproduces Eq. 3.23 to rounding; the literal reading does not
    read, literal = (float(p.split(":")[1]) for p in r.value.split(";"))
    assert read < 1e-12 and literal > 1.0


def test_kv_unit(rows):
    """Worked by hand: J_m [kg m^2] K_V [1/s] K_P [1/s] rad is kg m^2 s^-2 = N m, and so is
    J_m K_V omega [rad/s]; with the printed K_V [s] both terms are kg m^2, two powers of s off."""
    r = rows["units.table4.7-KV"]
    assert r.verdict == "ERRATUM" and r.erratum == "9"
    assert r.expected == 0.0 and r.value == 0.0  # integer exponents: exact
    assert r.printed == "K_V in [s]: exponents off by 2"
    assert "J_m [kg m^2], speed [rad/s], torque [N m]" in r.detail
