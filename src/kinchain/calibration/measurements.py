"""Measurement files (CSV): one row per measured pose, SI units. The schema is in
``docs/calibration.md``; in short, a header line naming the columns, then one row per pose:

- ``q1 … qn``: the encoder joint values (rad for revolute, m for prismatic), required;
- ``x, y, z``: the measured tool position in the measurement frame {s} (m), required;
- orientation, optional (its absence means position-only data, r = 3): a unit quaternion
  ``qw, qx, qy, qz`` (w first) or a rotation matrix ``R11, R12, …, R33`` (row-major);
- ``sigma_pos`` (m) and ``sigma_rot`` (rad), optional per-row standard deviations of each
  position / rotation component (the file-wide defaults apply where absent);
- ``pose_id``, optional: rows with the same id are repeated measurements of one commanded
  pose (for accuracy and repeatability); ``cmd_x, cmd_y, cmd_z`` and ``cmd_qw … cmd_qz``,
  optional: the commanded pose; ``direction`` (text), ``cycle`` (an integer) and ``time``
  (s), optional: how and when a commanded pose was visited (ISO 9283 test runs).

Lines starting with ``#`` are comments; blank lines are ignored. Any other problem (wrong
column count, a field that is not a finite number, a non-unit quaternion, an unknown column)
is an error that names the file and the line of every bad row; nothing is skipped silently.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._table import (
    TableError,
)
from kinchain._validation import FloatArray, KinchainError, check_array
from kinchain.lie.coords import quat_from_matrix

__all__ = [
    "MeasurementError",
    "Measurements",
    "dumps_measurements",
    "write_measurements",
]

#: Relative tolerance on |q| = 1 and RᵀR = I for orientations read from a file.
UNIT_TOL = 1e-5
QUAT_COLS = ("qw", "qx", "qy", "qz")
ROT_COLS = tuple(f"R{i}{j}" for i in range(1, 4) for j in range(1, 4))
CMD_POS = ("cmd_x", "cmd_y", "cmd_z")
CMD_QUAT = ("cmd_qw", "cmd_qx", "cmd_qy", "cmd_qz")


class MeasurementError(TableError):
    """A measurement file is malformed; ``errors`` lists ``(line, message)`` of every bad row."""


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured poses.

    Attributes
    ----------
    q : ndarray (l, n)
        Encoder joint values.
    position : ndarray (l, 3)
        Measured tool positions (m).
    rotation : ndarray (l, 3, 3) or None
        Measured tool orientations; None for position-only data.
    sigma_pos, sigma_rot : ndarray (l,)
        Standard deviation of each position (m) / rotation-vector (rad) component.
    pose_id : tuple of str or None
        Commanded-pose ids (accuracy/repeatability data).
    cmd_position, cmd_rotation : ndarray or None
        Commanded poses, where the file gives them.
    lines : ndarray (l,) of int
        The source line of each row (1-based; row numbers when built in memory).
    source : str
    payload : ndarray (l,) or None
        The payload mass (kg, at the tool origin) of each row, for the gravity torques of joint
        compliance (a ``payload`` column).
    torque : ndarray (l, n) or None
        Measured joint torques (N m, N; columns ``tau_<joint>`` for every joint), which joint
        compliance and backlash then use in place of the gravity model.
    unused_columns : tuple of str
        Columns of the file that nothing was read from (listed in reports).
    units : dict
        Column -> the quantity and unit it was read in (e.g. ``{"x1": "x [mm]"}``).
    separator : str
        The separator detected in the file ("comma", "semicolon", "tab", "white space").
    """

    q: FloatArray
    position: FloatArray
    rotation: FloatArray | None = None
    sigma_pos: FloatArray | None = None
    sigma_rot: FloatArray | None = None
    pose_id: tuple[str, ...] | None = None
    #: ISO 9283 test runs: the approach direction (text), cycle number and time (s) of each visit
    direction: tuple[str, ...] | None = None
    cycle: Any = None
    time: Any = None
    cmd_position: FloatArray | None = None
    cmd_rotation: FloatArray | None = None
    lines: Any = None
    source: str = "<memory>"
    payload: Any = None
    torque: Any = None
    unused_columns: tuple[str, ...] = ()
    units: dict[str, str] = field(default_factory=dict)
    separator: str = ""

    def __post_init__(self) -> None:
        q = check_array(self.q, "q", (None,))
        if q.ndim != 2:
            raise KinchainError(f"expected `q` with shape (l, n), got {q.shape}")
        l = q.shape[0]
        object.__setattr__(self, "q", q)
        p = check_array(self.position, "position", (3,))
        if p.shape != (l, 3):
            raise KinchainError(f"expected `position` with shape ({l}, 3), got {p.shape}")
        object.__setattr__(self, "position", p)
        if self.rotation is not None:
            R = check_array(self.rotation, "rotation", (3, 3))
            if R.shape != (l, 3, 3):
                raise KinchainError(f"expected `rotation` with shape ({l}, 3, 3), got {R.shape}")
            object.__setattr__(self, "rotation", R)
        for key in ("sigma_pos", "sigma_rot"):
            v = getattr(self, key)
            if v is not None:
                v = np.broadcast_to(check_array(v, key, ()), (l,)).astype(float)
                if np.any(v <= 0):
                    raise KinchainError(f"expected `{key}` > 0, got {v[v <= 0][0]}")
                object.__setattr__(self, key, v)
        lines = np.arange(1, l + 1) if self.lines is None else np.asarray(self.lines, dtype=int)
        object.__setattr__(self, "lines", lines)
        if self.torque is not None:
            tq = check_array(self.torque, "torque", (q.shape[1],))
            if tq.shape != q.shape:
                raise KinchainError(f"expected `torque` with shape {q.shape}, got {tq.shape}")
            object.__setattr__(self, "torque", tq)
        if self.payload is not None:
            pl = np.broadcast_to(check_array(self.payload, "payload", ()), (l,)).astype(float)
            if np.any(pl < 0):
                raise KinchainError(f"expected `payload` masses >= 0 kg, got {pl[pl < 0][0]}")
            object.__setattr__(self, "payload", pl)

    def __repr__(self) -> str:
        kind = "full poses" if self.rotation is not None else "positions"
        unused = f", {len(self.unused_columns)} columns not used" if self.unused_columns else ""
        return f"<Measurements from {self.source}: {self.n_poses} {kind}, {self.q.shape[1]} joints{unused}>"

    @property
    def n_poses(self) -> int:
        return int(self.q.shape[0])

    @property
    def r(self) -> int:
        """Measured components per pose: 6 (position and orientation) or 3 (position)."""
        return 3 if self.rotation is None else 6

    @property
    def poses(self) -> FloatArray:
        """Measured poses (l, 4, 4) (orientation part identity for position-only data)."""
        T = np.tile(np.eye(4), (self.n_poses, 1, 1))
        if self.rotation is not None:
            T[:, :3, :3] = self.rotation
        T[:, :3, 3] = self.position
        return T

    def subset(self, idx: Any) -> Measurements:
        """The measurements of rows `idx` (an index array or boolean mask)."""
        idx = np.asarray(idx)

        def pick(v: Any) -> Any:
            return None if v is None else np.asarray(v)[idx]

        pid = None if self.pose_id is None else tuple(np.asarray(self.pose_id, dtype=object)[idx])
        way = None if self.direction is None else tuple(np.asarray(self.direction, dtype=object)[idx])
        return Measurements(
            q=self.q[idx],
            position=self.position[idx],
            rotation=pick(self.rotation),
            sigma_pos=pick(self.sigma_pos),
            sigma_rot=pick(self.sigma_rot),
            pose_id=pid,
            direction=way,
            cycle=pick(self.cycle),
            time=pick(self.time),
            cmd_position=pick(self.cmd_position),
            cmd_rotation=pick(self.cmd_rotation),
            lines=self.lines[idx],
            source=self.source,
            payload=pick(self.payload),
            torque=pick(self.torque),
            unused_columns=self.unused_columns,
            units=self.units,
            separator=self.separator,
        )

    def position_only(self) -> Measurements:
        """The same data without orientations."""
        return Measurements(
            q=self.q,
            position=self.position,
            sigma_pos=self.sigma_pos,
            pose_id=self.pose_id,
            direction=self.direction,
            cycle=self.cycle,
            time=self.time,
            cmd_position=self.cmd_position,
            lines=self.lines,
            source=self.source,
            payload=self.payload,
            torque=self.torque,
            unused_columns=self.unused_columns,
            units=self.units,
            separator=self.separator,
        )


#: Measured quantities (roles) a column can be mapped to, besides the joints.
LENGTH_ROLES = ("x", "y", "z", "sigma_pos", *CMD_POS)
ANGLE_ROLES = ("sigma_rot",)
UNITLESS_ROLES = (*QUAT_COLS, *ROT_COLS, *CMD_QUAT, "payload")
ROLES = (*LENGTH_ROLES, *ANGLE_ROLES, *UNITLESS_ROLES, "pose_id", "direction", "cycle", "time")
#: Most data rows a measurement file may have (a calibration uses tens to thousands).
MAX_ROWS = 1_000_000


def _f(x: float) -> str:
    return repr(float(x))


def dumps_measurements(
    meas: Measurements, *, comment: str | None = None, joint_names: Sequence[str] | None = None
) -> str:
    """CSV text of `meas` (orientation as a quaternion; floats written exactly with repr); the
    joint columns carry `joint_names` (the robot's) or ``q1..qn``."""
    n = meas.q.shape[1]
    if joint_names is not None and len(joint_names) != n:
        raise KinchainError(f"expected {n} `joint_names`, got {len(joint_names)}")
    names = list(joint_names) if joint_names is not None else [f"q{k}" for k in range(1, n + 1)]
    header = [*names, "x", "y", "z"]
    quat = None
    if meas.rotation is not None:
        header += list(QUAT_COLS)
        quat = quat_from_matrix(meas.rotation)
    if meas.sigma_pos is not None:
        header.append("sigma_pos")
    if meas.sigma_rot is not None and meas.rotation is not None:
        header.append("sigma_rot")
    if meas.pose_id is not None:
        header.append("pose_id")
    cquat = None
    if meas.cmd_position is not None:
        header += list(CMD_POS)
        if meas.cmd_rotation is not None:
            header += list(CMD_QUAT)
            cquat = quat_from_matrix(meas.cmd_rotation)
    out = io.StringIO()
    out.write(
        "# kinchain measurements: joints q (rad or m), "
        "tool position x y z (m) in the measurement frame"
    )
    out.write(
        ", orientation quaternion qw qx qy qz\n" if quat is not None else " (position only)\n"
    )
    if comment:
        for line in comment.splitlines():
            out.write(f"# {line}\n")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    for k in range(meas.n_poses):
        row = [_f(x) for x in meas.q[k]] + [_f(x) for x in meas.position[k]]
        if quat is not None:
            row += [_f(x) for x in quat[k]]
        if meas.sigma_pos is not None:
            row.append(_f(meas.sigma_pos[k]))
        if meas.sigma_rot is not None and meas.rotation is not None:
            row.append(_f(meas.sigma_rot[k]))
        if meas.pose_id is not None:
            row.append(str(meas.pose_id[k]))
        if meas.cmd_position is not None:
            row += [_f(x) for x in meas.cmd_position[k]]
            if cquat is not None:
                row += [_f(x) for x in cquat[k]]
        w.writerow(row)
    return out.getvalue()


def write_measurements(
    path: str | os.PathLike[str],
    meas: Measurements,
    *,
    comment: str | None = None,
    overwrite: bool = True,
    joint_names: Sequence[str] | None = None,
) -> None:
    """Write `meas` as a CSV file, atomically (complete or not at all)."""
    from kinchain.description import write_atomic

    write_atomic(path, dumps_measurements(meas, comment=comment, joint_names=joint_names), overwrite=overwrite)
