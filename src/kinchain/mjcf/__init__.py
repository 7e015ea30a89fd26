"""MuJoCo MJCF models: parse safely, pick any chain of the body tree (see docs/mjcf.md).

>>> import kinchain.mjcf as km
>>> model = km.parse_mjcf('<mujoco><worldbody><body name="a" pos="0 0 1">'
...     '<joint name="j" type="slide" axis="0 0 1" range="0 0.5"/></body></worldbody></mujoco>')
>>> model.chain().fk([0.25])[:3, 3]
array([0.  , 0.  , 1.25])
"""

from __future__ import annotations

import os
from typing import Any

from kinchain._validation import KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.mjcf.parse import DEFAULT_MAX_BYTES
from kinchain.mjcf.parse import MAX_INCLUDE_DEPTH as MAX_INCLUDE_DEPTH
from kinchain.mjcf.parse import MAX_INCLUDES as MAX_INCLUDES
from kinchain.mjcf.parse import MjcfModel as MjcfModel
from kinchain.mjcf.parse import MjcfWarning as MjcfWarning
from kinchain.mjcf.parse import parse_mjcf as parse_mjcf

__all__ = ["MAX_INCLUDES", "MAX_INCLUDE_DEPTH", "MjcfModel", "MjcfWarning", "load_mjcf", "parse_mjcf"]


def load_mjcf(
    src: str | os.PathLike[str] | bytes,
    base: str | None = None,
    tip: str | None = None,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
    **unknown: Any,
) -> Chain:
    """The `Chain` from body/site `base` to body/site `tip` of an MJCF model.

    ``parse_mjcf(src, max_bytes=...).chain(base, tip)``: `base` defaults to the world (or the
    body of a free joint at the root), `tip` to the single leaf below `base` (several leaves: an
    error lists them). The chain's coordinates are MuJoCo's ``qpos`` of its hinge and slide
    joints (joints coupled by ``<equality><joint>`` excluded), so that its poses equal MuJoCo's
    ``xpos``/``xmat`` (``site_xpos``/``site_xmat``) in the `base` frame.
    """
    if unknown:
        raise KinchainError(
            f"unknown MJCF loader options {sorted(unknown)}; expected base, tip, max_bytes"
        )
    return parse_mjcf(src, max_bytes=max_bytes).chain(base, tip)
