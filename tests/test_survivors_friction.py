"""Oracles for two friction mutations that survived ``check`` and the suite (issue 20):
the offset's sign in T_fr (models/friction.py) and the compensation torque at the old bristle
state (design/friction_comp.py)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.design.friction_comp import friction_comp_function
from servoforge.models import friction as fr
from servoforge.models.params import LuGreParams
from servoforge.models.paramset import load_preset

#: a one-way torque [N m] on the axis (a load weight or a spring preload: the same sign in
#: both directions of motion), carried by the friction model as its ``offset``
ONE_WAY = 4.0e-3
#: axis B's friction (preset axis-b: sigma0(z) of Eq. 4.33) with the one-way torque
AXIS_B = LuGreParams(
    Tc=0.0187, Ts=0.0215, sigma2=3.79e-4, vs=3.67, sigma1=0.06, k1=2.06, k2=4.4, k3=0.004,
    offset=ONE_WAY,
)  # fmt: skip


def _lugre_constant_speed(p: np.ndarray, v: float) -> float:
    """Torque logged at constant speed ``v`` on a free link (J a = 0: motor torque =
    friction): the bristle ODE of the model integrated from rest (z = 0) by CVODES until the
    bristle has settled, then T_fr at that state."""
    z, vs = ca.SX.sym("z"), ca.SX.sym("v")
    dz, _ = fr.lugre_expr(z, vs, ca.DM(p))
    ode = ca.integrator("bristle", "cvodes", {"x": z, "p": vs, "ode": dz}, 0.0, 2.0,
                        {"abstol": 1e-14, "reltol": 1e-12})  # fmt: skip
    z_end = float(ode(x0=0.0, p=v)["xf"])
    return float(fr.lugre_function()(z_end, v, p)[1])


def _smooth() -> ca.Function:
    v, p = ca.SX.sym("v"), ca.SX.sym("p", len(fr.FRICTION_P))
    return ca.Function("smooth", [v, p], [fr.stribeck_smooth_expr(v, p, 1e-3)])


_STEADY = {
    "stribeck (Eq. 4.3)": lambda p, v: float(fr.stribeck_function()(v, p)),
    "coulomb-viscous (Eq. 4.1)": lambda p, v: float(fr.coulomb_viscous_function()(v, p)),
    "static (Eq. 4.2)": lambda p, v: float(fr.static_coulomb_viscous_function()(v, p)),
    "smooth stribeck": lambda p, v: float(_smooth()(v, p)),
    "lugre steady": lambda p, v: float(fr.lugre_steady_state_function()(v, p)),
    "lugre ODE": _lugre_constant_speed,
    "karnopp slip": lambda p, v: float(fr.karnopp_function()(v, 0.0, p, 1e-6)),
}


@pytest.mark.parametrize("model", list(_STEADY))
def test_one_way_torque_is_the_mean_of_a_constant_speed_pair(model):
    """Runs at +v and -v: the direction-dependent friction cancels in their mean, which is
    the one-way torque (its sign included); half their difference is the Stribeck curve
    S(v) + sigma2 v, closed form. 50 rpm and 5 rpm (below v_s) of axis B."""
    p = fr.friction_vector(AXIS_B)
    f = _STEADY[model]
    for v in (5.24, 0.524):
        up, down = f(p, v), f(p, -v)
        # the same arithmetic on values of ~2e-2 N m: round-off (the ODE: its tolerance)
        assert_allclose((up + down) / 2, ONE_WAY, rtol=1e-9, atol=1e-12)
        if model == "coulomb-viscous (Eq. 4.1)" or model == "static (Eq. 4.2)":
            level = AXIS_B.Tc + AXIS_B.sigma2 * v
        else:
            s = AXIS_B.Tc + (AXIS_B.Ts - AXIS_B.Tc) * np.exp(-((v / AXIS_B.vs) ** 2))
            level = s + AXIS_B.sigma2 * v
        assert_allclose((up - down) / 2, level, rtol=1e-9, atol=1e-12)
    if model == "static (Eq. 4.2)":  # at rest Eq. 4.2 reports T_S, plus the one-way torque
        assert_allclose(f(p, 0.0), AXIS_B.Ts + ONE_WAY, rtol=1e-15)


def test_karnopp_stick_holds_the_one_way_torque():
    """At rest the friction balances the other torques up to T_S around the one-way torque:
    with no applied torque it holds exactly the one-way torque (the axis does not move)."""
    p = fr.friction_vector(AXIS_B)
    k = fr.karnopp_function()
    assert float(k(0.0, ONE_WAY, p, 1e-3)) == ONE_WAY
    # break-away on either side at T_S beyond it
    assert_allclose(float(k(0.0, 1.0, p, 1e-3)), AXIS_B.Ts + ONE_WAY, rtol=1e-15)
    assert_allclose(float(k(0.0, -1.0, p, 1e-3)), -AXIS_B.Ts + ONE_WAY, rtol=1e-15)


def _cvodes_tick(p: np.ndarray, Ts: float):
    """One servo tick of the LuGre bristle ODE (sigma0(z) and all) with v held (ZOH),
    integrated by CVODES at tight tolerances: z_k -> z_{k+1}."""
    z, v = ca.SX.sym("z"), ca.SX.sym("v")
    dz, _ = fr.lugre_expr(z, v, ca.DM(p))
    return ca.integrator("tick", "cvodes", {"x": z, "p": v, "ode": dz}, 0.0, Ts,
                         {"abstol": 1e-16, "reltol": 1e-13})  # fmt: skip


#: commanded motor speeds per tick, in units of the speed whose bristle time constant is
#: 8 ticks (a Ts = 1/8 at z = 0): a start, a reversal, a stop, a faster start
_SPEEDS = np.r_[np.full(12, 1.0), np.full(12, -2.0), np.full(8, 0.0), np.full(8, 5.0)]
#: the same at most at a Ts = 1/8: on axis B's sigma_0(z) the frozen-sigma_0 step is
#: accurate only there (at 5 units, 16 rad/s, its local error reaches 24 % of T_S for two
#: ticks where sigma_0(z) z is flat: a limit of the method, not of this test)
_SLOW = np.r_[np.full(12, 1.0), np.full(12, -1.0), np.full(8, 0.0)]


@pytest.mark.parametrize(
    ("preset", "speeds", "tol"),
    [
        # constant sigma_0: the exact step is the ODE's exact solution: CVODES' tolerance
        ("lugre-table-4.1", _SPEEDS, 1e-8),
        # sigma_0(z): sigma_0 frozen at the midpoint predictor over the tick, a local error
        # of third order in a Ts; measured 9e-4 of T_S at most on this sequence
        ("axis-b", _SLOW, 1e-2),
    ],
    ids=["constant-sigma0", "sigma0-z"],
)
def test_compensation_torque_is_lugre_at_the_updated_state(preset, speeds, tol):
    """Each tick, from the compensation's own bristle state z_k: its T_comp is
    T_fr(z(t_k + Ts), v_k) of the LuGre ODE integrated over the tick by CVODES; T_fr at the
    old state z_k is not (the difference is sigma_0 (z_k+1 - z_k), first order in a Ts)."""
    prm = load_preset(preset).friction
    p = fr.friction_vector(prm)
    Ts = 125e-6
    comp = friction_comp_function((prm, None), Ts)
    tick = _cvodes_tick(p, Ts)
    lug = fr.lugre_function()
    s0 = float(fr.sigma0_expr(0.0, ca.DM(p)))
    x = np.r_[0.0, 0.0, s0, 0.0]
    # a = |v| sigma_0 / S(v), the bristle's rate (module docstring of friction_comp) = 1/(8 Ts)
    v_unit = prm.Ts / (8 * Ts * s0)
    err_z, err_t, old_t = [], [], []
    for v in v_unit * speeds:
        z_k = x[0]
        z_ode = float(tick(x0=z_k, p=v)["xf"])
        xn, tc = comp(x, [v, 0.0])
        x = np.array(xn).ravel()
        t_ode = float(lug(z_ode, v, p)[1])
        err_z.append(abs(x[0] - z_ode))
        err_t.append(abs(float(tc[0]) - t_ode))
        old_t.append(abs(float(lug(z_k, v, p)[1]) - t_ode))
    scale = prm.Ts  # torques of order T_S
    assert max(err_t) <= tol * scale, max(err_t) / scale
    assert max(err_z) * s0 <= tol * scale  # the state itself, as a torque
    # the oracle tells the two states apart by far more than the tolerance
    assert max(old_t) > 10 * tol * scale
