"""The kinematic calibration matrix Φ, analytically, and the pose residual (defined once).

Pose residual of one measurement (position and orientation, r = 6)::

    e = [ log(R_meas R_modelᵀ) ; p_meas - p_model ]          (rotation vector in {s}, then m)

and ``e = p_meas - p_model`` for position-only data (r = 3). Never Euler-angle differences.

Every parameter moves the model as a unit screw of a known frame: α and θ rotate about the x
or z axis of a frame, a and d translate along it, Hayati's β rotates about y, and the base and
tool corrections move along the axes of {0} and {b}. A rotation about the unit axis u through
the point c moves the tool with the space angular velocity u and the tool-origin velocity
``u × (p_b − c)``; a translation along u with velocity u. The column of Φ is this motion: its
first three rows the angular part, its last three the tool-origin velocity (this is the
adjoint-mapped unit twist ``[Ad_F] ê`` of the frame F, expressed at the tool point). For the
Gauss-Newton step the angular rows are multiplied by the inverse right Jacobian of SO(3) at
the current rotation error, which makes Φ the exact derivative ``-∂e/∂ζ`` (checked against
finite differences in the tests).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from kinchain._validation import FloatArray
from kinchain.calibration.model import KinematicModel
from kinchain.lie.so3 import _hat, _log

__all__ = ["calibration_matrix", "pose_error", "right_jacobian_inv"]


@lru_cache(maxsize=64)
def _layout(hayati: tuple[bool, ...]) -> dict[str, Any]:
    """Where each parameter's screw comes from, for the rows' Hayati flags `hayati` (the order
    of `KinematicModel.param_names`): per column the frame (0 = {0}, i + 1 = {i}, n + 1 = the
    tool {b}) and the axis (x, y, z: 0, 1, 2) of its direction, the frame of its point and
    whether it rotates; the Hayati β columns (direction and point combined from frame {i-1})."""
    n = len(hayati)
    uf, ua, cf, rot = [0, 0, 0, 0, 0, 0], [0, 1, 2, 0, 1, 2], [0] * 6, [True] * 3 + [False] * 3
    uf += [n + 1] * 6
    ua += [0, 1, 2, 0, 1, 2]
    cf += [n + 1] * 6
    rot += [True] * 3 + [False] * 3
    beta_rows, beta_cols = [], []
    for i in range(n):
        # a: translation along x_{i-1}; alpha: rotation about x_{i-1} through o_{i-1}
        uf += [i, i]
        ua += [0, 0]
        cf += [i, i]
        rot += [False, True]
        if hayati[i]:  # beta: about y of Rot(x, α_{i-1}) {i-1}, through o_{i-1} + a x_{i-1}
            beta_rows.append(i)
            beta_cols.append(len(uf))
            uf.append(i)
            ua.append(1)
            cf.append(i)
            rot.append(True)
        # d: translation along z_i; theta: rotation about z_i through o_i
        uf += [i + 1, i + 1]
        ua += [2, 2]
        cf += [i + 1, i + 1]
        rot += [False, True]
    rot_a = np.array(rot)
    out = {
        "uf": np.array(uf), "ua": np.array(ua), "cf": np.array(cf), "rot": rot_a, "trans": np.flatnonzero(~rot_a),
        "beta_rows": np.array(beta_rows, dtype=int), "beta_cols": np.array(beta_cols, dtype=int),
    }
    for v in out.values():
        v.setflags(write=False)  # shared by every call (cached)
    return out


def _columns(
    model: KinematicModel, q: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Axis directions U (l, N, 3), points C (l, N, 3) and rotation flags (N,) of every parameter,
    plus the tool poses; q is (l, n)."""
    return _columns_of(model, model.fk_all(q))


def _columns_of(
    model: KinematicModel, frames: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """`_columns` from the frames ``model.fk_all(q)`` (l, n + 2, 4, 4)."""
    lay = _layout(model.hayati)
    # the columns of every frame as rows: F[:, f, k] is axis k (x, y, z) of frame f, F[:, f, 3]
    # its origin
    F = np.swapaxes(frames[:, :, :3, :], -1, -2)
    U = F[:, lay["uf"], lay["ua"]]
    C = F[:, lay["cf"], 3]
    C[:, lay["trans"]] = 0.0
    hr, hc = lay["beta_rows"], lay["beta_cols"]
    if hc.size:
        ca, sa = np.cos(model.alpha)[hr, None], np.sin(model.alpha)[hr, None]
        Fp = F[:, hr]  # frames {i-1} of the Hayati rows
        U[:, hc] = Fp[:, :, 1] * ca + Fp[:, :, 2] * sa
        C[:, hc] = Fp[:, :, 3] + model.a[hr][:, None] * Fp[:, :, 0]
    return U, C, lay["rot"], frames[:, -1]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a × b`` over the last axis (3), the products and differences of `numpy.cross` in its
    order (so the same numbers) without its argument handling."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _matrix_of(
    cols: tuple[FloatArray, FloatArray, FloatArray, FloatArray], r: int, rot_err: FloatArray | None = None
) -> FloatArray:
    """`calibration_matrix`'s Φ from the parameter screws `cols` of `_columns` (which a caller
    that needs the tool poses too computes once)."""
    U, C, rot, Tb = cols
    pb = Tb[:, :3, 3]
    vel = np.where(rot[None, :, None], _cross(U, pb[:, None, :] - C), U)  # (l, N, 3)
    if r == 3:
        return np.swapaxes(vel, 1, 2)
    ang = np.where(rot[None, :, None], U, 0.0)
    if rot_err is not None:
        ang = ang @ np.swapaxes(right_jacobian_inv(rot_err), 1, 2)
    return np.concatenate([np.swapaxes(ang, 1, 2), np.swapaxes(vel, 1, 2)], axis=1)


def calibration_matrix(
    model: KinematicModel, q: FloatArray, *, r: int = 6, rot_err: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Φ (l, r, N) at joint values q (l, n), and the model tool poses (l, 4, 4).

    Rows: ``[angular (3); tool-origin velocity (3)]`` for r = 6, the last three for r = 3.
    With `rot_err` (l, 3), the current rotation errors, the angular rows are premultiplied by
    ``J_r⁻¹(rot_err)`` so that Φ = -∂e/∂ζ exactly.
    """
    q = np.asarray(q, dtype=float).reshape(-1, model.dof)
    cols = _columns(model, q)
    return _matrix_of(cols, r, rot_err), cols[3]


def right_jacobian_inv(phi: FloatArray) -> FloatArray:
    """``J_r⁻¹(φ) = I + ½[φ] + (1/θ² − (1 + cos θ)/(2 θ sin θ)) [φ]²`` (..., 3, 3), so that
    ``log(exp([φ]) exp([δ])) ≈ φ + J_r⁻¹(φ) δ``."""
    theta = np.linalg.norm(phi, axis=-1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    coef = np.where(
        small, 1.0 / 12.0 + theta**2 / 720.0, 1.0 / t**2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
    )
    W = _hat(phi)
    return np.eye(3) + 0.5 * W + coef[..., None, None] * (W @ W)


def pose_error(
    T_meas: FloatArray | None, p_meas: FloatArray, T_model: FloatArray, r: int
) -> FloatArray:
    """The residual e (l, r): ``[log(R_meas R_modelᵀ); p_meas − p_model]`` or the position part."""
    dp = p_meas - T_model[..., :3, 3]
    if r == 3:
        return dp
    assert T_meas is not None
    Rerr = T_meas[..., :3, :3] @ np.swapaxes(T_model[..., :3, :3], -1, -2)
    return np.concatenate([_log(Rerr), dp], axis=-1)
