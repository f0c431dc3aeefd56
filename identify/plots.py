"""Plots of the identification procedure (matplotlib, Agg backend, PNG files).

One figure per step, modelled on the thesis's figures: the Stribeck map with its fit
(Fig. 4.19), the filtered velocity with the windows used (Figs. 4.17-4.18), the hysteresis
loops with their sigma_0 slopes (Figs. 4.20-4.21), the sigma_0(z) fit (Table 4.6, Eq. 4.33),
and the step response with the fitted second-order response (Fig. 4.23).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .nls.units import unit_system  # noqa: E402
from .procedure import sigma0_z  # noqa: E402
from .report import THESIS_K, ProcedureResult  # noqa: E402
from .stribeck import stribeck_magnitude  # noqa: E402

__all__ = ["write_plots", "write_nls_plots"]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _stribeck(res: ProcedureResult, out: Path) -> list[Path]:
    paths = []
    for label, fit in res.maps.items():
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for d, col, name in ((fit.pos, "C0", "v > 0"), (fit.neg, "C3", "v < 0")):
            if d is None:
                continue
            ax.plot(d.speeds * 30 / math.pi, d.torques * 1e3, "o", color=col, ms=4, label=name)
            s = np.linspace(0, d.speeds.max() * 1.02, 400)
            y = stribeck_magnitude(s, d.Tc, d.Ts - d.Tc, d.vs, d.sigma2)
            tag = "" if d.vs_identified else ", v_s not identifiable"
            ax.plot(
                s * 30 / math.pi,
                y * 1e3,
                "-",
                color=col,
                lw=1.2,
                label=f"Eq. 4.3 fit ({name}{tag})",
            )
            ax.axvline(d.vs * 30 / math.pi, color=col, ls=":", lw=1)
            if d.min_speed_fit is not None:
                ax.axvline(d.min_speed_fit * 30 / math.pi, color=col, ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("|velocity| [rpm, motor side]")
        ax.set_ylabel("|friction torque| [mN m]")
        ax.set_title(f"Stribeck map '{label}': dotted v_s, dashed speed of minimum friction")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(_save(fig, out / f"stribeck_{label}.png"))
    return paths


def _integral(res: ProcedureResult, out: Path) -> list[Path]:
    paths = []
    for r, b in zip(res.integral, res.breakaway, strict=True):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        ax.plot(r.t, r.v_raw, color="0.7", lw=0.6, label="backward difference")
        ax.plot(r.t, r.v_f, color="C0", lw=1.4, label=f"Eqs. 4.27-4.29, tau = {r.tau:g} s")
        ax.axvspan(*r.segment, color="C2", alpha=0.12, label="sliding part used")
        ends = sorted({w[0] for w in r.windows} | {w[1] for w in r.windows})
        idx = np.searchsorted(r.t, ends)
        ax.plot(r.t[idx], r.v_f[idx], "|", color="C2", ms=10, label="window ends")
        for key, c in (("t0", "C1"), ("t1", "C1"), ("t2", "C1")):
            ax.axvline(r.three_point[key], color=c, ls="--", lw=0.8)
        ax.axvline(b.t_break, color="C3", lw=1, label=f"break-away, T_S = {b.Ts * 1e3:.2f} mN m")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("motor velocity [rad/s]")
        ax.set_title(
            f"{Path(r.file).name}: T_C = {r.Tc * 1e3:.3f} mN m, sigma_2 = {r.sigma2:.3g} N m s/rad"
            "\n(dashed: the thesis's t0, t1, t2)",
            fontsize=10,
        )
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(_save(fig, out / f"integral_{Path(r.file).stem}.png"))
    return paths


def _hysteresis(res: ProcedureResult, out: Path) -> list[Path]:
    stick = [h for h in res.hysteresis if not h.sliding]
    slide = [h for h in res.hysteresis if h.sliding]
    if not res.hysteresis:
        return []
    fig, axes = plt.subplots(1, 2 if slide else 1, figsize=(11 if slide else 7, 4.5))
    axes = np.atleast_1d(axes)
    ax = axes[0]
    for k, h in enumerate(stick):
        col = f"C{k % 10}"
        ax.plot(h.theta * 1e3, h.torque * 1e3, color=col, lw=0.6, alpha=0.8)
        zz = np.array([-h.z, h.z])
        mid = 0.5 * (h.theta.max() + h.theta.min())
        ax.plot(
            (zz + mid) * 1e3,
            h.sigma0 * zz * 1e3,
            "--",
            color=col,
            lw=1.2,
            label=f"T0 {h.T0 * 1e3:.1f} mN m: sigma_0 {h.sigma0:.2f}",
        )
    ax.set_xlabel("motor displacement [mrad]")
    ax.set_ylabel("torque [mN m]")
    ax.set_title("stiction: hysteresis loops and sigma_0 = 2 T0 / theta_pp (Eq. 4.32)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    if slide:
        ax = axes[1]
        for k, h in enumerate(slide):
            ax.plot(
                h.theta, h.torque * 1e3, lw=0.6, color=f"C{k % 10}", label=f"T0 {h.T0 * 1e3:.1f}"
            )
        ax.set_xlabel("motor displacement [rad]")
        ax.set_ylabel("torque [mN m]")
        ax.set_title("T0 > T_S: rolling behaviour (no sigma_0)", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return [_save(fig, out / "hysteresis.png")]


def _sigma0z(res: ProcedureResult, out: Path) -> list[Path]:
    if res.sigma0_fit is None:
        return []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    zmax = 0.013
    if res.sigma0_fit is not None:
        zmax = max(zmax, float(res.sigma0_fit.z.max()) * 1.1)
    z = np.linspace(0, zmax, 300)
    if res.sigma0_fit is not None:
        s = res.sigma0_fit
        ax.plot(s.z * 1e3, s.sigma0, "o", color="C0", label="this data (2 T0/theta_pp - K_C)")
        ax.plot(
            z * 1e3,
            sigma0_z(z, s.k1, s.k2, s.k3),
            "-",
            color="C0",
            label=f"fit: k = {s.k1:.2f}, {s.k2:.2f}, {s.k3:.4f}",
        )
    ax.plot(
        z * 1e3,
        sigma0_z(z, *THESIS_K),
        "--",
        color="k",
        label=f"thesis Eq. 4.33 (literature): k = {THESIS_K}",
    )
    if res.truth is not None and res.truth.get("friction") is not None:
        t = res.truth.friction
        if t.deflection_dependent and (t.k1, t.k2, t.k3) != THESIS_K:
            ax.plot(z * 1e3, sigma0_z(z, t.k1, t.k2, t.k3), ":", color="C2", label="truth")
    ax.set_xlabel("deflection amplitude z [mrad]")
    ax.set_ylabel("sigma_0 [N m/rad]")
    ax.set_title("sigma_0(z) = k1 + k2 exp(-(z/k3)^2), Eq. 4.33, least squares")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return [_save(fig, out / "sigma0_z.png")]


def _steps(res: ProcedureResult, out: Path) -> list[Path]:
    paths = []
    for s in res.steps:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        ax.plot(s.t * 1e3, s.theta * 1e3, ".", ms=2.5, color="0.4", label="measured (encoder)")
        ax.plot(
            s.t * 1e3,
            s.fitted * 1e3,
            "-",
            color="C3",
            lw=1.4,
            label=f"2nd order: zeta {s.zeta:.2f}, omega {s.omega:.0f} rad/s",
        )
        ax.set_xlabel("time [ms]")
        ax.set_ylabel("displacement [mrad]")
        ax.set_title(
            f"{Path(s.file).name}: step {s.amplitude * 1e3:.2f} mN m -> sigma_1 = "
            f"{s.sigma1:.4f} N m s/rad, sigma_0 = {s.sigma0:.2f} N m/rad",
            fontsize=10,
        )
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(_save(fig, out / f"step_{Path(s.file).stem}.png"))
    return paths


def write_plots(res: ProcedureResult, out: str | Path) -> list[Path]:
    """Write every plot the result supports into ``out``; return their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for f in (_stribeck, _integral, _hysteresis, _sigma0z, _steps):
        paths += f(res, out)
    return paths


# -- the NLS method's figures ----------------------------------------------------------------
def _model_label(run) -> str:
    """Name of the fitted friction model, for titles and legends."""
    return run.result.model.plot_label(run.result.chosen)


def _display(unit: str, x: np.ndarray) -> tuple[float, str]:
    """Return (factor, unit label) that shows ``x`` readably.

    (factor, unit label) that shows ``x`` [SI ``unit``] readably: milli-units (mrad,
    mN m) below 1, SI above (a linear axis's forces of tens of N).
    """
    big = x.size and float(np.max(np.abs(x))) >= 1.0
    return (1.0, unit) if big else (1e3, f"m{unit}")


def _nls_kinds(run, out: Path) -> list[Path]:
    """Measured vs fitted, and the residual, for the first log of each kind."""
    paths = []
    f = run.result.fit
    seen = set()
    model = _model_label(run)
    for pb, pred, res in zip(run.result.problems, f.predictions, f.residuals, strict=True):
        if pb.kind in seen:
            continue
        seen.add(pb.kind)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
        t = pb.t - pb.t[0]
        sc, mu = _display(pb.unit, pred - res)
        meas = (pred - res) * sc
        what = "force" if pb.unit == "N" else "torque"
        if pb.residual == "position":
            a1.plot(t, meas, ".", ms=2, color="0.4", label="measured")
            a1.plot(t, pred * sc, "-", color="C0", lw=1, label=f"NLS model ({model}), simulated")
            a1.set_ylabel(f"position from start [{mu}]")
        else:
            static = pb.residual == "static"
            friction = "T_fr(v), sgn(v) ~ tanh(v/v_eps)" if static else "T_fr(z, v)"
            a1.plot(t, meas, ".", ms=2, color="0.4", label=f"measured {what}")
            a1.plot(
                t, pred * sc, "-", color="C0", lw=1, label=f"model: J a + K_C theta + {friction}"
            )
            a1.set_ylabel(f"{what} [{mu}]")
        sr, mr = _display(pb.unit, res)  # the residual on its own scale
        a2.set_ylabel(f"model - measured [{mr}]")
        rms = float(np.sqrt(np.mean(res**2)))
        a2.plot(t, res * sr, "-", color="C3", lw=0.7, label=f"RMS {rms * sr:.3g} {mr}")
        kind = "position" if pb.residual == "position" else f"{what} along the measured motion"
        a1.set_title(f"NLS fit ({model}), {pb.kind}: {pb.name}\n(residual: {kind})", fontsize=10)
        a1.legend(fontsize=8)
        a2.legend(fontsize=8, loc="upper right")
        a1.grid(alpha=0.3)
        a2.grid(alpha=0.3)
        a2.set_xlabel("time [s]")
        paths.append(_save(fig, out / f"nls_fit_{pb.kind}.png"))
    return paths


def _nls_stribeck(run, res: ProcedureResult, out: Path) -> list[Path]:
    """Return the fitted Stribeck curve (per direction, with the offset) over the map points."""
    p = run.result.params
    if p is None or not res.maps:
        return []
    linear = unit_system(run.result.problems) == "linear"
    # rotary: rpm and mN m as the procedure's map (Fig. 4.19); linear: mm/s and N
    vs_, ts_ = (1e3, 1.0) if linear else (30 / math.pi, 1e3)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    vmax = 1.0
    for label, fit in res.maps.items():
        for d, col, mk, name in ((fit.pos, "C0", "o", "v > 0"), (fit.neg, "C3", "s", "v < 0")):
            if d is None:
                continue
            vmax = max(vmax, float(d.speeds.max()))
            ax.plot(
                d.speeds * vs_,
                d.torques * ts_,
                mk,
                color=col,
                mfc="none" if name == "v < 0" else col,
                ms=5,
                label=f"map points '{label}' {name}",
            )
    s = np.geomspace(vmax * 1e-3, vmax * 1.05, 400)
    model = _model_label(run)
    for sgn, col, ls, name in ((1, "C0", "-", "v > 0"), (-1, "C3", "--", "v < 0")):
        tc, ts = p.Tc if sgn > 0 else p.negative("Tc"), p.Ts if sgn > 0 else p.negative("Ts")
        s2, vs = (p.sigma2, p.vs) if sgn > 0 else (p.negative("sigma2"), p.negative("vs"))
        # |T_fr| at constant speed: the offset adds in one direction, subtracts in the other
        y = stribeck_magnitude(s, tc, ts - tc, vs, s2) + sgn * p.offset
        ax.plot(s * vs_, y * ts_, ls, color=col, lw=1.2, label=f"NLS Eq. 4.3, {name}")
    v_eps = (run.result.smoothing or {}).get("v_eps")
    if v_eps:
        ax.axvline(v_eps * vs_, color="k", ls=":", lw=1, label="v_eps of sgn(v) ~ tanh(v/v_eps)")
    ax.set_xscale("log")
    if linear:
        ax.set_xlabel("|velocity| [mm/s]")
        ax.set_ylabel("|friction force| [N]")
    else:
        ax.set_xlabel("|velocity| [rpm, motor side]")
        ax.set_ylabel("|friction torque| [mN m]")
    ax.set_title(
        f"Stribeck curve of the NLS fit ({model})\nover the constant-speed map points",
        fontsize=10,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return [_save(fig, out / "nls_stribeck.png")]


def _nls_sigma0(run, out: Path) -> list[Path]:
    fz = run.result.fits.get("z")
    if fz is None or not all(k in fz.names for k in ("k1", "k2", "k3")):
        return []
    ix = [fz.names.index(k) for k in ("k1", "k2", "k3")]
    k1, k2, k3 = (fz.estimate[k] for k in ("k1", "k2", "k3"))
    C = fz.cov[np.ix_(ix, ix)]
    z = np.linspace(0, 4 * max(k3, 1e-9), 300)
    e = np.exp(-((z / k3) ** 2))
    s0 = k1 + k2 * e
    G = np.vstack([np.ones_like(z), e, k2 * e * 2 * z**2 / k3**3]).T
    band = 1.96 * np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", G, np.nan_to_num(C), G), 0))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.fill_between(z * 1e3, s0 - band, s0 + band, color="C0", alpha=0.25, label="95 % band")
    ax.plot(z * 1e3, s0, "-", color="C0", label="NLS sigma0(z), Eq. 4.33")
    truth = run.truth.friction if run.truth is not None and run.truth.get("friction") else None
    if truth is not None:
        ax.plot(z * 1e3, [truth.sigma0_at(x) for x in z], "--", color="k", lw=1, label="truth")
    fc = run.result.fits.get("constant")
    if fc is not None and "sigma0" in fc.estimate:
        ax.axhline(fc.estimate["sigma0"], color="C2", ls=":", label="constant-sigma0 fit")
    ax.set_xlabel("bristle deflection z [mrad]")
    ax.set_ylabel("sigma0 [N m/rad]")
    ax.set_title(f"sigma0(z) by NLS (chosen law: {run.result.chosen})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return [_save(fig, out / "nls_sigma0_z.png")]


def _nls_validation(run, out: Path) -> list[Path]:
    paths = []
    for sim, simp in run.simulated:
        fig, ax = plt.subplots(figsize=(8, 4))
        sc, unit = _display(sim.unit, sim.measured)
        ax.plot(sim.t, sim.measured * sc, ".", ms=2, color="0.4", label="measured")
        ax.plot(
            sim.t,
            sim.simulated * sc,
            "-",
            color="C0",
            lw=1.6,
            label=f"NLS (RMS {sim.rms * sc:.3g} {unit})",
        )
        if simp is not None:
            ax.plot(
                simp.t,
                simp.simulated * sc,
                "--",
                color="C1",
                lw=1,
                label=f"procedure (RMS {simp.rms * sc:.3g} {unit})",
            )
        ax.set_xlabel("time [s]")
        what = "force" if sim.unit == "N" else "torque"
        ax.set_ylabel(f"{what if sim.signal == 'torque' else sim.signal} [{unit}]")
        how = f"model {what} along the measured motion" if sim.signal == "torque" else "simulated"
        ax.set_title(f"validation (held out), {_model_label(run)}, {how}: {sim.name}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(_save(fig, out / f"validation_{Path(sim.name).stem}.png"))
    return paths


def write_nls_plots(run, res: ProcedureResult, out: str | Path) -> list[Path]:
    """Write the NLS figures (fits per kind, Stribeck, sigma0(z) band, validation logs).

    For the classical model (``--model classical``) the same figures without the sigma0(z)
    band (the model has no bristles); its fits and validation logs compare the torque along
    the measured motion, the classical fit's residual.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return [
        *_nls_kinds(run, out),
        *_nls_stribeck(run, res, out),
        *_nls_sigma0(run, out),
        *_nls_validation(run, out),
    ]
