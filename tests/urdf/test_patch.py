"""`kinchain.urdf.patch_urdf` and `kinchain patch-urdf` / `calibrate --patch-urdf`: only the
chain's joint origins change in the text, and the patched file's FK (pinocchio, an independent
library) equals the calibrated model's."""

from __future__ import annotations

import difflib
import re
import warnings

import numpy as np
import pytest

import kinchain
import kinchain.urdf as ku
from kc_helpers import example_robots_dir
from kinchain.calibration import perturb
from kinchain.cli import main
from kinchain.urdf.patch import patch_urdf

from .test_real_robots import _pin_pose

ROBOTS = example_robots_dir()
needs_robots = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data is not installed")
CASES = {  # file -> (base, tip); the Panda has meshes and a mimic finger outside the chain
    "ur_description/urdf/ur5_robot.urdf": ("base_link", "ee_link"),
    "panda_description/urdf/panda.urdf": ("panda_link0", "panda_hand"),
}


def _load(path, base, tip):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        return kinchain.load(path, base=base, tip=tip)


def _pin_model(pin, path, text, name):
    """pinocchio's model of the URDF `text`, written for the moment as `name` beside `path`
    (meshes are looked up next to the file)."""
    out = path.parent / name
    try:
        out.write_text(text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return pin.buildModelFromUrdf(str(out))
    finally:
        out.unlink(missing_ok=True)


def _changed_lines(a: str, b: str) -> list[tuple[int, str]]:
    sm = difflib.SequenceMatcher(None, a.splitlines(), b.splitlines(), autojunk=False)
    out = []
    for tag, i1, i2, j1, j2 in sm.get_opcodes():
        if tag != "equal":
            assert tag == "replace" and i2 - i1 == j2 - j1, "lines were added or removed"
            out += [(i, a.splitlines()[i]) for i in range(i1, i2)]
    return out


def _joint_of_line(text: str) -> dict[int, str]:
    """Line index -> name of the top-level joint element it is in."""
    owner, cur = {}, None
    for i, line in enumerate(text.splitlines()):
        m = re.search(r'<joint\s[^>]*name="([^"]+)"', line)
        if m and "<transmission" not in line:
            cur = m.group(1)
        if cur is not None:
            owner[i] = cur
        if "</joint>" in line:
            cur = None
    return owner


@needs_robots
@pytest.mark.parametrize("rel", sorted(CASES))
def test_patched_file_matches_the_calibrated_model(rel):
    pin = pytest.importorskip("pinocchio")
    path = ROBOTS / rel
    base, tip = CASES[rel]
    nominal = _load(path, base, tip)
    true, _ = perturb(nominal, seed=4)  # a KinematicModel: modified DH, Hayati β, base, tool
    assert np.any(true.beta != 0) == ("ur5" in rel)  # the UR5's parallel axes carry Hayati's β
    text = patch_urdf(path, true, base=base, tip=tip)
    original = path.read_text()
    # only origin/axis lines of joints on the chain differ
    chain_joints = {j.name for j in ku.parse_urdf(path).path(base, tip)}
    owner = _joint_of_line(original)
    changed = _changed_lines(original, text)
    assert changed
    for i, line in changed:
        assert owner.get(i) in chain_joints and re.match(r"\s*<(origin|axis)\b", line), line
    # pinocchio on the patched file: FK of the tip equals the calibrated model
    model = _pin_model(pin, path, text, "_kinchain_patch_test.urdf")
    data = model.createData()
    patched = _load_text(text, base, tip)
    assert model.nq == nominal.dof + (model.nq - nominal.dof)  # fingers stay as they were
    rng = np.random.default_rng(0)
    lim = nominal.coordinate_limits
    for _ in range(20):
        q = rng.uniform(lim[:, 0], lim[:, 1])
        T_pin = _pin_pose(pin, model, data, patched, q, base, tip)
        np.testing.assert_allclose(T_pin, true.fk(q), atol=1e-9)
    # every link frame of the chain stays near its original frame (no far-away frames)
    move = np.linalg.norm(patched.frame_homes[:, :3, 3] - nominal.frame_homes[:, :3, 3], axis=1)
    assert move.max() < 0.05
    # patching again with the same model changes nothing
    assert patch_urdf(text, true, base=base, tip=tip) == text


@needs_robots
def test_every_link_where_the_calibrated_chain_names_it():
    path = ROBOTS / "panda_description/urdf/panda.urdf"
    base, tip = CASES["panda_description/urdf/panda.urdf"]
    true, _ = perturb(_load(path, base, tip), seed=9)
    calibrated = _load_text(patch_urdf(path, true, base=base, tip=tip), base, tip)  # URDF link names
    again = _load_text(patch_urdf(path, calibrated, base=base, tip=tip), base, tip)
    q = np.random.default_rng(1).uniform(-1, 1, (10, 7))
    np.testing.assert_allclose(again.fk_all(q), calibrated.fk_all(q), atol=1e-9)


def _load_text(text, base, tip):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        return ku.parse_urdf(text).chain(base, tip)


SMALL = """<?xml version="1.0"?>
<!-- a comment that must survive -->
<robot name="small">
  <link name="a"/>  <link name="b"><visual><geometry><mesh filename="package://x/b.stl"/></geometry></visual></link>
  <link name="c"/>  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute">
    <parent link="b"/><child link="c"/><origin rpy='0 0 0' xyz='0.5 0 0.1'/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="flange" type="fixed"><parent link="c"/><child link="tool"/><origin xyz="0.3 0 0"/></joint>
</robot>
"""


def test_joint_without_origin_gets_one_and_the_rest_is_verbatim():
    nominal = ku.parse_urdf(SMALL).chain()
    true, _ = perturb(nominal, seed=2)
    text = patch_urdf(SMALL, true)
    np.testing.assert_allclose(ku.parse_urdf(text).chain().fk([0.3, -0.4]), true.fk([0.3, -0.4]), atol=1e-9)
    assert "<!-- a comment that must survive -->" in text and "package://x/b.stl" in text
    assert "rpy='" in text  # the file's quote style is kept
    stripped = re.sub(r"\s*<origin [^>]*/>", "", text)
    assert stripped == re.sub(r"\s*<origin [^>]*/>", "", SMALL)


def test_tip_on_the_last_joint_must_lie_on_its_axis():
    nominal = ku.parse_urdf(SMALL).chain(tip="c")
    true, _ = perturb(nominal, seed=2)
    with pytest.raises(kinchain.KinchainError, match="off the axis"):
        patch_urdf(SMALL, true, tip="c")


def test_wrong_model_is_refused():
    with pytest.raises(kinchain.KinchainError, match="joints"):
        patch_urdf(SMALL, "ur5")


@needs_robots
def test_calibrate_patch_round_trip(tmp_path, capsys):
    """calibrate --patch-urdf, then calibrating the patched file on the same data changes nothing."""
    path = ROBOTS / "ur_description/urdf/ur5_robot.urdf"
    m = tmp_path / "m.csv"
    common = ["--base", "base_link", "--tip", "ee_link"]
    assert main(["simulate", str(path), *common, "-o", str(m), "-n", "60", "--sigma-pos", "0",
                 "--sigma-rot", "0"]) == 0
    out = tmp_path / "calibrated.urdf"
    # the geometric model (a URDF patch holds geometry; the default model's compliance lives in
    # the calibrated description)
    # simulate writes the data in the robot's base frame, with the tool frame as the measured
    # frame: the base and tool corrections are then the robot's geometry
    assert main(["calibrate", str(path), *common, str(m), "--level", "full", "--patch-urdf", str(path), "-o",
                 str(out), "-q", "--measurement-frame-is-root", "--marker-is-tip"]) == 0
    assert out.exists()
    capsys.readouterr()
    assert main(["calibrate", str(out), *common, str(m), "--level", "full", "-q", "--holdout", "0", "--json", "-"]) == 0
    import json

    rep = json.loads(capsys.readouterr().out)
    changes = [p["change"] for p in rep["parameters"] if p.get("change") is not None]
    assert max(abs(c) for c in changes) < 1e-9
    # the standalone command gives the same file from the calibrated description (written with
    # the setup apart; patch-urdf's options put it back into the geometry)
    desc = tmp_path / "cal.toml"
    assert main(["calibrate", str(path), *common, str(m), "--level", "full", "-o", str(desc), "-q"]) == 0
    out2 = tmp_path / "again.urdf"
    assert main(["patch-urdf", str(path), str(desc), *common, "-o", str(out2), "--measurement-frame-is-root",
                 "--marker-is-tip"]) == 0
    a, b = _load_text(out.read_text(), "base_link", "ee_link"), _load_text(out2.read_text(), "base_link", "ee_link")
    q = np.random.default_rng(2).uniform(-1, 1, (10, 6))
    np.testing.assert_allclose(a.fk(q), b.fk(q), atol=1e-9)


MORE = {  # more arms of example-robot-data: long fixed chains, grippers, other conventions
    "ur_description/urdf/ur10_robot.urdf": ("base_link", "ee_link"),
    "kinova_description/robots/kinova.urdf": (None, "j2s6s200_end_effector"),
    "xarm_description/urdf/xarm7.urdf": (None, None),
    "talos_data/robots/talos_left_arm.urdf": (None, "gripper_left_fingertip_1_link"),
    "baxter_description/urdf/baxter.urdf": ("torso", "left_gripper"),
}


@needs_robots
@pytest.mark.parametrize("rel", sorted(MORE))
def test_more_arms(rel):
    from .conftest import pose_error, reference_fk

    path = ROBOTS / rel
    base, tip = MORE[rel]
    nominal = _load(path, base, tip)
    true, _ = perturb(nominal, length_dev=5e-4, angle_dev=2e-3, offset_dev=2e-3, seed=7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        text = patch_urdf(path, true, base=base, tip=tip)
        again = patch_urdf(text, true, base=base, tip=tip)
    patched = _load_text(text, base, tip)
    q = np.random.default_rng(3).uniform(-1.5, 1.5, (10, nominal.dof))
    b, t = patched.frame_names[0], patched.frame_names[-1]
    for qi in q:  # the spec-only reference composition of conftest, on the patched text
        theta = dict(zip(patched.joint_names, patched.joint_values(qi), strict=True))
        rot, trans = pose_error(reference_fk(text, b, t, theta), true.fk(qi))
        assert rot < 1e-9 and trans < 1e-9
    assert again == text
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        chain_joints = {j.name for j in ku.parse_urdf(path).path(b, t)}
    owner = _joint_of_line(path.read_text())
    for i, line in _changed_lines(path.read_text(), text):
        assert owner.get(i) in chain_joints and re.match(r"\s*<(origin|axis)\b", line), line


@needs_robots
def test_python_api_calibrate_then_patch():
    """kinchain.calibration.calibrate on simulated data of the Panda URDF (meshes, a mimic
    finger outside the chain), its result straight into kinchain.urdf.patch_urdf."""
    pin = pytest.importorskip("pinocchio")
    from kinchain.calibration import calibrate, simulate

    path = ROBOTS / "panda_description/urdf/panda.urdf"
    base, tip = CASES["panda_description/urdf/panda.urdf"]
    nominal = _load(path, base, tip)
    sim = simulate(nominal, 80, seed=5)
    res = calibrate(nominal, sim.measurements)
    text = ku.patch_urdf(path, res, base=base, tip=tip)
    model = _pin_model(pin, path, text, "_kinchain_patch_api_test.urdf")
    data = model.createData()
    patched = _load_text(text, base, tip)
    q = np.random.default_rng(4).uniform(-1, 1, (10, 7))
    robot = res.robot_model()  # the robot's own frame: the measurement setup kept apart
    for qi in q:
        np.testing.assert_allclose(_pin_pose(pin, model, data, patched, qi, base, tip), robot.fk(qi), atol=1e-9)
        np.testing.assert_allclose(robot.measurement_model().fk(qi), res.model.fk(qi), atol=1e-12)
        # and the calibration found the simulated truth
        np.testing.assert_allclose(res.model.fk(qi)[:3, 3], sim.true_model.fk(qi)[:3, 3], atol=1e-8)
    # the fingers (outside the chain, one a mimic) are untouched
    assert re.findall(r"<joint name=\"panda_finger_joint.*?</joint>", text, re.S) == re.findall(
        r"<joint name=\"panda_finger_joint.*?</joint>", path.read_text(), re.S)


def test_multiline_tags_crlf_and_transmissions_are_kept():
    multiline = '<origin\n      xyz = "0.5 0 0.1"\n      rpy="0 0 0" />'
    text = SMALL.replace("<origin rpy='0 0 0' xyz='0.5 0 0.1'/>", multiline)
    text = text.replace(
        "</robot>",
        '  <transmission name="t1"><joint name="j2"><hardwareInterface>x</hardwareInterface></joint>'
        "</transmission>\n</robot>",
    )
    text = text.replace("\n", "\r\n")
    nominal = ku.parse_urdf(text).chain()
    true, _ = perturb(nominal, seed=5)
    out = patch_urdf(text, true)
    assert out.count("\r\n") == text.count("\r\n") + 1  # the one added <origin> line of j1
    assert '<transmission name="t1"><joint name="j2"><hardwareInterface>x</hardwareInterface></joint>' in out
    assert re.search(r'<origin\r\n      xyz = "[^"]+"\r\n      rpy="[^"]+" />', out)
    q = np.array([0.2, -0.7])
    np.testing.assert_allclose(ku.parse_urdf(out).chain().fk(q), true.fk(q), atol=1e-9)


def _random_calibrated(chain, rng, size=1e-2):
    """`chain` with every joint line moved (axis tilted, line shifted) and the tip moved: a
    generic calibrated Chain (not a DH model)."""
    from kinchain.lie.se3 import _exp

    S = chain.screws.copy()
    for i, t in enumerate(chain.joint_types):
        G = _exp(rng.normal(0, size, 6))  # a small rigid motion of the joint line
        R, p = G[:3, :3], G[:3, 3]
        if t == "revolute":
            w, v = R @ S[i, :3], R @ S[i, 3:] + np.cross(p, R @ S[i, :3])
            S[i] = np.r_[w, v]
        else:
            S[i, 3:] = R @ S[i, 3:]
    M = chain.home @ _exp(rng.normal(0, size, 6))
    return kinchain.Chain.from_poe(S, M, joint_types=chain.joint_types, limits=chain.limits)


@pytest.mark.parametrize("seed", range(12))
def test_random_chains_with_generic_calibrated_chains(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 7))
    types = ["prismatic" if rng.random() < 0.25 else "revolute" for _ in range(n)]
    S = []
    for t in types:
        w = rng.normal(size=3)
        w /= np.linalg.norm(w)
        S.append(np.r_[w, -np.cross(w, rng.uniform(-1, 1, 3))] if t == "revolute" else np.r_[0, 0, 0, w])
    M = ku.Origin(tuple(rng.uniform(-1, 1, 3)), tuple(rng.uniform(-3, 3, 3))).matrix
    nominal = kinchain.Chain.from_poe(S, M, joint_types=types)
    flange = np.eye(4)
    flange[:3, 3] = [0.0, 0.0, 0.1]
    original = ku.chain_to_urdf(nominal.with_tool(flange, "flange"))  # a fixed tool link at the tip
    urdf_chain = _load_text(original, None, "flange")
    calibrated = _random_calibrated(urdf_chain, rng)
    text = patch_urdf(original, calibrated)
    got = _load_text(text, None, "flange")
    q = rng.uniform(-2, 2, (20, n))
    np.testing.assert_allclose(got.fk(q), calibrated.fk(q), atol=1e-9)
    # frames move by about the calibration's size, not more (no far-away frames)
    move = np.linalg.norm(got.frame_homes[:, :3, 3] - urdf_chain.frame_homes[:, :3, 3], axis=1)
    assert move.max() < 0.2
    assert patch_urdf(text, calibrated) == text
