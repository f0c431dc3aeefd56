"""``servoforge simulate mfc``: the Sec. 3.5 cases of the MFC on the nonlinear plant."""

from __future__ import annotations

import argparse
from dataclasses import replace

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
        default="all",
        help="which case (default: all)",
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


def run(args: argparse.Namespace) -> int:
    """Run the cases, print the table, optionally plot."""
    cases = mfc_sim.CASES if args.case == "all" else (args.case,)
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
