"""A simulated fleet: virtual-rig data sets for many joints and dates, plus the fleet file.

Every joint is the virtual rig of :mod:`servoforge.identify.virtual_rig` with its own friction
(the drive type's nominal values times a seeded joint-to-joint factor) and its own noise seed
per date. Chosen joints get their friction (T_C, T_S, sigma_2) raised at the last date: the
wear the drift flags must find. The experiment set is reduced to what the fleet's drift test
needs (constant-speed runs at ``speeds_rpm``, both directions), so a fleet of 36 data sets
simulates in seconds; ``kinds`` adds the other experiments.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..models.params import RigParams
from ..models.paramset import ParameterSet, atomic_write_text, load_preset
from .virtual_rig import RigSettings, write_rig_dataset

__all__ = ["DriveType", "DRIVE_TYPES", "FleetTruth", "make_virtual_fleet"]

#: Reduced constant-speed set [rpm, motor side]: dense around v_s = 35 rpm, 11 points per
#: direction so the Eq. 4.3 fit keeps 7 degrees of freedom for its standard errors.
FLEET_SPEEDS_RPM = (5, 10, 15, 20, 30, 40, 60, 100, 150, 200, 300)


@dataclass(frozen=True)
class DriveType:
    """A drive type: a scaling of preset axis-b's friction and inertia (this project's)."""

    name: str
    friction_scale: float
    inertia_scale: float
    torque_scale: float


#: Two drive types: axis B itself and a larger motor of the same family (values assumed).
DRIVE_TYPES = (
    DriveType("SGMAH-A3/HD80", 1.0, 1.0, 1.0),
    DriveType("SGMAH-A5/HD80", 1.6, 1.6, 1.67),
)


@dataclass
class FleetTruth:
    """What the simulated fleet was made with."""

    fleet_file: Path
    changed: dict[str, float]  # "robot.joint" -> friction factor at the last date
    truth: dict[str, ParameterSet]  # entry id -> parameter set simulated


def _scaled(ps: ParameterSet, fric_k: float, dt: DriveType) -> ParameterSet:
    f, rig = ps.friction, ps.rig
    fr = replace(
        f,
        Tc=f.Tc * fric_k * dt.friction_scale,
        Ts=f.Ts * fric_k * dt.friction_scale,
        sigma2=f.sigma2 * fric_k * dt.friction_scale,
    )
    rg = RigParams(
        J_m=rig.J_m * dt.inertia_scale,
        K_C=rig.K_C,
        rated_torque=rig.rated_torque * dt.torque_scale,
        counts_per_rev=rig.counts_per_rev,
    )
    return ps.replace(friction=fr, rig=rg)


def make_virtual_fleet(
    out: str | Path,
    *,
    n_joints: int = 12,
    dates: Sequence[_dt.date] = (
        _dt.date(2026, 1, 15),
        _dt.date(2026, 4, 15),
        _dt.date(2026, 7, 15),
    ),
    changed: Mapping[int, float] | None = None,
    seed: int = 1,
    spread: float = 0.05,
    speeds_rpm: Sequence[float] = FLEET_SPEEDS_RPM,
    kinds: tuple[str, ...] = ("constant_speed",),
    settings: Mapping[str, object] | None = None,
) -> FleetTruth:
    """Simulate ``n_joints`` joints (3 per robot, alternating drive types) at ``dates``.

    ``changed`` maps a joint index to the factor its friction gets at the last date
    (default: joints 2, 7, 10 at 1.3, 1.4, 1.5). ``spread`` is the joint-to-joint standard
    deviation of the friction (log-normal). ``settings`` overrides fields of
    :class:`~servoforge.identify.virtual_rig.RigSettings` (e.g. fewer sine amplitudes).
    Writes one data set per entry under ``out`` and ``out/fleet.toml``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    changed = {2: 1.3, 7: 1.4, 10: 1.5} if changed is None else dict(changed)
    base = load_preset("axis-b")
    rng = np.random.default_rng(seed)
    joint_k = np.exp(spread * rng.standard_normal(n_joints))
    lines = [
        "# Simulated fleet (servoforge.identify.fleet_sim): virtual rigs, seeded.",
        "[fleet]",
        f'name = "virtual fleet, seed {seed}"',
        "",
    ]
    truth: dict[str, ParameterSet] = {}
    ch_names: dict[str, float] = {}
    rig_settings = replace(RigSettings(), speeds_rpm=tuple(speeds_rpm), **dict(settings or {}))
    for j in range(n_joints):
        robot, joint = f"R{j // 3 + 1:02d}", f"J{j % 3 + 1}"
        dtype = DRIVE_TYPES[j % 3 % 2]  # J1, J3 one type, J2 the other
        if j in changed:
            ch_names[f"{robot}.{joint}"] = changed[j]
        for d_i, date in enumerate(dates):
            k = joint_k[j] * (changed.get(j, 1.0) if d_i == len(dates) - 1 else 1.0)
            ps = _scaled(base, float(k), dtype)
            eid = f"{robot}.{joint}.{date.isoformat()}"
            rel = Path(robot) / joint / date.isoformat()
            st = replace(rig_settings, seed=int(seed * 100003 + j * 101 + d_i))
            write_rig_dataset(ps, out / rel, st, only=kinds)
            truth[eid] = ps
            lines += [
                "[[entry]]",
                f'robot = "{robot}"',
                f'joint = "{joint}"',
                f'drive = "{dtype.name}"',
                f"date = {date.isoformat()}",
                f"temperature = {25.0 + 2.0 * d_i:.1f}",
                f'manifest = "{rel.as_posix()}/manifest.toml"',
                "",
            ]
    atomic_write_text(out / "fleet.toml", "\n".join(lines))
    return FleetTruth(out / "fleet.toml", ch_names, truth)
