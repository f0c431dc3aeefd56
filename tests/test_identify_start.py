"""Closed-loop-only data without hand start values (issue 16, item 4): the NLS starts from the
logs' inverse model (IDIM-IV), every start value says where it came from, ``validate`` uses the
fitted inertia, and a parameter the data did not move is flagged.

The data: a virtual rigid linear axis in closed loop under a P/PI cascade whose gains the fit
is not told (:mod:`servoforge.identify.closed_loop_axis`, 4 s at 1 kHz, 5e-8 m encoder, 1 %
force noise), a manifest without ``[fit] start`` and without ``[rig.NAME.loop]``, whose J_m is
a placeholder 10x the truth.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from servoforge.cli import main
from servoforge.identify import pipeline
from servoforge.identify.closed_loop_axis import LINEAR_AXIS, ROTARY_AXIS, write_axis_log
from servoforge.identify.manifest import load_manifest
from servoforge.identify.nls.statistics import NOT_MOVED_RELATIVE_SE, not_moved
from servoforge.identify.validation import inertia_for
from servoforge.models.paramset import load_parameter_file

TRUTH, LOOP, SETTINGS = LINEAR_AXIS
FIT = '\n[fit]\nmodel = "classical"\ninertia = true\noffset = true\n'


@pytest.fixture(scope="module")
def axis(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("axis")
    m = write_axis_log(d, TRUTH, LOOP, dataclasses.replace(SETTINGS, duration=4.0))
    text = m.read_text()
    assert "[fit" not in text and ".loop]" not in text  # no start values, no declared loop
    m.write_text(text + FIT)
    return m


@pytest.fixture(scope="module")
def result(axis):
    return pipeline.run(load_manifest(axis), method="both")


def test_closed_loop_only_fits_without_hand_start(result):
    """Before: refused ('[fit] start lacks Tc, Ts, sigma2, vs'). Now: fitted from the IDIM
    start, each start's origin recorded, and the IDIM-IV estimates reported beside."""
    nls = result.nls
    assert nls is not None and not result.failed
    assert nls.start_sources["Tc"].startswith("IDIM-IV")
    assert nls.start_sources["J_m@axis"].startswith("IDIM-IV")  # not the 10x placeholder
    assert "no Stribeck drop" in nls.start_sources["vs"]
    f = nls.result.fit
    # Measured (4 s log): NLS mass -0.57 % (-4.7 SE), viscous +0.18 %, Coulomb +0.04 %,
    # offset -0.11 % (within 1.7 SE). The mass is biased: the NLS torque residual
    # differentiates the noisy position twice in closed loop (errors in variables).
    # Tolerances: the 1 % for the friction and offset (with near-rest samples kept
    # the viscous was +1.15 %), 1 % for the mass (observed bias with margin), so a start that
    # sends the fit elsewhere (the 10x J_m placeholder) fails.
    for name, tv, tol in (
        ("J_m@axis", TRUTH.mass, 0.01),
        ("sigma2", TRUTH.viscous, 0.01),
        ("Tc", TRUTH.coulomb, 0.01),
        ("offset@axis", TRUTH.offset, 0.01),
    ):
        assert abs(f.estimate[name] - tv) <= tol * tv, (name, f.estimate[name], tv)
        if name != "J_m@axis":
            assert abs(f.estimate[name] - tv) <= 3 * f.se[name], (name, f.estimate[name], tv)
    # the IDIM-IV estimates beside them meet the targets (0.5 % mass, 1 % others)
    im = nls.inverse_model
    assert im["method"] == "IDIM-IV"
    for name, tv, tol in (
        ("M[axis]", TRUTH.mass, 0.005),
        ("Fv", TRUTH.viscous, 0.01),
        ("Fc", TRUTH.coulomb, 0.01),
        ("OF[axis]", TRUTH.offset, 0.01),
    ):
        assert abs(im["estimates"][name] - tv) <= tol * tv, (name, im["estimates"][name], tv)
    # the NLS mass is biased beyond 3 SE against the IV's: the result's rigid-body values
    # are IDIM-IV's (pipeline.rigid_body_rule), said with both values, and not warned again
    assert result.rigid_body["parameters"]["J_m@axis"]["nls_estimate"] == f.estimate["J_m@axis"]
    assert not [w for w in result.warnings if "errors in variables" in w]
    text = "\n".join(result.summary_lines())
    assert "from IDIM-IV, not the NLS" in text and "errors in variables" in text
    assert "start values from: Tc: IDIM-IV" in text and "inverse model (IDIM-IV" in text
    rep = result.report()["nls"]
    assert rep["start_sources"]["sigma2"].startswith("IDIM-IV")
    assert rep["inverse_model"]["estimates"]["M[axis]"] == pytest.approx(im["estimates"]["M[axis]"])


def test_held_placeholder_inertia_is_warned(axis):
    """Without ``[fit] inertia`` the manifest's J_m (10x the truth here) is held: the data's
    inverse model contradicts it, and the result says so with the field that fixes it."""
    man = load_manifest(axis)
    man = dataclasses.replace(man, fit=dataclasses.replace(man.fit, inertia=()))
    res = pipeline.run(man, method="nls")
    assert any("is held" in w and "fit.inertia" in w for w in res.warnings), res.warnings


def test_fit_start_still_overrides(axis):
    """``[fit] start`` wins over the IDIM's value, and the source says so."""
    man = load_manifest(axis)
    man = dataclasses.replace(man, fit=dataclasses.replace(man.fit, start={"Tc": 8.0}))
    rec: dict = {}
    from servoforge.identify.nls.report import nls_start
    from servoforge.identify.report import run_procedure

    start = nls_start(run_procedure(man), man, rec)
    assert start.Tc == 8.0 and rec["sources"]["Tc"] == "[fit] start"
    assert rec["sources"]["sigma2"].startswith("IDIM-IV")


def test_cli_identify_then_validate_uses_the_fitted_inertia(axis, tmp_path, capsys):
    """``servoforge identify --model classical`` exits 0 and writes the fitted J_m; validate
    then simulates with it, not the manifest's placeholder, and says which."""
    out = tmp_path / "out"
    rc = main(["identify", str(axis), "--model", "classical", "--out", str(out), "--no-plots"])
    assert rc == 0
    ps = load_parameter_file(out / "params.toml")
    j_fit = ps.get("rig").J_m
    assert abs(j_fit - TRUTH.mass) <= 0.01 * TRUTH.mass  # the fitted one (placeholder: 10x)
    capsys.readouterr()
    assert main(["validate", str(axis), "--params", str(out / "params.toml"), "--json"]) == 0
    logs = json.loads(capsys.readouterr().out)["logs"]
    assert logs[0]["J_m"] == pytest.approx(j_fit, rel=1e-12)  # the file's value, as read
    assert "parameter file's [rig]" in logs[0]["inertia_source"]
    assert main(["validate", str(axis), "--params", str(out / "params.toml")]) == 0
    assert f"J_m {j_fit:.6g} from the parameter file's [rig] J_m" in capsys.readouterr().out


def test_inertia_for_order():
    """--inertia, then the file's [rig_NAME] / matching [rig], then the manifest's."""
    rig = SimpleNamespace(name="a", J_m=5.0, K_C=0.0)
    file_rig = SimpleNamespace(J_m=2.0, K_C=0.0)
    with_rig = SimpleNamespace(get=lambda k: file_rig if k == "rig" else None)
    named = SimpleNamespace(get=lambda k: file_rig if k == "rig_a" else None)
    none = SimpleNamespace(get=lambda k: None)
    assert inertia_for(with_rig, rig, 1) == (2.0, "the parameter file's [rig] J_m")
    assert inertia_for(named, rig, 3)[0] == 2.0
    assert inertia_for(with_rig, rig, 1, 7.0) == (7.0, "--inertia")
    j, src = inertia_for(none, rig, 1)
    assert j == 5.0 and "the parameter file has none" in src
    # a [rig] section of another rig (a fixed-load rig's K_C) is not this free rig's
    other = SimpleNamespace(get=lambda k: SimpleNamespace(J_m=2.0, K_C=0.3) if k == "rig" else None)
    assert inertia_for(other, rig, 2)[0] == 5.0


def _fit(est, se):
    return SimpleNamespace(names=list(est), estimate=est, se=se)


def test_not_moved_by_the_data():
    """Within one SE of its start with relative SE > 0.4: flagged; moved, or well
    determined, or at a bound (no SE): not."""
    start = {"sigma0": 1.0e5, "Tc": 1.0, "k3": 1e-4, "vs": 0.01}
    fit = _fit(
        {"sigma0": 1.02e5, "Tc": 1.001, "k3": 3e-4, "vs": 0.02},
        {"sigma0": 0.48e5, "Tc": 0.6, "k3": 1.5e-4, "vs": None},
    )
    flags = not_moved(fit, start)
    assert set(flags) == {"sigma0", "Tc"}  # k3 moved 1.3 SE; vs at a bound
    assert "relative SE 0.47" in flags["sigma0"]
    # the relative-SE threshold is the 0.4: 0.39 is not flagged
    fit = _fit({"sigma0": 1.0e5}, {"sigma0": 0.39e5})
    assert NOT_MOVED_RELATIVE_SE == 0.4 and not not_moved(fit, start)


def test_not_moved_flag_reaches_summary_and_file(result):
    """The flag is printed and written to the parameter file's assumptions; the fit of the
    virtual axis (every parameter moved or well determined) flags none."""
    f = result.nls.result.fit
    assert f.not_moved == {}
    assert all(p["not_moved_by_the_data"] is None for p in f.to_json()["parameters"].values())
    f.not_moved = {"Tc": "estimate 9.9 within one SE"}
    try:
        text = "\n".join(result.summary_lines())
        assert "NOT MOVED BY THE DATA" in text and "WARNING not moved by the data" in text
        meta = result.params().meta["assumptions"]
        assert any(a.startswith("Tc: not moved by the data") for a in meta)
    finally:
        f.not_moved = {}


def test_lugre_closed_loop_only_starts_bristles_from_the_data(tmp_path):
    """LuGre on the same kind of data (2 s): sigma_0 from T_S over 20 position quanta, sigma_1
    the bristle's critical damping with the IDIM's mass; the fit runs without a hand start.
    (The virtual plant has no bristles, so only the run and the origins are checked; observed
    T_C -7.7 %, J_m -0.1 %.)"""
    m = write_axis_log(tmp_path, TRUTH, LOOP, dataclasses.replace(SETTINGS, duration=2.0))
    m.write_text(m.read_text() + FIT.replace("classical", "lugre"))
    res = pipeline.run(load_manifest(m), method="nls")
    assert not res.failed
    src = res.nls.start_sources
    assert "20 position quanta" in src["sigma0"] and "critical damping" in src["sigma1"]
    sv = res.nls.inverse_model["estimates"]
    assert res.nls.start.sigma1 == pytest.approx(
        2 * (res.nls.start.sigma0 * sv["M[axis]"]) ** 0.5, rel=1e-9
    )  # the critical damping with the IDIM's mass, to round-off


def test_rotary_classical_nls_leaves_out_near_rest(tmp_path):
    """The rigid rotary axis (4 s): with the closed-loop samples near rest left out the
    classical NLS gives mass -0.04 %, Coulomb -0.06 %, offset -0.12 % and viscous +2.6 %
    (3.5 SE; observed); kept, viscous was +10.5 % and Coulomb -1.9 % at 5.4 SE. IDIM-IV,
    reported beside: mass +0.05 %, viscous +0.3 %, Coulomb -0.08 %, offset -0.08 %."""
    tr, loop, st = ROTARY_AXIS
    m = write_axis_log(tmp_path, tr, loop, dataclasses.replace(st, duration=4.0))
    m.write_text(m.read_text() + FIT)
    res = pipeline.run(load_manifest(m), method="nls")
    est = res.nls.result.fit.estimate
    for name, tv, tol in (  # the viscous at 5 %: the observed +2.6 % with margin
        ("J_m@axis", tr.mass, 0.005),
        ("Tc", tr.coulomb, 0.01),
        ("offset@axis", tr.offset, 0.01),
        ("sigma2", tr.viscous, 0.05),
    ):
        assert abs(est[name] / tv - 1) < tol, (name, est[name], tv)
    im = res.nls.inverse_model["estimates"]
    assert abs(im["Fv"] / tr.viscous - 1) < 0.01 and abs(im["M[axis]"] / tr.mass - 1) < 0.005
