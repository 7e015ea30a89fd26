"""``kinchain accuracy measurements.csv``: ISO 9283 style pose accuracy and repeatability."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from kinchain.cli._common import check_outputs, dumps_json, write_output
from kinchain.cli._measure import add_measurement_options, read_measurement_file


def register(sub: Any) -> None:
    p = sub.add_parser(
        "accuracy",
        help="pose accuracy and repeatability (ISO 9283 style) from repeated measurements",
        description="Rows sharing a pose_id are repeated measurements of one commanded pose; the "
        "commanded pose comes from the cmd_* columns or from --robot's FK at the rows' q. "
        "Accuracy AP = distance from the commanded to the mean attained pose; repeatability "
        "RP = mean distance from the mean + 3 sample standard deviations.",
    )
    p.add_argument("measurements", help="measurement CSV with a pose_id column")
    p.add_argument(
        "--robot", help="model whose FK gives the commanded pose (when no cmd_* columns)"
    )
    p.add_argument("--json", metavar="PATH", help="write the report as JSON ('-' for stdout)")
    add_measurement_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinchain.calibration.accuracy import accuracy_repeatability
    from kinchain.calibration.model import as_model

    check_outputs({"--json": args.json}, [args.measurements, args.robot])
    model = as_model(args.robot) if args.robot else None
    meas = read_measurement_file(args, args.measurements, model)
    rep = accuracy_repeatability(meas, model)
    deg = 180 / math.pi
    lines = [
        f"pose accuracy and repeatability (after ISO 9283) from {args.measurements}",
        f"{'pose':>8} {'n':>4} {'AP_p [mm]':>11} {'RP_l [mm]':>11} "
        f"{'AP_r [deg]':>11} {'RP_r [deg]':>11}",
    ]
    for p in rep.poses:
        ap_r = f"{p['AP_r'] * deg:11.5f}" if "AP_r" in p else f"{'-':>11}"
        rp_r = f"{p['RP_r'] * deg:11.5f}" if "RP_r" in p else f"{'-':>11}"
        lines.append(
            f"{p['pose_id']:>8} {p['n']:4d} {p['AP_p'] * 1e3:11.5f} "
            f"{p['RP_l'] * 1e3:11.5f} {ap_r} {rp_r}"
        )
    s = rep.summary
    lines.append(
        f"worst: AP_p {s['AP_p_max'] * 1e3:.5f} mm, RP_l {s['RP_l_max'] * 1e3:.5f} mm"
        + (
            f", AP_r {s['AP_r_max'] * deg:.5f} deg, RP_r {s['RP_r_max'] * deg:.5f} deg"
            if "AP_r_max" in s
            else ""
        )
    )
    if args.json:
        payload = dumps_json(
            {"measurements": args.measurements, "units": "m, rad", **rep.to_dict()},
            "the accuracy report",
            indent=2,
        )
        if not write_output(args.json, payload + "\n"):
            return 0  # the JSON went to stdout, alone
    sys.stdout.write("\n".join(lines) + "\n")
    return 0
