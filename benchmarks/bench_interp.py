"""Cost of the successive interpolator per servo sample, against a cubic spline.

Prints, measured in this run:

* CasADi instruction counts (``n_instructions``) of ``interp_sample`` (x, v, a at one servo
  sample), of one cubic-spline piece evaluated the same way, and of ``interp_update`` (once per
  command period, i.e. per 16 samples);
* nanoseconds per call of the generated C (gcc -O2, strict flags) for the same Functions, timed
  in a C loop so that no Python overhead is counted, with the ratio to the spline piece;
* Python level, per output sample of a 2-axis file of 5001 points (build plus evaluation,
  best of 9 interleaved runs): the vectorized batch interpolator (``interpolate``, the
  streaming Functions' instructions in NumPy), scipy's CubicSpline, both with and without
  the jerk, and the streaming Functions called through CasADi's VM (the former batch path).

Run: ``python benchmarks/bench_interp.py`` (about 20 s on 2 cores).
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from servoforge.codegen.build import STRICT_FLAGS, compile_c, generate_c
from servoforge.design.interp import InterpConfig, build_stream, interpolate
from servoforge.design.spline import spline_interpolate, spline_sample_function

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "bench_fns.c"

static double now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(void) {
  static casadi_real state[64], x[4], rest[4], end_flag, i_s, out[3][4], c[4], s;
  const casadi_real *arg[4];
  casadi_real *res[3];
  casadi_real w[512];
  casadi_int iw[8];
  long n, reps = 20000000;
  double t0, t1, sink = 0;
  int k;
  for (k = 0; k < 64; ++k) state[k] = 1e-3 * (k % 7) - 2e-3;
  c[0] = 0.1; c[1] = 0.2; c[2] = -0.3; c[3] = 0.05;
  /* interp_sample */
  arg[0] = state; arg[1] = &i_s; res[0] = out[0]; res[1] = out[1]; res[2] = out[2];
  t0 = now();
  for (n = 0; n < reps; ++n) {
    i_s = (casadi_real)(n & 15);
    interp_sample(arg, res, iw, w, 0);
    sink += out[0][0];
  }
  t1 = now();
  printf("interp_sample %.3f\n", 1e9 * (t1 - t0) / reps);
  /* spline piece */
  arg[0] = c; arg[1] = &s;
  t0 = now();
  for (n = 0; n < reps; ++n) {
    s = 1e-4 * (casadi_real)(n & 15);
    spline_sample(arg, res, iw, w, 0);
    sink += out[0][0];
  }
  t1 = now();
  printf("spline_sample %.3f\n", 1e9 * (t1 - t0) / reps);
  /* interp_update (once per command period) */
  arg[0] = state; arg[1] = x; arg[2] = rest; arg[3] = &end_flag;
  res[0] = w + 256;
  end_flag = 0; rest[0] = 0;
  t0 = now();
  for (n = 0; n < reps / 4; ++n) {
    x[0] = 1e-3 * (casadi_real)(n & 31);
    interp_update(arg, res, iw, w, 0);
    sink += w[256];
  }
  t1 = now();
  printf("interp_update %.3f\n", 1e9 * (t1 - t0) / (reps / 4));
  printf("sink %g\n", sink);
  return 0;
}
"""


def c_timings(cfg: InterpConfig) -> dict[str, float]:
    fs = build_stream(cfg)
    fns = [fs.update, fs.sample, spline_sample_function()]
    with tempfile.TemporaryDirectory() as d:
        generate_c(fns, "bench_fns", d)
        # CasADi names the Functions interp_update/interp_sample/spline_sample
        src = Path(d) / "bench_main.c"
        src.write_text(HARNESS, encoding="utf-8")
        exe = compile_c(src, Path(d) / "bench", kind="exe", flags=STRICT_FLAGS, extra=[f"-I{d}"])
        out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    return {ln.split()[0]: float(ln.split()[1]) for ln in out.splitlines() if ln[:4] != "sink"}


def python_timings(cfg: InterpConfig, K: int = 5001, reps: int = 9) -> dict[str, float]:
    """CPU ns per output sample, 2 axes x K points: each variant's best of ``reps`` runs,
    the variants interleaved so that a change of load on the machine hits them alike."""
    rng = np.random.default_rng(0)
    X = np.cumsum(rng.normal(scale=1e-3, size=(K, 2)), axis=0)
    interpolate(X[:10], cfg)  # build and cache the Functions first
    m_spl = (K - 1) * cfg.n + 1

    def spline_xva():
        cs = CubicSpline(np.arange(K) * cfg.Tsu, X, axis=0)
        t = np.arange(m_spl) * cfg.Ts
        return [cs(t, nu) for nu in range(3)]

    m_new = interpolate(X, cfg).t.size
    variants = {
        "vectorized x, v, a, j": (lambda: interpolate(X, cfg), m_new),
        "scipy CubicSpline x, v, a, j": (lambda: spline_interpolate(X, cfg), m_spl),
        "vectorized x, v, a": (lambda: interpolate(X, cfg, jerk=False), m_new),
        "scipy CubicSpline x, v, a": (spline_xva, m_spl),
    }
    best = dict.fromkeys(variants, float("inf"))
    for _ in range(reps):
        for name, (fn, _) in variants.items():
            t0 = time.process_time()  # CPU time: waiting for a shared core is not counted
            fn()
            best[name] = min(best[name], time.process_time() - t0)
    out = {name: 1e9 * best[name] / m for name, (_, m) in variants.items()}
    Ks = min(K, 301)  # the CasADi VM path is slow: time it on fewer points
    t0 = time.process_time()
    rs = interpolate(X[:Ks], cfg, method="stream")
    out[f"streaming Functions (VM, {Ks} pts)"] = 1e9 * (time.process_time() - t0) / rs.t.size
    return out


def main() -> None:
    cfg = InterpConfig()
    fs = build_stream(cfg)
    sp = spline_sample_function()
    n = cfg.n
    print(f"Tsu = {cfg.Tsu * 1e3:g} ms, Ts = {cfg.Ts * 1e6:g} us, {n} samples per period, 2N = 4")
    print("CasADi instructions (n_instructions):")
    ni_s, ni_u, ni_sp = fs.sample.n_instructions(), fs.update.n_instructions(), sp.n_instructions()
    print(f"  interp_sample {ni_s:5d} per sample")
    print(f"  interp_update {ni_u:5d} per period = {ni_u / n:.1f} per sample")
    print(f"  spline piece  {ni_sp:5d} per sample (baseline; plus the global solve and lookup)")
    print(f"  successive / spline per sample: {(ni_s + ni_u / n) / ni_sp:.2f}")
    ct = c_timings(cfg)
    print("generated C, gcc -O2, ns per call (timed in a C loop):")
    base = ct["spline_sample"]
    per_sample = ct["interp_sample"] + ct["interp_update"] / n
    print(f"  interp_sample {ct['interp_sample']:8.2f}")
    print(f"  interp_update {ct['interp_update']:8.2f}  (per period)")
    print(f"  spline piece  {base:8.2f}  (baseline)")
    print(
        f"  successive per sample incl. update/{n}: {per_sample:.2f} ns = {per_sample / base:.2f} x"
    )
    pt = python_timings(cfg)
    print(
        "Python level, 2 axes x 5001 points, CPU ns per output sample (build + evaluation, "
        "best of 9, interleaved; the VM line: one run):"
    )
    for k, v in pt.items():
        print(f"  {k:<38}{v:10.1f}")
    r4 = pt["vectorized x, v, a, j"] / pt["scipy CubicSpline x, v, a, j"]
    r3 = pt["vectorized x, v, a"] / pt["scipy CubicSpline x, v, a"]
    rv = pt[next(k for k in pt if k.startswith("streaming"))] / pt["vectorized x, v, a, j"]
    print(
        f"  ratio vectorized / spline: {r4:.2f} (x, v, a, j), {r3:.2f} (x, v, a); "
        f"streaming VM / vectorized: {rv:.0f}"
    )


if __name__ == "__main__":
    main()
