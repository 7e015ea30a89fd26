"""``kinchain sample``: a partitioned Parquet dataset of sampled configurations, their poses,
optionally the manipulability and inverse kinematics from other seeds (`kinchain.scale.sample`).

``kinchain sample ur5 --n 1e6 --ik --jacobian --out data/`` writes ``data/part-000000.parquet``
... and ``data/_manifest.json``; the same command on a directory that holds part of the
dataset writes only the missing partitions.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from kinchain.cli._common import add_robot_argument, load_robot
from kinchain.cli._scale import ProgressBar, add_executor_arguments, executor_of, parse_count


def register(sub: Any) -> None:
    p = sub.add_parser(
        "sample",
        help="write a partitioned Parquet dataset of sampled configurations, poses and IK (resumable)",
        description="Draw N configurations uniformly within the joint limits (revolute joints without "
        "limits: [-pi, pi]), in partitions of --partition-size rows each with its own seeded stream "
        "(numpy SeedSequence(seed, spawn_key=(partition,))), and write per partition a Parquet file "
        "with q (rad, m), the tip pose x,y,z (m), qw,qx,qy,qz, and with --jacobian the manipulability, "
        "with --ik the IK solution from another seed, its success flag and residuals. The dataset is "
        "the same bit for bit whatever --workers; finished partitions are kept when the command runs "
        "again on the same --out (resume). Extra kinchain[parquet] (kinchain[dask] for Dask).",
    )
    add_robot_argument(p)
    p.add_argument("--n", required=True, metavar="N", help="number of samples, e.g. 1e6")
    p.add_argument("--out", required=True, metavar="DIR", help="dataset directory (made if missing)")
    p.add_argument("--seed", type=int, default=0, help="seed of the dataset (default 0)")
    p.add_argument("--partition-size", default="100000", metavar="K", help="rows per partition (default 1e5)")
    p.add_argument("--ik", action="store_true", help="add IK solutions from another seed and their success flags")
    p.add_argument("--ik-seeds", type=int, default=1, metavar="S",
                   help="seeds per IK target: the random other seed, then restarts (default 1)")
    p.add_argument("--jacobian", action="store_true", help="add the manipulability of the space Jacobian")
    add_executor_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinchain.scale.sample import SampleSpec, sample_dataset

    n = parse_count(args.n, "--n")
    k = parse_count(args.partition_size, "--partition-size")
    chain = load_robot(args)
    spec = SampleSpec(chain, n, partition_size=k, seed=args.seed, ik=args.ik, jacobian=args.jacobian,
                      ik_seeds=args.ik_seeds)
    bar = ProgressBar("partitions", not args.no_progress)
    t0 = time.perf_counter()
    try:
        with executor_of(args) as ex:
            manifest = sample_dataset(spec, args.out, executor=ex, progress=bar)
    finally:
        bar.close()
    dt = time.perf_counter() - t0
    c = manifest["counts"]
    kept = manifest["partitions"] - manifest["written_now"]
    ik = f", IK reached {c['ik_success']:,} of {c['rows']:,}" if args.ik else ""
    print(f"kinchain: {c['rows']:,} samples in {c['partitions']} partitions ({kept} kept from an earlier run) "
          f"in {dt:.2f} s{ik}; wrote {args.out}", file=sys.stderr)
    return 0
