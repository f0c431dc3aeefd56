"""Oracles for two NLS mutations that survived ``check`` and the suite (issue 20): the model
selection's BIC on the plain sample count instead of the effective one, and the T_S >= T_C
bound removed. Only public names of ``servoforge.identify.nls`` (``fit_nls`` and its
result's fields): the module is being turned into a package."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.identify.nls import fit_nls
from servoforge.models.params import LuGreParams
from servoforge.models.paramset import load_parameter_file


def _iat_direct(r: np.ndarray) -> float:
    """Integrated autocorrelation time by Geyer's initial positive sequence, from the
    autocorrelation summed directly (no FFT): tau = 1 + 2 sum_k rho_k over the pairs
    rho_(2m-1) + rho_(2m) while they are positive."""
    r = r - r.mean()
    n = r.size
    c0 = r @ r
    tau = 1.0
    for k in range(1, n - 1, 2):
        pair = (r[:-k] @ r[k:] + r[: -k - 1] @ r[k + 1 :]) / c0
        if pair <= 0:
            break
        tau += 2 * pair
    return min(tau, n)


@pytest.fixture(scope="module")
def selection(tmp_path_factory, axis_b_virtual):
    """Both sigma_0 laws fitted to one sliding sine of the virtual axis B (truth known), the
    Stribeck parameters held at the truth: the bristle law is what the logs must choose."""
    tmp = tmp_path_factory.mktemp("bic")
    sine = ["sine/sine_8pct.csv"]
    man = axis_b_virtual.manifest(
        tmp,
        axis_b_virtual.log(sine, "sine_torque", "fixed", "frequency = 2.0\n"),
        fit='free = ["k1", "k2", "k3", "sigma1"]',
        files=sine,
    )
    m = load_manifest(man)
    truth = load_parameter_file(tmp / "truth.toml").friction
    return fit_nls(m, [read_log(e) for e in m.logs], truth)


def test_bic_uses_the_effective_sample_size(selection):
    """BIC = n_eff ln(SSR/N) + k ln(n_eff) (module docstring), both laws on the same n_eff,
    worked here from the fits' own SSR, N and parameter counts; n_eff = sum N_i / tau_i from
    an independent autocorrelation time of the fitted residual (well below N: correlated)."""
    res = selection
    sel = res.selection
    fz, fc = res.fits["z"], res.fits["constant"]
    assert fz.success and fc.success  # both converged: BIC without the predicted-cost branch
    # tau of the residual: the weight is one scale per log, which tau does not see
    (r,) = fz.residuals
    n_eff = r.size / _iat_direct(np.asarray(r, float))
    assert_allclose(sel["effective_samples"], n_eff, rtol=1e-9)  # same sums, other order
    assert n_eff < 0.7 * fz.n  # the logs' residuals are correlated: n_eff is not N
    for key, f in (("bic_sigma0_z", fz), ("bic_constant", fc)):
        bic = n_eff * math.log(f.ssr / f.n) + len(f.names) * math.log(n_eff)
        # 1e-3: the selection's n_eff is the z law's first (iteration-capped) solve's, the
        # reported one the converged fit's: 851.55 against 851.73 here (BIC 2e-4 apart); on
        # N = 1499 instead of n_eff the BIC moves by 80 %
        assert_allclose(sel[key], bic, rtol=1e-3, err_msg=key)
    assert_allclose(sel["delta_bic"], sel["bic_constant"] - sel["bic_sigma0_z"], rtol=1e-12)
    # the truth has sigma_0(z) (k2 = 4.4): the z law is kept, by far more than the threshold
    assert res.chosen == "z" and sel["delta_bic"] > 10 * sel["threshold"]


#: a friction curve *rising* to T_C at speed (T_S < T_C: no Stribeck dip), which Eq. 4.3
#: with T_S >= T_C cannot follow: the fit must stop on the bound T_S = T_C
RISING = dict(Tc=0.0187, Ts=0.0150, sigma2=3.79e-4, vs=3.67)


def _constant_speed_logs(folder: Path, seed: int = 7) -> list[str]:
    """Constant-speed trace logs of a free link (J a = 0: torque = friction), +-5..300 rpm,
    0.5 s at 2 ms, torque noise 0.2 % of rated, quantized like the bundled logs."""
    rng = np.random.default_rng(seed)
    rated, cpr, p = 0.095, 65536, RISING
    names = []
    for rpm in (5, 15, 30, 50, 100, 300):
        for sgn in (1, -1):
            v = sgn * rpm * 2 * math.pi / 60
            t = np.arange(250) * 2e-3
            pos = np.round(v * t / (2 * math.pi) * cpr)
            s = p["Tc"] + (p["Ts"] - p["Tc"]) * math.exp(-((v / p["vs"]) ** 2))
            torque = np.sign(v) * s + p["sigma2"] * v + rng.normal(0, 2e-4, t.size)
            pct = np.round(torque / rated * 1000) / 10
            rows = [f"{1e3 * a:.3f};{int(b)};{c:.1f}" for a, b, c in zip(t, pos, pct, strict=True)]
            name = f"cs_{'n' if sgn < 0 else ''}{rpm}rpm.csv"
            head = ["Recorder export;synthetic", "Time;Position actual value;Torque actual value"]
            (folder / name).write_text("\n".join([*head, "ms;counts;%", *rows]) + "\n")
            names.append(name)
    return names


def test_ts_not_below_tc(tmp_path, axis_b_virtual):
    """Logs whose friction rises with speed (T_S < T_C): the fitted T_S stops on T_C, named
    at its bound, instead of going below it (the classical model, Eq. 4.3: the bound is the
    same internal T_S - T_C >= 0 of the LuGre fit)."""
    files = _constant_speed_logs(tmp_path)
    man = axis_b_virtual.manifest(
        tmp_path, axis_b_virtual.log(files, "constant_speed", "free"), fit='model = "classical"'
    )
    m = load_manifest(man)
    start = LuGreParams(Tc=0.018, Ts=0.02, sigma2=3e-4, vs=3.0, sigma0=1e3, sigma1=0.05)
    fit = fit_nls(m, [read_log(e) for e in m.logs], start).fit
    assert fit.success
    assert "Ts" in fit.at_bound
    assert fit.estimate["Ts"] == fit.estimate["Tc"]  # on the bound exactly: T_S - T_C = 0
    assert fit.interval.get("Ts") is None  # no interval for a parameter at its bound
