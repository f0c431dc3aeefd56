"""``servoforge simulate mfc --robot FILE``: a short 3-axis run (table, JSON, --out) and the
refusals (exit 2, located, before any simulation)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from servoforge.cli import main

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
SLU = ROBOTS / "slu-3axis-dh.toml"


def _short_slu(tmp_path: Path, move: str) -> Path:
    """The shipped 3-axis file with a shorter [move] (0.2 s joint move, 0.3 s simulated)."""
    text = SLU.read_text(encoding="utf-8")
    head = text[: text.index("\n[move]")]
    p = tmp_path / "slu-short.toml"
    p.write_text(head + "\n[move]\n" + move, encoding="utf-8")
    return p


def test_short_3axis_joint_move_json_and_out(tmp_path, capsys):
    """The compensation removes the coupling on every axis (ratio < 0.1, the issue's target;
    each uncompensated deviation far above the quantization floor), JSON and --out agree."""
    pytest.importorskip("matplotlib")
    p = _short_slu(tmp_path, "goal = [0.5, -1.2, 1.7]\nt_move = 0.2\nduration = 0.3\n")
    out = tmp_path / "res"
    assert main(["simulate", "mfc", "--robot", str(p), "--json", "--out", str(out)]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["n"] == 3 and list(rep["moves"]) == ["ptp"]
    coup = rep["moves"]["ptp"]["coupling"]
    for axis in ("S", "L", "U"):
        c = coup[axis]
        assert c["verdict"] == "pass", (axis, c)
        assert c["uncompensated_rad"] > 10 * c["floor_rad"]
        assert c["compensated_rad"] < 0.1 * c["uncompensated_rad"]
    # the model following holds the tool on the FF model's within 0.01 mm (an encoder count
    # at the load, 6e-8 rad, moves it by 5e-5 mm)
    assert rep["moves"]["ptp"]["metrics"]["compensated"]["tool"]["ff_dev_mm"] < 0.01
    # the result set (plus its file listing, models/outdir.py)
    assert {"metrics.json", "metrics.txt", "ptp.png"} <= {f.name for f in out.iterdir()}
    saved = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert saved["moves"]["ptp"]["coupling"] == coup
    assert "pass (< 0.1)" in (out / "metrics.txt").read_text(encoding="utf-8")
    assert (out / "ptp.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--case", "nominal"], "--case cannot be combined with --robot"),
        (["--preset", "thesis-2link"], "--preset/--params cannot be combined"),
        (["--plot", "x"], "--plot cannot be combined"),
    ],
)
def test_robot_refuses_the_2link_options(capsys, args, match):
    assert main(["simulate", "mfc", "--robot", str(SLU), *args]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


def test_refusals_of_the_robot_file(tmp_path, capsys):
    # no [design] / [move]
    assert main(["simulate", "mfc", "--robot", str(ROBOTS / "thesis-2link-dh.toml")]) == 2
    err = capsys.readouterr().err
    assert "no [design] table" in err and "thesis-2link-dh.toml:1" in err
    # --move ptp, but the file gives only a line
    thesis = str(ROBOTS / "thesis-2link.toml")
    assert main(["simulate", "mfc", "--robot", thesis, "--move", "ptp"]) == 2
    err = capsys.readouterr().err
    assert "has no goal" in err and "field 'move.goal'" in err
    # a file that is not there, a bad table
    assert main(["simulate", "mfc", "--robot", str(tmp_path / "none.toml")]) == 2
    assert "Traceback" not in capsys.readouterr().err
    p = _short_slu(tmp_path, "goal = [0.5, -1.2]\nt_move = 0.2\n")
    assert main(["simulate", "mfc", "--robot", str(p)]) == 2
    err = capsys.readouterr().err
    lines = p.read_text(encoding="utf-8").splitlines()
    line = next(k + 1 for k, ln in enumerate(lines) if ln.startswith("goal ="))
    assert f"slu-short.toml:{line}" in err and "list of 3 finite" in err
    # --out is a file: refused before any simulation
    f = tmp_path / "file"
    f.write_text("x", encoding="utf-8")
    assert main(["simulate", "mfc", "--robot", str(SLU), "--out", str(f)]) == 2
    assert "not a directory" in capsys.readouterr().err
    # --out and --move are for --robot
    assert main(["simulate", "mfc", "--case", "nominal", "--out", str(tmp_path / "o")]) == 2
    assert "--out is for --robot" in capsys.readouterr().err


def test_unreachable_line_is_refused_at_line_end(tmp_path, capsys):
    p = _short_slu(tmp_path, "line_end = [-1.2, -0.3, 0.3]\nt_move = 0.4\n")
    assert main(["simulate", "mfc", "--robot", str(p)]) == 2
    err = capsys.readouterr().err
    lines = p.read_text(encoding="utf-8").splitlines()
    line = next(k + 1 for k, ln in enumerate(lines) if ln.startswith("line_end ="))
    assert f"slu-short.toml:{line}" in err and "field 'move.line_end'" in err
    assert "Traceback" not in err


def test_rigid_wrist_joint_move(tmp_path, capsys):
    """The UR5 with rigid wrist joints: the flexible axes lose their coupling (ratio < 0.1);
    on the rigid axes the compensation leaves a part that the sampled FF model's hold and
    one-tick delay set (it halves with Ts; 0.075 and 0.13 here), far below the ratio ~1 of a
    compensation that missed them."""
    src = ROBOTS / "ur5-rigid-wrist.toml"
    text = src.read_text(encoding="utf-8")
    p = tmp_path / "ur5-rigid-short.toml"
    p.write_text(
        text[: text.index("\n[move]")].replace(
            "example-robot-data/", f"{src.parent}/example-robot-data/"
        )
        + "\n[move]\ngoal = [0.6, -1.3, 1.2, -0.1, 1.6, 0.7]\nt_move = 0.2\nduration = 0.3\n",
        encoding="utf-8",
    )
    assert main(["simulate", "mfc", "--robot", str(p), "--json"]) == 0
    coup = json.loads(capsys.readouterr().out)["moves"]["ptp"]["coupling"]
    for axis in ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"):
        assert coup[axis]["verdict"] == "pass", (axis, coup[axis])
    for axis in ("wrist_1_joint", "wrist_2_joint"):
        c = coup[axis]
        assert c["uncompensated_rad"] > 10 * c["floor_rad"]
        assert c["compensated_rad"] < 0.25 * c["uncompensated_rad"], (axis, c)
