"""The LuGre friction model of the NLS fit.

The model (Eqs. 4.4-4.6 in the Eq. 4.13 rig; sigma_0 constant or sigma_0(z) of Eq. 4.33):
its residuals, free parameters, start point and result set.

Residuals (why they cannot drift: :mod:`servoforge.identify.nls`): a **position residual**
(output error) for logs on a fixed-load rig, simulated from rest by the Radau IIA sub-steps of
:mod:`.steps`, through a declared PD loop or P/PI cascade where the manifest gives one; a
**torque residual** along the measured motion for logs on a free rig, the bristle state
integrated along the central-difference velocity after a pre-roll.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import casadi as ca
import numpy as np

from ...models.errors import InputError
from ...models.params import LuGreParams
from ..logs import Log
from ..manifest import CascadeSpec, FitSpec, Manifest, RigConfig
from .problems import (
    CLOSED_LOOP_KINDS,
    SKIPPED_KINDS,
    InputShift,
    LogProblem,
    basis_input_shift,
    central_differences,
    require_inertia,
    torque_log_motion,
)
from .starts import SOURCE_FIXED, SOURCE_PROCEDURE, SOURCE_START, fill_from_data
from .steps import (
    cascade_log_function,
    position_log_function,
    substeps_for,
    torque_log_function,
)
from .variables import stribeck_fields

__all__ = ["LuGreModel", "prepare_logs", "lugre_start"]

_LAWS = ("z", "constant")
_FREE = {
    "constant": ("Tc", "Ts", "sigma2", "vs", "sigma0", "sigma1"),
    "z": ("Tc", "Ts", "sigma2", "vs", "k1", "k2", "k3", "sigma1"),
}


class LuGreModel:
    """LuGre friction: the laws ``"z"`` (sigma_0(z), Eq. 4.33) and ``"constant"``."""

    name = "lugre"
    section = "friction"
    #: law -> (its key in the selection record, its name)
    selection_labels = {
        "z": ("sigma0_z", "sigma0(z) (Eq. 4.33)"),
        "constant": ("constant", "constant sigma0"),
    }

    def laws(self, spec: FitSpec) -> list[str]:
        """Return the sigma_0 laws to fit: both for ``[fit] sigma0 = "select"``."""
        return list(_LAWS) if spec.sigma0 == "select" else [spec.sigma0]

    def free_base(self, law: str) -> tuple[str, ...]:
        """Friction parameters the law frees (before ``[fit]``'s rules)."""
        return _FREE[law]

    def declared(self, spec: FitSpec, law: str) -> set[str]:
        """``[fit] free`` as names of this law (``k1`` frees sigma_0 of the constant law)."""
        declared = set(spec.free or ())
        if law == "constant" and "k1" in declared:
            declared.add("sigma0")
        return declared

    def law_label(self, law: str) -> str:
        """Return the law as named in messages."""
        return "LuGre model, " + {"z": "sigma0(z) law", "constant": "constant-sigma0 law"}[law]

    def short_label(self, law: str, smoothing: dict | None = None) -> str:
        """Return the law as named in the summary."""
        return {"z": "sigma0(z), Eq. 4.33", "constant": "constant sigma0"}[law]

    def plot_label(self, law: str) -> str:
        """Return the law as named in plot titles."""
        return {"z": "LuGre, sigma0(z)", "constant": "LuGre, constant sigma0"}[law]

    def prepare(self, logs: list[Log], spec: FitSpec, **_: Any) -> list[LogProblem]:
        """Position/torque-residual problems (:func:`prepare_logs`)."""
        return prepare_logs(logs, spec)

    def components(self, law: str, val) -> tuple[Any, Any, Any]:
        """(k1, k2, k3) of the friction vector from the law's variables."""
        if law == "constant":
            return val("sigma0"), 0.0, 1.0
        return val("k1"), val("k2"), val("k3")

    def complete_values(self, law: str, vals: dict, start: dict) -> None:
        """Fill the names the law does not fit (constant law: k1 = sigma_0, k2 = 0)."""
        if law == "constant":
            s0 = vals.get("sigma0", start["k1"])
            vals.update(k1=s0, k2=0.0, k3=start.get("k3", 1e-3), sigma0=s0)

    def params(self, fit: Any) -> LuGreParams:
        """Return the ``[friction]`` section of a solved fit."""
        v = fit.values
        kw = stribeck_fields(fit) | {"sigma1": v["sigma1"]}
        if fit.law == "z":
            kw.update(k1=v["k1"], k2=v["k2"], k3=v["k3"])
        else:
            kw.update(sigma0=v["sigma0"])
        return LuGreParams(**kw)

    def start(self, proc: Any, manifest: Manifest, record: dict | None = None) -> LuGreParams:
        """Start point from the procedure (:func:`lugre_start`)."""
        return lugre_start(proc, manifest, record)

    def procedure_estimate(self, proc: Any) -> LuGreParams | None:
        """Return the procedure's LuGre set (side by side with the NLS values)."""
        return proc.params.get("friction") if proc.params is not None else None

    def notes(self, probs: list[LogProblem]) -> list[str]:
        """Return the notes for the report (none)."""
        return []

    def smoothing(self, probs: list[LogProblem]) -> dict | None:
        """No smoothing: the LuGre model is smooth."""
        return None

    def assumptions(self, law: str, smoothing: dict | None) -> list[str]:
        """Return the ``[meta] assumptions`` line of a result set."""
        name = "Eq. 4.33 sigma0(z)" if law == "z" else "constant"
        return [
            f"NLS over every fitted log (Eq. 4.13 + LuGre, Radau IIA sub-steps); sigma0 law: {name}"
        ]


def lugre_start(proc: Any, manifest: Manifest, record: dict | None = None) -> LuGreParams:
    """Return the start point of the LuGre fit.

    The start is the procedure's LuGre set, map values where a map exists (the break-away reading of
    T_S carries the bristle damping), completed by ``[fit] start`` and what is still missing by the
    data's inverse model (:func:`.starts.fill_from_data`: closed-loop-only logs need no hand start).
    ``record`` (if given) receives each start value's origin (``"sources"``) and the IDIM.

    Raises
    ------
    InputError
        Neither the procedure nor ``[fit] start`` gives a complete start (names the field).
    """
    spec = manifest.fit
    fr = proc.params.get("friction") if proc.params is not None else None
    if fr is None:
        # what the procedure did find (map, sigma0 fit), completed by [fit] start / fixed
        vals: dict[str, float] = {}
        if proc.maps:
            mp = next(iter(proc.maps.values())).pos
            vals.update(Tc=mp.Tc, Ts=max(mp.Ts, mp.Tc), sigma2=mp.sigma2, vs=mp.vs)
            neg_start = _negative_start(proc)
        if proc.sigma0_fit is not None:
            s0 = proc.sigma0_fit
            vals.update(k1=s0.k1, k2=s0.k2, k3=s0.k3)
        if proc.steps:
            vals["sigma1"] = float(np.mean([st.sigma1 for st in proc.steps]))
        src = dict.fromkeys(vals, SOURCE_PROCEDURE)
        for key, tab in ((SOURCE_START, spec.start), (SOURCE_FIXED, spec.fixed)):
            vals.update(tab)
            src.update(dict.fromkeys(tab, key))
        if record is not None:
            record["sources"] = src
        need = ("Tc", "Ts", "sigma2", "vs")
        if "sigma0" not in vals and "k1" not in vals:
            need += ("sigma0",)
        fill_from_data(proc, manifest, "lugre", vals, need, record)
        stiff = vals.get("sigma0", vals.get("k1", 0.0) + vals.get("k2", 0.0))
        J = [lg.entry.rig.J_m for lg in proc.logs if lg.entry.rig.J_m and lg.entry.rig.K_C > 0]
        if "sigma1" not in vals and stiff > 0 and J:
            # every step log at the resolution limit (skipped): start sigma_1 at the critical
            # damping of the bristle spring against the motor inertia, 2 sqrt(sigma_0 J_m)
            vals["sigma1"] = 2 * math.sqrt(stiff * J[0])
            if record is not None:
                record["sources"]["sigma1"] = "critical damping 2 sqrt(sigma0 J_m) of the bristle"
        elif "sigma1" not in vals and stiff > 0:
            # a rigid rig: the same critical damping with the data's inertia (IDIM), else the
            # rigs' declared J_m
            J = list(((record or {}).get("idim") or {}).get("J_m", {}).values())
            J = J or [lg.entry.rig.J_m for lg in proc.logs if lg.entry.rig.J_m]
            if J:
                vals["sigma1"] = 2 * math.sqrt(stiff * J[0])
                if record is not None:
                    record["sources"]["sigma1"] = (
                        "critical damping 2 sqrt(sigma0 J_m) of the bristle"
                    )
        need = ("Tc", "Ts", "sigma2", "vs", "sigma1")
        missing = [n for n in need if n not in vals]
        if "sigma0" not in vals and "k1" not in vals:
            missing.append("sigma0")
        if missing:
            raise InputError(
                "the NLS fit needs a start point: the procedure gave no LuGre set, the logs no "
                f"inverse-model fit, and [fit] start lacks {', '.join(missing)}",
                path=manifest.path,
                field="fit.start",
                hint="give [fit.start] values, or add the logs each procedure step needs",
            )
        kw = {n: vals[n] for n in need}
        kw["Ts"] = max(kw["Ts"], kw["Tc"])
        if proc.maps:
            kw.update(neg_start)
        if "k1" in vals:
            kw.update(k1=vals["k1"], k2=vals.get("k2", 0.0), k3=vals.get("k3", 1e-3))
        else:
            kw["sigma0"] = vals["sigma0"]
        return LuGreParams(**kw)
    if record is not None:  # [fit] start / fixed override these in the engine
        names = ("Tc", "Ts", "sigma2", "vs", "sigma0", "sigma1")
        src = dict.fromkeys(names, SOURCE_PROCEDURE)
        for key, tab in ((SOURCE_START, spec.start), (SOURCE_FIXED, spec.fixed)):
            src.update(dict.fromkeys(tab, key))
        record["sources"] = src
    if proc.maps:
        mp = next(iter(proc.maps.values())).pos
        fr = dataclasses.replace(fr, Tc=mp.Tc, Ts=max(mp.Ts, mp.Tc), sigma2=mp.sigma2, vs=mp.vs)
        fr = dataclasses.replace(fr, **_negative_start(proc))
    if not fr.deflection_dependent:
        fr = dataclasses.replace(fr, k1=fr.sigma0, k2=0.0, k3=1e-3)
    return fr


def _negative_start(proc: Any) -> dict[str, float]:
    """Return the v < 0 start values from the procedure's v < 0 map (none without one).

    A map measures the sliding torques T_C+ + offset and T_C- - offset (likewise T_S), and
    the offset starts at 0, so starting each direction at its own map keeps both sums
    right; a per-direction fit started at the v > 0 map for both directions starts with
    the v < 0 presliding of the sines and steps a whole asymmetry off and wanders (a v < 0
    Stribeck peak of 1e4 N m at v_s ~ 1e-6 rad/s on asym20-offset10).
    """
    neg = next(iter(proc.maps.values())).neg
    if neg is None:
        return {}
    return dict(Tc_neg=neg.Tc, Ts_neg=max(neg.Ts, neg.Tc), sigma2_neg=neg.sigma2, vs_neg=neg.vs)


def prepare_logs(logs: list[Log], spec: FitSpec) -> list[LogProblem]:
    """Turn logs into fit problems (position or torque residual, see the module docstring).

    Parameters
    ----------
    logs
        The logs to prepare.
    spec
        The manifest's ``[fit]``.

    Returns
    -------
    list of LogProblem
        One problem per usable log.

    Raises
    ------
    InputError
        A log without the signals its residual needs, or a rig without J_m.
    """
    out: list[LogProblem] = []
    for lg in logs:
        kind, rig = lg.entry.kind, lg.entry.rig
        if kind in SKIPPED_KINDS:
            continue
        require_inertia(lg, spec, "NLS fit")
        t = np.asarray(lg.t, dtype=float)
        tq = np.asarray(lg["torque"], dtype=float)
        dtmax = float(np.max(np.diff(t)))
        m = substeps_for(dtmax, spec.max_substep)
        res_t = lg.resolution.get("torque", 0.0) or 0.0
        res_p = lg.resolution.get("position", 0.0) or 0.0
        output_error = kind in ("sine_torque", "step_torque") or (
            kind in CLOSED_LOOP_KINDS and spec.closed_loop == "position"
        )
        if rig.loop is not None and kind in CLOSED_LOOP_KINDS and "position_ref" in lg.signals:
            # prediction error through the declared loop (manifest [rig.NAME.loop])
            out.append(_loop_problem(lg, rig, t, m, res_p))
            continue
        if rig.cascade is not None and kind in CLOSED_LOOP_KINDS and "position_ref" in lg.signals:
            # prediction error through the declared P/PI cascade, sample by sample
            out.append(_cascade_problem(lg, rig, t, m, res_p))
            continue
        if not rig.free and output_error:
            th = np.asarray(lg["position"], dtype=float)
            anchor = np.zeros((3, len(t) - 1))
            if spec.horizon > 0 and kind in CLOSED_LOOP_KINDS:
                v, _ = central_differences(th, t)
                vfull = np.concatenate([[0.0], v, [v[-1] if len(v) else 0.0]])
                k_reset = np.floor((t[:-1] - t[0]) / spec.horizon + 1e-9).astype(int)
                first = np.concatenate([[True], k_reset[1:] != k_reset[:-1]])
                anchor[0] = first
                anchor[1] = th[:-1]
                anchor[2] = vfull[:-1]
            u, input_rms, input_err = _model_input(lg, t, tq, spec)
            data = {
                "theta0": np.array([th[0] - th[0]]),  # positions relative to the first sample
                "theta_ref": th[0],
                "u": np.vstack([u[:-1], u[1:]]),
                "input_rms": input_rms,
                "dt": np.diff(t)[None, :],
                "anchor": anchor - np.array([[0.0], [th[0]], [0.0]]),
                "y": th[1:] - th[0],
            }
            if input_err is not None:
                # the fitted sine's coefficient errors, propagated into the covariance
                # (:func:`.statistics.input_error_covariance`)
                data["input_basis"], data["input_cov"] = input_err
            hold = "zoh" if kind == "step_torque" else "foh"
            if kind in ("sine_torque", "step_torque") or _rest_samples(th, res_p) >= REST_SAMPLES:
                # started at rest: the bristles carry T_ref(0) - K_C theta(0) - offset
                data["T0"] = _rest_torque(u, th, res_p, hold)
            out.append(
                LogProblem(
                    lg,
                    rig,
                    "position",
                    t[1:],
                    data,
                    m,
                    hold,
                    "rad",
                    res_p / math.sqrt(12),
                    evaluator=_position_residual,
                    input_shift=basis_input_shift if input_err is not None else None,
                )
            )
            continue
        if "position" in lg.signals:
            th = np.asarray(lg["position"], dtype=float)
            v, a = torque_log_motion(kind, th, t, spec)
            th_i = th[1:-1] - (th[0] if rig.free else 0.0)
        else:
            vel = np.asarray(lg["velocity"], dtype=float)
            if not rig.free:
                raise InputError(
                    f"a {kind} log on a rig with a fixed load needs the position",
                    path=lg.path,
                    field="position",
                )
            v = vel[1:-1]
            a = (vel[2:] - vel[:-2]) / (t[2:] - t[:-2])
            th_i = np.zeros_like(v)
        ti = t[1:-1]
        n_rest = _rest_samples(th_i, res_p) if "position" in lg.signals else 0
        T0 = float(np.mean(tq[1 : 1 + n_rest])) if n_rest >= REST_SAMPLES else None
        keep = ti - ti[0] >= spec.burn_in
        if keep.sum() < 5:
            keep[:] = True
        T = tq[1:-1]
        dts = np.diff(ti)
        n_pre = _preroll_samples(ti, spec.preroll)
        if n_pre:
            # pre-roll: the bristle state is integrated along the log's first velocity for
            # spec.preroll seconds before the first sample, so that z starts near its steady
            # state (from z = 0, the transient lasts ~ g(v) / (sigma_0 |v|): 20 ms at 5 rpm
            # on axis B, 10x the torque noise). The pre-roll samples are not residuals.
            v0 = float(np.mean(v[: min(5, v.size)]))
            th_i = np.concatenate([np.full(n_pre, th_i[0]), th_i])
            v = np.concatenate([np.full(n_pre, v0), v])
            a = np.concatenate([np.zeros(n_pre), a])
            T = np.concatenate([np.full(n_pre, T[0]), T])
            dts = np.concatenate([np.full(n_pre, dts[0]), dts])
            keep = np.concatenate([np.zeros(n_pre, dtype=bool), keep])
        data = {
            "theta": th_i,
            "v": v,
            "a": a,
            "T": T,
            "dt": dts[None, :],
            "keep": keep,
        }
        if T0 is not None:
            # started at rest: the bristle state starts at the equilibrium of the mean
            # torque over the rest, not at 0 (the pre-roll along v = 0 leaves it there)
            data["T0"] = T0
        out.append(
            LogProblem(
                lg,
                rig,
                "torque",
                ti[keep[n_pre:]],
                data,
                m,
                "foh",
                "N m",
                res_t / math.sqrt(12),
                evaluator=_torque_residual,
            )
        )
    return out


def _model_input(lg: Log, t: np.ndarray, tq: np.ndarray, spec: FitSpec):
    """Torque input of an output-error log and the RMS of (logged - input) (None: logged).

    A sine_torque log is an open-loop excitation of one known frequency: with ``[fit]
    sine_input = "fitted"`` (default) the model is driven by the least-squares sine (and
    offset) through the logged torque at that frequency, not by the logged samples. The
    logged torque's noise and rounding would otherwise enter the simulation as an input error
    (errors in variables): while the rig slides, the Stribeck dip integrates it into a
    random walk of the simulated position that biases the fit and is ~100 samples
    correlated. The RMS of what the sine leaves of the log is reported per log: it is
    the torque noise when the drive tracks the sine; more says the excitation was not one.

    Known limit: the fitted sine's own amplitude error (the torque noise over N/2 samples,
    ~0.4 % of a 2 %-of-rated sine) is an input error the standard errors do not include. On
    stiff rigs whose sines all stay in presliding it shows: three virtual sets with K_C 3-11x
    axis B's gave k1 -0.04 to -0.09 % at 1.9-6.0 SE; with ``sine_input = "logged"`` every
    parameter was within 2.7 SE. (Fitting each sine's coefficients with the friction would
    carry that error into the covariance.)

    That error is carried into the covariance instead (issue 16 item 2): the third value
    returned is ``(basis, cov)``, the 3 x n basis [sin; cos; 1] of the fitted sine and the
    covariance of its coefficients (a, b, c), sigma^2 tau (X^T X)^-1 from the torque left
    around the sine (sigma^2 its variance, tau its integrated autocorrelation time: torque
    noise that is not white counts by its correlation), which
    :func:`.statistics.input_error_covariance` propagates into the parameters' covariance.
    Fitting the virtual sets with the true sine instead of the fitted one showed the size
    of this error: the DC and phase terms of the fitted sine (~5e-6 N m each on axis B,
    several counts of drift through K_C on a sliding sine) moved the offset and the
    direction asymmetry by 5-22 of the noise-only standard errors and made BIC choose
    per-direction + offset on the symmetric axis-B logs; with the true input the reduced
    axis-B set chose symmetric (dBIC 16.5) with every parameter within 2.6 SE. None for
    a log driven by its logged torque.
    """
    if lg.entry.kind != "sine_torque" or spec.sine_input != "fitted":
        return tq, None, None
    from ..procedure import sine_coefficients, sine_frequency
    from .statistics import iat

    f = sine_frequency(lg)
    tt = t - t[0]
    a, b, c = sine_coefficients(tt, tq, f)
    w = 2 * math.pi * f
    basis = np.vstack([np.sin(w * tt), np.cos(w * tt), np.ones_like(tt)])
    u = np.array([a, b, c]) @ basis
    e = tq - u
    s2 = float(e @ e) / max(e.size - 3, 1) * iat(e)
    cov = s2 * np.linalg.inv(basis @ basis.T)
    return u, float(np.sqrt(np.mean(e**2))), (basis, cov)


#: Leading samples within one encoder quantum that make a log "started at rest".
REST_SAMPLES = 5


def _rest_samples(th: np.ndarray, quantum: float) -> int:
    """Count the leading samples whose position stays within one quantum of the first."""
    moved = np.nonzero(np.abs(th - th[0]) > max(quantum, 1e-12) * (1 + 1e-9))[0]
    return int(moved[0]) if moved.size else int(th.size)


def _rest_torque(u: np.ndarray, th: np.ndarray, quantum: float, hold: str) -> float:
    """Return the torque applied at rest before a position log's first sample.

    A first-order-hold input (the fitted sine, a loop's reference) is its value at t = 0; a
    held (step) input is the mean of its samples before the first change larger than a
    quarter of its range (the logged torque's noise averaged over the rest, not one noisy
    sample), limited to the samples still at rest.
    """
    if hold != "zoh":
        return float(u[0])
    big = np.nonzero(np.abs(u - u[0]) > 0.25 * float(np.ptp(u)))[0]
    n = int(big[0]) if big.size else u.size
    n = max(1, min(n, max(_rest_samples(th, quantum), 1)))
    return float(np.mean(u[:n]))


def _preroll_samples(ti: np.ndarray, preroll: float) -> int:
    """Count the pre-roll samples (at the log's first sample period) covering ``preroll`` s."""
    if preroll <= 0 or ti.size < 2:
        return 0
    return int(math.ceil(preroll / float(ti[1] - ti[0]) - 1e-9))


def _loop_problem(lg: Log, rig: RigConfig, t: np.ndarray, m: int, res_p: float) -> LogProblem:
    """Position residual of a log simulated under its declared PD loop, whole, from rest.

    The loop's input is its reference torque K_P theta_ref + K_D dtheta_ref/dt (central
    differences of the logged reference); the loop keeps the simulated axis on the
    reference, so a whole-log simulation does not drift, and the logged torque is not used:
    the position residual carries only the encoder's rounding, not a differentiated
    position in the regressor (no errors-in-variables bias on J).
    """
    kp, kd = rig.loop
    th = np.asarray(lg["position"], dtype=float)
    ref = np.asarray(lg["position_ref"], dtype=float)
    dref = np.gradient(ref, t)
    u = kp * (ref - th[0]) + kd * dref  # positions relative to the first sample
    data = {"u": np.vstack([u[:-1], u[1:]]), "anchor": np.zeros((3, len(t) - 1))}
    # the loop's torque at rest (theta = theta_ref(0) = 0)
    return _position_log_problem(lg, rig, t, th, m, res_p, data, float(u[0]), "foh", rig.loop)


def _position_log_problem(
    lg: Log,
    rig: RigConfig,
    t: np.ndarray,
    th: np.ndarray,
    m: int,
    res_p: float,
    data: dict,
    rest_torque: float,
    hold: str,
    loop: Any,
    input_shift: InputShift | None = None,
) -> LogProblem:
    """Complete a closed-loop log's position-residual problem (a PD loop or a cascade).

    Adds what both loops share to ``data``: positions relative to the first sample, the
    sample steps, the rest torque ``T0`` where the log starts at rest, and the residual's
    scale (the encoder's rounding, ``res_p / sqrt(12)``).
    """
    data = {"theta0": np.array([0.0]), "theta_ref": th[0], "dt": np.diff(t)[None, :], **data}
    data["y"] = th[1:] - th[0]
    if _rest_samples(th, res_p) >= REST_SAMPLES:
        data["T0"] = rest_torque
    ev = _cascade_residual if isinstance(loop, CascadeSpec) else _position_residual
    floor = res_p / math.sqrt(12)
    return LogProblem(
        lg, rig, "position", t[1:], data, m, hold, "rad", floor, loop, ev, input_shift
    )


#: The drive's held force at rest is the mean logged force over this leading time [s] (the
#: integrator's start, as IDIM-IV's declared law takes it).
CASCADE_HOLD_WINDOW = 0.01


def _cascade_problem(lg: Log, rig: RigConfig, t: np.ndarray, m: int, res_p: float) -> LogProblem:
    """Position residual of a log simulated under its declared P/PI cascade, whole.

    The drive is simulated as it ran (:func:`.steps.cascade_log_function`): each sample its
    force from the *simulated* position and the logged reference (the reference's backward
    difference for ``kff``), held over the sample. The integrator starts at the held force
    (the mean logged force over the first :data:`CASCADE_HOLD_WINDOW`), which is also the
    rest torque of a log that starts at rest. The logged force is not used otherwise: the
    position residual carries the encoder's rounding and the drive's reaction to it, not a
    differentiated position in the regressor (no errors-in-variables bias on J).
    """
    c = rig.cascade
    th = np.asarray(lg["position"], dtype=float)
    ref = np.asarray(lg["position_ref"], dtype=float) - th[0]  # relative to the first sample
    tq = np.asarray(lg["torque"], dtype=float)
    dt = np.diff(t)
    dr = np.concatenate([[0.0], np.diff(ref) / dt])
    # the held force: the mean over the hold window, or over the whole leading rest where
    # that is longer (the position still within one quantum of the first sample)
    k0 = max(2, int(round(CASCADE_HOLD_WINDOW / float(dt[0]))), _rest_samples(th, res_p))
    f0 = float(np.mean(tq[:k0]))
    data = {
        "r": ref[None, :-1],
        "dr": dr[None, :-1],
        "i0": f0 * c.ti / c.kv,
        # with integral action a constant offset is rejected by the integrator: the position
        # residual sees the offset only against the integrator's start, i.e. against f0, so
        # f0's error (the force noise over the window) goes into the covariance
        # (:func:`.statistics.input_jacobian`)
        "input_cov": np.array([[float(np.var(tq[:k0], ddof=1)) / k0]]),
    }
    return _position_log_problem(lg, rig, t, th, m, res_p, data, f0, "zoh", c, _held_force_shift)


def _held_force_shift(pb: LogProblem, k: int, delta: float) -> dict:
    """Return a cascade log's data with its held force f0 moved by ``delta``.

    ``k`` is 0, the only coordinate of its input's error; the integrator's start and the
    rest torque ``T0`` move with f0.
    """
    d = dict(pb.data)
    d["i0"] = float(pb.data["i0"]) + delta * pb.loop.ti / pb.loop.kv
    if "T0" in d:
        d["T0"] = float(pb.data["T0"]) + delta
    return d


# -- residual functions (one CasADi Function per log length, cached) -------------------------
_FUN_CACHE: dict = {}


def _log_function(pb: LogProblem, jac: bool) -> ca.Function:
    if pb.residual == "position" and isinstance(pb.loop, CascadeSpec):
        rest = "T0" in pb.data
        key = ("cascade", pb.data["r"].shape[1], pb.substeps, jac, pb.loop, rest)
        if key not in _FUN_CACHE:
            _FUN_CACHE[key] = cascade_log_function(key[1], key[2], pb.loop, sens=jac, rest=rest)
        return _FUN_CACHE[key]
    if pb.residual == "position":
        rest = "T0" in pb.data
        key = ("pos", pb.data["u"].shape[1], pb.substeps, pb.hold, jac, pb.loop, rest)
        if key not in _FUN_CACHE:
            _FUN_CACHE[key] = position_log_function(
                key[1], key[2], key[3], sens=jac, loop=pb.loop, rest=rest
            )
    else:
        rest = "T0" in pb.data
        key = ("tq", pb.data["v"].size, pb.substeps, jac, rest)
        if key not in _FUN_CACHE:
            _FUN_CACHE[key] = torque_log_function(key[1], key[2], sens=jac, rest=rest)
    return _FUN_CACHE[key]


def _cascade_residual(pb: LogProblem, pv: np.ndarray, *, jac: bool = True):
    """Simulate the position under the declared P/PI cascade: residual, d/d pv."""
    d = pb.data
    f = _log_function(pb, jac)
    rest = [d["T0"]] if "T0" in d else []
    th, dth = f(0.0, d["r"], d["dr"], d["dt"], d["i0"], pv[:2], pv[2:], *rest)
    th = np.array(th).ravel()
    return th, th - d["y"], (np.array(dth) if jac else None)


def _position_residual(pb: LogProblem, pv: np.ndarray, *, jac: bool = True):
    """Simulate the position (from rest, or through the declared loop): residual, d/d pv."""
    d = pb.data
    f = _log_function(pb, jac)
    rest = [d["T0"]] if "T0" in d else []
    th, dth = f([d["theta0"][0], 0, 0], d["u"], d["dt"], d["anchor"], pv[:2], pv[2:], *rest)
    th = np.array(th).ravel()
    return th, th - d["y"], (np.array(dth) if jac else None)


def _torque_residual(pb: LogProblem, pv: np.ndarray, *, jac: bool = True):
    """Model torque J_m a + K_C theta + T_fr(z, v) along the measured motion, residual, d/d pv."""
    d = pb.data
    f = _log_function(pb, jac)
    rest = [d["T0"]] if "T0" in d else []
    r, dr = f(
        d["theta"][None], d["v"][None], d["a"][None], d["T"][None], d["dt"], pv[:2], pv[2:], *rest
    )
    keep = d["keep"]
    r = np.array(r).ravel()[keep]
    return d["T"][keep] + r, r, (np.array(dr)[keep] if jac else None)
