"""The solver of the NLS fit: projected Levenberg-Marquardt on box bounds (:func:`gauss_newton`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["GNSolution", "gauss_newton"]


@dataclass
class GNSolution:
    """Result of :func:`gauss_newton` (fields named as scipy's ``OptimizeResult``)."""

    x: np.ndarray
    status: int  # 1: converged; 0: iteration limit; -1: no descent; -2: non-finite; -3: error
    message: str
    njev: int
    active_mask: np.ndarray
    predicted_decrease: float


def gauss_newton(
    fun: Callable[[np.ndarray], np.ndarray],
    fun_jac: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    y0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    max_iterations: int = 50,
    tol: float = 1e-4,
    progress: Callable[[int, float], None] | None = None,
    jac_first: bool = True,
) -> GNSolution:
    """Minimize 0.5 |r(y)|^2 on box bounds by projected Levenberg-Marquardt.

    Step: (J^T J + lam diag(J^T J)) d = -J^T r on the variables not held at a bound (a bound
    holds a variable when the gradient pushes it outward); the step is clipped to the box,
    accepted when the cost falls (lam / 4) and retried with lam * 8 otherwise. Converged when
    the Gauss-Newton predicted decrease of the cost 0.5 |r|^2 is below ``tol`` (the step is
    then a few hundredths of a standard error: 0.5 d^T J^T J d < tol).

    The iterate stays where the model is finite: a trial point is accepted only if its
    residual **and its Jacobian** are finite (a stiff rig's sensitivities can overflow where
    its states do not); otherwise the step is shortened (lam * 8) like a cost increase. A
    linear-algebra failure (a singular damped system, a non-converging least squares) ends
    the solve with status -3 and its reason at the last accepted iterate; nothing is raised.

    ``jac_first``: the first trial of an iteration is evaluated with its Jacobian (usually
    accepted: one model evaluation instead of two; the same iterates). False evaluates the
    cost first, as the solver did before (kept for ``benchmarks/bench_identify.py``).

    Parameters
    ----------
    fun
        The residual r(y).
    fun_jac
        The residual and its Jacobian (r(y), dr/dy).
    y0
        The start point (clipped to the box).
    lo, hi
        The box bounds (may be infinite).
    max_iterations
        The iteration limit.
    tol
        Convergence threshold of the predicted cost decrease.
    progress
        Called as ``progress(iteration, cost)`` each iteration, or None.
    jac_first
        Evaluate each iteration's first trial with its Jacobian.

    Returns
    -------
    GNSolution
        The last accepted iterate ``x``, its ``status`` and ``message``, the Jacobian count,
        the variables held at a bound and the last predicted decrease.
    """
    y = np.clip(np.asarray(y0, dtype=float), lo, hi)
    best = [y]  # the last accepted iterate (what is returned when the solve raises)
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            return _lm(fun, fun_jac, y, lo, hi, max_iterations, tol, progress, best, jac_first)
    except (np.linalg.LinAlgError, FloatingPointError, ArithmeticError) as exc:
        return GNSolution(
            best[0],
            -3,
            f"linear algebra failed: {type(exc).__name__}: {exc}",
            0,
            np.zeros(y.size, dtype=bool),
            np.inf,
        )


def _finite(*arrays: np.ndarray) -> bool:
    return all(bool(np.all(np.isfinite(a))) for a in arrays)


def _lm(fun, fun_jac, y, lo, hi, max_iterations, tol, progress, best, jac_first) -> GNSolution:
    r, J = fun_jac(y)
    cost = 0.5 * float(r @ r)
    lam = 1e-3
    active = np.zeros(y.size, dtype=bool)
    pred = np.inf
    for k in range(1, max_iterations + 1):
        if progress:
            progress(k, cost)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
            return GNSolution(
                y, -2, "non-finite residual or Jacobian (model unstable here)", k, active, np.inf
            )
        g = J.T @ r
        active = ((y <= lo) & (g > 0)) | ((y >= hi) & (g < 0))
        free = ~active
        H = J[:, free].T @ J[:, free]
        # undamped Gauss-Newton decrease (what a full step would gain)
        d_gn = np.linalg.lstsq(J[:, free], -r, rcond=1e-12)[0]
        pred = 0.5 * float(np.sum((J[:, free] @ d_gn) ** 2))
        if pred < tol:
            return GNSolution(
                y, 1, "converged: predicted decrease below tolerance", k, active, pred
            )
        accepted = False
        for attempt in range(12):
            D = np.diag(np.diag(H)) + 1e-12 * np.eye(H.shape[0])
            d = np.linalg.solve(H + lam * D, -g[free])
            y_try = y.copy()
            y_try[free] = np.clip(y[free] + d, lo[free], hi[free])
            # the first trial of an iteration is usually accepted: evaluated with its Jacobian
            # at once (one model evaluation instead of two); a retry only needs the cost
            J_try = None
            if attempt == 0 and jac_first:
                r_try, J_try = fun_jac(y_try)
            else:
                r_try = fun(y_try)
            c_try = 0.5 * float(r_try @ r_try)
            if np.isfinite(c_try) and c_try < cost:
                r_new, J_new = (r_try, J_try) if J_try is not None else fun_jac(y_try)
                if _finite(r_new, J_new):  # a point the next step can start from
                    y, lam, r, J = y_try, max(lam / 4, 1e-9), r_new, J_new
                    cost = 0.5 * float(r @ r)
                    best[0] = y
                    accepted = True
                    break
            lam *= 8
        if not accepted:
            ok = pred < max(100 * tol, 1e-5 * cost)  # at the round-off of the residual
            return GNSolution(
                y,
                1 if ok else -1,
                "converged: no further decrease at round-off"
                if ok
                else "no descent: the damped Gauss-Newton step does not lower the cost",
                k,
                active,
                pred,
            )
    return GNSolution(
        y, 0, f"iteration limit {max_iterations} reached", max_iterations, active, pred
    )
