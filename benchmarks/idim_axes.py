"""IDIM-LS and IDIM-IV on the virtual closed-loop axes: the tables of issue 16, item 4.

For each axis of :mod:`servoforge.identify.closed_loop_axis` (linear 2 kg, rotary 2e-3 kg m^2;
P/PI cascade not declared, 1 kHz, 5e-8 m / 2^22-count encoder, 1 % force noise), and for the
errors-in-variables case (1e-5 m encoder, 200 Hz filter), print parameter, truth, estimate,
standard error, relative error and error / SE for both estimators. About 10 s of CPU.

    python benchmarks/idim_axes.py [--seeds 16 17 18]
"""

from __future__ import annotations

import argparse
import dataclasses

from servoforge.identify.closed_loop_axis import LINEAR_AXIS, ROTARY_AXIS, simulate_axis
from servoforge.identify.idim import _Segment, idim_iv


def table(label: str, axis, cutoff: float | None = None) -> None:
    """Print one axis's LS and IV rows."""
    tr, lp, st = axis
    sim = simulate_axis(tr, lp, st)
    seg = _Segment(
        rig="axis", dt=st.dt, x=sim["x_m"], force=sim["force_m"], k_c=0.0, ref=sim["ref"]
    )
    ls, iv = idim_iv([seg], cutoff=cutoff)
    truth = {"M[axis]": tr.mass, "Fv": tr.viscous, "Fc": tr.coulomb, "OF[axis]": tr.offset}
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


def main() -> None:
    """Run the tables."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[16])
    args = ap.parse_args()
    for seed in args.seeds:
        for label, axis in (("linear axis", LINEAR_AXIS), ("rotary axis", ROTARY_AXIS)):
            tr, lp, st = axis
            table(label, (tr, lp, dataclasses.replace(st, seed=seed)))
        tr, lp, st = LINEAR_AXIS
        coarse = dataclasses.replace(st, seed=seed, resolution=1e-5)
        table("linear axis, 1e-5 m encoder, 200 Hz filter", (tr, lp, coarse), cutoff=200.0)


if __name__ == "__main__":
    main()
