"""Check rows of thesis Secs. 3.3-3.5: MFC gains, decoupling, observers, feedback, Sec. 3.5.

Every derived value comes from the design code (``design.mfc.gains``, ``design.mfc``,
``design.mfc.simulation``, ``design.mfc.analysis``); expected values are the thesis's statements
(pole placements, Eq. 3.47, the printed gain formulas read with erratum 7, the Sec. 3.5
claims) or, where marked, the project's own properties.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import casadi as ca
import numpy as np

from ..design import mfc
from ..design.mfc import analysis as mfc_analysis
from ..design.mfc import gains as mfc_gains
from ..design.mfc import simulation as mfc_sim
from ..models.integrate import rk4
from ..models.paramset import load_preset
from ..models.samples import random_arm_values
from . import Row, compare, note, register

_PRESETS = ("thesis-2link", "thesis-2link-inertia")
_SEED = 20261212


def _poly_err(A: np.ndarray, roots: list[float]) -> float:
    """``max |det(sI - A) / prod(s + w) - 1|`` on a circle of test points around the roots.

    Robust to the ill-conditioning of repeated eigenvalues (no eigenvalues are computed).
    """
    A = np.asarray(A, float)
    n = A.shape[0]
    w = max(roots)
    err = 0.0
    for rad in (0.5 * w, 1.3 * w, 3.0 * w):
        for phi in np.linspace(0.1, 2 * math.pi, 7):
            s = rad * np.exp(1j * phi)
            num = np.linalg.det(s * np.eye(n) - A)
            den = np.prod([s + r for r in roots])
            err = max(err, abs(num / den - 1))
    return float(err)


def _random_links(n: int):
    rng = np.random.default_rng(_SEED)
    for _ in range(n):
        yield (
            10 ** rng.uniform(-5.5, -3.5),  # J_m
            10 ** rng.uniform(1, 4),  # K_c
            rng.uniform(10, 200),  # N
            10 ** rng.uniform(-3, 0),  # J_a
            rng.uniform(2, 30),  # f_gFF
            rng.uniform(50, 300),  # f_gOB
        )


def _random_paramsets(n: int):
    """Seeded random 2-link parameter sets (arm, joints, gains) around the thesis preset."""
    rng = np.random.default_rng(_SEED + 1)
    base = load_preset("thesis-2link")
    for _ in range(n):
        vals = random_arm_values(
            rng, mass=(1, 6), length=(0.2, 0.8), com_fraction=(0.2, 0.9), inertia=(0, 0.05)
        )
        arm = replace(base.arm, **{k: v for k, v in vals.items() if k != "g"})
        jL = replace(base.joint("L"), K_c=rng.uniform(100, 500), N=rng.uniform(50, 150))
        jU = replace(base.joint("U"), K_c=rng.uniform(50, 300), N=rng.uniform(50, 150))
        g = replace(
            base.gains,
            f_gLFF=rng.uniform(4, 15),
            f_gUFF=rng.uniform(4, 25),
            f_gLOB=rng.uniform(60, 200),
            f_gUOB=rng.uniform(60, 200),
        )
        pose = (rng.uniform(-1, 1), rng.uniform(-2.6, -0.6))
        yield base.replace(arm=arm, joint_L=jL, joint_U=jU, gains=g), pose


# --- gains -----------------------------------------------------------------------------------
@register(
    "mfc.ff-link-poles",
    "mfc.ff-gains-eq3.48",
    "mfc.observer-poles",
    "mfc.observer-gains-eq3.67",
    "mfc.observer-discrete-poles",
)
def _gain_rows() -> list[Row]:
    fg, og = mfc_gains.ff_gain_function(), mfc_gains.observer_gain_function()
    e_ff = e_348 = e_ob = e_367 = e_dob = 0.0
    sets = []
    for name in _PRESETS:
        for inertia in ("preset", "M"):  # Table 3.3's J_a, and J_a from M at the pose
            d = mfc.design_mfc(load_preset(name), inertia=inertia)
            for ld in d.links:
                sets.append((ld.J_m, ld.K_c, ld.N, ld.J_a, ld.f_gFF, ld.f_gOB))
    n_pre = len(sets)
    sets += list(_random_links(20))
    for J_m, K_c, N, J_a, f_ff, f_ob in sets:
        w, eta = 2 * math.pi * f_ff, 2 * math.pi * f_ob
        gains = [float(v) for v in fg(J_m, K_c, N, J_a, w)]
        A, _ = mfc_gains.link_ff_closed_loop(gains, J_m, K_c, N, J_a)
        e_ff = max(e_ff, _poly_err(np.array(ca.DM(A)), [w] * 4))
        pr = mfc_gains.printed_eq348(J_m, K_c, N, J_a, w)
        e_348 = max(e_348, max(abs(a / b - 1) for a, b in zip(gains, pr, strict=True)))
        l = np.array(og(J_m, K_c, N, J_a, eta)).ravel()
        Ae = np.array(ca.DM(mfc_gains.observer_error_matrix(ca.DM(l), J_m, K_c, N, J_a)))
        e_ob = max(e_ob, _poly_err(Ae, [eta] * 5))
        e_367 = max(
            e_367, float(np.max(np.abs(l / mfc_gains.printed_eq367(J_m, K_c, N, J_a, eta) - 1)))
        )
    for name in _PRESETS:
        d = mfc.design_mfc(load_preset(name))
        for ld in d.links:
            Phi, _, Ld = mfc.discrete_observer(ld, 125e-6)
            z = math.exp(-2 * math.pi * ld.f_gOB * 125e-6)
            # discrete characteristic polynomial against (z - z0)^5 on a circle around z0
            Ad = Phi - np.outer(Ld, np.eye(5)[0])
            for phi in np.linspace(0.1, 2 * math.pi, 9):
                zz = z + 0.05 * np.exp(1j * phi)
                ratio = np.linalg.det(zz * np.eye(5) - Ad) / (zz - z) ** 5
                e_dob = max(e_dob, abs(ratio - 1))
    n = len(sets)
    return [
        compare(
            "mfc.ff-link-poles",
            "Eqs. 3.46-3.48",
            "each link's closed FF loop has the characteristic polynomial (s + 2 pi f_gFF)^4",
            expected=0.0,
            value=e_ff,
            rtol=0,
            atol=1e-8,
            detail=f"max |det(sI-A_cl)/(s+w)^4 - 1| on test points, gains solved from the link "
            f"model; {n_pre} preset links (Tables 3.3-3.5 with Table 3.3's J_a and with J_a "
            f"from M) and {n - n_pre} seeded random links",
        ),
        compare(
            "mfc.ff-gains-eq3.48",
            "Eq. 3.48, erratum 7",
            "the derived FF gains equal Eq. 3.48 read with J_min = J_mn, omega_min = omega_mn",
            expected=0.0,
            value=e_348,
            rtol=0,
            atol=1e-10,
            detail=f"max relative difference over {n} links",
        ),
        compare(
            "mfc.observer-poles",
            "Eqs. 3.64-3.67",
            "each observer's error dynamics has the characteristic polynomial (s + 2 pi f_gOB)^5",
            expected=0.0,
            value=e_ob,
            rtol=0,
            atol=1e-8,
            detail=f"A_o - l C with l solved from the link model; {n} links",
        ),
        compare(
            "mfc.observer-gains-eq3.67",
            "Eq. 3.67, erratum 7",
            "the derived observer gains equal Eq. 3.67 (omega_an = K_cn/J_an)",
            expected=0.0,
            value=e_367,
            rtol=0,
            atol=1e-10,
            detail=f"max relative difference over {n} links",
        ),
        compare(
            "mfc.observer-discrete-poles",
            "Eq. 3.67 (sampled)",
            "the ZOH-exact discrete observers have their error poles at exp(-2 pi f_gOB Ts)^5 "
            "(project's discrete counterpart of Eq. 3.67)",
            expected=0.0,
            value=e_dob,
            rtol=0,
            atol=1e-6,
            detail="det(zI - Phi + L_d C)/(z - z0)^5 - 1 on a circle of radius 0.05 around "
            "z0; Ts = 125 us, both presets' links",
        ),
    ]


def _fb_torque_gains(d: mfc.MFCDesign) -> tuple[np.ndarray, np.ndarray]:
    """``dT_FB/dtheta_m`` and ``dT_FB/d(theta_m'-hat)`` of each link from the controller step.

    Taken from the discrete controller's ``T_LFB``/``T_UFB`` diagnostics (its Eq. 3.76), the
    rate being the observer's motor-rate state (observer state 1).
    """
    ctrl = mfc.discrete_controller(d)
    s = ca.SX.sym("s", ctrl.n_state)
    th = ca.SX.sym("th", 2)
    diag = ctrl.step(s, list(d.pose), th)[2]
    names = ctrl.diag_names
    T = ca.vertcat(diag[names.index("T_LFB")], diag[names.index("T_UFB")])
    idx = [mfc.STATE_SLICES[f"obs_{k}"].start + 1 for k in "LU"]
    f = ca.Function("fbjac", [s, th], [ca.jacobian(T, th), ca.jacobian(T, s)])
    J_th, J_s = (np.array(v) for v in f(np.zeros(ctrl.n_state), np.zeros(2)))
    return np.diag(J_th), J_s[[0, 1], idx]


@register("mfc.fb-rigid-double-pole", "mfc.fb-flexible-poles")
def _fb_rows() -> list[Row]:
    err = 0.0
    lines = []
    for name in _PRESETS:
        d = mfc.design_mfc(load_preset(name))
        k_th, k_w = _fb_torque_gains(d)
        for i, (link, ld) in enumerate(zip("LU", d.links, strict=True)):
            # the controller's own PD torque (Eq. 3.76) on the rigid J_T: J_T theta_m'' =
            # k_th theta_m + k_w theta_m' (FF model fixed), against (s + w_gFB/2)^2
            A = np.array([[0.0, 1.0], [k_th[i] / ld.J_T, k_w[i] / ld.J_T]])
            err = max(err, _poly_err(A, [math.pi * ld.f_gFB] * 2))
            p = mfc_gains.fb_flexible_poles(ld.J_m, ld.K_c, ld.N, ld.J_a, ld.K_PFB, ld.K_VFB)
            osc = p[np.abs(p.imag) > 1e-6]
            zeta = float(-osc.real[0] / abs(osc[0]))
            lines.append(
                f"{name} {link}: {abs(osc[0].imag) / (2 * math.pi):.1f} Hz zeta {zeta:.3f}, "
                f"real {', '.join(f'{v.real:.1f}' for v in p[np.abs(p.imag) <= 1e-6])} 1/s"
            )
    return [
        compare(
            "mfc.fb-rigid-double-pole",
            "Eqs. 3.78-3.79 (project's property)",
            "K_P = K_V/4 places a double pole at -K_V/2 on the rigid total inertia J_T "
            "(the thesis states no FB pole placement; this is the only reading as one)",
            expected=0.0,
            value=err,
            rtol=0,
            atol=1e-9,
            detail="the controller's PD torque (T_LFB, T_UFB of the discrete step, "
            "differentiated by theta_m and by the observer's motor rate) on J_T: its "
            "characteristic polynomial against (s + K_V/2)^2 with K_V = 2 pi f_gFB; both presets",
        ),
        note(
            "mfc.fb-flexible-poles",
            "Eqs. 3.76-3.79",
            "poles of the PD loop alone on each flexible link (isolated, J_a at the pose)",
            value="; ".join(lines),
            detail="not a pole placement: the PD leaves a lightly damped pair on each link",
        ),
    ]


# --- decoupling ------------------------------------------------------------------------------
def _ff_linear(d: mfc.MFCDesign) -> tuple[np.ndarray, np.ndarray]:
    """Linearization of the controller's closed FF loop at rest at the pose."""
    f = mfc.ff_model_function(d)
    x = ca.SX.sym("x", 8)
    r = ca.SX.sym("r", 2)
    dx = f(x, r)[0]
    J = ca.Function("mfc_fflin", [x, r], [ca.jacobian(dx, x), ca.jacobian(dx, r)])
    ctrl = mfc.discrete_controller(d)
    th0 = mfc_analysis.controller_rest_angles(ctrl)
    x0 = np.array(ctrl.init(th0)).ravel()[:8]
    A, B = (np.array(v) for v in J(x0, list(d.pose)))
    return A, B


def _designs_for_decoupling():
    for name in _PRESETS:
        ps = load_preset(name)
        yield name, mfc.design_mfc(ps)
        yield (
            name + " (Eq. 3.30 frozen, g = 0)",
            mfc.design_mfc(ps.replace(arm=replace(ps.arm, g=0.0)), inertia="preset"),
        )
    for k, (ps, pose) in enumerate(_random_paramsets(3)):
        yield f"random {k}", mfc.design_mfc(ps, pose=pose)


@register(
    "mfc.ff-model-poles",
    "mfc.decoupling-offdiag",
    "mfc.decoupling-diag-eq3.47",
    "mfc.loop-prefactor-eq3.62",
)
def _decoupling_rows() -> list[Row]:
    e_pole = off = diag = e_pref = 0.0
    names = []
    f = np.logspace(-1, 3, 60)
    for name, d in _designs_for_decoupling():
        names.append(name)
        A, B = _ff_linear(d)
        wL, wU = 2 * math.pi * d.L.f_gFF, 2 * math.pi * d.U.f_gFF
        e_pole = max(e_pole, _poly_err(A, [wL] * 4 + [wU] * 4))
        for fk in f:
            s = 2j * math.pi * fk
            H = np.linalg.solve(s * np.eye(8) - A, B)[[2, 6], :]
            gL, gU = wL**4 / (s + wL) ** 4, wU**4 / (s + wU) ** 4
            off = max(off, abs(H[0, 1]), abs(H[1, 0]))
            diag = max(diag, abs(H[0, 0] - gL), abs(H[1, 1] - gU))
        J = mfc.compensation_loop_matrix(d)
        Jn = J / np.diag(J)[:, None]
        e_pref = max(e_pref, abs(1 / np.linalg.det(Jn) / d.loop_prefactor - 1))
    who = ", ".join(names)
    return [
        compare(
            "mfc.ff-model-poles",
            "Eqs. 3.48-3.63",
            "the 8-state FF model with the decoupling compensation has the characteristic "
            "polynomial (s + 2 pi f_gLFF)^4 (s + 2 pi f_gUFF)^4",
            expected=0.0,
            value=e_pole,
            rtol=0,
            atol=1e-7,
            detail=f"linearized closed FF loop of the controller at rest; {who}",
        ),
        compare(
            "mfc.decoupling-offdiag",
            "Sec. 3.3.2",
            "theta_arefU -> theta_aLFF and theta_arefL -> theta_aUFF are identically zero",
            expected=0.0,
            value=off,
            rtol=0,
            atol=1e-12,
            detail=f"max |H| on 60 frequencies 0.1 Hz - 1 kHz; {who}",
        ),
        compare(
            "mfc.decoupling-diag-eq3.47",
            "Eq. 3.47",
            "each diagonal transfer function equals w_g^4/(s + w_g)^4",
            expected=0.0,
            value=diag,
            rtol=0,
            atol=1e-10,
            detail=f"max |H_ii - G_i| on 60 frequencies (|G_i| <= 1; relative differences reach "
            f"1e-7 only where |G| ~ 1e-9); {who}",
        ),
        compare(
            "mfc.loop-prefactor-eq3.62",
            "Eqs. 3.62-3.63",
            "the compensation torques solve a 2x2 loop whose factor is "
            "omega_LL omega_UU / (omega_LL omega_UU - omega_LU omega_UL)",
            expected=0.0,
            value=e_pref,
            rtol=0,
            atol=1e-9,
            detail="1/det of the diagonal-normalized solve matrix of the derived compensation "
            "vs the printed prefactor (relative); the rest of 3.62-3.63 is garbled in the text",
        ),
    ]


@register("mfc.ff-model-eq3.30")
def _ff_model_forms() -> list[Row]:
    """Check that the FF model's two forms agree to 1st order.

    Eq. 3.26 at the FF state against Eq. 3.30 + a_g.
    """
    err = 0.0
    names = []
    sets = [(n, load_preset(n), mfc.DEFAULT_POSE) for n in _PRESETS]
    sets += [(f"random {k}", ps, pose) for k, (ps, pose) in enumerate(_random_paramsets(3))]
    xs, Ts = ca.SX.sym("x", 8), ca.SX.sym("T", 2)
    for name, ps, pose in sets:
        names.append(name)
        d = mfc.design_mfc(ps, pose=pose)  # J_a and the ratios from M at the pose
        ctrl = mfc.discrete_controller(d)
        th0 = mfc_analysis.controller_rest_angles(ctrl)
        x0 = np.array(ctrl.init(th0)).ravel()[:8]
        T0 = np.array(ctrl.T_hold(th0)).ravel()
        lin = []
        for dd in (d, replace(d, ff_nonlinear=False)):
            f = mfc.ff_open_loop_function(dd)
            dx = f(xs, Ts)
            J = ca.Function("ffj", [xs, Ts], [dx, ca.jacobian(dx, xs), ca.jacobian(dx, Ts)])
            lin.append([np.array(v) for v in J(x0, T0)])
        (f1, A1, B1), (f2, A2, B2) = lin
        err = max(
            err,
            float(np.max(np.abs(A1 - A2)) / np.max(np.abs(A1))),
            float(np.max(np.abs(B1 - B2)) / np.max(np.abs(B1))),
            # both at rest with the holding torque (scaled like the A entries times 1 rad)
            float(np.max(np.abs(np.r_[f1.ravel(), f2.ravel()])) / np.max(np.abs(A1))),
        )
    return [
        compare(
            "mfc.ff-model-eq3.30",
            "Eqs. 3.26, 3.30, 3.41",
            "the FF model of Eq. 3.30 (ratios frozen at the pose) with a_g = W G (Eq. 3.41) is "
            "the linearization of the nonlinear FF model (Eq. 3.26 at the FF state) at rest "
            "at the pose",
            expected=0.0,
            value=err,
            rtol=0,
            atol=1e-9,
            detail="max relative difference of the two forms' A, B (8x8, 8x2) and rest "
            "derivative at the controller's rest state with its holding torque, J_a from M; "
            f"{', '.join(names)}",
        )
    ]


@register("mfc.bumpless-init")
def _bumpless() -> list[Row]:
    """Init at measured motor angles + one step: nothing moves, the holding torque comes out."""
    err = 0.0
    cases = []
    for name in _PRESETS:
        ps = load_preset(name)
        for comp in (True, False):
            d = mfc.design_mfc(ps, compensation=comp)
            ctrl = mfc.discrete_controller(d, delay=1)
            th_rest = mfc_analysis.controller_rest_angles(ctrl)
            # at the design pose's rest angles and 25/-25 mrad of load angle away from them
            for th in (th_rest, th_rest + np.array([0.025 * d.L.N, -0.025 * d.U.N])):
                s0 = np.array(ctrl.init(th)).ravel()
                s1, T, _ = (np.array(v).ravel() for v in ctrl.step(s0, s0[[2, 6]], th))
                T0 = np.array(ctrl.T_hold(th)).ravel()
                err = max(
                    err,
                    float(np.max(np.abs(s1 - s0) / np.maximum(1.0, np.abs(s0)))),
                    float(np.max(np.abs(T - T0) / np.abs(T0))),
                )
            cases.append(f"{name} {'with' if comp else 'without'} T_refCFF")
    return [
        compare(
            "mfc.bumpless-init",
            "issue 9 item 4 (project's property)",
            "the controller started at measured motor angles (init) is at rest: one step "
            "leaves its state unchanged and outputs the gravity holding torque G(theta_a)/N",
            expected=0.0,
            value=err,
            rtol=0,
            atol=1e-9,
            detail="max relative change of the 42 states (delay 1) and of the torque against "
            "G/N at the FF model's rest angles, reference = the FF load angles; two motor-angle "
            f"points each; {', '.join(cases)}",
        )
    ]


@register("mfc.decoupling-gravity-step")
def _gravity_step() -> list[Row]:
    ps = load_preset("thesis-2link")
    d = mfc.design_mfc(ps)
    f = mfc.ff_model_function(d)
    ctrl = mfc.discrete_controller(d)
    x = np.array(ctrl.init(mfc_analysis.controller_rest_angles(ctrl))).ravel()[:8]
    u0 = x[6]
    r = np.array(d.pose) + np.array([0.01, 0.0])  # 10 mrad step on link L only
    xs = ca.SX.sym("x", 8)
    h = 20e-6
    step = ca.Function("ffstep", [xs], [rk4(lambda z: f(z, r)[0], xs, h)])
    X = np.array(step.mapaccum("ffrun", 25000)(x)).T  # 0.5 s
    dev = float(np.max(np.abs(X[:, 6] - u0)))
    moved = float(X[-1, 2] - x[2])
    return [
        compare(
            "mfc.decoupling-gravity-step",
            "Sec. 3.3.2",
            "with gravity, a step on link L's reference leaves link U's FF angle unmoved",
            expected=0.0,
            value=dev,
            rtol=0,
            atol=1e-10,
            detail=f"nonlinear FF model (M, C, G at the FF state), 10 mrad step on theta_arefL "
            f"(link L moved {moved * 1e3:.3f} mrad), RK4 h = 20 us over 0.5 s; max "
            "|theta_aUFF - theta_aUFF(0)| [rad]",
        ),
    ]


@register("mfc.comp-eq3.60")
def _eq360() -> list[Row]:
    """Eqs. 3.60-3.61 with their printed coefficients against the derived compensation."""
    err = 0.0
    rng = np.random.default_rng(_SEED + 2)
    for name in _PRESETS:
        ps = load_preset(name)
        d = mfc.design_mfc(ps.replace(arm=replace(ps.arm, g=0.0)), inertia="preset")
        f = mfc.ff_model_function(d)
        L, U = d.L, d.U
        K_JL, K_JU = L.K_c / (L.J_m * L.N**2), U.K_c / (U.J_m * U.N**2)
        w_LC1, w_LC2 = L.J_a / L.N * d.omega_LU, L.J_a / (L.N * K_JL) * d.omega_LU
        w_UC1, w_UC2 = U.J_a / U.N * d.omega_UL, U.J_a / (U.N * K_JU) * d.omega_UL
        for _ in range(20):
            x = rng.normal(size=8) * np.array([5, 50, 0.05, 0.5, 5, 50, 0.05, 0.5])
            r = rng.normal(size=2) * 0.05
            dx, _, T_c, _ = (np.array(v).ravel() for v in f(x, r))
            sL = x[0] / L.N - x[2]
            sU = x[4] / U.N - x[6]
            ddsL = dx[1] / L.N - dx[3]
            ddsU = dx[5] / U.N - dx[7]
            pL = w_LC1 * sU + w_LC2 * ddsU
            pU = w_UC1 * sL + w_UC2 * ddsL
            scale = np.max(np.abs([pL, pU])) + 1e-12
            err = max(err, abs(T_c[0] - pL) / scale, abs(T_c[1] - pU) / scale)
    return [
        compare(
            "mfc.comp-eq3.60",
            "Eqs. 3.60-3.61",
            "the derived compensation torques equal omega_C1 theta_s + omega_C2 theta_s'' of "
            "the other link with the printed omega_LC1, omega_LC2, omega_UC1, omega_UC2",
            expected=0.0,
            value=err,
            rtol=0,
            atol=1e-9,
            detail="gravity-free Eq. 3.30 FF model (a'_g = 0), theta_s'' from the model with "
            "the total FF torque (the algebraic loop of 3.62-3.63), 40 random states; "
            "relative to the torque's size",
        )
    ]


# --- Sec. 3.5 ---------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _case(name: str, variant: str = "dc-on", own: bool = True) -> mfc_sim.CaseResult:
    return mfc_sim.run_case(name, variant=variant, own_runs=own)


@register("mfc.independence", "mfc.tip-line-deviation")
def _independence() -> list[Row]:
    comp, unc = _case("nominal"), _case("uncompensated")
    rows = []
    ratio = max(
        comp.metrics[k]["coupling_dev_rad"] / unc.metrics[k]["coupling_dev_rad"] for k in "LU"
    )
    txt = ", ".join(
        f"{k}: {comp.metrics[k]['coupling_dev_rad'] * 1e6:.2f} vs "
        f"{unc.metrics[k]['coupling_dev_rad'] * 1e6:.1f} urad"
        for k in "LU"
    )
    rows.append(
        compare(
            "mfc.independence",
            "Sec. 3.5, Figs. 3.8-3.9",
            "link L and link U perform independently: compensated coupling deviation below "
            "10 % of the uncompensated one (criterion of the issue)",
            expected=0.0,
            value=ratio,
            rtol=0,
            atol=0.1,
            detail=f"larger ratio of the two links; peak coupling deviation {txt}; nonlinear "
            "plant, 40 mm line in 0.4 s, 17-bit encoders, one-tick delay, DC on",
        )
    )
    ps = load_preset("thesis-2link")
    same = mfc_sim.run_case(
        "nominal", ps=ps.replace(gains=replace(ps.gains, f_gUFF=ps.gains.f_gLFF)), own_runs=False
    )
    rows.append(
        note(
            "mfc.tip-line-deviation",
            "Sec. 3.5, Figs. 3.2-3.3, 3.8-3.9",
            "the end effector's deviation from the commanded straight line",
            value=f"{unc.metrics['tip']['line_dev_mm']:.3f} mm uncompensated, "
            f"{comp.metrics['tip']['line_dev_mm']:.3f} mm compensated (Table 3.4: f_gLFF = 8, "
            f"f_gUFF = 19 Hz), {same.metrics['tip']['line_dev_mm']:.3f} mm compensated with "
            "f_gUFF = f_gLFF = 8 Hz",
            detail="the bow comes from the two links' different FF bandwidths (the joints lag "
            "their references differently), not from the coupling",
        )
    )
    return rows


@register("mfc.disturbance-ss")
def _disturbance() -> list[Row]:
    on, off = _case("disturbance", "dc-on", False), _case("disturbance", "dc-off", False)
    ratio = max(abs(on.metrics[k]["ss_error_rad"] / off.metrics[k]["ss_error_rad"]) for k in "LU")
    txt = ", ".join(
        f"{k}: {on.metrics[k]['ss_error_rad'] * 1e6:.2f} vs "
        f"{off.metrics[k]['ss_error_rad'] * 1e6:.0f} urad"
        for k in "LU"
    )
    return [
        compare(
            "mfc.disturbance-ss",
            "Sec. 3.5, Figs. 3.10-3.11",
            "under a step load disturbance the position converges to the goal (DC on): "
            "steady-state error below 1 % of the one without disturbance compensation",
            expected=0.0,
            value=ratio,
            rtol=0,
            atol=0.01,
            detail=f"step -10 % of each link's gravity torque at 0.7 s, error averaged over the "
            f"last 20 ms of 2 s; {txt}",
        )
    ]


#: Torque limits of the saturation row [N m]: about 97 % of the nominal move's unlimited peak
#: torques (0.1186 / 0.0653 N m without quantization; the holding torques are 0.093 / 0.060).
_SAT_LIMITS = (0.115, 0.063)


@register("mfc.saturation-windup")
def _saturation() -> list[Row]:
    ps = load_preset("thesis-2link")
    lim = {
        f"drive_{k}": replace(ps[f"drive_{k}"], T_max=t)
        for k, t in zip("LU", _SAT_LIMITS, strict=True)
    }
    # delay 0 and ideal encoders: the torque the observers integrate is the one limited in
    # the same tick, and no quantization noise touches the limit
    o = replace(mfc_sim.SimOptions(), delay=0, quantize=False, duration=1.2)
    r = mfc_sim.run_case("nominal", ps=ps.replace(**lim), opts=o, own_runs=False)
    b = r.both
    late = b.t >= b.t[-1] - 0.1
    frac, over, late_err, t_ad = [], [], [], []
    for i, k in enumerate("LU"):
        frac.append(float(np.mean(np.abs(b.T[:, i]) >= _SAT_LIMITS[i] * (1 - 1e-9))))
        over.append(float(np.max(np.abs(b.T[:, i])) / _SAT_LIMITS[i] - 1))
        move = abs(b.ref[-1, i] - b.ref[0, i])
        late_err.append(float(np.max(np.abs(b.theta_a[late, i] - b.ref[-1, i])) / move))
        t_ad.append(float(np.max(np.abs(b.d(f"T_ad{k}_hat")))))
    value = max(late_err)
    ok = all(f > 0 for f in frac) and max(over) <= 1e-12 and value < 0.01
    return [
        Row(
            "mfc.saturation-windup",
            "Secs. 3.4-3.5 (project's property)",
            "with the torque limit active during the move, the limit holds, the observers "
            "(fed the limited torque) do not wind up and the load angles come back to the "
            "goal: error over the last 100 ms of 1.2 s below 1 % of the move",
            "< 0.01, limit active and held",
            value,
            "error/move < 0.01; saturated time > 0; |T| <= T_max",
            "PASS" if ok else "FAIL",
            detail=f"T_max = {_SAT_LIMITS[0]}/{_SAT_LIMITS[1]} N m (L/U), nominal move, delay 0, "
            f"no quantization; limited {frac[0] * 100:.1f}/{frac[1] * 100:.1f} % of the time; "
            f"peak |T|/T_max - 1 = {max(over):.1e}; late error/move "
            f"{late_err[0]:.2e}/{late_err[1]:.2e}; overshoot "
            f"{r.metrics['L']['overshoot_pct']:.2f}/{r.metrics['U']['overshoot_pct']:.2f} %; "
            f"peak |T_ad-hat| {t_ad[0]:.3f}/{t_ad[1]:.3f} N m",
        )
    ]


@register("mfc.spring-error-stable", "mfc.dc-thesis-literal", "mfc.robustness-boundary")
def _robustness() -> list[Row]:
    ps = load_preset("thesis-2link")
    d = mfc.design_mfc(ps)
    ctrl = mfc.discrete_controller(d, delay=1)
    rho20 = mfc_analysis.spectral_radius(mfc_analysis.scaled_plant(ps, 0.2, 0.0), ctrl)
    case = _case("spring-error", "dc-on", False)
    peak = max(case.metrics[k]["peak_torque_Nm"] for k in "LU")
    ssL, ssU = (case.metrics[k]["ss_error_rad"] * 1e3 for k in "LU")
    stable = rho20 < 1.0 and peak < min(d.L.T_max, d.U.T_max)
    rows = [
        Row(
            "mfc.spring-error-stable",
            "Sec. 3.5, Figs. 3.12-3.13",
            "the loop stays stable with +20 % spring constant in the plant",
            "rho < 1",
            rho20,
            "rho < 1, no torque limit reached",
            "PASS" if stable else "FAIL",
            detail=f"spectral radius of the linearized sampled loop (delay 1 tick) = "
            f"{rho20:.6f}; simulated peak torque {peak:.3f} N m; the load angle ends "
            f"{ssL:.2f}/{ssU:.2f} mrad off (L/U): the gravity sag through the stiffer "
            "spring, unobservable from the motor angle",
        )
    ]
    lit = mfc.discrete_controller(mfc.design_mfc(ps, dc_coupling_aware=False), delay=1)
    rho_lit = mfc_analysis.spectral_radius(ps, lit)
    rows.append(
        note(
            "mfc.dc-thesis-literal",
            "Eqs. 3.68-3.69 (project's finding)",
            "the disturbance compensation with T_ad-hat taken literally (other link's "
            "spring-torque deviation left in) is unstable with this arm",
            value=f"spectral radius {rho_lit:.6f} (coupling-aware: "
            f"{mfc_analysis.spectral_radius(ps, ctrl):.6f})",
            detail=f"nominal plant, pose {d.pose}, r_LU r_UL = {d.r_LU * d.r_UL:.3f}",
        )
    )
    grid = mfc_analysis.robustness_grid(
        ps, ctrl, np.linspace(-0.3, 0.3, 7), np.linspace(-0.3, 0.3, 7)
    )
    parts = []
    for ej, lo, hi in grid.boundary():
        rng_txt = "none" if lo is None else f"{lo * 100:+.0f}..{hi * 100:+.0f} %"
        parts.append(f"J {ej * 100:+.0f} %: K_c {rng_txt}")
    rows.append(
        note(
            "mfc.robustness-boundary",
            "Sec. 3.5 (item 6 of the issue)",
            "stable spring-error range per inertia error (spectral radius < 1, 10 % grid)",
            value="; ".join(parts),
            detail="thesis-2link, DC on, one-tick delay; see servoforge design --robustness",
        )
    )
    return rows


@register("mfc.inertia-error", "mfc.thesis-inertias", "mfc.discrete-vs-continuous")
def _inertia_rows() -> list[Row]:
    err = _case("inertia-error")
    ps = load_preset("thesis-2link-inertia")
    ref = mfc_sim.run_case("nominal", ps=ps)
    keys = (
        ("coupling_dev_rad", 1e6, "urad coupling dev."),
        ("ss_error_rad", 1e6, "urad ss error"),
        ("peak_torque_Nm", 1.0, "N m peak torque"),
    )
    parts = []
    for k in "LU":
        for key, scale, unit in keys:
            a, b = ref.metrics[k][key] * scale, err.metrics[k][key] * scale
            parts.append(f"{k} {unit} {b:.3g} (no error {a:.3g})")
    tp = _case("thesis-inertias")
    rows = [
        note(
            "mfc.inertia-error",
            "Sec. 3.5, Figs. 3.14-3.15",
            "with a 5 % load-inertia error (Table 3.5 gains) the response degrades",
            value="; ".join(parts),
            detail="plant masses +5 % (J_a +5 % at every pose, gravity +5 %); the first ms "
            "after start saturate link U (the observers meet 5 % more gravity)",
        ),
        note(
            "mfc.thesis-inertias",
            "Table 3.3, erratum 8",
            "FF model and observers with Table 3.3's J_a against the plant built from masses",
            value=", ".join(
                f"{k}: coupling dev. {tp.metrics[k]['coupling_dev_rad'] * 1e3:.1f} mrad, "
                f"ss error {tp.metrics[k]['ss_error_rad'] * 1e3:.2f} mrad"
                for k in "LU"
            ),
            detail=f"Table 3.3 J_a = 0.0693/0.0085 against M-derived "
            f"{mfc.design_mfc(load_preset('thesis-2link')).L.J_a:.4f}/"
            f"{mfc.design_mfc(load_preset('thesis-2link')).U.J_a:.4f} kg m^2 at the pose",
        ),
    ]
    # discrete vs continuous controller, nominal case, no quantization and no delay
    base = load_preset("thesis-2link")
    d = mfc.design_mfc(base)
    ctrl = mfc.discrete_controller(d, delay=0)
    o = replace(mfc_sim.SimOptions(), quantize=False, delay=0, duration=0.6)
    cmd = mfc_sim.spot_weld_command(base, duration=o.duration)
    rd = mfc_sim.simulate_closed_loop(base, ctrl, cmd, o)
    rc = mfc_sim.simulate_continuous(base, ctrl, cmd, substeps=4)
    t = rc.t
    raw = np.max(np.abs(rc.theta_a - rd.theta_a), axis=0)
    # ZOH equivalence: the sampled loop runs half a sample ahead of the continuous one
    shifted = np.array([np.interp(t + ctrl.Ts / 2, t, rc.theta_a[:, i]) for i in (0, 1)]).T
    al = np.max(np.abs(shifted - rd.theta_a)[:-1], axis=0)
    unc = _case("uncompensated")
    peak = np.array([unc.metrics[k]["coupling_dev_rad"] for k in "LU"])
    rows.append(
        compare(
            "mfc.discrete-vs-continuous",
            "issue 9 item 4 (project's target)",
            "discrete controller vs continuous: load-angle difference below 1 % of the peak "
            "(uncompensated) coupling deviation, after the ZOH's half-sample alignment",
            expected=0.0,
            value=float(np.max(al / peak)),
            rtol=0,
            atol=0.01,
            detail=f"aligned {al[0] * 1e6:.3f}/{al[1] * 1e6:.3f} urad, raw {raw[0] * 1e6:.1f}/"
            f"{raw[1] * 1e6:.1f} urad (L/U) against {peak[0] * 1e6:.1f}/{peak[1] * 1e6:.1f} "
            "urad; nominal case, no quantization or delay; continuous: plant + controller "
            "RK4 at Ts/4",
        )
    )
    return rows
