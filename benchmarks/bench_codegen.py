"""Speed of the generated servo-rate controller (interpolator + MFC), all in one run.

Prints, for the thesis-2link MFC library (one-tick delay, as simulated in Sec. 3.5):

* ns per ``sf_ctrl_step`` of the compiled host library in double and single precision,
  timed in a C loop (gcc -O2, median of 5 loops of 200 000 steps);
* the same tick through ``casadi.Function`` from Python (the kernels called by the library's
  Python twin, protocol logic included) and through a NumPy implementation (straight-line
  NumPy code generated from the same SX algorithm, one NumPy scalar operation per SX
  instruction), both per tick;
* instructions per step: x86-64 (callgrind, inside ``sf_ctrl_step``) and the Cortex-M4F
  build's dynamic count under qemu-arm (libm included) with the cycle model of
  :mod:`servoforge.codegen.bench`, as a fraction of the 125 us tick at 168 MHz, without and
  with the LuGre friction compensation (identified axis-B friction on both motors).

and the cycles per part of the tick with the compensation (FF model, observers, compensation,
interpolator: :func:`servoforge.codegen.bench.m4_tick_parts`, each part its own kernel).

Targets (issue 17 item 7): the C tick in double >= 450x faster than the ``casadi.Function``
tick called from Python (both measured here, in this run); Cortex-M4F single with the LuGre
compensation <= 12 % of 125 us at 168 MHz (2520 cycles). Run:
``python benchmarks/bench_codegen.py``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from servoforge.codegen import bench
from servoforge.codegen.library import find_compiler
from servoforge.codegen.sil import Point, ReferenceController
from servoforge.codegen.verify import TS, library_for
from servoforge.design.friction_comp import FrictionCompensation
from servoforge.models.paramset import load_preset

_BIN = {
    ca.OP_ADD: "{0} + {1}",
    ca.OP_SUB: "{0} - {1}",
    ca.OP_MUL: "{0} * {1}",
    ca.OP_DIV: "{0} / {1}",
    ca.OP_FMAX: "np.fmax({0}, {1})",
    ca.OP_FMIN: "np.fmin({0}, {1})",
    ca.OP_LT: "np.float64({0} < {1})",
    ca.OP_LE: "np.float64({0} <= {1})",
    ca.OP_EQ: "np.float64({0} == {1})",
    ca.OP_NE: "np.float64({0} != {1})",
    ca.OP_AND: "np.float64(bool({0}) and bool({1}))",
    ca.OP_OR: "np.float64(bool({0}) or bool({1}))",
    ca.OP_IF_ELSE_ZERO: "({1} if {0} else np.float64(0.0))",
    ca.OP_POW: "np.power({0}, {1})",
    ca.OP_ATAN2: "np.arctan2({0}, {1})",
}
_UN = {
    ca.OP_NEG: "-{0}",
    ca.OP_SQ: "{0} * {0}",
    ca.OP_TWICE: "2.0 * {0}",
    ca.OP_SIN: "np.sin({0})",
    ca.OP_COS: "np.cos({0})",
    ca.OP_EXP: "np.exp({0})",
    ca.OP_LOG: "np.log({0})",
    ca.OP_SQRT: "np.sqrt({0})",
    ca.OP_FABS: "np.abs({0})",
    ca.OP_NOT: "np.float64(not {0})",
    ca.OP_ASSIGN: "{0}",
    ca.OP_SIGN: "np.sign({0})",
    ca.OP_TANH: "np.tanh({0})",
}


def numpy_function(f: ca.Function):
    """Straight-line NumPy code for an SX Function: ``g(*inputs) -> list of outputs``."""
    lines = [f"def _g({', '.join(f'i{k}' for k in range(f.n_in()))}):"]
    lines += [f"    o{k} = np.zeros({f.nnz_out(k)})" for k in range(f.n_out())]
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        ins, outs = f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            lines.append(f"    w{outs[0]} = i{ins[0]}[{ins[1]}]")
        elif op == ca.OP_OUTPUT:
            lines.append(f"    o{outs[0]}[{outs[1]}] = w{ins[0]}")
        elif op == ca.OP_CONST:
            lines.append(f"    w{outs[0]} = np.float64({f.instruction_constant(k)!r})")
        elif op in _BIN:
            lines.append(f"    w{outs[0]} = " + _BIN[op].format(f"w{ins[0]}", f"w{ins[1]}"))
        elif op in _UN:
            lines.append(f"    w{outs[0]} = " + _UN[op].format(f"w{ins[0]}"))
        else:
            raise NotImplementedError(f"SX operation {op} in {f.name()}")
    lines.append(f"    return [{', '.join(f'o{k}' for k in range(f.n_out()))}]")
    ns: dict = {"np": np}
    exec(compile("\n".join(lines), f"<numpy {f.name()}>", "exec"), ns)  # noqa: S102
    return ns["_g"]


def _inputs(lib, ref):
    s_int = np.array(ref.s_int, dtype=float).ravel(order="F")
    return [s_int, np.array([3.0]), ref.cmd_org_rad, ref.s_ctl, ref.theta_m, ref.enc_org_rad]


def main() -> None:
    ps = load_preset("thesis-2link")
    with tempfile.TemporaryDirectory() as tmp:
        w = Path(tmp)
        libs = {p: library_for(ps, w / p, precision=p) for p in ("double", "single")}
        ns = {p: bench.host_ns_per_step(libs[p], w / f"b_{p}") for p in libs}
        lib = libs["double"]
        ref = ReferenceController(lib)
        cnt = bench._start_counts(lib)
        enc = np.array([cnt["enc0_l"], cnt["enc0_u"]])
        ref.init(enc, [cnt["cmd0_l"], cnt["cmd0_u"]])
        n_py = 2000
        t0 = time.perf_counter()
        for k in range(n_py):
            pt = Point((cnt["cmd0_l"] + 40 * (k // 16), cnt["cmd0_u"] - 40 * (k // 16)))
            ref.step(enc + (k // 16) * 600, pt if k % 16 == 0 else None)
        py_twin = (time.perf_counter() - t0) / n_py * 1e9
        tick = lib.kernels.tick
        args = _inputs(lib, ref)  # nonzeros (column-major), as the generated code takes them
        ca_args = [np.array(ref.s_int), 3.0, ref.cmd_org_rad, ref.s_ctl, ref.theta_m,
                   ref.enc_org_rad]  # fmt: skip
        t0 = time.perf_counter()
        for _ in range(n_py):
            tick(*ca_args)
        py_tick = (time.perf_counter() - t0) / n_py * 1e9
        g = numpy_function(tick)
        out_np = g(*args)
        out_ca = tick(*ca_args)
        err = max(
            float(np.max(np.abs(np.array(a).ravel(order="F") - b)))
            for a, b in zip(out_ca, out_np, strict=True)
        )
        gu = numpy_function(lib.kernels.update)
        uargs = [np.array(ref.s_int).ravel(order="F"), np.zeros(2), np.zeros(2), np.zeros(1)]
        n_np = 300
        t0 = time.perf_counter()
        for k in range(n_np):
            if k % 16 == 0:
                gu(*uargs)
            g(*args)
        np_tick = (time.perf_counter() - t0) / n_np * 1e9
        print(f"controller: {lib.controller.description}")
        print(f"C loop, double:  {ns['double']:9.0f} ns/step   (1.00x)")
        print(
            f"C loop, single:  {ns['single']:9.0f} ns/step   ({ns['single'] / ns['double']:.2f}x)"
        )
        ratio = py_tick / ns["double"]
        print(f"casadi.Function tick from Python: {py_tick:9.0f} ns/tick "
              f"({ratio:.0f}x); Python twin step {py_twin:.0f} ns "
              f"({py_twin / ns['double']:.0f}x)")  # fmt: skip
        print(
            f"host ratio: C tick (double) {ratio:.0f}x faster than the casadi.Function tick "
            f"from Python (target >= 450x: {'met' if ratio >= 450 else 'MISSED'})"
        )
        print(f"NumPy straight-line tick (+1/16 update): {np_tick:9.0f} ns/tick "
              f"({np_tick / ns['double']:.0f}x; max |NumPy - CasADi| {err:.1e})")  # fmt: skip
        print(f"target <= 1000 ns/step in double: {'met' if ns['double'] <= 1000 else 'MISSED'}")
        if find_compiler("valgrind"):
            for p in libs:
                ir = bench.callgrind_instructions(libs[p], w / f"b_{p}")
                print(f"callgrind {p}: {ir:.0f} x86-64 instructions/step")
        if find_compiler("arm-none-eabi-gcc") and find_compiler("qemu-arm"):
            lib1 = libs["single"]
            sz = bench.m4_sizes(lib1, w / "m4s")
            text = sum(v["text"] for v in sz.values())
            data = sum(v["data"] for v in sz.values())
            bss = sum(v["bss"] for v in sz.values())
            c = bench.m4_count(lib1, w / "m4c", steps=32)
            parts = f"sf_ctrl {sz['sf_ctrl']['text']} B, kernels {sz['sf_kernels']['text']} B"
            print(f"Cortex-M4F single (-O2): .text {text} B .data {data} B .bss {bss} B "
                  f"({parts})")  # fmt: skip
            print(f"Cortex-M4F single: {c.instructions:.0f} instructions/step, "
                  f"~{c.cycles:.0f} cycles = {1e6 * c.cycles / bench.M4_CLOCK_HZ:.1f} us at "
                  f"168 MHz = {100 * c.budget_fraction:.1f} % of 125 us "
                  f"(without compensation; the target is for the tick with it, below); "
                  f"{c.calls_to_libm:.0f} libm calls, {c.float_div_sqrt:.0f} vdiv/vsqrt, "
                  f"{c.soft_double_calls:.0f} soft-double calls per step")  # fmt: skip
            # the same with the LuGre compensation (identified axis-B friction on both motors)
            fr = load_preset("axis-b").friction
            lib2 = library_for(ps, w / "lugre", precision="single", friction=(fr, fr))
            c2 = bench.m4_count(lib2, w / "m4c2", steps=32)
            print(f"Cortex-M4F single + LuGre compensation: {c2.instructions:.0f} "
                  f"instructions/step, ~{c2.cycles:.0f} cycles = "
                  f"{100 * c2.budget_fraction:.1f} % of 125 us (target 12 % = 2520 cycles: "
                  f"{'met' if c2.budget_fraction <= 0.12 else 'MISSED'}); "
                  f"{c2.calls_to_libm:.0f} libm calls, {c2.float_div_sqrt:.0f} vdiv/vsqrt "
                  "per step")  # fmt: skip
            fc = FrictionCompensation((fr, fr), TS)
            parts = bench.m4_tick_parts(lib2, w / "parts", friction=fc)
            rest = c2.cycles - sum(parts.values())
            print("  cycles per part (each its own kernel): "
                  + ", ".join(f"{k} {v:.0f}" for k, v in parts.items())
                  + f"; rest of the tick (API layer, output copies; minus the parts' shared "
                  f"subexpressions) {rest:.0f}")  # fmt: skip
            fn = c2.by_function
            api = c2.cycles - fn.get("sf_k_tick", 0.0) - fn.get("_start", 0.0)
            print(f"  the whole tick by function: tick kernel {fn.get('sf_k_tick', 0.0):.0f}, "
                  f"API layer {api:.0f} ("
                  + ", ".join(f"{k} {v:.0f}" for k, v in fn.items()
                              if k not in ("sf_k_tick", "_start"))
                  + f"), benchmark driver loop {fn.get('_start', 0.0):.0f}")  # fmt: skip
            top = list(c2.by_class.items())[:8]
            print(
                "  the whole tick by instruction class (vldr pc: literal-pool constants, "
                "vldr/vstr sp: spills): " + ", ".join(f"{k} {v:.0f}" for k, v in top)
            )
        else:
            print("Cortex-M4F: arm-none-eabi-gcc or qemu-arm not installed, not measured")


if __name__ == "__main__":
    main()
