"""The calibration model (modified DH + Hayati β) and the analytic calibration matrix Φ."""

from __future__ import annotations

import numpy as np
import pytest
from calib_robots import generic_6r, panda_tool, ur_like

import kinchain.robots
from kinchain import KinchainError
from kinchain.calibration import KinematicModel, as_model, calibration_matrix, pose_error
from kinchain.calibration.regressor import right_jacobian_inv
from kinchain.lie import so3


@pytest.mark.parametrize("make", [generic_6r, ur_like, kinchain.robots.panda, kinchain.robots.rrrp])
def test_model_with_zero_beta_is_the_dh_table(make):
    robot = make()
    model = KinematicModel.from_dh(robot)
    q = np.random.default_rng(1).uniform(-2, 2, (20, robot.dof))
    np.testing.assert_allclose(model.fk(q), robot.fk(q), atol=1e-14)
    assert np.abs(model.to_dhrobot().fk(q) - robot.fk(q)).max() < 1e-14


def test_hayati_rows_are_the_parallel_axes():
    assert KinematicModel.from_dh(ur_like()).hayati_rows == [3, 4]
    assert KinematicModel.from_dh(generic_6r()).hayati_rows == []
    assert KinematicModel.from_dh(kinchain.robots.rrrp()).hayati_rows == [3]
    assert KinematicModel.from_dh(ur_like(), hayati=False).hayati_rows == []


@pytest.mark.parametrize("hayati", ["auto", True, False, [True] * 6])
def test_bad_hayati_threshold_is_refused_however_rows_are_chosen(hayati):
    # the threshold also picks the rows whose d is held (hayati_d_rows), so it is never ignored
    for bad in (-0.1, np.pi / 2, float("nan")):
        with pytest.raises(KinchainError, match="threshold"):
            KinematicModel.from_dh(ur_like(), hayati=hayati, threshold=bad)
    m = KinematicModel.from_dh(ur_like(), hayati=hayati, threshold=np.radians(5.0))
    assert m.parallel_threshold == np.radians(5.0)


def test_beta_rotates_about_y_before_d():
    # Row with only beta and d: the frame origin moves to d (sin β, 0, cos β).
    m = KinematicModel(
        a=[0.0],
        alpha=[0.0],
        beta=[0.3],
        d=[2.0],
        theta=[0.0],
        hayati=(True,),
        joint_types=("revolute",),
        joint_names=("j",),
    )
    T = m.fk([0.0])
    np.testing.assert_allclose(T[:3, 3], [2 * np.sin(0.3), 0, 2 * np.cos(0.3)], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], so3.exp([0, 0.3, 0]), atol=1e-15)


def test_to_chain_is_exact_with_beta():
    m = KinematicModel.from_dh(ur_like())
    m = m.updated(np.random.default_rng(2).normal(0, 0.01, len(m.param_names())))
    assert not m.is_plain_dh
    q = np.random.default_rng(3).uniform(-3, 3, (30, 6))
    np.testing.assert_allclose(m.to_chain().fk(q), m.fk(q), atol=1e-13)
    with pytest.raises(KinchainError, match="Hayati beta"):
        m.to_dhrobot()


def test_updated_composes_base_and_tool_on_se3():
    m = KinematicModel.from_dh(generic_6r())
    d = np.zeros(len(m.param_names()))
    d[3] = 0.01  # base.x
    m2 = m.updated(d)
    np.testing.assert_allclose(
        m2.base,
        m.base @ np.array([[1, 0, 0, 0.01], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]),
        atol=1e-15,
    )


def test_as_model_refuses_other_things():
    with pytest.raises(KinchainError, match="expected `robot`"):
        as_model(3.0)


def _fd_check(model, q, r, T_meas):
    Tm = model.fk(q)
    e0 = pose_error(T_meas, T_meas[:, :3, 3], Tm, r)
    Phi, _ = calibration_matrix(model, q, r=r, rot_err=e0[:, :3] if r == 6 else None)
    N = len(model.param_names())
    h = 1e-6
    worst = 0.0
    for j in range(N):
        dz = np.zeros(N)
        dz[j] = h
        ep = pose_error(T_meas, T_meas[:, :3, 3], model.updated(dz).fk(q), r)
        em = pose_error(T_meas, T_meas[:, :3, 3], model.updated(-dz).fk(q), r)
        fd = -(ep - em) / (2 * h)
        worst = max(worst, float(np.abs(fd - Phi[:, :, j]).max()))
    return worst


@pytest.mark.parametrize("make", [ur_like, panda_tool, kinchain.robots.rrrp, generic_6r])
@pytest.mark.parametrize("r", [6, 3])
def test_phi_matches_finite_differences(make, r):
    rng = np.random.default_rng(4)
    model = KinematicModel.from_dh(make())
    # Linearise away from both the nominal and the measurements (β ≠ 0, large rotation errors).
    model = model.updated(rng.normal(0, 0.02, len(model.param_names())))
    q = rng.uniform(-2, 2, (15, model.dof))
    T_meas = model.updated(rng.normal(0, 0.2, len(model.param_names()))).fk(q)
    assert _fd_check(model, q, r, T_meas) < 1e-7


def test_phi_without_rotation_error_is_the_adjoint_twist():
    # The angular rows of Φ for theta_i are the space screw of joint i (a unit twist's ω),
    # and the position rows the velocity of the tool point: the space Jacobian's columns.
    model = KinematicModel.from_dh(generic_6r())
    q = np.random.default_rng(5).uniform(-2, 2, (4, 6))
    Phi, Tb = calibration_matrix(model, q, r=6)
    chain = generic_6r().to_chain()
    names = model.param_names()
    cols = [names.index(f"theta{i + 1}") for i in range(6)]
    for k in range(4):
        Js = chain.jacobian(q[k], kind="space")
        w, v = Js[:3], Js[3:]
        vel = v + np.cross(w.T, Tb[k, :3, 3]).T
        np.testing.assert_allclose(Phi[k, :3, cols], w.T, atol=1e-12)
        np.testing.assert_allclose(Phi[k, 3:, cols], vel.T, atol=1e-12)


def test_right_jacobian_inverse():
    rng = np.random.default_rng(6)
    phi = rng.normal(0, 1, (10, 3))
    phi *= rng.uniform(0.0, 3.0, (10, 1)) / np.linalg.norm(phi, axis=1, keepdims=True)  # |φ| < π
    delta = rng.normal(0, 1e-7, (10, 3))
    lhs = so3.log(so3.exp(phi) @ so3.exp(delta))
    rhs = phi + (right_jacobian_inv(phi) @ delta[..., None])[..., 0]
    assert np.abs(lhs - rhs).max() < 1e-12


def test_standard_dh_is_converted_exactly():
    from kinchain.kinematics.derive import standard_to_modified

    puma = kinchain.robots.puma560()
    mod = standard_to_modified(puma)
    assert mod.convention == "modified"
    q = np.random.default_rng(7).uniform(-2, 2, (25, 6))
    np.testing.assert_allclose(mod.fk(q), puma.fk(q), atol=1e-14)
    m = as_model(puma)
    np.testing.assert_allclose(m.fk(q), puma.fk(q), atol=1e-14)
    assert m.hayati_rows == [3]  # PUMA joints 2 and 3 are parallel
    # the model holds the converted table value for value (one conversion in the project)
    for key in ("a", "alpha", "d", "theta", "base", "tool"):
        np.testing.assert_array_equal(getattr(m, key), getattr(mod, key))
    assert m.is_plain_dh and m.to_dhrobot().convention == "modified"


def test_poe_chain_is_derived_to_modified_dh():
    m = as_model("ur5")
    q = np.random.default_rng(8).uniform(-2, 2, (10, 6))
    np.testing.assert_allclose(m.fk(q), kinchain.load("ur5").fk(q), atol=1e-9)
