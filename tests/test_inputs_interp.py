"""The vectorized batch interpolator against the streaming Functions it executes.

``interpolate(method="vectorized")`` runs the instruction lists of ``build_stream``'s
Functions in NumPy over all segments and samples at once; ``method="stream"`` calls the
Functions through CasADi. They must agree within 4 ulp (in practice: bit for bit, the same
operations in the same order)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from servoforge.design import interp_batch
from servoforge.design.interp import InterpConfig, build_stream, interpolate


def _points(K: int, na: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = np.cumsum(rng.normal(scale=1e-2, size=(K, na)), axis=0) + 1e3  # far from 0: ulps
    X[K // 3 : K // 3 + 4] = X[K // 3]  # a held goal: automatic rest points
    R = np.zeros((K, na), bool)
    R[K // 2] = True  # a user rest flag
    return X, R


@pytest.mark.parametrize(
    ("cfg", "K", "na"),
    [
        (InterpConfig(), 200, 2),
        (InterpConfig(N=1), 50, 1),
        (InterpConfig(N=3, start="printed"), 60, 3),
        (InterpConfig(auto_rest=False, Ts=2e-3 / 8), 40, 2),
        (InterpConfig(), 2, 1),  # the shortest sequence
    ],
)
def test_vectorized_within_4_ulp_of_the_streaming_functions(cfg, K, na):
    X, R = _points(K, na, seed=K)
    fast = interpolate(X, cfg, rest=R, t0=0.5, hold=7)
    ref = interpolate(X, cfg, rest=R, t0=0.5, hold=7, method="stream")
    for name in ("t", "x", "v", "a", "j"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert a.shape == b.shape, name
        np.testing.assert_array_max_ulp(a, b, maxulp=4)
    np.testing.assert_array_equal(fast.point_index, ref.point_index)


def test_states_fixed_point_from_a_bad_guess(monkeypatch):
    # the iteration, not the NumPy guess, makes the states right: from a zero guess it must
    # still reach the mapaccum recursion exactly, axis by axis
    cfg = InterpConfig()
    X, R = _points(30, 2, seed=4)
    fs = build_stream(cfg, 1)
    U = X.shape[0] + 2
    xin = np.vstack([X[1:], np.repeat(X[-1:], 3, axis=0)]).T
    rin = np.hstack([R[1:].T.astype(float), np.zeros((2, 3))])
    ein = np.r_[np.zeros(U - 3), np.ones(3)]

    def zero_guess(fs, x0, x, r, e, out):
        out[:] = 0.0

    monkeypatch.setattr(interp_batch, "_guess", zero_guess)
    S = interp_batch.stream_states(fs, X[0], xin, rin, ein)  # (n_state, axes, U + 1)
    for ax in range(2):
        acc = fs.update.mapaccum("acc", U)(fs.init(X[0, ax]), xin[ax], rin[ax], ein[None, :])
        ref = np.array(acc).reshape(U, fs.n_state).T
        np.testing.assert_array_equal(S[:, ax, 1:], ref)


def test_unknown_operation_falls_back_to_the_functions(monkeypatch):
    X, R = _points(20, 1, seed=1)
    monkeypatch.setattr(interp_batch, "_UFUNC2", {})  # ADD/SUB/MUL/DIV unknown
    monkeypatch.setattr(interp_batch, "_PROGRAMS", {})
    r = interpolate(X, rest=R)
    ref = interpolate(X, rest=R, method="stream")
    np.testing.assert_array_equal(r.x, ref.x)
    x = ca.SX.sym("x")
    with pytest.raises(NotImplementedError):
        interp_batch.vm_eval(ca.Function("f", [x], [x + 1]), [np.zeros((1, 3))], (3,))


def test_no_jerk_asked_none_computed():
    X, _ = _points(10, 1, seed=2)
    r = interpolate(X, jerk=False)
    assert r.j is None
    np.testing.assert_array_equal(r.a, interpolate(X).a)
