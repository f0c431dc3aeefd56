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
* ``expf`` becomes :data:`EXPF_SOURCE`'s ``fc_expf`` (defined in the file, static inline),
  ``sinf``/``cosf`` :data:`SINCOSF_SOURCE`'s ``fc_sinf``/``fc_cosf`` (~93 cycles each
  with newlib, 4 per tick of the 2-link MFC);
  and CasADi's ``casadi_fmax``/``casadi_fmin`` helpers compare instead of calling
  ``fmaxf``/``fminf``: on the Cortex-M4F newlib's ``expf`` is fdlibm's behind an ``errno``
  wrapper (~65 cycles, 8 calls per tick with the LuGre compensation) and ``fmaxf``/``fminf``
  are library calls (~15 cycles each);

and nothing else: integer literals (sparsity patterns, indices) and identifiers that merely
contain a math name (``casadi_fabs``) are untouched. :func:`promotion_free_flags` are the
warnings that prove the result (the tests compile with them and ``-Werror``).
"""

from __future__ import annotations

import re
from collections.abc import Collection

__all__ = [
    "MATH_FUNCTIONS",
    "FLOAT_CHECK_FLAGS",
    "EXPF_SOURCE",
    "SINCOSF_SOURCE",
    "float_clean",
    "explicit_truth",
    "double_literals",
    "finite_guard",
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

#: ``expf`` without ``errno``: ``x = k ln2 + r`` (Cody-Waite, ``ln2`` in two parts, the
#: first exact in 16 bits so ``k * ln2_hi`` is exact for ``|k| <= 150``; ``k`` rounded by
#: adding ``1.5 * 2^23``), ``|r| <= ln2/2``, ``exp(r)`` by a degree-6 polynomial fitted for
#: relative error (7.6e-9 on the interval, below the float rounding), times ``2^k`` built in
#: the exponent bits (two factors near the ends of the range, so subnormal results and
#: ``k = 128`` are exact scalings). ``NaN -> NaN``, ``x > 88.7228`` -> ``+Inf``,
#: ``x < -103.98`` -> ``+0``, as C99's expf; within 1.2 ulp (tested against double).
EXPF_SOURCE = """
/* expf without errno (servoforge.codegen.floatclean.EXPF_SOURCE) */
static float fc_expf_all(float x)
{
  union { float f; unsigned int u; } t, s;
  float kf, r, p;
  int k;
  if (!(x > -103.97283935546875f && x < 88.72283935546875f)) {
    if (x != x) return x + x;
    return x > 0.0f ? HUGE_VALF : 0.0f;
  }
  /* k = round(x / ln2): 1.5 * 2^23 added, k is in the low mantissa bits */
  t.f = x * 1.44269502162933349609375f + 12582912.0f;
  kf = t.f - 12582912.0f;
  k = (int)(t.u & 0x7fffffu) - 0x400000;
  r = (x - kf * 0.693145751953125f) - kf * 1.428606765330187045e-06f;
  p = 1.0f + r * (1.0f + r * (4.999998510e-01f + r * (1.666649133e-01f + r * (4.167012498e-02f
      + r * (8.370241150e-03f + r * 1.371720224e-03f)))));
  if (k > 126) {
    s.u = 253u << 23;
    p *= s.f;
    k -= 126;
  } else if (k < -125) {
    s.u = 2u << 23;
    p *= s.f;
    k += 125;
  }
  s.u = (unsigned int)(k + 127) << 23;
  return p * s.f;
}
/* -87 < x <= 0 (the compensation's exps: exp(-a Ts), exp(-(v/v_s)^2), exp(-(z/k3)^2)):
 * -126 <= k <= 0, so 2^k is a normal float and needs no range branches; the same arithmetic
 * as fc_expf_all otherwise (the same result). Elsewhere fc_expf_all. */
static inline float fc_expf(float x)
{
  union { float f; unsigned int u; } t, s;
  float kf, r, p;
  if (!(x > -87.0f && x <= 0.0f)) return fc_expf_all(x);
  t.f = x * 1.44269502162933349609375f + 12582912.0f;
  kf = t.f - 12582912.0f;
  r = (x - kf * 0.693145751953125f) - kf * 1.428606765330187045e-06f;
  p = 1.0f + r * (1.0f + r * (4.999998510e-01f + r * (1.666649133e-01f + r * (4.167012498e-02f
      + r * (8.370241150e-03f + r * 1.371720224e-03f)))));
  s.u = ((t.u & 0x7fffffu) - 0x400000u + 127u) << 23;
  return p * s.f;
}
"""

#: ``sinf``/``cosf`` without ``errno``, one reduction for both: ``x = k pi/2 + r`` (Cody-Waite,
#: ``pi/2`` in three parts of 13 significant bits, so ``k * P1`` and ``k * P2`` are exact for
#: ``|k| < 2^11``; ``k`` rounded by adding ``1.5 * 2^23``), ``|r| <= pi/4``, then
#: ``sin r = r + r^3 (s1 + s2 r^2 + s3 r^4)`` and ``cos r = 1 - r^2/2 + r^4 (c1 + c2 r^2 + c3
#: r^4)`` (fitted for minimax relative error on ``[0, pi/4]``: 4e-9 and 1.2e-10, below the
#: float rounding) and the quadrant ``k mod 4`` picks and signs one of them (``cos x = sin(x +
#: pi/2)``: one quadrant on). Both computed in each, branch-free: with ``sin(q)`` and
#: ``cos(q)`` of the same angle (the arm's trig), the compiler shares everything but the last
#: pick (~25 instead of ~190 Cortex-M4F cycles for the pair). ``|x| >= 1024`` (and NaN, Inf):
#: newlib's ``sinf``/``cosf``. Within 1.6 ulp of double sin/cos where ``|sin|, |cos| >=
#: 2^-10``, within that plus ``2^-24 |x|`` everywhere (tested); ``sin(-0)`` is ``+0`` (C99:
#: ``-0``, the same value).
SINCOSF_SOURCE = """
/* sinf/cosf without errno, one reduction for both (servoforge.codegen.floatclean.SINCOSF_SOURCE) */
static inline float fc_trigf(float x, unsigned int quarter)
{
  union { float f; unsigned int u; } t, vs, vc;
  float k, r, z;
  unsigned int q, m;
  /* k = round(x * 2/pi): 1.5 * 2^23 added, k is in the low mantissa bits (mod 4 too) */
  t.f = x * 6.366197466850280762e-01f + 12582912.0f;
  k = t.f - 12582912.0f;
  r = ((x - k * 1.570556640625f) - k * 2.396702766418457031e-04f) - k * 1.589325471229585685e-08f;
  z = r * r;
  vs.f = r + r * z * (-1.666665375232696533e-01f + z * (8.332141675055027008e-03f
         + z * -1.951320591615512967e-04f));
  vc.f = (1.0f - 0.5f * z) + z * z * (4.166664555668830872e-02f
         + z * (-1.388731645420193672e-03f + z * 2.443313860567286611e-05f));
  /* quadrant: odd picks the cos polynomial, 2 and 3 negate; integer selects, no branch */
  q = t.u + quarter;
  m = 0u - (q & 1u);
  vs.u = ((vs.u & ~m) | (vc.u & m)) ^ ((q & 2u) << 30);
  if (!(x > -1024.0f && x < 1024.0f)) return quarter ? cosf(x) : sinf(x);
  return vs.f;
}
"""
_TRIGF_WRAPPERS = {
    "sin": "static inline float fc_sinf(float x) { return fc_trigf(x, 0u); }\n",
    "cos": "static inline float fc_cosf(float x) { return fc_trigf(x, 1u); }\n",
}
SINCOSF_SOURCE += "".join(_TRIGF_WRAPPERS.values())

_EXPF_CALL = re.compile(r"(?<![\w.])expf(\s*\()")
_SINCOSF_CORE = SINCOSF_SOURCE[: SINCOSF_SOURCE.index("static inline float fc_sinf")]
_TRIGF_CALL = re.compile(r"(?<![\w.])(sin|cos)f(\s*\()")
_FMAX_BODY = re.compile(r"return fmaxf\(x, y\);")
_FMIN_BODY = re.compile(r"return fminf\(x, y\);")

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
    """Split C text into (is_code, chunk) pieces.

    Comments and string/char literals are 'other' and never rewritten.
    """
    pat = re.compile(r'//[^\n]*|/\*.*?\*/|"(?:\\.|[^"\\])*"|\'(?:\\.|[^\'\\])*\'', re.S)
    pos = 0
    for m in pat.finditer(text):
        if m.start() > pos:
            yield True, text[pos : m.start()]
        yield False, m.group(0)
        pos = m.end()
    if pos < len(text):
        yield True, text[pos:]


def _fast_trig(text: str, names: Collection[str] | None) -> tuple[str, set[str]]:
    """Replace ``sinf``/``cosf`` by the fast ``fc_sinf``/``fc_cosf`` in some SX functions.

    ``names``: the SX functions to rewrite (CasADi's ``casadi_fN``; None: everywhere). Return
    the text and which of sin/cos were rewritten.
    """
    used: set[str] = set()

    def sub(region: str) -> str:
        parts = []
        for is_code, chunk in _code_and_other(region):
            if is_code:
                used.update(m.group(1) for m in _TRIGF_CALL.finditer(chunk))
                chunk = _TRIGF_CALL.sub(lambda m: f"fc_{m.group(1)}f" + m.group(2), chunk)
            parts.append(chunk)
        return "".join(parts)

    if names is None:
        return sub(text), used
    out, pos = [], 0
    for m in _FUNC_START.finditer(text):
        if m.group(1) not in names:
            continue
        end = text.find("\n}\n", m.end())
        out += [text[pos : m.end()], sub(text[m.end() : end])]
        pos = end
    out.append(text[pos:])
    return "".join(out), used


def float_clean(c_text: str, fast_trig_in: Collection[str] | None = None) -> str:
    """Return ``c_text`` with float literals suffixed ``f`` and math calls in their float form.

    Apply it to code generated with ``casadi_real = float`` (CasADi's option); comments and
    string literals are left as they are. ``fast_trig_in``: the SX functions (``casadi_fN``)
    whose ``sinf``/``cosf`` become ``fc_sinf``/``fc_cosf`` (inlined at each call: ~200 bytes
    of code each, so only where the speed counts); None: all.
    """
    out = []
    uses_exp = False
    for is_code, chunk in _code_and_other(c_text):
        if is_code:
            chunk = _FLOAT_LIT.sub(lambda m: m.group(1) + "f", chunk)
            chunk = _MATH_CALL.sub(lambda m: m.group(1) + "f" + m.group(2), chunk)
            chunk, n = _EXPF_CALL.subn(lambda m: "fc_expf" + m.group(1), chunk)
            uses_exp = uses_exp or n > 0
            # CasADi's helpers: NaN-aware like C99's fmaxf/fminf (the non-NaN operand)
            chunk = _FMAX_BODY.sub("return (y != y || x > y) ? x : y;", chunk)
            chunk = _FMIN_BODY.sub("return (y != y || x < y) ? x : y;", chunk)
        out.append(chunk)
    text = "".join(out)
    text, trig = _fast_trig(text, fast_trig_in)
    src = EXPF_SOURCE if uses_exp else ""
    if trig:  # only the wrappers called (an unused static function is a clang warning)
        src += _SINCOSF_CORE + "".join(_TRIGF_WRAPPERS[k] for k in ("sin", "cos") if k in trig)
    if src:
        m = re.search(r"^#include <math.h>\n", text, re.M)
        if m is None:
            raise ValueError("float_clean: code calls exp/sin/cos but does not include <math.h>")
        text = text[: m.end()] + src + text[m.end() :]
    return text


def explicit_truth(c_text: str) -> str:
    """Write CasADi's real-valued truth tests as comparisons with zero.

    ``(a?b:0)`` -> ``(a!=0?b:0)``, ``(!a)`` -> ``(a==0)``, ``(a||b)`` -> ``(a!=0||b!=0)``.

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


_FUNC_START = re.compile(
    r"^static int (casadi_f\d+)\(const casadi_real\*\* arg, casadi_real\*\* res, "
    r"casadi_int\* iw, casadi_real\* w, int mem\) \{\n",
    re.M,
)
_OUT_STORE = re.compile(r"^(  if \(res\[(\d+)\]!=0\) res\[\2\]\[(\d+)\]=(a\d+);)$", re.M)


def finite_guard(c_text: str) -> str:
    """Make every SX function of CasADi's C return 1 on a non-finite output.

    It returns 1 when one of its outputs is not finite (0 otherwise, as before).

    Each stored output ``a`` is added to a running sum while it is still in a register (one
    add per output: the API layer's separate pass over the outputs was ~540 of ~4700 cycles
    of the Cortex-M4F tick, ``a - a`` per output ~160 of ~3800). A sum of finite values is
    never NaN, and a NaN or +-Inf output makes the sum NaN or +-Inf (IEEE arithmetic, no
    ``-ffast-math``): a finite sum proves every output finite. A non-finite sum (a
    non-finite output, or finite outputs near the overflow threshold whose sum overflows)
    takes the exact path: the stored outputs are read back and ``r - r`` summed (0 for a
    finite ``r``, NaN otherwise). The caller already treats a nonzero return as a failure;
    the outputs are written as before.
    """
    out = []
    pos = 0
    for m in _FUNC_START.finditer(c_text):
        end = c_text.find("\n  return 0;\n}\n", m.end())
        if end < 0:
            raise ValueError(f"finite_guard: no 'return 0;' closing {m.group(1)}")
        body = c_text[m.end() : end]
        stores = [(o.group(2), o.group(3)) for o in _OUT_STORE.finditer(body)]
        body = _OUT_STORE.sub(lambda o: f"{o.group(1)}\n  fc_fin+={o.group(4)};", body)
        out.append(c_text[pos : m.end()])
        if stores:
            recheck = "".join(
                f"\n    if (res[{k}]!=0) fc_fin+=(res[{k}][{j}]-res[{k}][{j}]);" for k, j in stores
            )
            out.append("  casadi_real fc_fin=0;\n" + body)
            out.append(
                "\n  if (fc_fin-fc_fin!=0) {\n    fc_fin=0;"
                + recheck
                + "\n    return (fc_fin==0) ? 0 : 1;\n  }\n  return 0;\n}\n"
            )
        else:
            out.append(body + "\n  return 0;\n}\n")
        pos = end + len("\n  return 0;\n}\n")
    out.append(c_text[pos:])
    return "".join(out)
