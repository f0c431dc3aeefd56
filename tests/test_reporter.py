"""The one progress/warning reporter (``servoforge.models.reporter``): ``--quiet`` silences
progress lines, never a warning; warnings go to stderr as ``warning: ...`` and into the report."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from servoforge.cli import main
from servoforge.models.reporter import Reporter, warn

VIRTUAL = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"


def test_reporter_quiet_hides_progress_not_warnings(capsys):
    loud, quiet = Reporter(False), Reporter(True)
    for r in (loud, quiet):
        r.progress("step 1")
        r("step 2")  # a Reporter is the library's progress callable
        r.warning("no J_m")
    out, err = capsys.readouterr()
    assert out == ""  # stdout is the result, never progress
    assert err.splitlines() == ["  ... step 1", "  ... step 2", *["warning: no J_m"] * 2]
    assert quiet.warnings == loud.warnings == ["no J_m"]


def test_warn_through_a_plain_progress_callable():
    msgs: list[str] = []
    warn(msgs.append, "skipped x.csv")
    warn(None, "nobody listens")  # no callable: nothing, no error
    assert msgs == ["WARNING: skipped x.csv"]
    rep = Reporter(True)
    warn(rep, "skipped y.csv")
    assert rep.warnings == ["skipped y.csv"]


def test_identify_quiet_still_prints_the_nls_warning(screw_subset, tmp_path, capsys):
    # constant-speed logs on a rig without J_m: the NLS cannot run, the procedure's result
    # stands and a warning says why (the pipeline's warning, formerly on stdout only)
    speeds = ["2", "10", "20", "50", "100", "200", "n2", "n10", "n20", "n50", "n100", "n200"]
    man = screw_subset(tmp_path, [f"steady_state/0.096kg/{s}.csv" for s in speeds])
    out = tmp_path / "out"
    assert main(["identify", str(man), "--out", str(out), "--quiet", "--no-plots"]) == 0
    _, err = capsys.readouterr()
    (line,) = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert "NLS not fitted" in line and "J_m" in line
    assert "  ... " not in err  # --quiet: no progress lines
    rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert line.removeprefix("warning: ") in rep["warnings"]


def test_identify_quiet_still_prints_a_skipped_log(tmp_path, capsys):
    # a sine log whose position never moves (below one encoder count) is skipped by the
    # procedure: formerly a "WARNING:" progress line, so --quiet hid it
    v = tmp_path / "v"
    shutil.copytree(VIRTUAL, v)
    f = v / "sine" / "sine_2pct.csv"
    lines = f.read_text().splitlines(keepends=True)
    k = next(i for i, ln in enumerate(lines) if ln.startswith("ms;")) + 1
    flat = [re.sub(r"^([^;]*);[^;]*;", r"\1;0;", ln) for ln in lines[k:]]  # position := 0
    f.write_text("".join(lines[:k] + flat))
    out = tmp_path / "out"
    argv = ["identify", str(v / "manifest.toml"), "--out", str(out), "--method", "procedure"]
    assert main([*argv, "--no-plots", "--quiet"]) == 0
    _, err = capsys.readouterr()
    warnings = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert len(warnings) == 1 and "skipped sine/sine_2pct.csv" in warnings[0]
    assert "  ... " not in err
    rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert [d["file"] for d in rep["skipped_logs"]] == ["sine/sine_2pct.csv"]


def test_check_quiet_and_json_print_no_progress(capsys):
    assert main(["check", "--only", "lugre.steady-1rad"]) == 0
    assert "  ... " in capsys.readouterr().err
    for flag in ("--quiet", "--json"):
        assert main(["check", "--only", "lugre.steady-1rad", flag]) == 0
        assert capsys.readouterr().err == ""
