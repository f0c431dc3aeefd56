"""The streamed log reader (numpy's C reader on plain blocks) against its line-by-line twin:
the same values bit for bit, the same line numbers, the same located errors, on the bundled
logs and on synthetic ones cut into many small blocks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from servoforge.identify import logs as logs_mod
from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.models.errors import InputError

ROOT = Path(__file__).resolve().parents[1] / "examples"


def _same(a, b) -> None:
    assert a.signals.keys() == b.signals.keys()
    np.testing.assert_array_equal(a.t, b.t)  # exact: both convert with correct rounding
    for k in a.signals:
        np.testing.assert_array_equal(a.signals[k], b.signals[k])
    np.testing.assert_array_equal(a.lines, b.lines)
    assert (a.skipped, a.header_line, a.units, a.resolution) == (
        b.skipped,
        b.header_line,
        b.units,
        b.resolution,
    )


@pytest.mark.parametrize("example", ["axis-b-virtual", "screw-drives-tro2021"])
def test_fast_reader_equals_line_by_line_on_bundled_logs(example):
    m = load_manifest(ROOT / example / "manifest.toml")
    entries = m.logs[:: max(1, len(m.logs) // 12)]  # a spread of kinds and formats
    for e in entries:
        _same(read_log(e, fast=True), read_log(e, fast=False))


MANIFEST = """\
[rig.r]
J_m = 1e-6
K_C = 0.01
counts_per_rev = 65536
rated_torque = 0.1

[format.f]
delimiter = ";"
units_row = true
decimal = "{decimal}"
[format.f.columns]
time = {{ name = "Time", unit = "ms" }}
position = {{ name = "Pos", unit = "counts" }}
torque = {{ name = "Torque", unit = "%" }}

[[log]]
files = "log.csv"
kind = "{kind}"
rig = "r"
format = "f"
{skip}
"""


def _write(
    tmp_path: Path, rows: list[str], *, decimal=".", skip="", eol="\n", kind="sine_torque"
) -> Path:
    (tmp_path / "log.csv").write_bytes(
        eol.join(["Export", "Time;Pos;Torque", "ms;counts;%", *rows, ""]).encode()
    )
    m = tmp_path / "m.toml"
    m.write_text(MANIFEST.format(decimal=decimal, skip=skip, kind=kind))
    return m


def _rows(n: int = 3000, dec: str = ".") -> list[str]:
    t = np.arange(n) * 1.0
    pos = np.round(200 * np.sin(2 * np.pi * 2 * t / 1000)).astype(int)
    tq = np.round(100 * np.sin(2 * np.pi * 2 * t / 1000) + 3 * np.cos(t)) / 10
    return [f"{a:.3f};{b};{c:.1f}".replace(".", dec) for a, b, c in zip(t, pos, tq, strict=True)]


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(logs_mod, "_BLOCK", 97)  # many blocks, cut mid-line


def _both(m: Path):
    e = load_manifest(m).logs[0]
    return read_log(e, fast=True), read_log(e, fast=False)


def test_blocks_with_blank_skipped_crlf_and_decimal_comma(tmp_path, small_blocks):
    rows = _rows(dec=",")
    rows[500] = ""  # a blank line: not a data row
    rows[1200] = "   "
    # constant_speed: no regular sampling needed, so skipped rows may leave gaps
    m = _write(
        tmp_path,
        rows,
        decimal=",",
        skip="skip_rows = [7, 2500]",
        eol="\r\n",
        kind="constant_speed",
    )
    fast, slow = _both(m)
    _same(fast, slow)
    assert fast.skipped == 2 and fast.t.size == 3000 - 2 - 2
    assert fast.lines[0] == 4 and fast.lines[-1] == 3003  # the last row is file line 3003
    k = int(np.searchsorted(fast.t, 0.5))  # 500 ms: the first sample after the blank line
    assert fast.lines[k] == 4 + 501


@pytest.mark.parametrize(
    ("bad", "words"),
    [
        ("2171.000;12;x7", ("text 'x7' in numeric column torque", "column 3 (Torque)")),
        ("2171.000;12;nan", ("nan in column torque",)),
        ("2171.000;12", ("row has 2 fields",)),
        ("2171.000;12;1.0;9", ("row has 4 fields, the header has 3",)),
    ],
)
def test_same_located_error_deep_in_the_file(tmp_path, small_blocks, bad, words):
    rows = _rows()
    rows[2171] = bad
    m = _write(tmp_path, rows)
    e = load_manifest(m).logs[0]
    msgs = []
    for fast in (True, False):
        with pytest.raises(InputError) as exc:
            read_log(e, fast=fast)
        assert exc.value.line == 2171 + 4  # three head lines, rows from line 4
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]
    for w in words:
        assert w in msgs[0]


def test_time_step_error_line_after_blocks(tmp_path, small_blocks):
    rows = _rows()
    rows[1717] = rows[1716]  # a repeated row
    m = _write(tmp_path, rows)
    with pytest.raises(InputError, match="time not strictly increasing") as exc:
        read_log(load_manifest(m).logs[0])
    assert exc.value.line == 1717 + 4 and exc.value.column == 1


def test_plain_blocks_take_the_c_reader(tmp_path, small_blocks, monkeypatch):
    m = _write(tmp_path, _rows())
    e = load_manifest(m).logs[0]
    ref = read_log(e, fast=False)

    def refuse(*a, **k):
        raise AssertionError("a plain block went line by line")

    # the head's remainder (the first block) and every later block are plain rows
    monkeypatch.setattr(logs_mod, "_slow_block", refuse)
    _same(read_log(e, fast=True), ref)


def test_filters_in_blocks_equal_one_pass(monkeypatch):
    from scipy.signal import lfilter

    from servoforge.identify import filters

    monkeypatch.setattr(filters, "_BLOCK", 1000)  # many blocks with the state carried over
    x = np.random.default_rng(3).normal(size=10_007)
    a = filters._coef(1e-3, 0.01)
    f_ref = lfilter([1 - a], [1, -a], x, zi=[a * x[0]])[0]
    b_ref = lfilter([1 - a], [1, -a], x[::-1], zi=[a * x[-1]])[0][::-1]
    # exact: the same recursion, only cut into calls
    np.testing.assert_array_equal(filters.forward_pass(x, 1e-3, 0.01), f_ref)
    np.testing.assert_array_equal(filters.backward_pass(x, 1e-3, 0.01), b_ref)
    np.testing.assert_array_equal(filters.fb_average(x, 1e-3, 0.01), 0.5 * (f_ref + b_ref))
    t = np.cumsum(np.full(x.size, 1e-3))
    v = filters.backward_difference(t, x)
    np.testing.assert_array_equal(v[1:], np.diff(x) / np.diff(t))
