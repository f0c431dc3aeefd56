"""Parameter dataclasses: SI units, bounds in the field metadata, validated on construction.

Every physical quantity is declared with :func:`quantity`, which records its unit, its bounds
and a one-line description; :class:`Params.__post_init__` checks type, finiteness and bounds
and raises :class:`~servoforge.models.errors.ParameterError` naming the field. Field docs are
therefore the single source of units and bounds: ``servoforge presets --fields`` prints them.

Symbols follow the thesis (Tables 3.1-3.3, 4.1-4.7): suffix ``L``/``U`` for the lower and
upper link, ``m`` motor side, ``a`` load (arm) side.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar

from .errors import ParameterError

__all__ = [
    "Params",
    "quantity",
    "ArmParams",
    "JointParams",
    "GainParams",
    "StribeckParams",
    "LuGreParams",
    "RigParams",
    "DriveParams",
    "VerifyParams",
    "field_table",
]


def quantity(
    doc: str,
    unit: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    default: Any = MISSING,
    optional: bool = False,
) -> Any:
    """Declare a physical parameter field.

    Parameters
    ----------
    doc
        One-line meaning, with the thesis symbol.
    unit
        SI unit string (``"kg m^2"``, ``"N m/rad"``, ``"-"`` for dimensionless).
    lo, hi
        Closed bounds; ``lo_open=True`` makes the lower bound strict (``> lo``).
    default
        Default value; ``optional=True`` implies ``None`` (the quantity may be absent).
    """
    meta = {"doc": doc, "unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "optional": optional}
    if optional and default is MISSING:
        default = None
    return field(default=default, metadata=meta)


def _bounds_text(meta: dict) -> str:
    lo, hi = meta["lo"], meta["hi"]
    left = "" if lo is None else (f"> {lo:g}" if meta["lo_open"] else f">= {lo:g}")
    right = "" if hi is None else f"<= {hi:g}"
    return " and ".join(p for p in (left, right) if p) or "any finite value"


@dataclass(frozen=True, kw_only=True)
class Params:
    """Base of all parameter sets: validation, mapping conversion, CasADi vectors."""

    #: Name of the TOML section this class is usually stored under (for messages).
    section: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            meta = f.metadata
            if "unit" not in meta:
                continue
            value = getattr(self, f.name)
            if value is None:
                if meta["optional"]:
                    continue
                raise ParameterError("a value is required", field=self._qual(f.name))
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(
                    f"expected a number in {meta['unit']}, got {value!r}",
                    field=self._qual(f.name),
                )
            if not math.isfinite(value):
                raise ParameterError(f"must be finite, got {value!r}", field=self._qual(f.name))
            lo, hi = meta["lo"], meta["hi"]
            bad = (lo is not None and (value <= lo if meta["lo_open"] else value < lo)) or (
                hi is not None and value > hi
            )
            if bad:
                raise ParameterError(
                    f"{value!r} {meta['unit']} is out of range: must be {_bounds_text(meta)}",
                    field=self._qual(f.name),
                    hint=meta["doc"],
                )
            # Store floats so that vectors and TOML round trips are uniform.
            object.__setattr__(self, f.name, float(value))
        self._check_consistency()

    def _qual(self, name: str) -> str:
        return f"{self.section}.{name}" if self.section else name

    def _check_consistency(self) -> None:
        """Cross-field rules; subclasses override."""

    # -- conversion ---------------------------------------------------------------------
    @classmethod
    def quantity_names(cls) -> list[str]:
        """Names of the physical fields, in declaration order."""
        return [f.name for f in fields(cls) if "unit" in f.metadata]

    def to_mapping(self) -> dict[str, float]:
        """Return the set quantities as a plain dict (``None`` values omitted)."""
        out = {}
        for name in self.quantity_names():
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out

    @classmethod
    def from_mapping(cls, data: dict[str, Any], *, section: str | None = None, path=None):
        """Build from a dict, naming unknown and missing fields.

        Raises
        ------
        ParameterError
            For unknown keys, missing required keys, or invalid values; the error names
            ``path`` and ``section.field``.
        """
        sec = section if section is not None else cls.section
        known = set(cls.quantity_names())
        for key in data:
            if key not in known:
                raise ParameterError(
                    f"unknown field for {cls.__name__}",
                    path=path,
                    field=f"{sec}.{key}",
                    hint=f"known fields: {', '.join(sorted(known))}",
                )
        for f in fields(cls):
            if "unit" in f.metadata and f.default is MISSING and f.name not in data:
                raise ParameterError(
                    f"missing required field ({f.metadata['doc']}, {f.metadata['unit']})",
                    path=path,
                    field=f"{sec}.{f.name}",
                )
        try:
            obj = cls(**data)
        except ParameterError as err:
            name = (err.field or "").split(".")[-1]
            raise ParameterError(
                err.message, path=path, field=f"{sec}.{name}" if name else sec, hint=err.hint
            ) from None
        return obj

    def vector(self, names: list[str] | None = None) -> list[float]:
        """Numeric values in ``names`` order (default: all quantities); ``None`` -> NaN."""
        names = names or self.quantity_names()
        return [math.nan if getattr(self, n) is None else float(getattr(self, n)) for n in names]


# -- the arm (Table 3.1, 3.3) -------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class ArmParams(Params):
    """Planar 2-link arm of Table 3.1 (rigid links, joint angles theta_aL, theta_aU)."""

    section: ClassVar[str] = "arm"
    m_L: float = quantity("mass of link L, m_L", "kg", lo=0, lo_open=True)
    m_U: float = quantity("mass of link U (with payload), m_U", "kg", lo=0, lo_open=True)
    l_L: float = quantity("length of link L, l_L", "m", lo=0, lo_open=True)
    l_U: float = quantity("length of link U, l_U", "m", lo=0, lo_open=True)
    l_gL: float = quantity("joint L to centre of mass of link L, l_gL", "m", lo=0)
    l_gU: float = quantity("joint U to centre of mass of link U, l_gU", "m", lo=0)
    I_L: float = quantity("inertia of link L about its centre of mass, I_L", "kg m^2", lo=0)
    I_U: float = quantity("inertia of link U about its centre of mass, I_U", "kg m^2", lo=0)
    g: float = quantity("gravitational acceleration, g", "m/s^2", lo=0, default=9.81)

    def _check_consistency(self) -> None:
        for cg, length in (("l_gL", "l_L"), ("l_gU", "l_U")):
            if getattr(self, cg) > getattr(self, length):
                raise ParameterError(
                    f"centre of mass {getattr(self, cg)} m lies beyond the link end "
                    f"{length} = {getattr(self, length)} m",
                    field=self._qual(cg),
                )


# -- a flexible joint (Table 3.2, 3.3) ------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class JointParams(Params):
    """2-inertia joint of Eqs. 3.27-3.29: motor, gear spring (load side), load."""

    section: ClassVar[str] = "joint"
    J_m: float = quantity("motor-side inertia (motor + gear), J_m", "kg m^2", lo=0, lo_open=True)
    J_a: float | None = quantity(
        "load inertia seen by the joint, J_a (None: derive from the arm's M)",
        "kg m^2",
        lo=0,
        lo_open=True,
        optional=True,
    )
    K_c: float = quantity("gear spring constant, load side, K_c", "N m/rad", lo=0, lo_open=True)
    N: float = quantity("reduction ratio, N (motor turns per load turn)", "-", lo=1)


# -- controller gains as natural frequencies (Tables 3.4, 3.5) -----------------------------
@dataclass(frozen=True, kw_only=True)
class GainParams(Params):
    """Natural frequencies that set the MFC gains (Tables 3.4/3.5)."""

    section: ClassVar[str] = "gains"
    f_gLFF: float = quantity("FF-model natural frequency, link L", "Hz", lo=0, lo_open=True)
    f_gUFF: float = quantity("FF-model natural frequency, link U", "Hz", lo=0, lo_open=True)
    f_gLFB: float = quantity("feedback natural frequency, link L", "Hz", lo=0, lo_open=True)
    f_gUFB: float = quantity("feedback natural frequency, link U", "Hz", lo=0, lo_open=True)
    f_gLOB: float = quantity("disturbance observer frequency, link L", "Hz", lo=0, lo_open=True)
    f_gUOB: float = quantity("disturbance observer frequency, link U", "Hz", lo=0, lo_open=True)
    pd_rate_copy: float | None = quantity(
        "PD rate reference (0 or 1): 0 (or absent) the FF model's motor rate theta_mFF' "
        "(Eq. 3.76); 1 the FF-copy observer's estimate of it, which lags like the plant's "
        "estimate theta_m'-hat (servoforge's option for slow observers, e.g. tuned sets)",
        "-",
        lo=0,
        hi=1,
        optional=True,
    )

    def _check_consistency(self) -> None:
        if self.pd_rate_copy not in (None, 0.0, 1.0):
            raise ParameterError(
                f"must be 0 or 1, got {self.pd_rate_copy!r}",
                field=self._qual("pd_rate_copy"),
                hint="0: the FF model's motor rate (Eq. 3.76); 1: the FF-copy observer's",
            )


# -- friction (Chapter 4) -------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class StribeckParams(Params):
    """Classical friction, Eq. 4.3: Coulomb + Stribeck + viscous, optionally per direction.

    Values without suffix hold for v >= 0; the ``*_neg`` values, where given, replace them
    for v < 0 (given as magnitudes). ``offset`` is a constant torque added to the friction
    in both directions (for example gravity on an inclined screw drive).

    In a linear-axis file (``[meta] units = "linear"``) the same fields hold forces [N],
    N s/m, m/s (and, for LuGre, N/m and m): see ``servoforge.models.paramset.LINEAR_UNITS``.
    """

    section: ClassVar[str] = "classical"
    Tc: float = quantity("Coulomb friction torque, T_C", "N m", lo=0)
    Ts: float = quantity("static (break-away) friction torque, T_S", "N m", lo=0)
    sigma2: float = quantity("viscous coefficient, sigma_2", "N m s/rad", lo=0)
    vs: float = quantity("Stribeck velocity, v_s", "rad/s", lo=0, lo_open=True)
    offset: float = quantity("constant torque offset, both directions", "N m", default=0.0)
    Tc_neg: float | None = quantity("T_C for v < 0 (magnitude)", "N m", lo=0, optional=True)
    Ts_neg: float | None = quantity("T_S for v < 0 (magnitude)", "N m", lo=0, optional=True)
    sigma2_neg: float | None = quantity("sigma_2 for v < 0", "N m s/rad", lo=0, optional=True)
    vs_neg: float | None = quantity("v_s for v < 0", "rad/s", lo=0, lo_open=True, optional=True)

    def _check_consistency(self) -> None:
        # v < 0 with the fallbacks: Tc_neg alone above Ts is as wrong as Ts_neg < Tc_neg
        pairs = (("Ts", self.Ts, self.Tc), ("Ts_neg", *self._neg_pair()))
        for ts, a, b in pairs:
            if a < b:
                raise ParameterError(
                    f"static friction {a} N m is below the Coulomb friction {b} N m "
                    "(the Stribeck curve would rise, not drop, from rest)",
                    field=self._qual(ts),
                )

    def _neg_pair(self) -> tuple[float, float]:
        return self.negative("Ts"), self.negative("Tc")

    def negative(self, name: str) -> float:
        """Value of ``name`` for v < 0 (falls back to the v >= 0 value)."""
        neg = getattr(self, f"{name}_neg")
        return getattr(self, name) if neg is None else neg

    @property
    def directional(self) -> bool:
        """True if any negative-direction value is given."""
        return any(getattr(self, f"{n}_neg") is not None for n in ("Tc", "Ts", "sigma2", "vs"))


@dataclass(frozen=True, kw_only=True)
class LuGreParams(StribeckParams):
    """LuGre friction, Eqs. 4.4-4.6 (with T_S - T_C, erratum 2).

    sigma0 is either constant (``sigma0``) or deflection-dependent, Eq. 4.33:
    sigma0(z) = k1 + k2 exp(-(z/k3)^2), used when all of ``k1, k2, k3`` are given.
    """

    section: ClassVar[str] = "friction"
    sigma0: float | None = quantity(
        "bristle stiffness, sigma_0 (constant model)", "N m/rad", lo=0, lo_open=True, optional=True
    )
    sigma1: float = quantity("bristle damping, sigma_1", "N m s/rad", lo=0)
    k1: float | None = quantity(
        "sigma0(z) = k1 + k2 exp(-(z/k3)^2): k1", "N m/rad", lo=0, optional=True
    )
    k2: float | None = quantity("sigma0(z): k2", "N m/rad", lo=0, optional=True)
    k3: float | None = quantity("sigma0(z): k3", "rad", lo=0, lo_open=True, optional=True)

    def _check_consistency(self) -> None:
        super()._check_consistency()
        ks = [self.k1, self.k2, self.k3]
        if any(k is not None for k in ks) and not all(k is not None for k in ks):
            missing = [n for n, k in zip(("k1", "k2", "k3"), ks, strict=True) if k is None]
            raise ParameterError("sigma0(z) needs all of k1, k2, k3", field=self._qual(missing[0]))
        if self.sigma0 is None and self.k1 is None:
            raise ParameterError(
                "give either a constant sigma0 or the coefficients k1, k2, k3 of sigma0(z)",
                field=self._qual("sigma0"),
            )
        if self.k1 is not None and self.k1 + self.k2 <= 0:
            raise ParameterError("sigma0(0) = k1 + k2 must be positive", field=self._qual("k1"))

    @property
    def deflection_dependent(self) -> bool:
        """True if sigma0 follows Eq. 4.33 rather than a constant."""
        return self.k1 is not None

    def sigma0_at(self, z: float) -> float:
        """Numeric bristle stiffness at deflection ``z``."""
        if self.deflection_dependent:
            return self.k1 + self.k2 * math.exp(-((z / self.k3) ** 2))
        return self.sigma0


# -- the fixed-load friction rig (Eqs. 4.12-4.13) ----------------------------------------
@dataclass(frozen=True, kw_only=True)
class RigParams(Params):
    """One motor with its gear spring to a fixed (or absent) load, Eq. 4.13.

    J_m theta_m'' = T_ref - K_C theta_m - T_fr. ``K_C = 0`` is a free axis (Eq. 4.11).
    In a linear-axis file (``[meta] units = "linear"``) ``J_m`` is the moving mass [kg],
    ``K_C`` is in N/m and ``rated_torque`` is the rated force [N]; ``counts_per_rev`` is not
    used (a linear encoder's quantum is the log column's resolution in m).
    """

    section: ClassVar[str] = "rig"
    J_m: float = quantity("motor-side inertia, J_m", "kg m^2", lo=0, lo_open=True)
    K_C: float = quantity("motor-side stiffness to the fixed load, K_C (0: free)", "N m/rad", lo=0)
    rated_torque: float | None = quantity(
        "rated motor torque (None: not a motor)", "N m", lo=0, lo_open=True, optional=True
    )
    counts_per_rev: float | None = quantity(
        "encoder counts per motor revolution (None: ideal sensor)", "-", lo=1, optional=True
    )

    @property
    def resolution(self) -> float:
        """Encoder quantum in rad (0 for an ideal sensor)."""
        return 0.0 if self.counts_per_rev is None else 2.0 * math.pi / self.counts_per_rev


# -- the servo drive of a link (torque limit, encoder), for closed-loop simulation -------------
@dataclass(frozen=True, kw_only=True)
class DriveParams(Params):
    """Servo amplifier and encoder of one link's motor (sections ``drive_L``, ``drive_U``).

    The thesis prints neither; presets state the values they assume. Used by the MFC
    controller (torque limit applied inside the controller step) and the Sec. 3.5 simulations
    (encoder quantization of the measured motor angle).
    """

    section: ClassVar[str] = "drive"
    T_max: float = quantity("motor torque limit (symmetric, +-T_max)", "N m", lo=0, lo_open=True)
    counts_per_rev: float | None = quantity(
        "encoder counts per motor revolution (None: ideal sensor)", "-", lo=1, optional=True
    )
    max_speed: float | None = quantity(
        "maximum motor speed (the generated controller's encoder-jump limit is max_speed x "
        "Ts x 2 in counts; absent: 6000 rpm)",
        "rad/s",
        lo=0,
        lo_open=True,
        optional=True,
    )
    T_noise_max: float | None = quantity(
        "limit on the torque-reference noise std at rest from encoder quantization (absent: "
        "reported by codegen's verification, not gated)",
        "N m",
        lo=0,
        lo_open=True,
        optional=True,
    )

    @property
    def resolution(self) -> float:
        """Encoder quantum in rad of motor angle (0 for an ideal sensor)."""
        return 0.0 if self.counts_per_rev is None else 2.0 * math.pi / self.counts_per_rev


# -- acceptance criteria of the generated controller (servoforge codegen's verification) ----
@dataclass(frozen=True, kw_only=True)
class VerifyParams(Params):
    """Limits of the verification gate of ``servoforge codegen`` (section ``verify``).

    Every field has a default (the one stated here); a ``[verify]`` section overrides some.
    The closed-loop limits apply to the SIL of the Sec. 3.5 nominal move; the robustness set
    is the plant's K_c and J_a of both links scaled by ``1 +- robust_Kc`` / ``1 +- robust_Ja``
    on a ``robust_grid`` x ``robust_grid`` grid, with the one-tick computation delay.
    """

    section: ClassVar[str] = "verify"
    robust_Kc: float = quantity(
        "half-width of the spring-constant scaling of the robustness set (0.2: K_c x 0.8..1.2)",
        "-",
        lo=0,
        hi=0.9,
        default=0.2,
    )
    robust_Ja: float = quantity(
        "half-width of the load-inertia scaling of the robustness set (0.2: J_a x 0.8..1.2)",
        "-",
        lo=0,
        hi=0.9,
        default=0.2,
    )
    robust_grid: float = quantity(
        "grid points per axis of the robustness set (odd: the design point is on it)",
        "-",
        lo=2,
        hi=41,
        default=9,
    )
    saturated_ticks_max: float = quantity(
        "ticks with a saturated torque allowed in the nominal move", "-", lo=0, default=0
    )
    track_err_max: float = quantity(
        "final tracking error (load angle - last point) of the double loop", "rad", lo=0,
        lo_open=True, default=1e-4,
    )  # fmt: skip
    single_double_angle_max: float = quantity(
        "load angle of the single-precision loop - the double loop's", "rad", lo=0,
        lo_open=True, default=1e-5,
    )  # fmt: skip
    single_tick_torque_max: float = quantity(
        "one-tick torque error of the single-precision kernel on the double run's inputs",
        "N m", lo=0, lo_open=True, default=2e-4,
    )  # fmt: skip
    double_rel_max: float = quantity(
        "relative torque difference of the double C build and the Python twin", "-", lo=0,
        lo_open=True, default=1e-9,
    )  # fmt: skip

    def _check_consistency(self) -> None:
        if self.robust_grid != int(self.robust_grid):
            raise ParameterError(
                f"must be a whole number, got {self.robust_grid!r}", field=self._qual("robust_grid")
            )


def field_table(cls: type[Params]) -> list[tuple[str, str, str, str]]:
    """Return (name, unit, bounds, doc) for each quantity of ``cls``."""
    rows = []
    for f in fields(cls):
        m = f.metadata
        if "unit" in m:
            bounds = _bounds_text(m) + (" (optional)" if m["optional"] else "")
            rows.append((f.name, m["unit"], bounds, m["doc"]))
    return rows
