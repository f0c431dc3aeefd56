"""The classical model of Eq. 4.3 fitted by the NLS machinery (``identify --model classical``),
and the rigid linear axis under a PD position loop (CVODES-simulated, not the fit's own model)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from servoforge.cli import main
from servoforge.models.friction import friction_vector, stribeck_smooth_expr
from servoforge.models.integrate import integrate_ode
from servoforge.models.params import LuGreParams, StribeckParams
from servoforge.models.paramset import load_parameter_file
from servoforge.models.rig import rig_lugre_function

MASS, KP, KD = 2.0, 2e4, 400.0
Q, NOISE = 1e-6, 0.2  # encoder quantum [m], force noise [N] (seeded)
TONES = ((0.7, 0.01), (4.7, 0.002), (11.3, 0.001))  # multisine reference: [Hz], [m]
CLASSICAL = StribeckParams(Tc=10.0, Ts=12.0, sigma2=50.0, vs=0.02, offset=2.0)
LUGRE = LuGreParams(Tc=10.0, Ts=12.0, sigma2=50.0, vs=0.02, sigma0=1e5, sigma1=300.0, offset=2.0)
#: sgn(v) of the simulated classical rig: tanh(v / 1e-5), 50x sharper than the fit's v_eps
SIM_VEPS = 1e-5


def simulate_pd_axis(fr, path: Path, *, n: int = 4000, seed: int = 8) -> None:
    """A rigid axis (K_C = 0, mass 2 kg) under a PD loop tracking a 3-tone multisine,
    integrated by CVODES (rtol 1e-9), logged at 1 kHz: position rounded to 1 um, force plus
    0.2 N white noise. LuGre friction (state z), or the classical Eq. 4.3 with sgn(v)
    smoothed over 1e-5 m/s."""
    t = ca.SX.sym("t")
    ref = sum(a * ca.sin(2 * math.pi * hz * t) for hz, a in TONES)
    dref = sum(a * 2 * math.pi * hz * ca.cos(2 * math.pi * hz * t) for hz, a in TONES)
    pf = friction_vector(fr)
    nx = 3 if isinstance(fr, LuGreParams) else 2
    x = ca.SX.sym("x", nx)
    force = KP * (ref - x[0]) + KD * (dref - x[1])
    if nx == 3:
        xdot = rig_lugre_function()(x, force, ca.DM([MASS, 0.0]), pf)[0]
    else:
        tfr = stribeck_smooth_expr(x[1], ca.DM(pf), SIM_VEPS)
        xdot = ca.vertcat(x[1], (force - tfr) / MASS)
    rhs = ca.Function("cl", [x, t], [xdot])
    fforce = ca.Function("F", [x, t], [force])
    tt = np.arange(n) * 1e-3
    xs = integrate_ode(rhs, [0.0] * nx, tt, u=lambda s: s, rtol=1e-9, atol=1e-12)
    F = np.array([float(fforce(xs[k], tt[k])) for k in range(tt.size)])
    rng = np.random.default_rng(seed)
    pos = np.round(xs[:, 0] / Q) * Q
    Fm = F + NOISE * rng.standard_normal(F.size)
    R = np.array([float(ca.substitute(ref, t, tk)) for tk in tt])
    rows = "\n".join(
        f"{a:.6f},{b:.7f},{c:.5f},{d:.9f}" for a, b, c, d in zip(tt, pos, Fm, R, strict=True)
    )
    path.write_text("time,position,torque,position_ref\n" + rows + "\n")


def _manifest(folder: Path, fit: str) -> Path:
    (folder / "manifest.toml").write_text(
        '[meta]\nname = "axis"\n\n[rig.axis]\nJ_m = 1.5\nK_C = 0.0\n\n'
        '[[log]]\nfiles = ["run.csv"]\nkind = "closed_loop_run"\nrig = "axis"\n\n'
        "[fit]\noffset = true\ninertia = true\n" + fit
    )
    return folder / "manifest.toml"


START_C = "start = { Tc = 8.0, Ts = 11.0, sigma2 = 30.0, vs = 0.025 }\n"
START_L = (
    'sigma0 = "constant"\n'
    "start = { Tc = 8.0, Ts = 11.0, sigma2 = 30.0, vs = 0.025, sigma0 = 5e4, sigma1 = 200.0 }\n"
)


def _identify(man: Path, out: Path, model: str) -> dict:
    rc = main(
        ["identify", str(man), "--out", str(out), "--method", "nls", "--quiet"]
        + ["--no-plots", "--model", model]
    )
    assert rc == 0
    return json.loads((out / "report.json").read_text())["nls"]


@pytest.fixture(scope="module")
def lugre_logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("pd_lugre")
    simulate_pd_axis(LUGRE, d / "run.csv")
    return d


def test_classical_fit_of_a_classical_rig(tmp_path):
    """Eq. 4.3 fitted to a classical rig's log through the CLI: the parameter file holds a
    [classical] section and the fitted mass, the report states the smoothing of sgn(v).
    Tolerances are what the log supports: the torque residual's acceleration is a second
    difference of 1 um positions (0.7 m/s^2 noise, errors in variables on the mass), and
    T_S and v_s trade along the Stribeck drop (correlation -0.97). Observed: T_C -0.7 %,
    T_S -3.4 %, sigma_2 +1.5 %, v_s +20 %, offset -1.8 %, mass -2.5 %."""
    simulate_pd_axis(CLASSICAL, tmp_path / "run.csv")
    rep = _identify(_manifest(tmp_path, START_C), tmp_path / "out", "classical")
    assert rep["model"] == "classical"
    # v_eps = 1 um / (2 ms): the central-difference velocity step (no resolution declared:
    # the smallest position step of the log)
    assert rep["smoothing"]["v_eps"] == pytest.approx(5e-4, rel=1e-6)  # round-off of 1e-6 m
    ps = load_parameter_file(tmp_path / "out" / "params.toml")
    c = ps["classical"]
    assert isinstance(c, StribeckParams) and not isinstance(c, LuGreParams)
    assert "friction" not in ps
    for name, tol in (("Tc", 0.02), ("Ts", 0.05), ("sigma2", 0.03), ("vs", 0.3), ("offset", 0.03)):
        assert abs(getattr(c, name) / getattr(CLASSICAL, name) - 1) < tol, (name, c)
    assert abs(ps.rig.J_m / MASS - 1) < 0.04


def test_classical_on_lugre_logs_shows_larger_residual(lugre_logs, tmp_path):
    """Model comparison on the same LuGre log, same residual (torque along the measured
    motion, N): the classical model cannot carry the presliding force of the bristles, so its
    residual RMS is clearly larger than LuGre's (observed 4.1 N against 1.4 N)."""
    man = _manifest(lugre_logs, START_L)
    lu = _identify(man, tmp_path / "lu", "lugre")
    cl = _identify(man, tmp_path / "cl", "classical")
    r_lu = lu["fits"]["constant"]["residual_rms_by_kind"]["closed_loop_run"]["rms"]
    r_cl = cl["fits"]["classical"]["residual_rms_by_kind"]["closed_loop_run"]["rms"]
    assert r_cl > 2 * r_lu, (r_cl, r_lu)
    assert lu["model"] == "lugre" and cl["model"] == "classical"


def test_rigid_linear_axis_pd_multisine_cli(lugre_logs, tmp_path):
    """A rigid linear axis (no fixed load, K_C = 0) declared ``units = "linear"`` (m, N, kg),
    LuGre friction with a gravity-like offset, under a PD loop tracking a 3-tone multisine
    (CVODES, 1 kHz, 1 um encoder, 0.2 N force noise, seeded), fitted through the CLI with the
    mass and the offset free. The parameter file says ``units = "linear"`` and a rotary
    reader refuses it. Observed: offset -0.1 %, Coulomb -1.1 %, viscous +2.5 %, mass -5 %:
    the issue's 2 % is met for offset and Coulomb only. The acceleration of the torque
    residual is a second difference of the 1 um positions (~0.7 m/s^2 noise against ~3.8
    m/s^2 RMS signal): least squares attenuates the mass by about their variance ratio (errors
    in variables), and sigma_2 trades against sigma_1 dz/dt. Bounds: what is reached."""
    from servoforge.models.errors import ParameterError

    man = _manifest(lugre_logs, START_L)
    man.write_text(man.read_text().replace("K_C = 0.0\n", 'K_C = 0.0\nunits = "linear"\n'))
    rep = _identify(man, tmp_path / "out", "lugre")
    assert rep["units"] == "linear"
    f = rep["fits"]["constant"]
    assert f["residual_rms_by_kind"]["closed_loop_run"]["unit"] == "N"
    est = {n: p["estimate"] for n, p in f["parameters"].items()}
    assert abs(est["offset@axis"] / LUGRE.offset - 1) < 0.02
    assert abs(est["Tc"] / LUGRE.Tc - 1) < 0.02
    assert abs(est["sigma2"] / LUGRE.sigma2 - 1) < 0.04
    assert abs(est["J_m@axis"] / MASS - 1) < 0.07
    path = tmp_path / "out" / "params.toml"
    ps = load_parameter_file(path, units="linear")
    assert ps.units == "linear" and ps.rig.J_m == pytest.approx(est["J_m@axis"], rel=1e-12)
    with pytest.raises(ParameterError) as err:
        load_parameter_file(path, units="rotary")
    assert err.value.field == "meta.units"


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('[meta]\nunits = "metric"\n', "meta.units"),
        ('[meta]\nunits = "linear"\n[gains]\nK_P = 1.0\n', "gains"),
    ],
)
def test_parameter_file_units_validated(tmp_path, text, field):
    """An unknown unit system, or a rotary-only section in a linear file, is refused on load
    naming the field."""
    from servoforge.models.errors import ParameterError

    (tmp_path / "p.toml").write_text(text)
    with pytest.raises(ParameterError) as err:
        load_parameter_file(tmp_path / "p.toml")
    assert err.value.field == field


def test_rotary_file_refused_by_a_linear_reader():
    """A file without the marker is rotary: a linear reader refuses it."""
    from servoforge.models.errors import ParameterError
    from servoforge.models.paramset import preset_path

    with pytest.raises(ParameterError) as err:
        load_parameter_file(preset_path("axis-b"), units="linear")
    assert err.value.field == "meta.units"
    assert load_parameter_file(preset_path("axis-b"), units="rotary").units == "rotary"


@pytest.mark.parametrize(
    ("rigs", "field"),
    [
        (
            '[rig.axis]\nJ_m = 1.5\nunits = "linear"\n[rig.other]\nJ_m = 1.0\n',
            "rig.axis.units",
        ),
        (
            '[rig.axis]\nJ_m = 1.5\nunits = "linear"\ncounts_per_rev = 4096\n',
            "rig.axis.counts_per_rev",
        ),
        ('[rig.axis]\nJ_m = 1.5\nunits = "imperial"\n', "rig.axis.units"),
        ('[rig.axis]\nJ_m = 1.5\n[rig.axis.loop]\ntype = "pid"\nkp = 1.0\n', "rig.axis.loop.type"),
        ('[rig.axis]\nJ_m = 1.5\n[rig.axis.loop]\ntype = "pd"\nkd = 1.0\n', "rig.axis.loop.kp"),
        ('[rig.axis]\nJ_m = 1.5\n[rig.axis.loop]\ntype = "pd"\nkp = -1.0\n', "rig.axis.loop.kp"),
    ],
)
def test_manifest_linear_rig_validated(tmp_path, rigs, field):
    """Mixed linear and rotary rigs, counts per revolution on a linear rig, an unknown unit
    system and a bad loop table are refused when the manifest is read, naming the field."""
    from servoforge.identify.manifest import load_manifest
    from servoforge.models.errors import InputError

    (tmp_path / "run.csv").write_text("time,position,torque\n0,0,0\n")
    (tmp_path / "m.toml").write_text(
        rigs + '[[log]]\nfiles = ["run.csv"]\nkind = "closed_loop_run"\nrig = "axis"\n'
    )
    with pytest.raises(InputError) as err:
        load_manifest(tmp_path / "m.toml")
    assert err.value.field == field


def test_rotary_unit_in_a_linear_log_refused(tmp_path):
    """A linear rig's log with a rotary unit (rad) is refused with the linear units listed."""
    from servoforge.identify.logs import read_log
    from servoforge.identify.manifest import load_manifest
    from servoforge.models.errors import InputError

    (tmp_path / "run.csv").write_text("time,position,torque\ns,rad,N\n0,0,0\n0.001,0,1\n")
    (tmp_path / "m.toml").write_text(
        '[rig.axis]\nJ_m = 1.5\nunits = "linear"\n[format.f]\nunits_row = true\n'
        '[format.f.columns]\ntime = { name = "time" }\nposition = { name = "position" }\n'
        'torque = { name = "torque" }\n'
        '[[log]]\nfiles = ["run.csv"]\nkind = "closed_loop_run"\nrig = "axis"\nformat = "f"\n'
    )
    with pytest.raises(InputError) as err:
        read_log(load_manifest(tmp_path / "m.toml").logs[0])
    assert "unknown unit 'rad'" in str(err.value) and "mm" in str(err.value)


def test_rigid_linear_axis_through_its_declared_pd_loop(lugre_logs, tmp_path):
    """The same linear-axis log with its PD loop declared (``[rig.axis.loop]``: kp, kd, the
    logged position reference): the fit simulates the axis under the loop from the reference
    (prediction error, position residual, 1 um rounding only) instead of regressing the
    logged force on a differentiated position, so the errors-in-variables bias on the mass
    is gone. The issue's 2 % for mass, viscous, Coulomb and offset; observed: mass +0.017 %,
    viscous -0.025 %, Coulomb -0.19 %, offset -0.008 % (what remains is the encoder rounding
    and the Radau sub-steps)."""
    d = tmp_path / "loop"
    d.mkdir()
    (d / "run.csv").write_text((lugre_logs / "run.csv").read_text())
    man = _manifest(d, START_L)
    man.write_text(
        man.read_text().replace(
            "K_C = 0.0\n",
            f'K_C = 0.0\nunits = "linear"\n[rig.axis.loop]\ntype = "pd"\nkp = {KP}\nkd = {KD}\n'
            'reference = "position_ref"\n',
        )
    )
    rep = _identify(man, tmp_path / "out", "lugre")
    f = rep["fits"]["constant"]
    assert f["residual_rms_by_kind"]["closed_loop_run"]["unit"] == "m"
    est = {n: p["estimate"] for n, p in f["parameters"].items()}
    for name, truth in (
        ("offset@axis", LUGRE.offset),
        ("Tc", LUGRE.Tc),
        ("sigma2", LUGRE.sigma2),
        ("J_m@axis", MASS),
    ):
        assert abs(est[name] / truth - 1) < 0.02, (name, est[name], truth)


def test_closed_loop_only_default_method_gives_the_nls_result(lugre_logs, tmp_path):
    """Data the procedure cannot use at all (one closed_loop_run log) under the default
    ``--method both``: the NLS result is the result, exit 0, params.toml from the fit."""
    man = _manifest(lugre_logs, START_L)
    out = tmp_path / "both"
    assert main(["identify", str(man), "--out", str(out), "--quiet", "--no-plots"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["status"] == "ok" and rep["nls"]["status"] == "ok"
    ps = load_parameter_file(out / "params.toml")
    est = rep["nls"]["fits"]["constant"]["parameters"]
    assert ps.friction.Tc == pytest.approx(est["Tc"]["estimate"], rel=1e-12)  # the NLS's
