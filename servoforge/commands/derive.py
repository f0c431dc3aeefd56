"""``servoforge derive``: print the derived equations of Sec. 3.2 for checking by hand.

Every expression printed is taken from the model code (:mod:`servoforge.models.arm`,
``joint``, ``coupling``) evaluated on named symbols and rendered by
:mod:`servoforge.models.printer`; nothing is typed in here.
"""

from __future__ import annotations

import argparse
import math
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np

from ..models import arm, coupling, joint
from ..models.errors import InputError
from ..models.paramset import ParameterSet
from ..models.printer import Printer, latex_name, to_poly
from ..models.printer import _poly as _poly_of
from ._common import add_param_args, add_pose_arg, load_params

NAME = "derive"

_ARM_ORDER = ["m_L", "m_U", "g", "l_L", "l_U", "l_gL", "l_gU", "I_L", "I_U"]
_STATES = ["theta_aL", "theta_aU", "dtheta_aL", "dtheta_aU", "ddtheta_aL", "ddtheta_aU"]
_LIN_ORDER = [
    "K_cL",
    "K_cU",
    "M_LU",
    "M_UL",
    "J_mL",
    "J_mU",
    "J_aL",
    "J_aU",
    "M_LL",
    "M_UU",
    "N_L",
    "N_U",
]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``derive`` subcommand."""
    p = sub.add_parser(
        NAME,
        help="print the derived arm, joint and coupling-model equations (Sec. 3.2)",
        description="Print every entry of the mass matrix M, the Coriolis/centripetal and "
        "gravity terms (derived by Euler-Lagrange differentiation in CasADi), the joint "
        "equations 3.27-3.29, the non-zero entries of A and B of the coupling model (Eq. 3.30) "
        "and their values for the chosen parameter set.",
    )
    add_param_args(p, "thesis-2link")
    p.add_argument(
        "--format",
        choices=("text", "markdown"),
        default="text",
        help="plain text (default) or Markdown with LaTeX math",
    )
    add_pose_arg(p, "load pose [rad] for the numeric values, one angle per joint (default all 0)")
    p.add_argument(
        "--robot",
        type=Path,
        default=None,
        help="a robot file (TOML: URDF or DH table plus drive table; see the README, 'Your own "
        "arm'): print its n-joint model instead of the 2-link parameter set's",
    )
    p.set_defaults(func=run)


class _Doc:
    """Collects lines in text or Markdown."""

    def __init__(self, md: bool) -> None:
        self.md = md
        self.lines: list[str] = []

    def title(self, s: str) -> None:
        self.lines += [f"# {s}", ""] if self.md else [s, "=" * len(s), ""]

    def section(self, s: str) -> None:
        self.lines += [f"## {s}", ""] if self.md else [s, "-" * len(s)]

    def para(self, s: str) -> None:
        self.lines += [s, ""] if self.md else [*textwrap.wrap(s, 100), ""]

    def eq(self, lhs: str, rhs: str) -> None:
        if self.md:
            self.lines += [f"$$ {lhs} = {rhs} $$", ""]
        else:
            self.lines += _wrap_terms(f"  {lhs} = ", rhs)

    def end(self) -> None:
        if not self.md and self.lines[-1] != "":
            self.lines.append("")

    def text(self) -> str:
        return "\n".join(self.lines).rstrip() + "\n"


def _wrap_terms(head: str, rhs: str, width: int = 100) -> list[str]:
    """Break a long sum before its top-level `` + `` / `` - `` signs (not inside brackets)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(rhs):
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
        if depth == 0 and i > start and rhs[i : i + 3] in (" + ", " - "):
            parts.append(rhs[start:i])
            start = i + 1
    parts.append(rhs[start:])
    lines, cur = [], head
    indent = " " * len(head)
    for p in parts:
        if len(cur) + len(p) + 1 > width and cur.strip() and cur != head:
            lines.append(cur.rstrip())
            cur = indent
        cur += p + " "
    lines.append(cur.rstrip())
    return lines


def _lhs(name: str, md: bool) -> str:
    """Left-hand side name: ``M_LL`` or ``[C qdot]_L`` in either style."""
    return latex_name(name) if md else name


def derive_report(ps: ParameterSet, fmt: str = "text", pose=(0.0, 0.0)) -> str:
    """Return the full ``derive`` output for a parameter set.

    Parameters
    ----------
    ps
        Needs ``[arm]``, ``[joint_L]``, ``[joint_U]``.
    fmt
        ``"text"`` or ``"markdown"``.
    pose
        ``(theta_aL, theta_aU)`` [rad] for the numeric part.
    """
    md = fmt == "markdown"
    style = "latex" if md else "text"
    pa = Printer(style, order=_ARM_ORDER, late=_STATES)
    d = _Doc(md)

    def show(lhs: str, expr: ca.SX, factor: bool = False, printer: Printer = pa) -> None:
        d.eq(lhs, printer.poly(to_poly(expr), factor=factor))

    d.title(f"Derived equations of thesis Sec. 3.2 - parameter set '{ps.name}'")
    d.para(
        "Angles theta_aL (link L from the horizontal) and theta_aU (link U relative to link L) "
        "[rad], rates dtheta_*, SI units. Derived by CasADi: M = d^2K/d(qdot)^2, C from the "
        "Christoffel symbols of M, G = dP/dq; the Euler-Lagrange residual is "
        "tau = M qddot + C qdot + G."
    )

    e = arm.arm_expressions(named=True)
    d.section("Energies (Eqs. 3.16-3.19, with I_L, I_U)")
    show("K", e.K)
    show("P", e.P, factor=True)
    d.end()

    d.section("Mass matrix M(q) (Eq. 3.23)")
    names = [["M_LL", "M_LU"], ["M_UL", "M_UU"]]
    for i in range(2):
        for j in range(2):
            show(_lhs(names[i][j], md), e.M[i, j])
    d.end()

    d.section("Coriolis and centripetal terms (Eqs. 3.21-3.23, errata 6)")
    for i, link in enumerate("LU"):
        lhs = f"[C(q,\\dot q)\\,\\dot q]_{{{link}}}" if md else f"[C(q,dq) dq]_{link}"
        show(lhs, e.Cdq[i], factor=True)
    for i, a in enumerate("LU"):
        for j, b in enumerate("LU"):
            show(f"C_{{{a}{b}}}" if md else f"C_{a}{b}", e.C[i, j], factor=True)
    d.end()

    d.section("Gravity G(q) (Eq. 3.23)")
    for i, link in enumerate("LU"):
        show(f"G_{{{link}}}" if md else f"G_{link}", e.G[i], factor=True)
    d.end()

    # -- joints ---------------------------------------------------------------------------
    late = [
        "theta_mL",
        "theta_aL",
        "theta_mU",
        "theta_aU",
        "theta_sL",
        "theta_sU",
        "T_refL",
        "T_refU",
    ]
    pj = Printer(style, order=_LIN_ORDER, late=late)
    d.section("2-inertia joints (Eqs. 3.27-3.29), i = L, U")
    for link in "LU":
        p_j = ca.vertcat(
            *[ca.SX.sym(f"{n}{link}" if n != "N" else f"N_{link}") for n in joint.JOINT_P]
        )
        th_m, th_a = ca.SX.sym(f"theta_m{link}"), ca.SX.sym(f"theta_a{link}")
        th_s = ca.SX.sym(f"theta_s{link}")
        t_ref = ca.SX.sym(f"T_ref{link}")
        j_a = ca.SX.sym(f"J_a{link}")
        show(_lhs(f"theta_s{link}", md), joint.twist(th_m, th_a, p_j), printer=pj)
        show(_lhs(f"ddtheta_m{link}", md), joint.motor_acceleration(th_s, t_ref, p_j), printer=pj)
        show(
            _lhs(f"ddtheta_a{link}", md) + ("\\ \\text{(isolated)}" if md else " (isolated)"),
            joint.load_acceleration(th_s, j_a, p_j),
            printer=pj,
        )
    d.end()

    # -- coupling model -------------------------------------------------------------------
    sym = {n: ca.SX.sym(n) for n in _LIN_ORDER}
    pL = ca.vertcat(sym["J_mL"], sym["K_cL"], sym["N_L"])
    pU = ca.vertcat(sym["J_mU"], sym["K_cU"], sym["N_U"])
    A, B = coupling.coupling_matrices(
        pL,
        pU,
        sym["J_aL"],
        sym["J_aU"],
        sym["M_LU"] / sym["M_UU"],
        sym["M_UL"] / sym["M_LL"],
    )
    d.section("Coupling model (Eqs. 3.26, 3.30): dx/dt = A x + B u")
    d.para(
        "x = [" + ", ".join(coupling.COUPLING_STATES) + "], u = [T_refL, T_refU]; gravity and "
        "Coriolis left out as in the thesis. Non-zero entries (1-based row, column):"
    )
    nz_a = [(i, j) for j in range(8) for i in range(8) if not A[i, j].is_zero()]
    nz_a.sort()
    for i, j in nz_a:
        show(f"a_{{{i + 1}{j + 1}}}" if md else f"a{i + 1}{j + 1}", A[i, j], printer=pj)
    for i in range(8):
        for j in range(2):
            if not B[i, j].is_zero():
                show(f"b_{{{i + 1}{j + 1}}}" if md else f"b{i + 1}{j + 1}", B[i, j], printer=pj)
    Ms = ca.blockcat([[sym["M_LL"], sym["M_LU"]], [sym["M_UL"], sym["M_UU"]]])
    J_aL, J_aU, _, _ = coupling.load_inertias(Ms)
    d.para(
        "Load inertias from M (Eq. 3.26; J_aU corrected, erratum 4), or taken from the "
        "parameter set as the thesis does with Table 3.3 (erratum 8):"
    )
    pm = Printer(style, order=["M_LL", "M_UU", "M_LU", "M_UL"])
    det = "\\det M" if md else "det M"
    show(_lhs("J_aL", md) + f" = {det} / " + _lhs("M_UU", md), J_aL, printer=pm)
    show(_lhs("J_aU", md) + f" = {det} / " + _lhs("M_LL", md), J_aU, printer=pm)
    d.end()

    # -- numbers ----------------------------------------------------------------------------
    _numbers(d, ps, pose)
    return d.text()


def _fmt_row(cells: list[str], md: bool) -> str:
    return ("| " + " | ".join(cells) + " |") if md else "  " + "".join(f"{c:<16}" for c in cells)


def _numbers(d: _Doc, ps: ParameterSet, pose) -> None:
    md = d.md
    p = arm.arm_vector(ps.arm)
    M = np.array(arm.arm_functions()["M"](list(pose), p))
    d.section(f"Values for '{ps.name}' at theta_aL = {pose[0]:g}, theta_aU = {pose[1]:g} rad")
    d.para(
        f"M = [[{M[0, 0]:.6g}, {M[0, 1]:.6g}], [{M[1, 0]:.6g}, {M[1, 1]:.6g}]] kg m^2; "
        f"G = {np.array(arm.arm_functions()['G'](list(pose), p)).ravel().round(6).tolist()} N m"
    )
    cms = {"M": coupling.coupling_model(ps, tuple(pose), inertia="M")}
    if ps.joint("L").J_a is not None and ps.joint("U").J_a is not None:
        cms["preset"] = coupling.coupling_model(ps, tuple(pose), inertia="preset")
    head = ["entry"] + [f"J_a from {k}" for k in cms]
    rows = [head]
    rows.append(["J_aL [kg m^2]"] + [f"{c.J_aL:.6g}" for c in cms.values()])
    rows.append(["J_aU [kg m^2]"] + [f"{c.J_aU:.6g}" for c in cms.values()])
    ref = next(iter(cms.values()))
    for i, j in zip(*np.nonzero(ref.A), strict=True):
        if ref.A[i, j] == 1.0 and j == i + 1:
            continue  # the integrators
        rows.append([f"a{i + 1}{j + 1}"] + [f"{c.A[i, j]:.6g}" for c in cms.values()])
    for i, j in zip(*np.nonzero(ref.B), strict=True):
        rows.append([f"b{i + 1}{j + 1}"] + [f"{c.B[i, j]:.6g}" for c in cms.values()])
    rows.append(
        ["modes [Hz]"] + [", ".join(f"{f:.3f}" for f in c.modes_hz()) for c in cms.values()]
    )
    iso = []
    for c in cms.values():
        fl = joint.resonance_hz(ps.joint("L"), c.J_aL)
        fu = joint.resonance_hz(ps.joint("U"), c.J_aU)
        iso.append(f"{fl:.3f}, {fu:.3f}")
    rows.append(["Eq. 3.37 [Hz]"] + iso)
    if md:
        d.lines.append(_fmt_row(rows[0], md))
        d.lines.append("|" + "---|" * len(rows[0]))
        d.lines += [_fmt_row(r, md) for r in rows[1:]]
        d.lines.append("")
    else:
        d.lines += [_fmt_row(r, md).rstrip() for r in rows] + [""]
    d.para(
        "Eq. 3.37 [Hz]: isolated-link resonances sqrt(K_c/(J_m N^2) + K_c/J_a)/2pi (L, U); "
        "modes: eigenfrequencies of the coupled A."
    )


def run(args: argparse.Namespace) -> int:
    """Print the derivation for the chosen parameter set (or robot file)."""
    if args.robot is not None:
        if args.preset is not None or args.params is not None:
            raise InputError(
                "--robot cannot be combined with --preset/--params",
                field="--robot",
                hint="a robot file carries its own arm and drive parameters",
            )
        from ..models.robot import load_robot

        robot = load_robot(args.robot)
        pose = tuple(args.pose) if args.pose is not None else (0.0,) * robot.n
        if len(pose) != robot.n:
            raise InputError(
                f"--pose has {len(pose)} angles, the robot has {robot.n} joints",
                field="--pose",
                hint=f"one angle [rad] per joint: {' '.join(robot.joint_names)}",
            )
        if not all(math.isfinite(v) for v in pose):
            raise InputError("the pose must be finite", field="--pose")
        print(robot_report(robot, args.format, pose), end="")
        return 0
    if args.pose is None:
        args.pose = (0.0, 0.0)
    if len(args.pose) != 2:
        raise InputError(
            f"--pose has {len(args.pose)} angles, the 2-link arm has 2",
            field="--pose",
            hint="--pose THETA_AL THETA_AU [rad]",
        )
    ps = load_params(args)
    for sec in ("arm", "joint_L", "joint_U"):
        if sec not in ps:
            raise InputError(
                f"'derive' needs an [{sec}] section",
                path=ps.path or ps.name,
                field=sec,
                hint="use a parameter set of the 2-link arm, e.g. --preset thesis-2link",
            )
    if not all(math.isfinite(v) for v in args.pose):
        raise InputError("the pose must be finite", field="--pose")
    print(derive_report(ps, args.format, tuple(args.pose)), end="")
    return 0


# -- n-joint robots (--robot FILE) -----------------------------------------------------------------
#: An entry is printed term by term when its SX graph has at most this many operations and its
#: trigonometric polynomial at most _MAX_TERMS terms; larger ones are given by the structural
#: formula of their section, their size and their value at the pose.
_MAX_OPS = 200
_MAX_TERMS = 16
#: Printed coefficients below this fraction of the entry's largest are left out of the print
#: (URDF angles such as rpy = 1.570796325 leave 1e-13-sized terms); the model keeps them.
_PRINT_REL = 1e-9


def _reduce_trig(poly):
    """Rewrite ``sin(x)^k`` (k >= 2) as ``sin(x)^(k-2) (1 - cos(x)^2)`` until no sine is squared.

    This is the canonical form of a trigonometric polynomial (unique, so ``sin^2 + cos^2``
    pairs cancel); the print shows it, the model is not changed.
    """
    acc: dict = {}
    todo = list(poly)
    while todo:
        mono, coef = todo.pop()
        hit = next(((a, k) for a, k in mono if a[0] == "f" and a[1] == "sin" and k >= 2), None)
        if hit is None:
            acc[mono] = acc.get(mono, 0) + coef
            continue
        a, k = hit
        rest = [(x, j) for x, j in mono if x != a] + ([(a, k - 2)] if k > 2 else [])
        cos_atom = ("f", "cos", a[2])
        c2 = dict(rest)
        c2[cos_atom] = c2.get(cos_atom, 0) + 2
        todo.append((tuple(sorted(rest, key=lambda t: repr(t[0]))), coef))
        todo.append((tuple(sorted(c2.items(), key=lambda t: repr(t[0]))), -coef))
    return _poly_of(acc)


def _entry(d: _Doc, pr: Printer, lhs: str, e: ca.SX, n_joints: int, factor: bool = False) -> None:
    """Print one entry in full if it is small enough, else its size (see :data:`_MAX_OPS`)."""
    syms = ca.symvar(e)
    ops = ca.Function("entry", syms, [e]).n_instructions() if syms else 0
    poly = None
    if n_joints <= 2 or ops <= _MAX_OPS:
        poly = to_poly(e)
        if n_joints > 2 and len(poly) > 20 * _MAX_TERMS:
            poly = None
        else:
            poly = _reduce_trig(poly)
    if poly is not None:
        big = max((abs(float(c)) for _, c in poly), default=0.0)
        kept = tuple((m, c) for m, c in poly if abs(float(c)) >= _PRINT_REL * big)
        if n_joints <= 2 or len(kept) <= _MAX_TERMS:
            d.eq(lhs, pr.poly(kept, factor=factor))
            return
        size = f"{len(kept)} trigonometric terms"
    else:
        size = f"{ops} SX operations"
    rhs = (
        f"\\text{{({size}; structural form above)}}" if d.md else f"({size}; structural form above)"
    )
    d.eq(lhs, rhs)


def robot_report(robot, fmt: str = "text", pose=None) -> str:
    """Return the ``derive --robot`` output: the n-joint model of a robot file.

    Parameters
    ----------
    robot
        A :class:`servoforge.models.robot.Robot`.
    fmt
        ``"text"`` or ``"markdown"``.
    pose
        Load angles [rad], one per joint (default all 0), for the numeric part.
    """
    from ..models import chain

    md = fmt == "markdown"
    n = robot.n
    pose = tuple(pose) if pose is not None else (0.0,) * n
    tags = [str(i + 1) for i in range(n)]
    d = _Doc(md)
    d.title(f"Derived equations of robot '{robot.name}' ({n} joints)")
    src = {
        "urdf": "a URDF",
        "dh-standard": "a standard DH table",
        "dh-modified": "a modified DH table",
    }
    d.para(
        f"From {src.get(robot.source, robot.source)}"
        + (f" ({robot.path})" if robot.path else "")
        + ". Joint angles q1..q"
        + f"{n} = "
        + ", ".join(f"{robot.joint_names[i]} (q{tags[i]})" for i in range(n))
        + " [rad], rates dq*, SI units; gravity "
        + f"{[round(float(g), 6) for g in robot.gravity]} m/s^2 in the base frame. Derived by "
        "CasADi from the chain's forward kinematics: M through the link Jacobians, C from the "
        "Christoffel symbols of M, G = dP/dq; the rigid arm obeys tau = M qddot + C qdot + G."
    )
    d.section("Chain (base to tip): joint, axis, moved body")
    rows = [["joint", "axis", "mass [kg]", "centre of mass [m]", "principal inertia [kg m^2]"]]
    for lk in robot.links:
        ev = np.linalg.eigvalsh(lk.body.inertia)
        rows.append(
            [
                lk.name,
                " ".join(f"{v:g}" for v in lk.axis),
                f"{lk.body.mass:.6g}",
                " ".join(f"{v:.4g}" for v in lk.body.com),
                " ".join(f"{v:.4g}" for v in ev),
            ]
        )
    _table(d, rows)

    e = chain.chain_expressions(robot, names=tags)
    pr = Printer("latex" if md else "text", late=[f"{p}{t}" for p in ("q", "dq") for t in tags])
    d.section("Mass matrix M(q)")
    d.para(
        "Structural form: M_ij = sum over bodies k moved by joints i and j of "
        "m_k Jv_k[:, i] . Jv_k[:, j] + Jw_k[:, i] . I_k Jw_k[:, j], with Jv_k = d p_k/dq the "
        "Jacobian of body k's centre of mass and Jw_k the joint axes seen in body k's frame "
        "(I_k about the centre of mass). Entries (upper triangle; M is symmetric):"
    )
    for i in range(n):
        for j in range(i, n):
            _entry(d, pr, _lhs(f"M_{tags[i]}{tags[j]}", md), e.M[i, j], n)
    d.end()
    d.section("Coriolis and centripetal terms C(q, qdot) qdot")
    d.para(
        "Structural form: [C qdot]_i = sum_jk Gamma_ijk dq_j dq_k, Gamma_ijk = (dM_ij/dq_k + "
        "dM_ik/dq_j - dM_jk/dq_i)/2 (Christoffel symbols of M); the model evaluates it by a "
        "recursive Newton-Euler pass (qddot = 0, no gravity), which the tests compare with "
        "the Christoffel form."
    )
    for i in range(n):
        lhs = f"[C(q,\\dot q)\\,\\dot q]_{{{tags[i]}}}" if md else f"[C(q,dq) dq]_{tags[i]}"
        _entry(d, pr, lhs, e.Cdq[i], n, factor=True)
    d.end()
    d.section("Gravity G(q)")
    d.para("Structural form: G_i = -sum_k m_k g . Jv_k[:, i] (= dP/dq_i, P = -sum_k m_k g . p_k).")
    for i in range(n):
        _entry(d, pr, f"G_{{{tags[i]}}}" if md else f"G_{tags[i]}", e.G[i], n, factor=True)
    d.end()

    d.section("Joints: 2-inertia drives (Eqs. 3.27-3.29 per joint)")
    d.para(
        "Load side, all joints together: M(theta_a) theta_a'' + C theta_a' + G = tau_s. Per "
        "flexible joint i: twist theta_si = theta_mi/N_i - theta_ai, spring torque tau_si = "
        "K_ci theta_si + D_ci theta_si', motor J_mi theta_mi'' = -tau_si/N_i + T_refi. A rigid "
        "joint adds N_i^2 J_mi to M_ii and is driven by tau_si = N_i T_refi. Motor rotor "
        "gyroscopic coupling is neglected, as in the thesis."
    )
    for i, js in enumerate(robot.joints):
        t = tags[i]
        if js.rigid:
            d.eq(
                _lhs(f"tau_s{t}", md),
                f"{js.N:g} T_ref{t}   (rigid; M_{t}{t} + {js.N**2 * js.J_m:.6g})",
            )
            continue
        d.eq(_lhs(f"theta_s{t}", md), f"theta_m{t}/{js.N:g} - theta_a{t}")
        damp = f" + {js.D_c:.6g} dtheta_s{t}" if js.D_c else ""
        d.eq(_lhs(f"tau_s{t}", md), f"{js.K_c:.6g} theta_s{t}{damp}")
        d.eq(
            _lhs(f"ddtheta_m{t}", md),
            f"(T_ref{t} - tau_s{t}/{js.N:g}) / {js.J_m:.6g}",
        )
    d.end()

    f = chain.chain_functions(robot)
    q0 = np.asarray(pose, float)
    M = np.array(f["M"](q0))
    G = np.array(f["G"](q0)).ravel()
    d.section(f"Values at theta_a = {' '.join(f'{v:g}' for v in pose)} rad")
    d.para("M [kg m^2] = " + "; ".join(" ".join(f"{v:.6g}" for v in row) for row in M))
    d.para("G [N m] = " + " ".join(f"{v:.6g}" for v in G))
    Minv = np.linalg.inv(M)
    rows = [
        ["joint", "J_a = 1/(M^-1)_ii", "M_ii", "resonance Eq. 3.37 [Hz]", "holding T_ref [N m]"]
    ]
    for i, js in enumerate(robot.joints):
        ja = 1.0 / Minv[i, i]
        res = (
            "rigid"
            if js.rigid
            else f"{math.sqrt(js.K_c / (js.J_m * js.N**2) + js.K_c / ja) / (2 * math.pi):.4g}"
        )
        rows.append([js.name, f"{ja:.6g}", f"{M[i, i]:.6g}", res, f"{G[i] / js.N:.6g}"])
    _table(d, rows)
    ops = chain.op_counts(robot)
    d.para(
        "Cost of the model Functions in SX operations: "
        + ", ".join(f"{k} {v}" for k, v in ops.items())
        + ". J_a: the load inertia a joint sees with the others held (the 2-link det M / M_jj)."
    )
    return d.text()


def _table(d: _Doc, rows: list[list[str]]) -> None:
    if d.md:
        d.lines.append("| " + " | ".join(rows[0]) + " |")
        d.lines.append("|" + "---|" * len(rows[0]))
        d.lines += ["| " + " | ".join(r) + " |" for r in rows[1:]]
        d.lines.append("")
        return
    widths = [max(len(r[c]) for r in rows) + 2 for c in range(len(rows[0]))]
    d.lines += [
        "  " + "".join(f"{c:<{w}}" for c, w in zip(r, widths, strict=True)).rstrip() for r in rows
    ]
    d.lines.append("")
