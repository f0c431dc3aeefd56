"""Identify the LuGre friction of the virtual axis B from its drive-export logs (Sec. 4.3).

Run from any folder, no arguments::

    python examples/identify_axis_b.py

It loads the manifest of the bundled virtual data set ``examples/axis-b-virtual/`` (located
next to this script: 47 simulated drive exports and ``truth.toml``), runs the identification
(:func:`servoforge.identify.pipeline.run`: the Sec. 4.3.4 procedure, then the nonlinear least
squares over every log), prints each estimate next to the truth and writes the result set into
``./out-identify_axis_b/`` of the current folder: ``params.toml`` (a parameter file
``servoforge codegen --friction-L`` accepts), ``report.json``, ``summary.txt``.

Environment: ``SERVOFORGE_EXAMPLE_QUICK=1`` runs the procedure only (``method="procedure"``,
about a second; what the test runs) instead of procedure + NLS (about 10 s).
"""

from __future__ import annotations

import os
from pathlib import Path

from servoforge.identify import load_manifest, pipeline
from servoforge.models import load_parameter_file

DATA = Path(__file__).resolve().parent / "axis-b-virtual"


def main() -> None:
    """Identify and write the result set under ``./out-identify_axis_b/``."""
    quick = os.environ.get("SERVOFORGE_EXAMPLE_QUICK") == "1"
    manifest = load_manifest(DATA / "manifest.toml")
    result = pipeline.run(manifest, method="procedure" if quick else "both", progress=print)
    print("\n".join(result.summary_lines()))

    out = result.write(Path.cwd() / "out-identify_axis_b", plots=False)
    if result.failed:
        raise SystemExit("the NLS solver failed: see report.json (no params.toml)")

    friction = load_parameter_file(out / "params.toml").get("friction")
    print(f"identified: Tc = {friction.Tc:.4g} N m, Ts = {friction.Ts:.4g} N m, "
          f"sigma1 = {friction.sigma1:.3g} N m s/rad")  # fmt: skip
    print(f"wrote {out}/{result.written(plots=False)}")


if __name__ == "__main__":
    main()
