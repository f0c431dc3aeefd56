"""The firmware kit builds as shipped: plain ``make`` (host and Cortex-M4), ``make CROSS=``,
the replay driver with the target's ABI, the firmware example with make and with CMake, the
start-up (FPU, .data) on an emulated M4, and the stack figures.

The issue's defects (measured 6): ``CC ?=`` has no effect under GNU make (host ``cc`` got
``-mfpu``), ``sf_sil_main`` without ``$(ARCH)`` ("uses VFP register arguments"),
``find_library(m)`` NOTFOUND under a cross toolchain (firmware link fails on ``fmaxf``).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from servoforge.codegen import firmware
from servoforge.codegen.pil import QEMU_CMD
from servoforge.codegen.verify import library_for
from servoforge.models.paramset import load_preset


def _need(*tools: str) -> None:
    for tool in tools:
        if shutil.which(tool) is None:
            msg = f"{tool} not installed (apt-get install it; .ci/run does)"
            if os.environ.get("CI", "").lower() == "true":
                pytest.fail(msg + " -- required under CI=true")
            pytest.skip(msg)


@pytest.fixture(scope="module")
def libs(tmp_path_factory):
    ps = load_preset("thesis-2link")
    root = tmp_path_factory.mktemp("libs")
    return {p: library_for(ps, root / p, precision=p) for p in ("single", "double")}


def _package(lib, target: str, d: Path) -> Path:
    d.mkdir(parents=True)
    for src in lib.files:
        shutil.copy2(src, d / src.name)
    firmware.write_kit(lib, target, d)
    return d


def _make(d: Path, *args: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "-C", str(d), *args], capture_output=True, text=True, env=env)


def _elf_machine(path: Path) -> int:
    return int.from_bytes(path.read_bytes()[18:20], "little")  # e_machine: 40 ARM, 62 x86-64


def test_host_package_plain_make(libs, tmp_path):
    _need("gcc", "make")
    d = _package(libs["double"], "host", tmp_path / "pkg")
    r = _make(d)
    assert r.returncode == 0, r.stderr
    assert (d / "libsf_ctrl.a").exists()
    assert _make(d, "sf_sil_main").returncode == 0


def test_m4_plain_make_uses_the_cross_compiler(libs, tmp_path):
    """Plain ``make`` of the Cortex-M4 package: ARM objects (GNU make's predefined CC=cc made
    ``CC ?= arm-none-eabi-gcc`` a no-op before), even with CC/AR in the environment."""
    _need("arm-none-eabi-gcc", "make")
    d = _package(libs["single"], "cortex-m4", tmp_path / "pkg")
    env = {**os.environ, "CC": "cc", "AR": "ar"}
    r = _make(d, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "arm-none-eabi-gcc" in r.stdout
    assert _elf_machine(d / "sf_ctrl.o") == 40
    assert _elf_machine(d / "sf_kernels.o") == 40
    assert (d / "sf_ctrl.su").exists()  # -fstack-usage in the shipped flags


@pytest.mark.parametrize("opt", ["-O3", "-Os"])
@pytest.mark.parametrize("target", ["cortex-m4", "host"])
def test_make_at_other_optimization_levels(libs, tmp_path, opt, target):
    """``make OPT=-O3`` / ``-Os`` under the shipped strict flags: at -O3 arm-none-eabi-gcc 12
    flagged the finiteness check's dead tail loop (-Waggressive-loop-optimizations, an error
    under -Werror), so the M4 kit built only at the -O2 it was tested with."""
    _need("arm-none-eabi-gcc" if target == "cortex-m4" else "gcc", "make")
    d = _package(libs["single"], target, tmp_path / "pkg")
    r = _make(d, f"OPT={opt}", "libsf_ctrl.a")
    assert r.returncode == 0, r.stdout + r.stderr
    assert _elf_machine(d / "sf_ctrl.o") == (40 if target == "cortex-m4" else 62)


@pytest.mark.parametrize("flag", ["-ffast-math", "-Ofast", "-ffinite-math-only"])
def test_fast_math_build_is_refused(libs, tmp_path, flag):
    """The NaN/Inf checks (``x - x``) need IEEE arithmetic; a fast-math build would compile
    them away and pass every non-finite value: both C files stop with a message instead."""
    _need("gcc", "make")
    d = _package(libs["double"], "host", tmp_path / "pkg")
    r = _make(d, f"FPFLAGS=-ffp-contract=off {flag}", "libsf_ctrl.a")
    assert r.returncode != 0
    assert "build without -ffast-math" in r.stdout + r.stderr
    for src in ("sf_ctrl.c", "sf_kernels.c"):
        assert "#error" in (d / src).read_text()


def test_m4_make_cross_overrides_the_toolchain(libs, tmp_path):
    _need("make")
    d = _package(libs["single"], "cortex-m4", tmp_path / "pkg")
    r = _make(d, "CROSS=/nonexistent/xyz-")
    assert r.returncode != 0
    assert "/nonexistent/xyz-gcc" in r.stdout + r.stderr


def test_m4_sil_main_links_with_the_target_abi(libs, tmp_path):
    """``sf_sil_main`` gets ``$(ARCH)``: without it the link fails with "uses VFP register
    arguments" (hard-float library, soft-float driver)."""
    _need("arm-none-eabi-gcc", "make")
    d = _package(libs["single"], "cortex-m4", tmp_path / "pkg")
    r = _make(d, "sf_sil_main")
    assert r.returncode == 0, r.stdout + r.stderr
    assert _elf_machine(d / "sf_sil_main") == 40


def test_m4_firmware_with_make_and_cmake(libs, tmp_path):
    """The example links for the Cortex-M4F with the package's Makefile and with CMake and
    the shipped toolchain file (libm by name: ``find_library(m)`` found none there)."""
    _need("arm-none-eabi-gcc", "make", "cmake")
    lib = libs["single"]
    d = _package(lib, "cortex-m4", tmp_path / "pkg")
    r = _make(d, "firmware", "pil")
    assert r.returncode == 0, r.stdout + r.stderr
    cm = subprocess.run(
        "cmake -S firmware -B build && cmake --build build",
        shell=True, cwd=d, capture_output=True, text=True,
    )  # fmt: skip
    assert cm.returncode == 0, cm.stdout + cm.stderr
    mk, cmk = (
        firmware.elf_sizes(d / "firmware" / "fw.elf"),
        firmware.elf_sizes(d / "build" / "fw.elf"),
    )
    assert mk == cmk  # same sources, flags and link: the same image
    assert (d / "build" / "fw_pil.elf").exists()
    # the image holds the vector table at 0 with the stack top and the reset handler
    syms = subprocess.run(
        ["arm-none-eabi-nm", str(d / "firmware" / "fw.elf")], capture_output=True, text=True
    ).stdout
    addr = {
        m.group(2): int(m.group(1), 16) for m in re.finditer(r"^([0-9a-f]+) \w (\S+)$", syms, re.M)
    }
    assert addr["fw_vectors"] == 0
    assert addr["_estack"] == 0x20000000 + 128 * 1024
    # libm is linked (the kernels call sinf/cosf/expf/fmaxf)
    assert any(n in addr for n in ("sinf", "cosf", "fmaxf"))


def test_cmake_snippet_links_libm_by_name(libs):
    text = firmware.cmake_snippet(libs["single"])
    assert "target_link_libraries(sf_ctrl PUBLIC m)" in text
    assert "find_library(" not in text.replace("find_library()", "")


def _qemu_run(elf: Path, text: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*QEMU_CMD, str(elf)], input=text, capture_output=True, text=True, timeout=timeout
    )


def test_startup_boots_in_qemu_and_enables_the_fpu(libs, tmp_path):
    """The PIL image boots in mps2-an386 and answers one line per tick with the torques of
    the host build; the same image with the CPACR write removed never answers (the first FPU
    instruction traps into Default_Handler)."""
    _need("arm-none-eabi-gcc", "make", "qemu-system-arm")
    lib = libs["single"]
    d = _package(lib, "cortex-m4", tmp_path / "pkg")
    assert _make(d, "pil").returncode == 0
    enc, cmd = (1251645, -834430), (1251645, -834430)
    lines = [f"{enc[0]} {enc[1]} {cmd[0]} {cmd[1]}"]
    lines += [f"{enc[0]} {enc[1]} 1 {cmd[0] + 40} {cmd[1] - 40} 0"]
    lines += [f"{enc[0] + k} {enc[1] - k} 0 0 0 0" for k in range(1, 8)]
    r = _qemu_run(d / "firmware" / "fw_pil.elf", "\n".join(lines) + "\nq\n")
    assert r.returncode == 0, r.stderr
    out = r.stdout.split("\n")[:-1]
    assert len(out) == 8 and all(len(ln.split()) == 5 for ln in out)
    # host twin: the same library built for the host with the replay driver
    h = tmp_path / "host"
    h.mkdir()
    exe = h / "sil"
    subprocess.run(
        ["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-I", str(lib.directory),
         str(lib.sil_main), *map(str, lib.sources), "-lm", "-o", str(exe)],
        check=True,
    )  # fmt: skip
    host_in = [lines[0]] + [" ".join(ln.split()[:5]) + " 0 0 " + ln.split()[5] for ln in lines[1:]]
    hr = subprocess.run([str(exe)], input="\n".join(host_in) + "\n", capture_output=True, text=True)
    t_m4 = np.array(
        [[np.array([int(w, 16)], dtype=np.uint32).view(np.float32)[0] for w in ln.split()[:2]]
         for ln in out], dtype=float,
    )  # fmt: skip
    t_host = np.array([[float(w) for w in ln.split()[:2]] for ln in hr.stdout.splitlines()])
    # newlib vs glibc sinf/cosf (an ulp) through a 2.23 N m torque: float32 rounding level
    np.testing.assert_allclose(t_m4, t_host, rtol=0, atol=1e-5)
    # no FPU access: the start-up without its CPACR write hangs in the fault handler
    src = (d / "firmware" / "startup.c").read_text()
    assert "FW_SCB_CPACR |= 0xFu << 20;" in src
    (d / "firmware" / "startup.c").write_text(src.replace("FW_SCB_CPACR |= 0xFu << 20;", ""))
    assert _make(d, "pil").returncode == 0
    with pytest.raises(subprocess.TimeoutExpired):
        _qemu_run(d / "firmware" / "fw_pil.elf", "\n".join(lines) + "\nq\n", timeout=3.0)


def test_stack_report_matches_fstack_usage_and_reaches_libm(libs, tmp_path):
    """The disassembly frames equal GCC's -fstack-usage for every function of the library
    (independent twins); through them the worst case of sf_ctrl_step reaches into newlib."""
    _need("arm-none-eabi-gcc", "make")
    d = _package(libs["single"], "cortex-m4", tmp_path / "pkg")
    assert _make(d, "firmware").returncode == 0
    elf = d / "firmware" / "fw.elf"
    frames, _calls, _unknown = firmware._disassembly_frames(elf)
    su = firmware._su_frames(d)
    compared = 0
    for name, (b, qual) in su.items():
        if name in frames and qual == "static":
            assert frames[name] == b, name
            compared += 1
    assert compared >= 10
    rep = firmware.stack_report(elf, d, ["sf_ctrl_step", "SysTick_Handler"])
    step = rep.entries["sf_ctrl_step"]
    chain = [f for f, _ in step["chain"]]
    assert chain[:2] == ["sf_ctrl_step", "sf_k_tick"]
    assert any(not f.startswith("sf_") for f in chain)  # into the C library
    assert step["total"] == sum(b for _, b in step["chain"])
    assert step["total"] > su["sf_ctrl_step"][0] + su["sf_k_tick"][0]
    isr = rep.entries["SysTick_Handler"]
    assert isr["total"] >= step["total"] + su["SysTick_Handler"][0]
    assert not step["note"]  # no recursion or indirect call on the path
