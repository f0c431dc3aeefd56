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
In a ``closed_loop_run`` the samples near rest (|v| below :func:`slow_speed`, the inverse
model's rule) are left out: there stick and presliding break Eq. 4.3's sgn model and the
drive's reaction to the encoder's noise flips the sign of the differenced velocity; kept, they
biased the virtual rigid axes' viscous by +1.1 % (linear) and +10.5 % (rotary) and Coulomb by
-0.7 % and -1.9 %, left out +0.2 % / +2.6 % and +0.04 % / -0.06 %.
The classical model has no internal state, so nothing is integrated and nothing can drift; an
output-error simulation would have to cross the stiction switch, whose derivative is the
smoothing's 1/v_eps. In stiction (sine_torque, step_torque below break-away) the classical
model cannot carry the presliding torque a LuGre rig shows, and that misfit appears as its
larger residual (``residual_rms_by_kind``): the model comparison.

Weights, sandwich covariance, determinedness, report: the engine's
(:mod:`servoforge.identify.nls.engine`; one law, ``"classical"``; no sigma_0 selection).
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from ...models.errors import InputError
from ...models.friction import FRICTION_P, stribeck_smooth_expr
from ...models.params import LuGreParams, StribeckParams
from ...models.rig import RIG_P
from ..logs import Log
from ..manifest import FitSpec, Manifest
from .problems import SKIPPED_KINDS, LogProblem, require_inertia, torque_log_motion
from .starts import SOURCE_FIXED, SOURCE_PROCEDURE, SOURCE_START, fill_from_data
from .variables import stribeck_fields

__all__ = [
    "ClassicalModel",
    "CLASSICAL_FREE",
    "smoothing_velocity",
    "static_log_function",
    "prepare_classical",
    "classical_residual",
    "classical_start",
    "procedure_classical",
]

#: Friction parameters of Eq. 4.3 (per direction: the ``_neg`` ones too).
CLASSICAL_FREE = ("Tc", "Ts", "sigma2", "vs")
_FUN: dict[int, ca.Function] = {}


class ClassicalModel:
    """The classical Eq. 4.3 model: one law, ``"classical"``; written as ``[classical]``."""

    name = "classical"
    section = "classical"
    selection_labels: dict[str, tuple[str, str]] = {}  # one law: nothing to select

    def laws(self, spec: FitSpec) -> list[str]:
        """One law (no sigma_0 selection)."""
        return ["classical"]

    def free_base(self, law: str) -> tuple[str, ...]:
        """Eq. 4.3's parameters."""
        return CLASSICAL_FREE

    def declared(self, spec: FitSpec, law: str) -> set[str]:
        """``[fit] free`` as names of this model."""
        return set(spec.free or ())

    def law_label(self, law: str) -> str:
        """Return the model as named in messages."""
        return "classical model, Eq. 4.3"

    def short_label(self, law: str, smoothing: dict | None = None) -> str:
        """Return the model as named in the summary."""
        ve = (smoothing or {}).get("v_eps")
        return f"classical Eq. 4.3, sgn(v) ~ tanh(v / {'-' if ve is None else f'{ve:.4g}'})"

    def plot_label(self, law: str) -> str:
        """Return the model as named in plot titles."""
        return "classical Eq. 4.3"

    def prepare(
        self, logs: list[Log], spec: FitSpec, *, v_eps: float | None = None
    ) -> list[LogProblem]:
        """Torque-residual problems (:func:`prepare_classical`)."""
        return prepare_classical(logs, spec, v_eps=v_eps)

    def components(self, law: str, val) -> tuple[Any, Any, Any]:
        """(k1, k2, k3): not read by the static residual (held at the carrier's)."""
        return val("k1"), val("k2"), val("k3")

    def complete_values(self, law: str, vals: dict, start: dict) -> None:
        """Nothing to fill."""

    def params(self, fit: Any) -> StribeckParams:
        """Return the Eq. 4.3 parameter set (``[classical]`` section) of a solved fit."""
        return StribeckParams(**stribeck_fields(fit))

    def start(self, proc: Any, manifest: Manifest, record: dict | None = None) -> LuGreParams:
        """Start point (:func:`classical_start`)."""
        return classical_start(proc, manifest, record)

    def procedure_estimate(self, proc: Any) -> StribeckParams | None:
        """Return the procedure's Eq. 4.3 estimate (:func:`procedure_classical`)."""
        return procedure_classical(proc)

    def smoothing(self, probs: list[LogProblem]) -> dict | None:
        """Return the sgn(v) smoothing (rule and v_eps) of the fitted problems."""
        return {
            "rule": "sgn(v) ~ tanh(v / v_eps), v_eps = largest position quantum / (2 dt) of "
            "the logs",
            "v_eps": probs[0].data["v_eps"] if probs else None,
        }

    def notes(self, probs: list[LogProblem]) -> list[str]:
        """State the smoothing in the report."""
        v_eps = probs[0].data["v_eps"] if probs else None
        return [
            f"classical model (Eq. 4.3): sgn(v) smoothed as tanh(v / v_eps), v_eps = {v_eps:.3g} "
            "(the logs' velocity resolution); torque residual along the measured motion"
        ]

    def assumptions(self, law: str, smoothing: dict | None) -> list[str]:
        """Return the ``[meta] assumptions`` line of a result set."""
        return [
            "NLS over every fitted log: classical Eq. 4.3 (torque residual along the measured "
            f"motion), sgn(v) smoothed as tanh(v / v_eps), v_eps = {smoothing['v_eps']:.3g}"
        ]


def smoothing_velocity(logs: list[Log]) -> float:
    """v_eps of the sgn(v) smoothing: the logs' largest velocity resolution (module doc)."""
    out = 1e-9
    for lg in logs:
        if lg.entry.kind in SKIPPED_KINDS:
            continue
        t = np.asarray(lg.t, dtype=float)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        if "position" in lg.signals and dt > 0:
            q = lg.resolution.get("position", 0.0) or _data_quantum(lg["position"])
            out = max(out, q / (2 * dt))
        else:
            out = max(out, lg.resolution.get("velocity", 0.0) or 0.0)
    return out


def slow_speed(v: np.ndarray, q: float, dt: float) -> float:
    """Return the speed below which the classical fit leaves a closed-loop run's samples out.

    The speed is max(5 q / dt, 3 % of the 99th-percentile |v|) (the inverse model's rule,
    :mod:`servoforge.identify.idim`).
    """
    top = float(np.percentile(np.abs(v), 99)) if v.size else 0.0
    return max(5 * q / dt, 0.03 * top)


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


def prepare_classical(logs: list[Log], spec: FitSpec, *, v_eps: float | None = None) -> list:
    """Turn every usable log into a torque-residual problem (``residual = "static"``).

    ``v_eps``: the sgn(v) smoothing velocity; default :func:`smoothing_velocity` of ``logs``
    (a held-out log is evaluated with the fit's own v_eps, the model that was identified).

    Parameters
    ----------
    logs
        The logs to prepare (the kinds the classical fit cannot use are skipped).
    spec
        The manifest's ``[fit]``.
    v_eps
        The sgn(v) smoothing velocity, or None for :func:`smoothing_velocity` of ``logs``.

    Returns
    -------
    list of LogProblem
        One problem per usable log.

    Raises
    ------
    InputError
        A log on a fixed-load rig without the position, or a rig without J_m not fitted.
    """
    if v_eps is None:
        v_eps = smoothing_velocity(logs)
    out = []
    for lg in logs:
        kind, rig = lg.entry.kind, lg.entry.rig
        if kind in SKIPPED_KINDS:
            continue
        require_inertia(lg, spec, "classical NLS fit")
        t = np.asarray(lg.t, dtype=float)
        tq = np.asarray(lg["torque"], dtype=float)
        ti = t[1:-1]
        if "position" in lg.signals:
            th = np.asarray(lg["position"], dtype=float)
            v, a = torque_log_motion(kind, th, t, spec)
            tq_i = tq[1:-1]
            th_i = th[1:-1] - (th[0] if rig.free else 0.0)
            if kind == "closed_loop_run":  # near rest left out (module docstring)
                q = lg.resolution.get("position", 0.0) or _data_quantum(th)
                k = np.abs(v) >= slow_speed(v, q, float(np.median(np.diff(t))))
                ti, v, a, tq_i, th_i = t[1:-1][k], v[k], a[k], tq_i[k], th_i[k]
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
        res_t = lg.resolution.get("torque", 0.0) or 0.0
        data = {
            "theta": th_i,
            "v": v,
            "a": a,
            "T": tq_i,
            "keep": np.ones(ti.size, dtype=bool),
            "v_eps": v_eps,
        }
        out.append(
            LogProblem(
                lg,
                rig,
                "static",
                ti,
                data,
                1,
                "foh",
                "N m",
                res_t / math.sqrt(12),
                evaluator=classical_residual,
            )
        )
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


def classical_start(proc, manifest: Manifest, record: dict | None = None) -> LuGreParams:
    """Return the start point of the classical fit.

    The start is the procedure's map (or LuGre set), then ``[fit] start``; what is still missing
    comes from the data's inverse model (:func:`.starts.fill_from_data`). ``record`` (if given)
    receives each start value's origin (``"sources"``) and the IDIM.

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
    src = dict.fromkeys(vals, SOURCE_PROCEDURE)
    for key, tab in ((SOURCE_START, spec.start), (SOURCE_FIXED, spec.fixed)):
        given = {k: v for k, v in tab.items() if k in CLASSICAL_FREE}
        vals.update(given)
        src.update(dict.fromkeys(given, key))
    if record is not None:
        record["sources"] = src
    fill_from_data(proc, manifest, "classical", vals, CLASSICAL_FREE, record)
    missing = [n for n in CLASSICAL_FREE if n not in vals]
    if missing:
        raise InputError(
            "the classical NLS fit needs a start point: the procedure gave no Stribeck map, "
            f"the logs no inverse-model fit, and [fit] start lacks {', '.join(missing)}",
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
    """Return the procedure's Eq. 4.3 estimate.

    The estimate is its first constant-speed map's fit, per direction where the map has both
    (the values the classical fit starts from), else the Stribeck part of its LuGre set; None
    when the procedure found neither.
    """
    if proc.maps:
        return next(iter(proc.maps.values())).params()
    fr = proc.params.get("friction") if proc.params is not None else None
    if fr is None:
        return None
    names = StribeckParams.quantity_names()
    return StribeckParams(**{k: v for k, v in fr.to_mapping().items() if k in names})
