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

The cases (:data:`SEC35_CASES`) are those of :mod:`servoforge.design.mfc_sim` (same names,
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
from ..models.paramset import ParameterSet, load_preset
from .library import (
    ControllerFunctions,
    GeneratedLibrary,
    LibraryConfig,
    compile_library,
    generate_library,
)
from .sil import CLibrary, ReferenceController, closed_loop, plant_tick_function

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
]

TS = 125e-6


@dataclass(frozen=True)
class SilCase:
    """One closed-loop verification case (named as in :data:`servoforge.design.mfc_sim.CASES`).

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
    """Torque limits, encoder resolutions and gears of a parameter set (``[drive_*]``)."""
    out = {"torque_limit": [], "rad_per_count_motor": [], "gear": []}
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
    return {k: tuple(v) for k, v in out.items()}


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
    """The 2 ms joint points of mfc_sim's spot-welding line (held to ``duration``).

    Taken from :func:`servoforge.design.mfc_sim.spot_weld_command`'s interpolated output at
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
    loops: dict
    libs: dict  # the generated libraries, by precision

    def row(self) -> str:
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
    """Run one case (double C + Python twin + single C) and measure the agreement."""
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
    sat = int(np.sum(np.any(np.abs(Tc) >= lim * (1 - 1e-12), axis=1)))  # inside or outside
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
    """The nominal case on a plant whose motors have the LuGre ``friction`` ``(L, U)``; the
    double library with and without the model-based compensation (same design otherwise)."""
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
