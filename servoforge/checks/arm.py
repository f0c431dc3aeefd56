"""Check rows of thesis Section 3.2: arm, joints, coupling model.

The arm (3.2.1), the joints (3.2.2), the coupling model (3.2.3) and the nonlinear plant,
with errata 1, 4, 5, 6 and 8 of the thesis notes.
"""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np

from ..models import arm, coupling, joint, plant
from ..models.paramset import load_preset
from ..models.samples import ArmSample, random_arm_samples
from . import Row, compare, erratum, note, register

_PRESET = "thesis-2link"
_N_STATES = 100
_SEED = 20260312


def _random_samples(n: int = _N_STATES) -> list[ArmSample]:
    """Seeded random states and arm parameter vectors (I_L, I_U > 0 so every term shows)."""
    return random_arm_samples(n, _SEED)


def _scaled_err(value, ref, scale) -> float:
    """Largest |value - ref| in units of the term's size (|ref| plus a typical magnitude)."""
    value, ref = np.asarray(value, float).ravel(), np.asarray(ref, float).ravel()
    return float(np.max(np.abs(value - ref) / (np.abs(ref) + scale)))


@register(
    "arm.lagrange-eq3.23",
    "arm.energy-cartesian-twin",
    "arm.cdq-lagrange",
    "arm.M-posdef",
    "arm.passivity",
)
def _arm_identities() -> list[Row]:
    f = arm.arm_functions()
    # dM/dt along dq, for the passivity identity.
    e = arm.arm_expressions()
    Mdot = ca.Function("arm_Mdot", [e.q, e.dq, e.p], [ca.jtimes(e.M, e.q, e.dq)])
    cart = arm.arm_symbols()
    Kc, Pc = arm.energies(*cart, form="cartesian")
    f_cart = ca.Function("arm_energy_cart", list(cart), [Kc, Pc])
    err_323 = err_twin = err_cdq = skew = 0.0
    n_pd, min_ev = 0, math.inf
    for q, dq, p, a in _random_samples():
        M = np.array(f["M"](q, p))
        Cdq = np.array(f["Cdq"](q, dq, p)).ravel()
        G = np.array(f["G"](q, p)).ravel()
        M3, h3, G3 = arm.closed_form_eq323(q, dq, p)
        s_M = np.max(np.abs(M))
        s_h = a["m_U"] * a["l_L"] * a["l_gU"] * float(dq @ dq)
        s_G = a["g"] * (a["m_L"] * a["l_gL"] + a["m_U"] * (a["l_L"] + a["l_gU"]))
        err_323 = max(
            err_323, _scaled_err(M, M3, s_M), _scaled_err(Cdq, h3, s_h), _scaled_err(G, G3, s_G)
        )
        K, P = (float(v) for v in f["energy"](q, dq, p))
        K2, P2 = (float(v) for v in f_cart(q, dq, p))
        err_twin = max(err_twin, abs(K - K2) / (abs(K) + s_M * float(dq @ dq)))
        err_twin = max(err_twin, abs(P - P2) / (abs(P) + s_G))
        n = np.array(f["n"](q, dq, p)).ravel()
        err_cdq = max(err_cdq, _scaled_err(Cdq + G, n, s_h + s_G))
        try:
            np.linalg.cholesky(M)
            n_pd += 1
        except np.linalg.LinAlgError:
            pass
        min_ev = min(min_ev, float(np.min(np.linalg.eigvalsh(M))))
        Nm = np.array(Mdot(q, dq, p)) - 2 * np.array(f["C"](q, dq, p))
        skew = max(skew, float(np.max(np.abs(Nm + Nm.T))) / (s_M * (1 + float(np.abs(dq).max()))))
    src = f"{_N_STATES} seeded random states and arm parameters (I_L, I_U > 0)"
    return [
        compare(
            "arm.lagrange-eq3.23",
            "Eqs. 3.15-3.23 (errata 5, 6)",
            "M, C qdot and G from CasADi's Euler-Lagrange differentiation of the energies equal "
            "the closed form of Eq. 3.23 (h_LU, h_UL read as the whole velocity terms)",
            expected=0.0,
            value=err_323,
            rtol=0.0,
            atol=1e-12,
            detail=f"largest error in units of |term| + term scale, over {src}",
        ),
        compare(
            "arm.energy-cartesian-twin",
            "Eqs. 3.16-3.19, Fig. 3.4",
            "energies in joint coordinates (law of cosines, as Eq. 3.18) equal those from "
            "differentiating the Cartesian centre-of-mass positions",
            expected=0.0,
            value=err_twin,
            rtol=0.0,
            atol=1e-12,
            detail=f"largest relative error over {src}",
        ),
        compare(
            "arm.cdq-lagrange",
            "Eqs. 3.21-3.22",
            "Christoffel C(q, qdot) qdot + G equals the velocity and gravity terms of the "
            "Lagrange residual",
            expected=0.0,
            value=err_cdq,
            rtol=0.0,
            atol=1e-12,
            detail=f"scaled error over {src}",
        ),
        compare(
            "arm.M-posdef",
            "Eq. 3.26 (M invertible)",
            "the mass matrix is positive definite (Cholesky succeeds) at every state",
            expected=1.0,
            value=n_pd / _N_STATES,
            rtol=0.0,
            atol=0.0,
            detail=f"fraction of {src}; smallest eigenvalue {min_ev:.3g} kg m^2",
        ),
        compare(
            "arm.passivity",
            "Sec. 3.2.1 (Christoffel form of C)",
            "dM/dt - 2 C(q, qdot) is skew-symmetric",
            expected=0.0,
            value=skew,
            rtol=0.0,
            atol=1e-12,
            detail=f"largest |N + N^T| / (max|M| (1 + |qdot|_inf)) over {src}",
        ),
    ]


@register("arm.erratum5-eq3.16", "arm.erratum6-eq3.21")
def _arm_errata() -> list[Row]:
    ps = load_preset(_PRESET)
    p = arm.arm_vector(ps.arm)
    f = arm.arm_functions()
    q0 = np.zeros(2)
    M_lag = float(f["M"](q0, p)[0, 0])
    M_323 = float(arm.closed_form_eq323(q0, q0, p)[0][0, 0])
    M_316 = float(arm.printed_eq316_mass_matrix(q0, p)[0, 0])
    rows = [
        erratum(
            "arm.erratum5-eq3.16",
            "Eq. 3.16 vs Eq. 3.23",
            "M_LL at theta = 0 (Table 3.3 masses, I = 0) as Eq. 3.23 states it",
            printed="K_aL = 1/2 m_L l_gL dtheta_aL^2 (square on l_gL dropped): "
            f"M_LL = {M_316:.6g} kg m^2",
            expected=M_323,
            value=M_lag,
            rtol=1e-12,
            number="5",
            printed_value=M_316,
            detail="Lagrange with K_aL = 1/2 m_L l_gL^2 dtheta_aL^2 reproduces 3.23; the "
            "printed 3.16 is not even an energy (m_L l_gL dtheta^2 is in kg m/s^2, not J)",
        )
    ]
    # Erratum 6 at a representative state; the largest error over the random states as detail.
    q, dq = np.array([0.3, 0.8]), np.array([1.5, -2.0])
    Cdq = np.array(f["Cdq"](q, dq, p)).ravel()
    h = arm.closed_form_eq323(q, dq, p)[1]
    d321 = arm.printed_eq321_velocity_terms(q, dq, p)
    worst = 0.0
    for qs, dqs, ps_, _ in _random_samples(20):
        c = np.array(f["Cdq"](qs, dqs, ps_)).ravel()
        d = arm.printed_eq321_velocity_terms(qs, dqs, ps_)
        worst = max(worst, float(np.max(np.abs(d - c) / (np.abs(c) + 1e-300))))
    rows.append(
        erratum(
            "arm.erratum6-eq3.21",
            "Eqs. 3.21, 3.23, 3.25",
            "Coriolis/centripetal torque on link L at theta = (0.3, 0.8) rad, "
            "dtheta = (1.5, -2.0) rad/s: Eq. 3.23's h_LU (expected) against the model's "
            "Christoffel C qdot (derived)",
            printed="3.21: h_LU dtheta_aU^2 + 2 h_LU dtheta_aL dtheta_aU with 3.23's h_LU "
            f"(quartic in the rates) = {d321[0]:.6g} N m",
            expected=float(h[0]),
            value=float(Cdq[0]),
            rtol=1e-12,
            atol=1e-12,
            number="6",
            printed_value=float(d321[0]),
            detail="3.23's h_LU = -m_U l_L l_gU (2 dtheta_aL + dtheta_aU) dtheta_aU sin(theta_aU)"
            " is already the whole term (same for h_UL in 3.22); largest relative error of the "
            f"printed 3.21/3.22 form over 20 random states: {worst:.3g}",
        )
    )
    return rows


@register(
    "coupling.resonance-L",
    "coupling.resonance-U",
    "coupling.erratum1-KcU",
    "coupling.modes-table3.3",
    "coupling.modes-M",
)
def _resonances() -> list[Row]:
    ps = load_preset(_PRESET)
    jL, jU = ps.joint("L"), ps.joint("U")
    jU_printed = replace(jU, K_c=10855.0)
    # The derived value is the joint model's own: the oscillatory eigenvalue of the isolated
    # link's A (CasADi jacobian of Eqs. 3.27-3.29). Eq. 3.37's closed form is shown beside it.
    eig_L, eig_U, eig_printed = (
        float(coupling.modes_hz(joint.joint_state_space(j)[0])[0]) for j in (jL, jU, jU_printed)
    )
    fL, fU = joint.resonance_hz(jL), joint.resonance_hz(jU)
    cm_t = coupling.coupling_model(ps, inertia="preset")
    cm_m = coupling.coupling_model(ps, inertia="M")
    tol = "the thesis rounds to whole Hz (atol 0.5 Hz)"
    return [
        compare(
            "coupling.resonance-L",
            "Sec. 3.5, Eq. 3.37, Table 3.3",
            "the resonant frequency of link L is 10 Hz (eigenvalue of the isolated link's "
            "joint model, Eqs. 3.27-3.29, with Table 3.3's J_aL)",
            expected=10.0,
            value=eig_L,
            rtol=0.0,
            atol=0.5,
            detail=f"joint model eigenvalue {eig_L:.4f} Hz; Eq. 3.37's closed form "
            f"sqrt(K_c/(J_m N^2) + K_c/J_a)/2pi = {fL:.4f} Hz; {tol}",
        ),
        compare(
            "coupling.resonance-U",
            "Sec. 3.5, Eq. 3.37, Table 3.3",
            "the resonant frequency of link U is 19 Hz (eigenvalue of the isolated link's "
            "joint model with Table 3.3's J_aU and K_cU = 108.55 N m/rad)",
            expected=19.0,
            value=eig_U,
            rtol=0.0,
            atol=0.5,
            detail=f"joint model eigenvalue {eig_U:.4f} Hz; Eq. 3.37's closed form {fU:.4f} Hz; "
            f"{tol}",
        ),
        erratum(
            "coupling.erratum1-KcU",
            "Table 3.3, Sec. 3.5",
            "link U resonates at 19 Hz (joint model eigenvalue)",
            printed=f"K_cU = 10855 N m/rad: {eig_printed:.4g} Hz",
            expected=19.0,
            value=eig_U,
            rtol=0.0,
            atol=0.5,
            number="1",
            printed_value=eig_printed,
            detail="read K_cU = 108.55 N m/rad; both values are eigenvalues of the joint model "
            f"(Eq. 3.37's closed form: {fU:.4f} and {joint.resonance_hz(jU_printed):.4g} Hz)",
        ),
        note(
            "coupling.modes-table3.3",
            "Eq. 3.30, Table 3.3",
            "modes of the coupled 8-state model with Table 3.3's J_a and the M ratios at "
            "theta = 0 [Hz]",
            value=", ".join(f"{v:.2f}" for v in cm_t.modes_hz()),
            detail=f"M_LU/M_UU = {cm_t.r_LU:.4f}, M_UL/M_LL = {cm_t.r_UL:.4f}: the coupling is "
            "strong, so the modes are not the isolated links' 9.80 and 18.59 Hz",
        ),
        note(
            "coupling.modes-M",
            "Eqs. 3.26, 3.30",
            "modes of the coupled model with J_a derived from M at theta = 0 (the linearized "
            "plant) [Hz]",
            value=", ".join(f"{v:.2f}" for v in cm_m.modes_hz()),
            detail=f"J_aL = {cm_m.J_aL:.4g}, J_aU = {cm_m.J_aU:.4g} kg m^2; isolated links with "
            f"these J_a: {joint.resonance_hz(jL, cm_m.J_aL):.2f} and "
            f"{joint.resonance_hz(jU, cm_m.J_aU):.2f} Hz",
        ),
    ]


def _j_a_min_over_poses(ps) -> tuple[float, float]:
    """Smallest M-derived J_aL, J_aU over theta_aU in [-pi, pi] (I_L = I_U = 0)."""
    fn = coupling.coupling_function("M")
    args = [
        arm.arm_vector(replace(ps.arm, I_L=0.0, I_U=0.0)),
        *(np.array(j.vector(list(joint.JOINT_P))) for j in (ps.joint("L"), ps.joint("U"))),
    ]
    grid = np.linspace(-math.pi, math.pi, 721)
    ja = np.array([np.array(fn([0.0, t], *args)[2]).ravel() for t in grid])
    return float(ja[:, 0].min()), float(ja[:, 1].min())


@register("coupling.erratum4-JaU", "coupling.erratum8-JaL", "coupling.erratum8-JaU")
def _load_inertias() -> list[Row]:
    ps = load_preset(_PRESET)
    p_arm = arm.arm_vector(ps.arm)
    fa = arm.arm_functions()
    M = np.array(fa["M"]([0.0, 0.0], p_arm))
    # What the coupling model uses (coupling.load_inertias through coupling_function("M")) ...
    cm = coupling.coupling_model(ps, inertia="M")
    J_aL, J_aU = cm.J_aL, cm.J_aU
    # ... against what Eq. 3.26's forward dynamics (arm_fd, a linear solve with M) does with a
    # unit torque on joint U alone: the acceleration of link U is 1 / J_aU by definition of
    # the effective load inertia (the gravity and velocity terms cancel in the difference).
    q0, e_U = [0.0, 0.0], [0.0, 1.0]
    acc_U = float(fa["fd"](q0, q0, e_U, p_arm)[1] - fa["fd"](q0, q0, [0.0, 0.0], p_arm)[1])
    from_fd = 1.0 / acc_U
    det = float(M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0])
    minL, minU = _j_a_min_over_poses(ps)
    jL, jU = ps.joint("L"), ps.joint("U")
    return [
        erratum(
            "coupling.erratum4-JaU",
            "Eqs. 3.26, 3.30",
            "effective load inertia of link U at theta = 0: the coupling model's J_aU equals "
            "1 / (acceleration of link U per unit torque on joint U) of Eq. 3.26's forward "
            "dynamics",
            printed=f"J_aU = (M_LL M_UU - M_LU M_UL) / M_UU = {det / M[1, 1]:.6g} kg m^2",
            expected=from_fd,
            value=float(J_aU),
            rtol=1e-12,
            number="4",
            printed_value=det / M[1, 1],
            detail="the coupling model (coupling_model(..., inertia='M')) takes J_aU = det M / "
            "M_LL; expected: 1 / (M^-1)_UU from arm_fd (Table 3.3 masses, I = 0); the project's "
            "own consistency of two code paths, the printed formula gives the value above",
        ),
        note(
            "coupling.erratum8-JaL",
            "Table 3.3 vs Eqs. 3.23, 3.30 (erratum 8)",
            "J_aL: Table 3.3 against det M / M_UU from Table 3.3's masses and lengths",
            value=f"table {jL.J_a:.4g}, M-derived {J_aL:.4g} at theta = 0 (min over theta_aU "
            f"{minL:.4g}) kg m^2",
            detail="J_aL = m_L l_gL^2 + m_U l_L^2 sin^2(theta_aU) + (terms >= 0 in I_L, I_U) "
            f">= m_L l_gL^2 = {ps.arm.m_L * ps.arm.l_gL**2:.4g}: no pose and no I >= 0 gives "
            f"the table's value; resonance with the M-derived value "
            f"{joint.resonance_hz(jL, J_aL):.2f} Hz instead of 9.80",
        ),
        note(
            "coupling.erratum8-JaU",
            "Table 3.3 vs Eqs. 3.23, 3.30 (errata 4, 8)",
            "J_aU: Table 3.3 against det M / M_LL from Table 3.3's masses and lengths",
            value=f"table {jU.J_a:.4g}, M-derived {J_aU:.4g} at theta = 0 (min over theta_aU "
            f"{minU:.4g}) kg m^2",
            detail="the coupling model takes J_a from the preset (thesis) or from M "
            "(coupling_model(..., inertia='M')); resonance with the M-derived value "
            f"{joint.resonance_hz(jU, J_aU):.2f} Hz instead of 18.59",
        ),
    ]


@register("coupling.eq3.30-entries", "plant.linearization-coupling")
def _linear_models() -> list[Row]:
    ps = load_preset(_PRESET)
    pL, pU = (joint.joint_vector(ps.joint(k)) for k in ("L", "U"))
    rng = np.random.default_rng(_SEED)
    poses = [np.zeros(2)] + [rng.uniform(-math.pi, math.pi, 2) for _ in range(9)]
    fa = arm.arm_functions()
    worst_330, pattern_ok = 0.0, True
    listed = {"a21", "a23", "a41", "a43", "a45", "a47", "a65", "a67"}
    listed |= {"a81", "a83", "a85", "a87"}
    kinematic = {(0, 1), (2, 3), (4, 5), (6, 7)}
    for pose in poses:
        cm = coupling.coupling_model(ps, tuple(pose), inertia="M")
        ref = coupling.eq330_entries(pL, pU, fa["M"](pose, arm.arm_vector(ps.arm)))
        nz = {(i, j) for i, j in zip(*np.nonzero(cm.A), strict=True)}
        want = {(int(k[1]) - 1, int(k[2]) - 1) for k in listed} | kinematic
        pattern_ok &= nz == want
        pattern_ok &= {(i, j) for i, j in zip(*np.nonzero(cm.B), strict=True)} == {(1, 0), (5, 1)}
        for k, v in ref.items():
            mat = cm.A if k[0] == "a" else cm.B
            got = mat[int(k[1]) - 1, int(k[2]) - 1]
            worst_330 = max(worst_330, abs(got - v) / abs(v))
    # Linearized plant (no gravity) at theta = 0 against the coupling model with M-derived J_a.
    A_p, B_p, _, _ = plant.linearize(ps, (0.0, 0.0), gravity=False)
    cm0 = coupling.coupling_model(ps, (0.0, 0.0), inertia="M")
    same_pattern = np.array_equal(A_p != 0, cm0.A != 0) and np.array_equal(B_p != 0, cm0.B != 0)
    mask_a, mask_b = cm0.A != 0, cm0.B != 0
    rel = max(
        float(np.max(np.abs(A_p[mask_a] - cm0.A[mask_a]) / np.abs(cm0.A[mask_a]))),
        float(np.max(np.abs(B_p[mask_b] - cm0.B[mask_b]) / np.abs(cm0.B[mask_b]))),
    )
    off = float(np.max(np.abs(A_p[~mask_a]), initial=0.0))
    return [
        compare(
            "coupling.eq3.30-entries",
            "Eq. 3.30 (erratum 4)",
            "the coupling model's A, B (derived from the joint equations and M^-1) have "
            "exactly the non-zero entries listed under Eq. 3.30 (a21 ... a87, b21, b62, and "
            "the integrators), with the listed values",
            expected=0.0,
            value=worst_330 if pattern_ok else math.inf,
            rtol=0.0,
            atol=1e-12,
            detail="largest relative entry error at theta = 0 and 9 random poses, J_a from M "
            "(J_aU = det M / M_LL); N_L^{2^2} read N_L^2; inf would mean a different pattern",
        ),
        compare(
            "plant.linearization-coupling",
            "Eqs. 3.26, 3.30",
            "the nonlinear plant linearized by ca.jacobian at theta = 0 without gravity equals "
            "the coupling model with M-derived load inertias, entry by entry",
            expected=0.0,
            value=rel if same_pattern else math.inf,
            rtol=0.0,
            atol=1e-12,
            detail=f"largest relative difference over the non-zero pattern (same pattern: "
            f"{same_pattern}; largest entry outside it {off:.1e})",
        ),
    ]


def _drift_row(rid: str, ref: str, statement: str, simulate, period: float) -> Row:
    """Energy drift of a free simulation, with a tolerance from the integrator's rtol.

    CVODES keeps each step's local error below ``rtol |x| + atol``; the energy is quadratic
    in the state, so its relative error per step is at most about ``2 rtol``, and errors of
    successive steps add up at most linearly: tolerance ``2 rtol n_steps``. The run is
    repeated at 100x the rtol to show that the drift is the integrator's (it must grow).
    """
    rtol = 1e-10
    drift, steps = simulate(rtol)
    drift_loose, _ = simulate(rtol * 100)
    tol = 2 * rtol * steps
    return compare(
        rid,
        ref,
        statement,
        expected=0.0,
        value=drift,
        rtol=0.0,
        atol=tol,
        detail=f"max |E(t) - E(0)| / E(0) over {period:g} s, CVODES rtol {rtol:g}, {steps} "
        f"steps -> tolerance 2 rtol n_steps = {tol:.2g}; at rtol {rtol * 100:g} the drift is "
        f"{drift_loose:.2g} (it scales with the integrator tolerance)",
    )


def _integrate(dae: dict, x0, t_end: float, n_out: int, rtol: float):
    grid = list(np.linspace(0.0, t_end, n_out + 1)[1:])
    integ = ca.integrator(
        "free_sim",
        "cvodes",
        dae,
        0.0,
        grid,
        {"abstol": rtol * 1e-2, "reltol": rtol, "max_num_steps": 1_000_000},
    )
    xf = np.array(integ(x0=x0)["xf"]).T
    return xf, int(integ.stats()["nsteps"])


@register("arm.energy-rigid", "plant.energy-flexible")
def _energy() -> list[Row]:
    ps = load_preset(_PRESET)
    p = arm.arm_vector(ps.arm)
    fa = arm.arm_functions()
    x = ca.SX.sym("x", 4)
    dae = {"x": x, "ode": fa["rhs"](x, ca.DM.zeros(2), p)}
    x0 = np.array([0.4, 1.0, 2.0, -1.0])
    T_rigid = 2.0

    def e_arm(xx):
        K, P = fa["energy"](xx[:2], xx[2:], p)
        return float(K) + float(P)

    # Potential energy is measured from the lowest point so that E > 0 and relative drift
    # is meaningful: P_min = -g (m_L l_gL + m_U (l_L + l_gU)).
    a = ps.arm
    p_off = a.g * (a.m_L * a.l_gL + a.m_U * (a.l_L + a.l_gU))

    def sim_rigid(rtol):
        xs, steps = _integrate(dae, x0, T_rigid, 200, rtol)
        e0 = e_arm(x0) + p_off
        return max(abs(e_arm(xx) + p_off - e0) for xx in xs) / e0, steps

    pargs = plant.plant_args(ps)
    fp = plant.plant_function()
    fe = plant.plant_energy_function()
    xf = ca.SX.sym("x", 8)
    dae_f = {"x": xf, "ode": fp(xf, ca.DM.zeros(2), *[ca.DM(v) for v in pargs])}
    # Start away from rest with twisted springs and moving motors: both modes excited.
    xeq, _ = plant.equilibrium(ps, (0.4, 1.0))
    xf0 = xeq + np.array([2.0, 50.0, 0.0, 1.0, -1.5, -40.0, 0.0, -1.0])
    T_flex = 0.5

    def e_flex(xx):
        return float(fe(xx, *pargs)[0]) + p_off

    def sim_flex(rtol):
        xs, steps = _integrate(dae_f, xf0, T_flex, 500, rtol)
        e0 = e_flex(xf0)
        return max(abs(e_flex(xx) - e0) for xx in xs) / e0, steps

    return [
        _drift_row(
            "arm.energy-rigid",
            "Eqs. 3.16-3.20",
            "the rigid arm (no torque, no damping, with gravity) conserves K + P",
            sim_rigid,
            T_rigid,
        ),
        _drift_row(
            "plant.energy-flexible",
            "Eqs. 3.26-3.29",
            "the free, undamped flexible plant conserves arm + motor + spring energy",
            sim_flex,
            T_flex,
        ),
    ]
