"""MFC design frequencies by optimization (``servoforge tune``): the sampled loop as CasADi SX.

The sampled closed loop of :func:`servoforge.design.mfc.analysis.closed_loop_matrix` (plant
linearized at the pose, ZOH-exact; the discrete controller; one-tick delay) is block
triangular: the FF model, its observer copies and the delayed FF torque are driven by the
reference only, never by the measurement. The **feedback block** (plant 8, observers 2 x 5,
coupling-correction filters 2 x 5, the delayed torque 2: 30 states) carries every eigenvalue
that a plant error can move and every path from the encoders to the torque. It depends on
``f_gFB`` and ``f_gOB`` only; the FF block's eigenvalues are the FF design's own
(``exp(-2 pi f_gFF Ts)``-like, stable for every ``f_gFF > 0``) and ``f_gFF`` acts on
tracking alone.

:func:`feedback_loop` builds that block symbolically in ``(f_gLFB, f_gUFB, f_gLOB, f_gUOB)``
the way :func:`~servoforge.design.mfc.discrete_controller` builds the controller:

- observers ``x+ = Phi x + Gamma T_on / J_m + L_d (theta_m - x_0)`` with ``Phi``, ``Gamma``
  the ZOH-exact matrices (independent of the frequencies) and ``L_d`` by Ackermann's formula
  in delta form, a polynomial in ``p = (exp(-2 pi f_gOB Ts) - 1)/Ts``;
- coupling-correction filters ``z+ = (Phi - L_d C) z + e5 u_c``, ``y = -e5' (Phi - L_d C - I)
  z``, ``u_c`` the other link's estimated spring-twist deviation times ``r_ij K_cj``;
- ``T_ad-hat = (I - R)^-1 (J_a u_d-hat + y)`` (coupling-aware), the PD ``J_T K_VFB (K_PFB
  (-theta_m) - theta_m'-hat)`` with ``K_VFB = 2 pi f_gFB``, ``K_PFB = K_VFB / 4`` and the
  disturbance compensation ``-(1/N + J_T N K_VFB K_PFB / K_c) T_ad-hat``;
- the torque computed at tick k is applied during tick k+1 (state ``T_on``).

It is checked entry by entry against the numeric linearization of the real controller
(``tests/test_tune.py``).

Tracking: the FF block drives the feedback block through eight FF-model signals (motor
angles, rates, FF torques). :func:`tracking_loop` adds the FF-copy observers to the
feedback block (40 states, still SX in the FB/OB frequencies); driven by those signals
(:func:`move_inputs`, from the real controller's FF block, with their derivatives in
``f_gFF``) it reproduces the full loop on the codegen SIL's 0.6 s move
(:class:`TrackingResponse`), which gives the NLP's final-error, tip and coupling
constraints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...models.arm import arm_functions, arm_vector
from ...models.paramset import ParameterSet
from ...models.plant import linearize
from .analysis import scaled_plant, zoh
from .design import MFCDesign
from .observers import discrete_observer

__all__ = [
    "N_FB",
    "FB_SLICES",
    "FREQ_NAMES",
    "PlantVertex",
    "plant_vertex",
    "feedback_loop",
    "FeedbackLoop",
    "TrackingLoop",
    "tracking_loop",
    "controller_tracking_loop",
    "MoveInputs",
    "move_inputs",
    "TrackingResponse",
    "tracking_metrics",
    "inertia_metrics",
    "coupling_front",
    "pareto_front",
]

#: Design frequencies in the order of the decision vector [Hz].
FREQ_NAMES: tuple[str, ...] = ("f_gLFF", "f_gUFF", "f_gLFB", "f_gUFB", "f_gLOB", "f_gUOB")

#: Feedback-block state layout: plant 8, observer L, U (5 each), coupling-correction filters
#: L, U (5 each), torque on the motors during this tick (2).
N_FB = 30
FB_SLICES: dict[str, slice] = {
    "plant": slice(0, 8),
    "obs_L": slice(8, 13),
    "obs_U": slice(13, 18),
    "corr_L": slice(18, 23),
    "corr_U": slice(23, 28),
    "T_on": slice(28, 30),
}


@dataclass(frozen=True)
class PlantVertex:
    """The plant linearized at the pose and sampled (ZOH) for one parameter error.

    Attributes
    ----------
    e_KL, e_KU, e_JL, e_JU
        Spring and load-inertia error fractions of links L and U.
    Ad, Bd, Ed
        8x8 transition, 8x2 torque input, 8x2 external load-torque input (ZOH over ``Ts``).
    """

    e_KL: float
    e_KU: float
    e_JL: float
    e_JU: float
    Ad: np.ndarray
    Bd: np.ndarray
    Ed: np.ndarray

    @property
    def label(self) -> str:
        """``K_c +a/+b %, J_a +c/+d %`` (L/U)."""
        return (
            f"K_c {self.e_KL * 100:+.0f}/{self.e_KU * 100:+.0f} %, "
            f"J_a {self.e_JL * 100:+.0f}/{self.e_JU * 100:+.0f} %"
        )


def _per_link_plant(ps: ParameterSet, e_KL, e_KU, e_JL, e_JU) -> ParameterSet:
    """Plant with per-link errors.

    ``K_c`` of each link scaled by its own factor; the load inertias: link U's mass and
    inertia scaled by ``1 + e_JU``, link L's by ``1 + e_JL`` (with ``e_JL = e_JU`` this is
    :func:`~servoforge.design.mfc.analysis.scaled_plant`; per link it scales the mass-matrix
    terms each link contributes, the way a payload or a link-model error would).
    """
    from dataclasses import replace

    a = ps.arm
    arm = replace(
        a,
        m_L=(1 + e_JL) * a.m_L,
        I_L=(1 + e_JL) * a.I_L,
        m_U=(1 + e_JU) * a.m_U,
        I_U=(1 + e_JU) * a.I_U,
    )
    jL, jU = ps.joint("L"), ps.joint("U")
    return ps.replace(
        arm=arm,
        joint_L=replace(jL, K_c=(1 + e_KL) * jL.K_c),
        joint_U=replace(jU, K_c=(1 + e_KU) * jU.K_c),
    )


def plant_vertex(
    ps: ParameterSet,
    pose: tuple[float, float],
    Ts: float,
    e_KL: float = 0.0,
    e_KU: float | None = None,
    e_JL: float = 0.0,
    e_JU: float | None = None,
) -> PlantVertex:
    """Sample the plant with errors (``e_KU``/``e_JU`` default to link L's: both scaled).

    Cached by value (``[arm]``, ``[joint_*]``, pose, ``Ts``, errors): the gains do not enter,
    and the confirmation grid's 641 points (one ``expm`` each) recur for every frequency
    set the tuner, its comparison and its fronts look at.
    """
    e_KU = e_KL if e_KU is None else e_KU
    e_JU = e_JL if e_JU is None else e_JU
    key = (
        repr(ps.arm),
        repr(ps.joint("L")),
        repr(ps.joint("U")),
        tuple(float(q) for q in pose),
        float(Ts),
        tuple(round(float(x), 12) for x in (e_KL, e_KU, e_JL, e_JU)),
    )
    hit = _PV_CACHE.get(key)
    if hit is None:
        hit = _plant_vertex(ps, pose, Ts, e_KL, e_KU, e_JL, e_JU)
        if len(_PV_CACHE) >= 4096:
            _PV_CACHE.clear()
        _PV_CACHE[key] = hit
    return hit


#: :func:`plant_vertex` results by value (PlantVertex is frozen; its arrays are not written).
_PV_CACHE: dict[tuple, PlantVertex] = {}


def _plant_vertex(ps, pose, Ts, e_KL, e_KU, e_JL, e_JU) -> PlantVertex:
    if e_KL == e_KU and e_JL == e_JU:
        pps = scaled_plant(ps, e_KL, e_JL)
    else:
        pps = _per_link_plant(ps, e_KL, e_KU, e_JL, e_JU)
    A, B, _, _ = linearize(pps, pose)
    Minv = np.linalg.inv(np.array(arm_functions()["M"](list(pose), arm_vector(pps.arm))))
    E = np.zeros((8, 2))
    E[3], E[7] = Minv[0], Minv[1]
    Ad, BE = zoh(A, np.hstack([B, E]), Ts)
    Bd, Ed = BE[:, :2].copy(), BE[:, 2:].copy()
    for M in (Ad, Bd, Ed):
        M.flags.writeable = False  # shared through the cache
    return PlantVertex(e_KL, e_KU, e_JL, e_JU, Ad, Bd, Ed)


def _ackermann_delta(Phi: np.ndarray, Ts: float, f_ob) -> ca.SX:
    """``L_d`` of :func:`~servoforge.design.mfc.discrete_observer`, symbolic in ``f_gOB``."""
    D = (Phi - np.eye(5)) / Ts
    C = np.eye(5)[0]
    O = np.vstack([C @ np.linalg.matrix_power(D, k) for k in range(5)])
    v = np.linalg.solve(O, np.eye(5)[:, 4])
    p = (ca.exp(-2 * math.pi * f_ob * Ts) - 1) / Ts
    # (D - p I)^5 v by Horner-free repeated products (v numeric, p symbolic)
    w = ca.DM(v)
    Dm = ca.DM(D)
    for _ in range(5):
        w = ca.mtimes(Dm, w) - p * w
    return Ts * w


@dataclass(frozen=True)
class FeedbackLoop:
    """The feedback block of the sampled loop for one plant vertex, symbolic in frequencies.

    Attributes
    ----------
    f
        The symbols ``(f_gLFB, f_gUFB, f_gLOB, f_gUOB)`` [Hz].
    A
        30x30 transition matrix (SX in ``f``).
    Bq
        30x2 input matrix of the encoder quantization error (added to the measured motor
        angles) [per rad].
    Bd
        30x2 input of an external load torque on the links [per N m].
    C_T
        2x30 selecting the torque applied to the motors [N m].
    C_a
        2x30 selecting the load angles [rad].
    """

    f: ca.SX
    A: ca.SX
    Bq: ca.SX
    Bd: ca.SX
    C_T: np.ndarray
    C_a: np.ndarray


def feedback_loop(
    d: MFCDesign, vertex: PlantVertex, Ts: float, f: ca.SX | None = None
) -> FeedbackLoop:
    """Build the feedback block (module doc) of design ``d`` against plant ``vertex``.

    ``d`` supplies the nominal link data (J_m, K_c, N, J_a, J_T, r_LU, r_UL) and the
    switches (``disturbance_comp``, ``dc_coupling_aware``); its own FB/OB frequencies are
    replaced by the symbols ``f`` (new ones if None).
    """
    f = ca.SX.sym("f", 4) if f is None else f
    n = N_FB
    A = ca.SX.zeros(n, n)
    Bq = ca.SX.zeros(n, 2)
    Bd = ca.SX.zeros(n, 2)
    sl = FB_SLICES
    ip, it = sl["plant"], sl["T_on"]
    A[ip, ip] = ca.DM(vertex.Ad)
    A[ip, it] = ca.DM(vertex.Bd)
    Bd[ip, :] = ca.DM(vertex.Ed)
    obs = (sl["obs_L"], sl["obs_U"])
    corr = (sl["corr_L"], sl["corr_U"])
    meas = (0, 4)  # motor angles in the plant state
    Ld, Aed = [], []
    for i, ld in enumerate(d.links):
        Phi, Gam, _ = discrete_observer(ld, Ts)
        L_i = _ackermann_delta(Phi, Ts, f[2 + i])
        Ld.append(L_i)
        C5 = ca.DM(np.eye(5)[0:1, :])
        Aed.append(ca.DM(Phi) - ca.mtimes(L_i, C5))
        io = obs[i]
        # observer: Phi x + Gam T_on / J_m + L_d (theta_m - x_0)
        A[io, io] = Aed[i]
        A[io, it.start + i] = ca.DM(Gam) / ld.J_m
        A[io, meas[i]] = L_i
        Bq[io, i] = L_i
    # coupling-correction filters: z+ = A_ed z + e5 u_c
    for i in (0, 1):
        j = 1 - i
        oj = d.links[j]
        r_ij = d.r_LU if i == 0 else d.r_UL
        ic = corr[i]
        A[ic, ic] = Aed[i]
        # u_c = r_ij K_cj (x_j0 / N_j - x_j2) (the FF copy's part is a constant at rest)
        A[ic.start + 4, obs[j].start + 0] = r_ij * oj.K_c / oj.N
        A[ic.start + 4, obs[j].start + 2] = -r_ij * oj.K_c
    # torque computed this tick (row vectors over the state)
    t_ad = []
    for i, ld in enumerate(d.links):
        row = ca.SX.zeros(1, n)
        row[0, obs[i].start + 4] = ld.J_a
        t_ad.append(row)
    if d.dc_coupling_aware:
        for i in (0, 1):
            E5 = ca.DM(np.eye(5)[4:5, :])
            y = -ca.mtimes(E5, Aed[i] - ca.DM.eye(5))
            t_ad[i][0, corr[i]] = t_ad[i][0, corr[i]] + y
        Rinv = np.linalg.inv([[1.0, -d.r_LU], [-d.r_UL, 1.0]])
        t_ad = [Rinv[i, 0] * t_ad[0] + Rinv[i, 1] * t_ad[1] for i in (0, 1)]
    for i, ld in enumerate(d.links):
        K_V = 2 * math.pi * f[i]
        K_P = K_V / 4  # fb_gain_function: double pole of the rigid J_T loop
        row = ca.SX.zeros(1, n)
        row[0, obs[i].start + 1] = -ld.J_T * K_V
        row[0, meas[i]] = -ld.J_T * K_V * K_P
        if d.disturbance_comp:
            row = row - (1 / ld.N + ld.J_T * ld.N / ld.K_c * K_V * K_P) * t_ad[i]
        A[it.start + i, :] = row
        Bq[it.start + i, i] = -ld.J_T * K_V * K_P
    C_T = np.zeros((2, n))
    C_T[0, it.start], C_T[1, it.start + 1] = 1.0, 1.0
    C_a = np.zeros((2, n))
    C_a[0, 2], C_a[1, 6] = 1.0, 1.0
    return FeedbackLoop(f, A, Bq, Bd, C_T, C_a)


#: Tracking block: the feedback block followed by the FF-copy observers of links L and U.
N_TR = N_FB + 10
#: Exogenous inputs of the tracking block, all FF-block signals (independent of f_gFB, f_gOB):
#: FF model motor angles, their rates, the FF torque on the motors this tick, the FF torque
#: computed this tick (applied next tick).
TR_INPUTS: tuple[str, ...] = (
    "th_mffL",
    "th_mffU",
    "dth_mffL",
    "dth_mffU",
    "T_ff_onL",
    "T_ff_onU",
    "T_ff_newL",
    "T_ff_newU",
)


@dataclass(frozen=True)
class TrackingLoop:
    """The feedback block extended by the FF-copy observers, driven by the FF model.

    The sampled loop is block triangular (module doc): the FF model (with its delayed torque
    and the integrator's remainder) runs on the reference alone. Everything a reference
    does to the plant, the observers, the coupling filters and the torque goes through the
    eight FF-model signals :data:`TR_INPUTS`; with them as inputs the remaining 40 states
    (:data:`N_TR`) are symbolic in ``(f_gLFB, f_gUFB, f_gLOB, f_gUOB)``.
    ``x+ = A x + B w``; load angles ``C_a x``.
    """

    f: ca.SX
    A: ca.SX
    B: ca.SX
    C_a: np.ndarray
    rate_from_copy: bool = False


def tracking_loop(
    d: MFCDesign,
    vertex: PlantVertex,
    Ts: float,
    f: ca.SX | None = None,
    rate_from_copy: bool = False,
) -> TrackingLoop:
    """Build :class:`TrackingLoop` (the rows the FF-copy observers add to the feedback block).

    - FF copies ``xs+ = Phi xs + Gam T_ff,on / J_m + L_d (theta_mFF - xs_0)``;
    - the coupling filters' input ``u_c`` gets ``-r_ij K_cj (xs_j0 / N_j - xs_j2)``;
    - ``T_ad-hat`` gets ``-J_a xs_4`` (before the ``(I - R)^-1`` mixing), and the torque
      row the PD's ``J_T K_VFB (K_PFB theta_mFF + theta_mFF')`` and ``T_FF`` itself.

    ``rate_from_copy``: the PD's rate error taken as ``xs_1 - theta_m'-hat`` (the FF copy's
    rate estimate, which lags like the observer's) instead of ``theta_mFF' - theta_m'-hat``
    (the controller as built in issue 18). With the latter, a plant that follows the FF
    model exactly still gets ``J_T K_VFB (theta_mFF' - xs_1)`` of feedback torque: the
    observer's lag behind the coupling torque, large at a low ``f_gOB``. The feedback block
    (stability, noise) is the same either way; only this forcing differs.
    :func:`controller_tracking_loop` picks the form the real controller has.
    """
    fl = feedback_loop(d, vertex, Ts, f)
    f = fl.f
    n = N_TR
    A = ca.SX.zeros(n, n)
    B = ca.SX.zeros(n, len(TR_INPUTS))
    A[:N_FB, :N_FB] = fl.A
    sl = FB_SLICES
    it = sl["T_on"]
    corr = (sl["corr_L"], sl["corr_U"])
    xs = (slice(N_FB, N_FB + 5), slice(N_FB + 5, N_FB + 10))
    C5 = ca.DM(np.eye(5)[0:1, :])
    for i, ld in enumerate(d.links):
        Phi, Gam, _ = discrete_observer(ld, Ts)
        L_i = _ackermann_delta(Phi, Ts, f[2 + i])
        A[xs[i], xs[i]] = ca.DM(Phi) - ca.mtimes(L_i, C5)
        B[xs[i], 4 + i] = ca.DM(Gam) / ld.J_m
        B[xs[i], i] = L_i
    for i in (0, 1):
        j = 1 - i
        oj = d.links[j]
        r_ij = d.r_LU if i == 0 else d.r_UL
        A[corr[i].start + 4, xs[j].start + 0] = -r_ij * oj.K_c / oj.N
        A[corr[i].start + 4, xs[j].start + 2] = r_ij * oj.K_c
    t_ad = []
    for i, ld in enumerate(d.links):
        row = np.zeros(n)
        row[xs[i].start + 4] = -ld.J_a
        t_ad.append(row)
    if d.dc_coupling_aware:
        Rinv = np.linalg.inv([[1.0, -d.r_LU], [-d.r_UL, 1.0]])
        t_ad = [Rinv[i, 0] * t_ad[0] + Rinv[i, 1] * t_ad[1] for i in (0, 1)]
    for i, ld in enumerate(d.links):
        K_V = 2 * math.pi * f[i]
        K_P = K_V / 4
        if d.disturbance_comp:
            g = -(1 / ld.N + ld.J_T * ld.N / ld.K_c * K_V * K_P)
            A[it.start + i, N_FB:] = A[it.start + i, N_FB:] + g * ca.DM(t_ad[i][N_FB:]).T
        B[it.start + i, i] = ld.J_T * K_V * K_P
        if rate_from_copy:
            A[it.start + i, xs[i].start + 1] = A[it.start + i, xs[i].start + 1] + ld.J_T * K_V
        else:
            B[it.start + i, 2 + i] = ld.J_T * K_V
        B[it.start + i, 6 + i] = 1.0
    C_a = np.zeros((2, n))
    C_a[0, 2], C_a[1, 6] = 1.0, 1.0
    return TrackingLoop(f, A, B, C_a, rate_from_copy)


def tr_indices() -> list[int]:
    """Positions of the tracking block's states in the full sampled loop's state."""
    from .controllers import STATE_SLICES

    idx = fb_indices()
    for k in ("ffobs_L", "ffobs_U"):
        s = STATE_SLICES[k]
        idx += [8 + i for i in range(s.start, s.stop)]
    return idx


def controller_tracking_loop(ps: ParameterSet, d: MFCDesign, Ts: float = 125e-6) -> TrackingLoop:
    """Return the :func:`tracking_loop` variant that is the real controller's.

    Checked entry by entry: both variants (``rate_from_copy`` False / True) are evaluated at
    ``d``'s frequencies and compared with the real controller's full linearized loop on the
    tracking block's rows and columns; the one that matches (to 1e-12 of the largest entry:
    round-off) is returned.

    Raises
    ------
    RuntimeError
        If neither matches (the controller changed in a way this model does not mirror).
    """
    A, _, _ = full_loop(ps, d, Ts)
    idx = tr_indices()
    Ar = A[np.ix_(idx, idx)]
    f4 = default_frequencies(d)[2:]
    v = plant_vertex(ps, d.pose, Ts)
    errs = []
    for copy in (False, True):
        tl = tracking_loop(d, v, Ts, rate_from_copy=copy)
        At = np.array(ca.Function("tr_A", [tl.f], [tl.A])(f4))
        err = float(np.abs(At - Ar).max())
        if err <= 1e-12 * np.abs(Ar).max():
            return tl
        errs.append(err)
    raise RuntimeError(
        "the tuner's tracking block matches neither form of the controller's rate error "
        f"(max entry errors {errs[0]:.3g}, {errs[1]:.3g}): update tuning.tracking_loop"
    )


@dataclass(frozen=True)
class MoveInputs:
    """The FF-model signals :data:`TR_INPUTS` over the SIL's move, from the real controller.

    Attributes
    ----------
    f_ff
        The FF frequencies ``(f_gLFF, f_gUFF)`` they were computed with [Hz].
    w
        ``(n, 8, 3)``: per tick, the inputs of the runs with both references, link L's
        only and link U's only (deviations from rest at the pose).
    ref
        ``(n, 2, 3)``: the load-angle references of the three runs (deviations).
    dw
        ``(n, 8, 3, 2)``: ``dw / d f_ff`` (forward differences, step 1e-5 relative).
    """

    f_ff: tuple[float, float]
    w: np.ndarray
    ref: np.ndarray
    dw: np.ndarray


def full_loop(ps: ParameterSet, d: MFCDesign, Ts: float = 125e-6):
    """Return the real controller's full linearized sampled loop: ``(A, B_r, controller)``."""
    from .analysis import closed_loop_matrix, controller_rest_angles
    from .controllers import discrete_controller

    ctrl = discrete_controller(d, Ts, delay=1)
    A = closed_loop_matrix(ps, ctrl)
    th0 = controller_rest_angles(ctrl)
    s0 = np.array(ctrl.init(th0)).ravel()
    s = ca.SX.sym("s", ctrl.n_state)
    r = ca.SX.sym("r", 2)
    s1 = ctrl.step(s, r, ca.DM(th0))[0]
    Jr = np.array(ca.Function("jr", [s, r], [ca.jacobian(s1, r)])(s0, list(d.pose)))
    return A, np.vstack([np.zeros((8, 2)), Jr]), ctrl


def _ff_signals(ps, d, f_ff, duration, Ts):
    from .controllers import N_CONT
    from .simulation import spot_weld_command

    dd = design_with(d, f_ff=tuple(float(v) for v in f_ff))
    A, Br, _ = full_loop(ps, dd, Ts)
    cols = [8 + 0, 8 + 4, 8 + 1, 8 + 5, 8 + N_CONT + 2, 8 + N_CONT + 3]
    tr = set(tr_indices())
    idx = [k for k in range(A.shape[0]) if k not in tr]
    Aff, Bff = A[np.ix_(idx, idx)], Br[idx]
    pos = [idx.index(c) for c in cols]
    n = int(round(duration / Ts))
    runs, refs = [], []
    for links in ("both", "L", "U"):
        cmd = spot_weld_command(ps, duration=duration + 2 * Ts, links=links)
        rr = cmd.theta[: n + 1] - np.array(d.pose)
        x = np.zeros(len(idx))
        X = np.empty((n + 1, len(idx)))
        for k in range(n + 1):
            X[k] = x
            x = Aff @ x + Bff @ rr[k]
        w = np.empty((n, 8))
        w[:, :6] = X[:n][:, pos]
        w[:, 6:] = X[1 : n + 1][:, pos[4:6]]
        runs.append(w)
        refs.append(rr[:n])
    return np.stack(runs, axis=2), np.stack(refs, axis=2)


def move_inputs(
    ps: ParameterSet, d: MFCDesign, f_ff, duration: float = 0.6, Ts: float = 125e-6
) -> MoveInputs:
    """:class:`MoveInputs` of the Sec. 3.5 move (``duration``: the SIL's run, 0.6 s).

    The FF block of the real controller's full linear loop at ``f_ff`` (the inputs do not
    depend on the FB and OB frequencies, the loop being block triangular), and its
    derivatives in ``f_ff`` by forward differences.
    """
    f_ff = np.asarray(f_ff, float)
    w, ref = _ff_signals(ps, d, f_ff, duration, Ts)
    dw = np.empty(w.shape + (2,))
    for q in (0, 1):
        h = 1e-5 * f_ff[q]
        fp = f_ff.copy()
        fp[q] += h
        dw[..., q] = (_ff_signals(ps, d, fp, duration, Ts)[0] - w) / h
    return MoveInputs((float(f_ff[0]), float(f_ff[1])), w, ref, dw)


#: Ticks between the samples of the tracking responses the NLP constrains (2 ms).
TRK_DECIM = 16


class _ExactCallback(ca.Callback):
    """A one-input, one-output numeric callback with its exact Jacobian, memoized.

    Subclasses set ``m`` (output rows), ``nin`` (input rows, default 4) and
    ``_evaluate(x, jac) -> (values, Jacobian or None)``; :meth:`evaluate` keeps the last
    point's results (IPOPT asks for the values and the Jacobian at the same point, the
    objective gradient too). Shared by :class:`TrackingResponse`,
    :class:`DisturbanceResponse` and :class:`_LyapTerms`.
    """

    nin = 4
    m: int

    def get_n_in(self):
        """Return the number of inputs: one."""
        return 1

    def get_n_out(self):
        """Return the number of outputs: one."""
        return 1

    def get_sparsity_in(self, i):
        """Return the input's sparsity: dense ``(nin, 1)``."""
        return ca.Sparsity.dense(self.nin, 1)

    def get_sparsity_out(self, i):
        """Return the output's sparsity: dense ``(m, 1)``."""
        return ca.Sparsity.dense(self.m, 1)

    def evaluate(self, f: np.ndarray, jac: bool = False):
        """Return ``(values, Jacobian)`` at ``f`` (the Jacobian None unless ``jac``)."""
        key = np.asarray(f, float).tobytes()
        hit = getattr(self, "_memo", None)
        if hit is not None and hit[0] == key and (hit[3] or not jac):
            return hit[1], hit[2]
        out, J = self._evaluate(np.asarray(f, float), jac)
        self._memo = (key, out, J, jac)
        return out, J

    def eval(self, arg):
        """Return ``[values]`` at ``arg[0]`` (CasADi's numeric evaluation)."""
        return [self.evaluate(np.array(arg[0]).ravel())[0]]

    def has_jacobian(self):
        """Return True: the exact Jacobian is provided (:meth:`get_jacobian`)."""
        return True

    def get_jacobian(self, name, inames, onames, opts):
        """Return the Jacobian callback (kept alive on ``self``)."""
        self._jac = _LyapJac(self, name, opts)
        return self._jac


class TrackingResponse(_ExactCallback):
    """``(f4, f_ff) -> vec(Y)``, ``Y (m, 6)``: load-angle deviations [rad] of the runs of ``mi``.

    Columns: both references (L, U), link L's only (L, U), link U's only (L, U); row ``j``
    is the state after tick ``(j + 1) TRK_DECIM``. Simulated in numpy, lifted exactly over
    ``TRK_DECIM`` ticks per sample (``x+ = A^m x + [A^(m-1) B ... B] [w_0 ... w_m-1]``; the
    runs as the columns of one state matrix), with the exact Jacobian in ``f4`` by forward
    sensitivities of the lifted system (:func:`tracking_loop` is SX in ``f4``; a CasADi
    ``mapaccum`` over the 4800 ticks took 50x longer to differentiate).
    The FF frequencies enter through the inputs, to first order about ``mi.f_ff``:
    ``w + sum_q (f_ff,q - mi.f_ff,q) dw/df_ff,q`` (the response is linear in ``w``).
    """

    nin = 6

    def __init__(self, tl: TrackingLoop, mi: MoveInputs, opts: dict | None = None):
        ca.Callback.__init__(self)
        self.mi = mi
        self.n = mi.w.shape[0]
        self.m_rows = self.n // TRK_DECIM
        self.m = 6 * self.m_rows
        self._AB = ca.Function("tr_AB", [tl.f], [tl.A, tl.B])
        self._dAB = ca.Function(
            "tr_dAB", [tl.f], [ca.jacobian(ca.vec(tl.A), tl.f), ca.jacobian(ca.vec(tl.B), tl.f)]
        )
        # inputs of the 9 columns: the 3 runs, then their derivatives in f_gLFF, f_gUFF
        self._W = np.concatenate([mi.w, mi.dw[..., 0], mi.dw[..., 1]], axis=2)
        self.C_a = tl.C_a
        self.construct("tracking_response", opts or {})

    def _evaluate(self, f6: np.ndarray, jac: bool = False):
        f4, dff = f6[:4], f6[4:] - np.asarray(self.mi.f_ff)
        A, B = (np.array(v) for v in self._AB(f4))
        m, nx, nw, nc = TRK_DECIM, N_TR, len(TR_INPUTS), 9
        ia = [2, 6]
        # lifted over one sample (m ticks, exact): x+ = A^m x + G [w_0; ...; w_m-1],
        # G = [A^(m-1) B, ..., A B, B]
        P = [np.eye(nx)]
        for _ in range(m):
            P.append(A @ P[-1])
        G = np.hstack([P[m - 1 - j] @ B for j in range(m)])
        Wb = self._W[: self.m_rows * m].reshape(self.m_rows, m * nw, nc)
        # the inputs' share of every sample at once (one BLAS call): U_j = G w_j
        U = G @ Wb
        Am = P[m]
        Y = np.empty((self.m_rows, 2, nc))
        x = np.zeros((nx, nc))
        if not jac:
            for j in range(self.m_rows):
                x = Am @ x + U[j]
                Y[j] = x[ia]
        else:
            dA, dB = (np.array(v) for v in self._dAB(f4))
            dA = [dA[:, q].reshape(nx, nx, order="F") for q in range(4)]
            dB = [dB[:, q].reshape(nx, nw, order="F") for q in range(4)]
            dP = [[np.zeros((nx, nx))] for _ in range(4)]
            for q in range(4):
                for i in range(m):
                    dP[q].append(dA[q] @ P[i] + A @ dP[q][i])
            dAm = np.vstack([dP[q][m] for q in range(4)])
            dG = np.vstack(
                [
                    np.hstack([dP[q][m - 1 - j] @ B + P[m - 1 - j] @ dB[q] for j in range(m)])
                    for q in range(4)
                ]
            )
            dU = dG @ Wb
            # S_q+ = A^m S_q + d(A^m)/df_q x + dG/df_q w, the four S_q side by side in S
            S = np.zeros((nx, 4 * nc))
            dY = np.empty((self.m_rows, 2, nc, 4))
            for j in range(self.m_rows):
                Sn = (Am @ S).reshape(nx, 4, nc) + (
                    (dAm @ x + dU[j]).reshape(4, nx, nc).transpose(1, 0, 2)
                )
                S = Sn.reshape(nx, 4 * nc)
                dY[j] = Sn[ia].transpose(0, 2, 1)
                x = Am @ x + U[j]
                Y[j] = x[ia]
        # columns: run r, its derivatives in f_ff at r + 3, r + 6; output (run, link)
        Y0 = Y[:, :, :3] + dff[0] * Y[:, :, 3:6] + dff[1] * Y[:, :, 6:9]
        vec = Y0.transpose(0, 2, 1).reshape(self.m_rows, 6).ravel(order="F")
        if not jac:
            return vec, None
        d4 = dY[:, :, :3] + dff[0] * dY[:, :, 3:6] + dff[1] * dY[:, :, 6:9]
        J = np.empty((self.m_rows, 6, 6))
        J[:, :, :4] = d4.transpose(0, 2, 1, 3).reshape(self.m_rows, 6, 4)
        J[:, :, 4] = Y[:, :, 3:6].transpose(0, 2, 1).reshape(self.m_rows, 6)
        J[:, :, 5] = Y[:, :, 6:9].transpose(0, 2, 1).reshape(self.m_rows, 6)
        return vec, np.concatenate([J[:, c, :] for c in range(6)], axis=0)


# --- evaluations of a frequency set (numeric) -----------------------------------------------
def _tril_vec(M: ca.SX) -> ca.SX:
    n = M.shape[0]
    return ca.vertcat(*[M[i, j] for j in range(n) for i in range(j, n)])


def _tril_mat(v: ca.SX, n: int) -> ca.SX:
    L = ca.SX.zeros(n, n)
    k = 0
    for j in range(n):
        for i in range(j, n):
            L[i, j] = v[k]
            k += 1
    return L


def _tril_numeric(M: np.ndarray) -> np.ndarray:
    n = M.shape[0]
    return np.array([M[i, j] for j in range(n) for i in range(j, n)])


def quantization_cov(d_ps: ParameterSet) -> np.ndarray:
    """``diag(q_i^2 / 12)`` [rad^2]: white uniform rounding error of each encoder.

    ``q = 2 pi / counts_per_rev`` of ``[drive_L]``/``[drive_U]`` (rounding to the nearest
    count, as the simulation does).
    """
    q = [d_ps.get(f"drive_{k}").resolution if d_ps.get(f"drive_{k}") else 0.0 for k in "LU"]
    return np.diag([v * v / 12.0 for v in q])


def decay_rate(A: np.ndarray, Ts: float) -> float:
    """``-ln(rho(A)) / Ts`` [1/s]: the slowest mode's decay rate (negative: unstable)."""
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    return -math.log(rho) / Ts


@dataclass
class LoopModels:
    """Numeric/symbolic feedback blocks of one design at many plant vertices (cached).

    ``A(v, f4)`` evaluates the 30x30 matrix of vertex ``v`` at ``f4 = (f_gLFB, f_gUFB,
    f_gLOB, f_gUOB)``; ``loop(v)`` is the :class:`FeedbackLoop` itself.
    """

    d: MFCDesign
    ps: ParameterSet
    Ts: float

    def __post_init__(self):
        self._f = ca.SX.sym("f", 4)
        self._cache: dict[tuple, tuple[FeedbackLoop, ca.Function]] = {}
        self._base: dict[tuple, np.ndarray] = {}
        self._pv: dict[tuple, PlantVertex] = {}

    def key(self, e: tuple[float, float, float, float]) -> tuple:
        return tuple(round(float(x), 12) for x in e)

    def loop(self, e) -> FeedbackLoop:
        return self._get(e)[0]

    def A(self, e, f4) -> np.ndarray:
        """Return the 30x30 matrix at vertex ``e``: the nominal controller rows with the plant's."""
        k = self.key(e)
        fk = tuple(float(x) for x in f4)
        base = self._base.get(fk)
        if base is None:
            base = np.array(self._get((0.0, 0.0, 0.0, 0.0))[1](f4)[0])
            self._base = {fk: base}
        pv = self._pv.get(k)
        if pv is None:
            pv = plant_vertex(self.ps, self.d.pose, self.Ts, *k)
            self._pv[k] = pv
        A = base.copy()
        A[FB_SLICES["plant"], FB_SLICES["plant"]] = pv.Ad
        A[FB_SLICES["plant"], FB_SLICES["T_on"]] = pv.Bd
        return A

    def AB(self, e, f4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        A, Bq, Bd = self._get(e)[1](f4)
        return np.array(A), np.array(Bq), np.array(Bd)

    def _get(self, e):
        k = self.key(e)
        hit = self._cache.get(k)
        if hit is None:
            v = plant_vertex(self.ps, self.d.pose, self.Ts, *k)
            fl = feedback_loop(self.d, v, self.Ts, self._f)
            fn = ca.Function("fb", [self._f], [fl.A, fl.Bq, fl.Bd])
            hit = (fl, fn)
            self._cache[k] = hit
        return hit


def noise_std(models: LoopModels, f4, Q: np.ndarray, e=(0.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """Std [N m] of the torque on each motor from encoder quantization (Lyapunov)."""
    from scipy.linalg import solve_discrete_lyapunov

    A, Bq, _ = models.AB(e, f4)
    if decay_rate(A, models.Ts) <= 0:
        return np.full(2, math.inf)
    P = solve_discrete_lyapunov(A, Bq @ Q @ Bq.T)
    fl = models.loop(e)
    return np.sqrt(np.diag(fl.C_T @ P @ fl.C_T.T))


def grid_points(lim: float = 0.3, n: int = 13) -> list[tuple[float, float, float, float]]:
    """Return the ``design --robustness`` grid (both links scaled together).

    ``n x n`` points over ``+-lim``.
    """
    ax = np.linspace(-lim, lim, n)
    return [(float(k), float(k), float(j), float(j)) for j in ax for k in ax]


def link_vertices(lim: float = 0.3) -> list[tuple[float, float, float, float]]:
    """Return the 16 per-link vertices ``K_cL, K_cU, J_aL, J_aU`` each ``+-lim``."""
    import itertools

    return [tuple(float(s * lim) for s in v) for v in itertools.product((-1, 1), repeat=4)]


def scan_decay(models: LoopModels, f4, points) -> np.ndarray:
    """Decay rate [1/s] at each point (eigenvalues)."""
    return np.array([decay_rate(models.A(p, f4), models.Ts) for p in points])


# --- the disturbance case and the move, as linear simulations (SX) ---------------------------
#: Decimation of the disturbance simulation: steps of ``DIST_DECIM`` ticks (4 ms at 125 us).
DIST_DECIM = 32
#: Step of the FF-loop simulation of the move [s].
MOVE_STEP = 2e-3


@dataclass(frozen=True)
class DisturbanceCase:
    """The Sec. 3.5 disturbance step, linearized: load torques, 1 % bands, time axis.

    Attributes
    ----------
    u
        Step load torques on the links [N m] (-10 % of each link's gravity torque at the end
        pose, as :func:`~servoforge.design.mfc.simulation.run_case`).
    band
        1 % of each link's move [rad] (the settling band of the metrics).
    n
        Number of decimated steps simulated (horizon ``n * DIST_DECIM * Ts``).
    """

    u: np.ndarray
    band: np.ndarray
    n: int


def disturbance_case(ps: ParameterSet, Ts: float, horizon: float = 1.6) -> DisturbanceCase:
    """Build the disturbance case of ``ps`` (see :class:`DisturbanceCase`)."""
    from .simulation import spot_weld_command

    cmd = spot_weld_command(ps, duration=0.5)
    G = np.array(arm_functions()["G"](list(cmd.theta[-1]), arm_vector(ps.arm))).ravel()
    band = 0.01 * np.abs(cmd.theta[-1] - cmd.theta[0])
    return DisturbanceCase(-0.10 * np.abs(G), band, int(round(horizon / (DIST_DECIM * Ts))))


def disturbance_response(fl: FeedbackLoop, dc: DisturbanceCase) -> ca.Function:
    """Load-angle deviations ``(n, 2)`` [rad] after the step, every ``DIST_DECIM`` ticks.

    ``A^m`` and ``S_m = I + A + ... + A^(m-1)`` by doubling (SX in the frequencies), then the
    ``n`` decimated steps as a CasADi ``mapaccum`` over one step Function (MX: the graph stays
    small and its derivatives cheap): ``dist_y(f) -> (n x 2)``, ``f`` as ``fl.f`` (symbols).
    """
    A, S = fl.A, ca.SX.eye(N_FB)
    m = 1
    while m < DIST_DECIM:
        S = S + ca.mtimes(A, S)
        A = ca.mtimes(A, A)
        m *= 2
    b = ca.mtimes(S, ca.mtimes(fl.Bd, ca.DM(dc.u)))
    fAb = ca.Function("dist_Ab", [fl.f], [A, b])
    x = ca.SX.sym("x", N_FB)
    As = ca.SX.sym("A", N_FB, N_FB)
    bs = ca.SX.sym("b", N_FB)
    xn = ca.mtimes(As, x) + bs
    step = ca.Function("dist_step", [x, As, bs], [xn, ca.mtimes(ca.DM(fl.C_a), xn)])
    run = step.mapaccum("dist_run", dc.n, [0], [0])
    fm = ca.MX.sym("f", fl.f.shape[0])
    Am, bm = fAb(fm)
    _, Y = run(ca.DM.zeros(N_FB), Am, bm)
    return ca.Function("dist_y", [fm], [Y.T])


class DisturbanceResponse(_ExactCallback):
    """``f4 -> vec(Y)``, ``Y (n, 2)``: :func:`disturbance_response` in numpy, exact Jacobian.

    The same decimated recursion (``A^m``, ``S_m`` by doubling, ``m = DIST_DECIM``) with
    forward sensitivities through the doubling and the ``n`` steps; the MX ``mapaccum``'s
    Jacobian cost more than the rest of an IPOPT iteration.
    """

    def __init__(self, fl: FeedbackLoop, dc: DisturbanceCase, opts: dict | None = None):
        ca.Callback.__init__(self)
        self.dc = dc
        self.m = 2 * dc.n
        self._A = ca.Function("d_A", [fl.f], [fl.A])
        self._dA = ca.Function("d_dA", [fl.f], [ca.jacobian(ca.vec(fl.A), fl.f)])
        self.bu = np.array(ca.DM(fl.Bd)) @ dc.u
        self.C_a = fl.C_a
        self.construct("disturbance_response", opts or {})

    def _evaluate(self, f4: np.ndarray, jac: bool = False):
        """``(vec(Y), dvec(Y)/df4)`` (the Jacobian None unless ``jac``)."""
        n, nx = self.dc.n, N_FB
        M = np.array(self._A(f4))
        S = np.eye(nx)
        if jac:
            dA = np.array(self._dA(f4))
            dM = [dA[:, q].reshape(nx, nx, order="F") for q in range(4)]
            dS = [np.zeros((nx, nx)) for _ in range(4)]
        k = 1
        while k < DIST_DECIM:
            if jac:
                dS = [dS[q] + dM[q] @ S + M @ dS[q] for q in range(4)]
                dM = [dM[q] @ M + M @ dM[q] for q in range(4)]
            S = S + M @ S
            M = M @ M
            k *= 2
        b = S @ self.bu
        Y = np.empty((n, 2))
        x = np.zeros(nx)
        if jac:
            db = np.stack([dS[q] @ self.bu for q in range(4)], axis=1)
            Xs = np.zeros((nx, 4))
            dY = np.empty((n, 2, 4))
        for j in range(n):
            if jac:
                Xs = M @ Xs + np.stack([dM[q] @ x for q in range(4)], axis=1) + db
                dY[j] = self.C_a @ Xs
            x = M @ x + b
            Y[j] = self.C_a @ x
        out = Y.ravel(order="F")
        J = np.concatenate([dY[:, 0, :], dY[:, 1, :]], axis=0) if jac else None
        return out, J


def dist_metrics(y: np.ndarray, dc: DisturbanceCase, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Peak |deviation| [rad] and 1 % settling time [s] per link of a response ``(n, 2)``."""
    dt = DIST_DECIM * Ts
    peak = np.max(np.abs(y), axis=0)
    settle = np.zeros(2)
    for i in (0, 1):
        out = np.nonzero(np.abs(y[:, i]) > dc.band[i])[0]
        settle[i] = (
            math.nan
            if out.size and out[-1] == y.shape[0] - 1
            else ((out[-1] + 1) * dt if out.size else 0.0)
        )
    return peak, settle


@dataclass(frozen=True)
class MoveCase:
    """The Sec. 3.5 line at ``MOVE_STEP``: joint references, line, arm data."""

    r: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    p_arm: np.ndarray
    M0: np.ndarray


def move_case(ps: ParameterSet, pose, duration: float = 0.6) -> MoveCase:
    """Build the spot-welding move case of ``ps`` at ``pose``.

    The line of :func:`~servoforge.design.mfc.simulation.spot_weld_command`.
    """
    from .simulation import spot_weld_command

    cmd = spot_weld_command(ps, pose=tuple(pose), duration=duration)
    step = int(round(MOVE_STEP / (cmd.t[1] - cmd.t[0])))
    p_arm = np.array(arm_vector(ps.arm), float)
    M0 = np.array(arm_functions()["M"](list(pose), list(p_arm)))
    return MoveCase(cmd.theta[::step].copy(), cmd.p0, cmd.p1, p_arm, M0)


def move_response(d: MFCDesign, w: ca.SX, mc: MoveCase) -> tuple[ca.SX, ca.SX]:
    """Tip deviation from the line [m] ``(n,)`` and FF motor torques [N m] ``(n, 2)`` (SX).

    Each FF load angle obeys ``(s + w_i)^4 theta_a = w_i^4 theta_aref`` (Eq. 3.49 with the
    decoupling compensation, Eq. 3.48's placement); simulated as a chain of four first-order
    lags by one RK4 step per ``MOVE_STEP`` (``w h <= 0.38`` at 30 Hz: local error < 1e-4
    relative). The torque is the inverse dynamics of the motion with the mass matrix frozen at
    the pose:
    ``T = J_m N (theta_a'' + (M theta_a'''')/K_c) + (M theta_a'')/N + G(theta_a)/N``.
    """
    h = MOVE_STEP
    n = mc.r.shape[0]
    th, acc, d4 = [], [], []
    for i in (0, 1):
        S = np.diag(np.ones(3), -1)
        Ac = w[i] * (ca.DM(S) - ca.DM.eye(4))
        e1 = ca.DM(np.eye(4)[:, 0]) * w[i]

        def f(x, r, Ac=Ac, e1=e1):
            return ca.mtimes(Ac, x) + e1 * r

        x = ca.SX.zeros(4)
        r0 = mc.r[0, i]
        thi, acci, d4i = [], [], []
        for k in range(n):
            r = mc.r[k, i] - r0
            x1, x2, x3, x4 = x[0], x[1], x[2], x[3]
            thi.append(r0 + x4)
            acci.append(w[i] ** 2 * (x2 - 2 * x3 + x4))
            d4i.append(w[i] ** 4 * (r - 4 * x1 + 6 * x2 - 4 * x3 + x4))
            k1 = f(x, r)
            k2 = f(x + h / 2 * k1, r)
            k3 = f(x + h / 2 * k2, r)
            k4 = f(x + h * k3, r)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        th.append(ca.vertcat(*thi))
        acc.append(ca.vertcat(*acci))
        d4.append(ca.vertcat(*d4i))
    l_L, l_U = float(mc.p_arm[2]), float(mc.p_arm[3])
    tx = l_L * ca.cos(th[0]) + l_U * ca.cos(th[0] + th[1])
    ty = l_L * ca.sin(th[0]) + l_U * ca.sin(th[0] + th[1])
    u = (mc.p1 - mc.p0) / np.linalg.norm(mc.p1 - mc.p0)
    dev = (tx - mc.p0[0]) * u[1] - (ty - mc.p0[1]) * u[0]
    Gf = arm_functions()["G"]
    Gk = [Gf(ca.vertcat(th[0][k], th[1][k]), list(mc.p_arm)) for k in range(n)]
    T = []
    for i, ld in enumerate(d.links):
        G_i = ca.vertcat(*[g[i] for g in Gk])
        Macc = mc.M0[i, 0] * acc[0] + mc.M0[i, 1] * acc[1]
        Md4 = mc.M0[i, 0] * d4[0] + mc.M0[i, 1] * d4[1]
        T.append(ld.J_m * ld.N * (acc[i] + Md4 / ld.K_c) + Macc / ld.N + G_i / ld.N)
    return dev, ca.horzcat(*T)


# --- the NLP ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class TuneOptions:
    """Bounds of the tuning problem (all stated defaults, SI).

    Attributes
    ----------
    margin
        Decay-rate margin ``sigma_min`` [1/s]: every certified plant point must have all
        closed-loop eigenvalues inside ``|z| <= exp(-sigma_min Ts)``.
    lim
        Plant-error range certified: ``K_c`` and ``J_a`` errors within ``+-lim`` (both links
        scaled together on a grid, and the 16 per-link vertices).
    grid_n
        Points per axis of the fine confirmation grid (odd; contains the 13 x 13 grid of
        ``design --robustness``).
    dist_factor
        The disturbance case's peak deviation and 1 % settling time (linear) may be at most
        this factor times the default design's (per link).
    max_tip_mm
        Largest tip deviation from the Sec. 3.5 line [mm] (FF loops, linear).
    torque_frac
        FF motor torque peak during the move at most this fraction of ``[drive_*] T_max``.
    weights
        Objective weights of links L and U on the torque-noise std [1/(N m)].
    f_lo, f_hi
        Bounds of ``(f_gLFF, f_gUFF, f_gLFB, f_gUFB, f_gLOB, f_gUOB)`` [Hz].
    starts
        Start points (frequency sets) of the NLP.
    max_rounds
        Solve / confirm / add-violators rounds per start.
    noise_margin
        ``T_noise_max`` written to ``tuned.toml``: (1 + this) times the achieved rest noise.
    cert_cond
        Bound on ``trace(P_v) / n`` of each certificate (balanced coordinates, ``P_v >= I``).
    max_iter
        IPOPT iterations per solve.
    ff_weight
        Weight of ``sum (ln f_gFF - ln f_gFF,default)^2`` in the objective (the noise does
        not depend on ``f_gFF``; this picks the FF frequencies nearest the default's).
    max_final_err
        Largest load-angle tracking error [rad] of the full linear loop (both references)
        over the last ``settle_window`` of the ``track_duration`` run: the codegen gate's
        final tracking error (``[verify] track_err_max``, 1e-4 rad) with room for the
        nonlinear plant and the encoder quantization (default its half, 5e-5 rad).
    track_duration, settle_window
        The SIL's run (0.6 s: the move ends at 0.4 s) and the window at its end [s].
    max_coupling
        Largest coupling deviation [rad] of the full linear loop (one link's reference only:
        the other link's load-angle deviation); None: not constrained.
    max_coupling_inertia
        Largest coupling deviation ``(L, U)`` [rad] of the full linear loop with the plant's
        load inertias (masses) scaled by ``1 + inertia_error`` and the controller designed
        for the nominal plant: the Sec. 3.5 inertia-error case (``simulate mfc``, plant
        masses +5 %) over its ``inertia_duration`` run; None: not constrained.
    inertia_error, inertia_duration
        That case's inertia error (fraction) and run length [s] (the simulation case's
        1.0 s: with a slow feedback the U-coupling peaks after the 0.6 s SIL run).
    """

    margin: float = 1.0
    lim: float = 0.3
    grid_n: int = 25
    dist_factor: float = 3.5
    max_tip_mm: float = 0.1
    torque_frac: float = 0.8
    weights: tuple[float, float] = (1.0, 1.0)
    f_lo: tuple[float, ...] = (1.0, 1.0, 0.3, 0.3, 3.0, 3.0)
    f_hi: tuple[float, ...] = (30.0, 30.0, 30.0, 30.0, 300.0, 300.0)
    starts: tuple[tuple[float, ...], ...] = (
        (12.0, 12.0, 1.5, 2.5, 9.0, 6.0),
        (12.0, 12.0, 1.2, 2.0, 11.0, 7.0),
    )
    max_rounds: int = 4
    noise_margin: float = 0.25
    cert_cond: float = 1e13
    max_iter: int = 80
    ff_weight: float = 1e-3
    max_final_err: float = 5e-5
    track_duration: float = 0.6
    settle_window: float = 0.01
    max_coupling: float | None = None
    max_coupling_inertia: tuple[float, float] | None = None
    inertia_error: float = 0.05
    inertia_duration: float = 1.0


class _Progress(ca.Callback):
    """IPOPT iteration callback: iteration, objective and constraint violation on stderr."""

    def __init__(self, nx: int, ng: int, lbg: np.ndarray, ubg: np.ndarray, log, every: int = 5):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.lbg, self.ubg, self.log, self.every = nx, ng, lbg, ubg, log, every
        self.it = 0
        self.construct("tune_progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.it % self.every == 0 and self.log is not None:
            g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
            viol = float(np.max(np.r_[0.0, self.lbg - g, g - self.ubg]))
            f = float(arg[ca.nlpsol_out().index("f")])
            self.log(f"    iter {self.it:4d}  objective {f:.6g}  constraint violation {viol:.3g}")
        self.it += 1
        return [0]


@dataclass
class TuneProblem:
    """Everything the NLP needs that does not depend on the vertex set."""

    ps: ParameterSet
    d: MFCDesign
    Ts: float
    opts: TuneOptions
    models: LoopModels
    Q: np.ndarray
    dc: DisturbanceCase
    mc: MoveCase
    default_f: np.ndarray
    default_noise: np.ndarray
    default_peak: np.ndarray
    default_settle: np.ndarray
    T_max: np.ndarray
    dist: ca.Function
    tloop: TrackingLoop | None = None
    _inputs: dict | None = None
    _move_fn: tuple | None = None
    _dist_cb: ca.Callback | None = None
    _inertia_loop: tuple | None = None

    def move_inputs(self, f_ff, duration: float | None = None) -> MoveInputs:
        """Return :func:`move_inputs` at ``f_ff`` over ``duration``.

        ``duration`` defaults to the SIL's run; the last one per duration is cached by value.
        """
        dur = self.opts.track_duration if duration is None else float(duration)
        key = tuple(round(float(v), 12) for v in f_ff)
        if self._inputs is None:
            self._inputs = {}
        hit = self._inputs.get(dur)
        if hit is None or hit[0] != key:
            hit = (key, move_inputs(self.ps, self.d, key, dur, self.Ts))
            self._inputs[dur] = hit
        return hit[1]

    def inertia_loop(self) -> TrackingLoop:
        """Return :func:`tracking_loop` of the controller as built, for the inertia-error case.

        The plant has the load inertias scaled by ``1 + opts.inertia_error`` (cached).
        """
        e = float(self.opts.inertia_error)
        if self._inertia_loop is None or self._inertia_loop[0] != e:
            v = plant_vertex(self.ps, self.d.pose, self.Ts, e_JL=e)
            tl = tracking_loop(self.d, v, self.Ts, rate_from_copy=self.tloop.rate_from_copy)
            self._inertia_loop = (e, tl)
        return self._inertia_loop[1]


def default_frequencies(d: MFCDesign) -> np.ndarray:
    """``(f_gLFF, f_gUFF, f_gLFB, f_gUFB, f_gLOB, f_gUOB)`` of a design [Hz]."""
    return np.array([d.L.f_gFF, d.U.f_gFF, d.L.f_gFB, d.U.f_gFB, d.L.f_gOB, d.U.f_gOB])


def dist_function(models: LoopModels, dc: DisturbanceCase) -> ca.Function:
    """``dist(f4) -> y (n x 2)``: the linear disturbance response of the nominal loop."""
    f4 = ca.SX.sym("f4", 4)
    fl = feedback_loop(models.d, plant_vertex(models.ps, models.d.pose, models.Ts), models.Ts, f4)
    return disturbance_response(fl, dc)


def make_problem(ps: ParameterSet, opts: TuneOptions, Ts: float = 125e-6) -> TuneProblem:
    """Set up the problem for parameter set ``ps`` (its ``[gains]`` are the default design)."""
    from .design import design_mfc

    d = design_mfc(ps)
    models = LoopModels(d, ps, Ts)
    Q = quantization_cov(ps)
    dc = disturbance_case(ps, Ts)
    mc = move_case(ps, d.pose)
    f0 = default_frequencies(d)
    dist = dist_function(models, dc)
    y = np.array(dist(f0[2:]))
    peak, settle = dist_metrics(y, dc, Ts)
    T_max = np.array([d.L.T_max, d.U.T_max])
    return TuneProblem(
        ps,
        d,
        Ts,
        opts,
        models,
        Q,
        dc,
        mc,
        f0,
        noise_std(models, f0[2:], Q),
        peak,
        settle,
        T_max,
        dist,
        controller_tracking_loop(ps, d, Ts),
    )


def _move_function(pb: TuneProblem) -> tuple[ca.Function, int]:
    """``log f (6) -> [tip / bound; vec(T / (torque_frac T_max))]`` of the FF loops (cached)."""
    if pb._move_fn is None:
        o = pb.opts
        u = ca.SX.sym("logf", 6)
        dev, T = move_response(pb.d, 2 * math.pi * ca.exp(u[:2]), pb.mc)
        parts = [dev / (o.max_tip_mm * 1e-3)]
        if np.all(np.isfinite(pb.T_max)):
            Tl = ca.DM(np.tile(o.torque_frac * pb.T_max, (T.shape[0], 1)))
            parts.append(ca.vec(T / Tl))
        G = ca.vertcat(*parts)
        pb._move_fn = (ca.Function("move", [u], [G]), int(G.shape[0]))
    return pb._move_fn


def _dist_bounds(pb: TuneProblem) -> np.ndarray:
    """Return the per-sample bound ``(n, 2)`` of the disturbance response.

    The peak bound, and the 1 % band from ``dist_factor`` times the default settling time on.
    """
    k = pb.opts.dist_factor
    t = (np.arange(pb.dc.n) + 1) * DIST_DECIM * pb.Ts
    b = np.tile(k * pb.default_peak, (pb.dc.n, 1))
    for i in (0, 1):
        ts = pb.default_settle[i]
        if math.isfinite(ts):
            b[t >= k * ts, i] = np.minimum(b[t >= k * ts, i], pb.dc.band[i])
    return b


def tracking_outputs(pb: TuneProblem, mi: MoveInputs, Y):
    """Return the tracking constraints' outputs from ``Y`` (:class:`TrackingResponse`).

    ``Y`` numeric or MX: the settling-window errors ``(k, 2)`` [rad], the tip's deviation
    from the line ``(m,)`` [m] and the coupling deviations ``(m, 2)`` [rad] (link L's while
    only U moves, link U's while only L moves).
    """
    o = pb.opts
    m = mi.w.shape[0] // TRK_DECIM
    Y = ca.reshape(Y, m, 6)
    t = (np.arange(m) + 1) * TRK_DECIM * pb.Ts
    rows = np.nonzero(t >= o.track_duration - o.settle_window - 1e-12)[0].tolist()
    goal = mi.ref[-1, :, 0]
    err = ca.horzcat(Y[rows, 0] - goal[0], Y[rows, 1] - goal[1])
    q0, q1 = (float(v) for v in pb.d.pose)
    l_L, l_U = float(pb.mc.p_arm[2]), float(pb.mc.p_arm[3])
    a, b = q0 + Y[:, 0], q0 + q1 + Y[:, 0] + Y[:, 1]
    tx = l_L * ca.cos(a) + l_U * ca.cos(b)
    ty = l_L * ca.sin(a) + l_U * ca.sin(b)
    u = (pb.mc.p1 - pb.mc.p0) / np.linalg.norm(pb.mc.p1 - pb.mc.p0)
    dev = (tx - pb.mc.p0[0]) * u[1] - (ty - pb.mc.p0[1]) * u[0]
    coup = ca.horzcat(Y[:, 4], Y[:, 3])
    return err, dev, coup


def tracking_metrics(pb: TuneProblem, f, mi: MoveInputs | None = None) -> dict:
    """Measure the full linear loop on the SIL's move.

    The settling-window error (max over the window) per link [rad], the tip's deviation
    [mm] and the coupling deviations [rad].
    """
    f = np.asarray(f, float)
    mi = mi or pb.move_inputs(f[:2])
    y, _ = TrackingResponse(pb.tloop, mi).evaluate(np.r_[f[2:], f[:2]])
    err, dev, coup = (np.array(v) for v in tracking_outputs(pb, mi, ca.DM(y)))
    return {
        "final_err_rad": np.max(np.abs(err), axis=0),
        "tip_full_mm": float(np.max(np.abs(dev)) * 1e3),
        "coupling_rad": np.max(np.abs(coup), axis=0),
        "f_ff_inputs": list(mi.f_ff),
    }


def inertia_coupling(Y, n_rows: int):
    """Return the coupling deviations ``(m, 2)`` [rad] from ``Y``.

    L while only U moves, U while only L moves; ``Y`` is the :class:`TrackingResponse` of
    :meth:`TuneProblem.inertia_loop`.
    """
    Y = ca.reshape(Y, n_rows, 6)
    return ca.horzcat(Y[:, 4], Y[:, 3])


def inertia_metrics(pb: TuneProblem, f) -> np.ndarray:
    """Return the inertia-error case's coupling deviation per link [rad].

    Full linear loop, :attr:`TuneOptions.inertia_duration` run: the NLP's
    ``max_coupling_inertia`` figure.
    """
    f = np.asarray(f, float)
    mi = pb.move_inputs(f[:2], pb.opts.inertia_duration)
    y, _ = TrackingResponse(pb.inertia_loop(), mi).evaluate(np.r_[f[2:], f[:2]])
    c = np.array(inertia_coupling(ca.DM(y), mi.w.shape[0] // TRK_DECIM))
    return np.max(np.abs(c), axis=0)


#: Names of the NLP's constraint groups (:attr:`NLPResult.groups`).
GROUP_DOC = {
    "decay": "decay-rate margin (vertex certificates)",
    "move_ff": "tip / FF torque of the FF loops",
    "disturbance": "disturbance peak / settling",
    "final_err": "final tracking error (SIL run)",
    "tip_full": "tip deviation of the full loop",
    "coupling": "nominal coupling",
    "coupling_inertia": "inertia-error coupling",
}


@dataclass
class NLPResult:
    """One solve: frequencies, status, objective, iterations, the vertex set, time.

    ``groups``: per constraint group (:data:`GROUP_DOC`) at the final iterate, ``use``
    (largest ``g / bound``: 1 at the bound; the certificates' ``log(tr P / n) /
    log(cert_cond)``) and ``lam`` (sum of the multipliers' magnitudes: the relative
    objective's sensitivity to relaxing the group's bounds by a relative unit).
    """

    f: np.ndarray
    success: bool
    status: str
    objective: float
    iterations: int
    vertices: list
    seconds: float
    x: np.ndarray
    groups: dict | None = None

    def binding(self, tol: float = 0.98) -> list[str]:
        """Return the groups at their bound (``use >= tol``), the largest multiplier first."""
        g = self.groups or {}
        on = [k for k, v in g.items() if v["use"] >= tol]
        return sorted(on, key=lambda k: -g[k]["lam"])


class _LyapJac(ca.Callback):
    """Jacobian of an :class:`_ExactCallback` (inputs: its input and the nominal output)."""

    def __init__(self, outer: _ExactCallback, name: str, opts: dict):
        ca.Callback.__init__(self)
        self.outer = outer
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        nin = self.outer.nin
        return ca.Sparsity.dense(nin, 1) if i == 0 else ca.Sparsity.dense(self.outer.m, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.outer.m, self.outer.nin)

    def eval(self, arg):
        return [self.outer.evaluate(np.array(arg[0]).ravel(), jac=True)[1]]


class _LyapTerms(_ExactCallback):
    """``f4 -> [var_T,L; var_T,U; log(trace(P_v)/n) per vertex]``, exact derivatives.

    The discrete Lyapunov equations are solved numerically (Bartels-Stewart, scipy) and
    differentiated by their adjoints: for ``h = tr(C P C')`` with ``A P A' - P + W = 0``,
    ``dh = tr(Lam (dA P A' + A P dA' + dW))`` with ``A' Lam A - Lam + C'C = 0``; ``dA/df``
    and ``dBq/df`` from CasADi (:func:`feedback_loop` is SX in ``f``). A certificate that is
    not positive definite (``rho(A_v) >= exp(-sigma_min Ts)``) returns NaN: IPOPT shortens a
    trial step that lands there.
    """

    def __init__(self, pb: TuneProblem, vertices: list, Dv: np.ndarray, opts: dict | None = None):
        ca.Callback.__init__(self)
        self.pb, self.vertices, self.Dv = pb, list(vertices), Dv
        self.m = 2 + len(self.vertices)
        f = ca.SX.sym("f", 4)
        fl = feedback_loop(pb.d, plant_vertex(pb.ps, pb.d.pose, pb.Ts), pb.Ts, f)
        self._dAB = ca.Function(
            "dAB", [f], [ca.jacobian(ca.vec(fl.A), f), ca.jacobian(ca.vec(fl.Bq), f)]
        )
        self.C_T = fl.C_T
        self.gam = math.exp(pb.opts.margin * pb.Ts)
        self.construct("lyap_terms", opts or {})

    def _evaluate(self, f4: np.ndarray, jac: bool = False):
        from scipy.linalg import solve_discrete_lyapunov as dlyap

        pb, n = self.pb, N_FB
        out = np.empty(self.m)
        J = np.zeros((self.m, 4))
        A, Bq, _ = pb.models.AB((0.0, 0.0, 0.0, 0.0), f4)
        W = Bq @ pb.Q @ Bq.T
        P = dlyap(A, W)
        if jac:
            dA, dB = (np.array(v) for v in self._dAB(f4))
            dA = [dA[:, k].reshape(n, n, order="F") for k in range(4)]
            dB = [dB[:, k].reshape(n, 2, order="F") for k in range(4)]
        for i in (0, 1):
            c = self.C_T[i]
            out[i] = c @ P @ c
            if jac:
                Lam = dlyap(A.T, np.outer(c, c))
                for k in range(4):
                    dW = dB[k] @ pb.Q @ Bq.T
                    J[i, k] = np.sum(Lam * (2 * dA[k] @ P @ A.T + dW + dW.T))
        D, Di = self.Dv, 1.0 / self.Dv
        for j, e in enumerate(self.vertices):
            Ah = self.gam * (Di[:, None] * pb.models.A(e, f4) * D[None, :])
            Pv = dlyap(Ah, np.eye(n))
            Pv = 0.5 * (Pv + Pv.T)
            if not np.all(np.isfinite(Pv)) or np.linalg.eigvalsh(Pv).min() <= 0:
                # no certificate: NaN makes IPOPT shorten the trial step
                out[2 + j] = math.nan
                J[2 + j] = math.nan
                continue
            tr = np.trace(Pv)
            out[2 + j] = math.log(tr / n)
            if jac:
                Lam = dlyap(Ah.T, np.eye(n))
                for k in range(4):
                    dAh = self.gam * (Di[:, None] * dA[k] * D[None, :])
                    J[2 + j, k] = np.sum(Lam * (2 * dAh @ Pv @ Ah.T)) / tr
        return out, J


def solve_nlp(
    pb: TuneProblem,
    f_start,
    vertices: list,
    log=None,
    f_ff_inputs=None,
) -> NLPResult:
    """Minimize the quantization torque noise over the 6 frequencies for the vertex set.

    Reduced space: the decision variables are ``log f`` (6). The noise covariance and, per
    vertex, the certificate ``P_v`` of ``A_hat P_v A_hat' - P_v + I = 0`` (``A_hat = A_v
    exp(sigma_min Ts)``, balanced coordinates) are implicit functions of them, solved and
    differentiated exactly by :class:`_LyapTerms` (adjoint Lyapunov equations). ``P_v`` must
    be positive definite (it is iff ``rho(A_v) < exp(-sigma_min Ts)``) and ``trace(P_v) / n
    <= cert_cond`` (a finite certificate: the bound makes the margin constraint smooth where
    it is active instead of at the pole of ``P_v``). Tip, torque and disturbance
    constraints are CasADi expressions (SX / MX). IPOPT with a limited-memory Hessian.
    """
    import time

    from scipy.linalg import matrix_balance

    t0 = time.perf_counter()
    o = pb.opts
    f_start = np.clip(np.asarray(f_start, float), o.f_lo, o.f_hi)
    # state scaling from the nominal loop at the start (a similarity: eigenvalues unchanged)
    A0 = pb.models.A((0.0, 0.0, 0.0, 0.0), f_start[2:])
    _, (Dv, _) = matrix_balance(A0, permute=False, separate=True)
    X = ca.MX.sym("logf", 6)
    g, lbg, ubg = [], [], []
    groups: list[tuple[str, int]] = []  # (name, size) in the order of g
    terms = _LyapTerms(pb, vertices, Dv)
    h = terms(ca.exp(X[2:6]))
    obj0 = float(np.dot(o.weights, noise_std(pb.models, f_start[2:], pb.Q)))
    if not (math.isfinite(obj0) and obj0 > 0):
        obj0 = float(np.dot(o.weights, pb.default_noise))
    J = sum(o.weights[i] * ca.sqrt(ca.fmax(h[i], 0) + 1e-40) for i in (0, 1)) / obj0
    # f_gFF does not enter the noise (the FF block never sees the encoders): among the
    # FF frequencies the tip and torque constraints allow, keep the nearest to the default's
    J = J + o.ff_weight * ca.sumsqr(X[:2] - np.log(pb.default_f[:2]))
    if vertices:
        g.append(h[2:])
        lbg += [-ca.inf] * len(vertices)
        ubg += [math.log(o.cert_cond)] * len(vertices)
        groups.append(("decay", len(vertices)))
    # the move: tip deviation and FF torque (SX; built once per problem)
    move_fn, n_move = _move_function(pb)
    g.append(move_fn(X))
    lbg += [-1.0] * n_move
    ubg += [1.0] * n_move
    groups.append(("move_ff", n_move))
    # the disturbance case (nominal plant, linear; numpy, see DisturbanceResponse)
    if pb._dist_cb is None:
        fl0 = feedback_loop(pb.d, plant_vertex(pb.ps, pb.d.pose, pb.Ts), pb.Ts)
        pb._dist_cb = DisturbanceResponse(fl0, pb.dc)
    y = ca.reshape(pb._dist_cb(ca.exp(X[2:6])), pb.dc.n, 2)
    g.append(ca.vec(y / ca.DM(_dist_bounds(pb))))
    lbg += [-1.0] * (2 * pb.dc.n)
    ubg += [1.0] * (2 * pb.dc.n)
    groups.append(("disturbance", 2 * pb.dc.n))
    # the full loop on the SIL's move (FB block driven by the FF model's signals, computed
    # at f_ff_inputs: the FF frequencies' effect on them is updated between solves)
    mi = pb.move_inputs(f_start[:2] if f_ff_inputs is None else f_ff_inputs)
    trk = TrackingResponse(pb.tloop, mi)
    err, dev, coup = tracking_outputs(pb, mi, trk(ca.vertcat(ca.exp(X[2:6]), ca.exp(X[:2]))))
    g.append(ca.vec(err) / o.max_final_err)
    lbg += [-1.0] * err.numel()
    ubg += [1.0] * err.numel()
    groups.append(("final_err", err.numel()))
    g.append(dev / (o.max_tip_mm * 1e-3))
    lbg += [-1.0] * dev.numel()
    ubg += [1.0] * dev.numel()
    groups.append(("tip_full", dev.numel()))
    if o.max_coupling is not None:
        g.append(ca.vec(coup) / o.max_coupling)
        lbg += [-1.0] * coup.numel()
        ubg += [1.0] * coup.numel()
        groups.append(("coupling", coup.numel()))
    if o.max_coupling_inertia is not None:
        # the inertia-error case: the same FF-model signals over the case's longer run, the
        # loop on the plant with J_a scaled (the FF block is the controller's: unchanged)
        mi_j = pb.move_inputs(mi.f_ff, o.inertia_duration)
        trk_j = TrackingResponse(pb.inertia_loop(), mi_j)
        cj = inertia_coupling(
            trk_j(ca.vertcat(ca.exp(X[2:6]), ca.exp(X[:2]))), mi_j.w.shape[0] // TRK_DECIM
        )
        bj = np.tile(np.asarray(o.max_coupling_inertia, float), (cj.shape[0], 1))
        g.append(ca.vec(cj / ca.DM(bj)))
        lbg += [-1.0] * cj.numel()
        ubg += [1.0] * cj.numel()
        groups.append(("coupling_inertia", cj.numel()))
    G = ca.vertcat(*g)
    lbg, ubg = np.array(lbg, float), np.array(ubg, float)
    cb = _Progress(6, G.shape[0], lbg, ubg, log)
    solver = ca.nlpsol(
        "tune",
        "ipopt",
        {"x": X, "f": J, "g": G},
        {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "show_eval_warnings": False,
            "ipopt.max_iter": o.max_iter,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 5,
            "ipopt.acceptable_obj_change_tol": 1e-4,
            "ipopt.hessian_approximation": "limited-memory",
            "iteration_callback": cb,
        },
    )
    sol = solver(x0=np.log(f_start), lbx=np.log(o.f_lo), ubx=np.log(o.f_hi), lbg=lbg, ubg=ubg)
    st = solver.stats()
    xopt = np.array(sol["x"]).ravel()
    gv, lam = np.array(sol["g"]).ravel(), np.array(sol["lam_g"]).ravel()
    gr, k = {}, 0
    for name, n in groups:
        sl = slice(k, k + n)
        k += n
        use = gv[sl] / math.log(o.cert_cond) if name == "decay" else np.abs(gv[sl])
        gr[name] = {
            "use": float(np.max(use)) if n else 0.0,
            "lam": float(np.sum(np.abs(lam[sl]))),
        }
    return NLPResult(
        np.exp(xopt),
        bool(st["success"]),
        str(st["return_status"]),
        float(sol["f"]) * obj0,
        int(st["iter_count"]),
        list(vertices),
        time.perf_counter() - t0,
        xopt,
        gr,
    )


# --- verification: the Lyapunov prediction against a seeded linear simulation ---------------
#: Indices of the feedback block in the state of ``closed_loop_matrix`` (plant 8 + controller).
def fb_indices() -> list[int]:
    """Positions of the feedback block's states in the full sampled loop's state."""
    from .controllers import N_CONT, STATE_SLICES

    c = [STATE_SLICES[k] for k in ("obs_L", "obs_U", "corr_L", "corr_U")]
    idx = list(range(8))
    for s in c:
        idx += [8 + i for i in range(s.start, s.stop)]
    return idx + [8 + N_CONT, 8 + N_CONT + 1]


def measurement_input(d: MFCDesign, Ts: float) -> np.ndarray:
    """``d next_state / d theta_m`` of the real discrete controller (delay 1) on the block.

    From CasADi's Jacobian of :func:`~servoforge.design.mfc.discrete_controller`'s step at
    rest (independent of :func:`feedback_loop`'s ``Bq``): the path of an encoder error.
    """
    from .analysis import controller_rest_angles
    from .controllers import discrete_controller

    ctrl = discrete_controller(d, Ts, delay=1)
    th0 = controller_rest_angles(ctrl)
    s0 = np.array(ctrl.init(th0)).ravel()
    s = ca.SX.sym("s", ctrl.n_state)
    th = ca.SX.sym("th", 2)
    s1 = ctrl.step(s, list(d.pose), th)[0]
    J = np.array(ca.Function("jth", [s, th], [ca.jacobian(s1, th)])(s0, th0))
    B = np.zeros((N_FB, 2))
    B[8:] = J[[i - 8 for i in fb_indices()[8:]]]
    return B


@dataclass(frozen=True)
class NoiseCheck:
    """Predicted and simulated torque-noise std per link [N m] and the run's length."""

    predicted: np.ndarray
    simulated: np.ndarray
    n_ticks: int
    sampling_error: np.ndarray


def noise_check(
    models: LoopModels, f4, Q: np.ndarray, *, seed: int = 20261218, max_se: float = 0.01
) -> NoiseCheck:
    """Simulate the linear loop driven by seeded uniform rounding errors; compare its std.

    The loop is driven through :func:`measurement_input` (the controller's own Jacobian),
    uniform errors of width ``q`` on each encoder. The length is chosen so that the relative
    sampling error of the std estimate, ``sqrt(sum_k rho_k^2 / (2 n))`` for a Gaussian-like
    process with autocorrelation ``rho_k`` (from the Lyapunov solution), is ``<= max_se``.
    """
    from scipy.linalg import solve_discrete_lyapunov

    A, Bq, _ = models.AB((0.0, 0.0, 0.0, 0.0), f4)
    fl = models.loop((0.0, 0.0, 0.0, 0.0))
    d = models.d
    Bm = measurement_input(replace_freqs(d, f4), models.Ts)
    P = solve_discrete_lyapunov(A, Bq @ Q @ Bq.T)
    var = np.diag(fl.C_T @ P @ fl.C_T.T)
    # autocorrelation of each torque: rho_k = C A^k P C' / var
    s2 = np.zeros(2)
    M = P @ fl.C_T.T
    for _ in range(200000):
        r = (fl.C_T @ M).diagonal() / var
        s2 += r * r
        M = A @ M
        if np.all(np.abs(r) < 1e-6):
            break
    s2 = 2 * s2 - 1  # lags -inf..inf
    n = int(math.ceil(np.max(s2) / (2 * max_se**2)))
    rng = np.random.default_rng(seed)
    q = np.sqrt(12 * np.diag(Q))
    x = np.zeros(N_FB)
    y = np.empty((n, 2))
    CT = fl.C_T
    burn = 20000
    for k in range(-burn, n):
        nk = (rng.random(2) - 0.5) * q
        if k >= 0:
            y[k] = CT @ x
        x = A @ x + Bm @ nk
    sim = y.std(axis=0)
    return NoiseCheck(np.sqrt(var), sim, n, np.sqrt(s2 / (2 * n)))


def replace_freqs(d: MFCDesign, f4) -> MFCDesign:
    """``d`` with new ``(f_gLFB, f_gUFB, f_gLOB, f_gUOB)`` (gains re-derived)."""
    return design_with(d, f_fb=(f4[0], f4[1]), f_ob=(f4[2], f4[3]))


def design_with(d: MFCDesign, *, f_ff=None, f_fb=None, f_ob=None) -> MFCDesign:
    """Re-derive a design's gains at new frequencies (the rest of the design kept)."""
    from dataclasses import replace

    from .gains import fb_gain_function, ff_gain_function, observer_gain_function

    links = []
    for i, ld in enumerate(d.links):
        kw = {}
        if f_ff is not None:
            K = ff_gain_function()(ld.J_m, ld.K_c, ld.N, ld.J_a, 2 * math.pi * f_ff[i])
            kw.update(
                f_gFF=float(f_ff[i]),
                K_PFF=float(K[0]),
                K_VFF=float(K[1]),
                K_a2FF=float(K[2]),
                K_a3FF=float(K[3]),
            )
        if f_fb is not None:
            K = fb_gain_function()(2 * math.pi * f_fb[i])
            kw.update(f_gFB=float(f_fb[i]), K_PFB=float(K[0]), K_VFB=float(K[1]))
        if f_ob is not None:
            l = np.array(
                observer_gain_function()(ld.J_m, ld.K_c, ld.N, ld.J_a, 2 * math.pi * f_ob[i])
            ).ravel()
            kw.update(f_gOB=float(f_ob[i]), l=tuple(float(v) for v in l))
        links.append(replace(ld, **kw))
    return replace(d, L=links[0], U=links[1])


# --- the tuner: several starts, confirmation by eigenvalues, violators added -------------------
@dataclass
class TuneResult:
    """The tuned frequency set and everything measured on the linear loop.

    Attributes
    ----------
    f
        ``(f_gLFF, f_gUFF, f_gLFB, f_gUFB, f_gLOB, f_gUOB)`` [Hz].
    noise, default_noise
        Torque-noise std per link [N m] (Lyapunov) of the tuned and the default set.
    decay_grid, decay_vertices, decay_nominal
        Worst decay rate [1/s] on the confirmation grid, at the 16 per-link vertices, and
        nominal.
    dist_peak, dist_settle
        Linear disturbance-case peak [rad] and 1 % settling time [s] per link (the
        default's in ``problem``).
    tip_mm, torque_peak
        Linear tip deviation [mm] and FF torque peak [N m].
    solves
        Every NLP solve (start, round) in order.
    seconds
        Wall time of the tuning.
    problem
        The :class:`TuneProblem`.
    """

    f: np.ndarray
    noise: np.ndarray
    default_noise: np.ndarray
    decay_grid: float
    decay_vertices: float
    decay_nominal: float
    dist_peak: np.ndarray
    dist_settle: np.ndarray
    tip_mm: float
    torque_peak: np.ndarray
    solves: list
    seconds: float
    problem: TuneProblem


def confirmation_points(opts: TuneOptions) -> list[tuple[float, float, float, float]]:
    """Fine grid (both links scaled) followed by the 16 per-link vertices."""
    return grid_points(opts.lim, opts.grid_n) + link_vertices(opts.lim)


def linear_metrics(pb: TuneProblem, f) -> dict:
    """Noise, decay rates, disturbance, tip and torque of a frequency set (linear loop)."""
    f = np.asarray(f, float)
    o = pb.opts
    g = scan_decay(pb.models, f[2:], grid_points(o.lim, o.grid_n))
    v = scan_decay(pb.models, f[2:], link_vertices(o.lim))
    y = np.array(pb.dist(f[2:]))
    peak, settle = dist_metrics(y, pb.dc, pb.Ts)
    u = ca.SX.sym("u", 2)
    dev, T = move_response(pb.d, 2 * math.pi * u, pb.mc)
    dv, Tv = (np.array(x) for x in ca.Function("mv", [u], [dev, T])(f[:2]))
    return {
        "noise": noise_std(pb.models, f[2:], pb.Q),
        "decay_grid": float(g.min()),
        "decay_vertices": float(v.min()),
        "decay_nominal": float(scan_decay(pb.models, f[2:], [(0.0,) * 4])[0]),
        "dist_peak": peak,
        "dist_settle": settle,
        "tip_mm": float(np.max(np.abs(dv)) * 1e3),
        "torque_peak": np.max(np.abs(Tv), axis=0),
    }


def tune(ps: ParameterSet, opts: TuneOptions | None = None, log=None, Ts: float = 125e-6):
    """Tune the six design frequencies of ``ps`` (its ``[gains]`` are the default).

    Per start: solve (:func:`solve_nlp`) with the worst confirmation point of the start as
    the first vertex; confirm by eigenvalues on :func:`confirmation_points`; add the worst
    point below the margin and re-solve (up to ``max_rounds``). A start must itself meet
    the margin on every point (the certificates start positive definite); others are
    skipped.
    The best confirmed solution is returned.

    Parameters
    ----------
    ps : ParameterSet
        The robot's parameter set; its ``[gains]`` are the default design that the bounds
        are relative to (disturbance peak and settling, noise reported against it).
    opts : TuneOptions, optional
        The tuning problem's bounds and starts (default ``TuneOptions()``).
    log : callable, optional
        Called with each progress line (str: starts, rounds, IPOPT iterations); silent if
        None.
    Ts : float, optional
        Sampling period [s] of the discrete controller (default 125e-6).

    Returns
    -------
    TuneResult
        The best confirmed frequency set, its linear-loop figures and every solve.

    Raises
    ------
    ParameterError
        If no start gives a solution confirmed stable with the margin on every point (the
        bounds cannot be met: lower ``--margin`` or relax ``--dist-factor``).
    """
    import time

    from ...models.errors import ParameterError

    opts = opts or TuneOptions()
    t0 = time.perf_counter()
    say = log or (lambda s: None)
    pb = make_problem(ps, opts, Ts)
    pts = confirmation_points(opts)
    say(
        f"tune {ps.name}: default noise {pb.default_noise[0]:.4g} / {pb.default_noise[1]:.4g}"
        f" N m; margin {opts.margin:g} 1/s on {len(pts)} plant points"
    )
    solves, best = [], None
    tol = 0.02 * opts.margin  # the final iterate's constraint tolerance
    for si, start in enumerate(opts.starts):
        f = np.clip(np.asarray(start, float), opts.f_lo, opts.f_hi)
        dec = scan_decay(pb.models, f[2:], pts)
        if dec.min() < opts.margin:
            # the certificate needs a start inside the region (IPOPT starts from P_v > 0)
            say(
                f"  start {si + 1} skipped: decay {dec.min():.3f} 1/s < margin at "
                f"{pts[int(np.argmin(dec))]}"
            )
            solves.append({"start": si + 1, "skipped": True, "worst_decay": float(dec.min())})
            continue
        # the start's worst point and the 16 per-link vertices (each certificate is one
        # 30 x 30 Lyapunov equation: cheaper than a round per violator)
        w0 = pts[int(np.argmin(dec))]
        V = [w0] + [v for v in link_vertices(opts.lim) if v != w0]
        f_in = f[:2]
        for rnd in range(opts.max_rounds):
            say(f"  start {si + 1}, round {rnd + 1}: {len(V)} certified vertices")
            r = solve_nlp(pb, f, V, log=say, f_ff_inputs=f_in)
            dec = scan_decay(pb.models, r.f[2:], pts)
            k = int(np.argmin(dec))
            stable = bool(dec[k] >= opts.margin - tol)
            # the tracking constraints again, with the FF model's signals at the solution's
            # own FF frequencies (the solve held them at f_in)
            tm = tracking_metrics(pb, r.f)
            cj = inertia_metrics(pb, r.f)
            trk = bool(
                np.all(tm["final_err_rad"] <= opts.max_final_err * (1 + 0.02))
                and tm["tip_full_mm"] <= opts.max_tip_mm * (1 + 0.02)
                and (
                    opts.max_coupling is None
                    or np.all(tm["coupling_rad"] <= opts.max_coupling * (1 + 0.02))
                )
                and (
                    opts.max_coupling_inertia is None
                    or np.all(cj <= np.asarray(opts.max_coupling_inertia) * (1 + 0.02))
                )
            )
            ok = stable and trk and r.success
            solves.append(
                {
                    "start": si + 1,
                    "round": rnd + 1,
                    "f": r.f.tolist(),
                    "status": r.status,
                    "iterations": r.iterations,
                    "objective": r.objective,
                    "vertices": [list(v) for v in V],
                    "worst_decay": float(dec[k]),
                    "worst_point": list(pts[k]),
                    "final_err_rad": tm["final_err_rad"].tolist(),
                    "tip_full_mm": tm["tip_full_mm"],
                    "coupling_rad": tm["coupling_rad"].tolist(),
                    "coupling_inertia_rad": cj.tolist(),
                    "binding": r.binding(),
                    "groups": r.groups,
                    "confirmed": ok,
                    "seconds": r.seconds,
                }
            )
            say(
                f"  -> {r.status}, {r.iterations} iterations, {r.seconds:.1f} s, noise "
                f"{r.objective:.4g} N m, worst decay {dec[k]:.3f} 1/s at {pts[k]}; final "
                f"error {tm['final_err_rad'][0]:.3g} / {tm['final_err_rad'][1]:.3g} rad, tip "
                f"{tm['tip_full_mm']:.3g} mm"
            )
            if ok:
                if best is None or r.objective < best.objective:
                    best = r
                break
            if not r.success and stable:
                # IPOPT found no feasible point from this start: the bounds conflict
                break
            # re-solve from the start, which is certified at every point (the last iterate
            # is not at the violator just added), with the FF signals at the last FF
            # frequencies
            if not stable:
                V.append(pts[k])
            f_in = r.f[:2]
    if best is None:
        tried = [x for x in solves if not x.get("skipped")]
        near = min(tried, key=lambda x: max(x["final_err_rad"]), default=None)
        detail = (
            ""
            if near is None
            else f" (closest: final error {max(near['final_err_rad']):.3g} rad, tip "
            f"{near['tip_full_mm']:.3g} mm, worst decay {near['worst_decay']:.3g} 1/s at "
            f"f = {np.round(near['f'], 3).tolist()} Hz)"
        )
        raise ParameterError(
            f"no frequency set met the decay-rate margin {opts.margin:g} 1/s on all "
            f"{len(pts)} plant points together with the tracking bounds (final error "
            f"{opts.max_final_err:g} rad, tip {opts.max_tip_mm:g} mm) and the other bounds"
            + detail,
            path=ps.path or ps.name,
            field="--margin",
            hint="lower --margin, raise --max-final-err, --dist-factor or --max-tip-mm",
        )
    m = linear_metrics(pb, best.f)
    return TuneResult(
        best.f,
        m["noise"],
        pb.default_noise,
        m["decay_grid"],
        m["decay_vertices"],
        m["decay_nominal"],
        m["dist_peak"],
        m["dist_settle"],
        m["tip_mm"],
        m["torque_peak"],
        solves,
        time.perf_counter() - t0,
        pb,
    )


def tuned_params(
    ps: ParameterSet, f, T_noise: np.ndarray, margin: float, provenance: str = ""
) -> ParameterSet:
    """``ps`` with the tuned ``[gains]`` and ``[drive_*] T_noise_max = (1 + margin) T_noise``.

    ``[meta]``: name ``<name>-tuned``; the sources say the gains come from ``servoforge
    tune`` (``provenance``: its options), replacing any source line about ``f_g`` values.
    """
    from dataclasses import replace

    g = replace(ps.gains, **{k: float(v) for k, v in zip(FREQ_NAMES, f, strict=True)})
    out = {"gains": g}
    for i, link in enumerate("LU"):
        dr = ps.get(f"drive_{link}")
        if dr is not None:
            out[f"drive_{link}"] = replace(dr, T_noise_max=float((1 + margin) * T_noise[i]))
    new = ps.replace(**out)
    meta = dict(new.meta)
    meta["name"] = f"{ps.name}-tuned"
    meta["title"] = f"{meta.get('title', ps.name)}, design frequencies by servoforge tune"
    src = [s for s in meta.get("sources", []) if "f_g" not in s]
    src.append(
        "[gains] f_g*: servoforge tune (IPOPT, least encoder-quantization torque noise)"
        + (f" with {provenance}" if provenance else "")
        + f"; [drive_*] T_noise_max = (1 + {margin:g}) x the larger of the achieved rest noise "
        "and the std of T_ref over the last 0.2 s of the codegen gate's 0.6 s run (the FF "
        "torque still settles there)"
    )
    meta["sources"] = src
    return type(new)(new.sections, meta, None)


# --- comparison on the nonlinear plant, boundaries, Pareto samples -----------------------------
def stability_boundary(models: LoopModels, f4, axis: str, hi: float = 2.0) -> float:
    """Return the largest plant error up to which the loop stays stable.

    The error (fraction) of ``K_c`` (``axis="K"``) or ``J_a`` (``"J"``), both links
    (bisection on the decay rate; ``hi`` if never lost).
    """

    def dec(x):
        e = (x, x, 0.0, 0.0) if axis == "K" else (0.0, 0.0, x, x)
        return scan_decay(models, f4, [e])[0]

    lo, up = 0.0, hi
    if dec(up) > 0:
        return hi
    for _ in range(30):
        mid = 0.5 * (lo + up)
        lo, up = (mid, up) if dec(mid) > 0 else (lo, mid)
    return lo


def nonlinear_comparison(sets: dict[str, ParameterSet], log=None) -> dict[str, dict]:
    """Each set on the nonlinear plant with quantization (``simulate mfc`` cases).

    Per set: rest chatter (``T_rest_std``/``T_rest_pp`` of the nominal case), the
    quantization torque std during the move (nominal run with minus without quantization,
    0 to 0.6 s), the codegen gate's two figures on a 0.6 s nominal run (T_ref std over its
    last 0.2 s, the load angles' error at its end), coupling deviation per case, tip
    deviation, settling, peak torque, the disturbance case's peak deviation after the step
    and 1 % settling, the stability boundary in ``K_c`` and ``J_a`` and the max spectral
    radius over +-30 %.
    """
    from dataclasses import replace

    from .design import design_mfc
    from .simulation import SimOptions, run_case

    out = {}
    for name, ps in sets.items():
        if log:
            log(f"  nonlinear simulation: {name}")
        r = {}
        for case in ("nominal", "disturbance", "spring-error", "inertia-error"):
            res = run_case(case, ps=ps)
            r[case] = res.metrics
            if case == "nominal":
                nom = res
            if case == "disturbance":
                b = res.both
                on = b.t >= 0.7
                r[case]["dist_peak_rad"] = [
                    float(np.max(np.abs(b.theta_a[on, i] - b.ref[-1, i]))) for i in (0, 1)
                ]
        nq = run_case("nominal", ps=ps, opts=replace(SimOptions(), quantize=False), own_runs=False)
        # the codegen gate's run: 0.6 s, noise over its last 0.2 s, tracking error at its end
        sil = run_case("nominal", ps=ps, opts=replace(SimOptions(), duration=0.6), own_runs=False)
        sb = sil.both
        r["sil_window_T_std"] = [sil.metrics[k]["T_rest_std"] for k in "LU"]
        r["sil_final_err_rad"] = [float(abs(sb.theta_a[-1, i] - sb.ref[-1, i])) for i in (0, 1)]
        move = nom.both.t <= 0.6
        r["T_move_std"] = [float(np.std(nom.both.T[move, i] - nq.both.T[move, i])) for i in (0, 1)]
        d = design_mfc(ps)
        models = LoopModels(d, ps, 125e-6)
        f4 = default_frequencies(d)[2:]
        r["K_c_boundary"] = stability_boundary(models, f4, "K")
        r["J_a_boundary"] = stability_boundary(models, f4, "J")
        g = scan_decay(models, f4, grid_points(0.3, 13))
        v = scan_decay(models, f4, link_vertices(0.3))
        r["max_spectral_radius_grid"] = float(np.exp(-g.min() * 125e-6))
        r["max_spectral_radius_vertices"] = float(np.exp(-v.min() * 125e-6))
        r["decay_grid"] = float(g.min())
        r["decay_vertices"] = float(v.min())
        r["noise_lyapunov"] = noise_std(models, f4, quantization_cov(ps)).tolist()
        r["f"] = default_frequencies(d).tolist()
        out[name] = r
    return out


def pareto_samples(pb: TuneProblem, f, n: int = 6) -> list[dict]:
    """Sample designs around ``f``.

    FB and OB frequencies scaled (``n x n``), each with its noise, worst decay rate (13 x 13
    grid and 16 vertices) and disturbance ratios; FF frequency (both links) against the tip
    deviation.
    """
    f = np.asarray(f, float)
    pts = grid_points(pb.opts.lim, 13) + link_vertices(pb.opts.lim)
    out = []
    for a in np.logspace(-0.25, 0.35, n):
        for b in np.logspace(-0.25, 0.35, n):
            f4 = np.r_[a * f[2:4], b * f[4:6]]
            dec = float(scan_decay(pb.models, f4, pts).min())
            pk, st = dist_metrics(np.array(pb.dist(f4)), pb.dc, pb.Ts)
            out.append(
                {
                    "fb_scale": float(a),
                    "ob_scale": float(b),
                    "noise": float(np.dot(pb.opts.weights, noise_std(pb.models, f4, pb.Q)))
                    if dec > 0
                    else math.inf,
                    "decay": dec,
                    "dist_ratio": float(np.max(pk / pb.default_peak)),
                }
            )
    return out


def ff_samples(pb: TuneProblem, f_ff: np.ndarray) -> list[dict]:
    """Tip deviation [mm] and FF torque peak of equal FF frequencies on both links."""
    u = ca.SX.sym("u", 2)
    dev, T = move_response(pb.d, 2 * math.pi * u, pb.mc)
    fn = ca.Function("mv", [u], [dev, T])
    rows = []
    for ff in f_ff:
        dv, Tv = (np.array(x) for x in fn([ff, ff]))
        rows.append(
            {
                "f_gFF": float(ff),
                "tip_mm": float(np.max(np.abs(dv)) * 1e3),
                "T_peak": np.max(np.abs(Tv), axis=0).tolist(),
            }
        )
    return rows


def pareto_front(pb: TuneProblem, margins, log=None, res: TuneResult | None = None) -> list[dict]:
    """Find the noise-optimal design per decay-rate margin: epsilon-constraint NLP re-solves.

    For each ``sigma_min`` in ``margins`` the NLP of :func:`solve_nlp` is re-solved with
    that margin (the other bounds as ``pb.opts``) from the first start that is certified at
    it (the tuned set ``res`` first: a warm start, one solve, with its confirmed solve's
    vertex set; then ``opts.starts``), the 16 per-link vertices and the start's worst point
    certified, and confirmed on the fine grid. Per point: the frequencies, the noise
    (Lyapunov, L + U), the worst decay rate, the disturbance peak ratio, the tracking
    figures and whether it is confirmed (False, with the reason, where no start is
    certified or IPOPT found no feasible point).
    """
    from dataclasses import replace

    out = []
    for sigma in margins:
        o = replace(pb.opts, margin=float(sigma))
        p = replace(pb, opts=o)
        pts = confirmation_points(o)
        row = {"margin": float(sigma), "confirmed": False}
        start = None
        V_opt = None
        cands = list(o.starts)
        if res is not None:
            cands.insert(0, res.f)
            V_opt = next((s["vertices"] for s in reversed(res.solves) if s.get("confirmed")), None)
        for si, st in enumerate(cands):
            f0 = np.clip(np.asarray(st, float), o.f_lo, o.f_hi)
            dec0 = scan_decay(p.models, f0[2:], pts)
            if dec0.min() >= sigma:
                start = (f0, pts[int(np.argmin(dec0))], si == 0 and V_opt is not None)
                break
        if start is None:
            row["reason"] = "no start certified at this margin"
            out.append(row)
            continue
        V = [start[1]] + [v for v in link_vertices(o.lim) if v != start[1]]
        if start[2]:
            V = [start[1]] + [tuple(v) for v in V_opt if tuple(v) != start[1]]
        r = solve_nlp(p, start[0], V, f_ff_inputs=start[0][:2])
        dec = scan_decay(p.models, r.f[2:], pts)
        tm = tracking_metrics(p, r.f)
        pk, _ = dist_metrics(np.array(p.dist(r.f[2:])), p.dc, p.Ts)
        row.update(
            f=r.f.tolist(),
            status=r.status,
            noise=float(np.dot(o.weights, noise_std(p.models, r.f[2:], p.Q))),
            worst_decay=float(dec.min()),
            dist_ratio=float(np.max(pk / p.default_peak)),
            final_err_rad=float(np.max(tm["final_err_rad"])),
            tip_full_mm=tm["tip_full_mm"],
            confirmed=bool(r.success and dec.min() >= sigma - 0.02 * sigma),
        )
        if log:
            log(
                f"  Pareto: margin {sigma:g} 1/s -> {r.status}, noise {row['noise']:.3g} N m, "
                f"worst decay {row['worst_decay']:.3g} 1/s, final error "
                f"{row['final_err_rad']:.3g} rad"
            )
        out.append(row)
    return out


def coupling_front(pb: TuneProblem, res: TuneResult, bounds, log=None) -> list[dict]:
    """Find the least noise per inertia-error coupling bound: epsilon-constraint NLP re-solves.

    For each ``(L, U)`` bound [rad] in ``bounds`` the NLP of :func:`solve_nlp` is re-solved
    with ``max_coupling_inertia`` at that bound and every other bound as ``pb.opts``, warm
    started (one start) from the last confirmed point (the tuned set first: bounds in
    tightening order make a continuation) with the vertex set of the tuned set's confirmed
    solve; a bound not met that way is re-solved from the least-noise point found that
    meets it (kept, as an upper bound on the least noise, if IPOPT ends outside again;
    ``first_try`` holds the first solve's figures). Each point is confirmed by the
    independent figures (eigenvalues on the fine grid, the linear disturbance, tracking
    and inertia-coupling responses), whatever IPOPT's status. Per bound: the
    frequencies, the noise (Lyapunov, L + U), the coupling reached, the worst decay rate,
    the disturbance ratio (peak or settling, the larger), IPOPT's status, the bounds
    ``violated`` and those ``binding`` (within 2 % of their bound or beyond, largest IPOPT
    multiplier first; where the bound is not met they are the constraints that stopped
    IPOPT's last iterate).
    """
    from dataclasses import replace

    V = next((s["vertices"] for s in reversed(res.solves) if s.get("confirmed")), None)
    V = [tuple(v) for v in V] if V else link_vertices(pb.opts.lim)
    pts = confirmation_points(pb.opts)

    def solve(b, f_w):
        o = replace(pb.opts, max_coupling_inertia=b)
        p = replace(pb, opts=o)
        r = solve_nlp(p, f_w, V, f_ff_inputs=f_w[:2])
        return _front_row(p, r, b, pts)

    out = []
    f_w = np.asarray(res.f, float)
    for b in bounds:
        b = (float(b[0]), float(b[1]))
        row = solve(b, f_w)
        if row["confirmed"] and row["worst_decay"] >= pb.opts.margin:
            # certified at every vertex (a valid start): the next, tighter bound starts here
            f_w = np.asarray(row["f"])
        out.append(row)
        _log_row(log, row)
    # a bound not met from the continuation: again from the least-noise point found that
    # meets it (feasible and certified); if IPOPT still ends outside, that point is kept
    # (an upper bound on the least noise)
    for i, row in enumerate(out):
        if row["confirmed"]:
            continue
        b = tuple(row["bound_rad"])
        ok = [
            q
            for q in out
            if q["confirmed"]
            and q["worst_decay"] >= pb.opts.margin
            and np.all(np.asarray(q["coupling_inertia_rad"]) <= np.asarray(b))
        ]
        if not ok:
            continue
        st = min(ok, key=lambda q: q["noise"])
        r2 = solve(b, np.asarray(st["f"]))
        if not r2["confirmed"] or r2["noise"] > st["noise"]:
            # the kept point is inside this looser bound: its other active bounds remain
            bind = [k for k in st["binding"] if k != "coupling_inertia"]
            s2 = r2["status"]
            r2 = dict(st, bound_rad=list(b), binding=bind, violated=[])
            r2["status"] = f"feasible start kept (re-solve: {s2})"
        r2["first_try"] = {k: row[k] for k in ("status", "violated", "binding", "noise")}
        out[i] = r2
        _log_row(log, r2)
    return out


def _log_row(log, row: dict) -> None:
    if log:
        b, cj = row["bound_rad"], row["coupling_inertia_rad"]
        log(
            f"  inertia-coupling front: bound {b[0] * 1e6:.4g}/{b[1] * 1e6:.4g} urad -> "
            f"{row['status']}, noise {row['noise']:.3g} N m, coupling {cj[0] * 1e6:.4g}/"
            f"{cj[1] * 1e6:.4g} urad, "
            + ("met" if row["confirmed"] else "NOT met")
            + f", binding {', '.join(row['binding']) or 'none'}"
        )


def _front_row(p: TuneProblem, r: NLPResult, b, pts) -> dict:
    """Build a :func:`coupling_front` row: the solve's point confirmed by independent figures."""
    o = p.opts
    dec = float(scan_decay(p.models, r.f[2:], pts).min())
    cj = inertia_metrics(p, r.f)
    tm = tracking_metrics(p, r.f)
    pk, st = dist_metrics(np.array(p.dist(r.f[2:])), p.dc, p.Ts)
    ratio = float(max(np.max(pk / p.default_peak), np.nanmax(st / p.default_settle)))
    # confirmed independently of IPOPT's status (its certificate trace bound is a
    # smoothing device; the margin is the eigenvalues' on the fine grid)
    meets = {
        "decay": dec >= o.margin * 0.98,
        "disturbance": ratio <= o.dist_factor * 1.02,
        "final_err": bool(np.all(tm["final_err_rad"] <= o.max_final_err * 1.02)),
        "tip_full": tm["tip_full_mm"] <= o.max_tip_mm * 1.02,
        "coupling_inertia": bool(np.all(cj <= np.asarray(b) * 1.02)),
    }
    # at the bound, by the same independent figures (0.98 of it or beyond)
    at = {
        "decay": dec <= o.margin * 1.02,
        "disturbance": ratio >= o.dist_factor * 0.98,
        "final_err": float(np.max(tm["final_err_rad"])) >= o.max_final_err * 0.98,
        "tip_full": tm["tip_full_mm"] >= o.max_tip_mm * 0.98,
        "coupling_inertia": bool(np.any(cj >= np.asarray(b) * 0.98)),
    }
    lam = {k: v["lam"] for k, v in (r.groups or {}).items()}
    row = {
        "bound_rad": list(b),
        "f": r.f.tolist(),
        "status": r.status,
        "confirmed": bool(all(meets.values())),
        "violated": [k for k, v in meets.items() if not v],
        "noise": float(np.dot(o.weights, noise_std(p.models, r.f[2:], p.Q))),
        "coupling_inertia_rad": cj.tolist(),
        "worst_decay": dec,
        "dist_ratio": ratio,
        "final_err_rad": float(np.max(tm["final_err_rad"])),
        "tip_full_mm": tm["tip_full_mm"],
        "binding": sorted((k for k, v in at.items() if v), key=lambda k: -lam.get(k, 0.0)),
        "groups": r.groups,
    }
    return row


def plot_pareto(
    samples,
    ffrows,
    res: TuneResult,
    path,
    title: str,
    front=None,
    cfront=None,
    inertia=None,
):
    """Plot noise vs decay-rate margin and tip vs FF bandwidth.

    Noise vs margin: the NLP front (:func:`pareto_front`) over designs scaled around the
    tuned set (colour: disturbance peak ratio); tip vs FF bandwidth; with ``cfront``
    (:func:`coupling_front`) a third panel: noise vs the inertia-error coupling of link U
    and L (``inertia``: the tuned and the default set's coupling, rad).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_ax = 3 if cfront else 2
    fig, axes = plt.subplots(1, n_ax, figsize=(6 * n_ax, 5), constrained_layout=True)
    a1, a2 = axes[0], axes[1]
    if cfront:
        _plot_coupling_front(axes[2], cfront, res, inertia)
    ok = [s for s in samples if math.isfinite(s["noise"])]
    x = np.array([s["decay"] for s in ok])
    y = np.array([s["noise"] for s in ok])
    c = np.array([s["dist_ratio"] for s in ok])
    sc = a1.scatter(x, y, c=c, cmap="viridis", s=30)
    fig.colorbar(sc, ax=a1, label="disturbance peak / default's (linear)")
    fr = [r for r in (front or []) if r.get("confirmed")]
    if fr:
        a1.plot(
            [r["worst_decay"] for r in fr],
            [r["noise"] for r in fr],
            "r.-",
            ms=10,
            label="front: least noise per margin (NLP re-solves)",
        )
    a1.plot(
        [res.decay_vertices and min(res.decay_grid, res.decay_vertices)],
        [float(np.dot(res.problem.opts.weights, res.noise))],
        "k*",
        ms=16,
        label="tuned",
    )
    a1.axvline(res.problem.opts.margin, color="k", ls="--", lw=1, label="margin sigma_min")
    a1.axvline(0.0, color="r", ls=":", lw=1)
    a1.set_yscale("log")
    a1.set_xlabel("worst decay rate over K_c, J_a +-30 % (grid and vertices) [1/s]")
    a1.set_ylabel("torque-noise std, L + U [N m] (Lyapunov)")
    a1.legend(fontsize=8)
    a1.set_title("dots: FB/OB frequencies scaled around the tuned set")
    fx = [r["f_gFF"] for r in ffrows]
    a2.plot(fx, [r["tip_mm"] for r in ffrows], "b.-", label="tip deviation, f_gLFF = f_gUFF")
    a2.axhline(res.problem.opts.max_tip_mm, color="k", ls="--", lw=1, label="--max-tip-mm")
    a2.axvline(res.f[0], color="g", lw=1, label=f"tuned f_gLFF {res.f[0]:.2f} Hz")
    a2.set_xlabel("FF bandwidth f_gFF [Hz] (noise does not depend on it)")
    a2.set_ylabel("tip deviation from the line [mm] (FF loops alone, linear)")
    a2.set_yscale("log")
    a2.legend(fontsize=8)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_coupling_front(ax, cfront, res: TuneResult, inertia) -> None:
    """Noise against the inertia-error coupling per link; open markers: bound not met."""
    n_t = float(np.dot(res.problem.opts.weights, res.noise))
    for i, (link, col) in enumerate((("L", "tab:blue"), ("U", "tab:orange"))):
        for ok in (True, False):
            rr = [r for r in cfront if r["confirmed"] == ok]
            if not rr:
                continue
            ax.plot(
                [r["coupling_inertia_rad"][i] * 1e6 for r in rr],
                [r["noise"] for r in rr],
                "o" if ok else "x",
                color=col,
                mfc=col if ok else "none",
                ms=8,
                label=f"{link}: re-solve, bound " + ("met" if ok else "NOT met"),
            )
        for r in cfront:
            # dotted from the bound (tick) to the coupling reached; label: the bound
            x_b, x_r = r["bound_rad"][i] * 1e6, r["coupling_inertia_rad"][i] * 1e6
            ax.plot([x_b, x_r], [r["noise"]] * 2, ":", color=col, lw=0.8)
            ax.plot(x_b, r["noise"], "|", color=col, ms=10)
            ax.annotate(
                f"{x_b:.4g}", (x_b, r["noise"]), fontsize=7, color=col,
                xytext=(0, 6), textcoords="offset points", ha="center",
            )  # fmt: skip
        if inertia is not None:
            ax.plot(inertia[0][i] * 1e6, n_t, "*", color=col, ms=14, label=f"{link}: tuned")
            ax.axvline(
                inertia[1][i] * 1e6,
                color=col,
                ls="--",
                lw=1,
                label=f"{link}: default (noise off scale)",
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(
        f"coupling deviation, plant J_a +{res.problem.opts.inertia_error * 100:g} % [urad] "
        "(linear, dotted: to the bound)"
    )
    ax.set_ylabel("torque-noise std, L + U [N m] (Lyapunov)")
    ax.set_title("inertia-error coupling: least noise per bound")
    ax.legend(fontsize=7)


def full_loop_tracking(ps: ParameterSet, Ts: float = 125e-6) -> dict:
    """Coupling deviation [rad] of the *full* linearized sampled loop (FF block included).

    The real controller's step linearized at rest (:func:`~servoforge.design.mfc.analysis.
    closed_loop_matrix` and its Jacobian in the reference), driven by each link's own
    Sec. 3.5 reference alone: the other link's load-angle response is its coupling
    deviation (superposition). A confirmation of the tuned set, not a constraint of the NLP
    (whose tracking model is the FF loops alone): it catches the path from the reference
    into the feedback block through the observers' velocity estimates.
    """
    from .design import design_mfc
    from .simulation import spot_weld_command

    d = design_mfc(ps)
    A, Br, ctrl = full_loop(ps, d, Ts)
    out = {}
    for own, other, idx in (("U", "L", 2), ("L", "U", 6)):
        cmd = spot_weld_command(ps, links=own).theta - np.array(d.pose)
        x = np.zeros(A.shape[0])
        peak = 0.0
        for k in range(cmd.shape[0]):
            peak = max(peak, abs(x[idx]))
            x = A @ x + Br @ cmd[k]
        out[f"coupling_dev_{other}_rad"] = peak
    return out
