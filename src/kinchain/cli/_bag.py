"""ROS bags as measurement files: the options of ``kinchain measurements`` and ``kinchain
calibrate``, the posture report, and the bag-to-table step of calibrate (docs/rosbag.md)."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from kinchain._validation import KinchainError
from kinchain.cli._common import positive_float

#: ROBOT given as this: the URDF the bag carries on --robot-description.
ROBOT_FROM_BAG = "-"
DEFAULT_JOINTS = "/joint_states"
DEFAULT_DESCRIPTION = "/robot_description"


def _nonneg_float(text: str) -> float:
    import math

    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(x) and x >= 0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return x


def _offset(text: str) -> float | str:
    return "auto" if text.strip() == "auto" else _finite(text)


def _finite(text: str) -> float:
    import math

    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return x


def add_bag_options(p: argparse.ArgumentParser, *, sigma_default: str = "none") -> None:
    """The topics and the posture rules (docs/rosbag.md); defaults None so that calibrate can
    tell a bag option given with a table. `sigma_default`: what --row-sigma means unset."""
    g = p.add_argument_group("reading a ROS bag (rosbag2 folder, .mcap, .db3 or ROS 1 .bag; docs/rosbag.md)")
    g.add_argument("--joints", metavar="TOPIC", help=f"sensor_msgs/JointState topic (default {DEFAULT_JOINTS})")
    g.add_argument(
        "--points", action="append", metavar="TOPIC[:FRAME]",
        help="a measured point: geometry_msgs/PointStamped, PoseStamped (its position), TransformStamped or "
        "tf2_msgs/TFMessage (FRAME: the child frame, e.g. /tf:marker1); repeat for several markers "
        "(columns x1,y1,z1,x2,...)",
    )
    g.add_argument("--pose", metavar="TOPIC[:FRAME]",
                   help="a measured pose instead (PoseStamped, TransformStamped, TFMessage): columns x,y,z,qw..qz")
    g.add_argument("--robot-description", metavar="TOPIC",
                   help=f"std_msgs/String topic of the URDF, read when ROBOT is '{ROBOT_FROM_BAG}' "
                   f"(default {DEFAULT_DESCRIPTION})")
    g.add_argument("--still-velocity", type=positive_float, metavar="V",
                   help="every joint slower than this (rad/s, m/s) counts as still (default 0.01)")
    g.add_argument("--min-still", type=_nonneg_float, metavar="S",
                   help="shortest still interval kept as a posture (s, default 1)")
    g.add_argument("--settle", type=_nonneg_float, metavar="S",
                   help="time after the robot stops before averaging (s, default 0.5)")
    g.add_argument("--max-offset", type=_nonneg_float, metavar="S",
                   help="largest clock offset between joint and measurement streams tolerated (s, default 0.1)")
    g.add_argument("--time-offset", type=_offset, metavar="S|auto",
                   help="offset added to the measurement stamps to bring them to the joints' clock (s); default "
                   "auto: estimated from where the first measured point and the joints stand still")
    g.add_argument("--max-std", type=positive_float, metavar="M",
                   help="a posture whose measurement spread exceeds this is dropped as moving (m, default 0.005)")
    g.add_argument("--row-sigma", choices=("std", "none"),
                   help="the σ columns of the table: 'std', each posture's measurement spread (sigma_pos, "
                   "sigma_pos1..K); 'none', no σ columns, the noise then comes from --sigma-pos or the fit's "
                   f"residual as for a table without them (default {sigma_default}; docs/rosbag.md says why)")
    p.set_defaults(row_sigma_default=sigma_default)
    g.add_argument("--stamps", choices=("header", "bag"),
                   help="message time: the header stamp (default; the record time where it is zero) or the record time")


_OPTION_FIELDS = {
    "still_velocity": "still_velocity", "min_still": "min_duration", "settle": "settle",
    "max_offset": "max_offset", "time_offset": "time_offset", "max_std": "max_std",
}
_BAG_FLAGS = ("joints", "points", "pose", "robot_description", "stamps", "row_sigma", *_OPTION_FIELDS)


def table_from_args(args: argparse.Namespace, path: str, joint_names: Any = None) -> Any:
    """`kinchain.rosbag.read_bag` with the options of `add_bag_options`."""
    from kinchain.rosbag import PostureOptions, read_bag

    if not args.points and not args.pose:
        raise KinchainError(
            f"{path}: a ROS bag needs the measurement topic(s): --points TOPIC (repeatable) or --pose TOPIC"
        )
    given = {f: getattr(args, a) for a, f in _OPTION_FIELDS.items() if getattr(args, a) not in (None, "auto")}
    opts = PostureOptions(**given)
    table = read_bag(
        path, joints=args.joints or DEFAULT_JOINTS, points=args.points or (), pose=args.pose,
        joint_names=joint_names, options=opts, stamps=args.stamps or "header",
    )
    return table if (args.row_sigma or args.row_sigma_default) == "std" else table.without_sigma()


def report_text(report: Any) -> str:
    """The posture report as the commands print it."""
    kept, dropped = report.postures, report.dropped
    lines = [
        f"bag {report.bag} ({report.storage}): {report.n_joint_messages} joint states on {report.joints_topic}, "
        + ", ".join(f"{n} samples on {t}"
                    for t, n in zip(report.measurement_topics, report.n_measurement_samples, strict=True)),
        f"joints: {', '.join(report.joint_names)}",
        f"clock offset: {report.time_offset:+.4f} s added to the measurement stamps ("
        + ("given" if report.offset_postures is None else
           f"estimated from {report.offset_postures} postures" if report.offset_postures else
           "no posture seen in both streams to estimate it from: 0") + ")",
        f"postures found: {len(kept)}" + (
            f" (held {min(p.duration for p in kept):.2f} to {max(p.duration for p in kept):.2f} s)" if kept else ""),
    ]
    for k, p in enumerate(kept, 1):
        miss = [t for t, n in zip(report.measurement_topics, p.n_samples, strict=True) if n < 2]
        spread = ", ".join(f"{s * 1e3:.3f}" for s, n in zip(p.std, p.n_samples, strict=True) if n >= 2)
        lines.append(
            f"  {k:3d}: t {p.t_start:9.3f} to {p.t_end:9.3f} s ({p.duration:.2f} s), "
            f"averaged {p.n_joint_samples} joint "
            f"and {'/'.join(str(n) for n in p.n_samples)} measurement samples, spread {spread} mm"
            + (f"; not seen: {', '.join(miss)}" if miss else "")
        )
    counts = report.dropped_counts()
    lines.append("dropped: " + (", ".join(f"{n} {r}" for r, n in counts.items()) if counts else "none"))
    for d in dropped:
        if d.reason != "too short" or d.duration >= 0.1:  # the brief stops inside moves: counted only
            lines.append(f"  t {d.t_start:9.3f} to {d.t_end:9.3f} s ({d.duration:.2f} s): {d.reason}: {d.detail}")
    if report.skipped:
        lines.append("samples not used: " + ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in report.skipped.items()))
    return "\n".join(lines) + "\n"


def source_name(args: argparse.Namespace) -> str:
    """What the report names as the measurements: the bag, where the table came from one."""
    return str(getattr(args, "bag_source", None) or args.measurements)


def given_bag_options(args: argparse.Namespace) -> list[str]:
    return [f"--{a.replace('_', '-')}" for a in _BAG_FLAGS if getattr(args, a, None) not in (None, [], ())]


def run_with_bag(args: argparse.Namespace, run: Callable[[argparse.Namespace], int]) -> int:
    """calibrate's step for a bag: when the measurements are a ROS bag, its table is written to
    a temporary CSV file (named after the bag) that `run` then reads as any table; ROBOT
    ``-`` takes the URDF from the bag. A table with bag options is refused."""
    from kinchain.rosbag import is_bag

    if not is_bag(args.measurements):
        given = given_bag_options(args)
        if given or args.robot == ROBOT_FROM_BAG:
            what = ", ".join(given) if given else f"ROBOT '{ROBOT_FROM_BAG}'"
            raise KinchainError(f"{what} needs a ROS bag; {args.measurements} is not one")
        return run(args)
    from kinchain.cli._common import check_outputs

    bag = args.measurements
    # outputs checked against the bag itself (the table run reads is a temporary file)
    check_outputs({"-o": args.output, "--plot": args.plot, "--json": args.json, "--report": args.report},
                  [args.robot, bag], args.force)
    with _bag_inputs(args, bag) as (robot, table_path):
        args.robot, args.measurements, args.bag_source = robot, table_path, bag
        return run(args)


@contextlib.contextmanager
def _bag_inputs(args: argparse.Namespace, bag: str) -> Iterator[tuple[str, str]]:
    check_description_topic(args)
    with tempfile.TemporaryDirectory(prefix="kinchain-bag-") as tmp:
        robot = args.robot
        if robot == ROBOT_FROM_BAG:
            from kinchain.rosbag import robot_description

            text = robot_description(bag, args.robot_description or DEFAULT_DESCRIPTION)
            robot = os.path.join(tmp, "robot_description.urdf")
            Path(robot).write_text(text, encoding="utf-8")
        names = robot_joint_names(args, robot)
        table = table_from_args(args, bag, names)
        # on stderr, -q or not (it is what was read, not progress): stdout stays the report's
        sys.stderr.write("".join(f"kinchain: {line}\n" for line in report_text(table.report).splitlines()))
        name = Path(bag.rstrip("/\\")).name or "bag"
        path = os.path.join(tmp, f"{name}.csv")
        Path(path).write_text(table.to_csv(), encoding="utf-8")
        yield robot, path


def check_description_topic(args: argparse.Namespace) -> None:
    if args.robot_description and args.robot != ROBOT_FROM_BAG:
        raise KinchainError(f"--robot-description is read for ROBOT '{ROBOT_FROM_BAG}' only; the robot is {args.robot}")


def robot_joint_names(args: argparse.Namespace, robot: str) -> list[str]:
    from kinchain.cli._common import load_robot_model

    saved = args.robot
    args.robot = robot
    try:
        return list(load_robot_model(args).joint_names)
    finally:
        args.robot = saved
