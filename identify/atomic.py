"""Atomic output directories: a result set appears whole or not at all."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..models.errors import InputError

__all__ = ["atomic_dir"]


@contextmanager
def atomic_dir(out: str | Path, marker: str) -> Iterator[Path]:
    """Yield a temporary directory next to ``out``; on success it replaces ``out``.

    On any exception the temporary directory is removed and ``out`` is left as it was.
    An existing ``out`` is replaced only if it is empty or holds ``marker`` (a file every
    result set of this kind has), so a mistyped ``--out`` never deletes unrelated files; its
    old content is removed after the new one is in place.
    """
    target = Path(out)
    if target.exists() and not target.is_dir():
        raise InputError("output path exists and is not a directory", path=target)
    if target.is_dir() and any(target.iterdir()) and not (target / marker).is_file():
        raise InputError(
            f"output directory exists and is not a previous result set (no {marker})",
            path=target,
            hint="choose a new --out directory, or empty this one",
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if target.exists():
        old = target.parent / f".{target.name}.old-{tmp.name}"
        target.rename(old)
    tmp.rename(target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
