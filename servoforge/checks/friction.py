"""Check rows for the friction models of Section 4.2 (Table 4.1 demonstration)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..design import lugre_demo as demo
from ..models.friction import friction_vector
from ..models.paramset import load_preset
from ..models.rig import rig_lugre_function, rig_vector
from . import Row, compare, erratum, note, register

_REF_41 = "Sec. 4.2.2, Table 4.1"


def _table41():
    ps = load_preset("lugre-table-4.1")
    return ps.friction, ps.rig


# Table 4.1 as printed (the thesis's statement; the preset's transcription is checked by the
# presets.* rows): T_C, T_S, sigma_2, v_s.
_T41 = {"Tc": 1.0, "Ts": 1.5, "sigma2": 0.4, "vs": 0.001}


# Eq. 4.10 worked by hand on Table 4.1 (the project's numbers; the thesis prints neither):
# omega = sqrt(1e5 / 1), zeta = (sqrt(1e5) + 0.4) / (2 sqrt(1e5 * 1)).
_OMEGA_41 = 316.22776601683796
_ZETA_41 = 0.5006324555320337


def _eq47_printed(v: np.ndarray) -> np.ndarray:
    """Eq. 4.7 as the thesis prints it, with Table 4.1's values: the expected side only."""
    t = _T41
    sg = np.sign(v)
    return t["Tc"] * sg + (t["Ts"] - t["Tc"]) * np.exp(-((v / t["vs"]) ** 2)) * sg + t["sigma2"] * v


@register("lugre.steady-1rad", "lugre.steady-curve")
def _steady() -> list[Row]:
    fric, _ = _table41()
    cv = demo.constant_velocity(fric, v=1.0)
    curve = demo.steady_curve(fric, both_directions=True)
    eq47 = _eq47_printed(curve.v)
    dev = float(np.max(np.abs(curve.lugre - eq47) / np.abs(eq47)))
    dev_printed = float(np.max(np.abs(curve.printed - eq47) / np.abs(eq47)))
    return [
        compare(
            "lugre.steady-1rad",
            f"{_REF_41}, Eq. 4.7-4.8, Fig. 4.4",
            "At a constant 1 rad/s the LuGre friction settles at 1.4 N m (T_C + sigma2 v).",
            expected=1.4,
            value=cv.steady_friction,
            rtol=1e-6,
            detail="bristle ODE integrated 50 ms (>> its 1.5e-5 s relaxation time) by CVODES "
            "at rtol 1e-9; the exponential of Eq. 4.7 is exp(-1e6) = 0 here, which is why this "
            "case cannot tell Ts - Tc from Ts + Tc",
        ),
        compare(
            "lugre.steady-curve",
            "Eq. 4.5-4.7 (erratum 2)",
            "The simulated LuGre steady state equals the Stribeck curve of Eq. 4.7 as printed "
            "with Table 4.1's values (max relative deviation over 62 speeds, +-0.1 v_s to "
            "+-100 v_s).",
            expected=0.0,
            value=dev,
            rtol=0.0,
            atol=1e-6,
            detail="derived: the bristle ODE of the LuGre Function simulated at each speed for "
            "40 bristle relaxation times (e^-40 of the start transient left, integrator rtol "
            "1e-11), friction read from the Function; expected: Eq. 4.7 evaluated on its own "
            "(numpy, Table 4.1 as printed). With the printed Eq. 4.6 (Ts + Tc) the model's "
            f"steady state would deviate by {dev_printed:.3f}",
        ),
    ]


@register("lugre.breakaway", "lugre.breakaway-printed-eq4.6")
def _breakaway() -> list[Row]:
    fric, rig = _table41()
    ok = demo.break_away(fric, rig)
    printed = demo.break_away(fric, rig, printed_eq46=True)
    return [
        compare(
            "lugre.breakaway",
            "Sec. 4.2.1-4.2.2, Eq. 4.2, Table 4.1",
            "Under a slow torque ramp (1 N m/s from rest) the slider breaks away at the static "
            "friction T_S = 1.5 N m (break-away: first |v| > 10 v_s).",
            expected=_T41["Ts"],
            value=ok.breakaway_torque,
            rtol=2e-2,
            detail="2 %: under a finite ramp the bristles creep at speeds approaching v_s before "
            "gross sliding, where S(v) < T_S, so friction peaks slightly below T_S; the deficit "
            "vanishes as the ramp slows (1.482 N m at 1 N m/s, 1.494 at 0.1, 1.499 at 0.01)",
        ),
        erratum(
            "lugre.breakaway-printed-eq4.6",
            "Eq. 4.6 (erratum 2)",
            "g(v) is printed as [T_C + (T_S + T_C) exp(-(v/v_s)^2)] / sigma0; the break-away at "
            "T_S that the thesis describes needs (T_S - T_C).",
            printed=f"(Ts + Tc): break-away at {printed.breakaway_torque:.3f} N m",
            expected=_T41["Ts"],
            value=ok.breakaway_torque,
            printed_value=printed.breakaway_torque,
            rtol=2e-2,
            number="2",
            detail="same ramp simulated with both forms of Eq. 4.6",
        ),
    ]


@register("lugre.micro-displacement", "lugre.micro-return")
def _micro() -> list[Row]:
    fric, rig = _table41()
    m = demo.micro_displacement(fric, rig, peak=1.3)
    back = 1.0 - m.final_displacement / m.held_displacement
    rows = [
        compare(
            "lugre.micro-displacement",
            "Sec. 4.2.2 (2), Figs. 4.5-4.7",
            "A torque ramped to 1.3 N m (< T_S) over 1 s and held does not break the slider "
            "away: only a micro-displacement (below 1e-4 rad).",
            expected=0.0,
            value=m.max_displacement,
            rtol=0.0,
            atol=1e-4,
            detail="the 1e-4 rad bound is the project's (the thesis says only 'micro'): "
            "elastic bristle deflection alone is T/sigma0 = 1.3e-5 rad; the rest is LuGre's "
            "presliding creep during the ramp",
        )
    ]
    verdict_ok = back >= 0.1
    row = note(
        "lugre.micro-return",
        "Sec. 4.2.2 (2), Fig. 4.7",
        "When the torque is removed the displacement returns toward zero (fraction recovered "
        "within 1 s; at least 10 % expected).",
        value=back,
        detail="the 10 % threshold is the project's (the thesis shows the return in Fig. 4.7 "
        f"without a number); held {m.held_displacement:.3e} rad, final "
        f"{m.final_displacement:.3e} rad; the elastic part springs back, the plastic (creep) "
        "part stays. Classical model "
        f"(Karnopp) stays at {abs(m.theta_classical).max():.1e} rad throughout",
    )
    row.expected, row.tol = ">= 0.1", "-"
    row.verdict = "PASS" if verdict_ok else "FAIL"
    rows.append(row)
    return rows


def _rig_linearization(fric, rig) -> tuple[float, float]:
    """Omega and zeta of the LuGre rig model (models/rig.py) linearized at rest by CasADi.

    At v = 0 the |v| term of Eq. 4.5 has zero slope, so dz/dt = v and the model's jacobian
    has the eigenvalue 0 (theta - z is conserved) and the oscillatory pair of Eq. 4.10.
    """
    f = rig_lugre_function()
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u")
    xdot = f(x, u, rig_vector(rig), friction_vector(fric))[0]
    A = np.array(ca.Function("A", [x], [ca.jacobian(xdot, x)])(np.zeros(3)))
    ev = np.linalg.eigvals(A)
    pair = ev[np.argsort(-np.abs(ev))[:2]]  # the two non-zero eigenvalues
    omega = float(np.sqrt(np.prod(pair).real))
    return omega, float(-pair.real.sum() / (2 * omega))


@register("lugre.eq4.10-linearization")
def _linearization() -> list[Row]:
    fric, rig = _table41()
    w, z = demo.linearized_stiction(fric, rig)
    w_m, z_m = _rig_linearization(fric, rig)
    return [
        compare(
            "lugre.eq4.10-linearization",
            "Eqs. 4.4-4.5, 4.10",
            "Eq. 4.10 is the LuGre rig linearized at rest: the model's jacobian (CasADi, "
            "models/rig.py) has Eq. 4.10's omega = sqrt(sigma0/J) and zeta "
            "= (sigma1 + sigma2) / (2 sqrt(sigma0 J)) (largest relative deviation).",
            expected=0.0,
            value=max(abs(w_m / w - 1), abs(z_m / z - 1)),
            rtol=0.0,
            atol=1e-9,
            detail=f"Table 4.1 preset; omega: model {w_m:.9g}, Eq. 4.10 {w:.9g} rad/s; zeta: "
            f"model {z_m:.9g}, Eq. 4.10 {z:.9g} (expected: the Eq. 4.10 code path "
            "design.lugre_demo.linearized_stiction; rtol 1e-9: eigenvalues of a 3x3 matrix)",
        )
    ]


@register(
    "lugre.stiction-omega",
    "lugre.stiction-zeta",
    "lugre.stiction-omega-sim",
    "lugre.stiction-zeta-sim",
)
def _stiction() -> list[Row]:
    fric, rig = _table41()
    w, z = demo.linearized_stiction(fric, rig)
    st = demo.stiction_step(fric, rig, step=0.01)
    fit = (
        f"least-squares fit of a second-order step response to a simulated 0.01 N m step: "
        f"omega {st.omega:.2f} rad/s, zeta {st.zeta:.4f}, rms misfit {st.extra['rms_rel']:.1e} "
        "of the static displacement. 2 %: the |v| z term of Eq. 4.5 is the nonlinearity left at "
        "this step size, about sigma0 z / T_S = 0.7 %"
    )
    own = (
        "the project's own number, not printed in the thesis: Eq. 4.10 worked by hand on "
        "Table 4.1 (J = 1, sigma0 = 1e5, sigma1 = sqrt(1e5), sigma2 = 0.4)"
    )
    return [
        compare(
            "lugre.stiction-omega",
            "Eq. 4.10, Table 4.1 (project's number)",
            "Linearized stiction: omega = sqrt(sigma0/J) = sqrt(1e5) = 316.228 rad/s.",
            expected=_OMEGA_41,
            value=w,
            rtol=1e-9,
            detail=f"{own}; derived: the Eq. 4.10 code path (design.lugre_demo."
            "linearized_stiction) on the preset lugre-table-4.1",
        ),
        compare(
            "lugre.stiction-zeta",
            "Eq. 4.10, Table 4.1 (project's number)",
            "Linearized stiction: zeta = (sigma1 + sigma2) / (2 sqrt(sigma0 J)) = 0.500632.",
            expected=_ZETA_41,
            value=z,
            rtol=1e-6,
            detail=f"{own}. rtol 1e-6 sees sigma2: without it zeta would be 0.5 exactly "
            "(relative change 1.3e-3)",
        ),
        compare(
            "lugre.stiction-omega-sim",
            "Eq. 4.10, Fig. 4.8 (project's number)",
            "A small torque step in stiction rings at omega = 316 rad/s (simulated, fitted; "
            "the project's number from Table 4.1).",
            expected=_OMEGA_41,
            value=st.omega,
            rtol=2e-2,
            detail=fit,
        ),
        compare(
            "lugre.stiction-zeta-sim",
            "Eq. 4.10, Fig. 4.8 (project's number)",
            "... with damping ratio zeta = 0.50 (simulated, fitted; the project's number).",
            expected=_ZETA_41,
            value=st.zeta,
            rtol=2e-2,
            detail=fit,
        ),
    ]
