"""Check rows of the n-axis MFC (:mod:`servoforge.design.mfc.nlink`, issue 19 item 4).

For the bundled 3-axis S-L-U arm (``slu-3axis-dh``) and the 6-axis UR5 (``ur5``), linearized
at rest at a design pose: the FF model's cross transfer functions vanish (decoupling), each
diagonal is its joint's 4th-order law ``w^4/(s + w)^4`` (Eq. 3.47), and the observers' error
poles are where Eq. 3.67 and its sampled counterpart put them. For the thesis arm read as a
robot file, the n-axis controller is the 2-link controller of Sec. 3.4.

Rigid joints (``ur5-rigid-wrist``: the UR5 with its three wrist joints ``rigid = true``, at
the same pose with the file's ``[design]`` frequencies): the FF model with the dynamic
extension of the rigid joints' torques is decoupled as well; each flexible diagonal is its
4th-order law, each rigid one too, and a rigid joint's load angle obeys its own
``q'' = N T_jj / J_tot`` in its own FF torque (``T_jj'' = v_jj``, the own law's input:
``G_q = N / J_tot G_v / s^4``); the observers' poles are ``(s + 2 pi f_gOB)^5`` (flexible),
``^3`` (rigid).

The design frequencies of the n-axis rows are a scenario, not a result: per joint
``f_gFF = 1.5 f_a``, ``f_gFB = f_a`` (rounded to 1 Hz; ``f_a`` the joint's anti-resonance at
the pose, :func:`~servoforge.design.mfc.nlink.joint_antiresonances_hz`; the thesis's Table 3.4
has f_gFF/f_a = 1.7 and 4.9) and ``f_gOB = 200 Hz``. The statements hold for any frequencies.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..design import mfc
from ..design.mfc import nlink
from ..models.paramset import load_preset
from ..models.robot import bundled_robot_path, load_robot
from . import Row, compare, register

_SEED = 20261224
#: The n-axis scenarios: bundled robot file, design pose [rad].
_ROBOTS = {
    3: ("slu-3axis-dh", (0.3, -1.0, 1.5)),
    6: ("ur5", (0.3, -1.0, 1.5, -0.5, 1.2, 0.3)),
}
#: 60 frequencies, 0.1 Hz to 1 kHz (|w^4/(s + w)^4| down to ~1e-7 at the top).
_F_HZ = np.logspace(-1, 3, 60)
_TS = 125e-6


#: The mixed scenario: bundled robot file with rigid joints (its [design] table).
_RIGID_ROBOT = "ur5-rigid-wrist"


@lru_cache(maxsize=1)
def rigid_scenario_design() -> nlink.RobotMFCDesign:
    """Return the design of the rigid-wrist UR5 from its ``[design]`` table (built once)."""
    robot = load_robot(bundled_robot_path(_RIGID_ROBOT))
    return nlink.design_mfc_robot(robot, robot.design.frequencies, robot.design.pose)


def rigid_law_errors(d: nlink.RobotMFCDesign) -> tuple[float, float]:
    """Return the rigid joints' own-law errors of the gravity-free FF model.

    ``(4th-order, 2nd-order)``: ``max |G_jj / (w^4/(s + w)^4) - 1|`` over the rigid joints
    (also in :func:`decoupling_errors`, for every joint), and ``max |G_jj s^4 J_tot /
    (N V_jj) - 1|``, ``V_jj`` the response of the own law's input ``v_jj = T_jj''``: the
    load angle in its own FF torque is the rigid body's ``N / (J_tot s^2)`` (judged from
    ``f_gFF / 10`` up).
    """
    H = nlink.ff_frequency_response(d, _F_HZ, gravity=False)
    V = nlink.ff_frequency_response(d, _F_HZ, gravity=False, output="T_ii")
    s = 2j * math.pi * _F_HZ
    e4 = e2 = 0.0
    for j, ld in enumerate(d.joints):
        if not isinstance(ld, nlink.RigidJointDesign):
            continue
        w = 2 * math.pi * ld.f_gFF
        e4 = max(e4, float(np.max(np.abs(H[:, j, j] / (w**4 / (s + w) ** 4) - 1))))
        # V_jj ~ s^4 cancels in its linearization to eps (w / |s|)^4 relative: judged from
        # f_gFF / 10 up (1e-12 there), where it is not rounding
        k = _F_HZ >= 0.1 * ld.f_gFF
        ratio = H[k, j, j] * s[k] ** 4 * ld.J_tot / (ld.N * V[k, j, j])
        e2 = max(e2, float(np.max(np.abs(ratio - 1))))
    return e4, e2


def scenario_frequencies(robot, pose) -> list[tuple[float, float, float]]:
    """``(f_gFF, f_gFB, f_gOB)`` per joint of the check scenario (module doc)."""
    fa = nlink.joint_antiresonances_hz(robot, pose)
    return [(float(round(1.5 * f)), float(round(f)), 200.0) for f in fa]


@lru_cache(maxsize=4)
def scenario_design(n: int) -> nlink.RobotMFCDesign:
    """Return the n-axis design of the check scenario (built once per process)."""
    name, pose = _ROBOTS[n]
    robot = load_robot(bundled_robot_path(name))
    return nlink.design_mfc_robot(robot, scenario_frequencies(robot, pose), pose)


def decoupling_errors(d: nlink.RobotMFCDesign) -> tuple[float, float]:
    """Return the decoupling errors of the gravity-free FF model.

    ``(max_ij |H_ij / H_ii|, max_i |H_ii / G_i - 1|)`` on :data:`_F_HZ`, ``G_i = w_i^4 /
    (s + w_i)^4``.
    """
    H = nlink.ff_frequency_response(d, _F_HZ, gravity=False)
    dg = np.einsum("kii->ki", H)
    ratio = np.abs(H) / np.abs(dg)[:, :, None]
    for i in range(d.n):
        ratio[:, i, i] = 0.0
    w = np.array([2 * math.pi * ld.f_gFF for ld in d.joints])
    G = w**4 / (2j * math.pi * _F_HZ[:, None] + w) ** 4
    return float(ratio.max()), float(np.max(np.abs(dg / G - 1)))


def thesis_controller_difference(
    n_states: int = 20, robot_name: str = "thesis-2link"
) -> tuple[float, float]:
    """Compare the n-axis controller of the thesis robot file with the 2-link one.

    The largest relative difference between the n-axis controller from the thesis robot file
    and the 2-link controller of the thesis-2link preset (Table 3.4 frequencies, the
    Sec. 3.5 pose), delay 0 and 1: ``init`` at rest, ``step`` and ``step_rel`` (all outputs) at
    seeded states near rest, each output's difference relative to its largest entry.

    Returns ``(step, init)``: the steps' and the rest states' largest relative difference (the
    rest state's fixed point is iterated to rounding here, 12 times in the 2-link form).
    """
    ps = load_preset("thesis-2link")
    g = ps.gains
    robot = load_robot(bundled_robot_path(robot_name))
    freqs = [(g.f_gLFF, g.f_gLFB, g.f_gLOB), (g.f_gUFF, g.f_gUFB, g.f_gUOB)]
    dn = nlink.design_mfc_robot(robot, freqs, mfc.DEFAULT_POSE)
    d2 = mfc.design_mfc(ps)
    rng = np.random.default_rng(_SEED)
    th0 = np.array([j.N * q for j, q in zip(robot.joints, mfc.DEFAULT_POSE, strict=True)])
    worst = worst_init = 0.0

    def rel(a, b) -> float:
        a, b = np.array(a, float).ravel(), np.array(b, float).ravel()
        return float(np.max(np.abs(a - b)) / np.max(np.abs(a)))

    for delay in (0, 1):
        c2 = mfc.discrete_controller(d2, _TS, delay=delay)
        cn = nlink.robot_controller(dn, _TS, delay=delay)
        s0 = np.array(c2.init(th0)).ravel()
        worst_init = max(worst_init, rel(s0, cn.init(th0)), rel(c2.init_rel(th0), cn.init_rel(th0)))
        for _ in range(n_states):
            s = s0 + rng.normal(0.0, 1e-3, s0.size) * np.maximum(np.abs(s0), 1e-2)
            r = np.array(mfc.DEFAULT_POSE) + rng.normal(0.0, 0.01, 2)
            th = th0 + rng.normal(0.0, 0.5, 2)
            o = th0 + rng.normal(0.0, 3.0, 2)
            for a, b in zip(c2.step(s, r, th), cn.step(s, r, th), strict=True):
                worst = max(worst, rel(a, b))
            for a, b in zip(c2.step_rel(s, r, th, o), cn.step_rel(s, r, th, o), strict=True):
                worst = max(worst, rel(a, b))
    return worst, worst_init


def _scenario_text(n: int, d: nlink.RobotMFCDesign) -> str:
    name, pose = _ROBOTS[n]
    fr = ", ".join(f"{j.f_gFF:g}/{j.f_gFB:g}/{j.f_gOB:g}" for j in d.joints)
    return f"{name}.toml at pose {list(pose)} rad, f_gFF/f_gFB/f_gOB [Hz] per joint {fr}"


def _rows_for(n: int) -> list[Row]:
    d = scenario_design(n)
    cross, diag = decoupling_errors(d)
    e_c, e_d = nlink.observer_pole_errors(d, _TS)
    where = _scenario_text(n, d)
    return [
        compare(
            f"nlink.n{n}-cross-tf",
            "Sec. 3.3.2 (n axes)",
            f"{n} axes: the FF model with the n x n decoupling compensation has no cross "
            "transfer functions, |G_ij / G_ii| <= 1e-10",
            expected=0.0,
            value=cross,
            rtol=0.0,
            atol=1e-10,
            detail=f"gravity-free FF model linearized at rest, balanced solve, 60 frequencies "
            f"0.1 Hz - 1 kHz; {where}",
        ),
        compare(
            f"nlink.n{n}-diag-4th-order",
            "Eq. 3.47 (n axes)",
            f"{n} axes: each diagonal transfer function is its joint's w_g^4/(s + w_g)^4",
            expected=0.0,
            value=diag,
            rtol=0.0,
            atol=1e-10,
            detail=f"max |G_ii / (w^4/(s+w)^4) - 1| on the same grid; {where}",
        ),
        compare(
            f"nlink.n{n}-observer-poles",
            "Eqs. 3.64-3.67 (n axes)",
            f"{n} axes: each joint's observer error dynamics has the characteristic polynomial "
            "(s + 2 pi f_gOB)^5",
            expected=0.0,
            value=e_c,
            rtol=0.0,
            atol=1e-8,
            detail=f"max |det(sI - A_o + l C)/(s + eta)^5 - 1| on circles around -eta, J_a,i = "
            f"1/(M^-1)_ii; {where}",
        ),
        compare(
            f"nlink.n{n}-observer-discrete-poles",
            "Eq. 3.67 (sampled, n axes)",
            f"{n} axes: the ZOH-exact discrete observers have their error poles at "
            "exp(-2 pi f_gOB Ts)^5",
            expected=0.0,
            value=e_d,
            rtol=0.0,
            atol=1e-6,
            detail=f"det(zI - Phi + L_d C)/(z - z0)^5 - 1 on a circle of radius 0.05; Ts = 125 "
            f"us; {where}",
        ),
    ]


@register(
    "nlink.n3-cross-tf",
    "nlink.n3-diag-4th-order",
    "nlink.n3-observer-poles",
    "nlink.n3-observer-discrete-poles",
)
def _n3_rows() -> list[Row]:
    return _rows_for(3)


@register(
    "nlink.n6-cross-tf",
    "nlink.n6-diag-4th-order",
    "nlink.n6-observer-poles",
    "nlink.n6-observer-discrete-poles",
)
def _n6_rows() -> list[Row]:
    return _rows_for(6)


@register("nlink.n2-thesis-controller")
def _n2_row() -> list[Row]:
    e_step, e_init = thesis_controller_difference()
    return [
        compare(
            "nlink.n2-thesis-controller",
            "Secs. 3.3-3.4",
            "the n-axis MFC of the thesis arm's robot file is the 2-link controller",
            expected=0.0,
            value=max(e_step, e_init),
            rtol=0.0,
            atol=1e-12,
            detail="thesis-2link.toml (URDF) vs the thesis-2link preset, Table 3.4 "
            "frequencies, pose (1.0, -2.0) rad, Ts = 125 us, delay 0 and 1: init, init_rel and "
            "every output of step and step_rel at 20 seeded states; largest difference "
            f"relative to each output's largest entry: steps {e_step:.2g}, rest states "
            f"{e_init:.2g} (iterated to rounding here, 12 times in the 2-link form)",
        )
    ]


@register("nlink.rigid-cross-coupling", "nlink.rigid-diag-law", "nlink.rigid-observer-poles")
def _rigid_rows() -> list[Row]:
    d = rigid_scenario_design()
    cross, diag = decoupling_errors(d)
    e4, e2 = rigid_law_errors(d)
    e_c, e_d = nlink.observer_pole_errors(d, _TS)
    rig = [
        n for n, ld in zip(d.names, d.joints, strict=True) if isinstance(ld, nlink.RigidJointDesign)
    ]
    where = (
        f"{_RIGID_ROBOT}.toml ([design] pose and frequencies), rigid: {', '.join(rig)}; "
        "gravity-free FF model linearized at rest, 60 frequencies 0.1 Hz - 1 kHz"
    )
    return [
        compare(
            "nlink.rigid-cross-coupling",
            "Sec. 3.3.2 (n axes, rigid joints)",
            "flexible and rigid joints: the FF model with the rigid torques' dynamic extension "
            "and the n x n decoupling compensation has no cross transfer functions, "
            "|G_ij / G_ii| <= 1e-10",
            expected=0.0,
            value=cross,
            rtol=0.0,
            atol=1e-10,
            detail=where,
        ),
        compare(
            "nlink.rigid-diag-law",
            "Eq. 3.47 (n axes, rigid joints)",
            "each diagonal is its joint's w^4/(s + w)^4; a rigid joint's load angle obeys "
            "q'' = N T_jj / J_tot in its own FF torque",
            expected=0.0,
            value=max(diag, e4, e2),
            rtol=0.0,
            atol=1e-10,
            detail=f"max over joints |G_ii/(w^4/(s+w)^4) - 1| = {diag:.2g} (rigid: {e4:.2g}); "
            f"rigid |G_jj s^4 J_tot / (N V_jj) - 1| = {e2:.2g} (V_jj: r_j -> v_jj = T_jj'', "
            "from f_gFF/10 up); "
            f"{where}",
        ),
        compare(
            "nlink.rigid-observer-poles",
            "Eqs. 3.64-3.67 (n axes, rigid joints)",
            "the observers' error poles: (s + 2 pi f_gOB)^5 flexible, ^3 rigid (1-inertia "
            "disturbance observer), and exp(-2 pi f_gOB Ts) ZOH-discrete",
            expected=0.0,
            value=max(e_c, e_d),
            rtol=0.0,
            atol=1e-6,
            detail=f"char. polynomial on circles: continuous {e_c:.2g}, discrete {e_d:.2g} "
            f"(Ts = 125 us); {where}",
        ),
    ]
