"""`kinchain check` and `kinchain export`, and --base/--tip/--xacro-arg for URDF robots."""

from __future__ import annotations

import argparse
import importlib.util
import warnings

import numpy as np
import pytest

import kinchain
import kinchain.urdf as ku
from kinchain import cli
from kinchain.cli import _common

from .conftest import DATA, joint_xml, robot_xml


@pytest.fixture(autouse=True)
def _available_commands(monkeypatch):
    mods = tuple(m for m in cli.COMMAND_MODULES if importlib.util.find_spec(f"kinchain.cli.{m}"))
    assert {"check_cmd", "export_cmd"} <= set(mods)
    monkeypatch.setattr(cli, "COMMAND_MODULES", mods)


def run(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_check_clean_file(capsys, tmp_path):
    p = tmp_path / "ok.urdf"
    p.write_text(robot_xml(["a", "b"], [joint_xml("j", "continuous", "a", "b", axis="0 0 1")]))
    rc, out, err = run(capsys, "check", str(p))
    assert rc == 0 and out.strip() == f"{p}: 0 errors, 0 warnings" and err == ""


def test_check_warnings_only(capsys):
    rc, out, _ = run(capsys, "check", str(DATA / "test_robot.urdf"))
    assert rc == 0
    assert out.count("warning: joint") == 3 and "0 errors, 3 warnings" in out
    rc, _, _ = run(capsys, "check", "--strict", str(DATA / "test_robot.urdf"))
    assert rc == 1


def test_check_lists_every_problem_with_lines(capsys, tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text(
        '<robot name="r">\n'
        '<link name="a"/>\n'
        '<link name="a"/>\n'
        '<link name="lonely"/>\n'
        '<joint name="j1" type="hinge"><parent link="a"/><child link="b"/></joint>\n'
        '<joint name="j2" type="revolute"><parent link="a"/><child link="ghost"/>'
        '<axis xyz="0 0 0"/></joint>\n'
        '<joint name="j3" type="revolute"><parent link="a"/><child link="c"/>'
        '<origin xyz="nan 0 0"/><axis xyz="0 3 0"/><limit lower="0" upper="1"/>'
        '<mimic joint="j3"/></joint>\n'
        '<link name="c"/>\n'
        "</robot>\n"
    )
    rc, out, err = run(capsys, "check", str(p))
    assert rc == 1 and err == ""
    lines = out.strip().splitlines()
    expected = [
        f"{p}:3: error: link 'a': duplicate link name (first at line 2)",
        f"{p}:5: error: joint 'j1': unknown joint type 'hinge'",
        f"{p}:6: error: joint 'j2': the axis [0.0, 0.0, 0.0] is zero",
        f"{p}:6: warning: joint 'j2': a revolute joint without <limit>",
        f"{p}:5: error: joint 'j1': the child link 'b' is not defined",
        f"{p}:6: error: joint 'j2': the child link 'ghost' is not defined",
        f"{p}:7: error: joint 'j3': <origin xyz=\"nan 0 0\">: expected finite numbers, got 'nan'",
        f"{p}:7: warning: joint 'j3': the axis [0.0, 3.0, 0.0] has length 3",
        f"{p}:7: error: joint 'j3': mimics itself",
        f"{p}:1: error: <robot>: several root links ['a', 'lonely']",
    ]
    for e in expected:
        assert any(line.startswith(e) for line in lines), (e, lines)
    assert len(lines) == len(expected) + 1
    assert lines[-1] == f"{p}: 8 errors, 2 warnings"


def test_check_malformed_xml(capsys, tmp_path):
    p = tmp_path / "cut.urdf"
    p.write_text('<robot name="r">\n<link name="a">\n')
    rc, out, _ = run(capsys, "check", str(p))
    assert rc == 1 and f"{p}:3: error: <xml>: malformed XML" in out


def test_check_chain_selection(capsys):
    rc, out, _ = run(capsys, "check", str(DATA / "test_robot.urdf"), "--tip", "link4")
    assert rc == 0 and "chain link1 -> link4: 2 DOF (joint2, joint3)" in out
    rc, out, _ = run(
        capsys, "check", str(DATA / "test_robot.urdf"), "--base", "link3", "--tip", "link2"
    )
    assert rc == 1 and "error: chain:" in out and "not below" in out


def test_check_with_a_chain_reads_the_file_once(capsys, monkeypatch):
    from kinchain.urdf import parse

    reads = []
    real = parse.read_urdf_text

    def counted(*args, **kwargs):
        reads.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(parse, "read_urdf_text", counted)
    rc, out, _ = run(capsys, "check", str(DATA / "test_robot.urdf"), "--tip", "link4")
    assert rc == 0 and "chain link1 -> link4: 2 DOF" in out
    assert len(reads) == 1  # one read (and, for xacro, one expansion) serves check and chain


def test_check_refuses_non_urdf_and_missing_files(capsys):
    rc, _, err = run(capsys, "check", "ur5")
    assert rc == 2 and err.startswith("kinchain: error:") and err.count("\n") == 1
    rc, _, err = run(capsys, "check", "nowhere.urdf")
    assert rc == 2 and "no such file" in err


def test_export_builtin_and_dh(capsys, tmp_path):
    for name in ("ur5", "puma560"):
        out_path = tmp_path / f"{name}.urdf"
        rc, _, err = run(capsys, "export", name, "-o", str(out_path))
        assert rc == 0 and f"wrote {out_path}" in err
        chain, back = kinchain.load(name), kinchain.load(out_path)
        q = np.linspace(-1, 1, chain.dof)
        np.testing.assert_allclose(back.fk(q), chain.fk(q), atol=1e-12)


def test_export_urdf_chain_with_tip_and_stdout(capsys, tmp_path):
    rc, out, err = run(
        capsys,
        "export",
        str(DATA / "test_robot.urdf"),
        "--tip",
        "link4",
        "-o",
        "-",
        "--name",
        "two_link",
    )
    assert rc == 0 and out.startswith("<?xml") and '<robot name="two_link">' in out
    assert err.count("kinchain: warning:") == 3  # the non-unit axes, one line each
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        back = ku.load_urdf(out)
    assert back.frame_names == ("link1", "link3", "link4")


def test_export_needs_a_tip_for_trees(capsys, tmp_path):
    rc, _, err = run(
        capsys, "export", str(DATA / "test_robot.urdf"), "-o", str(tmp_path / "x.urdf")
    )
    assert rc == 2 and "['link2', 'link4']" in err.splitlines()[-1]
    assert not (tmp_path / "x.urdf").exists()


def test_export_tree_expands_xacro(capsys, tmp_path):
    pytest.importorskip("xacro")
    out_path = tmp_path / "arm.urdf"
    rc, _, _ = run(
        capsys,
        "export",
        str(DATA / "arm.urdf.xacro"),
        "--tree",
        "--xacro-arg",
        "upper:=2.0",
        "--allow-xacro",
        "-o",
        str(out_path),
    )
    assert rc == 0
    robot = ku.parse_urdf(out_path)
    assert robot.joint("elbow").origin.xyz == (2.0, 0.0, 0.0)
    rc, _, err = run(capsys, "export", "ur5", "--tree", "-o", str(out_path))
    assert rc == 2 and "--tree is for URDF" in err


def test_common_robot_loading_with_base_tip_and_xacro_arg():
    p = argparse.ArgumentParser()
    _common.add_robot_argument(p)
    args = p.parse_args([str(DATA / "test_robot.urdf"), "--base", "link3", "--tip", "link4"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        chain = _common.load_robot(args)
        assert chain.frame_names == ("link3", "link4")
        assert _common.load_robot_model(args).frame_names == ("link3", "link4")
    if importlib.util.find_spec("xacro"):
        args = p.parse_args([str(DATA / "arm.urdf.xacro"), "--xacro-arg", "upper:=1.0", "--allow-xacro"])
        np.testing.assert_allclose(_common.load_robot(args).home[:3, 3], [1.4, 0, 0.1], atol=1e-15)


def test_check_output_is_in_line_order(capsys, tmp_path):
    p = tmp_path / "order.urdf"
    p.write_text(
        robot_xml(
            ["a", "b", "c"],
            [
                joint_xml("j1", "revolute", "a", "b", axis="0 3 0", limit=(-1, 1)),
                joint_xml("j2", "revolute", "b", "zz", axis="0 0 1"),
            ],
        )
        + "\n"
    )
    _, out, _ = run(capsys, "check", str(p))
    nums = [int(line.split(":")[1]) for line in out.splitlines()[:-1]]
    assert nums == sorted(nums) and len(nums) == 4, out


def test_export_tree_renames(capsys, tmp_path):
    out_path = tmp_path / "renamed.urdf"
    rc, _, _ = run(
        capsys,
        "export",
        str(DATA / "test_robot.urdf"),
        "--tree",
        "--name",
        "renamed",
        "-o",
        str(out_path),
    )
    assert rc == 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        robot = ku.parse_urdf(out_path)
    assert robot.name == "renamed" and robot.leaves == ("link2", "link4")
