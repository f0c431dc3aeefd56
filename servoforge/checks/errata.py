"""Check rows for errata that no single feature owns: notation and units of the thesis.

Errata numbered beyond the thesis notes' list (1-10) continue it: 11 is new here.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..models import arm
from ..models.paramset import load_preset
from . import Row, erratum, note, register

# SI base-unit exponents (kg, m, s) of the quantities in Eq. 4.37.
_KG_M2 = np.array([1, 2, 0])  # J_m
_PER_S = np.array([0, 0, -1])  # K_P, and theta_dot in rad/s
_SEC = np.array([0, 0, 1])  # K_V as Table 4.7 prints it
_TORQUE = np.array([1, 2, -2])  # N m


@register("arm.eq3.17-theta_gL")
def _theta_gl() -> list[Row]:
    """Eqs. 3.17/3.19 write P with sin(theta_gL), a symbol defined nowhere (Table 3.1 has only
    theta_aL, theta_aU). Read as an independent angle, gravity on link L would not depend on
    theta_aL; Eq. 3.23's G_L = (m_L l_gL + m_U l_L) g cos(theta_aL) + ... needs theta_aL."""
    q, dq, p = arm.arm_symbols()
    a = {n: p[i] for i, n in enumerate(arm.ARM_P)}
    theta_gl = ca.SX.sym("theta_gL")
    tl, tlu = q[0], q[0] + q[1]

    def potential(angle_l):
        return a["g"] * (
            a["m_L"] * a["l_gL"] * ca.sin(angle_l)
            + a["m_U"] * (a["l_L"] * ca.sin(angle_l) + a["l_gU"] * ca.sin(tlu))
        )

    g_read = ca.gradient(potential(tl), q)[0]  # sin(theta_aL)
    g_printed = ca.gradient(potential(theta_gl), q)[0]  # sin(theta_gL), theta_gL independent
    g_323 = (a["m_L"] * a["g"] * a["l_gL"] + a["m_U"] * a["g"] * a["l_L"]) * ca.cos(tl) + a[
        "m_U"
    ] * a["g"] * a["l_gU"] * ca.cos(tlu)
    f = ca.Function("g", [q, p, theta_gl], [g_read - g_323, g_printed - g_323, g_323])
    pv = arm.arm_vector(load_preset("thesis-2link").arm)
    rng = np.random.default_rng(3017)
    worst_read = worst_printed = 0.0
    for _ in range(50):
        qs = rng.uniform(-np.pi, np.pi, 2)
        r, pr, ref = (float(v) for v in f(qs, pv, rng.uniform(-np.pi, np.pi)))
        scale = abs(ref) + 1.0
        worst_read = max(worst_read, abs(r) / scale)
        worst_printed = max(worst_printed, abs(pr) / scale)
    return [
        erratum(
            "arm.eq3.17-theta_gL",
            "Eqs. 3.17, 3.19 vs 3.23, Table 3.1",
            "G_L = dP/dtheta_aL equals Eq. 3.23's G_L (largest deviation over 50 seeded "
            "poses, in units of |G_L| + 1 N m)",
            printed="P_aL = m_L g l_gL sin(theta_gL): theta_gL is undefined; read as its own "
            f"angle, dP/dtheta_aL misses terms (deviation {worst_printed:.3g})",
            expected=0.0,
            value=worst_read,
            printed_value=worst_printed,
            rtol=0.0,
            atol=1e-12,
            number="11 (new)",
            detail="with theta_aL in place of theta_gL in Eqs. 3.17 and 3.19 the gravity terms "
            "of Eq. 3.23 follow by differentiation; the model uses theta_aL",
        )
    ]


@register("units.table4.7-KV", "pd.eq4.37-stiffness")
def _pd_law() -> list[Row]:
    """Eq. 4.37: T_ref = J_m K_V [K_P (theta_ref - theta_m) - theta_m'] must be a torque."""

    def s_exponent(kv_unit: np.ndarray) -> float:
        # velocity term J_m K_V theta_dot; the position term J_m K_V K_P e has the same units
        return float((_KG_M2 + kv_unit + _PER_S)[2])

    ps = load_preset("axis-b")
    kv, kp = 160.0, 40.0  # Table 4.7, in 1/s (erratum 9)
    k_eff = ps.rig.J_m * kv * kp
    return [
        erratum(
            "units.table4.7-KV",
            "Eq. 4.37, Table 4.7 (erratum 9)",
            "T_ref = J_m K_V [K_P e - dtheta_m/dt] is a torque: its exponent of s must be -2 "
            "(N m = kg m^2 s^-2)",
            printed="K_V in [s]: J_m K_V dtheta/dt has s^0, not a torque",
            expected=float(_TORQUE[2]),
            value=s_exponent(_PER_S),
            printed_value=s_exponent(_SEC),
            rtol=0.0,
            atol=0.0,
            number="9",
            detail="dimensional analysis over (kg, m, s) exponents; K_V and K_P are both 1/s",
        ),
        note(
            "pd.eq4.37-stiffness",
            "Eq. 4.37, Table 4.7, preset axis-b",
            "Position stiffness of the PD loop J_m K_V K_P [N m/rad], and the position error "
            "it needs to reach the break-away torque T_S",
            value=k_eff,
            detail=f"with the preset's J_m = {ps.rig.J_m:g} kg m^2 (not printed by the thesis): "
            f"T_S / (J_m K_V K_P) = {ps.friction.Ts / k_eff:.3g} rad of error before the motor "
            "can break away; the Sec. 4.4.3 verification must use a larger J_m or gains in other "
            "units",
        ),
    ]
