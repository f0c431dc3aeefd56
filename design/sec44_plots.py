"""Figures of the Sec. 4.4 verification (after thesis Figs. 4.24-4.32), headless (Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)

from ..models.friction import stiction_step_response  # noqa: E402
from .sec44 import THESIS_SINE_PEAKS, PDRun, SineRun, SquareRun  # noqa: E402

__all__ = ["plot_sine", "plot_square", "plot_pd", "plot_all"]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_sine(runs: dict[int, SineRun], path: Path) -> Path:
    """Figs. 4.24-4.26: displacement under the sine torque and its hysteresis loop."""
    fig, axs = plt.subplots(len(runs), 2, figsize=(10, 3.0 * len(runs)))
    for row, (pct, s) in zip(axs, sorted(runs.items()), strict=True):
        ax = row[0]
        scale, unit = (1e3, "mrad") if s.peak < 0.05 else (1.0, "rad")
        ax.plot(s.t, s.theta * scale, "b-", label="displacement (simulated)")
        if pct in THESIS_SINE_PEAKS:
            ax.axhline(
                THESIS_SINE_PEAKS[pct] * scale, color="r", ls="--", lw=1, label="thesis peak"
            )
            ax.axhline(-THESIS_SINE_PEAKS[pct] * scale, color="r", ls="--", lw=1)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"theta_m [{unit}]")
        ax.set_title(
            f"T0 = {pct:g} % rated: max |theta| {s.peak:.3g} rad, half width {s.half_amplitude:.3g}"
        )
        tw = ax.twinx()
        tw.plot(s.t, s.torque * 1e3, "g-", lw=0.8, alpha=0.6)
        tw.set_ylabel("torque [mN m]", color="g")
        ax.legend(loc="lower right", fontsize=8)
        ax.grid(alpha=0.3)
        ax = row[1]
        ax.plot(s.theta * scale, s.torque * 1e3, "b-", lw=1)
        ax.set_xlabel(f"theta_m [{unit}]")
        ax.set_ylabel("input torque [mN m]")
        ax.set_title("hysteresis" + (" and rolling" if s.rolling else " (presliding)"))
        ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_square(runs: dict[int, SquareRun], path: Path) -> Path:
    """Figs. 4.28-4.30: displacement under the square-wave torque, with the first-edge fit."""
    fig, axs = plt.subplots(len(runs), 2, figsize=(10, 3.0 * len(runs)))
    for row, (pct, s) in zip(axs, sorted(runs.items()), strict=True):
        scale, unit = (1e3, "mrad") if s.peak < 0.05 else (1.0, "rad")
        ax = row[0]
        ax.plot(s.t, s.theta * scale, "b-")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"theta_m [{unit}]")
        ax.set_title(f"square wave +-{pct:g} % rated, period {s.period:g} s: peak {s.peak:.3g} rad")
        tw = ax.twinx()
        tw.plot(s.t, s.torque * 1e3, "g-", lw=0.8, alpha=0.6)
        tw.set_ylabel("torque [mN m]", color="g")
        ax.grid(alpha=0.3)
        ax = row[1]
        te, y = s.edge()
        sel = te < min(s.period / 2, 0.1)
        ax.plot(te[sel] * 1e3, y[sel] * scale, "b-", label="simulated")
        if not s.slides:
            fit = stiction_step_response(te[sel], s.T0, s.J_m, s.fit_c, s.fit_k)
            ax.plot(te[sel] * 1e3, fit * scale, "k--", label=f"2nd order, zeta {s.zeta:.1f}")
        ax.set_xlabel("time [ms]")
        ax.set_ylabel(f"theta_m [{unit}]")
        ax.set_title("first edge (step from rest)" + (": slides" if s.slides else ""))
        ax.legend(loc="lower right", fontsize=8)
        ax.grid(alpha=0.3)
    return _save(fig, path)


_STYLE = {
    "lugre": ("b-", "LuGre"),
    "karnopp": ("r--", "classical, Karnopp"),
    "sgn-euler": ("m:", "classical, plain sgn"),
}


def plot_pd(runs: dict[str, PDRun], path_pos: Path, path_vel: Path) -> list[Path]:
    """Figs. 4.31-4.32: position and velocity responses of the PD loop, with enlarged views."""
    out = []
    for what, path in (("position", path_pos), ("velocity", path_vel)):
        fig, axs = plt.subplots(1, 2, figsize=(11, 4))
        for m, r in runs.items():
            sty, lab = _STYLE.get(m, ("k-", m))
            y = r.theta if what == "position" else r.omega
            axs[0].plot(r.t, y, sty, lw=1, label=lab)
            zoom = r.t >= r.t[-1] - r.settings.window
            yz = (r.reading[zoom] - r.reading[zoom][0]) / r.q if what == "position" else y[zoom]
            axs[1].plot(r.t[zoom], yz, sty, lw=1, label=lab)
        st = next(iter(runs.values())).settings
        if what == "position":
            axs[0].axhline(st.command, color="k", lw=0.8, ls="-.", label="command")
            axs[0].set_ylabel("theta_m [rad]")
            axs[1].set_ylabel("encoder reading - reading at window start [counts]")
        else:
            axs[0].set_ylabel("omega_m [rad/s]")
            axs[1].set_ylabel("omega_m [rad/s]")
        axs[0].set_title(f"PD loop (Eq. 4.37), step {st.command:g} rad, {what}")
        axs[1].set_title(f"enlarged: last {st.window:g} s")
        for ax in axs:
            ax.set_xlabel("time [s]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        axs[0].set_xlim(0, 0.2)  # the transient; the enlarged view shows the end
        out.append(_save(fig, path))
    return out


def plot_all(result: dict, outdir: Path) -> list[Path]:
    """Write every figure of a :func:`servoforge.design.sec44.summary` result."""
    outdir = Path(outdir)
    paths = [
        plot_sine(result["sines"], outdir / "sec44_sine.png"),
        plot_square(result["squares"], outdir / "sec44_square.png"),
    ]
    paths += plot_pd(
        result["pd"], outdir / "sec44_pd_position.png", outdir / "sec44_pd_velocity.png"
    )
    return paths
