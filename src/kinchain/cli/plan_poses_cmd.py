"""``kinchain plan-poses ROBOT -k 50``: where to measure for a well-conditioned calibration."""

from __future__ import annotations

import argparse
import io
from typing import Any

from kinchain._validation import KinchainError
from kinchain.cli._common import (
    add_robot_argument,
    check_count,
    check_outputs,
    load_robot_model,
    split_names,
    write_output,
)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "plan-poses",
        help="choose measurement configurations that maximise an observability index",
        description="Select K configurations from random candidates within the joint limits (or "
        "a CSV with columns q1..qn) that maximise an observability index of the calibration "
        "matrix (greedy, then exchange passes), and write them as CSV (q1..qn).",
    )
    add_robot_argument(p)
    p.add_argument(
        "-k", type=int, default=50, help="number of configurations to select (default 50)"
    )
    p.add_argument("--candidates", type=int, default=1000, help="random candidates (default 1000)")
    p.add_argument(
        "--candidates-file", metavar="CSV", help="candidate configurations (columns q1..qn)"
    )
    p.add_argument(
        "--index",
        choices=("O1", "O2", "O3", "O4", "O5"),
        default="O1",
        help="observability index to maximise (default O1, product of singular values)",
    )
    p.add_argument(
        "--position-only", action="store_true", help="plan for position-only measurements"
    )
    p.add_argument(
        "--fix", action="append", default=[], metavar="NAMES", help="parameters held at nominal"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("-o", "--output", help="CSV to write (default, or '-': stdout)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import csv
    import sys

    from kinchain.calibration.model import as_model
    from kinchain.calibration.planning import plan_poses
    from kinchain.calibration.tables import read_configurations

    check_outputs({"-o": args.output}, [args.robot, args.candidates_file])
    model = as_model(load_robot_model(args))
    # each candidate costs its identification Jacobian (6 rows of about 6 (dof + 1) parameters)
    check_count(args.candidates, "--candidates", 36 * (model.dof + 1), what="candidates")
    cand: Any = args.candidates
    if args.candidates_file:
        cand = read_configurations(args.candidates_file, robot=model)
    if args.k < 1:
        raise KinchainError(f"-k expects >= 1, got {args.k}")
    fixed = split_names(args.fix)
    plan = plan_poses(
        model,
        args.k,
        candidates=cand,
        index=args.index,
        r=3 if args.position_only else 6,
        fixed=fixed,
        seed=args.seed,
    )
    r = 3 if args.position_only else 6
    if args.k * r <= plan.identifiability.n_identifiable:
        n_id = plan.identifiability.n_identifiable
        raise KinchainError(
            f"-k {args.k}: {args.k} poses give {args.k * r} equations for the {n_id} "
            f"identifiable parameters: choose -k {n_id // r + 1} or more (several times that "
            "for a useful calibration)"
        )
    out = io.StringIO()
    out.write(
        f"# kinchain plan-poses for {model.name}: {args.k} configurations maximising {args.index}\n"
    )
    out.write("# " + ", ".join(f"{k} = {v:.4g}" for k, v in plan.indices.items()) + "\n")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(model.joint_names)  # the header every command reads (fk --q-file, simulate, ...)
    for row in plan.q:
        w.writerow([repr(float(x)) for x in row])
    write_output(args.output or "-", out.getvalue())
    idf = plan.identifiability
    sel, rnd = plan.indices, plan.random_indices
    msg = (
        f"kinchain: {idf.n_identifiable} identifiable parameters; selected {args.index} = "
        f"{sel[args.index]:.4g} vs {rnd[args.index]:.4g} for {args.k} random candidates"
    )
    if sel["O2"] > 0 and rnd["O2"] > 0:
        msg += f"; condition number {1 / sel['O2']:.4g} vs {1 / rnd['O2']:.4g}"
    print(msg, file=sys.stderr)
    return 0
