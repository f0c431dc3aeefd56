"""Held-out validation: simulate a log with a given parameter set and compare.

:func:`simulate_log` is the one simulation used for ``role = "validation"`` logs by
``servoforge identify`` and for the Sec. 4.4 ``validate`` command. It uses the NLS fit's own
model and discretization (:mod:`servoforge.identify.nls.steps`, Eq. 4.13 with LuGre friction),
so a validation residual and a fit residual mean the same thing:

- a log on a rig with a fixed load (K_C > 0) is simulated from its first sample at rest with
  the logged torque as input; closed-loop kinds (position_square_accel, closed_loop_run) are
  restarted from the measured position every ``horizon`` seconds (see
  :mod:`servoforge.identify.nls`); the signal compared is the position [rad];
- a log on a free rig gives the model torque J_m a + T_fr(z, v) along the measured motion,
  compared with the logged torque [N m].

A classical set (Eq. 4.3, :class:`~servoforge.models.params.StribeckParams`, what
``identify --model classical`` identifies) is evaluated the way the classical fit is
(:mod:`servoforge.identify.nls.classical`): on every rig, the model torque
J_m a + K_C theta + T_fr(v) along the measured motion, T_fr with sgn(v) smoothed as
tanh(v / v_eps), compared with the logged torque [N m]. ``v_eps`` is the fit's (given by the
caller; default the log's own velocity resolution, the classical fit's rule). The classical
model has no state, so nothing is integrated; an output-error simulation would cross its
stiction switch with the smoothing's slope 1/v_eps and compare it in position, a residual
the classical fit never minimized.

Interface (stable): ``simulate_log(log, friction, rig=None, *, spec=None, v_eps=None) ->
SimulatedLog``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..models.errors import InputError
from ..models.friction import friction_vector
from ..models.params import LuGreParams, RigParams, StribeckParams
from ..models.paramset import ParameterSet
from .logs import Log, read_log
from .manifest import FitSpec, Manifest
from .nls.models import model_for_section
from .nls.problems import log_residual
from .nls.units import apply_unit_labels

__all__ = [
    "SimulatedLog",
    "simulate_log",
    "LogValidation",
    "friction_for",
    "validate_manifest",
    "STIFF_DEFLECTION",
]


@dataclass
class SimulatedLog:
    """A log simulated with a parameter set.

    Attributes
    ----------
    name, kind
        Log file name and experiment kind.
    signal
        ``"position"`` or ``"torque"``: which logged signal is compared.
    unit
        Its SI unit (rad or N m).
    t
        Sample times [s] of the comparison.
    measured, simulated
        The logged and the simulated signal at ``t``.
    residual
        ``simulated - measured``.
    rms
        RMS of the residual, in ``unit``.
    """

    name: str
    kind: str
    signal: str
    unit: str
    t: np.ndarray
    measured: np.ndarray
    simulated: np.ndarray
    residual: np.ndarray
    rms: float

    def to_json(self) -> dict:
        """Summary without the arrays."""
        return {
            "log": self.name,
            "kind": self.kind,
            "signal": self.signal,
            "rms": self.rms,
            "unit": self.unit,
            "samples": int(self.t.size),
        }


def simulate_log(
    log: Log,
    friction: StribeckParams,
    rig: RigParams | None = None,
    *,
    spec: FitSpec | None = None,
    v_eps: float | None = None,
) -> SimulatedLog:
    """Simulate ``log`` with ``friction`` on ``rig`` (default: the log's rig from its manifest).

    Parameters
    ----------
    log
        A log read by :func:`servoforge.identify.logs.read_log`.
    friction
        LuGre parameters (:class:`~servoforge.models.params.LuGreParams`), or classical Eq.
        4.3 parameters (:class:`~servoforge.models.params.StribeckParams`: the torque along
        the measured motion, see the module docstring).
    rig
        Rig parameters (J_m and K_C are used); default: the manifest's rig of the log.
    spec
        The manifest's ``[fit]`` settings (sub-step, horizon, burn-in); default settings if None.
    v_eps
        Classical model only: the sgn(v) smoothing velocity of the fit [rad/s or m/s];
        default the log's own velocity resolution. Ignored for LuGre parameters.

    Returns
    -------
    SimulatedLog
        Measured and simulated signal, residual and its RMS.

    Raises
    ------
    InputError
        A log kind that is not simulated (square_torque_pd, start_stop), or a rig without J_m.
    """
    if not isinstance(friction, StribeckParams):
        raise InputError(
            f"simulate_log needs LuGre or classical friction parameters, not "
            f"{type(friction).__name__}",
            path=log.path,
            field="friction",
            hint="give a [friction] (LuGre) or [classical] (Eq. 4.3) section",
        )
    spec = spec or FitSpec()
    # the model whose section this is prepares the log the way its fit did
    probs = model_for_section(friction).prepare([log], spec, v_eps=v_eps)
    apply_unit_labels(probs)  # a linear rig's log: N and m
    if not probs:
        raise InputError(
            f"a {log.entry.kind} log is not simulated",
            path=log.path,
            field="kind",
            hint="simulated kinds: constant_speed, position_square_accel, sine_torque, "
            "step_torque, closed_loop_run",
        )
    pb = probs[0]
    J = rig.J_m if rig is not None else pb.rig.J_m
    K = rig.K_C if rig is not None else pb.rig.K_C
    if J is None:
        raise InputError("the rig has no J_m", path=log.path, field=f"rig.{pb.rig.name}.J_m")
    pv = np.concatenate([[J, K], friction_vector(friction)])
    pred, _, _ = log_residual(pb, pv, jac=False)
    if pb.residual == "position":  # positions are relative to the first sample in the fit
        measured = pb.data["y"] + pb.data["theta_ref"]
        simulated = pred + pb.data["theta_ref"]
        signal = "position"
    else:  # the model torque along the measured motion
        measured = pb.signal
        simulated = pred
        signal = "torque"
    residual = simulated - measured
    return SimulatedLog(
        name=log.name,
        kind=log.entry.kind,
        signal=signal,
        unit=pb.unit,
        t=pb.t,
        measured=measured,
        simulated=simulated,
        residual=residual,
        rms=float(math.sqrt(np.mean(residual**2))),
    )


# -- a manifest against a parameter set (servoforge validate) ---------------------------------
#: Presliding deflection [rad] of the stiff-bristle LuGre embedding of a classical set.
STIFF_DEFLECTION = 1e-5


@dataclass
class LogValidation:
    """One log's comparison (or the reason it was not simulated)."""

    file: str
    kind: str
    section: str
    sim: SimulatedLog | None
    error: str = ""
    J_m: float | None = None  # the inertia simulated with [kg m^2 or kg]
    inertia_source: str = ""  # where J_m came from (:func:`inertia_for`)

    @property
    def peak(self) -> float:
        """Largest |simulated - measured|."""
        return float(np.max(np.abs(self.sim.residual))) if self.sim else math.nan

    @property
    def mean(self) -> float:
        """Mean of simulated - measured (the static-map error for constant-speed logs)."""
        return float(np.mean(self.sim.residual)) if self.sim else math.nan

    @property
    def measured_span(self) -> float:
        """Peak-to-peak of the measured signal (scale for the errors)."""
        return float(np.ptp(self.sim.measured)) if self.sim else math.nan

    def to_json(self) -> dict:
        """JSON-safe summary."""
        if self.sim is None:
            return {
                "log": self.file,
                "kind": self.kind,
                "section": self.section,
                "error": self.error,
            }
        return {
            "log": self.file,
            "kind": self.kind,
            "section": self.section,
            "signal": self.sim.signal,
            "unit": self.sim.unit,
            "rms": self.sim.rms,
            "peak_error": self.peak,
            "mean_error": self.mean,
            "measured_mean": float(np.mean(self.sim.measured)),
            "measured_span": self.measured_span,
            "samples": int(self.sim.t.size),
            "static_map_only": self.kind == "constant_speed",
            "J_m": self.J_m,
            "inertia_source": self.inertia_source,
        }


def _q(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "", label) or "map"


def friction_for(params: ParameterSet, label: str) -> tuple[str, LuGreParams]:
    """Return the section used for logs labelled ``label``, as LuGre parameters (see module doc)."""
    for name in (f"friction_{_q(label)}", f"classical_{_q(label)}", "friction", "classical"):
        sec = params.get(name)
        if sec is None:
            continue
        if isinstance(sec, LuGreParams):
            return name, sec
        if isinstance(sec, StribeckParams):
            kw = {k: v for k, v in sec.to_mapping().items() if v is not None}
            ts = max(sec.Ts, sec.negative("Ts"))
            return name, LuGreParams(**kw, sigma0=ts / STIFF_DEFLECTION, sigma1=0.0)
    raise InputError(
        f"the parameter set has no friction section for logs labelled '{label}'",
        path=params.path or params.name,
        field=f"friction_{_q(label)}",
        hint=f"give [friction_{_q(label)}], [classical_{_q(label)}], [friction] or [classical]; "
        f"it has: {', '.join(params.sections) or 'nothing'}",
    )


def validate_manifest(
    manifest: Manifest, params: ParameterSet, *, inertia: float | None = None
) -> list[LogValidation]:
    """Simulate every log of ``manifest`` with ``params`` and compare.

    Each rig's J_m is :func:`inertia_for`'s: ``inertia`` [kg m^2] if given, else the
    parameter file's fitted one, else the manifest's (no J_m anywhere: refused with a hint);
    each result says which. A log whose kind is not simulated is listed with the reason.

    Parameters
    ----------
    manifest
        The logs.
    params
        The parameter set simulated.
    inertia
        J_m [kg m^2] to use for every rig, or None.

    Returns
    -------
    list of LogValidation
        One per log.
    """
    out: list[LogValidation] = []
    for entry in manifest.logs:
        label = entry.label or entry.rig.name
        section, fric = friction_for(params, label)
        try:
            rel = str(entry.path.relative_to(manifest.path.parent))
        except ValueError:  # a log outside the manifest's folder (an absolute path)
            rel = str(entry.path)
        if entry.kind in ("square_torque_pd", "start_stop"):
            out.append(
                LogValidation(
                    rel, entry.kind, section, None, f"{entry.kind} logs are not simulated"
                )
            )
            continue
        j, source = inertia_for(params, entry.rig, len(manifest.rigs), inertia)
        if j is None:
            raise InputError(
                f"rig '{entry.rig.name}' has no J_m, which the simulation needs",
                path=manifest.path,
                field=f"rig.{entry.rig.name}.J_m",
                hint="give --inertia J_M (kg m^2), a [rig] section in the parameter file, "
                "or J_m in the manifest",
            )
        entry = replace(entry, rig=replace(entry.rig, J_m=j))
        log: Log = read_log(entry)
        sim = simulate_log(log, fric, spec=manifest.fit)
        out.append(LogValidation(rel, entry.kind, section, sim, J_m=j, inertia_source=source))
    return out


def inertia_for(
    params: ParameterSet, rig: Any, n_rigs: int, inertia: float | None = None
) -> tuple[float | None, str]:
    """Return the J_m a log on ``rig`` is simulated with, and where it came from.

    In this order: ``--inertia`` (``inertia``, the user's explicit value); the parameter
    file's ``[rig_NAME]`` J_m, or its ``[rig]`` J_m where that section describes this rig (the
    manifest has one rig, or the section's K_C is the rig's): the inertia ``identify``
    fitted and wrote beside the friction it belongs with; the manifest's J_m only if the file
    has none (a manifest's J_m may be a placeholder the fit corrected).
    """
    if inertia is not None:
        return float(inertia), "--inertia"
    for key in (f"rig_{rig.name}", "rig"):
        p = params.get(key)
        j = getattr(p, "J_m", None)
        if j is None:
            continue
        if key == "rig" and n_rigs > 1 and float(getattr(p, "K_C", math.nan)) != rig.K_C:
            continue  # a [rig] section of another rig of this manifest
        return float(j), f"the parameter file's [{key}] J_m"
    if rig.J_m is not None:
        return float(rig.J_m), f"the manifest's [rig.{rig.name}] J_m (the parameter file has none)"
    return None, ""
