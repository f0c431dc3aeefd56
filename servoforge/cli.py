"""The ``servoforge`` command line.

Subcommands are discovered: every module in :mod:`servoforge.commands` that defines
``register(subparsers)`` adds its own subcommand (``NAME``), so a later feature adds a file and
touches nothing else. A module that sets ``GROUP = "simulate"`` registers under that group
instead (``servoforge simulate lugre-demo``); the group parser is made on first use.

``register`` must call ``parser.set_defaults(func=run)`` where ``run(args) -> int``.
User errors (:class:`~servoforge.models.errors.InputError`) print one message and exit 2, as
does an ``OSError`` a command did not turn into one (a file that cannot be read or written).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence

from . import __version__, commands
from .models.errors import InputError

_GROUP_HELP = {
    "simulate": "run a simulation of the thesis (see 'servoforge simulate -h')",
}


def build_parser() -> argparse.ArgumentParser:
    """Return the full argument parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="servoforge",
        description="Derive, design, identify, interpolate and export the servo control of a "
        "flexible-joint robot arm (thesis: 'A Study on High Performance Control for "
        "Industrial Robot Manipulators').",
    )
    parser.add_argument("--version", action="version", version=f"servoforge {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    groups: dict[str, argparse._SubParsersAction] = {}
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        if not hasattr(mod, "register"):
            continue
        group = getattr(mod, "GROUP", None)
        if group is None:
            mod.register(sub)
            continue
        if group not in groups:
            gp = sub.add_parser(group, help=_GROUP_HELP.get(group, group))
            groups[group] = gp.add_subparsers(dest="target", metavar="TARGET")
            groups[group].required = True
        mod.register(groups[group])
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``servoforge`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as err:
        print(f"servoforge {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Output piped into e.g. `head` that closed early: not an error of ours. Point stdout
        # at devnull so the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as err:
        # The last net for a file the user named that cannot be read or written (a full disk,
        # a path a command did not check): located, exit 2, never a traceback.
        where = f"{err.filename}: " if err.filename else ""
        print(
            f"servoforge {args.command}: error: {where}{err.strerror or err} "
            "(check the path, its permissions and free space)",
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
