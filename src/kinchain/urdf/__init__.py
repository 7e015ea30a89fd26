"""URDF (and xacro) robots: parse safely, pick any chain of the tree, export, check.

>>> import kinchain.urdf as ku
>>> robot = ku.parse_urdf('<robot name="r"><link name="a"/><link name="b"/>'
...     '<joint name="j" type="prismatic"><parent link="a"/><child link="b"/>'
...     '<origin xyz="0 0 1"/><axis xyz="0 0 1"/><limit lower="0" upper="0.5"/></joint></robot>')
>>> chain = robot.chain()
>>> chain.fk([0.25])[:3, 3]
array([0.  , 0.  , 1.25])
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from kinchain.kinematics.chain import Chain
from kinchain.urdf.chain import chain_from_urdf as chain_from_urdf
from kinchain.urdf.chain import default_tip as default_tip
from kinchain.urdf.describe import describe_tree as describe_tree
from kinchain.urdf.export import chain_to_urdf as chain_to_urdf
from kinchain.urdf.export import origin_from_matrix as origin_from_matrix
from kinchain.urdf.export import robot_to_urdf as robot_to_urdf
from kinchain.urdf.export import save_urdf as save_urdf
from kinchain.urdf.export import to_urdf as to_urdf
from kinchain.urdf.model import Collision as Collision
from kinchain.urdf.model import Dynamics as Dynamics
from kinchain.urdf.model import Geometry as Geometry
from kinchain.urdf.model import Inertial as Inertial
from kinchain.urdf.model import Joint as Joint
from kinchain.urdf.model import Limit as Limit
from kinchain.urdf.model import Link as Link
from kinchain.urdf.model import Material as Material
from kinchain.urdf.model import Mimic as Mimic
from kinchain.urdf.model import Origin as Origin
from kinchain.urdf.model import UrdfRobot as UrdfRobot
from kinchain.urdf.model import Visual as Visual
from kinchain.urdf.parse import DEFAULT_MAX_BYTES
from kinchain.urdf.parse import Problem as Problem
from kinchain.urdf.parse import UrdfWarning as UrdfWarning
from kinchain.urdf.parse import XacroWarning as XacroWarning
from kinchain.urdf.parse import check_urdf as check_urdf
from kinchain.urdf.parse import parse_urdf as parse_urdf
from kinchain.urdf.patch import patch_urdf as patch_urdf

__all__ = [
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
    "Problem",
    "UrdfRobot",
    "UrdfWarning",
    "Visual",
    "XacroWarning",
    "chain_from_urdf",
    "chain_to_urdf",
    "check_urdf",
    "default_tip",
    "describe_tree",
    "load_urdf",
    "origin_from_matrix",
    "parse_urdf",
    "patch_urdf",
    "robot_to_urdf",
    "save_urdf",
    "to_urdf",
]


def load_urdf(
    src: str | os.PathLike[str] | bytes,
    base: str | None = None,
    tip: str | None = None,
    *,
    xacro_args: Mapping[str, str] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    allow_xacro: bool = False,
    **unknown: Any,
) -> Chain:
    """The `Chain` from link `base` to link `tip` of a URDF or xacro robot.

    ``parse_urdf(src, xacro_args=..., max_bytes=..., allow_xacro=...).chain(base, tip)``;
    `base` defaults to the root link, `tip` to the single leaf below `base` (several leaves: an
    error lists them). A ``.xacro`` file needs ``allow_xacro=True`` (its expressions are run).
    """
    if unknown:
        from kinchain._validation import KinchainError

        raise KinchainError(
            f"unknown URDF loader options {sorted(unknown)}; "
            "expected base, tip, xacro_args, max_bytes, allow_xacro"
        )
    return parse_urdf(
        src, xacro_args=xacro_args, max_bytes=max_bytes, allow_xacro=allow_xacro
    ).chain(base, tip)
