"""The Table 4.1 LuGre demonstration against the numbers the thesis states (Sec. 4.2.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from servoforge.design import lugre_demo as demo
from servoforge.models.paramset import load_preset


@pytest.fixture(scope="module")
def table41():
    ps = load_preset("lugre-table-4.1")
    return ps.friction, ps.rig


def test_constant_velocity_1_4_Nm(table41):
    fric, _ = table41
    cv = demo.constant_velocity(fric, v=1.0)
    # T_C + sigma2 v = 1.4; the bristle transient (tau ~ 1.5e-5 s) is long gone after 50 ms
    assert cv.steady_friction == pytest.approx(1.4, rel=1e-9)


def test_steady_curve_tells_the_sign_apart(table41):
    fric, _ = table41
    sc = demo.steady_curve(fric, n=9)
    assert sc.max_rel_error < 1e-8  # e^-40 transient + integrator rtol 1e-11
    assert sc.printed_max_rel_error > 0.5  # the printed (Ts + Tc) is far off at low speed


def test_breakaway_at_ts_and_printed_at_3_3(table41):
    fric, rig = table41
    ok = demo.break_away(fric, rig)
    assert ok.breakaway_torque == pytest.approx(fric.Ts, rel=2e-2)
    bad = demo.break_away(fric, rig, printed_eq46=True)
    assert bad.breakaway_torque == pytest.approx(3.3, abs=0.1)  # thesis notes: "about 3.3"


def test_breakaway_converges_to_ts_as_ramp_slows(table41):
    fric, rig = table41
    errs = [
        abs(demo.break_away(fric, rig, rate=r, t_end=2.0 / r).breakaway_torque - fric.Ts)
        for r in (1.0, 0.1)
    ]
    assert errs[1] < errs[0] / 2  # the finite-rate deficit shrinks with the rate


def test_micro_displacement(table41):
    fric, rig = table41
    m = demo.micro_displacement(fric, rig, peak=1.3)
    assert m.max_displacement < 1e-4
    assert np.max(np.abs(m.omega)) < 10 * fric.vs  # never breaks away
    assert m.held_displacement > 1.3 / 1e5  # at least the elastic deflection T / sigma0
    assert m.final_displacement < 0.9 * m.held_displacement  # springs back when released
    assert np.max(np.abs(m.theta_classical)) < 1e-9  # Karnopp classical model just sticks


def test_stiction_linearization(table41):
    fric, rig = table41
    w, z = demo.linearized_stiction(fric, rig)
    assert w == pytest.approx(math.sqrt(1e5), rel=1e-15)
    assert z == pytest.approx((math.sqrt(1e5) + 0.4) / (2 * math.sqrt(1e5)), rel=1e-15)
    st = demo.stiction_step(fric, rig, step=0.01)
    assert st.omega == pytest.approx(316.0, rel=2e-2)
    assert st.zeta == pytest.approx(0.50, rel=2e-2)
    # the fit must describe the response, not just land near the seed
    assert st.extra["rms_rel"] < 1e-2


def test_stiction_fit_follows_the_nonlinearity(table41):
    """A 10x larger step is more nonlinear: the fitted zeta drifts further from the formula."""
    fric, rig = table41
    small = demo.stiction_step(fric, rig, step=0.01)
    large = demo.stiction_step(fric, rig, step=0.1)
    assert abs(large.zeta / large.zeta_formula - 1) > abs(small.zeta / small.zeta_formula - 1)
