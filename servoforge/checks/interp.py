"""Check rows for the successive interpolation and the PTC study (thesis chapter 2)."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
from scipy.special import beta

from ..design.interp import (
    InterpConfig,
    basic_function_integral_coeffs,
    build_stream,
    derive_segment,
    interpolate,
    segment_shape,
)
from ..design.interp_study import (
    GOAL,
    compare_methods,
    demo_points,
    demo_rest_flags,
    ptc_study,
    random_overshoot_stats,
)
from ..design.ptc import PTCConfig, derive_ptc, simulate_ptc
from ..design.spline import spline_sample_function
from . import Row, compare, erratum, note, register

CFG = InterpConfig()


def _holds(id: str, ref: str, statement: str, ok: bool, expected: str, value, detail: str) -> Row:
    """Return a row for an inequality the thesis states (PASS when it holds)."""
    return Row(id, ref, statement, expected, value, "-", "PASS" if ok else "FAIL", detail=detail)


@register("interp.eq2.7-normalization", "interp.eq2.7-coefficients", "interp.norm-general-N")
def _basic_function() -> list[Row]:
    sh = segment_shape(2)
    c = 630 * basic_function_integral_coeffs(2, 1.0)
    printed = np.array([126.0, -420.0, 540.0, -315.0, 70.0])
    worst = max(abs(segment_shape(N).norm / beta(2 * N + 1, 2 * N + 1) - 1) for N in (1, 2, 3, 4))
    return [
        compare(
            "interp.eq2.7-normalization",
            "Eq. 2.7",
            "For 2N = 4 the integral of f = t^4 (t - Tsu)^4 over the segment is Tsu^9/630, so "
            "630/Tsu^9 normalizes it.",
            expected=630.0,
            value=1.0 / sh.norm,
            rtol=1e-12,
            detail="norm derived from the binomial expansion integrated term by term, exact "
            "rationals (1/630 = (4!)^2/9!)",
        ),
        compare(
            "interp.eq2.7-coefficients",
            "Eq. 2.7",
            "630 int f dt = 70 t^9 - 315 Tsu t^8 + 540 Tsu^2 t^7 - 420 Tsu^3 t^6 + 126 Tsu^4 "
            "t^5 (max coefficient difference, Tsu = 1).",
            expected=0.0,
            value=float(np.max(np.abs(c[5:] - printed))),
            rtol=0.0,
            atol=1e-12,
            detail="coefficients t^0..t^4 are zero as printed (derived: "
            f"{np.max(np.abs(c[:5])):.1g})",
        ),
        compare(
            "interp.norm-general-N",
            "Eq. 2.1, Sec. 2.2",
            "For general N the normalization is int_0^1 t^2N (t-1)^2N = B(2N+1, 2N+1) "
            "(max relative deviation, N = 1..4).",
            expected=0.0,
            value=float(worst),
            rtol=0.0,
            atol=1e-13,
        ),
    ]


def _segment_end_error(N: int) -> float:
    d = derive_segment(N)
    keys = ("t", "Tsu", "X0", "V0", "U0", "X1", "V1", "U1")
    f = ca.Function("seg", [d[k] for k in keys], [d["X_T"], d["V_T"], d["a_T"]])
    rng = np.random.default_rng(N)
    T = CFG.Tsu
    worst = 0.0
    for _ in range(10):
        X0, X1 = rng.normal(size=2)
        V0, V1 = rng.normal(size=2) / T
        U0, U1 = rng.normal(size=2) / T**2
        out = [float(v) for v in f(T, T, X0, V0, U0, X1, V1, U1)]
        for got, want, s in zip(out, (X1, V1, U1), (1, 1 / T, 1 / T**2), strict=True):
            worst = max(worst, abs(got - want) / s)
    return worst


def _boundary_jumps(N: int, X: np.ndarray) -> np.ndarray:
    cfg = replace(CFG, N=N, auto_rest=False)
    fs = build_stream(cfg)
    st = fs.init(X[:1])
    worst = np.zeros(4)
    scale = np.abs(np.diff(X)).max() / cfg.Tsu ** np.arange(4)
    for k in range(1, len(X)):
        new = fs.update(st, X[k : k + 1], [0], 0)
        a = [float(q) for q in fs.sample(st, cfg.n)] + [float(fs.sample_jerk(st, cfg.n))]
        b = [float(q) for q in fs.sample(new, 0)] + [float(fs.sample_jerk(new, 0))]
        worst = np.maximum(worst, np.abs(np.subtract(a, b)) / scale)
        st = new
    return worst


@register(
    "interp.segment-end",
    "interp.through-points",
    "interp.continuity",
    "interp.jerk-needs-2N4",
    "interp.ramp-exact",
    "interp.parabola-exact",
)
def _policies() -> list[Row]:
    rng = np.random.default_rng(2)
    X = np.cumsum(rng.normal(scale=1e-3, size=30))
    worst_pts = 0.0
    for N in (1, 2, 3):
        r = interpolate(X, replace(CFG, N=N))
        worst_pts = max(worst_pts, float(np.max(np.abs(r.x[r.point_index[1:], 0] - X[1:]))))
    jumps = _boundary_jumps(2, X)
    jumps1 = _boundary_jumps(1, X)
    rows = [
        compare(
            "interp.segment-end",
            "Sec. 2.3.1 policies 1-3, Eqs. 2.8-2.25",
            "Each segment ends exactly on the point's position, velocity and acceleration "
            "commands (max error over random commands, N = 1..3, in units of X, X/Tsu, "
            "X/Tsu^2).",
            expected=0.0,
            value=max(_segment_end_error(N) for N in (1, 2, 3)),
            rtol=0.0,
            atol=1e-8,
            detail="symbolic segment (CasADi SX, general Tsu) evaluated at t = Tsu = 2 ms; "
            "tolerance: powers of Tsu up to Tsu^15 in double",
        ),
        compare(
            "interp.through-points",
            "Sec. 2.4.1, Fig. 2.7",
            "The interpolated command passes through every point (max |x - X(j)| over 30 "
            "random points, N = 1..3, streaming Functions) [m].",
            expected=0.0,
            value=worst_pts,
            rtol=0.0,
            atol=1e-15,
            detail="points of size ~5e-3 m: rounding is ~1e-18",
        ),
        compare(
            "interp.continuity",
            "Sec. 2.3.1, Fig. 2.2",
            "Position, velocity, acceleration and jerk are continuous at every segment "
            "boundary for 2N = 4 (max jump, normalized by max|dX|/Tsu^k).",
            expected=0.0,
            value=float(jumps.max()),
            rtol=0.0,
            atol=1e-9,
            detail="jumps x, v, a, j = " + ", ".join(f"{j:.1e}" for j in jumps),
        ),
        _holds(
            "interp.jerk-needs-2N4",
            "Eq. 2.1",
            "With 2N = 2 the jerk is not continuous (f'' != 0 at the ends), so 2N >= 4 is "
            "needed for jerk continuity.",
            bool(jumps1[3] > 1e-3),
            "jump > 1e-3",
            float(jumps1[3]),
            "normalized jerk jump with N = 1; x, v, a still continuous: "
            + ", ".join(f"{j:.1e}" for j in jumps1[:3]),
        ),
    ]
    # a ramp between rest times (0 held on X(0..2), ramp 1..10 mm, 10 mm held), rest rule on
    ramp = 1e-3 * np.r_[0.0, 0.0, np.arange(11.0), 10.0, 10.0]
    r = interpolate(ramp, CFG)
    ta = r.t_aligned / CFG.Tsu  # the output passes X(j) at ta = j
    mid = (ta >= 3) & (ta <= 11)  # between the second and the second-to-last ramp points
    line = 1e-3 * (ta - 2)
    off = float(np.max(np.abs(r.x[~mid, 0] - np.clip(line, 0, 1e-2)[~mid])))
    rows.append(
        compare(
            "interp.ramp-exact",
            "Sec. 2.4.1, Figs. 2.7-2.9",
            "On a ramp between rest times the interpolation is the ramp itself away from its "
            "ends (max error from the second to the second-to-last ramp point) [m].",
            expected=0.0,
            value=float(np.max(np.abs(r.x[mid, 0] - line[mid]))),
            rtol=0.0,
            atol=1e-15,
            detail="Eqs. 2.2-2.3 are exact on a line; the segments into and out of the rest "
            f"differ from the ramp-and-hold by up to {off:.2e} m",
        )
    )
    cfg = replace(CFG, auto_rest=False)
    P = 1e-3 * np.arange(12.0) ** 2
    r = interpolate(P, cfg)
    ta = r.t_aligned / cfg.Tsu
    mid = (ta >= 2) & (ta <= 10)
    exact = 1e-3 * ta**2
    rows.append(
        compare(
            "interp.parabola-exact",
            "Sec. 2.4.1, Fig. 2.7",
            "On a parabola (uniformly accelerated motion) the interpolation is the parabola "
            "itself away from its ends (max error between X(2) and X(K-2)) [m].",
            expected=0.0,
            value=float(np.max(np.abs(r.x[mid, 0] - exact[mid]))),
            rtol=0.0,
            atol=1e-14,
            detail="Eqs. 2.2-2.3 are exact for polynomials of degree <= 2 (tolerance: rounding "
            "of positions up to 0.1 m); near the ends the start and end processing differ "
            f"from it (max {np.max(np.abs(r.x[~mid, 0] - exact[~mid])):.2e} m)",
        )
    )
    return rows


def _eq226(X0: float, X_asp2: float) -> float:
    """Eq. 2.26 as read by erratum 3 (the thesis's statement, expected side only)."""
    return X0 + (X_asp2 - X0) / 4


@register("interp.delay", "interp.start-immediate", "interp.eq2.26-erratum")
def _start() -> list[Row]:
    X = demo_points("ramp") + 0.01  # X(0) != 0, so the printed and the read Eq. 2.26 differ
    r = interpolate(X, CFG)
    n = CFG.n
    # The start-processed sequence of Fig. 2.5: X_new(1) (Eq. 2.26 with X_asp(2) = X(1)) is
    # passed at 2 Tsu, every X(j) two command periods after its arrival at j Tsu. Each target
    # is located in the output (nearest sample on the rising ramp) and its time compared.
    targets = [(_eq226(X[0], X[1]), 2 * CFG.Tsu)]
    targets += [(X[j], (j + 2) * CFG.Tsu) for j in range(1, len(X) - 1)]
    rising = np.nonzero(np.diff(r.x[:, 0]) > 0)[0] + 1
    errs = []
    for pos, t_want in targets:
        m = rising[int(np.argmin(np.abs(r.x[rising, 0] - pos)))]
        errs.append(abs(r.t[m] - t_want))
    moving = np.nonzero(r.x[:, 0] != X[0])[0][0]
    starts_at_once = math.isclose(r.t[moving], CFG.Tsu + CFG.Ts, rel_tol=1e-12)
    x_new = _eq226(X[0], X[1])
    shift = 10.0
    good = lambda Y: interpolate(Y, replace(CFG, start="corrected")).x  # noqa: E731
    bad = lambda Y: interpolate(Y, replace(CFG, start="printed")).x  # noqa: E731
    inv_good = float(np.max(np.abs(good(X + shift) - shift - good(X))))
    inv_bad = float(np.max(np.abs(bad(X + shift) - shift - bad(X))))
    # the corrected start must also be Eq. 2.26's value, not just any invariant one
    at_2tsu = float(np.max(np.abs(good(X + shift)[2 * n, 0] - _eq226(X[0] + shift, X[1] + shift))))
    return [
        compare(
            "interp.delay",
            "Sec. 2.3, Figs. 2.4-2.5, Eq. 2.26",
            "The output passes X_new(1) of Eq. 2.26 at 2 Tsu and every point X(j) two command "
            "periods after its arrival (largest timing error over the ramp's points) [s].",
            expected=0.0,
            value=float(max(errs)),
            rtol=0.0,
            atol=1e-12,
            detail=f"{len(targets)} targets, each located at the output sample nearest to it; "
            f"time base: sample m is output at m Ts after X(0); timing error of X_new(1) "
            f"{errs[0]:.3g} s",
        ),
        compare(
            "interp.start-immediate",
            "Eq. 2.26, Fig. 2.5",
            "With start processing the motion begins in the first servo sample after X(1) "
            "arrives at Tsu, and the output is at X_new(1) = X(0) + (X_asp(2) - X(0))/4 at "
            "2 Tsu [m].",
            expected=x_new,
            value=float(r.x[2 * n, 0]) if starts_at_once else math.inf,
            rtol=1e-12,
            detail=f"motion starts at {r.t[moving]:.6g} s (Tsu + Ts = {CFG.Tsu + CFG.Ts:.6g} s; "
            "inf would mean another start time); expected: Eq. 2.26 (erratum 3) on the points",
        ),
        erratum(
            "interp.eq2.26-erratum",
            "Eq. 2.26",
            "Start processing must not depend on where the origin is: shifting all points by "
            f"{shift:g} m must shift the output by the same; and the output at 2 Tsu is "
            "X(0) + (X_asp(2) - X(0))/4 (max deviation) [m].",
            printed="X_new(1) = X(0) + (X(0) + X_asp(2))/4",
            expected=0.0,
            value=max(inv_good, at_2tsu),
            printed_value=inv_bad,
            rtol=0.0,
            atol=1e-12,
            number="3",
            detail=f"read as X(0) + (X_asp(2) - X(0))/4: shift deviation {inv_good:.2g} m, "
            f"deviation from that value at 2 Tsu {at_2tsu:.2g} m; the printed form gives a "
            f"shift deviation of {inv_bad:.3g} m (it coincides with the corrected one only "
            "when X(0) = 0, as in the thesis's figures)",
        ),
    ]


@register(
    "interp.overshoot-before-rule",
    "interp.rest-rule-ramp",
    "interp.rest-rule-step",
    "interp.spline-keeps-overshoot",
    "interp.auto-rest",
    "interp.overshoot-example",
    "interp.random-overshoot",
)
def _overshoot() -> list[Row]:
    rows = []
    before, after = {}, {}
    for name in ("ramp-rest", "step-rest"):
        X = demo_points(name)
        before[name] = {k: m for k, (_, m) in compare_methods(X, rest_rule=False).items()}
        after[name] = {k: m for k, (_, m) in compare_methods(X, rest_rule=True).items()}
    ratio = {
        k: before[k]["successive"].overshoot / before[k]["spline-not-a-knot"].overshoot
        for k in before
    }
    rows.append(
        _holds(
            "interp.overshoot-before-rule",
            "Sec. 2.4.1, Fig. 2.8",
            "Before the rest rule both methods overshoot the held goal, the new one less than "
            "the spline (overshoot ratio new/spline not-a-knot, ramp and step with rest).",
            all(0 < v < 1 for v in ratio.values()),
            "0 < ratio < 1",
            ", ".join(f"{k} {v:.3f}" for k, v in ratio.items()),
            "; ".join(
                f"{k}: new {before[k]['successive'].overshoot / GOAL:.2%}, not-a-knot "
                f"{before[k]['spline-not-a-knot'].overshoot / GOAL:.2%}, clamped "
                f"{before[k]['spline-clamped'].overshoot / GOAL:.2%} of the goal"
                for k in before
            )
            + " (the clamped spline overshoots the ramp less than the new method)",
        )
    )
    for name, rid in (
        ("ramp-rest", "interp.rest-rule-ramp"),
        ("step-rest", "interp.rest-rule-step"),
    ):
        rows.append(
            compare(
                rid,
                "Eqs. 2.28-2.29, Fig. 2.9",
                f"With the rest rule the {name.split('-')[0]} command with rest time no longer "
                "overshoots the held goal [m].",
                expected=0.0,
                value=after[name]["successive"].overshoot,
                rtol=0.0,
                atol=1e-15,
                detail=f"before the rule {before[name]['successive'].overshoot:.3e} m; peak "
                f"jerk {after[name]['successive'].peak_jerk:.3g} m/s^3 after",
            )
        )
    spl = {
        k: min(after[k]["spline-not-a-knot"].overshoot, after[k]["spline-clamped"].overshoot)
        for k in after
    }
    rows.append(
        _holds(
            "interp.spline-keeps-overshoot",
            "Sec. 2.1 (2), Figs. 2.1, 2.9",
            "The cubic spline (either end condition) keeps its overshoot of the held goal "
            "[m, the smaller of the two].",
            all(v > 1e-4 * GOAL for v in spl.values()),
            "> 5e-6",
            ", ".join(f"{k} {v:.3e}" for k, v in spl.items()),
            "the rest rule has no counterpart in a spline through all points; the 5e-6 m "
            "threshold (1e-4 of the goal) is the project's",
        )
    )
    dev = 0.0
    for name in ("ramp-rest", "step-rest"):
        X = demo_points(name)
        a = interpolate(X, CFG).x
        b = interpolate(X, replace(CFG, auto_rest=False), rest=demo_rest_flags(X)).x
        dev = max(dev, float(np.max(np.abs(a - b))))
    rows.append(
        compare(
            "interp.auto-rest",
            "Eqs. 2.28-2.29",
            "Automatic rest detection (a point equal to its previous or next point) gives "
            "the same commands as rest times known in advance on the thesis's cases [m].",
            expected=0.0,
            value=dev,
            rtol=0.0,
            atol=0.0,
        )
    )
    r = interpolate([0, 1, 2, 2.9, 3, 3, 3], CFG)
    rows.append(
        compare(
            "interp.overshoot-example",
            "issue 4 (beyond the thesis; the project's own number)",
            "Overshoot is not impossible with the rest rule: 0, 1, 2, 2.9, 3, 3, 3 peaks at "
            "about 3.02.",
            expected=3.02,
            value=float(r.x.max()),
            rtol=0.0,
            atol=5e-3,
        )
    )
    st = random_overshoot_stats(trials=100)
    rows.append(
        note(
            "interp.random-overshoot",
            "Sec. 2.4.1 (random command)",
            "Overshoot beyond a held goal for 100 random commands (8 random points in "
            "[0, 0.05] m, then 3 held; rest rule on): fraction of trials with overshoot, "
            "and mean / p95 / max in % of the 0.05 m range.",
            value="; ".join(
                f"{k}: {v['fraction']:.0%}, {100 * v['mean']:.3f}/{100 * v['p95']:.3f}/"
                f"{100 * v['max']:.3f} %"
                for k, v in st.items()
            ),
            detail="seed 2024; overshoot measured from the moment the output passes the last "
            "point different from the goal, in the direction of the last move",
        )
    )
    return rows


@register("interp.ops-per-sample")
def _cost() -> list[Row]:
    fs = build_stream(CFG)
    sp = spline_sample_function()
    return [
        note(
            "interp.ops-per-sample",
            "Sec. 2.5 (3)",
            "CasADi instructions per servo sample (x, v, a) of the streaming interpolator "
            "and of one cubic spline piece; per command period for the update.",
            value=f"sample {fs.sample.n_instructions()}, spline piece "
            f"{sp.n_instructions()}, update {fs.update.n_instructions()} (per 16 samples)",
            detail="instruction counts include input/output copies; the spline also needs "
            "all points and a global tridiagonal solve before its first sample",
        )
    ]


@register("ptc.eq2.31", "ptc.eq2.32", "ptc.parabola-exact")
def _ptc_derivation() -> list[Row]:
    d = derive_ptc()
    f = ca.Function(
        "tf",
        [d["s"], d["M"], d["K1"], d["K2"]],
        [d["closed_loop"], d["ff_over_xref"], d["closed_loop_ff"]],
    )
    e31 = e32 = e1 = 0.0
    for s in (-50.0, 3.0, 200.0):
        M, K1, K2 = 1.7, 3.5e4, 377.0
        cl, ff, cl1 = (float(q) for q in f(s, M, K1, K2))
        e31 = max(e31, abs(cl / (K1 / (s**2 + K2 * s + K1)) - 1))
        e32 = max(e32, abs(ff / (M * (s**2 + K2 * s)) - 1))
        e1 = max(e1, abs(cl1 - 1))
    pc = PTCConfig()
    t = np.arange(800) * pc.Ts
    res = simulate_ptc(t, 1.5 * t**2, 3.0 * t, np.full(t.size, 3.0), pc)
    return [
        compare(
            "ptc.eq2.31",
            "Eqs. 2.30-2.31",
            "The feedback F = M (K1 (x_ref - x) - K2 x') on 1/(M s^2) gives X/X_ref = K1/(s^2 "
            "+ K2 s + K1) (max relative deviation at 3 values of s).",
            expected=0.0,
            value=e31,
            rtol=0.0,
            atol=1e-14,
        ),
        compare(
            "ptc.eq2.32",
            "Eq. 2.32 (missing; the project's derivation)",
            "Perfect tracking needs F_FF = M (s^2 + K2 s) X_ref; discrete: F_FF(k) = M (a_ref(k) "
            "+ K2 v_ref(k)) (max relative deviation of the derived FF from this form).",
            expected=0.0,
            value=e32,
            rtol=0.0,
            atol=1e-14,
            detail=f"with it X/X_ref - 1 = {e1:.1e}",
        ),
        compare(
            "ptc.parabola-exact",
            "Sec. 2.4.2",
            "Sampled at Ts with ZOH force, the PTC tracks a constant-acceleration reference "
            "exactly (max |error| over 0.1 s) [m].",
            expected=0.0,
            value=float(np.max(np.abs(res.error))),
            rtol=0.0,
            atol=1e-14,
        ),
    ]


@register("ptc.initial-vibration", "ptc.overshoot", "ptc.tracking")
def _ptc_study() -> list[Row]:
    out = ptc_study()

    def reversals(r) -> int:
        w = (r.t >= 0.0) & (r.t <= 0.024)
        v = r.v[w]
        v = v[np.abs(v) > 1e-9]
        return int(np.sum(np.diff(np.sign(v)) != 0))

    rev = {k: reversals(r) for k, (r, _) in out.items() if k[1] == 0.0}
    ovs = {k: m["overshoot"] for k, (_, m) in out.items()}
    ok_ov = ovs[("successive", 0.0)] < min(
        ovs[("spline-not-a-knot", 0.0)], ovs[("spline-clamped", 0.0)]
    )
    pc = PTCConfig()
    avg = ptc_study(ptc=PTCConfig(ff_accel="average"), mass_errors=(0.0,))
    avg_txt = ", ".join(
        f"{k[0]} max {1e6 * m['max_abs_error']:.2f} um / overshoot {1e6 * m['overshoot']:.2f} um"
        for k, (_, m) in avg.items()
    )
    table = "; ".join(
        f"{k[0]} {'+20 % M' if k[1] else 'nominal'}: max {1e6 * m['max_abs_error']:.1f} um, "
        f"rms {1e6 * m['rms_error']:.2f} um, overshoot {1e6 * m['overshoot']:.1f} um"
        for k, (_, m) in out.items()
    )
    return [
        _holds(
            "ptc.initial-vibration",
            "Figs. 2.11 vs 2.15",
            "In the initial state (0-24 ms) the response to the spline vibrates, the one to "
            "the new interpolation is smooth (velocity sign reversals of the plant).",
            rev[("successive", 0.0)] == 0 and min(rev[k] for k in rev if k[0] != "successive") > 0,
            "0 new, > 0 spline",
            ", ".join(f"{k[0]} {v}" for k, v in rev.items()),
            "the spline rings before the ramp starts (its reference dips below 0)",
        ),
        _holds(
            "ptc.overshoot",
            "Figs. 2.13 vs 2.17",
            "In steady state the response overshoots with both, more with the spline "
            "(nominal mass; overshoot beyond the 0.05 m goal) [m].",
            bool(ok_ov and ovs[("successive", 0.0)] > 0),
            "0 < new < spline",
            ", ".join(f"{k[0]} {v:.3e}" for k, v in ovs.items() if k[1] == 0.0),
            "with a 20 % mass error the loop dominates: "
            + ", ".join(f"{k[0]} {v:.3e}" for k, v in ovs.items() if k[1] != 0.0),
        ),
        note(
            "ptc.tracking",
            "Sec. 2.4.2, Figs. 2.10-2.17",
            f"PTC tracking of the ramp-with-rest command (0 -> 0.05 m over 16-80 ms), M = "
            f"{pc.M:g} kg, K1 = {pc.K1:.4g} 1/s^2, K2 = {pc.K2:.4g} 1/s, Ts = 125 us; "
            "errors against each method's own reference.",
            value=table,
            detail="FF from a_ref(k) sampled (the thesis's form). Most of the error is the "
            "half-sample lag of a sampled acceleration held over Ts; with the ZOH-matched FF "
            "(mean acceleration over the sample, nominal mass): " + avg_txt + ". The successive "
            "reference turns the corners of a ramp with rest within one command period (large "
            "jerk), hence its larger peak error; the spline's reference itself rings and "
            "overshoots, and the response inherits that",
        ),
    ]
