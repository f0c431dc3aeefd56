"""Command-line glue of fleet identification (used by ``servoforge identify``).

``servoforge identify`` hands over to :func:`run_fleet_cli` when it is given several
manifests, a fleet file, ``--jobs`` or ``--scheduler``; a single manifest keeps the
single-entry behaviour.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

from ..models.errors import InputError
from .atomic import atomic_dir
from .fleet import fleet_from_manifests, load_fleet, run_fleet, summary_text, write_fleet

__all__ = ["add_fleet_arguments", "wants_fleet", "run_fleet_cli", "is_fleet_file"]


def add_fleet_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--jobs`` and ``--scheduler``."""
    parser.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="fleet: fit the entries in N worker processes (BLAS threads pinned to 1 each)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="fleet: send the entries to a Dask distributed scheduler (tcp://host:port; "
        "needs pip install 'servoforge[dask]'; workers must see the manifests' paths)",
    )


def is_fleet_file(path: Path) -> bool:
    """True for a TOML file with ``[[entry]]`` tables (a fleet file), False otherwise."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # the single-manifest path reports it with its location
    return "entry" in data and "log" not in data


def wants_fleet(args: argparse.Namespace) -> bool:
    """Whether the ``identify`` arguments ask for a fleet run."""
    paths = list(args.manifest)
    return (
        len(paths) > 1
        or args.jobs is not None
        or args.scheduler is not None
        or is_fleet_file(paths[0])
    )


def run_fleet_cli(args: argparse.Namespace) -> int:
    """Run a fleet: exit 0 if every entry fitted, 1 if some failed (their rows say why)."""
    paths = [Path(p) for p in args.manifest]
    if len(paths) == 1 and is_fleet_file(paths[0]):
        fleet = load_fleet(paths[0])
    elif any(is_fleet_file(p) for p in paths):
        raise InputError(
            "a fleet file cannot be mixed with other manifests",
            path=next(p for p in paths if is_fleet_file(p)),
            hint="list every joint in the fleet file, or give plain manifests only",
        )
    else:
        fleet = fleet_from_manifests(paths)
    jobs = 1 if args.jobs is None else args.jobs
    if jobs < 1:
        raise InputError("--jobs must be at least 1", field="--jobs")
    if args.scheduler is not None and args.jobs is not None:
        raise InputError("give --jobs or --scheduler, not both", field="--scheduler")

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"  ... {msg}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    fr = run_fleet(
        fleet,
        jobs=jobs,
        scheduler=args.scheduler,
        plots=not args.no_plots,
        method=getattr(args, "method", "procedure"),
        progress=progress,
    )
    dt = time.perf_counter() - t0
    with atomic_dir(args.out, marker="fleet.csv") as tmp:
        names = write_fleet(fr, tmp, plots=not args.no_plots)
    print("\n".join(summary_text(fr)))
    print(
        f"fitted {len(fr.rows)} entries in {dt:.1f} s; wrote {args.out}/: one result set per "
        "entry, "
        + ", ".join(n for n in names if "/" not in n)
        + (", fleet_plots/" if not args.no_plots else "")
    )
    return 0 if all(r["status"] == "ok" for r in fr.rows) else 1
