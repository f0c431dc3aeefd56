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
    wrote, keeps the user's, refuses a foreign directory). ``marker`` is accepted for the
    callers written before result sets carried their file list; it no longer decides
    anything, the file list does.
    """
    del marker
    with result_dir(out, option="--out") as tmp:
        yield tmp
