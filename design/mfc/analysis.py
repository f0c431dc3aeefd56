"""Linear analysis of the MFC loop: discrete spectral radius over parameter errors, Bode data.

The plant is the nonlinear plant of :mod:`servoforge.models.plant` linearized at its rest state
at the design pose (gravity included), discretized **exactly** by ZOH over the servo period
(``expm`` of the augmented matrix); the controller is the discrete step Function itself,
linearized by CasADi at its rest state. The measured motor angle is taken unquantized and
the computation delay of the controller (``delay=1``) is part of its state. The spectral
radius of the closed-loop transition matrix decides stability (< 1).

Parameter errors of the plant (the controller keeps its nominal design): ``K_c`` of both
links scaled by ``1 + e_K``; the load inertia scaled by ``1 + e_J`` by scaling the masses and
centroidal inertias of both links (``M`` scales exactly, at every pose; gravity scales too).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
from scipy.linalg import expm

from ...models.paramset import ParameterSet
from ...models.plant import linearize
from .controllers import DiscreteController, continuous_controller

__all__ = [
    "scaled_plant",
    "closed_loop_matrix",
    "spectral_radius",
    "controller_rest_angles",
    "RobustnessGrid",
    "robustness_grid",
    "continuous_closed_loop",
    "bode_data",
]


def scaled_plant(ps: ParameterSet, e_K: float = 0.0, e_J: float = 0.0) -> ParameterSet:
    """Plant parameters with spring and inertia errors (fractions, e.g. 0.2 for +20 %)."""
    a = ps.arm
    s = 1.0 + e_J
    arm = replace(a, m_L=s * a.m_L, m_U=s * a.m_U, I_L=s * a.I_L, I_U=s * a.I_U)
    jL, jU = ps.joint("L"), ps.joint("U")
    return ps.replace(
        arm=arm,
        joint_L=replace(jL, K_c=(1 + e_K) * jL.K_c),
        joint_U=replace(jU, K_c=(1 + e_K) * jU.K_c),
    )


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization (Ad, Bd) of x' = A x + B u over Ts (one expm)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * Ts)
    return E[:n, :n], E[:n, n:]


_LIN_CACHE: dict[int, tuple[DiscreteController, tuple[np.ndarray, ...]]] = {}


def _controller_lin(ctrl: DiscreteController) -> tuple[np.ndarray, ...]:
    """Jacobians of the controller step at rest (cached per controller object)."""
    hit = _LIN_CACHE.get(id(ctrl))
    if hit is not None and hit[0] is ctrl:
        return hit[1]
    d = ctrl.design
    th0 = controller_rest_angles(ctrl)
    s0 = np.array(ctrl.init(th0)).ravel()
    s = ca.SX.sym("s", ctrl.n_state)
    th = ca.SX.sym("th", 2)
    s1, _, diag = ctrl.step(s, list(d.pose), th)
    T = diag[-2:]  # the unsaturated command (the loop is analysed inside the limits)
    jac = ca.Function(
        "mfc_lin",
        [s, th],
        [ca.jacobian(s1, s), ca.jacobian(s1, th), ca.jacobian(T, s), ca.jacobian(T, th)],
    )
    out = tuple(np.array(v) for v in jac(s0, th0))
    if len(_LIN_CACHE) > 16:
        _LIN_CACHE.clear()
    _LIN_CACHE[id(ctrl)] = (ctrl, out)
    return out


def closed_loop_matrix(plant_ps: ParameterSet, ctrl: DiscreteController) -> np.ndarray:
    """Transition matrix of the linearized sampled closed loop (plant 8 + controller states)."""
    d = ctrl.design
    A, B, _, _ = linearize(plant_ps, d.pose)
    Ad, Bd = zoh(A, B, ctrl.Ts)
    Fs, Fth, Gs, Gth = _controller_lin(ctrl)
    C = np.zeros((2, 8))
    C[0, 0] = C[1, 4] = 1.0
    n = ctrl.n_state
    if ctrl.delay:
        # the torque on the plant during this tick is the one stored in the state
        from .controllers import N_CONT

        Tsel = np.zeros((2, n))
        Tsel[:, N_CONT : N_CONT + 2] = np.eye(2)
        top = np.hstack([Ad, Bd @ Tsel])
    else:
        top = np.hstack([Ad + Bd @ Gth @ C, Bd @ Gs])
    bot = np.hstack([Fth @ C, Fs])
    return np.vstack([top, bot])


def controller_rest_angles(ctrl: DiscreteController) -> np.ndarray:
    """Motor angles at which the controller's FF model rests at the design pose.

    ``theta_m = N (theta_a + G(theta_a)/K_c)`` with the design's nominal arm and springs: the
    controller is linearized there (it is linear apart from the FF model's gravity, so the
    plant's own rest angles would do as well up to second order).
    """
    from ...models.arm import arm_functions

    d = ctrl.design
    G = np.array(arm_functions()["G"](list(d.pose), list(d.p_arm))).ravel()
    return np.array([ld.N * (d.pose[i] + G[i] / ld.K_c) for i, ld in enumerate(d.links)])


def spectral_radius(plant_ps: ParameterSet, ctrl: DiscreteController) -> float:
    """Largest eigenvalue magnitude of :func:`closed_loop_matrix`."""
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(plant_ps, ctrl)))))


@dataclass(frozen=True)
class RobustnessGrid:
    """Spectral radius over spring and inertia errors.

    Attributes
    ----------
    e_K, e_J
        Error fractions of the grid axes.
    rho
        ``(len(e_J), len(e_K))`` spectral radii.
    """

    e_K: np.ndarray
    e_J: np.ndarray
    rho: np.ndarray

    @property
    def max_spectral_radius(self) -> float:
        """Largest spectral radius over the grid (< 1: stable at every grid point)."""
        return float(np.max(self.rho))

    def bounds(self) -> dict[str, float | int]:
        """Return the grid's error ranges (fractions) and sizes.

        The keys: ``e_K_min``, ``e_K_max``, ``n_K``, ``e_J_min``, ``e_J_max``, ``n_J``.
        """
        return {
            "e_K_min": float(np.min(self.e_K)),
            "e_K_max": float(np.max(self.e_K)),
            "n_K": int(self.e_K.size),
            "e_J_min": float(np.min(self.e_J)),
            "e_J_max": float(np.max(self.e_J)),
            "n_J": int(self.e_J.size),
        }

    def boundary(self) -> list[tuple[float, float | None, float | None]]:
        """Per inertia error: the smallest and largest stable spring error on the grid."""
        out = []
        for i, ej in enumerate(self.e_J):
            ok = self.e_K[self.rho[i] < 1.0]
            out.append(
                (
                    float(ej),
                    float(ok.min()) if ok.size else None,
                    float(ok.max()) if ok.size else None,
                )
            )
        return out


def robustness_grid(
    ps: ParameterSet,
    ctrl: DiscreteController,
    e_K: np.ndarray | None = None,
    e_J: np.ndarray | None = None,
) -> RobustnessGrid:
    """Spectral radius of the sampled loop over a grid of plant errors (default -30..30 %)."""
    e_K = np.linspace(-0.3, 0.3, 13) if e_K is None else np.asarray(e_K, float)
    e_J = np.linspace(-0.3, 0.3, 13) if e_J is None else np.asarray(e_J, float)
    rho = np.array([[spectral_radius(scaled_plant(ps, k, j), ctrl) for k in e_K] for j in e_J])
    return RobustnessGrid(e_K, e_J, rho)


def continuous_closed_loop(
    plant_ps: ParameterSet, ctrl: DiscreteController
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Linearized continuous closed loop (plant + continuous controller) at the design pose.

    Returns ``(A, B_ref, B_load, C)``: state matrix, inputs ``theta_aref`` (2) and external load
    torques (2), output the two load angles.
    """
    d = ctrl.design
    cc = continuous_controller(d)
    A_p, B_p, x0, u0 = linearize(plant_ps, d.pose)
    from ...models.arm import arm_functions, arm_vector

    Minv = np.linalg.inv(np.array(arm_functions()["M"](list(d.pose), arm_vector(plant_ps.arm))))
    E = np.zeros((8, 2))
    E[3], E[7] = Minv[0], Minv[1]
    s0 = np.array(ctrl.init(controller_rest_angles(ctrl))).ravel()[: cc.n_state]
    xc = ca.SX.sym("xc", cc.n_state)
    xp = ca.SX.sym("xp", 8)
    r = ca.SX.sym("r", 2)
    th = ca.vertcat(xp[0], xp[4])
    T = cc.output(xc, r, th)[1][-2:]  # unsaturated command
    dxp = ca.mtimes(ca.DM(A_p), xp - x0) + ca.mtimes(ca.DM(B_p), T - ca.DM(u0))
    dxc = cc.rhs(xc, r, th, T)
    z = ca.vertcat(xp, xc)
    f = ca.vertcat(dxp, dxc)
    J = ca.Function("J", [z, r], [ca.jacobian(f, z), ca.jacobian(f, r)])
    A, Br = (np.array(v) for v in J(np.r_[x0, s0], list(d.pose)))
    Bl = np.vstack([E, np.zeros((cc.n_state, 2))])
    C = np.zeros((2, A.shape[0]))
    C[0, 2] = C[1, 6] = 1.0
    return A, Br, Bl, C


def bode_data(
    plant_ps: ParameterSet, ctrl: DiscreteController, f_hz: np.ndarray
) -> dict[str, np.ndarray]:
    """Magnitudes of the linearized continuous loop over ``f_hz``.

    Returns keys ``"track_L"``, ``"track_U"`` (theta_arefi -> theta_ai, [-]) and
    ``"dist_L"``, ``"dist_U"`` (load torque on link i -> theta_ai, [rad/(N m)]).
    """
    A, Br, Bl, C = continuous_closed_loop(plant_ps, ctrl)
    out = {k: np.empty(f_hz.size) for k in ("track_L", "track_U", "dist_L", "dist_U")}
    n = A.shape[0]
    for k, f in enumerate(f_hz):
        s = 2j * np.pi * f
        X = np.linalg.solve(s * np.eye(n) - A, np.hstack([Br, Bl]))
        H = C @ X
        out["track_L"][k], out["track_U"][k] = abs(H[0, 0]), abs(H[1, 1])
        out["dist_L"][k], out["dist_U"][k] = abs(H[0, 2]), abs(H[1, 3])
    return out
