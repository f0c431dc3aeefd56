"""Speed of the generated library on the host and on the Cortex-M4F.

Ns per step on the host, instructions (callgrind), and the
Cortex-M4F dynamic instruction count and cycle estimate (qemu-arm, one instruction per block).

The drivers (templates ``bench_main.c.in``, ``m4_main.c.in``) are written next to
the build, never into the library's directory.

Cycle model of the Cortex-M4 (from its Technical Reference Manual, conservative where the
timing depends on the neighbours): 1 cycle per instruction, plus 1 for a single load/store
(``ldr``/``str``/``vldr``/``vstr`` and variants), ``N`` for a multiple transfer of ``N``
registers (``push``/``pop``/``ldm``/``stm``/``vpush``/``vpop``/``vldm``/``vstm``), 2 for a
taken branch (pipeline refill), 13 for ``vdiv.f32``/``vsqrt.f32`` (14 cycles), 11 for
``sdiv``/``udiv`` (up to 12). Zero wait-state memory (code in flash with the ART accelerator,
data in SRAM/CCM, as on an STM32F4 at 168 MHz).
"""

from __future__ import annotations

import bisect
import re
import subprocess
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .library import CORTEX_M4_FLAGS, GeneratedLibrary, compile_library, find_compiler
from .templating import render

__all__ = [
    "M4_CLOCK_HZ",
    "bench_drivers",
    "host_ns_per_step",
    "callgrind_instructions",
    "M4Count",
    "m4_count",
    "m4_sizes",
    "m4_tick_replay",
]

M4_CLOCK_HZ = 168e6


def register_count(ops: str) -> int:
    """Count the registers in the ``{...}`` list of a push/pop/ldm/stm/vpush operand.

    Ranges (``r4-r7``) count every register in them.
    """
    body = ops[ops.find("{") + 1 : ops.find("}")]
    n = 0
    for part in body.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            n += int(re.sub(r"\D", "", b)) - int(re.sub(r"\D", "", a)) + 1
        elif part:
            n += 1
    return n


def _start_counts(lib: GeneratedLibrary, pose=None) -> dict:
    cfg = lib.config
    rpc_m, rpc_c = cfg.rad_per_count_motor, cfg.cmd_resolution
    if pose is None:  # 0.5, -0.5, 0.5, ... rad (n axes; the 2-axis pose is (0.5, -0.5))
        pose = [0.5 if k % 2 == 0 else -0.5 for k in range(len(rpc_m))]
    enc = [int(round(n * p / r)) for n, p, r in zip(cfg.gear, pose, rpc_m, strict=True)]
    cmd = [int(round(p / r)) for p, r in zip(pose, rpc_c, strict=True)]
    gear = [int(round(n)) for n in cfg.gear]
    return dict(
        prefix=cfg.prefix,
        enc0_list=", ".join(map(str, enc)),
        cmd0_list=", ".join(map(str, cmd)),
        gear_list=", ".join(map(str, gear)),
        enc0_l=enc[0],
        enc0_u=enc[-1],
        cmd0_l=cmd[0],
        cmd0_u=cmd[-1],
        gear_l=gear[0],
        gear_u=gear[-1],
    )


def bench_drivers(lib: GeneratedLibrary, directory: str | Path) -> tuple[Path, Path]:
    """Write the host and the M4 driver into ``directory``; return their paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    subs = _start_counts(lib)
    host = d / f"{lib.config.prefix}_bench_main.c"
    m4 = d / f"{lib.config.prefix}_m4_main.c"
    host.write_text(render("bench_main.c.in", **subs), encoding="utf-8")
    m4.write_text(render("m4_main.c.in", **subs), encoding="utf-8")
    return host, m4


def _host_exe(lib: GeneratedLibrary, workdir: Path, opt=("-O2",)) -> Path:
    host, _ = bench_drivers(lib, workdir)
    return compile_library(lib, workdir / "bench_host", kind="exe", opt=opt, extra_sources=[host])


def host_ns_per_step(
    lib: GeneratedLibrary, workdir: str | Path, n: int = 200_000, repeats: int = 5
) -> float:
    """Median ns per ``step`` of ``repeats`` C loops of ``n`` steps (gcc -O2)."""
    w = Path(workdir)
    exe = _host_exe(lib, w)
    times = []
    for _ in range(repeats):
        out = subprocess.run([str(exe), str(n)], capture_output=True, text=True, check=True)
        times.append(float(out.stdout.split()[0]))
    return float(np.median(times))


def callgrind_instructions(lib: GeneratedLibrary, workdir: str | Path, n: int = 2000) -> float:
    """x86-64 instructions per ``step`` (callgrind, collected inside ``<prefix>_ctrl_step``)."""
    if find_compiler("valgrind") is None:
        raise RuntimeError("valgrind is not installed")
    w = Path(workdir)
    exe = _host_exe(lib, w)
    out = w / "callgrind.out"
    fn = f"{lib.config.prefix}_ctrl_step"
    subprocess.run(
        ["valgrind", "--tool=callgrind", f"--toggle-collect={fn}", f"--callgrind-out-file={out}",
         str(exe), str(n)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    text = out.read_text(encoding="utf-8", errors="replace")
    m = re.search(r"^summary:\s+(\d+)", text, re.M) or re.search(r"^totals:\s+(\d+)", text, re.M)
    if m is None:
        raise RuntimeError("no instruction total in the callgrind output")
    return int(m.group(1)) / n


def m4_sizes(lib: GeneratedLibrary, workdir: str | Path) -> dict[str, dict[str, int]]:
    """``.text``/``.data``/``.bss`` of the two objects of the Cortex-M4F build (-O2)."""
    objs = compile_library(
        lib, Path(workdir) / "m4obj", compiler="arm-none-eabi-gcc", kind="objects", opt=(),
        extra=CORTEX_M4_FLAGS,
    )  # fmt: skip
    out = {}
    for o in sorted(objs.glob("*.o")):
        res = subprocess.run(["arm-none-eabi-size", str(o)], capture_output=True, text=True)
        t, d, b = (int(v) for v in res.stdout.splitlines()[1].split()[:3])
        out[o.stem] = {"text": t, "data": d, "bss": b}
    return out


_MULTI = re.compile(r"^(push|pop|ldm\w*|stm\w*|vpush|vpop|vldm\w*|vstm\w*)")
_LOADSTORE = re.compile(r"^(ldr\w*|str\w*|vldr\w*|vstr\w*)")
_BRANCH = re.compile(r"^(b|bl|blx|bx|cbz|cbnz|b\w\w|beq\.w|bne\.w|b\.w|tbb|tbh)(\.w|\.n)?$")


def _cycles(mn: str, ops: str, taken: bool) -> int:
    base = mn.split(".")[0] if not mn.startswith("v") else mn
    if mn.startswith(("vdiv", "vsqrt")):
        return 14
    if mn.startswith(("sdiv", "udiv")):
        return 12
    if _MULTI.match(mn):
        return 1 + max(1, register_count(ops))
    if _LOADSTORE.match(mn):
        return 2
    if taken or (_BRANCH.match(base) and mn != "b"):
        return 3 if taken else 1
    return 1


def _instruction_class(mn: str, ops: str) -> str:
    """Return the class of an instruction for :attr:`M4Count.by_class`."""
    if _LOADSTORE.match(mn) and mn.startswith(("vldr", "vstr")):
        base = re.search(r"\[(\w+)", ops)
        where = base.group(1) if base else ""
        return f"{mn[:4]} {where}" if where in ("pc", "sp") else mn[:4]
    return mn


@dataclass(frozen=True)
class M4Count:
    """Dynamic count of one ``step`` on the Cortex-M4F build (average over the steps run)."""

    instructions: float
    cycles: float  # by the cycle model of the module docstring
    budget_fraction: float  # cycles at 168 MHz / 125 us
    float_div_sqrt: float  # vdiv/vsqrt per step
    calls_to_libm: float  # bl to sinf/cosf/expf/... per step
    soft_double_calls: float  # bl to __aeabi_d* per step (0 for a true single build)
    #: cycles per step by the function executing (``sf_k_tick``, ``sf_ctrl_step``, ``memcpy``,
    #: ...; the driver's own loop is ``_start``); they sum to ``cycles``
    by_function: dict[str, float] = field(default_factory=dict)
    #: cycles per step by instruction class: the mnemonic, with loads and stores split by
    #: their base (``vldr pc``: literal-pool constants, ``vldr sp``/``vstr sp``: spills and
    #: stack, ``vldr``/``vstr``: other memory); they sum to ``cycles``
    by_class: dict[str, float] = field(default_factory=dict)


def _trace(elf: Path, log: Path) -> list[tuple[int, str, str, int]]:
    subprocess.run(
        ["qemu-arm", "-singlestep", "-d", "nochain,in_asm,exec", "-D", str(log), str(elf)],
        check=True, capture_output=True, timeout=600,
    )  # fmt: skip
    asm: dict[int, tuple[str, str, int]] = {}
    seq: list[int] = []
    pat_asm = re.compile(r"^0x([0-9a-f]+):\s+([0-9a-f]+(?: [0-9a-f]+)?)\s+(\S+)\s*(.*)$")
    pat_exe = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")
    with log.open(encoding="utf-8", errors="replace") as fh:
        for line in fh:
            m = pat_exe.match(line)
            if m:
                seq.append(int(m.group(1), 16))
                continue
            m = pat_asm.match(line)
            if m:
                size = len(m.group(2).replace(" ", "")) // 2
                asm[int(m.group(1), 16)] = (m.group(3), m.group(4), size)
    out = []
    for k, pc in enumerate(seq):
        mn, ops, size = asm.get(pc, ("?", "", 2))
        nxt = seq[k + 1] if k + 1 < len(seq) else pc + size
        out.append((pc, mn, ops, int(nxt != pc + size)))
    return out


def _symbols(elf: Path, types: str | None = None) -> dict[int, str]:
    """Symbol addresses of ``elf`` (Thumb bit cleared); ``types``: only these nm types."""
    res = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True)
    out = {}
    for line in res.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and (types is None or parts[1] in types):
            out[int(parts[0], 16) & ~1] = parts[2]
    return out


def m4_count(lib: GeneratedLibrary, workdir: str | Path, steps: int = 64) -> M4Count:
    """Count what one tick of the M4 build executes under qemu-arm, libm included.

    Run ``1`` and ``1 + steps`` ticks of the M4 build under qemu-arm (one instruction per
    translation block); their difference divided by ``steps`` is one tick.
    """
    w = Path(workdir)
    _, m4 = bench_drivers(lib, w)
    cc = "arm-none-eabi-gcc"
    counts = {}
    for k in (1, 1 + steps):
        elf = w / f"m4_{k}.elf"
        objs = compile_library(
            lib, w / f"m4o_{k}", compiler=cc, kind="objects", opt=(), extra=CORTEX_M4_FLAGS
        )
        o_main = w / f"m4o_{k}" / "main.o"
        subprocess.run(
            [cc, *CORTEX_M4_FLAGS, "-std=c99", "-Wall", "-Wextra", "-Werror", "-I",
             str(lib.directory), f"-DSF_BENCH_STEPS={k}", "-c", str(m4), "-o", str(o_main)],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
        subprocess.run(
            [cc, *CORTEX_M4_FLAGS, "-nostartfiles", "-static", str(o_main),
             *[str(p) for p in sorted(objs.glob("sf*.o"))], "-lm", "-lc", "-lgcc", "-o",
             str(elf)],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
        tr = _trace(elf, w / f"m4_{k}.log")
        syms = _symbols(elf)
        code = _symbols(elf, "tTwW")  # functions only: each pc belongs to the one before it
        starts = sorted(code)
        cyc = 0
        hist = Counter()
        fn_cyc: Counter = Counter()
        cls_cyc: Counter = Counter()
        for pc, mn, ops, taken in tr:
            c = _cycles(mn, ops, bool(taken))
            cyc += c
            j = bisect.bisect_right(starts, pc) - 1
            fn_cyc[code[starts[j]] if j >= 0 else "?"] += c
            cls_cyc[_instruction_class(mn, ops)] += c
            if mn.startswith(("vdiv", "vsqrt")):
                hist["divsqrt"] += 1
            name = syms.get(pc)
            if name:
                if name.startswith("__aeabi_d") or name in ("__adddf3", "__muldf3", "__divdf3"):
                    hist["softdouble"] += 1
                if re.fullmatch(r"(sin|cos|exp|log|sqrt|atan2|pow|tan|fabs|fmax|fmin)f?", name):
                    hist["libm"] += 1
        counts[k] = (len(tr), cyc, hist, fn_cyc, cls_cyc)
    (n1, c1, h1, f1, k1), (n2, c2, h2, f2, k2) = counts[1], counts[1 + steps]

    def per_step(a: Counter, b: Counter) -> dict[str, float]:
        d = {key: (b[key] - a[key]) / steps for key in set(a) | set(b)}
        return dict(sorted(((k, v) for k, v in d.items() if v), key=lambda kv: -kv[1]))

    ins = (n2 - n1) / steps
    cyc = (c2 - c1) / steps
    return M4Count(
        instructions=ins,
        cycles=cyc,
        budget_fraction=cyc / M4_CLOCK_HZ / lib.config.interp.Ts,
        float_div_sqrt=(h2["divsqrt"] - h1["divsqrt"]) / steps,
        calls_to_libm=(h2["libm"] - h1["libm"]) / steps,
        soft_double_calls=(h2["softdouble"] - h1["softdouble"]) / steps,
        by_function=per_step(f1, f2),
        by_class=per_step(k1, k2),
    )


def m4_tick_replay(lib: GeneratedLibrary, trace, workdir) -> np.ndarray:
    """Evaluate the Cortex-M4F build's tick kernel under qemu-arm on recorded inputs.

    ``trace``: the tick kernel's inputs per tick (``ReferenceController(record=True).trace``:
    interpolator state, sample, origin, controller state, motor angles), converted to
    ``sf_real``. Returns the torque output ``T_ref`` per entry. The inputs are compiled into
    the program as constant tables; results come back through the Linux ``write`` system call
    (qemu-arm user mode) as raw ``sf_real`` values. A kernel-level comparison: replaying a
    whole closed loop open-loop would let the controller's internal loop (observer ->
    disturbance compensation -> torque -> observer) drift apart on rounding differences.
    """
    w = Path(workdir)
    w.mkdir(parents=True, exist_ok=True)
    p = lib.config.prefix
    real = lib.config.real
    fmt = "{:.9e}f" if real == "float" else "{:.17e}"
    f = lib.kernels.tick
    n = len(trace)
    tables = []
    for j in range(f.n_in()):
        size = f.nnz_in(j)
        rows = []
        for tr in trace:
            v = np.asarray(tr[j], dtype=float).ravel(order="F")
            rows.append("{" + ", ".join(fmt.format(x) for x in v) + "}")
        tables.append(f"static const {real} sf_in{j}[{n}][{size}] = {{" + ",\n".join(rows) + "};")
    n_out = [f.nnz_out(k) for k in range(f.n_out())]
    outs = "\n".join(f"  {real} o{k}[{max(1, m)}];" for k, m in enumerate(n_out))
    src = w / f"{p}_m4_tick_replay.c"
    src.write_text(
        f"""/* tick-kernel replay under qemu-arm (test driver, not part of the library) */
#include <stdint.h>
#include "{p}_kernels.h"
{chr(10).join(tables)}
static long sf_sys(long nr, long a, long b, long c)
{{
  register long r0 __asm__("r0") = a;
  register long r1 __asm__("r1") = b;
  register long r2 __asm__("r2") = c;
  register long r7 __asm__("r7") = nr;
  __asm__ volatile("svc 0" : "+r"(r0) : "r"(r1), "r"(r2), "r"(r7) : "memory");
  return r0;
}}
void _start(void);
void _start(void)
{{
  const {real} *arg[{max(1, f.sz_arg())}];
  {real} *res[{max(1, f.sz_res())}];
  int iw[{max(1, f.sz_iw())}];
  {real} w[{max(1, f.sz_w())}];
{outs}
  long k;
  for (k = 0; k < {n}; ++k) {{
{chr(10).join(f"    arg[{j}] = sf_in{j}[k];" for j in range(f.n_in()))}
{chr(10).join(f"    res[{k}] = o{k};" for k in range(f.n_out()))}
    {f.name()}(arg, res, iw, w, 0);
    sf_sys(4, 1, (long)o1, (long)sizeof(o1));
  }}
  sf_sys(1, 0, 0, 0);
  for (;;) {{
  }}
}}
""",
        encoding="utf-8",
    )
    cc = "arm-none-eabi-gcc"
    objs = compile_library(lib, w / "o", compiler=cc, kind="objects", opt=(), extra=CORTEX_M4_FLAGS)
    main_o = w / "o" / "replay_main.o"
    subprocess.run(
        [cc, *CORTEX_M4_FLAGS, "-std=gnu99", "-Wall", "-Werror", "-I", str(lib.directory),
         "-c", str(src), "-o", str(main_o)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    elf = w / "replay.elf"
    subprocess.run(
        [cc, *CORTEX_M4_FLAGS, "-nostartfiles", "-static", str(main_o),
         str(objs / f"{p}_kernels.o"), "-lm", "-lc", "-lgcc", "-o", str(elf)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    out = subprocess.run(["qemu-arm", str(elf)], capture_output=True, check=True, timeout=300)
    dt = "<f4" if real == "float" else "<f8"
    return np.frombuffer(out.stdout, dtype=dt).astype(float).reshape(n, -1)


def generate_clean_c(functions: list, directory: Path, stem: str, precision: str) -> None:
    """Write ``stem.c``/``stem.h`` of CasADi ``functions`` as the kernels are generated.

    CasADi's code generator (``int`` indices, ``float`` reals in single precision), then
    float-clean in single precision and explicit truth tests (:mod:`.floatclean`). Shared
    by :func:`m4_count_function`'s part builds and :mod:`.nlink_kernel`.
    """
    import casadi as ca

    from .floatclean import explicit_truth, float_clean

    real = "float" if precision == "single" else "double"
    gen = ca.CodeGenerator(f"{stem}.c", {"with_header": True, "casadi_real": real,
                                         "casadi_int": "int"})  # fmt: skip
    for f in functions:
        gen.add(f)
    gen.generate(str(directory) + "/")
    for suffix in (".c", ".h"):
        p = Path(directory) / f"{stem}{suffix}"
        text = p.read_text(encoding="utf-8")
        if precision == "single":
            text = float_clean(text)
        p.write_text(explicit_truth(text), encoding="utf-8")


def m4_count_function(
    f, inputs: list, workdir: str | Path, *, precision: str = "single", calls: int = 16
) -> float:
    """Estimate the Cortex-M4F cycles per call of one CasADi Function.

    Cycles per call of one CasADi Function on the Cortex-M4F build (qemu-arm count and the
    cycle model above, libm included), for the per-part figures of a tick.

    ``inputs``: one list of input arrays per call (cycled through, so branches and libm see
    the values of a real run). Generated like the library's kernels (CasADi, float-clean in
    single precision, the kernel flags); run ``1`` and ``1 + calls`` times, the difference
    divided by ``calls``.
    """
    from .library import KERNEL_EXTRA_FLAGS, SINGLE_KERNEL_FLAGS, STRICT_API_FLAGS

    w = Path(workdir)
    w.mkdir(parents=True, exist_ok=True)
    real = "float" if precision == "single" else "double"
    name = f.name()
    generate_clean_c([f], w, f"{name}_part", precision)
    fmt = "{:.9e}f" if real == "float" else "{:.17e}"
    n = len(inputs)
    tables = []
    for j in range(f.n_in()):
        rows = []
        for args in inputs:
            v = np.asarray(args[j], dtype=float).ravel(order="F")
            rows.append("{" + ", ".join(fmt.format(x) for x in v) + "}")
        tables.append(
            f"static const {real} in{j}[{n}][{max(1, f.nnz_in(j))}] = {{" + ",\n".join(rows) + "};"
        )
    outs = "\n".join(f"static {real} o{k}[{max(1, f.nnz_out(k))}];" for k in range(f.n_out()))
    src = w / f"{name}_count_main.c"
    src.write_text(
        f"""/* per-part cycle count driver (benchmark only) */
#include "{name}_part.h"
#ifndef SF_BENCH_STEPS
#define SF_BENCH_STEPS 1
#endif
{chr(10).join(tables)}
{outs}
void _start(void);
void _start(void)
{{
  const {real} *arg[{max(1, f.sz_arg())}];
  {real} *res[{max(1, f.sz_res())}];
  int iw[{max(1, f.sz_iw())}];
  {real} w[{max(1, f.sz_w())}];
  long k;
  for (k = 0; k < SF_BENCH_STEPS; ++k) {{
{chr(10).join(f"    arg[{j}] = in{j}[k % {n}];" for j in range(f.n_in()))}
{chr(10).join(f"    res[{k}] = o{k};" for k in range(f.n_out()))}
    {name}(arg, res, iw, w, 0);
  }}
  __asm__ volatile("mov r0, #0\\n\\tmov r7, #1\\n\\tsvc 0\\n");
  for (;;) {{
  }}
}}
""",
        encoding="utf-8",
    )
    cc = "arm-none-eabi-gcc"
    kflags = KERNEL_EXTRA_FLAGS + (SINGLE_KERNEL_FLAGS if precision == "single" else ())
    cyc = {}
    for k in (1, 1 + calls):
        objs = []
        for s, fl in ((w / f"{name}_part.c", kflags), (src, ("-std=gnu99",))):
            o = w / f"{s.stem}_{k}.o"
            subprocess.run(
                [cc, *STRICT_API_FLAGS, *fl, *CORTEX_M4_FLAGS, f"-DSF_BENCH_STEPS={k}", "-I",
                 str(w), "-c", str(s), "-o", str(o)],
                check=True, capture_output=True, text=True,
            )  # fmt: skip
            objs.append(str(o))
        elf = w / f"{name}_{k}.elf"
        subprocess.run(
            [cc, *CORTEX_M4_FLAGS, "-nostartfiles", "-static", *objs, "-lm", "-lc", "-lgcc",
             "-o", str(elf)],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
        tr = _trace(elf, w / f"{name}_{k}.log")
        cyc[k] = sum(_cycles(mn, ops, bool(t)) for _, mn, ops, t in tr)
    return (cyc[1 + calls] - cyc[1]) / calls


#: The parts of a tick reported by :func:`m4_tick_parts`.
TICK_PARTS = ("FF model", "observers", "compensation", "interpolator")


def m4_tick_parts(
    lib: GeneratedLibrary, workdir: str | Path, *, friction=None, ticks: int = 32
) -> dict[str, float]:
    """Estimate the Cortex-M4F cycles of each part of the MFC library's tick.

    Cycles per tick of each part of the MFC library's tick on the Cortex-M4F, each part
    generated as its own kernel from the same expressions (:func:`m4_count_function`).

    The parts:

    * ``FF model``: the FF model's next state and FF torques (decoupling included);
    * ``observers``: the observers, their FF copies, the coupling-correction filters and the
      feedback and disturbance-compensation torques;
    * ``compensation``: the LuGre friction compensation (0 without ``friction``, a
      :class:`servoforge.design.friction_comp.FrictionCompensation`);
    * ``interpolator``: one sample plus 1/``n`` of a segment update.

    Inputs: ``ticks`` ticks of the benchmark's ramp through the library's Python twin. The
    tick shares subexpressions between the parts (CSE), so their sum exceeds the kernel's
    own share; the whole tick is :func:`m4_count`.
    """
    import casadi as ca

    from ..design.interp import build_stream
    from ..design.mfc import N_CONT, STATE_SLICES
    from .sil import Point, ReferenceController

    w = Path(workdir)
    cfg = lib.config
    ctrl = lib.controller
    if ctrl.step_rel is None:
        raise ValueError("per-part counts need the controller's relative form (step_rel)")
    ref = ReferenceController(lib, record=True)
    c = _start_counts(lib)
    enc0 = np.array([c["enc0_l"], c["enc0_u"]])
    ref.init(enc0, [c["cmd0_l"], c["cmd0_u"]])
    n = cfg.interp.n
    for k in range(ticks):
        d = (k // n) * 40
        pt = Point((c["cmd0_l"] + d, c["cmd0_u"] - d))
        ref.step(enc0 + np.array([d * c["gear_l"] // 8, -d * c["gear_u"] // 8]),
                 pt if k % n == 0 else None)  # fmt: skip
    st = build_stream(cfg.interp, 2)
    gear = np.array(cfg.gear, dtype=float)
    ns = ctrl.n_state
    samp, ctl_in, fr_in, upd_in = [], [], [], []
    for s_int, i, org, s_ctl, dth, morg in ref.trace:
        samp.append([s_int, i])
        xr, v, _a = (np.array(o).ravel() for o in st.sample(s_int, i))
        ctl_in.append([s_ctl[:ns], (org - morg / gear) + xr, dth, morg])
        fr_in.append([s_ctl[ns:], gear * v])
        upd_in.append([s_int, np.zeros(2), np.zeros(2), 0.0])
    s = ca.SX.sym("s", ns)
    r = ca.SX.sym("r", 2)
    th = ca.SX.sym("th", 2)
    o = ca.SX.sym("o", 2)
    s1, _T, dg = ctrl.step_rel(s, r, th, o)
    names = list(ctrl.diag_names)
    ff_idx = list(range(ns))[STATE_SLICES["ff"]]
    # after the continuous part: the applied and FF torques (one-tick delay: 4 states), then
    # the FF model's nonlinear remainder of the last tick (2) (design.mfc.controllers)
    extra = ns - N_CONT
    if extra in (4, 6):
        ff_idx += list(range(N_CONT + 2, N_CONT + 4))
    if extra in (2, 6):
        ff_idx += [ns - 2, ns - 1]
    obs_idx = list(range(STATE_SLICES["obs_L"].start, STATE_SLICES["corr_U"].stop))
    dg_idx = [names.index(x) for x in ("T_LFB", "T_UFB", "T_LDC", "T_UDC") if x in names]
    parts = {
        "FF model": ca.Function("part_ff", [s, r, th, o], [s1[ff_idx]]),
        "observers": ca.Function("part_obs", [s, r, th, o], [s1[obs_idx], dg[dg_idx]]),
    }
    out = {}
    for key, f in parts.items():
        out[key] = m4_count_function(f, ctl_in, w / key.replace(" ", "_"))
    out["compensation"] = (
        m4_count_function(friction.function(), fr_in, w / "fr") if friction is not None else 0.0
    )
    out["interpolator"] = (
        m4_count_function(st.sample, samp, w / "sample")
        + m4_count_function(st.update, upd_in, w / "update") / n
    )
    return out
