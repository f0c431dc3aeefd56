"""Check rows of thesis Section 4.3 (identification) and what it implies about Sec. 4.4.2.

- Table 4.6 against Eq. 4.33: a least-squares fit of k1..k3 to the thesis's own sigma_0 points
  next to the literature values it used; the encoder resolution behind its 2 % point.
- Eq. 4.10 damping with sigma_1 = 0.06 and the axis-B motor inertia, against the vibration
  in stiction that Sec. 4.4.2 describes.
- The thesis's reading of v_s (speed of minimum friction) against the v_s of Eq. 4.3.
- Eqs. 4.27-4.29: the averaged forward/backward passes have no delay on a ramp.
- The whole procedure on a freshly simulated virtual rig: estimates against the truth.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from ..identify.filters import fb_average, forward_pass
from ..identify.manifest import load_manifest
from ..identify.procedure import TABLE_4_6, fit_sigma0_z, sigma0_z
from ..identify.report import THESIS_K, run_procedure
from ..identify.stribeck import min_friction_speed
from ..identify.virtual_rig import write_rig_dataset
from ..models.friction import friction_vector, lugre_function
from ..models.params import LuGreParams
from ..models.paramset import load_preset
from . import Row, compare, note, register

_RATED_B = 0.095  # Sec. 4.3.4 (3): rated torque of axis B [N m]


@register("identify.table46-fit", "identify.table46-2pct-resolution")
def _table46() -> list[Row]:
    pct = np.array([p for p, _ in TABLE_4_6], dtype=float)
    s0 = np.array([s for _, s in TABLE_4_6])
    z = pct / 100 * _RATED_B / s0  # the secant's deflection: theta = T0 / sigma_0
    fit = fit_sigma0_z(z, s0)
    rms_thesis = float(np.sqrt(np.mean((sigma0_z(z, *THESIS_K) - s0) ** 2)))
    rel_thesis = float(np.sqrt(np.mean((sigma0_z(z, *THESIS_K) / s0 - 1) ** 2)))
    rel_fit = float(np.sqrt(np.mean((sigma0_z(z, fit.k1, fit.k2, fit.k3) / s0 - 1) ** 2)))
    rig_b = load_preset("axis-b").rig
    q = rig_b.resolution  # the preset's 16-bit encoder of the SGMAH-A3B1A6E (Appendix A)
    t0 = 0.02 * rig_b.rated_torque
    counts = t0 / 9.50 / q
    lo, hi = t0 / ((round(counts) + 1) * q), t0 / (max(round(counts) - 1, 1) * q)
    return [
        note(
            "identify.table46-fit",
            "Table 4.6, Eq. 4.33",
            "sigma_0(z) = k1 + k2 exp(-(z/k3)^2) with k1 = 2.06, k2 = 4.4, k3 = 0.004 (from "
            "literature) describes the thesis's own Table 4.6",
            value=f"least squares: k1 {fit.k1:.3f}, k2 {fit.k2:.3f}, k3 {fit.k3:.5f}",
            detail=f"points (z = T0/sigma_0, sigma_0) of Table 4.6 with rated torque 0.095 N m; "
            f"relative rms misfit {rel_fit:.1%} for the fit vs {rel_thesis:.1%} for the "
            f"thesis's k (rms {rms_thesis:.2f} N m/rad); sigma_0(0): fit {fit.k1 + fit.k2:.2f}, "
            f"thesis {THESIS_K[0] + THESIS_K[1]:.2f}, Table 4.6 at 2 %: 9.50. The 2 % and 8 % "
            "points are off any monotonic curve.",
        ),
        note(
            "identify.table46-2pct-resolution",
            "Table 4.6, Appendix A",
            "sigma_0 = 9.50 N m/rad at T0 = 2 % rests on a displacement the encoder resolves",
            value=f"{counts:.2f} counts",
            detail=f"theta = T0/sigma_0 = {t0 / 9.50:.3g} rad = {counts:.2f} counts of the "
            f"axis-b preset's 16-bit encoder (q = {q:.3g} rad): one count either way gives "
            f"sigma_0 from {lo:.1f} to "
            f"{hi:.1f} N m/rad, so the 2 % point cannot tell 9.5 from the 6.4 of Eq. 4.33.",
        ),
    ]


@register("identify.stiction-damping", "identify.stiction-inertia-needed")
def _stiction_damping() -> list[Row]:
    ps = load_preset("axis-b")
    f, rig = ps.friction, ps.rig
    s0_hi, s0_lo = f.k1 + f.k2, f.k1  # sigma_0(0) and sigma_0(z -> inf)
    zeta = [(f.sigma1 + f.sigma2) / (2 * math.sqrt(s * rig.J_m)) for s in (s0_hi, s0_lo)]
    j_need = (f.sigma1 + f.sigma2) ** 2 / (4 * s0_hi)
    s1_max = 2 * math.sqrt(s0_hi * rig.J_m) - f.sigma2
    return [
        note(
            "identify.stiction-damping",
            "Eq. 4.10, Sec. 4.3.4 (4), Sec. 4.4.2",
            "with the identified sigma_1 = 0.06 N m s/rad the stiction response vibrates like "
            "an under-damped second-order system (zeta < 1, Sec. 4.4.2)",
            value=f"zeta {min(zeta):.1f} to {max(zeta):.1f}",
            detail=f"INCONSISTENT (new): zeta = (sigma_1 + sigma_2)/(2 sqrt(sigma_0 J_m)) with "
            f"J_m = {rig.J_m:g} kg m^2 (30 W SGMAH-A3 rotor, preset axis-b) and sigma_0 from "
            f"{s0_lo:g} to {s0_hi:g} N m/rad (Eq. 4.33): far over-damped, no vibration; the "
            "virtual rig's step response confirms it (identify.virtual-sigma1). The thesis "
            "itself notes its simulations were more damped than its measurements.",
        ),
        note(
            "identify.stiction-inertia-needed",
            "Eq. 4.10, Table 4.2",
            "what zeta < 1 would take, given the other identified values",
            value=f"J_m >= {j_need:.3g} kg m^2 or sigma_1 <= {s1_max:.3g} N m s/rad",
            detail=f"at sigma_0 = {s0_hi:g} N m/rad: J_m would have to be "
            f"{j_need / rig.J_m:.0f} times the 30 W motor's rotor inertia (a motor-side "
            "inertia that large is implausible even with the harmonic drive's wave generator), "
            f"or sigma_1 {f.sigma1 / s1_max:.0f} times smaller.",
        ),
    ]


@register("identify.lugre-passivity")
def _passivity() -> list[Row]:
    ps = load_preset("axis-b")
    f = ps.friction
    p = friction_vector(f)
    lugre = lugre_function()
    z, v = ca.SX.sym("z"), ca.SX.sym("v")
    _, t_fr = lugre(z, v, p)
    # damping seen by fast motion: dT_fr/dv with the bristle state frozen
    damp = ca.Function("d", [z, v], [ca.jacobian(t_fr, v)])
    vs = f.vs
    level = f.Tc + (f.Ts - f.Tc) * math.exp(-1.0)  # S(v_s)
    z_ss = brentq(lambda zz: f.sigma0_at(zz) * zz - level, 0.0, 1.0)  # sigma_0(z) z = S(v)
    d = float(damp(z_ss, vs))
    ds = -(f.Ts - f.Tc) * 2 * vs / vs**2 * math.exp(-1.0)  # S'(v_s)
    closed = f.sigma1 * vs * ds / level + f.sigma2
    return [
        note(
            "identify.lugre-passivity",
            "Eqs. 4.4-4.6, Sec. 4.3.4 (4)",
            "LuGre with the identified sigma_1 = 0.06 is a dissipative friction model",
            value=f"dT_fr/dv = {d:.3g} N m s/rad at v = v_s (z frozen)",
            detail="linearized about steady sliding at v_s, the friction's damping against "
            "motion faster than the bristle relaxation (rate v sigma_0/S(v)) is sigma_1 v S'(v)"
            f"/S(v) + sigma_2 (CasADi jacobian at the steady z; closed form {closed:.6g}): "
            "negative, so a velocity or "
            "position loop softer than that limit-cycles near v_s. The virtual rig's loops are "
            "stiffer for this reason; a velocity-dependent sigma_1 (Canudas de Wit et al.) "
            "would avoid it.",
        )
    ]


@register("identify.vs-reading", "identify.filter-delay")
def _vs_and_filter() -> list[Row]:
    f = load_preset("axis-b").friction
    d = f.Ts - f.Tc
    vmin = min_friction_speed(f.Tc, d, f.vs, f.sigma2)

    # v_s for which the curve's minimum is at 35 rpm (the thesis's reading taken literally)
    def g(vs):
        return min_friction_speed(f.Tc, d, vs, f.sigma2) - f.vs

    vs_lit = brentq(g, 0.3 * f.vs, 0.99 * f.vs)
    # Eqs. 4.27-4.29 on a ramp: each pass lags/leads by a/(1-a) samples, the mean by none.
    dt, tau = 1e-3, 0.01
    k = np.arange(2000, dtype=float)
    ramp = 0.5 * k
    avg = fb_average(ramp, dt, tau)
    fwd = forward_pass(ramp, dt, tau)
    inner = slice(500, 1500)
    lag_avg = float(np.max(np.abs(avg[inner] - ramp[inner])) / 0.5)
    a = math.exp(-dt / tau)
    lag_fwd = float(np.mean(ramp[inner] - fwd[inner]) / 0.5)
    return [
        note(
            "identify.vs-reading",
            "Sec. 4.3.4 (2), Table 4.4, Eq. 4.3",
            "v_s = 35 rpm is read where the friction is minimum (Fig. 4.19)",
            value=f"minimum of Eq. 4.3 at {vmin * 30 / math.pi:.1f} rpm",
            detail=f"with the thesis's T_C, T_S, sigma_2 and v_s = 35 rpm the Stribeck curve's "
            f"minimum lies at {vmin:.3f} rad/s ({vmin * 30 / math.pi:.1f} rpm): with sigma_2 > 0 "
            f"it is always above v_s. Read literally (minimum at 35 rpm), v_s would be "
            f"{vs_lit:.3f} rad/s ({vs_lit * 30 / math.pi:.1f} rpm). identify fits v_s by "
            "least squares and prints both.",
        ),
        compare(
            "identify.filter-delay",
            "Eqs. 4.27-4.29",
            "the mean of the forward and backward first-order passes removes the filter delay",
            expected=0.0,
            value=lag_avg,
            rtol=0.0,
            atol=1e-9,
            detail=f"ramp at 1 kHz, tau = 10 ms: largest interior deviation of Eq. 4.29 in "
            f"samples; the forward pass alone lags {lag_fwd:.3f} samples (a/(1-a) = "
            f"{a / (1 - a):.3f}). scipy's filtfilt would cascade the passes instead.",
        ),
    ]


@register(
    "identify.virtual-Tc",
    "identify.virtual-sigma2",
    "identify.virtual-vs",
    "identify.virtual-sigma1",
    "identify.virtual-Ts-breakaway",
    "identify.virtual-sigma0z",
    "identify.virtual-constant-sigma0",
)
def _virtual() -> list[Row]:
    ps = load_preset("axis-b")
    truth = ps.friction
    const = LuGreParams(
        Tc=truth.Tc, Ts=truth.Ts, sigma2=truth.sigma2, vs=truth.vs, sigma1=truth.sigma1, sigma0=5.0
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = write_rig_dataset(ps, Path(tmp) / "rig")
        res = run_procedure(load_manifest(out / "manifest.toml"))
        out_c = write_rig_dataset(ps.replace(friction=const), Path(tmp) / "const")
        res_c = run_procedure(load_manifest(out_c / "manifest.toml"))
    rated = ps.rig.rated_torque
    secants = [(h.T0 / rated * 100, h.sigma0_spring) for h in res_c.hysteresis if not h.sliding]
    est = res.params.friction
    fit = res.maps["free"]
    ts_map = 0.5 * (fit.pos.Ts + fit.neg.Ts)
    ref = "Sec. 4.3.4, virtual rig (preset axis-b)"
    return [
        compare(
            "identify.virtual-Tc",
            ref + " (1)",
            "integral method (Eqs. 4.14-4.26, LS over windows) recovers T_C",
            expected=truth.Tc,
            value=est.Tc,
            rtol=0.02,
            detail="bound: the neglected Stribeck term above half the peak speed (>= 1.7 v_s) "
            "is <= (T_S - T_C) exp(-1.7^2) = 0.8 % of T_C; plus noise",
        ),
        compare(
            "identify.virtual-sigma2",
            ref + " (1)",
            "integral method recovers sigma_2",
            expected=truth.sigma2,
            value=est.sigma2,
            rtol=0.05,
            detail="the Stribeck residue falls with speed, so it leaks into the slope: a few %",
        ),
        compare(
            "identify.virtual-vs",
            ref + " (2)",
            "least squares on Eq. 4.3 over the constant-speed map recovers v_s",
            expected=truth.vs,
            value=est.vs,
            rtol=0.02,
            detail=f"map fit T_S {ts_map:.5f} N m (truth {truth.Ts}); 30 runs, 0.2 % torque "
            "noise averaged over 500 samples each",
        ),
        compare(
            "identify.virtual-sigma1",
            ref + " (4)",
            "the least-squares second-order fit of the step response recovers sigma_1",
            expected=truth.sigma1,
            value=est.sigma1,
            rtol=0.06,
            detail="linearization (sigma_0 constant, z = theta) below T_S; fitted zeta "
            + ", ".join(f"{s.zeta:.1f}" for s in res.steps),
        ),
        note(
            "identify.virtual-Ts-breakaway",
            ref + " (1)",
            "T_S is read from the input torque at break-away",
            value=f"{est.Ts:.4g} N m at break-away vs {truth.Ts} N m true",
            detail="with sigma_1 = 0.06 the bristle damping adds sigma_1 dz/dt ~ "
            "(sigma_1/sigma_0) dT/dt (about 10 ms x 1 N m/s) at break-away in this position-"
            f"controlled run; the constant-speed map gives T_S = {ts_map:.4g} N m. The "
            "thesis's 2.15e-2 N m read this way suggests a much smaller effective sigma_1.",
        ),
        note(
            "identify.virtual-sigma0z",
            ref + " (3)",
            "sigma_0 per amplitude (Eq. 4.32) and Eq. 4.33 by least squares",
            value=(
                f"k1 {est.k1:.3f}, k2 {est.k2:.3f}, k3 {est.k3:.5f} vs true "
                f"{truth.k1}, {truth.k2}, {truth.k3}"
            ),
            detail="sigma_0 = 2 T0/theta_pp takes theta for z; near T_S z lags theta (the |v| "
            "term of Eq. 4.5), so the largest stiction amplitude reads low and pulls k1 down",
        ),
        note(
            "identify.virtual-constant-sigma0",
            ref + " (3), Table 4.6",
            "sigma_0 is not a constant value (Table 4.6 falls with T0)",
            value=", ".join(f"{p:.0f} %: {v:.2f}" for p, v in secants),
            detail="Eq. 4.32 applied to a virtual rig with a CONSTANT sigma_0 = 5 N m/rad: the "
            "secants fall with the amplitude by themselves (z lags theta, sigma_1 dz/dt widens "
            "the loop), so part of Table 4.6's fall (9.5 to 2.06) is the method's, not the "
            "bristles'.",
        ),
    ]
