"""``kinchain evaluate MODEL measurements.csv``: score a model on measurements it was not
fitted on (per-row errors, RMS / mean / max / 95th percentile, per-axis RMS)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from kinchain.cli._common import add_robot_argument, check_outputs, dumps_json, load_robot_model, write_output
from kinchain.cli._measure import add_measurement_options, frames_of_markers, read_table_file


def register(sub: Any) -> None:
    p = sub.add_parser(
        "evaluate",
        help="score a model (nominal or calibrated) on a measurement file",
        description="Compare MODEL's tool positions (and orientations) at the measured joint values "
        "with the measured ones, in the measurement frame: MODEL's base must be the robot's pose "
        "in that frame (a model calibrated on data of the same setup is), or use --register.",
    )
    add_robot_argument(p)
    p.add_argument("measurements", help="measurement table (same format and options as calibrate)")
    add_measurement_options(p)
    p.add_argument(
        "--register",
        nargs="?",
        const="base",
        choices=("base", "base+tool"),
        help="estimate the measurement frame on these rows first (closed form); 'base+tool' also the "
        "tool point (for a nominal model or another marker)",
    )
    p.add_argument(
        "--covariance",
        metavar="REPORT_JSON",
        help="the `kinchain calibrate --json` report of MODEL: shows the error its covariance predicts",
    )
    p.add_argument(
        "--frame-from-points",
        action="store_true",
        help="with 3 or more markers per row: fit a frame to them and score full poses (as calibrate does)",
    )
    p.add_argument("--rows", action="store_true", help="print the error of every row")
    p.add_argument("--json", metavar="PATH", help="write the scores and per-row errors as JSON ('-': stdout)")
    p.add_argument("--plot", metavar="PNG", help="draw the per-row errors (needs matplotlib)")
    p.add_argument("--html", metavar="PATH", help="write a self-contained HTML report")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinchain._jsonout import json_ready as _clean
    from kinchain.calibration.evaluate import evaluate

    check_outputs({"--json": args.json, "--plot": args.plot, "--html": args.html},
                  [args.robot, args.measurements, args.covariance])
    if args.plot:
        from kinchain.plot.style import check_output_path

        check_output_path(args.plot)
    model = _model(args)
    meas = _read(args, model)
    cov = _covariance(args.covariance) if args.covariance else None
    ev = evaluate(model, meas, register=args.register, covariance=cov)
    text = ev.summary()
    if getattr(meas, "unused_columns", ()):
        text += f"  columns not used: {', '.join(meas.unused_columns)}\n"
    if args.rows:
        text += "  line  |dp| [mm]    dx [mm]    dy [mm]    dz [mm]\n"
        for k in range(ev.n):
            d = ev.position_error[k] * 1e3
            text += f"  {int(ev.lines[k]):4d} {float((d @ d) ** 0.5):10.4f} {d[0]:10.4f} {d[1]:10.4f} {d[2]:10.4f}\n"
    if args.plot:
        from kinchain.calibration.figure import plot_evaluation

        plot_evaluation(ev, args.plot)
        text += f"figure written to {args.plot}\n"
    if args.html:
        from kinchain.calibration.html_report import evaluation_html

        write_output(args.html, evaluation_html(ev, text=text, robot=getattr(model, "name", None)))
        text += f"HTML report written to {args.html}\n"
    if args.json:
        payload = dumps_json(_clean(ev.to_dict()), "the scores", indent=2)
        if not write_output(args.json, payload + "\n"):
            return 0
    sys.stdout.write(text)
    return 0


def _read(args: argparse.Namespace, model: Any) -> Any:
    """The table as `calibrate` reads it: marker rows (every marker; frames with
    --frame-from-points) or one pose or point per row."""
    data = read_table_file(args, args.measurements, model)
    return frames_of_markers(data) if args.frame_from_points else data


def _model(args: argparse.Namespace) -> Any:
    """MODEL as a calibration model; a calibrated DH description (with its beta column) as the
    table itself, so that its parameters are those the calibration estimated."""
    from kinchain.calibration.model import as_model
    from kinchain.loader import DESCRIPTION_SUFFIXES

    if str(args.robot).lower().endswith(DESCRIPTION_SUFFIXES) and args.base is None and args.tip is None:
        from kinchain.description import DescriptionError, load_description

        try:
            return load_description(args.robot, as_model=True)
        except DescriptionError as exc:
            if "kind" not in str(exc):  # a PoE description: through its DH derivation below
                raise
    return as_model(load_robot_model(args))


def _covariance(path: str) -> tuple[list[str], Any, int]:
    """(estimated parameter names, covariance, components per pose) from a calibrate report."""
    import numpy as np

    from kinchain._validation import KinchainError

    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read(64 << 20)
        data = json.loads(text)
        cov = data["covariance"]
        names, matrix, r = list(cov["parameters"]), cov["matrix"], int(cov["components_per_pose"])
        arr = np.array([[np.nan if v is None else float(v) for v in row] for row in matrix])
    except FileNotFoundError:
        raise KinchainError(f"{path}: no such file") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise KinchainError(f"{path}: not a `kinchain calibrate --json` report with a covariance ({exc})") from None
    return names, arr, r
