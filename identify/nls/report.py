"""The NLS method end to end: start from the procedure, fit, validate, report, parameter file.

:func:`run_nls` takes the procedure's result (its estimates start the fit; on the constant-
speed map's T_C, T_S, sigma_2, v_s where a map exists, because the break-away reading of T_S
carries the bristle damping), fits every ``role = "fit"`` log (:func:`~.engine.fit_nls`),
simulates every ``role = "validation"`` log with both methods' parameters
(:func:`~servoforge.identify.validation.simulate_log`), and compares with ``meta.truth``
where given.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...models.params import LuGreParams
from ...models.paramset import ParameterSet
from ..logs import Log, read_log
from ..manifest import Manifest
from ..report import ProcedureResult
from ..validation import SimulatedLog, simulate_log
from .engine import NLSResult, fit_nls
from .models import get_model
from .supports import check_manifest_supports
from .units import unit_system

__all__ = ["NLSRun", "nls_start", "run_nls", "nls_summary_lines", "TRUTH_NAMES"]

#: Report order of the friction parameters.
TRUTH_NAMES = ("Tc", "Ts", "sigma2", "vs", "sigma0", "k1", "k2", "k3", "sigma1")


@dataclass
class NLSRun:
    """Result of the NLS method over a manifest."""

    result: NLSResult
    start: LuGreParams
    validation: list[dict[str, Any]] = field(default_factory=list)
    simulated: list[tuple[SimulatedLog, SimulatedLog | None]] = field(default_factory=list)
    truth: ParameterSet | None = None
    comparison: list[dict[str, Any]] = field(default_factory=list)
    #: origin of each fitted parameter's start value (procedure, [fit] start, IDIM-IV, ...)
    start_sources: dict[str, str] = field(default_factory=dict)
    #: the inverse-model (IDIM) fit that gave start values, where one did (JSON-ready)
    inverse_model: dict[str, Any] | None = None

    @property
    def failed(self) -> bool:
        """True if the solver did not converge (nothing is written as a result)."""
        return self.result.failed

    def params(self, manifest: Manifest) -> ParameterSet | None:
        """Return the parameter file (preset format), None when the fit failed."""
        r = self.result
        if r.failed or r.params is None:
            return None
        # LuGreParams -> [friction], StribeckParams (--model classical) -> [classical]
        secs: dict[str, Any] = {r.params.section: r.params}
        fixed = {n: p for n, p in r.rigs.items() if p.K_C > 0}
        for name, p in (fixed or r.rigs).items():
            secs["rig" if len(fixed or r.rigs) == 1 else f"rig_{name}"] = p
        f = r.fit
        und = [f"{n}: undetermined ({why})" for n, why in f.undetermined.items()]
        und += [f"{n}: not moved by the data ({why})" for n, why in f.not_moved.items()]
        meta = {
            **({"units": "linear"} if unit_system(r.problems) == "linear" else {}),
            "name": f"{manifest.name}-nls",
            "title": f"Identified by servoforge identify --method nls from {manifest.name}",
            "sources": [f"manifest {manifest.path.name}: {len(r.problems)} logs fitted"],
            "assumptions": [
                *_model_assumptions(r),
                *und,
            ],
        }
        return ParameterSet(secs, meta)

    def report(self) -> dict[str, Any]:
        """JSON-ready NLS part of report.json."""
        r = self.result
        return {
            "status": "failed" if r.failed else "ok",
            "model": r.model.name,
            "units": unit_system(r.problems),
            "smoothing": r.smoothing,
            "start": self.start.to_mapping(),
            "start_sources": self.start_sources,
            "inverse_model": self.inverse_model,
            "chosen_sigma0_law": r.chosen,
            "model_selection": r.selection,
            "direction_selection": r.direction,
            "direction_model": _direction_label(r),
            "fits": {k: f.to_json() for k, f in r.fits.items()},
            "validation": self.validation,
            "comparison_with_truth": self.comparison,
            "notes": r.notes,
        }


def _model_assumptions(r: NLSResult) -> list[str]:
    out = list(r.model.assumptions(r.chosen, r.smoothing))
    out.append(f"direction model: {_direction_label(r)}" + _direction_why(r))
    return out


def _direction_label(r: NLSResult) -> str:
    """Name the fitted direction model (symmetric / per-direction, + offset) of the result."""
    if r.direction is not None:
        return r.direction["chosen"]
    names = r.fit.names if r.fits else []
    pd = any(n.endswith("_neg") for n in names)
    off = any(n.startswith("offset@") for n in names)
    return ("per-direction" if pd else "symmetric") + (" + offset" if off else "")


def _direction_why(r: NLSResult) -> str:
    d = r.direction
    if d is None:
        return " (as [fit] per_direction / offset set it)"
    if d.get("not_selected"):
        return f" (not selected: {d['not_selected']})"
    m = d.get("margin")
    if m is None:
        return " (no richer candidate's extra parameters resolved beyond the input error)"
    return f" (selected by BIC on n_eff; next candidate +{m:.1f})"


def nls_start(proc: ProcedureResult, manifest: Manifest, record: dict | None = None) -> LuGreParams:
    """Return the start point of the fit of the manifest's model.

    The model's ``start`` (LuGre: :func:`~.lugre.lugre_start`, classical:
    :func:`~.classical.classical_start`) takes the procedure's estimates, ``[fit] start``, and what
    is still missing from the logs' inverse model (:mod:`.starts`). ``record`` (if given) receives
    ``"sources"`` (name -> origin), and where the inverse model was used ``"idim"`` and
    ``"rig_start"`` (J_m / offset starts).
    """
    return get_model(manifest.fit.model).start(proc, manifest, record)


def _sources(record: dict, start: LuGreParams, res: NLSResult, manifest: Manifest) -> dict:
    """Origin of each fitted parameter's start value (the report's ``start_sources``)."""
    src = dict(record.get("sources", {}))
    spec = manifest.fit
    out = {}
    for n in res.fit.names:
        base, _, rig = n.partition("@")
        if n in src:
            out[n] = src[n]
        elif base in spec.start:
            out[n] = "[fit] start"
        elif base == "J_m":
            out[n] = f"manifest [rig.{rig}] J_m"
        elif base == "offset":
            out[n] = "zero (no start given)"
        elif base in src:
            out[n] = src[base]
        elif base in ("k1", "k2", "k3") and "sigma0" in src:
            out[n] = src["sigma0"]
        else:
            out[n] = "procedure"
    return out


def run_nls(
    manifest: Manifest,
    proc: ProcedureResult,
    validation_logs: list[Log] | None = None,
    *,
    progress: Callable[[str], None] | None = None,
    start: LuGreParams | None = None,
    record: dict | None = None,
) -> NLSRun:
    """Fit, validate and compare (see the module docstring).

    ``start`` and its ``record`` (:func:`nls_start`), if the caller has them already (the
    inverse model that may give the start is not fitted twice).
    """
    record = {} if record is None else record
    check_manifest_supports(manifest, proc.logs)  # before a start the logs cannot give
    if start is None:
        start = nls_start(proc, manifest, record)
    res = fit_nls(manifest, proc.logs, start, progress=progress, rig_start=record.get("rig_start"))
    run = NLSRun(res, start, truth=proc.truth)
    run.start_sources = _sources(record, start, res, manifest)
    if record.get("idim") is not None:
        run.inverse_model = record["idim"]["result"].to_json()
        run.inverse_model["start_notes"] = list(record["idim"]["notes"])
    if validation_logs is None:
        validation_logs = [read_log(e) for e in manifest.logs if e.role == "validation"]
    proc_fr = _procedure_set(res, proc)
    # the classical model's held-out logs by its own residual and smoothing (validation.py)
    v_eps = (res.smoothing or {}).get("v_eps")
    for lg in validation_logs:
        if res.params is None:
            break
        rig = res.rigs.get(lg.entry.rig.name)
        par = res.params
        if f"offset@{lg.entry.rig.name}" in res.fit.names:  # that rig's own offset
            par = dataclasses.replace(par, offset=res.fit.estimate[f"offset@{lg.entry.rig.name}"])
        sim = simulate_log(lg, par, rig, spec=manifest.fit, v_eps=v_eps)
        simp = simulate_log(lg, proc_fr, rig, spec=manifest.fit, v_eps=v_eps) if proc_fr else None
        run.simulated.append((sim, simp))
        run.validation.append(
            {
                **sim.to_json(),
                "rms_nls": sim.rms,
                "rms_procedure": None if simp is None else simp.rms,
            }
        )
    if proc.truth is not None and proc.truth.get("friction") is not None:
        run.comparison = _compare(run, proc)
    return run


def _procedure_set(r: NLSResult, proc: ProcedureResult):
    """Return the procedure's estimate of the fitted model (beside the NLS values).

    The estimate is its LuGre set, or for the classical model its Eq. 4.3 map.
    """
    return r.model.procedure_estimate(proc)


def _truth_value(truth: LuGreParams, name: str) -> float | None:
    if name == "sigma0":
        if truth.deflection_dependent:
            return truth.k1 + truth.k2 if truth.k2 == 0 else None
        return truth.sigma0
    if name in ("k1", "k2", "k3") and not truth.deflection_dependent:
        return {"k1": truth.sigma0, "k2": 0.0, "k3": None}[name]
    base = name.split("@")[0]
    if base.endswith("_neg"):
        return truth.negative(base[:-4])
    if base == "offset":
        return truth.offset
    return getattr(truth, base, None)


def _compare(run: NLSRun, proc: ProcedureResult) -> list[dict[str, Any]]:
    truth = proc.truth.friction
    f = run.result.fit
    pe = _procedure_set(run.result, proc)
    out = []
    for n in f.names:
        tv = _truth_value(truth, n)
        if tv is None:
            continue
        e, se = f.estimate[n], f.se.get(n)
        pv = getattr(pe, n, None) if pe is not None and n in TRUTH_NAMES else None
        if n == "sigma0" and pe is not None and not pe.deflection_dependent:
            pv = pe.sigma0
        out.append(
            {
                "parameter": n,
                "truth": tv,
                "nls": e,
                "nls_se": se,
                "nls_interval": f.interval.get(n),
                "nls_relative_error": (e - tv) / tv if tv else None,
                "nls_error_in_se": (e - tv) / se if se else None,
                "undetermined": f.undetermined.get(n),
                "procedure": pv,
                "procedure_relative_error": (pv - tv) / tv if (pv is not None and tv) else None,
            }
        )
    return out


def _g(v, fmt=".4g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{fmt}}"


def nls_summary_lines(run: NLSRun, proc: ProcedureResult | None) -> list[str]:
    """Side-by-side summary: procedure, NLS with SE and interval, truth."""
    r = run.result
    L = []
    if r.failed:
        for law, f in r.fits.items():
            L.append(
                f"NLS FAILED (sigma0 {law}): solver status {f.status}: {f.message}; "
                f"{f.iterations} iterations. Best iterate (not a result): "
                + ", ".join(f"{n} {_g(v)}" for n, v in f.estimate.items())
            )
        return L
    f = r.fit
    pe = _procedure_set(r, proc) if proc is not None else None
    truth = run.truth.friction if (run.truth and run.truth.get("friction")) else None
    label = r.model.short_label(r.chosen, r.smoothing)
    L.append(
        f"NLS fit ({label}): "
        f"{len(r.problems)} logs, {f.n} residuals, {f.iterations} Gauss-Newton iterations, "
        f"{f.seconds:.1f} s, solver: {f.message}"
    )
    L.append(
        "  intervals: cluster-jackknife sandwich covariance over blocks of the logs "
        "(correlated residuals), "
        + (
            f"plus the input's error (fitted sine, a cascade's held force: "
            f"{len(f.input_error_logs)} logs), "
            if f.input_error_logs
            else ""
        )
        + (
            "plus what leaving out whole logs shows beyond their blocks (largest: "
            f"{f.largest_log_shares(2)}), "
            if getattr(f, "log_level_share", None)
            else ""
        )
        + (
            f"plus each log's own constant torque error as one cluster (RMS "
            f"{f.log_constant_rms:.3g} N m over {f.log_constant_logs} logs), "
            if getattr(f, "log_constant_rms", None)
            else ""
        )
        + f"{100 * 0.95:g} % = estimate +- 1.96 SE"
    )
    head = f"  {'parameter':<12}{'procedure':>11}{'NLS':>12}{'SE':>10}  {'95 % interval':<25}"
    if truth is not None:
        head += f"{'truth':>10}{'proc err':>10}{'NLS err':>9}{'err/SE':>8}"
    L.append(head)
    for n in f.names:
        e, se, ci = f.estimate[n], f.se.get(n), f.interval.get(n)
        pv = getattr(pe, n, None) if (pe is not None and n in TRUTH_NAMES) else None
        if n == "sigma0" and pe is not None:
            pv = pe.sigma0 if not pe.deflection_dependent else None
        cis = "at bound" if n in f.at_bound else (f"[{_g(ci[0])}, {_g(ci[1])}]" if ci else "-")
        line = f"  {n:<12}{_g(pv):>11}{_g(e):>12}{_g(se, '.2g'):>10}  {cis:<25}"
        if truth is not None:
            tv = _truth_value(truth, n)
            pr = f"{100 * (pv - tv) / tv:+.1f}%" if (pv is not None and tv) else "-"
            er = f"{100 * (e - tv) / tv:+.2f}%" if tv else "-"
            zs = f"{(e - tv) / se:+.1f}" if (se and tv is not None) else "-"
            line += f"{_g(tv):>10}{pr:>10}{er:>9}{zs:>8}"
        if n in f.undetermined:
            line += f"  UNDETERMINED ({f.undetermined[n]})"
        if n in f.not_moved:
            line += "  NOT MOVED BY THE DATA"
        L.append(line)
    if run.start_sources:
        L.append(
            "  start values from: "
            + "; ".join(f"{n}: {run.start_sources[n]}" for n in f.names if n in run.start_sources)
        )
    if run.inverse_model is not None:
        im = run.inverse_model
        why = "; instruments: no errors-in-variables bias" if im["method"] == "IDIM-IV" else ""
        L.append(
            f"  inverse model ({im['method']}, the start values' fit{why}): "
            + ", ".join(
                f"{n} {_g(b)} +- {_g(im['stderr'][n], '.2g')}" for n, b in im["estimates"].items()
            )
        )
    L.append(
        "  determined by: "
        + "; ".join(f"{n}: {', '.join(f.determined_by.get(n, [])) or '-'}" for n in f.names)
    )
    L.append(
        "  residual RMS by kind: "
        + ", ".join(f"{k} {_g(v['rms'], '.3g')} {v['unit']}" for k, v in f.rms_kind.items())
    )
    big = np.argsort([-abs(x) for x in f.correlation[np.triu_indices(len(f.names), 1)]])
    iu = np.triu_indices(len(f.names), 1)
    pairs = [
        f"{f.names[iu[0][k]]}/{f.names[iu[1][k]]} {f.correlation[iu[0][k], iu[1][k]]:+.2f}"
        for k in big[:4]
        if np.isfinite(f.correlation[iu[0][k], iu[1][k]])
    ]
    if pairs:
        L.append("  largest correlations: " + ", ".join(pairs))
    if f.undetermined:
        L.append(
            "  WARNING undetermined by these logs: "
            + ", ".join(f"{n} ({why})" for n, why in f.undetermined.items())
        )
    if f.not_moved:
        L.append(
            "  WARNING not moved by the data (the start set these values): "
            + ", ".join(f"{n} ({why})" for n, why in f.not_moved.items())
        )
    if r.selection:
        s = r.selection
        L.append(
            f"model selection (BIC on n_eff = {s['effective_samples']:.0f} of {s['samples']} "
            f"samples): BIC constant {s['bic_constant']:.1f}, sigma0(z) {s['bic_sigma0_z']:.1f}, "
            f"decrease {s['delta_bic']:.1f} vs threshold {s['threshold']:g}: prefers "
            f"{s['prefers']}"
        )
    L.extend(_direction_lines(r))
    for v in run.validation:
        L.append(
            f"validation {v['log']} ({v['kind']}): RMS {v['signal']} NLS {_g(v['rms_nls'], '.3g')} "
            f"{v['unit']}, procedure {_g(v['rms_procedure'], '.3g')} {v['unit']}"
        )
    return L


def _direction_lines(r: NLSResult) -> list[str]:
    """Return the summary lines of the direction-model selection (the choice, by how much)."""
    d = r.direction
    if d is None:
        return [f"direction model: {_direction_label(r)} (forced by [fit] per_direction / offset)"]
    path = [f"  path: {d['path']}"] if d.get("path") else []
    if d.get("not_selected"):
        return [f"direction model: {d['chosen']} (not selected: {d['not_selected']})", *path]
    # a failed base (not ranked, bic None) is listed last, as failed
    ranked = {lab: c for lab, c in d["candidates"].items() if c["bic"] is not None}
    cands = sorted(ranked.items(), key=lambda kv: kv[1]["bic"])
    parts = [
        f"{lab} {c['bic']:.1f} ({c['delta_bic']:+.1f}{'' if c['converged'] else ', capped'}"
        f"{'' if c.get('extra_parameters_resolved', True) else ', extra not resolved'})"
        for lab, c in cands
    ]
    parts += [
        f"{lab} failed, not ranked" for lab, c in d["candidates"].items() if lab not in ranked
    ]
    L = [
        f"direction model selection (BIC on n_eff = {d['effective_samples']:.0f}, "
        f"{len(d['logs_both_directions'])} logs seeing both directions; sigma0 "
        f"{d['sigma0_law']}): "
        + ", ".join(parts)
        + f": chosen {d['chosen']}"
        + (f" by dBIC {d['margin']:.1f}" if d.get("margin") is not None else ""),
        *(path if d["candidates"].keys() != ranked.keys() else []),
    ]
    for lab, why in d.get("skipped", {}).items():
        L.append(f"  candidate {lab} not fitted: {why}")
    return L
