"""Wall time of ``servoforge demo`` against its budget (the issue's 180 s on a 2-core machine).

Runs the demo into a temporary folder, prints each stage's seconds, the total and its fraction
of the budget, and exits 1 over budget. The unit test (``tests/test_codegen_demo.py``) checks
what the demo computes, not how long it takes. Run: ``python benchmarks/bench_demo.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

from servoforge.cli import main as cli_main

#: the demo's budget [s] (issue: the whole path in under 3 minutes on this machine)
BUDGET_S = 180.0


def main(argv: list[str] | None = None) -> int:
    """Run the demo once; exit 1 if its total exceeds ``--budget``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=BUDGET_S, help="seconds (default 180)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "demo"
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            rc = cli_main(["demo", "--out", str(out)])
        wall = time.perf_counter() - t0
        if rc != 0:
            print(f"servoforge demo exited {rc}", file=sys.stderr)
            return 1
        s = json.loads((out / "summary.json").read_text())
    for name, sec, _ in s["stages"]:
        print(f"{name:<9} {sec:7.1f} s")
    total = s["total_s"]
    print(f"{'total':<9} {total:7.1f} s  ({wall:.1f} s with imports and the report)")
    print(f"budget    {args.budget:7.1f} s  ratio {total / args.budget:.2f}")
    return 0 if total <= args.budget else 1


if __name__ == "__main__":
    sys.exit(main())
