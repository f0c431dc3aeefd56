"""User mistakes at the command line (issue 10, section 2): each gives exit 2 with a located
message (file, line, column, option or field) and leaves every pre-existing file
byte-identical; nothing is half-written, nothing the user wrote is deleted."""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from servoforge.cli import main
from servoforge.identify.manifest import load_manifest
from servoforge.models.errors import InputError
from servoforge.models.outdir import FILE_LIST, result_dir
from servoforge.models.paramset import load_parameter_file, preset_path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"
POINTS = "time,x,y\n0,0,0\n0.002,1,0.5\n0.004,2,1\n0.006,2,1\n"


def _chattr_works(tmp: Path) -> bool:
    d = tmp / ".probe"
    d.mkdir()
    try:
        ok = subprocess.run(["chattr", "+i", str(d)], capture_output=True).returncode == 0
    except FileNotFoundError:
        return False
    if ok:
        subprocess.run(["chattr", "-i", str(d)], check=True)
    d.rmdir()
    return ok


@contextlib.contextmanager
def immutable(path: Path):
    """``chattr +i`` (root ignores chmod, not the immutable flag); always undone."""
    if not _chattr_works(path.parent):
        pytest.skip("chattr +i unavailable here (not root, or a filesystem without it)")
    subprocess.run(["chattr", "+i", str(path)], check=True)
    try:
        yield path
    finally:
        subprocess.run(["chattr", "-i", str(path)], check=True)


@pytest.fixture
def points(tmp_path: Path) -> Path:
    f = tmp_path / "pts.csv"
    f.write_text(POINTS)
    return f


@pytest.fixture
def virtual(tmp_path: Path) -> Path:
    dst = tmp_path / "v"
    shutil.copytree(EXAMPLE, dst)
    return dst / "manifest.toml"


# -- result directories ------------------------------------------------------------------
def test_identify_rerun_keeps_the_users_file(virtual: Path, tmp_path: Path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "identify",
                str(virtual),
                "--method",
                "procedure",
                "--out",
                str(out),
                "--quiet",
                "--no-plots",
            ]
        )
        == 0
    )
    listed = json.loads((out / FILE_LIST).read_text())["files"]
    assert set(listed) == {"params.toml", "report.json", "summary.txt"}
    (out / "notes.txt").write_text("my notes\n")
    (out / "figs").mkdir()
    (out / "figs" / "mine.png").write_bytes(b"\x89PNG user figure")
    old_summary = (out / "summary.txt").read_bytes()
    (out / "report.json").unlink()  # a servoforge file the user removed: simply rewritten
    assert (
        main(
            [
                "identify",
                str(virtual),
                "--method",
                "procedure",
                "--out",
                str(out),
                "--quiet",
                "--no-plots",
            ]
        )
        == 0
    )
    assert (out / "notes.txt").read_bytes() == b"my notes\n"
    assert (out / "figs" / "mine.png").read_bytes() == b"\x89PNG user figure"
    assert (out / "summary.txt").read_bytes() == old_summary  # same data, same result
    assert (out / "report.json").is_file()
    assert "notes.txt" not in json.loads((out / FILE_LIST).read_text())["files"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]  # no leftovers


def test_identify_refuses_to_overwrite_a_changed_servoforge_file(
    virtual: Path, tmp_path: Path, capsys, refused
):
    out = tmp_path / "out"
    assert (
        main(
            [
                "identify",
                str(virtual),
                "--method",
                "procedure",
                "--out",
                str(out),
                "--quiet",
                "--no-plots",
            ]
        )
        == 0
    )
    (out / "summary.txt").write_text("edited by hand\n")
    capsys.readouterr()
    refused(
        [
            "identify",
            str(virtual),
            "--method",
            "procedure",
            "--out",
            str(out),
            "--quiet",
            "--no-plots",
        ],
        tmp_path,
        f"{out / 'summary.txt'}",
        "changed after servoforge wrote it",
    )


def test_result_dir_refuses_a_user_file_the_new_set_would_overwrite(tmp_path: Path, snapshot):
    out = tmp_path / "out"
    with result_dir(out, kind="test") as tmp:
        (tmp / "a.txt").write_text("servoforge")
    (out / "b.txt").write_text("user")
    before = snapshot(tmp_path)

    def write_set() -> None:  # the whole with-block is what is refused, at its exit
        with result_dir(out, kind="test") as tmp:
            (tmp / "a.txt").write_text("new")
            (tmp / "b.txt").write_text("would clobber the user's")

    with pytest.raises(InputError, match="user added") as exc:
        write_set()
    assert exc.value.path == out / "b.txt"
    assert snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # temporary set removed


def test_result_dir_body_error_leaves_the_old_set(tmp_path: Path, snapshot):
    out = tmp_path / "out"
    with result_dir(out, kind="test") as tmp:
        (tmp / "a.txt").write_text("v1")
    (out / "keep.txt").write_text("user")
    before = snapshot(tmp_path)

    def fail_half_way() -> None:
        with result_dir(out, kind="test") as tmp:
            (tmp / "a.txt").write_text("v2")
            raise RuntimeError("a failure half-way")

    with pytest.raises(RuntimeError, match="a failure half-way"):
        fail_half_way()
    assert snapshot(tmp_path) == before


def test_identify_out_onto_its_own_data_set_is_refused(virtual: Path, capsys, refused):
    # the virtual data set is a 'simulate rig' result set: identify must not replace its logs
    refused(
        [
            "identify",
            str(virtual),
            "--method",
            "procedure",
            "--out",
            str(virtual.parent),
            "--quiet",
            "--no-plots",
        ],
        virtual.parent,
        "result set of 'simulate rig', not of 'identify'",
    )


def test_simulate_rig_refuses_a_foreign_directory(tmp_path: Path, capsys, refused):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    refused(
        ["simulate", "rig", "--out", str(out), "--quiet"],
        tmp_path,
        str(out),
        "not a servoforge result set",
    )


# -- read-only locations (chattr +i) ------------------------------------------------------
def test_read_only_out_identify(virtual: Path, tmp_path: Path, capsys, refused):
    ro = tmp_path / "ro"
    ro.mkdir()
    with immutable(ro):
        refused(
            [
                "identify",
                str(virtual),
                "--method",
                "procedure",
                "--out",
                str(ro / "res"),
                "--quiet",
                "--no-plots",
            ],
            tmp_path,
            str(ro / "res"),
            "cannot be written",
        )


def test_read_only_out_simulate_rig(tmp_path: Path, capsys, refused):
    ro = tmp_path / "ro"
    ro.mkdir()
    with immutable(ro):
        refused(
            ["simulate", "rig", "--out", str(ro / "rig"), "--quiet"],
            tmp_path,
            str(ro / "rig"),
            "'--out'",
            "cannot be written",
        )


def test_read_only_out_interp(points: Path, tmp_path: Path, capsys, refused):
    ro = tmp_path / "ro"
    ro.mkdir()
    with immutable(ro):
        refused(
            ["interp", str(points), "--out", str(ro / "t.csv")],
            tmp_path,
            str(ro / "t.csv"),
            "'--out'",
            "cannot be written",
        )
        refused(
            ["interp", str(points), "--plot", str(ro / "plots")],
            tmp_path,
            "'--plot'",
            "cannot be written",
        )


def test_read_only_export_presets(tmp_path: Path, capsys, refused):
    ro = tmp_path / "ro"
    ro.mkdir()
    with immutable(ro):
        refused(
            ["presets", "axis-b", "--export", str(ro / "p.toml")],
            tmp_path,
            str(ro / "p.toml"),
            "'--export'",
            "cannot be written",
        )


# -- output files --------------------------------------------------------------------------
def test_interp_out_is_the_input(points: Path, tmp_path: Path, capsys, refused):
    refused(
        ["interp", str(points), "--out", str(points)],
        tmp_path,
        "'--out'",
        "names the input file",
    )
    # the same file under another spelling
    alias = tmp_path / "sub" / ".." / "pts.csv"
    (tmp_path / "sub").mkdir()
    refused(["interp", str(points), "--out", str(alias)], tmp_path, "input file")


def test_out_or_export_is_a_directory(points: Path, tmp_path: Path, refused):
    d = tmp_path / "d"
    d.mkdir()
    (d / "x").write_text("x")
    refused(["interp", str(points), "--out", str(d)], tmp_path, "existing directory")
    refused(["interp", "--demo", "ramp", "--out", str(d)], tmp_path, "existing directory")
    refused(["presets", "axis-b", "--export", str(d)], tmp_path, "existing directory")


def test_presets_export_without_name(tmp_path: Path, refused):
    f = tmp_path / "p.toml"
    err = refused(["presets", "--export", str(f)], tmp_path, "field 'NAME'", "axis-b")
    assert "NAME" in err
    assert not f.exists()


# -- points files and periods --------------------------------------------------------------
def test_points_not_utf8(tmp_path: Path, refused):
    f = tmp_path / "p.csv"
    f.write_bytes(b"time,x\n0,0\n0.002,1\xe9\n")
    refused(["interp", str(f)], tmp_path, f"{f}:3", "column 8", "not UTF-8")


def test_points_semicolon_and_decimal_comma(tmp_path: Path, refused):
    f = tmp_path / "p.csv"
    f.write_text("time;x\n0;0\n0,002;1,5\n0,004;2\n")
    refused(["interp", str(f)], tmp_path, f"{f}:1", "separated by ';'", "decimal comma")
    g = tmp_path / "q.csv"
    g.write_text("time,x\n0,0\n0,002,1\n")  # decimal comma in a comma file
    refused(["interp", str(g)], tmp_path, f"{g}:3", "decimal comma")


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--servo-period", "0"),
        ("--servo-period", "nan"),
        ("--period", "inf"),
        ("--period", "0"),
        ("--period", "-0.002"),
        ("--period", "nan"),
    ],
)
def test_bad_periods_name_the_option(points: Path, tmp_path: Path, capsys, option, value, snapshot):
    before = snapshot(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["interp", str(points), option, value, "--out", str(tmp_path / "t.csv")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and "finite number > 0" in err
    assert "time must increase" not in err and "Traceback" not in err
    assert snapshot(tmp_path) == before


# -- manifests and TOML -----------------------------------------------------------------------
MANIFEST = """\
[meta]
name = "loc"

[rig.free]
K_C = 0.0
J_m = 1e-6

[rig.fixed]
K_C = 0.01
J_m = {jm}

{logs}"""


def _logs(n: int, bad: int | None = None) -> str:
    out = []
    for i in range(1, n + 1):
        files = "5" if i == bad else f'"l{i}.csv"'
        out.append(f'[[log]]\nfiles = {files}\nkind = "sine_torque"\nrig = "fixed"\n')
    return "\n".join(out)


def _line(text: str, needle: str, nth: int = 1) -> int:
    hits = [i for i, ln in enumerate(text.splitlines(), start=1) if ln.startswith(needle)]
    return hits[nth - 1]


def test_manifest_error_in_rig_fixed_is_located_there(tmp_path: Path, refused):
    m = tmp_path / "m.toml"
    text = MANIFEST.format(jm="-1", logs=_logs(1))
    m.write_text(text)
    (tmp_path / "l1.csv").write_text("time,position,torque\n")
    err = refused(["identify", str(m), "--out", str(tmp_path / "o")], tmp_path)
    line = _line(text, "J_m", 2)  # the second J_m: [rig.fixed]'s, not [rig.free]'s
    assert f"{m}:{line}," in err and "rig.fixed.J_m" in err


def test_manifest_error_in_fourth_log_is_located_there(tmp_path: Path, refused):
    m = tmp_path / "m.toml"
    text = MANIFEST.format(jm="1e-6", logs=_logs(4, bad=4))
    m.write_text(text)
    for i in range(1, 4):
        (tmp_path / f"l{i}.csv").write_text("time,position,torque\n")
    err = refused(["identify", str(m), "--out", str(tmp_path / "o")], tmp_path)
    assert f"{m}:{_line(text, 'files = 5')}," in err and "log[4].files" in err


def test_utf8_bom_in_toml_is_accepted(tmp_path: Path):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + preset_path("axis-b").read_bytes())
    assert load_parameter_file(p).rig.J_m > 0
    m = tmp_path / "m.toml"
    (tmp_path / "l1.csv").write_text("time,position,torque\n")
    m.write_bytes(b"\xef\xbb\xbf" + MANIFEST.format(jm="1e-6", logs=_logs(1)).encode())
    assert load_manifest(m).rigs["fixed"].J_m == 1e-6
