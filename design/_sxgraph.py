"""Walk and rebuild the instruction graph of SX expressions (private helper of design/).

:func:`~servoforge.design.friction_comp.shared_reciprocals` and
:func:`~servoforge.design.mfc.feedforward.angle_sum_trig` both rewrite a few operations of
an expression graph and rebuild the rest node for node; this is the walk they share.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class SXGraph:
    """The instructions of a CSE'd :class:`casadi.Function` over some SX expressions.

    ``ops[k]`` is instruction ``k``'s operation, ``ins[k]`` the instructions its operands
    come from (an output's: the instruction it copies).
    """

    f: ca.Function
    syms: list[ca.SX]
    outs: list[ca.SX]
    ops: dict[int, int]
    ins: dict[int, tuple[int, ...]]


def sx_graph(
    exprs: list[ca.SX],
    name: str,
    note: Callable[[int, tuple[int, ...], dict[int, int]], None] | None = None,
) -> SXGraph:
    """Read the instruction graph of ``exprs`` (common subexpressions merged).

    ``note(op, ins, ops)`` is called for each operation that is neither an input, a
    constant nor an output (to collect what the rewrite needs to know in advance).
    """
    outs = [ca.SX(e) for e in exprs]
    syms = ca.symvar(ca.vertcat(*[ca.vec(e) for e in outs])) if outs else []
    f = ca.Function(name, syms, [ca.vec(e) for e in outs], {"cse": True})
    slot: dict[int, int] = {}
    ins: dict[int, tuple[int, ...]] = {}
    ops: dict[int, int] = {}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        o, i = f.instruction_output(k), f.instruction_input(k)
        ops[k] = op
        if op in (ca.OP_INPUT, ca.OP_CONST):
            ins[k] = ()
        elif op == ca.OP_OUTPUT:
            ins[k] = (slot[i[0]],)
            continue
        else:
            ins[k] = tuple(slot[j] for j in i if j >= 0)
            if note is not None:
                note(op, ins[k], ops)
        slot[o[0]] = k
    return SXGraph(f, syms, outs, ops, ins)


def sx_rebuild(
    g: SXGraph,
    rewrite: Callable[[int, tuple[int, ...], dict[int, ca.SX]], ca.SX | None],
) -> list[ca.SX]:
    """Rebuild the expressions of ``g`` node for node, ``rewrite`` deciding per operation.

    ``rewrite(op, ins, val)`` returns the new node for an operation (``val``: the nodes
    built so far, by instruction) or None to rebuild it as it was.
    """
    f, ops, ins = g.f, g.ops, g.ins
    val: dict[int, ca.SX] = {}
    res = [ca.SX.zeros(f.nnz_out(j)) for j in range(f.n_out())]
    for k in range(f.n_instructions()):
        op, a = ops[k], ins[k]
        if op == ca.OP_INPUT:
            val[k] = g.syms[f.instruction_input(k)[0]]
        elif op == ca.OP_CONST:
            val[k] = ca.SX(f.instruction_constant(k))
        elif op == ca.OP_OUTPUT:
            o = f.instruction_output(k)
            res[o[0]][o[1]] = val[a[0]]
        elif (new := rewrite(op, a, val)) is not None:
            val[k] = new
        elif len(a) == 1:
            val[k] = ca.SX.unary(op, val[a[0]])
        else:
            val[k] = ca.SX.binary(op, val[a[0]], val[a[1]])
    return [ca.reshape(r, e.shape) for r, e in zip(res, g.outs, strict=True)]
