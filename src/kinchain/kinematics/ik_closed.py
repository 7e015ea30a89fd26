"""Every inverse-kinematics solution, in closed form where the geometry allows it.

Conventions as in `kinchain.kinematics.ik`: SI units and radians, targets ``T_sd`` (..., 4, 4)
of the end-effector in {s} (or positions (..., 3) for a 3R, 4R or 5R chain). The geometry is read from the
chain itself (its joint lines at home: direction ω_i and a point P_i of each screw
``S_i = [ω_i; -ω_i × P_i]``), never from a robot's name.

Classes (joints numbered from 1 in the text, from 0 in the code):

* ``spherical wrist``: 6R whose axes 4, 5, 6 meet in one point W (Pieper, "The kinematics of
  manipulators under computer control", PhD thesis, Stanford, 1968), with a first
  three joints that the subproblems below solve: axes 2 ∥ 3 (the OPW family: ABB, KUKA, Fanuc,
  Stäubli, PUMA, with any offsets and a tilted mount), axes 1 ∩ 2, axes 2 ∩ 3, or axes 1 ∥ 2.
  Up to 4 positions of the first three joints (the wrist point W is moved by them only) times
  2 wrists: 8 solutions.
* ``three parallel axes``: 6R whose axes 2, 3, 4 are parallel and axes 5, 6 meet (UR, Doosan,
  Techman types): up to 8 solutions.
* ``S-R-S``: 7R whose axes 1, 2, 3 meet in the shoulder S and axes 5, 6, 7 in the wrist W (KUKA
  iiwa; the Kinova Gen3's 6 mm shoulder offsets put it near the class): for each arm angle
  ψ (the rotation of the elbow point about the line S-W, from the plane that holds that line
  and axis 1) up to 8 solutions.
* ``3R position``: a 3R chain and a position target, by the first three joints' subproblems
  (up to 4 solutions).
* ``4R position``, ``5R position``: a 4R or 5R chain and a position target, a family of
  solutions (of dimension n - 3) with free parameters (`ClosedForm.free_names`, input `free`,
  `sweep_free`): a core of consecutive joints is solved in closed form, every other joint is
  a free parameter at a given value (those before the core move the target back, those after
  it move the point; a trailing joint whose axis passes through the point does not move it).
  The core: three joints of a 3R case, or a joint and three parallel ones (or three parallel
  and a last one), whose tool pitch (the signed sum of the parallel angles: the rotation of
  the link after them about their direction, from home) is a free parameter too: the base-yaw
  + three-pitch arms (OpenManipulator-X, Dobot-like; with a wrist roll, WidowX/ReactorX
  5-DOF, SO-100/Koch-like). The pitch core: q_a from the component along the parallel
  direction (which they keep), then the planar motion of rotation R(h, φ) that takes the
  point to its target fixes where a point of the last parallel axis goes: the two-link
  subproblem (subproblem 3, then 1), and the last parallel joint from φ. Up to 4 solutions per
  value of the free parameters; the refinement steps in the span that keeps them.

The method (Paden–Kahan subproblems, as presented by Murray, Li & Sastry, *A Mathematical
Introduction to Robotic Manipulation*, 1994, §3.2.2, and the subproblem 4 of Elias & Wen,
"IK-Geo: Unified robot inverse kinematics using subproblem decomposition", arXiv:2211.05737,
2022): every step is one of

* subproblem 1: the angle θ that rotates a vector p about a unit axis k onto q
  (``θ = atan2(k·(p × q), p·q - (k·p)(k·q))``);
* the cosine equation ``h·R(k, θ) p = d``, i.e. ``A cos(θ - φ) = d - (h·k)(k·p)``, with two
  roots ``φ ± acos(...)`` (Elias & Wen's subproblem 4; Paden–Kahan's subproblem 3, the
  rotation that puts a point at a distance δ from another, is the case ``h = q - c``,
  ``d = (|p|² + |q|² - δ²) / 2``; their subproblem 2, two rotations about intersecting axes,
  is the cosine equation for the second angle followed by subproblem 1 for the first).

Each root choice is one branch: a solution is indexed by its slot ``4 s + 2 e + w`` (shoulder,
elbow and wrist root), and the root's margin ``sqrt(1 - (c/A)²)`` (zero where the two roots
meet) flags the singularities. The candidates are refined on the true chain by Gauss–Newton
steps with the geometric Jacobian (as `kinchain.kinematics.ik`) until the residual is below
1e-12, wrapped into the joint limits (each 2π copy within them a separate solution), filtered,
de-duplicated and sorted by their distance to a reference configuration.

The classes of pose targets also run in the compiled kernel (the C extension, when it is built
and the compiled backend is on, as for `Chain.ik`): the same subproblem chain operation by
operation, one target at a time, then the seeds, refinement, filtering, de-duplication, 2π
copies and sorting too, batches split over the kernels' threads: ``closed6`` (the exact 6R
classes), ``closed6_cal`` (6R chains near a class: the self-motion and numerical seeds below)
and ``srs7`` (S-R-S chains, exact or near the class, with the arm angle in the refinement).
The numpy code here is the reference and the fallback (tests/test_ik_closed.py checks that
both give the same solutions; at an exactly singular target, the representative of a
singular continuum may differ, each verified by FK).

A chain whose axes nearly but not exactly satisfy a class (a calibrated model: β, small
offsets) is solved on its idealised geometry (the axes moved onto a common point or made
parallel, the smallest change) and the solutions are refined on the true chain; the result
says how far the geometry is from the class. Near a singularity the true chain's roots move
much more than the geometry, so there the candidates are completed by seeds along the singular
self-motion (`WRIST_SHIFTS`; for three parallel axes q6 + Δ with the planar arm re-solved,
`_parallel_wrist_seeds`) and, for 6R targets near a shoulder or elbow singularity, by the
numerical solver from `NUMERIC_SEEDS` seeds. For S-R-S chains the arm angle is a seventh
equation of the refinement, so that the refined solutions keep it (dropped only where an
exact chain's elbow is straight: there the arm angle has no meaning). A chain in no class is
solved by the numerical solver from many seeds, the converged solutions clustered, and the
result says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, check_array, check_transform
from kinchain.kinematics import ik as _ik
from kinchain.kinematics.ik_geometry import (
    ClosedForm,
    _cross,
    _null_basis,
    _parallel_dev,
    _perp,
    closed_form,
)

if TYPE_CHECKING:
    from kinchain.kinematics.chain import Chain

__all__ = ["ClosedForm", "IKAllResult", "arm_angle", "closed_form", "ik_all", "ik_branch", "sweep_arm_angle",
           "sweep_free"]

#: A root margin (|sin| of the distance between the two roots of a subproblem) below this
#: flags the configuration as singular for that subproblem.
SINGULAR_TOL = 1e-6
#: A cosine equation whose ratio exceeds 1 by up to this still gives (mirrored) candidate
#: roots: the refinement on the true chain decides (calibrated chains near a boundary of reach).
ROOT_SLACK = 5e-2
#: Solutions closer than this (rad, m; largest joint difference, revolute joints modulo 2π)
#: are one.
DUPLICATE_TOL = 1e-7
FLAG_NAMES = ("shoulder", "elbow", "wrist")
#: (angles or candidates, ok, margins) and (θ1, θ2, ok, margin) of the subproblems and solvers.
_Roots = tuple[FloatArray, np.ndarray, FloatArray]
_Roots2 = tuple[FloatArray, FloatArray, np.ndarray, FloatArray]
#: q, count, flags, branch, position and rotation errors of the padded result.
_Assembled = tuple[FloatArray, np.ndarray, np.ndarray, np.ndarray, FloatArray, FloatArray]
TWO_PI = 2 * math.pi


# ------------------------------------------------------------------------------ result
@dataclass(frozen=True, eq=False)
class IKAllResult:
    """All solutions of `ik_all` for a batch of targets of shape ``batch``.

    Attributes
    ----------
    q : ndarray (*batch, K, dof)
        The solutions of each target, sorted by their distance to the reference configuration,
        padded with NaN after ``count`` (K is the largest count in the batch; for one target
        ``q[:count]`` is all of them).
    count : ndarray of int (*batch,)
        Solutions per target.
    flags : dict of str to ndarray of bool (*batch, K)
        ``shoulder``, ``elbow``, ``wrist``: the solution is (within `SINGULAR_TOL`) at that
        singularity (the two roots of the subproblem meet; a singular solution stands for a
        continuum of them and is given once).
    branch : ndarray of int (*batch, K)
        The slot of each solution in the class's enumeration (``4 s + 2 e + w``, roots of the
        shoulder, elbow and wrist subproblems; -1 for padding and for the numerical fallback).
    position_error, rotation_error : ndarray (*batch, K)
        Residuals (m, rad) of each solution, from FK of the true chain.
    method : str
        ``"closed-form <class>"``, with ``" (idealised geometry, refined)"`` for a chain near a
        class, or ``"numerical fallback"``.
    reason : str
        Why the class applies (with how far the geometry is from it), or why none does.
    deviation : float
        How far the chain's axes are from the class: the largest angle (rad) of a direction
        or distance (relative to the robot's size, the largest distance of a home frame from
        {s}) of a line; 0 for an exact class, NaN for the fallback.
    free : ndarray (*batch, k) or None
        A position family's free parameters of each target (`ClosedForm.free_rows`: the tool
        pitch of a pitch core, the joints outside the core), as given or from q_ref; None
        for the other classes.
    free_names : tuple of str
        Their names (``"pitch q2+q3+q4"``, ``"q5"``).
    """

    q: FloatArray
    count: np.ndarray
    flags: dict[str, np.ndarray] = field(repr=False)
    branch: np.ndarray
    position_error: FloatArray
    rotation_error: FloatArray
    method: str
    reason: str
    deviation: float
    free: FloatArray | None = None
    free_names: tuple[str, ...] = ()

    @property
    def singular(self) -> np.ndarray:
        """Any of the flags (*batch, K)."""
        return self.flags["shoulder"] | self.flags["elbow"] | self.flags["wrist"]

    def solutions(self, index: tuple[int, ...] = ()) -> FloatArray:
        """The solutions (count, dof) of the target at batch `index` (() for one target)."""
        return np.asarray(self.q[index][: int(self.count[index])])


# ------------------------------------------------------------------------------ subproblems
def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.einsum("...i,...i->...", a, b)


def _rotate(k: FloatArray, th: FloatArray, v: FloatArray) -> FloatArray:
    """Rodrigues' formula: v rotated by θ about the unit axis k (all broadcast, (..., 3))."""
    th = np.asarray(th)
    shape = np.broadcast_shapes(k.shape, v.shape, (*th.shape, 3))
    k, v = np.broadcast_to(k, shape), np.broadcast_to(v, shape)
    c, s = np.cos(th)[..., None], np.sin(th)[..., None]
    return v * c + _cross(k, v) * s + k * (_dot(k, v)[..., None] * (1.0 - c))


def _rotmat(k: FloatArray, th: FloatArray) -> FloatArray:
    """R(k, θ) (..., 3, 3) for a unit axis k (3,) and angles θ (...)."""
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    s, c = np.sin(th)[..., None, None], np.cos(th)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _motion(k: FloatArray, P: FloatArray, th: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation and translation of the rotation by θ about the line (k, P): ``x ↦ R x + t``."""
    R = _rotmat(k, th)
    return R, P - R @ P


def _sp1(k: FloatArray, p: FloatArray, q: FloatArray) -> FloatArray:
    """Paden–Kahan subproblem 1: θ with R(k, θ) p ∥ q (p, q relative to a point of the axis);
    0 where p or q lies along k (every θ then serves)."""
    kp = np.broadcast_to(k, p.shape)
    return np.arctan2(_dot(kp, _cross(p, q)), _dot(p, q) - _dot(kp, p) * _dot(kp, q))


def _cos_eq(h: FloatArray, k: FloatArray, p: FloatArray, d: FloatArray, mirror: bool = True) -> _Roots:
    """The roots θ (..., 2) of ``h·R(k, θ) p = d`` (Elias & Wen's subproblem 4), whether they
    exist (within `ROOT_SLACK`, the rest left to the refinement), and their margin (0: a double root;
    1 where h·R p does not depend on θ and d matches it: every θ serves, 0 is given)."""
    shape = np.broadcast_shapes(h.shape, p.shape)
    h, p = np.broadcast_to(h, shape), np.broadcast_to(p, shape)
    kb = np.broadcast_to(k, shape)
    kp = _dot(kb, p)
    a = _dot(h, p - kp[..., None] * kb)
    b = _dot(h, _cross(kb, p))
    c = d - _dot(h, kb) * kp
    A = np.hypot(a, b)
    scale = np.maximum(np.sqrt(_dot(h, h) * _dot(p, p)), 1e-300)
    flat = A <= 1e-12 * scale
    ratio = c / np.where(flat, 1.0, A)
    ok = np.where(flat, np.abs(c) <= 1e-9 * scale, np.abs(ratio) <= 1.0 + ROOT_SLACK)
    r = np.clip(ratio, -1.0, 1.0)
    phi = np.arctan2(b, a)
    # a ratio just past ±1 (a target at the edge of the idealised geometry's reach, which the
    # true chain may still reach twice) is mirrored inside: two seeds on either side of the
    # double root, for the refinement to find both roots or neither
    # (mirror=False: the nearest θ instead, where there is no root)
    far = (np.abs(ratio) > 1.0) & mirror
    delta = np.arccos(np.clip(np.where(far, 2.0 * np.sign(ratio) - ratio, ratio), -1.0, 1.0))
    th = np.stack([phi + delta, phi - delta], axis=-1)
    th = np.where(flat[..., None], 0.0, th)
    margin = np.where(flat, 0.0, np.sqrt(np.maximum(0.0, 1.0 - r * r)))
    return th, ok, margin


def _sp3(k: FloatArray, P: FloatArray, x: FloatArray, c: FloatArray, delta: FloatArray,
         mirror: bool = True) -> _Roots:
    """Paden–Kahan subproblem 3: θ with |R(k, θ)(x - P) + P - c| = δ (points in {s})."""
    p, q = x - P, c - P
    return _cos_eq(q, k, p, 0.5 * (_dot(p, p) + _dot(q, q) - delta * delta), mirror)


def _sp2(k1: FloatArray, k2: FloatArray, p: FloatArray, q: FloatArray) -> _Roots2:
    """Paden–Kahan subproblem 2: (θ1, θ2) (..., 2 each) with R(k1, θ1) R(k2, θ2) p = q, axes
    through a common point (vectors relative to it), by the cosine equation
    ``k1·R(k2, θ2) p = k1·q`` and subproblem 1; ok and margin (...) of the θ2 roots."""
    shape = np.broadcast_shapes(p.shape, q.shape)
    p, q = np.broadcast_to(p, shape), np.broadcast_to(q, shape)
    th2, ok, margin = _cos_eq(np.broadcast_to(k1, shape), k2, p, _dot(np.broadcast_to(k1, shape), q))
    p2 = _rotate(k2, th2, p[..., None, :])
    th1 = _sp1(k1, p2, np.broadcast_to(q[..., None, :], p2.shape))
    return th1, th2, ok, margin


def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _idealised(cf: ClosedForm) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
    """Axis lines of the idealised geometry: the near-intersecting axes moved onto their common
    point, the near-parallel ones turned to their common direction (the smallest change)."""
    W, P = cf.W.copy(), cf.P.copy()
    a, b = cf.point_a, cf.point_b
    if cf.kind == "spherical wrist":
        P[3:] = a
    elif cf.kind == "three parallel axes":
        h, _ = _parallel_dev(W[1:4])
        W[1:4] = h * np.sign(W[1:4] @ h)[:, None]
        P[4:6] = a
    elif cf.kind == "S-R-S":
        P[:3] = b
        P[4:] = a
    if cf.core_case.startswith("pitch"):  # a position family's pitch core: its parallel axes
        assert cf.free_rows is not None
        par = np.flatnonzero(cf.free_rows[0])
        h, _ = _parallel_dev(W[par])
        W[par] = h * np.sign(W[par] @ h)[:, None]
    elif cf.kind in ("spherical wrist", "3R position") or cf.core:
        case, o = (cf.core_case, cf.core[0]) if cf.core else (cf.arm, 0)  # a family's 3R core: its joints
        if case in ("2 ∥ 3", "1 ∥ 2"):
            ij = [o + 1, o + 2] if case == "2 ∥ 3" else [o, o + 1]
            h, _ = _parallel_dev(W[ij])
            W[ij] = h * np.sign(W[ij] @ h)[:, None]
        else:
            ij = [o, o + 1] if case == "1 ∩ 2" else [o + 1, o + 2]
            P[ij] = b
    return W, P, a, b


# ------------------------------------------------------------------------------ solvers
def _position3(W: FloatArray, P: FloatArray, arm: str, x0: FloatArray, pt: FloatArray,
               c12: FloatArray | None) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray]:
    """Joints 1-3 that move the point x0 (3,) or (B, 3) (home) to the targets pt (B, 3): q (B, 4, 3),
    ok (B, 4) and the margins (B, 4) of the first (shoulder) and second (elbow) root; slot
    ``2 s + e``."""
    B = pt.shape[0]
    full = (B, 2, 2)
    x0 = np.broadcast_to(x0, pt.shape)
    x1 = x0[:, None, :]  # against the (B, 2, 3) of one root
    if arm == "2 ∥ 3":
        h = W[1]
        # h·(x - P2) is kept by joints 2 and 3: joint 1 must bring the target to it; R(ω1, θ)
        # with θ = -q1 is e1⁻¹ on vectors
        th, ok1, m1 = _cos_eq(h, W[0], pt - P[0], np.full(B, (x0 - P[0]) @ h))
        x = _rotate(W[0], th, (pt - P[0])[:, None, :]) + P[0]  # e1⁻¹ pt, (B, 2, 3)
        c = P[1] + h * _dot(x - P[1], h)[..., None]  # its foot on axis 2
        t3, ok3, m3 = _sp3(W[2], P[2], np.broadcast_to(x1, x.shape), c, np.linalg.norm(x - c, axis=-1))
        y = _rotate(W[2], t3, x1[:, None] - P[2]) + P[2]  # (B, 2, 2, 3)
        t2 = _sp1(W[1], y - c[:, :, None], np.broadcast_to((x - c)[:, :, None], y.shape))
        q = np.stack([np.broadcast_to(-th[:, :, None], full), t2, t3], axis=-1)
        ok = ok1[:, None, None] & ok3[:, :, None]
        ms, me = np.broadcast_to(m1[:, None, None], full), np.broadcast_to(m3[:, :, None], full)
    elif arm == "1 ∥ 2":
        h = W[0]
        # h·x is kept by joints 1 and 2: joint 3 must give the target's
        t3, ok3, m3 = _cos_eq(h, W[2], np.broadcast_to(x0 - P[2], pt.shape), _dot(pt - P[2], h))
        y = _rotate(W[2], t3, x1 - P[2]) + P[2]  # (B, 2, 3)
        c = P[0] + h * _dot(pt - P[0], h)[:, None]
        t2, ok2, m2 = _sp3(W[1], P[1], y, c[:, None, :], np.linalg.norm(pt - c, axis=-1)[:, None])
        z = _rotate(W[1], t2, (y - P[1])[:, :, None, :]) + P[1]
        t1 = _sp1(W[0], z - c[:, None, None, :], np.broadcast_to((pt - c)[:, None, None, :], z.shape))
        q = np.stack([t1, t2, np.broadcast_to(t3[:, :, None], full)], axis=-1)
        ok = ok3[:, None, None] & ok2[:, :, None]
        ms, me = np.broadcast_to(m3[:, None, None], full), np.broadcast_to(m2[:, :, None], full)
    elif arm == "1 ∩ 2":
        assert c12 is not None
        # |x - c| is kept by joints 1 and 2 (rotations about lines through c): joint 3 gives it
        t3, ok3, m3 = _sp3(W[2], P[2], np.broadcast_to(x0, pt.shape), np.broadcast_to(c12, pt.shape),
                           np.linalg.norm(pt - c12, axis=-1))
        y = _rotate(W[2], t3, x1 - P[2]) + P[2]  # (B, 2[e], 3)
        t1, t2, ok2, m2 = _sp2(W[0], W[1], y - c12, (pt - c12)[:, None, :])  # (B, 2[e], 2[s])
        q = np.stack([t1.swapaxes(1, 2), t2.swapaxes(1, 2), np.broadcast_to(t3[:, None, :], full)], axis=-1)
        ok = ok3[:, None, None] & ok2[:, None, :]
        ms, me = np.broadcast_to(m2[:, None, :], full), np.broadcast_to(m3[:, None, None], full)
    else:  # "2 ∩ 3": |e1⁻¹ x - c| = |x0 - c|, then joints 2 and 3 about c
        assert c12 is not None
        th, ok1, m1 = _sp3(W[0], P[0], pt, np.broadcast_to(c12, pt.shape),
                           np.full(B, np.linalg.norm(x0 - c12, axis=-1)))
        x = _rotate(W[0], th, (pt - P[0])[:, None, :]) + P[0]
        t2, t3, ok2, m2 = _sp2(W[1], W[2], np.broadcast_to(x1 - c12, x.shape), x - c12)
        q = np.stack([np.broadcast_to(-th[:, :, None], full), t2, t3], axis=-1)
        ok = ok1[:, None, None] & ok2[:, :, None]
        ms, me = np.broadcast_to(m1[:, None, None], full), np.broadcast_to(m2[:, :, None], full)
    return q.reshape(B, 4, 3), np.broadcast_to(ok, full).reshape(B, 4), ms.reshape(B, 4), me.reshape(B, 4)


def _planar2(wb: FloatArray, pb: FloatArray, wc: FloatArray, pc: FloatArray, x: FloatArray,
             y: FloatArray) -> _Roots2:
    """Two joints b, c with parallel axes (lines (wb, pb), (wc, pc)) that move the point x (3,)
    to the points y (..., 3) (with x's component along the axes): subproblem 3 about axis c
    for the distance from axis b, then subproblem 1 about axis b; (θb, θc) (..., 2), ok and
    margin of θc's roots (...)."""
    c = pb + wb * _dot(y - pb, wb)[..., None]  # the foot of y on axis b
    tc, ok, m = _sp3(wc, pc, np.broadcast_to(x, y.shape), c, np.linalg.norm(y - c, axis=-1))
    z = _rotate(wc, tc, x - pc) + pc  # (..., 2, 3)
    tb = _sp1(wb, z - c[..., None, :], np.broadcast_to((y - c)[..., None, :], z.shape))
    return tb, tc, ok, m


def _pitch4(W: FloatArray, P: FloatArray, last: bool, x: FloatArray, pt: FloatArray,
            phi: FloatArray) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray]:
    """A pitch core of four joints (W, P (4, 3)): a joint a, then three parallel ones b, c, d
    (`last`: the parallel ones first, then a), that move the point x (B, 3) to pt (B, 3) at the
    pitch ``φ = s_b q_b + s_c q_c + s_d q_d`` (B,) (s: the signs of the axes along b's). The
    parallel joints keep the component along their direction h, which fixes q_a (the cosine
    equation, two roots); they then form a planar motion of rotation R(h, φ) that takes x to
    its target, hence P_d (on axis d) to a known point: joints b, c by `_planar2` (two roots),
    and q_d from φ. q (B, 4, 4), ok (B, 4), margins of q_a's and q_c's roots; slot ``2 s + e``."""
    B = pt.shape[0]
    par = [1, 2, 3] if not last else [0, 1, 2]
    h = W[par[0]]
    sg = np.sign(W[par] @ h)
    if not last:
        th, ok1, m1 = _cos_eq(h, W[0], pt - P[0], (x - P[0]) @ h)  # θ = -q_a
        X = _rotate(W[0], th, (pt - P[0])[:, None, :]) + P[0]  # e_a⁻¹ pt, (B, 2, 3)
        y = _rotate(h, phi[:, None], (P[3] - x)[:, None, :]) + X  # where e_b e_c e_d puts P_d
        qa = -th
    else:
        qa, ok1, m1 = _cos_eq(h, W[3], x - P[3], (pt - P[3]) @ h)
        Y = _rotate(W[3], qa, (x - P[3])[:, None, :]) + P[3]  # e_a x, (B, 2, 3)
        y = _rotate(h, phi[:, None], P[2] - Y) + pt[:, None, :]
    tb, tc, okc, mc = _planar2(W[par[0]], P[par[0]], W[par[1]], P[par[1]], P[par[2]], y)  # (B, 2, 2)
    td = sg[2] * (phi[:, None, None] - sg[0] * tb - sg[1] * tc)
    full = (B, 2, 2)
    qa = np.broadcast_to(qa[:, :, None], full)
    q = np.stack([qa, tb, tc, td] if not last else [tb, tc, td, qa], axis=-1)
    ok = np.broadcast_to(ok1[:, None, None] & okc[:, :, None], full)
    return (q.reshape(B, 4, 4), ok.reshape(B, 4), np.broadcast_to(m1[:, None, None], full).reshape(B, 4),
            np.broadcast_to(mc[:, :, None], full).reshape(B, 4))


def _solve_family(W: FloatArray, P: FloatArray, cf: ClosedForm, x0: FloatArray, pt: FloatArray,
                  free: FloatArray) -> _Roots:
    """A position family (4R, 5R): the free joints at their values (free (B, k), the rows of
    `cf.free_rows`), the joints before the core moving the targets pt (B, 3) back and those
    after it moving the point x0 (3,) (home), then the core in closed form (`_pitch4` at the
    pitch free[:, 0], or `_position3`). q (B, 4, n), ok (B, 4), margins (B, 4, 3)."""
    B, n = pt.shape[0], W.shape[0]
    core = list(cf.core)
    pitch = cf.core_case.startswith("pitch")
    fj = [j for j in range(n) if j not in core]
    vals = free[:, int(pitch):]
    x = np.broadcast_to(x0, pt.shape)
    p = pt
    for i in reversed(range(len(fj))):  # e_t1 ... e_tk x0, the last first
        j = fj[i]
        if j > core[-1]:
            x = _rotate(W[j], vals[:, i], x - P[j]) + P[j]
    for i, j in enumerate(fj):  # e_lk⁻¹ ... e_l1⁻¹ pt, the first first
        if j < core[0]:
            p = _rotate(W[j], -vals[:, i], p - P[j]) + P[j]
    if pitch:
        qc, ok, ms, me = _pitch4(W[core], P[core], cf.core_case == "pitch last", x, p, free[:, 0])
    else:
        qc, ok, ms, me = _position3(W[core], P[core], cf.core_case, x, p, cf.point_b)
    q = np.empty((B, 4, n))
    q[..., core] = qc
    q[..., fj] = vals[:, None, :]
    return q, ok, np.stack([ms, me, np.ones_like(ms)], axis=-1)


def _family_seeds(chain: Chain, cf: ClosedForm, flat: FloatArray, q: FloatArray, ok: np.ndarray,
                  marg: FloatArray, free: FloatArray, random_state: int | None) -> _Roots:
    """`_numeric_seeds` of a position family near its class: for targets with no candidate or
    one near a shoulder or elbow singularity, `NUMERIC_SEEDS` seeds over the limits moved onto
    the free parameters' values (the smallest change), for the refinement that keeps them."""
    need = ~ok.any(axis=1) | (ok & (marg[..., :2].min(axis=-1) < NUMERIC_NEAR)).any(axis=1)
    rows = np.flatnonzero(need)
    B, _, dof = q.shape
    if rows.size == 0:
        return q, ok, marg
    assert cf.free_rows is not None
    C = cf.free_rows
    n = NUMERIC_SEEDS
    lo, hi = _ik._bounds(chain)
    s_lo, s_hi = _ik.seed_range(chain)
    S = np.clip(_ik._restart_seeds(s_lo, s_hi, n, random_state), lo, hi)  # (n, dof)
    corr = np.linalg.solve(C @ C.T, free[rows][:, None, :].swapaxes(1, 2) - (C @ S.T)[None])  # (r, k, n)
    qx = np.full((B, n, dof), np.nan)
    qx[rows] = S[None] + np.einsum("kd,rkn->rnd", C, corr)
    okx = np.zeros((B, n), dtype=bool)
    okx[rows] = True
    return (np.concatenate([q, qx], axis=1), np.concatenate([ok, okx], axis=1),
            np.concatenate([marg, np.full((B, n, 3), np.inf)], axis=1))


def _orient3(W: FloatArray, R: FloatArray) -> _Roots:
    """Three rotations about intersecting axes W (3, 3) with R(W0, a) R(W1, b) R(W2, c) = R
    (..., 3, 3): angles (..., 2, 3), ok and the margin of the middle angle's roots (...), zero
    where the first and third axes line up."""
    t = R @ W[2]
    a, b, ok, m = _sp2(W[0], W[1], np.broadcast_to(W[2], t.shape), t)
    v = _perp(W[2])
    rv = np.einsum("...ij,...jk,...kl,l->...i", _rotmat(W[1], -b), _rotmat(W[0], -a), R[..., None, :, :], v)
    c = _sp1(W[2], np.broadcast_to(v, rv.shape), rv)
    return np.stack([a, b, c], axis=-1), ok, m


def _solve_wrist6(W: FloatArray, P: FloatArray, cf: ClosedForm, G: FloatArray) -> _Roots:
    """6R with a spherical wrist: the wrist point W_c is moved by joints 1-3 only
    (``e1 e2 e3 W_c = G W_c`` with ``G = T M⁻¹``), then the wrist's rotation."""
    B = G.shape[0]
    wc = cf.point_a
    assert wc is not None
    pt = G[:, :3, :3] @ wc + G[:, :3, 3]
    q3, ok3, ms, me = _position3(W, P, cf.arm, wc, pt, cf.point_b)
    Rs = _rotmat(W[0], q3[..., 0]) @ _rotmat(W[1], q3[..., 1]) @ _rotmat(W[2], q3[..., 2])
    qw, okw, mw = _orient3(W[3:], np.swapaxes(Rs, -1, -2) @ G[:, None, :3, :3])  # (B, 4, 2, 3)
    q = np.concatenate([np.broadcast_to(q3[:, :, None, :], (B, 4, 2, 3)), qw], axis=-1).reshape(B, 8, 6)
    ok = np.broadcast_to((ok3 & okw)[:, :, None], (B, 4, 2)).reshape(B, 8)
    marg = np.stack([np.repeat(ms, 2, axis=1), np.repeat(me, 2, axis=1), np.repeat(mw, 2, axis=1)], axis=-1)
    return q, ok, marg


def _solve_parallel6(W: FloatArray, P: FloatArray, cf: ClosedForm, G: FloatArray) -> _Roots:
    """6R with axes 2, 3, 4 parallel (direction h) and axes 5, 6 meeting in u: joint 1 from
    ``h·(e1⁻¹ G u) = h·u``, joint 5 from ``hᵀ R1ᵀ G_R ω6 = hᵀ R5 ω6``, joint 6 from
    ``R6 (R1ᵀ G_R)ᵀ h = R5ᵀ h``, then the planar arm of joints 2-4."""
    B = G.shape[0]
    u = cf.point_a
    assert u is not None
    h = W[1]
    GR, Gp = G[:, :3, :3], G[:, :3, 3]
    th, ok1, m1 = _cos_eq(h, W[0], GR @ u + Gp - P[0], np.full(B, h @ (u - P[0])))  # θ = -q1, (B, 2)
    R1i, d1i = _motion(W[0], P[0], th)  # e1⁻¹
    A = R1i @ GR[:, None]  # R1ᵀ G_R = R234 R5 R6, (B, 2, 3, 3)
    t5, ok5, m5 = _cos_eq(h, W[4], np.broadcast_to(W[5], (B, 2, 3)), np.einsum("i,...ij,j->...", h, A, W[5]))
    Ah = np.einsum("...ji,j->...i", A, h)
    r5h = _rotate(W[4], -t5, h)  # (B, 2, 2, 3)
    t6 = _sp1(W[5], np.broadcast_to(Ah[:, :, None, :], r5h.shape), r5h)
    shape4 = (B, 2, 2, 4, 4)

    def homog(R: FloatArray, d: FloatArray) -> FloatArray:
        out = np.zeros(shape4)
        out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = R, d, 1.0
        return out

    Gm = homog(np.broadcast_to((A)[:, :, None], (B, 2, 2, 3, 3)),
               np.broadcast_to((np.einsum("...ij,...j->...i", R1i, Gp[:, None]) + d1i)[:, :, None], (B, 2, 2, 3)))
    R5i, d5i = _motion(W[4], P[4], -t5)
    z = (R5i @ P[3][:, None])[..., 0] + d5i  # e5⁻¹ P4, (B, 2, 2, 3)
    lost = np.linalg.norm(_cross(np.broadcast_to(Ah[:, :, None, :], r5h.shape), W[5]), axis=-1) < 1e-10
    if lost.any():
        # wrist singular (axis 6 parallel to axes 2-4): joints 2, 3, 4 and 6 form a planar 4R and
        # q6 is free; take the q6 that puts P4 at the middle of the planar arm's reach from
        # axis 2 (subproblem 3 about axis 6), so that the arm reaches it
        GmR, Gmd = Gm[..., :3, :3], Gm[..., :3, 3]
        x0 = (GmR @ z[..., None])[..., 0] + Gmd
        c0 = P[1] + h * _dot(x0 - P[1], h)[..., None]
        cp = (np.swapaxes(GmR, -1, -2) @ (c0 - Gmd)[..., None])[..., 0]
        l2 = np.linalg.norm(_cross(P[2] - P[1], h))
        l3 = np.linalg.norm(_cross(P[3] - P[2], h))
        alt, _, _ = _sp3(W[5], P[5], z, cp, np.full(z.shape[:-1], max(l2, l3)), mirror=False)
        t6 = np.where(lost, -alt[..., 0], t6)
    H = Gm @ _inv44(homog(*_motion(W[5], P[5], t6))) @ _inv44(homog(*_motion(W[4], P[4], t5)))  # e2 e3 e4
    x = H[..., :3, :3] @ P[3] + H[..., :3, 3]  # e2 e3 P4 (P4 on axis 4)
    c = P[1] + h * _dot(x - P[1], h)[..., None]
    t3, ok3, m3 = _sp3(W[2], P[2], np.broadcast_to(P[3], x.shape), c, np.linalg.norm(x - c, axis=-1))
    y = _rotate(W[2], t3, P[3] - P[2]) + P[2]  # (B, 2[s], 2[w], 2[e], 3)
    t2 = _sp1(W[1], y - c[..., None, :], np.broadcast_to((x - c)[..., None, :], y.shape))
    v = _perp(W[3])
    R23 = _rotmat(W[1], t2) @ _rotmat(W[2], t3)
    rv = np.einsum("...ji,...jk,k->...i", R23, H[..., None, :3, :3], v)
    t4 = _sp1(W[3], np.broadcast_to(v, rv.shape), rv)
    full = (B, 2, 2, 2)
    q = np.stack([np.broadcast_to(-th[:, :, None, None], full), t2, t3, t4,
                  np.broadcast_to(t5[:, :, :, None], full), np.broadcast_to(t6[..., None], full)], axis=-1)
    ok = ok1[:, None, None, None] & ok5[:, :, None, None] & ok3[..., None]
    marg = np.stack([np.broadcast_to(m1[:, None, None, None], full), np.broadcast_to(m3[..., None], full),
                     np.broadcast_to(m5[:, :, None, None], full)], axis=-1)
    # (shoulder, wrist, elbow) -> slots 4 s + 2 e + w
    return (q.swapaxes(2, 3).reshape(B, 8, 6), np.broadcast_to(ok, full).swapaxes(2, 3).reshape(B, 8),
            marg.swapaxes(2, 3).reshape(B, 8, 3))


def _inv44(T: FloatArray) -> FloatArray:
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _solve_srs(W: FloatArray, P: FloatArray, cf: ClosedForm, G: FloatArray, psi: FloatArray) -> _Roots:
    """7R S-R-S at arm angle ψ: the elbow from ``|W_t - S| = |e4 W - S|`` (subproblem 3), the
    shoulder rotation that maps the elbow triangle (S, E, e4 W) onto (S, E_t(ψ), W_t), split
    into joints 1-3, then the wrist's rotation (after Shimizu et al., "Analytical inverse
    kinematic computation for 7-DOF redundant manipulators with joint limits and its application
    to redundancy resolution", IEEE T-RO 24(5), 2008, with the elbow point and reference plane
    defined from the chain's own axes)."""
    B = G.shape[0]
    w, s = cf.point_a, cf.point_b
    assert w is not None and s is not None
    wt = G[:, :3, :3] @ w + G[:, :3, 3]
    t4, ok4, m4 = _sp3(W[3], P[3], np.broadcast_to(w, wt.shape), np.broadcast_to(s, wt.shape),
                       np.linalg.norm(wt - s, axis=-1))  # (B, 2[e])
    wp = _rotate(W[3], t4, w - P[3]) + P[3]  # e4 W, (B, 2, 3)
    E = P[3] + W[3] * ((s - P[3]) @ W[3])  # the elbow point: the foot of S on axis 4
    xh = _unit(wp - s)
    e = E - s
    eperp = e - _dot(e, xh)[..., None] * xh
    straight = np.linalg.norm(eperp, axis=-1) < 1e-12  # elbow on the line S-W: ψ has no meaning
    if straight.any():
        alt = np.broadcast_to(_perp(W[3]), eperp.shape)
        eperp = np.where(straight[..., None], alt - _dot(alt, xh)[..., None] * xh, eperp)
    eh = _unit(eperp)
    Fh = np.stack([xh, eh, _cross(xh, eh)], axis=-1)  # (B, 2, 3, 3), columns
    u, v1 = _srs_frame(W, s, wt)
    nvec = np.cos(psi)[:, None] * v1 + np.sin(psi)[:, None] * _cross(u, v1)
    Ft = np.stack([u, nvec, _cross(u, nvec)], axis=-1)  # (B, 3, 3)
    qs, oks, ms = _orient3(W[:3], Ft[:, None] @ np.swapaxes(Fh, -1, -2))  # (B, 2[e], 2[s], 3)
    Rsh = _rotmat(W[0], qs[..., 0]) @ _rotmat(W[1], qs[..., 1]) @ _rotmat(W[2], qs[..., 2])
    Rw = np.swapaxes(Rsh @ _rotmat(W[3], t4)[:, :, None], -1, -2) @ G[:, None, None, :3, :3]
    qw, okw, mw = _orient3(W[4:], Rw)  # (B, 2, 2, 2[w], 3)
    full = (B, 2, 2, 2)
    q = np.concatenate([np.broadcast_to(qs[:, :, :, None, :], (*full, 3)),
                        np.broadcast_to(t4[:, :, None, None, None], (*full, 1)), qw], axis=-1)
    ok = ok4[:, None, None, None] & oks[:, :, None, None] & okw[..., None]
    # the shoulder is singular where axes 1 and 3 line up, the elbow where S, E and W do
    marg = np.stack([np.broadcast_to(ms[:, :, None, None], full), np.broadcast_to(m4[:, None, None, None], full),
                     np.broadcast_to(mw[..., None], full)], axis=-1)
    # (elbow, shoulder, wrist) -> slots 4 s + 2 e + w
    return (q.swapaxes(1, 2).reshape(B, 8, 7), np.broadcast_to(ok, full).swapaxes(1, 2).reshape(B, 8),
            marg.swapaxes(1, 2).reshape(B, 8, 3))


def _srs_frame(W: FloatArray, s: FloatArray, wt: FloatArray) -> tuple[FloatArray, FloatArray]:
    """u = unit(W_t - S) and the reference v1 ⊥ u of the arm angle: the direction of axis 1
    made perpendicular to u (another direction where u lies along axis 1)."""
    u = _unit(wt - s)
    r0 = np.broadcast_to(W[0], u.shape)
    v1 = r0 - _dot(r0, u)[..., None] * u
    small = np.linalg.norm(v1, axis=-1) < 1e-9
    if small.any():
        alt = np.broadcast_to(_perp(W[0]), u.shape)
        v1 = np.where(small[..., None], alt - _dot(alt, u)[..., None] * u, v1)
    return u, _unit(v1)


def arm_angle(chain: Chain, q: Any) -> FloatArray:
    """The arm angle ψ (...) of configurations q (..., 7) of an S-R-S chain: the angle of the
    elbow point (the foot of the shoulder point on axis 4) about the line from the shoulder to
    the wrist, from the plane through that line and axis 1 (ψ = 0 where the elbow lies towards
    +ω₁)."""
    cf = closed_form(chain)
    if cf.kind != "S-R-S":
        raise KinchainError(f"expected an S-R-S chain for the arm angle, got {chain.name!r} ({cf.reason})")
    qa = check_array(q, "q", (chain.dof,), dtype=np.float64)
    W, P, w, s = _idealised(cf)
    assert w is not None and s is not None
    E = P[3] + W[3] * ((s - P[3]) @ W[3])
    Rs = _rotmat(W[0], qa[..., 0]) @ _rotmat(W[1], qa[..., 1]) @ _rotmat(W[2], qa[..., 2])
    et = Rs @ (E - s)
    wp = _rotate(W[3], qa[..., 3], w - P[3]) + P[3]
    wt = (Rs @ (wp - s)[..., None])[..., 0] + s
    u, v1 = _srs_frame(W, s, wt)
    v2 = _cross(u, v1)
    return np.asarray(np.arctan2(_dot(et, v2), _dot(et, v1)))


# ------------------------------------------------------------------------------ refinement
def _refine(chain: Chain, q: FloatArray, target: FloatArray, position_only: bool, iters: int = 10,
            tol: float = 1e-12, psi: FloatArray | None = None,
            compiled: bool = True, basis: FloatArray | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Damped Gauss–Newton steps on the true chain, ``Δq = Jᵀ(JJᵀ + λI)⁻¹e`` with
    ``λ = 0.1·½|e|² + 1e-15`` (the damping of `kinchain.kinematics.ik`: vanishing at the
    solution, so that the last steps are Newton's and converge quadratically), every step
    taken, until the residuals are below `tol`; the best iterate of each row is kept. `psi`
    (N,): the arm angle of each row (S-R-S chains) is a seventh equation, its gradient by
    central differences (the arm angle is a smooth function of q away from the elbow's
    straight line), so that the refined solutions keep the arm angle asked for. `basis` (dof, r):
    the steps are taken in its span (a position family: the motions that keep the free
    parameters, `_null_basis`), so that the refined solutions keep their values."""
    if compiled and psi is None and basis is None and _ik._use_kernel(chain, None):
        # the damped iteration of the compiled IK kernel (one candidate at a time, threads),
        # unbounded: the limits are applied to the refined solutions afterwards. Its damping
        # floor (1e-9) slows the last steps near a singularity (σ² below it): the rows it
        # leaves above `tol` go on in numpy with the floor below
        inf = np.full(chain.dof, np.inf)
        qo, _, pe, re, _, _ = _ik._lm_compiled(chain, None, position_only, target, q, np.zeros((0, chain.dof)),
                                                -inf, inf, tol, tol, iters)
        left = np.flatnonzero((pe > tol) | (re > tol))
        if left.size:
            qo[left], pe[left], re[left] = _refine(chain, qo[left], target[left], position_only, iters, tol,
                                                   compiled=False)
        return qo, pe, re
    task = _ik._Task(chain, target, position_only, None)
    q = q.copy()
    free = np.isnan(psi) if psi is not None else np.zeros(q.shape[0], dtype=bool)  # no arm angle there

    def residual(qq: FloatArray, T: FloatArray, idx: Any) -> FloatArray:
        e = task.error(T, idx)
        if psi is None:
            return e
        r = np.where(free[idx], 0.0, _wrapped_delta(np.nan_to_num(psi[idx]) - arm_angle(chain, qq), _ALL))
        return np.concatenate([e, r[:, None]], axis=1)

    def norms(e: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        pe, re = _ik._norms(e[:, : task.m], position_only)
        return pe, re, (np.abs(e[:, task.m]) if psi is not None else np.zeros_like(pe))

    T = task.fk(q)
    e = residual(q, T, slice(None))
    pe, re, ae = norms(e)
    best_q, best_p, best_r, best_a = q.copy(), pe.copy(), re.copy(), ae.copy()
    active = np.flatnonzero((pe > tol) | (re > tol) | (ae > tol))
    eye = np.eye(e.shape[1])
    for _ in range(iters):
        if active.size == 0:
            break
        qa, ea = q[active], e[active]
        J = task.jacobian(qa, T[active])
        if psi is not None:
            h = 1e-6
            rows = [(arm_angle(chain, qa + h * d) - arm_angle(chain, qa - h * d)) for d in np.eye(chain.dof)]
            g = np.where(free[active][:, None], 0.0, _wrapped_delta(np.stack(rows, axis=-1), _ALL) / (2 * h))
            J = np.concatenate([J, g[:, None, :]], axis=1)
        if basis is not None:
            J = J @ basis
        Jt = np.swapaxes(J, 1, 2)
        lam = 0.1 * 0.5 * np.einsum("bi,bi->b", ea, ea) + 1e-15
        step = (Jt @ np.linalg.solve(J @ Jt + lam[:, None, None] * eye, ea[:, :, None]))[:, :, 0]
        if basis is not None:
            step = step @ basis.T
        qn = qa + step
        Tn = task.fk(qn)
        en = residual(qn, Tn, active)
        pn, rn, an = norms(en)
        q[active], T[active], e[active] = qn, Tn, en
        better = pn + rn + an < best_p[active] + best_r[active] + best_a[active]
        acc = active[better]
        best_q[acc], best_p[acc], best_r[acc], best_a[acc] = qn[better], pn[better], rn[better], an[better]
        active = active[(pn > tol) | (rn > tol) | (an > tol)]
    # a row whose arm angle is not met is not a solution at that angle: reported as a residual
    return best_q, best_p, np.maximum(best_r, np.where(best_a > tol, best_a, 0.0))


# ------------------------------------------------------------------------------ assembling
_ALL = np.array(True)


def _wrapped_delta(d: FloatArray, rev: np.ndarray) -> FloatArray:
    return np.where(rev, np.mod(d + math.pi, TWO_PI) - math.pi, d)


def _dedupe(q: FloatArray, keep: np.ndarray, rev: np.ndarray) -> np.ndarray:
    """keep (B, K) less the candidates that repeat an earlier kept one (revolute joints modulo 2π)."""
    K = q.shape[1]
    keep = keep.copy()
    for j in range(1, K):  # one column at a time, the rows that still keep it: (b, j, dof)
        rows = np.flatnonzero(keep[:, j])
        if rows.size:
            d = np.abs(_wrapped_delta(q[rows, :j] - q[rows, j : j + 1], rev)).max(axis=-1)
            keep[rows, j] = ~((d < DUPLICATE_TOL) & keep[rows, :j]).any(axis=1)
    return keep


#: Idealised chains: a candidate whose wrist margin (S-R-S: also shoulder margin) is below this
#: is also refined from `WRIST_SHIFTS` other points of the singular self-motion (q_a + Δ,
#: q_c ∓ Δ), since the true chain's solutions near such a singularity lie anywhere along it
#: (and may be more than 8: a general 6R has up to 16).
NEAR_SINGULAR = 0.25
WRIST_SHIFTS = tuple(k * math.pi / 4 for k in range(1, 8))


#: Idealised chains: targets with a candidate whose shoulder or elbow margin is below
#: `NUMERIC_NEAR` (or with no candidate) are also searched numerically from `NUMERIC_SEEDS` seeds:
#: near such a singularity the true chain's two roots may lie far from the idealised ones (the
#: roots move as the square root of the deviation), or exist where the idealised ones do not.
NUMERIC_SEEDS = 40
NUMERIC_NEAR = 0.1


def _numeric_seeds(chain: Chain, flat: FloatArray, position_only: bool, q: FloatArray, ok: np.ndarray,
                   marg: FloatArray, ref: FloatArray, random_state: int | None) -> _Roots:
    """Candidates with the numerical solutions of the targets near a shoulder or elbow
    singularity appended (NUMERIC_SEEDS columns, slot -1 after `_assemble`'s modulo: marked
    by a margin of 1 and found by `_branch_slots`)."""
    # from the closed form's own candidates (the first 8 columns), not the self-motion seeds
    ok8, m8 = ok[:, :8], marg[:, :8]
    need = ~ok8.any(axis=1) | (ok8 & (m8[..., :2].min(axis=-1) < NUMERIC_NEAR)).any(axis=1)
    rows = np.flatnonzero(need)
    B, _, dof = q.shape
    if rows.size == 0:
        return q, ok, marg
    n = NUMERIC_SEEDS
    lo, hi = _ik._bounds(chain)
    s_lo, s_hi = _ik.seed_range(chain)
    S = np.clip(_ik._restart_seeds(s_lo, s_hi, n, random_state), lo, hi)
    q0 = np.repeat(S[None], rows.size, axis=0)
    q0[:, 0] = np.clip(ref[rows], lo, hi)
    r = _ik.solve_ik(chain, np.repeat(flat[rows], n, axis=0), q0.reshape(-1, dof), seeds=1, nullspace=False,
                     wrap=False)
    qx = np.full((B, n, dof), np.nan)
    okx = np.zeros((B, n), dtype=bool)
    qx[rows], okx[rows] = r.q.reshape(rows.size, n, dof), r.success.reshape(rows.size, n)
    return (np.concatenate([q, qx], axis=1), np.concatenate([ok, okx], axis=1),
            np.concatenate([marg, np.full((B, n, 3), np.inf)], axis=1))


def _parallel_wrist_seeds(cf: ClosedForm, target: FloatArray, q: FloatArray, b: np.ndarray, k: np.ndarray,
                          home_inv: FloatArray) -> FloatArray:
    """Three parallel axes near the wrist singularity (axis 6 nearly parallel to axes 2-4): the
    seeds (n, m, 6) of candidates (b, k) along the idealised geometry's self-motion, q6 + Δ for
    each Δ of `WRIST_SHIFTS` with joints 2, 3, 4 re-solved as in `_solve_parallel6` (the planar
    arm that puts P4 where e1⁻¹ G e6⁻¹ e5⁻¹ takes it, the candidate's elbow root)."""
    W, P, _, _ = _idealised(cf)
    h = W[1]
    G = target[b] @ home_inv
    qs = np.repeat(q[b, k][:, None, :], len(WRIST_SHIFTS), axis=1)  # (n, m, 6)
    qs[..., 5] += np.asarray(WRIST_SHIFTS)
    th = -qs[..., 0]
    R1i, d1i = _motion(W[0], P[0], th)  # e1⁻¹
    HR = R1i @ G[:, None, :3, :3]
    Hp = np.einsum("...ij,...j->...i", R1i, np.broadcast_to(G[:, None, :3, 3], d1i.shape)) + d1i
    for j in (5, 4):  # (HR, Hp) e6⁻¹ e5⁻¹, as _solve_parallel6's H
        R, t = _motion(W[j], P[j], qs[..., j])
        Rt = np.swapaxes(R, -1, -2)
        Hp = Hp - np.einsum("...ij,...j->...i", HR @ Rt, t)
        HR = HR @ Rt
    x = HR @ P[3] + Hp
    c = P[1] + h * _dot(x - P[1], h)[..., None]
    t3, _, _ = _sp3(W[2], P[2], np.broadcast_to(P[3], x.shape), c, np.linalg.norm(x - c, axis=-1))
    e = ((k >> 1) & 1)[:, None, None]  # the candidate's elbow root (slot 4 s + 2 e + w)
    t3 = np.take_along_axis(t3, np.broadcast_to(e, (*t3.shape[:-1], 1)), axis=-1)[..., 0]
    y = _rotate(W[2], t3, P[3] - P[2]) + P[2]
    t2 = _sp1(W[1], y - c, x - c)
    R23 = _rotmat(W[1], t2) @ _rotmat(W[2], t3)
    v = _perp(W[3])
    rv = np.einsum("...ji,...jk,k->...i", R23, HR, v)
    qs[..., 1], qs[..., 2], qs[..., 3] = t2, t3, _sp1(W[3], np.broadcast_to(v, rv.shape), rv)
    return qs


def _wrist_seeds(chain: Chain, cf: ClosedForm, q: FloatArray, ok: np.ndarray,
                 marg: FloatArray, target: FloatArray | None = None) -> tuple[FloatArray, np.ndarray, FloatArray]:
    """Candidates (B, K, dof) with the self-motion seeds of the near-singular ones appended
    (K · len(WRIST_SHIFTS) columns per singularity, shift-major, so that each keeps its
    candidate's slot modulo K = 8; ok only where used): the wrist of a
    spherical wrist (joints 4 and 6) and of an S-R-S chain (5 and 7), and the S-R-S shoulder
    (1 and 3), whose first and third axes line up there."""
    pairs = {"spherical wrist": ((2, 3, 5),), "S-R-S": ((2, 4, 6), (0, 0, 2)),
             "three parallel axes": ((2, 3, 5),)}.get(cf.kind or "", ())
    B, K, dof = q.shape
    qs, oks, ms = [q], [ok], [marg]
    for col, a, c in pairs:
        near = ok & (marg[..., col] < NEAR_SINGULAR)
        if cf.kind == "three parallel axes":
            # also the candidates whose planar arm does not reach: near this singularity q6 (from
            # subproblem 1 about an axis nearly parallel to the vector) is ill-determined, and so
            # is the point that arm must reach
            near = np.all(np.isfinite(q), axis=-1) & (marg[..., col] < NEAR_SINGULAR)
        if not near.any():
            continue
        b, k = np.nonzero(near)
        if cf.kind == "three parallel axes":
            assert target is not None
            extra = np.repeat(q[:, None], len(WRIST_SHIFTS), axis=1)
            extra[b, :, k] = _parallel_wrist_seeds(cf, target, q, b, k, _ik_inv_home(chain))
            okx = np.zeros((B, len(WRIST_SHIFTS), K), dtype=bool)
            okx[b, :, k] = np.all(np.isfinite(extra[b, :, k]), axis=-1)
            qs.append(extra.reshape(B, -1, dof))
            oks.append(okx.reshape(B, -1))
            ms.append(np.repeat(marg[:, None], len(WRIST_SHIFTS), axis=1).reshape(B, -1, 3))
            continue
        J = chain.jacobian(q[b, k])  # the axes' current directions: the ω rows of the space Jacobian
        sign = np.sign(np.einsum("ni,ni->n", J[:, :3, a], J[:, :3, c]))
        # (B, m, K, dof): column K + m K + k, whose slot (the column modulo 8) is its candidate's
        extra = np.repeat(q[:, None], len(WRIST_SHIFTS), axis=1)
        for m, shift in enumerate(WRIST_SHIFTS):
            extra[b, m, k, a] += shift
            extra[b, m, k, c] -= sign * shift
        okx = np.zeros((B, len(WRIST_SHIFTS), K), dtype=bool)
        okx[b, :, k] = True
        qs.append(extra.reshape(B, -1, dof))
        oks.append(okx.reshape(B, -1))
        ms.append(np.repeat(marg[:, None], len(WRIST_SHIFTS), axis=1).reshape(B, -1, 3))
    return np.concatenate(qs, axis=1), np.concatenate(oks, axis=1), np.concatenate(ms, axis=1)


def _copies(
    rows: FloatArray, lo: FloatArray, hi: FloatArray, rev: np.ndarray, ref: FloatArray
) -> tuple[FloatArray, np.ndarray]:
    """Every 2π copy within the limits of each row (N, dof): (M, dof) and the row each came from."""
    src = np.arange(rows.shape[0])
    eps = 1e-10
    for j in range(rows.shape[1]):
        x = rows[:, j]
        if rev[j] and np.isfinite(lo[j]) and np.isfinite(hi[j]):
            base = lo[j] + np.mod(x - lo[j] + eps, TWO_PI) - eps
            count = np.where(base <= hi[j] + eps, np.floor((hi[j] + eps - base) / TWO_PI).astype(np.int64) + 1, 0)
            start = np.cumsum(count) - count
            total = int(count.sum())
            rep = np.repeat(np.arange(rows.shape[0]), count)
            k = np.arange(total) - start[rep]
            rows = rows[rep].copy()
            rows[:, j] = np.clip(base[rep] + TWO_PI * k, lo[j], hi[j])
            src, ref = src[rep], ref[rep]
            continue
        if rev[j]:  # unbounded (or bounded on one side): the copy nearest the reference
            x = ref[:, j] + _wrapped_delta(x - ref[:, j], np.ones_like(x, dtype=bool))
            x = np.where(x < lo[j], x + TWO_PI * np.ceil((lo[j] - x) / TWO_PI), x)
            x = np.where(x > hi[j], x - TWO_PI * np.ceil((x - hi[j]) / TWO_PI), x)
            rows = rows.copy()
            rows[:, j] = x
        inside = (rows[:, j] >= lo[j] - eps) & (rows[:, j] <= hi[j] + eps)
        rows, src, ref = rows[inside], src[inside], ref[inside]
    return rows, src


def _assemble(chain: Chain, q: FloatArray, ok: np.ndarray, marg: FloatArray | None, target: FloatArray,
              position_only: bool, ref: FloatArray, tol: float, iters: int = 10, slots: int = 8,
              psi: FloatArray | None = None, basis: FloatArray | None = None, exact: bool = True) -> _Assembled:
    """Refine, filter, wrap, de-duplicate and sort candidates q (B, K, dof); returns the padded
    arrays of `IKAllResult` (q, count, flags (B, K, 3), branch, position_error, rotation_error).
    S-R-S (`psi`): an exact chain's candidate with a straight elbow (margin below
    `SINGULAR_TOL`) is refined without the arm angle; a near-class chain's is not (its margin
    is 0 also where the target lies just beyond the idealised reach, which the true chain may
    reach with a bent elbow, at a defined arm angle)."""
    B, K, dof = q.shape
    rev = _ik._revolute(chain)
    flat = q.reshape(B * K, dof)
    okf = ok.reshape(-1) & np.all(np.isfinite(flat), axis=1)
    rows = np.flatnonzero(okf)
    pe_all = np.full(B * K, np.inf)
    re_all = np.full(B * K, np.inf)
    if rows.size:
        tgt = np.repeat(target, K, axis=0)[rows]
        ang = None
        if psi is not None:  # no arm angle where the elbow is straight (S, E, W on a line)
            ang = np.repeat(psi, K)[rows]
            if marg is not None and exact:
                ang = np.where(marg.reshape(B * K, 3)[rows, 1] < SINGULAR_TOL, np.nan, ang)
        qr, pe, re = _refine(chain, flat[rows], tgt, position_only, iters=iters, psi=ang, basis=basis)
        flat = flat.copy()
        flat[rows], pe_all[rows], re_all[rows] = qr, pe, re
    good = okf & (pe_all <= tol) & (re_all <= tol)
    qc = flat.reshape(B, K, dof)
    keep = _dedupe(qc, good.reshape(B, K), rev)
    return _gather(chain, qc, keep, marg, pe_all.reshape(B, K), re_all.reshape(B, K), ref, slots)


def _gather(chain: Chain, qc: FloatArray, keep: np.ndarray, marg: FloatArray | None, pe_all: FloatArray,
            re_all: FloatArray, ref: FloatArray, slots: int) -> _Assembled:
    """The kept refined candidates qc (B, K, dof) (keep (B, K), residuals (B, K)) wrapped into
    the limits, sorted and padded: the arrays of `IKAllResult`."""
    B, _K, dof = qc.shape
    rev = _ik._revolute(chain)
    lo, hi = _ik._bounds(chain)
    tid, slot = np.nonzero(keep)
    cand = qc[tid, slot]
    sing = (marg[tid, slot] < SINGULAR_TOL) if marg is not None else np.zeros((tid.size, 3), dtype=bool)
    out, src = _copies(cand, lo, hi, rev, ref[tid])
    tid, slot, sing = tid[src], slot[src], sing[src]
    pe_o = pe_all[tid, slot]
    re_o = re_all[tid, slot]
    dist = np.linalg.norm(out - ref[tid], axis=1)
    order = np.lexsort((dist, tid))
    out, tid, slot, sing, pe_o, re_o = out[order], tid[order], slot[order], sing[order], pe_o[order], re_o[order]
    count = np.bincount(tid, minlength=B)
    Kmax = int(count.max()) if B else 0
    start = np.cumsum(count) - count
    pos = np.arange(tid.size) - start[tid]
    Q = np.full((B, Kmax, dof), np.nan)
    F = np.zeros((B, Kmax, 3), dtype=bool)
    Br = np.full((B, Kmax), -1, dtype=np.int64)
    PE = np.full((B, Kmax), np.nan)
    RE = np.full((B, Kmax), np.nan)
    Q[tid, pos], F[tid, pos], PE[tid, pos], RE[tid, pos] = out, sing, pe_o, re_o
    if marg is not None:
        # the wrist self-motion seeds keep their candidate's slot; numerical ones have none
        Br[tid, pos] = np.where(np.isfinite(marg[tid, slot, 0]), slot % slots, -1)
    return Q, count, F, Br, PE, RE


def _candidates(chain: Chain, cf: ClosedForm, target: FloatArray, psi: FloatArray | None,
                free: FloatArray | None = None) -> _Roots:
    """Raw closed-form candidates (B, 8 or 4, dof) on the (idealised) geometry (`free` (B, k):
    a position family's free parameters)."""
    W, P, a, b = _idealised(cf) if not cf.exact else (cf.W, cf.P, cf.point_a, cf.point_b)
    cf2 = ClosedForm(cf.kind, cf.arm, cf.reason, cf.deviation, cf.solutions, W, P, a, b)
    if cf.core:
        assert free is not None
        return _solve_family(W, P, cf, chain.home[:3, 3], target, free)
    if cf.kind == "3R position":
        x0 = chain.home[:3, 3]
        q, ok, m1, m2 = _position3(W, P, cf.arm, x0, target, b)
        return q, ok, np.stack([m1, m2, np.ones_like(m1)], axis=-1)
    if cf.kind in _KERNEL_KINDS and _kernel(chain):
        qk, keep, mk, _, _ = _closed6(chain, cf2, target, refine=None)
        return qk, keep, mk
    G = target @ _ik_inv_home(chain)
    if cf.kind == "spherical wrist":
        return _solve_wrist6(W, P, cf2, G)
    if cf.kind == "three parallel axes":
        return _solve_parallel6(W, P, cf2, G)
    assert psi is not None
    return _solve_srs(W, P, cf2, G, psi)



# ------------------------------------------------------------------------------ compiled kernel
#: The 6R classes of the compiled kernel (`closed6` and `closed6_cal` of _ckernels.c,
#: _ckernels_closed.h): the same subproblem chain as `_solve_wrist6` / `_solve_parallel6`, then
#: the seeds (near a class), `_refine` and `_dedupe`, one target at a time in C, batches split
#: over threads; S-R-S chains: `srs7` (`_srs7`).
_KERNEL_KINDS = {"spherical wrist": 0, "three parallel axes": 1}
_KERNEL_ARMS = {"2 ∥ 3": 0, "1 ∥ 2": 1, "1 ∩ 2": 2, "2 ∩ 3": 3}


def _kernel(chain: Chain) -> bool:
    """Whether the compiled closed-form kernel serves `chain` (the compiled kernels enabled, as
    for `Chain.ik`, and built with `closed6`; else the numpy path, the reference)."""
    from kinchain.kinematics import _fast

    return chain.dof == 6 and _ik._use_kernel(chain, None) and hasattr(_fast._ck, "closed6")


def _closed6(chain: Chain, cf: ClosedForm, target: FloatArray, refine: tuple[int, float] | None,
             ) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray, FloatArray]:
    """The compiled kernel on targets (B, 4, 4) for the geometry of `cf` (its W, P, point_a,
    point_b as given, i.e. already idealised where they must be): q (B, 8, 6), keep (B, 8),
    margins (B, 8, 3), residuals (B, 8) (inf unrefined). refine None: the raw candidates (keep:
    ok and finite, as `_candidates`); (iters, tol): refined on the chain (`_refine`'s 1e-12),
    filtered by tol and de-duplicated (keep: `_assemble`'s kept candidates)."""
    from kinchain.kinematics import _fast

    B = target.shape[0]
    geom = _geom6(chain, cf)
    tg = _ik._pack(target, False)
    if refine is None:
        cap, iters, tol = None, 0, 0.0
    else:
        cap, (iters, tol) = _fast.kernels(chain).cap, refine
    frame = len(chain.frame_names) - 1
    return _kernel_candidates(B, 8, 6, lambda *out: _fast._ck.closed6(
        geom, tg, cap, frame, int(iters), 1e-12, float(tol), DUPLICATE_TOL, *out))


def _kernel_candidates(B: int, K: int, n: int, kernel: Any,
                       ) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray, FloatArray]:
    """The outputs of a closed-form kernel with K candidate columns of n joints per target,
    `kernel(q, keep, marg, pe, re, i0, i1)` run over the B targets in pieces (`_run_pieces`):
    q (B, K, n), keep (B, K) as booleans, margins (B, K, 3), position and rotation residuals
    (B, K)."""
    q = np.empty((B, K, n))
    keep = np.empty((B, K))
    marg = np.empty((B, K, 3))
    pe = np.empty((B, K))
    re = np.empty((B, K))
    _ik._run_pieces(B, lambda i0, i1: kernel(q, keep, marg, pe, re, i0, i1))
    return q, keep > 0.5, marg, pe, re


def _geom6(chain: Chain, cf: ClosedForm) -> FloatArray:
    """The kernel's geometry vector of `cf` (its W, P, point_a, point_b as given), cached on the
    chain for the same arrays."""
    hit = chain._cache.get("closed6")  # (W, P of the geometry, its parameter vector)
    if hit is not None and hit[0] is cf.W and hit[1] is cf.P:
        return np.asarray(hit[2])
    minv = _ik_inv_home(chain)
    geom = np.concatenate([
        np.asarray(cf.W, float).reshape(18), np.asarray(cf.P, float).reshape(18),
        np.zeros(3) if cf.point_a is None else np.asarray(cf.point_a, float),
        np.zeros(3) if cf.point_b is None else np.asarray(cf.point_b, float),
        minv[:3, :3].reshape(9), minv[:3, 3],
        [float(_KERNEL_KINDS[str(cf.kind)]), float(_KERNEL_ARMS.get(cf.arm, 0)), ROOT_SLACK],
    ])
    chain._cache["closed6"] = (cf.W, cf.P, geom)
    return geom


def _cal_kernel(chain: Chain) -> bool:
    """Whether the compiled kernel serves a near-class (calibrated) 6R chain (`closed6_cal`)."""
    from kinchain.kinematics import _fast

    return _kernel(chain) and hasattr(_fast._ck, "closed6_cal")


def _closed6_cal(chain: Chain, cf: ClosedForm, target: FloatArray, ref: FloatArray, tol: float,
                 random_state: int | None) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray, FloatArray]:
    """A near-class 6R chain in the compiled kernel (`closed6_cal`), the numpy path's steps
    one target at a time: `_candidates` on the idealised geometry, `_wrist_seeds`,
    `_numeric_seeds` (the targets that need them), `_assemble`'s refinement (40 iterations),
    filtering by `tol` and `_dedupe`. Returns the candidate columns q (B, K, 6), keep (B, K),
    margins (B, K, 3) and residuals (B, K) in the numpy path's column order, for `_gather6`."""
    from kinchain.kinematics import _fast

    B = target.shape[0]
    hit = chain._cache.get("closed6_cal")  # (W of the class, the idealised one's geometry vector)
    if hit is not None and hit[0] is cf.W:
        geom = hit[1]
    else:
        W, P, a, b = _idealised(cf)
        geom = _geom6(chain, ClosedForm(cf.kind, cf.arm, cf.reason, cf.deviation, cf.solutions, W, P, a, b))
        chain._cache["closed6_cal"] = (cf.W, geom)
    lo, hi = _ik._bounds(chain)
    key = f"closed6_cal_seeds:{NUMERIC_SEEDS}:{random_state}"
    S = chain._cache.get(key) if random_state is not None else None
    if S is None:  # `_numeric_seeds`' sequence (its first row is each target's clipped q_ref)
        s_lo, s_hi = _ik.seed_range(chain)
        S = np.ascontiguousarray(np.clip(_ik._restart_seeds(s_lo, s_hi, NUMERIC_SEEDS, random_state), lo, hi))
        if random_state is not None:
            chain._cache[key] = S
    shifts = np.asarray(WRIST_SHIFTS, dtype=np.float64)
    K = 8 + 8 * shifts.size + NUMERIC_SEEDS
    params = np.array([40, 1e-12, tol, DUPLICATE_TOL, _ik.TOL_POSITION, _ik.TOL_ROTATION, 40, NEAR_SINGULAR,
                       NUMERIC_NEAR], dtype=np.float64)
    lo_c, hi_c = np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64)
    per = np.ascontiguousarray(_ik._periods(chain, lo, hi), dtype=np.float64)
    ref_c = np.ascontiguousarray(ref, dtype=np.float64)
    tg = _ik._pack(target, False)
    cap = _fast.kernels(chain).cap
    frame = len(chain.frame_names) - 1
    return _kernel_candidates(B, K, 6, lambda *out: _fast._ck.closed6_cal(
        geom, tg, cap, frame, params, S, shifts, ref_c, lo_c, hi_c, per, *out))


def _srs_kernel(chain: Chain) -> bool:
    """Whether the compiled kernel serves an S-R-S chain (`srs7`, with the 6R kernels)."""
    from kinchain.kinematics import _fast

    return (chain.dof == 7 and _ik._use_kernel(chain, None) and hasattr(_fast._ck, "closed6")
            and hasattr(_fast._ck, "srs7"))


def _srs7(chain: Chain, cf: ClosedForm, target: FloatArray, psi: FloatArray, tol: float,
          ) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray, FloatArray]:
    """An S-R-S chain in the compiled kernel (`srs7`), the numpy path's steps one target at a
    time: `_solve_srs` (on the idealised geometry for a near-class chain, then `_wrist_seeds`),
    `_assemble`'s refinement with the arm angle, filtering by `tol` and `_dedupe`. Returns the
    candidate columns q (B, K, 7), keep (B, K), margins (B, K, 3) and residuals (B, K), for
    `_gather6`."""
    from kinchain.kinematics import _fast

    B = target.shape[0]
    hit = chain._cache.get("srs7")  # (W of the class, the (idealised) geometry's vector)
    if hit is not None and hit[0] is cf.W:
        geom = hit[1]
    else:
        W, P, a, b = _idealised(cf) if not cf.exact else (cf.W, cf.P, cf.point_a, cf.point_b)
        assert a is not None and b is not None
        minv = _ik_inv_home(chain)
        geom = np.concatenate([np.asarray(W, float).reshape(21), np.asarray(P, float).reshape(21),
                               np.asarray(a, float), np.asarray(b, float), minv[:3, :3].reshape(9), minv[:3, 3],
                               [ROOT_SLACK]])
        chain._cache["srs7"] = (cf.W, geom)
    shifts = np.asarray(() if cf.exact else WRIST_SHIFTS, dtype=np.float64)
    K = 8 + 16 * shifts.size
    # (a near-class chain's straight-elbow candidates keep the arm angle: `_assemble`)
    params = np.array([10 if cf.exact else 40, 1e-12, tol, DUPLICATE_TOL, NEAR_SINGULAR,
                       SINGULAR_TOL if cf.exact else -1.0])
    tg = _ik._pack(target, False)
    ps = np.ascontiguousarray(psi, dtype=np.float64)
    cap = _fast.kernels(chain).cap
    frame = len(chain.frame_names) - 1
    return _kernel_candidates(B, K, 7, lambda *out: _fast._ck.srs7(geom, tg, ps, cap, frame, params, shifts, *out))


def _gather6(chain: Chain, q: FloatArray, keep: np.ndarray, marg: FloatArray, pe: FloatArray, re: FloatArray,
             ref: FloatArray) -> _Assembled:
    """`_gather` of the compiled kernel's refined solutions (`_closed6`, `_closed6_cal`, `_srs7`; two passes: the
    counts, then the padded arrays); ranges of more than 60 turns (the kernel keeps 64 copies of
    a joint) take `_gather`."""
    from kinchain.kinematics import _fast

    lo, hi = _ik._bounds(chain)
    span = np.where(np.isfinite(lo) & np.isfinite(hi), hi - lo, 0.0)
    if not hasattr(_fast._ck, "closed6_gather") or span.max(initial=0.0) > 60 * TWO_PI:
        return _gather(chain, q, keep, marg, pe, re, ref, 8)
    B, dof = q.shape[0], q.shape[2]
    kp = np.ascontiguousarray(keep, dtype=np.float64)
    lo_c, hi_c = np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64)
    ref_c = np.ascontiguousarray(ref, dtype=np.float64)
    cnt = np.zeros(B)
    none = np.zeros(0)

    def run(kmax: int, *out: FloatArray) -> None:
        bufs = out or (none,) * 5
        _ik._run_pieces(B, lambda i0, i1: _fast._ck.closed6_gather(
            q, kp, marg, pe, re, ref_c, lo_c, hi_c, SINGULAR_TOL, cnt, kmax, *bufs, i0, i1))

    run(0)
    count = cnt.astype(np.int64)
    Kmax = int(count.max()) if B else 0
    Q = np.empty((B, Kmax, dof))
    F = np.empty((B, Kmax, 3))
    Br = np.empty((B, Kmax))
    PE = np.empty((B, Kmax))
    RE = np.empty((B, Kmax))
    if Kmax:
        run(Kmax, Q, F, Br, PE, RE)
    return Q, count, F > 0.5, Br.astype(np.int64), PE, RE


def _ik_inv_home(chain: Chain) -> FloatArray:
    return _inv44(np.asarray(chain.home))


def _check_target(chain: Chain, T: Any) -> tuple[FloatArray, tuple[int, ...], bool]:
    arr = np.asarray(T)
    position_only = arr.ndim >= 1 and arr.shape[-1] == 3 and not (arr.ndim >= 2 and arr.shape[-2:] == (4, 4))
    if position_only:
        tgt = check_array(T, "T", (3,), dtype=np.float64)
        return tgt.reshape(-1, 3), tgt.shape[:-1], True
    if arr.ndim < 2 or arr.shape[-2:] != (4, 4):
        raise KinchainError(f"expected `T` with shape (..., 4, 4) or (..., 3), got {arr.shape}")
    tgt = np.asarray(check_transform(T, "T"), dtype=np.float64)
    return tgt.reshape(-1, 4, 4), tgt.shape[:-2], False


def _check_ref(chain: Chain, q_ref: Any, batch: tuple[int, ...], name: str) -> FloatArray:
    B = int(np.prod(batch)) if batch else 1
    if q_ref is None:
        return np.broadcast_to(_ik._mid(chain), (B, chain.dof)).copy()
    qa = check_array(q_ref, name, (chain.dof,), dtype=np.float64)
    try:
        return np.broadcast_to(qa, (*batch, chain.dof)).reshape(B, chain.dof).copy()
    except ValueError:
        raise KinchainError(f"expected `{name}` with shape ({chain.dof},) or {(*batch, chain.dof)}, "
                            f"got {qa.shape}") from None


def ik_all(
    chain: Chain,
    T: Any,
    *,
    q_ref: Any = None,
    arm_angle: Any = 0.0,
    free: Any = None,
    tol: float = 1e-10,
    seeds: int = 200,
    random_state: int | None = 0,
) -> IKAllResult:
    """Every inverse-kinematics solution of targets T (..., 4, 4) (positions (..., 3) for a 3R,
    4R or 5R chain), in closed form where `closed_form` finds a class, else from the numerical solver
    (see the module notes).

    Parameters
    ----------
    chain : Chain
    T : array_like (..., 4, 4) or (..., 3)
        Target poses ``T_sd`` of the end-effector in {s}.
    q_ref : array_like (dof,) or (..., dof), optional
        The solutions are sorted by their distance to it (default: the middle of the range; 0
        for unbounded joints); unbounded revolute joints are given within π of it.
    arm_angle : float or array_like (...)
        S-R-S chains: the arm angle ψ (rad) of the solutions (see `arm_angle`).
    free : array_like (k,) or (..., k), optional
        4R and 5R position families: the values of the family's free parameters
        (`ClosedForm.free_names`: the tool pitch (rad) of a pitch core, the joints outside
        the core; a number where k = 1); default: their values at q_ref. See `sweep_free`.
    tol : float
        A solution's residuals after the refinement must be below this (m, rad).
    seeds, random_state : int
        The numerical fallback: seeds per target, and the scrambling of their sequence.

    Returns
    -------
    IKAllResult

    Examples
    --------
    >>> import numpy as np, kinchain
    >>> puma = kinchain.load("puma560")
    >>> T = puma.fk([0.3, -0.5, 0.4, 0.2, 0.6, -0.1])
    >>> r = puma.ik_all(T)
    >>> r.method, int(r.count), bool(np.allclose(puma.fk(r.solutions()), T, atol=1e-12))
    ('closed-form spherical wrist', 5, True)
    """
    _ik._check_chain(chain)
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise KinchainError(f"expected `tol` to be a positive number, got {tol!r}")
    flat, batch, position_only = _check_target(chain, T)
    B = flat.shape[0]
    ref = _check_ref(chain, q_ref, batch, "q_ref")
    cf = closed_form(chain)
    usable = cf.kind is not None and cf.kind.endswith(" position") == position_only
    fr = _check_free(cf, free, ref, batch, usable)
    if fr is not None:  # a position family (4R, 5R): its own path, which keeps the free parameters
        return _family_all(chain, cf, flat, batch, ref, fr, tol, random_state)
    if usable:
        psi = None
        if cf.kind == "S-R-S":
            pa = check_array(arm_angle, "arm_angle", (), dtype=np.float64)
            try:
                psi = np.broadcast_to(pa, batch).reshape(B).copy()
            except ValueError:
                raise KinchainError(f"expected `arm_angle` with a shape that broadcasts to {batch}, got {pa.shape}") \
                    from None
        if cf.exact and cf.kind in _KERNEL_KINDS and _kernel(chain):
            # candidates, refinement and de-duplication in the compiled kernel
            qk, keep, mk, pk, rk = _closed6(chain, cf, flat, refine=(10, tol))
            Q, count, F, Br, PE, RE = _gather6(chain, qk, keep, mk, pk, rk, ref)
            return _result(chain, batch, position_only, Q, count, F, Br, PE, RE, f"closed-form {cf.kind}",
                           cf.reason, 0.0)
        if cf.kind == "S-R-S" and _srs_kernel(chain):
            # candidates at the arm angle, seeds (near class), refinement and de-dup in the kernel
            assert psi is not None
            qk, keep, mk, pk, rk = _srs7(chain, cf, flat, psi, tol)
            Q, count, F, Br, PE, RE = _gather6(chain, qk, keep, mk, pk, rk, ref)
            method = f"closed-form {cf.kind}" + ("" if cf.exact else " (idealised geometry, refined)")
            return _result(chain, batch, position_only, Q, count, F, Br, PE, RE, method, cf.reason,
                           0.0 if cf.exact else cf.deviation)
        if not cf.exact and cf.kind in _KERNEL_KINDS and _cal_kernel(chain):
            # the near-class path (idealised candidates, seeds, refinement) in the compiled kernel
            qk, keep, mk, pk, rk = _closed6_cal(chain, cf, flat, ref, tol, random_state)
            Q, count, F, Br, PE, RE = _gather6(chain, qk, keep, mk, pk, rk, ref)
            return _result(chain, batch, position_only, Q, count, F, Br, PE, RE,
                           f"closed-form {cf.kind} (idealised geometry, refined)", cf.reason, cf.deviation)
        q, ok, marg = _candidates(chain, cf, flat, psi)
        if not cf.exact:
            q, ok, marg = _wrist_seeds(chain, cf, q, ok, marg, flat)
            if cf.kind != "S-R-S":
                q, ok, marg = _numeric_seeds(chain, flat, position_only, q, ok, marg, ref, random_state)
        Q, count, F, Br, PE, RE = _assemble(chain, q, ok, marg, flat, position_only, ref, tol,
                                            10 if cf.exact else 40, cf.solutions, psi=psi, exact=cf.exact)
        method = f"closed-form {cf.kind}" + ("" if cf.exact else " (idealised geometry, refined)")
        reason, dev = cf.reason, (0.0 if cf.exact else cf.deviation)
    else:
        Q, count, F, Br, PE, RE = _fallback(chain, flat, position_only, ref, tol, seeds, random_state)
        method = "numerical fallback"
        reason = cf.reason if cf.kind is None else f"the class {cf.kind!r} does not take this kind of target"
        dev = math.nan
    return _result(chain, batch, position_only, Q, count, F, Br, PE, RE, method, reason, dev)


def _family_all(chain: Chain, cf: ClosedForm, flat: FloatArray, batch: tuple[int, ...], ref: FloatArray,
                free: FloatArray, tol: float, random_state: int | None) -> IKAllResult:
    """`ik_all` of position targets flat (B, 3) of a position family at its free parameters
    free (B, k): the closed-form candidates, for a chain near the class also seeds near its
    shoulder and elbow singularities (`_family_seeds`), refined within the motions that keep the
    free parameters (`_null_basis`), then the machinery of every class (`_assemble`)."""
    assert cf.free_rows is not None
    q, ok, marg = _candidates(chain, cf, flat, None, free)
    if not cf.exact:
        q, ok, marg = _family_seeds(chain, cf, flat, q, ok, marg, free, random_state)
    Q, count, F, Br, PE, RE = _assemble(chain, q, ok, marg, flat, True, ref, tol, 10 if cf.exact else 40,
                                        cf.solutions, None, _null_basis(cf.free_rows))
    method = f"closed-form {cf.kind}" + ("" if cf.exact else " (idealised geometry, refined)")
    return _result(chain, batch, True, Q, count, F, Br, PE, RE, method, cf.reason, 0.0 if cf.exact else cf.deviation,
                   free, cf.free_names)


def _check_free(cf: ClosedForm, free: Any, ref: FloatArray, batch: tuple[int, ...], usable: bool,
                name: str = "free") -> FloatArray | None:
    """A position family's free parameters (B, k): `free` broadcast to the batch, or their
    values at the references ref (B, dof); None for the other classes (where `free` must be
    None)."""
    C = cf.free_rows
    if C is None or not usable:
        if free is not None:
            why = "has no free parameters" if C is None else "takes position targets (..., 3)"
            raise KinchainError(f"expected no `{name}`: the closed form of the chain ({cf.kind or 'none'}) {why}")
        return None
    B, k = ref.shape[0], C.shape[0]
    if free is None:
        return ref @ C.T
    fa = check_array(free, name, (), dtype=np.float64)
    if fa.ndim == 0 or (k == 1 and fa.shape[-1] != 1):
        fa = fa[..., None]  # a number, or (...) for a single free parameter
    if fa.shape[-1] != k:
        raise KinchainError(f"expected `{name}` with shape (..., {k}) ({', '.join(cf.free_names)}), got {fa.shape}")
    try:
        return np.broadcast_to(fa, (*batch, k)).reshape(B, k).copy()
    except ValueError:
        raise KinchainError(f"expected `{name}` with shape ({k},) or {(*batch, k)} ({', '.join(cf.free_names)}), "
                            f"got {fa.shape}") from None


def sweep_free(chain: Chain, T: Any, values: Any = 36, **options: Any) -> IKAllResult:
    """`ik_all` of one position target T (3,) of a 4R or 5R position family over values of its
    free parameters: `values` an array (m, k) (or (m,) where k = 1), or a number m of values of
    each parameter (a pitch equally spaced over [-π, π), a joint over its limits, [-π, π)
    without), all their combinations (m^k rows); the result has batch (m,) or (m^k,).

    Examples
    --------
    >>> import numpy as np, kinchain
    >>> arm = kinchain.DHRobot("standard", a=[0, 0.13, 0.124, 0.126], alpha=[np.pi / 2, 0, 0, 0],
    ...                        d=[0.077, 0, 0, 0], theta=[0, 0, 0, 0]).to_chain()  # yaw + 3 pitch
    >>> arm.ik_all([0.2, 0.0, 0.1], free=-0.5).method  # position and tool pitch: 4 solutions at most
    'closed-form 4R position'
    >>> r = sweep_free(arm, [0.2, 0.0, 0.1], 12)  # over 12 pitches in [-π, π)
    >>> r.free.shape, bool(np.allclose(arm.fk(r.solutions((6,)))[:, :3, 3], [0.2, 0.0, 0.1], atol=1e-12))
    ((12, 1), True)
    """
    _ik._check_chain(chain)
    cf = closed_form(chain)
    if cf.free_rows is None:
        raise KinchainError(f"expected a chain with a position family (4R, 5R) for `sweep_free`, got "
                            f"{chain.name!r} ({cf.kind or cf.reason})")
    p = check_array(T, "T", (3,), dtype=np.float64, batch=False)
    k = cf.free_rows.shape[0]
    if isinstance(values, (int, np.integer)) and not isinstance(values, bool):
        if values < 1:
            raise KinchainError(f"expected `values` to be a positive number of values or an array, got {values}")
        m = int(values)
        lo, hi = _ik._bounds(chain)
        axes = []
        for row in cf.free_rows:
            j = int(np.argmax(np.abs(row)))
            if np.count_nonzero(row) == 1 and np.isfinite(lo[j]) and np.isfinite(hi[j]):
                axes.append(np.linspace(lo[j], hi[j], m))
            else:
                axes.append(-math.pi + TWO_PI * np.arange(m) / m)
        grid = np.stack([g.reshape(-1) for g in np.meshgrid(*axes, indexing="ij")], axis=-1)
    else:
        va = np.asarray(values, dtype=float)
        grid = check_array(va[:, None] if k == 1 and va.ndim == 1 else va, "values", (k,), dtype=np.float64)
        grid = grid.reshape(-1, k)
    return ik_all(chain, np.broadcast_to(p, (grid.shape[0], 3)), free=grid, **options)


def _result(chain: Chain, batch: tuple[int, ...], position_only: bool, Q: FloatArray, count: np.ndarray,
            F: np.ndarray, Br: np.ndarray, PE: FloatArray, RE: FloatArray, method: str, reason: str,
            dev: float, free: FloatArray | None = None, free_names: tuple[str, ...] = ()) -> IKAllResult:
    K = Q.shape[1]
    return IKAllResult(
        q=Q.reshape(*batch, K, chain.dof),
        count=count.reshape(batch),
        flags={nm: F[..., i].reshape(*batch, K) for i, nm in enumerate(FLAG_NAMES)},
        branch=Br.reshape(*batch, K),
        position_error=PE.reshape(*batch, K),
        rotation_error=(PE * 0 if position_only else RE).reshape(*batch, K),
        method=method,
        reason=reason,
        deviation=dev,
        free=None if free is None else free.reshape(*batch, free.shape[-1]),
        free_names=free_names,
    )


def _fallback(chain: Chain, flat: FloatArray, position_only: bool, ref: FloatArray, tol: float, seeds: int,
              random_state: int | None) -> _Assembled:
    """The numerical solver from `seeds` seeds per target (q_ref's copy first, then a
    scrambled Halton sequence over the limits), the converged ones clustered."""
    if not isinstance(seeds, (int, np.integer)) or isinstance(seeds, bool) or seeds < 1:
        raise KinchainError(f"expected `seeds` to be a positive integer, got {seeds!r}")
    lo, hi = _ik._bounds(chain)
    s_lo, s_hi = _ik.seed_range(chain)
    S = np.clip(_ik._restart_seeds(s_lo, s_hi, int(seeds), random_state), lo, hi)
    B, dof = flat.shape[0], chain.dof
    q0 = np.repeat(S[None], B, axis=0)
    q0[:, 0] = np.clip(ref, lo, hi)
    tg = np.repeat(flat, seeds, axis=0)
    r = _ik.solve_ik(chain, tg, q0.reshape(-1, dof), seeds=1, nullspace=False, wrap=False,
                     tol_position=min(tol, 1e-10), tol_rotation=min(tol, 1e-10))
    q = r.q.reshape(B, seeds, dof)
    ok = r.success.reshape(B, seeds)
    return _assemble(chain, q, ok, None, flat, position_only, ref, tol)


def sweep_arm_angle(chain: Chain, T: Any, psi: Any = 36, **options: Any) -> IKAllResult:
    """`ik_all` of one target T (4, 4) of an S-R-S chain over arm angles: `psi` is an array of
    angles (m,) or a number of equally spaced ones over [-π, π); the result has batch (m,)."""
    Ta = check_transform(T, "T", batch=False)
    if isinstance(psi, (int, np.integer)) and not isinstance(psi, bool):
        if psi < 1:
            raise KinchainError(f"expected `psi` to be a positive number of angles or an array, got {psi}")
        psi = -math.pi + TWO_PI * np.arange(int(psi)) / int(psi)
    pa = check_array(psi, "psi", (), dtype=np.float64).reshape(-1)
    return ik_all(chain, np.broadcast_to(Ta, (pa.size, 4, 4)), arm_angle=pa, **options)


def ik_branch(chain: Chain, T: Any, branch_of: Any, *, tol: float = 1e-10) -> _ik.IKResult:
    """The solution of targets T (..., 4, 4) on the same branch as `branch_of` (dof,) or
    (..., dof): the closed-form solution with the same shoulder, elbow and wrist roots (and,
    for S-R-S chains, the same arm angle; for 4R/5R position families, the same free
    parameters), its 2π copy nearest `branch_of` within the limits. A chain in no class: the
    numerical solver seeded with `branch_of` (the nearest solution). Returns a
    `kinchain.kinematics.ik.IKResult` (success False where the branch does not reach the target
    within the limits; q is then `branch_of`)."""
    _ik._check_chain(chain)
    flat, batch, position_only = _check_target(chain, T)
    B, dof = flat.shape[0], chain.dof
    qref = _check_ref(chain, branch_of, batch, "branch_of")
    cf = closed_form(chain)
    if cf.kind is None or cf.kind.endswith(" position") != position_only:
        lo, hi = _ik._bounds(chain)  # the seed within the limits (the solver refuses others)
        return _ik.solve_ik(chain, T, np.clip(qref, lo, hi).reshape(*batch, dof), seeds=1, tol_position=tol,
                            tol_rotation=tol)
    rev = _ik._revolute(chain)
    lo, hi = _ik._bounds(chain)
    psi = arm_angle(chain, qref) if cf.kind == "S-R-S" else None
    # a position family: at the free parameters of the reference
    fr = None if cf.free_rows is None else qref @ cf.free_rows.T
    basis = None if cf.free_rows is None else _null_basis(cf.free_rows)
    # the slot of the reference: the candidate of its own pose nearest it
    Tref = chain.fk(qref)
    tref = Tref[:, :3, 3] if position_only else Tref
    qc, okc, _ = _candidates(chain, cf, tref, psi, fr)
    d = np.abs(_wrapped_delta(qc - qref[:, None, :], rev)).max(axis=-1)
    d = np.where(okc, d, np.inf)
    slot = np.argmin(d, axis=1)
    q, ok, _ = _candidates(chain, cf, flat, psi, fr)
    rows = np.arange(B)
    qs, oks = q[rows, slot], ok[rows, slot] & np.all(np.isfinite(q[rows, slot]), axis=1)
    qs, pe, re = _refine(chain, np.where(oks[:, None], qs, qref), flat, position_only, iters=10 if cf.exact else 40,
                         psi=psi, basis=basis)
    # the copy nearest the reference, then into the limits where a turn allows
    qs = np.where(rev, qref + _wrapped_delta(qs - qref, rev), qs)
    for sign in (1.0, -1.0):
        qs = np.where(rev & (qs < lo) & (qs + TWO_PI <= hi) if sign > 0 else rev & (qs > hi) & (qs - TWO_PI >= lo),
                      qs + sign * TWO_PI, qs)
    inside = np.all((qs >= lo - 1e-10) & (qs <= hi + 1e-10), axis=1)
    success = oks & inside & (pe <= tol) & (re <= tol)
    qs = np.where(success[:, None], np.clip(qs, lo, hi), qref)
    return _ik.IKResult(
        q=qs.reshape(*batch, dof),
        success=success.reshape(batch),
        position_error=pe.reshape(batch),
        rotation_error=(pe * 0 if position_only else re).reshape(batch),
        iterations=np.zeros(batch, dtype=np.int64),
        seeds_used=np.ones(batch, dtype=np.int64),
    )
