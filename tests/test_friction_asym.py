"""Per-direction friction and a constant offset (issue 16, item 2, data side): the model's
closed forms per direction, the symmetric default unchanged bit for bit, the bristle state at
rest, the virtual rig's sets and the procedure's comparison with the ``*_neg`` truths."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from servoforge.identify.manifest import load_manifest
from servoforge.identify.report import run_procedure, summary_lines
from servoforge.identify.virtual_rig import (
    Experiment,
    RigSettings,
    simulate_experiment,
    write_rig_dataset,
)
from servoforge.models.errors import ParameterError
from servoforge.models.friction import (
    friction_vector,
    lugre_function,
    lugre_steady_state_function,
    rest_deflection,
)
from servoforge.models.paramset import load_parameter_file, load_preset

SETS = Path(__file__).resolve().parents[1] / "examples" / "virtual-sets"
NAMES = ("asym20-offset10", "asym10-offset20", "offset15-gravity", "asym30-offset5")


def _set(name: str):
    return load_parameter_file(SETS / f"{name}.toml")


@pytest.mark.parametrize("name", NAMES)
def test_the_shipped_sets_span_the_issue(name):
    """Asymmetry 10-30 % (T_C, T_S, sigma_2 alike), offset 5-20 % of the mean T_C, and one
    set with the offset only; each offset below T_S so that the rig starts at rest."""
    f = _set(name).friction
    tc_mean = 0.5 * (f.Tc + f.negative("Tc"))
    assert 0.05 <= abs(f.offset) / tc_mean <= 0.20
    ratios = [getattr(f, n) / f.negative(n) for n in ("Tc", "Ts", "sigma2")]
    asym = max(max(r, 1 / r) - 1 for r in ratios)  # larger direction over smaller
    assert asym == 0 if name == "offset15-gravity" else 0.099 <= asym <= 0.30 + 1e-12
    assert abs(f.offset) < min(f.Ts, f.negative("Ts"))


def test_steady_state_per_direction_closed_form():
    """lugre_steady(v) = sgn(v) S_dir(v) + sigma2_dir v + offset with each direction's own
    T_C, T_S, v_s, sigma_2 (the v < 0 values from *_neg)."""
    f = _set("asym10-offset20").friction
    fun = lugre_steady_state_function()
    p = friction_vector(f)
    for v in (-7.0, -2.0, -0.3, 0.3, 2.0, 7.0):
        if v > 0:
            tc, ts, vs, s2 = f.Tc, f.Ts, f.vs, f.sigma2
        else:
            tc, ts, vs, s2 = f.Tc_neg, f.Ts_neg, f.vs_neg, f.sigma2_neg
        want = math.copysign(tc + (ts - tc) * math.exp(-((v / vs) ** 2)), v) + s2 * v + f.offset
        # the same double-precision expression: round-off only
        np.testing.assert_allclose(float(fun(v, p)), want, rtol=1e-14, atol=0)


def test_symmetric_default_is_unchanged_bit_for_bit():
    """A set without *_neg and offset evaluates exactly as one with *_neg equal to the v > 0
    values and offset 0 written out: the defaults are today's symmetric model."""
    f = load_preset("axis-b").friction
    g = dataclasses.replace(
        f, Tc_neg=f.Tc, Ts_neg=f.Ts, sigma2_neg=f.sigma2, vs_neg=f.vs, offset=0.0
    )
    assert np.array_equal(friction_vector(f), friction_vector(g))
    fun = lugre_function()
    z = np.linspace(-8e-3, 8e-3, 9)
    for v in (-5.0, -1e-3, 0.0, 1e-3, 5.0):
        a = np.array(fun.map(z.size)(z, v, friction_vector(f))[1])
        b = np.array(fun.map(z.size)(z, v, friction_vector(g))[1])
        assert np.array_equal(a, b)


def test_rest_deflection():
    """sigma0(z) z = T at rest: closed form for a constant sigma0, the root for sigma0(z)
    (Eq. 4.33) nearest zero, and a refusal at or beyond T_S."""
    f = load_preset("axis-b").friction
    c = dataclasses.replace(f, sigma0=3.0, k1=None, k2=None, k3=None)
    assert rest_deflection(c, -0.006) == pytest.approx(-0.002, rel=1e-15)  # -0.006 / 3
    for torque in (1e-4, -2e-3, 0.015, -0.021):
        z = rest_deflection(f, torque)
        # brentq to 4 eps relative in z: the torque to a few eps
        assert f.sigma0_at(z) * z == pytest.approx(torque, rel=1e-13)
        assert abs(z) <= abs(torque) / f.k1  # sigma0(z) >= k1: the first root
    assert rest_deflection(f, 0.0) == 0.0
    with pytest.raises(ParameterError, match="static friction"):
        rest_deflection(f, -f.Ts)


def test_rig_starts_at_rest_in_equilibrium_with_an_offset():
    """Before a torque step the rig with an offset stays at rest: the bristles start carrying
    -offset (with z = 0 the offset would set it moving at t = 0, about 1e-4 rad in 5 ms)."""
    ps = _set("asym20-offset10")
    exp = Experiment(
        "step_torque", "s.csv", "fixed", 125e-6, 0.01, 0.0, {"pct": 10, "t_step": 5e-3}
    )
    sim = simulate_experiment(exp, ps.friction, ps.rig, RigSettings(ideal_sensor=True))
    before = sim["t"] < 5e-3
    assert np.max(np.abs(sim["theta"][before])) < 1e-12  # integrator tolerance atol 1e-12
    z0 = rest_deflection(ps.friction, -ps.friction.offset)
    np.testing.assert_allclose(sim["z"][before], z0, rtol=1e-9)  # CVODES rtol 1e-9
    assert np.max(np.abs(sim["theta"][~before])) > 1e-4  # and the step moves it


@pytest.mark.parametrize("rpm", [20.0, -20.0])
def test_constant_speed_runs_see_each_direction(rpm):
    """A free-link run at constant speed holds the torque S_dir(v) + sigma2_dir v + offset of
    its direction (the PI loop at steady state, ideal sensor)."""
    ps = _set("asym20-offset10")
    f = ps.friction
    v = rpm * math.pi / 30
    exp = Experiment("constant_speed", "c.csv", "free", 2e-3, 1.5, 0.5, {"speed": v})
    sim = simulate_experiment(exp, f, ps.rig, RigSettings(ideal_sensor=True))
    want = float(lugre_steady_state_function()(v, friction_vector(f)))
    # the loop has settled to CVODES's tolerance after 0.5 s (integral action)
    np.testing.assert_allclose(sim["torque"][-100:], want, rtol=1e-6)
    other = dataclasses.replace(f, Tc_neg=None, Ts_neg=None, sigma2_neg=None, vs_neg=None)
    if rpm < 0:  # and it is not the v > 0 value
        assert abs(float(lugre_steady_state_function()(v, friction_vector(other))) - want) > 1e-3


def test_procedure_compares_the_negative_map_with_the_neg_truth(tmp_path):
    """The procedure's v < 0 map against T_C- - offset (what it measures), and the one-way
    line named for what it is: offset + (T_C+ - T_C-)/2."""
    ps = _set("asym20-offset10")
    speeds = (5.0, 10.0, 20.0, 30.0, 40.0, 60.0, 100.0, 200.0)
    write_rig_dataset(ps, tmp_path / "d", RigSettings(speeds_rpm=speeds), only=("constant_speed",))
    res = run_procedure(load_manifest(tmp_path / "d" / "manifest.toml"))
    rows = {c["parameter"]: c for c in res.comparison}
    f = ps.friction
    assert rows["map[free]-.Tc"]["truth"] == pytest.approx(f.Tc_neg - f.offset, rel=1e-12)
    assert rows["map[free]+.Tc"]["truth"] == pytest.approx(f.Tc + f.offset, rel=1e-12)
    assert rows["map[free]-.sigma2"]["truth"] == f.sigma2_neg
    for key in ("map[free]-.Tc", "map[free]-.Ts", "map[free]+.Tc", "map[free]-.sigma2"):
        # 0.2 % torque noise on 8 one-second runs per direction: the map is within 1 %
        assert abs(rows[key]["relative_error"]) < 0.01, rows[key]
    both = rows["map[free].offset + (T_C+ - T_C-)/2"]
    assert both["truth"] == pytest.approx(f.offset + 0.5 * (f.Tc - f.Tc_neg), rel=1e-12)
    assert abs(both["relative_error"]) < 0.02
    text = "\n".join(summary_lines(res))
    assert "offset + (T_C+ - T_C-)/2" in text
    assert "a torque acting one way" not in text


def test_symmetric_bundled_set_still_starts_at_zero():
    """axis B (no offset): the equilibrium start is z = 0, as before (the bundled logs)."""
    ps = load_preset("axis-b")
    assert rest_deflection(ps.friction, 0.0 - ps.friction.offset) == 0.0
    assert ca.DM(friction_vector(ps.friction)).shape == (13, 1)
