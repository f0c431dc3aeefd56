"""CSV in and out for the interpolator: 2 ms points in, servo-rate commands out.

Input: a header row, then one row per point. The first column is the time in seconds; every
other column is one axis's position (SI: m or rad), except an optional column named ``rest``
(0/1: the point is in rest time, Eqs. 2.28-2.29, known in advance). Blank lines and lines
starting with ``#`` are skipped. The period must be uniform and equal to ``Tsu``.

Output: ``time`` and, per axis ``NAME``, ``NAME``, ``NAME_vel``, ``NAME_acc`` at ``Ts``, written
atomically. Every problem raises :class:`~servoforge.models.errors.InputError` with the file,
the 1-based line and the column name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..models.csvcore import cell_value, check_header, check_width, numbered_rows
from ..models.errors import InputError
from ..models.paramset import atomic_write_text, read_user_text
from .interp import InterpResult

__all__ = ["PointsFile", "read_points", "format_trajectory", "write_trajectory"]


@dataclass(frozen=True)
class PointsFile:
    """Points read from a CSV file.

    Attributes
    ----------
    t
        ``(K,)`` times [s].
    X
        ``(K, n_axes)`` positions.
    names
        Axis column names.
    rest
        ``(K,)`` rest flags from a ``rest`` column, or None.
    path
        The file.
    Tsu
        The command period [s]: ``period`` if given, else the file's first time step, rounded
        to the nearest multiple of ``Ts``.
    """

    t: np.ndarray
    X: np.ndarray
    names: list[str]
    rest: np.ndarray | None
    path: Path
    Tsu: float


def read_points(
    path: str | Path,
    period: float | None = None,
    servo_period: float = 125e-6,
    *,
    rel_tol: float = 1e-6,
) -> PointsFile:
    """Read and validate a points CSV (uniform period, >= 2 points, ``Tsu/Ts`` an integer).

    ``period`` (``Tsu``) defaults to the file's first time step; ``rel_tol`` is the allowed
    deviation of each step from ``Tsu``, relative to ``Tsu``.

    Parameters
    ----------
    path
        The CSV file.
    period
        ``Tsu`` [s], or None for the file's first time step.
    servo_period
        ``Ts`` [s].
    rel_tol
        Allowed deviation of a time step from ``Tsu``, relative to ``Tsu``.

    Returns
    -------
    PointsFile
        Times, positions, axis names, rest flags and ``Tsu``.
    """
    p = Path(path)
    for name, v in (("period", period), ("servo_period", servo_period)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(
                f"the {name.replace('_', ' ')} must be a finite number > 0 s, got {v!r}",
                field=f"--{name.replace('_', '-')}",
                hint="e.g. --period 0.002 --servo-period 125e-6",
            )
    try:
        text = read_user_text(p, what="points file", hint="check the POINTS path")
    except OSError as exc:
        raise InputError(f"cannot read the points file: {exc.strerror}", path=p) from None
    rows = numbered_rows(text, ",")
    if not rows:
        raise InputError("the file is empty", path=p, line=1, hint="write a header row first")
    hline, header = rows[0]
    if len(header) < 2:
        other = next((d for d in (";", "\t", "|") if d in header[0]), None)
        if other is not None:
            raise InputError(
                f"the header is one column with {other!r} in it: this file is separated by "
                f"{other!r}, points files are comma-separated with a decimal point",
                path=p,
                line=hline,
                column=1,
                hint=f"re-export as comma-separated values (replace {other!r} by ',' and any "
                "decimal comma by '.')",
            )
        raise InputError(
            "missing columns: need a time column and at least one position column",
            path=p,
            line=hline,
            column=2,
            hint="header like 'time,joint1,joint2' (comma-separated)",
        )
    check_header(header, path=p, line=hline)
    rest_col = header.index("rest") if "rest" in header[1:] else None
    axes = [k for k in range(1, len(header)) if k != rest_col]
    if not axes:
        raise InputError(
            "missing columns: no position column", path=p, line=hline, column=header[-1]
        )
    data = []
    for ln, r in rows[1:]:
        check_width(
            r,
            header,
            path=p,
            line=ln,
            long_hint="a decimal comma (0,5) splits a number in two in a comma-separated file: "
            "write decimal points",
        )
        vals = [
            cell_value(
                field,
                name=header[k],
                path=p,
                line=ln,
                column=header[k],
                text_hint="write a decimal point, not a decimal comma" if "," in field else None,
                nonfinite_hint="fill the gap or cut the file there",
            )
            for k, field in enumerate(r)
        ]
        data.append((ln, vals))
    if len(data) < 2:
        raise InputError(
            f"need at least 2 points, the file has {len(data)}",
            path=p,
            line=(data[-1][0] if data else hline),
        )
    A = np.array([v for _, v in data])
    t = A[:, 0]
    Tsu = float(t[1] - t[0]) if period is None else float(period)
    if not Tsu > 0:
        raise InputError(
            "time must increase", path=p, line=data[1][0], column=header[0], hint="sort the rows"
        )
    for (ln, _), dt in zip(data[1:], np.diff(t), strict=True):
        if abs(dt - Tsu) > rel_tol * Tsu:
            raise InputError(
                f"time step {dt:.9g} s differs from the command period {Tsu:.9g} s",
                path=p,
                line=ln,
                column=header[0],
                hint="points must be uniformly spaced by --period",
            )
    ratio = Tsu / servo_period
    if abs(ratio - round(ratio)) > rel_tol * ratio or round(ratio) < 1:
        raise InputError(
            f"the command period {Tsu:.9g} s is not an integer multiple of the servo period "
            f"{servo_period:.9g} s (ratio {ratio:.9g})",
            path=p,
            line=data[1][0],
            column=header[0],
            hint="resample the points or choose --servo-period so that Tsu/Ts is an integer",
        )
    Tsu = round(ratio) * servo_period
    rest = None
    if rest_col is not None:
        rest = A[:, rest_col]
        bad = np.nonzero((rest != 0) & (rest != 1))[0]
        if bad.size:
            raise InputError(
                "rest flags must be 0 or 1", path=p, line=data[bad[0]][0], column="rest"
            )
        rest = rest.astype(bool)
    return PointsFile(t, A[:, axes], [header[k] for k in axes], rest, p, Tsu)


def format_trajectory(res: InterpResult, names: list[str], *, align: bool = False) -> str:
    """CSV text: ``time`` then ``NAME, NAME_vel, NAME_acc`` per axis (exact round trip)."""
    cols = ["time"]
    for nm in names:
        cols += [nm, f"{nm}_vel", f"{nm}_acc"]
    t = res.t_aligned if align else res.t
    M = np.empty((t.size, 1 + 3 * len(names)))
    M[:, 0] = t
    M[:, 1::3], M[:, 2::3], M[:, 3::3] = res.x, res.v, res.a
    lines = [",".join(cols)]
    lines += [",".join(repr(float(v)) for v in row) for row in M]  # shortest round trip
    return "\n".join(lines) + "\n"


def write_trajectory(
    path: str | Path, res: InterpResult, names: list[str], *, align: bool = False
) -> Path:
    """Write :func:`format_trajectory` atomically (no half-written file on any error).

    Parameters
    ----------
    path
        The CSV file written.
    res
        The interpolation.
    names
        The axis names (column stems).
    align
        Times aligned to the points (``res.t_aligned``).

    Returns
    -------
    Path
        The file written.
    """
    return atomic_write_text(path, format_trajectory(res, names, align=align))
