"""Nonlinear plant: its linearization against the coupling model, rest states, energy and
power balance in simulation, and the LuGre friction option against friction.lugre_function."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.models import coupling, plant
from servoforge.models.errors import ParameterError
from servoforge.models.friction import friction_vector, lugre_function
from servoforge.models.params import LuGreParams
from servoforge.models.paramset import load_preset


@pytest.fixture(scope="module")
def ps():
    return load_preset("thesis-2link")


@pytest.fixture(scope="module")
def ps_fr(ps):
    # A plausible small-servo friction (not from the thesis; only the structure is tested).
    fr = LuGreParams(Tc=0.02, Ts=0.03, sigma2=1e-4, vs=2.0, sigma0=20.0, sigma1=0.0)
    return ps.replace(friction_L=fr, friction_U=fr)


def test_state_names():
    assert plant.state_names()[:4] == ("theta_mL", "dtheta_mL", "theta_aL", "dtheta_aL")
    assert plant.state_names() == coupling.COUPLING_STATES
    assert plant.state_names("lugre")[-2:] == ("z_L", "z_U")
    with pytest.raises(
        ValueError, match=r"friction must be one of \(None, 'lugre'\), not 'coulomb'"
    ):
        plant.state_names("coulomb")


def test_linearization_without_gravity_is_the_coupling_model(ps):
    rng = np.random.default_rng(5)
    for pose in [(0.0, 0.0)] + [tuple(rng.uniform(-3, 3, 2)) for _ in range(4)]:
        A, B, x0, u0 = plant.linearize(ps, pose, gravity=False)
        cm = coupling.coupling_model(ps, pose, inertia="M")
        scale = np.max(np.abs(cm.A))
        # jacobian of M^-1 tau vs closed-form det/M entries: rounding of 1e5-sized entries.
        assert_allclose(A, cm.A, rtol=1e-12, atol=1e-12 * scale)
        assert_allclose(B, cm.B, rtol=1e-12)
        assert_allclose(u0, 0.0, atol=1e-15)


def test_equilibrium_holds_gravity(ps):
    x0, u0 = plant.equilibrium(ps, (0.3, 0.5))
    dx = np.array(plant.plant_function()(x0, u0, *plant.plant_args(ps))).ravel()
    # Accelerations of ~1e4-1e5 per unit twist cancel: residual at rounding level.
    assert_allclose(dx, 0.0, atol=1e-9)
    # Holding torque = G / N on each motor.
    from servoforge.models.arm import arm_functions, arm_vector

    G = np.array(arm_functions()["G"]([0.3, 0.5], arm_vector(ps.arm))).ravel()
    assert_allclose(u0, G / [ps.joint("L").N, ps.joint("U").N], rtol=1e-12)


def test_energy_conservation_and_power_balance(ps):
    args = plant.plant_args(ps)
    fe = plant.plant_energy_function()
    x0, _ = plant.equilibrium(ps, (0.4, 1.0))
    x0 = x0 + np.array([2.0, 50.0, 0.0, 1.0, -1.5, -40.0, 0.0, -1.0])
    t = np.linspace(0.0, 0.3, 61)
    for u in [(0.0, 0.0), (0.05, -0.03)]:
        xs = plant.simulate(ps, x0, t, u, rtol=1e-10, atol=1e-12)
        E = np.array([float(fe(x, *args)[0]) for x in xs])
        # Constant motor torques: work = u . (theta_m(t) - theta_m(0)) exactly.
        work = u[0] * (xs[:, 0] - x0[0]) + u[1] * (xs[:, 4] - x0[4])
        # rtol 1e-10 over ~600 steps on a ~60 J total: 1e-6 J is ~20x the expected drift.
        assert_allclose(E - E[0], work, atol=1e-6)
    assert np.ptp(xs[:, 2]) > 0.05  # it really moved


def test_lugre_option_adds_friction_on_the_motors(ps_fr):
    f0, f1 = plant.plant_function(), plant.plant_function("lugre")
    assert f1.name_in() == ["x", "u", "p_arm", "p_jL", "p_jU", "p_frL", "p_frU"]
    args0 = plant.plant_args(ps_fr)
    args1 = plant.plant_args(ps_fr, "lugre")
    lug = lugre_function()
    pfr = friction_vector(ps_fr["friction_L"])
    rng = np.random.default_rng(9)
    for _ in range(10):
        x = rng.normal(size=10) * [1, 2, 0.1, 1, 1, 2, 0.1, 1, 1e-3, 1e-3]
        u = rng.normal(size=2) * 0.1
        d0 = np.array(f0(x[:8], u, *args0)).ravel()
        d1 = np.array(f1(x, u, *args1)).ravel()
        for i, (iv, iz, J_m) in enumerate([(1, 8, 2.09e-5), (5, 9, 1.95e-5)]):
            dz, t_fr = (float(v) for v in lug(x[iz], x[iv], pfr))
            # Same expressions composed two ways: rounding of 1e3-1e5 sized accelerations.
            assert_allclose(d1[iv], d0[iv] - t_fr / J_m, rtol=1e-12, atol=1e-9)
            assert_allclose(d1[8 + i], dz, rtol=1e-12, atol=1e-15)
        same = [k for k in range(8) if k not in (1, 5)]
        assert_allclose(d1[same], d0[same], rtol=1e-14, atol=1e-12)


def test_lugre_plant_dissipates(ps_fr):
    # sigma1 = 0: E + sigma0 z^2/2 can only decrease (LuGre is passive then).
    x0 = np.zeros(10)
    x0[1], x0[5] = 30.0, -20.0
    t = np.linspace(0.0, 0.05, 101)
    xs = plant.simulate(ps_fr, x0, t, friction="lugre", gravity=False, rtol=1e-10, atol=1e-13)
    fe = plant.plant_energy_function()
    args = plant.plant_args(ps_fr, gravity=False)
    E = np.array([float(fe(x[:8], *args)[0]) + 0.5 * 20.0 * (x[8] ** 2 + x[9] ** 2) for x in xs])
    # Non-increasing up to integrator error (rtol 1e-10 of ~0.02 J).
    assert np.all(np.diff(E) < 1e-10)
    assert E[-1] < 0.9 * E[0]  # and friction really took energy out


def test_lugre_needs_friction_sections(ps):
    with pytest.raises(ParameterError, match="friction_L"):
        plant.plant_args(ps, "lugre")


def test_jacobian_matches_finite_differences(ps):
    # Independent second method for plant_jac at a moving, gravity-loaded state.
    f = plant.plant_function()
    args = plant.plant_args(ps)
    rng = np.random.default_rng(2)
    x = rng.normal(size=8)
    u = rng.normal(size=2) * 0.1
    A, B = (np.array(m) for m in plant.plant_jacobian_function()(x, u, *args))
    h = 1e-6
    A_fd = np.column_stack(
        [
            (np.array(f(x + h * e, u, *args)) - np.array(f(x - h * e, u, *args))).ravel() / (2 * h)
            for e in np.eye(8)
        ]
    )
    # Central differences: error ~ h^2 f''' plus rounding ~ eps |f| / h; entries up to 1e5.
    assert_allclose(A, A_fd, rtol=1e-6, atol=1e-4)
    assert B.shape == (8, 2) and math.isclose(B[1, 0], 1 / ps.joint("L").J_m)
