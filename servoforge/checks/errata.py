"""Check rows for errata that no single feature owns: notation and units of the thesis."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..models import arm
from ..models.params import LuGreParams, RigParams, field_table
from ..models.paramset import load_preset
from . import Row, erratum, note, register

# Table 4.7 prints K_V in [s] and K_P in [1/s]; the other units are the model's own (field docs).
_BASE = {"kg": (1, 0, 0), "m": (0, 1, 0), "s": (0, 0, 1), "N": (1, 1, -2), "rad": (0, 0, 0)}


def _exponents(unit: str) -> np.ndarray:
    """Return the (kg, m, s) exponents of a unit string.

    (kg, m, s) exponents of a unit string of the parameter docs (``"kg m^2"``, ``"rad/s"``,
    ``"N m"``, ``"1/s"``): products of base units with integer powers, one optional ``/``.
    """
    out = np.zeros(3, dtype=int)
    for sign, part in zip((1, -1), (unit.split("/", 1) + [""])[:2], strict=True):
        for tok in part.split():
            name, _, power = tok.partition("^")
            if name == "1":
                continue
            out += sign * int(power or 1) * np.array(_BASE[name])
    return out


def _unit_of(cls, name: str) -> str:
    return next(u for n, u, _, _ in field_table(cls) if n == name)


@register("arm.eq3.17-theta_gL")
def _theta_gl() -> list[Row]:
    """Eqs. 3.17/3.19 write P with sin(theta_gL).

    Fig. 3.4, where theta_gL would be defined,
    is lost in the text, so theta_gL = theta_aL is a reading: with it the model's gravity is
    Eq. 3.23's; read as an independent angle it would not be. A NOTE, not an erratum.
    """
    q, dq, p = arm.arm_symbols()
    theta_gl = ca.SX.sym("theta_gL")
    f = arm.arm_functions()
    # The model's own potential (models/arm.py), evaluated with link L's angle replaced by an
    # independent theta_gL while link U keeps its absolute angle theta_aL + theta_aU: this is
    # Eqs. 3.17/3.19 with sin(theta_gL) read literally.
    _, P_lit = arm.energies(ca.vertcat(theta_gl, q[0] + q[1] - theta_gl), dq, p)
    g_lit = ca.Function("G_literal", [q, p, theta_gl], [ca.gradient(P_lit, q)[0]])
    pv = arm.arm_vector(load_preset("thesis-2link").arm)
    rng = np.random.default_rng(3017)
    worst_read = worst_lit = 0.0
    for _ in range(50):
        qs = rng.uniform(-np.pi, np.pi, 2)
        ref = float(arm.closed_form_eq323(qs, np.zeros(2), pv)[2][0])  # Eq. 3.23's G_L
        scale = abs(ref) + 1.0
        worst_read = max(worst_read, abs(float(f["G"](qs, pv)[0]) - ref) / scale)
        lit = float(g_lit(qs, pv, rng.uniform(-np.pi, np.pi)))
        worst_lit = max(worst_lit, abs(lit - ref) / scale)
    return [
        note(
            "arm.eq3.17-theta_gL",
            "Eqs. 3.17, 3.19 vs 3.23 (a reading)",
            "P_aL = m_L g l_gL sin(theta_gL): theta_gL is read as theta_aL (the angle of link L "
            "from the X axis); Fig. 3.4, which would define it, is lost in the text",
            value=f"model G_L vs Eq. 3.23: {worst_read:.1e}; theta_gL independent: {worst_lit:.3g}",
            detail="largest deviation of G_L = dP/dtheta_aL from Eq. 3.23's G_L over 50 seeded "
            "poses, in units of |G_L| + 1 N m: the model's arm_G (theta_gL read as theta_aL) "
            "and the model's potential with an independent theta_gL. With the reading nothing "
            "contradicts Eq. 3.23; it is a reading of a lost figure, not an erratum.",
        )
    ]


@register("units.table4.7-KV")
def _pd_law() -> list[Row]:
    """Eq. 4.37: T_ref = J_m K_V [K_P (theta_ref - theta_m) - theta_m'] must be a torque."""
    j_m = _exponents(_unit_of(RigParams, "J_m"))  # the rig model's motor inertia
    rate = _exponents(_unit_of(LuGreParams, "vs"))  # a motor speed, rad/s
    angle = _exponents("rad")
    torque = _exponents(_unit_of(LuGreParams, "Tc"))  # the model's torques, N m
    k_p = _exponents("1/s")  # Table 4.7

    def mismatch(k_v: np.ndarray) -> float:
        # both terms of the bracket must be a torque once multiplied by J_m K_V
        terms = (j_m + k_v + k_p + angle, j_m + k_v + rate)
        return float(max(np.abs(t - torque).max() for t in terms))

    return [
        erratum(
            "units.table4.7-KV",
            "Eq. 4.37, Table 4.7 (erratum 9)",
            "T_ref = J_m K_V [K_P e - dtheta_m/dt] is a torque: both terms in the model's "
            "units (J_m, speeds and torques as the parameter fields declare them) have the "
            "(kg, m, s) exponents of N m",
            printed=f"K_V in [s]: exponents off by {mismatch(_exponents('s')):g}",
            expected=0.0,
            value=mismatch(_exponents("1/s")),
            printed_value=mismatch(_exponents("s")),
            rtol=0.0,
            atol=0.0,
            number="9",
            detail=f"units from the field docs: J_m [{_unit_of(RigParams, 'J_m')}], speed "
            f"[{_unit_of(LuGreParams, 'vs')}], torque [{_unit_of(LuGreParams, 'Tc')}]; K_P "
            "[1/s] as printed; largest |exponent difference| with K_V in 1/s (derived) and in "
            "s (printed)",
        ),
    ]
