"""The NLS discretization (Radau IIA sub-steps) against a tight CVODES simulation."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.identify.nls.steps import (
    N_SENS,
    position_log_function,
    substeps_for,
    torque_log_function,
)
from servoforge.models.friction import friction_vector
from servoforge.models.integrate import integrate_ode
from servoforge.models.paramset import load_parameter_file, load_preset
from servoforge.models.rig import rig_lugre_function

EX = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"
Q = 2 * math.pi / 65536  # one count of the bundled logs [rad]


@pytest.fixture(scope="module")
def setup():
    man = load_manifest(EX / "manifest.toml")
    truth = load_parameter_file(EX / "truth.toml")
    logs = {e.path.name: e for e in man.logs}
    return logs, friction_vector(truth.friction), truth.rig


def _cvodes(log, pf, pr):
    t, tq = log.t, log["torque"]
    u = ca.interpolant("u", "linear", [t], tq)
    f = rig_lugre_function()
    return integrate_ode(
        f,
        [0.0, 0.0, 0.0],
        t,
        u=lambda s: u(s),
        params=[pr, pf],
        breaks=list(t[1:-1]),
        rtol=1e-10,
        atol=1e-13,
    )


def _radau(log, pf, pr, m):
    t, tq = log.t, log["torque"]
    n = t.size - 1
    F = position_log_function(n, m, sens=False)
    th, _ = F([0, 0, 0], np.vstack([tq[:-1], tq[1:]]), np.diff(t)[None], np.zeros((3, n)), pr, pf)
    return np.array(th).ravel()


def test_radau_against_cvodes_sliding_sine(setup):
    """25 % sine (sticks and slides 4,000 counts): sub-steps of 0.25 ms stay below 0.5 count
    RMS of CVODES at rtol 1e-10 on the same piecewise-linear torque (the logs' quantum is 1
    count and their input-noise residual ~30 counts), and the error falls with the sub-step at
    an order near 3 (Radau IIA 2-stage)."""
    logs, pf, rig = setup
    log = read_log(logs["sine_25pct.csv"])
    pr = np.array([rig.J_m, rig.K_C])
    ref = _cvodes(log, pf, pr)[1:, 0]
    m = substeps_for(log.dt)
    assert m == 4
    e4 = _radau(log, pf, pr, 4) - ref
    e8 = _radau(log, pf, pr, 8) - ref
    rms4, rms8 = (float(np.sqrt(np.mean(e**2))) / Q for e in (e4, e8))
    assert rms4 < 0.5
    # observed order log2(rms4 / rms8) ~ 3.3; 2.5 leaves margin for the kinks at stick/slip
    assert math.log2(rms4 / rms8) > 2.5


def test_radau_against_cvodes_step(setup):
    """A 10 % torque step at 125 us (one sub-step per sample, step ~40x the 28 us bristle
    damping time constant: L-stability at work): within 0.01 count of CVODES."""
    logs, pf, rig = setup
    log = read_log(logs["step_10pct.csv"])
    pr = np.array([rig.J_m, rig.K_C])
    ref = _cvodes(log, pf, pr)[1:, 0]
    e = _radau(log, pf, pr, substeps_for(log.dt)) - ref
    assert np.max(np.abs(e)) / Q < 0.01


def test_sensitivities_match_finite_differences(setup):
    """The Radau step's implicit-function-theorem sensitivities equal central differences
    of the computed map (relative 1e-5: the differences' own truncation at step 1e-5)."""
    logs, pf, rig = setup
    log = read_log(logs["sine_10pct.csv"])
    t, tq = log.t[:400], log["torque"][:400]
    n = t.size - 1
    F = position_log_function(n, 4)
    args = ([0, 0, 0], np.vstack([tq[:-1], tq[1:]]), np.diff(t)[None], np.zeros((3, n)))
    pr = np.array([rig.J_m, rig.K_C])
    _, d = F(*args, pr, pf)
    d = np.array(d)
    assert d.shape == (n, N_SENS)
    pv = np.concatenate([pr, pf])
    for j in (0, 2, 3, 6, 7, 8, 9):  # J_m, T_C, T_S, k1, k2, k3, sigma1
        h = 1e-5 * abs(pv[j])
        hi, lo = pv.copy(), pv.copy()
        hi[j] += h
        lo[j] -= h
        fd = (
            np.array(F(*args, hi[:2], hi[2:])[0]).ravel()
            - np.array(F(*args, lo[:2], lo[2:])[0]).ravel()
        ) / (2 * h)
        scale = np.max(np.abs(fd))
        assert scale > 0
        np.testing.assert_allclose(d[:, j], fd, atol=1e-5 * scale, rtol=0)


def test_torque_residual_is_zero_on_exact_motion(setup):
    """Along an exact constant-speed motion with the model's steady torque the torque
    residual vanishes once z has settled (the steady state of Eq. 4.5 is the Stribeck curve):
    below 1e-6 of T_C after the burn-in."""
    logs, pf, rig = setup
    n = 500
    v = np.full(n, 2.0)  # rad/s, below v_s: the Stribeck dip
    pr = np.array([rig.J_m, 0.0])
    from servoforge.models.friction import lugre_steady_state_function

    T = float(lugre_steady_state_function()(2.0, pf))
    F = torque_log_function(n, 8)
    r, _ = F(
        np.zeros((1, n)),
        v[None],
        np.zeros((1, n)),
        np.full((1, n), T),
        np.full((1, n - 1), 2e-3),
        pr,
        pf,
    )
    r = np.array(r).ravel()
    assert np.max(np.abs(r[50:])) < 1e-6 * pf[0]


def test_compiled_steps_equal_the_interpreter_and_are_cached(tmp_path, monkeypatch):
    """The per-sample step compiled to C (identify/nls/compiled.py) gives the SX
    interpreter's values (same IEEE operations in the same order, no fast-math: equal to
    1e-15 relative), is cached on disk under SERVOFORGE_CACHE and loaded from there without
    compiling again, and falls back to the interpreter when disabled."""
    import shutil
    import subprocess

    from servoforge.identify.nls import compiled as comp
    from servoforge.identify.nls.steps import N_SENS, rig_step_function

    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("SERVOFORGE_CACHE", str(tmp_path))
    monkeypatch.setattr(comp, "_LOADED", {})
    f = rig_step_function(2, "foh", sens=True)
    g = comp.compiled(f)
    assert g is not f and len(list(tmp_path.glob("nls-*.so"))) == 1
    rng = np.random.default_rng(3)
    pf = np.array(friction_vector(load_preset("axis-b").friction)).ravel()
    args = (rng.normal(size=3) * 1e-3, rng.normal(size=3 * N_SENS), [0.01, 0.012], 1e-3)
    for a, b in zip(f(*args, [1.66e-6, 0.0158], pf), g(*args, [1.66e-6, 0.0158], pf), strict=True):
        np.testing.assert_allclose(np.array(b), np.array(a), rtol=1e-15, atol=0)  # same ops

    def no_compiler(*a, **k):
        raise AssertionError("compiled again despite the cache")

    monkeypatch.setattr(comp, "_LOADED", {})
    monkeypatch.setattr(subprocess, "run", no_compiler)
    assert comp.compiled(f) is not f  # loaded from the cache
    comp.set_enabled(False)
    try:
        assert comp.compiled(f) is f
    finally:
        comp.set_enabled(True)
