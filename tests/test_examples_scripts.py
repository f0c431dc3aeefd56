"""The scripts of ``examples/*.py`` run with no arguments from another folder.

Each runs in a fresh temporary working directory (so it cannot rely on the checkout's cwd),
must exit 0, must write only ``./out-<script name>/`` there and nothing in the checkout.
Scripts with a long default run take ``SERVOFORGE_EXAMPLE_QUICK=1`` (their docstring says
what it drops); the ones that take seconds run as they are.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
# identify: the procedure only (the NLS fit has its own tests and check rows)
QUICK = {"identify_axis_b"}
# what each script's output folder must hold (the results a reader is promised)
PRODUCES = {
    "design_and_simulate": {"design.txt", "metrics.txt", "nominal.png"},
    "identify_axis_b": {"params.toml", "report.json", "summary.txt"},
    "codegen_controller": {"sf_ctrl.c", "sf_ctrl.h", "Makefile", "verification.md"},
    "nlink_mfc": {"design.json", "metrics.txt", "line.png"},
}


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def test_every_script_is_listed():
    assert {p.stem for p in SCRIPTS} == set(PRODUCES)


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_example_script_runs(script: Path, tmp_path: Path) -> None:
    env = dict(os.environ, MPLBACKEND="Agg")
    env.pop("SERVOFORGE_EXAMPLE_QUICK", None)
    if script.stem in QUICK:
        env["SERVOFORGE_EXAMPLE_QUICK"] = "1"
    before = _tree(EXAMPLES)
    res = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    out = f"out-{script.stem}"
    assert {p.name for p in tmp_path.iterdir()} == {out}, "wrote outside ./out-<name>/"
    assert PRODUCES[script.stem] <= {p.name for p in (tmp_path / out).iterdir()}
    assert _tree(EXAMPLES) == before, "the script wrote into the checkout"
