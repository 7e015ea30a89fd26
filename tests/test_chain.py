"""`Chain` and the PoE functions: space = body FK, Jacobians vs finite differences on SE(3),
batching, frames, base/tool, subchains, mimic couplings, validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given

import kinchain
from kc_helpers import ATOL, BATCH_SHAPES, assert_close, sample_transforms, seeds
from kinchain import Chain, KinchainError, fk_body, fk_space, jacobian_body, jacobian_space
from kinchain.lie import se3
from kinchain.robots import names as robot_names


def random_chain(rng: np.random.Generator, n: int, prismatic_every: int = 3) -> Chain:
    """Random screws (some prismatic, some helical) and a random home pose."""
    rows, types = [], []
    for i in range(n):
        w = rng.normal(size=3)
        if i % prismatic_every == prismatic_every - 1:
            rows.append(se3.prismatic_axis(w))
            types.append("prismatic")
        else:
            rows.append(se3.screw_axis(w, rng.normal(size=3), rng.uniform(-0.1, 0.1) * (i % 2)))
            types.append("revolute")
    M = sample_transforms(rng)
    return Chain.from_poe(np.array(rows), M, joint_types=types, name=f"random{n}")


def random_q(rng, chain, shape):
    return rng.uniform(-np.pi, np.pi, size=(*shape, chain.dof))


ALL_ROBOTS = robot_names()


# ----------------------------------------------------------------------------- space = body
@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_space_equals_body_on_thousands_of_configurations(name):
    chain = kinchain.load(name)
    q = random_q(np.random.default_rng(0), chain, (2000,))
    Ts = chain.fk(q, method="space")
    Tb = chain.fk(q, method="body")
    assert_close(Ts, Tb, atol=ATOL, rtol=0)
    assert_close(fk_space(chain.screws, chain.home, q),
                               fk_body(chain.body_screws, chain.home, q), atol=ATOL, rtol=0)


@given(seeds)
def test_space_equals_body_random_chains(seed):
    rng = np.random.default_rng(seed)
    chain = random_chain(rng, int(rng.integers(1, 9)))
    q = random_q(rng, chain, (50,))
    assert_close(chain.fk(q), chain.fk(q, method="body"), atol=1e-11, rtol=0)


def test_fk_home_is_M():
    for name in ALL_ROBOTS:
        chain = kinchain.load(name)
        np.testing.assert_array_equal(chain.fk(np.zeros(chain.dof), backend="numpy"), chain.home)
        assert_close(chain.fk(np.zeros(chain.dof)), chain.home, atol=1e-15)  # compiled path


def test_fk_space_doc_example_planar_2r():
    # Two unit links about z: at θ = (π/2, -π/2) the tip is at (1, 1).
    S = [[0, 0, 1, 0, 0, 0], [0, 0, 1, 0, -1, 0]]
    M = np.eye(4)
    M[0, 3] = 2.0
    assert_close(fk_space(S, M, [np.pi / 2, -np.pi / 2])[:3, 3], [1, 1, 0],
                               atol=1e-15)


# ----------------------------------------------------------------------------- Jacobians
def _central_twists(chain, q, h=1e-6):
    """Column i: space twist from T(q ± h e_i) T(q)⁻¹ and body twist from T(q)⁻¹ T(q ± h e_i)."""
    T = chain.fk(q)
    Ti = se3.inv(T)
    Js = np.empty((6, chain.dof))
    Jb = np.empty((6, chain.dof))
    for i in range(chain.dof):
        dq = np.zeros(chain.dof)
        dq[i] = h
        Tp, Tm = chain.fk(q + dq), chain.fk(q - dq)
        Js[:, i] = (se3.log(Tp @ Ti) - se3.log(Tm @ Ti)) / (2 * h)
        Jb[:, i] = (se3.log(Ti @ Tp) - se3.log(Ti @ Tm)) / (2 * h)
    return Js, Jb


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_jacobians_match_finite_differences_on_the_manifold(name):
    chain = kinchain.load(name)
    rng = np.random.default_rng(1)
    for q in random_q(rng, chain, (5,)):
        Js_fd, Jb_fd = _central_twists(chain, q)
        assert_close(chain.jacobian(q, kind="space"), Js_fd, atol=1e-8)
        assert_close(chain.jacobian(q, kind="body"), Jb_fd, atol=1e-8)


@given(seeds)
def test_first_order_motion_T_q_plus_delta(seed):
    """T(q + δ) ≈ exp([J_s δ]) T(q) with an O(|δ|²) error."""
    rng = np.random.default_rng(seed)
    chain = random_chain(rng, 6)
    q = random_q(rng, chain, ())
    d = rng.normal(size=chain.dof)
    errs = []
    for eps in (1e-3, 1e-4):
        delta = eps * d
        pred = se3.exp(chain.jacobian(q) @ delta) @ chain.fk(q)
        errs.append(np.abs(chain.fk(q + delta) - pred).max())
    scale = 1 + np.abs(chain.screws).max() ** 2 * np.abs(d).sum() ** 2
    assert errs[1] < 1e-7 * scale
    assert errs[1] < errs[0] / 20 + 1e-13  # second order: ×100 smaller for ×10 smaller δ


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_body_jacobian_is_adjoint_of_space_jacobian(name):
    chain = kinchain.load(name)
    q = random_q(np.random.default_rng(2), chain, (100,))
    Js, Jb = chain.jacobian(q, kind="space"), chain.jacobian(q, kind="body")
    Ad_bs = se3.adjoint(se3.inv(chain.fk(q)))
    assert_close(Jb, Ad_bs @ Js, atol=ATOL)
    # the methods' reference path is exactly the functional form
    assert_close(jacobian_space(chain.screws, q), chain.jacobian(q, kind="space", backend="numpy"), atol=0)
    assert_close(jacobian_body(chain.body_screws, q), chain.jacobian(q, kind="body", backend="numpy"), atol=0)
    assert_close(jacobian_space(chain.screws, q), Js, atol=ATOL)


def test_jacobian_at_home_columns_are_screws():
    chain = kinchain.load("ur5")
    q0 = np.zeros(6)
    np.testing.assert_array_equal(chain.jacobian(q0), chain.screws.T)
    assert_close(chain.jacobian(q0, kind="body"), chain.body_screws.T, atol=1e-15)


# ----------------------------------------------------------------------------- batches
@pytest.mark.parametrize("shape", [*BATCH_SHAPES, (0,), (2, 0)])
@pytest.mark.parametrize("what", ["fk_space", "fk_body", "fk_all", "jac_s", "jac_b", "frame"])
def test_batched_call_equals_loop(shape, what):
    chain = kinchain.load("panda")
    calls = {
        "fk_space": lambda q: chain.fk(q),
        "fk_body": lambda q: chain.fk(q, method="body"),
        "fk_all": chain.fk_all,
        "jac_s": lambda q: chain.jacobian(q, kind="space"),
        "jac_b": lambda q: chain.jacobian(q, kind="body"),
        "frame": lambda q: chain.fk(q, frame="frame4"),
    }
    f = calls[what]
    q = random_q(np.random.default_rng(3), chain, shape)
    out = f(q)
    single = f(np.zeros(chain.dof))
    assert out.shape == (*shape, *single.shape)
    for idx in np.ndindex(*shape):
        np.testing.assert_array_equal(out[idx], f(q[idx]))


def test_q_as_list_of_ints_and_float32():
    chain = kinchain.load("planar3r")
    np.testing.assert_array_equal(chain.fk([0, 0, 0]), chain.home)
    T32 = chain.fk(np.zeros(3, dtype=np.float32) + 0.1)
    assert T32.dtype == np.float32
    assert_close(T32, chain.fk(np.full(3, 0.1)), atol=1e-6)


# ----------------------------------------------------------------------------- frames
@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_fk_all_and_named_frames_agree(name):
    chain = kinchain.load(name)
    q = random_q(np.random.default_rng(4), chain, (7,))
    F = chain.fk_all(q)
    assert F.shape == (7, len(chain.frame_names), 4, 4)
    assert_close(F[:, -1], chain.fk(q), atol=ATOL)
    for j, fname in enumerate(chain.frame_names):
        assert_close(chain.fk(q, frame=fname), F[:, j], atol=ATOL)
        assert_close(chain.fk(q, frame=j), F[:, j], atol=ATOL)
    assert_close(chain.fk_all(np.zeros(chain.dof)), chain.frame_homes, atol=1e-15)


def test_frame_is_moved_only_by_preceding_joints():
    chain = kinchain.load("ur5")
    q = np.random.default_rng(5).uniform(-3, 3, 6)
    q2 = q.copy()
    q2[3:] += 1.0  # joints 4..6 do not move link3
    np.testing.assert_array_equal(chain.fk(q, frame="link3"), chain.fk(q2, frame="link3"))


def test_frame_errors():
    chain = kinchain.load("ur5")
    with pytest.raises(KinchainError, match=r"unknown frame 'nope'.*base"):
        chain.fk(np.zeros(6), frame="nope")
    with pytest.raises(KinchainError, match="out of range"):
        chain.fk(np.zeros(6), frame=99)
    assert chain.frame_index(-1) == len(chain.frame_names) - 1


# ----------------------------------------------------------------------------- base / tool
@given(seeds)
def test_with_base_and_with_tool(seed):
    rng = np.random.default_rng(seed)
    chain = kinchain.load("ur5")
    T_s0, T_nb = sample_transforms(rng, (2,))
    q = random_q(rng, chain, (10,))
    mounted = chain.with_base(T_s0).with_tool(T_nb)
    assert_close(mounted.fk(q), T_s0 @ chain.fk(q) @ T_nb, atol=1e-11)
    assert_close(mounted.fk(q, method="body"), mounted.fk(q), atol=1e-11)
    # spatial twists transform with Ad_{T_s0}; body twists of the tool with Ad_{T_nb^-1}
    assert_close(mounted.jacobian(q), se3.adjoint(T_s0) @ chain.jacobian(q),
                               atol=1e-11)
    assert_close(mounted.jacobian(q, kind="body"),
                               se3.adjoint(se3.inv(T_nb)) @ chain.jacobian(q, kind="body"), atol=1e-11)
    assert mounted.frame_names[-1] == "tool" and "tool_flange" in mounted.frame_names


def test_with_base_tool_bad_input():
    chain = kinchain.load("ur5")
    with pytest.raises(KinchainError, match="`T_s0`"):
        chain.with_base(np.eye(3))
    with pytest.raises(KinchainError, match="`T_nb`"):
        chain.with_tool(2 * np.eye(4))
    # one transform, not a batch (a batch used to fail deep in numpy with a broadcasting error)
    with pytest.raises(KinchainError, match=r"`T_s0` with shape \(4, 4\), got \(2, 4, 4\)"):
        chain.with_base(np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(KinchainError, match=r"`T_nb` with shape \(4, 4\), got \(2, 4, 4\)"):
        chain.with_tool(np.tile(np.eye(4), (2, 1, 1)))


# ----------------------------------------------------------------------------- subchain
@pytest.mark.parametrize("base, tip", [("link2", "link5"), ("base", "link3"), ("link1", None),
                                       (None, "link6"), ("link4", "link4")])
def test_subchain_is_relative_pose(base, tip):
    chain = kinchain.load("ur5")
    sub = chain.subchain(base, tip)
    b = 0 if base is None else chain.frame_index(base)
    t = len(chain.frame_names) - 1 if tip is None else chain.frame_index(tip)
    j0, j1 = chain.frame_joints[b], chain.frame_joints[t]
    assert sub.dof == j1 - j0
    assert sub.joint_names == chain.joint_names[j0:j1]
    q = random_q(np.random.default_rng(6), chain, (20,))
    F = chain.fk_all(q)
    expected = se3.inv(F[:, b]) @ F[:, t]
    assert_close(sub.fk(q[:, j0:j1]), expected, atol=1e-12)
    assert_close(sub.fk(q[:, j0:j1], method="body"), expected, atol=1e-12)


def test_subchain_errors():
    chain = kinchain.load("ur5")
    with pytest.raises(KinchainError, match="not after"):
        chain.subchain("link5", "link2")
    with pytest.raises(KinchainError, match="unknown frame"):
        chain.subchain("nope")


# ----------------------------------------------------------------------------- mimic coupling
def _coupled_chain():
    base = kinchain.load("planar3r")
    # joint3 mimics joint2: θ3 = -0.5 θ2 + 0.1
    return Chain(
        screws=base.screws, frame_homes=base.frame_homes, frame_joints=base.frame_joints,
        frame_names=base.frame_names, joint_names=base.joint_names, joint_types=base.joint_types,
        coupling=np.array([[1.0, 0.0], [0.0, 1.0], [0.0, -0.5]]),
        coupling_offset=np.array([0.0, 0.0, 0.1]), name="coupled",
    )


def test_mimic_coupling_fk_and_jacobian():
    chain = _coupled_chain()
    plain = kinchain.load("planar3r")
    assert chain.dof == 2 and chain.n_joints == 3
    assert chain.coordinate_names == ("joint1", "joint2")
    q = np.array([0.3, -0.8])
    theta = np.array([0.3, -0.8, 0.5 * 0.8 + 0.1])
    assert_close(chain.fk(q), plain.fk(theta), atol=1e-15)
    J = chain.jacobian(q)
    assert J.shape == (6, 2)
    h = 1e-6
    T, Ti = chain.fk(q), se3.inv(chain.fk(q))
    for i in range(2):
        dq = np.zeros(2)
        dq[i] = h
        fd = (se3.log(chain.fk(q + dq) @ Ti) - se3.log(chain.fk(q - dq) @ Ti)) / (2 * h)
        assert_close(J[:, i], fd, atol=1e-8)
    del T
    with pytest.raises(KinchainError, match="mimic"):
        chain.subchain("link1", "link2")


# ----------------------------------------------------------------------------- from_poe
def test_from_poe_defaults_and_normalisation():
    S = np.array([[0, 0, 2.0, 0, -2.0, 0], [0, 0, 0, 0, 0, 3.0]])
    with pytest.warns(UserWarning, match="normalised"):
        chain = Chain.from_poe(S, np.eye(4))
    assert chain.joint_types == ("revolute", "prismatic")
    assert chain.joint_names == ("joint1", "joint2")
    np.testing.assert_array_equal(chain.screws, [[0, 0, 1, 0, -1, 0], [0, 0, 0, 0, 0, 1]])
    assert chain.frame_names == ("base", "link1", "link2", "tool")
    # default link frames sit on the joint axes
    assert_close(chain.frame_homes[1][:3, 3], [1, 0, 0], atol=1e-15)


def test_chain_is_frozen_and_read_only():
    chain = kinchain.load("ur5")
    with pytest.raises(dataclasses.FrozenInstanceError):
        chain.name = "x"  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        chain.screws[0, 0] = 5.0
    with pytest.raises(ValueError, match="read-only"):
        chain.home[0, 0] = 5.0


@pytest.mark.parametrize("kwargs, match", [
    ({"screws": np.zeros((2, 5))}, "`screws`"),
    ({"screws": np.zeros(6)}, "`screws`"),
    ({"M": np.eye(3)}, "`M`"),
    ({"M": np.zeros((2, 4, 4))}, "`M`"),
    ({"joint_types": ["revolute"]}, "`joint_types`"),
    ({"joint_types": ["revolute", "hinge"]}, "hinge"),
    ({"joint_names": ["a"]}, "`joint_names`"),
    ({"joint_names": ["a", "a"]}, "duplicates"),
    ({"screws": [[0, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0]]}, "joint1"),
    ({"screws": [[0, 0, 1, 0, 0, 0], [0, 0, 1, 0, 0, 0]], "joint_types": ["revolute", "prismatic"]},
     "joint2.*prismatic"),
    ({"limits": [[0, 1]]}, "`limits`"),
    ({"limits": [[1, 0], [0, 1]]}, "`limits`"),
    ({"link_homes": np.eye(4)[None]}, "`link_homes`"),
    ({"screws": [[np.nan, 0, 1, 0, 0, 0], [0, 0, 1, 0, 0, 0]]}, "`screws`.*finite"),
])
def test_from_poe_bad_input(kwargs, match):
    args = {"screws": [[0, 0, 1, 0, 0, 0], [0, 0, 1, 0, -1, 0]], "M": np.eye(4)}
    args.update(kwargs)
    S, M = args.pop("screws"), args.pop("M")
    with pytest.raises(KinchainError, match=match):
        Chain.from_poe(S, M, **args)


def test_chain_constructor_validation():
    good = kinchain.load("planar3r")
    fields = {f: getattr(good, f) for f in ("screws", "frame_homes", "frame_joints", "frame_names",
                                             "joint_names", "joint_types")}
    bad_cases = [
        ({"frame_joints": (0, 2, 1, 3, 3)}, "`frame_joints`"),
        ({"frame_joints": (0, 1, 2, 3, 2)}, "`frame_joints`"),
        ({"frame_names": ("a", "b")}, "`frame_names`"),
        ({"frame_names": ("a", "a", "b", "c", "d")}, "duplicates"),
        ({"screws": good.screws * 2}, "revolute screw with"),
        ({"frame_homes": np.zeros((5, 4, 4))}, "`frame_homes`"),
        ({"coupling": np.eye(2)}, "`coupling`"),
        ({"coupling_offset": np.zeros(3)}, "coupling_offset"),
    ]
    for change, match in bad_cases:
        with pytest.raises(KinchainError, match=match):
            Chain(**{**fields, **change})


# ----------------------------------------------------------------------------- bad q and args
@pytest.mark.parametrize("call, match", [
    (lambda c: c.fk(np.zeros(5)), r"expected `q` with shape \(\.\.\., 6\), got \(5,\)"),
    (lambda c: c.fk(np.zeros((2, 7))), "`q`"),
    (lambda c: c.fk([0, 0, 0, 0, 0, np.nan]), "`q`.*finite"),
    (lambda c: c.fk("000000"), "`q`"),
    (lambda c: c.fk(np.zeros(6), method="dh"), "`method`"),
    (lambda c: c.jacobian(np.zeros(6), kind="sideways"), "`kind`"),
    (lambda c: c.jacobian(np.zeros(6), frame="world"), "unknown frame"),
    (lambda c: c.jacobian(np.zeros(3)), "`q`"),
    (lambda c: c.fk_all(np.zeros(4)), "`q`"),
])
def test_chain_bad_arguments(call, match):
    with pytest.raises(KinchainError, match=match):
        call(kinchain.load("ur5"))


@pytest.mark.parametrize("call, match", [
    (lambda: fk_space(np.zeros((2, 5)), np.eye(4), [0, 0]), "`S`"),
    (lambda: fk_space(np.zeros(6), np.eye(4), [0]), "`S`"),
    (lambda: fk_space([[0, 0, 1, 0, 0, 0]], np.zeros((2, 4, 4)), [0]), "`M`"),
    (lambda: fk_space([[0, 0, 1, 0, 0, 0]], np.eye(4), [0, 0]), "`q`"),
    (lambda: fk_body([[0, 0, 1, 0, 0, 0]], np.eye(3), [0]), "`M`"),
    (lambda: fk_body(np.zeros((1, 6, 1)), np.eye(4), [0]), "`B`"),
    (lambda: jacobian_space([[0, 0, 1, 0, 0, 0]], [0, 0]), "`q`"),
    (lambda: jacobian_body(np.zeros((1, 7)), [0]), "`B`"),
])
def test_poe_functions_bad_arguments(call, match):
    with pytest.raises(KinchainError, match=match):
        call()


def test_repr():
    assert repr(kinchain.load("rrprrr")) == "Chain(name='rrprrr', dof=6, joints=RRPRRR, frames=8)"


def test_coordinate_limits():
    assert kinchain.load("planar3r").coordinate_limits is None
    ur5 = kinchain.load("ur5")
    np.testing.assert_array_equal(ur5.coordinate_limits, ur5.limits)
    base = kinchain.load("planar3r")
    lim = np.array([[-1.0, 1.0], [-2.0, 2.0], [-3.0, 3.0]])
    coupled = Chain(screws=base.screws, frame_homes=base.frame_homes,
                    frame_joints=base.frame_joints, frame_names=base.frame_names,
                    joint_names=base.joint_names, joint_types=base.joint_types, limits=lim,
                    coupling=np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 2.0]]))
    np.testing.assert_array_equal(coupled.coordinate_limits, lim[:2])


def test_poe_functions_refuse_batched_home():
    M = np.broadcast_to(np.eye(4), (2, 4, 4))
    with pytest.raises(KinchainError, match=r"`M` with shape \(4, 4\), got \(2, 4, 4\)"):
        fk_space([[0, 0, 1, 0, 0, 0]], M, [0.0])
    with pytest.raises(KinchainError, match="`M`"):
        Chain.from_poe([[0, 0, 1, 0, 0, 0]], M)


def test_chain_constructor_shape_checks():
    good = kinchain.load("planar3r")
    fields = {f: getattr(good, f) for f in ("screws", "frame_homes", "frame_joints", "frame_names",
                                             "joint_names", "joint_types")}
    with pytest.raises(KinchainError, match=r"`screws` with shape \(n, 6\)"):
        Chain(**{**fields, "screws": good.screws[None]})
    with pytest.raises(KinchainError, match="`frame_homes`"):
        Chain(**{**fields, "frame_homes": good.frame_homes[0]})
    with pytest.raises(KinchainError, match=r"joint1.*type"):
        Chain(**{**fields, "joint_types": ("hinge", "revolute", "revolute")})
    with pytest.raises(KinchainError, match=r"joint3.*prismatic"):
        Chain(**{**fields, "joint_types": ("revolute", "revolute", "prismatic")})
