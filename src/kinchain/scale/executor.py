"""Where the tasks of `kinchain.scale` run: any `concurrent.futures.Executor`, a local pool of
processes, or Dask (`dask.distributed`), locally or on a cluster.

Work is a list of independent, idempotent tasks ``fn(item)``: each reads only its item (a
partition index, a robot of a fleet), writes only its own output (atomically) and returns a
small result; running a task twice gives the same output. So any executor runs it, a task lost
with a worker can run again, and a run that stops can be resumed. `run_tasks` feeds an
executor a bounded window of tasks and gives the results back in the order of the items (a
reduction over them is then the same whatever the number of workers).

`open_executor` makes one: ``"process"`` (the standard library's `ProcessPoolExecutor`,
renewed when a worker dies), ``"dask"`` (a `distributed.LocalCluster` of processes on
127.0.0.1 only, one thread each, sized to the machine), or a Dask scheduler by address
(``tcp://host:8786``, the user's cluster). Dask is imported only here, when it is asked for.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any, TypeVar

from kinchain._optional import require
from kinchain._validation import KinchainError

__all__ = ["ENGINES", "THREAD_VARIABLES", "RenewingPool", "cpu_count", "dask_client", "open_executor", "run_tasks"]

#: Engines of `open_executor`.
ENGINES = ("process", "dask")

T = TypeVar("T")
R = TypeVar("R")


def cpu_count() -> int:
    """The CPUs this process may run on (the affinity mask where the system has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


#: Thread counts of the libraries a worker process uses (numpy's BLAS reads its variable when
#: it loads, so these must be in the environment the worker starts with).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class RenewingPool(Executor):
    """A process pool for `run_tasks` that can be renewed after a worker died.

    The standard library's pool is broken for good once one of its processes is killed
    (`BrokenProcessPool` on every future); `renew` starts a new pool, and `run_tasks` submits
    again the tasks that were in flight (they are idempotent).

    The workers are started fresh ("spawn"), with ``KINCHAIN_NUM_THREADS`` and the BLAS thread
    variables set to `threads_per_worker` (where the user has not set them): the workers share
    the cores instead of each running a thread per core, which oversubscribes the machine (a
    forked worker would inherit the parent's BLAS threads). The variables are set in this
    process while the pool is open (the workers start on demand) and restored at `shutdown`.
    """

    def __init__(self, workers: int, threads_per_worker: int = 1) -> None:
        import multiprocessing

        self.workers = int(workers)
        self.threads = int(threads_per_worker)
        self._context = multiprocessing.get_context("spawn")
        self._saved: dict[str, str | None] = {}
        for var in ("KINCHAIN_NUM_THREADS", *THREAD_VARIABLES):
            if var == "KINCHAIN_NUM_THREADS" or var not in os.environ:
                self._saved[var] = os.environ.get(var)
                os.environ[var] = str(self.threads)
        self._pool = self._new()
        self.renewals = 0

    def _new(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=self._context)

    def submit(self, fn: Callable[..., R], /, *args: Any, **kwargs: Any) -> Future[R]:
        return self._pool.submit(fn, *args, **kwargs)

    def renew(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new()
        self.renewals += 1

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        try:
            self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)
        finally:
            for var, value in self._saved.items():
                if value is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = value
            self._saved = {}


def _workers_of(executor: Executor) -> int:
    for attr in ("workers", "_max_workers"):
        n = getattr(executor, attr, None)
        if isinstance(n, int) and n > 0:
            return n
    return cpu_count()


def run_tasks(
    fn: Callable[[T], R],
    items: Iterable[T],
    executor: Executor | None = None,
    *,
    window: int | None = None,
    retries: int = 3,
) -> Iterator[tuple[T, R]]:
    """``(item, fn(item))`` for every item, in the order of `items`.

    Parameters
    ----------
    fn : callable
        A picklable function of one item (module level, or a `functools.partial` of one);
        idempotent, as it may run more than once for an item.
    items : iterable
        The work; read lazily, so a billion-sample run holds only `window` items at a time.
    executor : concurrent.futures.Executor, optional
        Where to run; None runs in this process, one item after the other (the serial run
        every parallel one must equal).
    window : int, optional
        Tasks in flight at most (default four per worker): bounds the memory of the results
        waiting for their turn.
    retries : int
        How often the tasks in flight are submitted again after the pool lost a worker
        (`RenewingPool`; Dask reschedules lost tasks by itself).
    """
    if executor is None:
        for item in items:
            yield item, fn(item)
        return
    if window is None:
        window = 4 * _workers_of(executor)
    if window < 1:
        raise KinchainError(f"expected `window` >= 1, got {window}")
    pending: deque[tuple[T, Future[R]]] = deque()
    source = iter(items)
    exhausted = False
    renewals = 0
    try:
        while True:
            while not exhausted and len(pending) < window:
                try:
                    item = next(source)
                except StopIteration:
                    exhausted = True
                    break
                pending.append((item, executor.submit(fn, item)))
            if not pending:
                return
            item, fut = pending[0]
            try:
                result = fut.result()
            except Exception as exc:
                if not isinstance(exc, BrokenProcessPool):
                    if type(exc).__name__ == "KilledWorker":  # Dask gave up on a task's lost workers
                        raise KinchainError(
                            f"the workers running item {item!r} died repeatedly ({exc}); run again to resume"
                        ) from None
                    raise
                renew = getattr(executor, "renew", None)
                if renew is None or renewals >= retries:
                    raise KinchainError(
                        "a worker process died and the pool cannot go on "
                        f"(after {renewals} renewals); run again to resume"
                    ) from None
                renewals += 1
                renew()
                items_left = [it for it, _ in pending]
                pending = deque((it, executor.submit(fn, it)) for it in items_left)
                continue
            pending.popleft()
            yield item, result
    finally:
        for _, fut in pending:
            fut.cancel()


def _check_scheduler(address: str) -> str:
    if not isinstance(address, str) or "://" not in address:
        raise KinchainError(f"--scheduler: expected an address such as tcp://host:8786, got {address!r}")
    return address


@contextmanager
def open_executor(
    engine: str = "process",
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    threads_per_worker: int = 1,
    memory_limit: str | None = None,
) -> Iterator[Executor]:
    """An executor for `run_tasks`, shut down when the block ends.

    Parameters
    ----------
    engine : {"process", "dask"}
        "process": a `RenewingPool` of `workers` processes. "dask": Dask, a cluster at
        `scheduler` if given, else a local cluster of `workers` processes with
        `threads_per_worker` threads each, every server bound to 127.0.0.1 and no dashboard.
        A local worker's compiled kernels run `threads_per_worker` threads
        (``KINCHAIN_NUM_THREADS``): the workers share the cores between them.
    workers : int, optional
        Processes (default: the CPUs of this machine). Not used with a `scheduler`.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); implies "dask".
    memory_limit : str, optional
        Memory limit per worker of a local Dask cluster (``"2GiB"``; default Dask's).
    """
    if scheduler is not None:
        engine = "dask"
        _check_scheduler(scheduler)
    if engine not in ENGINES:
        raise KinchainError(f"expected `engine` to be one of {ENGINES}, got {engine!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise KinchainError(f"--workers: expected a positive integer, got {workers!r}")
    n = workers or cpu_count()
    if engine == "process":
        pool = RenewingPool(n, threads_per_worker)
        try:
            yield pool
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    with dask_client(scheduler=scheduler, workers=n, threads_per_worker=threads_per_worker,
                     memory_limit=memory_limit) as client:
        ex = client.get_executor(pure=False, retries=3)
        ex.workers = len(client.scheduler_info().get("workers", {})) or n
        yield ex


@contextmanager
def dask_client(
    *, scheduler: str | None = None, workers: int | None = None, threads_per_worker: int = 1,
    memory_limit: str | None = None,
) -> Iterator[Any]:
    """A `distributed.Client`: of the scheduler at `scheduler`, or of a new local cluster of
    `workers` processes bound to 127.0.0.1 (the scheduler, the nannies, the workers and their
    HTTP servers for health checks: nothing listens on another address; no dashboard), closed
    with its cluster when the block ends."""
    require("distributed", "dask", "Dask execution (--scheduler, --engine dask)")
    import distributed

    if scheduler is not None:
        client = distributed.Client(_check_scheduler(scheduler))
        try:
            yield client
        finally:
            client.close()
        return
    kwargs: dict[str, Any] = {} if memory_limit is None else {"memory_limit": memory_limit}
    cluster = distributed.LocalCluster(
        n_workers=workers or cpu_count(), threads_per_worker=threads_per_worker, processes=True,
        host="127.0.0.1", dashboard_address=None, worker_dashboard_address=None,
        # no dashboard; the scheduler's small HTTP server (health checks) on a free loopback port
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
        env={"KINCHAIN_NUM_THREADS": str(int(threads_per_worker)),
             **{var: str(int(threads_per_worker)) for var in THREAD_VARIABLES}}, **kwargs,
    )
    try:
        client = distributed.Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()
