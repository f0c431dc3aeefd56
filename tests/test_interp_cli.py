"""``servoforge interp`` through the CLI entry point: files, demos, PTC, located errors."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.cli import main


def _write(path, rows, header="time,j1,j2"):
    path.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


def _good_rows(n=8):
    return [f"{0.002 * k:.3f},{0.001 * k * k},{-0.5 + 0.01 * k}" for k in range(n)]


def test_file_in_trajectory_out(tmp_path, capsys):
    src = _write(tmp_path / "pts.csv", _good_rows())
    out = tmp_path / "traj.csv"
    assert main(["interp", str(src), "--out", str(out), "--plot", str(tmp_path / "p")]) == 0
    with out.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time", "j1", "j1_vel", "j1_acc", "j2", "j2_vel", "j2_acc"]
    A = np.array(rows[1:], dtype=float)
    assert_allclose(np.diff(A[:, 0]), 125e-6, rtol=1e-9)  # servo period
    # the output passes point j at (j + 2) Tsu (exact round trip through the CSV)
    for j in range(1, 8):
        m = (j + 2) * 16
        assert_allclose(A[m, [1, 4]], [0.001 * j * j, -0.5 + 0.01 * j], rtol=0, atol=1e-15)
    assert (tmp_path / "p" / "pts.png").stat().st_size > 10_000
    assert "delay 4 ms" in capsys.readouterr().out


def test_align_and_rest_column(tmp_path):
    rows = ["0,0,0", "0.002,0,1", "0.004,1,0", "0.006,2,1", "0.008,2,1", "0.010,2,1"]
    src = _write(tmp_path / "r.csv", rows, header="time,x,rest")
    out = tmp_path / "o.csv"
    assert main(["interp", str(src), "--out", str(out), "--align", "--no-auto-rest"]) == 0
    A = np.loadtxt(out, delimiter=",", skiprows=1)
    assert A[0, 0] == pytest.approx(-0.004, abs=1e-15)  # aligned: X(0) time minus 2 Tsu
    x = A[:, 1]
    assert x.max() <= 2.0 + 1e-15  # flagged rest points: no overshoot of the held goal


@pytest.mark.parametrize(
    ("rows", "header", "extra", "where"),
    [
        (["0,0,0", "0.002,1,1", "0.005,2,2"], "time,j1,j2", [], ":4, column time"),
        (["0,0,0", "0.002,nan,1", "0.004,2,2"], "time,j1,j2", [], ":3, column j1"),
        (["0,0,0"], "time,j1,j2", [], ":2"),
        (["0,0", "0.002,1"], "time", [], ":1, column 2"),
        (["0,0,0", "0.002,1", "0.004,2,2"], "time,j1,j2", [], ":3, column j2"),
        (["0,0,0", "0.002,x,1"], "time,j1,j2", [], ":3, column j1"),
        (_good_rows(), "time,j1,j2", ["--servo-period", "3e-4"], ":3, column time"),
        (_good_rows(), "time,j1,j2", ["--period", "0.001"], ":3, column time"),
    ],
    ids=["non-uniform", "nan", "one-point", "no-position", "short-row", "text", "ratio", "period"],
)
def test_bad_input_is_located_and_leaves_no_file(tmp_path, capsys, rows, header, extra, where):
    src = _write(tmp_path / "bad.csv", rows, header=header)
    out = tmp_path / "never.csv"
    assert main(["interp", str(src), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert f"bad.csv{where}" in err, err
    assert not out.exists()
    assert not list(tmp_path.glob(".never.csv.*"))  # no temporary left either


def test_missing_file_and_no_source(tmp_path, capsys):
    assert main(["interp", str(tmp_path / "nope.csv")]) == 2
    assert "nope.csv" in capsys.readouterr().err
    assert main(["interp"]) == 2


@pytest.mark.parametrize("demo", ["ramp", "parabola", "random", "ramp-rest", "step-rest"])
def test_demos_print_metrics(demo, capsys):
    assert main(["interp", "--demo", demo]) == 0
    out = capsys.readouterr().out
    assert "successive, rest rule" in out and "spline-not-a-knot" in out


def test_step_rest_demo_shows_thesis_finding(tmp_path, capsys):
    assert main(["interp", "--demo", "step-rest", "--plot", str(tmp_path)]) == 0
    lines = {ln[:30].strip(): ln.split() for ln in capsys.readouterr().out.splitlines()}
    after = float(lines["successive, rest rule"][4])
    spline = float(lines["spline-not-a-knot"][2])
    assert after == 0.0 and spline > 1e-3  # overshoot [m]: removed vs kept
    assert (tmp_path / "demo_step-rest.png").exists()


def test_ptc_prints_and_plots(tmp_path, capsys):
    assert main(["interp", "--ptc", "--plot", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "K1 = 35531" in out and "120%" in out
    for name in ("ptc_successive", "ptc_spline-not-a-knot", "ptc_spline-clamped", "ptc_error"):
        assert (tmp_path / f"{name}.png").exists()


def test_file_with_ptc_uses_its_first_axis(tmp_path, capsys):
    rows = [f"{0.002 * k:.3f},{min(max(k - 3, 0), 10) * 1e-3},0" for k in range(20)]
    src = _write(tmp_path / "move.csv", rows)
    assert main(["interp", str(src), "--ptc"]) == 0
    out = capsys.readouterr().out
    assert "perfect tracking control" in out and "ZOH-matched" in out


def test_example_files_run(tmp_path):
    from pathlib import Path

    ex = Path(__file__).resolve().parents[1] / "examples" / "interp"
    for f in sorted(ex.glob("*.csv")):
        assert main(["interp", str(f), "--out", str(tmp_path / f.name)]) == 0, f
