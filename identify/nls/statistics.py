"""Uncertainty and diagnostics of a solved NLS problem (one law of one friction model).

Covariance: the cluster jackknife (CR3) sandwich over blocks within each log, each block
``BLOCK_TAUS`` integrated autocorrelation times of its log's residual long and at least
``[fit] block`` seconds (:func:`cluster_jackknife`, :func:`residual_clusters`; why:
:mod:`servoforge.identify.nls`),
plus what leaving out whole logs shows beyond leaving out their blocks
(:func:`log_level_covariance`: an error the blocks of a log share),
plus the fitted sine inputs' coefficient error propagated to first order
(:func:`input_error_covariance`), plus, where an offset is fitted, each log's own constant
torque error as one cluster (:func:`log_disturbance_covariance`: what a log does not show,
a drive disturbance slower than the log, which the blocks count as independent per block).
Determinedness: relative SE > 0.5, a load on a near-null right singular vector of the
column-normalized Jacobian, k3 below ``K3_COUNTS`` encoder counts. Model selection uses the
BIC on the effective sample size computed here.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .problems import LogProblem, log_residual
from .solver import GNSolution
from .variables import Par

__all__ = [
    "NLSFit",
    "Solved",
    "statistics",
    "not_moved",
    "cluster_jackknife",
    "residual_clusters",
    "log_level_covariance",
    "iat",
    "quantile",
]

#: k3 below this many counts of the finest position log is flagged undetermined.
K3_COUNTS = 5.0
#: A parameter whose estimate stays within one SE of its start while its relative SE exceeds
#: this is flagged "not moved by the data": the start, not the logs, set its value.
NOT_MOVED_RELATIVE_SE = 0.4
#: With ``[fit] block`` set, blocks of the sandwich covariance span at least this many
#: integrated autocorrelation times of their log's residual (and at least ``block`` seconds).
BLOCK_TAUS = 10.0
#: Fewest fitted logs for whole-log clusters: a jackknife over B clusters has B - 1 degrees
#: of freedom (one log: no variance at all); below it the blocks within the logs are used.
MIN_LOG_CLUSTERS = 10
#: The blocks' shortest span [s] where they are used without ``[fit] block``.
DEFAULT_BLOCK = 0.1


def quantile(level: float) -> float:
    """Two-sided normal quantile of a ``level`` interval (1.96 at 0.95)."""
    from scipy.stats import norm

    return float(norm.ppf(0.5 + level / 2))


@dataclass
class NLSFit:
    """One solved NLS problem (one sigma_0 law)."""

    law: str  # "z" or "constant"
    names: list[str]
    estimate: dict[str, float]
    se: dict[str, float | None]
    interval: dict[str, tuple[float, float] | None]
    at_bound: list[str]
    correlation: np.ndarray
    undetermined: dict[str, str]
    determined_by: dict[str, list[str]]
    singular_values: list[float]
    ssr: float
    n: int
    n_eff: float
    bic: float
    rms: dict[str, dict[str, Any]]
    rms_kind: dict[str, dict[str, Any]]
    status: int
    message: str
    success: bool
    iterations: int
    seconds: float
    values: dict[str, float]  # all friction/rig values (free and held)
    weights: np.ndarray = field(repr=False)
    cov: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))
    predicted_decrease: float = 0.0
    residuals: list[np.ndarray] = field(repr=False, default_factory=list)
    predictions: list[np.ndarray] = field(repr=False, default_factory=list)
    #: parameter -> why it is "not moved by the data" (:func:`not_moved`)
    not_moved: dict[str, str] = field(default_factory=dict)
    #: the start values by name the fit began from (for :func:`not_moved`)
    start: dict[str, float] = field(repr=False, default_factory=dict)
    #: logs whose fitted-sine input error is in ``cov`` (:func:`input_error_covariance`)
    input_error_logs: list[str] = field(default_factory=list)
    #: RMS of the logs' own constant torque errors [N m], in ``cov``
    #: (:func:`log_disturbance_covariance`; None: no offset fitted)
    log_constant_rms: float | None = None
    #: logs it was estimated from
    log_constant_logs: int = 0
    #: log -> its share of the log-level covariance term (:func:`log_level_covariance`)
    log_level_share: dict[str, float] = field(default_factory=dict)
    #: ``cov`` without the log-level term: the direction selection's Wald test
    #: (:func:`.direction.resolved`); None: ``cov``
    cov_selection: np.ndarray | None = field(repr=False, default=None)

    def largest_log_shares(self, k: int) -> str:
        """Return the ``k`` logs with the largest shares of the log-level term, as text."""
        top = sorted(self.log_level_share.items(), key=lambda kv: -kv[1])[:k]
        return ", ".join(f"{name} {v:.0%}" for name, v in top)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "sigma0_law": self.law,
            "parameters": {
                n: {
                    "estimate": self.estimate[n],
                    "standard_error": self.se.get(n),
                    "interval": self.interval.get(n),
                    "at_bound": n in self.at_bound,
                    "undetermined": self.undetermined.get(n),
                    "determined_by": self.determined_by.get(n, []),
                    "not_moved_by_the_data": self.not_moved.get(n),
                }
                for n in self.names
            },
            "correlation": {"names": self.names, "matrix": self.correlation.tolist()},
            "singular_values": self.singular_values,
            "residual_rms_by_log": self.rms,
            "residual_rms_by_kind": self.rms_kind,
            "weighted_ssr": self.ssr,
            "samples": self.n,
            "effective_samples": self.n_eff,
            "bic": self.bic,
            "solver": {
                "method": "projected Levenberg-Marquardt (damped Gauss-Newton) on exact "
                "CasADi Jacobians",
                "status": self.status,
                "message": self.message,
                "success": self.success,
                "iterations": self.iterations,
                "seconds": self.seconds,
            },
            "covariance": "cluster jackknife (CR3 sandwich) over blocks within each log, "
            "each >= 10 integrated autocorrelation times of the log's residual, plus what "
            "leaving out whole logs shows beyond their blocks"
            + (f" (largest shares: {self.largest_log_shares(3)})" if self.log_level_share else "")
            + (
                f", plus the fitted sine input's coefficient error of "
                f"{len(self.input_error_logs)} logs propagated to first order"
                if self.input_error_logs
                else ""
            )
            + (
                f", plus each log's own constant torque error (RMS {self.log_constant_rms:.3g}"
                f" N m over {self.log_constant_logs} logs)"
                if self.log_constant_rms
                else ""
            ),
            "input_error_logs": self.input_error_logs,
            "log_disturbance": {
                "rms_Nm": self.log_constant_rms,
                "logs": self.log_constant_logs,
            },
        }


def iat(r: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time (initial positive sequence of pair sums)."""
    r = r - r.mean()
    n = r.size
    if n < 4 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: min(n, max_lag)]
    acf = acf / acf[0]
    tau = 1.0
    for k in range(1, acf.size - 1, 2):
        pair = acf[k] + acf[k + 1]
        if pair <= 0:
            break
        tau += 2 * pair
    return float(min(tau, n))


def block_shifts(J: np.ndarray, r: np.ndarray, blocks: list[np.ndarray], H: np.ndarray):
    """Leave-one-block-out shifts d_b = (H - H_b)^-1 g_b (one Newton step each), B x p.

    Shared by :func:`cluster_jackknife` and :func:`log_level_covariance` (computed once per
    fit).
    """
    return np.array(
        [np.linalg.pinv(H - J[ix].T @ J[ix], rcond=1e-12) @ (J[ix].T @ r[ix]) for ix in blocks]
    ).reshape(len(blocks), J.shape[1])


def cluster_jackknife(
    J: np.ndarray, r: np.ndarray, blocks: list[np.ndarray], H=None, shifts=None
) -> np.ndarray:
    """Return the cluster jackknife covariance of a least-squares estimate (CR3 / CV3).

    Leaving block b out moves the Gauss-Newton solution by d_b = (H - H_b)^-1 g_b, with
    H = J^T J, H_b = J_b^T J_b and g_b = J_b^T r_b (one Newton step from the full solution,
    where sum_b g_b = 0); Cov = (B - 1) / B sum_b (d_b - mean d)(d_b - mean d)^T. Unlike
    the plain sandwich H^-1 (sum_b g_b g_b^T) H^-1, it does not shrink when a few blocks
    dominate a parameter (their residuals at the fit are pulled toward them): with one block
    per sliding sine and a handful of sliding sines determining T_S, the plain sandwich
    covered the truth in 9 of 15 realizations, the jackknife in 15.

    Parameters
    ----------
    J
        Jacobian of the residual at the solution (n x p).
    r
        Residual at the solution (n).
    blocks
        Row indices of each block (cluster) of ``r``; B = ``len(blocks)``.
    H
        J^T J when the caller has it already (default: computed).
    shifts
        :func:`block_shifts` of these blocks when the caller has them (default: computed).

    Returns
    -------
    numpy.ndarray
        The p x p covariance (B - 1) / B sum_b (d_b - mean d)(d_b - mean d)^T.
    """
    H = J.T @ J if H is None else H
    d = block_shifts(J, r, blocks, H) if shifts is None else shifts
    nb = len(blocks)
    dc = d - d.mean(axis=0)
    return (nb - 1) / nb * (dc.T @ dc)


def log_level_covariance(
    J: np.ndarray,
    r: np.ndarray,
    blocks: list[np.ndarray],
    sizes: Sequence[int],
    H: np.ndarray | None = None,
    shifts: np.ndarray | None = None,
) -> tuple[np.ndarray, dict[int, float]]:
    """Return what leaving out whole logs shows beyond leaving out their blocks.

    The blocks within a log are counted as independent clusters. Where a log's blocks share
    an error (a disturbance slower than a block, a log-level draw of the noise that moves
    the same parameters in every block) the block jackknife misses its covariance: leaving
    out the whole log moves the estimate by ``d_l = (H - H_l)^-1 g_l`` (:func:`cluster_jackknife`
    with the log as the cluster), more than its blocks' ``d_b`` together. The term is
    ``sum_l (d_l d_l^T - sum_{b in l} d_b d_b^T)``, its negative eigenvalues clipped: the
    covariance is at least what either level of the nesting shows. Logs of one block add
    nothing; with fewer than :data:`MIN_LOG_CLUSTERS` logs there is no term (too few logs
    for a jackknife over them), and where leaving out a log leaves a direction undetermined
    (below 1e-12 of H's scale) that direction gets no shift from it. Where an offset is
    fitted it overlaps :func:`log_disturbance_covariance` (a constant torque over a log is
    one such shared error); both are kept, the coverage below is with both.

    Measured (``benchmarks/coverage_asym.txt``, "sixth study"): on asym10-offset20
    realization 2 the offset / asymmetry split rests on the one sine whose peak reaches the
    breakaway in one direction only (20 % of rated); leaving that log out moves the fixed
    rig's offset by 3.6 block-SE, its five blocks by 0.02-0.29 each; the estimate was
    1.6 % (7 block-SE) off. Without the process noise the same realization is 0.4 SE off,
    and a stationary noise model (each log's residual autocovariance as a Toeplitz
    covariance) gives the block jackknife's SE within 10 %: the error is the log-level
    share of the process noise, not the noise level.

    Parameters
    ----------
    J, r, blocks, H, shifts
        As :func:`cluster_jackknife` (``blocks`` in the order of the logs).
    sizes
        Residual rows of each log, in the order of ``r``.

    Returns
    -------
    tuple
        The p x p covariance and, per log index, its share of the term (for the report:
        the logs' parts projected on the term's positive eigenspace, the positive ones
        normalized to sum to 1).
    """
    H = J.T @ J if H is None else H
    p = J.shape[1]
    out = np.zeros((p, p))
    if len(sizes) < MIN_LOG_CLUSTERS:
        # a jackknife over B logs has B - 1 degrees of freedom (one log: none), the rule of
        # :func:`residual_clusters`: below it the blocks alone
        return out, {}
    # a log whose removal leaves a direction undetermined has no leave-out shift along it:
    # cut at 1e-12 of H's scale (the difference H - H_l keeps only round-off there; its own
    # relative cut would invert that, measured SEs of 1e16 on a one-log closed-loop fit)
    cut = 1e-12 * float(np.linalg.norm(H, 2))
    d = block_shifts(J, r, blocks, H) if shifts is None else shifts
    starts = np.cumsum([0, *sizes])
    by_log: dict[int, list[int]] = {}
    for k, ix in enumerate(blocks):
        i = int(np.searchsorted(starts, ix[0], side="right")) - 1
        by_log.setdefault(i, []).append(k)
    parts: dict[int, np.ndarray] = {}
    for i, own in by_log.items():
        if len(own) < 2:
            continue
        ix = np.concatenate([blocks[k] for k in own])
        A = H - J[ix].T @ J[ix]
        w_a, V_a = np.linalg.eigh(0.5 * (A + A.T))
        keep = w_a > cut
        d_l = (V_a[:, keep] / w_a[keep]) @ (V_a[:, keep].T @ (J[ix].T @ r[ix]))
        M = np.outer(d_l, d_l) - d[own].T @ d[own]
        parts[i] = M
        out += M
    if not parts:
        return out, {}
    w, V = np.linalg.eigh(0.5 * (out + out.T))
    out = (V * np.maximum(w, 0.0)) @ V.T
    # each log's share of the clipped term: its part projected on the term's positive
    # eigenspace, normalized over the logs whose projection is positive
    P = (V * (w > 0)) @ V.T
    pos = {i: float(np.trace(P @ M @ P)) for i, M in parts.items()}
    tot = sum(v for v in pos.values() if v > 0)
    share = {i: v / tot for i, v in pos.items() if v > 0} if tot > 0 else {}
    return out, share


def residual_clusters(
    probs: Sequence[Any], sizes: Sequence[int], r: np.ndarray, block: float | None
) -> list[np.ndarray]:
    """Return the clusters of the sandwich covariance: row indices of ``r`` per cluster.

    ``block`` [s] (``[fit] block``, the fit's rule): blocks within each log, each at least
    ``block`` seconds and :data:`BLOCK_TAUS` integrated autocorrelation times of the log's
    residual long. ``block`` None: each log one cluster (with at least
    :data:`MIN_LOG_CLUSTERS` logs; with fewer, blocks of :data:`DEFAULT_BLOCK`): what a log
    does not show (a drive disturbance slower than the log) is shared by all its samples,
    which blocks count as independent. Measured (``benchmarks/coverage_asym.txt``): on
    stiff-crash whole logs removed the offsets the selection kept in 4 of 20 realizations of
    a set without one (at 4-6 SE), but on asym20-offset10 they chose wrong direction models
    in 2 of 8 (T_S at +20 SE): the offset / asymmetry split rests on a few logs started at
    rest, and leaving one of them out inflates its variance beyond the Wald test of the
    richer model. So the fit keeps the blocks and adds the offset-like part of each log as
    one cluster (:func:`log_disturbance_covariance`, no leave-one-out refit); whole logs
    are this function's option.

    Parameters
    ----------
    probs
        The fitted logs' problems (their sample times ``t``), in the order of ``r``.
    sizes
        Residual rows of each log.
    r
        The residual at the solution.
    block
        ``[fit] block`` [s], or None for whole logs.

    Returns
    -------
    list of numpy.ndarray
        Row indices of each cluster.
    """
    blocks: list[np.ndarray] = []
    off = 0
    whole = block is None and len(probs) >= MIN_LOG_CLUSTERS
    block = DEFAULT_BLOCK if block is None else block
    for pb, n in zip(probs, sizes, strict=True):
        if whole:
            blocks.append(off + np.arange(n))
            off += n
            continue
        tt = pb.t - pb.t[0]
        # a block spans BLOCK_TAUS correlation times of the log's residual (a slow
        # output-error residual gets long blocks), and at least ``block`` seconds
        dt = float(np.median(np.diff(pb.t))) if n > 1 else block
        span = max(block, BLOCK_TAUS * iat(r[off : off + n]) * dt)
        bid = np.floor(tt / span + 1e-9).astype(int)
        for k in np.unique(bid):
            blocks.append(off + np.flatnonzero(bid == k))
        off += n
    return blocks


def input_jacobian(pb: LogProblem, pv: np.ndarray) -> np.ndarray:
    """d(raw residual)/d(input error coordinates) of a log with an estimated input (n x k).

    Central differences of the simulation with each coordinate of the input's error moved
    by +- its standard error (the scale of the error being propagated), through the
    problem's own ``input_shift``: a fitted sine's three coefficients, or a P/PI cascade's
    held force.
    """
    cov = pb.data["input_cov"]
    cols = []
    for k in range(cov.shape[0]):
        h = math.sqrt(max(float(cov[k, k]), 0.0)) or 1e-12
        r = [
            log_residual(
                dataclasses.replace(pb, data=pb.input_shift(pb, k, sgn * h)), pv, jac=False
            )[1]
            for sgn in (1.0, -1.0)
        ]
        cols.append((r[0] - r[1]) / (2 * h))
    return np.column_stack(cols)


def input_error_covariance(
    probs: list[LogProblem],
    pvs: dict[str, np.ndarray],
    Jf: np.ndarray,
    H: np.ndarray,
    weights: np.ndarray,
) -> tuple[np.ndarray, list[str]]:
    """Covariance (in the solver's variables) of the estimate due to the input's errors.

    A log driven by a fitted sine (``data["input_cov"]``, :func:`.lugre._model_input`) is
    simulated from coefficients (a, b, c) that are themselves estimates, with covariance
    Sigma_i from the logged torque's residual around the sine (a P/PI cascade's log: its
    held force, the mean over the leading rest). The least-squares solution
    moves with them by dy = -H^-1 J_i^T W_i G_i dc_i (G_i = d r_i / d c_i), so, the logs'
    input errors being independent, Cov_in = sum_i A_i Sigma_i A_i^T with
    A_i = H^-1 J_i^T W_i G_i. The residual-based sandwich cannot see this error: one draw
    per log, it is absorbed by the parameters (a bias, not scatter). Returns it and the logs.
    """
    Hi = np.linalg.pinv(H, rcond=1e-12)
    out = np.zeros_like(H)
    used: list[str] = []
    off = 0
    for i, pb in enumerate(probs):
        n = pb.t.size
        if "input_cov" in pb.data:
            G = input_jacobian(pb, pvs[pb.rig.name])
            A = Hi @ (Jf[off : off + n].T @ (weights[i] * G))
            out += A @ pb.data["input_cov"] @ A.T
            used.append(pb.name)
        off += n
    return out, used


def log_disturbance_covariance(
    probs: Sequence[LogProblem],
    names: Sequence[str],
    Jf: np.ndarray,
    H: np.ndarray,
    r: np.ndarray,
    blocks: list[np.ndarray],
    scale: np.ndarray,
) -> tuple[np.ndarray, float, int]:
    """Covariance (solver's variables) from a constant torque error of each log.

    A drive disturbance slower than a log (a load that changes between runs, a slow thermal
    drift, the low-frequency part of a process noise) or a model error that is constant over
    a log is one constant torque ``c_l`` per log: it looks like an offset within the log, and
    the blocks within the log count its samples as independent, so an offset fitted on a few
    logs gets an interval too narrow (measured: on stiff-crash the selection kept an offset
    of 1.7-2.2e-5 N m at 4-6 SE in 4 of 20 realizations of a set without one; the virtual
    rig's process noise has sinusoids from 0.5 Hz). For each log with a fitted offset column
    ``s_l`` (the residual's sensitivity to a constant torque on the log's rig, rows of log
    l): the log's own constant torque beyond what the parameters absorb, ``d_l = s_l^T r_l /
    sqrt(s_l^T s_l (s_l^T s_l - g_l^T H^-1 g_l))``, ``g_l = J_l^T s_l`` (the leverage taken
    as in CR2, not as a leave-one-out refit: a few logs that carry the offset / asymmetry
    split must not explode it); its within-log noise ``V_l`` from the blocks' scores about
    the log's constant; ``c_l^2 = max(0, d_l^2 - V_l)``. The estimate moves by ``A_l =
    H^-1 g_l`` per unit ``c_l``, of which the blocks already counted ``sum_b a_b a_b^T``
    (``a_b = H^-1 J_b^T s_b``, the constant split over independent blocks): the term is
    ``sum_l c_l^2 (A_l A_l^T - sum_b a_b a_b^T)``, its negative eigenvalues clipped. Zero
    where no offset is fitted; a log of one block adds nothing (it is its own cluster).
    ``scale``: the free variables' scales (internal = y * scale; an offset's internal value
    is its torque), so that ``c_l`` is in N m.

    Returns
    -------
    tuple
        The covariance (p x p, free variables, solver's scale), the RMS of ``c_l`` over the
        logs used [N m], and their number.
    """
    p = Jf.shape[1]
    out = np.zeros((p, p))
    Hi = np.linalg.pinv(H, rcond=1e-12)
    starts = np.cumsum([0] + [pb.t.size for pb in probs])
    col = {n: j for j, n in enumerate(names)}
    c2s = []
    for i, pb in enumerate(probs):
        j = col.get(f"offset@{pb.rig.name}")
        if j is None:
            continue
        lo, hi = int(starts[i]), int(starts[i + 1])
        s = Jf[lo:hi, j]
        Jl, rl = Jf[lo:hi], r[lo:hi]
        g = Jl.T @ s
        ss = float(s @ s)
        den = ss - float(g @ Hi @ g)
        if not (ss > 0 and den > 1e-6 * ss):
            continue  # the parameters absorb a constant torque on this log entirely
        own = [b - lo for b in blocks if lo <= b[0] < hi]
        num = float(s @ rl)
        d = num / math.sqrt(ss * den)
        # within-log noise: the blocks' scores about the log's own constant (the constant
        # itself is the log-level part)
        rc = rl - s * (num / ss)
        nb = len(own)
        v = sum(float(s[b] @ rc[b]) ** 2 for b in own) * nb / max(nb - 1, 1) / (ss * den)
        c2 = max(0.0, d * d - v) if nb > 1 else 0.0
        c2s.append(c2 * float(scale[j]) ** 2)
        if c2 == 0.0:
            continue
        A = Hi @ g
        M = np.outer(A, A)
        for b in own:
            a = Hi @ (Jl[b].T @ s[b])
            M -= np.outer(a, a)
        out += c2 * M
    if np.any(out):
        w, V = np.linalg.eigh(0.5 * (out + out.T))
        out = (V * np.maximum(w, 0.0)) @ V.T
    rms = math.sqrt(float(np.mean(c2s))) if c2s else 0.0
    return out, rms, len(c2s)


@dataclass
class Solved:
    """A solved problem as the statistics need it (the solution and everything at it)."""

    model: Any  # the friction model (:class:`.models.FrictionModel`)
    law: str
    spec: Any  # the manifest's FitSpec
    probs: list[LogProblem]
    pars: list[Par]
    values: dict[str, float]  # all start/held values by name
    scale: np.ndarray  # internal variable = y * scale
    sol: GNSolution
    r: np.ndarray  # weighted residual at sol.x
    J: np.ndarray  # its Jacobian in y
    raw: np.ndarray  # unweighted residual
    weights: np.ndarray  # 1 / s_i per log
    predictions: list[np.ndarray]
    iterations: int
    seconds: float
    #: [p_rig; p_fric] per rig at the solution (for :func:`input_error_covariance`)
    pvs: dict[str, np.ndarray] | None = None

    @property
    def sizes(self) -> np.ndarray:
        """Residual samples per log."""
        return np.array([pb.t.size for pb in self.probs])


def statistics(s: Solved) -> NLSFit:
    """Estimates, sandwich covariance, determinedness, residual RMS and BIC of a solve."""
    probs, pars, values, law, spec, sol = s.probs, s.pars, s.values, s.law, s.spec, s.sol
    r, J, raw, w, preds, sizes = s.r, s.J, s.raw, s.weights, s.predictions, s.sizes
    p = len(pars)
    names = [q.name for q in pars]
    scale = s.scale
    message = str(sol.message)
    finite = bool(np.all(np.isfinite(r)) and np.all(np.isfinite(J)))
    if not finite:
        # a failed solve's last point (the fit is reported failed): the diagnostics below
        # run on the finite part, the covariance is not computed
        message += "; residual or Jacobian not finite at the reported point: no covariance"
        r, J = np.nan_to_num(r, posinf=0.0, neginf=0.0), np.nan_to_num(J, posinf=0.0, neginf=0.0)
        raw = np.nan_to_num(raw, posinf=0.0, neginf=0.0)
    est_int = sol.x * scale
    # reported values: Ts = Tc + (Ts - Tc)
    T = np.eye(p)
    for i, q in enumerate(pars):
        if q.internal in ("Ts_minus_Tc",) and "Tc" in names:
            T[i, names.index("Tc")] = 1.0
        if q.name == "Ts_neg" and "Tc_neg" in names:
            T[i, names.index("Tc_neg")] = 1.0
    est = T @ est_int
    for i, q in enumerate(pars):
        if q.internal == "Ts_minus_Tc" and "Tc" not in names:
            est[i] += values["Tc"]
        if q.name == "Ts_neg" and "Tc_neg" not in names:
            est[i] += values.get("Tc_neg", values["Tc"])
    active = np.asarray(sol.active_mask) != 0
    at_bound = [n for n, a in zip(names, active, strict=True) if a]
    # sandwich over blocks
    free = ~active
    Jf = J[:, free]
    H = Jf.T @ Jf
    cov_y = np.full((p, p), np.nan)
    blocks = residual_clusters(probs, sizes, r, spec.block)
    shifts = None
    try:
        if finite:
            shifts = block_shifts(Jf, r, blocks, H)
            cov_y[np.ix_(free, free)] = cluster_jackknife(Jf, r, blocks, H, shifts)
    except (np.linalg.LinAlgError, ValueError):
        message += "; the covariance could not be computed (singular blocks)"
    log_share: dict[str, float] = {}
    clog_y = np.zeros((p, p))
    try:
        if finite and Jf.size:
            clog, shares = log_level_covariance(Jf, r, blocks, list(sizes), H, shifts)
            clog_y[np.ix_(free, free)] = clog
            log_share = {probs[i].name: sh for i, sh in shares.items()}
    except (np.linalg.LinAlgError, ValueError):
        message += "; the logs' level covariance could not be computed"
    rms_c, n_logs_c = 0.0, 0
    if finite and Jf.size:
        try:
            fnames = [n for n, f in zip(names, free, strict=True) if f]
            cdist, rms_c, n_logs_c = log_disturbance_covariance(
                probs, fnames, Jf, H, r, blocks, np.asarray(scale)[free]
            )
            cov_y[np.ix_(free, free)] += cdist
        except (np.linalg.LinAlgError, ValueError):
            message += "; the logs' disturbance covariance could not be computed"
    input_logs: list[str] = []
    if finite and s.pvs is not None and Jf.size:
        try:
            cin, input_logs = input_error_covariance(probs, s.pvs, Jf, H, w)
            cov_y[np.ix_(free, free)] += cin
        except (np.linalg.LinAlgError, ValueError, RuntimeError):
            message += "; the input error's covariance could not be computed"
            input_logs = []

    def reported(c_y: np.ndarray) -> np.ndarray:
        c_int = c_y * np.outer(scale, scale)
        c = T @ np.where(np.isnan(c_int), 0.0, c_int) @ T.T
        c[active, :] = np.nan
        c[:, active] = np.nan
        return c

    # the selection's Wald test keeps the covariance without the log-level term: with it,
    # a split resting on one or two logs is not "resolved", and the simpler model that then
    # wins forces the offset or the asymmetry to zero (asym20-offset10: 3 of 8 wrong models,
    # T_C at 33 SE); the model choice is the one validated before the term, its intervals
    # are the wider ones
    cov_sel = reported(cov_y)
    cov = reported(cov_y + clog_y)
    se = np.sqrt(np.abs(np.diag(cov)))
    zq = quantile(spec.level)
    d = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(d, d)
    # determinedness
    undet: dict[str, str] = {}
    cn = np.linalg.norm(Jf, axis=0)
    sv_list: list[float] = []
    sv = np.zeros(0)
    try:
        if Jf.size:
            U, sv, Vt = np.linalg.svd(Jf / np.where(cn > 0, cn, 1.0), full_matrices=False)
    except (np.linalg.LinAlgError, ValueError):
        finite = False  # a fit whose determinedness cannot be assessed is not a result
        message += "; the Jacobian's SVD did not converge: determinedness not assessed"
    if sv.size:
        sv_list = [float(x) for x in sv]
        fnames = [n for n, f in zip(names, free, strict=True) if f]
        for k, val in enumerate(sv):
            if val < 1e-4 * sv[0]:
                for j in np.flatnonzero(np.abs(Vt[k]) > 0.5):
                    undet[fnames[j]] = f"small singular value {val / sv[0]:.1e} of the Jacobian"
        for j, nm in enumerate(fnames):
            if cn[j] == 0:
                undet[nm] = "no log is sensitive to it"
    # k3 is a deflection scale: sigma_0(z) changes over a few k3. Below K3_COUNTS encoder
    # counts of the position logs that change lies within a few counts, and what the fit
    # reads of it comes from the rounding pattern, not from resolved motion.
    qs = [pb.floor * math.sqrt(12) for pb in probs if pb.residual == "position" and pb.floor > 0]
    if "k3" in names and qs and "k3" not in undet:
        i3 = names.index("k3")
        if not active[i3] and est[i3] < K3_COUNTS * min(qs):
            undet["k3"] = (
                f"k3 = {est[i3]:.3g} rad is below {K3_COUNTS:g} encoder counts "
                f"({K3_COUNTS * min(qs):.3g} rad): sigma_0(z) would change within a few counts"
            )
    for i, nm in enumerate(names):
        if not active[i] and est[i] != 0 and se[i] > 0.5 * abs(est[i]) and nm not in undet:
            undet[nm] = f"relative standard error {se[i] / abs(est[i]):.2f} > 0.5"
    # which kinds determine each parameter: share of the Fisher diagonal
    kinds = [pb.kind for pb in probs]
    det_by: dict[str, list[str]] = {}
    off = 0
    share = {}
    for pb, n in zip(probs, sizes, strict=True):
        share.setdefault(pb.kind, np.zeros(p))
        share[pb.kind] += np.sum(J[off : off + n] ** 2, axis=0)
        off += n
    tot = sum(share.values())
    for i, nm in enumerate(names):
        det_by[nm] = [k for k in dict.fromkeys(kinds) if tot[i] > 0 and share[k][i] / tot[i] >= 0.1]
    # rms
    rms, rms_kind = {}, {}
    off = 0
    resid = []
    for pb, n in zip(probs, sizes, strict=True):
        rr = raw[off : off + n]
        resid.append(rr)
        key = str(pb.log.path.name)
        rms[key] = {"kind": pb.kind, "rms": float(np.sqrt(np.mean(rr**2))), "unit": pb.unit}
        if pb.data.get("input_rms") is not None:
            rms[key]["fitted_sine_input_rms"] = pb.data["input_rms"]
        rk = rms_kind.setdefault(pb.kind, {"sum": 0.0, "n": 0, "unit": pb.unit})
        rk["sum"] += float(rr @ rr)
        rk["n"] += n
        off += n
    rms_kind = {
        k: {"rms": math.sqrt(v["sum"] / v["n"]), "unit": v["unit"], "samples": v["n"]}
        for k, v in rms_kind.items()
    }
    N = int(r.size)
    off = 0
    n_eff = 0.0
    for n in sizes:
        n_eff += n / iat(r[off : off + n])
        off += n
    ssr = float(r @ r)
    k = p
    ok = ssr > 0 and math.isfinite(ssr) and n_eff > 0
    bic = n_eff * math.log(ssr / N) + k * math.log(n_eff) if ok else math.nan
    estimate = {n: float(e) for n, e in zip(names, est, strict=True)}
    se_d = {n: (None if active[i] else float(se[i])) for i, n in enumerate(names)}
    interval = {
        n: (None if active[i] else (float(est[i] - zq * se[i]), float(est[i] + zq * se[i])))
        for i, n in enumerate(names)
    }
    vals = dict(values)
    vals.update(estimate)
    s.model.complete_values(law, vals, values)
    return NLSFit(
        law=law,
        names=names,
        estimate=estimate,
        se=se_d,
        interval=interval,
        at_bound=at_bound,
        correlation=corr,
        undetermined=undet,
        determined_by=det_by,
        singular_values=sv_list,
        ssr=ssr,
        n=N,
        n_eff=n_eff,
        bic=bic,
        rms=rms,
        rms_kind=rms_kind,
        status=int(sol.status),
        message=message,
        success=bool(sol.status > 0 and finite),
        iterations=int(s.iterations),
        seconds=s.seconds,
        values=vals,
        weights=w,
        cov=cov,
        predicted_decrease=float(sol.predicted_decrease),
        residuals=resid,
        predictions=preds,
        input_error_logs=input_logs,
        log_constant_rms=rms_c if n_logs_c else None,
        log_constant_logs=n_logs_c,
        log_level_share=log_share,
        cov_selection=cov_sel,
    )


def not_moved(fit: NLSFit, start: dict[str, float]) -> dict[str, str]:
    """Return the parameters "not moved by the data".

    Such a parameter has its estimate within one SE of its start value and a relative SE above
    :data:`NOT_MOVED_RELATIVE_SE` (the data barely inform it, so the reported value is mostly the
    start's). Parameters at a bound or without an SE are not judged.
    """
    out = {}
    for n in fit.names:
        e, se, s0 = fit.estimate[n], fit.se.get(n), start.get(n)
        if se is None or s0 is None or e == 0 or not math.isfinite(se):
            continue
        rel = se / abs(e)
        if abs(e - s0) <= se and rel > NOT_MOVED_RELATIVE_SE:
            out[n] = (
                f"estimate {e:.4g} within one SE ({se:.2g}) of its start {s0:.4g}, "
                f"relative SE {rel:.2f} > {NOT_MOVED_RELATIVE_SE:g}"
            )
    return out
