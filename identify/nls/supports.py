"""Before anything is solved, check that every free parameter has a fitted log that moves it.

:func:`check_supports` refuses a manifest whose logs cannot determine a free parameter (the
rule per parameter: :data:`SUPPORT_KINDS`), naming the field that makes it free and what would
determine it. :func:`check_validation_rigs` refuses a held-out log on a rig no fitted log
calibrates.
"""

from __future__ import annotations

import numpy as np

from ...models.errors import InputError
from ..logs import Log
from ..manifest import FitSpec, Manifest
from .models import get_model
from .problems import LogProblem
from .variables import free_list

__all__ = [
    "check_supports",
    "check_validation_rigs",
    "check_manifest_supports",
    "SUPPORT_KINDS",
]


def check_supports(manifest: Manifest, probs: list[LogProblem]) -> None:
    """Refuse, before solving, a manifest whose logs cannot determine a free parameter.

    The rule is per parameter actually fitted: the free set of each law that will be solved
    (``[fit] sigma0 = "select"``: both; the classical model: Eq. 4.3's) after ``[fit] free``
    and ``[fit] fixed``, plus the offsets and inertias ``[fit]`` asks for. Each needs a fitted
    log of a kind that moves it (:data:`SUPPORT_KINDS`): the Stribeck parameters a sliding
    motion (constant_speed, position_square_accel, closed_loop_run), the bristle parameters
    (sigma0 or k1, k2, k3, and sigma1) presliding dynamics (sine_torque, step_torque,
    position_square_accel, closed_loop_run), a fitted J_m an accelerated log on its own rig
    (any kind but constant_speed), the ``*_neg`` values of ``[fit] per_direction`` a sliding
    log moving in v < 0 (in at least 5 % of its samples). A parameter held in ``[fit] fixed``
    (or left out of ``[fit] free``) needs nothing: constant-speed runs alone fit the Stribeck
    curve with the bristle parameters fixed.

    Parameters
    ----------
    manifest
        The identification manifest (``[fit]``: model, free, fixed, inertia, offset).
    probs
        The prepared residual problems of the fitted logs.

    Raises
    ------
    InputError
        No fitted log; every parameter held (``fit.fixed``); or a free parameter without a log
        of a kind it needs, naming the field that makes it free: ``fit.free`` when listed
        there, ``fit.inertia`` for J_m, ``fit.per_direction`` for the ``*_neg`` values,
        ``fit.sigma0`` for a bristle parameter of a selection whose other law is supported
        (fitting that law alone would do), ``fit.model`` for the other bristle parameters
        (the LuGre model needs them), ``log`` for the Stribeck parameters (add the logs).
    """
    spec = manifest.fit
    if not probs:
        raise InputError(
            "the NLS fit has no log to fit",
            path=manifest.path,
            field="log",
            hint='add [[log]] tables with role = "fit" (the default)',
        )
    rigs = sorted({pb.rig.name for pb in probs})
    kinds_on = {r: {pb.kind for pb in probs if pb.rig.name == r} for r in rigs}
    kinds = set().union(*kinds_on.values())
    kinds_on["v<0"] = {pb.kind for pb in probs if _moves_negative(pb)}  # for the *_neg values
    model = get_model(spec.model)
    laws = model.laws(spec)
    free_by_law = {law: free_list(model, spec, law, rigs) for law in laws}
    for law, names in free_by_law.items():
        if not names:
            raise InputError(
                f"every parameter is held ({model.law_label(law)}): nothing to fit",
                path=manifest.path,
                field="fit.free" if spec.free is not None else "fit.fixed",
                hint="free at least one parameter (remove it from [fit] fixed), or fit an "
                "offset or the inertia ([fit] offset / inertia = true)",
            )
    unsupported = {
        law: [n for n in names if not _supported(n, kinds, kinds_on)]
        for law, names in free_by_law.items()
    }
    for law in laws:
        if not unsupported[law]:
            continue
        # a selection whose other law is supported: fitting that law alone would do
        alone = len(laws) == 2 and not unsupported[next(x for x in laws if x != law)]
        groups: dict[tuple[str, tuple[str, ...]], list[str]] = {}
        for n in unsupported[law]:
            base = n.partition("@")[0]
            fld = _support_field(model, spec, base, law, alone)
            groups.setdefault((fld, SUPPORT_KINDS[base]), []).append(n)
        (fld, alts), missing = next(iter(groups.items()))
        on = f" on rig '{missing[0].partition('@')[2]}'" if fld == "fit.inertia" else ""
        if fld == "fit.per_direction" or missing[0].endswith("_neg"):
            on = " moving in v < 0"
        # what to hold so that every law of the fit is supported, not only this one
        held = list(dict.fromkeys(m for ms in unsupported.values() for m in ms))
        held = [m for m in held if "@" not in m and SUPPORT_KINDS[m] is alts]
        hint = f"add a {' or '.join(alts)} log{on}"
        if held and fld != "fit.inertia":
            hint += f", or hold {', '.join(held)} in [fit] fixed"
        if alone:
            other = next(x for x in laws if x != law)
            hint += f', or fit one law: [fit] sigma0 = "{other}"'
        if fld == "fit.inertia":
            hint += ", or give the rig's J_m and drop it from [fit] inertia"
        if fld == "fit.per_direction":
            hint += ", or fit one set for both directions: [fit] per_direction = false"
        raise InputError(
            f"{', '.join(missing)} ({model.law_label(law)}) "
            f"{'needs' if len(missing) == 1 else 'need'} a fitted log of kind "
            f"{' or '.join(alts)}{on}; the fitted logs are {', '.join(sorted(kinds))}",
            path=manifest.path,
            field=fld,
            hint=hint,
        )
    check_validation_rigs(manifest, set(rigs))


def check_validation_rigs(manifest: Manifest, fitted_rigs: set[str] | None = None) -> None:
    """Refuse a validation log on a rig that no fitted log calibrates (names the field).

    Parameters
    ----------
    manifest
        The identification manifest; its ``role = "validation"`` logs are checked.
    fitted_rigs
        Names of the rigs the fit calibrates; default the rigs of the ``role = "fit"`` logs.

    Raises
    ------
    InputError
        A validation log on a rig outside ``fitted_rigs`` (field ``log[...].rig``).
    """
    if fitted_rigs is None:
        fitted_rigs = {e.rig.name for e in manifest.logs if e.role == "fit"}
    for e in manifest.logs:
        if e.role == "validation" and e.rig.name not in fitted_rigs:
            raise InputError(
                f"validation log {e.path.name} is on rig '{e.rig.name}', which no fitted log "
                "calibrates",
                path=manifest.path,
                field=f"log[{e.table}].rig",
                hint="fit at least one log on that rig, or move the log to a fitted rig",
            )


_SLIDING = ("constant_speed", "position_square_accel", "closed_loop_run")
_PRESLIDING = ("sine_torque", "step_torque", "position_square_accel", "closed_loop_run")
_ACCELERATED = _PRESLIDING  # a constant-speed run holds a = 0: J_m a says nothing there
#: The experiment kinds of which a fitted log must exist for each free parameter to be
#: determined (:func:`check_supports`; an offset needs only a log on its rig).
SUPPORT_KINDS: dict[str, tuple[str, ...]] = {
    **{n: _SLIDING for n in ("Tc", "Ts", "sigma2", "vs")},
    **{f"{n}_neg": _SLIDING for n in ("Tc", "Ts", "sigma2", "vs")},
    **{n: _PRESLIDING for n in ("sigma0", "k1", "k2", "k3", "sigma1")},
    "J_m": _ACCELERATED,
}


def _moves_negative(pb: LogProblem) -> bool:
    """Tell whether the log moves in v < 0 for at least 5 % of its samples."""
    d = pb.data
    v = np.diff(d["y"]) if pb.residual == "position" else np.asarray(d["v"])
    return bool(v.size and np.mean(v < 0) >= 0.05)


def _supported(name: str, kinds: set[str], kinds_on: dict[str, set[str]]) -> bool:
    """Tell whether a free parameter has a fitted log of a kind that determines it.

    The kinds: an offset, any log; a J_m, one on its rig; a ``*_neg`` value, one moving in
    v < 0.
    """
    base, _, rig = name.partition("@")
    alts = SUPPORT_KINDS.get(base)
    if alts is None:
        return True
    have = kinds_on[rig] if base == "J_m" else kinds_on["v<0"] if base.endswith("_neg") else kinds
    return bool(have & set(alts))


def _support_field(model, spec: FitSpec, base: str, law: str, alone: bool) -> str:
    """Return the manifest field that makes ``base`` free (see :func:`check_supports`)."""
    declared = model.declared(spec, law)
    if base == "J_m":
        return "fit.inertia"
    if base in declared:
        return "fit.free"
    if base.endswith("_neg"):
        return "fit.per_direction"
    if SUPPORT_KINDS[base] is _SLIDING:
        return "log"
    return "fit.sigma0" if alone else "fit.model"


def check_manifest_supports(manifest: Manifest, logs: list[Log]) -> None:
    """Run :func:`check_supports` on the problems the manifest's model would fit.

    For callers that need a start point first (:func:`servoforge.identify.nls.report.run_nls`):
    a manifest whose logs cannot determine a free parameter is refused for that, not for the
    start value the missing logs would have given.

    Parameters
    ----------
    manifest
        The identification manifest (its ``[fit]`` and model).
    logs
        The manifest's loaded logs; those with ``role = "fit"`` are checked.

    Raises
    ------
    InputError
        As :func:`check_supports`.
    """
    fit_logs = [lg for lg in logs if lg.entry.role == "fit"]
    probs = get_model(manifest.fit.model).prepare(fit_logs, manifest.fit)
    check_supports(manifest, probs)
