"""``kinchain info ROBOT``: joints, DOF, kinematic classification and redundancy report."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from kinchain.cli._common import add_robot_argument, is_urdf, load_robot, parse_robot_urdf
from kinchain.kinematics.analysis import classify, redundancy
from kinchain.kinematics.chain import Chain


def register(sub: Any) -> None:
    p = sub.add_parser(
        "info",
        help="joints, DOF, arm type, spherical wrist and redundancy of a robot",
        description="Describe ROBOT: its joints (axes in {s} at q = 0, limits), its DOF, its "
        "kinematic type and wrist, and its redundancy for a task. Task components: x, y, z "
        "(velocity of the tool point in {s}), wx, wy, wz or roll, pitch, yaw (angular velocity "
        "about the axes of {s}), phi (in-plane rotation of a planar arm), groups xyz, "
        "orientation, pose; e.g. --task xy,yaw. Default: the whole operational space.",
    )
    add_robot_argument(p)
    p.add_argument(
        "--task",
        help="task components, e.g. xyz, xy,yaw or pose (default: all of the operational space)",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=200,
        help="random configurations for the Jacobian ranks (default 200)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled configurations")
    p.set_defaults(func=run)


def _fmt_vec(v: np.ndarray) -> str:
    v = np.where(np.abs(np.asarray(v, dtype=float)) < 1e-12, 0.0, v)
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def joints_table(chain: Chain) -> str:
    """The joints of a chain: name, type, axis and a point on it (in {s}, q = 0), limits."""
    head = ["#", "name", "type", "axis in {s}", "point on axis [m]", "limits"]
    rows = []
    points = np.cross(chain.screws[:, :3], chain.screws[:, 3:])  # all at once: long chains
    for i, (name, t) in enumerate(zip(chain.joint_names, chain.joint_types, strict=True)):
        w, v = chain.screws[i, :3], chain.screws[i, 3:]
        if t == "revolute":
            axis, point = _fmt_vec(w), _fmt_vec(points[i])
            unit = "rad"
        else:
            axis, point = _fmt_vec(v), "-"
            unit = "m"
        if chain.limits is None or not np.any(np.isfinite(chain.limits[i])):
            lim = "none"
        else:
            lim = f"[{chain.limits[i, 0]:.4g}, {chain.limits[i, 1]:.4g}] {unit}"
        if chain.coupling is not None and name not in chain.coordinate_names:
            lim += " (mimic)"
        rows.append([str(i + 1), name, t, axis, point, lim])
    widths = [max([len(h), *(len(r[c]) for r in rows)]) for c, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), *(fmt.format(*r) for r in rows)])


def _load(args: argparse.Namespace) -> tuple[Chain | None, str | None]:
    """The chain that ROBOT/--base/--tip select and, for a URDF, the text of its whole tree
    (links, joints, types, axes, limits, candidate chains); the file is parsed once."""
    if not is_urdf(args):
        return load_robot(args), None
    from kinchain.urdf import describe_tree

    model = parse_robot_urdf(args)
    tree = describe_tree(model)
    if args.tip is None and len(model.leaves) > 1:
        return None, tree
    return model.chain(args.base, args.tip), tree


def run(args: argparse.Namespace) -> int:
    chain, tree = _load(args)
    if chain is None:  # a tree with several tips and no --tip: show the tree, ask for a tip
        print(f"URDF tree:\n{tree}\n\nseveral tips: choose one with --tip for the chain analysis")
        return 0
    rep = redundancy(chain, args.task, samples=args.samples, seed=args.seed)
    cls = classify(chain)
    kinds = "".join("R" if t == "revolute" else "P" for t in chain.joint_types)
    out = [
        f"robot: {chain.name} ({kinds}), {chain.dof} DOF"
        + (f" ({chain.n_joints} joints, mimic couplings)" if chain.coupling is not None else "")
    ]
    if tree:
        out += ["", "URDF tree:", tree]
    out += [
        "",
        "joints (at q = 0):",
        joints_table(chain),
        "",
        "classification:",
        cls.summary(),
        "",
        "redundancy:",
        rep.summary(),
    ]
    print("\n".join(out))
    return 0
