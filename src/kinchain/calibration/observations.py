"""More ways to measure, in one calibration: several tool points per pose, distances between
tool points, points on planes, and fixed (socket) points.

Each type of observation is a residual with analytic rows of the calibration matrix (the
same screw-motion construction as `kinchain.calibration.regressor`, evaluated at a point of
the tool rather than at the tool origin):

- **points** (a motion-capture rigid body, a T-probe, 3-SMR nests): row i sees marker k at
  ``P_ik`` in the measurement frame; ``e = P_ik − T_sb(q_i) [u_k; 1]`` with the marker's
  position ``u_k`` in the tool frame. Marker 1 is the tool origin (``u_1 = 0``: its position
  is the tool's translation); markers 2..K carry their own unknown offsets
  ``marker2.x …`` (estimated). A missing marker (an empty field) drops only that point.
  Several points make the tool orientation observable, so ``tool.r*`` are held at nominal
  (the marker offsets absorb them) and every marker offset is estimated;
- **distances** (a ballbar, a tracker's distance mode): a pair of configurations a, b with a
  measured distance d between their tool points; ``e = s d − ‖p(q_a) − p(q_b)‖`` with s = 1,
  or an unknown scale s (``distance.scale``: a ballbar of unknown length). Distances do not
  see the base;
- **planes** (a touch probe on a datum face): the tool point lies on plane j,
  ``e = c_j − n_jᵀ p(q)``; a known plane is given as ``(n, c)`` in the measurement frame, an
  unknown one has 3 parameters (``plane<ID>.a``, ``.b`` rotate the unit normal in its tangent
  plane, ``plane<ID>.c`` its offset). A plane fixes one direction per contact;
- **fixed points** (a ball in a socket): the rows of group g share one unknown point
  ``P_g`` (``point<G>.x …``): ``e = P_g − p(q)``.

σ's weight each residual (m); `Observations` holds any mix of them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, check_array

__all__ = [
    "DistanceRows",
    "FixedPointRows",
    "Observations",
    "PlaneRows",
    "PointRows",
    "frames_from_points",
]


def _q(q: Any, name: str) -> FloatArray:
    q = check_array(q, name, (None,))
    if q.ndim != 2:
        raise KinchainError(f"expected `{name}` with shape (m, n), got {q.shape}")
    return q


def _sigma(s: Any, shape: tuple[int, ...], name: str, default: float) -> FloatArray:
    v = np.broadcast_to(np.asarray(default if s is None else s, dtype=float), shape).astype(float)
    if not np.all((v > 0) | np.isnan(v)):
        raise KinchainError(f"expected `{name}` > 0 (m), got {v[~(v > 0)][0]}")
    return v


@dataclass(frozen=True, eq=False)
class PointRows:
    """Rows that each see K tool points (markers).

    Attributes
    ----------
    q : ndarray (l, n)
    points : ndarray (l, K, 3)
        Measured positions in the measurement frame (m); NaN where a marker was not seen.
    sigma : ndarray (l, K)
        σ of each coordinate of each point (m).
    lines : ndarray (l,)
    payload : ndarray (l,) or None
        The payload mass (kg, at the tool origin) of each row (a ``payload`` column), for the
        gravity torques of joint compliance.
    """

    q: FloatArray
    points: FloatArray
    sigma: Any = None
    lines: Any = None
    payload: Any = None

    def __post_init__(self) -> None:
        q = _q(self.q, "q")
        P = np.asarray(self.points, dtype=float)
        if P.ndim != 3 or P.shape[0] != q.shape[0] or P.shape[2] != 3:
            raise KinchainError(f"expected `points` with shape ({q.shape[0]}, K, 3), got {P.shape}")
        seen = np.isfinite(P).all(axis=2)
        if np.any(np.isfinite(P).any(axis=2) & ~seen):
            raise KinchainError("a point has some but not all of its coordinates")
        if not np.all(np.isfinite(P) | np.isnan(P)):
            raise KinchainError("expected finite point coordinates (NaN for a marker not seen)")
        if not seen.any(axis=1).all():
            raise KinchainError(f"rows {list(np.flatnonzero(~seen.any(axis=1)) + 1)} see no point at all")
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "points", P)
        object.__setattr__(self, "sigma", _sigma(self.sigma, P.shape[:2], "sigma", 1e-4))
        object.__setattr__(self, "lines", np.arange(1, len(q) + 1) if self.lines is None else np.asarray(self.lines))
        if self.payload is not None:
            pl = np.broadcast_to(np.asarray(self.payload, dtype=float), (len(q),)).astype(float)
            if not np.all(np.isfinite(pl) & (pl >= 0)):
                raise KinchainError("expected `payload` masses >= 0 kg")
            object.__setattr__(self, "payload", pl)

    @property
    def k(self) -> int:
        return int(self.points.shape[1])

    @property
    def seen(self) -> Any:
        """(l, K) bool: which markers each row sees."""
        return np.isfinite(self.points).all(axis=2)


@dataclass(frozen=True, eq=False)
class DistanceRows:
    """Pairs of configurations with the measured distance between their tool points (m)."""

    q_a: FloatArray
    q_b: FloatArray
    distance: FloatArray
    sigma: Any = None
    unknown_scale: bool = False
    lines: Any = None

    def __post_init__(self) -> None:
        qa, qb = _q(self.q_a, "q_a"), _q(self.q_b, "q_b")
        d = np.asarray(self.distance, dtype=float).reshape(-1)
        if qa.shape != qb.shape or d.shape != (qa.shape[0],):
            raise KinchainError(f"expected q_a, q_b (m, n) and distance (m,), got {qa.shape}, {qb.shape}, {d.shape}")
        if not np.all(np.isfinite(d) & (d > 0)):
            raise KinchainError("expected measured distances > 0 (m)")
        object.__setattr__(self, "q_a", qa)
        object.__setattr__(self, "q_b", qb)
        object.__setattr__(self, "distance", d)
        object.__setattr__(self, "sigma", _sigma(self.sigma, d.shape, "sigma", 1e-4))
        object.__setattr__(self, "lines", np.arange(1, len(d) + 1) if self.lines is None else np.asarray(self.lines))


@dataclass(frozen=True, eq=False)
class PlaneRows:
    """Configurations whose tool point lies on a plane; `known` gives planes ``id -> (n, c)``
    (unit normal and offset, ``nᵀ p = c`` in the measurement frame); the others are unknown."""

    q: FloatArray
    plane: tuple[str, ...]
    sigma: Any = None
    known: Mapping[str, tuple[Any, float]] = field(default_factory=dict)
    lines: Any = None

    def __post_init__(self) -> None:
        q = _q(self.q, "q")
        ids = tuple(str(p) for p in self.plane)
        if len(ids) != q.shape[0]:
            raise KinchainError(f"expected {q.shape[0]} plane ids, got {len(ids)}")
        known = {}
        for key, (n, c) in dict(self.known).items():
            n = np.asarray(n, dtype=float).reshape(3)
            if not np.isfinite(n).all() or np.linalg.norm(n) < 1e-12 or not np.isfinite(c):
                raise KinchainError(f"plane {key!r}: expected a non-zero finite normal and offset")
            known[str(key)] = (n / np.linalg.norm(n), float(c) / float(np.linalg.norm(n)))
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "plane", ids)
        object.__setattr__(self, "known", known)
        object.__setattr__(self, "sigma", _sigma(self.sigma, (q.shape[0],), "sigma", 1e-4))
        object.__setattr__(self, "lines", np.arange(1, len(q) + 1) if self.lines is None else np.asarray(self.lines))

    @property
    def ids(self) -> list[str]:
        return sorted(set(self.plane))


@dataclass(frozen=True, eq=False)
class FixedPointRows:
    """Configurations whose tool point coincides, within each group, with one point: unknown
    (estimated), or `known` ``id -> (3,)`` in the measurement frame (a socket whose place the
    tracker measured once), which ties the robot to the measurement frame as marker points do."""

    q: FloatArray
    group: tuple[str, ...]
    sigma: Any = None
    lines: Any = None
    known: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        q = _q(self.q, "q")
        ids = tuple(str(g) for g in self.group)
        if len(ids) != q.shape[0]:
            raise KinchainError(f"expected {q.shape[0]} group ids, got {len(ids)}")
        known = {}
        for key, P in dict(self.known).items():
            P = np.asarray(P, dtype=float).reshape(-1)
            if P.shape != (3,) or not np.isfinite(P).all():
                raise KinchainError(f"fixed point {key!r}: expected 3 finite coordinates, got {P.tolist()}")
            known[str(key)] = P
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "group", ids)
        object.__setattr__(self, "known", known)
        object.__setattr__(self, "sigma", _sigma(self.sigma, (q.shape[0],), "sigma", 1e-4))
        object.__setattr__(self, "lines", np.arange(1, len(q) + 1) if self.lines is None else np.asarray(self.lines))

    @property
    def ids(self) -> list[str]:
        return sorted(set(self.group))


@dataclass(frozen=True, eq=False)
class Observations:
    """Any mix of the observation types of this module (None where absent)."""

    points: PointRows | None = None
    distances: DistanceRows | None = None
    planes: PlaneRows | None = None
    fixed: FixedPointRows | None = None
    source: str = "<memory>"
    #: Columns of the file that nothing was read from, the unit each column was read in, and
    #: the separator found (as `Measurements` has them; set by the table reader).
    unused_columns: tuple[str, ...] = ()
    units: dict[str, str] = field(default_factory=dict)
    separator: str = ""

    def __post_init__(self) -> None:
        parts = [p for p in (self.points, self.distances, self.planes, self.fixed) if p is not None]
        if not parts:
            raise KinchainError("expected at least one kind of observation")
        dofs = {(p.q_a if isinstance(p, DistanceRows) else p.q).shape[1] for p in parts}
        if len(dofs) != 1:
            raise KinchainError(f"the observations have different numbers of joints: {sorted(dofs)}")

    @property
    def dof(self) -> int:
        for p in (self.points, self.distances, self.planes, self.fixed):
            if p is not None:
                return int((p.q_a if isinstance(p, DistanceRows) else p.q).shape[1])
        raise AssertionError

    @property
    def kinds(self) -> list[str]:
        return [k for k in ("points", "distances", "planes", "fixed") if getattr(self, k) is not None]

    @property
    def n_rows(self) -> int:
        return sum(
            (p.q_a if isinstance(p, DistanceRows) else p.q).shape[0]
            for p in (self.points, self.distances, self.planes, self.fixed)
            if p is not None
        )

    @property
    def n_equations(self) -> int:
        n = 0
        if self.points is not None:
            n += 3 * int(self.points.seen.sum())
        if self.distances is not None:
            n += len(self.distances.distance)
        if self.planes is not None:
            n += len(self.planes.plane)
        if self.fixed is not None:
            n += 3 * len(self.fixed.group)
        return n


def frames_from_points(rows: PointRows) -> Any:
    """Full poses from three or more markers per row: the markers' common layout (generalized
    Procrustes over the rows that see every marker), then each row's frame by a Kabsch/Horn fit
    of that layout to the markers it sees, its origin at marker 1's place in the layout.
    Returns `Measurements` (position and orientation) of the rows that see 3 markers or more."""
    from kinchain.calibration.measurements import Measurements
    from kinchain.calibration.registration import _kabsch

    if rows.k < 3:
        raise KinchainError(f"a frame needs at least 3 markers per row, the data have {rows.k}")
    full = rows.seen.all(axis=1)
    if full.sum() < 1:
        raise KinchainError("no row sees every marker: the markers' layout is unknown")
    P = rows.points
    S = P[np.flatnonzero(full)[0]] - P[np.flatnonzero(full)[0]].mean(axis=0)
    for _ in range(50):  # generalized Procrustes: the layout as the mean of the aligned rows
        fits = [_kabsch(S, P[i]) for i in np.flatnonzero(full)]
        S_new = np.mean([(P[i] - t) @ R for (R, t), i in zip(fits, np.flatnonzero(full), strict=True)], axis=0)
        S_new -= S_new.mean(axis=0)
        if np.abs(S_new - S).max() < 1e-15:
            break
        S = S_new
    use = np.flatnonzero(rows.seen.sum(axis=1) >= 3)
    Rs, ps = [], []
    for i in use:
        m = rows.seen[i]
        R, t = _kabsch(S[m], P[i, m])
        Rs.append(R)
        ps.append(R @ S[0] + t)
    return Measurements(q=rows.q[use], position=np.array(ps), rotation=np.array(Rs), lines=rows.lines[use])
