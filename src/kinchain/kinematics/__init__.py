"""Chains, product-of-exponentials and Denavit-Hartenberg forward kinematics, Jacobians.

Depends on `kinchain.lie` only."""

from kinchain.kinematics._fast import get_backend as get_backend
from kinchain.kinematics._fast import set_backend as set_backend
from kinchain.kinematics.analysis import classify as classify
from kinchain.kinematics.analysis import redundancy as redundancy
from kinchain.kinematics.chain import JOINT_TYPES as JOINT_TYPES
from kinchain.kinematics.chain import Chain as Chain
from kinchain.kinematics.derive import derive_dh as derive_dh
from kinchain.kinematics.derive import modified_to_standard as modified_to_standard
from kinchain.kinematics.derive import standard_to_modified as standard_to_modified
from kinchain.kinematics.dh import DHRobot as DHRobot
from kinchain.kinematics.dh import dh_link_transforms as dh_link_transforms
from kinchain.kinematics.dh import fk_dh as fk_dh
from kinchain.kinematics.gravity import gravity_torques as gravity_torques
from kinchain.kinematics.hayati import HayatiRobot as HayatiRobot
from kinchain.kinematics.poe import fk_body as fk_body
from kinchain.kinematics.poe import fk_space as fk_space
from kinchain.kinematics.poe import jacobian_body as jacobian_body
from kinchain.kinematics.poe import jacobian_space as jacobian_space

__all__ = [
    "JOINT_TYPES",
    "Chain",
    "DHRobot",
    "HayatiRobot",
    "classify",
    "derive_dh",
    "dh_link_transforms",
    "fk_body",
    "fk_dh",
    "fk_space",
    "get_backend",
    "gravity_torques",
    "jacobian_body",
    "jacobian_space",
    "modified_to_standard",
    "redundancy",
    "set_backend",
    "standard_to_modified",
]
