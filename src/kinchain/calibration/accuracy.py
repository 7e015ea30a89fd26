"""Pose accuracy and repeatability from repeated measurements, after ISO 9283 (sections 7.2, 7.2.2).

For each commanded pose c, measured n ≥ 2 times (rows sharing a ``pose_id``):

- position accuracy ``AP_p = ‖p̄ − p_c‖`` (distance from the commanded to the mean attained
  position), repeatability ``RP_l = l̄ + 3 S_l`` with ``l_j = ‖p_j − p̄‖`` and ``S_l`` their
  sample standard deviation;
- orientation accuracy ``AP_r = angle(R_cᵀ R̄)`` with R̄ the chordal mean rotation (the
  rotation nearest to the mean of the matrices), repeatability ``RP_r = r̄ + 3 S_r`` with
  ``r_j = angle(R̄ᵀ R_j)``. ISO 9283 states orientation per axis (a, b, c); the angle of the
  rotation error is the frame-independent summary used here; the per-axis values of the
  standard (APx .. APc, RPa .. RPc) come with each pose, from `kinchain.calibration.iso9283`,
  which holds the formulas (this module adds the angle summary only).

m and rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.calibration.measurements import Measurements
from kinchain.lie.so3 import _log, normalize

__all__ = ["AccuracyReport", "accuracy_repeatability"]


@dataclass(frozen=True)
class AccuracyReport:
    """Per commanded pose (``poses``: dicts with pose_id, n, AP_p, RP_l, AP_r, RP_r) and the
    worst (max) and mean over the poses."""

    poses: list[dict[str, Any]]
    summary: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {"poses": self.poses, "summary": self.summary}


def _angle(R: Any) -> Any:
    return np.linalg.norm(_log(R), axis=-1)


def _mean_rotation(R: Any) -> Any:
    """The chordal mean: the rotation nearest to the arithmetic mean of the matrices."""
    return normalize(np.mean(R, axis=0))


def accuracy_repeatability(meas: Measurements, model: Any = None) -> AccuracyReport:
    """Accuracy and repeatability of every commanded pose in `meas`.

    `meas` needs ``pose_id``; the commanded pose is the file's ``cmd_*`` columns, or else the
    forward kinematics of `model` (a `KinematicModel`, `DHRobot` or `Chain`) at the rows' joint
    values (which must then agree within a pose id). Each pose's record also carries ISO 9283's
    per-axis ``APx``, ``APy``, ``APz`` (and ``APa``.. ``RPc`` with orientation) of
    `kinchain.calibration.iso9283.pose_characteristics`, which computes AP_p and RP_l.
    """
    from kinchain.calibration.iso9283 import commanded_poses, pose_characteristics

    cmd = commanded_poses(meas, model)
    ids = np.asarray(meas.pose_id, dtype=object)
    out = []
    for pid, (pc, Rc) in cmd.items():
        rows = np.flatnonzero(ids == pid)
        if rows.size < 2:
            raise KinchainError(
                f"{meas.source}: pose_id {pid!r} (line {meas.lines[rows[0]]}) has one "
                "measurement; repeatability needs at least 2"
            )
        R = meas.rotation[rows] if meas.rotation is not None and Rc is not None else None
        iso = pose_characteristics(meas.position[rows], pc, R, Rc, intervals=False)
        rec: dict[str, Any] = {
            "pose_id": str(pid),
            "n": int(rows.size),
            "AP_p": iso["AP"],
            "RP_l": iso["RP"],
            "mean_position": iso["mean_position"],
            **{k: iso[k] for k in ("APx", "APy", "APz", "APa", "APb", "APc", "RPa", "RPb", "RPc") if k in iso},
        }
        if R is not None and Rc is not None:
            Rbar = _mean_rotation(R)
            rj = _angle(Rbar.T[None] @ R)
            rec["AP_r"] = float(_angle(Rc.T @ Rbar))
            rec["RP_r"] = float(rj.mean() + 3.0 * rj.std(ddof=1))
        out.append(rec)
    summary: dict[str, Any] = {"n_poses": len(out)}
    for key in ("AP_p", "RP_l", "AP_r", "RP_r"):
        vals = [o[key] for o in out if key in o]
        if vals:
            summary[f"{key}_max"] = float(max(vals))
            summary[f"{key}_mean"] = float(np.mean(vals))
    return AccuracyReport(poses=out, summary=summary)
