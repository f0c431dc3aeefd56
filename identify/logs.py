"""Reading experiment logs as the drive exported them, with located errors.

:func:`read_log` reads one file of a manifest entry (:class:`~.manifest.LogEntry`) with its
declared :class:`~.manifest.LogFormat`: the header is the first line that holds every named
column (so a metadata block of any length above it is skipped), an optional units row follows
it, and the data rows follow that. Values are converted to SI at this edge and multiplied by
the rig's sign conventions; nothing downstream sees ms, rpm, % or counts.

Every problem raises :class:`~servoforge.models.errors.InputError` naming the file, the line
(1-based, as an editor shows it), the column (number and name) and what to do.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..models.csvcore import (
    cell_value,
    check_width,
    clean_line,
    find_header,
    norm_unit,
    split_fields,
    units_row,
)
from ..models.errors import InputError
from .manifest import KINDS, SIGNALS, LogEntry, LogFormat, RigConfig

__all__ = ["Log", "UnusableLog", "read_log", "unit_factor", "KNOWN_UNITS"]


class UnusableLog(InputError):
    """A valid log that the procedure cannot use (e.g. motion below the encoder resolution).

    The identification procedure skips such a log with a warning in its report instead of
    refusing the whole manifest, unless it runs in strict mode.
    """


# Unit tables per physical quantity: normalized unit -> factor to SI, or a rig-dependent tag.
_TIME = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
_POSITION = {
    "rad": 1.0,
    "mrad": 1e-3,
    "deg": math.pi / 180,
    "°": math.pi / 180,
    "rev": 2 * math.pi,
    "counts": "counts",
    "count": "counts",
    "inc": "counts",
    "qc": "counts",
}
_VELOCITY = {
    "rad/s": 1.0,
    "rpm": math.pi / 30,
    "1/min": math.pi / 30,
    "deg/s": math.pi / 180,
    "rev/s": 2 * math.pi,
    "counts/s": "counts",
}
_TORQUE = {
    "nm": 1.0,
    "mnm": 1e-3,
    "%": "percent",
    "‰": "permille",
    "permille": "permille",
}
#: Units of a linear axis (``[rig.NAME] units = "linear"``): SI m, m/s, N.
_LINEAR_TABLES = {
    "position": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6},
    "velocity": {"m/s": 1.0, "mm/s": 1e-3, "m/min": 1.0 / 60},
    "torque": {"n": 1.0, "kn": 1e3, "%": "percent", "‰": "permille", "permille": "permille"},
}
_LINEAR_TABLES["torque_ref"] = _LINEAR_TABLES["torque"]
_LINEAR_TABLES["position_ref"] = _LINEAR_TABLES["position"]
_TABLES = {
    "time": _TIME,
    "position": _POSITION,
    "velocity": _VELOCITY,
    "torque": _TORQUE,
    "torque_ref": _TORQUE,
    "position_ref": _POSITION,
}

#: Units the converter knows, per signal (for messages and docs).
KNOWN_UNITS = {s: sorted(t) for s, t in _TABLES.items()}


def _known(signal: str, rig: RigConfig) -> list[str]:
    """Units known for ``signal`` on ``rig`` (linear or rotary), for messages."""
    if rig.units == "linear" and signal in _LINEAR_TABLES:
        return sorted(_LINEAR_TABLES[signal])
    return KNOWN_UNITS[signal]


def unit_factor(signal: str, unit: str, rig: RigConfig) -> float | None:
    """Factor from ``unit`` to the SI unit of ``signal``; None if the unit is unknown.

    Rig-dependent units: counts (needs ``counts_per_rev``), % and per mille of rated torque
    (need ``rated_torque``); a missing rig value raises :class:`InputError`. A linear rig
    (``units = "linear"``) knows m, mm, um, m/s, mm/s, m/min, N, kN and % of its rated force
    only, so a rotary unit in a linear log (and the reverse) is an unknown unit.
    """
    tables = _LINEAR_TABLES if rig.units == "linear" else _TABLES
    f = tables.get(signal, _TABLES[signal]).get(norm_unit(unit))
    if f is None or isinstance(f, float):
        return f
    if f == "counts":
        if rig.counts_per_rev is None:
            raise InputError(
                f"unit '{unit}' needs the encoder resolution",
                field=f"rig.{rig.name}.counts_per_rev",
                hint=f"add counts_per_rev to [rig.{rig.name}] in the manifest",
            )
        return 2 * math.pi / rig.counts_per_rev
    if rig.rated_torque is None:
        raise InputError(
            f"unit '{unit}' needs the rated torque",
            field=f"rig.{rig.name}.rated_torque",
            hint=f"add rated_torque to [rig.{rig.name}] in the manifest",
        )
    return rig.rated_torque / (100.0 if f == "percent" else 1000.0)


@dataclass
class Log:
    """One log in SI units.

    Attributes
    ----------
    entry
        The manifest entry it was read from.
    t
        Time [s], strictly increasing.
    signals
        Signal name -> values in SI (sign conventions of the rig applied).
    lines
        File line (1-based) of each sample, for messages.
    skipped
        Data rows skipped as the manifest declares.
    units
        Signal -> unit as found in the file (or declared).
    resolution
        Signal -> logged quantum in SI (0 if unknown).
    header_line
        Line of the header row.
    median_dt
        Median sample period [s] (see :attr:`dt`).
    """

    entry: LogEntry
    t: np.ndarray
    signals: dict[str, np.ndarray]
    lines: np.ndarray
    skipped: int = 0
    units: dict[str, str] = field(default_factory=dict)
    resolution: dict[str, float] = field(default_factory=dict)
    header_line: int = 1
    median_dt: float | None = None

    @property
    def path(self) -> Path:
        """The log file."""
        return self.entry.path

    @property
    def name(self) -> str:
        """File name without folder."""
        return self.entry.path.name

    @property
    def dt(self) -> float:
        """Median sample period [s] (computed once when the log is read)."""
        if self.median_dt is not None:
            return self.median_dt
        return float(np.median(np.diff(self.t)))

    def has(self, signal: str) -> bool:
        """Return True if the log carries ``signal``."""
        return signal in self.signals

    def __getitem__(self, signal: str) -> np.ndarray:
        try:
            return self.signals[signal]
        except KeyError:
            raise InputError(
                f"this {self.entry.kind} log has no {signal} signal",
                path=self.path,
                field=signal,
                hint="map the column in the manifest's [format.NAME.columns]",
            ) from None


def _split(fmt: LogFormat):
    """Line -> fields with the format's delimiter and trailing debris."""
    return lambda line: split_fields(line, fmt.delimiter, strip_trailing=fmt.strip_trailing)


def _find_header(path: Path, lines: list[str], fmt: LogFormat) -> tuple[int, list[str]] | None:
    names = [s.name for s in fmt.columns.values() if s.name]
    if not names:
        return None
    need = [fmt.columns["time"].name] if fmt.optional_columns else names
    return find_header(
        lines,
        _split(fmt),
        need,
        names,
        path=path,
        hint_missing=f"fix the column names in the manifest's format '{fmt.name}'",
        hint_none=f"declare a format whose columns name this file's header (format "
        f"'{fmt.name}', delimiter {fmt.delimiter!r})",
    )


_BLOCK = 1 << 20  # bytes of data rows parsed at a time (bounded memory, cache-sized)
_HEAD_LINES = 202  # the header is looked for in the first 200 lines, the units row under it


def _decode(b: bytes) -> str:
    try:
        return b.decode("utf-8")
    except UnicodeDecodeError:
        return b.decode("latin-1")


class _Source:
    """A log file read as a text head (header and units rows) and then byte blocks of rows.

    Lines end at LF or CRLF; a file with bare CR line ends (old Mac exports) is normalized to
    LF in memory first, as such files are small.
    """

    def __init__(self, path: Path):
        self.fh: io.BufferedIOBase = path.open("rb")
        raw_head = self._read_head()
        if any(b"\r" in ln.rstrip(b"\r\n") for ln in raw_head):
            data = b"".join(raw_head) + self.fh.read()
            self.fh.close()
            self.fh = io.BytesIO(data.replace(b"\r\n", b"\n").replace(b"\r", b"\n"))
            raw_head = self._read_head()
        if raw_head and raw_head[0].startswith(b"\xef\xbb\xbf"):
            raw_head[0] = raw_head[0][3:]
        self.raw_head = raw_head
        self.head_end = self.fh.tell()
        self.head = [_decode(ln).rstrip("\r\n") for ln in raw_head]

    def _read_head(self) -> list[bytes]:
        raw_head = []
        for _ in range(_HEAD_LINES):
            ln = self.fh.readline()
            if not ln:
                break
            raw_head.append(ln)
        return raw_head

    def __enter__(self) -> _Source:
        return self

    def __exit__(self, *exc) -> None:
        self.fh.close()

    def data_lines(self, row: int) -> int:
        """Return an upper bound of the data rows from head line ``row`` (0-based) on."""
        n = len(self.raw_head) - row
        self.fh.seek(self.head_end)
        last = b"\n"
        while blk := self.fh.read(_BLOCK):
            n += blk.count(b"\n")
            last = blk[-1:]
        return max(n + (last != b"\n"), 0)

    def blocks(self, row: int):
        """Yield (first line number, bytes of whole lines ending in LF) from line ``row``."""
        lead = b"".join(self.raw_head[row:])
        line = row + 1
        self.fh.seek(self.head_end)
        rest = lead
        while True:
            blk = self.fh.read(_BLOCK)
            if not blk:
                break
            rest += blk
            cut = rest.rfind(b"\n") + 1
            if cut:
                out, rest = rest[:cut], rest[cut:]
                yield line, out
                line += out.count(b"\n")
        if rest and not rest.endswith(b"\n"):
            rest += b"\n"
        if rest:
            yield line, rest


class _RowCtx:
    """What parsing a block of data rows needs, and the running row count."""

    def __init__(self, path, fmt, header, sigs, col_of, width, skip):
        self.path, self.fmt, self.header = path, fmt, header
        self.sigs, self.col_of, self.width = sigs, col_of, width
        self.cols = [col_of[s] for s in sigs]
        self.skip = skip
        self.skipped = 0
        self.data_row = 0
        self.delim = fmt.delimiter.encode("latin-1") if ord(fmt.delimiter) < 256 else None


def _fast_block(block: bytes, ctx: _RowCtx) -> np.ndarray | None:
    """Parse a block of plain rows with numpy's C reader; None if the block is not plain."""
    fmt, d = ctx.fmt, ctx.delim
    if d is None or fmt.strip_trailing or d in b"\r\n":
        return None
    if b"\r" in block:
        block = block.replace(b"\r\n", b"\n")
        if b"\r" in block:
            return None
    if block.startswith(b"\n") or b"\n\n" in block:
        return None  # blank lines: counted differently (not data rows)
    nl = block.count(b"\n")
    if ctx.skip and any(ctx.data_row < r <= ctx.data_row + nl for r in ctx.skip):
        return None
    nf = len(ctx.header) or block[: block.index(b"\n")].count(d) + 1
    if nf < ctx.width:
        return None
    x = np.frombuffer(block, dtype=np.uint8)
    term = np.flatnonzero((x == d[0]) | (x == 10))
    if term.size != nl * nf or not np.all(x[term[nf - 1 :: nf]] == 10):
        return None  # some row has another number of fields
    del x, term
    if fmt.decimal == ",":
        block = block.replace(b",", b".")
    try:
        vals = np.loadtxt(
            io.StringIO(block.decode("latin-1")),
            delimiter=fmt.delimiter,
            usecols=ctx.cols,
            comments=None,
            quotechar='"',
            dtype=float,
            ndmin=2,
        )
    except ValueError:
        return None  # text in a cell: the line-by-line parser says where
    if vals.shape[0] != nl or not np.isfinite(vals).all():
        return None
    return vals


def _slow_block(block: bytes, first_line: int, ctx: _RowCtx) -> tuple[list[float], list[int]]:
    """Parse a block line by line (raises the located error for a bad row)."""
    fmt, header, path, width, skip = ctx.fmt, ctx.header, ctx.path, ctx.width, ctx.skip
    values: list[float] = []
    line_no: list[int] = []
    split = _split(fmt)
    for off, raw in enumerate(_decode(block).split("\n")[:-1]):
        ln = first_line + off
        if not clean_line(raw, fmt.strip_trailing).strip():
            continue
        ctx.data_row += 1
        data_row = ctx.data_row
        if data_row in skip:
            ctx.skipped += 1
            continue
        fs = split(raw)
        check_width(
            fs,
            header,
            path=path,
            line=ln,
            need=width,
            short_hint="a truncated row? list it under skip_rows in the manifest",
            long_hint="declare strip_trailing for spreadsheet debris or skip the row",
            allow_empty_extra=True,
        )
        for sig in ctx.sigs:
            j = ctx.col_of[sig]
            values.append(
                cell_value(
                    fs[j],
                    name=sig,
                    path=path,
                    line=ln,
                    column=f"{j + 1} ({header[j] if j < len(header) and header[j] else sig})",
                    decimal=fmt.decimal,
                    text_hint="fix the value, or list the data row "
                    f"{data_row} under skip_rows in the manifest",
                    nonfinite_hint=f"NaN/Inf cannot be identified from; skip data row "
                    f"{data_row} (skip_rows) or re-export the log",
                )
            )
        line_no.append(ln)
    return values, line_no


def read_log(entry: LogEntry, *, fast: bool = True) -> Log:
    """Read, convert and validate one log file, in bounded memory.

    The file is streamed: the head (header, units row) as text, the data rows in blocks of
    about 1 MiB. A block of plain rows (no blank, skipped or debris-carrying lines; every row
    with the header's number of fields) is parsed by numpy's C reader; any other block, and
    any block the C reader refuses or that holds NaN/Inf, is parsed line by line, which
    raises the located error (``fast=False`` parses every block line by line: the reference
    the fast path is tested against). Both give the same values (both use correctly rounded
    decimal conversion). Memory: one float64 array per signal plus an int32 line index
    (about 8 bytes per value) and one block.

    Parameters
    ----------
    entry
        The manifest entry (file, format, rig).
    fast
        Parse plain blocks with numpy's C reader.

    Returns
    -------
    Log
        Time and signals in SI, with the line of each sample.

    Raises
    ------
    InputError
        Missing, duplicate or undeclared columns; text, NaN or Inf in a numeric column;
        unknown units; time not strictly increasing; irregular sampling (for kinds that need
        it); too few samples; a signal the kind needs that is missing, constant or saturated.
    """
    path = entry.path
    try:
        src = _Source(path)
    except OSError as err:
        raise InputError(f"cannot read the log ({err.strerror})", path=path) from None
    with src:
        return _read(entry, src, fast=fast)


def _read(entry: LogEntry, src: _Source, *, fast: bool) -> Log:
    fmt, rig, path = entry.format, entry.rig, entry.path
    lines = src.head
    if not lines:
        raise InputError("the log is empty", path=path, line=1)

    head = _find_header(path, lines, fmt)
    hline, header = head if head is not None else (-1, [])

    # Locate each declared signal's column.
    col_of: dict[str, int] = {}
    for sig, spec in fmt.columns.items():
        if spec.index is not None:
            col_of[sig] = spec.index - 1
            continue
        hits = [j for j, h in enumerate(header) if h == spec.name]
        if len(hits) > 1:
            raise InputError(
                f"duplicate column '{spec.name}' (columns {', '.join(str(h + 1) for h in hits)})",
                path=path,
                line=hline + 1,
                column=hits[1] + 1,
                hint="rename one in the file or map the signal by index",
            )
        if not hits:
            if fmt.optional_columns:
                continue
            raise InputError(
                f"missing column '{spec.name}' for signal {sig}",
                path=path,
                line=hline + 1,
                hint=f"the header has {', '.join(repr(h) for h in header)}",
            )
        col_of[sig] = hits[0]
    used = set(col_of.values())
    for j, h in enumerate(header):
        if h and j not in used and h not in fmt.ignore_columns:
            raise InputError(
                f"undeclared column '{h}'",
                path=path,
                line=hline + 1,
                column=j + 1,
                hint=f"map it to a signal or list it under ignore_columns in format '{fmt.name}'",
            )

    # Units: declared, or from the units row; both must agree.
    row = hline + 1
    unit_fields: list[str] = []
    if fmt.units_row:
        unit_fields = units_row(lines, row, _split(fmt), path=path)
        row += 1
    units: dict[str, str] = {}
    factors: dict[str, float] = {}
    for sig, j in col_of.items():
        declared = fmt.columns[sig].unit
        found = unit_fields[j] if j < len(unit_fields) else None
        if declared and found and norm_unit(declared) != norm_unit(found):
            raise InputError(
                f"units row says '{found}' for {sig}, the manifest declares '{declared}'",
                path=path,
                line=hline + 2,
                column=j + 1,
                hint="correct the unit in the manifest's format",
            )
        unit = declared or found
        if not unit:
            raise InputError(
                f"no unit for signal {sig}",
                path=path,
                line=hline + 1,
                column=j + 1,
                hint=f"declare unit = ... for {sig} in format '{fmt.name}' (SI: {SIGNALS[sig]})",
            )
        try:
            fac = unit_factor(sig, unit, rig)
        except InputError as err:
            err.path, err.line, err.column = path, hline + 1, j + 1
            raise
        if fac is None:
            raise InputError(
                f"unknown unit '{unit}' for {sig}",
                path=path,
                line=hline + (2 if found else 1),
                column=j + 1,
                hint=f"known units for {sig}: {', '.join(_known(sig, rig))}",
            )
        units[sig], factors[sig] = unit, fac

    # Data rows, block by block into preallocated arrays (raw values, converted in place).
    sigs = list(col_of)
    cols = [col_of[sig] for sig in sigs]
    width = max(cols) + 1
    cap = src.data_lines(row)
    vals = [np.empty(cap) for _ in sigs]
    line_no = np.empty(cap, dtype=np.int32)
    ctx = _RowCtx(path, fmt, header, sigs, col_of, width, set(entry.skip_rows))
    n = 0
    for first_line, block in src.blocks(row):
        got = _fast_block(block, ctx) if fast else None
        if got is not None:
            m = got.shape[0]
            for k in range(len(sigs)):
                vals[k][n : n + m] = got[:, k]
            line_no[n : n + m] = np.arange(first_line, first_line + m, dtype=np.int32)
            ctx.data_row += m
        else:
            rows, lns = _slow_block(block, first_line, ctx)
            m = len(lns)
            if m:
                arr = np.asarray(rows, dtype=float).reshape(m, len(sigs))
                for k in range(len(sigs)):
                    vals[k][n : n + m] = arr[:, k]
                line_no[n : n + m] = lns
        n += m
    skipped, data_row, skip = ctx.skipped, ctx.data_row, ctx.skip
    missing_skips = sorted(r for r in skip if r > data_row)
    if missing_skips:
        raise InputError(
            f"skip_rows names data row {missing_skips[0]}, the log has {data_row}",
            path=entry.path,
            hint="data rows count from 1 after the header (and units) row",
        )
    kind_needs, regular, min_n, _ = KINDS[entry.kind]
    if n < min_n:
        raise InputError(
            f"log too short: {n} samples, a {entry.kind} log needs at least {min_n}",
            path=path,
            line=int(line_no[n - 1]) if n else row + 1,
            hint="record longer or drop the file from the manifest",
        )
    lines_arr = line_no[:n]
    sign = {
        "position": rig.position_sign,
        "velocity": rig.velocity_sign,
        "torque": rig.torque_sign,
        "torque_ref": rig.torque_sign,
        "position_ref": rig.position_sign,
        "time": 1.0,
    }
    signals = {}
    for k, sig in enumerate(sigs):
        x = vals[k][:n]
        x *= factors[sig]  # in place: the same product as (raw * factor) * sign
        if sign[sig] < 0:
            np.negative(x, out=x)
        signals[sig] = x
    del vals
    res = {}
    for sig in sigs:
        r = fmt.columns[sig].resolution
        res[sig] = 0.0 if r is None else abs(r) * factors[sig]
    if (
        "position" in signals
        and units["position"]
        and norm_unit(units["position"])
        in (
            "counts",
            "count",
            "inc",
            "qc",
        )
    ):
        res["position"] = res["position"] or factors["position"]
    t = signals.pop("time")

    # Time.
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        k = bad[0] + 1
        ft = factors["time"]
        raise InputError(
            f"time not strictly increasing ({t[k - 1] / ft:g} then {t[k] / ft:g} {units['time']})",
            path=path,
            line=int(lines_arr[k]),
            column=col_of["time"] + 1,
            hint="a repeated or edited row? list it under skip_rows in the manifest",
        )
    # The median period (also Log.dt), by an in-place partition of the differences: no copy.
    med = _median_inplace(d)
    del d
    if regular:
        k, worst = _worst_period(t, med)
        if worst > fmt.sampling_tolerance:
            raise InputError(
                f"irregular sampling: period {(t[k + 1] - t[k]) / factors['time']:g} "
                f"{units['time']} against the median {med / factors['time']:g} "
                f"(tolerance {fmt.sampling_tolerance:g})",
                path=path,
                line=int(lines_arr[k + 1]),
                column=col_of["time"] + 1,
                hint=f"a {entry.kind} log needs regular sampling (filters, fits); resample "
                "or raise sampling_tolerance in the format if the drive's clock jitters",
            )

    # Signals the kind needs.
    for need in kind_needs:
        alts = need.split("|")
        if not any(a in signals for a in alts):
            raise InputError(
                f"a {entry.kind} log needs a {' or '.join(alts)} signal",
                path=path,
                line=hline + 1,
                hint=f"map it in format '{fmt.name}' ([format.{fmt.name}.columns])",
            )
    for sig, x in signals.items():
        j = col_of[sig]
        if np.ptp(x) == 0.0 and sig != "velocity":
            q = res.get(sig, 0.0)
            if sig == "position" and q > 0:
                raise UnusableLog(
                    f"the motion is below the encoder resolution: position stays at "
                    f"{x[0]:g} rad, within one count ({q:.3g} rad), over the whole log",
                    path=path,
                    line=int(lines_arr[0]),
                    column=j + 1,
                    field="position",
                    hint="valid data at the resolution limit, but nothing to identify from: "
                    "raise the excitation or use a finer encoder",
                )
            raise InputError(
                f"signal {sig} is constant ({x[0]:g} {SIGNALS[sig]}) over the whole log",
                path=path,
                line=int(lines_arr[0]),
                column=j + 1,
                hint="a disconnected channel or a wrong column mapping? (if the motion is "
                "below the sensor's quantum, declare the column's resolution)",
            )
        lim = fmt.columns[sig].limit
        if lim is not None:
            cap = lim * factors[sig] * (1 - 1e-12)
            over = np.flatnonzero((x >= cap) | (x <= -cap))  # |x| >= cap, no float temporary
            if over.size:
                k = over[0]
                raw_k = x[k] / factors[sig] / sign[sig]
                raise InputError(
                    f"signal {sig} saturated: {raw_k:g} {units[sig]} reaches "
                    f"the drive's limit {lim:g}",
                    path=path,
                    line=int(lines_arr[k]),
                    column=j + 1,
                    hint="a saturated drive does not apply the logged torque: reduce the "
                    "command or skip those rows",
                )
        _flat_top(path, sig, x, lines_arr, j, entry.kind)
    return Log(
        entry=entry,
        t=t,
        signals=signals,
        lines=lines_arr,
        skipped=skipped,
        units=units,
        resolution=res,
        header_line=hline + 1,
        median_dt=med,
    )


def _median_inplace(a: np.ndarray) -> float:
    """``np.median(a)`` (the same value), partitioning ``a`` in place instead of a copy."""
    n = a.size
    h = n // 2
    if n % 2:
        a.partition(h)
        return float(a[h])
    a.partition([h - 1, h])
    return float(np.mean(a[h - 1 : h + 1]))


def _worst_period(t: np.ndarray, med: float, block: int = 1 << 20) -> tuple[int, float]:
    """Return the index and size of the largest period deviation.

    Index and size of the largest relative deviation of a sample period from ``med``,
    block by block (no full-length temporary).
    """
    best_k, best = 0, -1.0
    for s in range(0, t.size - 1, block):
        dev = np.diff(t[s : s + block + 1])
        dev -= med
        np.abs(dev, out=dev)
        dev /= med
        k = int(np.argmax(dev))
        if dev[k] > best:
            best_k, best = s + k, float(dev[k])
    return best_k, best


def _flat_top(path: Path, sig: str, x: np.ndarray, lines: np.ndarray, col: int, kind: str) -> None:
    """Refuse a torque clipped at its extreme, for kinds whose torque varies continuously.

    A sine-torque or position-control torque held at its largest magnitude for at least 10
    samples and 5 % of the log is taken as clipped (a noise-free quantized sine sits on its
    peak for about 1 % of a period). Step, square-wave and constant-speed torques are flat by
    design; for them, declare the drive's ``limit`` on the column instead.
    """
    if sig != "torque" or kind not in ("sine_torque", "position_square_accel"):
        return
    peak = float(np.max(np.abs(x)))
    if peak == 0.0:
        return
    lim = peak * (1 - 1e-12)
    at = x >= lim  # |x| >= lim, without a full-length float temporary
    at |= x <= -lim
    need = max(10, int(0.05 * x.size))
    # Runs of samples at the extreme: starts and ends from the edges of the boolean mask
    # (int8 throughout: a log of millions of samples needs no wide temporaries).
    pad = np.zeros(1, np.int8)
    edge = np.diff(np.concatenate((pad, at.view(np.int8), pad)))
    starts, ends = np.flatnonzero(edge == 1), np.flatnonzero(edge == -1)
    long = np.flatnonzero(ends - starts >= need)
    if long.size:
        k0 = int(starts[long[0]])
        raise InputError(
            f"signal {sig} looks saturated: {need} consecutive samples at its extreme "
            f"{x[k0]:.4g} N m",
            path=path,
            line=int(lines[k0]),
            column=col + 1,
            hint="a clipped torque is not the applied torque: reduce the command, declare "
            "the drive's limit, or skip those rows",
        )
