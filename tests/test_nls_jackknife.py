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


def test_whole_log_clusters_cover_a_log_level_error_that_blocks_within_logs_miss():
    """A constant per log (a drive disturbance slower than the log) on top of white noise:
    the mean's 95 % interval from whole-log clusters covers the truth near 95 % of the
    time, blocks within the logs (which count the constant as independent per block)
    cover it far less (seeded Monte Carlo, 400 draws: the binomial SE of a 0.95 rate is
    0.011, so 0.90 is 4.5 SE below it)."""
    from types import SimpleNamespace

    from servoforge.identify.nls.statistics import residual_clusters

    rng = np.random.default_rng(7)
    n_logs, n = 12, 200
    probs = [SimpleNamespace(t=np.arange(n) * 1e-3) for _ in range(n_logs)]
    sizes = [n] * n_logs
    J = np.ones((n_logs * n, 1))
    cover = {"log": 0, "block": 0}
    for _ in range(400):
        y = np.repeat(rng.normal(0, 1.0, n_logs), n) + rng.normal(0, 1.0, n_logs * n)
        mu = y.mean()
        r = y - mu  # the residual at the least-squares solution
        for key, block in (("log", None), ("block", 0.02)):
            cl = residual_clusters(probs, sizes, r, block)
            se = float(np.sqrt(cluster_jackknife(J, r, cl)[0, 0]))
            cover[key] += abs(mu) <= 1.96 * se
    assert cover["log"] / 400 >= 0.90
    assert cover["block"] / 400 <= 0.6
    # the clusters: one per log by default; the [fit] block rule otherwise
    cl = residual_clusters(probs, sizes, np.zeros(n_logs * n), None)
    assert [len(c) for c in cl] == sizes and cl[1][0] == n
    assert len(residual_clusters(probs, sizes, rng.normal(size=n_logs * n), 0.02)) > n_logs
    # too few logs for a jackknife over them (one log: no variance at all): the blocks
    few = residual_clusters(probs[:1], sizes[:1], rng.normal(size=n), None)
    assert len(few) == n // 100  # DEFAULT_BLOCK 0.1 s of white noise at 1 ms: 100 samples
