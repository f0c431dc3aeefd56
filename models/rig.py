"""The fixed-load friction rig of thesis Eq. 4.13 (and the free axis of Eq. 4.11, K_C = 0).

J_m theta'' = T_ref - K_C theta - T_fr: one motor whose gear spring is tied to a fixed load.
With LuGre friction the state is ``x = [theta, omega, z]``; with a classical model simulated by
Karnopp's stick-slip treatment it is ``x = [theta, omega]``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .friction import FRICTION_P, karnopp_expr, lugre_expr
from .params import RigParams

__all__ = ["RIG_P", "rig_vector", "rig_lugre_function", "rig_karnopp_function"]

#: Layout of the rig parameter vector.
RIG_P: tuple[str, ...] = ("J_m", "K_C")


def rig_vector(rig: RigParams) -> np.ndarray:
    """Numeric rig vector ``[J_m, K_C]``."""
    return np.array([rig.J_m, rig.K_C], dtype=float)


def rig_lugre_function(*, printed_eq46: bool = False) -> ca.Function:
    """``rig_lugre: (x, T_ref, p_rig, p_fric) -> (xdot, T_fr)``, Eq. 4.13 with LuGre friction.

    ``x = [theta, omega, z]`` (motor angle, velocity, bristle deflection), SI units.
    """
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("T_ref")
    pr = ca.SX.sym("p_rig", len(RIG_P))
    pf = ca.SX.sym("p_fric", len(FRICTION_P))
    theta, omega, z = x[0], x[1], x[2]
    dz, t_fr = lugre_expr(z, omega, pf, printed_eq46=printed_eq46)
    acc = (u - pr[1] * theta - t_fr) / pr[0]
    return ca.Function(
        "rig_lugre",
        [x, u, pr, pf],
        [ca.vertcat(omega, acc, dz), t_fr],
        ["x", "T_ref", "p_rig", "p_fric"],
        ["xdot", "T_fr"],
    )


def rig_karnopp_function(*, slip: str = "stribeck") -> ca.Function:
    """``rig_karnopp: (x, T_ref, p_rig, p_fric, band) -> (xdot, T_fr)`` with a classical model.

    ``x = [theta, omega]``; ``band = [dv, tau_stick]``. Karnopp's band |omega| < dv holds the
    body when the other torques stay below T_S. Plain Karnopp leaves whatever small velocity
    the body entered the band with, so the body would creep; the stick friction here adds
    J omega / tau_stick so the residual velocity decays with time constant ``tau_stick``
    (still bounded by T_S, so break-away is unchanged).
    """
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("T_ref")
    pr = ca.SX.sym("p_rig", len(RIG_P))
    pf = ca.SX.sym("p_fric", len(FRICTION_P))
    band = ca.SX.sym("band", 2)
    theta, omega = x[0], x[1]
    t_ext = u - pr[1] * theta + pr[0] * omega / band[1]
    t_fr = karnopp_expr(omega, t_ext, pf, band[0], slip=slip)
    acc = (u - pr[1] * theta - t_fr) / pr[0]
    return ca.Function(
        "rig_karnopp",
        [x, u, pr, pf, band],
        [ca.vertcat(omega, acc), t_fr],
        ["x", "T_ref", "p_rig", "p_fric", "band"],
        ["xdot", "T_fr"],
    )
