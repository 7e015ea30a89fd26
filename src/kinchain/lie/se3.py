"""SE(3): homogeneous transforms, twists, the exponential/logarithm maps and adjoints, on batches.

Conventions: ``T_ab`` is the pose of frame b in frame a, so ``p_a = T_ab @ p_b`` and
``T_ac = T_ab @ T_bc``; transforms are ``(..., 4, 4)``. Twists and screw axes are ``[ω; v]``
(angular part first, as in Lynch & Park, *Modern Robotics*, ch. 3), shape ``(..., 6)``; the
adjoint is ``[Ad_T] = [[R, 0], [[p] R, R]]``. All functions broadcast over leading dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import FloatArray, KinchainError, check_array, check_transform
from kinchain.lie import so3
from kinchain.lie.so3 import SMALL_ANGLE, _hat, _sinc_coeffs, _vee

__all__ = [
    "ad",
    "adjoint",
    "exp",
    "from_rp",
    "hat",
    "inv",
    "log",
    "prismatic_axis",
    "screw_axis",
    "vee",
]


def from_rp(R: ArrayLike, p: ArrayLike) -> FloatArray:
    """Assemble ``T = [[R, p], [0, 1]]`` from ``R (..., 3, 3)`` and ``p (..., 3)`` (broadcast)."""
    R = check_array(R, "R", (3, 3))
    p = check_array(p, "p", (3,))
    batch = _batch_shape(R=R.shape[:-2], p=p.shape[:-1])
    T = np.zeros((*batch, 4, 4), dtype=np.result_type(R, p))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def _batch_shape(**shapes: tuple[int, ...]) -> tuple[int, ...]:
    try:
        return tuple(np.broadcast_shapes(*shapes.values()))
    except ValueError:
        got = ", ".join(f"`{k}` {v}" for k, v in shapes.items())
        raise KinchainError(f"expected broadcastable batch shapes, got {got}") from None


def hat(V: ArrayLike) -> FloatArray:
    """The 4x4 matrix ``[V] = [[[ω], v], [0, 0]]`` of a twist ``V = [ω; v]`` (..., 6)."""
    V = check_array(V, "V", (6,))
    out = np.zeros((*V.shape[:-1], 4, 4), dtype=V.dtype)
    out[..., :3, :3] = _hat(V[..., :3])
    out[..., :3, 3] = V[..., 3:]
    return out


def vee(X: ArrayLike) -> FloatArray:
    """Inverse of `hat`: ``(..., 4, 4) -> (..., 6)`` as ``[ω; v]``."""
    X = check_array(X, "X", (4, 4))
    return np.concatenate([_vee(X[..., :3, :3]), X[..., :3, 3]], axis=-1)


def inv(T: ArrayLike) -> FloatArray:
    """Inverse of a transform, ``[[Rᵀ, -Rᵀ p], [0, 1]]`` (exact, no general matrix inverse)."""
    T = check_array(T, "T", (4, 4))
    return _inv(T)


def _inv(T: FloatArray) -> FloatArray:
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _exp(V: FloatArray) -> FloatArray:
    """exp of twists ``V θ`` (..., 6): ``R = exp([ω]), p = G v`` with
    ``G = I + B [ω] + C [ω]²``, ``B = (1 - cos θ)/θ²``, ``C = (θ - sin θ)/θ³``
    (Modern Robotics eq. 3.88 written for a non-unit ω = ω̂θ)."""
    w = V[..., :3]
    v = V[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    A, B = _sinc_coeffs(theta)
    small = theta < SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    C = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - np.sin(t)) / (t * t * t))
    W = _hat(w)
    W2 = W @ W
    eye = np.eye(3, dtype=V.dtype)
    R = eye + A[..., None, None] * W + B[..., None, None] * W2
    G = eye + B[..., None, None] * W + C[..., None, None] * W2
    out = np.zeros((*V.shape[:-1], 4, 4), dtype=V.dtype)
    out[..., :3, :3] = R
    out[..., :3, 3] = (G @ v[..., None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def exp(V: ArrayLike) -> FloatArray:
    """Matrix exponential ``e^[V]`` of twists ``V = [ω; v]`` (..., 6) (any magnitude).

    For a screw axis ``S`` and joint value ``θ`` call ``exp(S * θ)``.

    Examples
    --------
    >>> import numpy as np
    >>> T = exp([0.0, 0.0, np.pi / 2, 0.0, 0.0, 0.0])
    >>> np.round(T[:3, :3], 12) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    V = check_array(V, "V", (6,))
    return _exp(V)


def log(T: ArrayLike) -> FloatArray:
    """Logarithm of a transform as a twist ``[ω θ; v θ]`` with ``θ ∈ [0, π]``.

    ``ω θ = so3.log(R)`` (exact near 0 and π, see `kinchain.lie.so3.log`) and
    ``v θ = G⁻¹ p`` with ``G⁻¹ = I - [ω]/2 + D [ω]²``, ``D = (1 - (θ/2) cot(θ/2)) / θ²``
    (Modern Robotics eq. 3.92 for non-unit ω); D stays finite at θ = π (it diverges only at 2π).

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([0.1, -0.2, 0.3, 1.0, 2.0, 3.0])
    >>> bool(np.allclose(log(exp(V)), V))
    True
    """
    T = check_transform(T, "T")
    return _log(T)


def _log(T: FloatArray) -> FloatArray:
    w = so3._log(T[..., :3, :3])
    theta = np.linalg.norm(w, axis=-1)
    small = theta < SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    D = np.where(
        small,
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0,
        # Half-angle form: (θ/2) cot(θ/2) = θ sin θ / (2 (1 - cos θ)) without the rounding of
        # 1 - cos θ, whose relative error (~1e-16/θ²) the subtraction from 1 would amplify.
        (1.0 - 0.5 * t / np.tan(0.5 * t)) / (t * t),
    )
    W = _hat(w)
    Ginv = np.eye(3, dtype=T.dtype) - 0.5 * W + D[..., None, None] * (W @ W)
    v = (Ginv @ T[..., :3, 3, None])[..., 0]
    return np.concatenate([w, v], axis=-1)


def adjoint(T: ArrayLike) -> FloatArray:
    """The 6x6 adjoint ``[Ad_T] = [[R, 0], [[p] R, R]]`` (..., 6, 6), so ``V_a = [Ad_T_ab] V_b``."""
    T = check_array(T, "T", (4, 4))
    return _adjoint(T)


def _adjoint(T: FloatArray) -> FloatArray:
    R = T[..., :3, :3]
    out = np.zeros((*T.shape[:-2], 6, 6), dtype=T.dtype)
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., 3:, :3] = _hat(T[..., :3, 3]) @ R
    return out


def _adjoint_rows(T: FloatArray, S: FloatArray) -> FloatArray:
    """Screws (n, 6), one per row, seen from another frame: row i is ``[Ad_T] S_i`` (internal;
    T is one (4, 4) transform, no checks)."""
    return (_adjoint(T) @ S.T).T


def ad(V: ArrayLike) -> FloatArray:
    """The little adjoint ``[ad_V] = [[[ω], 0], [[v], [ω]]]`` (..., 6, 6) (Lie bracket)."""
    V = check_array(V, "V", (6,))
    W = _hat(V[..., :3])
    out = np.zeros((*V.shape[:-1], 6, 6), dtype=V.dtype)
    out[..., :3, :3] = W
    out[..., 3:, 3:] = W
    out[..., 3:, :3] = _hat(V[..., 3:])
    return out


def screw_axis(omega: ArrayLike, q: ArrayLike, h: ArrayLike = 0.0) -> FloatArray:
    """Screw axis ``S = [ω̂; -ω̂ × q + h ω̂]`` of a revolute (h = 0) or helical joint.

    Parameters
    ----------
    omega : array_like, shape (..., 3)
        Direction of the axis; normalised here (a zero vector is refused).
    q : array_like, shape (..., 3)
        Any point on the axis.
    h : array_like, shape (...)
        Pitch (m/rad).
    """
    omega = check_array(omega, "omega", (3,))
    q = check_array(q, "q", (3,))
    h = check_array(h, "h", ())
    _batch_shape(omega=omega.shape[:-1], q=q.shape[:-1], h=h.shape)
    norm = np.linalg.norm(omega, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise KinchainError("expected `omega` to be a non-zero axis direction, got a zero vector")
    w = omega / norm
    v = -np.cross(w, q) + h[..., None] * w
    return np.concatenate(np.broadcast_arrays(w, v), axis=-1)


def _screw_line(S: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """Axis line of one screw ``S = [ω; v]`` with ``|ω| = 1`` (internal; no checks): the unit
    direction ``ω̂ = ω / |ω|``, the point ``ω̂ × v`` of the line nearest the origin and the
    pitch ``h = ω̂ · v`` (the inverse of `screw_axis`)."""
    z = S[:3] / np.linalg.norm(S[:3])
    v = S[3:]
    return z, cross3(z, v), float(np.dot(z, v))


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a × b`` of two 3-vectors (internal): np.cross costs ~10x more for one pair, which
    adds up in per-joint loops over chains of 1e5 joints."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _foot(point: FloatArray, p: FloatArray, z: FloatArray) -> FloatArray:
    """Foot of the perpendicular from `point` to the line through `p` along unit `z`."""
    return p + z * np.dot(point - p, z)


def prismatic_axis(v: ArrayLike) -> FloatArray:
    """Screw axis ``S = [0; v̂]`` of a prismatic joint translating along `v` (normalised)."""
    v = check_array(v, "v", (3,))
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise KinchainError("expected `v` to be a non-zero direction, got a zero vector")
    u = v / norm
    return np.concatenate([np.zeros_like(u), u], axis=-1)
