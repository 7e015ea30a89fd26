"""Gaussian priors on the joint parameters (MAP calibration).

With few poses (each one a measurement campaign), unmodelled effects and correlated
parameters, a plain least-squares fit of every identifiable parameter fits the noise. A
prior ``ζ_j ~ N(ζ_j,nominal, σ_j²)`` on each joint parameter adds the rows
``(ζ_j − ζ_j,nominal) / σ_j`` to the weighted residual, so the estimate is the maximum a
posteriori one: parameters the data resolve well move freely, the others stay near nominal.
Base and tool take no prior (the measurement frame and the tool point may be anywhere).

The default standard deviations are typical manufacturing tolerances of serial arms (link
lengths and offsets machined to a fraction of a millimetre, axes aligned to a few tenths of
a degree) and typical zero-position (mastering) errors of the encoders, about a degree before
calibration. The field notes of this project cite the orders of magnitude (uncalibrated
industrial arms: absolute errors of about a millimetre, rotation errors of a few mrad).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.model import KinematicModel

__all__ = ["DEFAULT_PRIOR", "PRIOR_GROUPS", "parameter_group", "prior_sigmas"]

#: Default standard deviations per group (m for lengths, rad for angles).
DEFAULT_PRIOR: dict[str, float] = {
    "length": 1e-3,  # a_{i-1}, d_i (not the offset of a prismatic joint): 1 mm
    "angle": math.radians(0.2),  # α_{i-1}, β_i, θ_i of a prismatic joint: 0.2°
    "offset": math.radians(1.0),  # θ_i of a revolute joint (encoder zero): 1°
    "offset_prismatic": 5e-3,  # d_i of a prismatic joint (encoder zero): 5 mm
    # joint terms (kinchain.calibration.joints): the joints of light and service arms (belt
    # and harmonic drives, thin links) are 1e3-1e4 N m/rad stiff; 1e-3 rad/N m is the scale
    # of their compliance (the real TIAGo arm: fitted values up to 2e-3, docs/calibration.md)
    "compliance": 1e-3,  # rad/N m
    "backlash": math.radians(1.0),  # rad, half the free play
}
PRIOR_GROUPS = tuple(DEFAULT_PRIOR)


def parameter_group(model: KinematicModel, name: str) -> str | None:
    """The prior group of parameter `name`, or None for base and tool."""
    if name.startswith(("base.", "tool.")):
        return None
    kind = name.rstrip("0123456789")
    if kind in ("compliance", "backlash"):
        return kind
    if kind not in ("a", "alpha", "beta", "d", "theta"):
        return None
    i = int(name[len(kind):]) - 1
    prismatic = model.joint_types[i] == "prismatic"
    if kind == "theta":
        return "angle" if prismatic else "offset"
    if kind == "d":
        return "offset_prismatic" if prismatic else "length"
    return "length" if kind == "a" else "angle"


def prior_sigmas(model: KinematicModel, prior: Any, names: list[str] | None = None) -> FloatArray:
    """Standard deviations (N,) in `model.param_names` order, or of `names` (inf: no prior).

    `prior` is "default" (`DEFAULT_PRIOR`), a positive float (the defaults times it), or a
    dict whose keys are group names (`PRIOR_GROUPS`) or parameter names (``"a3"``), with
    values in m or rad (``inf`` or None: no prior on it); groups not named keep the default.
    """
    allowed = set(model.param_names()) | set(names or [])
    names = model.param_names() if names is None else list(names)
    groups = dict(DEFAULT_PRIOR)
    per: dict[str, float] = {}
    if isinstance(prior, str):
        if prior != "default":
            raise KinchainError(f"expected `prior` to be 'default', a factor or a dict, got {prior!r}")
    elif isinstance(prior, (int, float)) and not isinstance(prior, bool):
        if not (prior > 0 and math.isfinite(prior)):
            raise KinchainError(f"expected a `prior` factor > 0, got {prior}")
        groups = {k: v * float(prior) for k, v in groups.items()}
    elif isinstance(prior, Mapping):
        for k, v in prior.items():
            val = math.inf if v is None else float(v)
            if not val > 0:
                raise KinchainError(f"expected `prior[{k!r}]` > 0 (m or rad), got {v}")
            if k in groups:
                groups[k] = val
            elif k in allowed and not k.startswith(("base.", "tool.")):
                per[k] = val
            else:
                raise KinchainError(
                    f"`prior`: unknown group or parameter {k!r}; groups: {', '.join(PRIOR_GROUPS)}; "
                    "or a joint parameter name such as a2, theta3"
                )
    else:
        raise KinchainError(f"expected `prior` to be 'default', a factor or a dict, got {type(prior).__name__}")
    out = np.full(len(names), np.inf)
    for j, nm in enumerate(names):
        g = parameter_group(model, nm)
        if g is not None:
            out[j] = per.get(nm, groups[g])
    return out
