"""Static gravity torques (`Chain.gravity_torques`, `kinchain.gravity_torques`).

Evidence: pinocchio's ``computeGeneralizedGravity`` (an established rigid-body library) on real
URDFs of example-robot-data, built from the same files (chain joints set by name, every other
joint at 0; τ = -pinocchio's vector), including a prismatic torso with the robot's head and
gripper hanging off the chain, a chain whose base is not the root, a mimic joint on the chain
and a payload added to pinocchio's model as a body; the gradient of the potential energy
computed from `Chain.fk_all` by central differences (an independent route); hand derivations
for a planar arm and a vertical slide; invariances (base, tool, subchain, gravity direction),
batching, backends and the input checks. MJCF models against MuJoCo: tests/mjcf/test_gravity.py.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given

import kinchain
import kinchain.urdf as ku
from kc_helpers import BATCH_SHAPES, assert_close, example_robots_dir, sample_transforms, seeds
from kinchain import Chain, KinchainError
from kinchain.lie import se3

ROBOTS = example_robots_dir()
needs_robots = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data is not installed")

#: id -> (file, base, tip): what each case exercises is in its comment
CASES = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", None, "ee_link"),
    # the hand and both fingers hang off panda_hand (the second finger's mimic held at 0)
    "panda": ("panda_description/urdf/panda.urdf", None, "panda_hand"),
    # a prismatic finger on the chain
    "panda_finger": ("panda_description/urdf/panda.urdf", None, "panda_leftfinger"),
    # prismatic torso carrying the head, the arm and (below the tool link) the gripper
    "tiago": ("tiago_description/robots/tiago.urdf", None, "wrist_ft_tool_link"),
    # a base that is not the root: gravity is then given in the torso's frame
    "tiago_from_torso": ("tiago_description/robots/tiago.urdf", "torso_lift_link", "arm_7_link"),
    # a mimic joint on the chain (the finger tip follows the finger), torso and continuous joints
    "pr2_mimic": ("pr2_description/urdf/pr2.urdf", None, "r_gripper_l_finger_tip_link"),
    "talos_arm": ("talos_data/robots/talos_left_arm.urdf", None, "gripper_left_fingertip_1_link"),
}

G = np.array([0.0, 0.0, -9.81])


def _robot(rel):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ku.UrdfWarning)
        return ku.parse_urdf(ROBOTS / rel)


def _pin_model(pin, rel):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pin.buildModelFromUrdf(str(ROBOTS / rel))


def _pin_config(pin, model, chain, theta):
    """pinocchio's q: the chain's joint values by name, every other joint at 0 (neutral)."""
    qp = pin.neutral(model)
    for name, t in zip(chain.joint_names, theta, strict=True):
        jm = model.joints[model.getJointId(name)]
        if jm.nq == 2:  # continuous joints are (cos, sin)
            qp[jm.idx_q : jm.idx_q + 2] = [np.cos(t), np.sin(t)]
        else:
            qp[jm.idx_q] = t
    return qp


def pin_gravity(pin, model, chain, q, g_world):
    """-computeGeneralizedGravity on the chain's joints, mapped to its coordinates (A^T τ_θ)."""
    data = model.createData()
    model.gravity.linear = np.asarray(g_world, float)
    A = np.eye(chain.n_joints) if chain.coupling is None else chain.coupling
    out = []
    for theta in chain.joint_values(np.atleast_2d(q)):
        g = pin.computeGeneralizedGravity(model, data, _pin_config(pin, model, chain, theta))
        tau = -np.array([g[model.joints[model.getJointId(n)].idx_v] for n in chain.joint_names])
        out.append(tau @ A)
    return np.array(out)


def base_rotation(pin, model, chain, base):
    """World orientation of the chain's base link with the joints above it at 0."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    return data.oMf[model.getFrameId(base, pin.FrameType.BODY)].rotation.copy()


# ----------------------------------------------------------------------------- pinocchio
@needs_robots
@pytest.mark.parametrize("case", sorted(CASES))
def test_against_pinocchio_on_real_urdfs(case):
    pin = pytest.importorskip("pinocchio")
    rel, base, tip = CASES[case]
    robot = _robot(rel)
    chain = robot.chain(base, tip)
    model = _pin_model(pin, rel)
    R = base_rotation(pin, model, chain, chain.frame_names[0])
    rng = np.random.default_rng(7)
    lim = chain.coordinate_limits
    lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.pi)
    hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.pi)
    q = rng.uniform(lo, hi, size=(20, chain.dof))
    for g_world in (G, rng.normal(size=3) * 5):  # standard gravity and a tilted, stronger one
        ref = pin_gravity(pin, model, chain, q, g_world)
        tau = chain.gravity_torques(q, gravity=R.T @ g_world)
        assert np.abs(ref).max() > 1.0  # the comparison is not of zeros
        assert_close(tau, ref, atol=1e-10)
    assert_close(kinchain.gravity_torques(chain, q, gravity=R.T @ G), pin_gravity(pin, model, chain, q, G),
                 atol=1e-10)


@needs_robots
@pytest.mark.parametrize("case", ["ur5", "tiago"])
def test_payload_against_pinocchio_with_an_added_body(case):
    pin = pytest.importorskip("pinocchio")
    rel, base, tip = CASES[case]
    chain = _robot(rel).chain(base, tip)
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.0, 1.0, size=(10, chain.dof))
    mass, com = 2.5, np.array([0.03, -0.02, 0.12])
    model = _pin_model(pin, rel)
    frame = model.frames[model.getFrameId(tip, pin.FrameType.BODY)]
    model.appendBodyToJoint(frame.parentJoint, pin.Inertia(mass, com, np.zeros((3, 3))), frame.placement)
    ref = pin_gravity(pin, model, chain, q, G)
    assert_close(chain.gravity_torques(q, payload=(mass, *com)), ref, atol=1e-10)
    without = pin_gravity(pin, _pin_model(pin, rel), chain, q, G)
    assert np.abs(ref - without).max() > 1.0  # the payload is felt


def test_mimic_on_the_chain_against_pinocchio_mimic_model(tmp_path):
    pin = pytest.importorskip("pinocchio")

    def link(name, m, xyz):
        return (f'<link name="{name}"><inertial><origin xyz="{xyz}"/><mass value="{m}"/>'
                '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')

    xml = (
        '<robot name="m">' + link("a", 1.0, "0 0 0") + link("b", 2.0, "0.2 0.1 0") + link("c", 1.5, "0.1 0 0.3")
        + link("d", 0.7, "0 0.2 0.1")
        + '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.3"/>'
          '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        + '<joint name="j2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0.4 0 0" rpy="0.2 0.1 0"/>'
          '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/>'
          '<mimic joint="j1" multiplier="-1.5" offset="0.3"/></joint>'
        + '<joint name="j3" type="prismatic"><parent link="c"/><child link="d"/><origin xyz="0.2 0.1 0"/>'
          '<axis xyz="0.6 0 0.8"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint></robot>'
    )
    path = tmp_path / "mimic.urdf"
    path.write_text(xml)
    try:
        model = pin.buildModelFromUrdf(str(path), mimic=True)
    except TypeError:  # pragma: no cover - old pinocchio without mimic support
        pytest.skip("this pinocchio has no mimic joints")
    data = model.createData()
    chain = ku.load_urdf(path)
    assert chain.coordinate_names == ("j1", "j3") and model.nv == 2
    q = np.random.default_rng(2).uniform(-2, 2, size=(10, 2))
    tau = chain.gravity_torques(q)
    for qi, ti in zip(q, tau, strict=True):
        qp = np.zeros(model.nq)
        for name, v in zip(chain.coordinate_names, qi, strict=True):
            qp[model.joints[model.getJointId(name)].idx_q] = v
        g = pin.computeGeneralizedGravity(model, data, qp)
        ref = [-g[model.joints[model.getJointId(n)].idx_v] for n in chain.coordinate_names]
        assert_close(ti, ref, atol=1e-12)


@needs_robots
def test_prismatic_torso_carries_everything_above_it():
    """TIAGo's vertical torso slide: τ = -g·(total mass above it) at every configuration,
    the masses summed from the URDF's links (a route that never builds a Jacobian)."""
    robot = _robot(CASES["tiago"][0])
    chain = robot.chain(None, "wrist_ft_tool_link")
    assert chain.joint_types[0] == "prismatic"
    assert_close(chain.screws[0], [0, 0, 0, 0, 0, 1])
    below, stack = 0.0, ["torso_lift_link"]
    while stack:
        lk = stack.pop()
        inertial = robot.link(lk).inertial
        below += 0.0 if inertial is None else inertial.mass
        stack.extend(j.child for j in robot.child_joints(lk))
    q = np.random.default_rng(0).uniform(-1, 1, size=(5, chain.dof))
    assert_close(chain.gravity_torques(q)[:, 0], np.full(5, -9.81 * below), atol=1e-10)
    assert below > 15.0  # the arm, the head and the gripper (19.1 kg)


@needs_robots
def test_urdf_inertials_lump_off_chain_subtrees():
    robot = _robot(CASES["panda"][0])
    chain = robot.chain(None, "panda_hand")
    masses = {lk.name: lk.inertial.mass for lk in robot.links if lk.inertial is not None}
    hand = chain.frame_index("panda_hand")
    assert chain.inertials[hand, 0] == pytest.approx(
        masses["panda_hand"] + masses["panda_leftfinger"] + masses["panda_rightfinger"], abs=1e-12
    )
    assert chain.inertials[:, 0].sum() == pytest.approx(sum(masses.values()), abs=1e-12)
    # a kinematic URDF (no <inertial> anywhere) gives a chain without inertials
    plain = ku.parse_urdf('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
                          '<parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
                          '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>').chain()
    assert plain.inertials is None
    with pytest.raises(KinchainError, match=r"no inertials.*URDF with <inertial>"):
        plain.gravity_torques([0.0])


# ----------------------------------------------------------------------------- independent routes
def random_massive_chain(rng: np.random.Generator, n: int) -> Chain:
    rows, types = [], []
    for i in range(n):
        w = rng.normal(size=3)
        if i % 3 == 2:
            rows.append(se3.prismatic_axis(w))
            types.append("prismatic")
        else:
            rows.append(se3.screw_axis(w, rng.normal(size=3), 0.0))
            types.append("revolute")
    inertials = np.column_stack([rng.uniform(0.1, 5.0, n), rng.normal(size=(n, 3)) * 0.3])
    return Chain.from_poe(np.array(rows), sample_transforms(rng), joint_types=types,
                          inertials=inertials, name=f"massive{n}")


def potential_gradient(chain, q, g, payload=None, h=1e-6):
    """τ = ∂/∂q Σ m g·c(q) (minus the gradient of the potential energy -Σ m g·c), by central
    differences of the centres from `Chain.fk_all`."""

    def work(qq):
        T = chain.fk_all(qq)
        c = np.einsum("...fij,fj->...fi", T[..., :3, :3], chain.inertials[:, 1:]) + T[..., :3, 3]
        w = (chain.inertials[:, 0] * (c @ g)).sum(-1)
        if payload is not None:
            m, cb = payload[0], np.asarray(payload[1:])
            w = w + m * ((T[..., -1, :3, :3] @ cb + T[..., -1, :3, 3]) @ g)
        return w

    E = np.eye(chain.dof) * h
    return np.stack([(work(q + E[j]) - work(q - E[j])) / (2 * h) for j in range(chain.dof)], axis=-1)


@given(seeds)
def test_equals_the_gradient_of_the_potential_energy(seed):
    rng = np.random.default_rng(seed)
    chain = random_massive_chain(rng, int(rng.integers(1, 8)))
    q = rng.uniform(-np.pi, np.pi, size=(4, chain.dof))
    g = rng.normal(size=3) * 5
    payload = (rng.uniform(0, 3), *rng.normal(size=3) * 0.2)
    tau = chain.gravity_torques(q, gravity=g, payload=payload)
    assert_close(tau, potential_gradient(chain, q, g, payload), atol=1e-6 * max(1.0, np.abs(tau).max()))


def test_planar_arm_by_hand():
    """A 2R arm turning about y (x towards -z for θ > 0), links L1 = 0.7, L2 = 0.4 with their
    masses at mid-length, a payload m at (cx, 0, cz) in the tool frame; gravity -z. From
    V = m g z: τ2 = g [m2 L2/2 + m (L2 + cx)] cos φ + g m cz sin φ (φ = θ1 + θ2) and
    τ1 = τ2 + g (m1 L1/2 + (m2 + m) L1) cos θ1."""
    L1, L2, m1, m2, m, cx, cz, g = 0.7, 0.4, 3.0, 2.0, 1.5, 0.05, 0.1, 9.81
    S = [[0, 1, 0, 0, 0, 0], [0, 1, 0, 0, 0, L1]]  # v = -ω × p with p = (L1, 0, 0)
    M = np.eye(4)
    M[0, 3] = L1 + L2
    links = np.tile(np.eye(4), (2, 1, 1))
    links[1, 0, 3] = L1
    arm = Chain.from_poe(S, M, link_homes=links, inertials=[[m1, L1 / 2, 0, 0], [m2, L2 / 2, 0, 0]])
    th = np.random.default_rng(1).uniform(-np.pi, np.pi, size=(10, 2))
    phi = th.sum(-1)
    t2 = g * (m2 * L2 / 2 + m * (L2 + cx)) * np.cos(phi) + g * m * cz * np.sin(phi)
    t1 = t2 + g * (m1 * L1 / 2 + (m2 + m) * L1) * np.cos(th[:, 0])
    assert_close(arm.gravity_torques(th, payload=(m, cx, 0.0, cz)), np.column_stack([t1, t2]), atol=1e-12)
    # a mass at the tool origin only: the number form
    t2m = g * (m2 * L2 / 2 + m * L2) * np.cos(phi)
    t1m = t2m + g * (m1 * L1 / 2 + (m2 + m) * L1) * np.cos(th[:, 0])
    assert_close(arm.gravity_torques(th, payload=m), np.column_stack([t1m, t2m]), atol=1e-12)
    # gravity along +x instead (the arm lying on its side): g·p with p_x = L cos φ ...
    tx = arm.gravity_torques(th, gravity=(g, 0, 0))
    t2x = -g * m2 * L2 / 2 * np.sin(phi)
    assert_close(tx[:, 1], t2x, atol=1e-12)


def test_vertical_slide_by_hand():
    """A slide along z carrying 4 kg and a revolute joint about z: τ_slide = -4 g whatever q."""
    chain = Chain.from_poe([[0, 0, 0, 0, 0, 1], [0, 0, 1, 0, 0, 0]], np.eye(4),
                           inertials=[[1.0, 0.3, 0, 0], [3.0, 0.1, 0.2, 0.3]])
    q = np.random.default_rng(0).uniform(-1, 1, size=(6, 2))
    assert_close(chain.gravity_torques(q), np.column_stack([np.full(6, -4 * 9.81), np.zeros(6)]), atol=1e-12)
    assert_close(chain.gravity_torques(q, payload=2.0)[:, 0], np.full(6, -6 * 9.81), atol=1e-12)


# ----------------------------------------------------------------------------- invariances
@given(seeds)
def test_base_tool_and_subchain_keep_the_torques(seed):
    rng = np.random.default_rng(seed)
    chain = random_massive_chain(rng, int(rng.integers(2, 7)))
    q = rng.uniform(-np.pi, np.pi, size=(3, chain.dof))
    g = rng.normal(size=3)
    tau = chain.gravity_torques(q, gravity=g)
    T = sample_transforms(rng)
    # mounted on a base: the same gravity, expressed in the new base frame
    assert_close(chain.with_base(T).gravity_torques(q, gravity=T[:3, :3] @ g), tau, atol=1e-10)
    # a tool frame carries no mass; a payload at its origin is a payload at T_nb's origin
    assert_close(chain.with_tool(T).gravity_torques(q, gravity=g, payload=1.5),
                 chain.gravity_torques(q, gravity=g, payload=(1.5, *T[:3, 3])), atol=1e-10)
    # cut after joint k: the links beyond are lumped at their home pose, so the torques of
    # the first k joints equal the full chain's with the later joints at 0
    k = int(rng.integers(1, chain.dof))
    sub = chain.subchain(tip=f"link{k}")
    q0 = q.copy()
    q0[:, k:] = 0.0
    assert_close(sub.gravity_torques(q[:, :k], gravity=g), chain.gravity_torques(q0, gravity=g)[:, :k], atol=1e-10)


def test_gravity_is_linear_and_zero_without_it():
    chain = random_massive_chain(np.random.default_rng(5), 6)
    q = np.random.default_rng(6).uniform(-2, 2, size=(4, 6))
    a, b = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.1, -4.0])
    assert_close(chain.gravity_torques(q, gravity=a + 2 * b),
                 chain.gravity_torques(q, gravity=a) + 2 * chain.gravity_torques(q, gravity=b), atol=1e-11)
    assert_close(chain.gravity_torques(q, gravity=(0, 0, 0), payload=3.0), np.zeros((4, 6)), atol=0)


# ----------------------------------------------------------------------------- batching, dtypes, backends
@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
def test_batched_equals_looped(shape):
    rng = np.random.default_rng(9)
    chain = random_massive_chain(rng, 5)
    q = rng.uniform(-np.pi, np.pi, size=(*shape, 5))
    rows = np.concatenate([rng.uniform(0, 2, size=(*shape, 1)), rng.normal(size=(*shape, 3))], -1)
    per_row_mass = rng.uniform(0, 2, size=shape)
    got = chain.gravity_torques(q, payload=rows)
    got_m = chain.gravity_torques(q, payload=per_row_mass)
    assert got.shape == got_m.shape == (*shape, 5)
    for idx in np.ndindex(*shape):
        assert_close(got[idx], chain.gravity_torques(q[idx], payload=rows[idx]), atol=1e-13)
        assert_close(got_m[idx], chain.gravity_torques(q[idx], payload=float(per_row_mass[idx])), atol=1e-13)
    # one payload row for the whole batch broadcasts
    assert_close(chain.gravity_torques(q, payload=rows[(0,) * len(shape)]),
                 chain.gravity_torques(q, payload=np.broadcast_to(rows[(0,) * len(shape)], (*shape, 4))), atol=0)


def test_backends_and_float32_agree():
    chain = random_massive_chain(np.random.default_rng(4), 7)
    q = np.random.default_rng(5).uniform(-3, 3, size=(300, 7))
    ref = chain.gravity_torques(q)
    old = kinchain.get_backend()
    try:
        kinchain.set_backend("numpy")
        numpy_path = random_massive_chain(np.random.default_rng(4), 7).gravity_torques(q)
    finally:
        kinchain.set_backend(old)
    assert_close(numpy_path, ref, atol=1e-11)
    t32 = chain.gravity_torques(q.astype(np.float32))
    assert t32.dtype == np.float32
    assert_close(t32, ref, atol=1e-3)


def test_no_joints_gives_an_empty_vector():
    chain = Chain(screws=np.zeros((0, 6)), frame_homes=np.eye(4)[None], frame_joints=(0,), frame_names=("t",),
                  joint_names=(), joint_types=(), inertials=[[1.0, 0, 0, 0]])
    assert chain.gravity_torques(np.zeros((3, 0))).shape == (3, 0)


# ----------------------------------------------------------------------------- descriptions
POE = """kind = "poe"
name = "two"
length_unit = "mm"
M = [[1, 0, 0, 1000], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
[[joints]]
screw = [0, 1, 0, 0, 0, 0]
mass = 2.0
com = [500, 0, 0]
[[joints]]
axis = [0, 1, 0]
point = [1000, 0, 0]
"""


def test_poe_description_carries_mass_and_com(tmp_path):
    chain = kinchain.description.loads_description(POE)
    assert_close(chain.inertials[1:3], [[2.0, 0.5, 0, 0], [0, 0, 0, 0]], atol=0)
    assert_close(chain.gravity_torques([0.0, 0.0]), [9.81, 0.0], atol=1e-12)  # 2 kg at 0.5 m
    for name in ("a.toml", "a.yaml"):
        kinchain.save_description(chain, tmp_path / name)
        back = kinchain.load_description(tmp_path / name)
        assert np.array_equal(back.inertials, chain.inertials)
    mm = kinchain.description.dumps_description(chain, length_unit="mm")
    assert "com = [500.0, 0.0, 0.0]" in mm
    assert np.array_equal(kinchain.description.loads_description(mm).inertials, chain.inertials)


def test_saving_folds_a_tool_mass_into_the_last_link(tmp_path):
    chain = kinchain.description.loads_description(POE)
    rows = np.array(chain.inertials)
    rows[-1] = [1.0, 0.0, 0.0, 0.2]  # on the tool frame, which moves with joint 2
    heavy = chain._replace(inertials=rows)
    kinchain.save_description(heavy, tmp_path / "h.toml")
    back = kinchain.load_description(tmp_path / "h.toml")
    q = np.random.default_rng(0).uniform(-2, 2, size=(5, 2))
    assert_close(back.gravity_torques(q), heavy.gravity_torques(q), atol=1e-12)


@pytest.mark.parametrize("old, new, match", [
    ("mass = 2.0\n", "", r"joint1.*com.*needs the link's 'mass'"),
    ("mass = 2.0", "mass = -1.0", r"mass.*expected a mass >= 0"),
    ("com = [500, 0, 0]", "com = [500, 0]", r"com"),
])
def test_description_mass_errors(old, new, match):
    with pytest.raises(KinchainError, match=match):
        kinchain.description.loads_description(POE.replace(old, new))


# ----------------------------------------------------------------------------- errors
def test_without_inertials_the_error_says_how_to_give_them():
    for chain in (kinchain.load("ur5"), kinchain.load("puma560")):  # built-in PoE and DH robots
        with pytest.raises(KinchainError, match=r"has no inertials.*URDF.*MJCF.*mass.*com.*inertials="):
            chain.gravity_torques(np.zeros(chain.dof))


@pytest.mark.parametrize("kwargs, match", [
    ({"gravity": (0, 0)}, r"`gravity` with shape \(3,\)"),
    ({"gravity": (0, 0, np.nan)}, r"`gravity` to be finite"),
    ({"gravity": np.zeros((2, 3))}, r"`gravity` with shape \(3,\)"),
    ({"payload": (1.0, 0.0)}, r"`payload` as a mass.*shape \(4,\)"),
    ({"payload": -1.0}, r"non-negative payload mass"),
    ({"payload": (1.0, 0, np.inf, 0)}, r"`payload` to be finite"),
    ({"payload": np.ones((3, 4))}, r"`payload` rows .* broadcast with q's batch shape \(4,\)"),
    ({"payload": "heavy"}, r"payload"),
])
def test_bad_arguments(kwargs, match):
    chain = random_massive_chain(np.random.default_rng(0), 3)
    with pytest.raises(KinchainError, match=match):
        chain.gravity_torques(np.zeros((4, 3)), **kwargs)


def test_bad_q_and_tensors():
    chain = random_massive_chain(np.random.default_rng(0), 3)
    with pytest.raises(KinchainError, match=r"`q` with shape \(\.\.\., 3\)"):
        chain.gravity_torques(np.zeros(4))
    torch = pytest.importorskip("torch")
    with pytest.raises(KinchainError, match="numpy arrays"):
        chain.gravity_torques(torch.zeros(3))


@pytest.mark.parametrize("rows, match", [
    (np.zeros((3, 4)), r"`inertials` with shape \(5, 4\)"),
    ([[0, 0, 0, 0], [-1, 0, 0, 0], [0] * 4, [0] * 4, [0] * 4], r"non-negative masses .* row 1"),
    ([[0, 0, 0, 0], [1, np.nan, 0, 0], [0] * 4, [0] * 4, [0] * 4], r"rows of finite .* row 1"),
    ([[0, 0, 0, 0], [1, np.inf, 0, 0], [0] * 4, [0] * 4, [0] * 4], r"rows of finite .* row 1"),
])
def test_chain_checks_its_inertials(rows, match):
    base = kinchain.load("planar3r")
    with pytest.raises(KinchainError, match=match):
        base._replace(inertials=rows)


def test_unknown_masses_are_refused_by_name():
    base = random_massive_chain(np.random.default_rng(0), 3)
    rows = np.array(base.inertials)
    rows[2] = np.nan
    chain = base._replace(inertials=rows)  # all-NaN rows: unknown, accepted
    with pytest.raises(KinchainError, match=r"mass of frames \['link2'\] is not known"):
        chain.gravity_torques(np.zeros(3))
    rows0 = np.array(base.inertials)
    rows0[0] = np.nan  # the base frame moves with no joint: its mass does not matter
    assert_close(base._replace(inertials=rows0).gravity_torques([0.1, 0.2, 0.3]),
                 base.gravity_torques([0.1, 0.2, 0.3]), atol=0)


def test_masses_past_the_largest_float_are_unknown_not_an_error():
    def link(name):
        return (f'<link name="{name}"><inertial><mass value="1e308"/>'
                '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>')

    xml = ('<robot name="huge">' + link("a") + link("b") + link("c")
           + '<joint name="j" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>'
           + '<joint name="f" type="fixed"><parent link="b"/><child link="c"/></joint></robot>')
    chain = ku.parse_urdf(xml).chain(tip="b")  # b and c together overflow
    assert np.isnan(chain.inertials[1]).all()
    with pytest.raises(KinchainError, match=r"mass of frames \['b'\] is not known"):
        chain.gravity_torques([0.0])
