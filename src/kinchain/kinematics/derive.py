"""Derive Denavit-Hartenberg tables from any `Chain`, and convert between the two conventions.

The modified (Craig) table follows Craig's link-frame rules (*Introduction to Robotics*, 3rd
ed., §3.4, with its special cases), applied to the joint axes of the chain at its home
configuration θ = 0:

- ẑ_i lies on joint axis i, pointing in the positive direction of motion (the right-hand rule
  for a revolute joint, the direction of translation for a prismatic one);
- the origin of frame {i} is where the common normal of axes i and i+1 meets axis i, and x̂_i
  points along that normal from axis i to axis i+1; ŷ_i = ẑ_i × x̂_i.

Special cases (each recorded in `DerivedDH.notes`):

- **intersecting axes** (distance below ``geom_tol * L``, see `derive_dh`): a_i = 0, the origin is the intersection
  point and x̂_i = ±(ẑ_i × ẑ_{i+1}) / |ẑ_i × ẑ_{i+1}|. The sign is the one that makes x̂_i
  closest to x̂_{i-1} (so the joint offset satisfies |φ_i| <= π/2); for i = 1 the one closest to
  x̂_s (then ŷ_s, ẑ_s); on a tie (perpendicular) the plus sign, which gives α_i in (0, π).
- **parallel axes** (|ẑ_i × ẑ_{i+1}| below ``geom_tol``): the
  common normal is chosen through the origin of frame {i+1}, so d_{i+1} = 0, and α_i is 0
  (parallel) or π (antiparallel). A run of parallel axes that ends at the last joint has one
  free height along the axes; it is chosen so that the d of the run's first joint is zero too
  (or, when every axis is parallel, at the foot of the origin of {s}). In the standard
  convention the rule for parallel axes i, i+1 is d_i = 0 instead (d_i is measured along axis
  i there), so a run of parallel axes is anchored at its first joint rather than its last.
- **collinear axes** (parallel and intersecting): a_i = 0, the origins coincide (d_{i+1} = 0),
  x̂_i = x̂_{i-1} (for i = 1: x̂_s projected, or ŷ_s); α_i is 0 or π.
- **prismatic joints**: ẑ_i along the direction of translation and the joint variable is d_i.
  A translation has no line of its own; kinchain puts its line through the origin of the
  first named frame that the joint moves (the link frame of the joint: for a URDF the child
  link's frame, for a DH table frame {i}).
- frame {0} coincides with frame {1} at θ = 0 (row 1 is all zero, ``T_s0 = T_s1(0)``); frame
  {n} has its origin where x̂_{n-1} meets axis n (d_n = 0) and x̂_n = x̂_{n-1} at θ = 0
  (φ_n offset 0). The rest goes into the tool transform ``T_nb = T_sn(0)⁻¹ M``.

Nearly parallel axes are the DH singularity (Hayati, 1983): the common normal runs off to a
distance of about L / angle. kinchain still takes the exact common normal (x̂ = ±ẑ_i × ẑ_{i+1}
normalised, the closest points without ``1 - cos²`` cancellation), which reproduces FK to
~1e-10 m for angles down to ~1e-7 rad and again below ~1e-9 rad; in between (measured: 3e-9 rad
gives 1.5e-9 m for a 2 m arm) no double-precision table meets tol = 1e-9, and the self-check
refuses with an error that names the pair; use the PoE chain (or a Hayati-parameterised model)
for such a robot.

The standard table (Denavit & Hartenberg) is built from the same frames (with the standard
parallel-axis rule above) by the exact conversion `modified_to_standard`: standard frame {i}
= modified frame {i} moved by ``Trans(x, a_i) Rot(x, α_i)``, i.e. ẑ_i on axis i+1, x̂_i along
the common normal of axes i and i+1, the origin where that normal meets axis i+1; frame {0}
on axis 1 with d_1 = θ_1 offset = 0, frame {n} = the modified frame {n}. Units: m and rad.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot
from kinchain.lie.se3 import _foot, _inv, _screw_line

__all__ = [
    "DerivedDH",
    "derive_dh",
    "modified_to_standard",
    "pose_errors",
    "standard_to_modified",
]

#: Default tolerance of the special cases (rad, and relative to the robot's size L for
#: distances); see `derive_dh`.
GEOM_TOL = 1e-5

#: Values within this of 0, ±π/2, π (angles) or 0 (lengths, relative to the robot size) are
#: snapped to them, so that canonical zeros are exact zeros.
SNAP = 1e-12


@dataclass(frozen=True)
class DerivedDH:
    """A DH table derived from a chain, with its self-check.

    Attributes
    ----------
    robot : DHRobot
        The table with ``base = T_s0`` and ``tool = T_nb``; ``robot.fk(q)`` reproduces
        ``chain.fk(q)``. ``robot.theta`` holds the joint offsets (the DH joint angle at θ = 0).
    position_error : float
        Largest ``|p_table - p_chain|`` (m) over the self-check configurations (nan if not checked).
    rotation_error : float
        Largest rotation angle (rad) of ``R_tableᵀ R_chain`` over the same configurations.
    notes : tuple of str
        Which rule or special case fixed each frame, one line each.
    samples : int
        Number of configurations of the self-check (0 if not checked).
    """

    robot: DHRobot
    position_error: float
    rotation_error: float
    notes: tuple[str, ...]
    samples: int

    @property
    def max_error(self) -> float:
        """The larger of `position_error` (m) and `rotation_error` (rad)."""
        return float(max(self.position_error, self.rotation_error))

    @property
    def offsets(self) -> FloatArray:
        """Joint offsets: the DH joint angle (revolute) or d (prismatic) at θ = 0."""
        r = self.robot
        return np.where([t == "prismatic" for t in r.joint_types], r.d, r.theta)


# ------------------------------------------------------------------------------ small helpers
def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v)


def _rx(alpha: float, a: float = 0.0) -> FloatArray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0, 0, a], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def _frame(origin: FloatArray, x: FloatArray, z: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, 0] = x
    T[:3, 1] = np.cross(z, x)
    T[:3, 2] = z
    T[:3, 3] = origin
    return T


def _snap_angle(x: float) -> float:
    for target in (0.0, np.pi / 2, -np.pi / 2, np.pi, -np.pi):
        if abs(x - target) < SNAP:
            x = target
    if x <= -np.pi:  # report π, never -π
        x = np.pi
    return float(x) + 0.0


def _snap_length(x: float, scale: float) -> float:
    if abs(x) < SNAP * scale:
        return 0.0
    short = float(f"{x:.12g}")  # 0.43179999999999996 -> 0.4318 (a change below 1e-12 |x|)
    return short if abs(short - x) < SNAP * scale else float(x)


def _clean_transform(T: FloatArray, scale: float) -> FloatArray:
    """Round-off cleanup of a home transform: entries within 1e-14 of 0 or ±1 snap to them."""
    T = T.copy()
    R = T[:3, :3]
    R[np.abs(R) < 1e-14] = 0.0
    R[np.abs(np.abs(R) - 1.0) < 1e-14] = np.sign(R[np.abs(np.abs(R) - 1.0) < 1e-14])
    p = T[:3, 3]
    p[np.abs(p) < 1e-14 * scale] = 0.0
    for k in range(3):
        p[k] = _snap_length(float(p[k]), scale)
    return T + 0.0


def _closest(
    p1: FloatArray, z1: FloatArray, p2: FloatArray, z2: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Closest points of two non-parallel lines (on line 1, on line 2).

    With ``c = z1 × z2`` and ``w = p2 - p1``: ``s = (w × z2)·c / |c|²``, ``t = (w × z1)·c / |c|²``
    (no ``1 - cos²`` cancellation for nearly parallel lines).
    """
    c = np.cross(z1, z2)
    cc = float(np.dot(c, c))
    w = p2 - p1
    s = float(np.dot(np.cross(w, z2), c)) / cc
    t = float(np.dot(np.cross(w, z1), c)) / cc
    return p1 + s * z1, p2 + t * z2


def pose_errors(T1: FloatArray, T2: FloatArray) -> tuple[float, float]:
    """Largest position (m) and rotation (rad) difference between two batches of transforms.

    The angle is ``atan2(|vee(R - Rᵀ)| / 2, (tr R - 1) / 2)`` of ``R = R1ᵀ R2``, accurate near
    0 and near π.
    """
    dp = np.linalg.norm(T1[..., :3, 3] - T2[..., :3, 3], axis=-1)
    R = np.swapaxes(T1[..., :3, :3], -1, -2) @ T2[..., :3, :3]
    s = 0.5 * np.linalg.norm(
        np.stack(
            [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
            -1,
        ),
        axis=-1,
    )
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    ang = np.arctan2(s, c)
    return float(np.max(dp, initial=0.0)), float(np.max(ang, initial=0.0))


def _chain_scale(chain: Chain) -> float:
    """Size L of the robot (m): the largest distance of a home frame origin from {s} (>= 1e-3)."""
    return float(max(1e-3, np.linalg.norm(chain.frame_homes[:, :3, 3], axis=-1).max()))


def _joint_lines(chain: Chain) -> tuple[FloatArray, FloatArray, list[str]]:
    """Direction z (n, 3) and a point p (n, 3) of every joint axis at home, with notes."""
    n = chain.n_joints
    Z = np.empty((n, 3))
    P = np.empty((n, 3))
    notes = []
    for i in range(n):
        if chain.joint_types[i] == "revolute":
            Z[i], P[i], _ = _screw_line(chain.screws[i])  # P: the point nearest the origin of {s}
        else:
            Z[i] = _unit(chain.screws[i, 3:])
            moved = [j for j, m in enumerate(chain.frame_joints) if m == i + 1]
            if moved:
                j = moved[0]
                where = f"the origin of frame {chain.frame_names[j]!r}"
            else:
                j = max(j for j, m in enumerate(chain.frame_joints) if m <= i)
                where = f"the origin of frame {chain.frame_names[j]!r} (the last frame before it)"
            P[i] = chain.frame_homes[j, :3, 3]
            notes.append(
                f"joint {i + 1} ({chain.joint_names[i]}): prismatic; ẑ_{i + 1} along the direction "
                f"of translation, the joint variable is d_{i + 1}; its line is taken through "
                f"{where}"
            )
    return Z, P, notes


# ------------------------------------------------------------------------------ derivation
def derive_dh(
    chain: Chain | DHRobot,
    convention: Literal["modified", "standard"] = "modified",
    *,
    check: bool = True,
    tol: float = 1e-9,
    geom_tol: float = GEOM_TOL,
    samples: int = 64,
    seed: int = 0,
) -> DerivedDH:
    """The DH table of a chain, by the link-frame rules (see the module docstring).

    Parameters
    ----------
    chain : Chain or DHRobot
        Any chain (from PoE screws, a URDF or a DH table), without mimic couplings; a
        `DHRobot` is converted with ``to_chain()`` first (its table is re-derived).
    convention : {"modified", "standard"}
        Craig's modified DH (default) or the standard (distal) convention.
    check : bool
        Compare the table's FK (with base and tool) against ``chain.fk`` at θ = 0 and at
        `samples` random configurations within the limits, and raise `KinchainError` if the
        position (m) or rotation (rad) error exceeds `tol`.
    tol : float
        The self-check tolerance (m and rad).
    geom_tol : float
        Tolerance of the special cases (rad; distances ``geom_tol * L``, L the robot's size):
        axes within it of parallel are taken as parallel, axes closer than ``geom_tol * L`` as
        intersecting, so that the rounding of real files (π written as 3.141592653, π/2 as
        1.5708) gives the special-case rows. The table so made is kept when it passes the
        self-check at `tol`; otherwise (a real small misalignment, e.g. of a calibrated
        robot) the decisions are made again exactly (distance < tol / 100, sine of the angle
        < tol / (100 L)), which keeps the error of treating an almost-degenerate pair as exact
        below tol / 10. Default `GEOM_TOL` (1e-5).
    samples, seed : int
        Number of random configurations of the self-check and the seed of their generator.

    Returns
    -------
    DerivedDH
        ``.robot`` is the `DHRobot` (with ``base = T_s0``, ``tool = T_nb``, joint offsets in
        ``theta``), plus the self-check errors and the notes.

    Examples
    --------
    >>> import kinchain
    >>> from kinchain.kinematics.derive import derive_dh
    >>> dh = derive_dh(kinchain.load("planar3r")).robot
    >>> dh.a.tolist(), dh.alpha.tolist(), dh.d.tolist()
    ([0.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    >>> dh.tool[:3, 3].tolist()
    [1.0, 0.0, 0.0]
    """
    if isinstance(chain, DHRobot):
        chain = chain.to_chain()
    if not isinstance(chain, Chain):
        raise KinchainError(
            f"expected `chain` to be a Chain or DHRobot, got {type(chain).__name__}"
        )
    if convention not in ("modified", "standard"):
        raise KinchainError(
            f"expected `convention` to be 'modified' or 'standard', got {convention!r}"
        )
    if not (isinstance(tol, (int, float)) and np.isfinite(tol) and tol > 0):
        raise KinchainError(f"expected `tol` to be a positive number, got {tol!r}")
    if not (isinstance(geom_tol, (int, float)) and np.isfinite(geom_tol) and 0 < geom_tol < 0.1):
        raise KinchainError(f"expected `geom_tol` to be a number in (0, 0.1) (rad), got {geom_tol!r}")
    _check_sampling(samples, seed, 0, chain.n_joints)
    if chain.coupling is not None:
        raise KinchainError(
            f"chain {chain.name!r} has mimic joints (a coupling θ = A q + b); a DH table has one "
            "independent variable per row, so it cannot hold them: take a subchain without them "
            "or use the PoE chain"
        )
    n = chain.n_joints
    if n == 0:
        raise KinchainError(
            f"chain {chain.name!r} has no moving joints; there is no DH table to derive"
        )
    standard = convention == "standard"
    L = _chain_scale(chain)
    strict = (tol / 100.0, tol / (100.0 * L))  # (intersecting: m, parallel: sine)
    loose = (max(geom_tol * L, strict[0]), max(geom_tol, strict[1]))
    q = _sample_q(chain, samples, seed, L)
    robot, notes, kind, Z = _build(chain, standard, L, loose, strict)
    pos_err, rot_err = pose_errors(robot.fk(q), chain.fk(q))
    if loose != strict and not (pos_err <= tol and rot_err <= tol):
        # the pairs taken as parallel or intersecting within geom_tol move the FK by more than
        # tol: derive again with the exact decisions (tol / 100), as for a calibrated robot
        robot, notes, kind, Z = _build(chain, standard, L, strict, strict)
        pos_err, rot_err = pose_errors(robot.fk(q), chain.fk(q))
    count = q.shape[0]
    if not check:
        pos_err = rot_err = float("nan")
        count = 0
    elif not (pos_err <= tol and rot_err <= tol):
        worst = [
            f"joints {i + 1}-{i + 2}"
            for i in range(n - 1)
            if kind[i] in ("skew", "intersecting")
            and np.linalg.norm(np.cross(Z[i], Z[i + 1])) < 1e-6
        ]
        hint = (
            (
                f"; nearly parallel axes at {', '.join(worst)} (the DH singularity): use the "
                "PoE chain or a Hayati-parameterised model"
            )
            if worst
            else ""
        )
        raise KinchainError(
            f"the derived DH table of {chain.name!r} does not reproduce its FK: position error "
            f"{pos_err:.3g} m, rotation error {rot_err:.3g} rad > tol {tol:g}{hint}"
        )
    return DerivedDH(
        robot=robot,
        position_error=pos_err,
        rotation_error=rot_err,
        notes=tuple(notes),
        samples=count,
    )


def _build(
    chain: Chain,
    standard: bool,
    L: float,
    tols: tuple[float, float],
    strict: tuple[float, float],
) -> tuple[DHRobot, list[str], list[str], FloatArray]:
    """The table by the link-frame rules with the decisions `tols` (intersecting: distance in m,
    parallel: sine of the angle); pairs that only `tols`, not `strict`, call special are noted.
    Returns the table, the notes, the kind of each pair and the axis directions."""
    n = chain.n_joints
    tol_int, tol_par = tols
    Z, P, notes = _joint_lines(chain)
    pair_notes: list[str] = []

    # classify the pairs (i, i+1), i = 0 .. n-2 (0-based)
    kind: list[str] = []
    meet: list[FloatArray | None] = []  # where x̂_i meets axis i+1 (non-parallel pairs)
    O: list[FloatArray | None] = [None] * n
    m2: FloatArray
    for i in range(n - 1):
        z1, z2 = Z[i], Z[i + 1]
        sin = float(np.linalg.norm(np.cross(z1, z2)))
        if sin < tol_par:
            dist = float(np.linalg.norm(np.cross(P[i + 1] - P[i], z1)))
            kind.append("collinear" if dist < tol_int else "parallel")
            meet.append(None)
            if sin >= strict[1]:
                pair_notes.append(
                    f"joints {i + 1}-{i + 2}: axes {np.degrees(np.arcsin(min(sin, 1.0))):.2g}° "
                    f"({sin:.2g} rad) from parallel, within the geometric tolerance: taken as "
                    "parallel (rounding in the source)"
                )
        else:
            c1, c2 = _closest(P[i], z1, P[i + 1], z2)
            if np.linalg.norm(c2 - c1) < tol_int:
                if np.linalg.norm(c2 - c1) >= strict[0]:
                    pair_notes.append(
                        f"joints {i + 1}-{i + 2}: axes {np.linalg.norm(c2 - c1):.2g} m apart, "
                        "within the geometric tolerance: taken as intersecting"
                    )
                kind.append("intersecting")
                mid = 0.5 * (c1 + c2)
                O[i], m2 = mid, mid
            else:
                kind.append("skew")
                O[i], m2 = c1, c2
            meet.append(m2)

    # origins of parallel runs, back to front: a run k..m of parallel/collinear pairs
    i = n - 1
    while i >= 0:
        m = i
        k = m
        while k > 0 and kind[k - 1] in ("parallel", "collinear"):
            k -= 1
        # joints k..m form a run (k == m: a single joint)
        if m < n - 1:
            anchor = O[m]
            assert anchor is not None
        elif k > 0:
            anchor = meet[k - 1]  # O_k at the meet point of x̂_{k-1}: d_k = 0
            assert anchor is not None
        else:
            anchor = np.zeros(3)  # every axis parallel: at the height of the origin of {s}
        if m == n - 1:
            O[m] = _foot(anchor, P[m], Z[m])
        if standard and 0 < k < m < n - 1:
            # standard rule d_j = 0 for parallel axes j, j+1: anchor at the run's start instead
            first = meet[k - 1]
            assert first is not None
            O[k] = _foot(first, P[k], Z[k])
            for j in range(k + 1, m):
                prev = O[j - 1]
                assert prev is not None
                O[j] = _foot(prev, P[j], Z[j])
        else:
            for j in range(m - 1, k - 1, -1):
                nxt = O[j + 1]
                assert nxt is not None
                O[j] = _foot(nxt, P[j], Z[j])
        i = k - 1

    # x̂ directions, front to back
    X = np.empty((n, 3))
    for i in range(n):
        z = Z[i]
        if i == 0:
            refs = [np.array([1.0, 0, 0]), np.array([0.0, 1, 0]), np.array([0.0, 0, 1])]
        else:
            refs = [X[i - 1]]
        k_i = kind[i] if i < n - 1 else "last"
        if k_i == "skew":
            mp, op = meet[i], O[i]
            assert mp is not None and op is not None
            nrm = _unit(np.cross(z, Z[i + 1]))  # exactly ⊥ both axes; the sign from axis i to i+1
            X[i] = nrm if np.dot(mp - op, nrm) >= 0 else -nrm
        elif k_i == "intersecting":
            nrm = _unit(np.cross(z, Z[i + 1]))
            sign = 1.0
            for r in refs:
                dot = float(np.dot(nrm, r))
                if abs(dot) > 1e-9:
                    sign = 1.0 if dot > 0 else -1.0
                    break
            X[i] = sign * nrm
            which = "+" if sign > 0 else "-"
            ref_name = "x̂_s (then ŷ_s, ẑ_s)" if i == 0 else f"x̂_{i}"
            pair_notes.append(
                f"joints {i + 1}-{i + 2}: axes intersect; a_{i + 1} = 0, "
                f"x̂_{i + 1} = {which}ẑ_{i + 1}×ẑ_{i + 2} "
                f"(normalised; the sign closer to {ref_name}, + on a tie)"
            )
        elif k_i == "parallel":
            nxt, cur = O[i + 1], O[i]
            assert nxt is not None and cur is not None
            w = nxt - cur
            X[i] = _unit(w - z * np.dot(w, z))
            anti = np.dot(z, Z[i + 1]) < 0
            if standard:
                rule = (f"standard: common normal x̂_{i + 1} chosen so that d_{i + 1} = 0 "
                        "where it is free")
            else:
                rule = f"common normal through the origin of frame {{{i + 2}}}, so d_{i + 2} = 0"
            pair_notes.append(
                f"joints {i + 1}-{i + 2}: {'antiparallel' if anti else 'parallel'} axes "
                f"(α_{i + 1} = {'π' if anti else '0'}); {rule}"
            )
        else:  # collinear or the last frame: x̂ from the reference
            w = refs[0] - z * np.dot(refs[0], z)
            if np.linalg.norm(w) < 1e-6 and len(refs) > 1:
                w = refs[1] - z * np.dot(refs[1], z)
            X[i] = _unit(w)
            if k_i == "collinear":
                anti = np.dot(z, Z[i + 1]) < 0
                pair_notes.append(
                    f"joints {i + 1}-{i + 2}: collinear{' antiparallel' if anti else ''} axes "
                    f"(α_{i + 1} = {'π' if anti else '0'}); a_{i + 1} = 0, d_{i + 2} = 0, "
                    f"x̂_{i + 1} = {'x̂_' + str(i) if i else 'x̂_s projected'}"
                )
        X[i] = _unit(X[i] - z * np.dot(X[i], z))

    frames = np.array([_frame(O[i], X[i], Z[i]) for i in range(n)])  # type: ignore[arg-type]
    base: FloatArray = frames[0].copy()
    tool: FloatArray = _inv(frames[-1]) @ chain.home
    rows = np.zeros((n, 4))  # a_{i-1}, alpha_{i-1}, d_i, phi_i
    for i in range(1, n):
        T = _inv(frames[i - 1]) @ frames[i]
        R, p = T[:3, :3], T[:3, 3]
        alpha = float(np.arctan2(-R[1, 2], R[2, 2]))
        phi = float(np.arctan2(-R[0, 1], R[0, 0]))
        a = float(p[0])
        d = float(p[2] * np.cos(alpha) - p[1] * np.sin(alpha))
        rows[i] = (_snap_length(a, L), _snap_angle(alpha), _snap_length(d, L), _snap_angle(phi))
    base, tool = _clean_transform(base, L), _clean_transform(tool, L)
    notes.insert(0, "frame {0} = frame {1} at θ = 0 (row 1 is zero; T_s0 = T_s1(0))")
    if n > 1:
        notes.append(
            f"frame {{{n}}}: origin where x̂_{n - 1} meets axis {n} (d_{n} = 0), x̂_{n} = x̂_{n - 1} "
            f"at θ = 0 (φ_{n} offset 0); the rest is in T_nb"
        )
    notes.extend(pair_notes)
    robot = DHRobot(
        "modified",
        a=rows[:, 0],
        alpha=rows[:, 1],
        d=rows[:, 2],
        theta=rows[:, 3],
        joint_types=chain.joint_types,
        joint_names=chain.joint_names,
        limits=chain.limits,
        base=base,
        tool=tool,
        name=chain.name,
    )
    if standard:
        robot = modified_to_standard(robot)
        notes.append("standard table: frame {i} = modified frame {i} · Trans(x, a_i) Rot(x, α_i)")
    return robot, notes, kind, Z



#: Most sampled coordinate values (samples x coordinates) an analysis takes: bounds its time
#: and memory before anything is allocated (200 samples of a 60000-joint chain is 1.2e7).
MAX_SAMPLED_VALUES = 50_000_000


def _check_sampling(samples: Any, seed: Any, minimum: int, dof: int = 1) -> None:
    """Refuse a `samples` count below `minimum`, one whose ``samples x dof`` passes
    `MAX_SAMPLED_VALUES`, and a `seed` that is not an integer >= 0."""
    for key, value, low in (("samples", samples, minimum), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            what = "a positive" if low == 1 else "a non-negative"
            raise KinchainError(f"expected `{key}` to be {what} integer, got {value!r}")
    most = MAX_SAMPLED_VALUES // max(int(dof), 1)
    if samples > most:
        raise KinchainError(
            f"expected `samples` at most {most} for {dof} coordinates (samples x coordinates "
            f"<= {MAX_SAMPLED_VALUES:.0e} bounds time and memory), got {samples}"
        )


def _sample_box(
    revolute: Sequence[bool] | np.ndarray, limits: FloatArray | None, L: float
) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds (k,) for sampling k coordinates: their limits, but at most ±10π
    (revolute) or ±10 L m (prismatic), and ±π or ±L m where a limit is infinite or absent."""
    rev = np.asarray(revolute, dtype=bool)
    default = np.where(rev[:, None], [[-np.pi, np.pi]], [[-L, L]])
    lim = default if limits is None else np.array(limits, dtype=float)
    lo = np.where(np.isfinite(lim[:, 0]), np.maximum(lim[:, 0], -10 * default[:, 1]), default[:, 0])
    hi = np.where(np.isfinite(lim[:, 1]), np.minimum(lim[:, 1], 10 * default[:, 1]), default[:, 1])
    return lo, hi


def _uniform(rng: random.Random, lo: FloatArray, hi: FloatArray, k: int) -> FloatArray:
    """k uniform draws (k, len(lo)) in the box [lo, hi).

    Driven by the stdlib's ``random.Random`` (whose sequence for a seed Python keeps across
    versions): the checks of ``kinchain dh`` and ``kinchain info`` sample a few hundred
    configurations, and ``numpy.random`` costs ~45 ms to import at start-up, more than the draws.
    """
    u = np.array([rng.random() for _ in range(k * lo.shape[0])]).reshape(k, lo.shape[0])
    return lo + (hi - lo) * u


def _sample_q(chain: Chain, samples: int, seed: int, L: float) -> FloatArray:
    """θ = 0 plus `samples` uniform draws within the limits (±π, or ±L m, where unbounded)."""
    n = chain.n_joints
    lo, hi = _sample_box([t == "revolute" for t in chain.joint_types], chain.limits, L)
    q = _uniform(random.Random(seed), lo, hi, samples)
    return np.concatenate([np.zeros((1, n)), q], axis=0)


# ------------------------------------------------------------------------------ conversions
def _check_dh(robot: DHRobot, want: str) -> None:
    if not isinstance(robot, DHRobot):
        raise KinchainError(f"expected `robot` to be a DHRobot, got {type(robot).__name__}")
    if robot.convention != want:
        raise KinchainError(f"expected a {want} DH table, got convention {robot.convention!r}")


def modified_to_standard(robot: DHRobot) -> DHRobot:
    """The exact standard-DH table of a modified-DH table (same FK, base changed).

    Standard frame {i} is modified frame {i} moved by ``Trans(x, a_i) Rot(x, α_i)`` (i = 0..n,
    with a_n = α_n = 0), so standard row i is ``(a_i, α_i, d_i, θ_i)`` = (modified a and α of
    row i+1, modified d and φ of row i), and ``T_s0`` becomes ``T_s0 Trans(x, a_0) Rot(x, α_0)``.

    Examples
    --------
    >>> import numpy as np, kinchain
    >>> from kinchain.kinematics.derive import modified_to_standard
    >>> mdh = kinchain.load_model("panda")
    >>> sdh = modified_to_standard(mdh)
    >>> q = np.linspace(-1, 1, 7)
    >>> bool(np.allclose(sdh.fk(q), mdh.fk(q), atol=1e-12))
    True
    """
    _check_dh(robot, "modified")
    a = np.append(robot.a[1:], 0.0)
    alpha = np.append(robot.alpha[1:], 0.0)
    base = robot.base @ _rx(float(robot.alpha[0]), float(robot.a[0]))
    return robot.replace(convention="standard", a=a, alpha=alpha, base=base)


def standard_to_modified(robot: DHRobot) -> DHRobot:
    """The exact modified-DH table of a standard-DH table (same FK, tool changed).

    The inverse of `modified_to_standard` with a_0 = α_0 = 0: modified row i+1 takes the a and
    α of standard row i, and the last standard row's ``Trans(x, a_n) Rot(x, α_n)`` moves into
    the tool, ``T_nb -> Trans(x, a_n) Rot(x, α_n) T_nb``.
    """
    _check_dh(robot, "standard")
    a = np.insert(robot.a[:-1], 0, 0.0)
    alpha = np.insert(robot.alpha[:-1], 0, 0.0)
    tool = _rx(float(robot.alpha[-1]), float(robot.a[-1])) @ robot.tool
    return robot.replace(convention="modified", a=a, alpha=alpha, tool=tool)
