"""Processor-in-the-loop: the firmware example booted in qemu-system-arm (mps2-an386,
Cortex-M4F) runs the Sec. 3.5 nominal move closed loop in lock-step with the host plant; its
load angles agree with the host single-precision build's loop (issue: within 1e-5 rad).

The whole move (4800 ticks) takes ~5 s under QEMU here, so CI runs all of it.
"""

from __future__ import annotations

import os

import pytest

from servoforge.cli import main
from servoforge.codegen import pil
from servoforge.codegen.verify import library_for
from servoforge.models.errors import InputError
from servoforge.models.paramset import load_preset


def _need_pil() -> None:
    why = pil.pil_unavailable()
    if why:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(why + " -- required under CI=true")
        pytest.skip(why)


def test_pil_nominal_move_agrees_with_host_single(tmp_path):
    _need_pil()
    ps = load_preset("thesis-2link")
    lib = library_for(ps, tmp_path / "lib", precision="single")
    r = pil.run_pil(lib, ps, tmp_path / "run")
    assert r.ticks == 4800  # the whole move, 0.6 s at 125 us
    assert r.exit_code == 0  # the firmware ended on "q" (exit(0) through semihosting)
    assert r.faults == 0
    # measured 9.3e-7 rad (newlib vs glibc sinf/cosf, otherwise the same float arithmetic)
    assert r.load_angle_diff <= pil.LOAD_ANGLE_LIMIT
    # a closed loop that tracks: the double SIL's final error is 1.8e-5 rad
    assert r.track_err_final < 1e-4
    # the torques differ by encoder chatter (a count apart), not by a different controller
    assert r.torque_diff < 0.5


def test_pil_detects_a_different_controller(tmp_path):
    """The comparison can fail: the host twin of another design (decoupling compensation
    off) is far from the firmware's loop."""
    _need_pil()
    ps = load_preset("thesis-2link")
    lib = library_for(ps, tmp_path / "lib", precision="single")
    other = library_for(ps, tmp_path / "other", precision="single", compensation=False)
    elf = pil.build_pil(other, tmp_path / "fw")
    r = pil.run_pil(lib, ps, tmp_path / "run", duration=0.3, elf=elf)
    assert r.load_angle_diff > pil.LOAD_ANGLE_LIMIT


def test_pil_option_needs_the_m4_single_build():
    with pytest.raises(InputError, match="--pil"):
        pil.check_pil_args(True, "host", "double")
    with pytest.raises(InputError, match="--pil"):
        pil.check_pil_args(True, "cortex-m4", "double")
    assert pil.check_pil_args(False, "host", "double") is False


def test_pil_missing_qemu_skips_or_fails_under_ci(monkeypatch):
    monkeypatch.setattr(pil, "find_compiler", lambda name: None)
    assert "qemu-system-arm not installed" in pil.pil_unavailable()
    monkeypatch.setenv("CI", "false")
    assert pil.check_pil_args(True, "cortex-m4", "single") is True  # skipped later, with reason
    monkeypatch.setenv("CI", "true")
    with pytest.raises(InputError, match="CI=true"):
        pil.check_pil_args(True, "cortex-m4", "single")


def test_cli_pil_refuses_host_target(tmp_path, capsys):
    code = main(["codegen", "--pil", "--out", str(tmp_path / "o")])
    assert code == 2
    assert "--pil" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_pil_with_compensation_at_the_limit_falls_back_to_the_kernel(tmp_path):
    """With the axis-B LuGre compensation the Sec. 3.5 loop sits at its torque limit (the host
    single and double loops part by 5e-3 rad too): the closed loops are not compared; the M4
    tick kernel on the host loop's inputs is (measured 6e-7 N m)."""
    _need_pil()
    ps = load_preset("thesis-2link")
    fr = load_preset("axis-b").friction
    lib = library_for(ps, tmp_path / "lib", precision="single", friction=(fr, fr))
    r = pil.run_pil(lib, ps, tmp_path / "run", duration=0.1, friction=(fr, fr))
    assert r.saturated_ticks > 0 and not r.comparable
    assert r.kernel_ticks == 400 and r.kernel_diff <= pil.KERNEL_LIMIT
    assert r.passed and "not gated" in r.line()
