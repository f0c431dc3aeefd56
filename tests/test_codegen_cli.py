"""``servoforge codegen``: the package, its build files, the --out rule, user errors."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from servoforge.cli import main
from servoforge.models.paramset import preset_path


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    out = tmp_path_factory.mktemp("pkg") / "ctrl"
    fr = str(preset_path("axis-b"))
    code = main(["codegen", "--preset", "thesis-2link", "--precision", "single",
                 "--friction-L", fr, "--friction-U", fr, "--quiet", "--out", str(out)])  # fmt: skip
    assert code == 0
    return out


def test_package_contents_and_report(package):
    names = {p.name for p in package.iterdir()}
    assert {"sf_ctrl.c", "sf_ctrl.h", "sf_kernels.c", "sf_kernels.h", "sf_params.h", "Makefile",
            "sf_ctrl.cmake", "README.md", "verification.md", "verification.json",
            "sil.png", ".servoforge-files"} <= names  # fmt: skip
    m = json.loads((package / "verification.json").read_text())
    assert m["sil_nominal"]["double_rel"] <= 1e-9  # the SIL ran and agreed
    assert m["friction"] and m["friction_sil"]["double_rel"] <= 1e-9
    readme = (package / "README.md").read_text()
    assert "sf_ctrl_step" in readme and "-Wdouble-promotion" in readme
    assert "#define SF_REAL float" in (package / "sf_params.h").read_text()
    assert "LuGre friction compensation L: Tc=0.0187" in (package / "sf_params.h").read_text()


def test_makefile_builds_the_library(package, tmp_path):
    work = tmp_path / "w"
    shutil.copytree(package, work)
    proc = subprocess.run(["make", "-s", "libsf_ctrl.a", "sf_sil_main"], cwd=work,
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert (work / "libsf_ctrl.a").is_file()


def test_rerun_replaces_only_own_files_and_refuses_foreign_dir(package, tmp_path, capsys):
    note = package / "my_notes.txt"
    note.write_text("mine\n")
    assert main(["codegen", "--no-verify", "--quiet", "--out", str(package)]) == 0
    assert note.read_text() == "mine\n"  # the user's file survives the rerun
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "firmware.c").write_text("int main(void) { return 0; }\n")
    assert main(["codegen", "--no-verify", "--quiet", "--out", str(foreign)]) == 2
    assert "not a servoforge result set" in capsys.readouterr().err
    assert [p.name for p in foreign.iterdir()] == ["firmware.c"]


def test_friction_file_without_lugre_is_a_user_error(tmp_path, capsys):
    bad = tmp_path / "no_friction.toml"
    shutil.copy(preset_path("thesis-2link"), bad)
    out = tmp_path / "o"
    assert main(["codegen", "--no-verify", "--friction-L", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no_friction.toml" in err and "[friction]" in err and not out.exists()


def test_missing_drive_section_is_a_user_error(tmp_path, capsys):
    text = preset_path("thesis-2link").read_text()
    cut = text[: text.rindex("\n[drive_L]")]  # the section, not the assumption that names it
    p = tmp_path / "nodrive.toml"
    p.write_text(cut)
    assert main(["codegen", "--no-verify", "--params", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "drive_L" in err and "counts_per_rev" in err
