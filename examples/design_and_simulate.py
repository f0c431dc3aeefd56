"""Load a parameter set, evaluate the derived arm model, design the MFC, simulate Sec. 3.5.

Run from any folder, no arguments::

    python examples/design_and_simulate.py

It loads the bundled ``thesis-2link`` preset, evaluates the mass matrix and gravity vector
of the symbolically derived arm (CasADi Functions), designs the Model Following Control
(Secs. 3.3-3.4) and its discrete controller, runs the Sec. 3.5 nominal spot-weld case on the
nonlinear plant (with and without the disturbance compensation) and writes into
``./out-design_and_simulate/`` (of the current folder): ``metrics.txt`` (the metrics table),
``nominal.png`` (responses of links L and U) and ``design.txt`` (the design's gains).

It takes a few seconds (the test runs it as it is).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from servoforge.design import design_mfc, discrete_controller, metrics_table, run_case
from servoforge.models import arm_functions, load_preset


def main() -> None:
    """Design and simulate; write the results under ``./out-design_and_simulate/``."""
    out = Path.cwd() / "out-design_and_simulate"
    out.mkdir(exist_ok=True)

    ps = load_preset("thesis-2link")  # SI units, validated on load

    # the derived arm model: named CasADi Functions of (q, p_arm)
    arm = arm_functions()
    q = np.array([0.3, -0.5])  # link angles [rad]
    M = np.array(arm["M"](q, ps.arm.vector()))
    G = np.array(arm["G"](q, ps.arm.vector())).ravel()
    print(f"M(q) at q = {q} rad:\n{M}\nG(q) = {G} N m")

    d = design_mfc(ps)
    ctrl = discrete_controller(d, Ts=125e-6, delay=1)
    print(f"discrete controller: {ctrl.step.name()}, inputs {ctrl.step.name_in()}")
    (out / "design.txt").write_text(f"{d}\n", encoding="utf-8")

    results = [run_case("nominal", variant=v, ps=ps) for v in ("dc-on", "dc-off")]
    table = metrics_table(results)
    print(table)
    (out / "metrics.txt").write_text(table + "\n", encoding="utf-8")

    from servoforge.design.mfc.plots import plot_case  # matplotlib (Agg) only here

    plot_case(results, out / "nominal.png", "Sec. 3.5 nominal spot-weld move")
    print(f"wrote {out}/: design.txt, metrics.txt, nominal.png")


if __name__ == "__main__":
    main()
