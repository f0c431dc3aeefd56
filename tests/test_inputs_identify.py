"""``servoforge identify`` on user mistakes and edge data: exit 2 with a located message and
every pre-existing file byte-identical, or (zero truth, a log below the resolution) a result
that says what it did."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from servoforge.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` with its bytes (to prove nothing was changed or deleted)."""
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture
def virtual(tmp_path: Path) -> Path:
    """A private copy of the virtual axis-B data set."""
    dst = tmp_path / "v"
    shutil.copytree(EXAMPLE, dst)
    return dst


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_zero_truth_k2_compared_in_absolute_terms(virtual: Path, tmp_path: Path, capsys):
    # A truth with k2 = 0 (a constant sigma_0 = k1) crashed the relative error with a TypeError.
    truth = virtual / "truth.toml"
    truth.write_text(truth.read_text().replace("k2 = 4.4", "k2 = 0.0"))
    out = tmp_path / "out"
    code, stdout, _ = run_cli(
        capsys,
        "identify",
        str(virtual / "manifest.toml"),
        "--out",
        str(out),
        "--method",
        "procedure",  # the procedure's comparison; NLS's handles a zero truth on its own
        "--no-plots",
        "--quiet",
    )
    assert code == 0
    rows = {
        c["parameter"]: c
        for c in json.loads((out / "report.json").read_text())["comparison_with_truth"]
    }
    assert rows["k2"]["truth"] == 0.0
    assert rows["k2"]["relative_error"] is None
    assert rows["k2"]["absolute_error"] == rows["k2"]["estimate"]  # truth 0: error = estimate
    assert "sigma0(0) = k1 + k2" in rows
    assert rows["sigma0(0) = k1 + k2"]["truth"] == 2.06  # k1 + 0
    assert re.search(r"k2 .* vs +0 +\(abs\. \+[0-9.]+\).*sigma0\(0\)", stdout)


def _flatten_sine(virtual: Path, name: str) -> Path:
    """Make one sine log's position constant: motion below one encoder count."""
    f = virtual / "sine" / name
    lines = f.read_text().splitlines(keepends=True)
    k = next(i for i, ln in enumerate(lines) if ln.startswith("ms;")) + 1
    out = lines[:k] + [re.sub(r"^([^;]*);[^;]*;", r"\1;0;", ln) for ln in lines[k:]]
    f.write_text("".join(out))
    return f


def test_log_below_resolution_is_skipped_with_a_warning(virtual: Path, tmp_path: Path, capsys):
    _flatten_sine(virtual, "sine_2pct.csv")
    out = tmp_path / "out"
    code, stdout, _ = run_cli(
        capsys,
        "identify",
        str(virtual / "manifest.toml"),
        "--out",
        str(out),
        "--method",
        "procedure",  # the procedure's skip rule and its report
        "--no-plots",
        "--quiet",
    )
    assert code == 0
    rep = json.loads((out / "report.json").read_text())
    assert [d["file"] for d in rep["skipped_logs"]] == ["sine/sine_2pct.csv"]
    assert "below the encoder resolution" in rep["warnings"][0]
    assert "WARNING: skipped sine/sine_2pct.csv" in stdout
    assert "sine_2pct" not in json.dumps(rep["hysteresis"])  # the others still give sigma_0
    assert len(rep["hysteresis"]) == 11


def test_log_below_resolution_strict_refuses(virtual: Path, tmp_path: Path, capsys):
    f = _flatten_sine(virtual, "sine_2pct.csv")
    before = snapshot(tmp_path)
    code, _, err = run_cli(
        capsys,
        "identify",
        str(virtual / "manifest.toml"),
        "--out",
        str(tmp_path / "out"),
        "--no-plots",
        "--quiet",
        "--strict",
    )
    assert code == 2
    assert f"{f}:" in err and "below the encoder resolution" in err and "--strict" in err
    assert "disconnected" not in err
    assert snapshot(tmp_path) == before
