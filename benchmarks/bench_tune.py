"""``servoforge tune``'s NLP (IPOPT, exact derivatives) against a derivative-free baseline.

Both minimize the same objective, the torque-noise std from encoder quantization (L + U,
discrete Lyapunov equation of the sampled loop), over the same six frequencies and bounds,
on thesis-2link, in the same run:

* **tune**: :func:`servoforge.design.mfc.tuning.tune` (IPOPT via CasADi, Lyapunov certificates
  at vertices added until the eigenvalue confirmation passes);
* **baseline**: ``scipy.optimize.minimize(method="Nelder-Mead")`` in ``log f`` from the
  same first start, with the constraints as a quadratic penalty: the decay rate by
  eigenvalues on the 13 x 13 grid and the 16 per-link vertices, the disturbance, tip,
  torque and full-loop tracking (final error, tip) bounds from the same linear
  simulations; its result confirmed stable the same way (eigenvalues on the tuner's fine
  confirmation grid and the vertices).

Prints time, objective and worst decay of each and the time ratio (target: tune >= 10x
faster at an equal or better objective). ``--smoke`` (CI): tiny budgets, checks that both
paths run and print. Run: ``python benchmarks/bench_tune.py``.
"""

from __future__ import annotations

import argparse
import math
import time

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from servoforge.design.mfc import tuning as mt
from servoforge.models.errors import ParameterError
from servoforge.models.paramset import load_preset


def baseline(
    pb: mt.TuneProblem, f_start, maxfev: int, target: float | None = None
) -> tuple[np.ndarray, float, int, tuple[float, int] | None]:
    """Nelder-Mead on the penalized problem.

    Returns ``(f, objective, evaluations, hit)``; ``hit`` is ``(seconds, evaluations)`` at
    the first feasible point (no penalty) whose objective is within 0.1 % of ``target``
    (None if never reached or no target).
    """
    o = pb.opts
    pts = mt.grid_points(o.lim, 13) + mt.link_vertices(o.lim)
    u = ca.SX.sym("u", 2)
    dev, T = mt.move_response(pb.d, 2 * math.pi * u, pb.mc)
    mv = ca.Function("mv", [u], [dev, T])
    bnd = mt._dist_bounds(pb)
    # the full loop on the SIL's move, the same first-order FF model as the NLP's first solve
    mi = pb.move_inputs(np.clip(f_start, o.f_lo, o.f_hi)[:2])
    trk = mt.TrackingResponse(pb.tloop, mi)
    lo, hi = np.log(o.f_lo), np.log(o.f_hi)
    n_eval = [0]
    hit: list = [None]
    t_start = time.perf_counter()

    def cost(x):
        n_eval[0] += 1
        x = np.clip(x, lo, hi)
        f = np.exp(x)
        dec = mt.scan_decay(pb.models, f[2:], pts)
        pen = np.sum(np.maximum(0.0, o.margin - dec) ** 2)
        if dec.min() <= 0:
            return 1e6 * (1 + pen)
        noise = float(np.dot(o.weights, mt.noise_std(pb.models, f[2:], pb.Q)))
        y = np.abs(np.array(pb.dist(f[2:]))) / bnd
        dv, Tv = (np.array(v) for v in mv(f[:2]))
        pen += np.sum(np.maximum(0.0, y - 1) ** 2)
        pen += np.sum(np.maximum(0.0, np.abs(dv) / (o.max_tip_mm * 1e-3) - 1) ** 2)
        pen += np.sum(np.maximum(0.0, np.abs(Tv) / (o.torque_frac * pb.T_max) - 1) ** 2)
        y_t, _ = trk.evaluate(np.r_[f[2:], f[:2]])
        err, dev_f, coup = (np.array(v) for v in mt.tracking_outputs(pb, mi, ca.DM(y_t)))
        pen += np.sum(np.maximum(0.0, np.abs(err) / o.max_final_err - 1) ** 2)
        pen += np.sum(np.maximum(0.0, np.abs(dev_f) / (o.max_tip_mm * 1e-3) - 1) ** 2)
        if o.max_coupling is not None:
            pen += np.sum(np.maximum(0.0, np.abs(coup) / o.max_coupling - 1) ** 2)
        if hit[0] is None and target is not None and pen == 0 and noise <= 1.001 * target:
            hit[0] = (time.perf_counter() - t_start, n_eval[0])
        J = noise / float(np.dot(o.weights, pb.default_noise))
        J += o.ff_weight * float(np.sum((x[:2] - np.log(pb.default_f[:2])) ** 2))
        return J + 1e3 * pen

    r = minimize(
        cost,
        np.log(f_start),
        method="Nelder-Mead",
        options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-9, "adaptive": True},
    )
    f = np.exp(np.clip(r.x, lo, hi))
    return f, float(np.dot(o.weights, mt.noise_std(pb.models, f[2:], pb.Q))), n_eval[0], hit[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny budgets (CI)")
    ap.add_argument(
        "--maxfev", type=int, default=1500, help="Nelder-Mead evaluations (default 1500)"
    )
    args = ap.parse_args(argv)
    ps = load_preset("thesis-2link")
    opts = mt.TuneOptions()
    if args.smoke:
        opts = mt.TuneOptions(max_iter=2, max_rounds=1, starts=opts.starts[:1], grid_n=5)
    t0 = time.perf_counter()
    res, refused = None, None
    if not args.smoke:
        try:
            res = mt.tune(ps, opts)
        except ParameterError as e:
            # the bounds conflict (e.g. the tracking bound with the controller as built)
            refused = str(e)
    t_tune = time.perf_counter() - t0
    pb = mt.make_problem(ps, opts)
    if refused is not None:
        print(f"tune (IPOPT): {t_tune:8.1f} s  refused: {refused}")
        f_b, obj_b, n_b, _ = baseline(pb, opts.starts[0], 1500)
        tm = mt.tracking_metrics(pb, f_b)
        dec_b = float(mt.scan_decay(pb.models, f_b[2:], mt.confirmation_points(opts)).min())
        print(
            f"Nelder-Mead ({n_b:4d} ev): objective {obj_b:.5g} N m  worst decay {dec_b:.3f} "
            f"1/s  final error {np.max(tm['final_err_rad']):.3g} rad (bound "
            f"{opts.max_final_err:g})  f = {np.round(f_b, 3).tolist()}"
        )
        print("time ratio: n/a (tune refused)")
        return 0
    if args.smoke:
        t0 = time.perf_counter()
        r = mt.solve_nlp(pb, opts.starts[0], [mt.link_vertices()[0]])
        t_tune = time.perf_counter() - t0
        obj_t = r.objective
        f_t = r.f
    else:
        obj_t = float(np.dot(opts.weights, res.noise))
        f_t = res.f
    pts = mt.confirmation_points(opts)
    dec_t = float(mt.scan_decay(pb.models, f_t[2:], pts).min())
    t0 = time.perf_counter()
    f_b, obj_b, n_b, hit = baseline(
        pb, opts.starts[0], 10 if args.smoke else args.maxfev, target=obj_t
    )
    t_base = time.perf_counter() - t0
    dec_b = float(mt.scan_decay(pb.models, f_b[2:], pts).min())
    print(
        f"tune (IPOPT):        {t_tune:8.1f} s  objective {obj_t:.5g} N m  worst decay "
        f"{dec_t:.3f} 1/s  f = {np.round(f_t, 3).tolist()}"
    )
    print(
        f"Nelder-Mead ({n_b:4d} ev): {t_base:8.1f} s  objective {obj_b:.5g} N m  worst decay "
        f"{dec_b:.3f} 1/s  f = {np.round(f_b, 3).tolist()}"
    )
    ok = dec_b >= opts.margin * 0.98
    print(
        f"time ratio baseline/tune = {t_base / t_tune:.1f} (target >= 10), objective ratio "
        f"baseline/tune = {obj_b / obj_t:.3f} (target >= 1); baseline "
        + ("confirmed" if ok else "NOT confirmed")
        + " stable with the margin"
    )
    if hit is not None:
        print(
            f"Nelder-Mead reached tune's objective (0.1 %, feasible) after {hit[0]:.1f} s, "
            f"{hit[1]} evaluations: time ratio at equal objective {hit[0] / t_tune:.1f}"
        )
    else:
        print(
            f"Nelder-Mead did not reach tune's objective in {n_b} evaluations: time ratio "
            f"at equal objective > {t_base / t_tune:.1f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
