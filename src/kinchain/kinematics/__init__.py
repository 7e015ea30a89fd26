"""Chains, product-of-exponentials and Denavit-Hartenberg forward kinematics, Jacobians.

Depends on `kinchain.lie` only. `classify`, `redundancy` (from `kinchain.kinematics.analysis`)
and the DH derivation (`kinchain.kinematics.derive`) are imported on first use (PEP 562): FK,
Jacobians and IK do not need them, and compiling them takes a fifth of ``import kinchain``
where no bytecode cache is written."""

import importlib as _importlib
from typing import TYPE_CHECKING
from typing import Any as _Any

from kinchain.kinematics._fast import get_backend as get_backend
from kinchain.kinematics._fast import set_backend as set_backend
from kinchain.kinematics.chain import JOINT_TYPES as JOINT_TYPES
from kinchain.kinematics.chain import Chain as Chain
from kinchain.kinematics.dh import DHRobot as DHRobot
from kinchain.kinematics.dh import dh_link_transforms as dh_link_transforms
from kinchain.kinematics.dh import fk_dh as fk_dh
from kinchain.kinematics.gravity import gravity_torques as gravity_torques
from kinchain.kinematics.hayati import HayatiRobot as HayatiRobot
from kinchain.kinematics.poe import fk_body as fk_body
from kinchain.kinematics.poe import fk_space as fk_space
from kinchain.kinematics.poe import jacobian_body as jacobian_body
from kinchain.kinematics.poe import jacobian_space as jacobian_space

if TYPE_CHECKING:
    from kinchain.kinematics.analysis import classify as classify
    from kinchain.kinematics.analysis import redundancy as redundancy
    from kinchain.kinematics.derive import derive_dh as derive_dh
    from kinchain.kinematics.derive import modified_to_standard as modified_to_standard
    from kinchain.kinematics.derive import standard_to_modified as standard_to_modified

#: Names imported on first access, and their modules.
_LAZY = {
    "classify": "analysis",
    "redundancy": "analysis",
    "derive_dh": "derive",
    "modified_to_standard": "derive",
    "standard_to_modified": "derive",
}


if not TYPE_CHECKING:  # type checkers see the imports above; a module __getattr__ would
    # turn every unresolved ``from kinchain.kinematics import x`` (the C kernels') into Any

    def __getattr__(name: str) -> _Any:
        if name in _LAZY:
            value = getattr(_importlib.import_module(f"kinchain.kinematics.{_LAZY[name]}"), name)
            globals()[name] = value
            return value
        raise AttributeError(f"module 'kinchain.kinematics' has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted({*globals(), *_LAZY})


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
