r"""Processor-in-the-loop: the firmware example on an emulated Cortex-M4 against the host plant.

The package's own firmware example (``make pil``: start-up, vector table, SysTick servo
interrupt, the semihosting board ``firmware/board_pil.c``) is booted in QEMU's ``mps2-an386``
(a Cortex-M4 with FPU)::

    qemu-system-arm -M mps2-an386 -cpu cortex-m4 -nographic -monitor none -serial none \
        -semihosting-config enable=on,target=native -kernel firmware/fw_pil.elf

Each tick the servo interrupt reads one line from the host (encoder counts and, every
``n`` ticks, the next command point) and writes one line back (the IEEE bits of the torques,
status, flags, faults); the host integrates the nonlinear plant over the tick with those
torques (:func:`~.sil.plant_tick_function`, one-tick computation delay, encoder quantization)
and sends the next counts: lock-step, so the emulator's speed does not matter.

The same Sec. 3.5 nominal loop is run with the host single-precision build
(:class:`~.sil.CLibrary`, gcc -O2 on x86-64); their load angles are compared. Both builds use
``-ffp-contract=off`` (no fused multiply-add: the M4F's ``vfma.f32`` rounds once where the
host rounds twice); what differs is the C library's ``sinf``/``cosf``/``expf`` (newlib on the
target, glibc on the host), within an ulp or two.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .library import GeneratedLibrary, compile_library, find_compiler
from .sil import CLibrary, Point, StepOutput, closed_loop, plant_tick_function

__all__ = [
    "LOAD_ANGLE_LIMIT",
    "QEMU_CMD",
    "PilController",
    "check_pil_args",
    "PilResult",
    "pil_unavailable",
    "build_pil",
    "host_and_pil_loops",
    "run_pil",
]

#: Largest accepted |load angle PIL - host single| [rad] (issue: 1e-5; measured 9.3e-7 on
#: the thesis-2link nominal move).
LOAD_ANGLE_LIMIT = 1e-5
#: Largest accepted |T M4 tick kernel - T host single tick kernel| on the same inputs [N m]
#: (measured 1.6e-6 with the LuGre compensation: newlib's vs glibc's sinf/cosf).
KERNEL_LIMIT = 1e-5

#: The emulator command (the ELF follows ``-kernel``).
QEMU_CMD: tuple[str, ...] = (
    "qemu-system-arm", "-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor",
    "none", "-serial", "none", "-semihosting-config", "enable=on,target=native", "-kernel",
)  # fmt: skip


def pil_unavailable() -> str | None:
    """Why PIL cannot run here (a missing tool), or None."""
    for tool, pkg in (
        ("qemu-system-arm", "qemu-system-arm"),
        ("arm-none-eabi-gcc", "gcc-arm-none-eabi libnewlib-arm-none-eabi"),
        ("make", "make"),
    ):
        if find_compiler(tool) is None:
            return f"{tool} not installed (Debian: apt-get install {pkg})"
    return None


def build_pil(lib: GeneratedLibrary, directory: str | Path) -> Path:
    """Build the PIL firmware from the package's Makefile; return its ELF.

    Copy the library and its firmware kit into ``directory``, run the package Makefile's
    ``make pil`` there (as a firmware engineer would) and return ``firmware/fw_pil.elf``.
    """
    from .firmware import write_kit

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    for src in lib.files:
        shutil.copy2(src, d / src.name)
    write_kit(lib, "cortex-m4", d)
    proc = subprocess.run(["make", "-C", str(d), "pil"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"make pil failed:\n{proc.stdout}{proc.stderr}")
    return d / "firmware" / "fw_pil.elf"


class PilController:
    """The firmware under QEMU, driven like the host build.

    It has the API of :class:`~.sil.CInstance` (``init``/``step``),
    so that :func:`~.sil.closed_loop` drives it like the host build.
    """

    def __init__(self, elf: str | Path, lib: GeneratedLibrary, timeout: float = 30.0) -> None:
        self.elf = Path(elf)
        self.lib = lib
        self.timeout = timeout
        self.single = lib.config.precision == "single"
        self.proc: subprocess.Popen | None = None
        self.ticks = 0

    def _start(self) -> None:
        self.close()
        self.proc = subprocess.Popen(
            [*QEMU_CMD, str(self.elf)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
        )

    def _send(self, text: str) -> None:
        assert self.proc is not None and self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def init(self, enc, cmd0) -> int:
        """Boot the firmware and send the start counts and command; return 0."""
        self._start()
        self._send(" ".join(str(int(v)) for v in (*enc, *cmd0)))
        return 0

    def _torque(self, word: str) -> float:
        raw = int(word, 16)
        if self.single:
            return float(np.array([raw], dtype=np.uint32).view(np.float32)[0])
        return float(np.array([raw], dtype=np.uint64).view(np.float64)[0])

    def step(self, enc, point: Point | None = None) -> StepOutput:
        """Send one tick's counts (and command point); return the firmware's outputs."""
        assert self.proc is not None and self.proc.stdout is not None
        p, n = point, self.lib.config.n_axes
        words = [0] * (n + 2) if p is None else [1, *p.counts, p.end]
        self._send(" ".join(str(int(v)) for v in (*enc, *words)))
        line = self.proc.stdout.readline()
        if not line:
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise RuntimeError(f"the firmware under QEMU stopped at tick {self.ticks}: {err}")
        w = line.split()
        self.ticks += 1
        z = np.full(n, np.nan)
        return StepOutput(
            np.array([self._torque(w[k]) for k in range(n)]),
            z, z, z, np.zeros(self.lib.kernels.n_diag),
            int(w[n], 16), int(w[n + 1], 16), int(w[n + 2], 16),
        )  # fmt: skip

    def close(self) -> int | None:
        """End the run (``q``); return QEMU's exit code."""
        if self.proc is None:
            return None
        proc, self.proc = self.proc, None
        try:
            if proc.stdin:
                proc.stdin.write("q\n")
                proc.stdin.close()
            return proc.wait(timeout=self.timeout)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()
            return None
        finally:
            for f in (proc.stdout, proc.stderr):
                if f:
                    f.close()


@dataclass(frozen=True)
class PilResult:
    """Agreement of the emulated Cortex-M4 with the host single build, same closed loop."""

    ticks: int
    duration: float  # simulated time [s]
    load_angle_diff: float  # max |theta_a PIL - theta_a host single| [rad], both links
    torque_diff: float  # max |T PIL - T host single| [N m]
    track_err_final: float  # max |theta_a - last point| at the end of the PIL run [rad]
    faults: int  # OR of the faults words the firmware returned
    exit_code: int | None  # QEMU's (0: the firmware's exit(0) on "q")
    seconds: float  # wall-clock time of the PIL loop
    ns_per_tick: float
    loops: dict
    saturated_ticks: int = 0  # ticks of the host loop with a torque at its limit
    kernel_diff: float = 0.0  # max |T| of the M4 tick kernel vs the host's, same inputs [N m]
    kernel_ticks: int = 0  # ticks of that replay

    @property
    def comparable(self) -> bool:
        """Whether the two closed loops can agree.

        No torque at its limit (there, loops part on
        single encoder counts, the host's own single and double loops as much).
        """
        return self.saturated_ticks == 0

    @property
    def passed(self) -> bool:
        """Whether the PIL run passed.

        Load angles within :data:`LOAD_ANGLE_LIMIT` (or, for a loop at its torque limit,
        the M4 tick kernel within :data:`KERNEL_LIMIT` of the host's), no fault, clean exit.
        """
        ok = (
            self.load_angle_diff <= LOAD_ANGLE_LIMIT
            if self.comparable
            else self.kernel_diff <= KERNEL_LIMIT
        )
        return bool(ok and self.faults == 0 and self.exit_code == 0)

    def line(self) -> str:
        """Return the one-line summary of the run."""
        out = (
            f"PIL (qemu-system-arm mps2-an386, {self.ticks} ticks = {self.duration:g} s of the "
            f"nominal move): max |load angle PIL - host single| {self.load_angle_diff:.2e} rad,"
            f" max |dT| {self.torque_diff:.2e} N m, final tracking error "
            f"{self.track_err_final:.2e} rad, faults {self.faults}, {self.seconds:.1f} s wall"
        )
        if not self.comparable:
            out += (
                f"; the loop reaches its torque limit in {self.saturated_ticks} ticks, where "
                "two closed loops part on single encoder counts (not gated): instead the M4 "
                f"tick kernel on the host loop's inputs ({self.kernel_ticks} ticks) is "
                f"{self.kernel_diff:.2e} N m from the host's (limit {KERNEL_LIMIT:g})"
            )
        return out


def host_and_pil_loops(lib, elf: Path, plant, x0, pts, kw: dict, workdir: Path):
    """Run the same closed loop with the host single build and with the firmware under qemu.

    Parameters
    ----------
    lib
        The single-precision library the firmware ``elf`` was built from.
    elf
        The PIL firmware image (:func:`build_pil`).
    plant, x0, pts, kw
        The loop of :func:`.sil.closed_loop` (plant tick, start state, 2 ms points, options).
    workdir
        Scratch folder (the host build goes into ``host/``).

    Returns
    -------
    tuple
        ``(host, ref, run, exit_code, seconds)``: the host :class:`.sil.CLibrary`, the host
        loop, the PIL loop, the emulator's exit code and the PIL loop's wall time [s].
    """
    (workdir / "host").mkdir(parents=True, exist_ok=True)
    host = CLibrary(compile_library(lib, workdir / "host" / "libsf_host.so"), lib)
    ref = closed_loop(host.new(), plant, x0, pts, **kw)
    ctrl = PilController(elf, lib)
    t0 = time.perf_counter()
    try:
        run = closed_loop(ctrl, plant, x0, pts, **kw)
    finally:
        code = ctrl.close()
    return host, ref, run, code, time.perf_counter() - t0


def run_pil(
    lib: GeneratedLibrary,
    ps,
    workdir: str | Path,
    *,
    duration: float = 0.6,
    move: float = 0.6,
    elf: str | Path | None = None,
    friction: tuple | None = None,
) -> PilResult:
    """Run the nominal move on the emulated M4 and the host single build.

    Run the Sec. 3.5 nominal move in closed loop on the emulated M4 and on the host single
    build and compare them.

    ``move``: how long the command runs (:func:`~.verify.weld_points`, the 40 mm line in
    0.4 s then held); ``duration``: how much of it is simulated (``duration < move``: a
    slice from the start, for a short CI run; the full move is ``duration = move = 0.6``).
    ``elf``: a firmware image built before (default: :func:`build_pil` of ``lib``).
    ``friction``: the ``(L, U)`` LuGre parameters the library compensates; the plant's motors
    then have that friction (as in :func:`~.verify.sil_friction`): compensating friction a
    plant does not have drives the loop to its torque limit, where the two loops part on
    single encoder counts.
    """
    from .verify import TS, _loop_setup, weld_points

    if lib.config.precision != "single":
        raise ValueError("PIL compares with the host single-precision build: precision='single'")
    why = pil_unavailable()
    if why:
        raise RuntimeError(why)
    w = Path(workdir)
    elf = build_pil(lib, w / "pil") if elf is None else Path(elf)
    pts0 = weld_points(ps, move)
    plant_ps, fric = ps, None
    if friction is not None and any(f is not None for f in friction):
        plant_ps = ps.replace(
            **{f"friction_{k}": f for k, f in zip("LU", friction, strict=True) if f is not None}
        )
        fric = "lugre"
    ptick = plant_tick_function(plant_ps, TS, friction=fric)
    x0, pts, kw = _loop_setup(lib, plant_ps, pts0)
    n_sub = lib.config.interp.n
    K = int(round(duration / (n_sub * TS))) + 1
    pts = pts[: min(K, len(pts))]
    host, ref, run, code, secs = host_and_pil_loops(lib, elf, ptick, x0, pts, kw, w)
    la = float(np.max(np.abs(run.x[:, [2, 6]] - ref.x[:, [2, 6]])))
    lim = np.array(lib.config.torque_limit)
    sat = int(np.sum(np.any(np.abs(ref.torque) >= lim * (1 - 1e-6), axis=1)))
    kdiff, kt = 0.0, 0
    if sat:
        kdiff, kt = _kernel_replay_diff(lib, host, ptick, x0, pts, kw, w / "replay")
    return PilResult(
        saturated_ticks=sat,
        kernel_diff=kdiff,
        kernel_ticks=kt,
        ticks=len(run.torque),
        duration=len(run.torque) * TS,
        load_angle_diff=la,
        torque_diff=float(np.max(np.abs(run.torque - ref.torque))),
        track_err_final=float(np.max(np.abs(run.x[-1, [2, 6]] - pts[-1]))),
        faults=int(np.bitwise_or.reduce(run.faults)) if len(run.faults) else 0,
        exit_code=code,
        seconds=secs,
        ns_per_tick=secs / max(1, len(run.torque)) * 1e9,
        loops={"pil": run, "host-single": ref},
    )


def _kernel_replay_diff(lib, host, ptick, x0, pts, kw, work: Path, ticks: int = 400):
    """Compare the M4 tick kernel with the host single one on recorded inputs.

    The M4 tick kernel (qemu-arm) against the host single one on the inputs of the first
    ``ticks`` ticks of the loop (recorded by the Python twin in the same closed loop).
    """
    from . import bench
    from .sil import ReferenceController

    twin = ReferenceController(lib, record=True)
    n_sub = lib.config.interp.n
    k = min(len(pts), ticks // n_sub + 2)
    closed_loop(twin, ptick, x0, pts[:k], **kw)
    trace = twin.trace[:ticks]
    m4 = bench.m4_tick_replay(lib, trace, work)
    tick = host.kernel("tick")
    h = np.array([tick(*a)[1] for a in trace])
    return float(np.max(np.abs(m4 - h))), len(trace)


def check_pil_args(pil: bool, target: str, precision: str) -> bool:
    """Validate ``codegen --pil``; return ``pil``.

    The emulated M4 runs the single-precision M4 build, and under ``CI=true`` the tools must
    be there.
    """
    from ..models.errors import InputError

    if not pil:
        return False
    if target != "cortex-m4" or precision != "single":
        raise InputError(
            f"--pil runs the Cortex-M4 single-precision build (got --target {target}, "
            f"precision {precision})",
            field="--pil",
            hint="add --target cortex-m4 (single precision is its default)",
        )
    why = pil_unavailable()
    if why and ci_required():
        raise InputError(
            f"--pil under CI=true, but {why}",
            field="--pil",
            hint="install qemu-system-arm and gcc-arm-none-eabi (.ci/run does)",
        )
    return True


def ci_required() -> bool:
    """Under ``CI=true`` PIL must run (a missing tool is an error, not a skip)."""
    return os.environ.get("CI", "").lower() == "true"
