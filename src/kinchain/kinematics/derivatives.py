"""Jacobians at any frame and their derivatives: the kinematic Hessian and J̇ (numpy, batched).

Kinds of Jacobian of a frame f moved by the first m joints (columns of later joints are zero):

- ``"space"``: ``V_s = J_s q̇``, the spatial twist ``[ω_s; v_s]`` (``v_s`` the velocity of the
  point of the moving body at the space origin). Column i is
  ``[Ad_{e^{[S_1]θ_1}⋯e^{[S_{i-1}]θ_{i-1}}}] S_i`` (Modern Robotics eq. 5.11) for i < m; it
  does not depend on the frame beyond m.
- ``"body"``: ``V_b = J_b q̇ = [Ad_{T_sf⁻¹}] J_s q̇``, the twist in the frame's own axes
  (pinocchio's LOCAL).
- ``"world"``: world-aligned axes at the frame's origin, ``[ω_s; ṗ_f]`` with
  ``ṗ_f = v_s + ω_s × p_f`` (pinocchio's LOCAL_WORLD_ALIGNED; RTB's ``jacob0``).

Kinematic Hessian ``H[..., :, i, j] = ∂J_i/∂θ_j`` (shape (..., 6, n, n)); closed forms from
the Lie bracket (Haviland & Corke, "Manipulator Differential Kinematics: Part I", IEEE RAM
2023; Lynch & Park eq. 5.11 differentiated):

- space: ``∂J_i/∂θ_j = ad(J_j) J_i`` for j < i, else 0;
- body: ``∂J_i/∂θ_j = ad(J_i) J_j`` for i < j, else 0;
- world: the space term with its linear part moved to ``p_f`` plus ``[0; ω_i × ṗ_j]``,
  ``ṗ_j`` the world column j's linear part.

The time derivative ``J̇ = Σ_j H[..., :, :, j] θ̇_j`` is formed in O(n) from cumulative twists
(space: ``J̇_i = ad(Σ_{j<i} J_j θ̇_j) J_i``; body: ``J̇_i = ad(J_i) Σ_{j>i} J_j θ̇_j``). With a
mimic coupling ``θ = A q + b``: ``J_q = J_θ A``, ``H_q = Aᵀ-contracted H_θ``, ``θ̇ = A q̇``.
Everything here works on the (compiled or numpy) space Jacobian and the frame pose; the
Hessian and J̇ algebra runs in the compiled ``_ckernels.jderiv`` loop when it is built (one
configuration at a time, the formulas above), else in the vectorised numpy code here (the
reference: ``backend="numpy"``).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics import _fast
from kinchain.lie.so3 import SMALL_ANGLE, _hat

__all__ = ["KINDS", "analytic_from_world", "hessian_from_space", "jdot_from_space", "space_to_kind"]

#: The kinds of Jacobian `kinchain.Chain.jacobian` gives.
KINDS = ("space", "body", "world")

#: A minimum-coordinate chart is flagged singular within this distance (rad) of its
#: singularity (the same tolerance as `kinchain.lie.coords.GIMBAL_TOL`).
SINGULAR_TOL = 1e-7


def check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise KinchainError(f"expected `kind` in {KINDS}, got {kind!r}")
    return kind


def _ad_apply(a: FloatArray, b: FloatArray) -> FloatArray:
    """``[ad_a] b = [ω_a × ω_b; v_a × ω_b + ω_a × v_b]`` on (..., 6) rows."""
    wa, va, wb, vb = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return np.concatenate([np.cross(wa, wb), np.cross(va, wb) + np.cross(wa, vb)], axis=-1)


def _rows(J: FloatArray) -> FloatArray:
    """(..., 6, n) -> (..., n, 6): columns as rows, for the twist algebra."""
    return np.swapaxes(J, -1, -2)


def shift_to_world(J: FloatArray, p: FloatArray) -> FloatArray:
    """The space Jacobian J (..., 6, n) turned, in place, into the world-aligned one of the
    point p (..., 3): ``ṗ = v_s + ω × p`` (Lynch & Park, *Modern Robotics*, sec. 5.1.1); one
    pass of elementwise products over the columns (no temporaries of the whole Jacobian)."""
    w0, w1, w2 = J[..., 0, :], J[..., 1, :], J[..., 2, :]
    px, py, pz = p[..., 0, None], p[..., 1, None], p[..., 2, None]
    J[..., 3, :] += w1 * pz - w2 * py
    J[..., 4, :] += w2 * px - w0 * pz
    J[..., 5, :] += w0 * py - w1 * px
    return J


def space_to_kind(Js: FloatArray, T: FloatArray, kind: str) -> FloatArray:
    """The space Jacobian Js (..., 6, n) of a frame at pose T (..., 4, 4) as `kind`."""
    if kind == "space":
        return Js
    Jw = shift_to_world(np.array(Js, dtype=np.result_type(Js, T), copy=True), T[..., :3, 3])
    if kind == "world":
        return Jw
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return np.concatenate([Rt @ Jw[..., :3, :], Rt @ Jw[..., 3:, :]], axis=-2)


def _kernel(backend: str | None) -> Any:
    """The compiled module when `backend` (as in `Chain.fk`) asks for it and it has `jderiv`."""
    ck = _fast._ck
    if ck is None or not hasattr(ck, "jderiv") or backend == "numpy" or (backend is None and not _fast.ENABLED):
        return None
    return ck


def _compiled(ck: Any, Js: FloatArray, T: FloatArray, qd: FloatArray | None, kind: str) -> FloatArray:
    batch, n = Js.shape[:-2], Js.shape[-1]
    J64 = np.ascontiguousarray(Js, dtype=np.float64)
    T64 = np.ascontiguousarray(T if T.shape[:-2] == batch else np.broadcast_to(T, (*batch, 4, 4)), dtype=np.float64)
    q64 = None
    if qd is not None:
        q64 = np.ascontiguousarray(qd if qd.shape[:-1] == batch else np.broadcast_to(qd, (*batch, n)),
                                   dtype=np.float64)
    out = np.empty((*batch, 6, n, n) if qd is None else (*batch, 6, n))
    ck.jderiv(J64, T64, q64, KINDS.index(kind), out)
    return out.astype(Js.dtype, copy=False)


def hessian_from_space(Js: FloatArray, T: FloatArray, kind: str, backend: str | None = "numpy") -> FloatArray:
    """Kinematic Hessian (..., 6, n, n), ``H[..., :, i, j] = ∂J_i/∂θ_j``, of the `kind`
    Jacobian, from the frame's space Jacobian Js (..., 6, n; zero columns past the frame)
    and its pose T (..., 4, 4). `backend` other than 'numpy': the compiled loop
    (``_ckernels.jderiv``, the same formulas per configuration) when built."""
    ck = _kernel(backend)
    if ck is not None:
        return _compiled(ck, Js, T, None, kind)
    n = Js.shape[-1]
    J = Js if kind == "space" else space_to_kind(Js, T, "body" if kind == "body" else "space")
    C = _rows(J)  # (..., n, 6)
    ci = C[..., :, None, :]  # index i
    cj = C[..., None, :, :]  # index j
    if kind == "body":
        H = _ad_apply(ci, cj) * np.triu(np.ones((n, n), dtype=J.dtype), 1)[..., None]  # i < j
    else:
        H = _ad_apply(cj, ci) * np.tril(np.ones((n, n), dtype=J.dtype), -1)[..., None]  # j < i
        if kind == "world":
            p = T[..., None, None, :3, 3]
            Cw = _rows(space_to_kind(Js, T, "world"))
            lin = H[..., 3:] + np.cross(H[..., :3], p) + np.cross(Cw[..., :, None, :3], Cw[..., None, :, 3:])
            H = np.concatenate([H[..., :3], lin], axis=-1)
    return np.moveaxis(H, -1, -3)


def jdot_from_space(
    Js: FloatArray, T: FloatArray, thetadot: FloatArray, kind: str, backend: str | None = "numpy"
) -> FloatArray:
    """``J̇ = Σ_j ∂J/∂θ_j θ̇_j`` (..., 6, n) of the `kind` Jacobian, in O(n) (see module doc);
    `backend` as in `hessian_from_space`."""
    ck = _kernel(backend)
    if ck is not None:
        return _compiled(ck, Js, T, thetadot, kind)
    J = Js if kind == "space" else space_to_kind(Js, T, "body" if kind == "body" else "space")
    C = _rows(J)
    V = C * thetadot[..., :, None]  # J_j θ̇_j
    if kind == "body":
        after = np.cumsum(V[..., ::-1, :], axis=-2)[..., ::-1, :] - V  # Σ_{j>i}
        D = _ad_apply(C, after)
    else:
        before = np.cumsum(V, axis=-2) - V  # Σ_{j<i}
        D = _ad_apply(before, C)
        if kind == "world":
            p = T[..., None, :3, 3]
            Cw = _rows(space_to_kind(Js, T, "world"))
            pdot = np.sum(Cw[..., 3:] * thetadot[..., :, None], axis=-2)  # ṗ_f
            lin = D[..., 3:] + np.cross(D[..., :3], p) + np.cross(Cw[..., :3], pdot[..., None, :])
            D = np.concatenate([D[..., :3], lin], axis=-1)
    return _rows(D)


# ---------------------------------------------------------------------------- analytic Jacobians
def _axis_rot(axis: int, ang: FloatArray) -> FloatArray:
    c, s = np.cos(ang), np.sin(ang)
    R = np.zeros((*ang.shape, 3, 3), dtype=ang.dtype)
    a, b = (axis + 1) % 3, (axis + 2) % 3
    R[..., axis, axis] = 1.0
    R[..., a, a], R[..., a, b], R[..., b, a], R[..., b, b] = c, -s, s, c
    return R


def euler_rate_matrix(angles: FloatArray, seq: str) -> FloatArray:
    """``E`` (..., 3, 3) with ``ω_s = E φ̇`` for Euler angles of sequence `seq` (the angles
    in the order of the letters, as `kinchain.lie.coords`): intrinsic ``"IJK"``
    (``R = R_I R_J R_K``): ``E = [e_I, R_I e_J, R_I R_J e_K]``; extrinsic ``"ijk"``
    (``R = R_k R_j R_i``): ``E = [R_k R_j e_i, R_k e_j, e_k]``."""
    ax = ["xyz".index(ch) for ch in seq.lower()]
    eye = np.eye(3)
    R0, R1, R2 = (_axis_rot(ax[i], angles[..., i]) for i in range(3))
    if seq.isupper():
        cols = [np.broadcast_to(eye[ax[0]], angles.shape), (R0 @ eye[ax[1]]), (R0 @ R1 @ eye[ax[2]])]
    else:
        cols = [(R2 @ R1 @ eye[ax[0]]), (R2 @ eye[ax[1]]), np.broadcast_to(eye[ax[2]], angles.shape)]
    return np.stack(cols, axis=-1)


def analytic_from_world(
    Jw: FloatArray, T: FloatArray, rep: str, seq: str | None
) -> tuple[FloatArray, np.ndarray]:
    """Analytic Jacobian ``ẋ = J_a q̇`` of ``x = coords_from_pose(T, rep, seq=seq)`` =
    ``[φ; p]`` from the world-aligned Jacobian Jw (..., 6, n) and the pose T; returns
    ``(J_a (..., k + 3, n), singular (...))``. Rows of singular configurations are NaN."""
    from kinchain.lie import coords

    w, v = Jw[..., :3, :], Jw[..., 3:, :]
    R = T[..., :3, :3]
    batch = T.shape[:-2]
    if rep in ("quat", "quat_xyzw"):
        # q̇ = ½ [0; ω_s] ⊗ q  for q = (q0, u):  q̇ = ½ [-uᵀ; q0 I - [u]] ω_s
        qt = coords.quat_from_matrix(R)
        q0, u = qt[..., 0], qt[..., 1:]
        Q = np.concatenate([-u[..., None, :], q0[..., None, None] * np.eye(3) - _hat(u)], axis=-2)
        phi = 0.5 * (Q @ w)
        if rep == "quat_xyzw":
            phi = np.concatenate([phi[..., 1:, :], phi[..., :1, :]], axis=-2)
        singular = np.zeros(batch, dtype=bool)
    elif rep == "rotvec":
        # ṙ = J_l(r)⁻¹ ω_s, J_l⁻¹ = I - [r]/2 + D [r]², D = (1 - (θ/2)cot(θ/2))/θ²
        # (left Jacobian of SO(3); the coefficient of kinchain.lie.se3.log's G⁻¹).
        r = coords.rotvec_from_matrix(R)
        th = np.linalg.norm(r, axis=-1)
        small = th < SMALL_ANGLE
        t = np.where(small, 1.0, th)
        t2 = th * th
        D = np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0, (1.0 - 0.5 * t / np.tan(0.5 * t)) / (t * t))
        W = _hat(r)
        Jinv = np.eye(3) - 0.5 * W + D[..., None, None] * (W @ W)
        phi = Jinv @ w
        singular = np.pi - th < SINGULAR_TOL  # the chart wraps (r and -r) at θ = π
    elif rep in ("euler", "rpy"):
        s = "xyz" if rep == "rpy" else seq
        assert s is not None
        ang, singular = coords.euler_from_matrix(R, s, return_gimbal_lock=True)
        E = euler_rate_matrix(ang, s)
        E = np.where(singular[..., None, None], np.eye(3), E)
        phi = np.asarray(np.linalg.solve(E, w), dtype=float)
        phi = np.asarray(np.where(singular[..., None, None], np.nan, phi), dtype=float)
    else:  # checked by the caller
        raise KinchainError(f"unknown representation {rep!r}")
    return np.concatenate([phi, v], axis=-2).astype(Jw.dtype, copy=False), np.asarray(singular)


def warn_singular(singular: np.ndarray, rep: str) -> None:
    if np.any(singular):
        from kinchain.lie.coords import GimbalLockWarning

        what = "gimbal lock" if rep in ("euler", "rpy") else "the chart's wrap at θ = π"
        warnings.warn(
            f"analytic Jacobian ({rep}): {int(np.sum(singular))} configuration(s) at {what}; "
            "their orientation rows are NaN (euler/rpy) or the chart is discontinuous there (rotvec)",
            GimbalLockWarning,
            stacklevel=3,
        )


def check_rep(rep: str, seq: str | None) -> None:
    from kinchain.lie.coords import _check_rep, _check_seq

    _check_rep(rep, seq)
    if rep == "euler":
        _check_seq(seq)  # type: ignore[arg-type]


def couple_hessian(H: FloatArray, A: FloatArray | None) -> FloatArray:
    """``H_q[..., :, i, j] = Σ_kl A_ki H_θ[..., :, k, l] A_lj``."""
    if A is None:
        return H
    return np.einsum("ki,...akl,lj->...aij", A, H, A, optimize=True)
