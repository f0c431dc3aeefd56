"""Make CasADi's generated C true single precision (or leave it double), provably.

CasADi 3.8 with ``casadi_real = float`` still prints every constant as a double literal
(``5.0000000000000000e-01``) and calls the double math functions (``fabs``, ``fmax``,
``sin``, ...). Each of those promotes the float operands to double and converts back: slower
on a single-precision FPU (the Cortex-M4F has no double unit: every such operation becomes a
soft-float library call) and flagged by ``-Wdouble-promotion -Wfloat-conversion``.

:func:`float_clean` rewrites the generated text:

* floating literals get the ``f`` suffix (the compiler then rounds the printed 17-digit
  decimal to the nearest float, which is what the double-to-float conversion did at run time);
* calls of C99 ``<math.h>`` functions become their ``f`` variants (``fabs`` -> ``fabsf``);

and nothing else: integer literals (sparsity patterns, indices) and identifiers that merely
contain a math name (``casadi_fabs``) are untouched. :func:`promotion_free_flags` are the
warnings that prove the result (the tests compile with them and ``-Werror``).
"""

from __future__ import annotations

import re

__all__ = [
    "MATH_FUNCTIONS",
    "FLOAT_CHECK_FLAGS",
    "float_clean",
    "explicit_truth",
    "double_literals",
]

#: C99 <math.h> functions with an ``f`` variant that CasADi's code generator may emit.
MATH_FUNCTIONS: tuple[str, ...] = (
    "fabs",
    "fmax",
    "fmin",
    "sqrt",
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "tanh",
    "asinh",
    "acosh",
    "atanh",
    "exp",
    "expm1",
    "log",
    "log1p",
    "log10",
    "pow",
    "floor",
    "ceil",
    "fmod",
    "remainder",
    "erf",
    "erfc",
    "round",
    "copysign",
    "hypot",
    "cbrt",
    "trunc",
)

#: Warnings under which a single-precision build must compile cleanly (with -Werror).
FLOAT_CHECK_FLAGS: tuple[str, ...] = ("-Wdouble-promotion", "-Wfloat-conversion")

# a decimal floating literal without suffix: 1.5, 1., .5, 1e-3, 1.5e+2 (not part of a name)
_FLOAT_LIT = re.compile(r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_MATH_CALL = re.compile(r"(?<![\w.])(" + "|".join(MATH_FUNCTIONS) + r")(\s*\()")
# CasADi's SX code uses reals as truth values: (a?b:0), (!a), (a||b), (a&&b)
_OPND = r"([A-Za-z_]\w*(?:\[\d+\])?)"
_TERNARY = re.compile(r"\(" + _OPND + r"\?")
_NOT = re.compile(r"\(!" + _OPND + r"\)")
_LOGIC = re.compile(r"\(" + _OPND + r"(\|\||&&)" + _OPND + r"\)")


def _code_and_other(text: str):
    """Split C text into (is_code, chunk) pieces: comments and string/char literals are
    'other' and never rewritten."""
    pat = re.compile(r'//[^\n]*|/\*.*?\*/|"(?:\\.|[^"\\])*"|\'(?:\\.|[^\'\\])*\'', re.S)
    pos = 0
    for m in pat.finditer(text):
        if m.start() > pos:
            yield True, text[pos : m.start()]
        yield False, m.group(0)
        pos = m.end()
    if pos < len(text):
        yield True, text[pos:]


def float_clean(c_text: str) -> str:
    """Return ``c_text`` with float literals suffixed ``f`` and math calls in their float form.

    Apply it to code generated with ``casadi_real = float`` (CasADi's option); comments and
    string literals are left as they are.
    """
    out = []
    for is_code, chunk in _code_and_other(c_text):
        if is_code:
            chunk = _FLOAT_LIT.sub(lambda m: m.group(1) + "f", chunk)
            chunk = _MATH_CALL.sub(lambda m: m.group(1) + "f" + m.group(2), chunk)
        out.append(chunk)
    return "".join(out)


def explicit_truth(c_text: str) -> str:
    """Write CasADi's real-valued truth tests as comparisons: ``(a?b:0)`` -> ``(a!=0?b:0)``,
    ``(!a)`` -> ``(a==0)``, ``(a||b)`` -> ``(a!=0||b!=0)``.

    The same C semantics (a real is true when it compares unequal to zero; NaN is true), but
    without clang's ``-Wfloat-conversion`` warning for a real converted to ``_Bool``.
    """
    out = []
    for is_code, chunk in _code_and_other(c_text):
        if is_code:
            chunk = _TERNARY.sub(lambda m: f"({m.group(1)}!=0?", chunk)
            chunk = _NOT.sub(lambda m: f"({m.group(1)}==0)", chunk)
            chunk = _LOGIC.sub(lambda m: f"({m.group(1)}!=0{m.group(2)}{m.group(3)}!=0)", chunk)
        out.append(chunk)
    return "".join(out)


def double_literals(c_text: str) -> list[str]:
    """Floating literals without a suffix left in the code (comments/strings excluded)."""
    found = []
    for is_code, chunk in _code_and_other(c_text):
        if is_code:
            found += [m.group(1) for m in _FLOAT_LIT.finditer(chunk)]
    return found
