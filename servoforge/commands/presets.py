"""``servoforge presets``: list, show or export the bundled parameter sets."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..models.errors import InputError
from ..models.params import field_table
from ..models.paramset import (
    SECTION_KINDS,
    atomic_write_text,
    list_presets,
    load_preset,
    own_text,
    preset_path,
    refuse_foreign_file,
)
from ._common import output_file

NAME = "presets"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``presets`` subcommand."""
    p = sub.add_parser(
        NAME,
        help="list the bundled parameter presets",
        description="List the presets (thesis tables as TOML), show one with its sources and "
        "assumptions, or copy one out as a starting point for --params.",
    )
    p.add_argument("name", nargs="?", help="show this preset")
    p.add_argument(
        "--export",
        type=Path,
        metavar="FILE",
        help="write the preset NAME to FILE (an existing FILE only if servoforge wrote it "
        "and nobody edited it since)",
    )
    p.add_argument(
        "--fields", action="store_true", help="print every section's fields, units and bounds"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """List, show, or export presets."""
    if args.fields:
        for kind, cls in SECTION_KINDS.items():
            print(f"[{kind}]  ({cls.__name__}: {cls.__doc__.splitlines()[0]})")
            for name, unit, bounds, doc in field_table(cls):
                print(f"  {name:<15}{unit:<12}{bounds:<28}{doc}")
        return 0
    if args.name is None and args.export is not None:
        raise InputError(
            "--export needs the NAME of the preset to write",
            field="NAME",
            hint=f"servoforge presets NAME --export {args.export}; NAME is one of "
            + ", ".join(n for n, _ in list_presets()),
        )
    if args.name is None:
        for name, title in list_presets():
            print(f"{name:<24}{title}")
        return 0
    output_file(args.export, "--export")
    ps = load_preset(args.name)
    if args.export:
        # a file of the user's (or an export edited since) is never replaced
        refuse_foreign_file(args.export, "--export")
        atomic_write_text(args.export, own_text(ps.to_toml(), f"presets {args.name} --export"))
        print(f"wrote {args.export}")
        return 0
    print(preset_path(args.name).read_text(encoding="utf-8"), end="")
    return 0
