"""kinchain's MJCF chains against MuJoCo itself: every body and site pose of every chain equals
``mj_kinematics``'s ``xpos``/``xmat`` (``site_xpos``/``site_xmat``) to 1e-12 at random ``qpos``.

The models are written here to cover each feature alone (so that a failure names it) and all of
them together in random models (`random_mjcf`), whose interactions nobody would write by hand.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kinchain
import kinchain.mjcf as km

from .oracle import compare, coupling_residual, mj_model, mujoco

TOL = 1e-12
GEOM = '<geom size="0.05"/>'


def check_all_chains(src, *, n=15, seed=0, expect_frames=None):
    """Compare every root-to-leaf chain of `src` with MuJoCo; return the frames compared."""
    model = km.parse_mjcf(src)
    frames = set()
    for leaf in model.robot.leaves:
        chain = model.chain(tip=leaf)
        err, _ = compare(src, model, chain, n=n, seed=seed)
        assert err < TOL, (leaf, err)
        frames.update(chain.frame_names)
    if expect_frames is not None:
        assert set(expect_frames) <= frames
    return model, frames


def mjcf(body: str, head: str = "", tail: str = "") -> str:
    return f"<mujoco>{head}<worldbody>{body}</worldbody>{tail}</mujoco>"


# ------------------------------------------------------------------------------ features
@pytest.mark.parametrize("angle", ["degree", "radian", None])
def test_compiler_angle_units(angle):
    # MJCF's default unit is the degree: the same numbers mean different poses
    head = "" if angle is None else f'<compiler angle="{angle}"/>'
    body = (
        '<body name="a" pos="0.1 0 0.2" euler="30 20 10">' + GEOM
        + '<joint name="j1" range="-40 50" ref="12"/>'
        '<body name="b" pos="0.3 0 0" axisangle="1 1 0 45">' + GEOM
        + '<joint name="j2" axis="0 1 0" ref="-0.5"/><site name="tip" pos="0.2 0 0" euler="0 90 0"/>'
        "</body></body>"
    )
    src = mjcf(body, head)
    check_all_chains(src, expect_frames=["a", "b", "tip"])
    chain = kinchain.mjcf.parse_mjcf(src).chain()
    scale = 1.0 if angle == "radian" else np.pi / 180
    np.testing.assert_allclose(chain.limits[0], np.array([-40, 50]) * scale)
    assert np.isinf(chain.limits[1]).all()  # no range: unlimited (continuous)
    m = mj_model(src)
    np.testing.assert_allclose(m.qpos0, np.array([12, -0.5]) * scale, rtol=1e-15)


@pytest.mark.parametrize(
    "orient",
    [
        'quat="0.3 -0.2 0.9 0.1"',  # not normalised: MuJoCo normalises
        'quat="0.7071068 0 0.7071068 0"',  # pitch +90°: a gimbal lock for rpy
        'quat="0 0 0 1"',
        'axisangle="0.2 -1 0.4 1.3"',
        'axisangle="0 0 -3 3.14159265358979"',
        'euler="0.4 -1.2 2.5"',
        'euler="0 1.5707963267948966 0"',
        'xyaxes="1 0.2 0 -0.3 1 0.5"',  # y not orthogonal to x: made so
        'zaxis="0.3 -0.4 0.8"',
        'zaxis="0 0 -1"',  # half turn about x
        'zaxis="1e-9 0 -1"',  # within MuJoCo's 1e-7 of -z
        'zaxis="0 0 2"',
    ],
)
def test_each_orientation_form_on_bodies_sites_and_frames(orient):
    body = (
        f'<body name="a" pos="0.1 0.2 0.3" {orient}>' + GEOM + '<joint name="j" axis="1 0.5 0"/>'
        f'<site name="s" pos="0.05 0 0.1" {orient}/>'
        f'<frame pos="0 0.1 0" {orient}><body name="b" pos="0.2 0 0" {orient}>' + GEOM
        + '<joint name="k" type="slide" axis="0 0 1"/></body></frame>'
        "</body>"
    )
    model, _ = check_all_chains(mjcf(body, '<compiler angle="radian"/>'), expect_frames=["a", "s", "b"])
    # written as URDF (rpy angles, 17 digits) the tree keeps its poses, gimbal locks included
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", kinchain.urdf.UrdfWarning)
        urdf = kinchain.urdf.parse_urdf(model.to_urdf())
    q = np.random.default_rng(0).uniform(-2, 2, (10, 2))
    for tip in ("s", "b"):
        a, b = model.chain(tip=tip), urdf.chain(tip=tip)
        np.testing.assert_allclose(a.fk_all(q[:, : a.dof]), b.fk_all(q[:, : b.dof]), atol=1e-14)


def test_site_fromto():
    body = (
        '<body name="a">' + GEOM + '<joint name="j" axis="0 1 0"/>'
        '<site name="s" type="capsule" size="0.01" fromto="0.1 0.2 0 0.4 -0.1 0.3"/></body>'
    )
    check_all_chains(mjcf(body), expect_frames=["s"])


@pytest.mark.parametrize("seq", ["xyz", "XYZ", "zyx", "ZYX", "xYz", "XyZ", "zxz", "ZXZ", "yXy", "xxy"])
def test_eulerseq_intrinsic_extrinsic_and_mixed(seq):
    # lower case: axes of the rotating frame; upper case: fixed axes (mixed is allowed)
    body = (
        '<body name="a" euler="20 -35 70">' + GEOM + '<joint name="j"/>'
        '<site name="s" pos="0.1 0 0" euler="-80 10 45"/></body>'
    )
    src = mjcf(body, f'<compiler eulerseq="{seq}"/>')
    check_all_chains(src, expect_frames=["a", "s"])


def test_intrinsic_and_extrinsic_sequences_are_reverses():
    # the same rotation: intrinsic x-y-z by (a, b, c) equals extrinsic Z-Y-X by (c, b, a)
    a = km.parse_mjcf(mjcf('<body name="a" euler="10 20 30">' + GEOM + "</body>", '<compiler eulerseq="xyz"/>'))
    b = km.parse_mjcf(mjcf('<body name="a" euler="30 20 10">' + GEOM + "</body>", '<compiler eulerseq="ZYX"/>'))
    c = km.parse_mjcf(mjcf('<body name="a" euler="10 20 30">' + GEOM + "</body>", '<compiler eulerseq="XYZ"/>'))
    Ta, Tb, Tc = (m.chain(tip="a").home for m in (a, b, c))
    np.testing.assert_allclose(Ta, Tb, atol=1e-15)
    assert np.abs(Ta - Tc).max() > 0.1


def test_defaults_classes_childclass_and_nesting():
    head = (
        '<compiler angle="radian"/>'
        "<default>"
        '  <joint axis="0 1 0" damping="1"/>'
        '  <site quat="0 1 0 0"/>'
        '  <default class="arm">'
        '    <default class="wrist"><joint axis="1 0 0" range="-1 1"/></default>'
        '    <joint range="-2 2" ref="0.3"/>'  # after the nested class: still inherited by it
        '    <site pos="0 0 0.1"/>'
        "  </default>"
        '  <default class="slider"><joint type="slide" axis="0 0 1" range="0 0.4"/></default>'
        "</default>"
    )
    body = (
        '<body name="a" childclass="arm">' + GEOM + '<joint name="j1"/>'  # arm: axis y, range ±2, ref
        '<site name="s1"/>'  # arm: pos 0 0 0.1, quat from main
        '<body name="b" pos="0.3 0 0">' + GEOM + '<joint name="j2" class="wrist"/>'  # wrist: axis x
        '<body name="c" pos="0.2 0 0" childclass="slider">' + GEOM + '<joint name="j3"/>'
        '<frame childclass="arm" pos="0 0 0.05"><site name="s2" euler="0 0 1"/></frame>'
        '<body name="d" pos="0 0.1 0">' + GEOM + '<joint name="j4" class="main" axis="0 0 1"/></body>'
        "</body></body></body>"
    )
    src = mjcf(body, head)
    model, _ = check_all_chains(src, expect_frames=["a", "b", "c", "d", "s1", "s2"])
    m = mj_model(src)
    for name in ("j1", "j2", "j3", "j4"):
        np.testing.assert_allclose(model.robot.joint(name).axis, m.joint(name).axis, atol=1e-15)
    chain = model.chain(tip="d")
    np.testing.assert_allclose(chain.limits[:3], [[-2, 2], [-1, 1], [0, 0.4]])
    assert chain.joint_types == ("revolute", "revolute", "prismatic", "revolute")


def test_include_nested_and_relative_to_the_main_file(tmp_path):
    (tmp_path / "parts").mkdir()
    (tmp_path / "main.xml").write_text(
        '<mujoco model="inc"><include file="parts/defaults.xml"/>'
        '<worldbody><body name="base">' + GEOM + '<include file="parts/arm.xml"/></body></worldbody>'
        "</mujoco>"
    )
    (tmp_path / "parts" / "defaults.xml").write_text(
        '<mujoco><compiler angle="radian"/><default><default class="x"><joint axis="1 0 0"/></default>'
        "</default></mujoco>"
    )
    (tmp_path / "parts" / "arm.xml").write_text(
        '<mujocoinclude><body name="l1" pos="0 0 0.2" childclass="x">' + GEOM + '<joint name="j1"/>'
        '<include file="parts/hand.xml"/></body></mujocoinclude>'
    )
    (tmp_path / "parts" / "hand.xml").write_text(
        '<mujoco><body name="hand" pos="0 0.3 0" quat="1 1 0 0">' + GEOM + '<joint name="j2" axis="0 0 1"/>'
        '<site name="tcp" pos="0 0 0.1"/></body></mujoco>'
    )
    model, _ = check_all_chains(tmp_path / "main.xml", expect_frames=["l1", "hand", "tcp"])
    assert model.name == "inc"
    assert model.robot.joint("j1").axis == (1.0, 0.0, 0.0)


def test_limited_auto_follows_mujoco():
    # limited="auto": limited when lower < upper; an empty range leaves the joint unlimited
    body = (
        '<body name="a">' + GEOM + '<joint name="j1" range="-30 30"/><joint name="j2" range="0 0"/>'
        '<joint name="j3" range="20 -20"/><joint name="j4" limited="false" range="-1 1"/>'
        '<joint name="j5" type="slide" range="-1 1"/><site name="t" pos="0.1 0 0"/></body>'
    )
    src = mjcf(body)
    with pytest.warns(km.MjcfWarning, match="range 20 -20 is empty"):
        chain = km.parse_mjcf(src).chain()
    m = mj_model(src)
    assert m.jnt_limited.tolist() == [1, 0, 0, 0, 1]
    np.testing.assert_allclose(chain.limits[0], m.jnt_range[0])
    np.testing.assert_allclose(chain.limits[4], m.jnt_range[4])
    assert np.isinf(chain.limits[1:4]).all()
    assert chain.joint_types == ("revolute",) * 4 + ("prismatic",)


def test_ref_changes_the_zero_for_hinge_and_slide():
    # qpos0 = ref: at q = ref the pose is the one the file draws; kinchain's q is MuJoCo's qpos
    body = (
        '<body name="a" pos="0 0 0.1">' + GEOM + '<joint name="h" axis="0 0 1" pos="0.1 0 0" ref="0.7" range="-1 2"/>'
        '<body name="b" pos="0.4 0 0">' + GEOM
        + '<joint name="s" type="slide" axis="1 0 0" ref="0.25" springref="0.1"/>'
        '<site name="t" pos="0.1 0 0"/></body></body>'
    )
    src = mjcf(body, '<compiler angle="radian"/>')
    model, _ = check_all_chains(src)
    chain = model.chain()
    drawn = km.parse_mjcf(src.replace(' ref="0.7"', "").replace(' ref="0.25"', "")).chain()
    np.testing.assert_allclose(chain.fk([0.7, 0.25]), drawn.home, atol=1e-15)
    np.testing.assert_allclose(chain.limits[0], [-1, 2])


def test_multi_joint_bodies_and_joints_in_frames():
    body = (
        '<body name="a" pos="0.1 0 0" euler="0.3 0 0">' + GEOM
        + '<joint name="j1" axis="0 0 1" pos="0.05 0 0"/>'
        '<joint name="j2" type="slide" axis="1 1 0" ref="0.1"/>'
        '<joint name="j3" axis="1 0 0" pos="0 0.1 0.02" ref="0.4"/>'
        '<body name="b" pos="0.3 0 0">' + GEOM
        + '<frame pos="0.1 0 0" euler="0 0.5 0"><joint name="j4" axis="0 1 0" pos="0 0 0.1"/></frame>'
        '<joint name="j5" axis="0 0 1"/><site name="t" pos="0.1 0.1 0"/></body></body>'
    )
    src = mjcf(body, '<compiler angle="radian"/>')
    model, frames = check_all_chains(src, expect_frames=["a", "b", "t"])
    assert model.chain().joint_names == ("j1", "j2", "j3", "j4", "j5")
    assert "a:j1" in frames  # the frame after j1 (its anchor) is a named frame of the chain


def test_equality_joint_polycoef_is_a_mimic_coupling():
    # y - y0 = a0 + a1 (x - x0) with refs y0, x0; kinchain q = the independent qpos
    body = (
        '<body name="a">' + GEOM + '<joint name="x" axis="0 0 1" ref="0.2"/>'
        '<body name="b" pos="0.3 0 0">' + GEOM + '<joint name="y" axis="0 1 0" ref="-0.1"/>'
        '<body name="c" pos="0.3 0 0">' + GEOM + '<joint name="z" type="slide" axis="1 0 0"/>'
        '<body name="d" pos="0.1 0 0">' + GEOM + '<joint name="w" axis="1 0 0"/><site name="t" pos="0.1 0 0"/>'
        "</body></body></body></body>"
    )
    tail = (
        '<equality><joint joint1="y" joint2="x" polycoef="0.05 -1.5 0 0 0"/>'
        '<joint joint1="w" joint2="z" polycoef="0.1 2"/>'
        '<joint joint1="z" polycoef="0.3 0 0 0 0"/></equality>'
    )
    src = mjcf(body, '<compiler angle="radian"/>', tail)
    with pytest.warns(km.MjcfWarning, match="locked at 0.3"):
        model, _ = check_all_chains(src)
    with pytest.warns(km.MjcfWarning):
        chain = km.parse_mjcf(src).chain()
    assert chain.coordinate_names == ("x",)
    assert chain.joint_names == ("x", "y")
    theta = chain.joint_values([0.5])
    np.testing.assert_allclose(theta, [0.5, -0.1 + 0.05 - 1.5 * (0.5 - 0.2)], atol=1e-15)
    assert model.locked == {"z": 0.3, "w": 0.1 + 2 * 0.3}


@pytest.mark.parametrize("angle", ["degree", "radian"])
def test_couplings_satisfy_mujocos_own_equality_constraint(angle):
    # MuJoCo's efc_pos of the equality row is 0 at kinchain's joint values (refs in degrees
    # when angle="degree", polycoef never converted), and not 0 when the coupled joint is moved
    body = (
        '<body name="a">' + GEOM + '<joint name="x" axis="0 0 1" ref="12"/>'
        '<body name="b" pos="0.3 0 0">' + GEOM + '<joint name="y" axis="0 1 0" ref="-7"/>'
        '<site name="t" pos="0.1 0 0"/></body></body>'
    )
    tail = '<equality><joint joint1="y" joint2="x" polycoef="0.05 -1.5"/></equality>'
    src = mjcf(body, f'<compiler angle="{angle}"/>', tail)
    model = km.parse_mjcf(src)
    chain = model.chain()
    m = mj_model(src)
    d = mujoco.MjData(m)
    for q in (0.5, -1.0, 2.0):
        d.qpos[:] = chain.joint_values([q])
        assert coupling_residual(m, d, chain) < 1e-15
        d.qpos[1] += 1e-3
        assert coupling_residual(m, d, chain) == pytest.approx(1e-3)
    err, _ = compare(src, model, chain)  # compare checks the residual too
    assert err < TOL


def test_short_polycoef_keeps_the_default_coefficients():
    # polycoef="0.1" is (0.1, 1, 0, 0, 0) in MuJoCo, not (0.1, 0, 0, 0, 0)
    body = '<body name="a">' + GEOM + '<joint name="x"/><body name="b">' + GEOM + '<joint name="y"/></body></body>'
    src = mjcf(body, '<compiler angle="radian"/>', '<equality><joint joint1="y" joint2="x" polycoef="0.1"/></equality>')
    np.testing.assert_allclose(mj_model(src).eq_data[0][:5], [0.1, 1, 0, 0, 0])
    chain = km.parse_mjcf(src).chain()
    np.testing.assert_allclose(chain.joint_values([0.5]), [0.5, 0.6])


def test_include_falls_back_to_the_including_files_folder(tmp_path):
    # MuJoCo looks relative to the main file first, then to the including file
    (tmp_path / "sub").mkdir()
    (tmp_path / "main.xml").write_text('<mujoco><worldbody><include file="sub/arm.xml"/></worldbody></mujoco>')
    (tmp_path / "sub" / "arm.xml").write_text(
        '<mujoco><body name="a">' + GEOM + '<joint name="j"/><include file="hand.xml"/></body></mujoco>'
    )
    (tmp_path / "sub" / "hand.xml").write_text('<mujoco><body name="h" pos="0 0 0.1">' + GEOM + "</body></mujoco>")
    check_all_chains(tmp_path / "main.xml", expect_frames=["a", "h"])
    (tmp_path / "hand.xml").write_text('<mujoco><body name="h2" pos="0 0 0.2">' + GEOM + "</body></mujoco>")
    main = tmp_path / "main2.xml"
    main.write_text((tmp_path / "main.xml").read_text())
    model, _ = check_all_chains(main, expect_frames=["a", "h2"])  # the main folder wins
    assert "h" not in model.bodies


def test_coupling_to_a_joint_off_the_chain_with_an_inexact_offset():
    # the coupled joint stands for its reference; b - a b0 / a0 rounds to 2e-16 for these
    # numbers, which the chain's coordinate check refused before (a bug the random models found)
    body = (
        '<body name="a">' + GEOM + '<joint name="x"/></body>'
        '<body name="b">' + GEOM + '<joint name="y" axis="0 1 0"/><site name="t" pos="0.1 0 0"/></body>'
    )
    tail = '<equality><joint joint1="y" joint2="x" polycoef="1.8395002278422576 1.4116152453855126"/></equality>'
    src = mjcf(body, '<compiler angle="radian"/>', tail)
    with pytest.warns(kinchain.urdf.UrdfWarning, match="its own value is taken as a coordinate"):
        chain = km.parse_mjcf(src).chain(tip="t")
    assert chain.coordinate_names == ("y",) and chain.coupling_offset is not None
    assert chain.coupling_offset[0] == 0.0
    err, _ = compare(src, km.parse_mjcf(src), chain)
    assert err < TOL


def test_nonlinear_coupling_is_ignored_with_a_warning():
    body = '<body name="a">' + GEOM + '<joint name="x"/><body name="b">' + GEOM + '<joint name="y"/></body></body>'
    src = mjcf(body, "", '<equality><joint joint1="y" joint2="x" polycoef="0 1 0.5 0 0"/></equality>')
    with pytest.warns(km.MjcfWarning, match="not linear"):
        chain = km.parse_mjcf(src).chain()
    assert chain.coupling is None and chain.dof == 2


def test_inactive_coupling_is_ignored():
    body = '<body name="a">' + GEOM + '<joint name="x"/><body name="b">' + GEOM + '<joint name="y"/></body></body>'
    src = mjcf(body, "", '<equality><joint joint1="y" joint2="x" active="false"/></equality>')
    assert km.parse_mjcf(src).chain().dof == 2


def test_free_joint_at_the_root_is_the_base():
    body = (
        '<body name="robot" pos="1 2 3" quat="0.9 0.1 0.2 0.3"><freejoint/>' + GEOM
        + '<body name="l1" pos="0 0 0.2">' + GEOM + '<joint name="j1" axis="0 1 0"/>'
        '<site name="t" pos="0 0 0.3"/></body></body>'
    )
    src = mjcf(body, '<compiler angle="radian"/>')
    model, _ = check_all_chains(src)
    chain = model.chain()
    assert chain.frame_names[0] == "robot" and chain.joint_names == ("j1",)


# An unnormalised quat (MuJoCo normalises every orientation) on a free-joint root and on the
# bodies and sites below it, in every orientation form: from the world, the free joint is held
# at its qpos0 and every pose is MuJoCo's world pose (issue 28 item 1).
FREE_FORMS = ['quat="2 0.3 0.1 0.5"', 'axisangle="1 2 3 0.7"', 'euler="0.3 0.2 0.9"',
              'xyaxes="1 1 0 -1 2 0.5"', 'zaxis="0.2 0.5 2"']


@pytest.mark.parametrize("form", FREE_FORMS)
def test_a_chain_from_the_world_through_a_free_root_is_mujocos_world_pose(form):
    body = (
        f'<body name="robot" pos="1 2 3" {form}><freejoint/>' + GEOM
        + f'<body name="l1" pos="0 0 0.2" {form}>' + GEOM + '<joint name="j1" axis="0 1 0"/>'
        f'<body name="l2" pos="0.1 0 0.3" {form}>' + GEOM + '<joint name="j2" axis="1 0 0"/>'
        f'<site name="t" pos="0 0 0.3" {form}/></body></body></body>'
    )
    src = mjcf(body, '<compiler angle="radian"/>')
    model = km.parse_mjcf(src)
    with pytest.warns(km.MjcfWarning, match=r"free joint 'robot:joint0' of body 'robot' is held at its initial pose"):
        chain = model.chain(base="world", tip="t")
    assert chain.frame_names == ("world", "robot", "l1", "l2", "t") and chain.joint_names == ("j1", "j2")
    err, n = compare(src, model, chain, n=20)
    assert err < TOL and n == 5
    m = mj_model(src)
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[7:9] = [0.4, -0.3]
    mujoco.mj_kinematics(m, d)  # directly too: the site in MuJoCo's world frame
    np.testing.assert_allclose(chain.fk([0.4, -0.3])[:3, 3], d.site_xpos[0], atol=TOL)
    np.testing.assert_allclose(chain.fk([0.4, -0.3])[:3, :3], d.site_xmat[0].reshape(3, 3), atol=TOL)
    # from the floating body (the default base) the same chain, in that body's frame
    err, _ = compare(src, model, model.chain(tip="t"))
    assert err < TOL


# A site, or a named <frame>, as the base or the tip (issue 28 item 1): the chain runs from the
# site's (frame's) body and the site's (frame's) pose is the base frame. MuJoCo has no frames at
# run time (it compiles them away): a site at the frame's origin gives its pose there.
SITE_ARM = mjcf(
    '<body name="base" pos="0.1 0.2 0.3" quat="3 0.2 -0.4 1">' + GEOM
    + '<site name="base_mark" pos="0.05 -0.02 0.01" quat="1 2 3 4"/>'
    '<frame name="fr" pos="0.3 0.1 0" euler="0.2 0.3 -0.4"><site name="at_fr"/></frame>'
    '<body name="l1" pos="0 0 0.2">' + GEOM + '<joint name="j1" axis="0 1 0" range="-2 2"/>'
    '<body name="l2" pos="0 0.3 0.2" quat="0.5 0.5 0 0">' + GEOM + '<joint name="j2" axis="1 0 0"/>'
    '<frame name="tipframe" pos="0 0 0.1" zaxis="1 1 0"><site name="at_tip"/></frame>'
    '<site name="tcp" pos="0 0 0.3"/></body></body></body>'
    '<site name="world_mark" pos="0.5 0 0.1" euler="0 0 0.5"/>',
    '<compiler angle="radian"/>',
)


def _site_pose(m, d, name):
    T = np.eye(4)
    T[:3, :3] = d.site_xmat[m.site(name).id].reshape(3, 3)
    T[:3, 3] = d.site_xpos[m.site(name).id]
    return T


@pytest.mark.parametrize(
    ("base", "tip", "mj_base", "mj_tip"),
    [
        ("base_mark", "tcp", "base_mark", "tcp"),
        ("fr", "tcp", "at_fr", "tcp"),
        ("base_mark", "tipframe", "base_mark", "at_tip"),
        ("world_mark", "tcp", "world_mark", "tcp"),
        ("base", "tipframe", None, "at_tip"),
        ("world", "tipframe", None, "at_tip"),
    ],
)
def test_a_site_or_frame_is_the_base_or_the_tip(base, tip, mj_base, mj_tip):
    model = km.parse_mjcf(SITE_ARM)
    chain = model.chain(base=base, tip=tip)
    assert chain.frame_names[0] == base and chain.frame_names[-1] == tip and chain.joint_names == ("j1", "j2")
    m = mj_model(SITE_ARM)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    for q in rng.uniform(-2, 2, (10, 2)):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        T_sb = np.eye(4) if mj_base is None else _site_pose(m, d, mj_base)
        if base == "base":  # a body as the base: MuJoCo's xpos/xmat of it
            T_sb[:3, :3], T_sb[:3, 3] = d.xmat[m.body("base").id].reshape(3, 3), d.xpos[m.body("base").id]
        np.testing.assert_allclose(chain.fk(q), np.linalg.inv(T_sb) @ _site_pose(m, d, mj_tip), atol=TOL)
    # every body and site of the chain too, with the oracle, where the base is a body or site
    if base in model.sites or base in model.bodies:
        err, _ = compare(SITE_ARM, model, chain)
        assert err < TOL


def test_a_site_base_keeps_the_rest_of_the_chain_and_its_errors():
    model = km.parse_mjcf(SITE_ARM)
    from_body = model.chain(base="base", tip="tcp")
    from_site = model.chain(base="base_mark", tip="tcp")
    q = np.array([0.3, -1.1])
    T_bs = model.robot.joint("base_mark:site").origin.matrix
    np.testing.assert_allclose(from_site.fk(q), np.linalg.inv(T_bs) @ from_body.fk(q), atol=TOL)
    np.testing.assert_allclose(from_site.fk(q, frame="base"), np.linalg.inv(T_bs), atol=TOL)
    np.testing.assert_array_equal(from_site.limits, from_body.limits)
    with pytest.raises(kinchain.KinchainError, match="same frame"):
        model.chain(base="base_mark", tip="base_mark")
    with pytest.raises(kinchain.KinchainError, match="not below"):
        model.chain(base="at_tip", tip="base_mark")  # the site's body l2 is below the tip's
    with pytest.raises(kinchain.KinchainError, match=r"no body or site 'nope'.*frames \['fr', 'tipframe'\]"):
        model.chain(base="nope")


def test_ball_joint_on_the_chain_is_refused_by_name_and_a_chain_below_it_works():
    body = (
        '<body name="a">' + GEOM + '<joint name="j1"/><body name="b" pos="0.2 0 0">' + GEOM
        + '<joint name="shoulder" type="ball"/><body name="c" pos="0.2 0 0">' + GEOM
        + '<joint name="j3" axis="0 1 0"/></body></body></body>'
    )
    model = km.parse_mjcf(mjcf(body))
    with pytest.raises(kinchain.KinchainError, match=r"'shoulder'.*ball joint"):
        model.chain()
    chain = model.chain(base="b", tip="c")
    err, _ = compare(mjcf(body), model, chain)
    assert err < TOL and chain.joint_names == ("j3",)


def test_site_named_like_a_body_and_unnamed_bodies():
    body = (
        '<body name="a">' + GEOM + '<joint name="j"/><site name="a" pos="0.1 0 0"/>'
        "<body>" + GEOM + '<joint axis="1 0 0"/><body pos="0 0 0.1">' + GEOM + "<joint/>"
        '<site name="t"/></body></body></body>'
    )
    model, frames = check_all_chains(mjcf(body))
    assert model.sites["a"] == "site:a" and model.frame("a") == "a"
    assert model.bodies == ("world", "a", "body2", "body3")
    assert {"site:a", "body2", "body3"} <= frames
    chain = model.chain(tip="t")
    assert chain.joint_names == ("j", "body2:joint0", "body3:joint0")


def test_mocap_and_weld_bodies_are_fixed_frames():
    body = (
        '<body name="target" mocap="true" pos="0.5 0 0.5"><site name="goal"/></body>'
        '<body name="arm">' + GEOM + '<joint name="j"/><body name="flange" pos="0 0 0.3" euler="0 0 45">'
        + GEOM + "</body></body>"
    )
    check_all_chains(mjcf(body), expect_frames=["goal", "flange"])


# ------------------------------------------------------------------------------ random models
ORIENT_FORMS = ("none", "quat", "axisangle", "euler", "xyaxes", "zaxis")


def _orient(rng, deg):
    k = ORIENT_FORMS[rng.integers(len(ORIENT_FORMS))]
    scale = 180 / np.pi if deg else 1.0
    f = lambda v: " ".join(f"{x:.17g}" for x in v)  # noqa: E731
    if k == "none":
        return ""
    if k == "quat":
        return f'quat="{f(rng.normal(size=4))}"'
    if k == "axisangle":
        return f'axisangle="{f([*rng.normal(size=3), rng.uniform(-4, 4) * scale])}"'
    if k == "euler":
        return f'euler="{f(rng.uniform(-3.2, 3.2, 3) * scale)}"'
    if k == "xyaxes":
        return f'xyaxes="{f(rng.normal(size=6))}"'
    return f'zaxis="{f(rng.normal(size=3))}"'


def random_mjcf(seed: int) -> str:
    """A random model using every feature: units, eulerseq, defaults, frames, joints, sites."""
    rng = np.random.default_rng(seed)
    deg = bool(rng.integers(2))
    scale = 180 / np.pi if deg else 1.0
    seq = "".join(rng.choice(list("xyzXYZ"), 3))
    f = lambda v: " ".join(f"{x:.17g}" for x in v)  # noqa: E731
    head = (
        f'<compiler angle="{"degree" if deg else "radian"}" eulerseq="{seq}"/>'
        f'<default><joint axis="{f(rng.normal(size=3))}"/>'
        f'<default class="c1"><joint ref="{rng.uniform(-1, 1) * scale:.17g}" range="{-2 * scale} {2 * scale}"/>'
        f'<default class="c2"><joint type="slide" axis="{f(rng.normal(size=3))}"/><site {_orient(rng, deg)}/>'
        "</default></default></default>"
    )
    hinges: list[str] = []
    count = [0]
    free = rng.random() < 0.25  # a floating base

    def body(depth: int) -> str:
        count[0] += 1
        name = f"b{count[0]}"
        cc = f' childclass="c{rng.integers(1, 3)}"' if rng.random() < 0.3 else ""
        out = f'<body name="{name}" pos="{f(rng.uniform(-0.3, 0.3, 3))}" {_orient(rng, deg)}{cc}>{GEOM}'
        if depth == 0 and free:
            out += "<freejoint/>"
        for k in range(0 if depth == 0 and free else int(rng.choice([0, 1, 1, 1, 2, 3]))):
            jt = "slide" if rng.random() < 0.25 else "hinge"
            jn = f"{name}_j{k}"
            cls = f' class="c{rng.integers(1, 3)}"' if rng.random() < 0.3 else ""
            attrs = f'name="{jn}" type="{jt}" pos="{f(rng.uniform(-0.1, 0.1, 3))}"'
            if rng.random() < 0.7:
                attrs += f' axis="{f(rng.normal(size=3))}"'
            # a slide always sets its own ref and limits: the classes' are angles (±115 m in degrees)
            if jt == "slide" or rng.random() < 0.5:
                attrs += f' ref="{rng.uniform(-1, 1) * (scale if jt == "hinge" else 1):.17g}"'
            if jt == "slide" and rng.random() < 0.6:
                attrs += ' limited="false"'
            elif rng.random() < 0.4 or jt == "slide":
                lo = rng.uniform(-1.5, 0)
                attrs += f' range="{f(np.array([lo, lo + rng.uniform(0.1, 2)]) * (scale if jt == "hinge" else 1))}"'
            joint = f"<joint {attrs}{cls}/>"
            if rng.random() < 0.2:
                fcc = ' childclass="c1"' if rng.random() < 0.5 else ""
                joint = f'<frame pos="{f(rng.uniform(-0.1, 0.1, 3))}" {_orient(rng, deg)}{fcc}>{joint}</frame>'
            out += joint
            if jt == "hinge" and not cls:
                hinges.append(jn)
        for k in range(int(rng.integers(0, 3))):
            if rng.random() < 0.2:
                site = f'<site name="{name}_s{k}" type="capsule" size="0.01" fromto="{f(rng.uniform(-0.2, 0.2, 6))}"/>'
            else:
                site = f'<site name="{name}_s{k}" pos="{f(rng.uniform(-0.2, 0.2, 3))}" {_orient(rng, deg)}/>'
            if rng.random() < 0.2:
                site = f'<frame {_orient(rng, deg)}>{site}</frame>'
            out += site
        if depth < 5:
            for _ in range(int(rng.choice([1, 1, 1, 2]))):
                out += body(depth + 1)
        return out + "</body>"

    world = body(0)
    tail = ""
    if len(hinges) >= 2 and rng.random() < 0.6:
        y, x = hinges[-1], hinges[0]
        coef = f"{rng.uniform(-1, 1):.17g} {rng.uniform(-2, 2):.17g}"
        tail = f'<equality><joint joint1="{y}" joint2="{x}" polycoef="{coef}"/></equality>'
    return f"<mujoco>{head}<worldbody>{world}</worldbody>{tail}</mujoco>"


@pytest.mark.parametrize("seed", range(40))
def test_random_models_match_mujoco(seed):
    src = random_mjcf(seed)
    mj_model(src)  # MuJoCo accepts it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", km.MjcfWarning)  # mimic references off some chains
        warnings.simplefilter("ignore", kinchain.urdf.UrdfWarning)
        _, frames = check_all_chains(src, n=8, seed=seed)
    assert len(frames) > 3


def test_mujoco_is_really_the_oracle():
    # the comparison can fail: a wrong angle unit is caught
    src = mjcf('<body name="a" euler="10 20 30">' + GEOM + '<joint name="j"/></body>')
    wrong = km.parse_mjcf(src.replace("<worldbody>", "<compiler angle=\"radian\"/><worldbody>"))
    err, k = compare(src, wrong, wrong.chain())
    assert k == 2 and err > 0.1


def test_mujoco_version():
    assert tuple(int(x) for x in mujoco.__version__.split(".")[:2]) >= (3, 1)
