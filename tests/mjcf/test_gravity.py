"""Masses from MJCF (`<inertial>`, primitive geoms) and gravity torques against MuJoCo.

MuJoCo is the oracle: its compiled ``body_mass``/``body_ipos`` for the masses kinchain reads,
and ``-qfrc_bias`` at zero velocity (gravity alone) for `Chain.gravity_torques`, every chain
joint's ``qpos`` set from the chain and every other joint at ``qpos = 0`` (kinchain's
convention for the joints of subtrees that hang off the chain).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import kinchain
import kinchain.mjcf as km

from .oracle import mj_model, mujoco
from .test_real_models import ROBOSUITE

DATA = Path(__file__).parent / "data"


def mj_gravity(src, chain, q):
    """MuJoCo's gravity torques on the chain's coordinates (``-qfrc_bias``, A^T τ_θ)."""
    m = mj_model(src)
    d = mujoco.MjData(m)
    A = np.eye(chain.n_joints) if chain.coupling is None else chain.coupling
    out = []
    for theta in chain.joint_values(np.atleast_2d(q)):
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        for name, t in zip(chain.joint_names, theta, strict=True):
            d.qpos[m.jnt_qposadr[m.joint(name).id]] = t
        mujoco.mj_forward(m, d)
        tau = -np.array([d.qfrc_bias[m.jnt_dofadr[m.joint(n).id]] for n in chain.joint_names])
        out.append(tau @ A)
    return np.array(out)


def test_arm6_with_coupled_fingers_against_mujoco():
    path = DATA / "arm6.xml"
    chain = km.load_mjcf(path, tip="left_finger")
    # finger_r, coupled to finger_l by an equality, is off the chain: held at qpos 0
    q = np.random.default_rng(0).uniform(-1, 1, size=(10, chain.dof)) * [1, 1, 1, 1, 1, 1, 0.04]
    ref = mj_gravity(path, chain, q)
    assert np.abs(ref).max() > 1.0
    np.testing.assert_allclose(chain.gravity_torques(q), ref, atol=1e-12, rtol=0)


GEOMS = """<mujoco model="geoms">
  <compiler angle="radian" inertiagrouprange="0 2"/>
  <default>
    <geom density="800"/>
    <default class="heavy"><geom type="box" size="0.05 0.04 0.03" density="7800"/></default>
  </default>
  <worldbody>
    <body name="b1" pos="0 0 0.5">
      <joint name="j1" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0.4 0 0.1" size="0.04"/>
      <geom type="sphere" size="0.05" pos="0.4 0 0.1" mass="1.2"/>
      <geom type="cylinder" size="0.03 0.1" pos="0 0.1 0" group="3"/>
      <body name="cam" pos="0 0 0.2" quat="0.9 0.1 0.2 0.3">
        <inertial pos="0.01 0.02 0.03" quat="0.9 0.1 0.2 0.3" mass="0.3" diaginertia="0.001 0.002 0.003"/>
      </body>
      <body name="b2" pos="0.4 0 0.1" euler="0 0.3 0.2">
        <joint name="j2" axis="1 0 0"/>
        <geom class="heavy" pos="0.1 0 0"/>
        <frame pos="0.2 0.05 0" euler="0.5 0 0">
          <geom type="ellipsoid" size="0.03 0.02 0.05" pos="0 0 0.04"/>
          <geom type="cylinder" fromto="0 0 0 0 0.2 0" size="0.02"/>
        </frame>
        <body name="b3" pos="0.3 0 0">
          <joint name="j3" type="slide" axis="0 0 1" range="-0.2 0.2"/>
          <inertial pos="0.05 0.02 -0.01" mass="0.8" fullinertia="0.02 0.025 0.03 0.001 0 0.002"/>
          <geom type="sphere" size="0.5"/>
          <site name="tool" pos="0.1 0 0"/>
        </body>
        <body name="side" pos="0 0.1 0">
          <joint name="side_j" axis="0 0 1"/>
          <geom type="box" fromto="0 0 0 0.3 0 0" size="0.02 0.02"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_masses_from_geoms_and_inertial_equal_mujocos():
    model = km.parse_mjcf(GEOMS)
    m = mj_model(GEOMS)
    for body in ("b1", "cam", "b2", "b3", "side"):
        inertial = model.robot.link(body).inertial
        i = m.body(body).id
        assert inertial.mass == pytest.approx(m.body_mass[i], rel=1e-12), body
        np.testing.assert_allclose(inertial.origin.xyz, m.body_ipos[i], atol=1e-12, rtol=0, err_msg=body)
    assert model.unknown_mass == ()


def test_geoms_and_inertial_gravity_against_mujoco():
    chain = km.load_mjcf(GEOMS, tip="tool")  # b3's explicit inertial; the side body hangs off b2
    q = np.random.default_rng(1).uniform(-1, 1, size=(10, 3)) * [3, 3, 0.2]
    ref = mj_gravity(GEOMS, chain, q)
    np.testing.assert_allclose(chain.gravity_torques(q), ref, atol=1e-12, rtol=0)
    # with the side joint moved, MuJoCo differs: kinchain holds it at 0 (as documented)
    m = mj_model(GEOMS)
    d = mujoco.MjData(m)
    d.qpos[m.jnt_qposadr[m.joint("side_j").id]] = 1.0
    mujoco.mj_forward(m, d)
    assert np.abs(d.qfrc_bias[m.jnt_dofadr[m.joint("j2").id]] + chain.gravity_torques(np.zeros(3))[1]) > 1e-3


def test_inertiafromgeom_true_and_false():
    true = GEOMS.replace('inertiagrouprange="0 2"', 'inertiagrouprange="0 2" inertiafromgeom="true"')
    model = km.parse_mjcf(true)
    m = mj_model(true)
    b3 = model.robot.link("b3").inertial
    assert b3.mass == pytest.approx(m.body_mass[m.body("b3").id], rel=1e-12)
    assert b3.mass == pytest.approx(800 * 4 / 3 * np.pi * 0.5**3, rel=1e-12)  # the geom, not the inertial
    false = GEOMS.replace('inertiagrouprange="0 2"', 'inertiafromgeom="false"')
    model = km.parse_mjcf(false)
    assert model.robot.link("b1").inertial is None and model.robot.link("b3").inertial.mass == 0.8


def test_mesh_geoms_without_inertial_are_unknown_and_refused():
    xml = GEOMS.replace('<geom class="heavy" pos="0.1 0 0"/>', '<geom type="mesh" mesh="shell"/>').replace(
        "<worldbody>", '<asset><mesh name="shell" file="shell.stl"/></asset><worldbody>'
    )
    model = km.parse_mjcf(xml)
    assert model.unknown_mass == ("b2",)
    chain = model.chain(tip="tool")
    assert np.isnan(chain.inertials[chain.frame_index("b2")]).all()
    with pytest.raises(kinchain.KinchainError, match=r"mass of frames \['b2'\] is not known"):
        chain.gravity_torques(np.zeros(3))
    # b2 as the base of a chain: no joint of it carries b2
    assert np.isfinite(model.chain(base="b2", tip="tool").gravity_torques([0.1])).all()


def test_inertial_errors_name_the_line():
    bad = GEOMS.replace('mass="0.8"', 'mass="-0.8"')
    with pytest.raises(kinchain.KinchainError, match=r"<string>:\d+: error: body 'b3' <inertial>: negative mass"):
        km.parse_mjcf(bad)
    bad = GEOMS.replace('<inertial pos="0.05 0.02 -0.01"', '<inertial')
    with pytest.raises(kinchain.KinchainError, match=r"<inertial>: missing the attribute `pos`"):
        km.parse_mjcf(bad)
    bad = GEOMS.replace('mass="0.8" fullinertia', 'mass="0.8" euler="0 0 1" fullinertia')
    with pytest.raises(kinchain.KinchainError, match=r"fullinertia takes no orientation"):
        km.parse_mjcf(bad)


def test_explicit_inertial_goes_to_urdf():
    robot = kinchain.urdf.parse_urdf(km.parse_mjcf(GEOMS).to_urdf())
    b3 = robot.link("b3").inertial
    assert b3.mass == 0.8
    np.testing.assert_allclose(b3.origin.xyz, [0.05, 0.02, -0.01], atol=1e-15)
    np.testing.assert_allclose(b3.inertia, [0.02, 0.001, 0.0, 0.025, 0.002, 0.03], atol=1e-15)


@pytest.mark.skipif(ROBOSUITE is None, reason="robosuite-models is not installed (kinchain[mjcf-test])")
@pytest.mark.parametrize("robot", ["vx300s", "z1", "yumi", "pr2"])
def test_real_models_against_mujoco(robot):
    path = ROBOSUITE / "assets" / "robots" / robot / "robot.xml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", kinchain.urdf.UrdfWarning)
        model = km.parse_mjcf(path)
        chains = [model.chain(tip=leaf) for leaf in model.robot.leaves]
    chains = [c for c in chains if c.dof > 0 and c.frame_names[0] == "world"]
    assert chains
    rng = np.random.default_rng(2)
    for chain in chains:
        q = rng.uniform(-0.5, 0.5, size=(4, chain.dof))
        ref = mj_gravity(path, chain, q)
        np.testing.assert_allclose(chain.gravity_torques(q), ref, atol=1e-11, rtol=0)
