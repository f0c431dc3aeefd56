"""``servoforge codegen``: the servo-rate controller as a C library, built and verified."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ..models.errors import InputError
from ..models.outdir import result_dir
from ..models.params import LuGreParams
from ..models.paramset import ParameterSet, load_parameter_file, require_units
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


def load_friction(path: Path | None, option: str) -> LuGreParams | None:
    """The ``[friction]`` LuGre section of a parameter file (or None)."""
    if path is None:
        return None
    ps = load_parameter_file(path)
    require_units(ps, "rotary", reader=f"{option} (a robot joint's friction)")
    sec = ps.get("friction")
    if not isinstance(sec, LuGreParams):
        raise InputError(
            "the file has no LuGre [friction] section (sigma0 or k1..k3, sigma1, Tc, Ts, "
            "sigma2, vs)",
            path=path,
            field=f"{option} friction",
            hint="give an identified parameter file (servoforge identify writes params.toml) "
            "or a preset file such as axis-b.toml",
        )
    return sec


def check_drive(ps: ParameterSet) -> None:
    """The torque limits and encoders the library needs are in the parameter set."""
    for link in ("L", "U"):
        drv = ps.get(f"drive_{link}")
        if drv is None or getattr(drv, "counts_per_rev", None) is None:
            raise InputError(
                "the controller library needs the motor torque limit and encoder resolution",
                path=ps.path or ps.name,
                field=f"drive_{link}",
                hint=f"add [drive_{link}] with T_max [N m] and counts_per_rev",
            )


def check_pil(args: argparse.Namespace, precision: str) -> bool:
    """``--pil`` is for the single-precision Cortex-M4 build (else a located error)."""
    from ..codegen.pil import check_pil_args

    return check_pil_args(args.pil, args.target, precision)


def run(args: argparse.Namespace) -> int:
    """Generate, verify and write the package."""
    from ..codegen.package import build_package
    from ..codegen.verify import mark_package, verify_params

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

    with result_dir(args.out, kind=NAME, option="--out") as tmp:
        vp = verify_params(ps)  # a bad [verify] section fails before any work
        res = build_package(
            ps,
            tmp,
            precision=precision,
            target=args.target,
            friction=fr if any(f is not None for f in fr) else None,
            safe_action=args.safe_action,
            provenance=tuple(prov),
            verify=not args.no_verify,
            pil=pil,
            progress=progress,
        )
        gate = gate_package(ps, res.metrics, vp, skip=args.no_verify, progress=progress)
        mark_package(tmp, gate, accepted=args.accept_unverified)
    print("\n".join(res.summary))
    print(f"wrote {args.out}/: " + ", ".join(res.files))
    return report_gate(gate, args.out, accepted=args.accept_unverified)


def gate_package(ps: ParameterSet, metrics: dict, vp, *, skip: bool, progress) -> Gate:
    """The verdict on a package built by ``build_package`` (``skip``: ``--no-verify``)."""
    from ..codegen.verify import evaluate_gate, robustness, skipped_gate

    if skip:
        return skipped_gate()
    progress("robustness: spectral radius over the [verify] set")
    rob = robustness(ps, vp)
    return evaluate_gate(ps, metrics["sil_nominal"], rob, vp)


def report_gate(gate: Gate, out: Path, *, accepted: bool) -> int:
    """Print the verdict; the exit code (3: a criterion failed and it was not accepted)."""
    print(gate.headline())
    if gate.verified or gate.skipped:
        return 0
    for c in gate.failed:
        print(f"  FAIL {c.name}: {c.value:.4g} {c.unit} (limit {c.op} {c.limit:.4g})",
              file=sys.stderr)  # fmt: skip
    if accepted:
        print(f"--accept-unverified: {out}/ is marked NOT-VERIFIED", file=sys.stderr)
        return 0
    print(f"{out}/ was written and is marked NOT-VERIFIED (exit 3; --accept-unverified exits 0)",
          file=sys.stderr)  # fmt: skip
    return 3
