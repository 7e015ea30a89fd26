"""kinchain: forward kinematics and calibration of serial robot manipulators.

Conventions (everywhere in kinchain): SI units and radians; ``T_ab`` is the pose of frame b in
frame a (``p_a = T_ab @ p_b``, ``T_ac = T_ab @ T_bc``); twists and screw axes are ``[ω; v]``;
a chain's screws are an ``(n, 6)`` array; quaternions are ``(w, x, y, z)`` unless a name says
``xyzw``; arrays carry any leading batch dimensions.

Subpackages: `kinchain.kinematics`, `kinchain.lie` (with `kinchain.so3`, `kinchain.se3` and
`kinchain.coords` as short names: ``import kinchain.coords`` works), `kinchain.loader`, and,
imported on first use so that ``import kinchain`` stays fast (PEP 562), `kinchain.robots` (the
built-in tables; ``kinchain.load("ur5")`` loads it), `kinchain.description`
(``kinchain.load_description`` and ``save_description`` work after a plain ``import kinchain``),
`kinchain.calibration`, `kinchain.deploy`, `kinchain.mjcf`, `kinchain.urdf`, `kinchain.plot`
and `kinchain.cli` (``kinchain.mjcf.parse_mjcf`` works after a plain ``import kinchain``).
"""

import importlib as _importlib
import sys as _sys
from typing import TYPE_CHECKING as _TYPE_CHECKING
from typing import Any as _Any

from kinchain._validation import KinchainError as KinchainError
from kinchain.kinematics import JOINT_TYPES as JOINT_TYPES
from kinchain.kinematics import Chain as Chain
from kinchain.kinematics import DHRobot as DHRobot
from kinchain.kinematics import fk_body as fk_body
from kinchain.kinematics import fk_dh as fk_dh
from kinchain.kinematics import fk_space as fk_space
from kinchain.kinematics import get_backend as get_backend
from kinchain.kinematics import gravity_torques as gravity_torques
from kinchain.kinematics import jacobian_body as jacobian_body
from kinchain.kinematics import jacobian_space as jacobian_space
from kinchain.kinematics import set_backend as set_backend
from kinchain.lie import coords as coords
from kinchain.lie import se3 as se3
from kinchain.lie import so3 as so3
from kinchain.loader import load as load
from kinchain.loader import load_model as load_model

if _TYPE_CHECKING:
    from kinchain import robots as robots
    from kinchain.description import load_description as load_description
    from kinchain.description import save_description as save_description
    from kinchain.kinematics import classify as classify
    from kinchain.kinematics import derive_dh as derive_dh
    from kinchain.kinematics import redundancy as redundancy

__version__ = "0.1.0"

# ``import kinchain.coords`` (and so3, se3): the short names are the modules of kinchain.lie
# themselves, registered under their kinchain.* names as os.path is under os.
for _name, _module in (("coords", coords), ("se3", se3), ("so3", so3)):
    _sys.modules.setdefault(f"kinchain.{_name}", _module)

#: Public submodules imported on first attribute access (calibration, plot and urdf take
#: 0.1-0.6 s to import; none is needed by FK, Jacobians, IK or descriptions; robots, the
#: built-in tables, only by the calls that load one).
_LAZY = ("calibration", "cli", "deploy", "description", "mjcf", "plot", "robots", "rosbag", "scale", "urdf")

#: Functions of `kinchain.kinematics` that it imports on first use (see there).
_LAZY_KINEMATICS = ("classify", "derive_dh", "redundancy")

#: Functions of `kinchain.description` (its TOML/YAML/JSON reader and writer, ~20 ms to import
#: with tomllib and the atomic writer): FK on a built-in robot does not read a description.
_LAZY_DESCRIPTION = ("load_description", "save_description")


def __getattr__(name: str) -> _Any:
    if name in _LAZY:
        value = _importlib.import_module(f"kinchain.{name}")
    elif name in _LAZY_KINEMATICS:
        value = getattr(_importlib.import_module("kinchain.kinematics"), name)
    elif name in _LAZY_DESCRIPTION:
        value = getattr(_importlib.import_module("kinchain.description"), name)
    else:
        raise AttributeError(f"module 'kinchain' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY, *_LAZY_KINEMATICS, *_LAZY_DESCRIPTION})


__all__ = [
    "JOINT_TYPES",
    "Chain",
    "DHRobot",
    "KinchainError",
    "__version__",
    "classify",
    "coords",
    "derive_dh",
    "fk_body",
    "fk_dh",
    "fk_space",
    "get_backend",
    "gravity_torques",
    "jacobian_body",
    "jacobian_space",
    "load",
    "load_description",
    "load_model",
    "redundancy",
    "robots",
    "save_description",
    "se3",
    "set_backend",
    "so3",
]
