"""Check rows of thesis Section 4.4 (verification), from the simulations of design/sec44.py.

Every value is simulated on the fixed-load rig of Eq. 4.13 with preset axis-b (LuGre friction
of Tables 4.3-4.6); see :mod:`servoforge.design.sec44` for the inputs and definitions.
Rows whose statement is "project's finding" state what the simulation shows where it
contradicts the thesis's text; they FAIL if the model stops showing it.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..design import sec44
from ..models.paramset import load_preset
from . import Row, compare, note, register

_REF1, _REF2, _REF3 = (
    "Sec. 4.4.1, Figs. 4.24-4.26",
    "Sec. 4.4.2, Figs. 4.28-4.30",
    "Sec. 4.4.3, Eq. 4.37, Table 4.7",
)


def _flag(id: str, ref: str, statement: str, ok: bool, *, expected, value, detail: str) -> Row:
    """Make a row of a yes/no claim: PASS when it holds in the simulation, FAIL otherwise."""
    return Row(id, ref, statement, expected, value, "-", "PASS" if ok else "FAIL", detail=detail)


@register(
    "sec44.sine-10pct",
    "sec44.sine-15pct",
    "sec44.sine-32pct-calibration",
    "sec44.sine-peak-reading",
    "sec44.sine-rolling",
)
def _sine() -> list[Row]:
    ps = load_preset("axis-b")
    f, rig = ps.friction, ps.rig
    runs = {p: sec44.sine_torque(f, rig, p) for p in (10, 15, 32)}
    fits = {r: sec44.fit_sine_peaks(f, rig, r) for r in ("peak", "half_amplitude")}
    th = sec44.THESIS_SINE_PEAKS
    tol = (
        "rtol 5 % (project's): the thesis prints two digits (+-2.9 % at 1.7e-3, +-1.3 % at "
        "3.9e-3) and calls its own simulation-vs-measurement gap of 6 % at 10 % 'nearly the same'"
    )
    rows = []
    for p in (10, 15):
        s = runs[p]
        rows.append(
            compare(
                f"sec44.sine-{p}pct",
                _REF1,
                f"simulated maximum displacement under a 2 Hz sine torque of {p} % rated, read as "
                "the hysteresis loop's half width (max - min)/2 (how Sec. 4.3.4 (3) records it)",
                expected=th[p],
                value=s.half_amplitude,
                rtol=0.05,
                detail=f"{tol}. Largest |theta| from rest instead: {s.peak:.3g} rad "
                f"({s.peak / th[p] - 1:+.0%}), see sec44.sine-peak-reading. Measured "
                f"{sec44.THESIS_SINE_MEASURED[p]:g} rad.",
            )
        )
    s32 = runs[32]
    rows.append(
        compare(
            "sec44.sine-32pct-calibration",
            _REF1,
            "CALIBRATION, not a prediction: the peak displacement at 32 % rated (0.61 rad) is "
            "what preset axis-b's unprinted K_C was fitted to",
            expected=th[32],
            value=s32.peak,
            rtol=2e-3,
            detail="the preset's K_C = 0.01577 N m/rad reproduces it to 3 digits; it tests the "
            "calibration is still in force, nothing else. Half width "
            f"{s32.half_amplitude:.4g} rad.",
        )
    )
    pk, hw = fits["peak"], fits["half_amplitude"]
    rows.append(
        note(
            "sec44.sine-peak-reading",
            _REF1 + ", Eq. 4.33",
            "which parameter set reproduces all three printed peaks (1.7e-3, 3.9e-3, 0.61 rad)",
            value=f"largest |theta|: k1 {pk.k1:.3g}, k2 {pk.k2:.3g}; half width: k1 {hw.k1:.3g}, "
            f"k2 {hw.k2:.3g} (thesis 2.06, 4.4)",
            detail="read as the largest |theta| from rest the preset gives "
            f"{runs[10].peak:.3g} and "
            f"{runs[15].peak:.3g} rad ({runs[10].peak / th[10] - 1:+.0%}, "
            f"{runs[15].peak / th[15] - 1:+.0%}); read as the loop's half width "
            f"{runs[10].half_amplitude:.3g} and {runs[15].half_amplitude:.3g} rad "
            f"({runs[10].half_amplitude / th[10] - 1:+.1%}, "
            f"{runs[15].half_amplitude / th[15] - 1:+.1%}). "
            f"Solving for (k1, k2, K_C) with k3 = {pk.k3:g} held so that the runs hit all three "
            f"exactly: largest |theta| needs sigma_0(0) = {pk.k1 + pk.k2:.2f}, sigma_0(inf) = "
            f"{pk.k1:.2f} N m/rad, K_C {pk.K_C:.4g} (converged: {pk.converged}); half width needs "
            f"sigma_0(0) = {hw.k1 + hw.k2:.2f}, sigma_0(inf) = {hw.k1:.2f}, K_C {hw.K_C:.4g} "
            f"(converged: {hw.converged}); the thesis's set has 6.46 and 2.06. The thesis's own "
            "set is consistent with its printed peaks (within 3 %) only under the half-width "
            "reading; 0.61 rad fixes K_C either way.",
        )
    )
    zs = s32.z_s
    ok = s32.rolling and not runs[10].rolling and not runs[15].rolling
    rows.append(
        _flag(
            "sec44.sine-rolling",
            _REF1,
            "no rolling below T_S (10, 15 %), rolling above it (32 %): |theta| beyond the "
            "largest presliding deflection z_s (sigma_0(z_s) z_s = T_S)",
            ok,
            expected="10 %: no, 15 %: no, 32 %: yes",
            value=", ".join(f"{p} %: {'yes' if runs[p].rolling else 'no'}" for p in (10, 15, 32)),
            detail=f"z_s = {zs:.4g} rad; largest |theta| {runs[10].peak:.3g}, {runs[15].peak:.3g}, "
            f"{s32.peak:.3g} rad; energy per period (loop area) {runs[10].loop_area:.3g}, "
            f"{runs[15].loop_area:.3g}, {s32.loop_area:.3g} J",
        )
    )
    return rows


@register("sec44.square-peaks", "sec44.square-overdamped", "sec44.square-30pct-slides")
def _square() -> list[Row]:
    ps = load_preset("axis-b")
    f, rig = ps.friction, ps.rig
    runs = {p: sec44.square_torque(f, rig, p) for p in (10, 15, 30)}
    s10, s15, s30 = runs[10], runs[15], runs[30]
    per = s10.period
    lin = [(f.sigma1 + f.sigma2) / (2 * math.sqrt(s * rig.J_m)) for s in (f.k1 + f.k2, f.k1)]
    ok = all(runs[p].zeta > 1 and runs[p].reversals == 0 for p in (10, 15))
    return [
        note(
            "sec44.square-peaks",
            _REF2,
            f"maximum displacement under a +-T0 square-wave torque (period {per:g} s, from rest)",
            value=f"10 %: {s10.peak:.3g} rad, 15 %: {s15.peak:.3g} rad, 30 %: {s30.peak:.3g} rad",
            detail="the thesis prints no number (its figures are lost); it says simulation and "
            "experiment peaks are 'almost the same'. The period is this project's choice (2 Hz, "
            "the sine's frequency).",
        ),
        _flag(
            "sec44.square-overdamped",
            _REF2 + ", Eq. 4.10",
            "project's finding (the thesis reports vibration, zeta < 1, in simulation): with "
            "sigma_1 = 0.06 the stiction response to a square-wave edge at 10 and 15 % is "
            "over-damped: no velocity reversal, fitted zeta > 1",
            ok,
            expected="zeta > 1, 0 reversals",
            value=f"10 %: zeta {s10.zeta:.1f}, {s10.reversals} reversals; 15 %: zeta "
            f"{s15.zeta:.1f}, {s15.reversals} reversals",
            detail=f"second-order step response (Eq. 4.34, J_m fixed) fitted to the first edge: "
            f"omega_n {s10.omega_n:.0f} / {s15.omega_n:.0f} rad/s, damped frequency 0 (no "
            f"vibration), overshoot {s10.overshoot:.1g} / {s15.overshoot:.1g}, relative rms "
            f"{s10.fit_rms:.1e} / {s15.fit_rms:.1e}; Eq. 4.10 with sigma_0 from {f.k1 + f.k2:g} to "
            f"{f.k1:g} gives zeta {min(lin):.1f} to {max(lin):.1f}. The thesis's 'vibration in "
            "simulation' cannot come from its identified sigma_1 and a 30 W rotor "
            "(identify.stiction-inertia-needed gives what zeta < 1 would take); its remark that "
            "the simulation is 'more damped' than the experiment is the part that holds.",
        ),
        _flag(
            "sec44.square-30pct-slides",
            _REF2,
            "at 30 % rated (above T_S = 22.6 %) the link slides; at 10 and 15 % it stays in "
            "presliding (|theta| below z_s)",
            s30.slides and not s10.slides and not s15.slides,
            expected="10 %: no, 15 %: no, 30 %: yes",
            value=", ".join(f"{p} %: {'yes' if runs[p].slides else 'no'}" for p in (10, 15, 30)),
            detail=f"z_s = {s30.z_s:.4g} rad; at 30 % the motor travels {2 * s30.peak:.3g} rad "
            f"peak to peak against the spring K_C = {rig.K_C:g} N m/rad",
        ),
    ]


@register(
    "sec44.pd-stiffness",
    "sec44.pd-command-breaks-away",
    "sec44.pd-lugre-rest",
    "sec44.pd-karnopp-rest",
    "sec44.pd-sgn-chatter",
    "sec44.pd-rest-band",
    "sec44.pd-final-position",
)
def _pd() -> list[Row]:
    ps = load_preset("axis-b")
    f, rig = ps.friction, ps.rig
    st = sec44.PDSettings()
    runs = {m: sec44.pd_simulate(f, rig, m, st) for m in ("lugre", "karnopp", "sgn-euler")}
    lu, ka, sg = runs["lugre"], runs["karnopp"], runs["sgn-euler"]
    law = sec44.pd_law_function()
    th = ca.SX.sym("th")
    k_jac = -float(
        ca.Function("k", [th], [ca.jacobian(law(0.0, th, 0.0, rig.J_m, st.K_V, st.K_P), th)])(0.0)
    )
    brk = sec44.pd_breakaway_command(f, rig, st)
    expected_brk = f.Ts / (rig.J_m * 160.0 * 40.0)  # Table 4.3 T_S, Table 4.7 gains (1/s)
    chat = sec44.chatter_velocity(f, rig, st)
    w_loop = math.sqrt(st.K_V * st.K_P + rig.K_C / rig.J_m)
    zeta_loop = st.K_V / (2 * w_loop)
    h = st.servo_period / st.substeps
    band = st.karnopp_dv_over_vs * f.vs
    near_vs = float(
        np.sum((np.abs(lu.omega) > 0.5 * f.vs) & (np.abs(lu.omega) < 2 * f.vs)) * st.servo_period
    )
    setup = (
        f"step of {st.command:g} rad (motor side) from rest, PD sampled every "
        f"{st.servo_period * 1e6:g} us (encoder rounding, backward-difference velocity, ZOH), "
        f"rig of Eq. 4.13 with K_C = {rig.K_C:g} N m/rad, {st.t_end:g} s; limit cycle = more "
        f"than one count peak to peak of the detrended encoder reading over the last "
        f"{st.window:g} s"
    )
    rows = [
        compare(
            "sec44.pd-stiffness",
            _REF3 + " (erratum 9)",
            "the PD loop's position stiffness J_m K_V K_P (K_V, K_P in 1/s) needs an error of "
            "T_S / (J_m K_V K_P) before the motor can break away",
            expected=expected_brk,
            value=brk,
            rtol=1e-3,
            detail=f"value: smallest command step that moves the sampled loop with the Karnopp "
            f"plant (bisection, 20 ms runs); expected from Table 4.3's T_S and Table 4.7's gains "
            f"with the preset's J_m = {rig.J_m:g} kg m^2; the loop Function's jacobian gives "
            f"J_m K_V K_P = {k_jac:.4g} N m/rad.",
        ),
        _flag(
            "sec44.pd-command-breaks-away",
            _REF3,
            f"the stated command ({st.command:g} rad) breaks the motor away: it slides faster "
            "than v_s",
            float(np.max(np.abs(lu.omega))) > f.vs and float(np.max(np.abs(ka.omega))) > f.vs,
            expected=f"peak speed > v_s = {f.vs:.3g} rad/s",
            value=f"LuGre {np.max(np.abs(lu.omega)):.3g}, "
            f"Karnopp {np.max(np.abs(ka.omega)):.3g} rad/s",
            detail=f"initial loop torque {lu.torque[0]:.4g} N m = {lu.torque[0] / f.Ts:.2f} T_S "
            f"({lu.torque[0] / rig.rated_torque:.0%} of rated)",
        ),
        compare(
            "sec44.pd-lugre-rest",
            _REF3,
            "with LuGre friction the loop comes to rest (no limit cycle)",
            expected=0.0,
            value=lu.oscillation_counts,
            rtol=0.0,
            atol=1.0,
            detail=f"{setup}. Creep over the window {lu.creep_counts:.2g} counts. The LuGre "
            f"model's non-dissipative range near v_s (identify.lugre-passivity) is crossed "
            f"only while decelerating ({near_vs * 1e3:.1f} ms with 0.5 v_s < |v| < 2 v_s), too "
            "briefly for a cycle to build up.",
        ),
        _flag(
            "sec44.pd-karnopp-rest",
            _REF3,
            "project's finding (the thesis reports continuous vibration with the classical model): "
            "the classical model simulated with Karnopp's stick band comes to rest as well",
            ka.at_rest and not ka.limit_cycle,
            expected="at rest: 0 counts, < 1 count creep",
            value=f"{ka.oscillation_counts:.3g} counts, creep {ka.creep_counts:.2g} counts",
            detail=f"Stribeck curve (Eq. 4.3) with stick band dv = {band:.3g} rad/s "
            f"({st.karnopp_dv_over_vs:g} v_s), explicit Euler h = {h * 1e6:.3g} us. With a "
            "continuous PD and a friction that only dissipates no limit cycle can exist; the "
            "sampled loop does not create one either.",
        ),
        compare(
            "sec44.pd-sgn-chatter",
            _REF3,
            "mechanism of the thesis's 'continuous vibration': the classical model with a plain "
            "sgn(v) chatters at the integration step; the velocity jumps by 2 T_S h / J_m",
            expected=chat,
            value=sg.velocity_p2p,
            rtol=0.05,
            detail=f"same loop and step h = {h * 1e6:.3g} us, sgn(v) without stick logic: "
            f"velocity peak to peak over the window (expected: the closed form; the rest of the "
            f"torque changes little over one step: 5 %). It oscillates {sg.oscillation_counts:.3g} "
            f"counts (limit cycle: {sg.limit_cycle}) and creeps {sg.creep_counts:.3g} counts in "
            f"{st.window:g} s toward the friction-free equilibrium (final {sg.final:.4g} rad, the "
            "chattering sgn averages to almost no friction): a numerical artefact whose size "
            "scales with h, not a property of the classical model.",
        ),
        _flag(
            "sec44.pd-rest-band",
            _REF3,
            "where each model stops, friction holds the loop: |T_ref - K_C theta| <= T_S",
            lu.rest_torque <= f.Ts and ka.rest_torque <= f.Ts,
            expected="<= 1 T_S",
            value=f"LuGre {lu.rest_torque / f.Ts:.3f} T_S, Karnopp {ka.rest_torque / f.Ts:.3f} T_S",
            detail=f"without friction the loop s^2 + K_V s + K_V K_P + K_C/J_m is under-damped "
            f"(zeta {zeta_loop:.2f}); with friction both models stop on the first approach "
            f"(largest theta = final theta: {np.max(lu.theta) <= lu.final + 1e-12} / "
            f"{np.max(ka.theta) <= ka.final + 1e-12}), where the loop torque has fallen to the "
            "stick limit",
        ),
        note(
            "sec44.pd-final-position",
            _REF3 + ", Fig. 4.31 (b)",
            "final position with LuGre vs the classical model (the thesis: LuGre ends closer to "
            "the experiment)",
            value=f"LuGre {lu.final:.5g} rad, Karnopp {ka.final:.5g} rad",
            detail=f"difference {abs(lu.final - ka.final):.3g} rad = "
            f"{abs(lu.final - ka.final) / lu.q:.0f} encoder counts; the friction-free "
            f"equilibrium is {st.command * k_jac / (k_jac + rig.K_C):.4g} rad. "
            f"Both stop where the loop torque falls to their stick limit (rest torque "
            f"{lu.rest_torque / f.Ts:.3f} and {ka.rest_torque / f.Ts:.3f} T_S). No experiment to "
            "compare with.",
        ),
    ]
    return rows
