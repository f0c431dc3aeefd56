"""The test suite on the newest releases of servoforge's dependencies, to see when they drift.

CI installs the versions pinned in ``constraints.txt`` (those the bit-equality and 4-ulp tests
were made with). This script makes a fresh virtual environment *without* the constraints,
installs ``.[test]`` with the newest releases pip finds, prints each direct dependency's
pinned and newest version, runs the suite (and ``servoforge check``) there, and prints the
result. Run it on a schedule (e.g. weekly, from cron or a scheduled CI job); when it fails
on a new release, read the failures, then update the pin with the fix.

Run::

    python benchmarks/newest_deps.py                  # whole suite + check (~10 min idle)
    python benchmarks/newest_deps.py -- tests/test_arm.py -x   # pytest arguments after --
    python benchmarks/newest_deps.py --keep out/newest-venv    # keep the venv there

Exit code: 0 if everything passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _pins() -> dict[str, str]:
    """Name -> pinned version, from constraints.txt (names normalized: lower case, '-')."""
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, ver = line.partition("==")
            pins[re.sub(r"[-_.]+", "-", name.strip().lower())] = ver.strip()
    return pins


def _run(cmd: list[str], **kw) -> int:
    print("$", " ".join(cmd), flush=True)
    return subprocess.run(cmd, cwd=ROOT, **kw).returncode


def main(argv: list[str] | None = None) -> int:
    """Build the venv, print the versions, run the suite; see the module docstring."""
    argv = sys.argv[1:] if argv is None else argv
    pytest_args = argv[argv.index("--") + 1 :] if "--" in argv else []
    own = argv[: argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, help="make the venv here and keep it (a new folder)")
    ap.add_argument("--no-check", action="store_true", help="skip `servoforge check`")
    args = ap.parse_args(own)
    if args.keep is not None and args.keep.exists():
        ap.error(f"--keep {args.keep}: exists; give a new folder")
    with tempfile.TemporaryDirectory(prefix="servoforge-newest-") as tmp:
        venv = args.keep.resolve() if args.keep else Path(tmp) / "venv"
        py, pip = venv / "bin" / "python", venv / "bin" / "pip"
        t0 = time.perf_counter()
        if _run([sys.executable, "-m", "venv", str(venv)]) != 0:
            return 1
        # no -c constraints.txt: whatever is newest today
        if _run([str(pip), "install", "-q", "--upgrade", "pip"]) != 0:
            return 1
        if _run([str(pip), "install", "-q", "--upgrade", "-e", ".[test]"]) != 0:
            return 1
        pins = _pins()
        ver = subprocess.run(
            [str(py), "-c", "import importlib.metadata as m, sys\n"
             "for n in sys.argv[1:]: print(n, m.version(n))", *pins],
            capture_output=True, text=True, check=True,
        ).stdout.split()  # fmt: skip
        newest = dict(zip(ver[::2], ver[1::2], strict=True))
        print(f"\n{'package':<14} {'pinned':<12} {'newest':<12}")
        for name, pinned in pins.items():
            mark = "" if newest[name] == pinned else "  <- newer"
            print(f"{name:<14} {pinned:<12} {newest[name]:<12}{mark}")
        print(flush=True)
        rc = _run([str(py), "-m", "pytest", "-q", "-p", "no:cacheprovider", *pytest_args])
        rc_check = 0
        if not args.no_check and not pytest_args:
            rc_check = _run([str(venv / "bin" / "servoforge"), "check", "--quiet"])
        minutes = (time.perf_counter() - t0) / 60
    verdict = "PASS" if rc == 0 and rc_check == 0 else "FAIL"
    print(f"\nnewest dependencies: pytest exit {rc}, check exit {rc_check}: {verdict} "
          f"({minutes:.1f} min)")  # fmt: skip
    return 0 if verdict == "PASS" else 1


if __name__ == "__main__":
    sys.exit(main())
