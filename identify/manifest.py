"""Experiment manifests: which logs exist, what each is, how to read it, which rig made it.

A manifest is a TOML file next to (or above) the logs it lists. Paths and glob patterns are
relative to the manifest. Layout::

    [meta]                         # optional: name, title, notes (list of strings)
    name = "axis-b-virtual"

    [rig.fixed]                    # one table per rig configuration (several allowed)
    J_m = 1.66e-6                  # motor-side inertia [kg m^2] (needed by some kinds)
    K_C = 0.0192                   # stiffness to the fixed load [N m/rad]; 0 or absent: free
    rated_torque = 0.095           # [N m], needed for torque in % of rated
    counts_per_rev = 65536         # encoder, needed for positions in counts
    velocity_sign = 1              # +1 or -1: multiply the logged signal (sign conventions)
    torque_sign = 1
    position_sign = 1
    units = "rotary"               # or "linear": m, N, kg (J_m is the mass; no counts_per_rev)

    [rig.fixed.loop]               # optional: the PD position loop the closed-loop logs ran
    type = "pd"                    # under; the NLS fit then simulates through it
    kp = 2.0                       # [N m/rad] (linear: N/m)
    kd = 0.05                      # [N m s/rad] (linear: N s/m)
    reference = "position_ref"     # the logged reference position (a signal of the format)
                                   # or type = "p-pi": kp [1/s], kv, ti [s], kff, tf [s] (the
                                   # cascade; the IDIM-IV start values and the LuGre NLS
                                   # simulate through it)

    [format.drive]                 # a log format; the default format is plain comma CSV
    delimiter = ";"                # one header row, SI columns named time, position, ...
    units_row = true               # a row of units under the names
    strip_trailing = ","           # characters stripped from every line end (spreadsheet debris)
    sampling_tolerance = 0.01      # relative deviation of a sample period from the median
    ignore_columns = ["Status"]    # header columns that are known and not used
    [format.drive.columns]         # signal -> column (by header name, or 1-based index)
    time = { index = 1, unit = "ms" }
    velocity = { name = "Velocity actual value averaged", unit = "rpm", resolution = 1 }
    torque = { name = "Torque actual value averaged", unit = "%", limit = 300 }

    [[log]]                        # one table per group of logs
    files = ["runs/*.csv"]         # paths or glob patterns
    exclude = ["runs/bad.csv"]     # optional
    kind = "constant_speed"        # see KINDS
    rig = "fixed"
    format = "drive"               # optional (default: plain CSV)
    skip_rows = [1]                # optional: data rows (1 = first row after header/units) to skip
    label = "axis B"               # optional: groups logs for a fit (default: the rig name)
    note = "why rows are skipped"  # optional, copied into the report
    frequency = 2.0                # optional, sine_torque: excitation frequency [Hz]

Everything the manifest gets wrong raises :class:`~servoforge.models.errors.InputError` with
the manifest path, the TOML line where it can be found, and what to write instead.
"""

from __future__ import annotations

import errno
import glob
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..models.errors import InputError
from ..models.params import RigParams
from ..models.paramset import read_user_text
from ..models.tomlcheck import TomlDoc

__all__ = [
    "KINDS",
    "SIGNALS",
    "ColumnSpec",
    "LogFormat",
    "RigConfig",
    "LogEntry",
    "Manifest",
    "load_manifest",
    "DEFAULT_FORMAT",
    "DEFAULT_LINEAR_FORMAT",
    "LINEAR_SIGNALS",
    "ROLES",
    "FitSpec",
    "FIT_FRICTION",
]

#: Experiment kinds: name -> (signals needed (alternatives separated by '|'), regular sampling
#: needed, minimum samples, what it gives).
KINDS: dict[str, tuple[tuple[str, ...], bool, int, str]] = {
    "constant_speed": (
        ("velocity|position", "torque"),
        False,
        10,
        "friction-velocity map; T_C, T_S, v_s, sigma_2 by least squares on Eq. 4.3",
    ),
    "position_square_accel": (
        ("position", "torque"),
        True,
        50,
        "T_C, sigma_2 by the integral method (Eqs. 4.14-4.26); T_S at break-away",
    ),
    "sine_torque": (
        ("position", "torque"),
        True,
        50,
        "sigma_0 per amplitude (Eqs. 4.31-4.32, Table 4.6), sigma_0(z) coefficients (Eq. 4.33)",
    ),
    "step_torque": (
        ("position", "torque"),
        True,
        30,
        "sigma_1 by a least-squares second-order fit (Eqs. 4.34-4.36)",
    ),
    "square_torque_pd": (
        ("position", "torque"),
        True,
        30,
        "kept for the verification of Sec. 4.4 (a later issue)",
    ),
    "closed_loop_run": (
        ("position", "torque"),
        True,
        30,
        "any excitation with torque (force) and position logged, e.g. a machine's trace "
        "under its own loops: NLS only (torque residual along the measured motion)",
    ),
    "start_stop": (
        ("velocity|position", "torque"),
        False,
        10,
        "break-away torque where the sampling resolves it",
    ),
}

#: Signals a log can carry, with their SI unit.
SIGNALS: dict[str, str] = {
    "time": "s",
    "position": "rad",
    "velocity": "rad/s",
    "torque": "N m",
    "torque_ref": "N m",
    "position_ref": "rad",
}

_RIG_KEYS = {
    "J_m",
    "K_C",
    "rated_torque",
    "counts_per_rev",
    "velocity_sign",
    "torque_sign",
    "position_sign",
    "note",
    "units",
    "loop",
}
_FORMAT_KEYS = {
    "delimiter",
    "units_row",
    "strip_trailing",
    "sampling_tolerance",
    "ignore_columns",
    "columns",
    "decimal",
}
_COLUMN_KEYS = {"name", "index", "unit", "resolution", "limit"}
_LOG_KEYS = {
    "files",
    "exclude",
    "kind",
    "rig",
    "format",
    "skip_rows",
    "label",
    "note",
    "frequency",
    "role",
}
_TOP_KEYS = {"meta", "rig", "format", "log", "fit"}
#: Roles of a log: fitted, or only simulated with the identified model (held-out validation).
ROLES = ("fit", "validation")


@dataclass(frozen=True)
class ColumnSpec:
    """Where one signal is in a log and in which unit.

    ``name`` (a header name) or ``index`` (1-based column number) locates it; ``unit`` may be
    omitted when the log has a units row. ``resolution`` is the logged quantum (e.g. 1 rpm),
    in the column's unit; ``limit`` is the drive's saturation value in the column's unit
    (a sample at or beyond it is refused).
    """

    name: str | None = None
    index: int | None = None
    unit: str | None = None
    resolution: float | None = None
    limit: float | None = None


@dataclass(frozen=True)
class LogFormat:
    """How a log file is laid out (see the module docstring)."""

    name: str = "default"
    delimiter: str = ","
    units_row: bool = False
    strip_trailing: str = ""
    sampling_tolerance: float = 0.01
    ignore_columns: tuple[str, ...] = ()
    decimal: str = "."
    columns: Mapping[str, ColumnSpec] = field(
        default_factory=lambda: {s: ColumnSpec(name=s, unit=u) for s, u in SIGNALS.items()}
    )
    #: True for the default format: signals absent from the file are simply absent.
    optional_columns: bool = False


DEFAULT_FORMAT = LogFormat(optional_columns=True)
#: SI units of a linear axis's signals (``[rig.NAME] units = "linear"``).
LINEAR_SIGNALS: dict[str, str] = {
    "time": "s",
    "position": "m",
    "velocity": "m/s",
    "torque": "N",
    "torque_ref": "N",
    "position_ref": "m",
}
#: The default format of a log on a linear rig (SI linear units).
DEFAULT_LINEAR_FORMAT = LogFormat(
    optional_columns=True,
    columns={s: ColumnSpec(name=s, unit=u) for s, u in LINEAR_SIGNALS.items()},
)


@dataclass(frozen=True)
class RigConfig:
    """A rig configuration as the manifest states it (values may be absent)."""

    name: str
    J_m: float | None = None
    K_C: float = 0.0
    rated_torque: float | None = None
    counts_per_rev: float | None = None
    velocity_sign: float = 1.0
    torque_sign: float = 1.0
    position_sign: float = 1.0
    note: str = ""
    #: "rotary" (rad, N m, kg m^2) or "linear" (m, N, kg: J_m is the mass, K_C in N/m,
    #: rated_torque the rated force; log units m, mm, um, m/s, mm/s, N, kN, % of it)
    units: str = "rotary"
    #: the position loop the logs ran under, ``[rig.NAME.loop]``: (K_P, K_D) of a PD loop
    #: on the ``position_ref`` signal, or None (see :func:`_parse_loop`)
    loop: tuple[float, float] | None = None
    #: a declared P/PI cascade, ``[rig.NAME.loop] type = "p-pi"`` (:class:`CascadeSpec`)
    cascade: CascadeSpec | None = None

    @property
    def free(self) -> bool:
        """True for a free (or rigid) axis without a spring to a fixed load."""
        return self.K_C == 0.0

    def params(self) -> RigParams | None:
        """Return the rig as :class:`RigParams` (None if J_m is not given)."""
        if self.J_m is None:
            return None
        return RigParams(
            J_m=self.J_m,
            K_C=self.K_C,
            rated_torque=self.rated_torque,
            counts_per_rev=self.counts_per_rev,
        )


@dataclass(frozen=True)
class LogEntry:
    """One log file resolved from a ``[[log]]`` table."""

    path: Path
    kind: str
    rig: RigConfig
    format: LogFormat
    skip_rows: tuple[int, ...] = ()
    label: str = ""
    note: str = ""
    frequency: float | None = None
    table: int = 0  # index of the [[log]] table it came from (for messages)
    role: str = "fit"  # "fit" or "validation" (held out: simulated, not fitted)


@dataclass(frozen=True)
class Manifest:
    """A validated manifest: its rigs, formats and resolved log files."""

    path: Path
    meta: Mapping[str, Any]
    rigs: Mapping[str, RigConfig]
    formats: Mapping[str, LogFormat]
    logs: tuple[LogEntry, ...]
    fit: FitSpec = field(default_factory=lambda: FitSpec())

    @property
    def name(self) -> str:
        """The manifest's name (meta.name or the file stem)."""
        return str(self.meta.get("name") or self.path.stem)

    def of_kind(self, kind: str) -> list[LogEntry]:
        """Return the log entries of one experiment kind, in manifest order."""
        return [e for e in self.logs if e.kind == kind]


class _Ctx(TomlDoc):
    """Locate the manifest's errors in the table being parsed.

    The manifest's locator (:class:`~servoforge.models.tomlcheck.TomlDoc`) with the table
    being parsed: ``("table", "rig.fixed")`` or ``("array", "log", i)`` for the i-th
    (1-based) ``[[log]]``, so messages point into it.
    """

    def __init__(self, path: Path, text: str):
        super().__init__(path, text)
        self.scope: tuple | None = None

    def _table(self) -> tuple[str | None, int | None]:
        if self.scope is None:
            return None, None
        if self.scope[0] == "table":
            return self.scope[1], None
        return self.scope[1], self.scope[2] - 1

    def err(self, message: str, *, where: str | None = None, field: str | None = None, hint=None):
        if where is None:  # no key to point at: the file only
            return InputError(message, path=self.path, field=field, hint=hint)
        table, nth = self._table()
        return super().err(
            message, table=table, key=where, nth=nth, field=field, hint=hint, mention=True
        )


def _check_keys(ctx: _Ctx, table: Mapping, known: set[str], where: str, fieldname: str) -> None:
    scope, nth = ctx._table()
    TomlDoc.check_keys(ctx, table, known, table=scope, nth=nth, prefix=fieldname, mention=True)


def _number(ctx: _Ctx, value: Any, fieldname: str, *, positive=False, nonneg=False) -> float:
    scope, nth = ctx._table()
    return ctx.number(
        value, field=fieldname, table=scope, nth=nth, positive=positive, nonneg=nonneg, mention=True
    )


@dataclass(frozen=True)
class CascadeSpec:
    """A declared ``[rig.NAME.loop] type = "p-pi"``: P position loop, PI velocity loop.

    Every sample period the drive computed w = kp (r - x) + kff dr/dt from the measured
    position, v_m = the backward difference of x (low-passed with time constant ``tf`` when
    given), and applied F = kv (w - v_m) + (kv / ti) int (w - v_m) dt.
    """

    kp: float  # [1/s]
    kv: float  # [N m s/rad or N s/m]
    ti: float  # [s]
    kff: float = 0.0  # [-]
    tf: float = 0.0  # [s]


_PPI_KEYS = {"type", "kp", "kv", "ti", "kff", "tf", "reference"}


def _parse_loop(ctx: _Ctx, table: Any, fname: str) -> tuple[float, float] | CascadeSpec:
    """Parse ``[rig.NAME.loop]`` (a PD or a P/PI cascade).

    ``[rig.NAME.loop]``: ``type = "pd"``, ``kp`` [N m/rad or N/m] > 0, ``kd`` [N m s/rad or
    N s/m] >= 0, ``reference = "position_ref"`` (the signal holding the position reference);
    or ``type = "p-pi"``, a cascade (:class:`CascadeSpec`): ``kp`` [1/s] > 0, ``kv``
    [N m s/rad or N s/m] > 0, ``ti`` [s] > 0, optional ``kff`` in [0, 1] (velocity
    feedforward) and ``tf`` [s] >= 0 (velocity filter).

    PD: the drive applied T = kp (theta_ref - theta) + kd (d theta_ref/dt - omega); with the
    loop declared the NLS fit simulates the rig under it (prediction error, a position
    residual). P-PI: used by the IDIM-IV instruments (:mod:`servoforge.identify.idim`) in
    place of the control law it otherwise fits, and by the LuGre NLS, which simulates the
    drive sample by sample (:func:`servoforge.identify.nls.steps.cascade_log_function`,
    position residual).
    """
    if not isinstance(table, Mapping):
        raise ctx.err("[rig.NAME.loop] must be a table", where="loop", field=fname)
    if table.get("type") == "p-pi":
        return _parse_cascade(ctx, table, fname)
    _check_keys(ctx, table, {"type", "kp", "kd", "reference"}, f"[{fname}]", fname)
    if table.get("type") != "pd":
        raise ctx.err(
            f"unknown loop type {table.get('type')!r}",
            where="type",
            field=f"{fname}.type",
            hint='type = "pd" (T = kp (ref - theta) + kd (dref/dt - omega)) or "p-pi" '
            "(P position, PI velocity: kp, kv, ti, optional kff, tf)",
        )
    if table.get("reference", "position_ref") != "position_ref":
        raise ctx.err(
            f"unknown reference signal {table['reference']!r}",
            where="reference",
            field=f"{fname}.reference",
            hint='reference = "position_ref" (map its column in the format)',
        )
    if "kp" not in table:
        raise ctx.err("a PD loop needs kp", where="loop", field=f"{fname}.kp")
    kp = _number(ctx, table["kp"], f"{fname}.kp", positive=True)
    kd = _number(ctx, table.get("kd", 0.0), f"{fname}.kd", nonneg=True)
    return (kp, kd)


def _parse_cascade(ctx: _Ctx, table: Mapping, fname: str) -> CascadeSpec:
    _check_keys(ctx, table, _PPI_KEYS, f"[{fname}]", fname)
    if table.get("reference", "position_ref") != "position_ref":
        raise ctx.err(
            f"unknown reference signal {table['reference']!r}",
            where="reference",
            field=f"{fname}.reference",
            hint='reference = "position_ref" (map its column in the format)',
        )
    kw = {}
    for key in ("kp", "kv", "ti"):
        if key not in table:
            raise ctx.err(
                f"a p-pi loop needs {key}",
                where="loop",
                field=f"{fname}.{key}",
                hint="kp [1/s] (position P), kv [N m s/rad or N s/m] and ti [s] (velocity PI)",
            )
        kw[key] = _number(ctx, table[key], f"{fname}.{key}", positive=True)
    for key in ("kff", "tf"):
        if key in table:
            kw[key] = _number(ctx, table[key], f"{fname}.{key}", nonneg=True)
    if kw.get("kff", 0.0) > 1.0:
        raise ctx.err(
            f"kff is a fraction of dr/dt in [0, 1], got {kw['kff']!r}",
            where="kff",
            field=f"{fname}.kff",
        )
    return CascadeSpec(**kw)


def _parse_rig(ctx: _Ctx, name: str, table: Any) -> RigConfig:
    fname = f"rig.{name}"
    if not isinstance(table, Mapping):
        raise ctx.err("a rig configuration must be a table", where=f"[{fname}]", field=fname)
    _check_keys(ctx, table, _RIG_KEYS, f"[{fname}]", fname)
    kw: dict[str, Any] = {"name": name}
    for key in ("J_m", "rated_torque", "counts_per_rev"):
        if key in table:
            kw[key] = _number(ctx, table[key], f"{fname}.{key}", positive=True)
    if "K_C" in table:
        kw["K_C"] = _number(ctx, table["K_C"], f"{fname}.K_C", nonneg=True)
    for key in ("velocity_sign", "torque_sign", "position_sign"):
        if key in table:
            v = table[key]
            if v not in (1, -1) or isinstance(v, bool):
                raise ctx.err(
                    f"a sign convention is +1 or -1, got {v!r}", where=key, field=f"{fname}.{key}"
                )
            kw[key] = float(v)
    if "note" in table:
        kw["note"] = str(table["note"])
    if "loop" in table:
        loop = _parse_loop(ctx, table["loop"], f"{fname}.loop")
        kw["cascade" if isinstance(loop, CascadeSpec) else "loop"] = loop
    if "units" in table:
        if table["units"] not in ("rotary", "linear"):
            raise ctx.err(
                f"unknown unit system {table['units']!r}",
                where="units",
                field=f"{fname}.units",
                hint='"rotary" (rad, N m, kg m^2; default) or "linear" (m, N, kg)',
            )
        kw["units"] = table["units"]
        if kw["units"] == "linear" and "counts_per_rev" in table:
            raise ctx.err(
                "a linear axis has no counts per revolution",
                where="counts_per_rev",
                field=f"{fname}.counts_per_rev",
                hint="declare the position column's resolution in m (format columns)",
            )
    return RigConfig(**kw)


def _parse_format(ctx: _Ctx, name: str, table: Any) -> LogFormat:
    fname = f"format.{name}"
    if not isinstance(table, Mapping):
        raise ctx.err("a log format must be a table", where=f"[{fname}]", field=fname)
    _check_keys(ctx, table, _FORMAT_KEYS, f"[{fname}]", fname)
    kw: dict[str, Any] = {"name": name}
    if "delimiter" in table:
        d = table["delimiter"]
        if not isinstance(d, str) or len(d) != 1:
            raise ctx.err(
                f"delimiter must be one character, got {d!r}",
                where="delimiter",
                field=f"{fname}.delimiter",
                hint='for tabs write "\\t"',
            )
        kw["delimiter"] = d
    if "decimal" in table:
        d = table["decimal"]
        if d not in (".", ","):
            raise ctx.err(
                "decimal separator must be '.' or ','", where="decimal", field=f"{fname}.decimal"
            )
        kw["decimal"] = d
    if "units_row" in table:
        if not isinstance(table["units_row"], bool):
            raise ctx.err("units_row is true or false", where="units_row", field=fname)
        kw["units_row"] = table["units_row"]
    if "strip_trailing" in table:
        if not isinstance(table["strip_trailing"], str):
            raise ctx.err(
                "strip_trailing is a string of characters",
                where="strip_trailing",
                field=f"{fname}.strip_trailing",
                hint='e.g. strip_trailing = ","',
            )
        kw["strip_trailing"] = table["strip_trailing"]
    if "sampling_tolerance" in table:
        kw["sampling_tolerance"] = _number(
            ctx, table["sampling_tolerance"], f"{fname}.sampling_tolerance", positive=True
        )
    if "ignore_columns" in table:
        ign = table["ignore_columns"]
        if not isinstance(ign, list) or not all(isinstance(x, str) for x in ign):
            raise ctx.err("ignore_columns is a list of header names", where="ignore_columns")
        kw["ignore_columns"] = tuple(ign)
    if kw.get("decimal", ".") == kw.get("delimiter", ","):
        raise ctx.err(
            "the decimal separator cannot also be the delimiter",
            where="decimal",
            field=f"{fname}.decimal",
            hint='a decimal comma needs delimiter = ";" or "\t"',
        )
    cols = table.get("columns")
    if not isinstance(cols, Mapping) or not cols:
        raise ctx.err(
            "a format needs a [columns] table mapping signals to columns",
            where=f"[{fname}",
            field=f"{fname}.columns",
            hint=f'signals: {", ".join(SIGNALS)}; e.g. time = {{ name = "t", unit = "ms" }}',
        )
    specs: dict[str, ColumnSpec] = {}
    for sig, spec in cols.items():
        sfield = f"{fname}.columns.{sig}"
        if sig not in SIGNALS:
            raise ctx.err(
                f"unknown signal '{sig}'",
                where=sig,
                field=sfield,
                hint=f"signals: {', '.join(SIGNALS)}",
            )
        if isinstance(spec, str):
            spec = {"name": spec}
        if not isinstance(spec, Mapping):
            raise ctx.err("a column is { name = ..., unit = ... }", where=sig, field=sfield)
        _check_keys(ctx, spec, _COLUMN_KEYS, sig, sfield)
        for key in ("name", "unit"):
            if key in spec and not (isinstance(spec[key], str) and spec[key].strip()):
                raise ctx.err(
                    f"'{key}' must be a non-empty string, got {spec[key]!r}",
                    where=sig,
                    field=f"{sfield}.{key}",
                )
        if ("name" in spec) == ("index" in spec):
            raise ctx.err(
                "give exactly one of name (header name) or index (1-based column number)",
                where=sig,
                field=sfield,
            )
        idx = spec.get("index")
        if idx is not None and (isinstance(idx, bool) or not isinstance(idx, int) or idx < 1):
            raise ctx.err("index is a column number >= 1", where=sig, field=f"{sfield}.index")
        res = spec.get("resolution")
        lim = spec.get("limit")
        specs[sig] = ColumnSpec(
            name=spec.get("name"),
            index=idx,
            unit=spec.get("unit"),
            resolution=None if res is None else _number(ctx, res, f"{sfield}.resolution"),
            limit=None if lim is None else _number(ctx, lim, f"{sfield}.limit", positive=True),
        )
    if "time" not in specs:
        raise ctx.err("a format needs a time column", where=f"[{fname}", field=f"{fname}.columns")
    seen: dict[tuple, str] = {}
    for sig, spec in specs.items():
        key = ("index", spec.index) if spec.index is not None else ("name", spec.name)
        if key in seen:
            raise ctx.err(
                f"signals '{seen[key]}' and '{sig}' are mapped to the same column",
                where=sig,
                field=f"{fname}.columns.{sig}",
            )
        seen[key] = sig
    kw["columns"] = specs
    return LogFormat(**kw)


def _not_a_log(f: Path, base: Path) -> tuple[str, str]:
    """Say what is wrong with a listed path that is not a regular file, and what to do."""
    if f.is_symlink():
        try:
            f.resolve(strict=True)
        except RuntimeError:
            return "is a symbolic link in a loop", "point the link at the log file"
        except OSError as err:
            if err.errno == errno.ELOOP:
                return "is a symbolic link in a loop", "point the link at the log file"
            return (
                f"is a symbolic link to a missing file ({os.readlink(f)})",
                "point the link at the log file",
            )
    if f.is_dir():
        return "is a directory, not a log file", "list the files in it (e.g. 'folder/*.csv')"
    if f.exists():
        return "is not a regular file", "give the path of the log file"
    return "does not exist", f"paths are relative to the manifest's folder {base}"


def _as_list(ctx: _Ctx, value: Any, fieldname: str) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return value
    raise ctx.err(
        f"expected a path or a list of paths, got {value!r}",
        where=fieldname.split(".")[-1],
        field=fieldname,
        hint='e.g. files = ["runs/*.csv"]',
    )


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate a manifest, resolving its glob patterns.

    Parameters
    ----------
    path
        The manifest TOML file.

    Returns
    -------
    Manifest
        Rigs, formats and log entries (paths resolved).

    Raises
    ------
    InputError
        For malformed TOML, unknown keys, unknown kinds, rigs or formats, files that do not
        exist, patterns that match nothing, or a file listed twice.
    """
    p = Path(path)
    text = read_user_text(p, what="manifest")
    ctx = _Ctx(p, text)
    data = ctx.data
    ctx.check_tables(
        _TOP_KEYS, hint="a manifest has [meta], [rig.NAME], [format.NAME] and [[log]] tables"
    )
    for key, what in (("rig", "[rig.NAME]"), ("format", "[format.NAME]"), ("meta", "[meta]")):
        if key in data and not isinstance(data[key], Mapping):
            raise ctx.err(
                f"'{key}' must be a table ({what}), got {data[key]!r}",
                where=key,
                field=key,
                hint="a manifest has [meta], [rig.NAME], [format.NAME] and [[log]] tables",
            )
    rigs, formats = {}, {}
    for n, t in data.get("rig", {}).items():
        ctx.scope = ("table", f"rig.{n}")
        rigs[n] = _parse_rig(ctx, n, t)
    systems = {r.units for r in rigs.values()}
    if len(systems) > 1:
        lin = next(r for r in rigs.values() if r.units == "linear")
        raise ctx.err(
            "the manifest mixes linear and rotary rigs (one friction set cannot be both)",
            where="units",
            field=f"rig.{lin.name}.units",
            hint="a manifest describes one axis: give every rig the same units",
        )
    for n, t in data.get("format", {}).items():
        ctx.scope = ("table", f"format.{n}")
        formats[n] = _parse_format(ctx, n, t)
    ctx.scope = None
    tables = data.get("log", [])
    if not isinstance(tables, list) or not tables:
        raise ctx.err(
            "the manifest lists no logs",
            hint="add [[log]] tables with files, kind and rig",
        )
    base = p.parent
    logs: list[LogEntry] = []
    owner: dict[Path, int] = {}
    for i, tab in enumerate(tables, start=1):
        lf = f"log[{i}]"
        ctx.scope = ("array", "log", i)
        if not isinstance(tab, Mapping):
            raise ctx.err(
                f"log entry {i} must be a [[log]] table, got {tab!r}",
                where="log",
                field=lf,
                hint="write each group of logs as a [[log]] table with files, kind and rig",
            )
        _check_keys(ctx, tab, _LOG_KEYS, "[[log]]", lf)
        for req in ("files", "kind", "rig"):
            if req not in tab:
                raise ctx.err(f"[[log]] number {i} has no '{req}'", where="[[log]]", field=lf)
        for key in ("kind", "rig", "format", "label", "note"):
            if key in tab and not isinstance(tab[key], str):
                raise ctx.err(
                    f"'{key}' must be a string, got {tab[key]!r}",
                    where=key,
                    field=f"{lf}.{key}",
                    hint=f'write {key} = "..."',
                )
        kind = tab["kind"]
        if kind not in KINDS:
            raise ctx.err(
                f"unknown experiment kind '{kind}'",
                where=f'"{kind}"',
                field=f"{lf}.kind",
                hint=f"kinds: {', '.join(KINDS)}",
            )
        rig = rigs.get(tab["rig"])
        if rig is None:
            raise ctx.err(
                f"no rig configuration named '{tab['rig']}'",
                where=f'"{tab["rig"]}"',
                field=f"{lf}.rig",
                hint=f"declare [rig.{tab['rig']}] (known: {', '.join(rigs) or 'none'})",
            )
        fmt = DEFAULT_LINEAR_FORMAT if rig.units == "linear" else DEFAULT_FORMAT
        if "format" in tab:
            fmt = formats.get(tab["format"])
            if fmt is None:
                raise ctx.err(
                    f"no format named '{tab['format']}'",
                    where=f'"{tab["format"]}"',
                    field=f"{lf}.format",
                    hint=f"declare [format.{tab['format']}] "
                    f"(known: {', '.join(formats) or 'none'})",
                )
        skip = tab.get("skip_rows", [])
        if not isinstance(skip, list) or not all(
            isinstance(r, int) and not isinstance(r, bool) and r >= 1 for r in skip
        ):
            raise ctx.err(
                "skip_rows is a list of data row numbers >= 1", where="skip_rows", field=lf
            )
        role = tab.get("role", "fit")
        if role not in ROLES:
            raise ctx.err(
                f"unknown role {role!r}",
                where="role",
                field=f"{lf}.role",
                hint='role = "fit" (default) or "validation" (held out, only simulated)',
            )
        freq = tab.get("frequency")
        if freq is not None:
            freq = _number(ctx, freq, f"{lf}.frequency", positive=True)
        excluded: set[Path] = set()
        for pat in _as_list(ctx, tab.get("exclude", []), f"{lf}.exclude"):
            excluded.update(Path(m).resolve() for m in glob.glob(str(base / pat)))
        for pat in _as_list(ctx, tab["files"], f"{lf}.files"):
            if any(c in pat for c in "*?["):
                matches = sorted(Path(m) for m in glob.glob(str(base / pat)))
                if not matches:
                    raise ctx.err(
                        f"pattern '{pat}' matches no file",
                        where=pat,
                        field=f"{lf}.files",
                        hint=f"paths are relative to {base}",
                    )
            else:
                f = base / pat
                if not f.is_file():
                    what, hint = _not_a_log(f, base)
                    raise ctx.err(
                        f"log file '{pat}' {what}", where=pat, field=f"{lf}.files", hint=hint
                    )
                matches = [f]
            for m in matches:
                if not m.is_file():
                    what, hint = _not_a_log(m, base)
                    raise ctx.err(
                        f"pattern '{pat}' matches '{m.relative_to(base)}', which {what}",
                        where=pat,
                        field=f"{lf}.files",
                        hint=f"{hint}; or leave it out with 'exclude'",
                    )
                r = m.resolve()
                if r in excluded:
                    continue
                if r in owner:
                    raise ctx.err(
                        f"file '{m.relative_to(base)}' is listed twice "
                        f"(in [[log]] {owner[r]} and {i})",
                        where=pat,
                        field=f"{lf}.files",
                        hint="use 'exclude' in one of the tables",
                    )
                owner[r] = i
                logs.append(
                    LogEntry(
                        path=m,
                        kind=kind,
                        rig=rig,
                        format=fmt,
                        skip_rows=tuple(skip),
                        label=str(tab.get("label", rig.name)),
                        note=str(tab.get("note", "")),
                        frequency=freq,
                        table=i,
                        role=role,
                    )
                )
    ctx.scope = None
    meta = data.get("meta", {})
    if not isinstance(meta, Mapping):
        raise ctx.err("[meta] must be a table", where="[meta]", field="meta")
    fit = parse_fit_table(ctx, data.get("fit", {}), rigs)
    return Manifest(p, dict(meta), rigs, formats, tuple(logs), fit)


# -- the [fit] table of the NLS method --------------------------------------------------------
#: Friction parameters the NLS fit knows (LuGre, Eqs. 4.4-4.6 with Eq. 4.33; Eq. 4.3 for the
#: classical model uses the first four and the direction-dependent ones).
FIT_FRICTION = (
    "Tc",
    "Ts",
    "sigma2",
    "vs",
    "sigma0",
    "k1",
    "k2",
    "k3",
    "sigma1",
    "Tc_neg",
    "Ts_neg",
    "sigma2_neg",
    "vs_neg",
)
_FIT_KEYS = {
    "model",
    "sigma0",
    "free",
    "fixed",
    "per_direction",
    "offset",
    "inertia",
    "bounds",
    "start",
    "max_substep",
    "horizon",
    "block",
    "burn_in",
    "preroll",
    "level",
    "bic_threshold",
    "max_iterations",
    "closed_loop",
    "sine_input",
    "velocity_window",
}


@dataclass(frozen=True)
class FitSpec:
    """What the NLS fit estimates, from the manifest's ``[fit]`` table (all keys optional).

    ``model``: ``"lugre"`` (default) or ``"classical"`` (Eq. 4.3). ``sigma0``: ``"select"``
    (default: fit both laws, keep the one the model-selection test prefers), ``"z"`` (Eq.
    4.33) or ``"constant"``. ``free``: the friction parameters fitted (default: all of the
    model's); ``fixed``: name -> value, held (a name cannot be both). ``per_direction``: fit
    T_C, T_S, sigma_2, v_s for v < 0 separately. ``offset``: a constant torque offset per rig
    (``true``, or a list of rig names). ``inertia``: J_m fitted per rig (``true`` or a list of
    rig names). ``bounds``: name -> [lo, hi] on a free parameter (``Ts_minus_Tc`` bounds
    T_S - T_C). ``start``: name -> start value (otherwise the procedure's estimates).
    ``closed_loop``: the residual of closed-loop logs (position_square_accel,
    closed_loop_run) on a fixed-load rig: ``"torque"`` (default, along the measured motion) or
    ``"position"`` (simulated, anchored every ``horizon``).
    ``max_substep`` [s], ``horizon`` [s] (closed-loop logs on a fixed-load rig,
    position_square_accel and closed_loop_run, are restarted from the measured position every
    ``horizon``, default 0.01 s; 0: simulated whole; open-loop torque logs start at rest and
    are always simulated whole), ``block`` [s] (the sandwich covariance's blocks within
    each log: at least that long and 10 autocorrelation times of its residual, 0.1 s),
    ``burn_in`` [s] (torque-residual samples dropped while the bristle state forgets its
    start), ``preroll`` [s] (the bristle state of a
    torque-residual log is first integrated this long along the log's first velocity, 0.25
    s), ``level``
    (of the intervals, 0.95), ``bic_threshold`` (BIC decrease that selects sigma0(z), 10),
    ``max_iterations``. ``sine_input``: what drives the simulation of sine_torque logs,
    ``"fitted"`` (default: the least-squares sine at the log's frequency through the logged
    torque) or ``"logged"`` (the logged samples). ``velocity_window`` [s]: the velocity of a
    constant_speed log's torque residual is the slope of a local least-squares line over this
    window (0.02 s; 0: central differences; :func:`.nls.problems.torque_log_motion`).
    """

    model: str = "lugre"
    sigma0: str = "select"
    free: tuple[str, ...] | None = None
    fixed: Mapping[str, float] = field(default_factory=dict)
    per_direction: bool = False
    offset: tuple[str, ...] = ()
    inertia: tuple[str, ...] = ()
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    start: Mapping[str, float] = field(default_factory=dict)
    max_substep: float = 2.5e-4
    horizon: float = 0.01
    block: float = 0.1
    burn_in: float = 0.02
    preroll: float = 0.25
    level: float = 0.95
    bic_threshold: float = 10.0
    max_iterations: int = 50
    closed_loop: str = "torque"
    sine_input: str = "fitted"
    velocity_window: float = 0.02
    declared: tuple[str, ...] = ()  # keys given in the manifest (for messages)


def _known_names(ctx: _Ctx, value: Any, fieldname: str, known, what: str) -> tuple[str, ...]:
    """Return a list of names from the manifest, each one of ``known`` (else a located error)."""
    names = _as_list(ctx, value, fieldname)
    for n in names:
        if n not in known:
            raise ctx.err(
                f"{what} '{n}'",
                where=n,
                field=fieldname,
                hint=f"known: {', '.join(known) or 'none'}",
            )
    return tuple(names)


def _rig_list(ctx: _Ctx, value: Any, fieldname: str, rigs: Mapping[str, RigConfig]):
    if isinstance(value, bool):
        return tuple(rigs) if value else ()
    return _known_names(ctx, value, fieldname, rigs, "no rig configuration named")


def parse_fit_table(ctx: _Ctx, table: Any, rigs: Mapping[str, RigConfig]) -> FitSpec:
    """Validate the ``[fit]`` table (see :class:`FitSpec`); errors name the field."""
    if not isinstance(table, Mapping):
        raise ctx.err("[fit] must be a table", where="[fit]", field="fit")
    _check_keys(ctx, table, _FIT_KEYS, "[fit]", "fit")
    kw: dict[str, Any] = {"declared": tuple(table)}
    model = table.get("model", "lugre")
    if model not in ("lugre", "classical"):
        raise ctx.err(
            f"unknown model {model!r}", where="model", field="fit.model", hint="lugre or classical"
        )
    kw["model"] = model
    s0 = table.get("sigma0", "select")
    if s0 not in ("select", "z", "constant"):
        raise ctx.err(
            f"unknown sigma0 law {s0!r}",
            where="sigma0",
            field="fit.sigma0",
            hint='"select" (test both), "z" (Eq. 4.33) or "constant"',
        )
    kw["sigma0"] = s0

    def names(value, fieldname):
        return _known_names(ctx, value, fieldname, FIT_FRICTION, "unknown friction parameter")

    if "free" in table:
        kw["free"] = names(table["free"], "fit.free")
    for key in ("fixed", "start"):
        if key in table:
            tab = table[key]
            if not isinstance(tab, Mapping):
                raise ctx.err(f"fit.{key} is a table name = value", where=key, field=f"fit.{key}")
            names(list(tab), f"fit.{key}")
            kw[key] = {n: _number(ctx, v, f"fit.{key}.{n}") for n, v in tab.items()}
    both = set(kw.get("free") or ()) & set(kw.get("fixed", {}))
    if both:
        n = sorted(both)[0]
        raise ctx.err(
            f"parameter '{n}' is both free and fixed",
            where=n,
            field=f"fit.fixed.{n}",
            hint="remove it from fit.free or from fit.fixed",
        )
    if "per_direction" in table:
        if not isinstance(table["per_direction"], bool):
            raise ctx.err("per_direction is true or false", where="per_direction", field="fit")
        kw["per_direction"] = table["per_direction"]
    for key in ("offset", "inertia"):
        if key in table:
            kw[key] = _rig_list(ctx, table[key], f"fit.{key}", rigs)
    if "bounds" in table:
        tab = table["bounds"]
        if not isinstance(tab, Mapping):
            raise ctx.err("fit.bounds is a table name = [lo, hi]", where="bounds", field="fit")
        out = {}
        for n, v in tab.items():
            fn = f"fit.bounds.{n}"
            if n not in (*FIT_FRICTION, "Ts_minus_Tc", "offset", "J_m"):
                raise ctx.err(f"unknown parameter '{n}'", where=n, field=fn)
            if not (isinstance(v, list) and len(v) == 2):
                raise ctx.err("a bound is [lo, hi]", where=n, field=fn)
            lo, hi = (_number(ctx, x, fn) for x in v)
            if not lo < hi:
                raise ctx.err(f"lower bound {lo} is not below upper bound {hi}", where=n, field=fn)
            out[n] = (lo, hi)
        kw["bounds"] = out
    for key in ("max_substep", "block", "level", "bic_threshold"):
        if key in table:
            kw[key] = _number(ctx, table[key], f"fit.{key}", positive=True)
    for key in ("horizon", "burn_in", "preroll", "velocity_window"):
        if key in table:
            kw[key] = _number(ctx, table[key], f"fit.{key}", nonneg=True)
    if not 0 < kw.get("level", 0.95) < 1:
        raise ctx.err("level is a probability, e.g. 0.95", where="level", field="fit.level")
    for key, options, hint in (
        (
            "closed_loop",
            ("torque", "position"),
            "the residual of closed-loop logs on a fixed-load rig",
        ),
        (
            "sine_input",
            ("fitted", "logged"),
            "the torque that drives the simulation of sine_torque logs",
        ),
    ):
        if key in table:
            if table[key] not in options:
                raise ctx.err(
                    f'{key} is "{options[0]}" or "{options[1]}"',
                    where=key,
                    field=f"fit.{key}",
                    hint=hint,
                )
            kw[key] = table[key]
    if "max_iterations" in table:
        v = table["max_iterations"]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ctx.err("max_iterations is an integer >= 1", where="max_iterations", field="fit")
        kw["max_iterations"] = v
    return FitSpec(**kw)
