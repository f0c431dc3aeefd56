"""Atomic output directories for identify (the rule: :mod:`servoforge.models.outdir`)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..models.outdir import result_dir

__all__ = ["atomic_dir"]


@contextmanager
def atomic_dir(out: str | Path, marker: str | None = None) -> Iterator[Path]:
    """Yield a temporary directory that replaces ``out`` on success.

    This is :func:`servoforge.models.outdir.result_dir` (servoforge replaces only the files it
    wrote, keeps the user's, refuses a foreign directory). ``marker``, the file every
    result set of the caller's kind has, names that kind: ``report.json`` identify,
    ``truth.toml`` simulate rig; a result set is only replaced by one of its own kind.
    """
    with result_dir(out, kind=_KINDS.get(marker or "", marker or "servoforge")) as tmp:
        yield tmp


#: The kind of result set each caller's marker file stands for (see ``result_dir``).
_KINDS = {"report.json": "identify", "truth.toml": "simulate rig"}
