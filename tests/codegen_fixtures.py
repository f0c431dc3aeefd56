"""A small controller Function with the MFC's signature, for the library tests only.

Not a controller design: a reference filter + PD on the motor angle + a gravity-like
``sin`` term (so the trig path of the single-precision code is exercised) and an internal
saturation, with ``init`` at the measured angles (bumpless). ``poison`` adds a term that is
NaN when ``theta_m[0] > poison`` (and +Inf when ``theta_m[1] > poison``), to test the safety
logic of the C layer.
"""

from __future__ import annotations

import casadi as ca

from servoforge.codegen.library import ControllerFunctions

TS = 125e-6
GEAR = (120.0, 80.0)


def fixture_controller(poison: float | None = None, tmax: float = 2.0) -> ControllerFunctions:
    th = ca.SX.sym("theta_m", 2)
    s = ca.SX.sym("state", 4)
    ar = ca.SX.sym("theta_aref", 2)
    N = ca.DM(list(GEAR))
    alpha = 0.2
    ref = s[2:4] + alpha * (N * ar - s[2:4])
    vel = (th - s[0:2]) / TS
    T = 2e-2 * (ref - th) - 2e-4 * vel + 0.05 * ca.sin(ar)
    if poison is not None:
        T[0] = T[0] + 0 * ca.log(poison - th[0])
        T[1] = T[1] + ca.exp(1e3 * (th[1] - poison))
    T = ca.fmin(ca.fmax(T, -tmax), tmax)
    step = ca.Function(
        "mfc_step",
        [s, ar, th],
        [ca.vertcat(th, ref), T, ca.vertcat(ref, vel)],
        ["state", "theta_aref", "theta_m"],
        ["next_state", "T_ref", "diag"],
    )
    init = ca.Function("mfc_init", [th], [ca.vertcat(th, th)], ["theta_m"], ["state"])
    return ControllerFunctions(
        init, step, 4, ("ref_L", "ref_U", "vel_L", "vel_U"), "test fixture (not a design)"
    )
