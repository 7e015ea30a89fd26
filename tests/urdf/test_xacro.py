"""xacro files: expanded with the optional `xacro` package, arguments passed through."""

from __future__ import annotations

import builtins
import sys

import numpy as np
import pytest

import kinchain
import kinchain.urdf as ku
from kinchain import KinchainError

from .conftest import DATA

ARM = DATA / "arm.urdf.xacro"


def test_xacro_expands_with_defaults():
    pytest.importorskip("xacro")
    chain = kinchain.load(ARM, allow_xacro=True)
    assert chain.frame_names == ("base", "upper_arm", "forearm", "hand")
    np.testing.assert_allclose(chain.home[:3, 3], [0.9, 0, 0.1], atol=1e-15)
    np.testing.assert_allclose(chain.limits[0], [-np.pi, np.pi])


def test_xacro_arguments():
    pytest.importorskip("xacro")
    chain = kinchain.load(ARM, xacro_args={"upper": "1.25"}, allow_xacro=True)
    np.testing.assert_allclose(chain.fk([np.pi / 2, 0])[:3, 3], [0, 1.65, 0.1], atol=1e-12)
    robot = ku.parse_urdf(ARM, xacro_args={"upper": "1.25"}, allow_xacro=True)
    assert robot.link("upper_arm").visuals[0].geometry.size == (1.25, 0.05, 0.05)


def test_xacro_error_is_one_line(tmp_path):
    pytest.importorskip("xacro")
    p = tmp_path / "bad.xacro"
    p.write_text(
        '<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<link name="${undefined_property}"/></robot>'
    )
    with pytest.raises(
        KinchainError, match=r"bad.xacro: xacro failed: .*undefined_property"
    ) as exc:
        ku.parse_urdf(p, allow_xacro=True)
    assert "\n" not in str(exc.value)


def test_xacro_with_a_dtd_is_refused_before_xacro(tmp_path):
    p = tmp_path / "evil.urdf.xacro"
    p.write_text(
        '<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'
        '<robot name="&x;"/>'
    )
    with pytest.raises(KinchainError, match="DOCTYPE"):
        ku.parse_urdf(p, allow_xacro=True)


def test_missing_xacro_says_what_to_install(monkeypatch):
    real_import = builtins.__import__

    def no_xacro(name, *args, **kwargs):
        if name == "xacro":
            raise ImportError("No module named 'xacro'")
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "xacro", raising=False)
    monkeypatch.setattr(builtins, "__import__", no_xacro)
    with pytest.raises(
        KinchainError, match=r"needs xacro, which is not installed: pip install 'kinchain\[xacro\]'"
    ):
        kinchain.load(ARM, allow_xacro=True)


def test_xacro_args_for_a_plain_urdf_are_refused():
    with pytest.raises(KinchainError, match=r"not \.xacro"):
        ku.parse_urdf(DATA / "test_robot.urdf", xacro_args={"a": "1"})


def test_find_package_without_ros(tmp_path, monkeypatch):
    pytest.importorskip("xacro")
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    pkg = tmp_path / "src" / "my_robot_description"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "urdf" / "parts.xacro").write_text(
        '<robot xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<xacro:property name="reach" value="0.75"/></robot>'
    )
    main = pkg / "urdf" / "robot.urdf.xacro"
    main.write_text(
        '<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<xacro:include filename="$(find my_robot_description)/urdf/parts.xacro"/>'
        '<link name="a"/><link name="b"/>'
        '<joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
        '<origin xyz="${reach} 0 0"/></joint></robot>'
    )
    assert kinchain.load(main, allow_xacro=True).home[0, 3] == 0.75
    main.write_text(main.read_text().replace("$(find my_robot_description)", "$(find nowhere_pkg)"))
    with pytest.raises(KinchainError, match=r"xacro failed: \$\(find nowhere_pkg\): no folder"):
        kinchain.load(main, allow_xacro=True)
