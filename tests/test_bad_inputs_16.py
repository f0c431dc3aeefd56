"""Bad inputs of issue 16, item 8: each exits 2 with a located message and changes nothing of
the user's (files byte-identical, modes unchanged); result files follow the umask."""

from __future__ import annotations

import os
import shutil
import stat
import time
from pathlib import Path

import pytest

from servoforge.cli import main
from servoforge.models import paramset
from servoforge.models.outdir import result_dir
from servoforge.models.paramset import atomic_write_text, load_parameter_file

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"
LINEAR = """[meta]
name = "a-linear-axis"
units = "linear"

[friction]
Tc = 20.0
Ts = 25.0
sigma2 = 100.0
vs = 0.01
sigma0 = 1e7
sigma1 = 1e3

[classical]
Tc = 20.0
Ts = 25.0
sigma2 = 100.0
vs = 0.01
"""


@pytest.fixture
def example(tmp_path: Path) -> Path:
    """A private copy of the bundled axis-B manifest and logs."""
    d = tmp_path / "a"
    shutil.copytree(EXAMPLE, d)
    return d


# -- presets --export over a user's file ------------------------------------------------------
def test_export_refuses_a_hand_edited_file(tmp_path, capsys, refused):
    p = tmp_path / "p.toml"
    p.write_text("# my own tuning\n[meta]\nname = 'mine'\n", encoding="utf-8")
    p.chmod(0o644)
    refused(
        ["presets", "axis-b", "--export", str(p)],
        tmp_path,
        "p.toml",
        "'--export'",
        "did not write",
    )
    assert stat.S_IMODE(p.stat().st_mode) == 0o644


def test_export_replaces_only_its_own_unchanged_file(tmp_path, capsys, refused):
    p = tmp_path / "p.toml"
    old = os.umask(0o022)
    try:
        assert main(["presets", "axis-b", "--export", str(p)]) == 0
    finally:
        os.umask(old)
    assert paramset.is_own_file(p)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644  # the umask's, not mkstemp's 0600
    assert load_parameter_file(p).friction == load_parameter_file(EXAMPLE / "truth.toml").friction
    p.chmod(0o640)  # the user's choice of mode survives a rerun
    assert main(["presets", "axis-b", "--export", str(p)]) == 0
    assert stat.S_IMODE(p.stat().st_mode) == 0o640
    with p.open("a", encoding="utf-8") as fh:  # edited since: no longer servoforge's to replace
        fh.write("# tuned by hand\n")
    capsys.readouterr()
    refused(["presets", "axis-b", "--export", str(p)], tmp_path, "edited since")


# -- the same manifest twice ------------------------------------------------------------------
def test_identify_refuses_the_same_manifest_twice(example, tmp_path, refused):
    m = str(example / "manifest.toml")
    out = tmp_path / "out"
    refused(["identify", m, m, "--out", str(out)], tmp_path, "given twice", "MANIFEST")
    assert not out.exists()
    # the same file under another spelling is the same joint
    other = str(example / ".." / "a" / "manifest.toml")
    refused(["identify", m, other, "--out", str(out)], tmp_path, "given twice")
    # as a fleet file with the same duplicate is refused
    fleet = tmp_path / "fleet.toml"
    entry = '[[entry]]\nrobot = "r"\njoint = "j"\ndrive = "d"\ndate = 2026-01-01\n'
    fleet.write_text(2 * (entry + 'manifest = "a/manifest.toml"\n'), encoding="utf-8")
    refused(["identify", str(fleet), "--out", str(out)], tmp_path, "repeats entry 1")


# -- --scheduler ------------------------------------------------------------------------------
def test_scheduler_address_without_port(example, tmp_path, capsys, refused):
    m = str(example / "manifest.toml")
    refused(
        ["identify", m, "--scheduler", "bogus", "--out", str(tmp_path / "o")],
        tmp_path,
        "'--scheduler'",
        "not a scheduler address",
        "tcp://",
    )


def test_scheduler_where_nothing_listens(example, tmp_path, capsys, refused):
    pytest.importorskip("distributed")
    m = str(example / "manifest.toml")
    t0 = time.perf_counter()
    err = refused(
        ["identify", m, "--scheduler", "tcp://127.0.0.1:1", "--scheduler-timeout", "1"]
        + ["--out", str(tmp_path / "o")],
        tmp_path,
        "'--scheduler'",
        "nothing listens there",
        "--scheduler-timeout",
    )
    assert "free space" not in err  # not the file-system hint of the last-resort handler
    # 1 s timeout (distributed may round up its retry loop); the old fixed wait was 30 s
    assert time.perf_counter() - t0 < 20


# -- a linear parameter file on a rotary manifest / as a joint's friction --------------------
def test_validate_refuses_linear_params_on_a_rotary_manifest(example, tmp_path, capsys, refused):
    lin = tmp_path / "lin.toml"
    lin.write_text(LINEAR, encoding="utf-8")
    refused(
        ["validate", str(example / "manifest.toml"), "--params", str(lin)],
        tmp_path,
        "lin.toml",
        "meta.units",
        "linear units",
        "expects rotary",
    )


def test_codegen_refuses_a_linear_friction_file(tmp_path, capsys, refused):
    lin = tmp_path / "lin.toml"
    lin.write_text(LINEAR, encoding="utf-8")
    out = tmp_path / "ctrl"
    refused(
        ["codegen", "--no-verify", "--friction-L", str(lin), "--out", str(out)],
        tmp_path,
        "lin.toml",
        "meta.units",
        "--friction-L",
    )
    assert not out.exists()


# -- a fleet file with no entry ---------------------------------------------------------------
def test_fleet_file_without_entries(tmp_path, capsys, refused):
    f = tmp_path / "fleet.toml"
    f.write_text('[fleet]\nname = "line 3"\n', encoding="utf-8")
    err = refused(["identify", str(f), "--out", str(tmp_path / "o")], tmp_path, "no [[entry]]")
    assert "unknown table" not in err


# -- a directory or a symlink loop where a log should be --------------------------------------
def _first_sine(example: Path) -> Path:
    return sorted((example / "sine").glob("*.csv"))[0]


def test_a_directory_in_place_of_a_log(example, tmp_path, capsys, refused):
    log = _first_sine(example)
    log.unlink()
    log.mkdir()
    refused(
        ["identify", str(example / "manifest.toml"), "--out", str(tmp_path / "o")],
        tmp_path,
        "manifest.toml:",
        log.name,
        "is a directory",
    )


def test_a_symlink_loop_in_place_of_a_log(example, tmp_path, capsys, refused):
    log = _first_sine(example)
    log.unlink()
    log.symlink_to(log.name)
    err = refused(
        ["identify", str(example / "manifest.toml"), "--out", str(tmp_path / "o")],
        tmp_path,
        "manifest.toml:",
        log.name,
        "symbolic link in a loop",
    )
    assert "does not exist" not in err


# -- modes of results follow the umask --------------------------------------------------------
@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_result_folders_and_files_follow_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        out = tmp_path / f"res{mask:o}"
        with result_dir(out, kind="test") as tmp:
            atomic_write_text(tmp / "a.txt", "x\n")
            atomic_write_text(tmp / "sub" / "b.txt", "y\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~mask
    assert stat.S_IMODE((out / "a.txt").stat().st_mode) == 0o666 & ~mask
    assert stat.S_IMODE((out / "sub" / "b.txt").stat().st_mode) == 0o666 & ~mask
    assert stat.S_IMODE((out / ".servoforge-files").stat().st_mode) == 0o666 & ~mask
