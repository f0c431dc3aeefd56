"""NLS accuracy on virtual parameter sets that differ from axis B (a script, not a test).

    python benchmarks/coverage_nls.py --extra-sets [--quick]

Four sets, each simulated by the virtual rig (CVODES, rounding and noise) with its experiment
amplitudes in % of its own rated torque and identified by ``run_nls``:

- ``motor-50x``: 50x the inertia, torques, damping, stiffness (and loop gains) of axis B;
- ``stribeck-2x``: T_S = 2 T_C;
- ``k2-zero``: constant sigma_0 = k1 + k2 of axis B (k2 = 0; the selection must keep it);
- ``sensor-4096``: 4,096 counts/rev, step logs at 1 kHz, torque noise 2 % of T_C.

For each parameter it prints the truth, the estimate, its error in % and in standard errors,
and the undetermined flag. The bounds of the issue (T_C, T_S, sigma_2 within 3 %, v_s,
sigma_1, k1, k2, k3 within 10 %, and within 3 SE) apply to every parameter the report
declares determined. The 20-realization coverage study of the issue is not implemented here
yet (the virtual rig has no process noise or random encoder offset).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from servoforge.identify.manifest import load_manifest
from servoforge.identify.nls_report import run_nls
from servoforge.identify.report import run_procedure
from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
from servoforge.models.paramset import load_preset

KINDS = ("constant_speed", "sine_torque", "step_torque")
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
        # sine amplitudes below 10 % move the motor by less than one count at 4,096
        # counts/rev; the log reader refuses such a log as a constant signal
        dataclasses.replace(
            base,
            torque_noise=noise,
            step_dt=1e-3,
            amplitudes_pct=tuple(a for a in base.amplitudes_pct if a >= 10),
        ),
    )


def _truth(fr, name):
    if name == "sigma0":
        return fr.sigma0 if not fr.deflection_dependent else None
    return getattr(fr, name, None)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--extra-sets", action="store_true", help="run the four parameter sets")
    ap.add_argument("--quick", action="store_true", help="reduced experiment set")
    ap.add_argument("--only", help="run only the set of this name")
    args = ap.parse_args()
    if not args.extra_sets:
        ap.error("only --extra-sets is implemented")
    for name, ps, settings in _sets():
        if args.only and name != args.only:
            continue
        if args.quick:
            settings = dataclasses.replace(
                settings, speeds_rpm=(5, 15, 30, 50, 100, 300), step_pct=(10.0,)
            )
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            # at 4,096 counts the torque steps move the motor by about one count and the
            # procedure refuses them (below two counts): that set fits without steps, with
            # sigma_1 started from [fit] start
            kinds = KINDS[:2] if name == "sensor-4096" else KINDS
            out = write_rig_dataset(ps, Path(tmp) / name, settings, only=kinds)
            man = load_manifest(out / "manifest.toml")
            if name == "sensor-4096":
                fit = dataclasses.replace(man.fit, start={"sigma1": 0.05})
                man = dataclasses.replace(man, fit=fit)
            run = run_nls(man, run_procedure(man), [])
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
