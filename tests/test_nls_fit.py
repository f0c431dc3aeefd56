"""The NLS method on reduced sets of the bundled virtual axis-B logs (CVODES-simulated)."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from servoforge.cli import main
from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.identify.validation import simulate_log
from servoforge.models.errors import InputError
from servoforge.models.paramset import load_parameter_file

EX = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"
Q = 2 * math.pi / 65536

# the rig and format tables of the bundled manifest (everything before its first [[log]])
_BUNDLED = (EX / "manifest.toml").read_text()
HEAD = _BUNDLED[: _BUNDLED.index("[[log]]")]


def _log(files, kind, rig, extra=""):
    fl = ", ".join(f'"{f}"' for f in files)
    return f'\n[[log]]\nfiles = [{fl}]\nkind = "{kind}"\nrig = "{rig}"\nformat = "trace"\n{extra}'


SMALL_MAP = [f"stribeck/{d}{s}rpm.csv" for s in (5, 20, 50, 200) for d in ("", "n")]


def _dataset(tmp: Path, *, fit: str = "", logs: str | None = None) -> Path:
    for sub in ("stribeck", "sine", "step", "position"):
        shutil.copytree(EX / sub, tmp / sub)
    shutil.copy(EX / "truth.toml", tmp / "truth.toml")
    if logs is None:
        speeds = (5, 15, 30, 50, 100, 300)
        logs = (
            _log(
                [f"stribeck/{s}rpm.csv" for s in speeds]
                + [f"stribeck/n{s}rpm.csv" for s in speeds],
                "constant_speed",
                "free",
            )
            + _log(
                [f"sine/sine_{p}pct.csv" for p in (2, 5, 10, 15, 20, 27)],
                "sine_torque",
                "fixed",
                "frequency = 2.0\n",
            )
            + _log(["step/step_10pct.csv"], "step_torque", "fixed")
        )
    (tmp / "manifest.toml").write_text(HEAD + fit + logs)
    return tmp / "manifest.toml"


@pytest.fixture(scope="module")
def reduced_fit(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("nls_reduced")
    man = _dataset(tmp, fit='\n[fit]\nsigma0 = "z"\n')
    out = tmp / "out"
    rc = main(["identify", str(man), "--out", str(out), "--quiet", "--no-plots"])
    return rc, out


def test_reduced_set_recovers_truth(reduced_fit):
    """12 constant-speed runs, 6 sine amplitudes and one step, all fitted at once: every LuGre
    parameter within 3 % of the truth the logs were simulated with (the procedure is off by
    +48 % in T_S and -23 % in k1 on the full set), and within 4 of its sandwich standard
    errors (3 would be the 99.7 % band; the fit's own stopping leaves ~0.05 SE)."""
    rc, out = reduced_fit
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["status"] == "ok"
    rows = {c["parameter"]: c for c in rep["nls"]["comparison_with_truth"]}
    for name in ("Tc", "Ts", "sigma2", "vs", "k1", "k2", "k3", "sigma1"):
        c = rows[name]
        assert abs(c["nls_relative_error"]) < 0.03, (name, c)
        assert abs(c["nls_error_in_se"]) < 4.0, (name, c)
    p = load_parameter_file(out / "params.toml")
    assert p.friction.deflection_dependent


def _stribeck_manifest(tmp: Path):
    """Eight constant-speed logs (5-300 rpm, both directions), the static part free."""
    logs = _log(
        [f"stribeck/{d}{s}rpm.csv" for s in (5, 30, 100, 300) for d in ("", "n")],
        "constant_speed",
        "free",
    )
    fit = '\n[fit]\nsigma0 = "z"\nfree = ["Tc", "Ts", "sigma2", "vs"]\n'
    return load_manifest(_dataset(tmp, fit=fit, logs=logs))


def test_torque_logs_are_weighted_by_their_own_residual_rms(tmp_path):
    """Each log's weight is 1 / s_i, s_i its residual's RMS at the reweighting's fixed point:
    every constant-speed (torque) log's weighted residual has RMS 1 within the reweighting's
    25 % stopping tolerance (the weights are from the point before the last solve). A weight
    1 / s_i^2 (~5000 / (N m) at s_i ~ 2e-4 N m) or a missing one is far outside."""
    from servoforge.identify import pipeline

    res = pipeline.run(_stribeck_manifest(tmp_path), "nls").nls.result
    f = res.fit
    assert f.success
    for pb, w, r in zip(res.problems, f.weights, f.residuals, strict=True):
        assert pb.residual == "torque"
        z = float(w) * float(np.sqrt(np.mean(np.asarray(r) ** 2)))
        assert 0.75 < z < 1.34, (pb.log.path.name, z)


def test_reduced_report_contents(reduced_fit):
    """The report names the covariance, the solver, the residual RMS per log and per kind,
    the kinds that determine each parameter, and the correlation matrix."""
    _, out = reduced_fit
    f = json.loads((out / "report.json").read_text())["nls"]["fits"]["z"]
    assert f["covariance"].startswith("cluster jackknife")
    assert f["solver"]["success"] and f["solver"]["iterations"] >= 1
    assert set(f["residual_rms_by_kind"]) == {"constant_speed", "sine_torque", "step_torque"}
    assert len(f["residual_rms_by_log"]) == 19
    assert "constant_speed" in f["parameters"]["Tc"]["determined_by"]
    assert "sine_torque" in f["parameters"]["k3"]["determined_by"]
    n = len(f["correlation"]["names"])
    m = f["correlation"]["matrix"]
    assert all(abs(m[i][i] - 1) < 1e-9 for i in range(n))
    text = (out / "summary.txt").read_text()
    assert "95 % interval" in text and "NLS fit" in text


def test_solver_failure_exit_1_no_params(tmp_path, capsys):
    """A solve stopped at its iteration limit is a failure: exit 1, report marked failed,
    no params.toml (the best iterate is only printed as such)."""
    logs = (
        _log(SMALL_MAP, "constant_speed", "free")
        + _log(["sine/sine_8pct.csv"], "sine_torque", "fixed", "frequency = 2.0\n")
        + _log(["step/step_10pct.csv"], "step_torque", "fixed")
    )
    man = _dataset(tmp_path, fit='\n[fit]\nsigma0 = "constant"\nmax_iterations = 1\n', logs=logs)
    out = tmp_path / "out"
    rc = main(["identify", str(man), "--out", str(out), "--quiet", "--no-plots"])
    assert rc == 1
    assert not (out / "params.toml").exists()
    rep = json.loads((out / "report.json").read_text())
    assert rep["status"] == "failed" and rep["nls"]["status"] == "failed"
    assert "Best iterate (not a result)" in capsys.readouterr().out


def _failing(monkeypatch, how: str, after: int):
    """Make the LuGre position residual fail after ``after`` calls: a non-finite Jacobian
    (what a stiff rig's overflowing sensitivities give), a raising evaluation, or an SVD
    that does not converge in the statistics."""
    from servoforge.identify.nls import lugre, statistics

    real = lugre._position_residual
    calls = [0]

    def bad(pb, pv, *, jac=True):
        calls[0] += 1
        pred, res, d = real(pb, pv, jac=jac)
        if calls[0] > after and how == "nan" and d is not None:
            d = d.copy()
            d[0, 0] = np.inf
        if calls[0] > after and how == "raise":
            raise RuntimeError("Error in Function::call for 'position_log' [MXFunction]")
        return pred, res, d

    monkeypatch.setattr(lugre, "_position_residual", bad)
    if how == "svd":

        def svd(*a, **k):
            raise np.linalg.LinAlgError("SVD did not converge")

        monkeypatch.setattr(statistics.np.linalg, "svd", svd)


@pytest.mark.parametrize(("how", "after"), [("nan", 0), ("nan", 6), ("raise", 5), ("svd", 0)])
def test_any_failure_inside_the_nls_is_a_failed_report(tmp_path, capsys, monkeypatch, how, after):
    """No exception leaves the fit (issue 16, item 3): a non-finite Jacobian (at the start or
    after some iterations), an evaluation that raises, an SVD that does not converge all end
    in exit 1, report.json marked failed with the reason and the best iterate, no
    params.toml, no traceback."""
    logs = (
        _log(SMALL_MAP, "constant_speed", "free")
        + _log(["sine/sine_8pct.csv"], "sine_torque", "fixed", "frequency = 2.0\n")
        + _log(["step/step_10pct.csv"], "step_torque", "fixed")
    )
    man = _dataset(tmp_path, fit='\n[fit]\nsigma0 = "constant"\n', logs=logs)
    _failing(monkeypatch, how, after)
    out = tmp_path / "out"
    rc = main(["identify", str(man), "--out", str(out), "--quiet", "--no-plots", "--method", "nls"])
    text = capsys.readouterr()
    assert rc == 1, text.out + text.err
    assert "Traceback" not in text.err
    assert not (out / "params.toml").exists()
    rep = json.loads((out / "report.json").read_text())
    assert rep["status"] == "failed" and rep["nls"]["status"] == "failed"
    f = rep["nls"]["fits"]["constant"]
    assert not f["solver"]["success"] and f["solver"]["message"]
    assert all(math.isfinite(p["estimate"]) for p in f["parameters"].values())
    assert "Best iterate (not a result)" in text.out


@pytest.mark.parametrize(
    ("fit", "field"),
    [
        ('\n[fit]\nfree = ["Tc"]\nfixed = { Tc = 0.02 }\n', "fit.fixed.Tc"),
        ("\n[fit]\nsmoothing = 1\n", "fit.smoothing"),
        ('\n[fit]\nsigma0 = "quadratic"\n', "fit.sigma0"),
        ("\n[fit]\nbounds = { Tc = [0.1, 0.01] }\n", "fit.bounds.Tc"),
        ('\n[fit]\nsine_input = "smoothed"\n', "fit.sine_input"),
        ('\n[fit]\nclosed_loop = "velocity"\n', "fit.closed_loop"),
        ("\n[fit]\npreroll = -0.1\n", "fit.preroll"),
    ],
)
def test_bad_fit_table_refused(tmp_path, fit, field):
    """A bad [fit] table is refused when the manifest is read, naming the field."""
    man = _dataset(tmp_path, fit=fit, logs=_log(["step/step_10pct.csv"], "step_torque", "fixed"))
    with pytest.raises(InputError) as err:
        load_manifest(man)
    assert err.value.field == field


def test_validation_log_on_unfitted_rig_refused(tmp_path, capsys):
    """A validation log on a rig no fitted log calibrates: exit 2 before solving."""
    logs = (
        _log(["stribeck/10rpm.csv"], "constant_speed", "free")
        + _log(
            ["sine/sine_8pct.csv"], "sine_torque", "free2", 'frequency = 2.0\nrole = "validation"\n'
        )
        + _log(["step/step_10pct.csv"], "step_torque", "fixed")
    )
    man = _dataset(
        tmp_path,
        fit="\n[rig.free2]\nrated_torque = 0.095\ncounts_per_rev = 65536.0\nJ_m = 1.66e-06\n"
        "K_C = 0.01577\n",
        logs=logs,
    )
    rc = main(["identify", str(man), "--out", str(tmp_path / "o"), "--quiet", "--method", "nls"])
    assert rc == 2
    assert "which no fitted log" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_simulate_log_with_truth_is_at_the_noise_floor():
    """simulate_log with the true parameters reproduces a stiction sine log to its encoder
    quantum (RMS < 0.5 count; rounding alone gives 0.29) and a sliding one to the input-noise
    level (~30 counts), each log on its manifest rig."""
    man = load_manifest(EX / "manifest.toml")
    truth = load_parameter_file(EX / "truth.toml").friction
    ent = {e.path.name: e for e in man.logs}
    s = simulate_log(read_log(ent["sine_8pct.csv"]), truth)
    assert s.signal == "position" and s.rms / Q < 0.5
    s = simulate_log(read_log(ent["sine_25pct.csv"]), truth)
    assert 5 < s.rms / Q < 60
    s = simulate_log(read_log(ent["50rpm.csv"]), truth)
    assert s.signal == "torque" and s.rms < 0.3e-3  # torque noise 0.19e-3 N m + quantum


def test_constant_sigma0_data_select_constant(tmp_path):
    """Logs simulated with a constant sigma_0 (k2 = 0 in Eq. 4.33; reduced set): BIC on the
    effective sample size keeps the constant law, and its sigma_0 is within 3 % of the truth
    (the sigma_0(z) alternative has its k2 on a flat ridge, where a likelihood-ratio test
    would lose its chi-square law)."""

    from servoforge.identify.nls.report import run_nls
    from servoforge.identify.report import run_procedure
    from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
    from servoforge.models.paramset import load_preset

    ps = load_preset("axis-b")
    const = dataclasses.replace(ps.friction, k1=None, k2=None, k3=None, sigma0=4.06)
    settings = RigSettings(
        speeds_rpm=(5, 15, 30, 50, 100, 300),
        amplitudes_pct=(2, 5, 10, 15, 20, 27),
        step_pct=(10.0,),
    )
    out = write_rig_dataset(
        ps.replace(friction=const),
        tmp_path / "c",
        settings,
        only=("constant_speed", "sine_torque", "step_torque"),
    )
    man = load_manifest(out / "manifest.toml")
    run = run_nls(man, run_procedure(man), [])
    assert not run.failed
    assert run.result.chosen == "constant"
    assert run.result.selection["delta_bic"] <= run.result.selection["threshold"]
    s0 = run.result.fits["constant"].estimate["sigma0"]
    assert abs(s0 / 4.06 - 1) < 0.03


def test_ideal_sensor_every_parameter_within_1pct(tmp_path):
    """Ideal sensors (no noise, no rounding; the virtual rig's CVODES data, not the fit's own
    discretization): every LuGre parameter within 1 % of the truth (observed: 0.42 % at
    most, k3). What remains is the
    Radau sub-step error (< 0.5 count RMS) and the finite-difference velocity of the
    constant-speed runs."""
    from servoforge.identify.nls.report import run_nls
    from servoforge.identify.report import run_procedure
    from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
    from servoforge.models.paramset import load_preset

    ps = load_preset("axis-b")
    # the bundled experiment set (a reduced one lets the fit settle in a local minimum of
    # the sigma0(z) shape: k1 +9 % with sine amplitudes up to 20 % only)
    settings = RigSettings(ideal_sensor=True)
    out = write_rig_dataset(
        ps, tmp_path / "ideal", settings, only=("constant_speed", "sine_torque", "step_torque")
    )
    man = load_manifest(out / "manifest.toml")
    man = dataclasses.replace(man, fit=dataclasses.replace(man.fit, sigma0="z"))
    run = run_nls(man, run_procedure(man), [])
    assert not run.failed
    f = run.result.fit
    for name in ("Tc", "Ts", "sigma2", "vs", "k1", "k2", "k3", "sigma1"):
        tv = getattr(ps.friction, name)
        assert abs(f.estimate[name] / tv - 1) < 0.01, (name, f.estimate[name], tv)


@pytest.mark.parametrize("speed", ["5", "n5", "10"])
def test_preroll_removes_the_bristle_start_transient(tmp_path, speed):
    """From z = 0 the bristle state of a 5 rpm run settles over ~g(v) / (sigma_0 |v|) = 20 ms:
    the torque residual at the truth starts ~10x the torque noise (0.2 % of rated = 1.9e-4
    N m) above zero. With the default pre-roll the first 25 kept samples average within 3
    standard errors of their mean (3 x 1.9e-4 / 5 = 1.2e-4 N m); without it they do not."""
    from servoforge.identify.nls import log_residual, prepare_logs
    from servoforge.models.friction import friction_vector

    man = load_manifest(
        _dataset(tmp_path, logs=_log([f"stribeck/{speed}rpm.csv"], "constant_speed", "free"))
    )
    truth = load_parameter_file(EX / "truth.toml")
    pv = np.concatenate([[truth.rig.J_m, 0.0], friction_vector(truth.friction)])
    lg = read_log(man.logs[0])
    heads = {}
    for pre in (0.0, man.fit.preroll):
        spec = dataclasses.replace(man.fit, preroll=pre)
        (pb,) = prepare_logs([lg], spec)
        _, r, _ = log_residual(pb, pv, jac=False)
        heads[pre] = abs(float(np.mean(r[:25])))
    assert heads[man.fit.preroll] < 1.2e-4
    assert heads[0.0] > 5e-4


def test_reported_covariance_holds_the_log_level_term(tmp_path, monkeypatch):
    """The fit's covariance is the block jackknife plus the log-level term (and the other
    terms): with the term replaced by a known matrix c I (solver variables) the reported
    covariance moves by exactly T diag(scale) c I diag(scale) T^T (T: the reported
    parameters from the internal ones, Ts = Tc + (Ts - Tc)), to round-off, while the
    selection's covariance stays without it; its logs' shares are reported in the
    covariance's description."""
    from servoforge.identify import pipeline
    from servoforge.identify.nls import engine
    from servoforge.identify.nls import statistics as st

    seen = []

    def keep(s):
        seen.append(s)
        return st.statistics(s)

    monkeypatch.setattr(engine, "statistics", keep)
    assert pipeline.run(_stribeck_manifest(tmp_path), "nls").nls.result.fit.success
    s = seen[-1]
    c = 1e-4
    p = len(s.pars)
    monkeypatch.setattr(st, "log_level_covariance", lambda *a: (np.zeros((p, p)), {}))
    base = st.statistics(s)
    monkeypatch.setattr(st, "log_level_covariance", lambda *a: (c * np.eye(p), {0: 1.0}))
    moved = st.statistics(s)
    names = base.names
    T = np.eye(p)
    if "Ts" in names and "Tc" in names:
        T[names.index("Ts"), names.index("Tc")] = 1.0
    D = np.diag(s.scale)
    np.testing.assert_allclose(moved.cov - base.cov, T @ D @ (c * np.eye(p)) @ D @ T.T,
                               rtol=1e-9, atol=1e-12 * c * float(np.max(s.scale)) ** 2)  # fmt: skip
    # the selection's Wald test reads the covariance without the term
    np.testing.assert_allclose(moved.cov_selection, base.cov, rtol=1e-12, atol=0)
    assert s.probs[0].name in moved.to_json()["covariance"]
    assert "largest shares" not in base.to_json()["covariance"]
