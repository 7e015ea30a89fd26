"""The names the observation types had before the one pipeline, kept for existing code.

Every measurement type is a residual block (`kinchain.calibration.blocks`) solved by
`kinchain.calibration.calibrate`; planning is `kinchain.calibration.planning`, model choice
`kinchain.calibration.selection`. The functions here only forward to them.
"""

from __future__ import annotations

from typing import Any

from kinchain._validation import KinchainError
from kinchain.calibration.blocks import tool_points
from kinchain.calibration.observations import Observations
from kinchain.calibration.planning import plan_observations
from kinchain.calibration.solver import CalibrationResult, GeneralResult, calibrate

__all__ = ["GeneralResult", "calibrate_observations", "plan_observations", "select_observations", "tool_points"]


def calibrate_observations(robot: Any, obs: Observations, **options: Any) -> CalibrationResult:
    """`kinchain.calibration.calibrate` of `Observations` (the same options, the same result)."""
    if not isinstance(obs, Observations):
        raise KinchainError(f"expected `obs` to be Observations, got {type(obs).__name__}")
    return calibrate(robot, obs, **options)


def select_observations(robot: Any, obs: Observations, **options: Any) -> Any:
    """`kinchain.calibration.select_model` of `Observations`."""
    from kinchain.calibration.selection import select_model

    if not isinstance(obs, Observations):
        raise KinchainError(f"expected `obs` to be Observations, got {type(obs).__name__}")
    return select_model(robot, obs, **options)
