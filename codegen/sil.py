"""Software-in-the-loop: the compiled library through ctypes, its Python twin, the plant loop.

* :class:`CLibrary` loads a host build of a :class:`~.library.GeneratedLibrary` and gives
  ``init``/``reset``/``step`` with numpy in and out; one :class:`CLibrary` can hold several
  controller instances (each is just a buffer of ``sf_ctrl_size()`` bytes owned by Python).
* :class:`ReferenceController` is the same API in Python: the same point protocol, origin
  shifts, underrun and safety logic, evaluating the *Python* kernel Functions in double. The
  C build must agree with it tick by tick.
* :func:`closed_loop` runs either against the nonlinear plant (:mod:`servoforge.models.plant`)
  with encoder quantization, fed by 2 ms command points.
"""

from __future__ import annotations

import ctypes
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .library import GeneratedLibrary

__all__ = [
    "ST_RUNNING",
    "ST_AT_REST",
    "ST_SAT_L",
    "ST_SAT_U",
    "ST_BRAKE",
    "ST_SAFE",
    "FL_UNDERRUN",
    "FL_CMD_JUMP",
    "FL_OVERRUN",
    "FL_REFUSED",
    "FAULT_NONFINITE",
    "FAULT_ENC_JUMP",
    "FAULT_NOT_INITIALIZED",
    "Point",
    "StepOutput",
    "CLibrary",
    "KernelCall",
    "ReferenceController",
    "wrap_int32",
    "plant_tick_function",
    "LoopResult",
    "closed_loop",
]

ST_RUNNING, ST_AT_REST, ST_SAT_L, ST_SAT_U, ST_BRAKE, ST_SAFE = 1, 2, 4, 8, 16, 32
FL_UNDERRUN, FL_CMD_JUMP, FL_OVERRUN, FL_REFUSED = 1, 2, 4, 8
FAULT_NONFINITE, FAULT_ENC_JUMP, FAULT_NOT_INITIALIZED = 1, 2, 4


def wrap_int32(v) -> np.ndarray:
    """Integers modulo 2^32 as int32 (what a wrapping counter holds)."""
    a = np.asarray(v, dtype=np.int64)
    return ((a + 2**31) % 2**32 - 2**31).astype(np.int64)


def _diff(a: int, b: int) -> int:
    return int(wrap_int32(int(a) - int(b)))


@dataclass(frozen=True)
class Point:
    """A command point: link-side command counts with rest/end flags (one per axis).

    ``rest`` None: no axis is in rest time (``(0,) * n``).
    """

    counts: tuple[int, ...]
    rest: tuple[int, ...] | None = (0, 0)
    end: int = 0

    @property
    def rest_flags(self) -> tuple[int, ...]:
        """``rest``, one flag per axis (zeros where ``rest`` was left at its default)."""
        if self.rest is None or len(self.rest) != len(self.counts):
            if self.rest is not None and any(self.rest):
                raise ValueError(f"rest has {len(self.rest)} flags for {len(self.counts)} axes")
            return (0,) * len(self.counts)
        return tuple(self.rest)


@dataclass(frozen=True)
class StepOutput:
    """What ``step`` returned (numpy copies)."""

    torque: np.ndarray
    theta_aref: np.ndarray
    vel_ref: np.ndarray
    acc_ref: np.ndarray
    diag: np.ndarray
    status: int
    flags: int
    faults: int
    sat: int = 0  # bit k: axis k's torque saturated this tick (sf_output.sat)


def _point_struct(n: int) -> type[ctypes.Structure]:
    class _CPoint(ctypes.Structure):
        _fields_ = [
            ("counts", ctypes.c_int32 * n),
            ("rest", ctypes.c_uint8 * n),
            ("end", ctypes.c_uint8),
        ]

    return _CPoint


_LOADED: set[str] = set()


def _load_fresh(so: Path) -> ctypes.CDLL:
    """Load ``so`` with dlopen, from a fresh copy if this process loaded the path before.

    A path loaded before in this process is copied to a new name first
    (the dynamic loader would return the old, possibly rebuilt-over, library).
    """
    key = str(so.resolve())
    if key in _LOADED:
        k = 1
        while (so.parent / f"{so.stem}.{k}{so.suffix}").exists():
            k += 1
        fresh = so.parent / f"{so.stem}.{k}{so.suffix}"
        shutil.copy2(so, fresh)
        so, key = fresh, str(fresh.resolve())
    _LOADED.add(key)
    return ctypes.CDLL(key)


class CLibrary:
    """A host build (shared object) of a generated library, loaded with ctypes."""

    def __init__(self, so: str | Path, lib: GeneratedLibrary) -> None:
        self.lib = lib
        self.path = Path(so)
        self._dll = _load_fresh(self.path)
        p = lib.config.prefix
        R = ctypes.c_float if lib.config.precision == "single" else ctypes.c_double
        self.real = R
        nd = max(1, lib.kernels.n_diag)
        na = self.n = lib.config.n_axes

        class _COut(ctypes.Structure):
            _fields_ = [
                ("torque", R * na),
                ("theta_aref", R * na),
                ("vel_ref", R * na),
                ("acc_ref", R * na),
                ("diag", R * nd),
                ("status", ctypes.c_uint32),
                ("flags", ctypes.c_uint32),
                ("faults", ctypes.c_uint32),
                ("sat", ctypes.c_uint32),
            ]

        self._COut = _COut
        self._CPoint = _CPoint = _point_struct(na)
        for fn in ("ctrl_size", "output_size"):
            getattr(self._dll, f"{p}_{fn}").restype = ctypes.c_size_t
        self.ctrl_size = int(getattr(self._dll, f"{p}_ctrl_size")())
        if getattr(self._dll, f"{p}_output_size")() != ctypes.sizeof(_COut):
            raise RuntimeError("output struct layout of the library differs from the binding")
        i32p = ctypes.POINTER(ctypes.c_int32)
        self._init = getattr(self._dll, f"{p}_ctrl_init")
        self._reset = getattr(self._dll, f"{p}_ctrl_reset")
        for f in (self._init, self._reset):
            f.restype = ctypes.c_int
            f.argtypes = [ctypes.c_void_p, i32p, i32p]
        self._step = getattr(self._dll, f"{p}_ctrl_step")
        self._step.restype = ctypes.c_uint32
        self._step.argtypes = [
            ctypes.c_void_p,
            i32p,
            ctypes.POINTER(_CPoint),
            ctypes.POINTER(_COut),
        ]

    def kernel(self, name: str) -> KernelCall:
        """Return a generated kernel (``tick``, ``update``, ...) of this build, to call directly."""
        f = getattr(self.lib.kernels, name)
        return KernelCall(self._dll, f, self.real)

    def new(self) -> CInstance:
        """Return a new controller instance (its own memory; call ``init`` before ``step``)."""
        return CInstance(self)


class KernelCall:
    """Call one CasADi kernel of a loaded build on numpy inputs (dense, column-major)."""

    def __init__(self, dll: ctypes.CDLL, f: ca.Function, real) -> None:
        self.f, self.R = f, real
        self._call = getattr(dll, f.name())
        self._call.restype = ctypes.c_int
        self.sz = (f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w())

    def __call__(self, *args) -> list[np.ndarray]:
        """Call the kernel on numeric inputs; return its outputs as arrays."""
        R, f = self.R, self.f
        ins = []
        for a in args:
            v = np.asarray(a, dtype=float).ravel(order="F")
            ins.append((R * max(1, v.size))(*v))
        outs = [(R * max(1, f.nnz_out(k)))() for k in range(f.n_out())]
        arg = (ctypes.c_void_p * max(1, self.sz[0]))(*[ctypes.cast(b, ctypes.c_void_p).value
                                                        for b in ins])  # fmt: skip
        res = (ctypes.c_void_p * max(1, self.sz[1]))(*[ctypes.cast(b, ctypes.c_void_p).value
                                                        for b in outs])  # fmt: skip
        iw = (ctypes.c_int * max(1, self.sz[2]))()
        w = (R * max(1, self.sz[3]))()
        if self._call(arg, res, iw, w, ctypes.c_int(0)) != 0:
            raise RuntimeError(f"{f.name()} failed")
        return [np.array(b[: f.nnz_out(k)], dtype=float) for k, b in enumerate(outs)]


def _i32(v) -> ctypes.Array:
    w = wrap_int32(v).ravel()
    return (ctypes.c_int32 * len(w))(*[int(x) for x in w])


class CInstance:
    """One ``sf_ctrl`` struct in Python-owned memory (8-byte aligned)."""

    def __init__(self, clib: CLibrary) -> None:
        self.clib = clib
        self.buf = (ctypes.c_double * (clib.ctrl_size // 8 + 1))()
        self._out = clib._COut()

    def init(self, enc, cmd0) -> int:
        return int(self.clib._init(self.buf, _i32(enc), _i32(cmd0)))

    def reset(self, enc, cmd0) -> int:
        return int(self.clib._reset(self.buf, _i32(enc), _i32(cmd0)))

    def step(self, enc, point: Point | None = None) -> StepOutput:
        cp = None
        n = self.clib.n
        if point is not None:
            if len(point.counts) != n:
                raise ValueError(f"the point has {len(point.counts)} counts for {n} axes")
            cp = self.clib._CPoint(
                _i32(point.counts), (ctypes.c_uint8 * n)(*point.rest_flags), point.end
            )
        if np.size(enc) != n:
            raise ValueError(f"{np.size(enc)} encoder counts for {n} axes")
        self.clib._step(self.buf, _i32(enc), None if cp is None else ctypes.byref(cp), self._out)
        o = self._out
        nd = self.clib.lib.kernels.n_diag
        return StepOutput(
            np.array(o.torque[:], dtype=float),
            np.array(o.theta_aref[:], dtype=float),
            np.array(o.vel_ref[:], dtype=float),
            np.array(o.acc_ref[:], dtype=float),
            np.array(o.diag[:nd], dtype=float),
            int(o.status),
            int(o.flags),
            int(o.faults),
            int(o.sat),
        )


class ReferenceController:
    """The library's logic in Python over the Python kernel Functions (double precision).

    A line-by-line twin of ``<prefix>_ctrl.c`` (same origins, same order of operations), so
    a double build must agree with it to rounding.
    """

    def __init__(self, lib: GeneratedLibrary, *, record: bool = False) -> None:
        self.record = record
        self.trace: list[tuple] = []  # with record: the tick kernel's inputs, every tick
        self.k = lib.kernels
        cfg = lib.config
        self.na = cfg.n_axes
        self.rpc_m = np.array(cfg.rad_per_count_motor, dtype=float)
        self.rpc_c = np.array(cfg.cmd_resolution, dtype=float)
        self.tmax = np.array(cfg.torque_limit, dtype=float)
        self.max_cmd = np.array(cfg.max_cmd_counts)
        self.max_enc = np.array(cfg.max_enc_counts)
        names = lib.diag_names or lib.controller.diag_names
        u = lib.controller.unsat_diag
        self.unsat = None if u is None else [list(names).index(n) for n in u]
        self.hold = cfg.safe_action == "hold"
        self.ref_counts = cfg.ref_origin_from_counts
        self.n = cfg.interp.n
        from ..design.interp import Q1, Q2, XS

        self.pos_cols = (XS, Q1, Q2)

    def init(self, enc, cmd0) -> int:
        """Start at encoder counts ``enc`` and command ``cmd0`` (as :meth:`reset`)."""
        return self.reset(enc, cmd0)

    def reset(self, enc, cmd0) -> int:
        """Restart at rest at ``enc`` with command ``cmd0``, clearing flags and faults."""
        enc = wrap_int32(enc)
        self.enc_org = enc.copy()
        self.enc_last = enc.copy()
        self.enc_org_rad = enc.astype(float) * self.rpc_m
        self.flags = self.faults = 0
        self.sample = 0
        self.pending: Point | None = None
        self.mode = 0
        self.end_updates = 0
        self.restart = False
        self.torque_last = np.zeros(self.na)
        self.diag = np.zeros(self.k.n_diag)
        self.cmd_out = np.zeros(3 * self.na)
        self._measure(enc)
        cmd0 = wrap_int32(cmd0)
        self.cmd_base = cmd0.copy()
        self.cmd_base_rad = cmd0.astype(float) * self.rpc_c
        self.cmd_org = cmd0.copy()
        self._cmd_origin()
        s_int, s_ctl = self.k.init(self.enc_org_rad, np.zeros(self.na))
        self.s_int = np.array(s_int)
        self.s_ctl = np.array(s_ctl).ravel()
        if not np.all(np.isfinite(self.s_ctl)):
            self.faults |= FAULT_NONFINITE
            return -1
        return 0

    def _cmd_origin(self) -> None:
        # the init point's angle plus the counts since then (continuous through a wrap)
        d = np.array(
            [_diff(self.cmd_org[k], self.cmd_base[k]) for k in range(self.na)], dtype=float
        )
        self.cmd_org_rad = self.cmd_base_rad + d * self.rpc_c
        if self.ref_counts:  # the C layer's SF_REF_ORG_COUNTS: one rounding of a small number
            r = np.array(
                [_diff(self.cmd_org[k], self.enc_org[k]) for k in range(self.na)], dtype=float
            )
            self.ref_org = r * self.rpc_c

    def _measure(self, enc) -> None:
        d = np.array([_diff(enc[k], self.enc_org[k]) for k in range(self.na)], dtype=float)
        self.theta_m = d * self.rpc_m  # relative to enc_org_rad, as the C layer

    def _update(self, p: Point | None) -> None:
        if self.restart and p is not None:
            self.s_int = np.array(self.k.iinit(np.zeros(self.na)))
            self.restart = False
        if p is not None:
            d = np.array([_diff(p.counts[k], self.cmd_org[k]) for k in range(self.na)])
            x = d.astype(float) * self.rpc_c
            rest = np.array([1.0 if r else 0.0 for r in p.rest_flags])
            end = 0.0
        else:
            x, rest, end = np.zeros(self.na), np.zeros(self.na), 1.0
        self.s_int = np.array(self.k.update(self.s_int, x, rest, end))
        if p is not None:
            shift = d.astype(float) * self.rpc_c
            for c in self.pos_cols:
                self.s_int[:, c] -= shift
            self.cmd_org = wrap_int32(p.counts)
            self._cmd_origin()

    def _accept(self, p: Point) -> None:
        if self.pending is not None:
            self.flags |= FL_OVERRUN
            return
        if self.mode == 2:
            self.flags |= FL_REFUSED
            return
        for k in range(self.na):
            if abs(_diff(p.counts[k], self.cmd_org[k])) > self.max_cmd[k]:
                self.flags |= FL_CMD_JUMP
                return
        self.pending = p

    def step(self, enc, point: Point | None = None) -> StepOutput:
        """Run one tick on encoder counts ``enc`` (and a new command point)."""
        enc = wrap_int32(enc)
        status = sat = 0
        for k in range(self.na):
            if abs(_diff(enc[k], self.enc_last[k])) > self.max_enc[k]:
                self.faults |= FAULT_ENC_JUMP
        self.enc_last = enc.copy()
        self._measure(enc)
        if point is not None:
            self._accept(point)
        if self.sample == 0:
            updated = False
            if self.pending is not None:
                p, self.pending = self.pending, None
                self._update(p)
                updated = True
                self.mode = 2 if p.end else 1
                self.end_updates = 0
            elif self.mode == 1:
                self.flags |= FL_UNDERRUN
                self.mode = 2
                self.end_updates = 0
            if not updated and self.mode == 2:
                self._update(None)
                self.end_updates += 1
                if self.end_updates >= 3:
                    self.mode = 0
                    self.restart = True
            if not np.all(np.isfinite(self.s_int)):
                self.faults |= FAULT_NONFINITE
        torque = np.zeros(self.na)
        if self.faults == 0:
            args = (self.s_int, float(self.sample), self.cmd_org_rad, self.s_ctl, self.theta_m,
                    self.enc_org_rad) + ((self.ref_org,) if self.ref_counts else ())  # fmt: skip
            if self.record:
                self.trace.append(tuple(np.copy(v) if isinstance(v, np.ndarray) else v
                                        for v in args))  # fmt: skip
            out = self.k.tick(*args)
            s1, T, dg, ar, v, a = (np.array(o).ravel() for o in out)
            self.diag = dg
            self.cmd_out = np.r_[ar, v, a]
            fin = (np.isfinite(T).all() and np.isfinite(s1).all() and np.isfinite(dg).all()
                   and np.isfinite(self.cmd_out).all())  # fmt: skip
            if not fin:
                self.faults |= FAULT_NONFINITE
            else:
                self.s_ctl = s1
                for k in range(self.na):
                    hit = self.unsat is not None and abs(dg[self.unsat[k]]) > self.tmax[k]
                    if T[k] > self.tmax[k] or T[k] < -self.tmax[k]:
                        T[k] = np.clip(T[k], -self.tmax[k], self.tmax[k])
                        hit = True
                    if hit:
                        sat |= 1 << k
                        status |= {0: ST_SAT_L, 1: ST_SAT_U}.get(k, 0)
                torque = T
                self.torque_last = T.copy()
        if self.faults:
            torque = self.torque_last.copy() if self.hold else np.zeros(self.na)
            torque[~np.isfinite(torque) | (np.abs(torque) > self.tmax)] = 0.0
            status |= ST_SAFE | (ST_BRAKE if self.hold else 0)
            if not np.isfinite(self.cmd_out).all():
                self.cmd_out = np.zeros(3 * self.na)
            if not np.isfinite(self.diag).all():
                self.diag = np.zeros_like(self.diag)
        status |= ST_RUNNING if self.mode == 1 else 0
        status |= ST_AT_REST if self.mode == 0 else 0
        self.sample = (self.sample + 1) % self.n
        c, n = self.cmd_out, self.na
        return StepOutput(
            torque, c[:n].copy(), c[n : 2 * n].copy(), c[2 * n :].copy(), self.diag.copy(),
            status, self.flags, self.faults, sat,
        )  # fmt: skip


def plant_tick_function(ps, Ts: float, *, substeps: int = 4, friction: str | None = None):
    """Build the plant's one-servo-period step as a CasADi Function.

    ``tick(x, u, T_ext) -> x_next``: the nonlinear plant over one servo period with the
    motor torques ``u`` held (zero-order hold) and external load torques ``T_ext`` on the
    links (entering as ``M(theta_a)^-1 T_ext`` in the load accelerations), by ``substeps``
    classical RK4 steps, as a CasADi Function.
    """
    from ..models.arm import arm_functions
    from ..models.integrate import rk4
    from ..models.plant import plant_args, plant_function

    f = plant_function(friction)
    x = ca.SX.sym("x", f.size1_in(0))
    u = ca.SX.sym("u", 2)
    T_ext = ca.SX.sym("T_ext", 2)
    args = [ca.DM(a) for a in plant_args(ps, friction)]
    h = Ts / substeps
    e = ca.DM.zeros(f.size1_in(0), 2)
    e[3, 0] = e[7, 1] = 1  # load-acceleration rows

    def rhs(z):
        acc = ca.solve(arm_functions()["M"](ca.vertcat(z[2], z[6]), args[0]), T_ext)
        return f(z, u, *args) + ca.mtimes(e, acc)

    z = rk4(rhs, x, h, substeps)
    return ca.Function("plant_tick", [x, u, T_ext], [z], ["x", "u", "T_ext"], ["x_next"])


@dataclass(frozen=True)
class LoopResult:
    """Tick-by-tick record of a closed-loop run (``ticks`` rows)."""

    t: np.ndarray
    enc: np.ndarray  # (ticks, n) int64 encoder counts fed to the controller
    torque: np.ndarray  # (ticks, n)
    theta_aref: np.ndarray
    vel_ref: np.ndarray
    diag: np.ndarray
    x: np.ndarray  # (ticks + 1, nx) plant states
    status: np.ndarray
    flags: np.ndarray
    faults: np.ndarray
    points: np.ndarray  # (ticks, n + 2): has point, counts of each axis, end flag
    cmd0: np.ndarray  # the start point given to init [command counts]

    def replay_text(self) -> str:
        """Input of the ``<prefix>_sil_main`` replay driver for this run."""
        n = self.enc.shape[1]
        lines = [" ".join(str(int(v)) for v in (*self.enc[0], *self.cmd0))]
        for e, p in zip(self.enc, self.points, strict=True):
            lines.append(" ".join(str(int(v)) for v in (*e, *p[: n + 1], *([0] * n), p[n + 1])))
        return "\n".join(lines) + "\n"


def closed_loop(
    ctrl,
    plant_tick: ca.Function,
    x0: np.ndarray,
    points: np.ndarray,
    *,
    rad_per_count_motor,
    rad_per_count_cmd,
    n_sub: int,
    Ts: float,
    extra_ticks: int = 0,
    replay_enc: np.ndarray | None = None,
    delay: int = 0,
    u0=None,
    T_ext=None,
    motor_angles: Callable[[np.ndarray], Sequence[float]] | None = None,
) -> LoopResult:
    """Run ``ctrl`` (a :class:`CInstance` or :class:`ReferenceController`) in closed loop.

    ``points`` ``(K, n)`` link angles [rad] every ``n_sub`` ticks (``points[0]`` is the start
    point given to ``init``; point ``k`` is passed with tick ``(k - 1) n_sub``, the last one
    flagged ``end``); motor angles are quantized to encoder counts. With ``replay_enc`` the
    plant is not run: the given counts are fed instead (to evaluate a twin on exactly the
    measurements another run saw). ``delay = 1``: the torque of tick ``k`` is applied during
    tick ``k + 1`` (a computation delay; ``u0`` during the first tick). ``T_ext(t) -> (n,)``
    external load torques [N m]. The plant's state holds 4 entries per axis, the motor
    angle first (:mod:`servoforge.models.plant`,
    :func:`servoforge.models.chain.chain_plant_function` of flexible joints), unless
    ``motor_angles`` says where they are; a ``plant_tick`` with two inputs ``(x, u)`` has no
    external torque.

    Parameters
    ----------
    ctrl
        The controller: ``init(enc, cmd)`` and ``step(enc, point)``.
    plant_tick
        The plant's servo-period step (:func:`plant_tick_function`, or ``(x, u) -> x_next``).
    x0
        The plant's initial state (``plant_tick``'s ``x``).
    points
        Link angle points [rad], shape ``(K, n)``.
    rad_per_count_motor, rad_per_count_cmd
        Motor encoder and command resolutions [rad/count].
    n_sub
        Ticks per point.
    Ts
        Servo period [s].
    extra_ticks
        Ticks run after the last point.
    replay_enc
        Encoder counts to feed instead of running the plant, one row per tick.
    delay
        0 or 1 tick of computation delay.
    u0
        Torque applied during the first tick with ``delay = 1`` [N m] (default zeros).
    T_ext
        Optional ``T_ext(t) -> (n,)`` external load torques [N m].
    motor_angles
        ``motor_angles(x) -> (n,)`` the motor angles [rad] of a plant state, for a plant
        of another layout (:meth:`servoforge.models.chain.PlantLayout.motor_angles`: a rigid
        joint's motor angle is ``N theta_a``); default ``x[4 k]``.

    Returns
    -------
    LoopResult
        The tick-by-tick record of the run.
    """
    rpc_m = np.asarray(rad_per_count_motor, dtype=float)
    rpc_c = np.asarray(rad_per_count_cmd, dtype=float)
    cnt = wrap_int32(np.round(np.asarray(points) / rpc_c))
    K, na = cnt.shape
    has_ext = plant_tick is not None and plant_tick.n_in() == 3  # None: replay only
    ticks = (K - 1) * n_sub + extra_ticks
    x = np.asarray(x0, dtype=float).copy()
    xs = [x.copy()]

    def enc_of(xv):
        th = [xv[4 * k] for k in range(na)] if motor_angles is None else motor_angles(xv)
        return wrap_int32(np.round(np.array(th) / rpc_m))

    u_prev = np.zeros(na) if u0 is None else np.asarray(u0, dtype=float)
    enc0 = enc_of(x) if replay_enc is None else replay_enc[0]
    # the start: init sees the same counts as the first tick
    ctrl.init(enc0, cnt[0])
    rec = {k: [] for k in ("enc", "torque", "aref", "vref", "diag", "st", "fl", "fa", "pt")}
    for m in range(ticks):
        enc = enc_of(x) if replay_enc is None else replay_enc[m]
        pt = None
        if m % n_sub == 0 and m // n_sub + 1 < K:
            j = m // n_sub + 1
            pt = Point(tuple(int(v) for v in cnt[j]), None, end=1 if j == K - 1 else 0)
        o = ctrl.step(enc, pt)
        rec["pt"].append([0] * (na + 2) if pt is None else [1, *pt.counts, pt.end])
        rec["enc"].append(enc)
        rec["torque"].append(o.torque)
        rec["aref"].append(o.theta_aref)
        rec["vref"].append(o.vel_ref)
        rec["diag"].append(o.diag)
        rec["st"].append(o.status)
        rec["fl"].append(o.flags)
        rec["fa"].append(o.faults)
        if replay_enc is None:
            u = o.torque if delay == 0 else u_prev
            if has_ext:
                te = np.zeros(na) if T_ext is None else np.asarray(T_ext(m * Ts), dtype=float)
                x = np.array(plant_tick(x, u, te)).ravel()
            elif T_ext is not None:
                raise ValueError("T_ext needs a plant_tick with an external-torque input")
            else:
                x = np.array(plant_tick(x, u)).ravel()
            xs.append(x.copy())
        u_prev = o.torque
    return LoopResult(
        np.arange(ticks) * Ts,
        np.array(rec["enc"]),
        np.array(rec["torque"]),
        np.array(rec["aref"]),
        np.array(rec["vref"]),
        np.array(rec["diag"]),
        np.array(xs),
        np.array(rec["st"]),
        np.array(rec["fl"]),
        np.array(rec["fa"]),
        np.array(rec["pt"], dtype=np.int64),
        np.asarray(cnt[0]),
    )
