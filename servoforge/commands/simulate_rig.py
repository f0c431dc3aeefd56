"""``servoforge simulate rig``: the virtual friction rig writes drive-export logs + manifest."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from ..identify.virtual_rig import RigSettings, write_rig_dataset
from ._common import Reporter, add_param_args, load_params, nonneg_float, nonneg_int, output_dir

GROUP = "simulate"
NAME = "rig"


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``simulate rig``."""
    p = sub.add_parser(
        NAME,
        help="simulate the Sec. 4.3.4 friction experiments and write their logs",
        description="Simulate the fixed-load link of Eq. 4.13 (and the free link for the "
        "constant-speed runs) with LuGre friction under each experiment of Sec. 4.3.4, with "
        "encoder quantization and torque noise, integrated by CVODES at tight tolerances; "
        "write the logs like a drive's trace export, plus manifest.toml and truth.toml. "
        "Per-direction friction (Tc_neg, Ts_neg, sigma2_neg, vs_neg) and a constant offset in "
        "the --params file are simulated as given, each run starting at rest in equilibrium "
        "(examples/virtual-sets/ has such sets).",
    )
    add_param_args(p, "axis-b")
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output directory; a rerun replaces only the files servoforge wrote there",
    )
    p.add_argument("--seed", type=nonneg_int, default=RigSettings.seed, help="noise seed")
    p.add_argument(
        "--torque-noise",
        type=nonneg_float,
        default=RigSettings.torque_noise * 100,
        help="torque measurement noise, %% of rated (std)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Simulate and write the data set."""
    output_dir(args.out, "--out")
    params = load_params(args)
    settings = replace(RigSettings(), seed=args.seed, torque_noise=args.torque_noise / 100)

    progress = Reporter(args.quiet)  # progress lines unless --quiet; warnings always

    write_rig_dataset(params, args.out, settings, progress=progress)
    print(f"wrote {args.out}/manifest.toml, truth.toml and the logs")
    return 0
