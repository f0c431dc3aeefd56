"""Each Sec. 4.3.4 step recovers known parameters from synthetic logs.

Oracles: logs built from closed forms in which a step's approximation holds exactly (then the
estimate must be exact up to the quadrature), logs where it does not (then the error must stay
inside the bound the neglected term gives), and independent twins (a dense-grid minimum, an
ODE solver for the step response, an explicit filter recursion).
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import filtfilt

from servoforge.identify.filters import backward_pass, fb_average, forward_pass
from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.identify.procedure import (
    coulomb_viscous_integral,
    fit_sigma0_z,
    sigma0_hysteresis,
    sigma0_z,
    sigma1_step,
    static_breakaway,
    step_response,
)
from servoforge.identify.stribeck import (
    MapPoint,
    fit_stribeck,
    min_friction_speed,
    stribeck_magnitude,
)

J, KC = 1.66e-6, 0.0192
TC, TS, S2, VS = 1.87e-2, 2.15e-2, 3.79e-4, 3.665


def _log(tmp_path, t, cols: dict, kind: str, *, counts=None, J_m=J, K_C=KC, extra=""):
    """Write an SI CSV (default format) and read it back through a manifest."""
    names = ["time", *cols]
    data = np.column_stack([t, *cols.values()])
    path = tmp_path / f"{kind}.csv"
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    cpr = "" if counts is None else f"counts_per_rev = {counts}"
    (tmp_path / "m.toml").write_text(
        textwrap.dedent(
            f"""
            [rig.r]
            {"" if J_m is None else f"J_m = {J_m!r}"}
            K_C = {K_C!r}
            rated_torque = 0.095
            {cpr}
            [[log]]
            files = ["{path.name}"]
            kind = "{kind}"
            rig = "r"
            {extra}
            """
        )
    )
    return read_log(load_manifest(tmp_path / "m.toml").logs[0])


# -- filters (Eqs. 4.27-4.29) ------------------------------------------------------------------
def test_forward_pass_is_the_recursion_of_eq_4_27():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(300)
    dt, tau = 1e-3, 0.01
    a = math.exp(-dt / tau)
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, x.size):
        y[k] = a * y[k - 1] + (1 - a) * x[k]
    # same arithmetic in a different order: rounding only
    np.testing.assert_allclose(forward_pass(x, dt, tau), y, rtol=0, atol=1e-13)
    yb = backward_pass(x, dt, tau)
    np.testing.assert_allclose(yb, forward_pass(x[::-1], dt, tau)[::-1], rtol=0, atol=0)


def test_fb_average_is_not_filtfilt_and_has_no_delay():
    dt, tau = 1e-3, 0.01
    a = math.exp(-dt / tau)
    t = np.arange(0, 2.0, dt)
    ramp = 3.0 * t
    avg = fb_average(ramp, dt, tau)
    inner = slice(300, -300)
    # a ramp: the forward pass lags by a/(1-a) samples, the backward leads by as much
    np.testing.assert_allclose(avg[inner], ramp[inner], rtol=0, atol=1e-9)  # rounding only
    # A sine: the parallel mean has the zero-phase gain Re H(e^jw), filtfilt's cascade |H|^2.
    f = 30.0
    x = np.sin(2 * math.pi * f * t)
    h = (1 - a) / (1 - a * np.exp(-1j * 2 * math.pi * f * dt))
    basis = np.column_stack([np.sin(2 * math.pi * f * t), np.cos(2 * math.pi * f * t)])[inner]
    g_fb = np.linalg.lstsq(basis, fb_average(x, dt, tau)[inner], rcond=None)[0]
    g_ff = np.linalg.lstsq(basis, filtfilt([1 - a], [1, -a], x)[inner], rcond=None)[0]
    # interior far from the ends (transients decay as a^300 ~ 1e-13): exact gains
    np.testing.assert_allclose(g_fb, [h.real, 0.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(g_ff, [abs(h) ** 2, 0.0], rtol=0, atol=1e-6)
    assert h.real - abs(h) ** 2 > 0.03  # 0.257 vs 0.220 at 30 Hz: not the same filter


# -- step 1: integral method -------------------------------------------------------------------
def _square_accel_run(stribeck: bool, dt=1e-3, W=13.0, T=0.6):
    """theta(t) from a sin^2 velocity bump after 0.1 s at rest; torque from Eq. 4.13."""
    t = np.arange(0.0, 1.0, dt)
    tp = np.clip(t - 0.1, 0.0, T)
    w = W * np.sin(math.pi * tp / T) ** 2
    th = W * (tp / 2 - T / (4 * math.pi) * np.sin(2 * math.pi * tp / T))
    acc = np.where((t > 0.1) & (t < 0.1 + T), W * math.pi / T * np.sin(2 * math.pi * tp / T), 0)
    fr = np.sign(w) * TC + S2 * w
    if stribeck:
        fr = np.sign(w) * (TC + (TS - TC) * np.exp(-((w / VS) ** 2))) + S2 * w
    return t, th, J * acc + KC * th + fr, W


def test_integral_method_exact_when_eq_4_18_holds(tmp_path):
    t, th, tq, _ = _square_accel_run(stribeck=False)
    r = coulomb_viscous_integral(
        _log(tmp_path, t, {"position": th, "torque": tq}, "position_square_accel")
    )
    # Eq. 4.18 holds exactly; left: trapezoid error O(dt^2) of smooth integrands and the
    # filtered velocity in J_m dv (J_m tiny) -> far below 1e-4
    assert r.Tc == pytest.approx(TC, rel=1e-4)
    assert r.sigma2 == pytest.approx(S2, rel=1e-3)
    assert r.three_point["Tc"] == pytest.approx(TC, rel=1e-3)  # Eqs. 4.23-4.26 exact too
    assert r.three_point["sigma2"] == pytest.approx(S2, rel=1e-2)
    assert r.direction == 1 and len(r.windows) > 100


def test_integral_method_bias_bounded_by_neglected_stribeck_term(tmp_path):
    t, th, tq, W = _square_accel_run(stribeck=True)
    r = coulomb_viscous_integral(
        _log(tmp_path, t, {"position": th, "torque": tq}, "position_square_accel")
    )
    # windows start at half the peak speed: the neglected term is at most (T_S-T_C)e^-(W/2vs)^2
    bound = (TS - TC) * math.exp(-((0.5 * W / VS) ** 2))
    assert 0 < r.Tc - TC <= bound
    neg = coulomb_viscous_integral(
        _log(tmp_path, t, {"position": -th, "torque": -tq}, "position_square_accel")
    )
    assert neg.direction == -1
    assert neg.Tc == pytest.approx(r.Tc, rel=1e-9)  # mirror image: same magnitudes
    assert neg.sigma2 == pytest.approx(r.sigma2, rel=1e-9)


def test_breakaway_reads_the_peak_friction(tmp_path):
    dt = 1e-3
    t = np.arange(0, 0.5, dt)
    rate = 0.1  # N m/s: slow loading
    tb = TS / rate
    t_b = 0.1 + tb
    th = np.where(t > t_b, 5.0 * (t - t_b) ** 2 * 20, 0.0)
    tq = np.where(t <= t_b, rate * np.clip(t - 0.1, 0, None), TC + KC * th)
    t = t[: int(0.45 / dt)]
    th, tq = th[: t.size], tq[: t.size]
    r = static_breakaway(_log(tmp_path, t, {"position": th, "torque": tq}, "position_square_accel"))
    # the causal 3-sample smoothing lags a ramp by a/(1-a) samples and the last sample before
    # the peak may be one period early: low by at most rate dt (1 + a/(1-a)), a = exp(-1/3)
    a = math.exp(-1 / 3)
    assert 0 <= TS - r.Ts <= rate * dt / (1 - a) * (1 + 1e-9)
    assert t_b < r.t_break < t_b + 0.05


# -- step 3: the map -----------------------------------------------------------------------------
def _map_points(noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    pts = []
    for rpm in (5, 10, 15, 20, 25, 30, 35, 40, 50, 60, 80, 100, 150, 200, 300):
        for sgn, tc, ts in ((1, TC, TS), (-1, 0.9 * TC, 0.9 * TS)):
            v = sgn * rpm * math.pi / 30
            T = sgn * stribeck_magnitude(v, tc, ts - tc, VS, S2) + noise * rng.standard_normal()
            pts.append(MapPoint("x", v, T, noise, 0.0, 500))
    return pts


def test_map_fit_exact_and_per_direction():
    f = fit_stribeck("m", _map_points())
    # exact data: only the optimizer's tolerance (1e-8 in cost) remains
    for d, tc, ts in ((f.pos, TC, TS), (f.neg, 0.9 * TC, 0.9 * TS)):
        assert d.Tc == pytest.approx(tc, rel=1e-5)
        assert d.Ts == pytest.approx(ts, rel=1e-5)
        assert d.vs == pytest.approx(VS, rel=1e-4)
        assert d.sigma2 == pytest.approx(S2, rel=1e-4)
        assert d.vs_identified
    assert f.asymmetry == pytest.approx(0.05 * TC, rel=1e-4)
    p = f.params()
    assert p.Tc_neg == pytest.approx(0.9 * TC, rel=1e-5)


def test_map_fit_with_noise_within_its_uncertainty():
    f = fit_stribeck("m", _map_points(noise=5e-5, seed=3))
    d = f.pos
    # the linearized standard errors must cover the truth (5 sigma: a wrong covariance fails)
    assert abs(d.Tc - TC) < 5 * d.stderr["Tc"]
    assert abs(d.sigma2 - S2) < 5 * d.stderr["sigma2"]
    assert abs(d.vs - VS) < 5 * d.stderr["vs"]


def test_min_friction_speed_against_dense_grid():
    s = np.linspace(0.01, 30, 300001)
    y = stribeck_magnitude(s, TC, TS - TC, VS, S2)
    ref = s[np.argmin(y)]
    # grid spacing 1e-4 rad/s
    assert min_friction_speed(TC, TS - TC, VS, S2) == pytest.approx(ref, abs=2e-4)
    assert min_friction_speed(TC, 0.0, VS, S2) is None  # no dip


def test_map_without_stribeck_dip_is_flagged():
    pts = [MapPoint("x", v, TC + S2 * v, 0, 0, 100) for v in np.linspace(0.5, 30, 12)]
    f = fit_stribeck("flat", pts)
    assert not f.pos.vs_identified and f.pos.notes


# -- step 4: sigma_0 ------------------------------------------------------------------------------
def test_sigma0_exact_for_a_linear_spring(tmp_path):
    dt, f0, s0 = 1e-3, 2.0, 5.0
    t = np.arange(0, 1.5, dt)
    tq = 0.0095 * np.sin(2 * math.pi * f0 * t)
    th = tq / (s0 + KC)  # presliding as a pure spring, z = theta: Eq. 4.31 holds exactly
    for extra in ("frequency = 2.0", ""):  # declared, or found by the FFT
        h = sigma0_hysteresis(
            _log(tmp_path, t, {"position": th, "torque": tq}, "sine_torque", extra=extra)
        )
        # sampled extremes of a 2 Hz sine at 1 kHz: cos(pi f dt) error ~ 2e-5
        assert h.sigma0_spring == pytest.approx(s0, rel=1e-4)
        assert h.sigma0 == pytest.approx(s0 + KC, rel=1e-4)
        assert not h.sliding


def test_sigma0_z_fit_recovers_eq_4_33():
    z = np.array([2e-4, 8e-4, 1.5e-3, 2.5e-3, 4e-3, 7e-3, 1.2e-2])
    fit = fit_sigma0_z(z, sigma0_z(z, 2.06, 4.4, 0.004))
    # exact data, 3 parameters, 7 points: optimizer tolerance only
    np.testing.assert_allclose([fit.k1, fit.k2, fit.k3], [2.06, 4.4, 0.004], rtol=1e-5)


# -- step 5: sigma_1 -------------------------------------------------------------------------------
def test_step_response_closed_form_matches_ode():
    for Jx, c, k in ((J, 0.06, 5.0), (1e-3, 0.02, 5.0), (1e-4, 2 * math.sqrt(5e-4), 5.0)):
        t = np.linspace(0, 0.05, 400)
        sol = solve_ivp(
            lambda _t, x, c=c, k=k, Jx=Jx: [x[1], (0.01 - c * x[1] - k * x[0]) / Jx],
            (0, 0.05),
            [0, 0],
            t_eval=t,
            method="Radau",
            rtol=1e-10,
            atol=1e-14,
        )
        # independent integrator at rtol 1e-10 vs closed form (critical case by perturbation)
        np.testing.assert_allclose(step_response(t, 0.01, Jx, c, k), sol.y[0], rtol=0, atol=1e-9)


@pytest.mark.parametrize(("Jx", "sigma1"), [(J, 0.06), (2e-4, 0.004)])  # over-, under-damped
def test_sigma1_from_exact_second_order_response(tmp_path, Jx, sigma1):
    dt, s0, amp = 125e-6, 5.0, 0.0095
    t = np.arange(0, 0.1, dt)
    ts = 5e-3
    th = step_response(t - ts, amp, Jx, sigma1 + S2, s0 + KC)
    tq = np.where(t >= ts, amp, 0.0)
    r = sigma1_step(
        _log(tmp_path, t, {"position": th, "torque": tq}, "step_torque", J_m=Jx), sigma2=S2
    )
    # the model is exact; the step instant is fitted within its sample: rtol 1e-3
    assert r.sigma1 == pytest.approx(sigma1, rel=1e-3)
    assert r.sigma0 == pytest.approx(s0, rel=1e-4)
    zeta = (sigma1 + S2) / (2 * math.sqrt((s0 + KC) * Jx))
    assert r.zeta == pytest.approx(zeta, rel=1e-3)


def test_steps_that_need_j_m_say_so(tmp_path):
    from servoforge.models.errors import InputError

    t = np.arange(0, 0.1, 1e-3)
    lg = _log(tmp_path, t, {"position": np.sin(t), "torque": np.cos(t)}, "step_torque", J_m=None)
    with pytest.raises(InputError, match="J_m"):
        sigma1_step(lg, sigma2=S2)
