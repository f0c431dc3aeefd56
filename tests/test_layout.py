"""Package layout: one namespace, and dependencies that flow one way.

models <- design <- codegen; models <- identify. The parent package's glue (cli, commands,
checks) may import everything; no subpackage imports the glue.
"""

from __future__ import annotations

import ast
import importlib.util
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
    """servoforge subpackages imported by a module of ``package`` (absolute or relative)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.startswith("servoforge"):
                parts = node.module.split(".")
                found.add(parts[1] if len(parts) > 1 else "servoforge")
            elif node.level == 1:
                found.add(package)
            elif node.level >= 2:
                head = (node.module or "").split(".")[0]
                found.add(head if head in SUBPACKAGES else "servoforge")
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


def test_no_generic_top_level_names():
    for name in ("models", "design", "identify", "codegen"):
        assert importlib.util.find_spec(name) is None, f"'{name}' is importable at top level"
        assert importlib.util.find_spec(f"servoforge.{name}") is not None


def test_parent_init_imports_no_subpackage():
    assert _imports(ROOT / "servoforge" / "__init__.py", "servoforge") == set()
