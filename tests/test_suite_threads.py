"""The test processes run one BLAS thread each (tests/conftest.py sets OPENBLAS_NUM_THREADS
before numpy loads; with `-n auto` a worker per core, more threads only oversubscribe the cores).
This checks that the setting came early enough: OpenBLAS reads it once, when numpy loads it."""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numpy as np
import pytest


def _openblas() -> ctypes.CDLL:
    libs = sorted((Path(np.__file__).parent.parent / "numpy.libs").glob("libscipy_openblas*.so*"))
    if not libs:
        pytest.skip("numpy is not linked with its bundled scipy-openblas")
    return ctypes.CDLL(str(libs[0]))


def test_numpy_blas_runs_one_thread_per_test_process():
    lib = _openblas()
    get = next((getattr(lib, f) for f in ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads")
                if hasattr(lib, f)), None)
    if get is None:
        pytest.skip("no get_num_threads in numpy's OpenBLAS")
    # "1" unless the caller set another value, which must then be the one OpenBLAS runs
    assert get() == int(os.environ.get("OPENBLAS_NUM_THREADS", "-1"))
