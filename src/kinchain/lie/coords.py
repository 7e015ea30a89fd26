"""Minimum coordinates of orientations and poses, ``x_e = [φ; p]``, in both directions.

Conventions
-----------
- Euler angles always come with a named sequence, as in scipy: upper case ``"ZYX"`` is
  intrinsic (rotate about z, then the new y, then the newest x: ``R = Rz(a) Ry(b) Rx(c)``),
  lower case ``"xyz"`` is extrinsic (about fixed x, then fixed y, then fixed z:
  ``R = Rz(c) Ry(b) Rx(a)``). Angles are returned in the order of the sequence's letters.
  All 12 sequences (6 Tait-Bryan, 6 proper Euler) are accepted in both forms.
- Roll-pitch-yaw is URDF's: about the fixed axes X, Y, Z, ``R = Rz(yaw) Ry(pitch) Rx(roll)``,
  returned as ``(roll, pitch, yaw)``; this is Euler ``"xyz"`` (extrinsic) = ``"ZYX"``
  (intrinsic) with the angles reversed.
- Quaternions are ``(w, x, y, z)`` (``q0`` scalar first) with the canonical sign ``w ≥ 0``;
  functions named ``..._xyzw`` use scipy's/ROS's scalar-last order.
- Exponential coordinates are the rotation vector ``r = ω̂θ``, ``θ ∈ [0, π]``.

The conversions are numpy code with the conventions of `scipy.spatial.transform.Rotation`
(Euler angles from the quaternion by the formula of Bernardes & Viollet 2022, which scipy uses
too, the third angle set to 0 at a gimbal lock), batched over any leading dimensions, checked
at the boundary, with a flag instead of scipy's bare warning at a gimbal lock. They do not call
scipy because importing scipy.spatial takes 0.2-0.6 s, longer than all of ``kinchain fk``;
tests/test_coords.py checks them against scipy.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import (
    FloatArray,
    KinchainError,
    check_array,
    check_rotation,
    check_transform,
)
from kinchain.lie import so3

__all__ = [
    "EULER_SEQUENCES",
    "GimbalLockWarning",
    "coords_from_pose",
    "euler_from_matrix",
    "matrix_from_euler",
    "matrix_from_quat",
    "matrix_from_quat_xyzw",
    "matrix_from_rotvec",
    "matrix_from_rpy",
    "pose_from_coords",
    "quat_from_matrix",
    "quat_from_matrix_xyzw",
    "rotvec_from_matrix",
    "rpy_from_matrix",
]

_TAIT_BRYAN = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_PROPER = ("XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ")
#: The 24 accepted sequence names: upper case intrinsic, lower case extrinsic.
EULER_SEQUENCES: tuple[str, ...] = tuple(
    s for base in (*_TAIT_BRYAN, *_PROPER) for s in (base, base.lower())
)

#: A rotation is flagged as a gimbal lock when the middle Euler angle is this close (rad) to
#: its singular value (±π/2 for Tait-Bryan, 0 or π for proper Euler sequences).
GIMBAL_TOL = 1e-7


class GimbalLockWarning(UserWarning):
    """The Euler angles asked for are at (or within `GIMBAL_TOL` of) a singularity.

    The angles returned still reproduce the rotation; only the split between the first and
    third angle is not unique (at the singularity itself kinchain, like scipy, sets the
    third angle to zero; just off it the exact, ill-conditioned split is returned).
    """


def _euler_quat_formula(q: FloatArray, seq: str) -> FloatArray:
    """Euler angles of wxyz quaternions by the direct formula of Bernardes & Viollet,
    "Quaternion to Euler angles conversion", PLOS ONE 17(11), 2022 (no snapping at a lock).

    Backward stable: near a gimbal lock the split between first and third angle is
    ill-conditioned, but the angles reproduce the rotation to rounding error.
    """
    extrinsic = seq.islower()
    s = seq.lower() if extrinsic else seq.lower()[::-1]  # intrinsic IJK = extrinsic kji reversed
    i, j, k = ("xyz".index(ch) for ch in s)
    proper = i == k
    if proper:
        k = 3 - i - j
    eps = (i - j) * (j - k) * (k - i) / 2  # sign of the permutation (i, j, k)
    w, qi, qj, qk = q[..., 0], q[..., 1 + i], q[..., 1 + j], q[..., 1 + k] * eps
    if proper:
        a, b, c, d = w, qi, qj, qk
    else:
        a, b, c, d = w - qj, qi + qk, qj + w, qk - qi
    mid = 2.0 * np.arctan2(np.hypot(c, d), np.hypot(a, b))
    half_sum, half_diff = np.arctan2(b, a), np.arctan2(d, c)
    first, third = half_sum - half_diff, half_sum + half_diff
    if not proper:
        third = eps * third
        mid = mid - np.pi / 2
    ang = _wrap(np.stack([first, mid, third], axis=-1))
    return ang if extrinsic else ang[..., ::-1]


def _wrap(angles: FloatArray) -> FloatArray:
    """Angles in [-2π, 2π] moved into [-π, π] by one turn, keeping ±π as they come (as scipy's
    `as_euler` does: a yaw of exactly π stays π, where ``(a + π) % 2π - π`` would give -π)."""
    return np.where(angles > np.pi, angles - 2 * np.pi, np.where(angles < -np.pi, angles + 2 * np.pi, angles))


def _check_seq(seq: str) -> str:
    if not isinstance(seq, str) or seq not in EULER_SEQUENCES:
        raise KinchainError(
            f"expected `seq` to be one of the 24 Euler sequences (e.g. 'ZYX' intrinsic, "
            f"'xyz' extrinsic), got {seq!r}"
        )
    return seq


@overload
def euler_from_matrix(
    R: ArrayLike, seq: str, *, return_gimbal_lock: Literal[False] = ...
) -> FloatArray: ...
@overload
def euler_from_matrix(
    R: ArrayLike, seq: str, *, return_gimbal_lock: Literal[True]
) -> tuple[FloatArray, np.ndarray]: ...
def euler_from_matrix(
    R: ArrayLike, seq: str, *, return_gimbal_lock: bool = False
) -> FloatArray | tuple[FloatArray, np.ndarray]:
    """Euler angles of a named sequence (rad), shape (..., 3), in the order of `seq`'s letters.

    Near a gimbal lock (middle angle within `GIMBAL_TOL` of ±π/2 for Tait-Bryan, of 0 or π
    for proper sequences) a valid solution is still returned: at the singularity itself the
    third angle is set to zero as scipy does; just off it, where angles snapped to the
    singularity (scipy's `as_euler`) miss the rotation by up to ~2e-7, the exact (if
    ill-conditioned) angles of the quaternion formula of Bernardes & Viollet (2022) are
    returned, so that ``matrix_from_euler(angles, seq)`` reproduces `R` to rounding error.
    With ``return_gimbal_lock=True`` a boolean array (...) flags those rotations; otherwise a
    `GimbalLockWarning` is issued if any is flagged. Never NaN.

    Examples
    --------
    >>> import numpy as np
    >>> R = matrix_from_euler([0.3, -0.2, 0.1], "ZYX")
    >>> np.round(euler_from_matrix(R, "ZYX"), 12)
    array([ 0.3, -0.2,  0.1])
    >>> angles, locked = euler_from_matrix(matrix_from_euler([0.3, np.pi / 2, 0.0], "ZYX"),
    ...                                    "ZYX", return_gimbal_lock=True)
    >>> bool(locked)
    True
    """
    seq = _check_seq(seq)
    R = check_rotation(R, "R")
    batch = R.shape[:-2]
    flat = R.reshape(-1, 3, 3).astype(np.float64, copy=False)
    if flat.shape[0] == 0:
        empty = np.zeros((*batch, 3), dtype=R.dtype)
        return (empty, np.zeros(batch, dtype=bool)) if return_gimbal_lock else empty
    angles = _euler_quat_formula(so3._quat_markley(flat), seq)
    mid = angles[:, 1]
    if seq.upper() in _TAIT_BRYAN:
        dist = np.abs(np.cos(mid))
    else:
        dist = np.abs(np.sin(mid))
    locked = dist < GIMBAL_TOL
    if np.any(locked):
        # At a lock only the first angle plus or minus the third is defined: move all of it
        # into the first angle (third = 0, as scipy does) where that still reproduces R to
        # rounding (at the singularity itself); just off it keep the exact, ill-conditioned
        # split, which does (the snapped one misses R by up to the distance to the lock).
        idx = np.flatnonzero(locked)
        exact = angles[idx]
        target = flat[idx]
        err_exact = np.abs(_matrix_from_euler(exact, seq) - target).max(axis=(1, 2))
        best, err_best = exact, np.full(idx.size, np.inf)
        for sign in (1.0, -1.0):
            snapped = exact.copy()
            snapped[:, 0] = _wrap(exact[:, 0] + sign * exact[:, 2])
            snapped[:, 2] = 0.0
            err = np.abs(_matrix_from_euler(snapped, seq) - target).max(axis=(1, 2))
            better = err < err_best
            best = np.where(better[:, None], snapped, best)
            err_best = np.where(better, err, err_best)
        snap = (err_best <= 1e-14) | (err_best <= err_exact)
        angles[idx[snap]] = best[snap]
    angles = angles.reshape(*batch, 3).astype(R.dtype, copy=False)
    locked = locked.reshape(batch)
    if return_gimbal_lock:
        return angles, locked
    if np.any(locked):
        warnings.warn(
            f"gimbal lock in Euler sequence {seq!r} for {int(np.sum(locked))} rotation(s): the "
            "first and third angles are not unique; the third is set to 0 (use a quaternion or "
            "exponential coordinates for a unique answer)",
            GimbalLockWarning,
            stacklevel=2,
        )
    return angles


def matrix_from_euler(angles: ArrayLike, seq: str) -> FloatArray:
    """Rotation matrix (..., 3, 3) from Euler angles (..., 3) of a named sequence (rad)."""
    seq = _check_seq(seq)
    angles = check_array(angles, "angles", (3,))
    batch = angles.shape[:-1]
    flat = angles.reshape(-1, 3)
    if flat.shape[0] == 0:
        return np.zeros((*batch, 3, 3), dtype=angles.dtype)
    R = _matrix_from_euler(flat.astype(np.float64, copy=False), seq)
    return R.reshape(*batch, 3, 3).astype(angles.dtype, copy=False)


def _axis_rotation(axis: str, angle: FloatArray) -> FloatArray:
    """Rotations (B, 3, 3) by `angle` (B,) about the coordinate axis 'x', 'y' or 'z'."""
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((angle.shape[0], 3, 3))
    R[:, i, i] = 1.0
    R[:, j, j], R[:, j, k] = c, -s
    R[:, k, j], R[:, k, k] = s, c
    return R


def _matrix_from_euler(angles: FloatArray, seq: str) -> FloatArray:
    """Rotations (B, 3, 3) of Euler angles (B, 3): intrinsic ``"ABC"`` is ``R_A(a) R_B(b)
    R_C(c)`` (each turn about the axis as moved by the previous ones), extrinsic ``"abc"`` is
    ``R_c(c) R_b(b) R_a(a)`` (each about the fixed axis)."""
    mats = [_axis_rotation(ch, angles[:, n]) for n, ch in enumerate(seq.lower())]
    if seq.isupper():
        return mats[0] @ mats[1] @ mats[2]
    return mats[2] @ mats[1] @ mats[0]


def rpy_from_matrix(R: ArrayLike, *, return_gimbal_lock: bool = False) -> Any:
    """URDF roll-pitch-yaw ``(r, p, y)`` of ``R = Rz(y) Ry(p) Rx(r)``, shape (..., 3).

    At pitch = ±π/2 (gimbal lock) a valid solution with yaw = 0 is returned, flagged as in
    `euler_from_matrix`.
    """
    R = check_rotation(R, "R")
    if return_gimbal_lock:
        return euler_from_matrix(R, "xyz", return_gimbal_lock=True)
    angles, locked = euler_from_matrix(R, "xyz", return_gimbal_lock=True)
    if np.any(locked):
        warnings.warn(
            f"gimbal lock in roll-pitch-yaw (pitch = ±π/2) for {int(np.sum(locked))} "
            "rotation(s): roll and yaw are not unique; yaw is set to 0",
            GimbalLockWarning,
            stacklevel=2,
        )
    return angles


def matrix_from_rpy(rpy: ArrayLike) -> FloatArray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` from URDF ``rpy = (roll, pitch, yaw)`` (..., 3).

    Examples
    --------
    >>> import numpy as np
    >>> np.round(matrix_from_rpy([0.0, 0.0, np.pi / 2]), 12) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    rpy = check_array(rpy, "rpy", (3,))
    return matrix_from_euler(rpy, "xyz")


def quat_from_matrix(R: ArrayLike) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)``, canonical sign ``w ≥ 0``, of rotations (..., 3, 3).

    Examples
    --------
    >>> import numpy as np
    >>> np.round(quat_from_matrix(np.diag([1.0, -1.0, -1.0])), 12) + 0.0
    array([0., 1., 0., 0.])
    """
    R = check_rotation(R, "R")
    return so3.quat_from_matrix_wxyz(R)


def quat_from_matrix_xyzw(R: ArrayLike) -> FloatArray:
    """As `quat_from_matrix` but in scipy/ROS order ``(x, y, z, w)`` (still ``w ≥ 0``)."""
    q = quat_from_matrix(R)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _unit_quat(q: FloatArray, name: str, normalize: bool) -> FloatArray:
    norm = np.linalg.norm(q, axis=-1)
    if q.size and np.any(norm < 1e-12):
        raise KinchainError(f"expected `{name}` to be a non-zero quaternion, got a zero vector")
    if not normalize and q.size and np.max(np.abs(norm - 1.0)) > 1e-6:
        bad = float(norm.reshape(-1)[np.argmax(np.abs(norm - 1.0).reshape(-1))])
        raise KinchainError(
            f"expected `{name}` to be a unit quaternion (|q| = 1 within 1e-6), got |q| = {bad:.9g};"
            " pass normalize=True to accept it"
        )
    return q / np.where(norm == 0, 1.0, norm)[..., None]


def matrix_from_quat(q: ArrayLike, *, normalize: bool = False) -> FloatArray:
    """Rotation matrices (..., 3, 3) from quaternions ``(w, x, y, z)`` (..., 4).

    A quaternion whose norm differs from 1 by more than 1e-6 is refused unless
    ``normalize=True``; both ``q`` and ``-q`` give the same rotation.
    """
    q = check_array(q, "q", (4,))
    return _matrix_from_unit_quat(_unit_quat(q, "q", normalize))


def _matrix_from_unit_quat(q: FloatArray) -> FloatArray:
    w, x, y, z = (q[..., i] for i in range(4))
    # The standard quaternion-to-matrix formula (e.g. Modern Robotics, Appendix B.3).
    R = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )  # fmt: skip
    return R.reshape(*q.shape[:-1], 3, 3)


def matrix_from_quat_xyzw(q: ArrayLike, *, normalize: bool = False) -> FloatArray:
    """As `matrix_from_quat` but the input is in scipy/ROS order ``(x, y, z, w)``."""
    q = check_array(q, "q", (4,))
    return matrix_from_quat(np.concatenate([q[..., 3:], q[..., :3]], axis=-1), normalize=normalize)


def rotvec_from_matrix(R: ArrayLike) -> FloatArray:
    """Exponential coordinates ``r = ω̂θ`` (..., 3), ``θ ∈ [0, π]`` (same as `so3.log`)."""
    return so3.log(R)


def matrix_from_rotvec(r: ArrayLike) -> FloatArray:
    """Rotation matrices from exponential coordinates ``r = ω̂θ`` (same as `so3.exp`)."""
    return so3._exp(check_array(r, "r", (3,)))


Representation = Literal["quat", "quat_xyzw", "euler", "rpy", "rotvec"]
_SIZES = {"quat": 4, "quat_xyzw": 4, "euler": 3, "rpy": 3, "rotvec": 3}


def _check_rep(rep: str, seq: str | None) -> str:
    if rep not in _SIZES:
        raise KinchainError(f"expected `rep` to be one of {sorted(_SIZES)}, got {rep!r}")
    if rep == "euler" and seq is None:
        raise KinchainError(
            "expected `seq`, the Euler sequence, with rep='euler' (e.g. 'ZYX' intrinsic or 'xyz' "
            "extrinsic): kinchain never assumes one"
        )
    return rep


def coords_from_pose(T: ArrayLike, rep: str = "quat", *, seq: str | None = None) -> FloatArray:
    """Minimum-coordinate pose ``x_e = [φ; p]`` (orientation first, then position) of transforms.

    Parameters
    ----------
    T : array_like, shape (..., 4, 4)
    rep : {"quat", "quat_xyzw", "euler", "rpy", "rotvec"}
        Orientation part: quaternion (w, x, y, z) or (x, y, z, w), Euler angles of sequence
        `seq`, URDF roll-pitch-yaw, or exponential coordinates ``ω̂θ``.
    seq : str, required when rep = "euler"
        One of `EULER_SEQUENCES` ("ZYX" intrinsic, "xyz" extrinsic, ...); never assumed.

    Returns
    -------
    ndarray, shape (..., 7) for quaternions, (..., 6) otherwise.
    """
    rep = _check_rep(rep, seq)
    T = check_transform(T, "T")
    R = T[..., :3, :3]
    phi: FloatArray
    if rep == "quat":
        phi = quat_from_matrix(R)
    elif rep == "quat_xyzw":
        phi = quat_from_matrix_xyzw(R)
    elif rep == "euler":
        phi = euler_from_matrix(R, seq)  # type: ignore[arg-type]
    elif rep == "rpy":
        phi = rpy_from_matrix(R)
    else:
        phi = rotvec_from_matrix(R)
    return np.concatenate([phi, T[..., :3, 3]], axis=-1)


def pose_from_coords(x: ArrayLike, rep: str = "quat", *, seq: str | None = None) -> FloatArray:
    """Inverse of `coords_from_pose`: transforms (..., 4, 4) from ``x_e = [φ; p]``."""
    rep = _check_rep(rep, seq)
    k = _SIZES[rep]
    x = check_array(x, "x", (k + 3,))
    phi = x[..., :k]
    if rep == "quat":
        R = _matrix_from_unit_quat(_unit_quat(phi, "x[..., :4]", False))
    elif rep == "quat_xyzw":
        wxyz = np.concatenate([phi[..., 3:], phi[..., :3]], axis=-1)
        R = _matrix_from_unit_quat(_unit_quat(wxyz, "x[..., :4]", False))
    elif rep == "euler":
        R = matrix_from_euler(phi, seq)  # type: ignore[arg-type]
    elif rep == "rpy":
        R = matrix_from_rpy(phi)
    else:
        R = matrix_from_rotvec(phi)
    T = np.zeros((*x.shape[:-1], 4, 4), dtype=x.dtype)
    T[..., :3, :3] = R
    T[..., :3, 3] = x[..., k:]
    T[..., 3, 3] = 1.0
    return T
