"""Robot files: a serial arm of n revolute joints, each driven through a flexible gear.

A robot file is TOML. The kinematics and inertias come either from a URDF::

    [robot]
    name = "ur5"
    urdf = "ur5_robot.urdf"          # relative to the robot file
    gravity = [0.0, 0.0, -9.81]      # m/s^2, in the base (root link) frame

or from a table of Denavit-Hartenberg links (``[robot] dh = "standard"`` or ``"modified"``)::

    [[link]]                         # link k is moved by the k-th [[joint]] row
    a = 0.25                         # m
    alpha = 0.0                      # rad
    d = 0.0                          # m
    theta_offset = 0.0               # rad, joint angle q = theta - theta_offset
    mass = 2.34                      # kg
    com = [-0.06, 0.0, 0.0]          # m, centre of mass in the link's DH frame
    inertia = { ixx = 0.0, iyy = 0.0, izz = 0.0, ixy = 0.0, ixz = 0.0, iyz = 0.0 }
                                     # kg m^2, about the centre of mass, DH-frame axes

DH conventions (both are the common ones): *standard* (Denavit-Hartenberg 1955, Spong,
Corke's ``DHRobot``) ``T_k = Rz(theta) Tz(d) Tx(a) Rx(alpha)``, link k's frame at its distal
joint; *modified* (Craig, Khalil) ``T_k = Rx(alpha) Tx(a) Rz(theta) Tz(d)`` with
``a, alpha`` of the row being ``a_{k-1}, alpha_{k-1}``, link k's frame at its own joint.

Then the tool point and one ``[[joint]]`` row per joint (matched to the URDF by name, to the
DH rows by order)::

    [tool]
    link = "tool0"                   # URDF only: any link (default: the last moving one)
    xyz = [0.0, 0.0, 0.0]            # m, in that link's frame (DH: the last link's frame)

    [[joint]]
    name = "shoulder_pan_joint"
    N = 100                          # gear ratio, motor turns per load turn (>= 1)
    K_c = 5.0e4                      # N m/rad, gear spring on the load side ... or rigid = true
    J_m = 3.0e-4                     # kg m^2, motor + gear on the motor side
    D_c = 0.0                        # N m s/rad, optional spring damping
    friction = "friction_S.toml"     # optional: a parameter file with a [friction] section
    [joint.drive]
    T_max = 3.0                      # N m, motor torque limit
    counts_per_rev = 131072          # encoder counts per motor revolution
    max_speed = 524.0                # rad/s, motor speed limit
    T_noise_max = 0.01               # N m, optional torque noise bound

Optionally, the MFC design and a move to simulate (``servoforge simulate mfc --robot``)::

    [design]                         # the n-axis MFC design (servoforge.design.mfc.nlink)
    pose = [0.3, -1.0, 1.5]          # rad, load angles of the design pose (J_a, R, A_ff)
    f_gFF = 33.0                     # Hz, FF design frequency: one for all joints or a list
    f_gFB = [22.0, 24.0, 32.0]       # Hz, FB (K_V = 2 pi f_gFB), one or one per joint
    f_gOB = 200.0                    # Hz, observer poles, one or one per joint

    [move]                           # what `simulate mfc --robot` runs (one or both moves)
    start = [0.3, -1.0, 1.5]         # rad, optional: the start pose (default: [design] pose)
    goal = [0.6, -1.3, 1.8]          # rad, a minimum-jerk joint-space point-to-point target
    line_end = [0.45, 0.1, 0.3]      # m, the end point of a straight tool-point line from the
                                     #   start pose's tool point, in the base frame
    t_move = 0.4                     # s, duration of the move (both moves)
    duration = 0.6                   # s, optional: simulated time (default t_move + 0.2 s)

Optionally the limits of ``servoforge codegen --robot``'s verification gate, the fields of a
parameter file's ``[verify]`` section (:class:`~servoforge.models.params.VerifyParams`, the
same defaults and bounds; a missing key keeps its default)::

    [verify]
    robust_Kc = 0.2                  # the robustness set: every K_c x 1 +- 0.2, ...
    track_err_max = 1e-4             # rad, final tracking error of the [move]

URDF reading uses `yourdfpy` (kinematics and inertials; meshes are never loaded, so a URDF
whose meshes are missing is fine); ``lxml`` (a yourdfpy dependency) gives the line numbers of
the elements for the error messages. Fixed joints are merged into their parent link (masses,
centres of mass and inertias combined about the merged centre of mass), continuous joints are
revolute, prismatic, planar and floating joints are refused, and the moving joints must form
one serial chain from the root link. Everything is checked with located errors
(:class:`~servoforge.models.errors.ParameterError`: file, line, field and what to do).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .errors import ParameterError
from .params import LuGreParams, Params, StribeckParams, VerifyParams, quantity
from .paramset import load_parameter_file, read_user_text
from .tomlcheck import TomlDoc

__all__ = [
    "DriveSpec",
    "JointSpec",
    "Body",
    "ChainLink",
    "Robot",
    "load_robot",
    "robot_from_dh",
    "DH_CONVENTIONS",
    "bundled_robot_path",
    "DesignSpec",
    "MoveSpec",
]

#: Values of ``[robot] dh``.
DH_CONVENTIONS = ("standard", "modified")
# Entries of a constant rotation within this of 0 or +-1 are set to it: rpy = pi/2 gives
# cos = 6.1e-17, which would otherwise keep dead terms in every derived expression.
_SNAP = 1e-14


# -- parameters ---------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class DriveSpec(Params):
    """Servo amplifier and encoder of one joint's motor (``[joint.drive]``)."""

    section: ClassVar[str] = "joint.drive"
    T_max: float = quantity("motor torque limit (symmetric, +-T_max)", "N m", lo=0, lo_open=True)
    counts_per_rev: float = quantity("encoder counts per motor revolution", "-", lo=1)
    max_speed: float = quantity("motor speed limit", "rad/s", lo=0, lo_open=True)
    T_noise_max: float | None = quantity(
        "bound of the motor torque noise (None: no noise)", "N m", lo=0, optional=True
    )

    @property
    def resolution(self) -> float:
        """Encoder quantum in rad of motor angle."""
        return 2.0 * math.pi / self.counts_per_rev


@dataclass(frozen=True, kw_only=True)
class JointSpec(Params):
    """Drive side of one joint (``[[joint]]``): motor, gear ratio and gear spring.

    ``K_c`` is None for a rigid joint (``rigid = true``): motor and link then turn together,
    ``theta_m = N theta_a``.
    """

    section: ClassVar[str] = "joint"
    name: str = ""
    rigid: bool = False
    J_m: float = quantity("motor-side inertia (motor + gear), J_m", "kg m^2", lo=0, lo_open=True)
    N: float = quantity("reduction ratio, N (motor turns per load turn)", "-", lo=1)
    K_c: float | None = quantity(
        "gear spring constant, load side, K_c (None: rigid joint)",
        "N m/rad",
        lo=0,
        lo_open=True,
        optional=True,
    )
    D_c: float = quantity("gear spring damping, load side, D_c", "N m s/rad", lo=0, default=0.0)
    drive: DriveSpec | None = None
    friction: LuGreParams | StribeckParams | None = None
    friction_path: Path | None = None

    def _check_consistency(self) -> None:
        if self.rigid and self.K_c is not None:
            raise ParameterError(
                "a rigid joint has no spring constant", field=self._qual("K_c"), hint=_RIGID_HINT
            )
        if not self.rigid and self.K_c is None:
            raise ParameterError(
                "a value is required (or rigid = true)", field=self._qual("K_c"), hint=_RIGID_HINT
            )
        if self.rigid and self.D_c:
            raise ParameterError(
                "a rigid joint has no spring damping", field=self._qual("D_c"), hint=_RIGID_HINT
            )


_RIGID_HINT = "give K_c [N m/rad] (and optionally D_c) for a flexible joint, or rigid = true"


@dataclass(frozen=True, eq=False)
class Body:
    """Rigid body moved by one joint: mass, centre of mass and inertia in the link frame.

    Attributes
    ----------
    mass
        kg, >= 0.
    com
        m, centre of mass in the link frame, shape (3,).
    inertia
        kg m^2, inertia tensor about the centre of mass in link-frame axes, (3, 3),
        symmetric positive semi-definite and obeying the triangle inequalities.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def is_zero(self) -> bool:
        """Return True if the body has neither mass nor rotational inertia."""
        return self.mass == 0.0 and not np.any(self.inertia)


@dataclass(frozen=True, eq=False)
class ChainLink:
    """One moving joint and the body it moves.

    The frame of body k is ``T_k = T_{k-1} A_k Rot(axis_k, q_k + offset_k) B_k`` (``T_0``: the
    base). A URDF joint has ``A`` = its origin, ``B = I``; a DH row its two constant factors.
    """

    name: str
    A: np.ndarray
    axis: np.ndarray
    B: np.ndarray
    offset: float
    body: Body
    line: int | None = None


@dataclass(frozen=True, eq=False)
class DesignSpec:
    """The robot file's ``[design]`` table (see the module doc).

    Attributes
    ----------
    pose
        rad, the design pose, one load angle per joint.
    frequencies
        Per joint ``(f_gFF, f_gFB, f_gOB)`` [Hz], base to tip.
    lines
        1-based line of each key in the file (for located messages of later refusals).
    """

    pose: tuple[float, ...]
    frequencies: tuple[tuple[float, float, float], ...]
    lines: Mapping[str, int | None] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class MoveSpec:
    """The robot file's ``[move]`` table (see the module doc).

    Attributes
    ----------
    start
        rad, the start pose (None: the design pose).
    goal
        rad, the joint-space point-to-point target (None: no joint move).
    line_end
        m, the tool line's end point in the base frame (None: no line).
    t_move, duration
        s, the move's duration and the simulated time.
    lines
        1-based line of each key in the file.
    """

    start: tuple[float, ...] | None
    goal: tuple[float, ...] | None
    line_end: tuple[float, ...] | None
    t_move: float
    duration: float
    lines: Mapping[str, int | None] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial arm read from a robot file (see the module doc).

    Attributes
    ----------
    name
        From ``[robot] name`` or the file name.
    links
        The moving joints with their bodies, base to tip.
    joints
        The drive side of each joint, same order.
    gravity
        m/s^2, gravitational acceleration in the base frame, (3,).
    tool_T
        Constant transform from the last body's frame to the tool point frame, (4, 4).
    path
        The robot file, if read from one.
    source
        ``"urdf"``, ``"dh-standard"``, ``"dh-modified"`` (or ``"python"``).
    design, move
        The file's ``[design]`` and ``[move]`` tables (None if absent).
    verify
        The file's ``[verify]`` table (None if absent: the gate's defaults).
    """

    name: str
    links: tuple[ChainLink, ...]
    joints: tuple[JointSpec, ...]
    gravity: np.ndarray
    tool_T: np.ndarray = field(default_factory=lambda: np.eye(4))
    path: Path | None = None
    source: str = "python"
    design: DesignSpec | None = None
    move: MoveSpec | None = None
    verify: VerifyParams | None = None

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.links)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names, base to tip."""
        return tuple(link.name for link in self.links)


# -- small geometry helpers ---------------------------------------------------------------------
def _snap(T: np.ndarray) -> np.ndarray:
    T = np.array(T, dtype=float)
    R = T[:3, :3]
    for v in (-1.0, 0.0, 1.0):
        R[np.abs(R - v) < _SNAP] = v
    T[:3, :3] = R
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _inertia_matrix(ixx, iyy, izz, ixy=0.0, ixz=0.0, iyz=0.0) -> np.ndarray:
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)


def _inertia_problem(I: np.ndarray) -> str | None:
    """Why ``I`` is not a physical inertia tensor about a centre of mass (None if it is)."""
    if not np.all(np.isfinite(I)):
        return "the inertia tensor has a non-finite entry"
    scale = max(float(np.max(np.abs(I))), 1e-300)
    ev = np.linalg.eigvalsh(I)
    if ev[0] < -1e-9 * scale:
        return f"the inertia tensor is not positive semi-definite (eigenvalues {ev.tolist()})"
    a, b, c = ev
    if a + b < c - 1e-9 * scale:
        return (
            f"the principal moments {a:g}, {b:g}, {c:g} kg m^2 violate the triangle inequality "
            "(no rigid body has them)"
        )
    return None


def _merge(parts: Sequence[tuple[float, np.ndarray, np.ndarray]]) -> Body:
    """Combine (mass, com, inertia about com) of rigidly joined parts in one frame."""
    m = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / m if m > 0 else np.zeros(3)
    I = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        r = ci - com
        I += Ii + mi * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return Body(float(m), np.asarray(com, float), I)


def bundled_robot_path(name: str) -> Path:
    """Path of a robot file shipped in ``servoforge/models/robots`` (the thesis arm).

    The same files are in ``examples/robots`` for users to copy; a test keeps them identical.

    Parameters
    ----------
    name
        The file's name without ``.toml`` (``thesis-2link``, ``thesis-2link-dh``).

    Returns
    -------
    Path
        The bundled file.
    """
    from importlib import resources

    entry = resources.files(__package__).joinpath("robots", f"{name}.toml")
    if not entry.is_file():
        raise ParameterError(f"no bundled robot file named '{name}'")
    return Path(str(entry))


# -- TOML location ------------------------------------------------------------------------------
class _Ctx(TomlDoc):
    """Locate the robot file's errors (``ParameterError``, line 1 by default).

    The robot file's locator (:class:`~servoforge.models.tomlcheck.TomlDoc`): errors are
    ``ParameterError`` and point at line 1 when nothing better is known.
    """

    def __init__(self, path: Path, text: str) -> None:
        super().__init__(path, text, error=ParameterError)

    def err(self, message, *, table=None, key=None, nth=None, field=None, hint=None, **kw):
        kw.setdefault("default_line", 1)
        return super().err(message, table=table, key=key, nth=nth, field=field, hint=hint, **kw)


def _vec3(ctx: _Ctx, value: Any, *, table, key, nth=None, fieldname) -> np.ndarray:
    return np.array(ctx.vector(value, 3, field=fieldname, table=table, key=key, nth=nth))


def _num(ctx: _Ctx, value: Any, *, table, key, nth=None, fieldname, nonneg=False) -> float:
    return ctx.number(
        value, field=fieldname, table=table, key=key, nth=nth, nonneg=nonneg, default_line=1
    )


def _check_keys(ctx: _Ctx, data: Mapping, known: set[str], *, table, nth=None, prefix) -> None:
    ctx.check_keys(data, known, table=table, nth=nth, prefix=prefix)


# -- [[joint]] rows -----------------------------------------------------------------------------
_JOINT_KEYS = {"name", "N", "K_c", "J_m", "D_c", "rigid", "friction", "drive"}
_DRIVE_KEYS = {"T_max", "counts_per_rev", "max_speed", "T_noise_max"}


def _parse_joint_row(ctx: _Ctx, row: Any, k: int) -> JointSpec:
    where = {"table": "joint", "nth": k}
    if not isinstance(row, Mapping):
        raise ctx.err("[[joint]] must be a table", **where, field=f"joint[{k + 1}]")
    name = row.get("name")
    label = f"joint[{k + 1}]" if not isinstance(name, str) else f"joint '{name}'"
    if not isinstance(name, str) or not name:
        raise ctx.err(
            "every [[joint]] row needs a name (the URDF joint name, or any name for DH rows)",
            **where,
            key="name",
            field=f"{label}.name",
        )
    _check_keys(ctx, row, _JOINT_KEYS, **where, prefix=label)
    rigid = row.get("rigid", False)
    if not isinstance(rigid, bool):
        raise ctx.err(
            f"rigid must be true or false, got {rigid!r}", **where, key="rigid", field=label
        )
    values = {key: row[key] for key in ("N", "K_c", "J_m", "D_c") if key in row}
    for key in ("N", "J_m"):
        if key not in values:
            meta = JointSpec.__dataclass_fields__[key].metadata
            raise ctx.err(
                f"missing required field ({meta['doc']}, {meta['unit']})",
                **where,
                field=f"{label}.{key}",
            )
    drive = None
    if "drive" not in row:
        raise ctx.err(
            "missing [joint.drive] table (T_max, counts_per_rev, max_speed)",
            **where,
            field=f"{label}.drive",
            hint="add a [joint.drive] table right after this [[joint]] row",
        )
    dtab = row["drive"]
    if not isinstance(dtab, Mapping):
        raise ctx.err("drive must be a table", **where, key="drive", field=f"{label}.drive")
    _check_keys(ctx, dtab, _DRIVE_KEYS, **where, prefix=f"{label}.drive")
    try:
        for key in ("T_max", "counts_per_rev", "max_speed"):
            if key not in dtab:
                meta = DriveSpec.__dataclass_fields__[key].metadata
                raise ParameterError(
                    f"missing required field ({meta['doc']}, {meta['unit']})", field=f"x.{key}"
                )
        drive = DriveSpec(**dict(dtab))
    except ParameterError as err:
        key = (err.field or "").split(".")[-1]
        raise ctx.err(
            err.message, **where, key=key, field=f"{label}.drive.{key}", hint=err.hint
        ) from None
    friction = fpath = None
    if "friction" in row:
        friction, fpath = _friction_file(ctx, row["friction"], where, label)
    try:
        return JointSpec(
            name=name,
            rigid=rigid,
            drive=drive,
            friction=friction,
            friction_path=fpath,
            **values,
        )
    except ParameterError as err:
        key = (err.field or "").split(".")[-1]
        raise ctx.err(
            err.message, **where, key=key, field=f"{label}.{key}", hint=err.hint
        ) from None


def _friction_file(ctx: _Ctx, value: Any, where: dict, label: str):
    if not isinstance(value, str) or not value:
        raise ctx.err(
            f"friction must be a file name, got {value!r}",
            **where,
            key="friction",
            field=f"{label}.friction",
        )
    p = Path(value)
    if not p.is_absolute():
        p = ctx.path.parent / p
    if not p.is_file():
        raise ctx.err(
            f"friction file {str(p)!r} not found",
            **where,
            key="friction",
            field=f"{label}.friction",
            hint="the path is relative to the robot file",
        )
    ps = load_parameter_file(p, units="rotary")
    secs = [s for s in ps if s.split("_", 1)[0] in ("friction", "classical")]
    if len(secs) != 1:
        raise ParameterError(
            f"a joint's friction file holds one [friction] (LuGre) or [classical] section, "
            f"this one has {len(secs)}",
            path=p,
            field=label + ".friction",
            hint=f"sections found: {', '.join(ps) or 'none'}",
        )
    return ps[secs[0]], p


# -- the robot file -----------------------------------------------------------------------------
_ROBOT_KEYS = {"name", "urdf", "dh", "gravity"}
_TOOL_KEYS = {"link", "xyz"}
_LINK_KEYS = {"a", "alpha", "d", "theta_offset", "mass", "com", "inertia"}
_INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
_TOP_KEYS = {"robot", "tool", "joint", "link", "design", "move", "verify"}
_DESIGN_KEYS = {"pose", "f_gFF", "f_gFB", "f_gOB"}
_MOVE_KEYS = {"start", "goal", "line_end", "t_move", "duration"}
#: Simulated time after the move when ``[move] duration`` is not given [s].
MOVE_REST = 0.2


def load_robot(path: str | Path) -> Robot:
    """Read and validate a robot file (see the module doc).

    Parameters
    ----------
    path
        The robot TOML file.

    Returns
    -------
    Robot
        The chain, its joints and its tool point.

    Raises
    ------
    ParameterError
        Located (file, line, field, hint) for every problem of the robot file or its URDF.
    """
    p = Path(path)
    text = read_user_text(p, what="robot file", hint="check the --robot path", error=ParameterError)
    ctx = _Ctx(p, text)
    data = ctx.data
    ctx.check_tables(
        _TOP_KEYS,
        hint="a robot file has [robot], [tool], [[joint]] rows, for DH [[link]] rows, and "
        "optionally [design], [move] and [verify]",
    )
    rob = data.get("robot")
    if not isinstance(rob, Mapping):
        raise ctx.err("missing [robot] table", field="robot", hint="see the README, 'Your own arm'")
    _check_keys(ctx, rob, _ROBOT_KEYS, table="robot", prefix="robot")
    name = rob.get("name", p.stem)
    if not isinstance(name, str):
        raise ctx.err("robot.name must be a string", table="robot", key="name", field="robot.name")
    if "gravity" not in rob:
        raise ctx.err(
            "missing gravity",
            table="robot",
            field="robot.gravity",
            hint="gravity = [gx, gy, gz] in m/s^2 in the base frame, e.g. [0, 0, -9.81]",
        )
    gravity = _vec3(ctx, rob["gravity"], table="robot", key="gravity", fieldname="robot.gravity")
    rows = data.get("joint", [])
    if not isinstance(rows, list) or not rows:
        raise ctx.err(
            "no [[joint]] rows", field="joint", hint="give one [[joint]] row per moving joint"
        )
    specs = [_parse_joint_row(ctx, r, k) for k, r in enumerate(rows)]
    seen: dict[str, int] = {}
    for k, s in enumerate(specs):
        if s.name in seen:
            raise ctx.err(
                f"joint '{s.name}' has two [[joint]] rows (rows {seen[s.name] + 1} and {k + 1})",
                table="joint",
                nth=k,
                key="name",
                field=f"joint '{s.name}'.name",
            )
        seen[s.name] = k
    tool = data.get("tool", {})
    if not isinstance(tool, Mapping):
        raise ctx.err("[tool] must be a table", table="tool", field="tool")
    _check_keys(ctx, tool, _TOOL_KEYS, table="tool", prefix="tool")
    xyz = (
        _vec3(ctx, tool["xyz"], table="tool", key="xyz", fieldname="tool.xyz")
        if "xyz" in tool
        else np.zeros(3)
    )
    has_urdf, has_dh = "urdf" in rob, "dh" in rob or "link" in data
    if has_urdf == has_dh:
        raise ctx.err(
            "give either [robot] urdf = FILE or [robot] dh = CONVENTION with [[link]] rows"
            + (", not both" if has_urdf else ""),
            table="robot",
            field="robot.urdf",
            hint='urdf = "arm.urdf" (relative to this file), or dh = "standard"/"modified"',
        )
    if has_urdf:
        links, tool_T = _from_urdf(ctx, rob["urdf"], specs, tool)
        source = "urdf"
    else:
        if "link" in tool:
            raise ctx.err(
                "tool.link is for URDF robots; a DH tool point is given in the last link's frame",
                table="tool",
                key="link",
                field="tool.link",
            )
        links = _from_dh_rows(ctx, rob, data.get("link"), specs)
        tool_T = np.eye(4)
        source = f"dh-{rob['dh']}"
    tool_T = tool_T @ _trans(*xyz)
    by_name = {s.name: s for s in specs}
    robot = Robot(
        name=name,
        links=tuple(links),
        joints=tuple(by_name[lk.name] for lk in links),
        gravity=gravity,
        tool_T=tool_T,
        path=p,
        source=source,
    )
    _check_moving_inertia(robot)
    design = _parse_design(ctx, data.get("design"), robot) if "design" in data else None
    move = _parse_move(ctx, data.get("move"), robot) if "move" in data else None
    verify = _parse_verify(ctx, data.get("verify")) if "verify" in data else None
    if design is not None or move is not None or verify is not None:
        robot = replace(robot, design=design, move=move, verify=verify)
    return robot


def _parse_verify(ctx: _Ctx, tab: Any) -> VerifyParams:
    """``[verify]``: the gate's limits, as a parameter file's section (same fields, bounds)."""
    if not isinstance(tab, Mapping):
        raise ctx.err("[verify] must be a table", table="verify", field="verify")
    known = {f.name for f in fields(VerifyParams)}
    ctx.check_keys(tab, known, table="verify", prefix="verify")
    try:
        return VerifyParams(**dict(tab))
    except ParameterError as err:
        key = (err.field or "").split(".")[-1]
        raise ctx.err(
            err.message,
            table="verify",
            key=key if key in tab else None,
            field=f"verify.{key}",
            hint=err.hint,
        ) from None


# -- [design] and [move] -------------------------------------------------------------------------
def _angles(ctx: _Ctx, tab: Mapping, key: str, table: str, robot: Robot) -> tuple[float, ...]:
    try:
        vals = ctx.vector(tab[key], robot.n, field=f"{table}.{key}", table=table, key=key)
    except ParameterError as err:
        err.hint = f"one angle [rad] per joint, base to tip: {', '.join(robot.joint_names)}"
        err.args = (str(err),)
        raise
    return tuple(vals)


def _parse_design(ctx: _Ctx, tab: Any, robot: Robot) -> DesignSpec:
    """``[design]``: the pose and the three design frequencies (one, or one per joint)."""
    if not isinstance(tab, Mapping):
        raise ctx.err("[design] must be a table", table="design", field="design")
    _check_keys(ctx, tab, _DESIGN_KEYS, table="design", prefix="design")
    for key in ("pose", *sorted(_DESIGN_KEYS - {"pose"})):
        if key not in tab:
            what = (
                "the design pose [rad], one load angle per joint"
                if key == "pose"
                else (f"{key} [Hz], one for all joints or one per joint")
            )
            raise ctx.err(f"missing {key}: {what}", table="design", field=f"design.{key}")
    pose = _angles(ctx, tab, "pose", "design", robot)
    cols = []
    for key in ("f_gFF", "f_gFB", "f_gOB"):
        v = tab[key]
        where = {"table": "design", "key": key, "field": f"design.{key}"}
        hint = f"one frequency [Hz] > 0, or a list of {robot.n} (one per joint)"
        if isinstance(v, list):
            if len(v) != robot.n:
                raise ctx.err(
                    f"{key} lists {len(v)} frequencies for {robot.n} joints", **where, hint=hint
                )
            vals = [ctx.number(x, positive=True, hint=hint, default_line=1, **where) for x in v]
        else:
            vals = [ctx.number(v, positive=True, hint=hint, default_line=1, **where)] * robot.n
        cols.append(vals)
    freqs = tuple(tuple(r) for r in zip(*cols, strict=True))
    lines = {k: ctx.line("design", k) for k in _DESIGN_KEYS}
    lines["design"] = ctx.line("design")
    return DesignSpec(pose, freqs, lines)  # type: ignore[arg-type]


def _parse_move(ctx: _Ctx, tab: Any, robot: Robot) -> MoveSpec:
    """``[move]``: start pose, joint target and/or tool-line end point, durations."""
    if not isinstance(tab, Mapping):
        raise ctx.err("[move] must be a table", table="move", field="move")
    _check_keys(ctx, tab, _MOVE_KEYS, table="move", prefix="move")
    if "goal" not in tab and "line_end" not in tab:
        raise ctx.err(
            "[move] needs goal (a joint-space target [rad]) and/or line_end (a tool-line end "
            "point [m])",
            table="move",
            field="move",
            hint="goal = [one angle per joint], line_end = [x, y, z] in the base frame",
        )
    start = _angles(ctx, tab, "start", "move", robot) if "start" in tab else None
    goal = _angles(ctx, tab, "goal", "move", robot) if "goal" in tab else None
    line_end = None
    if "line_end" in tab:
        line_end = tuple(
            ctx.vector(tab["line_end"], 3, field="move.line_end", table="move", key="line_end")
        )
    if "t_move" not in tab:
        raise ctx.err("missing t_move [s], the move's duration", table="move", field="move.t_move")
    t_move = ctx.number(
        tab["t_move"], field="move.t_move", table="move", positive=True, default_line=1
    )
    duration = t_move + MOVE_REST
    if "duration" in tab:
        duration = ctx.number(
            tab["duration"],
            field="move.duration",
            table="move",
            lo=t_move,
            hi=60.0,
            hint="the simulated time [s], at least t_move (and at most 60 s)",
            default_line=1,
        )
    lines = {k: ctx.line("move", k) for k in _MOVE_KEYS}
    lines["move"] = ctx.line("move")
    return MoveSpec(start, goal, line_end, t_move, duration, lines)


def _check_moving_inertia(robot: Robot) -> None:
    """Refuse a chain whose mass matrix is singular at q = 0 (a joint that moves nothing)."""
    from .chain import chain_functions  # the model is built from the validated robot

    M = np.array(chain_functions(robot)["M"](np.zeros(robot.n)))
    for k in range(robot.n):
        # The joint moves nothing if its column of M vanishes (all outer bodies have no
        # inertia about its axis): the forward dynamics would divide by zero.
        if not np.any(np.abs(M[:, k]) > 1e-12 * max(1.0, float(np.max(np.abs(M))))):
            lk = robot.links[k]
            raise ParameterError(
                f"joint '{lk.name}' moves no inertia: the bodies beyond it have zero mass and "
                "zero inertia about its axis, so the mass matrix is singular",
                path=robot.path,
                line=lk.line,
                field=f"joint '{lk.name}'",
                hint="give the link beyond it a mass and inertia (<inertial> in the URDF)",
            )
    ev = np.linalg.eigvalsh(M)
    if ev[0] <= 1e-12 * ev[-1]:
        raise ParameterError(
            f"the mass matrix at q = 0 is singular (eigenvalues {ev.tolist()})",
            path=robot.path,
            field="link inertias",
            hint="check the masses and inertias: some joints move no inertia independently",
        )


# -- DH ----------------------------------------------------------------------------------------
def _dh_factors(convention: str, a: float, alpha: float, d: float):
    """Return (A, B) of a revolute DH row about z: T = A Rz(q + offset) B."""
    if convention == "standard":
        return np.eye(4), _snap(_trans(0, 0, d) @ _trans(a, 0, 0) @ _rot_x(alpha))
    return _snap(_rot_x(alpha) @ _trans(a, 0, 0)), _trans(0, 0, d)


def robot_from_dh(
    rows: Sequence[Mapping[str, Any]],
    joints: Sequence[JointSpec],
    *,
    convention: str,
    gravity: Sequence[float],
    tool_xyz: Sequence[float] = (0.0, 0.0, 0.0),
    name: str = "dh-robot",
) -> Robot:
    """Build a :class:`Robot` from DH rows in memory (same keys as ``[[link]]``).

    Parameters
    ----------
    rows
        One mapping per link with the keys of a ``[[link]]`` row.
    joints
        One :class:`JointSpec` per row.
    convention
        ``"standard"`` or ``"modified"`` (Craig) DH.
    gravity
        ``[gx, gy, gz]`` [m/s^2] in the base frame.
    tool_xyz
        The tool point in the last link's frame [m].
    name
        The robot's name.

    Returns
    -------
    Robot
        The validated chain.

    Raises
    ------
    ParameterError
        For an unknown convention, a bad inertia, or a row count that differs from the joints.
    """
    if convention not in DH_CONVENTIONS:
        raise ParameterError(f"unknown DH convention {convention!r}", field="robot.dh")
    if len(rows) != len(joints):
        raise ParameterError(f"{len(rows)} DH rows for {len(joints)} joints", field="link")
    links = []
    for row, js in zip(rows, joints, strict=True):
        A, B = _dh_factors(convention, row.get("a", 0.0), row.get("alpha", 0.0), row.get("d", 0.0))
        inertia = _inertia_matrix(*(row.get("inertia", {}).get(k, 0.0) for k in _INERTIA_KEYS))
        why = _inertia_problem(inertia)
        if why or row["mass"] < 0:
            raise ParameterError(why or "negative mass", field=f"link '{js.name}'")
        body = Body(float(row["mass"]), np.array(row.get("com", (0, 0, 0)), float), inertia)
        links.append(
            ChainLink(js.name, A, np.array([0.0, 0.0, 1.0]), B, row.get("theta_offset", 0.0), body)
        )
    robot = Robot(
        name=name,
        links=tuple(links),
        joints=tuple(joints),
        gravity=np.asarray(gravity, float),
        tool_T=_trans(*tool_xyz),
        source=f"dh-{convention}",
    )
    _check_moving_inertia(robot)
    return robot


def _from_dh_rows(ctx: _Ctx, rob: Mapping, rows: Any, specs: list[JointSpec]) -> list[ChainLink]:
    conv = rob.get("dh")
    if conv not in DH_CONVENTIONS:
        raise ctx.err(
            f"unknown or missing DH convention {conv!r}",
            table="robot",
            key="dh",
            field="robot.dh",
            hint='dh = "standard" (Rz Tz Tx Rx, frame at the distal joint) or "modified" '
            "(Craig: Rx Tx Rz Tz, frame at the link's own joint)",
        )
    if not isinstance(rows, list) or not rows:
        raise ctx.err("a DH robot needs [[link]] rows", field="link", hint="one row per joint")
    if len(rows) != len(specs):
        raise ctx.err(
            f"{len(rows)} [[link]] rows but {len(specs)} [[joint]] rows",
            table="link",
            nth=min(len(rows), len(specs)) - 1 if len(rows) > len(specs) else None,
            field="link",
            hint="DH link k is moved by the k-th [[joint]] row: give one of each per joint",
        )
    links = []
    for k, (row, js) in enumerate(zip(rows, specs, strict=True)):
        where = {"table": "link", "nth": k}
        label = f"link[{k + 1}]"
        if not isinstance(row, Mapping):
            raise ctx.err("[[link]] must be a table", **where, field=label)
        _check_keys(ctx, row, _LINK_KEYS, **where, prefix=label)
        vals = {
            key: _num(ctx, row.get(key, 0.0), **where, key=key, fieldname=f"{label}.{key}")
            for key in ("a", "alpha", "d", "theta_offset")
        }
        if "mass" not in row:
            raise ctx.err("missing mass [kg]", **where, field=f"{label}.mass")
        mass = _num(ctx, row["mass"], **where, key="mass", fieldname=f"{label}.mass", nonneg=True)
        com = (
            _vec3(ctx, row["com"], **where, key="com", fieldname=f"{label}.com")
            if "com" in row
            else np.zeros(3)
        )
        itab = row.get("inertia")
        if not isinstance(itab, Mapping):
            raise ctx.err(
                "missing inertia table",
                **where,
                key="inertia",
                field=f"{label}.inertia",
                hint="inertia = { ixx = ..., iyy = ..., izz = ..., ixy = 0, ixz = 0, iyz = 0 } "
                "in kg m^2 about the centre of mass",
            )
        _check_keys(ctx, itab, set(_INERTIA_KEYS), **where, prefix=f"{label}.inertia")
        ivals = [
            _num(ctx, itab.get(key, 0.0), **where, key="inertia", fieldname=f"{label}.inertia")
            for key in _INERTIA_KEYS
        ]
        inertia = _inertia_matrix(*ivals)
        why = _inertia_problem(inertia)
        if why:
            raise ctx.err(why, **where, key="inertia", field=f"{label}.inertia")
        body = Body(mass, com, inertia)
        if body.is_zero():
            raise ctx.err(
                "zero mass and zero inertia: the link moves nothing",
                **where,
                key="mass",
                field=f"{label}.mass",
                hint="give the link's mass, centre of mass and inertia",
            )
        A, B = _dh_factors(conv, vals["a"], vals["alpha"], vals["d"])
        links.append(
            ChainLink(
                js.name,
                A,
                np.array([0.0, 0.0, 1.0]),
                B,
                vals["theta_offset"],
                body,
                ctx.line("link", nth=k),
            )
        )
    return links


# -- URDF ----------------------------------------------------------------------------------------
def _urdf_lines(path: Path) -> dict[tuple[str, str], int]:
    """Source lines of the ``<joint>`` and ``<link>`` elements, for located messages."""
    from lxml import etree

    try:
        tree = etree.parse(str(path))
    except etree.XMLSyntaxError as err:
        line = err.position[0] if err.position else None
        raise ParameterError(
            f"the URDF is not well-formed XML: {err.msg}", path=path, line=line
        ) from None
    out = {}
    for el in tree.getroot().iter("joint", "link"):
        if el.get("name") is not None:
            out[(el.tag, el.get("name"))] = el.sourceline
    return out


def _from_urdf(ctx: _Ctx, value: Any, specs: list[JointSpec], tool: Mapping):
    import yourdfpy

    if not isinstance(value, str) or not value:
        raise ctx.err(
            f"urdf must be a file name, got {value!r}",
            table="robot",
            key="urdf",
            field="robot.urdf",
        )
    upath = Path(value)
    if not upath.is_absolute():
        upath = ctx.path.parent / upath
    if not upath.is_file():
        raise ctx.err(
            f"URDF file {str(upath)!r} not found",
            table="robot",
            key="urdf",
            field="robot.urdf",
            hint="the path is relative to the robot file",
        )
    lines = _urdf_lines(upath)
    try:
        model = yourdfpy.URDF.load(
            str(upath),
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
        )
    except (AttributeError, KeyError, ValueError, TypeError) as err:
        raise ParameterError(
            f"the URDF cannot be read: {err}",
            path=upath,
            hint="check that every <joint> has <parent link=...> and <child link=...>",
        ) from None
    urdf = model.robot

    def jerr(msg, j, hint=None):
        return ParameterError(
            msg, path=upath, line=lines.get(("joint", j.name)), field=f"joint '{j.name}'", hint=hint
        )

    link_names = {lk.name for lk in urdf.links}
    child_of: dict[str, Any] = {}
    for j in urdf.joints:
        for end in (j.parent, j.child):
            if end not in link_names:
                raise jerr(f"joint '{j.name}' names an unknown link '{end}'", j)
        if j.child in child_of:
            raise jerr(f"link '{j.child}' is the child of two joints", j)
        child_of[j.child] = j
        if j.type == "prismatic":
            raise jerr(
                "prismatic joints are not supported yet (servoforge models revolute joints "
                "driven through a gear spring)",
                j,
                hint='make it type="fixed" at a chosen position to model the link as rigid',
            )
        if j.type not in ("revolute", "continuous", "fixed"):
            raise jerr(
                f"joint type '{j.type}' is not supported",
                j,
                hint="a serial arm of revolute/continuous joints; fixed joints are merged",
            )
        if j.mimic is not None:
            raise jerr("mimic joints are not supported", j)
    roots = [n for n in link_names if n not in child_of]
    if len(roots) != 1:
        raise ParameterError(
            f"the URDF has {len(roots)} root links ({', '.join(sorted(roots))}), not one",
            path=upath,
            hint="every link but the base must be the child of exactly one joint",
        )
    root = roots[0]

    # owner[link] = (moving joint name or None for the base, T from owner frame to link frame)
    owner: dict[str, tuple[str | None, np.ndarray]] = {root: (None, np.eye(4))}
    children: dict[str, list] = {}
    for j in urdf.joints:
        children.setdefault(j.parent, []).append(j)
    order: list[Any] = []  # moving joints, base to tip
    A_of: dict[str, np.ndarray] = {}  # constant transform from the owner frame to the joint
    stack = [root]
    while stack:
        ln = stack.pop()
        own, T = owner[ln]
        for j in children.get(ln, []):
            origin = _snap(j.origin if j.origin is not None else np.eye(4))
            if j.type == "fixed":
                owner[j.child] = (own, _snap(T @ origin))
            else:
                prev = order[-1].name if order else None
                if own != prev:
                    raise jerr(
                        "the moving joints do not form one serial chain: this joint branches "
                        f"off {'the base' if own is None else repr(own)}",
                        j,
                        hint="servoforge models serial arms; make the side branch's joints fixed",
                    )
                order.append(j)
                owner[j.child] = (j.name, np.eye(4))
                A_of[j.name] = _snap(T @ origin)
            stack.append(j.child)
    if not order:
        raise ParameterError("the URDF has no revolute or continuous joint", path=upath)

    # Bodies: every link's inertial, merged into the frame of the joint that moves it.
    parts: dict[str | None, list] = {}
    for lk in urdf.links:
        own, T = owner[lk.name]
        ine = lk.inertial
        if ine is None or ine.mass is None:
            continue
        mass = float(ine.mass)
        Tin = T @ (ine.origin if ine.origin is not None else np.eye(4))
        I = np.asarray(ine.inertia, float) if ine.inertia is not None else np.zeros((3, 3))
        line = lines.get(("link", lk.name))
        if not math.isfinite(mass) or mass < 0:
            raise ParameterError(
                f"link '{lk.name}' has mass {mass!r} kg", path=upath, line=line, field=lk.name
            )
        why = _inertia_problem(I)
        if why:
            raise ParameterError(
                f"link '{lk.name}': {why}",
                path=upath,
                line=line,
                field=f"link '{lk.name}'.inertia",
            )
        R = Tin[:3, :3]
        parts.setdefault(own, []).append((mass, Tin[:3, 3].copy(), R @ I @ R.T))

    names = {s.name for s in specs}
    for j in order:
        if j.name not in names:
            raise jerr(
                f"the URDF joint '{j.name}' has no [[joint]] row in the robot file",
                j,
                hint=f'add a [[joint]] row with name = "{j.name}" to {ctx.path}',
            )
    moving = {j.name for j in order}
    for k, s in enumerate(specs):
        if s.name not in moving:
            fixed = any(j.name == s.name for j in urdf.joints)
            raise ctx.err(
                f"[[joint]] '{s.name}' is "
                + ("a fixed joint of the URDF" if fixed else "not a joint of the URDF"),
                table="joint",
                nth=k,
                key="name",
                field=f"joint '{s.name}'.name",
                hint=f"moving URDF joints: {', '.join(j.name for j in order)}",
            )

    links = []
    for j in order:
        body_parts = parts.get(j.name, [])
        body = _merge(body_parts) if body_parts else Body(0.0, np.zeros(3), np.zeros((3, 3)))
        if body.is_zero() and j is order[-1]:
            raise jerr(
                f"the link moved by '{j.name}' (with the links fixed to it) has zero mass and "
                "zero inertia",
                j,
                hint="give it an <inertial> with a mass and inertia",
            )
        axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), float)
        norm = float(np.linalg.norm(axis))
        if not math.isfinite(norm) or norm == 0:
            raise jerr(f"joint '{j.name}' has a zero axis", j)
        axis = axis / norm
        axis[np.abs(axis) < _SNAP] = 0.0
        links.append(
            ChainLink(
                j.name, A_of[j.name], axis, np.eye(4), 0.0, body, lines.get(("joint", j.name))
            )
        )

    tool_link = tool.get("link", order[-1].child)
    if not isinstance(tool_link, str) or tool_link not in owner:
        raise ctx.err(
            f"tool.link {tool_link!r} is not a link of the URDF",
            table="tool",
            key="link",
            field="tool.link",
            hint=f"links: {', '.join(sorted(link_names))}",
        )
    own, T = owner[tool_link]
    if own != order[-1].name:
        raise ctx.err(
            f"tool.link '{tool_link}' is not carried by the last joint '{order[-1].name}'",
            table="tool",
            key="link",
            field="tool.link",
            hint="the tool point is on the last moving link or a link fixed to it",
        )
    return links, T
