"""Figures of the interpolation study (Figs. 2.7-2.17 equivalents), headless PNGs.

Every figure is on the points' own time base: the successive output is shifted back by its
constant 2 Tsu delay so that it lies on top of the spline (the caption says so).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless; set here, before pyplot, not globally
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .interp import InterpResult  # noqa: E402
from .ptc import PTCResult  # noqa: E402
from .spline import SplineResult  # noqa: E402

__all__ = ["plot_trajectory", "plot_demo", "plot_ptc"]

_STYLE = {
    "successive": dict(color="C0", lw=1.8),
    "successive (no rest rule)": dict(color="C0", lw=1.2, ls="--"),
    "spline-not-a-knot": dict(color="C3", lw=1.2),
    "spline-clamped": dict(color="C2", lw=1.2, ls="-."),
}


def _t(res: InterpResult | SplineResult) -> np.ndarray:
    return 1e3 * (res.t_aligned if isinstance(res, InterpResult) else res.t)


def plot_trajectory(
    res: InterpResult, points_t: np.ndarray, X: np.ndarray, names: list[str], path: str | Path
) -> Path:
    """Position, velocity and acceleration per axis, with the points."""
    na = len(names)
    fig, axs = plt.subplots(3, na, figsize=(5 * na, 7.5), sharex=True, squeeze=False)
    t = 1e3 * res.t_aligned
    for k, nm in enumerate(names):
        axs[0, k].plot(t, res.x[:, k], label="successive, shifted by -2 Tsu")
        axs[0, k].plot(1e3 * points_t, X[:, k], "ko", ms=4, label="points")
        axs[0, k].set_title(nm)
        axs[1, k].plot(t, res.v[:, k])
        axs[2, k].plot(t, res.a[:, k])
        axs[0, k].set_ylabel("position")
        axs[1, k].set_ylabel("velocity [/s]")
        axs[2, k].set_ylabel("acceleration [/s^2]")
        axs[2, k].set_xlabel("time [ms]")
        axs[0, k].legend(fontsize=8)
        for a in axs[:, k]:
            a.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_demo(
    name: str,
    X: np.ndarray,
    results: dict[str, InterpResult | SplineResult],
    path: str | Path,
    Tsu: float,
) -> Path:
    """Fig. 2.7-2.9 style: position (full and near the goal), velocity, acceleration, jerk."""
    fig, axs = plt.subplots(5, 1, figsize=(8, 12), sharex=True)
    tk = 1e3 * Tsu * np.arange(len(X))
    for key, res in results.items():
        st = _STYLE.get(key, {})
        t = _t(res)
        axs[0].plot(t, res.x[:, 0], label=key, **st)
        axs[1].plot(t, res.x[:, 0] - X[-1], **st)
        axs[2].plot(t, res.v[:, 0], **st)
        axs[3].plot(t, res.a[:, 0], **st)
        axs[4].plot(t, res.j[:, 0], **st)
    axs[0].plot(tk, X, "ko", ms=5, label="2 ms points")
    axs[1].plot(tk, X - X[-1], "ko", ms=5)
    span = max(np.ptp(X), 1e-12)
    axs[1].set_ylim(-0.15 * span, 0.15 * span)
    axs[1].axhline(0, color="k", lw=0.6)
    labels = ["position [m]", "x - goal [m] (zoom)", "velocity [m/s]", "accel. [m/s^2]", "jerk"]
    for a, lab in zip(axs, labels, strict=True):
        a.set_ylabel(lab)
        a.grid(alpha=0.3)
    axs[4].set_ylabel("jerk [m/s^3]")
    axs[4].set_xlabel("time of the points [ms] (successive output shifted by -2 Tsu)")
    axs[0].legend(fontsize=8, loc="best")
    axs[0].set_title(f"demo '{name}': successive 3-point interpolation vs cubic splines")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


_WINDOWS = (
    ("full", None),
    ("initial 16-24 ms (Fig. 2.11/2.15)", (16, 24)),
    ("transient 49-55 ms (Fig. 2.12/2.16)", (49, 55)),
    ("steady 79-100 ms (Fig. 2.13/2.17)", (79, 100)),
)


def plot_ptc(
    study: dict[tuple[str, float], tuple[PTCResult, dict]], directory: str | Path
) -> list[Path]:
    """Plot Figs. 2.10-2.17 (the PTC study).

    Figs. 2.10-2.17: per method, reference and responses (nominal, mass error) in four
    windows, plus one figure of the tracking errors of all methods.
    """
    d = Path(directory)
    outs = []
    methods = sorted(
        {k[0] for k in study}, key=["successive", "spline-not-a-knot", "spline-clamped"].index
    )
    for method in methods:
        fig, axs = plt.subplots(2, 2, figsize=(11, 7.5))
        for ax, (title, win) in zip(axs.ravel(), _WINDOWS, strict=True):
            first = True
            for (m, me), (res, _) in study.items():
                if m != method:
                    continue
                t = 1e3 * res.t
                if first:
                    ax.plot(t, res.x_ref, "k-", lw=1.0, label="reference")
                    first = False
                lab = "response, M exact" if me == 0 else f"response, plant M {1 + me:.0%}"
                ax.plot(t, res.x, lw=1.4, ls="-" if me == 0 else "--", label=lab)
            if win is not None:
                ax.set_xlim(*win)
                sel = (t >= win[0]) & (t <= win[1])
                ys = np.concatenate(
                    [
                        np.r_[r.x[sel], r.x_ref[sel]]
                        for (m, _), (r, _) in study.items()
                        if m == method
                    ]
                )
                pad = 0.1 * max(np.ptp(ys), 1e-9)
                ax.set_ylim(ys.min() - pad, ys.max() + pad)
            ax.set_title(title, fontsize=10)
            ax.set_xlabel("time [ms]")
            ax.set_ylabel("position [m]")
            ax.grid(alpha=0.3)
        axs[0, 0].legend(fontsize=8)
        fig.suptitle(f"PTC with {method} commands (Figs. 2.10-2.17); successive shifted by -2 Tsu")
        fig.tight_layout()
        p = d / f"ptc_{method}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        outs.append(p)
    fig, axs = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for (m, me), (res, _) in study.items():
        ax = axs[0 if me == 0 else 1]
        ax.plot(1e3 * res.t, 1e6 * res.error, label=m, **{k: v for k, v in _STYLE[m].items()})
    axs[0].set_title("tracking error x_ref - x, plant mass exact")
    axs[1].set_title("tracking error, plant mass +20 %")
    for ax in axs:
        ax.set_ylabel("error [um]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axs[1].set_xlabel("time [ms]")
    fig.tight_layout()
    p = d / "ptc_error.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    outs.append(p)
    return outs
