"""The n-axis controller library (issue 19 item 6) on the shipped robot files, n = 2, 3, 6.

For each robot file, what ``servoforge codegen --robot FILE`` does (:func:`robot_package`):
generate the library (interpolator + n-axis MFC + count API) in both precisions, run its
``[move]`` in closed loop through the C API against the Python twin, time the whole library
tick on the host (ns) and on the Cortex-M4F (qemu-arm count and cycle model). Prints one row
per robot and writes ``bench_nlink_library.txt`` next to this script.

Run::

    python benchmarks/bench_nlink_library.py                 # thesis-2link, slu-3axis, ur5
    python benchmarks/bench_nlink_library.py --robots ur5
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import tempfile
import time
from pathlib import Path

from servoforge.codegen.nlink_kernel import robot_package
from servoforge.models.robot import load_robot

HERE = Path(__file__).resolve().parent
ROBOTS = HERE.parent / "examples" / "robots"
FILES = ("thesis-2link", "slu-3axis-dh", "ur5")
HEADER = (
    f"{'robot':<14}{'n':>3}{'ticks':>7}{'ns dbl':>9}{'ns sgl':>9}{'M4F cyc':>10}{'% 125us':>9}"
    f"{'bit-id':>8}{'sgl tick dT':>13}{'sgl loop dT':>13}{'sgl dangle':>12}{'sim s':>8}"
)


def row(name: str, rep: dict, seconds: float) -> str:
    """One table row of a package's ``verification.json`` contents."""
    ns = rep["host_ns_per_step"]
    m4 = rep["cortex_m4"]
    s = rep["sil"]
    cyc = m4.get("cycles_per_step", float("nan"))
    share = 100 * m4.get("share_of_125us_at_168MHz", float("nan"))
    return (
        f"{name:<14}{rep['n']:>3}{rep['ticks']:>7}{ns['double']:>9.0f}{ns['single']:>9.0f}"
        f"{cyc:>10.0f}{share:>9.1f}{'yes' if s['double_bit_identical'] else 'NO':>8}"
        f"{s['single_tick_abs_Nm']:>13.3g}{s['single_loop_abs_Nm']:>13.3g}"
        f"{s['single_angle_diff_rad']:>12.3g}{seconds:>8.0f}"
    )


def main() -> None:
    """Run the robots and write the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", nargs="+", default=list(FILES))
    args = ap.parse_args()
    lines = [
        f"# python benchmarks/bench_nlink_library.py, {dt.date.today()}, shared 2-core machine "
        f"(load {os.getloadavg()[0]:.1f}): host ns vary up to 2x between runs; M4F cycles and "
        "the SIL numbers are deterministic",
        HEADER,
    ]
    print(HEADER)
    for name in args.robots:
        robot = load_robot(ROBOTS / f"{name}.toml")
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            rep = robot_package(robot, Path(tmp) / "pkg")
        r = row(name, rep, time.perf_counter() - t0)
        print(r, flush=True)
        lines.append(r)
        lines.append(
            "  criteria: "
            + "; ".join(
                f"{c['name']} {c['value']:.3g} <= {c['limit']:g} {c['unit']}: "
                f"{'met' if c['passed'] else 'NOT met'}"
                for c in rep["criteria"]
            )
            + f"; move: {rep.get('move')}; saturated ticks {rep['sil']['saturated_ticks']}, "
            f"faults {rep['sil']['faults']}, flags {rep['sil']['flags']}, final tracking error "
            f"{rep['sil']['final_track_err_rad']:.3g} rad"
        )
    lines += [
        "ns dbl/sgl: host ns per sf_ctrl_step (the whole library tick: point protocol, "
        "interpolator, n-axis MFC, checks; gcc -O2, median of 5 loops of 200000 ticks); M4F "
        "cyc: single build, arm-none-eabi-gcc -O2, qemu-arm count over 16 ticks with the cycle "
        "model of servoforge.codegen.bench; % 125us: of the tick at 168 MHz; bit-id: double C "
        "vs the Python twin, torques and plant states of every tick, each in its own closed "
        "loop; sgl tick dT: single tick kernel on the twin's inputs [N m]; sgl loop dT / "
        "dangle: single loop vs double loop, torque [N m] / load angle [rad]; sim s: wall "
        "time of the whole package."
    ]
    (HERE / "bench_nlink_library.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
