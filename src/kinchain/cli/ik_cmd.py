"""``kinchain ik`` (inverse kinematics) and ``kinchain compensate`` (corrected joint commands).

One target: ``kinchain ik ur5 --pose 0.3 0.2 0.5 0 1 0 0`` (position, then an optional
quaternion (w, x, y, z)). A file: ``kinchain ik ur5 --poses-file poses.csv -o q.csv`` reads one
target per row, in the columns ``fk --out`` writes (x,y,z,qw,qx,qy,qz; x,y,z for positions;
r11..r33,x,y,z for matrices; an optional header), in chunks, and writes per row the joint
coordinates, a success flag and the residuals (m, rad), completely or not at all. Inputs and
outputs may be Parquet or Arrow IPC files (by their extension; a directory of Parquet files
as input), as for ``kinchain fk``.

``kinchain compensate CALIBRATED --nominal NOMINAL commands.csv -o corrected.csv`` reads joint
commands (an optional header of joint names, as ``fk --q-file``) and writes, per row, the joint
coordinates with which the calibrated robot reaches the nominal model's pose of the command
(`kinchain.deploy.compensate`), the success flag, the residuals and the largest joint change
``max_correction`` (rad or m; a large one means another IK branch); ``--poses`` reads target
poses instead.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterator
from typing import Any, TextIO

import numpy as np

from kinchain._columnar import is_columnar
from kinchain._table import MAX_LINE, detect_separator, is_number, split_fields
from kinchain._validation import KinchainError
from kinchain.cli._common import (
    NOT_CONVERGED,
    add_robot_argument,
    check_outputs,
    load_robot,
    parse_float,
    parse_q,
    to_degrees,
    to_radians,
)
from kinchain.cli.fk_cmd import (
    CHUNK_ROWS,
    OUT_COLUMNS,
    Prepended,
    _chunks,
    _open_input,
    _Progress,
    columnar_chunks,
    table_sink,
)
from kinchain.kinematics.chain import Chain
from kinchain.lie import coords

POSE_COLUMNS = {3: ["x", "y", "z"], 7: OUT_COLUMNS["pose"], 12: OUT_COLUMNS["matrix"]}


def _add_solver_options(p: argparse.ArgumentParser, seeds: int) -> None:
    p.add_argument("--seeds", type=int, default=seeds, help=f"seeds per target (default {seeds})")
    p.add_argument("--random-state", type=int, default=0, help="seed of the random restarts (default 0)")
    p.add_argument("--tol", type=float, default=1e-10, metavar="TOL",
                   help="success: position residual <= TOL m and rotation residual <= TOL rad (default 1e-10)")
    p.add_argument("--max-iter", type=int, default=40, help="iterations per seed (default 40)")
    p.add_argument("--no-progress", action="store_true", help="no progress display on a terminal")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "ik",
        help="inverse kinematics: joint values for target poses or positions",
        description="Inverse kinematics (Levenberg-Marquardt with joint limits and random restarts; "
        "see docs/deploy.md). Units: m and rad (deg for revolute joints with --degrees). "
        "Quaternions are (w, x, y, z).",
        epilog=f"Exit status: 0 when every target is reached within --tol, {NOT_CONVERGED} when one "
        "is not (the best q found is still printed or written, with success 0), 2 for bad input.",
    )
    add_robot_argument(p)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pose", nargs="+", metavar="V", help="x y z [qw qx qy qz] of one target")
    src.add_argument("--poses-file", metavar="FILE",
                     help="file with one target per row: x,y,z[,qw,qx,qy,qz] or r11..r33,x,y,z ('-' for stdin); "
                     "CSV, or Parquet/Arrow (.parquet, .arrow, .feather) or a directory of Parquet files")
    p.add_argument("--q0", nargs="+", metavar="Q", help="first seed (and null-space reference), one per joint")
    p.add_argument("--frame", help="place this named frame instead of the end-effector")
    p.add_argument("--degrees", action="store_true",
                   help="revolute joint values in degrees: --q0, the printed q and the q columns of "
                   "--out (--json stays in rad, as fk's)")
    p.add_argument("--json", action="store_true", help="print one JSON object (--pose)")
    p.add_argument("--all", action="store_true",
                   help="every solution of the --pose target (closed form where the geometry allows it, "
                   "else the numerical solver from --seeds seeds, default 200 then), sorted by the distance "
                   "to --q0 (default: the middle of the range); see docs/deploy.md")
    p.add_argument("--arm-angle", type=float, default=0.0, metavar="RAD",
                   help="with --all on an S-R-S 7R arm: the arm angle of the solutions (rad, deg with "
                   "--degrees; default 0)")
    p.add_argument("--free", nargs="+", metavar="RAD",
                   help="with --all and a position target (x y z) on a 4R/5R arm of a position family: the "
                   "values of its free parameters (the tool pitch, free joints, as `kinchain info` names them; "
                   "rad, deg with --degrees; default: their values at --q0, or the middle of the range)")
    p.add_argument("-o", "--out", metavar="FILE",
                   help="output file for --poses-file (default: stdout): CSV, or Parquet/Arrow by its extension")
    _add_solver_options(p, 10)
    p.set_defaults(func=run_ik)

    c = sub.add_parser(
        "compensate",
        help="corrected joint commands: the calibrated robot reaches what the nominal model promises",
        description="For each joint command, the joint values with which the CALIBRATED robot reaches "
        "the pose that the NOMINAL model gives for the command (inverse kinematics seeded with the "
        "command, within the joint limits), with the residual per row. CALIBRATED and NOMINAL are "
        "built-in names, description files or URDFs.",
        epilog=f"Exit status: 0 when every row is reached within --tol, {NOT_CONVERGED} when one is "
        "not (the output is still written, those rows with success 0), 2 for bad input.",
    )
    c.add_argument("calibrated", metavar="CALIBRATED", help="the calibrated robot (description, URDF, name)")
    c.add_argument("commands", metavar="CSV",
                   help="joint commands, one row each (header of joint names optional; '-' for stdin)")
    c.add_argument("--nominal", metavar="NOMINAL", help="the model the commands were planned with")
    c.add_argument("--poses", action="store_true",
                   help="CSV holds target poses (x,y,z[,qw,qx,qy,qz] or r11..r33,x,y,z) instead of commands")
    c.add_argument("--base", help="base link of CALIBRATED and NOMINAL (URDF; --nominal-base for NOMINAL alone)")
    c.add_argument("--tip", help="tip link of CALIBRATED and NOMINAL (URDF; --nominal-tip for NOMINAL alone)")
    c.add_argument("--nominal-base", metavar="LINK",
                   help="base link of NOMINAL when it differs from CALIBRATED's (a calibrated description "
                   "paired with its URDF)")
    c.add_argument("--nominal-tip", metavar="LINK", help="tip link of NOMINAL when it differs from CALIBRATED's")
    c.add_argument("-o", "--out", metavar="CSV", help="output file (default: stdout)")
    c.add_argument("--degrees", action="store_true",
                   help="revolute joint values in degrees, in the commands and in the output")
    c.add_argument("--payload", metavar="MASS[,CX,CY,CZ]",
                   help="payload (kg; centre in the tool frame, m) for a calibrated table with joint compliance: "
                   "the corrected commands include the deflection under it")
    _add_solver_options(c, 4)
    c.set_defaults(func=run_compensate)


def _check_solver(args: argparse.Namespace) -> dict[str, Any]:
    if args.seeds < 1:
        raise KinchainError(f"--seeds expects >= 1, got {args.seeds}")
    if args.max_iter < 1:
        raise KinchainError(f"--max-iter expects >= 1, got {args.max_iter}")
    if not (math.isfinite(args.tol) and args.tol > 0):
        raise KinchainError(f"--tol expects a positive number, got {args.tol}")
    return {"seeds": args.seeds, "random_state": args.random_state, "tol_position": args.tol,
            "tol_rotation": args.tol, "max_iter": args.max_iter}


def _where(path: str, lines: np.ndarray | None, i: int) -> str:
    """``"FILE: line N"`` of row `i` of a chunk read from a file, or the option (``--pose``)."""
    return path if lines is None else f"{path}: line {int(lines[i])}"


def _targets(values: np.ndarray, path: str = "--pose", lines: np.ndarray | None = None) -> np.ndarray:
    """Target poses (N, 4, 4) or positions (N, 3) from rows of 3, 7 or 12 numbers; `lines`:
    the file line of each row, for the error about a bad one."""
    k = values.shape[1]
    if k == 3:
        return values
    if k == 7:
        qn = np.linalg.norm(values[:, 3:], axis=1)
        bad = np.abs(qn - 1.0) > 1e-6
        if bad.any():
            i = int(np.argmax(bad))
            raise KinchainError(
                f"{_where(path, lines, i)}: expected a unit quaternion (qw, qx, qy, qz), got norm {qn[i]:.9g}"
            )
        T = np.tile(np.eye(4), (values.shape[0], 1, 1))
        T[:, :3, :3] = coords.matrix_from_quat(values[:, 3:], normalize=True)
        T[:, :3, 3] = values[:, :3]
        return T
    T = np.tile(np.eye(4), (values.shape[0], 1, 1))
    T[:, :3, :3] = values[:, :9].reshape(-1, 3, 3)
    T[:, :3, 3] = values[:, 9:]
    from kinchain._validation import check_transform

    try:
        check_transform(T, "target")
    except KinchainError:
        for i in range(T.shape[0]):  # the first bad row, for its line (only on this error path)
            try:
                check_transform(T[i], "target (r11..r33)", batch=False)
            except KinchainError as exc:
                raise KinchainError(f"{_where(path, lines, i)}: {exc}") from None
        raise
    return T


def _check_commands(q: np.ndarray, chain: Chain, path: str, lines: np.ndarray, degrees: bool) -> None:
    """Refuse a command (rad, m) outside the joint limits of `chain`, naming its line and
    joint, in the unit of the file (`degrees`: revolute values in degrees)."""
    lim = chain.coordinate_limits
    if lim is None:
        return
    out = (q < lim[:, 0]) | (q > lim[:, 1])
    if out.any():
        i, j = (int(k) for k in np.argwhere(out)[0])
        show = (lambda v: to_degrees(v, chain)) if degrees else (lambda v: v)
        lo, hi = show(lim[:, 0])[j], show(lim[:, 1])[j]
        raise KinchainError(
            f"{path}: line {int(lines[i])}: joint {chain.coordinate_names[j]!r} = {show(q[i])[j]:.9g} is "
            f"outside the joint limits [{lo:.9g}, {hi:.9g}] of {chain.name}"
        )


class _Columns:
    """What `fk_cmd._chunks` needs to read rows of a fixed number of named columns."""

    def __init__(self, names: list[str]) -> None:
        self.coordinate_names = tuple(names)
        self.dof = len(names)
        self.name = "the target file"


def _pose_chunks(fh: TextIO, path: str) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Chunks of target rows (as `fk_cmd._chunks`: with their line numbers); the number of
    columns (3, 7 or 12) from the first data line."""
    head: list[str] = []
    width = None
    while line := fh.readline(MAX_LINE + 1):
        if len(line) > MAX_LINE:
            raise KinchainError(f"{path}: line {len(head) + 1}: longer than {MAX_LINE:,} characters")
        head.append(line)
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        sep = detect_separator(s)
        try:
            fields = split_fields(s, sep)
        except KinchainError as exc:
            raise KinchainError(f"{path}: line {len(head)}: {exc}") from None
        width = len(fields)
        if not all(is_number(f, sep) for f in fields):  # a header (`_chunks` reads it again)
            width = None
            names = [f.strip() for f in fields]
            for k, cols in POSE_COLUMNS.items():
                if sorted(names) == sorted(cols):
                    width = k
            if width is None:
                raise KinchainError(
                    f"{path}: line {len(head)}: header {names} is none of "
                    + "; ".join(",".join(c) for c in POSE_COLUMNS.values())
                )
        break
    if width is None:
        raise KinchainError(f"{path}: no targets found")
    if width not in POSE_COLUMNS:
        raise KinchainError(f"{path}: line {len(head)}: expected 3, 7 or 12 values per row, got {width}")
    yield from _chunks(Prepended(head, fh), path, _Columns(POSE_COLUMNS[width]))  # type: ignore[arg-type]


def _columnar_pose_chunks(path: str) -> Iterator[tuple[None, np.ndarray, np.ndarray]]:
    """Target chunks of a Parquet/Arrow file or dataset: the full pose columns
    x,y,z,qw,qx,qy,qz if it has them, else r11..r33,x,y,z, else x,y,z."""
    from kinchain._columnar import read_header

    header = read_header(path)
    for k in (7, 12, 3):
        if all(c in header for c in POSE_COLUMNS[k]):
            yield from columnar_chunks(path, _Columns(POSE_COLUMNS[k]))  # type: ignore[arg-type]
            return
    raise KinchainError(
        f"{path}: no target columns; expected " + " or ".join(",".join(c) for c in POSE_COLUMNS.values())
        + f" (it has {', '.join(header)})"
    )


def _rows(res: Any) -> np.ndarray:
    return np.concatenate(
        [res.q, res.success[:, None].astype(float), res.position_error[:, None], res.rotation_error[:, None]],
        axis=1,
    )


def _format(data: np.ndarray, dof: int) -> str:
    # the success flag as 0/1, the joint values with 17 significant digits (exact round trip)
    rows, cols = data.shape
    row = ",".join(["%.17g"] * dof + ["%d"] + ["%.3g"] * (cols - dof - 1)) + "\n"
    return (row * rows) % tuple(data.ravel().tolist()) if rows else ""


def _report(what: str, n: int, failed: int, dt: float) -> None:
    rate = n / dt if dt > 0 else math.inf
    print(f"kinchain: {n:,} {what} in {dt:.2f} s ({rate:,.0f} per second)", file=sys.stderr)
    if failed:
        print(f"kinchain: warning: {failed:,} of {n:,} rows not reached within the tolerance "
              f"(success 0 in the output; their q is the best found); exit status {NOT_CONVERGED}",
              file=sys.stderr)



def _solve_stream(args: argparse.Namespace, path: str, header: list[str], dof: int, what: str,
                  chunks: Any, solve: Any) -> int:
    """Stream the input `path` in chunks (``chunks(fh)`` yields ``(_, values, lines)``; `fh`
    is None for a Parquet/Arrow input) through ``solve(values, lines) -> (rows, success)`` to
    --out under `header` (CSV, or Parquet/Arrow by its extension, the success flag a boolean
    column), with progress on a terminal and the summary line; the input is closed, the output
    written whole or not at all."""
    fh = None if path != "-" and is_columnar(path) else _open_input(path)
    progress = _Progress(sys.stderr.isatty() and not args.no_progress, None)
    counts = [0, 0]
    t0 = time.perf_counter()
    types = ["float64"] * dof + ["bool"] + ["float64"] * (len(header) - dof - 1)
    try:
        with table_sink(args.out, header, lambda data: _format(data, dof), types) as write:
            for _, vals, lines in chunks(fh):
                data, success = solve(vals, lines)
                write(data)
                counts[0] += vals.shape[0]
                counts[1] += int((~success).sum())
                progress.update(counts[0], None)
            if counts[0] == 0:
                raise KinchainError(f"{path}: no rows found")
    finally:
        progress.close()
        if fh is not None and fh is not sys.stdin:
            fh.close()
    _report(what, counts[0], counts[1], time.perf_counter() - t0)
    return NOT_CONVERGED if counts[1] else 0

# ------------------------------------------------------------------------------ ik
def run_ik(args: argparse.Namespace) -> int:
    opts = _check_solver(args)
    if args.poses_file is None and args.out is not None:
        raise KinchainError("--out goes with --poses-file")
    if args.json and args.poses_file is not None:
        raise KinchainError("--json is for a single target (--pose); --poses-file writes a table")
    check_outputs({"--out": args.out}, [args.poses_file, args.robot])
    chain = load_robot(args)
    if args.frame:
        chain.frame_index(args.frame)
    q0 = None if args.q0 is None else parse_q(args.q0, chain, args.degrees)
    if q0 is not None:
        opts["q0"] = q0
    if args.frame:
        opts["frame"] = args.frame
    if args.free is not None and not args.all:
        raise KinchainError("--free goes with --all (the free parameters of a 4R/5R position family)")
    if args.all and (args.pose is None or args.frame):
        raise KinchainError("--all is for one --pose target of the end-effector (no --poses-file, no --frame)")
    if args.pose is not None:
        if len(args.pose) not in (3, 7):
            raise KinchainError(f"--pose expects x y z or x y z qw qx qy qz, got {len(args.pose)} values")
        vals = np.array([[parse_float(v, f"--pose value {i + 1}") for i, v in enumerate(args.pose)]])
        if args.all:
            return _ik_all(args, chain, _targets(vals)[0], q0)
        return _ik_single(args, chain, _targets(vals), opts)
    return _ik_batch(args, chain, opts)


def _ik_single(args: argparse.Namespace, chain: Chain, target: np.ndarray, opts: dict[str, Any]) -> int:
    res = chain.ik(target[0], **opts)
    r = {
        "robot": chain.name,
        "frame": args.frame or chain.frame_names[-1],
        "joint_names": list(chain.coordinate_names),
        "q": res.q.tolist(),
        "success": bool(res.success),
        "position_error": float(res.position_error),
        "rotation_error": float(res.rotation_error),
        "iterations": int(res.iterations),
        "seeds_used": int(res.seeds_used),
    }
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        shown = to_degrees(res.q, chain) if args.degrees else res.q
        qs = ", ".join(f"{n}={v:.12g}" for n, v in zip(r["joint_names"], shown, strict=True))
        print(f"robot: {chain.name} ({chain.dof} DOF), frame: {r['frame']}")
        print(f"q [{'deg for revolute, m' if args.degrees else 'rad, m'}]: {qs}")
        print(f"success: {r['success']}  residual: {r['position_error']:.3g} m, {r['rotation_error']:.3g} rad  "
              f"({r['iterations']} iterations, {r['seeds_used']} seeds)")
    if not res.success:
        print("kinchain: warning: target not reached within the tolerance; q is the best found; "
              f"exit status {NOT_CONVERGED}", file=sys.stderr)
        return NOT_CONVERGED
    return 0


def _ik_all(args: argparse.Namespace, chain: Chain, target: np.ndarray, q0: Any) -> int:
    """``ik --all``: every solution of one target, with the method, reason and singular flags."""
    seeds = args.seeds if args.seeds != 10 else 200  # the default of ik_all's fallback
    # the arm angle and the free parameters are angles: in degrees with --degrees, as the joints
    to_rad = math.radians if args.degrees else float
    free = None if args.free is None else [
        to_rad(parse_float(v, f"--free value {i + 1}")) for i, v in enumerate(args.free)]
    res = chain.ik_all(target, q_ref=q0, arm_angle=to_rad(args.arm_angle), free=free, tol=args.tol, seeds=seeds,
                       random_state=args.random_state)
    # a position family's free parameters (as given, or from the reference)
    fv = {} if res.free is None else dict(zip(res.free_names, res.free.tolist(), strict=True))
    n = int(res.count)
    sols = res.solutions()
    flags = [[f for f in ("shoulder", "elbow", "wrist") if res.flags[f][k]] for k in range(n)]
    if args.json:
        print(json.dumps({
            "robot": chain.name,
            "joint_names": list(chain.coordinate_names),
            "method": res.method,
            "reason": res.reason,
            "deviation": None if math.isnan(res.deviation) else res.deviation,
            "count": n,
            "q": sols.tolist(),
            "singular": flags,
            "branch": res.branch[:n].tolist(),
            "position_error": res.position_error[:n].tolist(),
            "rotation_error": res.rotation_error[:n].tolist(),
            **({"free": fv} if fv else {}),
        }, indent=2, ensure_ascii=False))
    else:
        print(f"robot: {chain.name} ({chain.dof} DOF): {n} solution{'s' * (n != 1)}, {res.method}")
        print(f"geometry: {res.reason}")
        if fv:
            print(f"free parameters [{'deg' if args.degrees else 'rad'}]: "
                  + ", ".join(f"{k} = {math.degrees(v) if args.degrees else v:.10g}" for k, v in fv.items()))
        unit = "deg for revolute, m" if args.degrees else "rad, m"
        print(f"q [{unit}] ({', '.join(chain.coordinate_names)}), sorted by the distance to the reference:")
        for k in range(n):
            shown = to_degrees(sols[k], chain) if args.degrees else sols[k]
            sing = f"  singular: {', '.join(flags[k])}" if flags[k] else ""
            print(f"  {k + 1:3d}: " + ", ".join(f"{v:.10g}" for v in shown)
                  + f"  (residual {res.position_error[k]:.1g} m, {res.rotation_error[k]:.1g} rad){sing}")
    if n == 0:
        print(f"kinchain: warning: no solution found; exit status {NOT_CONVERGED}", file=sys.stderr)
        return NOT_CONVERGED
    return 0


def _ik_batch(args: argparse.Namespace, chain: Chain, opts: dict[str, Any]) -> int:
    path = args.poses_file

    def solve(vals: np.ndarray, lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = chain.ik(_targets(vals, path, lines), **opts)
        data = _rows(res)
        if args.degrees:
            data[:, : chain.dof] = to_degrees(data[:, : chain.dof], chain)
        return data, res.success

    header = [*chain.coordinate_names, "success", "position_error", "rotation_error"]
    def chunks(fh: TextIO | None) -> Any:
        return _columnar_pose_chunks(path) if fh is None else _pose_chunks(fh, path)

    return _solve_stream(args, path, header, chain.dof, "targets", chunks, solve)


# ------------------------------------------------------------------------------ compensate
def run_compensate(args: argparse.Namespace) -> int:
    from kinchain.deploy import compensate
    from kinchain.loader import load

    opts = _check_solver(args)
    if not args.poses and args.nominal is None:
        raise KinchainError("--nominal NOMINAL is needed to compensate joint commands (or give --poses)")
    check_outputs({"--out": args.out}, [args.commands, args.calibrated, args.nominal])
    from kinchain.deploy import deflecting_table

    table = deflecting_table(args.calibrated) if args.base is None and args.tip is None else None
    cal = load(args.calibrated, base=args.base, tip=args.tip) if table is None else table.to_chain()
    if args.payload is not None:
        if table is None:
            raise KinchainError("--payload applies to a calibrated table with joint compliance or backlash")
        vals_p = [parse_float(x, "--payload") for x in args.payload.split(",")]
        if len(vals_p) not in (1, 4):
            raise KinchainError(f"--payload expects MASS or MASS,CX,CY,CZ, got {args.payload!r}")
        opts["payload"] = vals_p[0] if len(vals_p) == 1 else vals_p
    nb = args.nominal_base if args.nominal_base is not None else args.base
    nt = args.nominal_tip if args.nominal_tip is not None else args.tip
    if args.nominal is None and (args.nominal_base or args.nominal_tip):
        raise KinchainError("--nominal-base/--nominal-tip go with --nominal")
    nom = None if args.nominal is None else load(args.nominal, base=nb, tip=nt)
    if nom is not None and nom.dof != cal.dof:
        raise KinchainError(
            f"{args.nominal}: has {nom.dof} joint coordinates, {args.calibrated} has {cal.dof}"
        )
    path = args.commands

    def solve(vals: np.ndarray, lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if args.poses:
            res = compensate(cal if table is None else table, targets=_targets(vals, path, lines), **opts)
            data = _rows(res)
        else:
            if args.degrees:
                vals = to_radians(vals, cal)
            _check_commands(vals, cal, path, lines, args.degrees)
            res = compensate(cal if table is None else table, nom, vals, **opts)
            # the largest joint change: a jump to another IK branch stands out
            data = np.concatenate([_rows(res), np.abs(res.q - vals).max(axis=1)[:, None]], axis=1)
        if args.degrees:
            data[:, : cal.dof] = to_degrees(data[:, : cal.dof], cal)
        return data, res.success

    def chunks(fh: TextIO | None) -> Any:
        if fh is None:
            return _columnar_pose_chunks(path) if args.poses else columnar_chunks(path, cal)
        return _pose_chunks(fh, path) if args.poses else _chunks(fh, path, cal)

    header = [*cal.coordinate_names, "success", "position_error", "rotation_error"]
    if not args.poses:
        header.append("max_correction")
    return _solve_stream(args, path, header, cal.dof, "commands" if not args.poses else "targets", chunks, solve)


__all__ = ["CHUNK_ROWS", "register"]
