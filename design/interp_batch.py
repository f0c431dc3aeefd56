"""The successive interpolator over a whole point sequence, vectorized in NumPy.

The streaming Functions of :func:`~servoforge.design.interp.build_stream` are the definition
(and what is compiled to C). For a whole file, evaluating them once per servo sample costs
the CasADi virtual machine's per-call overhead. Here their *instruction lists* are executed
with NumPy, every instruction once over all segments or all samples at once
(:func:`vm_eval`): the same operations, on the same operands, in the same order, so the
results are those of the streaming Functions bit for bit (tested: at most 4 ulp allowed).

The update is a recursion in form only: the state after update ``k`` depends on the state
before it through the last two points, the last V, U and rest flag, and the flags started and
ended, so it depends on the point sequence within a few updates back. :func:`stream_states`
guesses those carried entries in NumPy, evaluates the update for all ``k`` at once from
them, and repeats while any input state changed; a fixed point is exactly the sequential
recursion (each state is the update of the one before, from the same initial state), and
with the guess it is reached in one pass.

The axes are independent, and the ``n_axes`` Functions repeat the one-axis operations row by
row, so the one-axis Functions are run over (axis, segment, sample) instances.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from .interp import StreamFunctions

__all__ = ["vm_eval", "stream_states", "stream_samples"]


def _as_float(x):
    return x.astype(float)


# CasADi's scalar operations (casadi_math.hpp) as NumPy operations on arrays of instances.
# The arithmetic ones write into the output slot's own buffer.
_UFUNC2: dict[int, np.ufunc] = {
    ca.OP_ADD: np.add,
    ca.OP_SUB: np.subtract,
    ca.OP_MUL: np.multiply,
    ca.OP_DIV: np.divide,
}
_BINARY: dict[int, Callable] = {
    ca.OP_FMAX: np.fmax,
    ca.OP_FMIN: np.fmin,
    ca.OP_POW: np.power,
    ca.OP_CONSTPOW: np.power,
    ca.OP_LT: lambda x, y: _as_float(x < y),
    ca.OP_LE: lambda x, y: _as_float(x <= y),
    ca.OP_EQ: lambda x, y: _as_float(x == y),
    ca.OP_NE: lambda x, y: _as_float(x != y),
    ca.OP_AND: lambda x, y: _as_float((x != 0) & (y != 0)),
    ca.OP_OR: lambda x, y: _as_float((x != 0) | (y != 0)),
    ca.OP_IF_ELSE_ZERO: lambda x, y: np.where(x == 0, 0.0, y),
    ca.OP_COPYSIGN: np.copysign,
    ca.OP_ATAN2: np.arctan2,
    ca.OP_HYPOT: np.hypot,
}
_UNARY: dict[int, Callable] = {
    ca.OP_ASSIGN: np.copy,  # a copy: a slot's own buffer is never shared with another
    ca.OP_NEG: np.negative,
    ca.OP_TWICE: lambda x: x + x,  # casadi: 2*x (the same value)
    ca.OP_SQ: lambda x: x * x,
    ca.OP_INV: lambda x: 1.0 / x,
    ca.OP_FABS: np.abs,
    ca.OP_SQRT: np.sqrt,
    ca.OP_NOT: lambda x: _as_float(x == 0),
    ca.OP_SIGN: np.sign,
    ca.OP_FLOOR: np.floor,
    ca.OP_CEIL: np.ceil,
    ca.OP_EXP: np.exp,
    ca.OP_LOG: np.log,
    ca.OP_SIN: np.sin,
    ca.OP_COS: np.cos,
}


def vm_eval(
    f: ca.Function,
    args: Sequence[np.ndarray],
    shape: tuple[int, ...],
    out: Sequence[np.ndarray] | None = None,
    pool: dict | None = None,
) -> list[np.ndarray]:
    """Evaluate an SX Function's instruction list over an array of instances at once.

    Parameters
    ----------
    f
        A ``casadi.Function`` of SX expressions.
    args
        Per input: an array ``(nnz, ...)`` whose items ``args[k][nz]`` broadcast to
        ``shape``. Broadcasting keeps an operation on values that depend on fewer dimensions
        (a segment's coefficients, a sample's ``tau``) as small as its operands.
    shape
        Shape of the instance array (e.g. ``(samples, segments)``).
    out
        Optional arrays ``(nnz, *shape)`` to write the outputs into.
    pool
        Optional dict that keeps the work buffers between calls of the same shape.

    Returns
    -------
    list of ndarray
        Per output, ``(nnz, *shape)``.

    Raises
    ------
    NotImplementedError
        For an operation this evaluator does not know (callers fall back to the Function).

    Notes
    -----
    The instruction list is decoded once and planned once per set of operand shapes: each
    arithmetic instruction whose result has the full shape writes into its work slot's own
    buffer (``out=``), so the loop allocates nothing; values never share a buffer.
    """
    full = tuple(shape)
    item_shapes = tuple(np.shape(a[0]) if len(a) else () for a in args)
    steps, nw, nout = _plan(f, item_shapes, full)
    own = pool.setdefault((id(f), full), [None] * nw) if pool is not None else [None] * nw
    w: list = [None] * nw
    outs = list(out) if out is not None else [np.empty((n, *full)) for n in nout]
    for kind, fn, o, a, b in steps:
        if kind == 0:  # full-size arithmetic into the slot's own buffer
            buf = own[o]
            if buf is None:
                buf = own[o] = np.empty(full)
            w[o] = fn(w[a], w[b], out=buf)
        elif kind == 1:  # smaller arithmetic or logic
            w[o] = fn(w[a], w[b])
        elif kind == 2:
            w[o] = fn(w[a])
        elif kind == 3:  # input nonzero b of argument a
            w[o] = args[a][b]
        elif kind == 4:  # output a, nonzero b
            outs[a][b] = w[o]
        else:  # constant
            w[o] = fn
    return outs


_PLANS: dict[tuple, tuple] = {}

#: Work buffers of :func:`stream_samples` kept between calls: buffers this large come fresh
#: from the system on every allocation, and touching new pages costs more than the work.
_POOL: dict = {}


def _plan(f: ca.Function, item_shapes: tuple, full: tuple) -> tuple[list, int, list[int]]:
    """Return the instruction list of ``f`` as steps for :func:`vm_eval` (cached).

    The instruction list of ``f`` as steps for :func:`vm_eval`, with each step's result
    shape worked out once for these operand shapes (cached).
    """
    key = (id(f), item_shapes, full)
    hit = _PLANS.get(key)
    if hit is not None and hit[0] is f:
        return hit[1]
    prog, nw, nout = _program(f)
    shp: list = [()] * nw
    steps = []
    for op, o, i, c in prog:
        if op == ca.OP_CONST:
            steps.append((5, c, o[0], 0, 0))
            shp[o[0]] = ()
        elif op == ca.OP_INPUT:
            steps.append((3, None, o[0], i[0], i[1]))
            shp[o[0]] = item_shapes[i[0]]
        elif op == ca.OP_OUTPUT:
            steps.append((4, None, i[0], o[0], o[1]))
        elif op in _UFUNC2 or op in _BINARY:
            res = np.broadcast_shapes(shp[i[0]], shp[i[1]])
            if op in _UFUNC2 and res == full:
                steps.append((0, _UFUNC2[op], o[0], i[0], i[1]))
            else:
                steps.append((1, _UFUNC2.get(op) or _BINARY[op], o[0], i[0], i[1]))
            shp[o[0]] = res
        elif op in _UNARY:
            steps.append((2, _UNARY[op], o[0], i[0], 0))
            shp[o[0]] = shp[i[0]]
        else:
            raise NotImplementedError(f"CasADi operation {op} in {f.name()}")
    val = (steps, nw, nout)
    _PLANS[key] = (f, val)  # keeps f alive, so its id is not reused
    return val


def _read_nonzeros(f: ca.Function, arg: int) -> np.ndarray:
    """Return the nonzeros of input ``arg`` that ``f``'s instructions read."""
    prog = _program(f)[0]
    return np.array(sorted({i[1] for op, _, i, _ in prog if op == ca.OP_INPUT and i[0] == arg}))


_PROGRAMS: dict[int, tuple] = {}


def _program(f: ca.Function) -> tuple[list, int, list[int]]:
    """Return the decoded instruction list of ``f`` (cached: reading it through SWIG is slow)."""
    key = id(f)
    hit = _PROGRAMS.get(key)
    if hit is not None and hit[0] is f:
        return hit[1]
    prog = []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        c = np.float64(f.instruction_constant(k)) if op == ca.OP_CONST else None
        i = () if op == ca.OP_CONST else tuple(f.instruction_input(k))
        prog.append((op, tuple(f.instruction_output(k)), i, c))
    val = (prog, f.sz_w(), [f.nnz_out(k) for k in range(f.n_out())])
    _PROGRAMS[key] = (f, val)  # keeps f alive, so its id is not reused
    return val


def stream_states(
    fs: StreamFunctions, x0: np.ndarray, x_in: np.ndarray, r_in: np.ndarray, e_in: np.ndarray
) -> np.ndarray:
    """Every state of the one-axis ``fs.update`` for every axis, all updates at once.

    ``fs`` is built for one axis (the axes are independent, and the ``n_axes`` Functions
    repeat the one-axis operations row by row, so the values are the same). ``x0``
    ``(n_axes,)``; ``x_in``, ``r_in`` ``(n_axes, U)``; ``e_in`` ``(U,)``. Returns
    ``(n_state, n_axes, U + 1)``, the initial states (``fs.init(x0)``) first: equal to
    ``fs.update.mapaccum`` over the same inputs, axis by axis.

    The carried part of every state is first guessed in NumPy (:func:`_guess`); the update
    is then evaluated for all columns, and again while any column's input state changed.
    The result is the fixed point ``S[k + 1] = update(S[k])``, ``S[0] = init(x0)``, i.e. the
    sequential recursion, whatever the guess; a good guess makes it a single pass.
    """
    if fs.n_axes != 1:
        raise ValueError("stream_states takes the one-axis Functions")
    na, U = x_in.shape
    ns = fs.n_state
    S = np.empty((ns, na, U + 1))
    (S[:, :, 0],) = vm_eval(fs.init, [np.asarray(x0, dtype=float)[None, :]], (na,))
    _guess(fs, x0, x_in, r_in, e_in, S[:, :, 1:].reshape(ns * na, U))
    read = _read_nonzeros(fs.update, 0)  # the state entries the update depends on
    args = [None, x_in[None], r_in[None], np.asarray(e_in, dtype=float)[None, None, :]]
    for _ in range(U + 1):
        args[0] = S[:, :, :U]
        (new,) = vm_eval(fs.update, args, (na, U))
        moved = np.any(new[read] != S[read, :, 1:])
        S[:, :, 1:] = new
        if not moved:
            break  # a fixed point: S[:, :, k + 1] = update(S[:, :, k]) for every k
    return S


def _guess(fs: StreamFunctions, x0, x_in, r_in, e_in, out: np.ndarray) -> None:
    """Write a NumPy guess of the states into ``out``.

    Write into ``out`` (``(n_axes * n_state, U)``, column-major nonzeros) the states'
    carried entries as the update's algebra gives them, in NumPy. Approximate: CasADi
    simplifies some expressions (e.g. ``(q1 + d/4) - q1`` to ``d/4``), so a few values may
    differ in the last bits; the coefficient entries are left as they are (the update does
    not read them).
    """
    from .interp import A1, ENDED, Q1, Q2, R2, STARTED, V1, XS

    cfg = fs.config
    na, U = x_in.shape
    T = cfg.Tsu
    ended = np.maximum.accumulate(e_in > 0.5)
    # the point each update receives: after the end, the previous Q2 (the last live point)
    if ended.any():
        last = np.maximum.accumulate(np.where(ended, -1, np.arange(U)))
        p = np.where(last >= 0, x_in[:, np.maximum(last, 0)], x0[:, None])
    else:
        p = x_in
    if cfg.start == "corrected":
        q2s = x0 + (p[:, 0] - x0) / 4
    else:
        q2s = x0 + (x0 + p[:, 0]) / 4
    live0 = not ended[0]  # update 1 is the start (Eq. 2.26) unless the stream ended at once
    q2b = np.empty((na, U))  # Q2 before update k: the previous point
    q2b[:, 0] = x0
    q2b[:, 1:] = p[:, :-1]
    q1n = q2b.copy()  # Q1 after update k
    if live0:
        q1n[:, 0] = q2s
    q1 = np.empty((na, U))  # Q1 before update k
    q1[:, 0] = x0
    q1[:, 1:] = q1n[:, :-1]
    d1 = q2b - q1
    if live0:  # CasADi simplifies (q1 + (p - q1)/4) - q1 to (p - q1)/4
        d1[:, 0] = (p[:, 0] - x0) / 4 if cfg.start == "corrected" else q2s - x0
    d2 = p - q1
    r2 = np.empty((na, U))
    r2[:, 0] = r_in[:, 0] if live0 else 0.0
    r2[:, 1:] = np.where(ended[:-1], 1.0, r_in[:, :-1])
    is_rest = r2 > 0.5
    if cfg.auto_rest:
        is_rest |= (np.abs(d1) <= cfg.rest_tol) | (np.abs(d2 - d1) <= cfg.rest_tol)
    Vn = d2 / (2 * T)
    Vn[is_rest] = 0.0
    Un = (d2 - 2 * d1) / T**2
    Un[is_rest] = 0.0

    def put(col: int, val) -> None:
        out[col * na : (col + 1) * na] = val

    put(XS, q1)
    put(Q1, q1n)
    put(Q2, p)
    put(V1, Vn)
    put(A1, Un)
    put(R2, np.where(ended, 1.0, r_in))
    put(STARTED, 1.0)
    put(ENDED, ended.astype(float))


def stream_samples(
    fs: StreamFunctions,
    S: np.ndarray,
    i: np.ndarray,
    *,
    jerk: bool = True,
    block: int = 8192,
    out: Sequence[np.ndarray] | None = None,
) -> list[np.ndarray]:
    """Return the one-axis ``fs.sample`` (and ``fs.sample_jerk``) of states ``S`` at samples ``i``.

    ``S`` ``(n_state, n_axes, n_seg)``, ``i`` ``(m,)``: returns x, v, a (and j), each
    ``(m, n_axes, n_seg)`` (written into ``out`` if given, e.g. views of the final layout);
    evaluated over ``block`` segments at a time (the work buffers stay small).
    """
    if fs.n_axes != 1:
        raise ValueError("stream_samples takes the one-axis Functions")
    _, na, nseg = S.shape
    m = i.size
    fns = [fs.sample] + ([fs.sample_jerk] if jerk else [])
    res = list(out) if out is not None else [np.empty((m, na, nseg)) for _ in range(3 + jerk)]
    ii = np.asarray(i, dtype=float)[None, :, None, None]  # (nnz = 1, samples, 1, 1)
    pool = _POOL if m * na * min(block, nseg) * 8 >= 1 << 17 else {}
    if len(_POOL) > 8:
        _POOL.clear()  # at most a few shapes' buffers are kept
    for s0 in range(0, nseg, block):
        sl = slice(s0, min(s0 + block, nseg))
        # instances (samples, axes, segments): the long, contiguous axis innermost
        state = S[:, None, :, sl]  # (nnz, 1, axes, segments)
        shape = (m, na, sl.stop - sl.start)
        vm_eval(fns[0], [state, ii], shape, out=[r[None, :, :, sl] for r in res[:3]], pool=pool)
        if jerk:
            vm_eval(fns[1], [state, ii], shape, out=[res[3][None, :, :, sl]], pool=pool)
    return res
