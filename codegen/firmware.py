"""The firmware kit of a controller package, its builds, sizes and stack use.

Makefile, CMake snippet and toolchain file, and a
minimal Cortex-M4F firmware example (start-up, vector table, linker script, SysTick servo
interrupt) that links against the library as shipped; its builds, sizes and stack use.

The texts are templates in ``codegen/c_templates/`` (``Makefile.in``, ``lib.cmake.in``,
``toolchain-arm-none-eabi.cmake.in``, ``fw_*.in``) rendered by
:func:`servoforge.codegen.templating.render`.

Stack use
---------
:func:`stack_report` combines GCC's ``-fstack-usage`` (the frame of every function of the
library, the start-up and the example) with a static call-graph walk over the linked ELF's
disassembly, which also covers what ``-fstack-usage`` cannot see: the precompiled newlib
(``sinf``/``cosf`` and their argument reduction ``__kernel_rem_pio2f``, ``expf`` and its
``errno`` wrapper). A frame there is what the prologue reserves (``push``/``vpush``/``sub sp``);
the worst case of an entry point is its frame plus the deepest callee chain. The servo
interrupt adds the exception entry: 8 words of basic frame plus 18 of FPU context (lazy
stacking reserves them) and the alignment word, 108 B.
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from .bench import register_count
from .library import (
    CORTEX_M4_FLAGS,
    KERNEL_EXTRA_FLAGS,
    SINGLE_KERNEL_FLAGS,
    STRICT_API_FLAGS,
    GeneratedLibrary,
    servoforge_version,
)
from .templating import render

__all__ = [
    "M4_ARCH",
    "ISR_ENTRY_STACK",
    "makefile",
    "cmake_snippet",
    "firmware_files",
    "StackReport",
    "stack_report",
    "elf_sizes",
]

#: Architecture flags of the Cortex-M4F build (without the optimisation level).
M4_ARCH: tuple[str, ...] = tuple(f for f in CORTEX_M4_FLAGS if not f.startswith("-O"))
#: Bytes the Cortex-M4F pushes on exception entry with an active FPU context: 8 words basic
#: frame + 16 S registers + FPSCR + reserved word (ARMv7-M ARM B1.5.7), + 4 B alignment.
ISR_ENTRY_STACK = 4 * (8 + 18) + 4
#: Cycles of the exception itself (Cortex-M4 TRM 3.3: 12 cycles entry latency, 10 return),
#: plus 18 for the lazily stacked FPU context (18 words; main has used the FPU in init).
ISR_ENTRY_CYCLES = 12 + 10 + 18
#: Stack and heap the linker script reserves (checked against RAM at link time).
MIN_STACK = 0x1000
MIN_HEAP = 0x2000


def _kernel_flags(precision: str) -> tuple[str, ...]:
    return KERNEL_EXTRA_FLAGS + (SINGLE_KERNEL_FLAGS if precision == "single" else ())


def _values(lib: GeneratedLibrary) -> dict[str, object]:
    cfg = lib.config
    single = cfg.precision == "single"
    return dict(
        version=servoforge_version(),
        prefix=cfg.prefix,
        api_flags=" ".join(STRICT_API_FLAGS),
        kernel_flags=" ".join(_kernel_flags(cfg.precision)),
        kernel_flags_list=";".join(_kernel_flags(cfg.precision)),
        m4_arch=" ".join(M4_ARCH),
        tick_hz=int(round(1.0 / cfg.interp.Ts)),
        real=cfg.real,
        bits_type="uint32_t" if single else "uint64_t",
        write_bits=(
            "s = board_hex(s, bits);"
            if single
            else "s = board_hex(s, (uint32_t)(bits >> 32));\n"
            "    s = board_hex(s - 1, (uint32_t)bits);"
        ),
        min_stack=f"0x{MIN_STACK:x}",
        min_heap=f"0x{MIN_HEAP:x}",
    )


def makefile(lib: GeneratedLibrary, target: str) -> str:
    """Return the package's Makefile: the library, and for ``cortex-m4`` the firmware example."""
    v = _values(lib)
    m4 = target == "cortex-m4"
    v.update(
        cross="arm-none-eabi-" if m4 else "",
        arch=" ".join(M4_ARCH) if m4 else "",
        fw_title=" and the Cortex-M4F firmware example (make firmware / make pil)" if m4 else "",
        stack_flags_line="# per-function stack frames in *.su\nSTACKFLAGS ?= -fstack-usage"
        if m4
        else "STACKFLAGS ?=",
        sil_comment=" (cortex-m4: semihosting, e.g. under qemu-arm)" if m4 else "",
        firmware_rules="\n" + render("fw_Makefile_rules.in", **v) if m4 else "",
        firmware_clean=" $(FW)/*.o $(FW)/*.su $(FW)/*.elf $(FW)/*.map" if m4 else "",
        firmware_phony=" firmware pil" if m4 else "",
    )
    return render("Makefile.in", **v)


def cmake_snippet(lib: GeneratedLibrary) -> str:
    """``<prefix>_ctrl.cmake``: the library as a CMake target (libm linked by name)."""
    return render("lib.cmake.in", **_values(lib))


def firmware_files(lib: GeneratedLibrary, target: str) -> dict[str, str]:
    """Files of the kit besides the library's own: path in the package -> text."""
    v = _values(lib)
    p = lib.config.prefix
    out = {"Makefile": makefile(lib, target), f"{p}_ctrl.cmake": cmake_snippet(lib)}
    if target == "cortex-m4":
        out["toolchain-arm-none-eabi.cmake"] = render("toolchain-arm-none-eabi.cmake.in", **v)
        for name, tmpl in (
            ("startup.c", "fw_startup.c.in"),
            ("main.c", "fw_main.c.in"),
            ("board.h", "fw_board.h.in"),
            ("board_stub.c", "fw_board_stub.c.in"),
            ("board_pil.c", "fw_board_pil.c.in"),
            ("cortex_m4.ld", "fw_cortex_m4.ld.in"),
            ("CMakeLists.txt", "fw_CMakeLists.txt.in"),
        ):
            out[f"firmware/{name}"] = render(tmpl, **v)
    return out


def write_kit(lib: GeneratedLibrary, target: str, directory: str | Path) -> list[Path]:
    """Write :func:`firmware_files` under ``directory``; return the paths written."""
    d = Path(directory)
    written = []
    for rel, text in firmware_files(lib, target).items():
        path = d / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


# --- sizes and stack --------------------------------------------------------------------------
def elf_sizes(path: str | Path, size_tool: str = "arm-none-eabi-size") -> dict[str, int]:
    """``text``/``data``/``bss`` of an object or ELF (Berkeley format of ``size``)."""
    res = subprocess.run([size_tool, str(path)], capture_output=True, text=True, check=True)
    t, d, b = (int(x) for x in res.stdout.splitlines()[1].split()[:3])
    return {"text": t, "data": d, "bss": b}


def _su_frames(directory: Path) -> dict[str, tuple[int, str]]:
    """Map each function to (bytes, qualifier) from the ``*.su`` files under ``directory``."""
    out = {}
    for su in directory.rglob("*.su"):
        for line in su.read_text(encoding="utf-8").splitlines():
            parts = line.split("\t")
            if len(parts) >= 3:
                name = parts[0].rsplit(":", 1)[-1]
                out[name] = (int(parts[1]), parts[2].strip())
    return out


_FUNC = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_INSN = re.compile(r"^\s*([0-9a-f]+):\s+(?:[0-9a-f]{4}\s?)+\s+(\S+)\s*(.*)$")
_CALL = re.compile(r"^(bl|blx|b|b\.w|b\.n|b[a-z]{2}(?:\.w|\.n)?)$")


def _disassembly_frames(elf: Path) -> tuple[dict[str, int], dict[str, set[str]], set[str]]:
    """Read each function's stack frame and callees from the disassembly of ``elf``.

    Per function of ``elf``: prologue stack bytes, callees (bl and tail-call b to another
    function's start), and the functions with an indirect call or a dynamic sp change.
    """
    dis = subprocess.run(
        ["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    unknown: set[str] = set()
    cur = None
    insn = re.compile(r"^\s*([0-9a-f]+):\s+(\S+)\s*(.*)$")
    for line in dis.splitlines():
        m = _FUNC.match(line)
        if m:
            cur = m.group(2)
            frames[cur] = 0
            calls[cur] = set()
            continue
        m = insn.match(line)
        if not m or cur is None:
            continue
        mn, ops = m.group(2), m.group(3)
        if mn in ("push", "push.w", "stmdb") and ("sp!" in ops or mn.startswith("push")):
            frames[cur] += 4 * register_count(ops)
        elif mn == "vpush":
            regs = register_count(ops)
            frames[cur] += (8 if re.search(r"\bd\d", ops) else 4) * regs
        elif mn.startswith("sub") and re.match(r"sp,\s*(sp,\s*)?#(\d+)", ops):
            frames[cur] += int(re.match(r"sp,\s*(sp,\s*)?#(\d+)", ops).group(2))
        elif mn.startswith("str") and "[sp, #-" in ops and "]!" in ops:
            frames[cur] += int(re.search(r"#-(\d+)\]!", ops).group(1))
        elif mn.startswith(("sub", "mov")) and ops.startswith("sp,") and "#" not in ops:
            unknown.add(cur)  # sp from a register: alloca/VLA
        if _CALL.match(mn):
            t = re.search(r"<([^>+]+)>", ops)
            if t and t.group(1) != cur and "+" not in ops.split("<", 1)[-1]:
                calls[cur].add(t.group(1))
        elif mn in ("blx",) or (mn == "bx" and ops.strip() != "lr"):
            unknown.add(cur)
    return frames, calls, unknown


@dataclass
class StackReport:
    """Worst-case stack of each entry point (bytes) and the chain that gives it."""

    entries: dict[str, dict] = field(default_factory=dict)
    su: dict[str, tuple[int, str]] = field(default_factory=dict)

    def lines(self) -> list[str]:
        """Return one Markdown bullet per entry point: its worst case, own frame and chain."""
        out = []
        for name, e in self.entries.items():
            own = self.su.get(name, (e["frame"], "disassembly"))
            out.append(
                f"- `{name}`: {e['total']} B worst case ({own[0]} B own frame, "
                f"-fstack-usage: {own[1]}); deepest chain "
                + " -> ".join(f"`{f}` {b} B" for f, b in e["chain"])
                + (f"; {e['note']}" if e.get("note") else "")
            )
        return out


def stack_report(elf: str | Path, build_dir: str | Path, entries: list[str]) -> StackReport:
    """Worst-case stack per entry point of a linked Cortex-M ELF (see the module docstring).

    ``build_dir`` holds the ``-fstack-usage`` files of the objects; where a function has
    one, its frame is taken from there (it also counts what the prologue does not show,
    e.g. a later ``sub sp``), else from the disassembly. Recursion or an indirect call on
    a path is reported as a note (no bound then).
    """
    frames, calls, unknown = _disassembly_frames(Path(elf))
    su = _su_frames(Path(build_dir))
    for name, (b, _q) in su.items():
        if name in frames:
            frames[name] = max(frames[name], b)
    memo: dict[str, tuple[int, list[tuple[str, int]], set[str]]] = {}

    def walk(f: str, path: tuple[str, ...]) -> tuple[int, list[tuple[str, int]], set[str]]:
        if f in memo:
            return memo[f]
        if f in path:
            return 0, [], {f"recursion through {f}"}
        best, chain, notes = 0, [], set()
        for g in sorted(calls.get(f, ())):
            if g not in frames:
                continue
            t, c, n = walk(g, (*path, f))
            notes |= n
            if t > best:
                best, chain = t, c
        if f in unknown:
            notes.add(f"indirect call or dynamic stack in {f}")
        res = (frames.get(f, 0) + best, [(f, frames.get(f, 0)), *chain], notes)
        memo[f] = res
        return res

    rep = StackReport(su=su)
    for e in entries:
        total, chain, notes = walk(e, ())
        rep.entries[e] = {
            "frame": frames.get(e, 0),
            "total": total,
            "chain": chain,
            "note": "; ".join(sorted(notes)),
        }
    return rep


# --- build the kit as shipped -----------------------------------------------------------------
#: Entry points whose stack is reported: the API and the servo interrupt of the example.
STACK_ENTRIES = ("ctrl_init", "ctrl_reset", "ctrl_step")


class KitBuildError(RuntimeError):
    """A build of the shipped kit failed (the message holds the command and its output)."""


def _run(cmd: list[str], cwd: Path) -> str:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise KitBuildError(f"{' '.join(cmd)} (in {cwd}):\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def build_kit(lib: GeneratedLibrary, directory: str | Path, *, cmake: bool = True) -> dict:
    """Build the Cortex-M4 kit as a firmware engineer would; return sizes and stack use.

    In ``directory`` (a copy of the package): plain ``make`` (the library), ``make firmware`` and,
    with ``cmake`` and CMake installed, the firmware example with CMake and the shipped toolchain
    file. Return sizes and the stack report (see :func:`stack_report`).
    """
    import shutil

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    for src in lib.files:
        shutil.copy2(src, d / src.name)
    write_kit(lib, "cortex-m4", d)
    p = lib.config.prefix
    _run(["make"], d)
    _run(["make", "firmware"], d)  # (make pil: built by the PIL run itself)
    out: dict = {"make": ["make", "make firmware"]}
    out["library_objects"] = {o: elf_sizes(d / f"{p}_{o}.o") for o in ("ctrl", "kernels")}
    out["fw_elf"] = elf_sizes(d / "firmware" / "fw.elf")
    entries = [f"{p}_{e}" for e in STACK_ENTRIES] + ["SysTick_Handler"]
    rep = stack_report(d / "firmware" / "fw.elf", d, entries)
    out["stack"] = {k: {kk: vv for kk, vv in v.items()} for k, v in rep.entries.items()}
    out["stack_lines"] = rep.lines()
    isr = rep.entries["SysTick_Handler"]["total"]
    out["isr_stack"] = {"exception_entry": ISR_ENTRY_STACK, "handler": isr,
                        "total": ISR_ENTRY_STACK + isr}  # fmt: skip
    if cmake and shutil.which("cmake"):
        b = d / "build-cmake"
        _run(["cmake", "-S", "firmware", "-B", str(b)], d)
        _run(["cmake", "--build", str(b)], d)
        out["cmake_fw_elf"] = elf_sizes(b / "fw.elf")
        out["cmake"] = "built"
    else:
        out["cmake"] = "cmake not installed" if cmake else "not requested"
    return out
