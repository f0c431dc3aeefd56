"""Perfect tracking control (Eqs. 2.30-2.32): symbolic derivation and closed-form responses."""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.testing import assert_allclose
from scipy import signal

from servoforge.design.ptc import (
    PTCConfig,
    PTCResult,
    derive_ptc,
    ptc_command,
    simulate_ptc,
    tracking_metrics,
)

PC = PTCConfig()


def _eval(expr, d, s, M=1.3, K1=400.0, K2=30.0):
    f = ca.Function("f", [d["s"], d["M"], d["K1"], d["K2"]], [expr])
    return float(f(s, M, K1, K2))


def test_eq_2_31_and_2_32_derived():
    d = derive_ptc()
    for s in (-3.0, 0.5, 7.0):
        M, K1, K2 = 1.3, 400.0, 30.0
        assert_allclose(
            _eval(d["closed_loop"], d, s), K1 / (s**2 + K2 * s + K1), rtol=1e-14
        )  # Eq. 2.31
        assert_allclose(
            _eval(d["ff_over_xref"], d, s), M * (s**2 + K2 * s), rtol=1e-14
        )  # Eq. 2.32: F_FF = M (s^2 + K2 s) X_ref
        assert_allclose(_eval(d["closed_loop_ff"], d, s), 1.0, rtol=1e-14)  # perfect tracking


def _parabola(n=800, a=3.0):
    t = np.arange(n) * PC.Ts
    return t, 0.5 * a * t**2, a * t, np.full(n, a)


def test_perfect_tracking_of_a_parabola_is_exact():
    # constant acceleration: the ZOH force M a is exact, so the error stays at rounding
    t, x, v, a = _parabola()
    res = simulate_ptc(t, x, v, a, PC)
    assert np.max(np.abs(res.error)) < 1e-15  # positions ~1e-2, rounding


def test_mass_error_steady_state_closed_form():
    # M_p e'' + M K2 e' + M K1 e = (M_p - M) a  ->  e_ss = (M_p - M) a / (M K1)
    t, x, v, a = _parabola(n=4000)
    cfg = PC.with_mass_error(0.2)
    res = simulate_ptc(t, x, v, a, cfg)
    e_ss = (cfg.M_plant - cfg.M) * 3.0 / (cfg.M * cfg.K1)
    assert_allclose(res.error[-1], e_ss, rtol=1e-6)  # settled: 0.5 s >> 1/(2 pi 30 Hz)


def test_feedback_only_matches_eq_2_31_step():
    n = 2000
    t = np.arange(n) * PC.Ts
    ref = np.ones(n)
    cfg = PTCConfig(feedforward=False, M_plant=1.1)
    res = simulate_ptc(t, np.r_[0.0, ref[1:]], 0 * ref, 0 * ref, cfg)
    # twin: ZOH plant from scipy's cont2discrete, closed with the same sampled law, dlsim
    Ad, Bd, *_ = signal.cont2discrete(
        (np.array([[0, 1], [0, 0]]), np.array([[0], [1 / cfg.M_plant]]), np.eye(2), 0), cfg.Ts
    )
    Kfb = cfg.M * np.array([[cfg.K1, cfg.K2]])
    Acl = Ad - Bd @ Kfb
    Bcl = Bd * cfg.M * cfg.K1
    _, y, _ = signal.dlsim((Acl, Bcl, np.eye(2), np.zeros((2, 1)), cfg.Ts), np.r_[0.0, ref[1:]])
    assert_allclose(res.x, y[:, 0], rtol=0, atol=1e-13)  # same linear recursion, rounding
    # and the continuous loop of Eq. 2.31 (with M_plant = M) to the discretization error
    cfg0 = PTCConfig(feedforward=False)
    res0 = simulate_ptc(t, np.r_[0.0, ref[1:]], 0 * ref, 0 * ref, cfg0)
    _, yc = signal.step(signal.TransferFunction([cfg0.K1], [1, cfg0.K2, cfg0.K1]), T=t)
    assert np.max(np.abs(res0.x - yc)) < 1e-2  # O(omega Ts) = 2.4 %; measured 0.6 %


def test_ptc_command_knots():
    X = ptc_command()
    assert X.size == 51
    assert X[0] == 0.0 and X[-1] == 0.05
    # Tsu = 2 ms: rest until sample 8 (16 ms), goal from sample 40 (80 ms), linear between
    assert_allclose(X[:9], 0.0, atol=0)
    assert_allclose(X[40:], 0.05, rtol=1e-15)
    assert_allclose(X[24], 0.025, rtol=1e-12)  # the ramp's midpoint, 48 ms; interp rounding
    assert np.all(np.diff(X) >= 0)


def _result(x_ref, x):
    t = np.arange(len(x)) * PC.Ts
    z = np.zeros(len(x))
    return PTCResult(t, np.asarray(x_ref, float), z, z, np.asarray(x, float), z, z)


def test_tracking_metrics_hand_worked():
    """A five-sample response worked by hand: errors x_ref - x = [0, 0.3, -0.4, 0.1, -0.05]."""
    res = _result([0, 0.5, 1, 1, 1], [0, 0.2, 1.4, 0.9, 1.05])
    m = tracking_metrics(res, 1.0, 2 * PC.Ts)
    expected = dict(
        max_abs_error=0.4,  # the largest error is negative
        rms_error=np.sqrt((0.09 + 0.16 + 0.01 + 0.0025) / 5),
        ref_overshoot=0.0,
        overshoot=0.4,  # after t_goal: x = [1.4, 0.9, 1.05]
        final_error=0.05,
    )
    assert set(m) == set(expected)
    for k, v in expected.items():
        assert_allclose(m[k], v, rtol=1e-12, atol=1e-15, err_msg=k)  # decimal inputs: rounding
    # a move downwards: overshoot is below the goal; before t_goal nothing counts
    down = _result([1, 0.5, 0, 0, 0], [1, -0.7, -0.2, 0.1, 0.0])
    m = tracking_metrics(down, 0.0, 2 * PC.Ts)
    assert_allclose(m["overshoot"], 0.2, rtol=1e-12)  # x = [-0.2, 0.1, 0.0] after t_goal
    assert m["ref_overshoot"] == 0.0 and m["final_error"] == 0.0
    assert_allclose(m["max_abs_error"], 1.2, rtol=1e-12)


def test_zoh_matched_feedforward_removes_half_sample_lag():
    # sampled a_ref(k) held over Ts lags by Ts/2; the mean acceleration over the sample does not
    from servoforge.design.interp import InterpConfig, interpolate

    r = interpolate(ptc_command(), InterpConfig())
    args = (r.t, r.x[:, 0], r.v[:, 0], r.a[:, 0])
    e_s = np.max(np.abs(simulate_ptc(*args, PC).error))
    e_a = np.max(np.abs(simulate_ptc(*args, PTCConfig(ff_accel="average")).error))
    vmax = np.max(np.abs(r.v[:, 0]))
    assert 0.3 * vmax * PC.Ts / 2 < e_s  # of the order of the half-sample lag v Ts/2
    assert e_a < e_s / 10
