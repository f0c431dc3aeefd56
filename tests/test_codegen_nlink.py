"""The n-axis MFC step as generated C (codegen/nlink_kernel.py): the double build bit-identical
to the Python step in closed loop on the 3-axis plant, the single build within the 2-link
gate's single-precision limits, and its host time."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from servoforge.codegen import nlink_kernel as nk
from servoforge.design.mfc import nlink, nlink_sim
from servoforge.models.params import VerifyParams
from servoforge.models.robot import load_robot

SLU = Path(__file__).resolve().parents[1] / "examples" / "robots" / "slu-3axis-dh.toml"

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def test_n3_step_in_c_is_bit_identical_and_single_within_the_gate(tmp_path):
    r = load_robot(SLU)
    d = nlink_sim.design_from_file(r)
    c = nlink.robot_controller(d, 125e-6, delay=1)
    # 0.15 s of the file's joint move (1200 ticks): the torques reach 0.4-0.7 N m
    _, th = nlink_sim.ptp_command(d.pose, r.move.goal, t_move=0.15, duration=0.15)
    kd = nk.generate_nlink_kernels(c, tmp_path, precision="double")
    ks = nk.generate_nlink_kernels(c, tmp_path, precision="single")
    assert kd.source.name == "sfn_double.c" and ks.source.name == "sfn_single.c"
    res = nk.kernel_sil(c, kd, th, single=ks)
    assert np.max(np.abs(res.T_py)) > 0.1  # the loop moves (a test of a resting loop is none)
    # double: gcc without FMA computes CasADi's operations in CasADi's order
    assert res.bit_identical
    # single: the 2-link gate's limits (VerifyParams defaults), the same loop and encoders
    vp = VerifyParams()
    assert res.single_tick_abs <= vp.single_tick_torque_max
    assert res.single_angle_diff <= vp.single_double_angle_max
    s0 = np.array(c.init_rel(np.zeros(3))).ravel()
    for k in (kd, ks):
        ns = nk.host_ns_per_step(k, s0, reps=2000)
        assert math.isfinite(ns) and ns > 0


def test_unknown_precision_and_delay_are_refused(tmp_path):
    r = load_robot(SLU)
    d = nlink_sim.design_from_file(r)
    with pytest.raises(ValueError, match="precision"):
        nk.generate_nlink_kernels(nlink.robot_controller(d, delay=1), tmp_path, precision="half")
    c0 = nlink.robot_controller(d, delay=0)
    kd = nk.generate_nlink_kernels(c0, tmp_path)
    with pytest.raises(ValueError, match="one-tick delay"):
        nk.kernel_sil(c0, kd, np.tile(d.pose, (10, 1)))


def test_codegen_robot_command(tmp_path, capsys):
    """``codegen --robot``: the package of a shortened 3-axis move, and the refusals."""
    import json

    from servoforge.cli import main

    text = SLU.read_text(encoding="utf-8")
    short = tmp_path / "slu.toml"
    short.write_text(
        text[: text.index("\n[move]")] + "\n[move]\ngoal = [0.5, -1.2, 1.7]\nt_move = 0.1\n"
        "duration = 0.3\n",  # 0.2 s of rest: the gate checks the settled tracking error
        encoding="utf-8",
    )
    out = tmp_path / "pkg"
    assert main(["codegen", "--robot", str(short), "--out", str(out), "--quiet"]) == 0
    rep = json.loads((out / "verification.json").read_text(encoding="utf-8"))
    assert rep["verified"] and rep["n"] == 3 and rep["ticks"] == 2400
    assert {c["name"]: c["value"] for c in rep["criteria"]}["c-vs-python"] == 0
    m4 = rep["cortex_m4"]
    if shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-arm"):
        # a sanity bound, not an oracle: an SX operation of the tick kernel is at least one
        # M4F instruction (>= 1 cycle) unless gcc folds it; a count below half of them missed
        # the tick (measured: 1.2 cycles per operation for n = 3, with the API layer)
        assert m4["cycles_per_step"] >= 0.5 * rep["tick_ops"]
        share = m4["cycles_per_step"] / 168e6 / 125e-6
        assert m4["share_of_125us_at_168MHz"] == pytest.approx(share, rel=1e-12)
    else:
        assert "not installed" in m4["note"]
    names = {str(f.relative_to(out)) for f in out.rglob("*")}
    lib_files = {"sf_ctrl.c", "sf_ctrl.h", "sf_kernels.c", "sf_kernels.h", "sf_params.h",
                 "sf_sil_main.c", "Makefile", "sf_ctrl.cmake"}  # fmt: skip
    assert {f"{p}/{f}" for p in ("double", "single") for f in lib_files} <= names
    assert {"README.md", "verification.md"} <= names
    assert rep["sil"]["double_bit_identical"] and rep["axes"] == ["S", "L", "U"]
    if shutil.which("make"):  # the shipped Makefile and the replay driver, n = 3
        work = out / "double"
        proc = subprocess.run(["make", "-s", "libsf_ctrl.a", "sf_sil_main"], cwd=work,
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        ticks = "".join(f"{10 * m} 0 {-5 * m} 0 0 0 0 0 0 0 0\n" for m in range(5))
        run = subprocess.run([str(work / "sf_sil_main")], input="0 0 0 0 0 0\n" + ticks,
                             capture_output=True, text=True)  # fmt: skip
        assert run.returncode == 0, run.stderr  # 4: the two instances differed
        rows = [ln.split() for ln in run.stdout.splitlines()]
        # three torques, status, flags, faults per tick; no fault, and the encoder offsets
        # move the torque (a driver that ignored its input would print rest torques)
        assert len(rows) == 5 and all(len(r) == 6 and r[5] == "0" for r in rows)
        assert rows[4][:3] != rows[0][:3]
    assert "VERIFIED" in (out / "verification.md").read_text(encoding="utf-8")
    assert "VERIFIED" in capsys.readouterr().out
    assert main(["codegen", "--robot", str(SLU), "--preset", "thesis-2link", "--out", "x"]) == 2
    assert "--preset/--params cannot be combined with --robot" in capsys.readouterr().err
    bare = Path(SLU).parent / "thesis-2link-dh.toml"  # no [design]
    assert main(["codegen", "--robot", str(bare), "--out", str(tmp_path / "y")]) == 2
    assert "no [design] table" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()
