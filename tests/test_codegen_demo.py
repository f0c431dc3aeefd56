"""``servoforge demo``: the whole path end to end on bundled data (about 25 s)."""

from __future__ import annotations

import json

from servoforge.cli import main


def test_demo_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "report:" in printed.out and "[6/6] sil" in printed.err
    report = (out / "report.md").read_text()
    for fig in ("interp.png", "codegen/sil.png", "identify/"):
        assert fig in report
    assert (out / "interp.png").stat().st_size > 10_000
    s = json.loads((out / "summary.json").read_text())
    # the wall time is benchmarks/bench_demo.py's (budget 180 s); here only its bookkeeping
    assert [st[0] for st in s["stages"]] == [
        "check", "identify", "design", "interp", "codegen", "sil"
    ]  # fmt: skip
    assert 0 < sum(st[1] for st in s["stages"]) <= s["total_s"]
    sil = s["codegen"]["sil_nominal"]
    assert sil["double_rel"] <= 1e-9 and sil["load_angle_diff"] <= 1e-4
    assert s["codegen"]["friction"] and s["codegen"]["precision"] == "single"
    assert s["codegen"]["verified"] is True  # the gate passed (a failure exits 3)
    assert "VERIFIED: all" in (out / "codegen" / "README.md").read_text().splitlines()[0]
