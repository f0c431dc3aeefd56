"""The CSV reading core shared by the points reader and the log reader: located cells.

Both ``servoforge.design.interp_io`` (points files: comma-separated, SI) and
``servoforge.identify.logs`` (drive exports: any delimiter, decimal comma, metadata above the
header, a units row) split lines into fields, find and check a header row, read a units row
and turn cells into finite floats. The rules live here once, and every refusal is an
:class:`~servoforge.models.errors.InputError` naming the file, the 1-based line (as an editor
shows it) and the column. What a reader adds (the unit tables, sampling checks, streaming) it
keeps.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

from .errors import InputError

__all__ = [
    "clean_line",
    "split_fields",
    "numbered_rows",
    "find_header",
    "check_header",
    "check_width",
    "cell_value",
    "norm_unit",
    "units_row",
]

#: Delimiters a one-column header is searched for (a file separated by another one).
OTHER_DELIMITERS = (";", "\t", "|", ",")


def clean_line(line: str, strip_trailing: str = "") -> str:
    """Return ``line`` without its line end and trailing debris.

    ``line`` without its line end and, with ``strip_trailing``, without those trailing
    characters (and blanks and tabs).
    """
    line = line.rstrip("\r\n")
    if strip_trailing:
        line = line.rstrip(strip_trailing + " \t")
    return line


def split_fields(line: str, delimiter: str = ",", *, strip_trailing: str = "") -> list[str]:
    """Return the fields of one line.

    Fields of one line: split at ``delimiter``, blanks stripped, one pair of enclosing
    double quotes removed.

    Parameters
    ----------
    line
        One line (its line end is removed).
    delimiter
        The field separator.
    strip_trailing
        Characters removed from the end of the line first (spreadsheet debris such as a
        trailing ``;``), with blanks and tabs.

    Returns
    -------
    list of str
        The fields.
    """
    out = []
    for f in clean_line(line, strip_trailing).split(delimiter):
        f = f.strip()
        if len(f) >= 2 and f[0] == f[-1] == '"':
            f = f[1:-1]
        out.append(f)
    return out


def numbered_rows(
    text: str, delimiter: str = ",", *, comment: str | None = "#"
) -> list[tuple[int, list[str]]]:
    """Return the numbered, non-blank rows of ``text``, split into fields.

    The non-blank rows of ``text`` with their 1-based line numbers, split into fields;
    rows whose first field starts with ``comment`` are skipped.

    Returns
    -------
    list of (int, list of str)
        ``(line, fields)`` per row.
    """
    rows = []
    for i, raw in enumerate(text.splitlines()):
        if not raw.strip():
            continue
        fs = split_fields(raw, delimiter)
        if not "".join(fs) or (comment and fs[0].startswith(comment)):
            continue
        rows.append((i + 1, fs))
    return rows


def find_header(
    lines: Sequence[str],
    split: Callable[[str], list[str]],
    need: Sequence[str],
    names: Sequence[str],
    *,
    path: str | Path | None,
    limit: int = 200,
    hint_missing: str = "",
    hint_none: str = "",
) -> tuple[int, list[str]]:
    """Return the first of the first ``limit`` lines that holds every column of ``need``.

    Parameters
    ----------
    lines
        The file's first lines.
    split
        Line -> fields.
    need
        Column names the header must hold.
    names
        Every declared column name (the closest header is the one holding most of them).
    path
        The file, for the error.
    limit
        How many lines are searched (a metadata block of any length up to it is skipped).
    hint_missing, hint_none
        Appended to the hint of the two refusals.

    Returns
    -------
    (int, list of str)
        0-based index of the header line and its fields.

    Raises
    ------
    InputError
        ``missing column(s) ...`` at the closest line, or ``no header row found`` at line 1.
    """
    best, best_n = None, 0
    for i, line in enumerate(lines[:limit]):
        fs = split(line)
        if all(nm in fs for nm in need):
            return i, fs
        n = sum(1 for nm in names if nm in fs)
        if n > best_n:
            best, best_n = (i, fs), n
    if best is not None:
        i, fs = best
        missing = [nm for nm in need if nm not in fs]
        raise InputError(
            f"missing column(s) {', '.join(repr(m) for m in missing)}",
            path=path,
            line=i + 1,
            hint=f"this header has {', '.join(repr(f) for f in fs)}; {hint_missing}",
        )
    raise InputError(
        f"no header row found: no line holds the column(s) {', '.join(repr(n) for n in need)}",
        path=path,
        line=1,
        hint=hint_none,
    )


def check_header(header: Sequence[str], *, path: str | Path | None, line: int) -> None:
    """Refuse an empty or a repeated column name, at its column (1-based).

    Raises
    ------
    InputError
        ``empty column name`` or ``duplicate column 'x' (columns i, j)``.
    """
    seen: dict[str, int] = {}
    for k, h in enumerate(header):
        if not h:
            raise InputError("empty column name", path=path, line=line, column=k + 1)
        if h in seen:
            raise InputError(
                f"duplicate column '{h}' (columns {seen[h] + 1}, {k + 1})",
                path=path,
                line=line,
                column=k + 1,
                hint="rename one of them",
            )
        seen[h] = k


def check_width(
    fields: Sequence[str],
    header: Sequence[str],
    *,
    path: str | Path | None,
    line: int,
    need: int | None = None,
    short_hint: str | None = None,
    long_hint: str | None = None,
    allow_empty_extra: bool = False,
) -> None:
    """Refuse a row with too few or too many fields.

    Refuse a row with fewer fields than ``need`` (default: the header's) or more than the
    header has (empty extra fields allowed with ``allow_empty_extra``).

    Raises
    ------
    InputError
        ``row has n fields, the header has m`` (at the first missing column's name) or ``row
        has n fields, the declared columns need k``; too many: at the first extra column.
    """
    n, m = len(fields), len(header)
    if need is None and n < m:
        raise InputError(
            f"row has {n} fields, the header has {m}",
            path=path,
            line=line,
            column=header[n],
            hint=short_hint,
        )
    if need is not None and n < need:
        raise InputError(
            f"row has {n} fields, the declared columns need {need}",
            path=path,
            line=line,
            hint=short_hint,
        )
    if m and n > m and not (allow_empty_extra and not any(fields[m:])):
        raise InputError(
            f"row has {n} fields, the header has {m}",
            path=path,
            line=line,
            column=m + 1,
            hint=long_hint,
        )


def cell_value(
    cell: str,
    *,
    name: str,
    path: str | Path | None,
    line: int,
    column: int | str,
    decimal: str = ".",
    text_hint: str | None = None,
    nonfinite_hint: str | None = None,
) -> float:
    """Return a cell as a finite float (``decimal`` ``","``: a decimal comma).

    Parameters
    ----------
    cell
        The field's text.
    name
        The column's role in messages (a signal or axis name).
    path, line, column
        Where the cell is (``column``: a number, a name or ``"3 (Torque)"``).
    decimal
        The decimal separator of the file.
    text_hint, nonfinite_hint
        What to do, for text and for NaN/Inf.

    Returns
    -------
    float
        The value.

    Raises
    ------
    InputError
        ``text 'x' in numeric column NAME`` or ``nan in column NAME is not a finite value``.
    """
    s = cell.strip()
    try:
        v = float(s.replace(",", ".") if decimal == "," else s)
    except ValueError:
        raise InputError(
            f"text {s!r} in numeric column {name}",
            path=path,
            line=line,
            column=column,
            hint=text_hint,
        ) from None
    if not math.isfinite(v):
        raise InputError(
            f"{s} in column {name} is not a finite value",
            path=path,
            line=line,
            column=column,
            hint=nonfinite_hint,
        )
    return v


def norm_unit(u: str) -> str:
    """Return a unit as the unit tables spell it.

    A unit as the unit tables spell it: blanks, ``*`` and ``·`` dropped, lower case except
    for the symbols whose case matters (``°``, ``µs``, ``‰``).
    """
    u = u.strip().replace("·", "").replace("*", "").replace(" ", "")
    return u if u in ("°", "µs", "‰") else u.lower()


def units_row(
    lines: Sequence[str],
    row: int,
    split: Callable[[str], list[str]],
    *,
    path: str | Path | None,
) -> list[str]:
    """Return the fields of the units row at 0-based line ``row`` (under the header).

    Raises
    ------
    InputError
        When the file ends before it.
    """
    if row >= len(lines):
        raise InputError("the units row under the header is missing", path=path, line=row + 1)
    return split(lines[row])
