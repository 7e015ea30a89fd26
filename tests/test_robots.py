"""Built-in robots against independently computed references (to 1e-9, and mostly 1e-12):

- ur5: the golden pose of Modern Robotics (Lynch & Park 2017) Example 4.5, and a URDF-style
  chain of joint-to-joint offsets and rotations built from the book's Fig. 4.6 dimensions;
- planar3r / planar4r: closed-form trigonometry;
- spatial3r / rrprrr: URDF-style chains from the geometry stated in `kinchain.robots`;
- rrrp / puma560 / panda: the DH tables (as published, typed in here) multiplied joint by
  joint with plain 4x4 matrices; golden home poses computed by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import kinchain
from kc_helpers import assert_close, homog, rodrigues, rot_x, rot_z, trans
from kinchain import Chain, DHRobot, KinchainError, robots

REF_TOL = 1e-12  # the bar is 1e-9; the references agree far better


def urdf_style_fk(points, axes, types, M, q):
    """FK from joint-to-joint offsets: frames aligned with {s} at home, frame i on axis i at
    `points[i]`; T = Π_i Trans(p_i - p_{i-1}) Motion_i(q_i), then T_nb = Trans(-p_n) M."""
    T = np.eye(4)
    prev = np.zeros(3)
    for p, w, t, qi in zip(points, axes, types, q, strict=True):
        p = np.asarray(p, float)
        motion = homog(rodrigues(w, qi)) if t == "R" else trans(*(np.asarray(w, float) * qi))
        T = T @ trans(*(p - prev)) @ motion
        prev = p
    return T @ trans(*(-prev)) @ M


def dh_fk(convention, rows, types, q, tool=None):
    """rows: (a, alpha, d, theta) per joint; plain per-joint 4x4 products."""
    T = np.eye(4)
    for (a, alpha, d, theta), t, qi in zip(rows, types, q, strict=True):
        th = theta + (qi if t == "R" else 0.0)
        di = d + (qi if t == "P" else 0.0)
        if convention == "modified":
            T = T @ homog(rot_x(alpha)) @ trans(x=a) @ trans(z=di) @ homog(rot_z(th))
        else:
            T = T @ homog(rot_z(th)) @ trans(z=di) @ trans(x=a) @ homog(rot_x(alpha))
    return T if tool is None else T @ tool


def configs(n, k=200, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (k, n))


# ----------------------------------------------------------------------------- UR5
def test_ur5_golden_modern_robotics_example_4_5():
    """MR Example 4.5: θ2 = -π/2, θ5 = π/2, others 0."""
    T = kinchain.load("ur5").fk([0, -np.pi / 2, 0, 0, np.pi / 2, 0])
    golden = np.array([[0, -1, 0, 0.095], [1, 0, 0, 0.109], [0, 0, 1, 0.988], [0, 0, 0, 1]])
    assert_close(T, golden, atol=1e-9, rtol=0)


UR5 = dict(W1=0.109, W2=0.082, L1=0.425, L2=0.392, H1=0.089, H2=0.095)  # MR Fig. 4.6 (m)


def ur5_reference(q):
    W1, W2, L1, L2, H1, H2 = (UR5[k] for k in ("W1", "W2", "L1", "L2", "H1", "H2"))
    points = [(0, 0, 0), (0, 0, H1), (L1, 0, H1), (L1 + L2, 0, H1), (L1 + L2, W1, H1),
              (L1 + L2, W1, H1 - H2)]
    axes = [(0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0), (0, 0, -1), (0, 1, 0)]
    M = homog(np.array([[-1.0, 0, 0], [0, 0, 1], [0, 1, 0]]), [L1 + L2, W1 + W2, H1 - H2])
    return urdf_style_fk(points, axes, "RRRRRR", M, q)


def test_ur5_matches_geometric_reference():
    chain = kinchain.load("ur5")
    for q in configs(6):
        assert_close(chain.fk(q), ur5_reference(q), atol=REF_TOL)


def test_ur5_metadata():
    chain = kinchain.load("ur5")
    assert chain.joint_names == ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2",
                                 "wrist_3")
    assert_close(chain.limits, np.tile([-2 * np.pi, 2 * np.pi], (6, 1)))


# ----------------------------------------------------------------------------- planar
def planar_reference(lengths, q):
    c = np.cumsum(q)
    x = sum(L * np.cos(a) for L, a in zip(lengths, c, strict=True))
    y = sum(L * np.sin(a) for L, a in zip(lengths, c, strict=True))
    return homog(rot_z(c[-1]), [x, y, 0.0])


@given(st.lists(st.floats(0.05, 5.0), min_size=3, max_size=3),
       st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3))
def test_planar3r_closed_form_any_lengths(lengths, q):
    chain = kinchain.load("planar3r", L1=lengths[0], L2=lengths[1], L3=lengths[2])
    assert_close(chain.fk(q), planar_reference(lengths, q), atol=1e-11)


def test_planar3r_golden():
    # L = (1, 1, 1), θ = (π/2, -π/2, π/2): tip at (1, 2), pointing along +y.
    T = kinchain.load("planar3r").fk([np.pi / 2, -np.pi / 2, np.pi / 2])
    assert_close(T[:3, 3], [1.0, 2.0, 0.0], atol=1e-15)
    assert_close(T[:3, 0], [0.0, 1.0, 0.0], atol=1e-15)


def test_planar4r_closed_form():
    lengths = [0.4, 0.3, 0.2, 0.1]
    chain = kinchain.load("planar4r", L1=0.4, L2=0.3, L3=0.2, L4=0.1)
    assert chain.dof == 4
    for q in configs(4):
        assert_close(chain.fk(q), planar_reference(lengths, q), atol=REF_TOL)


# ----------------------------------------------------------------------------- spatial3r
@pytest.mark.parametrize("L1, L2", [(1.0, 1.0), (0.3, 0.7)])
def test_spatial3r_geometric_reference(L1, L2):
    # MR Example 4.2 / Fig. 4.3: ω1 = z through 0, ω2 = -y through (L1, 0, 0),
    # ω3 = x through (0, 0, -L2); M = [[0, 0, 1, L1], [0, 1, 0, 0], [-1, 0, 0, -L2]].
    M = homog(np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]), [L1, 0, -L2])
    points = [(0, 0, 0), (L1, 0, 0), (L1, 0, -L2)]
    axes = [(0, 0, 1), (0, -1, 0), (1, 0, 0)]
    chain = kinchain.load("spatial3r", L1=L1, L2=L2)
    for q in configs(3):
        assert_close(chain.fk(q), urdf_style_fk(points, axes, "RRR", M, q),
                                   atol=REF_TOL)


# ----------------------------------------------------------------------------- rrprrr
@pytest.mark.parametrize("L1, L2", [(1.0, 1.0), (0.5, 0.25)])
def test_rrprrr_geometric_reference(L1, L2):
    # MR Example 4.3 / Fig. 4.4: z and x through 0, slide along y, wrist y, x, y meeting at
    # (0, L1, 0); M = Trans(0, L1 + L2, 0).
    points = [(0, 0, 0), (0, 0, 0), (0, 0, 0), (0, L1, 0), (0, L1, 0), (0, L1, 0)]
    axes = [(0, 0, 1), (1, 0, 0), (0, 1, 0), (0, 1, 0), (1, 0, 0), (0, 1, 0)]
    M = trans(0, L1 + L2, 0)
    chain = kinchain.load("rrprrr", L1=L1, L2=L2)
    assert chain.joint_types[2] == "prismatic"
    for q in configs(6):
        assert_close(chain.fk(q), urdf_style_fk(points, axes, "RRPRRR", M, q),
                                   atol=REF_TOL)


def test_rrprrr_golden_slide():
    # Only the slide moves: the tool moves along y by θ3.
    T = kinchain.load("rrprrr").fk([0, 0, 0.3, 0, 0, 0])
    assert_close(T, trans(0, 2.3, 0), atol=1e-15)


# ----------------------------------------------------------------------------- DH robots
@pytest.mark.parametrize("L1, L2", [(1.0, 1.0), (0.4, 0.2)])
def test_rrrp_dh_reference(L1, L2):
    # rows (a_{i-1}, α_{i-1}, d_i, φ_i): (0, 0, 0, θ1), (0, π/2, 0, θ2), (L1, 0, 0, θ3),
    # (L2, π/2, θ4, 0)
    rows = [(0, 0, 0, 0), (0, np.pi / 2, 0, 0), (L1, 0, 0, 0), (L2, np.pi / 2, 0, 0)]
    chain = kinchain.load("rrrp", L1=L1, L2=L2)
    for q in configs(4):
        assert_close(chain.fk(q), dh_fk("modified", rows, "RRRP", q), atol=REF_TOL)


PUMA560_ROWS = [  # standard DH (a, α, d, θ offset): Corke's mdl_puma560 (Armstrong et al. 1986)
    (0.0, np.pi / 2, 0.6718, 0.0),
    (0.4318, 0.0, 0.0, 0.0),
    (0.0203, -np.pi / 2, 0.15005, 0.0),
    (0.0, np.pi / 2, 0.4318, 0.0),
    (0.0, -np.pi / 2, 0.0, 0.0),
    (0.0, 0.0, 0.0, 0.0),
]


def test_puma560_dh_reference():
    chain = kinchain.load("puma560")
    for q in configs(6):
        assert_close(chain.fk(q), dh_fk("standard", PUMA560_ROWS, "RRRRRR", q),
                                   atol=REF_TOL)


def test_puma560_golden_home():
    # By hand at q = 0: x = a2 + a3, y = -d3, z = d1 + d4, R = I (Corke's qz pose, whose
    # published (0.4521, -0.1500, 0.4318) has the base at shoulder height, d1 = 0).
    T = kinchain.load("puma560").fk(np.zeros(6))
    assert_close(T, homog(np.eye(3), [0.4521, -0.15005, 0.6718 + 0.4318]),
                               atol=1e-12)


PANDA_ROWS = [  # modified DH (a_{i-1}, α_{i-1}, d_i, θ): Franka Emika's published table
    (0.0, 0.0, 0.333, 0.0),
    (0.0, -np.pi / 2, 0.0, 0.0),
    (0.0, np.pi / 2, 0.316, 0.0),
    (0.0825, np.pi / 2, 0.0, 0.0),
    (-0.0825, -np.pi / 2, 0.384, 0.0),
    (0.0, np.pi / 2, 0.0, 0.0),
    (0.088, np.pi / 2, 0.0, 0.0),
]
PANDA_FLANGE = trans(z=0.107)


def test_panda_dh_reference():
    chain = kinchain.load("panda")
    for q in configs(7):
        assert_close(chain.fk(q), dh_fk("modified", PANDA_ROWS, "R" * 7, q,
                                                      PANDA_FLANGE), atol=REF_TOL)


def test_panda_golden_home():
    # At q = 0 the flange is at (a4 + a5 + a7, 0, d1 + d3 + d5 - d_F) = (0.088, 0, 0.926),
    # pointing down: R = diag(1, -1, -1).
    T = kinchain.load("panda").fk(np.zeros(7))
    assert_close(T, homog(np.diag([1.0, -1.0, -1.0]), [0.088, 0.0, 0.926]),
                               atol=1e-12)


def test_panda_limits_published():
    lim = kinchain.load("panda").limits
    assert_close(lim[3], [-3.0718, -0.0698])
    assert_close(lim[5], [-0.0175, 3.7525])


# ----------------------------------------------------------------------------- registry
@pytest.mark.parametrize("name", robots.names())
def test_every_robot_has_a_source_and_builds(name):
    doc = robots.ROBOTS[name].__doc__ or ""
    assert any(s in doc for s in ("Modern Robotics", "Corke", "Franka")), doc
    assert robots.summary(name)
    model = robots.get(name)
    assert isinstance(model, Chain | DHRobot)
    chain = kinchain.load(name)
    assert chain.name == name
    assert len(chain.joint_names) == chain.dof


def test_names_are_the_documented_set():
    assert set(robots.names()) == {"planar3r", "planar4r", "spatial3r", "rrprrr", "rrrp", "ur5",
                                   "puma560", "panda"}


@pytest.mark.parametrize("name, params, match", [
    ("planar3r", {"L1": -1.0}, "`L1`"),
    ("planar3r", {"L2": 0.0}, "`L2`"),
    ("planar3r", {"L3": float("nan")}, "`L3`"),
    ("planar3r", {"L1": "1"}, "`L1`"),
    ("planar3r", {"L1": True}, "`L1`"),
    ("planar3r", {"L9": 1.0}, "does not take"),
    ("ur5", {"L1": 1.0}, "does not take"),
    ("spatial3r", {"L2": -2}, "`L2`"),
    ("rrrp", {"L1": np.inf}, "`L1`"),
])
def test_bad_parameters(name, params, match):
    with pytest.raises(KinchainError, match=match):
        robots.get(name, **params)


def test_unknown_robot():
    with pytest.raises(KinchainError, match=r"unknown robot 'ur10'.*ur5"):
        robots.get("ur10")


def test_numpy_lengths_accepted():
    chain = kinchain.load("planar3r", L1=np.float32(0.5), L2=np.int64(2), L3=1)
    assert_close(chain.home[0, 3], 3.5)
