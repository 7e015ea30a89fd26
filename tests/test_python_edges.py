"""The Python rough edges of issue 17 (item 5): importable short submodules, lazy subpackages,
the tabular DHRobot repr, type hints, the from_poe normalisation warning, name suggestions and
the `kinchain robots` descriptions."""

from __future__ import annotations

import inspect
import subprocess
import sys
import typing
import warnings

import numpy as np
import pytest

import kinchain
from kinchain import robots
from kinchain._validation import did_you_mean


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_short_submodules_are_importable_and_are_the_lie_modules():
    out = _python(
        "import kinchain.coords, kinchain.se3, kinchain.so3\n"
        "from kinchain.coords import quat_from_matrix\n"
        "import kinchain, kinchain.lie\n"
        "print(kinchain.coords is kinchain.lie.coords, kinchain.se3 is kinchain.lie.se3,"
        " kinchain.so3 is kinchain.lie.so3)"
    )
    assert out.split() == ["True", "True", "True"]


def test_calibration_urdf_plot_come_with_import_kinchain_lazily():
    out = _python(
        "import sys, kinchain\n"
        "print(any(m in sys.modules for m in ('kinchain.calibration', 'kinchain.urdf', 'kinchain.plot')))\n"
        "print(callable(kinchain.calibration.calibrate), callable(kinchain.urdf.parse_urdf),"
        " kinchain.plot.__name__)\n"
        "print('calibration' in dir(kinchain))"
    )
    lines = out.splitlines()
    assert lines[0] == "False"  # not imported by `import kinchain` (it stays fast)
    assert lines[1] == "True True kinchain.plot" and lines[2] == "True"
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        kinchain.nonsense  # noqa: B018


def test_dhrobot_repr_is_a_table_that_holds_the_values():
    r = kinchain.load_model("puma560")
    text = repr(r)
    lines = text.splitlines()
    assert lines[0] == "DHRobot 'puma560': 6 joints, standard DH, m and rad"
    assert lines[1].split() == ["i", "joint", "type", "a_i", "alpha_i", "d_i", "theta_i", "limits"]
    assert len(lines) == 8 and "array(" not in text
    for i, line in enumerate(lines[2:]):
        cells = line.split()
        assert float(cells[3]) == pytest.approx(r.a[i], abs=1e-6)
        assert float(cells[4]) == pytest.approx(r.alpha[i], abs=1e-4)
        assert float(cells[5]) == pytest.approx(r.d[i], abs=1e-6)
        assert cells[6] == f"q{i + 1}"
    rrrp = repr(kinchain.load_model("rrrp"))
    assert rrrp.splitlines()[1].split()[3:7] == ["a_{i-1}", "alpha_{i-1}", "d_i", "phi_i"]
    assert " P " in rrrp and " q4 " in rrrp  # the prismatic variable is d
    assert "tool: translation (0, 0, 0.107)" in repr(kinchain.load_model("panda"))


def test_chain_repr_is_short():
    for name in robots.names():
        assert len(repr(kinchain.load(name))) < 100


# the public functions whose array arguments must be typed ArrayLike, not Any
_TYPED = [kinchain.se3, kinchain.so3, kinchain.coords, kinchain.kinematics.poe, kinchain.kinematics.dh]


@pytest.mark.parametrize("module", _TYPED, ids=lambda m: m.__name__)
def test_public_functions_have_no_any_parameters(module):
    bad = []
    for name, fn in vars(module).items():
        if name.startswith("_") or not inspect.isfunction(fn) or fn.__module__ != module.__name__:
            continue
        variadic = {p.name for p in inspect.signature(fn).parameters.values()
                    if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL)}
        for pname, hint in typing.get_type_hints(fn).items():
            if pname not in ("return", *variadic) and hint is typing.Any:
                bad.append(f"{name}({pname})")
    assert not bad


def test_chain_and_dhrobot_methods_take_arraylike():
    from numpy.typing import ArrayLike

    for fn in (kinchain.Chain.fk, kinchain.Chain.fk_all, kinchain.Chain.joint_values,
               kinchain.DHRobot.fk, kinchain.DHRobot.fk_all):
        assert typing.get_type_hints(fn)["q"] == ArrayLike
    hints = typing.get_type_hints(kinchain.Chain.from_poe)
    assert hints["screws"] == ArrayLike and hints["M"] == ArrayLike


def test_from_poe_warns_when_it_normalises_and_not_otherwise():
    with pytest.warns(UserWarning, match=r"'joint1'.*normalised to \|ω\| = 1 \(was 2\)"):
        c = kinchain.Chain.from_poe([[0, 0, 2, 0, 0, 0]], np.eye(4))
    np.testing.assert_array_equal(c.screws[0], [0, 0, 1, 0, 0, 0])
    with pytest.warns(UserWarning, match=r"normalised to \|v\| = 1 \(was 0.5\).*in m"):
        kinchain.Chain.from_poe([[0, 0, 0, 0.5, 0, 0]], np.eye(4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        kinchain.Chain.from_poe([[0, 0, 1 + 1e-13, 0, 0, 0]], np.eye(4))  # rounding: silent
        for name in robots.names():
            kinchain.load(name)


def test_name_suggestions_for_robots_frames_joints_and_links(tmp_path):
    assert did_you_mean("UR5", robots.names()) == " (did you mean 'ur5'?)"
    assert did_you_mean("pnada", robots.names()) == " (did you mean 'panda'?)"
    assert did_you_mean("xyzzy", robots.names()) == ""
    with pytest.raises(kinchain.KinchainError, match=r"unknown robot 'UR5' \(did you mean 'ur5'\?\)"):
        kinchain.load("UR5")
    with pytest.raises(kinchain.KinchainError, match=r"did you mean 'puma560'"):
        robots.get("puma650")
    ur5 = kinchain.load("ur5")
    with pytest.raises(kinchain.KinchainError, match=r"unknown frame 'tol' \(did you mean 'tool'\?\)"):
        ur5.fk(np.zeros(6), frame="tol")
    with pytest.raises(kinchain.KinchainError, match=r"unknown joint 'Elbow' \(did you mean 'elbow'\?\)"):
        ur5.joint_index("Elbow")
    assert ur5.joint_index("elbow") == 2 and ur5.joint_index(-1) == 5
    from kinchain.urdf import parse_urdf

    urdf = tmp_path / "a.urdf"
    urdf.write_text('<robot name="a"><link name="base_link"/><link name="tool0"/>'
                    '<joint name="j1" type="revolute"><parent link="base_link"/><child link="tool0"/>'
                    '<axis xyz="0 0 1"/><limit lower="-1" upper="1"/></joint></robot>')
    with pytest.raises(kinchain.KinchainError, match=r"no link 'tool' \(did you mean 'tool0'\?\)"):
        parse_urdf(urdf).link("tool")


def test_robot_descriptions_are_whole_sentences_for_a_user(capsys):
    import kinchain.cli as cli

    for name in robots.names():
        text = robots.summary(name)
        assert text.endswith(".") and "course" not in text.lower() and len(text) <= 90, text
        assert text.count("(") == text.count(")")
    assert cli.main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "course" not in out and len(out.splitlines()) == len(robots.names())
    assert all(line.rstrip().endswith(".") for line in out.splitlines())
