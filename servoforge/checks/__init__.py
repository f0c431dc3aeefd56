"""The ``servoforge check`` registry: thesis statements tested against derivations.

How to add rows
---------------
Put a module in this package (it is discovered automatically; nothing else is edited) and
decorate a function with :func:`register`, declaring the ids of the rows it returns::

    @register("lugre.steady-1rad", "lugre.steady-curve")
    def _lugre_steady() -> list[Row]:
        ...
        return [compare("lugre.steady-1rad", "Sec. 4.2.2 (1)", "friction at 1 rad/s",
                        expected=1.4, value=t_fr, rtol=1e-6, atol=0.0)]

One function may compute once and return several rows. ``--only`` selects by declared id, so
unselected functions are not run.

Verdicts
--------
PASS / FAIL
    the derived value is / is not within tolerance of the thesis's value.
ERRATUM
    the thesis prints something (a value or formula: ``printed``) that its own stated result
    contradicts; the derivation agrees with the stated result (``expected``) and not with
    the printed one. ``erratum`` names the entry in the thesis notes (or a new number).
NOTE
    a derived figure worth seeing that has no expectation.
"""

from __future__ import annotations

import fnmatch
import importlib
import pkgutil
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

from ..models.jsonio import jsonable

__all__ = [
    "Row",
    "register",
    "compare",
    "erratum",
    "note",
    "fail",
    "collect",
    "run_checks",
    "within",
]

VERDICTS = ("PASS", "FAIL", "ERRATUM", "NOTE")


@dataclass
class Row:
    """One checked thesis statement.

    Attributes
    ----------
    id
        Stable dotted identifier, e.g. ``lugre.breakaway``.
    ref
        Thesis reference (section, equation, table, figure).
    statement
        What the thesis states, in a sentence.
    expected
        The thesis's value (or the value its statement implies); None for a NOTE.
    value
        What servoforge derived or simulated.
    tol
        The tolerance as text, e.g. ``rtol 2e-2``.
    verdict
        PASS, FAIL, ERRATUM or NOTE.
    printed
        For ERRATUM rows: what the thesis prints, and what follows from it.
    erratum
        For ERRATUM rows: the erratum's number in the thesis notes (``"2"``) or ``"new"``.
    detail
        Free text: method, units, why the tolerance.
    seconds
        Wall time of the function that produced the row (shared among its rows).
    """

    id: str
    ref: str
    statement: str
    expected: Any
    value: Any
    tol: str
    verdict: str
    printed: Any = None
    erratum: str | None = None
    detail: str = ""
    seconds: float = 0.0

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"unknown verdict {self.verdict!r}")

    def to_json(self) -> dict[str, Any]:
        """JSON-safe dict by the project's one policy (non-finite values become null)."""
        return jsonable(asdict(self))


def within(value: float, expected: float, rtol: float, atol: float) -> bool:
    """``|value - expected| <= atol + rtol |expected|``, False for NaN."""
    value, expected = float(value), float(expected)
    return bool(abs(value - expected) <= atol + rtol * abs(expected))


def _tol_text(rtol: float, atol: float) -> str:
    parts = []
    if rtol:
        parts.append(f"rtol {rtol:.0e}")
    if atol:
        parts.append(f"atol {atol:.0e}")
    return ", ".join(parts) or "exact"


def compare(
    id: str,
    ref: str,
    statement: str,
    *,
    expected: float,
    value: float,
    rtol: float,
    atol: float = 0.0,
    detail: str = "",
) -> Row:
    """PASS if ``value`` is within ``atol + rtol |expected|`` of ``expected``, else FAIL."""
    ok = within(value, expected, rtol, atol)
    return Row(
        id,
        ref,
        statement,
        float(expected),
        float(value),
        _tol_text(rtol, atol),
        "PASS" if ok else "FAIL",
        detail=detail,
    )


def erratum(
    id: str,
    ref: str,
    statement: str,
    *,
    printed: Any,
    expected: float,
    value: float,
    rtol: float,
    atol: float = 0.0,
    number: str,
    printed_value: float | None = None,
    detail: str = "",
) -> Row:
    """Make an ERRATUM row: a printed value or formula contradicts the thesis's own stated result.

    Verdict ERRATUM if ``value`` (the derivation with the correction) matches ``expected``
    (the stated result) and, when given, ``printed_value`` (what the printed version leads to)
    does not; FAIL otherwise (the correction does not explain the statement).
    """
    ok = within(value, expected, rtol, atol)
    if printed_value is not None and within(printed_value, expected, rtol, atol):
        ok = False  # the printed version would agree too: then it is no erratum
        detail = (detail + "; " if detail else "") + "printed version also agrees: not an erratum"
    return Row(
        id,
        ref,
        statement,
        float(expected),
        float(value),
        _tol_text(rtol, atol),
        "ERRATUM" if ok else "FAIL",
        printed=printed,
        erratum=number,
        detail=detail,
    )


def note(id: str, ref: str, statement: str, *, value: Any, detail: str = "") -> Row:
    """Make a NOTE row: a derived figure without expectation."""
    return Row(id, ref, statement, None, value, "-", "NOTE", detail=detail)


def fail(id: str, ref: str, statement: str, *, detail: str) -> Row:
    """Return a row whose computation raised: reported as FAIL with the reason."""
    return Row(id, ref, statement, None, None, "-", "FAIL", detail=detail)


@dataclass
class _Entry:
    ids: tuple[str, ...]
    func: Callable[[], Iterable[Row]]
    module: str = field(default="")


_REGISTRY: list[_Entry] = []


def register(*ids: str) -> Callable[[Callable[[], Iterable[Row]]], Callable[[], Iterable[Row]]]:
    """Register a check function that returns the rows ``ids`` (in any order)."""
    if not ids:
        raise ValueError("declare the ids of the rows the check returns")

    def deco(func: Callable[[], Iterable[Row]]) -> Callable[[], Iterable[Row]]:
        taken = {i for e in _REGISTRY for i in e.ids}
        dup = taken.intersection(ids) | {i for i in ids if ids.count(i) > 1}
        if dup:
            raise ValueError(f"check ids registered twice: {sorted(dup)}")
        _REGISTRY.append(_Entry(tuple(ids), func, func.__module__))
        return func

    return deco


def collect() -> list[_Entry]:
    """Import every module of this package and return the registered checks."""
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        importlib.import_module(f"{__name__}.{info.name}")
    return list(_REGISTRY)


def _matches(row_id: str, pattern: str | None) -> bool:
    if not pattern:
        return True
    if any(c in pattern for c in "*?["):
        return fnmatch.fnmatchcase(row_id, pattern)
    return pattern in row_id


def run_checks(
    pattern: str | None = None, progress: Callable[[str], None] | None = None
) -> list[Row]:
    """Run the registered checks whose ids match ``pattern`` (substring or glob).

    A check that raises yields FAIL rows for its ids, with the exception as detail, so one
    broken derivation does not hide the others.
    """
    rows: list[Row] = []
    for entry in collect():
        wanted = [i for i in entry.ids if _matches(i, pattern)]
        if not wanted:
            continue
        if progress:
            progress(", ".join(wanted))
        t0 = time.perf_counter()
        try:
            produced = list(entry.func())
        except Exception as exc:  # report, don't crash the whole table
            produced = [
                fail(i, "-", f"check in {entry.module}", detail=f"{type(exc).__name__}: {exc}")
                for i in entry.ids
            ]
        dt = time.perf_counter() - t0
        got = {r.id for r in produced}
        for r in produced:
            r.seconds = dt
            if r.id not in entry.ids:
                r.verdict, r.detail = "FAIL", f"undeclared row id from {entry.module}"
        for missing in sorted(set(entry.ids) - got):
            produced.append(fail(missing, "-", "declared row", detail="check did not return it"))
        rows.extend(r for r in produced if r.id in wanted or r.id not in entry.ids)
    return rows
