"""Check rows of the n-joint chain model.

The thesis arm read as a robot file (URDF and standard-DH table) gives the M, C, C qdot and G
of the 2-link model of Sec. 3.2.1.
"""

from __future__ import annotations

import numpy as np

from ..models import arm, chain
from ..models.paramset import load_preset
from ..models.robot import bundled_robot_path, load_robot
from . import Row, compare, register

_SEED = 20261218
_N_STATES = 50


def _largest_rel_error(robot, p_arm: np.ndarray) -> float:
    """Largest error of M, C, C dq, G over seeded random states, relative to each's size."""
    fa, fc = arm.arm_functions(), chain.chain_functions(robot)
    rng = np.random.default_rng(_SEED)
    worst = 0.0
    for _ in range(_N_STATES):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5.0, 5.0, 2)
        for key, args in (("M", (q,)), ("C", (q, dq)), ("Cdq", (q, dq)), ("G", (q,))):
            ref = np.array(fa[key](*args, p_arm), float).ravel()
            val = np.array(fc[key](*args), float).ravel()
            worst = max(worst, float(np.max(np.abs(val - ref)) / np.max(np.abs(ref))))
    return worst


@register("robot.thesis-urdf-vs-arm", "robot.thesis-dh-vs-arm")
def _thesis_robot_file() -> list[Row]:
    p = arm.arm_vector(load_preset("thesis-2link").arm)
    rows = []
    for rid, name, what in (
        ("robot.thesis-urdf-vs-arm", "thesis-2link", "URDF"),
        ("robot.thesis-dh-vs-arm", "thesis-2link-dh", "standard-DH table"),
    ):
        robot = load_robot(bundled_robot_path(name))
        err = _largest_rel_error(robot, p)
        rows.append(
            compare(
                rid,
                "Sec. 3.2.1, Eq. 3.23",
                f"the thesis arm as a robot file ({what}) has the 2-link model's M, C, C qdot, G",
                expected=0.0,
                value=err,
                rtol=0.0,
                atol=1e-12,
                detail=f"n-joint chain (models/chain.py) from {name}.toml vs models/arm.py at "
                f"{_N_STATES} seeded random states; largest error relative to the largest entry "
                "(rounding only)",
            )
        )
    return rows
