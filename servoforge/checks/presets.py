"""Check rows for the bundled presets: each value against the thesis table it transcribes.

The expected values are typed here from the thesis text (Tables 3.3-3.5, 4.1, 4.3, 4.4, 4.6 and
the numbers printed in Sec. 4.3.4 and Eq. 4.33): they are the thesis's statement. The derived
value is what the normal loader (:func:`~servoforge.models.paramset.load_preset`) reads from the
preset file. Where a preset deliberately differs from the printed table (K_cU, erratum 1) or
fills a value the table does not give, the expected value is the preset's documented
assumption, the row says so, and the preset's ``[meta]`` must state it.

One row per preset and table; its value is the largest relative deviation over the table's
entries, so any single mistyped entry (m_U = 3.30 for 3.00) turns it FAIL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..identify.procedure import TABLE_4_6
from ..models.paramset import load_preset
from . import Row, compare, register

_RPM = 2.0 * math.pi / 60.0  # rpm -> rad/s, the unit conversion at the edge


@dataclass(frozen=True)
class _Entry:
    """One table entry: preset section and field, the thesis's value, how it is printed."""

    section: str
    field: str
    value: float
    printed: str
    assumption: str = ""  # non-empty: the preset's documented reading, and a word it must cite


_T33 = (
    _Entry("arm", "m_L", 2.34, "2.34 kg"),
    _Entry("arm", "m_U", 3.00, "3.00 kg"),
    _Entry("arm", "l_L", 0.25, "0.25 m"),
    _Entry("arm", "l_U", 0.53, "0.53 m"),
    _Entry("arm", "l_gL", 0.19, "0.19 m"),
    _Entry("arm", "l_gU", 0.30, "0.30 m"),
    _Entry("joint_L", "J_m", 2.09e-5, "2.09e-5 kg m^2"),
    _Entry("joint_U", "J_m", 1.95e-5, "1.95e-5 kg m^2"),
    _Entry("joint_L", "J_a", 6.93e-2, "6.93e-2 kg m^2"),
    _Entry("joint_U", "J_a", 8.50e-3, "8.50e-3 kg m^2"),
    _Entry("joint_L", "K_c", 213.60, "213.60 N m/rad"),
    _Entry("joint_U", "K_c", 108.55, "printed 10855 N m/rad", assumption="erratum 1"),
    _Entry("joint_L", "N", 120.0, "120"),
    _Entry("joint_U", "N", 80.0, "80"),
)
_T34 = (
    _Entry("gains", "f_gLFF", 8.0, "8 Hz"),
    _Entry("gains", "f_gUFF", 19.0, "19 Hz"),
    _Entry("gains", "f_gLFB", 6.0, "6 Hz"),
    _Entry("gains", "f_gUFB", 7.0, "7 Hz"),
    _Entry("gains", "f_gLOB", 100.0, "100 Hz"),
    _Entry("gains", "f_gUOB", 100.0, "100 Hz"),
)
_T35 = (
    _Entry("gains", "f_gLFF", 7.0, "7 Hz"),
    _Entry("gains", "f_gUFF", 11.0, "11 Hz"),
    _Entry("gains", "f_gLFB", 5.0, "5 Hz"),
    _Entry("gains", "f_gUFB", 15.0, "15 Hz"),
    # Table 3.5 lists no observer frequencies: the preset keeps Table 3.4's
    _Entry("gains", "f_gLOB", 100.0, "not in Table 3.5", assumption="Table 3.4"),
    _Entry("gains", "f_gUOB", 100.0, "not in Table 3.5", assumption="Table 3.4"),
)
_T41 = (
    _Entry("rig", "J_m", 1.0, "J = 1 kg m^2"),
    _Entry("friction", "sigma0", 1.0e5, "10^5 N m/rad"),
    _Entry("friction", "sigma1", math.sqrt(1.0e5), "sqrt(10^5) N m s/rad"),
    _Entry("friction", "sigma2", 0.4, "0.4 N m s/rad"),
    _Entry("friction", "Tc", 1.0, "1 N m"),
    _Entry("friction", "Ts", 1.5, "1.5 N m"),
    _Entry("friction", "vs", 0.001, "0.001 rad/s"),
)
_T43_44 = (
    _Entry("friction", "Tc", 1.87e-2, "Table 4.3: 1.87e-2 N m"),
    _Entry("friction", "sigma2", 3.79e-4, "Table 4.3: 3.79e-4 N m/rad/sec"),
    _Entry("friction", "Ts", 2.15e-2, "Table 4.3: 2.15e-2 N m"),
    _Entry("friction", "vs", 35.0 * _RPM, "Table 4.4: 35 rpm (motor side)", "erratum 9"),
)
_SEC434 = (
    _Entry("friction", "k1", 2.06, "Eq. 4.33: k1 = 2.06"),
    _Entry("friction", "k2", 4.4, "Eq. 4.33: k2 = 4.4"),
    _Entry("friction", "k3", 0.004, "Eq. 4.33: k3 = 0.004"),
    _Entry("friction", "sigma1", 0.06, "Sec. 4.3.4 (4): 0.06 N m/rad/sec"),
    _Entry("rig", "rated_torque", 0.095, "Sec. 4.3.4 (3): rated torque 0.095 N m"),
)

_TABLES = (
    ("presets.2link.table3.3", "thesis-2link", "Table 3.3", _T33),
    ("presets.2link.table3.4", "thesis-2link", "Table 3.4", _T34),
    ("presets.2link-inertia.table3.3", "thesis-2link-inertia", "Table 3.3", _T33),
    ("presets.2link-inertia.table3.5", "thesis-2link-inertia", "Table 3.5", _T35),
    ("presets.lugre.table4.1", "lugre-table-4.1", "Table 4.1", _T41),
    ("presets.axis-b.table4.3-4.4", "axis-b", "Tables 4.3, 4.4", _T43_44),
    ("presets.axis-b.sec4.3.4", "axis-b", "Eq. 4.33, Sec. 4.3.4 (3)-(4)", _SEC434),
)

# Table 4.6 as printed: T0 [% of rated torque] and sigma_0 [N m/rad].
_T46 = ((2, 9.50), (5, 5.93), (8, 4.75), (10, 5.59), (15, 3.65), (20, 2.60), (25, 2.06))


def _meta_text(ps) -> str:
    return " ".join(str(s) for k in ("sources", "assumptions") for s in ps.meta.get(k, []))


def _table_row(rid: str, name: str, ref: str, entries: tuple[_Entry, ...]) -> Row:
    ps = load_preset(name)
    meta = _meta_text(ps)
    worst, parts, bad, notes = 0.0, [], [], []
    for e in entries:
        got = getattr(ps[e.section], e.field)
        dev = math.inf if got is None else abs(got - e.value) / abs(e.value)
        if e.assumption and e.assumption not in meta:
            dev = math.inf  # a reading the preset does not document is not a reading
            notes.append(f"{e.field}: the preset's [meta] does not cite {e.assumption!r}")
        worst = max(worst, dev)
        label = f"{e.section}.{e.field}"
        parts.append(f"{label} {got:.6g}")
        if dev > 1e-12:
            bad.append(f"{label} = {got} but the thesis gives {e.printed} ({e.value:.6g})")
        if e.assumption:
            notes.append(
                f"{label}: {e.printed}; the preset's documented assumption ({e.assumption}, "
                f"cited in its [meta]) is {e.value:.6g}"
            )
    detail = "; ".join(bad + notes) or "every entry as printed"
    return compare(
        rid,
        f"{ref}, preset {name}",
        f"the preset {name} carries {ref}'s values ({len(entries)} entries; largest relative "
        "deviation)",
        expected=0.0,
        value=worst,
        rtol=0.0,
        atol=1e-12,
        detail=f"{detail}. Loaded: " + ", ".join(parts),
    )


@register(*(t[0] for t in _TABLES), "presets.table4.6-data")
def _presets() -> list[Row]:
    rows = [_table_row(*t) for t in _TABLES]
    dev = max(
        (abs(a[0] - b[0]) + abs(a[1] - b[1]) / b[1] for a, b in zip(TABLE_4_6, _T46, strict=True)),
        default=0.0,
    )
    if len(TABLE_4_6) != len(_T46):
        dev = math.inf
    rows.append(
        compare(
            "presets.table4.6-data",
            "Table 4.6",
            "the sigma_0 points that identify uses for the thesis's Table 4.6 are the printed ones",
            expected=0.0,
            value=dev,
            rtol=0.0,
            atol=1e-12,
            detail="identify.procedure.TABLE_4_6 against Table 4.6 as printed: "
            + ", ".join(f"{p} %: {s}" for p, s in _T46),
        )
    )
    return rows
