"""The bundled examples end to end: the 114 real EPOS exports, the virtual axis-B rig, and the
CLI commands ``identify`` and ``simulate rig`` (through ``servoforge.cli.main``)."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from servoforge.cli import main
from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.identify.report import run_procedure
from servoforge.models.errors import InputError
from servoforge.models.paramset import load_parameter_file

EX = Path(__file__).resolve().parents[1] / "examples"
EPOS = EX / "screw-drives-tro2021" / "manifest.toml"
VIRTUAL = EX / "axis-b-virtual" / "manifest.toml"


@pytest.fixture(scope="module")
def epos_logs():
    m = load_manifest(EPOS)
    return m, [read_log(e) for e in m.logs]


def test_epos_manifest_reads_all_114_files(epos_logs):
    m, logs = epos_logs
    files = sorted((EPOS.parent / "experiments").rglob("*.csv"))
    assert len(files) == 114 and len(logs) == 114
    assert {lg.path.resolve() for lg in logs} == {f.resolve() for f in files}
    assert sum(lg.skipped for lg in logs) == 3  # the three hand-edited first rows
    for lg in logs:
        # independent reading of the metadata: the stated period is the logged one
        text = lg.path.read_text()
        period = float(re.search(r"Sampling period:;([0-9.]+)", text).group(1)) * 1e-3
        assert lg.dt == pytest.approx(period, rel=1e-3)  # ms printed with 3 decimals
        assert len(lg.t) == 500 - lg.skipped
    n2 = next(
        lg for lg in logs if lg.path.parts[-4:] == ("driveNo1", "steady_state", "0.096kg", "n2.csv")
    )
    assert n2.header_line == 11  # the 12-line metadata variant
    # sign convention v = -rpm pi/30: the 'n' files run in the negative direction
    assert np.mean(n2["velocity"]) < 0


def _read_all(manifest: Path) -> None:
    """Read every log of ``manifest`` (the first refusal propagates)."""
    for e in load_manifest(manifest).logs:
        read_log(e)


def test_epos_hand_edited_row_refused_without_its_declaration(tmp_path):
    shutil.copytree(EPOS.parent / "experiments" / "driveNo3", tmp_path / "experiments" / "driveNo3")
    text = EPOS.read_text().replace("skip_rows = [1]\n", "")
    text = re.sub(
        r"\[\[log\]\]\nfiles = \[\"experiments/driveNo[12].*?(?=\[\[log\]\]|\Z)",
        "",
        text,
        flags=re.S,
    )
    man = tmp_path / "manifest.toml"
    man.write_text(text)
    with pytest.raises(InputError) as exc:
        _read_all(man)
    err = exc.value
    assert err.line == 15 and str(err.column).startswith("3") and "was" in err.message


def test_epos_stribeck_fits(epos_logs):
    m, logs = epos_logs
    from servoforge.identify.procedure import stribeck_from_map

    fits = {}
    for label in ("driveNo1", "driveNo2", "driveNo3"):
        lgs = [lg for lg in logs if lg.entry.kind == "constant_speed" and lg.entry.label == label]
        fits[label] = stribeck_from_map(label, lgs)
        for d in (fits[label].pos, fits[label].neg):
            # the curve explains the map: residual a few % of the friction level
            assert d.rms < 0.05 * d.Tc or not d.vs_identified
    f1 = fits["driveNo1"]
    assert f1.pos.vs_identified and f1.neg.vs_identified  # the lead screw shows a clear dip
    # gravity on the payload: the directions differ by far more than their uncertainty
    assert abs(f1.asymmetry) > 5 * math.hypot(f1.pos.stderr["Tc"], f1.neg.stderr["Tc"])


def test_identify_cli_on_screw_drives(tmp_path, capsys):
    out = tmp_path / "epos"
    assert main(["identify", str(EPOS), "--method", "procedure", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "not resolved" in text  # 40 ms sampling cannot resolve the start-stop break-away
    ps = load_parameter_file(out / "params.toml")
    assert {"classical_driveNo1", "classical_driveNo2", "classical_driveNo3"} <= set(ps.sections)
    rep = json.loads((out / "report.json").read_text())
    assert rep["logs"]["read"] == 114 and rep["logs"]["rows_skipped"] == 3
    pngs = {p.name for p in (out / "plots").glob("*.png")}
    assert {"stribeck_driveNo1.png", "stribeck_driveNo2.png", "stribeck_driveNo3.png"} <= pngs


def test_identify_default_method_on_screw_drives_falls_back_to_the_procedure(tmp_path, capsys):
    """The README's command (default ``--method both``): the constant-speed-only logs on rigs
    without an inertia cannot determine the NLS fit, so the procedure's result is the result
    (exit 0, its [classical_*] sections), with a warning naming why and the field (J_m) that
    would enable the NLS, in the summary and in report.json."""
    out = tmp_path / "epos"
    assert main(["identify", str(EPOS), "--out", str(out), "--quiet", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "WARNING: NLS not fitted" in text and "J_m" in text
    ps = load_parameter_file(out / "params.toml")
    assert {"classical_driveNo1", "classical_driveNo2", "classical_driveNo3"} <= set(ps.sections)
    rep = json.loads((out / "report.json").read_text())
    assert rep["status"] == "ok" and rep["nls"]["status"] == "not fitted"
    (w,) = rep["warnings"]
    assert "rig.driveNo1.J_m" in w and "constant-speed" in w
    assert rep["procedure"]["logs"]["read"] == 114


def test_identify_cli_on_virtual_rig_against_truth(tmp_path):
    out = tmp_path / "virt"
    assert (
        main(["identify", str(VIRTUAL), "--out", str(out), "--quiet", "--method", "procedure"]) == 0
    )
    est = load_parameter_file(out / "params.toml")
    truth = load_parameter_file(VIRTUAL.parent / "truth.toml").friction
    f = est.friction
    # bounds: see the check rows identify.virtual-* (derived from each step's approximation)
    assert f.Tc == pytest.approx(truth.Tc, rel=0.02)
    assert f.sigma2 == pytest.approx(truth.sigma2, rel=0.05)
    assert f.vs == pytest.approx(truth.vs, rel=0.02)
    assert f.sigma1 == pytest.approx(truth.sigma1, rel=0.06)
    assert f.Ts > truth.Ts  # break-away reads high by sigma_1 dz/dt (see the report)
    assert f.deflection_dependent and f.k3 == pytest.approx(truth.k3, rel=0.2)
    assert est.rig.K_C == truth_rig_kc()
    names = {p.name for p in (out / "plots").glob("*.png")}
    for n in (
        "stribeck_free.png",
        "hysteresis.png",
        "sigma0_z.png",
        "integral_square_accel_pos.png",
        "step_step_5pct.png",
    ):
        assert n in names
    rep = json.loads((out / "report.json").read_text())
    assert {c["parameter"] for c in rep["comparison_with_truth"]} >= {"Tc", "sigma1", "vs", "Ts"}
    # the parameter file is usable by the rest of the toolkit: simulate the rig from it
    again = tmp_path / "again"
    assert (
        main(
            [
                "simulate",
                "rig",
                "--params",
                str(out / "params.toml"),
                "--out",
                str(again),
                "--quiet",
            ]
        )
        == 0
    )
    assert (again / "manifest.toml").is_file()


def truth_rig_kc():
    return load_parameter_file(VIRTUAL.parent / "truth.toml").rig.K_C


def test_bundled_virtual_data_is_what_the_rig_writes(tmp_path):
    out = tmp_path / "rig"
    assert main(["simulate", "rig", "--preset", "axis-b", "--out", str(out), "--quiet"]) == 0
    mine = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    shipped = sorted(
        p.relative_to(VIRTUAL.parent) for p in VIRTUAL.parent.rglob("*") if p.is_file()
    )
    assert mine == shipped
    diff = total = 0
    for rel in mine:
        a, b = (out / rel).read_bytes(), (VIRTUAL.parent / rel).read_bytes()
        if rel.name == ".servoforge-files":
            continue  # the file list's hashes follow the CSVs (compared below)
        if rel.suffix != ".csv":
            assert a == b, rel  # manifest, truth, README: exactly what the code writes
            continue
        x = np.loadtxt((out / rel), delimiter=";", skiprows=8)
        y = np.loadtxt((VIRTUAL.parent / rel), delimiter=";", skiprows=8)
        assert x.shape == y.shape, rel
        # seeded noise and CVODES at fixed tolerances: identical here; on another platform a
        # last-bit difference may move a value across a rounding edge, by one count or 0.1 %
        np.testing.assert_allclose(x[:, 0], y[:, 0], rtol=0, atol=1e-9)
        assert np.max(np.abs(x[:, 1:] - y[:, 1:]) - [1.0, 0.1]) <= 1e-9, rel
        diff += int(np.count_nonzero(x != y))
        total += x.size
    assert diff <= 1e-3 * total


def test_simulate_rig_refuses_a_preset_without_encoder_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "x"
    assert (
        main(["simulate", "rig", "--preset", "lugre-table-4.1", "--out", str(out), "--quiet"]) == 2
    )
    assert "counts_per_rev" in capsys.readouterr().err
    assert not out.exists()


def test_output_replaced_whole_and_kept_on_error(tmp_path):
    out = tmp_path / "o"
    assert (
        main(
            [
                "identify",
                str(VIRTUAL),
                "--out",
                str(out),
                "--quiet",
                "--no-plots",
                "--method",
                "procedure",
            ]
        )
        == 0
    )
    before = (out / "params.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(VIRTUAL.read_text().replace('kind = "step_torque"', 'kind = "steps"'))
    assert main(["identify", str(bad), "--out", str(out), "--quiet"]) == 2
    assert (out / "params.toml").read_text() == before  # the old result set is untouched
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".o.")]  # no temp left


def test_procedure_progress_is_printed(capsys):
    msgs = []
    run_procedure(load_manifest(VIRTUAL), progress=msgs.append)
    assert any("reading logs" in m for m in msgs) and any("step response" in m for m in msgs)


def test_virtual_rig_with_constant_sigma0(tmp_path):
    from servoforge.identify.virtual_rig import write_rig_dataset
    from servoforge.models.params import LuGreParams
    from servoforge.models.paramset import load_preset

    ps = load_preset("axis-b")
    f = ps.friction
    const = LuGreParams(Tc=f.Tc, Ts=f.Ts, sigma2=f.sigma2, vs=f.vs, sigma1=f.sigma1, sigma0=5.0)
    out = write_rig_dataset(ps.replace(friction=const), tmp_path / "c")
    truth = load_parameter_file(out / "truth.toml").friction
    assert truth.sigma0 == 5.0 and not truth.deflection_dependent
    res = run_procedure(load_manifest(out / "manifest.toml"))
    small = [h for h in res.hysteresis if 0.04 < h.T0 / 0.095 < 0.09]  # the 5 % and 8 % tests
    assert len(small) == 2
    for h in small:
        # one encoder count over a loop of 20-32 counts (<= 5 %), the z-lag factor
        # u/artanh(u) with u = T0/T_S (<= 4 %) and the damping |1 + j w sigma_1/sigma_0| (+1 %)
        assert h.sigma0_spring == pytest.approx(5.0, rel=0.06)
    # and the secants fall with amplitude although sigma_0 is constant (check row
    # identify.virtual-constant-sigma0)
    s = [h.sigma0_spring for h in res.hysteresis if not h.sliding]
    assert s[-1] < 0.8 * s[0]
