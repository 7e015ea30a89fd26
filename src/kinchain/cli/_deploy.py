"""CLI pieces for deploying a calibration into a URDF (used by ``kinchain calibrate
--patch-urdf`` and ``kinchain patch-urdf``); the work is `kinchain.urdf.patch.patch_urdf`."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from kinchain._validation import KinchainError


def add_patch_option(p: argparse.ArgumentParser) -> None:
    """``--patch-urdf ORIGINAL.urdf``: -o then names the patched URDF to write."""
    p.add_argument(
        "--patch-urdf",
        metavar="ORIGINAL",
        help="write the calibration into this URDF (only the chain's joint origins change) "
        "and save it as -o FILE.urdf",
    )


def check_patch(args: argparse.Namespace, output: str | None = None) -> None:
    """Refuse, before any work, a missing/xacro original or an -o that is not a .urdf path."""
    original = getattr(args, "patch_urdf", None)
    if original is None:
        return
    out = output if output is not None else args.output
    if not out:
        raise KinchainError("--patch-urdf needs -o OUTPUT.urdf (the patched file)")
    if not str(out).lower().endswith(".urdf") and out != "-":
        raise KinchainError(f"{out}: expected the patched URDF to end in .urdf")
    if str(original).lower().endswith(".xacro"):
        raise KinchainError(f"{original}: expand the xacro file first (xacro in.xacro > in.urdf) and patch that")
    if not Path(original).is_file():
        raise KinchainError(f"{original}: no such file")
    if out != "-" and Path(out).exists() and Path(out).resolve() == Path(original).resolve() \
            and not getattr(args, "force", False):
        raise KinchainError(f"{out}: is the original URDF; refusing to overwrite it (use --force)")


def write_patched(args: argparse.Namespace, calibrated: Any, output: str | None = None) -> str:
    """Patch args.patch_urdf with `calibrated` (a CalibrationResult, KinematicModel, Chain or
    file) and write it to -o; returns a line for the report."""
    from kinchain.cli._common import write_output
    from kinchain.urdf.patch import patch_urdf

    model = getattr(calibrated, "model", calibrated)
    out = output if output is not None else args.output
    text = patch_urdf(args.patch_urdf, model, base=args.base, tip=args.tip)
    write_output(out, text)
    return f"calibrated URDF written to {out} (joint origins of {args.patch_urdf} patched)\n"


# ------------------------------------------------------------------ `kinchain dh` of a β table
def beta_model(args: argparse.Namespace) -> Any:
    """The `KinematicModel` of ROBOT when it is a DH description with a non-zero Hayati β
    (a calibrated table), else None (the usual derivation of `kinchain dh` serves)."""
    from kinchain.loader import DESCRIPTION_SUFFIXES

    if not str(args.robot).lower().endswith(DESCRIPTION_SUFFIXES) or args.base or args.tip:
        return None
    from kinchain.description import load_description

    try:
        model = load_description(args.robot, as_model=True)
    except KinchainError:
        return None  # not a DH file: the usual path reports any problem
    if model.is_plain_dh:
        return None
    if args.convention == "standard":
        raise KinchainError(
            f"{args.robot}: rows {[i + 1 for i in range(model.dof) if model.beta[i] != 0]} carry Hayati's beta, "
            "which the standard convention cannot hold; print it in the modified convention (the default)"
        )
    return model


def beta_rows(model: Any) -> list[dict[str, Any]]:
    rows = []
    for i in range(model.dof):
        rows.append({
            "i": i + 1, "joint": model.joint_names[i], "type": model.joint_types[i],
            "alpha": float(model.alpha[i]), "a": float(model.a[i]), "beta": float(model.beta[i]),
            "d": float(model.d[i]), "theta": float(model.theta[i]),
            "variable": f"{'phi' if model.joint_types[i] == 'revolute' else 'd'}_{i + 1}",
        })
    return rows


def print_beta_table(args: argparse.Namespace, model: Any) -> int:
    """Print (and with -o save) a modified-DH table with Hayati's β, base and tool."""
    import json
    import math
    import sys

    import numpy as np

    from kinchain.cli.dh_cmd import _angle_text, _csv, _matrix_lines, format_yaml
    from kinchain.description import save_description
    from kinchain.loader import load

    chain = load(args.robot)
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (max(args.samples, 1), model.dof))
    err = float(np.abs(chain.fk(q) - model.fk(q)).max())
    rows = beta_rows(model)
    deg = args.degrees
    unit = "deg" if deg else "rad"
    if args.format == "table":
        keys = ["alpha", "a", "beta", "d", "theta"]
        head = ["i", "joint", "type", f"α_{{i-1}} [{unit}]", "a_{i-1} [m]", f"β_i [{unit}]", "d_i [m]",
                f"φ_i [{unit}]"]
        body = []
        for r in rows:
            cells = [str(r["i"]), r["joint"], r["type"]]
            for k in keys:
                v = r[k]
                t = _angle_text(v, deg) if k in ("alpha", "beta", "theta") else f"{v:.9g}"
                if (k == "theta" and r["type"] == "revolute") or (k == "d" and r["type"] == "prismatic"):
                    t = f"{t} + q{r['i']}" if t != "0" else f"q{r['i']}"
                cells.append(t)
            body.append(cells)
        widths = [max(len(h), *(len(b[c]) for b in body)) for c, h in enumerate(head)]
        fmt = "  ".join(f"{{:<{w}}}" for w in widths)
        out = [
            f"DH table of {model.name!r}, modified (Craig) with Hayati's β: T_{{i-1,i}} = "
            "Rot(x, α_{i-1}) Trans(x, a_{i-1}) Rot(y, β_i) Trans(z, d_i) Rot(z, φ_i)",
            fmt.format(*head), fmt.format(*("-" * w for w in widths)), *(fmt.format(*b) for b in body),
            "T_s0 (base, frame {0} in {s}):", *_matrix_lines(np.asarray(model.base)),
            f"T_nb (tool, {{b}} in frame {{{model.dof}}}):", *_matrix_lines(np.asarray(model.tool)),
            f"self-check: the table against {args.robot} at {q.shape[0]} configurations: max error {err:.3g}",
        ]
        text = "\n".join(out)
    elif args.format == "csv":
        lines = [f"i,joint,type,alpha_{{i-1}}_{unit},a_{{i-1}}_m,beta_i_{unit},d_i_m,phi_i_{unit},variable"]
        for r in rows:
            ang = (lambda v: repr(math.degrees(v))) if deg else repr
            lines.append(f"{r['i']},{_csv(r['joint'])},{r['type']},{ang(r['alpha'])},{r['a']!r},"
                         f"{ang(r['beta'])},{r['d']!r},{ang(r['theta'])},{r['variable']}")
        text = "\n".join(lines)
    else:
        data = {"name": model.name, "convention": "modified+beta", "units": {"length": "m", "angle": "rad"},
                "rows": rows, "base": np.asarray(model.base).tolist(), "tool": np.asarray(model.tool).tolist(),
                "self_check": {"samples": int(q.shape[0]), "max_error": err}}
        text = json.dumps(data, indent=2, ensure_ascii=False) if args.format == "json" else format_yaml(data)
    if args.output:
        save_description(model, args.output)
    print(text)
    if args.output:
        print(f"kinchain: wrote {args.output}", file=sys.stderr)
    return 0
