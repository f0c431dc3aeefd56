"""servoforge.codegen: controller in, C out, and what builds and verifies that C.

- :mod:`.build`: generate/compile/load/verify any CasADi Functions (generic helper).
- :mod:`.floatclean`: true single precision from CasADi's output (literals, float libm).
- :mod:`.library`: the servo-rate controller library (CasADi kernels + the C API layer of
  ``c_templates/ctrl.c.in``: init/reset/step, 2 ms point protocol, underrun, safety).
- :mod:`.templating`: ``render(name, **values)``, the one renderer of ``c_templates/``.
- :mod:`.sil`: ctypes binding, the library's Python twin, the closed loop with the plant.
- :mod:`.verify`: MFC design -> library, SIL on the Sec. 3.5 cases.
- :mod:`.nlink_verify`: the same verification gate for a robot file's n-axis kernels.
- :mod:`.bench`: ns per step, callgrind, Cortex-M4F qemu count and cycle model.
- :mod:`.firmware`: the Cortex-M4 firmware kit (startup, linker script, board files);
  :mod:`.pil`: the processor-in-the-loop run under qemu-system-arm (``--pil``).
- :mod:`.package`: what ``servoforge codegen`` writes (C, README, Makefile, CMake, report).
- :mod:`.nlink_library`: the same library for the n-axis MFC of a robot file
  (:func:`robot_library`, its SIL through the C API :func:`library_sil`, ``codegen --robot``).
- :mod:`.generate`: :func:`generate_package`, the whole ``servoforge codegen`` (design, build,
  verify, gate, write the package folder) as one function for scripts.

The public names below are re-exported lazily (PEP 562): ``import servoforge.codegen`` imports
no submodule; a name's submodule is imported on first use. (``verify`` is the submodule
:mod:`.verify`; the generic build helper's ``verify`` function is ``build.verify``.)
"""

from ..models._lazy import lazy_exports

_NAMES = {
    "GeneratedPackage": "generate",
    "generate_package": "generate",
    "load_friction": "generate",
    "check_drive": "generate",
    "gate_package": "generate",
    "PackageResult": "package",
    "build_package": "package",
    "Gate": "verify",
    "evaluate_gate": "verify",
    "mark_package": "verify",
    "robustness": "verify",
    "sil_case": "verify",
    "verify_params": "verify",
    "robot_gate": "nlink_verify",
    "robot_robustness": "nlink_verify",
    "CodegenError": "build",
    "build_shared": "build",
    "compile_c": "build",
    "generate_c": "build",
    "GeneratedLibrary": "library",
    "LibraryConfig": "library",
    "compile_library": "library",
    "generate_library": "library",
    "CLibrary": "sil",
    "ReferenceController": "sil",
    "closed_loop": "sil",
    "render": "templating",
    "robot_library": "nlink_library",
    "library_sil": "nlink_library",
}
_SUBMODULES = (
    "bench",
    "build",
    "firmware",
    "floatclean",
    "fuzz",
    "generate",
    "library",
    "nlink_library",
    "package",
    "pil",
    "sil",
    "templating",
    "verify",
)

__all__, __getattr__, __dir__ = lazy_exports(__name__, _NAMES, _SUBMODULES)
