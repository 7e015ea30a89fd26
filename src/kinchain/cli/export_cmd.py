"""``kinchain export ROBOT -o robot.urdf``: write any robot (built-in, DH, PoE, URDF) as URDF."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from kinchain._validation import KinchainError
from kinchain.cli._common import (
    add_robot_argument,
    check_outputs,
    is_mjcf,
    is_urdf,
    load_robot,
    parse_robot_urdf,
    write_output,
)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "export",
        help="write a robot (or the chain --base/--tip pick) as a URDF file",
        description="Write ROBOT as URDF: the serial chain (default), whose forward kinematics "
        "equals kinchain's, or with --tree the whole URDF/xacro tree (e.g. to expand a xacro "
        "file) or MJCF body tree (MJCF -> URDF). The file is written completely or not at all.",
    )
    add_robot_argument(p)
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FILE",
        help="output URDF file ('-' for standard output)",
    )
    p.add_argument("--name", help="robot name in the URDF (default: the robot's name)")
    p.add_argument(
        "--tree",
        action="store_true",
        help="write the whole tree of a URDF/xacro or MJCF ROBOT instead of one chain",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinchain import urdf

    check_outputs({"-o": args.output}, [args.robot])
    if args.tree:
        if not is_urdf(args) and not is_mjcf(args):
            raise KinchainError("--tree is for URDF/xacro and MJCF robots")
        if args.base is not None or args.tip is not None:
            raise KinchainError("--tree writes the whole tree; leave out --base/--tip")
        if is_mjcf(args):  # MJCF -> URDF: the body tree as kinchain reads it
            from kinchain.mjcf import parse_mjcf

            mjcf = parse_mjcf(args.robot)
            mjcf.to_urdf()  # refuses ball joints
            robot = mjcf.robot
        else:
            robot = parse_robot_urdf(args)
        if args.name:
            from dataclasses import replace

            robot = replace(robot, name=args.name)
        text = urdf.robot_to_urdf(robot)
    else:
        text = urdf.chain_to_urdf(load_robot(args), name=args.name)
    if write_output(args.output, text):
        print(f"wrote {args.output}", file=sys.stderr)
    return 0
