"""Parameter dataclasses, presets and the TOML format: values, round trips, located errors."""

from __future__ import annotations

import math

import pytest

from servoforge.models.errors import ParameterError
from servoforge.models.params import JointParams, LuGreParams, RigParams, StribeckParams
from servoforge.models.paramset import (
    ParameterSet,
    list_presets,
    load_parameter_file,
    load_preset,
)

PRESETS = [
    "axis-b",
    "lugre-table-4.1",
    "thesis-2link",
    "thesis-2link-inertia",
    "thesis-2link-tuned",
]


def test_presets_listed_and_loadable():
    names = [n for n, _ in list_presets()]
    assert names == PRESETS
    for n in names:
        ps = load_preset(n)
        assert ps.meta["sources"] and ps.meta["assumptions"], n  # every preset states both


def test_thesis_2link_values_and_erratum_1():
    ps = load_preset("thesis-2link")
    assert ps.joint("U").K_c == 108.55  # erratum 1: printed 10855
    assert ps.joint("L").K_c == 213.60
    assert (ps.joint("L").N, ps.joint("U").N) == (120, 80)
    assert ps.gains.f_gUFF == 19.0
    inertia = load_preset("thesis-2link-inertia")
    assert (inertia.gains.f_gLFF, inertia.gains.f_gUFF) == (7.0, 11.0)
    assert (inertia.gains.f_gLFB, inertia.gains.f_gUFB) == (5.0, 15.0)
    assert inertia.arm == ps.arm


def test_axis_b_values():
    f = load_preset("axis-b").friction
    assert f.deflection_dependent
    # v_s = 35 rpm motor side (erratum 9); exact conversion.
    assert f.vs == pytest.approx(35 * 2 * math.pi / 60, rel=1e-15)
    assert f.sigma0_at(0.0) == pytest.approx(6.46, rel=1e-12)  # k1 + k2


@pytest.mark.parametrize("name", PRESETS)
def test_round_trip(tmp_path, name):
    ps = load_preset(name)
    out = ps.write(tmp_path / f"{name}.toml")
    again = load_parameter_file(out)
    assert dict(again.sections) == dict(ps.sections)
    assert again.meta == ps.meta


def test_validation_names_field():
    with pytest.raises(ParameterError) as e:
        JointParams(J_m=-1.0, K_c=1.0, N=10)
    assert e.value.field == "joint.J_m" and "out of range" in e.value.message
    with pytest.raises(ParameterError, match="finite"):
        RigParams(J_m=math.nan, K_C=0.0)
    with pytest.raises(ParameterError, match="number"):
        RigParams(J_m="1", K_C=0.0)
    with pytest.raises(ParameterError, match="below the Coulomb"):
        StribeckParams(Tc=2.0, Ts=1.0, sigma2=0.0, vs=1.0)
    with pytest.raises(ParameterError, match="k1, k2, k3"):
        LuGreParams(Tc=1, Ts=1.5, sigma2=0, vs=1, sigma1=0, k1=1.0, k2=1.0)
    with pytest.raises(ParameterError, match="either a constant sigma0"):
        LuGreParams(Tc=1, Ts=1.5, sigma2=0, vs=1, sigma1=0)


def _write(tmp_path, text: str):
    p = tmp_path / "p.toml"
    p.write_text(text, encoding="utf-8")
    return p


GOOD_RIG = "[rig]\nJ_m = 1e-6\nK_C = 0.0\n"


@pytest.mark.parametrize(
    ("text", "field", "fragment"),
    [
        ("[rig]\nJ_m = 0.0\nK_C = 0.0\n", "rig.J_m", "out of range"),
        ("[rig]\nJ_m = -1e-6\nK_C = 0.0\n", "rig.J_m", "out of range"),
        ("[rig]\nK_C = 0.0\n", "rig.J_m", "missing required"),
        (GOOD_RIG + "J_x = 1\n", "rig.J_x", "unknown field"),
        (GOOD_RIG + "[wheel]\nr = 1\n", "wheel", "unknown section"),
        ("[meta]\nauthor = 'x'\n" + GOOD_RIG, "meta.author", "unknown meta"),
        ("[rig]\nJ_m = nan\nK_C = 0.0\n", "rig.J_m", "finite"),
        ("[joint_L]\nJ_m = 1e-5\nK_C = 1.0\nN = 10\n", "joint_L.K_C", "unknown field"),
    ],
)
def test_bad_files_name_file_and_field(tmp_path, text, field, fragment):
    path = _write(tmp_path, text)
    with pytest.raises(ParameterError) as e:
        load_parameter_file(path)
    assert e.value.field == field
    assert fragment in e.value.message
    assert str(path) in str(e.value)


def test_malformed_toml_has_line(tmp_path):
    path = _write(tmp_path, "[rig]\nJ_m = 1e-6\nK_C = = 2\n")
    with pytest.raises(ParameterError) as e:
        load_parameter_file(path)
    assert "line 3" in str(e.value) and str(path) in str(e.value)


def test_missing_file_and_preset(tmp_path):
    with pytest.raises(ParameterError, match="file not found"):
        load_parameter_file(tmp_path / "nope.toml")
    with pytest.raises(ParameterError, match="no preset named"):
        load_preset("nope")


def test_missing_section_is_named():
    ps = load_preset("axis-b")
    with pytest.raises(ParameterError) as e:
        _ = ps.arm
    assert e.value.field == "arm" and "rig" in e.value.hint


def test_write_is_atomic_on_failure(tmp_path, monkeypatch):
    ps = load_preset("axis-b")
    target = tmp_path / "out.toml"
    target.write_text("old", encoding="utf-8")

    def boom(self):
        raise RuntimeError("disk full")

    monkeypatch.setattr(ParameterSet, "to_toml", boom)
    with pytest.raises(RuntimeError):
        ps.write(target)
    assert target.read_text(encoding="utf-8") == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.toml"]  # no temp file left
