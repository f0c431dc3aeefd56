"""The public API: every re-exported name resolves, lazily, and the imports stay cheap."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

PACKAGES = ("models", "design", "identify", "codegen")


@pytest.mark.parametrize("name", PACKAGES)
def test_every_name_in_all_resolves(name: str) -> None:
    pkg = importlib.import_module(f"servoforge.{name}")
    assert pkg.__all__, "a subpackage without public names"
    assert len(set(pkg.__all__)) == len(pkg.__all__)
    for attr in pkg.__all__:
        assert not attr.startswith("_"), f"private name {attr} re-exported"
        obj = getattr(pkg, attr)
        # a re-exported function/class is the one its module defines (no copy, no stub)
        mod = getattr(obj, "__module__", None)
        if mod is not None and not isinstance(obj, type(pkg)):
            assert mod.startswith(f"servoforge.{name}"), (attr, mod)
    assert sorted(dir(pkg)) == sorted(pkg.__all__)


@pytest.mark.parametrize("name", PACKAGES)
def test_unknown_name_is_attribute_error(name: str) -> None:
    pkg = importlib.import_module(f"servoforge.{name}")
    with pytest.raises(AttributeError, match="no_such_name"):
        pkg.no_such_name  # noqa: B018


def test_documented_imports() -> None:
    from servoforge.codegen import generate_package
    from servoforge.design import design_mfc, discrete_controller, run_case
    from servoforge.identify import pipeline
    from servoforge.models import load_parameter_file, load_preset, plant

    assert callable(pipeline.run) and callable(plant.plant_function)
    assert design_mfc.__module__ == "servoforge.design.mfc.design"
    assert discrete_controller.__module__ == "servoforge.design.mfc.controllers"
    assert run_case.__module__ == "servoforge.design.mfc.simulation"
    assert load_preset.__module__ == load_parameter_file.__module__ == "servoforge.models.paramset"
    assert generate_package.__module__ == "servoforge.codegen.generate"


def test_codegen_command_uses_the_library_function() -> None:
    # the command is a thin layer: its helpers are the codegen package's (one implementation)
    from servoforge.codegen import generate
    from servoforge.commands import codegen as cmd

    assert cmd.check_drive is generate.check_drive
    assert cmd.load_friction is generate.load_friction
    assert cmd.generate_package is generate.generate_package


def test_package_imports_are_cheap() -> None:
    # in a fresh interpreter: importing the four subpackages imports none of their
    # submodules, no CasADi and no matplotlib (PEP 562: first use imports)
    code = (
        "import sys\n"
        "import servoforge.models, servoforge.design, servoforge.identify, servoforge.codegen\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('casadi', 'matplotlib')"
        " or m.count('.') >= 2 and m.startswith('servoforge.')"
        " and m != 'servoforge.models._lazy')\n"
        "print(heavy)\n"
        "from servoforge.models import plant, load_preset\n"
        "print('matplotlib' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split("\n")
    assert out[0] == "[]", out[0]
    assert out[1] == "False", "servoforge.models.plant imported matplotlib"
