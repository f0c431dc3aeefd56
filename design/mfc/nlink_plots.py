"""Figures of the n-axis closed loop (:mod:`.nlink_sim`): one row per axis (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

from .nlink_sim import RobotCaseResult

__all__ = ["plot_robot_case"]


def plot_robot_case(res: RobotCaseResult, path: str | Path, title: str = "") -> Path:
    """Plot each axis's move and coupling deviation; return the figure's path.

    Per axis: the load angle's move (reference and plant) and its coupling deviation with
    and without the decoupling compensation (all references moving minus the axis alone).

    Returns
    -------
    Path
        The PNG written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(res.names)
    fig, axes = plt.subplots(n, 2, figsize=(11, 1.9 * n + 0.8), sharex=True, squeeze=False)
    colors = {"compensated": "C0", "uncompensated": "C3"}
    for i, name in enumerate(res.names):
        a0, a1 = axes[i]
        b = res.runs["compensated"][0]
        a0.plot(b.t, b.ref[:, i], "k--", lw=1, label="reference")
        for key, rs in res.runs.items():
            a0.plot(rs[0].t, rs[0].theta_a[:, i], color=colors[key], lw=1, label=key)
            dev = rs[0].theta_a[:, i] - rs[1 + i].theta_a[:, i]
            a1.plot(rs[0].t, dev * 1e6, color=colors[key], lw=1, label=key)
        a0.set_ylabel(f"{name}\n[rad]", fontsize=8)
        a1.set_ylabel("coupling dev.\n[urad]", fontsize=8)
        for ax in (a0, a1):
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=7)
        if i == 0:
            a0.legend(fontsize=7, loc="best")
            a1.legend(fontsize=7, loc="best")
            a0.set_title("load angle", fontsize=9)
            a1.set_title("coupling deviation (all moving - axis alone)", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]", fontsize=8)
    fig.suptitle(title or f"n-axis MFC, {res.move} move", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
