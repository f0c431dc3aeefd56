"""``servoforge validate``: simulate every log of a manifest with a parameter set, compare.

Each log is simulated by :func:`servoforge.identify.validation.simulate_log`, the function
the NLS fit uses for its ``role = "validation"`` logs (one mechanism for both), and compared
with what was logged: RMS, peak error and, for torque comparisons, the mean error.

- Fixed-load rigs (K_C > 0): the position is simulated from rest under the logged torque.
- Free rigs: the model torque J_m a + T_fr along the measured motion is compared with the
  logged torque. For constant-speed logs this compares the static friction map (a = 0 on
  average); it is all that logs of that kind can validate.
- J_m: ``--inertia`` if given, else the parameter file's (``[rig_NAME]`` or ``[rig]``: what
  ``identify`` fitted), else the manifest's; the output says which.

Which section of the parameter file is used for a log with label L (the manifest's
``label``, default the rig name): ``friction_L``, ``classical_L``, ``friction``,
``classical``, in that order. A classical (Eq. 4.3) set enters ``simulate_log`` as the LuGre
model with stiff bristles: sigma_0 = T_S / 1e-5 rad (presliding deflection 10 urad), sigma_1 = 0.
Its steady state is Eq. 4.3 exactly (the LuGre steady state is the Stribeck curve for any
sigma_0) and the bristle relaxation time 1e-5 rad / |v| is far below any log's sample period
above 0.01 rad/s, so along a measured motion it is the classical map.
"""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

from ..identify import pipeline
from ..identify.manifest import load_manifest
from ..identify.validation import (  # noqa: F401  (validate's interface, kept importable)
    STIFF_DEFLECTION,
    LogValidation,
    friction_for,
    validate_manifest,
)
from ..models.errors import InputError
from ..models.jsonio import dumps
from ..models.paramset import load_parameter_file, require_units
from ._common import plot_dir

NAME = "validate"


def write_validation_plots(results: list[LogValidation], outdir: Path) -> list[Path]:
    """One PNG per simulated log: measured vs simulated, and the error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in results:
        if r.sim is None:
            continue
        s = r.sim
        scale, unit = (1e3, "m" + s.unit) if s.unit == "N m" else (1.0, s.unit)
        fig, axs = plt.subplots(2, 1, figsize=(7, 4.6), sharex=True, height_ratios=[2, 1])
        axs[0].plot(s.t, s.measured * scale, "k.", ms=2, label="measured")
        axs[0].plot(s.t, s.simulated * scale, "r-", lw=1, label=f"simulated ({r.section})")
        axs[0].set_ylabel(f"{s.signal} [{unit}]")
        note = ", static map only" if r.kind == "constant_speed" else ""
        axs[0].set_title(f"{r.file} ({r.kind}{note}): rms {s.rms * scale:.3g} {unit}", fontsize=8)
        axs[0].legend(fontsize=8)
        axs[1].plot(s.t, s.residual * scale, "b-", lw=0.8)
        axs[1].set_ylabel(f"error [{unit}]")
        axs[1].set_xlabel("time [s]")
        for ax in axs:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        p = outdir / (re.sub(r"[^A-Za-z0-9._-]+", "_", r.file.rsplit(".", 1)[0]) + ".png")
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
    return paths


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``validate``."""
    p = sub.add_parser(
        NAME,
        help="simulate every log of a manifest with a parameter set and compare (Sec. 4.4)",
        description="Simulate each log of MANIFEST with the friction of --params through the "
        "NLS fit's simulate_log (fixed-load rigs: position under the logged torque; free rigs: "
        "model torque along the measured motion) and print per log the RMS, peak and mean "
        "error. Constant-speed logs validate the static friction map only.",
    )
    p.add_argument("manifest", type=Path, help="manifest TOML listing the logs")
    p.add_argument(
        "--params", type=Path, required=True, help="parameter set TOML (LuGre or classical)"
    )
    p.add_argument(
        "--inertia",
        type=float,
        default=None,
        metavar="J_M",
        help="motor inertia [kg m^2] of every rig, overriding the parameter file's [rig] J_m "
        "(the inertia identify fitted, used by default) and the manifest's J_m (used only if "
        "the file has none)",
    )
    p.add_argument("--plot", metavar="DIR", help="write one PNG per log to DIR")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Validate, print, optionally plot."""
    if args.inertia is not None and not (math.isfinite(args.inertia) and args.inertia > 0):
        raise InputError("--inertia must be a positive number of kg m^2", field="--inertia")
    manifest = load_manifest(args.manifest)
    params = load_parameter_file(args.params)
    for e in manifest.logs:  # a linear file on a rotary rig (or back) is refused
        require_units(params, e.rig.units, reader=f"the manifest's rig '{e.rig.name}'")
    results = pipeline.validate(manifest, params, inertia=args.inertia)
    static = any(r.kind == "constant_speed" for r in results)
    if args.json:
        print(
            dumps(
                {
                    "manifest": str(args.manifest),
                    "params": str(args.params),
                    "logs": [r.to_json() for r in results],
                },
                indent=1,
            )
        )
    else:
        print(f"validate {args.manifest} with {args.params} (simulate_log, the NLS fit's model)")
        w = max([len(r.file) for r in results] + [3])
        print(f"  {'log':<{w}} {'kind':<22} {'signal':<8} {'rms':>10} {'peak':>10} {'mean':>10}")
        for r in results:
            if r.sim is None:
                print(f"  {r.file:<{w}} {r.kind:<22} not simulated: {r.error}")
                continue
            k = 1e3 if r.sim.unit == "N m" else 1.0
            u = "mN m" if r.sim.unit == "N m" else r.sim.unit
            print(
                f"  {r.file:<{w}} {r.kind:<22} {r.sim.signal:<8} {r.sim.rms * k:>10.4g} "
                f"{r.peak * k:>10.4g} {r.mean * k:>10.3g} {u}"
            )
        seen = {}
        for r in results:  # which inertia each rig was simulated with, and from where
            if r.sim is not None:
                seen.setdefault((r.J_m, r.inertia_source), []).append(r.file)
        for (j, src), files in seen.items():
            print(f"  J_m {j:.6g} from {src} ({len(files)} log{'s' if len(files) > 1 else ''})")
        if static:
            print(
                "  note: constant-speed logs validate the static friction map only (the "
                "model torque along a constant measured speed); their mean error is the "
                "map's error at that speed."
            )
    out = plot_dir(args.plot)
    if out is not None:
        for p in write_validation_plots(results, out):
            print(f"wrote {p}")
    return 0
