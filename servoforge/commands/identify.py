"""``servoforge identify``: friction experiment logs in, Sec. 4.3.4 estimates out."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..identify.atomic import atomic_dir
from ..identify.fleet_cli import add_fleet_arguments, run_fleet_cli, wants_fleet
from ..identify.manifest import load_manifest
from ..identify.plots import write_plots
from ..identify.report import run_procedure, summary_lines
from ..models.paramset import atomic_write_text

NAME = "identify"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``identify`` subcommand."""
    p = sub.add_parser(
        NAME,
        help="identify friction parameters from experiment logs (thesis Sec. 4.3.4)",
        description="Read the logs a manifest lists (validating every one: a bad log stops "
        "with its file, line and column, exit 2, nothing written), run the thesis's "
        "identification procedure step by step, and write params.toml (preset format, "
        "loadable with --params), report.json and plots into --out.",
    )
    p.add_argument(
        "manifest",
        type=Path,
        nargs="+",
        help="manifest TOML listing the logs (several, or a "
        "fleet file: fleet identification, see README 'Fleet identification')",
    )
    p.add_argument(
        "--method",
        choices=["procedure"],
        default="procedure",
        help="'procedure': the step-by-step identification of Sec. 4.3.4",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory (replaced whole)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    add_fleet_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the procedure and write the result set atomically."""
    if wants_fleet(args):
        return run_fleet_cli(args)
    args.manifest = args.manifest[0]

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"  ... {msg}", file=sys.stderr, flush=True)

    manifest = load_manifest(args.manifest)
    res = run_procedure(manifest, progress=progress)
    lines = summary_lines(res)
    with atomic_dir(args.out, marker="report.json") as tmp:
        if res.params is not None:
            res.params.write(tmp / "params.toml")
        atomic_write_text(tmp / "report.json", json.dumps(res.report(), indent=1) + "\n")
        atomic_write_text(tmp / "summary.txt", "\n".join(lines) + "\n")
        if not args.no_plots:
            progress("plots")
            write_plots(res, tmp / "plots")
    print("\n".join(lines))
    print(
        f"wrote {args.out}/params.toml, report.json, summary.txt"
        + ("" if args.no_plots else ", plots/")
    )
    return 0
