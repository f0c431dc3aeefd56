"""The CSV core (``servoforge.models.csvcore``) shared by the points reader
(``design.interp_io``) and the log reader (``identify.logs``): the same cell, header and row
rules in both, every refusal at its file, line and column."""

from __future__ import annotations

from pathlib import Path

import pytest

from servoforge.design.interp_io import read_points
from servoforge.models import csvcore
from servoforge.models.errors import InputError


def test_fields_are_stripped_and_unquoted():
    assert csvcore.split_fields(' "a" ; b ;"c;"', ";") == ["a", "b", '"c', '"']
    assert csvcore.split_fields("1;2;;;\r\n", ";", strip_trailing=";") == ["1", "2"]
    rows = csvcore.numbered_rows("# note\n\ntime,x\n,,\n0,1\n")
    assert rows == [(3, ["time", "x"]), (5, ["0", "1"])]  # comments, blank and empty skipped


@pytest.mark.parametrize(
    ("cell", "decimal", "want"),
    [("1.5", ".", 1.5), (" -2e-3 ", ".", -2e-3), ("0,25", ",", 0.25)],
)
def test_cell_values(cell, decimal, want):
    got = csvcore.cell_value(cell, name="x", path="f", line=2, column=1, decimal=decimal)
    assert got == want  # one correctly rounded decimal conversion: exact


@pytest.mark.parametrize(
    ("cell", "words"),
    [("x7", "text 'x7' in numeric column j1"), ("nan", "nan in column j1 is not a finite"),
     ("-inf", "-inf in column j1 is not a finite")],
)  # fmt: skip
def test_bad_cells_are_located(cell, words):
    with pytest.raises(InputError, match=words) as exc:
        csvcore.cell_value(cell, name="j1", path="f.csv", line=7, column="2 (j1)")
    assert (exc.value.line, exc.value.column) == (7, "2 (j1)")


def test_header_and_width_rules():
    with pytest.raises(InputError, match="duplicate column 'b' \\(columns 2, 3\\)") as exc:
        csvcore.check_header(["a", "b", "b"], path="f", line=4)
    assert exc.value.column == 3
    with pytest.raises(InputError, match="empty column name") as exc:
        csvcore.check_header(["a", ""], path="f", line=4)
    assert exc.value.column == 2
    hdr = ["t", "x", "y"]
    with pytest.raises(InputError, match="row has 2 fields, the header has 3") as exc:
        csvcore.check_width(["1", "2"], hdr, path="f", line=9)
    assert exc.value.column == "y"  # the first missing column
    with pytest.raises(InputError, match="row has 4 fields, the header has 3") as exc:
        csvcore.check_width(["1", "2", "3", "4"], hdr, path="f", line=9)
    assert exc.value.column == 4
    csvcore.check_width(["1", "2", "3", ""], hdr, path="f", line=9, allow_empty_extra=True)
    with pytest.raises(InputError, match="declared columns need 3"):
        csvcore.check_width(["1", "2"], hdr, path="f", line=9, need=3)


def test_find_header_skips_a_metadata_block():
    lines = ["Recorder export", "Date;today", "Time;Pos;Torque", "ms;counts;%"]

    def split(ln):
        return csvcore.split_fields(ln, ";")

    assert csvcore.find_header(lines, split, ["Time", "Pos"], ["Time", "Pos"], path="f") == (
        2,
        ["Time", "Pos", "Torque"],
    )
    with pytest.raises(InputError, match="missing column\\(s\\) 'Speed'") as exc:
        csvcore.find_header(lines, split, ["Time", "Speed"], ["Time", "Speed"], path="f")
    assert exc.value.line == 3  # the closest header
    with pytest.raises(InputError, match="no header row found") as exc:
        csvcore.find_header(lines, split, ["Zeit"], ["Zeit"], path="f")
    assert exc.value.line == 1
    assert csvcore.norm_unit(" N*m ") == "nm" and csvcore.norm_unit("°") == "°"


def test_points_file_uses_the_core_rules(tmp_path: Path):
    f = tmp_path / "p.csv"
    f.write_text('"time","x"\n0,0\n0.002,1\n', encoding="utf-8")  # quoted header names
    assert read_points(f).names == ["x"]
    f.write_text("time,x,x\n0,0,0\n0.002,1,1\n", encoding="utf-8")
    with pytest.raises(InputError, match="duplicate column 'x'") as exc:
        read_points(f)
    assert (exc.value.line, exc.value.column) == (1, 3)
    f.write_text("time,x\n0,0\n0.002,oops\n", encoding="utf-8")
    with pytest.raises(InputError, match="text 'oops' in numeric column x") as exc:
        read_points(f)
    assert (exc.value.line, exc.value.column) == (3, "x")
