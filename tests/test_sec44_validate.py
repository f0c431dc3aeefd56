"""``servoforge validate``: logs simulated through the NLS fit's simulate_log, compared."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from fnmatch import fnmatch
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from servoforge.cli import main
from servoforge.commands.validate import friction_for, validate_manifest
from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.models.friction import friction_vector, stribeck_function
from servoforge.models.params import StribeckParams
from servoforge.models.paramset import ParameterSet, load_parameter_file

ROOT = Path(__file__).resolve().parents[1] / "examples"
VIRT = ROOT / "axis-b-virtual"
SCREW = ROOT / "screw-drives-tro2021"


def _subset(src: Path, tmp: Path, keep: list[str]) -> Path:
    """A copy of ``src``'s manifest whose [[log]] tables list only ``keep`` (absolute paths)."""
    text = (src / "manifest.toml").read_text()
    head, *blocks = text.split("[[log]]")
    out = [head]
    for b in blocks:
        pats = re.findall(r'"([^"]+)"', re.search(r"^files = \[([^\]]*)\]", b, re.M).group(1))
        mine = [f for f in keep if any(fnmatch(f, p) for p in pats)]
        if not mine:
            continue
        files = "files = " + json.dumps([str(src / f) for f in mine])
        body = re.sub(r"^files = \[[^\]]*\]", files, b, flags=re.M)
        body = re.sub(r"^exclude = \[[^\]]*\]\n", "", body, flags=re.M)
        out.append("[[log]]" + body)
    p = tmp / "manifest.toml"
    p.write_text("".join(out))
    return p


def test_virtual_rig_with_its_truth(tmp_path):
    keep = [
        "stribeck/50rpm.csv",
        "stribeck/n100rpm.csv",
        "sine/sine_10pct.csv",
        "step/step_5pct.csv",
    ]
    man = load_manifest(_subset(VIRT, tmp_path, keep))
    truth = load_parameter_file(VIRT / "truth.toml")
    res = {Path(r.file).name: r for r in validate_manifest(man, truth)}
    assert set(res) == {Path(k).name for k in keep}
    q = 2 * math.pi / 65536
    for name in ("sine_10pct.csv", "step_5pct.csv"):
        r = res[name]
        assert r.sim.signal == "position"
        # the truth reproduces the log to its encoder quantization (rms q/sqrt(12)) plus the
        # logged torque's 0.2 % noise entering as input: within 4 q/sqrt(12)
        assert r.sim.rms < 4 * q / math.sqrt(12), (name, r.sim.rms)
    for name in ("50rpm.csv", "n100rpm.csv"):
        r = res[name]
        assert r.sim.signal == "torque" and r.kind == "constant_speed"
        # static map at the truth: the mean error is the noise's mean, 0.19 mN m / sqrt(500)
        assert abs(r.mean) < 5 * 0.002 * 0.095 / math.sqrt(500)
    # T_C 10 % larger (T_S kept): S(v) = T_C + (T_S - T_C) exp(-(v/v_s)^2) rises by
    # 0.1 T_C (1 - exp(-(v/v_s)^2)) on the static map, with the sign of v
    f = truth.friction
    wrong = truth.replace(friction=replace(f, Tc=1.1 * f.Tc, Tc_neg=1.1 * f.negative("Tc")))
    bad = {Path(r.file).name: r for r in validate_manifest(man, wrong)}
    for name, rpm in (("50rpm.csv", 50.0), ("n100rpm.csv", -100.0)):
        v = rpm * math.pi / 30
        shift = math.copysign(0.1 * f.Tc * (1 - math.exp(-((v / f.vs) ** 2))), v)
        # 2 %: the truth's own mean error (noise, < 0.5 % of the shift) and speed ripple
        assert_allclose(bad[name].mean - res[name].mean, shift, rtol=0.02)


def test_classical_set_is_the_static_map(tmp_path):
    keep = [
        "experiments/driveNo1/steady_state/0.096kg/50.csv",
        "experiments/driveNo1/steady_state/0.096kg/n50.csv",
    ]
    man = load_manifest(_subset(SCREW, tmp_path, keep))
    cl = StribeckParams(
        Tc=2.1e-3,
        Ts=2.7e-3,
        sigma2=4.9e-5,
        vs=4.5,
        Tc_neg=3.0e-3,
        Ts_neg=3.5e-3,
        sigma2_neg=4.1e-5,
        vs_neg=2.3,
    )
    ps = ParameterSet({"classical_driveNo1": cl}, {"name": "c"})
    name, lugre = friction_for(ps, "driveNo1")
    assert name == "classical_driveNo1" and lugre.sigma1 == 0.0
    res = validate_manifest(man, ps, inertia=1e-6)
    st = stribeck_function()
    for r in res:
        # the stiff-bristle LuGre along the measured speed is Eq. 4.3 at that speed, plus
        # J_m a (zero mean at constant speed): compare the means, 1e-3 relative (1 rpm steps
        # in the logged speed make a few transients of the bristle state)
        log = [lg for lg in man.logs if str(lg.path).endswith(r.file.split("0.096kg/")[1])][0]
        lg = read_log(replace(log, rig=replace(log.rig, J_m=1e-6)))
        v = np.asarray(lg["velocity"])[1:-1]
        static = np.array(st.map(v.size)(v, friction_vector(cl))).ravel()
        assert_allclose(np.mean(r.sim.simulated), np.mean(static), rtol=1e-3)


def test_cli(tmp_path, capsys):
    keep = [
        "experiments/driveNo1/steady_state/0.096kg/50.csv",
        "experiments/driveNo1/start_stop/50.csv",
    ]
    man = _subset(SCREW, tmp_path, keep)
    p = tmp_path / "p.toml"
    p.write_text("[classical_driveNo1]\nTc = 2.1e-3\nTs = 2.7e-3\nsigma2 = 4.9e-5\nvs = 4.5\n")
    assert main(["validate", str(man), "--params", str(p)]) == 2  # no J_m anywhere
    assert "J_m" in capsys.readouterr().err
    plots = tmp_path / "plots"
    assert (
        main(["validate", str(man), "--params", str(p), "--inertia", "1e-6", "--plot", str(plots)])
        == 0
    )
    out = capsys.readouterr().out
    assert "static friction map only" in out and "not simulated" in out
    assert len(list(plots.glob("*.png"))) == 1  # the start-stop log is listed, not simulated
    assert main(["validate", str(man), "--params", str(p), "--inertia", "1e-6", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["logs"][0]["static_map_only"] is True
