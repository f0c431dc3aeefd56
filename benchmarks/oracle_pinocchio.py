"""Regenerate ``benchmarks/oracle_pinocchio.json``: M, C(q, qdot) qdot and G of the shipped robot
files by Pinocchio, the independent rigid-body oracle of ``tests/test_chain_oracle.py``.

Pinocchio (the ``pin`` wheel, ~480 MB installed with its C++ libraries) is too heavy for CI,
so it is the optional extra ``oracle`` and its answers are stored. Pinocchio reads the URDFs
itself (urdfdom, not yourdfpy), merges the fixed joints itself and computes M by CRBA and the
bias forces by RNEA, so nothing of servoforge's chain code or URDF reading is shared: only
the robot files' ``urdf`` path and ``gravity`` are read here, with ``tomllib``.

Run (in an environment with ``pip install -e '.[oracle]'``)::

    python benchmarks/oracle_pinocchio.py            # writes benchmarks/oracle_pinocchio.json
    python benchmarks/oracle_pinocchio.py --check    # compare the stored table, write nothing
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "benchmarks" / "oracle_pinocchio.json"
ROBOTS = ("thesis-2link", "ur5", "panda")
SEED = 20261218
N_STATES = 20


def _states(n: int, rng: np.random.Generator):
    q = rng.uniform(-np.pi, np.pi, n)
    dq = rng.uniform(-3.0, 3.0, n)
    return q, dq


def compute() -> dict:
    """Pinocchio's M, C qdot, G at seeded random states of every robot in :data:`ROBOTS`."""
    import pinocchio as pin

    rng = np.random.default_rng(SEED)
    out = {
        "provenance": {
            "generator": "benchmarks/oracle_pinocchio.py",
            "library": f"pinocchio {pin.__version__} (pip package 'pin')",
            "method": "M: pinocchio.crba (upper triangle mirrored); G: "
            "computeGeneralizedGravity; C qdot: nonLinearEffects - G",
            "seed": SEED,
            "states_per_robot": N_STATES,
            "q_range_rad": [-np.pi, np.pi],
            "dq_range_rad_s": [-3.0, 3.0],
            "date": dt.date.today().isoformat(),
        },
        "robots": {},
    }
    for name in ROBOTS:
        rfile = ROOT / "examples" / "robots" / f"{name}.toml"
        spec = tomllib.loads(rfile.read_text(encoding="utf-8"))["robot"]
        urdf = rfile.parent / spec["urdf"]
        model = pin.buildModelFromUrdf(str(urdf))
        model.gravity.linear = np.array(spec["gravity"], dtype=float)
        data = model.createData()
        names = [model.names[i] for i in range(1, model.njoints)]
        rows = []
        for _ in range(N_STATES):
            q, dq = _states(model.nq, rng)
            M = pin.crba(model, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            G = pin.computeGeneralizedGravity(model, data, q).copy()
            h = pin.nonLinearEffects(model, data, q, dq).copy()
            rows.append(
                {
                    "q": q.tolist(),
                    "dq": dq.tolist(),
                    "M": M.tolist(),
                    "Cdq": (h - G).tolist(),
                    "G": G.tolist(),
                }
            )
        out["robots"][name] = {
            "robot_file": f"examples/robots/{name}.toml",
            "urdf": str(urdf.relative_to(ROOT)),
            "urdf_sha256": hashlib.sha256(urdf.read_bytes()).hexdigest(),
            "gravity": spec["gravity"],
            "joints": names,
            "states": rows,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="compare with the stored table")
    args = ap.parse_args(argv)
    new = compute()
    if args.check:
        old = json.loads(TABLE.read_text(encoding="utf-8"))
        worst = 0.0
        for name, rob in new["robots"].items():
            for a, b in zip(rob["states"], old["robots"][name]["states"], strict=True):
                for key in ("M", "Cdq", "G"):
                    x, y = np.array(a[key]), np.array(b[key])
                    worst = max(
                        worst, float(np.max(np.abs(x - y)) / max(np.max(np.abs(y)), 1e-300))
                    )
        print(f"largest relative difference to the stored table: {worst:.3g}")
        return 0 if worst <= 1e-13 else 1
    TABLE.write_text(json.dumps(new, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {TABLE.relative_to(ROOT)}: {', '.join(new['robots'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
