"""LuGre friction compensation: the bristle update at 125 us, against the continuous model."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from servoforge.design.friction_comp import FrictionCompensation
from servoforge.models.friction import friction_vector, lugre_expr
from servoforge.models.paramset import load_preset

TS = 125e-6


def _ode_tick(prm):
    """CVODES over one tick of dz/dt (v held): the continuous model, tightly integrated."""
    z, v = ca.SX.sym("z"), ca.SX.sym("v")
    dz, _ = lugre_expr(z, v, ca.DM(friction_vector(prm)))
    opts = {"abstol": 1e-14, "reltol": 1e-12, "max_num_steps": 100000}
    return ca.integrator("zt", "cvodes", {"x": z, "p": v, "ode": dz}, 0, TS, opts)


def _run(fc, v):
    f = fc.function()
    z = np.array(fc.init_state()).ravel()
    zs, ts = [], []
    for vk in v:
        z, t = (np.array(o).ravel() for o in f(z, [vk, vk]))
        zs.append(z[0])
        ts.append(t[0])
    return np.array(zs), np.array(ts)


def test_stiff_table41_exact_update_is_stable_and_euler_is_not():
    prm = load_preset("lugre-table-4.1").friction  # sigma_0 = 1e5 N m/rad
    v = np.full(400, 1.0)  # a Ts = 1e5 * 1 / 1.0 * 125e-6 = 12.5 > 2
    z, t = _run(FrictionCompensation((prm, prm), TS), v)
    S = prm.Tc + (prm.Ts - prm.Tc) * np.exp(-((1.0 / prm.vs) ** 2))
    # steady state z = S/sigma_0, T = S + sigma_2 v (Eq. 4.7); monotone approach, no overshoot;
    # exp(-12.5)^400 has long vanished: only double rounding is left (1e-12)
    np.testing.assert_allclose(z[-1], S / prm.sigma0, rtol=1e-12)
    np.testing.assert_allclose(t[-1], S + prm.sigma2 * 1.0, rtol=1e-12)
    assert np.all(np.diff(z) >= 0) and np.all(z <= S / prm.sigma0 * (1 + 1e-12))
    with np.errstate(all="ignore"):
        ze, _ = _run(FrictionCompensation((prm, prm), TS, method="euler"), v)
    assert not np.all(np.isfinite(ze)) or np.max(np.abs(ze)) > 1e6 * S / prm.sigma0


def test_exact_for_constant_sigma0_against_cvodes():
    prm = load_preset("lugre-table-4.1").friction
    rng = np.random.default_rng(5)
    v = 0.02 * np.sin(np.arange(300) * 2 * np.pi / 150) + 1e-3 * rng.normal(size=300)
    z, _ = _run(FrictionCompensation((prm, None), TS), v)
    integ = _ode_tick(prm)
    zr, zc = [], 0.0
    for vk in v:
        zc = float(integ(x0=zc, p=vk)["xf"])
        zr.append(zc)
    scale = np.max(np.abs(zr))
    # exact up to CVODES: 1e-12 relative per tick, restarted 300 times (observed 1.8e-8)
    assert np.max(np.abs(z - zr)) <= 1e-7 * scale


def test_deflection_dependent_sigma0_axis_b_against_cvodes():
    prm = load_preset("axis-b").friction  # sigma_0(z) of Eq. 4.33
    v = 5.0 * np.sin(np.arange(800) * 2 * np.pi / 400)  # motor side, rad/s
    z, t = _run(FrictionCompensation((prm, prm), TS), v)
    integ = _ode_tick(prm)
    zr, zc = [], 0.0
    for vk in v:
        zc = float(integ(x0=zc, p=vk)["xf"])
        zr.append(zc)
    # sigma_0 at the predicted midpoint of each tick: observed 7.3e-4 of the deflection range
    # (1.5e-2 with sigma_0 frozen at the tick's start)
    assert np.max(np.abs(z - zr)) <= 2e-3 * np.max(np.abs(zr))


def test_none_axis_gives_zero():
    prm = load_preset("axis-b").friction
    z, t = _run(FrictionCompensation((None, prm), TS), np.full(5, 1.0))
    assert np.all(z == 0) and np.all(t == 0)
    with pytest.raises(ValueError, match="method"):
        FrictionCompensation((prm, prm), TS, method="rk4").function()


def test_compensation_in_closed_loop_with_a_lugre_plant(tmp_path):
    """The generated library with the compensation, on a plant whose motors have the axis-B
    LuGre friction: C equals its Python twin, and the model-following error drops."""
    from servoforge.codegen.verify import sil_friction

    fr = load_preset("axis-b").friction
    r = sil_friction(tmp_path, (fr, fr))
    assert r.double_rel <= 1e-9
    # observed RMS (load angle - FF model) L/U: 0.031/0.068 rad without, 0.014/0.032 with
    for without, with_ in zip(r.rms_without, r.rms_with, strict=True):
        assert with_ <= 0.7 * without


def test_shared_reciprocals_one_division_per_divisor_same_values():
    """LuGre's three divisions by S(v) per motor become one reciprocal: the compensation's
    values agree with the plain divisions to a few ulp (an ulp per quotient, through the
    exact step), and no non-constant divisor is divided by twice."""
    from collections import Counter

    import servoforge.design.friction_comp as fcm

    prm = load_preset("axis-b").friction
    fc = FrictionCompensation((prm, prm), TS)
    f = fc.function()
    with pytest.MonkeyPatch.context() as mp:  # the same function without the rewrite
        mp.setattr(fcm, "shared_reciprocals", lambda exprs: exprs)
        plain = fcm.friction_comp_function((prm, prm), TS)

    def divisors(fun):
        g = ca.Function("g", fun.sx_in(), fun.call(fun.sx_in()), {"cse": True})
        slot, const, n = {}, set(), Counter()
        for k in range(g.n_instructions()):
            op, i, o = g.instruction_id(k), g.instruction_input(k), g.instruction_output(k)
            if op == ca.OP_OUTPUT:
                continue
            if op == ca.OP_DIV and slot[i[1]] not in const:
                n[slot[i[1]]] += 1
            slot[o[0]] = k
            if op == ca.OP_CONST:
                const.add(k)
        return n

    assert max(divisors(plain).values()) == 3  # S(v): predictor, exact step, dz/dt in T_fr
    assert max(divisors(f).values()) == 1
    rng = np.random.default_rng(7)
    for _ in range(200):
        s = np.r_[rng.uniform(-2e-3, 2e-3, 2), rng.uniform(2, 7, 2)]
        vm = rng.uniform(-50, 50, 2) * rng.choice([1e-3, 1, 1], 2)
        for a, b in zip(f(s, vm), plain(s, vm), strict=True):
            # the reciprocal's ulp per quotient, amplified at most a few times by the step
            np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-14, atol=1e-18)
