"""Scaling out: work as independent, idempotent, seeded tasks over chunks, run on any
`concurrent.futures.Executor` or on Dask (extra ``kinchain[dask]``), for datasets of sampled
configurations (`sample`), workspace maps reduced over chunks (`maps`) and the calibration of
fleets of robots (`fleet`). See ``docs/scaling.md``. Neither Dask nor pyarrow is imported
until a function here needs it.
"""

from kinchain.scale.executor import ENGINES, RenewingPool, cpu_count, open_executor, run_tasks
from kinchain.scale.sample import SampleSpec, partition_configurations, robot_hash, sample_dataset

__all__ = [
    "ENGINES",
    "RenewingPool",
    "SampleSpec",
    "cpu_count",
    "open_executor",
    "partition_configurations",
    "robot_hash",
    "run_tasks",
    "sample_dataset",
]
