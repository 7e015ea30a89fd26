"""Robot description files (TOML or YAML) that a person can write by hand and read back exactly.

The format follows the suffix: ``.toml`` (read with the standard library), ``.yaml``/``.yml``
(the same schema in YAML, read with PyYAML: ``pip install 'kinchain[yaml]'``). Two kinds,
told apart by ``kind``; the schema is documented in the README. A DH file in TOML::

    kind = "dh"
    name = "my_arm"
    convention = "modified"          # required: "modified" (Craig) or "standard"
    base = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]   # optional T_s0
    tool = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.107], [0, 0, 0, 1]]  # optional T_nb

    [[joints]]
    name = "j1"                      # optional, default joint1, joint2, ...
    type = "revolute"                # or "prismatic"; default revolute
    a = 0.0                          # m   (a_{i-1} in the modified convention)
    alpha = 0.0                      # rad (alpha_{i-1} in the modified convention)
    d = 0.333                        # m
    theta = 0.0                      # rad, offset added to the joint variable
    limits = [-2.9, 2.9]             # optional, rad or m

Units: SI (m, rad) unless the file says otherwise at the top level, for the whole file:
``length_unit = "mm"`` (or ``"m"``, ``"cm"``, ``"in"``) and ``angle_unit = "deg"`` (or
``"rad"``), e.g. for a datasheet table. Lengths are a, d, the translations of base, tool, M,
measurement_frame, marker_frame and
link_home, the PoE ``point``, the v part of a revolute ``screw`` and the limits of prismatic
joints; angles are alpha, theta and the limits of revolute joints; ``pitch`` is in length per
angle unit; directions (``axis``, the ω of a screw, a prismatic screw) and rotation blocks have
none. Values are converted to m and rad on reading (`UNIT_FIELDS` lists them), so a `Chain` or
`DHRobot` is always SI; `read_units` tells the units a file states.

A calibrated DH table (``kinchain calibrate -o``) may carry its measurement setup apart from
the robot's geometry: ``measurement_frame`` (4x4, ``T_ms``: the robot's base frame in the frame
the measurements were taken in, e.g. the motion-capture frame) and ``marker_frame`` (4x4,
``T_bm``: the measured marker or target in the tool frame). ``base`` and ``tool`` are then the
robot's own (what `kinchain.load`, ``patch-urdf`` and ``compensate`` use); ``evaluate`` scores
measurements with ``measurement_frame · T_sb(q) · marker_frame``. A table without them (written
before they existed, or by hand) is read as before: its base is in whatever frame it was made.

A PoE file has ``kind = "poe"``, ``M = [[...4 rows...]]`` and per joint either
``screw = [wx, wy, wz, vx, vy, vz]`` or ``axis = [...]`` with ``point = [...]`` (and optional
``pitch``) for a revolute joint / ``axis`` alone for a prismatic one, plus optional
``link_home`` (4x4) and, for gravity torques, ``mass`` (kg) and ``com`` (its centre, a length,
in the link frame after the joint). Floats are written with ``repr`` so that save -> load is exact, in
both formats. The same DH file in YAML::

    kind: dh
    name: "my_arm"
    convention: modified
    joints:
      - name: "j1"
        type: revolute
        a: 0.0
        alpha: 0.0
        d: 0.333
        theta: 0.0
        limits: [-2.9, 2.9]
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from kinchain._atomic import write_atomic
from kinchain._optional import require
from kinchain._validation import ANGLE_UNITS, LENGTH_UNITS, KinchainError
from kinchain.kinematics.chain import JOINT_TYPES, Chain
from kinchain.kinematics.dh import CONVENTIONS, DHRobot
from kinchain.kinematics.gravity import combine_masses
from kinchain.kinematics.hayati import HayatiRobot
from kinchain.lie.se3 import screw_axis

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "ANGLE_UNITS",
    "LENGTH_UNITS",
    "YAML_SUFFIXES",
    "dumps_description",
    "load_description",
    "loads_description",
    "read_units",
    "save_description",
]

#: Suffixes read and written as YAML; every other description file is TOML.
YAML_SUFFIXES = (".yaml", ".yml")

_DH_FIELDS = {"name", "type", "a", "alpha", "beta", "d", "theta", "limits", "mass", "com", "compliance", "backlash"}
#: Joint fields of a calibrated DH table beyond geometry (`kinchain.kinematics.deflection`).
_DEFLECTION_FIELDS = ("mass", "com", "compliance", "backlash")
_POE_FIELDS = {"name", "type", "screw", "axis", "point", "pitch", "limits", "link_home", "mass", "com"}
_TOP = {"kind", "name", "convention", "base", "tool", "M", "joints", "format", "length_unit", "angle_unit",
        "gravity", "torque_smoothing", "markers", "measurement_frame", "marker_frame"}
#: Top-level fields of a calibrated DH table that hold its measurement setup apart from the
#: robot's geometry (`kinchain.kinematics.hayati.HayatiRobot.robot_frame`): 4x4 transforms.
_SETUP_FIELDS = ("measurement_frame", "marker_frame")

#: Which joint fields are lengths and which angles (limits: by the joint type; pitch: length
#: per angle; base, tool, M, link_home: their translation column).
UNIT_FIELDS = {"length": ("a", "d", "point", "com"), "angle": ("alpha", "theta", "beta")}


class DescriptionError(KinchainError):
    """A description file is malformed; the message names the file (with the line where it
    can be told, ``file:line:``), the joint and the field."""


class _Source(str):
    """The file name (as a str, for messages) carrying what finds line numbers: the TOML text,
    or the lines of the YAML keys recorded while parsing."""

    text: str
    yaml_lines: dict[tuple[int | None, str | None], int] | None

    def __new__(cls, path: str, text: str, yaml_lines: dict[tuple[int | None, str | None], int] | None = None
                ) -> _Source:
        obj = super().__new__(cls, path)
        obj.text = text
        obj.yaml_lines = yaml_lines
        return obj

    def line_of(self, joint: int | None, field: str | None) -> int | None:
        if self.yaml_lines is None:  # TOML: index the lines once (a lookup per field stays O(1))
            self.yaml_lines = _toml_lines(self.text)
        return self.yaml_lines.get((joint, field), self.yaml_lines.get((joint, None)))


def _toml_lines(text: str) -> dict[tuple[int | None, str | None], int]:
    """The 1-based lines of the keys of a TOML description, as `_parse_yaml` gives them for
    YAML: ``(None, key)`` at the top, ``(i, key)`` in the i-th [[joints]] table, ``(i, None)``
    for its header; one pass over the text (what `_line` finds, for every key at once)."""
    out: dict[tuple[int | None, str | None], int] = {}
    joint: int | None = None
    in_other = False
    key = re.compile(r"^\s*[\"']?([^\"'=\s]+)[\"']?\s*=")
    for k, line in enumerate(text.splitlines()):
        if _JOINT_TABLE.match(line):
            joint = 0 if joint is None else joint + 1
            in_other = False
            out[(joint, None)] = k + 1
            continue
        if _TABLE.match(line):
            in_other = True
            continue
        m = key.match(line)
        if m and not in_other:
            out.setdefault((joint, m.group(1)), k + 1)
    return out


_TABLE = re.compile(r"^\s*\[")
_JOINT_TABLE = re.compile(r"^\s*\[\[\s*joints\s*\]\]")


def _line(text: str, joint: int | None, field: str | None) -> int | None:
    """1-based line of `field` (top level, or in the `joint`-th [[joints]] table), else of
    the joint's table header; None where it cannot be told (e.g. inline tables)."""
    lines = text.splitlines()
    if joint is None:
        start, header = 0, None
    else:
        heads = [k for k, line in enumerate(lines) if _JOINT_TABLE.match(line)]
        if joint >= len(heads):
            return None
        start = header = heads[joint]
    end = next((k for k in range(start + (joint is not None), len(lines))
                if _TABLE.match(lines[k])), len(lines))
    if field is not None:
        key = re.compile(rf"^\s*[\"']?{re.escape(field)}[\"']?\s*=")
        for k in range(start, end):
            if key.match(lines[k]):
                return k + 1
    return None if header is None else header + 1


def _where(path: str, joint: int | None = None, jname: str | None = None, field: str | None = None) -> str:
    s = str.__str__(path)
    if isinstance(path, _Source) and (joint is not None or field is not None):
        line = path.line_of(joint, field)
        if line is not None:
            s += f":{line}"
    if joint is not None:
        s += f": joint {joint + 1}" + (f" ({jname!r})" if jname else "")
    if field is not None:
        s += f": field {field!r}"
    return s


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise DescriptionError(f"{where}: expected a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:  # a 400-digit integer
        digits = len(str(abs(v)))
        raise DescriptionError(f"{where}: expected a finite number, got an integer of {digits} digits") from None
    if not math.isfinite(x):
        raise DescriptionError(f"{where}: expected a finite number, got {v!r}")
    return x


def _vector(v: Any, n: int, where: str) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n:
        raise DescriptionError(f"{where}: expected a list of {n} numbers, got {v!r}")
    return np.array([_number(x, where) for x in v])


def _matrix(v: Any, where: str) -> np.ndarray:
    if not isinstance(v, list) or len(v) != 4:
        raise DescriptionError(f"{where}: expected a 4x4 transform as 4 rows of 4 numbers, got {v!r}")
    T = np.array([_vector(r, 4, where) for r in v])
    if np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise DescriptionError(f"{where}: expected the last row to be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise DescriptionError(f"{where}: expected a rotation in the upper-left 3x3 block (R^T R = I, det +1)")
    return T


def _limits(v: Any, where: str) -> list[float]:
    if not isinstance(v, list) or len(v) != 2:
        raise DescriptionError(f"{where}: expected [lower, upper], got {v!r}")
    lo, hi = (_float_or_none(x) for x in v)
    if lo is None or hi is None or math.isnan(lo) or math.isnan(hi) or lo > hi:
        raise DescriptionError(f"{where}: expected numbers with lower <= upper, got {v!r}")
    return [lo, hi]


#: Largest description accepted, in bytes (16 MiB: a 20000-joint chain takes about 3 MiB), and
#: the most nodes a YAML document may expand to through its aliases (``*name``), which is what
#: an "alias bomb" (a kilobyte that expands to gigabytes) inflates; a larger document is still
#: accepted when its aliases at most double it.
MAX_DESCRIPTION_BYTES = 16 * 1024 * 1024
MAX_YAML_NODES = 1_000_000


def _float_or_none(x: Any) -> float | None:
    """`x` as a float (an integer too large for one: ±inf), None if it is not a number."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    try:
        return float(x)
    except OverflowError:
        return math.copysign(math.inf, x)


def _units(data: dict[str, Any], path: str) -> tuple[str, str]:
    """The (length, angle) units a parsed description states (SI where it says nothing)."""
    out = []
    for key, table, default in (("length_unit", LENGTH_UNITS, "m"), ("angle_unit", ANGLE_UNITS, "rad")):
        u = data.get(key, default)
        if u not in table:
            raise DescriptionError(
                f"{_where(path, field=key)}: expected one of {', '.join(map(repr, table))}, got {u!r}"
            )
        out.append(u)
    return out[0], out[1]


def read_units(path: str | os.PathLike[str]) -> tuple[str, str]:
    """The units ``(length_unit, angle_unit)`` that a description file states, e.g.
    ``("mm", "deg")``; ``("m", "rad")`` where it states none."""
    p = str(path)
    text = _read_text(p)
    if description_format(p) == "toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise DescriptionError(f"{p}: invalid TOML: {exc}") from None
        src = _Source(p, text)
    else:
        data, lines = _parse_yaml(text, p)
        src = _Source(p, text, lines)
    return _units(data if isinstance(data, dict) else {}, src)


def _scale_translation(T: np.ndarray, factor: float) -> np.ndarray:
    if factor != 1.0:
        T = T.copy()
        T[:3, 3] *= factor
    return T


def load_description(path: str | os.PathLike[str], *, as_model: bool = False) -> Any:
    """Read a description file (TOML, or YAML for ``.yaml``/``.yml``); return a `DHRobot`
    (kind "dh"; the exact `Chain` for a table with a non-zero ``beta``), or a `Chain` (kind
    "poe"); with `as_model`, a DH file as the table itself, a
    `kinchain.kinematics.hayati.HayatiRobot` (which `kinchain.calibration.as_model` turns into
    the calibration's `KinematicModel`, β rows kept). Files over
    `MAX_DESCRIPTION_BYTES` are refused."""
    p = str(path)
    return loads_description(_read_text(p), p, fmt=description_format(p), as_model=as_model)


def _read_text(p: str) -> str:
    """The text of description file `p`, read with the size limit (one error naming it)."""
    if Path(p).exists() and not Path(p).is_file():  # a FIFO would block, /dev/zero never end
        raise DescriptionError(f"{p}: not a regular file")
    try:
        with open(p, "rb") as fh:
            raw = fh.read(MAX_DESCRIPTION_BYTES + 1)
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise DescriptionError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DescriptionError(f"{p}: cannot read: {exc}") from None
    if len(text) > MAX_DESCRIPTION_BYTES:
        raise DescriptionError(f"{p}: larger than the limit of {MAX_DESCRIPTION_BYTES} bytes")
    return text


def loads_description(text: str, path: str = "<string>", *, fmt: str = "toml", as_model: bool = False) -> Any:
    """Parse description text (see `load_description`); `path` is used in messages, `fmt` is
    ``"toml"`` or ``"yaml"``. A DH table may carry Hayati's ``beta`` per joint (modified
    convention): it then loads as the exact `Chain` (a `DHRobot` when every β is 0), or with
    `as_model` as the `kinchain.kinematics.hayati.HayatiRobot` (the table as data)."""
    if len(text) > MAX_DESCRIPTION_BYTES:
        raise DescriptionError(f"{path}: larger than the limit of {MAX_DESCRIPTION_BYTES} bytes")
    if fmt == "toml":
        path = _Source(path, text)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise DescriptionError(f"{path}: invalid TOML: {exc}") from None
        except RecursionError:
            raise DescriptionError(f"{path}: invalid TOML: arrays or tables nest too deeply") from None
        except ValueError as exc:  # e.g. an integer past Python's digit limit
            raise DescriptionError(f"{path}: invalid TOML: {exc}") from None
    elif fmt == "yaml":
        data, lines = _parse_yaml(text, path)
        path = _Source(path, text, lines)
    else:
        raise KinchainError(f"expected `fmt` to be 'toml' or 'yaml', got {fmt!r}")
    if not isinstance(data, dict):
        raise DescriptionError(f"{path}: expected a mapping of fields (kind, name, joints, ...) at the top level")
    unknown = set(data) - _TOP
    if unknown:
        raise DescriptionError(f"{path}: unknown top-level field(s) {sorted(unknown)}; allowed: {sorted(_TOP)}")
    lunit, aunit = _units(data, path)
    lf, af = LENGTH_UNITS[lunit], ANGLE_UNITS[aunit]
    kind = data.get("kind")
    if kind not in ("dh", "poe"):
        raise DescriptionError(f"{_where(path, field='kind')}: expected \"dh\" or \"poe\", got {kind!r}")
    name = data.get("name", Path(path).stem)
    if not isinstance(name, str):
        raise DescriptionError(f"{_where(path, field='name')}: expected a string, got {name!r}")
    joints = data.get("joints")
    if not isinstance(joints, list) or not joints or not all(isinstance(j, dict) for j in joints):
        raise DescriptionError(f"{path}: expected at least one joint ([[joints]] table in TOML, joints: list in YAML)")
    names, types, limits = [], [], []
    any_limits = False
    allowed = _DH_FIELDS if kind == "dh" else _POE_FIELDS
    for i, j in enumerate(joints):
        jn = j.get("name", f"joint{i + 1}")
        if not isinstance(jn, str):
            raise DescriptionError(f"{_where(path, i, None, 'name')}: expected a string, got {jn!r}")
        extra = set(j) - allowed
        if extra:
            raise DescriptionError(
                f"{_where(path, i, jn)}: unknown field(s) {sorted(extra)}; allowed: {sorted(allowed)}"
            )
        t = j.get("type", "revolute")
        if t not in JOINT_TYPES:
            raise DescriptionError(f"{_where(path, i, jn, 'type')}: expected one of {JOINT_TYPES}, got {t!r}")
        names.append(jn)
        types.append(t)
        if "limits" in j:
            any_limits = True
            limits.append(_limits(j["limits"], _where(path, i, jn, "limits")))
        else:
            limits.append([-math.inf, math.inf])
    if len(set(names)) != len(names):
        seen: set[str] = set()
        dups = {n for n in names if n in seen or seen.add(n)}  # type: ignore[func-returns-value]
        raise DescriptionError(f"{path}: duplicate joint names {sorted(dups)}")
    lim = None
    if any_limits:  # revolute limits are angles, prismatic ones lengths
        lim = np.array(limits) * np.where(np.array(types) == "revolute", af, lf)[:, None]
    try:
        if kind == "dh":
            return _load_dh(data, joints, names, types, lim, name, path, lf, af, as_model)
        if as_model:
            raise DescriptionError(f"{path}: expected kind = \"dh\" for a DH model, got \"poe\"")
        return _load_poe(data, joints, names, types, lim, name, path, lf, af)
    except DescriptionError:
        raise
    except KinchainError as exc:
        raise DescriptionError(f"{path}: {exc}") from None


def _load_dh(data: dict[str, Any], joints: list[dict[str, Any]], names: list[str], types: list[str],
             lim: np.ndarray | None, name: str, path: str, lf: float = 1.0, af: float = 1.0,
             as_model: bool = False) -> Any:
    extra = {"M"} & set(data)
    if extra:
        raise DescriptionError(f"{path}: field 'M' belongs to kind = \"poe\", not \"dh\"")
    conv = data.get("convention")
    if conv not in CONVENTIONS:
        raise DescriptionError(
            f"{_where(path, field='convention')}: required, expected \"modified\" or \"standard\", got {conv!r}"
        )
    cols: dict[str, list[float]] = {k: [] for k in ("a", "alpha", "d", "theta")}
    for i, j in enumerate(joints):
        for k in cols:
            if k not in j:
                raise DescriptionError(f"{_where(path, i, names[i], k)}: missing (a, alpha, d and theta are required)")
            unit = lf if k in UNIT_FIELDS["length"] else af
            cols[k].append(_number(j[k], _where(path, i, names[i], k)) * unit)
    base = _matrix(data["base"], _where(path, field="base")) if "base" in data else np.eye(4)
    tool = _matrix(data["tool"], _where(path, field="tool")) if "tool" in data else np.eye(4)
    base, tool = _scale_translation(base, lf), _scale_translation(tool, lf)
    beta = np.array(
        [_number(j.get("beta", 0.0), _where(path, i, names[i], "beta")) * af for i, j in enumerate(joints)]
    )
    top_fields = {"gravity", "torque_smoothing", "markers"} & set(data)
    deflect = any(k in j for j in joints for k in _DEFLECTION_FIELDS) or bool(top_fields)
    setup = {key: _scale_translation(_matrix(data[key], _where(path, field=key)), lf)
             for key in _SETUP_FIELDS if key in data}
    if any("beta" in j for j in joints) or deflect or setup:
        # Hayati's β (a calibrated table): T = Rot(x, α) Trans(x, a) Rot(y, β) Trans(z, d) Rot(z, φ)
        if conv != "modified":
            raise DescriptionError(
                f"{_where(path, field='convention')}: a 'beta' column, masses, compliance or backlash need \"modified\""
            )
        extra_fields = _deflection_fields(data, joints, names, path, lf) if deflect else {}
        table = HayatiRobot(a=np.array(cols["a"]), alpha=np.array(cols["alpha"]), beta=beta,
                            d=np.array(cols["d"]), theta=np.array(cols["theta"]),
                            hayati=tuple("beta" in j for j in joints), joint_types=tuple(types),
                            joint_names=tuple(names), limits=lim, base=base, tool=tool, name=name, **extra_fields,
                            measurement_frame=setup.get("measurement_frame"), marker_frame=setup.get("marker_frame"))
        if as_model:
            return table
        # a DHRobot when every β is 0, else the exact Chain: the robot in its own frame (the
        # measurement setup is for scoring measurements, `kinchain evaluate`)
        return table.to_robot()
    if as_model:
        return HayatiRobot.from_dh(DHRobot(conv, a=np.array(cols["a"]), alpha=np.array(cols["alpha"]),
                                           d=np.array(cols["d"]), theta=np.array(cols["theta"]),
                                           joint_types=tuple(types), joint_names=tuple(names), limits=lim,
                                           base=base, tool=tool, name=name), hayati=False)
    return DHRobot(conv, a=np.array(cols["a"]), alpha=np.array(cols["alpha"]), d=np.array(cols["d"]),
                   theta=np.array(cols["theta"]),
                   joint_types=tuple(types), joint_names=tuple(names), limits=lim,
                   base=base, tool=tool, name=name)


def _deflection_fields(data: dict[str, Any], joints: list[dict[str, Any]], names: list[str], path: str,
                       lf: float) -> dict[str, Any]:
    """A calibrated table's joint model: per joint ``mass`` (kg) and ``com`` (frame {i}, a
    length), ``compliance`` (rad/N m) and ``backlash`` (rad, not scaled by angle_unit: a
    calibration writes SI); top-level ``gravity`` (m/s², in {s}) and ``torque_smoothing`` (N m)."""
    n = len(joints)
    out: dict[str, Any] = {}
    if any("mass" in j or "com" in j for j in joints):
        rows = np.zeros((n, 4))
        for i, j in enumerate(joints):
            if "com" in j and "mass" not in j:
                raise DescriptionError(f"{_where(path, i, names[i], 'com')}: a 'com' needs the link's 'mass'")
            if "mass" in j:
                rows[i, 0] = _number(j["mass"], _where(path, i, names[i], "mass"))
                if not rows[i, 0] >= 0:
                    where = _where(path, i, names[i], "mass")
                    raise DescriptionError(f"{where}: expected a mass >= 0 kg, got {rows[i, 0]}")
            if "com" in j:
                rows[i, 1:] = _vector(j["com"], 3, _where(path, i, names[i], "com")) * lf
        out["inertials"] = rows
    for key in ("compliance", "backlash"):
        if any(key in j for j in joints):
            out[key] = np.array(
                [_number(j.get(key, 0.0), _where(path, i, names[i], key)) for i, j in enumerate(joints)]
            )
    if "gravity" in data:
        out["gravity"] = _vector(data["gravity"], 3, _where(path, field="gravity"))
    if "torque_smoothing" in data:
        out["torque_smoothing"] = _number(data["torque_smoothing"], _where(path, field="torque_smoothing"))
    if "markers" in data:
        mk = data["markers"]
        if not isinstance(mk, list) or not mk:
            raise DescriptionError(f"{_where(path, field='markers')}: expected a list of [x, y, z] (markers 2..K)")
        out["markers"] = np.array([_vector(m, 3, _where(path, field="markers")) for m in mk]) * lf
    if ("compliance" in out or "backlash" in out) and "inertials" not in out:
        raise DescriptionError(f"{path}: compliance and backlash need each joint's 'mass' (and 'com') for the torques")
    return out


def _load_poe(data: dict[str, Any], joints: list[dict[str, Any]], names: list[str], types: list[str],
              lim: np.ndarray | None, name: str, path: str, lf: float = 1.0, af: float = 1.0) -> Chain:
    extra = {"convention", "base", "tool"} & set(data)
    if extra:
        raise DescriptionError(f"{path}: field(s) {sorted(extra)} belong to kind = \"dh\", not \"poe\"")
    if "M" not in data:
        raise DescriptionError(f"{_where(path, field='M')}: required for kind = \"poe\" (home pose T_sb(0))")
    M = _scale_translation(_matrix(data["M"], _where(path, field="M")), lf)
    S = np.zeros((len(joints), 6))
    homes = []
    for i, j in enumerate(joints):
        w = lambda f, i=i: _where(path, i, names[i], f)  # noqa: E731
        if "screw" in j:
            if {"axis", "point", "pitch"} & set(j):
                raise DescriptionError(f"{w('screw')}: give either 'screw' or 'axis'/'point', not both")
            S[i] = _vector(j["screw"], 6, w("screw"))
            if types[i] == "revolute":  # v = -ω × p (+ h ω) is a length; a slide's v a direction
                S[i, 3:] *= lf
            wn, vn = np.linalg.norm(S[i, :3]), np.linalg.norm(S[i, 3:])
            if types[i] == "revolute" and wn < 1e-12:
                raise DescriptionError(
                    f"{w('screw')}: a revolute joint needs a non-zero ω (first three numbers)"
                )
            if types[i] == "prismatic" and (wn > 1e-12 or vn < 1e-12):
                raise DescriptionError(
                    f"{w('screw')}: a prismatic joint needs ω = 0 and a non-zero v, "
                    f"got {S[i].tolist()}"
                )
        elif "axis" in j:
            axis = _vector(j["axis"], 3, w("axis"))
            if np.linalg.norm(axis) < 1e-12:
                raise DescriptionError(f"{w('axis')}: the axis is a zero vector")
            if types[i] == "revolute":
                if "point" not in j:
                    raise DescriptionError(f"{w('point')}: a revolute joint given by 'axis' needs a 'point' on it")
                point = _vector(j["point"], 3, w("point")) * lf
                pitch = _number(j.get("pitch", 0.0), w("pitch")) * lf / af
                S[i] = screw_axis(axis, point, pitch)
            else:
                if "point" in j or "pitch" in j:
                    raise DescriptionError(f"{w('axis')}: a prismatic joint takes 'axis' only")
                S[i, 3:] = axis / np.linalg.norm(axis)
        else:
            raise DescriptionError(f"{_where(path, i, names[i])}: needs 'screw' or 'axis' (with 'point')")
        if "link_home" in j:
            homes.append(_scale_translation(_matrix(j["link_home"], w("link_home")), lf))
        elif homes:
            raise DescriptionError(f"{w('link_home')}: give 'link_home' for every joint or for none")
    if homes and len(homes) != len(joints):
        raise DescriptionError(f"{path}: give 'link_home' for every joint or for none")
    return Chain.from_poe(S, M, joint_types=types, joint_names=names, limits=lim,
                          link_homes=np.array(homes) if homes else None, name=name,
                          inertials=_poe_inertials(joints, names, path, lf))


def _poe_inertials(joints: list[dict[str, Any]], names: list[str], path: str, lf: float) -> np.ndarray | None:
    """``(mass, com)`` per link from the joints' optional ``mass`` (kg, >= 0; absent: 0) and
    ``com`` (a length, in the link frame; absent: its origin); None when no joint has a mass."""
    if not any("mass" in j or "com" in j for j in joints):
        return None
    rows = np.zeros((len(joints), 4))
    for i, j in enumerate(joints):
        if "com" in j and "mass" not in j:
            raise DescriptionError(f"{_where(path, i, names[i], 'com')}: a 'com' needs the link's 'mass'")
        if "mass" in j:
            rows[i, 0] = _number(j["mass"], _where(path, i, names[i], "mass"))
            if rows[i, 0] < 0:
                where = _where(path, i, names[i], "mass")
                raise DescriptionError(f"{where}: expected a mass >= 0 kg, got {rows[i, 0]}")
        if "com" in j:
            rows[i, 1:] = _vector(j["com"], 3, _where(path, i, names[i], "com")) * lf
    return rows


# ------------------------------------------------------------------------------------ YAML
def _require_yaml() -> Any:
    try:
        return require("yaml", "yaml", "reading a YAML description file")
    except KinchainError as exc:
        raise DescriptionError(str(exc)) from None


_YAML_LOADER: Any = None


def _yaml_loader() -> Any:
    """PyYAML's safe loader (libyaml's C one where available), plus YAML 1.2 floats: PyYAML
    follows YAML 1.1, where ``1e-05`` (no dot; what ``repr`` writes) is a string."""
    global _YAML_LOADER
    if _YAML_LOADER is None:
        yaml = _require_yaml()

        # libyaml's C loader when PyYAML has it (about 10x faster; its parser refuses nesting
        # deeper than 1000), else the pure-Python one; both build no Python objects
        base = getattr(yaml, "CSafeLoader", None) or yaml.SafeLoader

        class Loader(base):  # type: ignore[valid-type,misc]
            pass

        Loader.add_implicit_resolver(
            "tag:yaml.org,2002:float",
            re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
            list("-+0123456789"),
        )
        _YAML_LOADER = Loader
    return _YAML_LOADER


def _parse_yaml(text: str, path: str) -> tuple[Any, dict[tuple[int | None, str | None], int]]:
    """The data of a YAML description and the 1-based lines of its keys: ``(None, key)`` at the
    top, ``(i, key)`` in joint i, ``(i, None)`` for the start of joint i."""
    yaml = _require_yaml()
    loader = _yaml_loader()
    parser = loader(text)
    try:
        # one parse: the node graph is checked for alias bombs, then constructed
        root = parser.get_single_node()
        expanded, distinct = _expanded_nodes(root, yaml)
        if expanded > max(MAX_YAML_NODES, 2 * distinct):  # a large file is fine, a bomb is not
            raise DescriptionError(
                f"{path}: refused YAML: its aliases expand {distinct} nodes to more than "
                f"{max(MAX_YAML_NODES, 2 * distinct)} (an alias bomb?)"
            )
        data = None if root is None else parser.construct_document(root)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else path
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise DescriptionError(f"{where}: invalid YAML: {problem}") from None
    except RecursionError:
        raise DescriptionError(f"{path}: invalid YAML: sequences or mappings nest too deeply") from None
    except ValueError as exc:  # e.g. an integer past Python's digit limit
        if isinstance(exc, KinchainError):
            raise
        raise DescriptionError(f"{path}: invalid YAML: {exc}") from None
    finally:
        parser.dispose()
    lines: dict[tuple[int | None, str | None], int] = {}
    if isinstance(root, yaml.MappingNode):
        for key, value in root.value:
            lines[(None, str(key.value))] = key.start_mark.line + 1
            if key.value == "joints" and isinstance(value, yaml.SequenceNode):
                for i, item in enumerate(value.value):
                    lines[(i, None)] = item.start_mark.line + 1
                    if isinstance(item, yaml.MappingNode):
                        for k, _ in item.value:
                            lines[(i, str(k.value))] = k.start_mark.line + 1
    return data, lines


def _expanded_nodes(root: Any, yaml: Any) -> tuple[float, int]:
    """How many nodes the YAML node graph `root` has with every alias expanded (a node that
    aliases share counts once per use; inf for a recursive alias), and how many distinct
    nodes it has; in time linear in the graph, without expanding it."""
    if root is None:
        return 0, 0
    size: dict[int, int] = {}
    open_: set[int] = set()
    stack: list[tuple[Any, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in size:
            continue
        if not done and id(node) in open_:  # an alias to an enclosing node: infinite
            return math.inf, len(size)
        if isinstance(node, yaml.MappingNode):
            kids = [n for pair in node.value for n in pair]
        elif isinstance(node, yaml.SequenceNode):
            kids = list(node.value)
        else:
            size[id(node)] = 1
            continue
        if done:
            size[id(node)] = 1 + sum(size[id(k)] for k in kids)  # exact: ints do not overflow
        else:
            open_.add(id(node))
            stack.append((node, True))
            stack.extend((k, False) for k in kids if id(k) not in size)
    return size[id(root)], len(size)


# ------------------------------------------------------------------------------------ writing
Value = str | float | list[float] | list[list[float]]


def _document(robot: Any) -> tuple[list[tuple[str, Value]], list[list[tuple[str, Value]]]]:
    """The fields of a description (top level, then one list per joint), in writing order."""
    top: list[tuple[str, Value]] = []
    joints: list[list[tuple[str, Value]]] = []
    if isinstance(robot, HayatiRobot):  # a table with β (a calibration KinematicModel too)
        top += [("kind", "dh"), ("name", robot.name), ("convention", "modified")]
        for key in ("base", "tool"):
            if not np.array_equal(getattr(robot, key), np.eye(4)):
                top.append((key, np.asarray(getattr(robot, key)).tolist()))
        for i in range(robot.dof):
            row: list[tuple[str, Value]] = [
                ("name", robot.joint_names[i]), ("type", robot.joint_types[i]),
                ("a", float(robot.a[i])), ("alpha", float(robot.alpha[i])),
            ]
            if robot.hayati[i] or robot.beta[i] != 0.0:
                row.append(("beta", float(robot.beta[i])))
            row += [("d", float(robot.d[i])), ("theta", float(robot.theta[i]))]
            if robot.limits is not None:
                row.append(("limits", np.asarray(robot.limits[i]).tolist()))
            if robot.inertials is not None:
                row += [("mass", float(robot.inertials[i, 0])), ("com", robot.inertials[i, 1:].tolist())]
            for key in ("compliance", "backlash"):
                v = getattr(robot, key)
                if v is not None:
                    row.append((key, float(v[i])))
            joints.append(row)
        if robot.inertials is not None:
            top += [("gravity", np.asarray(robot.gravity).tolist()),
                    ("torque_smoothing", float(robot.torque_smoothing))]
        if robot.markers is not None:
            top.append(("markers", np.asarray(robot.markers).tolist()))
        for key in _SETUP_FIELDS:
            if getattr(robot, key) is not None:
                top.append((key, np.asarray(getattr(robot, key)).tolist()))
    elif isinstance(robot, DHRobot):
        top += [("kind", "dh"), ("name", robot.name), ("convention", robot.convention)]
        if not np.array_equal(robot.base, np.eye(4)):
            top.append(("base", robot.base.tolist()))
        if not np.array_equal(robot.tool, np.eye(4)):
            top.append(("tool", robot.tool.tolist()))
        for i in range(robot.dof):
            j: list[tuple[str, Value]] = [
                ("name", robot.joint_names[i]), ("type", robot.joint_types[i]),
                ("a", float(robot.a[i])), ("alpha", float(robot.alpha[i])),
                ("d", float(robot.d[i])), ("theta", float(robot.theta[i])),
            ]
            if robot.limits is not None:
                j.append(("limits", robot.limits[i].tolist()))
            joints.append(j)
    elif isinstance(robot, Chain):
        n = robot.n_joints
        if robot.coupling is not None or robot.frame_joints != (0, *range(1, n + 1), n):
            raise KinchainError(
                f"chain {robot.name!r} has mimic joints or extra frames, which a PoE description "
                "cannot hold; export it as URDF instead"
            )
        if not np.array_equal(robot.frame_homes[0], np.eye(4)):
            raise KinchainError(
                f"chain {robot.name!r} has its first frame away from {{s}} (e.g. after "
                "with_base, or a DH table's frame0 at its base), which a PoE description cannot hold; "
                "save the chain before with_base, or the DH table itself"
            )
        top += [("kind", "poe"), ("name", robot.name), ("M", robot.home.tolist())]
        rows = _link_inertials(robot)
        for i in range(n):
            j = [("name", robot.joint_names[i]), ("type", robot.joint_types[i]),
                 ("screw", robot.screws[i].tolist()), ("link_home", robot.frame_homes[i + 1].tolist())]
            if robot.limits is not None:
                j.append(("limits", robot.limits[i].tolist()))
            if rows is not None:
                j += [("mass", float(rows[i, 0])), ("com", rows[i, 1:].tolist())]
            joints.append(j)
    else:
        raise KinchainError(
            f"expected a Chain or DHRobot (or a HayatiRobot, e.g. a KinematicModel), got {type(robot).__name__}"
        )
    return top, joints


def _link_inertials(chain: Chain) -> np.ndarray | None:
    """The chain's inertials as the rows of its n links (a mass on the tool frame, which moves
    with the last link, added to that link's; the base frame's moves with no joint)."""
    if chain.inertials is None or chain.n_joints == 0:
        return None
    n, rows = chain.n_joints, np.array(chain.inertials[1:-1])
    if np.isnan(chain.inertials[1:]).any():
        raise KinchainError(f"chain {chain.name!r} has masses that are not known (NaN inertials); "
                            "a description file cannot hold them")
    tool = chain.inertials[-1]
    if tool[0] > 0:
        T_nb = np.linalg.solve(chain.frame_homes[n], chain.home)
        m, c = combine_masses([rows[-1, 0], tool[0]], [rows[-1, 1:], T_nb[:3, :3] @ tool[1:] + T_nb[:3, 3]])
        rows[-1] = (m, *c)
    return rows


def _number_text(x: float, yaml: bool) -> str:
    """``repr`` (shortest text that reads back to the same float); infinities as each format
    spells them."""
    x = float(x)
    if math.isinf(x):
        return ("+.inf" if yaml else "inf") if x > 0 else ("-.inf" if yaml else "-inf")
    return repr(x)


def _value_text(v: Value, yaml: bool) -> str:
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a valid basic string in TOML and in YAML
    if isinstance(v, list):
        return "[" + ", ".join(_value_text(x, yaml) for x in v) + "]"
    return _number_text(v, yaml)


_HEADER = "# kinchain robot description (units: {units}); schema in the kinchain README"

_TRANSFORMS = ("base", "tool", "M", "link_home", *_SETUP_FIELDS)


def _in_units(doc: tuple[list[tuple[str, Value]], list[list[tuple[str, Value]]]], lunit: str, aunit: str
              ) -> tuple[list[tuple[str, Value]], list[list[tuple[str, Value]]]]:
    """The fields of `_document` (SI) in other units, with the unit fields added at the top.

    Values are rounded to 15 significant digits (a relative change below 5e-15), so that
    0.4318 m is written 431.8, not 431.79999999999995."""
    lf, af = LENGTH_UNITS[lunit], ANGLE_UNITS[aunit]

    def conv(x: float, factor: float) -> float:
        x = float(x)
        if factor == 1.0 or not math.isfinite(x):
            return x
        y = math.degrees(x) if factor == ANGLE_UNITS["deg"] else x / factor
        return float(f"{y:.15g}") + 0.0

    def value(key: str, v: Value, jtype: str | None) -> Value:
        if isinstance(v, float):
            if key in UNIT_FIELDS["length"]:
                return conv(v, lf)
            return conv(v, af) if key in UNIT_FIELDS["angle"] else v
        if not isinstance(v, list):
            return v
        x: Any = v
        if key in _TRANSFORMS:  # 4x4: the translation column is a length
            return [[*row[:3], conv(row[3], lf)] if k < 3 else list(row) for k, row in enumerate(x)]
        if key == "limits":
            f = af if jtype == "revolute" else lf
            return [conv(y, f) for y in x]
        if key == "screw" and jtype == "revolute":
            return [*x[:3], *(conv(y, lf) for y in x[3:])]
        if key == "com":
            return [conv(y, lf) for y in x]
        if key == "markers":
            return [[conv(y, lf) for y in row] for row in x]
        return v

    top, joints = doc
    new_top = [(k, value(k, v, None)) for k, v in top]
    at = next(i for i, (k, _) in enumerate(new_top) if k == "name") + 1
    new_top[at:at] = [("length_unit", lunit), ("angle_unit", aunit)]
    new_joints = []
    for j in joints:
        jtype = str(dict(j).get("type", "revolute"))
        new_joints.append([(k, value(k, v, jtype)) for k, v in j])
    return new_top, new_joints


def dumps_description(robot: Any, fmt: str = "toml", *, length_unit: str = "m",
                      angle_unit: str = "rad") -> str:
    """Description text (``fmt`` "toml" or "yaml") for a `DHRobot`, a PoE `Chain` or a
    calibration `KinematicModel` (a DH table with a ``beta`` column on its Hayati rows); the
    inverse of `loads_description`, exact for every float in SI units (the default). Other
    `length_unit` ("mm", "cm", "in") or `angle_unit` ("deg") values are written with the unit
    fields, to 15 significant digits."""
    if fmt not in ("toml", "yaml"):
        raise KinchainError(f"expected `fmt` to be 'toml' or 'yaml', got {fmt!r}")
    if length_unit not in LENGTH_UNITS:
        raise KinchainError(f"expected `length_unit` to be one of {list(LENGTH_UNITS)}, got {length_unit!r}")
    if angle_unit not in ANGLE_UNITS:
        raise KinchainError(f"expected `angle_unit` to be one of {list(ANGLE_UNITS)}, got {angle_unit!r}")
    top, joints = _document(robot)
    if (length_unit, angle_unit) != ("m", "rad"):
        top, joints = _in_units((top, joints), length_unit, angle_unit)
    lines = [_HEADER.format(units=f"{length_unit}, {angle_unit}"), ""]
    if fmt == "toml":
        lines += [f"{k} = {_value_text(v, False)}" for k, v in top]
        for j in joints:
            lines += ["", "[[joints]]", *(f"{k} = {_value_text(v, False)}" for k, v in j)]
    else:
        lines += [f"{k}: {_value_text(v, True)}" for k, v in top]
        lines.append("joints:")
        for j in joints:
            first, *rest = j
            lines.append(f"  - {first[0]}: {_value_text(first[1], True)}")
            lines += [f"    {k}: {_value_text(v, True)}" for k, v in rest]
    return "\n".join(lines) + "\n"


def description_format(path: str | os.PathLike[str]) -> str:
    """``"yaml"`` for ``.yaml``/``.yml`` paths, otherwise ``"toml"``."""
    return "yaml" if os.fspath(path).lower().endswith(YAML_SUFFIXES) else "toml"


def save_description(robot: Any, path: str | os.PathLike[str], *, overwrite: bool = True,
                     length_unit: str = "m", angle_unit: str = "rad") -> None:
    """Write `robot` (a DHRobot, Chain or calibration KinematicModel) as a description (YAML for
    ``.yaml``/``.yml``, else TOML), atomically, in SI units or the given ones (see
    `dumps_description`)."""
    text = dumps_description(robot, description_format(path), length_unit=length_unit,
                             angle_unit=angle_unit)
    write_atomic(path, text, overwrite=overwrite)
