"""The log-level term of the NLS covariance against its definition and by Monte Carlo."""

from __future__ import annotations

import numpy as np

from servoforge.identify.nls.statistics import cluster_jackknife, log_level_covariance


def _logs(n_logs: int, n: int, per_log: int) -> tuple[list[int], list[np.ndarray]]:
    sizes = [n] * n_logs
    blocks = [k * n + ix for k in range(n_logs) for ix in np.array_split(np.arange(n), per_log)]
    return sizes, blocks


def test_log_level_term_is_whole_log_refits_beyond_block_refits():
    """For linear least squares the one-step leave-out shifts are exact: the term equals
    sum_l (D_l D_l^T - sum_{b in l} D_b D_b^T), D the refit without log l (block b) minus
    the full solution, its negative eigenvalues clipped (brute-force refits, 1e-9 relative:
    round-off on a condition number ~10); logs of one block add nothing."""
    rng = np.random.default_rng(4)
    n_logs, n, p = 12, 120, 3
    sizes, blocks = _logs(n_logs, n, 4)
    J = rng.standard_normal((n_logs * n, p))
    y = J @ np.array([1.0, -2.0, 0.5]) + np.repeat(rng.normal(0, 0.5, n_logs), n)
    y += rng.standard_normal(y.size)
    x = np.linalg.lstsq(J, y, rcond=None)[0]
    r = J @ x - y

    def refit_without(ix):
        keep = np.setdiff1d(np.arange(y.size), ix)
        return np.linalg.lstsq(J[keep], y[keep], rcond=None)[0] - x

    ref = np.zeros((p, p))
    for k in range(n_logs):
        own = [b for b in blocks if k * n <= b[0] < (k + 1) * n]
        d = refit_without(np.concatenate(own))
        ref += np.outer(d, d) - sum(np.outer(e, e) for e in map(refit_without, own))
    w, V = np.linalg.eigh(ref)
    ref = (V * np.maximum(w, 0)) @ V.T
    got, share = log_level_covariance(J, r, blocks, sizes)
    # the shift is -(refit - x) in the jackknife's sign convention; outer products agree
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    assert set(share) <= set(range(n_logs)) and abs(sum(share.values()) - 1.0) < 1e-12
    one = [np.arange(k * n, (k + 1) * n) for k in range(n_logs)]
    got, share = log_level_covariance(J, r, one, sizes)
    assert not np.any(got) and share == {}
    # fewer logs than a jackknife over logs needs (MIN_LOG_CLUSTERS): no term
    few = [b for b in blocks if b[0] < 9 * n]
    got, share = log_level_covariance(J[: 9 * n], r[: 9 * n], few, sizes[:9])
    assert not np.any(got) and share == {}


def test_log_level_term_without_a_shift_where_a_log_alone_determines_a_direction():
    """A parameter that only log 0 sees: leaving that log out leaves it undetermined (H - H_0
    is round-off, 1.7e-13 of H's 322 here), so the log gives no shift along it instead of
    the round-off's inverse (the relative cut of a pseudo-inverse of H - H_0 alone kept it:
    SEs of 1e16 on a closed-loop fit); the term is finite and zero."""
    rng = np.random.default_rng(8)
    n_logs, n = 12, 333
    sizes, blocks = _logs(n_logs, n, 4)
    J = np.zeros((n_logs * n, 1))
    J[:n, 0] = rng.standard_normal(n)
    assert 0 < abs(float((J.T @ J - J[:n].T @ J[:n])[0, 0])) < 1e-12
    y = J[:, 0] * 0.5 + np.repeat(rng.normal(0, 0.3, n_logs), n) + rng.standard_normal(n_logs * n)
    x = np.linalg.lstsq(J, y, rcond=None)[0]
    r = J @ x - y
    got, share = log_level_covariance(J, r, blocks, sizes)
    assert np.all(np.isfinite(got)) and float(got[0, 0]) == 0.0 and share == {}


def test_log_level_term_restores_coverage_of_an_error_the_blocks_of_a_log_share():
    """The mean of 12 logs, each with its own constant (std 0.2, 5.7x the white noise's
    share of a log's mean) on top of white noise, four blocks per log: the block jackknife
    alone covers the truth in 302 of 400 seeded draws (75 %: it counts the constant as
    independent per block, its variance 1/3 of the true one, P(|Z| < 1.96 / sqrt 3) = 74 %),
    with the log-level term in 376 (94 %), near the whole-log jackknife's ~92 % (11 degrees
    of freedom with the normal quantile); 0.88 is 3 binomial SE (0.013) below that."""
    rng = np.random.default_rng(11)
    n_logs, n = 12, 200
    sizes, blocks = _logs(n_logs, n, 4)
    sens = np.ones((n_logs * n, 1))
    cover = {"blocks": 0, "with term": 0}
    for _ in range(400):
        y = 0.3 + np.repeat(rng.normal(0, 0.2, n_logs), n) + rng.normal(0, 1.0, n_logs * n)
        mu = float(y.mean())
        r = mu - y
        H = sens.T @ sens
        cb = cluster_jackknife(sens, r, blocks, H)[0, 0]
        cl = log_level_covariance(sens, r, blocks, sizes, H)[0][0, 0]
        cover["blocks"] += abs(mu - 0.3) <= 1.96 * np.sqrt(cb)
        cover["with term"] += abs(mu - 0.3) <= 1.96 * np.sqrt(cb + cl)
    assert cover["blocks"] / 400 <= 0.8
    assert cover["with term"] / 400 >= 0.88


def test_log_level_term_is_small_where_the_blocks_are_independent():
    """White noise only: the whole-log and the blocks' shifts agree on average; the clipped
    sum still adds to the block jackknife's variance (measured 19 % on average over 200
    seeded draws, SEs ~9 % wider where no log-level error exists: the price of the clip)."""
    rng = np.random.default_rng(5)
    n_logs, n = 12, 200
    sizes, blocks = _logs(n_logs, n, 4)
    sens = np.ones((n_logs * n, 1))
    ratios = []
    for _ in range(200):
        y = rng.normal(0, 1.0, n_logs * n)
        r = y.mean() - y
        cb = cluster_jackknife(sens, r, blocks)[0, 0]
        cl = log_level_covariance(sens, r, blocks, sizes)[0][0, 0]
        ratios.append(cl / cb)
    assert 0.0 < np.mean(ratios) < 0.3
