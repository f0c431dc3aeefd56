"""Speed of the Sec. 3.2 models: plant RHS and Jacobian, ``derive`` and ``check``.

Run: ``python benchmarks/bench_models.py [--quick]``. Every figure is printed next to a
baseline measured in the same run: a plain numpy implementation of the same plant RHS
(Eq. 3.23 closed forms, 2x2 solve by hand), so the ratios do not depend on the machine.
Also measured: the plant Function mapped over a batch of states, and (if gcc is found) the
plant code-generated to C and loaded back with ``casadi.external``.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from servoforge.checks import run_checks
from servoforge.commands.derive import derive_report
from servoforge.models import plant
from servoforge.models.paramset import load_preset


def numpy_rhs(x, u, a, jL, jU):
    """The plant RHS written by hand in numpy (baseline and independent twin)."""
    m_L, m_U, l_L, _l_U, l_gL, l_gU, I_L, I_U, g = a
    thL = x[0] / jL[2] - x[2]
    thU = x[4] / jU[2] - x[6]
    tU, tLU = x[6], x[2] + x[6]
    c, s = math.cos(tU), math.sin(tU)
    M11 = m_L * l_gL**2 + m_U * (l_L**2 + l_gU**2 + 2 * l_L * l_gU * c) + I_L + I_U
    M12 = m_U * (l_gU**2 + l_L * l_gU * c) + I_U
    M22 = m_U * l_gU**2 + I_U
    h = m_U * l_L * l_gU * s
    dL, dU = x[3], x[7]
    G1 = (m_L * l_gL + m_U * l_L) * g * math.cos(x[2]) + m_U * g * l_gU * math.cos(tLU)
    G2 = m_U * g * l_gU * math.cos(tLU)
    r1 = jL[1] * thL + h * (2 * dL * dU + dU**2) - G1
    r2 = jU[1] * thU - h * dL**2 - G2
    det = M11 * M22 - M12 * M12
    return np.array(
        [
            x[1],
            (-jL[1] * thL / jL[2] + u[0]) / jL[0],
            x[3],
            (M22 * r1 - M12 * r2) / det,
            x[5],
            (-jU[1] * thU / jU[2] + u[1]) / jU[0],
            x[7],
            (-M12 * r1 + M11 * r2) / det,
        ]
    )


def _per_call(fn, n: int, repeat: int = 3) -> float:
    """Best of ``repeat`` timings of ``n`` calls, seconds per call."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def _codegen(f: ca.Function, workdir: Path) -> ca.Function | None:
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    c = workdir / f"{f.name()}.c"
    f.generate(str(c.name), {"with_header": False})
    Path(c.name).replace(c)
    so = workdir / f"{f.name()}.so"
    subprocess.run([gcc, "-O2", "-fPIC", "-shared", str(c), "-o", str(so)], check=True)
    return ca.external(f.name(), str(so))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = ap.parse_args()
    n = 2000 if args.quick else 20000

    ps = load_preset("thesis-2link")
    pa = plant.plant_args(ps)
    f, fj = plant.plant_function(), plant.plant_jacobian_function()
    rng = np.random.default_rng(0)
    x = rng.normal(size=8)
    u = rng.normal(size=2) * 0.1
    # The twin agrees (else the timing compares different things).
    ref = np.array(f(x, u, *pa)).ravel()
    np.testing.assert_allclose(numpy_rhs(x, u, *pa), ref, rtol=1e-10, atol=1e-8)

    t_np = _per_call(lambda: numpy_rhs(x, u, *pa), n)
    t_rhs = _per_call(lambda: f(x, u, *pa), n)
    xd, ud = ca.DM(x), ca.DM(u)
    pd = [ca.DM(v) for v in pa]
    t_rhs_dm = _per_call(lambda: f(xd, ud, *pd), n)
    t_jac = _per_call(lambda: fj(xd, ud, *pd), n)
    batch = 1000
    fm = f.map(batch)
    X = ca.DM(rng.normal(size=(8, batch)))
    U = ca.DM(rng.normal(size=(2, batch)) * 0.1)
    t_map = _per_call(lambda: fm(X, U, *pd), max(5, n // 2000)) / batch
    with tempfile.TemporaryDirectory() as tmp:
        try:
            fc = _codegen(f, Path(tmp))
        except (subprocess.CalledProcessError, OSError) as err:
            fc = None
            print(f"code generation skipped: {err}")
        t_c = _per_call(lambda: fc(xd, ud, *pd), n) if fc is not None else math.nan
        if fc is not None:
            np.testing.assert_allclose(np.array(fc(xd, ud, *pd)).ravel(), ref, rtol=1e-12)

    def line(label: str, t: float) -> None:
        print(f"  {label:<48}{t * 1e6:10.2f} us   {t / t_np:7.2f} x numpy")

    print(f"plant RHS and Jacobian (8 states), best of 3 x {n} calls")
    line("numpy hand-written RHS (baseline)", t_np)
    line("casadi plant(x, u, ...) numpy arguments", t_rhs)
    line("casadi plant(x, u, ...) DM arguments", t_rhs_dm)
    line("casadi plant_jac(x, u, ...) -> A, B (DM)", t_jac)
    line(f"casadi plant.map({batch}), per state", t_map)
    if not math.isnan(t_c):
        line("generated C (gcc -O2) via casadi.external", t_c)

    t0 = time.perf_counter()
    derive_report(ps, "text")
    t_der = time.perf_counter() - t0
    t0 = time.perf_counter()
    derive_report(ps, "markdown")
    t_der_md = time.perf_counter() - t0
    t0 = time.perf_counter()
    rows = [r for p in ("arm.", "coupling.", "plant.") for r in run_checks(p)]
    t_chk = time.perf_counter() - t0
    t0 = time.perf_counter()
    all_rows = run_checks(None)
    t_all = time.perf_counter() - t0
    print("derive and check (wall time, in-process, Functions already built)")
    print(f"  {'derive (text)':<48}{t_der * 1e3:10.1f} ms")
    print(f"  {'derive (markdown)':<48}{t_der_md * 1e3:10.1f} ms")
    print(f"  {'check arm./coupling./plant. (' + str(len(rows)) + ' rows)':<48}{t_chk:10.2f} s")
    print(f"  {'check, all rows (' + str(len(all_rows)) + ')':<48}{t_all:10.2f} s   (budget 60 s)")


if __name__ == "__main__":
    main()
