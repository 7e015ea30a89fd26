"""Scoring a model on measurements it was not fitted on (how calibration is judged).

``evaluate(model, meas)`` compares the model's tool poses at the measured joint values with
the measured ones, row by row, in the measurement frame. The model's base must then already
be the pose of the robot in that frame (a calibrated model is, for data of the same setup);
``register="base"`` estimates the measurement frame first (closed form,
`kinchain.calibration.registration`), ``"base+tool"`` the tool point too (a nominal model,
or a file recorded in another frame with another marker).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import KinematicModel, as_model, check_joint_count
from kinchain.calibration.regressor import pose_error

__all__ = ["REGISTER_CHOICES", "Evaluation", "evaluate"]

REGISTER_CHOICES = (None, "base", "base+tool")


def _stats(x: FloatArray) -> dict[str, float]:
    return {
        "rms": float(np.sqrt(np.mean(x * x))),
        "mean": float(np.mean(x)),
        "max": float(np.max(x)),
        "p95": float(np.percentile(x, 95)),
        "median": float(np.median(x)),
    }


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Errors of a model on a set of measurements (SI units: m, rad).

    Attributes
    ----------
    position_error : ndarray (l, 3)
        ``p_measured − p_model`` per row, in the measurement frame.
    rotation_error : ndarray (l, 3) or None
        ``log(R_measured R_modelᵀ)`` per row (rotation vectors), for full-pose data.
    position : dict
        rms, mean, max, p95, median of the position error norms (m).
    position_axis_rms : ndarray (3,)
        RMS of the x, y, z error components (m).
    rotation : dict or None
        The same statistics of the rotation error angles (rad).
    predicted : ndarray (l,) or None
        The position error RMS that the model's covariance predicts at each row (m), where the
        model comes with one (a `CalibrationResult`), without measurement noise.
    lines : ndarray (l,)
        Source lines of the rows.
    registered : str or None
        What was registered on these data before scoring.
    base : ndarray (4, 4)
        The measurement frame used (``T_m0``).
    """

    position_error: FloatArray
    rotation_error: FloatArray | None
    position: dict[str, float]
    position_axis_rms: FloatArray
    rotation: dict[str, float] | None
    lines: Any
    source: str
    registered: str | None
    base: FloatArray
    predicted: FloatArray | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(self.position_error.shape[0])

    def __repr__(self) -> str:
        rot = "" if self.rotation is None else f", rot RMS {np.degrees(self.rotation['rms']):.4g} deg"
        return (
            f"<Evaluation on {self.source}: {self.n} rows, pos RMS {self.position['rms'] * 1e3:.4g} mm, "
            f"max {self.position['max'] * 1e3:.4g} mm{rot}>"
        )

    def to_dict(self) -> dict[str, Any]:
        norms = np.linalg.norm(self.position_error, axis=1)
        rows = []
        for k in range(self.n):
            row: dict[str, Any] = {
                "line": int(self.lines[k]),
                "position_error": norms[k].item(),
                "dx": self.position_error[k, 0].item(),
                "dy": self.position_error[k, 1].item(),
                "dz": self.position_error[k, 2].item(),
            }
            if self.rotation_error is not None:
                row["rotation_error"] = float(np.linalg.norm(self.rotation_error[k]))
            if self.predicted is not None:
                row["predicted_position_rms"] = float(self.predicted[k])
            rows.append(row)
        return {
            "measurements": self.source,
            "n": self.n,
            "registered": self.registered,
            "units": "m, rad",
            "position": self.position,
            "position_axis_rms": {"x": float(self.position_axis_rms[0]), "y": float(self.position_axis_rms[1]),
                                  "z": float(self.position_axis_rms[2])},
            "rotation": self.rotation,
            "predicted_position_rms": None
            if self.predicted is None
            else float(np.sqrt(np.mean(self.predicted**2))),
            "measurement_frame": self.base.tolist(),
            "notes": self.notes,
            "rows": rows,
        }

    def summary(self) -> str:
        """The text that ``kinchain evaluate`` prints (mm and degrees)."""
        L = [f"kinchain evaluate: {self.source}: {self.n} rows"
             + (f", after registering the {self.registered} on these rows" if self.registered else "")]
        p = self.position
        L.append(
            f"  position error [mm]: RMS {p['rms'] * 1e3:.4f}  mean {p['mean'] * 1e3:.4f}  "
            f"median {p['median'] * 1e3:.4f}  95% {p['p95'] * 1e3:.4f}  max {p['max'] * 1e3:.4f}"
        )
        a = self.position_axis_rms * 1e3
        L.append(f"  per-axis RMS [mm]: x {a[0]:.4f}  y {a[1]:.4f}  z {a[2]:.4f}")
        if self.rotation is not None:
            r = {k: np.degrees(v) for k, v in self.rotation.items()}
            L.append(
                f"  rotation error [deg]: RMS {r['rms']:.5f}  mean {r['mean']:.5f}  "
                f"median {r['median']:.5f}  95% {r['p95']:.5f}  max {r['max']:.5f}"
            )
        if self.predicted is not None:
            L.append(
                f"  predicted by the calibration's covariance (model error, no measurement noise): "
                f"position RMS {np.sqrt(np.mean(self.predicted ** 2)) * 1e3:.4f} mm"
            )
        for n in self.notes:
            L.append(f"  note: {n}")
        return "\n".join(L) + "\n"


def _table_of(model: Any) -> Any:
    """A calibrated DH description file as its table (`HayatiRobot`, with its β column and its
    measurement setup), anything else as it is."""
    import os

    if isinstance(model, str) or hasattr(model, "__fspath__"):
        from kinchain.description import DescriptionError, load_description
        from kinchain.loader import DESCRIPTION_SUFFIXES

        if os.fspath(model).lower().endswith(DESCRIPTION_SUFFIXES):
            try:
                return load_description(model, as_model=True)
            except DescriptionError as exc:
                if "kind" not in str(exc):  # a PoE description: as_model derives its table
                    raise
    return model


def evaluate(
    model: Any, meas: Measurements, *, register: str | None = None, covariance: Any = None
) -> Evaluation:
    """Score `model` on `meas`: per-row errors and their statistics.

    Parameters
    ----------
    model : CalibrationResult, KinematicModel, DHRobot, Chain, name or file
        A `CalibrationResult` also gives the predicted error per row (its covariance). A
        calibrated table that carries its measurement setup (``measurement_frame``,
        ``marker_frame``: ``kinchain calibrate -o`` writes them) is scored as the measurements
        see it, ``measurement_frame · fk(q) · marker_frame``.
    meas : Measurements
    register : {None, "base", "base+tool"}
        Estimate the measurement frame (and the tool) on `meas` before scoring.
    covariance : (names, matrix, r), optional
        The estimated parameters and their covariance (``kinchain calibrate --json``'s
        ``covariance``) for the predicted error of a model given as a file.
    """
    from kinchain.calibration.observations import Observations
    from kinchain.calibration.solver import CalibrationResult

    result = model if isinstance(model, CalibrationResult) else None
    km: KinematicModel = result.model if result is not None else as_model(_table_of(model))
    if km.has_setup:  # a calibrated table in the robot's frame: scored where it was measured
        km = as_model(km.measurement_model())
    if isinstance(meas, Observations):
        return _evaluate_markers(km, meas, register)
    if not isinstance(meas, Measurements):
        raise KinchainError(f"expected `meas` to be Measurements or Observations, got {type(meas).__name__}")
    if register not in REGISTER_CHOICES:
        raise KinchainError(f"expected `register` to be None, 'base' or 'base+tool', got {register!r}")
    check_joint_count(meas.source, meas.q.shape[1], km)
    notes: list[str] = []
    # the unit checks of calibrate: a file in millimetres or degrees stops with the option to use
    from kinchain.calibration.sanity import check_measurements

    check_measurements(km, meas, n_params=0, duplicates=False)
    if register is not None:
        from kinchain.calibration.registration import register as reg_frames

        km = reg_frames(km, meas, base=True, tool=register == "base+tool").model
    # a calibrated table with compliance or backlash: the links follow the deflected joints
    T = km.fk(km.effective_q(meas.q, meas.payload, meas.torque))
    if km.has_deflection:
        notes.append("joint compliance/backlash of the model applied (gravity torques of its inertials)")
    dp = meas.position - T[:, :3, 3]
    if register is None and float(np.sqrt(np.mean(np.sum(dp * dp, axis=1)))) > 0.05:
        notes.append(
            "errors of more than 50 mm: is the model's base the robot's pose in this file's measurement frame? "
            "A nominal model is not: --register (Python: register='base') estimates the frame first"
        )
    er = None
    rot = None
    if meas.rotation is not None:
        er = pose_error(meas.poses, meas.position, T, 6)[:, :3]
        rot = _stats(np.linalg.norm(er, axis=1))
    pred = None
    if register is None and (result is not None or covariance is not None):
        from kinchain.calibration.prediction import predicted_error, predicted_from_covariance

        if result is not None:
            pred = predicted_error(result, meas.q)
        else:
            est, cov, r = covariance
            pred = predicted_from_covariance(km, list(est), cov, meas.q, int(r))[0]
    return Evaluation(
        position_error=dp,
        rotation_error=er,
        position=_stats(np.linalg.norm(dp, axis=1)),
        position_axis_rms=np.sqrt(np.mean(dp * dp, axis=0)),
        rotation=rot,
        lines=meas.lines,
        source=meas.source,
        registered=register,
        base=np.array(km.base),
        predicted=pred,
        notes=notes,
    )


def _evaluate_markers(km: KinematicModel, obs: Any, register: str | None) -> Evaluation:
    """Every seen marker of marker rows: marker 1 at the tool origin, markers 2..K where the
    model's `markers` put them (a table calibrated from such rows carries them); one error per
    (row, marker), in the rows' order, marker by marker."""
    pr = obs.points
    if pr is None or obs.kinds != ["points"]:
        raise KinchainError(f"{obs.source}: evaluate scores marker rows (x1, y1, z1, ...), not {', '.join(obs.kinds)}")
    known = 1 + (0 if km.markers is None else len(km.markers))
    notes: list[str] = []
    k_use = min(pr.k, known)
    if pr.k > known:
        notes.append(
            f"the model carries {known - 1} marker offsets; markers {known + 1}..{pr.k} of the file are not scored "
            "(a model calibrated from these markers carries them)"
        )
    parts, lines = [], []
    for k in range(k_use):
        rows = np.flatnonzero(pr.seen[:, k])
        if rows.size == 0:
            continue
        tool = np.array(km.tool, copy=True)
        if k > 0:
            assert km.markers is not None
            tool[:3, 3] = tool[:3, :3] @ km.markers[k - 1] + tool[:3, 3]
        mk = km.replace(tool=tool)
        ev = evaluate(mk, Measurements(q=pr.q[rows], position=pr.points[rows, k], lines=pr.lines[rows],
                                       payload=None if pr.payload is None else pr.payload[rows],
                                       source=obs.source), register=register)
        parts.append(ev.position_error)
        lines.append(ev.lines)
        notes += [n for n in ev.notes if n not in notes]
    dp = np.concatenate(parts)
    notes.append(f"{k_use} marker(s) per row scored: {len(dp)} points")
    return Evaluation(
        position_error=dp, rotation_error=None, position=_stats(np.linalg.norm(dp, axis=1)),
        position_axis_rms=np.sqrt(np.mean(dp * dp, axis=0)), rotation=None, lines=np.concatenate(lines),
        source=obs.source, registered=register, base=np.array(km.base), predicted=None, notes=notes,
    )
