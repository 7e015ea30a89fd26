"""Units in description files, ``kinchain info --json``, DH JSON keys, display rounding and the
geometric tolerance on real files (issue 17, items 2-4)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import kinchain
from kc_helpers import example_robots_dir
from kc_helpers import run_cli as run
from kinchain.description import DescriptionError, dumps_description, loads_description, read_units
from kinchain.kinematics.analysis import classify
from kinchain.kinematics.derive import derive_dh
from kinchain.kinematics.dh import DHRobot


def _data_file(package: str, *parts: str) -> Path:
    """A file of the rtb-data or example-robot-data package (both in the test extras)."""
    if package == "rtbdata":
        import importlib.util

        spec = importlib.util.find_spec("rtbdata")
        assert spec is not None and spec.origin is not None, "rtb-data is a test dependency"
        path = Path(spec.origin).parent.joinpath(*parts)
    else:
        root = example_robots_dir()
        assert root is not None, "example-robot-data is a test dependency"
        path = root.joinpath(*parts)
    assert path.is_file(), path
    return path


XARM7 = ("xarm_description", "urdf", "xarm7.urdf")
XARM6 = ("armer_xarm", "data", "xacro", "robots", "xarm6", "xarm6.xacro")
AL5D = ("xacro", "lynxmotion_al5d_description", "urdf", "al5d_robot.urdf")




# ------------------------------------------------------------------------------ item 2: units
DATASHEET = """
kind = "dh"
name = "sheet"
convention = "standard"
length_unit = "mm"
angle_unit = "deg"
tool = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 100], [0, 0, 0, 1]]

[[joints]]
a = 0
alpha = -90
d = 400
theta = 0
limits = [-185, 185]

[[joints]]
a = 250
alpha = 0
d = 0
theta = -90
limits = [-150, 150]

[[joints]]
type = "prismatic"
a = 0
alpha = 90
d = 10
theta = 0
limits = [0, 300]
"""


def test_units_are_applied_to_every_length_and_angle_field():
    r = loads_description(DATASHEET)
    deg = math.pi / 180
    np.testing.assert_allclose(r.a, [0, 0.25, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.d, [0.4, 0, 0.01], rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.alpha, [-90 * deg, 0, 90 * deg], rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.theta, [0, -90 * deg, 0], rtol=0, atol=1e-15)
    # revolute limits are angles, the prismatic limit a length
    np.testing.assert_allclose(r.limits, [[-185 * deg, 185 * deg], [-150 * deg, 150 * deg], [0, 0.3]])
    assert r.tool[2, 3] == pytest.approx(0.1) and r.tool[0, 0] == 1.0  # rotation untouched
    # the same robot written in SI reads back to the same FK
    si = loads_description(DATASHEET.replace('length_unit = "mm"', 'length_unit = "m"')
                           .replace("400", "0.4").replace("250", "0.25").replace("= 10\n", "= 0.01\n")
                           .replace("[0, 300]", "[0, 0.3]").replace("0, 0, 1, 100]", "0, 0, 1, 0.1]"))
    q = np.array([0.3, -0.2, 0.05])
    np.testing.assert_allclose(r.fk(q), si.fk(q), atol=1e-15)


def test_poe_units_point_screw_pitch_home(tmp_path):
    text = """
kind = "poe"
length_unit = "cm"
angle_unit = "deg"
M = [[1, 0, 0, 50], [0, 1, 0, 0], [0, 0, 1, 10], [0, 0, 0, 1]]
[[joints]]
axis = [0, 0, 1]
point = [0, 0, 0]
limits = [-90, 90]
[[joints]]
axis = [0, 0, 1]
point = [25, 0, 0]
pitch = 1.0
[[joints]]
screw = [0, 0, 1, 0, -50, 0]
[[joints]]
type = "prismatic"
axis = [0, 0, 2]
limits = [0, 20]
"""
    c = loads_description(text)
    assert isinstance(c, kinchain.Chain)
    np.testing.assert_allclose(c.home[:3, 3], [0.5, 0, 0.1])
    # point (25 cm on x) and pitch 1 cm/deg = 0.01 / (π/180) m/rad
    h = 0.01 / (math.pi / 180)
    np.testing.assert_allclose(c.screws[1], [0, 0, 1, 0, -0.25, h], atol=1e-15)
    np.testing.assert_allclose(c.screws[2], [0, 0, 1, 0, -0.5, 0], atol=1e-15)  # v of a revolute screw: cm
    np.testing.assert_allclose(c.screws[3], [0, 0, 0, 0, 0, 1])  # a slide's direction has no unit
    np.testing.assert_allclose(c.limits[0], np.radians([-90, 90]))
    np.testing.assert_allclose(c.limits[3], [0, 0.2])
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert read_units(path) == ("cm", "deg")


def test_unknown_unit_is_refused_with_file_and_line():
    with pytest.raises(DescriptionError, match=r"<string>:5: field 'length_unit'.*'mm'.*got 'furlong'"):
        loads_description(DATASHEET.replace('"mm"', '"furlong"'))
    with pytest.raises(DescriptionError, match="angle_unit"):
        loads_description(DATASHEET.replace('"deg"', '"grad"'))


@pytest.mark.parametrize("fmt", ["toml", "yaml"])
@pytest.mark.parametrize("name", ["puma560", "panda", "ur5", "rrrp", "rrprrr"])
def test_writing_in_other_units_reads_back(name, fmt):
    r = kinchain.load_model(name)
    text = dumps_description(r, fmt, length_unit="mm", angle_unit="deg")
    assert "mm" in text.splitlines()[0] and ("length_unit" in text)
    back = loads_description(text, fmt=fmt)
    q = np.random.default_rng(1).uniform(-1, 1, (20, r.dof))
    np.testing.assert_allclose(back.fk(q), r.fk(q), atol=1e-12)
    if r.limits is not None:
        np.testing.assert_allclose(back.limits, r.limits, rtol=1e-12)


def test_dh_degrees_mm_output_reads_back_and_info_echoes_the_units(capsys, tmp_path):
    out_file = tmp_path / "panda_mm.yaml"
    rc, out, _ = run(capsys, "dh", "panda", "--degrees", "--mm", "-o", out_file)
    assert rc == 0 and "a_{i-1} [mm]" in out and "[deg]" in out and "82.5" in out
    assert read_units(out_file) == ("mm", "deg")
    back = kinchain.load(out_file)
    q = np.linspace(-1, 1, 7)
    np.testing.assert_allclose(back.fk(q), kinchain.load("panda").fk(q), atol=1e-12)
    rc, out, _ = run(capsys, "info", out_file)
    assert "the file states mm, deg" in out
    assert "[-2.897, 2.897] rad = [-166, 166] deg" in out  # limits also in the file's unit
    rc, out, _ = run(capsys, "info", out_file, "--json")
    assert json.loads(out)["units"] == {"length": "m", "angle": "rad", "file": {"length": "mm", "angle": "deg"}}
    # JSON in the asked units, and says so
    rc, out, _ = run(capsys, "dh", "panda", "--degrees", "--mm", "--format", "json")
    data = json.loads(out)
    assert data["units"] == {"length": "mm", "angle": "deg"}
    assert data["rows"][3]["a_{i-1}"] == pytest.approx(82.5) and data["rows"][1]["alpha_{i-1}"] == pytest.approx(-90)


# ------------------------------------------------------------------------------ item 3: JSON
def test_dh_json_rows_carry_convention_indexed_keys(capsys):
    _rc, out, _ = run(capsys, "dh", "puma560", "--format", "json")
    mrow = json.loads(out)["rows"][3]
    assert mrow["a_{i-1}"] == mrow["a"] and mrow["alpha_{i-1}"] == mrow["alpha"]
    assert mrow["d_i"] == mrow["d"] and mrow["phi_i"] == mrow["theta"]
    assert "a_i" not in mrow
    _rc, out, _ = run(capsys, "dh", "puma560", "--format", "json", "--convention", "standard")
    srow = json.loads(out)["rows"][1]
    assert srow["a_i"] == srow["a"] == pytest.approx(0.4318) and srow["alpha_i"] == srow["alpha"]
    assert srow["theta_i"] == srow["theta"] and "a_{i-1}" not in srow


def test_text_rounds_urdf_residues_json_keeps_them(capsys, tmp_path):
    # a table whose second offset is a rounding residue of a real URDF (-4.9e-12 rad)
    r = DHRobot("modified", a=[0, 0.3, 0.2], alpha=[0, np.pi / 2, 0], d=[0.1, 3e-12, 0],
                theta=[0, -4.9e-12, 0])
    path = tmp_path / "resid.toml"
    kinchain.save_description(r, path)
    rc, out, _ = run(capsys, "dh", path)
    assert rc == 0 and "e-12" not in out and "q2" in out and "π/2" in out
    rc, out, _ = run(capsys, "dh", path, "--format", "json")
    rows = json.loads(out)["rows"]
    assert rows[1]["theta"] == pytest.approx(-4.9e-12, rel=1e-6)


def test_info_json_has_every_field_of_the_text(capsys):
    rc, out, _ = run(capsys, "info", "planar3r", "--task", "xy", "--json")
    assert rc == 0
    d = json.loads(out)
    red = d["redundancy"]
    assert (red["n"], red["m"], red["r"], red["degree_of_redundancy"], red["status"]) == (3, 3, 2, 1, "redundant")
    assert red["task"] == ["x", "y"] and red["planar"] is True and red["samples"] > 100
    assert isinstance(red["singular_count"], int) and isinstance(red["singular_examples"], list)
    assert d["classification"]["arm_type"] == "other" and "parallel" in d["classification"]["reason"]
    assert d["classification"]["spherical_wrist"] is False and d["classification"]["wrist_reason"]
    assert [j["name"] for j in d["joints"]] == ["joint1", "joint2", "joint3"]
    assert d["joints"][1]["point"] == [1.0, 0.0, 0.0] and d["joints"][0]["limits"] is None
    assert d["tree"] is None and d["units"]["file"] is None
    rc, out, _ = run(capsys, "info", "ur5", "--json")
    d = json.loads(out)
    assert d["joints"][0]["limits"] == pytest.approx([-2 * np.pi, 2 * np.pi])
    assert d["classification"]["arm_type"] == "articulated"


def test_info_json_of_a_urdf_tree(capsys):
    path = _data_file("erd", *XARM7)
    _rc, out, _ = run(capsys, "info", path, "--json")
    d = json.loads(out)
    assert d["tree"]["root"] == "world" and d["tree"]["chains"][0]["moving_joints"] == 7
    assert {"name", "type", "parent", "child", "axis", "limits"} <= set(d["tree"]["joints"][1])
    assert d["classification"]["arm_type"] == "articulated"


# ------------------------------------------------------------------------------ item 4: tolerances
def test_xarm_urdfs_with_rounded_right_angles_are_articulated(capsys):
    x7 = kinchain.load(_data_file("erd", *XARM7))
    c7 = classify(x7)
    assert c7.arm_type == "articulated" and c7.joints == (1, 2, 4), c7.reason
    x6 = kinchain.load(_data_file("rtbdata", *XARM6), allow_xacro=True)
    c6 = classify(x6)
    assert c6.arm_type == "articulated" and "⊥" in c6.reason, c6.reason
    # with a tolerance tighter than the files' rounding (3.7e-6 rad) they are not, and the
    # reason says how far from 90° the axes are instead of printing "90°"
    tight = classify(x6, tol=1e-7)
    assert tight.arm_type == "other"
    assert "outside the tolerance" in tight.reason and "at 90° (" not in tight.reason
    _rc, out, _ = run(capsys, "info", _data_file("rtbdata", *XARM6), "--geom-tol", "1e-7", "--allow-xacro")
    assert "arm type: other" in out
    _rc, out, _ = run(capsys, "info", _data_file("rtbdata", *XARM6), "--allow-xacro")
    assert "arm type: articulated" in out


def test_al5d_urdf_with_pi_to_nine_digits_derives(capsys):
    path = _data_file("rtbdata", *AL5D)
    chain = kinchain.load(path)
    res = derive_dh(chain)
    assert res.max_error < 1e-9
    assert any("within the geometric tolerance" in n for n in res.notes)
    rc, out, _err = run(capsys, "dh", path)
    assert rc == 0 and "self-check" in out
    # the tolerance is an option: with the exact decisions only, the DH singularity refuses
    with pytest.raises(kinchain.KinchainError, match="nearly parallel"):
        derive_dh(chain, geom_tol=1e-12)


def test_a_real_small_misalignment_is_not_snapped():
    # axis 3 tilted 1e-6 rad from axis 2 within their common plane (a calibrated robot; the DH
    # singularity): taking them as parallel would move the tip by ~4e-7 m, so the derivation
    # falls back to the exact common normal, which meets tol = 1e-9
    from kinchain.lie.se3 import screw_axis

    e = 1e-6
    tilted = np.array([np.sin(e), np.cos(e), 0.0])
    S = np.array([screw_axis([0, 0, 1], [0, 0, 0]), screw_axis([0, 1, 0], [0, 0, 0.3]),
                  screw_axis(tilted, [0.4, 0, 0.3]), screw_axis([1, 0, 0], [0.7, 0, 0.3])])
    M = np.eye(4)
    M[:3, 3] = [0.8, 0, 0.3]
    res = derive_dh(kinchain.Chain.from_poe(S, M))
    assert res.max_error < 1e-9
    assert not any("within the geometric tolerance" in n for n in res.notes)
