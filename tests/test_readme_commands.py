"""Every command of the README's ``sh`` blocks runs (so a README command cannot break again).

The commands are extracted from README.md here, at test time: a command added to the README
later is run too, as written, unless it is listed in :data:`REDUCED` or :data:`NOT_RUN`. They
run in order in one scratch folder (``examples/`` and ``benchmarks/`` linked in), so a command
that reads what an earlier one wrote (``validate --params out/screws/params.toml``) gets it.
``servoforge ...`` runs in-process through ``servoforge.cli.main`` and ``python SCRIPT ...``
through ``runpy`` (no interpreter start per command); each must exit 0.

Reductions (to keep this test near a minute of CPU on 2 cores; the full form of each is run
elsewhere, named per entry):

- :data:`REDUCED`: the README's arguments plus options that make it small: the bundled axis-B
  identify without the NLS (``--method procedure --no-plots``; the full fit, ~1 min of CPU, is
  ``tests/test_identify_examples.py``), the benchmarks' smoke options, ``codegen
  --no-verify`` (the SIL verification is ``tests/test_codegen_sil.py``) and the host target when
  no Cortex-M4 compiler is installed;
- :data:`PARSE_ONLY` (each 15-120 s of CPU): the command line is parsed by the command's own
  parser (a renamed option, a missing script or an import error fails) and its input files
  must exist, but it is not run; the entry names the test or CI step that runs it;
- ``check`` of a heavy group (:data:`CHECK_PATTERN_ONLY`): only that the pattern selects rows
  (CI's ``servoforge check`` runs them all).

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
    "python benchmarks/bench_identify.py": ["--smoke"],
    "python benchmarks/bench_mfc.py": ["--baseline-ticks", "200"],
    "servoforge codegen --preset thesis-2link --out out/ctrl": ["--no-verify"],
    "python benchmarks/bench_nlink.py": ["--n", "2", "3", "--no-files"],
}
#: README command -> where its full run is tested (here: parsed, inputs checked, not run).
PARSE_ONLY = {
    "python benchmarks/bench_models.py": "CI's servoforge check (plant rows); a benchmark",
    "python benchmarks/bench_fleet.py": "tests/test_fleet.py (pool, LocalCluster)",
    "python benchmarks/coverage_nls.py --extra-sets": "tests/test_nls_coverage.py",
    "python benchmarks/coverage_nls.py --coverage --jobs 2": "tests/test_nls_coverage.py",
    "servoforge simulate mfc --case all --plot out/": "tests/test_mfc_cli.py",
    "servoforge simulate mfc --robot examples/robots/slu-3axis-dh.toml --out out-slu": (
        "tests/test_simulate_robot.py (a shortened 3-axis move)"
    ),
    "servoforge codegen --robot examples/robots/slu-3axis-dh.toml --out out-slu-c": (
        "tests/test_codegen_nlink.py (a shortened 3-axis move)"
    ),
    "servoforge simulate mfc --robot examples/robots/ur5.toml --json": (
        "tests/test_simulate_robot.py (the 3-axis arm); a 2-3 min run"
    ),
    "servoforge simulate verify --plot plots/": "tests/test_sec44.py",
    "servoforge simulate verify --search --json": "tests/test_sec44.py",
    "servoforge validate examples/axis-b-virtual/manifest.toml --params "
    "examples/axis-b-virtual/truth.toml --plot val/": "tests/test_sec44_validate.py",
    "servoforge validate examples/screw-drives-tro2021/manifest.toml --params "
    "out/screws/params.toml --inertia 1e-6": "tests/test_sec44_validate.py",
}
#: The heavy ``check`` groups: only the pattern is checked (it selects rows).
CHECK_PATTERN_ONLY = ("identify.", "nls.", "sec44.", "mfc.*")


def _argv(cmd: str) -> list[str]:
    words = shlex.split(cmd)
    if cmd in REDUCED:
        words = words + REDUCED[cmd]
    if words[:2] == ["servoforge", "codegen"] and "cortex-m4" in words:
        if shutil.which("arm-none-eabi-gcc") is None:
            words[words.index("cortex-m4")] = "host"
        words.append("--no-verify")
    return words


class _Parsed(Exception):
    """Raised by the patched ``parse_args`` once the command line has parsed."""


def _parse_only(words: list[str]) -> None:
    """Parse ``words`` with the command's own parser; its input files must exist."""
    import argparse

    if words[0] == "servoforge":
        from servoforge.cli import build_parser

        build_parser().parse_args(words[1:])
    else:  # a script: run it until its argparse has parsed the README's arguments
        real = argparse.ArgumentParser.parse_args

        def parse(self, args=None, namespace=None):
            real(self, args, namespace)
            raise _Parsed

        saved = sys.argv
        sys.argv = words[1:]
        argparse.ArgumentParser.parse_args = parse
        try:
            with pytest.raises(_Parsed):
                runpy.run_path(words[1], run_name="__main__")
        finally:
            argparse.ArgumentParser.parse_args = real
            sys.argv = saved
    for w in words[1:]:
        if w.endswith((".toml", ".csv", ".py")):
            assert Path(w).exists(), f"{w} does not exist"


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
        d, n_joints=2, dates=(date(2026, 1, 15),), changed={}, speeds_rpm=(10, 30, 60, 150)
    )
    mans = sorted(p for p in d.rglob("manifest.toml") if "examples" not in p.parts)
    for name, m in zip(("a", "b"), mans[:2], strict=True):
        shutil.copytree(m.parent, d / name)
    cwd = os.getcwd()
    os.chdir(d)
    yield d
    os.chdir(cwd)


def _run(words: list[str], stdout_to: str | None) -> int:
    """Run one command in-process; its stdout is printed (or written to ``stdout_to``)."""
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
    else:
        print(buf.getvalue()[-3000:])  # shown by pytest when the command fails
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
    if cmd in PARSE_ONLY:
        _parse_only(shlex.split(cmd))
        return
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
