"""Minimum coordinates: Euler angles (24 sequences), URDF rpy, quaternions, rotation vectors.

References independent of kinchain: products of elementary rotations written out here, and
scipy's `Rotation`, whose conventions kinchain follows in its own numpy code (order, batching,
signs, the third angle at a gimbal lock).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from kc_helpers import ATOL, ELEMENTARY, assert_close, rot_x, rot_y, rot_z, sample_transforms, seeds
from kinchain import KinchainError
from kinchain.lie import coords, so3
from kinchain.lie.coords import EULER_SEQUENCES, GimbalLockWarning

TAIT_BRYAN = [s for s in EULER_SEQUENCES if s[0].lower() != s[2].lower()]
PROPER = [s for s in EULER_SEQUENCES if s[0].lower() == s[2].lower()]


def euler_reference(angles, seq):
    """Intrinsic 'ABC': R = R_A(a) R_B(b) R_C(c); extrinsic 'abc': R = R_c(c) R_b(b) R_a(a)."""
    mats = [ELEMENTARY[ch.lower()](a) for ch, a in zip(seq, angles, strict=True)]
    if seq.isupper():
        return mats[0] @ mats[1] @ mats[2]
    return mats[2] @ mats[1] @ mats[0]


def lock_angle(seq, sign=1):
    """Middle angle at the gimbal lock: ±π/2 (Tait-Bryan) or 0/π (proper Euler)."""
    if seq in TAIT_BRYAN:
        return sign * np.pi / 2
    return 0.0 if sign > 0 else np.pi


angle3 = st.tuples(*[st.floats(-np.pi, np.pi)] * 3).map(np.array)


# ----------------------------------------------------------------------------- Euler
def test_there_are_24_named_sequences():
    assert len(EULER_SEQUENCES) == 24 and len(set(EULER_SEQUENCES)) == 24
    assert len(TAIT_BRYAN) == 12 and len(PROPER) == 12


@pytest.mark.parametrize("seq", EULER_SEQUENCES)
@given(angles=angle3)
def test_matrix_from_euler_matches_elementary_products(seq, angles):
    assert_close(coords.matrix_from_euler(angles, seq),
                               euler_reference(angles, seq), atol=ATOL)


@pytest.mark.parametrize("seq", EULER_SEQUENCES)
def test_euler_roundtrip_random_rotations(seq):
    R = Rotation.random(500, random_state=1).as_matrix()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # random rotations are never at a lock
        a = coords.euler_from_matrix(R, seq)
    assert_close(coords.matrix_from_euler(a, seq), R, atol=ATOL)
    # principal ranges: middle in [-π/2, π/2] (Tait-Bryan) or [0, π] (proper)
    lo, hi = (-np.pi / 2, np.pi / 2) if seq in TAIT_BRYAN else (0.0, np.pi)
    assert np.all((a[:, 1] >= lo - 1e-15) & (a[:, 1] <= hi + 1e-15))
    assert np.all(np.abs(a) <= np.pi + 1e-15)
    # cross-check with scipy's own answer away from the lock
    assert_close(a, Rotation.from_matrix(R).as_euler(seq), atol=ATOL)


@pytest.mark.parametrize("seq", EULER_SEQUENCES)
def test_euler_angles_recovered_in_principal_range(seq):
    rng = np.random.default_rng(4)
    a = rng.uniform(-3.0, 3.0, size=(200, 3))
    a[:, 1] = rng.uniform(-1.4, 1.4, 200) if seq in TAIT_BRYAN else rng.uniform(0.2, 2.9, 200)
    assert_close(coords.euler_from_matrix(coords.matrix_from_euler(a, seq), seq), a,
                               atol=1e-11)


def test_intrinsic_is_reversed_extrinsic():
    a = np.array([0.3, -0.7, 1.1])
    for seq in TAIT_BRYAN + PROPER:
        if seq.isupper():
            assert_close(coords.matrix_from_euler(a, seq),
                                       coords.matrix_from_euler(a[::-1], seq[::-1].lower()),
                                       atol=1e-15)


@pytest.mark.parametrize("seq", EULER_SEQUENCES)
@pytest.mark.parametrize("side", [1, -1])
@pytest.mark.parametrize("delta", [0.0, 1e-12, 1e-9, 1e-7, 1e-5])
def test_gimbal_lock_valid_flagged_never_nan(seq, side, delta):
    rng = np.random.default_rng(8)
    mid = lock_angle(seq, side)
    mid = mid - delta if mid > 0 else mid + delta
    a = np.column_stack([rng.uniform(-3, 3, 40), np.full(40, mid), rng.uniform(-3, 3, 40)])
    R = coords.matrix_from_euler(a, seq)
    out, locked = coords.euler_from_matrix(R, seq, return_gimbal_lock=True)
    assert np.all(np.isfinite(out))
    # valid: the angles reproduce the rotation (scipy's snapping missed by up to 2e-7 here)
    assert_close(coords.matrix_from_euler(out, seq), R, atol=ATOL)
    if delta <= 1e-9:
        assert locked.all()
        if delta == 0.0:
            # at the singularity itself the third angle is 0, as in scipy
            assert_close(out[:, 2], 0.0, atol=1e-9)
    if delta >= 1e-5:
        assert not locked.any()


@pytest.mark.parametrize("seq", EULER_SEQUENCES)
@pytest.mark.parametrize("side", [1, -1])
def test_gimbal_lock_angles_equal_scipys(seq, side):
    # at the singularity itself both put the whole turn into the first angle (third = 0)
    first = np.linspace(-3.0, 3.0, 25)
    a = np.column_stack([first, np.full(25, lock_angle(seq, side)), np.zeros(25)])
    R = np.stack([euler_reference(x, seq) for x in a])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's "Gimbal lock detected"
        ref = Rotation.from_matrix(R).as_euler(seq)
    out = coords.euler_from_matrix(R, seq, return_gimbal_lock=True)[0]
    assert_close(np.angle(np.exp(1j * (out - ref))), 0.0, atol=1e-12)


@pytest.mark.parametrize("seq", ["ZYX", "xyz", "ZYZ"])
def test_gimbal_lock_warns_without_flag(seq):
    R = coords.matrix_from_euler([0.4, lock_angle(seq), 0.0], seq)
    with pytest.warns(GimbalLockWarning, match=repr(seq)):
        a = coords.euler_from_matrix(R, seq)
    assert_close(coords.matrix_from_euler(a, seq), R, atol=ATOL)


def test_no_warning_away_from_lock():
    R = coords.matrix_from_euler([0.4, 0.3, 0.2], "ZYX")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        coords.euler_from_matrix(R, "ZYX")


def test_euler_flag_shapes(batch_shape):
    R = so3.exp(np.zeros((*batch_shape, 3)))
    a, locked = coords.euler_from_matrix(R, "XYZ", return_gimbal_lock=True)
    assert a.shape == (*batch_shape, 3) and locked.shape == batch_shape
    assert locked.dtype == bool


@pytest.mark.parametrize("bad", ["zyz ", "xyZ", "XYZW", "XXY", "ABC", 5, None, ""])
def test_bad_sequence_names_the_argument(bad):
    with pytest.raises(KinchainError, match="`seq`"):
        coords.euler_from_matrix(np.eye(3), bad)
    with pytest.raises(KinchainError, match="`seq`"):
        coords.matrix_from_euler([0, 0, 0], bad)


# ----------------------------------------------------------------------------- rpy (URDF)
@given(angle3)
def test_rpy_is_urdf_rz_ry_rx(rpy):
    r, p, y = rpy
    assert_close(coords.matrix_from_rpy(rpy), rot_z(y) @ rot_y(p) @ rot_x(r),
                               atol=ATOL)


def test_rpy_golden():
    # URDF: rpy = (0, 0, π/2) is a quarter turn about z.
    assert_close(coords.matrix_from_rpy([0, 0, np.pi / 2]) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-15)
    assert_close(coords.rpy_from_matrix(rot_z(0.3) @ rot_y(-0.2) @ rot_x(0.1)),
                               [0.1, -0.2, 0.3], atol=1e-15)


@given(seeds)
def test_rpy_roundtrip(seed):
    R = Rotation.random(20, random_state=seed).as_matrix()
    assert_close(coords.matrix_from_rpy(coords.rpy_from_matrix(R)), R, atol=ATOL)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9, -np.pi / 2 + 1e-8])
def test_rpy_gimbal_lock(pitch):
    R = rot_z(0.7) @ rot_y(pitch) @ rot_x(-0.4)
    with pytest.warns(GimbalLockWarning, match="roll-pitch-yaw"):
        rpy = coords.rpy_from_matrix(R)
    assert np.all(np.isfinite(rpy))
    assert_close(coords.matrix_from_rpy(rpy), R, atol=ATOL)
    rpy2, locked = coords.rpy_from_matrix(R, return_gimbal_lock=True)
    assert bool(locked)
    np.testing.assert_array_equal(rpy2, rpy)


# ----------------------------------------------------------------------------- quaternions
@given(seeds)
def test_quat_scalar_first_canonical_and_matches_scipy(seed):
    rot = Rotation.random(30, random_state=seed)
    q = coords.quat_from_matrix(rot.as_matrix())
    assert np.all(q[:, 0] >= 0)
    assert_close(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)
    ref = np.roll(rot.as_quat(), 1, axis=-1)  # scipy is xyzw
    ref = np.where(ref[:, :1] < 0, -ref, ref)
    assert_close(q, ref, atol=ATOL)
    assert_close(coords.matrix_from_quat(q), rot.as_matrix(), atol=ATOL)
    assert_close(coords.matrix_from_quat(-q), rot.as_matrix(), atol=ATOL)


def test_quat_golden_values():
    # 90° about z: q = (cos 45°, 0, 0, sin 45°).
    c = np.sqrt(0.5)
    assert_close(coords.quat_from_matrix(rot_z(np.pi / 2)), [c, 0, 0, c], atol=1e-15)
    assert_close(coords.quat_from_matrix_xyzw(rot_z(np.pi / 2)), [0, 0, c, c],
                               atol=1e-15)
    assert_close(coords.matrix_from_quat([c, 0, 0, c]), rot_z(np.pi / 2), atol=1e-15)
    assert_close(coords.matrix_from_quat_xyzw([0, 0, c, c]), rot_z(np.pi / 2),
                               atol=1e-15)
    # a rotation by 3π/2 comes back with w >= 0 as the equivalent -π/2
    assert_close(coords.quat_from_matrix(rot_z(1.5 * np.pi)), [c, 0, 0, -c],
                               atol=1e-15)
    np.testing.assert_array_equal(coords.quat_from_matrix(np.eye(3)), [1.0, 0, 0, 0])


def test_quat_at_pi():
    for axis in np.eye(3):
        q = coords.quat_from_matrix(so3.exp(np.pi * axis))
        assert_close(np.abs(q), [0, *axis], atol=1e-15)


@given(seeds)
def test_xyzw_variants_are_permutations(seed):
    R = Rotation.random(5, random_state=seed).as_matrix()
    q = coords.quat_from_matrix(R)
    np.testing.assert_array_equal(coords.quat_from_matrix_xyzw(R), np.roll(q, -1, axis=-1))
    assert_close(coords.matrix_from_quat_xyzw(np.roll(q, -1, axis=-1)), R,
                               atol=ATOL)


def test_non_unit_quaternions():
    with pytest.raises(KinchainError, match=r"`q`.*unit.*normalize=True"):
        coords.matrix_from_quat([2.0, 0, 0, 0])
    assert_close(coords.matrix_from_quat([2.0, 0, 0, 0], normalize=True), np.eye(3))
    with pytest.raises(KinchainError, match=r"`q`.*zero"):
        coords.matrix_from_quat([0.0, 0, 0, 0], normalize=True)
    # tiny rounding is accepted without normalize
    coords.matrix_from_quat([1.0 + 1e-9, 0, 0, 0])


# ----------------------------------------------------------------------------- rotvec
@given(seeds)
def test_rotvec_matches_scipy(seed):
    rot = Rotation.random(30, random_state=seed)
    assert_close(coords.rotvec_from_matrix(rot.as_matrix()), rot.as_rotvec(),
                               atol=ATOL)
    assert_close(coords.matrix_from_rotvec(rot.as_rotvec()), rot.as_matrix(),
                               atol=ATOL)


# ----------------------------------------------------------------------------- poses x_e
@pytest.mark.parametrize("rep, size", [("quat", 7), ("quat_xyzw", 7), ("euler", 6),
                                       ("rpy", 6), ("rotvec", 6)])
def test_pose_coords_roundtrip(rep, size, batch_shape):
    T = sample_transforms(np.random.default_rng(3), batch_shape)
    x = coords.coords_from_pose(T, rep, seq="ZYZ")
    assert x.shape == (*batch_shape, size)
    np.testing.assert_array_equal(x[..., -3:], T[..., :3, 3])  # [φ; p]: position last
    assert_close(coords.pose_from_coords(x, rep, seq="ZYZ"), T, atol=ATOL)


def test_pose_coords_layout():
    T = np.eye(4)
    T[:3, :3] = rot_z(0.5)
    T[:3, 3] = [1, 2, 3]
    assert_close(coords.coords_from_pose(T, "rpy"), [0, 0, 0.5, 1, 2, 3], atol=1e-15)
    assert_close(coords.coords_from_pose(T, "euler", seq="ZYX"), [0.5, 0, 0, 1, 2, 3],
                               atol=1e-15)
    assert_close(coords.coords_from_pose(T, "quat"),
                               [np.cos(0.25), 0, 0, np.sin(0.25), 1, 2, 3], atol=1e-15)


@pytest.mark.parametrize("func, shape, out", [
    (lambda R: coords.euler_from_matrix(R, "ZYX"), (0, 3, 3), (0, 3)),
    (coords.rpy_from_matrix, (0, 3, 3), (0, 3)),
    (coords.quat_from_matrix, (0, 3, 3), (0, 4)),
    (coords.quat_from_matrix_xyzw, (2, 0, 3, 3), (2, 0, 4)),
    (lambda a: coords.matrix_from_euler(a, "xyz"), (0, 3), (0, 3, 3)),
    (coords.matrix_from_quat, (0, 4), (0, 3, 3)),
    (coords.coords_from_pose, (0, 4, 4), (0, 7)),
    (coords.pose_from_coords, (0, 7), (0, 4, 4)),
])
def test_empty_batches(func, shape, out):
    x = np.zeros(shape)
    if shape[-1] == 4 and len(shape) >= 2 and shape[-2:] != (4, 4):
        x[..., 0] = 1.0
    assert func(x).shape == out


@pytest.mark.parametrize("func", [
    lambda R: coords.euler_from_matrix(R, "ZYX"), coords.rpy_from_matrix, coords.quat_from_matrix,
    coords.quat_from_matrix_xyzw, coords.rotvec_from_matrix,
])
def test_batch_3_1_equals_loop(func):
    R = Rotation.random(3, random_state=2).as_matrix().reshape(3, 1, 3, 3)
    out = func(R)
    assert out.shape[:2] == (3, 1)
    for i in range(3):
        np.testing.assert_array_equal(out[i, 0], func(R[i, 0]))


@pytest.mark.parametrize("call, name", [
    (lambda: coords.euler_from_matrix(np.zeros((3, 4)), "ZYX"), "R"),
    (lambda: coords.euler_from_matrix(2 * np.eye(3), "ZYX"), "R"),
    (lambda: coords.matrix_from_euler([0, 0], "ZYX"), "angles"),
    (lambda: coords.matrix_from_euler([0, np.nan, 0], "ZYX"), "angles"),
    (lambda: coords.matrix_from_rpy([0, 0, 0, 0]), "rpy"),
    (lambda: coords.rpy_from_matrix(np.diag([1.0, 1.0, -1.0])), "R"),
    (lambda: coords.quat_from_matrix(np.ones((3, 3))), "R"),
    (lambda: coords.matrix_from_quat([1, 0, 0]), "q"),
    (lambda: coords.matrix_from_quat_xyzw([0, 0, 0, np.inf]), "q"),
    (lambda: coords.coords_from_pose(np.eye(4), "euler321"), "rep"),
    (lambda: coords.coords_from_pose(np.eye(3), "quat"), "T"),
    (lambda: coords.pose_from_coords(np.zeros(6), "quat"), "x"),
    (lambda: coords.pose_from_coords(np.zeros(7), "rpy"), "x"),
    (lambda: coords.pose_from_coords(np.zeros(6), "nope"), "rep"),
    (lambda: coords.rotvec_from_matrix(np.eye(4)), "R"),
    (lambda: coords.matrix_from_rotvec([1, 2]), "r"),
])
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(KinchainError, match=f"`{name}`"):
        call()


@pytest.mark.parametrize("rep", ["quat", "quat_xyzw"])
def test_pose_from_coords_non_unit_quaternion_names_x(rep):
    with pytest.raises(KinchainError, match=r"`x\[\.\.\., :4\]`.*unit quaternion"):
        x = [2.0, 0, 0, 0, 1, 2, 3] if rep == "quat" else [0, 0, 0, 2.0, 1, 2, 3]
        coords.pose_from_coords(x, rep)


def test_euler_sequence_is_always_named():
    T = np.eye(4)
    with pytest.raises(KinchainError, match=r"`seq`.*never assumes"):
        coords.coords_from_pose(T, "euler")
    with pytest.raises(KinchainError, match="`seq`"):
        coords.pose_from_coords(np.zeros(6), "euler")
    with pytest.raises(TypeError):
        coords.euler_from_matrix(np.eye(3))  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        coords.matrix_from_euler([0.0, 0.0, 0.0])  # type: ignore[call-arg]
    # other representations do not need one
    assert coords.coords_from_pose(T, "rpy").shape == (6,)


@pytest.mark.parametrize("eps", [1e-12, 1e-9, 1e-7])
def test_slightly_non_orthonormal_inputs(eps):
    rng = np.random.default_rng(12)
    R = Rotation.random(50, random_state=3).as_matrix()
    Rn = R + eps * rng.normal(size=R.shape)
    q, qn = coords.quat_from_matrix(R), coords.quat_from_matrix(Rn)
    assert np.all(np.isfinite(qn))
    assert_close(np.linalg.norm(qn, axis=-1), 1.0, atol=1e-15)
    assert np.abs(qn - q).max() < 10 * eps + 1e-15
    for seq in ("ZYX", "xyz", "ZXZ"):
        a = coords.euler_from_matrix(Rn, seq)
        assert np.abs(coords.matrix_from_euler(a, seq) - R).max() < 10 * eps + 1e-14
