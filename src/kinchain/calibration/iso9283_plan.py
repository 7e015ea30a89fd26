"""The test layout of ISO 9283:1998 (section 6.8): the cube, its test plane, the test poses
P1–P5, the approach directions of the multi-directional test, and the command file.

The cube (6.8.2) has its edges parallel to the axes of the base frame {s}; its corners are
numbered here as ::

    C1 = c + s/2 (−1, −1, −1)   C2 = c + s/2 (+1, −1, −1)
    C3 = c + s/2 (+1, +1, −1)   C4 = c + s/2 (−1, +1, −1)
    C5 = c + s/2 (−1, −1, +1)   C6 = c + s/2 (+1, −1, +1)
    C7 = c + s/2 (+1, +1, +1)   C8 = c + s/2 (−1, +1, +1)

(c the centre, s the side), so that the test plane C1-C2-C7-C8 is the diagonal plane through
the lower front edge C1-C2 and the upper back edge C7-C8 (a rectangle s × √2 s). The test
poses (6.8.3) lie on that plane: P1 at the cube's centre (the intersection of the plane's
diagonals C1-C7 and C2-C8, of length L = √3 s), and P2, P3, P4, P5 on the diagonals at
``f L`` from the corners C1, C2, C7 and C8 (f = 0.10 by default; the standard allows 0.10 ±
0.02): ``P2 = C1 + f (C7 − C1)``, ``P3 = C2 + f (C8 − C2)``, ``P4 = C7 + f (C1 − C7)``,
``P5 = C8 + f (C2 − C8)``. All five have one orientation (that of the test; for arms of
fewer than 6 joints the orientation is left free and the one IK reaches is written).

The pose test (7.2) runs the cycle P1, P5, P4, P3, P2 `cycles` times (30 by default);
the multi-directional test (7.2.3) approaches P1, P2 and P4 from three directions parallel
to the base axes (each from the side of the cube's centre, from a point
`approach_distance` away). The distance test (7.3) uses the pose test's visits of P2 and P4.

The largest cube (when none is given) is searched over candidate centres drawn from the
workspace (tip positions of configurations sampled within the joint limits): for each, the
side is bisected for the largest one at which every check passes — the five test poses
(position and orientation), the approach points and a 3 × 3 × 3 grid of points of the cube
(positions) are reached by `Chain.ik` within the joint limits, and the cube does not hold the
axis of a revolute joint 1 (where the arm's shoulder is singular and its body stands; the
standard's cube lies in the part of the workspace the robot uses); the best centres are then
moved along the base axes while the cube grows. P1 takes the IK solution farthest from the
joint limits, P2–P5 and the approach points the solutions of its branch (seeded there); a
commanded pose within `MIN_MARGIN` of a joint's range of its limit shrinks a searched cube by
5 % (up to 7 times). Kinematics only: collisions, the floor and cables are not checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.kinematics.chain import Chain

__all__ = ["CORNER_SIGNS", "TEST_PLANE", "Iso9283Plan", "command_rows", "plan_iso9283"]

CORNER_SIGNS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=float
)
TEST_PLANE = ("C1", "C2", "C7", "C8")
#: Pose cycle of the pose test, and the poses of the multi-directional test.
POSE_CYCLE = ("P1", "P5", "P4", "P3", "P2")
VAP_POSES = ("P1", "P2", "P4")
#: P2..P5: (corner, opposite corner of its diagonal), 0-based corner indices.
_DIAG = {"P2": (0, 6), "P3": (1, 7), "P4": (6, 0), "P5": (7, 1)}
_IK_SEEDS = 6
#: Commanded poses closer than this fraction of a joint's range to its limit shrink a searched
#: cube (by 5 %, up to 7 times), else are listed in the plan's notes.
MIN_MARGIN = 0.01


@dataclass(frozen=True, eq=False)
class Iso9283Plan:
    """A planned test: the cube, the poses and their joint solutions (SI units).

    Attributes
    ----------
    robot : str
    joint_names : tuple of str
    center : ndarray (3,), side : float
        The cube in {s}.
    corners : ndarray (8, 3)
        C1..C8 (numbering in the module notes).
    poses : dict
        P1..P5 -> T_sd (4, 4), the commanded poses.
    q : dict
        P1..P5 -> joint values (dof,) that reach them.
    approaches : list of dict
        One per (pose, direction) of the multi-directional test: ``pose_id``, ``direction``
        (the motion into the pose, e.g. ``"-z"``), ``start`` (3,), ``q_start`` (dof,).
    checks : list of dict
        Every IK check (what, position and rotation error, success, smallest distance to a
        joint limit).
    """

    robot: str
    joint_names: tuple[str, ...]
    center: np.ndarray
    side: float
    corners: np.ndarray
    poses: dict[str, np.ndarray]
    q: dict[str, np.ndarray]
    approaches: list[dict[str, Any]]
    checks: list[dict[str, Any]]
    fraction: float = 0.1
    cycles: int = 30
    orientation: str = "fixed"
    searched: bool = False
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(c["success"] for c in self.checks)

    def to_dict(self) -> dict[str, Any]:
        from kinchain.lie.coords import quat_from_matrix

        return {
            "standard": "ISO 9283:1998, 6.8",
            "robot": self.robot,
            "joint_names": list(self.joint_names),
            "cube": {"center": self.center.tolist(), "side": self.side, "searched": self.searched,
                     "corners": {f"C{k + 1}": c.tolist() for k, c in enumerate(self.corners)}},
            "test_plane": list(TEST_PLANE),
            "fraction": self.fraction,
            "cycles": self.cycles,
            "orientation": self.orientation,
            "poses": {k: {"position": T[:3, 3].tolist(), "quaternion": quat_from_matrix(T[:3, :3]).tolist(),
                          "q": self.q[k].tolist()} for k, T in self.poses.items()},
            "approaches": [{**a, "start": np.asarray(a["start"]).tolist(), "q_start": np.asarray(a["q_start"]).tolist()}
                           for a in self.approaches],
            "checks": self.checks,
            "ok": self.ok,
            "notes": self.notes,
        }


def _chain(robot: Any) -> Chain:
    from kinchain.kinematics.dh import DHRobot

    if isinstance(robot, DHRobot):
        return robot.to_chain()
    if isinstance(robot, Chain):
        return robot
    raise KinchainError(f"expected `robot` to be a Chain or a DHRobot, got {type(robot).__name__}")


def _layout(center: np.ndarray, side: float, fraction: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    corners = center + 0.5 * side * CORNER_SIGNS
    pts = {"P1": center.copy()}
    for k, (a, b) in _DIAG.items():
        pts[k] = corners[a] + fraction * (corners[b] - corners[a])
    return corners, pts


def _approach_starts(pts: dict[str, np.ndarray], center: np.ndarray, dist: float) -> list[tuple[str, str, np.ndarray]]:
    out = []
    for pid in VAP_POSES:
        p = pts[pid]
        for k, ax in enumerate("xyz"):
            # start on the side of the centre (inside the cube); P1 (the centre): from below/behind
            s = np.sign(center[k] - p[k]) or -1.0
            start = p.copy()
            start[k] += s * dist
            out.append((pid, f"{'-' if s > 0 else '+'}{ax}", start))  # motion start -> pose
    return out


def _margin(chain: Chain, q: np.ndarray) -> float:
    lim = chain.coordinate_limits
    if lim is None:
        return math.inf
    d = np.minimum(q - lim[:, 0], lim[:, 1] - q)
    d = d[np.isfinite(d)]
    return float(d.min()) if d.size else math.inf


def _solve(chain: Chain, targets: np.ndarray, q0: Any, seeds: int = _IK_SEEDS) -> Any:
    return chain.ik(targets, q0, seeds=seeds)


def _axis1(chain: Chain) -> tuple[np.ndarray, np.ndarray] | None:
    """A point on and the direction of joint 1's axis at home, when joint 1 is revolute."""
    if chain.n_joints == 0 or chain.joint_types[0] != "revolute":
        return None
    from kinchain.plot.chain3d import joint_axes_at

    pts, dirs = joint_axes_at(chain)
    return pts[0], dirs[0]


def _line_meets_box(p: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Does the line p + t d meet the box [lo, hi] (slab test)?"""
    t0, t1 = -math.inf, math.inf
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if not lo[k] <= p[k] <= hi[k]:
                return False
            continue
        a, b = sorted(((lo[k] - p[k]) / d[k], (hi[k] - p[k]) / d[k]))
        t0, t1 = max(t0, a), min(t1, b)
    return t0 <= t1


def _feasible(chain: Chain, center: np.ndarray, side: float, R: np.ndarray | None, fraction: float,
              approach: float | None, q0: Any, grid: bool = True, axis: Any = None) -> bool:
    if axis is not None and _line_meets_box(axis[0], axis[1], center - side / 2, center + side / 2):
        return False  # around joint 1's axis: the shoulder singularity and the robot's own body
    corners, pts = _layout(center, side, fraction)
    pos = [corners]
    if grid:
        g = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], dtype=float)
        pos.append(center + 0.5 * side * g)
    oriented = [np.array(list(pts.values()))]
    if approach is not None or grid:
        d = approach if approach is not None else side / 10
        oriented.append(np.array([s for _, _, s in _approach_starts(pts, center, d)]))
    P = np.concatenate(pos)
    O = np.concatenate(oriented)
    if R is None:
        return bool(np.all(_solve(chain, np.concatenate([P, O]), q0).success))
    if not bool(np.all(_solve(chain, P, q0).success)):
        return False
    T = np.tile(np.eye(4), (len(O), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = O
    return bool(np.all(_solve(chain, T, q0).success))


def _largest_side(chain: Chain, center: np.ndarray, R: np.ndarray | None, fraction: float, hi: float,
                  q0: Any, steps: int, grid: bool, axis: Any) -> float:
    lo = 0.0
    if not _feasible(chain, center, 1e-6 * hi, R, fraction, None, q0, grid, axis):
        return 0.0
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if _feasible(chain, center, mid, R, fraction, None, q0, grid, axis):
            lo = mid
        else:
            hi = mid
    return lo


def _candidate_orientations(chain: Chain, center: np.ndarray, q0: Any) -> list[np.ndarray]:
    """Tool z down (the usual test orientation of an industrial arm), the tool's orientation at
    the middle of the joint ranges, and the orientation IK reaches at the centre from there."""
    from kinchain.plot.workspace import sampling_ranges

    out = [np.diag([1.0, -1.0, -1.0])]
    mid = sampling_ranges(chain).mean(axis=1)
    out.append(np.asarray(chain.fk(mid))[:3, :3])
    r = chain.ik(center, q0)
    if bool(r.success):
        out.append(np.asarray(chain.fk(r.q))[:3, :3])
    return out


def _refine(chain: Chain, best: tuple[float, Any, Any], fraction: float, hi: float, q0: Any, axis: Any,
            rounds: int = 2) -> tuple[float, Any, Any]:
    """Move the centre along the base axes while the largest side grows (pattern search, the
    step halved each round)."""
    s, c, R = best
    step = s / 4
    for _ in range(rounds):
        moved = True
        while moved:
            moved = False
            for k in range(3):
                for sign in (1.0, -1.0):
                    c2 = c.copy()
                    c2[k] += sign * step
                    s2 = _largest_side(chain, c2, R, fraction, min(hi, 1.5 * s + 2 * step), q0, steps=6, grid=True,
                                       axis=axis)
                    if s2 > s * 1.01:
                        s, c, moved = s2, c2, True
        step /= 2
    return s, c, R


def _relative_margin(chain: Chain, q: np.ndarray) -> float:
    """Smallest distance of q to a joint limit as a fraction of that joint's range."""
    lim = chain.coordinate_limits
    if lim is None:
        return math.inf
    span = lim[:, 1] - lim[:, 0]
    ok = np.isfinite(span) & (span > 0)
    if not np.any(ok):
        return math.inf
    return float(np.min(np.minimum(q - lim[:, 0], lim[:, 1] - q)[ok] / span[ok]))


def _roomiest(chain: Chain, target: np.ndarray, seed: int, tries: int = 8) -> np.ndarray | None:
    """Of the IK solutions from the default seed and `tries` random ones, the one farthest
    (relative to the ranges) from the joint limits; None when none reaches `target`."""
    from kinchain.plot.workspace import sample_configurations

    seeds: list[Any] = [None, *sample_configurations(chain, tries, seed=seed + 1)]
    best, best_m = None, -math.inf
    for s in seeds:
        r = chain.ik(target, s, seeds=4)
        if bool(r.success):
            m = _relative_margin(chain, np.asarray(r.q))
            if m > best_m:
                best, best_m = np.asarray(r.q), m
    return best


def _near(chain: Chain, target: np.ndarray, q_ref: np.ndarray) -> Any:
    """IK seeded at q_ref (a solution near the pose's), else from the default seeds."""
    r = chain.ik(target, q_ref, seeds=10)
    return r if bool(r.success) else chain.ik(target, None, seeds=20)


def plan_iso9283(
    robot: Any,
    *,
    center: Any = None,
    side: float | None = None,
    orientation: Any = None,
    fraction: float = 0.1,
    cycles: int = 30,
    approach_distance: float | None = None,
    samples: int = 4000,
    candidates: int = 24,
    seed: int = 0,
) -> Iso9283Plan:
    """Place the ISO 9283 cube and test poses for `robot` and check them with IK.

    Parameters
    ----------
    robot : Chain or DHRobot
    center : array_like (3,), optional
        The cube's centre in {s} (m); with `side` the cube is taken as given, otherwise the
        largest cube is searched (about this centre when one is given).
    side : float, optional
        The cube's side (m).
    orientation : array_like (3, 3), optional
        The test poses' orientation; default: the better (larger cube) of tool z down and the
        orientation IK reaches at the centre; free (position only) for fewer than 6 joints.
    fraction : float
        Where P2..P5 sit on the diagonals (0.08 to 0.12; the standard's 10 % ± 2 %).
    cycles : int
        Cycles of each test (≥ 1; the standard's pose tests: 30).
    approach_distance : float, optional
        Distance of the multi-directional approach points (default side / 10).
    samples, candidates, seed : int
        Workspace samples and candidate centres of the search (seeded, reproducible).

    Returns
    -------
    Iso9283Plan
        ``plan.ok`` is False (and ``checks`` says which) when a given cube is not reachable.

    Raises `KinchainError` when no cube is reachable at all.
    """
    chain = _chain(robot)
    if not (isinstance(fraction, (int, float)) and 0.08 <= fraction <= 0.12):
        raise KinchainError(f"expected `fraction` in [0.08, 0.12] (ISO 9283: 10 % ± 2 %), got {fraction!r}")
    if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
        raise KinchainError(f"expected `cycles` to be a positive integer, got {cycles!r}")
    if side is not None and not (isinstance(side, (int, float)) and math.isfinite(side) and side > 0):
        raise KinchainError(f"expected `side` > 0 (m), got {side!r}")
    if approach_distance is not None and not (math.isfinite(approach_distance) and approach_distance > 0):
        raise KinchainError(f"expected `approach_distance` > 0 (m), got {approach_distance!r}")
    c_given = None
    if center is not None:
        c_given = np.asarray(center, dtype=float)
        if c_given.shape != (3,) or not np.all(np.isfinite(c_given)):
            raise KinchainError(f"expected `center` with 3 finite coordinates (m), got {np.asarray(center).tolist()}")
    if side is not None and c_given is None:
        raise KinchainError("a cube `side` needs its `center`")
    q0 = None
    R_given = None
    if orientation is not None:
        R_given = np.asarray(orientation, dtype=float)
        if R_given.shape != (3, 3) or np.abs(R_given.T @ R_given - np.eye(3)).max() > 1e-6:
            raise KinchainError("expected `orientation` to be a rotation matrix (3, 3)")
    six = chain.dof >= 6
    if R_given is not None and not six:
        raise KinchainError(f"{chain.name} has {chain.dof} joints: it cannot hold a given orientation; leave it free")
    notes: list[str] = []
    searched = side is None
    if searched:
        from kinchain.plot.workspace import sample_configurations, tip_positions

        Q = sample_configurations(chain, samples, seed=seed)
        P = tip_positions(chain, Q)
        extent = float(np.max(P.max(axis=0) - P.min(axis=0)))
        if extent <= 0:
            raise KinchainError(f"{chain.name}: the tip does not move; no ISO 9283 cube")
        rng = np.random.default_rng(seed)
        axis = _axis1(chain)
        if c_given is not None:
            cands = [c_given]
        else:
            # candidates: the mean of the cloud and random samples away from its outer shell
            r = np.linalg.norm(P - P.mean(axis=0), axis=1)
            inner = P[r < np.percentile(r, 70)]
            pick = rng.choice(len(inner), min(candidates, len(inner)), replace=False)
            cands = [P.mean(axis=0), *inner[pick]]
        scored = []
        for c in cands:
            orients: list[np.ndarray | None] = (
                [R_given] if R_given is not None else list(_candidate_orientations(chain, c, q0)) if six else [None]
            )
            for R in orients:
                s = _largest_side(chain, c, R, fraction, extent, q0, steps=6, grid=False, axis=axis)
                scored.append((s, c, R))
        scored.sort(key=lambda t: -t[0])
        best: tuple[float, np.ndarray | None, np.ndarray | None] = (0.0, None, None)
        for s0, c, R in scored[:4]:
            if s0 <= 0:
                continue
            s = _largest_side(chain, c, R, fraction, min(extent, 2.0 * s0), q0, steps=10, grid=True, axis=axis)
            if s > best[0]:
                best = (s, c, R)
        if best[1] is not None and best[0] > 0:
            best = _refine(chain, best, fraction, extent, q0, axis)
        if best[1] is None or best[0] <= 0:
            raise KinchainError(
                f"{chain.name}: found no cube whose test poses and points it reaches within its joint limits "
                "(an arm whose tip reaches a surface or a curve only, as a planar arm, has no cube)"
            )
        side, c_use, R_use = best[0] * 0.98, best[1], best[2]  # a margin inside the bisected limit
    else:
        assert c_given is not None and side is not None
        c_use = c_given
        R_use = R_given if R_given is not None else None
        if R_use is None and six:
            opts = _candidate_orientations(chain, c_use, q0)
            fits = [R for R in opts if _feasible(chain, c_use, side, R, fraction, approach_distance, q0)]
            R_use = fits[0] if fits else opts[0]
    assert side is not None and c_use is not None
    side = float(side)
    for _ in range(8 if searched else 1):
        corners, poses, qs, approaches, checks = _solve_layout(chain, c_use, side, R_use, fraction,
                                                               approach_distance, q0, seed)
        tight = [c for c in checks if c["margin"] < MIN_MARGIN and not c["what"].startswith("C")]
        if not tight or not searched:
            break
        side *= 0.95  # a commanded pose at a joint limit: shrink the searched cube a little
    if tight:
        notes.append("within " + f"{MIN_MARGIN:.0%} of a joint's range of its limit: "
                     + ", ".join(c["what"] for c in tight))
    for ch in checks:
        del ch["margin"]
        if not math.isfinite(ch["limit_margin"]):
            ch["limit_margin"] = None
    if R_use is None:
        notes.append(f"{chain.name} has {chain.dof} joints: the orientation is free (position-only IK); "
                     "the orientation written is the one the solution reaches")
    return Iso9283Plan(
        robot=chain.name, joint_names=tuple(chain.coordinate_names), center=np.asarray(c_use, dtype=float),
        side=side, corners=corners, poses=poses, q=qs, approaches=approaches, checks=checks,
        fraction=float(fraction), cycles=int(cycles), orientation="free" if R_use is None else "fixed",
        searched=searched, notes=notes,
    )


def _solve_layout(chain: Chain, c_use: np.ndarray, side: float, R_use: np.ndarray | None, fraction: float,
                  approach_distance: float | None, q0: Any, seed: int) -> tuple[Any, ...]:
    """The corners, poses, joint solutions, approaches and IK checks of one cube."""
    d_app = approach_distance if approach_distance is not None else side / 10
    corners, pts = _layout(c_use, side, fraction)
    checks: list[dict[str, Any]] = []
    poses: dict[str, np.ndarray] = {}
    qs: dict[str, np.ndarray] = {}

    def check(what: str, r: Any, k: Any = ()) -> None:
        q = np.asarray(r.q[k])
        checks.append({"what": what, "success": bool(r.success[k]), "position_error": float(r.position_error[k]),
                       "rotation_error": float(r.rotation_error[k]), "limit_margin": _margin(chain, q),
                       "margin": _relative_margin(chain, q)})

    targets = np.array(list(pts.values()))
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, :3, :3] = np.eye(3) if R_use is None else R_use
    T[:, :3, 3] = targets
    goal = T if R_use is not None else targets
    # P1 with the solution farthest from the joint limits, the others in its branch (seeded there)
    q1 = _roomiest(chain, goal[0], seed)
    res = chain.ik(goal, q1, seeds=10)
    for k, pid in enumerate(pts):
        qk = np.asarray(res.q[k])
        qs[pid] = qk
        if R_use is None:  # the orientation the solution reaches, at the exact position
            poses[pid] = np.asarray(chain.fk(qk)).copy()
            poses[pid][:3, 3] = targets[k]
        else:
            poses[pid] = T[k]
        check(pid, res, k)
    approaches = []
    for pid, lab, start in _approach_starts(pts, c_use, d_app):
        if R_use is not None:
            Ts = poses[pid].copy()
            Ts[:3, 3] = start
            r = _near(chain, Ts, qs[pid])
        else:
            r = _near(chain, start, qs[pid])
        approaches.append({"pose_id": pid, "direction": lab, "start": start, "q_start": np.asarray(r.q)})
        check(f"{pid} approach {lab}", r)
    rc = chain.ik(corners, q0, seeds=10)
    for k in range(8):
        check(f"C{k + 1}", rc, k)
    return corners, poses, qs, approaches, checks


def command_rows(plan: Iso9283Plan) -> tuple[list[str], list[list[Any]]]:
    """The command file's header and rows: one row per visit (step, test, cycle, pose_id,
    direction, the commanded pose cmd_x..cmd_qz, its joint values q1..qn, and via_*: the
    point the robot comes from, with its joint values)."""
    from kinchain.lie.coords import quat_from_matrix

    n = len(plan.joint_names)
    header = ["step", "test", "cycle", "pose_id", "direction", "cmd_x", "cmd_y", "cmd_z",
              "cmd_qw", "cmd_qx", "cmd_qy", "cmd_qz", *[f"q{k + 1}" for k in range(n)],
              "via_x", "via_y", "via_z", *[f"via_q{k + 1}" for k in range(n)]]
    quat = {k: quat_from_matrix(T[:3, :3]) for k, T in plan.poses.items()}

    def row(step: int, test: str, cycle: int, pid: str, lab: str, via: np.ndarray, qv: np.ndarray) -> list[Any]:
        T = plan.poses[pid]
        return [step, test, cycle, pid, lab, *T[:3, 3], *quat[pid], *plan.q[pid], *via, *qv]

    rows = []
    step = 1
    prev = "P2"  # the cycle is closed: P1 comes from P2
    for cyc in range(1, plan.cycles + 1):
        for pid in POSE_CYCLE:
            rows.append(row(step, "pose", cyc, pid, "cycle", plan.poses[prev][:3, 3], plan.q[prev]))
            prev = pid
            step += 1
    for a in plan.approaches:
        for cyc in range(1, plan.cycles + 1):
            rows.append(row(step, "multidirectional", cyc, a["pose_id"], a["direction"], a["start"], a["q_start"]))
            step += 1
    return header, rows
