"""MFC design (thesis Secs. 3.3-3.5): gains, controller Function, decoupling, closed loop."""

from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest

from servoforge.cli import main
from servoforge.design import mfc
from servoforge.design.mfc import analysis as mfc_analysis
from servoforge.design.mfc import gains as mfc_gains
from servoforge.design.mfc import simulation as mfc_sim
from servoforge.models.paramset import load_preset
from servoforge.models.plant import equilibrium


@pytest.fixture(scope="module")
def ps():
    return load_preset("thesis-2link")


@pytest.fixture(scope="module")
def design(ps):
    return mfc.design_mfc(ps)


@pytest.fixture(scope="module")
def ctrl(design):
    return mfc.discrete_controller(design, delay=1)


def test_ff_gains_table34_closed_form(design):
    """Eq. 3.48 with erratum 7, evaluated by hand for link L (J_a from M at the pose)."""
    ld = design.L
    w = 2 * math.pi * 8.0
    J_T = ld.J_m + ld.J_a / ld.N**2
    q = ld.J_m / (J_T * ld.K_c / ld.J_a)
    # rtol 1e-12: the solve is exact up to round-off
    np.testing.assert_allclose(
        [ld.K_PFF, ld.K_VFF, ld.K_a2FF, ld.K_a3FF],
        [w / 4, 4 * w**3 * q, (6 * w**2 - ld.omega_m) * q, 4 * w * q],
        rtol=1e-12,
    )


def test_observer_error_poles_fivefold(design):
    """Characteristic polynomial coefficients of A_o - l C equal those of (s + eta)^5."""
    for ld in design.links:
        A = np.array(
            ca.DM(mfc_gains.observer_error_matrix(ca.DM(list(ld.l)), ld.J_m, ld.K_c, ld.N, ld.J_a))
        )
        eta = 2 * math.pi * ld.f_gOB
        target = np.poly([-eta] * 5)
        got = np.array([float(v) for v in reversed(mfc_gains.char_poly_coeffs(ca.SX(A)))])
        c = np.r_[1.0, got]
        # rtol 1e-9: coefficients up to eta^5 ~ 1e14; double round-off in the expansion
        np.testing.assert_allclose(c, target, rtol=1e-9)


def test_discrete_observer_poles(design):
    Phi, _, Ld = mfc.discrete_observer(design.U, 125e-6)
    z0 = math.exp(-2 * math.pi * design.U.f_gOB * 125e-6)
    coeffs = np.poly(Phi - np.outer(Ld, np.eye(5)[0]))
    # 1e-9 absolute on coefficients of order 1..10: the characteristic polynomial is
    # well conditioned even though its 5-fold root is not
    np.testing.assert_allclose(coeffs, np.poly([z0] * 5), atol=1e-9)


def test_fb_gains(design):
    assert design.L.K_VFB == pytest.approx(2 * math.pi * 6.0, rel=1e-15)
    assert design.L.K_PFB == pytest.approx(design.L.K_VFB / 4, rel=1e-15)


#: Scalar operations a plain-arithmetic SX Function may hold (casadi_math.hpp op codes).
_SCALAR_OPS = {
    getattr(ca, f"OP_{n}")
    for n in (
        "CONST INPUT OUTPUT ASSIGN ADD SUB MUL DIV NEG TWICE SQ SQRT INV POW CONSTPOW EXP LOG "
        "SIN COS TAN TANH FABS SIGN FLOOR CEIL FMIN FMAX COPYSIGN LT LE EQ NE NOT AND OR "
        "IF_ELSE_ZERO ATAN2 HYPOT"
    ).split()
}


def test_step_interface(ctrl):
    st = ctrl.step
    assert st.name() == "mfc_step"
    assert st.name_in() == ["state", "theta_aref", "theta_m"]
    assert st.name_out() == ["next_state", "T_ref", "diag"]
    assert st.size1_in(0) == ctrl.n_state == st.size1_out(0)
    assert st.size1_out(2) == len(ctrl.diag_names)
    assert ctrl.init.name() == "mfc_init" and ctrl.init.name_in() == ["theta_m"]
    assert isinstance(st, ca.Function) and st.is_a("SXFunction")
    # no integrator or other Function call inside: every instruction is scalar arithmetic
    # (what the C export and the batch evaluator take), none is a call node
    ops = {st.instruction_id(k) for k in range(st.n_instructions())}
    assert ca.OP_CALL not in ops
    assert ops <= _SCALAR_OPS, sorted(ops - _SCALAR_OPS)


def test_bumpless_init(ps, design, ctrl):
    """At rest, init + step leaves the state unchanged and outputs the holding torque."""
    x0, u0 = equilibrium(ps, design.pose)
    th = [x0[0], x0[4]]
    s0 = np.array(ctrl.init(th)).ravel()
    s1, T, _ = ctrl.step(s0, list(design.pose), th)
    # 1e-9: the fixed-point init iterates to round-off; torques of ~0.1 N m
    np.testing.assert_allclose(np.array(T).ravel(), u0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(s1).ravel(), s0, rtol=1e-9, atol=1e-9)


def test_saturation_and_observer_fed_applied_torque(ps, design):
    """A huge reference saturates the torque; the observers then do not see the reference."""
    c = mfc.discrete_controller(design, delay=0)
    x0, _ = equilibrium(ps, design.pose)
    th = [x0[0], x0[4]]
    s0 = np.array(c.init(th)).ravel()
    far = np.array(design.pose) + 1.0
    s1a, Ta, _ = c.step(s0, far, th)
    s1b, Tb, _ = c.step(s0, far + 0.5, th)
    assert np.all(np.abs(np.array(Ta)) == pytest.approx(2.23, abs=0))
    obs = slice(8, 18)  # the two real observers
    # exact: with the limit active the applied torque, hence the observers, are identical
    np.testing.assert_array_equal(np.array(s1a)[obs], np.array(s1b)[obs])


def test_decoupling_offdiag_zero(design):
    """theta_arefU -> theta_aLFF is zero (linearized closed FF loop of the controller)."""
    f = mfc.ff_model_function(design)
    x = ca.SX.sym("x", 8)
    r = ca.SX.sym("r", 2)
    J = ca.Function("J", [x, r], [ca.jacobian(f(x, r)[0], x), ca.jacobian(f(x, r)[0], r)])
    c = mfc.discrete_controller(design)
    x0 = np.array(c.init(mfc_analysis.controller_rest_angles(c))).ravel()[:8]
    A, B = (np.array(v) for v in J(x0, list(design.pose)))
    for fk in (0.5, 5.0, 50.0):
        H = np.linalg.solve(2j * math.pi * fk * np.eye(8) - A, B)
        # 1e-12: exact decoupling, round-off only (diagonal entries are O(1))
        assert abs(H[2, 1]) < 1e-12 and abs(H[6, 0]) < 1e-12


def test_uncompensated_couples(ps):
    """The twin without T_refCFF is not decoupled (so the zero above is not trivial)."""
    d = mfc.design_mfc(ps, compensation=False)
    f = mfc.ff_model_function(d)
    x = ca.SX.sym("x", 8)
    r = ca.SX.sym("r", 2)
    J = ca.Function("J", [x, r], [ca.jacobian(f(x, r)[0], x), ca.jacobian(f(x, r)[0], r)])
    c = mfc.discrete_controller(d)
    x0 = np.array(c.init(mfc_analysis.controller_rest_angles(c))).ravel()[:8]
    A, B = (np.array(v) for v in J(x0, list(d.pose)))
    H = np.linalg.solve(2j * math.pi * 5.0 * np.eye(8) - A, B)
    assert abs(H[2, 1]) > 1e-3


def test_nominal_closed_loop_independent_and_stable(ctrl, ps):
    rho = mfc_analysis.spectral_radius(ps, ctrl)
    assert rho < 1.0
    nom = mfc_sim.run_case("nominal", opts=mfc_sim.SimOptions(duration=0.6))
    unc = mfc_sim.run_case("uncompensated", opts=mfc_sim.SimOptions(duration=0.6))
    for k in "LU":
        assert nom.metrics[k]["coupling_dev_rad"] < 0.1 * unc.metrics[k]["coupling_dev_rad"]
        assert nom.metrics[k]["peak_torque_Nm"] < 2.23


def test_rest_torque_chatter_recomputed_from_the_trace():
    """T_rest_std / T_rest_pp are the std and range of the applied torque over the last 0.2 s.

    Recomputed here from the returned torque trace with the window chosen by time (not by the
    metric's tick count); with ideal encoders the chatter vanishes (issue 18: 1.8e-7 N m),
    with the 17-bit encoders it is 1e-2 N m (a window over the whole run, move included,
    would be ~1 N m).
    """
    from dataclasses import replace

    chatter = {}
    for quantize in (True, False):
        opts = replace(mfc_sim.SimOptions(), quantize=quantize)
        r = mfc_sim.run_case("nominal", opts=opts, own_runs=False)
        t, T = r.both.t, r.both.T
        win = t > t[-1] - mfc_sim.T_REST_WINDOW + 0.5 * opts.Ts  # the last 0.2 s of ticks
        assert win.sum() == 1600  # 0.2 s at 125 us
        for i, k in enumerate("LU"):
            x = T[win, i]
            std = math.sqrt(sum((v - x.mean()) ** 2 for v in x) / x.size)
            m = r.metrics[k]
            # same samples, other summation order: rounding only
            np.testing.assert_allclose(m["T_rest_std"], std, rtol=1e-9, atol=1e-15)
            assert m["T_rest_pp"] == float(x.max() - x.min())
            assert m["T_rest_pp"] >= 2 * m["T_rest_std"]  # holds for any sample
            chatter[quantize, k] = m["T_rest_std"]
    for k in "LU":
        assert 1e-3 < chatter[True, k] < 0.1
        assert chatter[False, k] < 1e-6


def test_robustness_max_spectral_radius_over_20pct(ps, ctrl):
    """Over K_c and J_a errors of +-20 % (one-tick delay) the sampled loop is stable.

    Issue 18: max 0.99993 (at J_a -20 %, K_c +20 %), stable up to +21.2 % K_c. The maximum is
    recomputed from the eigenvalues of each grid point's closed-loop matrix.
    """
    e = [-0.2, 0.0, 0.2]
    grid = mfc_analysis.robustness_grid(ps, ctrl, e_K=e, e_J=e)
    eig_max = max(
        float(np.max(np.abs(np.linalg.eigvals(mfc_analysis.closed_loop_matrix(pl, ctrl)))))
        for pl in (mfc_analysis.scaled_plant(ps, k, j) for k in e for j in e)
    )
    assert grid.max_spectral_radius == eig_max
    assert 0.9999 < grid.max_spectral_radius < 1.0
    b = grid.bounds()
    assert b == {
        "e_K_min": -0.2,
        "e_K_max": 0.2,
        "n_K": 3,
        "e_J_min": -0.2,
        "e_J_max": 0.2,
        "n_J": 3,
    }


def test_cli_design_robustness_json_max_and_bounds(capsys):
    """``design --robustness --json``: the max and the bounds are those of the printed grid.

    The default grid (+-30 %, 13 x 13) reaches K_c +30 %, beyond the stability boundary at
    +21.2 %, so its maximum exceeds 1.
    """
    assert main(["design", "--robustness", "--json"]) == 0
    rob = json.loads(capsys.readouterr().out)["robustness"]
    assert rob["max_spectral_radius"] == max(max(row) for row in rob["spectral_radius"])
    assert rob["max_spectral_radius"] > 1.0
    assert rob["grid_bounds"] == {
        "e_K_min": min(rob["e_K"]),
        "e_K_max": max(rob["e_K"]),
        "n_K": len(rob["e_K"]),
        "e_J_min": min(rob["e_J"]),
        "e_J_max": max(rob["e_J"]),
        "n_J": len(rob["e_J"]),
    }
    assert (rob["grid_bounds"]["n_K"], rob["grid_bounds"]["n_J"]) == (13, 13)
    np.testing.assert_allclose(rob["grid_bounds"]["e_K_max"], 0.3, rtol=1e-15)  # linspace end


def test_literal_dc_is_unstable(ps):
    lit = mfc.discrete_controller(mfc.design_mfc(ps, dc_coupling_aware=False), delay=1)
    assert mfc_analysis.spectral_radius(ps, lit) > 1.0


def test_cli_design_json(capsys):
    assert main(["design", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["L"]["K_PFF"] == pytest.approx(2 * math.pi * 8 / 4, rel=1e-12)
    assert len(out["observer_discrete_L_d"]["U"]) == 5


def test_cli_design_plot_needs_robustness(tmp_path, capsys):
    assert main(["design", "--plot", str(tmp_path)]) == 2


def test_cli_simulate_mfc_json(capsys):
    assert main(["simulate", "mfc", "--case", "spring-error", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out[0]["case"] == "spring-error"
    assert out[0]["metrics"]["U"]["peak_torque_Nm"] < 2.23
    for k in "LU":  # the rest-chatter keys are in the JSON (their values: test above)
        m = out[0]["metrics"][k]
        assert 0 < 2 * m["T_rest_std"] <= m["T_rest_pp"] < 1.0


def test_cli_design_without_gains_is_a_user_error(tmp_path, capsys):
    """A parameter file without [gains] exits 2 with the field named, nothing written."""
    ps = load_preset("thesis-2link")
    data = ps.to_dict()
    data.pop("gains")
    f = tmp_path / "nogains.toml"
    f.write_text(type(ps).from_dict(data).to_toml())
    assert main(["design", "--params", str(f)]) == 2
    assert "gains" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nogains.toml"]


def test_cli_design_bad_Ts(capsys):
    assert main(["design", "--Ts", "-1"]) == 2


def test_sim_plant_rk4_is_fourth_order(ps):
    """The tick's fixed-step RK4 of the nonlinear plant converges at order 4 to CVODES."""
    from servoforge.models.plant import simulate

    f = mfc_sim._plant_rhs(ps)
    x0, u0 = equilibrium(ps, mfc.DEFAULT_POSE)
    x0 = x0 + np.r_[0, 50.0, 0, 0, 0, -40.0, 0, 0]  # motor speeds: excite the springs
    T = 0.01
    ref = simulate(ps, x0, [0.0, T], u0, rtol=1e-12, atol=1e-14)[-1]
    errs = []
    for n in (2, 4, 8):  # steps of 5, 2.5, 1.25 ms
        h, x = T / n, x0.copy()
        for _ in range(n):
            k1 = np.array(f(x, u0, [0, 0])).ravel()
            k2 = np.array(f(x + h / 2 * k1, u0, [0, 0])).ravel()
            k3 = np.array(f(x + h / 2 * k2, u0, [0, 0])).ravel()
            k4 = np.array(f(x + h * k3, u0, [0, 0])).ravel()
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        errs.append(np.max(np.abs(x[[2, 6]] - ref[[2, 6]])))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    # order 4 within 0.3 (the pre-asymptotic range at these steps)
    np.testing.assert_allclose(orders, 4.0, atol=0.3)
    assert errs[-1] < 1e-9  # 1.25 ms steps are already this accurate; the tick uses 31 us


def test_ff_derivatives_match_automatic_differentiation(design):
    """The FF law's hand-structured derivatives (M^-1 applied, not differentiated) against
    forward AD of the FF model's own vector field: ``y3 = d/dt y2`` and the decoupling
    torque from ``y4 = d/dt y3`` solved by CasADi, at seeded random FF states and torques."""
    from servoforge.design.mfc.feedforward import _ff_pieces

    x = ca.SX.sym("x", 8)
    r = ca.SX.sym("r", 2)
    ff = _ff_pieces(design, x, r)
    f_T, T = ff["f_T"], ff["T_sym"]
    y3 = ca.jtimes(ff["y2"], x, ca.substitute(f_T, T, ca.DM.zeros(2)))
    y4 = ca.jtimes(y3, x, f_T)
    c = ca.vertcat(*[ld.omega_a / (ld.J_m * ld.N) for ld in design.links])
    w_m = ca.vertcat(design.L.omega_m, design.U.omega_m)
    res = ca.substitute(y4, T, ff["T_ii"] + T) - (-w_m * ff["y2"] + c * ff["T_ii"])
    T_c = -ca.solve(ca.jacobian(res, T), ca.substitute(res, T, ca.DM.zeros(2)))
    F = ca.Function("F", [x, r], [ff["y3"], y3, ff["T_c"], T_c])
    rng = np.random.default_rng(17)
    for _ in range(20):
        q = rng.uniform(-2.0, 2.0, 2)
        xv = np.zeros(8)
        xv[[2, 6]] = q
        xv[[3, 7]] = rng.normal(0.0, 2.0, 2)  # load rates [rad/s]
        xv[[0, 4]] = [design.L.N, design.U.N] * (q + rng.normal(0.0, 1e-3, 2))  # twist ~mrad
        xv[[1, 5]] = [design.L.N, design.U.N] * rng.normal(0.0, 2.0, 2)
        y3h, y3a, tch, tca = (np.array(v).ravel() for v in F(xv, q + rng.normal(0, 0.1, 2)))
        # 1e-12 relative: the same derivatives in another order of ~300 flops (observed
        # <= 2e-14); a wrong term (one of M', M'', the gravity or Coriolis derivatives) is O(1)
        np.testing.assert_allclose(y3h, y3a, rtol=1e-12, atol=0)
        np.testing.assert_allclose(tch, tca, rtol=1e-12, atol=0)
