"""Model Following Control of an n-axis arm with flexible and rigid joints (robot file).

The 2-link MFC of :mod:`.feedforward`, :mod:`.observers` and :mod:`.controllers`, generalised
from its definitions to the chain of :mod:`servoforge.models.chain` (``M``, ``C dq``, ``G``):

- **Gains per joint** from its isolated 2-inertia model (the characteristic-polynomial
  matching of :mod:`.gains`, through :func:`.design._link_design`), the load inertia being
  what the arm presents to joint i alone at the design pose, ``J_a,i = 1 / (M^-1)_ii``
  (for two links ``det M / M_jj``, the 2-link design's value).
- **FF model**: the nominal arm at the FF state driven through the springs and motors,
  ``theta_a'' = M(theta_aFF)^-1 (K theta_s - C dq - G)`` (:func:`_ff_pieces_n`), and per
  joint the oscillation-suppression torque of Eq. 3.38 from the FF load angle's derivatives
  taken from the model's states.
- **Decoupling compensation** from its definition: every FF load angle obeys its own
  isolated-link law ``theta_ai'''' = -omega_mi theta_ai'' + omega_ai/(J_mi N_i) T_iiFF``.
  ``theta_a''''`` of the FF model is affine in the FF torques, so the n conditions are an
  n x n linear system in the compensation torques ``T_CFF``, solved inside the Function (for
  two links the 2x2 solve of :mod:`.feedforward`).
- **Observers** per joint (Eq. 3.64, ZOH-exact, :func:`.observers.discrete_observer`), their
  FF copies and the coupling-correction filters; the **disturbance-compensation
  cross-correction** from its definition: joint i's observer sees ``T_d,i = T_ext,i +
  sum_{j != i} rho_ij (K_cj theta_sj + T_ext,j)`` with ``rho_ij = (M^-1)_ij / (M^-1)_ii``
  (``J_a,i theta_ai''`` row of ``theta_a'' = M^-1 (K theta_s + T_ext)``). The estimated
  spring-torque deviations are added back (``R_ij = -rho_ij``, zero diagonal) and
  ``(I - R) T_ext = d`` is solved, n x n (refused where ``I - R`` is numerically singular at
  the pose; ``I - R = diag(M^-1)^-1 M^-1``, singular only with M).

The discrete controller is the 2-link sampled-data design (see :mod:`.controllers`) with the
same state layout per flexible joint; for the thesis arm read as a robot file it is the 2-link
controller to rounding (``servoforge check``, ``nlink.n2-thesis-controller``).

Rigid joints (``rigid = true``), in any mix with flexible ones
    A rigid joint's motor turns with its link (``N^2 J_m`` added to ``M_jj``, as the plant of
    :mod:`servoforge.models.chain`), so its torque reaches every FF load acceleration
    directly: with the torque as the FF input a flexible joint's 4th-derivative condition
    would contain the rigid torques' second derivatives, and the rigid joint's own law
    ``q_j'' = N_j T_jj / J_tot,j`` is algebraic in its torque (the reference's second
    derivative would enter). **Dynamic extension**: each rigid joint's FF torque is a pair of
    FF states ``[T_j, T_j']`` (in the place of a flexible joint's ``[theta_m, theta_m']``)
    driven by the new input ``v_j = T_j''``. Every joint, rigid or flexible, then has relative
    degree 4 from the inputs (``T`` flexible, ``v`` rigid), the load angles' second and third
    derivatives are input-free, and the n conditions at the 4th derivative are affine in the
    inputs: the same n x n solve, no derivatives of the reference. The rigid joint's own law
    is ``q_j'''' = N_j / J_tot,j v_jj`` (``q'' = N T / J_tot`` differentiated twice) with ``v_jj``
    the Eq. 3.48-form state feedback on ``(q, q', q'', q''')`` that places ``(s + 2 pi
    f_gFF)^4`` with unit static gain (:class:`RigidJointDesign`): its isolated FF loop is
    "rigid body + 2nd-order torque shaping", and its load angle obeys the rigid body's
    ``q_j'' = N_j T_jj / J_tot,j`` in its own FF torque ``T_jj`` (``T_jj'' = v_jj``). ``J_tot,j
    = 1 / (M^-1)_jj`` of the mass matrix with the rigid motors (``= J_a,j + N_j^2 J_mj``).
    Cost: 4 FF states per joint as before; the SX graph is that of the flexible case (one
    solve with M, one n x n solve).
    Observers: a 1-inertia disturbance observer ``[theta_m, theta_m', u_d]``, ``theta_m'' =
    T / J_T + N u_d`` (``T_d = J_tot u_d``), error poles ``(s + 2 pi f_gOB)^3``, ZOH-exact,
    with its FF copy and its coupling-correction filter (3 states each instead of 5). FB:
    the flexible joints' PD from ``f_gFB`` on ``J_T = J_tot / N^2``, its rate error taken
    against the FF copy's rate estimate (the motor feels the coupling torques without a
    spring between, so its observer's rate estimate lags them; the FF copy lags alike). DC:
    ``-T_ext / N`` (no spring twist to pre-compensate). Cross-correction: a rigid joint's
    torque deviation ``N_j (T_j - T_jFF)`` is known (applied minus FF torque), the rows of
    ``(I - R)`` are those of the same ``M^-1``. Sampled: the drive gets the mean of the FF
    torque over the tick it applies it in (:func:`_rigid_send`).

Spring damping ``D_c`` of the robot file is not part of the FF model or the gains (the
thesis's 2-inertia model has none; its torque ``D_c theta_s'`` would bring the FF torque
into ``theta_a'''`` through ``theta_m''``: relative degree 3 instead of 4); the plant of
:mod:`servoforge.models.chain` keeps it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ...models.chain import chain_functions
from ...models.errors import ParameterError
from ...models.robot import Robot
from .controllers import _init_functions, _step_functions, ff_etd_matrices
from .design import LinkDesign, _link_design
from .feedforward import _ff_law, _ff_result
from .gains import fb_gain_function
from .observers import _error_matrix, _observer_numeric, discrete_observer

__all__ = [
    "RigidJointDesign",
    "RobotMFCDesign",
    "RobotController",
    "design_mfc_robot",
    "robot_ff_model_function",
    "robot_controller",
    "robot_ff_linear",
    "diag_names",
    "state_slices",
    "joint_antiresonances_hz",
    "ff_frequency_response",
    "observer_pole_errors",
    "observer_error_matrices",
    "observer_models",
    "discrete_observer_gains",
]

#: Largest ``1 / cond(I - R)`` refused: below it the cross-correction's solve amplifies the
#: observers' estimates by more than 1e10 (a mass matrix that is numerically singular).
_RCOND_MIN = 1e-10


@dataclass(frozen=True)
class RigidJointDesign:
    """Nominal data and every gain of one rigid joint (``rigid = true``; SI units).

    The joint's isolated model is the rigid body ``J_tot q'' = N T`` seen through its gear,
    ``J_tot = J_a + N^2 J_m`` (the motor turns with the link), and its FF torque is shaped by
    two FF states (``T'' = v``, the dynamic extension of the module doc).

    Attributes
    ----------
    J_m, N
        Motor inertia [kg m^2] and gear ratio [-].
    J_a
        Load inertia of the link at the pose [kg m^2]: ``J_tot - N^2 J_m``.
    J_tot
        ``1 / (M^-1)_ii`` of the mass matrix with the rigid motors' ``N^2 J_m`` [kg m^2].
    J_T
        ``J_tot / N^2 = J_m + J_a / N^2`` [kg m^2] (motor side; the FB's inertia).
    f_gFF, K_PFF, K_VFF, K_a2FF, K_a3FF
        FF design frequency [Hz] and the gains of ``v = N J_T {K_V [K_P e - q'] - K_a2 q''
        - K_a3 q'''}`` [N m/s^2] that close ``q'''' = v / (N J_T)`` to ``(s + 2 pi f_gFF)^4``
        with unit static gain (the flexible joint's Eq. 3.48 form): K_PFF [1/s], K_VFF
        [1/s^3], K_a2FF [1/s^2], K_a3FF [1/s].
    f_gFB, K_PFB, K_VFB
        FB design frequency [Hz] and the Eq. 3.78-3.79 gains [1/s].
    f_gOB, l
        Observer frequency [Hz] and the three gains of the disturbance observer
        ``[theta_m, theta_m', u_d]``, ``theta_m'' = T / J_T + N u_d`` (``u_d = T_d / J_tot``),
        poles ``(s + 2 pi f_gOB)^3``.
    T_max
        Torque limit [N m] (inf: none).
    """

    J_m: float
    N: float
    J_a: float
    J_tot: float
    J_T: float
    f_gFF: float
    K_PFF: float
    K_VFF: float
    K_a2FF: float
    K_a3FF: float
    f_gFB: float
    K_PFB: float
    K_VFB: float
    f_gOB: float
    l: tuple[float, float, float]
    T_max: float = math.inf
    rigid: bool = True


def _is_rigid(ld) -> bool:
    return isinstance(ld, RigidJointDesign)


def _rigid_observer_model(ld: RigidJointDesign) -> tuple[np.ndarray, np.ndarray]:
    """``(A_o, B_o)`` of a rigid joint's observer ``[theta_m, theta_m', u_d]`` (input T/J_T)."""
    A = np.zeros((3, 3))
    A[0, 1] = 1.0
    A[1, 2] = ld.N
    return A, np.array([0.0, 1.0, 0.0])


def _place(A: np.ndarray, p: float) -> np.ndarray:
    """Output-injection gain ``l`` with ``det(sI - A + l e1') = (s - p)^m`` (Ackermann)."""
    m = A.shape[0]
    C = np.eye(m)[0]
    O = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(m)])
    return np.linalg.matrix_power(A - p * np.eye(m), m) @ np.linalg.solve(O, np.eye(m)[:, m - 1])


def _rigid_design(js, J_tot: float, f_ff: float, f_fb: float, f_ob: float, T_max: float):
    w = 2 * math.pi * f_ff
    # (s + w)^4 = s^4 + 4w s^3 + 6w^2 s^2 + 4w^3 s + w^4 against the closed loop
    # q'''' = K_VFF (K_PFF (r - q) - q') - K_a2 q'' - K_a3 q''' (v / (N J_T) = q'''')
    K_a3, K_a2, K_V = 4 * w, 6 * w**2, 4 * w**3
    K_P = w**4 / K_V
    K_PFB, K_VFB = (float(v) for v in fb_gain_function()(2 * math.pi * f_fb))
    J_T = J_tot / js.N**2
    part = RigidJointDesign(
        J_m=js.J_m, N=js.N, J_a=J_tot - js.N**2 * js.J_m, J_tot=J_tot, J_T=J_T, f_gFF=f_ff,
        K_PFF=K_P, K_VFF=K_V, K_a2FF=K_a2, K_a3FF=K_a3, f_gFB=f_fb, K_PFB=K_PFB, K_VFB=K_VFB,
        f_gOB=f_ob, l=(0.0, 0.0, 0.0), T_max=T_max,
    )  # fmt: skip
    A, _ = _rigid_observer_model(part)
    l = _place(A, -2 * math.pi * f_ob)
    return replace(part, l=tuple(float(v) for v in l))


def _motor_inertia_diag(robot: Robot) -> np.ndarray:
    """``N_i^2 J_mi`` for the rigid joints (their motors turn with the links), 0 otherwise."""
    return np.array([js.N**2 * js.J_m if js.rigid else 0.0 for js in robot.joints])


@dataclass(frozen=True)
class RobotMFCDesign:
    """The n-axis MFC design data (SI units).

    Attributes
    ----------
    robot
        The robot file's arm (the nominal model).
    pose
        Load angles [rad] of the design: the ``J_a,i`` of the gains, the FF model's linear
        part ``A_ff`` and the cross-correction ``R`` are taken here.
    joints
        One :class:`~.design.LinkDesign` per flexible joint and one
        :class:`RigidJointDesign` per rigid joint, base to tip.
    M0
        Mass matrix at the pose [kg m^2], with the rigid joints' ``N^2 J_m`` on its diagonal
        (their motors turn with the links; the arm's own M for an all-flexible robot).
    R
        Cross-coupling of the observers' disturbance estimates at the pose,
        ``R_ij = -(M^-1)_ij / (M^-1)_ii`` (zero diagonal); for two links
        ``[[0, r_LU], [r_UL, 0]]``.
    A_ff, B_ff
        The FF model's linear part (gravity-free, Coriolis-free, ``M`` frozen at the pose):
        ``4n x 4n`` and ``4n x n``, per flexible joint ``[theta_m, theta_m', theta_a,
        theta_a']`` (input ``T``), per rigid joint ``[T, T', theta_a, theta_a']`` (input
        ``v = T''``).
    compensation, disturbance_comp, dc_coupling_aware
        As in :class:`~.design.MFCDesign`.
    """

    robot: Robot = field(repr=False)
    pose: tuple[float, ...]
    joints: tuple[LinkDesign | RigidJointDesign, ...]
    M0: np.ndarray = field(repr=False)
    R: np.ndarray = field(repr=False)
    A_ff: np.ndarray = field(repr=False)
    B_ff: np.ndarray = field(repr=False)
    compensation: bool = True
    disturbance_comp: bool = True
    dc_coupling_aware: bool = True

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joints)

    @property
    def names(self) -> tuple[str, ...]:
        """Joint names, base to tip."""
        return self.robot.joint_names

    @property
    def links(self) -> tuple[LinkDesign | RigidJointDesign, ...]:
        """The joints' designs (the 2-link design's name for them)."""
        return self.joints

    def to_json(self) -> dict:
        """Every gain and coefficient as plain numbers (SI)."""
        out: dict = {
            "name": self.robot.name,
            "n": self.n,
            "pose_rad": list(self.pose),
            "M_pose_kg_m2": self.M0.tolist(),
            "R": self.R.tolist(),
            "compensation": self.compensation,
            "disturbance_comp": self.disturbance_comp,
            "dc_coupling_aware": self.dc_coupling_aware,
            "joints": {},
        }
        for name, ld in zip(self.names, self.joints, strict=True):
            d = {k: getattr(ld, k) for k in type(ld).__dataclass_fields__}
            d["l"] = list(ld.l)
            out["joints"][name] = d
        return out


def _frequencies(robot: Robot, frequencies) -> list[tuple[float, float, float]]:
    names = robot.joint_names
    if isinstance(frequencies, Mapping):
        unknown = sorted(set(frequencies) - set(names))
        missing = [n for n in names if n not in frequencies]
        if unknown or missing:
            raise ParameterError(
                "the design frequencies must name every joint of the robot once"
                + (f"; unknown: {', '.join(unknown)}" if unknown else "")
                + (f"; missing: {', '.join(missing)}" if missing else ""),
                path=robot.path,
                field="frequencies",
                hint=f"joints: {', '.join(names)}",
            )
        rows = [frequencies[n] for n in names]
    else:
        rows = list(frequencies)
        if len(rows) != robot.n:
            raise ParameterError(
                f"{len(rows)} design-frequency triples for {robot.n} joints",
                path=robot.path,
                field="frequencies",
                hint="give (f_gFF, f_gFB, f_gOB) in Hz per joint, base to tip",
            )
    out = []
    for name, row in zip(names, rows, strict=True):
        vals = tuple(float(v) for v in row)
        if len(vals) != 3 or not all(math.isfinite(v) and v > 0 for v in vals):
            raise ParameterError(
                f"joint '{name}': design frequencies must be three positive numbers, got {row!r}",
                path=robot.path,
                field=f"frequencies.{name}",
                hint="(f_gFF, f_gFB, f_gOB) in Hz",
            )
        out.append(vals)
    return out


def _linear_ff(robot: Robot, Minv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A_ff``, ``B_ff``: springs and motors with ``theta_a'' = M0^-1 tau`` (Eq. 3.30).

    ``tau_j = K_cj theta_sj`` (flexible), ``N_j T_j`` (rigid, ``T_j`` an FF state driven by
    ``v_j = T_j''``).
    """
    n = robot.n
    A = np.zeros((4 * n, 4 * n))
    B = np.zeros((4 * n, n))
    for i, js in enumerate(robot.joints):
        b = 4 * i
        A[b, b + 1] = 1.0
        A[b + 2, b + 3] = 1.0
        if js.rigid:
            B[b + 1, i] = 1.0
        else:
            A[b + 1, b] = -js.K_c / (js.J_m * js.N**2)
            A[b + 1, b + 2] = js.K_c / (js.J_m * js.N)
            B[b + 1, i] = 1.0 / js.J_m
        for j, jj in enumerate(robot.joints):
            if jj.rigid:
                A[b + 3, 4 * j] = Minv[i, j] * jj.N
            else:
                A[b + 3, 4 * j] = Minv[i, j] * jj.K_c / jj.N
                A[b + 3, 4 * j + 2] = -Minv[i, j] * jj.K_c
    return A, B


def design_mfc_robot(
    robot: Robot,
    frequencies: Mapping[str, Sequence[float]] | Sequence[Sequence[float]],
    pose: Sequence[float],
    *,
    compensation: bool = True,
    disturbance_comp: bool = True,
    dc_coupling_aware: bool = True,
) -> RobotMFCDesign:
    """Derive the n-axis MFC design of a robot.

    Parameters
    ----------
    robot
        From :func:`servoforge.models.robot.load_robot`; flexible and rigid joints in any mix.
    frequencies
        Per joint ``(f_gFF, f_gFB, f_gOB)`` [Hz] (FF poles ``(s + 2 pi f_gFF)^4``, FB
        ``K_V = 2 pi f_gFB``, observer poles ``(s + 2 pi f_gOB)^5``), by joint name or base
        to tip.
    pose
        Load angles [rad] of the design (``J_a,i``, ``A_ff``, ``R``).
    compensation, disturbance_comp, dc_coupling_aware
        As in :func:`~.design.design_mfc`.

    Returns
    -------
    RobotMFCDesign
        Every joint's gains, the FF model's linear part and the cross-correction at ``pose``.

    Raises
    ------
    ParameterError
        For wrong frequencies or pose, or where ``I - R`` is singular.
    """
    pose_t = tuple(float(v) for v in pose)
    if len(pose_t) != robot.n or not all(math.isfinite(v) for v in pose_t):
        raise ParameterError(
            f"the design pose needs {robot.n} finite load angles [rad], got {list(pose)!r}",
            path=robot.path,
            field="pose",
        )
    freqs = _frequencies(robot, frequencies)
    M0 = np.array(chain_functions(robot)["M"](list(pose_t)), float)
    if any(js.rigid for js in robot.joints):
        M0 = M0 + np.diag(_motor_inertia_diag(robot))
    try:
        Minv = np.linalg.inv(M0)
        d_inv = np.diag(Minv)
        R = -Minv / d_inv[:, None]
        np.fill_diagonal(R, 0.0)
        rc = float(1.0 / np.linalg.cond(np.eye(robot.n) - R))
    except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError):
        rc = 0.0  # M itself singular to working precision
    if not (rc > _RCOND_MIN and np.all(np.isfinite(Minv)) and np.all(d_inv > 0)):
        raise ParameterError(
            f"the disturbance compensation's cross-correction (I - R) T_ext = d is singular at "
            f"the pose {list(pose_t)} rad (1/cond(I - R) = {rc:.3g})",
            path=robot.path,
            field="pose",
            hint="I - R = diag(M^-1)^-1 M^-1: the mass matrix is numerically singular there; "
            "choose another design pose or run without the disturbance compensation's coupling "
            "correction (dc_coupling_aware=False)",
        )
    joints = []
    for i, (js, (f_ff, f_fb, f_ob)) in enumerate(zip(robot.joints, freqs, strict=True)):
        g = SimpleNamespace(f_gXFF=f_ff, f_gXFB=f_fb, f_gXOB=f_ob)
        T_max = math.inf if js.drive is None else float(js.drive.T_max)
        if js.rigid:
            joints.append(_rigid_design(js, float(1.0 / d_inv[i]), f_ff, f_fb, f_ob, T_max))
            continue
        joints.append(_link_design(js, float(1.0 / d_inv[i]), g, "X", T_max))
    A, B = _linear_ff(robot, Minv)
    return RobotMFCDesign(
        robot=robot,
        pose=pose_t,
        joints=tuple(joints),
        M0=M0,
        R=R,
        A_ff=A,
        B_ff=B,
        compensation=compensation,
        disturbance_comp=disturbance_comp,
        dc_coupling_aware=dc_coupling_aware,
    )


# --- FF model ----------------------------------------------------------------------------------
def _ff_pieces_n(
    d: RobotMFCDesign, x: ca.SX, r: ca.SX, c: ca.SX | None = None, robot: Robot | None = None
) -> dict[str, ca.SX]:
    """FF model drift, derivatives of the FF load angles and all FF torques (symbolic in x).

    The n-joint form of :func:`.feedforward._ff_pieces` (``c``: link-side origin of the angle
    states; ``robot``: the arm of the FF model, default ``d.robot``, e.g. without gravity).
    """
    n = d.n
    rob = d.robot if robot is None else robot
    f = chain_functions(rob)
    A, B = ca.DM(d.A_ff), ca.DM(d.B_ff)
    y = ca.vertcat(*[x[4 * i + 2] for i in range(n)])
    y1 = ca.vertcat(*[x[4 * i + 3] for i in range(n)])
    q = y if c is None else y + c
    M, Cdq, G = f["M"](q), f["Cdq"](q, y1), f["G"](q)
    rig = [_is_rigid(ld) for ld in d.joints]
    if any(rig):
        # the rigid joints' motors turn with their links (as in the plant)
        M = M + ca.diag(ca.DM(_motor_inertia_diag(rob)))
    tau = ca.vertcat(
        *[
            ld.N * x[4 * i] if rig[i] else ld.K_c * (x[4 * i] / ld.N - x[4 * i + 2])
            for i, ld in enumerate(d.joints)
        ]
    )
    # Eq. 3.26 at the FF state; a linear solve (not inv(M)): O(n^3) instead of cofactors
    acc = ca.solve(M, tau - Cdq - G)

    def fx(T):
        lin = ca.mtimes(A, x) + ca.mtimes(B, T)
        rows = []
        for i in range(n):
            rows += [lin[4 * i : 4 * i + 3], acc[i]]
        return ca.vertcat(*rows)

    Tsym = ca.SX.sym("T_ff", n)
    f_T = fx(Tsym)
    f0 = fx(ca.DM.zeros(n))
    # input-free: the inputs act on the motor rows (flexible) and on T' (rigid) only, two
    # integrations away from the load angles
    y2 = ca.vertcat(*[f0[4 * i + 3] for i in range(n)])
    y3 = ca.jtimes(y2, x, f0)
    T_ii = _ff_law(d.joints, r, y, y1, y2, y3)
    if d.compensation:
        # each FF load angle's own isolated-joint law: y4_i = -omega_mi y2_i + c_i T_ii,i
        # (flexible, Eq. 3.37); y4_j = N_j / J_tot,j v_jj (rigid: q'' = N T / J_tot, T'' = v)
        y4 = ca.jtimes(y3, x, f_T)  # affine in the FF inputs
        cc = ca.DM(
            [ld.N / ld.J_tot if _is_rigid(ld) else ld.omega_a / (ld.J_m * ld.N) for ld in d.joints]
        )
        w_m = ca.DM([0.0 if _is_rigid(ld) else ld.omega_m for ld in d.joints])
        Tc = ca.SX.sym("T_c", n)
        res = ca.substitute(y4, Tsym, T_ii + Tc) - (-w_m * y2 + cc * T_ii)
        J = ca.jacobian(res, Tc)
        T_c = -ca.solve(J, ca.substitute(res, Tc, ca.DM.zeros(n)))
    else:
        J = ca.SX.eye(n)
        # the static holding torque (a rigid joint's T state carries it by itself)
        T_c = ca.vertcat(*[0 if rig[i] else G[i] / ld.N for i, ld in enumerate(d.joints)])
    out = _ff_result(J, f_T, Tsym, T_ii, T_c, y2, y3, G)
    out["u_ff"] = out["T_ff"]  # the FF model's input (T flexible, v = T'' rigid)
    if any(rig):
        # the torque a rigid joint sends is its T state; the diagnostics split it into what
        # the joint alone needs for its FF load acceleration and the rest (the coupling)
        T_own = [d.joints[i].J_tot / d.joints[i].N * y2[i] if rig[i] else None for i in range(n)]
        out["T_ff"] = ca.vertcat(*[x[4 * i] if rig[i] else out["T_ff"][i] for i in range(n)])
        out["T_ii_diag"] = ca.vertcat(*[T_own[i] if rig[i] else T_ii[i] for i in range(n)])
        out["T_c_diag"] = ca.vertcat(
            *[x[4 * i] - T_own[i] if rig[i] else out["T_c"][i] for i in range(n)]
        )
    else:
        out["T_ii_diag"], out["T_c_diag"] = out["T_ii"], out["T_c"]
    return out


def robot_ff_model_function(d: RobotMFCDesign, *, gravity: bool = True) -> ca.Function:
    """``mfc_ff_n(x_ff, theta_aref) -> (dx, T_ii, T_c, T_ff)``: the closed FF loop (continuous).

    ``gravity=False``: the FF model of the same arm without gravity (the decoupling is then
    checked on the linearization, as the thesis's Eq. 3.30 model has no gravity).

    ``T_ii`` and ``T_c`` split the model's input: the FF torque of a flexible joint, the
    second derivative ``v = T''`` [N m/s^2] of a rigid joint's (own law and compensation);
    ``T_ff`` is the torque sent to the drives (a rigid joint's ``T`` state).
    """
    rob = d.robot if gravity else replace(d.robot, gravity=np.zeros(3))
    x = ca.SX.sym("x_ff", 4 * d.n)
    r = ca.SX.sym("theta_aref", d.n)
    ff = _ff_pieces_n(d, x, r, robot=rob)
    return ca.Function(
        "mfc_ff_n",
        [x, r],
        [ff["dx"], ff["T_ii"], ff["T_c"], ff["T_ff"]],
        ["x_ff", "theta_aref"],
        ["dx", "T_ii", "T_c", "T_ff"],
    )


def robot_ff_linear(d: RobotMFCDesign, *, gravity: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(A_cl, B_cl)`` of the closed FF loop linearized at rest at the pose.

    Without gravity the rest state is ``theta_m = N theta_a = N pose``, ``theta_aref = pose``;
    with gravity the springs carry it (``theta_m = N (pose + G / K_c)``), a rigid joint's
    torque state ``T = G / N``.
    """
    f = robot_ff_model_function(d, gravity=gravity)
    x = ca.SX.sym("x", 4 * d.n)
    r = ca.SX.sym("r", d.n)
    dx = f(x, r)[0]
    J = ca.Function("mfc_fflin_n", [x, r], [ca.jacobian(dx, x), ca.jacobian(dx, r)])
    G = np.array(chain_functions(d.robot)["G"](list(d.pose))).ravel() if gravity else np.zeros(d.n)
    x0 = np.zeros(4 * d.n)
    for i, ld in enumerate(d.joints):
        x0[4 * i] = G[i] / ld.N if _is_rigid(ld) else ld.N * (d.pose[i] + G[i] / ld.K_c)
        x0[4 * i + 2] = d.pose[i]
    A, B = (np.array(v) for v in J(x0, list(d.pose)))
    return A, B


# --- the controller ----------------------------------------------------------------------------
def state_slices(n: int, rigid: Sequence[bool] = ()) -> dict[str, slice]:
    """Return the continuous-state layout of an n-joint controller by name.

    Continuous-state layout by name: ``ff`` (4n), ``obs``, ``ffobs``, ``corr`` (5 states per
    flexible joint, 3 per rigid joint, base to tip; ``rigid``: a flag per joint, empty: all
    flexible); the 2-link layout of :data:`.controllers.STATE_SLICES` for n = 2.
    """
    rig = list(rigid) if len(rigid) else [False] * n
    if len(rig) != n:
        raise ValueError(f"{len(rig)} rigid flags for {n} joints")
    m = sum(3 if r else 5 for r in rig)
    return {
        "ff": slice(0, 4 * n),
        "obs": slice(4 * n, 4 * n + m),
        "ffobs": slice(4 * n + m, 4 * n + 2 * m),
        "corr": slice(4 * n + 2 * m, 4 * n + 3 * m),
    }


#: Diagnostic quantities, each per joint (the order of :data:`.controllers.DIAG_NAMES`).
_DIAG_Q = ("theta_aFF", "theta_mFF", "T_iiFF", "T_CFF", "T_FB", "T_DC", "T_d_hat", "T_ad_hat",
           "T_cmd")  # fmt: skip


def diag_names(names: Sequence[str]) -> list[str]:
    """Names of the controller's ``diag`` entries: ``{quantity}_{joint}``, quantity-major.

    For a rigid joint ``theta_mFF = N theta_aFF``, ``T_iiFF = J_tot theta_aFF'' / N`` (what
    the joint alone needs for its FF load acceleration) and ``T_CFF`` the rest of its FF
    torque (the coupling it cancels).
    """
    return [f"{q}_{j}" for q in _DIAG_Q for j in names]


@dataclass(frozen=True)
class _Layout:
    """Where each joint's observer blocks are: offsets and sizes (5 flexible, 3 rigid)."""

    so: int
    sf: int
    sc: int
    offs: tuple[int, ...]
    sizes: tuple[int, ...]

    def blk(self, x: ca.SX, base: int, i: int) -> ca.SX:
        o = base + self.offs[i]
        return x[o : o + self.sizes[i]]


def _layout(d: RobotMFCDesign) -> _Layout:
    sizes = tuple(3 if _is_rigid(ld) else 5 for ld in d.joints)
    offs = tuple(int(v) for v in np.cumsum((0,) + sizes[:-1]))
    sl = state_slices(d.n, [_is_rigid(ld) for ld in d.joints])
    return _Layout(sl["obs"].start, sl["ffobs"].start, sl["corr"].start, offs, sizes)


def _in_scale(ld) -> float:
    """Return the observer's input scale: ``T / J_m`` (flexible) or ``T / J_T`` (rigid)."""
    return ld.J_T if _is_rigid(ld) else ld.J_m


def _td_scale(ld) -> float:
    """``T_d-hat = J u_d``: the load inertia J_a (flexible) or J_tot (rigid)."""
    return ld.J_tot if _is_rigid(ld) else ld.J_a


def _ff_motor(ld, xf: ca.SX, i: int) -> tuple[ca.SX, ca.SX]:
    """FF motor angle and rate of joint i (a rigid joint's motor turns with its link)."""
    if _is_rigid(ld):
        return ld.N * xf[4 * i + 2], ld.N * xf[4 * i + 3]
    return xf[4 * i], xf[4 * i + 1]


def _corr_input_n(d: RobotMFCDesign, x: ca.SX, lay: _Layout, dT: ca.SX) -> ca.SX:
    """Return the joint-torque deviation reaching each load from the other joints.

    Joint-torque deviation reaching each load through M from the other joints:
    ``sum_j R_ij tau_j-dev``, ``tau_j-dev = K_cj (theta_sj-hat - theta_sj-hat_FF)`` (flexible:
    observer minus its FF copy) or ``N_j (T_j - T_jFF)`` (rigid: applied minus FF torque,
    ``dT``).
    """
    n = d.n
    dev = []
    for j, lj in enumerate(d.joints):
        if _is_rigid(lj):
            dev.append(lj.N * dT[j])
            continue
        xo, xs = lay.blk(x, lay.so, j), lay.blk(x, lay.sf, j)
        dev.append(lj.K_c * ((xo[0] / lj.N - xo[2]) - (xs[0] / lj.N - xs[2])))
    out = []
    for i in range(n):
        acc = 0
        for j in range(n):
            if j != i and d.R[i, j] != 0.0:
                acc = acc + float(d.R[i, j]) * dev[j]
        out.append(ca.SX(acc))
    return ca.vertcat(*out)


def _t_ad_n(d: RobotMFCDesign, x: ca.SX, y_corr: ca.SX, lay: _Layout) -> ca.SX:
    """``T_ad-hat`` per joint; coupling-aware: ``(I - R)^-1 (T_d-hat - T_d-hat_FF + y_corr)``."""
    n = d.n
    t = ca.vertcat(
        *[
            _td_scale(ld) * (lay.blk(x, lay.so, i)[-1] - lay.blk(x, lay.sf, i)[-1])
            for i, ld in enumerate(d.joints)
        ]
    )
    if d.dc_coupling_aware:
        t = t + y_corr
        t = ca.mtimes(ca.DM(np.linalg.inv(np.eye(n) - d.R)), t)
    return t


def _rigid_send(d: RobotMFCDesign, ff: dict, xf: ca.SX, Ts: float, delay: int) -> None:
    """Replace a rigid joint's FF torque by its mean over the tick the drive applies it in.

    The drive holds the torque over a tick, the FF model's load sees its ``T`` state move
    (``T'' = v``, ``v`` held): the mean ``T + T' h/2 + v h^2/6`` (delay 0; delay 1: over the
    next tick, ``T + 3/2 T' h + 7/6 v h^2``, this tick's ``v`` for the next) gives the plant's
    load the FF model's velocity at every tick; the position differs by ``-h^2/12`` times
    the torque's change (one ``T'`` per tick, ``-h^3 T'/12``, summed).
    """
    c1, c2 = (0.5, 1.0 / 6.0) if delay == 0 else (1.5, 7.0 / 6.0)
    rows = []
    for i, ld in enumerate(d.joints):
        if _is_rigid(ld):
            T = xf[4 * i] + c1 * Ts * xf[4 * i + 1] + c2 * Ts**2 * ff["u_ff"][i]
            rows.append(T)
        else:
            rows.append(ff["T_ff"][i])
    ff["T_ff"] = ca.vertcat(*rows)
    ff["T_c_diag"] = ca.vertcat(
        *[ff["T_ff"][i] - ff["T_ii_diag"][i] if _is_rigid(ld) else ff["T_c_diag"][i]
          for i, ld in enumerate(d.joints)]
    )  # fmt: skip


def _torques_n(
    d: RobotMFCDesign,
    x: ca.SX,
    r: ca.SX,
    th: ca.SX,
    y_corr: ca.SX,
    lay: _Layout,
    org=None,
    hold: tuple[float, int] | None = None,
):
    """All torques from the controller state (the n-joint :func:`.controllers._torques`).

    ``hold``: ``(Ts, delay)`` of the sampled controller (a rigid joint's FF torque is then
    the mean of :func:`_rigid_send`).
    """
    n = d.n
    xf = x[: 4 * n]
    ff = _ff_pieces_n(d, xf, r, None if org is None else org[1])
    if hold is not None and any(_is_rigid(ld) for ld in d.joints):
        _rigid_send(d, ff, xf, *hold)
    t_ad = _t_ad_n(d, x, y_corr, lay)
    T_fb, T_dc, T_dh, th_mff_all = [], [], [], []
    for i, ld in enumerate(d.joints):
        xo = lay.blk(x, lay.so, i)
        th_mff, dth_mff = _ff_motor(ld, xf, i)
        th_mff_all.append(th_mff)
        if _is_rigid(ld):
            # a rigid joint's motor feels every coupling torque directly (no spring between),
            # so its observer's rate estimate lags the changing disturbance; the rate error
            # is taken against the FF copy's estimate, which lags alike (plant = FF model:
            # no FB), as T_d-hat is taken against T_d-hat_FF
            dth_mff = lay.blk(x, lay.sf, i)[1]
        T_dh.append(_td_scale(ld) * xo[-1])
        T_fb.append(ld.J_T * ld.K_VFB * (ld.K_PFB * (th_mff - th[i]) + (dth_mff - xo[1])))
        dc1 = -t_ad[i] / ld.N
        if _is_rigid(ld):
            dc = dc1  # no spring twist to pre-compensate (Eq. 3.89 is for the spring)
        else:
            dc = dc1 + -ld.J_T * ld.N / ld.K_c * ld.K_VFB * ld.K_PFB * t_ad[i]
        T_dc.append(dc if d.disturbance_comp else ca.SX(0))
    T_fb, T_dc = ca.vertcat(*T_fb), ca.vertcat(*T_dc)
    T_cmd = ff["T_ff"] + T_fb + T_dc
    # each joint limited at its drive's T_max (a joint without [joint.drive]: no limit)
    T_ref = ca.vertcat(
        *[
            ca.fmin(ca.fmax(T_cmd[i], -ld.T_max), ld.T_max) if math.isfinite(ld.T_max) else T_cmd[i]
            for i, ld in enumerate(d.joints)
        ]
    )
    ang = ca.vertcat(*[xf[4 * i + 2] for i in range(n)], *th_mff_all)
    if org is not None:
        ang = ang + ca.vertcat(org[1], org[0])
    diag = ca.vertcat(
        ang, ff["T_ii_diag"], ff["T_c_diag"], T_fb, T_dc, ca.vertcat(*T_dh), t_ad, T_cmd
    )
    return {"ff": ff, "T_ref": T_ref, "T_cmd": T_cmd, "diag": diag}


def _rest_iterations(d: RobotMFCDesign) -> int:
    """Fixed-point iterations of :func:`_rest_state_n` for a contraction to rounding.

    The map ``q -> theta_m/N - K^-1 G(q)`` contracts by ``||K^-1 dG/dq||`` (at the pose;
    a rigid joint's row is 0: ``q = theta_m / N``); refused if that is not below 0.5 (springs
    too soft to carry the arm's gravity gradient).
    """
    q = ca.SX.sym("q", d.n)
    dG = ca.Function("dG", [q], [ca.jacobian(chain_functions(d.robot)["G"](q), q)])
    Kinv = np.diag([0.0 if _is_rigid(ld) else 1.0 / ld.K_c for ld in d.joints])
    rho = float(np.linalg.norm(Kinv @ np.array(dG(list(d.pose))), 2))
    if not rho < 0.5:
        raise ParameterError(
            f"the springs do not hold the arm's gravity gradient at the pose "
            f"(||K^-1 dG/dq|| = {rho:.3g} >= 0.5): the rest state of the FF model is not "
            "found by fixed-point iteration",
            path=d.robot.path,
            field="joint.K_c",
        )
    if rho == 0.0:
        return 12
    return max(12, math.ceil(math.log(1e-17) / math.log(rho)))


def _rest_state_n(d: RobotMFCDesign, th_m, iters: int, c=None):
    """Return the controller state at rest at measured motor angles and the holding torque."""
    n = d.n
    Gf = chain_functions(d.robot)["G"]

    def G_at(q):
        return Gf(q if c is None else q + c)

    q = ca.vertcat(*[th_m[i] / ld.N for i, ld in enumerate(d.joints)])
    for _ in range(iters):
        G = G_at(q)
        q = ca.vertcat(
            *[
                th_m[i] / ld.N if _is_rigid(ld) else th_m[i] / ld.N - G[i] / ld.K_c
                for i, ld in enumerate(d.joints)
            ]
        )
    G = G_at(q)
    ff = ca.SX.zeros(4 * n)
    xs = []
    for i, ld in enumerate(d.joints):
        ff[4 * i + 2] = q[i]
        if _is_rigid(ld):
            # the T state holds the arm; the observer sees gravity as its load torque
            ff[4 * i] = G[i] / ld.N
            xs.append(ca.vertcat(th_m[i], 0, -G[i] / ld.J_tot))
            continue
        th_s = G[i] / ld.K_c
        ff[4 * i] = th_m[i]
        xs.append(ca.vertcat(th_m[i], 0, q[i], 0, -ld.K_c * th_s / ld.J_a))
    T_hold = ca.vertcat(*[G[i] / ld.N for i, ld in enumerate(d.joints)])
    m = sum(_layout(d).sizes)
    return ca.vertcat(ff, *xs, *xs, ca.DM.zeros(m)), T_hold


def _discrete_rigid_observer(
    ld: RigidJointDesign, Ts: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZOH-exact discrete observer of a rigid joint, error poles at ``exp(-2 pi f_gOB Ts)``^3.

    ``x_{k+1} = Phi x_k + Gamma T_k / J_T + L_d (theta_m,k - x_k[0])``, Ackermann in delta
    form as :func:`.observers.discrete_observer` does for the 5-state observer.
    """
    from scipy.linalg import expm

    A_o, B_o = _rigid_observer_model(ld)
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3] = A_o, B_o
    E = expm(M * Ts)
    Phi, Gam = E[:3, :3], E[:3, 3]
    p = (math.exp(-2 * math.pi * ld.f_gOB * Ts) - 1) / Ts
    return Phi, Gam, Ts * _place((Phi - np.eye(3)) / Ts, p)


def _discrete_observers(d: RobotMFCDesign, Ts: float) -> list:
    return [
        _discrete_rigid_observer(ld, Ts) if _is_rigid(ld) else discrete_observer(ld, Ts)
        for ld in d.joints
    ]


@dataclass(frozen=True)
class RobotController:
    """Discrete-time n-axis MFC at the servo period (the n-joint :class:`.DiscreteController`).

    Attributes
    ----------
    step
        ``mfc_step(state, theta_aref[n], theta_m[n]) -> (next_state, T_ref[n], diag)``.
    init
        ``mfc_init(theta_m[n]) -> state`` at rest at the measured angles.
    step_rel, init_rel
        The same with angles relative to a motor-side origin (as the 2-link controller's).
    ff_model
        ``mfc_ff_n``: the continuous closed FF loop (:func:`robot_ff_model_function`).
    observers
        ``mfc_obs_n(x_obs, T[n], theta_m[n]) -> x_obs_next``: the n discrete observers
        (5 states per flexible joint, 3 per rigid joint).
    n_state
        ``n_cont + n`` (+ ``2 n`` with ``delay=1``): continuous part (:func:`state_slices`,
        ``19 n`` for flexible joints), applied and FF torque of the last tick (delay 1), FF
        remainder of the last tick.
    diag_names, Ts, delay, design
        As in :class:`.DiscreteController`.
    """

    step: ca.Function
    init: ca.Function
    step_rel: ca.Function
    init_rel: ca.Function
    ff_model: ca.Function
    observers: ca.Function
    n_state: int
    diag_names: list[str]
    Ts: float
    delay: int
    design: RobotMFCDesign

    @property
    def n_cont(self) -> int:
        """Size of the continuous part of the state (:func:`state_slices`)."""
        return self.n_state - self.design.n * (1 + 2 * self.delay)


def robot_controller(d: RobotMFCDesign, Ts: float = 125e-6, *, delay: int = 0) -> RobotController:
    """Build the n-axis controller as one discrete step Function (see :func:`.discrete_controller`).

    Parameters
    ----------
    d
        The design.
    Ts
        Servo period [s].
    delay
        0 or 1 tick of computation delay.

    Returns
    -------
    RobotController
        The ``init`` and ``step`` Functions of the n-axis controller at the period ``Ts``.
    """
    if not (math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a positive number of seconds, got {Ts!r}")
    if delay not in (0, 1):
        raise ValueError(f"delay must be 0 or 1 tick, got {delay!r}")
    n = d.n
    lay = _layout(d)
    rig = [_is_rigid(ld) for ld in d.joints]
    n_cont = lay.sc + sum(lay.sizes)
    ns = n_cont + 2 * n * delay + n
    s = ca.SX.sym("state", ns)
    r = ca.SX.sym("theta_aref", n)
    th = ca.SX.sym("theta_m", n)
    xc = s[:n_cont]
    obs_d = _discrete_observers(d, Ts)
    A_ed = [Phi - np.outer(Ld, np.eye(Phi.shape[0])[0]) for Phi, _, Ld in obs_d]
    y_corr = ca.vertcat(
        *[
            -ca.mtimes(ca.DM((A_ed[i] - np.eye(lay.sizes[i]))[-1:, :]), lay.blk(xc, lay.sc, i))
            for i in range(n)
        ]
    )
    o = ca.SX.sym("origin", n)
    c = ca.SX.sym("c", n)
    tq = _torques_n(d, xc, r, th, y_corr, lay, org=(o, c), hold=(float(Ts), delay))
    T_new, diag = tq["T_ref"], tq["diag"]
    T_ff_new = tq["ff"]["T_ff"]
    T_on = s[n_cont : n_cont + n] if delay else T_new
    T_ff_on = s[n_cont + n : n_cont + 2 * n] if delay else T_ff_new
    # the FF model's input: the held (delayed) FF torque of a flexible joint; a rigid joint's
    # v = T'' of this tick (its torque is the model's state, sent to the drive as sampled)
    u_on = T_ff_on
    if any(rig):
        u_new = tq["ff"]["u_ff"]
        u_on = ca.vertcat(*[u_new[i] if rig[i] else T_ff_on[i] for i in range(n)])
    nl_prev = s[ns - n :]
    nl_rows = [4 * i + 3 for i in range(n)]
    if np.any(d.B_ff[nl_rows] != 0):
        raise ValueError("the FF model's torque must act on its motor rows only")
    A_nl = ca.DM(d.A_ff[nl_rows])
    xf = xc[: 4 * n]
    fx = ca.substitute(tq["ff"]["f_T"], tq["ff"]["T_sym"], u_on)
    nl = fx[nl_rows] - ca.mtimes(A_nl, xf)
    Psi, Psi2 = ff_etd_matrices(d.A_ff, Ts)
    xf_next = xf + ca.mtimes(ca.DM(Psi), fx) + ca.mtimes(ca.DM(Psi2[:, nl_rows]), nl - nl_prev)
    obs_next, ffobs_next, corr_next = [], [], []
    u_c = _corr_input_n(d, xc, lay, T_on - T_ff_on)
    for i, ld in enumerate(d.joints):
        Phi, Gam, Ld = (ca.DM(v) for v in obs_d[i])
        m = lay.sizes[i]
        xo, xs = lay.blk(xc, lay.so, i), lay.blk(xc, lay.sf, i)
        js = _in_scale(ld)
        th_mff = _ff_motor(ld, xf, i)[0]
        obs_next.append(ca.mtimes(Phi, xo) + Gam * T_on[i] / js + Ld * (th[i] - xo[0]))
        ffobs_next.append(ca.mtimes(Phi, xs) + Gam * T_ff_on[i] / js + Ld * (th_mff - xs[0]))
        corr_next.append(
            ca.mtimes(ca.DM(A_ed[i]), lay.blk(xc, lay.sc, i)) + ca.DM(np.eye(m)[m - 1]) * u_c[i]
        )
    x_next = ca.vertcat(xf_next, *obs_next, *ffobs_next, *corr_next)
    s_next = ca.vertcat(x_next, T_new, T_ff_new, nl) if delay else ca.vertcat(x_next, nl)
    outs = [s_next, T_new, diag]
    c_of_o = ca.vertcat(*[o[i] / ld.N for i, ld in enumerate(d.joints)])
    step, step_rel = _step_functions(outs, s, r, th, o, c, c_of_o)
    iters = _rest_iterations(d)
    xz = ca.SX.sym("xf", 4 * n)
    f0 = ca.substitute(
        tq["ff"]["f_T"], ca.vertcat(xf, tq["ff"]["T_sym"]), ca.vertcat(xz, ca.DM.zeros(n))
    )
    nl_of = ca.Function("ff_nl", [xz, c], [f0[nl_rows] - ca.mtimes(A_nl, xz)])
    init, init_rel = _init_functions(
        lambda th_m, c=None: _rest_state_n(d, th_m, iters, c=c),
        slice(0, 4 * n),
        nl_of,
        o,
        c_of_o,
        delay,
    )
    # the observers alone (for their poles and for a simulation's diagnostics)
    m_all = sum(lay.sizes)
    xo_all = ca.SX.sym("x_obs", m_all)
    Tn = ca.SX.sym("T", n)
    nxt = []
    for i, ld in enumerate(d.joints):
        Phi, Gam, Ld = (ca.DM(v) for v in obs_d[i])
        xo = lay.blk(xo_all, 0, i)
        nxt.append(ca.mtimes(Phi, xo) + Gam * Tn[i] / _in_scale(ld) + Ld * (th[i] - xo[0]))
    observers = ca.Function(
        "mfc_obs_n", [xo_all, Tn, th], [ca.vertcat(*nxt)], ["x_obs", "T", "theta_m"], ["x_next"]
    )
    return RobotController(
        step=step,
        init=init,
        step_rel=step_rel,
        init_rel=init_rel,
        ff_model=robot_ff_model_function(d),
        observers=observers,
        n_state=ns,
        diag_names=diag_names(d.names),
        Ts=float(Ts),
        delay=delay,
        design=d,
    )


def observer_error_matrices(d: RobotMFCDesign) -> list[np.ndarray]:
    """Per joint ``A_o - l C`` of the continuous observer (poles ``-2 pi f_gOB``).

    5-fold for a flexible joint, 3-fold for a rigid one.
    """
    out = []
    for ld in d.joints:
        if _is_rigid(ld):
            A, _ = _rigid_observer_model(ld)
            out.append(A - np.outer(np.array(ld.l), np.eye(3)[0]))
        else:
            out.append(_error_matrix(ld))
    return out


def observer_models(d: RobotMFCDesign) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per joint ``(A_o, B_o)`` of its observer's model.

    Eq. 3.64 (the isolated link plus the disturbance state) or the rigid joint's
    ``[theta_m, theta_m', u_d]`` model.
    """
    return [
        _rigid_observer_model(ld) if _is_rigid(ld) else _observer_numeric(ld) for ld in d.joints
    ]


def joint_antiresonances_hz(robot: Robot, pose: Sequence[float]) -> np.ndarray:
    """Return each joint's locked-motor anti-resonance at the pose [Hz].

    Each joint's locked-motor anti-resonance at the pose, ``sqrt(K_ci (M^-1)_ii) / 2 pi``
    [Hz] (the isolated 2-inertia link with ``J_a,i = 1/(M^-1)_ii``): a scale for the design
    frequencies. A rigid joint has none (NaN); its motor inertia is part of ``M``.
    """
    M0 = np.array(chain_functions(robot)["M"](list(pose)), float)
    if any(js.rigid for js in robot.joints):
        M0 = M0 + np.diag(_motor_inertia_diag(robot))
    d_inv = np.diag(np.linalg.inv(M0))
    return np.array(
        [
            math.nan if js.rigid else math.sqrt(js.K_c * di) / (2 * math.pi)
            for js, di in zip(robot.joints, d_inv, strict=True)
        ]
    )


def ff_frequency_response(
    d: RobotMFCDesign, f_hz: Sequence[float], *, gravity: bool = False, output: str = "theta_a"
) -> np.ndarray:
    """Return the frequency response of the closed FF loop linearized at the pose.

    ``H[k, i, j]``: theta_arefj -> theta_aiFF of the closed FF loop linearized at rest at
    the pose (:func:`robot_ff_linear`), at the frequencies ``f_hz``; ``output="T_ii"``:
    theta_arefj -> the own law's part of joint i's FF input (``T_ii`` of
    :func:`robot_ff_model_function`: a torque, or ``v = T''`` of a rigid joint).

    The state matrix is balanced first (diagonal similarity, :func:`scipy.linalg.matrix_balance`):
    its entries span ~1e-8..1e8 (motor rows carry the FF gains over J_m), and the unbalanced
    solve's rounding (cond ~4e8 for the UR5) would show as cross-talk of ~1e-11.
    """
    from scipy.linalg import matrix_balance

    if output not in ("theta_a", "T_ii"):
        raise ValueError(f"output must be 'theta_a' or 'T_ii', got {output!r}")
    A, B = robot_ff_linear(d, gravity=gravity)
    Ab, T = matrix_balance(A, permute=False)
    t = np.diag(T)
    Bb = B / t[:, None]
    rows = [4 * i + 2 for i in range(d.n)]
    C = D = None
    if output == "T_ii":
        C, D = _ff_output_linear(d, gravity)
    out = np.empty((len(f_hz), d.n, d.n), complex)
    I = np.eye(A.shape[0])
    for k, f in enumerate(f_hz):
        s = 2j * math.pi * float(f)
        X = np.linalg.solve(s * I - Ab, Bb) * t[:, None]
        out[k] = X[rows, :] if C is None else C @ X + D
    return out


def _ff_output_linear(d: RobotMFCDesign, gravity: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(C, D)`` of ``T_ii`` linearized at the rest state of :func:`robot_ff_linear`."""
    rob = d.robot if gravity else replace(d.robot, gravity=np.zeros(3))
    f = robot_ff_model_function(d, gravity=gravity)
    x = ca.SX.sym("x", 4 * d.n)
    r = ca.SX.sym("r", d.n)
    y = f(x, r)[1]
    J = ca.Function("mfc_ffout_n", [x, r], [ca.jacobian(y, x), ca.jacobian(y, r)])
    G = np.array(chain_functions(rob)["G"](list(d.pose))).ravel()
    x0 = np.zeros(4 * d.n)
    for i, ld in enumerate(d.joints):
        x0[4 * i] = G[i] / ld.N if _is_rigid(ld) else ld.N * (d.pose[i] + G[i] / ld.K_c)
        x0[4 * i + 2] = d.pose[i]
    C, D = (np.array(v) for v in J(x0, list(d.pose)))
    return C, D


def _circle_poly_error(A: np.ndarray, root: float, order: int, radii: Sequence[float]) -> float:
    """Return the relative error of ``A``'s characteristic polynomial on circles around ``root``.

    ``max |det(zI - A) / (z - root)^order - 1|`` on circles around ``root`` (no eigenvalues:
    the 5-fold root is ill-conditioned, its char. polynomial is not).
    """
    err = 0.0
    for rad in radii:
        for phi in np.linspace(0.1, 2 * math.pi, 9):
            z = root + rad * np.exp(1j * phi)
            ratio = np.linalg.det(z * np.eye(A.shape[0]) - A) / (z - root) ** order
            err = max(err, abs(ratio - 1))
    return float(err)


def observer_pole_errors(d: RobotMFCDesign, Ts: float = 125e-6) -> tuple[float, float]:
    """Return the largest error of the observers' characteristic polynomials over the joints.

    Largest error of the observers' characteristic polynomials, continuous
    ``(s + 2 pi f_gOB)^m`` and ZOH-discrete ``(z - exp(-2 pi f_gOB Ts))^m`` (``m`` = 5 for a
    flexible joint, 3 for a rigid one), over the joints (relative, on circles of radius 0.5,
    1.3 and 3 times the root; 0.05 around the z root).
    """
    e_c = e_d = 0.0
    for ld, A_e, (Phi, _, Ld) in zip(
        d.joints, observer_error_matrices(d), _discrete_observers(d, Ts), strict=True
    ):
        eta = 2 * math.pi * ld.f_gOB
        m = A_e.shape[0]
        e_c = max(e_c, _circle_poly_error(A_e, -eta, m, (0.5 * eta, 1.3 * eta, 3 * eta)))
        z0 = math.exp(-eta * Ts)
        e_d = max(e_d, _circle_poly_error(Phi - np.outer(Ld, np.eye(m)[0]), z0, m, (0.05,)))
    return e_c, e_d


def discrete_observer_gains(d: RobotMFCDesign, Ts: float = 125e-6) -> list[np.ndarray]:
    """Per joint the ZOH-exact discrete observer's gain ``L_d`` (5 flexible, 3 rigid)."""
    return [Ld for _, _, Ld in _discrete_observers(d, Ts)]
