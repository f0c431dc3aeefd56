"""``servoforge design``: every MFC gain and coefficient of a parameter set (Secs. 3.3-3.4)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ..design import mfc
from ..design.mfc import analysis as mfc_analysis
from ..models.errors import InputError
from ..models.jsonio import dumps
from ._common import add_param_args, add_pose_arg, load_params, plot_dir

NAME = "design"

_LINK_ROWS = (
    ("J_m", "kg m^2", "motor inertia"),
    ("K_c", "N m/rad", "spring constant"),
    ("N", "-", "reduction ratio"),
    ("J_a", "kg m^2", "load inertia used (at the design pose)"),
    ("J_T", "kg m^2", "total inertia J_m + J_a/N^2 (motor side)"),
    ("omega_a", "1/s^2", "K_c/J_a (squared anti-resonance)"),
    ("omega_m", "1/s^2", "K_c/(J_m N^2) + K_c/J_a (squared resonance, Eq. 3.37)"),
    ("f_gFF", "Hz", "FF natural frequency"),
    ("K_PFF", "1/s", "Eq. 3.48"),
    ("K_VFF", "1/s", "Eq. 3.48"),
    ("K_a2FF", "-", "Eq. 3.48"),
    ("K_a3FF", "s", "Eq. 3.48"),
    ("f_gFB", "Hz", "FB natural frequency"),
    ("K_PFB", "1/s", "Eq. 3.79"),
    ("K_VFB", "1/s", "Eq. 3.78"),
    ("f_gOB", "Hz", "observer frequency"),
    ("T_max", "N m", "torque limit ([drive_*])"),
)
_L_UNITS = ("1/s", "1/s^2", "1/s^3", "1/s^4", "1/s^5")


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``design``."""
    p = sub.add_parser(
        NAME,
        help="derive the MFC gains, observers and compensation coefficients (Secs. 3.3-3.4)",
        description="Derive every gain of the Model Following Control of thesis Secs. 3.3-3.4 "
        "from a parameter set ([arm], [joint_L], [joint_U], [gains]; [drive_*] for the torque "
        "limits): FF gains (Eq. 3.48), observer gains (Eq. 3.67, and the discrete ones at "
        "the servo period), FB gains (Eqs. 3.78-3.79), the coupling coefficients (Eq. 3.41) "
        "and the compensation's loop factor (Eqs. 3.62-3.63). With --robustness: the "
        "spectral radius of the sampled closed loop over spring and inertia errors.",
    )
    add_param_args(p, "thesis-2link")
    p.add_argument(
        "--inertia",
        choices=("M", "preset"),
        default="M",
        help="load inertias from the arm's mass matrix (default) or the joints' J_a",
    )
    p.add_argument("--json", action="store_true", help="print the design as JSON")
    p.add_argument(
        "--robustness",
        action="store_true",
        help="spectral radius over K_c and J_a errors of -30..+30 %% (13 x 13 grid)",
    )
    p.add_argument("--plot", metavar="DIR", help="with --robustness: write the grid and Bode PNGs")
    p.add_argument("--Ts", type=float, default=125e-6, help="servo period [s] (default 125e-6)")
    # n-axis design of a robot file (design/mfc/nlink.py)
    p.add_argument(
        "--robot",
        type=Path,
        default=None,
        help="a robot file (URDF or DH table plus drive table): the n-axis MFC design "
        "(needs --f-ff, --f-fb, --f-ob and --pose, else the file's [design] table gives them)",
    )
    add_pose_arg(p, "with --robot: design pose [rad], one angle per joint (default all 0)")
    for opt, what in (("ff", "FF"), ("fb", "FB"), ("ob", "observer")):
        p.add_argument(
            f"--f-{opt}",
            nargs="+",
            type=float,
            metavar="HZ",
            default=None,
            help=f"with --robot: {what} design frequency [Hz], one for all joints or one per joint",
        )
    p.set_defaults(func=run)


def _per_joint(values, n: int, option: str, names) -> list[float]:
    if len(values) == 1:
        values = list(values) * n
    if len(values) != n or not all(math.isfinite(v) and v > 0 for v in values):
        raise InputError(
            f"{option} needs one positive frequency [Hz] or {n}, got {list(values)}",
            field=option,
            hint=f"joints: {' '.join(names)}",
        )
    return list(values)


def _run_robot(args: argparse.Namespace) -> int:
    """``design --robot FILE``: the n-axis design (gains per joint, R, discrete observers)."""
    if args.preset is not None or args.params is not None:
        raise InputError(
            "--robot cannot be combined with --preset/--params",
            field="--robot",
            hint="a robot file carries its own arm and drive parameters",
        )
    if args.robustness or args.plot is not None or args.inertia != "M":
        raise InputError(
            "--robustness, --plot and --inertia are for the 2-link parameter sets",
            field="--robot",
            hint="the n-axis design takes its load inertias from M at --pose",
        )
    from ..design.mfc import nlink
    from ..models.robot import load_robot

    robot = load_robot(args.robot)
    spec = robot.design  # the file's [design]: what the options do not give
    pose = tuple(args.pose) if args.pose is not None else (0.0,) * robot.n
    if args.pose is None and spec is not None:
        pose = spec.pose
    if spec is not None:
        for k, opt in enumerate(("f_ff", "f_fb", "f_ob")):
            if getattr(args, opt) is None:
                setattr(args, opt, [f[k] for f in spec.frequencies])
    if len(pose) != robot.n or not all(math.isfinite(v) for v in pose):
        raise InputError(
            f"--pose needs {robot.n} finite angles [rad], got {list(pose)}",
            field="--pose",
            hint=f"one angle per joint: {' '.join(robot.joint_names)}",
        )
    if args.f_ff is None or args.f_fb is None or args.f_ob is None:
        fa = nlink.joint_antiresonances_hz(robot, pose)
        raise InputError(
            "--robot needs the design frequencies --f-ff, --f-fb and --f-ob [Hz] (or a "
            "[design] table in the robot file)",
            field="--f-ff",
            hint="the joints' anti-resonances at the pose are "
            + ", ".join(f"{n} {f:.3g} Hz" for n, f in zip(robot.joint_names, fa, strict=True))
            + " (the thesis's Table 3.4 puts f_gFF at 1.7 and 4.9 times them, f_gFB at 1.3 and "
            "1.8 times, f_gOB = 100 Hz)",
        )
    names = robot.joint_names
    cols = [
        _per_joint(v, robot.n, o, names)
        for v, o in ((args.f_ff, "--f-ff"), (args.f_fb, "--f-fb"), (args.f_ob, "--f-ob"))
    ]
    d = nlink.design_mfc_robot(robot, list(zip(*cols, strict=True)), pose)
    out = d.to_json()
    out["Ts_s"] = args.Ts
    out["observer_discrete_L_d"] = {
        n: [float(v) for v in L]
        for n, L in zip(names, nlink.discrete_observer_gains(d, args.Ts), strict=True)
    }
    if args.json:
        print(dumps(out, indent=1))
        return 0
    print(f"n-axis MFC design of {robot.name} ({robot.n} joints, pose {list(pose)} rad)")
    w = max(14, *(len(n) + 1 for n in names))
    print(f"{'quantity':<10} {'unit':<9} " + " ".join(f"{n:>{w}}" for n in names) + "  meaning")
    for key, unit, doc in _LINK_ROWS:
        if key == "J_a":
            doc = "load inertia 1/(M^-1)_ii at the pose"
        elif key == "T_max":
            doc = "torque limit ([joint.drive])"
        vals = " ".join(f"{getattr(ld, key):>{w}.6g}" if hasattr(ld, key) else f"{'-':>{w}}"
                        for ld in d.joints)  # fmt: skip
        print(f"{key:<10} {unit:<9} {vals}  {doc}")
    for k in range(5):
        vals = " ".join(f"{ld.l[k]:>{w}.6g}" if k < len(ld.l) else f"{'-':>{w}}" for ld in d.joints)
        print(f"{'l_' + str(k + 1):<10} {_L_UNITS[k]:<9} {vals}  observer gain, Eq. 3.67")
    for k in range(5):
        L_d = out["observer_discrete_L_d"]
        vals = " ".join(f"{L_d[n][k]:>{w}.6g}" if k < len(L_d[n]) else f"{'-':>{w}}" for n in names)
        print(
            f"{'L_d' + str(k + 1):<10} {'-':<9} {vals}  discrete observer gain, Ts = {args.Ts:g} s"
        )
    rig = [n for n, ld in zip(names, d.joints, strict=True) if getattr(ld, "rigid", False)]
    if rig:
        print(
            f"rigid joints ({', '.join(rig)}): J_a is J_tot - N^2 J_m, the FF gains those of v = "
            "T'' (K_VFF 1/s^3, K_a2FF 1/s^2, K_a3FF 1/s), the observer [theta_m, theta_m', u_d]"
        )
    print("cross-correction R_ij = -(M^-1)_ij/(M^-1)_ii at the pose ((I - R) T_ext = d):")
    for n, row in zip(names, d.R, strict=True):
        print(f"  {n:<{w}} " + " ".join(f"{v:>10.5f}" for v in row))
    return 0


def _discrete_gains(d: mfc.MFCDesign, Ts: float) -> dict[str, list[float]]:
    return {
        name: [float(v) for v in mfc.discrete_observer(ld, Ts)[2]]
        for name, ld in zip("LU", d.links, strict=True)
    }


def run(args: argparse.Namespace) -> int:
    """Print the design (and the robustness grid)."""
    if not (math.isfinite(args.Ts) and args.Ts > 0):
        raise InputError(f"--Ts must be a positive number of seconds, got {args.Ts!r}")
    if args.robot is not None:
        return _run_robot(args)
    if args.pose is not None or args.f_ff is not None or args.f_fb is not None or args.f_ob:
        raise InputError(
            "--pose, --f-ff, --f-fb and --f-ob are for --robot",
            field="--pose",
            hint="a 2-link parameter set has its pose built in and its frequencies in [gains]",
        )
    if args.plot is not None and not args.robustness:
        raise InputError("--plot needs --robustness (the design itself has no plot)")
    ps = load_params(args)
    mfc.require_sections(ps, mfc.MFC_SECTIONS, purpose="servoforge design")
    pdir = plot_dir(args.plot)  # before the grid's work
    d = mfc.design_mfc(ps, inertia=args.inertia)
    out = d.to_json()
    out["Ts_s"] = args.Ts
    out["observer_discrete_L_d"] = _discrete_gains(d, args.Ts)
    grid = None
    if args.robustness:
        ctrl = mfc.discrete_controller(d, args.Ts, delay=1)
        grid = mfc_analysis.robustness_grid(ps, ctrl)
        out["robustness"] = {
            "e_K": grid.e_K.tolist(),
            "e_J": grid.e_J.tolist(),
            "spectral_radius": grid.rho.tolist(),
            "max_spectral_radius": grid.max_spectral_radius,
            "grid_bounds": grid.bounds(),
            "boundary": [
                {"e_J": ej, "e_K_min_stable": lo, "e_K_max_stable": hi}
                for ej, lo, hi in grid.boundary()
            ],
        }
    if args.json:
        # no limit ([drive_*] absent) is T_max = inf: null in JSON (Infinity is not JSON)
        print(dumps(out, indent=1))
    else:
        print(f"MFC design of {ps.name} (inertia={d.inertia}, pose {d.pose} rad)")
        print(f"{'quantity':<10} {'unit':<9} {'link L':>14} {'link U':>14}  meaning")
        for key, unit, doc in _LINK_ROWS:
            print(
                f"{key:<10} {unit:<9} {getattr(d.L, key):>14.6g} {getattr(d.U, key):>14.6g}  {doc}"
            )
        for k in range(5):
            print(
                f"{'l_' + str(k + 1):<10} {_L_UNITS[k]:<9} {d.L.l[k]:>14.6g} {d.U.l[k]:>14.6g}"
                "  observer gain, Eq. 3.67"
            )
        dl = out["observer_discrete_L_d"]
        for k in range(5):
            print(
                f"{'L_d' + str(k + 1):<10} {'-':<9} {dl['L'][k]:>14.6g} {dl['U'][k]:>14.6g}"
                f"  discrete observer gain at Ts = {args.Ts:g} s (poles exp(-2 pi f_gOB Ts))"
            )
        print("coupling (Eq. 3.41 at the pose):")
        for key, unit in (
            ("r_LU", "-"),
            ("r_UL", "-"),
            ("omega_LL", "1/s^2"),
            ("omega_LU", "1/s^2"),
            ("omega_UU", "1/s^2"),
            ("omega_UL", "1/s^2"),
            ("loop_prefactor", "-"),
        ):
            print(f"  {key:<15} {unit:<6} {getattr(d, key):.6g}")
        if grid is not None:
            print("robustness (spectral radius < 1 is stable; rows J_a error, columns K_c error):")
            print("  e_J \\ e_K " + " ".join(f"{k * 100:+7.0f}%" for k in grid.e_K))
            for i, ej in enumerate(grid.e_J):
                print(f"  {ej * 100:+8.0f}% " + " ".join(f"{v:8.5f}" for v in grid.rho[i]))
            gb = grid.bounds()
            print(
                f"  max spectral radius {grid.max_spectral_radius:.5f} over K_c errors "
                f"{gb['e_K_min'] * 100:+.0f}..{gb['e_K_max'] * 100:+.0f} %, J_a errors "
                f"{gb['e_J_min'] * 100:+.0f}..{gb['e_J_max'] * 100:+.0f} % "
                f"({gb['n_J']} x {gb['n_K']} grid)"
            )
            for ej, lo, hi in grid.boundary():
                txt = "none" if lo is None else f"{lo * 100:+.0f} % .. {hi * 100:+.0f} %"
                print(f"  J_a {ej * 100:+.0f} %: stable for K_c errors {txt}")
    if pdir is not None and grid is not None:
        from ..design.mfc import plots as mfc_plots

        print(f"wrote {mfc_plots.plot_robustness(grid, pdir / 'mfc_robustness.png', ps.name)}")
        f = np.logspace(-1, 2.5, 300)
        curves = {}
        for lab, dc in (("observer compensation on", True), ("observer compensation off", False)):
            dd = mfc.design_mfc(ps, inertia=args.inertia, disturbance_comp=dc)
            curves[lab] = mfc_analysis.bode_data(ps, mfc.discrete_controller(dd, args.Ts), f)
        path = mfc_plots.plot_bode(f, curves, pdir / "mfc_bode.png", f"{ps.name}: linearized loop")
        print(f"wrote {path}")
    return 0
