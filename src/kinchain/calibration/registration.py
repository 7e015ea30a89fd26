"""Closed-form registration: where the measurement frame is, and where the measured point (or
frame) sits on the tool, before any iterative fit.

A tracker or motion-capture system stands wherever there is room: its frame {m} may be metres
from the robot's frame {0} and in any orientation. With the model's chain ``F(q) = T_0n(q)``
(base and tool left out) the measurements are

- points: ``p_m = R_X (R_F(q) u + p_F(q)) + t_X``, with ``X = T_m0`` unknown and the point's
  position ``u`` in the flange frame {n} unknown (the tool point);
- poses:  ``T_m = X F(q) Y``, with ``Y = T_nb`` unknown too (the classic AX = YB problem).

Both are solved without a starting guess:

- points: the equation is linear in ``(R_X, t_X, Z)`` with ``Z_{ijk} = R_X[i, j] u_k``: each
  coordinate i of p_m has the same regressor ``[p_F; 1; vec R_F]`` (13 columns), so one
  least-squares solve gives all three; ``R_X`` is then the nearest rotation and ``u`` follows
  from Z. (The same lifting of a bilinear problem to a linear one as in hand-eye
  calibration: Tsai & Lenz 1989; Shah 2013.) Alternating exact steps (Kabsch/Horn for
  ``X`` given u: Horn 1987, Umeyama 1991; the mean of ``R_F^T (R_X^T (p_m − t_X) − p_F)`` for u
  given X) then converge to the least-squares optimum;
- poses: ``R_m R_Y^T = R_X R_F`` is linear and homogeneous in ``(vec R_X, vec R_Y^T)``; the
  right singular vector of the smallest singular value of the stacked Kronecker system gives
  both up to scale (Shah 2013, "Solving the robot-world/hand-eye calibration problem using
  the Kronecker product"); then the translations are one linear least-squares solve, and
  alternating exact rotation and translation steps polish the result.

The result is equivariant: data moved rigidly by G gives ``X ← G X`` and the same tool to
rounding, so the calibration that starts from it does not depend on where {m} is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import KinematicModel
from kinchain.lie.so3 import _exp as _so3_exp
from kinchain.lie.so3 import normalize

__all__ = ["Registration", "register", "register_planes"]


@dataclass(frozen=True, eq=False)
class Registration:
    """Where the measurement frame and the measured tool point (or frame) are.

    Attributes
    ----------
    model : KinematicModel
        The input model with ``base = T_m0`` (frame {0} in the measurement frame) and the tool
        replaced: its translation (points) or the whole ``T_nb`` (poses).
    base : ndarray (4, 4)
        ``T_m0``.
    tool : ndarray (4, 4)
        ``T_nb`` (for points, the rotation is the input model's).
    pos_rms, rot_rms : float
        Residual RMS after registration (m; rad or None for points).
    method : str
    """

    model: KinematicModel
    base: FloatArray
    tool: FloatArray
    pos_rms: float
    rot_rms: float | None
    method: str

    def __repr__(self) -> str:
        p = self.base[:3, 3]
        rot = "" if self.rot_rms is None else f", rot RMS {np.degrees(self.rot_rms):.4g} deg"
        return (
            f"Registration(T_m0 origin [{p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}] m, "
            f"pos RMS {self.pos_rms * 1e3:.4g} mm{rot}, {self.method})"
        )


def _chain_poses(model: KinematicModel, q: FloatArray) -> FloatArray:
    """``F(q) = T_0n(q)``: the chain without base and tool, (l, 4, 4)."""
    bare = model._made(base=np.eye(4), tool=np.eye(4)) if isinstance(model, KinematicModel) else model.replace(
        base=np.eye(4), tool=np.eye(4))
    return bare.fk(q)


def _kabsch(P: FloatArray, Q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """R, t minimising Σ‖R P_i + t − Q_i‖² (Horn 1987 / Umeyama 1991, no scale)."""
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    H = (P - cp).T @ (Q - cq)
    R = normalize(H.T)
    return R, cq - R @ cp


def _point_cost(R: FloatArray, t: FloatArray, u: FloatArray, F: FloatArray, p: FloatArray) -> float:
    pred = (F[:, :3, :3] @ u + F[:, :3, 3]) @ R.T + t
    return float(np.sum((pred - p) ** 2))


def _points(
    F: FloatArray, p: FloatArray, u0: FloatArray, iters: int = 500
) -> tuple[FloatArray, FloatArray, FloatArray, str]:
    """Best (R_X, t_X, u) for points (see the module docstring)."""
    l = F.shape[0]
    RF, pF = F[:, :3, :3], F[:, :3, 3]
    starts: list[tuple[FloatArray, str]] = [(np.asarray(u0, dtype=float), "Kabsch from the nominal tool point")]
    A = np.concatenate([pF, np.ones((l, 1)), RF.reshape(l, 9)], axis=1)  # (l, 13)
    if l >= 13:
        sol, *_ = np.linalg.lstsq(A, p, rcond=None)  # (13, 3): rows = regressor, cols = i
        s = np.linalg.svd(A, compute_uv=False)
        if s[-1] > 1e-9 * s[0]:
            Rx = normalize(sol[:3].T)
            Z = sol[4:].reshape(3, 3, 3)  # [j, k, i] = R_X[i, j] u_k
            u = np.einsum("ij,jki->k", Rx, Z) / 3.0
            starts.insert(0, (u, "linear (lifted) least squares"))
    best: tuple[float, FloatArray, FloatArray, FloatArray, str] | None = None
    for u, how in starts:
        R: Any = np.eye(3)
        t: Any = np.zeros(3)
        prev = np.inf
        for _ in range(iters):
            R, t = _kabsch(RF @ u + pF, p)
            u = np.mean(np.einsum("lji,lj->li", RF, (p - t) @ R - pF), axis=0)
            c = _point_cost(R, t, u, F, p)
            if prev - c <= 1e-15 * max(prev, 1e-300):
                break
            prev = c
        R, t = _kabsch(RF @ u + pF, p)
        c = _point_cost(R, t, u, F, p)
        if best is None or c < best[0]:
            best = (c, R, t, u, how)
    assert best is not None
    return best[1], best[2], best[3], best[4]


def _poses(F: FloatArray, Tm: FloatArray) -> tuple[FloatArray, FloatArray, str]:
    """Best X = T_m0 and Y = T_nb for full poses (see the module docstring)."""
    l = F.shape[0]
    RF, Rm = F[:, :3, :3], Tm[:, :3, :3]
    I3 = np.eye(3)
    # vec (column-major) identities: vec(A B) = (Bᵀ ⊗ I) vec A = (I ⊗ A) vec B.
    rows = [np.concatenate([np.kron(I3, Rm[k]), -np.kron(RF[k].T, I3)], axis=1) for k in range(l)]
    K = np.concatenate(rows, axis=0)  # (9 l, 18): unknowns [vec(R_Yᵀ); vec(R_X)]
    v = np.linalg.svd(K)[2][-1]
    RYt = v[:9].reshape(3, 3, order="F")
    RX = v[9:].reshape(3, 3, order="F")
    if np.linalg.det(RX) < 0:
        RX, RYt = -RX, -RYt
    RX, RY = normalize(RX), normalize(RYt.T)
    for _ in range(200):  # alternate exact steps on Σ‖R_m − R_X R_F R_Y‖²
        RX_new = normalize(np.einsum("lij,lkj->ik", Rm, RF @ RY))
        RY_new = normalize(np.einsum("lji,ljk->ik", RX_new @ RF, Rm))
        done = np.abs(RX_new - RX).max() < 1e-15 and np.abs(RY_new - RY).max() < 1e-15
        RX, RY = RX_new, RY_new
        if done:
            break
    # p_m = R_X R_F p_Y + R_X p_F + p_X: linear in (p_X, p_Y).
    A = np.concatenate([np.tile(I3, (l, 1, 1)), RX @ RF], axis=2).reshape(3 * l, 6)
    b = (Tm[:, :3, 3] - F[:, :3, 3] @ RX.T).reshape(-1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = RX, sol[:3]
    Y = np.eye(4)
    Y[:3, :3], Y[:3, 3] = RY, sol[3:]
    return X, Y, "Kronecker (AX = YB) least squares"


def _points_as_poses(p: FloatArray) -> FloatArray:
    T = np.tile(np.eye(4), (p.shape[0], 1, 1))
    T[:, :3, 3] = p
    return T


def register(
    model: KinematicModel, meas: Measurements, *, base: bool = True, tool: bool = True
) -> Registration:
    """Estimate the measurement frame (``T_m0``) and the tool in closed form.

    Parameters
    ----------
    model : KinematicModel
        The nominal model; its base and tool are replaced, its joint parameters kept.
    meas : Measurements
        Points (position only) or full poses; at least 3 poses.
    base, tool : bool
        Which of the two to estimate; the other keeps the model's value (the tool fixed: a
        Kabsch/Horn fit of the model's tool points or poses; the base fixed: the tool alone by
        linear least squares).

    Returns
    -------
    Registration
    """
    if not isinstance(model, KinematicModel):
        raise KinchainError(f"expected `model` to be a KinematicModel, got {type(model).__name__}")
    if meas.n_poses < 3:
        raise KinchainError(f"{meas.source}: registration needs at least 3 poses, got {meas.n_poses}")
    F = _chain_poses(model, meas.q)
    X: Any = np.array(model.base, copy=True)
    Y: Any = np.array(model.tool, copy=True)
    if base and tool:
        if meas.rotation is None:
            R, t, u, how = _points(F, meas.position, model.tool[:3, 3])
            X[:3, :3], X[:3, 3] = R, t
            Y[:3, 3] = u
        else:
            X, Y, how = _poses(F, meas.poses)
    elif base:
        # T_m0 F Y = T_m: Kabsch/Horn on the model's tool points (or on the frames' origins
        # and axes for poses: the rotation is the mean of R_m (R_F R_Y)ᵀ).
        FY = F @ Y
        if meas.rotation is None:
            X[:3, :3], X[:3, 3] = _kabsch(FY[:, :3, 3], meas.position)
        else:
            X[:3, :3] = normalize(np.einsum("lij,lkj->ik", meas.poses[:, :3, :3], FY[:, :3, :3]))
            X[:3, 3] = np.mean(meas.position - FY[:, :3, 3] @ X[:3, :3].T, axis=0)
        how = "Kabsch/Horn with the tool held"
    elif tool:
        # X F Y = T_m with X known: Y = mean of (X F)⁻¹ T_m (nearest rotation for poses).
        XF_inv = np.linalg.inv(X @ F)
        Ys = XF_inv @ (meas.poses if meas.rotation is not None else _points_as_poses(meas.position))
        Y[:3, 3] = Ys[:, :3, 3].mean(axis=0)
        if meas.rotation is not None:
            Y[:3, :3] = normalize(Ys[:, :3, :3].sum(axis=0))
        how = "least squares with the base held"
    else:
        how = "none (base and tool held)"
    reg = model._made(base=np.array(X, dtype=float), tool=np.array(Y, dtype=float))  # (X, Y: the result's own)
    T = reg.fk(meas.q)
    pos_rms = float(np.sqrt(np.mean(np.sum((T[:, :3, 3] - meas.position) ** 2, axis=1))))
    rot_rms = None
    if meas.rotation is not None:
        from kinchain.calibration.regressor import pose_error

        e = pose_error(meas.poses, meas.position, T, 6)
        rot_rms = float(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1))))
    return Registration(model=reg, base=X, tool=Y, pos_rms=pos_rms, rot_rms=rot_rms, method=how)


def register_planes(model: KinematicModel, q: FloatArray, normals: FloatArray, offsets: FloatArray) -> Registration:
    """The measurement frame ``T_m0`` from tool points on known planes, in closed form.

    Each contact i on the plane ``nᵢᵀ p = cᵢ`` (measurement frame) gives one equation
    ``nᵢᵀ (R_X p₀ᵢ + t_X) = cᵢ`` with ``p₀ᵢ`` the model's tool point in {0}: linear in the 12
    numbers of ``(R_X, t_X)`` when R_X is treated as a general matrix (``nᵢᵀ R p = (p ⊗ n)ᵀ
    vec R``). One least-squares solve, the nearest rotation (SVD), then t_X again by least
    squares with R_X fixed, then Gauss-Newton steps on the rigid motion. Needs the normals to
    span 3-D and 12 independent contacts; the tool point is the model's (the fit refines it).
    """
    q = np.asarray(q, dtype=float)
    n = np.asarray(normals, dtype=float)
    c = np.asarray(offsets, dtype=float)
    if len(q) < 12 or np.linalg.matrix_rank(n, tol=1e-6) < 3:
        raise KinchainError(
            "registration from planes needs at least 12 contacts on 3 planes whose normals span 3-D"
        )
    p0 = (_chain_poses(model, q) @ model.tool)[:, :3, 3]
    # Row i: [vec(n pᵀ) (9, row-major R), n (3)] · [vec R; t] = c
    M = np.concatenate([np.einsum("mi,mj->mij", n, p0).reshape(-1, 9), n], axis=1)
    sol, _, rank, _ = np.linalg.lstsq(M, c, rcond=None)
    if rank < 12:
        raise KinchainError("the plane contacts do not determine the measurement frame (rank < 12)")
    R = normalize(sol[:9].reshape(3, 3))
    t = np.linalg.lstsq(n, c - np.einsum("mi,ij,mj->m", n, R, p0), rcond=None)[0]
    # The lifted solve ignores that R is a rotation; a few Gauss-Newton steps on the rigid
    # motion itself (R ← exp([ω]) R, t ← t + δt; ∂(nᵀ R p)/∂ω = ((R p) × n)ᵀ) polish it.
    for _ in range(20):
        Rp = p0 @ R.T
        r = c - np.einsum("mi,mi->m", n, Rp + t)
        J = np.concatenate([np.cross(Rp, n), n], axis=1)
        d = np.linalg.lstsq(J, r, rcond=None)[0]
        R = _so3_exp(d[:3]) @ R
        t = t + d[3:]
        if np.linalg.norm(d) < 1e-14:
            break
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, t
    reg = model.replace(base=X)
    p = reg.fk(q)[:, :3, 3]
    res = c - np.einsum("mi,mi->m", n, p)
    return Registration(
        model=reg, base=X, tool=np.array(model.tool, copy=True), pos_rms=float(np.sqrt(np.mean(res**2))),
        rot_rms=None, method="linear least squares on the plane equations, nearest rotation",
    )
