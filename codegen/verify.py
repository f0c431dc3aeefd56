"""Build and verify the controller library: MFC design -> C -> SIL against Python and the plant.

:func:`library_for` turns a parameter set into a :class:`~.library.GeneratedLibrary` (MFC
design, its discrete controller, the drive sections' torque limits and encoders).
:func:`sil_case` runs one Section 3.5 case in closed loop with the nonlinear plant:

1. the double C build in the loop;
2. the Python twin (:class:`~.sil.ReferenceController`, Python kernel Functions) replayed on
   exactly the encoder counts the C build saw: the torques must agree tick by tick;
3. the single C build in its own closed loop: its torques and load angles against the double
   loop's (a double twin replayed on the single loop's measurements would run open loop, its
   observers' integrators drifting, so that is not a measure of the single arithmetic).

The cases (:data:`SEC35_CASES`) are those of :mod:`servoforge.design.mfc.simulation` (same names,
same plant errors, same command): nominal, without the decoupling compensation, a step load
disturbance, the plant's spring constants +20 %, the masses +5 % with Table 3.5's gains. The
command is mfc_sim's spot-welding line (40 mm of the tip in 0.4 s), given to the library as
its 2 ms joint points (which the interpolator passes exactly), started from the controller's
own estimate of the load angles, with the one-tick computation delay of the controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..design.interp import InterpConfig
from ..models.jsonio import dumps
from ..models.params import VerifyParams
from ..models.paramset import ParameterSet, load_preset
from .library import (
    DEFAULT_MAX_SPEED,
    ControllerFunctions,
    GeneratedLibrary,
    LibraryConfig,
    compile_library,
    generate_library,
)
from .sil import (
    ST_SAT_L,
    ST_SAT_U,
    CLibrary,
    ReferenceController,
    closed_loop,
    plant_tick_function,
)

__all__ = [
    "SEC35_CASES",
    "SilCase",
    "SilResult",
    "drive_config",
    "library_for",
    "weld_points",
    "sil_friction",
    "FrictionSilResult",
    "TABLE_HEADER",
    "sil_case",
    "Criterion",
    "Gate",
    "verify_params",
    "robustness",
    "evaluate_gate",
    "robustness_criteria",
    "skipped_gate",
    "mark_package",
    "NOISE_WINDOW",
]

#: The window at the end of the nominal move over which the torque noise at rest is measured
#: (the std of T_ref; the move ends at 0.4 s, the run at 0.6 s) [s].
NOISE_WINDOW = 0.2

TS = 125e-6


@dataclass(frozen=True)
class SilCase:
    """One closed-loop verification case (as in :data:`servoforge.design.mfc.simulation.CASES`).

    ``preset``: the design's parameters; ``compensation``/``disturbance_comp``: the MFC's
    switches; ``plant_Kc_factor``/``plant_mass_factor``: how the simulated plant differs from
    the design; ``dist_fraction``: step load torque from ``t_dist`` (fraction of each link's
    gravity torque at the end pose, against its sign).
    """

    name: str
    preset: str = "thesis-2link"
    compensation: bool = True
    disturbance_comp: bool = True
    plant_Kc_factor: float = 1.0
    plant_mass_factor: float = 1.0
    dist_fraction: float = 0.0
    t_dist: float = 0.5
    title: str = ""


SEC35_CASES: tuple[SilCase, ...] = (
    SilCase("nominal", title="no parameter error (Figs. 3.8-3.9)"),
    SilCase("uncompensated", compensation=False, title="without T_refCFF"),
    SilCase("disturbance", dist_fraction=0.10, title="step load torque (Figs. 3.10-3.11)"),
    SilCase("spring-error", plant_Kc_factor=1.2, title="K_c of the plant +20 % (Figs. 3.12-3.13)"),
    SilCase(
        "inertia-error",
        preset="thesis-2link-inertia",
        plant_mass_factor=1.05,
        title="masses of the plant +5 %, Table 3.5 gains (Figs. 3.14-3.15)",
    ),
)


def drive_config(ps: ParameterSet) -> dict:
    """Return the drive configuration of a parameter set.

    Torque limits, encoder resolutions, gears and top speeds of a parameter set
    (``[drive_*]``; a missing ``max_speed`` is :data:`~.library.DEFAULT_MAX_SPEED`).
    """
    out = {"torque_limit": [], "rad_per_count_motor": [], "gear": [], "max_speed": []}
    for link in ("L", "U"):
        drv = ps.get(f"drive_{link}")
        if drv is None or drv.counts_per_rev is None:
            raise ValueError(
                f"{ps.name}: [drive_{link}] with T_max and counts_per_rev is needed to generate "
                "the controller library (torque limit, encoder)"
            )
        out["torque_limit"].append(drv.T_max)
        out["rad_per_count_motor"].append(2 * math.pi / drv.counts_per_rev)
        out["gear"].append(ps.joint(link).N)
        out["max_speed"].append(drv.max_speed)
    if all(v is None for v in out["max_speed"]):
        out["max_speed"] = None  # the library's default, and its note says so
    else:
        out["max_speed"] = [DEFAULT_MAX_SPEED if v is None else v for v in out["max_speed"]]
    return {k: (None if v is None else tuple(v)) for k, v in out.items()}


def library_for(
    ps: ParameterSet,
    directory: str | Path,
    *,
    precision: str = "double",
    compensation: bool = True,
    disturbance_comp: bool = True,
    safe_action: str = "zero",
    provenance: tuple[str, ...] = (),
    friction: tuple | None = None,
    delay: int = 1,
) -> GeneratedLibrary:
    """Design the MFC for ``ps`` and generate its library in ``directory``.

    ``friction``: optional ``(LuGreParams | None, LuGreParams | None)`` for the L/U motors'
    model-based friction compensation (:mod:`servoforge.design.friction_comp`).
    """
    from ..design.mfc import design_mfc, discrete_controller

    d = design_mfc(ps, compensation=compensation, disturbance_comp=disturbance_comp)
    dc = discrete_controller(d, TS, delay=delay)
    desc = (
        f"MFC of {ps.name} (inertia={d.inertia}, compensation={compensation}, "
        f"disturbance_comp={disturbance_comp}, computation delay {delay} tick)"
    )
    ctrl = ControllerFunctions.from_discrete(dc, desc)
    fc = None
    if friction is not None and any(f is not None for f in friction):
        from ..design.friction_comp import FrictionCompensation

        fc = FrictionCompensation(tuple(friction), TS)
    cfg = LibraryConfig(
        interp=InterpConfig(Ts=TS),
        precision=precision,
        safe_action=safe_action,
        provenance=(f"parameters: {ps.name}", *provenance),
        **drive_config(ps),
    )
    return generate_library(ctrl, cfg, directory, friction=fc)


def weld_points(ps: ParameterSet, duration: float = 0.6) -> np.ndarray:
    """Return the 2 ms joint points of mfc_sim's spot-welding line (held to ``duration``).

    Taken from :func:`servoforge.design.mfc.simulation.spot_weld_command`'s interpolated output at
    the samples where it passes its points (``(j + 2) n``, exact by construction).
    """
    from ..design.mfc.simulation import spot_weld_command

    cmd = spot_weld_command(ps, duration=duration + 0.02)
    n = InterpConfig().n
    K = int(round(duration / 2e-3)) + 1
    idx = [0] + [(j + 2) * n for j in range(1, K)]
    return cmd.theta[idx]


def _plant_params(ps: ParameterSet, case: SilCase) -> ParameterSet:
    new = {}
    if case.plant_Kc_factor != 1.0:
        for link in ("L", "U"):
            j = ps.joint(link)
            new[f"joint_{link}"] = replace(j, K_c=j.K_c * case.plant_Kc_factor)
    if case.plant_mass_factor != 1.0:
        a, f = ps.arm, case.plant_mass_factor
        new["arm"] = replace(a, m_L=f * a.m_L, m_U=f * a.m_U, I_L=f * a.I_L, I_U=f * a.I_U)
    return ps.replace(**new) if new else ps


def _loop_setup(lib: GeneratedLibrary, plant_ps: ParameterSet, pts: np.ndarray, case=None):
    """Plant start, planned points (from the controller's estimate) and the loop options."""
    from ..models.arm import arm_functions, arm_vector
    from ..models.plant import equilibrium

    fric = "lugre" if "friction_L" in plant_ps else None
    x0, u0 = equilibrium(plant_ps, tuple(pts[0]), friction=fric)
    rpc = np.array(lib.config.rad_per_count_motor)
    th0 = np.round(np.array([x0[0], x0[4]]) / rpc) * rpc
    s0 = np.array(lib.controller.init(th0)).ravel()
    # the robot plans from where its model says the load is (as mfc_sim does)
    pts = pts + (s0[[2, 6]] - pts[0])[None, :]
    T_ext = None
    if case is not None and case.dist_fraction:
        G = np.array(arm_functions()["G"](list(pts[-1]), arm_vector(plant_ps.arm))).ravel()
        step = -case.dist_fraction * np.abs(G)
        t_dist = case.t_dist
        T_ext = lambda t: step if t >= t_dist else np.zeros(2)  # noqa: E731
    kw = dict(
        rad_per_count_motor=lib.config.rad_per_count_motor,
        rad_per_count_cmd=lib.config.cmd_resolution,
        n_sub=lib.config.interp.n,
        Ts=TS,
        delay=1,
        u0=u0,
        T_ext=T_ext,
    )
    return x0, pts, kw


@dataclass(frozen=True)
class SilResult:
    """Measured agreement of one case (see :func:`sil_case`)."""

    case: SilCase
    ticks: int
    T_max: float  # max |T| of the double run [N m]
    double_rel: float  # max |T_C - T_py| / max(|T_py|, 1e-9 max|T_py|), double build
    double_abs: float  # [N m]
    single_abs: float  # max |T single loop - T double loop| [N m]
    single_tick_abs: float  # max |T single kernel - T double| on the double run's inputs
    single_rel_of_max: float  # single_abs / max|T|
    load_angle_diff: float  # max |theta_a single loop - theta_a double loop| [rad]
    track_err_final: float  # max |theta_a - last point| at the end of the double run [rad]
    saturated_ticks: int  # ticks with a saturated torque in the double run
    torque_noise_rest: tuple  # std of T_ref over the last NOISE_WINDOW s, double loop [N m]
    loops: dict
    libs: dict  # the generated libraries, by precision

    def row(self) -> str:
        """Return the case's row of the SIL table in ``verification.md``."""
        return (
            f"| {self.case.name} | {self.ticks} | {self.T_max:.3g} | {self.double_rel:.2e} | "
            f"{self.single_tick_abs:.2e} | {self.single_abs:.2e} | "
            f"{self.load_angle_diff:.2e} | {self.track_err_final:.2e} | {self.saturated_ticks} |"
        )


TABLE_HEADER = (
    "| case | ticks | max abs(T) [N m] | double: rel. diff C vs Python "
    "| single: one-tick abs(dT) [N m] | single vs double loop: max abs(dT) [N m] | "
    "single vs double load angle [rad] | final tracking error [rad] | saturated ticks |\n"
    "|---|---|---|---|---|---|---|---|---|"
)


def sil_case(
    case: SilCase,
    workdir: str | Path,
    *,
    points: np.ndarray | None = None,
    ps: ParameterSet | None = None,
    duration: float = 0.6,
) -> SilResult:
    """Run one case (double C + Python twin + single C) and measure the agreement.

    Parameters
    ----------
    case
        The case.
    workdir
        Scratch directory of the builds.
    points
        Joint points [rad], shape ``(K, 2)`` (default: :func:`weld_points`, every 2 ms).
    ps
        The design's parameter set (default: the preset ``case.preset``).
    duration
        Length of the default points [s].

    Returns
    -------
    SilResult
        The agreement of the C builds and the Python twin in closed loop.
    """
    ps = ps or load_preset(case.preset)
    work = Path(workdir)
    if case.dist_fraction:
        duration = max(duration, case.t_dist + 0.2)
    pts0 = weld_points(ps, duration) if points is None else np.asarray(points, dtype=float)
    plant_ps = _plant_params(ps, case)
    ptick = plant_tick_function(plant_ps, TS)
    runs, libs, clibs, twin = {}, {}, {}, None
    for prec in ("double", "single"):
        d = work / f"{case.name}-{prec}"
        lib = library_for(
            ps,
            d,
            precision=prec,
            compensation=case.compensation,
            disturbance_comp=case.disturbance_comp,
        )
        so = compile_library(lib, d / f"lib{lib.config.prefix}.so")
        libs[prec] = lib
        x0, pts, kw = _loop_setup(lib, plant_ps, pts0, case)
        clibs[prec] = CLibrary(so, lib)
        runs[prec] = closed_loop(clibs[prec].new(), ptick, x0, pts, **kw)
        if prec == "double":
            twin = ReferenceController(lib, record=True)
            runs["py-double"] = closed_loop(twin, ptick, x0, pts, replay_enc=runs[prec].enc, **kw)
        runs[f"points-{prec}"] = pts
    Tc, Tp = runs["double"].torque, runs["py-double"].torque
    Tmax = float(np.max(np.abs(Tp)))
    floor = max(1e-9 * Tmax, np.finfo(float).tiny)
    dabs = np.abs(Tc - Tp)
    # single: its own closed loop against the double loop (a replay of the single loop's
    # measurements into a double twin is an open loop: its integrators would drift)
    s_abs = float(np.max(np.abs(runs["single"].torque - Tc)))
    # single arithmetic: the single build's tick kernel on the double run's inputs, each tick
    k1 = clibs["single"].kernel("tick")
    T1 = np.array([k1(*args)[1] for args in twin.trace])
    one = float(np.max(np.abs(T1 - Tp[: len(T1)])))
    runs["trace"] = twin.trace  # the tick kernel's inputs of the double run, every tick
    runs["single_tick_T"] = T1  # the host single kernel's torque on them
    la = np.max(np.abs(runs["single"].x[:, [2, 6]] - runs["double"].x[:, [2, 6]]))
    lim = np.array(libs["double"].config.torque_limit)
    # at the limit (the controller's own clamp or the API layer's) or flagged by the library
    flagged = (runs["double"].status & (ST_SAT_L | ST_SAT_U)) != 0
    sat = int(np.sum(np.any(np.abs(Tc) >= lim * (1 - 1e-12), axis=1) | flagged))
    nw = int(round(NOISE_WINDOW / TS))
    noise = tuple(float(v) for v in np.std(Tc[-nw:], axis=0))
    final = runs["points-double"][-1]
    return SilResult(
        case=case,
        ticks=len(Tc),
        T_max=Tmax,
        double_rel=float(np.max(dabs / np.maximum(np.abs(Tp), floor))),
        double_abs=float(np.max(dabs)),
        single_abs=s_abs,
        single_tick_abs=one,
        single_rel_of_max=s_abs / Tmax if Tmax > 0 else 0.0,
        load_angle_diff=float(la),
        track_err_final=float(np.max(np.abs(runs["double"].x[-1, [2, 6]] - final))),
        saturated_ticks=sat,
        torque_noise_rest=noise,
        loops=runs,
        libs=libs,
    )


@dataclass(frozen=True)
class FrictionSilResult:
    """Closed loop on a plant with LuGre motor friction, with and without compensation."""

    rms_without: tuple[float, float]  # RMS of load angle - FF model's load angle [rad], L/U
    rms_with: tuple[float, float]
    max_without: tuple[float, float]
    max_with: tuple[float, float]
    double_rel: float  # C (with compensation) vs Python twin, as in :class:`SilResult`
    loops: dict


def sil_friction(
    workdir: str | Path,
    friction: tuple,
    *,
    ps: ParameterSet | None = None,
    duration: float = 0.6,
) -> FrictionSilResult:
    """Run the nominal case on a plant with LuGre friction, with and without compensation.

    The nominal case on a plant whose motors have the LuGre ``friction`` ``(L, U)``; the
    double library with and without the model-based compensation (same design otherwise).
    """
    ps = ps or load_preset("thesis-2link")
    pts0 = weld_points(ps, duration)
    plant_ps = ps.replace(
        **{f"friction_{k}": f for k, f in zip("LU", friction, strict=True) if f is not None}
    )
    if "friction_L" not in plant_ps or "friction_U" not in plant_ps:
        raise ValueError("the friction plant needs LuGre parameters on both motors")
    ptick = plant_tick_function(plant_ps, TS, friction="lugre")
    work = Path(workdir)
    runs = {}
    for name, fr in (("without", None), ("with", friction)):
        lib = library_for(ps, work / f"fr-{name}", friction=fr)
        so = compile_library(lib, work / f"fr-{name}" / "libsf.so")
        x0, pts, kw = _loop_setup(lib, plant_ps, pts0)
        runs[name] = closed_loop(CLibrary(so, lib).new(), ptick, x0, pts, **kw)
        if name == "with":
            runs["py"] = closed_loop(
                ReferenceController(lib), ptick, x0, pts, replay_enc=runs[name].enc, **kw
            )
    err = {}
    for name in ("without", "with"):
        r = runs[name]
        # model following error: load angle vs the FF model's (diag theta_aLFF, theta_aUFF)
        e = r.x[1:, [2, 6]] - r.diag[:, :2]
        err[name] = (tuple(np.sqrt(np.mean(e**2, axis=0))), tuple(np.max(np.abs(e), axis=0)))
    Tc, Tp = runs["with"].torque, runs["py"].torque
    floor = 1e-9 * float(np.max(np.abs(Tp)))
    rel = float(np.max(np.abs(Tc - Tp) / np.maximum(np.abs(Tp), floor)))
    return FrictionSilResult(
        err["without"][0], err["with"][0], err["without"][1], err["with"][1], rel, runs
    )


# -- the verification gate -------------------------------------------------------------------
@dataclass(frozen=True)
class Criterion:
    """One acceptance criterion: ``value`` against ``limit`` (``op`` ``"<"`` or ``"<="``).

    ``gated = False``: reported only (it does not decide ``verified``).
    """

    name: str
    what: str
    value: float
    limit: float | None
    op: str = "<="
    unit: str = ""
    gated: bool = True
    note: str = ""

    @property
    def passed(self) -> bool:
        """Within the limit (a NaN value never passes; no limit: passes)."""
        if self.limit is None:
            return True
        v = float(self.value)
        return bool(v < self.limit if self.op == "<" else v <= self.limit)

    def to_json(self) -> dict:
        """Return the criterion as a JSON-ready dict."""
        return {
            "name": self.name,
            "what": self.what,
            "value": float(self.value),
            "limit": None if self.limit is None else float(self.limit),
            "op": self.op,
            "unit": self.unit,
            "gated": self.gated,
            "passed": self.passed,
            "note": self.note,
        }


@dataclass(frozen=True)
class Gate:
    """The verification verdict of a generated package.

    ``verified``: every gated criterion passed and the verification ran.
    """

    criteria: tuple[Criterion, ...] = ()
    skipped: bool = False
    robustness: dict | None = None

    @property
    def verified(self) -> bool:
        """Whether verification ran and every gated criterion passed."""
        return not self.skipped and all(c.passed for c in self.criteria if c.gated)

    @property
    def failed(self) -> list[Criterion]:
        """The gated criteria that did not pass."""
        return [c for c in self.criteria if c.gated and not c.passed]

    @property
    def mark(self) -> str:
        """``VERIFIED``, ``NOT-VERIFIED`` or ``NOT-VERIFIED (skipped)``."""
        if self.skipped:
            return "NOT-VERIFIED (skipped)"
        return "VERIFIED" if self.verified else "NOT-VERIFIED"

    def headline(self) -> str:
        """One line for the headers' comment, the README and the CLI."""
        if self.skipped:
            return "NOT-VERIFIED (skipped): built with --no-verify, no closed-loop verification ran"
        n = sum(c.gated for c in self.criteria)
        if self.verified:
            return f"VERIFIED: all {n} acceptance criteria passed (verification.md)"
        return (
            f"NOT-VERIFIED: {len(self.failed)} of {n} acceptance criteria failed ("
            + ", ".join(c.name for c in self.failed)
            + "); see verification.md. Do not ship."
        )

    @classmethod
    def from_json(cls, m: dict) -> Gate:
        """Return the verdict of :meth:`to_json`'s fields (``verification.json``)."""
        keys = ("name", "what", "value", "limit", "op", "unit", "gated", "note")
        crit = tuple(
            Criterion(**{k: (math.nan if k == "value" and c[k] is None else c[k]) for k in keys})
            for c in m.get("criteria", ())
        )
        return cls(crit, skipped=bool(m.get("skipped")), robustness=m.get("robustness"))

    def to_json(self) -> dict:
        """Return the verdict as ``verification.json``'s fields."""
        return {
            "verified": self.verified,
            "skipped": self.skipped,
            "mark": self.mark,
            "criteria": [c.to_json() for c in self.criteria],
            "robustness": self.robustness,
        }

    def markdown(self) -> str:
        """Return the criteria table of ``verification.md``."""
        out = ["## Acceptance criteria", "", f"**{self.headline()}**", ""]
        if not self.criteria:
            return "\n".join(out) + "\n"
        out += ["| criterion | value | limit | result |", "|---|---|---|---|"]
        for c in self.criteria:
            lim = "-" if c.limit is None else f"{c.op} {c.limit:.4g} {c.unit}".rstrip()
            res = ("PASS" if c.passed else "FAIL") if c.gated else "reported"
            val = f"{c.value:.6g} {c.unit}".rstrip()
            what = c.what + (f" ({c.note})" if c.note else "")
            out.append(f"| {c.name}: {what} | {val} | {lim} | {res} |")
        return "\n".join(out) + "\n"


def verify_params(ps: ParameterSet) -> VerifyParams:
    """Return the ``[verify]`` section of ``ps``, or the defaults (:class:`VerifyParams`).

    Parameters
    ----------
    ps
        The parameter set.

    Returns
    -------
    VerifyParams
        The gate's limits.
    """
    v = ps.get("verify")
    return v if isinstance(v, VerifyParams) else VerifyParams()


def robustness(
    ps: ParameterSet,
    vp: VerifyParams | None = None,
    *,
    compensation: bool = True,
    disturbance_comp: bool = True,
    delay: int = 1,
) -> dict:
    """Compute the sampled loop's spectral radius at the design point and over a robustness set.

    The loop is linearized; the robustness set is :class:`VerifyParams`'s (both links' K_c
    and J_a scaled, one-tick delay).

    Parameters
    ----------
    ps
        The parameter set of the design and the nominal plant.
    vp
        The robustness set (default :class:`VerifyParams`).
    compensation, disturbance_comp
        The MFC's switches (:func:`~servoforge.design.mfc.design_mfc`).
    delay
        Ticks of computation delay.

    Returns
    -------
    dict
        ``{"design": rho0, "max": rho_max, "at": [e_K, e_J], "e_K": [...], "e_J": [...],
        "delay_ticks": delay}``.
    """
    from ..design.mfc import design_mfc, discrete_controller
    from ..design.mfc.analysis import robustness_grid, spectral_radius

    vp = vp or VerifyParams()
    d = design_mfc(ps, compensation=compensation, disturbance_comp=disturbance_comp)
    ctrl = discrete_controller(d, TS, delay=delay)
    n = int(vp.robust_grid)
    e_K = np.linspace(-vp.robust_Kc, vp.robust_Kc, n)
    e_J = np.linspace(-vp.robust_Ja, vp.robust_Ja, n)
    grid = robustness_grid(ps, ctrl, e_K, e_J)
    j, k = np.unravel_index(int(np.argmax(grid.rho)), grid.rho.shape)
    return {
        "design": spectral_radius(ps, ctrl),
        "max": float(grid.rho[j, k]),
        "at": [float(e_K[k]), float(e_J[j])],
        "e_K": [float(v) for v in e_K],
        "e_J": [float(v) for v in e_J],
        "delay_ticks": delay,
    }


def robustness_criteria(
    rob: dict, vp: VerifyParams, spring: str = "K_c", inertia: str = "J_a"
) -> list[Criterion]:
    """Return the ``stable`` and ``robust`` criteria of a robustness result.

    ``rob``: :func:`robustness`'s (or :func:`.nlink_verify.robot_robustness`'s) result;
    ``spring``/``inertia`` name what the set scales (the 2-link set: both links' ``K_c`` and
    ``J_a``).
    """
    rng = (
        f"{spring} x 1+-{vp.robust_Kc:g}, {inertia} x 1+-{vp.robust_Ja:g}, "
        f"{int(vp.robust_grid)}^2 grid"
    )
    return [
        Criterion("stable", "spectral radius of the sampled loop at the design point",
                  rob["design"], 1.0, "<"),
        Criterion("robust", f"max spectral radius over the robustness set ({rng}, "
                  f"{rob['delay_ticks']}-tick delay)", rob["max"], 1.0, "<",
                  note=f"worst at e_K {rob['at'][0]:+.2g}, e_J {rob['at'][1]:+.2g}"),
    ]  # fmt: skip


def evaluate_gate(ps: ParameterSet, sil: dict, rob: dict, vp: VerifyParams | None = None) -> Gate:
    """Evaluate a package's acceptance criteria.

    The criteria come from its nominal SIL metrics (``sil``: the
    :class:`SilResult` fields, as ``verification.json``'s ``sil_nominal``) and
    :func:`robustness`.

    Parameters
    ----------
    ps
        The parameter set (its ``[drive_*]`` noise limits).
    sil
        The nominal SIL metrics.
    rob
        :func:`robustness`'s result.
    vp
        The limits (default: :func:`verify_params` of ``ps``).

    Returns
    -------
    Gate
        Every criterion with its value, limit and verdict.
    """
    vp = vp or verify_params(ps)
    cs = robustness_criteria(rob, vp)
    cs += [
        Criterion("no-saturation", "ticks with a saturated torque (double loop)",
                  sil["saturated_ticks"], vp.saturated_ticks_max, "<=", "ticks",
                  note=f"of {sil['ticks']}"),
        Criterion("tracking", "final tracking error, max over L/U (double loop)",
                  sil["track_err_final"], vp.track_err_max, "<=", "rad"),
        Criterion("single-vs-double", "max load-angle difference, single loop vs double loop",
                  sil["load_angle_diff"], vp.single_double_angle_max, "<=", "rad"),
        Criterion("single-tick", "one-tick torque error of the single kernel on the double "
                  "run's inputs", sil["single_tick_abs"], vp.single_tick_torque_max, "<=",
                  "N m"),
        Criterion("c-vs-python", "double C build vs the Python twin, relative torque",
                  sil["double_rel"], vp.double_rel_max, "<=", ""),
        Criterion("loop-vs-loop", "max torque difference single loop vs double loop (encoder "
                  "chatter amplifies the rounding; not a measure of the arithmetic)",
                  sil["single_abs"], None, "<=", "N m", gated=False),
    ]  # fmt: skip
    noise = sil.get("torque_noise_rest")
    if noise is not None:
        for link, val in zip(("L", "U"), noise, strict=True):
            drv = ps.get(f"drive_{link}")
            lim = getattr(drv, "T_noise_max", None)
            cs.append(
                Criterion(
                    f"noise-{link}",
                    f"torque-reference noise at rest, std of T_ref{link} over the last "
                    f"{NOISE_WINDOW:g} s (encoder quantization)",
                    val,
                    lim,
                    "<=",
                    "N m",
                    gated=lim is not None,
                    note="gated by [drive_" + link + "] T_noise_max"
                    if lim is not None
                    else "reported; gated when [drive_" + link + "] T_noise_max is set",
                )
            )
    return Gate(tuple(cs), skipped=False, robustness=rob)


def skipped_gate() -> Gate:
    """Return the verdict of a package built with ``--no-verify``."""
    return Gate((), skipped=True)


#: Files of a package whose header comment carries the verification line.
_MARKED_SOURCES = ("sf_ctrl.h", "sf_ctrl.c", "sf_params.h")


def mark_package(
    directory: str | Path,
    gate: Gate,
    *,
    accepted: bool = False,
    sources: tuple[str, ...] = _MARKED_SOURCES,
) -> None:
    """Write the verdict into the package in ``directory``.

    The verdict goes into the ``Verification:`` line of the C headers' comment, a first line in
    ``README.md``, the criteria table at the top of ``verification.md`` and
    ``verified``/``skipped``/``criteria`` in ``verification.json``.

    ``accepted``: the user passed ``--accept-unverified`` (stated next to the mark).

    Parameters
    ----------
    directory
        The package.
    gate
        The verdict.
    accepted
        The user passed ``--accept-unverified``.
    sources
        The C files whose header comment has the ``Verification:`` line (default: the
        2-link library's).
    """
    import json
    import re

    d = Path(directory)
    line = gate.headline()
    if accepted and not gate.verified:
        line += " Accepted with --accept-unverified."
    for name in sources:
        p = d / name
        if p.is_file():
            text = p.read_text(encoding="utf-8")
            text, n = re.subn(r"^ \* Verification: .*$", lambda m: f" * Verification: {line}",
                              text, count=1, flags=re.M)  # fmt: skip
            if n != 1:
                raise RuntimeError(f"{p}: no 'Verification:' line in its header comment")
            p.write_text(text, encoding="utf-8")
    readme = d / "README.md"
    if readme.is_file():
        text = readme.read_text(encoding="utf-8")
        readme.write_text(f"> **{line}**\n\n" + text, encoding="utf-8")
    vmd = d / "verification.md"
    if vmd.is_file():
        head, _, rest = vmd.read_text(encoding="utf-8").partition("\n")
        vmd.write_text(head + "\n\n" + gate.markdown() + rest, encoding="utf-8")
    vj = d / "verification.json"
    if vj.is_file():
        m = json.loads(vj.read_text(encoding="utf-8"))
        m.update(gate.to_json())
        m["accepted_unverified"] = bool(accepted and not gate.verified)
        vj.write_text(dumps(m, indent=1) + "\n", encoding="utf-8")
