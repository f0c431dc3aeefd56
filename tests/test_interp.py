"""Successive 3-point interpolation (thesis Ch. 2): derivation, policies, start/end/rest."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad
from scipy.special import beta

from servoforge.design.interp import (
    InterpConfig,
    basic_function_integral_coeffs,
    build_stream,
    derive_segment,
    interpolate,
    point_commands,
    segment_shape,
)
from servoforge.design.interp_study import compare_methods, demo_points, demo_rest_flags

CFG = InterpConfig()  # Table 2.1: Tsu = 2 ms, Ts = 125 us, 2N = 4


def _seg_fn(N):
    d = derive_segment(N)
    syms = [d[k] for k in ("t", "Tsu", "X0", "V0", "U0", "X1", "V1", "U1")]
    return d, ca.Function("seg", syms, [d["X_T"], d["V_T"], d["a_T"]])


# --- the basic function and its normalization -------------------------------------------------


def test_eq_2_7_coefficients_exact():
    # Eq. 2.7 prints 630 int f dt = 70 t^9 - 315 T t^8 + 540 T^2 t^7 - 420 T^3 t^6 + 126 T^4 t^5
    c = 630 * basic_function_integral_coeffs(2, 1.0)
    assert_allclose(c, [0, 0, 0, 0, 0, 126, -420, 540, -315, 70], rtol=0, atol=1e-12)  # rationals
    T = 2e-3
    cT = 630 * basic_function_integral_coeffs(2, T)
    expect = np.array([126 * T**4, -420 * T**3, 540 * T**2, -315 * T, 70.0])
    assert_allclose(cT[5:], expect, rtol=1e-14, atol=0)  # homogeneous scaling, rounding only
    assert_allclose(np.polyval(cT[::-1], T), T**9, rtol=1e-12)  # 630/Tsu^9 normalizes


@pytest.mark.parametrize("N", [1, 2, 3, 4])
def test_normalization_is_beta_function(N):
    # int_0^1 t^2N (t-1)^2N dt = B(2N+1, 2N+1) = (2N)!^2/(4N+1)!: closed form vs derivation
    sh = segment_shape(N)
    assert_allclose(sh.norm, beta(2 * N + 1, 2 * N + 1), rtol=1e-13)  # float of a rational
    assert sh.degree == 4 * N + 3


@pytest.mark.parametrize("N", [1, 2, 3])
def test_binomial_expansion_matches_casadi_poly_coeff(N):
    # CasADi's own coefficient extraction of the product form is an independent route
    t = ca.SX.sym("t")
    f = t ** (2 * N) * (t - 0.7) ** (2 * N)
    pc = np.array(ca.evalf(ca.poly_coeff(f, t))).ravel()[::-1]
    d = derive_segment(N)
    ours = ca.substitute(ca.vertcat(*ca.poly_coeff(d["f"], d["t"]).nz), d["Tsu"], ca.SX(0.7))
    assert_allclose(np.array(ca.evalf(ours)).ravel()[::-1], pc, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("N", [1, 2, 3])
def test_exact_shape_equals_symbolic_derivation(N):
    # segment_shape runs the derivation in Fractions; derive_segment in SX: same map
    d = derive_segment(N)
    w = ca.vertcat(d["X1"], d["V0"], d["U0"], d["V1"], d["U1"])
    c = ca.substitute(ca.vertcat(*d["X_T_coeffs"]), ca.vertcat(d["Tsu"], d["X0"]), ca.DM([1, 0]))
    J = np.array(ca.evalf(ca.jacobian(c, w)))[1:]
    M = segment_shape(N).matrix
    assert_allclose(J, M, rtol=1e-9, atol=1e-9 * np.abs(M).max())  # SX evaluation: float noise


# --- policies: end conditions and non-interaction --------------------------------------------


@pytest.mark.parametrize("N", [1, 2, 3])
def test_segment_hits_start_and_end_commands(N):
    rng = np.random.default_rng(N)
    _, f = _seg_fn(N)
    T = 2e-3
    for _ in range(5):
        X0, X1 = rng.normal(size=2)
        V0, V1 = rng.normal(size=2) / T
        U0, U1 = rng.normal(size=2) / T**2
        s = [float(v) for v in f(0.0, T, X0, V0, U0, X1, V1, U1)]
        e = [float(v) for v in f(T, T, X0, V0, U0, X1, V1, U1)]
        # rtol: a degree-11 polynomial of O(1) terms, evaluated in double
        assert_allclose(s, [X0, V0, U0], rtol=1e-12, atol=0)  # t = 0: only the constant terms
        # at Tsu: O(1) terms up to degree 4N+3 with Tsu^k scalings, summed in double
        for got, want, scale in zip(e, [X1, V1, U1], [1, 1 / T, 1 / T**2], strict=True):
            assert abs(got - want) <= 1e-8 * scale  # N = 3: coefficients ~1e4, 1e-12 each


def test_corrections_do_not_disturb_each_other():
    # Section 2.3.1: a_v, V_x, a_x (and their counterparts) are zero at t = 0 and t = Tsu
    d = derive_segment(2)
    args = [d[k] for k in ("Tsu", "X0", "V0", "U0", "X1", "V1", "U1")]
    f = ca.Function("c", [d["t"], *args], [d["a_v"], d["V_x"], d["a_x"], d["U_delta"]])
    vals = [0.002, 0.3, -20.0, 5e3, 0.7, 40.0, -1e4]
    for t in (0.0, 0.002):
        a_v, V_x, a_x, dU = (float(q) for q in f(t, *vals))
        assert abs(a_v) < 1e-6 and abs(V_x) < 1e-9 and abs(a_x) < 1e-3  # O(1e-16 x scale)
    # U_delta reaches the full acceleration step at Tsu (Eq. 2.9 with 2.8)
    assert_allclose(float(f(0.002, *vals)[3]), vals[6] - vals[3], rtol=1e-12)


def test_velocity_and_acceleration_are_derivatives_of_position():
    d = derive_segment(2)
    t = d["t"]
    dx = ca.jacobian(d["X_T"], t)
    dv = ca.jacobian(d["V_T"], t)
    args = [d[k] for k in ("Tsu", "X0", "V0", "U0", "X1", "V1", "U1")]
    f = ca.Function("d", [t, *args], [dx - d["V_T"], dv - d["a_T"], d["V_T"], d["a_T"]])
    for tv in (0.0003, 0.001, 0.0017):
        r1, r2, v, a = (float(q) for q in f(tv, 0.002, 0.1, 3.0, -400.0, 0.2, 5.0, 900.0))
        assert abs(r1) <= 1e-9 * max(1, abs(v)) and abs(r2) <= 1e-9 * max(1, abs(a))  # identity


def test_against_quadrature_twin():
    # Independent twin: B, int B, int int B by scipy quad (Cauchy's repeated-integral formula),
    # then Eqs. 2.8-2.25 evaluated numerically; compared with the streaming output sample-wise
    T, n = CFG.Tsu, CFG.n
    X = np.array([0.0, 0.3, 0.1, 0.8, 1.1, 0.9])
    P, V, U = point_commands(X, replace(CFG, auto_rest=False))
    res = interpolate(X, replace(CFG, auto_rest=False))
    f = lambda s: s**4 * (s - T) ** 4  # noqa: E731
    I = quad(f, 0, T, epsabs=0, epsrel=1e-13)[0]

    def Bk(t, k):  # k-fold integral of B from 0 to t
        g = lambda s: (t - s) ** k / math.factorial(k) * f(s)  # noqa: E731
        return quad(g, 0, t, epsabs=0, epsrel=1e-13)[0] / I

    B1T, B2T = Bk(T, 1), Bk(T, 2)
    seg = 3  # segment P[3] -> P[4], played after update 4
    x0, v0, u0, x1, v1, u1 = (
        P[seg, 0],
        V[seg, 0],
        U[seg, 0],
        P[seg + 1, 0],
        V[seg + 1, 0],
        U[seg + 1, 0],
    )
    dU = u1 - u0
    Verr = v1 - (v0 + u0 * T + dU * B1T)
    Xerr = x1 - (x0 + v0 * T + u0 * T**2 / 2 + dU * B2T) - Verr * B1T
    for i in (1, 5, 8, 13):
        t = i * T / n
        x = x0 + v0 * t + u0 * t**2 / 2 + dU * Bk(t, 2) + Verr * Bk(t, 1) + Xerr * Bk(t, 0)
        m = (seg + 1) * n + i
        assert_allclose(res.x[m, 0], x, rtol=0, atol=1e-12)  # quad at 1e-13 relative


# --- whole sequences --------------------------------------------------------------------------


@pytest.mark.parametrize("N", [2, 3])
def test_passes_every_point_and_is_continuous(N):
    cfg = replace(CFG, N=N, auto_rest=False)
    rng = np.random.default_rng(11)
    X = np.cumsum(rng.normal(scale=1e-3, size=(20, 2)), axis=0)
    res = interpolate(X, cfg)
    assert_allclose(res.x[res.point_index[1:]], X[1:], rtol=0, atol=1e-15)  # rounding of 1e-3
    assert_allclose(res.x[: cfg.n + 1], np.repeat(X[:1], cfg.n + 1, 0), rtol=0, atol=0)
    fs = build_stream(cfg, 2)
    st = fs.init(X[0])
    for k in range(1, X.shape[0]):
        new = fs.update(st, X[k], [0, 0], 0)
        end_prev = [np.array(q) for q in fs.sample(st, cfg.n)] + [
            np.array(fs.sample_jerk(st, cfg.n))
        ]
        start = [np.array(q) for q in fs.sample(new, 0)] + [np.array(fs.sample_jerk(new, 0))]
        scale = [1e-3, 1e-3 / cfg.Tsu, 1e-3 / cfg.Tsu**2, 1e-3 / cfg.Tsu**3]
        # Horner sums of terms up to deg^3 max|M| times the scale, each rounded to ~eps
        sh = segment_shape(N)
        tol = 4 * np.finfo(float).eps * sh.degree**3 * np.abs(sh.matrix).max()
        for a, b, s in zip(end_prev, start, scale, strict=True):
            assert_allclose(a, b, rtol=0, atol=tol * s)  # x, v, a, jerk continuous
        st = new


def test_jerk_is_discontinuous_for_2N_equal_2():
    # the claim "jerk continuous for 2N >= 4" is sharp: with 2N = 2 the jerk jumps
    cfg = replace(CFG, N=1, auto_rest=False)
    fs = build_stream(cfg)
    st = fs.init([0.0])
    st = fs.update(st, [1e-3], [0], 0)
    new = fs.update(st, [3e-3], [0], 0)
    assert abs(float(fs.sample_jerk(st, cfg.n)) - float(fs.sample_jerk(new, 0))) > 1.0


def test_jerk_output_is_derivative_of_acceleration():
    res = interpolate(demo_points("random"), CFG)
    da = np.gradient(res.a[:, 0], CFG.Ts)
    inner = slice(5, -5)
    scale = np.abs(res.j[:, 0]).max()
    assert np.max(np.abs(da[inner] - res.j[inner, 0])) < 0.05 * scale  # 2nd-order FD error


def test_ramp_and_parabola_exact_away_from_ends():
    T, n = CFG.Tsu, CFG.n
    cfg = replace(CFG, auto_rest=False)
    for kind, X in (("ramp", 1e-3 * np.arange(12.0)), ("par", 1e-3 * np.arange(12.0) ** 2)):
        res = interpolate(X, cfg)
        ta = res.t_aligned / T  # aligned: X(j) at ta = j
        exact = 1e-3 * ta if kind == "ramp" else 1e-3 * ta**2
        mid = (ta >= 2) & (ta <= 10)  # segments whose 3-point windows are all real points
        assert np.max(np.abs(res.x[mid, 0] - exact[mid])) < 1e-15 * 121  # rounding only
        ends = (ta > 0) & (ta < 1)  # start processing: not the line
        assert np.max(np.abs(res.x[ends, 0] - exact[ends])) > 1e-5
    assert n == 16


def test_start_processing_and_constant_delay():
    X = np.array([0.0, 1.0, 2.0, 4.0, 4.0])
    res = interpolate(X, CFG)
    n = CFG.n
    assert np.all(res.x[: n + 1, 0] == 0.0)  # held until X(1) arrives at Tsu
    assert res.x[n + 1, 0] > 0.0  # motion begins in the very next servo sample
    assert_allclose(res.x[2 * n, 0], 0.25, rtol=0, atol=1e-15)  # X_new(1) = X0 + (X1 - X0)/4
    for j in range(1, len(X)):  # X(j) is passed at (j + 2) Tsu: delay 2 Tsu for every point
        assert_allclose(res.x[(j + 2) * n, 0], X[j], rtol=0, atol=1e-14)
    assert CFG.delay == pytest.approx(4e-3, rel=1e-15)


def test_printed_eq_2_26_is_not_translation_invariant():
    X = np.array([0.0, 1.0, 2.0, 3.0, 3.0])
    c = 10.0
    good = replace(CFG, start="corrected")
    bad = replace(CFG, start="printed")
    r0, r1 = interpolate(X, good), interpolate(X + c, good)
    assert_allclose(r1.x - c, r0.x, rtol=0, atol=1e-13)  # shift-invariant, rounding of 10
    p0, p1 = interpolate(X, bad), interpolate(X + c, bad)
    assert_allclose(p0.x, r0.x, rtol=0, atol=0)  # with X(0) = 0 both formulas coincide
    assert np.max(np.abs(p1.x - c - p0.x)) > 1.0  # shifted: the printed one jumps by ~c/4


def test_end_holds_last_point_at_rest():
    X = np.array([0.0, 1.0, 3.0, 4.5])
    for auto in (True, False):
        res = interpolate(X, replace(CFG, auto_rest=auto), hold=10)
        tail = slice(-11, None)
        assert np.all(res.x[tail, 0] == 4.5)
        assert np.all(res.v[tail, 0] == 0.0) and np.all(res.a[tail, 0] == 0.0)


def test_rest_rule_removes_overshoot_of_thesis_cases():
    for name in ("ramp-rest", "step-rest"):
        X = demo_points(name)
        before = compare_methods(X, rest_rule=False)["successive"][1]
        after = compare_methods(X, rest_rule=True)["successive"][1]
        assert before.overshoot > 1e-2 * 0.05  # Fig. 2.8: conspicuous overshoot
        assert after.overshoot <= 1e-15  # Fig. 2.9: gone (to rounding)


def test_auto_rest_equals_known_rest_flags_on_thesis_cases():
    for name in ("ramp-rest", "step-rest"):
        X = demo_points(name)
        flags = demo_rest_flags(X)
        a = interpolate(X, CFG)
        b = interpolate(X, replace(CFG, auto_rest=False), rest=flags)
        assert_allclose(a.x, b.x, rtol=0, atol=0)


def test_overshoot_possible_in_general():
    # issue example: 0, 1, 2, 2.9, 3, 3, 3 peaks at about 3.02 even with the rest rule
    res = interpolate([0, 1, 2, 2.9, 3, 3, 3], CFG)
    assert 3.015 < res.x.max() < 3.025


def test_axes_are_independent_columns():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(8, 3))
    X[-2:] = X[-1]
    both = interpolate(X, CFG)
    for k in range(3):
        one = interpolate(X[:, k], CFG)
        assert_allclose(both.x[:, k], one.x[:, 0], rtol=0, atol=0)
        assert_allclose(both.a[:, k], one.a[:, 0], rtol=0, atol=0)


def test_point_commands_twin_matches_stream_state():
    X = demo_points("random")
    P, V, U = point_commands(X, CFG)
    fs = build_stream(CFG)
    st = fs.init([X[0]])
    for k in range(1, len(X)):
        st = fs.update(st, [X[k]], [0], 0)
        S = np.array(st)
        assert_allclose(S[0, 3:5], [V[k, 0], U[k, 0]], rtol=1e-12, atol=1e-9)  # Eqs. 2.2-2.3


def test_config_validation():
    with pytest.raises(ValueError, match="integer"):
        InterpConfig(Tsu=2e-3, Ts=3e-4)
    with pytest.raises(ValueError, match=r"N must be a natural number \(>= 1\), got 0"):
        InterpConfig(N=0)
    with pytest.raises(ValueError, match="start must be 'corrected' or 'printed', got 'other'"):
        InterpConfig(start="other")
    with pytest.raises(ValueError, match="at least 2"):
        interpolate([1.0])
    assert InterpConfig(Tsu=1e-3, Ts=1e-4).n == 10


def test_batch_equals_step_by_step_stream():
    # the batch (mapaccum + map) runs the same Functions as a servo would, one call at a time
    X = np.array([[0.0, 1.0], [0.4, 1.0], [0.5, 0.7], [0.5, 0.2], [0.9, 0.2]])
    rest = np.zeros_like(X)
    rest[2, 0] = 1
    res = interpolate(X, CFG, rest=rest, hold=3)
    fs = build_stream(CFG, 2)
    st = fs.init(X[0])
    rows = [np.array(fs.sample(st, i)[0]).ravel() for i in range(CFG.n)]
    for k in range(1, len(X) + 3):
        end = 1 if k >= len(X) else 0
        st = fs.update(st, X[min(k, len(X) - 1)], rest[min(k, len(X) - 1)], end)
        count = CFG.n if k < len(X) + 2 else 4
        rows += [
            np.array(fs.sample(st, i if count == CFG.n else 0)[0]).ravel() for i in range(count)
        ]
    assert_allclose(res.x, np.array(rows), rtol=0, atol=0)  # identical arithmetic


def test_ramp_between_rest_times_exact_away_from_its_ends():
    X = 1e-3 * np.r_[0.0, 0.0, np.arange(11.0), 10.0, 10.0]
    res = interpolate(X, CFG)  # rest rule on: both held ends are rest points
    ta = res.t_aligned / CFG.Tsu
    line = 1e-3 * (ta - 2)
    mid = (ta >= 3) & (ta <= 11)
    assert np.max(np.abs(res.x[mid, 0] - line[mid])) < 1e-16 * 100  # rounding of 1e-2 m
    assert np.max(res.x[:, 0]) <= 1e-2  # no overshoot of the held goal
    assert np.min(res.x[:, 0]) >= 0.0  # nor below the held start
