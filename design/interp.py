"""Successive 3-point interpolation of position commands (thesis chapter 2, Eqs. 2.1-2.29).

A high-order controller emits position points ``X(k)`` every ``Tsu`` (2 ms in Table 2.1); the
servo runs every ``Ts`` (125 us), ``n = Tsu/Ts`` samples per command period. Between two points
the servo plays one polynomial *segment*, built by the thesis's three policies:

1. velocity and acceleration commands at a point from three points (Eqs. 2.2-2.3);
2. the acceleration is moved from ``U(k)`` to ``U(k+1)`` along the normalized integral
   ``B(t) = int_0^t f / int_0^Tsu f`` of the basic function ``f = t^2N (t - Tsu)^2N`` (Eq. 2.1);
3. the velocity error and then the position error at the segment's end are removed with the
   same ``B`` (its derivatives vanish at both ends, so corrections do not disturb each other).

Each segment therefore ends exactly on ``X(k+1), V(k+1), U(k+1)``; it is a polynomial of degree
``4N + 3`` in time. For ``2N = 4`` the normalization is ``630 / Tsu^9`` (Eq. 2.7). The equations
the OCR text lost (2.9, 2.11-2.12, 2.14, 2.17-2.18, 2.21-2.23) are derived symbolically in
:func:`derive_segment`.

Start, end and rest
-------------------
* Start (Eq. 2.26, erratum 3 of the thesis notes): when ``X(1)`` arrives the servo does not
  wait for ``X(2)``; it plays ``X(0) -> X_new(1)`` with ``X_asp(2) = X(1)`` and
  ``X_new(1) = X(0) + (X_asp(2) - X(0))/4``. The thesis prints ``X(0) + (X(0) + X_asp(2))/4``,
  which is not translation-invariant (it agrees only when ``X(0) = 0``); ``start="printed"``
  reproduces it for the check.
* End (Eq. 2.27): when the stream ends the next point is taken equal to the last one, as often as
  needed; two such virtual points bring the output to rest on the last point, then it holds.
* Rest (Eqs. 2.28-2.29): a point in rest time gets zero velocity and acceleration commands. The
  thesis needs rest points known in advance (``rest=`` flags); :class:`InterpConfig` also detects
  them (a point within ``rest_tol`` of its previous or its next point, the virtual end points
  included) unless ``auto_rest=False``.

Time base and delay
-------------------
Point ``X(j)`` arrives at ``t = j Tsu``. Segment ``P(j-1) -> P(j)`` of the (start-processed)
point sequence ``P = X(0), X_new(1), X(1), X(2), ...`` is played during ``[j Tsu, (j+1) Tsu]``,
so the output passes through ``X(j)`` at ``(j + 2) Tsu``: a constant delay of two command
periods for every point, ``X(0)`` held until ``Tsu`` when motion starts. Output sample ``m`` is
the command for ``t = m Ts`` in this (real-time) base; subtract :attr:`InterpConfig.delay` to put
it on the points' own time base.

Streaming form
--------------
:func:`build_stream` returns CasADi Functions over a fixed-size state (a matrix, one row per
axis): ``init(x0) -> state``, ``update(state, x, rest, end) -> state`` once per command period,
``sample(state, i) -> (x, v, a)`` for servo sample ``i = 0..n-1`` of the current segment (a
Horner evaluation of the segment polynomial in ``i/n``). Positions in the state are the segment
start (absolute) plus coefficients relative to it, so single precision stays accurate far from
the origin. :func:`interpolate` (whole files) runs these same Functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import casadi as ca
import numpy as np

__all__ = [
    "InterpConfig",
    "SegmentShape",
    "StreamFunctions",
    "InterpResult",
    "basic_function_integral_coeffs",
    "derive_segment",
    "segment_shape",
    "build_stream",
    "interpolate",
    "point_commands",
]

# --- symbolic derivation ---------------------------------------------------------------------


def _integ(c: list) -> list:
    """Coefficients of ``int_0^t p`` (lowest first), exactly, term by term (SX or Fraction)."""
    return [0 * c[0]] + [ci / (i + 1) for i, ci in enumerate(c)]


def _deriv(c: list) -> list:
    return [i * ci for i, ci in enumerate(c)][1:] or [0 * c[0]]


def _poly(c: list, t):
    out = 0 * c[0]
    for ci in reversed(c):
        out = out * t + ci
    return out


def _basic_coeffs(N: int, T):
    """Coefficients of ``f = t^2N (t - T)^2N`` in ``t`` (lowest first), by the binomial theorem.

    Exact (integer multiples of powers of ``T``); ``poly_coeff`` of the product gives the same
    expressions up to rounding (tested) but through derivatives, which leaves noise of 1e-13.
    """
    n2 = 2 * N
    return [0 * T] * n2 + [math.comb(n2, k) * (-T) ** (n2 - k) for k in range(n2 + 1)]


def basic_function_integral_coeffs(N: int, Tsu: float = 1.0) -> np.ndarray:
    """Coefficients (lowest degree first) of ``int_0^t f`` for ``f = t^2N (t - Tsu)^2N``.

    For ``N = 2`` and ``Tsu = 1``, ``630`` times these is ``[0]*5 + [126, -420, 540, -315, 70]``
    (Eq. 2.7).
    """
    _check_N(N)
    exact = _integ(_basic_coeffs(N, Fraction(1)))
    return np.array([float(c) * Tsu ** (4 * N + 1 - m) for m, c in enumerate(exact)])


def _check_N(N: int) -> None:
    if not isinstance(N, int | np.integer) or N < 1:
        raise ValueError(f"N must be a natural number (>= 1), got {N!r}")


def _position_coeffs(N: int, T, X0, V0, U0, X1, V1, U1) -> list:
    """Coefficients in ``t`` (lowest first) of the segment's position, Eqs. 2.8-2.25.

    Generic over the number type: CasADi SX (symbolic, :func:`derive_segment`) or
    :class:`fractions.Fraction` (exact rationals, :func:`segment_shape`).
    """
    F = _integ(_basic_coeffs(N, T))
    norm = _poly(F, T)
    cB = [c / norm for c in F]
    cB1 = _integ(cB)
    cB2 = _integ(cB1)
    dU = U1 - U0
    V_err = V1 - (V0 + U0 * T + dU * _poly(cB1, T))  # Eq. 2.15 with 2.13
    X_err = X1 - (X0 + V0 * T + U0 * T**2 / 2 + dU * _poly(cB2, T)) - V_err * _poly(cB1, T)
    deg = len(cB2) - 1
    zero = 0 * X0
    base = [X0, V0, U0 / 2] + [zero] * (deg - 2)
    cB1 = cB1 + [zero]
    cB = cB + [zero] * 2
    return [base[m] + dU * cB2[m] + V_err * cB1[m] + X_err * cB[m] for m in range(deg + 1)]


def derive_segment(N: int = 2) -> dict:
    """Return the segment equations of Section 2.3.2, derived symbolically for general ``N``.

    Symbols: ``t`` (time in the segment), ``Tsu``, the start ``X0, V0, U0`` and end ``X1, V1,
    U1`` commands. Returns SX expressions keyed by what they are (the thesis's equation numbers
    in brackets where the OCR text lost them):

    ``f`` (2.1), ``norm`` = int_0^Tsu f, ``B`` normalized integral of f, ``U_delta`` (2.9),
    ``a_REF`` (2.10), ``V_a``, ``X_a`` (2.11-2.12), ``V_real``, ``X_real`` at Tsu (2.13-2.14),
    ``V_err`` (2.15), ``V_REF``, ``a_v``, ``X_v`` (2.16-2.18), ``X_err`` (2.19), ``X_REF``,
    ``V_x``, ``a_x`` (2.20-2.22), ``a_T``, ``V_T``, ``X_T`` (2.23-2.25), ``X_T_coeffs`` (the
    position polynomial's coefficients in ``t``, lowest first), and the symbols themselves.
    Every polynomial is carried as its coefficient list and integrated term by term, exactly.
    """
    _check_N(N)
    t, T = ca.SX.sym("t"), ca.SX.sym("Tsu")
    X0, V0, U0, X1, V1, U1 = (ca.SX.sym(s) for s in ("X0", "V0", "U0", "X1", "V1", "U1"))
    cf = _basic_coeffs(N, T)
    F = _integ(cf)  # int_0^t f (coefficients in t, expressions in Tsu)
    norm = _poly(F, T)  # int_0^Tsu f
    cB = [c / norm for c in F]  # B(t): 0 -> 1 with 2N vanishing derivatives at both ends
    cB1 = _integ(cB)  # int_0^t B
    cB2 = _integ(cB1)
    B, B1, B2 = _poly(cB, t), _poly(cB1, t), _poly(cB2, t)
    dB, ddB = _poly(_deriv(cB), t), _poly(_deriv(_deriv(cB)), t)
    B1T, B2T = _poly(cB1, T), _poly(cB2, T)
    # Policy 2: acceleration from U0 to U1 along B (2.8-2.12)
    U_delta = (U1 - U0) * B
    V_a = (U1 - U0) * B1
    X_a = (U1 - U0) * B2
    V_real = V0 + U0 * T + (U1 - U0) * B1T
    X_real = X0 + V0 * T + U0 * T**2 / 2 + (U1 - U0) * B2T
    # Policy 3: velocity error (2.15-2.18)
    V_err = V1 - V_real
    V_REF = V_err * B
    a_v = V_err * dB
    X_v = V_err * B1
    # Policy 3: position error (2.19-2.22)
    X_err = X1 - X_real - V_err * B1T
    X_REF = X_err * B
    V_x = X_err * dB
    a_x = X_err * ddB
    a_T = U0 + U_delta + a_v + a_x
    V_T = V0 + U0 * t + V_a + V_REF + V_x
    X_T = X0 + V0 * t + U0 * t**2 / 2 + X_a + X_v + X_REF
    X_T_coeffs = _position_coeffs(N, T, X0, V0, U0, X1, V1, U1)
    return dict(
        t=t,
        Tsu=T,
        X0=X0,
        V0=V0,
        U0=U0,
        X1=X1,
        V1=V1,
        U1=U1,
        f=_poly(cf, t),
        norm=norm,
        B=B,
        U_delta=U_delta,
        a_REF=U0 + U_delta,
        V_a=V_a,
        X_a=X_a,
        V_real=V_real,
        X_real=X_real,
        V_err=V_err,
        V_REF=V_REF,
        a_v=a_v,
        X_v=X_v,
        X_err=X_err,
        X_REF=X_REF,
        V_x=V_x,
        a_x=a_x,
        a_T=a_T,
        V_T=V_T,
        X_T=X_T,
        X_T_coeffs=X_T_coeffs,
    )


@dataclass(frozen=True)
class SegmentShape:
    """The segment polynomial in normalized time ``tau = t/Tsu`` for one ``N``.

    Attributes
    ----------
    N
        Half the exponent of the basic function (``2N = 4`` in the thesis).
    degree
        Degree of the position polynomial, ``4N + 3``.
    matrix
        ``(degree, 5)`` array ``M``: the coefficients ``c_1..c_degree`` (``c_0 = 0``) of the
        relative position ``x(tau) - X0 = sum c_m tau^m`` are ``M @ [X1 - X0, V0 Tsu, U0 Tsu^2,
        V1 Tsu, U1 Tsu^2]``.
    norm
        ``int_0^1 tau^2N (tau - 1)^2N dtau = (2N)!^2/(4N+1)!`` (1/630 for N = 2).
    """

    N: int
    degree: int
    matrix: np.ndarray
    norm: float


@lru_cache(maxsize=8)
def segment_shape(N: int = 2) -> SegmentShape:
    """Coefficient map of the segment polynomial at ``Tsu = 1``, in exact rational arithmetic.

    The same code path as the symbolic :func:`derive_segment` (tested equal to it), run on
    :class:`fractions.Fraction` so that large ``N`` loses nothing to cancellation.
    """
    _check_N(N)
    one, zero = Fraction(1), Fraction(0)
    deg = 4 * N + 3
    cols = []
    for k in range(5):  # the map is linear in w = [X1, V0, U0, V1, U1] (Tsu = 1, X0 = 0)
        w = [one if j == k else zero for j in range(5)]
        c = _position_coeffs(N, one, zero, w[1], w[2], w[0], w[3], w[4])
        if len(c) != deg + 1 or c[0] != 0:
            raise AssertionError("segment polynomial must have degree 4N+3 and start at X0")
        cols.append([float(ci) for ci in c[1:]])
    M = np.array(cols).T
    norm = float(_poly(_integ(_basic_coeffs(N, one)), one))
    return SegmentShape(N=N, degree=deg, matrix=M, norm=norm)


# --- configuration -----------------------------------------------------------------------------


@dataclass(frozen=True)
class InterpConfig:
    """Settings of the successive interpolator.

    Parameters
    ----------
    Tsu
        Command period [s] (Table 2.1: 2 ms), > 0.
    Ts
        Servo period [s] (Table 2.1: 125 us); ``Tsu/Ts`` must be an integer >= 1.
    N
        Basic function ``t^2N (t - Tsu)^2N``; ``N >= 2`` makes the jerk continuous.
    auto_rest
        Detect rest points (within ``rest_tol`` of the previous or the next point) and give
        them zero velocity and acceleration (Eqs. 2.28-2.29). Off: only user flags count.
    rest_tol
        Absolute tolerance of the rest detection, in position units, >= 0.
    start
        ``"corrected"`` (``X0 + (X_asp(2) - X0)/4``) or ``"printed"`` (Eq. 2.26 as printed,
        ``X0 + (X0 + X_asp(2))/4``; only to show erratum 3).
    """

    Tsu: float = 2e-3
    Ts: float = 125e-6
    N: int = 2
    auto_rest: bool = True
    rest_tol: float = 1e-9
    start: str = "corrected"

    def __post_init__(self) -> None:
        for name in ("Tsu", "Ts"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number of seconds, got {v!r}")
        _check_N(self.N)
        ratio = self.Tsu / self.Ts
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ValueError(
                f"Tsu/Ts must be an integer >= 1, got {self.Tsu!r}/{self.Ts!r} = {ratio:.9g}"
            )
        if not (math.isfinite(self.rest_tol) and self.rest_tol >= 0):
            raise ValueError(f"rest_tol must be >= 0, got {self.rest_tol!r}")
        if self.start not in ("corrected", "printed"):
            raise ValueError(f"start must be 'corrected' or 'printed', got {self.start!r}")

    @property
    def n(self) -> int:
        """Servo samples per command period, ``Tsu/Ts`` (16 for Table 2.1)."""
        return int(round(self.Tsu / self.Ts))

    @property
    def delay(self) -> float:
        """Constant delay from a point's arrival to the output passing through it: 2 Tsu."""
        return 2 * self.Tsu


# --- streaming Functions ---------------------------------------------------------------------

# State columns (one row per axis). C0.. are the relative segment coefficients c_1..c_deg.
XS, Q1, Q2, V1, A1, R2, STARTED, ENDED, C0 = range(9)


@dataclass(frozen=True)
class StreamFunctions:
    """CasADi Functions of the streaming interpolator for ``n_axes`` independent axes.

    Attributes
    ----------
    init
        ``init(x0[n_axes]) -> state[n_axes, n_state]``: at rest on ``x0``.
    update
        ``update(state, x[n_axes], rest[n_axes], end) -> state``: a point arrived (``end = 0``)
        or the stream has ended (``end = 1``, ``x`` ignored). ``rest`` flags the arriving
        point as in rest time (the thesis's known-in-advance rule; 0 or 1). Call it once per
        command period; after the end keep calling it with ``end = 1``: the first such call
        completes the last segment, the second brings the output to rest on the last point,
        and from the third on the state holds it exactly (all coefficients zero).
    sample
        ``sample(state, i) -> (x, v, a)``: commands at servo sample ``i`` (0..n-1, may be
        fractional) of the segment the last update started.
    sample_jerk
        ``sample_jerk(state, i) -> j``: the jerk, for the continuity checks.
    config, n_axes, n_state
        What they were built for.
    """

    init: ca.Function
    update: ca.Function
    sample: ca.Function
    sample_jerk: ca.Function
    config: InterpConfig
    n_axes: int
    n_state: int

    @property
    def functions(self) -> list[ca.Function]:
        """All four Functions (for code generation)."""
        return [self.init, self.update, self.sample, self.sample_jerk]


def build_stream(config: InterpConfig | None = None, n_axes: int = 1) -> StreamFunctions:
    """Build the streaming interpolator Functions (see the module docstring).

    All logic (start, end, rest) is branch-free (``if_else``), so CasADi's C code generation
    emits the Functions unchanged; ``Tsu``, ``n``, ``N``, the rest rule and the start formula
    are compiled in as constants.

    Parameters
    ----------
    config
        The interpolator settings (default :class:`InterpConfig`).
    n_axes
        Axes interpolated together.

    Returns
    -------
    StreamFunctions
        The init, update and sample Functions and their state layout.
    """
    cfg = config or InterpConfig()
    if n_axes < 1:
        raise ValueError("n_axes must be >= 1")
    return _build_stream(cfg, int(n_axes))


@lru_cache(maxsize=32)
def _build_stream(cfg: InterpConfig, n_axes: int) -> StreamFunctions:
    shape = segment_shape(cfg.N)
    deg = shape.degree
    T = cfg.Tsu
    n = cfg.n
    ns = C0 + deg
    sfx = "" if n_axes == 1 else f"_{n_axes}"

    # init
    x0 = ca.SX.sym("x0", n_axes)
    cols = [ca.SX.zeros(n_axes) for _ in range(ns)]
    cols[XS] = cols[Q1] = cols[Q2] = x0
    cols[STARTED] = ca.SX.zeros(n_axes)
    init = ca.Function(
        f"interp_init{sfx}", [x0], [ca.horzcat(*cols)], ["x0"], ["state"], {"cse": True}
    )

    # update
    S = ca.SX.sym("state", n_axes, ns)
    x = ca.SX.sym("x", n_axes)
    rest = ca.SX.sym("rest", n_axes)
    end = ca.SX.sym("end")
    q1, q2, v0, a0 = S[:, Q1], S[:, Q2], S[:, V1], S[:, A1]
    r2, started = S[:, R2], S[:, STARTED]
    ended = ca.fmax(S[:, ENDED], end * ca.SX.ones(n_axes))
    p = ca.if_else(ended, q2, x)  # Eq. 2.27: after the end, the next point equals the last
    first = (1 - started) * (1 - ended)  # X(1) arrives: start processing (Eq. 2.26)
    if cfg.start == "corrected":
        q2s = q1 + (p - q1) / 4
    else:
        q2s = q1 + (q1 + p) / 4
    d1 = ca.if_else(first, q2s - q1, q2 - q1)  # segment length, relative to its start q1
    d2 = p - q1
    r_here = ca.if_else(first, rest, r2)  # user rest flag of the segment's end point
    if cfg.auto_rest:
        tol = cfg.rest_tol
        auto = ca.logic_or(ca.fabs(d1) <= tol, ca.fabs(d2 - d1) <= tol)
        is_rest = ca.logic_or(r_here > 0.5, auto)
    else:
        is_rest = r_here > 0.5
    Vn = d2 / (2 * T)  # Eq. 2.2 (relative positions: same differences)
    Un = (d2 - 2 * d1) / T**2  # Eq. 2.3
    Vn = ca.if_else(is_rest, 0, Vn)  # Eqs. 2.28-2.29
    Un = ca.if_else(is_rest, 0, Un)
    w = ca.horzcat(d1, v0 * T, a0 * T**2, Vn * T, Un * T**2)  # rows: axes
    C = ca.mtimes(w, ca.DM(shape.matrix.T))  # (n_axes, deg)
    new = [None] * ns
    new[XS] = q1
    new[Q1] = ca.if_else(first, q2s, q2)  # absolute, not q1 + d1: no rounding drift
    new[Q2] = p
    new[V1] = Vn
    new[A1] = Un
    new[R2] = ca.if_else(ended, ca.SX.ones(n_axes), rest)
    new[STARTED] = ca.SX.ones(n_axes)
    new[ENDED] = ended
    for m in range(deg):
        new[C0 + m] = C[:, m]
    update = ca.Function(
        f"interp_update{sfx}",
        [S, x, rest, end],
        [ca.horzcat(*new)],
        ["state", "x", "rest", "end"],
        ["state_next"],
        {"cse": True},
    )

    # sample: Horner in tau = i/n for x, v, a
    S2 = ca.SX.sym("state", n_axes, ns)
    i = ca.SX.sym("i")
    tau = i / n
    c = [S2[:, C0 + m] for m in range(deg)]  # c_1..c_deg

    def horner(coefs: list) -> ca.SX:
        out = coefs[-1]
        for cm in reversed(coefs[:-1]):
            out = out * tau + cm
        return out

    prel = horner(c) * tau
    vel = horner([(m + 1) * c[m] for m in range(deg)]) / T
    acc = horner([(m + 2) * (m + 1) * c[m + 1] for m in range(deg - 1)]) / T**2
    jerk = horner([(m + 3) * (m + 2) * (m + 1) * c[m + 2] for m in range(deg - 2)]) / T**3
    sample = ca.Function(
        f"interp_sample{sfx}",
        [S2, i],
        [S2[:, XS] + prel, vel, acc],
        ["state", "i"],
        ["x", "v", "a"],
        {"cse": True},
    )
    sample_jerk = ca.Function(
        f"interp_sample_jerk{sfx}", [S2, i], [jerk], ["state", "i"], ["j"], {"cse": True}
    )
    return StreamFunctions(init, update, sample, sample_jerk, cfg, n_axes, ns)


# --- batch form --------------------------------------------------------------------------------


@dataclass(frozen=True)
class InterpResult:
    """Interpolated commands of a whole point sequence.

    Attributes
    ----------
    t
        Output times [s], real-time base: ``t0 + m Ts`` (a point arriving at ``t0 + j Tsu`` is
        passed at ``t0 + (j + 2) Tsu``).
    x, v, a, j
        ``(len(t), n_axes)`` position, velocity, acceleration and jerk commands (``j`` is
        None if :func:`interpolate` was asked for no jerk).
    point_index
        Output sample index at which the output passes point ``j``: ``(j + 2) n`` (``0`` for
        ``X(0)``, held from the start).
    config
        The settings used.
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray | None
    point_index: np.ndarray
    config: InterpConfig

    @property
    def t_aligned(self) -> np.ndarray:
        """Output times on the points' own time base (``t - 2 Tsu``)."""
        return self.t - self.config.delay


def _as_2d(points: np.ndarray) -> np.ndarray:
    X = np.asarray(points, dtype=float)
    if X.ndim == 1:
        X = X[:, None]
    if X.ndim != 2:
        raise ValueError("points must be a (K,) or (K, n_axes) array")
    if X.shape[0] < 2:
        raise ValueError(f"need at least 2 points, got {X.shape[0]}")
    if not np.all(np.isfinite(X)):
        raise ValueError("points must be finite")
    return X


def interpolate(
    points: np.ndarray,
    config: InterpConfig | None = None,
    *,
    rest: np.ndarray | None = None,
    t0: float = 0.0,
    hold: int = 0,
    method: str = "vectorized",
    jerk: bool = True,
) -> InterpResult:
    """Interpolate a whole sequence of points (the batch form of the streaming Functions).

    Parameters
    ----------
    points
        ``(K,)`` or ``(K, n_axes)`` positions ``X(0..K-1)`` at ``t0 + j Tsu``; ``K >= 2``.
    config
        Interpolator settings (default: Table 2.1, ``N = 2``, automatic rest detection).
    rest
        Optional ``(K,)`` or ``(K, n_axes)`` booleans: points known to be in rest time.
    t0
        Time of ``X(0)`` [s].
    hold
        Extra samples of the held final point after the output has come to rest.
    method
        ``"vectorized"``: the streaming Functions' instructions executed by NumPy over all
        segments and samples at once (:mod:`~servoforge.design.interp_batch`; the same
        values); ``"stream"``: the Functions called through CasADi (``mapaccum`` over the
        updates, ``map`` over the samples), the reference.
    jerk
        Also compute the jerk (``InterpResult.j``; None with ``jerk=False``, vectorized only).

    Returns
    -------
    InterpResult
        Samples ``m = 0 .. (K + 2) n + hold`` (from ``(K + 2) n`` on the output holds).
    """
    cfg = config or InterpConfig()
    X = _as_2d(points)
    K, na = X.shape
    R = (
        np.zeros_like(X)
        if rest is None
        else np.broadcast_to(np.asarray(rest, dtype=float).reshape(K, -1), X.shape)
    )
    if method == "vectorized":
        try:
            return _interpolate_vectorized(X, R, cfg, t0, hold, jerk)
        except NotImplementedError:
            # an operation the NumPy evaluator does not know: run the Functions themselves
            method = "stream"
    if method != "stream":
        raise ValueError(f"method must be 'vectorized' or 'stream', got {method!r}")
    fs = build_stream(cfg, na)
    n, ns = cfg.n, fs.n_state
    # updates: the K-1 points, two end updates that bring the output to rest, and a third
    # that starts a segment at rest (all coefficients zero), so the final sample and the hold
    # are exactly the last point with v = a = 0
    U = K - 1 + 3
    xin = np.vstack([X[1:], np.repeat(X[-1:], 3, axis=0)]).T  # (na, U)
    rin = np.hstack([R[1:].T, np.zeros((na, 3))])
    ein = np.r_[np.zeros(K - 1), np.ones(3)][None, :]
    states = fs.update.mapaccum("interp_batch", U)(fs.init(X[0]), xin, rin, ein)
    S = np.hstack([np.array(fs.init(X[0])), np.array(states)])  # (na, ns (U + 1))
    # state k is S[:, k ns:(k + 1) ns]; as blocks (U + 1, na, ns)
    blocks = np.transpose(S.reshape(na, U + 1, ns), (1, 0, 2))
    # sample every segment state (the initial hold and the K+1 segments) at i = 0..n-1,
    # then the final state at i = 0 for the hold
    reps = [n] * U + [hold + 1]
    idx = np.concatenate([np.arange(n, dtype=float)] * U + [np.zeros(hold + 1)])
    S_rep = np.hstack([np.tile(blocks[k], (1, r)) for k, r in enumerate(reps)])
    m = idx.size
    xo, vo, ao = fs.sample.map(m, "serial")(S_rep, idx[None, :])
    jo = fs.sample_jerk.map(m, "serial")(S_rep, idx[None, :])
    x, v, a, j = (np.array(q).T for q in (xo, vo, ao, jo))
    t = t0 + np.arange(m) * cfg.Ts
    pidx = np.array([0] + [(j + 2) * n for j in range(1, K)])
    return InterpResult(t, x, v, a, j, pidx, cfg)


def _interpolate_vectorized(X, R, cfg: InterpConfig, t0: float, hold: int, jerk: bool):
    """:func:`interpolate` through :mod:`~servoforge.design.interp_batch` (the same values)."""
    from .interp_batch import stream_samples, stream_states

    K, na = X.shape
    fs = build_stream(cfg, 1)  # axes are independent: the one-axis Functions, per axis
    n, U = cfg.n, K - 1 + 3
    xin = np.vstack([X[1:], np.repeat(X[-1:], 3, axis=0)]).T
    rin = np.hstack([R[1:].T, np.zeros((na, 3))])
    ein = np.r_[np.zeros(K - 1), np.ones(3)]
    S = stream_states(fs, X[0], xin, rin, ein)  # (n_state, n_axes, U + 1)
    # results as (n_axes, samples) rows, filled through views in the (segment, i) order of
    # the samples, returned transposed (sample-major views, no copy). The final state (at
    # rest) is sampled with the others; its i = 0 sample starts the hold, repeated.
    M = U * n + hold + 1
    rows = [np.empty((na, max(M, (U + 1) * n))) for _ in range(3 + jerk)]
    body = [r[:, : (U + 1) * n].reshape(na, U + 1, n).transpose(2, 0, 1) for r in rows]
    stream_samples(fs, S, np.arange(n, dtype=float), jerk=jerk, out=body)
    for r in rows:
        r[:, U * n + 1 : M] = r[:, U * n : U * n + 1]
    outs = [r[:, :M].T for r in rows]
    x, v, a = outs[:3]
    j = outs[3] if jerk else None
    t = t0 + np.arange(x.shape[0]) * cfg.Ts
    pidx = np.array([0] + [(k + 2) * n for k in range(1, K)])
    return InterpResult(t, x, v, a, j, pidx, cfg)


def point_commands(
    points: np.ndarray,
    config: InterpConfig | None = None,
    *,
    rest: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity and acceleration commands at the points (Eqs. 2.2-2.3, 2.26-2.29), directly.

    An independent NumPy twin of what :func:`build_stream`'s update computes: returns the
    start-processed point sequence ``P`` (``X(0), X_new(1), X(1), ..., X(K-1), X(K-1)``) and
    its ``V``, ``U`` commands, shape ``(K + 3, n_axes)``; ``V = U = 0`` at the first and the
    last two (the virtual end points).
    """
    cfg = config or InterpConfig()
    X = _as_2d(points)
    K, na = X.shape
    R = (
        np.zeros(X.shape, bool)
        if rest is None
        else np.broadcast_to(np.asarray(rest, bool).reshape(K, -1), X.shape)
    )
    T = cfg.Tsu
    if cfg.start == "corrected":
        p1 = X[0] + (X[1] - X[0]) / 4
    else:
        p1 = X[0] + (X[0] + X[1]) / 4
    P = np.vstack([X[0], p1, X[1:], X[-1], X[-1]])
    Rp = np.vstack([np.ones(na, bool), R[1], R[1:], np.ones((2, na), bool)])
    V = np.zeros_like(P)
    U = np.zeros_like(P)
    for j in range(1, P.shape[0] - 1):
        V[j] = (P[j + 1] - P[j - 1]) / (2 * T)
        U[j] = (P[j + 1] - 2 * P[j] + P[j - 1]) / T**2
        rest_j = Rp[j].copy()
        if cfg.auto_rest:
            rest_j |= np.abs(P[j] - P[j - 1]) <= cfg.rest_tol
            rest_j |= np.abs(P[j + 1] - P[j]) <= cfg.rest_tol
        V[j][rest_j] = 0.0
        U[j][rest_j] = 0.0
    return P, V, U
