"""Run the Sec. 4.3.4 procedure over a manifest and assemble parameters and report.

:func:`run_procedure` reads every log of the manifest (any bad log stops everything with its
located :class:`~servoforge.models.errors.InputError`, before anything is written), runs each
step on the logs of its kind, and returns a :class:`ProcedureResult` holding the step
results, the parameter set in the preset format, and a JSON-ready report. With a truth file
named in the manifest's ``meta.truth`` (the virtual rig writes one) every estimate is put
next to its true value, with the reason for the difference.
"""

from __future__ import annotations

import contextlib
import math
import re
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..models.errors import InputError
from ..models.params import LuGreParams, Params
from ..models.paramset import ParameterSet, load_parameter_file
from ..models.reporter import warn
from .logs import Log, UnusableLog, read_log
from .manifest import KINDS, Manifest
from .procedure import (
    BreakAwayResult,
    HysteresisResult,
    IntegralResult,
    Sigma0Fit,
    StartStopResult,
    StepResult,
    coulomb_viscous_integral,
    fit_sigma0_z,
    sigma0_hysteresis,
    sigma1_step,
    start_stop_breakaway,
    static_breakaway,
    stribeck_from_map,
)
from .stribeck import StribeckFit

__all__ = ["ProcedureResult", "run_procedure", "summary_lines", "THESIS_K"]

#: The thesis's sigma_0(z) coefficients (taken from its ref. [42]).
THESIS_K = (2.06, 4.4, 0.004)


@dataclass
class ProcedureResult:
    """Everything the procedure found."""

    manifest: Manifest
    logs: list[Log]
    maps: dict[str, StribeckFit] = field(default_factory=dict)
    integral: list[IntegralResult] = field(default_factory=list)
    breakaway: list[BreakAwayResult] = field(default_factory=list)
    hysteresis: list[HysteresisResult] = field(default_factory=list)
    sigma0_fit: Sigma0Fit | None = None
    steps: list[StepResult] = field(default_factory=list)
    start_stop: list[StartStopResult] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    params: ParameterSet | None = None
    truth: ParameterSet | None = None
    comparison: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: Logs skipped as unusable (below the resolution): {"file", "line", "reason"}.
    skipped_logs: list[dict] = field(default_factory=list)

    def report(self) -> dict[str, Any]:
        """JSON-ready report."""
        m = self.manifest
        skipped = {str(lg.path.relative_to(m.path.parent)): lg.skipped for lg in self.logs}
        return _clean(
            {
                "manifest": str(m.path),
                "name": m.name,
                "logs": {
                    "read": len(self.logs),
                    "by_kind": {k: len(m.of_kind(k)) for k in KINDS if m.of_kind(k)},
                    "rows_skipped": sum(skipped.values()),
                    "skipped_by_file": {k: v for k, v in skipped.items() if v},
                },
                "stribeck_maps": {k: f.to_json() for k, f in self.maps.items()},
                "integral_method": [_integral_json(r) for r in self.integral],
                "breakaway": [_dc_json(r) for r in self.breakaway],
                "hysteresis": [_dc_json(r) for r in self.hysteresis],
                "sigma0_z_fit": None if self.sigma0_fit is None else self.sigma0_fit.to_json(),
                "thesis_k": dict(zip(("k1", "k2", "k3"), THESIS_K, strict=True)),
                "step_response": [_dc_json(r) for r in self.steps],
                "start_stop": [_dc_json(r) for r in self.start_stop],
                "kept_for_verification": self.kept,
                "parameters": None if self.params is None else self.params.to_dict(),
                "comparison_with_truth": self.comparison,
                "notes": self.notes,
                "warnings": [f"skipped {d['file']}: {d['reason']}" for d in self.skipped_logs],
                "skipped_logs": self.skipped_logs,
            }
        )


def _clean(v):
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _dc_json(r) -> dict:
    out = {}
    for k, v in vars(r).items():
        if isinstance(v, np.ndarray):
            continue
        out[k] = v
    return out


def _integral_json(r: IntegralResult) -> dict:
    d = _dc_json(r)
    d["windows"] = len(r.windows)
    return d


def _section_name(kind: str, label: str) -> str:
    q = re.sub(r"[^A-Za-z0-9]+", "", label) or "map"
    return f"{kind}_{q}"


def _mean(xs):
    return float(np.mean(xs)) if xs else None


def run_procedure(
    manifest: Manifest,
    *,
    progress: Callable[[str], None] | None = None,
    strict: bool = False,
) -> ProcedureResult:
    """Read every log, run each Sec. 4.3.4 step on the logs of its kind, build parameters.

    A log that is valid but unusable (:class:`~.logs.UnusableLog`: motion below the encoder
    resolution) is skipped, with a warning in the report (``skipped_logs``, ``warnings``) and
    the summary; with ``strict=True`` it is refused like a bad log.

    Parameters
    ----------
    manifest
        The manifest (:func:`~.manifest.load_manifest`).
    progress
        Called with a line per step.
    strict
        Refuse an unusable log instead of skipping it.

    Returns
    -------
    ProcedureResult
        The parameters, each step's result and the report.

    Raises
    ------
    InputError
        The first bad log (file, line, column, what to do), or a step that cannot run on the
        data (too few points); in strict mode also the first unusable log.
    """

    def say(msg: str) -> None:
        if progress:
            progress(msg)

    skipped: list[dict] = []

    def unusable(err: UnusableLog) -> None:
        if strict:
            err.hint = (err.hint + "; " if err.hint else "") + "without --strict it is skipped"
            raise err
        rel = Path(str(err.path))
        with contextlib.suppress(ValueError):
            rel = rel.relative_to(manifest.path.parent)
        skipped.append({"file": str(rel), "line": err.line, "reason": err.message})
        warn(progress, f"skipped {rel}: {err.message}")

    logs: list[Log] = []
    n = len(manifest.logs)
    for k, entry in enumerate(manifest.logs, start=1):
        if progress and (k == 1 or k == n or k % 20 == 0):
            say(f"reading logs: {k}/{n}")
        try:
            logs.append(read_log(entry))
        except UnusableLog as err:
            unusable(err)
    res = ProcedureResult(manifest, logs, skipped_logs=skipped)
    by_kind: dict[str, list[Log]] = defaultdict(list)
    for lg in logs:
        by_kind[lg.entry.kind].append(lg)

    # Step 3 first: the map needs nothing else.
    groups: dict[str, list[Log]] = defaultdict(list)
    for lg in by_kind["constant_speed"]:
        groups[lg.entry.label].append(lg)
    for label, lgs in groups.items():
        say(f"Stribeck map '{label}': {len(lgs)} runs, least squares on Eq. 4.3")
        res.maps[label] = stribeck_from_map(label, lgs)

    for lg in by_kind["position_square_accel"]:
        say(f"integral method (Eqs. 4.14-4.29): {lg.name}")
        res.integral.append(coulomb_viscous_integral(lg))
        res.breakaway.append(static_breakaway(lg))

    for lg in by_kind["sine_torque"]:
        say(f"hysteresis (Eqs. 4.31-4.32): {lg.name}")
        # Classified by motion only: the break-away T_S can read high (see its approximation).
        try:
            res.hysteresis.append(sigma0_hysteresis(lg))
        except UnusableLog as err:
            unusable(err)
    stick = [h for h in res.hysteresis if not h.sliding]
    if len(stick) >= 3:
        say(f"sigma0(z) (Eq. 4.33): least squares on {len(stick)} amplitudes")
        res.sigma0_fit = fit_sigma0_z([h.z for h in stick], [h.sigma0_spring for h in stick])

    sigma2_est = _mean([r.sigma2 for r in res.integral])
    if sigma2_est is None and res.maps:
        sigma2_est = _mean([f.pos.sigma2 for f in res.maps.values()])
    for lg in by_kind["step_torque"]:
        if sigma2_est is None:
            raise InputError(
                "sigma_1 from a step response needs sigma_2 (Eq. 4.36), and the manifest has "
                "neither a position-control run nor a constant-speed map",
                path=lg.path,
                hint="add the logs of step (1) or (2) of Sec. 4.3.4",
            )
        say(f"step response (Eqs. 4.34-4.36): {lg.name}")
        try:
            res.steps.append(sigma1_step(lg, sigma2=sigma2_est))
        except UnusableLog as err:
            unusable(err)

    for lg in by_kind["start_stop"]:
        res.start_stop.append(start_stop_breakaway(lg))
    res.kept = [str(lg.path) for lg in by_kind["square_torque_pd"]]

    if skipped and len({d["file"] for d in skipped}) == len(manifest.logs):
        first = skipped[0]
        raise InputError(
            f"no usable log: all {len(manifest.logs)} were skipped; the first: {first['reason']}",
            path=manifest.path.parent / first["file"],
            line=first["line"],
            hint="nothing to identify from: raise the excitation or use a finer encoder",
        )
    res.params = _parameters(res)
    truth_name = manifest.meta.get("truth")
    if truth_name:
        res.truth = load_parameter_file(manifest.path.parent / str(truth_name))
        res.comparison = _compare(res)
    return res


def _parameters(res: ProcedureResult) -> ParameterSet:
    sections: dict[str, Params] = {}
    for label, fit in res.maps.items():
        sections[_section_name("classical", label)] = fit.params()
    Tc = _mean([r.Tc for r in res.integral])
    sigma2 = _mean([r.sigma2 for r in res.integral])
    Ts = _mean([b.Ts for b in res.breakaway])
    src = "integral method / break-away"
    if Tc is None and res.maps:
        first = next(iter(res.maps.values()))
        Tc, sigma2, Ts, src = first.pos.Tc, first.pos.sigma2, first.pos.Ts, "constant-speed map"
    vs = None
    if res.maps:
        vals = []
        for f in res.maps.values():
            vals.append(f.pos.vs)
            if f.neg is not None:
                vals.append(f.neg.vs)
        vs = float(np.mean(vals))
    sigma1 = _mean([s.sigma1 for s in res.steps])
    kw: dict[str, float] = {}
    if res.sigma0_fit is not None:
        kw = {"k1": res.sigma0_fit.k1, "k2": res.sigma0_fit.k2, "k3": res.sigma0_fit.k3}
    elif res.hysteresis and any(not h.sliding for h in res.hysteresis):
        kw = {"sigma0": _mean([h.sigma0_spring for h in res.hysteresis if not h.sliding])}
    missing = [
        n
        for n, v in (
            ("T_C", Tc),
            ("sigma_2", sigma2),
            ("T_S", Ts),
            ("v_s", vs),
            ("sigma_1", sigma1),
        )
        if v is None
    ]
    if not kw:
        missing.append("sigma_0")
    if missing:
        if res.integral or res.hysteresis or res.steps:
            res.notes.append(
                f"no [friction] (LuGre) section: the manifest's logs give no {', '.join(missing)}"
            )
    else:
        if Ts < Tc:
            res.notes.append(f"T_S = {Ts:.4g} < T_C = {Tc:.4g}: T_S set to T_C")
            Ts = Tc
        sections["friction"] = LuGreParams(
            Tc=Tc, Ts=Ts, sigma2=sigma2, vs=vs, sigma1=max(sigma1, 0.0), **kw
        )
        res.notes.append(f"[friction]: T_C, sigma_2, T_S from the {src}; v_s from the map fit")
    rigs = {lg.entry.rig.name: lg.entry.rig for lg in res.logs if not lg.entry.rig.free}
    for name, rig in rigs.items():
        p = rig.params()
        if p is not None:
            sections["rig" if len(rigs) == 1 else _section_name("rig", name)] = p
    flags = [
        f"{_section_name('classical', label)} v{'>' if d.direction > 0 else '<'}0: {n}"
        for label, fit in res.maps.items()
        for d in (fit.pos, fit.neg)
        if d is not None
        for n in d.notes
    ]
    meta = {
        "name": f"{res.manifest.name}-identified",
        "title": f"Identified by servoforge identify --method procedure from {res.manifest.name}",
        "sources": [f"manifest {res.manifest.path.name}: {len(res.logs)} logs"],
        "assumptions": [
            "Sec. 4.3.4 procedure, step by step; see report.json for each step's approximation",
            *flags,
        ],
    }
    return ParameterSet(sections, meta)


_WHY = {
    "Tc": "integral method: Stribeck term neglected above half the peak speed; encoder "
    "quantization and torque noise",
    "sigma2": "integral method over a narrow speed range (about 6-13 rad/s)",
    "Ts": "break-away reading includes the bristle damping sigma_1 dz/dt = (sigma_1/sigma_0) "
    "dT/dt at the run's torque rate; the thesis's reading assumes slow loading",
    "vs": "least squares on the constant-speed map (free link)",
    "sigma1": "second-order fit with sigma_0 constant and z = theta (Eq. 4.10); sigma_2 from "
    "step (1)",
    "k1": "the hysteresis secants take theta for z and neglect sigma_1 dz/dt; near T_S z lags "
    "theta (the |v| term of Eq. 4.5) and the loops widen, so the largest stiction amplitude "
    "reads low and pulls k1 down",
    "k2": "see k1",
    "k3": "see k1",
}


def _compare(res: ProcedureResult) -> list[dict]:
    out = []
    truth = res.truth.get("friction") if res.truth is not None else None
    est = res.params.get("friction") if res.params is not None else None
    if truth is None:
        return out
    # the maps are compared below even without a LuGre estimate (constant-speed logs only)
    names = ("Tc", "sigma2", "Ts", "vs", "sigma1", "k1", "k2", "k3", "sigma0") if est else ()
    for name in names:
        tv, ev = getattr(truth, name, None), getattr(est, name, None)
        if tv is None or ev is None:
            continue
        why = _WHY.get(name, "")
        if name == "k2" and tv == 0:
            why = (
                "the truth has k2 = 0, a constant sigma_0 = k1: compared in absolute terms; "
                "see the sigma0(0) row"
            )
        out.append(_row(name, ev, tv, why))
    if est is not None and (truth.deflection_dependent or est.deflection_dependent):
        # sigma_0 at zero deflection is defined for both forms (and never zero), so it stays
        # comparable when the truth is a constant sigma_0 (k2 = 0) or the estimate is.
        out.append(
            _row(
                "sigma0(0) = k1 + k2",
                est.sigma0_at(0.0),
                truth.sigma0_at(0.0),
                "the bristle stiffness at rest, defined for a constant and a sigma_0(z) "
                "alike; see k1",
            )
        )
    for label, fit in res.maps.items():
        if fit.asymmetry is not None:
            out.append(
                _row(
                    f"map[{label}].offset + (T_C+ - T_C-)/2",
                    fit.asymmetry,
                    truth.offset + 0.5 * (truth.Tc - truth.negative("Tc")),
                    "half the two maps' T_C difference: the offset and the asymmetry together",
                )
            )
        for d in (fit.pos, fit.neg):
            if d is None:
                continue
            tag = "+" if d.direction > 0 else "-"
            for name in ("Tc", "Ts", "sigma2", "vs"):
                # the v < 0 map is compared with the *_neg truth; a map sees T_C+ + offset
                # and T_C- - offset (likewise T_S), the sliding torque it measures
                tv = getattr(truth, name) if d.direction > 0 else truth.negative(name)
                why = "constant-speed means of a PI-controlled free link; torque noise"
                if name in ("Tc", "Ts") and truth.offset:
                    tv += truth.offset if d.direction > 0 else -truth.offset
                    why = f"truth {name}{tag} {tag} offset (what a map measures); {why}"
                out.append(_row(f"map[{label}]{tag}.{name}", getattr(d, name), tv, why))
            if d.min_speed_fit is not None:
                out.append(
                    _row(
                        f"map[{label}]{tag}.vs_thesis_reading",
                        d.min_speed_fit,
                        truth.vs if d.direction > 0 else truth.negative("vs"),
                        "the thesis reads v_s as the speed of minimum friction; with "
                        "sigma_2 > 0 the minimum of Eq. 4.3 lies above v_s",
                    )
                )
    return out


def _row(name: str, ev: float, tv: float, why: str) -> dict:
    """One comparison row; the relative error is None where the truth is zero."""
    return {
        "parameter": name,
        "estimate": ev,
        "truth": tv,
        "absolute_error": ev - tv,
        "relative_error": (ev - tv) / tv if tv != 0 else None,
        "why": why,
    }


def _err_text(c: dict) -> str:
    if c["relative_error"] is None:
        return f"(abs. {c['absolute_error']:+.3g})"
    return f"({100 * c['relative_error']:+.1f} %)"


def _g(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def summary_lines(res: ProcedureResult) -> list[str]:
    """Human-readable summary of every step (what ``servoforge identify`` prints)."""
    L = []
    rep = res.report()
    kinds = ", ".join(f"{k} {v}" for k, v in rep["logs"]["by_kind"].items())
    L.append(
        f"{rep['logs']['read']} logs read ({kinds}); "
        f"{rep['logs']['rows_skipped']} rows skipped as declared"
    )
    for label, f in res.maps.items():
        L.append(f"Stribeck map '{label}' (Eq. 4.3 least squares, {len(f.points)} runs):")
        for d in (f.pos, f.neg):
            if d is None:
                continue
            tag = "v > 0" if d.direction > 0 else "v < 0"
            L.append(
                f"  {tag}: T_C {_g(d.Tc)} N m, T_S {_g(d.Ts)} N m, sigma_2 {_g(d.sigma2)} "
                f"N m s/rad, v_s {_g(d.vs)} rad/s ({_g(d.vs * 30 / math.pi)} rpm), "
                f"rms residual {_g(d.rms)} N m"
            )
            L.append(
                f"         thesis reading (speed of minimum friction): data "
                f"{_g(d.min_speed_data)} rad/s, fitted curve {_g(d.min_speed_fit)} rad/s"
                + ("" if d.vs_identified else "  [v_s not identifiable: no Stribeck dip]")
            )
        if f.asymmetry is not None:
            L.append(
                f"  half the maps' T_C difference = offset + (T_C+ - T_C-)/2 = "
                f"{_g(f.asymmetry)} N m (a constant torque such as the payload's gravity and "
                "a direction asymmetry of the friction add here; sliding runs alone cannot "
                "split them)"
            )
    for r in res.integral:
        L.append(
            f"integral method {Path(r.file).name}: T_C {_g(r.Tc)} +- {_g(r.stderr['Tc'])} N m, "
            f"sigma_2 {_g(r.sigma2)} +- {_g(r.stderr['sigma2'])} N m s/rad over "
            f"{len(r.windows)} windows in [{r.segment[0]:.3f}, {r.segment[1]:.3f}] s; "
            f"thesis 3-point (4.25-4.26): T_C {_g(r.three_point['Tc'])}, sigma_2 "
            f"{_g(r.three_point['sigma2'])}"
        )
    for b in res.breakaway:
        L.append(f"break-away {Path(b.file).name}: T_S {_g(b.Ts)} N m at t = {b.t_break:.3f} s")
    for h in res.hysteresis:
        L.append(
            f"hysteresis {Path(h.file).name}: T0 {_g(h.T0)} N m, z {_g(h.z)} rad, "
            + (
                f"sliding (peak {_g(h.peak_displacement)} rad, no sigma_0)"
                if h.sliding
                else f"sigma_0 {_g(h.sigma0)} (with K_C: {_g(h.sigma0_spring)}) N m/rad"
            )
        )
    if res.sigma0_fit is not None:
        s = res.sigma0_fit
        L.append(
            f"sigma_0(z) fit (Eq. 4.33): k1 {_g(s.k1)}, k2 {_g(s.k2)}, k3 {_g(s.k3)} "
            f"(thesis, from literature: {THESIS_K[0]}, {THESIS_K[1]}, {THESIS_K[2]})"
        )
    for s in res.steps:
        L.append(
            f"step {Path(s.file).name}: {_g(s.amplitude)} N m, sigma_0 {_g(s.sigma0)} N m/rad, "
            f"sigma_1 {_g(s.sigma1)} N m s/rad, zeta {_g(s.zeta)}, omega {_g(s.omega)} rad/s"
        )
    for ss, lg in zip(
        res.start_stop, [g for g in res.logs if g.entry.kind == "start_stop"], strict=True
    ):
        for st in ss.starts:
            tag = (
                f"T_S {_g(st.get('Ts'))} N m"
                if st["resolved"]
                else f"not resolved (rest to {_g(st['plateau'])} rad/s within "
                f"{st['samples']} sample(s) of {st['dt'] * 1e3:g} ms)"
            )
            L.append(f"start-stop {lg.entry.label}/{lg.name} start at {st['t']:.2f} s: {tag}")
    if res.kept:
        L.append(f"{len(res.kept)} square_torque_pd logs kept for verification")
    if res.comparison:
        L.append("estimate vs truth:")
        for c in res.comparison:
            L.append(
                f"  {c['parameter']:<28} {_g(c['estimate']):>10} vs {_g(c['truth']):>10}  "
                f"{_err_text(c)}  {c['why']}"
            )
    L.extend(res.notes)
    L.extend(f"WARNING: skipped {d['file']}: {d['reason']}" for d in res.skipped_logs)
    return L
