"""Fuzz the generated controller API: 10^7 seeded random-sequence steps under ASan + UBSan
(thesis-2link MFC, single and double precision), plus a libFuzzer run where clang has it.

Prints the step count, the operation counters and every finding; exit 1 on a finding.

Run::

    python benchmarks/fuzz_codegen.py                 # 10^7 steps per precision
    python benchmarks/fuzz_codegen.py --steps 1000000 --seed 3 --libfuzzer-runs 100000
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from servoforge.codegen import fuzz
from servoforge.codegen.verify import library_for
from servoforge.models.paramset import load_preset


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--preset", default="thesis-2link")
    ap.add_argument("--libfuzzer-runs", type=int, default=200_000)
    args = ap.parse_args()
    ps = load_preset(args.preset)
    bad = 0
    with tempfile.TemporaryDirectory(prefix="sf_fuzz_") as tmp:
        t = Path(tmp)
        for prec in ("single", "double"):
            lib = library_for(ps, t / f"lib-{prec}", precision=prec)
            exe = fuzz.build_random_driver(lib, t / f"rnd-{prec}")
            t0 = time.perf_counter()
            r = fuzz.run_random(exe, args.steps, seed=args.seed)
            dt = time.perf_counter() - t0
            print(f"{args.preset} {prec}: {r.steps} steps in {dt:.1f} s, findings {r.findings}")
            print("  counters: " + ", ".join(f"{k} {v}" for k, v in r.counters.items()))
            if not r.clean:
                bad += 1
                print(r.output[-4000:])
            if args.libfuzzer_runs and fuzz.libfuzzer_available():
                exe = fuzz.build_libfuzzer(lib, t / f"lf-{prec}")
                t0 = time.perf_counter()
                r = fuzz.run_libfuzzer(exe, args.libfuzzer_runs, seed=args.seed, workdir=t)
                dt = time.perf_counter() - t0
                print(f"  libFuzzer: {args.libfuzzer_runs} inputs in {dt:.1f} s, "
                      f"{'clean' if r.clean else 'FINDING'}")  # fmt: skip
                if not r.clean:
                    bad += 1
                    print(r.output[-4000:])
            elif args.libfuzzer_runs:
                print("  libFuzzer: clang without -fsanitize=fuzzer, not run")
    print("no finding" if bad == 0 else f"{bad} run(s) with findings")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
