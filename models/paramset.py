"""Parameter sets: TOML files of parameter sections, and the bundled thesis presets.

A parameter file has an optional ``[meta]`` table (``name``, ``title``, ``sources``,
``assumptions``) and one table per parameter section. A section's name is its kind
(``arm``, ``joint``, ``gains``, ``friction``, ``classical``, ``rig``) optionally followed by
``_`` and a qualifier: ``joint_L``, ``friction_U``, ``classical_driveNo1``. All values are SI.

Units: ``[meta] units = "rotary"`` (default: angles in rad, torques in N m, inertias in
kg m^2) or ``"linear"`` (a linear axis: positions in m, forces in N, masses in kg; the same
fields, see :data:`LINEAR_UNITS`). The marker is file-wide because the unit system is a
property of the axis, not of one section, and Eq. 4.13 is the same equation in both, so the
same dataclasses and model Functions serve both. A linear file holds only the sections that
make sense for a linear axis (``friction``, ``classical``, ``rig``), and a reader states
which system it expects (:func:`load_parameter_file` ``units=``): a file without the marker
is rotary and is refused by a linear reader, and the reverse.

Presets are such files shipped in ``servoforge/models/presets``; every value there cites its
table, and every value the thesis does not print is listed under ``meta.assumptions``.
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
import tempfile
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from .errors import InputError, ParameterError
from .outdir import default_mode, write_error
from .params import (
    ArmParams,
    DriveParams,
    GainParams,
    JointParams,
    LuGreParams,
    Params,
    RigParams,
    StribeckParams,
    VerifyParams,
)
from .tomlcheck import TomlDoc

__all__ = [
    "SECTION_KINDS",
    "ParameterSet",
    "load_parameter_file",
    "load_preset",
    "list_presets",
    "preset_path",
    "atomic_write_text",
    "require_units",
    "default_mode",
    "own_text",
    "is_own_file",
    "refuse_foreign_file",
    "OWN_MARK",
    "read_user_text",
    "section_kind",
    "UNIT_SYSTEMS",
    "LINEAR_UNITS",
    "LINEAR_SECTIONS",
]

#: Section kind -> parameter class. A section ``kind_qualifier`` uses the class of ``kind``.
SECTION_KINDS: dict[str, type[Params]] = {
    "arm": ArmParams,
    "joint": JointParams,
    "gains": GainParams,
    "friction": LuGreParams,
    "classical": StribeckParams,
    "rig": RigParams,
    "drive": DriveParams,
    "verify": VerifyParams,
}

_META_KEYS = {"name", "title", "sources", "assumptions", "notes", "units"}
#: Values of ``[meta] units``.
UNIT_SYSTEMS = ("rotary", "linear")
#: Rotary unit of a field -> its unit in a linear file (``[meta] units = "linear"``).
LINEAR_UNITS = {
    "N m": "N",
    "rad": "m",
    "rad/s": "m/s",
    "kg m^2": "kg",
    "N m/rad": "N/m",
    "N m s/rad": "N s/m",
    "-": "- (counts_per_rev: not used; declare the position resolution in m)",
}
#: Section kinds allowed in a linear file.
LINEAR_SECTIONS = ("friction", "classical", "rig")


def section_kind(name: str) -> str | None:
    """Return the kind of section ``name`` (``joint_L`` -> ``joint``), or None if unknown."""
    if name in SECTION_KINDS:
        return name
    head = name.split("_", 1)[0]
    return head if head in SECTION_KINDS and "_" in name else None


@dataclass(frozen=True)
class ParameterSet:
    """A named collection of validated parameter sections.

    Attributes
    ----------
    sections
        Section name -> parameter object.
    meta
        ``name``, ``title``, ``sources`` and ``assumptions`` as written in the file.
    path
        File it was read from, if any (used in error messages).
    """

    sections: Mapping[str, Params]
    meta: Mapping[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def name(self) -> str:
        """Preset or file name."""
        return str(self.meta.get("name") or (self.path.stem if self.path else "unnamed"))

    def __contains__(self, key: str) -> bool:
        return key in self.sections

    def __iter__(self) -> Iterator[str]:
        return iter(self.sections)

    def __getitem__(self, key: str) -> Params:
        try:
            return self.sections[key]
        except KeyError:
            raise ParameterError(
                f"this parameter set has no [{key}] section",
                path=self.path or self.name,
                field=key,
                hint=f"it has: {', '.join(self.sections) or 'nothing'}",
            ) from None

    def get(self, key: str, default: Params | None = None) -> Params | None:
        """Section ``key`` or ``default``."""
        return self.sections.get(key, default)

    # Typed accessors for the common sections.
    @property
    def arm(self) -> ArmParams:
        """The ``[arm]`` section."""
        return self["arm"]  # type: ignore[return-value]

    def joint(self, link: str) -> JointParams:
        """Return the ``[joint_L]`` or ``[joint_U]`` section."""
        return self[f"joint_{link}"]  # type: ignore[return-value]

    @property
    def gains(self) -> GainParams:
        """The ``[gains]`` section."""
        return self["gains"]  # type: ignore[return-value]

    @property
    def friction(self) -> LuGreParams:
        """The ``[friction]`` section."""
        return self["friction"]  # type: ignore[return-value]

    @property
    def rig(self) -> RigParams:
        """The ``[rig]`` section."""
        return self["rig"]  # type: ignore[return-value]

    @property
    def units(self) -> str:
        """``"rotary"`` (default) or ``"linear"`` (``[meta] units``; see the module doc)."""
        return str(self.meta.get("units", "rotary"))

    def replace(self, **sections: Params) -> ParameterSet:
        """Copy with some sections replaced or added."""
        new = dict(self.sections)
        new.update(sections)
        return ParameterSet(new, dict(self.meta), self.path)

    # -- writing ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict in the file layout."""
        out: dict[str, Any] = {}
        if self.meta:
            out["meta"] = {k: v for k, v in self.meta.items() if v is not None}
        for name, sec in self.sections.items():
            out[name] = sec.to_mapping()
        return out

    def to_toml(self) -> str:
        """Serialize in the same format :func:`load_parameter_file` reads."""
        return tomli_w.dumps(self.to_dict())

    def write(self, path: str | Path) -> Path:
        """Write atomically to ``path`` (no partial file on failure)."""
        return atomic_write_text(path, self.to_toml())

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, path: Path | None = None) -> ParameterSet:
        """Validate a nested dict in the file layout.

        Raises
        ------
        ParameterError
            Naming ``path`` and the offending ``section.field``.
        """
        meta = data.get("meta", {})
        if not isinstance(meta, Mapping):
            raise ParameterError("[meta] must be a table", path=path, field="meta")
        for key in meta:
            if key not in _META_KEYS:
                raise ParameterError(
                    "unknown meta key",
                    path=path,
                    field=f"meta.{key}",
                    hint=f"known: {', '.join(sorted(_META_KEYS))}",
                )
        units = meta.get("units", "rotary")
        if units not in UNIT_SYSTEMS:
            raise ParameterError(
                f"unknown unit system {units!r}",
                path=path,
                field="meta.units",
                hint='"rotary" (rad, N m, kg m^2; the default) or "linear" (m, N, kg)',
            )
        sections: dict[str, Params] = {}
        for name, table in data.items():
            if name == "meta":
                continue
            kind = section_kind(name)
            if kind is None:
                raise ParameterError(
                    "unknown section",
                    path=path,
                    field=name,
                    hint="sections are arm, joint_<link>, gains, friction[_q], classical[_q], "
                    "rig[_q], drive_<link>",
                )
            if not isinstance(table, Mapping):
                raise ParameterError("must be a table of values", path=path, field=name)
            if units == "linear" and kind not in LINEAR_SECTIONS:
                raise ParameterError(
                    f"a [{kind}] section is rotary only and cannot be in a linear file",
                    path=path,
                    field=name,
                    hint=f'a file with meta.units = "linear" holds {", ".join(LINEAR_SECTIONS)}',
                )
            sections[name] = SECTION_KINDS[kind].from_mapping(dict(table), section=name, path=path)
        return cls(sections, dict(meta), path)


def load_parameter_file(path: str | Path, *, units: str | None = None) -> ParameterSet:
    """Read and validate a parameter TOML file.

    ``units``: the unit system the reader expects (``"rotary"`` or ``"linear"``); a file of the
    other system is refused. None accepts either (read :attr:`ParameterSet.units`).

    Parameters
    ----------
    path
        The TOML file.
    units
        The unit system the reader expects, or None for either.

    Returns
    -------
    ParameterSet
        The validated sections.

    Raises
    ------
    ParameterError
        If the file is missing, is not valid TOML (with its line and column), holds an
        unknown, missing or out-of-range field, or is in the other unit system.
    """
    p = Path(path)
    text = read_user_text(p, what="file", hint="check the --params path", error=ParameterError)
    doc = TomlDoc(p, text, error=ParameterError)  # a syntax error with its line and column
    try:
        ps = ParameterSet.from_dict(doc.data, path=p)
    except ParameterError as err:
        # from_dict validates dicts without positions: the field names the line here
        raise doc.fill(err) from None
    if units is not None:
        require_units(ps, units)
    return ps


def require_units(ps: ParameterSet, units: str, *, reader: str = "the reader") -> None:
    """Refuse a parameter set of the other unit system than ``units`` expects.

    ``reader`` says who expects ``units`` (e.g. ``"the manifest's rig 'fixed'"``, ``"the
    controller library"``): a linear file's N and kg read as N m and kg m^2 would give
    confident wrong numbers, never an error.

    Parameters
    ----------
    ps
        The parameter set read.
    units
        ``"rotary"`` or ``"linear"``.
    reader
        Who expects ``units``, for the message.

    Raises
    ------
    ParameterError
        ``ps.units != units``, naming the file, ``meta.units`` and what to do.
    """
    if ps.units != units:
        raise ParameterError(
            f"the file is in {ps.units} units, {reader} expects {units} units",
            path=ps.path or ps.name,
            field="meta.units",
            hint='a linear axis file says [meta] units = "linear"; a rotary one omits it; '
            "give a parameter file of the same axis type",
        )


def _preset_dir():
    return resources.files(__package__).joinpath("presets")


def list_presets() -> list[tuple[str, str]]:
    """(name, title) of every bundled preset, sorted by name.

    Returns
    -------
    list of (str, str)
        ``(name, title)`` per preset.
    """
    out = []
    for entry in _preset_dir().iterdir():
        if entry.name.endswith(".toml"):
            meta = tomllib.loads(entry.read_text(encoding="utf-8")).get("meta", {})
            out.append((entry.name[:-5], str(meta.get("title", ""))))
    return sorted(out)


def preset_path(name: str) -> Path:
    """Path of the bundled preset ``name``.

    Parameters
    ----------
    name
        A name :func:`list_presets` lists.

    Returns
    -------
    Path
        The bundled TOML file.
    """
    entry = _preset_dir().joinpath(f"{name}.toml")
    if not entry.is_file():
        names = ", ".join(n for n, _ in list_presets())
        raise ParameterError(f"no preset named '{name}'", hint=f"presets: {names}")
    return Path(str(entry))


def load_preset(name: str) -> ParameterSet:
    """Load a bundled preset by name (see ``servoforge presets``).

    Parameters
    ----------
    name
        A name :func:`list_presets` lists.

    Returns
    -------
    ParameterSet
        The preset's sections.
    """
    return load_parameter_file(preset_path(name))


def read_user_text(
    path: str | Path,
    *,
    what: str = "file",
    hint: str = "check the path",
    error: type[InputError] = InputError,
) -> str:
    """Read a user-supplied UTF-8 text file, turning the usual failures into located errors.

    A UTF-8 byte-order mark (written by some Windows editors) is accepted and dropped.

    Raises
    ------
    InputError
        (or the subclass ``error``) if the file is missing or is not UTF-8 text.
    """
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise error(f"{what} not found", path=p, hint=hint) from None
    except IsADirectoryError:
        raise error(f"{what} is a directory", path=p, hint=hint) from None
    except PermissionError:
        raise error(f"{what} cannot be read (permission denied)", path=p, hint=hint) from None
    except UnicodeDecodeError as err:
        raw = p.read_bytes()
        line = raw[: err.start].count(b"\n") + 1
        col = err.start - (raw.rfind(b"\n", 0, err.start) + 1) + 1
        raise error(
            f"{what} is not UTF-8 text ({err.reason}, byte 0x{raw[err.start]:02x})",
            path=p,
            line=line,
            column=col,
            hint="save it as UTF-8",
        ) from None


#: First line of a file servoforge wrote and may replace (see :func:`own_text`).
OWN_MARK = "# written by servoforge"
_OWN_RE = re.compile(r"^# written by servoforge [^\n]*\(sha256 ([0-9a-f]{64})\)")


def own_text(text: str, writer: str) -> str:
    """``text`` with a first comment line saying servoforge (``writer``) wrote it.

    The line carries the SHA-256 of the rest, so :func:`is_own_file` can tell a file
    servoforge wrote and nobody edited (which a rerun may replace) from a user's file or an
    edited copy (which it must not). The line is a ``#`` comment: TOML readers ignore it.
    """
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
    return f"{OWN_MARK} {writer}; do not edit this line (sha256 {digest})\n{text}"


def is_own_file(path: str | Path) -> bool:
    """Return True if ``path`` is a file :func:`own_text` wrote and nobody changed since."""
    try:
        raw = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    head, sep, body = raw.partition("\n")
    m = _OWN_RE.match(head)
    return bool(sep and m and hashlib.sha256(body.encode("utf-8")).hexdigest() == m.group(1))


def refuse_foreign_file(path: str | Path, option: str) -> None:
    """Refuse an existing ``path`` servoforge did not write (or that was edited since).

    Raises
    ------
    InputError
        ``path`` exists and is not an unchanged file of servoforge's (:func:`is_own_file`).
    """
    p = Path(path)
    if (p.exists() or p.is_symlink()) and not is_own_file(p):
        raise InputError(
            "output file exists and servoforge did not write it (or it was edited since); "
            "servoforge does not overwrite a file it did not write",
            path=p,
            field=option,
            hint="choose another file name, or move or delete this one first",
        )


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename.

    A reader never sees a half-written file, and on any error the target is untouched. A
    replaced file keeps its permission bits; a new one gets the umask's (not ``mkstemp``'s
    0600).

    Raises
    ------
    InputError
        ``path`` is a directory, or its folder cannot be written (read-only, immutable, full):
        the message names the path (see :func:`servoforge.models.outdir.write_error`).
    """
    target = Path(path)
    if target.is_dir():
        raise write_error(IsADirectoryError(21, "Is a directory"), target)
    try:
        mode = stat.S_IMODE(target.stat().st_mode) if target.is_file() else default_mode()
    except OSError:
        mode = default_mode()
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as err:
        raise write_error(err, target) from None
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, target)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise write_error(err, target) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target
