"""Reading a large experiment log, and the whole ``identify`` run on it: MB/s and peak memory.

Builds, in a temporary directory (never committed), a position-control log of ``--rows``
rows (default 10 million, about 220 MB) in the virtual rig's drive-export format: the
rig's 1 s square-acceleration run (Sec. 4.3.4 (1), simulated by CVODES) repeated with the
time running on, so the procedure's filters (Eqs. 4.27-4.29), windows (Eqs. 4.14-4.26) and
break-away reading all run over the whole file. Each measurement runs in a fresh Python
process, whose peak resident memory (``ru_maxrss``, interpreter and libraries included) is
reported against the file size:

* ``read_log`` with numpy's C reader on plain blocks (the default);
* ``servoforge identify --no-plots`` on a manifest of that one log (reading, validation,
  filters, windows, break-away, report), and the same run with plots;
* the line-by-line reader (``read_log(..., fast=False)``, what every row went through before)
  on the first ``--baseline-rows`` rows, as the baseline in MB/s of this run.

Wall-clock MB/s depend on what else runs on the machine (the load average is printed); the
CPU-time MB/s (``MB/s cpu``) much less.

Run: ``python benchmarks/bench_logs.py [--rows N]`` (about 2 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from servoforge.identify.virtual_rig import write_rig_dataset
from servoforge.models.paramset import load_preset

CHILD = textwrap.dedent(
    """
    import json, resource, sys, time
    t0, c0 = time.perf_counter(), time.process_time()
    what = sys.argv[1]
    if what == "import":
        import numpy, scipy.signal, casadi
        from servoforge.identify.logs import read_log
    elif what in ("read", "read-slow"):
        from servoforge.identify.logs import read_log
        from servoforge.identify.manifest import load_manifest
        t0, c0 = time.perf_counter(), time.process_time()
        log = read_log(load_manifest(sys.argv[2]).logs[0], fast=(what == "read"))
        n = int(log.t.size)
    else:
        from servoforge.cli import build_parser, main
        build_parser()  # every command module imported: imports are not the run's cost
        t0, c0 = time.perf_counter(), time.process_time()
        # the procedure: this times reading, validation and its windows (one log cannot start
        # the NLS fit, which needs every experiment kind)
        code = main(["identify", sys.argv[2], "--method", "procedure", "--out", sys.argv[3],
                     "--quiet", *sys.argv[4:]])  # fmt: skip
        assert code == 0, code
    out = {
        "wall": time.perf_counter() - t0,
        "cpu": time.process_time() - c0,
        "peak": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }
    print(json.dumps(out))
    """
)


def _child(*args: str) -> dict:
    res = subprocess.run(
        [sys.executable, "-c", CHILD, *args], capture_output=True, text=True, check=False
    )
    if res.returncode != 0:
        raise SystemExit(f"child {args[0]} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _make(tmp: Path, rows: int, name: str) -> tuple[Path, int]:
    """Write the tiled log and its manifest; return (manifest, file size)."""
    src = next((tmp / "rig" / "position").glob("square_accel_pos.csv"))
    lines = src.read_text().splitlines()
    head_n = next(i for i, ln in enumerate(lines) if ln.startswith("ms;")) + 1
    head, data = lines[:head_n], lines[head_n:]
    tail = [ln.split(";", 1)[1] for ln in data]  # position;torque of each 1 ms sample
    period = len(data)
    log = tmp / f"{name}.csv"
    with log.open("w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(head) + "\n")
        done = 0
        while done < rows:
            k = min(period, rows - done)
            t0 = done  # ms: one row per millisecond, running on across the repeats
            fh.write("".join(f"{t0 + j}.000;{tail[j]}\n" for j in range(k)))
            done += k
    man = (tmp / "rig" / "manifest.toml").read_text()
    cut = man.index("[[log]]")
    man = man[:cut] + textwrap.dedent(
        f"""\
        [[log]]
        files = ["{log.name}"]
        kind = "position_square_accel"
        rig = "fixed"
        format = "trace"
        """
    )
    man = man.replace('truth = "truth.toml"\n', "")
    mp = tmp / f"{name}.toml"
    mp.write_text(man)
    return mp, log.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=10_000_000)
    ap.add_argument("--baseline-rows", type=int, default=500_000)
    ap.add_argument("--skip-plots", action="store_true", help="no identify run with plots")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_logs.") as d:
        tmp = Path(d)
        write_rig_dataset(load_preset("axis-b"), tmp / "rig", only=("position_square_accel",))
        big, size = _make(tmp, args.rows, "big")
        small, ssize = _make(tmp, args.baseline_rows, "small")
        mb = size / 1e6
        load = os.getloadavg()
        print(
            f"log: {args.rows} rows, {mb:.1f} MB (position_square_accel, drive-export format); "
            f"load average {load[0]:.2f} on {os.cpu_count()} cores"
        )
        base = _child("import")
        print(f"  interpreter + libraries imported: peak {base['peak'] / 1e6:.0f} MB")

        def line(label: str, r: dict, nbytes: int) -> None:
            m = nbytes / 1e6
            print(
                f"  {label:<38} {r['wall']:7.2f} s  {m / r['wall']:6.1f} MB/s wall "
                f"{m / r['cpu']:6.1f} MB/s cpu  peak {r['peak'] / 1e6:6.0f} MB = "
                f"{r['peak'] / nbytes:4.2f} x file"
            )
            return m / r["wall"], m / r["cpu"]

        slow = line(
            f"read_log line by line ({args.baseline_rows} rows)",
            _child("read-slow", str(small)),
            ssize,
        )
        fast = line("read_log (numpy C reader, blocks)", _child("read", str(big)), size)
        ident = line(
            "identify --no-plots (whole run)",
            _child("identify", str(big), str(tmp / "o1"), "--no-plots"),
            size,
        )
        if not args.skip_plots:
            line(
                "identify with plots (whole run)",
                _child("identify", str(big), str(tmp / "o2")),
                size,
            )
        print(
            f"  ratio read_log fast / line by line: {fast[0] / slow[0]:.1f}x wall, "
            f"{fast[1] / slow[1]:.1f}x cpu; identify --no-plots {ident[0]:.1f} MB/s"
        )


if __name__ == "__main__":
    main()
