"""``kinchain simulate ROBOT -o measurements.csv``: simulated calibration measurements."""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.cli._common import (
    add_robot_argument,
    check_count,
    check_description_output,
    check_outputs,
    load_robot_model,
    nonnegative_float,
)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="perturb ROBOT into a 'true' robot and write noisy measurements of it (CSV)",
        description="Perturb the nominal ROBOT (Gaussian deviations of every parameter and of "
        "the encoder offsets), sample configurations within the joint limits (or read them), "
        "and write measurements with Gaussian noise. With --repeat, each configuration is "
        "measured several times with its commanded (nominal) pose, for `kinchain accuracy`.",
    )
    add_robot_argument(p)
    p.add_argument("-o", "--output", required=True, help="measurement CSV to write")
    p.add_argument(
        "-n", "--poses", type=int, default=200, help="number of configurations (default 200)"
    )
    p.add_argument(
        "--configurations",
        metavar="CSV",
        help="take the configurations (columns q1..qn) from this file, e.g. plan-poses output",
    )
    p.add_argument(
        "--sigma-pos", type=nonnegative_float, default=1e-4, help="position noise σ, m (default 1e-4)"
    )
    p.add_argument(
        "--sigma-rot", type=nonnegative_float, default=1e-4, help="rotation noise σ, rad (default 1e-4)"
    )
    p.add_argument("--position-only", action="store_true", help="write positions only")
    p.add_argument(
        "--length-dev", type=nonnegative_float, default=1e-3, help="σ of a, d and base/tool shifts, m (1e-3)"
    )
    p.add_argument(
        "--angle-dev", type=nonnegative_float, default=0.5, help="σ of α, β and base/tool rotations, deg (0.5)"
    )
    p.add_argument(
        "--offset-dev", type=nonnegative_float, default=0.5, help="σ of the encoder offsets, deg (0.5)"
    )
    p.add_argument(
        "--repeat", type=int, default=1, help="measurements per configuration (accuracy data)"
    )
    p.add_argument(
        "--outliers", type=int, default=0, help="corrupt this many rows with 10 mm / 1 deg errors"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--true-model",
        metavar="FILE.toml|FILE.yaml",
        help="also write the true robot as a description (never over ROBOT's file)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinchain.calibration.measurements import Measurements, write_measurements
    from kinchain.calibration.model import as_model
    from kinchain.calibration.simulate import perturb, random_configurations, simulate_measurements
    from kinchain.calibration.tables import read_configurations
    from kinchain.description import description_format, dumps_description, write_atomic

    check_outputs(
        {"-o": args.output, "--true-model": args.true_model},
        [args.robot, args.configurations],
    )
    if args.poses < 1 or args.repeat < 1 or args.outliers < 0:
        raise KinchainError("--poses and --repeat expect >= 1, --outliers >= 0")
    if args.true_model:
        check_description_output(args.true_model, [args.robot])
    nominal = as_model(load_robot_model(args))
    # a row is q, the pose (16) and the CSV text; the poses are checked before any is drawn
    check_count(args.poses, "-n/--poses", (nominal.dof + 16) * max(args.repeat, 1), what="poses")
    true, _ = perturb(
        nominal,
        length_dev=args.length_dev,
        angle_dev=math.radians(args.angle_dev),
        offset_dev=math.radians(args.offset_dev),
        seed=args.seed,
    )
    rng = np.random.default_rng(args.seed + 2)
    if args.configurations:
        q = read_configurations(args.configurations, robot=nominal)
    else:
        q = random_configurations(nominal, args.poses, rng)
    pose_id = None
    if args.repeat > 1:
        pose_id = tuple(str(i + 1) for i in range(len(q)) for _ in range(args.repeat))
        q = np.repeat(q, args.repeat, axis=0)
    meas = simulate_measurements(
        true,
        q,
        sigma_pos=args.sigma_pos,
        sigma_rot=args.sigma_rot,
        position_only=args.position_only,
        seed=args.seed,
    )
    pos, rot = meas.position.copy(), None if meas.rotation is None else meas.rotation.copy()
    if args.outliers:
        from kinchain.lie.so3 import _exp

        bad = rng.choice(len(q), size=min(args.outliers, len(q)), replace=False)
        d = rng.normal(size=(len(bad), 3))
        pos[bad] += 0.01 * d / np.linalg.norm(d, axis=1, keepdims=True)
        if rot is not None:
            w = rng.normal(size=(len(bad), 3))
            rot[bad] = (
                _exp(math.radians(1.0) * w / np.linalg.norm(w, axis=1, keepdims=True)) @ rot[bad]
            )
    cmd_p = cmd_R = None
    if pose_id is not None:
        Tc = nominal.fk(q)
        cmd_p, cmd_R = Tc[:, :3, 3], (None if rot is None else Tc[:, :3, :3])
    meas = Measurements(
        q=q,
        position=pos,
        rotation=rot,
        sigma_pos=meas.sigma_pos,
        sigma_rot=meas.sigma_rot,
        pose_id=pose_id,
        cmd_position=cmd_p,
        cmd_rotation=cmd_R,
    )
    comment = (
        f"simulated by `kinchain simulate {args.robot}` seed {args.seed}: "
        f"deviations {args.length_dev} m, "
        f"{args.angle_dev} deg, offsets {args.offset_dev} deg; noise sigma_pos {args.sigma_pos} m, "
        f"sigma_rot {args.sigma_rot} rad; {args.outliers} outlier rows"
    )
    # rendered before anything is written (a YAML file needs PyYAML); the table itself (modified
    # DH, a beta column on the Hayati rows), exact, whatever its base
    true_text = (
        dumps_description(true, description_format(args.true_model))
        if args.true_model
        else None
    )
    write_measurements(args.output, meas, comment=comment, joint_names=nominal.joint_names)
    print(f"wrote {meas.n_poses} measurements of a perturbed {nominal.name} to {args.output}")
    if true_text is not None:
        write_atomic(args.true_model, true_text)
        print(f"wrote the true robot to {args.true_model}")
    return 0
