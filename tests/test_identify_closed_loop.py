"""Issue 16 item 4 through the default pipeline: the rigid-body rule of
:func:`servoforge.identify.pipeline.rigid_body_rule`.

The data: the virtual rigid linear and rotary axes of
:mod:`servoforge.identify.closed_loop_axis` (8 s at 1 kHz, P/PI cascade not told to the fit,
5e-8 m / 2^22-count encoder, 1 % force noise, seed 16), a manifest without ``[rig.NAME.loop]``
and without ``[fit] start`` (inertia and offset fitted), identified by ``pipeline.run`` with
``--model classical``. Before the rule the result was the NLS's, whose torque residual
regresses the force on the twice-differentiated noisy position (errors in variables):
linear mass -0.58 % (-7.6 SE), rotary viscous +2.6 % (+4.2 SE). Now the result's inertia,
viscous, Coulomb and offset are IDIM-IV's; the targets are the issue's: mass within 0.5 %,
viscous, Coulomb and offset within 1 %, all within 3 standard errors. Seeds 16-35
(``benchmarks/idim_axes.py --monte-carlo 20``, benchmarks/idim_axes.txt): every estimate
within 0.56 % (mass within 0.15 %) and within 3 SE, mean err/SE within +-0.23. Before the
IDIM left out the samples within 2 / cutoff (not 1 / cutoff) of a reversal's slow ones, the
rotary mass at seed 17 was +0.074 %, +3.2 SE, and +1.26 SE on average over the seeds: the
filtered stick mismatch, a bias of the same sign in every seed. The tests use seed 16.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from servoforge.identify import pipeline
from servoforge.identify.closed_loop_axis import LINEAR_AXIS, ROTARY_AXIS, write_axis_log
from servoforge.identify.manifest import load_manifest

FIT = '\n[fit]\nmodel = "classical"\ninertia = true\noffset = true\n'
TARGETS = (("J_m@axis", 0.005), ("sigma2", 0.01), ("Tc", 0.01), ("offset@axis", 0.01))


def _manifest(folder: Path, axis, fit: str = FIT) -> Path:
    m = write_axis_log(folder, *axis)
    text = m.read_text()
    assert "[fit" not in text and ".loop]" not in text  # no start values, no declared loop
    m.write_text(text + fit)
    return m


@pytest.fixture(scope="module")
def manifests(tmp_path_factory) -> dict[str, Path]:
    """Each axis's log and manifest, simulated once for the module."""
    return {
        label: _manifest(tmp_path_factory.mktemp(label), axis)
        for label, axis in (("linear", LINEAR_AXIS), ("rotary", ROTARY_AXIS))
    }


@pytest.fixture(scope="module", params=["linear", "rotary"])
def axis_result(request, manifests):
    axis = LINEAR_AXIS if request.param == "linear" else ROTARY_AXIS
    return axis, pipeline.run(load_manifest(manifests[request.param]), model="classical")


def _values(params) -> dict[str, float]:
    c = params["classical"]
    return {"J_m@axis": params.rig.J_m, "sigma2": c.sigma2, "Tc": c.Tc, "offset@axis": c.offset}


def test_default_result_meets_the_targets(axis_result):
    """The parameter file the pipeline writes meets the issue's targets on both axes, with
    the IDIM-IV standard errors reported beside (observed, linear: mass -0.001 % (-0.01 SE),
    viscous +0.07 %, Coulomb -0.05 %, offset -0.06 %; rotary: +0.006 %, +0.30 %, -0.07 %,
    -0.05 %, all within 1.3 SE)."""
    axis, res = axis_result
    tr = axis[0]
    truth = {"J_m@axis": tr.mass, "sigma2": tr.viscous, "Tc": tr.coulomb, "offset@axis": tr.offset}
    rb = res.rigid_body
    assert rb is not None and rb["estimator"] == "IDIM-IV"
    got = _values(res.params())
    for name, tol in TARGETS:
        b, se, tv = got[name], rb["parameters"][name]["se"], truth[name]
        # the file holds exactly the reported IDIM-IV value (copied, no arithmetic)
        assert b == rb["parameters"][name]["estimate"]
        assert abs(b - tv) <= tol * abs(tv), (name, b, tv)
        assert abs(b - tv) <= 3 * se, (name, b, tv, se)
        print(
            f"{name:12s} {tv:10.5g} {b:11.6g} {se:9.2g} {(b - tv) / tv:+8.3%} {(b - tv) / se:+6.2f}"
        )
    # T_S = T_C: no Stribeck drop in these data (the NLS's T_S is at its bound T_C)
    assert res.params()["classical"].Ts == got["Tc"]


def test_nls_values_are_reported_beside(axis_result):
    """report.json keeps the NLS fit as it was and adds ``rigid_body`` with both; the summary
    says which is the result and why; the parameter file's assumptions say it too."""
    axis, res = axis_result
    rep = res.report()
    nls = rep["nls"]["fits"]["classical"]["parameters"]
    for name, row in rep["rigid_body"]["parameters"].items():
        assert row["nls_estimate"] == nls[name]["estimate"]
        assert row["estimate"] == rep["nls"]["inverse_model"]["estimates"][row["idim_name"]]
    text = "\n".join(res.summary_lines())
    assert "result: rigid-body parameters" in text and "errors in variables" in text
    assert any("from IDIM-IV, not the NLS" in a for a in res.params().meta["assumptions"])
    # the 3-SE disagreement is no longer a warning: the result is IDIM-IV's already
    assert not any("differ from the inverse model" in w for w in res.warnings)


def test_without_the_rule_the_nls_fails_the_target(manifests):
    """The oracle that the rule is needed (and that this test file can fail): on the linear
    axis the NLS mass the result held before is biased by more than 3 of its SE and the
    issue's 0.5 % (observed -0.58 %, -7.6 SE)."""
    res = pipeline.run(load_manifest(manifests["linear"]), model="classical")
    row = res.rigid_body["parameters"]["J_m@axis"]
    tv = LINEAR_AXIS[0].mass
    assert abs(row["nls_estimate"] - tv) > 3 * row["nls_se"]
    assert abs(row["nls_estimate"] - tv) > 0.005 * tv


def test_rule_does_not_fire_with_a_held_inertia(manifests, tmp_path):
    """With J_m held (no ``[fit] inertia``) the NLS is another model than the IDIM's: the
    result stays the NLS's and the held inertia is warned about."""
    src = manifests["linear"]
    shutil.copy(src.parent / "run.csv", tmp_path / "run.csv")
    m = tmp_path / "manifest.toml"
    m.write_text(src.read_text().replace("inertia = true\n", ""))
    res = pipeline.run(load_manifest(m), model="classical")
    assert res.rigid_body is None
    assert res.params()["classical"].Tc == res.nls.result.fit.estimate["Tc"]
    assert any("J_m" in w and "is held" in w for w in res.warnings)


def test_rule_does_not_fire_on_the_bundled_axis_b():
    """The bundled virtual axis B (open-loop and PD logs, LuGre, Sec. 4.3.4 procedure): the
    result's parameter file is the NLS's, unchanged by the rule."""
    ex = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"
    res = pipeline.run(load_manifest(ex / "manifest.toml"))
    assert res.rigid_body is None and "rigid_body" not in res.report()
    assert res.params().to_toml() == res.nls.params(res.manifest).to_toml()
