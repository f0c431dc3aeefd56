"""Result directories that appear whole or not at all, and never lose a file of the user's.

Every servoforge command that writes a directory of results (``identify --out``,
``simulate rig --out``, and any later writer such as ``codegen --out``) goes through
:func:`result_dir`. Its rule:

1. A missing or empty ``--out`` directory is created.
2. Servoforge keeps a list of the files it wrote, with their SHA-256, in the result set
   (:data:`FILE_LIST`, ``.servoforge-files``). A rerun replaces only those files.
3. Files the user added to a result set (notes, figures) are kept: they are moved into the new
   result set at the same relative path. If the new result set writes a file of the same name,
   the run is refused and nothing changes.
4. A listed file whose content the user has changed since servoforge wrote it is not
   overwritten: the run is refused and says which file.
5. A non-empty directory without the file list is not a servoforge result set: refused, and
   so is a result set of another kind (each writer names its kind, e.g. ``identify``; an
   ``identify --out`` onto a ``simulate rig`` data set would otherwise replace the logs).
6. The new result set is written in a temporary directory next to ``--out`` and renamed into
   place; on any error (including a read-only parent) the old one is left as it was.

Every refusal is an :class:`~servoforge.models.errors.InputError` naming the path and what to do.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError
from .jsonio import dumps

__all__ = ["FILE_LIST", "default_mode", "result_dir", "write_error"]

#: Name of the list of servoforge's own files inside a result set.
FILE_LIST = ".servoforge-files"


def _umask() -> int:
    """Return the process's file-creation mask (read by setting and restoring it)."""
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


def default_mode(*, directory: bool = False) -> int:
    """Permission bits a new file (0666) or folder (0777) gets under the current umask.

    ``tempfile.mkstemp``/``mkdtemp`` create 0600/0700 whatever the umask; servoforge's results
    must be readable by whoever the user's umask lets read them (a shared rig PC).
    """
    return (0o777 if directory else 0o666) & ~_umask()


def write_error(err: OSError, path: str | Path, *, option: str | None = None) -> InputError:
    """Return an :class:`InputError` for an ``OSError`` met while writing ``path`` (what to do)."""
    p = Path(path)
    # Permission first: an unwritable folder given as a folder (--plot) is not "a directory
    # where a file was expected".
    if isinstance(err, PermissionError) or err.errno in (1, 13, 30):
        what, hint = (
            f"cannot be written ({err.strerror}: a read-only or immutable location?)",
            "choose a writable location",
        )
    elif isinstance(err, IsADirectoryError) or p.is_dir():
        what, hint = "is an existing directory", "give a file name (e.g. DIR/name.csv)"
    else:
        what, hint = f"cannot be written ({err.strerror})", "check the path and free space"
    return InputError(f"output {what}", path=p, field=option, hint=hint)


def _mode_of(path: Path, default: int) -> int:
    try:
        return stat.S_IMODE(path.stat().st_mode) if path.is_dir() else default
    except OSError:
        return default


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files(root: Path) -> list[str]:
    return sorted(
        str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() or p.is_symlink()
    )


def _read_list(target: Path) -> tuple[str, dict[str, str]] | None:
    f = target / FILE_LIST
    if not f.is_file():
        return None
    try:
        data = json.loads(f.read_text(encoding="utf-8"))
        files = data["files"]
        if not isinstance(files, dict):
            raise TypeError
        return str(data.get("kind", "")), {str(k): str(v) for k, v in files.items()}
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise InputError(
            f"the list of servoforge's files ({FILE_LIST}) is damaged",
            path=f,
            hint="choose a new --out directory",
        ) from None


def _plan(target: Path, option: str, kind: str) -> list[str]:
    """Validate an existing ``target``; return the user's files to carry over."""
    if target.exists() and not target.is_dir():
        raise InputError(
            "output path exists and is not a directory",
            path=target,
            field=option,
            hint="give a directory name",
        )
    if not target.is_dir():
        return []
    present = _files(target)
    if not present:
        return []
    listed = _read_list(target)
    if listed is not None and listed[0] != kind:
        raise InputError(
            f"output directory is a result set of '{listed[0]}', not of '{kind}'; replacing "
            "it would delete what that command wrote (e.g. the logs you identify from)",
            path=target,
            field=option,
            hint="choose a new directory for this result set",
        )
    own = None if listed is None else listed[1]
    if own is None:
        raise InputError(
            f"output directory exists, is not empty and is not a servoforge result set (no "
            f"{FILE_LIST}); servoforge does not replace files it did not write",
            path=target,
            field=option,
            hint="choose a new directory, or empty this one",
        )
    for rel, digest in own.items():
        f = target / rel
        if f.is_file() and not f.is_symlink() and _sha256(f) != digest:
            raise InputError(
                "this file of the previous result set was changed after servoforge wrote it; "
                "a rerun would overwrite the change",
                path=f,
                field=option,
                hint="rename or move the file, or choose a new directory",
            )
    return [rel for rel in present if rel not in own and rel != FILE_LIST]


@contextmanager
def result_dir(out: str | Path, *, kind: str, option: str = "--out") -> Iterator[Path]:
    """Yield a temporary directory to write a result set into; on success it becomes ``out``.

    See the module docstring for the rule. ``kind`` names the writer (``"identify"``,
    ``"simulate rig"``, ``"codegen"``): a result set is only ever replaced by one of its own
    kind. ``option`` names the command-line option in messages. The body writes files into
    the yielded directory only; on any exception there, ``out`` is left untouched.

    Raises
    ------
    InputError
        ``out`` is a file, a foreign non-empty directory or a result set of another kind,
        holds a changed servoforge file or a user file the new result set would overwrite, or
        cannot be written.
    """
    target = Path(out)
    keep = _plan(target, option, kind)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
        # mkdtemp makes 0700: a result set gets the mode of the one it replaces, else the
        # umask's (others on a shared rig PC may read results if the umask lets them)
        os.chmod(tmp, _mode_of(target, default_mode(directory=True)))
    except OSError as err:
        raise write_error(err, target, option=option) from None
    try:
        yield tmp
        written = _files(tmp)
        clash = sorted(set(keep) & set(written))
        if clash:
            raise InputError(
                f"the new result set writes '{clash[0]}', a file the user added to the previous "
                "one",
                path=target / clash[0],
                field=option,
                hint="rename or move that file, or choose a new directory",
            )
        listing = {rel: _sha256(tmp / rel) for rel in written}
        (tmp / FILE_LIST).write_text(
            dumps({"writer": "servoforge", "kind": kind, "files": listing}, indent=1) + "\n",
            encoding="utf-8",
        )
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise write_error(err, target, option=option) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _swap(target, tmp, keep, option)


def _swap(target: Path, tmp: Path, keep: list[str], option: str) -> None:
    """Carry the user's files into ``tmp`` and put ``tmp`` in place of ``target``."""
    moved: list[str] = []
    old: Path | None = None
    try:
        for rel in keep:
            dst = tmp / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.rename(target / rel, dst)
            moved.append(rel)
        if target.exists():
            old = target.parent / f".{target.name}.old-{tmp.name.strip('.')}"
            os.rename(target, old)
        os.rename(tmp, target)
    except OSError as err:
        # Undo in reverse order: the old result set and the user's files go back.
        if old is not None and old.exists() and not target.exists():
            os.rename(old, target)
        for rel in reversed(moved):
            os.rename(tmp / rel, target / rel)
        shutil.rmtree(tmp, ignore_errors=True)
        raise write_error(err, target, option=option) from None
    if old is not None:
        # Only servoforge's own files are left in it (the user's were moved out).
        shutil.rmtree(old, ignore_errors=True)
