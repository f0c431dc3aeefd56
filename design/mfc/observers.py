"""Disturbance observers of the MFC (thesis Eqs. 3.64-3.67), continuous and discrete.

The observer matrices and gains come from :mod:`.gains`; here they are made numeric for a
:class:`~.design.LinkDesign`, with the continuous error dynamics (the observer's own
``T_d -> T_d-hat`` response, used for the coupling filters) and the ZOH-exact discrete observer
with pole-mapped gains that the sampled controller of :mod:`.controllers` runs.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .design import LinkDesign
from .gains import observer_matrices

__all__ = ["discrete_observer"]


def _observer_numeric(ld: LinkDesign) -> tuple[np.ndarray, np.ndarray]:
    A_o, B_o, _ = observer_matrices(ld.J_m, ld.K_c, ld.N, ld.J_a)
    return np.array(ca.DM(A_o)), np.array(ca.DM(B_o)).ravel()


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

    Parameters
    ----------
    ld
        One link's design (its ``J_m``, the observer's continuous model and ``f_gOB``).
    Ts
        Sampling period [s].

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
