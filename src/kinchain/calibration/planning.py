"""Pose planning: choose k measurement configurations that maximise an observability index.

From K candidates (random within the joint limits, or given), with the identifiable subset and
the column scaling fixed by the whole candidate set, a greedy pass adds the candidate that
most increases the index (the regularised log-determinant, i.e. D-optimality, until the
selection has full rank), then exchange passes (Fedorov-style) swap a selected pose for a
candidate while that raises the index. Singular values of the selection are the square roots
of the eigenvalues of ``Σ_i B_iᵀ B_i`` over the selected poses' scaled blocks B_i.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import solve_triangular

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.identifiability import (
    Identifiability,
    identifiability,
    observability_indices,
    weighted_matrix,
)
from kinchain.calibration.model import as_model
from kinchain.calibration.simulate import random_configurations

__all__ = ["INDICES", "PosePlan", "choose_units", "plan_observations", "plan_poses"]

INDICES = ("O1", "O2", "O3", "O4", "O5")


@dataclass(frozen=True, eq=False)
class PosePlan:
    """The selected configurations ``q`` (k, n), their rows ``chosen`` in the candidates, the
    observability indices of the selection and of k random candidates (for comparison), and
    the identifiability of the whole candidate set."""

    q: FloatArray
    chosen: FloatArray
    index: str
    indices: dict[str, float]
    random_indices: dict[str, float]
    identifiability: Identifiability


def _score(eigs: FloatArray, index: str, m: int) -> FloatArray:
    s = np.sqrt(np.clip(eigs, 0.0, None))  # ascending
    if index == "O1":
        return np.sum(np.log(np.maximum(s, 1e-300)), axis=-1)
    if index == "O2":
        return s[..., 0] / s[..., -1]
    if index == "O3":
        return s[..., 0]
    if index == "O4":
        return s[..., 0] ** 2 / s[..., -1]
    return 1.0 / np.sum(1.0 / np.maximum(s, 1e-300), axis=-1)


def plan_poses(
    robot: Any,
    k: int,
    *,
    candidates: Any = 1000,
    index: str = "O1",
    r: int = 6,
    fixed: Iterable[str] | str | None = None,
    sigma_pos: float = 1e-4,
    sigma_rot: float = 1e-4,
    exchange_passes: int = 2,
    seed: int | None = 0,
) -> PosePlan:
    """Select `k` configurations from `candidates` (a count of random ones or an (K, n) array)."""
    if index not in INDICES:
        raise KinchainError(f"expected `index` to be one of {INDICES}, got {index!r}")
    model = as_model(robot)
    rng = np.random.default_rng(seed)
    if isinstance(candidates, (int, np.integer)):
        if candidates < 1:
            raise KinchainError(f"expected a positive number of candidates, got {candidates}")
        Q = random_configurations(model, int(candidates), rng)
    else:
        Q = np.asarray(candidates, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != model.dof or not np.all(np.isfinite(Q)):
            raise KinchainError(
                f"expected finite `candidates` with shape (K, {model.dof}), got {Q.shape}"
            )
    K = Q.shape[0]
    k = int(k)
    if not 1 <= k <= K:
        raise KinchainError(f"expected 1 <= k <= {K} (the number of candidates), got {k}")
    ident = identifiability(model, Q, r=r, fixed=fixed, sigma_pos=sigma_pos, sigma_rot=sigma_rot)
    free = np.flatnonzero(ident.mask())
    A, _ = weighted_matrix(model, Q, r, np.full(K, sigma_pos), np.full(K, sigma_rot))
    B = (A[:, free] / ident.scale[free]).reshape(K, r, len(free)) * np.sqrt(K)
    G = np.swapaxes(B, 1, 2) @ B  # (K, p, p) per-candidate information
    chosen = choose_units(G, k, index, r, exchange_passes)
    p = len(free)

    def indices_of(rows: Any) -> dict[str, float]:
        Bs = B[np.asarray(rows)].reshape(-1, p) / np.sqrt(K)
        return observability_indices(np.linalg.svd(Bs, compute_uv=False), len(rows))

    rand = rng.choice(K, size=k, replace=False)
    return PosePlan(
        q=Q[chosen],
        chosen=np.array(chosen),
        index=index,
        indices=indices_of(chosen),
        random_indices=indices_of(rand),
        identifiability=ident,
    )


def choose_units(
    G: Any, k: int, index: str = "O1", rows_per_unit: int = 1, exchange_passes: int = 2
) -> list[int]:
    """The greedy + exchange choice of `k` of the K units whose information matrices
    ``G_u = B_uᵀ B_u`` (K, p, p) are given (B_u: the unit's rows of the scaled calibration
    matrix): D-optimal (O1) until the selection has full rank, then `index`. One planner for
    poses (`plan_poses`) and every observation type (`plan_observations`)."""
    K, p = G.shape[0], G.shape[1]
    eps = 1e-9 * float(np.trace(G.sum(axis=0))) / max(p, 1)
    # D-optimality (O1, and every choice before full rank) by the matrix determinant lemma: a
    # unit's information has rank R <= its rows, G_u = F_u F_uᵀ (F_u from G_u's eigenvectors,
    # once), so with M = L Lᵀ, log det(M + G_u) = log det M + log det(I_R + C_uᵀ C_u), C_u =
    # L⁻¹ F_u: K p² R work per step instead of the K p³ of the eigenvalues of every M + G_u (the
    # planner of a 7-joint arm, 1000 candidates, 40 poses: 120 such steps)
    lam, V = np.linalg.eigh(G)
    keep = lam > 1e-13 * np.maximum(lam[..., -1:], 1e-300)
    R = max(int(keep.sum(axis=-1).max()), 1)
    F = V[..., -R:] * np.sqrt(np.where(keep, lam, 0.0)[..., -R:])[..., None, :]  # (K, p, R)

    def logdet(M: FloatArray) -> float:
        return 2.0 * float(np.sum(np.log(np.diag(np.linalg.cholesky(M)))))

    def d_scores(M: FloatArray, avail: FloatArray) -> FloatArray:
        """Σ log s (the O1 score, ½ log det) of M + G_u for the units `avail`."""
        L = np.linalg.cholesky(M)
        C = solve_triangular(L, np.eye(p), lower=True, check_finite=False) @ F[avail]  # L⁻¹ F_u
        S = np.swapaxes(C, 1, 2) @ C + np.eye(R)
        return 0.5 * (logdet(M) + np.linalg.slogdet(S)[1])

    def best(M: FloatArray, avail: FloatArray, full_rank: bool) -> tuple[int, float]:
        if index == "O1" or not full_rank:
            sc = d_scores(M, avail)
        else:
            sc = _score(np.linalg.eigvalsh(M[None] + G[avail]), index, k)
        j = int(np.argmax(sc))
        return int(avail[j]), float(sc[j])

    chosen: list[int] = []
    M = eps * np.eye(p)
    for _ in range(k):
        avail = np.setdiff1d(np.arange(K), chosen)
        full = len(chosen) * rows_per_unit >= p and np.linalg.matrix_rank(M - eps * np.eye(p)) == p
        j, _ = best(M, avail, full)
        chosen.append(j)
        M = M + G[j]
    final_full = np.linalg.matrix_rank(M - eps * np.eye(p)) == p
    if index == "O1" or not final_full:
        cur = 0.5 * logdet(M)
    else:
        cur = float(_score(np.linalg.eigvalsh(M)[None], index, k)[0])
    for _ in range(max(int(exchange_passes), 0)):
        improved = False
        for pos in range(k):
            Mi = M - G[chosen[pos]]
            avail = np.setdiff1d(np.arange(K), chosen)
            if avail.size == 0:
                break
            j, sc = best(Mi, avail, final_full)
            if sc > cur * (1 + 1e-9) + 1e-12:
                chosen[pos], M, cur, improved = j, Mi + G[j], sc, True
        if not improved:
            break
    return chosen


def plan_observations(robot: Any, candidates: Any, k: int, *, register: bool = False, exchange_passes: int = 0) -> Any:
    """Choose `k` of the candidate observations (rows; pairs for distances) that make the
    parameters best identifiable: the planner of `plan_poses` (`choose_units`, D-optimal) on
    the scaled calibration matrix of every type (`kinchain.calibration.blocks`), at the
    nominal model.

    The candidates are observations that can be made (configurations that reach the plane or
    the socket, pairs within the ballbar's reach); their measured values are not used, only
    where the rows are. Returns the chosen subset, of the same types.
    """
    from kinchain.calibration.blocks import blocks_of, data_rows, data_subset
    from kinchain.calibration.identifiability import analyse
    from kinchain.calibration.observations import Observations
    from kinchain.calibration.problem import Problem
    from kinchain.calibration.solver import _registration, held_by_types

    nominal = as_model(robot)
    blocks = blocks_of(candidates)
    problem = Problem(nominal, blocks)
    start = nominal
    if register:
        reg = _registration(nominal, blocks, [])
        start = nominal if reg is None else reg.model
    stack = problem.evaluate(start, problem.initial_states(start))
    assert stack.A is not None
    Aw = stack.A * stack.w[:, None]
    ident = analyse(
        Aw, problem.names, start, problem.configurations(), fixed_by_user=[],
        fixed_by_model=held_by_types(nominal, blocks, []), n_units=problem.n_units, r=problem.r,
    )
    free = np.flatnonzero(ident.mask())
    Bs = Aw[:, free] / ident.scale[free]
    G: Any = np.zeros((problem.n_units, len(free), len(free)))
    np.add.at(G, stack.group, np.einsum("mi,mj->mij", Bs, Bs))
    k = int(k)
    n = data_rows(candidates)
    if not 1 <= k <= n:
        raise KinchainError(f"expected 1 <= k <= {n} (the candidates), got {k}")
    chosen = sorted(choose_units(G, k, "O1", 1, exchange_passes))
    out = data_subset(candidates, chosen)
    if isinstance(out, Observations):
        return Observations(
            points=out.points, distances=out.distances, planes=out.planes, fixed=out.fixed,
            source=f"{candidates.source} (planned: {k} of {n})",
        )
    return out
