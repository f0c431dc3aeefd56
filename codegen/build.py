"""Generate, compile and call C code for CasADi Functions, and check it against Python.

A small generic helper, independent of what the Functions compute (the interpolator today, the
whole servo-rate controller later)::

    lib = build_shared([f, g], "ctrl", tmp_dir)        # C + header, gcc, ctypes
    y = lib["f"](x, u)                                  # numpy in, numpy out (dense)
    report = verify(lib, f, [(x, u), ...])              # max abs/rel difference to f(x, u)

or, without ctypes, ``build_executable`` plus :func:`run_executable` (CasADi's generated
``main``: input nonzeros on stdin, output nonzeros on stdout).

Compiler flags
--------------
:data:`STRICT_FLAGS` is ``-std=c99 -Wall -Wextra -Werror -pedantic -O2`` plus
``-Wno-unused-parameter``: every generated Function has CasADi's fixed C signature
``f(arg, res, iw, w, mem)`` (and ``f_release(int mem)``, ``main_f(argc, argv)``), and a Function
that needs no integer work, no real work or no memory leaves those parameters unused. That is
the only warning CasADi 3.8's code triggers under these flags; nothing else is silenced.
Shared libraries add ``-fPIC -shared``; ``-lm`` links ``fmax``/``fabs``/``sqrt``.

Precision: ``real="float"`` generates ``casadi_real = float`` (single precision, as on a
servo DSP without double); inputs and outputs then go through ``ctypes.c_float``.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = [
    "STRICT_FLAGS",
    "CodegenError",
    "generate_c",
    "compile_c",
    "build_shared",
    "build_executable",
    "CompiledLibrary",
    "CompiledFunction",
    "run_executable",
    "VerifyReport",
    "verify",
]

STRICT_FLAGS: tuple[str, ...] = (
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-O2",
    "-Wno-unused-parameter",  # CasADi's fixed signature f(arg, res, iw, w, mem); see above
)


class CodegenError(RuntimeError):
    """gcc failed (its full output is the message) or the library does not match."""


_REAL = {"double": ctypes.c_double, "float": ctypes.c_float}


def generate_c(
    functions: Sequence[ca.Function],
    name: str,
    directory: str | Path,
    *,
    real: str = "double",
    main: bool = False,
) -> Path:
    """Write ``name.c`` and ``name.h`` for ``functions`` into ``directory``; return the .c path.

    ``real`` is ``"double"`` or ``"float"``; ``main=True`` adds CasADi's command-line ``main``.

    Parameters
    ----------
    functions
        CasADi Functions with unique names.
    name
        Base name of the files.
    directory
        Where they are written (created if needed).
    real
        ``"double"`` or ``"float"``.
    main
        Add CasADi's command-line ``main``.

    Returns
    -------
    Path
        The ``.c`` file.
    """
    if real not in _REAL:
        raise ValueError(f"real must be 'double' or 'float', got {real!r}")
    if not functions:
        raise ValueError("no functions to generate")
    names = [f.name() for f in functions]
    if len(set(names)) != len(names):
        raise ValueError(f"function names must be unique, got {names}")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    opts = {"with_header": True, "main": bool(main), "casadi_real": real}
    gen = ca.CodeGenerator(f"{name}.c", opts)
    for f in functions:
        gen.add(f)
    gen.generate(str(d) + "/")
    return d / f"{name}.c"


def _gcc() -> str:
    gcc = shutil.which("gcc")
    if gcc is None:
        raise CodegenError("gcc not found on PATH")
    return gcc


def compile_c(
    c_file: str | Path,
    output: str | Path,
    *,
    kind: str = "shared",
    flags: Sequence[str] = STRICT_FLAGS,
    extra: Sequence[str] = (),
) -> Path:
    """Compile ``c_file`` with gcc under strict warnings.

    A shared library (``kind="shared"``) or an executable (``kind="exe"``); any warning or
    error raises :class:`CodegenError` with gcc's output.

    Parameters
    ----------
    c_file
        The C source.
    output
        The file to write.
    kind
        ``"shared"`` or ``"exe"``.
    flags
        Compiler flags (default :data:`STRICT_FLAGS`).
    extra
        Flags added after ``flags``.

    Returns
    -------
    Path
        ``output``.

    Raises
    ------
    CodegenError
        On any gcc warning or error.
    """
    if kind not in ("shared", "exe"):
        raise ValueError("kind must be 'shared' or 'exe'")
    out = Path(output)
    cmd = [_gcc(), *flags, *extra]
    if kind == "shared":
        cmd += ["-fPIC", "-shared"]
    cmd += [str(c_file), "-o", str(out), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr.strip():
        raise CodegenError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    return out


@dataclass
class CompiledFunction:
    """A generated Function in a loaded library, called like the CasADi Function with numpy.

    Inputs are converted to the Function's sparsity (dense inputs: column-major); outputs are
    returned as dense numpy arrays of the output shapes.
    """

    lib: ctypes.CDLL
    function: ca.Function
    real: str = "double"
    lib_name: str = ""
    _sizes: tuple[int, int, int, int] = field(init=False)

    def __post_init__(self) -> None:
        nm = self.function.name()
        ll = ctypes.c_longlong
        isz = ctypes.sizeof(ll)
        if self.lib_name:  # the generated size queries guard the ctypes types used below
            for what, size in (("int", isz), ("real", ctypes.sizeof(_REAL[self.real]))):
                q = getattr(self.lib, f"{self.lib_name}_casadi_{what}_size")
                q.restype = ctypes.c_int
                if q() != size:
                    raise CodegenError(f"casadi_{what} of the library has {q()} bytes, not {size}")
        sz = [ll(0) for _ in range(4)]
        work = getattr(self.lib, f"{nm}_work")
        work.restype = ctypes.c_int
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise CodegenError(f"{nm}_work failed")
        self._sizes = tuple(int(s.value) for s in sz)
        self._call = getattr(self.lib, nm)
        self._call.restype = ctypes.c_int
        self._checkout = getattr(self.lib, f"{nm}_checkout")
        self._checkout.restype = ctypes.c_int
        self._release = getattr(self.lib, f"{nm}_release")
        self._release.restype = None

    def __call__(self, *args) -> tuple[np.ndarray, ...]:
        """Evaluate the compiled function on numeric inputs; return its dense outputs."""
        f = self.function
        if len(args) != f.n_in():
            raise TypeError(f"{f.name()} takes {f.n_in()} inputs, got {len(args)}")
        R = _REAL[self.real]
        sz_arg, sz_res, sz_iw, sz_w = self._sizes
        in_bufs = []
        for k, a in enumerate(args):
            sp = f.sparsity_in(k)
            dm = ca.DM(np.asarray(a, dtype=float).reshape(sp.size(), order="F"))
            nz = np.array(ca.project(dm, sp).nonzeros(), dtype=float)
            in_bufs.append((R * max(1, nz.size))(*nz))
        out_bufs = [(R * max(1, f.nnz_out(k)))() for k in range(f.n_out())]
        arg = (ctypes.c_void_p * max(1, sz_arg))()
        res = (ctypes.c_void_p * max(1, sz_res))()
        for k, b in enumerate(in_bufs):
            arg[k] = ctypes.cast(b, ctypes.c_void_p)
        for k, b in enumerate(out_bufs):
            res[k] = ctypes.cast(b, ctypes.c_void_p)
        iw = (ctypes.c_longlong * max(1, sz_iw))()
        w = (R * max(1, sz_w))()
        mem = self._checkout()
        try:
            flag = self._call(arg, res, iw, w, ctypes.c_int(mem))
        finally:
            self._release(ctypes.c_int(mem))
        if flag != 0:
            raise CodegenError(f"{f.name()} returned {flag}")
        outs = []
        for k, b in enumerate(out_bufs):
            sp = f.sparsity_out(k)
            vals = np.array(b[: f.nnz_out(k)], dtype=float)
            outs.append(np.array(ca.DM(sp, vals)))
        return tuple(outs)


@dataclass
class CompiledLibrary:
    """A shared library of generated Functions: ``lib["name"](*inputs)``."""

    path: Path
    c_file: Path
    functions: dict[str, ca.Function]
    real: str = "double"

    def __post_init__(self) -> None:
        self._lib = ctypes.CDLL(str(self.path))
        self._wrapped = {
            nm: CompiledFunction(self._lib, f, self.real, self.c_file.stem)
            for nm, f in self.functions.items()
        }

    def __getitem__(self, name: str) -> CompiledFunction:
        return self._wrapped[name]


def build_shared(
    functions: Sequence[ca.Function],
    name: str,
    directory: str | Path,
    *,
    real: str = "double",
) -> CompiledLibrary:
    """Generate, compile and load a shared library of CasADi Functions.

    The C for ``functions`` is compiled with :data:`STRICT_FLAGS` into
    ``directory/lib<name>.so``.

    Parameters
    ----------
    functions
        CasADi Functions with unique names.
    name
        Base name of the C file and the library.
    directory
        Where the C files and the library are written (created if needed).
    real
        ``"double"`` or ``"float"``.

    Returns
    -------
    CompiledLibrary
        The loaded library; ``lib["name"](*inputs)`` evaluates a Function in C.
    """
    c_file = generate_c(functions, name, directory, real=real)
    so = compile_c(c_file, Path(directory) / f"lib{name}.so", kind="shared")
    return CompiledLibrary(so, c_file, {f.name(): f for f in functions}, real)


def build_executable(
    functions: Sequence[ca.Function], name: str, directory: str | Path, *, real: str = "double"
) -> Path:
    """Generate C with CasADi's ``main`` and compile an executable ``directory/name``."""
    c_file = generate_c(functions, name, directory, real=real, main=True)
    return compile_c(c_file, Path(directory) / name, kind="exe")


def run_executable(exe: str | Path, function: ca.Function, *args) -> tuple[np.ndarray, ...]:
    """Run ``exe FNAME`` with the inputs' nonzeros on stdin; parse the outputs' nonzeros."""
    f = function
    vals = []
    for k, a in enumerate(args):
        sp = f.sparsity_in(k)
        dm = ca.DM(np.asarray(a, dtype=float).reshape(sp.size(), order="F"))
        vals.extend(ca.project(dm, sp).nonzeros())
    text = " ".join(repr(float(v)) for v in vals)
    proc = subprocess.run(
        [str(exe), f.name()], input=text, capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise CodegenError(f"{exe} {f.name()} exited {proc.returncode}: {proc.stderr}")
    nums = np.array([float(s) for s in proc.stdout.split()])
    outs, pos = [], 0
    for k in range(f.n_out()):
        nnz = f.nnz_out(k)
        outs.append(np.array(ca.DM(f.sparsity_out(k), nums[pos : pos + nnz])))
        pos += nnz
    return tuple(outs)


@dataclass(frozen=True)
class VerifyReport:
    """Largest differences between the C and the Python evaluation over all cases/outputs."""

    max_abs: float
    max_rel: float
    cases: int


def verify(
    compiled: CompiledFunction | tuple[Path, ca.Function],
    function: ca.Function,
    cases: Sequence[Sequence],
) -> VerifyReport:
    """Evaluate ``function`` in Python and in C on every input tuple of ``cases``.

    ``compiled`` is a :class:`CompiledFunction` or ``(executable, function)``. Relative
    differences are taken against ``max(1, |python value|)``.
    """
    max_abs = max_rel = 0.0
    for args in cases:
        py = function(*[ca.DM(np.asarray(a, dtype=float)) for a in args])
        py = py if isinstance(py, tuple) else (py,)
        if isinstance(compiled, CompiledFunction):
            c_out = compiled(*args)
        else:
            c_out = run_executable(compiled[0], compiled[1], *args)
        for p, c in zip(py, c_out, strict=True):
            p = np.array(p)
            d = np.abs(p - c)
            max_abs = max(max_abs, float(np.max(d, initial=0.0)))
            max_rel = max(max_rel, float(np.max(d / np.maximum(1.0, np.abs(p)), initial=0.0)))
    return VerifyReport(max_abs, max_rel, len(cases))
