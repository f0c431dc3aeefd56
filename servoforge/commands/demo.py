"""``servoforge demo``: the whole path on bundled data, in one command.

check (the rows the path relies on) -> identify (the bundled axis-B logs) -> design (MFC of
thesis-2link-tuned) -> interpolate (the Sec. 3.5 spot-welding move) -> codegen (single precision,
with the identified LuGre friction compensating both motors) -> compile (gcc, clang, the
Cortex-M4F cross compiler where installed) -> SIL (closed loop with the nonlinear plant, C vs
Python). A progress line per stage, a one-screen summary, and ``report.md`` with its figures
in ``--out``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..models.errors import InputError
from ..models.jsonio import write_json
from ..models.outdir import result_dir
from ..models.paramset import atomic_write_text, load_preset
from ._common import output_dir

NAME = "demo"

#: check rows the demo's path relies on (substring patterns of their ids)
CHECK_PATTERNS = ("interp.eq2.7", "interp.delay", "lugre.steady")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser(
        NAME,
        help="the whole path on bundled data: check, identify, design, interp, codegen, SIL",
        description="Run the toolkit end to end on its bundled data and presets and write a "
        "report with figures: the check rows the path needs, friction identification from "
        "the bundled axis-B logs, the MFC design of thesis-2link-tuned, the interpolated "
        "spot-welding move, the generated C library (single precision, with the identified "
        "LuGre friction compensation), its strict builds and its software-in-the-loop "
        "verification against the Python design in closed loop with the nonlinear plant.",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output directory; a rerun replaces only the files servoforge wrote there",
    )
    p.set_defaults(func=run)


def _examples() -> Path:
    import servoforge

    root = Path(servoforge.__file__).resolve().parent.parent
    man = root / "examples" / "axis-b-virtual" / "manifest.toml"
    if not man.is_file():
        raise InputError(
            "the bundled axis-B logs (examples/axis-b-virtual) are not next to the installed "
            "package",
            path=man,
            hint="run the demo from a source checkout installed with pip install -e .",
        )
    return man


def _interp_figure(points, res, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")  # headless; set here, before pyplot
    import matplotlib.pyplot as plt
    import numpy as np

    t = res.t_aligned
    tp = np.arange(points.shape[0]) * res.config.Tsu
    fig, ax = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for k, (lab, c) in enumerate((("L", "C0"), ("U", "C1"))):
        ax[0].plot(t, res.x[:, k] - points[0, k], c, label=f"theta_a{lab}ref (125 us)")
        ax[0].plot(tp[::5], points[::5, k] - points[0, k], c + ".", ms=4,
                   label=f"every 5th 2 ms point {lab}")  # fmt: skip
        ax[1].plot(t, res.v[:, k], c, label=lab)
        ax[2].plot(t, res.a[:, k], c, label=lab)
    ax[0].set_ylabel("angle - start [rad]")
    ax[1].set_ylabel("velocity [rad/s]")
    ax[2].set_ylabel("acceleration [rad/s^2]")
    ax[2].set_xlabel("t - 2 Tsu [s]")
    ax[0].set_title("Sec. 3.5 spot-welding move, successive interpolation (ch. 2)", fontsize=9)
    for a in ax:
        a.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    """Run every stage and write the report."""
    from ..checks import run_checks
    from ..codegen.generate import gate_package
    from ..codegen.package import build_package
    from ..codegen.verify import mark_package, verify_params, weld_points
    from ..design.interp import interpolate
    from ..design.mfc import design_mfc
    from ..identify import pipeline
    from ..identify.manifest import load_manifest
    from ..identify.plots import write_plots
    from .codegen import report_gate

    output_dir(args.out, "--out")
    t_start = time.perf_counter()
    summary: list[str] = []
    stages: list[tuple[str, float, str]] = []

    def stage(name: str, t0: float, line: str) -> None:
        dt = time.perf_counter() - t0
        stages.append((name, dt, line))
        summary.append(f"{name:<9} {dt:5.1f} s  {line}")
        print(f"[{len(stages)}/6] {name:<9} {dt:5.1f} s  {line}", file=sys.stderr, flush=True)

    with result_dir(args.out, kind=NAME, option="--out") as tmp:
        t0 = time.perf_counter()
        rows = [r for pat in CHECK_PATTERNS for r in run_checks(pat)]
        verdicts = {v: sum(r.verdict == v for r in rows) for v in ("PASS", "FAIL", "ERRATUM")}
        stage("check", t0, f"{len(rows)} rows: " + ", ".join(f"{k} {v}" for k, v in
                                                             verdicts.items()))  # fmt: skip
        if verdicts["FAIL"]:
            raise InputError("a check row the demo relies on fails; run servoforge check")

        t0 = time.perf_counter()
        manifest = load_manifest(_examples())
        idres = pipeline.run(manifest, "both")
        res = idres.procedure
        proc_fr = res.params.get("friction") if res.params is not None else None
        # The procedure only starts the fit: its T_S reads about 50 % high on these logs (the
        # bristle damping at the run's torque rate), and the compensation must get the fit's.
        ident = idres.params() if idres.nls is not None else None
        fr = ident.get("friction") if ident is not None else None
        if fr is None or proc_fr is None:
            raise InputError("the identification of the bundled logs gave no [friction]")
        ident.write(tmp / "identified.toml")
        idplots = write_plots(res, tmp / "identify")
        line = (
            f"axis B LuGre (NLS): T_C {fr.Tc:.4g} N m, T_S {fr.Ts:.4g} N m "
            f"(procedure {proc_fr.Ts:.4g}), sigma_1 {fr.sigma1:.3g} N m s/rad"
        )
        stage("identify", t0, line)

        t0 = time.perf_counter()
        # the tuned set (servoforge tune): quiet at rest, and its [drive_*] T_noise_max makes
        # the encoder-chatter criterion of the gate a gate, not only a report
        ps = load_preset("thesis-2link-tuned")
        d = design_mfc(ps)
        stage("design", t0, f"MFC thesis-2link-tuned: K_PFB L/U {d.L.K_PFB:.3g}/{d.U.K_PFB:.3g}, "
                            f"observer {d.L.f_gOB:g} Hz")  # fmt: skip

        t0 = time.perf_counter()
        pts = weld_points(ps, 0.6)
        ir = interpolate(pts)
        _interp_figure(pts, ir, tmp / "interp.png")
        stage("interp", t0, f"{pts.shape[0]} points -> {ir.t.size} samples, max |v| "
                            f"{abs(ir.v).max():.3f} rad/s")  # fmt: skip

        t0 = time.perf_counter()
        from ..codegen.library import find_compiler

        target = "cortex-m4" if find_compiler("arm-none-eabi-gcc") else "host"
        (tmp / "codegen").mkdir()
        pkg = build_package(
            ps, tmp / "codegen", precision="single", target=target, friction=(fr, fr),
            provenance=("demo: friction identified from examples/axis-b-virtual on both "
                        "motors (axis B stands in for the 2-link motors)",),
        )  # fmt: skip
        m = pkg.metrics
        # the same gate as servoforge codegen: the package is marked, a failure exits 3
        gate = gate_package(ps, m, verify_params(ps), skip=False, progress=lambda s: None)
        mark_package(tmp / "codegen", gate)
        m["verified"] = gate.verified
        stage("codegen", t0, f"C library single, compiled with {', '.join(m['compiled_with'])}"
                             + (", cortex-m4" if "cortex_m4" in m else ""))  # fmt: skip
        s = m["sil_nominal"]
        sil = (
            f"double C == Python to {s['double_rel']:.1e} rel; single one-tick "
            f"|dT| {s['single_tick_abs']:.1e} N m; single vs double load angle "
            f"{s['load_angle_diff']:.1e} rad"
        )
        sil += f"; {gate.mark}"
        stages.append(("sil", 0.0, sil + " (run inside codegen)"))
        summary.append(f"{'SIL':<9} {'':>7}  {sil}")
        print(f"[6/6] {'sil':<9} {'':>7}  {sil}", file=sys.stderr, flush=True)
        total = time.perf_counter() - t_start
        lines = [
            "# servoforge demo",
            "",
            f"Whole path in {total:.0f} s. Every number below was computed in this run.",
            "",
            "| stage | seconds | result |",
            "|---|---|---|",
        ]
        lines += [
            f"| {n} | {dt:.1f} | {txt.replace('|', chr(92) + '|')} |" for n, dt, txt in stages
        ]
        lines += ["", "## Identified friction (axis B)", "", "```"]
        lines += [ln for ln in (tmp / "identified.toml").read_text().splitlines()]
        lines += ["```", ""]
        lines += [f"![{p.stem}](identify/{p.name})" for p in idplots[:4]]
        lines += ["", "## Interpolated move", "", "![interp](interp.png)", ""]
        lines += ["## Generated controller and its verification", ""]
        lines += [(tmp / "codegen" / "verification.md").read_text().replace(
            "](sil.png)", "](codegen/sil.png)")]  # fmt: skip
        if "cortex_m4" in m:
            c = m["cortex_m4"]
            summary.append(
                f"M4F      .text {c['text']} B, .data {c['data']} B, .bss {c['bss']} B, "
                f"{c['instructions']:.0f} instr/step = {100 * c['budget_fraction']:.1f} % "
                "of 125 us at 168 MHz"
            )
        summary.append(f"host     {m['timing']['host_ns_per_step']:.0f} ns/step (C loop)")
        atomic_write_text(tmp / "report.md", "\n".join(lines) + "\n")
        write_json(tmp / "summary.json", {"stages": stages, "total_s": total, "codegen": m})
    print(f"servoforge demo: {total:.0f} s")
    print("\n".join(summary))
    print(f"report: {args.out}/report.md")
    return report_gate(gate, args.out / "codegen", accepted=False)
