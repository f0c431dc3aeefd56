"""Presets keep the promises their ``assumptions`` make (values the thesis does not print)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from servoforge.models.friction import friction_vector
from servoforge.models.integrate import integrate_ode
from servoforge.models.paramset import load_preset
from servoforge.models.rig import rig_lugre_function, rig_vector


def test_axis_b_K_C_reproduces_the_32pct_sine_peak():
    """axis-b states K_C was calibrated so a 2 Hz, 32 % rated sine from rest (3 periods)
    peaks at the 0.61 rad the thesis simulated (Sec. 4.4.1)."""
    ps = load_preset("axis-b")
    t0 = 0.32 * ps.rig.rated_torque
    t = np.linspace(0.0, 1.5, 6001)
    x = integrate_ode(
        rig_lugre_function(),
        [0.0, 0.0, 0.0],
        t,
        u=lambda s: t0 * ca.sin(2 * np.pi * 2.0 * s),
        params=[rig_vector(ps.rig), friction_vector(ps.friction)],
        rtol=1e-9,
        atol=1e-12,
    )
    # 1 %: the preset rounds K_C to 4 digits; the peak scales about as 1/K_C
    assert np.max(np.abs(x[:, 0])) == pytest.approx(0.61, rel=1e-2)
