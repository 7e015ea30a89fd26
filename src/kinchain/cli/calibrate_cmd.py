"""``kinchain calibrate ROBOT measurements.csv -o calibrated.toml``: kinematic calibration."""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.cli import _deploy
from kinchain.cli._common import (
    add_robot_argument,
    check_description_output,
    check_outputs,
    load_robot_model,
    positive_float,
    split_names,
    write_output,
)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "calibrate",
        help="estimate DH parameters, encoder offsets, base and tool from measured poses",
        description="Calibrate ROBOT (its DH model is the nominal one) from a measurement CSV "
        "(schema in docs/calibration.md). Prints the progress per iteration on stderr and a "
        "report (identifiability, iterations, parameter changes with standard errors, errors "
        "before/after on the fitting and held-out poses).",
    )
    add_robot_argument(p)
    p.add_argument("measurements", help="measurement CSV file")
    p.add_argument("-o", "--output", help="write the calibrated model here (.toml or .yaml description)")
    p.add_argument(
        "--force",
        action="store_true",
        help="allow -o (or --report, --json, --plot) to overwrite an input file "
        "(never done otherwise)",
    )
    p.add_argument("--json", metavar="PATH", help="write the report as JSON ('-' for stdout)")
    p.add_argument(
        "--report", metavar="PATH", help="write the text report to a file instead of stdout"
    )
    p.add_argument(
        "--plot",
        metavar="PNG",
        help="draw residuals before/after and singular values "
        "(needs matplotlib: pip install 'kinchain[plot]')",
    )
    p.add_argument(
        "--holdout",
        type=float,
        default=0.2,
        metavar="FRACTION",
        help="fraction of the poses held out for validation (default 0.2; 0 for none)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the held-out split (default 0)")
    p.add_argument(
        "--fix",
        action="append",
        default=[],
        metavar="NAMES",
        help="hold parameters at nominal: names or patterns, comma separated, e.g. "
        "'base.*,tool.r?' or 'd2' (repeatable)",
    )
    p.add_argument("--position-only", action="store_true", help="use only the measured positions")
    p.add_argument(
        "--loss",
        choices=("linear", "huber", "soft_l1", "cauchy"),
        default="linear",
        help="robust loss against outliers (default linear = least squares)",
    )
    p.add_argument(
        "--f-scale", type=positive_float, help="robust loss threshold (in robust σ units)"
    )
    p.add_argument(
        "--method",
        choices=("lm", "gn"),
        default="lm",
        help="Levenberg-Marquardt (default) or plain Gauss-Newton",
    )
    p.add_argument("--max-iter", type=int, default=50, help="iteration limit (default 50)")
    p.add_argument(
        "--sigma-pos", type=positive_float, help="position σ in m where the file has no sigma_pos (1e-4)"
    )
    p.add_argument(
        "--sigma-rot", type=positive_float, help="rotation σ in rad where the file has no sigma_rot (1e-4)"
    )
    p.add_argument(
        "--hayati",
        choices=("auto", "all", "none"),
        default="auto",
        help="rows with Hayati's β: auto (nearly parallel axes), all rows, or none",
    )
    p.add_argument(
        "--hayati-threshold",
        type=float,
        default=10.0,
        metavar="DEG",
        help="|α| (mod 180°) below which consecutive axes count as parallel (default 10)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    _deploy.add_patch_option(p)
    p.set_defaults(func=run)


def split_holdout(n: int, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the fitting and held-out poses."""
    if not 0.0 <= fraction < 1.0:
        raise KinchainError(f"--holdout expects a fraction in [0, 1), got {fraction}")
    k = round(fraction * n)
    perm = np.random.default_rng(seed).permutation(n)
    return np.sort(perm[k:]), np.sort(perm[:k])


def run(args: argparse.Namespace) -> int:
    from kinchain.calibration import calibrate, read_measurements
    from kinchain.calibration.model import as_model
    from kinchain.calibration.report import plot_report, report_dict, text_report
    from kinchain.calibration.solver import DEFAULT_SIGMA_POS, DEFAULT_SIGMA_ROT
    from kinchain.description import description_format, dumps_description

    _deploy.check_patch(args)
    if args.output and not args.patch_urdf:
        check_description_output(
            args.output,
            [args.robot, args.measurements],
            force=args.force,
            what="a description file for the calibrated model",
        )
    check_outputs(
        {"-o": args.output, "--plot": args.plot, "--json": args.json, "--report": args.report},
        [args.robot, args.measurements],
        args.force,
    )
    if args.plot:
        from kinchain.plot.style import check_output_path

        check_output_path(args.plot)  # .png/.svg/.pdf, before any work
        if importlib.util.find_spec("matplotlib") is None:
            raise KinchainError("--plot needs matplotlib: pip install 'kinchain[plot]'")
    if args.max_iter < 0:
        raise KinchainError(f"--max-iter expects >= 0, got {args.max_iter}")
    if not 0.0 <= args.hayati_threshold < 90.0:
        raise KinchainError(
            f"--hayati-threshold expects degrees in [0, 90), got {args.hayati_threshold}"
        )
    hayati: Any = {"auto": "auto", "all": True, "none": False}[args.hayati]
    nominal = as_model(
        load_robot_model(args), hayati=hayati, threshold=math.radians(args.hayati_threshold)
    )
    meas = read_measurements(args.measurements, n_joints=nominal.dof)
    if args.position_only:
        meas = meas.position_only()
    fit_idx, ho_idx = split_holdout(meas.n_poses, args.holdout, args.seed)
    if len(fit_idx) == 0:
        raise KinchainError(
            f"--holdout {args.holdout} leaves none of the {meas.n_poses} poses to fit"
        )
    fit = meas.subset(fit_idx)
    holdout = meas.subset(ho_idx) if len(ho_idx) else None
    fixed = split_names(args.fix)

    def progress(rec: Any) -> None:
        if args.quiet:
            return
        rot = f", rot RMS {rec.rot_rms * 180 / math.pi:.5f} deg" if rec.rot_rms is not None else ""
        tag = "" if rec.accepted else " (step rejected)"
        print(
            f"kinchain: iteration {rec.iteration:3d}: cost {rec.cost:.6g}, "
            f"pos RMS {rec.pos_rms * 1e3:.5f} mm"
            f"{rot}, step {rec.step:.3g}{tag}",
            file=sys.stderr,
        )

    res = calibrate(
        nominal,
        fit,
        fixed=fixed,
        method=args.method,
        loss=args.loss,
        f_scale=args.f_scale,
        max_iter=args.max_iter,
        sigma_pos=args.sigma_pos,
        sigma_rot=args.sigma_rot,
        holdout=holdout,
        callback=progress,
    )
    sp = (
        float(np.median(fit.sigma_pos))
        if fit.sigma_pos is not None
        else (args.sigma_pos or DEFAULT_SIGMA_POS)
    )
    sr = (
        float(np.median(fit.sigma_rot))
        if fit.sigma_rot is not None
        else (args.sigma_rot or DEFAULT_SIGMA_ROT)
    )
    text = text_report(
        res,
        source=args.measurements,
        n_fit=fit.n_poses,
        n_holdout=0 if holdout is None else holdout.n_poses,
        sigma=(sp, sr),
    )
    if args.output and args.patch_urdf:
        text += _deploy.write_patched(args, res)
    elif args.output:
        robot = res.model.to_robot()
        kind = (
            "a DH table"
            if res.model.is_plain_dh
            else "an exact PoE description, since a DH table has no place for Hayati's beta"
        )
        header = [
            f"# calibrated by `kinchain calibrate` from {args.measurements}: {kind}",
            f"# converged: {res.converged} ({res.reason})",
        ]
        if not res.model.is_plain_dh:
            header.append(
                "# calibrated modified-DH + Hayati rows (a, alpha, beta, d, theta; m, rad):"
            )
            for i in range(res.model.dof):
                header.append(
                    f"#   row {i + 1}: "
                    + ", ".join(
                        repr(float(getattr(res.model, k)[i]))
                        for k in ("a", "alpha", "beta", "d", "theta")
                    )
                )
        text_out = dumps_description(robot, description_format(args.output))
        write_output(args.output, "\n".join(header) + "\n" + text_out)
        text += f"\ncalibrated model written to {args.output} ({kind})\n"
    if args.plot:
        plot_report(res, fit, args.plot, holdout)
        text += f"figure written to {args.plot}\n"
    if args.json:
        payload = json.dumps(
            report_dict(
                res,
                source=args.measurements,
                output=args.output,
                n_holdout=0 if holdout is None else holdout.n_poses,
            ),
            indent=2,
        )
        write_output(args.json, payload + "\n")
    if args.report:
        write_output(args.report, text)
    elif args.json != "-":
        sys.stdout.write(text)
    return 0
