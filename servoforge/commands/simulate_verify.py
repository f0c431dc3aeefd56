"""``servoforge simulate verify``: the Sec. 4.4 verification experiments as simulations."""

from __future__ import annotations

import argparse
import math

from ..design import sec44
from ..models.errors import ParameterError
from ..models.jsonio import dumps
from ..models.params import LuGreParams
from ._common import add_param_args, load_params, plot_dir

GROUP = "simulate"
NAME = "verify"


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``simulate verify``."""
    p = sub.add_parser(
        NAME,
        help="Sec. 4.4 verification: sine and square-wave torque, PD loop (LuGre vs classical)",
        description="Simulate the three verification experiments of thesis Sec. 4.4 on the "
        "fixed-load rig of Eq. 4.13: 2 Hz sine torque at 10/15/32 %% of rated, square-wave "
        "torque at 10/15/30 %% (period 0.5 s), and the PD loop of Eq. 4.37 with Table 4.7's "
        "gains sampled at 125 us, with LuGre, with the classical model (Karnopp) and with a "
        "plain-sgn classical model. Prints the numbers against the thesis's.",
    )
    add_param_args(p, "axis-b")
    p.add_argument("--plot", metavar="DIR", help="write the figures (PNG) to DIR")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")
    p.add_argument(
        "--command",
        type=float,
        default=sec44.PDSettings.command,
        help="PD position step [rad, motor side] (default %(default)s)",
    )
    p.add_argument(
        "--search",
        action="store_true",
        help="also solve for the sigma_0(z) coefficients and K_C that reproduce the thesis's "
        "three sine peaks, under both readings of 'maximum displacement' (a few seconds)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Simulate, print, optionally plot."""
    ps = load_params(args)
    fric, rig = ps.friction, ps.rig
    if not isinstance(fric, LuGreParams) or rig is None or rig.rated_torque is None:
        raise ParameterError(
            "simulate verify needs a LuGre [friction] section and a [rig] with rated_torque",
            field="friction" if not isinstance(fric, LuGreParams) else "rig.rated_torque",
            path=ps.path or ps.name,
        )
    if not (math.isfinite(args.command) and args.command != 0):
        raise ParameterError("--command must be a finite, non-zero angle in rad", field="--command")
    st = sec44.PDSettings(command=args.command)
    res = sec44.summary(fric, rig, st, search=args.search)
    num = res["numbers"]
    if args.json:
        print(dumps({"parameters": ps.name, **num}, indent=1))
    else:
        _print(ps.name, num, fric.Ts)
    out = plot_dir(args.plot)
    if out is not None:
        from ..design.sec44_plots import plot_all  # matplotlib only when plotting

        for path in plot_all(res, out):
            print(f"wrote {path}")
    return 0


def _print(name: str, num: dict, ts: float) -> None:
    print(f"Sec. 4.4 verification, parameters {name}")
    print("4.4.1 sine torque, 2 Hz, from rest, 3 periods")
    print(
        f"  {'T0':>5} {'thesis sim':>11} {'max|theta|':>11} {'diff':>7} "
        f"{'half width':>11} {'diff':>7} rolling"
    )
    for pct, s in num["sine"].items():
        print(
            f"  {pct:>4}% {s['thesis_simulated_rad']:>11.3g} {s['peak_rad']:>11.4g} "
            f"{s['peak_vs_thesis']:>+7.1%} {s['half_amplitude_rad']:>11.4g} "
            f"{s['half_amplitude_vs_thesis']:>+7.1%} {'yes' if s['rolling'] else 'no'}"
        )
    print("  (32 % is a calibration: preset axis-b's K_C was fitted to it)")
    if "sine_fit" in num:
        for reading, f in num["sine_fit"].items():
            print(
                f"  set reproducing all three ({reading}): k1 {f['k1']:.4g} k2 {f['k2']:.4g} "
                f"k3 {f['k3']:g} K_C {f['K_C']:.4g} (converged {f['converged']})"
            )
    sq = next(iter(num["square"].values()))
    print(f"4.4.2 square-wave torque +-T0, period {sq['period_s']:g} s, from rest")
    for pct, s in num["square"].items():
        if s["slides"]:
            print(f"  {pct:>4}% peak {s['peak_rad']:.4g} rad: slides")
        else:
            print(
                f"  {pct:>4}% peak {s['peak_rad']:.4g} rad, first edge: zeta {s['fit_zeta']:.3g}, "
                f"omega_n {s['fit_omega_n_rad_s']:.4g} rad/s, damped frequency "
                f"{s['damped_frequency_Hz']:.3g} Hz, overshoot {s['overshoot']:.2g}, velocity "
                f"reversals {s['velocity_reversals_first_edge']}"
            )
    pd = num["pd"]
    st = pd["settings"]
    print(
        f"4.4.3 PD loop Eq. 4.37, K_V {st['K_V']:g} 1/s, K_P {st['K_P']:g} 1/s, sampled "
        f"{st['servo_period'] * 1e6:g} us, step {st['command']:g} rad; stiffness "
        f"{pd['stiffness_Nm_per_rad']:.4g} N m/rad, break-away error T_S/K = "
        f"{ts / pd['stiffness_Nm_per_rad']:.3g} rad"
    )
    for m in ("lugre", "karnopp", "sgn-euler"):
        r = pd[m]
        print(
            f"  {m:<10} final {r['final_rad']:.5g} rad, oscillation {r['oscillation_counts']:.3g} "
            f"counts, creep {r['creep_counts']:.3g} counts, velocity p2p "
            f"{r['velocity_p2p_rad_s']:.3g} rad/s, "
            f"limit cycle {'yes' if r['limit_cycle'] else 'no'}"
        )
