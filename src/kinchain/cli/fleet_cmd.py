"""``kinchain fleet calibrate MANIFEST``: calibrate and evaluate every robot of a fleet
(`kinchain.scale.fleet`), in parallel, resumable, with a fleet report."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from kinchain._validation import KinchainError
from kinchain.cli._common import parse_float
from kinchain.cli._scale import ProgressBar, add_executor_arguments, executor_of


def register(sub: Any) -> None:
    p = sub.add_parser(
        "fleet",
        help="calibrate and evaluate a fleet of robots from a manifest (resumable, in parallel)",
        description="Fleets of robots (see docs/scaling.md).",
    )
    fsub = p.add_subparsers(dest="fleet_command", metavar="COMMAND", required=True)
    c = fsub.add_parser(
        "calibrate",
        help="calibrate every robot on its fitting sessions, evaluate it on its held-out sessions",
        description="MANIFEST (CSV or YAML): robot, description, session (measurement file), date "
        "(YYYY-MM-DD), role (fit or holdout) per row. Per robot: kinchain.calibration.calibrate on "
        "the fitting sessions, evaluate on every session, OUT/robots/ID/model.toml and result.json; "
        "then OUT/fleet.json, OUT/fleet.txt and OUT/fleet.png. A robot whose data fail is reported "
        "and the others go on; a rerun reuses the robots whose inputs (content hash) did not change.",
        epilog="Exit status: 0 when every robot is calibrated within the tolerance, 1 when one failed "
        "or lies outside it (the report lists them), 2 for a bad manifest.",
    )
    c.add_argument("manifest", metavar="MANIFEST", help="fleet manifest (.csv/.tsv or .yaml)")
    c.add_argument("--out", required=True, metavar="DIR", help="output folder")
    c.add_argument("--level", choices=("registration", "offsets", "full"), default="full",
                   help="calibration level (default full)")
    c.add_argument("--register", choices=("base", "base+tool"),
                   help="estimate the measurement frame on each session before scoring it (default: the fit's)")
    c.add_argument("--tolerance", default="0.001", metavar="M",
                   help="worst held-out position RMS allowed, m (default 0.001)")
    c.add_argument("--no-plot", action="store_true", help="no fleet.png")
    add_executor_arguments(c)
    c.set_defaults(func=run_calibrate)


def run_calibrate(args: argparse.Namespace) -> int:
    from kinchain._atomic import write_atomic
    from kinchain.scale.fleet import fleet_calibrate, fleet_figure, fleet_text, read_fleet_manifest

    tol = parse_float(args.tolerance, "--tolerance")
    if tol <= 0:
        raise KinchainError(f"--tolerance: expected a positive length in m, got {args.tolerance!r}")
    jobs = read_fleet_manifest(args.manifest)
    if not args.no_plot:
        from kinchain.plot import style

        style.require_matplotlib()
    bar = ProgressBar("robots", not args.no_progress)
    t0 = time.perf_counter()
    options = {"level": args.level, "register": args.register}
    try:
        with executor_of(args) as ex:
            report = fleet_calibrate(jobs, args.out, options=options, tolerance=tol, executor=ex, progress=bar)
    finally:
        bar.close()
    text = fleet_text(report)
    out = Path(args.out)
    write_atomic(out / "fleet.txt", text)
    if not args.no_plot:
        from kinchain.plot import style

        style.save_figure(fleet_figure(report), out / "fleet.png")
    sys.stdout.write(text)
    print(f"kinchain: {len(jobs)} robots in {time.perf_counter() - t0:.2f} s; wrote {out}/fleet.json, fleet.txt"
          + ("" if args.no_plot else ", fleet.png"), file=sys.stderr)
    return 1 if report["errors"] or report["outside_tolerance"] else 0
