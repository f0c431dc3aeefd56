"""Fleet identification: flags on a simulated fleet, pool and Dask give the same table."""

from __future__ import annotations

import csv
import io
import json
import shutil
from datetime import date

import numpy as np
import pytest

from servoforge.cli import main
from servoforge.identify.fleet import (
    drift_flags,
    load_fleet,
    run_fleet,
    write_fleet,
)
from servoforge.identify.fleet_sim import make_virtual_fleet
from servoforge.models.errors import InputError
from servoforge.models.params import StribeckParams
from servoforge.models.paramset import load_parameter_file

# 12 joints x 3 dates; joints 2, 7, 10 get +30/40/50 % friction at the last date
CHANGED = {2: 1.3, 7: 1.4, 10: 1.5}


@pytest.fixture(scope="module")
def fleet1(tmp_path_factory):
    d = tmp_path_factory.mktemp("fleet1")
    truth = make_virtual_fleet(d, changed=CHANGED, seed=1)
    fleet = load_fleet(truth.fleet_file)
    return truth, fleet, run_fleet(fleet, jobs=1)


def _flagged_joints(fr) -> set[str]:
    return {f"{d['robot']}.{d['joint']}" for d in fr.drift if d["flag"]}


def test_every_changed_joint_flagged_and_no_other(fleet1):
    truth, fleet, fr = fleet1
    assert len(fleet.entries) == 36
    assert all(r["status"] == "ok" for r in fr.rows)
    assert _flagged_joints(fr) == set(truth.changed)
    for d in fr.drift:
        if d["flag"]:
            # only the last-date step, and the estimated change near the simulated factor
            # (T_C and sigma_2 scale exactly; the fit's error is ~0.1 %: 2 % allows for it)
            assert d["to"] == "2026-07-15"
            factor = truth.changed[f"{d['robot']}.{d['joint']}"]
            assert abs(d["change"] - (factor - 1)) < 0.02
    # T_C and sigma_2 of both directions are flagged for each changed joint
    kinds = {(f"{d['robot']}.{d['joint']}", d["param"]) for d in fr.drift if d["flag"]}
    assert len(kinds) == 4 * len(truth.changed)


def test_false_flag_rate_over_seeds(fleet1, tmp_path):
    # The stated level: Holm at family-wise alpha = 0.05. Null fleets (nothing changed) for
    # two more seeds, plus the unchanged joints of seed 1: no Holm flag anywhere, the
    # uncorrected 5 % rate stays near 5 %, and the null t statistics have unit spread (the
    # standard errors are honest; that is what makes Holm's guarantee hold).
    _, _, fr1 = fleet1
    null_t = [
        d
        for d in fr1.drift
        if not (f"{d['robot']}.{d['joint']}" in _changed_names() and d["to"] == "2026-07-15")
    ]
    holm_flags = [d for d in null_t if d["flag"]]
    for seed in (2, 3):
        truth = make_virtual_fleet(
            tmp_path / f"s{seed}",
            changed={},
            seed=seed,
            dates=(date(2026, 1, 15), date(2026, 4, 15)),
        )
        fr = run_fleet(load_fleet(truth.fleet_file), jobs=1)
        null_t += fr.drift
        holm_flags += [d for d in fr.drift if d["flag"]]
        shutil.rmtree(tmp_path / f"s{seed}")
    assert len(null_t) == 84 + 2 * 48
    assert holm_flags == []
    p = np.array([d["p"] for d in null_t])
    rate = float(np.mean(p < 0.05))
    assert rate <= 0.10, rate  # binomial(180, 0.05): mean 5 %, 0.10 is 3 sigma above
    t = np.array([d["t"] for d in null_t])
    # t with ~14 dof has sd 1.08; 180 values (pairs share a fit): sd within [0.7, 1.5]
    assert 0.7 < float(np.std(t)) < 1.5, float(np.std(t))


def _changed_names() -> set[str]:
    return {f"R{j // 3 + 1:02d}.J{j % 3 + 1}" for j in CHANGED}


def _table(fr) -> list[dict]:
    return list(csv.DictReader(io.StringIO(fr.table_csv())))


def test_pool_gives_the_same_table(fleet1):
    _, fleet, fr1 = fleet1
    fr2 = run_fleet(fleet, jobs=2)
    assert fr2.table_csv() == fr1.table_csv()  # same code, same inputs, BLAS pinned to 1


def test_local_cluster_gives_the_same_table(fleet1):
    distributed = pytest.importorskip("distributed")  # test extra; CI=true: fails (conftest)
    _, fleet, fr1 = fleet1
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_port=0,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")  # loopback only
        fr3 = run_fleet(fleet, scheduler=cluster.scheduler_address)  # the CLI's path
    assert fr3.table_csv() == fr1.table_csv()


def test_failed_entry_is_a_row(fleet1, tmp_path):
    truth, fleet, _ = fleet1
    src = fleet.entries[0].manifest.parent
    bad = tmp_path / "bad"
    shutil.copytree(src, bad)
    log = sorted((bad / "stribeck").glob("*.csv"))[0]
    lines = log.read_text().splitlines()
    lines[12] = lines[12].replace(";", ";x", 1)  # a non-number in a data row
    log.write_text("\n".join(lines) + "\n")
    text = (
        f'[[entry]]\nrobot = "A"\njoint = "J1"\ndrive = "d"\ndate = 2026-01-01\n'
        f'manifest = "{bad / "manifest.toml"}"\n'
        f'[[entry]]\nrobot = "B"\njoint = "J1"\ndrive = "d"\ndate = 2026-01-01\n'
        f'manifest = "{src / "manifest.toml"}"\n'
    )
    (tmp_path / "fleet.toml").write_text(text)
    out = tmp_path / "out"
    rc = main(
        ["identify", str(tmp_path / "fleet.toml"), "--out", str(out), "--no-plots", "--quiet"]
    )
    assert rc == 1  # one entry failed; the other is fitted and everything is written
    rows = list(csv.DictReader((out / "fleet.csv").open()))
    assert rows[0]["status"].startswith("failed: ") and log.name in rows[0]["status"]
    assert rows[1]["status"] == "ok" and float(rows[1]["map_free.Tc"]) > 0
    assert (out / rows[0]["id"] / "error.txt").is_file()
    assert (out / rows[1]["id"] / "params.toml").is_file()
    # interval columns: the map's T_C has one, T_S at break-away has none
    assert (
        float(rows[1]["map_free.Tc:lo"])
        < float(rows[1]["map_free.Tc"])
        < float(rows[1]["map_free.Tc:hi"])
    )
    assert rows[1]["map_free.Ts:se"] == ""


def test_fleet_report_and_plots(fleet1, tmp_path):
    _, _, fr = fleet1
    names = write_fleet(fr, tmp_path, plots=True)
    assert "fleet_plots/fleet_distributions.png" in names
    assert "fleet_plots/fleet_trends.png" in names
    summary = (tmp_path / "fleet_summary.txt").read_text()
    assert "drift flags (12 of 96 tests)" in summary
    assert "Holm" in summary


_ENTRY = (
    '[[entry]]\nrobot = "A"\njoint = "J1"\ndrive = "d"\ndate = 2026-01-01\nmanifest = "m.toml"\n'
)


@pytest.mark.parametrize(
    ("body", "msg"),
    [
        ('[[entry]]\nrobot = "A"\njoint = "J1"\ndrive = "d"\nmanifest = "m.toml"\n', "date"),
        (
            '[[entry]]\nrobot = "A"\njoint = "J1"\ndrive = "d"\ndate = 2026-01-01\n'
            'manifest = "nope.toml"\n',
            "does not exist",
        ),
        (
            '[[entry]]\nrobot = "A"\njoint = "J1"\ndrive = "d"\ndate = 2026-01-01\n'
            'manifest = "m.toml"\ncolour = 1\n',
            "unknown key",
        ),
        (
            _ENTRY + _ENTRY,
            "repeats",
        ),
        ('[fleet]\nalpha = 2\n[[entry]]\nrobot = "A"\n', "alpha"),
    ],
)
def test_fleet_file_errors(tmp_path, body, msg):
    (tmp_path / "m.toml").write_text("")
    p = tmp_path / "fleet.toml"
    p.write_text(body)
    with pytest.raises(InputError, match=msg) as exc:
        load_fleet(p)
    assert str(p) in str(exc.value)
    if "[[entry]]" in body and "alpha" not in body:
        assert exc.value.line is not None  # located at its [[entry]] line


def test_drift_without_intervals_is_not_tested():
    rows = [
        {
            "id": f"a{i}",
            "robot": "R",
            "joint": "J",
            "drive": "d",
            "date": d,
            "status": "ok",
            "map_free.Tc": v,
        }
        for i, (d, v) in enumerate([("2026-01-01", 0.02), ("2026-02-01", 0.03)])
    ]
    tests, notes = drift_flags(rows)
    assert tests == []
    assert any("no interval" in n for n in notes)


def test_cli_several_manifests(fleet1, tmp_path, capsys):
    _, fleet, _ = fleet1
    m1, m2 = fleet.entries[0].manifest, fleet.entries[3].manifest
    out = tmp_path / "out"
    rc = main(["identify", str(m1), str(m2), "--out", str(out), "--no-plots", "--quiet"])
    assert rc == 0
    rows = list(csv.DictReader((out / "fleet.csv").open()))
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert {r["drive"] for r in rows} == {"unknown"}
    assert "nothing tested" in capsys.readouterr().out  # undated: no drift
    # a mistyped --out that holds other files is refused, nothing deleted
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    assert main(["identify", str(m1), str(m2), "--out", str(other), "--quiet"]) == 2
    assert (other / "keep.txt").read_text() == "x"


def test_nls_method_intervals_and_drift(tmp_path):
    # one joint, two dates, a small experiment set the NLS can fit (constant speed, 3 sines,
    # one step): the NLS intervals go into the table and drive the drift test
    truth = make_virtual_fleet(
        tmp_path / "f",
        n_joints=1,
        dates=(date(2026, 1, 15), date(2026, 4, 15)),
        changed={},
        speeds_rpm=(10, 30, 60, 150),
        kinds=("constant_speed", "sine_torque", "step_torque"),
        settings={"amplitudes_pct": (15, 32), "step_pct": (5.0,), "sine_periods": 1.5},
    )
    fr = run_fleet(load_fleet(truth.fleet_file), jobs=2, method="nls")
    assert [r["status"] for r in fr.rows] == ["ok", "ok"]
    for r in fr.rows:
        assert r["method"] == "nls"
        tc = truth.truth[r["id"]].friction.Tc
        # the sandwich interval holds the truth (4 SE: the interval is asymptotic)
        assert r["nls.Tc:lo"] < r["nls.Tc"] < r["nls.Tc:hi"]
        assert abs(r["nls.Tc"] - tc) < 4 * r["nls.Tc:se"], (r["nls.Tc"], tc, r["nls.Tc:se"])
    tested = {d["param"] for d in fr.drift}
    assert {"nls.Tc", "nls.sigma2"} <= tested
    assert not any(d["flag"] for d in fr.drift)  # same truth at both dates


def test_classical_entry_writes_a_loadable_classical_set(tmp_path):
    """A fleet entry whose manifest says ``[fit] model = "classical"`` goes through the same
    pipeline as ``servoforge identify``: its params.toml loads back with a ``[classical]``
    section (not classical values under ``[friction]``) and the fitted inertia as
    ``[rig] J_m``, and the row carries the NLS values."""
    truth = make_virtual_fleet(
        tmp_path / "f",
        n_joints=1,
        dates=(date(2026, 1, 15),),
        changed={},
        speeds_rpm=(10, 30, 60, 150),
        kinds=("constant_speed", "position_square_accel"),
    )
    fleet = load_fleet(truth.fleet_file)
    man = fleet.entries[0].manifest
    man.write_text(man.read_text() + '\n[fit]\nmodel = "classical"\ninertia = ["fixed"]\n')
    fr = run_fleet(fleet, method="both")
    (res,) = fr.results
    assert res["row"]["status"] == "ok" and res["row"]["nls_status"] == "ok", res["row"]
    p = tmp_path / "params.toml"
    p.write_bytes(res["files"]["params.toml"])
    ps = load_parameter_file(p)
    assert isinstance(ps["classical"], StribeckParams) and "friction" not in ps
    j_fit = json.loads(res["files"]["report.json"])["nls"]["fits"]["classical"]["parameters"]
    assert ps.rig.J_m == pytest.approx(j_fit["J_m@fixed"]["estimate"], rel=1e-12)
    tc = truth.truth[res["id"]].friction.Tc
    assert abs(ps["classical"].Tc / tc - 1) < 0.02  # the classical map of LuGre logs: T_C
