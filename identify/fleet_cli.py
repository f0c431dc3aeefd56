"""Command-line glue of fleet identification (used by ``servoforge identify``).

``servoforge identify`` hands over to :func:`run_fleet_cli` when it is given several
manifests, a fleet file, ``--jobs`` or ``--scheduler``; a single manifest keeps the
single-entry behaviour.
"""

from __future__ import annotations

import argparse
import os
import time
import tomllib
from pathlib import Path

from ..models.errors import InputError
from ..models.reporter import Reporter
from .atomic import atomic_dir
from .fleet import fleet_from_manifests, load_fleet, run_fleet, summary_text, write_fleet

__all__ = [
    "add_fleet_arguments",
    "wants_fleet",
    "run_fleet_cli",
    "is_fleet_file",
    "connect_scheduler",
]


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
    parser.add_argument(
        "--scheduler-timeout",
        metavar="S",
        type=_positive_seconds,
        default=10.0,
        help="fleet: seconds to wait for the --scheduler to answer before giving up (default 10)",
    )


def _positive_seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return v


def connect_scheduler(address: str, timeout: float):
    """Return a Dask ``Client`` on the scheduler at ``address``, or a located refusal.

    The address is checked before connecting (``bogus`` has no port: a ``ValueError`` deep in
    distributed otherwise), and a scheduler that does not answer within ``timeout`` seconds
    is reported as such, not as a file problem.

    Raises
    ------
    InputError
        dask.distributed is missing, the address is malformed, or nothing answers there.
    """
    try:
        from distributed import Client
        from distributed.comm.addressing import parse_address, parse_host_port
    except ImportError:
        raise InputError(
            "--scheduler needs dask.distributed, which is not installed",
            field="--scheduler",
            hint="pip install 'servoforge[dask]'",
        ) from None
    try:
        scheme, loc = parse_address(address)
        if scheme in ("tcp", "tls"):
            parse_host_port(loc)
    except (ValueError, TypeError) as err:
        raise InputError(
            f"{address!r} is not a scheduler address ({err})",
            field="--scheduler",
            hint="give tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786 (what 'dask scheduler' prints)",
        ) from None
    try:
        return Client(address, timeout=f"{timeout:g}s")
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(
            f"no Dask scheduler answered at {address} within {timeout:g} s: nothing listens "
            f"there or it cannot be reached ({type(err).__name__})",
            field="--scheduler",
            hint="start one ('dask scheduler') and give the address it prints, or allow more "
            "time with --scheduler-timeout S",
        ) from None


def _refuse_duplicates(paths: list[Path]) -> None:
    """Refuse the same manifest twice (it would fit one joint twice under two names)."""
    seen: dict[Path, Path] = {}
    for p in paths:
        try:
            r = p.resolve()
        except (OSError, RuntimeError):
            continue  # the manifest reader reports it, located
        twin = seen.get(r)
        if twin is None:
            for q_res, q in seen.items():
                try:
                    if os.path.samefile(q_res, r):
                        twin = q
                        break
                except OSError:
                    pass
        if twin is not None:
            raise InputError(
                f"the same manifest is given twice (as {twin} and {p}); it would fit one joint "
                "twice under two names",
                path=p,
                field="MANIFEST",
                hint="give each joint's manifest once (a fleet file with the same duplicate is "
                "refused too)",
            )
        seen[r] = p


def is_fleet_file(path: Path) -> bool:
    """Return True for a TOML file with ``[[entry]]`` tables (a fleet file), False otherwise."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # the single-manifest path reports it with its location
    # [fleet] alone (no entries yet) is a fleet file too: load_fleet says it lists no entry
    return ("entry" in data or "fleet" in data) and "log" not in data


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
        _refuse_duplicates(paths)
        fleet = fleet_from_manifests(paths)
    jobs = 1 if args.jobs is None else args.jobs
    if jobs < 1:
        raise InputError("--jobs must be at least 1", field="--jobs")
    if args.scheduler is not None and args.jobs is not None:
        raise InputError("give --jobs or --scheduler, not both", field="--scheduler")

    progress = Reporter(args.quiet)  # progress lines unless --quiet; warnings always

    client = None
    if args.scheduler is not None:
        client = connect_scheduler(args.scheduler, getattr(args, "scheduler_timeout", 10.0))
    t0 = time.perf_counter()
    try:
        fr = run_fleet(
            fleet,
            jobs=jobs,
            scheduler=client,
            plots=not args.no_plots,
            method=getattr(args, "method", "procedure"),
            progress=progress,
        )
    finally:
        if client is not None:
            client.close()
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
