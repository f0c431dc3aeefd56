"""Argument helpers shared by subcommands: ``--preset`` / ``--params``, numeric options,
output files and plot directories (checked before any work is done)."""

from __future__ import annotations

import argparse
import math
import tempfile
from collections.abc import Iterable
from pathlib import Path

from ..models.errors import InputError
from ..models.outdir import write_error
from ..models.paramset import ParameterSet, load_parameter_file, load_preset
from ..models.reporter import Reporter as Reporter  # the commands' progress/warning policy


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


def add_pose_arg(parser: argparse.ArgumentParser, help: str) -> None:
    """Add ``--pose THETA_A...``: load angles [rad], one per joint (default None)."""
    parser.add_argument(
        "--pose",
        nargs="+",
        type=float,
        metavar="THETA_A",
        default=None,
        help=help,
    )


def load_params(args: argparse.Namespace) -> ParameterSet:
    """The parameter set chosen by ``--preset`` / ``--params`` (errors exit 2 via the CLI)."""
    if args.params is not None:
        return load_parameter_file(args.params)
    return load_preset(args.preset or args.default_preset)


def positive_float(text: str) -> float:
    """``argparse`` type: a finite number > 0 (argparse names the option and exits 2)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def nonneg_float(text: str) -> float:
    """``argparse`` type: a finite number >= 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def nonneg_int(text: str) -> int:
    """``argparse`` type: an integer >= 0 (e.g. a random seed)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and a.samefile(b))
    except OSError:
        return False


def _writable_dir(d: Path, target: Path, option: str) -> None:
    """Refuse early if ``d`` (or its nearest existing parent) cannot take a new file."""
    probe = d
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(
            "output folder is not a directory",
            path=probe,
            field=option,
            hint="choose another path",
        )
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as err:
        raise write_error(err, target, option=option) from None


def output_file(path: Path | None, option: str, inputs: Iterable[Path | None] = ()) -> None:
    """Check an output FILE option before any work: not a directory, not one of the inputs,
    in a writable folder. The write itself stays atomic (``atomic_write_text``)."""
    if path is None:
        return
    if path.is_dir():
        raise InputError(
            "output is an existing directory",
            path=path,
            field=option,
            hint=f"give {option} a file name (e.g. {path / 'out.csv'})",
        )
    for src in inputs:
        if src is not None and _same_file(path, src):
            raise InputError(
                f"{option} names the input file; writing would overwrite the input",
                path=path,
                field=option,
                hint="choose another output file name",
            )
    _writable_dir(path.parent, path, option)


def output_dir(path: Path, option: str = "--out") -> None:
    """Check an output DIRECTORY option before any work (a file? a read-only parent?)."""
    if path.exists() and not path.is_dir():
        raise InputError(
            "output path exists and is not a directory",
            path=path,
            field=option,
            hint="give a directory name",
        )
    _writable_dir(path.parent, path, option)


def plot_dir(value: str | None, option: str = "--plot") -> Path | None:
    """Create and return the plot directory (checked writable), or None."""
    if value is None:
        return None
    p = Path(value)
    if p.exists() and not p.is_dir():
        raise InputError(
            "the plot path is an existing file, not a folder",
            path=p,
            field=option,
            hint="give a folder for the PNGs (it is created if missing)",
        )
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise write_error(err, p, option=option) from None
    _writable_dir(p, p, option)
    return p
