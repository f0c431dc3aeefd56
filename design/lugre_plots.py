"""Figures of the LuGre demonstration (after thesis Figs. 4.3-4.8), headless (Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)

from .lugre_demo import (  # noqa: E402
    BreakAway,
    ConstantVelocity,
    MicroDisplacement,
    SteadyCurve,
    StictionStep,
)

__all__ = ["plot_all"]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_constant_velocity(cv: ConstantVelocity, path: Path) -> Path:
    """Fig. 4.3-4.4: friction at constant velocity, LuGre vs the static model (c)."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(cv.t * 1e3, cv.friction, label="LuGre (Eqs. 4.4-4.6)")
    ax.axhline(cv.stribeck, color="k", ls="--", lw=1, label="static model (c), Eq. 4.7")
    ax.set_xscale("symlog", linthresh=1e-2)
    ax.set_xlabel("time [ms] (symlog)")
    ax.set_ylabel("friction torque [N m]")
    ax.set_title(f"Constant velocity {cv.v:g} rad/s: steady friction {cv.steady_friction:.4f} N m")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_steady_curve(sc: SteadyCurve, vs: float, path: Path) -> Path:
    """LuGre steady state vs Eq. 4.7, and what the printed Eq. 4.6 would give."""
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.semilogx(sc.v / vs, sc.eq47, "k-", label="Stribeck curve, Eq. 4.7")
    ax.semilogx(sc.v / vs, sc.lugre, "o", ms=4, mfc="none", label="LuGre steady state (simulated)")
    ax.semilogx(sc.v / vs, sc.printed, "r--", label="printed Eq. 4.6 (Ts + Tc)")
    ax.set_xlabel("velocity / v_s")
    ax.set_ylabel("friction torque [N m]")
    ax.set_title(f"Steady state: max deviation from Eq. 4.7 {sc.max_rel_error:.1e}")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def plot_breakaway(ok: BreakAway, printed: BreakAway, ts: float, path: Path) -> Path:
    """Velocity against the applied torque ramp, corrected vs printed Eq. 4.6."""
    fig, axs = plt.subplots(1, 2, figsize=(9.6, 3.8))
    for b, style, name in ((ok, "-", "Ts - Tc (corrected)"), (printed, "--", "Ts + Tc (printed)")):
        axs[0].semilogy(b.torque, abs(b.omega) + 1e-12, style, label=name)
        axs[1].plot(b.t, b.friction, style, label=name)
    axs[0].axhline(ok.threshold, color="k", lw=0.8, label="break-away threshold 10 v_s")
    axs[0].axvline(ts, color="g", lw=0.8, label="T_S")
    axs[0].set_ylim(1e-8, 10)
    axs[0].set_xlabel("applied torque [N m] (ramp 1 N m/s)")
    axs[0].set_ylabel("|velocity| [rad/s]")
    axs[0].set_title(
        f"break-away {ok.breakaway_torque:.3f} N m vs printed {printed.breakaway_torque:.3f} N m"
    )
    axs[0].legend(fontsize=8)
    axs[1].set_xlabel("time [s]")
    axs[1].set_ylabel("friction torque [N m]")
    axs[1].set_title("friction during the ramp")
    axs[1].legend(fontsize=8)
    for a in axs:
        a.grid(alpha=0.3)
    return _save(fig, path)


def plot_micro(m: MicroDisplacement, path: Path) -> Path:
    """Figs. 4.5-4.7: torque below T_S, friction, and the micro-displacement."""
    fig, axs = plt.subplots(1, 3, figsize=(12.8, 3.8))
    axs[0].plot(m.t, m.torque, label="applied torque")
    axs[0].plot(m.t, m.friction, "--", label="LuGre friction")
    axs[0].set_xlabel("time [s]")
    axs[0].set_ylabel("torque [N m]")
    axs[0].set_title("Fig. 4.5-4.6: torque and friction")
    axs[0].legend(fontsize=8)
    axs[1].plot(m.t, m.theta * 1e6, label="LuGre")
    axs[1].plot(m.t, m.theta_classical * 1e6, ":", label="classical (c), Karnopp")
    axs[1].set_xlabel("time [s]")
    axs[1].set_ylabel("displacement [urad]")
    axs[1].set_title("Fig. 4.7: micro-displacement")
    axs[1].legend(fontsize=8)
    axs[2].plot(m.theta * 1e6, m.friction)
    axs[2].set_xlabel("displacement [urad]")
    axs[2].set_ylabel("friction torque [N m]")
    axs[2].set_title("friction vs displacement (spring-like)")
    for a in axs:
        a.grid(alpha=0.3)
    return _save(fig, path)


def plot_stiction(st: StictionStep, path: Path) -> Path:
    """Fig. 4.8: step in stiction and the fitted second-order response."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(st.t * 1e3, st.theta * 1e6, label="LuGre simulation")
    ax.plot(st.t * 1e3, st.fit * 1e6, "--", label="fitted 2nd order")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("displacement [urad]")
    ax.set_title(
        f"Step {st.step:g} N m: omega {st.omega:.1f} rad/s (formula {st.omega_formula:.1f}), "
        f"zeta {st.zeta:.3f} ({st.zeta_formula:.3f})",
        fontsize=9,
    )
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_all(results: dict, vs: float, ts: float, outdir: Path) -> list[Path]:
    """Write every figure of the demo to ``outdir``; return the paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    return [
        plot_constant_velocity(
            results["constant_velocity"], outdir / "lugre_constant_velocity.png"
        ),
        plot_steady_curve(results["steady_curve"], vs, outdir / "lugre_steady_curve.png"),
        plot_breakaway(
            results["break_away"], results["break_away_printed"], ts, outdir / "lugre_breakaway.png"
        ),
        plot_micro(results["micro_displacement"], outdir / "lugre_micro_displacement.png"),
        plot_stiction(results["stiction_step"], outdir / "lugre_stiction_step.png"),
    ]
