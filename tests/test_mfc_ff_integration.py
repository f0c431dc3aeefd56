"""The discrete FF model's exponential integrator (ETD Adams-Bashforth 2) against the exact
held-torque solution: on the Sec. 3.5 move its angles stay far below the encoder quantum, and
it converges with order 2 (issue 17 item 7: the FF model's integration restructured for
speed, one evaluation of the arm per tick instead of RK4's four).

The FF loop is closed as in the library (one-tick delay: the torque computed at tick k is
held over tick k+1). Reference: the same held-torque ODE by RK4 with 16 substeps per tick
(RK4 at one step per tick is 2e-12 rad from it: the reference is converged).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from servoforge.design.mfc import design_mfc, discrete_controller
from servoforge.design.mfc.controllers import ff_etd_matrices, ff_linear_part
from servoforge.design.mfc.feedforward import ff_model_function, ff_open_loop_function
from servoforge.design.mfc.simulation import spot_weld_command
from servoforge.models.integrate import rk4
from servoforge.models.paramset import load_preset

TS = 125e-6
ROWS = [3, 7]  # the FF model's load-acceleration rows (where the nonlinear remainder enters)


@pytest.fixture(scope="module")
def setup():
    ps = load_preset("thesis-2link")
    d = design_mfc(ps)
    dc = discrete_controller(d, TS, delay=1)
    R = np.asarray(spot_weld_command(ps, duration=0.62).theta)
    s0 = np.array(dc.init(R[0] * np.array([d.L.N, d.U.N]))).ravel()
    R = R + (s0[[2, 6]] - R[0])[None, :]  # planned from the FF model's rest, as the SIL does
    rpc = [2 * math.pi / ps.get(f"drive_{k}").counts_per_rev for k in "LU"]
    return d, dc, R, s0, rpc


def _etd_tick(d, m: int) -> ca.Function:
    """``m`` ETD substeps of ``Ts/m`` with the torque held: ``(x, T, nl_prev) -> (x, nl)``.

    Per link exactly (``ff_linear_part``), the links' coupling ``n_c = A_c x`` by its Taylor
    polynomial (``n_c' = A_c x'``, ``n_c'' = A_c x''``), the nonlinear remainder of the
    full ``A_ff`` by Adams-Bashforth 2."""
    h = TS / m
    A_b = ff_linear_part(d)
    Psi, Psi2, Psi3 = (ca.DM(v) for v in ff_etd_matrices(A_b, h, quadratic=True))
    f = ff_open_loop_function(d)
    A = ca.DM(np.asarray(d.A_ff)[ROWS])
    A_c = ca.DM((np.asarray(d.A_ff) - A_b)[ROWS])
    x = ca.SX.sym("x", 8)
    T = ca.SX.sym("T", 2)
    nl_prev = ca.SX.sym("nl", 2)
    z, p = x, nl_prev
    for _ in range(m):
        fz = f(z, T)
        nl = fz[ROWS] - ca.mtimes(A, z)
        u = ca.SX.zeros(8)
        u[ROWS] = nl - p + h * ca.mtimes(A_c, fz)  # the angles' rates: A_c has no rate columns
        u2 = ca.SX.zeros(8)
        u2[ROWS] = h**2 * ca.mtimes(A_c, ca.vertcat(fz[1], 0, fz[3], 0, fz[5], 0, fz[7], 0))
        z, p = z + ca.mtimes(Psi, fz) + ca.mtimes(Psi2, u) + ca.mtimes(Psi3, u2), nl
    return ca.Function("etd", [x, T, nl_prev], [z, p])


def _ref_tick(d) -> ca.Function:
    f = ff_open_loop_function(d)
    x = ca.SX.sym("x", 8)
    T = ca.SX.sym("T", 2)
    return ca.Function("ref", [x, T], [rk4(lambda z: f(z, T), x, TS / 16, 16)])


def _loop(d, R, s0, tick, ticks: int, etd: bool) -> np.ndarray:
    """The FF loop with one-tick torque delay; returns the FF states per tick."""
    tff = ff_model_function(d)
    x, T_on, nl = s0[:8].copy(), s0[40:42].copy(), s0[-2:].copy()
    out = np.empty((ticks, 8))
    for k in range(ticks):
        T_new = np.array(tff(x, R[k])[3]).ravel()
        if etd:
            xn, nln = tick(x, T_on, nl)
            nl = np.array(nln).ravel()
        else:
            xn = tick(x, T_on)
        x, T_on = np.array(xn).ravel(), T_new
        out[k] = x
    return out


def test_controller_ff_model_is_the_etd_step(setup):
    """The discrete controller's FF states are this module's ETD twin (to rounding)."""
    d, dc, R, s0, _ = setup
    s = s0.copy()
    tick = _etd_tick(d, 1)
    x, nl = s0[:8].copy(), s0[-2:].copy()
    for k in range(200):
        T_on = s[40:42].copy()
        s = np.array(dc.step(s, R[k], s[[0, 4]])[0]).ravel()
        xn, nln = tick(x, T_on, nl)
        x, nl = np.array(xn).ravel(), np.array(nln).ravel()
        # rounding only: the controller evaluates the same formula in another order
        np.testing.assert_allclose(s[:8], x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(s[-2:], nl, rtol=1e-12, atol=1e-9)


def test_ff_model_error_below_the_encoder_quantum_and_second_order(setup):
    d, _dc, R, s0, rpc = setup
    ticks = 4800  # the whole move, 0.6 s
    ref = _loop(d, R, s0, _ref_tick(d), ticks, etd=False)
    err = {}
    for m in (1, 2, 4):
        x = _loop(d, R, s0, _etd_tick(d, m), ticks, etd=True)
        e = np.abs(x - ref)
        err[m] = (max(e[:, 0].max(), e[:, 4].max()), max(e[:, 2].max(), e[:, 6].max()))
    print("FF model error (motor, load) [rad] per substeps:", err)
    motor, load = err[1]
    # measured 2.1e-7 rad (motor) and 2.4e-9 rad (load); quantum 4.8e-5 rad (motor, 2^17
    # counts), 4.0e-7 rad seen at the link (/N = 120): at least 100 times below both
    assert motor < min(rpc) / 100
    assert load < min(rpc) / d.L.N / 100
    # second order: halving the step divides the error by ~4 (measured 3.9-4.0)
    for a, b in ((1, 2), (2, 4)):
        for j in (0, 1):
            assert 3.2 < err[a][j] / err[b][j] < 4.8, (a, b, j, err)


def test_angle_sum_identities_keep_the_values_with_fewer_sines():
    """The arm's sin/cos of theta_aL + theta_aU by the identities: the same G, M, C (to
    rounding) with 4 instead of 6 sin/cos; a sum whose parts have no trig is left alone."""
    from collections import Counter

    from servoforge.design.mfc.feedforward import angle_sum_trig
    from servoforge.models.arm import arm_functions

    q = ca.SX.sym("q", 2)
    dq = ca.SX.sym("dq", 2)
    d = design_mfc(load_preset("thesis-2link"))
    p = ca.DM(list(d.p_arm))
    arm = arm_functions()
    old = [arm["G"](q, p), arm["M"](q, p), arm["Cdq"](q, dq, p)]
    new = angle_sum_trig(old)

    def trig(exprs):
        # with G's derivative, as the FF model's jerk term needs it
        f = ca.Function("f", [q, dq], [*exprs, ca.jacobian(exprs[0], q)], {"cse": True})
        ops = Counter(f.instruction_id(k) for k in range(f.n_instructions()))
        return ops[ca.OP_SIN] + ops[ca.OP_COS], f

    (n_old, f_old), (n_new, f_new) = trig(old), trig(new)
    assert (n_old, n_new) == (6, 4)
    rng = np.random.default_rng(17)
    for _ in range(50):
        a, b = rng.uniform(-4, 4, 2), rng.uniform(-3, 3, 2)
        for u, v in zip(f_old(a, b), f_new(a, b), strict=True):
            # a few ulp of the identities' products on entries of order 1-10
            np.testing.assert_allclose(np.array(v), np.array(u), rtol=1e-13, atol=1e-13)
    y, c = ca.SX.sym("y"), ca.SX.sym("c")
    (e,) = angle_sum_trig([ca.sin(y + c)])
    assert str(e) == "sin((y+c))"
