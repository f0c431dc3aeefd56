"""User errors of ``servoforge simulate mfc`` and ``servoforge design``: exit 2, a located
message, no traceback, nothing written, and every pre-existing file left byte-identical.

The error paths are checked before any simulation runs, so these tests are fast; one
positive run of ``simulate mfc --params`` on a full exported set shows the option is used.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from servoforge.cli import main
from servoforge.models.paramset import load_preset


def _write_set(path: Path, drop: tuple[str, ...] = (), joint_without_Ja: str | None = None) -> Path:
    """thesis-2link as a TOML file, with some sections (or a joint's J_a) left out."""
    ps = load_preset("thesis-2link")
    data = ps.to_dict()
    for sec in drop:
        del data[sec]
    if joint_without_Ja:
        del data[f"joint_{joint_without_Ja}"]["J_a"]
    import tomli_w

    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _chattr_works(tmp: Path) -> bool:
    d = tmp / "_probe"
    d.mkdir()
    try:
        return subprocess.run(["chattr", "+i", str(d)], capture_output=True).returncode == 0
    except FileNotFoundError:
        return False
    finally:
        subprocess.run(["chattr", "-i", str(d)], capture_output=True)
        d.rmdir()


@contextlib.contextmanager
def _immutable(path: Path):
    """``chattr +i`` (tests run as root here, where chmod does not stop a write); undone."""
    if not _chattr_works(path.parent):
        pytest.skip("chattr +i unavailable (not root, or a filesystem without it)")
    subprocess.run(["chattr", "+i", str(path)], check=True)
    try:
        yield path
    finally:
        subprocess.run(["chattr", "-i", str(path)], check=True)


# -- --case ---------------------------------------------------------------------------------
def test_unknown_case_exits_2_naming_the_choices(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "mfc", "--case", "nominl"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--case" in err and "invalid choice: 'nominl'" in err
    assert "spring-error" in err  # the list of valid cases is shown


# -- --plot ---------------------------------------------------------------------------------
@pytest.mark.parametrize("cmd", [["simulate", "mfc"], ["design", "--robustness"]])
def test_plot_path_that_is_a_file_is_refused_and_kept(tmp_path, capsys, cmd):
    f = tmp_path / "notes.txt"
    f.write_bytes(b"my notes\n")
    before = _snapshot(tmp_path)
    rc, out, err = _run([*cmd, "--plot", str(f)], capsys)
    assert rc == 2
    assert str(f) in err and "--plot" in err and "existing file" in err
    assert "Traceback" not in err and out == ""  # refused before any work
    assert _snapshot(tmp_path) == before


def test_unwritable_plot_dir_is_refused_before_the_run(tmp_path, capsys):
    d = tmp_path / "plots"
    d.mkdir()
    (d / "old.png").write_bytes(b"\x89PNG old")
    before = _snapshot(tmp_path)
    with _immutable(d):
        rc, out, err = _run(["simulate", "mfc", "--case", "nominal", "--plot", str(d)], capsys)
    assert rc == 2
    assert str(d) in err and "--plot" in err and "cannot be written" in err
    assert out == ""  # no simulation ran
    assert _snapshot(tmp_path) == before


def test_plot_dir_under_an_unwritable_parent_is_refused(tmp_path, capsys):
    parent = tmp_path / "ro"
    parent.mkdir()
    with _immutable(parent):
        rc, _, err = _run(["design", "--robustness", "--plot", str(parent / "new")], capsys)
    assert rc == 2 and "cannot be written" in err and "--plot" in err
    assert not (parent / "new").exists()


def test_no_traceback_at_process_level(tmp_path):
    f = tmp_path / "x.png"
    f.write_bytes(b"keep")
    proc = subprocess.run(
        [sys.executable, "-m", "servoforge.cli", "simulate", "mfc", "--plot", str(f)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and "servoforge simulate: error:" in proc.stderr
    assert f.read_bytes() == b"keep"


# -- --params / --preset --------------------------------------------------------------------
def test_simulate_names_every_missing_section_with_the_file(tmp_path, capsys):
    f = _write_set(tmp_path / "arm.toml", drop=("gains", "drive_U"))
    rc, out, err = _run(["simulate", "mfc", "--case", "nominal", "--params", str(f)], capsys)
    assert rc == 2 and out == ""
    assert str(f) in err and "[gains]" in err and "[drive_U]" in err
    assert "f_gLFF" in err  # says what the section holds
    assert "Traceback" not in err


def test_simulate_thesis_inertias_needs_the_joints_Ja(tmp_path, capsys):
    f = _write_set(tmp_path / "noJa.toml", joint_without_Ja="U")
    rc, _, err = _run(["simulate", "mfc", "--case", "thesis-inertias", "--params", str(f)], capsys)
    assert rc == 2 and "joint_U.J_a" in err and str(f) in err


def test_simulate_unknown_preset_exits_2(capsys):
    rc, _, err = _run(["simulate", "mfc", "--preset", "no-such-preset"], capsys)
    assert rc == 2 and "no-such-preset" in err


def test_design_names_the_missing_joint(tmp_path, capsys):
    f = _write_set(tmp_path / "nojoint.toml", drop=("joint_U",))
    rc, out, err = _run(["design", "--params", str(f)], capsys)
    assert rc == 2 and out == ""
    assert str(f) in err and "[joint_U]" in err and "servoforge design" in err


def test_design_without_drives_prints_json_with_no_limit(tmp_path, capsys):
    # [drive_*] is optional for the design (no torque limit): T_max is null, valid JSON
    f = _write_set(tmp_path / "nodrive.toml", drop=("drive_L", "drive_U"))
    rc, out, err = _run(["design", "--params", str(f), "--json"], capsys)
    assert rc == 0, err
    d = json.loads(out)
    assert d["L"]["T_max"] is None and d["U"]["T_max"] is None
    assert d["name"] == "thesis-2link"


def test_simulate_uses_the_given_set(tmp_path, capsys):
    # a full exported set under another name: the case runs with it and says so
    ps = load_preset("thesis-2link")
    data = ps.to_dict()
    data["meta"]["name"] = "my-arm"
    import tomli_w

    f = tmp_path / "my-arm.toml"
    f.write_text(tomli_w.dumps(data), encoding="utf-8")
    rc, out, err = _run(
        ["simulate", "mfc", "--case", "spring-error", "--params", str(f), "--json"], capsys
    )
    assert rc == 0, err
    res = json.loads(out)
    assert [r["case"] for r in res] == ["spring-error"]
    assert res[0]["params"] == "my-arm"
    # the +20 % spring case stays stable: a bounded peak torque below the 2.23 N m limit
    assert 0 < res[0]["metrics"]["L"]["peak_torque_Nm"] < 2.23
