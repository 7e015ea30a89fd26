"""Pose accuracy and repeatability from repeated measurements, after ISO 9283 (sections 7.2, 7.2.2).

For each commanded pose c, measured n ≥ 2 times (rows sharing a ``pose_id``):

- position accuracy ``AP_p = ‖p̄ − p_c‖`` (distance from the commanded to the mean attained
  position), repeatability ``RP_l = l̄ + 3 S_l`` with ``l_j = ‖p_j − p̄‖`` and ``S_l`` their
  sample standard deviation;
- orientation accuracy ``AP_r = angle(R_cᵀ R̄)`` with R̄ the chordal mean rotation (the
  rotation nearest to the mean of the matrices), repeatability ``RP_r = r̄ + 3 S_r`` with
  ``r_j = angle(R̄ᵀ R_j)``. ISO 9283 states orientation per axis (a, b, c); the angle of the
  rotation error is the frame-independent summary used here.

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
    values (which must then agree within a pose id).
    """
    if not isinstance(meas, Measurements):
        raise KinchainError(f"expected `meas` to be Measurements, got {type(meas).__name__}")
    if meas.pose_id is None:
        raise KinchainError(
            f"{meas.source}: accuracy/repeatability needs a `pose_id` column that groups "
            "repeated measurements of one commanded pose"
        )
    if meas.cmd_position is not None and model is not None:
        raise KinchainError(
            f"{meas.source}: the file gives the commanded poses (cmd_* columns), so a robot model "
            "would not be used: leave out the model (--robot), or drop the cmd_* columns to take the "
            "commanded poses from its FK"
        )
    if meas.cmd_position is None and model is None:
        raise KinchainError(
            f"{meas.source}: no commanded pose: give cmd_x, cmd_y, cmd_z (and cmd_qw..cmd_qz) "
            "columns or a robot model whose FK at q is the commanded pose"
        )
    ids = np.asarray(meas.pose_id, dtype=object)
    order = list(dict.fromkeys(meas.pose_id))
    out = []
    for pid in order:
        rows = np.flatnonzero(ids == pid)
        if rows.size < 2:
            raise KinchainError(
                f"{meas.source}: pose_id {pid!r} (line {meas.lines[rows[0]]}) has one "
                "measurement; repeatability needs at least 2"
            )
        if meas.cmd_position is not None:
            pc = meas.cmd_position[rows[0]]
            Rc = meas.cmd_rotation[rows[0]] if meas.cmd_rotation is not None else None
        else:
            qs = meas.q[rows]
            if np.abs(qs - qs[0]).max() > 1e-9:
                raise KinchainError(
                    f"{meas.source}: pose_id {pid!r}: the rows' joint values differ "
                    f"(lines {meas.lines[rows].tolist()}); one commanded pose needs one q"
                )
            Tc = np.asarray(model.fk(qs[0]))
            pc, Rc = Tc[:3, 3], Tc[:3, :3]
        p = meas.position[rows]
        pbar = p.mean(axis=0)
        lj = np.linalg.norm(p - pbar, axis=1)
        rec: dict[str, Any] = {
            "pose_id": str(pid),
            "n": int(rows.size),
            "AP_p": float(np.linalg.norm(pbar - pc)),
            "RP_l": float(lj.mean() + 3.0 * lj.std(ddof=1)),
            "mean_position": pbar.tolist(),
        }
        if meas.rotation is not None and Rc is not None:
            R = meas.rotation[rows]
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
