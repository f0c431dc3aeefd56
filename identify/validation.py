"""Held-out validation: simulate a log with a given parameter set and compare.

:func:`simulate_log` is the one simulation used for ``role = "validation"`` logs by
``servoforge identify`` and for the Sec. 4.4 ``validate`` command. It uses the NLS fit's own
model and discretization (:mod:`servoforge.identify.nls_steps`, Eq. 4.13 with LuGre friction),
so a validation residual and a fit residual mean the same thing:

- a log on a rig with a fixed load (K_C > 0) is simulated from its first sample at rest with
  the logged torque as input; closed-loop kinds (position_square_accel, closed_loop_run) are
  restarted from the measured position every ``horizon`` seconds (see
  :mod:`servoforge.identify.nls`); the signal compared is the position [rad];
- a log on a free rig gives the model torque J_m a + T_fr(z, v) along the measured motion,
  compared with the logged torque [N m].

A classical set (Eq. 4.3, :class:`~servoforge.models.params.StribeckParams`, what
``identify --model classical`` identifies) is evaluated the way the classical fit is
(:mod:`servoforge.identify.nls_classical`): on every rig, the model torque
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
from dataclasses import dataclass

import numpy as np

from ..models.errors import InputError
from ..models.friction import friction_vector
from ..models.params import LuGreParams, RigParams, StribeckParams
from .logs import Log
from .manifest import FitSpec
from .nls import log_residual, prepare_logs
from .nls_classical import prepare_classical
from .nls_units import apply_unit_labels

__all__ = ["SimulatedLog", "simulate_log"]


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
    classical = not isinstance(friction, LuGreParams)
    if classical:
        probs = prepare_classical([log], spec, v_eps=v_eps)
    else:
        probs = prepare_logs([log], spec)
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
    pred, _, _ = log_residual(pb, pv, jac=False)  # dispatches the classical ("static") one
    if pb.residual == "static":  # classical: model torque along the measured motion
        measured = pb.data["T"]
        simulated = pred
        signal = "torque"
    elif pb.residual == "position":
        measured = pb.data["y"] + pb.data["theta_ref"]
        simulated = pred + pb.data["theta_ref"]
        signal = "position"
    else:
        measured = pb.data["T"][pb.data["keep"]]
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
