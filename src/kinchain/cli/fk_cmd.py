"""``kinchain fk``: forward kinematics of one configuration, or of a CSV file of them, streamed.

One configuration: ``kinchain fk ur5 --q 0 -1.5708 0 0 1.5708 0`` prints ``T_sb`` and the
minimum coordinates (``--json`` for one JSON object). A file: ``kinchain fk ur5 --q-file
configs.csv --out poses.csv`` reads one configuration per row (an optional header of joint
names, in any order) in chunks, so memory stays constant for files of any size, and writes the
output file completely or not at all. Parquet and Arrow IPC files (``.parquet``, ``.arrow``,
``.feather``) and directories of Parquet files are read and written as well, by their
extension, one batch at a time (`kinchain._columnar`; docs/scaling.md).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import re
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO, Any, TextIO

import numpy as np

from kinchain._atomic import atomic_output
from kinchain._columnar import is_columnar
from kinchain._table import (
    cell,
    detect_separator,
    is_number,
    joint_columns,
    number_error,
    numbered_lines,
    open_table,
    parse_float,
    split_fields,
)
from kinchain._validation import LENGTH_UNITS, KinchainError
from kinchain.cli._common import (
    add_robot_argument,
    check_outputs,
    dumps_json,
    load_robot,
    load_robot_model,
    parse_q,
    revolute_mask,
    stdout_when_done,
    to_radians,
)
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot
from kinchain.lie import coords
from kinchain.lie.coords import EULER_SEQUENCES

CHUNK_ROWS = 16384
OUT_COLUMNS = {
    "pose": ["x", "y", "z", "qw", "qx", "qy", "qz"],
    "matrix": ["r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33", "x", "y", "z"],
}


def register(sub: Any) -> None:
    p = sub.add_parser(
        "fk",
        help="forward kinematics: pose and minimum coordinates for joint values",
        description="Forward kinematics T_sb(q). Units: m and rad (deg for revolute joints "
        "with --degrees). Quaternions are (w, x, y, z); Euler sequences follow scipy: upper case "
        "intrinsic, lower case extrinsic.",
    )
    add_robot_argument(p)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--q", nargs="+", metavar="Q", help="joint values, one per joint coordinate")
    src.add_argument("--q-file", metavar="FILE",
                     help="file with one configuration per row ('-' for stdin): CSV, or Parquet/Arrow "
                     "(.parquet, .arrow, .feather) or a directory of Parquet files, with joint columns by name")
    p.add_argument("--degrees", action="store_true", help="revolute joint values (and printed angles) in degrees")
    p.add_argument("--angle-unit", choices=("rad", "deg"), default="rad",
                   help="unit of revolute joint values in --q-file (deg: as --degrees)")
    p.add_argument("--length-unit", choices=tuple(LENGTH_UNITS), default="m",
                   help="unit of prismatic joint values in --q-file (default m)")
    p.add_argument("--method", choices=("space", "body", "dh"), default="space",
                   help="PoE space form, PoE body form, or the DH table (DH robots only)")
    p.add_argument("--euler", default="ZYX", metavar="SEQ",
                   help="Euler sequence to print (default ZYX intrinsic; lower case = extrinsic)")
    p.add_argument("--frame", help="report this named frame instead of the end-effector")
    p.add_argument("--json", action="store_true", help="print one JSON object (single configuration)")
    p.add_argument("--out", metavar="FILE",
                   help="output file for --q-file (default: stdout): CSV, or Parquet/Arrow by its extension")
    p.add_argument("--out-format", choices=tuple(OUT_COLUMNS), default="pose",
                   help="columns of --out: pose = x,y,z,qw,qx,qy,qz; matrix = r11..r33,x,y,z")
    p.add_argument("--no-progress", action="store_true", help="no progress display on a terminal")
    p.set_defaults(func=run)


def _fk_function(args: argparse.Namespace) -> tuple[Chain, Any]:
    """The chain (for names and DOF) and a function q (N, dof) -> T (N, 4, 4)."""
    if args.euler not in EULER_SEQUENCES:
        raise KinchainError(f"--euler: expected one of {', '.join(EULER_SEQUENCES)}, got {args.euler!r}")
    if args.method == "dh":
        if args.frame:
            raise KinchainError("--frame is not available with --method dh")
        model = load_robot_model(args)
        if not isinstance(model, DHRobot):
            # Not described by a DH table: derive its modified table (self-checked to 1e-9).
            from kinchain.kinematics.derive import derive_dh

            chain = model
            model = derive_dh(chain).robot
            return chain, model.fk
        return model.to_chain(), model.fk
    chain = load_robot(args)
    if args.frame:
        chain.frame_index(args.frame)  # fail early with the list of frames
    return chain, lambda q: chain.fk(q, method=args.method, frame=args.frame)


def run(args: argparse.Namespace) -> int:
    if args.q_file is None and (args.out is not None):
        raise KinchainError("--out goes with --q-file")
    chain, fk = _fk_function(args)
    if args.q is not None:
        return _single(args, chain, fk)
    if args.json:
        raise KinchainError("--json is for a single configuration (--q); --q-file writes a table")
    return _batch(args, chain, fk)


# ------------------------------------------------------------------------------ one configuration
def _single(args: argparse.Namespace, chain: Chain, fk: Any) -> int:
    q = parse_q(args.q, chain, args.degrees)
    T = fk(q)
    R = T[:3, :3]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", coords.GimbalLockWarning)
        euler, locked = coords.euler_from_matrix(R, args.euler, return_gimbal_lock=True)
        rpy, rpy_locked = coords.rpy_from_matrix(R, return_gimbal_lock=True)
    result = {
        "robot": chain.name,
        "frame": args.frame or chain.frame_names[-1],
        "method": args.method,
        "joint_names": list(chain.coordinate_names),
        "q": q.tolist(),
        "T": T.tolist(),
        "position": T[:3, 3].tolist(),
        "quaternion_wxyz": coords.quat_from_matrix(R).tolist(),
        "rpy": rpy.tolist(),
        "rpy_gimbal_lock": bool(rpy_locked),
        "exp_coords": coords.rotvec_from_matrix(R).tolist(),
        "euler": {"sequence": args.euler, "angles": euler.tolist(), "gimbal_lock": bool(locked)},
    }
    if locked:
        print(f"kinchain: warning: gimbal lock in Euler {args.euler}: the first and third angles "
              "are not unique (third set to 0)", file=sys.stderr)
    if args.json:
        print(dumps_json(result, "the pose", indent=2))
        return 0
    print(_text(result, chain, args.degrees))
    return 0


def _text(r: dict[str, Any], chain: Chain, degrees: bool) -> str:
    ang = (lambda v: np.rad2deg(v)) if degrees else (lambda v: np.asarray(v))
    unit = "deg" if degrees else "rad"
    mask = revolute_mask(chain)
    shown = [np.rad2deg(v) if (degrees and m) else v for v, m in zip(r["q"], mask, strict=True)]
    qs = ", ".join(f"{n}={_num(v)}" for n, v in zip(r["joint_names"], shown, strict=True))
    qunit = "rad, m" if not degrees else "deg for revolute, m"
    seq = r["euler"]["sequence"]
    kind = "intrinsic" if seq.isupper() else "extrinsic"
    rows = "\n".join("  [" + _vec(row) + "]" for row in r["T"])
    lock = "  (gimbal lock: third angle set to 0)" if r["euler"]["gimbal_lock"] else ""
    labels = [
        ("position [m]", _vec(r["position"])),
        ("quaternion (w, x, y, z)", _vec(r["quaternion_wxyz"])),
        (f"Euler {seq} ({kind}) [{unit}]", _vec(ang(r["euler"]["angles"])) + lock),
        (f"roll-pitch-yaw (URDF) [{unit}]", _vec(ang(r["rpy"]))),
        ("exponential coords ω̂θ [rad]", _vec(r["exp_coords"])),
    ]
    width = max(len(k) for k, _ in labels) + 1
    return "\n".join([
        f"robot: {r['robot']} ({chain.dof} DOF), frame: {r['frame']}, method: {r['method']}",
        f"q [{qunit}]: {qs}",
        "T_sb =",
        rows,
        *(f"{k + ':':<{width}} {v}" for k, v in labels),
    ])


def _num(x: float) -> str:
    return f"{float(x):.9g}"


def _clean(x: float) -> float:
    """Print rounding noise (|x| < 5e-10, below the 9 decimals shown) as 0 without a sign."""
    return 0.0 if abs(x) < 5e-10 else float(x)


def _vec(v: Any) -> str:
    return "  ".join(f"{_clean(x): .9f}" for x in v)


# ------------------------------------------------------------------------------ batch mode
#: Characters a chunk of rows may hold before it is converted (bounds the memory of a chunk).
_STRICT_NUMBERS = re.compile(r"[0-9eE+\-.,;\t \n]*")


def _open_input(path: str) -> TextIO:
    return open_table(path)


def _header_order(
    fields: list[str], chain: Chain, path: str, lineno: int, sep: str | None
) -> tuple[list[int], int] | None:
    """(column of each joint, number of columns) from a header line, or None if it is data
    (every field written as a number, however large: ``1e309`` is a bad value, not a name).

    The header names the joints by the robot's names (any order) or ``q1..qn``; other columns
    (a measurement file's, a planner's) are allowed and not used.
    """
    if all(is_number(f, sep) for f in fields):
        return None
    idx = joint_columns(fields, list(chain.coordinate_names), f"{path}: line {lineno} (header)")
    return idx, len(fields)


class Prepended:
    """A text stream that first gives back `head` (lines already read, e.g. to look at the
    header) and then reads on from `fh`, with `readline(limit)` as `_lines` needs."""

    def __init__(self, head: list[str], fh: TextIO) -> None:
        self.head = list(head)
        self.fh = fh

    def readline(self, limit: int = -1) -> str:
        return self.head.pop(0) if self.head else self.fh.readline(limit)


def _chunks(fh: Any, path: str, chain: Chain) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Yield (characters read so far, q array (rows, dof), line number of each row) chunks; a
    bad value raises with its line and column."""
    n = chain.dof
    order: list[int] | None = None
    header: list[str] | None = None
    ncol = n
    sep: str | None = None
    first = True
    lines = numbered_lines(fh, path, decode_prefix="")
    while True:
        numbered = []
        consumed = 0
        for lineno, pos, s in itertools.islice(lines, CHUNK_ROWS):
            consumed = pos
            if first:
                first = False
                sep = detect_separator(s)
                fields = split_fields(s, sep)
                head = _header_order(fields, chain, path, lineno, sep)
                if head is not None:
                    order, ncol = head
                    header = fields
                    continue
            numbered.append((lineno, s))
        if not numbered:
            return
        text = "\n".join(t for _, t in numbered)
        arr = None
        if _STRICT_NUMBERS.fullmatch(text) and ((sep != ";" and sep != "\t") or "," not in text):
            # Fast path: every character is an ASCII digit, sign, point, exponent or separator.
            tokens = text.replace("\n", sep).split(sep) if sep else text.split()
            if len(tokens) == len(numbered) * ncol and "" not in tokens:
                try:
                    arr = np.array(tokens, dtype=np.float64).reshape(len(numbered), ncol)
                except ValueError:
                    arr = None
                # a number beyond the float range (1e309) reads as inf: the slow path names it
                if arr is not None and not np.isfinite(arr).all():
                    arr = None
        if arr is None:
            arr = _slow_rows(numbered, ncol, sep, path, header)
        if order is not None:
            arr = arr[:, order]
        yield consumed, np.ascontiguousarray(arr), np.array([ln for ln, _ in numbered])


def _slow_rows(
    numbered: list[tuple[int, str]], ncol: int, sep: str | None, path: str, header: list[str] | None
) -> np.ndarray:
    """Row by row with the strict number reader: the values, or an error naming the line and
    the column (with its name from the header, if any)."""
    out = np.empty((len(numbered), ncol))
    for k, (ln, s) in enumerate(numbered):
        try:
            fields = split_fields(s, sep)
        except KinchainError as exc:
            raise KinchainError(f"{path}: line {ln}: {exc}") from None
        if len(fields) != ncol:
            raise KinchainError(f"{path}: line {ln}: expected {ncol} values, got {len(fields)}")
        for c, f in enumerate(fields):
            try:
                out[k, c] = parse_float(f, sep)
            except ValueError:
                raise KinchainError(f"{path}: {cell(ln, c, header)}: {number_error(f, sep)}") from None
    return out


def columnar_chunks(path: str, chain: Chain) -> Iterator[tuple[None, np.ndarray, np.ndarray]]:
    """`_chunks` of a Parquet/Arrow file or dataset directory: the joint columns by name (the
    robot's joint names or q1..qn, as a CSV header), one row group at a time; the "line" of a
    row is its row number (from 1)."""
    from kinchain._columnar import iter_columns, read_header

    header = read_header(path)
    idx = joint_columns(header, list(chain.coordinate_names), f"{path} (columns)")
    for row0, q in iter_columns(path, [header[i] for i in idx]):
        yield None, q, np.arange(row0 + 1, row0 + 1 + q.shape[0])


@contextmanager
def table_sink(out: str | None, names: list[str], format_rows: Callable[[np.ndarray], str],
               types: list[str] | None = None) -> Iterator[Callable[[np.ndarray], None]]:
    """A function that appends rows (k, len(names)) to the output `out`: a Parquet/Arrow file
    (by its extension; `types` per column, default float64), a CSV file (the header `names`,
    the rows as `format_rows` writes them) or stdout (None or '-', after the input is read);
    each written completely or not at all."""
    if out and out != "-" and is_columnar(out):
        from kinchain._columnar import ColumnarWriter

        with ColumnarWriter(out, names, types) as w:
            yield w.write
        return
    if out and out != "-":
        with atomic_output(out) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
            yield _text_writer(fh, names, format_rows)
        return
    with stdout_when_done() as buf:
        yield _text_writer(buf, names, format_rows)


def _text_writer(fh: IO[str], names: list[str], format_rows: Callable[[np.ndarray], str]
                 ) -> Callable[[np.ndarray], None]:
    fh.write(",".join(names) + "\n")

    def write(data: np.ndarray) -> None:
        fh.write(format_rows(data))

    return write


class _Progress:
    """A one-line progress display on a terminal (stderr), at most ~4 updates a second."""

    def __init__(self, enabled: bool, total_bytes: int | None) -> None:
        self.enabled = enabled
        self.total = total_bytes
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, rows: int, pos: int | None) -> None:
        now = time.perf_counter()
        if not self.enabled or now - self.last < 0.25:
            return
        self.last = now
        rate = rows / max(now - self.t0, 1e-9)
        pct = f"{100.0 * pos / self.total:5.1f}%  " if (pos and self.total) else ""
        sys.stderr.write(f"\r{pct}{rows:,} configurations  {rate:,.0f}/s ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()


def _format_rows(out: np.ndarray) -> str:
    """CSV text of a 2-D array, 17 significant digits (float64 round-trips exactly).

    One %-format over the whole chunk: the same text as ``np.savetxt(fmt="%.17g")``, faster.
    """
    rows, cols = out.shape
    row = ",".join(["%.17g"] * cols) + "\n"
    return (row * rows) % tuple(out.ravel().tolist())


def _batch(args: argparse.Namespace, chain: Chain, fk: Any) -> int:
    path = args.q_file
    check_outputs({"--out": args.out}, [path, args.robot])
    columnar = path != "-" and is_columnar(path)
    fh = None if columnar else _open_input(path)
    total = None
    if path != "-" and not columnar:
        try:
            total = os.path.getsize(path)
        except OSError:
            total = None
    progress = _Progress(sys.stderr.isatty() and not args.no_progress, total)
    t0 = time.perf_counter()
    chunks = columnar_chunks(path, chain) if columnar else _chunks(fh, path, chain)
    try:
        with table_sink(args.out, OUT_COLUMNS[args.out_format], _format_rows) as write:
            rows = _stream(args, chunks, path, chain, fk, write, progress)
    finally:
        progress.close()
        if fh is not None and fh is not sys.stdin:
            fh.close()
    dt = time.perf_counter() - t0
    rate = rows / dt if dt > 0 else math.inf
    print(f"kinchain: {rows:,} configurations in {dt:.2f} s ({rate:,.0f} per second)", file=sys.stderr)
    return 0


def _stream(args: argparse.Namespace, chunks: Iterator[tuple[Any, np.ndarray, np.ndarray]], path: str,
            chain: Chain, fk: Any, write: Callable[[np.ndarray], None], progress: _Progress) -> int:
    """Compute the poses of the q chunks and `write` them; return the number of rows."""
    rows = 0
    for consumed, q, _ in chunks:
        if args.degrees or args.angle_unit == "deg":
            q = to_radians(q, chain)
        if args.length_unit != "m":
            q = np.where(revolute_mask(chain), q, q * LENGTH_UNITS[args.length_unit])
        T = fk(q)
        if args.out_format == "pose":
            data = np.concatenate([T[:, :3, 3], coords.quat_from_matrix(T[:, :3, :3])], axis=1)
        else:
            data = np.concatenate([T[:, :3, :3].reshape(-1, 9), T[:, :3, 3]], axis=1)
        write(data)
        rows += q.shape[0]
        progress.update(rows, consumed)
    if rows == 0:
        raise KinchainError(f"{path}: no configurations found")
    return rows
