"""Build and verify the controller library: MFC design -> C -> SIL against Python and the plant.

:func:`library_for` turns a parameter set into a :class:`~.library.GeneratedLibrary` (MFC
design, its discrete controller, the drive sections' torque limits and encoders).
:func:`sil_case` runs one Section 3.5 case in closed loop with the nonlinear plant:

1. the double C build in the loop;
2. the Python twin (:class:`~.sil.ReferenceController`, Python kernel Functions) replayed on
   exactly the encoder counts the C build saw: the torques must agree tick by tick;
3. the single C build in its own closed loop, and the Python twin replayed on *its*
   measurements (the single build's own arithmetic error), and its load angles against the
   double loop's.

The cases (:data:`SEC35_CASES`) are the thesis's: nominal, without the compensation, the
plant's spring constants +20 %, and the 5 % load-inertia error with Table 3.5's gains. The
command is a spot-welding-sized move (quintic, 0.1 rad on each link in 0.25 s from
:data:`servoforge.design.mfc.DEFAULT_POSE`, then held), interpolated by the library itself
from 2 ms points.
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
    "demo_move",
    "sil_case",
]

TS = 125e-6


@dataclass(frozen=True)
class SilCase:
    """One closed-loop verification case.

    ``preset``: the design's parameters; ``compensation``: the MFC's decoupling compensation;
    ``plant_Kc_factor``/``plant_mU_factor``: how the simulated plant differs from the design.
    """

    name: str
    preset: str = "thesis-2link"
    compensation: bool = True
    disturbance_comp: bool = True
    plant_Kc_factor: float = 1.0
    plant_mU_factor: float = 1.0
    title: str = ""


SEC35_CASES: tuple[SilCase, ...] = (
    SilCase("nominal", title="no parameter error (Figs. 3.8-3.9)"),
    SilCase("no-compensation", compensation=False, title="without T_refCFF"),
    SilCase("spring+20%", plant_Kc_factor=1.2, title="K_c of the plant +20 % (Figs. 3.12-3.13)"),
    SilCase(
        "inertia+5%",
        preset="thesis-2link-inertia",
        plant_mU_factor=1.05,
        title="m_U of the plant +5 %, Table 3.5 gains (Figs. 3.14-3.15)",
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
) -> GeneratedLibrary:
    """Design the MFC for ``ps`` and generate its library in ``directory``.

    ``friction``: optional ``(LuGreParams | None, LuGreParams | None)`` for the L/U motors'
    model-based friction compensation (:mod:`servoforge.design.friction_comp`).
    """
    from ..design.mfc import design_mfc, discrete_controller

    d = design_mfc(ps, compensation=compensation, disturbance_comp=disturbance_comp)
    dc = discrete_controller(d, TS)
    desc = (
        f"MFC of {ps.name} (inertia={d.inertia}, compensation={compensation}, "
        f"disturbance_comp={disturbance_comp})"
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


def demo_move(
    pose=None, delta=(0.1, 0.1), T_move: float = 0.25, T_hold: float = 0.15
) -> np.ndarray:
    """2 ms points of a quintic point-to-point move from ``pose`` by ``delta`` [rad], held."""
    from ..design.mfc import DEFAULT_POSE

    p0 = np.array(DEFAULT_POSE if pose is None else pose, dtype=float)
    K = int(round((T_move + T_hold) / 2e-3)) + 1
    s = np.clip(np.arange(K) * 2e-3 / T_move, 0, 1)
    sh = 10 * s**3 - 15 * s**4 + 6 * s**5
    return p0[None, :] + sh[:, None] * np.asarray(delta, dtype=float)[None, :]


@dataclass(frozen=True)
class SilResult:
    """Measured agreement of one case (see :func:`sil_case`)."""

    case: SilCase
    ticks: int
    T_max: float  # max |T| of the double run [N m]
    double_rel: float  # max |T_C - T_py| / max(|T_py|, 1e-9 max|T_py|), double build
    double_abs: float  # [N m]
    single_abs: float  # max |T_C,single - T_py| on the single run's own measurements [N m]
    single_rel_of_max: float  # single_abs / max|T|
    load_angle_diff: float  # max |theta_a single loop - theta_a double loop| [rad]
    track_err_final: float  # max |theta_a - point| at the end of the double run [rad]
    saturated_ticks: int  # ticks with a saturated torque in the double run
    loops: dict

    def row(self) -> str:
        return (
            f"| {self.case.name} | {self.ticks} | {self.T_max:.3g} | {self.double_rel:.2e} | "
            f"{self.single_abs:.2e} ({self.single_rel_of_max:.1e} of max) | "
            f"{self.load_angle_diff:.2e} | {self.track_err_final:.2e} | {self.saturated_ticks} |"
        )


TABLE_HEADER = (
    "| case | ticks | max abs(T) [N m] | double: rel. diff C vs Python "
    "| single: abs(T) error [N m] | "
    "single vs double load angle [rad] | final tracking error [rad] | saturated ticks |\n"
    "|---|---|---|---|---|---|---|---|"
)


def _plant_params(ps: ParameterSet, case: SilCase) -> ParameterSet:
    new = {}
    if case.plant_Kc_factor != 1.0:
        for link in ("L", "U"):
            j = ps.joint(link)
            new[f"joint_{link}"] = replace(j, K_c=j.K_c * case.plant_Kc_factor)
    if case.plant_mU_factor != 1.0:
        new["arm"] = replace(ps.arm, m_U=ps.arm.m_U * case.plant_mU_factor)
    return ps.replace(**new) if new else ps


def sil_case(
    case: SilCase,
    workdir: str | Path,
    *,
    points: np.ndarray | None = None,
    ps: ParameterSet | None = None,
    extra_ticks: int = 160,
) -> SilResult:
    """Run one case (double C + Python twin + single C) and measure the agreement."""
    from ..models.plant import equilibrium

    ps = ps or load_preset(case.preset)
    work = Path(workdir)
    pts = demo_move() if points is None else np.asarray(points, dtype=float)
    plant_ps = _plant_params(ps, case)
    x0, _ = equilibrium(plant_ps, tuple(pts[0]))
    ptick = plant_tick_function(plant_ps, TS)
    runs, libs = {}, {}
    for prec in ("double", "single"):
        d = work / f"{case.name}-{prec}".replace("%", "pct").replace("+", "p")
        lib = library_for(
            ps,
            d,
            precision=prec,
            compensation=case.compensation,
            disturbance_comp=case.disturbance_comp,
        )
        so = compile_library(lib, d / f"lib{lib.config.prefix}.so")
        libs[prec] = lib
        inst = CLibrary(so, lib).new()
        kw = dict(
            rad_per_count_motor=lib.config.rad_per_count_motor,
            rad_per_count_cmd=lib.config.cmd_resolution,
            n_sub=lib.config.interp.n,
            Ts=TS,
            extra_ticks=extra_ticks,
        )
        runs[prec] = closed_loop(inst, ptick, x0, pts, **kw)
        runs[f"py-{prec}"] = closed_loop(
            ReferenceController(lib), ptick, x0, pts, replay_enc=runs[prec].enc, **kw
        )
    Tc, Tp = runs["double"].torque, runs["py-double"].torque
    Tmax = float(np.max(np.abs(Tp)))
    floor = max(1e-9 * Tmax, np.finfo(float).tiny)
    dabs = np.abs(Tc - Tp)
    s_abs = float(np.max(np.abs(runs["single"].torque - runs["py-single"].torque)))
    la = np.max(np.abs(runs["single"].x[:, [2, 6]] - runs["double"].x[:, [2, 6]]))
    lim = np.array(libs["double"].config.torque_limit)
    sat = int(np.sum(np.any(np.abs(Tc) >= lim * (1 - 1e-12), axis=1)))  # inside or outside
    return SilResult(
        case=case,
        ticks=len(Tc),
        T_max=Tmax,
        double_rel=float(np.max(dabs / np.maximum(np.abs(Tp), floor))),
        double_abs=float(np.max(dabs)),
        single_abs=s_abs,
        single_rel_of_max=s_abs / Tmax if Tmax > 0 else 0.0,
        load_angle_diff=float(la),
        track_err_final=float(np.max(np.abs(runs["double"].x[-1, [2, 6]] - pts[-1]))),
        saturated_ticks=sat,
        loops=runs,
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
    points: np.ndarray | None = None,
    disturbance_comp: bool = False,
    compensation: bool = True,
    extra_ticks: int = 160,
) -> FrictionSilResult:
    """The nominal case on a plant whose motors have the LuGre ``friction`` ``(L, U)``; the
    double library with and without the model-based compensation (same design otherwise)."""
    from ..models.plant import equilibrium

    ps = ps or load_preset("thesis-2link")
    pts = demo_move() if points is None else np.asarray(points, dtype=float)
    plant_ps = ps.replace(friction_L=friction[0], friction_U=friction[1])
    x0, _ = equilibrium(plant_ps, tuple(pts[0]), friction="lugre")
    ptick = plant_tick_function(plant_ps, TS, friction="lugre")
    work = Path(workdir)
    runs = {}
    for name, fr in (("without", None), ("with", friction)):
        lib = library_for(
            ps,
            work / f"fr-{name}",
            friction=fr,
            compensation=compensation,
            disturbance_comp=disturbance_comp,
        )
        so = compile_library(lib, work / f"fr-{name}" / "libsf.so")
        kw = dict(
            rad_per_count_motor=lib.config.rad_per_count_motor,
            rad_per_count_cmd=lib.config.cmd_resolution,
            n_sub=lib.config.interp.n,
            Ts=TS,
            extra_ticks=extra_ticks,
        )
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
