"""The parsed robot: frozen dataclasses for every link and joint of a URDF file, and
`UrdfRobot`, the whole tree with its conversions (`UrdfRobot.chain`, `UrdfRobot.to_xml`).

The data and the tree queries live in `kinchain.urdf.tree` (shared by the chain builder and the
writer, which this module's methods call, so that the imports run one way); the names are
re-exported here. Conventions (URDF specification, ROS REP 103/120): an `Origin` is the pose of
a child frame in its parent frame, ``T = Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll)``; a joint's
`origin` is the child link frame in the parent link frame at q = 0, its `axis` a unit vector in
the child (joint) frame. Units: m, rad, kg, kg m².
"""

from __future__ import annotations

from kinchain.kinematics.chain import Chain
from kinchain.urdf.chain import chain_from_urdf
from kinchain.urdf.export import robot_to_urdf
from kinchain.urdf.tree import MOVING_TYPES as MOVING_TYPES
from kinchain.urdf.tree import URDF_JOINT_TYPES as URDF_JOINT_TYPES
from kinchain.urdf.tree import Collision as Collision
from kinchain.urdf.tree import Dynamics as Dynamics
from kinchain.urdf.tree import Geometry as Geometry
from kinchain.urdf.tree import Inertial as Inertial
from kinchain.urdf.tree import Joint as Joint
from kinchain.urdf.tree import Limit as Limit
from kinchain.urdf.tree import Link as Link
from kinchain.urdf.tree import Material as Material
from kinchain.urdf.tree import Mimic as Mimic
from kinchain.urdf.tree import Origin as Origin
from kinchain.urdf.tree import UrdfTree
from kinchain.urdf.tree import UrdfWarning as UrdfWarning
from kinchain.urdf.tree import Visual as Visual
from kinchain.urdf.tree import rpy_matrix as rpy_matrix

__all__ = [
    "MOVING_TYPES",
    "URDF_JOINT_TYPES",
    "Collision",
    "Dynamics",
    "Geometry",
    "Inertial",
    "Joint",
    "Limit",
    "Link",
    "Material",
    "Mimic",
    "Origin",
    "UrdfRobot",
    "Visual",
]


class UrdfRobot(UrdfTree):
    """A whole URDF robot: links and joints in file order, and the tree they form.

    Build one with `kinchain.urdf.parse_urdf`; the tree is checked on construction (unique
    names, known links, one parent per link, no cycles, exactly one root). The tree queries
    (roots, leaves, paths) are `kinchain.urdf.tree.UrdfTree`'s.
    """

    def chain(self, base: str | None = None, tip: str | None = None) -> Chain:
        """The serial chain from link `base` (default: the root) to link `tip` (default: the
        single leaf below `base`), expressed in the `base` link frame; see
        `kinchain.urdf.chain_from_urdf`."""
        return chain_from_urdf(self, base, tip)

    def to_xml(self) -> str:
        """The whole robot written back as URDF text (see `kinchain.urdf.robot_to_urdf`)."""
        return robot_to_urdf(self)
