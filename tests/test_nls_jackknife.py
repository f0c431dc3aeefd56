"""The cluster jackknife covariance of the NLS fit against its definition."""

from __future__ import annotations

import numpy as np

from servoforge.identify.nls import cluster_jackknife


def test_jackknife_equals_leave_one_block_out_refits():
    """For a linear least-squares problem the one-step leave-block-out shift is exact: the
    covariance equals (B-1)/B times the scatter of the B refits without one block each (to
    round-off: 1e-10 relative on a condition number ~10)."""
    rng = np.random.default_rng(7)
    n, p, nb = 600, 3, 12
    J = rng.standard_normal((n, p))
    y = J @ np.array([1.0, -2.0, 0.5]) + rng.standard_normal(n)
    x = np.linalg.lstsq(J, y, rcond=None)[0]
    r = J @ x - y  # residual at the solution: model - measurement
    blocks = np.array_split(np.arange(n), nb)
    xs = []
    for ix in blocks:
        keep = np.setdiff1d(np.arange(n), ix)
        xs.append(np.linalg.lstsq(J[keep], y[keep], rcond=None)[0])
    xs = np.array(xs)
    ref = (nb - 1) / nb * (xs - xs.mean(0)).T @ (xs - xs.mean(0))
    np.testing.assert_allclose(cluster_jackknife(J, r, blocks), ref, rtol=1e-10, atol=0)


def test_jackknife_is_not_shrunk_by_a_dominating_block():
    """One block carries most of the information on a parameter: the plain sandwich
    H^-1 (sum g g^T) H^-1 sees only that block's fitted (shrunk) residual; the jackknife
    is larger by more than 2x here (the ratio is ~1 / (1 - leverage)^2)."""
    rng = np.random.default_rng(3)
    n = 400
    J = np.ones((n, 1)) * 0.05
    J[:40] = 1.0  # block 0 dominates
    y = J[:, 0] * 2.0 + rng.standard_normal(n)
    x = np.linalg.lstsq(J, y, rcond=None)[0]
    r = J @ x - y
    blocks = np.array_split(np.arange(n), 10)
    H = J.T @ J
    Hi = np.linalg.inv(H)
    meat = sum(np.outer(J[ix].T @ r[ix], J[ix].T @ r[ix]) for ix in blocks)
    plain = float((Hi @ meat @ Hi)[0, 0])
    assert float(cluster_jackknife(J, r, blocks)[0, 0]) > 2 * plain
