"""The one JSON policy (``servoforge.models.jsonio``): every ``--json`` output and every JSON
file servoforge writes parses with a strict parser (no ``NaN``/``Infinity`` tokens), and a
non-finite number is ``null``, never a string."""

from __future__ import annotations

import datetime as dt
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from servoforge.checks import Row
from servoforge.cli import main
from servoforge.commands import check as check_cmd
from servoforge.models import jsonio
from servoforge.models.paramset import preset_path


def _reject(token: str):
    raise ValueError(f"non-standard JSON token {token!r}")


def strict_loads(text: str):
    """``json.loads`` that refuses NaN, Infinity and -Infinity (RFC 8259 has none of them)."""
    return json.loads(text, parse_constant=_reject)


def _walk(v):
    """Every leaf of a parsed JSON value."""
    if isinstance(v, dict):
        for x in v.values():
            yield from _walk(x)
    elif isinstance(v, list):
        for x in v:
            yield from _walk(x)
    else:
        yield v


def _no_nan_strings(v) -> None:
    """The old check-row policy wrote non-finite numbers as the strings "nan"/"inf"."""
    bad = {"nan", "inf", "-inf", "NaN", "Infinity", "-Infinity"}
    assert not [x for x in _walk(v) if isinstance(x, str) and x in bad]


# ---------------------------------------------------------------- the function itself


def test_strict_parser_rejects_what_python_json_writes_by_default():
    # the oracle of this file: if strict_loads accepted NaN, every test below could not fail
    with pytest.raises(ValueError, match="NaN"):
        strict_loads(json.dumps({"x": math.nan}))
    with pytest.raises(ValueError, match="Infinity"):
        strict_loads(json.dumps([-math.inf]))


def test_old_default_str_policy_wrote_invalid_json():
    # the fleet report's old writer: default=str never sees a float, so NaN went out bare
    old = json.dumps({"t": np.float64("nan"), "d": dt.date(2026, 1, 15)}, default=str)
    with pytest.raises(ValueError, match="NaN"):
        strict_loads(old)
    new = strict_loads(jsonio.dumps({"t": np.float64("nan"), "d": dt.date(2026, 1, 15)}))
    assert new == {"t": None, "d": "2026-01-15"}


def test_non_finite_and_numpy_map_as_specified():
    obj = {
        "nan": math.nan,
        "inf": math.inf,
        "-inf": -math.inf,
        "f64": np.float64(0.1),
        "f32_nan": np.float32("nan"),
        "i": np.int64(3),
        "b": np.bool_(True),
        "arr": np.array([[1.0, np.nan], [np.inf, 2.0]]),
        "tuple": (1, 2.5),
        "path": Path("a") / "b.csv",
        np.int32(7): "numpy key",
        "nested": [{"x": np.array([-np.inf])}],
        "ok": [None, "s", 1, 1.5, False],
    }
    out = strict_loads(jsonio.dumps(obj, indent=1))
    assert out == {
        "nan": None,
        "inf": None,
        "-inf": None,
        "f64": 0.1,  # float64 -> the same double: repr round-trip is exact
        "f32_nan": None,
        "i": 3,
        "b": True,
        "arr": [[1.0, None], [None, 2.0]],
        "tuple": [1, 2.5],
        "path": str(Path("a") / "b.csv"),
        "7": "numpy key",
        "nested": [{"x": [None]}],
        "ok": [None, "s", 1, 1.5, False],
    }
    assert type(out["i"]) is int and type(out["b"]) is bool
    assert type(jsonio.jsonable(np.float64(0.5))) is float


@pytest.mark.parametrize("bad", [{1, 2}, 1 + 2j, np.complex128(1j), object(), {(1, 2): 3}])
def test_what_json_cannot_hold_is_an_error_not_a_string(bad):
    with pytest.raises(TypeError):
        jsonio.dumps({"v": bad})


def test_write_json_is_strict_and_atomic(tmp_path):
    p = tmp_path / "r.json"
    jsonio.write_json(p, {"x": np.float64("inf")})
    assert strict_loads(p.read_text(encoding="utf-8")) == {"x": None}
    p.write_text("keep", encoding="utf-8")
    with pytest.raises(TypeError):
        jsonio.write_json(p, {"x": {1, 2}})
    assert p.read_text(encoding="utf-8") == "keep"  # nothing half-written
    assert [q.name for q in tmp_path.iterdir()] == ["r.json"]


# ---------------------------------------------------------------- every --json option


@pytest.mark.parametrize(
    "argv",
    [
        ["check", "--only", "lugre.breakaway*", "--json"],
        ["design", "--json"],
        ["simulate", "lugre-demo", "--json"],
        ["simulate", "verify", "--json"],
        ["simulate", "mfc", "--json", "--case", "nominal"],  # ~2 s
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_every_json_option_is_strict_json(argv, capsys):
    assert main(argv) == 0
    out = strict_loads(capsys.readouterr().out)
    _no_nan_strings(out)


def test_design_json_writes_an_unlimited_torque_as_null(tmp_path, capsys):
    # without [drive_*] sections T_max is inf: null, not Infinity
    text = preset_path("thesis-2link").read_text(encoding="utf-8")
    tables = re.split(r"(?m)^(?=\[)", text)
    p = tmp_path / "no_drive.toml"
    p.write_text("".join(t for t in tables if not t.startswith("[drive_")), encoding="utf-8")
    assert main(["design", "--params", str(p), "--json"]) == 0
    out = strict_loads(capsys.readouterr().out)
    assert out["L"]["T_max"] is None and out["U"]["T_max"] is None


def test_check_json_writes_a_non_finite_value_as_null(monkeypatch, capsys):
    # a non-finite value is null in the output (the one JSON policy), never a "nan" string
    row = Row("x.y", "Eq. 0", "a statement", math.inf, math.nan, "rtol 0", "NOTE")
    monkeypatch.setattr(check_cmd, "run_checks", lambda only, progress: [row])
    main(["check", "--json"])
    (r,) = strict_loads(capsys.readouterr().out)
    assert r["expected"] is None and r["value"] is None and r["id"] == "x.y"


def test_validate_json_is_strict(screw_subset, tmp_path, capsys):
    man = screw_subset(tmp_path, ["steady_state/0.096kg/50.csv", "start_stop/50.csv"])
    p = tmp_path / "p.toml"
    p.write_text("[classical_driveNo1]\nTc = 2.1e-3\nTs = 2.7e-3\nsigma2 = 4.9e-5\nvs = 4.5\n")
    argv = ["validate", str(man), "--params", str(p), "--inertia", "1e-6", "--json"]
    assert main(argv) == 0
    _no_nan_strings(strict_loads(capsys.readouterr().out))


# ---------------------------------------------------------------- every written JSON file


def _strict_files(d: Path) -> list[str]:
    names = []
    for p in sorted(d.rglob("*")):
        if p.is_file() and (p.suffix == ".json" or p.name == ".servoforge-files"):
            _no_nan_strings(strict_loads(p.read_text(encoding="utf-8")))
            names.append(p.relative_to(d).as_posix())
    return names


def test_identify_out_json_is_strict(screw_subset, tmp_path):
    speeds = ["2", "10", "20", "50", "100", "200", "n2", "n10", "n20", "n50", "n100", "n200"]
    man = screw_subset(tmp_path, [f"steady_state/0.096kg/{s}.csv" for s in speeds])
    out = tmp_path / "out"
    assert main(["identify", str(man), "--out", str(out), "--quiet", "--no-plots"]) == 0
    assert {"report.json", ".servoforge-files"} <= set(_strict_files(out))


def test_simulate_rig_out_json_is_strict(tmp_path):
    out = tmp_path / "rig"
    assert main(["simulate", "rig", "--preset", "axis-b", "--out", str(out), "--quiet"]) == 0
    assert _strict_files(out) == [".servoforge-files"]  # the rig writes CSV and TOML otherwise


def test_codegen_out_verification_json_is_strict(tmp_path):
    out = tmp_path / "ctrl"
    assert main(["codegen", "--quiet", "--out", str(out)]) == 0  # verified: ~9 s
    assert {"verification.json", ".servoforge-files"} <= set(_strict_files(out))
    m = strict_loads((out / "verification.json").read_text(encoding="utf-8"))
    assert m["verified"] is True


def test_fleet_report_json_is_strict(tmp_path):
    from servoforge.identify.fleet import load_fleet, run_fleet, write_fleet
    from servoforge.identify.fleet_sim import make_virtual_fleet

    dates = (dt.date(2026, 1, 15), dt.date(2026, 4, 15))
    truth = make_virtual_fleet(tmp_path / "f", n_joints=3, dates=dates, changed={}, seed=3)
    fr = run_fleet(load_fleet(truth.fleet_file), jobs=1)
    out = tmp_path / "out"
    out.mkdir()
    write_fleet(fr, out, plots=False)
    rep = strict_loads((out / "fleet_report.json").read_text(encoding="utf-8"))
    assert rep["entries"] == 6
