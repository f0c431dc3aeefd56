"""``servoforge derive --robot``: the thesis arm's entries in full (= Eq. 3.23), and the n > 2
form (structural formulas, sizes, joint equations, values) for a 3-axis DH arm."""

from __future__ import annotations

from pathlib import Path

from servoforge.cli import main
from servoforge.commands.derive import robot_report
from servoforge.models.robot import load_robot

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"

_SLU = """[robot]
name = "slu"
dh = "standard"
gravity = [0.0, 0.0, -9.81]

[[link]]
a = 0.15
alpha = 1.5707963267948966
d = 0.45
mass = 12.0
com = [-0.05, -0.1, 0.0]
inertia = { ixx = 0.3, iyy = 0.25, izz = 0.3 }

[[link]]
a = 0.6
mass = 9.0
com = [-0.3, 0.0, 0.02]
inertia = { ixx = 0.05, iyy = 0.35, izz = 0.35 }

[[link]]
a = 0.5
mass = 5.0
com = [-0.25, 0.0, 0.0]
inertia = { ixx = 0.02, iyy = 0.12, izz = 0.12 }
"""

_ROW = """
[[joint]]
name = "{n}"
N = 120
{spring}
J_m = 3e-4
[joint.drive]
T_max = 6.0
counts_per_rev = 1048576
max_speed = 400.0
"""


def test_derive_robot_prints_eq323_for_the_thesis_arm(capsys):
    assert (
        main(["derive", "--robot", str(ROBOTS / "thesis-2link.toml"), "--pose", "0.1", "0.2"]) == 0
    )
    out = capsys.readouterr().out
    # Eq. 3.23 with Table 3.3: M_LL = m_L l_gL^2 + m_U (l_L^2 + l_gU^2) + 2 m_U l_L l_gU cos,
    # M_LU = m_U (l_gU^2 + l_L l_gU cos), M_UU = m_U l_gU^2, h = m_U l_L l_gU sin (...).
    assert "M_11 = 9/20 cos(q2) + 270987/500000" in out
    assert "M_12 = 9/40 cos(q2) + 27/100" in out
    assert "M_22 = 27/100" in out
    assert "[C(q,dq) dq]_1 = -9/40 sin(q2) dq2 (2 dq1 + dq2)" in out
    assert "[C(q,dq) dq]_2 = 9/40 sin(q2) dq1^2" in out
    assert "tau_s2 = 108.55 theta_s2" in out


def test_derive_robot_n3_structural_form_and_joint_equations(tmp_path, capsys):
    p = tmp_path / "slu.toml"
    springs = ["K_c = 2.0e4", "K_c = 1.5e4\nD_c = 3.0", "rigid = true"]
    p.write_text(
        _SLU + "".join(_ROW.format(n=n, spring=s) for n, s in zip("SLU", springs, strict=True))
    )
    assert main(["derive", "--robot", str(p), "--format", "markdown"]) == 0
    out = capsys.readouterr().out
    assert "# Derived equations of robot 'slu' (3 joints)" in out
    for i in range(1, 4):
        for j in range(i, 4):
            assert f"$$ M_{{{i}{j}}} = " in out
        assert f"$$ G_{{{i}}} = " in out
    assert "Structural form: M_ij" in out and "Gamma_ijk" in out
    assert "$$ G_{1} = 0 $$" in out  # the vertical base axis carries no gravity torque
    assert "15000 theta_s2 + 3 dtheta_s2" in out
    assert "N_i^2 J_mi" in out and "(rigid; M_33 + 4.32)" in out  # 120^2 * 3e-4
    assert "| S |" in out and "J_a = 1/(M^-1)_ii" in out


def test_robot_report_text_for_dh_thesis_matches_urdf():
    a = robot_report(load_robot(ROBOTS / "thesis-2link.toml"))
    b = robot_report(load_robot(ROBOTS / "thesis-2link-dh.toml"))
    # M prints identically; G's coefficients come out as 8.829 from one and 8829/1000 from the
    # other (the same number, rounded differently on the way), so only M is compared as text.
    pick = [ln for ln in a.splitlines() if ln.startswith("  M_")]
    assert len(pick) == 3 and all(ln in b.splitlines() for ln in pick)
