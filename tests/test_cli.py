"""The CLI through its entry point: help, check table and JSON, presets, bad files."""

from __future__ import annotations

import json

import pytest

from servoforge.cli import build_parser, main


def _subcommands(parser):
    for action in parser._subparsers._group_actions:
        yield from action.choices.items()


def test_every_subcommand_has_help(capsys):
    parser = build_parser()
    names = []
    for name, sub in _subcommands(parser):
        names.append(name)
        argv = [name]
        if sub._subparsers is not None:  # a group such as simulate: each target too
            for target, _ in _subcommands(sub):
                with pytest.raises(SystemExit) as e:
                    main([name, target, "--help"])
                assert e.value.code == 0
        with pytest.raises(SystemExit) as e:
            main([*argv, "--help"])
        assert e.value.code == 0
    assert {"check", "presets", "simulate"} <= set(names)


def test_check_json_only(capsys):
    rc = main(["check", "--only", "lugre.breakaway*", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert {r["id"] for r in out} == {"lugre.breakaway", "lugre.breakaway-printed-eq4.6"}
    fields = {"id", "ref", "statement", "expected", "value", "tol", "verdict"}
    assert all(fields <= set(r) for r in out)
    err = next(r for r in out if r["verdict"] == "ERRATUM")
    assert err["erratum"] == "2" and "3.2" in err["printed"]


def test_check_table_and_no_match(capsys):
    assert main(["check", "--only", "lugre.steady-1rad", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "PASS    lugre.steady-1rad" in out and "1 rows: 1 PASS" in out
    assert main(["check", "--only", "no-such-row"]) == 2


def test_presets(capsys, tmp_path):
    assert main(["presets"]) == 0
    assert "thesis-2link" in capsys.readouterr().out
    assert main(["presets", "axis-b"]) == 0
    assert "counts_per_rev = 65536" in capsys.readouterr().out
    out = tmp_path / "mine.toml"
    assert main(["presets", "axis-b", "--export", str(out)]) == 0
    assert main(["presets", "--fields"]) == 0
    assert "kg m^2" in capsys.readouterr().out
    assert main(["simulate", "lugre-demo", "--params", str(out), "--json"]) == 0


def test_bad_params_file_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "[friction]\nTc = 1\nTs = 1.5\nsigma2 = 0.4\nvs = 0.001\nsigma0 = 1e5\n"
        "sigma1 = 1\n[rig]\nJ_m = -1\nK_C = 0\n",
        encoding="utf-8",
    )
    assert main(["simulate", "lugre-demo", "--params", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "rig.J_m" in err and "out of range" in err
    assert main(["simulate", "lugre-demo", "--preset", "nope"]) == 2
    assert "no preset named" in capsys.readouterr().err


def test_lugre_demo_plots(tmp_path, capsys):
    assert main(["simulate", "lugre-demo", "--plot", str(tmp_path)]) == 0
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == [
        "lugre_breakaway.png",
        "lugre_constant_velocity.png",
        "lugre_micro_displacement.png",
        "lugre_steady_curve.png",
        "lugre_stiction_step.png",
    ]
    assert all(p.stat().st_size > 10_000 for p in tmp_path.glob("*.png"))  # real figures
    out = capsys.readouterr().out
    assert "breakaway_torque_Nm" in out
