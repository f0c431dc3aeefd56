"""One version source: the installed distribution's metadata is ``servoforge.__version__``
(pyproject.toml reads it: ``[tool.setuptools.dynamic]``), and ``--version`` prints it."""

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
