"""Located validation of the project's TOML inputs (manifest, parameter set, fleet, robot file).

``tomllib`` returns plain dicts without positions, so every reader needs the same three things
around it, kept here once: a parse whose error carries the line and column, a locator that
finds the line (and column) of a key inside a ``[table]`` or the k-th ``[[array]]`` table,
and refusals built on it (unknown keys and tables, typed fields with bounds) that name the
file, line, column, field and a hint. Each reader keeps its own messages; this module only
finds where they point.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from .errors import InputError

__all__ = ["TomlDoc", "parse_toml"]

#: A table header, ``[a.b]`` or ``[[a]]`` (quotes dropped, blanks around dots allowed).
_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]\s][^\]]*?)\s*\]\]?\s*(#.*)?$")
#: tomllib (3.11+) ends its messages with the position of the error.
_AT = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
#: tomllib's message for a position past the last line.
_AT_END = re.compile(r"\s*\(at end of document\)\s*$")


def parse_toml(
    text: str, path: str | Path | None, *, error: type[InputError] = InputError
) -> dict[str, Any]:
    """Parse TOML ``text``; a syntax error is raised as ``error`` with its line and column.

    Parameters
    ----------
    text
        The file's text (already decoded, BOM removed).
    path
        The file, named in the error.
    error
        The :class:`InputError` subclass to raise (``ParameterError`` for parameter files).

    Returns
    -------
    dict
        The parsed document.

    Raises
    ------
    InputError
        ``malformed TOML: ...`` located at tomllib's line and column.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = str(err)
        line = column = None
        m = _AT.search(msg)
        if m:  # the message keeps tomllib's "(at line L, column C)" whole
            line, column = int(m.group(1)), int(m.group(2))
        elif _AT_END.search(msg):
            line = max(1, len(text.splitlines()))
        raise error(
            f"malformed TOML: {msg}",
            path=path,
            line=line,
            column=column,
            hint="see https://toml.io for the syntax",
        ) from None


class TomlDoc:
    """A parsed TOML file with a locator for its keys.

    Parameters
    ----------
    path
        The file (named in every error).
    text
        Its text; ``data`` is parsed from it when not given.
    data
        The parsed document, if already parsed.
    error
        The :class:`InputError` subclass the refusals raise.
    """

    def __init__(
        self,
        path: str | Path | None,
        text: str,
        data: dict[str, Any] | None = None,
        *,
        error: type[InputError] = InputError,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.text = text
        self.error = error
        self.data = parse_toml(text, self.path, error=error) if data is None else data
        self.lines = text.splitlines()
        #: (0-based line, dotted name, is an [[array]] header) of every table header
        self.heads: list[tuple[int, str, bool]] = []
        for i, ln in enumerate(self.lines):
            m = _HEADER.match(ln)
            if m:
                name = re.sub(r"\s*\.\s*", ".", m.group(2).replace('"', ""))
                self.heads.append((i, name, m.group(1) == "[["))

    # -- where -------------------------------------------------------------------------------
    def span(self, table: str | None, nth: int | None = None) -> tuple[int, int] | None:
        """Return the 0-based ``[start, stop)`` lines of a table.

        0-based ``[start, stop)`` lines of ``[table]`` (``nth`` None) or of the ``nth``
        (0-based) ``[[table]]``, with the sub-tables that follow it; None if absent.
        """
        if table is None:
            return None
        if nth is None:
            idx = [
                k
                for k, (_, n, a) in enumerate(self.heads)
                if not a and (n == table or n.startswith(table + "."))
            ]
        else:
            arr = [k for k, (_, n, a) in enumerate(self.heads) if a and n == table]
            idx = [arr[nth]] if 0 <= nth < len(arr) else []
        if not idx:
            return None
        k = idx[0]
        # the sub-tables ([rig.fixed.loop], [joint.drive]) belong to the table they follow
        j = k + 1
        while j < len(self.heads) and self.heads[j][1].startswith(table + "."):
            j += 1
        stop = self.heads[j][0] if j < len(self.heads) else len(self.lines)
        return self.heads[k][0], stop

    def locate(
        self,
        table: str | None = None,
        key: str | None = None,
        nth: int | None = None,
        *,
        mention: bool = False,
    ) -> tuple[int | None, int | None]:
        """1-based (line, column) of ``key`` in its table (see :meth:`span`).

        A line assigning the key (``key = ...``) is looked for first, then (``mention``) any
        line containing it; without a hit the table's header line (column None); without
        the table, the whole file is searched and ``(None, None)`` returned if it fails.
        """
        rng = self.span(table, nth)
        lo, hi = rng if rng is not None else (0, len(self.lines))
        if key is not None:
            assign = re.compile(rf"^(\s*)\"?{re.escape(key)}\"?\s*=")
            for i in range(lo, hi):
                m = assign.search(self.lines[i])
                if m:
                    return i + 1, len(m.group(1)) + 1
            if mention:
                for i in range(lo, hi):
                    col = self.lines[i].find(key)
                    if col >= 0:
                        return i + 1, col + 1
        if rng is not None:
            return lo + 1, None
        return None, None

    def line(
        self,
        table: str | None = None,
        key: str | None = None,
        nth: int | None = None,
        *,
        mention: bool = False,
    ) -> int | None:
        """1-based line of ``key`` in its table (:meth:`locate` without the column)."""
        return self.locate(table, key, nth, mention=mention)[0]

    def located(
        self,
        message: str,
        *,
        table: str | None = None,
        key: str | None = None,
        nth: int | None = None,
        field: str | None = None,
        hint: str | None = None,
        mention: bool = False,
        column: bool = False,
        default_line: int | None = None,
    ) -> InputError:
        """Return an error located at ``key`` in ``table`` (the column too when ``column``).

        The refusals below build their errors here; a reader may wrap it as its own ``err``.
        """
        line, col = self.locate(table, key, nth, mention=mention)
        return self.error(
            message,
            path=self.path,
            line=line if line is not None else default_line,
            column=col if column else None,
            field=field,
            hint=hint,
        )

    def table_header_err(self, key: str, message: str, *, hint: str | None = None) -> InputError:
        """Return an error at the header of top-level table ``key`` (or its first assignment)."""
        for i, n, _ in self.heads:
            if n == key or n.startswith(key + "."):
                col = self.lines[i].find(key)
                return self.error(
                    message, path=self.path, line=i + 1, column=col + 1, field=key, hint=hint
                )
        return self.located(message, key=key, field=key, hint=hint, column=True)

    def fill(self, err: InputError) -> InputError:
        """Give a position-less error the line of its field in this file.

        Give an error raised without a position (``field`` "table.key" or "table") the
        line of that key in this file; an error that has a line is returned unchanged.
        """
        if err.line is not None or not err.field:
            return err
        table, _, key = err.field.partition(".")
        line, col = self.locate(table, key or None)
        if line is None:
            return err
        if not key:  # a table: the column of its name in its header
            col = self.lines[line - 1].find(table) + 1 or None
        err.line = line
        if col is not None and err.column is None:
            err.column = col
        err.path = err.path if err.path is not None else self.path
        err.args = (str(err),)
        return err

    def err(self, message: str, **where: Any) -> InputError:
        """Alias of :meth:`located` (readers override it with their own locating rules)."""
        return self.located(message, **where)

    # -- refusals ----------------------------------------------------------------------------
    def check_tables(self, known: Iterable[str], *, hint: str) -> None:
        """Refuse a top-level table not in ``known`` (``unknown table 'x'``)."""
        known = set(known)
        for key in self.data:
            if key not in known:
                raise self.table_header_err(key, f"unknown table '{key}'", hint=hint)

    def check_keys(
        self,
        mapping: Mapping,
        known: Iterable[str],
        *,
        table: str | None,
        nth: int | None = None,
        prefix: str,
        message: str = "unknown key '{key}'",
        hint: str = "known keys: {known}",
        mention: bool = False,
    ) -> None:
        """Refuse a key of ``mapping`` not in ``known``, at its line and column.

        ``message`` and ``hint`` are formatted with ``key`` and ``known`` (sorted, comma
        separated); the field is ``prefix.key``.
        """
        known = set(known)
        for key in mapping:
            if key not in known:
                fmt = {"key": key, "known": ", ".join(sorted(known))}
                raise self.located(
                    message.format(**fmt),
                    table=table,
                    key=key,
                    nth=nth,
                    field=f"{prefix}.{key}",
                    hint=hint.format(**fmt),
                    mention=mention,
                    column=True,
                )

    def number(
        self,
        value: Any,
        *,
        field: str,
        table: str | None = None,
        key: str | None = None,
        nth: int | None = None,
        positive: bool = False,
        nonneg: bool = False,
        lo: float | None = None,
        hi: float | None = None,
        hint: str | None = None,
        mention: bool = False,
        default_line: int | None = None,
    ) -> float:
        """Return a finite number (not a bool), optionally > 0, >= 0 or in ``[lo, hi]``.

        Parameters
        ----------
        value
            The parsed value.
        field
            Its dotted name, for the error (``rig.fixed.J_m``).
        table, key, nth
            Where it is (see :meth:`locate`); ``key`` defaults to the field's last part.
        positive, nonneg, lo, hi
            The bounds.
        hint
            What to do, for a value out of its bounds.
        mention, default_line
            Passed to the locator (see :meth:`located`).

        Returns
        -------
        float
            The value.

        Raises
        ------
        InputError
            ``expected a finite number, got ...`` or ``must be > 0 / >= 0 / in [lo, hi]``.
        """
        key = field.split(".")[-1] if key is None else key
        where = dict(
            table=table, key=key, nth=nth, field=field, mention=mention, default_line=default_line
        )
        bad = isinstance(value, bool) or not isinstance(value, int | float)
        if bad or not math.isfinite(value):
            raise self.located(f"expected a finite number, got {value!r}", **where)
        if positive and value <= 0:
            raise self.located(f"must be > 0, got {value!r}", hint=hint, **where)
        if nonneg and value < 0:
            raise self.located(f"must be >= 0, got {value!r}", hint=hint, **where)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.located(f"must be in [{lo}, {hi}], got {value!r}", hint=hint, **where)
        return float(value)

    def vector(
        self,
        value: Any,
        n: int,
        *,
        field: str,
        table: str | None = None,
        key: str | None = None,
        nth: int | None = None,
    ) -> list[float]:
        """Return a list of ``n`` finite numbers (no bools).

        Returns
        -------
        list of float
            The values.

        Raises
        ------
        InputError
            ``expected a list of n finite numbers, got ...``.
        """
        key = field.split(".")[-1] if key is None else key
        ok = (
            isinstance(value, list)
            and len(value) == n
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            and all(math.isfinite(v) for v in value)
        )
        if not ok:
            raise self.located(
                f"expected a list of {n} finite numbers, got {value!r}",
                table=table,
                key=key,
                nth=nth,
                field=field,
            )
        return [float(v) for v in value]
