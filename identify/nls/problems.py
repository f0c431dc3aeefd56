"""The fit's unit of data: one log prepared as a residual (:class:`LogProblem`).

A friction model (:mod:`.lugre`, :mod:`.classical`) turns logs into problems and gives each
its residual function (``evaluator``); the engine (:mod:`.engine`) only calls
:func:`log_residual`, so it needs to know nothing of the model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...models.errors import InputError
from ..logs import Log
from ..manifest import FitSpec, RigConfig

__all__ = [
    "LogProblem",
    "POSITION_KINDS",
    "TORQUE_KINDS",
    "CLOSED_LOOP_KINDS",
    "SKIPPED_KINDS",
    "central_differences",
    "require_inertia",
    "log_residual",
]

#: Kinds fitted by the position residual on a fixed-load rig.
POSITION_KINDS = ("sine_torque", "step_torque", "position_square_accel", "closed_loop_run")
#: Kinds fitted by the torque residual (always, or on a free rig).
TORQUE_KINDS = ("constant_speed", "closed_loop_run", "position_square_accel")
#: Kinds run under a loop: restarted from the measured position every ``[fit] horizon``.
CLOSED_LOOP_KINDS = ("position_square_accel", "closed_loop_run")
#: Kinds no NLS residual uses (the procedure's own experiments).
SKIPPED_KINDS = ("square_torque_pd", "start_stop")

#: ``evaluator(problem, pv, jac=...) -> (prediction, raw residual, d residual / d pv or None)``
#: with ``pv = [p_rig; p_fric]`` (:data:`servoforge.models.rig.RIG_P`,
#: :data:`servoforge.models.friction.FRICTION_P`).
Evaluator = Callable[..., tuple[np.ndarray, np.ndarray, Any]]


@dataclass
class LogProblem:
    """One log prepared for the fit: its residual type, data and residual function."""

    log: Log
    rig: RigConfig
    residual: str  # "position", "torque" (LuGre) or "static" (classical)
    t: np.ndarray  # times of the residual samples [s]
    data: dict[str, np.ndarray]
    substeps: int
    hold: str
    unit: str  # unit of the residual
    floor: float  # quantum / sqrt(12) of the residual's signal
    loop: tuple[float, float] | None = None  # (K_P, K_D) of a declared PD loop
    evaluator: Evaluator | None = None  # set by the model that prepared the problem

    @property
    def name(self) -> str:
        """Log file name relative to the manifest folder, or its name."""
        return self.log.name

    @property
    def kind(self) -> str:
        """Experiment kind."""
        return self.log.entry.kind

    @property
    def signal(self) -> np.ndarray:
        """The measured signal the residual compares with, at ``t``."""
        d = self.data
        if self.residual == "position":
            return d["y"]
        return d["T"][d["keep"]]


def log_residual(pb: LogProblem, pv: np.ndarray, *, jac: bool = True):
    """Evaluate a log's prediction, raw residual and (with ``jac``) its derivative.

    The prediction is the simulated position (position residual) or the model torque at the
    residual's samples ``pb.t``; which one is the preparing model's business.

    Parameters
    ----------
    pb
        The prepared problem (its ``evaluator`` set by the model that prepared it).
    pv
        The parameter vector [p_rig; p_fric] of the log's rig and the friction.
    jac
        Also return the derivative of the residual in ``pv``.

    Returns
    -------
    tuple
        (prediction, raw residual, d residual / d pv or None).
    """
    return pb.evaluator(pb, pv, jac=jac)


def central_differences(theta: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference velocity and acceleration at the interior samples (non-uniform t)."""
    h1 = t[1:-1] - t[:-2]
    h2 = t[2:] - t[1:-1]
    d1 = (theta[1:-1] - theta[:-2]) / h1
    d2 = (theta[2:] - theta[1:-1]) / h2
    v = (d1 * h2 + d2 * h1) / (h1 + h2)
    a = 2 * (d2 - d1) / (h1 + h2)
    return v, a


def require_inertia(lg: Log, spec: FitSpec, what: str) -> None:
    """Refuse a log whose rig has no inertia when ``[fit]`` does not fit it either.

    Parameters
    ----------
    lg
        The log whose rig is checked.
    spec
        The manifest's ``[fit]`` (its ``inertia`` rigs).
    what
        What needs the inertia, for the message (``"classical NLS fit"``).

    Raises
    ------
    InputError
        The rig has no J_m and ``[fit] inertia`` does not fit it (field ``rig.NAME.J_m``).
    """
    rig = lg.entry.rig
    if rig.J_m is None and rig.name not in spec.inertia:
        hint = "give J_m in the manifest, or fit it: [fit] inertia = true"
        if lg.entry.kind == "constant_speed":  # a = 0: these runs cannot determine J_m
            hint = (
                f"give [rig.{rig.name}] J_m in the manifest (constant-speed runs hold the "
                "acceleration at zero and cannot determine it), or add an accelerated log on "
                "that rig and fit it: [fit] inertia = true"
            )
        raise InputError(
            f"the {what} of a {lg.entry.kind} log needs the rig's inertia",
            path=lg.path,
            field=f"rig.{rig.name}.J_m",
            hint=hint,
        )
