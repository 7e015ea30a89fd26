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
    note = ""
    if getattr(model, "has_deflection", False):
        # a URDF holds geometry: the joint compliance and backlash stay in the description
        comment = (
            "<!-- kinchain: this patch holds the calibrated geometry only. The calibration also estimated joint "
            "compliance/backlash (q_eff = q + c tau(q) + b tanh(tau/tau0)), which a URDF cannot hold: they are "
            "in the calibrated description (calibrate -o CAL.toml), which kinchain evaluate and compensate use. -->"
        )
        head, sep, rest = text.partition("?>")
        text = f"{head}{sep}\n{comment}{rest}" if sep else f"{comment}\n{text}"
        note = " (joint compliance is not in a URDF: it is in the calibrated description)"
    write_output(out, text)
    return f"calibrated URDF written to {out} (joint origins of {args.patch_urdf} patched){note}\n"
