"""Issue 16 item 2: the per-direction + offset NLS fit and the direction-model selection.

Oracles: the bristle equilibrium at rest against the independent root finder of
:func:`servoforge.models.friction.rest_deflection` (brentq) and its closed form for a constant
sigma_0; the selection rule on hand-made costs; the input-error covariance against a Monte
Carlo of exact re-solves of a linear problem; and a reduced virtual set (``simulate rig``'s
simulator, per-direction friction and an offset) whose truth the fit must recover. The full
sets are in ``benchmarks/asym_sets.py``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from servoforge.identify.manifest import load_manifest
from servoforge.identify.nls.direction import Candidate, candidates, rank, resolved
from servoforge.identify.nls.problems import LogProblem, basis_input_shift
from servoforge.identify.nls.report import nls_summary_lines
from servoforge.identify.nls.statistics import input_error_covariance
from servoforge.identify.nls.steps import N_SENS, rest_state_function
from servoforge.identify.pipeline import run
from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
from servoforge.models.friction import FRICTION_P, friction_vector, rest_deflection
from servoforge.models.paramset import load_parameter_file

SETS = Path(__file__).resolve().parents[1] / "examples" / "virtual-sets"


def test_rest_state_matches_the_independent_root_finder():
    """sigma0(z0) z0 = T0 - K_C theta0 - offset: the unrolled Newton of the fit equals brentq's
    root (rest_deflection) to round-off, and its sensitivity equals central differences."""
    f = load_parameter_file(SETS / "asym10-offset20.toml").friction
    pf = friction_vector(f)
    pr = np.array([1.66e-6, 0.01577])
    fun = rest_state_function()
    for t0, th0 in ((0.0, 0.0), (0.01, 0.1), (-0.012, -0.05)):
        x0, S0 = (np.array(v).ravel() for v in fun(th0, t0, pr, pf))
        z_ref = rest_deflection(f, t0 - pr[1] * th0 - f.offset)
        # both solve the same scalar equation to double precision; 1e-12 relative covers
        # the Newton iterate's last rounding
        np.testing.assert_allclose(x0, [th0, 0.0, z_ref], rtol=1e-12, atol=1e-18)
        S = S0.reshape(N_SENS, 3).T  # column-major 3 x N_SENS
        p = np.concatenate([pr, pf])
        for j in (1, 2 + FRICTION_P.index("offset"), 2 + FRICTION_P.index("k2")):
            h = 1e-6 * max(abs(p[j]), 1e-3)
            pp, pm = p.copy(), p.copy()
            pp[j] += h
            pm[j] -= h
            zp = float(np.array(fun(th0, t0, pp[:2], pp[2:])[0])[2, 0])
            zm = float(np.array(fun(th0, t0, pm[:2], pm[2:])[0])[2, 0])
            # central differences: truncation O(h^2) ~ 1e-12 relative, rounding ~ eps/h
            np.testing.assert_allclose(S[2, j], (zp - zm) / (2 * h), rtol=1e-6, atol=1e-12)


def test_rest_state_constant_sigma0_closed_form():
    """Constant sigma_0 (k2 = 0): z0 = (T0 - K_C theta0 - offset) / sigma_0 exactly, and
    dz0/d offset = -1 / sigma_0."""
    pf = np.zeros(len(FRICTION_P))
    vals = dict(Tc=0.02, Ts=0.025, sigma2=4e-4, vs=3.0, k1=5.0, k2=0.0, k3=1.0, offset=3e-3)
    for n, v in vals.items():
        pf[FRICTION_P.index(n)] = v
    pr = np.array([1e-6, 0.02])
    x0, S0 = (np.array(v).ravel() for v in rest_state_function()(0.2, 0.01, pr, pf))
    # closed form; 1e-14 relative: one division and two subtractions in double precision
    np.testing.assert_allclose(x0[2], (0.01 - 0.02 * 0.2 - 3e-3) / 5.0, rtol=1e-14)
    S = S0.reshape(N_SENS, 3).T
    np.testing.assert_allclose(S[2, 2 + FRICTION_P.index("offset")], -1 / 5.0, rtol=1e-14)


def _fake(ssr: float, k: int, ok: bool = True, pred: float = 0.0):
    return SimpleNamespace(ssr=ssr, n=1000, names=["p"] * k, success=ok, predicted_decrease=pred)


def test_rank_keeps_the_simpler_model_unless_the_richer_earns_its_parameters():
    """BIC = n_eff ln(SSR/N) + k ln(n_eff): a richer candidate is kept only when it lowers BIC
    by more than the threshold; an unconverged candidate whose predicted minimum could
    change the choice leaves the ranking undecided."""
    sym, pdo = Candidate(False, False), Candidate(True, True)
    n_eff = 200.0
    pen = 5 * math.log(n_eff)  # the five extra parameters of per-direction + offset
    # SSR ratio that lowers BIC by exactly pen + 10 (threshold 10) -> a tie at the threshold
    ratio = math.exp(-(pen + 10) / n_eff)
    kept, bics, decided = rank({sym: _fake(1.0, 8), pdo: _fake(ratio * 1.001, 13)}, n_eff, 10)
    assert kept == sym and decided
    kept, bics, _ = rank({sym: _fake(1.0, 8), pdo: _fake(ratio * 0.999, 13)}, n_eff, 10)
    assert kept == pdo
    # dBIC = n_eff ln(SSR ratio) - extra penalty = 10 - n_eff ln 0.999 (1e-9: logs of O(1))
    assert bics[sym] - bics[pdo] == pytest.approx(10 - n_eff * math.log(0.999), rel=1e-9)
    # the richer one capped at a cost that loses, but whose predicted minimum would win
    _, _, decided = rank({sym: _fake(1.0, 8), pdo: _fake(1.0, 13, False, 0.2)}, n_eff, 10)
    assert not decided


def _linear_problem(g: np.ndarray, basis: np.ndarray, cov: np.ndarray) -> LogProblem:
    """A position-like problem whose 'simulation' is linear: theta = p * g + u (row 0)."""

    def evaluator(pb, pv, jac=True):
        pred = pv[0] * g + pb.data["u"][0] + 0.5 * pb.data["T0"]
        return pred, pred - pb.data["y"], None

    u = basis.T @ np.array([0.3, -0.2, 0.1])
    data = {"u": np.vstack([u[:-1], u[1:]]), "T0": float(u[0]), "y": np.zeros(g.size)}
    data["input_basis"], data["input_cov"] = basis, cov
    lg = SimpleNamespace(name="lin")
    rig = SimpleNamespace(name="fixed")
    return LogProblem(lg, rig, "position", np.arange(g.size), data, 1, "foh", "rad", 0.0, None,
                      evaluator, basis_input_shift)  # fmt: skip


def test_input_error_covariance_matches_monte_carlo_of_exact_resolves():
    """Cov_in = sum A Sigma A^T against the covariance of the exact least-squares solutions
    of a linear problem whose input coefficients are drawn from N(0, Sigma): 4000 draws give
    the variance to sqrt(2 / 4000) = 2.2 % (1 sigma); 10 % is 4.5 sigma. The rest torque T0
    (the input at t = 0, which moves with it) must enter; the weight cancels for one log."""
    rng = np.random.default_rng(7)
    n = 200
    t = np.linspace(0.0, 1.0, n + 1)
    basis = np.vstack([np.sin(4 * np.pi * t), np.cos(4 * np.pi * t), np.ones_like(t)])
    L = np.array([[2e-3, 0, 0], [5e-4, 1e-3, 0], [0, 3e-4, 1.5e-3]])
    cov = L @ L.T
    g = np.sin(2.0 * t[1:]) + t[1:]
    pb = _linear_problem(g, basis, cov)
    w = np.array([2.0])
    J = w[0] * g[:, None]
    cin, used = input_error_covariance([pb], {"fixed": np.array([0.7])}, J, J.T @ J, w)
    assert used == ["lin"]
    # exact re-solve per draw: residual p g + du(t_1..n) + 0.5 du(t_0) -> p = -g.(...)/g.g
    dc = rng.standard_normal((4000, 3)) @ L.T
    du = dc @ basis
    p = -((du[:, 1:] + 0.5 * du[:, :1]) @ g) / (g @ g)
    np.testing.assert_allclose(cin[0, 0], np.var(p), rtol=0.10)


def test_resolved_is_a_wald_test_at_the_bic_penalty():
    """An extra quantity is resolved when d^T C^-1 d > k ln(n_eff): an offset at 3 SE is
    (9 > ln 100 = 4.6), at 2 SE it is not (4 < 4.6); a direction difference uses the
    covariance of Tc_neg - Tc (correlated: Var = 1 + 1 - 2 * 0.9 = 0.2, so a difference of
    1 is at 2.24 SE: W = 5 > 4.6)."""
    n_eff = 100.0
    so, sym = Candidate(False, True), Candidate(False, False)
    fit = SimpleNamespace(names=["Tc", "offset@fixed"], estimate={"Tc": 1.0, "offset@fixed": 3.0},
                          cov=np.eye(2))  # fmt: skip
    assert resolved(fit, so, sym, n_eff)
    fit.estimate["offset@fixed"] = 2.0
    assert not resolved(fit, so, sym, n_eff)
    pd = Candidate(True, False)
    cov = np.array([[1.0, 0.9], [0.9, 1.0]])
    fit = SimpleNamespace(names=["Tc", "Tc_neg"], estimate={"Tc": 1.0, "Tc_neg": 2.0}, cov=cov)
    assert resolved(fit, pd, sym, n_eff)
    fit.cov = np.array([[1.0, 0.0], [0.0, 1.0]])  # Var 2: W = 0.5
    assert not resolved(fit, pd, sym, n_eff)
    fit.cov = np.full((2, 2), np.nan)  # no covariance: not resolved
    assert not resolved(fit, pd, sym, n_eff)


def test_resolved_tests_on_the_covariance_without_the_log_level_term():
    """The Wald test reads ``cov_selection`` (the covariance without the log-level term)
    where the fit has one: an offset at 3 SE of it is resolved although the reported
    covariance (with the term, 4x the variance) puts it at 1.5 SE; without
    ``cov_selection`` (None) the reported one decides."""
    n_eff = 100.0
    so, sym = Candidate(False, True), Candidate(False, False)
    fit = SimpleNamespace(names=["Tc", "offset@fixed"], estimate={"Tc": 1.0, "offset@fixed": 3.0},
                          cov=4 * np.eye(2), cov_selection=np.eye(2))  # fmt: skip
    assert resolved(fit, so, sym, n_eff)
    fit.cov_selection = None
    assert not resolved(fit, so, sym, n_eff)


def test_forced_choice_is_a_single_candidate():
    """[fit] per_direction / offset in the manifest force the user's model (no selection)."""
    spec = SimpleNamespace(per_direction=True, offset=("fixed",), declared=("per_direction",))
    base, cands = candidates(spec, ["fixed", "free"])
    assert cands == [base] and base == Candidate(True, True)
    spec = SimpleNamespace(per_direction=False, offset=(), declared=())
    _, cands = candidates(spec, ["fixed"])
    assert len(cands) == 4


@pytest.fixture(scope="module")
def reduced_asym(tmp_path_factory):
    """asym20-offset10 with fewer speeds and sine amplitudes (CI speed)."""
    ps = load_parameter_file(SETS / "asym20-offset10.toml")
    out = tmp_path_factory.mktemp("asym20")
    st = RigSettings(speeds_rpm=(5.0, 20.0, 60.0, 200.0), amplitudes_pct=(5.0, 15.0, 26.0, 31.0))
    write_rig_dataset(ps, out, st)
    return load_manifest(out / "manifest.toml"), ps.friction


def test_reduced_set_selects_and_fits_per_direction_with_offset(reduced_asym):
    """The default fit of an asymmetric set with an offset selects per-direction + offset and
    recovers every *_neg value and the offset: T_C+-, T_S+-, sigma_2+- within 3 %, the others
    and the offsets within 10 % (the issue's targets), each within 3 of its standard errors
    (which carry the fitted sines' input error: without it T_C was 0.1 % off at 4.3 SE
    here, and the full sets up to 22 SE off)."""
    man, truth = reduced_asym
    res = run(man, method="nls")
    r = res.nls.result
    assert not r.failed
    assert r.direction["chosen"] == "per-direction + offset"
    assert r.direction["margin"] > man.fit.bic_threshold
    rows = {c["parameter"]: c for c in res.nls.comparison}
    for n in ("Tc_neg", "Ts_neg", "sigma2_neg", "vs_neg", "offset@fixed", "offset@free"):
        assert n in rows, n
    for n, c in rows.items():
        if c["undetermined"]:
            continue
        tol = 0.03 if n in ("Tc", "Ts", "sigma2", "Tc_neg", "Ts_neg", "sigma2_neg") else 0.10
        assert abs(c["nls_relative_error"]) < tol, (n, c["nls_relative_error"])
        assert abs(c["nls_error_in_se"]) < 3.0, (n, c["nls_error_in_se"])
    # the summary names the chosen model and its margin; the written set carries the fixed
    # rig's offset and the v < 0 values
    text = "\n".join(nls_summary_lines(res.nls, res.procedure))
    assert "chosen per-direction + offset by dBIC" in text
    assert r.params.offset == rows["offset@fixed"]["nls"]
    assert r.params.Tc_neg == rows["Tc_neg"]["nls"]


def test_refit_starts_each_sigma0_law_from_its_own_law_parameters():
    """The kept direction candidate's refit: the z law started from a constant-law solution
    takes k1, k2, k3 from its own earlier fit (k2 = 0 there would leave k3 without effect and
    the solver without descent), and everything else (Stribeck values per direction,
    offset, sigma_1) from the candidate's solution."""
    from servoforge.identify.nls.engine import _law_starts
    from servoforge.identify.nls.models import get_model

    model = get_model("lugre")
    start = load_parameter_file(SETS / "asym20-offset10.toml").friction
    strib = dict(Tc=0.0224, Ts=0.0258, sigma2=4.5e-4, vs=3.6, sigma1=0.061)
    neg = dict(Tc_neg=0.0187, Ts_neg=0.0215, sigma2_neg=3.8e-4, vs_neg=3.7)
    cand_vals = {**strib, **neg, "sigma0": 6.3, "offset@fixed": 0.002}
    cand = SimpleNamespace(law="constant", values=cand_vals, names=list(cand_vals))
    z_vals = {**dict(Tc=0.02, Ts=0.024, sigma2=4e-4, vs=3.5, sigma1=0.05), "k1": 2.1,
              "k2": 4.3, "k3": 0.0041}  # fmt: skip
    own = {
        "z": SimpleNamespace(law="z", values=z_vals, names=list(z_vals)),
        "constant": cand,
    }
    starts = _law_starts(model, cand, own, start)
    assert set(starts) == {"z"}  # the candidate's own law starts from its own solution
    z = starts["z"]
    assert (z.k1, z.k2, z.k3, z.sigma0) == (2.1, 4.3, 0.0041, None)
    for name, v in {**strib, **neg}.items():
        assert getattr(z, name) == v, name


@dataclasses.dataclass(frozen=True)
class _Manifest:
    """The part of a manifest the direction selection reads."""

    fit: Any


def _direction_run(monkeypatch, rich_offset_se: float, diff_se: float = 1e-5):
    """``_select_direction`` after a failed base, every solve replaced by a recorded fake.

    Every candidate's fit has offset -3.7e-3 and T_C_neg - T_C = 1.9e-3 (where it has them)
    with standard errors ``rich_offset_se`` and ``diff_se``; the richest has the lowest
    cost. Returns the kept candidate, the record, the solves' (candidate, start) and the
    data start.
    """
    from servoforge.identify.manifest import FitSpec
    from servoforge.identify.nls import engine
    from servoforge.models.params import LuGreParams

    strib = dict(Tc=0.015, Ts=0.018, sigma2=3.8e-4, vs=3.7, sigma1=0.058)
    bristle = dict(k1=1.2, k2=5.1, k3=0.005)
    data_start = LuGreParams(
        **strib, **bristle, Tc_neg=0.0243, Ts_neg=0.0274, sigma2_neg=4.2e-4, vs_neg=3.1
    )
    # the failed base's iterate: k1 run off (what the old rescue started the selection from)
    stopped = LuGreParams(**strib, k1=0.54, k2=4.8, k3=0.0063)
    calls = []

    def fake_fit(c, params, ssr, est, cov, ok=True):
        names = list(est)
        vals = {**est, "Tc": params.Tc}
        return SimpleNamespace(
            params=params, names=names, estimate=est, cov=cov, ssr=ssr, n=1000, success=ok,
            predicted_decrease=0.0, values=vals, weights=np.ones(2), iterations=5,
            message="converged" if ok else "no descent", law="z", candidate=c,
        )  # fmt: skip

    base_fit = fake_fit(Candidate(False, False), stopped, 900.0, {"Tc": 0.015}, np.eye(1), False)

    def fit_law(model, probs, start, rigs, spec, law, **kw):
        c = Candidate(bool(spec.per_direction), bool(spec.offset))
        calls.append((c, start))
        names = (
            ["Tc"]
            + (["Tc_neg"] if c.per_direction else [])
            + (["offset@fixed"] if c.offset else [])
        )
        est = {"Tc": 0.0187, "Tc_neg": 0.0206, "offset@fixed": -3.7e-3}
        est = {n: est[n] for n in names}
        v = max(1e-10, diff_se**2)
        var = {"Tc": v, "Tc_neg": v, "offset@fixed": rich_offset_se**2}
        cov = np.diag([var[n] for n in names])
        if c.per_direction:
            cov[0, 1] = cov[1, 0] = v - diff_se**2 / 2  # Var(T_C_neg - T_C) = diff_se^2
        ssr = {(True, True): 100.0, (False, True): 400.0, (True, False): 700.0}
        return fake_fit(c, data_start, ssr[(c.per_direction, c.offset)], est, cov)

    model = SimpleNamespace(params=lambda f: f.params)
    monkeypatch.setattr(engine, "fit_law", fit_law)
    monkeypatch.setattr(engine, "check_supports", lambda manifest, probs: None)
    monkeypatch.setattr(engine, "effective_samples", lambda fit, probs: (200.0, ["sine"]))
    manifest = _Manifest(FitSpec())  # a dataclass: the candidates' specs replace its [fit]
    probs = [SimpleNamespace(data={"T0": 0.0})]
    rigs = {"fixed": SimpleNamespace(name="fixed")}
    kept, record = engine._select_direction(
        model, manifest, probs, data_start, rigs, {"z": base_fit}, "z",
        progress=None, rig_start=None,
    )  # fmt: skip
    return kept, record, calls, data_start


def test_a_failed_base_starts_the_direction_selection_from_the_data(monkeypatch):
    """Found on asym10-offset20 (offset 20 % of T_C; coverage_nls realizations 0, 2, 6, 7,
    10, 12): the symmetric no-offset base stops with "no descent" and the fit was refused.
    Started from the stopped base's iterate (commit bab1b0a, reverted) realizations 0, 2, 6
    converged with the offset / asymmetry split 2-7 SE off. Now the richest candidate starts
    from the data-driven start (the procedure's values and v < 0 map), never from the failed
    iterate; the failed base is not fitted again, not ranked, stays in the record as failed,
    and the path taken is recorded. Control flow and rule (the solves are fakes)."""
    kept, record, calls, data_start = _direction_run(monkeypatch, rich_offset_se=1e-5)
    assert calls[0][0] == Candidate(True, True) and calls[0][1] is data_start
    assert Candidate(False, False) not in [c for c, _ in calls]  # the failed base not refitted
    assert kept == Candidate(True, True)
    base = record["candidates"]["symmetric"]
    assert base["converged"] is False and base["bic"] is None and base["failed"] == "no descent"
    assert record["path"].startswith("the base fit (symmetric) failed")
    assert record["chosen"] == "per-direction + offset"
    # the summary lists the failed base as such, after the ranked candidates, with the path
    from servoforge.identify.nls.report import _direction_lines

    record["margin"] = 3.0
    shown = {**record, "effective_samples": 200.0, "logs_both_directions": ["sine"]}
    lines = _direction_lines(SimpleNamespace(direction=shown))
    assert lines[0].endswith(
        "symmetric failed, not ranked: chosen per-direction + offset by dBIC 3.0"
    )
    assert lines[1] == "  path: " + record["path"]


def test_after_a_failed_base_a_richer_model_must_resolve_its_extras_over_it(monkeypatch):
    """The failed base is not ranked, but it is still the simpler model of the Wald test:
    with the offset at 3.7e-3 / 5e-3 = 0.74 SE (W = 0.55 < ln 200 = 5.3) neither candidate
    with an offset is admissible (symmetric + offset over the base; per-direction + offset
    over per-direction), only per-direction (T_C_neg - T_C = 1.9e-3 at 190 SE), which is
    kept although its cost is the highest; where no candidate resolves its extras over the
    failed base, none is kept (the fit stays failed)."""
    kept, record, _, _ = _direction_run(monkeypatch, rich_offset_se=5e-3)
    assert kept == Candidate(True, False)
    assert record["candidates"]["symmetric + offset"]["extra_parameters_resolved"] is False
    assert record["candidates"]["per-direction + offset"]["extra_parameters_resolved"] is False
    # nothing resolved over the failed base (the difference at 1.9e-3 / 2e-3 = 0.95 SE
    # too): the base is returned, with why
    kept, record, _, _ = _direction_run(monkeypatch, rich_offset_se=5e-3, diff_se=2e-3)
    assert kept == Candidate(False, False)
    assert record["not_selected"].startswith("no richer candidate resolves")
    assert "_fit" not in record  # nothing for fit_nls to refit: the result stays failed
    sym, so = Candidate(False, False), Candidate(False, True)
    est = {"Tc": 1.0, "offset@fixed": 1.0}  # the offset at 1 SE: W = 1 < ln 200
    fit = SimpleNamespace(names=list(est), estimate=est, cov=np.eye(2), ssr=1.0, n=1000,
                          success=True, predicted_decrease=0.0)  # fmt: skip
    kept, _, _ = rank({so: fit}, 200.0, 10.0, simpler=(sym,))
    assert kept is None
    kept, _, _ = rank({so: fit}, 200.0, 10.0)  # without the base as the simpler model: kept
    assert kept == so
