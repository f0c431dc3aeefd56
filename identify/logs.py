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

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
_TABLES = {
    "time": _TIME,
    "position": _POSITION,
    "velocity": _VELOCITY,
    "torque": _TORQUE,
    "torque_ref": _TORQUE,
}

#: Units the converter knows, per signal (for messages and docs).
KNOWN_UNITS = {s: sorted(t) for s, t in _TABLES.items()}


def _norm_unit(u: str) -> str:
    u = u.strip().replace("·", "").replace("*", "").replace(" ", "")
    return u if u in ("°", "µs", "‰") else u.lower()


def unit_factor(signal: str, unit: str, rig: RigConfig) -> float | None:
    """Factor from ``unit`` to the SI unit of ``signal``; None if the unit is unknown.

    Rig-dependent units: counts (needs ``counts_per_rev``), % and per mille of rated torque
    (need ``rated_torque``); a missing rig value raises :class:`InputError`.
    """
    f = _TABLES[signal].get(_norm_unit(unit))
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
    """

    entry: LogEntry
    t: np.ndarray
    signals: dict[str, np.ndarray]
    lines: np.ndarray
    skipped: int = 0
    units: dict[str, str] = field(default_factory=dict)
    resolution: dict[str, float] = field(default_factory=dict)
    header_line: int = 1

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
        """Median sample period [s]."""
        return float(np.median(np.diff(self.t)))

    def has(self, signal: str) -> bool:
        """True if the log carries ``signal``."""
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


def _fields(line: str, fmt: LogFormat) -> list[str]:
    out = []
    for f in line.split(fmt.delimiter):
        f = f.strip()
        if len(f) >= 2 and f[0] == f[-1] == '"':
            f = f[1:-1]
        out.append(f)
    return out


def _clean(line: str, fmt: LogFormat) -> str:
    line = line.rstrip("\r\n")
    if fmt.strip_trailing:
        line = line.rstrip(fmt.strip_trailing + " \t")
    return line


def _find_header(path: Path, lines: list[str], fmt: LogFormat) -> tuple[int, list[str]] | None:
    names = [s.name for s in fmt.columns.values() if s.name]
    if not names:
        return None
    need = [n for sig, s in fmt.columns.items() if s.name for n in [s.name]]
    if fmt.optional_columns:
        need = [fmt.columns["time"].name]
    best, best_n = None, 0
    for i, line in enumerate(lines[:200]):
        fs = _fields(_clean(line, fmt), fmt)
        n = sum(1 for nm in names if nm in fs)
        if all(nm in fs for nm in need):
            return i, fs
        if n > best_n:
            best, best_n = (i, fs), n
    if best is not None:
        i, fs = best
        missing = [nm for nm in need if nm not in fs]
        raise InputError(
            f"missing column(s) {', '.join(repr(m) for m in missing)}",
            path=path,
            line=i + 1,
            hint=f"this header has {', '.join(repr(f) for f in fs)}; fix the column names "
            f"in the manifest's format '{fmt.name}'",
        )
    raise InputError(
        f"no header row found: no line holds the column(s) {', '.join(repr(n) for n in need)}",
        path=path,
        line=1,
        hint=f"declare a format whose columns name this file's header (format '{fmt.name}', "
        f"delimiter {fmt.delimiter!r})",
    )


def read_log(entry: LogEntry) -> Log:
    """Read, convert and validate one log file.

    Raises
    ------
    InputError
        Missing, duplicate or undeclared columns; text, NaN or Inf in a numeric column;
        unknown units; time not strictly increasing; irregular sampling (for kinds that need
        it); too few samples; a signal the kind needs that is missing, constant or saturated.
    """
    fmt, rig, path = entry.format, entry.rig, entry.path
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot read the log ({err.strerror})", path=path) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines = text.splitlines()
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
        if row >= len(lines):
            raise InputError("the units row under the header is missing", path=path, line=row + 1)
        unit_fields = _fields(_clean(lines[row], fmt), fmt)
        row += 1
    units: dict[str, str] = {}
    factors: dict[str, float] = {}
    for sig, j in col_of.items():
        declared = fmt.columns[sig].unit
        found = unit_fields[j] if j < len(unit_fields) else None
        if declared and found and _norm_unit(declared) != _norm_unit(found):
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
                hint=f"known units for {sig}: {', '.join(KNOWN_UNITS[sig])}",
            )
        units[sig], factors[sig] = unit, fac

    # Data rows.
    sigs = list(col_of)
    width = max(col_of.values()) + 1
    values: list[list[float]] = []
    line_no: list[int] = []
    skipped = 0
    skip = set(entry.skip_rows)
    data_row = 0
    for i in range(row, len(lines)):
        s = _clean(lines[i], fmt)
        if not s.strip():
            continue
        data_row += 1
        if data_row in skip:
            skipped += 1
            continue
        fs = _fields(s, fmt)
        if len(fs) < width:
            raise InputError(
                f"row has {len(fs)} fields, the declared columns need {width}",
                path=path,
                line=i + 1,
                hint="a truncated row? list it under skip_rows in the manifest",
            )
        if header and len(fs) > len(header) and any(fs[len(header) :]):
            raise InputError(
                f"row has {len(fs)} fields, the header has {len(header)}",
                path=path,
                line=i + 1,
                column=len(header) + 1,
                hint="declare strip_trailing for spreadsheet debris or skip the row",
            )
        vals = []
        for sig in sigs:
            j = col_of[sig]
            cell = fs[j]
            if fmt.decimal == ",":
                cell = cell.replace(",", ".")
            try:
                v = float(cell)
            except ValueError:
                raise InputError(
                    f"text {cell!r} in numeric column {sig}",
                    path=path,
                    line=i + 1,
                    column=f"{j + 1} ({header[j] if j < len(header) and header[j] else sig})",
                    hint="fix the value, or list the data row "
                    f"{data_row} under skip_rows in the manifest",
                ) from None
            if not math.isfinite(v):
                raise InputError(
                    f"{cell} in column {sig}",
                    path=path,
                    line=i + 1,
                    column=j + 1,
                    hint=f"NaN/Inf cannot be identified from; skip data row {data_row} "
                    "(skip_rows) or re-export the log",
                )
            vals.append(v)
        values.append(vals)
        line_no.append(i + 1)
    missing_skips = sorted(r for r in skip if r > data_row)
    if missing_skips:
        raise InputError(
            f"skip_rows names data row {missing_skips[0]}, the log has {data_row}",
            path=entry.path,
            hint="data rows count from 1 after the header (and units) row",
        )
    kind_needs, regular, min_n, _ = KINDS[entry.kind]
    if len(values) < min_n:
        raise InputError(
            f"log too short: {len(values)} samples, a {entry.kind} log needs at least {min_n}",
            path=path,
            line=line_no[-1] if line_no else row + 1,
            hint="record longer or drop the file from the manifest",
        )
    arr = np.array(values, dtype=float)
    lines_arr = np.array(line_no, dtype=int)
    sign = {
        "position": rig.position_sign,
        "velocity": rig.velocity_sign,
        "torque": rig.torque_sign,
        "torque_ref": rig.torque_sign,
        "time": 1.0,
    }
    signals = {sig: arr[:, k] * factors[sig] * sign[sig] for k, sig in enumerate(sigs)}
    res = {}
    for sig in sigs:
        r = fmt.columns[sig].resolution
        res[sig] = 0.0 if r is None else abs(r) * factors[sig]
    if (
        "position" in signals
        and units["position"]
        and _norm_unit(units["position"])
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
    bad = np.nonzero(d <= 0)[0]
    if bad.size:
        k = bad[0] + 1
        raise InputError(
            f"time not strictly increasing ({arr[k - 1, 0]:g} then {arr[k, 0]:g} {units['time']})",
            path=path,
            line=int(lines_arr[k]),
            column=col_of["time"] + 1,
            hint="a repeated or edited row? list it under skip_rows in the manifest",
        )
    if regular:
        med = float(np.median(d))
        dev = np.abs(d - med) / med
        k = int(np.argmax(dev))
        if dev[k] > fmt.sampling_tolerance:
            raise InputError(
                f"irregular sampling: period {d[k] / factors['time']:g} {units['time']} against "
                f"the median {med / factors['time']:g} (tolerance {fmt.sampling_tolerance:g})",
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
            over = np.nonzero(np.abs(x) >= lim * factors[sig] * (1 - 1e-12))[0]
            if over.size:
                k = over[0]
                raise InputError(
                    f"signal {sig} saturated: {arr[k, sigs.index(sig)]:g} {units[sig]} reaches "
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
    )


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
    at = np.abs(x) >= peak * (1 - 1e-12)
    need = max(10, int(0.05 * x.size))
    run, k0 = 0, 0
    for k, a in enumerate(at):
        run = run + 1 if a else 0
        if run == 1:
            k0 = k
        if run >= need:
            raise InputError(
                f"signal {sig} looks saturated: {run} consecutive samples at its extreme "
                f"{x[k0]:.4g} N m",
                path=path,
                line=int(lines[k0]),
                column=col + 1,
                hint="a clipped torque is not the applied torque: reduce the command, declare "
                "the drive's limit, or skip those rows",
            )
