"""Throughput of fleet identification: serial, a 2-process pool, and a Dask LocalCluster.

A simulated fleet (8 joints x 3 dates, the full Sec. 4.3.4 experiment set of the virtual rig
per entry) is made first, outside the timed part. Then the same fleet is identified with the
procedure method by ``run_fleet`` with ``jobs=1``, ``jobs=2`` (spawned worker processes,
BLAS threads pinned to 1) and on a ``dask.distributed.LocalCluster`` (2 worker processes,
1 thread each, loopback). Timed: the identification of all entries, including the pool's or
cluster's start-up (a user pays it too; the cluster's own start is reported separately);
the fleet report and plots are outside the timed part. The pool is also timed warm (workers
started and the code imported first), which is how the Dask figure is taken.

Prints fits per minute for each, the pool's parallel efficiency T1 / (2 T2) against the serial
run of the same session (target >= 0.80), and the Dask figure (scheduler and workers share
the same 2 cores). With the procedure a fit is about 0.5 s of work, not the >= 10 s the
issue asks of each fit: worker start-up (importing CasADi, ~1-3 s) is then a visible share
of the pool's time; ``--method nls`` (4 joints x 3 dates, a small experiment set each) gives
fits of about 10 s. Run: ``python benchmarks/bench_fleet.py [--method nls] [--joints N]``
(about 2 min; 5 min with nls).
"""

from __future__ import annotations

import os

# Pin BLAS/OpenMP here too, before numpy loads: the jobs-1 baseline must use one core, as each
# pool worker does, or the parallel efficiency compares 2 BLAS threads with 2 processes.
for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ[_k] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from servoforge.identify.fleet import load_fleet, process_pool, run_fleet, warm_up  # noqa: E402
from servoforge.identify.fleet_sim import make_virtual_fleet  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--joints", type=int, default=None, help="default 8 (procedure), 4 (nls)")
    ap.add_argument(
        "--method",
        choices=["procedure", "nls"],
        default="procedure",
        help="nls: the NLS fit on a small experiment set per entry (about 10 s per fit)",
    )
    args = ap.parse_args()
    method = args.method
    if method == "procedure":
        kinds = ("constant_speed", "position_square_accel", "sine_torque", "step_torque")
        fleet_kw: dict = {"n_joints": args.joints or 8, "kinds": kinds}
    else:
        fleet_kw = {
            "n_joints": args.joints or 4,
            "kinds": ("constant_speed", "sine_torque", "step_torque"),
            "speeds_rpm": (10, 30, 60, 150),
            "settings": {"amplitudes_pct": (15, 32), "step_pct": (5.0,), "sine_periods": 1.5},
        }
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        truth = make_virtual_fleet(Path(tmp) / "fleet", **fleet_kw)
        fleet = load_fleet(truth.fleet_file)
        n = len(fleet.entries)
        print(
            f"fleet: {n} entries, method {method}, simulated in "
            f"{time.perf_counter() - t0:.1f} s (not timed)"
        )

        def timed(**kw) -> float:
            t = time.perf_counter()
            fr = run_fleet(fleet, method=method, **kw)
            dt = time.perf_counter() - t
            assert all(r["status"] == "ok" for r in fr.rows), [r["status"] for r in fr.rows]
            return dt

        print(
            "load average (1, 5, 15 min) before: " + ", ".join(f"{x:.1f}" for x in os.getloadavg())
        )
        t1 = timed(jobs=1)
        print(
            f"jobs 1: {n} fits in {t1:6.1f} s = {60 * n / t1:6.1f} fits/min "
            f"({t1 / n:.2f} s per fit)"
        )
        t2 = timed(jobs=2)
        print(
            f"jobs 2: {n} fits in {t2:6.1f} s = {60 * n / t2:6.1f} fits/min, "
            f"speed-up {t1 / t2:.2f}, parallel efficiency {t1 / (2 * t2):.0%} "
            "(target >= 80 %; includes starting 2 spawned workers)"
        )
        tw = time.perf_counter()
        with process_pool(2) as ex:
            warm_up(ex, 2)
            start = time.perf_counter() - tw
            t2w = timed(executor=ex)
        print(
            f"jobs 2, warm pool: {n} fits in {t2w:6.1f} s = {60 * n / t2w:6.1f} fits/min, "
            f"speed-up {t1 / t2w:.2f}, parallel efficiency {t1 / (2 * t2w):.0%} "
            f"(pool start {start:.1f} s, not included)"
        )
        try:
            from distributed import LocalCluster
        except ImportError:
            print("dask: not installed (pip install 'servoforge[dask]'), skipped")
            return
        tc = time.perf_counter()
        with LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster:
            start = time.perf_counter() - tc
            t3 = timed(scheduler=cluster.scheduler_address)
        print(
            f"dask LocalCluster (2 workers): {n} fits in {t3:6.1f} s = {60 * n / t3:6.1f} "
            f"fits/min, speed-up {t1 / t3:.2f}, efficiency {t1 / (2 * t3):.0%} "
            f"(cluster start {start:.1f} s, not included)"
        )
        print("load average after: " + ", ".join(f"{x:.1f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
