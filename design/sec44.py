"""The verification experiments of thesis Section 4.4, simulated on the rig of Eq. 4.13.

Every experiment drives the fixed-load rig J_m theta'' = T - K_C theta - T_fr
(:mod:`servoforge.models.rig`) with the friction of a parameter set and integrates it with
CVODES (:mod:`servoforge.models.integrate`). What the thesis does not state, and is chosen here:

4.4.1 sine torque (Figs. 4.24-4.26)
    T = T0 sin(2 pi 2 Hz t) at 10, 15 and 32 % of rated torque, from rest with z = 0, three
    periods, sampled at 1 ms (the virtual rig's sine runs). Two readings of the thesis's
    "maximum displacement" are reported: the largest |theta| of the run (from rest, the first
    quarter period rises on the virgin curve and the loop then sits off-centre), and the loop's
    half amplitude (max - min)/2 (what Sec. 4.3.4 (3) records, "the maximum and minimum
    displacement", to compute sigma_0). Rolling: |theta| beyond the largest presliding
    deflection z_s, sigma_0(z_s) z_s = T_S, i.e. the surfaces slid.
4.4.2 square-wave torque (Figs. 4.27-4.30)
    +T0 / -T0, period 0.5 s (2 Hz, the sine's frequency; Fig. 4.27 is not in the text), from
    rest, three periods, sampled at 0.1 ms. The first edge is a step from rest: its response is
    fitted with the second-order step response of Eq. 4.10/4.34 (J_m fixed, stiffness and
    damping free), which gives zeta and omega the way Sec. 4.3.4 (4) does.
4.4.3 PD loop (Eq. 4.37, Table 4.7, Figs. 4.31-4.32)
    T_ref = J_m K_V [K_P (theta_ref - theta_m) - theta_m'] with K_V = 160 1/s, K_P = 40 1/s
    (erratum 9), sampled at the servo period 125 us: the drive reads the encoder (rounded to a
    count), takes the velocity as the backward difference of two readings, and holds the torque
    over the period (zero-order hold). Command: a step of ``command`` rad (motor side) at t = 0
    from rest; its initial loop torque J_m K_V K_P theta_ref must exceed T_S, so the command
    must exceed T_S / (J_m K_V K_P) (about 2 rad for axis B). Plant models:

    - ``lugre``: Eqs. 4.4-4.6, CVODES (BDF) over each servo period (the bristle state is
      stiff);
    - ``karnopp``: the classical Stribeck model (Eq. 4.3) with Karnopp's stick band
      |v| < dv (:func:`servoforge.models.rig.rig_karnopp_function`, residual-velocity time
      constant 1 ms), integrated by explicit Euler with ``substeps`` = 16 steps per servo period
      (h = 7.8 us), dv = 0.1 v_s = 0.37 rad/s. Karnopp's method is a fixed-step method: the band
      must be wider than the velocity change of one step under the largest torque unbalance,
      2 T_S h / J_m = 0.2 rad/s for axis B, or a step jumps across it. (A variable-step
      integrator stalls on the band edge, where the slip law's S(dv) + sigma_2 dv exceeds the
      stick clamp T_S by a hair and the two laws push the velocity against each other.)
    - ``sgn-euler``: the same classical model with the plain sgn(v) of Eq. 4.3 (no stick
      logic), the same Euler steps: the textbook way to simulate it, kept to show where
      "continuous vibration" comes from.

    Limit cycle (this project's definition): over the last ``window`` seconds of the run, the
    encoder reading, after removing its least-squares line (creep), spans more than one count.
    A reading that toggles between two adjacent counts spans one count: quantization, not a
    cycle. "At rest": it spans zero counts and its line moves less than one count over the
    window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.optimize import brentq, least_squares

from ..models.friction import friction_vector, stiction_step_response, stribeck_expr
from ..models.integrate import integrate_ode
from ..models.params import LuGreParams, RigParams
from ..models.rig import rig_karnopp_function, rig_lugre_function, rig_vector

__all__ = [
    "THESIS_SINE_PEAKS",
    "THESIS_SINE_MEASURED",
    "PDSettings",
    "SineRun",
    "SineFit",
    "SquareRun",
    "PDRun",
    "presliding_limit",
    "sine_torque",
    "fit_sine_peaks",
    "square_torque",
    "pd_law_function",
    "pd_simulate",
    "chatter_velocity",
    "pd_breakaway_command",
    "summary",
]

#: Sec. 4.4.1: simulated peak displacement [rad] at 10, 15, 32 % of rated torque.
THESIS_SINE_PEAKS = {10: 1.7e-3, 15: 3.9e-3, 32: 0.610}
#: Sec. 4.4.1: measured peak displacement [rad].
THESIS_SINE_MEASURED = {10: 1.8e-3, 15: 4.4e-3, 32: 0.618}

_RTOL, _ATOL = 1e-9, 1e-13


def presliding_limit(fric: LuGreParams) -> float:
    """Largest bristle deflection z_s [rad] of the steady state: sigma_0(z_s) z_s = T_S.

    Beyond it the surfaces must have slid (|z| never exceeds S(v)/sigma_0 <= T_S/sigma_0).
    """
    ts = max(fric.Ts, fric.negative("Ts"))
    return float(brentq(lambda z: fric.sigma0_at(z) * z - ts, 0.0, 10.0 * ts / fric.sigma0_at(1e9)))


# -- 4.4.1 sine torque ------------------------------------------------------------------------
@dataclass
class SineRun:
    """One sine-torque run from rest (Sec. 4.4.1)."""

    pct: float
    T0: float  # [N m]
    hz: float
    t: np.ndarray
    theta: np.ndarray
    z: np.ndarray
    torque: np.ndarray
    friction: np.ndarray
    z_s: float  # presliding limit [rad]

    @property
    def peak(self) -> float:
        """Largest |theta| of the run [rad] (the first reading of 'maximum displacement')."""
        return float(np.max(np.abs(self.theta)))

    @property
    def half_amplitude(self) -> float:
        """(max theta - min theta)/2 [rad]: the hysteresis loop's half width."""
        return float(0.5 * (np.max(self.theta) - np.min(self.theta)))

    @property
    def rolling(self) -> bool:
        """True if |theta| exceeded the presliding limit z_s: the surfaces slid."""
        return self.peak > self.z_s

    @property
    def loop_area(self) -> float:
        """Energy dissipated per period [J] over the last full period: the loop's area."""
        n = int(round(1.0 / (self.hz * (self.t[1] - self.t[0]))))
        th, tq = self.theta[-n - 1 :], self.torque[-n - 1 :]
        return float(np.sum(0.5 * (tq[1:] + tq[:-1]) * np.diff(th)))


def sine_torque(
    fric: LuGreParams,
    rig: RigParams,
    pct: float,
    *,
    hz: float = 2.0,
    periods: float = 3.0,
    dt: float = 1e-3,
    rtol: float = _RTOL,
) -> SineRun:
    """T = T0 sin(2 pi hz t), T0 = pct % of rated torque, from rest (z = 0)."""
    t0 = pct / 100.0 * _rated(rig)
    w = 2.0 * math.pi * hz
    f = rig_lugre_function()
    p, pr = friction_vector(fric), rig_vector(rig)
    t = dt * np.arange(int(round(periods / hz / dt)) + 1)
    x = integrate_ode(
        f, [0.0, 0.0, 0.0], t, u=lambda s: t0 * ca.sin(w * s), params=[pr, p], rtol=rtol, atol=_ATOL
    )
    torque = t0 * np.sin(w * t)
    tf = np.array(f.map(t.size)(x.T, torque, pr, p)[1]).ravel()
    return SineRun(pct, t0, hz, t, x[:, 0], x[:, 2], torque, tf, presliding_limit(fric))


@dataclass
class SineFit:
    """The sigma_0(z) coefficients and K_C that reproduce the thesis's three sine peaks."""

    reading: str  # "peak" or "half_amplitude"
    k1: float
    k2: float
    k3: float  # held at the parameter set's value
    K_C: float
    values: dict  # pct -> fitted reading [rad]
    converged: bool


def fit_sine_peaks(
    fric: LuGreParams,
    rig: RigParams,
    reading: str,
    targets: dict[int, float] = THESIS_SINE_PEAKS,
) -> SineFit:
    """Solve for (k1, k2, K_C) with k3 held so that the runs give ``targets`` (3 equations).

    Three unknowns for three numbers: a solution says which set the printed peaks imply;
    it is exact (not a compromise) when it converges. Log-parametrized (all positive).
    """
    if not fric.deflection_dependent:
        raise ValueError("fit_sine_peaks needs sigma_0(z) of Eq. 4.33 (k1, k2, k3)")
    pcts = sorted(targets)
    goal = np.array([targets[p] for p in pcts])

    def run(q):
        k1, k2, kc = np.exp(q)
        fr = _replace_lugre(fric, k1=k1, k2=k2)
        r = RigParams(
            J_m=rig.J_m, K_C=kc, rated_torque=rig.rated_torque, counts_per_rev=rig.counts_per_rev
        )
        runs = [sine_torque(fr, r, p, rtol=1e-8) for p in pcts]
        return np.array([getattr(s, reading) for s in runs])

    sol = least_squares(
        lambda q: np.log(run(q) / goal),
        np.log([fric.k1, fric.k2, max(rig.K_C, 1e-6)]),
        diff_step=1e-3,
        xtol=1e-10,
        ftol=1e-12,
    )
    k1, k2, kc = np.exp(sol.x)
    got = run(sol.x)
    ok = bool(np.max(np.abs(got / goal - 1)) < 1e-3)
    return SineFit(reading, k1, k2, fric.k3, kc, dict(zip(pcts, got.tolist(), strict=True)), ok)


# -- 4.4.2 square-wave torque -----------------------------------------------------------------
@dataclass
class SquareRun:
    """One square-wave torque run from rest (Sec. 4.4.2)."""

    pct: float
    T0: float
    period: float
    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    torque: np.ndarray
    z_s: float
    fit_k: float  # first-edge second-order fit: stiffness [N m/rad]
    fit_c: float  # damping [N m s/rad]
    fit_rms: float  # relative to the final displacement of the edge
    J_m: float
    extra: dict = field(default_factory=dict)

    @property
    def peak(self) -> float:
        """Largest |theta| [rad]."""
        return float(np.max(np.abs(self.theta)))

    @property
    def slides(self) -> bool:
        """|theta| beyond the presliding limit z_s."""
        return self.peak > self.z_s

    @property
    def zeta(self) -> float:
        """Damping ratio of the fitted second-order response of the first edge."""
        return self.fit_c / (2.0 * math.sqrt(self.fit_k * self.J_m))

    @property
    def omega_n(self) -> float:
        """Natural frequency of the fitted response [rad/s]."""
        return math.sqrt(self.fit_k / self.J_m)

    @property
    def omega_d(self) -> float:
        """Damped oscillation frequency [rad/s]; 0 when over-damped (no vibration)."""
        return self.omega_n * math.sqrt(max(0.0, 1.0 - self.zeta**2))

    def edge(self) -> tuple[np.ndarray, np.ndarray]:
        """Time and displacement of the first half period (the step from rest)."""
        sel = self.t < self.period / 2
        return self.t[sel], self.theta[sel]

    @property
    def overshoot(self) -> float:
        """Overshoot of the first edge over its end value (0: none)."""
        _, y = self.edge()
        return float(max(0.0, np.max(y) / y[-1] - 1.0))

    @property
    def reversals(self) -> int:
        """Sign changes of the velocity during the first edge (0 for a monotonic response)."""
        sel = self.t < self.period / 2
        w = self.omega[sel]
        w = w[np.abs(w) > 1e-9 * max(np.max(np.abs(w)), 1e-300)]
        return int(np.sum(np.diff(np.sign(w)) != 0))


def square_torque(
    fric: LuGreParams,
    rig: RigParams,
    pct: float,
    *,
    period: float = 0.5,
    periods: int = 3,
    dt: float = 1e-4,
) -> SquareRun:
    """+T0 for half a period, -T0 for the other half, from rest; fit the first edge."""
    t0 = pct / 100.0 * _rated(rig)
    f = rig_lugre_function()
    p, pr = friction_vector(fric), rig_vector(rig)
    t = dt * np.arange(int(round(periods * period / dt)) + 1)
    breaks = [k * period / 2 for k in range(1, 2 * periods)]

    def u(s):
        return t0 * (2 * (ca.fmod(s, period) < period / 2) - 1)

    x = integrate_ode(
        f, [0.0, 0.0, 0.0], t, u=u, params=[pr, p], breaks=breaks, rtol=_RTOL, atol=_ATOL
    )
    torque = t0 * np.where(np.mod(t, period) < period / 2, 1.0, -1.0)
    # first edge: a step from rest, fitted like Sec. 4.3.4 (4) (J_m known, k and c free)
    sel = t < period / 2
    te, y = t[sel], x[sel, 0]
    fin = float(y[-1])

    def resid(q):
        return (stiction_step_response(te, t0, rig.J_m, math.exp(q[1]), math.exp(q[0])) - y) / fin

    k0 = t0 / fin
    c0 = max(fric.sigma1 + fric.sigma2, 1e-9) if isinstance(fric, LuGreParams) else 1e-3
    sol = least_squares(resid, [math.log(k0), math.log(c0)], xtol=1e-12, ftol=1e-12)
    k, c = math.exp(sol.x[0]), math.exp(sol.x[1])
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    return SquareRun(
        pct, t0, period, t, x[:, 0], x[:, 1], torque, presliding_limit(fric), k, c, rms, rig.J_m
    )


# -- 4.4.3 PD loop ----------------------------------------------------------------------------
@dataclass(frozen=True)
class PDSettings:
    """The sampled PD loop of Eq. 4.37 and its experiment (see the module docstring).

    Attributes
    ----------
    K_V, K_P
        Table 4.7 gains [1/s] (K_V printed in [s]: erratum 9).
    servo_period
        Controller sampling period [s] (Table 2.1: 125 us).
    command
        Position step [rad, motor side] from rest at t = 0.
    t_end, window
        Run length and the final window the limit-cycle test looks at [s].
    karnopp_dv_over_vs, karnopp_tau
        Karnopp stick band dv = ``karnopp_dv_over_vs`` v_s [rad/s] and the time constant of
        the residual velocity in the band [s].
    substeps
        Explicit-Euler steps per servo period for the ``karnopp`` and ``sgn-euler`` models.
    """

    K_V: float = 160.0
    K_P: float = 40.0
    servo_period: float = 125e-6
    command: float = 5.0
    t_end: float = 2.0
    window: float = 0.5
    karnopp_dv_over_vs: float = 0.1
    karnopp_tau: float = 1e-3
    substeps: int = 16

    def __post_init__(self) -> None:
        for name in (
            "K_V",
            "K_P",
            "servo_period",
            "t_end",
            "window",
            "karnopp_dv_over_vs",
            "karnopp_tau",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"PDSettings.{name} must be finite and > 0, got {v!r}")
        if self.window >= self.t_end:
            raise ValueError("PDSettings.window must be shorter than t_end")
        if self.substeps < 1:
            raise ValueError("PDSettings.substeps must be >= 1")


def pd_law_function() -> ca.Function:
    """``pd_eq437: (theta_ref, theta_m, omega_m, J_m, K_V, K_P) -> (T_ref)``, Eq. 4.37.

    T_ref = J_m K_V [K_P (theta_ref - theta_m) - omega_m] (the dot OCR dropped, erratum 7).
    """
    names = ["theta_ref", "theta_m", "omega_m", "J_m", "K_V", "K_P"]
    s = {n: ca.SX.sym(n) for n in names}
    t_ref = s["J_m"] * s["K_V"] * (s["K_P"] * (s["theta_ref"] - s["theta_m"]) - s["omega_m"])
    return ca.Function("pd_eq437", [s[n] for n in names], [t_ref], names, ["T_ref"])


@dataclass
class PDRun:
    """One sampled PD-loop run (samples at the servo instants)."""

    model: str
    settings: PDSettings
    t: np.ndarray
    theta: np.ndarray  # true motor angle [rad]
    omega: np.ndarray  # true velocity [rad/s]
    reading: np.ndarray  # encoder reading [rad]
    torque: np.ndarray  # torque held over the following period [N m]
    q: float  # encoder quantum [rad]
    K_C: float

    def _window(self) -> np.ndarray:
        return self.t >= self.t[-1] - self.settings.window

    @property
    def final(self) -> float:
        """Motor angle at the end of the run [rad]."""
        return float(self.theta[-1])

    def _detrended(self) -> tuple[np.ndarray, float]:
        sel = self._window()
        tt, y = self.t[sel], self.reading[sel] / self.q
        slope, icpt = np.polyfit(tt - tt[0], y, 1)
        return y - (icpt + slope * (tt - tt[0])), float(slope)

    @property
    def oscillation_counts(self) -> float:
        """Peak-to-peak of the detrended encoder reading over the window [counts]."""
        r, _ = self._detrended()
        return float(np.max(r) - np.min(r))

    @property
    def creep_counts(self) -> float:
        """Motion of the reading's least-squares line over the window [counts]."""
        _, slope = self._detrended()
        return float(slope * self.settings.window)

    @property
    def velocity_p2p(self) -> float:
        """Peak-to-peak of the true velocity over the window [rad/s]."""
        w = self.omega[self._window()]
        return float(np.max(w) - np.min(w))

    @property
    def limit_cycle(self) -> bool:
        """Oscillation above one count in the final window (see the module docstring)."""
        return self.oscillation_counts > 1.0 + 1e-9

    @property
    def at_rest(self) -> bool:
        """Zero counts of oscillation and less than one count of creep in the window."""
        return self.oscillation_counts < 1e-9 and abs(self.creep_counts) < 1.0

    @property
    def rest_torque(self) -> float:
        """|T_ref - K_C theta| at the end [N m]: what friction must hold at rest."""
        return float(abs(self.torque[-1] - self.K_C * self.theta[-1]))


def _plant_step(model: str, fric: LuGreParams, rig: RigParams, st: PDSettings):
    """(x, T) -> x after one servo period, and the plant state size."""
    pr, p = rig_vector(rig), friction_vector(fric)
    h = st.servo_period
    if model == "lugre":
        f = rig_lugre_function()
        x, u = ca.SX.sym("x", 3), ca.SX.sym("u")
        ode = f(x, u, ca.DM(pr), ca.DM(p))[0]
        integ = ca.integrator(
            "servo_period",
            "cvodes",
            {"x": x, "p": u, "ode": ode},
            0.0,
            h,
            {"abstol": 1e-12, "reltol": 1e-9, "max_num_steps": 100000},
        )
        return (lambda xk, tk: integ(x0=xk, p=tk)["xf"]), 3
    if model in ("karnopp", "sgn-euler"):
        hh = h / st.substeps
        f = rig_karnopp_function()
        band = ca.DM([st.karnopp_dv_over_vs * fric.vs, st.karnopp_tau])

        def euler(xk, tk):
            th, w = xk[0], xk[1]
            for _ in range(st.substeps):
                if model == "karnopp":
                    acc = f(ca.vertcat(th, w), tk, ca.DM(pr), ca.DM(p), band)[0][1]
                else:  # plain sgn(v) of Eq. 4.3, no stick logic
                    acc = (tk - rig.K_C * th - stribeck_expr(w, ca.DM(p))) / rig.J_m
                th, w = th + hh * w, w + hh * acc
            return ca.vertcat(th, w)

        return euler, 2
    raise ValueError(f"unknown plant model {model!r} (lugre, karnopp, sgn-euler)")


def pd_simulate(
    fric: LuGreParams,
    rig: RigParams,
    model: str = "lugre",
    settings: PDSettings = PDSettings(),
    *,
    t_end: float | None = None,
) -> PDRun:
    """Run the sampled PD loop of Eq. 4.37 on the rig with the plant model ``model``.

    One CasADi step Function (encoder reading, backward-difference velocity, Eq. 4.37, plant
    over one period) is rolled out with ``mapaccum`` over the run.
    """
    st = settings
    t_end = st.t_end if t_end is None else t_end
    q = rig.resolution
    law = pd_law_function()
    plant, nx = _plant_step(model, fric, rig, st)
    xa = ca.SX.sym("xa", nx + 1)  # plant state, previous encoder reading
    reading = q * ca.floor(xa[0] / q + 0.5) if q > 0 else xa[0]
    vel = (reading - xa[nx]) / st.servo_period
    t_ref = law(st.command, reading, vel, rig.J_m, st.K_V, st.K_P)
    xn = plant(xa[:nx], t_ref)
    step = ca.Function("pd_step", [xa], [ca.vertcat(xn, reading), t_ref, reading])
    n = int(round(t_end / st.servo_period))
    xs, tq, rd = step.mapaccum(n)(np.zeros(nx + 1))
    xs = np.hstack([np.zeros((nx + 1, 1)), np.array(xs)])
    t = st.servo_period * np.arange(n + 1)
    # the reading and torque at t_k; the last instant's come from the final state
    rd = np.append(np.array(rd).ravel(), float(step(xs[:, -1])[2]))
    tq = np.append(np.array(tq).ravel(), float(step(xs[:, -1])[1]))
    return PDRun(model, st, t, xs[0], xs[1], rd, tq, q, rig.K_C)


def chatter_velocity(
    fric: LuGreParams, rig: RigParams, settings: PDSettings = PDSettings()
) -> float:
    """Velocity chatter [rad/s, peak to peak] of a plain-sgn model integrated at step h.

    Near v = 0 each explicit step flips sgn(v), so the friction jumps between +T_S and -T_S:
    the velocity changes by 2 T_S h / J_m per step (T_S = S(0), the other torques nearly
    constant over one step). The closed form the ``sgn-euler`` run is checked against.
    """
    return 2.0 * fric.Ts * settings.servo_period / settings.substeps / rig.J_m


def pd_breakaway_command(
    fric: LuGreParams,
    rig: RigParams,
    settings: PDSettings = PDSettings(),
    *,
    horizon: float = 0.02,
    rtol: float = 1e-4,
) -> float:
    """Smallest position step [rad] that sets the Karnopp-plant loop sliding (bisection).

    Karnopp's stick band holds the motor while |T_ref - K_C theta| <= T_S, so the loop
    starts to move exactly when its first torque J_m K_V K_P theta_ref exceeds T_S: the
    bisection measures the loop's position stiffness through the sampled simulation.
    """

    def moves(cmd: float) -> bool:
        st = PDSettings(**{**settings.__dict__, "command": cmd})
        r = pd_simulate(fric, rig, "karnopp", st, t_end=horizon)
        return bool(np.max(np.abs(r.theta)) > 0.0)

    lo, hi = 1e-3, 1.0
    while moves(lo):
        lo /= 10.0
    while not moves(hi):
        hi *= 2.0
        if hi > 1e6:
            raise RuntimeError("the loop does not break away for any command up to 1e6 rad")
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if moves(mid) else (mid, hi)
    return 0.5 * (lo + hi)


# -- everything, for the CLI --------------------------------------------------------------------
def summary(
    fric: LuGreParams, rig: RigParams, settings: PDSettings = PDSettings(), *, search: bool = False
) -> dict:
    """Run all three experiments; return the numbers (JSON-safe) and the runs."""
    sines = {p: sine_torque(fric, rig, p) for p in (10, 15, 32)}
    squares = {p: square_torque(fric, rig, p) for p in (10, 15, 30)}
    pd = {m: pd_simulate(fric, rig, m, settings) for m in ("lugre", "karnopp", "sgn-euler")}
    num: dict = {
        "sine": {
            str(p): {
                "T0_Nm": s.T0,
                "peak_rad": s.peak,
                "half_amplitude_rad": s.half_amplitude,
                "thesis_simulated_rad": THESIS_SINE_PEAKS[p],
                "thesis_measured_rad": THESIS_SINE_MEASURED[p],
                "peak_vs_thesis": s.peak / THESIS_SINE_PEAKS[p] - 1,
                "half_amplitude_vs_thesis": s.half_amplitude / THESIS_SINE_PEAKS[p] - 1,
                "rolling": s.rolling,
                "loop_area_J": s.loop_area,
            }
            for p, s in sines.items()
        },
        "presliding_limit_rad": presliding_limit(fric),
        "square": {
            str(p): {
                "period_s": s.period,
                "peak_rad": s.peak,
                "slides": s.slides,
                "fit_zeta": s.zeta,
                "fit_omega_n_rad_s": s.omega_n,
                "damped_frequency_Hz": s.omega_d / (2 * math.pi),
                "overshoot": s.overshoot,
                "velocity_reversals_first_edge": s.reversals,
                "fit_rms_rel": s.fit_rms,
            }
            for p, s in squares.items()
        },
        "pd": {
            "settings": dict(settings.__dict__),
            "stiffness_Nm_per_rad": rig.J_m * settings.K_V * settings.K_P,
            **{
                m: {
                    "final_rad": r.final,
                    "oscillation_counts": r.oscillation_counts,
                    "creep_counts": r.creep_counts,
                    "velocity_p2p_rad_s": r.velocity_p2p,
                    "limit_cycle": r.limit_cycle,
                    "at_rest": r.at_rest,
                    "rest_torque_over_Ts": r.rest_torque / fric.Ts,
                }
                for m, r in pd.items()
            },
        },
    }
    if search and fric.deflection_dependent:
        num["sine_fit"] = {}
        for reading in ("peak", "half_amplitude"):
            ft = fit_sine_peaks(fric, rig, reading)
            num["sine_fit"][reading] = {
                "k1": ft.k1,
                "k2": ft.k2,
                "k3": ft.k3,
                "K_C": ft.K_C,
                "sigma0_at_0": ft.k1 + ft.k2,
                "converged": ft.converged,
            }
    return {"numbers": num, "sines": sines, "squares": squares, "pd": pd}


def _rated(rig: RigParams) -> float:
    if rig.rated_torque is None:
        raise ValueError("the Sec. 4.4 experiments are in % of rig.rated_torque; the set has none")
    return rig.rated_torque


def _replace_lugre(fric: LuGreParams, **kw) -> LuGreParams:
    from dataclasses import replace

    return replace(fric, **kw)
