"""The n-axis controller library of a robot file: configuration, generation, closed-loop SIL.

The same library as the thesis arm's (:func:`.library.generate_library`: the 2 ms point
protocol, the streaming interpolator, the count API, the safety checks) for the n-axis MFC of
a robot file's ``[design]`` (:func:`servoforge.design.mfc.nlink.robot_controller`, Ts =
125 us, one tick of computation delay, its relative form ``init_rel``/``step_rel``), with the
drive limits of each joint's ``[joint.drive]`` (``T_max``, ``counts_per_rev``, ``max_speed``).

:func:`library_sil` runs the compiled library through its C API (counts in, torques out) in
closed loop on the n-axis plant (:func:`servoforge.models.chain.chain_plant_function`, RK4,
4 substeps per tick) fed by 2 ms points of a joint reference, against the Python twin
(:class:`.sil.ReferenceController`, the same kernels evaluated by CasADi, the same protocol
logic) in its own closed loop, and the single-precision build in its own loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..design.interp import InterpConfig
from .library import ControllerFunctions, GeneratedLibrary, LibraryConfig, generate_library
from .nlink_kernel import NlinkSilResult

__all__ = [
    "TS",
    "robot_library_config",
    "robot_library",
    "LibrarySilResult",
    "library_sil",
    "LibraryPilResult",
    "library_pil",
]

#: The servo period of the robot libraries [s] (the thesis arm's).
TS = 125e-6


def robot_library_config(
    robot,
    *,
    precision: str = "double",
    safe_action: str = "zero",
    provenance: tuple[str, ...] = (),
) -> LibraryConfig:
    """Return the library configuration of a robot file's drives (one axis per joint).

    Parameters
    ----------
    robot
        A :class:`servoforge.models.robot.Robot` whose joints all have ``[joint.drive]``.
    precision, safe_action, provenance
        As :class:`.library.LibraryConfig`.

    Returns
    -------
    LibraryConfig
        Torque limits ``T_max``, encoder resolutions ``2 pi / counts_per_rev``, gears ``N``
        and top speeds ``max_speed`` of the joints, base to tip; the command resolution is one
        motor count seen through the gear (the default), and the controller's reference
        origin comes from the count difference (``ref_origin_from_counts``).

    Raises
    ------
    InputError
        A joint without ``[joint.drive]``.
    """
    from ..models.errors import InputError

    for js in robot.joints:
        if js.drive is None:
            raise InputError(
                f"joint {js.name!r} has no [joint.drive]: the controller library needs each "
                "motor's torque limit, encoder and top speed",
                path=getattr(robot, "path", None) or robot.name,
                field=f"joint {js.name} drive",
                hint="add [joint.drive] with T_max [N m], counts_per_rev and max_speed [rad/s] "
                "after that joint's [[joint]] table",
            )
    j = robot.joints
    return LibraryConfig(
        interp=InterpConfig(Ts=TS),
        rad_per_count_motor=tuple(float(js.drive.resolution) for js in j),
        gear=tuple(float(js.N) for js in j),
        torque_limit=tuple(float(js.drive.T_max) for js in j),
        max_cmd_step=(0.05,) * len(j),
        max_speed=tuple(float(js.drive.max_speed) for js in j),
        safe_action=safe_action,
        precision=precision,
        provenance=(f"robot: {robot.name} ({len(j)} axes)", *provenance),
        axis_names=tuple(js.name for js in j),
        ref_origin_from_counts=True,
    )


def robot_library(
    robot, directory: str | Path, *, precision: str = "double", ctrl=None, **config
) -> tuple[GeneratedLibrary, object]:
    """Design the n-axis MFC of a robot file and generate its library into ``directory``.

    Parameters
    ----------
    robot
        The robot (with ``[design]`` and a ``[joint.drive]`` per joint).
    directory
        Where the C files are written.
    precision
        ``"double"`` or ``"single"``.
    ctrl
        The controller (:func:`servoforge.design.mfc.nlink.robot_controller` with delay 1) if
        already built (it is the same for both precisions).
    **config
        Passed on to :func:`robot_library_config`.

    Returns
    -------
    (GeneratedLibrary, RobotController)
        The library and the controller it was generated from.
    """
    from ..design.mfc import nlink, nlink_sim

    if ctrl is None:
        ctrl = nlink.robot_controller(nlink_sim.design_from_file(robot), TS, delay=1)
    desc = (
        f"n-axis MFC of {robot.name} ({ctrl.design.n} axes, servoforge.design.mfc.nlink, "
        f"computation delay {ctrl.delay} tick)"
    )
    cfg = robot_library_config(robot, precision=precision, **config)
    lib = generate_library(ControllerFunctions.from_discrete(ctrl, desc), cfg, directory)
    return lib, ctrl


@dataclass(kw_only=True)
class LibrarySilResult(NlinkSilResult):
    """The library in closed loop through its C API against its Python twin.

    A :class:`.nlink_kernel.NlinkSilResult` (so the gate reads either), plus the single
    loop's own records and the reference.

    Attributes
    ----------
    T_c, T_py
        Torques the library output [N m], ``(ticks, n)``: the double C build and the Python
        twin, each in its own closed loop.
    theta_a_c, theta_a_py
        The plant's load angles [rad] at the start of each tick, ``(ticks, n)``.
    bit_identical
        Every torque and load angle of every tick equal bit for bit (double C vs twin).
    single_tick_abs
        The largest torque difference [N m] of the single build's tick kernel on the double
        twin's inputs, tick by tick (the single arithmetic alone).
    single_angle_diff
        The largest load-angle difference [rad] of the single build's own closed loop
        against the double loop.
    single_loop_abs
        The largest torque difference [N m] of the single loop against the double loop.
    T_single, theta_a_single
        The single loop's torques and load angles.
    theta_ref
        The joint reference [rad] at the servo rate, ``(ticks, n)``; every ``n_sub``-th row
        (from the first) is a 2 ms point given to the library.
    status, sat
        The double C loop's status words and per-axis saturation masks (``sf_output.sat``).
    loops
        The :class:`.sil.LoopResult` of ``double``, ``py-double`` and ``single``.
    saturated_ticks
        Ticks of the double C loop with an axis's saturation bit set (the kernel's unclamped
        command at or beyond the limit: ``sf_output.sat``).
    track_err_final
        Per axis ``|theta_a - theta_ref[-1]|`` [rad] at the last tick (double C loop).
    torque_noise_rest, noise_window
        Per axis the std [N m] of the double C loop's torque over its last ``noise_window``
        seconds (NaN, window 0, for a window under two ticks).
    ticks_differ, double_rel
        Ticks whose torque differs in any bit between the double C loop and the twin's, and
        the largest relative difference (the 2-link gate's measure).
    """

    T_single: np.ndarray
    theta_a_single: np.ndarray
    theta_ref: np.ndarray
    status: np.ndarray
    sat: np.ndarray
    loops: dict


class _SatRecorder:
    """Wrap a controller instance: keep each tick's ``sat`` mask (closed_loop drops it)."""

    def __init__(self, inner) -> None:
        self.inner, self.sat = inner, []

    def init(self, enc, cmd0) -> int:
        return self.inner.init(enc, cmd0)

    def step(self, enc, point=None):
        o = self.inner.step(enc, point)
        self.sat.append(o.sat)
        return o


def _robot_loop(lib: GeneratedLibrary, robot, th: np.ndarray):
    """Set up a robot library's closed loop: ``(plant, x0, points, kw, layout)``.

    The n-axis plant tick (:func:`.nlink_kernel._plant_tick`), the rest equilibrium at
    ``th[0]``, every ``n_sub``-th reference row as a 2 ms point and the options of
    :func:`.sil.closed_loop` (resolutions, one-tick delay, the held torque at rest, the
    encoder's motor angles from the plant layout: 4 states per flexible joint, 2 per rigid).
    """
    from ..models.chain import chain_equilibrium, plant_layout
    from .nlink_kernel import _plant_tick

    cfg = lib.config
    ns = cfg.interp.n
    pts = th[::ns]
    x0, u0 = chain_equilibrium(robot, th[0])
    lay = plant_layout(robot)
    kw = dict(
        rad_per_count_motor=cfg.rad_per_count_motor,
        rad_per_count_cmd=cfg.cmd_resolution,
        n_sub=ns,
        Ts=cfg.interp.Ts,
        extra_ticks=len(th) - (len(pts) - 1) * ns,
        delay=1,
        u0=np.asarray(u0, float).ravel(),
        motor_angles=lay.motor_angles,
    )
    plant = _plant_tick(robot, cfg.interp.Ts)
    return plant, np.asarray(x0, float).ravel(), pts, kw, lay


def library_sil(
    libs: dict[str, GeneratedLibrary],
    sos: dict[str, Path],
    robot,
    theta_ref: np.ndarray,
    *,
    noise_window: float = 0.2,
) -> LibrarySilResult:
    """Run the double and single library builds and the Python twin on the n-axis plant.

    Parameters
    ----------
    libs, sos
        The generated libraries and their host shared objects (``"double"``, ``"single"``).
    robot
        The robot (its plant: :func:`servoforge.models.chain.chain_plant_function`).
    theta_ref
        ``(ticks, n)`` joint references [rad] at the servo rate, at rest at ``theta_ref[0]``
        (the start); every ``n_sub``-th row is a point, the last one flagged ``end``.
    noise_window
        The end of the run [s] over which the torque noise at rest is taken (the caller makes
        sure the reference rests there).

    Returns
    -------
    LibrarySilResult
        The records and the comparisons.
    """
    from .sil import CLibrary, ReferenceController, closed_loop

    th = np.asarray(theta_ref, dtype=float)
    lib = libs["double"]
    cfg = lib.config
    plant, x0, pts, kw, lay = _robot_loop(lib, robot, th)
    n = cfg.n_axes
    load = list(lay.load)
    rec = _SatRecorder(CLibrary(sos["double"], lib).new())
    loops = {"double": closed_loop(rec, plant, x0, pts, **kw)}
    twin = ReferenceController(lib, record=True)
    loops["py-double"] = closed_loop(twin, plant, x0, pts, **kw)
    c1 = CLibrary(sos["single"], libs["single"])
    loops["single"] = closed_loop(c1.new(), plant, x0, pts, **kw)
    d, p, s = loops["double"], loops["py-double"], loops["single"]
    k1 = c1.kernel("tick")
    T1 = np.array([k1(*a)[1] for a in twin.trace])
    # the twin's torque before the API layer's clamp is its kernel's; compare the clamped
    # output where the twin ran the kernel (every tick without a fault)
    lim = np.array(cfg.torque_limit)
    one = float(np.max(np.abs(np.clip(T1, -lim, lim) - p.torque[: len(T1)])))
    sat = np.array(rec.sat, dtype=np.int64)
    Tc, Tp = d.torque, p.torque
    nw = int(round(noise_window / cfg.interp.Ts))
    window = 2 <= nw <= len(Tc)
    noise = np.std(Tc[-nw:], axis=0) if window else np.full(n, np.nan)
    floor = max(1e-9 * float(np.max(np.abs(Tp))), np.finfo(float).tiny)
    return LibrarySilResult(
        T_c=d.torque,
        T_py=p.torque,
        theta_a_c=d.x[:-1, load],
        theta_a_py=p.x[:-1, load],
        bit_identical=bool(np.array_equal(d.torque, p.torque) and np.array_equal(d.x, p.x)),
        single_tick_abs=one,
        single_angle_diff=float(np.max(np.abs(s.x[:, load] - d.x[:, load]))),
        single_loop_abs=float(np.max(np.abs(s.torque - d.torque))),
        T_single=s.torque,
        theta_a_single=s.x[:-1, load],
        theta_ref=th,
        status=d.status,
        sat=sat,
        loops=loops,
        saturated_ticks=int(np.sum(sat != 0)),
        track_err_final=tuple(float(v) for v in np.abs(d.x[-2, load] - th[-1])),
        torque_noise_rest=tuple(float(v) for v in noise),
        noise_window=nw * cfg.interp.Ts if window else 0.0,
        ticks_differ=int(np.sum(np.any(Tc != Tp, axis=1))),
        double_rel=float(np.max(np.abs(Tc - Tp) / np.maximum(np.abs(Tp), floor))),
    )


@dataclass(frozen=True)
class LibraryPilResult:
    """The firmware example under QEMU against the host single build, the same closed loop.

    ``load_angle_diff`` [rad] and ``torque_diff`` [N m]: the largest differences of the
    emulated Cortex-M4 loop from the host single loop; ``faults`` the OR of the firmware's
    faults words; ``exit_code`` QEMU's (0: the firmware's ``exit(0)`` on ``q``).
    """

    ticks: int
    load_angle_diff: float
    torque_diff: float
    faults: int
    exit_code: int | None
    seconds: float
    loops: dict


def library_pil(
    lib: GeneratedLibrary, robot, theta_ref: np.ndarray, workdir: str | Path
) -> LibraryPilResult:
    """Run the firmware example (``make pil``) under qemu-system-arm on the n-axis plant.

    The single-precision library's processor-in-the-loop build boots in ``qemu-system-arm -M
    mps2-an386`` (:mod:`.pil`: one line of counts in, one line of torques out per tick) in
    closed loop with the n-axis plant on the host, against the host single build in the same
    loop (``theta_ref`` as in :func:`library_sil`).
    """
    from .pil import build_pil, host_and_pil_loops, pil_unavailable

    if lib.config.precision != "single":
        raise ValueError("PIL compares with the host single-precision build: precision='single'")
    why = pil_unavailable()
    if why:
        raise RuntimeError(why)
    w = Path(workdir)
    elf = build_pil(lib, w / "pil")
    th = np.asarray(theta_ref, dtype=float)
    plant, x0, pts, kw, lay = _robot_loop(lib, robot, th)
    _, ref, run, code, secs = host_and_pil_loops(lib, elf, plant, x0, pts, kw, w)
    load = list(lay.load)
    return LibraryPilResult(
        ticks=len(run.torque),
        load_angle_diff=float(np.max(np.abs(run.x[:, load] - ref.x[:, load]))),
        torque_diff=float(np.max(np.abs(run.torque - ref.torque))),
        faults=int(np.bitwise_or.reduce(run.faults)),
        exit_code=code,
        seconds=secs,
        loops={"pil": run, "host-single": ref},
    )
