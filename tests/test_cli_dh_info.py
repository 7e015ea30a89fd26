"""``kinchain dh`` and ``kinchain info``."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kinchain
import kinchain.cli as cli
from kinchain.kinematics.dh import DHRobot


@pytest.fixture(autouse=True)
def _only_existing_commands(monkeypatch):
    # register only the command modules present on this branch (others arrive with their merges)
    import importlib.util

    mods = tuple(m for m in cli.COMMAND_MODULES if importlib.util.find_spec(f"kinchain.cli.{m}"))
    monkeypatch.setattr(cli, "COMMAND_MODULES", mods)


def run(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_dh_table_shows_units_offsets_transforms_and_check(capsys):
    rc, out, err = run(capsys, "dh", "ur5")
    assert rc == 0 and err == ""
    assert "modified (Craig)" in out and "[rad]" in out and "[m]" in out
    assert "joint offsets" in out and "T_s0" in out and "T_nb" in out
    assert "max position error" in out and "notes:" in out
    assert "0.425" in out and "-π/2" in out


def test_dh_standard_csv_parses_and_matches_python(capsys):
    rc, out, _ = run(capsys, "dh", "puma560", "--convention", "standard", "--format", "csv")
    assert rc == 0
    lines = out.strip().splitlines()
    assert lines[0] == "i,joint,type,theta_i_rad,d_i_m,a_i_m,alpha_i_rad,variable"
    vals = np.array([[float(x) for x in ln.split(",")[3:7]] for ln in lines[1:]])
    from kinchain.kinematics.derive import derive_dh

    r = derive_dh(kinchain.load("puma560"), "standard").robot
    np.testing.assert_array_equal(vals, np.c_[r.theta, r.d, r.a, r.alpha])


def test_dh_json_and_yaml(capsys):
    rc, out, _ = run(capsys, "dh", "rrrp", "--format", "json")
    assert rc == 0
    data = json.loads(out)
    assert data["convention"] == "modified" and data["units"] == {"length": "m", "angle": "rad"}
    assert [r["type"] for r in data["rows"]][-1] == "prismatic" and data["rows"][-1][
        "variable"
    ] == "d_4"
    assert data["self_check"]["position_error_m"] < 1e-9
    np.testing.assert_array_equal(np.array(data["base"]), np.eye(4))
    rc, out, _ = run(capsys, "dh", "rrrp", "--format", "yaml")
    assert (
        rc == 0
        and out.startswith('name: "rrrp"')
        and "  - i: 4" in out
        and 'variable: "d_4"' in out
    )
    try:
        import yaml  # type: ignore[import-untyped]
    except ImportError:
        return
    parsed = yaml.safe_load(out)
    assert parsed["rows"][1]["alpha"] == pytest.approx(np.pi / 2)


def test_dh_degrees(capsys):
    rc, out, _ = run(capsys, "dh", "ur5", "--degrees")
    assert rc == 0 and "[deg]" in out and "-90" in out


def test_dh_writes_a_description_that_reproduces_the_robot(capsys, tmp_path):
    path = tmp_path / "ur5_dh.toml"
    rc, _out, err = run(capsys, "dh", "ur5", "-o", str(path))
    assert rc == 0 and f"wrote {path}" in err
    model = kinchain.load_description(path)
    assert isinstance(model, DHRobot)
    q = np.random.default_rng(0).uniform(-3, 3, size=(20, 6))
    np.testing.assert_allclose(model.fk(q), kinchain.load("ur5").fk(q), atol=1e-12)
    # and the file's own table derives to itself
    rc, out2, _ = run(capsys, "dh", str(path), "--format", "json")
    assert (
        rc == 0
        and json.loads(out2)["rows"]
        == json.loads(run(capsys, "dh", "ur5", "--format", "json")[1])["rows"]
    )


def test_dh_errors_are_one_line(capsys):
    rc, _, err = run(capsys, "dh", "no_such_robot")
    assert rc == 2 and err.count("\n") == 1 and err.startswith("kinchain: error:")
    rc, _, err = run(capsys, "dh", "ur5", "--samples", "-1")
    assert rc == 2 and "samples" in err
    rc, _out, err = run(capsys, "dh", "ur5", "-o", "/nonexistent_dir/x.toml")
    assert rc == 2 and err.startswith("kinchain: error:")


def test_info_planar3r_task(capsys):
    rc, out, _ = run(capsys, "info", "planar3r", "--task", "xy")
    assert rc == 0
    assert "3 DOF" in out and "joint1" in out and "revolute" in out
    assert (
        "r = 2" in out
        and "kinematically redundant" in out
        and "degree of redundancy n - r = 1" in out
    )
    assert "arm type: other" in out
    rc, out, _ = run(capsys, "info", "planar3r", "--task", "xy,yaw")
    assert rc == 0 and "non-redundant" in out


def test_info_ur5_and_panda(capsys):
    rc, out, _ = run(capsys, "info", "ur5")
    assert rc == 0 and "arm type: articulated" in out and "spherical wrist: no" in out
    assert "[-6.283, 6.283] rad" in out
    rc, out, _ = run(capsys, "info", "panda", "--task", "pose")
    assert rc == 0 and "intrinsically redundant (n > m): yes" in out and "n - r = 1" in out
    rc, out, err = run(capsys, "info", "panda", "--task", "xyzq")
    assert rc == 2 and "unknown task component" in err


def test_info_of_a_urdf_without_joints(capsys, tmp_path):
    # a tree of one fixed-only chain: DOF 0, reported, not an IndexError traceback
    path = tmp_path / "still.urdf"
    path.write_text('<robot name="still"><link name="a"/><link name="b"/>'
                    '<joint name="f" type="fixed"><parent link="a"/><child link="b"/></joint></robot>')
    rc, out, err = run(capsys, "info", str(path))
    assert rc == 0, err
    assert "robot: still (), 0 DOF" in out
    assert "task: deficient (n < r): 0 joints for 6 task components" in out


def test_dh_output_does_not_overwrite_its_input_without_force(tmp_path, capsys):
    import kinchain

    src = tmp_path / "arm.toml"
    kinchain.save_description(kinchain.robots.get("rrrp"), src)
    before = src.read_text()
    rc, _, err = run(capsys, "dh", str(src), "-o", str(src))
    assert rc == 2 and "refusing to overwrite" in err
    assert src.read_text() == before
    rc, _, _ = run(capsys, "dh", str(src), "-o", str(src), "--force")
    assert rc == 0
    assert kinchain.load_description(src).dof == 4


def test_info_with_a_tip_puts_the_chain_first_and_summarises_the_tree(capsys):
    # TIAGo's URDF printed its whole tree (78 links, 26 candidate chains: 135 lines) before the
    # chain asked for
    from kc_helpers import example_robots_dir

    robots = example_robots_dir()
    if robots is None:
        pytest.skip("example-robot-data (test extra) missing")
    urdf = str(robots / "tiago_description/robots/tiago.urdf")
    rc, out, _ = run(capsys, "info", urdf, "--tip", "wrist_ft_tool_link", "--samples", "20")
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == "robot: tiago (PRRRRRRR), 8 DOF"
    assert "arm_7_joint" in out and "base_antenna_left_link" not in out
    tree = [ln for ln in lines if ln.startswith("URDF tree:")]
    assert len(tree) == 1 and lines[-1] == tree[0]
    assert "78 links" in tree[0] and "26 candidate chains" in tree[0]
    assert "this one base_footprint -> wrist_ft_tool_link" in tree[0] and "--tree" in tree[0]
    assert len(lines) < 40
    rc, full, _ = run(capsys, "info", urdf, "--tip", "wrist_ft_tool_link", "--samples", "20", "--tree")
    assert rc == 0 and full.startswith(out.rsplit("\n", 2)[0])  # the same chain first
    assert "base_antenna_left_link" in full and "candidate chains (base -> tip" in full
    # without --tip: the tree, so that a tip can be chosen
    rc, out, _ = run(capsys, "info", urdf)
    assert rc == 0 and "several tips" in out and "base_antenna_left_link" in out


def test_info_of_a_single_chain_urdf_shows_its_tree_after_the_chain(capsys, tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text('<robot name="arm"><link name="a"/><link name="b"/>'
                    '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
                    '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    rc, out, _ = run(capsys, "info", str(path), "--samples", "5")
    assert rc == 0
    assert out.index("joints (at q = 0):") < out.index("URDF tree:") < out.index("leaves: b")
