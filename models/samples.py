"""Seeded random samples of the arm model's inputs, for identity checks.

The check rows (:mod:`servoforge.checks`) and the tests evaluate identities of the arm model
(Lagrange against Eq. 3.23, energy twins, passivity, ...) at random states and parameter
sets; one generator keeps their draws the same.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .arm import ARM_P

__all__ = ["ArmSample", "random_arm_values", "random_arm_samples"]


class ArmSample(NamedTuple):
    """One random arm state and parameter set.

    Attributes
    ----------
    q, dq
        Link angles [rad] and speeds [rad/s], shape (2,).
    p
        Arm parameter vector in :data:`~servoforge.models.arm.ARM_P` order.
    values
        The same parameters by name.
    """

    q: np.ndarray
    dq: np.ndarray
    p: np.ndarray
    values: dict[str, float]


def random_arm_values(
    rng: np.random.Generator,
    *,
    mass: tuple[float, float] = (0.5, 10.0),
    length: tuple[float, float] = (0.1, 1.0),
    com_fraction: tuple[float, float] = (0.0, 1.0),
    inertia: tuple[float, float] = (0.0, 0.2),
    g: float = 9.81,
) -> dict[str, float]:
    """Return one uniform draw of the arm parameters.

    One uniform draw of the arm parameters (:class:`~servoforge.models.params.ArmParams`
    fields).

    Parameters
    ----------
    rng
        The generator drawn from (in the order l_L, l_U, m_L, m_U, l_gL, l_gU, I_L, I_U).
    mass
        Range of m_L and m_U [kg].
    length
        Range of l_L and l_U [m].
    com_fraction
        Range of l_gL / l_L and l_gU / l_U (centre of mass along the link).
    inertia
        Range of I_L and I_U [kg m^2].
    g
        Gravity [m/s^2].

    Returns
    -------
    dict
        Parameter name -> value.
    """
    l_L, l_U = rng.uniform(*length, 2)
    return {
        "m_L": float(rng.uniform(*mass)),
        "m_U": float(rng.uniform(*mass)),
        "l_L": float(l_L),
        "l_U": float(l_U),
        "l_gL": float(rng.uniform(*com_fraction) * l_L),
        "l_gU": float(rng.uniform(*com_fraction) * l_U),
        "I_L": float(rng.uniform(*inertia)),
        "I_U": float(rng.uniform(*inertia)),
        "g": g,
    }


def random_arm_samples(n: int, seed: int) -> list[ArmSample]:
    """Return ``n`` seeded random arm states and parameter sets.

    ``n`` seeded random arm states and parameter sets (default ranges of
    :func:`random_arm_values`, I_L, I_U > 0 so every term shows; q uniform in [-pi, pi],
    dq in [-5, 5] rad/s).

    Parameters
    ----------
    n
        Number of samples.
    seed
        Seed of :func:`numpy.random.default_rng`; the first ``k`` samples of a seed do not
        depend on ``n``.

    Returns
    -------
    list of ArmSample
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a = random_arm_values(rng)
        p = np.array([a[name] for name in ARM_P])
        q = rng.uniform(-math.pi, math.pi, 2)
        dq = rng.uniform(-5.0, 5.0, 2)
        out.append(ArmSample(q, dq, p, a))
    return out
