"""Realizations of the virtual rig, the coverage-study smoke run, and the coarse sensor.

The full study (20 realizations of the bundled set) is ``python benchmarks/coverage_nls.py
--coverage``; here 3 realizations of a reduced set check that the machinery runs, that the
realizations really differ, and that every NLS error stays within a few standard errors.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from servoforge.identify.manifest import load_manifest
from servoforge.identify.nls.report import run_nls
from servoforge.identify.report import run_procedure
from servoforge.identify.virtual_rig import (
    RigSettings,
    _disturbance,
    experiments,
    simulate_experiment,
    write_rig_dataset,
)
from servoforge.models.errors import InputError
from servoforge.models.paramset import load_preset

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "coverage_nls.py"
_spec = importlib.util.spec_from_file_location("sf_coverage_nls", _PATH)
cov = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = cov
_spec.loader.exec_module(cov)

_REDUCED = RigSettings(
    speeds_rpm=(5, 15, 30, 50, 100, 300), amplitudes_pct=(2, 5, 10, 15, 20, 27), step_pct=(10.0,)
)


def _exp(kind: str, settings: RigSettings):
    return next(e for e in experiments(settings) if e.kind == kind)


def test_default_settings_draw_nothing_new():
    """Realizations are off by default: the bundled data stay what they were (the default
    settings draw the same measurement noise and give the same counts as a run that asks
    for no offset and no process noise explicitly)."""
    ps = load_preset("axis-b")
    s0 = dataclasses.replace(_REDUCED, sine_periods=0.5)
    s1 = dataclasses.replace(s0, random_offset=False, process_noise=0.0)
    e = _exp("sine_torque", s0)
    a = simulate_experiment(e, ps.friction, ps.rig, s0)
    b = simulate_experiment(e, ps.friction, ps.rig, s1)
    np.testing.assert_array_equal(a["counts"], b["counts"])
    np.testing.assert_array_equal(a["torque_pct"], b["torque_pct"])


def test_disturbance_rms_and_seeding():
    """The process noise is a sum of 24 sinusoids of random frequency and phase whose RMS is
    process_noise x rated torque (closed form: n a^2 / 2 with a = rms sqrt(2/n)); the same
    seed gives the same disturbance, another seed another one."""
    import casadi as ca

    s = RigSettings(process_noise=0.001)
    t = ca.SX.sym("t")
    rated = 0.095
    f1 = ca.Function("d", [t], [_disturbance(s, rated, np.random.default_rng(1))(t)])
    f1b = ca.Function("d", [t], [_disturbance(s, rated, np.random.default_rng(1))(t)])
    f2 = ca.Function("d", [t], [_disturbance(s, rated, np.random.default_rng(2))(t)])
    tt = np.linspace(0.0, 200.0, 400001)
    d1 = np.array(f1.map(tt.size)(tt)).ravel()
    # 200 s holds >= 100 periods of the slowest component: the sample RMS is within a few %
    # of the closed form (cross terms average out as 1 / (f_i - f_j) T)
    np.testing.assert_allclose(np.sqrt(np.mean(d1**2)), 0.001 * rated, rtol=0.05)
    np.testing.assert_array_equal(d1[:100], np.array(f1b.map(100)(tt[:100])).ravel())
    assert np.max(np.abs(d1[:100] - np.array(f2.map(100)(tt[:100])).ravel())) > 1e-6 * rated


def test_realizations_differ_in_offset_and_motion():
    """Two seeds with random offsets and process noise: the free link's first count differs
    by an integer offset up to half a revolution, the fixed rig's by a sub-count phase only
    (its position is zeroed at the spring's rest), and the motion itself differs (process
    noise on the applied torque), while the logged torque of an open-loop sine is the same
    command up to measurement noise."""
    ps = load_preset("axis-b")
    base = dataclasses.replace(_REDUCED, sine_periods=0.5, torque_noise=0.0)
    r = [cov.realization_settings(k, base) for k in (0, 1)]
    cs = dataclasses.replace(_exp("constant_speed", base), t_end=0.6)
    free = [simulate_experiment(cs, ps.friction, ps.rig, s) for s in r]
    assert abs(free[0]["counts"][0] - free[1]["counts"][0]) > 10
    sine = _exp("sine_torque", base)
    fx = [simulate_experiment(sine, ps.friction, ps.rig, s) for s in r]
    assert abs(int(fx[0]["counts"][0])) <= 1 and abs(int(fx[1]["counts"][0])) <= 1
    # the applied torque differs by the disturbance: the true motions differ by more than
    # the integration tolerance (atol 1e-12 rad), by about the disturbance / stiffness
    dth = np.max(np.abs(fx[0]["theta"] - fx[1]["theta"]))
    assert dth > 1e-7
    # no measurement noise here: the logged torques are the same command, rounded
    np.testing.assert_array_equal(fx[0]["torque_pct"], fx[1]["torque_pct"])


def test_coverage_smoke_three_realizations():
    """3 realizations of the reduced set through the coverage study's own function: none
    fails, every realization differs (first counts and estimates), every NLS error is within
    5 of its standard errors (3 realizations cannot test 16/20 coverage; 5 SE bounds a
    miscalibration of the intervals by more than ~2.5x at this sample size; on this 4-sine
    set, with two sliding sines, k2 of realization 0 is -1.2 % at -4.6 SE, while the full
    study's intervals cover k2 17 times in 20), and the table prints a row per parameter."""
    small = dataclasses.replace(
        _REDUCED, speeds_rpm=(5, 20, 100, 300), amplitudes_pct=(2, 10, 20, 27)
    )
    # sigma0(z) only (the model selection has its own tests): one solve per realization
    res = [cov.run_realization(k, small, sigma0="z") for k in range(3)]
    assert not any(r["failed"] for r in res)
    firsts = {tuple(r["first_counts"]) for r in res}
    assert len(firsts) == 3
    for nm in ("Tc", "k1", "sigma1"):
        vals = {r["rows"][nm]["nls"] for r in res}
        assert len(vals) == 3
    for r in res:
        for nm, row in r["rows"].items():
            if row["undetermined"] or row["se"] is None:
                continue
            z = (row["nls"] - row["truth"]) / row["se"]
            assert abs(z) <= 5.0, (nm, z)
    table = cov.coverage_table(res)
    assert len(table) == 1 + len(res[0]["rows"]) + 1
    assert all("/3" in line for line in table[1:-1])


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """A reduced coarse-sensor set: 4,096 counts/rev, steps at 1 kHz, torque noise 2 % of T_C;
    the 2 % and 5 % sines and the 10 % step move the motor by about one count."""
    ps = load_preset("axis-b")
    rig = dataclasses.replace(ps.rig, counts_per_rev=4096.0)
    st = dataclasses.replace(
        _REDUCED,
        torque_noise=0.02 * ps.friction.Tc / ps.rig.rated_torque,
        step_dt=1e-3,
    )
    out = write_rig_dataset(
        ps.replace(rig=rig),
        tmp_path_factory.mktemp("coarse") / "s",
        st,
        only=("constant_speed", "sine_torque", "step_torque"),
    )
    return load_manifest(out / "manifest.toml")


def test_coarse_sensor_logs_at_the_resolution_limit_are_skipped_not_refused(coarse):
    """The procedure skips the sub-count sine and the one-count step with a warning each (no
    refusal of the manifest); with --strict the first of them is refused, naming it."""
    proc = run_procedure(coarse)
    files = {d["file"] for d in proc.skipped_logs}
    assert "sine/sine_2pct.csv" in files
    assert "step/step_10pct.csv" in files
    assert proc.params is not None
    with pytest.raises(InputError) as ei:
        run_procedure(coarse, strict=True)
    assert "sine_2pct" in str(ei.value.path) or "step_10pct" in str(ei.value.path)


@pytest.fixture(scope="module")
def coarse_full(tmp_path_factory):
    """The issue's coarse-sensor set: the full bundled experiment set (Table 4.5 amplitudes,
    30 constant speeds, three steps) at 4,096 counts/rev, steps at 1 kHz, torque noise 2 % of
    T_C (benchmarks/coverage_nls.py's ``sensor-4096``)."""
    ps = load_preset("axis-b")
    rig = dataclasses.replace(ps.rig, counts_per_rev=4096.0)
    st = dataclasses.replace(
        RigSettings(), torque_noise=0.02 * ps.friction.Tc / ps.rig.rated_torque, step_dt=1e-3
    )
    out = write_rig_dataset(
        ps.replace(rig=rig),
        tmp_path_factory.mktemp("coarse_full") / "s",
        st,
        only=("constant_speed", "sine_torque", "step_torque"),
    )
    return load_manifest(out / "manifest.toml")


def test_coarse_sensor_nls_runs_and_flags_k3(coarse):
    """--method nls on the coarse set: the procedure gives no sigma_1 (its step is skipped),
    the fit starts sigma_1 at the bristle's critical damping and converges, fits the step
    log the procedure skipped, and flags k3 (4 mrad, 2.6 counts at 4,096 counts/rev)
    undetermined. (On this reduced set, six sines and one sliding, k1 is -7 % at -5.3 SE and
    sigma_1 -17 % at -4.5 SE: too few logs for the coarse encoder, and not flagged; the
    issue's bounds are scored on the full set below.)"""
    proc = run_procedure(coarse)
    run = run_nls(coarse, proc, [])
    assert not run.failed
    fitted = {pb.name for pb in run.result.problems}
    assert any("step_10pct" in n for n in fitted)
    k3_flag = run.result.fit.undetermined.get("k3") if run.result.chosen == "z" else "constant"
    assert k3_flag is not None
    assert run.start.sigma1 == pytest.approx(
        2 * math.sqrt((proc.sigma0_fit.k1 + proc.sigma0_fit.k2) * 1.66e-6), rel=1e-9
    )  # the rule of nls_start, to round-off


def test_coarse_sensor_full_set_within_the_bounds(coarse_full):
    """The issue's coarse-sensor set: k3 is flagged undetermined, and every parameter the
    report declares determined is within the issue's bounds (T_C, T_S, sigma_2 3 %; v_s,
    sigma_1, k1, k2 10 %) and within 3 standard errors of the truth. The fit's weights are
    iterated to a fixed point: from the first pass alone the sliding sines kept the weight of
    a start tens of counts off, and k1 came out -19 %, sigma_1 -32 %."""
    run = run_nls(coarse_full, run_procedure(coarse_full), [])
    assert not run.failed
    assert run.result.chosen == "z"
    f = run.result.fit
    assert "k3" in f.undetermined
    truth = load_preset("axis-b").friction
    scored = 0
    for nm in f.names:
        if nm in f.undetermined or f.se.get(nm) is None:
            continue
        tv = getattr(truth, nm)
        tol = 0.03 if nm in ("Tc", "Ts", "sigma2") else 0.10
        assert abs(f.estimate[nm] / tv - 1) <= tol, (nm, f.estimate[nm], tv)
        assert abs(f.estimate[nm] - tv) <= 3 * f.se[nm], (nm, (f.estimate[nm] - tv) / f.se[nm])
        scored += 1
    assert scored == 7


def test_stiff_sets_of_the_coverage_study_are_the_stiff_benchmark_sets():
    """``--stiff-sets``: the set and its velocity-loop scale come from stiff_sets.py."""
    from servoforge.identify.virtual_rig import RigSettings

    base = RigSettings()
    ps, st = cov._stiff("stiff-6x-light", base)
    assert ps.rig.K_C == 6 * 0.01577 and ps.rig.J_m == 1.5 * 1.66e-6
    assert st.kv == 3.0 * base.kv and st.seed == base.seed
    ps2, st2 = cov._stiff("stiff-crash", base)
    assert ps2.rig.K_C == 0.18 and st2.kv == base.kv
    with pytest.raises(SystemExit, match="unknown stiff set"):
        cov._stiff("nope", base)
