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
from kinchain.calibration.solver import DEFAULT_SIGMA_POS
from kinchain.cli import _bag, _deploy
from kinchain.cli._common import (
    NOT_CONVERGED,
    add_robot_argument,
    check_description_output,
    check_outputs,
    dumps_json,
    load_robot_model,
    positive_float,
    split_names,
    write_output,
)
from kinchain.cli._measure import add_measurement_options, frames_of_markers, read_table_file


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
    p.add_argument("measurements", help="measurement table (CSV, semicolon, tab or space separated), or a ROS bag "
                   f"(docs/rosbag.md; ROBOT '{_bag.ROBOT_FROM_BAG}': the URDF the bag carries)")
    add_measurement_options(p)
    _bag.add_bag_options(p)
    p.add_argument(
        "--level",
        choices=("registration", "offsets", "full", "auto"),
        default=None,
        help="what to estimate: base and tool only; plus the encoder offsets; every identifiable "
        "parameter; or auto: the level and prior with the lowest cross-validated error. Without --level: "
        "the default model, which generalises best on real data (docs/calibration.md): full, with the "
        "default prior and joint compliance where the robot has inertials",
    )
    p.add_argument(
        "--prior",
        metavar="SPEC",
        help="Gaussian prior on the joint parameters (MAP): 'default' (manufacturing tolerances; the "
        "default at the offsets and full levels), 'none' (plain least squares), a factor of the defaults "
        "(e.g. 0.5), or GROUP=SIGMA,... with groups length (m), angle, offset (rad), offset_prismatic (m), "
        "compliance (rad/Nm), backlash (rad) or parameter names (a3=0.002)",
    )
    p.add_argument(
        "--compliance",
        metavar="JOINTS",
        help="joint compliance under gravity, q_eff = q + c_j tau_j(q) (tau from the robot's inertials): "
        "'all' (every revolute joint whose torque varies over the poses), 'none', or joint names / numbers, "
        "comma separated; without --level the default is 'all' where the robot has inertials"
    )
    p.add_argument(
        "--backlash",
        default="none",
        metavar="JOINTS",
        help="a joint-angle offset that follows the sign of the gravity torque (backlash): 'none' "
        "(default), 'all' (every revolute joint but the first) or joint names / numbers",
    )
    p.add_argument(
        "--payload",
        metavar="MASS[,CX,CY,CZ]",
        help="a payload for the gravity torques: kg, with its centre of mass in the tool frame (m)",
    )
    p.add_argument(
        "--gravity",
        metavar="GX,GY,GZ",
        help="gravity in the robot's base frame (m/s², default 0,0,-9.81)",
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
        "--fixed-point",
        action="append",
        default=[],
        metavar="ID=X,Y,Z",
        help="a known fixed point (socket) of the fixed rows' group ID (measurement frame, file length unit); "
        "repeatable; points not given are estimated (three known points give the closed-form start)",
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
    p.add_argument("--html", metavar="PATH", help="write a self-contained HTML report (figures need matplotlib)")
    p.add_argument(
        "--holdout",
        type=float,
        default=0.0,
        metavar="FRACTION",
        help="fraction of the rows held out for validation (default 0: every row is fitted, and the report "
        "gives the leave-one-out estimate of the held-out error)",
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
    p.add_argument(
        "--max-iter", type=int, default=100,
        help="iteration limit per stage, a safety net (default 100; convergence is judged on the stationary point)",
    )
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
    p.set_defaults(func=lambda args: _bag.run_with_bag(args, run))  # a bag: its table, then run


def split_holdout(n: int, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the fitting and held-out poses."""
    if not 0.0 <= fraction < 1.0:
        raise KinchainError(f"--holdout expects a fraction in [0, 1), got {fraction}")
    k = round(fraction * n)
    perm = np.random.default_rng(seed).permutation(n)
    return np.sort(perm[k:]), np.sort(perm[:k])


def run(args: argparse.Namespace) -> int:
    from kinchain.calibration import calibrate
    from kinchain.calibration.blocks import data_rows, data_subset
    from kinchain.calibration.model import as_model
    from kinchain.calibration.observations import Observations
    from kinchain.calibration.report import report_dict, text_report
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
        {"-o": args.output, "--plot": args.plot, "--json": args.json, "--report": args.report,
         "--html": args.html, "--extrinsics": args.extrinsics},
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
    # One reader for every table, then one pipeline: every option below applies to every
    # measurement type, or is refused here with the reason.
    data: Any = read_table_file(
        args, args.measurements, nominal, planes=_planes(args.plane), fixed_points=_fixed_points(args.fixed_point),
        sigma=args.sigma_pos or DEFAULT_SIGMA_POS, unknown_scale=args.unknown_scale,
    )
    needs = {
        "--frame-from-points": ("points", "several markers per row (x1, y1, z1, x2, ...)"),
        "--plane": ("planes", "plane rows (a `type` column with `plane` rows)"),
        "--fixed-point": ("fixed", "fixed-point rows (a `type` column with `fixed` rows)"),
        "--unknown-scale": ("distances", "distance rows (a `type` column with `distance` rows)"),
    }
    for flag, given in (("--frame-from-points", args.frame_from_points), ("--plane", bool(args.plane)),
                        ("--fixed-point", bool(args.fixed_point)), ("--unknown-scale", args.unknown_scale)):
        kind, why = needs[flag]
        if given and (not isinstance(data, Observations) or getattr(data, kind) is None):
            has = ", ".join(data.kinds) if isinstance(data, Observations) else "one tool pose or point per row"
            raise KinchainError(f"{flag} needs {why}; {args.measurements} has {has}")
    for flag, given, part in (("--plane", _planes(args.plane), "planes"),
                              ("--fixed-point", _fixed_points(args.fixed_point), "fixed")):
        rows = getattr(data, part, None) if isinstance(data, Observations) else None
        absent = sorted(set(given) - set(rows.ids)) if rows is not None else []
        if absent and rows is not None:
            raise KinchainError(
                f"{flag} gives {absent}, which no row of {args.measurements} touches (its ids: {', '.join(rows.ids)})"
            )
    if args.frame_from_points:
        data = frames_of_markers(data)
    is_obs = isinstance(data, Observations)
    if is_obs:
        if args.position_only:
            raise KinchainError(
                "--position-only applies to tables of full poses; marker, distance, plane and fixed-point rows "
                "measure positions already"
            )
        if args.sigma_rot is not None:
            raise KinchainError(
                "--sigma-rot applies to tables of full poses; these rows measure no orientation "
                "(use --frame-from-points to fit frames to the markers)"
            )
    elif not args.no_checks:
        from kinchain.calibration.sanity import check_duplicates

        check_duplicates(data)  # on the whole file, before the held-out split
    if args.position_only:
        data = data.position_only()
    fit_idx, ho_idx = split_holdout(data_rows(data), args.holdout, args.seed)
    if len(fit_idx) == 0:
        raise KinchainError(
            f"--holdout {args.holdout} leaves none of the {data_rows(data)} {'rows' if is_obs else 'poses'} to fit"
        )
    fit = data_subset(data, fit_idx)
    holdout = data_subset(data, ho_idx) if len(ho_idx) else None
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

    default_model = args.level is None
    prior, compliance, backlash, sigma_from_fit = _default_model(args, nominal, fit, is_obs)
    if args.level is None:
        args.level = "full"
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
        sigma_from_fit=bool(sigma_from_fit),
        compliance=compliance,
        backlash=backlash,
        payload=_floats_opt(args.payload, "--payload", (1, 4)),
        gravity=_floats_opt(args.gravity, "--gravity", (3,)),
        gravity_model=_gravity_source(args),
    )
    if args.level == "auto":
        import time

        from kinchain.calibration.selection import DEFAULT_CANDIDATES, JOINT_TERM_CANDIDATES, select_model

        candidates = DEFAULT_CANDIDATES + (JOINT_TERM_CANDIDATES if compliance is not None else ())
        t0, done = time.monotonic(), [0]

        def cv_progress(row: dict[str, Any]) -> None:
            done[0] += 1
            if not args.quiet:
                k, n = done[0], len(candidates)
                left = (time.monotonic() - t0) / k * (n - k)
                print(f"kinchain: cross-validated {k} of {n}: {row['label']}: position RMS "
                      f"{row['cv_pos_rms'] * 1e3:.4f} mm (about {left:.0f} s left)", file=sys.stderr)

        sel = select_model(nominal, fit, progress=cv_progress, candidates=candidates, **common)
        # the chosen candidate says whether compliance and backlash are in the model
        final = {**common, "compliance": None, "backlash": None, **sel.choice}
        res = calibrate(nominal, fit, holdout=holdout, callback=progress, **final)
        res = replace(res, cross_validation=sel)
    else:
        res = calibrate(
            nominal, fit, level=args.level, prior=prior, holdout=holdout,
            callback=progress, **common,
        )
    if is_obs:
        sp, sr = float(np.median(_obs_sigma(fit))), None
    else:
        sp = float(np.median(fit.sigma_pos)) if fit.sigma_pos is not None else (args.sigma_pos or DEFAULT_SIGMA_POS)
        sr = float(np.median(fit.sigma_rot)) if fit.sigma_rot is not None else (args.sigma_rot or DEFAULT_SIGMA_ROT)
    # the noise the fit used (σ × the scale where no noise was stated and the residual set it)
    sp = sp * res.noise_scale
    sr = None if sr is None else sr * res.noise_scale
    text = text_report(
        res,
        source=_bag.source_name(args),
        n_fit=data_rows(fit),
        n_holdout=0 if holdout is None else data_rows(holdout),
        sigma=(sp, sr),
        unused=getattr(data, "unused_columns", ()),
        units=getattr(data, "units", None),
    )
    if default_model:
        terms = "" if res.joint_terms is None else f", joint compliance on {', '.join(res.joint_terms.names)}"
        text += (
            f"\nmodel: the default (no --level): the full geometry with the default prior x{prior:g}{terms}; "
            "of every model tried on real sessions it predicted another day best (docs/calibration.md, "
            "\"Beyond geometry\"); --level chooses another\n"
        )
    if res.loo_pos_rms is not None:
        text += (f"expected error on rows not fitted (closed-form leave-one-out over the {data_rows(fit)} rows): "
                 f"{res.loo_pos_rms * 1e3:.4f} mm RMS\n")
    if args.output and args.patch_urdf:
        text += _deploy.write_patched(args, res)
    elif args.output:
        # The calibrated table itself: modified DH with the Hayati rows' beta column, base and
        # tool, which kinchain reads back (load_description; as_model=True for the model).
        kind = "a modified DH table" + ("" if res.model.is_plain_dh else " with Hayati's beta column")
        header = [
            f"# calibrated by `kinchain calibrate` from {_bag.source_name(args)}: {kind}",
            f"# level {res.level}; converged: {res.converged} ({res.reason})",
        ]
        header += [
            f"# {key} (in the marker frame of marker 1, m): {value}"
            for key, value in res.extras.items() if key.startswith("marker")
        ]
        # the robot in its own frame; where the measurement system stood and the marker on the
        # tool are written apart (measurement_frame, marker_frame), for evaluate
        robot = res.robot_model(root_measured=args.measurement_frame_is_root, tip_measured=args.marker_is_tip)
        header.append("# base and tool: the robot's own; measurement_frame and marker_frame: the measurement setup")
        text_out = dumps_description(robot, description_format(args.output))
        write_output(args.output, "\n".join(header) + "\n" + text_out)
        text += f"\ncalibrated model written to {args.output} ({kind})\n" + _deploy.setup_lines(args, res)
    text += _deploy.write_extrinsics(args, res)
    if args.plot:
        from kinchain.calibration.figure import plot_report

        plot_report(res, fit, args.plot, holdout, sigma=(sp, sr))
        text += f"figure written to {args.plot}\n"
    if args.html:
        from kinchain.calibration.html_report import calibration_html

        page = calibration_html(res, fit, holdout, source=args.measurements, text=text, sigma=(sp, sr))
        write_output(args.html, page)
        text += f"HTML report written to {args.html}\n"
    if args.json:
        payload = dumps_json(
            report_dict(
                res,
                source=_bag.source_name(args),
                output=args.output,
                n_holdout=0 if holdout is None else data_rows(holdout),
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


#: The factor of `kinchain.calibration.DEFAULT_PRIOR` of the default model, for one point per
#: posture (see `_default_model`).
DEFAULT_PRIOR_FACTOR = 2.0


def _default_model(args: argparse.Namespace, nominal: Any, fit: Any, is_obs: bool) -> tuple[Any, Any, Any, Any]:
    """The prior, compliance and backlash the options ask for. Without --level, the default
    model (docs/calibration.md, "Beyond geometry"): the full level, the default prior × 2/√K
    (K markers per posture), compliance on every revolute joint whose gravity torque varies
    when the robot has inertials. Where a prior is used and no noise is stated, the noise is
    where the fit's own residual matches it (`calibrate(sigma_from_fit=True)`). Returns
    (prior, compliance, backlash, sigma_from_fit)."""
    default = args.level is None  # the default model (docs/calibration.md, "Beyond geometry")
    spec = args.prior
    if spec is None:
        # the default model's prior: the manufacturing-tolerance defaults × 2, per posture: the
        # K markers of a posture share most of their error (the model's, not the camera's), so
        # they weigh like √K points against the prior (docs/calibration.md, "Beyond geometry")
        k = fit.points.k if is_obs and fit.points is not None else 1
        prior: Any = round(DEFAULT_PRIOR_FACTOR / math.sqrt(k), 6) if default else None
    elif spec.strip() == "none":
        prior = None
    else:
        prior = parse_prior(spec)
    chain = _gravity_source(args)
    has_mass = chain is not None and getattr(chain, "inertials", None) is not None
    comp: Any = (args.compliance or ("all" if default and has_mass else "none")).strip()
    if comp == "all":
        comp = True
    elif comp == "none":
        comp = None
    elif not has_mass:
        raise KinchainError(
            "--compliance needs the robot's inertials (a URDF with <inertial> elements, an MJCF model, or mass/com in "
            f"a PoE description); {args.robot} has none"
        )
    back: Any = args.backlash.strip()
    back = None if back == "none" else True if back == "all" else back
    if back is not None and not has_mass:
        raise KinchainError(f"--backlash needs the robot's inertials; {args.robot} has none")
    if args.level == "auto":
        if back is not None or comp not in (None, True):
            raise KinchainError("--level auto chooses whether to model compliance and backlash; give neither option")
        # the joint-term candidates join the choice where the robot has the masses for them
        comp = True if has_mass and args.compliance != "none" else None
    from_fit = False
    if prior is not None and args.sigma_pos is None and args.sigma_rot is None:
        # no noise given: is it in the table? (σ columns; a pose table's σ columns are read)
        from_fit = not (_has_sigma_columns(fit) or (not is_obs and fit.sigma_pos is not None))
    return prior, comp, back, from_fit


def _has_sigma_columns(data: Any) -> bool:
    """Whether the table gave σ's of its own (a sigma_pos / sigma_posK column, mapped or not)."""
    # `units` maps each column read to "[unit]" (read under its own name) or "role [unit]"
    roles = [c if u.startswith("[") else u.split(" [")[0] for c, u in data.units.items()]
    return any(r.startswith("sigma_pos") for r in roles)


def _gravity_source(args: argparse.Namespace) -> Any:
    """The robot as a Chain with its inertials (None for a DH source without them)."""
    from kinchain.kinematics.chain import Chain

    if not hasattr(args, "_gravity_chain"):
        got = load_robot_model(args)
        args._gravity_chain = got if isinstance(got, Chain) else None
    return args._gravity_chain


def _floats_opt(text: str | None, flag: str, sizes: tuple[int, ...]) -> Any:
    if text is None:
        return None
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) not in sizes or not all(math.isfinite(x) for x in v):
        want = " or ".join(str(n) for n in sizes)
        raise KinchainError(f"{flag} expects {want} comma-separated numbers, got {text!r}")
    return v[0] if len(v) == 1 else v


def _obs_sigma(obs: Any) -> np.ndarray:
    """Every σ of an `Observations` (m)."""
    parts = [p.sigma.reshape(-1) for p in (obs.points, obs.distances, obs.planes, obs.fixed) if p is not None]
    return np.concatenate(parts)




def _id_values(specs: list[str], flag: str, form: str, n: int) -> dict[str, list[float]]:
    """``ID=v1,...,vn`` options (repeatable) as ``{id: [v1, ..., vn]}``, n finite numbers each."""
    out: dict[str, list[float]] = {}
    for spec in specs:
        pid, _, vals = spec.partition("=")
        try:
            v = [float(x) for x in vals.split(",")]
        except ValueError:
            v = []
        if not pid.strip() or len(v) != n or not all(math.isfinite(x) for x in v):
            raise KinchainError(f"{flag} expects {form} ({n} finite numbers), got {spec!r}")
        out[pid.strip()] = v
    return out


def _planes(specs: list[str]) -> dict[str, tuple[list[float], float]]:
    """--plane ID=nx,ny,nz,c (file length unit) as `read_table` takes them."""
    return {k: (v[:3], v[3]) for k, v in _id_values(specs, "--plane", "ID=nx,ny,nz,c", 4).items()}


def _fixed_points(specs: list[str]) -> dict[str, list[float]]:
    """--fixed-point ID=x,y,z (file length unit) as `read_table` takes them."""
    return _id_values(specs, "--fixed-point", "ID=X,Y,Z", 3)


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
