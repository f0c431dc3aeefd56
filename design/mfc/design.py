"""MFC design data of the 2-link flexible-joint arm (thesis Secs. 3.3-3.4).

:func:`design_mfc` derives, from a parameter set, every gain and coefficient the controller of
:mod:`.controllers` needs (:class:`MFCDesign`, one :class:`LinkDesign` per link), the gains by
the characteristic-polynomial matching of :mod:`.gains`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...models.arm import arm_vector
from ...models.coupling import coupling_model
from ...models.errors import ParameterError
from ...models.paramset import ParameterSet
from .gains import (
    fb_gain_function,
    ff_gain_function,
    observer_gain_function,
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
]

#: Start pose of the spot-welding move of Sec. 3.5 [rad]: link L at 1.0 rad, link U at
#: -2.0 rad relative to it (tip at X = 0.421 m, Y = -0.236 m, the gun pointing down and
#: forward). The FF model's mass-matrix ratios are frozen here. The pose matters: the
#: inertial coupling ``r_LU r_UL`` is 0.325 here, 0.86 with link U near stretched
#: (theta_aU = -0.5), where the +20 % spring error of Sec. 3.5 is no longer stable with the
#: disturbance compensation (see ``servoforge design --robustness``).
DEFAULT_POSE: tuple[float, float] = (1.0, -2.0)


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
        deviations, a positive loop of static gain ``r_LU r_UL`` (0.325 at the default pose,
        0.86 with link U near stretched, see :data:`DEFAULT_POSE`), which is unstable with
        this arm (``servoforge check``, ``mfc.dc-thesis-literal``).
    ff_nonlinear
        True (with ``inertia="M"``): the FF model's load side is the nominal arm of Eq. 3.26
        at the FF state, ``M(theta_aFF)^-1 (K_c theta_s - C theta_aFF' - G(theta_aFF))``
        (the project's choice: the ratios follow the pose and the Coriolis/centripetal terms,
        ~0.5 N m in the Sec. 3.5 move, are modelled). False (``inertia="preset"``): Eq. 3.30
        with ratios and J_a frozen at ``pose`` plus gravity, as Eqs. 3.41-3.43 write it.
        The gains always use the J_a at ``pose``.
    pd_rate_copy
        False (default, Eq. 3.76): the PD's rate error is ``theta_mFF' - theta_m'-hat``.
        True (``[gains] pd_rate_copy = 1``, servoforge's option): ``theta_mFF'-hat -
        theta_m'-hat``, the FF-copy observer's estimate of the FF model's rate, so both
        sides lag alike; with a slow observer (a few Hz, as a noise-tuned set chooses) the
        plain form feeds the observer's lag back as torque although the plant follows the
        FF model (``servoforge tune``).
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
    pd_rate_copy: bool = False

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
            "pd_rate_copy": self.pd_rate_copy,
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

    Returns
    -------
    MFCDesign
        Both links' gains and the FF model's data, with the switches given here.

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
        pd_rate_copy=bool(g.pd_rate_copy),
    )
