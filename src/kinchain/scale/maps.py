"""Workspace maps as a reduction over chunks: voxel counts of the tip positions of sampled
configurations (reachability) and per voxel the mean and largest manipulability (dexterity),
for any number of samples with the memory bounded by the map, not by the samples.

The samples are those of `kinchain.scale.sample` (partition p drawn from
``SeedSequence(seed, spawn_key=(p,))``): the map of a spec is the map of the dataset
``kinchain sample`` writes for it. Each partition is a task (`partial_map`) that returns the
sparse statistics of its voxels; `workspace_map` adds them into the map in the order of the
partitions, so the map is the same whatever the number of workers (counts and maxima are
exact; the sums of manipulability are added partition by partition, which is the one-shot
sum up to rounding, about 1e-16 relative per partition).

Manipulability: Yoshikawa's w of the 6 x dof space Jacobian (`kinchain.scale.sample`).
Units: m (voxel edges, positions); w in the units of the Jacobian's singular values.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._atomic import atomic_output
from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.scale.sample import SampleSpec, manipulability, partition_configurations, robot_hash

__all__ = ["MAX_VOXELS", "VoxelGrid", "VoxelMap", "grid_for", "partial_map", "voxel_map", "workspace_map"]

#: Most voxels of a map (each costs 8 bytes per statistic).
MAX_VOXELS = 100_000_000
#: Rows of a partition processed at once inside a task (bounds a task's working memory).
SUB_CHUNK = 20_000


@dataclass(frozen=True)
class VoxelGrid:
    """A box of cubic voxels: voxel (i, j, k) spans ``lower + voxel * [i, i+1) x ...`` (m)."""

    lower: FloatArray
    voxel: float
    shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=float).reshape(3)
        object.__setattr__(self, "lower", lower)
        if not (np.isfinite(self.voxel) and self.voxel > 0):
            raise KinchainError(f"expected a positive voxel size (m), got {self.voxel!r}")
        shape = tuple(int(s) for s in self.shape)
        if len(shape) != 3 or min(shape) < 1:
            raise KinchainError(f"expected 3 positive grid dimensions, got {self.shape!r}")
        if int(np.prod(shape)) > MAX_VOXELS:
            raise KinchainError(f"a grid of {shape} voxels is more than {MAX_VOXELS:.0e}; choose a larger voxel size")
        object.__setattr__(self, "shape", shape)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def flat_index(self, P: FloatArray) -> tuple[np.ndarray, np.ndarray]:
        """(flat voxel index of each point inside the box, mask of the points inside)."""
        ijk = np.floor((np.asarray(P, dtype=float) - self.lower) / self.voxel)
        inside = np.all((ijk >= 0) & (ijk < np.array(self.shape)), axis=1)
        idx = np.ravel_multi_index(ijk[inside].astype(np.int64).T, self.shape)
        return idx, inside

    def to_dict(self) -> dict[str, Any]:
        return {"lower": self.lower.tolist(), "voxel": float(self.voxel), "shape": list(self.shape)}


def grid_for(spec: SampleSpec, voxel: float | None = None, cells: int = 64) -> VoxelGrid:
    """The grid of a map of `spec`: the bounding box of the tips of its partition 0 (a
    deterministic pilot: the same grid whatever the workers), widened by a tenth on each side;
    `voxel` (m) or `cells` along the longest side. Tips outside it are counted (`outside`)."""
    q, _ = partition_configurations(spec, 0)
    P = spec.chain.fk(q[:SUB_CHUNK])[:, :3, 3]
    lo, hi = P.min(axis=0), P.max(axis=0)
    pad = 0.1 * max(float(np.max(hi - lo)), 1e-3)
    lo, hi = lo - pad, hi + pad
    v = float(np.max(hi - lo)) / cells if voxel is None else float(voxel)
    if not (np.isfinite(v) and v > 0):
        raise KinchainError(f"--voxel: expected a positive size in m, got {voxel!r}")
    shape = tuple(int(np.ceil((h - lo_) / v)) for lo_, h in zip(lo, hi, strict=True))
    return VoxelGrid(lo, v, shape)  # type: ignore[arg-type]


@dataclass
class VoxelMap:
    """Reachability and dexterity per voxel.

    Attributes
    ----------
    grid : VoxelGrid
    counts : ndarray (nx, ny, nz) of int64
        Samples whose tip lies in the voxel (reached: counts > 0).
    w_sum, w_max : ndarray (nx, ny, nz) or None
        Sum and largest manipulability of those samples (with dexterity).
    samples, outside : int
        Samples in all, and those whose tip lies outside the grid.
    """

    grid: VoxelGrid
    counts: np.ndarray
    w_sum: np.ndarray | None = None
    w_max: np.ndarray | None = None
    samples: int = 0
    outside: int = 0
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def empty(cls, grid: VoxelGrid, dexterity: bool) -> VoxelMap:
        z = (lambda: np.zeros(grid.shape)) if dexterity else (lambda: None)
        return cls(grid, np.zeros(grid.shape, dtype=np.int64), z(), z())

    def add(self, part: dict[str, Any]) -> None:
        """Add the sparse statistics of one chunk (`partial_map`)."""
        idx = part["index"]
        self.counts.ravel()[idx] += part["counts"]  # idx unique within a part
        if self.w_sum is not None and self.w_max is not None:
            self.w_sum.ravel()[idx] += part["w_sum"]
            flat = self.w_max.ravel()
            flat[idx] = np.maximum(flat[idx], part["w_max"])
        self.samples += int(part["samples"])
        self.outside += int(part["outside"])

    @property
    def reached(self) -> np.ndarray:
        return self.counts > 0

    @property
    def w_mean(self) -> np.ndarray | None:
        """Mean manipulability per voxel (NaN where not reached)."""
        if self.w_sum is None:
            return None
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.counts > 0, self.w_sum / self.counts, np.nan)

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the map as a NumPy ``.npz`` (completely or not at all): lower, voxel, counts,
        w_sum, w_max, samples, outside and ``meta`` (JSON text)."""
        arrays: dict[str, Any] = {"lower": self.grid.lower, "voxel": np.float64(self.grid.voxel),
                                  "counts": self.counts, "samples": np.int64(self.samples),
                                  "outside": np.int64(self.outside), "meta": np.array(json.dumps(self.meta))}
        if self.w_sum is not None:
            arrays.update(w_sum=self.w_sum, w_max=self.w_max)
        with atomic_output(path, suffix=".tmp.npz") as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> VoxelMap:
        try:
            with np.load(path, allow_pickle=False) as z:
                grid = VoxelGrid(z["lower"], float(z["voxel"]), z["counts"].shape)
                return cls(grid, z["counts"], z["w_sum"] if "w_sum" in z else None,
                           z["w_max"] if "w_max" in z else None, int(z["samples"]), int(z["outside"]),
                           json.loads(str(z["meta"])))
        except (OSError, ValueError, KeyError) as exc:
            raise KinchainError(f"{path}: not a workspace map ({exc})") from None


def _sparse(grid: VoxelGrid, P: FloatArray, w: FloatArray | None) -> dict[str, Any]:
    idx, inside = grid.flat_index(P)
    uniq, inv, counts = np.unique(idx, return_inverse=True, return_counts=True)
    part: dict[str, Any] = {"index": uniq, "counts": counts.astype(np.int64), "samples": P.shape[0],
                            "outside": int(P.shape[0] - inside.sum())}
    if w is not None:
        wi = w[inside]
        part["w_sum"] = np.bincount(inv, weights=wi, minlength=uniq.size)
        wmax = np.full(uniq.size, -np.inf)
        np.maximum.at(wmax, inv, wi)
        part["w_max"] = wmax
    return part


def voxel_map(chain: Chain, grid: VoxelGrid, Q: FloatArray, *, dexterity: bool = False) -> VoxelMap:
    """The map of the configurations `Q` (m, dof) in one go (the reference of the reduction)."""
    Q = np.asarray(Q, dtype=float)
    P = chain.fk(Q)[:, :3, 3]
    out = VoxelMap.empty(grid, dexterity)
    out.add(_sparse(grid, P, manipulability(chain, Q) if dexterity else None))
    return out


def partial_map(spec: SampleSpec, grid: VoxelGrid, dexterity: bool, p: int) -> dict[str, Any]:
    """Task: the sparse statistics (voxel indices, counts, sums and maxima of w) of partition
    `p`, computed in pieces of `SUB_CHUNK` rows; a pure function of its arguments."""
    q, _ = partition_configurations(spec, p)
    chain = spec.chain
    parts = [_sparse(grid, chain.fk(q[a : a + SUB_CHUNK])[:, :3, 3],
                     manipulability(chain, q[a : a + SUB_CHUNK]) if dexterity else None)
             for a in range(0, q.shape[0], SUB_CHUNK)]
    if len(parts) == 1:
        return parts[0]
    # merge the pieces sparsely: the memory stays that of the partition, not of the grid
    uniq, inv = np.unique(np.concatenate([x["index"] for x in parts]), return_inverse=True)
    out: dict[str, Any] = {
        "index": uniq,
        "counts": np.bincount(inv, weights=np.concatenate([x["counts"] for x in parts]),
                              minlength=uniq.size).astype(np.int64),
        "samples": sum(x["samples"] for x in parts),
        "outside": sum(x["outside"] for x in parts),
    }
    if dexterity:
        out["w_sum"] = np.bincount(inv, weights=np.concatenate([x["w_sum"] for x in parts]), minlength=uniq.size)
        wmax = np.full(uniq.size, -np.inf)
        np.maximum.at(wmax, inv, np.concatenate([x["w_max"] for x in parts]))
        out["w_max"] = wmax
    return out


def workspace_map(
    spec: SampleSpec,
    grid: VoxelGrid | None = None,
    *,
    dexterity: bool = False,
    executor: Any = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> VoxelMap:
    """The reachability (and with `dexterity` the manipulability) map of the samples of
    `spec`, reduced over its partitions on `executor` (None: here); `grid` defaults to
    `grid_for`. The memory is the map plus a few partitions in flight."""
    from kinchain import __version__
    from kinchain.scale.executor import run_tasks

    grid = grid_for(spec) if grid is None else grid
    out = VoxelMap.empty(grid, dexterity)
    task = functools.partial(partial_map, spec, grid, dexterity)
    for k, (_, part) in enumerate(run_tasks(task, range(spec.partitions), executor)):
        out.add(part)
        if progress is not None:
            progress(k + 1, spec.partitions, out.samples)
    out.meta = {"robot": {"name": spec.chain.name, "sha256": robot_hash(spec.chain)}, "n": int(spec.n),
                "seed": int(spec.seed), "partition_size": int(spec.partition_size), "grid": grid.to_dict(),
                "dexterity": "manipulability of the 6 x dof space Jacobian" if dexterity else None,
                "kinchain_version": __version__}
    return out
