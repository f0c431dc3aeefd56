"""Figures of a fleet run: distributions per drive type and per-joint trends (Agg)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)
import numpy as np  # noqa: E402

__all__ = ["write_fleet_plots", "PLOT_PARAMS"]

#: Parameters drawn (the first map label is used when there are several).
PLOT_PARAMS = ("Tc", "sigma2")


def _param_key(rows: list[dict], name: str) -> str | None:
    """``nls.NAME`` when the NLS ran, else the first map's ``map_LABEL.NAME``."""
    if any(f"nls.{name}" in r for r in rows):
        return f"nls.{name}"
    keys = sorted({k for r in rows for k in r if k.startswith("map_") and k.endswith("." + name)})
    return keys[0] if keys else None


def write_fleet_plots(fr, outdir: Path) -> list[Path]:
    """Write ``fleet_distributions.png`` and ``fleet_trends.png``; return their paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    rows = [r for r in fr.rows if r.get("status") == "ok"]
    keys = [k for k in (_param_key(rows, p) for p in PLOT_PARAMS) if k is not None]
    if not rows or not keys:
        return []
    drives = sorted({r["drive"] for r in rows})
    dates = sorted({r["date"] for r in rows})
    out_ids = defaultdict(set)
    for o in fr.outliers:
        out_ids[o["param"]].add(o["id"])
    drift_ids = defaultdict(set)
    for d in fr.drift:
        if d["flag"]:
            drift_ids[d["param"]].add(d["id"])
    paths = []

    # distributions: one panel per parameter and drive type, values by date
    fig, axs = plt.subplots(
        len(keys), len(drives), figsize=(4.2 * len(drives), 3.2 * len(keys)), squeeze=False
    )
    rng = np.random.default_rng(0)  # jitter only
    for i, k in enumerate(keys):
        for j, drive in enumerate(drives):
            ax = axs[i, j]
            rs = [r for r in rows if r["drive"] == drive and isinstance(r.get(k), float)]
            for r in rs:
                x = dates.index(r["date"]) + 0.15 * rng.uniform(-1, 1)
                bad = r["id"] in out_ids[k]
                ax.plot(
                    x,
                    r[k],
                    "o",
                    color="r" if bad else "b",
                    ms=6 if bad else 4,
                    mfc="none" if not bad else "r",
                )
            for d_i, d in enumerate(dates):
                xs = [r[k] for r in rs if r["date"] == d]
                if xs:
                    ax.hlines(np.median(xs), d_i - 0.3, d_i + 0.3, color="k", lw=1)
            ax.set_xticks(range(len(dates)), [d or "-" for d in dates], rotation=20, fontsize=8)
            ax.set_title(f"{drive}: {k.split('.', 1)[1]} (n = {len(rs)})", fontsize=9)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(k.split(".", 1)[1] + (" [N m]" if "Tc" in k else " [N m s/rad]"))
    fig.suptitle(
        "fleet: distributions per drive type (median bar; red: robust-z outlier)", fontsize=10
    )
    fig.tight_layout()
    paths.append(outdir / "fleet_distributions.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    # trends: each joint over dates with its 95 % interval; drift-flagged steps in red
    fig, axs = plt.subplots(
        len(keys), len(drives), figsize=(4.2 * len(drives), 3.2 * len(keys)), squeeze=False
    )
    for i, k in enumerate(keys):
        for j, drive in enumerate(drives):
            ax = axs[i, j]
            by_joint = defaultdict(list)
            for r in rows:
                if r["drive"] == drive and isinstance(r.get(k), float):
                    by_joint[(r["robot"], r["joint"])].append(r)
            for _joint, rs in sorted(by_joint.items()):
                rs = sorted(rs, key=lambda r: r["date"])
                x = [dates.index(r["date"]) for r in rs]
                y = np.array([r[k] for r in rs])
                lo = np.array([r.get(k + ":lo", r[k]) for r in rs])
                hi = np.array([r.get(k + ":hi", r[k]) for r in rs])
                flagged = any(r["id"] in drift_ids[k] for r in rs)
                ax.errorbar(
                    x,
                    y,
                    yerr=[y - lo, hi - y],
                    fmt="-o",
                    ms=3,
                    lw=1.5 if flagged else 0.8,
                    color="r" if flagged else "0.4",
                    capsize=2,
                )
            ax.set_xticks(range(len(dates)), [d or "-" for d in dates], rotation=20, fontsize=8)
            ax.set_title(f"{drive}: {k.split('.', 1)[1]} per joint", fontsize=9)
            ax.grid(alpha=0.3)
    fig.suptitle(
        f"fleet: trends with 95 % intervals (red: drift flag, Holm alpha {fr.fleet.alpha:g})",
        fontsize=10,
    )
    fig.tight_layout()
    paths.append(outdir / "fleet_trends.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths
