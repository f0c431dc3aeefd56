"""IDIM-LS and IDIM-IV on the virtual closed-loop axes: the tables of issue 16, item 4.

For each axis of :mod:`servoforge.identify.closed_loop_axis` (linear 2 kg, rotary 2e-3 kg m^2;
P/PI cascade not declared, 1 kHz, 5e-8 m / 2^22-count encoder, 1 % force noise), and for the
errors-in-variables case (1e-5 m encoder, 200 Hz filter), print parameter, truth, estimate,
standard error, relative error and error / SE for both estimators. About 10 s of CPU per seed.

    python benchmarks/idim_axes.py [--seeds 16 17 18]

``--monte-carlo N`` runs N seeds (from the first of ``--seeds``) on the linear and rotary axes
instead and prints, per estimator and parameter: the mean and the standard deviation of
err/SE (0 and 1 for an unbiased estimate with an honest SE), how many seeds have
|err| <= 3 SE, the mean and the largest relative error, and the standard deviation of the
estimates over the mean reported SE (1 for an honest SE). The seed sets the force noise
only; the trajectory, the encoder's quantization and the plant are the same in every run,
so an error of the same sign in every seed is the estimator's (a deterministic bias), not
the noise's. About 5 s of CPU per seed and axis.

    python benchmarks/idim_axes.py --monte-carlo 20 --seeds 16

``--one-simulation`` simulates each axis once and redraws the force noise per seed as
``simulate_axis`` does (checked bit for bit at the first seed): the same numbers, about
0.3 s per seed, for runs of a few hundred seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from servoforge.identify.closed_loop_axis import LINEAR_AXIS, ROTARY_AXIS, simulate_axis
from servoforge.identify.idim import _Segment, idim_iv

NAMES = ("M[axis]", "Fv", "Fc", "OF[axis]")


def _fit(axis, cutoff: float | None = None, sim=None):
    tr, lp, st = axis
    sim = simulate_axis(tr, lp, st) if sim is None else sim
    seg = _Segment(
        rig="axis", dt=st.dt, x=sim["x_m"], force=sim["force_m"], k_c=0.0, ref=sim["ref"]
    )
    ls, iv = idim_iv([seg], cutoff=cutoff)
    truth = {"M[axis]": tr.mass, "Fv": tr.viscous, "Fc": tr.coulomb, "OF[axis]": tr.offset}
    return ls, iv, truth


def table(label: str, axis, cutoff: float | None = None) -> None:
    """Print one axis's LS and IV rows."""
    st = axis[2]
    ls, iv, truth = _fit(axis, cutoff)
    print(f"\n{label} (seed {st.seed}, cut-off {ls.cutoff:g} Hz, v_min {ls.v_min:.3g})")
    print(f"  {'method':<8} {'parameter':<9} {'truth':>10} {'estimate':>11} {'SE':>9} "
          f"{'error':>9} {'err/SE':>7}")  # fmt: skip
    for res in (ls, iv):
        for n in res.names:
            b, se, tv = res.value(n), res.stderr(n), truth[n]
            print(
                f"  {res.method:<8} {n:<9} {tv:>10.5g} {b:>11.6g} {se:>9.2g} "
                f"{(b - tv) / tv:>+9.3%} {(b - tv) / se:>+7.2f}"
            )
    print(f"  IV: {iv.iterations} iterations, failed: {iv.failed}")


def _renoised(sim: dict, st, seed: int) -> dict:
    """``sim`` with the logged force ``simulate_axis`` gives at ``seed``.

    The seed draws the force noise only; the trajectory is the same in every run.
    """
    f = sim["force"]
    noise = np.random.default_rng(seed).standard_normal(f.size)
    return {**sim, "force_m": f + st.force_noise * math.sqrt(np.mean(f**2)) * noise}


def monte_carlo(label: str, axis, seeds: list[int], one_simulation: bool = False) -> None:
    """Print the Monte Carlo summary of one axis over ``seeds`` (LS and IV)."""
    tr, lp, st = axis
    est = {"IDIM-LS": [], "IDIM-IV": []}
    se = {"IDIM-LS": [], "IDIM-IV": []}
    failed = 0
    sim = None
    if one_simulation:
        sim = simulate_axis(tr, lp, dataclasses.replace(st, seed=seeds[0]))
        if not np.array_equal(_renoised(sim, st, seeds[0])["force_m"], sim["force_m"]):
            raise SystemExit("--one-simulation: simulate_axis draws its noise otherwise now")
    for seed in seeds:
        one = None if sim is None else _renoised(sim, st, seed)
        ls, iv, truth = _fit((tr, lp, dataclasses.replace(st, seed=seed)), sim=one)
        failed += iv.failed is not None
        for res in (ls, iv):
            est[res.method].append([res.value(n) for n in NAMES])
            se[res.method].append([res.stderr(n) for n in NAMES])
    tv = np.array([truth[n] for n in NAMES])
    print(f"\n{label}: {len(seeds)} seeds {seeds[0]}-{seeds[-1]}, IDIM-IV failed in {failed}")
    print(f"  {'method':<8} {'parameter':<9} {'mean z':>7} {'std z':>6} {'|z|<=3':>7} "
          f"{'mean err':>9} {'max|err|':>9} {'std/SE':>7}")  # fmt: skip
    for method in est:
        b, s = np.array(est[method]), np.array(se[method])
        z = (b - tv) / s
        rel = (b - tv) / tv
        for j, n in enumerate(NAMES):
            print(
                f"  {method:<8} {n:<9} {z[:, j].mean():>+7.2f} {z[:, j].std(ddof=1):>6.2f} "
                f"{np.sum(np.abs(z[:, j]) <= 3):>3d}/{len(seeds):<3d} {rel[:, j].mean():>+9.4%} "
                f"{np.max(np.abs(rel[:, j])):>9.4%} "
                f"{b[:, j].std(ddof=1) / s[:, j].mean():>7.2f}"
            )


def _header() -> None:
    try:
        root = Path(__file__).resolve().parents[1]
        git = ["git", "-C", str(root)]
        commit = subprocess.run(
            [*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        status = [*git, "status", "--porcelain", "--", "identify", "benchmarks"]
        dirty = subprocess.run(status, capture_output=True, text=True, check=True).stdout.strip()
        commit += " (modified)" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(f"# python benchmarks/idim_axes.py {' '.join(sys.argv[1:])}")
    print(f"# {now}, commit {commit}")


def main() -> None:
    """Run the tables."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[16])
    ap.add_argument(
        "--monte-carlo",
        type=int,
        metavar="N",
        default=0,
        help="N seeds from the first of --seeds; print the summary per parameter",
    )
    ap.add_argument(
        "--one-simulation",
        action="store_true",
        help="--monte-carlo: simulate each axis once and redraw only the force noise per seed "
        "(what the seed changes; checked against the simulation's own log)",
    )
    args = ap.parse_args()
    if args.monte_carlo:
        _header()
        seeds = list(range(args.seeds[0], args.seeds[0] + args.monte_carlo))
        for label, axis in (("linear axis", LINEAR_AXIS), ("rotary axis", ROTARY_AXIS)):
            monte_carlo(label, axis, seeds, args.one_simulation)
        return
    for seed in args.seeds:
        for label, axis in (("linear axis", LINEAR_AXIS), ("rotary axis", ROTARY_AXIS)):
            tr, lp, st = axis
            table(label, (tr, lp, dataclasses.replace(st, seed=seed)))
        tr, lp, st = LINEAR_AXIS
        coarse = dataclasses.replace(st, seed=seed, resolution=1e-5)
        table("linear axis, 1e-5 m encoder, 200 Hz filter", (tr, lp, coarse), cutoff=200.0)


if __name__ == "__main__":
    main()
