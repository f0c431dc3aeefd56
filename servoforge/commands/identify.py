"""``servoforge identify``: friction experiment logs in, parameter estimates out.

``--method procedure`` runs the Sec. 4.3.4 steps; ``--method nls`` fits every log at once by
nonlinear least squares (started from the procedure's estimates); ``both`` (default) reports
the two side by side, with ``params.toml`` holding the NLS result. A solver failure exits 1
with the report marked failed and no ``params.toml``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from ..identify.atomic import atomic_dir
from ..identify.fleet_cli import add_fleet_arguments, run_fleet_cli, wants_fleet
from ..identify.logs import read_log
from ..identify.manifest import load_manifest
from ..identify.plots import write_plots
from ..identify.report import _clean, run_procedure, summary_lines
from ..models.paramset import atomic_write_text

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
    """Run the chosen method(s) and write the result set atomically."""
    if wants_fleet(args):
        return run_fleet_cli(args)
    args.manifest = args.manifest[0]

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"  ... {msg}", file=sys.stderr, flush=True)

    manifest = load_manifest(args.manifest)
    if args.model is not None:
        manifest = dataclasses.replace(
            manifest, fit=dataclasses.replace(manifest.fit, model=args.model)
        )
    if args.method != "procedure":
        from ..identify.nls import check_validation_rigs

        check_validation_rigs(manifest)
    # The output directory is checked (and a temporary one made) before any computation.
    with atomic_dir(args.out, marker="report.json") as tmp:
        lines, params, failed = _compute(args, manifest, tmp, progress)
    print("\n".join(lines))
    wrote = (
        "report.json, summary.txt" if params is None else "params.toml, report.json, summary.txt"
    )
    print(f"wrote {args.out}/{wrote}" + ("" if args.no_plots else ", plots/"))
    if failed:
        print("NLS solver failed: no params.toml written (see report.json)", file=sys.stderr)
        return 1
    return 0


def _compute(args, manifest, tmp: Path, progress):
    fit_entries = tuple(e for e in manifest.logs if e.role == "fit")
    val_entries = [e for e in manifest.logs if e.role == "validation"]
    fit_manifest = dataclasses.replace(manifest, logs=fit_entries)
    res = run_procedure(fit_manifest, progress=progress, strict=args.strict)
    lines = summary_lines(res)
    report = res.report()
    params = res.params
    nls = None
    failed = False
    if args.method in ("nls", "both"):
        from ..identify.nls_report import nls_summary_lines, run_nls

        val_logs = [read_log(e) for e in val_entries]
        nls = run_nls(manifest, res, val_logs, progress=progress)
        nls_lines = nls_summary_lines(nls, res)
        lines = nls_lines if args.method == "nls" else [*lines, "", *nls_lines]
        report = {"procedure": report, "nls": nls.report()}
        if args.method == "nls":
            report = {"nls": nls.report()}
        failed = nls.failed
        params = None if failed else nls.params(manifest)
        report["status"] = "failed" if failed else "ok"
    if params is not None:
        params.write(tmp / "params.toml")
    atomic_write_text(tmp / "report.json", json.dumps(_clean(report), indent=1) + "\n")
    atomic_write_text(tmp / "summary.txt", "\n".join(lines) + "\n")
    if not args.no_plots:
        progress("plots")
        if args.method != "nls":
            write_plots(res, tmp / "plots")
        if nls is not None and not failed:
            from ..identify.plots import write_nls_plots

            write_nls_plots(nls, res, tmp / "plots")
    return lines, params, failed
