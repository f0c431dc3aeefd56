"""servoforge.codegen: controller in, C out, and what builds and verifies that C.

- :mod:`.build`: generate/compile/load/verify any CasADi Functions (generic helper).
- :mod:`.floatclean`: true single precision from CasADi's output (literals, float libm).
- :mod:`.library`: the servo-rate controller library (CasADi kernels + the C API layer of
  ``c_templates/ctrl.c.in``: init/reset/step, 2 ms point protocol, underrun, safety).
- :mod:`.templating`: ``render(name, **values)``, the one renderer of ``c_templates/``.
- :mod:`.sil`: ctypes binding, the library's Python twin, the closed loop with the plant.
- :mod:`.verify`: MFC design -> library, SIL on the Sec. 3.5 cases.
- :mod:`.bench`: ns per step, callgrind, Cortex-M4F qemu count and cycle model.
- :mod:`.package`: what ``servoforge codegen`` writes (C, README, Makefile, CMake, report).
"""
