"""Package layout: one namespace, and dependencies that flow one way.

models <- design <- codegen; models <- identify. The parent package's glue (cli, commands,
checks) may import everything; no subpackage imports the glue.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

ALLOWED = {
    "models": {"models"},
    "design": {"models", "design"},
    "identify": {"models", "identify"},
    "codegen": {"models", "design", "codegen"},
}
SUBPACKAGES = set(ALLOWED)


def _imports(path: Path, package: str) -> set[str]:
    """servoforge subpackages imported by a module of ``package`` (absolute or relative).

    A relative import is resolved from the module's own package path, so a module of a
    nested package (``design/mfc/simulation.py``) importing ``..interp`` is read as
    ``servoforge.design.interp``, not as a top-level ``servoforge`` module.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"))
    # Installed package path of the module: servoforge.<package>[.<sub>...]
    rel = path.relative_to(ROOT / package).parent.parts if package != "servoforge" else ()
    own = ["servoforge"] + ([] if package == "servoforge" else [package]) + list(rel)
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.startswith("servoforge"):
                parts = node.module.split(".")
                found.add(parts[1] if len(parts) > 1 else "servoforge")
            elif node.level >= 1:
                base = own[: len(own) - (node.level - 1)]
                parts = base + ((node.module or "").split(".") if node.module else [])
                if len(parts) >= 2 and parts[1] in SUBPACKAGES:
                    found.add(parts[1])
                else:
                    found.add("servoforge")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("servoforge"):
                    parts = alias.name.split(".")
                    found.add(parts[1] if len(parts) > 1 else "servoforge")
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_dependencies_flow_one_way(package):
    bad = {}
    for path in (ROOT / package).rglob("*.py"):
        extra = _imports(path, package) - ALLOWED[package]
        if extra:
            bad[str(path.relative_to(ROOT))] = sorted(extra)
    assert not bad, f"forbidden imports: {bad}"


def test_no_generic_top_level_names(tmp_path):
    """The installed environment has servoforge.models etc. and no bare ``models``.

    Run in an isolated interpreter (-I: no cwd, PYTHONPATH or user site on sys.path) from an
    empty directory, so the checkout's own folders cannot answer for the installation.
    """
    code = (
        "import importlib.util as u\n"
        "for n in ('models', 'design', 'identify', 'codegen'):\n"
        "    assert u.find_spec(n) is None, n\n"
        "    assert u.find_spec('servoforge.' + n) is not None, n\n"
    )
    res = subprocess.run(
        [sys.executable, "-I", "-c", code], cwd=tmp_path, capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr


def test_parent_init_imports_no_subpackage():
    assert _imports(ROOT / "servoforge" / "__init__.py", "servoforge") == set()
