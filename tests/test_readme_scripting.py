"""The README's "Scripting" snippets run, in order, as one script (so they cannot rot).

They run in a temporary working directory with ``examples/`` linked in (the snippets name
``examples/axis-b-virtual/manifest.toml`` as a reader in the checkout would).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _snippets() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Scripting\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_scripting_section_has_the_main_entry_points():
    code = "\n".join(_snippets())
    for name in ("load_preset", "arm_functions", "design_mfc", "discrete_controller",
                 "run_case", "pipeline.run", "generate_package"):  # fmt: skip
        assert name in code, name


def test_scripting_snippets_run(tmp_path, monkeypatch, capsys):
    os.symlink(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "readme_scripting"}
    for i, code in enumerate(_snippets()):
        exec(compile(code, f"README.md Scripting snippet {i + 1}", "exec"), namespace)
    out = capsys.readouterr().out
    assert "nominal" in out  # the metrics table
    assert namespace["done"].gate.verified, out
    assert (tmp_path / "out-codegen" / "sf_ctrl.c").is_file()
    assert (tmp_path / "out-identify" / "params.toml").is_file()
