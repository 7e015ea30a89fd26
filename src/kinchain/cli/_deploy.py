"""CLI pieces for deploying a calibration into a URDF (used by ``kinchain calibrate
--patch-urdf`` and ``kinchain patch-urdf``); the work is `kinchain.urdf.patch.patch_urdf`."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from kinchain._validation import KinchainError


def add_setup_options(p: argparse.ArgumentParser) -> None:
    """Where the measurement setup ends and the robot begins (see
    `kinchain.kinematics.hayati.HayatiRobot.robot_frame`)."""
    p.add_argument(
        "--measurement-frame-is-root",
        action="store_true",
        help="the measurements are in the robot's own base frame (no motion-capture registration): the "
        "calibrated base correction is the robot's geometry (default: it is where the measurement system "
        "stands, kept apart as the measurement frame)",
    )
    p.add_argument(
        "--marker-is-tip",
        action="store_true",
        help="the measured point/frame is the tip link's own frame: the tool correction is the robot's geometry "
        "(default: a marker on the tool, kept apart; the tip link keeps its frame on the calibrated chain)",
    )
    p.add_argument(
        "--extrinsics",
        metavar="JSON",
        help="write the measurement setup to this file: the measurement frame (T_ms) and the marker (T_bm) as 4x4, "
        "xyz, rpy and quaternion (w, x, y, z), with the fit's residual ('-' for stdout)",
    )


def setup_table(args: argparse.Namespace, calibrated: Any) -> Any:
    """The calibrated table with its measurement setup, for --extrinsics (refused, before any
    output is written, for a model that carries none)."""
    from kinchain.deploy import robot_frame_table

    table = robot_frame_table(calibrated, root_measured=args.measurement_frame_is_root,
                              tip_measured=args.marker_is_tip)
    if table is None or not table.has_setup:
        raise KinchainError(f"--extrinsics: {getattr(args, 'calibrated', 'the model')} carries no measurement setup "
                            "(a description written by `kinchain calibrate -o` does)")
    return table


def write_extrinsics(args: argparse.Namespace, calibrated: Any) -> str:
    """Write --extrinsics (when given); returns a line for the report."""
    path = getattr(args, "extrinsics", None)
    if not path:
        return ""
    import numpy as np

    from kinchain.cli._common import dumps_json, write_output
    from kinchain.lie.coords import quat_from_matrix, rpy_from_matrix

    table = setup_table(args, calibrated)

    def entry(T: Any, what: str, parent: str, child: str) -> dict[str, Any]:
        T = np.eye(4) if T is None else np.asarray(T)
        return {"what": what, "parent": parent, "child": child, "T": T.tolist(), "xyz": T[:3, 3].tolist(),
                "rpy": rpy_from_matrix(T[:3, :3]).tolist(), "quaternion_wxyz": quat_from_matrix(T[:3, :3]).tolist()}

    base = getattr(args, "base", None) or "the chain's base link"
    tip = getattr(args, "tip", None) or "the chain's tip link"
    stats = getattr(calibrated, "fit_after", None)
    doc = {
        "units": "m, rad",
        "measurement_frame": entry(table.measurement_frame, "T_ms: the robot's base frame in the measurement frame",
                                   "measurement frame", base),
        "marker_frame": entry(table.marker_frame, "T_bm: the measured marker in the tool frame", tip, "marker"),
        "fit_position_rms": None if stats is None else stats.pos_rms,
    }
    written = write_output(path, dumps_json(doc, "the measurement setup", indent=2) + "\n")
    return f"measurement setup written to {path}\n" if written else ""


def add_patch_option(p: argparse.ArgumentParser, setup: bool = True) -> None:
    """``--patch-urdf ORIGINAL.urdf``: -o then names the patched URDF to write; the links the
    measurement setup may be written as."""
    p.add_argument(
        "--patch-urdf",
        metavar="ORIGINAL",
        help="write the calibration into this URDF (only the chain's joint origins change) "
        "and save it as -o FILE.urdf",
    )
    add_link_options(p)
    if setup:
        add_setup_options(p)


def add_link_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--measurement-frame",
        metavar="LINK",
        help="also add the measurement frame to the patched URDF, as a new link LINK fixed to the chain's base link "
        "(joint BASE_to_LINK); the robot's links do not move",
    )
    p.add_argument(
        "--marker-link",
        metavar="LINK",
        help="also add the measured marker as a new link LINK fixed to the tip link (joint TIP_to_LINK)",
    )


def check_patch(args: argparse.Namespace, output: str | None = None) -> None:
    """Refuse, before any work, a missing/xacro original or an -o that is not a .urdf path."""
    original = getattr(args, "patch_urdf", None)
    if original is None:
        for flag, value in (("--measurement-frame", getattr(args, "measurement_frame", None)),
                            ("--marker-link", getattr(args, "marker_link", None))):
            if value is not None:
                raise KinchainError(f"{flag} names a link to add to the patched URDF: it goes with --patch-urdf")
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
    text = patch_urdf(args.patch_urdf, calibrated, base=args.base, tip=args.tip,
                      root_measured=args.measurement_frame_is_root, tip_measured=args.marker_is_tip,
                      measurement_link=args.measurement_frame, marker_link=args.marker_link)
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
    return (f"calibrated URDF written to {out} (joint origins of {args.patch_urdf} patched){note}\n"
            + setup_lines(args, calibrated, text))


def setup_lines(args: argparse.Namespace, calibrated: Any, patched: str | None = None) -> str:
    """The report's lines on the measurement setup (kept out of the robot's geometry) and, with
    the `patched` URDF text, how far the chain's links moved."""
    import warnings

    import numpy as np

    from kinchain.deploy import robot_frame_table
    from kinchain.lie.coords import rpy_from_matrix

    table = robot_frame_table(calibrated, root_measured=args.measurement_frame_is_root,
                              tip_measured=args.marker_is_tip)
    lines = []
    if table is not None and table.has_setup:
        stats = getattr(calibrated, "fit_after", None)
        resid = "" if stats is None else f"; fit residual {stats.pos_rms * 1e3:.4g} mm RMS"
        names = {"measurement_frame": "measurement frame (T_ms: the robot's base frame in the measurement frame)",
                 "marker_frame": "marker (T_bm: the measured point in the tool frame)"}
        for key, what in names.items():
            T = getattr(table, key)
            if T is None or np.array_equal(T, np.eye(4)):
                continue
            rpy = np.degrees(rpy_from_matrix(np.asarray(T)[:3, :3]))
            rpy[np.abs(rpy) < 1e-9] = 0.0  # no -2e-37 deg for a rotation the data do not see
            xyz = ", ".join(f"{v:.6g}" for v in np.asarray(T)[:3, 3])
            lines.append(f"{what}: xyz [{xyz}] m, rpy [{', '.join(f'{v:.4g}' for v in rpy)}] deg"
                         f"{resid if key == 'measurement_frame' else ''}; kept apart (not in the robot's joints)")
    elif table is not None:
        lines.append(f"{getattr(args, 'calibrated', 'the model')}: carries no measurement_frame; taken as the "
                     "robot's own geometry")
    if patched is not None:
        from kinchain.urdf.chain import chain_from_urdf
        from kinchain.urdf.parse import UrdfWarning, parse_urdf
        from kinchain.urdf.patch import frame_displacement

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UrdfWarning)
            a = chain_from_urdf(parse_urdf(args.patch_urdf), args.base, args.tip)
            b = chain_from_urdf(parse_urdf(patched.encode("utf-8")), args.base, args.tip)
        lines.append(f"largest move of a chain link frame against {args.patch_urdf} (q = 0 and 64 random "
                     f"configurations): {frame_displacement(a, b) * 1e3:.3f} mm")
    return "".join(f"{ln}\n" for ln in lines)
