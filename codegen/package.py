"""A firmware-ready package of the controller library.

C files, README, Makefile, CMake snippet,
verification report with figures (what ``servoforge codegen`` writes).

:func:`build_package` does all the work into a directory it is given (the CLI gives it the
temporary directory of a result set, see :mod:`servoforge.models.outdir`); compilers run in a
scratch directory, so only the deliverables end up in the package.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..models.jsonio import dumps
from ..models.paramset import ParameterSet
from . import bench, firmware
from .library import (
    CORTEX_M4_FLAGS,
    KERNEL_EXTRA_FLAGS,
    SINGLE_KERNEL_FLAGS,
    STRICT_API_FLAGS,
    GeneratedLibrary,
    compile_library,
    find_compiler,
    servoforge_version,
)
from .verify import TABLE_HEADER, TS, SilCase, library_for, sil_case, sil_friction

__all__ = ["PackageResult", "build_package"]

LIB_FILES = ("sf_ctrl.c", "sf_ctrl.h", "sf_kernels.c", "sf_kernels.h", "sf_params.h")


@dataclass
class PackageResult:
    """What was built and measured (also written to ``verification.json``)."""

    files: list[str] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    summary: list[str] = field(default_factory=list)


def _plot(res, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")  # headless; set here, before pyplot
    import matplotlib.pyplot as plt

    d, pyd, s = res.loops["double"], res.loops["py-double"], res.loops["single"]
    t = d.t
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for k, (lab, c) in enumerate((("L", "C0"), ("U", "C1"))):
        ax[0].plot(t, d.torque[:, k], c, label=f"T_ref{lab} C double")
        ax[0].plot(t, pyd.torque[:, k], "k:", lw=1)
        ax[1].semilogy(
            t, np.abs(s.torque[:, k] - d.torque[:, k]) + 1e-12, c, lw=0.8,
            label=f"{lab}: |single loop - double loop|",
        )  # fmt: skip
        ax[1].semilogy(t, np.abs(d.torque[:, k] - pyd.torque[:, k]) + 1e-18, c + "--", lw=0.8,
                       label=f"{lab}: |C double - Python| (+1e-18: 0 shows at 1e-18)")  # fmt: skip
        ax[2].plot(t, d.x[1:, 2 + 4 * k], c, label=f"theta_a{lab} (double loop)")
        ax[2].plot(t, d.theta_aref[:, k], c + "--", lw=0.8, label=f"theta_a{lab}ref")
        ax[2].plot(t, s.x[1:, 2 + 4 * k], "k:", lw=1)
    ax[0].set_ylabel("torque [N m]")
    ax[0].legend(fontsize=7, loc="upper right")
    ax[0].set_title(title + " (dotted: Python twin)", fontsize=9)
    ax[1].set_ylabel("torque error [N m]")
    ax[1].legend(fontsize=7, loc="upper right")
    ax[2].set_ylabel("load angle [rad]")
    ax[2].set_xlabel("t [s]")
    ax[2].legend(fontsize=7, loc="lower right")
    ax[2].set_title("dotted: single-precision loop", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _struct_size(lib: GeneratedLibrary, scratch: Path) -> int:
    so = compile_library(lib, scratch / "libsize.so")
    dll = ctypes.CDLL(str(so))
    f = getattr(dll, f"{lib.config.prefix}_ctrl_size")
    f.restype = ctypes.c_size_t
    return int(f())


def _kernel_flags(precision: str) -> str:
    return " ".join(KERNEL_EXTRA_FLAGS + (SINGLE_KERNEL_FLAGS if precision == "single" else ()))


_KIT_FILES = (
    ("`toolchain-arm-none-eabi.cmake`", "CMake toolchain file (arm-none-eabi-gcc + newlib)"),
    ("`firmware/startup.c`, `firmware/cortex_m4.ld`",
     "start-up (FPU on, `.data` copy, `.bss` zero), vector table; linker script"),
    ("`firmware/main.c`, `firmware/board.h`",
     "the servo interrupt (SysTick) calling `sf_ctrl_step`; the board hooks it needs"),
    ("`firmware/board_stub.c`, `firmware/board_pil.c`",
     "placeholder board (your registers); semihosting board for processor-in-the-loop"),
    ("`firmware/CMakeLists.txt`", "the firmware example with CMake"),
)  # fmt: skip


def _kit_files(target: str) -> str:
    if target != "cortex-m4":
        return ""
    return "".join(f"\n| {f} | {w} |" for f, w in _KIT_FILES)


_FLAGS_TEXT = (
    "Verified at `-O2 -ffp-contract=off`; `make OPT=-O3` or `OPT=-Os` build under the same "
    "strict warnings (tested), and a build with `-ffast-math`, `-Ofast` or "
    "`-ffinite-math-only` stops with an `#error`: they let the compiler drop the NaN/Inf "
    "checks."
)


def _build_text(cfg, target: str) -> str:
    if target != "cortex-m4":
        return (
            "`make` builds `libsf_ctrl.a` with the host `gcc` (`make CC=clang`, or "
            '`make CROSS=arm-none-eabi- ARCH="' + " ".join(firmware.M4_ARCH) + '"` for '
            "a cross build; generate with `--target cortex-m4` for the firmware kit). CMake: "
            "`include(sf_ctrl.cmake)` and `target_link_libraries(app PRIVATE sf_ctrl)`. "
            + _FLAGS_TEXT
        )
    return (
        "Plain `make` builds `libsf_ctrl.a` for the Cortex-M4F with the toolchain set in the "
        "Makefile (`CROSS = arm-none-eabi-`; another one: `make CROSS=/path/to/arm-none-eabi-`"
        "). `make firmware` links the example `firmware/fw.elf`, `make pil` the "
        "processor-in-the-loop build `firmware/fw_pil.elf` (run it with `qemu-system-arm -M "
        "mps2-an386 -cpu cortex-m4 -nographic -monitor none -serial none -semihosting-config "
        "enable=on,target=native -kernel firmware/fw_pil.elf`, protocol in `board_pil.c`). "
        "CMake: `cmake -S firmware -B build && cmake --build build` (uses "
        "`toolchain-arm-none-eabi.cmake`); in your project `include(sf_ctrl.cmake)` and "
        "`target_link_libraries(fw PRIVATE sf_ctrl)`: the snippet links libm by name, which "
        "the cross compiler resolves to newlib's libm of its multilib. The library and the "
        "example are compiled with `-fstack-usage` (`*.su` files next to the objects). "
        + _FLAGS_TEXT
    )


def _firmware_text(m: dict, Ts: float) -> str:
    fw = m.get("firmware")
    if not fw:
        return "## Firmware example\nNot built here (" + m.get("firmware_note", "") + ").\n"
    lo = fw["library_objects"]
    e = fw["fw_elf"]
    lines = [
        "## Memory and stack (Cortex-M4F, arm-none-eabi-gcc -O2)",
        f"- library objects: `sf_ctrl.o` .text {lo['ctrl']['text']} B, `sf_kernels.o` .text "
        f"{lo['kernels']['text']} B; .data {lo['ctrl']['data'] + lo['kernels']['data']} B, "
        f".bss {lo['ctrl']['bss'] + lo['kernels']['bss']} B (no static data: all memory is "
        "the `sf_ctrl` struct you place)",
        f"- firmware example `fw.elf` (start-up, vector table, ISR, stub board, library, "
        f"newlib's libm): .text {e['text']} B, .data {e['data']} B, .bss {e['bss']} B (the "
        f"`sf_ctrl` instance is static in `main.c`)"
        + (
            f"; the CMake build gives .text {fw['cmake_fw_elf']['text']} B"
            if "cmake_fw_elf" in fw
            else f"; CMake: {fw.get('cmake')}"
        ),
        "- stack per entry point, worst case (frames from `-fstack-usage`, and from the "
        "disassembly for newlib's precompiled libm; the deepest chain named):",
        *["  " + ln for ln in fw["stack_lines"]],
        *_isr_lines(m, Ts),
    ]
    return "\n".join(lines) + "\n"


def _isr_lines(m: dict, Ts: float) -> list[str]:
    fw = m.get("firmware", {})
    out = []
    if "isr_stack" in fw:
        s = fw["isr_stack"]
        out.append(
            f"- servo interrupt stack: {s['total']} B = {s['exception_entry']} B exception "
            f"entry (basic + FPU frame) + {s['handler']} B handler chain; the linker script "
            f"reserves {firmware.MIN_STACK} B"
        )
    c = m.get("cortex_m4")
    if c:
        budget = Ts * bench.M4_CLOCK_HZ
        isr = c["cycles"] + firmware.ISR_ENTRY_CYCLES
        out.append(
            f"- servo interrupt time budget: {budget:.0f} cycles per {Ts * 1e6:g} us tick at "
            f"168 MHz; `sf_ctrl_step` ~{c['cycles']:.0f} cycles + "
            f"{firmware.ISR_ENTRY_CYCLES} cycles exception entry/return = "
            f"{100 * isr / budget:.1f} % of the tick (plus the board's I/O); "
            f"{budget - isr:.0f} cycles left for the current loops and communication"
        )
    return out


def _readme(lib: GeneratedLibrary, m: dict, target: str) -> str:
    cfg = lib.config
    real = cfg.real
    diag = "\n".join(f"| {j} | `SF_DIAG_{n.upper()}` | {n} |" for j, n in enumerate(lib.diag_names))
    t = m.get("timing", {})
    m4 = m.get("cortex_m4", {})
    timing = [f"- host (gcc -O2, this machine): {t.get('host_ns_per_step', float('nan')):.0f} ns "
              f"per step; {t.get('callgrind_instructions', float('nan')):.0f} x86-64 "
              "instructions per step (callgrind)"]  # fmt: skip
    if m4:
        timing.append(
            f"- Cortex-M4F (arm-none-eabi-gcc -O2): {m4['instructions']:.0f} instructions and "
            f"about {m4['cycles']:.0f} cycles per step (qemu-arm count, cycle model in "
            f"servoforge.codegen.bench) = {100 * m4['budget_fraction']:.1f} % of the "
            f"{cfg.interp.Ts * 1e6:g} us tick at 168 MHz; .text {m4['text']} B, .data "
            f"{m4['data']} B, .bss {m4['bss']} B"
        )
    else:
        timing.append("- Cortex-M4F: not measured here (" + m.get("m4_note", "") + ")")
    sil = m.get("sil", {})
    return f"""# Servo-rate controller library (generated by servoforge {servoforge_version()})

Interpolator (thesis ch. 2) + Model Following Controller (ch. 3){
        " + LuGre friction compensation" if m.get("friction") else ""
    } of `{m["params"]}`, {cfg.precision} precision (`sf_real` = `{real}`), built for
`{target}`. All constants are in `sf_params.h` (with their provenance at its top).

## Files
| file | what |
|---|---|
| `sf_ctrl.h`, `sf_ctrl.c` | the API (init, reset, step), point protocol, safety |
| `sf_kernels.h`, `sf_kernels.c` | numeric kernels generated by CasADi from the Python design |
| `sf_params.h` | constants: rates, resolutions, limits, memory sizes, diagnostics indices |
| `sf_sil_main.c` | replay driver used for the sanitizer run (not needed in firmware) |
| `Makefile`, `sf_ctrl.cmake` | build `libsf_ctrl.a` / a CMake target |{_kit_files(target)}
| `verification.md`, `verification.json`, `sil.png` | how the numbers were verified |

## API
```c
#include "sf_ctrl.h"
static sf_ctrl ctrl;                 /* all memory of one controller: {m["struct_bytes"]} bytes */
sf_ctrl_init(&ctrl, enc, cmd0);      /* bumpless: FF model and observers at the measured angles */
/* every {cfg.interp.Ts * 1e6:g} us (the servo interrupt): */
sf_output out;
uint32_t faults = sf_ctrl_step(&ctrl, enc, new_point_or_NULL, &out);
apply_torque(out.torque[0], out.torque[1]);   /* N m, motor side, saturated */
```
- Axis order everywhere: `[0]` = link L (joint 1), `[1]` = link U (joint 2). SI units.
- `enc[2]`: motor encoder counts (`int32_t`, may wrap around: only differences modulo 2^32
  are used). Resolution `SF_RAD_PER_COUNT_M_L/U` rad per count.
- Command points: `sf_point {{counts[2], rest[2], end}}` in link-side counts of
  `SF_RAD_PER_COUNT_CMD_L/U` rad, one every `SF_N_SUB` = {cfg.interp.n} ticks ({
        cfg.interp.Tsu * 1e3:g} ms). Pass point k+1 with the tick that starts segment k (any
  tick of the period before works; it is used at the next segment boundary). The output
  passes through each point 2 command periods later (the interpolator's constant delay).
- Underrun (no point at a segment boundary while moving): the command comes to rest on the
  last point (`SF_FL_UNDERRUN`, no jump); the next point after rest restarts the stream.
- `end = 1` on the last point: the command comes to rest on it.
- A point more than `SF_MAX_CMD_STEP_*` counts from the previous one is refused
  (`SF_FL_CMD_JUMP`); a second point within one period is refused (`SF_FL_OVERRUN`).
- Faults (latched until `sf_ctrl_reset`): a NaN/Inf in the controller (`SF_FAULT_NONFINITE`)
  or an encoder step above `SF_MAX_ENC_STEP` counts per tick (`SF_FAULT_ENC_JUMP`). While a
  fault is set the output is the configured safe action: `SF_SAFE_ACTION_HOLD` =
  {1 if cfg.safe_action == "hold" else 0} ({
        "hold the last torque and set SF_ST_BRAKE: engage the brake"
        if cfg.safe_action == "hold"
        else "zero torque: a gravity-loaded arm falls unless its brake holds"
    }). Never a NaN torque.
- Torques are saturated at `SF_TORQUE_MAX_L/U` ({cfg.torque_limit[0]:g}, {
        cfg.torque_limit[1]:g} N m; `SF_ST_SAT_L/U`); the controller itself limits its torque
  and feeds its observers the limited torque, so they do not wind up.{
        " The LuGre compensation is added after the controller's own limit, so the API "
        "layer's saturation acts on the sum; the observers see the controller's part."
        if m.get("friction")
        else ""
    }
- No heap, no mutable static or global data; re-entrant: several `sf_ctrl` may run side by
  side. Memory per instance: `sizeof(sf_ctrl)` = {m["struct_bytes"]} bytes on the host build.

### Diagnostics (`out.diag[SF_DIAG_*]`)
| index | macro | quantity (SI) |
|---|---|---|
{diag}

## Build
Exact flags (every file; the API layer needs no suppression):
`{" ".join(STRICT_API_FLAGS)}`; `sf_kernels.c` adds `{_kernel_flags(cfg.precision)}`
(`-Wno-unused-parameter`: CasADi's fixed kernel signature{
        "; `-freciprocal-math`: divisions by constants as multiplications, saves the M4F's "
        "14-cycle vdiv.f32, <= 1 ulp"
        if cfg.precision == "single"
        else ""
    }). Cortex-M4F: `{" ".join(CORTEX_M4_FLAGS)}`. Do not
use `-ffast-math` (the NaN/Inf checks need IEEE arithmetic). `-ffp-contract=off` (no fused
multiply-add; GCC's default under `-std=c99`, explicit for other compilers) keeps the target's
rounding that of the verified host build.
{_build_text(cfg, target)}

{_firmware_text(m, cfg.interp.Ts) if target == "cortex-m4" else ""}
## Measured timing
{chr(10).join(timing)}

## How the numbers were verified
{sil.get("text", "see verification.md")}
"""


def build_package(
    ps: ParameterSet,
    out: Path,
    *,
    precision: str = "double",
    target: str = "host",
    friction: tuple | None = None,
    safe_action: str = "zero",
    provenance: tuple[str, ...] = (),
    verify: bool = True,
    pil: bool = False,
    m4_parts: bool = False,
    progress: Callable[[str], None] = lambda s: None,
) -> PackageResult:
    """Generate, build and verify the library; write the package into ``out``.

    ``target="cortex-m4"`` adds the firmware kit (built here as shipped: ``make``, ``make
    firmware``, CMake; sizes and stack); ``pil``: run the nominal move in
    closed loop on the emulated M4 (:mod:`.pil`; skipped with the reason if QEMU or the
    cross compiler is missing, an error under ``CI=true``); ``m4_parts``: also the M4F cycles
    per part of the tick (:func:`.bench.m4_tick_parts`, ~10 s more).

    Parameters
    ----------
    ps
        The parameter set of the design and the plant (``[drive_*]`` needed).
    out
        Existing directory the package is written into.
    precision
        ``"double"`` or ``"single"``.
    target
        ``"host"`` or ``"cortex-m4"``.
    friction
        Optional ``(LuGreParams | None, LuGreParams | None)`` of the L/U motors: the library's
        model-based friction compensation, and a SIL with that friction in the plant.
    safe_action
        ``"zero"`` or ``"hold"`` (see :class:`~.library.LibraryConfig`).
    provenance
        Lines written at the top of the parameters header.
    verify
        False: no SIL (``--no-verify``).
    pil
        Run the processor-in-the-loop move.
    m4_parts
        Also count the M4F cycles per part of the tick.
    progress
        Called with a short message before each stage.

    Returns
    -------
    PackageResult
        The files written, the metrics (as in ``verification.json``) and summary lines.
    """
    res = PackageResult()
    m = res.metrics
    m["params"] = ps.name
    m["precision"] = precision
    m["target"] = target
    m["friction"] = friction is not None and any(f is not None for f in friction)
    scratch = Path(tempfile.mkdtemp(prefix="sf_codegen_"))
    try:
        progress("design MFC and generate C")
        lib = library_for(
            ps, scratch / "lib", precision=precision, safe_action=safe_action,
            provenance=provenance, friction=friction,
        )  # fmt: skip
        progress("compile (gcc strict)")
        m["struct_bytes"] = _struct_size(lib, scratch)
        for cc in ("gcc", "clang"):
            if find_compiler(cc):
                compile_library(lib, scratch / f"obj_{cc}", compiler=cc, kind="objects")
                m.setdefault("compiled_with", []).append(cc)
        if verify:
            progress("SIL: closed loop with the nonlinear plant, C vs Python (double + single)")
            r = sil_case(SilCase("nominal", preset=ps.name), scratch / "sil", ps=ps)
            m["sil_nominal"] = {
                k: getattr(r, k)
                for k in (
                    "ticks", "T_max", "double_rel", "double_abs", "single_abs", "single_tick_abs",
                    "single_rel_of_max", "load_angle_diff", "track_err_final", "saturated_ticks",
                    "torque_noise_rest",
                )
            }  # fmt: skip
            _plot(r, out / "sil.png", f"{ps.name}: nominal move, C in closed loop")
            lines = [TABLE_HEADER, r.row()]
            if m["friction"]:
                progress("SIL with LuGre friction in the plant, with/without compensation")
                fr = sil_friction(scratch / "fr", friction, ps=ps)
                m["friction_sil"] = {
                    "rms_without": fr.rms_without,
                    "rms_with": fr.rms_with,
                    "double_rel": fr.double_rel,
                }
            text = (
                "Closed loop with the nonlinear plant (servoforge.models.plant, RK4 at 4 "
                "substeps per tick, encoder quantization from [drive_*], one-tick computation "
                "delay) on the spot-welding line of servoforge.design.mfc_sim (40 mm of the "
                "tip in 0.4 s), given to the library as 2 ms joint points and interpolated by "
                "the library itself. The double build is compared tick by tick with the "
                "Python twin (the same kernel Functions evaluated by CasADi in Python, the "
                "same protocol logic) on the same encoder counts; the single build runs its "
                "own loop and is compared with the double loop.\n\n" + "\n".join(lines)
            )
            m["sil"] = {"text": text}
        progress("timing (host C loop, callgrind)")
        m["timing"] = {"host_ns_per_step": bench.host_ns_per_step(lib, scratch / "bench")}
        if find_compiler("valgrind"):
            m["timing"]["callgrind_instructions"] = bench.callgrind_instructions(
                lib, scratch / "bench"
            )
        if target == "cortex-m4":
            if find_compiler("arm-none-eabi-gcc") and find_compiler("qemu-arm"):
                progress("Cortex-M4F cross build, size and qemu instruction count")
                sizes = bench.m4_sizes(lib, scratch / "m4")
                cnt = bench.m4_count(lib, scratch / "m4", steps=16)
                m["cortex_m4"] = {
                    "text": sum(v["text"] for v in sizes.values()),
                    "data": sum(v["data"] for v in sizes.values()),
                    "bss": sum(v["bss"] for v in sizes.values()),
                    "objects": sizes,
                    "instructions": cnt.instructions,
                    "cycles": cnt.cycles,
                    "budget_fraction": cnt.budget_fraction,
                    "libm_calls": cnt.calls_to_libm,
                    "soft_double_calls": cnt.soft_double_calls,
                    "compensation": bool(m["friction"]),
                }
                if m4_parts and lib.controller.step_rel is not None:
                    progress("Cortex-M4F cycles per part of the tick")
                    m["cortex_m4"]["parts"] = bench.m4_tick_parts(
                        lib, scratch / "parts", friction=_friction_comp(friction)
                    )
            else:
                m["m4_note"] = "arm-none-eabi-gcc or qemu-arm not installed"
            if find_compiler("arm-none-eabi-gcc") and find_compiler("make"):
                progress("firmware kit as shipped: make, make firmware, CMake")
                m["firmware"] = firmware.build_kit(lib, scratch / "kit")
            else:
                m["firmware_note"] = "arm-none-eabi-gcc or make not installed"
        if pil:
            m["pil"] = _pil(lib, ps, scratch / "pil", progress, friction)
        for name in LIB_FILES + ("sf_sil_main.c",):
            shutil.copy2(lib.directory / name, out / name)
        firmware.write_kit(lib, target, out)
        (out / "README.md").write_text(_readme(lib, m, target), encoding="utf-8")
        (out / "verification.json").write_text(dumps(m, indent=1) + "\n", encoding="utf-8")
        (out / "verification.md").write_text(_verification_md(m), encoding="utf-8")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    res.files = sorted(p.name for p in out.iterdir())
    res.summary = _summary(m)
    return res


def _friction_comp(friction):
    if friction is None or all(f is None for f in friction):
        return None
    from ..design.friction_comp import FrictionCompensation

    return FrictionCompensation(tuple(friction), TS)


def _pil(lib: GeneratedLibrary, ps: ParameterSet, work: Path, progress, friction=None) -> dict:
    from . import pil

    why = pil.pil_unavailable()
    if why:
        if pil.ci_required():
            raise RuntimeError(f"--pil under CI=true: {why}")
        progress(f"PIL skipped: {why}")
        return {"skipped": why}
    progress("PIL: nominal move, firmware under qemu-system-arm mps2-an386 vs host single")
    r = pil.run_pil(lib, ps, work, friction=friction)
    out = {
        k: getattr(r, k)
        for k in ("ticks", "duration", "load_angle_diff", "torque_diff", "track_err_final",
                  "faults", "exit_code", "seconds", "ns_per_tick")
    }  # fmt: skip
    out["line"] = r.line()
    out["limit_load_angle"] = pil.LOAD_ANGLE_LIMIT
    out["comparable"] = r.comparable
    out["saturated_ticks"] = r.saturated_ticks
    out["kernel_diff"] = r.kernel_diff
    out["passed"] = r.passed
    return out


def _verification_md(m: dict) -> str:
    lines = [f"# Verification of the generated controller ({m['params']}, {m['precision']})", ""]
    if "sil" in m:
        lines += [m["sil"]["text"], "", "![SIL](sil.png)", ""]
    if "friction_sil" in m:
        f = m["friction_sil"]
        lines += [
            "## LuGre friction compensation",
            "Plant with the LuGre friction of the given files on the motors; RMS of (load "
            "angle - FF model's load angle) [rad], L/U: without "
            f"{f['rms_without'][0]:.3g}/{f['rms_without'][1]:.3g}, with "
            f"{f['rms_with'][0]:.3g}/{f['rms_with'][1]:.3g}; C vs Python (double) "
            f"{f['double_rel']:.1e} relative.",
            "",
        ]
    t = m.get("timing", {})
    lines += ["## Timing", f"- host: {t.get('host_ns_per_step', float('nan')):.0f} ns/step"]
    if "callgrind_instructions" in t:
        lines.append(f"- callgrind: {t['callgrind_instructions']:.0f} instructions/step")
    if "cortex_m4" in m:
        c = m["cortex_m4"]
        what = (
            "the whole tick with the LuGre compensation"
            if c.get("compensation")
            else ("the whole tick")
        )
        lines.append(
            f"- Cortex-M4F ({what}): ~{c['cycles']:.0f} cycles per step = "
            f"{100 * c['budget_fraction']:.1f} % of 125 us at 168 MHz "
            f"({c['instructions']:.0f} instructions; qemu-arm count, cycle model of "
            f"servoforge.codegen.bench); .text {c['text']} B, .data {c['data']} B, .bss "
            f"{c['bss']} B; {c['libm_calls']:.0f} libm calls, {c['soft_double_calls']:.0f} "
            "soft-double calls per step"
        )
        if "parts" in c:
            lines.append(
                "- cycles per part (each part generated as its own kernel; they share "
                "subexpressions in the tick): "
                + ", ".join(f"{k} {v:.0f}" for k, v in c["parts"].items())
                + f"; API layer and the rest ~{c['cycles'] - sum(c['parts'].values()):.0f}"
            )
    lines.append(f"- compiled strictly with: {', '.join(m.get('compiled_with', []))}")
    if m["target"] == "cortex-m4":
        lines += ["", _firmware_text(m, TS).rstrip()]
    if "pil" in m:
        p = m["pil"]
        lines += ["", "## Processor-in-the-loop (emulated Cortex-M4)"]
        if "skipped" in p:
            lines.append(f"Skipped: {p['skipped']}.")
        else:
            lines.append(
                "The firmware example (`make pil`: start-up, SysTick interrupt, semihosting "
                "board) boots in `qemu-system-arm -M mps2-an386` and runs the nominal move in "
                "lock-step with the host plant (one line in, one line out per tick); the host "
                "single-precision build runs the same loop. Both with `-ffp-contract=off`; the "
                "C libraries differ (newlib's `sinf`/`cosf`/`expf` on the target, glibc's on "
                f"the host). {p['line']}: " + ("passed." if p["passed"] else "FAILED.")
            )
    return "\n".join(lines) + "\n"


def _summary(m: dict) -> list[str]:
    out = [f"controller library for {m['params']} ({m['precision']}, {m['target']})"]
    if "sil_nominal" in m:
        s = m["sil_nominal"]
        out.append(
            f"SIL nominal: double C vs Python {s['double_rel']:.1e} rel; single one-tick |dT| "
            f"{s['single_tick_abs']:.1e} N m; single vs double load angle "
            f"{s['load_angle_diff']:.1e} rad"
        )
    t = m.get("timing", {})
    out.append(f"host: {t.get('host_ns_per_step', float('nan')):.0f} ns/step")
    if "cortex_m4" in m:
        c = m["cortex_m4"]
        out.append(
            f"Cortex-M4F: .text {c['text']} B, {c['instructions']:.0f} instr/step, "
            f"{100 * c['budget_fraction']:.1f} % of the tick at 168 MHz"
        )
    return out
