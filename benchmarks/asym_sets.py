"""Issue 16 item 2 on the virtual sets: the direction-model selection and the per-direction +
offset fit, each set's estimates against its truth, in one run.

For each parameter file of ``examples/virtual-sets/`` the logs are simulated by
``servoforge simulate rig`` (into a temporary folder, a few seconds each), then identified by
the default NLS fit (``identify.pipeline.run(method="nls")``: the sigma_0 law and the
direction model {symmetric, per-direction} x {offset, none} selected by BIC); the bundled
symmetric axis-B set (``examples/axis-b-virtual``) is identified the same way and must keep
the symmetric model. Prints per set the chosen model with its BIC margin and the table
parameter, truth, estimate, SE, error, err/SE; checks the issue's targets (T_C+-, T_S+-,
sigma_2+- within 3 %, the other parameters within 10 %, the offsets within 10 %, all within 3
SE; parameters flagged undetermined are listed, not checked) and exits 1 if one fails.
A candidate marked "extra not resolved" lowered BIC but its extra quantities (offsets,
X_neg - X) are within the covariance with the fitted sines' input error
(:func:`servoforge.identify.nls.direction.resolved`), so it was not eligible.

Run: ``nice -n 10 python benchmarks/asym_sets.py [--sets NAME ...] [--json FILE]``; one fit at
a time, about 1-2 min of CPU per set.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from servoforge.identify.manifest import load_manifest
from servoforge.identify.pipeline import run
from servoforge.identify.virtual_rig import RigSettings, write_rig_dataset
from servoforge.models.jsonio import write_json
from servoforge.models.paramset import load_parameter_file

ROOT = Path(__file__).resolve().parents[1]
SETS = ROOT / "examples" / "virtual-sets"
AXIS_B = ROOT / "examples" / "axis-b-virtual"
NAMES = ("asym20-offset10", "asym10-offset20", "asym30-offset5", "offset15-gravity")
#: Relative-error targets (issue 16 item 2): these within 3 %, the others within 10 %.
TIGHT = {"Tc", "Ts", "sigma2", "Tc_neg", "Ts_neg", "sigma2_neg"}
LOOSE = 0.10
TIGHT_TOL = 0.03
MAX_SE = 3.0


def _simulate(name: str, out: Path) -> Path:
    # what `servoforge simulate rig --params SET --out DIR` does (default seed and noise)
    write_rig_dataset(load_parameter_file(SETS / f"{name}.toml"), out, RigSettings())
    return out / "manifest.toml"


def identify_set(name: str, manifest_path: Path, expect: str | None) -> dict:
    """Fit one set, compare with its truth; the row dicts and the verdict."""
    t0 = time.process_time()
    res = run(load_manifest(manifest_path), method="nls")
    cpu = time.process_time() - t0
    nls = res.nls
    r = nls.result
    out = {"set": name, "cpu_s": cpu, "failed": r.failed, "rows": [], "fails": []}
    d = r.direction or {}
    out["chosen"] = d.get("chosen")
    out["margin"] = d.get("margin")
    out["candidates"] = {k: v["delta_bic"] for k, v in d.get("candidates", {}).items()}
    out["unresolved"] = [
        # a failed base (not ranked) has None: not judged, not "unresolved"
        k
        for k, v in d.get("candidates", {}).items()
        if v.get("extra_parameters_resolved", True) is False
    ]
    if expect is not None and out["chosen"] != expect:
        out["fails"].append(f"chose {out['chosen']}, expected {expect}")
    if r.failed:
        out["fails"].append("fit failed: " + r.fit.message)
        return out
    for c in nls.comparison or []:
        n, tv, e, se = c["parameter"], c["truth"], c["nls"], c["nls_se"]
        err = c["nls_relative_error"]
        z = c["nls_error_in_se"]
        und = c["undetermined"]
        row = dict(parameter=n, truth=tv, estimate=e, se=se, error=err, err_se=z, undetermined=und)
        out["rows"].append(row)
        if und:
            continue
        tol = TIGHT_TOL if n.split("@")[0] in TIGHT else LOOSE
        if err is not None and abs(err) > tol:
            out["fails"].append(f"{n} error {100 * err:+.2f} % beyond {100 * tol:g} %")
        if z is not None and abs(z) > MAX_SE:
            out["fails"].append(f"{n} at {z:+.1f} SE")
    return out


def print_set(o: dict) -> None:
    """The set's table (markdown)."""
    marg = "-" if o["margin"] is None else f"{o['margin']:.1f}"
    cpu = f"CPU {o['cpu_s']:.0f} s"
    print(f"\n### {o['set']}: chosen {o['chosen']} (dBIC to the next {marg}; {cpu})")
    if o["candidates"]:
        dl = ", ".join(
            f"{k} {v:+.1f}" + (" (extra not resolved)" if k in o["unresolved"] else "")
            for k, v in o["candidates"].items()
        )
        print("dBIC per candidate: " + dl)
    print("\n| parameter | truth | estimate | SE | error | err/SE | chosen model |")
    print("|---|---|---|---|---|---|---|")
    for r in o["rows"]:
        se = "-" if r["se"] is None else f"{r['se']:.3g}"
        err = "-" if r["error"] is None else f"{100 * r['error']:+.3f} %"
        z = "-" if r["err_se"] is None else f"{r['err_se']:+.2f}"
        flag = f" (undetermined: {r['undetermined']})" if r["undetermined"] else ""
        print(
            f"| {r['parameter']}{flag} | {r['truth']:.6g} | {r['estimate']:.6g} | {se} | {err} "
            f"| {z} | {o['chosen']} |"
        )
    print("targets: " + ("met" if not o["fails"] else "FAILED: " + "; ".join(o["fails"])))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", nargs="*", default=[*NAMES, "axis-b-virtual"])
    ap.add_argument("--json", type=Path, help="write the results here")
    a = ap.parse_args(argv)
    head = subprocess.run(
        ["git", "-C", str(ROOT), "log", "-1", "--format=%h %cd", "--date=iso"],
        capture_output=True,
        text=True,
        check=False,
    ).stdout.strip()
    print(f"benchmarks/asym_sets.py, run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"commit {head or '(not a git checkout)'}")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.sets:
            if name == "axis-b-virtual":
                o = identify_set(name, AXIS_B / "manifest.toml", expect="symmetric")
            else:
                o = identify_set(name, _simulate(name, Path(tmp) / name), expect=None)
            print_set(o)
            sys.stdout.flush()
            results.append(o)
    if a.json:
        write_json(a.json, results)
    bad = [o["set"] for o in results if o["fails"]]
    print("\nall targets met" if not bad else f"\ntargets failed on: {', '.join(bad)}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
