"""The one reader of calibration tables: a header line, then one row per measurement.

Every measurement table kinchain calibrates from goes through `read_table` (files) or
`parse_table` (text): the pose tables of ``docs/calibration.md`` (one tool point per row,
optionally its orientation) and the observation tables of "More ways to measure" (several
markers per row, distances, planes, fixed points). One header check, one column map
(``ROLE=COLUMN[:UNIT]``), one set of unit rules and one row loop serve both, so that a
column's unit, a missing joint column or a bad field reads the same in every table:

- the joints: the robot's joint names (any order) or ``q1..qn``; revolute values in
  `angle_unit`, prismatic ones in `joint_length_unit` (ROS joint states are SI whatever unit
  a tracker exports in);
- lengths (``x, y, z``, markers ``x1 … zK``, ``sigma_pos``, ``sigma_posK``, ``distance``,
  ``cmd_x …``) in `length_unit`; ``sigma_rot`` in `angle_unit`; a column's own ``:UNIT`` wins;
- text columns (``pose_id``, ``type``, ``pair``, ``plane``, ``group``) are read as they are.

Which table it is comes from its columns: a ``type`` column, or markers beyond the first
and no single tool point ``x, y, z``, make an observation table (`Observations`); otherwise
it is a pose table (`Measurements`), whose other columns are listed unused. A quantity that only one kind can use (an
orientation, ``pose_id``, measured torques on an observation table) is refused with the reason,
never dropped. Every bad row is reported with its line; nothing is skipped silently.
"""

from __future__ import annotations

import difflib
import io
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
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
from kinchain._validation import ANGLE_UNITS, LENGTH_UNITS, FloatArray, KinchainError
from kinchain.calibration.measurements import (
    ANGLE_ROLES,
    CMD_POS,
    CMD_QUAT,
    LENGTH_ROLES,
    MAX_ROWS,
    QUAT_COLS,
    ROLES,
    ROT_COLS,
    UNIT_TOL,
    MeasurementError,
    Measurements,
)
from kinchain.calibration.observations import (
    DistanceRows,
    FixedPointRows,
    Observations,
    PlaneRows,
    PointRows,
)
from kinchain.lie.coords import matrix_from_quat
from kinchain.lie.so3 import normalize

__all__ = [
    "OBSERVATION_TYPES",
    "is_observation_table",
    "parse_column_map",
    "parse_measurements",
    "parse_table",
    "read_configurations",
    "read_measurements",
    "read_observations",
    "read_table",
]

_QCOL = re.compile(r"^q(\d+)$")
_MARKER = re.compile(r"^([xyz])([0-9]+)$")
_MARKER_SIGMA = re.compile(r"^sigma_pos([0-9]+)$")
#: The row types of an observation table (its ``type`` column; ``point`` where empty).
OBSERVATION_TYPES = ("point", "distance", "plane", "fixed")
#: Columns that only an observation table has (any of them makes one).
OBSERVATION_ROLES = ("type", "pair", "distance", "plane", "group")
#: Columns read as text, not numbers.
TEXT_ROLES = ("pose_id", "direction", "type", "pair", "plane", "group")
#: Quantities of a pose table that an observation table cannot carry.
POSE_ONLY_ROLES = (*QUAT_COLS, *ROT_COLS, "sigma_rot", "pose_id", "direction", "cycle", "time", *CMD_POS, *CMD_QUAT)


def _is_quantity(role: str) -> bool:
    """Whether `role` names a measured quantity (not a joint) that some table reads."""
    return role in ROLES or role in OBSERVATION_ROLES or bool(_MARKER.match(role) or _MARKER_SIGMA.match(role))


def parse_column_map(spec: str | Mapping[str, str] | None) -> dict[str, tuple[str, str | None]]:
    """``{role: (column, unit or None)}`` from ``"x=x1,y=y1,z=z1,sigma_pos=std:mm"`` or a dict.

    A role is a measured quantity (``x``, ``y``, ``z``, ``qw`` …, ``sigma_pos``, ``sigma_rot``,
    ``pose_id``, ``cmd_x`` …, the markers ``x1 … zK``, ``type``, ``pair``, ``distance``,
    ``plane``, ``group``) or a joint (its name or ``q1`` …); ``:unit`` after the column name
    gives that column's own unit (``m``, ``mm``, ``cm``, ``in``, ``rad``, ``deg``).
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


# ------------------------------------------------------------------------------ entry points
def read_table(
    path: str | os.PathLike[str],
    robot: Any = None,
    *,
    n_joints: int | None = None,
    columns: str | Mapping[str, str] | None = None,
    length_unit: str = "m",
    angle_unit: str = "rad",
    joint_length_unit: str = "m",
    planes: Mapping[str, tuple[Any, float]] | None = None,
    fixed_points: Mapping[str, Any] | None = None,
    sigma: float = 1e-4,
    unknown_scale: bool = False,
) -> Measurements | Observations:
    """Read a calibration table: `Measurements` for a pose table, `Observations` for an
    observation table (which it is comes from the columns, see the module docstring).

    Parameters
    ----------
    path : path
        The file: a text table (comma, semicolon, tab or white-space separated, UTF-8 with or
        without BOM), or Parquet / Arrow IPC (``.parquet``, ``.arrow``, ``.feather``; a
        directory of Parquet files is one table), whose data row k is "line k" in messages.
    robot : Chain, DHRobot or KinematicModel, optional
        Gives the joint names (the joint columns may carry them, in any order, or be
        ``q1..qn``) and the joint types (for the units of joint values).
    n_joints : int, optional
        Without `robot`: the number of joint columns ``q1..qn`` expected.
    columns : str or dict, optional
        Which column holds which quantity, e.g. ``"x=x1,y=y1,z=z1,sigma_pos=marker_std_mm:mm"``
        (see `parse_column_map`). Columns that nothing uses are listed in ``unused_columns``.
    length_unit : {"m", "mm", "cm", "in"}
        Unit of every measured length (positions, markers, distances, σ's) in the file.
    angle_unit : {"rad", "deg"}
        Unit of revolute joint values and ``sigma_rot``.
    joint_length_unit : {"m", "mm", "cm", "in"}
        Unit of prismatic joint values (default m).
    planes : dict, optional
        Known planes ``id -> (n, c)`` (``nᵀ p = c`` in the measurement frame, `length_unit`)
        of an observation table's plane rows; the others are estimated.
    fixed_points : dict, optional
        Known fixed points ``id -> (x, y, z)`` (the measurement frame, `length_unit`) of the
        fixed rows' groups (a socket the tracker measured); the others are estimated.
    sigma : float
        σ (m) of an observation row without its own (``sigma_pos``, ``sigma_posK``).
    unknown_scale : bool
        Distances carry an unknown common scale (a ballbar of unknown length).

    Raises `MeasurementError` naming the file and the line of every bad row.
    """
    p = str(path)
    options = dict(robot=robot, n_joints=n_joints, columns=columns, length_unit=length_unit, angle_unit=angle_unit,
                   joint_length_unit=joint_length_unit, planes=planes, fixed_points=fixed_points, sigma=sigma,
                   unknown_scale=unknown_scale)
    from kinchain._columnar import is_columnar, text_lines

    if is_columnar(p):
        # Parquet/Arrow (a file or a dataset directory): its rows as a text table's lines, the
        # header line 0 and data row k line k
        with _as_measurement_error():
            return _parse(text_lines(p), p, **options)
    with _as_measurement_error():
        fh = open_table(p)
    try:
        with _as_measurement_error():
            return _parse(table_lines(fh, p), p, **options)
    finally:
        fh.close()


def parse_table(text: str, source: str = "<string>", robot: Any = None, **options: Any) -> Measurements | Observations:
    """`read_table` of table text; `source` names it in messages (options as `read_table`)."""
    with _as_measurement_error():
        return _parse(table_lines(io.StringIO(text), source), source, robot=robot, **options)


def read_measurements(path: str | os.PathLike[str], robot: Any = None, **options: Any) -> Measurements:
    """`read_table` of a pose table (`Measurements`); an observation table is refused with the
    reason (read it with `read_table` or `read_observations`). Options as `read_table`."""
    return _as_poses(read_table(path, robot, **options), str(path))


def parse_measurements(text: str, source: str = "<string>", **options: Any) -> Measurements:
    """`read_measurements` of table text; `source` names it in messages."""
    return _as_poses(parse_table(text, source, **options), source)


def read_observations(path: str | os.PathLike[str], robot: Any = None, **options: Any) -> Observations:
    """`read_table` as observations: an observation table as it is, a pose table without
    orientations as marker-1 point rows. Options as `read_table`."""
    data = read_table(path, robot, **options)
    if isinstance(data, Observations):
        return data
    if data.rotation is not None:
        raise MeasurementError(
            f"{path}: a table of full poses (orientation columns) is not an observation table; "
            "read it with read_table or read_measurements"
        )
    rows = PointRows(q=data.q, points=data.position[:, None, :],
                     sigma=options.get("sigma", 1e-4) if data.sigma_pos is None else data.sigma_pos[:, None],
                     lines=data.lines, payload=data.payload)
    return Observations(points=rows, source=data.source, unused_columns=data.unused_columns,
                        units=data.units, separator=data.separator)


def is_observation_table(header: Sequence[str], mapping: Mapping[str, Any]) -> bool:
    """Whether a table with this header (and column map) is an observation table: a ``type``
    column, or markers beyond the first and no single tool point ``x, y, z``."""
    names = [*mapping, *(h for h in header if h not in {c for c, _ in mapping.values()})]
    if "type" in names:
        return True
    return "x" not in names and any(int(m.group(2)) >= 2 for r in names if (m := _MARKER.match(r)))


def _as_poses(data: Measurements | Observations, source: str) -> Measurements:
    if isinstance(data, Measurements):
        return data
    raise MeasurementError(
        f"{source}: an observation table ({', '.join(data.kinds)}), not a table of poses; "
        "read it with read_table or read_observations"
    )


@contextmanager
def _as_measurement_error() -> Iterator[None]:
    """Table errors of the shared reader become `MeasurementError` (same text and rows)."""
    try:
        yield
    except MeasurementError:
        raise
    except TableError as exc:
        raise MeasurementError(str(exc), exc.errors) from None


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
            other = [h for h in header if not _is_quantity(h) and not h.startswith("tau_")]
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


# ------------------------------------------------------------------------------ the reader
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
    planes: Mapping[str, tuple[Any, float]] | None = None,
    fixed_points: Mapping[str, Any] | None = None,
    sigma: float = 1e-4,
    unknown_scale: bool = False,
) -> Measurements | Observations:
    for name, unit, table in (
        ("length_unit", length_unit, LENGTH_UNITS),
        ("angle_unit", angle_unit, ANGLE_UNITS),
        ("joint_length_unit", joint_length_unit, LENGTH_UNITS),
    ):
        if unit not in table:
            raise KinchainError(f"expected `{name}` in {', '.join(table)}, got {unit!r}")
    if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma > 0):
        raise KinchainError(f"expected `sigma` > 0 (m), got {sigma!r}")
    mapping = parse_column_map(columns)
    header_line, sep, header = read_header(lines, source, "no header line (expected columns q1..qn, x, y, z, ...)")
    where = f"{source}: line {header_line} (header)"
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise MeasurementError(f"{where}: duplicate column(s) {dup}")
    jnames, jtypes = _joint_info(robot, n_joints, header, where)

    # ---- which column holds which role: role -> (column index, the column's own unit)
    used: dict[str, tuple[int, str | None]] = {}
    for role, (col, own) in mapping.items():
        if not _is_quantity(role) and role not in jnames and not _QCOL.match(role):
            raise MeasurementError(
                f"{where}: `columns` maps unknown quantity {role!r}; known: {', '.join(ROLES)}, the markers "
                f"x1..zK, {', '.join(OBSERVATION_ROLES)} and the joints ({', '.join(jnames)} or q1..q{len(jnames)})"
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
        used[key] = (header.index(col), own)
    mapped_cols = {c for c, _ in used.values()}
    if not all(j in used for j in jnames):
        free_header = [h if i not in mapped_cols else "\0" for i, h in enumerate(header)]
        idx = joint_columns(free_header, jnames, where)
        for j, c in zip(jnames, idx, strict=True):
            used.setdefault(j, (c, None))
    # ---- which kind of table: a `type` column, or several markers without a single tool point
    # (x, y, z, in the file or mapped), make an observation table; its own columns (pair,
    # distance, plane, group) elsewhere are not read (listed unused), and a pose table reads
    # no marker beyond the first (`--columns x=x1,...` picks marker 1 of a marker table)
    named = [*mapping, *(h for i, h in enumerate(header) if i not in mapped_cols)]
    single = "x" in named
    observation = "type" in named or (not single and any(
        int(m.group(2)) >= 2 for r in named if (m := _MARKER.match(r))))
    for i, h in enumerate(header):
        if h in used or i in mapped_cols or not _is_quantity(h):
            continue
        if not observation and (h in OBSERVATION_ROLES or (single and (_MARKER.match(h) or _MARKER_SIGMA.match(h)))):
            continue
        used[h] = (i, None)
    tau_cols = [f"tau_{j}" for j in jnames]
    have_tau = [c for c in tau_cols if c in header]
    if have_tau and len(have_tau) != len(tau_cols):
        missing = [c for c in tau_cols if c not in header]
        raise MeasurementError(f"{where}: measured torques need a column for every joint; missing {missing}")
    for tc in have_tau:
        used[tc] = (header.index(tc), None)

    if observation:
        pose_only = [header[used[r][0]] for r in (*POSE_ONLY_ROLES, *tau_cols) if r in used]
        if pose_only:
            raise MeasurementError(
                f"{where}: column(s) {pose_only} belong to a table of poses (one tool point per row, no "
                "type column); an observation table (markers, distances, planes, fixed points) cannot use them"
            )
        if "x" in used and "x1" in used:
            raise MeasurementError(f"{where}: both x, y, z and x1, y1, z1 name marker 1; keep one")
        # one marker under the pose table's names is marker 1; sigma_pos is every marker's σ
        for ax in ("x", "y", "z"):
            if ax in used:
                used[f"{ax}1"] = used.pop(ax)
    else:
        obs_only = [r for r in OBSERVATION_ROLES if r in mapping]
        if obs_only:
            raise MeasurementError(
                f"{where}: `columns` maps {obs_only}, which only an observation table (with a `type` column) reads"
            )
        # a pose table may name its one point x1, y1, z1
        for ax in ("x", "y", "z", "sigma_pos"):
            if f"{ax}1" in used and ax not in used:
                used[ax] = used.pop(f"{ax}1")
        _check_roles(used, where)

    # ---- the factor to SI and the unit of every used column
    factors: dict[str, float] = {}
    units: dict[str, str] = {}
    for role, (c, own) in used.items():
        if role in TEXT_ROLES:
            if own is not None:
                raise MeasurementError(f"{where}: {role} is text and has no unit (got :{own})")
            continue
        factors[role], u = _unit(role, own, jnames, jtypes, length_unit, angle_unit, joint_length_unit, where)
        units[header[c]] = f"{role} [{u}]" if role != header[c] else f"[{u}]"
    taken = {c for c, _ in used.values()}
    unused = tuple(h for i, h in enumerate(header) if i not in taken)

    # ---- the rows: fields split and counted, numbers parsed where the row's kind needs them
    cells = _Cells(header, sep, used, factors)
    rows: list[tuple[int, list[str]]] = []
    for lineno, text in lines:
        if len(rows) + len(cells.errors) >= MAX_ROWS:
            raise MeasurementError(f"{source}: more than {MAX_ROWS:,} data rows (the limit of a measurement file)")
        try:
            fields = split_fields(text, sep)
        except KinchainError as exc:
            cells.errors.append((lineno, str(exc)))
            continue
        if len(fields) != len(header):
            cells.errors.append((lineno, f"expected {len(header)} columns, got {len(fields)}"))
            continue
        rows.append((lineno, fields))
    if not rows and not cells.errors:
        raise MeasurementError(f"{source}: no data rows after the header (line {header_line})")
    extra = {"unused_columns": unused, "units": units, "separator": SEPARATOR_NAMES[sep]}
    if observation:
        return _observations(rows, cells, jnames, source, header_line, where, planes=planes,
                             fixed_points=fixed_points, sigma=sigma,
                             unknown_scale=unknown_scale, length_factor=LENGTH_UNITS[length_unit], **extra)
    return _poses(rows, cells, jnames, tau_cols if have_tau else None, source, **extra)


def _unit(
    role: str, unit: str | None, jnames: list[str], jtypes: list[str],
    length_unit: str, angle_unit: str, joint_length_unit: str, where: str,
) -> tuple[float, str]:
    """The factor to SI and the unit name of the column that holds `role`."""
    joint_length = False
    if role in jnames:
        kind = "length" if jtypes[jnames.index(role)] == "prismatic" else "angle"
        joint_length = kind == "length"
    elif role in LENGTH_ROLES or role == "distance" or _MARKER.match(role) or _MARKER_SIGMA.match(role):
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


class _Cells:
    """The numbers of the used columns, parsed (and scaled to SI) where a row needs them, each
    bad field an error with its line and column."""

    def __init__(self, header: list[str], sep: str | None, used: Mapping[str, tuple[int, str | None]],
                 factors: Mapping[str, float]) -> None:
        self.header, self.sep, self.used, self.factors = header, sep, used, factors
        self.errors: list[tuple[int, str]] = []

    def text(self, fields: list[str], role: str) -> str:
        return fields[self.used[role][0]]

    def number(self, fields: list[str], role: str, lineno: int, *, empty_ok: bool = False) -> float:
        """The value of `role` in SI; NaN (and an error unless `empty_ok` and empty) if bad."""
        c = self.used[role][0]
        f = fields[c]
        if empty_ok and f == "":
            return math.nan
        try:
            return parse_float(f, self.sep) * self.factors[role]
        except ValueError:
            self.errors.append((lineno, f"column {self.header[c]!r}: {number_error(f, self.sep)}"))
            return math.nan

    def numbers(self, fields: list[str], roles: Sequence[str], lineno: int) -> list[float]:
        return [self.number(fields, r, lineno) for r in roles]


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


# ------------------------------------------------------------------------------ pose tables
def _poses(
    rows: list[tuple[int, list[str]]], cells: _Cells, jnames: list[str], tau_cols: list[str] | None,
    source: str, **extra: Any,
) -> Measurements:
    used = cells.used
    numeric = [r for r in used if r not in TEXT_ROLES]
    vals, line_nos, pose_ids, ways = [], [], [], []
    for lineno, fields in rows:
        before = len(cells.errors)
        v = cells.numbers(fields, numeric, lineno)
        if len(cells.errors) > before:
            del cells.errors[before + 1:]  # one message a row: its first bad field
            continue
        vals.append(v)
        line_nos.append(lineno)
        if "pose_id" in used:
            pose_ids.append(cells.text(fields, "pose_id"))
        if "direction" in used:
            ways.append(cells.text(fields, "direction"))
    errors = cells.errors
    vals_arr = np.array(vals, dtype=float).reshape(len(vals), len(numeric))
    pos_of = {role: k for k, role in enumerate(numeric)}
    lines_arr = np.array(line_nos, dtype=int)

    def take(names: Sequence[str]) -> FloatArray:
        return vals_arr[:, [pos_of[c] for c in names]]

    rotation = None
    if all(c in used for c in QUAT_COLS):
        quat = take(QUAT_COLS)
        norm = np.linalg.norm(quat, axis=1)
        for kk in np.flatnonzero(np.abs(norm - 1.0) > UNIT_TOL):
            errors.append((int(lines_arr[kk]),
                           f"quaternion (qw, qx, qy, qz) has norm {norm[kk]:.9g}, expected 1 (within {UNIT_TOL:g})"))
        quat = np.where(norm[:, None] > 0, quat / np.where(norm > 0, norm, 1)[:, None], [1.0, 0, 0, 0])
        rotation = matrix_from_quat(quat, normalize=True)
    elif all(c in used for c in ROT_COLS):
        R = take(ROT_COLS).reshape(-1, 3, 3)
        err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(R)
        for kk in np.flatnonzero((err > UNIT_TOL) | (det < 0)):
            errors.append((int(lines_arr[kk]),
                           f"R11..R33 is not a rotation matrix (|RᵀR − I| = {err[kk]:.3g}, det = {det[kk]:.6g})"))
        rotation = normalize(np.where((det > 0)[:, None, None], R, np.eye(3)))
    if "cycle" in used:
        cyc = vals_arr[:, pos_of["cycle"]]
        for kk in np.flatnonzero(cyc != np.round(cyc)):
            errors.append((int(lines_arr[kk]), f"column {cells.header[used['cycle'][0]]!r}: expected an integer cycle "
                           f"number, got {cyc[kk]:g}"))
    for key in ("sigma_pos", "sigma_rot"):
        if key in used:
            sv = vals_arr[:, pos_of[key]]
            for kk in np.flatnonzero(~(sv > 0)):
                errors.append((int(lines_arr[kk]), f"column {cells.header[used[key][0]]!r}: expected a standard "
                               f"deviation > 0, got {sv[kk] / cells.factors[key]:g}"))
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
        pose_id=tuple(pose_ids) if "pose_id" in used else None,
        direction=tuple(ways) if "direction" in used else None,
        cycle=vals_arr[:, pos_of["cycle"]].astype(int) if "cycle" in used else None,
        time=vals_arr[:, pos_of["time"]] if "time" in used else None,
        cmd_position=take(CMD_POS) if all(c in used for c in CMD_POS) else None,
        cmd_rotation=cmd_rot,
        lines=lines_arr,
        source=source,
        payload=vals_arr[:, pos_of["payload"]] if "payload" in used else None,
        torque=take(tau_cols) if tau_cols else None,
        **extra,
    )


# ------------------------------------------------------------------------------ observation tables
def _observations(
    rows: list[tuple[int, list[str]]], cells: _Cells, jnames: list[str], source: str, header_line: int,
    where: str, *, planes: Mapping[str, tuple[Any, float]] | None, fixed_points: Mapping[str, Any] | None,
    sigma: float, unknown_scale: bool,
    length_factor: float, **extra: Any,
) -> Observations:
    used, errors = cells.used, cells.errors
    K = max([int(m.group(2)) for r in used if (m := _MARKER.match(r))], default=0)
    for k in range(1, K + 1):
        miss = [f"{c}{k}" for c in "xyz" if f"{c}{k}" not in used]
        if miss:
            raise MeasurementError(f"{where}: marker {k} lacks column(s) {miss}")
    by_type: dict[str, list[tuple[int, list[str]]]] = {t: [] for t in OBSERVATION_TYPES}
    for lineno, fields in rows:
        t = (cells.text(fields, "type").strip().lower() if "type" in used else "") or "point"
        if t not in OBSERVATION_TYPES:
            errors.append((lineno, f"type {t!r}: expected one of {', '.join(OBSERVATION_TYPES)}"))
            continue
        by_type[t].append((lineno, fields))

    def row_sigma(fields: list[str], lineno: int) -> float:
        """A distance/plane/fixed row's σ: its ``sigma_pos`` where given, else `sigma`."""
        if "sigma_pos" in used and cells.text(fields, "sigma_pos") != "":
            return _positive(cells, fields, "sigma_pos", lineno)
        return sigma

    def need(role: str, what: str) -> None:
        if role not in used:
            raise MeasurementError(f"{where}: {what} rows need a {role!r} column")

    parts: dict[str, Any] = {}
    if by_type["point"]:
        if K == 0:
            raise MeasurementError(f"{where}: point rows but no marker columns x1, y1, z1 …")
        q, P, S, ln, pay = [], [], [], [], []
        for lineno, fields in by_type["point"]:
            q.append(cells.numbers(fields, jnames, lineno))
            if "payload" in used:
                pay.append(cells.number(fields, "payload", lineno))
            pts, sg = [], []
            for k in range(1, K + 1):
                raw = [cells.text(fields, f"{c}{k}") for c in "xyz"]
                if any(v == "" for v in raw) and not all(v == "" for v in raw):
                    errors.append((lineno, f"marker {k} has some but not all of x{k}, y{k}, z{k}"))
                pts.append([cells.number(fields, f"{c}{k}", lineno, empty_ok=True) for c in "xyz"])
                own = f"sigma_pos{k}" if f"sigma_pos{k}" in used else "sigma_pos" if "sigma_pos" in used else None
                if own is not None and cells.text(fields, own) != "":
                    sg.append(_positive(cells, fields, own, lineno))
                else:
                    sg.append(sigma)
            if all(cells.text(fields, f"{c}{k}") == "" for k in range(1, K + 1) for c in "xyz"):
                errors.append((lineno, "the row sees no marker (every marker field is empty)"))
            P.append(pts)
            S.append(sg)
            ln.append(lineno)
        if not errors:
            parts["points"] = PointRows(q=np.array(q), points=np.array(P), sigma=np.array(S),
                                        lines=np.array(ln), payload=np.array(pay) if pay else None)
    if by_type["distance"]:
        need("pair", "distance")
        need("distance", "distance")
        pairs: dict[str, list[tuple[int, list[str]]]] = {}
        for lineno, fields in by_type["distance"]:
            pairs.setdefault(cells.text(fields, "pair"), []).append((lineno, fields))
        qa, qb, d, sd, ln = [], [], [], [], []
        for pid, members in pairs.items():
            if len(members) != 2:
                errors.append((members[0][0], f"pair {pid!r} has {len(members)} rows, expected 2"))
                continue
            (la, fa), (lb, fb) = members
            qa.append(cells.numbers(fa, jnames, la))
            qb.append(cells.numbers(fb, jnames, lb))
            given = [(lx, fx) for lx, fx in members if cells.text(fx, "distance") != ""]
            if not given:
                errors.append((la, f"pair {pid!r}: neither row gives the distance"))
                d.append(math.nan)
            else:
                vals = [cells.number(fx, "distance", lx) for lx, fx in given]
                if len(vals) == 2 and np.isfinite(vals).all() and vals[0] != vals[1]:
                    errors.append((lb, f"pair {pid!r}: its rows give different distances ({vals[0]:g}, {vals[1]:g} m)"))
                d.append(vals[0])
            sd.append(row_sigma(fa, la))
            ln.append(la)
        if not errors:
            parts["distances"] = DistanceRows(q_a=np.array(qa), q_b=np.array(qb), distance=np.array(d),
                                              sigma=np.array(sd), unknown_scale=unknown_scale, lines=np.array(ln))
    for kind, role, what in (("plane", "plane", "the plane's id"), ("fixed", "group", "the socket's id")):
        members = by_type[kind]
        if not members:
            continue
        if role not in used:
            raise MeasurementError(f"{where}: {kind} rows need a {role!r} column ({what})")
        q, ids, sd, ln = [], [], [], []
        for lineno, fields in members:
            q.append(cells.numbers(fields, jnames, lineno))
            ident = cells.text(fields, role)
            if ident == "":
                errors.append((lineno, f"column {role!r}: empty ({what})"))
            ids.append(ident)
            sd.append(row_sigma(fields, lineno))
            ln.append(lineno)
        if errors:
            continue
        if kind == "plane":
            known = {k: (n, float(c) * length_factor) for k, (n, c) in dict(planes or {}).items()}
            parts["planes"] = PlaneRows(q=np.array(q), plane=tuple(ids), sigma=np.array(sd), known=known,
                                        lines=np.array(ln))
        else:
            known_p = {k: np.asarray(P, dtype=float) * length_factor for k, P in dict(fixed_points or {}).items()}
            parts["fixed"] = FixedPointRows(q=np.array(q), group=tuple(ids), sigma=np.array(sd), lines=np.array(ln),
                                            known=known_p)
    if errors:
        raise _bad_rows(source, errors)
    if not parts:
        raise MeasurementError(f"{source}: no data rows after the header (line {header_line})")
    return Observations(**parts, source=source, **extra)


def _positive(cells: _Cells, fields: list[str], role: str, lineno: int) -> float:
    """A σ field: a number > 0 (an error with its line otherwise)."""
    v = cells.number(fields, role, lineno)
    if np.isfinite(v) and not v > 0:
        cells.errors.append((lineno, f"column {cells.header[cells.used[role][0]]!r}: expected a standard deviation "
                             f"> 0, got {v / cells.factors[role]:g}"))
    return v


# ------------------------------------------------------------------------------ configurations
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
