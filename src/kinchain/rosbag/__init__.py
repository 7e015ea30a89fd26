"""Calibration measurements straight from ROS bags (docs/rosbag.md).

`read_bag` streams a bag (rosbag2 with SQLite3 or MCAP storage, or ROS 1; read with the pure
Python `rosbags` library, ``pip install 'kinchain[ros]'``, imported only when a bag is opened),
finds the static postures in the joint states (`kinchain.rosbag.postures`), averages the
measured points or pose over each and returns the table in kinchain's CSV layout
(`BagTable`, whose `BagTable.to_csv` the calibration readers read) with a `PostureReport`.
`robot_description` gives the URDF text a bag carries on ``/robot_description``.
"""

from kinchain.rosbag.postures import PostureOptions
from kinchain.rosbag.reader import TopicSpec, bag_kind, is_bag, read_bag, robot_description
from kinchain.rosbag.table import BagTable, DroppedPosture, Posture, PostureReport

__all__ = [
    "BagTable",
    "DroppedPosture",
    "Posture",
    "PostureOptions",
    "PostureReport",
    "TopicSpec",
    "bag_kind",
    "is_bag",
    "read_bag",
    "robot_description",
]
