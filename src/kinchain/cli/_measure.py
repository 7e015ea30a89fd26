"""Options shared by the commands that read measurement tables (calibrate, evaluate,
accuracy): the column map and the units, applied on reading."""

from __future__ import annotations

import argparse
from typing import Any

from kinchain._validation import ANGLE_UNITS, LENGTH_UNITS, KinchainError
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.observations import Observations
from kinchain.calibration.tables import read_table


def add_measurement_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("reading the measurement table")
    g.add_argument(
        "--columns",
        metavar="MAP",
        help="which column holds which quantity, e.g. 'x=x1,y=y1,z=z1,sigma_pos=marker_std_mm:mm' "
        "(ROLE=COLUMN[:UNIT]; roles: x y z qw qx qy qz R11..R33 sigma_pos sigma_rot pose_id, "
        "markers x1 y1 z1 .. sigma_pos1 .., type pair distance plane group, "
        "or a joint name / q1..qn); other columns are listed and ignored",
    )
    g.add_argument(
        "--length-unit",
        choices=tuple(LENGTH_UNITS),
        default="m",
        help="unit of the measured positions, markers, distances and sigma_pos in the file (default m)",
    )
    g.add_argument(
        "--joint-length-unit",
        choices=tuple(LENGTH_UNITS),
        default="m",
        help="unit of prismatic joint values in the file (default m, as ROS joint states are)",
    )
    g.add_argument(
        "--angle-unit",
        choices=tuple(ANGLE_UNITS),
        default="rad",
        help="unit of revolute joint values and sigma_rot in the file (default rad)",
    )


def read_table_file(args: argparse.Namespace, path: str, robot: Any, **options: Any) -> Measurements | Observations:
    """The table of `path` (poses or observations, `kinchain.calibration.read_table`), read
    with the options of `add_measurement_options` (and `options` for observation rows)."""
    return read_table(
        path,
        robot,
        columns=args.columns,
        length_unit=args.length_unit,
        angle_unit=args.angle_unit,
        joint_length_unit=args.joint_length_unit,
        **options,
    )


def read_measurement_file(args: argparse.Namespace, path: str, robot: Any) -> Measurements:
    """The poses of `path` (a command that reads pose tables only), with the options of
    `add_measurement_options`; an observation table is refused with the reason."""
    data = read_table_file(args, path, robot)
    if not isinstance(data, Measurements):
        raise KinchainError(
            f"{path}: an observation table ({', '.join(data.kinds)}); this command reads tables of poses "
            "(one tool pose or point per row)"
        )
    return data


def frames_of_markers(data: Measurements | Observations) -> Measurements:
    """--frame-from-points: full poses fitted to the markers of a table of marker rows only
    (`kinchain.calibration.frames_from_points`), as calibrate and evaluate read it."""
    from kinchain.calibration.observations import frames_from_points

    if not isinstance(data, Observations) or data.points is None or data.kinds != ["points"]:
        raise KinchainError("--frame-from-points needs a table of marker rows only (x1, y1, z1, x2, ...)")
    return frames_from_points(data.points)
