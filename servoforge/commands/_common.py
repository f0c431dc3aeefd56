"""Argument helpers shared by subcommands (``--preset`` / ``--params``, plot directories)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..models.paramset import ParameterSet, load_parameter_file, load_preset


def add_param_args(parser: argparse.ArgumentParser, default_preset: str) -> None:
    """Add mutually exclusive ``--preset NAME`` and ``--params FILE.toml``."""
    grp = parser.add_mutually_exclusive_group()
    grp.add_argument(
        "--preset",
        default=None,
        help=f"bundled parameter preset (default: {default_preset}; list: servoforge presets)",
    )
    grp.add_argument("--params", type=Path, default=None, help="parameter set TOML file")
    parser.set_defaults(default_preset=default_preset)


def load_params(args: argparse.Namespace) -> ParameterSet:
    """The parameter set chosen by ``--preset`` / ``--params`` (errors exit 2 via the CLI)."""
    if args.params is not None:
        return load_parameter_file(args.params)
    return load_preset(args.preset or args.default_preset)


def plot_dir(value: str | None) -> Path | None:
    """Create and return the plot directory, or None."""
    if value is None:
        return None
    p = Path(value)
    p.mkdir(parents=True, exist_ok=True)
    return p
