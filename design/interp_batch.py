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
evaluates the update for all ``k`` at once from the previous pass's states and repeats until
the states stop changing; a fixed point is exactly the sequential recursion (each state is
the update of the one before, from the same initial state), reached after a handful of
passes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from .interp import StreamFunctions

__all__ = ["vm_eval", "stream_states", "stream_samples"]


def _f(x):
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
    ca.OP_LT: lambda x, y: _f(x < y),
    ca.OP_LE: lambda x, y: _f(x <= y),
    ca.OP_EQ: lambda x, y: _f(x == y),
    ca.OP_NE: lambda x, y: _f(x != y),
    ca.OP_AND: lambda x, y: _f((x != 0) & (y != 0)),
    ca.OP_OR: lambda x, y: _f((x != 0) | (y != 0)),
    ca.OP_IF_ELSE_ZERO: lambda x, y: np.where(x == 0, 0.0, y),
    ca.OP_COPYSIGN: np.copysign,
    ca.OP_ATAN2: np.arctan2,
    ca.OP_HYPOT: np.hypot,
}
_UNARY: dict[int, Callable] = {
    ca.OP_ASSIGN: lambda x: x,
    ca.OP_NEG: np.negative,
    ca.OP_TWICE: lambda x: x + x,  # casadi: 2*x (the same value)
    ca.OP_SQ: lambda x: x * x,
    ca.OP_INV: lambda x: 1.0 / x,
    ca.OP_FABS: np.abs,
    ca.OP_SQRT: np.sqrt,
    ca.OP_NOT: lambda x: _f(x == 0),
    ca.OP_SIGN: np.sign,
    ca.OP_FLOOR: np.floor,
    ca.OP_CEIL: np.ceil,
    ca.OP_EXP: np.exp,
    ca.OP_LOG: np.log,
    ca.OP_SIN: np.sin,
    ca.OP_COS: np.cos,
}


def vm_eval(
    f: ca.Function, args: Sequence, shape: tuple[int, ...], out: Sequence | None = None
) -> list[np.ndarray]:
    """Evaluate an SX Function's instruction list over an array of instances at once.

    Parameters
    ----------
    f
        A ``casadi.Function`` of SX expressions.
    args
        Per input: a sequence indexed by nonzero (an array ``(nnz, ...)``, or a callable
        ``nz -> array``) whose items broadcast to ``shape``. Broadcasting keeps an operation
        on values that depend on fewer dimensions (a segment's coefficients, a sample's
        ``tau``) as small as its operands.
    shape
        Shape of the instance array (e.g. ``(samples, segments)``).
    out
        Optional arrays ``(nnz, *shape)`` to write the outputs into.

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
    Every work slot owns one full-size buffer that full-size results are written into
    (``out=``), so a long instruction list allocates nothing per instruction; values never
    share a buffer, so writing one never changes another.
    """
    prog, nw, nout = _program(f)
    w: list = [None] * nw
    own: list = [None] * nw
    outs = list(out) if out is not None else [np.empty((n, *shape)) for n in nout]
    full = tuple(shape)
    for op, o, i, c in prog:
        if op == ca.OP_CONST:
            w[o[0]] = c
        elif op == ca.OP_INPUT:
            a = args[i[0]]
            w[o[0]] = np.asarray(a(i[1]) if callable(a) else a[i[1]], dtype=float)
        elif op == ca.OP_OUTPUT:
            outs[o[0]][o[1]] = w[i[0]]
        elif op in _UFUNC2:
            x, y = w[i[0]], w[i[1]]
            xs, ys = x.shape, y.shape
            if xs == full or ys == full or np.broadcast_shapes(xs, ys) == full:
                buf = own[o[0]]
                if buf is None:
                    buf = own[o[0]] = np.empty(full)
                w[o[0]] = _UFUNC2[op](x, y, out=buf)
            else:
                w[o[0]] = _UFUNC2[op](x, y)
        elif op in _BINARY:
            w[o[0]] = _BINARY[op](w[i[0]], w[i[1]])
        elif op in _UNARY:
            w[o[0]] = np.array(_UNARY[op](w[i[0]]), dtype=float)
        else:
            raise NotImplementedError(f"CasADi operation {op} in {f.name()}")
    return outs


def _read_nonzeros(f: ca.Function, arg: int) -> np.ndarray:
    """The nonzeros of input ``arg`` that ``f``'s instructions read."""
    prog = _program(f)[0]
    return np.array(sorted({i[1] for op, _, i, _ in prog if op == ca.OP_INPUT and i[0] == arg}))


_PROGRAMS: dict[int, tuple] = {}


def _program(f: ca.Function) -> tuple[list, int, list[int]]:
    """The decoded instruction list of ``f`` (cached: reading it through SWIG is slow)."""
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
    """Every state of ``fs.update`` over an input sequence, all updates evaluated at once.

    ``x0`` ``(n_axes,)``; ``x_in``, ``r_in`` ``(n_axes, U)``; ``e_in`` ``(U,)``. Returns the
    ``(n_axes * n_state, U + 1)`` states in column-major nonzero order, the initial one first
    (``fs.init(x0)``): equal to ``fs.update.mapaccum`` over the same inputs.

    The carried part of every state is first guessed in NumPy (:func:`_guess`); the update
    is then evaluated for all columns, and again for the columns whose input state changed,
    until none does. The result is the fixed point ``S[k + 1] = update(S[k])``,
    ``S[0] = init(x0)``, i.e. the sequential recursion, whatever the guess; a good guess
    only makes the later passes short.
    """
    U = x_in.shape[1]
    init = np.asarray(fs.init(x0)).ravel(order="F")
    S = np.empty((init.size, U + 1))
    S[:, 0] = init
    S[:, 1:] = _guess(fs, x0, x_in, r_in, e_in)
    read = _read_nonzeros(fs.update, 0)  # the state entries the update depends on
    (new,) = vm_eval(fs.update, [S[:, :U], x_in, r_in, e_in[None, :]], (U,))
    moved = np.flatnonzero(np.any(new[read] != S[read, 1:], axis=0))
    S[:, 1:] = new
    cols = moved + 1  # the updates whose input state just changed
    for _ in range(U):
        cols = cols[cols < U]  # the last update feeds no other
        if cols.size == 0:
            break
        (new,) = vm_eval(
            fs.update, [S[:, cols], x_in[:, cols], r_in[:, cols], e_in[None, cols]], (cols.size,)
        )
        moved = np.flatnonzero(np.any(new[read] != S[read][:, cols + 1], axis=0))
        S[:, cols + 1] = new
        cols = cols[moved] + 1
    return S


def _guess(fs: StreamFunctions, x0, x_in, r_in, e_in) -> np.ndarray:
    """The states' carried columns as the update's algebra gives them (NumPy, approximately:
    CasADi simplifies some expressions, so a few values may differ in the last bits)."""
    from .interp import A1, ENDED, Q1, Q2, R2, STARTED, V1, XS

    cfg = fs.config
    na, U = x_in.shape
    T = cfg.Tsu
    ended = np.maximum.accumulate(e_in > 0.5)[None, :]
    # the point each update receives: after the end, the previous Q2 (the last point)
    last = np.maximum.accumulate(np.where(ended[0], -1, np.arange(U)))  # last live update
    p = np.where(last >= 0, x_in[:, np.maximum(last, 0)], x0[:, None])
    q2 = np.hstack([x0[:, None], p[:, :-1]])  # Q2 before update k
    first = np.zeros((1, U), bool)
    first[0, 0] = not ended[0, 0]
    q1 = np.empty((na, U))
    q1[:, 0] = x0
    if cfg.start == "corrected":
        q2s = x0 + (p[:, 0] - x0) / 4
    else:
        q2s = x0 + (x0 + p[:, 0]) / 4
    if U > 1:
        q1[:, 1] = np.where(first[0, 0], q2s, q2[:, 0])
        q1[:, 2:] = q2[:, 1:-1]
    d1 = np.where(first, (p - q1) / 4 if cfg.start == "corrected" else q2s[:, None] - q1, q2 - q1)
    d2 = p - q1
    r2 = np.hstack([np.zeros((na, 1)), np.where(ended[:, :-1], 1.0, r_in[:, :-1])])
    is_rest = np.where(first, r_in, r2) > 0.5
    if cfg.auto_rest:
        is_rest |= (np.abs(d1) <= cfg.rest_tol) | (np.abs(d2 - d1) <= cfg.rest_tol)
    Vn = np.where(is_rest, 0.0, d2 / (2 * T))
    Un = np.where(is_rest, 0.0, (d2 - 2 * d1) / T**2)
    G = np.zeros((na, fs.n_state, U))
    G[:, XS] = q1
    G[:, Q1] = np.where(first, q2s[:, None], q2)
    G[:, Q2] = p
    G[:, V1], G[:, A1] = Vn, Un
    G[:, R2] = np.where(ended, 1.0, r_in)
    G[:, STARTED] = 1.0
    G[:, ENDED] = ended
    return G.transpose(1, 0, 2).reshape(fs.n_state * na, U)  # column-major nonzeros


def stream_samples(
    fs: StreamFunctions,
    S: np.ndarray,
    i: np.ndarray,
    *,
    jerk: bool = True,
    block: int = 8192,
    out: Sequence[np.ndarray] | None = None,
) -> list[np.ndarray]:
    """``fs.sample`` (and ``fs.sample_jerk``) of every state ``S[:, s]`` at servo samples ``i``.

    ``S`` ``(n_axes * n_state, n_seg)``, ``i`` ``(m,)``: returns x, v, a (and j), each
    ``(n_axes, m, n_seg)`` (written into ``out`` if given, e.g. views of the final layout);
    evaluated over ``block`` segments at a time (the work buffers stay small).
    """
    nseg, m = S.shape[1], i.size
    na = fs.n_axes
    fns = [fs.sample] + ([fs.sample_jerk] if jerk else [])
    res = list(out) if out is not None else [np.empty((na, m, nseg)) for _ in range(3 + jerk)]
    ii = np.asarray(i, dtype=float)[None, :, None]  # (nnz = 1, samples, 1)
    for s0 in range(0, nseg, block):
        sl = slice(s0, min(s0 + block, nseg))
        # instances (samples, segments): the long, contiguous axis innermost
        state = S[:, None, sl]  # (nnz, 1, segments)
        shape = (m, sl.stop - sl.start)
        vm_eval(fns[0], [state, ii], shape, out=[r[:, :, sl] for r in res[:3]])
        if jerk:
            vm_eval(fns[1], [state, ii], shape, out=[res[3][:, :, sl]])
    return res
