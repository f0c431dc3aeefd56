"""Model Following Control of the 2-link flexible-joint arm (thesis Secs. 3.3-3.4): the controller.

One controller, built from a design of :mod:`.design` (gains derived in :mod:`.gains`), the
feed-forward of :mod:`.feedforward` (Sec. 3.3: FF model, oscillation suppression, decoupling
compensation; see there) and the observers of :mod:`.observers`:


Feedback (Sec. 3.4)
    Per link a 5th-order **disturbance observer** (Eq. 3.64, gains Eq. 3.67) fed with the
    measured motor angle and the torque actually applied (after the limit), so its
    disturbance state cannot wind up. ``T_d`` is the load torque in
    ``J_a theta_a'' = K_c theta_s + T_d`` (positive along theta_a; the thesis subtracts its
    ``T_ad``, so the signs of Eqs. 3.68-3.91 flip accordingly).
    The **filtered FF coupling torque** (Eqs. 3.68-3.73; the filter is missing from the text)
    is the FF model's own coupling-and-gravity load torque passed through *the observer's own
    T_d -> T_d-hat transfer function*: a second copy of each observer runs on the FF model's
    motor angle and FF torque. It lags exactly like the real observer's estimate, which is
    what the thesis asks ("to adjust to the phase lags of the disturbance observers").
    **Coupling-aware estimate** (project's choice, ``dc_coupling_aware``): taken literally,
    Eqs. 3.68-3.69 leave in each link's ``T_ad-hat`` the other link's spring-torque deviation
    (it reaches the load through M), so each link's DC cancels the other's feedback: a
    positive loop of static gain ``r_LU r_UL``, unstable with this arm. The deviation is
    added back from the other link's observer (filtered by the same observer response) and the
    remaining ``(I - R) T_ext`` is solved for the external joint torques (the algebraic loop of
    Eqs. 3.62-3.63 again).
    The **PD loop** (Eqs. 3.76-3.79) acts on ``theta_mFF - theta_m`` (measured) and
    ``theta_mFF' - theta_m'-hat`` (the motor rate **from the observer**, not a difference of
    quantized angles). The **disturbance compensation** (Eqs. 3.80-3.91):
    ``T_DC1 = -T_ad-hat / N`` (Eq. 3.81 with ``T_ad'' = 0``, as the thesis) and
    ``T_DC2 = -J_T (N/K_c) K_VFB K_PFB T_ad-hat`` (Eq. 3.89 with ``T_ad-hat' = 0`` under the
    same assumption: from the observer's innovation it would feed the measured angle through
    with ~2e5 N m/rad, by backward difference one encoder count becomes ~8 N m).

Discrete form
    :func:`discrete_controller` bakes every parameter in (numbers only) and is a sampled-data
    design, not a numerical integration of the continuous form:

    - the **FF model** is a sampled replica of the plant: its torque is held over the tick
      (and delayed by a tick with ``delay=1``, like the plant's), and the model is advanced
      by an **exponential integrator** (:func:`ff_etd_matrices`): its linear part ``A_ff``
      (Eq. 3.30 at the design pose) exactly per link (:func:`ff_linear_part`), the links'
      linear coupling through it by its Taylor polynomial at the tick's start (derivatives
      exact along the model), the nonlinear remainder (``M(q)^-1``, ``C``, gravity against
      the frozen ratios, two load accelerations) evaluated once per tick at the tick's
      start and extrapolated linearly from the last tick's (second order, ETD
      Adams-Bashforth 2; the remainder of the last tick is kept in the state). One
      evaluation of the arm per tick instead of RK4's four (20 -> 6 sin/cos): on the Sec. 3.5
      move the FF angles stay within 2.1e-7 rad (motor) and 2.4e-9 rad (load) of the exact
      held-torque solution, 230 and 170 times below the encoder quantum
      (``tests/test_mfc_ff_integration.py``, with the convergence order);
    - the **observers** (and their FF copies and the coupling filters) are the **ZOH-exact
      discretization** of Eq. 3.64 (``scipy.linalg.expm`` at design time) with the gains
      placing the error poles at ``exp(-2 pi f_gOB Ts)`` (5-fold), the discrete counterpart
      of Eq. 3.67 (:func:`discrete_observer`). One RK4 step of the continuous observer, with
      its gains up to 1.4e9, was unstable in the sampled loop (a mode near 15,000 rad/s).

    - ``step_rel``/``init_rel``: the same step with every angle (states, measurement,
      reference) relative to an origin, for the C library: float32 holding absolute motor
      angles (~120 rad, spacing 7.6e-6 rad) put the single build's closed loop 9e-5 rad
      away from the double one; relative, 2e-6 rad. ``step`` is this form at origin 0.

    The torque limits are applied inside the step; the observers integrate the applied
    torque. With ``delay=1`` the torque output at tick k is applied during tick k+1 (one-tick
    computation delay) and the controller keeps it in its state. The difference to the
    continuous form on the nominal case is reported by ``servoforge check``
    (``mfc.discrete-vs-continuous``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ...models.arm import arm_functions
from .design import MFCDesign
from .feedforward import _ff_pieces
from .observers import _error_matrix, _observer_numeric, discrete_observer

__all__ = [
    "ff_etd_matrices",
    "ff_linear_part",
    "ContinuousController",
    "continuous_controller",
    "DiscreteController",
    "discrete_controller",
    "DIAG_NAMES",
    "N_CONT",
    "STATE_SLICES",
]

#: Controller state layout (continuous part): FF model (8, coupling order), observer L (5),
#: observer U (5), FF-copy observer L (5), FF-copy observer U (5), coupling-correction
#: filters L, U (5 each, the observers' own T_d -> T_d-hat response).
N_CONT = 38
_FF, _OBL, _OBU, _OFL, _OFU = slice(0, 8), slice(8, 13), slice(13, 18), slice(18, 23), slice(23, 28)
_CFL, _CFU = slice(28, 33), slice(33, 38)
#: The same layout by name: ``ff`` (FF model, ``[theta_mL, theta_mL', theta_aL, theta_aL',
#: theta_mU, ...]``), ``obs_L``/``obs_U`` (observers, ``[theta_m, theta_m', theta_a,
#: theta_a', u_d]``), ``ffobs_L``/``ffobs_U`` (their FF copies), ``corr_L``/``corr_U``
#: (coupling-correction filters).
STATE_SLICES: dict[str, slice] = {
    "ff": _FF,
    "obs_L": _OBL,
    "obs_U": _OBU,
    "ffobs_L": _OFL,
    "ffobs_U": _OFU,
    "corr_L": _CFL,
    "corr_U": _CFU,
}

DIAG_NAMES: list[str] = [
    "theta_aLFF",
    "theta_aUFF",
    "theta_mLFF",
    "theta_mUFF",
    "T_LLFF",
    "T_UUFF",
    "T_LCFF",
    "T_UCFF",
    "T_LFB",
    "T_UFB",
    "T_LDC",
    "T_UDC",
    "T_dL_hat",
    "T_dU_hat",
    "T_adL_hat",
    "T_adU_hat",
    "T_cmdL",
    "T_cmdU",
]


@dataclass(frozen=True)
class ContinuousController:
    """Continuous-time MFC (analysis form).

    Attributes
    ----------
    rhs
        ``mfc_rhs(x, theta_aref, theta_m, T_app) -> dx``: the controller ODE (38 states,
        :data:`N_CONT`) given the torque actually applied.
    output
        ``mfc_out(x, theta_aref, theta_m) -> (T_ref, diag)``: saturated torque and the
        diagnostics :data:`DIAG_NAMES`.
    design
        The design it was built from.
    """

    rhs: ca.Function
    output: ca.Function
    design: MFCDesign

    @property
    def n_state(self) -> int:
        """Number of controller states."""
        return N_CONT


def _corr_input(d: MFCDesign, x: ca.SX) -> ca.SX:
    """Coupling torque deviation reaching each load from the other link's spring.

    ``-(-r_ij K_cj (theta_sj-hat - theta_sj-hat_FF))``: from the other link's observer minus
    its FF copy (Eq. 3.70's ``J_a omega_ij theta_sj`` with the estimated twist).
    """
    obs = [(x[_OBL], x[_OFL]), (x[_OBU], x[_OFU])]
    out = []
    for i in (0, 1):
        j = 1 - i
        oj = d.links[j]
        xo_j, xs_j = obs[j]
        r_ij = d.r_LU if i == 0 else d.r_UL
        out.append(r_ij * oj.K_c * ((xo_j[0] / oj.N - xo_j[2]) - (xs_j[0] / oj.N - xs_j[2])))
    return ca.vertcat(*out)


def _t_ad(d: MFCDesign, x: ca.SX, y_corr: ca.SX) -> ca.SX:
    """``T_ad-hat`` of both links (Eqs. 3.68-3.69) from the observer states.

    ``T_d-hat - T_couFF_lpf`` per link, the filter being the observer's own ``T_d -> T_d-hat``
    response (the FF-copy observers). With ``d.dc_coupling_aware`` (default) it is made an
    estimate of the external joint torques: each link's ``T_d`` also contains the other
    link's spring-torque deviation through M (``-r_ij K_cj dtheta_sj``), added back here as
    ``y_corr`` (:func:`_corr_input` through the same observer response, so that it lags like
    the part of ``T_d-hat`` it cancels); what is left is ``d = (I - R) T_ext`` with
    ``R = [[0, r_LU], [r_UL, 0]]``, solved for ``T_ext`` (the same algebraic loop as
    Eqs. 3.62-3.63, factor ``1/(1 - r_LU r_UL)``).
    """
    out = []
    for i, ld in enumerate(d.links):
        xo, xs = (x[_OBL], x[_OFL]) if i == 0 else (x[_OBU], x[_OFU])
        out.append(ld.J_a * (xo[4] - xs[4]))
    t = ca.vertcat(*out)
    if d.dc_coupling_aware:
        t = t + y_corr
        t = ca.mtimes(ca.DM(np.linalg.inv([[1.0, -d.r_LU], [-d.r_UL, 1.0]])), t)
    return t


def _torques(
    d: MFCDesign, x: ca.SX, r: ca.SX, th: ca.SX, y_corr: ca.SX, org: tuple | None = None
) -> dict[str, ca.SX]:
    """All torques of the controller from its state and inputs (no observer innovation).

    Shared by the continuous and the discrete forms, which differ only in how the states
    advance and in the output matrix of the coupling-correction filters (``y_corr``).
    ``org``: ``(o, c)``, motor- and link-side origin of relative angle states and ``th``
    (:func:`discrete_controller`); the diagnostics stay absolute.
    """
    xf = x[_FF]
    ff = _ff_pieces(d, xf, r, None if org is None else org[1])
    t_ad = _t_ad(d, x, y_corr)
    obs = [x[_OBL], x[_OBU]]
    copies = [x[_OFL], x[_OFU]]
    T_fb, T_dc, T_dh = [], [], []
    for i, ld in enumerate(d.links):
        xo = obs[i]
        th_mff, dth_mff = xf[4 * i], xf[4 * i + 1]
        T_dh.append(ld.J_a * xo[4])
        # Eq. 3.76: PD on the motor angle (measured) and rate (observer estimate); the rate
        # reference is the FF model's, or (d.pd_rate_copy) the FF-copy observer's estimate
        # of it, which lags like xo[1]
        rate_ref = copies[i][1] if d.pd_rate_copy else dth_mff
        T_fb.append(ld.J_T * ld.K_VFB * (ld.K_PFB * (th_mff - th[i]) + (rate_ref - xo[1])))
        dc1 = -t_ad[i] / ld.N  # Eq. 3.81 (T_ad'' term zero, as the thesis)
        # Eq. 3.89 with T_ad-hat' = 0: the observer model holds the disturbance constant (the
        # thesis's own assumption for T_ad'' in Eq. 3.81). A derivative from the innovation
        # feeds theta_m through with ~2e5 N m/rad (unstable when sampled), a backward
        # difference turns one encoder count into ~8 N m.
        dc2 = -ld.J_T * ld.N / ld.K_c * ld.K_VFB * ld.K_PFB * t_ad[i]
        T_dc.append((dc1 + dc2) if d.disturbance_comp else ca.SX(0))
    T_fb, T_dc = ca.vertcat(*T_fb), ca.vertcat(*T_dc)
    T_cmd = ff["T_ff"] + T_fb + T_dc
    lim = ca.DM([d.L.T_max, d.U.T_max])
    if np.all(np.isfinite([d.L.T_max, d.U.T_max])):
        T_ref = ca.fmin(ca.fmax(T_cmd, -lim), lim)
    else:
        T_ref = T_cmd
    ang = ca.vertcat(xf[2], xf[6], xf[0], xf[4])
    if org is not None:
        ang = ang + ca.vertcat(org[1], org[0])
    diag = ca.vertcat(
        ang,
        ff["T_ii"],
        ff["T_c"],
        T_fb,
        T_dc,
        ca.vertcat(*T_dh),
        t_ad,
        T_cmd,
    )
    return {"ff": ff, "T_ref": T_ref, "T_cmd": T_cmd, "diag": diag, "t_ad": t_ad}


def continuous_controller(d: MFCDesign) -> ContinuousController:
    """Build the continuous-time controller Functions of a design (parameters baked in).

    Parameters
    ----------
    d
        The design (:func:`~.design.design_mfc`).

    Returns
    -------
    ContinuousController
        The controller ODE ``rhs`` (given the applied torque) and its ``output`` (saturated
        torque references and diagnostics).
    """
    x = ca.SX.sym("x", N_CONT)
    r = ca.SX.sym("theta_aref", 2)
    th = ca.SX.sym("theta_m", 2)
    T_app = ca.SX.sym("T_app", 2)
    xf = x[_FF]
    ff = _ff_pieces(d, xf, r)
    obs = [(x[_OBL], x[_OFL]), (x[_OBU], x[_OFU])]
    dobs = []
    for i, ld in enumerate(d.links):
        A_o, B_o = _observer_numeric(ld)
        l = ca.DM(list(ld.l))
        xo, xs = obs[i]
        dxo = ca.mtimes(ca.DM(A_o), xo) + ca.DM(B_o) * T_app[i] / ld.J_m + l * (th[i] - xo[0])
        dxs = (
            ca.mtimes(ca.DM(A_o), xs)
            + ca.DM(B_o) * ff["T_ff"][i] / ld.J_m
            + l * (xf[4 * i] - xs[0])
        )
        dobs.append((dxo, dxs))
    # coupling-correction filters: z' = A_e z + e5 u, y = -e5' A_e z  (= the observer's
    # T_d -> T_d-hat transfer function, see _error_filter)
    u_c = _corr_input(d, x)
    dzs, ys = [], []
    for i, ld in enumerate(d.links):
        A_e = _error_matrix(ld)
        z = x[(_CFL, _CFU)[i]]
        dzs.append(ca.mtimes(ca.DM(A_e), z) + ca.DM(np.eye(5)[4]) * u_c[i])
        ys.append(-ca.mtimes(ca.DM(A_e[4:5, :]), z))
    y_corr = ca.vertcat(*ys)
    dx = ca.vertcat(ff["dx"], dobs[0][0], dobs[1][0], dobs[0][1], dobs[1][1], *dzs)
    tq = _torques(d, x, r, th, y_corr)
    rhs = ca.Function(
        "mfc_rhs", [x, r, th, T_app], [dx], ["x", "theta_aref", "theta_m", "T_app"], ["dx"]
    )
    out = ca.Function(
        "mfc_out",
        [x, r, th],
        [tq["T_ref"], tq["diag"]],
        ["x", "theta_aref", "theta_m"],
        ["T_ref", "diag"],
    )
    return ContinuousController(rhs, out, d)


def _step_functions(
    outs: list[ca.SX], s: ca.SX, r: ca.SX, th: ca.SX, o: ca.SX, c: ca.SX, c_of_o: ca.SX
) -> tuple[ca.Function, ca.Function]:
    """Build ``mfc_step`` (absolute angles) and ``mfc_step_rel`` (relative to an origin).

    ``outs``: the step's outputs in the state ``s``, the reference ``r``, the measured angles
    ``th``, the motor-side origin ``o`` and the link-side origin ``c`` (``c_of_o``: the one
    of ``o``). Shared by the 2-link and the n-joint controller.
    """
    n = o.numel()
    abs_outs = ca.substitute(outs, [o, c], [ca.DM.zeros(n), ca.DM.zeros(n)])
    rel_outs = ca.substitute(outs, [c], [c_of_o])
    names_out = ["next_state", "T_ref", "diag"]
    step = ca.Function(
        "mfc_step", [s, r, th], abs_outs, ["state", "theta_aref", "theta_m"], names_out
    )
    step_rel = ca.Function(
        "mfc_step_rel",
        [s, r, th, o],
        rel_outs,
        ["state", "dtheta_aref", "dtheta_m", "origin"],
        names_out,
    )
    return step, step_rel


def _init_functions(
    rest: Callable[..., tuple[ca.SX, ca.SX]],
    ff: slice,
    nl_of: ca.Function,
    o: ca.SX,
    c_of_o: ca.SX,
    delay: bool,
) -> tuple[ca.Function, ca.Function]:
    """Build ``mfc_init(theta_m)`` and ``mfc_init_rel(origin)``: the state at rest.

    ``rest(theta_m, c=None) -> (x, T_hold)`` is the rest state (:func:`_rest_state` or the
    n-joint one), ``ff`` the FF model's slice of it, ``nl_of(x_ff, c)`` the FF model's
    remainder; ``o`` the motor-side origin and ``c_of_o`` its link-side angles. Shared by the
    2-link and the n-joint controller.
    """
    n = o.numel()
    th0 = ca.SX.sym("theta_m", n)
    x0, T_hold = rest(th0)
    nl0 = nl_of(x0[ff], ca.DM.zeros(n))
    s0 = ca.vertcat(x0, T_hold, T_hold, nl0) if delay else ca.vertcat(x0, nl0)
    init = ca.Function("mfc_init", [th0], [s0], ["theta_m"], ["state"])
    # relative form: at rest at the origin itself (dtheta_m = 0)
    x0r, T_hold_r = rest(ca.DM.zeros(n), c=c_of_o)
    nl0r = nl_of(x0r[ff], c_of_o)
    s0r = ca.vertcat(x0r, T_hold_r, T_hold_r, nl0r) if delay else ca.vertcat(x0r, nl0r)
    init_rel = ca.Function("mfc_init_rel", [o], [s0r], ["origin"], ["state"])
    return init, init_rel


def _rest_state(
    d: MFCDesign, th_m: ca.SX, iters: int = 12, c: ca.SX | None = None
) -> tuple[ca.SX, ca.SX]:
    """Return the controller state at rest at measured motor angles and the holding torque.

    The rest state gives a bumpless start.

    The FF model rests where its springs carry gravity, ``K_c theta_s = G(theta_a)``
    (``W (tau - G) = 0``), with ``theta_m = N (theta_a + theta_s)``: solved for ``theta_a`` by
    fixed-point iteration (contraction factor ``|dG/dtheta| / K_c`` ~ 0.1 here). With ``c``
    (link-side origin) ``th_m`` and the returned angles are relative to ``(N c, c)``.
    """
    p = ca.DM(list(d.p_arm))
    Gf = arm_functions()["G"]

    def G_at(q):
        return Gf(q if c is None else q + c, p)

    q = ca.vertcat(th_m[0] / d.L.N, th_m[1] / d.U.N)
    for _ in range(iters):
        G = G_at(q)
        q = ca.vertcat(th_m[0] / d.L.N - G[0] / d.L.K_c, th_m[1] / d.U.N - G[1] / d.U.K_c)
    G = G_at(q)
    xs = []
    ff = ca.SX.zeros(8)
    for i, ld in enumerate(d.links):
        th_s = G[i] / ld.K_c
        ff[4 * i] = th_m[i]
        ff[4 * i + 2] = q[i]
        xs.append(ca.vertcat(th_m[i], 0, q[i], 0, -ld.K_c * th_s / ld.J_a))
    T_hold = ca.vertcat(G[0] / d.L.N, G[1] / d.U.N)
    return ca.vertcat(ff, xs[0], xs[1], xs[0], xs[1], ca.DM.zeros(10)), T_hold


@dataclass(frozen=True)
class DiscreteController:
    """Discrete-time MFC at the servo period.

    Attributes
    ----------
    step
        ``mfc_step(state, theta_aref[2], theta_m[2]) -> (next_state, T_ref[2], diag)``.
    init
        ``mfc_init(theta_m[2]) -> state``: the FF model and observers at rest at the
        measured angles (bumpless).
    n_state
        State length (40: :data:`N_CONT` + the FF model's nonlinear load accelerations of the
        last tick, 2, at the end; 44 with ``delay=1``: plus the torque applied during the
        tick and the FF model's torque, 2 each, before them).
    diag_names
        Names of ``diag``'s entries.
    Ts
        Servo period [s].
    delay
        Computation delay modelled, in ticks (0 or 1).
    design
        The design.
    continuous
        The continuous form it discretizes.
    step_rel, init_rel
        The same controller with its angle states relative to an origin (for the C
        library's single precision): ``mfc_step_rel(state, dtheta_aref, dtheta_m, origin)``
        with ``dtheta_m = theta_m - origin`` [rad, motor side] and ``dtheta_aref =
        theta_aref - origin / N`` [rad, link side], and ``mfc_init_rel(origin)`` at rest
        there. Its state holds ``theta_m - o``, ``theta_a - o/N`` where the absolute
        one holds ``theta_m``, ``theta_a``; ``diag`` is absolute in both.
    """

    step: ca.Function
    init: ca.Function
    n_state: int
    diag_names: list[str]
    Ts: float
    delay: int
    design: MFCDesign
    continuous: ContinuousController
    step_rel: ca.Function | None = None
    init_rel: ca.Function | None = None

    @property
    def unsat_torque_diag(self) -> tuple[str, str]:
        """Names of the ``diag`` entries holding the torque command before its limit.

        The limit is ``[drive_*] T_max`` (L, U): ``T_ref = clamp(T_cmd)``, so ``|T_cmd| > T_max`` is
        the controller's own saturation (the C library's ``SF_ST_SAT_L/U`` come from them).
        """
        return ("T_cmdL", "T_cmdU")

    @cached_property
    def T_hold(self) -> ca.Function:
        """``mfc_hold(theta_m) -> T`` holding torque at rest (for the plant's first tick)."""
        th = ca.SX.sym("theta_m", 2)
        return ca.Function("mfc_hold", [th], [_rest_state(self.design, th)[1]])


def ff_etd_matrices(A: np.ndarray, h: float, *, quadratic: bool = False) -> tuple[np.ndarray, ...]:
    """Compute the exponential-integrator matrices of ``A`` over one step ``h``.

    ``Psi = int_0^h e^{A s} ds`` and ``Psi2 = int_0^h e^{A (h - s)} (s/h) ds`` (one
    ``expm`` of the block matrix ``[[A, I, 0], [0, 0, I], [0, 0, 0]] h``); with
    ``quadratic`` also ``Psi3 = int_0^h e^{A (h - s)} (s/h)^2 / 2 ds`` (one block more).

    With them one tick of ``x' = A x + u(t)`` is ``x + Psi (A x + u_k) + Psi2 (u_k -
    u_{k-1})`` for ``u`` linear in time through ``u_{k-1}, u_k`` (exact for a constant ``u``):
    the FF model's step with ``u = B T + n(x)``; an input known by its Taylor polynomial
    ``u_k + s u' + s^2/2 u''`` adds ``Psi2 h u' + Psi3 h^2 u''``.
    """
    from scipy.linalg import expm

    n = A.shape[0]
    b = 4 if quadratic else 3
    M = np.zeros((b * n, b * n))
    M[:n, :n] = A
    for k in range(1, b):
        M[(k - 1) * n : k * n, k * n : (k + 1) * n] = np.eye(n)
    E = expm(M * h)
    out = (E[:n, n : 2 * n], E[:n, 2 * n : 3 * n] / h)
    return (*out, E[:n, 3 * n :] / h**2) if quadratic else out


#: Rows of the FF model's state where its nonlinear remainder enters (the load accelerations).
_FF_NL_ROWS = [3, 7]


def ff_linear_part(d: MFCDesign) -> np.ndarray:
    """Return the linear part the FF model's exponential integrator takes exactly.

    It is ``A_ff``'s
    per-link blocks (each link's motor, spring and load at the design pose, Eq. 3.30).

    The links' linear coupling through the mass matrix (``A_ff``'s off-block entries, on
    the load rows only) is integrated as an input by its Taylor polynomial at the tick's
    start instead (:func:`discrete_controller`): ``Psi``, ``Psi2`` and ``Psi3`` are then
    block diagonal, 2 x (16 + 4 + 4) coefficients instead of the full ``A_ff``'s 64 + 16.
    """
    A = np.array(d.A_ff, dtype=float)
    A[:4, 4:] = 0.0
    A[4:, :4] = 0.0
    return A


def _ff_remainder(d: MFCDesign, fx: ca.SX, xf: ca.SX) -> ca.SX:
    """Return the FF model's nonlinear remainder on its load rows.

    The remainder is ``(f - A_ff x - B_ff T)``, ``fx``
    being ``f`` at ``(xf, T)`` (``B_ff`` has no load rows: it drops out).
    """
    if np.any(np.asarray(d.B_ff)[_FF_NL_ROWS] != 0):
        raise ValueError("the FF model's torque must act on its motor rows only")
    lin = ca.mtimes(ca.DM(np.asarray(d.A_ff)[_FF_NL_ROWS]), xf)
    return fx[_FF_NL_ROWS] - lin


def discrete_controller(d: MFCDesign, Ts: float = 125e-6, *, delay: int = 0) -> DiscreteController:
    """Build the controller as one discrete step Function (sampled-data form, see the module doc).

    Parameters
    ----------
    d
        The design.
    Ts
        Servo period [s] (Table 2.1: 125 us).
    delay
        0: the torque computed from this tick's measurement is applied during this tick.
        1: it is applied during the next tick (one-tick computation delay); the observers then
        integrate the torque actually on the motor (stored in the state).

    Returns
    -------
    DiscreteController
        The ``init`` and ``step`` Functions at the period ``Ts`` (absolute and, as ``init_rel``
        and ``step_rel``, relative angles) and the state layout.
    """
    if not (math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a positive number of seconds, got {Ts!r}")
    if delay not in (0, 1):
        raise ValueError(f"delay must be 0 or 1 tick, got {delay!r}")
    cc = continuous_controller(d)
    n = N_CONT + 4 * delay + 2
    s = ca.SX.sym("state", n)
    r = ca.SX.sym("theta_aref", 2)
    th = ca.SX.sym("theta_m", 2)
    xc = s[:N_CONT]
    obs_d = [discrete_observer(ld, Ts) for ld in d.links]
    # coupling-correction filters, discrete: the sampled observer's own T_d -> T_d-hat response
    # z+ = A_ed z + e5 u, y = -e5' (A_ed - I) z, A_ed = Phi - L_d C
    A_ed = [Phi - np.outer(Ld, np.eye(5)[0]) for Phi, _, Ld in obs_d]
    y_corr = ca.vertcat(
        *[-ca.mtimes(ca.DM((A_ed[i] - np.eye(5))[4:5, :]), xc[(_CFL, _CFU)[i]]) for i in (0, 1)]
    )
    # Relative angle states: all angles in the state, theta_m and theta_aref are taken
    # relative to an origin o (motor side, the C library's encoder origin) and c = o/N (link
    # side). The
    # dynamics are translation invariant (springs see theta_m/N - theta_a; only gravity,
    # M and Cdq need absolute load angles, q = c + theta_a,rel), so the single build never
    # holds or adds a large absolute motor angle (~120 rad, float32 spacing 7.6e-6 rad) in
    # its integrating states. At o = 0 this is the absolute form, operation for operation.
    o = ca.SX.sym("origin", 2)
    c = ca.SX.sym("c", 2)
    tq = _torques(d, xc, r, th, y_corr, org=(o, c))
    T_new, diag = tq["T_ref"], tq["diag"]
    T_ff_new = tq["ff"]["T_ff"]
    T_on = s[N_CONT : N_CONT + 2] if delay else T_new
    T_ff_on = s[N_CONT + 2 : N_CONT + 4] if delay else T_ff_new
    nl_prev = s[n - 2 :]
    # FF model: a sampled replica of the plant: its torque is held over the tick (and delayed
    # like the plant's with delay=1); exponential integrator, see the module docstring. The
    # vector field at the tick's start is the one the FF torques are computed from (the same
    # M(q), C, G: shared subexpressions)
    xf = xc[_FF]
    fx = ca.substitute(tq["ff"]["f_T"], tq["ff"]["T_sym"], T_ff_on)
    nl = _ff_remainder(d, fx, xf)
    # the per-link blocks exactly; the links' coupling n_c = A_c x (A_c: A_ff's off-block
    # entries, load rows, angle columns) by its Taylor polynomial at the tick's start,
    # n_c' = A_c x' and n_c'' = A_c x'' exact along the model (x' = fx; the angles' second
    # derivatives are fx's rate rows); the nonlinear remainder by AB2 as before
    A_b = ff_linear_part(d)
    A_c = (np.asarray(d.A_ff) - A_b)[_FF_NL_ROWS]
    ang, rate = [0, 2, 4, 6], [1, 3, 5, 7]
    if np.any(A_c[:, rate]):
        raise ValueError("the FF model's links must couple through their angles only")
    Psi, Psi2, Psi3 = ff_etd_matrices(A_b, Ts, quadratic=True)
    Psi, Psi2, Psi3 = (
        ca.sparsify(ca.DM(v)) for v in (Psi, Psi2[:, _FF_NL_ROWS], Psi3[:, _FF_NL_ROWS])
    )
    dn_c = ca.mtimes(ca.sparsify(ca.DM(Ts * A_c[:, ang])), fx[ang])  # Ts n_c'
    ddn_c = ca.mtimes(ca.sparsify(ca.DM(Ts**2 * A_c[:, ang])), fx[rate])  # Ts^2 n_c''
    xf_next = (
        xf + ca.mtimes(Psi, fx) + ca.mtimes(Psi2, nl - nl_prev + dn_c) + ca.mtimes(Psi3, ddn_c)
    )
    T_ff = T_ff_on
    parts = [xf_next, None, None, None, None]
    for i, ld in enumerate(d.links):
        Phi, Gam, Ld = (ca.DM(v) for v in obs_d[i])
        xo = xc[(_OBL, _OBU)[i]]
        xs = xc[(_OFL, _OFU)[i]]
        parts[1 + i] = ca.mtimes(Phi, xo) + Gam * T_on[i] / ld.J_m + Ld * (th[i] - xo[0])
        parts[3 + i] = ca.mtimes(Phi, xs) + Gam * T_ff[i] / ld.J_m + Ld * (xf[4 * i] - xs[0])
    u_c = _corr_input(d, xc)
    for i in (0, 1):
        parts.append(ca.mtimes(ca.DM(A_ed[i]), xc[(_CFL, _CFU)[i]]) + ca.DM(np.eye(5)[4]) * u_c[i])
    x_next = ca.vertcat(*parts)
    s_next = ca.vertcat(x_next, T_new, T_ff_new, nl) if delay else ca.vertcat(x_next, nl)
    outs = [s_next, T_new, diag]
    c_of_o = ca.vertcat(o[0] / d.L.N, o[1] / d.U.N)
    step, step_rel = _step_functions(outs, s, r, th, o, c, c_of_o)
    # the remainder at the rest state (torque-free: B_ff drops out), absolute and relative
    xz = ca.SX.sym("xf", 8)
    f0 = ca.substitute(tq["ff"]["f_T"], ca.vertcat(xf, tq["ff"]["T_sym"]), ca.vertcat(xz, 0, 0))
    nl_of = ca.Function("ff_nl", [xz, c], [_ff_remainder(d, f0, xz)])
    init, init_rel = _init_functions(
        lambda th_m, c=None: _rest_state(d, th_m, c=c), _FF, nl_of, o, c_of_o, delay
    )
    return DiscreteController(
        step, init, n, list(DIAG_NAMES), float(Ts), delay, d, cc, step_rel, init_rel
    )
