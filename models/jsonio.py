"""The one JSON policy: every JSON servoforge prints or writes goes through :func:`dumps`.

The policy, so that any strict parser (RFC 8259, ``jq``, JavaScript's ``JSON.parse``) reads
every servoforge JSON output:

- a non-finite float (NaN, +inf, -inf; Python's or numpy's) becomes ``null``: "no number" is
  the honest value, a string such as ``"nan"`` would change a field's type and Python's bare
  ``NaN`` token is not JSON;
- numpy scalars become the Python number or bool they hold, numpy arrays become (nested)
  lists, tuples become lists, :class:`pathlib.PurePath` becomes its string, a
  :class:`datetime.date` (or datetime) its ISO 8601 text;
- anything else that ``json`` cannot encode is a bug and raises ``TypeError`` (no
  ``default=str`` that would hide it);
- the encoder runs with ``allow_nan=False``, so a non-finite float that escaped the conversion
  raises ``ValueError`` instead of being written as invalid JSON.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any

import numpy as np

__all__ = ["dumps", "jsonable", "write_json"]


def jsonable(obj: Any) -> Any:
    """Return a copy of ``obj`` made of JSON types only, by the module's policy.

    Parameters
    ----------
    obj
        Nested dicts, lists, tuples, numbers, strings, bools, None, numpy scalars and arrays,
        paths, dates.

    Returns
    -------
    Any
        The same structure with non-finite floats as None, numpy values as Python values,
        tuples as lists, paths and dates as strings; dict keys that are numpy scalars become their
        Python value (``json`` then writes int/float/bool keys as strings, as usual).

    Raises
    ------
    TypeError
        An object ``json`` cannot encode (a set, a dataclass, a complex number, ...).
    """
    if obj is None or isinstance(obj, str | bool):
        return obj
    if isinstance(obj, float):  # np.float64 too (a float subclass): a plain float out
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, int):
        return obj
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        v = obj.item()
        if not isinstance(v, int | float | bool | str):  # complex, datetime64, bytes, ...
            raise TypeError(f"numpy value of type {type(obj).__name__} is not JSON serializable")
        return jsonable(v)
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            key = k.item() if isinstance(k, np.generic) else k
            if not (key is None or isinstance(key, str | int | float | bool)):
                raise TypeError(f"dict key {k!r} of type {type(k).__name__} is not JSON")
            out[key] = jsonable(v)
        return out
    if isinstance(obj, list | tuple):
        return [jsonable(x) for x in obj]
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, dt.date):  # a datetime is a date too
        return obj.isoformat()
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serializable")


def dumps(
    obj: Any,
    *,
    indent: int | None = None,
    sort_keys: bool = False,
    separators: tuple[str, str] | None = None,
) -> str:
    """Strict JSON text of ``obj`` (see the module docstring for the policy).

    Parameters
    ----------
    obj
        What :func:`jsonable` accepts.
    indent, sort_keys, separators
        As in :func:`json.dumps`.

    Returns
    -------
    str
        JSON without ``NaN``/``Infinity`` tokens.

    Raises
    ------
    TypeError
        ``obj`` holds something JSON cannot encode.
    """
    return json.dumps(
        jsonable(obj), indent=indent, sort_keys=sort_keys, separators=separators, allow_nan=False
    )


def write_json(path: str | Path, obj: Any, *, indent: int = 1) -> Path:
    """Write ``dumps(obj, indent=indent)`` and a newline to ``path`` atomically.

    Parameters
    ----------
    path
        The file to write (through a temporary file and a rename, see
        :func:`servoforge.models.paramset.atomic_write_text`).
    obj
        What :func:`jsonable` accepts.
    indent
        Indentation of the JSON text.

    Returns
    -------
    Path
        The written path.

    Raises
    ------
    TypeError
        ``obj`` holds something JSON cannot encode (nothing is written).
    InputError
        The file cannot be written (the message names it).
    """
    from .paramset import atomic_write_text  # paramset imports outdir, which imports this

    text = dumps(obj, indent=indent) + "\n"
    return atomic_write_text(path, text)
