"""A readable printer for CasADi SX expressions (plain text and LaTeX).

CasADi prints its expression graph as it is stored: nested binary operations with shared
sub-expressions (``@1=...``). An engineer checking a derivation against a textbook wants sums
of products instead. This module walks the SX graph (``op()``, ``dep()``, ``name()``) into a
small normal form and prints that:

- a *polynomial* is a map monomial -> coefficient, with exact rational coefficients where the
  constants are simple fractions (``0.5 * 2`` becomes ``1``);
- a *monomial* is a product of atoms to integer powers; atoms are symbols, function
  applications (``sin(theta_aL + theta_aU)``, their argument itself normalised) and
  reciprocals of sums (``1/(M_LL M_UU - M_LU^2)``);
- products are distributed and like terms collected, divisions by monomials become negative
  powers, a reciprocal raised to a positive power is expanded back.

It does no trigonometric simplification (``sin^2 + cos^2`` stays), so models meant to be
printed should be written in coordinates where that is not needed (see
:func:`servoforge.models.arm.energies`). Expressions are never changed, only rendered;
:func:`to_poly` round-trips through :func:`poly_to_sx` for testing.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from fractions import Fraction

import casadi as ca

__all__ = ["to_poly", "poly_to_sx", "format_expr", "latex_name", "Poly", "Printer"]

Coef = Fraction | float
Atom = tuple  # ("s", name) | ("f", fname, (Poly, ...)) | ("r", Poly)
Mono = tuple  # ((atom, power), ...) sorted by repr(atom)
Poly = tuple  # ((mono, coef), ...) sorted by repr(mono)  (hashable, canonical)

_UNARY = {
    ca.OP_SIN: "sin",
    ca.OP_COS: "cos",
    ca.OP_TAN: "tan",
    ca.OP_ASIN: "asin",
    ca.OP_ACOS: "acos",
    ca.OP_ATAN: "atan",
    ca.OP_SINH: "sinh",
    ca.OP_COSH: "cosh",
    ca.OP_TANH: "tanh",
    ca.OP_EXP: "exp",
    ca.OP_LOG: "log",
    ca.OP_SQRT: "sqrt",
    ca.OP_FABS: "abs",
    ca.OP_SIGN: "sign",
    ca.OP_ERF: "erf",
    ca.OP_FLOOR: "floor",
    ca.OP_CEIL: "ceil",
}
_BINARY = {
    ca.OP_ATAN2: "atan2",
    ca.OP_FMIN: "min",
    ca.OP_FMAX: "max",
    ca.OP_HYPOT: "hypot",
    ca.OP_FMOD: "fmod",
    ca.OP_COPYSIGN: "copysign",
}


def _coef(x: float) -> Coef:
    """Exact fraction if ``x`` is a simple rational, else the float."""
    if not math.isfinite(x):
        return float(x)
    if x == int(x) and abs(x) < 2**53:
        return Fraction(int(x))
    f = Fraction(x).limit_denominator(1000)
    return f if float(f) == x else float(x)


def _poly(terms: Mapping[Mono, Coef]) -> Poly:
    return tuple(sorted(((m, c) for m, c in terms.items() if c != 0), key=lambda t: repr(t[0])))


def _const(c: Coef) -> Poly:
    return _poly({(): c})


def _atom(a: Atom, power: int = 1) -> Poly:
    return _poly({((a, power),): Fraction(1)})


def _add(*ps: Poly, scale: Sequence[Coef] | None = None) -> Poly:
    acc: dict[Mono, Coef] = {}
    for i, p in enumerate(ps):
        s = 1 if scale is None else scale[i]
        for m, c in p:
            acc[m] = acc.get(m, 0) + s * c
    return _poly(acc)


def _mono_mul(a: Mono, b: Mono) -> Mono:
    pw: dict[Atom, int] = dict(a)
    for atom, k in b:
        pw[atom] = pw.get(atom, 0) + k
    return tuple(sorted(((x, k) for x, k in pw.items() if k != 0), key=lambda t: repr(t[0])))


def _expand_positive_reciprocals(m: Mono, c: Coef) -> Poly:
    """Multiply out a reciprocal atom at a positive power (it is its sum to that power)."""
    keep = tuple((a, k) for a, k in m if not (a[0] == "r" and k > 0))
    if len(keep) == len(m):
        return _poly({m: c})
    out = _poly({keep: c})
    for a, k in m:
        if a[0] == "r" and k > 0:
            for _ in range(k):
                out = _mul(out, a[1])
    return out


def _mul(p: Poly, q: Poly) -> Poly:
    acc: dict[Mono, Coef] = {}
    for m1, c1 in p:
        for m2, c2 in q:
            for m, c in _expand_positive_reciprocals(_mono_mul(m1, m2), c1 * c2):
                acc[m] = acc.get(m, 0) + c
    return _poly(acc)


def _recip(q: Poly) -> Poly:
    if not q:
        raise ZeroDivisionError("division by an expression that is identically zero")
    if len(q) == 1:
        m, c = q[0]
        inv = tuple((a, -k) for a, k in m)
        return _expand_positive_reciprocals(inv, 1 / c if isinstance(c, Fraction) else 1.0 / c)
    # Canonical sum: scale so that its first term has coefficient 1.
    c0 = q[0][1]
    monic = _poly({m: c / c0 for m, c in q})
    return _poly({((("r", monic), -1),): 1 / c0 if isinstance(c0, Fraction) else 1.0 / c0})


def _div(p: Poly, q: Poly) -> Poly:
    # p a constant multiple of q (e.g. x/x): the quotient is that constant.
    if len(p) == len(q) and p and all(m1 == m2 for (m1, _), (m2, _) in zip(p, q, strict=True)):
        ratios = {c1 / c2 for (_, c1), (_, c2) in zip(p, q, strict=True)}
        if len(ratios) == 1:
            return _const(ratios.pop())
    return _mul(p, _recip(q))


def _pow_int(p: Poly, n: int) -> Poly:
    out = _const(Fraction(1))
    for _ in range(abs(n)):
        out = _mul(out, p)
    return out if n >= 0 else _recip(out)


def to_poly(e: ca.SX) -> Poly:
    """Return the normal form of a scalar SX expression (see the module docstring)."""
    if e.numel() != 1:
        raise ValueError("to_poly takes a scalar expression")
    memo: dict[int, Poly] = {}

    def walk(x: ca.SX) -> Poly:
        h = x.element_hash()
        if h in memo:
            return memo[h]
        if x.is_constant():
            r = _const(_coef(float(x)))
        elif x.is_symbolic():
            r = _atom(("s", x.name()))
        else:
            op = x.op()
            d = [walk(x.dep(i)) for i in range(x.n_dep())]
            if op == ca.OP_ADD:
                r = _add(d[0], d[1])
            elif op == ca.OP_SUB:
                r = _add(d[0], d[1], scale=[1, -1])
            elif op == ca.OP_MUL:
                r = _mul(d[0], d[1])
            elif op == ca.OP_DIV:
                r = _div(d[0], d[1])
            elif op == ca.OP_NEG:
                r = _add(d[0], scale=[-1])
            elif op == ca.OP_TWICE:
                r = _add(d[0], scale=[2])
            elif op == ca.OP_SQ:
                r = _mul(d[0], d[0])
            elif op == ca.OP_INV:
                r = _recip(d[0])
            elif op in (ca.OP_CONSTPOW, ca.OP_POW) and _is_int_const(d[1]):
                r = _pow_int(d[0], int(d[1][0][1]) if d[1] else 0)
            elif op in _UNARY:
                r = _atom(("f", _UNARY[op], (d[0],)))
            elif op in _BINARY:
                r = _atom(("f", _BINARY[op], tuple(d)))
            elif op in (ca.OP_CONSTPOW, ca.OP_POW):
                r = _atom(("f", "pow", tuple(d)))
            else:  # anything else: keep it whole, printed the way CasADi prints it
                r = _atom(("s", str(x)))
        memo[h] = r
        return r

    return walk(e)


def _is_int_const(p: Poly) -> bool:
    if not p:
        return True  # the constant 0
    return (
        len(p) == 1 and p[0][0] == () and isinstance(p[0][1], Fraction) and p[0][1].denominator == 1
    )


def poly_to_sx(p: Poly, symbols: Mapping[str, ca.SX]) -> ca.SX:
    """Rebuild an SX expression from a normal form (for round-trip tests)."""
    funcs: dict[str, Callable] = {
        "sin": ca.sin,
        "cos": ca.cos,
        "tan": ca.tan,
        "asin": ca.asin,
        "acos": ca.acos,
        "atan": ca.atan,
        "sinh": ca.sinh,
        "cosh": ca.cosh,
        "tanh": ca.tanh,
        "exp": ca.exp,
        "log": ca.log,
        "sqrt": ca.sqrt,
        "abs": ca.fabs,
        "sign": ca.sign,
        "erf": ca.erf,
        "floor": ca.floor,
        "ceil": ca.ceil,
        "atan2": ca.atan2,
        "min": ca.fmin,
        "max": ca.fmax,
        "hypot": ca.hypot,
        "fmod": ca.fmod,
        "copysign": ca.copysign,
        "pow": lambda a, b: a**b,
    }

    def atom(a: Atom) -> ca.SX:
        if a[0] == "s":
            return symbols[a[1]]
        if a[0] == "f":
            return funcs[a[1]](*[poly_to_sx(x, symbols) for x in a[2]])
        return poly_to_sx(a[1], symbols)

    out = ca.SX(0)
    for m, c in p:
        t = ca.SX(float(c))
        for a, k in m:
            t = t * atom(a) ** k
        out = out + t
    return out


# -- rendering -----------------------------------------------------------------------------
_GREEK = {
    "alpha",
    "beta",
    "gamma",
    "delta",
    "epsilon",
    "zeta",
    "eta",
    "theta",
    "kappa",
    "lambda",
    "mu",
    "nu",
    "xi",
    "pi",
    "rho",
    "sigma",
    "tau",
    "phi",
    "chi",
    "psi",
    "omega",
    "Delta",
    "Omega",
}


def latex_name(name: str) -> str:
    r"""Return the LaTeX of a symbol name.

    ``dtheta_aL`` -> ``\dot{\theta}_{aL}``, ``m_U`` -> ``m_{U}``.
    """
    dots = ""
    base, _, sub = name.partition("_")
    m = re.fullmatch(r"(d{1,2})([A-Za-z]+)", base)
    if m and m.group(2) in _GREEK | {"theta"}:
        dots, base = ("\\dot" if len(m.group(1)) == 1 else "\\ddot"), m.group(2)
    m2 = re.fullmatch(r"([A-Za-z]+?)(\d+)", base)
    if not sub and m2 and m2.group(1) in _GREEK:  # sigma0 -> sigma_0
        base, sub = m2.group(1), m2.group(2)
    tex = f"\\{base}" if base in _GREEK else (base if len(base) == 1 else f"\\mathrm{{{base}}}")
    if dots:
        tex = f"{dots}{{{tex}}}"
    if sub:
        tex += f"_{{{sub}}}"
    return tex


class Printer:
    """Render normal forms as text or LaTeX.

    Parameters
    ----------
    style
        ``"text"`` or ``"latex"``.
    order
        Symbol names in the order their factors should appear inside a term (parameters
        first, as a textbook writes ``m_U l_L l_gU``); listed names come first, then function
        atoms, then the other symbols in ``late`` order, then the rest alphabetically.
    late
        Names that go after the function atoms (states: ``theta_aL``, ``dtheta_aL``).
    names
        Optional explicit symbol name -> rendered name.
    """

    def __init__(
        self,
        style: str = "text",
        order: Sequence[str] = (),
        late: Sequence[str] = (),
        names: Mapping[str, str] | None = None,
    ) -> None:
        if style not in ("text", "latex"):
            raise ValueError("style must be 'text' or 'latex'")
        self.style = style
        self.order = {n: i for i, n in enumerate(order)}
        self.late = {n: i for i, n in enumerate(late)}
        self.names = dict(names or {})

    # ranks: (group, index, name)
    def _rank(self, atom: Atom) -> tuple:
        if atom[0] == "s":
            n = atom[1]
            if n in self.order:
                return (0, self.order[n], n)
            if n in self.late:
                return (2, self.late[n], n)
            return (3, 0, n)
        if atom[0] == "f":
            return (1, 0, self._atom(atom))
        return (4, 0, repr(atom))

    def _sym(self, name: str) -> str:
        if name in self.names:
            return self.names[name]
        return latex_name(name) if self.style == "latex" else name

    def _atom(self, a: Atom) -> str:
        if a[0] == "s":
            return self._sym(a[1])
        if a[0] == "f":
            args = ", ".join(self.poly(x) for x in a[2])
            if self.style == "latex":
                fn = {"sin", "cos", "tan", "exp", "log", "sinh", "cosh", "tanh"}
                if a[1] == "sqrt":
                    return f"\\sqrt{{{args}}}"
                if a[1] == "abs":
                    return f"\\left|{args}\\right|"
                name = f"\\{a[1]}" if a[1] in fn else f"\\operatorname{{{a[1]}}}"
                return f"{name}\\left({args}\\right)"
            return f"{a[1]}({args})"
        return "(" + self.poly(a[1]) + ")"

    def _factor(self, a: Atom, k: int) -> str:
        base = self._atom(a)  # a reciprocal's sum comes parenthesised
        if k == 1:
            return base
        return f"{base}^{{{k}}}" if self.style == "latex" else f"{base}^{k}"

    def _product(self, factors: list[tuple[Atom, int]]) -> str:
        if not factors:
            return ""
        parts = [self._factor(a, k) for a, k in factors]
        return (
            (" " if self.style == "text" else " \\, ").join(parts) if len(parts) > 1 else parts[0]
        )

    def _num(self, c: Coef) -> str:
        c = abs(c)
        if isinstance(c, Fraction):
            if c.denominator == 1:
                return str(c.numerator)
            if self.style == "latex":
                return f"\\frac{{{c.numerator}}}{{{c.denominator}}}"
            return f"{c.numerator}/{c.denominator}"
        return f"{c:.6g}"

    def term(self, m: Mono, c: Coef) -> str:
        """One term without its sign."""
        ordered = sorted(m, key=lambda t: self._rank(t[0]))
        num = [(a, k) for a, k in ordered if k > 0]
        den = [(a, -k) for a, k in ordered if k < 0]
        coef_one = abs(c) == 1
        cnum = "" if coef_one else self._num(c)
        # A fractional coefficient p/q goes into numerator and denominator in LaTeX.
        top = self._product(num)
        if self.style == "latex":
            head = (cnum + " \\, " + top) if (cnum and top) else (cnum or top or "1")
            if not den:
                return head
            return f"\\frac{{{head}}}{{{self._product(den)}}}"
        head = (cnum + " " + top) if (cnum and top) else (cnum or top or "1")
        if not den:
            return head
        d = self._product(den)
        return f"{head}/({d})" if len(den) > 1 else f"{head}/{d}"

    def _sorted_terms(self, p: Poly) -> list[tuple[Mono, Coef]]:
        def key(t):
            m = sorted(t[0], key=lambda u: self._rank(u[0]))
            num = [self._rank(a) for a, k in m if k > 0]
            den = [self._rank(a) for a, k in m if k < 0]
            return (len(m) == 0, num, den, [k for _, k in m])

        return sorted(p, key=key)

    def poly(self, p: Poly, factor: bool = False) -> str:
        """Render a normal form; ``factor=True`` pulls out the monomial common to all terms."""
        if not p:
            return "0"
        if factor and len(p) > 1:
            common, coef, rest = _common_factor(p)
            if common or coef != 1:
                inner = self.poly(rest)
                lead = self.term(common, coef) if (common or abs(coef) != 1) else ""
                sign = "-" if coef < 0 else ""
                lp, rp = ("\\left(", "\\right)") if self.style == "latex" else ("(", ")")
                sep = " \\, " if self.style == "latex" else " "
                lead_s = (lead + sep) if lead and lead != "1" else ""
                return f"{sign}{lead_s}{lp}{inner}{rp}"
        out = ""
        for i, (m, c) in enumerate(self._sorted_terms(p)):
            t = self.term(m, c)
            neg = c < 0
            if i == 0:
                out = ("-" if neg else "") + t
            else:
                out += (" - " if neg else " + ") + t
        return out


def _common_factor(p: Poly) -> tuple[Mono, Coef, Poly]:
    """Monomial and coefficient common to all terms, and the remaining polynomial."""
    monos = [dict(m) for m, _ in p]
    common: dict[Atom, int] = {}
    for a in monos[0]:
        ks = [m.get(a, 0) for m in monos]
        if all(x > 0 for x in ks):
            common[a] = min(ks)
        elif all(x < 0 for x in ks):
            common[a] = max(ks)
    coefs = [c for _, c in p]
    if all(isinstance(c, Fraction) for c in coefs):
        g = Fraction(
            math.gcd(*[c.numerator for c in coefs]), math.lcm(*[c.denominator for c in coefs])
        )
    else:
        g = 1
    if coefs[0] < 0 and all(c < 0 for c in coefs):
        g = -g
    cm = tuple(sorted(common.items(), key=lambda t: repr(t[0])))
    inv = tuple((a, -k) for a, k in cm)
    rest = _poly({_mono_mul(m, inv): c / g for m, c in p})
    return cm, g, rest


def format_expr(
    e: ca.SX,
    style: str = "text",
    *,
    order: Sequence[str] = (),
    late: Sequence[str] = (),
    factor: bool = False,
    names: Mapping[str, str] | None = None,
) -> str:
    """Readable form of a scalar SX expression.

    Parameters
    ----------
    e
        Scalar SX expression on named scalar symbols.
    style
        ``"text"`` (``m_U l_L l_gU sin(theta_aU) dtheta_aL^2``) or ``"latex"``.
    order, late, names
        See :class:`Printer`.
    factor
        Pull out the factor common to all terms (``-m_U l_L l_gU sin(theta_aU) (...)``).
    """
    return Printer(style, order, late, names).poly(to_poly(e), factor=factor)


def symbols_of(exprs: Iterable[ca.SX]) -> dict[str, ca.SX]:
    """Name -> symbol for all free symbols of ``exprs`` (for :func:`poly_to_sx`)."""
    out: dict[str, ca.SX] = {}
    for e in exprs:
        for s in ca.symvar(e):
            out[s.name()] = s
    return out
