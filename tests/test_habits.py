"""Project habits that can drift: one version source (the installed metadata is
``servoforge.__version__``, which pyproject.toml reads), CI running exactly the README's test
command, and the constraints file pinning every direct dependency."""

from __future__ import annotations

import re
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

import servoforge
from servoforge.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_one_version_source(capsys):
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in meta["project"] and "version" in meta["project"]["dynamic"]
    assert re.fullmatch(r"\d+\.\d+\.\d+", servoforge.__version__)
    assert version("servoforge") == servoforge.__version__
    with pytest.raises(SystemExit) as e:  # argparse's version action exits
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"servoforge {servoforge.__version__}"


def test_changelog_names_the_version():
    text = (ROOT / "CHANGELOG.md").read_text()
    assert f"## [{servoforge.__version__}]" in text


def _readme_test_command() -> str:
    readme = (ROOT / "README.md").read_text()
    (cmd,) = [
        ln for ln in readme.splitlines() if ln.startswith("python3 -m venv") and "pytest" in ln
    ]
    return cmd


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    cmd = _readme_test_command()
    assert cmd in ci  # one line of .ci/run, character for character
    assert "pip install -q -c constraints.txt -e '.[test]'" in cmd


def _name(req: str) -> str:
    return re.sub(r"[-_.]+", "-", re.split(r"[\[<>=!~ ;]", req, maxsplit=1)[0].lower())


def test_constraints_pin_every_direct_dependency():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    direct = {_name(r) for r in meta["dependencies"] + meta["optional-dependencies"]["test"]}
    direct |= {"distributed"}  # dask[distributed]: the extra's own distribution
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, sep, ver = line.partition("==")
            assert sep and re.fullmatch(r"[0-9][0-9a-z.]*", ver.strip()), line  # exact pins
            pins[_name(name)] = ver.strip()
    assert direct <= set(pins), sorted(direct - set(pins))
    assert {"casadi", "numpy"} <= set(pins)
