"""Cost of the n-axis MFC (issue 19 item 7): symbolic build time, SX operation counts of the
chain model (M, C qdot, G) and of the controller's step, and the step's host time per call.

The arms are generated serial chains (:func:`chain_robot`: n equal spatial DH links, alpha
alternating pi/2 and 0, so every joint couples to the others), so the numbers depend on n
only; the shipped robot files follow as a cross-check. The design of each is the check
scenario's rule (f_gFF = 1.5 f_a, f_gFB = f_a at the joints' anti-resonances f_a, f_gOB =
200 Hz) at a bent pose. The growth exponent p of ``ops ~ n^p`` is fitted by least squares on
log-log over all n, and locally between the last two n (the small-n constant terms flatten
the global fit); the target of the issue is p <= 3 for the step.

Run::

    python benchmarks/bench_nlink.py            # n = 2 3 4 6 8 (about a minute)
    python benchmarks/bench_nlink.py --n 2 3 4 6
    python benchmarks/bench_nlink.py --c        # also the generated C step's host time
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import casadi as ca
import numpy as np

from servoforge.design.mfc import nlink
from servoforge.models import chain
from servoforge.models.robot import DriveSpec, JointSpec, Robot, load_robot, robot_from_dh

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
FILES = ("thesis-2link", "slu-3axis-dh", "ur5")
#: Bent design pose of every generated joint [rad] (no singularity of the generated arms).
POSE_ANGLE = 0.4


def chain_robot(n: int) -> Robot:
    """A generated n-joint spatial arm: equal DH links (a = 0.3 m, d = 0.05 m, alpha
    alternating pi/2 and 0, 2 kg rods), equal drives (N = 101, K_c = 2e4 N m/rad)."""
    rows = [
        {
            "a": 0.3,
            "alpha": math.pi / 2 if k % 2 == 0 else 0.0,
            "d": 0.05,
            "mass": 2.0,
            "com": [-0.15, 0.0, 0.0],
            "inertia": {"ixx": 0.002, "iyy": 0.016, "izz": 0.016},
        }
        for k in range(n)
    ]
    drive = DriveSpec(T_max=12.0, counts_per_rev=2**20, max_speed=628.3)
    joints = [
        JointSpec(name=f"j{k + 1}", N=101.0, K_c=2.0e4, J_m=2.0e-4, drive=drive) for k in range(n)
    ]
    g = (0.0, 0.0, -9.81)
    return robot_from_dh(rows, joints, convention="standard", gravity=g, name=f"chain{n}")


def _ops(f: ca.Function) -> int:
    return int(f.n_instructions() - f.nnz_in() - f.nnz_out())


def _timed(fn, *args, reps: int) -> float:
    fn(*args)
    t = time.perf_counter()
    for _ in range(reps):
        fn(*args)
    return (time.perf_counter() - t) / reps * 1e6


def measure(robot: Robot, pose, *, c_code: bool = False) -> dict[str, float]:
    """Build the model and the controller of ``robot`` once; their costs (``c_code``: also
    the generated C step's host time, :mod:`servoforge.codegen.nlink_kernel`)."""
    # the robot keeps its model once built (the loader's inertia check builds it): drop it to
    # time the symbolic build itself
    robot.__dict__.pop("_chain_functions", None)
    t0 = time.perf_counter()
    f = chain.chain_functions(robot)
    t_model = time.perf_counter() - t0
    fa = nlink.joint_antiresonances_hz(robot, pose)
    t1 = time.perf_counter()
    d = nlink.design_mfc_robot(robot, [(1.5 * x, x, 200.0) for x in fa], pose)
    c = nlink.robot_controller(d, 125e-6, delay=1)
    t_ctrl = time.perf_counter() - t1
    th = [js.N * q for js, q in zip(robot.joints, pose, strict=True)]
    s0 = c.init(th)
    us = _timed(c.step, s0, list(pose), th, reps=2000)
    c_ns = c_kb = math.nan
    if c_code:
        import tempfile

        from servoforge.codegen import nlink_kernel

        with tempfile.TemporaryDirectory() as tmp:
            k = nlink_kernel.generate_nlink_kernels(c, tmp)
            c_kb = k.source.stat().st_size / 1024  # the generated double C file (init + step)
            c_ns = nlink_kernel.host_ns_per_step(k, np.array(c.init_rel(np.zeros(robot.n))).ravel())
    return {
        "step_c_ns": c_ns,
        "c_kB": c_kb,
        "n": robot.n,
        "build_model_s": t_model,
        "build_ctrl_s": t_ctrl,
        "M": _ops(f["M"]),
        "Cdq": _ops(f["Cdq"]),
        "G": _ops(f["G"]),
        "step": _ops(c.step),
        "step_us": us,
    }


def exponent(ns, vals) -> tuple[float, float]:
    """(least-squares slope of log v over log n, slope between the last two points)."""
    x, y = np.log(np.asarray(ns, float)), np.log(np.asarray(vals, float))
    p = float(np.polyfit(x, y, 1)[0])
    return p, float((y[-1] - y[-2]) / (x[-1] - x[-2]))


def _line(name: str, m: dict) -> str:
    return (
        f"{name:<14}{m['n']:>3}{m['build_model_s']:>9.2f}{m['build_ctrl_s']:>9.2f}"
        f"{m['M']:>8}{m['Cdq']:>9}{m['G']:>7}{m['step']:>9}{m['step_us']:>10.1f}"
        f"{m['step_c_ns']:>10.0f}{m['c_kB']:>8.0f}"
    )


def main(argv: list[str] | None = None) -> int:
    """Print one line per arm, then the fitted exponents."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2, 3, 4, 6, 8], help="chain sizes")
    ap.add_argument("--no-files", action="store_true", help="skip the shipped robot files")
    ap.add_argument(
        "--c", action="store_true", help="also the generated C step's host time (gcc -O2)"
    )
    args = ap.parse_args(argv)
    head = (
        f"{'arm':<14}{'n':>3}{'model s':>9}{'ctrl s':>9}{'M ops':>8}{'Cdq ops':>9}{'G ops':>7}"
        f"{'step ops':>9}{'step us':>10}{'C ns':>10}{'C kB':>8}"
    )
    print(head)
    rows = []
    for n in args.n:
        m = measure(chain_robot(n), (POSE_ANGLE,) * n, c_code=args.c)
        rows.append(m)
        print(_line(f"chain{n}", m), flush=True)
    if not args.no_files:
        poses = {
            "thesis-2link": (1.0, -2.0),
            "slu-3axis-dh": (0.3, -1.0, 1.5),
            "ur5": (0.3, -1.0, 1.5, -0.5, 1.2, 0.3),
        }
        for name in FILES:
            rob = load_robot(ROBOTS / f"{name}.toml")
            print(_line(name, measure(rob, poses[name], c_code=args.c)))
    ns = [m["n"] for m in rows]
    print(f"growth exponent p of ops ~ n^p over the chains n = {ns} (least squares; last pair):")
    for key in ("M", "Cdq", "G", "step", "step_us") + (("step_c_ns", "c_kB") if args.c else ()):
        p, p_last = exponent(ns, [m[key] for m in rows])
        print(f"  {key:<10} p = {p:5.2f}   (n = {ns[-2]} -> {ns[-1]}: {p_last:5.2f})")
    p_step = exponent(ns, [m["step"] for m in rows])
    verdict = "met" if max(p_step) <= 3.0 else "NOT met"
    print(f"target step ops grow no faster than n^3: {verdict}")
    print(
        "ops: SX instructions less inputs/outputs; model s: chain_functions build; ctrl s: "
        "design + robot_controller build; step us: one numeric call of the step Function from "
        "Python (CasADi's virtual machine, delay 1); C ns (--c): the generated double step in a C "
        "loop (gcc -O2 -ffp-contract=off, fastest of 3); C kB: the generated double C file "
        "(init and step)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
