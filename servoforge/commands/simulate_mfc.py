"""``servoforge simulate mfc``: the Sec. 3.5 cases of the MFC on the nonlinear plant.

With ``--robot FILE``: the n-axis MFC of a robot file's ``[design]`` running its ``[move]`` on
its n-axis plant (:func:`servoforge.design.mfc.nlink_sim.run_robot_file`).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from ..design import mfc
from ..design.mfc import simulation as mfc_sim
from ..models.errors import InputError
from ..models.jsonio import dumps
from ..models.paramset import ParameterSet
from ._common import add_param_args, load_params, plot_dir

GROUP = "simulate"
NAME = "mfc"

#: Variants run per case by ``--case``: the decoupling cases with the observers'
#: compensation on and off, the disturbance case too (to show what DC does).
_VARIANTS = {
    "nominal": ("dc-on", "dc-off"),
    "uncompensated": ("dc-on", "dc-off"),
    "disturbance": ("dc-on", "dc-off"),
    "spring-error": ("dc-on",),
    "inertia-error": ("dc-on",),
    "thesis-inertias": ("dc-on",),
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``simulate mfc``."""
    p = sub.add_parser(
        NAME,
        help="Sec. 3.5 cases of the MFC against the nonlinear plant (metrics, plots)",
        description="Run the Model Following Control against the nonlinear plant (gravity, "
        "Coriolis) on a 40 mm straight line of the end effector in 0.4 s, interpolated from "
        "2 ms to 125 us, with torque limits, encoder quantization ([drive_*]) and a one-tick "
        "computation delay, and print the metrics. Without --preset/--params each case uses "
        "its thesis preset (thesis-2link; thesis-2link-inertia, Table 3.5's gains, for "
        "inertia-error); with them, the given set for every case (it needs [arm], [joint_L], "
        "[joint_U], [gains], [drive_L], [drive_U]).",
    )
    add_param_args(p, "thesis-2link")
    p.add_argument(
        "--case",
        choices=(*mfc_sim.CASES, "all"),
        default=None,
        help="which case (default: all)",
    )
    p.add_argument(
        "--robot",
        type=Path,
        metavar="FILE",
        help="a robot file with [design] and [move] tables: run its tool line and/or joint "
        "move with the n-axis MFC on its n-axis plant, compensated and uncompensated, and "
        "print the per-axis metrics and coupling verdicts (no --case, --preset, --params)",
    )
    p.add_argument(
        "--move",
        choices=("line", "ptp", "both"),
        default="both",
        help="with --robot: which of the file's moves to run (default: both it gives)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="with --robot: write metrics.json, metrics.txt and one PNG per move to DIR "
        "(a result set: replaced whole, user files kept)",
    )
    p.add_argument("--plot", metavar="DIR", help="write one PNG per case to DIR")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--no-quantize", action="store_true", help="ideal encoders")
    p.add_argument("--delay", type=int, choices=(0, 1), default=1, help="computation delay [ticks]")
    p.set_defaults(func=run)


def _params(args: argparse.Namespace, cases: tuple[str, ...]) -> ParameterSet | None:
    """Return the user's set (checked for every section the cases read), or None: thesis presets."""
    if args.preset is None and args.params is None:
        return None
    ps = load_params(args)
    mfc.require_sections(
        ps, (*mfc.MFC_SECTIONS, *mfc.DRIVE_SECTIONS), purpose="servoforge simulate mfc"
    )
    if "thesis-inertias" in cases:
        for link in ("L", "U"):
            if ps.joint(link).J_a is None:
                raise InputError(
                    "the thesis-inertias case runs the controller with the joints' J_a, "
                    "which this set does not give",
                    path=ps.path or ps.name,
                    field=f"joint_{link}.J_a",
                    hint="add J_a, or run the other cases (--case nominal, ...)",
                )
    return ps


def _run_robot(args: argparse.Namespace) -> int:
    """``simulate mfc --robot FILE``: the file's [move] on its n-axis plant."""
    from ..design.mfc import nlink_sim
    from ..models.outdir import result_dir
    from ..models.robot import load_robot
    from ._common import output_dir

    for given, opt, why in (
        (args.case is not None, "--case", "the Sec. 3.5 cases are for the 2-link sets"),
        (args.preset is not None or args.params is not None, "--preset/--params",
         "a robot file carries its own arm and drive parameters"),
        (args.plot is not None, "--plot", "with --robot the figures go to --out DIR"),
    ):  # fmt: skip
        if given:
            raise InputError(f"{opt} cannot be combined with --robot", field=opt, hint=why)
    if args.out is not None:
        output_dir(Path(args.out), "--out")  # before the (long) simulations
    robot = load_robot(args.robot)
    mv = robot.move
    if robot.design is None or mv is None:
        missing = "[design]" if robot.design is None else "[move]"
        raise InputError(
            f"the robot file has no {missing} table: simulate mfc --robot runs its [move] with "
            "the controller of its [design]",
            path=robot.path,
            line=1,
            field=missing.strip("[]"),
            hint="see the README, 'Your own arm' (the shipped examples/robots/slu-3axis-dh.toml "
            "has both)",
        )
    wanted = ("line", "ptp") if args.move == "both" else (args.move,)
    given = {"line": mv.line_end is not None, "ptp": mv.goal is not None}
    absent = [m for m in wanted if not given[m]]
    if args.move != "both" and absent:
        key = "line_end" if absent[0] == "line" else "goal"
        raise InputError(
            f"--move {args.move}: the robot file's [move] has no {key}",
            path=robot.path,
            line=mv.lines.get("move"),
            field=f"move.{key}",
            hint=f"add {key} to [move], or run the move it gives",
        )
    opts = replace(nlink_sim.RobotSimOptions(), quantize=not args.no_quantize, delay=args.delay)
    t0 = time.perf_counter()
    results = nlink_sim.run_robot_file(robot, moves=wanted, opts=opts)
    elapsed = time.perf_counter() - t0
    report = {
        "robot": robot.name,
        "path": str(robot.path),
        "n": robot.n,
        "design": {
            "pose_rad": list(robot.design.pose),
            "f_gFF_FB_OB_Hz": {
                n: list(f) for n, f in zip(robot.joint_names, robot.design.frequencies, strict=True)
            },
        },
        "quantize": opts.quantize,
        "delay_ticks": opts.delay,
        "run_time_s": elapsed,
        "moves": {
            k: {
                "t_move_s": mv.t_move,
                "duration_s": mv.duration,
                "coupling": nlink_sim.coupling_verdicts(r, robot, quantized=opts.quantize),
                "metrics": r.metrics,
            }
            for k, r in results.items()
        },
    }
    texts = []
    names = {"line": "straight tool line", "ptp": "joint-space move"}
    for k, r in results.items():
        what = f"to {list(mv.line_end)} m" if k == "line" else f"to {list(mv.goal)} rad"
        texts.append(
            f"== {robot.name}: {names[k]} {what} in {mv.t_move:g} s ==\n"
            + nlink_sim.robot_coupling_table(r, robot, quantized=opts.quantize)
            + "\n\n"
            + nlink_sim.robot_metrics_table(r)
        )
    text = "\n\n".join(texts) + f"\n\n{len(results)} move(s), {elapsed:.1f} s"
    if args.json:
        print(dumps(report, indent=1))
    else:
        print(text)
    if args.out is not None:
        from ..design.mfc.nlink_plots import plot_robot_case

        with result_dir(args.out, kind="simulate mfc", option="--out") as tmp:
            (tmp / "metrics.json").write_text(dumps(report, indent=1) + "\n", encoding="utf-8")
            (tmp / "metrics.txt").write_text(text + "\n", encoding="utf-8")
            for k, r in results.items():
                plot_robot_case(r, tmp / f"{k}.png", f"{robot.name}: {names[k]}")
        if not args.json:
            print(
                f"wrote {args.out}/: metrics.json, metrics.txt, "
                + ", ".join(f"{k}.png" for k in results)
            )
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the cases, print the table, optionally plot."""
    if args.robot is not None:
        return _run_robot(args)
    for opt in ("out", "move"):
        if getattr(args, opt) != {"out": None, "move": "both"}[opt]:
            raise InputError(
                f"--{opt} is for --robot", field=f"--{opt}", hint="the 2-link cases use --plot"
            )
    cases = mfc_sim.CASES if args.case in (None, "all") else (args.case,)
    # every user error before the (long) simulations
    out = plot_dir(args.plot)  # created and checked writable before any work
    ps = _params(args, cases)
    opts = replace(mfc_sim.SimOptions(), quantize=not args.no_quantize, delay=args.delay)
    results = []
    for c in cases:
        for v in _VARIANTS[c]:
            results.append(mfc_sim.run_case(c, variant=v, opts=opts, ps=ps))
    if args.json:
        print(
            dumps(
                [
                    {
                        "case": r.name,
                        "variant": r.variant,
                        "doc": r.doc,
                        "params": ps.name if ps is not None else None,
                        "metrics": {
                            k: {kk: float(vv) for kk, vv in m.items()} for k, m in r.metrics.items()
                        },
                    }
                    for r in results
                ],
                indent=1,
            )
        )
    else:
        if ps is not None:
            print(f"parameter set: {ps.name}" + (f" ({ps.path})" if ps.path else ""))
        print(mfc_sim.metrics_table(results))
    if out is not None:
        from ..design.mfc import plots as mfc_plots

        for c in cases:
            group = [r for r in results if r.name == c]
            if c == "nominal":
                group += [r for r in results if r.name == "uncompensated" and r.variant == "dc-on"]
            title = f"MFC, Sec. 3.5: {c}" + (f" ({ps.name})" if ps is not None else "")
            path = mfc_plots.plot_case(group, out / f"mfc_{c}.png", title)
            print(f"wrote {path}")
    return 0
