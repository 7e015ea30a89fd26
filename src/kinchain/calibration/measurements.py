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
  optional: the commanded pose.

Lines starting with ``#`` are comments; blank lines are ignored. Any other problem (wrong
column count, a field that is not a finite number, a non-unit quaternion, an unknown column)
is an error that names the file and the line of every bad row; nothing is skipped silently.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._table import (
    SEPARATOR_NAMES,
    TableError,
    joint_columns,
    number_error,
    open_table,
    parse_float,
    read_header,
    split_fields,
    table_lines,
)
from kinchain._validation import FloatArray, KinchainError, check_array
from kinchain.lie.coords import matrix_from_quat, quat_from_matrix
from kinchain.lie.so3 import normalize

__all__ = [
    "MeasurementError",
    "Measurements",
    "read_configurations",
    "read_measurements",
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
        return Measurements(
            q=self.q[idx],
            position=self.position[idx],
            rotation=pick(self.rotation),
            sigma_pos=pick(self.sigma_pos),
            sigma_rot=pick(self.sigma_rot),
            pose_id=pid,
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
            cmd_position=self.cmd_position,
            lines=self.lines,
            source=self.source,
            payload=self.payload,
            torque=self.torque,
            unused_columns=self.unused_columns,
            units=self.units,
            separator=self.separator,
        )


_QCOL = re.compile(r"^q(\d+)$")

#: Length and angle units a table can be read in, with their factor to SI.
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
#: Measured quantities (roles) a column can be mapped to, besides the joints.
LENGTH_ROLES = ("x", "y", "z", "sigma_pos", *CMD_POS)
ANGLE_ROLES = ("sigma_rot",)
UNITLESS_ROLES = (*QUAT_COLS, *ROT_COLS, *CMD_QUAT, "payload")
ROLES = (*LENGTH_ROLES, *ANGLE_ROLES, *UNITLESS_ROLES, "pose_id")
#: Most data rows a measurement file may have (a calibration uses tens to thousands).
MAX_ROWS = 1_000_000


def parse_column_map(spec: str | Mapping[str, str] | None) -> dict[str, tuple[str, str | None]]:
    """``{role: (column, unit or None)}`` from ``"x=x1,y=y1,z=z1,sigma_pos=std:mm"`` or a dict.

    A role is a measured quantity (``x``, ``y``, ``z``, ``qw`` …, ``sigma_pos``, ``sigma_rot``,
    ``pose_id``, ``cmd_x`` …) or a joint (its name or ``q1`` …); ``:unit`` after the column
    name gives that column's own unit (``m``, ``mm``, ``cm``, ``in``, ``rad``, ``deg``).
    """
    if spec is None:
        return {}
    if isinstance(spec, str):
        items: list[tuple[str, str]] = []
        for part in (p.strip() for p in spec.split(",")):
            if not part:
                continue
            if "=" not in part:
                raise KinchainError(
                    f"`columns`: expected ROLE=COLUMN[:UNIT] items separated by commas, got {part!r}"
                )
            role, col = part.split("=", 1)
            items.append((role.strip(), col.strip()))
    elif isinstance(spec, Mapping):
        items = [(str(k), str(v)) for k, v in spec.items()]
    else:
        raise KinchainError(f"expected `columns` as 'role=column,...' or a dict, got {type(spec).__name__}")
    out: dict[str, tuple[str, str | None]] = {}
    for role, col in items:
        unit: str | None = None
        if ":" in col:
            col, unit = (t.strip() for t in col.rsplit(":", 1))
            if unit not in LENGTH_UNITS and unit not in ANGLE_UNITS:
                raise KinchainError(
                    f"`columns`: unknown unit {unit!r} for {role}; expected one of "
                    f"{', '.join([*LENGTH_UNITS, *ANGLE_UNITS])}"
                )
        if not role or not col:
            raise KinchainError(f"`columns`: empty role or column in {role}={col}")
        if role in out:
            raise KinchainError(f"`columns`: {role!r} is mapped twice")
        out[role] = (col, unit)
    return out


def read_measurements(
    path: str | os.PathLike[str],
    robot: Any = None,
    *,
    n_joints: int | None = None,
    columns: str | Mapping[str, str] | None = None,
    length_unit: str = "m",
    angle_unit: str = "rad",
    joint_length_unit: str = "m",
) -> Measurements:
    """Read a measurement table (schema in the module docstring and docs/calibration.md).

    Parameters
    ----------
    path : path
        The file; comma, semicolon, tab or white-space separated, UTF-8 with or without BOM.
    robot : Chain, DHRobot or KinematicModel, optional
        Gives the joint names (the joint columns may carry them, in any order, or be
        ``q1..qn``) and the joint types (for the units of joint values).
    n_joints : int, optional
        Without `robot`: the number of joint columns ``q1..qn`` expected.
    columns : str or dict, optional
        Which column holds which quantity, e.g. ``"x=x1,y=y1,z=z1,sigma_pos=marker_std_mm:mm"``
        (see `parse_column_map`). Columns that nothing uses are listed in
        ``Measurements.unused_columns`` and otherwise ignored.
    length_unit : {"m", "mm", "cm", "in"}
        Unit of the measured positions and ``sigma_pos`` in the file.
    angle_unit : {"rad", "deg"}
        Unit of revolute joint values and ``sigma_rot`` in the file.
    joint_length_unit : {"m", "mm", "cm", "in"}
        Unit of prismatic joint values (default m: ROS joint states are SI whatever unit the
        tracker exports in).

    Raises `MeasurementError` naming the file and the line of every bad row.
    """
    p = str(path)
    with _as_measurement_error():
        fh = open_table(p)
    try:
        with _as_measurement_error():
            return _parse(
                table_lines(fh, p), p, robot=robot, n_joints=n_joints, columns=columns,
                length_unit=length_unit, angle_unit=angle_unit, joint_length_unit=joint_length_unit,
            )
    finally:
        fh.close()


@contextmanager
def _as_measurement_error() -> Iterator[None]:
    """Table errors of the shared reader become `MeasurementError` (same text and rows)."""
    try:
        yield
    except MeasurementError:
        raise
    except TableError as exc:
        raise MeasurementError(str(exc), exc.errors) from None


def parse_measurements(
    text: str, source: str = "<string>", *, n_joints: int | None = None, **options: Any
) -> Measurements:
    """Parse measurement table text; `source` names it in messages (options as for
    `read_measurements`)."""
    with _as_measurement_error():
        return _parse(table_lines(io.StringIO(text), source), source, n_joints=n_joints, **options)


def _bad_rows(source: str, errors: list[tuple[int, str]]) -> MeasurementError:
    """One error for every bad row (sorted by line; the first 20 spelled out)."""
    errors = sorted(errors)
    shown = "; ".join(f"line {ln}: {msg}" for ln, msg in errors[:20])
    more = f"; and {len(errors) - 20} more" if len(errors) > 20 else ""
    return MeasurementError(f"{source}: {len(errors)} bad row(s): {shown}{more}", errors)


def _joint_info(robot: Any, n_joints: int | None, header: Sequence[str], where: str) -> tuple[list[str], list[str]]:
    """Joint names and types: from the robot, or ``q1..qn`` (revolute) without one."""
    if robot is not None:
        names = list(robot.joint_names)
        types = list(robot.joint_types)
        if n_joints is not None and n_joints != len(names):
            raise KinchainError(f"`n_joints` = {n_joints} but the robot has {len(names)} joints")
        return names, types
    if n_joints is None:
        qnums = sorted(int(m.group(1)) for h in header if (m := _QCOL.match(h)))
        if not qnums:
            # No robot to name the joints: the columns that are no measured quantity, in file
            # order (a file written by kinchain simulate / plan-poses has only those).
            other = [h for h in header if h not in ROLES]
            if not other:
                raise MeasurementError(f"{where}: no joint columns; expected q1, q2, ..., qn")
            return other, ["revolute"] * len(other)
        n = len(qnums)
        if qnums != list(range(1, n + 1)):
            raise MeasurementError(
                f"{where}: joint columns must be q1..q{n} without gaps, got {[f'q{k}' for k in qnums]}"
            )
        n_joints = n
    else:
        n = sum(1 for h in header if _QCOL.match(h))
        if n and n != n_joints:
            raise MeasurementError(
                f"{where}: {n} joint columns (q1..q{n}), but the robot has {n_joints} joints"
            )
    return [f"q{k}" for k in range(1, n_joints + 1)], ["revolute"] * n_joints


def _parse(
    lines: Iterator[tuple[int, str]],
    source: str,
    *,
    robot: Any = None,
    n_joints: int | None = None,
    columns: str | Mapping[str, str] | None = None,
    length_unit: str = "m",
    angle_unit: str = "rad",
    joint_length_unit: str = "m",
) -> Measurements:
    if joint_length_unit not in LENGTH_UNITS:
        raise KinchainError(f"expected `joint_length_unit` in {', '.join(LENGTH_UNITS)}, got {joint_length_unit!r}")
    if length_unit not in LENGTH_UNITS:
        raise KinchainError(f"expected `length_unit` in {', '.join(LENGTH_UNITS)}, got {length_unit!r}")
    if angle_unit not in ANGLE_UNITS:
        raise KinchainError(f"expected `angle_unit` in {', '.join(ANGLE_UNITS)}, got {angle_unit!r}")
    mapping = parse_column_map(columns)
    header_line, sep, header = read_header(lines, source, "no header line (expected columns q1..qn, x, y, z, ...)")
    where = f"{source}: line {header_line} (header)"
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise MeasurementError(f"{where}: duplicate column(s) {dup}")
    jnames, jtypes = _joint_info(robot, n_joints, header, where)
    # role -> (column index, unit)
    used: dict[str, tuple[int, str | None]] = {}
    for role, (col, unit) in mapping.items():
        if role not in ROLES and role not in jnames and not _QCOL.match(role):
            raise MeasurementError(
                f"{where}: `columns` maps unknown quantity {role!r}; known: "
                f"{', '.join(ROLES)} and the joints ({', '.join(jnames)} or q1..q{len(jnames)})"
            )
        if col not in header:
            close = difflib.get_close_matches(col, header, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise MeasurementError(
                f"{where}: `columns` names column {col!r} for {role}, which is not in the file{hint}"
            )
        key = role
        if _QCOL.match(role) and role not in jnames:
            k = int(role[1:])
            if not 1 <= k <= len(jnames):
                raise MeasurementError(f"{where}: `columns` maps {role}, but the robot has {len(jnames)} joints")
            key = jnames[k - 1]
        used[key] = (header.index(col), unit)
    mapped_cols = {c for c, _ in used.values()}
    # Joints: mapped ones, else by name or q1..qn.
    if not all(j in used for j in jnames):
        free_header = [h if i not in mapped_cols else "\0" for i, h in enumerate(header)]
        idx = joint_columns(free_header, jnames, where)
        for j, c in zip(jnames, idx, strict=True):
            used.setdefault(j, (c, None))
    for role in ROLES:
        if role not in used and role in header and header.index(role) not in mapped_cols:
            used[role] = (header.index(role), None)
    # measured joint torques: tau_<joint> for every joint, or none
    tau_cols = [f"tau_{j}" for j in jnames]
    have = [c for c in tau_cols if c in header]
    if have and len(have) != len(tau_cols):
        missing = [c for c in tau_cols if c not in header]
        raise MeasurementError(f"{where}: measured torques need a column for every joint; missing {missing}")
    for tc in have:
        used[tc] = (header.index(tc), None)
    _check_roles(used, where)
    taken = {c for c, _ in used.values()}
    unused = tuple(h for i, h in enumerate(header) if i not in taken)

    # The factor and unit of each used column.
    factors: dict[str, float] = {}
    units: dict[str, str] = {}

    def unit_of(role: str, unit: str | None) -> tuple[float, str]:
        joint_length = False
        if role in jnames:
            kind = "length" if jtypes[jnames.index(role)] == "prismatic" else "angle"
            joint_length = kind == "length"
        elif role in LENGTH_ROLES:
            kind = "length"
        elif role in ANGLE_ROLES:
            kind = "angle"
        else:
            if unit is not None:
                raise MeasurementError(f"{where}: {role} has no unit (got :{unit})")
            return 1.0, "1"
        u = unit or (joint_length_unit if joint_length else length_unit if kind == "length" else angle_unit)
        table = LENGTH_UNITS if kind == "length" else ANGLE_UNITS
        if u not in table:
            raise MeasurementError(f"{where}: {role} is a {kind}; {u!r} is not a {kind} unit")
        return table[u], u

    for role, (c, unit) in used.items():
        if role == "pose_id":
            continue
        factors[role], u = unit_of(role, unit)
        units[header[c]] = f"{role} [{u}]" if role != header[c] else f"[{u}]"

    ncol = len(header)
    numeric = [(role, c) for role, (c, _) in used.items() if role != "pose_id"]
    rows: list[list[float]] = []
    line_nos: list[int] = []
    pose_ids: list[str] = []
    errors: list[tuple[int, str]] = []
    pid_col = used["pose_id"][0] if "pose_id" in used else None
    for lineno, text in lines:
        if len(line_nos) + len(errors) >= MAX_ROWS:
            raise MeasurementError(f"{source}: more than {MAX_ROWS:,} data rows (the limit of a measurement file)")
        try:
            fields = split_fields(text, sep)
        except KinchainError as exc:
            errors.append((lineno, str(exc)))
            continue
        if len(fields) != ncol:
            errors.append((lineno, f"expected {ncol} columns, got {len(fields)}"))
            continue
        vals = []
        bad = None
        for _role, c in numeric:
            f = fields[c]
            try:
                vals.append(parse_float(f, sep))
            except ValueError:
                bad = f"column {header[c]!r}: " + (
                    "empty"
                    if not f
                    else f"expected a finite number, got {f[:40]!r}"
                    if f.lower().lstrip("+-") in ("nan", "inf", "infinity")
                    else f"not a number: {f[:40]!r}"
                )
                break
        if bad:
            errors.append((lineno, bad))
            continue
        rows.append(vals)
        line_nos.append(lineno)
        if pid_col is not None:
            pose_ids.append(fields[pid_col])
    if not rows and not errors:
        raise MeasurementError(f"{source}: no data rows after the header (line {header_line})")
    vals_arr = np.array(rows, dtype=float).reshape(len(rows), len(numeric)) * np.array(
        [factors[r] for r, _ in numeric]
    )
    pos_of = {role: k for k, (role, _) in enumerate(numeric)}
    lines_arr = np.array(line_nos, dtype=int)

    def take(names: Sequence[str]) -> FloatArray:
        return vals_arr[:, [pos_of[c] for c in names]]

    rotation = None
    if all(c in used for c in QUAT_COLS):
        quat = take(QUAT_COLS)
        norm = np.linalg.norm(quat, axis=1)
        for kk in np.flatnonzero(np.abs(norm - 1.0) > UNIT_TOL):
            errors.append(
                (
                    int(lines_arr[kk]),
                    f"quaternion (qw, qx, qy, qz) has norm {norm[kk]:.9g}, expected 1 (within {UNIT_TOL:g})",
                )
            )
        quat = np.where(norm[:, None] > 0, quat / np.where(norm > 0, norm, 1)[:, None], [1.0, 0, 0, 0])
        rotation = matrix_from_quat(quat, normalize=True)
    elif all(c in used for c in ROT_COLS):
        R = take(ROT_COLS).reshape(-1, 3, 3)
        err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(R)
        for kk in np.flatnonzero((err > UNIT_TOL) | (det < 0)):
            errors.append(
                (
                    int(lines_arr[kk]),
                    f"R11..R33 is not a rotation matrix (|RᵀR − I| = {err[kk]:.3g}, det = {det[kk]:.6g})",
                )
            )
        rotation = normalize(np.where((det > 0)[:, None, None], R, np.eye(3)))
    for key in ("sigma_pos", "sigma_rot"):
        if key in used:
            v = vals_arr[:, pos_of[key]]
            for kk in np.flatnonzero(~(v > 0)):
                errors.append(
                    (int(lines_arr[kk]), f"column {header[used[key][0]]!r}: expected a standard deviation > 0, "
                     f"got {v[kk]:g}")
                )
    cmd_rot = None
    if all(c in used for c in CMD_QUAT):
        cq = take(CMD_QUAT)
        cn = np.linalg.norm(cq, axis=1)
        for kk in np.flatnonzero(np.abs(cn - 1.0) > UNIT_TOL):
            errors.append((int(lines_arr[kk]), f"commanded quaternion has norm {cn[kk]:.9g}, expected 1"))
        cmd_rot = matrix_from_quat(np.where(cn[:, None] > 0, cq, [1.0, 0, 0, 0]), normalize=True)
    if errors:
        raise _bad_rows(source, errors)
    return Measurements(
        q=take(jnames),
        position=take(("x", "y", "z")),
        rotation=rotation,
        sigma_pos=vals_arr[:, pos_of["sigma_pos"]] if "sigma_pos" in used else None,
        sigma_rot=vals_arr[:, pos_of["sigma_rot"]] if "sigma_rot" in used else None,
        pose_id=tuple(pose_ids) if pid_col is not None else None,
        cmd_position=take(CMD_POS) if all(c in used for c in CMD_POS) else None,
        cmd_rotation=cmd_rot,
        lines=lines_arr,
        source=source,
        payload=vals_arr[:, pos_of["payload"]] if "payload" in used else None,
        torque=take(tau_cols) if have else None,
        unused_columns=unused,
        units=units,
        separator=SEPARATOR_NAMES[sep],
    )


def _check_roles(used: Mapping[str, Any], where: str) -> None:
    missing = [c for c in ("x", "y", "z") if c not in used]
    if missing:
        raise MeasurementError(
            f"{where}: missing position column(s) {missing}; name them with a column map, "
            "e.g. --columns x=x1,y=y1,z=z1"
        )
    has_q = [c in used for c in QUAT_COLS]
    has_R = [c in used for c in ROT_COLS]
    if any(has_q) and not all(has_q):
        raise MeasurementError(f"{where}: incomplete quaternion; expected all of {list(QUAT_COLS)}")
    if any(has_R) and not all(has_R):
        raise MeasurementError(f"{where}: incomplete rotation matrix; expected all of R11..R33")
    if all(has_q) and all(has_R):
        raise MeasurementError(f"{where}: give the orientation as a quaternion or a matrix, not both")
    cmd_pos = [c in used for c in CMD_POS]
    cmd_rot = [c in used for c in CMD_QUAT]
    if any(cmd_pos) and not all(cmd_pos):
        raise MeasurementError(f"{where}: incomplete commanded position; expected {list(CMD_POS)}")
    if any(cmd_rot) and not all(cmd_pos + cmd_rot):
        raise MeasurementError(f"{where}: commanded orientation needs all of {list(CMD_POS + CMD_QUAT)}")


def read_configurations(
    path: str | os.PathLike[str],
    n_joints: int | None = None,
    *,
    robot: Any = None,
    angle_unit: str = "rad",
    length_unit: str = "m",
) -> FloatArray:
    """Joint configurations (K, n) from a table whose header names the joints (``q1..qn`` or
    the robot's joint names, any order); other columns, such as those of a measurement file,
    are allowed and not used. Values are converted from the given units to SI."""
    p = str(path)
    if robot is None and n_joints is None:
        raise KinchainError("read_configurations needs `n_joints` or `robot`")
    if angle_unit not in ANGLE_UNITS or length_unit not in LENGTH_UNITS:
        raise KinchainError(
            f"expected units in {', '.join(ANGLE_UNITS)} and {', '.join(LENGTH_UNITS)}, "
            f"got {angle_unit!r} and {length_unit!r}"
        )
    with _as_measurement_error():
        fh = open_table(p)
        try:
            out, jtypes = _configuration_rows(table_lines(fh, p), p, robot, n_joints)
        finally:
            fh.close()
    scale = np.array(
        [LENGTH_UNITS[length_unit] if t == "prismatic" else ANGLE_UNITS[angle_unit] for t in jtypes]
    )
    return out * scale


def _configuration_rows(
    lines: Iterator[tuple[int, str]], p: str, robot: Any, n_joints: int | None
) -> tuple[FloatArray, list[str]]:
    hl, sep, header = read_header(lines, p, "no configurations")
    jnames, jtypes = _joint_info(robot, n_joints, header, f"{p}: line {hl} (header)")
    idx = joint_columns(header, jnames, f"{p}: line {hl} (header)")
    out: list[list[float]] = []
    errors: list[tuple[int, str]] = []
    for lineno, text in lines:
        if len(out) + len(errors) >= MAX_ROWS:
            raise MeasurementError(f"{p}: more than {MAX_ROWS:,} rows (the limit of a configuration table)")
        fields = split_fields(text, sep)
        if len(fields) != len(header):
            errors.append((lineno, f"expected {len(header)} columns, got {len(fields)}"))
            continue
        vals = []
        for c in idx:
            try:
                vals.append(parse_float(fields[c], sep))
            except ValueError:
                errors.append((lineno, f"column {c + 1} ({header[c]!r}): {number_error(fields[c], sep)}"))
                break
        else:
            out.append(vals)
    if errors:
        raise _bad_rows(p, errors)
    if not out:
        raise MeasurementError(f"{p}: no configurations")
    return np.array(out), jtypes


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
