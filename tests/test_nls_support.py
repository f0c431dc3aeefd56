"""Which logs the NLS fit needs follows from the parameters it actually fits ([fit] fixed /
free, the sigma0 law, the model): identify.nls.check_supports, LuGre and classical paths."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from servoforge.cli import main
from servoforge.identify.logs import read_log
from servoforge.identify.manifest import load_manifest
from servoforge.identify.nls import check_supports, prepare_logs
from servoforge.identify.nls.classical import prepare_classical
from servoforge.models.errors import InputError
from servoforge.models.paramset import load_parameter_file

EX = Path(__file__).resolve().parents[1] / "examples" / "axis-b-virtual"
TRUTH = load_parameter_file(EX / "truth.toml").friction

# the rig and format tables of the bundled manifest (everything before its first [[log]])
_BUNDLED = (EX / "manifest.toml").read_text()
HEAD = _BUNDLED[: _BUNDLED.index("[[log]]")]
SPEEDS = (5, 20, 50, 200)
MAP = [f"stribeck/{d}{s}rpm.csv" for s in SPEEDS for d in ("", "n")]
#: the bristle parameters of the sigma0(z) law, held at the truth
BRISTLE_Z = f"k1 = {TRUTH.k1}, k2 = {TRUTH.k2}, k3 = {TRUTH.k3}, sigma1 = {TRUTH.sigma1}"


def _log(files, kind, rig, extra=""):
    fl = ", ".join(f'"{f}"' for f in files)
    return f'\n[[log]]\nfiles = [{fl}]\nkind = "{kind}"\nrig = "{rig}"\nformat = "trace"\n{extra}'


CONST = _log(MAP, "constant_speed", "free")
SINE = _log(["sine/sine_8pct.csv"], "sine_torque", "fixed", "frequency = 2.0\n")


def _manifest(tmp: Path, logs: str, fit: str = "") -> Path:
    for f in [*MAP, "sine/sine_8pct.csv"]:
        (tmp / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(EX / f, tmp / f)
    shutil.copy(EX / "truth.toml", tmp / "truth.toml")
    (tmp / "manifest.toml").write_text(HEAD + (f"\n[fit]\n{fit}\n" if fit else "") + logs)
    return tmp / "manifest.toml"


def _check(man_path: Path, model: str | None = None) -> None:
    """check_supports on the problems the chosen model's fit would solve (no solve)."""
    man = load_manifest(man_path)
    if model == "classical" or man.fit.model == "classical":
        import dataclasses

        man = dataclasses.replace(man, fit=dataclasses.replace(man.fit, model="classical"))
        probs = prepare_classical([read_log(e) for e in man.logs], man.fit)
    else:
        probs = prepare_logs([read_log(e) for e in man.logs], man.fit)
    check_supports(man, probs)


@pytest.mark.parametrize(
    ("fit", "field", "names"),
    [
        # default: both sigma0 laws fitted, every bristle parameter free
        ("", "fit.model", "k1, k2, k3, sigma1"),
        # the z law's parameters held, but the selection also fits the constant law's sigma0
        (f"fixed = {{ {BRISTLE_Z} }}", "fit.sigma0", "sigma0"),
        # one law, one bristle parameter left free
        (
            f'sigma0 = "z"\nfixed = {{ k1 = {TRUTH.k1}, k2 = {TRUTH.k2}, k3 = {TRUTH.k3} }}',
            "fit.model",
            "sigma1",
        ),
        # declared free in [fit] free: the refusal names that field
        (
            'sigma0 = "constant"\nfree = ["Tc", "sigma0"]\nfixed = { sigma1 = 0.06 }',
            "fit.free",
            "sigma0",
        ),
        # a fitted inertia needs an accelerated log on its rig
        (f'sigma0 = "z"\nfixed = {{ {BRISTLE_Z} }}\ninertia = ["free"]', "fit.inertia", "J_m@free"),
    ],
)
def test_constant_speed_only_refused_for_a_free_dynamic_parameter(tmp_path, fit, field, names):
    """Constant-speed runs alone cannot determine a bristle parameter (or an inertia: a = 0)
    that is free: refused before solving, naming the manifest field that frees it and the
    parameters, and saying which log kinds would do."""
    with pytest.raises(InputError) as err:
        _check(_manifest(tmp_path, CONST, fit))
    e = err.value
    assert e.field == field, str(e)
    assert e.message.startswith(names + " ("), str(e)
    assert "sine_torque or step_torque" in str(e)


@pytest.mark.parametrize(
    "fit",
    [
        f'sigma0 = "z"\nfixed = {{ {BRISTLE_Z} }}',
        f"fixed = {{ {BRISTLE_Z}, sigma0 = 4.0 }}",  # both laws' bristle parameters held
        f'sigma0 = "constant"\nfixed = {{ sigma0 = 4.0, sigma1 = {TRUTH.sigma1} }}',
        'sigma0 = "z"\nfree = ["Tc", "Ts", "sigma2", "vs"]',  # not free per [fit] free
        'sigma0 = "constant"\nfree = ["Tc", "Ts", "sigma2", "vs"]',
    ],
)
def test_constant_speed_only_accepted_when_dynamic_parameters_held(tmp_path, fit):
    """The same logs are accepted once every parameter that needs a dynamic log is held
    (fixed, or left out of [fit] free) in every law that will be fitted."""
    _check(_manifest(tmp_path, CONST, fit))


def test_stribeck_parameters_need_sliding_logs_unless_held(tmp_path):
    """A sine log alone (stiction, no sliding run) cannot determine the Stribeck curve:
    refused naming ``log`` (as before) while T_C, T_S, sigma_2, v_s are free; accepted when
    they are held."""
    with pytest.raises(InputError) as err:
        _check(_manifest(tmp_path, SINE))
    assert err.value.field == "log"
    assert err.value.message.startswith("Tc, Ts, sigma2, vs (LuGre model, sigma0(z) law)")
    fixed = f"Tc = {TRUTH.Tc}, Ts = {TRUTH.Ts}, sigma2 = {TRUTH.sigma2}, vs = {TRUTH.vs}"
    _check(_manifest(tmp_path, SINE, f"fixed = {{ {fixed} }}"))


def test_classical_path_uses_the_same_rule(tmp_path):
    """The classical model (Eq. 4.3: no bristle parameters) accepts constant-speed runs
    alone; a sine log alone is refused for its free Stribeck parameters and accepted once
    they are held and only the offset is fitted; holding everything is refused as nothing
    to fit (``fit.fixed``)."""
    _check(_manifest(tmp_path, CONST, 'model = "classical"'))
    with pytest.raises(InputError) as err:
        _check(_manifest(tmp_path, SINE, 'model = "classical"'))
    assert err.value.field == "log" and "classical model" in str(err.value)
    fixed = f"Tc = {TRUTH.Tc}, Ts = {TRUTH.Ts}, sigma2 = {TRUTH.sigma2}, vs = {TRUTH.vs}"
    _check(_manifest(tmp_path, SINE, f'model = "classical"\nfixed = {{ {fixed} }}\noffset = true'))
    with pytest.raises(InputError) as err:
        _check(_manifest(tmp_path, SINE, f'model = "classical"\nfixed = {{ {fixed} }}'))
    assert err.value.field == "fit.fixed" and "nothing to fit" in str(err.value)


def test_cli_refuses_with_exit_2_and_fits_when_held(tmp_path, capsys):
    """Through ``servoforge identify --method nls``: constant-speed runs with the bristle
    parameters free exit 2 with the field named and nothing written; with them held at the
    truth the fit runs and recovers the Stribeck curve from these 8 runs (observed: T_C -0.4 %,
    T_S -0.4 %, sigma_2 +0.9 %, v_s +3.4 %; with the torque residual's bristle pre-roll,
    T_C +0.04 %, T_S +0.01 %, sigma_2 -0.09 %, v_s -0.64 %; bounds: the issue's 3 % for T_C,
    T_S, sigma_2 and 10 % for v_s on the bundled set)."""
    man = _manifest(tmp_path, CONST)
    rc = main(["identify", str(man), "--out", str(tmp_path / "o"), "--method", "nls", "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "fit.model" in err and "k1, k2, k3, sigma1" in err
    assert not (tmp_path / "o").exists()
    man = _manifest(tmp_path, CONST, f'sigma0 = "z"\nfixed = {{ {BRISTLE_Z} }}')
    out = tmp_path / "ok"
    rc = main(["identify", str(man), "--out", str(out), "--method", "nls", "--quiet", "--no-plots"])
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())["nls"]
    assert sorted(rep["fits"]["z"]["parameters"]) == ["Tc", "Ts", "sigma2", "vs"]
    rows = {c["parameter"]: c for c in rep["comparison_with_truth"]}
    for name, tol in (("Tc", 0.03), ("Ts", 0.03), ("sigma2", 0.03), ("vs", 0.10)):
        assert abs(rows[name]["nls_relative_error"]) < tol, (name, rows[name])


def test_per_direction_values_need_a_log_moving_in_negative_velocity(tmp_path):
    """``[fit] per_direction``: the v < 0 values need a sliding log that moves in v < 0;
    positive-speed runs alone are refused naming ``fit.per_direction`` (LuGre and classical),
    runs in both directions are accepted."""
    pos_only = _log([f"stribeck/{s}rpm.csv" for s in SPEEDS], "constant_speed", "free")
    for fit in (f'sigma0 = "z"\nfixed = {{ {BRISTLE_Z} }}\n', 'model = "classical"\n'):
        with pytest.raises(InputError) as err:
            _check(_manifest(tmp_path, pos_only, fit + "per_direction = true"))
        assert err.value.field == "fit.per_direction", str(err.value)
        assert err.value.message.startswith("Tc_neg, Ts_neg, sigma2_neg, vs_neg (")
        assert "moving in v < 0" in err.value.message
        _check(_manifest(tmp_path, CONST, fit + "per_direction = true"))
        _check(_manifest(tmp_path, pos_only, fit))  # one set for both directions
