"""The NLS fit through a declared P/PI cascade (``[rig.NAME.loop] type = "p-pi"``).

An independent simulator: a rigid linear LuGre axis (2 kg) driven sample by sample by a
discrete P position / PI velocity drive that reads a 5e-8 m encoder (its quantization inside
the loop, as a real drive sees it), the held force integrated by CVODES (rtol 1e-10), logged
at 1 kHz with 0.2 N force noise. The fit's own model is the Radau sub-steps of
:func:`servoforge.identify.nls.steps.cascade_log_function` on unquantized positions.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from servoforge.cli import main
from servoforge.identify.manifest import CascadeSpec
from servoforge.identify.nls.steps import cascade_log_function
from servoforge.models.friction import friction_vector
from servoforge.models.params import LuGreParams
from servoforge.models.rig import rig_lugre_function

MASS, DT, Q, NOISE = 2.0, 1e-3, 5e-8, 0.2  # kg, s, encoder quantum [m], force noise [N]
LUGRE = LuGreParams(Tc=10.0, Ts=12.0, sigma2=50.0, vs=0.02, sigma0=1e5, sigma1=300.0, offset=2.0)
DRIVE = CascadeSpec(kp=60.0, kv=600.0, ti=0.02, kff=1.0, tf=0.001)
TONES = ((0.7, 0.01), (4.7, 0.002), (11.3, 0.001))  # multisine reference: [Hz], [m]
TRUTH = {
    "Tc": LUGRE.Tc, "Ts": LUGRE.Ts, "sigma2": LUGRE.sigma2, "vs": LUGRE.vs,
    "sigma0": LUGRE.sigma0, "sigma1": LUGRE.sigma1, "offset@axis": LUGRE.offset,
    "J_m@axis": MASS,
}  # fmt: skip


def _reference(t: np.ndarray) -> np.ndarray:
    """The multisine, faded in from rest by a smoothstep over 0.05-0.35 s."""
    w = np.clip((t - 0.05) / 0.3, 0.0, 1.0)
    w = w * w * (3 - 2 * w)
    return w * sum(a * np.sin(2 * math.pi * hz * (t - 0.05)) for hz, a in TONES)


def simulate_ppi_axis(path: Path, *, n: int = 4000, quantized: bool = True, noise: float = NOISE):
    """Write the log; return (t, state, force, reference). The drive as CascadeSpec states it."""
    x, F = ca.SX.sym("x", 3), ca.SX.sym("F")
    xdot = rig_lugre_function()(x, F, ca.DM([MASS, 0.0]), friction_vector(LUGRE))[0]
    integ = ca.integrator(
        "I", "cvodes", {"x": x, "p": F, "ode": xdot}, 0.0, DT, {"abstol": 1e-12, "reltol": 1e-10}
    )
    t = np.arange(n) * DT
    r = _reference(t)
    xs, fs = np.zeros((n, 3)), np.zeros(n)
    xk = np.zeros(3)  # at rest, the bristles unloaded: the drive holds exactly the offset
    i_state = LUGRE.offset * DRIVE.ti / DRIVE.kv
    a_f = math.exp(-DT / DRIVE.tf)

    def measure(v: float) -> float:
        return round(v / Q) * Q if quantized else v

    x_prev, vf = measure(0.0), 0.0
    for k in range(n):
        xs[k] = xk
        xm = measure(float(xk[0]))
        vf = a_f * vf + (1 - a_f) * ((xm - x_prev) / DT if k else 0.0)
        x_prev = xm
        dr = (r[k] - r[k - 1]) / DT if k else 0.0
        e = DRIVE.kp * (r[k] - xm) + DRIVE.kff * dr - vf
        fs[k] = DRIVE.kv * e + DRIVE.kv / DRIVE.ti * i_state
        i_state += e * DT
        xk = np.array(integ(x0=xk, p=fs[k])["xf"]).ravel()
    rng = np.random.default_rng(3)
    pos = np.round(xs[:, 0] / Q) * Q
    fm = fs + noise * rng.standard_normal(n)
    rows = "\n".join(
        f"{a:.6f},{b:.10f},{c:.5f},{d:.10f}" for a, b, c, d in zip(t, pos, fm, r, strict=True)
    )
    path.write_text("time,position,torque,position_ref\n" + rows + "\n")
    return t, xs, fs, r


def _model_positions(r: np.ndarray, m: int) -> np.ndarray:
    n = r.size
    f = cascade_log_function(n - 1, m, DRIVE, sens=False, rest=True)
    dr = np.concatenate([[0.0], np.diff(r) / DT])
    pf = np.array(friction_vector(LUGRE)).ravel()
    i0 = LUGRE.offset * DRIVE.ti / DRIVE.kv
    out = f(0.0, r[None, :-1], dr[None, :-1], np.full((1, n - 1), DT), i0, [MASS, 0.0], pf,
            LUGRE.offset)  # fmt: skip
    return np.array(out[0]).ravel()


def test_cascade_model_agrees_with_the_independent_drive_simulation(tmp_path):
    """At the truth and without the encoder in the loop, the fit's drive model follows the
    CVODES simulation to 0.3 quantum (max; 2.4e-9 m RMS over 2 s, 25 mm of travel) at its 4
    sub-steps per 1 ms, and the error falls with the Radau order when the sub-steps double
    (measured 5.4x; order 3 gives 8x asymptotically, > 4x asked)."""
    _, xs, _, r = simulate_ppi_axis(tmp_path / "run.csv", n=2000, quantized=False, noise=0.0)
    e4 = np.abs(_model_positions(r, 4) - xs[1:, 0]).max()
    e8 = np.abs(_model_positions(r, 8) - xs[1:, 0]).max()
    assert e4 < 0.5 * Q
    assert e4 / e8 > 4.0


def test_cascade_sensitivity_matches_finite_differences():
    """d theta / d [J_m, T_C, sigma_1] of the drive model (IFT at the Radau stages plus the
    held force's own sensitivity) against forward differences of relative step 1e-6: within
    1e-5 of the largest entry (the differences' truncation error is ~1e-6 of it)."""
    n = 400
    r = _reference(np.arange(n + 1) * DT)
    dr = np.concatenate([[0.0], np.diff(r) / DT])
    f = cascade_log_function(n, 4, DRIVE, sens=True, rest=True)
    pr = np.array([MASS, 0.0])
    pf = np.array(friction_vector(LUGRE)).ravel()
    i0 = LUGRE.offset * DRIVE.ti / DRIVE.kv
    base = (r[None, :n], dr[None, :n], np.full((1, n), DT), i0)
    th, dth = (np.array(v) for v in f(0.0, *base, pr, pf, LUGRE.offset))
    P = np.concatenate([pr, pf])
    from servoforge.models.friction import FRICTION_P

    for j in (0, 2 + FRICTION_P.index("Tc"), 2 + FRICTION_P.index("sigma1")):
        h = 1e-6 * abs(P[j])
        Pp = P.copy()
        Pp[j] += h
        thp = np.array(f(0.0, *base, Pp[:2], Pp[2:], LUGRE.offset)[0])
        fd = ((thp - th) / h).ravel()
        assert np.abs(dth[:, j]).max() > 0
        np.testing.assert_allclose(fd, dth[:, j], rtol=0, atol=1e-5 * np.abs(dth[:, j]).max())


def _manifest(folder: Path, loop: bool) -> Path:
    text = (
        '[meta]\nname = "axis"\n\n[rig.axis]\nJ_m = 1.5\nK_C = 0.0\nunits = "linear"\n'
        + (
            f'\n[rig.axis.loop]\ntype = "p-pi"\nkp = {DRIVE.kp}\nkv = {DRIVE.kv}\n'
            f"ti = {DRIVE.ti}\nkff = {DRIVE.kff}\ntf = {DRIVE.tf}\n"
            if loop
            else ""
        )
        + '\n[[log]]\nfiles = ["run.csv"]\nkind = "closed_loop_run"\nrig = "axis"\n\n'
        '[fit]\noffset = true\ninertia = true\nsigma0 = "constant"\n'
    )
    (folder / "manifest.toml").write_text(text)
    return folder / "manifest.toml"


@pytest.fixture(scope="module")
def ppi_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("ppi")
    simulate_ppi_axis(d / "run.csv")
    return d


def _fit(folder: Path, loop: bool, out: Path) -> dict:
    man = _manifest(folder, loop)
    rc = main(["identify", str(man), "--out", str(out), "--method", "nls", "--quiet",
               "--no-plots"])  # fmt: skip
    assert rc == 0
    return json.loads((out / "report.json").read_text())


def test_declared_cascade_fit_recovers_the_axis(ppi_log, tmp_path):
    """Through the declared cascade (position residual, no start values: IDIM-IV starts)
    every parameter is within 0.5 % and 3 SE of the truth (measured: all within 0.34 % and
    1.2 SE, the mass -0.0001 %); the offset's SE carries the held force's error (with
    integral action the position sees the offset only against the integrator's start: 0.03 N,
    not the 2.4e-4 N the residuals alone would give)."""
    rep = _fit(ppi_log, True, tmp_path / "out")
    nls = rep["nls"]
    f = nls["fits"]["constant"]
    assert f["residual_rms_by_kind"]["closed_loop_run"]["unit"] == "m"
    assert all(w.find("torque residual along the measured") < 0 for w in rep["warnings"])
    for name, truth in TRUTH.items():
        p = f["parameters"][name]
        err = p["estimate"] - truth
        assert abs(err / truth) < 5e-3, (name, p["estimate"])
        assert abs(err) < 3 * p["standard_error"], (name, p["estimate"], p["standard_error"])
    assert f["parameters"]["offset@axis"]["standard_error"] > 0.01


def test_undeclared_cascade_is_warned_about(ppi_log, tmp_path):
    """The same log without the loop: the torque residual along the measured motion puts
    sigma_1 more than 10 SE off (measured +22 %, 48 SE; the mass +0.75 %, 5.8 SE), and the
    result says so and what to declare."""
    rep = _fit(ppi_log, False, tmp_path / "out")
    f = rep["nls"]["fits"]["constant"]
    s1 = f["parameters"]["sigma1"]
    assert abs(s1["estimate"] - LUGRE.sigma1) > 10 * s1["standard_error"]
    assert any("declare the loop" in w and "p-pi" in w for w in rep["warnings"])
