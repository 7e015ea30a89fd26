"""Random synthetic URDF trees: FK between random (base, tip) pairs against the independent
composition and, where installed, pinocchio; mimic joints against pinocchio's own mimic model."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kinchain.urdf as ku

from .conftest import joint_xml, pose_error, reference_fk, robot_xml


def random_tree(rng, n_links=9, mimic=False):
    links = [f"L{i}" for i in range(n_links)]
    joints = []
    moving = []
    for i in range(1, n_links):
        parent = links[int(rng.integers(0, i))]
        jtype = rng.choice(
            ["revolute", "continuous", "prismatic", "fixed"], p=[0.35, 0.25, 0.2, 0.2]
        )
        xyz = " ".join(f"{x:.17g}" for x in rng.uniform(-1, 1, 3))
        rpy = " ".join(f"{x:.17g}" for x in rng.uniform(-np.pi, np.pi, 3))
        axis = rng.normal(size=3) * rng.uniform(0.2, 3)  # non-unit on purpose
        ax = " ".join(f"{x:.17g}" for x in axis)
        mim = None
        if mimic and moving and jtype != "fixed" and rng.random() < 0.4:
            mim = (
                str(rng.choice(moving)),
                f"{rng.uniform(-2, 2):.17g}",
                f"{rng.uniform(-0.5, 0.5):.17g}",
            )
        limit = (-4, 4) if jtype in ("revolute", "prismatic") else None
        name = f"J{i}"
        joints.append(
            joint_xml(
                name, jtype, parent, links[i], xyz=xyz, rpy=rpy, axis=ax, limit=limit, mimic=mim
            )
        )
        if jtype != "fixed" and mim is None:
            moving.append(name)
    return robot_xml(links, joints, name="synthetic")


def _pairs(robot, rng, k=4):
    out = []
    for _ in range(k):
        tip = str(rng.choice([lk.name for lk in robot.links]))
        up = robot.ancestors(tip)
        out.append((up[int(rng.integers(0, len(up)))], tip))
    return out


@pytest.mark.parametrize("seed", range(25))
def test_random_trees_against_the_composition(seed):
    rng = np.random.default_rng(seed)
    xml = random_tree(rng, mimic=seed % 2 == 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        robot = ku.parse_urdf(xml)
        for base, tip in _pairs(robot, rng):
            chain = robot.chain(base, tip)
            for _ in range(3):
                q = rng.uniform(-3, 3, chain.dof)
                theta = dict(zip(chain.joint_names, chain.joint_values(q), strict=True))
                assert max(pose_error(chain.fk(q), reference_fk(xml, base, tip, theta))) < 1e-10


@pytest.mark.parametrize("seed", range(12))
def test_random_trees_against_pinocchio(seed, tmp_path):
    pin = pytest.importorskip("pinocchio")
    rng = np.random.default_rng(100 + seed)
    xml = random_tree(rng, n_links=10)
    path = tmp_path / "r.urdf"
    path.write_text(xml)
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        robot = ku.parse_urdf(path)
        for base, tip in _pairs(robot, rng):
            chain = robot.chain(base, tip)
            q = rng.uniform(-3, 3, chain.dof)
            from .test_real_robots import _pin_pose

            ref = _pin_pose(pin, model, data, chain, q, base, tip)
            assert max(pose_error(chain.fk(q), ref)) < 1e-10


def test_mimic_against_pinocchio_mimic_model(tmp_path):
    pin = pytest.importorskip("pinocchio")
    xml = robot_xml(
        ["a", "b", "c", "d"],
        [
            joint_xml("j1", "revolute", "a", "b", xyz="0 0 0.3", axis="0 0 1", limit=(-3, 3)),
            joint_xml(
                "j2",
                "revolute",
                "b",
                "c",
                xyz="0.4 0 0",
                rpy="0.2 0.1 0",
                axis="0 1 0",
                limit=(-3, 3),
                mimic=("j1", "-1.5", "0.3"),
            ),
            joint_xml("j3", "prismatic", "c", "d", xyz="0.2 0.1 0", axis="1 0 0", limit=(-3, 3)),
        ],
    )
    path = tmp_path / "mimic.urdf"
    path.write_text(xml)
    try:
        model = pin.buildModelFromUrdf(str(path), mimic=True)
    except TypeError:  # pragma: no cover - old pinocchio without mimic support
        pytest.skip("this pinocchio has no mimic joints")
    assert model.nq == 2
    data = model.createData()
    chain = ku.load_urdf(path)
    assert chain.coordinate_names == ("j1", "j3")
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = rng.uniform(-2, 2, 2)
        qp = np.zeros(model.nq)
        for name, val in zip(chain.coordinate_names, q, strict=True):
            qp[model.joints[model.getJointId(name)].idx_q] = val
        pin.framesForwardKinematics(model, data, qp)
        ref = data.oMf[model.getFrameId("d", pin.FrameType.BODY)].homogeneous
        assert max(pose_error(chain.fk(q), ref)) < 1e-12
        # Jacobians: pinocchio's world-aligned... compare the space Jacobian via its adjoint
        J = pin.computeFrameJacobian(
            model, data, qp, model.getFrameId("d", pin.FrameType.BODY), pin.LOCAL
        )
        Jb = chain.jacobian(q, kind="body")  # [ω; v] rows, pinocchio is [v; ω]
        np.testing.assert_allclose(Jb, np.vstack([J[3:], J[:3]]), atol=1e-12)
