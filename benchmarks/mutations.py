"""Mutation harness for ``servoforge check``: does breaking a model turn the right rows FAIL?

Each mutation is a semantic change of one equation or value (a mass in K, a Christoffel sign,
Eq. 2.26's /4, a preset value, ...), applied as a text substitution to a COPY of the source
tree. The copy is laid out as the installed package (``servoforge/``, ``servoforge/models/``,
...) in a temporary directory and run with ``PYTHONPATH`` pointing at it: nothing is installed
and the worktree is never touched. ``servoforge check --json`` runs on the copy and the rows
that go FAIL are collected.

Every mutation declares the rows that are *about* the equation or value it changes. It is
``caught`` when at least one of them fails (all of them, for a mutation that says
``require="all"``); a mutation that fails only rows about something else (a preset row failing
for a changed Lagrangian) or no row at all is a hole in ``check``, and the harness exits 1.

Every substitution target must occur exactly once in its file, so that a refactor breaks the
harness loudly instead of letting a mutation silently do nothing.

A second kind (``TEST_MUTATIONS``) is caught by the TESTS: for code that ``check`` does not
run (the fleet statistics, the NLS and IDIM fits, the friction compensation, the C templates,
the JSON policy) each mutation names the pytest node ids about it. ``tests/``, ``examples/``,
``benchmarks/`` and ``pyproject.toml`` are copied next to the package, pytest runs those tests
with the copy first on ``PYTHONPATH`` and its cwd in the copy (``--import-mode=importlib``, so
``servoforge`` is the copy, probed first), and the mutation is caught iff they fail (exit 1)
while the unmutated baseline of all of them passes.

Run::

    python benchmarks/mutations.py            # all mutations, table, exit 1 on a hole
    python benchmarks/mutations.py --kind tests   # only the mutations caught by the tests
    python benchmarks/mutations.py --only joint-KcN eq2.26-quarter
    python benchmarks/mutations.py --list
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Source folder in the worktree -> its place in the package layout (pyproject's package-dir).
LAYOUT = {
    "servoforge": "servoforge",
    "models": "servoforge/models",
    "design": "servoforge/design",
    "identify": "servoforge/identify",
    "codegen": "servoforge/codegen",
}
#: What the tests read besides the package, copied next to it for a test-kind mutation.
TEST_FILES = ("tests", "examples", "benchmarks", "pyproject.toml", "README.md")
_RUN_CHECK = "import sys; from servoforge.cli import main; sys.exit(main(sys.argv[1:]))"
#: ``check --json`` restricted to the rows matching any of several patterns (``--only`` takes
#: one): the smoke subset runs only the rows its mutations are about.
_RUN_ROWS = (
    "import dataclasses, sys; from servoforge.checks import run_checks; "
    "from servoforge.models.jsonio import dumps; "
    "rows = {r.id: r for p in sys.argv[1:] for r in run_checks(p)}; "
    "print(dumps([dataclasses.asdict(r) for r in rows.values()]))"
)


@dataclass(frozen=True)
class Mutation:
    """One semantic change of the models.

    Attributes
    ----------
    name
        Short id.
    path
        File in the worktree (``models/joint.py``).
    old, new
        The substitution; ``old`` must occur exactly once in ``path``.
    about
        Row ids (or globs) that speak for the changed equation or value.
    what
        One line: what the change means.
    require
        ``"any"``: caught if one ``about`` row fails; ``"all"``: every one must fail.
    tests
        For a mutation caught by the TESTS (not by ``check``): the pytest node ids or files
        about the change (``about`` is then empty). Caught iff they fail on the mutated copy.
    """

    name: str
    path: str
    old: str
    new: str
    about: tuple[str, ...]
    what: str
    require: str = "any"
    tests: tuple[str, ...] = ()


MUTATIONS: tuple[Mutation, ...] = (
    Mutation(
        "tune-noise-input",
        "design/mfc/tuning.py",
        "        Bq[io, i] = L_i",
        "        Bq[io, i] = 2 * L_i",
        ("tune.noise-lyapunov-vs-sim-L", "tune.noise-lyapunov-vs-sim-U"),
        "tuner's noise input matrix: the encoder error enters the observers twice",
        require="all",
    ),
    Mutation(
        "arm-mass-in-K",
        "models/arm.py",
        'K = 0.5 * (a["m_L"] * vL2',
        'K = 0.5 * (a["m_U"] * vL2',
        ("arm.lagrange-eq3.23", "arm.erratum5-eq3.16"),
        "Eq. 3.16: link L's kinetic energy with m_U for m_L",
    ),
    Mutation(
        "christoffel-sign",
        "models/arm.py",
        "(dMk[k][i, j] + dMk[j][i, k] - dMk[i][j, k])",
        "(dMk[k][i, j] - dMk[j][i, k] - dMk[i][j, k])",
        ("arm.passivity", "arm.cdq-lagrange", "arm.lagrange-eq3.23", "arm.erratum6-eq3.21"),
        "Christoffel symbol: sign of dM_ik/dq_j",
    ),
    Mutation(
        "gravity-axis",
        "models/arm.py",
        'P = a["g"] * (a["m_L"] * pos["gL"][1] + a["m_U"] * pos["gU"][1])',
        'P = a["g"] * (a["m_L"] * pos["gL"][0] + a["m_U"] * pos["gU"][0])',
        ("arm.lagrange-eq3.23",),
        "Eqs. 3.17/3.19: gravity along X instead of -Y",
    ),
    Mutation(
        "arm-law-of-cosines",
        "models/arm.py",
        '+ 2 * a["l_L"] * a["l_gU"] * w_L * w_U * ca.cos(q[1])',
        '- 2 * a["l_L"] * a["l_gU"] * w_L * w_U * ca.cos(q[1])',
        ("arm.lagrange-eq3.23", "arm.energy-cartesian-twin"),
        "Eq. 3.18: sign of the cross term of link U's speed",
    ),
    Mutation(
        "joint-KcN",
        "models/joint.py",
        "return (-K_c * theta_s / N + t_ref - t_fr) / J_m",
        "return (-K_c * theta_s / N**2 + t_ref - t_fr) / J_m",
        ("coupling.resonance-L", "coupling.resonance-U", "coupling.erratum1-KcU"),
        "Eq. 3.27: spring torque on the motor K_c theta_s / N^2 instead of / N",
        require="all",
    ),
    Mutation(
        "coupling-erratum4",
        "models/coupling.py",
        "return det / M[1, 1], det / M[0, 0], M[0, 1] / M[1, 1], M[1, 0] / M[0, 0]",
        "return det / M[1, 1], det / M[1, 1], M[0, 1] / M[1, 1], M[1, 0] / M[0, 0]",
        ("coupling.erratum4-JaU", "coupling.eq3.30-entries", "plant.linearization-coupling"),
        "below Eq. 3.30: J_aU = det M / M_UU as printed (erratum 4 reintroduced)",
    ),
    Mutation(
        "basic-exponent",
        "design/interp.py",
        "return [0 * T] * n2 + [math.comb(n2, k) * (-T) ** (n2 - k) for k in range(n2 + 1)]",
        "return [0 * T] * (n2 + 1) + [math.comb(n2 - 1, k) * (-T) ** (n2 - 1 - k) "
        "for k in range(n2)]",
        ("interp.eq2.7-normalization", "interp.eq2.7-coefficients", "interp.norm-general-N"),
        "Eq. 2.1: basic function t^(2N+1) (t - Tsu)^(2N-1) instead of t^2N (t - Tsu)^2N",
    ),
    Mutation(
        "eq2.26-quarter",
        "design/interp.py",
        "q2s = q1 + (p - q1) / 4",
        "q2s = q1 + (p - q1) / 2",
        ("interp.eq2.26-erratum", "interp.delay", "interp.start-immediate"),
        "Eq. 2.26: X_new(1) = X(0) + (X_asp(2) - X(0))/2 instead of /4",
        require="all",
    ),
    Mutation(
        "eq2.3-acceleration",
        "design/interp.py",
        "Un = (d2 - 2 * d1) / T**2  # Eq. 2.3",
        "Un = (d2 - d1) / T**2  # Eq. 2.3",
        ("interp.parabola-exact",),
        "Eq. 2.3: acceleration command from (X(j+1) - X(j)) instead of the second difference",
    ),
    Mutation(
        "rest-rule",
        "design/interp.py",
        "Vn = ca.if_else(is_rest, 0, Vn)  # Eqs. 2.28-2.29",
        "Vn = Vn  # Eqs. 2.28-2.29",
        ("interp.rest-rule-ramp", "interp.rest-rule-step"),
        "Eq. 2.28: velocity command not zeroed in rest time",
    ),
    Mutation(
        "ptc-K2v",
        "design/ptc.py",
        "F = F + cfg.M * (ar + cfg.K2 * vr)  # discrete Eq. 2.32",
        "F = F + cfg.M * ar  # discrete Eq. 2.32",
        ("ptc.parabola-exact",),
        "Eq. 2.32 (discrete FF): the K2 v_ref term dropped",
    ),
    Mutation(
        "lugre-abs-v",
        "models/friction.py",
        "dz = v - ca.fabs(v) * s0 * z / stribeck_level(",
        "dz = v - v * s0 * z / stribeck_level(",
        ("lugre.steady-curve",),
        "Eq. 4.5: v for |v| in the bristle equation",
    ),
    Mutation(
        "lugre-sigma1-v",
        "models/friction.py",
        't_fr = s0 * z + _get(p, "sigma1") * dz +',
        't_fr = s0 * z + _get(p, "sigma1") * v +',
        ("lugre.steady-1rad", "lugre.steady-curve"),
        "Eq. 4.4: sigma_1 v instead of sigma_1 dz/dt",
    ),
    Mutation(
        "lugre-sigma2",
        "models/friction.py",
        't_fr = s0 * z + _get(p, "sigma1") * dz + directional(v, p, "sigma2") * v',
        't_fr = s0 * z + _get(p, "sigma1") * dz',
        ("lugre.eq4.10-linearization", "lugre.steady-1rad", "lugre.steady-curve"),
        "Eq. 4.4: the viscous sigma_2 v term dropped from the LuGre friction",
    ),
    Mutation(
        "stribeck-exponent",
        "models/friction.py",
        "return tc + drop * ca.exp(-((v / vs) ** 2))",
        "return tc + drop * ca.exp(-ca.fabs(v / vs))",
        ("lugre.steady-curve",),
        "Eqs. 4.6-4.7: exp(-|v/v_s|) instead of exp(-(v/v_s)^2)",
    ),
    Mutation(
        "eq4.6-drop",
        "models/friction.py",
        "drop = ts + tc if printed_eq46 else ts - tc",
        "drop = ts + tc if printed_eq46 else ts",
        ("lugre.breakaway", "lugre.breakaway-printed-eq4.6", "lugre.steady-curve"),
        "Eq. 4.6: (T_S) instead of (T_S - T_C) in g(v)",
    ),
    Mutation(
        "eq4.10-sigma2",
        "design/lugre_demo.py",
        "zeta = (fric.sigma1 + fric.sigma2) / (2.0 * math.sqrt(s0 * rig.J_m))",
        "zeta = fric.sigma1 / (2.0 * math.sqrt(s0 * rig.J_m))",
        ("lugre.stiction-zeta", "lugre.eq4.10-linearization"),
        "Eq. 4.10: sigma_2 dropped from the damping",
    ),
    Mutation(
        "mfc-ff-eq3.48-coef",
        "design/mfc/gains.py",
        "sol = _solve_affine(char_poly_coeffs(A), k, _binomial_targets(w, 4))",
        "sol = _solve_affine(char_poly_coeffs(A), k, [*_binomial_targets(w, 4)[:3], 3 * w])",
        ("mfc.ff-link-poles", "mfc.ff-gains-eq3.48"),
        "Eq. 3.48: K_a3FF = 3 w_g q instead of 4 w_g q (the s^3 coefficient of (s + w_g)^4)",
        require="all",
    ),
    Mutation(
        "mfc-ob-eq3.67-binom",
        "design/mfc/gains.py",
        "sol = _solve_affine(char_poly_coeffs(A), l, _binomial_targets(eta, 5))",
        "sol = _solve_affine(char_poly_coeffs(A), l, "
        "[*_binomial_targets(eta, 5)[:2], 9 * eta**3, *_binomial_targets(eta, 5)[3:]])",
        ("mfc.observer-poles", "mfc.observer-gains-eq3.67"),
        "Eq. 3.67: binomial coefficient 9 instead of 10 in (s + eta)^5 (l_3's 10 eta^3)",
        require="all",
    ),
    Mutation(
        "mfc-ob-zoh-pole",
        "design/mfc/observers.py",
        "p = (math.exp(-2 * math.pi * ld.f_gOB * Ts) - 1) / Ts",
        "p = (math.exp(-math.pi * ld.f_gOB * Ts) - 1) / Ts",
        ("mfc.observer-discrete-poles",),
        "discrete Eq. 3.67: observer poles at exp(-pi f_gOB Ts) instead of exp(-2 pi f_gOB Ts)",
    ),
    Mutation(
        "mfc-fb-quarter",
        "design/mfc/gains.py",
        "disc = c1**2 - 4 * c0",
        "disc = c1**2 - 2 * c0",
        ("mfc.fb-rigid-double-pole",),
        "Eq. 3.79: K_PFB = K_VFB/2 instead of K_VFB/4",
    ),
    Mutation(
        "mfc-fb-JT",
        "design/mfc/controllers.py",
        "T_fb.append(ld.J_T * ld.K_VFB *",
        "T_fb.append(ld.J_m * ld.K_VFB *",
        ("mfc.fb-rigid-double-pole",),
        "Eq. 3.76: the PD torque scaled by the motor inertia J_m instead of J_T",
    ),
    Mutation(
        "mfc-ff-Ka3-sign",
        "design/mfc/feedforward.py",
        "- ld.K_a3FF * y3[i]",
        "+ ld.K_a3FF * y3[i]",
        ("mfc.ff-model-poles", "mfc.decoupling-diag-eq3.47"),
        "Eq. 3.38 in the controller: + K_a3 theta_a''' (the gains are derived for -)",
    ),
    Mutation(
        "mfc-comp-sign",
        "design/mfc/feedforward.py",
        "T_ff = T_ii + T_c",
        "T_ff = T_ii - T_c",
        ("mfc.decoupling-offdiag", "mfc.ff-model-poles", "mfc.decoupling-gravity-step"),
        "Eqs. 3.49-3.63: T_i = T_iiFF - T_iCFF (sign of the decoupling compensation)",
    ),
    Mutation(
        "mfc-comp-eq3.49",
        "design/mfc/feedforward.py",
        "target = -w_m * y2 + c * T_ii",
        "target = w_m * y2 + c * T_ii",
        ("mfc.ff-model-poles", "mfc.decoupling-diag-eq3.47", "mfc.comp-eq3.60"),
        "Eq. 3.49 as the compensation's target: + omega_m theta_a'' instead of -",
    ),
    Mutation(
        "mfc-ff-gravity",
        "design/mfc/feedforward.py",
        "b = tau - Cdq - G",
        "b = tau - Cdq",
        ("mfc.decoupling-gravity-step", "mfc.ff-model-eq3.30", "mfc.bumpless-init"),
        "Eq. 3.26 in the FF model: gravity G(theta_aFF) dropped (so is the compensation's "
        "gravity term)",
    ),
    Mutation(
        "mfc-hold-gravity",
        "design/mfc/feedforward.py",
        "T_c = ca.vertcat(G[0] / d.L.N, G[1] / d.U.N)",
        "T_c = ca.DM.zeros(2)",
        ("mfc.bumpless-init",),
        "T_refCFF off: the FF model's gravity holding torque G_i/N_i dropped too",
    ),
    Mutation(
        "mfc-ff-rLU",
        "design/mfc/feedforward.py",
        "W = ca.DM([[1 / d.L.J_a, -d.r_LU / d.L.J_a]",
        "W = ca.DM([[1 / d.L.J_a, -d.r_UL / d.L.J_a]",
        ("mfc.ff-model-eq3.30",),
        "Eq. 3.41 (a_g = W G) in the Eq. 3.30 FF model: r_UL for the mass-matrix ratio r_LU",
    ),
    Mutation(
        "mfc-ob-commanded",
        "design/mfc/controllers.py",
        "T_on = s[N_CONT : N_CONT + 2] if delay else T_new",
        'T_on = s[N_CONT : N_CONT + 2] if delay else tq["T_cmd"]',
        ("mfc.saturation-windup",),
        "Eq. 3.64: the observers integrate the commanded torque, not the limited one (delay 0)",
    ),
    Mutation(
        "chain-centripetal",
        "models/chain.py",
        "a_o = a_o + ca.cross(al, r) + ca.cross(w, ca.cross(w, r))",
        "a_o = a_o + ca.cross(al, r) - ca.cross(w, ca.cross(w, r))",
        ("robot.thesis-urdf-vs-arm", "robot.thesis-dh-vs-arm"),
        "n-joint chain, Newton-Euler pass: the centripetal acceleration of a joint's origin "
        "with the wrong sign",
        require="all",
    ),
    Mutation(
        "mfc-no-limit",
        "design/mfc/controllers.py",
        "T_ref = ca.fmin(ca.fmax(T_cmd, -lim), lim)",
        "T_ref = T_cmd",
        ("mfc.saturation-windup",),
        "torque limit [drive_*].T_max not applied",
    ),
    Mutation(
        "mfc-dc-sign",
        "design/mfc/controllers.py",
        "dc1 = -t_ad[i] / ld.N",
        "dc1 = t_ad[i] / ld.N",
        ("mfc.disturbance-ss",),
        "Eq. 3.81: T_DC1 = +T_ad-hat/N (sign of the disturbance compensation)",
    ),
    Mutation(
        "preset-mU",
        "models/presets/thesis-2link.toml",
        "m_U = 3.00",
        "m_U = 3.30",
        ("presets.2link.table3.3",),
        "Table 3.3 transcription: m_U = 3.30 kg instead of 3.00",
    ),
    Mutation(
        "preset-JaU",
        "models/presets/thesis-2link.toml",
        "J_a = 8.50e-3",
        "J_a = 8.0e-3",
        ("presets.2link.table3.3",),
        "Table 3.3 transcription: J_aU = 8.0e-3 instead of 8.50e-3 (19.12 Hz, within 0.5 Hz)",
    ),
    Mutation(
        "preset-sigma2-41",
        "models/presets/lugre-table-4.1.toml",
        "sigma2 = 0.4",
        "sigma2 = 0.04",
        ("presets.lugre.table4.1",),
        "Table 4.1 transcription: sigma_2 = 0.04 instead of 0.4",
    ),
    Mutation(
        "nlink-ja-mii",
        "design/mfc/nlink.py",
        'joints.append(_link_design(js, float(1.0 / d_inv[i]), g, "X", T_max))',
        'joints.append(_link_design(js, float(M0[i, i]), g, "X", T_max))',
        ("nlink.n2-thesis-controller",),
        "n-axis load inertia M_ii instead of 1/(M^-1)_ii (the arm with the others locked)",
    ),
    Mutation(
        "nlink-decoupling-law",
        "design/mfc/nlink.py",
        "res = ca.substitute(y4, Tsym, T_ii + Tc) - (-w_m * y2 + cc * T_ii)",
        "res = ca.substitute(y4, Tsym, T_ii + Tc) - (w_m * y2 + cc * T_ii)",
        ("nlink.n3-diag-4th-order", "nlink.n6-diag-4th-order", "nlink.n2-thesis-controller"),
        "n-axis decoupling: each FF load angle's law with +omega_m theta_a''",
        require="all",
    ),
    Mutation(
        "nlink-cross-correction-sign",
        "design/mfc/nlink.py",
        "    R = -Minv / d_inv[:, None]",
        "    R = Minv / d_inv[:, None]",
        ("nlink.n2-thesis-controller",),
        "n-axis (I - R) T_ext = d with R of the wrong sign",
    ),
    Mutation(
        "nlink-rigid-input-row",
        "design/mfc/nlink.py",
        "        if js.rigid:\n            B[b + 1, i] = 1.0",
        "        if js.rigid:\n            B[b, i] = 1.0",
        ("nlink.rigid-cross-coupling", "nlink.rigid-diag-law"),
        "rigid joint's FF input v driving T instead of T' (relative degree 3: the decoupling "
        "conditions at the 4th derivative miss it)",
        require="all",
    ),
    Mutation(
        "nlink-rigid-own-law-gain",
        "design/mfc/nlink.py",
        "[ld.N / ld.J_tot if _is_rigid(ld) else",
        "[ld.N / ld.J_a if _is_rigid(ld) else",
        ("nlink.rigid-diag-law",),
        "rigid joint's own law with N / J_a (the link without its motor) instead of N / J_tot",
    ),
    Mutation(
        "nlink-rigid-observer-pole",
        "design/mfc/nlink.py",
        "    l = _place(A, -2 * math.pi * f_ob)",
        "    l = _place(A, -2 * math.pi * f_fb)",
        ("nlink.rigid-observer-poles",),
        "rigid joint's continuous observer placed at f_gFB instead of f_gOB",
    ),
)


#: Mutations caught by the TESTS (``check`` has no row about them): the nine survivors of issue
#: 20 (each with the oracle written for it in ``tests/test_survivors_*.py``) and more.
TEST_MUTATIONS: tuple[Mutation, ...] = (
    Mutation(
        "friction-offset-sign",
        "models/friction.py",
        '_get(p, "sigma1") * dz + directional(v, p, "sigma2") * v + _get(p, "offset")',
        '_get(p, "sigma1") * dz + directional(v, p, "sigma2") * v - _get(p, "offset")',
        (),
        "Eq. 4.4 with the offset: T_fr = ... - offset (its sign)",
        tests=(
            "tests/test_survivors_friction.py::test_one_way_torque_is_the_mean_of_a_constant_speed_pair",
        ),
    ),
    Mutation(
        "nls-bic-n",
        "identify/nls/selection.py",
        "n_eff = fits[rich].n_eff",
        "n_eff = fits[rich].n",
        (),
        "NLS law selection: BIC on the sample count n instead of n_eff",
        tests=("tests/test_survivors_nls.py::test_bic_uses_the_effective_sample_size",),
    ),
    Mutation(
        "nls-ts-bound",
        "identify/nls/variables.py",
        '    "Ts": 0.0,',
        '    "Ts": -np.inf,',
        (),
        "NLS: the bound T_S - T_C >= 0 removed",
        tests=("tests/test_survivors_nls.py::test_ts_not_below_tc",),
    ),
    Mutation(
        "fleet-z-6745",
        "identify/fleet.py",
        "z = 0.6745 * (r[p] - med) / mad",
        "z = (r[p] - med) / mad",
        (),
        "fleet outliers: the modified z-score without its 0.6745",
        tests=("tests/test_survivors_fleet.py::test_modified_z_is_the_normal_score",),
    ),
    Mutation(
        "fleet-holm-continue",
        "identify/fleet.py",
        "            reject[i] = True\n        else:\n            break",
        "            reject[i] = True\n        else:\n            continue",
        (),
        "Holm's step-down does not stop at its first non-rejection",
        tests=(
            "tests/test_survivors_fleet.py::test_holm_step_down_stops_at_the_first_non_rejection",
        ),
    ),
    Mutation(
        "fleet-one-sided",
        "identify/fleet.py",
        "if abs(z) > threshold:",
        "if z > threshold:",
        (),
        "fleet outliers: the test one-sided (a low outlier never flagged)",
        tests=("tests/test_survivors_fleet.py",),
    ),
    Mutation(
        "comp-old-bristle",
        "design/friction_comp.py",
        "    _, t_fr = lugre_expr(z1, v, p)",
        "    _, t_fr = lugre_expr(z, v, p)",
        (),
        "friction compensation torque at the old bristle state z instead of z1",
        tests=(
            "tests/test_survivors_friction.py::test_compensation_torque_is_lugre_at_the_updated_state",
        ),
    ),
    Mutation(
        "sec44-one-count",
        "design/sec44.py",
        "oscillation_counts > 1.0 + 1e-9",
        "oscillation_counts >= 1.0 - 1e-9",
        (),
        "Sec. 4.4 limit cycle: a span of >= 1 count (a quantization toggle) instead of > 1",
        tests=(
            "tests/test_survivors_design.py::test_one_count_toggle_is_quantization_not_a_limit_cycle",
        ),
    ),
    Mutation(
        "batch-op-le",
        "design/interp_batch.py",
        "ca.OP_LE: lambda x, y: _as_float(x <= y),",
        "ca.OP_LE: lambda x, y: _as_float(x < y),",
        (),
        "batch interpolator's VM: OP_LE executed as <",
        tests=("tests/test_survivors_design.py::test_vm_eval_matches_casadi_on_ties",),
    ),
    Mutation(
        "jackknife-factor",
        "identify/nls/statistics.py",
        "return (nb - 1) / nb * (dc.T @ dc)",
        "return (dc.T @ dc) / nb",
        (),
        "cluster jackknife covariance scaled 1/nb instead of (nb-1)/nb",
        tests=("tests/test_nls_jackknife.py",),
    ),
    Mutation(
        "clusters-within-logs",
        "identify/nls/statistics.py",
        "            blocks.append(off + np.arange(n))",
        "            blocks += [off + ix for ix in np.array_split(np.arange(n), 10)]",
        (),
        "sandwich covariance: each log cut into 10 clusters instead of one (a log-level "
        "error counted as independent per block)",
        tests=(
            "tests/test_nls_jackknife.py::"
            "test_whole_log_clusters_cover_a_log_level_error_that_blocks_within_logs_miss",
        ),
    ),
    Mutation(
        "log-disturbance-dropped",
        "identify/nls/statistics.py",
        "        out += c2 * M",
        "        out += 0.0 * c2 * M",
        (),
        "NLS covariance: each log's own constant torque error (one cluster per log) left out",
        tests=(
            "tests/test_nls_jackknife.py::"
            "test_log_constant_term_restores_the_coverage_that_blocks_within_logs_lose",
        ),
    ),
    Mutation(
        "log-disturbance-uncentred",
        "identify/nls/statistics.py",
        "        rc = rl - s * (num / ss)",
        "        rc = rl",
        (),
        "log constant torque: within-log noise from raw block scores (the log's own constant "
        "counted as within-log noise: the term shrinks)",
        tests=(
            "tests/test_nls_jackknife.py::"
            "test_log_constant_is_the_log_residual_beyond_the_fitted_offset",
        ),
    ),
    Mutation(
        "nls-weights-squared",
        "identify/nls/engine.py",
        "return 1.0 / np.maximum(rms_per_log(r_raw), floors)",
        "return 1.0 / np.maximum(rms_per_log(r_raw), floors) ** 2",
        (),
        "NLS per-log weights 1/s_i^2 instead of 1/s_i (the residual is multiplied by them)",
        tests=("tests/test_nls_fit.py::test_torque_logs_are_weighted_by_their_own_residual_rms",),
    ),
    Mutation(
        "velocity-window-ignored",
        "identify/nls/problems.py",
        "v = smoothed_velocity(theta, t, spec.velocity_window)",
        "v = v",
        (),
        "constant-speed torque residuals along the central-difference velocity again (the "
        "encoder rounding as an input error: a same-sign T_C bias)",
        tests=(
            "tests/test_nls_velocity.py::"
            "test_fit_score_at_the_truth_is_not_biased_by_the_encoder_rounding",
        ),
    ),
    Mutation(
        "cascade-held-force-sens-off",
        "identify/nls/steps.py",
        "                rhs_s = rhs_s + ca.mtimes(gu, dU)",
        "                rhs_s = rhs_s",
        (),
        "P/PI cascade fit: the held force's own sensitivity left out of the rig step's "
        "(the simulated drive's force depends on the parameters through the position)",
        tests=("tests/test_nls_cascade.py::test_cascade_sensitivity_matches_finite_differences",),
    ),
    Mutation(
        "input-shift-rest-torque-fixed",
        "identify/nls/problems.py",
        'd["T0"] = float(pb.data["T0"]) + float(du[0])',
        'd["T0"] = float(pb.data["T0"])',
        (),
        "input-error covariance of a fitted sine: the rest start's torque T0 held while the "
        "input's coefficients move (the input at t = 0 is the same input)",
        tests=(
            "tests/test_nls_asym.py::"
            "test_input_error_covariance_matches_monte_carlo_of_exact_resolves",
        ),
    ),
    Mutation(
        "cascade-held-force-error-dropped",
        "identify/nls/lugre.py",
        '"input_cov": np.array([[float(np.var(tq[:k0], ddof=1)) / k0]]),',
        '"input_cov": np.array([[0.0]]),',
        (),
        "P/PI cascade fit: the held force's error (the integrator's start, which alone "
        "places the offset under integral action) not in the covariance",
        tests=("tests/test_nls_cascade.py::test_declared_cascade_fit_recovers_the_axis",),
    ),
    Mutation(
        "log-level-blocks-kept",
        "identify/nls/statistics.py",
        "        M = np.outer(d_l, d_l) - d[own].T @ d[own]",
        "        M = np.outer(d_l, d_l)",
        (),
        "the log-level covariance term counts the whole log again instead of what it shows "
        "beyond its blocks (the block jackknife's share twice)",
        tests=("tests/test_nls_log_level.py",),
    ),
    Mutation(
        "log-level-relative-cut",
        "identify/nls/statistics.py",
        "        keep = w_a > cut",
        "        keep = w_a > 1e-12 * w_a.max()",
        (),
        "a log's leave-out shift inverts round-off where the log alone determines a direction "
        "(the cut relative to H - H_l instead of H: SEs of 1e16)",
        tests=(
            "tests/test_nls_log_level.py::"
            "test_log_level_term_without_a_shift_where_a_log_alone_determines_a_direction",
        ),
    ),
    Mutation(
        "log-level-term-unused",
        "identify/nls/statistics.py",
        "    cov = reported(cov_y + clog_y)",
        "    cov = reported(cov_y)",
        (),
        "the NLS covariance without the log-level term (an error the blocks of a log share "
        "is counted as independent per block: the split's intervals 4x too narrow)",
        tests=("tests/test_nls_fit.py::test_reported_covariance_holds_the_log_level_term",),
    ),
    Mutation(
        "wald-with-log-level",
        "identify/nls/direction.py",
        "    C = L @ np.asarray(fit.cov if sel is None else sel) @ L.T",
        "    C = L @ np.asarray(fit.cov) @ L.T",
        (),
        "the direction selection's Wald test on the covariance with the log-level term (a "
        "split resting on one or two logs is not resolved: wrong simpler models, T_C 33 SE)",
        tests=(
            "tests/test_nls_asym.py::"
            "test_resolved_tests_on_the_covariance_without_the_log_level_term",
        ),
    ),
    Mutation(
        "direction-start-failed-base",
        "identify/nls/engine.py",
        "    cstart = start if failed_base else _candidate_start(model, bf, start)",
        "    cstart = _candidate_start(model, bf, start)",
        (),
        "NLS direction selection after a failed base: the richer candidates start from the "
        "failed base's iterate instead of the data-driven start",
        tests=(
            "tests/test_nls_asym.py::"
            "test_a_failed_base_starts_the_direction_selection_from_the_data",
        ),
    ),
    Mutation(
        "idim-iv-as-ls",
        "identify/idim.py",
        "new, cov_new, e_new = _solve(w, y, z, lag)",
        "new, cov_new, e_new = _solve(w, y, w, lag)",
        (),
        "IDIM-IV: the instruments replaced by the regressors (back to biased least squares)",
        tests=("tests/test_idim.py::test_iv_removes_the_errors_in_variables_bias",),
    ),
    Mutation(
        "idim-hac-one-sided",
        "identify/idim.py",
        "s += w * (c + c.T)",
        "s += w * c",
        (),
        "IDIM's Newey-West covariance: only one of the two lag terms",
        # measured: tests/test_idim.py alone does not catch it
        tests=(
            "tests/test_mutation_oracles.py::test_newey_west_is_the_bartlett_weighted_double_sum",
        ),
    ),
    Mutation(
        "json-nan-string",
        "models/jsonio.py",
        "return float(obj) if math.isfinite(obj) else None",
        "return float(obj) if math.isfinite(obj) else str(obj)",
        (),
        "JSON policy: a non-finite float written as the string 'nan' instead of null",
        tests=("tests/test_json_policy.py::test_non_finite_and_numpy_map_as_specified",),
    ),
    Mutation(
        "c-wrap-off-by-one",
        "codegen/c_templates/ctrl.c.in",
        "-(int32_t)(~d) - 1;",
        "-(int32_t)(~d);",
        (),
        "C sf_diff: a negative difference modulo 2^32 off by one count",
        tests=(
            "tests/test_codegen_library.py::test_counter_wraparound_is_harmless",
            "tests/test_codegen_library.py::test_command_counter_wrap_keeps_the_reference_continuous",
        ),
    ),
    Mutation(
        "c-clamp-sign",
        "codegen/c_templates/ctrl.c.in",
        "        out->torque[k] = -sf_tmax[k];",
        "        out->torque[k] = sf_tmax[k];",
        (),
        "C torque limit: a negative torque clamped to +T_max",
        tests=(
            "tests/test_codegen_library.py::test_encoder_jump_fault_and_saturation",
            "tests/test_mutation_oracles.py::test_library_clamp_limits_both_signs",
        ),
    ),
    Mutation(
        "iat-pair-once",
        "identify/nls/statistics.py",
        "tau += 2 * pair",
        "tau += pair",
        (),
        "integrated autocorrelation time: each positive pair sum counted once, not twice "
        "(n_eff of the BIC and the covariance blocks' length)",
        tests=(
            "tests/test_mutation_oracles.py::"
            "test_integrated_autocorrelation_time_of_an_ar1_is_its_closed_form",
        ),
    ),
    Mutation(
        "quantile-one-sided",
        "identify/nls/statistics.py",
        "norm.ppf(0.5 + level / 2)",
        "norm.ppf(level)",
        (),
        "NLS confidence intervals: the one-sided quantile (1.645 at 0.95, not 1.96)",
        tests=("tests/test_mutation_oracles.py::test_interval_quantile_is_two_sided",),
    ),
    Mutation(
        "sec44-no-detrend",
        "design/sec44.py",
        "return y - (icpt + slope * (tt - tt[0])), float(slope)",
        "return y - icpt, float(slope)",
        (),
        "Sec. 4.4 limit cycle: the creep (least-squares slope) not removed before the span",
        tests=(
            "tests/test_survivors_design.py::"
            "test_creep_is_removed_before_the_oscillation_is_measured",
        ),
    ),
    Mutation(
        "c-origin-shift-q2",
        "codegen/c_templates/ctrl.c.in",
        "for (j = 0; j < 3; ++j) c->s_int",
        "for (j = 0; j < 2; ++j) c->s_int",
        (),
        "C interpolator: the origin shift skips the last position column of the state",
        tests=("tests/test_codegen_library.py::test_underrun_comes_to_rest_without_a_jump",),
    ),
    Mutation(
        "c-finite-guard-off",
        "codegen/floatclean.py",
        '+ "\\n    return (fc_fin==0) ? 0 : 1;\\n  }\\n  return 0;\\n}\\n"',
        '+ "\\n    return 0;\\n  }\\n  return 0;\\n}\\n"',
        (),
        "C kernels: the output NaN/Inf check returns 'finite' always",
        tests=(
            "tests/test_codegen_package_speed.py::"
            "test_finite_guard_kernel_returns_1_exactly_when_an_output_is_not_finite",
            "tests/test_codegen_library.py::test_nonfinite_gives_safe_action_and_latched_fault",
        ),
    ),
)


@dataclass
class Outcome:
    """Result of one run of ``check`` on a (mutated) copy."""

    mutation: Mutation | None
    failed: list[str] = field(default_factory=list)
    ids: list[str] = field(default_factory=list)
    seconds: float = 0.0
    error: str = ""

    def related(self) -> list[str]:
        """Failed rows that the mutation declared to be about its equation."""
        m = self.mutation
        return [] if m is None else [r for r in self.failed if _about(r, m.about)]

    def verdict(self) -> str:
        """``caught``, ``UNRELATED`` (only other rows fail), ``MISSED`` or ``ERROR``."""
        if self.error:
            return "ERROR"
        m = self.mutation
        if m is None:
            return "baseline ok" if not self.failed else "BASELINE FAILS"
        if m.tests:  # caught by the tests: pytest exit 1 on them
            return "caught" if self.failed else "MISSED"
        rel = self.related()
        if m.require == "all":
            missing = [a for a in m.about if not any(fnmatch.fnmatchcase(r, a) for r in rel)]
            if not missing:
                return "caught"
            return "PARTIAL" if rel else ("UNRELATED" if self.failed else "MISSED")
        if rel:
            return "caught"
        return "UNRELATED" if self.failed else "MISSED"


def _about(row_id: str, patterns: Iterable[str]) -> bool:
    return any(fnmatch.fnmatchcase(row_id, p) for p in patterns)


def check_targets(mutations: Sequence[Mutation] = MUTATIONS, root: Path = ROOT) -> None:
    """Raise if a mutation's target does not occur exactly once (or a name repeats)."""
    names = [m.name for m in mutations]
    if len(set(names)) != len(names):
        raise ValueError("mutation names must be unique")
    for m in mutations:
        text = (root / m.path).read_text(encoding="utf-8")
        n = text.count(m.old)
        if n != 1:
            raise AssertionError(
                f"mutation {m.name}: {m.old!r} occurs {n} times in {m.path} (must be once); "
                "update the mutation to the refactored source"
            )
        if m.old == m.new:
            raise AssertionError(f"mutation {m.name} changes nothing")


def make_tree(dest: Path, root: Path = ROOT, with_tests: bool = False) -> Path:
    """Copy the sources into ``dest`` in the installed package layout; return the PYTHONPATH.

    ``with_tests`` also copies what the tests read (``tests/``, ``examples/``, ``benchmarks/``
    and ``pyproject.toml``, whose pytest options set ``--import-mode=importlib``).
    """
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for src, rel in LAYOUT.items():
        shutil.copytree(root / src, dest / rel, ignore=ignore)
    if with_tests:
        for src in TEST_FILES:
            if (root / src).is_dir():
                shutil.copytree(root / src, dest / src, ignore=ignore)
            else:
                shutil.copy2(root / src, dest / src)
    return dest


def _target_in_tree(tree: Path, path: str) -> Path:
    top, _, rest = path.partition("/")
    return tree / LAYOUT[top] / rest


def apply(tree: Path, m: Mutation) -> None:
    """Apply ``m`` to the copy in ``tree`` (its target checked to occur exactly once)."""
    f = _target_in_tree(tree, m.path)
    text = f.read_text(encoding="utf-8")
    if text.count(m.old) != 1:
        raise AssertionError(f"mutation {m.name}: target not found exactly once in {f}")
    f.write_text(text.replace(m.old, m.new), encoding="utf-8")


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["MPLBACKEND"] = "Agg"
    return env


def run_check(
    m: Mutation | None,
    python: str = sys.executable,
    root: Path = ROOT,
    rows: Sequence[str] | None = None,
) -> Outcome:
    """Copy the tree, apply ``m`` (None: the unmutated baseline), run ``check --json``.

    ``rows``: only the rows matching one of these patterns (a row about something else then
    cannot fail, so ``UNRELATED`` is not detected: for the CI smoke subset only).
    """
    out = Outcome(m)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="sf-mut-") as tmp:
        tree = make_tree(Path(tmp) / "pkg", root)
        if m is not None:
            apply(tree, m)
        env = _env(tree)
        where = subprocess.run(
            [python, "-c", "import servoforge; print(servoforge.__file__)"],
            env=env,
            capture_output=True,
            text=True,
            check=False,
            cwd=tmp,  # not the worktree: "" on sys.path would import its servoforge/
        )
        if not where.stdout.strip().startswith(str(tree)):
            out.error = f"servoforge imported from {where.stdout.strip()!r}, not the copy"
            return out
        cmd = [python, "-c", _RUN_CHECK, "check", "--json", "--quiet"]
        if rows is not None:
            cmd = [python, "-c", _RUN_ROWS, *rows]
        proc = subprocess.run(
            cmd,
            env=env,
            capture_output=True,
            text=True,
            check=False,
            cwd=tmp,
        )
    out.seconds = time.perf_counter() - t0
    try:
        rows = json.loads(proc.stdout)
    except json.JSONDecodeError:
        out.error = f"check exited {proc.returncode} without JSON: {proc.stderr.strip()[-300:]}"
        return out
    out.ids = [r["id"] for r in rows]
    out.failed = [r["id"] for r in rows if r["verdict"] == "FAIL"]
    return out


_PROBE = "import servoforge; print(servoforge.__file__)"


def run_tests(
    m: Mutation | None,
    tests: Sequence[str] = (),
    python: str = sys.executable,
    root: Path = ROOT,
) -> Outcome:
    """Copy the tree with its tests, apply ``m``, run pytest on ``m.tests`` (or ``tests``).

    ``failed`` is ``["pytest exit N"]`` when pytest exits non-zero; the cwd is the copy, so
    ``servoforge`` (probed first) resolves to the copy and not to the editable install.
    """
    out = Outcome(m)
    t0 = time.perf_counter()
    which = list(m.tests if m is not None else tests)
    with tempfile.TemporaryDirectory(prefix="sf-mutt-") as tmp:
        tree = make_tree(Path(tmp) / "pkg", root, with_tests=True)
        if m is not None:
            apply(tree, m)
        env = _env(tree)
        where = subprocess.run(
            [python, "-c", _PROBE], env=env, capture_output=True, text=True, check=False, cwd=tree
        )
        if not where.stdout.strip().startswith(str(tree)):
            out.error = f"servoforge imported from {where.stdout.strip()!r}, not the copy"
            return out
        cmd = [python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider"]
        cmd += ["--import-mode=importlib", *which]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False, cwd=tree)
    out.seconds = time.perf_counter() - t0
    out.ids = which
    if proc.returncode == 1:  # tests ran and failed
        out.failed = [f"pytest exit {proc.returncode}"]
    elif proc.returncode != 0:  # collection error, usage error, interrupted: not a verdict
        tail = (proc.stdout + proc.stderr).strip()[-300:]
        out.error = f"pytest exited {proc.returncode}: {tail}"
    return out


def run_all_tests(
    mutations: Sequence[Mutation], jobs: int | None = None, root: Path = ROOT
) -> tuple[Outcome, list[Outcome]]:
    """Baseline (every named test, unmutated, must pass) plus every test-kind mutation."""
    check_targets(mutations, root)
    names = list(dict.fromkeys(t for m in mutations for t in m.tests))
    jobs = jobs or max(1, os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(run_tests, None, names, root=root)]
        futures += [pool.submit(run_tests, m, root=root) for m in mutations]
        results = [f.result() for f in futures]
    return results[0], results[1:]


def run_all(
    mutations: Sequence[Mutation] = MUTATIONS,
    jobs: int | None = None,
    root: Path = ROOT,
    rows: Sequence[str] | None = None,
) -> tuple[Outcome, list[Outcome]]:
    """Baseline plus every mutation, ``jobs`` at a time; the baseline's rows must all pass.

    ``rows`` restricts every run to the rows matching those patterns (see :func:`run_check`).
    """
    check_targets(mutations, root)
    jobs = jobs or max(1, os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(run_check, m, root=root, rows=rows) for m in (None, *mutations)]
        results = [f.result() for f in futures]
    base, outs = results[0], results[1:]
    known = set(base.ids)
    for o in outs:
        unknown = [a for a in o.mutation.about if not any(fnmatch.fnmatchcase(i, a) for i in known)]
        if unknown and not o.error:
            o.error = f"declares rows that do not exist: {unknown}"
    return base, outs


def format_table(base: Outcome, outs: Sequence[Outcome]) -> str:
    """The mutation table: one block per mutation, failed rows (about-rows marked *)."""
    lines = [
        f"baseline (unmutated copy): {len(base.ids)} rows/tests, {len(base.failed)} FAIL "
        f"({base.seconds:.1f} s) -> {base.verdict()}" + (f": {base.error}" if base.error else ""),
        "",
        f"{'mutation':<20} {'verdict':<10} {'file':<36} "
        + ("seconds, tests run" if outs and outs[0].mutation.tests else "FAIL rows (* = about it)"),
    ]
    for o in outs:
        m = o.mutation
        rows = ", ".join(("*" if _about(r, m.about) else "") + r for r in o.failed) or "-"
        if m.tests:
            rows = f"{o.seconds:.0f} s, " + " ".join(m.tests)
        if o.error:
            rows = o.error
        head = f"{m.name:<20} {o.verdict():<10} {m.path:<36} "
        body = textwrap.wrap(rows, 120 - len(head)) or ["-"]
        lines.append(head + body[0])
        lines.extend(" " * len(head) + b for b in body[1:])
        lines.append(" " * 4 + m.what)
    n_ok = sum(o.verdict() == "caught" for o in outs)
    lines.append("")
    by = "the tests about it" if outs and outs[0].mutation.tests else "a row about the change"
    lines.append(f"{n_ok} of {len(outs)} mutations caught by {by}")
    return "\n".join(lines)


def ok(base: Outcome, outs: Sequence[Outcome]) -> bool:
    """True when the baseline passes and every mutation is caught by a row about it."""
    return base.verdict() == "baseline ok" and all(o.verdict() == "caught" for o in outs)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run the mutations, print the table, exit 1 on a hole."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutations")
    ap.add_argument("--jobs", type=int, default=None, help="parallel runs (default: CPUs)")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument(
        "--kind",
        choices=("check", "tests", "all"),
        default="all",
        help="mutations caught by check rows, by the tests, or both (default)",
    )
    args = ap.parse_args(argv)
    every = MUTATIONS + TEST_MUTATIONS
    if args.only:
        unknown = set(args.only) - {m.name for m in every}
        if unknown:
            ap.error(f"unknown mutation(s): {', '.join(sorted(unknown))}")
    chosen = [m for m in every if not args.only or m.name in args.only]
    kinds = {"check": (False,), "tests": (True,), "all": (False, True)}[args.kind]
    chosen = [m for m in chosen if bool(m.tests) in kinds]
    if not chosen:
        ap.error(f"no mutation of kind {args.kind!r} selected")
    if args.list:
        for m in chosen:
            print(f"{m.name:<20} {m.path:<36} {m.what}")
        return 0
    t0 = time.perf_counter()
    good = True
    for by_tests in kinds:
        sel = [m for m in chosen if bool(m.tests) == by_tests]
        if not sel:
            continue
        base, outs = (run_all_tests if by_tests else run_all)(sel, args.jobs)
        print(format_table(base, outs) + "\n")
        good = good and ok(base, outs)
    print(f"({time.perf_counter() - t0:.0f} s wall, {args.jobs or os.cpu_count()} jobs)")
    return 0 if good else 1


if __name__ == "__main__":
    sys.exit(main())
