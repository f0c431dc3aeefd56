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


def _offset_logs(rng, n_logs, n, tau, sens=None):
    """Logs whose residual is an offset plus a constant per log (std ``tau``) and white
    noise; ``sens``: each log's sensitivity to the offset (default 1)."""
    from types import SimpleNamespace

    sens = np.ones(n_logs) if sens is None else np.asarray(sens)
    probs = [SimpleNamespace(t=np.arange(n) * 1e-3, rig=SimpleNamespace(name="fixed"))] * n_logs
    J = np.repeat(sens, n)[:, None]
    y = J[:, 0] * (0.3 + np.repeat(rng.normal(0, tau, n_logs), n)) + rng.normal(0, 1.0, n_logs * n)
    mu = float(np.linalg.lstsq(J, y, rcond=None)[0][0])
    return probs, J, J[:, 0] * mu - y, mu


def test_log_constant_term_restores_the_coverage_that_blocks_within_logs_lose():
    """The offset of 12 logs, each with its own constant torque (std tau = 0.2, 5.7x the
    white noise's share of a log's mean) on top of white noise: blocks within the logs alone
    cover the truth in 205 of 400 seeded draws (51 %); with each log's constant as one
    cluster in 362 (90.5 %). The variance is estimated from 12 logs and used with the normal
    quantile, so ~92 % is what an exact variance estimate of 11 degrees of freedom gives
    (t_11 at 0.975 is 2.20, not 1.96); 0.88 is 3 binomial SE (0.013) below that. The RMS of
    the logs' constants it reports is within 15 % of tau on average (measured 0.99 tau)."""
    from servoforge.identify.nls.statistics import log_disturbance_covariance, residual_clusters

    rng = np.random.default_rng(11)
    n_logs, n, tau = 12, 200, 0.2
    cover = {"blocks": 0, "with term": 0}
    taus = []
    for _ in range(400):
        probs, J, r, mu = _offset_logs(rng, n_logs, n, tau, rng.uniform(0.5, 2.0, n_logs))
        blocks = residual_clusters(probs, [n] * n_logs, r, 0.02)
        H = J.T @ J
        cb = cluster_jackknife(J, r, blocks, H)
        cd, t_hat, used = log_disturbance_covariance(
            probs, ["offset@fixed"], J, H, r, blocks, np.ones(1)
        )
        assert used == n_logs
        taus.append(t_hat)
        cover["blocks"] += abs(mu - 0.3) <= 1.96 * np.sqrt(cb[0, 0])
        cover["with term"] += abs(mu - 0.3) <= 1.96 * np.sqrt(cb[0, 0] + cd[0, 0])
    assert cover["blocks"] / 400 <= 0.7
    assert cover["with term"] / 400 >= 0.88
    assert abs(np.mean(taus) / tau - 1) <= 0.15


def test_log_constant_term_is_zero_without_an_offset_or_a_block_and_small_without_one():
    """No offset column: no term (the logs' constant torque is what an offset would fit);
    a log of one block is its own cluster already: no term. White noise only: each log's
    d_l^2 - V_l is clipped at 0 about half the time and the term adds < 60 % to the
    offset's variance on average (measured 43 %: the clipped estimate's positive bias, SEs
    ~20 % wider where no log-level error exists: the price of estimating it per log)."""
    from servoforge.identify.nls.statistics import log_disturbance_covariance, residual_clusters

    rng = np.random.default_rng(5)
    n_logs, n = 12, 200
    ratios = []
    for _ in range(100):
        probs, J, r, _mu = _offset_logs(rng, n_logs, n, 0.0)
        blocks = residual_clusters(probs, [n] * n_logs, r, 0.02)
        H = J.T @ J
        cb = cluster_jackknife(J, r, blocks, H)
        cd, t_hat, _ = log_disturbance_covariance(probs, ["Tc"], J, H, r, blocks, np.ones(1))
        assert t_hat == 0.0 and not np.any(cd)
        one = [np.arange(k * n, (k + 1) * n) for k in range(n_logs)]
        cd, _, _ = log_disturbance_covariance(probs, ["offset@fixed"], J, H, r, one, np.ones(1))
        assert not np.any(cd)
        cd, t_hat, _ = log_disturbance_covariance(
            probs, ["offset@fixed"], J, H, r, blocks, np.ones(1)
        )
        ratios.append(cd[0, 0] / cb[0, 0])
    assert 0.0 < np.mean(ratios) < 0.6


def test_log_constant_is_the_log_residual_beyond_the_fitted_offset():
    """Closed form: 12 logs of equal sensitivity, each a constant delta_l and noise 1e-6 of
    it, two blocks per log. Each log's constant beyond the fitted offset (the mean) is
    (delta_l - mean) / sqrt(1 - h), h = 1/12 its leverage (CR2), and all of it is log-level
    (the within-log noise is taken about the log's own constant): the reported RMS equals
    sqrt(mean((delta - mean)^2) / (1 - 1/12)) to 1e-4 (the noise's share is ~1e-6). Counting
    the constant as within-log noise would halve c_l^2 here (two blocks)."""
    from types import SimpleNamespace

    from servoforge.identify.nls.statistics import log_disturbance_covariance, residual_clusters

    rng = np.random.default_rng(2)
    n_logs, n = 12, 200
    probs = [SimpleNamespace(t=np.arange(n) * 1e-3, rig=SimpleNamespace(name="fixed"))] * n_logs
    delta = rng.normal(0, 1.0, n_logs)
    y = np.repeat(delta, n) + 1e-6 * rng.normal(size=n_logs * n)
    J = np.ones((n_logs * n, 1))
    r = J[:, 0] * y.mean() - y
    blocks = residual_clusters(probs, [n] * n_logs, r, 0.1)
    assert len(blocks) == 2 * n_logs
    _, rms, used = log_disturbance_covariance(
        probs, ["offset@fixed"], J, J.T @ J, r, blocks, np.ones(1)
    )
    ref = np.sqrt(np.mean((delta - delta.mean()) ** 2) / (1 - 1 / n_logs))
    assert used == n_logs
    np.testing.assert_allclose(rms, ref, rtol=1e-4)
