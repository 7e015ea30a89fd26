"""SO(3): rotation matrices, so(3) and the exponential/logarithm maps, on batches.

Conventions: a rotation is a ``(..., 3, 3)`` array acting on column vectors; an element of so(3)
is written as its vector ``ω θ`` of shape ``(..., 3)`` (the rotation vector, or exponential
coordinates ``r = ω̂θ``). Every function accepts any number of leading batch dimensions.

The small-angle handling follows scipy's ``_compute_se3_exp_translation_transform``: no
``if theta == 0``; below ``SMALL_ANGLE`` the trigonometric ratios are replaced by three terms of
their Taylor series with `np.where`, so the same code runs on batches.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import FloatArray, check_array, check_rotation

__all__ = ["exp", "hat", "log", "normalize", "vee"]

#: Below this angle (rad) the ratios of sin and cos use their Taylor series (3 terms), whose
#: truncation error there is below 1e-19, well under float64 resolution.
SMALL_ANGLE = 1e-3


def hat(w: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix ``[w]`` with ``[w] v = w × v``.

    Parameters
    ----------
    w : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)

    Examples
    --------
    >>> hat([1.0, 2.0, 3.0])
    array([[ 0., -3.,  2.],
           [ 3.,  0., -1.],
           [-2.,  1.,  0.]])
    """
    w = check_array(w, "w", (3,))
    return _hat(w)


def _hat(w: FloatArray) -> FloatArray:
    out = np.zeros((*w.shape[:-1], 3, 3), dtype=w.dtype)
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def vee(W: ArrayLike) -> FloatArray:
    """Inverse of `hat`: the vector of a skew-symmetric matrix ``(..., 3, 3) -> (..., 3)``.

    The antisymmetric part is used, so a slightly non-skew input gives its nearest vector.
    """
    W = check_array(W, "W", (3, 3))
    return _vee(W)


def _vee(W: FloatArray) -> FloatArray:
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]],
        axis=-1,
    )


def _sinc_coeffs(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return ``A = sin θ / θ`` and ``B = (1 - cos θ) / θ²``, exact near θ = 0."""
    small = theta < SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    A = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t) / t)
    # 1 - cos θ = 2 sin²(θ/2): no cancellation (B multiplies [ω] in the SE(3) exponential's G,
    # where 1 - cos θ would leave ~1e-13 of error just above SMALL_ANGLE).
    half = np.sin(0.5 * t) / t
    B = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 2.0 * half * half)
    return A, B


def exp(w: ArrayLike) -> FloatArray:
    """Rodrigues' formula: ``exp([ω̂θ]) = I + sin θ [ω̂] + (1 - cos θ) [ω̂]²``.

    Parameters
    ----------
    w : array_like, shape (..., 3)
        Exponential coordinates ``ω̂θ`` (rad); need not be unit, any magnitude.

    Returns
    -------
    ndarray, shape (..., 3, 3)

    Examples
    --------
    >>> import numpy as np
    >>> np.round(exp([0.0, 0.0, np.pi / 2]), 12) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    w = check_array(w, "w", (3,))
    return _exp(w)


def _exp(w: FloatArray) -> FloatArray:
    theta = np.linalg.norm(w, axis=-1)
    A, B = _sinc_coeffs(theta)
    W = _hat(w)
    return np.eye(3, dtype=w.dtype) + A[..., None, None] * W + B[..., None, None] * (W @ W)


def log(R: ArrayLike) -> FloatArray:
    """Logarithm of a rotation as exponential coordinates ``ω̂θ`` with ``θ ∈ [0, π]``.

    The rotation is first turned into a unit quaternion by scipy (Shepperd/Markley's method:
    the branch is chosen by the largest of the trace and the diagonal, so it is exact near
    θ = π where ``arccos((tr R - 1) / 2)`` loses half the digits), then
    ``θ = 2 atan2(|q_v|, q_0)``. A slightly non-orthonormal input gives the log of the nearest
    rotation in the quaternion sense; one further than 1e-6 from orthonormal (``|RᵀR - I|``)
    or with det < 0 is refused. At exactly θ = π both ``±ω̂π`` are valid; the one with
    ``q_0 ≥ 0`` after scipy's sign choice is returned.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3)

    Examples
    --------
    >>> import numpy as np
    >>> np.round(log(np.diag([1.0, -1.0, -1.0])), 12) + 0.0
    array([3.14159265, 0.        , 0.        ])
    """
    R = check_rotation(R, "R")
    return _log(R)


def quat_from_matrix_wxyz(R: FloatArray) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w ≥ 0`` of a batch of rotation matrices
    (`_quat_markley`, then the sign)."""
    batch = R.shape[:-2]
    flat = R.reshape(-1, 3, 3).astype(np.float64, copy=False)
    if flat.shape[0] == 0:
        return np.zeros((*batch, 4), dtype=R.dtype)
    q = _quat_markley(flat)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(*batch, 4).astype(R.dtype, copy=False)


def _quat_markley(R: FloatArray) -> FloatArray:
    """Unit quaternions ``(w, x, y, z)`` (B, 4), either sign, of rotation matrices (B, 3, 3).

    Markley's method (F. L. Markley, "Unit quaternion from rotation matrix", J. Guidance,
    Control, and Dynamics 31(2), 2008): of the four unnormalised solutions, the one built on the
    largest of ``R_00, R_11, R_22, tr R`` (the first of equal ones, as scipy picks), whose norm is
    at least ~1, so that no entry comes from a small difference near θ = π or elsewhere. A matrix
    off orthonormal by more than 1e-12 (inputs pass `check_rotation` at 1e-6) is first replaced
    by its nearest rotation (`normalize`), as scipy's ``Rotation.from_matrix`` does;
    tests/test_coords.py checks the results against scipy's. Pure numpy: importing
    scipy.spatial takes 0.2-0.6 s, which ``kinchain fk`` and the first IK call must not pay.
    """
    off = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(axis=(-1, -2)) > 1e-12
    if off.any():
        R = R.copy()
        R[off] = normalize(R[off])
    r00, r01, r02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
    r10, r11, r12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
    r20, r21, r22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    tr = r00 + r11 + r22
    # the solution built on R_00, R_11, R_22 or tr R, each in (w, x, y, z) order
    cand = np.stack([
        np.stack([r21 - r12, 1.0 - tr + 2.0 * r00, r10 + r01, r20 + r02], axis=-1),
        np.stack([r02 - r20, r10 + r01, 1.0 - tr + 2.0 * r11, r21 + r12], axis=-1),
        np.stack([r10 - r01, r20 + r02, r21 + r12, 1.0 - tr + 2.0 * r22], axis=-1),
        np.stack([1.0 + tr, r21 - r12, r02 - r20, r10 - r01], axis=-1),
    ], axis=1)  # fmt: skip
    choice = np.argmax(np.stack([r00, r11, r22, tr], axis=-1), axis=-1)
    q = cand[np.arange(R.shape[0]), choice]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _log(R: FloatArray) -> FloatArray:
    q = quat_from_matrix_wxyz(R)
    w = q[..., 0]
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    theta = 2.0 * np.arctan2(s, w)
    # θ / sin(θ/2), with sin(θ/2) = s; its series 2 (1 + θ²/24 + 7θ⁴/5760) below SMALL_ANGLE.
    small = theta < SMALL_ANGLE
    t2 = theta * theta
    scale = np.where(
        small, 2.0 * (1.0 + t2 / 24.0 + 7.0 * t2 * t2 / 5760.0), theta / np.where(small, 1.0, s)
    )
    return scale[..., None] * v


def normalize(R: ArrayLike) -> FloatArray:
    """Nearest rotation matrix (in the Frobenius norm) by SVD: ``U diag(1, 1, det) Vᵀ``."""
    R = check_array(R, "R", (3, 3))
    U, _, Vt = np.linalg.svd(R)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt
