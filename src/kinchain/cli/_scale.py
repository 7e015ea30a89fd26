"""Options and output shared by the commands that scale out (``sample``, ``workspace
--map-out``, ``fleet``): where the tasks run, counts such as ``1e9``, the progress bar."""

from __future__ import annotations

import argparse
import math
import sys
import time
from contextlib import AbstractContextManager
from typing import Any

from kinchain._validation import KinchainError

#: Largest count of a dataset or map (a bound on typing errors, not on the machinery).
MAX_COUNT = 10**13


def add_executor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes on this machine (default: one per CPU; 1: in this process)")
    p.add_argument("--engine", choices=("process", "dask"), default="process",
                   help="process: the standard library's process pool (default); dask: a Dask local "
                   "cluster bound to 127.0.0.1 (extra kinchain[dask])")
    p.add_argument("--scheduler", metavar="ADDR",
                   help="address of a running Dask scheduler, e.g. tcp://host:8786 (implies --engine dask)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def parse_count(text: str, flag: str) -> int:
    """A positive whole number written as ``1000000``, ``1e6`` or ``1_000_000``."""
    try:
        x = float(str(text).replace("_", ""))
    except ValueError:
        raise KinchainError(f"{flag}: expected a positive whole number such as 1e6, got {text!r}") from None
    if not math.isfinite(x) or x < 1 or x != math.floor(x):
        raise KinchainError(f"{flag}: expected a positive whole number such as 1e6, got {text!r}")
    if x > MAX_COUNT:
        raise KinchainError(f"{flag}: at most {MAX_COUNT:.0e}, got {text!r}")
    return int(x)


def executor_of(args: argparse.Namespace) -> AbstractContextManager[Any]:
    """The executor the options ask for (a null context giving None for ``--workers 1`` without
    Dask: the tasks then run in this process)."""
    import contextlib

    from kinchain.scale.executor import open_executor

    if args.workers is not None and args.workers < 1:
        raise KinchainError(f"--workers: expected a positive integer, got {args.workers}")
    if args.scheduler is None and args.engine == "process" and args.workers == 1:
        return contextlib.nullcontext(None)
    return open_executor(args.engine, workers=args.workers, scheduler=args.scheduler)


class ProgressBar:
    """``[#####.....] 12/40 partitions  1,200,000 rows  3.1 s`` on stderr, at most ~4 times a
    second, when stderr is a terminal (or `force`); cleared at the end."""

    def __init__(self, what: str, enabled: bool, force: bool = False) -> None:
        self.what = what
        self.enabled = enabled and (force or sys.stderr.isatty())
        self.t0 = time.perf_counter()
        self.last = -1.0

    def __call__(self, done: int, total: int, rows: int | None = None) -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self.last < 0.25 and done < total):
            return
        self.last = now
        width = 30
        fill = int(width * done / max(total, 1))
        extra = f"  {rows:,} rows" if rows is not None else ""
        sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {done}/{total} {self.what}{extra}  "
                         f"{now - self.t0:.1f} s ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()
