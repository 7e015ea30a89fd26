"""Product-of-exponentials forward kinematics and Jacobians (reference numpy path), on batches.

Conventions: screws are rows ``[ω; v]`` of an ``(n, 6)`` array, expressed in the space frame
{s} (``S``) or in the end-effector frame {b} (``B = [Ad_{M⁻¹}] S``) at the home configuration;
``M = T_sb(0)``; joint values ``q`` have shape ``(..., n)`` (rad for revolute, m for prismatic).
Jacobians are ``(..., 6, n)`` with rows ``[ω; v]``. Formulas are those of Lynch & Park,
*Modern Robotics* (2017), eqs. 4.14 (space form), 4.16 (body form), 5.11 (J_s) and 5.18 (J_b).
When any argument is a torch tensor or JAX array the call goes to the differentiable
array-API twin in `kinchain.kinematics.autodiff` and returns that kind of array.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import FloatArray, check_array, check_transform
from kinchain.kinematics import autodiff
from kinchain.lie.se3 import _adjoint, _adjoint_rows, _exp, _inv

__all__ = [
    "fk_body",
    "fk_space",
    "jacobian_body",
    "jacobian_space",
    "joint_exponentials",
]


def _check_screws(S: Any, name: str) -> FloatArray:
    return check_array(S, name, (None, 6), batch=False)


def _check_home(M: Any) -> FloatArray:
    return check_transform(M, "M", batch=False)


def _check_q(q: Any, n: int, dtype: Any = None) -> FloatArray:
    return check_array(q, "q", (n,), dtype=dtype)


def joint_exponentials(S: FloatArray, q: FloatArray) -> FloatArray:
    """``e^{[S_i] q_i}`` for every joint: ``(..., n, 4, 4)`` (no input checks; internal)."""
    return _exp(S * q[..., :, None])


def fk_space(S: ArrayLike, M: ArrayLike, q: ArrayLike) -> FloatArray:
    """Space-form PoE: ``T_sb(q) = e^{[S_1] q_1} ⋯ e^{[S_n] q_n} M``.

    Parameters
    ----------
    S : array_like, shape (n, 6)
        Space screw axes, one row ``[ω; v]`` per joint.
    M : array_like, shape (4, 4)
        Home pose ``T_sb(0)``.
    q : array_like, shape (..., n)

    Returns
    -------
    ndarray, shape (..., 4, 4)

    Examples
    --------
    >>> import numpy as np
    >>> S = [[0, 0, 1, 0, 0, 0], [0, 0, 1, 0, -1, 0]]     # planar 2R, L1 = L2 = 1
    >>> M = np.eye(4); M[0, 3] = 2.0
    >>> np.round(fk_space(S, M, [np.pi / 2, 0.0])[:3, 3], 12) + 0.0
    array([0., 2., 0.])
    """
    if autodiff.is_tensor(S, M, q):
        return autodiff.fk_space(S, M, q)
    S = _check_screws(S, "S")
    M = _check_home(M)
    q = _check_q(q, S.shape[0])
    E = joint_exponentials(S, q)
    T = np.broadcast_to(M, (*q.shape[:-1], 4, 4))
    for i in range(S.shape[0] - 1, -1, -1):
        T = E[..., i, :, :] @ T
    return np.array(T, dtype=q.dtype, copy=True)


def fk_body(B: ArrayLike, M: ArrayLike, q: ArrayLike) -> FloatArray:
    """Body-form PoE: ``T_sb(q) = M e^{[B_1] q_1} ⋯ e^{[B_n] q_n}`` (shapes as `fk_space`)."""
    if autodiff.is_tensor(B, M, q):
        return autodiff.fk_body(B, M, q)
    B = _check_screws(B, "B")
    M = _check_home(M)
    q = _check_q(q, B.shape[0])
    E = joint_exponentials(B, q)
    T = np.broadcast_to(M, (*q.shape[:-1], 4, 4))
    for i in range(B.shape[0]):
        T = T @ E[..., i, :, :]
    return np.array(T, dtype=q.dtype, copy=True)


def jacobian_space(S: ArrayLike, q: ArrayLike) -> FloatArray:
    """Space Jacobian ``J_s(q)``: column i is ``[Ad_{e^{[S_1]q_1}⋯e^{[S_{i-1}]q_{i-1}}}] S_i``.

    Returns
    -------
    ndarray, shape (..., 6, n)
        ``V_s = J_s q̇``, the spatial twist ``[ω_s; v_s]`` of the end-effector.
    """
    if autodiff.is_tensor(S, q):
        return autodiff.jacobian_space(S, q)
    S = _check_screws(S, "S")
    q = _check_q(q, S.shape[0])
    n = S.shape[0]
    E = joint_exponentials(S, q)
    J = np.empty((*q.shape[:-1], 6, n), dtype=q.dtype)
    P = np.broadcast_to(np.eye(4, dtype=q.dtype), (*q.shape[:-1], 4, 4))
    for i in range(n):
        J[..., :, i] = (_adjoint(P) @ S[i])
        P = P @ E[..., i, :, :]
    return J


def jacobian_body(B: ArrayLike, q: ArrayLike) -> FloatArray:
    """Body Jacobian ``J_b(q)``: column i is ``[Ad_{e^{-[B_n]q_n}⋯e^{-[B_{i+1}]q_{i+1}}}] B_i``.

    Returns
    -------
    ndarray, shape (..., 6, n)
        ``V_b = J_b q̇``, the body twist of the end-effector in {b}.
    """
    if autodiff.is_tensor(B, q):
        return autodiff.jacobian_body(B, q)
    B = _check_screws(B, "B")
    q = _check_q(q, B.shape[0])
    n = B.shape[0]
    E = joint_exponentials(B, -q)
    J = np.empty((*q.shape[:-1], 6, n), dtype=q.dtype)
    P = np.broadcast_to(np.eye(4, dtype=q.dtype), (*q.shape[:-1], 4, 4))
    for i in range(n - 1, -1, -1):
        J[..., :, i] = (_adjoint(P) @ B[i])
        P = P @ E[..., i, :, :]
    return J


def body_screws(S: FloatArray, M: FloatArray) -> FloatArray:
    """``B_i = [Ad_{M⁻¹}] S_i`` for every row of S (internal; no checks)."""
    return _adjoint_rows(_inv(M), S)
