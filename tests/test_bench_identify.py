"""The identification benchmark's baseline is the NLS model, and the script runs (smoke).

The full benchmark (both fits to the end, about 5 min of CPU) is ``python
benchmarks/bench_identify.py``; here: its numpy twin of the rig ODE against the CasADi model
(``models.rig`` through the NLS discretization), its analytic state Jacobian against finite
differences, and a smoke run on tiny logs with the baseline capped at 2 iterations.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from servoforge.identify.nls import log_residual
from servoforge.models.friction import friction_vector

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_identify.py"
_spec = importlib.util.spec_from_file_location("sf_bench_identify", _PATH)
bench = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = bench
_spec.loader.exec_module(bench)


@pytest.fixture(scope="module")
def sliding(tmp_path_factory):
    """One period of the 25 % sine (499 samples): presliding, then sliding after the first
    reversal, where the NLS discretization error is largest."""
    return bench.make_problems(tmp_path_factory.mktemp("bench"), 1.0, (25.0,))


def test_twin_is_the_nls_model(sliding):
    """Independent twins: solve_ivp Radau (rtol 1e-6) on the numpy right-hand side against the
    NLS's Radau IIA sub-steps of ``models.rig``. The difference must be the NLS's own
    discretization error: it falls like h^3 (2-stage Radau IIA, order 3) as the sub-step is
    halved, down to a small fraction of a count. A model difference (a dropped term, a wrong
    sign) would stay put instead."""
    ps, probs = sliding
    q = bench.quantum(ps)
    pr = np.array([ps.rig.J_m, ps.rig.K_C])
    pf = friction_vector(ps.friction)
    pv = np.concatenate([pr, pf])
    twin = [bench.simulate_twin(pb, pr, pf) for pb in probs]
    # the sliding log moves thousands of counts: the comparison is not trivially small
    assert np.max(np.abs(probs[0].data["y"])) / q > 1000
    err = {}
    for m in (8, 16):
        d = [
            log_residual(dataclasses.replace(pb, substeps=m), pv, jac=False)[0] - tw
            for pb, tw in zip(probs, twin, strict=True)
        ]
        err[m] = max(float(np.max(np.abs(x))) for x in d) / q
    # 0.1 count at 16 sub-steps (62.5 us): the benchmark's "CasADi fine" fit; measured 0.08
    assert err[16] < 0.1
    # order 3: halving the sub-step divides the error by ~8 (measured 8.5; 5 allows for the
    # twin's own rtol-1e-6 error, ~1e-4 count, and the non-smooth stick-slip points)
    assert err[8] / err[16] > 5.0


def test_twin_jacobian_matches_differences(sliding):
    """The analytic state Jacobian given to Radau equals central differences of the twin's
    right-hand side, in presliding and in sliding, both directions (a wrong ``jac=`` would
    only slow the baseline down, but the speed-up claimed must be a correct one)."""
    ps, _ = sliding
    pr = np.array([ps.rig.J_m, ps.rig.K_C])
    f, jac = bench.twin(pr, friction_vector(ps.friction))
    for x in ([1e-3, 2e-3, 3e-3], [0.2, -5.0, -6e-3], [0.05, 0.4, 2e-3], [-0.1, 8.0, 9e-3]):
        x = np.array(x)
        num = np.empty((3, 3))
        for j in range(3):
            h = 1e-7 * max(abs(x[j]), 1e-3)
            e = np.zeros(3)
            e[j] = h
            num[:, j] = (
                np.array(f(0.0, x + e, 0.01, 0.1)) - np.array(f(0.0, x - e, 0.01, 0.1))
            ) / (2 * h)
        # central differences with relative step 1e-7: truncation and round-off ~1e-7 of
        # the largest entry of each row (rows differ by 1e4 in scale: compare row-scaled)
        row = np.max(np.abs(num), axis=1, keepdims=True)
        np.testing.assert_allclose(jac(0.0, x, 0.01, 0.1) / row, num / row, rtol=0, atol=1e-6)


def test_smoke_run_prints_the_comparison(capsys):
    """The whole script on tiny logs (baseline capped at 2 iterations): every line the
    closing note quotes is printed."""
    assert bench.main(["--smoke"]) == 0
    out = capsys.readouterr().out
    for needle in (
        "model check at the truth",
        "CasADi NLS",
        "scipy least_squares trf 2-point over solve_ivp Radau",
        "parameter errors vs truth",
        "speed-up scipy/CasADi:",
        "CasADi fit at 2x log length",
    ):
        assert needle in out
