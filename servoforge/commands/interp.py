"""``servoforge interp``: 2 ms position points in, 125 us position/velocity/acceleration out."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..models.errors import InputError
from ._common import nonneg_float, output_file, plot_dir, positive_float

NAME = "interp"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``interp`` subcommand."""
    p = sub.add_parser(
        NAME,
        help="successive 3-point interpolation of position commands (thesis ch. 2)",
        description="Interpolate position points given every --period (Tsu) to commands at "
        "every --servo-period (Ts) with the thesis's successive 3-point method: the output "
        "passes through every point, is jerk-continuous for N >= 2, and lags each point by "
        "a constant 2 Tsu (sample m of the output is the command for m Ts after the first "
        "point; --align subtracts 2 Tsu). A demo reproduces Figs. 2.7-2.9 against cubic "
        "splines; --ptc runs the perfect-tracking comparison of Figs. 2.10-2.17.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "points",
        nargs="?",
        type=Path,
        help="CSV: header row, time [s] in the first column, one position column per axis, "
        "optional 'rest' column (0/1)",
    )
    src.add_argument(
        "--demo",
        choices=("ramp", "parabola", "random", "ramp-rest", "step-rest"),
        help="a thesis command (Figs. 2.7-2.9): metrics of the new method and of the splines",
    )
    p.add_argument("--out", type=Path, help="write the interpolated commands to this CSV")
    p.add_argument(
        "--period",
        type=positive_float,
        default=None,
        help="command period Tsu [s] (default: the file's time step; 0.002 for demos)",
    )
    p.add_argument(
        "--servo-period", type=positive_float, default=125e-6, help="servo period Ts [s]"
    )
    p.add_argument("--N", type=int, default=2, help="basic function t^2N (t-Tsu)^2N (default 2)")
    p.add_argument(
        "--no-auto-rest",
        action="store_true",
        help="do not detect rest points (equal to their neighbour); only a 'rest' column counts",
    )
    p.add_argument("--rest-tol", type=nonneg_float, default=1e-9, help="rest detection tolerance")
    p.add_argument("--align", action="store_true", help="output time minus the 2 Tsu delay")
    p.add_argument(
        "--ptc",
        action="store_true",
        help="perfect tracking control with the new and the spline commands, exact plant mass "
        "and +20 %% (default command: the PTC study's ramp with rest; with POINTS or --demo: "
        "their first axis)",
    )
    p.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    p.set_defaults(func=run)


def _config(args: argparse.Namespace, Tsu: float | None = None):
    from ..design.interp import InterpConfig

    try:
        return InterpConfig(
            Tsu=Tsu if Tsu is not None else (args.period or 2e-3),
            Ts=args.servo_period,
            N=args.N,
            auto_rest=not args.no_auto_rest,
            rest_tol=args.rest_tol,
        )
    except ValueError as exc:
        msg = str(exc)
        if msg.startswith("N "):
            field, hint = "--N", "the thesis uses N = 2 (the default)"
        elif "rest_tol" in msg:
            field, hint = "--rest-tol", "a tolerance >= 0"
        else:
            field, hint = "--period/--servo-period", "e.g. --period 0.002 --servo-period 125e-6"
        raise InputError(msg, field=field, hint=hint) from None


def _fmt_metrics(label: str, m) -> str:
    return (
        f"  {label:<28}{m.point_error:>12.3e}{m.overshoot:>12.3e}{m.peak_jerk:>12.3e}"
        f"{m.excursion:>12.3e}{1e3 * m.delay:>10.3f}"
    )


_HEAD = (
    f"  {'method':<28}{'pt err [m]':>12}{'overshoot':>12}{'peak jerk':>12}{'excursion':>12}"
    f"{'delay ms':>10}"
)


def _run_demo(args, cfg, plots: Path | None) -> np.ndarray:
    from ..design.interp_study import compare_methods, demo_points

    X = demo_points(args.demo)
    print(
        f"demo {args.demo}: {len(X)} points every {1e3 * cfg.Tsu:g} ms, servo {1e6 * cfg.Ts:g} us"
    )
    before = compare_methods(X, cfg, rest_rule=False)
    after = compare_methods(X, cfg, rest_rule=True)
    print(_HEAD)
    print(_fmt_metrics("successive, no rest rule", before["successive"][1]))
    print(_fmt_metrics("successive, rest rule", after["successive"][1]))
    for key in ("spline-not-a-knot", "spline-clamped"):
        print(_fmt_metrics(key, after[key][1]))
    print("  (spline delay: it needs every point before its first sample)")
    if plots is not None:
        from ..design.interp_plots import plot_demo

        results = {
            "successive": after["successive"][0],
            "successive (no rest rule)": before["successive"][0],
            "spline-not-a-knot": after["spline-not-a-knot"][0],
            "spline-clamped": after["spline-clamped"][0],
        }
        p = plot_demo(args.demo, X, results, plots / f"demo_{args.demo}.png", cfg.Tsu)
        print(f"wrote {p}")
    if args.out is not None:
        from ..design.interp_io import write_trajectory

        write_trajectory(args.out, after["successive"][0], ["x"], align=args.align)
        print(f"wrote {args.out}")
    return X


def _run_ptc(cfg, X: np.ndarray | None, plots: Path | None) -> None:
    from ..design.interp_study import ptc_study
    from ..design.ptc import PTCConfig

    pc = PTCConfig(Ts=cfg.Ts)
    study = ptc_study(X, cfg, pc)
    print(
        f"perfect tracking control: plant 1/(M s^2), M = {pc.M:g} kg, K1 = {pc.K1:.5g} 1/s^2, "
        f"K2 = {pc.K2:.5g} 1/s, FF = M (a_ref + K2 v_ref), Ts = {1e6 * pc.Ts:g} us"
    )
    print(
        f"  {'command':<20}{'plant M':>9}{'max|e| [m]':>12}{'rms e [m]':>12}"
        f"{'ref over.':>12}{'overshoot':>12}"
    )
    for (method, me), (_, m) in study.items():
        print(
            f"  {method:<20}{1 + me:>8.0%} {m['max_abs_error']:>12.3e}{m['rms_error']:>12.3e}"
            f"{m['ref_overshoot']:>12.3e}{m['overshoot']:>12.3e}"
        )
    avg = ptc_study(X, cfg, replace(pc, ff_accel="average"), mass_errors=(0.0,))
    print("  with the ZOH-matched FF (mean acceleration over each sample), plant M 100%:")
    for (method, _), (_, m) in avg.items():
        print(
            f"  {method:<20}{'':>9} {m['max_abs_error']:>12.3e}{m['rms_error']:>12.3e}"
            f"{m['ref_overshoot']:>12.3e}{m['overshoot']:>12.3e}"
        )
    if plots is not None:
        from ..design.interp_plots import plot_ptc

        for p in plot_ptc(study, plots):
            print(f"wrote {p}")


def run(args: argparse.Namespace) -> int:
    """Interpolate a file, run a demo, and/or the PTC comparison."""
    if args.points is None and args.demo is None and not args.ptc:
        raise InputError(
            "give a POINTS.csv file, --demo NAME or --ptc", hint="servoforge interp -h"
        )
    output_file(args.out, "--out", inputs=[args.points])
    pf = None
    if args.points is not None:
        from ..design.interp_io import read_points

        pf = read_points(args.points, args.period, args.servo_period)
    cfg = _config(args, pf.Tsu if pf is not None else None)
    plots = plot_dir(args.plot)
    X_ptc = None
    if args.demo is not None:
        X_ptc = _run_demo(args, cfg, plots)
    elif pf is not None:
        from ..design.interp import interpolate
        from ..design.interp_io import write_trajectory

        res = interpolate(pf.X, cfg, rest=pf.rest, t0=float(pf.t[0]), jerk=plots is not None)
        K, na = pf.X.shape
        err = float(np.max(np.abs(res.x[res.point_index[1:]] - pf.X[1:])))
        print(
            f"{args.points}: {K} points x {na} axes ({', '.join(pf.names)}), Tsu "
            f"{1e3 * cfg.Tsu:g} ms -> {res.t.size} samples at {1e6 * cfg.Ts:g} us; delay "
            f"{1e3 * cfg.delay:g} ms; max error at the points {err:.2e}"
        )
        if args.out is not None:
            write_trajectory(args.out, res, pf.names, align=args.align)
            print(f"wrote {args.out}")
        if plots is not None:
            from ..design.interp_plots import plot_trajectory

            p = plot_trajectory(res, pf.t, pf.X, pf.names, plots / f"{args.points.stem}.png")
            print(f"wrote {p}")
        X_ptc = pf.X[:, 0]
    if args.ptc:
        _run_ptc(cfg, X_ptc, plots)
    return 0
