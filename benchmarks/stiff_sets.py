"""Issue 16 item 3 on three stiff virtual sets: the fit of a rig like the crash case.

The crash case of issue 16 (measured 4) had a stiffer fixed load (K_C ~ 0.18 N m/rad), a
heavier motor (J_m 3e-6 kg m^2), T_S = 2 T_C and a small sigma_2. The three sets below span
the issue's ranges around it (K_C 3-12x axis B's, one at 0.18 N m/rad; J_m 1.5-5x, one at
3e-6 kg m^2; T_S/T_C 1.5-2.5; sigma_2 0.1-0.3x axis B's); everything else is axis B's (preset
``axis-b``). Each set's logs are simulated by the virtual rig (``servoforge simulate rig``'s
simulator, default seed and noise; constant-speed runs, sine and step torques) into a
temporary folder and identified by the default NLS fit
(``identify.pipeline.run(method="nls")``). Prints per set the table parameter, truth,
estimate, SE, error, err/SE, determined, and checks the issue's targets: T_C, T_S, sigma_2
within 3 %, the other determined parameters within 10 %, all within 3 SE, and no exception
leaving the fit (a failed fit is reported, and fails the targets). Exits 1 if one fails.

Run: ``nice -n 10 python benchmarks/stiff_sets.py [--sets NAME ...]``; one fit at a time,
about 1-2 min of CPU per set.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

from servoforge.identify.manifest import load_manifest
from servoforge.identify.pipeline import run
from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
from servoforge.models.paramset import ParameterSet, load_preset

ROOT = Path(__file__).resolve().parents[1]
#: name: (K_C [N m/rad], J_m [kg m^2], T_S/T_C, sigma_2 / axis B's sigma_2)
STIFF = {
    # the crash case of issue 16: K_C 0.18 N m/rad (11.4x), J_m 3e-6 (1.8x), T_S = 2 T_C
    "stiff-crash": (0.18, 3.0e-6, 2.0, 0.2),
    # the soft end of the range in stiffness, the heavy end in inertia
    "stiff-3x-heavy": (3 * 0.01577, 5 * 1.66e-6, 1.5, 0.3),
    # mid stiffness, light motor, the largest Stribeck drop and the smallest viscous term
    "stiff-6x-light": (6 * 0.01577, 1.5 * 1.66e-6, 2.5, 0.1),
}
#: Velocity-loop gain of each set's constant-speed runs, in axis B's K_v (0.03 N m s/rad).
#: With T_S = 2.5 T_C axis B's loop does not hold 30-40 rpm (around v_s): the Stribeck drop
#: and LuGre's negative damping near v_s drive it into a limit cycle whose torque reaches
#: 210-500 % of rated (measured: 211-500 % at J_m 1.5x, 173-358 % at 2.5x), and the reader
#: refuses a saturated log. A 3x stiffer loop (as a drive tuned for this joint would be)
#: keeps every run below 100 %.
KV_SCALE = {"stiff-6x-light": 3.0}
#: The experiments (as coverage_nls.py's sets): the position-control runs of axis B's PD loop
#: saturate the drive on the heavier motors (300 % of rated on stiff-crash), and a saturated
#: log is refused by the reader, so the sets use the constant-speed runs, sine and step torques.
KINDS = ("constant_speed", "sine_torque", "step_torque")
TIGHT = {"Tc", "Ts", "sigma2"}
TIGHT_TOL = 0.03
LOOSE = 0.10
MAX_SE = 3.0


def stiff_set(name: str) -> ParameterSet:
    """Axis B with the stiffness, inertia, Stribeck ratio and viscous scale of set ``name``."""
    kc, jm, ratio, s2 = STIFF[name]
    ps = load_preset("axis-b")
    f, r = ps.friction, ps.rig
    fr = dataclasses.replace(f, Ts=ratio * f.Tc, sigma2=s2 * f.sigma2)
    return ps.replace(friction=fr, rig=dataclasses.replace(r, K_C=kc, J_m=jm))


def identify_set(
    name: str,
    ps: ParameterSet,
    out: Path,
    settings: RigSettings | None = None,
    only: tuple[str, ...] | None = KINDS,
) -> dict:
    """Simulate and fit one set; the rows and the verdict (an exception is a failed target)."""
    settings = settings or RigSettings()
    t0 = time.process_time()
    res = {"set": name, "rows": [], "fails": [], "chosen": None, "failed": None}
    try:
        man = write_rig_dataset(ps, out, settings, only=only) / "manifest.toml"
        nls = run(load_manifest(man), method="nls").nls
    except Exception as exc:  # the target: no exception leaves the fit
        res["fails"].append("exception: " + "".join(traceback.format_exception_only(exc)).strip())
        res["cpu_s"] = time.process_time() - t0
        return res
    res["cpu_s"] = time.process_time() - t0
    r = nls.result
    res["failed"] = r.failed
    res["chosen"] = r.chosen
    res["message"] = r.fit.message
    if r.failed:
        res["fails"].append("fit failed: " + r.fit.message)
    for c in nls.comparison or []:
        n, tv, e, se = c["parameter"], c["truth"], c["nls"], c["nls_se"]
        err, z, und = c["nls_relative_error"], c["nls_error_in_se"], c["undetermined"]
        res["rows"].append(dict(parameter=n, truth=tv, estimate=e, se=se, error=err, z=z, und=und))
        if und or r.failed:
            continue
        tol = TIGHT_TOL if n in TIGHT else LOOSE
        if err is not None and abs(err) > tol:
            res["fails"].append(f"{n} error {100 * err:+.2f} % beyond {100 * tol:g} %")
        if z is not None and abs(z) > MAX_SE:
            res["fails"].append(f"{n} at {z:+.1f} SE")
    return res


def print_set(o: dict) -> None:
    """The set's table (markdown)."""
    kc, jm, ratio, s2 = STIFF.get(o["set"], (None,) * 4)
    print(
        f"\n### {o['set']}: K_C {kc:.4g} N m/rad, J_m {jm:.3g} kg m^2, T_S/T_C {ratio:g}, "
        f"sigma_2 {s2:g}x axis B's (sigma0 law {o['chosen']}; CPU {o['cpu_s']:.0f} s)"
    )
    if "message" in o:
        print(f"solver: {o['message']}")
    print("\n| parameter | truth | estimate | SE | error | err/SE | determined |")
    print("|---|---|---|---|---|---|---|")
    for r in o["rows"]:
        se = "-" if r["se"] is None else f"{r['se']:.3g}"
        err = "-" if r["error"] is None else f"{100 * r['error']:+.3f} %"
        z = "-" if r["z"] is None else f"{r['z']:+.2f}"
        det = "yes" if not r["und"] else f"no ({r['und']})"
        tv = "-" if r["truth"] is None else f"{r['truth']:.6g}"
        print(f"| {r['parameter']} | {tv} | {r['estimate']:.6g} | {se} | {err} | {z} | {det} |")
    print("targets: " + ("met" if not o["fails"] else "FAILED: " + "; ".join(o["fails"])))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", nargs="*", default=list(STIFF), choices=list(STIFF))
    a = ap.parse_args(argv)
    head = subprocess.run(
        ["git", "-C", str(ROOT), "log", "-1", "--format=%h %cd", "--date=iso"],
        capture_output=True,
        text=True,
        check=False,
    ).stdout.strip()
    print(f"benchmarks/stiff_sets.py, run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"commit {head or '(not a git checkout)'}")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.sets:
            base = RigSettings()
            st = dataclasses.replace(base, kv=base.kv * KV_SCALE.get(name, 1.0))
            o = identify_set(name, stiff_set(name), Path(tmp) / name, st)
            print_set(o)
            sys.stdout.flush()
            results.append(o)
    bad = [o["set"] for o in results if o["fails"]]
    print("\nall targets met" if not bad else f"\ntargets failed on: {', '.join(bad)}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
