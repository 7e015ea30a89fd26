"""Chain -> URDF export and round trips: FK of the written URDF equals the chain's."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinchain
import kinchain.urdf as ku
from kinchain import KinchainError

from .conftest import DATA, pose_error, reference_fk


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        yield


def _same_fk(c1, c2, rng, n=25, tol=1e-11, frames=None):
    # 1e-11, not 1e-12: export writes values within 1e-12 of a round number as that number
    # (issue 13 item 2; e.g. an axis component 8e-13 as 0), which moves poses by ~1e-12 per joint
    assert c1.dof == c2.dof
    for _ in range(n):
        q = rng.uniform(-3, 3, c1.dof)
        assert max(pose_error(c1.fk(q), c2.fk(q))) < tol
        for f in frames or ():
            assert max(pose_error(c1.fk(q, frame=f), c2.fk(q, frame=f))) < tol


@pytest.mark.parametrize(
    "name", ["planar3r", "spatial3r", "rrprrr", "rrrp", "ur5", "puma560", "panda"]
)
def test_builtin_robots_export(name, tmp_path):
    chain = kinchain.load(name)
    path = ku.save_urdf(chain, tmp_path / f"{name}.urdf")
    back = kinchain.load(path)
    rng = np.random.default_rng(7)
    # every frame of the chain is a link of the URDF, with the same FK
    frames = [f for f in chain.frame_names]
    assert set(frames) <= set(back.frame_names)
    _same_fk(chain, back, rng, frames=frames)
    np.testing.assert_array_equal(back.limits[:, 0] <= back.limits[:, 1], True)
    # and an independent reading of the file agrees too
    for _ in range(5):
        q = rng.uniform(-3, 3, chain.dof)
        ref = reference_fk(
            path,
            back.frame_names[0],
            back.frame_names[-1],
            dict(zip(chain.joint_names, q, strict=True)),
        )
        assert max(pose_error(chain.fk(q), ref)) < 1e-12


def test_dh_model_exports_via_its_chain():
    dh = kinchain.load_model("puma560")
    assert isinstance(dh, kinchain.DHRobot)
    text = ku.to_urdf(dh)
    _same_fk(dh.to_chain(), ku.load_urdf(text), np.random.default_rng(0))


@pytest.mark.parametrize("tip", ["link2", "link4"])
def test_round_trip_urdf_chain_urdf_chain(tip):
    c1 = kinchain.load(DATA / "test_robot.urdf", tip=tip)
    text = ku.chain_to_urdf(c1)
    c2 = ku.load_urdf(text)
    assert c2.frame_names == c1.frame_names  # link frames sit on their axes: no extra links
    _same_fk(c1, c2, np.random.default_rng(1), frames=c1.frame_names)
    c3 = ku.load_urdf(ku.chain_to_urdf(c2))
    _same_fk(c1, c3, np.random.default_rng(2))


def test_round_trip_keeps_mimic_and_limits():
    c1 = kinchain.load(DATA / "edge_cases.urdf", tip="tool")
    text = ku.chain_to_urdf(c1)
    assert '<mimic joint="j2" multiplier="-0.5" offset="0.25"/>' in text
    assert 'type="continuous"' in text
    c2 = ku.load_urdf(text)
    np.testing.assert_array_equal(c2.coupling, c1.coupling)
    np.testing.assert_array_equal(c2.limits, c1.limits)
    assert c2.coordinate_names == c1.coordinate_names
    _same_fk(c1, c2, np.random.default_rng(3), frames=c1.frame_names)


def test_base_pose_and_tool_are_kept():
    T = np.eye(4)
    T[:3, :3] = ku.Origin(rpy=(0.3, 0.2, 0.1)).matrix[:3, :3]
    T[:3, 3] = [1, 2, 3]
    tool = ku.Origin((0, 0, 0.1), (0, 0, 1)).matrix
    c = kinchain.load("ur5").with_base(T).with_tool(tool, name="tcp")
    text = ku.chain_to_urdf(c, name="mounted")
    assert '<robot name="mounted">' in text and '<link name="world"/>' in text
    back = ku.load_urdf(text)
    assert back.frame_names[-1] == "tcp"
    _same_fk(c, back, np.random.default_rng(4))


def test_prismatic_without_limits_and_no_limits():
    c = kinchain.Chain.from_poe([[0, 0, 0, 0, 0, 1], [0, 0, 1, 0, 0, 0]], np.eye(4))
    text = ku.chain_to_urdf(c)
    assert 'lower="-1e+300"' in text and 'type="continuous"' in text
    _same_fk(c, ku.load_urdf(text), np.random.default_rng(5))


def test_helical_screw_is_refused():
    c = kinchain.Chain.from_poe([[0, 0, 1, 0, 0, 0.1]], np.eye(4))
    with pytest.raises(KinchainError, match="pitch"):
        ku.chain_to_urdf(c)


def test_general_coupling_is_refused():
    c = kinchain.load("planar3r")
    c2 = c._replace(coupling=np.array([[1.0, 0], [0, 1], [1, 1]]), coupling_offset=np.zeros(3))
    with pytest.raises(KinchainError, match="several coordinates"):
        ku.chain_to_urdf(c2)


def test_whole_robot_round_trip():
    r1 = ku.parse_urdf(DATA / "edge_cases.urdf")
    r2 = ku.parse_urdf(r1.to_xml())
    assert [lk.name for lk in r2.links] == [lk.name for lk in r1.links]
    for a, b in zip(r1.links, r2.links, strict=True):
        assert (a.inertial, a.visuals, a.collisions) == (b.inertial, b.visuals, b.collisions)
    for a, b in zip(r1.joints, r2.joints, strict=True):
        assert (
            a.name,
            a.type,
            a.parent,
            a.child,
            a.origin,
            a.axis,
            a.limit,
            a.dynamics,
            a.mimic,
        ) == (b.name, b.type, b.parent, b.child, b.origin, b.axis, b.limit, b.dynamics, b.mimic)
    assert r2.materials == r1.materials


def test_save_is_atomic(tmp_path, monkeypatch):
    target = tmp_path / "out.urdf"
    target.write_text("old")
    with pytest.raises(KinchainError):
        ku.save_urdf(kinchain.Chain.from_poe([[0, 0, 1, 0, 0, 0.1]], np.eye(4)), target)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.urdf"]


_unit = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.booleans(), _unit, st.lists(st.floats(-2, 2), min_size=3, max_size=3)),
        min_size=1,
        max_size=6,
    ),
    st.integers(0, 2**32 - 1),
)
def test_random_poe_chains_round_trip(joints, seed):
    S = []
    for revolute, w, p in joints:
        w = np.array(w) / np.linalg.norm(w)
        S.append(np.r_[w, -np.cross(w, p)] if revolute else np.r_[0, 0, 0, w])
    rng = np.random.default_rng(seed)
    M = ku.Origin(tuple(rng.uniform(-1, 1, 3)), tuple(rng.uniform(-3, 3, 3))).matrix
    c = kinchain.Chain.from_poe(S, M)
    back = ku.load_urdf(ku.chain_to_urdf(c))
    _same_fk(c, back, rng, n=5, frames=c.frame_names)
