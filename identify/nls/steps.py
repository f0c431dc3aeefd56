"""The discretization the NLS fit uses: 2-stage Radau IIA sub-steps of the Eq. 4.13 rig ODE.

Every per-sample map here is built from :func:`servoforge.models.rig.rig_lugre_function` (the
Eq. 4.13 rig with the LuGre friction of :mod:`servoforge.models.friction`), so the fit and the
simulations use one copy of the model.

Why Radau IIA
-------------
The bristle dynamics are stiff: in stiction the LuGre damping sigma_1 dz/dt acts on the motor
like a damper, with an eigenvalue near -sigma_1 / J_m (-3.6e4 1/s for axis B, a 28 us time
constant), and in sliding the deflection relaxes at |v| sigma_0 / S(v) (up to ~1e4 1/s),
against sample periods of 125 us to 2 ms. An explicit step would need microsecond steps. The
2-stage Radau IIA collocation (order 3, L-stable: the fast modes are damped to zero in one
step, not left ringing as with the trapezoidal rule) is solved per sub-step by a fixed number
of Newton iterations started from the previous state, unrolled in SX. Derivatives with respect
to the parameters are CasADi's exact derivatives of this computed map. The input torque is
piecewise linear between samples (first-order hold), or held (zero-order hold) for step logs,
whose step falls on a sample.

The per-sample Functions are compiled to C where a compiler is available
(:mod:`.compiled`: same values, ~6x faster than the SX interpreter, cached on disk).

Sub-steps: ``m = ceil(dt / max_substep)`` per sample, ``max_substep = 0.25 ms`` by default.
``tests/test_nls_steps.py`` measures the error against CVODES at rtol 1e-10 on the bundled
logs' inputs: below 0.5 count RMS on a sliding sine log, far below the logs' noise.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ...models.friction import FRICTION_P
from ...models.rig import RIG_P, rig_lugre_function
from .compiled import compiled

__all__ = [
    "RADAU_A",
    "RADAU_C",
    "NEWTON_ITERATIONS",
    "MAX_SUBSTEP",
    "substeps_for",
    "rig_step_function",
    "z_step_function",
    "torque_balance_function",
    "N_SENS",
    "position_log_function",
    "cascade_log_function",
    "torque_log_function",
    "rest_state_function",
    "REST_NEWTON_ITERATIONS",
]

#: Number of model parameters the sensitivities are taken for: [p_rig; p_fric].
N_SENS = len(RIG_P) + len(FRICTION_P)

#: Butcher matrix and nodes of the 2-stage Radau IIA method (order 3, stiffly accurate).
RADAU_A = np.array([[5.0 / 12.0, -1.0 / 12.0], [3.0 / 4.0, 1.0 / 4.0]])
RADAU_C = np.array([1.0 / 3.0, 1.0])
#: Newton iterations per sub-step (converged to round-off in the tests; see the module doc).
NEWTON_ITERATIONS = 3
#: Largest sub-step [s].
MAX_SUBSTEP = 2.5e-4
#: Newton iterations of the bristle deflection at rest (:func:`rest_state_function`).
REST_NEWTON_ITERATIONS = 12


def substeps_for(dt: float, max_substep: float = MAX_SUBSTEP) -> int:
    """Return the number of Radau sub-steps per sample period ``dt``."""
    return max(1, math.ceil(dt / max_substep - 1e-9))


def _radau_residual(nx: int, rhs):
    """``(X, x, u1, u2, h, *p) -> (G, dG/dX)`` of the stage equations of one sub-step."""
    X = ca.SX.sym("X", 2 * nx)
    x = ca.SX.sym("x", nx)
    ua, ub, h = ca.SX.sym("ua"), ca.SX.sym("ub"), ca.SX.sym("h")
    pr = ca.SX.sym("p_rig", len(RIG_P))
    pf = ca.SX.sym("p_fric", len(FRICTION_P))
    F1 = rhs(X[:nx], ua, pr, pf)
    F2 = rhs(X[nx:], ub, pr, pf)
    G = ca.vertcat(
        X[:nx] - x - h * (RADAU_A[0, 0] * F1 + RADAU_A[0, 1] * F2),
        X[nx:] - x - h * (RADAU_A[1, 0] * F1 + RADAU_A[1, 1] * F2),
    )
    return ca.Function("radau_G", [X, x, ua, ub, h, pr, pf], [G, ca.jacobian(G, X)])


def _stepper(
    nx: int, rhs, m: int, hold: str, name: str, *, sens: bool = False, input_sens: bool = False
):
    """One sample period of ``m`` Radau sub-steps, Newton-solved.

    With ``sens`` the step also maps the sensitivity S = dx/d[p_rig; p_fric] (nx x N_SENS)
    by the implicit function theorem at the solved stages: dX = -G_X^-1 (G_x dx + G_p dp),
    the exact derivative of the Radau step (Newton's own iterations are not differentiated).
    With ``input_sens`` (``hold="zoh"`` only) the held input depends on the parameters too
    (a discrete controller's output computed from the simulated state): the step takes its
    sensitivity ``dU`` (1 x N_SENS) as a last input and adds G_u dU.
    """
    if input_sens and (hold != "zoh" or not sens):
        raise ValueError("input_sens needs sens and a zero-order hold")
    gfun = _radau_residual(nx, rhs)
    x0 = ca.SX.sym("x", nx)
    S0 = ca.SX.sym("S", nx * N_SENS)
    u = ca.SX.sym("u", 2)  # input at the start and at the end of the sample period
    dt = ca.SX.sym("dt")
    pr = ca.SX.sym("p_rig", len(RIG_P))
    pf = ca.SX.sym("p_fric", len(FRICTION_P))
    if sens:
        Xs = ca.SX.sym("X", 2 * nx)
        xs = ca.SX.sym("xa", nx)
        ua, ub, hh = ca.SX.sym("ua"), ca.SX.sym("ub"), ca.SX.sym("hh")
        G = gfun(Xs, xs, ua, ub, hh, pr, pf)[0]
        P = ca.vertcat(pr, pf)
        dfun = ca.Function(
            "radau_dG",
            [Xs, xs, ua, ub, hh, pr, pf],
            [
                ca.jacobian(G, Xs),
                ca.jacobian(G, xs),
                ca.jacobian(G, P),
                ca.jacobian(G, ua) + ca.jacobian(G, ub),
            ],
        )
        dU = ca.SX.sym("dU", 1, N_SENS)
    h = dt / m
    x = x0
    S = ca.reshape(S0, nx, N_SENS)
    for j in range(m):
        if hold == "zoh":
            us = [u[0], u[0]]
        else:
            us = [u[0] + (u[1] - u[0]) * (j + RADAU_C[i]) / m for i in range(2)]
        X = ca.vertcat(x, x)
        for _ in range(NEWTON_ITERATIONS):
            g, jg = gfun(X, x, us[0], us[1], h, pr, pf)
            X = X - ca.solve(jg, g)
        if sens:
            gX, gx, gp, gu = dfun(X, x, us[0], us[1], h, pr, pf)
            rhs_s = ca.mtimes(gx, S) + gp
            if input_sens:  # zoh: both stages see the same held input u[0]
                rhs_s = rhs_s + ca.mtimes(gu, dU)
            dX = -ca.solve(gX, rhs_s)
            S = dX[nx:, :]
        x = X[nx:]  # stiffly accurate: the last stage is the step's end
    if sens:
        extra = [dU] if input_sens else []
        return ca.Function(
            name,
            [x0, S0, u, dt, pr, pf] + extra,
            [x, ca.vec(S)],
            ["x", "S", "u", "dt", "p_rig", "p_fric"] + (["dU"] if input_sens else []),
            ["x_next", "S_next"],
        )
    return ca.Function(
        name, [x0, u, dt, pr, pf], [x], ["x", "u", "dt", "p_rig", "p_fric"], ["x_next"]
    )


def rig_step_function(
    m: int,
    hold: str = "foh",
    *,
    sens: bool = False,
    loop: tuple[float, float] | None = None,
    input_sens: bool = False,
) -> ca.Function:
    """``rig_step: (x, u, dt, p_rig, p_fric) -> x_next``: one sample of Eq. 4.13 with LuGre.

    ``x = [theta, omega, z]``; ``u = [T_k, T_k+1]`` (applied torque at both ends of the
    period; ``hold="zoh"`` uses ``T_k`` throughout); ``m`` Radau IIA sub-steps.
    ``sens`` and ``input_sens``: as in :func:`_stepper` (the held torque's own sensitivity
    ``dU`` as a last input, for a discrete controller's force computed from the state).
    With ``loop = (K_P, K_D)`` the rig runs under that PD position loop: ``u`` is then the
    loop's reference torque K_P theta_ref + K_D omega_ref and the applied torque is
    u - K_P theta - K_D omega (the manifest's ``[rig.NAME.loop]``).
    """
    f = rig_lugre_function()
    kp, kd = loop if loop is not None else (0.0, 0.0)

    def rhs(x, T, pr, pf):
        return f(x, T - kp * x[0] - kd * x[1], pr, pf)[0]

    return _stepper(3, rhs, m, hold, "rig_step", sens=sens, input_sens=input_sens)


def z_step_function(m: int, *, sens: bool = False) -> ca.Function:
    """``z_step: (z, u, dt, p_rig, p_fric) -> z_next`` along a prescribed velocity.

    ``u = [v_k, v_k+1]`` (piecewise linear). The bristle equation is the third row of the
    rig ODE of :func:`~servoforge.models.rig.rig_lugre_function` (it depends on v and z only).
    """
    f = rig_lugre_function()

    def rhs(z, v, pr, pf):
        return f(ca.vertcat(0, v, z), 0, pr, pf)[0][2]

    return _stepper(1, rhs, m, "foh", "z_step", sens=sens)


def torque_balance_function() -> ca.Function:
    """``torque_balance: (theta, v, a, z, T, p_rig, p_fric) -> (r, T_fr)`` along measured motion.

    ``r = J_m (a - theta''_model)``, with theta''_model the rig ODE's acceleration at the
    measured state and torque: r = J_m a + K_C theta + T_fr(z, v) - T, the torque residual of
    Eq. 4.13 (model torque minus measured torque).
    """
    f = rig_lugre_function()
    th, v, a, z, T = (ca.SX.sym(n) for n in ("theta", "v", "a", "z", "T"))
    pr = ca.SX.sym("p_rig", len(RIG_P))
    pf = ca.SX.sym("p_fric", len(FRICTION_P))
    xdot, tfr = f(ca.vertcat(th, v, z), T, pr, pf)
    r = pr[0] * (a - xdot[1])
    return ca.Function(
        "torque_balance",
        [th, v, a, z, T, pr, pf],
        [r, tfr],
        ["theta", "v", "a", "z", "T", "p_rig", "p_fric"],
        ["r", "T_fr"],
    )


def rest_state_function() -> ca.Function:
    """``rest_state: (theta0, T0, p_rig, p_fric) -> (x0, S0)``: a log's start at rest.

    At v = 0 LuGre's dz/dt vanishes for every z, so a body at rest is in equilibrium only
    where the bristles carry the net torque: sigma0(z0) z0 = T0 - K_C theta0 - offset (the
    offset is a torque on the body like gravity, so it is *not* carried by the bristles; a
    start at z = 0, or a pre-roll, would let the offset's share of the start be absorbed).
    This is what separates the offset from the direction asymmetry: sliding logs see only
    T_C+ + offset and T_C- - offset, while the presliding transient from this start sees the
    bristle load T0 - offset against each direction's Stribeck level. z0 is solved by
    :data:`REST_NEWTON_ITERATIONS` Newton iterations from the initial-stiffness estimate
    T / sigma0(0) (sigma0(z) z is increasing for the sets the fit admits; for constant
    sigma0 the first iteration is exact), unrolled in SX so that its derivative with respect
    to the parameters is exact at the converged root. Returns the state [theta0, 0, z0] and
    its sensitivity (3 x N_SENS, column-major, as :func:`position_log_function` carries it).
    """
    th0, t0 = ca.SX.sym("theta0"), ca.SX.sym("T0")
    pr = ca.SX.sym("p_rig", len(RIG_P))
    pf = ca.SX.sym("p_fric", len(FRICTION_P))
    off = pf[FRICTION_P.index("offset")]
    k1, k2, k3 = (pf[FRICTION_P.index(n)] for n in ("k1", "k2", "k3"))
    tnet = t0 - pr[1] * th0 - off
    z = tnet / (k1 + k2)
    for _ in range(REST_NEWTON_ITERATIONS):
        gz = (k1 + k2 * ca.exp(-((z / k3) ** 2))) * z - tnet
        dg = k1 + k2 * ca.exp(-((z / k3) ** 2)) * (1 - 2 * (z / k3) ** 2)
        z = z - gz / dg
    # the derivative of the root by the implicit function theorem at the solved z (not
    # through the unrolled iterations): dz/dp = -(dg/dp) / (dg/dz)
    zr = ca.SX.sym("zr")
    gr = (k1 + k2 * ca.exp(-((zr / k3) ** 2))) * zr - tnet
    P = ca.vertcat(pr, pf)
    dz = -ca.jacobian(gr, P) / ca.jacobian(gr, zr)
    dz = ca.substitute(dz, zr, z)
    x0 = ca.vertcat(th0, 0.0, z)
    S0 = ca.vertcat(ca.SX.zeros(2, len(RIG_P) + len(FRICTION_P)), dz)
    return ca.Function(
        "rest_state",
        [th0, t0, pr, pf],
        [x0, ca.vec(S0)],
        ["theta0", "T0", "p_rig", "p_fric"],
        ["x0", "S0"],
    )


def position_log_function(
    n: int,
    m: int,
    hold: str = "foh",
    *,
    sens: bool = True,
    loop: tuple[float, float] | None = None,
    rest: bool = False,
) -> ca.Function:
    """``(x0, u, dt, anchor, p_rig, p_fric) -> (theta, dtheta/dp)`` over ``n`` samples.

    ``u`` is 2 x n (torque at both ends of each period), ``dt`` 1 x n, ``anchor`` 3 x n
    (restart flag, measured theta, velocity: where the flag is 1 the step starts from the
    measured theta and velocity, the bristle state carried on). Returns the simulated
    position at the end of each period (n) and its derivative with respect to
    [p_rig; p_fric] (n x N_SENS; without ``sens`` only the position). ``loop``: see
    :func:`rig_step_function` (``u`` is then the loop's reference torque). With ``rest`` the
    Function takes a last input ``T0`` (the torque applied at rest before the first sample)
    and starts from the equilibrium of :func:`rest_state_function` at theta = x0[0]
    (x0's velocity and bristle entries are then not used), with that start's sensitivity.
    """
    rs = rest_state_function() if rest else None
    if not sens:
        st = rig_step_function(m, hold, loop=loop)
        x = ca.SX.sym("x", 3)
        anc = ca.SX.sym("anc", 3)
        u, dt = ca.SX.sym("u", 2), ca.SX.sym("dt")
        pr, pf = ca.SX.sym("pr", len(RIG_P)), ca.SX.sym("pf", len(FRICTION_P))
        xin = ca.vertcat(x[0] + anc[0] * (anc[1] - x[0]), x[1] + anc[0] * (anc[2] - x[1]), x[2])
        F = compiled(
            ca.Function("anchored", [x, u, dt, anc, pr, pf], [st(xin, u, dt, pr, pf)])
        ).mapaccum(n)
        x0 = ca.MX.sym("x0", 3)
        U, DT, AN = ca.MX.sym("u", 2, n), ca.MX.sym("dt", 1, n), ca.MX.sym("anchor", 3, n)
        PR, PF = ca.MX.sym("p_rig", len(RIG_P)), ca.MX.sym("p_fric", len(FRICTION_P))
        T0 = ca.MX.sym("T0")
        xs = rs(x0[0], T0, PR, PF)[0] if rest else x0
        X = F(xs, U, DT, AN, PR, PF)
        return ca.Function(
            "position_log_states",
            [x0, U, DT, AN, PR, PF] + ([T0] if rest else []),
            [X[0, :].T, X.T],
            ["x0", "u", "dt", "anchor", "p_rig", "p_fric"] + (["T0"] if rest else []),
            ["theta", "x"],
        )
    st = rig_step_function(m, hold, sens=True, loop=loop)
    x = ca.SX.sym("x", 3)
    S = ca.SX.sym("S", 3 * N_SENS)
    anc = ca.SX.sym("anc", 3)
    u, dt = ca.SX.sym("u", 2), ca.SX.sym("dt")
    pr, pf = ca.SX.sym("pr", len(RIG_P)), ca.SX.sym("pf", len(FRICTION_P))
    keep = 1 - anc[0]
    xin = ca.vertcat(x[0] + anc[0] * (anc[1] - x[0]), x[1] + anc[0] * (anc[2] - x[1]), x[2])
    Sm = ca.reshape(S, 3, N_SENS)
    Sin = ca.vertcat(keep * Sm[0, :], keep * Sm[1, :], Sm[2, :])
    xn, Sn = st(xin, ca.vec(Sin), u, dt, pr, pf)
    anchored = compiled(ca.Function("anchored_sens", [x, S, u, dt, anc, pr, pf], [xn, Sn]))
    F = anchored.mapaccum("position_steps", n, 2)
    x0 = ca.MX.sym("x0", 3)
    U, DT, AN = ca.MX.sym("u", 2, n), ca.MX.sym("dt", 1, n), ca.MX.sym("anchor", 3, n)
    PR, PF = ca.MX.sym("p_rig", len(RIG_P)), ca.MX.sym("p_fric", len(FRICTION_P))
    T0 = ca.MX.sym("T0")
    if rest:
        xs, S0 = rs(x0[0], T0, PR, PF)
    else:
        xs, S0 = x0, ca.MX.zeros(3 * N_SENS)
    X, S = F(xs, S0, U, DT, AN, PR, PF)
    dth = S[0 : 3 * N_SENS : 3, :].T  # row 0 of each 3 x N_SENS sensitivity
    return ca.Function(
        "position_log",
        [x0, U, DT, AN, PR, PF] + ([T0] if rest else []),
        [X[0, :].T, dth],
        ["x0", "u", "dt", "anchor", "p_rig", "p_fric"] + (["T0"] if rest else []),
        ["theta", "dtheta_dp"],
    )


def cascade_log_function(
    n: int, m: int, cascade, *, sens: bool = True, rest: bool = False
) -> ca.Function:
    """``(theta0, r, dr, dt, i0, p_rig, p_fric[, T0]) -> (theta, dtheta/dp)``: a P/PI drive.

    The rig under a declared P position / PI velocity cascade
    (:class:`servoforge.identify.manifest.CascadeSpec`, ``[rig.NAME.loop] type = "p-pi"``),
    as the drive runs it once per sample from the position it measures: v_m the backward
    difference of theta (0 at the first sample), low-passed by exp(-dt/tf) where ``tf`` > 0,
    e = kp (r - theta) + kff dr - v_m, F = kv e + (kv/ti) I, I += e dt, and F held over the
    sample (zero-order hold) on the Radau sub-steps of :func:`rig_step_function`. The state
    [theta, omega, z, theta_prev, v_m, I] and its sensitivity are carried through
    ``mapaccum``; the held force's own sensitivity enters the rig step (``input_sens``).

    ``r``, ``dr``, ``dt`` are 1 x n (reference, its backward difference / dt, period); ``i0``
    the integrator's start (the held force times ti / kv). With ``rest`` the rig starts from
    the bristle equilibrium under ``T0`` (:func:`rest_state_function`), else at rest with
    z = 0. Returns the simulated position at the end of each period (n) and, with ``sens``,
    its derivative with respect to [p_rig; p_fric] (n x N_SENS).
    """
    c = cascade
    xa = ca.SX.sym("xa", 6)
    rk, drk, dt = ca.SX.sym("r"), ca.SX.sym("dr"), ca.SX.sym("dt")
    pr, pf = ca.SX.sym("pr", len(RIG_P)), ca.SX.sym("pf", len(FRICTION_P))
    th, th_prev, vf, integ = xa[0], xa[3], xa[4], xa[5]
    vm = (th - th_prev) / dt
    a_f = ca.exp(-dt / c.tf) if c.tf > 0 else 0.0
    vf1 = a_f * vf + (1 - a_f) * vm
    e = c.kp * (rk - th) + c.kff * drk - vf1
    force = c.kv * e + c.kv / c.ti * integ
    ctl = ca.vertcat(th, vf1, integ + e * dt)  # theta_prev, v_m, I for the next sample
    u = ca.vertcat(force, force)
    if sens:
        st = rig_step_function(m, "zoh", sens=True, input_sens=True)
        S = ca.SX.sym("S", 6 * N_SENS)
        Sm = ca.reshape(S, 6, N_SENS)
        dF = ca.mtimes(ca.jacobian(force, xa), Sm)
        x3, S3 = st(xa[:3], ca.vec(Sm[:3, :]), u, dt, pr, pf, dF)
        Sc = ca.mtimes(ca.jacobian(ctl, xa), Sm)
        Sn = ca.vertcat(ca.reshape(S3, 3, N_SENS), Sc)
        one = compiled(
            ca.Function(
                "cascade_sens", [xa, S, rk, drk, dt, pr, pf], [ca.vertcat(x3, ctl), ca.vec(Sn)]
            )
        )
        F = one.mapaccum("cascade_steps", n, 2)
    else:
        st = rig_step_function(m, "zoh")
        one = compiled(
            ca.Function(
                "cascade", [xa, rk, drk, dt, pr, pf], [ca.vertcat(st(xa[:3], u, dt, pr, pf), ctl)]
            )
        )
        F = one.mapaccum(n)
    th0, i0, T0 = ca.MX.sym("theta0"), ca.MX.sym("i0"), ca.MX.sym("T0")
    R, DR, DT = ca.MX.sym("r", 1, n), ca.MX.sym("dr", 1, n), ca.MX.sym("dt", 1, n)
    PR, PF = ca.MX.sym("p_rig", len(RIG_P)), ca.MX.sym("p_fric", len(FRICTION_P))
    if rest:
        x3, S3 = rest_state_function()(th0, T0, PR, PF)
    else:
        x3, S3 = ca.vertcat(th0, 0, 0), ca.MX.zeros(3 * N_SENS)
    x_start = ca.vertcat(x3, th0, 0, i0)
    ins = [th0, R, DR, DT, i0, PR, PF] + ([T0] if rest else [])
    names = ["theta0", "r", "dr", "dt", "i0", "p_rig", "p_fric"] + (["T0"] if rest else [])
    if not sens:
        X = F(x_start, R, DR, DT, PR, PF)
        return ca.Function("cascade_log_states", ins, [X[0, :].T, X.T], names, ["theta", "x"])
    S_start = ca.vec(ca.vertcat(ca.reshape(S3, 3, N_SENS), ca.MX.zeros(3, N_SENS)))
    X, S = F(x_start, S_start, R, DR, DT, PR, PF)
    dth = S[0 : 6 * N_SENS : 6, :].T  # row 0 of each 6 x N_SENS sensitivity
    return ca.Function("cascade_log", ins, [X[0, :].T, dth], names, ["theta", "dtheta_dp"])


def torque_log_function(n: int, m: int, *, sens: bool = True, rest: bool = False) -> ca.Function:
    """``(theta, v, a, T, dt, p_rig, p_fric) -> (r, dr/dp)``: torque residual along motion.

    The bristle state starts at 0 at the first sample and is integrated along the piecewise
    linear measured velocity ``v`` (1 x n) by :func:`z_step_function`; the residual is that of
    :func:`torque_balance_function` at every sample (n), with its derivative (n x N_SENS;
    without ``sens``, the bristle state instead). With ``rest`` (a log that starts at rest)
    the Function takes a last input ``T0`` (the mean logged torque over the rest at the
    start) and the bristle state starts at the equilibrium of :func:`rest_state_function`
    at theta[0] instead of 0.
    """
    rs = rest_state_function() if rest else None
    T0 = ca.MX.sym("T0")
    if not sens:
        zs0 = compiled(z_step_function(m)).mapaccum(n - 1)
        tb0 = compiled(torque_balance_function()).map(n)
        TH, V, A, TT = (ca.MX.sym(k, 1, n) for k in ("theta", "v", "a", "T"))
        DT = ca.MX.sym("dt", 1, n - 1)
        PR, PF = ca.MX.sym("p_rig", len(RIG_P)), ca.MX.sym("p_fric", len(FRICTION_P))
        z0 = rs(TH[0, 0], T0, PR, PF)[0][2] if rest else ca.MX(0.0)
        Z = ca.horzcat(z0, zs0(z0, ca.vertcat(V[:, :-1], V[:, 1:]), DT, PR, PF))
        R, _ = tb0(TH, V, A, Z, TT, PR, PF)
        return ca.Function(
            "torque_log_states",
            [TH, V, A, TT, DT, PR, PF] + ([T0] if rest else []),
            [R.T, Z.T],
            ["theta", "v", "a", "T", "dt", "p_rig", "p_fric"] + (["T0"] if rest else []),
            ["r", "z"],
        )
    zs = compiled(z_step_function(m, sens=True)).mapaccum("z_steps", n - 1, 2)
    tb = torque_balance_function()
    th, v, a, z, T = (ca.SX.sym(k) for k in ("theta", "v", "a", "z", "T"))
    Sz = ca.SX.sym("Sz", N_SENS)
    pr, pf = ca.SX.sym("pr", len(RIG_P)), ca.SX.sym("pf", len(FRICTION_P))
    r, _ = tb(th, v, a, z, T, pr, pf)
    dr = ca.jacobian(r, z) @ Sz.T + ca.jacobian(r, ca.vertcat(pr, pf))
    tbs = compiled(ca.Function("tb_sens", [th, v, a, z, T, Sz, pr, pf], [r, dr.T])).map(n)
    TH, V, A, TT = (ca.MX.sym(k, 1, n) for k in ("theta", "v", "a", "T"))
    DT = ca.MX.sym("dt", 1, n - 1)
    PR, PF = ca.MX.sym("p_rig", len(RIG_P)), ca.MX.sym("p_fric", len(FRICTION_P))
    if rest:
        x0, S0 = rs(TH[0, 0], T0, PR, PF)
        z0, Sz0 = x0[2], S0[2 : 3 * N_SENS : 3]  # row 2 of the 3 x N_SENS sensitivity
    else:
        z0, Sz0 = ca.MX(0.0), ca.MX.zeros(N_SENS)
    Z, SZ = zs(z0, Sz0, ca.vertcat(V[:, :-1], V[:, 1:]), DT, PR, PF)
    Z = ca.horzcat(z0, Z)
    SZ = ca.horzcat(Sz0, SZ)
    R, DR = tbs(TH, V, A, Z, TT, SZ, PR, PF)
    return ca.Function(
        "torque_log",
        [TH, V, A, TT, DT, PR, PF] + ([T0] if rest else []),
        [R.T, DR.T],
        ["theta", "v", "a", "T", "dt", "p_rig", "p_fric"] + (["T0"] if rest else []),
        ["r", "dr_dp"],
    )
