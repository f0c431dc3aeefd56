"""NLS coverage study and accuracy on other parameter sets (a script, not a test).

    python benchmarks/coverage_nls.py --coverage [-n 20] [--quick] [--jobs 2]
    python benchmarks/coverage_nls.py --extra-sets [--quick]
    python benchmarks/coverage_nls.py --coverage --asym-sets asym20-offset10 [-n 20]
    python benchmarks/coverage_nls.py --coverage --stiff-sets stiff-crash [-n 20]

``--coverage``: ``n`` seeded realizations of the bundled axis-B experiment set without its two
position-control runs (constant-speed runs, sine and step torques, as the extra sets and the
check rows; the procedure's T_C, T_S, sigma_2, v_s then come from its constant-speed map,
not from the break-away reading), each with its own torque
measurement noise, its own encoder offset per log (random sub-count phase; random integer
offset on the free link) and process noise on the applied torque (0.1 % of rated, RMS; see
:mod:`servoforge.identify.virtual_rig`), identified by the procedure and the NLS
(:func:`~servoforge.identify.pipeline.run`, method ``nls``). For each parameter it prints how
many of the NLS's 95 % intervals cover the truth (target: at least 16 of 20), the mean |error| of
the NLS and of the procedure, the mean |error| in NLS standard errors and the signed mean
error in standard errors (a same-sign bias beyond 1 SE on average is a miscalibrated interval,
issue 16 item 5).

``--asym-sets NAME ...``: the same study on parameter files of ``examples/virtual-sets/``
(per-direction friction and an offset; the rows then include the ``*_neg`` parameters and the
offset of each rig, ``offset@fixed``, ``offset@free``), one table per set.

``--stiff-sets NAME ...``: the same study on the stiff sets of ``benchmarks/stiff_sets.py``
(:func:`stiff_set`, with that script's velocity-loop scale for the set).

Four sets, each simulated by the virtual rig (CVODES, rounding and noise) with its experiment
amplitudes in % of its own rated torque and identified by the pipeline's NLS:

- ``motor-50x``: 50x the inertia, torques, damping, stiffness (and loop gains) of axis B;
- ``stribeck-2x``: T_S = 2 T_C;
- ``k2-zero``: constant sigma_0 = k1 + k2 of axis B (k2 = 0; the selection must keep it);
- ``sensor-4096``: 4,096 counts/rev, step logs at 1 kHz, torque noise 2 % of T_C.

For each parameter it prints the truth, the estimate, its error in % and in standard errors,
and the undetermined flag. The bounds of the issue (T_C, T_S, sigma_2 within 3 %, v_s,
sigma_1, k1, k2, k3 within 10 %, and within 3 SE) apply to every parameter the report
declares determined.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from servoforge.identify import pipeline
from servoforge.identify.manifest import load_manifest
from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
from servoforge.models.jsonio import write_json
from servoforge.models.paramset import ParameterSet, load_parameter_file, load_preset

KINDS = ("constant_speed", "sine_torque", "step_torque")
VIRTUAL_SETS = Path(__file__).resolve().parents[1] / "examples" / "virtual-sets"
BOUNDS = {"Tc": 0.03, "Ts": 0.03, "sigma2": 0.03}


def _sets():
    ps = load_preset("axis-b")
    f, r = ps.friction, ps.rig
    s = 50.0
    big_f = dataclasses.replace(
        f,
        Tc=f.Tc * s,
        Ts=f.Ts * s,
        sigma2=f.sigma2 * s,
        sigma1=f.sigma1 * s,
        k1=f.k1 * s,
        k2=f.k2 * s,
    )
    big_r = dataclasses.replace(r, J_m=r.J_m * s, K_C=r.K_C * s, rated_torque=r.rated_torque * s)
    base = RigSettings()
    big_set = dataclasses.replace(base, kv=base.kv * s, kp=base.kp * s, kd=base.kd * s)
    yield "motor-50x", ps.replace(friction=big_f, rig=big_r), big_set
    yield "stribeck-2x", ps.replace(friction=dataclasses.replace(f, Ts=2 * f.Tc)), base
    const = dataclasses.replace(f, k1=None, k2=None, k3=None, sigma0=f.k1 + f.k2)
    yield "k2-zero", ps.replace(friction=const), base
    enc = dataclasses.replace(r, counts_per_rev=4096.0)
    noise = 0.02 * f.Tc / r.rated_torque
    yield (
        "sensor-4096",
        ps.replace(rig=enc),
        # the 2-8 % sines and the torque steps move the motor by about one count at 4,096
        # counts/rev: the procedure skips them with a warning, the NLS fits what the reader
        # accepts (a log constant in position is skipped by the reader)
        dataclasses.replace(base, torque_noise=noise, step_dt=1e-3),
    )


#: Process noise of the coverage study's realizations (fraction of rated torque, RMS).
PROCESS_NOISE = 0.001


def realization_settings(k: int, base: RigSettings | None = None) -> RigSettings:
    """Settings of realization ``k``: own seed, random encoder offsets, process noise."""
    base = base or RigSettings()
    return dataclasses.replace(
        base, seed=base.seed + 1000 * (k + 1), random_offset=True, process_noise=PROCESS_NOISE
    )


def run_realization(
    k: int,
    base: RigSettings | None = None,
    kinds=KINDS,
    sigma0: str | None = None,
    params: ParameterSet | None = None,
) -> dict:
    """Simulate and identify realization ``k``; return truth, NLS and procedure values.

    ``sigma0`` overrides the manifest's ``[fit] sigma0`` (e.g. ``"z"``: no selection, faster);
    ``params`` is the truth simulated (default: preset ``axis-b``).

    Returns
    -------
    dict
        ``rows``: per parameter ``truth``, ``nls``, ``se``, ``interval``, ``undetermined``,
        ``procedure``; ``chosen`` (sigma_0 law), ``status``, ``first_counts`` (first logged
        count of every log, to show that realizations differ), ``seconds``.
    """
    t0 = time.perf_counter()
    ps = params if params is not None else load_preset("axis-b")
    settings = realization_settings(k, base)
    with tempfile.TemporaryDirectory() as tmp:
        out = write_rig_dataset(ps, Path(tmp) / f"r{k}", settings, only=kinds)
        man = load_manifest(out / "manifest.toml")
        if sigma0 is not None:
            man = dataclasses.replace(man, fit=dataclasses.replace(man.fit, sigma0=sigma0))
        ident = pipeline.run(man, "nls")
        first = [
            round(float(lg["position"][0]) / (2 * math.pi / lg.entry.rig.counts_per_rev))
            for lg in ident.procedure.logs
        ]
        run = ident.nls
    rows = {
        c["parameter"]: {
            "truth": c["truth"],
            "nls": c["nls"],
            "se": c["nls_se"],
            "interval": c["nls_interval"],
            "undetermined": c["undetermined"],
            "procedure": c["procedure"],
        }
        for c in run.comparison
    }
    direction = (run.result.direction or {}).get("chosen")
    return {
        "rows": rows,
        "chosen": run.result.chosen,
        "direction": direction,
        "status": run.result.fit.message,
        "failed": run.failed,
        "first_counts": first,
        "seconds": time.perf_counter() - t0,
    }


def coverage_table(results: list[dict]) -> list[str]:
    """The coverage table: per parameter, intervals covering the truth and mean |errors|.

    A failed fit's interval counts as not covering, and its err/SE (the SE of a solve that
    stopped on a singular Jacobian, 1e-13 and less) is left out of the err/SE means.
    """
    names = list(dict.fromkeys(n for r in results for n in r["rows"]))
    n = len(results)
    out = [
        f"{'param':8s} {'truth':>11s} {'covered':>8s} {'mean|err| NLS':>14s} "
        f"{'mean|err| proc':>15s} {'NLS<=proc':>9s} {'mean|err|/SE':>12s} "
        f"{'mean err/SE':>11s} {'undet':>5s}"
    ]
    for nm in names:
        rs = [r["rows"][nm] for r in results if nm in r["rows"]]
        good = [r["rows"][nm] for r in results if nm in r["rows"] and not r["failed"]]
        tv = rs[0]["truth"]
        cov = sum(1 for x in good if x["interval"] and x["interval"][0] <= tv <= x["interval"][1])
        # a zero truth (an offset the set does not have, fitted where the selection kept
        # one) has no relative error: its coverage and err/SE still count
        rel = abs(tv) if tv else float("nan")
        en = np.mean([abs(x["nls"] - tv) / rel for x in rs])
        pv = [abs(x["procedure"] - tv) / rel for x in rs if x["procedure"] is not None]
        ep = np.mean(pv) if pv else float("nan")
        zsigned = [(x["nls"] - tv) / x["se"] for x in good if x["se"]]
        zs = [abs(z) for z in zsigned]
        und = sum(1 for x in rs if x["undetermined"])
        better = "-" if not pv else ("yes" if en <= ep else "NO")
        out.append(
            f"{nm:8s} {tv:11.5g} {cov:>4d}/{len(rs):<3d} {100 * en:13.2f}% "
            f"{(100 * ep if pv else float('nan')):14.2f}% {better:>9s} "
            f"{np.mean(zs) if zs else float('nan'):12.2f} "
            f"{np.mean(zsigned) if zsigned else float('nan'):+11.2f} {und:>5d}"
        )
    laws = [r["chosen"] for r in results]
    out.append(
        f"{n} realizations; sigma0 law chosen: "
        + ", ".join(f"{law} {laws.count(law)}" for law in dict.fromkeys(laws))
        + f"; failed fits: {sum(r['failed'] for r in results)}"
    )
    dirs = [r.get("direction") for r in results]
    if any(dirs):
        out[-1] += "; direction model chosen: " + ", ".join(
            f"{d} {dirs.count(d)}" for d in dict.fromkeys(dirs)
        )
    return out


def _coverage_study(
    label: str, ps, base: RigSettings, n: int, jobs: int, json_path: Path | None = None
) -> None:
    """Run and print one coverage study (each realization's line as it ends); with
    ``json_path``, the realizations so far are rewritten there after each one (a study
    stopped early keeps what it measured: ``coverage_table`` of that list)."""
    t0 = time.perf_counter()
    print(f"== coverage on {label}: {n} realizations", flush=True)

    def line(k, r):
        print(
            f"realization {k}: {r['status']}, law {r['chosen']}, direction {r['direction']}, "
            f"{r['seconds']:.0f} s, first counts {r['first_counts'][:3]}...",
            flush=True,
        )

    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(jobs) as ex:
            futs = [ex.submit(run_realization, k, base, KINDS, None, ps) for k in range(n)]
            results = [f.result() for f in futs]
        for k, r in enumerate(results):
            line(k, r)
    else:
        results = []
        for k in range(n):
            results.append(run_realization(k, base, params=ps))
            line(k, results[-1])
            if json_path is not None:
                write_json(json_path, {"set": label, "realizations": results})
    print("\n".join(coverage_table(results)))
    print(f"wall time {time.perf_counter() - t0:.0f} s", flush=True)


def _stiff(name: str, base: RigSettings) -> tuple[ParameterSet, RigSettings]:
    """A stiff set of ``benchmarks/stiff_sets.py`` and its rig settings (velocity-loop scale)."""
    import importlib.util

    path = Path(__file__).with_name("stiff_sets.py")
    spec = importlib.util.spec_from_file_location("stiff_sets", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if name not in mod.STIFF:
        raise SystemExit(f"unknown stiff set {name!r}: one of {', '.join(mod.STIFF)}")
    kv = mod.KV_SCALE.get(name, 1.0)
    return mod.stiff_set(name), dataclasses.replace(base, kv=base.kv * kv)


def _truth(fr, name):
    if name == "sigma0":
        return fr.sigma0 if not fr.deflection_dependent else None
    return getattr(fr, name, None)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--extra-sets", action="store_true", help="run the four parameter sets")
    ap.add_argument("--coverage", action="store_true", help="run the coverage study")
    ap.add_argument("-n", type=int, default=20, help="realizations of the coverage study")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (coverage study)")
    ap.add_argument("--quick", action="store_true", help="reduced experiment set")
    ap.add_argument("--only", help="run only the set of this name")
    ap.add_argument(
        "--json", type=Path, help="coverage study: write STEM-SET.json after each realization"
    )
    ap.add_argument(
        "--asym-sets",
        nargs="+",
        metavar="NAME",
        help="with --coverage: run the study on these files of examples/virtual-sets/",
    )
    ap.add_argument(
        "--stiff-sets",
        nargs="+",
        metavar="NAME",
        help="with --coverage: run the study on these sets of benchmarks/stiff_sets.py",
    )
    args = ap.parse_args()
    args.coverage = args.coverage or bool(args.asym_sets) or bool(args.stiff_sets)
    if not (args.extra_sets or args.coverage):
        ap.error("give --coverage or --extra-sets")
    if args.coverage:
        base = RigSettings()
        if args.quick:
            base = dataclasses.replace(
                base, speeds_rpm=(5, 15, 30, 50, 100, 300), amplitudes_pct=(2, 5, 10, 15, 20, 27)
            )
        studies = [("axis-b", None, base)]
        if args.asym_sets or args.stiff_sets:
            files = [VIRTUAL_SETS / f"{nm}.toml" for nm in args.asym_sets or ()]
            studies = [(f.stem, load_parameter_file(f), base) for f in files]
            studies += [(nm, *_stiff(nm, base)) for nm in args.stiff_sets or ()]
        for label, ps, settings in studies:
            js = args.json and args.json.with_name(f"{args.json.stem}-{label}.json")
            _coverage_study(label, ps, settings, args.n, args.jobs, js)
        if not args.extra_sets:
            return 0
    for name, ps, settings in _sets():
        if args.only and name != args.only:
            continue
        if args.quick:
            settings = dataclasses.replace(
                settings, speeds_rpm=(5, 15, 30, 50, 100, 300), step_pct=(10.0,)
            )
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            out = write_rig_dataset(ps, Path(tmp) / name, settings, only=KINDS)
            man = load_manifest(out / "manifest.toml")
            run = pipeline.run(man, "nls").nls
        res = run.result
        f = res.fit
        print(
            f"== {name}: chosen sigma0 law {res.chosen}, "
            f"delta BIC {res.selection['delta_bic']:.1f}, solver {f.message}, "
            f"{time.perf_counter() - t0:.0f} s"
        )
        for n in f.names:
            tv = _truth(ps.friction, n)
            e, se = f.estimate[n], f.se.get(n)
            und = f.undetermined.get(n)
            if tv is None or tv == 0:
                print(f"  {n:8s} {e:11.5g}  (no truth)  {'UNDETERMINED ' + und if und else ''}")
                continue
            err = (e - tv) / tv
            zs = (e - tv) / se if se else float("nan")
            tol = BOUNDS.get(n, 0.10)
            ok = und is not None or (abs(err) <= tol and abs(zs) <= 3)
            print(
                f"  {n:8s} truth {tv:11.5g} est {e:11.5g} err {100 * err:+7.2f} % "
                f"{zs:+6.1f} SE  {'ok' if ok else 'OUT'}"
                + (f"  UNDETERMINED ({und})" if und else "")
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
