"""Real robot models shipped as MJCF inside PyPI packages, against MuJoCo's own kinematics.

* ``robosuite-models`` (robosuite's robot zoo, no dependencies): the ViperX 300s, Unitree Z1 and
  ARX5 arms, ABB YuMi and ALOHA (two arms each), PR2, and legged robots (trees of many chains).
  (ALOHA's file has no ``<compiler>``: its ``euler`` angles are degrees, MJCF's default.)
  Degree-and-include variants of some of them are made here (`degree_variant_with_includes`).
* ``gymnasium-robotics``: the Franka Panda of the kitchen task (``<include>``d files,
  ``childclass``, ``euler``, slide fingers, equality couplings in the scene) and the Fetch
  mobile manipulator (slide joints).

Every root-to-leaf chain of each model is compared, body and site poses to 1e-12.
"""

from __future__ import annotations

import importlib.util
import math
import warnings
import xml.etree.ElementTree as ET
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


def degree_variant_with_includes(src: Path, out_dir: Path) -> Path:
    """`src` (a radian model whose joints are all hinges or free) rewritten as a test variant:
    ``angle="degree"`` with every angle converted (euler, axisangle, hinge range/ref/springref,
    in defaults too) and the defaults and the world body moved into included files in a
    sub-folder. Meshes are still found through an absolute ``meshdir``."""
    tree = ET.parse(src)
    root = tree.getroot()
    k = 180 / math.pi

    def scale(el: ET.Element, attr: str, idx: slice) -> None:
        if attr in el.attrib:
            v = [float(x) for x in el.attrib[attr].split()]
            v[idx] = [x * k for x in v[idx]]
            el.attrib[attr] = " ".join(repr(x) for x in v)

    for el in root.iter():
        scale(el, "euler", slice(0, 3))
        scale(el, "axisangle", slice(3, 4))
        if el.tag == "joint" and el.attrib.get("type", "hinge") == "hinge":
            for attr in ("range", "ref", "springref"):
                scale(el, attr, slice(None))
    compilers = root.findall("compiler")
    assert compilers and all(c.attrib.get("angle") == "radian" for c in compilers)
    for c in compilers:
        c.attrib["angle"] = "degree"
        c.attrib["meshdir"] = str((src.parent / c.attrib.get("meshdir", ".")).resolve())
    (out_dir / "parts").mkdir()
    for tag in ("default", "worldbody"):
        for i, el in enumerate(root.findall(tag)):
            part = ET.Element("mujocoinclude")
            part.append(el)
            name = f"parts/{tag}{i}.xml"
            ET.ElementTree(part).write(out_dir / name)
            idx = list(root).index(el)
            root.remove(el)
            root.insert(idx, ET.Element("include", file=name))
    main = out_dir / "variant.xml"
    tree.write(main)
    return main


@pytest.mark.skipif(ROBOSUITE is None, reason="robosuite-models is not installed (kinchain[mjcf-test])")
@pytest.mark.parametrize("robot", ["vx300s", "z1", "arx5", "go2"])
def test_degree_and_include_variants_of_real_models(robot, tmp_path):
    assert ROBOSUITE is not None
    src = ROBOSUITE / "assets" / "robots" / robot / "robot.xml"
    variant = degree_variant_with_includes(src, tmp_path)
    assert "degree" in variant.read_text() and "<include" in variant.read_text()
    chains, frames = _all_chains(variant)  # against MuJoCo on the variant
    assert chains >= 2 and frames >= 10
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", kinchain.urdf.UrdfWarning)
        a, b = km.parse_mjcf(src), km.parse_mjcf(variant)
        assert a.robot.leaves == b.robot.leaves
        q = np.random.default_rng(0).uniform(-1, 1, (10, 30))
        for tip in a.robot.leaves:  # and the same robot as the original
            ca, cb = a.chain(tip=tip), b.chain(tip=tip)
            np.testing.assert_allclose(ca.limits, cb.limits, rtol=1e-14)
            np.testing.assert_allclose(ca.fk_all(q[:, : ca.dof]), cb.fk_all(q[:, : cb.dof]), atol=1e-13)
