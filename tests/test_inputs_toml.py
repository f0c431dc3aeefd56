"""The one TOML validator (``servoforge.models.tomlcheck``) behind the four TOML readers: a
syntax error, an unknown table and an unknown key are located at the line and column where
they are written, in the manifest, the parameter set, the fleet file and the robot file."""

from __future__ import annotations

from pathlib import Path

import pytest

from servoforge.identify.fleet import load_fleet
from servoforge.identify.manifest import load_manifest
from servoforge.models.errors import InputError
from servoforge.models.paramset import load_parameter_file
from servoforge.models.robot import load_robot
from servoforge.models.tomlcheck import TomlDoc

READERS = {
    "manifest": load_manifest,
    "params": load_parameter_file,
    "fleet": load_fleet,
    "robot": load_robot,
}


def _refusal(reader: str, tmp_path: Path, text: str) -> InputError:
    p = tmp_path / f"{reader}.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as exc:
        READERS[reader](p)
    assert Path(exc.value.path) == p
    return exc.value


@pytest.mark.parametrize("reader", list(READERS))
def test_a_syntax_error_has_its_line_and_column(reader, tmp_path):
    # line 3, the second '=' at column 7 (tomllib counts from 1)
    e = _refusal(reader, tmp_path, "# a comment\n\nkey = = 2\n")
    assert "malformed TOML" in e.message
    assert (e.line, e.column) == (3, 7)


@pytest.mark.parametrize("reader", list(READERS))
def test_an_unknown_table_is_located_at_its_header(reader, tmp_path):
    e = _refusal(reader, tmp_path, "# first\n\n  [bogus]\nx = 1\n")
    assert "bogus" in e.message or e.field == "bogus"
    assert (e.line, e.column) == (3, 4)


def test_unknown_keys_point_at_the_key_in_its_table(tmp_path):
    # the same key name in two tables: the error points into the table concerned
    e = _refusal("params", tmp_path, '[meta]\nname = "x"\n[rig]\nJ_m = 1e-6\nK_C = 0\n  zz = 1\n')
    assert (e.line, e.column, e.field) == (6, 3, "rig.zz")
    (tmp_path / "m.toml").write_text("")
    entry = '[[entry]]\nrobot = "A"\njoint = "J{}"\ndrive = "d"\n'
    entry += 'date = 2026-01-01\nmanifest = "m.toml"\n'
    # entry 2 starts at line 9 (two head lines, six lines of entry 1); its colour is line 15
    fleet = '[fleet]\nname = "f"\n' + entry.format(1) + entry.format(2) + "   colour = 1\n"
    e = _refusal("fleet", tmp_path, fleet)
    assert (e.line, e.column, e.field) == (15, 4, "entry.colour")
    assert "entry 2" in e.message


def test_locator_scopes():
    text = (
        "top = 1\n"  # 1
        "[a]\n"  # 2
        "k = 1\n"  # 3
        "[a.sub]\n"  # 4
        "k2 = 2\n"  # 5
        "[[row]]\n"  # 6
        "k = 3\n"  # 7
        "[[row]]\n"  # 8
        "# k mentioned\n"  # 9
        "[ b . c ]\n"  # 10
    )
    doc = TomlDoc(None, text)
    assert doc.locate("a", "k") == (3, 1)
    assert doc.locate("a", "k2") == (5, 1)  # a sub-table belongs to its table
    assert doc.locate("row", "k", nth=0) == (7, 1)
    assert doc.locate("row", "k", nth=1) == (8, None)  # not assigned there: its header
    assert doc.locate("row", "k", nth=1, mention=True) == (9, 3)
    assert doc.locate("b.c") == (10, None)  # blanks around the dot
    assert doc.locate(None, "top") == (1, 1)
    assert doc.locate("nope", "zzz") == (None, None)
    assert doc.number(2, field="a.k", table="a") == 2.0
    with pytest.raises(InputError, match=r"must be in \[0, 1\]") as exc:
        doc.number(3, field="a.k", table="a", lo=0, hi=1)
    assert exc.value.line == 3
    with pytest.raises(InputError, match="finite number"):
        doc.number(True, field="a.k", table="a")


def test_a_fleet_table_of_the_wrong_type_is_refused(tmp_path):
    e = _refusal("fleet", tmp_path, "# x\nfleet = 3\n")
    assert "must be a table" in e.message and (e.line, e.column) == (2, 1)
    e = _refusal("fleet", tmp_path, '[fleet]\nname = "f"\n\nentry = 5\n')
    assert e.field == "fleet.entry" and e.line == 4  # a key of [fleet], not the entry list
