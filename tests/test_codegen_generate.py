"""``servoforge.codegen.generate``: the command's work as a function, and its refusals."""

from __future__ import annotations

import pytest

from servoforge.cli import main
from servoforge.codegen import generate_package, load_friction
from servoforge.models import InputError, load_preset, preset_path


def test_cli_friction_on_one_motor_only_is_refused_before_work(tmp_path, capsys):
    # the verification's friction plant needs both motors' LuGre friction: this was a
    # ValueError traceback from codegen/verify.py after the whole build; now a located
    # error (exit 2) before any work, nothing written
    out = tmp_path / "ctrl"
    code = main(["codegen", "--friction-L", str(preset_path("axis-b")), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    for word in ("thesis-2link", "friction_U", "--friction-U", "motor U"):
        assert word in err, (word, err)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_generate_package_refuses_one_sided_friction(tmp_path):
    fr = load_friction(preset_path("axis-b"))
    with pytest.raises(InputError, match="motor L has none"):
        generate_package(load_preset("thesis-2link"), tmp_path / "p", friction=(None, fr))
    assert list(tmp_path.iterdir()) == []


def test_load_friction_refuses_a_file_without_lugre(tmp_path):
    with pytest.raises(InputError, match="no LuGre"):
        load_friction(preset_path("thesis-2link"), "--friction-L")
