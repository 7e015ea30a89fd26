"""``kinchain dh ROBOT``: derive and print the DH table of any robot (modified or standard)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from kinchain.cli._common import add_robot_argument, check_description_output, dumps_json, load_robot
from kinchain.description import save_description
from kinchain.kinematics.derive import DerivedDH, derive_dh

FORMATS = ("table", "csv", "json", "yaml")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "dh",
        help="derive the DH table (with base/tool transforms and a self-check) of a robot",
        description="Derive the Denavit-Hartenberg table of ROBOT by the link-frame rules, with "
        "the base and tool transforms that make T_sb = T_s0 T_0n(q) T_nb reproduce the robot, the "
        "joint offsets and the self-check error. Units: m and rad (or degrees with --degrees).",
    )
    add_robot_argument(p)
    p.add_argument(
        "--convention",
        choices=("modified", "standard"),
        default="modified",
        help="modified (Craig, default) or standard (Denavit-Hartenberg) convention",
    )
    p.add_argument(
        "--format", choices=FORMATS, default="table", help="output format (default: table)"
    )
    p.add_argument("--degrees", action="store_true", help="print angles in degrees (table and csv)")
    p.add_argument(
        "--tol", type=float, default=1e-9, help="self-check tolerance, m and rad (default 1e-9)"
    )
    p.add_argument(
        "--samples",
        type=int,
        default=64,
        help="random configurations of the self-check (default 64)",
    )
    p.add_argument(
        "-o",
        "--output",
        metavar="FILE.toml|FILE.yaml",
        help="also write the table as a kinchain description file",
    )
    p.add_argument("--force", action="store_true", help="allow -o to overwrite the input ROBOT file")
    p.set_defaults(func=run)


def _headers(conv: str) -> tuple[str, str, str, str]:
    if conv == "modified":
        return "alpha_{i-1}", "a_{i-1}", "d_i", "phi_i"
    return "theta_i", "d_i", "a_i", "alpha_i"


def _angle_text(x: float, degrees: bool) -> str:
    if degrees:
        return f"{math.degrees(x):.6g}"
    for k, sym in ((0, "0"), (1, "π/2"), (-1, "-π/2"), (2, "π"), (-2, "-π")):
        if abs(x - k * math.pi / 2) < 1e-12:
            return sym
    return f"{x:.6g}"


def _rows(res: DerivedDH) -> list[dict[str, Any]]:
    r = res.robot
    rows = []
    for i in range(r.dof):
        var = (
            ("theta" if r.convention == "standard" else "phi")
            if r.joint_types[i] == "revolute"
            else "d"
        )
        rows.append(
            {
                "i": i + 1,
                "joint": r.joint_names[i],
                "type": r.joint_types[i],
                "a": float(r.a[i]),
                "alpha": float(r.alpha[i]),
                "d": float(r.d[i]),
                "theta": float(r.theta[i]),
                "variable": f"{var}_{i + 1}",
            }
        )
    return rows


def _matrix_lines(T: np.ndarray, indent: str = "  ") -> list[str]:
    return [indent + "[" + ", ".join(f"{x: .6g}" for x in row) + "]" for row in T]


def format_table(res: DerivedDH, degrees: bool = False) -> str:
    r = res.robot
    unit = "deg" if degrees else "rad"
    if r.convention == "modified":
        title = ("modified (Craig): T_{i-1,i} = "
                 "Rot(x, α_{i-1}) Trans(x, a_{i-1}) Trans(z, d_i) Rot(z, φ_i)")
        cols = [f"α_{{i-1}} [{unit}]", "a_{i-1} [m]", "d_i [m]", f"φ_i [{unit}]"]
        keys = ["alpha", "a", "d", "theta"]
    else:
        title = "standard (DH): T_{i-1,i} = Rot(z, θ_i) Trans(z, d_i) Trans(x, a_i) Rot(x, α_i)"
        cols = [f"θ_i [{unit}]", "d_i [m]", "a_i [m]", f"α_i [{unit}]"]
        keys = ["theta", "d", "a", "alpha"]
    rows = _rows(res)
    body = []
    for row in rows:
        cells = [str(row["i"]), row["joint"], row["type"]]
        for k in keys:
            v = row[k]
            text = _angle_text(v, degrees) if k in ("alpha", "theta") else f"{v:.6g}"
            if (k == "theta" and row["type"] == "revolute") or (
                k == "d" and row["type"] == "prismatic"
            ):
                text = f"{text} + q{row['i']}" if text != "0" else f"q{row['i']}"
            cells.append(text)
        body.append(cells)
    head = ["i", "joint", "type", *cols]
    widths = [max(len(h), *(len(b[c]) for b in body)) for c, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [
        f"DH table of {r.name!r}, {title}",
        fmt.format(*head),
        fmt.format(*("-" * w for w in widths)),
    ]
    out += [fmt.format(*b) for b in body]
    offs = ", ".join(
        (_angle_text(float(o), degrees) + (f" {unit}" if t == "revolute" else ""))
        if t == "revolute"
        else f"{float(o):.6g} m"
        for o, t in zip(res.offsets, r.joint_types, strict=True)
    )
    out.append(f"joint offsets (DH joint value at q = 0): {offs}")
    out.append("T_s0 (base, frame {0} in {s}):")
    out += _matrix_lines(r.base)
    out.append(f"T_nb (tool, {{b}} in frame {{{r.dof}}}):")
    out += _matrix_lines(r.tool)
    out.append(_check_line(res))
    out.append("notes:")
    out += [f"  - {n}" for n in res.notes]
    return "\n".join(out)


def _check_line(res: DerivedDH) -> str:
    if not res.samples:
        return "self-check: not run"
    return (
        f"self-check: T_s0 T_0n(q) T_nb against the robot's FK at {res.samples} configurations: "
        f"max position error {res.position_error:.3g} m, "
        f"max rotation error {res.rotation_error:.3g} rad"
    )


def format_csv(res: DerivedDH, degrees: bool = False) -> str:
    conv = res.robot.convention
    unit = "deg" if degrees else "rad"
    h = _headers(conv)
    keys = ["alpha", "a", "d", "theta"] if conv == "modified" else ["theta", "d", "a", "alpha"]
    names = [f"{h[0]}_{unit}", f"{h[1]}_m", f"{h[2]}_m", f"{h[3]}_{unit}"]
    lines = ["i,joint,type," + ",".join(names) + ",variable"]
    for row in _rows(res):
        vals = []
        for k in keys:
            v = row[k]
            vals.append(repr(math.degrees(v) if degrees and k in ("alpha", "theta") else v))
        lines.append(
            f"{row['i']},{_csv(row['joint'])},{row['type']},"
            + ",".join(vals)
            + f",{row['variable']}"
        )
    return "\n".join(lines)


def _csv(text: str) -> str:
    return '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n') else text


def as_dict(res: DerivedDH) -> dict[str, Any]:
    """Everything `kinchain dh` reports, as plain data (m, rad)."""
    r = res.robot
    return {
        "name": r.name,
        "convention": r.convention,
        "units": {"length": "m", "angle": "rad"},
        "rows": _rows(res),
        "offsets": [float(x) for x in res.offsets],
        "base": r.base.tolist(),
        "tool": r.tool.tolist(),
        "self_check": {
            "samples": res.samples,
            "position_error_m": res.position_error,
            "rotation_error_rad": res.rotation_error,
        },
        "notes": list(res.notes),
    }


def format_yaml(data: Any, indent: int = 0) -> str:
    """Block-style YAML for dicts, lists, strings and numbers (enough for `as_dict`)."""
    pad = " " * indent
    lines: list[str] = []
    if isinstance(data, dict):
        for k, v in data.items():
            if isinstance(v, (dict, list)) and v and not _flat_list(v):
                lines.append(f"{pad}{k}:")
                lines.append(format_yaml(v, indent + 2))
            else:
                lines.append(f"{pad}{k}: {_scalar(v)}")
    elif isinstance(data, list):
        for v in data:
            if isinstance(v, dict):
                sub = format_yaml(v, indent + 2).split("\n")
                lines.append(f"{pad}- {sub[0].lstrip()}")
                lines += sub[1:]
            else:
                lines.append(f"{pad}- {_scalar(v)}")
    return "\n".join(lines)


def _flat_list(v: Any) -> bool:
    return isinstance(v, list) and all(
        isinstance(x, (int, float))
        or (isinstance(x, list) and all(isinstance(y, (int, float)) for y in x))
        for x in v
    )


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return ".nan"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    if isinstance(v, dict) and not v:
        return "{}"
    return json.dumps(v)


def run(args: argparse.Namespace) -> int:
    if args.output:
        check_description_output(args.output, [args.robot], force=args.force)
    chain = load_robot(args)
    res = derive_dh(chain, args.convention, tol=args.tol, samples=args.samples)
    if args.format == "table":
        text = format_table(res, args.degrees)
    elif args.format == "csv":
        text = format_csv(res, args.degrees)
    elif args.format == "json":
        text = dumps_json(as_dict(res), "the DH table", indent=2, ensure_ascii=False)
    else:
        text = format_yaml(as_dict(res))
    if args.output:
        save_description(res.robot, args.output)
    print(text)
    if args.output:
        print(f"kinchain: wrote {args.output}", file=sys.stderr)
    return 0
