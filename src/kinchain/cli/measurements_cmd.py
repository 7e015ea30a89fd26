"""``kinchain measurements BAG --points TOPIC -o table.csv``: the static postures of a ROS bag
as a measurement table (docs/rosbag.md)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from kinchain._validation import KinchainError
from kinchain.cli import _bag
from kinchain.cli._common import check_outputs, write_output


def register(sub: Any) -> None:
    p = sub.add_parser(
        "measurements",
        help="the static postures of a ROS bag as a measurement table (CSV)",
        description="Find the static postures in BAG (a rosbag2 folder with SQLite3 or MCAP storage, an .mcap "
        "or .db3 file, or a ROS 1 bag) from its joint states, average the measured points or pose over each and "
        "write the table that `kinchain calibrate` reads. Prints the postures found and those dropped, with the "
        "reason. `kinchain calibrate ROBOT BAG ...` does the same on the way.",
    )
    p.add_argument("bag", metavar="BAG", help="the ROS bag")
    p.add_argument("-o", "--output", default="-", help="the table (CSV; default '-': standard output, "
                   "the report then goes to standard error)")
    p.add_argument("--robot", metavar="ROBOT",
                   help="the robot (as for calibrate; '-': the URDF on --robot-description): its joints, in its "
                   "order, are the joint columns, and only they decide stillness (default: every joint of the "
                   "joint states, in their order)")
    p.add_argument("--base", help="base link of the chain of --robot")
    p.add_argument("--tip", help="tip link of the chain of --robot")
    p.add_argument("--joint-names", metavar="NAMES", help="the joint columns, comma separated (instead of --robot)")
    p.add_argument("--allow-xacro", action="store_true", help="expand a .xacro --robot (files you trust only)")
    _bag.add_bag_options(p, sigma_default="std")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinchain.rosbag import robot_description

    check_outputs({"-o": args.output}, [args.bag, args.robot if args.robot != _bag.ROBOT_FROM_BAG else None])
    if args.robot and args.joint_names:
        raise KinchainError("give --robot or --joint-names, not both")
    _bag.check_description_topic(args)
    if (args.base or args.tip) and not args.robot:
        raise KinchainError("--base/--tip need --robot")
    names: Any = None
    if args.joint_names:
        names = [n.strip() for n in args.joint_names.split(",") if n.strip()]
    elif args.robot:
        import os
        import tempfile
        from pathlib import Path

        args.param, args.xacro_arg = [], []
        with tempfile.TemporaryDirectory(prefix="kinchain-bag-") as tmp:
            robot = args.robot
            if robot == _bag.ROBOT_FROM_BAG:
                robot = os.path.join(tmp, "robot_description.urdf")
                Path(robot).write_text(
                    robot_description(args.bag, args.robot_description or _bag.DEFAULT_DESCRIPTION), encoding="utf-8"
                )
            names = _bag.robot_joint_names(args, robot)
    table = _bag.table_from_args(args, args.bag, names)
    report = _bag.report_text(table.report)
    to_stdout = args.output == "-"
    write_output(args.output, table.to_csv())
    (sys.stderr if to_stdout else sys.stdout).write(report)
    if not to_stdout:
        print(f"wrote {args.output} ({len(table.rows)} rows)", file=sys.stderr)
    return 0
