"""Selection of the friction's direction model (issue 16, item 2).

The direction model is symmetric or per direction, with or without a constant offset.
Candidates: {symmetric, per direction (T_C, T_S, sigma_2, v_s per sign)} x {offset on every
fitted rig, none}; with ``[fit] per_direction`` or ``[fit] offset`` in the manifest the user's
choice is fitted alone. The base candidate (the manifest's own, by default symmetric without
offset) is fitted first with its full weighting and sigma_0 law selection; the others are
solved with the base's weights and law (so their costs compare) to at most
:data:`~.selection.ALTERNATIVE_CAP` iterations and ranked by **BIC on the effective sample
size of the logs that see both directions** (n_eff = sum N_i / tau_i over the logs whose
motion goes both ways, tau_i the integrated autocorrelation time of log i's weighted
residual; all logs where none does): BIC = n_eff ln(SSR/N) + k ln(n_eff). Why those logs:
the question is whether the two directions differ, and a log moving one way only (a
constant-speed run) carries no information on the difference beyond its own direction's sum
T_C+- +- offset, which every candidate with the same sums fits equally. A capped solve that
stopped early is ranked at its Gauss-Newton predicted minimum (a lower bound of its cost),
refitted to convergence where that decides; a richer candidate is kept only when it lowers
BIC by more than ``[fit] bic_threshold`` below every simpler one it contains. The kept
candidate, if not the base, is then fitted like the base (own weights, its own sigma_0 law
selection).

A base fit that failed (the symmetric no-offset model on data with an offset of 20 % of T_C,
asym10-offset20, stops with "no descent" in a valley of the misspecified model) does not end
the fit: the richest candidate is fitted from the data-driven start (the procedure's values
and v < 0 map; nothing from the failed iterate: started there, commit bab1b0a, reverted,
the refit settled on other per-log weights of the rest-start sines and the split's SEs
halved, 2-7 SE errors), the others from its solution; the failed base is not ranked and
stays in the record as failed, but a richer candidate is still kept only where its extras
over the base are resolved (``simpler`` of :func:`admissible`). Where none is, the result
is the failed base (a refusal). The record's ``path`` names the start taken.

Identifiability: sliding determines only T_C+ + offset and T_C- - offset (likewise T_S);
the split between offset and asymmetry comes from the presliding transients of logs that
start at rest (:func:`~.steps.rest_state_function`). Without such logs (the classical model
always: its residual is the sliding torque) the split is flagged undetermined by the
statistics (a near-null singular vector; the correlation of the offset with T_C - T_C_neg
is reported) and the fit does not stop.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .problems import LogProblem
from .statistics import NLSFit, iat

__all__ = [
    "Candidate",
    "candidates",
    "sees_both_directions",
    "effective_samples",
    "extra_quantities",
    "resolved",
    "admissible",
    "rank",
]

#: Net travel each way [encoder quanta] for a log to "see both directions".
BOTH_WAYS_QUANTA = 3


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One direction model: per-direction friction values or not, offset or not."""

    per_direction: bool
    offset: bool

    @property
    def label(self) -> str:
        """Name in reports: ``symmetric``, ``per-direction``, each ``+ offset`` or not."""
        base = "per-direction" if self.per_direction else "symmetric"
        return base + (" + offset" if self.offset else "")

    @property
    def richness(self) -> int:
        """Order for ties (the simpler first)."""
        return 2 * self.per_direction + self.offset

    def contains(self, other: Candidate) -> bool:
        """Tell whether this candidate nests ``other`` (can represent every model of ``other``)."""
        return self.per_direction >= other.per_direction and self.offset >= other.offset

    def spec(self, spec: Any, rigs: list[str]) -> Any:
        """``[fit]`` with this candidate's ``per_direction`` and ``offset``."""
        off = tuple(rigs) if self.offset else ()
        return dataclasses.replace(spec, per_direction=self.per_direction, offset=off)


def candidates(spec: Any, rigs: list[str]) -> tuple[Candidate, list[Candidate]]:
    """Return the base candidate (the manifest's own) and all candidates to compare.

    A manifest that sets ``[fit] per_direction`` or ``[fit] offset`` forces its choice (one
    candidate); otherwise all four.
    """
    base = Candidate(bool(spec.per_direction), bool(set(spec.offset) & set(rigs)))
    if "per_direction" in spec.declared or "offset" in spec.declared:
        return base, [base]
    every = [Candidate(p, o) for p in (False, True) for o in (False, True)]
    return base, every


def sees_both_directions(pb: LogProblem) -> bool:
    """Tell whether the log's measured motion goes both ways by :data:`BOTH_WAYS_QUANTA`."""
    lg = pb.log
    if "position" in lg.signals:
        th = np.asarray(lg["position"], dtype=float)
        q = lg.resolution.get("position", 0.0) or 0.0
        d = np.diff(th)
        up, down = float(d[d > 0].sum()), float(-d[d < 0].sum())
        need = BOTH_WAYS_QUANTA * q if q > 0 else 0.0
        return up > need and down > need and up > 0 and down > 0
    v = np.asarray(lg["velocity"], dtype=float)
    return bool((v > 0).any() and (v < 0).any())


def effective_samples(fit: NLSFit, probs: list[LogProblem]) -> tuple[float, list[str]]:
    """n_eff over the logs that see both directions (all logs where none does), and them."""
    both = [i for i, pb in enumerate(probs) if sees_both_directions(pb)]
    use = both or list(range(len(probs)))
    n_eff = 0.0
    for i in use:
        r = fit.weights[i] * fit.residuals[i]
        n_eff += r.size / iat(r)
    return n_eff, [probs[i].name for i in both]


def extra_quantities(fit: NLSFit, rich: Candidate, simple: Candidate) -> list[np.ndarray]:
    """Rows L of the quantities ``rich`` adds over ``simple``, as L @ estimate (in names).

    The offsets (``offset@rig``) when ``rich`` adds the offset; the direction differences
    X_neg - X (X = T_C, T_S, sigma_2, v_s) when it adds per-direction values.
    """
    names = list(fit.names)
    rows = []
    if rich.offset and not simple.offset:
        for i, n in enumerate(names):
            if n.startswith("offset@"):
                row = np.zeros(len(names))
                row[i] = 1.0
                rows.append(row)
    if rich.per_direction and not simple.per_direction:
        for x in ("Tc", "Ts", "sigma2", "vs"):
            if f"{x}_neg" in names and x in names:
                row = np.zeros(len(names))
                row[names.index(f"{x}_neg")] = 1.0
                row[names.index(x)] = -1.0
                rows.append(row)
    return rows


def resolved(fit: NLSFit, rich: Candidate, simple: Candidate, n_eff: float) -> bool:
    """Tell whether ``rich``'s extra quantities over ``simple`` are resolved beyond the full error.

    Wald statistic W = d^T C^-1 d of the extra quantities d (:func:`extra_quantities`) with
    C their covariance from ``fit.cov_selection`` (``fit.cov`` without its log-level term,
    :func:`~.statistics.log_level_covariance`: with it a split resting on one or two logs
    is not resolved, and the simpler model that wins forces the offset or the asymmetry to
    zero, T_C 33 SE off on asym20-offset10), which holds the fitted sine inputs' coefficient
    error (:func:`~.statistics.input_error_covariance`) besides the residuals' scatter;
    resolved when W > k ln(n_eff), k = len(d): the BIC penalty of those k parameters (for a
    well-specified model with exact inputs W is the likelihood-ratio statistic BIC already
    tests, so the rule adds nothing there). Why: BIC's likelihood ratio treats the input of
    the simulation as exact. On the symmetric axis-B logs the fitted sines' DC and phase
    terms (~5e-6 N m each) drift the sliding sines by counts, and an offset of 2.3e-6 N m
    (1/40 of the torque quantum) lowered BIC by 145 while being within the input error;
    counted in C, it is not resolved and the symmetric model is kept. A fit without a
    covariance (not finite) is not resolved.
    """
    rows = extra_quantities(fit, rich, simple)
    if not rows:
        return True
    L = np.vstack(rows)
    names = list(fit.names)
    est = np.array([fit.estimate[n] for n in names])
    sel = getattr(fit, "cov_selection", None)
    C = L @ np.asarray(fit.cov if sel is None else sel) @ L.T
    if not np.all(np.isfinite(C)) or C.size == 0:
        return False
    d = L @ est
    w = float(d @ np.linalg.pinv(C, rcond=1e-12) @ d)
    return w > len(rows) * math.log(max(n_eff, math.e))


def admissible(
    fits: dict[Candidate, NLSFit], n_eff: float, simpler: Sequence[Candidate] = ()
) -> dict[Candidate, bool]:
    """Tell per candidate whether its extra quantities are resolved.

    A candidate is admissible when its extra quantities over every simpler candidate it
    contains are :func:`resolved` (always True for a fit without ``cov``, and for the
    simplest). ``simpler``: candidates without a fit of their own (a base fit that failed)
    that still count as simpler models: the test needs only the richer candidate's fit and
    covariance, so a richer model is kept over a failed base only where the data resolve
    what it adds.
    """
    every = [*fits, *[c for c in simpler if c not in fits]]

    def ok(c: Candidate) -> bool:
        f = fits[c]
        if not hasattr(f, "cov"):
            return True
        return all(resolved(f, c, s, n_eff) for s in every if s != c and c.contains(s))

    return {c: ok(c) for c in fits}


def rank(
    fits: dict[Candidate, NLSFit],
    n_eff: float,
    threshold: float,
    simpler: Sequence[Candidate] = (),
) -> tuple[Candidate | None, dict[Candidate, float], bool]:
    """Return the kept candidate, each candidate's BIC, and whether the ranking is decided.

    The candidate with the fewest parameters whose BIC is within ``threshold`` of the lowest
    is kept (a richer model must lower BIC by more than the threshold), among the
    candidates whose extra quantities over every simpler one they contain are resolved
    beyond the full error (:func:`resolved`; fits without ``cov``, as in the rule's unit
    test, are not judged). Decided is False when another candidate's BIC at its predicted
    minimum (a capped solve that did not converge; a lower bound of its cost) would change
    that choice. ``simpler``: candidates that are not ranked (a failed base fit) but whose
    model a richer candidate must resolve its extras over (:func:`admissible`); where no
    ranked candidate does, the kept candidate is None (nothing the data support).
    """
    adm = admissible(fits, n_eff, simpler)
    if not any(adm.values()):
        return None, {c: math.nan for c in fits}, True

    def bic(f: NLSFit, lower: bool) -> float:
        ssr = f.ssr
        if lower and not f.success:
            ssr = max(f.ssr - 2 * f.predicted_decrease, 1e-300)
        if not (math.isfinite(ssr) and ssr > 0):
            return math.inf
        return n_eff * math.log(ssr / f.n) + len(f.names) * math.log(n_eff)

    def choose(lower: bool) -> Candidate:
        # the candidate with fewest parameters whose BIC is within the threshold of the best
        # (a richer model must earn its parameters by more than the threshold)
        b = {c: bic(f, lower=lower and c != kept) for c, f in fits.items() if adm[c]}
        best = min(b.values())
        ok = [c for c in b if b[c] <= best + threshold]
        return min(ok, key=lambda c: (len(fits[c].names), c.richness))

    kept = choose(False)
    bics = {c: bic(f, lower=False) for c, f in fits.items()}
    return kept, bics, choose(True) == kept
