"""Friction models against closed forms and identities (Eqs. 4.1-4.7, 4.33, Karnopp)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from servoforge.models import friction as fr
from servoforge.models.errors import ParameterError
from servoforge.models.params import LuGreParams, StribeckParams
from servoforge.models.paramset import load_preset

RNG = np.random.default_rng(20261212)


def _stribeck_numpy(v, tc, ts, s2, vs, off=0.0):
    return np.sign(v) * (tc + (ts - tc) * np.exp(-((v / vs) ** 2))) + s2 * v + off


def test_vector_layout():
    p = load_preset("lugre-table-4.1").friction
    vec = fr.friction_vector(p)
    assert vec.shape == (len(fr.FRICTION_P),)
    named = dict(zip(fr.FRICTION_P, vec, strict=True))
    assert named["k1"] == 1e5 and named["k2"] == 0.0  # constant sigma0 as k1
    assert named["Tc_neg"] == named["Tc"]  # symmetric: negative side filled in


def test_stribeck_closed_form_both_directions():
    p = StribeckParams(
        Tc=0.5,
        Ts=0.8,
        sigma2=0.01,
        vs=2.0,
        offset=0.05,
        Tc_neg=0.4,
        Ts_neg=0.9,
        sigma2_neg=0.02,
        vs_neg=1.0,
    )
    f = fr.stribeck_function()
    v = RNG.uniform(-10, 10, 200)
    got = np.array(f(ca.DM(v).T, fr.friction_vector(p))).ravel()
    want = np.where(
        v >= 0,
        _stribeck_numpy(v, 0.5, 0.8, 0.01, 2.0, 0.05),
        _stribeck_numpy(v, 0.4, 0.9, 0.02, 1.0, 0.05),
    )
    assert_allclose(got, want, rtol=1e-14, atol=1e-15)  # same formula: rounding only


def test_classical_models_4_1_and_4_2():
    p = fr.friction_vector(StribeckParams(Tc=1.0, Ts=1.5, sigma2=0.4, vs=1e-3))
    f41, f42 = fr.coulomb_viscous_function(), fr.static_coulomb_viscous_function()
    assert float(f41(2.0, p)) == pytest.approx(1.8, abs=1e-15)
    assert float(f41(-2.0, p)) == pytest.approx(-1.8, abs=1e-15)
    assert float(f42(0.0, p)) == 1.5  # T_S at rest
    assert float(f42(-2.0, p)) == pytest.approx(-1.8, abs=1e-15)


@pytest.mark.parametrize("preset", ["lugre-table-4.1", "axis-b"])
def test_lugre_steady_state_is_stribeck(preset):
    """dz/dt = 0 at the steady deflection and the friction there equals Eq. 4.7.

    For sigma0(z) (axis-b) the steady deflection solves sigma0(z) z = S(v), found by brentq
    independently of the model code.
    """
    par = load_preset(preset).friction
    p = fr.friction_vector(par)
    lugre, strib = fr.lugre_function(), fr.stribeck_function()
    for v in par.vs * np.array([-30.0, -1.0, -0.1, 0.1, 0.5, 1.0, 3.0, 100.0]):
        tc, ts = par.Tc, par.Ts
        s = tc + (ts - tc) * np.exp(-((v / par.vs) ** 2))
        z_ss = np.sign(v) * brentq(
            lambda z, s=s: par.sigma0_at(z) * z - s,
            0.0,
            10.0 * s / par.k1 if par.deflection_dependent else 2 * s / par.sigma0,
            xtol=1e-300,
            rtol=1e-15,
        )
        dz, t_fr = lugre(z_ss, v, p)
        assert abs(float(dz)) <= 1e-12 * abs(v)  # brentq's rtol 1e-15 on z, times sigma0/S
        assert float(t_fr) == pytest.approx(float(strib(v, p)), rel=1e-12)


def test_lugre_matches_hand_formula():
    """Eq. 4.4-4.6 (corrected) at random states against a numpy transcription."""
    par = load_preset("axis-b").friction
    p = fr.friction_vector(par)
    lugre = fr.lugre_function()
    for _ in range(50):
        z, v = RNG.uniform(-0.01, 0.01), RNG.uniform(-10, 10)
        s0 = par.k1 + par.k2 * np.exp(-((z / par.k3) ** 2))
        s = par.Tc + (par.Ts - par.Tc) * np.exp(-((v / par.vs) ** 2))
        dz = v - abs(v) * s0 * z / s
        t = s0 * z + par.sigma1 * dz + par.sigma2 * v
        got = lugre(z, v, p)
        assert_allclose([float(got[0]), float(got[1])], [dz, t], rtol=1e-12, atol=1e-15)


def test_printed_eq46_differs_only_by_the_sign():
    par = load_preset("lugre-table-4.1").friction
    p = fr.friction_vector(par)
    v = par.vs
    printed = float(fr.lugre_steady_state_function(printed_eq46=True)(v, p))
    # (Ts + Tc) instead of (Ts - Tc): the exponential term grows by 2 Tc exp(-1).
    corrected = float(fr.lugre_steady_state_function()(v, p))
    assert printed - corrected == pytest.approx(2 * par.Tc * np.exp(-1.0), rel=1e-12)


def test_karnopp_sticks_and_breaks_away():
    p = fr.friction_vector(StribeckParams(Tc=1.0, Ts=1.5, sigma2=0.4, vs=1e-3))
    k = fr.karnopp_function()
    dv = 1e-6
    assert float(k(0.0, 1.2, p, dv)) == 1.2  # stick: friction balances the torque
    assert float(k(5e-7, -1.2, p, dv)) == -1.2
    assert float(k(0.0, 2.0, p, dv)) == 1.5  # beyond T_S: saturates, body accelerates
    assert float(k(0.5, 0.0, p, dv)) == pytest.approx(1.2, abs=1e-12)  # slip: Eq. 4.3


def test_sigma0_param_validation():
    with pytest.raises(
        ParameterError, match=r"^field 'friction\.k1': sigma0\(0\) = k1 \+ k2 must be positive$"
    ) as e:
        LuGreParams(Tc=1, Ts=1.5, sigma2=0, vs=1, sigma1=0, k1=0.0, k2=0.0, k3=1.0)
    assert e.value.field == "friction.k1"  # located: the CLI names the field
