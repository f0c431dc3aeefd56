"""The CVODES wrapper against closed-form solutions, including restarts at breaks."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.models.integrate import integrate_ode


def test_harmonic_oscillator():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    w = ca.SX.sym("w")
    f = ca.Function("osc", [x, u, w], [ca.vertcat(x[1], -(w**2) * x[0] + u)])
    t = np.linspace(0, 5, 101)
    got = integrate_ode(f, [1.0, 0.0], t, u=0.0, params=[3.0], rtol=1e-11, atol=1e-13)
    # global error of BDF at rtol 1e-11 over 15 periods' worth of phase stays below 1e-8
    assert_allclose(got[:, 0], np.cos(3 * t), atol=1e-8, rtol=0)
    assert_allclose(got[:, 1], -3 * np.sin(3 * t), atol=3e-8, rtol=0)


def test_breaks_and_time_dependent_input():
    x = ca.SX.sym("x")
    u = ca.SX.sym("u")
    f = ca.Function("int", [x, u], [u])
    t = np.linspace(0, 2, 41)
    step = integrate_ode(f, [0.0], t, u=lambda s: ca.if_else(s < 1.0, 0.0, 1.0), breaks=[1.0])
    assert_allclose(step[:, 0], np.maximum(t - 1.0, 0.0), atol=1e-9, rtol=0)  # exact ramp
    ramp = integrate_ode(f, [0.0], t, u=lambda s: s)
    assert_allclose(ramp[:, 0], t**2 / 2, atol=1e-9, rtol=0)


def test_rejects_bad_grid():
    f = ca.Function("f", [ca.SX.sym("x")], [ca.SX(0)])
    with pytest.raises(ValueError, match="strictly increasing"):
        integrate_ode(f, [0.0], [0.0, 0.0])


def test_rk4_is_fourth_order_on_the_harmonic_oscillator():
    # x'' = -x from (1, 0): closed form (cos t, -sin t). Halving h must divide the error at
    # t = 1 by 2^4 = 16; 14..18 allows the higher-order terms at these step sizes.
    from servoforge.models.integrate import rk4

    def f(x):
        return ca.vertcat(x[1], -x[0])

    exact = np.array([np.cos(1.0), -np.sin(1.0)])
    errs = []
    for n in (10, 20, 40):
        x = np.array(rk4(f, ca.DM([1.0, 0.0]), 1.0 / n, n)).ravel()
        errs.append(np.linalg.norm(x - exact))
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(14.0 < r < 18.0 for r in ratios), ratios
    # symbolic and numeric use give the same arithmetic (the SX graph evaluated = the DM loop)
    xs = ca.SX.sym("x", 2)
    g = ca.Function("g", [xs], [rk4(f, xs, 0.05, 20)])
    np.testing.assert_array_equal(
        np.array(g([1.0, 0.0])).ravel(), np.array(rk4(f, ca.DM([1.0, 0.0]), 0.05, 20)).ravel()
    )
