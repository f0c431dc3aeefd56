"""The velocity pre-treatment of Sec. 4.3.4 (1): backward difference and Eqs. 4.27-4.29.

The thesis filters the backward-difference velocity with a first-order low-pass run forward
in time (Eq. 4.27, delay ~tau), the same filter run backward in time (Eq. 4.28, advance ~tau),
and takes the arithmetic mean of the two outputs (Eq. 4.29). The delays cancel to first order.
This is *not* ``scipy.signal.filtfilt``, which runs the filter forward and then runs it
backward over the forward output (a cascade, squared magnitude response); here each pass
sees the raw signal (a parallel combination), so each pass is done with
``scipy.signal.lfilter`` and the outputs averaged.

Both passes start from the first sample they see (v_f(0) = x(0), v_b(n) = x(n)), the
steady-state initial condition, so a log that starts at rest has no start-up transient.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

__all__ = ["backward_difference", "forward_pass", "backward_pass", "fb_average"]


def backward_difference(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """v(k) = (x(k) - x(k-1)) / (t(k) - t(k-1)), v(0) = v(1) (Fig. 4.16's velocity)."""
    x = np.asarray(x, dtype=float)
    v = np.empty_like(x)
    # block by block: the same quotients as np.diff(x) / np.diff(t), without two full-length
    # temporaries (logs of millions of samples)
    for s in range(1, x.size, _BLOCK):
        e = min(s + _BLOCK, x.size)
        np.subtract(x[s:e], x[s - 1 : e - 1], out=v[s:e])
        v[s:e] /= t[s:e] - t[s - 1 : e - 1]
    v[0] = v[1] if v.size > 1 else 0.0
    return v


def _coef(dt: float, tau: float) -> float:
    if dt <= 0 or tau <= 0:
        raise ValueError("sample period and time constant must be positive")
    return math.exp(-dt / tau)


#: Samples filtered per lfilter call; the state is carried between blocks (zi -> zf), which
#: is the same recursion as one call over the whole signal, without its temporaries.
_BLOCK = 1 << 20


def _passes(x: np.ndarray, a: float, *, reverse: bool):
    """Yield (start, stop, y) of the first-order pass over ``x`` block by block."""
    n = x.size
    bounds = [(s, min(s + _BLOCK, n)) for s in range(0, n, _BLOCK)]
    z = None
    for s, e in reversed(bounds) if reverse else bounds:
        blk = x[s:e][::-1] if reverse else x[s:e]
        if z is None:
            z = [a * blk[0]]
        y, z = lfilter([1.0 - a], [1.0, -a], blk, zi=z)
        yield s, e, (y[::-1] if reverse else y)


def forward_pass(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Eq. 4.27: v_f(k) = a v_f(k-1) + (1 - a) x(k), a = exp(-T_samp/tau), v_f(0) = x(0)."""
    x = np.asarray(x, dtype=float)
    a = _coef(dt, tau)
    out = np.empty_like(x)
    for s, e, y in _passes(x, a, reverse=False):
        out[s:e] = y
    return out


def backward_pass(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Eq. 4.28: v_b(k) = a v_b(k+1) + (1 - a) x(k), run from the last sample, v_b(n) = x(n)."""
    x = np.asarray(x, dtype=float)
    a = _coef(dt, tau)
    out = np.empty_like(x)
    for s, e, y in _passes(x, a, reverse=True):
        out[s:e] = y
    return out


def fb_average(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Eq. 4.29: the mean of the forward (4.27) and backward (4.28) passes."""
    x = np.asarray(x, dtype=float)
    out = forward_pass(x, dt, tau)
    a = _coef(dt, tau)
    for s, e, y in _passes(x, a, reverse=True):
        out[s:e] += y  # in place, block by block: the same 0.5 (f + b)
    out *= 0.5
    return out
