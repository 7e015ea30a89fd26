"""Inverse kinematics: batched damped least squares (Levenberg–Marquardt) with joint limits,
restarts and a null-space secondary objective for redundant arms.

Conventions: SI units and radians. A target is a pose ``T_sd`` (..., 4, 4) of the chosen frame
(the end-effector by default) in the space frame {s}, or a position ``p_sd`` (..., 3) only.
The error of a configuration q is ``e = [ω_e; p_e]`` with ``p_e = p_d - p(q)`` (m) and
``ω_e = log(R_d R(q)ᵀ)`` (rad, the rotation that takes the current orientation to the
target's, in {s}); its Jacobian is the geometric one, ``J = [J_ω; J_v - [p] J_ω]`` from the
space Jacobian ``[J_ω; J_v]``, since the space twist's v is the velocity of the point at the
origin of {s} and the end-effector point moves with ``v + ω × p``. The residuals reported are
``|p_e|`` (m) and ``|ω_e|`` (rad, the angle between the orientations).

The method, per target:

1. Levenberg–Marquardt: ``(JᵀJ + λI) Δq = Jᵀe`` with ``λ = 0.1·½|e|² + 1e-9`` (damping
   proportional to the squared error, after Chan & Lawrence 1988 and Sugihara 2011): strong far
   from the target, vanishing at it, so that the last iterations are Gauss–Newton and converge
   quadratically (residuals ~1e-15, not 1e-6). Every step is taken.
2. Joint limits: a step past a limit is clipped to it, and a joint at a limit that the descent
   direction ``Jᵀe`` pushes outwards is held there (its column dropped from J), so that the
   projected iteration still converges on the other joints. A revolute coordinate whose range
   spans a full turn (±π, ±2π) is wrapped by whole turns into its range instead of clipped.
3. Seeds: first `q0` (or the middle of the joint range), then ``seeds - 1`` configurations of
   a scrambled Halton sequence over the limits (scrambling seeded by `random_state`; the same
   sequence for every target, so that a batched call equals the loop over its targets). A seed
   is given up after `max_iter` iterations, or when ``|e|²`` has not dropped tenfold in the
   last 10 (a local minimum or an unreachable target: converging runs are quadratic).
   Success: ``|p_e| <= tol_position`` and ``|ω_e| <= tol_rotation``.
4. Redundant chains (more coordinates than task components: dof > 6, or dof > 3 for a
   position): once a target is reached, the solution moves in the null space of J towards the
   reference ``q_ref`` (`q0` or the middle of the range), ``Δq = N z`` with
   ``z = gain (q_ref - q)``, ``N = I - J⁺J`` (at most 0.3 per move), each move followed by 4
   Gauss–Newton steps ``J⁺e`` and kept only while the target is still met and q gets closer
   (Liégeois 1977's gradient projection).

Two implementations of the same method: a compiled kernel (C, one target at a time, batches
split over threads; ``backend='fast'``, the default when the extension is built) and the numpy
reference (``backend='numpy'``: all targets of a batch in arrays of shape (B, ...), with FK and
Jacobians from `Chain.fk` / `Chain.jacobian`). They take the same iterations and agree to
rounding.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, check_array, check_transform
from kinchain.lie.so3 import _log as _so3_log

if TYPE_CHECKING:
    from kinchain.kinematics.chain import Chain

__all__ = ["IKResult", "seed_range", "solve_ik"]

#: Default tolerances on the residuals (m and rad).
TOL_POSITION = 1e-10
TOL_ROTATION = 1e-10


@dataclass(frozen=True, eq=False)
class IKResult:
    """Solutions of `solve_ik` (shapes for a batch of targets with shape ``batch``).

    Attributes
    ----------
    q : ndarray (*batch, dof)
        Joint coordinates (rad, m); for a target that was not reached, the best configuration
        found (smallest ``|e|²``).
    success : ndarray of bool (*batch,)
        Target reached within both tolerances, inside the joint limits.
    position_error : ndarray (*batch,)
        ``|p_d - p(q)|`` (m).
    rotation_error : ndarray (*batch,)
        Angle of ``R_d R(q)ᵀ`` (rad); 0 for position targets.
    iterations : ndarray of int (*batch,)
        Levenberg–Marquardt iterations spent on the target, over all seeds.
    seeds_used : ndarray of int (*batch,)
        Seeds tried (1: solved from the first one).
    """

    q: FloatArray
    success: np.ndarray
    position_error: FloatArray
    rotation_error: FloatArray
    iterations: np.ndarray
    seeds_used: np.ndarray

    @property
    def success_rate(self) -> float:
        """Fraction of the targets reached."""
        return float(np.mean(self.success)) if self.success.size else 1.0


#: What the solver reads of a `Chain`. `Chain.ik` calls `solve_ik`, so this module sits below
#: kinchain.kinematics.chain and checks a chain by its interface instead of importing the class.
_CHAIN_INTERFACE = ("screws", "frame_homes", "frame_index", "fk", "jacobian", "subchain", "dof",
                    "coordinate_limits", "_cache")


def _check_chain(chain: Any) -> None:
    if isinstance(chain, type) or not all(hasattr(chain, a) for a in _CHAIN_INTERFACE):
        raise KinchainError(f"expected `chain` to be a Chain, got {type(chain).__name__}")


def seed_range(chain: Chain) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds (dof,) from which random seeds are drawn: the coordinate limits
    where finite; ±π rad (revolute) or ±0.5 m (prismatic) where unbounded; a range of 2π rad
    or 1 m next to a single finite limit."""
    _check_chain(chain)
    rev = _revolute(chain)
    width = np.where(rev, 2 * math.pi, 1.0)
    l0, l1 = _bounds(chain)
    f0, f1 = np.isfinite(l0), np.isfinite(l1)
    lo = np.where(f0, l0, np.where(f1, l1 - width, -0.5 * width))
    hi = np.where(f1, l1, np.where(f0, l0 + width, 0.5 * width))
    return lo, hi


def _restart_seeds(lo: FloatArray, hi: FloatArray, k: int, random_state: int | None) -> FloatArray:
    """k restart configurations (k, dof) in [lo, hi]: a scrambled Halton sequence (Owen-type
    scrambling seeded by `random_state`, `_scrambled_halton`), which covers the joint
    space more evenly than independent uniform draws: with 10 seeds it reaches ~0.3 % more
    random targets of the UR5 and Panda (measured on 2000 targets, three seeds)."""
    if k <= 0:
        return np.zeros((0, lo.shape[0]))
    return lo + (hi - lo) * _scrambled_halton(lo.shape[0], k, random_state)


#: The first primes, the bases of the Halton coordinates (a chain has fewer coordinates).
_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79, 83, 89, 97)


def _primes(d: int) -> list[int]:
    """The first d primes."""
    primes = list(_PRIMES[:d])
    candidate = _PRIMES[-1]
    while len(primes) < d:
        candidate += 2
        if all(candidate % p for p in primes if p * p <= candidate):
            primes.append(candidate)
    return primes


def _scrambled_halton(d: int, k: int, random_state: int | None) -> FloatArray:
    """The first k points (k, d) in [0, 1)^d of the Halton sequence with random digit
    permutations (Owen 2017, "A randomized Halton algorithm in R", arXiv:1706.02808,
    Algorithm 1).

    Coordinate i is the radical inverse of the point's index in the i-th prime base b, the
    digit at each position j (j = 1 .. ceil(54 / log2 b) - 1: every position that changes a
    double) mapped through its own random permutation of 0 .. b-1. The leading zero digits are
    permuted too, so that the first points are not crowded near 0 and the coordinates of
    nearby bases are not correlated (the striping of the plain sequence).

    The permutations are Fisher–Yates shuffles driven by ``random.Random(random_state).random()``,
    whose sequence Python keeps the same across versions for a given seed (the stdlib's
    reproducibility promise): no numpy.random (~15 ms to import) or scipy.stats (~1 s) on the
    first IK call.
    """
    rng = random.Random(random_state)
    index = np.arange(k, dtype=np.int64)
    out = np.zeros((d, k))
    for i, base in enumerate(_primes(d)):
        scale = 1.0 / base
        quotient = index
        for _ in range(math.ceil(54 / math.log2(base)) - 1):
            perm = list(range(base))
            for m in range(base - 1, 0, -1):
                j = int(rng.random() * (m + 1))
                perm[m], perm[j] = perm[j], perm[m]
            quotient, digit = np.divmod(quotient, base)
            out[i] += np.asarray(perm)[digit] * scale
            scale /= base
    return out.T


def _revolute(chain: Chain) -> np.ndarray:
    names = chain.coordinate_names
    return np.array([chain.joint_types[chain.joint_names.index(n)] == "revolute" for n in names])


def _bounds(chain: Chain) -> tuple[FloatArray, FloatArray]:
    lim = chain.coordinate_limits
    if lim is None:
        return np.full(chain.dof, -np.inf), np.full(chain.dof, np.inf)
    return np.asarray(lim[:, 0], dtype=float), np.asarray(lim[:, 1], dtype=float)


def _mid(chain: Chain) -> FloatArray:
    lo, hi = _bounds(chain)
    both = np.isfinite(lo) & np.isfinite(hi)
    return np.where(both, 0.5 * (np.where(both, lo, 0.0) + np.where(both, hi, 0.0)), np.clip(0.0, lo, hi))


def _periods(chain: Chain, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """2π for revolute coordinates whose finite range spans at least a turn (a step past a
    limit is then wrapped by whole turns into the range instead of clipped: at ±π limits the
    angle just past π is the valid one just past -π), else 0."""
    span = np.where(np.isfinite(lo) & np.isfinite(hi), hi - np.where(np.isfinite(lo), lo, 0.0), 0.0)
    return np.where(_revolute(chain) & (span >= 2 * math.pi), 2 * math.pi, 0.0)


def _project(q: FloatArray, lo: FloatArray, hi: FloatArray, per: FloatArray) -> FloatArray:
    """q within the limits: wrapped by whole turns where `per` > 0, else clipped."""
    if per.any():
        out = ((q < lo) | (q > hi)) & (per > 0)
        if out.any():
            base = np.where(per > 0, lo, 0.0)
            safe = np.where(per > 0, per, 1.0)
            q = np.where(out, base + np.mod(q - base, safe), q)
    return np.clip(q, lo, hi)


def _rotvec(R: FloatArray) -> FloatArray:
    """log of rotations (B, 3, 3) as rotation vectors: ``θ / sin θ · vee(R - Rᵀ)/2``, exact near
    θ = 0 (atan2 of the sine and cosine parts); beyond θ ≈ 2.7 rad, where the axis from the
    skew part loses digits, the quaternion route of `kinchain.so3.log`."""
    v = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1
    )
    c = 0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0)
    s = np.sqrt(np.einsum("bi,bi->b", v, v))
    theta = np.arctan2(s, c)
    small = s < 1e-8
    scale = np.where(small, 1.0 + theta * theta / 6.0, theta / np.where(small, 1.0, s))
    out = scale[:, None] * v
    far = c < -0.9
    if far.any():
        out[far] = _so3_log(R[far])
    return out


class _Task:
    """Target, frame and error/Jacobian evaluation for a flat batch of B targets."""

    def __init__(self, chain: Chain, target: FloatArray, position_only: bool, frame: int | None) -> None:
        self.chain = chain
        self.target = target
        self.position_only = position_only
        self.frame = frame
        self.sub = chain
        self.cols = chain.dof
        if frame is not None and frame != len(chain.frame_names) - 1:
            if chain.coupling is not None:
                raise KinchainError("IK for a frame other than the end-effector of a chain with mimic joints "
                                    "is not supported")
            # the chain up to the frame; the joints after it do not move it (zero columns)
            self.sub = chain.subchain(None, frame)
            self.cols = chain.frame_joints[frame]
        self.m = 3 if position_only else 6

    def fk(self, q: FloatArray) -> FloatArray:
        return self.sub.fk(q[:, : self.cols])

    def error(self, T: FloatArray, idx: Any = slice(None)) -> FloatArray:
        tgt = self.target[idx]
        if self.position_only:
            return tgt - T[:, :3, 3]
        ep = tgt[:, :3, 3] - T[:, :3, 3]
        ew = _rotvec(tgt[:, :3, :3] @ np.swapaxes(T[:, :3, :3], -1, -2))
        return np.concatenate([ew, ep], axis=1)

    def jacobian(self, q: FloatArray, T: FloatArray) -> FloatArray:
        """Geometric Jacobian (B, m, dof) of the frame's point and orientation."""
        Js = self.sub.jacobian(q[:, : self.cols], kind="space")
        Jw = Js[:, :3, :]
        Jv = Js[:, 3:, :] + np.cross(np.swapaxes(Jw, 1, 2), T[:, None, :3, 3]).swapaxes(1, 2)
        J = Jv if self.position_only else np.concatenate([Jw, Jv], axis=1)
        if self.cols < self.chain.dof:
            J = np.concatenate([J, np.zeros((J.shape[0], self.m, self.chain.dof - self.cols))], axis=2)
        return J


def _norms(e: FloatArray, position_only: bool) -> tuple[FloatArray, FloatArray]:
    if position_only:
        return np.sqrt(np.einsum("bi,bi->b", e, e)), np.zeros(e.shape[0])
    ew, ep = e[:, :3], e[:, 3:]
    return np.sqrt(np.einsum("bi,bi->b", ep, ep)), np.sqrt(np.einsum("bi,bi->b", ew, ew))


def _lm(
    task: _Task,
    q_first: FloatArray,
    restarts: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    tol_p: float,
    tol_r: float,
    max_iter: int,
) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray, np.ndarray, np.ndarray]:
    """Levenberg–Marquardt for every target from `q_first` (B, dof), restarting a target that
    fails from the next row of `restarts` (S, dof) within the same loop, so that the batch stays
    large. Returns (q, success, |p_e|, |ω_e|, iterations, seeds used), the best attempt for a
    target that is never reached."""
    B, dof = q_first.shape
    per = _periods(task.chain, lo, hi)
    q = _project(q_first, lo, hi, per)
    T = task.fk(q)
    e = task.error(T)
    E = 0.5 * np.einsum("bi,bi->b", e, e)
    pe, re = _norms(e, task.position_only)
    done = (pe <= tol_p) & (re <= tol_r)
    best_q, best_E, best_p, best_r = q.copy(), E.copy(), pe.copy(), re.copy()
    iters = np.zeros(B, dtype=np.int64)
    since = np.zeros(B, dtype=np.int64)  # iterations from the current seed
    seed = np.ones(B, dtype=np.int64)  # seeds used so far
    E_check = E.copy()
    eye = np.eye(dof)
    active = np.flatnonzero(~done)
    while active.size:
        qa, Ta, ea = q[active], T[active], e[active]
        J = task.jacobian(qa, Ta)
        g = np.einsum("bmi,bm->bi", J, ea)
        # joints at a limit that the descent direction Jᵀe pushes outwards are held there
        # (their columns dropped), so that the projected step still converges
        blocked = (((qa <= lo) & (g < 0)) | ((qa >= hi) & (g > 0))) & (per == 0)
        if blocked.any():
            J = J * ~blocked[:, None, :]
            g = np.where(blocked, 0.0, g)
        # damping λ = 0.1 E + 1e-9 (Chan & Lawrence 1988's λ ∝ E): strong far from the target,
        # vanishing at it, so that the last iterations are Gauss–Newton (quadratic)
        lam = 0.1 * E[active] + 1e-9
        A = np.einsum("bmi,bmj->bij", J, J) + lam[:, None, None] * eye
        dq = np.linalg.solve(A, g[:, :, None])[:, :, 0]
        qn = _project(qa + dq, lo, hi, per)
        Tn = task.fk(qn)
        en = task.error(Tn, active)
        En = 0.5 * np.einsum("bi,bi->b", en, en)
        q[active], T[active], e[active], E[active] = qn, Tn, en, En
        iters[active] += 1
        since[active] += 1
        pa, ra = _norms(en, task.position_only)
        pe[active], re[active] = pa, ra
        ok = (pa <= tol_p) & (ra <= tol_r)
        done[active[ok]] = True
        imp = En < best_E[active]
        upd = active[imp | ok]
        best_q[upd], best_E[upd], best_p[upd], best_r[upd] = q[upd], E[upd], pe[upd], re[upd]
        # give up on a seed after max_iter iterations, or when |e|² has not dropped tenfold in
        # the last 10 (a local minimum, or a target out of reach: converging runs are quadratic)
        sa = since[active]
        check = sa % 10 == 0
        stalled = check & (En > 0.1 * E_check[active])
        E_check[active[check]] = En[check]
        give_up = ~ok & ((sa >= max_iter) | stalled)
        restart = active[give_up & (seed[active] <= restarts.shape[0])]
        if restart.size:
            qr = restarts[seed[restart] - 1]
            seed[restart] += 1
            since[restart] = 0
            Tr = task.fk(qr)
            er = task.error(Tr, restart)
            q[restart], T[restart], e[restart] = qr, Tr, er
            E[restart] = 0.5 * np.einsum("bi,bi->b", er, er)
            E_check[restart] = E[restart]
        active = active[~ok & (~give_up | np.isin(active, restart))]
    return best_q, done, best_p, best_r, iters, seed


def _use_kernel(chain: Chain, backend: str | None) -> bool:
    from kinchain.kinematics import _fast

    # an extension built before the IK kernels were added has no `ik`: the numpy path serves
    if backend is None:
        return _fast.ENABLED and chain.n_joints <= 64 and hasattr(_fast._ck, "ik_null")
    _fast.check_backend(backend)
    if backend == "numpy":
        return False
    if not _fast.available() or not hasattr(_fast._ck, "ik_null"):
        if backend == "fast":
            if _fast.available():
                raise KinchainError(
                    "the compiled kernels of kinchain predate the IK kernel; rebuild them "
                    "(pip install --force-reinstall --no-deps kinchain, or python setup.py build_ext --inplace)"
                )
            _fast.set_backend("fast")  # raises the explanatory error
        return False
    return chain.n_joints <= 64


def _pack(target: FloatArray, position_only: bool) -> FloatArray:
    """Targets as the kernel reads them: (B, 3) positions or (B, 12) rows of R (row-major), p."""
    if position_only:
        return np.ascontiguousarray(target, dtype=np.float64)
    B = target.shape[0]
    return np.ascontiguousarray(
        np.concatenate([target[:, :3, :3].reshape(B, 9), target[:, :3, 3]], axis=1), dtype=np.float64
    )


def _run_pieces(B: int, piece: Any) -> None:
    """piece(i0, i1) over [0, B), split over the kernels' thread pool for larger batches (each
    target is solved on its own, so the split does not change any result)."""
    from kinchain.kinematics import _fast

    nt = _fast._num_threads() if B >= 64 else 1
    if nt <= 1:
        piece(0, B)
        return
    from concurrent.futures import ThreadPoolExecutor

    if _fast._pool is None or _fast._pool._max_workers < nt - 1:
        _fast._pool = ThreadPoolExecutor(max_workers=nt - 1, thread_name_prefix="kinchain")
    step = max(16, -(-B // (8 * nt)))
    pieces = iter([(i, min(i + step, B)) for i in range(0, B, step)])

    def work() -> None:
        for i0, i1 in pieces:  # next() on a list iterator is atomic under the GIL
            piece(i0, i1)

    futs = [_fast._pool.submit(work) for _ in range(nt - 1)]
    work()
    for fu in futs:
        fu.result()


def _lm_compiled(
    chain: Chain,
    frame: int | None,
    position_only: bool,
    target: FloatArray,
    q_first: FloatArray,
    restarts: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    tol_p: float,
    tol_r: float,
    max_iter: int,
) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray, np.ndarray, np.ndarray]:
    """`_lm` in the compiled kernel, one target at a time in C, batches split over threads."""
    from kinchain.kinematics import _fast

    kern = _fast.kernels(chain)
    B, dof = q_first.shape
    f = len(chain.frame_names) - 1 if frame is None else frame
    tg = _pack(target, position_only)
    q0 = np.ascontiguousarray(q_first, dtype=np.float64)
    rs = np.ascontiguousarray(restarts, dtype=np.float64).reshape(-1)
    lo_c, hi_c = np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64)
    per = np.ascontiguousarray(_periods(chain, lo, hi), dtype=np.float64)
    q_out = np.empty((B, dof))
    res = np.empty((B, 5))
    _run_pieces(B, lambda i0, i1: _fast._ck.ik(
        kern.cap, f, int(position_only), tg, q0, rs, lo_c, hi_c, per, float(tol_p), float(tol_r), max_iter,
        q_out, res, i0, i1))
    return (q_out, res[:, 0] > 0.5, res[:, 1].copy(), res[:, 2].copy(), res[:, 3].astype(np.int64),
            res[:, 4].astype(np.int64))


def _nullspace_compiled(
    chain: Chain,
    frame: int | None,
    position_only: bool,
    target: FloatArray,
    q: FloatArray,
    q_ref: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    tol_p: float,
    tol_r: float,
    gain: float,
    iters: int,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """`_nullspace` in the compiled kernel."""
    from kinchain.kinematics import _fast

    kern = _fast.kernels(chain)
    B = q.shape[0]
    f = len(chain.frame_names) - 1 if frame is None else frame
    tg = _pack(target, position_only)
    qo = np.array(q, dtype=np.float64, order="C", copy=True)
    qr = np.ascontiguousarray(q_ref, dtype=np.float64)
    lo_c, hi_c = np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64)
    per = np.ascontiguousarray(_periods(chain, lo, hi), dtype=np.float64)
    res = np.empty((B, 2))
    _run_pieces(B, lambda i0, i1: _fast._ck.ik_null(
        kern.cap, f, int(position_only), tg, qo, qr, lo_c, hi_c, per, float(tol_p), float(tol_r), gain, iters,
        res, i0, i1))
    return qo, res[:, 0].copy(), res[:, 1].copy()


def _nullspace(
    task: _Task,
    q: FloatArray,
    q_ref: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    tol_p: float,
    tol_r: float,
    gain: float,
    max_iter: int,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Move solved configurations (B, dof) towards q_ref in the null space of the task,
    keeping each move only when the target is still met; returns (q, |p_e|, |ω_e|)."""
    per = _periods(task.chain, lo, hi)
    B, _ = q.shape
    T = task.fk(q)
    e = task.error(T)
    pe, re = _norms(e, task.position_only)
    eye_m = np.eye(task.m)
    active = np.arange(B)
    for _ in range(max_iter):
        if active.size == 0:
            break
        qa = q[active]
        J = task.jacobian(qa, T[active])
        Jt = np.swapaxes(J, 1, 2)
        JJt = J @ Jt + 1e-12 * eye_m
        z = gain * (q_ref[active] - qa)
        Nz = z - (Jt @ np.linalg.solve(JJt, (J @ z[:, :, None])))[:, :, 0]
        size = np.linalg.norm(Nz, axis=1)
        Nz *= np.minimum(1.0, 0.3 / np.maximum(size, 1e-300))[:, None]
        moving = size > 1e-6  # the secondary objective to 1e-6 (rad, m): no need for more
        qn = _project(qa + Nz, lo, hi, per)
        for _k in range(4):  # Gauss–Newton back onto the target (quadratic convergence)
            Tn = task.fk(qn)
            en = task.error(Tn, active)
            Jn = task.jacobian(qn, Tn)
            Jnt = np.swapaxes(Jn, 1, 2)
            step = (Jnt @ np.linalg.solve(Jn @ Jnt + 1e-12 * eye_m, en[:, :, None]))[:, :, 0]
            qn = _project(qn + step, lo, hi, per)
        Tn = task.fk(qn)
        en = task.error(Tn, active)
        pn, rn = _norms(en, task.position_only)
        closer = np.linalg.norm(q_ref[active] - qn, axis=1) < np.linalg.norm(q_ref[active] - qa, axis=1)
        good = moving & (pn <= tol_p) & (rn <= tol_r) & closer
        acc = active[good]
        q[acc], T[acc], pe[acc], re[acc] = qn[good], Tn[good], pn[good], rn[good]
        active = acc
    return q, pe, re


def solve_ik(
    chain: Chain,
    target: Any,
    q0: Any = None,
    *,
    frame: str | int | None = None,
    seeds: int = 10,
    random_state: int | None = 0,
    tol_position: float = TOL_POSITION,
    tol_rotation: float = TOL_ROTATION,
    max_iter: int = 40,
    nullspace: bool | Any = True,
    nullspace_gain: float = 1.0,
    nullspace_iter: int = 30,
    wrap: bool = True,
    backend: str | None = None,
) -> IKResult:
    """Joint coordinates with which `chain` puts `frame` at `target` (see the module notes).

    Parameters
    ----------
    chain : Chain
    target : array_like, shape (..., 4, 4) or (..., 3)
        Target poses ``T_sd`` or positions ``p_sd`` (m) of `frame` in {s}.
    q0 : array_like, shape (dof,) or (..., dof), optional
        First seed (broadcast over the targets) and, for redundant chains, the configuration
        the null-space objective stays near; default: the middle of the joint range (0 where a
        joint is unbounded).
    frame : str or int, optional
        The frame to place (default: the end-effector).
    seeds : int
        Seeds to try per target (≥ 1): q0, then random configurations within the limits.
    random_state : int or None
        Seed of the scrambling of the Halton restart sequence (deterministic by default).
    tol_position, tol_rotation : float
        Success: ``|p_e| <= tol_position`` (m) and ``|ω_e| <= tol_rotation`` (rad).
    max_iter : int
        Levenberg–Marquardt iterations per seed.
    nullspace : bool or array_like (dof,) / (..., dof)
        Redundant chains: move towards q0 (True), towards the given configuration, or not at
        all (False).
    nullspace_gain, nullspace_iter : float, int
        Gain of the null-space step (per iteration, ≤ 0.3 rad/m) and its number of iterations.
    wrap : bool
        Give unbounded revolute coordinates within ±π of the reference (q0 or 0).
    backend : str, optional
        'fast' (the compiled per-target loop), 'numpy' (the batched numpy reference) or
        'auto'; None: the default of `kinchain.set_backend`. Both run the same method and
        agree to rounding (a target near a tie between two solutions may end at either).

    Returns
    -------
    IKResult

    Examples
    --------
    >>> import numpy as np, kinchain
    >>> ur5 = kinchain.load("ur5")
    >>> T = ur5.fk([0.1, -1.0, 1.2, -0.3, 0.5, 0.2])
    >>> r = ur5.ik(T)
    >>> bool(r.success), bool(np.allclose(ur5.fk(r.q), T, atol=1e-9))
    (True, True)
    """
    _check_chain(chain)
    for nm, v in (("tol_position", tol_position), ("tol_rotation", tol_rotation)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise KinchainError(f"expected `{nm}` to be a positive number, got {v!r}")
    for nm, v in (("seeds", seeds), ("max_iter", max_iter), ("nullspace_iter", nullspace_iter)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < (1 if nm != "nullspace_iter" else 0):
            raise KinchainError(f"expected `{nm}` to be a positive integer, got {v!r}")
    if random_state is not None and (
        not isinstance(random_state, (int, np.integer)) or isinstance(random_state, bool) or random_state < 0
    ):
        raise KinchainError(f"expected `random_state` to be None or a non-negative integer, got {random_state!r}")
    arr = np.asarray(target) if not isinstance(target, np.ndarray) else target
    position_only = arr.ndim >= 1 and arr.shape[-1] == 3 and not (arr.ndim >= 2 and arr.shape[-2:] == (4, 4))
    if position_only:
        tgt = check_array(target, "target", (3,), dtype=np.float64)
        batch = tgt.shape[:-1]
        flat_t: FloatArray = tgt.reshape(-1, 3)
    else:
        if arr.ndim < 2 or arr.shape[-2:] != (4, 4):
            raise KinchainError(f"expected `target` with shape (..., 4, 4) or (..., 3), got {arr.shape}")
        tgt = check_transform(target, "target")
        tgt = np.asarray(tgt, dtype=np.float64)
        batch = tgt.shape[:-2]
        flat_t = tgt.reshape(-1, 4, 4)
    fidx = None if frame is None else chain.frame_index(frame)
    dof = chain.dof
    B = flat_t.shape[0]
    lo, hi = _bounds(chain)
    mid = _mid(chain)
    if q0 is None:
        q_first = np.broadcast_to(mid, (B, dof)).copy()
        ref_given = False
    else:
        q0a = check_array(q0, "q0", (dof,), dtype=np.float64)
        try:
            q_first = np.broadcast_to(q0a, (*batch, dof)).reshape(B, dof).copy()
        except ValueError:
            raise KinchainError(
                f"expected `q0` with shape ({dof},) or {(*batch, dof)}, got {q0a.shape}"
            ) from None
        out_of = (q_first < lo - 1e-12) | (q_first > hi + 1e-12)
        if out_of.any():
            r, c = (int(i) for i in np.argwhere(out_of)[0])
            raise KinchainError(
                f"expected `q0` within the joint limits, got {q_first[r, c]} for "
                f"{chain.coordinate_names[c]!r} (limits [{lo[c]}, {hi[c]}])"
            )
        ref_given = True
    if isinstance(nullspace, (bool, np.bool_)):
        q_ref = q_first.copy() if nullspace else None
    else:
        qr = check_array(nullspace, "nullspace", (dof,), dtype=np.float64)
        try:
            q_ref = np.broadcast_to(qr, (*batch, dof)).reshape(B, dof).copy()
        except ValueError:
            raise KinchainError(
                f"expected `nullspace` with shape ({dof},) or {(*batch, dof)}, got {qr.shape}"
            ) from None
    task = _Task(chain, flat_t, position_only, fidx)

    key = f"ik_restarts:{int(seeds)}:{random_state}"
    restarts = chain._cache.get(key) if random_state is not None else None
    if restarts is None:  # generating the sequence costs ~1 ms: kept on the chain
        s_lo, s_hi = seed_range(chain)
        restarts = np.clip(_restart_seeds(s_lo, s_hi, seeds - 1, random_state), lo, hi)
        restarts.setflags(write=False)
        if random_state is not None:
            chain._cache[key] = restarts
    if _use_kernel(chain, backend):
        q_out, success, pos_err, rot_err, iters, used = _lm_compiled(
            chain, fidx, position_only, flat_t, q_first, restarts, lo, hi, tol_position, tol_rotation,
            int(max_iter),
        )
    else:
        q_out, success, pos_err, rot_err, iters, used = _lm(
            task, q_first, restarts, lo, hi, tol_position, tol_rotation, int(max_iter)
        )
    redundant = dof > task.m
    if redundant and q_ref is not None and nullspace_iter > 0 and success.any():
        rows = np.flatnonzero(success)
        if _use_kernel(chain, backend):
            qn, pn, rn = _nullspace_compiled(
                chain, fidx, position_only, flat_t[rows], q_out[rows], q_ref[rows], lo, hi, tol_position,
                tol_rotation, float(nullspace_gain), int(nullspace_iter),
            )
        else:
            sub = _Task(chain, flat_t[rows], position_only, fidx)
            qn, pn, rn = _nullspace(
                sub, q_out[rows].copy(), q_ref[rows], lo, hi, tol_position, tol_rotation,
                float(nullspace_gain), int(nullspace_iter),
            )
        q_out[rows], pos_err[rows], rot_err[rows] = qn, pn, rn
    if wrap:
        unb = _revolute(chain) & ~np.isfinite(lo) & ~np.isfinite(hi)
        if unb.any():
            ref = q_first if ref_given else np.zeros_like(q_out)
            d = q_out[:, unb] - ref[:, unb]
            q_out[:, unb] = ref[:, unb] + (d + math.pi) % (2 * math.pi) - math.pi
    return IKResult(
        q=q_out.reshape(*batch, dof),
        success=success.reshape(batch),
        position_error=pos_err.reshape(batch),
        rotation_error=(rot_err if not position_only else np.zeros(B)).reshape(batch),
        iterations=iters.reshape(batch),
        seeds_used=used.reshape(batch),
    )
