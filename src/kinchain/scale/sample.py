"""Datasets of sampled configurations: q, the pose, optionally the manipulability and inverse
kinematics from other seeds, as a partitioned Parquet dataset (``kinchain sample``).

The dataset is cut into partitions of `partition_size` rows; partition ``p`` holds the rows
``p * K ... (p + 1) * K - 1`` and draws them from its own random stream,
``numpy.random.SeedSequence(seed, spawn_key=(p,))`` (what ``SeedSequence(seed).spawn`` gives
its p-th child, without spawning the others). A partition depends on nothing but the spec and
its index, so the dataset is the same, bit for bit, whatever the number of workers or the
order they finish in; each partition is a task that writes its file atomically (temporary file
and rename) and is skipped when a run finds it already written for the same spec (resume).

Columns (SI units, radians): the joint coordinates under their names; ``x, y, z`` (m) and
``qw, qx, qy, qz`` (unit quaternion, w first) of the tip pose ``T_sb``; with `jacobian`
``manipulability`` (Yoshikawa's w, the product of the singular values of the 6 x dof space
Jacobian); with `ik` the solution ``ik_<joint>`` found from another seed (a random
configuration of the same stream), ``ik_success`` and the residuals ``ik_position_error``
(m) and ``ik_rotation_error`` (rad).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kinchain._atomic import write_atomic
from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.lie import so3

__all__ = [
    "MANIFEST",
    "SampleSpec",
    "partition_configurations",
    "partition_rng",
    "robot_hash",
    "sample_dataset",
    "sampling_ranges",
]

#: The manifest of a dataset directory.
MANIFEST = "_manifest.json"  # "_": pyarrow's dataset readers skip it
FORMAT = "kinchain-sample-dataset/1"
POSE = ["x", "y", "z", "qw", "qx", "qy", "qz"]


def robot_hash(chain: Chain) -> str:
    """SHA-256 (hex) of what the kinematics of `chain` depend on: names, joint types, screws,
    home frames, limits and coupling (float64 bytes); equal for equal chains, whatever file
    they came from."""
    h = hashlib.sha256()
    h.update(json.dumps([chain.name, list(chain.joint_names), list(chain.joint_types),
                         list(chain.coordinate_names), list(chain.frame_names),
                         list(map(int, chain.frame_joints))]).encode())
    for a in (chain.screws, chain.frame_homes, chain.limits, chain.coupling, chain.coupling_offset):
        if a is not None:
            h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()


def sampling_ranges(chain: Chain, prismatic_range: tuple[float, float] | None = None) -> FloatArray:
    """The ranges (dof, 2) configurations are drawn from (`kinchain.plot.workspace.sampling_ranges`:
    the joint limits; ``[-π, π]`` and `prismatic_range` where a limit is missing)."""
    from kinchain.plot.workspace import sampling_ranges as ranges

    return ranges(chain, prismatic_range)


@dataclass(frozen=True)
class SampleSpec:
    """What a dataset is: the robot, the count, the partitioning, the seed and the columns."""

    chain: Chain
    n: int
    partition_size: int = 100_000
    seed: int = 0
    ik: bool = False
    jacobian: bool = False
    ik_seeds: int = 1
    ranges: Any = None  # (dof, 2); default `sampling_ranges` (set in __post_init__)

    def __post_init__(self) -> None:
        for name in ("n", "partition_size", "ik_seeds"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise KinchainError(f"expected `{name}` to be a positive integer, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise KinchainError(f"expected `seed` to be a non-negative integer, got {self.seed!r}")
        if not isinstance(self.chain, Chain):
            raise KinchainError(f"expected `chain` to be a Chain, got {type(self.chain).__name__}")
        r = sampling_ranges(self.chain) if self.ranges is None else np.asarray(self.ranges, dtype=float)
        if r.shape != (self.chain.dof, 2) or not np.all(np.isfinite(r)) or np.any(r[:, 0] > r[:, 1]):
            raise KinchainError(f"expected finite `ranges` (lo <= hi) of shape ({self.chain.dof}, 2), got {r.shape}")
        object.__setattr__(self, "ranges", r)

    @property
    def partitions(self) -> int:
        return -(-int(self.n) // int(self.partition_size))

    def rows(self, p: int) -> int:
        """Rows of partition `p`."""
        return int(min(self.partition_size, self.n - p * self.partition_size))

    def columns(self) -> list[tuple[str, str, str]]:
        """(name, type, unit) of every column."""
        c = self.chain
        unit = ["rad" if c.joint_types[c.joint_names.index(n)] == "revolute" else "m" for n in c.coordinate_names]
        cols = [(n, "float64", u) for n, u in zip(c.coordinate_names, unit, strict=True)]
        cols += [(k, "float64", "m" if k in "xyz" else "1") for k in POSE]
        if self.jacobian:
            cols.append(("manipulability", "float64", "product of the singular values of the 6 x dof space Jacobian"))
        if self.ik:
            cols += [(f"ik_{n}", "float64", u) for n, u in zip(c.coordinate_names, unit, strict=True)]
            cols += [("ik_success", "bool", "1"), ("ik_position_error", "float64", "m"),
                     ("ik_rotation_error", "float64", "rad")]
        return cols

    def describe(self) -> dict[str, Any]:
        """The spec as JSON data (the manifest's; its hash tells a partition of this spec)."""
        return {
            "format": FORMAT,
            "robot": {"name": self.chain.name, "sha256": robot_hash(self.chain), "dof": self.chain.dof},
            "n": int(self.n),
            "partition_size": int(self.partition_size),
            "partitions": self.partitions,
            "seed": int(self.seed),
            "seed_scheme": "numpy.random.SeedSequence(seed, spawn_key=(partition,)); PCG64 via default_rng",
            "ranges": self.ranges.tolist(),
            "ik": bool(self.ik),
            "ik_seeds": int(self.ik_seeds),
            "jacobian": bool(self.jacobian),
            "columns": [{"name": n, "type": t, "unit": u} for n, t, u in self.columns()],
        }

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.describe(), sort_keys=True).encode()).hexdigest()


def partition_rng(seed: int, p: int) -> np.random.Generator:
    """The random stream of partition `p` (see the module docstring)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(p),)))


def partition_configurations(spec: SampleSpec, p: int) -> tuple[FloatArray, np.random.Generator]:
    """The configurations (rows, dof) of partition `p` and its stream (for what it draws next)."""
    if not 0 <= p < spec.partitions:
        raise KinchainError(f"expected a partition in [0, {spec.partitions}), got {p}")
    rng = partition_rng(spec.seed, p)
    r = spec.ranges
    q = r[:, 0] + (r[:, 1] - r[:, 0]) * rng.random((spec.rows(p), spec.chain.dof))
    return q, rng


def manipulability(chain: Chain, q: FloatArray) -> FloatArray:
    """Yoshikawa's manipulability of the 6 x dof space Jacobian J: the product of its
    min(6, dof) singular values, ``sqrt(det(J Jᵀ))`` (dof >= 6) or ``sqrt(det(Jᵀ J))`` (dof < 6)
    (Yoshikawa 1985), computed from the smaller Gram matrix (a determinant, not an SVD)."""
    J = chain.jacobian(q)
    Jt = np.swapaxes(J, -1, -2)
    G = J @ Jt if chain.dof >= 6 else Jt @ J
    return np.sqrt(np.maximum(np.linalg.det(G), 0.0))


def partition_columns(spec: SampleSpec, p: int) -> dict[str, Any]:
    """The columns of partition `p` (name -> array), computed (no file)."""
    chain = spec.chain
    q, rng = partition_configurations(spec, p)
    T = chain.fk(q)
    out: dict[str, Any] = {n: q[:, k] for k, n in enumerate(chain.coordinate_names)}
    quat = so3.quat_from_matrix_wxyz(T[:, :3, :3])  # FK gives rotations: no need to check them again
    for k, n in enumerate("xyz"):
        out[n] = T[:, k, 3]
    for k, n in enumerate(("qw", "qx", "qy", "qz")):
        out[n] = quat[:, k]
    if spec.jacobian:
        out["manipulability"] = manipulability(chain, q)
    if spec.ik:
        r = spec.ranges
        q0 = r[:, 0] + (r[:, 1] - r[:, 0]) * rng.random(q.shape)
        res = chain.ik(T, q0=q0, seeds=int(spec.ik_seeds), random_state=int(rng.integers(2**31)))
        for k, n in enumerate(chain.coordinate_names):
            out[f"ik_{n}"] = res.q[:, k]
        out["ik_success"] = np.asarray(res.success, dtype=bool)
        out["ik_position_error"] = res.position_error
        out["ik_rotation_error"] = res.rotation_error
    return out


def partition_name(p: int) -> str:
    return f"part-{p:06d}.parquet"


def _finished(path: Path, spec_digest: str, rows: int) -> bool:
    """Whether `path` is a complete partition of this spec (readable footer, rows, spec hash)."""
    import pyarrow.parquet as pq

    try:
        md = pq.ParquetFile(path).metadata
        meta = md.metadata or {}
        return bool(md.num_rows == rows and meta.get(b"kinchain.spec") == spec_digest.encode())
    except Exception:  # a truncated or foreign file: written again
        return False


def write_partition(spec: SampleSpec, out: str, p: int) -> dict[str, Any]:
    """Task: write partition `p` of `spec` into the directory `out` unless it is there already;
    returns ``{"partition", "rows", "ik_success", "written"}``. Idempotent."""
    from kinchain._columnar import ColumnarWriter

    path = Path(out) / partition_name(p)
    digest = spec.digest()
    rows = spec.rows(p)
    if _finished(path, digest, rows):
        import pyarrow.parquet as pq

        ok = int(np.sum(pq.read_table(path, columns=["ik_success"]).column(0).to_numpy())) if spec.ik else None
        return {"partition": p, "rows": rows, "ik_success": ok, "written": False}
    cols = partition_columns(spec, p)
    names = [c[0] for c in spec.columns()]
    types = [c[1] for c in spec.columns()]
    meta = {"kinchain.spec": digest, "kinchain.partition": str(p)}
    with ColumnarWriter(path, names, types, metadata=meta) as w:
        w.write(cols)
    ok = int(np.sum(cols["ik_success"])) if spec.ik else None
    return {"partition": p, "rows": rows, "ik_success": ok, "written": True}


def sample_dataset(
    spec: SampleSpec,
    out: str | os.PathLike[str],
    *,
    executor: Any = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> dict[str, Any]:
    """Write (or finish) the dataset of `spec` in the directory `out`; returns the manifest.

    Parameters
    ----------
    spec : SampleSpec
    out : path
        The dataset directory (made if missing). One that holds a manifest of another spec is
        refused (a dataset is never mixed); finished partitions of this spec are kept.
    executor : concurrent.futures.Executor, optional
        Where the partitions are written (`kinchain.scale.open_executor`); None: here.
    progress : callable, optional
        ``progress(partitions done, partitions, rows done)`` after each partition.
    """
    from kinchain import __version__
    from kinchain._optional import require
    from kinchain.scale.executor import run_tasks

    require("pyarrow", "parquet", "kinchain sample (Parquet datasets)")
    root = Path(out)
    if root.exists() and not root.is_dir():
        raise KinchainError(f"{out}: exists and is not a directory")
    root.mkdir(parents=True, exist_ok=True)
    desc = spec.describe()
    digest = spec.digest()
    mpath = root / MANIFEST
    if mpath.exists():
        try:
            old = json.loads(mpath.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise KinchainError(f"{mpath}: unreadable manifest ({exc}); remove it or choose another --out") from None
        if old.get("spec_sha256") != digest:
            raise KinchainError(
                f"{out}: holds another dataset (its manifest's spec differs: robot, n, seed, partition size or "
                "columns); choose another --out or remove it"
            )
    else:
        others = [f.name for f in root.iterdir() if not f.name.startswith(".")]
        if others:
            raise KinchainError(f"{out}: not empty and without a manifest ({others[0]}, ...); choose another --out")
    for stale in root.glob(".part-*"):  # temporary files of an interrupted run
        stale.unlink(missing_ok=True)
    manifest = {**desc, "kinchain_version": __version__, "spec_sha256": digest, "complete": False}
    write_atomic(mpath, json.dumps(manifest, indent=2) + "\n")
    done = rows = written = 0
    ik_ok = 0
    task = functools.partial(write_partition, spec, str(root))
    for _, res in run_tasks(task, range(spec.partitions), executor):
        done += 1
        rows += res["rows"]
        written += int(res["written"])
        ik_ok += res["ik_success"] or 0
        if progress is not None:
            progress(done, spec.partitions, rows)
    manifest.update({
        "complete": True,
        "counts": {"rows": rows, "partitions": done, **({"ik_success": ik_ok} if spec.ik else {})},
        "files": [partition_name(p) for p in range(spec.partitions)],
    })
    write_atomic(mpath, json.dumps(manifest, indent=2) + "\n")
    return {**manifest, "written_now": written}
