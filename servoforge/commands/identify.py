"""``servoforge identify``: friction experiment logs in, parameter estimates out.

``--method procedure`` runs the Sec. 4.3.4 steps; ``--method nls`` fits every log at once by
nonlinear least squares (started from the procedure's estimates); ``both`` (default) reports
the two side by side, with ``params.toml`` holding the NLS result where the data determine
the NLS fit, else the procedure's with a warning saying why. A solver failure exits 1 with
the report marked failed and no ``params.toml``. All of it is
:func:`servoforge.identify.pipeline.run`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..identify import pipeline
from ..identify.atomic import atomic_dir
from ..identify.fleet_cli import add_fleet_arguments, run_fleet_cli, wants_fleet
from ..identify.manifest import load_manifest
from ._common import Reporter

NAME = "identify"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``identify`` subcommand."""
    p = sub.add_parser(
        NAME,
        help="identify friction parameters from experiment logs (thesis Sec. 4.3)",
        description="Read the logs a manifest lists (validating every one: a bad log stops "
        "with its file, line and column, exit 2, nothing written), identify the friction "
        "(the thesis's step-by-step procedure, a joint nonlinear least-squares fit, or both), "
        "and write params.toml (preset format, loadable with --params), report.json, "
        "summary.txt and plots into --out.",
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
        choices=["both", "nls", "procedure"],
        default="both",
        help="'procedure': the step-by-step identification of Sec. 4.3.4; 'nls': one "
        "least-squares fit over every log (started from the procedure); 'both' (default): "
        "both reported, params.toml from NLS",
    )
    p.add_argument(
        "--model",
        choices=["lugre", "classical"],
        default=None,
        help="friction model of the NLS fit: 'lugre' (Eqs. 4.4-4.6) or 'classical' (Eq. 4.3, "
        "sgn(v) smoothed by tanh(v / v_eps), written as a [classical] section); default: the "
        "manifest's [fit] model, lugre if none",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output directory; a rerun replaces only the files servoforge wrote there",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument(
        "--strict",
        action="store_true",
        help="refuse a log the procedure cannot use (motion below the encoder resolution) "
        "instead of skipping it with a warning",
    )
    add_fleet_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the chosen method(s) and write the results.

    Run the chosen method(s) (:func:`servoforge.identify.pipeline.run`) and write the
    result set atomically.
    """
    if wants_fleet(args):
        return run_fleet_cli(args)
    args.manifest = args.manifest[0]

    progress = Reporter(args.quiet)  # progress lines unless --quiet; warnings always

    manifest = load_manifest(args.manifest)
    # The output directory is checked (and a temporary one made) before any computation.
    with atomic_dir(args.out, marker="report.json") as tmp:
        result = pipeline.run(
            manifest, args.method, args.model, progress=progress, strict=args.strict
        )
        result.write_into(tmp, plots=not args.no_plots, progress=progress)
    for w in result.warnings:  # also in summary.txt and report.json; on stderr despite --quiet
        progress.warning(w)
    print("\n".join(result.summary_lines()))
    print(f"wrote {args.out}/{result.written(not args.no_plots)}")
    if result.failed:
        print("NLS solver failed: no params.toml written (see report.json)", file=sys.stderr)
        return 1
    return 0
