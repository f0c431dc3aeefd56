"""Selection between the laws of one friction model (LuGre: sigma_0(z) against constant).

**BIC on an effective sample size** (why: :mod:`servoforge.identify.nls`): BIC = n_eff
ln(SSR/N) + k ln(n_eff), n_eff = sum_i N_i / tau_i. The model lists its laws richest first
(``laws``: ``["z", "constant"]``); the richer law is kept when it lowers BIC by more than
``[fit] bic_threshold``. Both laws are first solved to at most :data:`ALTERNATIVE_CAP`
iterations (a cost only has to rank a law); a law whose capped solve stopped early is ranked at
its Gauss-Newton predicted minimum, refitted to convergence only where that decides, and the
kept law is always solved to convergence.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from .statistics import NLSFit

__all__ = ["ALTERNATIVE_CAP", "select_law"]

#: Iteration cap of each law's first solve in a selection (the kept law then converges).
ALTERNATIVE_CAP = 8


def select_law(
    model: Any,
    fits: dict[str, NLSFit],
    threshold: float,
    refit: Callable[[str], NLSFit],
) -> tuple[str, dict[str, Any]]:
    """Return the kept law and the selection record; ``fits`` is updated with any refit.

    ``fits`` holds the capped solves of the two laws, richest first; ``refit(law)`` solves a
    law to convergence from where its capped solve stopped (same weights).
    """
    rich, simple = list(fits)
    n_eff = fits[rich].n_eff

    def bic(f: NLSFit, lower: bool = False) -> float:
        ssr = f.ssr
        if lower and not f.success:  # ranked at its Gauss-Newton predicted minimum
            ssr = max(f.ssr - 2 * f.predicted_decrease, 1e-300)
        return n_eff * math.log(ssr / f.n) + len(f.names) * math.log(n_eff)

    def verdict() -> str | None:
        # the richer law kept only if even the most favourable simple fit loses by the
        # threshold; the simple law kept only if even the most favourable rich fit does
        # not win by it
        d_hi = bic(fits[simple]) - bic(fits[rich], lower=True)
        d_lo = bic(fits[simple], lower=True) - bic(fits[rich])
        if d_lo > threshold:
            return rich
        if d_hi <= threshold:
            return simple
        return None

    chosen = verdict()
    for law in (rich, simple):
        if chosen is not None:
            break
        if not fits[law].success:
            fits[law] = refit(law)
            chosen = verdict()
    if chosen is None:
        chosen = rich if bic(fits[simple]) - bic(fits[rich]) > threshold else simple
    if not fits[chosen].success:
        fits[chosen] = refit(chosen)
    fr, fs = fits[rich], fits[simple]
    d = bic(fs, lower=True) - bic(fr, lower=True)
    fr.bic, fs.bic = bic(fr), bic(fs)
    alt = fits[simple if chosen == rich else rich]
    key = label = model.selection_labels  # law -> (report key, name)
    selection = {
        "alternative": "converged"
        if alt.success
        else f"the rejected law's fit stopped at {ALTERNATIVE_CAP} iterations; ranked at "
        "its Gauss-Newton predicted minimum (a lower cost than it reached)",
        "test": "BIC on an effective sample size (n_eff = sum N_i / tau_i, tau_i the "
        "integrated autocorrelation time of log i's weighted residual)",
        f"bic_{key[simple][0]}": fs.bic,
        f"bic_{key[rich][0]}": fr.bic,
        "delta_bic": d,
        "threshold": threshold,
        "effective_samples": fr.n_eff,
        "samples": fr.n,
        "prefers": label[chosen][1],
    }
    return chosen, selection
