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
    "smoothed_velocity",
    "torque_log_motion",
    "require_inertia",
    "log_residual",
    "basis_input_shift",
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
#: ``input_shift(problem, k, delta) -> data``: the problem's data with the k-th coordinate of
#: its input's error (``data["input_cov"]``) moved by ``delta``: how an estimated input enters
#: the simulation is the preparing model's business, like its residual.
InputShift = Callable[["LogProblem", int, float], dict]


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
    loop: Any = None  # (K_P, K_D) of a declared PD loop, or its CascadeSpec (p-pi)
    evaluator: Evaluator | None = None  # set by the model that prepared the problem
    input_shift: InputShift | None = None  # where data["input_cov"] is set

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


def basis_input_shift(pb: LogProblem, k: int, delta: float) -> dict:
    """Return the data of a log driven by ``u = sum_k c_k basis_k`` with c_k moved by ``delta``.

    ``data["u"]`` holds the input at both ends of each sample (2 x n) and
    ``data["input_basis"]`` the basis over the log's samples; the rest start's torque ``T0``
    (the input at t = 0) moves with it.
    """
    du = delta * pb.data["input_basis"][k]
    d = dict(pb.data)
    d["u"] = pb.data["u"] + np.vstack([du[:-1], du[1:]])
    if "T0" in d:
        d["T0"] = float(pb.data["T0"]) + float(du[0])
    return d


def central_differences(theta: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference velocity and acceleration at the interior samples (non-uniform t)."""
    h1 = t[1:-1] - t[:-2]
    h2 = t[2:] - t[1:-1]
    d1 = (theta[1:-1] - theta[:-2]) / h1
    d2 = (theta[2:] - theta[1:-1]) / h2
    v = (d1 * h2 + d2 * h1) / (h1 + h2)
    a = 2 * (d2 - d1) / (h1 + h2)
    return v, a


def smoothed_velocity(theta: np.ndarray, t: np.ndarray, span: float) -> np.ndarray:
    """Velocity at the interior samples: the slope of a local least-squares line.

    At sample i the line is fitted through the samples within ``span / 2`` of ``t[i]`` in
    sample count (``h = round(span / (2 median dt))``, at least 1; the window is cut at the
    log's ends, which keeps the slope of a linear motion exact). A motion linear in time
    within the window is reproduced exactly, and so is a quadratic one at a symmetric window
    (uniform sampling). Independent errors of variance s^2 on ``theta`` give the slope the
    variance 12 s^2 / (dt^2 W (W^2 - 1)), W = 2 h + 1, against s^2 / (2 dt^2) for the
    central difference (the encoder quantum's rounding: s^2 = q^2 / 12).

    Parameters
    ----------
    theta
        Positions [rad or m].
    t
        Their times [s], increasing.
    span
        Window length [s]; 0 (or below two sample periods) gives the 3-point slope.

    Returns
    -------
    np.ndarray
        Velocities at ``t[1:-1]``.
    """
    theta = np.asarray(theta, dtype=float)
    t = np.asarray(t, dtype=float)
    n = theta.size
    dt = float(np.median(np.diff(t)))
    h = max(1, int(round(span / (2.0 * dt)))) if span > 0 else 1
    idx = np.arange(1, n - 1)
    cnt = np.zeros(idx.size)
    sx = np.zeros(idx.size)
    sy = np.zeros(idx.size)
    sxx = np.zeros(idx.size)
    sxy = np.zeros(idx.size)
    for k in range(-h, h + 1):
        j = idx + k
        ok = (j >= 0) & (j < n)
        jj = np.clip(j, 0, n - 1)
        # offsets from the centre sample: exact differences, no cancellation of large angles
        x = np.where(ok, t[jj] - t[idx], 0.0)
        y = np.where(ok, theta[jj] - theta[idx], 0.0)
        cnt += ok
        sx += x
        sy += y
        sxx += x * x
        sxy += x * y
    return (cnt * sxy - sx * sy) / (cnt * sxx - sx * sx)


def torque_log_motion(
    kind: str, theta: np.ndarray, t: np.ndarray, spec: FitSpec
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration at the interior samples of a torque-residual log.

    Central differences (:func:`central_differences`), except the velocity of a
    ``constant_speed`` log, which is :func:`smoothed_velocity` over ``[fit]
    velocity_window`` (0.02 s; 0: central differences). Why: the torque residual evaluates
    the friction model along this velocity, and the encoder's rounding makes the central
    difference an input with errors (errors in variables) that the nonlinear bristle model
    turns into a bias. On the virtual set stiff-6x-light (K_C 6x, J_m 1.5x axis B's,
    T_S = 2.5 T_C, sigma_2 0.1x; 16-bit encoder, 2 ms logs) the fits of 20 realizations had
    T_C +1.05, sigma_2 -0.87 and sigma_1 -1.38 SE on average (without process noise T_C
    +1.19, sigma_2 -1.15; a 16x finer encoder: within 0.5 SE); with this 20 ms window T_C
    +0.00, sigma_2 +0.10, sigma_1 +0.52 (``benchmarks/coverage_asym.txt``, fifth study). A
    constant-speed run holds
    its speed (that is what it is for), so the window loses no information the residual
    needs; the acceleration (the J theta'' term, linear in the data) keeps the central
    difference.
    """
    v, a = central_differences(theta, t)
    if kind == "constant_speed" and spec.velocity_window > 0 and theta.size >= 3:
        v = smoothed_velocity(theta, t, spec.velocity_window)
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
