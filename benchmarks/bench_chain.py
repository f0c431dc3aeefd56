"""Cost of the n-joint chain model: build time, SX operations and evaluation time of M, C qdot
and G for the shipped robot files, and the two ways of getting C qdot measured in the same run.

``models/chain.py`` derives M and G from the energies through the link Jacobians, like the
2-link model. C qdot can be had from the Christoffel symbols of M (``Cdq_christoffel``:
``dM/dt qdot - J^T qdot / 2``) or from a recursive Newton-Euler pass (``Cdq``, what the
Functions return); the table prints both costs, their ratio and their disagreement (``err``,
relative to the largest entry: rounding only).

Run::

    python benchmarks/bench_chain.py
"""

from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np

from servoforge.models import chain
from servoforge.models.robot import load_robot

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
NAMES = ("thesis-2link", "ur5", "panda")


def _ops(f: ca.Function) -> int:
    return int(f.n_instructions() - f.nnz_in() - f.nnz_out())


def main() -> int:
    """Print one line per robot."""
    rng = np.random.default_rng(1)
    print(
        f"{'robot':<14}{'n':>3}{'build s':>9}{'M ops':>8}{'Cdq ops':>9}{'G ops':>7}"
        f"{'Christoffel':>12}{'ratio':>7}{'Chr. us':>9}{'RNEA us':>9}{'err':>10}"
    )
    for name in NAMES:
        t0 = time.perf_counter()
        robot = load_robot(ROBOTS / f"{name}.toml")
        f = chain.chain_functions(robot)
        build = time.perf_counter() - t0
        e = chain.chain_expressions(robot)
        f_bias = ca.Function("christoffel", [e.q, e.dq], [e.Cdq_christoffel])
        f_rnea = ca.Function("rnea", [e.q, e.dq], [e.Cdq])
        n = robot.n
        q, dq = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)
        ref = np.array(f_bias(q, dq)).ravel()
        err = float(np.max(np.abs(np.array(f_rnea(q, dq)).ravel() - ref)) / np.max(np.abs(ref)))
        reps = 2000

        def timed(fn, *args, reps=reps):
            t = time.perf_counter()
            for _ in range(reps):
                fn(*args)
            return (time.perf_counter() - t) / reps * 1e6

        t_ours = timed(f_bias, q, dq)
        t_rnea = timed(f_rnea, q, dq)
        ops = {k: _ops(f[k]) for k in ("M", "Cdq", "G")}
        ob, orn = _ops(f_bias), _ops(f_rnea)
        print(
            f"{name:<14}{n:>3}{build:>9.2f}{ops['M']:>8}{ops['Cdq']:>9}{ops['G']:>7}"
            f"{ob:>12}{ob / orn:>7.2f}{t_ours:>9.1f}{t_rnea:>9.1f}{err:>10.1e}"
        )
    print(
        "ops: SX instructions less inputs/outputs; Cdq ops: the Newton-Euler C qdot the model "
        "returns; Christoffel: the same from dM/dq; ratio = Christoffel / Newton-Euler; "
        "us: one numeric call of each from Python (CasADi's virtual machine)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
