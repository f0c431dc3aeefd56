"""Oracles for three fleet-statistics mutations that survived ``check`` and the suite (issue
20): the modified z-score without its 0.6745 (against the normal quantile), the outlier test
one-sided, and Holm's step-down not stopping at its first non-rejection (against a p-value
table worked by hand)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats

from servoforge.identify.fleet import drift_flags, outlier_flags

#: 401 values at the normal quantiles (i + 1/2)/401: a sample whose median is mu and whose
#: MAD is the normal's, sigma Phi^-1(3/4) = 0.6745 sigma, to O(1/n)
MU, SIGMA, N = 0.0187, 2e-4, 401


def _rows(extra: dict[str, float]) -> list[dict]:
    q = stats.norm.ppf((np.arange(N) + 0.5) / N)
    rows = [
        {"id": f"R{i:03d}.J1", "status": "ok", "drive": "D", "date": "2026-01-01",
         "friction.Tc": float(MU + SIGMA * x)}
        for i, x in enumerate(q)
    ]  # fmt: skip
    rows += [
        {"id": name, "status": "ok", "drive": "D", "date": "2026-01-01", "friction.Tc": v}
        for name, v in extra.items()
    ]
    return rows


def test_modified_z_is_the_normal_score():
    """For normal data the modified z 0.6745 (x - median)/MAD is (x - mu)/sigma: entries at
    3.6 and -3.6 sigma are flagged with z = +-3.6 (two-sided), those at +-3.4 sigma are not
    (threshold 3.5, Iglewicz and Hoaglin)."""
    extra = {
        "hi": MU + 3.6 * SIGMA,
        "lo": MU - 3.6 * SIGMA,
        "hi_in": MU + 3.4 * SIGMA,
        "lo_in": MU - 3.4 * SIGMA,
    }
    flags = {f["id"]: f for f in outlier_flags(_rows(extra), threshold=3.5)}
    assert set(flags) >= {"hi", "lo"}
    assert not {"hi_in", "lo_in"} & set(flags)
    # 1 %: the sample's MAD is the normal's to O(1/n) and the four extra entries move it
    assert_allclose(flags["hi"]["z"], 3.6, rtol=1e-2)
    assert_allclose(flags["lo"]["z"], -3.6, rtol=1e-2)
    # the quantile sample's own tails reach Phi^-1(1 - 1/802) = 3.02 sigma: none flagged
    assert set(flags) == {"hi", "lo"}


#: Holm at alpha = 0.05 over m = 4 tests, by hand: sorted p against alpha/(m - rank):
#: 0.001 <= 0.0125 reject; 0.020 > 0.0167 stop: nothing after it is rejected, although
#: 0.024 <= 0.025 and 0.040 <= 0.05 would pass their own thresholds
HOLM_TABLE = [("J1", 0.020, False), ("J2", 0.001, True), ("J3", 0.040, False), ("J4", 0.024, False)]


def _drift_rows(table) -> list[dict]:
    """Two dated NLS fits per joint whose T_C change has the two-sided normal p-value of the
    table (NLS: sandwich SE, normal reference)."""
    rows = []
    for joint, p, _ in table:
        t = stats.norm.isf(p / 2)
        se = 1e-4
        for date, tc in (("2026-01-01", 0.0187), ("2026-06-01", 0.0187 + t * se * np.sqrt(2))):
            rows.append(
                {"id": f"R1.{joint}@{date}", "robot": "R1", "joint": joint, "drive": "D",
                 "date": date, "status": "ok", "nls.Tc": tc, "nls.Tc:se": se}
            )  # fmt: skip
    return rows


def test_holm_step_down_stops_at_the_first_non_rejection():
    tests, _ = drift_flags(_drift_rows(HOLM_TABLE), alpha=0.05)
    got = {t["joint"]: t for t in tests}
    assert set(got) == {j for j, _, _ in HOLM_TABLE}
    for joint, p, flagged in HOLM_TABLE:
        assert_allclose(got[joint]["p"], p, rtol=1e-9)  # t -> p -> t round trip
        assert got[joint]["flag"] is flagged, joint


@pytest.mark.parametrize(
    ("table", "expected"),
    [
        # every sorted p under its threshold: all rejected (0.0125, 0.0167, 0.025, 0.05)
        ([0.010, 0.012, 0.020, 0.045], [True, True, True, True]),
        # the smallest already above alpha/m: nothing rejected
        ([0.013, 0.014, 0.015, 0.016], [False, False, False, False]),
    ],
)
def test_holm_all_or_nothing(table, expected):
    rows = _drift_rows([(f"J{i}", p, None) for i, p in enumerate(table)])
    tests, _ = drift_flags(rows, alpha=0.05)
    assert [t["flag"] for t in sorted(tests, key=lambda t: t["joint"])] == expected
