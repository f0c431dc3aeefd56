"""Generate the servo-rate controller as a C library, verified in closed loop (codegen).

Run from any folder, no arguments::

    python examples/codegen_controller.py

It loads the bundled ``thesis-2link`` preset and calls
:func:`servoforge.codegen.generate_package` (what ``servoforge codegen`` does): design the
MFC, generate interpolator + controller as C99, compile it with strict warnings (needs a C
compiler, ``cc``/``gcc``), run it in closed loop with the nonlinear plant against the Python
design, apply the verification gate and write the package (C files, README, Makefile, CMake
snippet, ``verification.md``) into ``./out-codegen_controller/`` of the current folder.
The exit status is 0 if the package is VERIFIED, 3 if a criterion failed (as the command).

Environment: ``SERVOFORGE_EXAMPLE_QUICK=1`` skips the closed-loop verification (the package
is marked NOT-VERIFIED (skipped), about 5 s) instead of verifying it (about 15 s, what the
test runs).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from servoforge.codegen import generate_package
from servoforge.models import load_preset


def main() -> int:
    """Generate the package under ``./out-codegen_controller/``; the exit status."""
    quick = os.environ.get("SERVOFORGE_EXAMPLE_QUICK") == "1"
    ps = load_preset("thesis-2link")
    done = generate_package(
        ps,
        Path.cwd() / "out-codegen_controller",
        target="host",
        precision="double",
        verify=not quick,
        progress=lambda msg: print(f"  ... {msg}", file=sys.stderr),
    )
    print("\n".join(done.package.summary))
    print(done.gate.headline())
    for c in done.gate.failed:
        print(f"  FAIL {c.name}: {c.value:.4g} {c.unit} (limit {c.op} {c.limit:.4g})")
    print(f"wrote {done.out}/: " + ", ".join(done.package.files))
    return 0 if done.verified or done.gate.skipped else 3


if __name__ == "__main__":
    sys.exit(main())
