"""``servoforge simulate lugre-demo``: the Table 4.1 LuGre cases (Figs. 4.3-4.8)."""

from __future__ import annotations

import argparse

from ..design import lugre_demo as demo
from ..models.jsonio import dumps
from ._common import add_param_args, load_params, plot_dir

GROUP = "simulate"
NAME = "lugre-demo"


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``simulate lugre-demo``."""
    p = sub.add_parser(
        NAME,
        help="LuGre demonstration of Table 4.1 (constant velocity, break-away, "
        "micro-displacement, stiction step)",
        description="Simulate the four LuGre cases of thesis Sec. 4.2.2 on the [friction] and "
        "[rig] sections of a parameter set (CVODES, BDF) and print the numbers the thesis states.",
    )
    add_param_args(p, "lugre-table-4.1")
    p.add_argument("--plot", metavar="DIR", help="write the figures (PNG) to DIR")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")
    p.set_defaults(func=run)


def compute(fric, rig) -> dict:
    """Run every case; return the result objects by name."""
    return {
        "constant_velocity": demo.constant_velocity(fric, v=1.0),
        "steady_curve": demo.steady_curve(fric),
        "break_away": demo.break_away(fric, rig),
        "break_away_printed": demo.break_away(fric, rig, printed_eq46=True),
        "micro_displacement": demo.micro_displacement(fric, rig, peak=fric.Ts * 13.0 / 15.0),
        "stiction_step": demo.stiction_step(fric, rig, step=fric.Ts / 150.0),
    }


def run(args: argparse.Namespace) -> int:
    """Simulate, print the summary, optionally plot."""
    ps = load_params(args)
    fric, rig = ps.friction, ps.rig
    r = compute(fric, rig)
    w, z = demo.linearized_stiction(fric, rig)
    m, st = r["micro_displacement"], r["stiction_step"]
    summary = {
        "parameters": ps.name,
        "steady_friction_at_1rad_s_Nm": r["constant_velocity"].steady_friction,
        "steady_curve_max_rel_dev_from_eq4.7": r["steady_curve"].max_rel_error,
        "steady_curve_max_rel_dev_printed_eq4.6": r["steady_curve"].printed_max_rel_error,
        "breakaway_torque_Nm": r["break_away"].breakaway_torque,
        "breakaway_torque_printed_eq4.6_Nm": r["break_away_printed"].breakaway_torque,
        "micro_peak_torque_Nm": m.peak,
        "micro_max_displacement_rad": m.max_displacement,
        "micro_final_displacement_rad": m.final_displacement,
        "stiction_omega_formula_rad_s": w,
        "stiction_zeta_formula": z,
        "stiction_omega_fit_rad_s": st.omega,
        "stiction_zeta_fit": st.zeta,
    }
    if args.json:
        print(dumps(summary, indent=1))
    else:
        for k, v in summary.items():
            print(f"{k:<42}{v:.6g}" if isinstance(v, float) else f"{k:<42}{v}")
    out = plot_dir(args.plot)
    if out is not None:
        from ..design.lugre_plots import plot_all  # matplotlib only when plotting

        for path in plot_all(r, fric.vs, fric.Ts, out):
            print(f"wrote {path}")
    return 0
