"""``build_package(target="cortex-m4")``: the firmware kit in the package, built as shipped,
with its sizes, stack and interrupt budget in README and verification.md; the first
"% of 125 us" figure is the whole tick with the compensation when it is configured."""

from __future__ import annotations

import json
import os
import re
import shutil

import pytest

from servoforge.codegen.package import build_package
from servoforge.models.paramset import load_preset


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    for tool in ("arm-none-eabi-gcc", "qemu-arm", "make", "cmake"):
        if shutil.which(tool) is None:
            if os.environ.get("CI", "").lower() == "true":
                pytest.fail(f"{tool} not installed -- required under CI=true")
            pytest.skip(f"{tool} not installed")
    out = tmp_path_factory.mktemp("m4pkg")
    fr = load_preset("axis-b").friction
    res = build_package(
        load_preset("thesis-2link"), out, precision="single", target="cortex-m4",
        friction=(fr, fr), verify=False, m4_parts=True,
    )  # fmt: skip
    return out, res


def test_kit_files_shipped(package):
    out, res = package
    for rel in ("Makefile", "sf_ctrl.cmake", "toolchain-arm-none-eabi.cmake",
                "firmware/startup.c", "firmware/main.c", "firmware/board.h",
                "firmware/board_stub.c", "firmware/board_pil.c", "firmware/cortex_m4.ld",
                "firmware/CMakeLists.txt"):  # fmt: skip
        assert (out / rel).is_file(), rel
    assert "firmware" in res.files


def test_first_budget_figure_is_the_whole_tick_with_compensation(package):
    out, _ = package
    m = json.loads((out / "verification.json").read_text())
    c = m["cortex_m4"]
    assert c["compensation"] is True
    text = (out / "verification.md").read_text()
    first = re.search(r"~(\d+) cycles per step = (\d+\.\d) % of 125 us at 168 MHz", text)
    assert first is not None
    assert int(first.group(1)) == round(c["cycles"])
    assert float(first.group(2)) == round(100 * c["budget_fraction"], 1)
    line = text[: first.end()].splitlines()[-1]
    assert "with the LuGre compensation" in line
    assert set(c["parts"]) == {"FF model", "observers", "compensation", "interpolator"}
    assert all(v > 0 for v in c["parts"].values())


def test_stack_sizes_and_isr_budget_reported(package):
    out, _ = package
    m = json.loads((out / "verification.json").read_text())
    fw = m["firmware"]
    assert fw["cmake"] == "built" and fw["cmake_fw_elf"] == fw["fw_elf"]
    for e in ("sf_ctrl_init", "sf_ctrl_reset", "sf_ctrl_step", "SysTick_Handler"):
        assert fw["stack"][e]["total"] > 0
    assert fw["isr_stack"]["total"] == fw["isr_stack"]["handler"] + 108
    for doc in ("README.md", "verification.md"):
        text = (out / doc).read_text()
        assert "`sf_ctrl_step`:" in text and "worst case" in text
        assert "servo interrupt stack" in text and "servo interrupt time budget" in text
        assert ".text" in text and ".bss" in text
    assert "make CROSS=" in (out / "README.md").read_text()
