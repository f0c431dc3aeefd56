"""Cubic-spline baselines: scipy CubicSpline checked against an independent B-spline route."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.interpolate import make_interp_spline

from servoforge.design.interp import InterpConfig
from servoforge.design.interp_study import compare_methods, demo_points
from servoforge.design.spline import spline_interpolate, spline_sample_function

CFG = InterpConfig()


def _points():
    rng = np.random.default_rng(5)
    return np.cumsum(rng.normal(scale=1e-3, size=(12, 2)), axis=0)


@pytest.mark.parametrize("bc", ["not-a-knot", "clamped"])
def test_spline_matches_bspline_twin(bc):
    X = _points()
    res = spline_interpolate(X, CFG, bc=bc)
    tk = np.arange(X.shape[0]) * CFG.Tsu
    bct = None if bc == "not-a-knot" else ([(1, np.zeros(2))], [(1, np.zeros(2))])
    twin = make_interp_spline(tk, X, k=3, bc_type=bct)
    for nu, got in enumerate((res.x, res.v, res.a)):
        want = twin(res.t, nu)
        scale = np.abs(want).max()
        assert_allclose(got, want, rtol=0, atol=1e-10 * scale)  # two banded solves, rounding


def test_spline_passes_points_and_end_conditions():
    X = _points()
    res = spline_interpolate(X, CFG, bc="clamped", hold=5)
    assert_allclose(res.x[res.point_index], X, rtol=0, atol=1e-17)  # interpolates exactly
    assert_allclose(res.v[0], 0.0, atol=1e-15)  # clamped: zero end velocity (1e-3/2e-3 scale)
    assert_allclose(res.v[res.point_index[-1]], 0.0, atol=1e-15)
    assert np.all(res.x[-5:] == X[-1]) and np.all(res.v[-5:] == 0)
    assert res.latency == pytest.approx(11 * CFG.Tsu, rel=1e-15)  # needs all 12 points first
    nak = spline_interpolate(X, CFG, bc="not-a-knot")
    # not-a-knot: the third derivative is continuous at the second knot
    cs = nak.spline
    eps = 1e-9
    assert_allclose(cs(CFG.Tsu - eps, 3), cs(CFG.Tsu + eps, 3), rtol=1e-6)  # one cubic piece


def test_spline_keeps_overshoot_of_held_goal():
    # Figs. 2.8-2.9: the rest rule removes the successive method's overshoot; the spline keeps it
    for name in ("ramp-rest", "step-rest"):
        out = compare_methods(demo_points(name), rest_rule=True)
        assert out["successive"][1].overshoot <= 1e-15
        for key in ("spline-not-a-knot", "spline-clamped"):
            assert out[key][1].overshoot > 1e-3 * 0.05


def test_spline_sample_function_is_a_cubic():
    f = spline_sample_function()
    c = np.array([1.0, -2.0, 0.5, 3.0])
    x, v, a = (float(q) for q in f(c, 0.3))
    p = np.polynomial.Polynomial(c)
    assert_allclose([x, v, a], [p(0.3), p.deriv()(0.3), p.deriv(2)(0.3)], rtol=1e-15)


def test_bad_boundary_rejected():
    with pytest.raises(ValueError, match="bc"):
        spline_interpolate([0.0, 1.0, 2.0], CFG, bc="natural-ish")
