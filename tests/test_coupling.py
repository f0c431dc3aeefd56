"""Joints (Eqs. 3.27-3.29) and the coupling model (Eq. 3.30): oracles are Eq. 3.37's closed
form, the thesis's 9.80/18.59 Hz and ~4.9/20.4 Hz, the entries listed under Eq. 3.30 and
M^-1 computed by numpy."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.models import arm, coupling, joint
from servoforge.models.errors import ParameterError
from servoforge.models.paramset import load_preset


@pytest.fixture(scope="module")
def ps():
    return load_preset("thesis-2link")


def test_isolated_resonances_match_thesis_numbers(ps):
    # Thesis notes: 9.80 Hz (L), 18.59 Hz (U), printed to 3-4 significant digits.
    assert_allclose(joint.resonance_hz(ps.joint("L")), 9.80, atol=5e-3)
    assert_allclose(joint.resonance_hz(ps.joint("U")), 18.59, atol=5e-3)


def test_isolated_link_eigenvalues_equal_eq337(ps):
    for link in "LU":
        j = ps.joint(link)
        A, B = joint.joint_state_space(j)
        # eigvals of a 4x4 with entries up to 1e5: relative accuracy ~1e-12.
        assert_allclose(coupling.modes_hz(A), [joint.resonance_hz(j)], rtol=1e-9)
        assert_allclose(B.ravel(), [0, 1 / j.J_m, 0, 0], rtol=1e-15)
        # Anti-resonance: locked motor leaves sqrt(K_c/J_a).
        assert_allclose(joint.antiresonance_hz(j), math.sqrt(-A[3, 2]) / (2 * math.pi), rtol=1e-12)


def test_coupling_without_cross_terms_is_two_isolated_links(ps):
    jL, jU = ps.joint("L"), ps.joint("U")
    A, _ = coupling.coupling_matrices(
        joint.joint_vector(jL), joint.joint_vector(jU), jL.J_a, jU.J_a, 0.0, 0.0
    )
    modes = coupling.modes_hz(np.array(ca.DM(A)))
    # Block-diagonal A: the modes are exactly Eq. 3.37 (eigvals rounding only).
    assert_allclose(modes, sorted([joint.resonance_hz(jL), joint.resonance_hz(jU)]), rtol=1e-9)


def test_coupled_modes_with_table_inertias(ps):
    cm = coupling.coupling_model(ps, inertia="preset")
    # Thesis notes: "modes near 4.9 Hz and 20.4 Hz" (two digits after rounding).
    assert_allclose(cm.modes_hz(), [4.9, 20.4], atol=0.05)
    assert cm.J_aL == ps.joint("L").J_a and cm.J_aU == ps.joint("U").J_a


def test_m_derived_inertias_are_inverse_mass_matrix(ps):
    rng = np.random.default_rng(11)
    p = arm.arm_vector(ps.arm)
    for _ in range(10):
        pose = tuple(rng.uniform(-math.pi, math.pi, 2))
        cm = coupling.coupling_model(ps, pose, inertia="M")
        W = np.linalg.inv(np.array(arm.arm_functions()["M"](list(pose), p)))
        # 2x2 inverse by LAPACK vs closed-form det/M: cond(M) ~ 1e2, so rtol 1e-12.
        assert_allclose(
            [[1 / cm.J_aL, -cm.r_LU / cm.J_aL], [-cm.r_UL / cm.J_aU, 1 / cm.J_aU]],
            W,
            rtol=1e-12,
        )


def test_entries_listed_under_eq330(ps):
    pL, pU = joint.joint_vector(ps.joint("L")), joint.joint_vector(ps.joint("U"))
    for pose in [(0.0, 0.0), (0.3, -1.2), (2.0, 2.5)]:
        cm = coupling.coupling_model(ps, pose, inertia="M")
        M = arm.arm_functions()["M"](list(pose), arm.arm_vector(ps.arm))
        ref = coupling.eq330_entries(pL, pU, M)
        for k, v in ref.items():
            got = (cm.A if k[0] == "a" else cm.B)[int(k[1]) - 1, int(k[2]) - 1]
            # Same quotients in a different order: a few ulps.
            assert_allclose(got, v, rtol=1e-13, err_msg=k)
        # Nothing else is non-zero except the four integrators.
        nz = {(int(k[1]) - 1, int(k[2]) - 1) for k in ref if k[0] == "a"}
        nz |= {(0, 1), (2, 3), (4, 5), (6, 7)}
        assert set(zip(*np.nonzero(cm.A), strict=True)) == nz
        if pose == (0.0, 0.0):  # erratum 4 matters there: M_LL = 3.7 M_UU
            printed = coupling.eq330_entries(pL, pU, M, printed_J_aU=True)
            assert abs(printed["a85"] - ref["a85"]) > 0.5 * abs(ref["a85"])


def test_conservative_model_has_imaginary_eigenvalues(ps):
    for inertia in coupling.INERTIA_SOURCES:
        A = coupling.coupling_model(ps, inertia=inertia).A
        ev = np.linalg.eigvals(A)
        # Undamped: real parts vanish to rounding relative to |lambda| ~ 1e2.
        assert np.max(np.abs(ev.real)) < 1e-6 * np.max(np.abs(ev))


def test_preset_inertia_needs_j_a(ps):
    no_ja = ps.replace(joint_L=replace(ps.joint("L"), J_a=None))
    with pytest.raises(ParameterError, match="J_a"):
        coupling.coupling_model(no_ja, inertia="preset")
    cm = coupling.coupling_model(no_ja, inertia="M")
    assert cm.inertia == "M"
    with pytest.raises(ValueError, match="inertia must be one of \\('M', 'preset'\\), not 'table'"):
        coupling.coupling_function("table")
    with pytest.raises(TypeError):  # the inertia source must be chosen explicitly
        coupling.coupling_model(ps)
    with pytest.raises(ParameterError):
        joint.resonance_hz(no_ja.joint("L"))


def test_function_interfaces():
    f = coupling.coupling_function("preset")
    assert f.name_in() == ["q", "p_arm", "p_jL", "p_jU", "J_a"]
    assert f.name_out() == ["A", "B", "J_a_used", "r"]
    g = coupling.coupling_function("M")
    assert g.name_in() == ["q", "p_arm", "p_jL", "p_jU"]
    assert joint.joint_function().name_in() == ["x", "T_ref", "p_joint", "J_a"]
