"""``kinchain info ROBOT``: joints, DOF, kinematic classification and redundancy report."""

from __future__ import annotations

import argparse
import json
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from kinchain.cli._common import (
    add_robot_argument,
    geom_tolerance,
    is_mjcf,
    is_urdf,
    load_robot,
    parse_robot_urdf,
)
from kinchain.kinematics.analysis import GEOM_TOL, Classification, RedundancyReport, classify, redundancy
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.ik_geometry import closed_form
from kinchain.loader import DESCRIPTION_SUFFIXES

if TYPE_CHECKING:
    from kinchain.urdf.model import UrdfRobot

#: Text output shows vector entries within this of 0 (m, or unit directions) as 0: real URDF
#: files round (π/2 as 1.5708), which leaves ~1e-12 residues; --json keeps every digit.
DISPLAY_TOL = 1e-9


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
    p.add_argument(
        "--geom-tol", type=geom_tolerance, default=GEOM_TOL, metavar="RAD",
        help="tolerance of the geometric tests of the classification and the planarity test: "
        f"angles in rad, distances relative to the robot's size (default {GEOM_TOL:g})",
    )
    p.add_argument(
        "--json", action="store_true",
        help="print everything as one JSON object (full precision, SI units, null for ±inf)",
    )
    p.add_argument(
        "--tree", action="store_true",
        help="URDF/MJCF: print the file's whole tree and candidate chains after the chain (with "
        "--base/--tip only a summary line is printed; without them, and with several tips, the "
        "tree is always printed)",
    )
    p.set_defaults(func=run)


def _fmt_vec(v: np.ndarray) -> str:
    v = np.where(np.abs(np.asarray(v, dtype=float)) < DISPLAY_TOL, 0.0, v)
    return "(" + ", ".join(f"{x:.4g}" for x in v + 0.0) + ")"


def joints_table(chain: Chain, units: tuple[str, str] | None = None) -> str:
    """The joints of a chain: name, type, axis and a point on it (in {s}, q = 0), limits (also
    in the file's `units` where those are not m and rad)."""
    from kinchain._validation import ANGLE_UNITS, LENGTH_UNITS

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
            own = None if units is None else (units[1] if t == "revolute" else units[0])
            if own is not None and own not in ("m", "rad"):
                f = ANGLE_UNITS[own] if t == "revolute" else LENGTH_UNITS[own]
                lim += f" = [{chain.limits[i, 0] / f:.4g}, {chain.limits[i, 1] / f:.4g}] {own}"
        if chain.coupling is not None and name not in chain.coordinate_names:
            lim += " (mimic)"
        rows.append([str(i + 1), name, t, axis, point, lim])
    widths = [max([len(h), *(len(r[c]) for r in rows)]) for c, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), *(fmt.format(*r) for r in rows)])


def _load(args: argparse.Namespace) -> tuple[Chain | None, str | None, UrdfRobot | None]:
    """The chain that ROBOT/--base/--tip select and, for a URDF, the text of its whole tree
    (links, joints, types, axes, limits, candidate chains) and the parsed model (for MJCF the
    links and joints kinchain made of its bodies); the file is parsed once."""
    if not is_urdf(args) and not is_mjcf(args):
        return load_robot(args), None, None
    from kinchain.urdf import describe_tree

    if is_mjcf(args):  # the MJCF body tree, as the links and joints kinchain made of it
        from kinchain.mjcf import parse_mjcf

        mjcf = parse_mjcf(args.robot)
        tree = describe_tree(mjcf.robot)
        if args.tip is None and len(mjcf.robot.leaves) > 1:
            return None, tree, mjcf.robot
        return mjcf.chain(args.base, args.tip), tree, mjcf.robot
    model = parse_robot_urdf(args)
    tree = describe_tree(model)
    if args.tip is None and len(model.leaves) > 1:
        return None, tree, model
    return model.chain(args.base, args.tip), tree, model


def _file_units(args: argparse.Namespace) -> tuple[str, str] | None:
    """The units a description file states (None for built-in robots and URDF, which are SI)."""
    if not str(args.robot).lower().endswith(DESCRIPTION_SUFFIXES):
        return None
    from kinchain.description import read_units

    return read_units(args.robot)


def _units_line(units: tuple[str, str] | None) -> str:
    if units is None or units == ("m", "rad"):
        return "units: m, rad"
    return f"units: the file states {units[0]}, {units[1]}; converted on reading, shown in m, rad"


def _kind(args: argparse.Namespace) -> str:
    return "MJCF" if is_mjcf(args) else "URDF"


def run(args: argparse.Namespace) -> int:
    units = _file_units(args)
    chain, tree, model = _load(args)
    if chain is None:  # a tree with several tips and no --tip: show the tree, ask for a tip
        if args.json:
            print(json.dumps({"robot": model.name if model else None, "chain": None,
                              "message": "several tips: choose one with --tip for the chain analysis",
                              "tree": _tree_dict(model, tree)}, indent=2, ensure_ascii=False))
            return 0
        print(f"{_kind(args)} tree:\n{tree}\n\nseveral tips: choose one with --tip for the chain analysis")
        return 0
    rep = redundancy(chain, args.task, samples=args.samples, seed=args.seed, tol=args.geom_tol)
    cls = classify(chain, tol=args.geom_tol)
    if args.json:
        print(json.dumps(info_dict(chain, cls, rep, units, _tree_dict(model, tree)), indent=2,
                         ensure_ascii=False))
        return 0
    kinds = "".join("R" if t == "revolute" else "P" for t in chain.joint_types)
    out = [
        f"robot: {chain.name} ({kinds}), {chain.dof} DOF"
        + (f" ({chain.n_joints} joints, mimic couplings)" if chain.coupling is not None else ""),
        _units_line(units),
    ]
    out += [
        "",
        "joints (at q = 0):",
        joints_table(chain, units),
        "",
        "classification:",
        cls.summary(),
        closed_form(chain).summary(),
        "",
        "redundancy:",
        rep.summary(),
    ]
    if tree and model is not None:
        # the chain asked for comes first; the file's tree (78 links and 26 chains for TIAGo)
        # only in full when asked for (--tree) or when no chain was chosen
        if args.tree or (args.base is None and args.tip is None):
            out += ["", f"{_kind(args)} tree:", tree]
        else:
            n = len(model.chains())
            out += ["", f"{_kind(args)} tree: {tree.splitlines()[0]}; {n} candidate chain{'s' * (n != 1)}, "
                    f"this one {chain.frame_names[0]} -> {chain.frame_names[-1]} (--tree prints them all)"]
    print("\n".join(out))
    return 0


# ------------------------------------------------------------------------------ JSON
def _num(x: Any) -> float | None:
    """A float for JSON: None for ±inf and nan (JSON has neither)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _vec(v: Any) -> list[float | None] | None:
    return None if v is None else [_num(x) for x in np.asarray(v, dtype=float).ravel()]


def joints_list(chain: Chain) -> list[dict[str, Any]]:
    """The rows of `joints_table` as data: axis and point in {s} at q = 0 (m), limits in rad
    (revolute) or m (prismatic), null where unbounded."""
    rows = []
    for i, (name, t) in enumerate(zip(chain.joint_names, chain.joint_types, strict=True)):
        w, v = chain.screws[i, :3], chain.screws[i, 3:]
        lim = None
        if chain.limits is not None and np.any(np.isfinite(chain.limits[i])):
            lim = _vec(chain.limits[i])
        rows.append({
            "index": i + 1,
            "name": name,
            "type": t,
            "axis": _vec(w if t == "revolute" else v),
            "point": _vec(np.cross(w, v)) if t == "revolute" else None,
            "limits": lim,
            "limits_unit": "rad" if t == "revolute" else "m",
            "mimic": chain.coupling is not None and name not in chain.coordinate_names,
        })
    return rows


def _classification_dict(cls: Classification) -> dict[str, Any]:
    return {
        "arm_type": cls.arm_type,
        "joint_types": cls.joint_types,
        "joints": list(cls.joints),
        "reason": cls.reason,
        "summary": cls.summary().splitlines()[0],
        "spherical_wrist": cls.spherical_wrist,
        "wrist_center": _vec(cls.wrist_center),
        "wrist_reason": cls.wrist_reason,
        "tol": cls.tol,
    }


def _closed_form_dict(chain: Chain) -> dict[str, Any]:
    """Which closed-form IK applies (`kinchain.kinematics.ik_geometry.closed_form`)."""
    cf = closed_form(chain)
    return {"class": cf.kind, "case": cf.arm or None, "reason": cf.reason, "deviation": _num(cf.deviation),
            "exact": cf.exact, "generic_solutions": cf.solutions, "per_arm_angle": cf.kind == "S-R-S",
            "free_parameters": list(cf.free_names), "core_joints": [j + 1 for j in cf.core],
            "summary": cf.summary()}


def _redundancy_dict(rep: RedundancyReport) -> dict[str, Any]:
    return {
        "n": rep.n,
        "m": rep.m,
        "r": rep.r,
        "joint_space_dimension": rep.n,
        "operational_space_dimension": rep.m,
        "task_dimension": rep.r,
        "task": list(rep.task),
        "planar": rep.planar,
        "plane_normal": _vec(rep.plane_normal),
        "status": rep.status,
        "intrinsically_redundant": rep.intrinsically_redundant,
        "kinematically_redundant": rep.kinematically_redundant,
        "deficient": rep.deficient,
        "degree_of_redundancy": rep.degree_of_redundancy,
        "jacobian_rank": rep.jacobian_rank,
        "task_rank": rep.task_rank,
        "rank_deficient": rep.rank_deficient,
        "samples": rep.samples,
        "singular_count": rep.singular_count,
        "home_singular": rep.home_singular,
        "singular_examples": [_vec(q) for q in rep.singular_examples],
        "min_singular_value": _num(rep.min_singular_value),
    }


def _tree_dict(model: UrdfRobot | None, text: str | None) -> dict[str, Any] | None:
    """The URDF tree as data (links, joints with parent, child, axis and limits, leaves,
    candidate chains), with its text as ``text``; None for a robot that is not a URDF."""
    if model is None:
        return None
    joints = []
    for j in model.joints:
        joints.append({
            "name": j.name,
            "type": j.type,
            "parent": j.parent,
            "child": j.child,
            "axis": _vec(j.axis) if j.is_moving or j.type == "planar" else None,
            "limits": _vec(j.limits) if j.type in ("revolute", "prismatic") else None,
            "mimic": None if j.mimic is None else {
                "joint": j.mimic.joint, "multiplier": j.mimic.multiplier, "offset": j.mimic.offset},
        })
    return {
        "name": model.name,
        "root": model.root,
        "links": [lk.name for lk in model.links],
        "joints": joints,
        "leaves": list(model.leaves),
        "chains": [{"base": b, "tip": t, "moving_joints": n} for b, t, n in model.chains()],
        "dof": model.dof,
        "text": text,
    }


def info_dict(chain: Chain, cls: Classification, rep: RedundancyReport,
              units: tuple[str, str] | None = None, tree: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything `kinchain info` prints, as plain data (SI units, full precision)."""
    kinds = "".join("R" if t == "revolute" else "P" for t in chain.joint_types)
    file_units = None if units is None else {"length": units[0], "angle": units[1]}
    return {
        "robot": chain.name,
        "joint_types": kinds,
        "dof": chain.dof,
        "n_joints": chain.n_joints,
        "mimic": chain.coupling is not None,
        "units": {"length": "m", "angle": "rad", "file": file_units},
        "joints": joints_list(chain),
        "classification": _classification_dict(cls),
        "closed_form_ik": _closed_form_dict(chain),
        "redundancy": _redundancy_dict(rep),
        "tree": tree,
    }
