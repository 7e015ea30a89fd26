"""Jacobians at any frame (space, body, world-aligned), the kinematic Hessian, J̇ and analytic
Jacobians: against finite differences, against each other, batched against looped, against
pinocchio on example-robot-data URDFs, and the old `jacobian(frame="space"|"body")` spelling."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kinchain
from kc_helpers import BATCH_SHAPES, example_robots_dir
from kinchain import coords, se3

H_FD = 1e-6
KINDS = ("space", "body", "world")


def _chains():
    ur5 = kinchain.load("ur5")
    mixed = kinchain.Chain.from_poe(  # revolute, prismatic, helical-free RPR with an offset tool
        [[0, 0, 1, 0, 0, 0], [0, 0, 0, 0.6, 0, 0.8], [1, 0, 0, 0, 0.3, -0.2]],
        se3.exp([0.1, -0.2, 0.3, 0.4, 0.5, 0.6]),
    )
    return {"ur5": ur5, "panda": kinchain.load("panda"), "mixed": mixed}


CHAINS = _chains()


def _q(chain, shape, seed=0):
    return np.random.default_rng(seed).uniform(-2, 2, (*shape, chain.dof))


def _fd(f, q, dof):
    cols = [(f(q + H_FD * e) - f(q - H_FD * e)) / (2 * H_FD) for e in np.eye(dof)]
    return np.stack(cols, axis=-1)


def _twist_fd(chain, q, frame):
    """Finite-difference twists of the frame: space, body and world-aligned (..., 6, dof)."""
    T = chain.fk(q, frame=frame)
    dT = _fd(lambda x: chain.fk(x, frame=frame), q, chain.dof)  # (..., 4, 4, dof)
    dT = np.moveaxis(dT, -1, -3)  # (..., dof, 4, 4)
    Ti = se3.inv(T)[..., None, :, :]
    Vs = se3.vee(dT @ Ti)  # [Ṫ T⁻¹]
    Vb = se3.vee(Ti @ dT)
    w = se3.vee(dT @ Ti)[..., :3]
    Vw = np.concatenate([w, dT[..., :3, 3]], axis=-1)
    return {k: np.swapaxes(v, -1, -2) for k, v in (("space", Vs), ("body", Vb), ("world", Vw))}


@pytest.mark.parametrize("name", sorted(CHAINS))
@pytest.mark.parametrize("frame", [None, 2, -2])
def test_frame_jacobians_against_finite_differences(name, frame):
    chain = CHAINS[name]
    q = _q(chain, (4,))
    fd = _twist_fd(chain, q, frame)
    for kind in KINDS:
        J = chain.jacobian(q, frame, kind=kind)
        np.testing.assert_allclose(J, fd[kind], atol=1e-8, err_msg=kind)
        np.testing.assert_allclose(J, chain.jacobian(q, frame, kind=kind, backend="numpy"), atol=1e-13)
    m = chain.frame_joints[chain.frame_index(-1 if frame is None else frame)]
    assert np.all(chain.jacobian(q, frame)[..., m:] == 0)  # joints after the frame do not move it


def test_frame_jacobian_by_name_equals_subchain_and_mimic():
    panda = CHAINS["panda"]
    q = _q(panda, (3,))
    name = panda.frame_names[4]
    sub = panda.subchain(tip=name)
    m = panda.frame_joints[4]
    np.testing.assert_allclose(panda.jacobian(q, name)[..., :m], sub.jacobian(q[..., :m]), atol=1e-14)
    np.testing.assert_allclose(panda.jacobian(q, name, kind="body")[..., :m],
                               sub.jacobian(q[..., :m], kind="body"), atol=1e-13)
    # a coupled chain: J_q = J_θ A at every frame, every kind
    ur5 = CHAINS["ur5"]
    A = np.zeros((6, 4))
    A[[0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    A[4, 1], A[5, 2] = -0.5, 2.0
    mimic = ur5._replace(coupling=A, coupling_offset=np.array([0, 0, 0, 0, 0.1, -0.2]))
    qm = _q(mimic, (5,))
    theta = mimic.joint_values(qm)
    for kind in KINDS:
        for frame in (None, 3):
            np.testing.assert_allclose(mimic.jacobian(qm, frame, kind=kind),
                                       ur5.jacobian(theta, frame, kind=kind) @ A, atol=1e-13)
            H = mimic.hessian(qm, frame, kind=kind)
            np.testing.assert_allclose(H, _fd(lambda x, f=frame, k=kind: mimic.jacobian(x, f, kind=k), qm, 4),
                                       atol=1e-8)
            qd = _q(mimic, (5,), seed=3)
            np.testing.assert_allclose(mimic.jacobian_dot(qm, qd, frame, kind=kind),
                                       np.einsum("...aij,...j->...ai", H, qd), atol=1e-12)


@pytest.mark.parametrize("name", sorted(CHAINS))
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_compiled_hessian_and_jdot_equal_the_numpy_reference(name, kind, shape):
    chain = CHAINS[name]
    q, qd = _q(chain, shape, seed=11), _q(chain, shape, seed=12)
    for frame in (None, 1, 3):
        np.testing.assert_allclose(chain.hessian(q, frame, kind=kind),
                                   chain.hessian(q, frame, kind=kind, backend="numpy"), atol=1e-14, rtol=0)
        np.testing.assert_allclose(chain.jacobian_dot(q, qd, frame, kind=kind),
                                   chain.jacobian_dot(q, qd, frame, kind=kind, backend="numpy"), atol=1e-14, rtol=0)


@pytest.mark.parametrize("name", sorted(CHAINS))
@pytest.mark.parametrize("kind", KINDS)
def test_hessian_and_jdot_against_finite_differences(name, kind):
    chain = CHAINS[name]
    q = _q(chain, (3,), seed=1)
    qd = _q(chain, (3,), seed=2)
    for frame in (None, 3):
        H = chain.hessian(q, frame, kind=kind)
        assert H.shape == (3, 6, chain.dof, chain.dof)
        fd = _fd(lambda x, f=frame: chain.jacobian(x, f, kind=kind), q, chain.dof)
        np.testing.assert_allclose(H, fd, atol=1e-8)
        D = chain.jacobian_dot(q, qd, frame, kind=kind)
        np.testing.assert_allclose(D, np.einsum("...aij,...j->...ai", H, qd), atol=1e-12)
        # J̇ is the derivative along the path q + t q̇
        Dfd = (chain.jacobian(q + H_FD * qd, frame, kind=kind) - chain.jacobian(q - H_FD * qd, frame, kind=kind))
        np.testing.assert_allclose(D, Dfd / (2 * H_FD), atol=1e-8)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_derivatives_batched_equal_looped(shape):
    chain = CHAINS["mixed"]
    q = _q(chain, shape, seed=4)
    qd = _q(chain, shape, seed=5)
    for kind in KINDS:
        J, H = chain.jacobian(q, 1, kind=kind), chain.hessian(q, 1, kind=kind)
        D = chain.jacobian_dot(q, qd, 1, kind=kind)
        Ja = chain.analytic_jacobian(q, "rpy", frame=1)
        assert J.shape == (*shape, 6, 3) and H.shape == (*shape, 6, 3, 3) and D.shape == J.shape
        assert Ja.shape == (*shape, 6, 3)
        for idx in np.ndindex(*shape):
            np.testing.assert_allclose(H[idx], chain.hessian(q[idx], 1, kind=kind), atol=1e-15)
            np.testing.assert_allclose(D[idx], chain.jacobian_dot(q[idx], qd[idx], 1, kind=kind), atol=1e-15)
            np.testing.assert_allclose(J[idx], chain.jacobian(q[idx], 1, kind=kind), atol=1e-15)


REPS = [("quat", None), ("quat_xyzw", None), ("rotvec", None), ("rpy", None),
        *[("euler", s) for s in coords.EULER_SEQUENCES]]


@pytest.mark.parametrize("rep, seq", REPS, ids=lambda x: str(x))
def test_analytic_jacobian_against_finite_differences(rep, seq):
    chain = CHAINS["panda"]
    q = _q(chain, (5,), seed=6)
    Ja, singular = chain.analytic_jacobian(q, rep, seq=seq, return_singular=True)
    assert not singular.any()
    x = lambda qq: coords.coords_from_pose(chain.fk(qq), rep, seq=seq)  # noqa: E731
    np.testing.assert_allclose(Ja, _fd(x, q, chain.dof), atol=2e-7)


def test_analytic_jacobian_flags_singularities():
    # a wrist whose pitch joint reaches ±π/2: rpy at gimbal lock
    chain = kinchain.Chain.from_poe([[0, 0, 1, 0, 0, 0], [0, 1, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0]], np.eye(4))
    q = np.array([[0.3, 0.2, 0.1], [0.3, np.pi / 2, 0.1]])
    Ja, singular = chain.analytic_jacobian(q, "rpy", return_singular=True)
    assert singular.tolist() == [False, True]
    assert np.all(np.isnan(Ja[1, :3])) and np.all(np.isfinite(Ja[1, 3:])) and np.all(np.isfinite(Ja[0]))
    with pytest.warns(coords.GimbalLockWarning, match="gimbal lock"):
        chain.analytic_jacobian(q, "euler", seq="ZYX")
    # rotvec: the chart wraps at θ = π; quaternions have no singular configuration
    turn = kinchain.Chain.from_poe([[0, 0, 1, 0, 0, 0]], np.eye(4))
    assert turn.analytic_jacobian([np.pi], "rotvec", return_singular=True)[1]
    assert not turn.analytic_jacobian([np.pi], "quat", return_singular=True)[1]
    with pytest.raises(kinchain.KinchainError, match="`seq`"):
        turn.analytic_jacobian([0.0], "euler")


def test_old_jacobian_spelling_warns_and_still_works():
    ur5 = CHAINS["ur5"]
    q = _q(ur5, (2,))
    for old in ("space", "body"):
        with pytest.warns(FutureWarning, match=f"kind='{old}'"):
            J = ur5.jacobian(q, old)
        np.testing.assert_array_equal(J, ur5.jacobian(q, kind=old))
        with pytest.warns(FutureWarning):
            np.testing.assert_array_equal(ur5.jacobian(q, frame=old), J)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ur5.jacobian(q, kind="body")
        ur5.jacobian(q, "tool", kind="world")
    with pytest.raises(kinchain.KinchainError, match="`kind`"):
        ur5.jacobian(q, kind="local")
    with pytest.raises(kinchain.KinchainError, match="unknown frame"):
        ur5.jacobian(q, "nowhere")


def test_space_hessian_is_zero_for_a_single_joint_and_at_columns_after_the_frame():
    chain = CHAINS["ur5"]
    q = _q(chain, ())
    H = chain.hessian(q, 2)  # frame moved by 2 joints
    m = chain.frame_joints[2]
    assert np.all(H[:, m:, :] == 0) and np.all(H[:, :, m:] == 0)
    H1 = kinchain.Chain.from_poe([[0, 0, 1, 0, 0, 0]], np.eye(4)).hessian([0.4], kind="world")
    np.testing.assert_array_equal(H1, np.zeros((6, 1, 1)))


# ----------------------------------------------------------------------------- pinocchio
ROBOTS = example_robots_dir()
PIN_ARMS = {
    "panda_description/urdf/panda.urdf": ("panda_link0", "panda_link8"),
    "ur_description/urdf/ur5_robot.urdf": ("base_link", "ee_link"),
    "ur_description/urdf/ur10_robot.urdf": ("base_link", "ee_link"),
    "kinova_description/robots/kinova.urdf": (None, "j2s6s200_end_effector"),
    "xarm_description/urdf/xarm7.urdf": (None, None),
    "z1_description/urdf/z1.urdf": (None, None),
    "talos_data/robots/talos_left_arm.urdf": (None, "gripper_left_fingertip_1_link"),
}


def _pin_hessian(H, nv):
    """pinocchio's (6, nv, nv) kinematic Hessian as ``H[a, i, j] = ∂J_i/∂q_j``. Its Python
    binding exposes the Eigen tensor's column-major buffer with a C-order shape; the test below
    checks this reading against finite differences of pinocchio's own Jacobian."""
    return np.asarray(H).reshape(-1).reshape(nv, nv, 6).transpose(2, 1, 0)


@pytest.mark.skipif(ROBOTS is None, reason="example-robot-data is not installed")
@pytest.mark.parametrize("rel", sorted(PIN_ARMS))
def test_hessian_and_jdot_against_pinocchio(rel):
    pin = pytest.importorskip("pinocchio")
    path = ROBOTS / rel
    base, tip = PIN_ARMS[rel]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chain = kinchain.load(path, base=base, tip=tip)
        model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    rng = np.random.default_rng(8)
    root_joint = model.frames[model.getFrameId(chain.frame_names[0], pin.FrameType.BODY)].parentJoint
    assert root_joint == 0  # the chain starts at pinocchio's world: WORLD is kinchain's space frame
    jm = [model.joints[model.getJointId(n)] for n in chain.joint_names]
    rfs = {"space": pin.WORLD, "body": pin.LOCAL, "world": pin.LOCAL_WORLD_ALIGNED}

    def pin_order(M):  # pinocchio rows [v; ω] and its column order -> kinchain's
        M = np.concatenate([M[3:], M[:3]])
        return M[:, [j.idx_v for j in jm]]

    for _ in range(3):
        q = rng.uniform(-2, 2, chain.dof)
        qd = rng.normal(size=chain.dof)
        qp, vp = pin.neutral(model), np.zeros(model.nv)
        for j, t, v in zip(jm, q, qd, strict=True):
            if j.nq == 2:  # pinocchio's continuous joints are (cos, sin)
                qp[j.idx_q : j.idx_q + 2] = [np.cos(t), np.sin(t)]
            else:
                qp[j.idx_q] = t
            vp[j.idx_v] = v
        pin.computeJointJacobians(model, data, qp)
        pin.computeJointKinematicHessians(model, data, qp)
        pin.computeJointJacobiansTimeVariation(model, data, qp, vp)
        pin.updateFramePlacements(model, data)
        for f in range(1, len(chain.frame_names)):
            name = chain.frame_names[f]
            fid = model.getFrameId(name, pin.FrameType.BODY)
            for kind, rf in rfs.items():
                D = pin_order(pin.getFrameJacobianTimeVariation(model, data, fid, rf))
                np.testing.assert_allclose(chain.jacobian_dot(q, qd, name, kind=kind), D, atol=1e-12)
                J = pin_order(pin.getFrameJacobian(model, data, fid, rf))
                np.testing.assert_allclose(chain.jacobian(q, name, kind=kind), J, atol=1e-12)
        # joint Hessians, at the frame of the last joint (its child link)
        jid = model.getJointId(chain.joint_names[-1])
        frame = model.names[jid]
        link = next(fr.name for fr in model.frames if fr.parentJoint == jid and fr.type == pin.FrameType.BODY)
        assert frame == chain.joint_names[-1]
        idx = [j.idx_v for j in jm]
        for kind, rf in rfs.items():
            Hp = _pin_hessian(pin.getJointKinematicHessian(model, data, jid, rf), model.nv)
            Hp = np.concatenate([Hp[3:], Hp[:3]])[:, idx][:, :, idx]
            np.testing.assert_allclose(chain.hessian(q, link, kind=kind), Hp, atol=1e-12)
        # the layout reading of `_pin_hessian`, against pinocchio's own Jacobian (last: it
        # overwrites `data`)
        Hp = _pin_hessian(pin.getJointKinematicHessian(model, data, jid, pin.WORLD), model.nv)

        def jac(x, jid=jid):
            pin.computeJointJacobians(model, data, x)
            return pin.getJointJacobian(model, data, jid, pin.WORLD)

        fd = np.stack([(jac(pin.integrate(model, qp, H_FD * e)) - jac(pin.integrate(model, qp, -H_FD * e)))
                       / (2 * H_FD) for e in np.eye(model.nv)], -1)
        np.testing.assert_allclose(Hp, fd, atol=1e-7)


def test_float32_and_broadcast_qdot():
    chain = CHAINS["ur5"]
    q = _q(chain, (4,)).astype(np.float32)
    for f in (lambda: chain.hessian(q, kind="world"), lambda: chain.jacobian_dot(q, np.ones(6, np.float32)),
              lambda: chain.analytic_jacobian(q, "quat"), lambda: chain.jacobian(q, 3, kind="world")):
        assert f().dtype == np.float32
    q64 = _q(chain, ())
    qd = _q(chain, (2, 3), seed=1)
    D = chain.jacobian_dot(q64, qd)
    assert D.shape == (2, 3, 6, 6)
    np.testing.assert_allclose(D[1, 2], chain.jacobian_dot(q64, qd[1, 2]), atol=1e-15)
    with pytest.raises(kinchain.KinchainError, match="`qdot`"):
        chain.jacobian_dot(_q(chain, (2,)), _q(chain, (3,)))
    with pytest.raises(kinchain.KinchainError, match="`qdot` with shape"):
        chain.jacobian_dot(q64, np.zeros(5))
