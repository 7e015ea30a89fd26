"""Identifiability of the calibration parameters from a set of measurement configurations.

The stacked, weighted calibration matrix Φ̄ (every measured component divided by its standard
deviation) has its columns scaled to unit norm (so metres and radians compare). Its SVD gives
the rank, the singular values σ₁ ≥ … ≥ σ_L and the observability indices (m = number of
poses, L = number of identifiable parameters):

- O1 = (σ₁ σ₂ ⋯ σ_L)^{1/L} / √m  (Borm & Menq 1991; product of the singular values),
- O2 = σ_L / σ₁  (inverse condition number; Driels & Pathre 1990),
- O3 = σ_L  (minimum singular value; Nahvi et al. 1994),
- O4 = σ_L² / σ₁  (noise amplification index; Nahvi & Hollerbach 1996),
- O5 = 1 / Σ 1/σᵢ  (Sun & Hollerbach 2008).

The identifiable subset is chosen column by column in a fixed priority order (base, tool,
then the rows 1..n, each a, α, β, d, θ): a column is kept when its component orthogonal to the
columns already kept is at least `rank_tol` (columns have unit norm), which is QR with the
columns taken in that order; the count is checked against the SVD rank. Each dropped
parameter is explained by the kept parameters it moves the tool like (its least-squares
expression in them), e.g. ``theta1 ≈ +1 base.rz``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.model import KinematicModel
from kinchain.calibration.regressor import calibration_matrix

__all__ = [
    "DEFAULT_RANK_TOL",
    "Identifiability",
    "identifiability",
    "observability_indices",
    "resolve_fixed",
]

DEFAULT_RANK_TOL = 1e-6


def resolve_fixed(names: Sequence[str], fixed: Iterable[str] | str | None) -> list[str]:
    """Parameter names matched by `fixed` (names or shell patterns like ``tool.*``, ``theta?``)."""
    if fixed is None:
        return []
    if isinstance(fixed, str):
        fixed = [s for s in fixed.replace(",", " ").split() if s]
    out: list[str] = []
    for pat in fixed:
        hits = [n for n in names if fnmatchcase(n, pat)]
        if not hits:
            raise KinchainError(
                f"`fixed`: {pat!r} matches no parameter; parameters are {', '.join(names)}"
            )
        out += [h for h in hits if h not in out]
    return [n for n in names if n in out]


def observability_indices(s: FloatArray, m: int) -> dict[str, float]:
    """O1..O5 of singular values `s` (descending, all > 0) of a matrix stacked over m poses."""
    s = np.asarray(s, dtype=float)
    if s.size == 0 or s[-1] <= 0:
        return {"O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0, "O5": 0.0}
    return {
        "O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(m)),
        "O2": float(s[-1] / s[0]),
        "O3": float(s[-1]),
        "O4": float(s[-1] ** 2 / s[0]),
        "O5": float(1.0 / np.sum(1.0 / s)),
    }


@dataclass(frozen=True, eq=False)
class Identifiability:
    """What a set of configurations can identify.

    Attributes
    ----------
    names : list of str
        Every parameter of the model (see `KinematicModel.param_names`).
    fixed_by_user : list of str
    fixed_by_model : dict str -> str
        Parameters that the parameterisation holds (the d of Hayati rows), with the reason.
    identifiable : list of str
        The subset that the solver estimates.
    unidentifiable : dict str -> str
        Dropped parameter -> why (which kept parameters it moves the tool like).
    singular_values : ndarray
        Of the scaled Φ̄ over all parameters not held (zeros included).
    singular_values_identifiable : ndarray
        Of the scaled Φ̄ restricted to the identifiable subset.
    rank : int
        Numerical rank (σᵢ > rank_tol σ₁) of the scaled Φ̄ over the parameters not held.
    condition_number : float
        σ₁ / σ_L of the identifiable subset.
    indices : dict
        O1..O5 of the identifiable subset.
    scale : ndarray (N,)
        Column norms of the weighted Φ̄ (the column scaling the solver uses).
    hayati_rows : list of int
    n_poses, r : int
    """

    names: list[str]
    fixed_by_user: list[str]
    fixed_by_model: dict[str, str]
    identifiable: list[str]
    unidentifiable: dict[str, str]
    singular_values: FloatArray
    singular_values_identifiable: FloatArray
    rank: int
    condition_number: float
    indices: dict[str, float]
    scale: FloatArray
    hayati_rows: list[int]
    n_poses: int
    r: int
    rank_tol: float = DEFAULT_RANK_TOL
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        # `analyse` hands over the explanations of the dropped parameters as a function: they
        # are text for the reports, computed on first use (the solver analyses every stage and
        # every cross-validation fold, whose explanations nobody reads)
        if callable(self.unidentifiable):
            object.__setattr__(self, "_explain", self.unidentifiable)
            object.__delattr__(self, "unidentifiable")

    if not TYPE_CHECKING:  # (to the type checker `unidentifiable` is the field it is)

        def __getattr__(self, name: str) -> Any:
            explain = self.__dict__.get("_explain") if name == "unidentifiable" else None
            if explain is None:
                raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
            value = explain()
            object.__setattr__(self, "unidentifiable", value)
            return value

    def __repr__(self) -> str:
        return (
            f"<Identifiability: {self.n_identifiable} of {len(self.names)} parameters identifiable from "
            f"{self.n_poses} poses (r = {self.r}), rank {self.rank}, condition number {self.condition_number:.4g}>"
        )

    @property
    def n_identifiable(self) -> int:
        return len(self.identifiable)

    def mask(self) -> FloatArray:
        """Boolean mask over `names` of the identifiable parameters."""
        ident = set(self.identifiable)
        return np.array([n in ident for n in self.names])

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_parameters": len(self.names),
            "n_identifiable": self.n_identifiable,
            "rank": self.rank,
            "n_poses": self.n_poses,
            "components_per_pose": self.r,
            "hayati_rows": self.hayati_rows,
            "identifiable": self.identifiable,
            "fixed_by_user": self.fixed_by_user,
            "fixed_by_model": self.fixed_by_model,
            "unidentifiable": self.unidentifiable,
            "condition_number": self.condition_number,
            "observability_indices": self.indices,
            "singular_values": self.singular_values.tolist(),
            "rank_tol": self.rank_tol,
            "warnings": self.warnings,
        }


def weighted_matrix(
    model: KinematicModel,
    q: FloatArray,
    r: int,
    sigma_pos: FloatArray,
    sigma_rot: FloatArray,
    rot_err: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Stacked Φ̄ (l·r, N), each row divided by its standard deviation, and the tool poses."""
    Phi, Tb = calibration_matrix(model, q, r=r, rot_err=rot_err)
    w = whitening(r, sigma_pos, sigma_rot)
    return (Phi * w[:, :, None]).reshape(-1, Phi.shape[-1]), Tb


def whitening(r: int, sigma_pos: FloatArray, sigma_rot: FloatArray) -> FloatArray:
    """Per-pose, per-component factors 1/σ, shape (l, r)."""
    sp = 1.0 / np.asarray(sigma_pos, dtype=float)
    if r == 3:
        return np.repeat(sp[:, None], 3, axis=1)
    sr = 1.0 / np.asarray(sigma_rot, dtype=float)
    return np.concatenate(
        [np.repeat(sr[:, None], 3, axis=1), np.repeat(sp[:, None], 3, axis=1)], axis=1
    )


def select_columns(A: FloatArray, tol: float) -> tuple[list[int], FloatArray]:
    """Greedy column selection in the given order (Gram-Schmidt, twice); A has unit columns.

    Returns the kept indices and the orthonormal basis Q of their span.
    """
    m, N = A.shape
    Qt = np.zeros((N, m))  # rows: the orthonormal basis built so far
    At = A.T.copy()  # the columns as rows, each orthogonalised in place
    kept: list[int] = []
    for j in range(N):
        v = At[j]
        k = len(kept)
        if k:  # (against an empty basis the projection is 0)
            B = Qt[:k]
            v -= B.T @ (B @ v)
            v -= B.T @ (B @ v)
        nv = math.sqrt(float(v.dot(v)))  # (numpy.linalg.norm's own sum, without its dispatch)
        if nv > tol:
            np.divide(v, nv, out=Qt[k])
            kept.append(j)
    return kept, Qt[: len(kept)].T


def identifiability(
    model: KinematicModel,
    q: Any,
    *,
    r: int = 6,
    fixed: Iterable[str] | str | None = None,
    sigma_pos: Any = 1e-4,
    sigma_rot: Any = 1e-4,
    rank_tol: float = DEFAULT_RANK_TOL,
) -> Identifiability:
    """Identifiability analysis of `model` from measurements at joint values `q` (l, n).

    Parameters
    ----------
    model : KinematicModel
        The nominal model (see `kinchain.calibration.as_model`).
    q : array_like (l, n)
        Measurement configurations.
    r : {6, 3}
        Full-pose or position-only measurements.
    fixed : names or patterns
        Parameters that the user holds at their nominal values.
    sigma_pos, sigma_rot : float or (l,)
        Standard deviations (m, rad) that weight the rows.
    rank_tol : float
        Relative tolerance of the rank decision on unit-norm columns.
    """
    from kinchain.calibration.model import as_model

    model = as_model(model)
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.dof:
        raise KinchainError(f"expected `q` with shape (l, {model.dof}), got {q.shape}")
    if r not in (3, 6):
        raise KinchainError(f"expected `r` to be 6 (pose) or 3 (position), got {r}")
    if not 0 < rank_tol < 1:
        raise KinchainError(f"expected `rank_tol` in (0, 1), got {rank_tol}")
    l = q.shape[0]
    sp = np.broadcast_to(np.asarray(sigma_pos, dtype=float), (l,))
    sr = np.broadcast_to(np.asarray(sigma_rot, dtype=float), (l,))
    names = model.param_names()
    fixed_names = resolve_fixed(names, fixed)
    by_model = hayati_held(model, fixed_names)
    A, _ = weighted_matrix(model, q, r, sp, sr)
    return analyse(
        A, names, model, q, fixed_by_user=fixed_names, fixed_by_model=by_model, n_units=l, r=r, rank_tol=rank_tol
    )


def hayati_held(model: KinematicModel, fixed: Sequence[str] = ()) -> dict[str, str]:
    """The d parameters that Hayati's β replaces, with the reason (held at nominal)."""
    return {
        f"d{i}": (
            f"held (Hayati): axes {i - 1} and {i} are nearly parallel, beta{i} replaces d{i}; "
            f"the translation along them is an earlier row's d or the base"
        )
        for i in model.hayati_d_rows
        if f"d{i}" not in fixed
    }


def analyse(
    A: FloatArray,
    names: list[str],
    model: KinematicModel,
    q: FloatArray,
    *,
    fixed_by_user: list[str],
    fixed_by_model: dict[str, str],
    n_units: int,
    r: int,
    rank_tol: float = DEFAULT_RANK_TOL,
) -> Identifiability:
    """The identifiability analysis of a stacked, weighted calibration matrix A (rows, len(names))
    of any measurement types (the model's parameters first, then the types' own unknowns).

    `q` (m, n) are every configuration the rows use: joints that never move there go last in
    the priority order, so that their own parameters (the encoder offset among them) are the
    ones reported unidentifiable. `n_units` poses (or rows) of `r` components each.
    """
    l = q.shape[0]
    held = set(fixed_by_user) | set(fixed_by_model)
    free = [j for j, nm in enumerate(names) if nm not in held]
    warnings: list[str] = []
    spread = np.ptp(q, axis=0) if l > 1 else None
    frozen = [] if spread is None else [i for i in range(model.dof) if spread[i] < 1e-9]
    for i in frozen:
        warnings.append(
            f"joint {i + 1} ({model.joint_names[i]}) has the same value in every pose: "
            f"its axis cannot be located and its offset not calibrated from these poses"
        )
    rows = {i + 1 for i in frozen}
    late = {j for j, nm in enumerate(names) if _row_of(nm) in rows} if rows else set()
    kept, unident, s_all, s_id, rank, cond, scale, notes = analyse_columns(A, names, free, rank_tol, late)
    warnings += notes
    if cond > 1e4:
        warnings.append(
            f"condition number {cond:.3g}: some kept parameters are weakly identifiable "
            "from these poses (more varied poses help; see plan-poses)"
        )
    if A.shape[0] <= len(kept):
        warnings.append(
            f"{n_units} poses give {A.shape[0]} equations for {len(kept)} parameters: the rank is limited by "
            "the data and the fit will be exact; measure many more poses than parameters"
        )
    return Identifiability(
        names=names,
        fixed_by_user=list(fixed_by_user),
        fixed_by_model=dict(fixed_by_model),
        identifiable=[names[j] for j in kept],
        unidentifiable=unident,  # type: ignore[arg-type]  # (computed on first use: __post_init__)
        singular_values=s_all,
        singular_values_identifiable=s_id,
        rank=rank,
        condition_number=cond,
        indices=observability_indices(s_id, n_units),
        scale=scale,
        hayati_rows=model.hayati_rows,
        n_poses=n_units,
        r=r,
        rank_tol=rank_tol,
        warnings=warnings,
    )


def analyse_columns(
    A: FloatArray, names: list[str], free: list[int], rank_tol: float, late: set[int] | None = None
) -> tuple[list[int], Callable[[], dict[str, str]], FloatArray, FloatArray, int, float, FloatArray, list[str]]:
    """The identifiability analysis of a stacked, weighted matrix A (rows, N) over its columns
    `free` (indices into `names`): unit-norm column scaling, the SVD rank, the greedy choice in
    priority order (the columns in `late` last; pivoted QR where it disagrees with the rank) and
    an explanation of every dropped column.

    Returns kept indices, a function giving {dropped name: why} (text for the reports, computed
    when asked), singular values of the free and of the kept columns, rank, condition number,
    the column norms (1 where a column is zero) and notes.
    """
    late = late or set()
    scale = np.linalg.norm(A, axis=0)
    tiny = scale < 1e-12 * max(float(scale.max()) if scale.size else 0.0, 1e-300)
    As = A / np.where(tiny, 1.0, scale)
    As[:, tiny] = 0.0
    Af = As[:, free]
    s_all = np.linalg.svd(Af, compute_uv=False) if Af.size else np.zeros(0)
    rank = int(np.sum(s_all > rank_tol * (s_all[0] if s_all.size else 1.0)))
    notes: list[str] = []
    cand = [j for j in free if not tiny[j] and j not in late] + [j for j in free if not tiny[j] and j in late]
    kept_local, _ = select_columns(As[:, cand], rank_tol)
    kept = sorted(cand[k] for k in kept_local)
    if len(kept) != rank:
        # Borderline columns: fall back to QR with column pivoting on the free columns.
        from scipy.linalg import qr

        _, _r, piv = qr(Af, mode="economic", pivoting=True)
        kept = sorted(free[k] for k in piv[:rank])
        notes.append(f"greedy selection found {len(kept_local)} columns, SVD rank {rank}; used pivoted QR")
    kept_set = set(kept)
    dropped = [j for j in free if j not in kept_set]
    unident = partial(_explanations, As, scale, tiny, kept, dropped, names)
    Ak = As[:, kept]
    s_id = np.linalg.svd(Ak, compute_uv=False) if Ak.size else np.zeros(0)
    cond = float(s_id[0] / s_id[-1]) if s_id.size and s_id[-1] > 0 else float("inf")
    return kept, unident, s_all, s_id, rank, cond, np.where(tiny, 1.0, scale), notes


def _explanations(
    As: FloatArray, scale: FloatArray, tiny: Any, kept: list[int], dropped: list[int], names: list[str]
) -> dict[str, str]:
    """{dropped name: why} of `analyse_columns` (As: the unit-norm columns, `scale` their norms)."""
    coefs = np.linalg.lstsq(As[:, kept], As[:, dropped], rcond=None)[0] if dropped and kept else None
    return {
        names[j]: _explain(As, scale, j, kept, names, bool(tiny[j]), None if coefs is None else coefs[:, k])
        for k, j in enumerate(dropped)
    }


def _row_of(name: str) -> int | None:
    if name.startswith(("base.", "tool.")):
        return None
    digits = name.lstrip("abcdefghijklmnopqrstuvwxyz")
    return int(digits) if digits.isdigit() else None


def _explain(
    As: FloatArray,
    scale: FloatArray,
    j: int,
    kept: list[int],
    names: list[str],
    zero: bool,
    coef: FloatArray | None,
) -> str:
    if zero or coef is None:
        return "does not move the measured tool point/pose at all in these poses"
    # In parameter units: a unit change of names[j] moves the tool like sum(c_k * unit of kept k).
    unit = coef * scale[j] / scale[kept]
    order = np.argsort(-np.abs(coef))
    terms = [f"{unit[k]:+.3g} {names[kept[k]]}" for k in order[:4] if abs(coef[k]) > 0.05]
    resid = float(np.linalg.norm(As[:, kept] @ coef - As[:, j]))
    if not terms:
        return "not identifiable from these poses"
    more = " + …" if np.sum(np.abs(coef) > 0.05) > 4 else ""
    tail = f" (unexplained part {resid:.1e})" if resid > 1e-9 else ""
    return f"moves the tool like {' '.join(terms)}{more}{tail}"
