"""The NLS engine: one weighted least-squares problem over every fitted log.

It serves any friction model (:mod:`.models`): problem building (:class:`Builder`), the solve with
its weights (:func:`fit_law`), statistics (:mod:`.statistics`), supports (:mod:`.supports`) and the
selection between a model's laws (:mod:`.selection`) in :func:`fit_nls`. See
:mod:`servoforge.identify.nls` for the residuals, weights and covariance and why.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ...models.errors import InputError
from ...models.friction import FRICTION_P
from ...models.params import LuGreParams, RigParams
from ..logs import Log
from ..manifest import FitSpec, Manifest, RigConfig
from .direction import Candidate, admissible, candidates, effective_samples, rank
from .models import FrictionModel, get_model
from .problems import LogProblem, log_residual
from .selection import ALTERNATIVE_CAP, select_law
from .solver import GNSolution, gauss_newton
from .statistics import NLSFit, Solved, iat, not_moved, statistics
from .supports import check_supports
from .units import apply_unit_labels
from .variables import Par, free_list, internal_value, pars, start_values, typical

__all__ = ["Builder", "NLSResult", "fit_law", "fit_nls"]

#: Iteration cap of the first (weight-setting) pass: its solution only sets the weights and
#: starts the second pass.
PASS1_CAP = 6
#: Weight updates after the second pass, at most (iteratively reweighted least squares) ...
MAX_REWEIGHTS = 4
#: ... until no log's weight changes by more than this factor.
REWEIGHT_TOL = 1.25
#: Reuse model evaluations where the values are already known (the solver's first trial with
#: its Jacobian, the unweighted residual at a solve's end). False evaluates as the fit did
#: before (the same estimates; kept so that benchmarks/bench_identify.py can time both).
REUSE_EVALUATIONS = True


class Builder:
    """Weighted residual and its exact Jacobian with respect to the scaled variables y.

    Each log has a CasADi Function of its rig's [p_rig; p_fric] returning the residual and its
    derivative (forward sensitivities of the Radau steps); the map y -> [p_rig; p_fric] per
    rig is a small CasADi Function whose Jacobian chains them to y.
    """

    def __init__(
        self, model, probs: list[LogProblem], pars: list[Par], values: dict, law: str, spec
    ):
        self.model, self.probs, self.pars, self.law, self.spec = model, probs, pars, law, spec
        self.scale = np.array(
            [max(abs(internal_value(p.name, values)), 1e-3 * typical(p.name, values)) for p in pars]
        )
        y = ca.SX.sym("y", len(pars))
        internal = {p.name: y[i] * self.scale[i] for i, p in enumerate(pars)}
        self.rigs = sorted({pb.rig.name for pb in probs})
        self.pmap = {}
        for rig in self.rigs:
            pr, pf = self._vectors(internal, values, rig)
            pv = ca.vertcat(pr, pf)
            self.pmap[rig] = ca.Function(f"p_{rig}", [y], [pv, ca.jacobian(pv, y)])
        self._funs: dict = {}
        self.sizes = [pb.t.size for pb in probs]

    def _vectors(self, internal: dict, values: dict, rig: str):
        def val(n):
            key = f"{n}@{rig}" if n in ("offset", "J_m") else n
            if key in internal:
                return internal[key]
            return values[key] if key in values else values[n]

        tc = val("Tc")
        ts = tc + internal["Ts"] if "Ts" in internal else values["Ts"]
        if self.spec.per_direction:
            tcn = val("Tc_neg")
            tsn = tcn + internal["Ts_neg"] if "Ts_neg" in internal else values["Ts_neg"]
            s2n, vsn = val("sigma2_neg"), val("vs_neg")
        else:
            tcn, tsn, s2n, vsn = tc, ts, val("sigma2"), val("vs")
        k1, k2, k3 = self.model.components(self.law, val)
        comp = {
            "Tc": tc,
            "Ts": ts,
            "sigma2": val("sigma2"),
            "vs": val("vs"),
            "k1": k1,
            "k2": k2,
            "k3": k3,
            "sigma1": val("sigma1"),
            "offset": val("offset"),
            "Tc_neg": tcn,
            "Ts_neg": tsn,
            "sigma2_neg": s2n,
            "vs_neg": vsn,
        }
        pf = ca.vertcat(*[comp[n] for n in FRICTION_P])
        pr = ca.vertcat(val("J_m"), values[f"K_C@{rig}"])
        return pr, pf

    def evaluate(self, y: np.ndarray, w: np.ndarray, *, jac: bool = True):
        """Weighted residual (and Jacobian in y), raw residual, predictions."""
        pvs = {}
        for rig in self.rigs:
            pv, dp = self.pmap[rig](y)
            pvs[rig] = (np.array(pv).ravel(), np.array(dp))
        rs, raws, Js, preds = [], [], [], []
        for i, pb in enumerate(self.probs):
            pv, dp = pvs[pb.rig.name]
            pred, raw, dr = log_residual(pb, pv, jac=jac)
            raws.append(raw)
            preds.append(pred)
            rs.append(w[i] * raw)
            if jac:
                with np.errstate(invalid="ignore", over="ignore"):  # checked by the solver
                    Js.append(w[i] * (dr @ dp))
        r = np.concatenate(rs)
        J = np.vstack(Js) if jac else None
        return r, J, np.concatenate(raws), preds


def fit_law(
    model: FrictionModel,
    probs: list[LogProblem],
    start: LuGreParams,
    rigs: dict[str, RigConfig],
    spec: FitSpec,
    law: str,
    *,
    weights: np.ndarray | None = None,
    max_iterations: int | None = None,
    progress: Callable[[str], None] | None = None,
    rig_start: dict[str, float] | None = None,
    origin: dict[str, float] | None = None,
) -> NLSFit:
    """Solve the weighted NLS for one law of ``model`` (LuGre ``"z"``/``"constant"``, ...).

    ``weights`` (1/s_i per log) are estimated by the two-pass rule when not given;
    ``max_iterations`` caps this solve (default ``spec.max_iterations``); ``rig_start``:
    start values of fitted inertias and offsets by name (``J_m@rig``, ``offset@rig``; the
    inverse model's, :mod:`.starts`); ``origin``: the start values a parameter is tested
    against for "not moved by the data" (default this solve's start; a refit from a capped
    solve passes the first start).

    Parameters
    ----------
    model
        The friction model (:mod:`.models`) whose law is solved.
    probs
        The residual problems of the fitted logs (``model.prepare``).
    start
        The start set (a LuGre set; for the classical model its carrier,
        :func:`~.classical.classical_start`).
    rigs
        The fitted logs' rigs by name.
    spec
        The manifest's ``[fit]`` (free, fixed, bounds, weights, tolerances).
    law
        The law of ``model`` to solve (``model.laws``).
    weights
        Per-log weights 1/s_i, or None to estimate them (two passes).
    max_iterations
        Iteration cap of this solve, or None for ``spec.max_iterations``.
    progress
        Receives a line per solver iteration, or None.
    rig_start
        Start values of fitted inertias and offsets by name, or None.
    origin
        Start values for the "not moved by the data" test, or None for ``start``'s.

    Returns
    -------
    NLSFit
        The solved fit: estimates, standard errors and intervals, BIC, weights, solver status.
    """
    values = start_values(start)
    values.update({k: v for k, v in spec.start.items()})
    values.update({k: v for k, v in spec.fixed.items()})
    if "sigma0" in spec.fixed or "sigma0" in spec.start:
        values["k1"] = values["sigma0"]
    for name, rig in rigs.items():
        values[f"K_C@{name}"] = rig.K_C
        values[f"J_m@{name}"] = rig.J_m if rig.J_m is not None else 1e-6
        values[f"offset@{name}"] = values.get("offset", 0.0)
    values.update(rig_start or {})
    used = sorted({pb.rig.name for pb in probs})
    names = free_list(model, spec, law, used)
    pars_ = pars(names, spec)
    b = Builder(model, probs, pars_, values, law, spec)
    y0 = np.array([internal_value(p.name, values) for p in pars_]) / b.scale
    lo = np.array([p.lo for p in pars_]) / b.scale
    hi = np.array([p.hi for p in pars_]) / b.scale
    y0 = np.clip(y0, lo, hi)
    t0 = time.perf_counter()
    sizes = np.array(b.sizes)
    idx = np.repeat(np.arange(len(probs)), sizes)
    floors = np.array([max(pb.floor, 1e-4 * _signal_rms(pb), 1e-15) for pb in probs])

    def rms_per_log(r_raw: np.ndarray) -> np.ndarray:
        s = np.bincount(idx, weights=r_raw**2, minlength=len(probs))
        return np.sqrt(s / np.maximum(sizes, 1))

    ones = np.ones(len(probs))
    iters = 0
    cache: dict = {}

    def noise(r_raw):
        # 1 / s_i per log: the residual's RMS, floored
        return 1.0 / np.maximum(rms_per_log(r_raw), floors)

    def rj(y, w):
        key = (y.tobytes(), w.tobytes())
        if key not in cache:
            cache.clear()
            cache[key] = b.evaluate(y, w)
        return cache[key][:2]

    def raw_at(y):
        # the unweighted residual does not depend on the weights: the last solve's final
        # evaluation at y has it
        for (yk, _), val in cache.items() if REUSE_EVALUATIONS else ():
            if yk == y.tobytes():
                return val[2]
        return b.evaluate(y, ones, jac=False)[2]

    def solve(w, label, tol=1e-3, cap=None):
        nonlocal iters
        sol = gauss_newton(
            lambda y: b.evaluate(y, w, jac=False)[0],
            lambda y: rj(y, w),
            y0_cur[0],
            lo,
            hi,
            max_iterations=cap or spec.max_iterations,
            tol=tol,
            jac_first=REUSE_EVALUATIONS,
            progress=(lambda k, c: progress(f"NLS {label}: iteration {k}, cost {c:.8g}"))
            if progress
            else None,
        )
        iters += sol.njev or 0
        return sol

    y0_cur = [y0]
    w = np.ones(len(probs)) if weights is None else np.asarray(weights, dtype=float)
    try:
        if weights is None:
            r0 = raw_at(y0)
            w = noise(r0)
            # pass 1 only sets the weights: a loose tolerance (a cost decrease below 1)
            sol = solve(w, f"sigma0 {law}, pass 1 (weights)", tol=1.0, cap=PASS1_CAP)
            y0_cur[0] = sol.x
            r1 = raw_at(sol.x)
            w = noise(r1)
        else:
            w = np.asarray(weights, dtype=float)
        sol = solve(w, f"sigma0 {law}", cap=max_iterations)
        # iterate the weights to a fixed point (iteratively reweighted least squares): the first
        # pass's residuals are those of an unconverged start, where a sliding sine can be
        # tens of counts off and would keep a weight that its fitted residual no longer has
        reweights = 0
        while weights is None and sol.status >= 0 and reweights < MAX_REWEIGHTS:
            w_new = noise(raw_at(sol.x))
            if np.max(np.abs(np.log(w_new / w))) < math.log(REWEIGHT_TOL):
                break
            reweights += 1
            w = w_new
            y0_cur[0] = sol.x
            sol = solve(w, f"sigma0 {law}, reweighted {reweights}", cap=max_iterations)
        if weights is None and sol.status >= 0:
            # last stage: an output-error residual's correlation counts in its weight, from
            # the converged fit's residuals (from the start it would lock a log whose misfit is
            # still systematic, and so long-correlated, at a weight too small to correct it)
            raw1 = raw_at(sol.x)
            w = noise(raw1)
            off = 0
            for i, n in enumerate(sizes):
                if probs[i].residual == "position":
                    w[i] /= math.sqrt(iat(raw1[off : off + n]))
                off += n
            y0_cur[0] = sol.x
            sol = solve(w, f"sigma0 {law}, correlation-weighted", cap=max_iterations)
        seconds = time.perf_counter() - t0
        key = (sol.x.tobytes(), w.tobytes())
        reuse = REUSE_EVALUATIONS and key in cache
        r, J, raw, preds = cache[key] if reuse else b.evaluate(sol.x, w)
    except Exception as exc:  # any failure inside the NLS is a failed fit, not a traceback
        # a model evaluation that raised (CasADi, an overflow turned exception, ...): the fit
        # is reported failed at the last point a solve reached, with the reason
        y_last = y0_cur[0]
        sol = GNSolution(
            y_last, -3, f"the fit stopped: {type(exc).__name__}: {exc}", iters,
            np.zeros(y_last.size, dtype=bool), np.inf,
        )  # fmt: skip
        seconds = time.perf_counter() - t0
        try:
            with np.errstate(all="ignore"):
                r, J, raw, preds = b.evaluate(y_last, w)
        except Exception:  # the start itself cannot be evaluated: report without residuals
            n = int(sizes.sum())
            r, raw, J = np.zeros(n), np.zeros(n), np.zeros((n, len(pars_)))
            preds = [np.zeros(k) for k in sizes]
    fit = statistics(
        Solved(
            model,
            law,
            spec,
            probs,
            pars_,
            values,
            b.scale,
            sol,
            r,
            J,
            raw,
            w,
            preds,
            iters,
            seconds,
            {rig: np.array(b.pmap[rig](sol.x)[0]).ravel() for rig in b.rigs},
        )
    )
    fit.start = dict(values if origin is None else origin)
    fit.not_moved = not_moved(fit, fit.start)
    return fit


def _signal_rms(pb: LogProblem) -> float:
    """RMS of the measured signal the residual compares with."""
    return float(np.sqrt(np.mean(pb.signal**2)))


@dataclass
class NLSResult:
    """The NLS method's result over a manifest: the fit of each law and the selection."""

    fits: dict[str, NLSFit]
    chosen: str
    selection: dict[str, Any] | None
    problems: list[LogProblem]
    params: Any  # the model's section (LuGreParams, StribeckParams), None when failed
    rigs: dict[str, RigParams]
    failed: bool
    notes: list[str] = field(default_factory=list)
    #: the model's sgn(v) smoothing (rule and v_eps; the classical model's), else None
    smoothing: dict[str, Any] | None = None
    model: Any = None  # the friction model (:class:`.models.FrictionModel`)
    #: the direction-model selection record (:mod:`.direction`), None when forced
    direction: dict[str, Any] | None = None

    @property
    def fit(self) -> NLSFit:
        """The fit of the chosen sigma_0 law."""
        return self.fits[self.chosen]


def _fit_laws(
    model: FrictionModel,
    probs: list[LogProblem],
    start: LuGreParams,
    rigs: dict[str, RigConfig],
    spec: FitSpec,
    *,
    progress: Callable[[str], None] | None,
    rig_start: dict[str, float] | None,
    law_starts: dict[str, LuGreParams] | None = None,
) -> tuple[dict[str, NLSFit], str, dict[str, Any] | None]:
    """Each law of ``model`` fitted (own weights) and the selection among them.

    ``law_starts`` gives a law its own start in place of ``start`` (see
    :func:`_law_starts`).
    """
    laws = model.laws(spec)
    fits: dict[str, NLSFit] = {}
    w = None
    select = len(laws) == 2
    for law in laws:
        # In a selection both laws are first solved to at most ALTERNATIVE_CAP iterations:
        # a cost only has to rank a law; the law that is kept is then solved to convergence.
        fits[law] = fit_law(
            model,
            probs,
            (law_starts or {}).get(law, start),
            rigs,
            spec,
            law,
            weights=w,
            max_iterations=ALTERNATIVE_CAP if select else None,
            progress=progress,
            rig_start=rig_start,
        )
        w = fits[law].weights
    selection = None
    chosen = laws[0]
    if select:

        def refit(law: str) -> NLSFit:
            # solved to convergence from where the capped solve stopped, same weights
            return fit_law(
                model, probs, model.params(fits[law]), rigs, spec, law, weights=w,
                progress=progress, rig_start=rig_start, origin=fits[law].start,
            )  # fmt: skip

        chosen, selection = select_law(model, fits, spec.bic_threshold, refit)
    return fits, chosen, selection


def _start_of(model: FrictionModel, fit: NLSFit, start: LuGreParams) -> LuGreParams:
    """Return a fit's solution as a start set (what :func:`fit_law` takes: a LuGre set).

    The LuGre model's parameter set is one; a model whose set is not (classical: Stribeck
    values only) gives its fitted values on ``start``, the start set it was solved from.
    """
    p = model.params(fit)
    if isinstance(p, LuGreParams):
        return p
    kw = {f.name: getattr(p, f.name) for f in dataclasses.fields(p) if hasattr(start, f.name)}
    return dataclasses.replace(start, **kw)


def _law_starts(
    model: FrictionModel,
    fit: NLSFit,
    own: dict[str, NLSFit | LuGreParams],
    start: LuGreParams,
) -> dict[str, LuGreParams]:
    """Return each law's start for a refit from ``fit``, a solve under one law.

    Every law starts from ``fit``'s solution, except the parameters only that law has (the
    LuGre sigma_0(z) law's k1, k2, k3 against the constant law's sigma_0), which come from
    ``own[law]``, that law's earlier fit (or a start set: after a failed base fit, the
    data-driven start). Why: a constant-law solution read as a sigma_0(z)
    start has k2 = 0, where k3 has no effect and the damped Gauss-Newton step finds no
    descent (asym20-offset10, realizations 1 and 7 of the coverage study: the base
    symmetric fit kept the constant law, and the per-direction + offset refit of the z law
    from its solution failed, so the result was refused although the z law converges
    from its own k1, k2, k3).
    """
    p = _start_of(model, fit, start)
    out: dict[str, LuGreParams] = {}
    for law, f in own.items():
        if law == fit.law:
            continue
        only = set(model.free_base(law)) ^ set(model.free_base(fit.law))
        base = f if isinstance(f, LuGreParams) else _start_of(model, f, start)
        keep = {
            fl.name: getattr(p, fl.name)
            for fl in dataclasses.fields(p)
            if fl.name not in only and hasattr(base, fl.name)
        }
        out[law] = dataclasses.replace(base, **keep)
    return out


def _candidate_start(model: FrictionModel, fit: NLSFit, start: LuGreParams) -> LuGreParams:
    """Return a direction candidate's start.

    The start is the base fit's values and the v < 0 values of ``start`` (the procedure's
    v < 0 map; the base fit's v > 0 values where it has none).
    """
    p = _start_of(model, fit, start)
    neg = {f"{n}_neg": start.negative(n) for n in ("Tc", "Ts", "sigma2", "vs")}
    if not start.directional:
        neg = {f"{n}_neg": getattr(p, n) for n in ("Tc", "Ts", "sigma2", "vs")}
    neg["Ts_neg"] = max(neg["Ts_neg"], neg["Tc_neg"])
    return dataclasses.replace(p, **neg)


def _select_direction(
    model: FrictionModel,
    manifest: Manifest,
    probs: list[LogProblem],
    start: LuGreParams,
    rigs: dict[str, RigConfig],
    base_fits: dict[str, NLSFit],
    law: str,
    *,
    progress: Callable[[str], None] | None,
    rig_start: dict[str, float] | None,
) -> tuple[Candidate, dict[str, Any] | None]:
    """Return the direction model kept (:mod:`.direction`) and the selection record.

    After a converged base fit the richer candidates start from its solution
    (:func:`_candidate_start`). After a failed one (``base_fits[law]`` not converged: the
    symmetric no-offset base on data with a large offset, asym10-offset20, stops with "no
    descent" in a valley of the misspecified model) nothing starts from its iterate: the
    richest candidate starts from the data-driven ``start`` (the procedure's values with its
    v < 0 map, ``rig_start``'s offsets; solved with the law the base's selection kept, the
    kept candidate then selects its own), the others with an offset from its solution and
    those without from ``start``, and the failed base is not ranked (nor refitted): it
    stays in the record as failed, and a richer candidate is kept only where its extras
    over the base are resolved (the Wald test needs the richer fit only,
    :func:`~.direction.admissible`); where none is, or the richest candidate fails too, the
    base is returned (the fit stays failed). The record's ``path`` says which start was
    taken. Why not from the stopped iterate (commit bab1b0a, reverted): from there the kept
    candidate's refit settled on other weights of the rest-start logs and the offset /
    asymmetry split's SEs halved (``benchmarks/coverage_asym.txt``, fourth study).
    """
    spec = manifest.fit
    used = sorted(rigs)
    base, cands = candidates(spec, used)
    if len(cands) == 1:
        return base, None
    if not any("T0" in pb.data for pb in probs):
        # only the presliding transient of a log started at rest (from the bristle
        # equilibrium, :func:`.steps.rest_state_function`) tells an offset from a direction
        # asymmetry and from the model's own misfit; without one (the classical model
        # always: its residual is the sliding torque) the manifest's model is fitted. On the
        # bundled map + square-acceleration logs the classical fit otherwise kept
        # per-direction + offset with T_C 83 % off (an offset of 0.016 N m absorbing the
        # classical model's presliding misfit of the position log).
        why = "no fitted log starts at rest (the offset / asymmetry split needs one)"
        return base, {"chosen": base.label, "base": base.label, "not_selected": why}
    bf = base_fits[law]
    failed_base = not bf.success
    rich = max(cands, key=lambda c: c.richness)
    fits: dict[Candidate, NLSFit] = {}
    skipped: dict[str, str] = {}
    # after a failed base the candidates start from the data, not from the stopped iterate
    cstart = start if failed_base else _candidate_start(model, bf, start)
    path = (
        f"the base fit ({base.label}) failed ({bf.message}): the richest candidate started "
        "from the data-driven start (procedure / inverse model), the base not ranked"
        if failed_base
        else f"the base fit ({base.label}) converged: the candidates started from it"
    )

    def refused(why: str) -> tuple[Candidate, dict[str, Any]]:
        # after a failed base: nothing richer stands, the failed base is the result
        rec = {"chosen": base.label, "base": base.label, "not_selected": why, "path": path}
        return base, {**rec, "skipped": skipped}

    def supported(c: Candidate) -> bool:
        try:
            check_supports(dataclasses.replace(manifest, fit=c.spec(spec, used)), probs)
        except InputError as exc:  # these logs cannot determine the candidate
            skipped[c.label] = str(exc)
            return False
        return True

    # the reference weights are the richest candidate's own (fitted to convergence): the
    # base's weights come from its own misfit and would hold down exactly the logs (the
    # sines through both directions) that tell the candidates apart
    ref = rich if rich != base and supported(rich) else base
    if ref == base:
        if failed_base:  # nothing richer to try
            return refused("no richer candidate the logs support")
        fits[base] = bf
    else:
        fits[rich] = fit_law(
            model, probs, cstart, rigs, rich.spec(spec, used), law,
            progress=progress, rig_start=rig_start,
        )  # fmt: skip
        if failed_base and not fits[rich].success:
            return refused(f"the richest candidate ({rich.label}) failed too: {fits[rich].message}")
    w = fits[ref].weights
    # a candidate with an offset starts from the reference's solution and offsets (its
    # restriction: a capped solve from offset 0 under the reference's weights can stop far
    # from its minimum); one without from the base (the sums T_C+- +- offset it must fit)
    ref_params = _start_of(model, fits[ref], start)
    ref_off = {k: v for k, v in fits[ref].values.items() if k.startswith("offset@")}
    for c in cands:
        if c in fits or (c != base and not supported(c)) or (c == base and failed_base):
            continue
        c_start = _start_of(model, bf, start) if c == base else cstart
        c_rig = rig_start
        if c.offset and ref.offset:
            c_start, c_rig = ref_params, {**(rig_start or {}), **ref_off}
        fits[c] = fit_law(
            model, probs, c_start, rigs, c.spec(spec, used), law, weights=w,
            max_iterations=ALTERNATIVE_CAP, progress=progress, rig_start=c_rig,
        )  # fmt: skip
    n_eff, both = effective_samples(fits[ref], probs)
    # a failed base is not ranked, but a richer candidate must still resolve its extras
    # over it
    simpler = (base,) if failed_base else ()
    kept, bics, decided = rank(fits, n_eff, spec.bic_threshold, simpler)
    for c in sorted(fits, key=lambda c: bics[c]):
        if decided:
            break
        if not fits[c].success:
            fits[c] = fit_law(
                model, probs, _start_of(model, fits[c], start), rigs, c.spec(spec, used), law,
                weights=w,
                progress=progress, rig_start=rig_start, origin=fits[c].start,
            )  # fmt: skip
            kept, bics, decided = rank(fits, n_eff, spec.bic_threshold, simpler)
    adm = admissible(fits, n_eff, simpler)
    unresolved = kept is None  # after a failed base: no richer candidate resolves its extras
    if unresolved:
        kept = base
    record = {
        "test": "BIC on the effective sample size of the logs that see both directions "
        "(n_eff = sum N_i / tau_i over them, from the reference candidate's residuals), "
        "every candidate solved with the reference candidate's weights and the base's sigma0 "
        "law; a richer candidate only if its extra quantities (offsets, X_neg - X) are "
        "resolved: Wald statistic on the covariance with the fitted sines' input error and "
        "the logs' constant torque disturbance above k ln(n_eff)",
        "reference": ref.label,
        "path": path,
        "candidates": {
            c.label: {
                "bic": bics[c],
                "delta_bic": bics[c] - bics[kept] if kept in bics else math.nan,
                "parameters": len(f.names),
                "weighted_ssr": f.ssr,
                "converged": f.success,
                "iterations": f.iterations,
                "extra_parameters_resolved": adm[c],
                "log_constant_rms": getattr(f, "log_constant_rms", None),
            }
            for c, f in fits.items()
        },
        "skipped": skipped,
        "chosen": kept.label,
        "base": base.label,
        "sigma0_law": law,
        "effective_samples": n_eff,
        "logs_both_directions": both,
        "threshold": spec.bic_threshold,
        "decided_at_cap": decided,
    }
    if failed_base:
        # the failed base in the record as what it was: not converged, never ranked
        record["candidates"][base.label] = {
            "bic": None,
            "delta_bic": None,
            "parameters": len(bf.names),
            "weighted_ssr": bf.ssr,
            "converged": False,
            "iterations": bf.iterations,
            "extra_parameters_resolved": None,
            "log_constant_rms": getattr(bf, "log_constant_rms", None),
            "failed": bf.message,
        }
    if unresolved:
        record["not_selected"] = (
            "no richer candidate resolves its extra quantities over the failed base"
        )
        return base, record
    # the margin to the next candidate the rule could have kept (resolved extras only)
    others = [bics[c] - bics[kept] for c in fits if c != kept and adm[c]]
    record["margin"] = min(others) if others else None
    record["_fit"] = fits[kept]  # the kept candidate's capped solve (the refit's start)
    return kept, record


def fit_nls(
    manifest: Manifest,
    logs: list[Log],
    start: LuGreParams,
    *,
    progress: Callable[[str], None] | None = None,
    rig_start: dict[str, float] | None = None,
) -> NLSResult:
    """Fit every ``role = "fit"`` log of ``manifest`` at once with the manifest's model.

    The fit uses the manifest's model (``[fit] model``), each of its laws, and selects among them;
    then the direction model (symmetric or per direction, offset or not, :mod:`.direction`) unless
    ``[fit]`` forces it (``rig_start``: see :func:`fit_law`).

    Parameters
    ----------
    manifest
        The identification manifest (its logs' roles and ``[fit]``).
    logs
        The manifest's loaded logs.
    start
        The start set (:func:`~.report.nls_start`; a LuGre carrier for the classical model).
    progress
        Receives a progress line per solver iteration, or None.
    rig_start
        Start values of fitted inertias and offsets by name (``J_m@rig``, ``offset@rig``).

    Returns
    -------
    NLSResult
        The fit of each law, the kept law, the selection records and the model's section.

    Raises
    ------
    InputError
        A manifest that cannot support the fit (named field), before anything is solved.
    """
    spec = manifest.fit
    model = get_model(spec.model)
    fit_logs = [lg for lg in logs if lg.entry.role == "fit"]
    probs = model.prepare(fit_logs, spec)
    apply_unit_labels(probs)  # linear axes: N, m (identify/nls/units.py)
    check_supports(manifest, probs)
    rigs = {pb.rig.name: pb.rig for pb in probs}
    fits, chosen, selection = _fit_laws(
        model, probs, start, rigs, spec, progress=progress, rig_start=rig_start
    )
    direction = None
    # a failed base still runs the selection, from the data-driven start (not from the
    # failed iterate; see _select_direction): a misspecified base is where a richer
    # candidate is needed
    kept, direction = _select_direction(
        model, manifest, probs, start, rigs, fits, chosen,
        progress=progress, rig_start=rig_start,
    )  # fmt: skip
    if direction is not None and kept.label != direction["base"]:
        # the kept candidate fitted like the base: its own weights and sigma0 selection
        spec = kept.spec(spec, sorted(rigs))
        base_fits = fits
        capped = direction["_fit"]
        offsets = {k: v for k, v in capped.values.items() if k.startswith("offset@")}
        # each law's own parameters from the base's fit of that law; after a failed base
        # from the data-driven start (nothing from the failed iterate)
        own: dict[str, NLSFit | LuGreParams] = (
            dict(base_fits) if base_fits[chosen].success else {law: start for law in base_fits}
        )
        fits, chosen, selection = _fit_laws(
            model, probs, _start_of(model, capped, start), rigs, spec,
            progress=progress, rig_start={**(rig_start or {}), **offsets},
            law_starts=_law_starts(model, capped, own, start),
        )  # fmt: skip
        direction["alternative_fit"] = {
            "label": direction["base"],
            "fit": base_fits[chosen].to_json(),
        }
    if direction is not None:
        direction.pop("_fit", None)
    failed = not fits[chosen].success
    params = None
    rig_params: dict[str, RigParams] = {}
    if not failed:
        params = model.params(fits[chosen])
        for name, rig in rigs.items():
            J = fits[chosen].values.get(f"J_m@{name}", rig.J_m)
            rig_params[name] = RigParams(
                J_m=J, K_C=rig.K_C, rated_torque=rig.rated_torque, counts_per_rev=rig.counts_per_rev
            )
    return NLSResult(
        fits,
        chosen,
        selection,
        probs,
        params,
        rig_params,
        failed,
        model.notes(probs),
        model.smoothing(probs),
        model,
        direction,
    )
