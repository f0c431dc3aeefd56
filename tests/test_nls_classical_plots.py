"""The classical model (``identify --model classical``): held-out validation logs through
identify.validation.simulate_log, and the NLS figures, on a small set of the bundled virtual
axis-B logs (CVODES-simulated with LuGre friction, whose steady state is Eq. 4.3)."""

from __future__ import annotations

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
from servoforge.models.params import StribeckParams
from servoforge.models.paramset import load_parameter_file

EX = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"
TRUTH = load_parameter_file(EX / "truth.toml").friction
#: the truth's Eq. 4.3 part: the LuGre steady state at constant speed
CLASSICAL_TRUTH = StribeckParams(Tc=TRUTH.Tc, Ts=TRUTH.Ts, sigma2=TRUTH.sigma2, vs=TRUTH.vs)
Q = 2 * math.pi / 65536  # encoder quantum [rad]

# the rig and format tables of the bundled manifest (everything before its first [[log]])
_BUNDLED = (EX / "manifest.toml").read_text()
HEAD = _BUNDLED[: _BUNDLED.index("[[log]]")]
FIT_MAP = [f"stribeck/{d}{s}rpm.csv" for s in (5, 15, 30, 50, 100, 300) for d in ("", "n")]
HELD_MAP = ["stribeck/20rpm.csv", "stribeck/n150rpm.csv"]
ACCEL = ["position/square_accel_pos.csv", "position/square_accel_neg.csv"]


def _log(files, kind, rig, extra=""):
    fl = ", ".join(f'"{f}"' for f in files)
    return f'\n[[log]]\nfiles = [{fl}]\nkind = "{kind}"\nrig = "{rig}"\nformat = "trace"\n{extra}'


def _dataset(tmp: Path) -> Path:
    for f in [*FIT_MAP, *HELD_MAP, *ACCEL]:
        (tmp / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(EX / f, tmp / f)
    shutil.copy(EX / "truth.toml", tmp / "truth.toml")
    logs = (
        _log(FIT_MAP, "constant_speed", "free")
        + _log(ACCEL[:1], "position_square_accel", "fixed")
        + _log(HELD_MAP, "constant_speed", "free", 'role = "validation"\n')
        + _log(ACCEL[1:], "position_square_accel", "fixed", 'role = "validation"\n')
    )
    (tmp / "manifest.toml").write_text(HEAD + '\n[fit]\nmodel = "classical"\n' + logs)
    return tmp / "manifest.toml"


@pytest.fixture(scope="module")
def classical_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("classical_plots")
    man = _dataset(tmp)
    out = tmp / "out"
    rc = main(["identify", str(man), "--out", str(out), "--quiet"])
    return rc, man, out


def _twin_torque(
    lg, p: StribeckParams, J: float, K: float, v_eps: float, window: float
) -> np.ndarray:
    """Independent numpy twin of the classical model torque along the measured motion:
    J a + K theta + tanh(v / v_eps) S(v) + sigma2 v + offset; a by central differences, v of
    a constant-speed log the least-squares line's slope (``np.polyfit``) through the samples
    within ``window / 2`` (in sample count, cut at the ends: ``[fit] velocity_window``)."""
    t, th = np.asarray(lg.t), np.asarray(lg["position"])
    h1, h2 = t[1:-1] - t[:-2], t[2:] - t[1:-1]
    d1, d2 = (th[1:-1] - th[:-2]) / h1, (th[2:] - th[1:-1]) / h2
    a = 2 * (d2 - d1) / (h1 + h2)
    h = max(1, round(window / (2 * float(np.median(np.diff(t))))))
    v = np.array(
        [
            np.polyfit(
                t[max(0, i - h) : i + h + 1] - t[i], th[max(0, i - h) : i + h + 1] - th[i], 1
            )[0]
            for i in range(1, t.size - 1)
        ]
    )
    neg = v < 0
    tc = np.where(neg, p.negative("Tc"), p.Tc)
    ts = np.where(neg, p.negative("Ts"), p.Ts)
    vs = np.where(neg, p.negative("vs"), p.vs)
    s2 = np.where(neg, p.negative("sigma2"), p.sigma2)
    S = tc + (ts - tc) * np.exp(-((v / vs) ** 2))
    theta = th[1:-1] - (th[0] if K == 0 else 0.0)
    return J * a + K * theta + np.tanh(v / v_eps) * S + s2 * v + p.offset


def test_simulate_log_classical_is_the_model_torque():
    """simulate_log with a classical set gives the Eq. 4.3 model torque along the measured
    motion (an independent numpy twin, to round-off), compared with the logged torque; with
    the truth's Stribeck curve a constant-speed run of the LuGre rig is reproduced to its
    torque noise (0.19e-3 N m white + the 0.1 % quantum), and a T_C 10 % off is not."""
    man = load_manifest(EX / "manifest.toml")
    ent = {e.path.name: e for e in man.logs}
    rig = man.rigs["free"]
    for name, v_eps in (("50rpm.csv", None), ("n20rpm.csv", 0.05)):
        lg = read_log(ent[name])
        s = simulate_log(lg, CLASSICAL_TRUTH, v_eps=v_eps)
        assert s.signal == "torque" and s.unit == "N m"
        ve = v_eps if v_eps is not None else Q / (2 * float(np.median(np.diff(lg.t))))
        twin = _twin_torque(lg, CLASSICAL_TRUTH, rig.J_m, rig.K_C, ve, man.fit.velocity_window)
        # same formula, float64 round-off on ~2e-2 N m
        np.testing.assert_allclose(s.simulated, twin, rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.measured, np.asarray(lg["torque"])[1:-1], rtol=0, atol=0)
        assert s.rms < 0.3e-3, s.rms  # noise floor of the logged torque
    lg = read_log(ent["50rpm.csv"])
    off = StribeckParams(Tc=1.1 * TRUTH.Tc, Ts=TRUTH.Ts, sigma2=TRUTH.sigma2, vs=TRUTH.vs)
    assert simulate_log(lg, off).rms > 1.5e-3  # 10 % of T_C = 1.9e-3 N m


def test_classical_validation_logs_and_fit_residual_agree(classical_run):
    """``identify --model classical``: the held-out logs are evaluated with the classical
    estimates by simulate_log (and with the procedure's map), and a held-out constant-speed
    run is predicted at its torque-noise floor. The same function on a fitted log reproduces
    the fit's own residual (one model, one residual, fit and validation)."""
    rc, man_path, out = classical_run
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())["nls"]
    assert rep["model"] == "classical"
    val = {v["log"]: v for v in rep["validation"]}
    assert set(val) == {"20rpm.csv", "n150rpm.csv", "square_accel_neg.csv"}
    for v in val.values():
        assert v["signal"] == "torque" and v["rms_procedure"] is not None
    for name in ("20rpm.csv", "n150rpm.csv"):
        assert val[name]["rms_nls"] < 0.3e-3, val[name]  # torque noise 0.19e-3 N m + quantum
    assert "validation" in (out / "summary.txt").read_text()
    # the procedure's side of the table is its Eq. 4.3 map (the classical model's estimate)
    rows = {c["parameter"]: c for c in rep["comparison_with_truth"]}
    assert {"Tc", "Ts", "sigma2", "vs"} <= set(rows)
    for name in ("Tc", "Ts", "sigma2", "vs"):
        assert rows[name]["procedure"] is not None, rows[name]
    # a fitted log through simulate_log = the fit's residual for it
    from servoforge.identify.nls.report import run_nls
    from servoforge.identify.report import run_procedure

    man = load_manifest(man_path)
    proc = run_procedure(man)
    run = run_nls(man, proc, [])
    f = run.result.fit
    pb = run.result.problems[0]
    s = simulate_log(
        pb.log, run.result.params, run.result.rigs[pb.rig.name], v_eps=run.result.smoothing["v_eps"]
    )
    # the same CasADi Function on the same data: equal to round-off
    np.testing.assert_allclose(s.residual, f.residuals[0], rtol=0, atol=1e-15)


def test_classical_plots_written(classical_run):
    """The NLS figures of the classical model: measured vs fitted with residuals for a log
    of each fitted kind, the Stribeck curve over the map points, the held-out logs; no
    sigma0(z) band (the classical model has no bristles)."""
    rc, _, out = classical_run
    assert rc == 0
    plots = {p.name for p in (out / "plots").iterdir()}
    want = {
        "nls_fit_constant_speed.png",
        "nls_fit_position_square_accel.png",
        "nls_stribeck.png",
        "validation_20rpm.png",
        "validation_n150rpm.png",
        "validation_square_accel_neg.png",
    }
    assert want <= plots, plots
    assert "nls_sigma0_z.png" not in plots
    for name in want:
        data = (out / "plots" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
