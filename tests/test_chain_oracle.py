"""M, C qdot and G of the shipped robots against Pinocchio, an independent rigid-body library.

Pinocchio (optional extra ``oracle``, ~480 MB) is not installed in CI: its answers at seeded
random states are stored in ``benchmarks/oracle_pinocchio.json`` by
``benchmarks/oracle_pinocchio.py`` (provenance in the table's header). Where ``pinocchio`` is
importable the second test recomputes them live.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from servoforge.models import chain
from servoforge.models.robot import load_robot

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "benchmarks" / "oracle_pinocchio.json"


def _rel(a, b) -> float:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


def _errors(name: str, rob: dict) -> dict[str, float]:
    robot = load_robot(ROOT / rob["robot_file"])
    assert list(robot.joint_names) == rob["joints"]  # same joint order as Pinocchio's
    f = chain.chain_functions(robot)
    worst = {"M": 0.0, "Cdq": 0.0, "G": 0.0}
    for s in rob["states"]:
        q, dq = np.array(s["q"]), np.array(s["dq"])
        worst["M"] = max(worst["M"], _rel(f["M"](q), s["M"]))
        worst["Cdq"] = max(worst["Cdq"], _rel(f["Cdq"](q, dq), s["Cdq"]))
        worst["G"] = max(worst["G"], _rel(f["G"](q), s["G"]))
    return worst


TABLE_DATA = json.loads(TABLE.read_text(encoding="utf-8"))


@pytest.mark.parametrize("name", sorted(TABLE_DATA["robots"]))
def test_chain_matches_pinocchio_table(name):
    rob = TABLE_DATA["robots"][name]
    n = len(rob["joints"])
    assert name != "ur5" or n == 6
    assert name != "panda" or n == 7
    worst = _errors(name, rob)
    # The bound: 1e-12 relative (largest entry error over the largest entry). Observed
    # ~1e-15 for M and G and ~1e-14 for C qdot (Pinocchio's C qdot is nle - G, which loses
    # the digits of G where gravity dominates).
    assert max(worst.values()) <= 1e-12, worst


def test_oracle_table_catches_a_wrong_model():
    """The comparison can fail: the UR5 with its gravity along -Y instead of -Z."""
    rob = TABLE_DATA["robots"]["ur5"]
    robot = replace(load_robot(ROOT / rob["robot_file"]), gravity=np.array([0.0, -9.81, 0.0]))
    f = chain.chain_functions(robot)
    s = rob["states"][0]
    assert _rel(f["G"](np.array(s["q"])), s["G"]) > 1e-2


def test_chain_matches_pinocchio_live():
    # Pinocchio is the optional [oracle] extra (~480 MB), not part of [test]: an explicit skip,
    # not importorskip (which tests/conftest.py turns into a failure under CI=true). CI is
    # covered by the stored table above; this re-derives it where the extra is installed.
    try:
        import pinocchio as pin
    except ImportError:
        pytest.skip("pinocchio (the [oracle] extra) is not installed; the stored table covers CI")
    rng = np.random.default_rng(7)
    for name, rob in TABLE_DATA["robots"].items():
        model = pin.buildModelFromUrdf(str(ROOT / rob["urdf"]))
        model.gravity.linear = np.array(rob["gravity"], float)
        data = model.createData()
        f = chain.chain_functions(load_robot(ROOT / rob["robot_file"]))
        for _ in range(5):
            q, dq = rng.uniform(-np.pi, np.pi, model.nq), rng.uniform(-3, 3, model.nq)
            M = pin.crba(model, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            G = pin.computeGeneralizedGravity(model, data, q).copy()
            h = pin.nonLinearEffects(model, data, q, dq).copy()
            # Same bound as the stored table.
            assert _rel(f["M"](q), M) <= 1e-12, name
            assert _rel(f["G"](q), G) <= 1e-12, name
            assert _rel(f["Cdq"](q, dq), h - G) <= 1e-12, name
