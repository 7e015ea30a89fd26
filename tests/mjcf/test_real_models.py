"""Real robot models shipped as MJCF inside PyPI packages, against MuJoCo's own kinematics.

* ``robosuite-models`` (robosuite's robot zoo, no dependencies): the ViperX 300s, Unitree Z1 and
  ARX5 arms, ABB YuMi and ALOHA (two arms each), PR2, and legged robots (trees of many chains).
* ``gymnasium-robotics``: the Franka Panda of the kitchen task (``<include>``d files,
  ``childclass``, ``euler``, slide fingers, equality couplings in the scene) and the Fetch
  mobile manipulator (slide joints).

Every root-to-leaf chain of each model is compared, body and site poses to 1e-12.
"""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

import kinchain
import kinchain.mjcf as km

from .oracle import compare

TOL = 1e-12


def _package_dir(name: str) -> Path | None:
    # find_spec does not import the package (robosuite_models' __init__ imports robosuite)
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


ROBOSUITE = _package_dir("robosuite_models")
GYMROB = _package_dir("gymnasium_robotics")

ROBOSUITE_MODELS = ["vx300s", "z1", "arx5", "yumi", "aloha", "pr2", "go2", "h1"]
GYM_MODELS = ["kitchen_franka/kitchen_assets/kitchen_env_model.xml", "fetch/reach.xml"]


def _all_chains(path: Path, n: int = 6) -> tuple[int, int]:
    with warnings.catch_warnings():
        # couplings whose reference is off a chain (kitchen knobs) warn; expected here
        warnings.simplefilter("ignore", kinchain.urdf.UrdfWarning)
        model = km.parse_mjcf(path)
        chains = frames = 0
        for leaf in model.robot.leaves:
            chain = model.chain(tip=leaf)
            err, k = compare(path, model, chain, n=n)
            assert err < TOL, (leaf, err)
            chains += 1
            frames += k
    return chains, frames


@pytest.mark.skipif(ROBOSUITE is None, reason="robosuite-models is not installed (kinchain[mjcf-test])")
@pytest.mark.parametrize("robot", ROBOSUITE_MODELS)
def test_robosuite_models(robot):
    assert ROBOSUITE is not None
    chains, frames = _all_chains(ROBOSUITE / "assets" / "robots" / robot / "robot.xml")
    assert chains >= 2 and frames >= 10


@pytest.mark.skipif(GYMROB is None, reason="gymnasium-robotics is not installed (kinchain[mjcf-test])")
@pytest.mark.parametrize("rel", GYM_MODELS)
def test_gymnasium_robotics_models(rel):
    assert GYMROB is not None
    chains, frames = _all_chains(GYMROB / "envs" / "assets" / rel)
    assert chains >= 10 and frames >= 50


@pytest.mark.skipif(GYMROB is None, reason="gymnasium-robotics is not installed (kinchain[mjcf-test])")
def test_kitchen_panda_arm_chain_by_name():
    path = GYMROB / "envs" / "assets" / "kitchen_franka" / "kitchen_assets" / "kitchen_env_model.xml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", kinchain.urdf.UrdfWarning)
        chain = kinchain.load(path, base="panda0_link0", tip="end_effector")
    assert chain.dof == 7 and chain.joint_types == ("revolute",) * 7
    assert chain.joint_names[0] == "robot:panda0_joint1"
    # the Panda's joint 4 range in the file (radians)
    np.testing.assert_allclose(chain.limits[3], [-3.0718, -0.4])


@pytest.mark.skipif(ROBOSUITE is None, reason="robosuite-models is not installed (kinchain[mjcf-test])")
def test_vx300s_arm_from_the_loader_and_its_leaves():
    path = ROBOSUITE / "assets" / "robots" / "vx300s" / "robot.xml"
    with pytest.raises(kinchain.KinchainError, match=r"tips below 'world'.*right/gripper"):
        kinchain.load(path)
    chain = kinchain.load(path, tip="right/gripper")
    assert chain.dof == 6 and chain.frame_names[-1] == "right/gripper"
