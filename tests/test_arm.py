"""Arm model (Sec. 3.2.1) and the expression printer: oracles are the closed form of Eq. 3.23,
the Cartesian-kinematics twin of the energies, the passivity identity and exact algebra."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.models import arm, printer
from servoforge.models.paramset import load_preset


def test_parameter_vector_order_follows_armparams():
    ps = load_preset("thesis-2link")
    p = arm.arm_vector(ps.arm)
    assert arm.ARM_P[:2] == ("m_L", "m_U")
    assert p[arm.ARM_P.index("l_gU")] == 0.30
    assert p[arm.ARM_P.index("g")] == 9.81


def test_lagrange_equals_corrected_eq323(arm_samples):
    f = arm.arm_functions()
    for q, dq, p, _ in arm_samples:
        M3, h3, G3 = arm.closed_form_eq323(q, dq, p)
        # Same exact algebra evaluated two ways: only rounding differs (a few ulps of O(1)).
        assert_allclose(np.array(f["M"](q, p)), M3, rtol=1e-12, atol=1e-13)
        assert_allclose(np.array(f["Cdq"](q, dq, p)).ravel(), h3, rtol=1e-12, atol=1e-12)
        assert_allclose(np.array(f["G"](q, p)).ravel(), G3, rtol=1e-12, atol=1e-12)


def test_joint_energy_form_equals_cartesian_kinematics(arm_samples):
    qs, dqs, ps = arm.arm_symbols()
    fj = ca.Function("kj", [qs, dqs, ps], list(arm.energies(qs, dqs, ps)))
    fc = ca.Function("kc", [qs, dqs, ps], list(arm.energies(qs, dqs, ps, form="cartesian")))
    for q, dq, p, _ in arm_samples:
        # Law of cosines vs differentiated positions: identical up to rounding.
        assert_allclose(
            np.array(fj(q, dq, p), float), np.array(fc(q, dq, p), float), rtol=1e-12, atol=1e-12
        )
    with pytest.raises(ValueError, match="form must be 'joint' or 'cartesian', not 'polar'"):
        arm.energies(qs, dqs, ps, form="polar")


def test_passivity_and_lagrange_split(arm_samples):
    e = arm.arm_expressions()
    N = ca.jtimes(e.M, e.q, e.dq) - 2 * e.C
    fN = ca.Function("N", [e.q, e.dq, e.p], [N + N.T, e.n - e.Cdq - e.G])
    for q, dq, p, _ in arm_samples:
        skew, split = (np.array(v) for v in fN(q, dq, p))
        # Exact identities; terms are O(10) N m, rounding O(1e-14).
        assert_allclose(skew, 0.0, atol=1e-12)
        assert_allclose(split, 0.0, atol=1e-12)


def test_forward_dynamics_inverts_inverse_dynamics(arm_samples):
    f = arm.arm_functions()
    rng = np.random.default_rng(7)
    for q, dq, p, _ in arm_samples[:20]:
        ddq = rng.uniform(-10, 10, 2)
        tau = f["tau"](q, dq, ddq, p)
        # A 2x2 solve of a well-conditioned M: relative error ~ cond(M) eps.
        assert_allclose(np.array(f["fd"](q, dq, tau, p)).ravel(), ddq, rtol=1e-9, atol=1e-9)


def test_mass_matrix_thesis_values_at_zero():
    p = arm.arm_vector(load_preset("thesis-2link").arm)
    M = np.array(arm.arm_functions()["M"]([0.0, 0.0], p))
    # Hand values from Table 3.3: 2.34*0.19^2 + 3*(0.25+0.3)^2 etc.; exact to rounding.
    assert_allclose(M, [[0.991974, 0.495], [0.495, 0.27]], rtol=1e-12)


def test_printed_eq316_gives_a_different_m_ll():
    p = arm.arm_vector(load_preset("thesis-2link").arm)
    M = arm.printed_eq316_mass_matrix([0.0, 0.0], p)
    # m_L l_gL instead of m_L l_gL^2: 0.991974 - 2.34*0.0361 + 2.34*0.19
    assert_allclose(M[0, 0], 0.991974 - 2.34 * 0.0361 + 2.34 * 0.19, rtol=1e-12)


def test_rigid_arm_energy_conserved():
    ps = load_preset("thesis-2link")
    p = arm.arm_vector(ps.arm)
    f = arm.arm_functions()
    x = ca.SX.sym("x", 4)
    integ = ca.integrator(
        "t",
        "cvodes",
        {"x": x, "ode": f["rhs"](x, ca.DM.zeros(2), p)},
        0.0,
        list(np.linspace(0.1, 2.0, 20)),
        {"reltol": 1e-10, "abstol": 1e-12},
    )
    x0 = np.array([0.4, 1.0, 2.0, -1.0])
    xs = np.array(integ(x0=x0)["xf"]).T
    E = np.array([float(sum(f["energy"](xx[:2], xx[2:], p))) for xx in xs])
    E0 = float(sum(f["energy"](x0[:2], x0[2:], p)))
    # About 3000 steps at rtol 1e-10: accumulated error well below 1e-6 of the ~40 J scale.
    assert_allclose(E, E0, atol=1e-6 * 40)
    # And the motion is not trivial.
    assert np.ptp(xs[:, 0]) > 0.5


# -- printer ---------------------------------------------------------------------------
ORDER = ["m_L", "m_U", "g", "l_L", "l_U", "l_gL", "l_gU", "I_L", "I_U"]
LATE = ["theta_aL", "theta_aU", "dtheta_aL", "dtheta_aU"]


def test_printer_centripetal_term_reads_like_a_textbook():
    e = arm.arm_expressions(named=True)
    s = printer.format_expr(e.Cdq[1], order=ORDER, late=LATE)
    assert s == "m_U l_L l_gU sin(theta_aU) dtheta_aL^2"
    s = printer.format_expr(e.Cdq[0], order=ORDER, late=LATE, factor=True)
    assert s == "-m_U l_L l_gU sin(theta_aU) dtheta_aU (2 dtheta_aL + dtheta_aU)"
    tex = printer.format_expr(e.Cdq[1], "latex", order=ORDER, late=LATE)
    assert tex == (
        r"m_{U} \, l_{L} \, l_{gU} \, \sin\left(\theta_{aU}\right) \, "
        r"\dot{\theta}_{aL}^{2}"
    )


def test_printer_collects_constants_and_cancels():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    assert printer.format_expr(0.5 * (2 * x)) == "x"
    assert printer.format_expr(x * y / x) == "y"
    assert printer.format_expr((x + y) / (x + y)) == "1"
    assert printer.format_expr(x - x) == "0"
    assert printer.format_expr(3 * x / (2 * y**2)) == "3/2 x/y^2"
    assert printer.format_expr((x + y) ** 2) == "x^2 + 2 x y + y^2"
    assert printer.format_expr(1 / (1 / (x + y))) == "x + y"
    assert printer.format_expr(0.1234567 * x) == "0.123457 x"
    assert printer.format_expr(ca.inf * x) == "inf x"
    assert "(0<x)" in printer.format_expr(ca.if_else(x > 0, x, y))  # unknown ops kept whole


def test_printer_round_trip_is_the_same_function():
    e = arm.arm_expressions(named=True)
    rng = np.random.default_rng(3)
    for expr in [e.M[0, 0], e.Cdq[0], e.G[0], e.C[0, 1], e.K, 1 / e.M[0, 0]]:
        poly = printer.to_poly(expr)
        syms = printer.symbols_of([expr])
        back = printer.poly_to_sx(poly, syms)
        args = list(syms.values())
        f = ca.Function("f", args, [expr, back])
        for _ in range(5):
            vals = rng.uniform(0.1, 2.0, len(args))
            a, b = (float(v) for v in f(*vals))
            # Re-associated sums and products: rounding only.
            assert_allclose(b, a, rtol=1e-12, atol=1e-12)


def test_latex_names():
    assert printer.latex_name("dtheta_aL") == r"\dot{\theta}_{aL}"
    assert printer.latex_name("ddtheta_mU") == r"\ddot{\theta}_{mU}"
    assert printer.latex_name("m_U") == "m_{U}"
    assert printer.latex_name("sigma0") == r"\sigma_{0}"
    assert printer.latex_name("g") == "g"


def test_energy_check_would_catch_the_printed_coriolis_terms():
    # The conservation test must be able to fail: with Eq. 3.21's printed velocity terms
    # (erratum 6) in place of the Lagrange ones, the free arm gains or loses energy.
    ps = load_preset("thesis-2link")
    p = arm.arm_vector(ps.arm)
    f = arm.arm_functions()
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    M, h, G = arm.closed_form_eq323(q, dq, p)
    bad = ca.vertcat(h[0] * dq[1] ** 2 + 2 * h[0] * dq[0] * dq[1], h[1] * dq[0] ** 2)
    x = ca.vertcat(q, dq)
    ode = ca.vertcat(dq, ca.solve(M, -bad - G))
    integ = ca.integrator(
        "bad", "cvodes", {"x": x, "ode": ode}, 0.0, [0.1], {"reltol": 1e-10, "abstol": 1e-12}
    )
    # 0.1 s only: the quartic terms blow the motion up after about 0.3 s.
    x0 = np.array([0.4, 1.0, 0.8, -0.5])
    xf = np.array(integ(x0=x0)["xf"]).ravel()
    E0 = float(sum(f["energy"](x0[:2], x0[2:], p)))
    E1 = float(sum(f["energy"](xf[:2], xf[2:], p)))
    assert abs(E1 - E0) > 1e-3 * abs(E0)
