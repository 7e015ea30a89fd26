"""``kinchain calibrate ROBOT measurements.csv -o calibrated.toml``: kinematic calibration."""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from dataclasses import replace
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.calibration.measurements import parse_column_map
from kinchain.calibration.solver import DEFAULT_SIGMA_POS
from kinchain.cli import _deploy
from kinchain.cli._common import (
    add_robot_argument,
    check_description_output,
    check_outputs,
    dumps_json,
    load_robot_model,
    positive_float,
    split_names,
    write_output,
)
from kinchain.cli._measure import add_measurement_options, read_measurement_file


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
    p.add_argument("measurements", help="measurement table (CSV, semicolon, tab or space separated)")
    add_measurement_options(p)
    p.add_argument(
        "--level",
        choices=("registration", "offsets", "full", "auto"),
        default="full",
        help="what to estimate: base and tool only; plus the encoder offsets; every identifiable "
        "parameter (default); or auto: the level and prior with the lowest cross-validated error",
    )
    p.add_argument(
        "--prior",
        metavar="SPEC",
        help="Gaussian prior on the joint parameters (MAP): 'default' (manufacturing tolerances), "
        "a factor of the defaults (e.g. 0.5), or GROUP=SIGMA,... with groups length (m), angle, "
        "offset (rad), offset_prismatic (m) or parameter names (a3=0.002)",
    )
    p.add_argument(
        "--frame-from-points",
        action="store_true",
        help="with 3 or more markers per row: fit a frame to them (full poses) instead of using the points",
    )
    p.add_argument(
        "--plane",
        action="append",
        default=[],
        metavar="ID=NX,NY,NZ,C",
        help="a known plane n·p = c of the plane rows (measurement frame, file length unit); repeatable; "
        "planes not given are estimated",
    )
    p.add_argument(
        "--unknown-scale",
        action="store_true",
        help="the distances of distance rows have an unknown scale (a ballbar of unknown length)",
    )
    p.add_argument(
        "--no-register",
        action="store_true",
        help="start from the nominal base and tool instead of the closed-form registration "
        "of the measurement frame",
    )
    p.add_argument(
        "--no-checks",
        action="store_true",
        help="skip the unit and data checks before solving (joint values vs limits, spread vs reach, "
        "equation count, duplicates)",
    )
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
    from kinchain.calibration import calibrate
    from kinchain.calibration.model import as_model
    from kinchain.calibration.report import plot_report, report_dict, text_report
    from kinchain.calibration.solver import DEFAULT_SIGMA_ROT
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
    from kinchain.calibration.observations import frames_from_points, is_observation_table, read_observations

    if is_observation_table(_header(args.measurements), parse_column_map(args.columns)):
        obs = read_observations(
            args.measurements, nominal, columns=args.columns, length_unit=args.length_unit,
            angle_unit=args.angle_unit, planes=_planes(args.plane), sigma=args.sigma_pos or DEFAULT_SIGMA_POS,
            unknown_scale=args.unknown_scale,
        )
        if not args.frame_from_points:
            return _run_observations(args, nominal, obs)
        if obs.points is None:
            raise KinchainError("--frame-from-points needs marker rows (x1, y1, z1, ...)")
        meas = frames_from_points(obs.points)
    elif args.frame_from_points:
        raise KinchainError("--frame-from-points needs several markers per row (x1, y1, z1, x2, ...)")
    else:
        meas = read_measurement_file(args, args.measurements, nominal)
    if not args.no_checks:
        from kinchain.calibration.sanity import check_duplicates

        check_duplicates(meas)  # on the whole file, before the held-out split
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

    common = dict(
        fixed=fixed,
        method=args.method,
        loss=args.loss,
        f_scale=args.f_scale,
        max_iter=args.max_iter,
        sigma_pos=args.sigma_pos,
        sigma_rot=args.sigma_rot,
        register=not args.no_register,
        checks=not args.no_checks,
    )
    if args.level == "auto":
        from kinchain.calibration.selection import select_model

        def cv_progress(row: dict[str, Any]) -> None:
            if not args.quiet:
                print(f"kinchain: cross-validated {row['label']}: position RMS {row['cv_pos_rms'] * 1e3:.4f} mm",
                      file=sys.stderr)

        sel = select_model(nominal, fit, progress=cv_progress, **common)
        res = calibrate(nominal, fit, holdout=holdout, callback=progress, **{**common, **sel.choice})
        res = replace(res, cross_validation=sel)
    else:
        res = calibrate(
            nominal, fit, level=args.level, prior=parse_prior(args.prior), holdout=holdout,
            callback=progress, **common,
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
        unused=meas.unused_columns,
        units=meas.units,
    )
    if args.output and args.patch_urdf:
        text += _deploy.write_patched(args, res)
    elif args.output:
        # The calibrated table itself: modified DH with the Hayati rows' beta column, base and
        # tool, which kinchain reads back (load_description; as_model=True for the model).
        kind = "a modified DH table" + ("" if res.model.is_plain_dh else " with Hayati's beta column")
        header = [
            f"# calibrated by `kinchain calibrate` from {args.measurements}: {kind}",
            f"# level {res.level}; converged: {res.converged} ({res.reason})",
        ]
        text_out = dumps_description(res.model, description_format(args.output))
        write_output(args.output, "\n".join(header) + "\n" + text_out)
        text += f"\ncalibrated model written to {args.output} ({kind})\n"
    if args.plot:
        plot_report(res, fit, args.plot, holdout, sigma=(sp, sr))
        text += f"figure written to {args.plot}\n"
    if args.json:
        payload = dumps_json(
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
    for wmsg in res.warnings:
        print(f"kinchain: warning: {wmsg}", file=sys.stderr)
    if not res.converged:
        print(f"kinchain: the fit did NOT converge ({res.reason}); exit status {NOT_CONVERGED}", file=sys.stderr)
        return NOT_CONVERGED
    return 0


#: Exit status of a calibration that did not converge (2 is bad input).
NOT_CONVERGED = 3


def _header(path: str) -> list[str]:
    """The header fields of a table (for choosing its reader)."""
    from kinchain._table import detect_separator, open_table, split_fields, table_lines

    fh = open_table(path)
    try:
        first = next(table_lines(fh, path), None)
    finally:
        fh.close()
    return [] if first is None else split_fields(first[1], detect_separator(first[1]))


def _planes(specs: list[str]) -> dict[str, tuple[list[float], float]]:
    """--plane ID=nx,ny,nz,c (file length unit) as `read_observations` takes them."""
    out: dict[str, tuple[list[float], float]] = {}
    for spec in specs:
        pid, _, vals = spec.partition("=")
        try:
            v = [float(x) for x in vals.split(",")]
        except ValueError:
            v = []
        if not pid or len(v) != 4:
            raise KinchainError(f"--plane expects ID=nx,ny,nz,c, got {spec!r}")
        out[pid.strip()] = (v[:3], v[3])
    return out


def _run_observations(args: argparse.Namespace, nominal: Any, obs: Any) -> int:
    """Calibration from several markers, distances, planes or fixed points (one residual)."""
    from kinchain._jsonout import json_ready as _clean
    from kinchain.calibration.general import calibrate_observations
    from kinchain.description import description_format, dumps_description

    fixed = split_names(args.fix)
    choice: dict[str, Any] = {"level": args.level, "prior": parse_prior(args.prior)}
    cv_text = ""
    if args.level == "auto":
        from kinchain.calibration.general import select_observations

        def cv_progress(row: dict[str, Any]) -> None:
            if not args.quiet:
                print(f"kinchain: cross-validated {row['label']}: marker RMS {row['cv_pos_rms'] * 1e3:.4f} mm",
                      file=sys.stderr)

        sel = select_observations(nominal, obs, progress=cv_progress, fixed=fixed, max_iter=args.max_iter)
        choice = {"level": "full", "prior": None, **sel.choice}
        cv_text = sel.summary()
    res = calibrate_observations(nominal, obs, fixed=fixed, max_iter=args.max_iter, **choice)
    text = (
        f"kinchain calibration of {nominal.name!r} from {args.measurements}: "
        f"{', '.join(obs.kinds)} ({obs.n_rows} rows, {obs.n_equations} equations)\n"
        "(no held-out split for these observation types: score the model with `kinchain evaluate`)\n"
        + cv_text
        + res.summary()
    )
    for kind, v in res.errors.items():
        text += (
            f"  {kind}: residual RMS {v['before'] * 1e3:.4f} mm (nominal, registered) -> "
            f"{v['after'] * 1e3:.4f} mm\n"
        )
    if args.output:
        write_output(args.output, dumps_description(res.model.to_robot(), description_format(args.output)))
        text += f"calibrated model written to {args.output}\n"
    if args.json:
        payload = {
            "converged": res.converged, "reason": res.reason, "level": res.level, "kinds": obs.kinds,
            "identifiability": res.identifiability.to_dict(), "parameters": res.parameters,
            "extras": res.extras, "errors": res.errors, "sigma_hat": res.sigma_hat,
        }
        write_output(args.json, dumps_json(_clean(payload), "the report", indent=2) + "\n")
    if args.report:
        write_output(args.report, text)
    elif args.json != "-":
        sys.stdout.write(text)
    if not res.converged:
        print(f"kinchain: the fit did NOT converge ({res.reason}); exit status {NOT_CONVERGED}", file=sys.stderr)
        return NOT_CONVERGED
    return 0


def parse_prior(spec: str | None) -> Any:
    """`--prior` as `calibrate` takes it: None, "default", a factor, or a dict."""
    if spec is None:
        return None
    spec = spec.strip()
    if spec == "default":
        return spec
    if "=" not in spec:
        try:
            return float(spec)
        except ValueError:
            raise KinchainError(
                f"--prior expects 'default', a factor or GROUP=SIGMA,..., got {spec!r}"
            ) from None
    out: dict[str, float] = {}
    for part in (x.strip() for x in spec.split(",") if x.strip()):
        key, _, val = part.partition("=")
        try:
            out[key.strip()] = float(val)
        except ValueError:
            raise KinchainError(f"--prior: {part!r} is not GROUP=SIGMA (a number in m or rad)") from None
    return out
