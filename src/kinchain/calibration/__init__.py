"""Kinematic calibration: estimate DH parameters, Hayati β, encoder offsets, base and tool
transforms from measured poses (Gauss-Newton / Levenberg-Marquardt on the analytic kinematic
calibration matrix), with identifiability analysis, pose planning, simulation and ISO 9283
style accuracy/repeatability, and ISO 9283 performance tests (``docs/iso9283.md``). See
``docs/calibration.md``.
"""

from kinchain.calibration.accuracy import AccuracyReport, accuracy_repeatability
from kinchain.calibration.blocks import (
    Block,
    DistanceBlock,
    FixedBlock,
    PlaneBlock,
    PointBlock,
    PoseBlock,
    blocks_of,
)
from kinchain.calibration.evaluate import Evaluation, evaluate
from kinchain.calibration.identifiability import (
    Identifiability,
    identifiability,
    observability_indices,
)
from kinchain.calibration.iso9283 import Iso9283Data, Iso9283Report, iso9283_report, read_iso9283
from kinchain.calibration.iso9283_plan import Iso9283Plan, plan_iso9283
from kinchain.calibration.measurements import (
    MeasurementError,
    Measurements,
    write_measurements,
)
from kinchain.calibration.model import KinematicModel, as_model
from kinchain.calibration.observations import (
    DistanceRows,
    FixedPointRows,
    Observations,
    PlaneRows,
    PointRows,
    frames_from_points,
)
from kinchain.calibration.planning import PosePlan, plan_observations, plan_poses
from kinchain.calibration.prediction import predicted_error
from kinchain.calibration.priors import DEFAULT_PRIOR
from kinchain.calibration.problem import Problem
from kinchain.calibration.registration import Registration, register
from kinchain.calibration.regressor import calibration_matrix, pose_error
from kinchain.calibration.result import CalibrationResult, ErrorStats, GeneralResult, error_stats, pose_errors
from kinchain.calibration.selection import Selection, cross_validate, select_model
from kinchain.calibration.simulate import Simulation, perturb, random_configurations, simulate
from kinchain.calibration.solver import LEVELS, calibrate
from kinchain.calibration.tables import (
    parse_table,
    read_configurations,
    read_measurements,
    read_observations,
    read_table,
)

__all__ = [
    "DEFAULT_PRIOR",
    "LEVELS",
    "AccuracyReport",
    "Block",
    "CalibrationResult",
    "DistanceBlock",
    "DistanceRows",
    "ErrorStats",
    "Evaluation",
    "FixedBlock",
    "FixedPointRows",
    "GeneralResult",
    "Identifiability",
    "Iso9283Data",
    "Iso9283Plan",
    "Iso9283Report",
    "KinematicModel",
    "MeasurementError",
    "Measurements",
    "Observations",
    "PlaneBlock",
    "PlaneRows",
    "PointBlock",
    "PointRows",
    "PoseBlock",
    "PosePlan",
    "Problem",
    "Registration",
    "Selection",
    "Simulation",
    "accuracy_repeatability",
    "as_model",
    "blocks_of",
    "calibrate",
    "calibration_matrix",
    "cross_validate",
    "error_stats",
    "evaluate",
    "frames_from_points",
    "identifiability",
    "iso9283_report",
    "observability_indices",
    "parse_table",
    "perturb",
    "plan_iso9283",
    "plan_observations",
    "plan_poses",
    "pose_error",
    "pose_errors",
    "predicted_error",
    "random_configurations",
    "read_configurations",
    "read_iso9283",
    "read_measurements",
    "read_observations",
    "read_table",
    "register",
    "select_model",
    "simulate",
    "write_measurements",
]
