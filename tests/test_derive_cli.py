"""``servoforge derive`` through the CLI entry point, and the arm/coupling/plant check rows."""

from __future__ import annotations

import pytest

from servoforge.checks import run_checks
from servoforge.cli import main


def test_derive_text_prints_readable_equations(capsys):
    assert main(["derive"]) == 0
    out = capsys.readouterr().out
    # The centripetal term of link U, as the issue asks it to read.
    assert "[C(q,dq) dq]_U = m_U l_L l_gU sin(theta_aU) dtheta_aL^2" in out
    assert (
        "M_LL = m_L l_gL^2 + m_U l_L^2 + 2 m_U l_L l_gU cos(theta_aU) + m_U l_gU^2 + I_L + I_U"
        in out
    )
    assert "M_UU = m_U l_gU^2 + I_U" in out
    assert "G_U = m_U g l_gU cos(theta_aL + theta_aU)" in out
    assert "a45 = -K_cU M_LU/(J_aL M_UU N_U)" in out
    assert "a81 = -K_cL M_UL/(J_aU M_LL N_L)" in out
    assert "a21 = -K_cL/(J_mL N_L^2)" in out
    assert "b62 = 1/J_mU" in out
    assert "theta_sL = theta_mL/N_L - theta_aL" in out
    assert "ddtheta_mU = -K_cU theta_sU/(J_mU N_U) + T_refU/J_mU" in out
    assert "J_aU = det M / M_LL = M_UU - M_LU M_UL/M_LL" in out
    # Numbers for the preset at theta = 0: both inertia sources side by side.
    assert "0.084474" in out and "0.0693" in out
    assert "4.915, 20.431" in out
    assert "@1" not in out  # no CasADi shared-subexpression dump


def test_derive_markdown_uses_latex(capsys):
    assert main(["derive", "--format", "markdown", "--pose", "0.1", "0.2"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# Derived equations")
    assert r"$$ [C(q,\dot q)\,\dot q]_{U} = m_{U} \, l_{L} \, l_{gU} \, \sin\left(" in out
    assert r"a_{45} = -\frac{K_{cU} \, M_{LU}}{J_{aL} \, M_{UU} \, N_{U}}" in out
    assert "| entry | J_a from M | J_a from preset |" in out
    assert "theta_aU = 0.2 rad" in out


def test_derive_other_preset_and_bad_input(capsys, tmp_path):
    assert main(["derive", "--preset", "thesis-2link-inertia"]) == 0
    capsys.readouterr()
    assert main(["derive", "--preset", "axis-b"]) == 2
    err = capsys.readouterr().err
    assert "[arm]" in err and "thesis-2link" in err
    bad = tmp_path / "arm.toml"
    good = tmp_path / "ok.toml"
    assert main(["presets", "thesis-2link", "--export", str(good)]) == 0
    capsys.readouterr()
    bad.write_text(good.read_text().replace("m_L = 2.34", "m_L = -1.0"), encoding="utf-8")
    assert main(["derive", "--params", str(bad)]) == 2
    assert "arm.m_L" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["derive", "--format", "html"])


def test_check_rows_pass_or_show_errata():
    rows = run_checks("arm.") + run_checks("coupling.") + run_checks("plant.")
    ids = {r.id for r in rows}
    assert {"arm.lagrange-eq3.23", "arm.passivity", "plant.linearization-coupling"} <= ids
    assert not [r.id for r in rows if r.verdict == "FAIL"]
    verdict = {r.id: r.verdict for r in rows}
    for rid in ("arm.erratum5-eq3.16", "arm.erratum6-eq3.21", "coupling.erratum4-JaU"):
        assert verdict[rid] == "ERRATUM"
    assert verdict["coupling.erratum8-JaL"] == "NOTE"
    assert verdict["coupling.resonance-L"] == verdict["coupling.resonance-U"] == "PASS"
