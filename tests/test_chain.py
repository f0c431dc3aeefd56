"""The n-joint chain model: the thesis arm as a robot file against models/arm.py, identities
(Lagrange twin, passivity), the flexible plant against models/plant.py, energy conservation with
RK4's convergence order."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from servoforge.models import arm, chain, plant
from servoforge.models.integrate import rk4
from servoforge.models.paramset import load_preset
from servoforge.models.robot import JointSpec, load_robot, robot_from_dh

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
SEED = 20261218


def _rel(a, b) -> float:
    """Largest entry error relative to the largest entry of the reference."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.size == b.size
    a, b = a.reshape(b.shape) if a.ndim != b.ndim and b.ndim == 2 and 1 in b.shape else a, b
    a, b = a.ravel(), b.ravel()
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


def _arm_vs_chain(robot, p_arm, rng, n_states=25) -> float:
    fa, fc = arm.arm_functions(), chain.chain_functions(robot)
    worst = 0.0
    for _ in range(n_states):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5, 5, 2)
        worst = max(
            worst,
            _rel(fc["M"](q), fa["M"](q, p_arm)),
            _rel(fc["Cdq"](q, dq), fa["Cdq"](q, dq, p_arm)),
            _rel(fc["C"](q, dq), fa["C"](q, dq, p_arm)),
            _rel(fc["G"](q), fa["G"](q, p_arm)),
        )
    return worst


@pytest.mark.parametrize("name", ["thesis-2link.toml", "thesis-2link-dh.toml"])
def test_thesis_robot_file_equals_arm_model(name):
    robot = load_robot(ROBOTS / name)
    p = arm.arm_vector(load_preset("thesis-2link").arm)
    # 1e-12 relative (the bound): both are the same physics in floating point, the
    # differences are rounding (observed ~1e-15).
    assert _arm_vs_chain(robot, p, np.random.default_rng(SEED)) <= 1e-12


def _two_link_rows(a: dict, convention: str) -> list[dict]:
    def inertia(i):
        return {"ixx": 0.0, "iyy": i, "izz": i}  # a thin rod along the link (x)

    if convention == "standard":
        return [
            {"a": a["l_L"], "mass": a["m_L"], "com": (a["l_gL"] - a["l_L"], 0, 0),
             "inertia": inertia(a["I_L"])},
            {"a": a["l_U"], "mass": a["m_U"], "com": (a["l_gU"] - a["l_U"], 0, 0),
             "inertia": inertia(a["I_U"])},
        ]  # fmt: skip
    return [
        {"a": 0.0, "mass": a["m_L"], "com": (a["l_gL"], 0, 0), "inertia": inertia(a["I_L"])},
        {"a": a["l_L"], "mass": a["m_U"], "com": (a["l_gU"], 0, 0), "inertia": inertia(a["I_U"])},
    ]


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_random_two_link_dh_equals_arm_model(convention):
    """Seeded random 2-link arms with I_L, I_U > 0 (so the inertia path is exercised)."""
    rng = np.random.default_rng(SEED)
    joints = [JointSpec(name=n, J_m=1e-5, N=100, K_c=100.0) for n in ("L", "U")]
    for _ in range(5):
        l_L, l_U = rng.uniform(0.1, 1.0, 2)
        a = {"m_L": rng.uniform(0.5, 10), "m_U": rng.uniform(0.5, 10), "l_L": l_L, "l_U": l_U,
             "l_gL": rng.uniform(0, 1) * l_L, "l_gU": rng.uniform(0, 1) * l_U,
             "I_L": rng.uniform(0.01, 0.2), "I_U": rng.uniform(0.01, 0.2), "g": 9.81}  # fmt: skip
        robot = robot_from_dh(
            _two_link_rows(a, convention), joints, convention=convention, gravity=(0, -9.81, 0)
        )
        p = np.array([a[n] for n in arm.ARM_P])
        assert _arm_vs_chain(robot, p, rng, 5) <= 1e-12  # rounding only, as above


def test_arm_mutation_is_seen():
    """The comparison can fail: a link mass off by 1 % shows far above the bound."""
    robot = load_robot(ROBOTS / "thesis-2link.toml")
    p = arm.arm_vector(load_preset("thesis-2link").arm).copy()
    p[arm.ARM_P.index("m_U")] *= 1.01
    assert _arm_vs_chain(robot, p, np.random.default_rng(SEED), 3) > 1e-3


def _velocity_twin(robot, e):
    """Kinetic energy from the frames' velocities (no Jacobian assembly, no M)."""
    K = 0
    for k, lk in enumerate(robot.links):
        F = e.frames[k]
        R = F[:3, :3]
        v = ca.jtimes(e.coms[k], e.q, e.dq)
        W = ca.mtimes(ca.jtimes(R, e.q, e.dq), R.T)  # [w]x in the base frame
        w = ca.vertcat(W[2, 1], W[0, 2], W[1, 0])
        Iw = ca.mtimes([R, ca.DM(lk.body.inertia), R.T])
        K += 0.5 * lk.body.mass * ca.dot(v, v) + 0.5 * ca.dot(w, ca.mtimes(Iw, w))
    return K


@pytest.mark.parametrize("name", ["ur5.toml", "panda.toml"])
def test_lagrange_twin_and_passivity(name):
    robot = load_robot(ROBOTS / name)
    e = chain.chain_expressions(robot)
    K2 = _velocity_twin(robot, e)
    tau2, *_ = arm.lagrange(K2, e.P, e.q, e.dq, e.ddq)
    f_twin = ca.Function("twin", [e.q, e.dq, e.ddq], [tau2])
    f = chain.chain_functions(robot)
    rng = np.random.default_rng(SEED)
    n = robot.n
    for _ in range(5):
        q, dq, ddq = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n), rng.uniform(-5, 5, n)
        # Two derivations of the same inverse dynamics: rounding only (observed ~1e-15).
        assert _rel(f["tau"](q, dq, ddq), f_twin(q, dq, ddq)) <= 1e-12
        # C dq from its own formula equals the Christoffel matrix times dq.
        C = np.array(f["C"](q, dq))
        assert _rel(C @ dq, f["Cdq"](q, dq)) <= 1e-12
        S = np.array(f["Mdot"](q, dq)) - 2 * C
        # Skew-symmetry of dM/dt - 2C, relative to the size of its entries.
        assert np.max(np.abs(S + S.T)) <= 1e-12 * np.max(np.abs(S))
        M = np.array(f["M"](q))
        assert np.max(np.abs(M - M.T)) == 0.0 or _rel(M, M.T) <= 1e-15
        assert np.linalg.eigvalsh(M)[0] > 0


def test_plant_equals_two_link_plant():
    """The 4n-state plant of the thesis robot file is plant.py's 8-state plant."""
    robot = load_robot(ROBOTS / "thesis-2link.toml")
    ps = load_preset("thesis-2link")
    f_ref, args = plant.plant_function(), plant.plant_args(ps)
    f = chain.chain_plant_function(robot)
    assert chain.plant_state_names(robot) == (
        "theta_m_joint_L", "dtheta_m_joint_L", "theta_a_joint_L", "dtheta_a_joint_L",
        "theta_m_joint_U", "dtheta_m_joint_U", "theta_a_joint_U", "dtheta_a_joint_U",
    )  # fmt: skip
    rng = np.random.default_rng(SEED)
    for _ in range(10):
        x = np.concatenate(
            [[rng.uniform(-300, 300), rng.uniform(-50, 50), rng.uniform(-3, 3), rng.uniform(-3, 3)]
             for _ in range(2)]
        )  # fmt: skip
        u = rng.uniform(-2, 2, 2)
        # Same equations, different operation order: rounding only.
        assert _rel(f(x, u), f_ref(x, u, *args)) <= 1e-12
    x0, u0 = chain.chain_equilibrium(robot, (0.3, -0.4))
    x1, u1 = plant.equilibrium(ps, (0.3, -0.4))
    np.testing.assert_allclose(x0, x1, rtol=1e-12, atol=0)  # same closed form, rounding only
    np.testing.assert_allclose(u0, u1, rtol=1e-9, atol=0)  # plant.py takes it from dx: ~1e-12
    assert np.max(np.abs(np.array(f(x0, u0)))) < 1e-9  # at rest


def test_rigid_joint_plant():
    """A rigid joint: 2 states, motor inertia reflected, torque N T_ref."""
    rows = _two_link_rows(
        {"l_L": 0.3, "l_U": 0.4, "l_gL": 0.1, "l_gU": 0.2, "m_L": 2.0, "m_U": 1.0, "I_L": 0.01,
         "I_U": 0.02}, "standard")  # fmt: skip
    js = [
        JointSpec(name="a", J_m=1e-4, N=50, K_c=500.0),
        JointSpec(name="b", J_m=2e-5, N=30, rigid=True),
    ]
    robot = robot_from_dh(rows, js, convention="standard", gravity=(0, 0, 0))
    f = chain.chain_plant_function(robot)
    assert f.size1_in(0) == 6
    x = np.array([10.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    M = np.array(chain.chain_functions(robot)["M"](np.array([0.2, 0.0])))
    M[1, 1] += 30**2 * 2e-5
    tau = np.array([500.0 * (10.0 / 50 - 0.2), 30 * 0.5])
    dx = np.array(f(x, [0.0, 0.5])).ravel()
    np.testing.assert_allclose(dx[[3, 5]], np.linalg.solve(M, tau), rtol=1e-12)  # rounding


@pytest.mark.parametrize(("name", "steps0"), [("thesis-2link.toml", 25), ("ur5.toml", 50)])
def test_free_plant_conserves_energy_at_rk4_order(name, steps0):
    """T_ref = 0, no damping: the stored energy is an invariant; RK4's energy error falls as h^4."""
    robot = load_robot(ROBOTS / name)
    f = chain.chain_plant_function(robot)
    fe = chain.chain_plant_energy_function(robot)
    n = robot.n
    x = ca.SX.sym("x", f.size1_in(0))
    h = ca.SX.sym("h")
    step = ca.Function("step", [x, h], [rk4(lambda z: f(z, ca.DM.zeros(n)), x, h)])
    rng = np.random.default_rng(SEED)
    x0, _ = chain.chain_equilibrium(robot, rng.uniform(-1, 1, n))
    scale = np.concatenate([[0.01 * js.N, 0.2 * js.N, 0.05, 1.0] for js in robot.joints])
    x0 = x0 + rng.uniform(-1, 1, x0.size) * scale  # twists and rates of a moving arm
    E0 = float(fe(x0)[0])
    E_move = abs(E0 - float(fe(chain.chain_equilibrium(robot, np.zeros(n))[0])[0]))
    T = 0.05
    errs, finals = [], []
    for steps in (steps0, 2 * steps0, 4 * steps0, 8 * steps0):  # above the round-off floor
        xk = ca.DM(x0)
        for _ in range(steps):
            xk = step(xk, T / steps)
        finals.append(np.array(xk).ravel())
        errs.append(abs(float(fe(xk)[0]) - E0))
    # The state converges at RK4's order 4 (self-convergence ratios of successive halvings;
    # 3.7..4.3 allows the next-order term).
    d = [np.max(np.abs(finals[i] - finals[i + 1])) for i in range(3)]
    orders = np.log2(np.array(d[:-1]) / np.array(d[1:]))
    assert np.all((orders > 3.7) & (orders < 4.3)), (d, orders)
    # The energy error vanishes with h (monotonically) and is tiny at the finest step:
    # the model's energy is an invariant of its equations.
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[-1] < 1e-8 * E_move, (errs, E_move)
