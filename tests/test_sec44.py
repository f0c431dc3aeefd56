"""Sec. 4.4 verification simulations (design/sec44.py) against closed forms and twins."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from servoforge.cli import main
from servoforge.design import sec44
from servoforge.models.params import LuGreParams
from servoforge.models.paramset import load_preset


@pytest.fixture(scope="module")
def axis_b():
    return load_preset("axis-b")


def test_small_sine_is_the_linear_spring_of_eq_4_32(axis_b):
    # constant sigma_0 and T0 far below T_S: presliding is a linear spring sigma_0 + K_C, so
    # the loop's half width is T0/(sigma_0 + K_C) (Eq. 4.32 with the rig spring).
    f = LuGreParams(Tc=0.0187, Ts=0.0215, sigma2=3.79e-4, vs=3.665, sigma1=0.06, sigma0=5.0)
    s = sec44.sine_torque(f, axis_b.rig, 1.0)
    # Kelvin-Voigt element sigma_0 + K_C, sigma_1 + sigma_2 driven at 2 Hz: |k + i w c|
    k, c, w = 5.0 + axis_b.rig.K_C, 0.06 + 3.79e-4, 4 * math.pi
    expected = s.T0 / abs(k + 1j * w * c)
    # at 1 % of rated the slip fraction sigma_0 z / S is at most T0/T_S = 4 %, which only adds
    # displacement: the half width lies in [1, 1.05] x the linear value
    ratio = s.half_amplitude / expected
    assert 1.0 < ratio < 1.05, ratio
    assert not s.rolling
    assert not s.rolling


def test_sine_rows_thesis_numbers(axis_b):
    runs = {p: sec44.sine_torque(axis_b.friction, axis_b.rig, p) for p in (10, 15, 32)}
    # the thesis's printed peaks under the half-width reading (5 %: two printed digits plus
    # the thesis's own 'nearly the same'); 32 % is the K_C calibration (3 digits)
    assert_allclose(runs[10].half_amplitude, 1.7e-3, rtol=0.05)
    assert_allclose(runs[15].half_amplitude, 3.9e-3, rtol=0.05)
    assert_allclose(runs[32].peak, 0.61, rtol=2e-3)
    # the largest |theta| from rest is far above the printed values (the 27 % / 34 %)
    assert runs[10].peak / 1.7e-3 - 1 > 0.2
    assert runs[15].peak / 3.9e-3 - 1 > 0.3
    assert [runs[p].rolling for p in (10, 15, 32)] == [False, False, True]
    # the loop dissipates: positive area, growing with amplitude
    areas = [runs[p].loop_area for p in (10, 15, 32)]
    assert 0 < areas[0] < areas[1] < areas[2]


def test_presliding_limit_solves_its_equation(axis_b):
    f = axis_b.friction
    zs = sec44.presliding_limit(f)
    assert_allclose(f.sigma0_at(zs) * zs, f.Ts, rtol=1e-10)  # brentq to machine precision


def test_square_edge_matches_eq_4_10_for_a_small_step(axis_b):
    # a step of 0.5 % rated is nearly linear: the fitted zeta/omega are those of Eq. 4.10 with
    # sigma_0(0) + K_C (the fit is over the whole edge; z stays < k3/10 so sigma_0 varies < 1 %)
    f, rig = axis_b.friction, axis_b.rig
    s = sec44.square_torque(f, rig, 0.5, periods=1)
    k = f.sigma0_at(0.0) + rig.K_C
    c = f.sigma1 + f.sigma2
    assert_allclose(s.fit_k, k, rtol=0.03)  # slip fraction T0/T_S = 2 % softens it a little
    assert_allclose(s.fit_c, c, rtol=0.03)
    assert s.zeta > 1 and s.reversals == 0 and s.omega_d == 0.0


def test_square_30pct_slides(axis_b):
    s = sec44.square_torque(axis_b.friction, axis_b.rig, 30, periods=1)
    assert s.slides and s.peak > 0.3


def test_pd_law_function_is_eq_4_37():
    law = sec44.pd_law_function()
    assert law.name_in() == ["theta_ref", "theta_m", "omega_m", "J_m", "K_V", "K_P"]
    j, kv, kp = 2e-6, 160.0, 40.0
    got = float(law(1.5, 0.25, 3.0, j, kv, kp))
    assert_allclose(got, j * kv * (kp * (1.5 - 0.25) - 3.0), rtol=1e-15)  # same arithmetic


def test_pd_breakaway_command_is_ts_over_stiffness(axis_b):
    f, rig = axis_b.friction, axis_b.rig
    got = sec44.pd_breakaway_command(f, rig)
    # Karnopp holds the motor while the loop torque <= T_S: threshold T_S/(J_m K_V K_P)
    assert_allclose(got, f.Ts / (rig.J_m * 160 * 40), rtol=2e-4)  # bisection rtol 1e-4


def _twin_lugre_pd(f, rig, st, n):
    """Independent twin: the sampled loop in plain Python/numpy LuGre, scipy Radau per period."""
    q = rig.resolution

    def rhs(_t, x, torque):
        th, v, z = x
        s0 = f.k1 + f.k2 * math.exp(-((z / f.k3) ** 2))
        level = f.Tc + (f.Ts - f.Tc) * math.exp(-((v / f.vs) ** 2))
        dz = v - abs(v) * s0 * z / level
        tfr = s0 * z + f.sigma1 * dz + f.sigma2 * v
        return [v, (torque - rig.K_C * th - tfr) / rig.J_m, dz]

    x = np.zeros(3)
    prev = 0.0
    out = [x[0]]
    for _ in range(n):
        reading = q * math.floor(x[0] / q + 0.5)
        vel = (reading - prev) / st.servo_period
        torque = rig.J_m * st.K_V * (st.K_P * (st.command - reading) - vel)
        sol = solve_ivp(
            rhs, (0, st.servo_period), x, method="Radau", args=(torque,), rtol=1e-10, atol=1e-13
        )
        x, prev = sol.y[:, -1], reading
        out.append(x[0])
    return np.array(out)


def test_pd_lugre_matches_python_twin(axis_b):
    st = sec44.PDSettings()
    n = 120  # 15 ms: presliding, break-away and the start of the slide
    run = sec44.pd_simulate(axis_b.friction, axis_b.rig, "lugre", st, t_end=n * st.servo_period)
    twin = _twin_lugre_pd(axis_b.friction, axis_b.rig, st, n)
    # two integrators at rtol ~1e-9..1e-10; an encoder rounding flip would show as 1 count:
    # 1e-6 rad is far below a count (9.6e-5 rad) and far above the integrator error
    assert_allclose(run.theta, twin, rtol=0, atol=1e-6)


def test_pd_models_rest_and_chatter(axis_b):
    f, rig = axis_b.friction, axis_b.rig
    st = sec44.PDSettings(t_end=1.0, window=0.3)
    lu = sec44.pd_simulate(f, rig, "lugre", st)
    ka = sec44.pd_simulate(f, rig, "karnopp", st)
    sg = sec44.pd_simulate(f, rig, "sgn-euler", st)
    assert lu.at_rest and ka.at_rest and not lu.limit_cycle and not ka.limit_cycle
    assert lu.rest_torque <= f.Ts and ka.rest_torque <= f.Ts
    assert sg.limit_cycle and not sg.at_rest
    # sgn chatter: the velocity jumps 2 T_S h/J_m per step; 5 % for the other torques' change
    assert_allclose(sg.velocity_p2p, sec44.chatter_velocity(f, rig, st), rtol=0.05)
    # halving the step halves the chatter: a numerical artefact, not the model's
    sg2 = sec44.pd_simulate(f, rig, "sgn-euler", replace(st, substeps=2 * st.substeps))
    assert_allclose(sg2.velocity_p2p / sg.velocity_p2p, 0.5, rtol=0.05)


def test_pd_settings_validated():
    with pytest.raises(ValueError, match="K_V"):
        sec44.PDSettings(K_V=-1.0)
    with pytest.raises(ValueError, match="window"):
        sec44.PDSettings(t_end=0.1, window=0.5)


def test_cli_json(capsys, tmp_path):
    assert main(["simulate", "verify", "--json", "--plot", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    num = json.loads(out[: out.rindex("}") + 1])
    names = {"sec44_sine.png", "sec44_square.png", "sec44_pd_position.png", "sec44_pd_velocity.png"}
    assert {p.name for p in tmp_path.iterdir()} == names
    assert set(num["sine"]) == {"10", "15", "32"}
    assert num["square"]["30"]["slides"] is True
    assert num["pd"]["sgn-euler"]["limit_cycle"] is True
    assert num["pd"]["lugre"]["limit_cycle"] is False


def test_cli_rejects_classical_friction(tmp_path, capsys):
    p = tmp_path / "classical.toml"
    p.write_text(
        '[meta]\nname = "c"\n[classical]\nTc = 0.0187\nTs = 0.0215\nsigma2 = 3.79e-4\n'
        "vs = 3.665\n[rig]\nJ_m = 1.66e-6\nK_C = 0.01577\nrated_torque = 0.095\n",
        encoding="utf-8",
    )
    assert main(["simulate", "verify", "--params", str(p)]) == 2
    err = capsys.readouterr().err
    assert "[friction]" in err and "classical.toml" in err
