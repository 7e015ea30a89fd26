"""What a calibration gives: `CalibrationResult` (every measurement type), its `ErrorStats`
and `IterationRecord` rows."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.identifiability import Identifiability
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import KinematicModel
from kinchain.calibration.regressor import pose_error

__all__ = ["CalibrationResult", "ErrorStats", "GeneralResult", "IterationRecord", "error_stats", "pose_errors"]


def rms(x: FloatArray) -> float:
    """The root mean square of the errors `x` (`ErrorStats`' and the iteration records')."""
    return float(np.sqrt(np.mean(x * x)))


@dataclass(frozen=True)
class ErrorStats:
    """Mean, RMS and max of the position (m) and orientation (rad) errors over a set of poses."""

    n: int
    pos_mean: float
    pos_rms: float
    pos_max: float
    rot_mean: float | None = None
    rot_rms: float | None = None
    rot_max: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def of(cls, dp: FloatArray, dr: FloatArray | None = None) -> ErrorStats:
        """The statistics of position error norms `dp` (m) and rotation errors `dr` (rad)."""

        def s(x: FloatArray) -> tuple[float, float, float]:
            return float(np.mean(x)), rms(x), float(np.max(x))

        return cls(len(dp), *s(dp)) if dr is None else cls(len(dp), *s(dp), *s(dr))


def pose_errors(model: KinematicModel, meas: Measurements) -> tuple[FloatArray, FloatArray | None]:
    """Per-pose position error norms (m) and rotation error angles (rad, None for r = 3)."""
    T = model.fk(meas.q)
    dp = np.linalg.norm(meas.position - T[:, :3, 3], axis=1)
    if meas.rotation is None:
        return dp, None
    e = pose_error(meas.poses, meas.position, T, 6)
    return dp, np.linalg.norm(e[:, :3], axis=1)


def error_stats(model: KinematicModel, meas: Measurements) -> ErrorStats:
    """`ErrorStats` of `model` against `meas`."""
    return ErrorStats.of(*pose_errors(model, meas))


@dataclass(frozen=True)
class IterationRecord:
    """One iteration: cost ½ Σ ρ, RMS errors, step size, damping, whether the step was taken."""

    iteration: int
    cost: float
    pos_rms: float
    rot_rms: float | None
    step: float
    damping: float
    accepted: bool

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """The outcome of `calibrate`.

    Attributes
    ----------
    model : KinematicModel
        The calibrated model (``model.to_robot()`` gives a DHRobot or, with Hayati β, a Chain).
    nominal : KinematicModel
    identifiability : Identifiability
        At the nominal model and the fitting poses.
    identifiability_refined : Identifiability or None
        At the calibrated model, when it found more identifiable parameters than the nominal
        one (a nominal with special geometry); those were then estimated in a second pass.
    converged : bool
    reason : str
    iterations : int
    history : list of IterationRecord
        Iteration 0 is the nominal model.
    parameters : list of dict
        name, nominal, estimate, change, stderr (None where not estimated), status
        ("estimated", "fixed by user", "held (Hayati)", "not identifiable").
    encoder_offsets : dict
        joint name -> the change of its offset (rad for θ of a revolute joint, m for d of a
        prismatic one); 0 where the offset was not identifiable (see `identifiability`).
    sigma_hat : float or None
        √(reduced χ²): about 1 when the given standard deviations match the residuals; None
        when there are no more equations than parameters (it is then undefined).
    outliers : list of int
        Source lines (rows) of units (poses, marker rows, pairs, contacts) whose residual is far beyond the rest.
    fit_before, fit_after : ErrorStats
    holdout_before, holdout_after : ErrorStats or None
    fit_after_inliers, holdout_after_inliers : ErrorStats or None
        The errors after calibration without the suspected outliers (None when there are none).
    holdout_outliers : list of int
        Source lines of held-out poses that the calibrated model misses by as much.
    loss : str
    kinds : list of str
        The measurement types of the fit ("pose", "position", "points", "distances",
        "planes", "fixed"; see `kinchain.calibration.blocks`).
    extras : dict
        The types' own estimates: marker offsets in the tool frame (m), the distance scale,
        unknown planes (normal, offset), fixed points (m, measurement frame).
    errors : dict
        Per type: RMS of the units' position errors (m) before (registered nominal) and after,
        and on the held-out rows where there are some.
    states : list
        The blocks' fitted unknowns (for scoring other rows of the same types), then the joint
        terms' values.
    joint_terms : JointTerms or None
        The fitted compliance and backlash terms (`kinchain.calibration.joints`).
    loo_pos_rms : float or None
        The leave-one-unit-out position error of the fit (m RMS) in closed form: what a
        cross-validation over the rows would estimate for rows not fitted on.
    deflections : dict or None
        Per joint term: the largest deflection over the fitting poses (rad) and the tool
        displacement it makes there (m).
    """

    model: KinematicModel
    nominal: KinematicModel
    identifiability: Identifiability
    converged: bool
    reason: str
    iterations: int
    history: list[IterationRecord]
    parameters: list[dict[str, Any]]
    encoder_offsets: dict[str, float]
    sigma_hat: float | None
    outliers: list[int]
    fit_before: ErrorStats
    fit_after: ErrorStats
    holdout_before: ErrorStats | None = None
    holdout_after: ErrorStats | None = None
    identifiability_refined: Identifiability | None = None
    fit_after_inliers: ErrorStats | None = None
    holdout_outliers: list[int] = field(default_factory=list)
    holdout_after_inliers: ErrorStats | None = None
    loss: str = "linear"
    method: str = "lm"
    covariance: FloatArray | None = field(default=None, repr=False)
    level: str = "full"
    registration: Any = None
    registered: KinematicModel | None = None
    stages: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    selection: dict[str, str] = field(default_factory=dict)
    prior: dict[str, float] | None = None
    cross_validation: Any = None
    predicted: dict[str, float | None] | None = None
    kinds: list[str] = field(default_factory=lambda: ["pose"])
    extras: dict[str, Any] = field(default_factory=dict)
    errors: dict[str, dict[str, float]] = field(default_factory=dict)
    states: list[Any] = field(default_factory=list, repr=False)
    n_units: int = 0
    joint_terms: Any = None
    deflections: dict[str, dict[str, float]] | None = None
    loo_pos_rms: float | None = None
    noise_scale: float = 1.0

    def __repr__(self) -> str:
        ho = (
            f", held-out pos RMS {self.holdout_after.pos_rms * 1e3:.4g} mm"
            if self.holdout_after is not None
            else ""
        )
        n_est = sum(1 for p in self.parameters if p["status"] == "estimated")
        return (
            f"<CalibrationResult of {self.nominal.name!r} ({', '.join(self.kinds)}): level {self.level}, "
            f"{'converged' if self.converged else 'NOT converged'} in {self.iterations} iterations, "
            f"{n_est} parameters estimated, fit pos RMS {self.fit_before.pos_rms * 1e3:.4g} → "
            f"{self.fit_after.pos_rms * 1e3:.4g} mm{ho}>"
        )

    def robot_model(self, *, root_measured: bool = False, tip_measured: bool = False) -> KinematicModel:
        """The calibrated model in the robot's own frame, its measurement setup apart.

        `model` is fitted in the measurement frame: its base holds where the measurement system
        stands (``T_m0``) and its tool the measured marker. This splits them off against the
        nominal base and tool (`kinchain.kinematics.hayati.HayatiRobot.robot_frame`): the result
        has the nominal base and tool (each kept as fitted with `root_measured` /
        `tip_measured`), the calibrated rows, and ``measurement_frame`` (``T_ms``) and
        ``marker_frame`` (``T_bm``) with ``measurement_frame · fk(q) · marker_frame`` equal to
        ``model.fk(q)``. It is what ``kinchain calibrate -o`` writes and what a patched URDF and
        `kinchain.deploy.compensate` use."""
        out = self.model.robot_frame(self.nominal.base, self.nominal.tool, root_measured=root_measured,
                                     tip_measured=tip_measured)
        assert isinstance(out, KinematicModel)
        return out

    def _setup_dict(self) -> dict[str, Any]:
        """The measurement setup: ``T_m0`` (frame {0} in {m}, as fitted), and its split
        (`robot_model`): ``T_ms`` (the robot's base frame in {m}) and ``T_bm`` (the marker in
        the tool frame), with the fit's position residual."""
        out: dict[str, Any] = {"T_m0": self.model.base.tolist()}
        try:
            robot = self.robot_model()
        except KinchainError:  # pragma: no cover - a model already split: nothing more to say
            return out
        assert robot.measurement_frame is not None and robot.marker_frame is not None
        out.update(T_ms=np.asarray(robot.measurement_frame).tolist(), T_bm=np.asarray(robot.marker_frame).tolist(),
                   pos_rms=self.fit_after.pos_rms)
        return out

    def summary(self, **kwargs: Any) -> str:
        """The text report that ``kinchain calibrate`` prints (see `report.text_report`)."""
        from kinchain.calibration.report import text_report

        return text_report(self, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {
            "converged": self.converged,
            "reason": self.reason,
            "iterations": self.iterations,
            "method": self.method,
            "loss": self.loss,
            "sigma_hat": self.sigma_hat,
            "level": self.level,
            "stages": self.stages,
            "warnings": self.warnings,
            "selection": self.selection,
            "prior": self.prior,
            "predicted_model_error": self.predicted,
            "covariance": None
            if self.covariance is None
            else {
                "parameters": [p["name"] for p in self.parameters if p["status"] == "estimated"],
                "components_per_pose": self.identifiability.r,
                "matrix": self.covariance.tolist(),
                "units": "m and rad (squared)",
            },
            "cross_validation": None if self.cross_validation is None else self.cross_validation.to_dict(),
            "registration": None
            if self.registration is None
            else {
                "T_m0": self.registration.base.tolist(),
                "tool": self.registration.tool.tolist(),
                "pos_rms": self.registration.pos_rms,
                "rot_rms": self.registration.rot_rms,
                "method": self.registration.method,
            },
            "measurement_frame": self._setup_dict(),
            "hayati_rows": self.model.hayati_rows,
            "identifiability": self.identifiability.to_dict(),
            "identifiability_at_calibrated_model": None
            if self.identifiability_refined is None
            else self.identifiability_refined.to_dict(),
            "history": [h.to_dict() for h in self.history],
            "parameters": self.parameters,
            "calibrated_model": {
                "convention": "modified DH with Hayati beta (a, alpha, beta, d, theta per row)",
                **{
                    k: getattr(self.model, k).tolist() for k in ("a", "alpha", "beta", "d", "theta")
                },
                "joint_types": list(self.model.joint_types),
                "base": self.model.base.tolist(),
                "tool": self.model.tool.tolist(),
            },
            "encoder_offsets": self.encoder_offsets,
            "kinds": self.kinds,
            "leave_one_out_pos_rms": self.loo_pos_rms,
            "joint_terms": None
            if self.joint_terms is None
            else {
                "names": list(self.joint_terms.names),
                "values": self.joint_terms.values.tolist(),
                "units": self.joint_terms.units(),
                "gravity": self.joint_terms.gravity.tolist(),
                "torque_smoothing": self.joint_terms.smoothing,
                "deflections": self.deflections,
            },
            "extras": self.extras,
            "errors_by_type": self.errors,
            "outlier_lines": self.outliers,
            "holdout_outlier_lines": self.holdout_outliers,
            "errors": {
                "fit": {
                    "before": self.fit_before.to_dict(),
                    "after": self.fit_after.to_dict(),
                    "after_without_outliers": None
                    if self.fit_after_inliers is None
                    else self.fit_after_inliers.to_dict(),
                },
                "holdout": None
                if self.holdout_before is None or self.holdout_after is None
                else {
                    "before": self.holdout_before.to_dict(),
                    "after": self.holdout_after.to_dict(),
                    "after_without_outliers": None
                    if self.holdout_after_inliers is None
                    else self.holdout_after_inliers.to_dict(),
                },
            },
        }


#: The result of any calibration (the name the observation path used).
GeneralResult = CalibrationResult
