"""``kinchain patch-urdf ORIGINAL.urdf CALIBRATED -o out.urdf``: write a calibrated model into
the user's URDF, changing only the joint origins (and axes where needed) of the chain."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from kinchain.cli._common import check_outputs
from kinchain.cli._deploy import (
    add_link_options,
    add_setup_options,
    check_patch,
    setup_table,
    write_extrinsics,
    write_patched,
)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "patch-urdf",
        help="write a calibrated model into an existing URDF (only chain joint origins change)",
        description="Rewrite the <origin> (and, where needed, <axis>) of the joints on the chain "
        "--base -> --tip of ORIGINAL so that its forward kinematics equals CALIBRATED (a "
        "description file, URDF or built-in name, e.g. the output of `kinchain calibrate -o`); "
        "every other byte of ORIGINAL is kept. The measurement setup of a calibration (where the motion-capture "
        "system stood, the marker on the tool) stays out of the robot's joints; --measurement-frame and "
        "--marker-link add it as links of its own. See docs/deploy.md.",
    )
    p.add_argument("patch_urdf", metavar="ORIGINAL", help="the URDF to patch")
    p.add_argument("calibrated", metavar="CALIBRATED", help="the calibrated robot")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="patched URDF ('-' for stdout)")
    p.add_argument("--base", help="base link of the chain in ORIGINAL (default: the root)")
    p.add_argument("--tip", help="tip link of the chain in ORIGINAL (default: the single leaf)")
    add_link_options(p)
    add_setup_options(p)
    p.add_argument("--force", action="store_true", help="allow -o to overwrite ORIGINAL")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_patch(args)
    check_outputs({"-o": args.output, "--extrinsics": args.extrinsics}, [args.patch_urdf, args.calibrated], args.force)
    if args.extrinsics:
        setup_table(args, args.calibrated)  # a model without a setup is refused before anything is written
    text = write_patched(args, args.calibrated) + write_extrinsics(args, args.calibrated)
    for line in text.splitlines():
        print(f"kinchain: {line}", file=sys.stderr)
    return 0
