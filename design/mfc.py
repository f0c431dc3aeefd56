"""Model Following Control of the 2-link flexible-joint arm (thesis Secs. 3.3-3.4).

One controller, built from the models and the derived gains of :mod:`.mfc_gains`:

Feed-forward (Sec. 3.3)
    The **FF model** (``inertia="M"``, default) is the nominal arm of Eq. 3.26 at the FF state
    driven through the two springs and motors of :mod:`servoforge.models.joint`:
    ``theta_a'' = M(theta_aFF)^-1 (K_c theta_s - C theta_aFF' - G(theta_aFF))`` (the mass
    matrix follows the FF pose and the Coriolis/centripetal terms are kept; with a frozen
    mass matrix and no Coriolis the plant left the model by mrad in the Sec. 3.5 move). With
    ``inertia="preset"`` it is Eq. 3.30 with the given J_a and the ratios frozen at
    ``MFCDesign.pose``, plus ``a_g = W G(theta_aFF)`` (Eq. 3.41), as the thesis writes it.
    The oscillation-suppression torques (Eqs. 3.38-3.39, dots restored: ``K_V [K_P
    (theta_ref - theta_a) - theta_a'] - K_a2 theta_a'' - K_a3 theta_a'''``) use the FF load
    angle's derivatives **from the model's states** (Eqs. 3.40-3.45): ``theta_a''`` is the
    model's load row, ``theta_a'''`` its exact time derivative along the model (``theta_s'``
    from the model's own rates, no backward difference; the gravity term's derivative
    **taken exactly**, where the thesis sets it to zero).
    The **decoupling compensation** (Eqs. 3.49-3.63) is derived from its definition, not from
    the garbled Eqs. 3.62-3.63: with ``T_i = T_iiFF + T_iCFF`` each FF load angle must obey the
    isolated-link equation ``theta_ai'''' = -omega_mi theta_ai'' + omega_ai/(J_mi N_i)
    T_iiFF`` (so that with Eq. 3.48's gains Eq. 3.49 holds with self-states only).
    ``theta_ai''''`` of the FF model is computed symbolically (Lie derivatives, gravity
    included); the two conditions are affine in ``(T_LCFF, T_UCFF)`` and are solved (the 2x2
    solve is the algebraic loop behind 3.62-3.63's prefactor
    ``omega_LL omega_UU / (omega_LL omega_UU - omega_LU omega_UL)``). Without compensation
    (``compensation=False``) ``T_iCFF`` is the FF model's static gravity torque ``G_i/N_i``.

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
      by **one classical RK4 step** per tick (it is nonlinear; its fastest eigenvalue,
      ``-2 pi 19`` rad/s, gives ``|lambda Ts| = 0.015``);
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
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ..models.arm import arm_functions, arm_vector
from ..models.coupling import coupling_model
from ..models.errors import ParameterError
from ..models.integrate import rk4
from ..models.paramset import ParameterSet
from .mfc_gains import (
    fb_gain_function,
    ff_gain_function,
    observer_gain_function,
    observer_matrices,
    total_inertia,
)

__all__ = [
    "DEFAULT_POSE",
    "LinkDesign",
    "MFCDesign",
    "design_mfc",
    "MFC_SECTIONS",
    "DRIVE_SECTIONS",
    "require_sections",
    "ContinuousController",
    "continuous_controller",
    "DiscreteController",
    "discrete_controller",
    "DIAG_NAMES",
    "N_CONT",
    "STATE_SLICES",
    "discrete_observer",
    "compensation_loop_matrix",
    "ff_model_function",
    "ff_open_loop_function",
]

#: Start pose of the spot-welding move of Sec. 3.5 [rad]: link L at 1.0 rad, link U at
#: -2.0 rad relative to it (tip at X = 0.421 m, Y = -0.236 m, the gun pointing down and
#: forward). The FF model's mass-matrix ratios are frozen here. The pose matters: the
#: inertial coupling ``r_LU r_UL`` is 0.32 here, 0.86 with link U near stretched
#: (theta_aU = -0.5), where the +20 % spring error of Sec. 3.5 is no longer stable with the
#: disturbance compensation (see ``servoforge design --robustness``).
DEFAULT_POSE: tuple[float, float] = (1.0, -2.0)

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
class LinkDesign:
    """Nominal link data and every gain of one link (SI units).

    Attributes
    ----------
    J_m, K_c, N, J_a
        Motor inertia [kg m^2], spring [N m/rad], ratio [-], load inertia used [kg m^2].
    J_T
        ``J_m + J_a/N^2`` [kg m^2] (motor side).
    omega_a, omega_m
        ``K_c/J_a`` and ``K_c/(J_m N^2) + K_c/J_a`` [rad^2/s^2] (squared anti-resonance and
        resonance, Eq. 3.37; erratum 7's omega_an, omega_mn).
    f_gFF, K_PFF, K_VFF, K_a2FF, K_a3FF
        FF design frequency [Hz] and the Eq. 3.48 gains: K_PFF [1/s], K_VFF [1/s],
        K_a2FF [-], K_a3FF [s], so that ``N J_T {K_V [K_P e - theta_a'] - K_a2 theta_a'' -
        K_a3 theta_a'''}`` is a motor torque [N m].
    f_gFB, K_PFB, K_VFB
        FB design frequency [Hz], Eq. 3.78-3.79 gains [1/s].
    f_gOB, l
        Observer frequency [Hz] and the five gains of Eq. 3.67 (state rates per rad of
        motor-angle error: 1/s, 1/s^2, 1/s^3, 1/s^4, 1/s^5 in the respective state units).
    T_max
        Torque limit [N m] (inf: none).
    """

    J_m: float
    K_c: float
    N: float
    J_a: float
    J_T: float
    omega_a: float
    omega_m: float
    f_gFF: float
    K_PFF: float
    K_VFF: float
    K_a2FF: float
    K_a3FF: float
    f_gFB: float
    K_PFB: float
    K_VFB: float
    f_gOB: float
    l: tuple[float, float, float, float, float]
    T_max: float


@dataclass(frozen=True)
class MFCDesign:
    """Everything the MFC controller needs, derived from a parameter set.

    Attributes
    ----------
    name
        Parameter set name.
    inertia
        ``"M"`` (load inertias from the arm's mass matrix at ``pose``) or ``"preset"``
        (the joints' J_a, e.g. Table 3.3's).
    pose
        ``(theta_aL, theta_aU)`` [rad] where the FF model's ratios are frozen.
    L, U
        :class:`LinkDesign` of each link.
    r_LU, r_UL
        ``M_LU/M_UU`` and ``M_UL/M_LL`` at the pose [-].
    omega_LL, omega_LU, omega_UU, omega_UL
        The FF model's coupling coefficients under Eq. 3.41 [1/s^2].
    p_arm
        Nominal arm vector (gravity of the FF model).
    A_ff, B_ff
        The FF model's linear part (8x8, 8x2), Eq. 3.30.
    compensation, disturbance_comp
        Whether ``T_refCFF`` (decoupling, incl. gravity) is on (else: static gravity holding
        torque ``G_i(theta_aFF)/N_i`` only), and whether ``T_refDC`` is applied.
    dc_coupling_aware
        True (default, the project's choice): each link's ``T_ad-hat`` adds back
        ``r_ij K_cj (theta_sj-hat - theta_sj-hat_FF)``, the deviation of the other link's
        spring torque that reaches this load through M (the other observer estimates it),
        so the disturbance compensation does not act on the other link's feedback. False:
        Eqs. 3.68-3.69 literally; then each link's DC cancels the other's spring-torque
        deviations, a positive loop of static gain ``r_LU r_UL`` (0.86 at the default pose),
        which is unstable with this arm (``servoforge check``, ``mfc.dc-thesis-literal``).
    ff_nonlinear
        True (with ``inertia="M"``): the FF model's load side is the nominal arm of Eq. 3.26
        at the FF state, ``M(theta_aFF)^-1 (K_c theta_s - C theta_aFF' - G(theta_aFF))``
        (the project's choice: the ratios follow the pose and the Coriolis/centripetal terms,
        ~0.5 N m in the Sec. 3.5 move, are modelled). False (``inertia="preset"``): Eq. 3.30
        with ratios and J_a frozen at ``pose`` plus gravity, as Eqs. 3.41-3.43 write it.
        The gains always use the J_a at ``pose``.
    """

    name: str
    inertia: str
    pose: tuple[float, float]
    L: LinkDesign
    U: LinkDesign
    r_LU: float
    r_UL: float
    omega_LL: float
    omega_LU: float
    omega_UU: float
    omega_UL: float
    p_arm: tuple[float, ...]
    A_ff: np.ndarray = field(repr=False)
    B_ff: np.ndarray = field(repr=False)
    compensation: bool = True
    disturbance_comp: bool = True
    dc_coupling_aware: bool = True
    ff_nonlinear: bool = True

    @property
    def links(self) -> tuple[LinkDesign, LinkDesign]:
        """``(L, U)``."""
        return self.L, self.U

    @property
    def loop_prefactor(self) -> float:
        """``omega_LL omega_UU / (omega_LL omega_UU - omega_LU omega_UL)`` (Eqs. 3.62-3.63)."""
        a = self.omega_LL * self.omega_UU
        return a / (a - self.omega_LU * self.omega_UL)

    def to_json(self) -> dict:
        """Every gain and coefficient as plain numbers (SI)."""
        out = {
            "name": self.name,
            "inertia": self.inertia,
            "pose_rad": list(self.pose),
            "r_LU": self.r_LU,
            "r_UL": self.r_UL,
            "omega_LL_1_per_s2": self.omega_LL,
            "omega_LU_1_per_s2": self.omega_LU,
            "omega_UU_1_per_s2": self.omega_UU,
            "omega_UL_1_per_s2": self.omega_UL,
            "loop_prefactor": self.loop_prefactor,
            "compensation": self.compensation,
            "disturbance_comp": self.disturbance_comp,
            "dc_coupling_aware": self.dc_coupling_aware,
            "ff_nonlinear": self.ff_nonlinear,
        }
        for name, ld in (("L", self.L), ("U", self.U)):
            d = {k: getattr(ld, k) for k in LinkDesign.__dataclass_fields__}
            d["l"] = list(ld.l)
            out[name] = d
        return out


#: Sections the MFC design reads; ``[drive_L]``/``[drive_U]`` (torque limits, encoder) are
#: optional for the design and needed by the Sec. 3.5 simulations (:data:`DRIVE_SECTIONS`).
MFC_SECTIONS: tuple[str, ...] = ("arm", "joint_L", "joint_U", "gains")
DRIVE_SECTIONS: tuple[str, ...] = ("drive_L", "drive_U")

_SECTION_HINTS = {
    "arm": "masses, lengths, centres of mass and inertias of Table 3.3",
    "joint_L": "J_m, J_a, K_c, N of link L (Table 3.3)",
    "joint_U": "J_m, J_a, K_c, N of link U (Table 3.3)",
    "gains": "f_gLFF, f_gUFF, f_gLFB, f_gUFB, f_gLOB, f_gUOB (Table 3.4)",
    "drive_L": "T_max and counts_per_rev of link L's motor",
    "drive_U": "T_max and counts_per_rev of link U's motor",
}


def require_sections(ps: ParameterSet, names: tuple[str, ...], *, purpose: str) -> None:
    """Raise one located :class:`ParameterError` naming every section of ``names`` ``ps`` lacks.

    Parameters
    ----------
    ps
        The parameter set.
    names
        Section names needed.
    purpose
        What needs them, for the message (``"servoforge simulate mfc"``).
    """
    missing = [n for n in names if n not in ps]
    if not missing:
        return
    what = "; ".join(
        f"[{n}]: {_SECTION_HINTS.get(n, 'servoforge presets --fields')}" for n in missing
    )
    raise ParameterError(
        f"{purpose} needs the section(s) {', '.join(f'[{n}]' for n in missing)}, which this "
        "parameter set lacks",
        path=ps.path or ps.name,
        field=", ".join(missing),
        hint=f"{what}; it has: {', '.join(ps) or 'no section'}; "
        "'servoforge presets thesis-2link --export FILE' writes a complete set",
    )


def _link_design(j, J_a: float, g, link: str, T_max: float) -> LinkDesign:
    f_ff, f_fb, f_ob = (getattr(g, f"f_g{link}{k}") for k in ("FF", "FB", "OB"))
    K_PFF, K_VFF, K_a2, K_a3 = (
        float(v) for v in ff_gain_function()(j.J_m, j.K_c, j.N, J_a, 2 * math.pi * f_ff)
    )
    K_PFB, K_VFB = (float(v) for v in fb_gain_function()(2 * math.pi * f_fb))
    l = np.array(observer_gain_function()(j.J_m, j.K_c, j.N, J_a, 2 * math.pi * f_ob)).ravel()
    w_a = j.K_c / J_a
    return LinkDesign(
        J_m=j.J_m,
        K_c=j.K_c,
        N=j.N,
        J_a=J_a,
        J_T=float(total_inertia(j.J_m, j.N, J_a)),
        omega_a=w_a,
        omega_m=j.K_c / (j.J_m * j.N**2) + w_a,
        f_gFF=f_ff,
        K_PFF=K_PFF,
        K_VFF=K_VFF,
        K_a2FF=K_a2,
        K_a3FF=K_a3,
        f_gFB=f_fb,
        K_PFB=K_PFB,
        K_VFB=K_VFB,
        f_gOB=f_ob,
        l=tuple(float(v) for v in l),
        T_max=T_max,
    )


def design_mfc(
    ps: ParameterSet,
    *,
    inertia: str = "M",
    pose: tuple[float, float] = DEFAULT_POSE,
    compensation: bool = True,
    disturbance_comp: bool = True,
    dc_coupling_aware: bool = True,
) -> MFCDesign:
    """Derive the MFC design of a parameter set.

    Parameters
    ----------
    ps
        Needs ``[arm]``, ``[joint_L]``, ``[joint_U]``, ``[gains]``; ``[drive_L]``,
        ``[drive_U]`` give the torque limits (absent: no limit).
    inertia
        ``"M"`` (default; load inertias from the mass matrix at ``pose``, consistent with
        the plant built from masses) or ``"preset"`` (the joints' J_a; Table 3.3's values
        differ a lot, erratum 8).
    pose
        ``(theta_aL, theta_aU)`` [rad] of the FF model's frozen mass-matrix ratios.
    compensation
        False: no decoupling compensation (``T_refCFF`` replaced by the static gravity
        holding torque of the FF model), for the uncompensated case of Sec. 3.5.
    disturbance_comp
        False: the observers run but ``T_refDC`` is not applied.
    dc_coupling_aware
        See :class:`MFCDesign`.

    Raises
    ------
    ParameterError
        If ``[arm]``, ``[joint_L]``, ``[joint_U]`` or ``[gains]`` is missing
        (:func:`require_sections`).
    """
    require_sections(ps, MFC_SECTIONS, purpose="the MFC design")
    cm = coupling_model(ps, pose, inertia=inertia)
    g = ps.gains
    lims = []
    for link in ("L", "U"):
        d = ps.get(f"drive_{link}")
        lims.append(math.inf if d is None else float(d.T_max))
    L = _link_design(ps.joint("L"), cm.J_aL, g, "L", lims[0])
    U = _link_design(ps.joint("U"), cm.J_aU, g, "U", lims[1])
    return MFCDesign(
        name=ps.name,
        inertia=inertia,
        pose=(float(pose[0]), float(pose[1])),
        L=L,
        U=U,
        r_LU=cm.r_LU,
        r_UL=cm.r_UL,
        omega_LL=L.K_c / L.J_a,
        omega_LU=U.K_c / L.J_a * cm.r_LU,
        omega_UU=U.K_c / U.J_a,
        omega_UL=L.K_c / U.J_a * cm.r_UL,
        p_arm=tuple(float(v) for v in arm_vector(ps.arm)),
        A_ff=cm.A,
        B_ff=cm.B,
        compensation=compensation,
        disturbance_comp=disturbance_comp,
        dc_coupling_aware=dc_coupling_aware,
        ff_nonlinear=inertia == "M",
    )


# --- the FF model and its torques -----------------------------------------------------------
def _ff_pieces(d: MFCDesign, x: ca.SX, r: ca.SX, c: ca.SX | None = None) -> dict[str, ca.SX]:
    """FF model drift, derivatives of the FF load angles and all FF torques (symbolic in x).

    ``c``: link-side origin of the angle states (``x``'s angles and ``r`` relative to
    ``(N c, c)``, see :func:`discrete_controller`); None: absolute angles.
    """
    A, B = ca.DM(d.A_ff), ca.DM(d.B_ff)
    y = ca.vertcat(x[2], x[6])  # FF load angles (relative to c if given)
    q = y if c is None else y + c  # absolute: gravity and M(q) need them
    p_arm = ca.DM(list(d.p_arm))
    G = arm_functions()["G"](q, p_arm)
    if d.ff_nonlinear:
        # load rows: theta_a'' = M^-1 (K_c theta_s - C theta_a' - G) at the FF state (Eq. 3.26)
        dq = ca.vertcat(x[3], x[7])
        M = arm_functions()["M"](q, p_arm)
        Cdq = arm_functions()["Cdq"](q, dq, p_arm)
        tau = ca.vertcat(d.L.K_c * (x[0] / d.L.N - x[2]), d.U.K_c * (x[4] / d.U.N - x[6]))
        acc = ca.mtimes(ca.inv(M), tau - Cdq - G)
    else:
        # load rows of Eq. 3.30 (ratios and J_a frozen at the pose) minus a_g of Eq. 3.41
        W = ca.DM([[1 / d.L.J_a, -d.r_LU / d.L.J_a], [-d.r_UL / d.U.J_a, 1 / d.U.J_a]])
        acc = None

    def f(T):
        lin = ca.mtimes(A, x) + ca.mtimes(B, T)
        if acc is None:
            a_g = ca.mtimes(W, G)
            return lin - ca.vertcat(0, 0, 0, a_g[0], 0, 0, 0, a_g[1])
        return ca.vertcat(lin[0:3], acc[0], lin[4:7], acc[1])

    Tsym = ca.SX.sym("T_ff", 2)
    f_T = f(Tsym)
    f0 = f(ca.DM.zeros(2))
    y1 = ca.vertcat(x[3], x[7])
    y2 = ca.vertcat(f0[3], f0[7])  # Eqs. 3.42-3.43 (torque-free)
    y3 = ca.jtimes(y2, x, f0)  # Eqs. 3.44-3.45, a_g' exact
    T_ii = []
    for i, ld in enumerate(d.links):
        T_ii.append(
            ld.N
            * ld.J_T
            * (
                ld.K_VFF * (ld.K_PFF * (r[i] - y[i]) - y1[i])
                - ld.K_a2FF * y2[i]
                - ld.K_a3FF * y3[i]
            )
        )
    T_ii = ca.vertcat(*T_ii)
    if d.compensation:
        y4 = ca.jtimes(y3, x, f_T)  # affine in the FF torque
        c = ca.vertcat(*[ld.omega_a / (ld.J_m * ld.N) for ld in d.links])
        w_m = ca.vertcat(d.L.omega_m, d.U.omega_m)
        Tc = ca.SX.sym("T_c", 2)
        res = ca.substitute(y4, Tsym, T_ii + Tc) - (-w_m * y2 + c * T_ii)
        J = ca.jacobian(res, Tc)
        T_c = -ca.solve(J, ca.substitute(res, Tc, ca.DM.zeros(2)))
    else:
        J = ca.SX.eye(2)
        # no decoupling: only the FF model's static gravity holding torque G_i / N_i
        T_c = ca.vertcat(G[0] / d.L.N, G[1] / d.U.N)
    T_ff = T_ii + T_c
    return {
        "J_loop": J,
        "f_T": f_T,
        "T_sym": Tsym,
        "dx": ca.substitute(f_T, Tsym, T_ff),
        "T_ii": T_ii,
        "T_c": T_c,
        "T_ff": T_ff,
        "y2": y2,
        "y3": y3,
        "G": G,
    }


def compensation_loop_matrix(d: MFCDesign) -> np.ndarray:
    """The 2x2 matrix of the decoupling conditions' solve, at rest at the design pose.

    ``J[i, j]`` is the derivative of link i's 4th-derivative condition with respect to
    ``T_jCFF``; normalized by its diagonal, the inverse of its determinant is the prefactor
    of Eqs. 3.62-3.63.
    """
    x = ca.SX.sym("x", 8)
    r = ca.SX.sym("r", 2)
    J = _ff_pieces(d, x, r)["J_loop"]
    x0 = np.zeros(8)
    x0[2], x0[6] = d.pose
    return np.array(ca.Function("mfc_jloop", [x, r], [J])(x0, list(d.pose)))


def ff_model_function(d: MFCDesign) -> ca.Function:
    """``mfc_ff(x_ff, theta_aref) -> (dx, T_ii, T_c, T_ff)``: the closed FF loop (continuous)."""
    x = ca.SX.sym("x_ff", 8)
    r = ca.SX.sym("theta_aref", 2)
    ff = _ff_pieces(d, x, r)
    return ca.Function(
        "mfc_ff",
        [x, r],
        [ff["dx"], ff["T_ii"], ff["T_c"], ff["T_ff"]],
        ["x_ff", "theta_aref"],
        ["dx", "T_ii", "T_c", "T_ff"],
    )


def ff_open_loop_function(d: MFCDesign) -> ca.Function:
    """``mfc_ff_open(x_ff, T_ff) -> dx``: the FF model alone, driven by a given motor torque.

    The model the FF torques are computed for (Eq. 3.26 at the FF state with
    ``d.ff_nonlinear``, else Eq. 3.30 frozen at ``d.pose`` plus ``a_g = W G``, Eq. 3.41),
    without its FF law: for comparing the two forms and the plant.
    """
    x = ca.SX.sym("x_ff", 8)
    T = ca.SX.sym("T_ff", 2)
    ff = _ff_pieces(d, x, ca.DM(list(d.pose)))
    dx = ca.substitute(ff["f_T"], ff["T_sym"], T)
    return ca.Function("mfc_ff_open", [x, T], [dx], ["x_ff", "T_ff"], ["dx"])


def _observer_numeric(ld: LinkDesign) -> tuple[np.ndarray, np.ndarray]:
    A_o, B_o, _ = observer_matrices(ld.J_m, ld.K_c, ld.N, ld.J_a)
    return np.array(ca.DM(A_o)), np.array(ca.DM(B_o)).ravel()


@dataclass(frozen=True)
class ContinuousController:
    """Continuous-time MFC (analysis form).

    Attributes
    ----------
    rhs
        ``mfc_rhs(x, theta_aref, theta_m, T_app) -> dx``: the controller ODE (28 states)
        given the torque actually applied.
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
    T_fb, T_dc, T_dh = [], [], []
    for i, ld in enumerate(d.links):
        xo = obs[i]
        th_mff, dth_mff = xf[4 * i], xf[4 * i + 1]
        T_dh.append(ld.J_a * xo[4])
        # Eq. 3.76: PD on the motor angle (measured) and rate (observer estimate)
        T_fb.append(ld.J_T * ld.K_VFB * (ld.K_PFB * (th_mff - th[i]) + (dth_mff - xo[1])))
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
    """Build the continuous-time controller Functions of a design (parameters baked in)."""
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


def _error_matrix(ld: LinkDesign) -> np.ndarray:
    """``A_o - l C``: error dynamics of the continuous observer (poles ``-eta``, 5-fold).

    For a disturbance acceleration ``u_d(t)`` the estimate is ``u_d-hat = H(s) u_d`` with
    ``H(s) = 1 - s e5' (sI - A_e)^-1 e5 = -e5' A_e (sI - A_e)^-1 e5`` (unit DC gain).
    """
    A_o, _ = _observer_numeric(ld)
    return A_o - np.outer(np.array(ld.l), np.eye(5)[0])


def discrete_observer(ld: LinkDesign, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZOH-exact discrete observer of Eq. 3.64 with pole-mapped gains.

    ``x_{k+1} = Phi x_k + Gamma T_k / J_m + L_d (theta_m,k - x_k[0])`` with ``Phi = expm(A_o
    Ts)``, ``Gamma`` its ZOH input matrix and ``L_d`` placing ``eig(Phi - L_d C)`` at
    ``exp(-2 pi f_gOB Ts)`` (5-fold): the discrete counterpart of Eq. 3.67. Ackermann's formula
    is applied in delta form (``Delta = (Phi - I)/Ts``), which is as well conditioned as the
    continuous design.

    Returns
    -------
    (Phi, Gamma, L_d)
        5x5, (5,), (5,).
    """
    from scipy.linalg import expm

    A_o, B_o = _observer_numeric(ld)
    M = np.zeros((6, 6))
    M[:5, :5], M[:5, 5] = A_o, B_o
    E = expm(M * Ts)
    Phi, Gam = E[:5, :5], E[:5, 5]
    D = (Phi - np.eye(5)) / Ts
    p = (math.exp(-2 * math.pi * ld.f_gOB * Ts) - 1) / Ts
    C = np.eye(5)[0]
    O = np.vstack([C @ np.linalg.matrix_power(D, k) for k in range(5)])
    phi = np.linalg.matrix_power(D - p * np.eye(5), 5)
    L_delta = phi @ np.linalg.solve(O, np.eye(5)[:, 4])
    return Phi, Gam, Ts * L_delta


def _rest_state(
    d: MFCDesign, th_m: ca.SX, iters: int = 12, c: ca.SX | None = None
) -> tuple[ca.SX, ca.SX]:
    """Controller state at rest at measured motor angles (bumpless start) and holding torque.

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
        State length (28, or 30 with ``delay=1``: the torque applied during the tick).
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

    @cached_property
    def T_hold(self) -> ca.Function:
        """``mfc_hold(theta_m) -> T`` holding torque at rest (for the plant's first tick)."""
        th = ca.SX.sym("theta_m", 2)
        return ca.Function("mfc_hold", [th], [_rest_state(self.design, th)[1]])


def discrete_controller(d: MFCDesign, Ts: float = 125e-6, *, delay: int = 0) -> DiscreteController:
    """The controller as one discrete step Function (sampled-data form, see the module doc).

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
    """
    if not (math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a positive number of seconds, got {Ts!r}")
    if delay not in (0, 1):
        raise ValueError(f"delay must be 0 or 1 tick, got {delay!r}")
    cc = continuous_controller(d)
    n = N_CONT + 4 * delay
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
    T_ff_on = s[N_CONT + 2 :] if delay else T_ff_new
    # FF model: a sampled replica of the plant: its torque is held over the tick (and delayed
    # like the plant's with delay=1), one RK4 step (nonlinear in gravity)
    xf = xc[_FF]
    ffm = ca.Function(
        "ff_model",
        [xf_sym := ca.SX.sym("xf", 8), tq["ff"]["T_sym"], c],
        [ca.substitute(tq["ff"]["f_T"], xc[_FF], xf_sym)],
    )

    def f(z):
        return ffm(z, T_ff_on, c)

    xf_next = rk4(f, xf, Ts)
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
    s_next = ca.vertcat(x_next, T_new, T_ff_new) if delay else x_next
    outs = [s_next, T_new, diag]
    abs_outs = ca.substitute(outs, [o, c], [ca.DM.zeros(2), ca.DM.zeros(2)])
    c_of_o = ca.vertcat(o[0] / d.L.N, o[1] / d.U.N)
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
    th0 = ca.SX.sym("theta_m", 2)
    x0, T_hold = _rest_state(d, th0)
    s0 = ca.vertcat(x0, T_hold, T_hold) if delay else x0
    init = ca.Function("mfc_init", [th0], [s0], ["theta_m"], ["state"])
    # relative form: at rest at the origin itself (dtheta_m = 0)
    x0r, T_hold_r = _rest_state(d, ca.DM.zeros(2), c=c_of_o)
    s0r = ca.vertcat(x0r, T_hold_r, T_hold_r) if delay else x0r
    init_rel = ca.Function("mfc_init_rel", [o], [s0r], ["origin"], ["state"])
    return DiscreteController(
        step, init, n, list(DIAG_NAMES), float(Ts), delay, d, cc, step_rel, init_rel
    )
