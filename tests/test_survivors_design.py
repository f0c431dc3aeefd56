"""Oracles for two design mutations that survived ``check`` and the suite (issue 20): the
Sec. 4.4 limit-cycle threshold at one count included (``>=``), and the batch interpreter
executing CasADi's ``OP_LE`` as ``<``."""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_array_equal

from servoforge.design.interp_batch import vm_eval
from servoforge.design.sec44 import PDRun, PDSettings

Q = 2 * np.pi / 65536  # encoder quantum [rad]


def _run(counts: np.ndarray) -> PDRun:
    """A PD run whose encoder reading is ``counts`` (the physics fields do not enter the
    limit-cycle test)."""
    st = PDSettings()
    t = np.arange(counts.size) * st.servo_period
    z = np.zeros(counts.size)
    return PDRun("lugre", st, t, z, z, counts * Q, z, Q, 0.0)


def _window_pattern(levels: list[float]) -> np.ndarray:
    """2 s at 125 us at count 1000; over the final 0.5 s window 1000 + ``levels`` in turn,
    50 samples each, mirrored about the window's middle (so its least-squares line is
    flat: a symmetric pattern has no slope)."""
    st = PDSettings()
    t = np.arange(16001) * st.servo_period
    inside = t >= t[-1] - st.window  # the window, as the run selects it
    n = int(inside.sum())
    i = np.arange(n)
    d = np.minimum(i, n - 1 - i)  # distance from the nearer end: symmetric
    c = np.full(t.size, 1000.0)
    c[inside] = 1000.0 + np.array(levels)[(d // 50) % len(levels)]
    return c


def test_one_count_toggle_is_quantization_not_a_limit_cycle():
    """The module's definition: a reading toggling between two adjacent counts spans one
    count (quantization); more than one count is a limit cycle; zero counts and no creep is
    rest. The toggle is symmetric in time, so its least-squares line is flat."""
    toggle = _run(_window_pattern([0, 1]))
    # detrending a flat line: the span is one count to round-off of the fit (~1e-13)
    assert abs(toggle.oscillation_counts - 1.0) < 1e-9
    assert not toggle.limit_cycle and not toggle.at_rest
    two = _run(_window_pattern([0, 1, 2, 1]))
    assert abs(two.oscillation_counts - 2.0) < 1e-9
    assert two.limit_cycle
    rest = _run(np.full(16001, 1000.0))
    assert rest.oscillation_counts < 1e-9 and rest.at_rest and not rest.limit_cycle


#: CasADi's comparison and logic operations, as SX expressions of two scalars
_OPS = {
    "le": lambda x, y: x <= y,
    "ge": lambda x, y: x >= y,  # OP_LE with its operands swapped
    "lt": lambda x, y: x < y,
    "gt": lambda x, y: x > y,
    "eq": lambda x, y: x == y,
    "ne": lambda x, y: x != y,
    "and": ca.logic_and,
    "or": ca.logic_or,
    "not": lambda x, y: ca.logic_not(x),
    "if_else": lambda x, y: ca.if_else(x <= y, x, y),
    "fmin": ca.fmin,
    "fmax": ca.fmax,
}


@pytest.mark.parametrize("name", list(_OPS))
def test_vm_eval_matches_casadi_on_ties(name):
    """The batch interpreter against CasADi's own virtual machine, on every pair of a grid
    that includes equal operands (where <= and < differ) and zeros (the logic ops)."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [_OPS[name](x, y)])
    grid = [-2.0, -1.0, 0.0, 0.5, 1.0, 2.0]
    xs, ys = (np.array(v) for v in zip(*itertools.product(grid, grid), strict=True))
    want = np.array([float(f(a, b)) for a, b in zip(xs, ys, strict=True)])
    (got,) = vm_eval(f, [xs[None, :], ys[None, :]], (xs.size,))
    assert_array_equal(got[0], want)  # the same operation on the same operands: exact


def test_creep_is_removed_before_the_oscillation_is_measured():
    """A reading creeping 4 counts over the window (a straight line, t_end = 2 s): its
    least-squares line is the reading itself, so the oscillation is 0 counts and the creep
    4; the one-count toggle riding on the same creep still spans one count (the symmetric
    toggle has no slope of its own, so the fitted slope is the creep's)."""
    st = PDSettings()
    t = np.arange(16001) * st.servo_period
    creep = 4.0 * t / st.window  # counts
    ramp = _run(1000.0 + creep)
    # a line fitted to a line: round-off of polyfit on 4001 samples (~1e-12 counts)
    assert ramp.oscillation_counts < 1e-9
    assert abs(ramp.creep_counts - 4.0) < 1e-9
    assert not ramp.limit_cycle and not ramp.at_rest  # creeping: not at rest
    toggle = _run(_window_pattern([0, 1]) + creep)
    assert abs(toggle.oscillation_counts - 1.0) < 1e-9  # round-off of the fit, as above
    assert abs(toggle.creep_counts - 4.0) < 1e-9
    assert not toggle.limit_cycle
