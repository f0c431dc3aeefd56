"""``servoforge.codegen.templating.render``: the one renderer of the shipped C templates."""

from __future__ import annotations

import re

import pytest

from servoforge.codegen.templating import TemplateError, render, template_names


def test_every_shipped_template_renders_strictly():
    names = template_names()
    assert {"ctrl.c.in", "ctrl.h.in", "params.h.in", "sil_main.c.in"} <= set(names)
    for name in names:
        with pytest.raises(TemplateError, match="no value for"):
            render(name)  # every template has placeholders; none may be left as text


def test_render_substitutes_and_refuses_a_missing_value():
    text = render("sil_main.c.in", prefix="ab")
    assert "ab_ctrl_init(&a" in text and "{{" not in text
    assert not re.search(r"\{\{\s*\w+\s*\}\}", text)
    with pytest.raises(TemplateError, match="no template"):
        render("nope.c.in")
