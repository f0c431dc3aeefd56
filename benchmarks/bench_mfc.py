"""Speed of the MFC closed loop: 1 s at 125 us (8,000 controller steps on the nonlinear plant).

Run: ``python benchmarks/bench_mfc.py [--baseline-ticks N]``.

Fast path: one CasADi Function per tick (encoder quantization, the ``mfc_step`` controller,
the nonlinear plant of :mod:`servoforge.models.plant` plus load torques integrated by classical
RK4 with 4 fixed sub-steps of 31.25 us, torque held), and its ``mapaccum`` over the 8,000
ticks, evaluated (a) by CasADi's SX virtual machine and (b), if gcc is found, JIT-compiled by
CasADi's ``shell`` compiler (gcc -O2; temporary files are CasADi's own and removed by it).

Baseline, same plant and controller in the same run: ``scipy.integrate.solve_ivp`` with
'LSODA', rtol 1e-8, atol 1e-10, restarted at every tick with the held torque, the plant RHS and
the controller step being the same CasADi Functions called from Python. The baseline is
timed over the first ``--baseline-ticks`` ticks (default 800 = 0.1 s; the per-tick cost does
not depend on where in the run one is) and scaled to 8,000; both are printed. The load angles
of the two runs are compared over those ticks.
"""

from __future__ import annotations

import argparse
import shutil
import time

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from servoforge.design import mfc
from servoforge.design.mfc import simulation as mfc_sim
from servoforge.models.paramset import load_preset
from servoforge.models.plant import equilibrium


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-ticks", type=int, default=800)
    args = ap.parse_args()
    ps = load_preset("thesis-2link")
    opts = mfc_sim.SimOptions(duration=1.0)
    t0 = time.perf_counter()
    d = mfc.design_mfc(ps)
    ctrl = mfc.discrete_controller(d, opts.Ts, delay=opts.delay)
    cmd = mfc_sim.spot_weld_command(ps, duration=opts.duration)
    q = mfc_sim._quantum(ps)
    tick = mfc_sim.closed_loop_tick(ps, ctrl, opts, q)
    n = cmd.t.size - 1  # 8,000 ticks
    run = tick.mapaccum("mfc_run", n)
    t_build = time.perf_counter() - t0
    x0, _ = equilibrium(ps, d.pose)
    th0 = np.array([q[i] * np.floor(x0[4 * i] / q[i] + 0.5) for i in (0, 1)])
    s0 = np.array(ctrl.init(th0)).ravel()
    start = s0[[2, 6]]
    ref = (cmd.theta + (start - cmd.theta[0])[None, :])[:n]
    z0 = np.r_[x0, s0]
    text = np.zeros((2, n))
    best = np.inf
    for _ in range(3):
        t1 = time.perf_counter()
        _, Y = run(z0, ref.T, text)
        best = min(best, time.perf_counter() - t1)
    Y = np.array(Y).T
    sim_s = n * opts.Ts
    print(f"closed loop {n} ticks ({sim_s:.3f} s simulated), plant RK4 x{opts.substeps} sub-steps")
    print(
        f"fast path, SX virtual machine: {best:.3f} s wall, {sim_s / best:.1f}x faster than "
        f"real time (build {t_build:.2f} s, not included)"
    )
    best_jit = None
    if shutil.which("gcc"):
        t3 = time.perf_counter()
        z, r, e = (ca.SX.sym(nm, tick.size1_in(i)) for i, nm in enumerate(("z", "r", "e")))
        jit = ca.Function(
            "mfc_tick_jit",
            [z, r, e],
            tick(z, r, e),
            {
                "jit": True,
                "compiler": "shell",
                "jit_options": {"compiler": "gcc", "flags": ["-O2"]},
            },
        )
        run_jit = jit.mapaccum("mfc_run_jit", n)
        t_jit = time.perf_counter() - t3
        best_jit = np.inf
        for _ in range(3):
            t1 = time.perf_counter()
            _, Yj = run_jit(z0, ref.T, text)
            best_jit = min(best_jit, time.perf_counter() - t1)
        dj = np.max(np.abs(np.array(Yj).T[:, 0:2] - Y[:, 0:2]))
        print(
            f"fast path, JIT (gcc -O2): {best_jit:.3f} s wall, {sim_s / best_jit:.1f}x faster "
            f"than real time (compile {t_jit:.2f} s, not included; max |diff| to the VM "
            f"{dj:.1e} rad)"
        )

    # baseline: LSODA restarted at every tick
    f = mfc_sim._plant_rhs(ps)
    nb = min(args.baseline_ticks, n)
    x = x0.copy()
    s = s0.copy()
    T_on = s[mfc.N_CONT : mfc.N_CONT + 2].copy()
    th_b = np.empty((nb, 2))
    t2 = time.perf_counter()
    for k in range(nb):
        th_b[k] = x[2], x[6]
        th = np.array([q[i] * np.floor(x[4 * i] / q[i] + 0.5) for i in (0, 1)])
        s_next, _, _ = ctrl.step(s, ref[k], th)
        T_hold = T_on.copy()

        def rhs(_t, xx, T_hold=T_hold):
            return np.array(f(xx, T_hold, [0.0, 0.0])).ravel()

        sol = solve_ivp(rhs, (0.0, opts.Ts), x, method="LSODA", rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
        s = np.array(s_next).ravel()
        T_on = s[mfc.N_CONT : mfc.N_CONT + 2].copy()
    tb = time.perf_counter() - t2
    per_fast = best / n
    per_base = tb / nb
    print(
        f"baseline (solve_ivp LSODA rtol 1e-8 atol 1e-10, restarted every tick): {tb:.3f} s "
        f"for {nb} ticks, {per_base * n:.2f} s scaled to {n} ticks"
    )
    print(f"ratio baseline / fast path (VM): {per_base / per_fast:.1f}x")
    if best_jit is not None:
        print(f"ratio baseline / fast path (JIT): {per_base / (best_jit / n):.1f}x")
    dev = np.max(np.abs(th_b - Y[:nb, 0:2]))
    print(f"max load-angle difference fast vs baseline over {nb} ticks: {dev:.3e} rad")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
