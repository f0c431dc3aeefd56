"""A virtual friction rig: the thesis's experiments simulated, written as drive-export logs.

The plant is Eq. 4.13, J_m theta'' = T - K_C theta - T_fr, with LuGre friction (Eqs. 4.4-4.6,
constant or deflection-dependent sigma_0, Eq. 4.33) from :mod:`servoforge.models.rig`. The
free link of the constant-speed runs is the same ODE with K_C = 0 (Sec. 4.3.4 (2): the
Stribeck curve measured on the link without its load). Each experiment is integrated with
CVODES (BDF) at tight tolerances (rtol 1e-9, atol 1e-12 rad), independently of any
discretization an identifier uses, then sampled, quantized and written.

Per-direction friction and an offset (issue 16): a parameter set with ``Tc_neg``, ``Ts_neg``,
``sigma2_neg``, ``vs_neg`` (v < 0) and ``offset`` is simulated as given (the torque balance
T_ref = J_m theta'' + K_C theta + T_fr(z, v) + offset, on both rigs, like gravity on the axis);
``examples/virtual-sets/`` holds such sets. Every experiment starts at rest in equilibrium:
the bristle deflection at t = 0 carries T_ref(0) - K_C theta(0) - offset
(:func:`servoforge.models.friction.rest_deflection`; 0 for a set without an offset, so the
symmetric data are unchanged).

What the thesis does not state, and what is chosen here (also written into the manifest):

- Logging: time in ms, position in encoder counts (rounded to the nearest count of the
  rig's encoder), torque in % of rated torque with one decimal (0.1 % quantum), like a
  drive's trace export. Torque noise: Gaussian, 0.2 % of rated torque (seeded). The torque
  applied to the plant is the noiseless command; the noise is measurement noise.
- Constant-speed runs (free link): a PI velocity loop in the ODE,
  T = K_v (w_ref - w) + K_i int(w_ref - w), K_v = 0.03 N m s/rad, K_i = 100 K_v, with the
  reference ramped to the speed over 50 ms; 0.5 s settling, then 1 s logged at 2 ms.
  Speeds 5 ... 300 rpm motor side, both directions. K_v must be large: with a constant
  sigma_1 = 0.06 the LuGre friction is not passive near v_s. Linearized about a sliding speed
  v, its damping at frequencies above the bristle relaxation rate v sigma_0 / S(v) is
  sigma_1 v S'(v)/S(v) + sigma_2, which is -6e-3 N m s/rad at v = v_s for axis B; a softer
  loop (K_v = J_m / 1 ms = 1.7e-3) limit-cycles there.
- Position control with square-wave acceleration (load fixed): a continuous PD law on the
  reference, T = K_P (theta_ref - theta) + K_D (w_ref - w), K_P = 1 N m/rad,
  K_D = 0.02 N m s/rad (poles near -50 and -12000 1/s; K_D above the -6e-3 N m s/rad
  of LuGre near v_s, see below); acceleration +a for 0.3 s then -a
  for 0.3 s after 0.1 s at rest, goal displacement 4 rad motor side (50 mrad at the link
  through the 1:80 gear; K_C theta stays below the rated torque); logged 1 s at 1 ms, both
  directions.
- Sine torque (load fixed): T = T0 sin(2 pi 2 Hz t) at the 12 amplitudes of Table 4.5
  (2-32 % of rated), from rest with z = 0, 1.5 s (3 periods) at 1 ms.
- Step torque (load fixed): 5 % and 10 % of rated (and -10 %) applied at 5 ms, 0.1 s logged at
  the thesis's servo period 125 us (the stiction response's time constant is ~10 ms).
- Realizations (off by default; the coverage study of ``benchmarks/coverage_nls.py`` turns
  them on): ``random_offset`` gives each log its own encoder reading offset, drawn from the
  seeded generator: a sub-count phase uniform in [0, 1) count on every log (where the plant's
  start position lies on the encoder grid, which changes every rounding pattern), plus a
  random integer offset up to half a revolution on the free link's logs (whose absolute
  position nothing uses; on the fixed rig the drive zeroes the position at the spring's rest,
  which K_C theta needs). ``process_noise`` (fraction of rated torque, RMS) adds a
  disturbance to the torque the plant receives, not to the logged one: a sum of 24 sinusoids
  with random frequencies uniform in 0.5-100 Hz and random phases (smooth, so CVODES needs no
  restarts), scaled to that RMS; the loops react to it, the log does not show it.
- Square-wave torque under the PD law of Eq. 4.37 with Table 4.7's gains is not simulated
  here; the kind is accepted by the manifest for the verification of a later issue.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import tomli_w

from ..models.friction import friction_vector, rest_deflection
from ..models.integrate import integrate_ode
from ..models.params import LuGreParams, RigParams
from ..models.paramset import ParameterSet, atomic_write_text
from ..models.rig import rig_lugre_function, rig_vector
from .atomic import atomic_dir

__all__ = [
    "RigSettings",
    "Experiment",
    "experiments",
    "simulate_experiment",
    "write_rig_dataset",
    "SINE_AMPLITUDES",
    "STRIBECK_SPEEDS_RPM",
]

#: Table 4.5: sine amplitudes in % of rated torque.
SINE_AMPLITUDES = (2, 5, 8, 10, 15, 20, 25, 26, 27, 29, 31, 32)
#: Motor-side speeds of the constant-speed runs [rpm] (the thesis prints none).
STRIBECK_SPEEDS_RPM = (5, 10, 15, 20, 25, 30, 35, 40, 50, 60, 80, 100, 150, 200, 300)

_RTOL, _ATOL = 1e-9, 1e-12


@dataclass(frozen=True)
class RigSettings:
    """Choices of the virtual experiments (see the module docstring)."""

    torque_noise: float = 0.002  # fraction of rated torque (std)
    torque_quantum: float = 0.001  # fraction of rated torque
    #: Ideal sensors: no torque noise, no rounding of counts or torque (written to
    #: significant digits: 12 for counts, 15 for torque), for testing an identifier's own accuracy.
    ideal_sensor: bool = False
    seed: int = 20210405
    kv: float = 0.03  # PI velocity loop [N m s/rad] (see the module docstring)
    kp: float = 1.0  # PD position loop [N m/rad]
    kd: float = 0.02  # [N m s/rad]
    goal: float = 4.0  # [rad] motor side
    t_move: float = 0.6  # [s] duration of the square-wave acceleration
    sine_hz: float = 2.0
    sine_periods: float = 3.0
    step_pct: tuple[float, ...] = (5.0, 10.0, -10.0)
    step_dt: float = 125e-6  # [s] sample period of the step logs
    speeds_rpm: tuple[float, ...] = STRIBECK_SPEEDS_RPM
    amplitudes_pct: tuple[float, ...] = SINE_AMPLITUDES
    #: Random encoder offset per log (see the module docstring); off for the bundled data.
    random_offset: bool = False
    #: Disturbance on the applied torque, RMS as a fraction of rated torque (0: none).
    process_noise: float = 0.0


@dataclass(frozen=True)
class Experiment:
    """One simulated experiment: its kind, file name, sampling and input."""

    kind: str
    name: str
    rig: str  # "free" or "fixed"
    dt: float
    t_end: float
    t_log: float  # logging starts here
    detail: dict


def experiments(settings: RigSettings = RigSettings()) -> list[Experiment]:
    """Return the experiment list of the example data set."""
    out = []
    for rpm in settings.speeds_rpm:
        for sgn, tag in ((1, ""), (-1, "n")):
            out.append(
                Experiment(
                    "constant_speed",
                    f"stribeck/{tag}{rpm:g}rpm.csv",
                    "free",
                    2e-3,
                    1.5,
                    0.5,
                    {"speed": sgn * rpm * math.pi / 30},
                )
            )
    for sgn, tag in ((1, "pos"), (-1, "neg")):
        out.append(
            Experiment(
                "position_square_accel",
                f"position/square_accel_{tag}.csv",
                "fixed",
                1e-3,
                1.0,
                0.0,
                {"goal": sgn * settings.goal, "t0": 0.1, "t_move": settings.t_move},
            )
        )
    for pct in settings.amplitudes_pct:
        out.append(
            Experiment(
                "sine_torque",
                f"sine/sine_{pct:g}pct.csv",
                "fixed",
                1e-3,
                settings.sine_periods / settings.sine_hz,
                0.0,
                {"pct": pct, "hz": settings.sine_hz},
            )
        )
    for pct in settings.step_pct:
        tag = f"{'n' if pct < 0 else ''}{abs(pct):g}"
        out.append(
            Experiment(
                "step_torque",
                f"step/step_{tag}pct.csv",
                "fixed",
                settings.step_dt,
                0.1,
                0.0,
                {"pct": pct, "t_step": 5e-3},
            )
        )
    return out


def _closed_loop(kind: str, settings: RigSettings, rig: RigParams) -> ca.Function:
    """RHS ``(x, r, p_rig, p_fric) -> xdot`` with the experiment's controller inside."""
    f = rig_lugre_function()
    pr = ca.SX.sym("p_rig", 2)
    pf = ca.SX.sym("p_fric", f.size1_in(3))
    # the last input is the disturbance on the applied torque: the plant gets torque + d, the
    # controller and the log see the torque
    if kind == "constant_speed":
        x = ca.SX.sym("x", 4)  # theta, omega, z, integral of the velocity error
        r = ca.SX.sym("r", 2)  # omega_ref, d
        kv, ki = settings.kv, settings.kv * 100.0
        e = r[0] - x[1]
        torque = kv * e + ki * x[3]
        xd = f(x[:3], torque + r[1], pr, pf)[0]
        return ca.Function("cl", [x, r, pr, pf], [ca.vertcat(xd, e), torque])
    if kind == "position_square_accel":
        x = ca.SX.sym("x", 3)
        r = ca.SX.sym("r", 3)  # theta_ref, omega_ref, d
        torque = settings.kp * (r[0] - x[0]) + settings.kd * (r[1] - x[1])
        return ca.Function("cl", [x, r, pr, pf], [f(x, torque + r[2], pr, pf)[0], torque])
    x = ca.SX.sym("x", 3)
    r = ca.SX.sym("r", 2)  # open-loop torque, d
    return ca.Function("cl", [x, r, pr, pf], [f(x, r[0] + r[1], pr, pf)[0], r[0]])


def _disturbance(settings: RigSettings, rated: float, rng: np.random.Generator) -> Callable:
    """Process noise on the applied torque: 24 random sinusoids of total RMS process_noise."""
    if settings.process_noise <= 0:
        return lambda t: 0.0
    n = 24
    freq = rng.uniform(0.5, 100.0, n)
    phase = rng.uniform(0.0, 2 * math.pi, n)
    amp = settings.process_noise * rated * math.sqrt(2.0 / n)  # RMS of the sum = target

    def dist(t):
        terms = zip(freq, phase, strict=True)
        return amp * sum(ca.sin(2 * math.pi * fk * t + pk) for fk, pk in terms)

    return dist


def _reference(exp: Experiment, rated: float) -> tuple[Callable, list[float]]:
    d = exp.detail
    if exp.kind == "constant_speed":
        v, tr = d["speed"], 0.05
        return (lambda t: v * ca.fmin(t / tr, 1.0)), [tr]
    if exp.kind == "position_square_accel":
        t0, tm, goal = d["t0"], d["t_move"], d["goal"]
        h = tm / 2
        a = goal / h**2  # +a for h, -a for h: displacement a h^2 = goal

        def ref(t):
            s1 = ca.fmin(ca.fmax(t - t0, 0), h)
            s2 = ca.fmin(ca.fmax(t - t0 - h, 0), h)
            th = 0.5 * a * s1**2 + a * h * s2 - 0.5 * a * s2**2
            w = a * s1 - a * s2
            return ca.vertcat(th, w)

        return ref, [t0, t0 + h, t0 + tm]
    if exp.kind == "sine_torque":
        t0, w = d["pct"] / 100 * rated, 2 * math.pi * d["hz"]
        return (lambda t: t0 * ca.sin(w * t)), []
    if exp.kind == "step_torque":
        ts, amp = d["t_step"], d["pct"] / 100 * rated
        return (lambda t: ca.if_else(t >= ts, amp, 0.0)), [ts]
    raise ValueError(exp.kind)


def simulate_experiment(
    exp: Experiment,
    fric: LuGreParams,
    rig: RigParams,
    settings: RigSettings = RigSettings(),
    rng: np.random.Generator | None = None,
) -> dict[str, np.ndarray]:
    """Simulate one experiment; return the true and the logged signals.

    Returns
    -------
    dict
        ``t`` (log times from 0 [s]), ``theta``, ``omega``, ``z``, ``torque`` (true, SI) and
        ``counts`` (int), ``torque_pct`` (logged, noisy and quantized).
    """
    rng = rng or np.random.default_rng(settings.seed)
    the_rig = RigParams(
        J_m=rig.J_m,
        K_C=0.0 if exp.rig == "free" else rig.K_C,
        rated_torque=rig.rated_torque,
        counts_per_rev=rig.counts_per_rev,
    )
    cl = _closed_loop(exp.kind, settings, the_rig)
    ref0, breaks = _reference(exp, rig.rated_torque)
    dist = _disturbance(settings, rig.rated_torque, rng)

    def ref(t):
        return ca.vertcat(ref0(t), dist(t))

    n = int(round((exp.t_end - exp.t_log) / exp.dt))
    t_log = exp.t_log + exp.dt * np.arange(n)
    t_grid = t_log if exp.t_log == 0 else np.concatenate([[0.0], t_log])
    pr, pf = rig_vector(the_rig), friction_vector(fric)
    nx = cl.size1_in(0)
    x0 = np.zeros(nx)
    # at rest in equilibrium: the bristles carry T_ref(0) - K_C theta(0) - offset (0 without
    # an offset, so the symmetric sets are unchanged bit for bit); z = 0 would set the body
    # moving at t = 0. The process noise d(t) is a disturbance the log does not show, left
    # out as before.
    t_ref0 = float(cl(x0, ref(0.0), pr, pf)[1])
    x0[2] = rest_deflection(fric, t_ref0 - the_rig.K_C * x0[0] - fric.offset)
    xs = integrate_ode(
        cl,
        x0,
        t_grid,
        u=ref,
        params=[pr, pf],
        breaks=breaks,
        rtol=_RTOL,
        atol=_ATOL,
    )
    if exp.t_log != 0:
        xs = xs[1:]
    ts = ca.SX.sym("t")
    xsym = ca.SX.sym("x", nx)
    tq_fun = ca.Function("tq", [xsym, ts], [cl(xsym, ref(ts), pr, pf)[1]])
    torque = np.array(tq_fun.map(n)(xs.T, t_log)).ravel()
    rated = rig.rated_torque
    q = 2 * math.pi / rig.counts_per_rev
    offset = 0.0  # encoder reading offset [counts]
    if settings.random_offset:
        offset = float(rng.uniform(0.0, 1.0))
        if exp.rig == "free":
            half = int(rig.counts_per_rev) // 2
            offset += float(rng.integers(-half, half))
    if settings.ideal_sensor:
        counts = xs[:, 0] / q + offset
        pct = torque / rated * 100
    else:
        counts = np.round(xs[:, 0] / q + offset).astype(np.int64)
        meas = torque + settings.torque_noise * rated * rng.standard_normal(n)
        pct = np.round(meas / rated * 100 / (settings.torque_quantum * 100)) * (
            settings.torque_quantum * 100
        )
    return {
        "t": t_log - exp.t_log,
        "theta": xs[:, 0],
        "omega": xs[:, 1],
        "z": xs[:, 2],
        "torque": torque,
        "counts": counts,
        "torque_pct": pct,
    }


def _export_text(exp: Experiment, sim: dict, preset: str, settings: RigSettings) -> str:
    lines = [
        "Recorder export;servoforge virtual rig",
        f"Preset;{preset}",
        f"Experiment;{exp.kind}",
        f"Sampling period [ms];{exp.dt * 1e3:.3f}",
        f"Samples;{len(sim['t'])}",
        f"Seed;{settings.seed}",
        "Time;Position actual value;Torque actual value",
        "ms;counts;%",
    ]
    ideal = settings.ideal_sensor
    for t, c, p in zip(sim["t"], sim["counts"], sim["torque_pct"], strict=True):
        if ideal:
            lines.append(f"{t * 1e3:.3f};{c:.12g};{p:.15g}")
        else:
            lines.append(f"{t * 1e3:.3f};{int(c)};{p:.1f}")
    return "\n".join(lines) + "\n"


def _manifest(params: ParameterSet, settings: RigSettings, exps: list[Experiment]) -> dict:
    rig = params.rig
    common = {
        "rated_torque": rig.rated_torque,
        "counts_per_rev": rig.counts_per_rev,
        "J_m": rig.J_m,
    }
    logs = []
    for kind in ("constant_speed", "position_square_accel", "sine_torque", "step_torque"):
        files = [e.name for e in exps if e.kind == kind]
        if not files:
            continue
        tab = {
            "files": files,
            "kind": kind,
            "rig": "free" if kind == "constant_speed" else "fixed",
            "format": "trace",
        }
        if kind == "sine_torque":
            tab["frequency"] = settings.sine_hz
        logs.append(tab)
    return {
        "meta": {
            "name": f"{params.name}-virtual",
            "title": f"Virtual rig of preset '{params.name}': the Sec. 4.3.4 experiments, "
            "simulated (CVODES) and logged like a drive trace",
            "truth": "truth.toml",
            "notes": [
                "Simulated with servoforge simulate rig; the true parameters are in truth.toml.",
                "Logs: time ms, position in encoder counts (rounded), torque in % of rated "
                f"(0.1 % quantum, Gaussian noise {settings.torque_noise * 100:g} % of rated, "
                f"seed {settings.seed}).",
                "constant_speed: free link (K_C = 0), PI velocity loop "
                f"K_v = {settings.kv} N m s/rad, "
                "1 s at 2 ms after 0.5 s.",
                f"position_square_accel: PD K_P = {settings.kp} N m/rad, K_D = {settings.kd} "
                f"N m s/rad, goal {settings.goal} rad, acceleration square wave over "
                f"{settings.t_move} s after 0.1 s at rest; 1 s at 1 ms.",
                f"sine_torque: {settings.sine_hz} Hz, Table 4.5 amplitudes, from rest, "
                f"{settings.sine_periods:g} periods at 1 ms.",
                "step_torque: step at 5 ms, 0.1 s at 125 us.",
                *_direction_notes(params.friction),
            ],
        },
        "rig": {
            "free": {**common, "K_C": 0.0, "note": "link without its load (Sec. 4.3.4 (2))"},
            "fixed": {**common, "K_C": rig.K_C, "note": "load fixed (Eq. 4.13)"},
        },
        "format": {
            "trace": {
                "delimiter": ";",
                "units_row": True,
                "sampling_tolerance": 1e-3,
                "columns": {
                    "time": {"name": "Time", "unit": "ms"},
                    "position": {"name": "Position actual value", "unit": "counts"},
                    "torque": {"name": "Torque actual value", "unit": "%", "limit": 300.0},
                },
            }
        },
        "log": logs,
    }


def _direction_notes(fric: LuGreParams) -> list[str]:
    """Manifest notes on per-direction friction and the offset (none for a symmetric set)."""
    notes = []
    if fric.directional:
        notes.append(
            "per-direction friction: T_C, T_S, sigma_2, v_s for v > 0 and Tc_neg, Ts_neg, "
            "sigma2_neg, vs_neg for v < 0 (truth.toml)."
        )
    if fric.offset:
        notes.append(
            f"constant offset {fric.offset:g} N m on both rigs (T_ref = J_m theta'' + K_C theta "
            "+ T_fr + offset); every run starts at rest with the bristles carrying "
            "T_ref(0) - K_C theta(0) - offset."
        )
    return notes


def _readme(params: ParameterSet, man: dict, exps: list[Experiment]) -> str:
    rows = []
    for kind in ("constant_speed", "position_square_accel", "sine_torque", "step_torque"):
        ex = [e for e in exps if e.kind == kind]
        if ex:
            e = ex[0]
            rows.append(
                f"| {kind} | {len(ex)} | {e.rig} | {e.dt * 1e3:g} ms | {e.t_end - e.t_log:g} s |"
            )
    notes = "\n".join(f"- {n}" for n in man["meta"]["notes"])
    return f"""# {man["meta"]["name"]}: simulated friction experiments

{man["meta"]["title"]}.

Made by `servoforge simulate rig --preset {params.name} --out DIR` (module
`servoforge.identify.virtual_rig`, whose docstring gives every choice and why). Identify with
`servoforge identify manifest.toml --method procedure --out DIR`; `truth.toml` holds the
parameters the logs were simulated with, and the report compares each estimate with them.

| kind | files | rig | sample period | logged |
|---|---|---|---|---|
{chr(10).join(rows)}

{notes}

Plant: Eq. 4.13 (load fixed, K_C = {params.rig.K_C:g} N m/rad) or Eq. 4.11 (free link, K_C = 0),
J_m = {params.rig.J_m:g} kg m^2, LuGre friction of the preset (Eqs. 4.4-4.6 with T_S - T_C,
sigma_0(z) of Eq. 4.33), integrated by CVODES (BDF, rtol 1e-9, atol 1e-12).
"""


def write_rig_dataset(
    params: ParameterSet,
    out: str | Path,
    settings: RigSettings = RigSettings(),
    *,
    progress: Callable[[str], None] | None = None,
    only: tuple[str, ...] | None = None,
) -> Path:
    """Simulate every experiment and write logs, ``manifest.toml`` and ``truth.toml``.

    The directory appears complete or not at all (written in a temporary directory, then
    renamed). ``only`` restricts the experiment kinds (for quick tests).

    Parameters
    ----------
    params
        The truth simulated.
    out
        The directory written.
    settings
        Noise, excitation and controller of the virtual rig.
    progress
        Called with a line per experiment.
    only
        Experiment kinds to write, or None for all.

    Returns
    -------
    Path
        The directory written.
    """
    fric, rig = params.friction, params.rig
    if rig.rated_torque is None or rig.counts_per_rev is None:
        from ..models.errors import ParameterError

        raise ParameterError(
            "the virtual rig needs rig.rated_torque and rig.counts_per_rev",
            field="rig",
            path=params.path or params.name,
        )
    exps = [e for e in experiments(settings) if only is None or e.kind in only]
    rng = np.random.default_rng(settings.seed)
    with atomic_dir(out, marker="truth.toml") as tmp:
        for k, exp in enumerate(exps, start=1):
            if progress:
                progress(f"[{k}/{len(exps)}] {exp.kind}: {exp.name}")
            sim = simulate_experiment(exp, fric, rig, settings, rng)
            atomic_write_text(tmp / exp.name, _export_text(exp, sim, params.name, settings))
        man = _manifest(params, settings, exps)
        atomic_write_text(tmp / "manifest.toml", tomli_w.dumps(man))
        atomic_write_text(tmp / "README.md", _readme(params, man, exps))
        ParameterSet(
            {"friction": fric, "rig": rig},
            {
                "name": f"{params.name}-truth",
                "title": f"True parameters of the virtual rig (preset {params.name})",
                "sources": [f"preset {params.name}"],
            },
        ).write(tmp / "truth.toml")
    return Path(out)
