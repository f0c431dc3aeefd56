"""Every bad input of issue 5 is refused with file, line, column and a hint; exit 2; nothing
written. Fixtures are generated in tmp_path from one good log by a single edit each."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from servoforge.cli import main
from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.models.errors import InputError

RIG = """
[rig.fixed]
J_m = 1.66e-6
K_C = 0.0192
rated_torque = 0.095
counts_per_rev = 65536
"""

DRIVE = """
[format.drive]
delimiter = ";"
units_row = true
[format.drive.columns]
time = { name = "Time", unit = "ms" }
position = { name = "Pos", unit = "counts" }
torque = { name = "Torque", unit = "%", limit = 300 }
"""


def _sine_rows(n=200, dt_ms=1.0, amp_pct=10.0):
    """A plausible sine-torque log: torque in %, position in counts following it."""
    rng = np.random.default_rng(5)
    rows = []
    for k in range(n):
        t = k * dt_ms
        tq = amp_pct * math.sin(2 * math.pi * 2.0 * t / 1000) + 0.2 * rng.standard_normal()
        pos = round(20 * math.sin(2 * math.pi * 2.0 * t / 1000))
        rows.append([f"{t:.3f}", str(pos), f"{tq:.1f}"])
    return rows


def _write(
    tmp_path,
    rows,
    *,
    header="Time;Pos;Torque",
    units="ms;counts;%",
    pre=(),
    kind="sine_torque",
    extra_log="",
    fmt=DRIVE,
):
    lines = list(pre) + [header] + ([units] if units is not None else [])
    lines += [";".join(r) for r in rows]
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    man = tmp_path / "manifest.toml"
    man.write_text(
        RIG
        + fmt
        + textwrap.dedent(
            f"""
            [[log]]
            files = ["log.csv"]
            kind = "{kind}"
            rig = "fixed"
            format = "drive"
            {extra_log}
            """
        )
    )
    return man


def _read(man):
    m = load_manifest(man)
    return [read_log(e) for e in m.logs]


def _refused(man, tmp_path, capsys, *, line=None, column=None, words=()):
    """The error as raised by the library and as printed by the CLI (exit 2, no output)."""
    with pytest.raises(InputError) as exc:
        _read(man)
    err = exc.value
    if line is not None:
        assert err.line == line, str(err)
    if column is not None:
        assert str(err.column).startswith(str(column)), str(err)
    for w in words:
        assert w in str(err), str(err)
    assert err.hint, "every refusal says what to do"
    out = tmp_path / "out"
    assert main(["identify", str(man), "--out", str(out), "--quiet", "--no-plots"]) == 2
    assert not out.exists(), "nothing may be written on error"
    assert "log.csv" in capsys.readouterr().err or "manifest" in str(err)
    return err


def test_good_log_reads(tmp_path):
    logs = _read(_write(tmp_path, _sine_rows(), pre=["Recorder;x", "Rate;1 ms"]))
    lg = logs[0]
    assert lg.header_line == 3  # found by names below a 2-line metadata block
    q = 2 * math.pi / 65536
    # counts -> rad and % -> N m exactly (conversion factors, no rounding beyond float)
    np.testing.assert_allclose(lg.resolution["position"], q, rtol=1e-15, atol=0)
    assert lg.t[1] == pytest.approx(1e-3, rel=1e-12)  # ms -> s


def test_missing_column(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows(), header="Time;Position;Torque")
    _refused(man, tmp_path, capsys, line=1, words=("missing column", "Pos"))


def test_duplicate_column(tmp_path, capsys):
    rows = [r + [r[1]] for r in _sine_rows()]
    man = _write(tmp_path, rows, header="Time;Pos;Torque;Pos", units="ms;counts;%;counts")
    _refused(man, tmp_path, capsys, line=1, column=4, words=("duplicate column",))


def test_undeclared_column(tmp_path, capsys):
    rows = [r + ["1"] for r in _sine_rows()]
    man = _write(tmp_path, rows, header="Time;Pos;Torque;Status", units="ms;counts;%;-")
    _refused(man, tmp_path, capsys, line=1, column=4, words=("undeclared column", "Status"))


def test_text_in_numeric_column(tmp_path, capsys):
    rows = _sine_rows()
    rows[9][2] = "12.0,,was 3"
    man = _write(tmp_path, rows)
    # header line 1, units line 2, data row 10 is file line 12
    _refused(man, tmp_path, capsys, line=12, column=3, words=("text", "numeric", "skip_rows"))


@pytest.mark.parametrize("bad", ["nan", "inf", "-Inf"])
def test_nan_inf(tmp_path, capsys, bad):
    rows = _sine_rows()
    rows[4][1] = bad
    man = _write(tmp_path, rows)
    _refused(man, tmp_path, capsys, line=7, column=2, words=("NaN/Inf",))


def test_declared_skip_rows_are_skipped_and_counted(tmp_path):
    rows = _sine_rows()
    rows[0][2] = "-1200,,was -8.9"
    man = _write(tmp_path, rows, extra_log="skip_rows = [1]")
    (lg,) = _read(man)
    assert lg.skipped == 1 and len(lg.t) == len(rows) - 1


def test_time_not_increasing(tmp_path, capsys):
    rows = _sine_rows()
    rows[50][0] = rows[49][0]
    man = _write(tmp_path, rows)
    _refused(man, tmp_path, capsys, line=53, column=1, words=("not strictly increasing",))


def test_irregular_sampling(tmp_path, capsys):
    rows = _sine_rows()
    for r in rows[100:]:
        r[0] = f"{float(r[0]) + 0.3:.3f}"  # one period of 1.3 ms among 1 ms ones
    man = _write(tmp_path, rows)
    _refused(man, tmp_path, capsys, line=103, column=1, words=("irregular sampling",))


def test_irregular_sampling_allowed_for_constant_speed(tmp_path):
    rows = _sine_rows()
    for r in rows[100:]:
        r[0] = f"{float(r[0]) + 0.3:.3f}"
    # the map needs means only: the same jitter is accepted there
    (lg,) = _read(_write(tmp_path, rows, kind="constant_speed"))
    assert len(lg.t) == len(rows)


def test_too_short(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows(n=20))
    _refused(man, tmp_path, capsys, words=("too short", "20 samples"))


def test_constant_signal(tmp_path, capsys):
    rows = _sine_rows()
    for r in rows:
        r[2] = "0.0"
    man = _write(tmp_path, rows)
    _refused(man, tmp_path, capsys, column=3, words=("constant",))


def test_saturated_at_declared_limit(tmp_path, capsys):
    rows = _sine_rows()
    rows[30][2] = "300.0"
    man = _write(tmp_path, rows)
    _refused(man, tmp_path, capsys, line=33, column=3, words=("saturated",))


def test_saturated_flat_top(tmp_path, capsys):
    rows = _sine_rows()
    for r in rows[40:60]:
        r[2] = "11.5"  # clipped: 20 samples at the extreme
    man = _write(tmp_path, rows)
    _refused(man, tmp_path, capsys, line=43, column=3, words=("saturated",))


def test_unknown_unit(tmp_path, capsys):
    man = _write(
        tmp_path, _sine_rows(), units="ms;furlongs;%", fmt=DRIVE.replace(', unit = "counts"', "")
    )
    _refused(man, tmp_path, capsys, line=2, column=2, words=("unknown unit", "furlongs"))


def test_units_row_disagrees_with_manifest(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows(), units="s;counts;%")
    _refused(man, tmp_path, capsys, line=2, column=1, words=("units row says",))


def test_sine_without_motion(tmp_path, capsys):
    rows = _sine_rows()
    for r in rows:
        r[1] = "0" if float(r[0]) < 100 else "1"  # never more than one count
    man = _write(tmp_path, rows)
    m = load_manifest(man)
    from servoforge.identify.procedure import sigma0_hysteresis

    with pytest.raises(InputError, match="below the encoder resolution") as exc:
        sigma0_hysteresis(read_log(m.logs[0]))
    assert exc.value.path is not None and exc.value.line is not None
    assert main(["identify", str(man), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


def test_position_control_without_sliding(tmp_path, capsys):
    rows = _sine_rows()  # a sub-millirad wiggle: no sliding part for the integral method
    man = _write(tmp_path, rows, kind="position_square_accel")
    assert main(["identify", str(man), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "without sliding" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_manifest_missing_file(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows())
    man.write_text(man.read_text().replace('["log.csv"]', '["nothere.csv"]'))
    err = _refused_manifest(man, tmp_path, capsys)
    assert "does not exist" in str(err) and err.line is not None


def test_manifest_unknown_kind(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows(), kind="sinus")
    err = _refused_manifest(man, tmp_path, capsys)
    assert "unknown experiment kind" in str(err) and "sine_torque" in err.hint


def test_manifest_pattern_matches_nothing(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows())
    man.write_text(man.read_text().replace('["log.csv"]', '["runs/*.csv"]'))
    err = _refused_manifest(man, tmp_path, capsys)
    assert "matches no file" in str(err)


def test_manifest_file_listed_twice(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows())
    text = man.read_text()
    man.write_text(text + text[text.index("[[log]]") :])
    err = _refused_manifest(man, tmp_path, capsys)
    assert "listed twice" in str(err)


def test_manifest_unknown_rig_and_malformed_toml(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows())
    man.write_text(man.read_text().replace('rig = "fixed"', 'rig = "other"'))
    assert "no rig configuration" in str(_refused_manifest(man, tmp_path, capsys))
    man.write_text("[rig.fixed\nJ_m = 1")
    assert "malformed TOML" in str(_refused_manifest(man, tmp_path, capsys))


def _refused_manifest(man, tmp_path, capsys):
    with pytest.raises(InputError) as exc:
        load_manifest(man)
    assert exc.value.path == man
    out = tmp_path / "out"
    assert main(["identify", str(man), "--out", str(out), "--quiet"]) == 2
    assert not out.exists()
    assert "error" in capsys.readouterr().err
    return exc.value


def test_constant_speed_without_motion(tmp_path, capsys):
    rows = _sine_rows()
    for r in rows:
        r[1] = "7"  # the encoder never moves: no velocity to put on the map
    fmt = DRIVE
    man = _write(tmp_path, rows, kind="constant_speed", fmt=fmt)
    with pytest.raises(InputError, match="constant"):
        _read(man)  # a constant position is refused when read
    assert main(["identify", str(man), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


def test_step_log_without_a_step(tmp_path):
    from servoforge.identify.procedure import sigma1_step

    man = _write(tmp_path, _sine_rows(n=1000), kind="step_torque")  # two periods of a sine
    (lg,) = _read(man)
    with pytest.raises(InputError, match="no torque step") as exc:
        sigma1_step(lg, sigma2=3.79e-4)
    assert exc.value.path == lg.path and exc.value.hint


def test_step_without_a_sigma2_source(tmp_path, capsys):
    # Eq. 4.36 needs sigma_2 from step (1) or (2): a manifest of step logs alone is refused
    man = _write(tmp_path, _sine_rows(), kind="step_torque")
    assert main(["identify", str(man), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "sigma_2" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_counts_without_encoder_resolution(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows())
    man.write_text(man.read_text().replace("counts_per_rev = 65536\n", ""))
    _refused(man, tmp_path, capsys, line=1, column=2, words=("counts_per_rev",))


def test_out_directory_with_unrelated_files_is_not_replaced(tmp_path, capsys):
    man = _write(tmp_path, _sine_rows())
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert main(["identify", str(man), "--out", str(out), "--quiet"]) == 2
    assert "not a servoforge result set" in capsys.readouterr().err
    assert (out / "thesis.tex").read_text() == "precious"
    assert main(["simulate", "rig", "--out", str(out), "--quiet"]) == 2
    assert (out / "thesis.tex").read_text() == "precious"


def test_decimal_comma_needs_another_delimiter(tmp_path, capsys):
    man = _write(
        tmp_path,
        _sine_rows(),
        fmt=DRIVE.replace('delimiter = ";"', 'delimiter = ","\ndecimal = ","'),
    )
    err = _refused_manifest(man, tmp_path, capsys)
    assert "decimal separator" in str(err)
