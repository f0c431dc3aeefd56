"""The servo-rate controller as a static, re-entrant C library (interpolator + controller).

:func:`generate_library` writes, for a controller given as CasADi Functions with the agreed
signature (``init(theta_m[n]) -> state``, ``step(state, theta_aref[n], theta_m[n]) ->
(next_state, T_ref[n], diag)``; ``n`` axes, ``SF_N_AXES``, 2 for the thesis arm) and the
streaming interpolator of :func:`servoforge.design.interp.build_stream`:

``<prefix>_kernels.c/.h``
    CasADi's code for four kernel Functions (:func:`kernel_functions`), made float-clean by
    :mod:`.floatclean` in single precision; each kernel returns 1 when one of its outputs is
    NaN or infinite (:func:`.floatclean.finite_guard`), which the API layer treats as a fault;
``<prefix>_params.h``
    the constants (rates, resolutions, limits, memory sizes) with their provenance;
``<prefix>_ctrl.c/.h``
    the API layer, rendered from ``codegen/c_templates/ctrl.c.in``/``ctrl.h.in``:
    ``init``/``reset``/``step``, the 2 ms point protocol, underrun, safety.

The interpolator's positions are relative to an integer origin (the last point, in command
counts) that moves with every point, so its state holds only small numbers in either
precision; measured angles are ``origin + (counts - origin) * rad_per_count`` with the
difference taken modulo 2^32. The controller receives the measured motor angles relative to
the encoder origin of ``init``/``reset`` (``(counts - origin) * rad_per_count``) and that
origin; a controller with a relative form (``step_rel``, e.g. the MFC's) keeps its angle states
relative to it, so single precision never holds a large absolute motor angle.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from ..design.interp import Q1, Q2, XS, InterpConfig, build_stream
from .floatclean import explicit_truth, finite_guard, float_clean
from .templating import render

__all__ = [
    "ControllerFunctions",
    "LibraryConfig",
    "Kernels",
    "GeneratedLibrary",
    "STRICT_API_FLAGS",
    "KERNEL_EXTRA_FLAGS",
    "SINGLE_KERNEL_FLAGS",
    "CORTEX_M4_FLAGS",
    "DEFAULT_MAX_SPEED",
    "kernel_functions",
    "generate_library",
    "compile_library",
    "find_compiler",
    "servoforge_version",
]

#: Flags for every C file of the library (API layer: nothing suppressed).
STRICT_API_FLAGS: tuple[str, ...] = (
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Werror",
    "-Wshadow",
    "-Wdouble-promotion",
    "-Wfloat-conversion",
)
#: Added for the CasADi kernels only: their fixed signature f(arg, res, iw, w, mem).
KERNEL_EXTRA_FLAGS: tuple[str, ...] = ("-Wno-unused-parameter",)
#: Added for the single-precision kernels: a division by a constant becomes a multiplication
#: by its (compile-time) reciprocal, <= 1 ulp different; the M4F's vdiv.f32 takes 14 cycles
#: (65 per step of the thesis MFC otherwise: 23 % instead of 27 % of the tick). IEEE
#: semantics otherwise (NaN/Inf kept). The double build divides exactly.
SINGLE_KERNEL_FLAGS: tuple[str, ...] = ("-freciprocal-math",)
#: In both C files: the finiteness checks (``x - x``, a finite sum of outputs) need IEEE
#: NaN/Inf, which -ffast-math, -Ofast and -ffinite-math-only let the compiler assume away
#: (the checks would then silently pass everything): such a build stops here.
IEEE_GUARD = (
    "/* the NaN/Inf checks need IEEE arithmetic: -ffast-math, -Ofast and -ffinite-math-only\n"
    " * let the compiler drop them */\n"
    "#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__)\n"
    '#error "servoforge: build without -ffast-math/-Ofast/-ffinite-math-only (NaN/Inf checks)"\n'
    "#endif\n"
)
#: Cortex-M4F with its single-precision FPU (STM32F4 class, 168 MHz).
CORTEX_M4_FLAGS: tuple[str, ...] = (
    "-mcpu=cortex-m4",
    "-mfpu=fpv4-sp-d16",
    "-mfloat-abi=hard",
    "-mthumb",
    "-O2",
)


#: The most axes one library instance runs (the ``sat`` bit mask of ``sf_output`` is 32 bits).
MAX_AXES: int = 32

#: Motor speed assumed when ``[drive_*] max_speed`` is absent [rad/s]: 6000 rpm, the top of
#: common industrial AC servo motors; the encoder-jump limit is twice its change per tick.
DEFAULT_MAX_SPEED: float = 6000 * 2 * math.pi / 60


def servoforge_version() -> str:
    """Return the installed servoforge version (written into every generated header)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("servoforge")
    except PackageNotFoundError:  # pragma: no cover - source tree without install
        return "unknown"


@dataclass(frozen=True)
class ControllerFunctions:
    """A discrete servo-rate controller as CasADi Functions (the MFC design's interface).

    Attributes
    ----------
    init
        ``init(theta_m[n]) -> state[n_state]``: bumpless start at the measured motor angles
        (``n`` axes, :attr:`n_axes`, from the Functions' sizes).
    step
        ``step(state, theta_aref[n], theta_m[n]) -> (next_state, T_ref[n], diag)``: one tick;
        ``theta_aref`` link angle references [rad], ``theta_m`` motor angles [rad], ``T_ref``
        motor torque references [N m].
    n_state, diag_names
        State size and the names of the ``diag`` entries.
    description
        One line for the generated headers (what design this is).
    step_rel, init_rel
        Optional relative form: ``step_rel(state, dtheta_aref, dtheta_m, origin)`` with
        ``dtheta_m = theta_m - origin`` (motor side), ``dtheta_aref = theta_aref - origin /
        gear`` (link side) and ``init_rel(origin) -> state`` (at rest at the origin); used
        by the library when given (:class:`servoforge.design.mfc.DiscreteController`).
    unsat_diag
        Names of the ``diag`` entries (one per axis) that hold the controller's torque
        *before* its own limit, for a controller that limits its torque itself (the MFC:
        ``T_cmdL``, ``T_cmdU``; the n-axis MFC: ``T_cmd_<joint>``); the library's saturation
        flags (``sat``, ``SF_ST_SAT_L/U``) then come from them (the API layer's own clamp
        never fires on an already limited torque). None: the controller does not limit; only
        the API layer's clamp sets the flags.
    """

    init: ca.Function
    step: ca.Function
    n_state: int
    diag_names: tuple[str, ...]
    description: str = ""
    step_rel: ca.Function | None = None
    init_rel: ca.Function | None = None
    unsat_diag: tuple[str, ...] | None = None

    @property
    def n_axes(self) -> int:
        """The number of axes (the size of ``theta_m`` and ``T_ref``)."""
        return int(self.step.numel_in(2))

    def __post_init__(self) -> None:
        s, i = self.step, self.init
        if s.n_in() != 3 or s.n_out() != 3 or i.n_in() != 1 or i.n_out() != 1:
            raise ValueError("step must be (state, theta_aref, theta_m) -> (state, T_ref, diag)")
        if s.numel_in(0) != self.n_state or s.numel_out(0) != self.n_state:
            raise ValueError(f"step's state must have {self.n_state} elements")
        if i.numel_out(0) != self.n_state:
            raise ValueError(f"init must return {self.n_state} state elements")
        n = s.numel_in(2)
        if not 1 <= n <= MAX_AXES or s.numel_in(1) != n or s.numel_out(1) != n:
            raise ValueError(
                f"theta_aref, theta_m and T_ref must have the same number of elements (1 to "
                f"{MAX_AXES} axes), got {s.numel_in(1)}, {n}, {s.numel_out(1)}"
            )
        if s.numel_out(2) != len(self.diag_names):
            raise ValueError(f"diag has {s.numel_out(2)} entries, {len(self.diag_names)} names")
        if self.unsat_diag is not None and not set(self.unsat_diag) <= set(self.diag_names):
            raise ValueError(f"unsat_diag {self.unsat_diag} are not diag entries")
        if self.unsat_diag is not None and len(self.unsat_diag) != n:
            raise ValueError(f"unsat_diag needs one entry per axis ({n}), got {self.unsat_diag}")

    @classmethod
    def from_discrete(cls, dc, description: str = "") -> ControllerFunctions:
        """Take the Functions of a discrete controller object.

        From an object with ``.init``, ``.step``, ``.n_state``, ``.diag_names``
        (:class:`servoforge.design.mfc.DiscreteController`, or the n-axis
        :class:`servoforge.design.mfc.nlink.RobotController`); the diag entries of its torque
        before its own limit (saturation flags) from ``.unsat_torque_diag`` if it has one.
        """
        unsat = getattr(dc, "unsat_torque_diag", None)
        if unsat is None and hasattr(dc, "design") and hasattr(dc.design, "joints"):
            # the n-axis MFC: each joint's T_cmd is limited at its drive's T_max (if it has one)
            if all(math.isfinite(j.T_max) for j in dc.design.joints):
                unsat = tuple(f"T_cmd_{name}" for name in dc.design.names)
        return cls(
            dc.init,
            dc.step,
            int(dc.n_state),
            tuple(dc.diag_names),
            description,
            getattr(dc, "step_rel", None),
            getattr(dc, "init_rel", None),
            None if unsat is None else tuple(unsat),
        )


@dataclass(frozen=True)
class LibraryConfig:
    """What the library needs besides the controller (all SI; axis 0 (link L) first).

    Every per-axis field is a sequence of one number per axis (two for the thesis arm, the
    defaults); all of them must have the same length, :attr:`n_axes`.

    Attributes
    ----------
    interp
        Interpolator settings (``Ts`` is the controller's tick).
    rad_per_count_motor
        Motor encoder resolution [rad/count], > 0.
    rad_per_count_cmd
        Link-side command resolution [rad/count], > 0 (default: one motor count seen through
        the gear, ``rad_per_count_motor / N``).
    torque_limit
        Saturation of the torque references [N m], > 0.
    max_cmd_step
        Largest accepted change between consecutive points [rad, link side], > 0.
    max_speed
        Largest motor speed [rad/s] (``[drive_*] max_speed``), > 0; default
        :data:`DEFAULT_MAX_SPEED` (6000 rpm, the top of common industrial AC servo motors).
    max_enc_step
        Largest plausible motor encoder change within one tick [counts] (a larger one is an
        encoder fault): one int for all axes, one per axis, or None (default):
        ``max_speed x Ts x 2`` in counts, twice the largest change a motor at its top speed makes.
    safe_action
        ``"zero"`` (zero torque on a fault) or ``"hold"`` (hold the last torque and request
        the brake: zero torque drops a gravity-loaded arm).
    precision
        ``"double"`` or ``"single"``.
    provenance
        Lines written at the top of the parameters header (preset, design, files).
    prefix
        C identifier prefix of the library (``sf``).
    axis_names
        Names of the axes for the headers' comments (default: ``L``, ``U`` for two axes,
        ``0``, ``1``, ... otherwise).
    ref_origin_from_counts
        True: the relative controller's reference origin ``cmd_org_rad - enc_org_rad / N``
        (link side, relative to the encoder origin) is computed from the count difference
        ``(cmd_org - enc_org) x rad_per_count_cmd``, one rounding of a small number, instead
        of from the two absolute angles (each rounded: 1 ulp of a 1.5 rad link angle is
        1.2e-7 rad in single precision, a torque error of the feedback's stiffness times
        that). Needs the default command resolution (one motor count through the gear) and
        a controller with a relative form. False (the thesis arm's library so far): from the
        angles.
    """

    interp: InterpConfig = field(default_factory=InterpConfig)
    rad_per_count_motor: tuple[float, ...] = (2 * math.pi / 2**17, 2 * math.pi / 2**17)
    rad_per_count_cmd: tuple[float, ...] | None = None
    gear: tuple[float, ...] = (1.0, 1.0)
    torque_limit: tuple[float, ...] = (1.0, 1.0)
    max_cmd_step: tuple[float, ...] = (0.05, 0.05)
    max_speed: tuple[float, ...] | None = None
    max_enc_step: int | tuple[int, ...] | None = None
    axis_names: tuple[str, ...] | None = None
    ref_origin_from_counts: bool = False
    safe_action: str = "zero"
    precision: str = "double"
    provenance: tuple[str, ...] = ()
    prefix: str = "sf"

    def __post_init__(self) -> None:
        if self.precision not in ("double", "single"):
            raise ValueError(f"precision must be 'double' or 'single', got {self.precision!r}")
        if self.safe_action not in ("zero", "hold"):
            raise ValueError(f"safe_action must be 'zero' or 'hold', got {self.safe_action!r}")
        if not re.fullmatch(r"[a-z][a-z0-9_]{0,15}", self.prefix):
            raise ValueError(f"prefix must be a short lower-case C identifier, got {self.prefix!r}")
        n = len(self.torque_limit)
        if not 1 <= n <= MAX_AXES:
            raise ValueError(f"1 to {MAX_AXES} axes, got {n} torque limits")
        for name in ("rad_per_count_motor", "gear", "torque_limit", "max_cmd_step"):
            v = getattr(self, name)
            if len(v) != n or not all(math.isfinite(x) and x > 0 for x in v):
                raise ValueError(f"{name} must be {n} positive finite numbers, got {v!r}")
        if self.rad_per_count_cmd is not None and (
            len(self.rad_per_count_cmd) != n
            or not all(math.isfinite(x) and x > 0 for x in self.rad_per_count_cmd)
        ):
            raise ValueError(f"rad_per_count_cmd must be {n} positive numbers")
        if self.max_speed is not None and (
            len(self.max_speed) != n or not all(math.isfinite(x) and x > 0 for x in self.max_speed)
        ):
            raise ValueError(f"max_speed must be {n} positive numbers, got {self.max_speed!r}")
        if self.max_enc_step is not None:
            m = self.max_enc_step
            m = (m,) * n if isinstance(m, int) else tuple(m)
            if len(m) != n or not all(isinstance(x, int) and 0 < x < 2**31 for x in m):
                raise ValueError(f"max_enc_step must be one or {n} positive int32")
        if self.ref_origin_from_counts and self.rad_per_count_cmd is not None:
            raise ValueError(
                "ref_origin_from_counts needs the default command resolution (one motor count "
                "through the gear): rad_per_count_cmd must be None"
            )
        if self.axis_names is not None and len(self.axis_names) != n:
            raise ValueError(f"axis_names must name the {n} axes, got {self.axis_names!r}")

    @property
    def n_axes(self) -> int:
        """The number of axes (``SF_N_AXES``)."""
        return len(self.torque_limit)

    @property
    def names(self) -> tuple[str, ...]:
        """The axes' names (``axis_names``, else L/U for two axes, else their indices)."""
        if self.axis_names is not None:
            return tuple(self.axis_names)
        return ("L", "U") if self.n_axes == 2 else tuple(str(k) for k in range(self.n_axes))

    @property
    def macro_suffixes(self) -> tuple[str, ...]:
        """Suffixes of the per-axis macros: ``_L``, ``_U`` for two axes, else ``_0``, ``_1``, ..."""
        return ("L", "U") if self.n_axes == 2 else tuple(str(k) for k in range(self.n_axes))

    @property
    def max_enc_counts(self) -> tuple[int, ...]:
        """The encoder-jump limits [counts per tick], one per axis (see ``max_enc_step``)."""
        m = self.max_enc_step
        if m is not None:
            return (m,) * self.n_axes if isinstance(m, int) else tuple(int(x) for x in m)
        w = self.max_speed or (DEFAULT_MAX_SPEED,) * self.n_axes
        return tuple(
            max(1, min(2**31 - 1, math.ceil(2 * v * self.interp.Ts / r)))
            for v, r in zip(w, self.rad_per_count_motor, strict=True)
        )

    @property
    def max_enc_note(self) -> str:
        """Where :attr:`max_enc_counts` comes from (for headers and reports)."""
        if self.max_enc_step is not None:
            return "given (max_enc_step)"
        if self.max_speed is not None:
            w = ", ".join(f"{v:g}" for v in self.max_speed)
            return f"2 x max_speed ({w} rad/s, [drive_*] or [joint.drive]) x Ts, rounded up"
        return f"2 x {DEFAULT_MAX_SPEED:.4g} rad/s (6000 rpm, default: no [drive_*] max_speed) x Ts"

    @property
    def cmd_resolution(self) -> tuple[float, ...]:
        """Link-side rad per command count."""
        if self.rad_per_count_cmd is not None:
            return tuple(self.rad_per_count_cmd)
        return tuple(r / n for r, n in zip(self.rad_per_count_motor, self.gear, strict=True))

    @property
    def max_cmd_counts(self) -> tuple[int, ...]:
        """``max_cmd_step`` in command counts (rounded down, at least 1)."""
        return tuple(
            max(1, min(2**31 - 1, int(s / r)))
            for s, r in zip(self.max_cmd_step, self.cmd_resolution, strict=True)
        )

    @property
    def real(self) -> str:
        """The C type: ``double`` or ``float``."""
        return "float" if self.precision == "single" else "double"


@dataclass(frozen=True)
class Kernels:
    """The four CasADi Functions the library is generated from (double, Python-callable).

    ``init(theta_m[n], x0[n]) -> (s_int, s_ctl)``; ``iinit(x0[n]) -> s_int``;
    ``update(s_int, x[n], rest[n], end) -> s_int`` (the interpolator's update);
    ``tick(s_int, i, org[n], s_ctl, dtheta_m[n], m_org[n]) -> (s_ctl, T_ref, diag,
    theta_aref, v, a)``: sample ``i`` of the segment, ``theta_aref = org + x`` and one
    controller step at the motor angles ``m_org + dtheta_m`` (``init``'s ``theta_m`` is the
    origin ``m_org``).
    """

    init: ca.Function
    iinit: ca.Function
    update: ca.Function
    tick: ca.Function
    n_int: int
    n_ctl: int
    n_diag: int
    n_axes: int = 2

    @property
    def functions(self) -> list[ca.Function]:
        """The four kernels in the order the library declares them."""
        return [self.init, self.iinit, self.update, self.tick]


def _sx_call(f: ca.Function, args: Sequence) -> list:
    """Call ``f`` on SX arguments (expanding an MX Function), outputs as dense SX."""
    if not f.is_a("SXFunction"):
        f = f.expand()
    outs = f(*args)
    outs = outs if isinstance(outs, tuple | list) else [outs]
    return [ca.densify(o) for o in outs]


def kernel_functions(
    ctrl: ControllerFunctions,
    interp: InterpConfig,
    prefix: str = "sf",
    *,
    friction=None,
    gear: Sequence[float] | None = None,
    ref_org: bool = False,
) -> Kernels:
    """Compose the interpolator and the controller into the library's kernel Functions.

    The interpolator's own Functions are called unchanged (their arithmetic is the design's);
    only the composition (sample, ``org + x``, step) is new. With ``friction`` (a
    :class:`servoforge.design.friction_comp.FrictionCompensation`) the controller state gets
    its states (bristles relaxed, ``z = 0``, its ``init_state``) and the torque the predicted
    friction at the motor speed command ``gear * v_ref``; ``diag`` gets its four entries.
    The number of axes ``n`` is the controller's (:attr:`ControllerFunctions.n_axes`);
    ``gear`` (one per axis) defaults to 1. ``ref_org`` (a controller with ``step_rel``): the
    tick takes a 7th input ``ref_org[n]``, the reference origin relative to the encoder
    origin through the gear (:attr:`LibraryConfig.ref_origin_from_counts`), in place of
    ``org - m_org / gear``.
    """
    na = ctrl.n_axes
    gear = (1.0,) * na if gear is None else tuple(gear)
    if len(gear) != na:
        raise ValueError(f"gear needs {na} entries (one per axis), got {gear!r}")
    if friction is not None and na != 2:
        raise ValueError("the LuGre friction compensation is for the 2-axis library only")
    st = build_stream(interp, na)
    ns = st.n_state
    th = ca.SX.sym("theta_m", na)
    x0 = ca.SX.sym("x0", na)
    (s_int0,) = _sx_call(st.init, [x0])
    if ctrl.init_rel is not None:  # states relative to the origin, at rest there
        (s_ctl0,) = _sx_call(ctrl.init_rel, [th])
    else:
        (s_ctl0,) = _sx_call(ctrl.init, [ca.reshape(th, ctrl.init.size_in(0))])
    s_ctl0 = ca.vec(s_ctl0)
    nf = 0 if friction is None else friction.n_state
    if nf:
        s_ctl0 = ca.vertcat(s_ctl0, friction.init_state())
    k_init = ca.Function(
        f"{prefix}_k_init",
        [th, x0],
        [s_int0, s_ctl0],
        ["theta_m", "x0"],
        ["s_int", "s_ctl"],
        {"cse": True},
    )
    k_iinit = ca.Function(f"{prefix}_k_iinit", [x0], [s_int0], ["x0"], ["s_int"], {"cse": True})
    S = ca.SX.sym("s_int", na, ns)
    x = ca.SX.sym("x", na)
    rest = ca.SX.sym("rest", na)
    end = ca.SX.sym("end")
    (S1,) = _sx_call(st.update, [S, x, rest, end])
    k_update = ca.Function(
        f"{prefix}_k_update",
        [S, x, rest, end],
        [S1],
        ["s_int", "x", "rest", "end"],
        ["s_int_next"],
        {"cse": True},
    )
    i = ca.SX.sym("i")
    org = ca.SX.sym("org", na)
    sc = ca.SX.sym("s_ctl", ctrl.n_state + nf)
    xr, v, a = _sx_call(st.sample, [S, i])
    aref = org + xr
    s_in = ca.reshape(sc[: ctrl.n_state], ctrl.step.size_in(0))
    morg = ca.SX.sym("m_org", na)
    rorg = ca.SX.sym("ref_org", na)
    if ref_org and ctrl.step_rel is None:
        raise ValueError("ref_org needs a controller with a relative form (step_rel)")
    if ctrl.step_rel is not None and ref_org:
        sc1, T, d = _sx_call(ctrl.step_rel, [s_in, rorg + xr, th, morg])
    elif ctrl.step_rel is not None:
        # the reference relative to the link-side origin: org - c is exact (Sterbenz)
        c_l = morg / ca.DM(list(gear))
        sc1, T, d = _sx_call(ctrl.step_rel, [s_in, (org - c_l) + xr, th, morg])
    else:
        sc1, T, d = _sx_call(
            ctrl.step,
            [
                s_in,
                ca.reshape(aref, ctrl.step.size_in(1)),
                ca.reshape(morg + th, ctrl.step.size_in(2)),
            ],
        )
    sc1, T, d = ca.vec(sc1), ca.vec(T), ca.vec(d)
    if nf:
        z1, t_fc = _sx_call(friction.function(), [sc[ctrl.n_state :], ca.DM(list(gear)) * v])
        sc1 = ca.vertcat(sc1, z1)
        T = T + t_fc
        d = ca.vertcat(d, t_fc, z1[:2])
    ins, names = [S, i, org, sc, th, morg], ["s_int", "i", "org", "s_ctl", "dtheta_m", "m_org"]
    if ref_org:
        ins, names = [*ins, rorg], [*names, "ref_org"]
    k_tick = ca.Function(
        f"{prefix}_k_tick",
        ins,
        [sc1, T, d, aref, v, a],
        names,
        ["s_ctl_next", "T_ref", "diag", "theta_aref", "v_ref", "a_ref"],
        {"cse": True},
    )
    n_diag = len(ctrl.diag_names) + (0 if friction is None else len(friction.diag_names))
    return Kernels(k_init, k_iinit, k_update, k_tick, na * ns, ctrl.n_state + nf, n_diag, na)


@dataclass(frozen=True)
class GeneratedLibrary:
    """Files of a generated library and what they were made from."""

    directory: Path
    files: tuple[Path, ...]
    kernels: Kernels
    config: LibraryConfig
    controller: ControllerFunctions
    diag_names: tuple[str, ...] = ()

    @property
    def sil_main(self) -> Path:
        """The replay driver (a ``main`` for sanitizer/cross runs; not part of the library)."""
        return self.directory / f"{self.config.prefix}_sil_main.c"

    @property
    def sources(self) -> tuple[Path, Path]:
        """``(<prefix>_ctrl.c, <prefix>_kernels.c)``."""
        p = self.config.prefix
        return (self.directory / f"{p}_ctrl.c", self.directory / f"{p}_kernels.c")


def _lit(v: float, precision: str) -> str:
    if precision == "single":
        return f"{v:.9e}f"
    return f"{v:.17e}"


def _c_name(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9]", "_", s).upper()


def _work_sizes(fns: Sequence[ca.Function]) -> tuple[int, int, int, int]:
    return (
        max(1, *(f.sz_arg() for f in fns)),
        max(1, *(f.sz_res() for f in fns)),
        max(1, *(f.sz_iw() for f in fns)),
        max(1, *(f.sz_w() for f in fns)),
    )


def _write(path: Path, text: str, written: list[Path]) -> None:
    path.write_text(text, encoding="utf-8")
    written.append(path)


def generate_library(
    ctrl: ControllerFunctions,
    config: LibraryConfig,
    directory: str | Path,
    *,
    friction=None,
    verification: str = "not run by the generator (see the package's verification.md)",
) -> GeneratedLibrary:
    """Write the C files of the library into ``directory`` (created if needed).

    ``friction``: optional :class:`servoforge.design.friction_comp.FrictionCompensation`.
    ``verification``: the text of the ``Verification:`` line of the headers' comment.

    Existing files of the same names are overwritten; callers that write into a user's
    directory check first (the CLI's ``--out`` rule).

    Parameters
    ----------
    ctrl
        The controller Functions.
    config
        Everything else the library needs.
    directory
        Where the C files are written (created if needed).
    friction
        Optional :class:`servoforge.design.friction_comp.FrictionCompensation`.
    verification
        The text of the ``Verification:`` line of the headers' comment.

    Returns
    -------
    GeneratedLibrary
        The files written and what they were made from.
    """
    if config.n_axes != ctrl.n_axes:
        raise ValueError(
            f"the configuration has {config.n_axes} axes, the controller {ctrl.n_axes}"
        )
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    p = config.prefix
    k = kernel_functions(
        ctrl,
        config.interp,
        p,
        friction=friction,
        gear=config.gear,
        ref_org=config.ref_origin_from_counts,
    )
    diag_names = tuple(ctrl.diag_names) + (() if friction is None else friction.diag_names)
    written: list[Path] = []
    # kernels: CasADi, then float-clean / explicit truth tests
    gen = ca.CodeGenerator(
        f"{p}_kernels.c", {"with_header": True, "casadi_real": config.real, "casadi_int": "int"}
    )
    for f in k.functions:
        gen.add(f)
    gen.generate(str(d) + "/")
    for suffix in (".c", ".h"):
        fp = d / f"{p}_kernels{suffix}"
        text = fp.read_text(encoding="utf-8")
        if config.precision == "single":
            # the fast sin/cos in the tick only (the init kernel's rest-state iterations call
            # them 29 times: inlined, 6 kB of code for a function run once)
            m = re.search(rf"int {k.tick.name()}\(.*?\)\{{\n  return (casadi_f\d+)\(", text)
            text = float_clean(text, fast_trig_in=() if m is None else (m.group(1),))
        text = explicit_truth(text)
        if suffix == ".c":  # each kernel returns 1 on a non-finite output (the API's check)
            text = finite_guard(text)
        banner = (
            f"/* Generated by servoforge {servoforge_version()} with CasADi {ca.__version__} "
            f"({config.precision} precision); do not edit. */\n"
        )
        _write(fp, banner + (IEEE_GUARD if suffix == ".c" else "") + text, written)
    sz = _work_sizes(k.functions)
    ver = servoforge_version()
    rpc_c = config.cmd_resolution
    mc = config.max_cmd_counts
    diag_defs = "\n".join(f"#define SF_DIAG_{_c_name(n)} {j}" for j, n in enumerate(diag_names))
    na = config.n_axes
    if ctrl.unsat_diag is not None:
        unsat = [diag_names.index(n) for n in ctrl.unsat_diag]
        unsat_note = "diag " + ", ".join(ctrl.unsat_diag)
    else:
        unsat, unsat_note = [0] * na, "none (the controller does not limit its torque)"
    enc = config.max_enc_counts
    prov = [f" * {line}" for line in config.provenance]
    if ctrl.description:
        prov.append(f" * controller: {ctrl.description}")
    if friction is not None:
        for link, prm in zip(config.names, friction.params, strict=True):
            prov.append(
                f" * LuGre friction compensation {link}: "
                + (
                    "none"
                    if prm is None
                    else ", ".join(f"{k}={v:.6g}" for k, v in prm.to_mapping().items())
                )
                + f" (bristle update: {friction.method})"
            )
    prov.append(
        f" * interpolator: Tsu = {config.interp.Tsu} s, Ts = {config.interp.Ts} s, "
        f"N = {config.interp.N}, auto_rest = {config.interp.auto_rest}"
    )
    prec = config.precision
    sfx = config.macro_suffixes

    def defs(macro: str, values, fmt, comments=()) -> tuple[str, str]:
        # one #define per axis (the header) and the list of their names (ctrl.c's arrays)
        names = [f"{macro}_{s}" for s in sfx]
        lines = []
        for j, (m, v) in enumerate(zip(names, values, strict=True)):
            c = comments[j] if j < len(comments) else ""
            lines.append(f"#define {m} {fmt(v)}{c}")
        return "\n".join(lines), ", ".join(names)

    def real(v):
        return _lit(v, prec)

    def count(v):
        return f"{v}u"

    rpc_m_defs, rpc_m_list = defs("SF_RAD_PER_COUNT_M", config.rad_per_count_motor, real)
    rpc_c_defs, rpc_c_list = defs("SF_RAD_PER_COUNT_CMD", rpc_c, real)
    tmax_defs, tmax_list = defs("SF_TORQUE_MAX", config.torque_limit, real, ("  /* [N m] */",) * na)
    max_cmd_defs, max_cmd_list = defs(
        "SF_MAX_CMD_STEP", mc, count,
        ("  /* largest accepted point-to-point step [command counts] */",),
    )  # fmt: skip
    max_enc_defs, max_enc_list = defs("SF_MAX_ENC_STEP", enc, count)
    unsat_defs, unsat_list = defs("SF_DIAG_UNSAT", unsat, str)
    if na == 2:
        order, span = "[0] = link L (joint 1), [1] = link U (joint 2)", "L/U"
    else:
        order = ", ".join(f"[{j}] = {nm}" for j, nm in enumerate(config.names))
        span = f"0..{na - 1}"
    subs = dict(
        prefix=p,
        guard=p.upper(),
        version=ver,
        date=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        provenance="\n".join(prov),
        precision=prec,
        real=config.real,
        int="int",
        single=1 if prec == "single" else 0,
        ts=_lit(config.interp.Ts, prec),
        tsu=_lit(config.interp.Tsu, prec),
        ts_us=f"{config.interp.Ts * 1e6:g}",
        n_sub=config.interp.n,
        n_axes=na,
        axis_names=", ".join(config.names),
        axis_order=order,
        sfx_span=span,
        rpc_m_defs=rpc_m_defs,
        rpc_m_list=rpc_m_list,
        rpc_c_defs=rpc_c_defs,
        rpc_c_list=rpc_c_list,
        tmax_defs=tmax_defs,
        tmax_list=tmax_list,
        max_cmd_defs=max_cmd_defs,
        max_cmd_list=max_cmd_list,
        max_enc=max(enc),
        max_enc_defs=max_enc_defs,
        max_enc_list=max_enc_list,
        max_enc_note=config.max_enc_note,
        has_unsat=int(ctrl.unsat_diag is not None),
        unsat_defs=unsat_defs,
        unsat_list=unsat_list,
        unsat_note=unsat_note,
        verification=verification,
        safe_hold=1 if config.safe_action == "hold" else 0,
        ref_org_counts=int(config.ref_origin_from_counts),
        ns_int=k.n_int // na,
        n_int=k.n_int,
        col_xs=XS,
        col_q1=Q1,
        col_q2=Q2,
        n_ctl=k.n_ctl,
        n_diag=k.n_diag,
        n_diag_alloc=max(1, k.n_diag),
        sz_arg=sz[0],
        sz_res=sz[1],
        sz_iw=sz[2],
        sz_w=sz[3],
        diag_defs=diag_defs,
        ieee_guard=IEEE_GUARD,
    )
    for name, tmpl in (
        (f"{p}_sil_main.c", "sil_main.c.in"),
        (f"{p}_params.h", "params.h.in"),
        (f"{p}_ctrl.h", "ctrl.h.in"),
        (f"{p}_ctrl.c", "ctrl.c.in"),
    ):
        _write(d / name, render(tmpl, **subs), written)
    return GeneratedLibrary(d, tuple(written), k, config, ctrl, diag_names)


def find_compiler(name: str) -> str | None:
    """Path of ``name`` (``gcc``, ``clang``, ``arm-none-eabi-gcc``) or None."""
    return shutil.which(name)


class CompileError(RuntimeError):
    """A compiler failed or warned; the message is the command and its full output."""


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr.strip():
        raise CompileError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")


def compile_library(
    lib: GeneratedLibrary,
    output: str | Path,
    *,
    compiler: str = "gcc",
    kind: str = "shared",
    opt: Sequence[str] = ("-O2",),
    extra: Sequence[str] = (),
    extra_sources: Sequence[str | Path] = (),
) -> Path:
    """Compile the library under strict warnings into ``output``.

    The flags: :data:`STRICT_API_FLAGS` (kernels: plus :data:`KERNEL_EXTRA_FLAGS`, and
    :data:`SINGLE_KERNEL_FLAGS` in single precision).

    ``kind``: ``"shared"`` (``-fPIC -shared``, for ctypes), ``"objects"`` (two ``.o`` files
    in the directory ``output``) or ``"exe"`` (with ``extra_sources`` holding a
    ``main``). Any warning is an error (:class:`CompileError`).

    Parameters
    ----------
    lib
        The generated library.
    output
        The library, executable or (``kind="objects"``) object directory to write.
    compiler
        The C compiler (``gcc`` or ``clang``, also a cross compiler).
    kind
        ``"shared"``, ``"objects"`` or ``"exe"``.
    opt
        Optimization flags.
    extra
        Flags added after the others.
    extra_sources
        Further C files compiled into the executable.

    Returns
    -------
    Path
        ``output``.
    """
    cc = find_compiler(compiler) or compiler
    out = Path(output)
    api_c, ker_c = lib.sources
    inc = ["-I", str(lib.directory)]
    kflags = KERNEL_EXTRA_FLAGS + (SINGLE_KERNEL_FLAGS if lib.config.precision == "single" else ())
    if kind == "objects":
        out.mkdir(parents=True, exist_ok=True)
        for src, fl in ((api_c, ()), (ker_c, kflags)):
            obj = out / (src.stem + ".o")
            _run([cc, *STRICT_API_FLAGS, *fl, *opt, *extra, *inc, "-c", str(src), "-o", str(obj)])
        return out
    objs = []
    pic = ["-fPIC"] if kind == "shared" else []
    for src, fl in ((api_c, ()), (ker_c, kflags)):
        obj = out.parent / (out.name + "." + src.stem + ".o")
        _run([cc, *STRICT_API_FLAGS, *fl, *opt, *pic, *extra, *inc, "-c", str(src), "-o", str(obj)])
        objs.append(str(obj))
    for src in extra_sources:
        obj = out.parent / (out.name + "." + Path(src).stem + ".o")
        _run([cc, *STRICT_API_FLAGS, *opt, *extra, *inc, "-c", str(src), "-o", str(obj)])
        objs.append(str(obj))
    link = [cc, *opt, *extra, *objs, "-o", str(out), "-lm"]
    if kind == "shared":
        link[1:1] = ["-shared"]
    _run(link)
    return out
