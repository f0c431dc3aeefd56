"""``servoforge tune``: the MFC design frequencies chosen by an NLP (IPOPT via CasADi)."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from ..models.jsonio import dumps
from ..models.outdir import result_dir
from ._common import Reporter, add_param_args, load_params, nonneg_float, output_dir, positive_float

NAME = "tune"


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``tune``."""
    p = sub.add_parser(
        NAME,
        help="MFC design frequencies by optimization: least encoder-quantization torque noise "
        "under robust-stability, disturbance, tracking and torque bounds",
        description="Minimize the torque-reference noise from encoder quantization (discrete "
        "Lyapunov equation of the sampled loop: plant linearized at the pose, one-tick delay, "
        "Ts = 125 us) over f_gFF, f_gFB, f_gOB of both links with IPOPT, subject to a "
        "decay-rate margin certified by a Lyapunov equation at plant vertices (K_c, J_a errors; "
        "confirmed by eigenvalues on a fine grid and the 16 per-link vertices, violators added "
        "and re-solved), the Sec. 3.5 disturbance case's peak and settling (a factor of the "
        "default's), the tip deviation from the Sec. 3.5 line and the FF torque peak. Writes "
        "tuned.toml, tune.json, tune.md and plots to --out.",
    )
    add_param_args(p, "thesis-2link")
    p.add_argument("--out", required=True, help="result folder (tuned.toml, tune.md, ...)")
    p.add_argument(
        "--margin",
        type=positive_float,
        default=1.0,
        help="decay-rate margin sigma_min [1/s] on every certified plant point (default 1.0)",
    )
    p.add_argument(
        "--error",
        type=positive_float,
        default=0.3,
        help="plant errors certified: K_c and J_a within +-this fraction (default 0.3)",
    )
    p.add_argument(
        "--dist-factor",
        type=positive_float,
        default=3.5,
        help="disturbance case: peak and 1 %% settling at most this factor times the "
        "default's, per link (default 3.5)",
    )
    p.add_argument(
        "--max-tip-mm",
        type=positive_float,
        default=0.1,
        help="tip deviation from the Sec. 3.5 line [mm] (default 0.1)",
    )
    p.add_argument(
        "--max-final-err",
        type=positive_float,
        default=None,
        help="load-angle tracking error [rad] of the full linear loop over the last 10 ms of "
        "the codegen SIL's 0.6 s run (default: half the gate's [verify] track_err_max, "
        "5e-5 rad)",
    )
    p.add_argument(
        "--max-coupling-urad",
        type=positive_float,
        default=None,
        help="coupling deviation [urad] of the full linear loop (one link's reference only); "
        "default: not constrained",
    )
    p.add_argument(
        "--max-coupling-inertia-urad",
        type=_link_bound,
        default=None,
        metavar="L[/U]",
        help="coupling deviation [urad] per link of the full linear loop with the plant's load "
        "inertias +5 %% (the Sec. 3.5 inertia-error case, its 1.0 s run), e.g. 144/16; "
        "default: not constrained",
    )
    p.add_argument(
        "--inertia-front",
        type=_bound_list,
        default=(),
        metavar="B1,B2,...",
        help="inertia-error coupling bounds [urad] (each L/U or one number for both) of NLP "
        "re-solves warm started from the optimum: the least noise per bound and the binding "
        "constraint, in tune.md/json and pareto.png (e.g. 2000,1000,500,144/16; default: none)",
    )
    p.add_argument(
        "--torque-frac",
        type=positive_float,
        default=0.8,
        help="FF torque peak at most this fraction of [drive_*] T_max (default 0.8)",
    )
    p.add_argument(
        "--noise-margin",
        type=nonneg_float,
        default=0.25,
        help="[drive_*] T_noise_max = (1 + this) x the achieved rest noise (default 0.25)",
    )
    p.add_argument(
        "--pareto-margins",
        type=_margin_list,
        default=(0.25, 0.5, 1.4),
        help="decay-rate margins [1/s] of the Pareto front's NLP re-solves, comma separated "
        "(default 0.25,0.5,1.4; the tuned set is the front's point at --margin)",
    )
    p.add_argument(
        "--no-compare",
        action="store_true",
        help="skip the nonlinear comparison of Table 3.5, default and tuned sets",
    )
    p.add_argument(
        "--pd-rate",
        choices=("ff-copy", "ff-model"),
        default="ff-copy",
        help="the PD's rate reference in the tuned set: the FF-copy observer's estimate "
        "(default; [gains] pd_rate_copy = 1: it lags like the plant's estimate, which a slow, "
        "quiet observer needs to settle) or the FF model's rate (Eq. 3.76 as printed)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def _link_bound(text: str) -> tuple[float, float]:
    """``"144/16"`` -> ``(144.0, 16.0)``, ``"500"`` -> ``(500.0, 500.0)`` (argparse type)."""
    parts = text.strip().split("/")
    try:
        vals = tuple(float(v) for v in parts)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"not a bound L[/U] in urad: {text!r}") from e
    if len(vals) not in (1, 2) or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"a bound is one or two positive numbers L/U: {text!r}")
    return (vals[0], vals[-1])


def _bound_list(text: str) -> tuple[tuple[float, float], ...]:
    """``"2000,144/16"`` -> ``((2000, 2000), (144, 16))`` (argparse type)."""
    vals = tuple(_link_bound(v) for v in text.split(",") if v.strip())
    if not vals:
        raise argparse.ArgumentTypeError(f"no bounds in {text!r}")
    return vals


def _margin_list(text: str) -> tuple[float, ...]:
    """``"0.25,0.5"`` -> ``(0.25, 0.5)``: positive numbers (argparse type)."""
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of numbers: {text!r}") from e
    if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"margins must be positive numbers: {text!r}")
    return vals


def _fmt(v, unit_scale=1.0, digits=4):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "never"
    return f"{v * unit_scale:.{digits}g}"


def _table(cmp: dict) -> list[str]:
    names = list(cmp)
    lines = ["| quantity | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]

    def row(label, fn):
        lines.append(f"| {label} | " + " | ".join(fn(cmp[n]) for n in names) + " |")

    row("f_gFF L/U [Hz]", lambda r: f"{r['f'][0]:.3g} / {r['f'][1]:.3g}")
    row("f_gFB L/U [Hz]", lambda r: f"{r['f'][2]:.3g} / {r['f'][3]:.3g}")
    row("f_gOB L/U [Hz]", lambda r: f"{r['f'][4]:.3g} / {r['f'][5]:.3g}")
    row(
        "T_rest_std L/U [N m] (nonlinear)",
        lambda r: f"{r['nominal']['L']['T_rest_std']:.3g} / {r['nominal']['U']['T_rest_std']:.3g}",
    )
    row(
        "T_rest_pp L/U [N m] (nonlinear)",
        lambda r: f"{r['nominal']['L']['T_rest_pp']:.3g} / {r['nominal']['U']['T_rest_pp']:.3g}",
    )
    row(
        "quantization T std during the move L/U [N m]",
        lambda r: f"{r['T_move_std'][0]:.3g} / {r['T_move_std'][1]:.3g}",
    )
    row(
        "noise std, Lyapunov L/U [N m]",
        lambda r: f"{r['noise_lyapunov'][0]:.3g} / {r['noise_lyapunov'][1]:.3g}",
    )
    for case in ("nominal", "disturbance", "spring-error", "inertia-error"):
        row(
            f"coupling dev. {case} L/U [urad]",
            lambda r, c=case: (
                f"{r[c]['L']['coupling_dev_rad'] * 1e6:.3g} / "
                f"{r[c]['U']['coupling_dev_rad'] * 1e6:.3g}"
            ),
        )
    row(
        "codegen gate run (0.6 s): final tracking error L/U [rad]",
        lambda r: f"{r['sil_final_err_rad'][0]:.3g} / {r['sil_final_err_rad'][1]:.3g}",
    )
    row(
        "codegen gate run: T_ref std over its last 0.2 s L/U [N m]",
        lambda r: f"{r['sil_window_T_std'][0]:.3g} / {r['sil_window_T_std'][1]:.3g}",
    )
    row("tip deviation, nominal [mm]", lambda r: f"{r['nominal']['tip']['line_dev_mm']:.3g}")
    row(
        "settling 1 %, nominal L/U [ms]",
        lambda r: (
            f"{_fmt(r['nominal']['L']['settle_1pct_s'], 1e3)} / "
            f"{_fmt(r['nominal']['U']['settle_1pct_s'], 1e3)}"
        ),
    )
    row(
        "disturbance peak L/U [mrad]",
        lambda r: (
            f"{r['disturbance']['dist_peak_rad'][0] * 1e3:.3g} / "
            f"{r['disturbance']['dist_peak_rad'][1] * 1e3:.3g}"
        ),
    )
    row(
        "disturbance settling 1 % L/U [ms]",
        lambda r: (
            f"{_fmt(r['disturbance']['L']['settle_1pct_s'], 1e3)} / "
            f"{_fmt(r['disturbance']['U']['settle_1pct_s'], 1e3)}"
        ),
    )
    row(
        "peak torque nominal L/U [N m]",
        lambda r: (
            f"{r['nominal']['L']['peak_torque_Nm']:.3g} / {r['nominal']['U']['peak_torque_Nm']:.3g}"
        ),
    )

    def bound(v):
        # stability_boundary returns its search limit (2.0) when stability is never lost
        return f"+{v * 100:.1f} %" if v < 2.0 else "beyond +200 % (search limit)"

    row("stable up to K_c error (both links)", lambda r: bound(r["K_c_boundary"]))
    row("stable up to J_a error (both links)", lambda r: bound(r["J_a_boundary"]))
    row(
        "max spectral radius, +-30 % grid / 16 vertices",
        lambda r: f"{r['max_spectral_radius_grid']:.6f} / {r['max_spectral_radius_vertices']:.6f}",
    )
    row(
        "worst decay rate, grid / vertices [1/s]",
        lambda r: f"{r['decay_grid']:.3g} / {r['decay_vertices']:.3g}",
    )
    return lines


def run(args: argparse.Namespace) -> int:
    """Tune, confirm, write the result folder."""
    from dataclasses import replace

    from ..design import mfc
    from ..design.mfc import analysis, plots
    from ..design.mfc import tuning as mt
    from ..models.paramset import load_preset

    output_dir(Path(args.out), "--out")
    ps_in = load_params(args)
    # the set that is tuned: the user's, with the PD rate reference of --pd-rate (the
    # comparison's "default" column stays the user's set as given)
    ps = ps_in.replace(
        gains=replace(ps_in.gains, pd_rate_copy=1.0 if args.pd_rate == "ff-copy" else None)
    )
    mfc.require_sections(ps, (*mfc.MFC_SECTIONS, *mfc.DRIVE_SECTIONS), purpose="servoforge tune")

    say = Reporter(args.quiet, prefix="")

    from ..codegen.verify import verify_params

    # the codegen gate's final-tracking bound of this parameter set, halved: room for the
    # nonlinear plant and the encoder quantization the linear loop leaves out
    max_final = (
        args.max_final_err
        if args.max_final_err is not None
        else 0.5 * verify_params(ps).track_err_max
    )
    opts = mt.TuneOptions(
        max_final_err=max_final,
        max_coupling=None if args.max_coupling_urad is None else args.max_coupling_urad * 1e-6,
        max_coupling_inertia=None
        if args.max_coupling_inertia_urad is None
        else tuple(v * 1e-6 for v in args.max_coupling_inertia_urad),
        margin=args.margin,
        lim=args.error,
        dist_factor=args.dist_factor,
        max_tip_mm=args.max_tip_mm,
        torque_frac=args.torque_frac,
        noise_margin=args.noise_margin,
    )
    t0 = time.perf_counter()
    res = mt.tune(ps, opts, log=say)
    t_tune = time.perf_counter() - t0
    say(f"tuned in {t_tune:.1f} s: f = {np.round(res.f, 3).tolist()} Hz")
    pb = res.problem
    prov = (
        f"--margin {opts.margin:g} --error {opts.lim:g} --dist-factor {opts.dist_factor:g} "
        f"--max-tip-mm {opts.max_tip_mm:g} --max-final-err {opts.max_final_err:g} "
        f"--torque-frac {opts.torque_frac:g} --pd-rate {args.pd_rate}"
        + ("" if opts.max_coupling is None else f" --max-coupling-urad {opts.max_coupling * 1e6:g}")
        + (
            ""
            if opts.max_coupling_inertia is None
            else " --max-coupling-inertia-urad "
            + "/".join(f"{v * 1e6:g}" for v in opts.max_coupling_inertia)
        )
    )
    tuned0 = mt.tuned_params(ps, res.f, res.noise, opts.noise_margin, prov)
    cmp = None
    T_rest = res.noise
    if not args.no_compare:
        t1 = time.perf_counter()
        sets = {"default (" + ps.name + ")": ps_in}
        if ps.name == "thesis-2link":
            sets = {"Table 3.5": load_preset("thesis-2link-inertia"), **sets}
        sets["tuned"] = tuned0
        cmp = mt.nonlinear_comparison(sets, log=say)
        tr = cmp["tuned"]["nominal"]
        # the nonlinear rest chatter is the reported figure (quantization limit cycles); the
        # gate measures the std of T_ref over the last 0.2 s of its 0.6 s run, where the FF
        # torque may still be settling: T_noise_max covers the larger
        T_rest = np.array([tr["L"]["T_rest_std"], tr["U"]["T_rest_std"]])
        T_rest = np.maximum(T_rest, res.noise)
        T_rest = np.maximum(T_rest, np.array(cmp["tuned"]["sil_window_T_std"]))
        say(f"nonlinear comparison in {time.perf_counter() - t1:.1f} s")
    tuned = mt.tuned_params(ps, res.f, T_rest, opts.noise_margin, prov)
    full = {"tuned": mt.full_loop_tracking(tuned0), "default": mt.full_loop_tracking(ps_in)}
    tm = mt.tracking_metrics(pb, res.f)
    say("Pareto samples")
    t2 = time.perf_counter()
    front = mt.pareto_front(pb, args.pareto_margins, log=say, res=res)
    say(f"Pareto front in {time.perf_counter() - t2:.1f} s")
    cfront = []
    if args.inertia_front:
        say("inertia-error coupling front")
        bounds = [tuple(v * 1e-6 for v in b) for b in args.inertia_front]
        t3 = time.perf_counter()
        cfront = mt.coupling_front(pb, res, bounds, log=say)
        say(f"inertia-error coupling front in {time.perf_counter() - t3:.1f} s")
    cj_tuned = mt.inertia_metrics(pb, res.f)
    cj_default = mt.inertia_metrics(pb, pb.default_f)
    samples = mt.pareto_samples(pb, res.f, n=4)
    ffrows = mt.ff_samples(pb, np.linspace(4.0, 20.0, 17))
    summary = {
        "params": ps.name,
        "options": {
            "margin_1_per_s": opts.margin,
            "error": opts.lim,
            "grid_n": opts.grid_n,
            "dist_factor": opts.dist_factor,
            "max_tip_mm": opts.max_tip_mm,
            "torque_frac": opts.torque_frac,
            "noise_margin": opts.noise_margin,
            "weights": list(opts.weights),
            "f_lo_Hz": list(opts.f_lo),
            "f_hi_Hz": list(opts.f_hi),
        },
        "frequencies_Hz": dict(zip(mt.FREQ_NAMES, res.f.tolist(), strict=True)),
        "default_frequencies_Hz": dict(zip(mt.FREQ_NAMES, pb.default_f.tolist(), strict=True)),
        "linear": {
            "noise_std_Nm": res.noise.tolist(),
            "default_noise_std_Nm": res.default_noise.tolist(),
            "decay_grid_1_per_s": res.decay_grid,
            "decay_vertices_1_per_s": res.decay_vertices,
            "decay_nominal_1_per_s": res.decay_nominal,
            "dist_peak_rad": res.dist_peak.tolist(),
            "default_dist_peak_rad": pb.default_peak.tolist(),
            "dist_settle_s": res.dist_settle.tolist(),
            "default_dist_settle_s": pb.default_settle.tolist(),
            "tip_mm": res.tip_mm,
            "ff_torque_peak_Nm": res.torque_peak.tolist(),
        },
        "full_loop_linear": full,
        "tracking_linear": {
            "final_err_rad": tm["final_err_rad"].tolist(),
            "max_final_err_rad": opts.max_final_err,
            "tip_full_mm": tm["tip_full_mm"],
            "coupling_rad": tm["coupling_rad"].tolist(),
            "pd_rate_from_ff_copy": bool(pb.tloop.rate_from_copy),
            "coupling_inertia_rad": cj_tuned.tolist(),
            "default_coupling_inertia_rad": cj_default.tolist(),
            "max_coupling_inertia_rad": None
            if opts.max_coupling_inertia is None
            else list(opts.max_coupling_inertia),
            "inertia_error": opts.inertia_error,
        },
        "T_noise_max_Nm": [tuned.get(f"drive_{k}").T_noise_max for k in "LU"],
        "solves": res.solves,
        "tune_seconds": t_tune,
        "comparison": cmp,
        "pareto_front": front,
        "inertia_coupling_front": cfront,
        "pareto_samples": samples,
        "ff_sweep": ffrows,
    }
    md = [
        f"# servoforge tune: {ps.name}",
        "",
        f"Tuned in {t_tune:.1f} s (IPOPT via CasADi, {len(res.solves)} solves).",
        "",
        "| frequency | default [Hz] | tuned [Hz] |",
        "|---|---|---|",
    ]
    for k, a, b in zip(mt.FREQ_NAMES, pb.default_f, res.f, strict=True):
        md.append(f"| {k} | {a:.4g} | {b:.4g} |")
    ratio_p = res.dist_peak / pb.default_peak
    ratio_s = res.dist_settle / pb.default_settle
    md += [
        "",
        "## Linear loop (the NLP's model)",
        "",
        f"- noise std L/U: {res.noise[0]:.3g} / {res.noise[1]:.3g} N m "
        f"(default {res.default_noise[0]:.3g} / {res.default_noise[1]:.3g})",
        f"- worst decay rate: {res.decay_grid:.3f} 1/s on the {opts.grid_n}x{opts.grid_n} grid, "
        f"{res.decay_vertices:.3f} 1/s at the 16 per-link vertices (margin {opts.margin:g})",
        f"- disturbance peak / default's L/U: {ratio_p[0]:.3f} / {ratio_p[1]:.3f}; "
        f"settling / default's: {ratio_s[0]:.3f} / {ratio_s[1]:.3f} (bound {opts.dist_factor:g})",
        f"- tip deviation {res.tip_mm:.4f} mm (bound {opts.max_tip_mm:g}); FF torque peak "
        f"{res.torque_peak[0]:.3f} / {res.torque_peak[1]:.3f} N m",
    ]
    ft, fd = full["tuned"], full["default"]
    md += [
        f"- full linearized loop (FF block included; a confirmation, not in the NLP): nominal "
        f"coupling deviation L/U {ft['coupling_dev_L_rad'] * 1e6:.3g} / "
        f"{ft['coupling_dev_U_rad'] * 1e6:.3g} urad (default "
        f"{fd['coupling_dev_L_rad'] * 1e6:.3g} / {fd['coupling_dev_U_rad'] * 1e6:.3g})",
    ]
    md += [
        f"- full linear loop on the codegen SIL's 0.6 s move (an NLP constraint): load-angle "
        f"error over its last 10 ms L/U {tm['final_err_rad'][0]:.3g} / "
        f"{tm['final_err_rad'][1]:.3g} rad (bound {opts.max_final_err:g}), tip deviation "
        f"{tm['tip_full_mm']:.3g} mm, coupling deviation L/U {tm['coupling_rad'][0] * 1e6:.3g} / "
        f"{tm['coupling_rad'][1] * 1e6:.3g} urad",
    ]
    md += [
        f"- full linear loop, plant load inertias +{opts.inertia_error * 100:g} % (the "
        f"inertia-error case, {opts.inertia_duration:g} s run): coupling deviation L/U "
        f"{cj_tuned[0] * 1e6:.4g} / {cj_tuned[1] * 1e6:.4g} urad (default "
        f"{cj_default[0] * 1e6:.4g} / {cj_default[1] * 1e6:.4g}; "
        + (
            "not constrained)"
            if opts.max_coupling_inertia is None
            else "bound " + " / ".join(f"{v * 1e6:.4g}" for v in opts.max_coupling_inertia) + ")"
        ),
    ]
    if cmp is not None:
        md += ["", "## Nonlinear plant with quantization (simulate mfc cases)", ""]
        md += _table(cmp)
    active = []
    if min(res.decay_grid, res.decay_vertices) <= opts.margin * 1.02:
        active.append(f"the decay-rate margin ({opts.margin:g} 1/s over +-{opts.lim * 100:.0f} %)")
    for i, link in enumerate("LU"):
        if ratio_p[i] >= 0.99 * opts.dist_factor:
            active.append(f"link {link}'s disturbance peak ({ratio_p[i]:.2f} x the default's)")
        if ratio_s[i] >= 0.99 * opts.dist_factor:
            active.append(f"link {link}'s disturbance settling ({ratio_s[i]:.2f} x)")
    if res.tip_mm >= 0.99 * opts.max_tip_mm:
        active.append(f"the tip deviation of the FF loops ({res.tip_mm:.3f} mm)")
    if tm["tip_full_mm"] >= 0.99 * opts.max_tip_mm:
        active.append(f"the tip deviation of the full loop ({tm['tip_full_mm']:.3f} mm)")
    if np.max(tm["final_err_rad"]) >= 0.99 * opts.max_final_err:
        active.append(f"the final tracking error ({np.max(tm['final_err_rad']):.3g} rad)")
    if opts.max_coupling_inertia is not None and np.any(
        cj_tuned >= 0.99 * np.asarray(opts.max_coupling_inertia)
    ):
        active.append(
            f"the inertia-error coupling ({cj_tuned[0] * 1e6:.4g} / {cj_tuned[1] * 1e6:.4g} urad)"
        )
    md += ["", "## Pareto front (least noise per decay-rate margin, NLP re-solves)", ""]
    md += ["| margin [1/s] | noise L+U [N m] | worst decay [1/s] | dist. peak ratio | "
           "final error [rad] | tip [mm] | f [Hz] |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in sorted([*front, {"margin": opts.margin, "confirmed": True, "f": res.f.tolist(),
                     "noise": float(np.dot(opts.weights, res.noise)),
                     "worst_decay": min(res.decay_grid, res.decay_vertices),
                     "dist_ratio": float(np.max(ratio_p)),
                     "final_err_rad": float(np.max(tm["final_err_rad"])),
                     "tip_full_mm": tm["tip_full_mm"]}], key=lambda r: r["margin"]):  # fmt: skip
        if not r.get("confirmed"):
            why = r.get("reason", r.get("status"))
            md.append(f"| {r['margin']:g} | - | - | - | - | - | {why} |")
            continue
        md.append(
            f"| {r['margin']:g} | {r['noise']:.3g} | {r['worst_decay']:.3g} | "
            f"{r['dist_ratio']:.3g} | {r['final_err_rad']:.3g} | {r['tip_full_mm']:.3g} | "
            f"{np.round(r['f'], 3).tolist()} |"
        )
    if cfront:
        md += [
            "",
            f"## Inertia-error coupling front (least noise per bound, plant J_a "
            f"+{opts.inertia_error * 100:g} %, NLP re-solves)",
            "",
            "Each bound re-solved with every other bound as above, warm started from the last "
            "confirmed point; confirmed by eigenvalues on the fine grid and the linear "
            "responses whatever IPOPT's status. Binding: within 2 % of the bound or beyond "
            "(largest IPOPT multiplier first); where a bound is not met, the constraints "
            "that stopped IPOPT's last iterate.",
            "",
            "| bound L/U [urad] | noise L+U [N m] | x tuned | coupling L/U [urad] | "
            "worst decay [1/s] | dist. ratio | IPOPT | met | binding |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        n_t = float(np.dot(opts.weights, res.noise))
        for r in cfront:
            b, c = r["bound_rad"], r["coupling_inertia_rad"]
            md.append(
                f"| {b[0] * 1e6:.4g} / {b[1] * 1e6:.4g} | {r['noise']:.3g} | "
                f"{r['noise'] / n_t:.2f} | {c[0] * 1e6:.4g} / {c[1] * 1e6:.4g} | "
                f"{r['worst_decay']:.3g} | {r['dist_ratio']:.3g} | {r['status']} | "
                + ("yes" if r["confirmed"] else "NO: " + ", ".join(r["violated"]))
                + " | "
                + (", ".join(mt.GROUP_DOC[k] for k in r["binding"]) or "none")
                + " |"
            )
    md += [
        "",
        "## Closing note",
        "",
        "Active bounds at the optimum: " + ("; ".join(active) if active else "none") + ".",
    ]
    if cmp is not None:
        t, dflt = cmp["tuned"], cmp[next(k for k in cmp if k.startswith("default"))]
        checks = [
            (
                "T_rest_std <= 1/5 of the default's (both links)",
                all(
                    t["nominal"][k]["T_rest_std"] <= dflt["nominal"][k]["T_rest_std"] / 5
                    for k in "LU"
                ),
            ),
            (
                "max spectral radius < 1 over +-30 % and the 16 vertices",
                max(t["max_spectral_radius_grid"], t["max_spectral_radius_vertices"]) < 1,
            ),
            ("tip deviation <= 0.1 mm (nonlinear)", t["nominal"]["tip"]["line_dev_mm"] <= 0.1),
            (
                f"final tracking error of the codegen gate's 0.6 s run <= "
                f"{verify_params(ps).track_err_max:g} rad (nonlinear)",
                max(t["sil_final_err_rad"]) <= verify_params(ps).track_err_max,
            ),
            (
                "nominal coupling deviation no worse than the default's",
                all(
                    t["nominal"][k]["coupling_dev_rad"] <= dflt["nominal"][k]["coupling_dev_rad"]
                    for k in "LU"
                ),
            ),
        ]
        md += [""] + [f"- {'met' if ok else 'NOT met'}: {txt}" for txt, ok in checks]
    md += [
        "",
        f"T_noise_max written: {summary['T_noise_max_Nm'][0]:.3g} / "
        f"{summary['T_noise_max_Nm'][1]:.3g} N m ((1 + {opts.noise_margin:g}) x the rest noise).",
    ]
    with result_dir(args.out, kind=NAME, option="--out") as tmp:
        (tmp / "tuned.toml").write_text(tuned.to_toml(), encoding="utf-8")
        (tmp / "tune.json").write_text(dumps(summary, indent=1) + "\n", encoding="utf-8")
        (tmp / "tune.md").write_text("\n".join(md) + "\n", encoding="utf-8")
        mt.plot_pareto(
            samples,
            ffrows,
            res,
            tmp / "pareto.png",
            f"{ps.name}: tuning trade-offs",
            front,
            cfront,
            (cj_tuned, cj_default),
        )
        d_t = mfc.design_mfc(tuned)
        ctrl = mfc.discrete_controller(d_t, 125e-6, delay=1)
        grid = analysis.robustness_grid(tuned, ctrl)
        plots.plot_robustness(grid, tmp / "robustness.png", f"tuned ({ps.name})")
        f = np.logspace(-1, 2.5, 200)
        curves = {
            "default": analysis.bode_data(
                ps, mfc.discrete_controller(mfc.design_mfc(ps), 125e-6), f
            ),
            "tuned": analysis.bode_data(tuned, mfc.discrete_controller(d_t, 125e-6), f),
        }
        plots.plot_bode(f, curves, tmp / "bode.png", f"{ps.name}: default vs tuned")
    print("\n".join(md))
    print(
        f"wrote {args.out}/ (tuned.toml, tune.json, tune.md, pareto.png, robustness.png, bode.png)"
    )
    return 0
