"""The one path from a manifest to an identification result: :func:`run`.

``run(manifest, method=..., model=...) -> IdentifyResult`` is what ``servoforge identify``,
the fleet (:mod:`.fleet`), ``servoforge demo`` and the checks call; ``validate`` (below) is what
``servoforge validate`` calls. Steps:

1. the Sec. 4.3.4 procedure on the ``role = "fit"`` logs (:func:`.report.run_procedure`): the
   result of ``method = "procedure"``, and the start of the NLS fit;
2. ``method = "nls"`` or ``"both"``: the NLS fit of the manifest's model (``[fit] model``, or
   ``model``) over every fitted log (:func:`.nls.report.run_nls`), with the held-out
   (``role = "validation"``) logs simulated by both methods' parameters.

``both`` means both **where the data allow**: when the logs cannot determine the NLS fit
(:func:`.nls.check_manifest_supports`: e.g. constant-speed runs only on a rig without J_m) or
give it no start point, the procedure's result is the result and a warning says why and which
manifest field would enable the NLS. With ``method = "nls"`` the same is a refusal (exit 2).
A solver failure is a result too: marked failed (:attr:`IdentifyResult.failed`), with the best
iterate and the reason in the report and no parameter file.

The rigid-body rule (:func:`rigid_body_rule`): where every fitted log is a closed-loop run
whose NLS residual is the torque along the measured motion (``--model classical``, no declared
loop), the NLS regresses the logged force on a twice-differentiated noisy position the drive
reacts to: errors in variables by construction, a biased inertia (observed -0.58 % on the
virtual 2 kg axis, 7.6 SE). Where IDIM-IV (instruments from the closed loop simulated with
the fitted control law, :mod:`.idim`) ran on the same logs for the start values, converged,
and fits the same model (symmetric, no Stribeck drop in the data), the result's inertia,
viscous, Coulomb and offset are IDIM-IV's with its standard errors; the NLS values are
reported beside (``report.json`` ``rigid_body``, a summary line). Every other parameter, and
every other path, stays the NLS's.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..models.errors import InputError
from ..models.jsonio import write_json
from ..models.paramset import ParameterSet, atomic_write_text
from .atomic import atomic_dir
from .logs import Log, read_log
from .manifest import Manifest
from .nls.report import NLSRun, nls_summary_lines, run_nls
from .nls.supports import check_manifest_supports, check_validation_rigs
from .report import ProcedureResult, _clean, run_procedure, summary_lines
from .validation import LogValidation, validate_manifest

__all__ = ["METHODS", "IdentifyResult", "rigid_body_rule", "run", "validate"]

#: The identification methods (``--method``).
METHODS = ("both", "nls", "procedure")


@dataclass
class IdentifyResult:
    """Everything one identification of a manifest found.

    Attributes
    ----------
    manifest
        The manifest identified (with ``[fit] model`` as used).
    method
        ``"procedure"``, ``"nls"`` or ``"both"`` (as asked).
    procedure
        The Sec. 4.3.4 procedure's result (always run: it starts the NLS fit).
    nls
        The NLS run, None when it was not asked for or the data do not support it.
    warnings
        What the user must know about this result beyond the methods' own reports (an NLS
        not fitted and why; skipped logs are in the procedure's report).
    """

    manifest: Manifest
    method: str
    procedure: ProcedureResult
    nls: NLSRun | None = None
    warnings: list[str] = field(default_factory=list)
    #: where :func:`rigid_body_rule` fired: the IDIM-IV values that replace the NLS's
    rigid_body: dict[str, Any] | None = None

    @property
    def failed(self) -> bool:
        """The NLS solver failed: the result is marked failed and has no parameter set."""
        return self.nls is not None and self.nls.failed

    @property
    def selection(self) -> dict[str, Any] | None:
        """The NLS model selection record (None without an NLS fit or a selection)."""
        return None if self.nls is None else self.nls.result.selection

    @property
    def validation(self) -> list[dict[str, Any]]:
        """The held-out logs simulated with both methods' parameters (NLS runs only)."""
        return [] if self.nls is None else self.nls.validation

    def params(self) -> ParameterSet | None:
        """Return the result's parameter set.

        The result's parameter set: the NLS's where it was fitted (None if it failed), with
        the rigid-body values of :attr:`rigid_body` where that rule fired; else the
        procedure's.
        """
        if self.nls is None:
            return self.procedure.params
        if self.rigid_body is None or self.failed:
            return self.nls.params(self.manifest)
        r = self.nls.result
        values = dict(r.fit.values)
        for name, row in self.rigid_body["parameters"].items():
            values[name] = row["estimate"]
        # T_S keeps the NLS's drop above T_C (zero at its bound T_S = T_C: no drop in the data)
        values["Ts"] = values["Tc"] + max(r.fit.values["Ts"] - r.fit.values["Tc"], 0.0)
        fit = dataclasses.replace(r.fit, values=values)
        rigs = {
            n: dataclasses.replace(p, J_m=values.get(f"J_m@{n}", p.J_m)) for n, p in r.rigs.items()
        }
        result = dataclasses.replace(
            r, fits={**r.fits, r.chosen: fit}, params=r.model.params(fit), rigs=rigs
        )
        ps = dataclasses.replace(self.nls, result=result).params(self.manifest)
        ps.meta["assumptions"].append(self.rigid_body["why"])
        return ps

    def report(self) -> dict[str, Any]:
        """JSON-ready ``report.json``."""
        if self.method == "procedure":
            return _clean(self.procedure.report())
        rep: dict[str, Any] = {}
        if self.method == "both" or self.nls is None:
            rep["procedure"] = self.procedure.report()
        if self.nls is not None:
            rep["nls"] = self.nls.report()
        else:
            rep["nls"] = {"status": "not fitted", "reason": self.warnings[:1]}
        if self.rigid_body is not None:
            rep["rigid_body"] = self.rigid_body
        rep["status"] = "failed" if self.failed else "ok"
        rep["warnings"] = list(self.warnings)
        return _clean(rep)

    def summary_lines(self) -> list[str]:
        """Return the printed summary (``summary.txt``)."""
        proc = summary_lines(self.procedure)
        warn = [f"WARNING: {w}" for w in self.warnings]
        if self.nls is None:
            return [*proc, *([""] if warn else []), *warn]
        nls = nls_summary_lines(self.nls, self.procedure) + _rigid_body_lines(self.rigid_body)
        if self.method == "nls":
            return [*nls, *warn]
        return [*proc, "", *nls, *warn]

    def written(self, plots: bool = True) -> str:
        """Return the files :meth:`write` writes, as a line."""
        files = "report.json, summary.txt" if self.params() is None else (
            "params.toml, report.json, summary.txt"
        )  # fmt: skip
        return files + (", plots/" if plots else "")

    def write_into(self, tmp: Path, *, plots: bool = True, progress=None) -> None:
        """Write the result set into the (empty, temporary) directory ``tmp``."""
        tmp = Path(tmp)
        params = self.params()
        if params is not None:
            params.write(tmp / "params.toml")
        write_json(tmp / "report.json", self.report())
        atomic_write_text(tmp / "summary.txt", "\n".join(self.summary_lines()) + "\n")
        if not plots:
            return
        if progress:
            progress("plots")
        from .plots import write_nls_plots, write_plots

        if self.method != "nls" or self.nls is None:
            write_plots(self.procedure, tmp / "plots")
        if self.nls is not None and not self.failed:
            write_nls_plots(self.nls, self.procedure, tmp / "plots")

    def write(self, out: str | Path, *, plots: bool = True) -> Path:
        """Write the result set to ``out`` whole or not at all (:func:`.atomic.atomic_dir`)."""
        with atomic_dir(out, marker="report.json") as tmp:
            self.write_into(tmp, plots=plots)
        return Path(out)

    def files(self, *, plots: bool = False) -> dict[str, bytes]:
        """Return the result set as ``{relative path: bytes}`` (for a fleet worker)."""
        with tempfile.TemporaryDirectory() as d:
            self.write_into(Path(d), plots=plots)
            return {
                str(p.relative_to(d)): p.read_bytes() for p in sorted(Path(d).rglob("*"))
                if p.is_file()
            }  # fmt: skip


def _with_model(manifest: Manifest, model: str | None) -> Manifest:
    if model is None or model == manifest.fit.model:
        return manifest
    return dataclasses.replace(manifest, fit=dataclasses.replace(manifest.fit, model=model))


def _why_not(exc: InputError) -> str:
    """Return the warning of an NLS that the data do not support: why, and the field that would."""
    msg = f"NLS not fitted: {exc.message}"
    if exc.field:
        msg += f" (manifest field {exc.field})"
    if exc.hint:
        msg += f"; to fit it: {exc.hint}"
    return msg + "; the procedure's result is the result"


def run(
    manifest: Manifest,
    method: str = "both",
    model: str | None = None,
    *,
    progress: Callable[[str], None] | None = None,
    strict: bool = False,
    validation_logs: list[Log] | None = None,
) -> IdentifyResult:
    """Identify ``manifest`` (see the module docstring).

    Parameters
    ----------
    manifest
        The loaded manifest.
    method
        ``"procedure"``, ``"nls"`` or ``"both"``.
    model
        The NLS friction model (``"lugre"``, ``"classical"``); default the manifest's.
    progress
        Called with progress lines.
    strict
        Refuse a log the procedure cannot use instead of skipping it.
    validation_logs
        The held-out logs, if already read (default: read from the manifest).

    Raises
    ------
    InputError
        A bad log or manifest; with ``method = "nls"`` also data that cannot support the fit.
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}", field="--method", hint=", ".join(METHODS))
    manifest = _with_model(manifest, model)
    if method != "procedure":
        check_validation_rigs(manifest)
    fit_manifest = dataclasses.replace(
        manifest, logs=tuple(e for e in manifest.logs if e.role == "fit")
    )
    proc = run_procedure(fit_manifest, progress=progress, strict=strict)
    result = IdentifyResult(manifest, method, proc)
    if method == "procedure":
        return result
    try:
        # before any solve: do the logs determine the fit, and is there a start point?
        check_manifest_supports(manifest, proc.logs)
        from .nls.report import nls_start

        # the procedure's estimates, [fit] start, and what is still missing from the logs'
        # inverse model (identify/nls/starts.py): record holds each start value's origin
        record: dict = {}
        start = nls_start(proc, manifest, record)
    except InputError as exc:
        if method == "nls":
            raise
        result.warnings.insert(0, _why_not(exc))
        return result
    if validation_logs is None:
        validation_logs = [read_log(e) for e in manifest.logs if e.role == "validation"]
    result.nls = run_nls(
        manifest, proc, validation_logs, progress=progress, start=start, record=record
    )
    result.rigid_body = rigid_body_rule(result.nls, record.get("idim"))
    result.warnings.extend(
        _inertia_warnings(manifest, result.nls, record.get("idim"), result.rigid_body)
    )
    result.warnings.extend(closed_loop_torque_warnings(result.nls))
    return result


def closed_loop_torque_warnings(nls: NLSRun) -> list[str]:
    """Warn where a LuGre fit regressed closed-loop runs by the torque residual.

    Along the measured motion of a closed loop the torque residual differentiates a position
    the drive reacts to (errors in variables): the inertia and the bristle damping come out
    biased beyond their SEs (a virtual rigid axis under an undeclared P/PI cascade,
    ``tests/test_nls_cascade.py``: sigma_1 +22 % at 48 SE, J_m +0.75 % at 5.8 SE, sigma_2
    -4.5 % at 5.5 SE; the same log through the declared loop: all within 0.34 % and 1.2 SE).
    The classical model has the rigid-body rule (IDIM-IV's values) instead.
    """
    if nls is None or nls.failed or nls.result.model is None:
        return []
    if nls.result.model.name != "lugre":
        return []
    rigs = sorted(
        {
            pb.rig.name
            for pb in nls.result.problems
            if pb.kind == "closed_loop_run" and pb.residual == "torque"
        }
    )
    if not rigs:
        return []
    return [
        f"the LuGre fit's closed_loop_run logs on rig {', '.join(rigs)} are fitted by the "
        "torque residual along the measured motion: under a drive's loop that is errors in "
        "variables, which biases J_m, sigma_1 and sigma_2 beyond their SEs (a virtual P/PI "
        'axis: sigma_1 +22 %, 48 SE); declare the loop ([rig.NAME.loop] type = "pd" or '
        '"p-pi") for a position residual through it'
    ]


#: The NLS names of the rigid-body parameters and their IDIM names ({rig} filled in).
_RIGID_BODY = (
    ("J_m@{rig}", "M[{rig}]"),
    ("sigma2", "Fv"),
    ("Tc", "Fc"),
    ("offset@{rig}", "OF[{rig}]"),
)


def rigid_body_rule(nls: NLSRun, idim: dict | None) -> dict[str, Any] | None:
    """Return the rigid-body values the result takes from IDIM-IV, or None.

    The rule (module docstring) fires where all of these hold:

    - the NLS converged with the classical model (Eq. 4.3: IDIM's regression equation) and
      symmetric friction (no ``*_neg``: IDIM has one viscous and one Coulomb value);
    - every fitted log is a ``closed_loop_run`` whose residual is the torque along the
      measured motion (no declared loop, whose position residual has no errors in variables);
    - IDIM-IV (not IDIM-LS) gave the start values and converged, and found no Stribeck drop
      in the data (so its F_v, F_c are Eq. 4.3's sigma_2, T_C with T_S = T_C);
    - the NLS fits each inertia and offset IDIM fits (``[fit] inertia``, ``[fit] offset``):
      with a held J_m or no offset the NLS's friction belongs to another model, and the
      IDIM's values are not put beside a held inertia (that is warned about instead).

    Parameters
    ----------
    nls
        The NLS run.
    idim
        The inverse model's start-value record (:func:`.idim.start_values`), or None where it
        did not run (every start given).

    Returns
    -------
    dict or None
        ``{"estimator": "IDIM-IV", "why": str, "parameters": {nls name: {"estimate", "se",
        "idim_name", "nls_estimate", "nls_se"}}}`` for each rigid-body parameter the NLS fitted;
        None where the rule does not fire.
    """
    if idim is None or nls.failed:
        return None
    res, r = idim["result"], nls.result
    fit = r.fit
    if res.method != "IDIM-IV" or res.failed or idim["vs_determined"]:
        return None
    if r.model is None or r.model.name != "classical" or any(n.endswith("_neg") for n in fit.names):
        return None
    probs = r.problems
    if not probs or any(
        pb.kind != "closed_loop_run" or pb.residual not in ("static", "torque") or pb.loop
        for pb in probs
    ):
        return None
    rigs = sorted({pb.rig.name for pb in probs})
    for rig in rigs:  # the same model: each inertia and offset IDIM fits, the NLS fits too
        for nname, iname in (_RIGID_BODY[0], _RIGID_BODY[3]):
            if iname.format(rig=rig) in res.names and nname.format(rig=rig) not in fit.names:
                return None
    rows: dict[str, dict[str, Any]] = {}
    for rig in rigs:
        for nname, iname in _RIGID_BODY:
            nname, iname = nname.format(rig=rig), iname.format(rig=rig)
            if nname in rows or nname not in fit.names or iname not in res.names:
                continue
            rows[nname] = {
                "estimate": res.value(iname),
                "se": res.stderr(iname),
                "idim_name": iname,
                "nls_estimate": fit.estimate[nname],
                "nls_se": fit.se.get(nname),
            }
    if not rows:
        return None
    why = (
        "rigid-body parameters (" + ", ".join(rows) + ") from IDIM-IV, not the NLS: every "
        "fitted log is a closed-loop run whose NLS residual is the torque along the measured "
        "motion, which regresses the force on a twice-differentiated noisy position the drive "
        "reacts to (errors in variables); IDIM-IV's instruments from the simulated closed "
        f"loop remove that bias (converged, {res.iterations} iteration(s))"
    )
    return {"estimator": "IDIM-IV", "why": why, "parameters": rows}


def _rigid_body_lines(rb: dict[str, Any] | None) -> list[str]:
    """Return the summary lines of the rigid-body rule (none where it did not fire)."""
    if rb is None:
        return []
    out = [
        f"result: {rb['why']}",
        "  parameter       result (IDIM-IV)        SE         NLS     NLS SE",
    ]
    for n, row in rb["parameters"].items():
        se_n = row["nls_se"]
        out.append(
            f"  {n:<14} {row['estimate']:>17.6g} {row['se']:>9.2g} {row['nls_estimate']:>11.6g} "
            f"{'-' if se_n is None else f'{se_n:.2g}':>10}"
        )
    return out


def _inertia_warnings(
    manifest: Manifest, nls: NLSRun, idim: dict | None, rigid_body: dict | None = None
) -> list[str]:
    """Return where the inverse model ran (the start values' fit).

    Where the inverse model ran (the start values' fit): a held J_m the data contradict,
    and each fitted inertia, viscous, Coulomb and offset that differs from the IDIM's by more
    than 3 combined SE (on closed-loop data the NLS torque residual differentiates the noisy
    position twice, errors in variables, and smooths sgn(v) near rest where the IDIM leaves
    samples out; IDIM-IV has instruments): the two are shown, not silently one. Where the
    rigid-body rule fired those parameters are IDIM-IV's already (shown beside the NLS's in
    the summary), so they are not warned about again.
    """
    if idim is None or nls.failed:
        return []
    res, out = idim["result"], []
    fit = nls.result.fit
    pairs = [(f"M[{r}]", f"J_m@{r}") for r in manifest.rigs]
    pairs += [(f"OF[{r}]", f"offset@{r}") for r in manifest.rigs]
    if not idim["vs_determined"]:  # no Stribeck drop: the IDIM's Fv, Fc are Eq. 4.3's
        pairs += [("Fv", "sigma2"), ("Fc", "Tc")]
    differ = []
    for iname, nname in pairs:
        if iname not in res.names or nname not in fit.names:
            continue
        if rigid_body is not None and nname in rigid_body["parameters"]:
            continue
        m, se = res.value(iname), res.stderr(iname)
        e, se_n = fit.estimate[nname], fit.se.get(nname) or 0.0
        if abs(e - m) > 3 * math.hypot(se, se_n):
            rel = f"{100 * (e - m) / m:+.2f} %" if m else "-"
            differ.append(f"{nname} {e:.5g} +- {se_n:.2g} vs {m:.5g} +- {se:.2g} ({rel})")
    if differ:
        out.append(
            f"the NLS estimates differ from the inverse model's {res.method} ones by more than "
            f"3 SE: {'; '.join(differ)}. On closed-loop data the NLS torque residual's "
            "twice-differentiated position biases the inertia (errors in variables) and, where "
            f"it keeps samples near rest, its smoothed sgn(v) the friction; the {res.method} "
            "values are in report.json nls.inverse_model"
        )
    for rig, cfg in manifest.rigs.items():
        name = f"M[{rig}]"
        if name not in res.names or f"J_m@{rig}" in fit.names or cfg.J_m is None:
            continue
        m, se = res.value(name), res.stderr(name)
        if abs(cfg.J_m - m) > max(3 * se, 0.05 * abs(m)):
            out.append(
                f"rig '{rig}': the manifest's J_m {cfg.J_m:.5g} is held, but the data's inverse "
                f"model ({res.method}) gives {m:.5g} +- {se:.2g}; fit it: [fit] inertia = true "
                "(manifest field fit.inertia)"
            )
    return out


def validate(
    manifest: Manifest, params: ParameterSet, *, inertia: float | None = None
) -> list[LogValidation]:
    """Simulate every log of ``manifest`` with ``params`` and compare.

    Simulate every log of ``manifest`` with ``params`` and compare (``servoforge
    validate``; the simulation is the one the NLS fit uses for its held-out logs).
    """
    return validate_manifest(manifest, params, inertia=inertia)
