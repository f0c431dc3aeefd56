"""``servoforge codegen``: the servo-rate controller as a C library, built and verified.

The work is :func:`servoforge.codegen.generate.generate_package` (callable from a script);
this module parses the options, prints progress and the verdict, and sets the exit code.
``check_drive`` and ``load_friction`` come from there too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ..codegen.generate import check_drive, generate_package, load_friction
from ._common import Reporter, add_param_args, load_params, output_dir

if TYPE_CHECKING:
    from ..codegen.verify import Gate

NAME = "codegen"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``codegen`` subcommand."""
    p = sub.add_parser(
        NAME,
        help="generate the servo-rate controller (interpolator + MFC) as a C library",
        description="Design the MFC for a parameter set, generate interpolator + controller "
        "(+ optional LuGre friction compensation) as a static, re-entrant C99 library "
        "(CasADi kernels + API layer), compile it strictly, verify it in closed loop with "
        "the nonlinear plant against the Python design, time it, and write the C files, a "
        "README for the firmware engineer, a Makefile, a CMake snippet and the verification "
        "report to --out. The verification gates: a failed acceptance criterion (stability "
        "over the robustness set, saturation, tracking, single vs double, see [verify]) "
        "exits 3 with the package marked NOT-VERIFIED.",
    )
    add_param_args(p, "thesis-2link")
    p.add_argument(
        "--robot",
        type=Path,
        metavar="FILE",
        help="a robot file with [design], [move] and a [joint.drive] per joint: the n-axis "
        "controller library (interpolator + n-axis MFC + count API, double and single), "
        "verified in closed loop through its C API on its [move] by the same gate (limits: "
        "its [verify] table; exit 3 and NOT-VERIFIED marks on a failed criterion; "
        "codegen/nlink_kernel.py)",
    )
    p.add_argument(
        "--friction-L",
        type=Path,
        help="LuGre parameter file ([friction] section) of motor L: adds friction compensation",
    )
    p.add_argument("--friction-U", type=Path, help="the same for motor U")
    p.add_argument(
        "--precision",
        choices=("single", "double"),
        default=None,
        help="sf_real = float or double (default: double for host, single for cortex-m4)",
    )
    p.add_argument("--target", choices=("host", "cortex-m4"), default="host")
    p.add_argument(
        "--safe-action",
        choices=("zero", "hold"),
        default="zero",
        help="output on a fault: zero torque, or hold the last torque with a brake request",
    )
    p.add_argument(
        "--no-verify",
        action="store_true",
        help="skip the verification (exit 0; the package is marked NOT-VERIFIED (skipped))",
    )
    p.add_argument(
        "--accept-unverified",
        action="store_true",
        help="exit 0 even if an acceptance criterion fails (the package stays marked "
        "NOT-VERIFIED); without it a failed criterion exits 3, the package still written",
    )
    p.add_argument(
        "--pil",
        action="store_true",
        help="cortex-m4: also run the nominal move on the firmware example under "
        "qemu-system-arm (processor-in-the-loop; skipped with the reason if it is missing)",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output directory; a rerun replaces only the files servoforge wrote there",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def check_pil(args: argparse.Namespace, precision: str) -> bool:
    """``--pil`` is for the single-precision Cortex-M4 build (else a located error)."""
    from ..codegen.pil import check_pil_args

    return check_pil_args(args.pil, args.target, precision)


def _run_robot(args: argparse.Namespace) -> int:
    """``codegen --robot FILE``: the n-axis library (:func:`.nlink_kernel.robot_package`)."""
    from ..codegen.nlink_kernel import robot_package
    from ..codegen.verify import Gate as GateT
    from ..models.errors import InputError
    from ..models.robot import load_robot

    for given, opt in (
        (args.preset is not None or args.params is not None, "--preset/--params"),
        (args.friction_L is not None or args.friction_U is not None, "--friction-L/-U"),
        (args.target != "host" or args.pil, "--target cortex-m4/--pil"),
        (args.precision is not None or args.safe_action != "zero", "--precision/--safe-action"),
    ):
        if given:
            raise InputError(
                f"{opt} cannot be combined with --robot",
                field=opt,
                hint="--robot writes the n-axis library in both precisions, for the host",
            )
    output_dir(args.out, "--out")
    robot = load_robot(args.robot)
    from ..design.mfc.nlink_sim import design_from_file

    design_from_file(robot)  # a located refusal before any generation
    progress = Reporter(args.quiet)
    rep = robot_package(
        robot,
        args.out,
        verify=not args.no_verify,
        accept_unverified=args.accept_unverified,
        progress=progress.progress,
    )
    gate = GateT.from_json(rep)
    for c in gate.criteria:
        res = ("met    " if c.passed else "NOT met") if c.gated else "report "
        lim = "" if c.limit is None else f" (limit {c.op} {c.limit:.4g} {c.unit}".rstrip() + ")"
        print(f"{res} {c.name}: {c.value:.6g} {c.unit}".rstrip() + lim)
    ns = rep["host_ns_per_step"]
    print(f"host ns/tick: double {ns['double']:.0f}, single {ns['single']:.0f}")
    m4 = rep["cortex_m4"]
    if "cycles_per_step" in m4:
        share = m4["share_of_125us_at_168MHz"]
        print(f"Cortex-M4F: {m4['cycles_per_step']:.0f} cycles/step, {share:.0%} of 125 us at "
              f"168 MHz ({m4['note']})")  # fmt: skip
    else:
        print(f"Cortex-M4F: {m4['note']}")
    print(f"wrote {args.out}/")
    return report_gate(gate, args.out, accepted=args.accept_unverified)


def run(args: argparse.Namespace) -> int:
    """Generate, verify and write the package (:func:`~servoforge.codegen.generate_package`)."""
    if args.robot is not None:
        return _run_robot(args)
    output_dir(args.out, "--out")
    ps = load_params(args)
    check_drive(ps)
    fr = (
        load_friction(args.friction_L, "--friction-L"),
        load_friction(args.friction_U, "--friction-U"),
    )
    precision = args.precision or ("single" if args.target == "cortex-m4" else "double")
    pil = check_pil(args, precision)
    prov = [f"target: {args.target}", f"safe action: {args.safe_action}"]
    for opt, path in (("--friction-L", args.friction_L), ("--friction-U", args.friction_U)):
        if path is not None:
            prov.append(f"{opt}: {path}")

    progress = Reporter(args.quiet)  # progress lines unless --quiet; warnings always

    done = generate_package(
        ps,
        args.out,
        friction=fr,
        precision=precision,
        target=args.target,
        safe_action=args.safe_action,
        verify=not args.no_verify,
        pil=pil,
        accept_unverified=args.accept_unverified,
        provenance=tuple(prov),
        progress=progress,
        option="--out",
    )
    print("\n".join(done.package.summary))
    print(f"wrote {args.out}/: " + ", ".join(done.package.files))
    return report_gate(done.gate, args.out, accepted=args.accept_unverified)


def report_gate(gate: Gate, out: Path, *, accepted: bool) -> int:
    """Print the verdict; the exit code (3: a criterion failed and it was not accepted)."""
    print(gate.headline())
    if gate.verified or gate.skipped:
        return 0
    for c in gate.failed:
        print(f"  FAIL {c.name}: {c.value:.6g} {c.unit} (limit {c.op} {c.limit:.4g})",
              file=sys.stderr)  # fmt: skip
    if accepted:
        print(f"--accept-unverified: {out}/ is marked NOT-VERIFIED", file=sys.stderr)
        return 0
    print(f"{out}/ was written and is marked NOT-VERIFIED (exit 3; --accept-unverified exits 0)",
          file=sys.stderr)  # fmt: skip
    return 3
