"""``servoforge check``: every testable thesis statement, with its verdict."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import textwrap
import time

from ..checks import Row, run_checks
from ..models.jsonio import dumps
from ._common import Reporter

NAME = "check"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``check`` subcommand."""
    p = sub.add_parser(
        NAME,
        help="check the thesis's statements against the derivations",
        description="Run every registered check row: PASS, FAIL, ERRATUM (the thesis prints "
        "something its own results contradict; both values shown) or NOTE. "
        "Exit code 1 if any row fails.",
    )
    p.add_argument("--json", action="store_true", help="print a JSON list of row objects")
    p.add_argument(
        "--only",
        metavar="PATTERN",
        help="run only rows whose id contains PATTERN (or matches it as a glob: 'lugre.*')",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def format_table(rows: list[Row]) -> str:
    """Human-readable table: one header line per row, then its statement and values."""
    out = []
    for r in rows:
        head = f"{r.verdict:<8}{r.id:<34}{r.ref}"
        out.append(head)
        out.append(
            textwrap.fill(r.statement, 100, initial_indent="        ", subsequent_indent="        ")
        )
        vals = f"        expected {_fmt(r.expected)} | derived {_fmt(r.value)} | {r.tol}"
        out.append(vals)
        if r.printed is not None:
            out.append(f"        printed: {_fmt(r.printed)}  (erratum {r.erratum})")
        if r.detail:
            out.append(
                textwrap.fill(
                    r.detail, 100, initial_indent="        ", subsequent_indent="        "
                )
            )
    return "\n".join(out)


def run(args: argparse.Namespace) -> int:
    """Run the checks; exit 1 if any row fails."""
    t0 = time.perf_counter()

    progress = Reporter(args.quiet or args.json)  # --json: stdout is the result, no chatter

    rows = run_checks(args.only, progress)
    elapsed = time.perf_counter() - t0
    if args.json:
        # the one JSON policy (NaN -> null)
        print(dumps([dataclasses.asdict(r) for r in rows], indent=1))
    else:
        print(format_table(rows))
        counts = {v: sum(r.verdict == v for r in rows) for v in ("PASS", "FAIL", "ERRATUM", "NOTE")}
        summary = ", ".join(f"{n} {v}" for v, n in counts.items())
        print(f"\n{len(rows)} rows: {summary} ({elapsed:.1f} s)")
    if not rows:
        print(f"no check matches {args.only!r}", file=sys.stderr)
        return 2
    return 1 if any(r.verdict == "FAIL" for r in rows) else 0
