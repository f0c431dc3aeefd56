"""Oracles for two test-kind mutations of ``benchmarks/mutations.py`` that no test caught:
the C library's own torque clamp on the negative side, and the two-sided lag sum of IDIM's
Newey-West covariance."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from servoforge.identify.idim import _hac

_PATH = Path(__file__).resolve().parent / "test_codegen_library.py"
_spec = importlib.util.spec_from_file_location("sf_codegen_library_tests", _PATH)
cg = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = cg
_spec.loader.exec_module(cg)


def test_newey_west_is_the_bartlett_weighted_double_sum():
    """S = sum_i sum_j w(|i - j|) g_i g_j^T with w(l) = 1 - l/(L + 1) (0 beyond L), the
    definition written out term by term (an independent twin of the lag loop)."""
    rng = np.random.default_rng(20)
    z, e, lag = rng.normal(size=(40, 3)), rng.normal(size=40), 4
    g = z * e[:, None]
    ref = np.zeros((3, 3))
    for i in range(40):
        for j in range(40):
            w = max(0.0, 1.0 - abs(i - j) / (lag + 1.0))
            ref += w * np.outer(g[i], g[j])
    # same sums in another order: rounding only
    assert_allclose(_hac(z, e, lag), ref, rtol=1e-12, atol=1e-12)


def test_library_clamp_limits_both_signs(tmp_path):
    """A controller limiting at 2 N m inside a library limited at 0.05 N m: the library's own
    clamp fires, at -0.05 for a negative command and +0.05 for a positive one (the Python
    twin agrees)."""
    cg.need("gcc")
    lib, cl = cg.make(tmp_path, ctrl=cg.fixture_controller(tmax=2.0), tl=(0.05, 0.05),
                      max_enc_step=1000)  # fmt: skip
    for enc in (900, -900):
        c, ref = cl.new(), cg.ReferenceController(lib)
        c.init([0, 0], [0, 0])
        ref.init([0, 0], [0, 0])
        o, r = c.step([enc, 0]), ref.step([enc, 0])
        assert abs(o.diag[4]) > 0.05  # the command is beyond the library's limit
        assert o.torque[0] == np.sign(o.diag[4]) * 0.05  # clamped exactly, with its sign
        assert o.status & cg.ST_SAT_L and r.status == o.status
        assert r.torque[0] == o.torque[0]


def test_integrated_autocorrelation_time_of_an_ar1_is_its_closed_form():
    """AR(1) r_k = phi r_(k-1) + e_k has rho_k = phi^k, so tau = 1 + 2 sum phi^k =
    (1 + phi) / (1 - phi): 3 at phi = 0.5 (the pairs' sum counted twice, the lag-0 term once)."""
    from scipy.signal import lfilter

    from servoforge.identify.nls.statistics import iat

    phi = 0.5
    e = np.random.default_rng(20).normal(size=200_000)
    r = lfilter([1.0], [1.0, -phi], e)
    # 10 %: over seeds 0..7 the estimate ranged 2.97..3.16 (sampling error of 2e5 samples,
    # at most 5.4 %); a pair sum counted once gives 2.0, a lag-0 term dropped 2.0 too
    assert_allclose(iat(r), (1 + phi) / (1 - phi), rtol=0.10)
    # white noise: tau = 1 (the initial positive sequence stops at the first pair)
    assert_allclose(iat(e), 1.0, atol=0.05)


def test_interval_quantile_is_two_sided():
    """The z of a two-sided level-L normal interval satisfies erf(z / sqrt 2) = L (math.erf,
    independent of scipy's inverse): 1.96 at 0.95, 2.576 at 0.99."""
    import math

    from servoforge.identify.nls.statistics import quantile

    for level in (0.5, 0.9, 0.95, 0.99):
        z = quantile(level)
        # the inverse CDF and erf agree to double rounding
        assert_allclose(math.erf(z / math.sqrt(2)), level, rtol=1e-12, err_msg=str(level))
