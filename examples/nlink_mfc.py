"""Design the n-axis MFC of a robot file and run a straight tool-point line on its plant.

Run from any folder, no arguments::

    python examples/nlink_mfc.py

It loads ``examples/robots/slu-3axis-dh.toml`` (a 3-axis S-L-U arm of the UR5's first three
axes, DH table), designs the n-axis Model Following Control at a pose (per joint FF, observer
and FB gains with J_a,i = 1/(M^-1)_ii; the n x n decoupling compensation; the observers and the
disturbance compensation's cross-correction), checks the decoupling of the linearized FF model
(cross transfer functions |G_ij/G_ii| on 60 frequencies), then runs a 54 mm straight line of
the tool point (damped-Newton inverse kinematics at 2 ms, interpolated to 125 us) on the
nonlinear 3-axis plant with encoder quantization, torque limits and the one-tick delay, with
and without the decoupling compensation, and writes into ``./out-nlink_mfc/``: ``design.json``
(every gain), ``metrics.txt`` (per axis: coupling deviation, settling, peak torque, the tool's
deviation from the line) and ``line.png`` (per axis: motion and coupling deviation).

The FF design frequency is the same on every axis (33 Hz): with one 4th-order lag for all
axes the tool stays on the line (0.007 mm off in the run; with 33/35/47 Hz per axis, 0.36 mm).
It takes about 10 s (the test runs it as it is).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from servoforge.design.mfc import design_mfc_robot, nlink, nlink_sim
from servoforge.models.jsonio import write_json
from servoforge.models.robot import load_robot

ROBOT = Path(__file__).resolve().parent / "robots" / "slu-3axis-dh.toml"


def main() -> None:
    """Design, check, simulate; write the results under ``./out-nlink_mfc/``."""
    out = Path.cwd() / "out-nlink_mfc"
    out.mkdir(exist_ok=True)

    robot = load_robot(ROBOT)
    pose = (0.3, -1.0, 1.5)  # load angles [rad]
    print("anti-resonances at the pose [Hz]:", nlink.joint_antiresonances_hz(robot, pose))
    # per joint (f_gFF, f_gFB, f_gOB) [Hz]
    d = design_mfc_robot(
        robot, [(33.0, 22.0, 200.0), (33.0, 24.0, 200.0), (33.0, 32.0, 200.0)], pose
    )
    write_json(out / "design.json", d.to_json())

    f = np.logspace(-1, 3, 60)
    H = nlink.ff_frequency_response(d, f)
    diag = np.abs(np.einsum("kii->ki", H))
    cross = max(
        float(np.max(np.abs(H[:, i, j]) / diag[:, i]))
        for i in range(d.n)
        for j in range(d.n)
        if i != j
    )
    print(f"decoupling: max |G_ij / G_ii| = {cross:.2e} (0.1 Hz - 1 kHz)")

    opts = nlink_sim.RobotSimOptions(duration=0.6)
    res = nlink_sim.run_robot_case(d, "line", [0.03, 0.02, -0.04], opts=opts)
    table = nlink_sim.robot_metrics_table(res)
    print(table)
    (out / "metrics.txt").write_text(table + "\n", encoding="utf-8")

    from servoforge.design.mfc.nlink_plots import plot_robot_case  # matplotlib only here

    plot_robot_case(res, out / "line.png", "3-axis S-L-U arm: 54 mm tool line")
    print(f"wrote {out}/: design.json, metrics.txt, line.png")


if __name__ == "__main__":
    main()
