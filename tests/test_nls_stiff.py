"""Issue 16 item 3: a stiff rig like the crash case (K_C 0.18 N m/rad, J_m 3e-6 kg m^2,
T_S = 2 T_C, sigma_2 0.2x axis B's) is fitted, not crashed, and its truth recovered.

Oracle: the truth the virtual rig simulated (an independent CVODES simulation with rounding
and noise, not the fit's integrator). A reduced experiment set (six speeds, six sines, one
step) keeps it within CI time; the three full sets are ``benchmarks/stiff_sets.py`` (its
tables in ``benchmarks/stiff_sets.txt``).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

from servoforge.identify.virtual_rig import RigSettings

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "stiff_sets.py"
_spec = importlib.util.spec_from_file_location("sf_stiff_sets", _PATH)
stiff = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = stiff
_spec.loader.exec_module(stiff)

_REDUCED = RigSettings(
    speeds_rpm=(5, 15, 30, 50, 100, 300), amplitudes_pct=(2, 5, 10, 15, 20, 27), step_pct=(10.0,)
)


def test_reduced_crash_set_is_fitted_within_the_issue_targets(tmp_path):
    """The benchmark's own check on the reduced crash set: no exception, the fit not failed,
    T_C, T_S, sigma_2 within 3 %, the other determined parameters within 10 %, every
    determined parameter within 3 SE (the issue's bounds; the SE include the fitted sines'
    input error). Every parameter must be determined here: the sines and the step reach
    presliding, and the speeds span v_s."""
    ps = stiff.stiff_set("stiff-crash")
    o = stiff.identify_set("stiff-crash", ps, tmp_path / "s", _REDUCED)
    assert o["failed"] is False, o["fails"]
    assert not o["fails"], o["fails"]
    names = {r["parameter"] for r in o["rows"]}
    assert {"Tc", "Ts", "sigma2", "vs", "sigma1"} <= names
    assert not [r["parameter"] for r in o["rows"] if r["und"]]


def test_sets_span_the_issue_ranges():
    """The three sets cover the ranges the issue asks for (K_C 3-12x axis B's with one at
    0.18 N m/rad; J_m 1.5-5x with one at 3e-6 kg m^2; T_S/T_C 1.5-2.5; sigma_2 0.1-0.3x)."""
    base = stiff.load_preset("axis-b")
    sets = [stiff.stiff_set(n) for n in stiff.STIFF]
    kc = [p.rig.K_C / base.rig.K_C for p in sets]
    jm = [p.rig.J_m / base.rig.J_m for p in sets]
    ratio = [p.friction.Ts / p.friction.Tc for p in sets]
    s2 = [p.friction.sigma2 / base.friction.sigma2 for p in sets]
    assert all(3 <= x <= 12 for x in kc) and any(p.rig.K_C == 0.18 for p in sets)
    assert all(1.5 <= x <= 5 for x in jm) and any(p.rig.J_m == 3e-6 for p in sets)
    # 1e-12: the ratios are products of the preset's values, exact up to rounding
    assert all(1.5 - 1e-12 <= x <= 2.5 + 1e-12 for x in ratio)
    assert all(0.1 - 1e-12 <= x <= 0.3 + 1e-12 for x in s2)
    # the rest is axis B's
    for p in sets:
        back = dataclasses.replace(p.friction, Ts=base.friction.Ts, sigma2=base.friction.sigma2)
        assert back == base.friction
