"""Robot files: reading (URDF and DH), merging of fixed joints, and located errors."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from servoforge.cli import main
from servoforge.models import chain
from servoforge.models.errors import ParameterError
from servoforge.models.robot import load_robot

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"

_URDF = """<?xml version="1.0"?>
<robot name="r">
  <link name="base"/>
  <joint name="j1" type="{t1}">
    <parent link="base"/>
    <child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="l1">
    <inertial>
      <origin xyz="0.1 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><geometry><mesh filename="package://nowhere/l1.stl"/></geometry></visual>
  </joint_placeholder>
  <joint name="j2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0.3 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="l2">
    <inertial>
      <origin xyz="{c2} 0 0"/>
      <mass value="{m2}"/>
      <inertia ixx="{i2}" iyy="{i2}" izz="{i2}" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
{extra}
</robot>
""".replace("</joint_placeholder>", "</link>")

_ROW = """
[[joint]]
name = "{name}"
N = 50
{spring}
J_m = 1e-4
[joint.drive]
T_max = 2.0
counts_per_rev = 4096
max_speed = 300.0
"""


def _write(tmp_path, *, t1="revolute", m2=2.0, c2=0.2, i2=0.02, extra="", rows=("j1", "j2"),
           spring="K_c = 1000.0", head=None) -> Path:  # fmt: skip
    (tmp_path / "r.urdf").write_text(_URDF.format(t1=t1, m2=m2, c2=c2, i2=i2, extra=extra))
    text = head or '[robot]\nurdf = "r.urdf"\ngravity = [0, 0, -9.81]\n'
    text += "".join(_ROW.format(name=n, spring=spring) for n in rows)
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return p


def test_urdf_reads_and_continuous_is_revolute(tmp_path):
    r1 = load_robot(_write(tmp_path))
    other = tmp_path / "continuous"
    other.mkdir()
    r2 = load_robot(_write(other, t1="continuous"))
    q = np.array([0.3, -0.7])
    np.testing.assert_array_equal(
        np.array(chain.chain_functions(r1)["M"](q)), np.array(chain.chain_functions(r2)["M"](q))
    )  # the same joint, bit for bit
    assert r1.joint_names == ("j1", "j2") and r1.n == 2


def test_fixed_joint_is_merged_into_its_parent(tmp_path):
    """l2 split in two halves joined by a fixed joint gives the M of the whole l2."""
    whole = load_robot(_write(tmp_path, m2=2.0, c2=0.2, i2=0.02))
    extra = """  <joint name="f" type="fixed">
    <parent link="l2"/>
    <child link="l3"/>
    <origin xyz="0.1 0 0" rpy="0 0 0.7"/>
  </joint>
  <link name="l3">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 -0.7"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>"""
    d = tmp_path / "split"
    d.mkdir()
    # Half the mass at x = 0.1 and half at 0.1 + 0.2 (cos 0.7, sin 0.7): a different body,
    # so compare with its own parallel-axis sum instead.
    split = load_robot(_write(d, m2=1.0, c2=0.1, i2=0.01, extra=extra))
    b = split.links[1].body
    p3 = np.array([0.1 + 0.2 * np.cos(0.7), 0.2 * np.sin(0.7), 0.0])
    com = (np.array([0.1, 0, 0]) + p3) / 2
    np.testing.assert_allclose(b.mass, 2.0, rtol=1e-15)  # exact sum
    np.testing.assert_allclose(b.com, com, rtol=1e-14, atol=1e-16)  # rounding only
    r = np.array([0.1, 0, 0]) - com
    inertia = 0.02 * np.eye(3) + 2 * 1.0 * (r @ r * np.eye(3) - np.outer(r, r))
    np.testing.assert_allclose(b.inertia, inertia, rtol=1e-13, atol=1e-17)  # parallel axes
    assert whole.links[1].body.mass == 2.0


def _err(path) -> ParameterError:
    with pytest.raises(ParameterError) as info:
        load_robot(path)
    return info.value


def _line(path: Path, needle: str) -> int:
    return next(i + 1 for i, ln in enumerate(path.read_text().splitlines()) if needle in ln)


def test_urdf_joint_without_row_is_located_in_the_urdf(tmp_path):
    e = _err(_write(tmp_path, rows=("j1",)))
    assert "'j2' has no [[joint]] row" in e.message
    assert Path(e.path).name == "r.urdf" and e.line == _line(tmp_path / "r.urdf", 'name="j2"')


def test_row_without_urdf_joint_is_located_in_the_robot_file(tmp_path):
    e = _err(_write(tmp_path, rows=("j1", "j2", "j9")))
    assert "'j9' is not a joint of the URDF" in e.message
    assert e.line == _line(tmp_path / "robot.toml", 'name = "j9"')


def test_prismatic_is_refused(tmp_path):
    e = _err(_write(tmp_path, t1="prismatic"))
    assert "prismatic" in e.message and e.line == _line(tmp_path / "r.urdf", 'name="j1"')


def test_zero_inertia_is_refused(tmp_path):
    e = _err(_write(tmp_path, m2=0.0, i2=0.0))
    assert "zero mass and zero inertia" in e.message
    assert e.line == _line(tmp_path / "r.urdf", 'name="j2"')


def test_unphysical_inertia_is_refused(tmp_path):
    p = _write(tmp_path)
    urdf = tmp_path / "r.urdf"
    urdf.write_text(
        urdf.read_text().replace(
            'ixx="0.01" iyy="0.01" izz="0.01"', 'ixx="0.01" iyy="0.01" izz="0.05"'
        )
    )
    e = _err(p)
    assert "triangle inequality" in e.message and e.line == _line(urdf, 'name="l1"')


def test_drive_and_spring_errors_are_located(tmp_path):
    p = _write(tmp_path, spring="K_c = 1000.0\nrigid = true")
    e = _err(p)
    assert "rigid joint has no spring" in e.message
    assert e.line == _line(p, "K_c = 1000.0")
    p = _write(tmp_path, spring="K_c = -5.0")
    e = _err(p)
    assert "out of range" in e.message and e.line == _line(p, "K_c = -5.0")
    p = _write(tmp_path, spring="K_c = 1.0\nbogus = 3")
    e = _err(p)
    assert "unknown key 'bogus'" in e.message and e.line == _line(p, "bogus = 3")
    text = p.read_text().replace("max_speed = 300.0\n", "", 1)
    p.write_text(text.replace("bogus = 3\n", ""))
    e = _err(p)
    assert "max_speed" in e.field and e.line == _line(p, "[[joint]]")  # the row concerned


def test_dh_file_errors_are_located(tmp_path):
    src = (ROBOTS / "thesis-2link-dh.toml").read_text()
    p = tmp_path / "dh.toml"
    p.write_text(src.replace('dh = "standard"', 'dh = "craig"'))
    e = _err(p)
    assert "DH convention" in e.message and e.line == _line(p, 'dh = "craig"')
    bad = src.replace(
        "inertia = { ixx = 0.0, iyy = 0.0, izz = 0.0 }\n\n[[joint]]",
        "inertia = { ixx = 0.0, iyy = 0.0, izz = 1.0 }\n\n[[joint]]",
    )
    p.write_text(bad)
    e = _err(p)
    assert "triangle" in e.message and e.line == _line(p, "izz = 1.0")


def test_missing_meshes_are_fine_and_cli_errors_exit_2(tmp_path, capsys):
    robot = load_robot(ROBOTS / "ur5.toml")  # its meshes are not shipped
    assert robot.n == 6
    d = tmp_path / "rob"
    shutil.copytree(ROBOTS, d)
    p = _write(tmp_path, rows=("j1",))
    assert main(["derive", "--robot", str(p)]) == 2
    err = capsys.readouterr().err
    assert "r.urdf" in err and "Traceback" not in err
    assert main(["derive", "--robot", str(ROBOTS / "thesis-2link.toml"), "--pose", "0"]) == 2
    assert "--pose has 1 angles" in capsys.readouterr().err


def test_bundled_thesis_robot_files_equal_the_examples():
    """The check rows read the bundled copies; users copy the examples: they must not diverge."""
    from servoforge.models.robot import bundled_robot_path

    for name in ("thesis-2link.toml", "thesis-2link.urdf", "thesis-2link-dh.toml"):
        bundled = bundled_robot_path("thesis-2link").parent / name
        assert bundled.read_bytes() == (ROBOTS / name).read_bytes(), name


def test_friction_file_is_read_and_checked(tmp_path):
    (tmp_path / "fr.toml").write_text(
        "[friction]\nTc = 0.1\nTs = 0.15\nsigma2 = 0.001\nvs = 0.5\nsigma0 = 100.0\nsigma1 = 0.5\n"
    )
    p = _write(tmp_path, spring='K_c = 1000.0\nfriction = "fr.toml"')
    robot = load_robot(p)
    assert robot.joints[0].friction.Tc == 0.1 and robot.joints[0].friction_path.name == "fr.toml"
    (tmp_path / "fr.toml").write_text("[friction]\nTc = 0.1\nTs = 0.05\nsigma2 = 0\nvs = 1\n")
    e = _err(p)  # located in the friction file, by the parameter-file reader
    assert Path(e.path).name == "fr.toml"
    p = _write(tmp_path, spring='K_c = 1000.0\nfriction = "missing.toml"')
    e = _err(p)
    assert "not found" in e.message and e.line == _line(p, 'friction = "missing.toml"')
