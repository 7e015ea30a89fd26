"""Text rendering of a URDF tree: links, joints (type, axis, limits), candidate chains, DOF."""

from __future__ import annotations

import math

from kinchain._validation import KinchainError
from kinchain.urdf.model import Joint, UrdfRobot

__all__ = ["describe_tree"]

#: Deepest indentation of the tree text, and most candidate chains listed (a hostile or huge
#: tree must not make the text quadratic in its size).
MAX_INDENT = 40
MAX_CHAINS = 200


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.6g}"


def _joint_text(j: Joint) -> str:
    parts = [f"{j.type}"]
    if j.is_moving or j.type == "planar":
        parts.append("axis (" + ", ".join(_fmt(a) for a in j.axis) + ")")
        if j.axis_raw is not None and j.axis_raw != j.axis:
            parts.append("(normalised from (" + ", ".join(_fmt(a) for a in j.axis_raw) + "))")
    if j.type in ("revolute", "prismatic"):
        lo, hi = j.limits
        unit = "m" if j.type == "prismatic" else "rad"
        parts.append(f"limits [{_fmt(lo)}, {_fmt(hi)}] {unit}")
    if j.mimic is not None:
        parts.append(f"mimic {j.mimic.multiplier:g} * {j.mimic.joint} + {j.mimic.offset:g}")
    return ", ".join(parts)


def describe_tree(robot: UrdfRobot) -> str:
    """A multi-line description of a URDF robot's tree, its candidate chains and its DOF.

    Each link is indented under its parent and preceded by the joint that carries it
    (``-[name: type, axis (x, y, z), limits [lo, hi] rad]->``); then one line per candidate
    chain (root -> each leaf) with its moving-joint count, and the DOF (actuated joints,
    mimic joints excluded).
    """
    if not isinstance(robot, UrdfRobot):
        raise KinchainError(f"expected a UrdfRobot, got {type(robot).__name__}")
    moving = robot.moving_joints
    mimic = sum(1 for j in moving if j.mimic is not None)
    lines = [
        f"robot {robot.name!r} ({robot.source}): {len(robot.links)} links, "
        f"{len(robot.joints)} joints "
        f"({len(moving)} moving, {mimic} mimic), DOF {robot.dof}",
        "tree:",
        f"  {robot.root}",
    ]
    stack = [(j, 2) for j in reversed(robot.child_joints(robot.root))]
    while stack:
        j, depth = stack.pop()
        # indentation stops growing at MAX_INDENT levels (the depth is then written out), so
        # that the text of a deep chain stays linear in its length
        pad = "  " * depth if depth <= MAX_INDENT else "  " * MAX_INDENT + f"(depth {depth - 1}) "
        lines.append(f"{pad}-[{j.name}: {_joint_text(j)}]-> {j.child}")
        stack.extend((c, depth + 1) for c in reversed(robot.child_joints(j.child)))
    lines.append(f"leaves: {', '.join(robot.leaves)}")
    lines.append("candidate chains (base -> tip: moving joints):")
    chains = robot.chains()
    for base, tip, n in chains[:MAX_CHAINS]:
        refused = [j.name for j in robot.path(base, tip) if j.type in ("floating", "planar")]
        note = f"  (not serial: {', '.join(refused)})" if refused else ""
        lines.append(f"  {base} -> {tip}: {n}{note}")
    if len(chains) > MAX_CHAINS:
        lines.append(f"  ... and {len(chains) - MAX_CHAINS} more (one per leaf)")
    return "\n".join(lines)
