"""The one renderer of servoforge's text templates (``codegen/c_templates/``, package data).

A template is a text file whose placeholders are ``{{name}}`` (an identifier, optional spaces
inside the braces). ``{{`` appears in none of the C, Make or CMake the templates hold, while
``$`` (Make, CMake, shell) and ``@`` (Make) do, so the C, Makefiles and CMake files stay
verbatim. Rendering is strict: a placeholder without a value is an error naming the template
and the placeholder (a misspelt name never ships as literal text); values not used by the
template are allowed (one set of values serves several templates).
"""

from __future__ import annotations

import re
from importlib import resources

__all__ = ["TemplateError", "render", "template_names"]

_PLACEHOLDER = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")
_PACKAGE = "servoforge.codegen"
_FOLDER = "c_templates"


class TemplateError(KeyError):
    """A template is missing, or one of its placeholders has no value."""


def template_names() -> list[str]:
    """File names of the shipped templates."""
    root = resources.files(_PACKAGE).joinpath(_FOLDER)
    return sorted(p.name for p in root.iterdir() if p.is_file())


def render(name: str, **values: object) -> str:
    """Return the template ``name`` with its placeholders filled in.

    ``name`` is a file in ``codegen/c_templates/``; each placeholder ``{{key}}`` is replaced
    by ``str(values[key])``.

    Parameters
    ----------
    name
        The template's file name.
    **values
        The placeholders' values.

    Returns
    -------
    str
        The filled-in text.

    Raises
    ------
    TemplateError
        No such template, or a placeholder without a value.
    """
    path = resources.files(_PACKAGE).joinpath(_FOLDER, name)
    if not path.is_file():
        raise TemplateError(f"no template {name!r} in servoforge/codegen/{_FOLDER}")
    text = path.read_text(encoding="utf-8")
    missing = sorted({m.group(1) for m in _PLACEHOLDER.finditer(text)} - values.keys())
    if missing:
        raise TemplateError(f"template {name!r}: no value for {', '.join(missing)}")
    return _PLACEHOLDER.sub(lambda m: str(values[m.group(1)]), text)
