"""``kinchain dh ROBOT``: derive and print the DH table of any robot (modified or standard)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.cli._common import add_robot_argument, check_description_output, dumps_json, geom_tolerance, load_robot
from kinchain.kinematics.derive import GEOM_TOL, DerivedDH, derive_dh
from kinchain.kinematics.dh import DHRobot
from kinchain.kinematics.hayati import HayatiRobot

#: Text output shows values within this of 0 (m, rad) as 0 and angles within it of a multiple of
#: π/2 by their symbol: real URDF files round (π/2 written as 1.5708 leaves 5e-12 m offsets
#: after the derivation), while JSON, YAML, CSV and -o files keep every digit.
DISPLAY_TOL = 1e-9

FORMATS = ("table", "csv", "json", "yaml")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "dh",
        help="derive the DH table (with base/tool transforms and a self-check) of a robot",
        description="Derive the Denavit-Hartenberg table of ROBOT by the link-frame rules, with "
        "the base and tool transforms that make T_sb = T_s0 T_0n(q) T_nb reproduce the robot, the "
        "joint offsets and the self-check error. Units: m and rad (degrees with --degrees, "
        "millimetres with --mm, in every format and in the -o description, which states them).",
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
    p.add_argument("--degrees", action="store_true", help="angles in degrees (output and -o file)")
    p.add_argument("--mm", action="store_true", help="lengths in millimetres (output and -o file)")
    p.add_argument(
        "--tol", type=float, default=1e-9, help="self-check tolerance, m and rad (default 1e-9)"
    )
    p.add_argument(
        "--geom-tol", type=geom_tolerance, default=GEOM_TOL, metavar="RAD",
        help="tolerance of the special cases: axes within it of parallel are parallel, closer "
        f"than it times the robot's size intersecting (default {GEOM_TOL:g}; kept only when "
        "the self-check passes)",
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


def _columns(r: DHRobot | HayatiRobot) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(row keys, indexed column names) of a table in print order: modified (Craig), modified
    with Hayati's β, or standard."""
    if isinstance(r, HayatiRobot):
        return ("alpha", "a", "beta", "d", "theta"), ("alpha_{i-1}", "a_{i-1}", "beta_i", "d_i", "phi_i")
    if r.convention == "modified":
        return ("alpha", "a", "d", "theta"), ("alpha_{i-1}", "a_{i-1}", "d_i", "phi_i")
    return ("theta", "d", "a", "alpha"), ("theta_i", "d_i", "a_i", "alpha_i")


def _angle_text(x: float, degrees: bool) -> str:
    for k, sym in ((0, "0"), (1, "π/2"), (-1, "-π/2"), (2, "π"), (-2, "-π")):
        if abs(x - k * math.pi / 2) < DISPLAY_TOL:
            return f"{k * 90:g}" if degrees else sym
    return f"{math.degrees(x):.6g}" if degrees else f"{x:.6g}"


def _length_text(x: float, mm: bool = False) -> str:
    """A length for text output: 0 within `DISPLAY_TOL` m, else 6 significant digits."""
    if abs(x) < DISPLAY_TOL:
        return "0"
    return f"{x * 1000:.6g}" if mm else f"{x:.6g}"


def _rows(r: DHRobot | HayatiRobot, degrees: bool = False, mm: bool = False) -> list[dict[str, Any]]:
    """One dict per row: the plain keys a, alpha, (beta,) d, theta and the convention's indexed
    ones (modified: a_{i-1}, alpha_{i-1}, (beta_i,) d_i, phi_i; standard: a_i, alpha_i, d_i,
    theta_i), in m and rad (or mm, deg)."""
    lf = 1000.0 if mm else 1.0
    ang = math.degrees if degrees else float
    standard = isinstance(r, DHRobot) and r.convention == "standard"
    ia, ial, ith = ("a_i", "alpha_i", "theta_i") if standard else ("a_{i-1}", "alpha_{i-1}", "phi_i")
    rows = []
    for i in range(r.dof):
        var = ("theta" if standard else "phi") if r.joint_types[i] == "revolute" else "d"
        row: dict[str, Any] = {
            "i": i + 1,
            "joint": r.joint_names[i],
            "type": r.joint_types[i],
            "a": float(r.a[i]) * lf,
            "alpha": ang(float(r.alpha[i])),
        }
        if isinstance(r, HayatiRobot):
            row["beta"] = ang(float(r.beta[i]))
        row.update({"d": float(r.d[i]) * lf, "theta": ang(float(r.theta[i])), ia: float(r.a[i]) * lf,
                    ial: ang(float(r.alpha[i]))})
        if isinstance(r, HayatiRobot):
            row["beta_i"] = ang(float(r.beta[i]))
        row.update({"d_i": float(r.d[i]) * lf, ith: ang(float(r.theta[i])), "variable": f"{var}_{i + 1}"})
        rows.append(row)
    return rows


def _matrix_lines(T: np.ndarray, indent: str = "  ", mm: bool = False) -> list[str]:
    T = np.where(np.abs(T) < DISPLAY_TOL, 0.0, T)  # rounding in the source: -4.9e-12 -> 0
    if mm:
        T = T.copy()
        T[:3, 3] *= 1000.0
    return [indent + "[" + ", ".join(f"{x: .6g}" for x in row) + "]" for row in T]


def _table_lines(r: DHRobot | HayatiRobot, degrees: bool = False, mm: bool = False) -> list[str]:
    """Title, header and one line per row of a table (values in the asked units, rounding
    residues within `DISPLAY_TOL` shown as 0 or their symbol)."""
    unit = "deg" if degrees else "rad"
    lu = "mm" if mm else "m"
    if isinstance(r, HayatiRobot):
        title = ("modified (Craig) with Hayati's β: T_{i-1,i} = "
                 "Rot(x, α_{i-1}) Trans(x, a_{i-1}) Rot(y, β_i) Trans(z, d_i) Rot(z, φ_i)")
        cols = [f"α_{{i-1}} [{unit}]", f"a_{{i-1}} [{lu}]", f"β_i [{unit}]", f"d_i [{lu}]", f"φ_i [{unit}]"]
    elif r.convention == "modified":
        title = ("modified (Craig): T_{i-1,i} = "
                 "Rot(x, α_{i-1}) Trans(x, a_{i-1}) Trans(z, d_i) Rot(z, φ_i)")
        cols = [f"α_{{i-1}} [{unit}]", f"a_{{i-1}} [{lu}]", f"d_i [{lu}]", f"φ_i [{unit}]"]
    else:
        title = "standard (DH): T_{i-1,i} = Rot(z, θ_i) Trans(z, d_i) Trans(x, a_i) Rot(x, α_i)"
        cols = [f"θ_i [{unit}]", f"d_i [{lu}]", f"a_i [{lu}]", f"α_i [{unit}]"]
    keys, _ = _columns(r)
    body = []
    for row in _rows(r):  # m and rad: the units are applied by the text functions
        cells = [str(row["i"]), row["joint"], row["type"]]
        for k in keys:
            v = row[k]
            text = _angle_text(v, degrees) if k in ("alpha", "beta", "theta") else _length_text(v, mm)
            if (k == "theta" and row["type"] == "revolute") or (
                k == "d" and row["type"] == "prismatic"
            ):
                text = f"{text} + q{row['i']}" if text != "0" else f"q{row['i']}"
            cells.append(text)
        body.append(cells)
    head = ["i", "joint", "type", *cols]
    widths = [max(len(h), *(len(b[c]) for b in body)) for c, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return [
        f"DH table of {r.name!r}, {title}",
        fmt.format(*head),
        fmt.format(*("-" * w for w in widths)),
        *(fmt.format(*b) for b in body),
    ]


def _frame_lines(r: DHRobot | HayatiRobot, mm: bool = False) -> list[str]:
    lu = "mm" if mm else "m"
    return [
        f"T_s0 (base, frame {{0}} in {{s}}; translation in {lu}):",
        *_matrix_lines(np.asarray(r.base), mm=mm),
        f"T_nb (tool, {{b}} in frame {{{r.dof}}}; translation in {lu}):",
        *_matrix_lines(np.asarray(r.tool), mm=mm),
    ]


def format_table(res: DerivedDH, degrees: bool = False, mm: bool = False) -> str:
    r = res.robot
    unit = "deg" if degrees else "rad"
    lu = "mm" if mm else "m"
    out = _table_lines(r, degrees, mm)
    offs = ", ".join(
        (_angle_text(float(o), degrees) + (f" {unit}" if t == "revolute" else ""))
        if t == "revolute"
        else f"{_length_text(float(o), mm)} {lu}"
        for o, t in zip(res.offsets, r.joint_types, strict=True)
    )
    out.append(f"joint offsets (DH joint value at q = 0): {offs}")
    out += _frame_lines(r, mm)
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


def format_csv(res: DerivedDH | HayatiRobot, degrees: bool = False, mm: bool = False) -> str:
    """The table as CSV, full precision, the unit in each column's name."""
    r = res if isinstance(res, HayatiRobot) else res.robot
    unit = "deg" if degrees else "rad"
    lu = "mm" if mm else "m"
    keys, heads = _columns(r)
    names = [f"{h}_{unit if k in ('alpha', 'beta', 'theta') else lu}" for k, h in zip(keys, heads, strict=True)]
    lines = ["i,joint,type," + ",".join(names) + ",variable"]
    for row in _rows(r, degrees, mm):
        vals = [repr(row[k]) for k in keys]
        lines.append(
            f"{row['i']},{_csv(row['joint'])},{row['type']},"
            + ",".join(vals)
            + f",{row['variable']}"
        )
    return "\n".join(lines)


def _csv(text: str) -> str:
    return '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n') else text


def _units(degrees: bool, mm: bool) -> dict[str, str]:
    return {"length": "mm" if mm else "m", "angle": "deg" if degrees else "rad"}


def _frames(r: DHRobot | HayatiRobot, mm: bool) -> tuple[list[list[float]], list[list[float]]]:
    """Base and tool as nested lists, translations in mm where asked."""
    base, tool = np.array(r.base, dtype=float), np.array(r.tool, dtype=float)
    if mm:
        base[:3, 3] *= 1000.0
        tool[:3, 3] *= 1000.0
    return base.tolist(), tool.tolist()


def as_dict(res: DerivedDH, degrees: bool = False, mm: bool = False) -> dict[str, Any]:
    """Everything `kinchain dh` reports, as plain data, full precision: m and rad, or mm and
    deg where asked (``units`` says which; the self-check errors stay in m and rad)."""
    r = res.robot
    lf = 1000.0 if mm else 1.0
    offsets = [float(x) * (lf if t == "prismatic" else 1.0) for x, t in zip(res.offsets, r.joint_types, strict=True)]
    if degrees:
        offsets = [math.degrees(x) if t == "revolute" else x for x, t in zip(offsets, r.joint_types, strict=True)]
    base, tool = _frames(r, mm)
    return {
        "name": r.name,
        "convention": r.convention,
        "units": _units(degrees, mm),
        "rows": _rows(r, degrees, mm),
        "offsets": offsets,
        "base": base,
        "tool": tool,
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


# ------------------------------------------------------------------ a table with Hayati's β
def beta_model(args: argparse.Namespace) -> HayatiRobot | None:
    """The table of ROBOT when it is a DH description with a non-zero Hayati β (a calibrated
    table, printed as it is), else None (the usual derivation of `kinchain dh` serves)."""
    from kinchain.loader import DESCRIPTION_SUFFIXES

    if not str(args.robot).lower().endswith(DESCRIPTION_SUFFIXES) or args.base or args.tip:
        return None
    from kinchain.description import load_description  # a description file: its reader

    try:
        table = load_description(args.robot, as_model=True)
    except KinchainError:
        return None  # not a DH file: the usual path reports any problem
    if table.is_plain_dh:
        return None
    if args.convention == "standard":
        raise KinchainError(
            f"{args.robot}: rows {[i + 1 for i in range(table.dof) if table.beta[i] != 0]} carry Hayati's beta, "
            "which the standard convention cannot hold; print it in the modified convention (the default)"
        )
    return table


def beta_dict(table: HayatiRobot, samples: int, max_error: float, degrees: bool = False,
              mm: bool = False) -> dict[str, Any]:
    """A table with β as plain data, full precision, in the asked units (``units``)."""
    base, tool = _frames(table, mm)
    return {"name": table.name, "convention": "modified+beta", "units": _units(degrees, mm),
            "rows": _rows(table, degrees, mm), "base": base, "tool": tool,
            "self_check": {"samples": samples, "max_error": max_error}}


def _run_beta(args: argparse.Namespace, table: HayatiRobot) -> int:
    """Print (and with -o save) a modified-DH table with Hayati's β, base and tool, checked
    against the robot the file loads as."""
    from kinchain.loader import load

    chain = load(args.robot)
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (max(args.samples, 1), table.dof))
    err = float(np.abs(chain.fk(q) - table.fk(q)).max())
    if args.format == "table":
        text = "\n".join([
            *_table_lines(table, args.degrees, args.mm),
            *_frame_lines(table, args.mm),
            f"self-check: the table against {args.robot} at {q.shape[0]} configurations: max error {err:.3g}",
        ])
    elif args.format == "csv":
        text = format_csv(table, args.degrees, args.mm)
    else:
        data = beta_dict(table, int(q.shape[0]), err, args.degrees, args.mm)
        json_text = args.format == "json"
        text = dumps_json(data, "the DH table", indent=2, ensure_ascii=False) if json_text else format_yaml(data)
    _write(args, table, text)
    return 0


def _write(args: argparse.Namespace, table: DHRobot | HayatiRobot, text: str) -> None:
    """-o (in the asked units, which the file states), then the text."""
    if args.output:
        from kinchain.description import save_description  # the writer only where a file is asked for

        save_description(table, args.output, length_unit="mm" if args.mm else "m",
                         angle_unit="deg" if args.degrees else "rad")
    print(text)
    if args.output:
        print(f"kinchain: wrote {args.output}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    if args.output:
        check_description_output(args.output, [args.robot], force=args.force)
    beta = beta_model(args)  # a calibrated table with Hayati's β: printed as it is
    if beta is not None:
        return _run_beta(args, beta)
    chain = load_robot(args)
    res = derive_dh(chain, args.convention, tol=args.tol, geom_tol=args.geom_tol, samples=args.samples)
    if args.format == "table":
        text = format_table(res, args.degrees, args.mm)
    elif args.format == "csv":
        text = format_csv(res, args.degrees, args.mm)
    elif args.format == "json":
        text = dumps_json(as_dict(res, args.degrees, args.mm), "the DH table", indent=2, ensure_ascii=False)
    else:
        text = format_yaml(as_dict(res, args.degrees, args.mm))
    _write(args, res.robot, text)
    return 0
