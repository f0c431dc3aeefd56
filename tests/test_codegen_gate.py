"""``servoforge codegen``'s verification gate: criteria, exit 3, the NOT-VERIFIED marks.

Measured case 1 of the issue: ``f_gLOB = 1e6`` exited 0 and shipped a library whose own SIL
saturated 4588 of 4800 ticks, tracked to 0.995 rad and differed by 1.31 rad single vs double.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from servoforge.cli import main
from servoforge.codegen.library import compile_library
from servoforge.codegen.sil import ST_SAT_L, ST_SAT_U, CLibrary
from servoforge.codegen.verify import library_for
from servoforge.models.paramset import load_parameter_file, load_preset, preset_path


def _params(tmp_path, name, edit) -> str:
    text = preset_path("thesis-2link").read_text()
    p = tmp_path / name
    p.write_text(edit(text))
    return str(p)


def _marks(out):
    m = json.loads((out / "verification.json").read_text())
    readme = (out / "README.md").read_text().splitlines()[0]
    header = (out / "sf_ctrl.h").read_text().splitlines()[2]
    params = (out / "sf_params.h").read_text().splitlines()[2]
    return m, readme, header, params


def test_failing_design_exits_3_and_is_marked(tmp_path, capsys):
    """Measured case 1: f_gLOB = 1e6."""
    p = _params(tmp_path, "glob.toml", lambda t: t.replace("f_gLOB = 100.0", "f_gLOB = 1e6"))
    assert "f_gLOB = 1e6" in open(p).read()
    out = tmp_path / "pkg"
    assert main(["codegen", "--params", p, "--quiet", "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "NOT-VERIFIED" in err and "FAIL no-saturation" in err
    m, readme, header, params = _marks(out)  # the package is written, and marked
    assert m["verified"] is False and m["skipped"] is False and not m["accepted_unverified"]
    failed = {c["name"] for c in m["criteria"] if c["gated"] and not c["passed"]}
    assert {"no-saturation", "tracking", "single-vs-double"} <= failed
    assert "NOT-VERIFIED" in readme and "NOT-VERIFIED" in header and "NOT-VERIFIED" in params
    vmd = (out / "verification.md").read_text()
    assert "## Acceptance criteria" in vmd and "| FAIL |" in vmd
    for c in m["criteria"]:  # every criterion with its value and limit
        assert set(c) >= {"value", "limit", "passed", "gated"}


def test_accept_unverified_exits_0_with_the_marks_and_noise_gates(tmp_path):
    """T_noise_max set: the torque noise at rest gates (here far below the measured noise)."""
    p = _params(tmp_path, "noise.toml",
                lambda t: t.replace("[drive_L]\nT_max = 2.23", "[drive_L]\nT_max = 2.23\n"
                                    "T_noise_max = 1e-6"))  # fmt: skip
    assert load_parameter_file(p).get("drive_L").T_noise_max == 1e-6
    out = tmp_path / "pkg"
    code = main(["codegen", "--params", p, "--accept-unverified", "--quiet", "--out", str(out)])
    assert code == 0
    m, readme, header, _ = _marks(out)
    assert m["verified"] is False and m["accepted_unverified"] is True
    crit = {c["name"]: c for c in m["criteria"]}
    assert crit["noise-L"]["gated"] and not crit["noise-L"]["passed"]
    assert not crit["noise-U"]["gated"]  # reported only: no T_noise_max on U
    assert crit["stable"]["passed"] and crit["robust"]["passed"] and crit["robust"]["value"] < 1
    assert crit["no-saturation"]["passed"] and crit["tracking"]["passed"]
    assert "NOT-VERIFIED" in readme and "--accept-unverified" in header


def test_no_verify_is_marked_skipped(tmp_path):
    out = tmp_path / "pkg"
    assert main(["codegen", "--no-verify", "--quiet", "--out", str(out)]) == 0
    m, readme, header, _ = _marks(out)
    assert m["verified"] is False and m["skipped"] is True
    assert "NOT-VERIFIED (skipped)" in readme and "NOT-VERIFIED (skipped)" in header


def test_verify_section_overrides_and_refuses_bad_values(tmp_path, capsys):
    p = _params(tmp_path, "v.toml", lambda t: t + "\n[verify]\nrobust_Kc = 0.3\n")
    v = load_parameter_file(p).get("verify")
    assert v.robust_Kc == 0.3 and v.robust_Ja == 0.2 and v.track_err_max == 1e-4
    bad = _params(tmp_path, "bad.toml", lambda t: t + "\n[verify]\ntrack_err_max = -1\n")
    out = tmp_path / "o"
    assert main(["codegen", "--params", bad, "--quiet", "--out", str(out)]) == 2
    assert "track_err_max" in capsys.readouterr().err and not out.exists()


def test_mfc_saturation_sets_the_flags(tmp_path):
    """Measured case 4: the MFC limits its torque itself (T_ref = clamp(T_cmd)), so the API
    layer's comparison never fired: 99 982 of 100 000 ticks at +-2.23 N m, 0 flags."""
    ps = load_preset("thesis-2link")
    lib = library_for(ps, tmp_path / "lib")
    c = CLibrary(compile_library(lib, tmp_path / "lib" / "libsf.so"), lib).new()
    c.init([0, 0], [0, 0])
    outs = [c.step([3000 * k, -3000 * k]) for k in range(1, 6)]  # motors pushed away
    sat = [o for o in outs if np.any(np.abs(o.torque) == 2.23)]
    assert sat and all(o.faults == 0 for o in outs)
    for o in sat:
        for k, bit in enumerate((ST_SAT_L, ST_SAT_U)):
            assert bool(o.status & bit) == (abs(o.torque[k]) == 2.23)


@pytest.mark.parametrize("field", ["max_speed", "T_noise_max"])
def test_drive_fields_are_optional_and_positive(tmp_path, field, capsys):
    old = "[drive_U]\nT_max = 2.23"
    p = _params(tmp_path, "d.toml", lambda t: t.replace(old, f"{old}\n{field} = 0"))
    out = tmp_path / "o"
    assert main(["codegen", "--no-verify", "--params", p, "--quiet", "--out", str(out)]) == 2
    assert field in capsys.readouterr().err
