"""``servoforge tune``'s NLP (IPOPT, exact derivatives) against a derivative-free baseline.

Both minimize the same objective, the torque-noise std from encoder quantization (L + U,
discrete Lyapunov equation of the sampled loop, plus the NLP's FF-frequency term), over the
same six frequencies and bounds, on the problem ``servoforge tune`` solves by default
(thesis-2link, ``--pd-rate ff-copy``), in the same run:

* **tune**: :func:`servoforge.design.mfc.tuning.tune` (IPOPT via CasADi, Lyapunov certificates
  at vertices added until the eigenvalue confirmation passes);
* **baseline**: ``scipy.optimize.minimize(method="Nelder-Mead")`` in ``log f`` from tune's
  starts in turn, with the constraints as a quadratic penalty: the decay rate by
  eigenvalues on the 13 x 13 grid and the 16 per-link vertices, the disturbance, tip,
  torque and full-loop tracking (final error, tip) bounds from the same linear
  simulations. A point counts as reaching tune's objective when it is feasible, its noise
  is within 0.1 % of tune's and it passes tune's own confirmation (eigenvalues on the fine
  grid and the vertices); the search stops there.

Prints time, objective and worst decay of each and the time ratio at equal objective
(target: tune >= 10x faster at an equal or better objective). tune's time includes its
set-up (the problem's Functions and the FF-model signals); the baseline's does not (it
reuses the problem built after tune). ``--smoke`` (CI): tiny budgets, checks that both
paths run and print. Run: ``python benchmarks/bench_tune.py``.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from servoforge.design.mfc import tuning as mt
from servoforge.models.errors import ParameterError
from servoforge.models.paramset import load_preset


class _Reached(Exception):
    """Raised inside the baseline's cost once tune's objective is reached (stops it)."""


def baseline(
    pb: mt.TuneProblem, starts, maxfev: int, target: float | None = None
) -> tuple[np.ndarray, float, int, tuple[float, int] | None]:
    """Nelder-Mead on the penalized problem from each of ``starts`` in turn (tune's own).

    The objective is the NLP's (noise L + U over the default's, plus the FF-frequency
    term), the penalty covers every NLP bound. Returns ``(f, noise, evaluations, hit)``;
    ``hit`` is ``(seconds, evaluations)`` at the first point that is feasible (no penalty),
    has a noise within 0.1 % of ``target`` and passes tune's own confirmation (eigenvalues
    on the fine grid and the 16 vertices, the margin within tune's 2 % tolerance); the
    search stops there. None if never reached (or no target).
    """
    o = pb.opts
    pts = mt.grid_points(o.lim, 13) + mt.link_vertices(o.lim)
    conf = mt.confirmation_points(o)
    u = ca.SX.sym("u", 2)
    dev, T = mt.move_response(pb.d, 2 * math.pi * u, pb.mc)
    mv = ca.Function("mv", [u], [dev, T])
    bnd = mt._dist_bounds(pb)
    lo, hi = np.log(o.f_lo), np.log(o.f_hi)
    n_eval = [0]
    hit: list = [None]
    best: list = [None, math.inf]
    t_start = time.perf_counter()

    def cost(x, trk, mi):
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
        if pen == 0 and noise < best[1]:
            best[0], best[1] = f, noise
        if hit[0] is None and target is not None and pen == 0 and noise <= 1.001 * target:
            # tune's confirmation: the fine grid and the vertices by eigenvalues
            if mt.scan_decay(pb.models, f[2:], conf).min() >= o.margin * 0.98:
                hit[0] = (time.perf_counter() - t_start, n_eval[0])
                best[0], best[1] = f, noise
                raise _Reached
        J = noise / float(np.dot(o.weights, pb.default_noise))
        J += o.ff_weight * float(np.sum((x[:2] - np.log(pb.default_f[:2])) ** 2))
        return J + 1e3 * pen

    for st in starts:
        f0 = np.clip(np.asarray(st, float), o.f_lo, o.f_hi)
        # the full loop on the SIL's move, the same first-order FF model as the NLP's solves
        mi = pb.move_inputs(f0[:2])
        trk = mt.TrackingResponse(pb.tloop, mi)
        try:
            minimize(
                cost,
                np.log(f0),
                args=(trk, mi),
                method="Nelder-Mead",
                options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-9, "adaptive": True},
            )
        except _Reached:
            break
    f = best[0] if best[0] is not None else np.asarray(starts[0], float)
    return f, float(np.dot(o.weights, mt.noise_std(pb.models, f[2:], pb.Q))), n_eval[0], hit[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny budgets (CI)")
    ap.add_argument(
        "--maxfev", type=int, default=1500, help="Nelder-Mead evaluations per start (default 1500)"
    )
    args = ap.parse_args(argv)
    # the problem servoforge tune solves by default (--pd-rate ff-copy)
    ps0 = load_preset("thesis-2link")
    ps = ps0.replace(gains=replace(ps0.gains, pd_rate_copy=1.0))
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
        f_b, obj_b, n_b, _ = baseline(pb, opts.starts, args.maxfev)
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
        pb, opts.starts, 10 if args.smoke else args.maxfev, target=obj_t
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
            f"Nelder-Mead reached tune's objective (0.1 %, feasible, confirmed on the fine "
            f"grid) after {hit[0]:.1f} s, "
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
