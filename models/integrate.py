"""Integration of model ODE Functions over time with CasADi's SUNDIALS integrators.

The default is CVODES with BDF and Newton iterations: the LuGre bristle dynamics are stiff
(sigma0 / sigma1 puts eigenvalues near -1e2..-1e5 against a mechanical time scale of seconds),
so an explicit or non-stiff method would need microsecond steps everywhere; BDF takes large
steps in sliding and small ones only around stiction transitions. Discontinuous inputs
(a step, the end of a ramp) are passed as ``breaks``: the integration restarts there instead
of letting the step-size control stumble over the kink.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

__all__ = ["integrate_ode", "rk4"]


def integrate_ode(
    rhs: ca.Function,
    x0: Sequence[float],
    t: Sequence[float],
    *,
    u: Callable[[ca.SX], ca.SX] | float | None = None,
    params: Sequence[Sequence[float] | float] = (),
    breaks: Sequence[float] = (),
    rtol: float = 1e-9,
    atol: float = 1e-12,
    max_step: float | None = None,
    method: str = "cvodes",
) -> np.ndarray:
    """Integrate ``xdot = rhs(x, u(t), *params)[0]`` and sample it at ``t``.

    Parameters
    ----------
    rhs
        CasADi Function whose first input is the state, second the input (if ``u`` is given),
        then the parameter vectors; its first output is the state derivative.
    x0
        Initial state at ``t[0]``.
    t
        Increasing output times [s]; ``t[0]`` is the initial time.
    u
        Input as a symbolic function of time (e.g. ``lambda t: 1.0 * t``), a constant, or None
        if ``rhs`` has no input.
    params
        Numeric parameter vectors passed after the input.
    breaks
        Times where the input is discontinuous; the integrator restarts there.
    rtol, atol
        Integrator tolerances (relative, absolute in state units).
    max_step
        Largest internal step [s], if the input has features shorter than the output grid.
    method
        ``"cvodes"`` (BDF, stiff; default) or ``"idas"``.

    Returns
    -------
    numpy.ndarray
        ``(len(t), nx)`` states at ``t``.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must be a strictly increasing vector of at least two times")
    ts = ca.SX.sym("t")
    x = ca.SX.sym("x", rhs.size1_in(0))
    args = [x]
    if u is not None:
        args.append(u(ts) if callable(u) else ca.SX(float(u)))
    args += [ca.DM(np.atleast_1d(np.asarray(p, dtype=float))) for p in params]
    xdot = rhs(*args)
    xdot = xdot[0] if isinstance(xdot, tuple | list) else xdot
    dae = {"x": x, "t": ts, "ode": xdot}
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 1_000_000}
    if max_step is not None:
        opts["max_step_size"] = max_step

    out = np.empty((t.size, x.numel()))
    out[0] = np.asarray(x0, dtype=float).ravel()
    edges = [t[0]] + sorted(b for b in breaks if t[0] < b < t[-1]) + [t[-1]]
    xk = out[0]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        idx = np.nonzero((t > a) & (t <= b))[0]
        grid = list(t[idx]) if idx.size else []
        if not grid or grid[-1] < b:
            grid.append(b)
        integ = ca.integrator("sim", method, dae, a, grid, opts)
        xs = np.array(integ(x0=xk)["xf"]).T.reshape(len(grid), -1)
        out[idx] = xs[: idx.size]
        xk = xs[-1]
    return out


def rk4(f: Callable, x, h: float, substeps: int = 1):
    """``substeps`` classical Runge-Kutta steps of size ``h`` of ``dx/dt = f(x)``.

    For fixed-step loops that must be expressible in SX (a controller tick, a plant tick in
    a mapaccum, generated C): CVODES cannot be generated. ``f`` may return SX, MX or DM; the
    arithmetic is the same in every caller, so twins built on it agree to the last bit.

    Parameters
    ----------
    f
        ``x -> dx/dt``.
    x
        The state (SX, MX, DM or a NumPy array).
    h
        Step size [s].
    substeps
        Steps taken.

    Returns
    -------
    same type as ``f``'s result
        The state after ``substeps`` steps.
    """
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x
