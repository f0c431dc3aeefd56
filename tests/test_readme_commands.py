"""Every command of the README's ``sh`` blocks runs (so a README command cannot break again).

The commands are extracted from README.md here, at test time: a command added to the README
later is run too, as written, unless it is listed in :data:`REDUCED` or :data:`NOT_RUN`. They
run in order in one scratch folder (``examples/`` and ``benchmarks/`` linked in), so a command
that reads what an earlier one wrote (``validate --params out/screws/params.toml``) gets it.
``servoforge ...`` runs in-process through ``servoforge.cli.main`` and ``python SCRIPT ...``
through ``runpy`` (no interpreter start per command); each must exit 0.

Reductions (to keep this test near a minute of CPU; each still runs the command's code path
with the README's arguments, and the full form is tested elsewhere, named per entry):

- the bundled axis-B identify without the NLS (``--method procedure``): the full fit is ~1 min
  of CPU (``tests/test_identify_examples.py``, ``tests/test_nls_fit.py``);
- ``check`` of a heavy group: only that the pattern selects rows (the rows run in
  ``tests/test_checks_*.py`` and in CI's ``servoforge check``);
- benchmarks: their smoke/quick options, or the smallest sizes they take;
- ``simulate rig``: the README's command with fewer sine amplitudes and speeds (same code);
- codegen: ``--no-verify`` (the SIL verification is ``tests/test_codegen_sil.py``) and the host
  target when no Cortex-M4 compiler is installed.

Not run (:data:`NOT_RUN`): the two quick-start installs (they create the venv this test runs
in), ``pip install`` (network) and the Dask cluster commands (daemons;
``tests/test_fleet.py`` runs a LocalCluster).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import runpy
import shlex
import shutil
import sys
from pathlib import Path

import pytest

from servoforge.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def readme_commands() -> list[str]:
    """The commands of the README's ```sh blocks: continuation lines joined, comments cut."""
    out: list[str] = []
    for block in re.findall(r"^```sh\n(.*?)^```", README.read_text(), flags=re.S | re.M):
        text = re.sub(r"\\\n\s*", " ", block)
        for line in text.splitlines():
            words = shlex.split(line, comments=True)
            if words:
                out.append(shlex.join(words))
    return out


#: Commands not run, with the reason (prefix match).
NOT_RUN = {
    "python3 -m venv": "the quick-start installs: they build the venv this test runs in",
    "pip install": "network access; the extra is installed by '.[test]'",
    "dask ": "starts a Dask scheduler/worker daemon; tests/test_fleet.py runs a LocalCluster",
    "servoforge identify fleet.toml --out out/fleet --scheduler": "needs the Dask daemons above",
}

#: README command -> the argv that runs instead (reason in the module docstring).
REDUCED = {
    "servoforge identify examples/axis-b-virtual/manifest.toml --out out/axis-b": [
        "--method",
        "procedure",
        "--no-plots",
    ],
    "python benchmarks/bench_models.py": ["--quick"],
    "python benchmarks/bench_identify.py": ["--smoke"],
    "python benchmarks/coverage_nls.py --extra-sets": None,  # -> --quick
    "python benchmarks/coverage_nls.py --coverage --jobs 2": None,  # -> --quick
    "python benchmarks/bench_fleet.py": ["--joints", "2", "--method", "procedure"],
    "python benchmarks/bench_mfc.py": ["--baseline-ticks", "200"],
    "servoforge codegen --preset thesis-2link --out out/ctrl": ["--no-verify"],
}
#: The heavy ``check`` groups: only the pattern is checked (it selects rows).
CHECK_PATTERN_ONLY = ("identify.", "nls.", "sec44.", "mfc.*")


def _argv(cmd: str) -> list[str]:
    words = shlex.split(cmd)
    if cmd in REDUCED:
        extra = REDUCED[cmd]
        if extra is None:  # coverage_nls: one quick realization instead
            return words[:2] + ["--quick"]
        words = words + extra
    if words[:2] == ["servoforge", "codegen"] and "cortex-m4" in words:
        if shutil.which("arm-none-eabi-gcc") is None:
            words[words.index("cortex-m4")] = "host"
        words.append("--no-verify")
    if words[:3] == ["servoforge", "simulate", "rig"]:
        words += ["--quiet"]
    return words


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A folder like a checkout: examples/ and benchmarks/ linked, a small fleet and two plain
    manifests for the fleet commands (``fleet.toml``, ``a/``, ``b/``)."""
    from datetime import date

    from servoforge.identify.fleet_sim import make_virtual_fleet

    d = tmp_path_factory.mktemp("readme")
    for sub in ("examples", "benchmarks"):
        (d / sub).symlink_to(ROOT / sub)
    make_virtual_fleet(
        d, n_joints=2, dates=(date(2026, 1, 15),), changed={}, speeds_rpm=(10, 60, 150)
    )
    mans = sorted(p for p in d.rglob("manifest.toml") if "examples" not in p.parts)
    for name, m in zip(("a", "b"), mans[:2], strict=True):
        shutil.copytree(m.parent, d / name)
    cwd = os.getcwd()
    os.chdir(d)
    yield d
    os.chdir(cwd)


def _run(words: list[str], stdout_to: str | None) -> int:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        if words[0] == "servoforge":
            rc = main(words[1:])
        else:
            assert words[0] in ("python", "python3"), words
            saved = sys.argv
            sys.argv = words[1:]
            try:
                runpy.run_path(words[1], run_name="__main__")
                rc = 0
            except SystemExit as exc:
                rc = 0 if exc.code in (None, 0) else exc.code
            finally:
                sys.argv = saved
    if stdout_to:
        Path(stdout_to).write_text(buf.getvalue())
    return rc


COMMANDS = readme_commands()


def test_the_readme_has_its_commands():
    """The extraction sees the README's blocks (a parser change cannot skip them all)."""
    assert len(COMMANDS) >= 30
    assert any(c.startswith("servoforge identify examples/screw-drives") for c in COMMANDS)
    assert sum(c.startswith("python3 -m venv") for c in COMMANDS) == 2


@pytest.mark.parametrize("cmd", COMMANDS)
def test_readme_command(cmd, scratch):
    for prefix, why in NOT_RUN.items():
        if cmd.startswith(prefix):
            pytest.skip(why)
    words = _argv(cmd)
    stdout_to = None
    if ">" in words:  # `cmd > file`
        k = words.index(">")
        words, stdout_to = words[:k], words[k + 1]
    if words[:2] == ["servoforge", "check"] and "--only" in words:
        pat = words[words.index("--only") + 1]
        if pat in CHECK_PATTERN_ONLY:
            from servoforge.checks import _matches, collect

            ids = [i for e in collect() for i in e.ids if _matches(i, pat)]
            assert ids, f"'{pat}' selects no check row"
            return
    assert _run(words, stdout_to) == 0, cmd
