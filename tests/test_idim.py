"""Inverse-model start values (issue 16, item 4): IDIM-LS and IDIM-IV on virtual rigid axes in
closed loop under a P/PI cascade whose gains the identification is not told (1 kHz, 5e-8 m
encoder, 1 % force noise), through a manifest with no ``[rig.NAME.loop]`` and no ``[fit]
start``; the targets are the issue's: mass within 0.5 %, viscous, Coulomb, offset within 1 %,
all within 3 standard errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from servoforge.identify.closed_loop_axis import (
    LINEAR_AXIS,
    ROTARY_AXIS,
    simulate_axis,
    write_axis_log,
)
from servoforge.identify.idim import _Segment, fit_control_law, idim_iv, idim_ls, start_values
from servoforge.identify.manifest import load_manifest
from servoforge.models.errors import InputError


def _truth(axis) -> dict[str, float]:
    tr = axis[0]
    return {"M[axis]": tr.mass, "Fv": tr.viscous, "Fc": tr.coulomb, "OF[axis]": tr.offset}


def _segment(sim, settings) -> _Segment:
    return _Segment(
        rig="axis", dt=settings.dt, x=sim["x_m"], force=sim["force_m"], k_c=0.0, ref=sim["ref"]
    )


@pytest.fixture(scope="module", params=["linear", "rotary"])
def axis_manifest(request, tmp_path_factory):
    axis = LINEAR_AXIS if request.param == "linear" else ROTARY_AXIS
    m = write_axis_log(tmp_path_factory.mktemp(request.param), *axis)
    return axis, load_manifest(m)


def _check(res, truth, table):
    for name, tol in (("M[axis]", 0.005), ("Fv", 0.01), ("Fc", 0.01), ("OF[axis]", 0.01)):
        b, se, tv = res.value(name), res.stderr(name), truth[name]
        table.append((res.method, name, tv, b, se, (b - tv) / tv, (b - tv) / se))
        assert abs(b - tv) <= tol * abs(tv), (res.method, name, b, tv)
        assert abs(b - tv) <= 3 * se, (res.method, name, b, tv, se)


def test_ls_and_iv_meet_the_targets(axis_manifest):
    """Both estimators on the log read through the manifest (SI columns, 12 digits)."""
    from servoforge.identify.idim import segments
    from servoforge.identify.logs import read_log

    axis, man = axis_manifest
    segs = segments([read_log(e) for e in man.logs])
    assert segs and segs[0].ref is not None
    ls, iv = idim_iv(segs)
    table: list = []
    _check(ls, _truth(axis), table)
    _check(iv, _truth(axis), table)
    assert iv.failed is None and iv.iterations >= 1
    for row in table:  # the closing note's table (pytest -s shows it)
        print("{:8s} {:9s} {:10.5g} {:10.5g} {:9.2g} {:+8.3%} {:+6.2f}".format(*row))


def test_start_values_need_no_hand_start(axis_manifest):
    """start_values(manifest): classical and LuGre start values from the data alone; no
    Stribeck drop in these data, so T_S = T_C and v_s is flagged not determined."""
    axis, man = axis_manifest
    tr = axis[0]
    sv = start_values(man, model="lugre")
    assert sv["method"] == "IDIM-IV"
    assert sv["Tc"] == pytest.approx(tr.coulomb, rel=0.01)  # the targets above
    assert sv["sigma2"] == pytest.approx(tr.viscous, rel=0.01)
    assert sv["offset"] == pytest.approx(tr.offset, rel=0.01)
    assert sv["J_m"]["axis"] == pytest.approx(tr.mass, rel=0.005)
    assert sv["Ts"] == sv["Tc"] and sv["vs_determined"] is False
    assert 0 < sv["vs"] < 0.1 * np.max(np.abs(simulate_axis(*axis)["v"]))
    # bristle critical damping with the start stiffness (README: sigma_1's start rule)
    assert sv["sigma1"] == pytest.approx(2 * math.sqrt(sv["sigma0"] * sv["J_m"]["axis"]), rel=1e-12)
    c = start_values(man, model="classical")
    assert "sigma0" not in c and c["Tc"] == pytest.approx(sv["Tc"], rel=1e-12)


def test_iv_removes_the_errors_in_variables_bias():
    """With a coarse encoder (1e-5 m) and a wide filter (200 Hz) the acceleration regressor is
    noisy and the drive reacts to the same noise: IDIM-LS's mass is far off (attenuated),
    IDIM-IV's instruments from the simulated loop bring it back within 2 %."""
    tr, lp, st = LINEAR_AXIS
    st = dataclasses.replace(st, resolution=1e-5)
    sim = simulate_axis(tr, lp, st)
    ls, iv = idim_iv([_segment(sim, st)], cutoff=200.0)
    assert ls.value("M[axis]") < 0.9 * tr.mass  # observed -34 %
    assert iv.value("M[axis]") == pytest.approx(tr.mass, rel=0.02)  # observed -1.2 %
    assert abs(iv.value("M[axis]") - tr.mass) < 3 * iv.stderr("M[axis]")


def test_control_law_fit_recovers_the_cascade():
    """From the force command the fitted law is the cascade's, exactly (an identity of the
    regressors: F = kv kp e + (-kv + kv dt / ti) v_m + (kv kp / ti) int e - (kv / ti) (x - x0)
    + offset, the integrator's start)."""
    tr, lp, st = LINEAR_AXIS
    sim = simulate_axis(tr, lp, dataclasses.replace(st, duration=2.0))
    seg = _Segment(
        rig="axis", dt=st.dt, x=sim["x_m"], force=sim["command"], k_c=0.0, ref=sim["ref"]
    )
    c = fit_control_law(seg)["coef"]
    want = [
        lp.kv * lp.kp,
        -lp.kv + lp.kv * st.dt / lp.ti,
        lp.kv * lp.kp / lp.ti,
        -lp.kv / lp.ti,
        0.0,
        tr.offset,
    ]
    # least squares on exact data: round-off of a 2000 x 6 solve
    np.testing.assert_allclose(c, want, rtol=1e-6, atol=1e-6 * lp.kv)


def test_stribeck_drop_is_found_when_the_data_have_one():
    """A drop T_S - T_C = 5 N at v_s = 0.02 m/s in the plant: the IDIM's Stribeck column
    finds it (and the start T_S, v_s follow), instead of T_S = T_C."""
    tr, lp, st = LINEAR_AXIS
    tr = dataclasses.replace(tr, static=15.0, stribeck_v=0.02)
    sim = simulate_axis(tr, lp, st)
    res = idim_ls([_segment(sim, st)])
    assert res.stribeck is not None
    # v_s on a 16-point geometric grid (ratio ~1.2): within a grid step
    assert res.stribeck["vs"] == pytest.approx(0.02, rel=0.2)
    assert res.stribeck["Ts_minus_Tc"] == pytest.approx(5.0, rel=0.05)  # observed -1.4 %
    assert res.stribeck["estimates"]["Fc"] == pytest.approx(10.0, rel=0.02)


def test_no_usable_log_is_refused(tmp_path):
    with pytest.raises(InputError, match="position and torque"):
        start_values([])
    with pytest.raises(InputError, match="unknown model"):
        start_values([], model="bogus")


def test_declared_p_pi_loop_is_parsed_and_used(tmp_path):
    """[rig.NAME.loop] type = "p-pi": parsed into the rig's cascade (not the NLS's PD loop),
    and the IV instruments simulate through it instead of a fitted law."""
    axis = LINEAR_AXIS
    man = load_manifest(write_axis_log(tmp_path, *axis, declare_loop=True))
    rig = man.logs[0].rig
    assert rig.loop is None and rig.cascade.kv == axis[1].kv and rig.cascade.ti == axis[1].ti
    sv = start_values(man)
    res = sv["result"]
    assert res.method == "IDIM-IV" and "declared p-pi cascade" in " ".join(res.notes)
    _check(res, _truth(axis), [])


@pytest.mark.parametrize(
    ("loop", "words"),
    [
        ('type = "p-pi"\nkp = 60.0\nti = 0.02\n', ("a p-pi loop needs kv", "loop.kv")),
        ('type = "p-pi"\nkp = 60.0\nkv = 600.0\nti = 0.0\n', ("loop.ti", "> 0")),
        ('type = "p-pi"\nkp = 60.0\nkv = 600.0\nti = 0.02\nkff = 1.5\n', ("loop.kff", "[0, 1]")),
        ('type = "p-pi"\nkp = 60.0\nkv = 600.0\nti = 0.02\nkd = 1.0\n', ("kd",)),
        ('type = "pid"\nkp = 1.0\n', ("unknown loop type", '"p-pi"')),
    ],
)
def test_bad_p_pi_loops_are_refused_with_their_line(tmp_path, loop, words):
    (tmp_path / "run.csv").write_text("time,position,torque,position_ref\n0,0,0,0\n")
    m = tmp_path / "manifest.toml"
    m.write_text(
        '[rig.axis]\nunits = "linear"\nJ_m = 2.0\n\n[rig.axis.loop]\n'
        + loop
        + '\n[[log]]\nfiles = ["run.csv"]\nkind = "closed_loop_run"\nrig = "axis"\n'
    )
    with pytest.raises(InputError) as err:
        load_manifest(m)
    text = str(err.value)
    assert "manifest.toml:" in text  # located: file and line
    for w in words:
        assert w in text, (w, text)


def test_start_values_of_the_bundled_axis_b():
    """On the bundled virtual axis B (open-loop and PD logs, LuGre friction, no reference):
    IDIM-LS start values near the truth with no hand start; the inertias, which presliding
    and constant-speed logs do not determine in a rigid-body model, are left to the manifest
    (with a note), and sigma_1 uses the manifest's J_m."""
    from pathlib import Path

    ex = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"
    sv = start_values(load_manifest(ex / "manifest.toml"), model="lugre")
    # start values, not estimates: within a few % (observed -0.3, -0.2, +0.6, +3.5 %)
    assert sv["Tc"] == pytest.approx(1.87e-2, rel=0.03)
    assert sv["Ts"] == pytest.approx(2.15e-2, rel=0.03)
    assert sv["sigma2"] == pytest.approx(3.79e-4, rel=0.05)
    assert sv["vs"] == pytest.approx(3.665, rel=0.10) and sv["vs_determined"]
    assert sv["method"] == "IDIM-LS" and sv["J_m"] == {}
    assert any("not determined" in n for n in sv["notes"])
    assert sv["sigma1"] == pytest.approx(2 * math.sqrt(sv["sigma0"] * 1.66e-6), rel=1e-12)


# -- bias and standard errors over noise realizations ------------------------------------------
NAMES = ("M[axis]", "Fv", "Fc", "OF[axis]")


@pytest.fixture(scope="module")
def axis_sims():
    """Both axes simulated once at the default seed 16 (about 10 s)."""
    axes = (("linear", LINEAR_AXIS), ("rotary", ROTARY_AXIS))
    return {label: (axis, simulate_axis(*axis)) for label, axis in axes}


def _logged_force(axis, sim, seed: int) -> np.ndarray:
    """The logged force of ``simulate_axis`` at ``seed``: the seed draws the force noise only
    (the trajectory and the quantized position are the same), so one simulation serves a
    Monte Carlo over seeds (checked against the simulation's own log in the test below)."""
    f, st = sim["force"], axis[2]
    noise = np.random.default_rng(seed).standard_normal(f.size)
    return f + st.force_noise * math.sqrt(np.mean(f**2)) * noise


def _iv(sim, st, force):
    seg = _Segment(rig="axis", dt=st.dt, x=sim["x_m"], force=force, k_c=0.0, ref=sim["ref"])
    return idim_iv([seg])[1]


@pytest.mark.parametrize("label", ["linear", "rotary"])
def test_noise_free_force_leaves_no_bias(axis_sims, label):
    """With the actual (noise-free) force the estimate is what the noisy estimates scatter
    around (to first order): the estimator's own bias. It is within 0.25 SE (of the 1 %-noise
    fit) on every parameter (the issue: no same-sign error beyond 1 SE on average; observed
    at most 0.19 SE, the rotary inertia, -0.004 %). Before the stick samples' reach was
    2 / cutoff it was +1.15 SE on the rotary inertia (+0.024 %) and +0.74 / -0.82 SE on the
    linear F_v / F_c: the filtered stick mismatch of the reversals in the rows used."""
    axis, sim = axis_sims[label]
    st, truth = axis[2], _truth(axis)
    clean = _iv(sim, st, sim["force"])
    noisy = _iv(sim, st, sim["force_m"])
    assert clean.failed is None and noisy.failed is None
    for n in NAMES:
        assert abs(clean.value(n) - truth[n]) <= 0.25 * noisy.stderr(n), (n, clean.value(n))


@pytest.mark.parametrize("label", ["linear", "rotary"])
def test_monte_carlo_seeds_16_to_35(axis_sims, label):
    """IDIM-IV over the 20 noise seeds 16-35 (one simulation, the noise redrawn per seed):
    every estimate within the issue's targets and 3 SE; the mean err/SE within +-0.6 (a
    zero-bias estimate's mean of 20 unit normals is within +-0.6 with 99 %; the issue asks
    for +-1; before the fix the rotary inertia's was +1.26, with seeds 17 and 29 beyond
    3 SE); the std of err/SE within [0.6, 1.5] (a correct SE gives 1; 20 seeds pin it to
    about +-0.16, so the band is 2.5 and 3 such errors; observed 0.74-1.24)."""
    axis, sim = axis_sims[label]
    st, truth = axis[2], _truth(axis)
    assert np.array_equal(_logged_force(axis, sim, st.seed), sim["force_m"])
    z = {n: [] for n in NAMES}
    for seed in range(16, 36):
        iv = _iv(sim, st, _logged_force(axis, sim, seed))
        assert iv.failed is None
        for n, tol in zip(NAMES, (0.005, 0.01, 0.01, 0.01), strict=True):
            b, se, tv = iv.value(n), iv.stderr(n), truth[n]
            assert abs(b - tv) <= tol * abs(tv), (seed, n, b)
            assert abs(b - tv) <= 3 * se, (seed, n, b, se)
            z[n].append((b - tv) / se)
    for n in NAMES:
        assert abs(np.mean(z[n])) <= 0.6, (n, np.mean(z[n]))
        assert 0.6 <= np.std(z[n], ddof=1) <= 1.5, (n, np.std(z[n], ddof=1))
