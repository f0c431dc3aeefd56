"""Fuzzing the generated controller API under AddressSanitizer + UndefinedBehaviorSanitizer.

The harness (template ``c_templates/fuzz_main.c.in``) drives ``init``/``reset``/``step`` with
decoded byte sequences (arbitrary int32 encoder and command counts, wraps, jumps of 2^31,
underruns, overruns, NaN/Inf written into the state, uninitialised structs) and checks the
API's promises after every step (see the template's comment). Two builds:

* :func:`build_random_driver`: a seeded random-sequence driver (``main(steps, seed)``), any
  C compiler with the sanitizers (gcc or clang); deterministic, used by the CI test
  (10^5 steps) and ``benchmarks/fuzz_codegen.py`` (10^7);
* :func:`build_libfuzzer`: the same operations decoded from libFuzzer's input, where clang has
  ``-fsanitize=fuzzer`` (coverage-guided; a run is a number of inputs, not of steps).
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

from .library import GeneratedLibrary, compile_library, find_compiler, servoforge_version
from .templating import render

__all__ = [
    "SANITIZE_FLAGS",
    "FuzzResult",
    "write_harness",
    "build_random_driver",
    "build_libfuzzer",
    "libfuzzer_available",
    "run_random",
    "run_libfuzzer",
]

#: Sanitizers for every file of the fuzz build: any report aborts (exit status != 0).
SANITIZE_FLAGS: tuple[str, ...] = (
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=all",
    "-fno-omit-frame-pointer",
    "-g",
)


@dataclass(frozen=True)
class FuzzResult:
    """One fuzz run: steps done, findings (property violations or sanitizer reports)."""

    steps: int
    findings: int
    counters: dict
    returncode: int
    output: str

    @property
    def clean(self) -> bool:
        """Whether the run exited 0 with no sanitizer finding."""
        return self.returncode == 0 and self.findings == 0


def write_harness(lib: GeneratedLibrary, directory: str | Path) -> Path:
    """Render the harness for ``lib`` into ``directory``; return its path."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    p = d / f"{lib.config.prefix}_fuzz_main.c"
    text = render("fuzz_main.c.in", prefix=lib.config.prefix, version=servoforge_version())
    p.write_text(text, encoding="utf-8")
    return p


def _compiler(prefer: str | None) -> str:
    for cc in ([prefer] if prefer else []) + ["clang", "gcc"]:
        if cc and find_compiler(cc):
            return cc
    raise RuntimeError("no C compiler (clang or gcc) for the fuzz build")


def build_random_driver(
    lib: GeneratedLibrary, workdir: str | Path, *, compiler: str | None = None
) -> Path:
    """Build the seeded random-sequence driver with ASan + UBSan (strict warnings as errors)."""
    w = Path(workdir)
    src = write_harness(lib, w)
    return compile_library(
        lib, w / "fuzz_random", compiler=_compiler(compiler), kind="exe", opt=("-O1",),
        extra=SANITIZE_FLAGS, extra_sources=[src],
    )  # fmt: skip


def libfuzzer_available() -> bool:
    """Whether clang can build and link a ``-fsanitize=fuzzer`` program here."""
    import tempfile

    if not find_compiler("clang"):
        return False
    with tempfile.TemporaryDirectory() as t:
        c = Path(t) / "f.c"
        c.write_text("#include <stddef.h>\n#include <stdint.h>\nint LLVMFuzzerTestOneInput("
                     "const uint8_t *d, size_t n);\nint LLVMFuzzerTestOneInput(const uint8_t "
                     "*d, size_t n) { (void)d; (void)n; return 0; }\n")  # fmt: skip
        r = subprocess.run(["clang", "-fsanitize=fuzzer", str(c), "-o", str(Path(t) / "f")],
                           capture_output=True)  # fmt: skip
        return r.returncode == 0


def build_libfuzzer(lib: GeneratedLibrary, workdir: str | Path) -> Path:
    """Build the libFuzzer target (clang ``-fsanitize=fuzzer`` + ASan + UBSan)."""
    w = Path(workdir)
    src = write_harness(lib, w)
    return compile_library(
        lib, w / "fuzz_libfuzzer", compiler="clang", kind="exe", opt=("-O1",),
        extra=(*SANITIZE_FLAGS, "-fsanitize=fuzzer", "-DSF_LIBFUZZER"), extra_sources=[src],
    )  # fmt: skip


def _counters(text: str) -> dict:
    m = re.search(r"^steps .*$", text, flags=re.M)
    if m is None:
        return {}
    words = m.group(0).split()
    return {k: int(v) for k, v in zip(words[::2], words[1::2], strict=True)}


def run_random(exe: str | Path, steps: int, seed: int = 1, timeout: float = 3600) -> FuzzResult:
    """Run the random-sequence driver for ``steps`` steps from ``seed``."""
    r = subprocess.run([str(exe), str(steps), str(seed)], capture_output=True, text=True,
                       timeout=timeout)  # fmt: skip
    c = _counters(r.stdout)
    out = r.stdout + r.stderr
    findings = c.get("findings", 1 if r.returncode else 0)
    if r.returncode != 0 and findings == 0:
        findings = 1  # a sanitizer abort: the report is in the output
    return FuzzResult(c.get("steps", 0), findings, c, r.returncode, out)


def run_libfuzzer(exe: str | Path, runs: int, seed: int = 1, workdir=None) -> FuzzResult:
    """Run ``exe`` on ``runs`` libFuzzer inputs (``-runs``, ``-seed``; up to 4 kB: ~1000 steps)."""
    cmd = [str(exe), f"-runs={runs}", f"-seed={seed}", "-max_len=4096"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=workdir)
    out = r.stdout + r.stderr
    return FuzzResult(runs, 0 if r.returncode == 0 else 1, {"runs": runs}, r.returncode, out)
