"""The velocity of constant-speed torque residuals (issue 16 item 5: a same-sign T_C bias).

Oracles: the local least-squares slope's exactness on polynomials and its closed-form noise
variance; and the estimating equation of the fit at the truth (its score J^T r, which is zero
in expectation for an unbiased fit) on constant-speed logs whose torque is exact and whose
position carries only the encoder's rounding.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from servoforge.identify.logs import read_log
from servoforge.identify.manifest import FitSpec, load_manifest
from servoforge.identify.nls import log_residual, prepare_logs
from servoforge.identify.nls.problems import (
    central_differences,
    smoothed_velocity,
    torque_log_motion,
)
from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
from servoforge.models.friction import FRICTION_P, friction_vector
from servoforge.models.paramset import load_preset
from servoforge.models.rig import RIG_P


def test_local_slope_is_exact_on_lines_and_on_parabolas_at_symmetric_windows():
    rng = np.random.default_rng(7)
    # non-uniform times: a line is reproduced exactly everywhere (also the cut windows)
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, 400))
    th = 3.0 + 2.5 * (t - t[0])
    np.testing.assert_allclose(smoothed_velocity(th, t, 0.02), 2.5, rtol=1e-9)
    # uniform times, a parabola: exact at the symmetric (interior) windows, h = 10 samples
    t = np.arange(400) * 1e-3
    th = 1.0 + 0.5 * t + 4.0 * t**2
    v = smoothed_velocity(th, t, 0.02)
    inner = slice(10, -10)
    np.testing.assert_allclose(v[inner], (0.5 + 8.0 * t[1:-1])[inner], rtol=1e-9, atol=1e-12)


def test_local_slope_noise_has_the_closed_form_variance():
    """Rounding-like independent errors (s^2 = q^2/12): variance 12 s^2 / (dt^2 W (W^2 - 1))
    against s^2 / (2 dt^2) for the central difference. 40 000 samples, neighbouring slopes
    share W - 1 samples: ~40 000 / 11 independent values, so the variance is known to
    ~sqrt(2 * 11 / 40 000) = 2.3 %; 10 % is > 4 of those."""
    rng = np.random.default_rng(11)
    dt, q = 2e-3, 1e-4
    t = np.arange(40_000) * dt
    th = 0.3 * t + rng.uniform(-q / 2, q / 2, t.size)
    s2 = q * q / 12
    W = 11  # span 0.02 s at 2 ms: h = 5
    v = smoothed_velocity(th, t, 0.02)[W:-W]
    assert np.var(v - 0.3) == pytest.approx(12 * s2 / (dt**2 * W * (W**2 - 1)), rel=0.10)
    vc, _ = central_differences(th, t)
    assert np.var(vc - 0.3) == pytest.approx(s2 / (2 * dt**2), rel=0.10)


def test_only_constant_speed_logs_get_the_window():
    t = np.arange(200) * 2e-3
    th = np.round((0.7 * t + 0.01 * np.sin(40 * t)) / 1e-4) * 1e-4
    spec = FitSpec()
    vc, ac = central_differences(th, t)
    v, a = torque_log_motion("constant_speed", th, t, spec)
    np.testing.assert_array_equal(v, smoothed_velocity(th, t, spec.velocity_window))
    np.testing.assert_array_equal(a, ac)
    for kind in ("closed_loop_run", "position_square_accel"):
        v2, _ = torque_log_motion(kind, th, t, spec)
        np.testing.assert_array_equal(v2, vc)
    v0, _ = torque_log_motion("constant_speed", th, t, dataclasses.replace(spec, velocity_window=0))
    np.testing.assert_array_equal(v0, vc)


@pytest.fixture(scope="module")
def quantized_runs(tmp_path_factory):
    """Constant-speed runs of axis B with exact torque and rounded positions (8 phases)."""
    d = tmp_path_factory.mktemp("eiv")
    ps = load_preset("axis-b")
    st = RigSettings(speeds_rpm=(10.0, 40.0), ideal_sensor=True)
    write_rig_dataset(ps, d, st, only=("constant_speed",))
    ideal = {f: f.read_text().splitlines() for f in (d / "stribeck").glob("*.csv")}
    out = []
    for phase in np.arange(8) / 8:
        sub = d / f"p{phase}"
        shutil.copytree(d, sub, ignore=shutil.ignore_patterns("p*"))
        for f, lines in ideal.items():
            rows = []
            for ln in lines:
                parts = ln.split(";")
                try:
                    float(parts[0])
                    parts[1] = str(int(np.floor(float(parts[1]) + phase + 0.5)))
                except (ValueError, IndexError):
                    pass  # header rows
                rows.append(";".join(parts))
            (sub / "stribeck" / f.name).write_text("\n".join(rows) + "\n")
        out.append(load_manifest(sub / "manifest.toml"))
    pv = np.concatenate([[ps.rig.J_m, 0.0], friction_vector(ps.friction)])
    return out, pv


def _score(manifests, pv, window):
    """Mean over the phases of the summed per-sample score J^T r / N of every log."""
    total = 0.0
    for man in manifests:
        spec = dataclasses.replace(man.fit, velocity_window=window)
        for e in man.logs:
            (pb,) = prepare_logs([read_log(e)], spec)
            _, r, J = log_residual(pb, pv, jac=True)
            total = total + np.asarray(J).T @ r / r.size
    return total / len(manifests)


def test_fit_score_at_the_truth_is_not_biased_by_the_encoder_rounding(quantized_runs):
    """The torque is exact, the positions are rounded to counts: J^T r at the truth is what
    the rounding alone pushes the estimate by, and an unbiased fit has it zero on average
    over the encoder's sub-count phase. With central-difference velocities the rounding
    reaches the bristle state and its rate (and through them the regressors of T_C,
    sigma_2, sigma_1): T_C's score is -1.0 to -1.2e-6 at each of 8 phases, sigma_1's
    8.9e-8 (errors in variables: the same-sign T_C bias of the coverage study). With the
    local slope over 20 ms each phase's T_C score is within +-7e-8 of either sign, and the
    phase means are 15x (sigma_2), 70x (T_C) and 110x (sigma_1) smaller (measured); the
    test asks 10x."""
    manifests, pv = quantized_runs
    col = {n: len(RIG_P) + i for i, n in enumerate(FRICTION_P)}
    central = _score(manifests, pv, 0.0)
    window = _score(manifests, pv, manifests[0].fit.velocity_window)
    for name in ("Tc", "sigma2", "sigma1"):
        j = col[name]
        assert abs(central[j]) > 0, name
        assert abs(window[j]) < 0.1 * abs(central[j]), (name, window[j], central[j])
