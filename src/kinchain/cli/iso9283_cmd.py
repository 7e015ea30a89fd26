"""``kinchain iso9283 plan ROBOT`` (the ISO 9283 cube, test poses and command file) and
``kinchain iso9283 report MEASUREMENTS`` (the static performance characteristics as text,
JSON and a self-contained HTML page)."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from typing import Any

from kinchain.cli._common import (
    add_robot_argument,
    check_outputs,
    dumps_json,
    load_robot_model,
    parse_float,
    write_output,
)
from kinchain.cli._measure import add_measurement_options


def register(sub: Any) -> None:
    p = sub.add_parser(
        "iso9283",
        help="ISO 9283 performance tests: plan the cube and test poses, report AP, RP, vAP, AD, RD, drift",
        description="ISO 9283:1998 static performance characteristics (see docs/iso9283.md).",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    pl = actions.add_parser(
        "plan",
        help="place the ISO cube and the test poses P1-P5 for ROBOT and write the command file",
        description="Place the ISO 9283 cube (the largest one ROBOT reaches, or --center/--side), its test "
        "plane C1-C2-C7-C8 and the poses P1-P5, with the approach directions of the multi-directional test; "
        "check each with IK within the joint limits; write the command file (joint and Cartesian).",
    )
    add_robot_argument(pl)
    pl.add_argument("--center", metavar="X,Y,Z", help="the cube's centre in the base frame (m)")
    pl.add_argument("--side", type=float, help="the cube's side (m); with --center the cube is taken as given")
    pl.add_argument("--abc", metavar="A,B,C",
                    help="the test orientation: angles about x, y, z in degrees (R = Rz(c) Ry(b) Rx(a))")
    pl.add_argument("--fraction", type=float, default=0.1,
                    help="P2-P5 at this fraction of the diagonal from the corners (0.08-0.12, default 0.10)")
    pl.add_argument("--cycles", type=int, default=30, help="cycles of each test (default 30, as the standard)")
    pl.add_argument("--approach-distance", type=float, help="distance of the approach points (m; default side/10)")
    pl.add_argument("--samples", type=int, default=4000, help="workspace samples of the cube search (default 4000)")
    pl.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    pl.add_argument("-o", "--output", metavar="CSV", help="write the command file (one row per visit)")
    pl.add_argument("--json", metavar="PATH", help="write the plan as JSON ('-' for stdout)")
    pl.set_defaults(func=run_plan)

    rp = actions.add_parser(
        "report",
        help="ISO 9283 characteristics of a test run (text, --json, --html)",
        description="Rows are visits of commanded poses: pose_id, cmd_x, cmd_y, cmd_z (cmd_qw..cmd_qz), the "
        "measured x, y, z (qw..qz), and optionally direction (approach label), cycle and time (s). AP and "
        "RP use the visits of direction 'cycle' (the pose test; else a pose's first direction); the other "
        "directions of a pose feed vAP; AD/RD pair the visits by cycle.",
    )
    rp.add_argument("measurements", help="the test run (CSV)")
    rp.add_argument("--before", metavar="CSV", help="a second session (e.g. before calibration), shown beside")
    rp.add_argument("--robot", help="a robot: drawn in its test poses; its FK gives the commanded poses "
                    "where the file has no cmd_* columns")
    rp.add_argument("--plan", metavar="PLAN_JSON",
                    help="the `iso9283 plan --json` file: its cube is drawn with --robot")
    rp.add_argument("--pairs", metavar="A:B[,C:D]", help="pose pairs for AD and RD (default P2:P4)")
    rp.add_argument("--drift-block", type=int, default=10, help="visits per group for the drift (default 10)")
    rp.add_argument("--json", metavar="PATH", help="write the characteristics as JSON ('-' for stdout)")
    rp.add_argument("--html", metavar="PATH", help="write a self-contained HTML report")
    add_measurement_options(rp)
    rp.set_defaults(func=run_report)


def _floats(text: str | None, flag: str, n: int) -> list[float] | None:
    if text is None:
        return None
    parts = [t for t in text.replace(" ", ",").split(",") if t]
    if len(parts) != n:
        from kinchain._validation import KinchainError

        raise KinchainError(f"{flag} expects {n} comma-separated numbers, got {text!r}")
    return [parse_float(t, flag) for t in parts]


def _fmt(v: Any) -> str:
    return v if isinstance(v, str) else str(v) if isinstance(v, int) else f"{float(v):.12g}"


def run_plan(args: argparse.Namespace) -> int:
    import numpy as np

    from kinchain.calibration.iso9283_plan import command_rows, plan_iso9283
    from kinchain.lie.coords import matrix_from_euler

    check_outputs({"-o": args.output, "--json": args.json}, [args.robot])
    robot = load_robot_model(args)
    center = _floats(args.center, "--center", 3)
    abc = _floats(args.abc, "--abc", 3)
    R = None if abc is None else matrix_from_euler(np.radians(abc), "xyz")
    plan = plan_iso9283(robot, center=center, side=args.side, orientation=R, fraction=args.fraction,
                        cycles=args.cycles, approach_distance=args.approach_distance, samples=args.samples,
                        seed=args.seed)
    deg = 180 / math.pi
    L = [f"ISO 9283 test plan for {plan.robot}: cube centre ({', '.join(f'{v:.4f}' for v in plan.center)}) m, "
         f"side {plan.side:.4f} m" + (" (the largest found)" if plan.searched else " (given)"),
         f"test plane C1-C2-C7-C8; P2-P5 at {plan.fraction:.0%} of the diagonal from the corners; "
         f"orientation {plan.orientation}; {plan.cycles} cycles"]
    from kinchain.calibration.iso9283 import abc_angles

    for pid, T in plan.poses.items():
        a = abc_angles(T[:3, :3])[0] * deg
        L.append(f"  {pid}: x {T[0, 3]:9.4f}  y {T[1, 3]:9.4f}  z {T[2, 3]:9.4f} m   "
                 f"a {a[0]:8.3f}  b {a[1]:8.3f}  c {a[2]:8.3f} deg")
    bad = [c for c in plan.checks if not c["success"]]
    margins = [c["limit_margin"] for c in plan.checks if c["limit_margin"] is not None]
    L.append(f"IK checks: {len(plan.checks) - len(bad)} of {len(plan.checks)} reached within the joint limits"
             + (f" (smallest margin to a limit {min(margins):.4g})" if margins else ""))
    L.extend(f"  NOT reached: {c['what']} (position error {c['position_error']:.3g} m)" for c in bad)
    L.extend(f"note: {n}" for n in plan.notes)
    if args.output:
        header, rows = command_rows(plan)
        comment = [f"# ISO 9283 command file for {plan.robot} by kinchain iso9283 plan",
                   f"# cube centre {plan.center.tolist()} m, side {plan.side!r} m; "
                   f"joints q1..q{len(plan.joint_names)}: "
                   f"{', '.join(plan.joint_names)}",
                   "# one row per visit: move to via_* then to cmd_* (joint form: via_q*, q*), measure; "
                   "add the measured x, y, z (qw, qx, qy, qz) and time to get the test run"]
        body = "\n".join([*comment, ",".join(header), *(",".join(_fmt(v) for v in r) for r in rows)]) + "\n"
        write_output(args.output, body)
        L.append(f"command file written to {args.output} ({len(rows)} visits)")
    if args.json:
        if not write_output(args.json, dumps_json(plan.to_dict(), "the plan", indent=2) + "\n"):
            return 0 if plan.ok else 1
    sys.stdout.write("\n".join(L) + "\n")
    return 0 if plan.ok else 1


def _pairs(text: str | None) -> list[tuple[str, str]] | None:
    if text is None:
        return None
    from kinchain._validation import KinchainError

    out = []
    for item in text.split(","):
        a, sep, b = item.partition(":")
        if not sep or not a or not b:
            raise KinchainError(f"--pairs expects A:B[,C:D], got {text!r}")
        out.append((a.strip(), b.strip()))
    return out


def _read(args: argparse.Namespace, path: str, robot: Any = None) -> Any:
    from kinchain.calibration.iso9283 import read_iso9283

    return read_iso9283(path, robot=robot, columns=args.columns, length_unit=args.length_unit,
                        angle_unit=args.angle_unit, joint_length_unit=args.joint_length_unit)


def _cube(path: str) -> tuple[Any, float]:
    """(centre, side) of the cube of a `kinchain iso9283 plan --json` file."""
    import json

    import numpy as np

    from kinchain._validation import KinchainError

    try:
        with open(path, encoding="utf-8") as fh:
            cube = json.loads(fh.read(16 << 20))["cube"]
        c, s = np.array(cube["center"], dtype=float), float(cube["side"])
    except FileNotFoundError:
        raise KinchainError(f"{path}: no such file") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise KinchainError(f"{path}: not a `kinchain iso9283 plan --json` file ({exc})") from None
    if c.shape != (3,) or not np.all(np.isfinite(c)) or not (math.isfinite(s) and s > 0):
        raise KinchainError(f"{path}: the cube needs a centre of 3 numbers and a side > 0")
    return c, s


def run_report(args: argparse.Namespace) -> int:
    from kinchain.calibration.html_report import iso9283_html, provenance
    from kinchain.calibration.iso9283 import iso9283_report

    check_outputs({"--json": args.json, "--html": args.html}, [args.measurements, args.before, args.robot, args.plan])
    cube = _cube(args.plan) if args.plan else None
    robot = None
    if args.robot:
        from kinchain.loader import load

        robot = load(args.robot)
    pairs = _pairs(args.pairs)

    def session(path: str) -> tuple[Any, Any, dict[str, Any]]:
        data = _read(args, path)
        fk_model = None
        if data.meas.cmd_position is None and robot is not None:
            # the commanded poses are the robot's FK at the rows' joint values (named as its joints)
            from kinchain.calibration.model import as_model

            fk_model = as_model(robot)
            data = _read(args, path, fk_model)
        rep = iso9283_report(data, fk_model, pairs=pairs, drift_block=args.drift_block)
        return rep, data, provenance(path, robot=None if robot is None else robot.name)

    rep, data, prov = session(args.measurements)
    before = session(args.before) if args.before else None
    text = rep.text()
    if before is not None:
        text = "before (" + str(args.before) + "):\n" + before[0].text() + "\nafter:\n" + text
    payload: dict[str, Any] = {**rep.to_dict(), "provenance": prov}
    if before is not None:
        payload = {"before": {**before[0].to_dict(), "provenance": before[2]}, "after": payload}
    if args.html:
        qs = None
        if robot is not None:
            qs = _robot_q(robot, data, rep)
        command = "kinchain " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else None
        prov["command"] = command
        page = iso9283_html(rep, data, prov, before=before, robot=robot, robot_q=qs, cube=cube, text=text)
        write_output(args.html, page)
        text += f"HTML report written to {args.html}\n"
    if args.json:
        if not write_output(args.json, dumps_json(payload, "the ISO 9283 report", indent=2) + "\n"):
            return 0
    sys.stdout.write(text)
    return 0


def _robot_q(robot: Any, data: Any, rep: Any) -> dict[str, Any]:
    """Joint values per pose: the file's (first visit) where it has as many joint columns as
    the robot joints, else IK of the commanded pose."""
    import numpy as np

    chain = robot.to_chain() if hasattr(robot, "to_chain") else robot
    out = {}
    q = data.meas.q
    idx = {int(line): k for k, line in enumerate(data.meas.lines)}
    for p in rep.poses:
        k = idx[int(p["lines"][0])]
        if q.shape[1] == chain.dof:
            out[p["pose_id"]] = q[k]
        else:
            r = chain.ik(np.asarray(p["cmd_position"]))
            if bool(r.success):
                out[p["pose_id"]] = np.asarray(r.q)
    return out
