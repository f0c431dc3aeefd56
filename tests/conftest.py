"""Shared builders of the test suite, and its CI policy for missing optional imports.

Builders (fixtures):

- ``arm_samples``: seeded random arm states and parameter sets, from the same generator as the
  check rows (:func:`servoforge.models.samples.random_arm_samples`).
- ``axis_b_virtual``: manifests over the bundled virtual axis-B logs
  (``examples/axis-b-virtual``): its rig and format tables, ``[[log]]`` blocks, copies of
  chosen logs into a test folder.
- ``screw_subset``: a manifest over a few bundled EPOS logs of ``driveNo1``
  (``examples/screw-drives-tro2021``), copied into a test folder.
- ``snapshot``: ``snapshot(root)`` maps every file under ``root`` to its bytes and permission
  bits (:func:`snapshot_files`), to show that a refused command changed nothing.
- ``refused``: ``refused(argv, root, *words)`` runs the CLI and asserts exit 2, every word in
  the message, no traceback and nothing under ``root`` changed; returns the message.

Policy: under ``CI=true`` a test skipped by ``pytest.importorskip`` fails instead (the test
extra installs everything the suite imports, so a missing module in CI is a broken install,
not an optional feature); the compiler tests follow the same rule for missing compilers.
"""

from __future__ import annotations

import os
import shutil
import stat
from collections.abc import Callable, Iterable
from pathlib import Path

import pytest

from servoforge.models.samples import ArmSample, random_arm_samples

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _under_ci() -> bool:
    return os.environ.get("CI", "").lower() == "true"


@pytest.hookimpl(hookwrapper=True)  # old-style wrapper: pytest >= 7.4 (the test extra's floor)
def pytest_runtest_makereport(item, call):
    """Turn an ``importorskip`` skip into a failure under ``CI=true``."""
    outcome = yield
    rep = outcome.get_result()
    exc = call.excinfo
    if (
        rep.skipped
        and _under_ci()
        and exc is not None
        and exc.errisinstance(pytest.skip.Exception)
        and str(exc.value).startswith("could not import")
    ):
        rep.outcome = "failed"
        rep.longrepr = f"{exc.value} -- required under CI=true (tests/conftest.py)"


@pytest.fixture(scope="session")
def arm_samples() -> list[ArmSample]:
    """50 random arm states and parameter sets (seed 12345); the first k of them are the
    samples of ``random_arm_samples(k, 12345)``."""
    return random_arm_samples(50, 12345)


class VirtualAxisB:
    """Manifests over the bundled virtual axis-B logs (CVODES-simulated, truth known)."""

    root = EXAMPLES / "axis-b-virtual"

    def __init__(self) -> None:
        bundled = (self.root / "manifest.toml").read_text()
        #: the rig and format tables of the bundled manifest (everything before its [[log]])
        self.head = bundled[: bundled.index("[[log]]")]

    @staticmethod
    def log(files: Iterable[str], kind: str, rig: str, extra: str = "") -> str:
        """A ``[[log]]`` block in the bundled ``trace`` format; ``extra``: more keys."""
        fl = ", ".join(f'"{f}"' for f in files)
        return (
            f'\n[[log]]\nfiles = [{fl}]\nkind = "{kind}"\nrig = "{rig}"\nformat = "trace"\n{extra}'
        )

    def copy(self, dest: Path, files: Iterable[str]) -> None:
        """Copy the bundled logs ``files`` (paths relative to the example) and the truth."""
        for f in files:
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(self.root / f, dest / f)
        shutil.copy(self.root / "truth.toml", dest / "truth.toml")

    def manifest(self, dest: Path, logs: str, fit: str = "", files: Iterable[str] = ()) -> Path:
        """Write ``dest/manifest.toml``: the bundled head, a ``[fit]`` table with the lines
        ``fit`` (if any) and the ``logs`` blocks; ``files`` are copied in first."""
        self.copy(dest, files)
        path = dest / "manifest.toml"
        path.write_text(self.head + (f"\n[fit]\n{fit}\n" if fit else "") + logs)
        return path


@pytest.fixture(scope="session")
def axis_b_virtual() -> VirtualAxisB:
    """Builder of manifests over the bundled virtual axis-B logs (see :class:`VirtualAxisB`)."""
    return VirtualAxisB()


SCREW = EXAMPLES / "screw-drives-tro2021"


def _screw_subset(tmp: Path, keep: list[str]) -> Path:
    """``tmp/manifest.toml``: the bundled screw-drive manifest's rigs and formats and one
    ``[[log]]`` block per file of ``keep`` (paths under ``experiments/driveNo1``, copied in;
    ``steady_state/...`` is a constant-speed log, anything else a start-stop log)."""
    text = (SCREW / "manifest.toml").read_text(encoding="utf-8")
    head = text[: text.index("[[log]]")]
    blocks = []
    for rel in keep:
        src = SCREW / "experiments" / "driveNo1" / rel
        dst = tmp / "experiments" / "driveNo1" / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
        kind = "constant_speed" if rel.startswith("steady_state") else "start_stop"
        blocks.append(_block(text, rel, kind))
    p = tmp / "manifest.toml"
    p.write_text(head + "".join(blocks), encoding="utf-8")
    return p


def _block(text: str, rel: str, kind: str) -> str:
    """The bundled manifest's driveNo1 [[log]] block of ``kind``, listing only ``rel``."""
    for b in text.split("[[log]]")[1:]:
        if "driveNo1" in b and f'kind = "{kind}"' in b:
            keys = [ln for ln in b.splitlines()[1:] if not ln.startswith(("files", "exclude"))]
            files = f'files = ["experiments/driveNo1/{rel}"]'
            return "\n".join(["[[log]]", files, *keys]) + "\n"
    raise AssertionError(f"no driveNo1 {kind} block in the bundled manifest")


@pytest.fixture(scope="session")
def screw_subset():
    """Builder ``screw_subset(dest, files)`` of a manifest over a few bundled driveNo1 logs
    (``files`` relative to ``experiments/driveNo1``; see :func:`_screw_subset`)."""
    return _screw_subset


def snapshot_files(root: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``root`` (symlinks not followed) with its bytes and permission bits."""
    return {
        str(p.relative_to(root)): (p.read_bytes(), stat.S_IMODE(p.stat().st_mode))
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.is_symlink()
    }


@pytest.fixture
def snapshot() -> Callable[[Path], dict[str, tuple[bytes, int]]]:
    """:func:`snapshot_files`, for a test to compare the files before and after."""
    return snapshot_files


@pytest.fixture
def refused(capsys) -> Callable[..., str]:
    """``refused(argv, root, *words)``: the CLI exits 2 with every word in its message, no
    traceback, and nothing under ``root`` changed (bytes and modes); returns the message."""
    from servoforge.cli import main

    def run(argv: list[str], root: Path, *words: str) -> str:
        before = snapshot_files(root)
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2, err
        assert "Traceback" not in err
        for w in words:
            assert w in err, (w, err)
        assert snapshot_files(root) == before
        return err

    return run
