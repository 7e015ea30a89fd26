"""Redundancy analysis and kinematic classification of a serial chain.

Dimensions follow Siciliano et al., *Robotics: Modelling, Planning and Control* (2009), §2.10
("Kinematic Redundancy"): ``n`` is the
dimension of the joint space (the number of joint coordinates, mimic joints excluded), ``m``
that of the operational space (3 for a chain whose motions all stay in one plane, 6 for a
spatial one) and ``r`` that of the task space (the components of the end-effector motion the
user cares about). An arm is *intrinsically redundant* when ``n > m`` and *kinematically
redundant* for a task when ``n > r``, with ``n - r`` degrees of redundancy.

Task components are the velocity of the end-effector: ``x, y, z`` are the components, in {s},
of the velocity of the body-fixed point at the origin of {b} (``ṗ = v_s + ω_s × p``);
``wx, wy, wz`` (aliases ``roll, pitch, yaw``) are the components of the angular velocity
``ω_s`` in {s}, i.e. rotations about x̂_s, ŷ_s, ẑ_s; ``phi`` (or ``φ``) is the rotation in the
plane of a planar chain (about its plane normal). Groups: ``xyz`` (or ``position``),
``orientation`` or ``rpy`` (``wx, wy, wz``), ``pose`` (or ``full``: all six for a spatial
chain; for a planar chain its three in-plane components). Letters may be run together (``xy``) and
components are separated by commas: ``--task xy,yaw``.

Ranks are the generic ranks of the Jacobians over sampled configurations (θ = 0, a quarter of
the samples on the grid {0, ±π/2} of revolute and {0, ±L/2} of prismatic joints, clipped to
the limits, where singular sets such as a straight elbow lie, and the rest uniform within the
limits); a singular value counts when it exceeds 1e-8 times the largest,
after dividing the linear rows by the robot's size L (m) so that all rows have units of rad.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.derive import _chain_scale, _check_sampling, _joint_lines, _sample_box, _uniform

__all__ = [
    "TASK_COMPONENTS",
    "Classification",
    "RedundancyReport",
    "classify",
    "parse_task",
    "redundancy",
]

#: Names of the single task components and their rows of ``[ṗ; ω]`` (None: plane-dependent).
TASK_COMPONENTS: dict[str, int | None] = {
    "x": 0,
    "y": 1,
    "z": 2,
    "wx": 3,
    "wy": 4,
    "wz": 5,
    "roll": 3,
    "pitch": 4,
    "yaw": 5,
    "phi": None,
    "φ": None,
}
_GROUPS = {
    "xyz": ["x", "y", "z"],
    "position": ["x", "y", "z"],
    "orientation": ["wx", "wy", "wz"],
    "rotation": ["wx", "wy", "wz"],
    "rpy": ["wx", "wy", "wz"],
}
_CANON = {"roll": "wx", "pitch": "wy", "yaw": "wz", "φ": "phi"}
RANK_RTOL = 1e-8
#: Default tolerance of the geometric tests of `classify` and of the planarity test: an angle
#: (rad) for "parallel" (sine of the angle) and "perpendicular" (cosine), and a distance relative
#: to the robot's size L for "intersecting" (distance < tol * L). 1e-5 rad accepts the rounding
#: of real files (π/2 written as 1.5708 is 3.7e-6 rad off; URDFs of the xArm do this) while a
#: deliberate angle or offset of a real arm is far larger.
GEOM_TOL = 1e-5


def _check_tol(tol: Any) -> float:
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) or not (
        np.isfinite(tol) and 0 < tol < 0.1
    ):
        raise KinchainError(f"expected `tol` to be a number in (0, 0.1) (rad), got {tol!r}")
    return float(tol)


# ------------------------------------------------------------------------------ planarity
def _plane_normal(chain: Chain, tol: float = GEOM_TOL) -> FloatArray | None:
    """Unit normal u of the plane of motion if every revolute axis ∥ u and every slide ⊥ u
    (within `tol` rad)."""
    S = chain.screws
    rev = [i for i, t in enumerate(chain.joint_types) if t == "revolute"]
    pri = [i for i, t in enumerate(chain.joint_types) if t == "prismatic"]
    if not rev and not pri:
        return None  # no joints (a URDF of fixed links only): no plane of motion
    if rev:
        u = S[rev[0], :3] / np.linalg.norm(S[rev[0], :3])
    else:
        V = S[pri, 3:]
        _, s, vt = np.linalg.svd(V)
        if len(s) >= 3 and s[2] > tol * s[0]:
            return None
        u = vt[-1] if V.shape[0] >= 2 else _any_perp(V[0])
    # all joints at once (a loop of np.cross calls dominated `info` on long chains)
    if rev and np.any(np.linalg.norm(np.cross(S[rev, :3], u), axis=-1) > tol):
        return None
    if pri and np.any(np.abs(S[pri, 3:] @ u) > tol):
        return None
    # canonical sign: the largest component positive
    return u if u[np.argmax(np.abs(u))] > 0 else -u


def _any_perp(v: FloatArray) -> FloatArray:
    a = np.eye(3)[np.argmin(np.abs(v))]
    w = np.cross(v, a)
    return w / np.linalg.norm(w)


def _plane_task(u: FloatArray) -> tuple[list[str], FloatArray]:
    """The three in-plane task rows of a planar chain with normal u, and their names."""
    k = int(np.argmax(np.abs(u)))
    if np.abs(u[k]) > 1 - 1e-12:  # a coordinate plane of {s}
        lin = [j for j in range(3) if j != k]
        names = ["xyz"[j] for j in lin] + [("wx", "wy", "wz")[k]]
        rows = np.zeros((3, 6))
        rows[0, lin[0]] = rows[1, lin[1]] = 1.0
        rows[2, 3 + k] = 1.0
        return names, rows
    e1 = _any_perp(u)
    e2 = np.cross(u, e1)
    rows = np.zeros((3, 6))
    rows[0, :3], rows[1, :3], rows[2, 3:] = e1, e2, u
    return ["u1", "u2", "phi"], rows


def parse_task(
    task: str | Sequence[str] | None, chain: Chain, *, tol: float = GEOM_TOL
) -> tuple[list[str], FloatArray]:
    """Task component names and their rows (r, 6) of ``[ṗ; ω]``.

    `task` is None (the whole operational space), a string like ``"xy,yaw"`` or a sequence
    of component names. See the module docstring for the vocabulary. `tol` (rad) is the
    tolerance of the planarity test (see `GEOM_TOL`).
    """
    u = _plane_normal(chain, _check_tol(tol))
    if task is None:
        return _plane_task(u) if u is not None else (["x", "y", "z", "wx", "wy", "wz"], np.eye(6))
    if isinstance(task, str):
        tokens = [t.strip() for t in task.split(",")]
    else:
        tokens = [str(t).strip() for t in task]
    if not tokens or any(not t for t in tokens):
        raise KinchainError(
            f"expected `task` as comma-separated components (e.g. 'xy,yaw'), got {task!r}"
        )
    names: list[str] = []
    rows: list[FloatArray] = []

    def add(name: str) -> None:
        name = _CANON.get(name, name)
        if name in names:
            raise KinchainError(f"task component {name!r} is given twice in {task!r}")
        if name == "phi":
            if u is None:
                raise KinchainError(
                    "task component 'phi' is the in-plane rotation of a planar chain; "
                    f"{chain.name!r} is spatial: use wx, wy, wz (or roll, pitch, yaw)"
                )
            row = np.zeros(6)
            row[3:] = u
        else:
            row = np.eye(6)[TASK_COMPONENTS[name]]
        names.append(name)
        rows.append(row)

    for tok in tokens:
        low = tok.lower() if tok != "φ" else tok
        if low in ("pose", "full", "all", "6d"):
            group, grows = (
                _plane_task(u) if u is not None else (["x", "y", "z", "wx", "wy", "wz"], np.eye(6))
            )
            for g, r in zip(group, grows, strict=True):
                if g in names:
                    raise KinchainError(f"task component {g!r} is given twice in {task!r}")
                names.append(g)
                rows.append(r)
        elif low in _GROUPS:
            for g in _GROUPS[low]:
                add(g)
        elif low in TASK_COMPONENTS:
            add(low)
        elif set(low) <= set("xyz"):
            for ch in low:
                add(ch)
        else:
            raise KinchainError(
                f"unknown task component {tok!r}; expected x, y, z, wx, wy, wz, roll, pitch, yaw, "
                "phi, or the groups xyz, position, orientation, pose"
            )
    return names, np.array(rows)


# ------------------------------------------------------------------------------ sampling
#: Numbers per chunk of sampled Jacobians in `redundancy` (32 MB of float64).
_CHUNK_VALUES = 4_000_000


def _sample_coords(chain: Chain, samples: int, seed: int, L: float) -> FloatArray:
    dof = chain.dof
    names = chain.coordinate_names
    index = {n: k for k, n in enumerate(chain.joint_names)}  # one pass: chains of 1e5 joints
    rev = np.array([chain.joint_types[index[c]] == "revolute" for c in names], dtype=bool)
    lo, hi = _sample_box(rev, chain.coordinate_limits, L)
    rng = random.Random(seed)  # not numpy.random: see `_uniform`
    # a quarter on the grid {0, ±π/2} (revolute) / {0, ±L/2} (prismatic), clipped to the limits,
    # where singular sets such as a straight elbow or aligned wrist axes lie; the rest uniform
    g = samples // 4
    step = np.where(rev, np.pi / 2, L / 2)
    steps = np.array([rng.randint(-1, 1) for _ in range(g * dof)], dtype=float).reshape(g, dof)
    grid = np.clip(steps * step, lo, hi)
    q = _uniform(rng, lo, hi, samples - g)
    return np.concatenate([np.zeros((1, dof)), grid, q], axis=0)


def point_jacobian(chain: Chain, q: ArrayLike) -> FloatArray:
    """``[ṗ; ω]`` Jacobian (..., 6, dof): velocity of the body-fixed point at the origin of {b}
    and angular velocity, both in {s} (``ṗ = v_s + ω_s × p``)."""
    J = chain.jacobian(q)  # the space Jacobian (the default)
    p = chain.fk(q)[..., :3, 3]
    Jw, Jv = J[..., :3, :], J[..., 3:, :]
    Jp = Jv + np.swapaxes(np.cross(np.swapaxes(Jw, -1, -2), p[..., None, :]), -1, -2)
    return np.concatenate([Jp, Jw], axis=-2)


def _singular_values(J: FloatArray) -> FloatArray:
    """Singular values of a batch of (m, n) matrices; for n much larger than m those of the
    (m, m) triangular factor R of J^T = Q R (the same values, Golub & Van Loan §8.6.2: the
    "R-SVD"), which is linear in n where a full SVD of a 6 x 60000 Jacobian is not."""
    if J.shape[-1] > 4 * J.shape[-2]:
        J = np.asarray(np.linalg.qr(np.swapaxes(J, -1, -2), mode="r"))
    return np.linalg.svd(J, compute_uv=False)


def _ranks(J: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Ranks (batch,) and singular values (batch, k) of scaled Jacobians."""
    s = _singular_values(J)
    if s.shape[-1] == 0:
        return np.zeros(J.shape[0], dtype=int), s
    smax = s[..., :1]
    rank = np.sum(s > RANK_RTOL * np.maximum(smax, 1e-300), axis=-1)
    return rank, s


# ------------------------------------------------------------------------------ redundancy
@dataclass(frozen=True)
class RedundancyReport:
    """Dimensions, redundancy and sampled singularities of a chain for a task.

    Attributes
    ----------
    n, m, r : int
        Dimensions of the joint, operational and task spaces.
    task : tuple of str
        The task components (see the module docstring).
    planar : bool
        Whether every motion of the chain stays in one plane (then m = 3).
    plane_normal : ndarray (3,) or None
    jacobian_rank : int
        Generic rank of the full ``[ṗ; ω]`` Jacobian (at most min(n, m)).
    task_rank : int
        Generic rank of the task Jacobian (at most min(n, r)).
    intrinsically_redundant, kinematically_redundant, deficient : bool
        ``n > m``; ``n > r``; ``n < r`` (fewer joints than task components), by the
        dimensions only (see the module docstring).
    rank_deficient : bool
        ``task_rank < min(n, r)``: the joints do not act independently on the task, e.g. when
        the tool point lies on a joint axis, or a component cannot be moved at all (z of a
        planar arm); the chain then has ``n - task_rank`` self-motion DOF for the task.
    degree_of_redundancy : int
        ``n - r`` when positive, else 0.
    samples : int
        Configurations examined (θ = 0 first).
    singular_count : int
        Sampled configurations where the task Jacobian loses rank (below `task_rank`).
    singular_examples : ndarray (k, n)
        Up to five of them.
    home_singular : bool
        Whether θ = 0 is one of them.
    min_singular_value : float
        Smallest value, over the samples, of the task Jacobian's ``task_rank``-th singular
        value (rows as they are: m/s per joint unit and rad/s per joint unit).
    """

    n: int
    m: int
    r: int
    task: tuple[str, ...]
    planar: bool
    plane_normal: FloatArray | None
    jacobian_rank: int
    task_rank: int
    intrinsically_redundant: bool
    kinematically_redundant: bool
    deficient: bool
    rank_deficient: bool
    degree_of_redundancy: int
    samples: int
    singular_count: int
    singular_examples: FloatArray = field(repr=False)
    home_singular: bool
    min_singular_value: float

    @property
    def status(self) -> str:
        """ "redundant" (n > r), "non-redundant" (n = r) or "deficient" (n < r) for the task."""
        if self.deficient:
            return "deficient"
        return "redundant" if self.kinematically_redundant else "non-redundant"

    def summary(self) -> str:
        """A few lines of text for people."""
        space = "planar" if self.planar else "spatial"
        lines = [
            f"joint space n = {self.n}, operational space m = {self.m} ({space}), "
            f"task space r = {self.r} ({', '.join(self.task)})",
            f"intrinsically redundant (n > m): {'yes' if self.intrinsically_redundant else 'no'}",
        ]
        if self.deficient:
            lines.append(f"task: deficient (n < r): {self.n} joints for {self.r} task components")
        elif self.kinematically_redundant:
            lines.append(
                f"task: kinematically redundant (n > r), degree of redundancy n - r = "
                f"{self.degree_of_redundancy}"
            )
        else:
            lines.append("task: non-redundant (n = r)")
        lines.append(
            f"generic rank of J: {self.jacobian_rank}, of the task Jacobian: {self.task_rank}"
        )
        if self.rank_deficient:
            lines.append(
                f"warning: the task Jacobian has generic rank {self.task_rank} < min(n, r) = "
                f"{min(self.n, self.r)}: the chain cannot move the tool independently in every "
                f"task direction ({self.n - self.task_rank} self-motion DOF for this task)"
            )
        lines.append(
            f"singular among {self.samples} sampled configurations: {self.singular_count}"
            f"{' (including θ = 0)' if self.home_singular else ''}; smallest σ_{self.task_rank} "
            f"of the task Jacobian: {self.min_singular_value:.3g}"
        )
        others = [q for q in self.singular_examples if np.any(q != 0)]
        if others:
            qs = ", ".join(f"{x:.4g}" for x in others[0])
            lines.append(f"  e.g. singular at q = ({qs})")
        return "\n".join(lines)


def redundancy(
    chain: Chain,
    task: str | Sequence[str] | None = None,
    *,
    samples: int = 200,
    seed: int = 0,
    tol: float = GEOM_TOL,
) -> RedundancyReport:
    """Redundancy of a chain for a task, from its screws and sampled Jacobians.

    Parameters
    ----------
    chain : Chain
    task : str, sequence of str, or None
        Task components (``"xy"``, ``"xy,yaw"``, ``"xyz"``, ``"pose"``; see the module
        docstring); None is the whole operational space (r = m).
    samples, seed : int
        Random configurations (besides θ = 0) and the seed of their generator.
    tol : float
        Angle tolerance (rad) of the planarity test (every revolute axis parallel to one
        normal, every slide perpendicular to it); default `GEOM_TOL`.

    Examples
    --------
    >>> import kinchain
    >>> from kinchain.kinematics.analysis import redundancy
    >>> arm = kinchain.load("planar3r")
    >>> rep = redundancy(arm, "xy")
    >>> (rep.n, rep.m, rep.r, rep.status, rep.degree_of_redundancy)
    (3, 3, 2, 'redundant', 1)
    >>> redundancy(arm, "xy,yaw").status
    'non-redundant'
    """
    if not isinstance(chain, Chain):
        raise KinchainError(f"expected `chain` to be a Chain, got {type(chain).__name__}")
    _check_sampling(samples, seed, 1, chain.dof)
    tol = _check_tol(tol)
    names, A = parse_task(task, chain, tol=tol)
    u = _plane_normal(chain, tol)
    n = chain.dof
    m = 3 if u is not None else 6
    r = len(names)
    L = _chain_scale(chain)
    q = _sample_coords(chain, samples, seed, L)
    scale = np.array([1 / L] * 3 + [1.0] * 3)
    Ascaled = A * scale
    # the (k, 6, n) Jacobians in chunks of about _CHUNK_VALUES numbers: memory stays bounded
    # for long chains and many samples (only ranks and singular values are kept)
    step = max(1, _CHUNK_VALUES // (6 * max(n, 1)))
    ranks_full, ranks_task, svs = [], [], []
    for lo in range(0, q.shape[0], step):
        J = point_jacobian(chain, q[lo : lo + step])  # (k, 6, n)
        if n > 6:
            # J^T = Q R with Q (n, 6) orthonormal: B J = B R^T Q^T has the singular values of
            # B R^T for any B, so one QR of each long Jacobian serves the three rank tests
            J = np.swapaxes(np.asarray(np.linalg.qr(np.swapaxes(J, -1, -2), mode="r")), -1, -2)
        ranks_full.append(_ranks(J * scale[:, None])[0])
        ranks_task.append(_ranks(Ascaled @ J)[0])
        svs.append(_singular_values(A @ J))
    full_rank, task_rank_k = np.concatenate(ranks_full), np.concatenate(ranks_task)
    s_raw = np.concatenate(svs)
    jr, tr = int(full_rank.max()), int(task_rank_k.max())
    sing = task_rank_k < tr
    min_sv = float(s_raw[:, tr - 1].min()) if tr > 0 else 0.0
    return RedundancyReport(
        n=n,
        m=m,
        r=r,
        task=tuple(names),
        planar=u is not None,
        plane_normal=u,
        jacobian_rank=jr,
        task_rank=tr,
        intrinsically_redundant=n > m,
        kinematically_redundant=n > r,
        deficient=n < r,
        rank_deficient=tr < min(n, r),
        degree_of_redundancy=max(n - r, 0),
        samples=int(q.shape[0]),
        singular_count=int(sing.sum()),
        singular_examples=q[sing][:5],
        home_singular=bool(sing[0]),
        min_singular_value=min_sv,
    )


# ------------------------------------------------------------------------------ classification
@dataclass(frozen=True)
class Classification:
    """Kinematic type of an arm (by its first three joints) and whether it has a spherical wrist.

    Attributes
    ----------
    arm_type : {"cartesian", "cylindrical", "spherical", "scara", "articulated", "other"}
    joint_types : str
        The letters of the joints that decided it, e.g. ``"RRR"``.
    joints : tuple of int
        Their indices (1-based), usually (1, 2, 3).
    reason : str
        The geometry that decided it (or why it is "other").
    spherical_wrist : bool
    wrist_center : ndarray (3,) or None
        The common point of the last three axes at θ = 0, in {s}.
    wrist_reason : str
    tol : float
        The angle tolerance (rad) of the tests (distances: ``tol * L``).
    """

    arm_type: str
    joint_types: str
    joints: tuple[int, ...]
    reason: str
    spherical_wrist: bool
    wrist_center: FloatArray | None
    wrist_reason: str
    tol: float = GEOM_TOL

    def summary(self) -> str:
        label = {
            "cartesian": "Cartesian",
            "cylindrical": "cylindrical",
            "spherical": "spherical",
            "scara": "SCARA",
            "articulated": "articulated",
            "other": "other",
        }[self.arm_type]
        js = ", ".join(str(j) for j in self.joints)
        lines = [f"arm type: {label} ({self.joint_types}, joints {js}): {self.reason}"]
        wrist = "yes" if self.spherical_wrist else "no"
        lines.append(f"spherical wrist: {wrist}: {self.wrist_reason}")
        return "\n".join(lines)


class _Geom:
    def __init__(self, chain: Chain, tol: float = GEOM_TOL) -> None:
        self.Z, self.P, _ = _joint_lines(chain)
        self.L = _chain_scale(chain)
        self.types = chain.joint_types
        self.tol = tol

    def parallel(self, i: int, j: int) -> bool:
        return float(np.linalg.norm(np.cross(self.Z[i], self.Z[j]))) < self.tol

    def perpendicular(self, i: int, j: int) -> bool:
        return abs(float(np.dot(self.Z[i], self.Z[j]))) < self.tol

    def distance(self, i: int, j: int) -> float:
        """Distance between the two axis lines."""
        w = self.P[j] - self.P[i]
        c = np.cross(self.Z[i], self.Z[j])
        if np.linalg.norm(c) < self.tol:
            return float(np.linalg.norm(np.cross(w, self.Z[i])))
        return float(abs(np.dot(w, c)) / np.linalg.norm(c))

    def intersect(self, i: int, j: int) -> bool:
        return self.distance(i, j) < self.tol * self.L

    def common_point(self, idx: Sequence[int]) -> FloatArray | None:
        """The point nearest (least squares) to the axes idx, if all pass through it."""
        A = np.zeros((3, 3))
        b = np.zeros(3)
        for i in idx:
            Pm = np.eye(3) - np.outer(self.Z[i], self.Z[i])
            A += Pm
            b += Pm @ self.P[i]
        if np.linalg.matrix_rank(A, tol=self.tol * 3) < 3:
            return None
        c = np.linalg.solve(A, b)
        for i in idx:
            if np.linalg.norm(np.cross(c - self.P[i], self.Z[i])) > self.tol * self.L:
                return None
        return c


def _relation(g: _Geom, i: int, j: int) -> str:
    """How axes i and j (0-based) lie: parallel, collinear, perpendicular or at an angle."""
    name = f"{i + 1}-{j + 1}"
    if g.parallel(i, j):
        return f"{name} {'collinear' if g.intersect(i, j) else 'parallel'}"
    where = "intersecting" if g.intersect(i, j) else "skew"
    if g.perpendicular(i, j):
        return f"{name} perpendicular ({where})"
    ang = np.degrees(np.arccos(np.clip(abs(float(np.dot(g.Z[i], g.Z[j]))), 0.0, 1.0)))
    text = f"{ang:.4g}"
    if float(text) in (0.0, 90.0):  # say how far off, so that "90°" never reads as perpendicular
        dev = abs(np.radians(ang - float(text)))
        return f"{name} at {text}° ± {dev:.2g} rad, outside the tolerance {g.tol:g} rad ({where})"
    return f"{name} at {text}° ({where})"


def _arm_type(g: _Geom, j: tuple[int, int, int]) -> tuple[str, str]:
    a, b, c = j
    kinds = "".join("R" if g.types[i] == "revolute" else "P" for i in j)
    n1, n2, n3 = a + 1, b + 1, c + 1
    if kinds == "PPP":
        if g.perpendicular(a, b) and g.perpendicular(b, c) and g.perpendicular(a, c):
            return "cartesian", "three mutually perpendicular slides"
        return "other", "three slides that are not mutually perpendicular"
    if kinds == "RPP":
        if g.parallel(a, b) and g.perpendicular(b, c):
            return "cylindrical", (f"slide {n2} along axis {n1}, slide {n3} perpendicular to it")
        return "other", (
            f"RPP, but slide {n2} is not parallel to axis {n1} or slide {n3} is not "
            f"perpendicular to slide {n2}"
        )
    if sorted(kinds) == ["P", "R", "R"] and g.parallel(a, b) and g.parallel(b, c):
        what = {
            "RRP": f"axes {n1}, {n2} and slide {n3}",
            "PRR": f"slide {n1} and axes {n2}, {n3}",
            "RPR": f"axis {n1}, slide {n2} and axis {n3}",
        }[kinds]
        return "scara", f"{what} all parallel"
    if kinds == "RRP":
        if g.perpendicular(a, b) and g.perpendicular(b, c):
            where = "intersecting" if g.intersect(a, b) else "offset"
            return "spherical", (
                f"axes {n1} ⊥ {n2} ({where}), slide {n3} perpendicular to axis {n2}"
            )
        return "other", (
            f"RRP, but neither all parallel (SCARA) nor axis {n1} ⊥ axis {n2} with "
            f"slide {n3} ⊥ axis {n2} (spherical)"
        )
    if kinds == "RRR":
        if g.parallel(a, b) and g.parallel(b, c):
            return "other", f"axes {n1}, {n2}, {n3} all parallel (a planar arm)"
        if g.perpendicular(a, b) and g.parallel(b, c):
            if g.intersect(b, c):
                return "other", f"axes {n2} and {n3} are collinear, not an elbow"
            where = "intersecting" if g.intersect(a, b) else "offset"
            return "articulated", (
                f"axis {n1} ⊥ axis {n2} ({where}), axes {n2} ∥ {n3} (shoulder and elbow)"
            )
        return "other", (
            f"RRR, but not axis {n1} ⊥ axis {n2} with axis {n3} ∥ axis {n2} "
            f"(articulated); axes {_relation(g, a, b)}, {_relation(g, b, c)}"
        )
    return "other", (
        f"joint types {kinds} are none of PPP, RPP, RRP, RRR; axes "
        f"{_relation(g, a, b)}, {_relation(g, b, c)}"
    )


def classify(chain: Chain, *, tol: float = GEOM_TOL) -> Classification:
    """Kinematic type of the arm and spherical-wrist test, from the joint axes at θ = 0.

    The type is decided by the first three joints: Cartesian (PPP, mutually perpendicular
    slides), cylindrical (RPP: slide 2 ∥ axis 1, slide 3 ⊥ slide 2), spherical (RRP: axis 1 ⊥
    axis 2, slide 3 ⊥ axis 2), SCARA (RRP with axes 1, 2 and slide 3 parallel), articulated
    (RRR: axis 1 ⊥ axis 2, axis 3 ∥ axis 2 and not collinear), otherwise "other" with the
    reason; PRR and RPR with all three parallel are SCARA too (the slide elsewhere). An arm
    whose first three revolute axes meet in one point (a spherical shoulder, as on 7-DOF arms
    such as the Panda or the iiwa), or a 7+-DOF arm whose third axis is an upper-arm roll
    meeting axis 2, is typed by joints 1, 2 and 4 when that makes it articulated. The wrist is
    spherical when the last three joints (of at least six) are revolute, consecutive ones not
    parallel, and their axes pass through one point. Tolerances: `tol` for angles (rad; sine of
    the angle for parallel, cosine for perpendicular) and ``tol * L`` for distances (L the
    robot's size); the default `GEOM_TOL` = 1e-5 accepts the rounding of real files (π/2
    written as 1.5708).

    Examples
    --------
    >>> import kinchain
    >>> from kinchain.kinematics.analysis import classify
    >>> c = classify(kinchain.load("puma560"))
    >>> c.arm_type, c.spherical_wrist
    ('articulated', True)
    """
    if not isinstance(chain, Chain):
        raise KinchainError(f"expected `chain` to be a Chain, got {type(chain).__name__}")
    g = _Geom(chain, _check_tol(tol))
    n = chain.n_joints
    if n < 3:
        arm, kinds, joints, reason = (
            "other",
            "".join("R" if t == "revolute" else "P" for t in chain.joint_types),
            tuple(range(1, n + 1)),
            ("fewer than three joints"),
        )
    else:
        joints3 = (0, 1, 2)
        note = ""
        revolute4 = n >= 4 and all(t == "revolute" for t in chain.joint_types[:4])
        if (
            revolute4
            and not (g.parallel(0, 1) and g.parallel(1, 2))
            and g.common_point((0, 1, 2)) is not None
        ):
            joints3 = (0, 1, 3)
            note = "; axes 1-3 meet in one point (a spherical shoulder), so joint 4 is the elbow"
        elif revolute4 and n >= 7 and not g.parallel(1, 2) and g.intersect(1, 2):
            joints3 = (0, 1, 3)
            note = (
                "; joint 3 is an upper-arm roll (its axis meets axis 2) of a redundant arm, "
                "so joint 4 is the elbow"
            )
        arm, reason = _arm_type(g, joints3)
        if note and arm == "other":  # fall back to the plain first three joints
            joints3, note = (0, 1, 2), ""
            arm, reason = _arm_type(g, joints3)
        reason += note
        kinds = "".join("R" if chain.joint_types[i] == "revolute" else "P" for i in joints3)
        joints = tuple(i + 1 for i in joints3)
    center = None
    if n < 6:
        wrist, wreason = False, f"{n} joints: no separate wrist (needs at least six)"
    elif any(t != "revolute" for t in chain.joint_types[-3:]):
        wrist, wreason = False, "the last three joints are not all revolute"
    else:
        w = (n - 3, n - 2, n - 1)
        if g.parallel(w[0], w[1]) or g.parallel(w[1], w[2]):
            wrist, wreason = False, f"axes {w[0] + 1}-{w[2] + 1} include consecutive parallel axes"
        else:
            center = g.common_point(w)
            if center is not None:
                wrist = True
                wreason = (
                    f"axes {w[0] + 1}, {w[1] + 1}, {w[2] + 1} meet at "
                    f"({center[0]:.6g}, {center[1]:.6g}, {center[2]:.6g}) m"
                )
            else:
                d = max(g.distance(w[0], w[1]), g.distance(w[1], w[2]), g.distance(w[0], w[2]))
                wrist, wreason = (
                    False,
                    (
                        f"axes {w[0] + 1}, {w[1] + 1}, {w[2] + 1} do not meet in "
                        f"one point (largest pairwise distance {d:.4g} m)"
                    ),
                )
    return Classification(
        arm_type=arm,
        joint_types=kinds,
        joints=joints,
        reason=reason,
        spherical_wrist=wrist,
        wrist_center=center,
        wrist_reason=wreason,
        tol=g.tol,
    )
