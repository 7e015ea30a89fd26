"""URDF tree -> `Chain`: the serial chain between two links, every link a named frame.

Walking from link `base` down to link `tip`, the home pose of each link frame in the base frame
is ``T_base,child = T_base,parent @ origin`` (fixed joints fold into these constants). A moving
joint with unit axis ``a`` (child frame) whose child frame has home pose ``(R, p)`` has the
space screw ``S = [R a; -(R a) × p]`` (revolute, continuous) or ``S = [0; R a]`` (prismatic),
so that ``T_base,tip(θ) = e^[S1]θ1 ⋯ e^[Sn]θn T_base,tip(0)`` equals the URDF composition
``origin_1 · motion_1(θ1) ⋯`` exactly (Lynch & Park, *Modern Robotics*, sec. 4.1).

Mimic joints, ``θ_j = multiplier · θ_ref + offset``, become rows of the chain's `coupling`;
the coordinates q are the remaining (actuated) joints, in chain order.

Inertials (`Chain.inertials`, for gravity torques): each link frame of the chain gets the mass
and centre of mass of the link's own ``<inertial>`` together with everything that hangs off it
and is not on the chain (a gripper, a camera, the other fingers, a head), whole subtrees with
their own joints at zero (the URDF's home: mimic offsets are not applied). Only ``mass`` and
the ``<origin xyz>`` of each ``<inertial>`` count; a link without one has no mass. A robot
without any ``<inertial>`` gives a chain without inertials.
"""

from __future__ import annotations

import warnings
from collections.abc import Collection

import numpy as np

from kinchain._validation import KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.lie.se3 import cross3
from kinchain.urdf.tree import Joint, UrdfTree, UrdfWarning

__all__ = ["chain_from_urdf", "default_tip"]


def default_tip(robot: UrdfTree, base: str) -> str:
    """The single leaf below `base`, or an error that lists the candidate tips."""
    leaves = robot.leaves_below(base)
    if len(leaves) == 1:
        return leaves[0]
    raise KinchainError(
        f"{robot.source}: robot {robot.name!r} has {len(leaves)} tips below {base!r}; "
        f"choose one with tip=... (--tip): {list(leaves)}"
    )


def _resolve_mimic(
    robot: UrdfTree, j: Joint, memo: dict[str, tuple[str, float, float]]
) -> tuple[str, float, float]:
    """``(reference, a, b)`` with ``θ_j = a θ_reference + b`` and the reference not a mimic.

    Walks the mimic references up to an actuated joint (or a memoised one), so that resolving
    every joint of a chain is O(n) in all."""
    walk: list[Joint] = []
    seen: set[str] = set()
    cur = j
    while cur.mimic is not None and cur.name not in memo:
        if cur.name in seen:
            raise KinchainError(
                f"{robot.source}: joint {j.name!r}: mimic loop through {sorted(seen)[:10]}"
            )
        seen.add(cur.name)
        walk.append(cur)
        ref = robot.joint(cur.mimic.joint)
        if not ref.is_moving:
            raise KinchainError(
                f"{robot.source}: joint {cur.name!r} mimics the {ref.type} joint {ref.name!r}"
            )
        cur = ref
    top = memo.get(cur.name, (cur.name, 1.0, 0.0))
    for w in reversed(walk):  # θ_w = m θ_ref + o, θ_ref = a θ_top + b
        assert w.mimic is not None
        m, o = w.mimic.multiplier, w.mimic.offset
        top = (top[0], m * top[1], m * top[2] + o)
        memo[w.name] = top
    return top


def chain_from_urdf(
    robot: UrdfTree,
    base: str | None = None,
    tip: str | None = None,
    *,
    unknown_mass: Collection[str] = (),
) -> Chain:
    """The `Chain` from link `base` to link `tip` of a URDF robot, in the `base` frame.

    Parameters
    ----------
    robot : UrdfRobot
    base : str, optional
        Base link (default: the root). Any ancestor of `tip` works; the poses are then
        ``T_base,f = T_root,base⁻¹ T_root,f``.
    tip : str, optional
        Tip link (default: the single leaf below `base`; with several, an error lists them).
    unknown_mass : collection of str
        Links whose mass is not known (MJCF bodies with mesh geoms and no ``<inertial>``): the
        frames that carry them get NaN inertial rows, which `Chain.gravity_torques` refuses.

    Returns
    -------
    Chain
        ``frame_names`` are the links from `base` to `tip` (fixed-joint links included),
        ``joint_names`` the moving joints, ``coordinate_names`` the actuated ones (mimic
        joints excluded, coupled through ``coupling``), limits ``(lower, upper)`` with ±inf
        for continuous joints, ``inertials`` per link frame as the module's docstring says
        (None when the robot has no ``<inertial>`` at all).

    Raises
    ------
    KinchainError
        Unknown links, a tip not below the base, a floating or planar joint on the path.
    """
    if not isinstance(robot, UrdfTree):
        raise KinchainError(f"expected `robot` to be a UrdfRobot, got {type(robot).__name__}")
    base = robot.root if base is None else str(base)
    robot.link(base)
    tip = default_tip(robot, base) if tip is None else str(tip)
    robot.link(tip)
    path = robot.path(base, tip)
    for j in path:
        if j.type in ("floating", "planar"):
            raise KinchainError(
                f"{robot.source}: joint {j.name!r} on the chain {base!r} -> {tip!r} is {j.type}; "
                "a serial chain takes revolute, continuous, prismatic and fixed joints only "
                "(pick a base below it with base=...)"
            )
    T = np.eye(4)
    homes = [T]
    frame_joints = [0]
    names = [base]
    screws: list[np.ndarray] = []
    moving: list[Joint] = []
    for j in path:
        with np.errstate(over="ignore", invalid="ignore"):
            T = T @ j.origin.matrix
        if not np.isfinite(T).all():
            # huge but finite origins (1e300) compose to inf: say which joint, in which file
            raise KinchainError(
                f"{robot.source}:{j.line}: joint {j.name!r}: the pose of link {j.child!r} overflows "
                "(its origins add up past the largest float)"
            )
        if j.is_moving:
            a = T[:3, :3] @ np.asarray(j.axis)
            if j.type == "prismatic":
                s = np.concatenate([np.zeros(3), a])
            else:
                s = np.concatenate([a, -cross3(a, T[:3, 3])])
            screws.append(s)
            moving.append(j)
        homes.append(T)
        frame_joints.append(len(moving))
        names.append(j.child)
    n = len(moving)
    S = np.array(screws).reshape(n, 6)
    types = tuple("prismatic" if j.type == "prismatic" else "revolute" for j in moving)
    limits = np.array([j.limits for j in moving], dtype=float).reshape(n, 2)
    coupling, offset, coordinate_joints = _coupling(robot, moving, base, tip)
    return Chain(
        screws=S,
        frame_homes=np.array(homes),
        frame_joints=tuple(frame_joints),
        frame_names=tuple(names),
        joint_names=tuple(j.name for j in moving),
        joint_types=types,
        limits=limits,
        coupling=coupling,
        coupling_offset=offset,
        coordinate_joints=coordinate_joints,
        name=robot.name,
        inertials=_inertials(robot, names, set(unknown_mass)),
    )


def _inertials(robot: UrdfTree, frames: list[str], unknown: set[str]) -> np.ndarray | None:
    """``(m, cx, cy, cz)`` per chain link: the link and the subtrees off the chain below it,
    their joints at zero, centre of mass in the link frame (None: no inertial in the robot)."""
    if not unknown and all(lk.inertial is None for lk in robot.links):
        return None
    with np.errstate(over="ignore", invalid="ignore"):  # absurd origins (1e300): unknown, below
        below = _subtree_moments(robot, frozenset(unknown))
        on_chain = set(frames)
        rows = np.zeros((len(frames), 4))
        for f, link in enumerate(frames):
            m, h = _own_moment(robot, link, unknown)
            for j in robot.child_joints(link):
                if j.child not in on_chain:  # a subtree that leaves the chain here
                    mc, hc, O = below[j.child]
                    m, h = m + mc, h + O[:3, :3] @ hc + mc * O[:3, 3]
            if m > 0 or np.isnan(m):
                rows[f] = (m, *(h / m))
    rows[~np.isfinite(rows).all(axis=1)] = np.nan  # an unknown part, or a sum past the floats
    return rows


def _own_moment(robot: UrdfTree, link: str, unknown: set[str] | frozenset[str]) -> tuple[float, np.ndarray]:
    """(mass, first moment m c in the link frame) of the link's own <inertial>."""
    if link in unknown:
        return float("nan"), np.full(3, np.nan)
    inertial = robot.link(link).inertial
    if inertial is None:
        return 0.0, np.zeros(3)
    return inertial.mass, inertial.mass * np.asarray(inertial.origin.xyz, dtype=float)


def _subtree_moments(
    robot: UrdfTree, unknown: frozenset[str]
) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """Per link: (mass, first moment in the link frame) of its whole subtree with every joint
    at zero, and the origin of the joint above it; one bottom-up pass, cached on the robot
    (building chain after chain of one tree stays O(path))."""
    per_unknown = robot._index.setdefault("subtree_moments", {})
    cached = per_unknown.get(unknown)
    if cached is not None:
        return cached
    order, stack = [], [robot.root]
    while stack:
        lk = stack.pop()
        order.append(lk)
        stack.extend(j.child for j in robot.child_joints(lk))
    out: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
    for lk in reversed(order):  # children before parents
        m, h = _own_moment(robot, lk, unknown)
        for j in robot.child_joints(lk):
            mc, hc, O = out[j.child]
            m, h = m + mc, h + O[:3, :3] @ hc + mc * O[:3, 3]
        parent = robot.parent_joint(lk)
        out[lk] = (m, h, np.eye(4) if parent is None else parent.origin.matrix)
    per_unknown[unknown] = out
    return out


def _coupling(
    robot: UrdfTree, moving: list[Joint], base: str, tip: str
) -> tuple[np.ndarray | None, np.ndarray | None, tuple[int, ...] | None]:
    """Coupling rows, offsets and, per coordinate, the joint that carries it (see Chain)."""
    if not any(j.mimic is not None for j in moving):
        return None, None, None
    index = {j.name: i for i, j in enumerate(moving)}
    memo: dict[str, tuple[str, float, float]] = {}
    resolved = [
        (j.name, 1.0, 0.0) if j.mimic is None else _resolve_mimic(robot, j, memo) for j in moving
    ]
    # one coordinate per reference; a reference outside the chain is replaced by the first
    # joint of the chain that follows it (its own value becomes the coordinate)
    first_of: dict[str, tuple[int, float, float]] = {}
    for i, (ref, a, b) in enumerate(resolved):
        if ref not in index and ref not in first_of:
            if a == 0.0:
                raise KinchainError(
                    f"{robot.source}: joint {moving[i].name!r} mimics {ref!r} (not on the chain) "
                    "with multiplier 0; it cannot stand for that joint's coordinate"
                )
            first_of[ref] = (i, a, b)
            warnings.warn(
                f"{robot.source}: joint {moving[i].name!r} mimics joint {ref!r}, which is not on "
                "the "
                f"chain {base!r} -> {tip!r}; its own value is taken as a coordinate",
                UrdfWarning,
                stacklevel=4,
            )
    # columns in chain order: actuated joints and stand-ins for outside references
    order = []
    for i, (ref, _a, _b) in enumerate(resolved):
        if ref in index and moving[i].mimic is None:
            order.append(("in", ref, i))
        elif ref not in index and first_of[ref][0] == i:
            order.append(("out", ref, i))
    col_of = {ref: c for c, (_, ref, _) in enumerate(order)}
    n, dof = len(moving), len(order)
    A = np.zeros((n, dof))
    off = np.zeros(n)
    for i, (ref, a, b) in enumerate(resolved):
        c = col_of[ref]
        if ref in index:
            A[i, c], off[i] = a, b
        elif first_of[ref][0] == i:  # the stand-in itself: exactly its own coordinate
            A[i, c], off[i] = 1.0, 0.0  # (b - a b0 / a0 below can round to 1e-16, not 0)
        else:  # θ_ref = (q_c - b0) / a0 where q_c is the stand-in joint's value
            _, a0, b0 = first_of[ref]
            A[i, c], off[i] = a / a0, b - a * b0 / a0
    return A, off, tuple(i for _, _, i in order)
