"""Position-only closed forms of 4R and 5R chains (kinchain.kinematics.ik_closed, issue 25): the
position families (a core of three or four joints in closed form, the other joints and the tool
pitch of three parallel axes as free parameters). Evidence: a hand-derived golden case (the
planar 2-link formulas), completeness against a dense multi-seed Newton search of the same
equations (position and free parameters, finite-difference Jacobians of `Chain.fk` only),
every solution checked by FK, calibrated-like chains, refused chains with their reasons,
batched = looped, branch keeping and the CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import kinchain
from kc_helpers import example_robots_dir, perturbed, tilted, wrapped
from kinchain import Chain, DHRobot, KinchainError
from kinchain.kinematics.ik import seed_range
from kinchain.kinematics.ik_closed import closed_form, sweep_free

PI = np.pi


def _dh(a, alpha, d, name, theta=None, limits=None, n=None):
    k = len(a)
    return DHRobot("standard", a=np.array(a, float), alpha=np.array(alpha, float), d=np.array(d, float),
                   theta=np.zeros(k) if theta is None else np.array(theta, float),
                   limits=np.tile([-PI, PI], (k, 1)) if limits is None else limits, name=name).to_chain()


def omx():
    # OpenManipulator-X (ROBOTIS e-manual): base yaw, then three parallel pitch axes; the
    # 0.128 m + 0.024 m L-shaped upper arm as one link of 0.130 m at an angle offset
    off = np.arctan2(0.024, 0.128)
    return _dh([0, np.hypot(0.128, 0.024), 0.124, 0.126], [PI / 2, 0, 0, 0], [0.077, 0, 0, 0], "omx",
               theta=[0, -off, off, 0])


def widowx():
    # WidowX/ReactorX 5-DOF-like: yaw, three pitch axes, a wrist roll whose axis holds the point
    return _dh([0, 0.2, 0.2, 0, 0], [PI / 2, 0, 0, PI / 2, 0], [0.11, 0, 0, 0, 0.15], "wx5")


def offset_tool():
    # SO-100/Koch-like with the tool point 30 mm off the roll axis: pitch and q5 both move it
    return _dh([0, 0.11, 0.13, 0, 0.03], [PI / 2, 0, 0, PI / 2, 0], [0.09, 0, 0, 0, 0.1], "so100ish",
               theta=[0, 0.3, -0.3, PI / 2, 0])


def core_1x2():
    # a 4R whose axes 1 and 2 meet and axes 2-4 are general: the 3R core 1-3 with q4 free
    return _dh([0, 0.3, 0.1, 0.08], [PI / 2, 0.4, -PI / 2, 0.7], [0.2, 0.0, 0.1, 0.05], "core12")


def scara_tilt():
    # three parallel axes first (SCARA-like), then one across them: a "pitch last" core
    return _dh([0.3, 0.25, 0, 0.1], [0, 0, PI / 2, 0], [0.1, 0, 0, 0.05], "scara4")


def arm3_wrist2():
    # a 3R arm (axes 2 ∥ 3) with two wrist axes meeting at the point: both free, neither moves it
    return _dh([0, 0.4, 0, 0, 0], [PI / 2, 0, PI / 2, -PI / 2, 0], [0.3, 0, 0, 0.35, 0], "3r+2")


def _point(chain, q):
    return chain.fk(q)[..., :3, 3]


def dense_search(chain, p, C, v, seeds=300, seed=0):
    """Distinct solutions of ``fk(q)[:3, 3] = p, C q = v`` (modulo 2π) that damped Newton steps
    reach from many random seeds: an independent route (finite differences of `Chain.fk`)."""
    n = chain.dof
    lo, hi = seed_range(chain)
    q = np.random.default_rng(seed).uniform(lo, hi, (seeds, n))
    h = 1e-7

    def res(qq):
        return np.concatenate([_point(chain, qq) - p, qq @ C.T - v], axis=-1)

    for _ in range(60):
        r = res(q)
        J = np.stack([(res(q + h * e) - res(q - h * e)) / (2 * h) for e in np.eye(n)], axis=-1)
        lam = 1e-9 + 1e-2 * np.einsum("si,si->s", r, r)
        A = np.swapaxes(J, 1, 2) @ J + lam[:, None, None] * np.eye(n)
        q = q - np.linalg.solve(A, (np.swapaxes(J, 1, 2) @ r[..., None]))[..., 0]
    r = np.abs(res(q)).max(axis=1)
    out: list[np.ndarray] = []
    lim = chain.coordinate_limits
    q = q[r < 1e-10]
    if lim is not None:  # a 2π copy within the limits (joints of a range under a turn)
        q = lim[:, 0] + np.mod(q - lim[:, 0], 2 * PI)
        q = q[np.all(q <= lim[:, 1], axis=1)]
    for x in wrapped(q):
        if not any(np.abs(wrapped(x - o)).max() < 1e-6 for o in out):
            out.append(x)
    return np.array(out).reshape(-1, n)


def _check(chain, p, res, v, index=()):
    """Every solution verified by FK and by its free parameters; none that the dense search
    finds missing."""
    cf = closed_form(chain)
    sols = res.solutions(index)
    assert sols.shape[0] == int(res.count[index])
    np.testing.assert_allclose(_point(chain, sols), np.broadcast_to(p, (sols.shape[0], 3)), atol=1e-10)
    np.testing.assert_allclose(wrapped(sols @ cf.free_rows.T - v), 0, atol=1e-10)
    np.testing.assert_allclose(res.free[index], v)
    found = dense_search(chain, p, cf.free_rows, v)
    assert found.shape[0] > 0
    for q in found:
        assert np.abs(wrapped(sols - q)).max(axis=1).min() < 1e-6, (q, sols)
    return sols


# ------------------------------------------------------------------------------ classification
def test_classes_of_4r_and_5r_chains():
    cf = closed_form(omx())
    assert (cf.kind, cf.core, cf.core_case, cf.free_names, cf.solutions) == \
        ("4R position", (0, 1, 2, 3), "pitch", ("pitch q2+q3+q4",), 4) and cf.exact
    cf = closed_form(widowx())
    assert cf.kind == "5R position" and cf.free_names == ("pitch q2+q3+q4", "q5")
    assert "joint 5 through the point" in cf.reason and "does not move it" in cf.reason
    cf = closed_form(offset_tool())
    assert cf.kind == "5R position" and cf.free_names == ("pitch q2+q3+q4", "q5") and "through" not in cf.reason
    cf = closed_form(core_1x2())
    assert (cf.core, cf.core_case, cf.free_names, cf.arm) == ((0, 1, 2), "1 ∩ 2", ("q4",), "axes 1 ∩ 2")
    cf = closed_form(scara_tilt())
    assert (cf.core_case, cf.free_names) == ("pitch last", ("pitch q1+q2+q3",))
    cf = closed_form(arm3_wrist2())
    assert (cf.core, cf.core_case, cf.free_names) == ((0, 1, 2), "2 ∥ 3", ("q4", "q5"))
    assert "joints 4, 5 through the point" in cf.reason
    assert closed_form(tilted(widowx())).exact
    s = closed_form(widowx()).summary()
    assert s.startswith("closed-form IK: 5R position (axis 1, then axes 2, 3, 4 parallel), up to 4 solutions "
                        "per value of the free parameters (pitch q2+q3+q4, q5)")


def test_antiparallel_axes_give_a_signed_pitch():
    # axis 3 flipped (alpha 2 = π): the pitch is q2 - q3 + q4, still the rotation of the last
    # link about axis 2's direction from home
    arm = _dh([0, 0.2, 0.2, 0.1], [PI / 2, PI, 0, 0], [0.1, 0, 0, 0], "flip")
    cf = closed_form(arm)
    assert cf.free_names == ("pitch q2-q3-q4",) or cf.free_names == ("pitch q2-q3+q4",)
    q = np.array([0.3, 0.5, -0.7, 0.4])
    v = cf.free_rows @ q
    _check(arm, _point(arm, q), arm.ik_all(_point(arm, q), free=v), v)


def test_chains_in_no_class_say_why():
    rnd = _dh([0.05, 0.3, 0.1, 0.08], [PI / 2, 0.3, -PI / 2, 0.7], [0.2, 0.04, 0.1, 0.05], "gen4")
    cf = closed_form(rnd)
    assert cf.kind is None
    assert re.search(r"4R: axes 2, 3, 4 not parallel \(\d\.\d+ rad\)", cf.reason)
    assert re.search(r"axis 4 does not pass through the point \(\d+ mm away\)", cf.reason)
    res = rnd.ik_all(_point(rnd, np.array([0.1, 0.2, 0.3, 0.4])), seeds=20)
    assert res.method == "numerical fallback" and "not parallel" in res.reason
    # two moving joints (the last three axes through the point): its reach is a surface
    short = _dh([0, 0.3, 0, 0, 0], [PI / 2, PI / 2, -PI / 2, PI / 2, 0], [0.2, 0, 0, 0, 0], "short")
    assert "only joints 1, 2 move the point" in closed_form(short).reason
    assert "all parallel (a planar arm" in closed_form(kinchain.load("planar4r")).reason
    # joints that move the point in fewer than three directions: refused (a continuum on a
    # surface, not discrete solutions): the Panda's shoulder axes 1-3 meet in one point and
    # axis 4 holds frame 4's origin; the spatial 3R of Modern Robotics Ex. 4.2 has its tool
    # point on axis 3
    cf = closed_form(kinchain.load("panda").subchain(tip="frame4"))
    assert cf.kind is None and "joints 1, 2, 3 move the point in fewer than three directions" in cf.reason
    assert "fewer than three directions" in closed_form(kinchain.load("spatial3r")).reason
    # a prismatic joint: refused
    S = np.array([[0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 1.0], [0, 1, 0, -0.3, 0, 0], [0, 1, 0, -0.3, 0, 0.2]])
    M = np.eye(4)
    M[:3, 3] = [0.4, 0, 0.3]
    pr = Chain.from_poe(S, M, name="prismatic")
    cf = closed_form(pr)
    assert cf.kind is None and "prismatic" in cf.reason
    with pytest.raises(KinchainError, match="`free`"):
        pr.ik_all([0.3, 0.0, 0.3], free=[0.1])


# ------------------------------------------------------------------------------ solutions
def test_golden_planar_two_link_solutions():
    # Hand-derived: for a yaw + 3 parallel pitch arm (standard DH a = (0, L2, L3, L4), α1 = π/2),
    # r = ±√(x² + y²) (q1 = atan2(y, x) or +π), the wrist (r - L4 cos φ, z - d1 - L4 sin φ),
    # cos q3 = (|w|² - L2² - L3²) / (2 L2 L3), q2 = atan2(wz, wr) - atan2(L3 sin q3, L2 + L3 cos q3),
    # q4 = φ - q2 - q3 (the two-link arm: Spong, Hutchinson & Vidyasagar, Robot Modeling and
    # Control, 2006, §3.3)
    L2, L3, L4, d1 = 0.13, 0.124, 0.126, 0.077
    arm = _dh([0, L2, L3, L4], [PI / 2, 0, 0, 0], [d1, 0, 0, 0], "golden")
    p, phi = np.array([0.05, 0.02, 0.2]), 0.3  # both yaw roots reach it
    gold = []
    for q1, r in ((np.arctan2(p[1], p[0]), np.hypot(p[0], p[1])), (np.arctan2(p[1], p[0]) + PI, -np.hypot(p[0], p[1]))):
        wr, wz = r - L4 * np.cos(phi), p[2] - d1 - L4 * np.sin(phi)
        c3 = (wr**2 + wz**2 - L2**2 - L3**2) / (2 * L2 * L3)
        for q3 in (np.arccos(c3), -np.arccos(c3)):
            q2 = np.arctan2(wz, wr) - np.arctan2(L3 * np.sin(q3), L2 + L3 * np.cos(q3))
            gold.append(wrapped(np.array([q1, q2, q3, phi - q2 - q3])))
    res = arm.ik_all(p, free=phi)
    sols = res.solutions()
    assert res.method == "closed-form 4R position" and sols.shape == (4, 4)
    for g in gold:
        assert np.abs(wrapped(sols - g)).max(axis=1).min() < 1e-12
    assert set(res.branch[:4].tolist()) == {0, 1, 2, 3} and not res.singular[:4].any()


_FAMILIES = [omx, widowx, offset_tool, core_1x2, scara_tilt, arm3_wrist2, lambda: tilted(widowx())]


@pytest.mark.parametrize("make", _FAMILIES)
def test_every_numerical_solution_is_found(make):
    chain = make()
    cf = closed_form(chain)
    assert cf.exact and cf.free_rows is not None
    q = np.random.default_rng(4).uniform(-2.5, 2.5, (3, chain.dof))
    p = _point(chain, q)
    v = q @ cf.free_rows.T
    res = chain.ik_all(p, free=v)
    assert res.method == f"closed-form {chain.dof}R position" and res.free.shape == v.shape
    for i in range(3):
        sols = _check(chain, p[i], res, v[i], (i,))
        assert np.abs(wrapped(sols - q[i])).max(axis=1).min() < 1e-9  # the source configuration


_WX, _SO = widowx(), offset_tool()


@settings(max_examples=40, deadline=None, derandomize=True)
@given(arrays(np.float64, 5, elements=st.floats(-3.0, 3.0)), st.booleans())
def test_the_source_configuration_is_always_a_solution(q, roll_through):
    # identity: q is among the solutions of its own point at its own free parameters (at a
    # singular solution, which stands for a continuum, only FK and the free values are compared)
    chain = _WX if roll_through else _SO
    C = closed_form(chain).free_rows
    p = _point(chain, q)
    res = chain.ik_all(p, free=C @ q)
    sols = res.solutions()
    np.testing.assert_allclose(_point(chain, sols), np.broadcast_to(p, (sols.shape[0], 3)), atol=1e-10)
    np.testing.assert_allclose(wrapped(sols @ C.T - C @ q), 0, atol=1e-10)
    if not res.singular[: sols.shape[0]].any():
        assert np.abs(wrapped(sols - q)).max(axis=1).min() < 1e-6


@pytest.mark.parametrize(("robot", "tip", "free"), [("puma560", "frame4", ("q4",)), ("puma560", "frame5", ("q4", "q5")),
                                                   ("ur5", "link4", ("q4",)), ("panda", "frame5", ("q1", "q5"))])
def test_sub_chains_of_6r_and_7r_arms(robot, tip, free):
    # position targets of the first 4 or 5 joints of an arm (the wrist point of the PUMA, the
    # UR5's link 4, the Panda's frame 5): their sub-chains are position families
    sub = kinchain.load(robot).subchain(tip=tip)
    cf = closed_form(sub)
    assert cf.kind == f"{sub.dof}R position" and cf.free_names == free and cf.exact
    lim = sub.coordinate_limits
    q = np.random.default_rng(7).uniform(0.9 * lim[:, 0], 0.9 * lim[:, 1], (2, sub.dof))
    p = _point(sub, q)
    v = q @ cf.free_rows.T
    res = sub.ik_all(p, free=v)
    for i in range(2):
        sols = _check(sub, p[i], res, v[i], (i,))
        assert np.abs(sols - q[i]).max(axis=1).min() < 1e-9


_ROBOTS = example_robots_dir()
_SO_ARM = Path(_ROBOTS or "/nonexistent") / "so_arm_description" / "urdf"


@pytest.mark.skipif(not _SO_ARM.is_dir(), reason="example-robot-data's SO-ARM URDFs not installed")
@pytest.mark.parametrize(("urdf", "tip", "through"), [("so100.urdf", "gripper", True),
                                                      ("so101.urdf", "gripper_frame_link", False)])
def test_so_arm_urdfs(urdf, tip, through):
    # the SO-100/SO-101 URDFs of example-robot-data (joint limits under a turn): yaw, three pitch
    # axes and a roll, whose axis holds the gripper link's origin but not the SO-101's tool frame
    arm = kinchain.load(str(_SO_ARM / urdf), tip=tip)
    cf = closed_form(arm)
    assert cf.kind == "5R position" and cf.free_names == ("pitch q2+q3+q4", "q5") and cf.exact
    assert ("joint 5 through the point" in cf.reason) == through
    lim = arm.coordinate_limits
    q = np.random.default_rng(1).uniform(lim[:, 0], lim[:, 1], (3, 5))
    p = _point(arm, q)
    v = q @ cf.free_rows.T
    res = arm.ik_all(p, free=v)
    for i in range(3):
        sols = _check(arm, p[i], res, v[i], (i,))
        assert np.abs(sols - q[i]).max(axis=1).min() < 1e-9


@pytest.mark.parametrize("make", [omx, widowx, core_1x2, scara_tilt])
def test_calibrated_like_chains(make):
    cal = perturbed(make(), 2)
    cf = closed_form(cal)
    assert cf.kind is not None and cf.kind.endswith("R position") and not cf.exact
    q = np.random.default_rng(5).uniform(-2.5, 2.5, (3, cal.dof))
    p = _point(cal, q)
    v = q @ cf.free_rows.T
    res = cal.ik_all(p, free=v)
    assert "idealised" in res.method and 0 < res.deviation <= 0.01
    for i in range(3):
        sols = _check(cal, p[i], res, v[i], (i,))
        assert np.abs(wrapped(sols - q[i])).max(axis=1).min() < 1e-9


def test_default_free_parameters_are_the_references():
    arm = widowx()
    C = closed_form(arm).free_rows
    q = np.array([0.2, 0.4, -0.8, 0.3, 1.1])
    p = _point(arm, q)
    res = arm.ik_all(p, q_ref=q)
    np.testing.assert_allclose(res.free, C @ q)
    assert np.abs(res.solutions()[0] - q).max() < 1e-9  # the reference itself, first
    mid = arm.ik_all(p)  # the middle of the range: pitch 0, q5 0
    np.testing.assert_allclose(mid.free, [0.0, 0.0])


def test_batched_equals_looped():
    arm = offset_tool()
    C = closed_form(arm).free_rows
    q = np.random.default_rng(6).uniform(-2, 2, (2, 3, 5))
    p = _point(arm, q)
    v = q @ C.T
    res = arm.ik_all(p, free=v)
    assert res.q.shape[:2] == (2, 3) and res.free.shape == (2, 3, 2)
    for i in range(2):
        for j in range(3):
            one = arm.ik_all(p[i, j], free=v[i, j])
            k = int(one.count)
            assert int(res.count[i, j]) == k
            np.testing.assert_allclose(res.q[i, j, :k], one.q[:k], atol=1e-12)
            np.testing.assert_array_equal(res.branch[i, j, :k], one.branch[:k])
    one_free = arm.ik_all(p, free=v[0, 0])  # one value for every target
    np.testing.assert_allclose(one_free.free, np.broadcast_to(v[0, 0], (2, 3, 2)))


def test_sweep_of_the_free_parameters():
    arm = omx()
    q = np.array([0.3, 0.2, 0.5, -0.4])
    p = _point(arm, q)
    sw = sweep_free(arm, p, 24)
    assert sw.q.shape[0] == 24 and sw.count.max() >= 2 and sw.branch.max() >= 0
    np.testing.assert_allclose(sw.free[:, 0], -PI + 2 * PI * np.arange(24) / 24)
    for k in range(24):
        s = sw.solutions((k,))
        np.testing.assert_allclose(_point(arm, s), np.broadcast_to(p, (s.shape[0], 3)), atol=1e-10)
    grid = sweep_free(widowx(), _point(widowx(), np.zeros(5) + 0.3), 5)  # pitch x q5 over its limits
    assert grid.q.shape[0] == 25
    np.testing.assert_allclose(np.unique(grid.free[:, 1]), np.linspace(-PI, PI, 5))
    given = sweep_free(arm, p, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(given.free[:, 0], [0.1, 0.2, 0.3])
    with pytest.raises(KinchainError, match="position family"):
        sweep_free(_dh([0.05, 0.4, 0.3], [PI / 2, 0, 0], [0.3, 0, 0], "3r"), p)


def test_branch_of_keeps_the_branch_and_the_free_parameters():
    arm = widowx()
    C = closed_form(arm).free_rows
    q0 = np.array([0.2, 0.6, -1.2, 0.4, 0.5])
    path = q0 + np.linspace(0, 0.3, 8)[:, None] * np.array([0.5, -0.4, 0.6, 0.3, 0.0])
    qc = q0
    for qt in path:
        r = arm.ik(_point(arm, qt), branch_of=qc)
        assert r.success
        np.testing.assert_allclose(C @ r.q, C @ qc, atol=1e-10)  # the reference's pitch and q5
        assert np.abs(r.q - qc).max() < 0.3
        qc = r.q


def test_unreachable_errors_and_pose_targets():
    arm = widowx()
    res = arm.ik_all([2.0, 0, 0])
    assert int(res.count) == 0 and res.solutions().shape == (0, 5)
    with pytest.raises(KinchainError, match=r"`free` with shape \(\.\.\., 2\)"):
        arm.ik_all([0.2, 0, 0.2], free=[0.1, 0.2, 0.3])
    with pytest.raises(KinchainError, match="`free`"):
        arm.ik_all([0.2, 0, 0.2], free=[np.nan, 0.0])
    with pytest.raises(KinchainError, match="takes position targets"):
        arm.ik_all(np.eye(4), free=[0.1, 0.2])
    r = arm.ik_all(arm.fk(np.full(5, 0.2)), seeds=10)  # a pose: the numerical fallback, says so
    assert r.method == "numerical fallback" and "5R position" in r.reason


def test_cli_all_and_info(tmp_path, capsys):
    from kinchain.cli import main
    from kinchain.urdf.export import chain_to_urdf

    arm = widowx()
    path = tmp_path / "wx5.urdf"
    path.write_text(chain_to_urdf(arm, name="wx5"), encoding="utf-8")
    q = np.array([0.2, 0.4, -0.8, 0.3, 1.1])
    p = _point(arm, q)
    C = closed_form(arm).free_rows
    free = C @ q
    assert main(["ik", str(path), "--pose", *map(repr, p.tolist()), "--all", "--free", *map(repr, free.tolist()),
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    sols = np.array(out["q"])
    assert out["method"] == "closed-form 5R position" and out["count"] == sols.shape[0] >= 2
    assert out["free"] == dict(zip(["pitch q2+q3+q4", "q5"], free.tolist(), strict=True))
    np.testing.assert_allclose(_point(arm, sols), np.broadcast_to(p, (sols.shape[0], 3)), atol=1e-10)
    assert np.abs(wrapped(sols - q)).max(axis=1).min() < 1e-8
    assert main(["ik", str(path), "--pose", *map(repr, p.tolist()), "--all"]) == 0
    text = capsys.readouterr().out
    assert "free parameters [rad]: pitch q2+q3+q4 = 0, q5 = 0" in text
    # with --degrees the free parameters are angles in degrees, given and printed, as the joints
    assert main(["ik", str(path), "--pose", *map(repr, p.tolist()), "--all", "--degrees", "--free",
                 *map(repr, np.degrees(free).tolist())]) == 0
    text = capsys.readouterr().out
    shown = ", ".join(f"{k} = {v:.10g}" for k, v in zip(["pitch q2+q3+q4", "q5"], np.degrees(free), strict=True))
    assert f"free parameters [deg]: {shown}" in text
    assert main(["ik", str(path), "--pose", *map(repr, p.tolist()), "--all", "--degrees", "--free",
                 *map(repr, np.degrees(free).tolist()), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["free"] == pytest.approx(
        dict(zip(["pitch q2+q3+q4", "q5"], free.tolist(), strict=True)), abs=1e-12)  # JSON in SI, as q
    assert main(["ik", str(path), "--pose", *map(repr, p.tolist()), "--free", "0.1"]) == 2
    assert "--free goes with --all" in capsys.readouterr().err
    assert main(["info", str(path)]) == 0
    assert "closed-form IK: 5R position (axis 1, then axes 2, 3, 4 parallel), up to 4 solutions per value of " \
           "the free parameters (pitch q2+q3+q4, q5)" in capsys.readouterr().out
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)["closed_form_ik"]
    assert (info["class"], info["free_parameters"], info["core_joints"], info["generic_solutions"]) == \
        ("5R position", ["pitch q2+q3+q4", "q5"], [1, 2, 3, 4], 4)
