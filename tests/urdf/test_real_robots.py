"""Real robot descriptions (example-robot-data): kinchain's FK against pinocchio (an established
rigid-body library) and against the independent composition in `conftest.reference_fk`.

Needs the optional test dependencies ``pip install 'kinchain[urdf-test]'``; skipped without them.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import kinchain
import kinchain.urdf as ku
from kc_helpers import example_robots_dir
from kinchain.urdf.parse import read_urdf_text

from .conftest import pose_error, reference_fk

ROBOTS = example_robots_dir()
ALL_URDFS = sorted(ROBOTS.rglob("*.urdf")) if ROBOTS else []
# files that are wrong on purpose or by accident in the package, with the reason
BROKEN = {"ur3.urdf": "the robot has no links"}

ARMS = {  # file -> (base, tip) of a classic serial arm
    "ur_description/urdf/ur5_robot.urdf": ("base_link", "ee_link"),
    "ur_description/urdf/ur10_robot.urdf": ("base_link", "ee_link"),
    "panda_description/urdf/panda.urdf": ("panda_link0", "panda_hand"),
    "kinova_description/robots/kinova.urdf": (None, "j2s6s200_end_effector"),
    "xarm_description/urdf/xarm7.urdf": (None, None),
    "z1_description/urdf/z1.urdf": (None, None),
    "talos_data/robots/talos_left_arm.urdf": (None, "gripper_left_fingertip_1_link"),
}

needs_robots = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data is not installed")


def _load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        warnings.simplefilter("ignore", ku.XacroWarning)
        return ku.parse_urdf(path, allow_xacro=True)  # published robots from a package we trust


def _pin_pose(pin, model, data, chain, q, base, tip):
    theta = chain.joint_values(q)
    qp = pin.neutral(model)
    for name, t in zip(chain.joint_names, theta, strict=True):
        jm = model.joints[model.getJointId(name)]
        if jm.nq == 2:  # pinocchio's continuous joints are (cos, sin)
            qp[jm.idx_q : jm.idx_q + 2] = [np.cos(t), np.sin(t)]
        else:
            qp[jm.idx_q] = t
    pin.framesForwardKinematics(model, data, qp)
    T0b = data.oMf[model.getFrameId(base, pin.FrameType.BODY)].homogeneous
    T0t = data.oMf[model.getFrameId(tip, pin.FrameType.BODY)].homogeneous
    return np.linalg.solve(T0b, T0t)


@needs_robots
@pytest.mark.parametrize("rel", sorted(ARMS))
def test_arms_against_the_independent_composition(rel):
    path = ROBOTS / rel
    base, tip = ARMS[rel]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        chain = kinchain.load(path, base=base, tip=tip)
    assert chain.dof >= 6
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, chain.dof)
        theta = dict(zip(chain.joint_names, chain.joint_values(q), strict=True))
        ref = reference_fk(path, chain.frame_names[0], chain.frame_names[-1], theta)
        rot, trans = pose_error(chain.fk(q), ref)
        assert rot < 1e-10 and trans < 1e-10


@needs_robots
@pytest.mark.parametrize("path", ALL_URDFS, ids=lambda p: p.name)
def test_every_packaged_urdf_against_pinocchio(path):
    pin = pytest.importorskip("pinocchio")
    if path.name in BROKEN:
        with pytest.raises(kinchain.KinchainError, match=BROKEN[path.name]):
            ku.parse_urdf(path)
        return
    robot = _load(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    rng = np.random.default_rng(abs(hash(path.name)) % 2**32)
    worst = 0.0
    for leaf in robot.leaves:
        up = robot.ancestors(leaf)
        for base in {up[0], up[len(up) // 2], up[-1]}:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ku.UrdfWarning)
                try:
                    chain = robot.chain(base, leaf)
                except kinchain.KinchainError as exc:
                    assert "floating" in str(exc) or "planar" in str(exc)
                    continue
            q = rng.uniform(-np.pi, np.pi, chain.dof)
            worst = max(
                worst, *pose_error(chain.fk(q), _pin_pose(pin, model, data, chain, q, base, leaf))
            )
    assert worst < 1e-10


@needs_robots
def test_panda_tree_and_mimic_finger():
    robot = _load(ROBOTS / "panda_description/urdf/panda.urdf")
    assert robot.root == "panda_link0"
    assert set(robot.leaves) >= {"panda_leftfinger", "panda_rightfinger"}
    assert robot.dof == 8  # 7 arm joints + 1 finger (the second finger mimics the first)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        left = robot.chain(tip="panda_leftfinger")
    assert left.dof == 8 and left.coordinate_names[-1] == "panda_finger_joint1"


def _rtb_dir() -> Path | None:
    try:
        import rtbdata
    except ImportError:
        return None
    return Path(rtbdata.__file__).parent


RTB = _rtb_dir()
RTB_FILES = [
    "xacro/abb_irb140_description/urdf/irb140.urdf",
    "xacro/kuka_description/kuka_lbr_iiwa/urdf/lbr_iiwa_14_r820.urdf",
    "xacro/kuka_description/kuka_kr210/urdf/kr210l150.urdf",
    "xacro/unimation_puma560_description/urdf/puma560_robot.urdf",
    "xacro/lynxmotion_al5d_description/urdf/al5d_robot.urdf",
    "xacro/unimation_puma560_description/urdf/puma560_robot.urdf.xacro",
    "xacro/qut_frankie_description/robots/panda_arm_hand.urdf.xacro",
    "xacro/trossen_descriptions/urdf/wx250s.urdf.xacro",
    "armer_xarm/data/xacro/robots/xarm6/xarm6.xacro",
]


@pytest.mark.skipif(RTB is None, reason="rtb-data is not installed")
@pytest.mark.parametrize("rel", RTB_FILES, ids=lambda r: Path(r).name)
def test_rtb_data_robots_against_pinocchio(rel, tmp_path):
    pin = pytest.importorskip("pinocchio")
    if rel.endswith(".xacro"):
        pytest.importorskip("xacro")
    assert RTB is not None
    robot = _load(RTB / rel)
    urdf_path = tmp_path / "expanded.urdf"  # pinocchio reads xacro's own output
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.XacroWarning)
        urdf_path.write_bytes(read_urdf_text(RTB / rel, allow_xacro=True)[0])
    model = pin.buildModelFromUrdf(str(urdf_path if rel.endswith(".xacro") else RTB / rel))
    data = model.createData()
    rng = np.random.default_rng(3)
    for leaf in robot.leaves:
        up = robot.ancestors(leaf)
        for base in {up[0], up[len(up) // 2]}:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ku.UrdfWarning)
                chain = robot.chain(base, leaf)
            for _ in range(3):
                q = rng.uniform(-np.pi, np.pi, chain.dof)
                ref = _pin_pose(pin, model, data, chain, q, base, leaf)
                assert max(pose_error(chain.fk(q), ref)) < 1e-10
