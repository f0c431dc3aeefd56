"""Plots of the MFC cases (modelled on thesis Figs. 3.8-3.15), robustness grid and Bode plots.

Matplotlib with the Agg backend; every function writes one PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import RobustnessGrid  # noqa: E402
from .simulation import CaseResult, forward_tip  # noqa: E402

__all__ = ["plot_case", "plot_robustness", "plot_bode"]


def plot_case(results: list[CaseResult], path: Path, title: str) -> Path:
    """Link L and U responses of one or more runs of a case (like Figs. 3.8-3.15).

    Rows: link L, link U. Columns: load angle and reference (change from the start, mrad);
    coupling deviation (response to both references minus to the own one only, urad);
    applied motor torque (N m). The last row: end-effector deviation from the line (mm).
    """
    fig, ax = plt.subplots(3, 3, figsize=(13, 9), constrained_layout=True)
    for res in results:
        lab = f"{res.name} ({res.variant})"
        b = res.both
        for i, link in enumerate("LU"):
            th0 = b.ref[0, i]
            ax[i, 0].plot(b.t, (b.theta_a[:, i] - th0) * 1e3, label=lab)
            if link in res.own:
                ax[i, 1].plot(b.t, (b.theta_a[:, i] - res.own[link].theta_a[:, i]) * 1e6, label=lab)
            ax[i, 2].plot(b.t, b.T[:, i], lw=0.5, alpha=0.8, label=lab)
        tip = forward_tip(b.theta_a, res.p_arm)
        p0, p1 = forward_tip(b.ref[[0, -1]], res.p_arm)
        u = (p1 - p0) / np.linalg.norm(p1 - p0)
        d = tip - p0[None, :]
        ax[2, 0].plot(b.t, (d[:, 0] * u[1] - d[:, 1] * u[0]) * 1e3, label=lab)
        ax[2, 1].plot(d @ u * 1e3, (d[:, 0] * u[1] - d[:, 1] * u[0]) * 1e3, label=lab)
    b = results[0].both
    for i, link in enumerate("LU"):
        ax[i, 0].plot(b.t, (b.ref[:, i] - b.ref[0, i]) * 1e3, "k--", lw=1, label="reference")
        ax[i, 0].set_ylabel(f"link {link}: theta_a - theta_a(0) [mrad]")
        ax[i, 1].set_ylabel(f"link {link}: coupling deviation [urad]")
        ax[i, 2].set_ylabel(f"link {link}: motor torque [N m]")
    ax[2, 0].set_ylabel("tip off the line [mm]")
    ax[2, 1].set_xlabel("along the line [mm]")
    ax[2, 1].set_ylabel("tip off the line [mm]")
    ax[2, 2].axis("off")
    ax[2, 2].text(
        0,
        0.5,
        "\n".join(f"{r.name} ({r.variant}): {r.doc}" for r in results),
        wrap=True,
        fontsize=8,
        va="center",
    )
    for a in ax.ravel()[:-1]:
        a.grid(True, alpha=0.3)
    for a in (ax[0, 0], ax[0, 1], ax[0, 2], ax[1, 0], ax[1, 1], ax[1, 2], ax[2, 0]):
        a.set_xlabel("t [s]")
    ax[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_robustness(grid: RobustnessGrid, path: Path, title: str) -> Path:
    """Spectral radius of the sampled loop over spring and inertia errors, stable region."""
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    K, J = np.meshgrid(grid.e_K * 100, grid.e_J * 100)
    m = ax.pcolormesh(
        K,
        J,
        grid.rho,
        shading="nearest",
        cmap="RdYlGn_r",
        vmin=min(0.999, grid.rho.min()),
        vmax=max(1.001, grid.rho.max()),
    )
    ax.contour(K, J, grid.rho, levels=[1.0], colors="k", linewidths=2)
    fig.colorbar(m, ax=ax, label="spectral radius of the sampled closed loop")
    ax.plot([0], [0], "ko")
    ax.plot([20], [0], "bs", label="+20 % K_c (Sec. 3.5)")
    ax.plot([0], [5], "b^", label="+5 % J_a (Sec. 3.5)")
    ax.set_xlabel("spring constant error of the plant, K_c [%]")
    ax.set_ylabel("load inertia error of the plant, J_a [%]")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_bode(
    f_hz: np.ndarray, curves: dict[str, dict[str, np.ndarray]], path: Path, title: str
) -> Path:
    """Bode magnitudes: tracking (reference -> load angle) and disturbance (load torque -> angle).

    ``curves`` maps a label (e.g. "observer compensation on") to :func:`bode_data` output.
    """
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), constrained_layout=True, sharex=True)
    for lab, c in curves.items():
        for i, link in enumerate("LU"):
            ax[0, i].semilogx(f_hz, 20 * np.log10(c[f"track_{link}"]), label=lab)
            ax[1, i].semilogx(f_hz, 20 * np.log10(c[f"dist_{link}"]), label=lab)
    for i, link in enumerate("LU"):
        ax[0, i].set_title(f"link {link}: theta_aref -> theta_a")
        ax[0, i].set_ylabel("|H| [dB]")
        ax[1, i].set_title(f"link {link}: load torque -> theta_a")
        ax[1, i].set_ylabel("|H| [dB rad/(N m)]")
        ax[1, i].set_xlabel("f [Hz]")
    for a in ax.ravel():
        a.grid(True, which="both", alpha=0.3)
    ax[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
