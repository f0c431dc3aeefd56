"""A virtual rigid axis in closed loop under a digital P position / PI velocity cascade.

The test bench of the inverse-model identification (:mod:`servoforge.identify.idim`): what a
real drive gives, a log of force (or torque), encoder position and position reference at the
servo rate, with loop gains the identification is not told.

Plant (linear or rotary, SI): ``m x'' = F - F_v x' - F_c sgn(x') - offset`` (Coulomb, viscous
and a constant such as gravity; by default no Stribeck drop, like many screw and belt axes;
``static`` adds one, (T_S - F_c) exp(-(v/v_s)^2)), sgn
smoothed as tanh(v / v_eps) with v_eps far below every speed the identification uses, so
that CVODES (rtol 1e-10) integrates it. The force command is held over each sample
(zero-order hold) and the current loop follows it with a first-order lag (``tau_current``,
0.2 ms); the drive logs the actual force at the sample instants ("force actual value"), the
force acting on the axis there.

Drive, every sample period ``dt`` (1 kHz by default), from the quantized position x_m:

- velocity estimate v_m = (x_m[k] - x_m[k-1]) / dt, optionally low-passed (first order, time
  constant ``tf``);
- velocity command w = kp (r - x_m) + kff dr/dt (P position loop, optional feedforward);
- force F = kv (w - v_m) + (kv / ti) I, I += (w - v_m) dt (PI velocity loop); the integrator
  starts holding the offset, so the axis starts at rest on its reference.

Logged: time, x_m, F plus Gaussian measurement noise (``force_noise`` x the RMS force, seeded),
and r. The position reference is a multisine through both directions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = [
    "AxisTruth",
    "CascadeLoop",
    "AxisSettings",
    "LINEAR_AXIS",
    "ROTARY_AXIS",
    "simulate_axis",
    "write_axis_log",
]


@dataclass(frozen=True)
class AxisTruth:
    """The axis: mass [kg] (rotary: inertia [kg m^2]), viscous [N s/m], Coulomb [N], offset [N]."""

    mass: float
    viscous: float
    coulomb: float
    offset: float
    units: str = "linear"
    static: float | None = None  # T_S [N]: a Stribeck drop to coulomb over stribeck_v
    stribeck_v: float = 0.01  # v_s [m/s]


@dataclass(frozen=True)
class CascadeLoop:
    """P position / PI velocity cascade: kp [1/s], kv [N s/m or N m s/rad], ti [s]."""

    kp: float
    kv: float
    ti: float
    kff: float = 0.0  # velocity feedforward of dr/dt (0..1)
    tf: float = 0.0  # [s] first-order filter of the velocity estimate (0: none)


@dataclass(frozen=True)
class AxisSettings:
    """Sampling, sensors, reference and the simulator's sgn smoothing."""

    dt: float = 1e-3
    duration: float = 8.0
    resolution: float = 5e-8  # encoder quantum [m or rad]
    force_noise: float = 0.01  # std of the logged force's noise / RMS force
    tones: tuple[tuple[float, float], ...] = ((0.5, 0.05), (2.3, 0.006), (6.1, 0.0015))
    v_eps: float = 1e-6  # [m/s or rad/s] tanh smoothing of sgn(v) in the simulated plant
    tau_current: float = 2e-4  # [s] current (force) loop lag
    seed: int = 16


#: The issue's rigid linear axis: 2 kg, Coulomb 10 N, viscous 50 N s/m, offset 3 N (gravity).
LINEAR_AXIS = (
    AxisTruth(mass=2.0, viscous=50.0, coulomb=10.0, offset=3.0, units="linear"),
    CascadeLoop(kp=60.0, kv=600.0, ti=0.02),
    AxisSettings(),
)
#: A rigid rotary axis: 2e-3 kg m^2, Coulomb 0.2 N m, viscous 5e-3 N m s/rad, offset 0.05 N m,
#: a 2^22-count encoder; reference amplitudes in rad.
ROTARY_AXIS = (
    AxisTruth(mass=2e-3, viscous=5e-3, coulomb=0.2, offset=0.05, units="rotary"),
    CascadeLoop(kp=50.0, kv=0.6, ti=0.02, kff=0.5),
    AxisSettings(resolution=2 * math.pi / 2**22, tones=((0.5, 3.0), (2.3, 0.4), (6.1, 0.1))),
)


def _plant_step(truth: AxisTruth, settings: AxisSettings) -> ca.Function:
    """One sample period under a held force command: (x, v, F_actual), F_cmd -> next."""
    s = ca.SX.sym("s", 3)
    f = ca.SX.sym("F")
    v, fa = s[1], s[2]
    level = truth.coulomb
    if truth.static is not None:
        level = level + (truth.static - truth.coulomb) * ca.exp(-((v / truth.stribeck_v) ** 2))
    fr = truth.viscous * v + level * ca.tanh(v / settings.v_eps) + truth.offset
    ode = ca.vertcat(v, (fa - fr) / truth.mass, (f - fa) / settings.tau_current)
    dae = {"x": s, "p": f, "ode": ode}
    opts = {"abstol": 1e-14, "reltol": 1e-10, "max_num_steps": 100000}
    return ca.integrator("plant", "cvodes", dae, 0.0, settings.dt, opts)


def reference(settings: AxisSettings, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the multisine position reference and its derivative, each tone faded in over 1 s."""
    r = np.zeros_like(t)
    dr = np.zeros_like(t)
    ramp = np.clip(t, 0.0, 1.0) ** 2 * (3 - 2 * np.clip(t, 0.0, 1.0))  # smoothstep, 0 -> 1
    dramp = np.where(t < 1.0, 6 * t * (1 - t), 0.0)
    for hz, a in settings.tones:
        w = 2 * math.pi * hz
        r += a * ramp * np.sin(w * t)
        dr += a * (dramp * np.sin(w * t) + ramp * w * np.cos(w * t))
    return r, dr


def simulate_axis(
    truth: AxisTruth, loop: CascadeLoop, settings: AxisSettings = AxisSettings()
) -> dict[str, np.ndarray]:
    """Simulate the axis under the drive; return true and logged signals.

    Returns
    -------
    dict
        ``t``, ``x``, ``v`` (true), ``force`` (actual, at the sample instants), ``command``,
        ``x_m`` (quantized), ``force_m`` (logged, noisy), ``ref``.
    """
    n = int(round(settings.duration / settings.dt))
    t = settings.dt * np.arange(n)
    r, dr = reference(settings, t)
    step = _plant_step(truth, settings)
    q = settings.resolution
    x = np.zeros(n)
    v = np.zeros(n)
    force = np.zeros(n)
    cmd = np.zeros(n)
    state = np.array([0.0, 0.0, truth.offset])  # at rest, the drive holding the offset
    integ = truth.offset * loop.ti / loop.kv  # integrator holding the offset at rest
    xm_prev = 0.0
    vf = 0.0
    a_f = 0.0 if loop.tf <= 0 else math.exp(-settings.dt / loop.tf)
    for k in range(n):
        x[k], v[k], force[k] = state
        xm = round(state[0] / q) * q
        vm = (xm - xm_prev) / settings.dt if k else 0.0
        vf = a_f * vf + (1 - a_f) * vm
        xm_prev = xm
        w = loop.kp * (r[k] - xm) + loop.kff * dr[k]
        e = w - vf
        cmd[k] = loop.kv * e + loop.kv / loop.ti * integ
        integ += e * settings.dt
        state = np.array(step(x0=state, p=cmd[k])["xf"]).ravel()
    rng = np.random.default_rng(settings.seed)
    noise = settings.force_noise * math.sqrt(np.mean(force**2)) * rng.standard_normal(n)
    return {
        "t": t,
        "x": x,
        "v": v,
        "force": force,
        "command": cmd,
        "x_m": np.round(x / q) * q,
        "force_m": force + noise,
        "ref": r,
    }


def write_axis_log(
    folder: str | Path,
    truth: AxisTruth,
    loop: CascadeLoop,
    settings: AxisSettings = AxisSettings(),
    *,
    name: str = "axis",
    declare_loop: bool = False,
) -> Path:
    """Write ``run.csv`` and ``manifest.toml`` of a simulated run.

    Write ``run.csv`` (time, position, torque, position_ref in SI) and ``manifest.toml``:
    one ``closed_loop_run`` on a rigid rig, no ``[fit] start``, and no ``[rig.NAME.loop]``
    unless ``declare_loop`` (then the true cascade as ``type = "p-pi"``).

    The manifest's ``J_m`` is a placeholder the identification must not need (10x the truth:
    a start value nobody would guess right); the truth goes into the manifest's notes.
    """
    from ..models.paramset import atomic_write_text

    sim = simulate_axis(truth, loop, settings)
    d = Path(folder)
    rows = "\n".join(
        f"{a:.6f},{b:.12g},{c:.9g},{e:.12g}"
        for a, b, c, e in zip(sim["t"], sim["x_m"], sim["force_m"], sim["ref"], strict=True)
    )
    atomic_write_text(d / "run.csv", "time,position,torque,position_ref\n" + rows + "\n")
    units = f'units = "{truth.units}"\n' if truth.units == "linear" else ""
    declared = "declared" if declare_loop else "not declared"
    head = (
        f'[meta]\nname = "{name}"\nnotes = ["virtual axis (servoforge.identify.closed_loop_axis):'
        f" mass {truth.mass:g}, viscous {truth.viscous:g}, Coulomb {truth.coulomb:g}, offset "
        f"{truth.offset:g} (SI); P/PI cascade kp {loop.kp:g}, kv {loop.kv:g}, ti {loop.ti:g}, "
        f'kff {loop.kff:g}, {declared}"]\n\n'
        f"[rig.{name}]\n{units}J_m = {10 * truth.mass:g}\nK_C = 0.0\n\n"
    )
    if declare_loop:
        head += (
            f'[rig.{name}.loop]\ntype = "p-pi"\nkp = {loop.kp!r}\nkv = {loop.kv!r}\n'
            f"ti = {loop.ti!r}\nkff = {loop.kff!r}\ntf = {loop.tf!r}\n\n"
        )
    log = f'[[log]]\nfiles = ["run.csv"]\nkind = "closed_loop_run"\nrig = "{name}"\n'
    atomic_write_text(d / "manifest.toml", head + log)
    return d / "manifest.toml"
