"""The classical friction model of Eq. 4.3 fitted by the NLS machinery (``--model classical``).

Model: J_m a + K_C theta + T_fr(v) = T with T_fr the Stribeck curve of Eq. 4.3 (Coulomb,
Stribeck, viscous, a constant offset per rig, per direction where ``[fit] per_direction``),
built from :func:`servoforge.models.friction.stribeck_smooth_expr` (one copy of the model).
The inertia J_m is fitted per rig where ``[fit] inertia`` says so.

Smoothing of sgn(v)
-------------------
sgn(v) has no derivative at v = 0 and Gauss-Newton needs one, so the fitted friction is
tanh(v / v_eps) S(v) + sigma_2 v + offset. Rule for v_eps: the **velocity resolution of the
logs**, the largest over the fitted logs of (position quantum) / (2 dt) (the step of the
central-difference velocity; the velocity quantum for a log of velocity only), floored at
1e-9. A measured velocity below it cannot be told from rest, so smoothing over that band
loses nothing the logs hold; v_eps is written in the report (``smoothing``).

Residual: always the **torque residual along the measured motion** (velocity and acceleration
are central differences of the logged position), for every kind, on free and fixed-load rigs.
The classical model has no internal state, so nothing is integrated and nothing can drift; an
output-error simulation would have to cross the stiction switch, whose derivative is the
smoothing's 1/v_eps. In stiction (sine_torque, step_torque below break-away) the classical
model cannot carry the presliding torque a LuGre rig shows, and that misfit appears as its
larger residual (``residual_rms_by_kind``): the model comparison.

Weights, sandwich covariance, determinedness, report: those of :mod:`servoforge.identify.nls`
(one ``law``, ``"classical"``; no sigma_0 selection).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import casadi as ca
import numpy as np

from ..models.errors import InputError
from ..models.friction import FRICTION_P, stribeck_smooth_expr
from ..models.params import LuGreParams, StribeckParams
from ..models.rig import RIG_P
from .logs import Log
from .manifest import FitSpec, Manifest
from .nls_units import apply_unit_labels

__all__ = [
    "CLASSICAL_FREE",
    "smoothing_velocity",
    "static_log_function",
    "prepare_classical",
    "classical_residual",
    "classical_start",
    "fit_classical",
    "classical_params",
    "procedure_classical",
]

#: Friction parameters of Eq. 4.3 (per direction: the ``_neg`` ones too).
CLASSICAL_FREE = ("Tc", "Ts", "sigma2", "vs")
_SKIP = ("square_torque_pd", "start_stop")


def smoothing_velocity(logs: list[Log]) -> float:
    """v_eps of the sgn(v) smoothing: the logs' largest velocity resolution (module doc)."""
    out = 1e-9
    for lg in logs:
        if lg.entry.kind in _SKIP:
            continue
        t = np.asarray(lg.t, dtype=float)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        if "position" in lg.signals and dt > 0:
            q = lg.resolution.get("position", 0.0) or _data_quantum(lg["position"])
            out = max(out, q / (2 * dt))
        else:
            out = max(out, lg.resolution.get("velocity", 0.0) or 0.0)
    return out


def _data_quantum(x) -> float:
    """Smallest nonzero step of a logged signal (an upper bound of its quantum)."""
    d = np.abs(np.diff(np.asarray(x, dtype=float)))
    d = d[d > 0]
    return float(d.min()) if d.size else 0.0


def static_log_function(n: int) -> ca.Function:
    """``(theta, v, a, T, v_eps, p_rig, p_fric) -> (r, dr/dp)`` over ``n`` samples.

    r = J_m a + K_C theta + T_fr(v) - T (model torque minus measured torque), T_fr the
    smoothed Eq. 4.3; dr/dp its exact derivative in [p_rig; p_fric] (n x (2 + 13)).
    """
    th, v, a, T, ve = (ca.SX.sym(k) for k in ("theta", "v", "a", "T", "v_eps"))
    pr, pf = ca.SX.sym("p_rig", len(RIG_P)), ca.SX.sym("p_fric", len(FRICTION_P))
    r = pr[0] * a + pr[1] * th + stribeck_smooth_expr(v, pf, ve) - T
    dr = ca.jacobian(r, ca.vertcat(pr, pf))
    one = ca.Function("static_r", [th, v, a, T, ve, pr, pf], [r, dr.T])
    return one.map(n)


_FUN: dict[int, ca.Function] = {}


def prepare_classical(logs: list[Log], spec: FitSpec, *, v_eps: float | None = None) -> list:
    """Torque-residual problems (``residual = "static"``) of every usable log.

    ``v_eps``: the sgn(v) smoothing velocity; default :func:`smoothing_velocity` of ``logs``
    (a held-out log is evaluated with the fit's own v_eps, the model that was identified).

    Raises
    ------
    InputError
        A log on a fixed-load rig without the position, or a rig without J_m not fitted.
    """
    from .nls import LogProblem, _central, require_inertia

    if v_eps is None:
        v_eps = smoothing_velocity(logs)
    out = []
    for lg in logs:
        kind, rig = lg.entry.kind, lg.entry.rig
        if kind in _SKIP:
            continue
        require_inertia(lg, spec, "classical NLS fit")
        t = np.asarray(lg.t, dtype=float)
        tq = np.asarray(lg["torque"], dtype=float)
        if "position" in lg.signals:
            th = np.asarray(lg["position"], dtype=float)
            v, a = _central(th, t)
            tq_i = tq[1:-1]
            th_i = th[1:-1] - (th[0] if rig.free else 0.0)
        else:
            if not rig.free:
                raise InputError(
                    f"a {kind} log on a rig with a fixed load needs the position",
                    path=lg.path,
                    field="position",
                )
            vel = np.asarray(lg["velocity"], dtype=float)
            v = vel[1:-1]
            a = (vel[2:] - vel[:-2]) / (t[2:] - t[:-2])
            th_i = np.zeros_like(v)
            tq_i = tq[1:-1]
        ti = t[1:-1]
        res_t = lg.resolution.get("torque", 0.0) or 0.0
        data = {
            "theta": th_i,
            "v": v,
            "a": a,
            "T": tq_i,
            "keep": np.ones(ti.size, dtype=bool),
            "v_eps": v_eps,
        }
        out.append(LogProblem(lg, rig, "static", ti, data, 1, "foh", "N m", res_t / math.sqrt(12)))
    return out


def classical_residual(pb, pv: np.ndarray, *, jac: bool = True):
    """Prediction (model torque), raw residual and its derivative in [p_rig; p_fric]."""
    d = pb.data
    n = d["v"].size
    if n not in _FUN:
        _FUN[n] = static_log_function(n)
    r, dr = _FUN[n](
        d["theta"][None], d["v"][None], d["a"][None], d["T"][None], d["v_eps"], pv[:2], pv[2:]
    )
    r = np.array(r).ravel()
    return d["T"] + r, r, (np.array(dr).T if jac else None)


def classical_start(proc, manifest: Manifest) -> LuGreParams:
    """Start of the classical fit: the procedure's map (or LuGre set), then ``[fit] start``.

    Returned as a LuGre carrier (sigma0 = 1, sigma1 = 0) for the shared machinery; the
    classical residual reads only Tc, Ts, sigma2, vs, offset.

    Raises
    ------
    InputError
        No start for one of Tc, Ts, sigma2, vs (names ``fit.start``).
    """
    spec = manifest.fit
    vals: dict[str, float] = {}
    fr = proc.params.get("friction") if proc.params is not None else None
    if fr is not None:
        vals.update(Tc=fr.Tc, Ts=fr.Ts, sigma2=fr.sigma2, vs=fr.vs)
    if proc.maps:
        mp = next(iter(proc.maps.values())).pos
        vals.update(Tc=mp.Tc, Ts=max(mp.Ts, mp.Tc), sigma2=mp.sigma2, vs=mp.vs)
    vals.update({k: v for k, v in spec.start.items() if k in CLASSICAL_FREE})
    vals.update({k: v for k, v in spec.fixed.items() if k in CLASSICAL_FREE})
    missing = [n for n in CLASSICAL_FREE if n not in vals]
    if missing:
        raise InputError(
            "the classical NLS fit needs a start point: the procedure gave no Stribeck map and "
            f"[fit] start lacks {', '.join(missing)}",
            path=manifest.path,
            field="fit.start",
            hint="give [fit.start] values for Tc, Ts, sigma2, vs, or add constant_speed logs",
        )
    return LuGreParams(
        Tc=vals["Tc"],
        Ts=max(vals["Ts"], vals["Tc"]),
        sigma2=vals["sigma2"],
        vs=vals["vs"],
        sigma0=1.0,
        sigma1=0.0,
    )


def procedure_classical(proc) -> StribeckParams | None:
    """The procedure's Eq. 4.3 estimate: its first constant-speed map's fit, per direction
    where the map has both (the values the classical fit starts from), else the Stribeck
    part of its LuGre set; None when the procedure found neither."""
    if proc.maps:
        return next(iter(proc.maps.values())).params()
    fr = proc.params.get("friction") if proc.params is not None else None
    if fr is None:
        return None
    names = StribeckParams.quantity_names()
    return StribeckParams(**{k: v for k, v in fr.to_mapping().items() if k in names})


def classical_params(fit) -> StribeckParams:
    """The Eq. 4.3 parameter set (``[classical]`` section) of a solved classical fit."""
    from .nls import stribeck_fields  # nls imports this module: resolve at call time

    return StribeckParams(**stribeck_fields(fit))


def fit_classical(
    manifest: Manifest,
    logs: list[Log],
    start: LuGreParams,
    *,
    progress: Callable[[str], None] | None = None,
):
    """Fit Eq. 4.3 to every ``role = "fit"`` log (see the module docstring)."""
    from ..models.params import RigParams
    from .nls import NLSResult, check_supports, fit_lugre

    spec = manifest.fit
    fit_logs = [lg for lg in logs if lg.entry.role == "fit"]
    probs = prepare_classical(fit_logs, spec)
    apply_unit_labels(probs)
    check_supports(manifest, probs)
    rigs = {pb.rig.name: pb.rig for pb in probs}
    fit = fit_lugre(probs, start, rigs, spec, "classical", progress=progress)
    failed = not fit.success
    params = None if failed else classical_params(fit)
    rig_params = {}
    if not failed:
        for name, rig in rigs.items():
            J = fit.values.get(f"J_m@{name}", rig.J_m)
            rig_params[name] = RigParams(
                J_m=J, K_C=rig.K_C, rated_torque=rig.rated_torque, counts_per_rev=rig.counts_per_rev
            )
    v_eps = probs[0].data["v_eps"] if probs else None
    notes = [
        f"classical model (Eq. 4.3): sgn(v) smoothed as tanh(v / v_eps), v_eps = {v_eps:.3g} "
        "(the logs' velocity resolution); torque residual along the measured motion"
    ]
    smoothing = {
        "rule": "sgn(v) ~ tanh(v / v_eps), v_eps = largest position quantum / (2 dt) of the logs",
        "v_eps": v_eps,
    }
    return NLSResult(
        {"classical": fit}, "classical", None, probs, params, rig_params, failed, notes, smoothing
    )
