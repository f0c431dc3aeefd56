"""The per-sample step Functions of the fit compiled to C (and cached on disk), for speed.

The NLS residuals evaluate one SX Function per sample (the Radau sub-steps of a sample
period with their sensitivities, :mod:`.steps`) through ``mapaccum``/``map``. CasADi's SX
virtual machine interprets those Functions; compiled to C they evaluate about 6x faster
(``benchmarks/bench_identify.py`` prints the fit side by side). :func:`compiled` generates
the Function's C (CasADi's code generator), compiles it with the system C compiler
(``cc -O1 -fPIC -shared``; no fast-math: IEEE arithmetic in the SX's order, so the values are
those of the interpreter to round-off) and loads it with ``casadi.external``.

Cache: the shared library is kept under ``$SERVOFORGE_CACHE`` (default
``$XDG_CACHE_HOME/servoforge`` or ``~/.cache/servoforge``), ``nls-<sha256>.so`` named by the
hash of its C source, the flags and the CasADi version, and written atomically (compiled to a
temporary name, then renamed), so a second run, and every worker of a process pool, loads it
in milliseconds instead of compiling for seconds. Without a compiler, with an unwritable cache
or a failing compile, the interpreted Function is used (same values, slower); so also with
``SERVOFORGE_NLS_COMPILE=0`` or :func:`set_enabled` ``(False)``.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["compiled", "set_enabled", "enabled", "cache_dir"]

#: Compiler flags (optimization without changing IEEE semantics).
FLAGS = ("-O1", "-fPIC", "-shared")
_STATE = {"enabled": os.environ.get("SERVOFORGE_NLS_COMPILE", "1") != "0"}
_LOADED: dict[str, ca.Function] = {}


def set_enabled(on: bool) -> None:
    """Use compiled step Functions (True, default) or the SX interpreter (False)."""
    _STATE["enabled"] = bool(on)


def enabled() -> bool:
    """Whether newly built residual Functions use compiled steps."""
    return _STATE["enabled"]


def cache_dir() -> Path:
    """Where compiled step Functions are kept (see the module docstring)."""
    env = os.environ.get("SERVOFORGE_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "servoforge"


def _compiler() -> str | None:
    return shutil.which("cc") or shutil.which("gcc")


def compiled(f: ca.Function) -> ca.Function:
    """Return ``f`` compiled to C and loaded (cached; see the module docstring).

    ``f`` itself is returned when compilation is disabled or not possible.
    """
    if not _STATE["enabled"]:
        return f
    cc = _compiler()
    if cc is None:
        return f
    name = f.name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(name, {"with_header": False})
        cg.add(f)
        src = Path(cg.generate(tmp + os.sep))
        text = src.read_bytes()
        key = hashlib.sha256(text + " ".join(FLAGS).encode() + ca.__version__.encode()).hexdigest()[
            :24
        ]
        if key in _LOADED:
            return _LOADED[key]
        so = cache_dir() / f"nls-{key}.so"
        if not so.exists():
            try:
                so.parent.mkdir(parents=True, exist_ok=True)
                part = Path(tempfile.mkstemp(dir=so.parent, suffix=".so.part")[1])
                try:
                    subprocess.run(
                        [cc, *FLAGS, str(src), "-o", str(part), "-lm"],
                        check=True,
                        capture_output=True,
                    )
                    os.replace(part, so)
                finally:
                    with contextlib.suppress(FileNotFoundError):
                        part.unlink()
            except (OSError, subprocess.CalledProcessError):
                return f  # no cache or no compile: the interpreter gives the same values
    try:
        out = ca.external(name, str(so))
    except RuntimeError:
        return f
    _LOADED[key] = out
    return out
