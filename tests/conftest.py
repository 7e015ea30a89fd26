"""Fixtures and hooks for the whole suite (the helpers themselves live in kc_helpers.py).

With ``KINCHAIN_REQUIRE_ALL=1`` (set by ``.ci/run``) a skipped test or module counts as a
failure: in CI every optional part (xacro, pinocchio, matplotlib, viser, Chromium) is installed,
so a skip there would hide a missing install step.
"""

from __future__ import annotations

import importlib.metadata
import os
from collections.abc import Generator
from typing import Any

import pytest

# One BLAS / OpenMP thread per test process, set before anything imports numpy (this file loads
# before the test modules, in the main process and in every xdist worker, which also inherit it).
# `-n auto` already runs one worker per core; OpenBLAS's own pool of a thread per core on top of
# that oversubscribes the cores, and its threads spin: on the 2-core development machine a
# 600 x 60 SVD took 1.8 ms with one thread and 24 ms with two while the other worker ran, and
# the default TIAGo calibration 3.3 s against 21 s. A value the caller set is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# kinchain's optional torch extension (a native autograd node, built once per machine into the
# user's cache) stays off for the suite: whether this machine's cache holds one must not change
# what the tests exercise. tests/test_torch_extension.py builds its own and checks it against
# the Python node that serves every call without it.
os.environ["KINCHAIN_TORCH_EXTENSION"] = "0"



def _xla_compiles_fast() -> None:
    """XLA's older elemental CPU emitters (``--xla_cpu_use_fusion_emitters=false``) for the JAX
    tests: they compile many small functions once each, and XLA's compile is most of their time.
    Measured with jaxlib 0.10.2 (tests/test_autodiff.py and test_gravity.py in one process): 67 s
    with the default emitters, 56 s with these; the jitted Hessian of the mimic chain compiles
    in 1.2 s instead of 2.1 s, with the same values to the tests' tolerances. XLA aborts the
    process on a flag it does not know, so only the jaxlib line it was measured with gets it;
    set before JAX starts its backend (at the first computation, after this file loads)."""
    try:
        version = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return
    flag = "--xla_cpu_use_fusion_emitters=false"
    flags = os.environ.get("XLA_FLAGS", "")
    if version.split(".")[:2] == ["0", "10"] and "xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {flag}".strip()


_xla_compiles_fast()

from kc_helpers import batch_shape, regime  # noqa: E402, F401  (fixtures, re-exported for pytest)

REQUIRE_ALL = os.environ.get("KINCHAIN_REQUIRE_ALL", "") not in ("", "0")


def _fail_skip(rep: Any) -> None:
    if REQUIRE_ALL and rep.skipped and not hasattr(rep, "wasxfail"):
        rep.outcome = "failed"
        rep.longrepr = f"skipped, but KINCHAIN_REQUIRE_ALL is set: {rep.longrepr}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Generator[None, Any, None]:
    outcome = yield
    _fail_skip(outcome.get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Generator[None, Any, None]:
    outcome = yield
    _fail_skip(outcome.get_result())


#: Test files with tests of several seconds each (JAX compiling its ops, a headless browser, a C++ compile,
#: calibrations on the real sessions, the documented commands, the ROS bag of the real session).
#: They go to the workers first, so that none of them starts when the rest of the suite is done
#: (longest first: on 2 workers the suite's wall time is then about its sum / 2).
_LONG_FIRST = (
    "tests/test_autodiff.py", "tests/test_gravity.py", "tests/test_readme_commands.py", "_browser.py",
    "tests/calibration/test_real_data.py", "tests/rosbag/test_tiago_bag.py", "tests/calibration/test_joint_terms.py",
    "tests/test_torch_extension.py",  # its compile of the extension (~25 s)
)
#: The torch and JAX tests run on one worker (``--dist loadgroup``): JAX compiles every op for
#: each shape once per process, and split over two workers the same ops were compiled twice
#: (71 s in one process, 97 s of the workers' time split).
_ONE_WORKER = ("tests/test_autodiff.py", "tests/test_gravity.py")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: not any(part in item.nodeid for part in _LONG_FIRST))  # stable
    for item in items:
        if item.nodeid.startswith(_ONE_WORKER):
            item.add_marker(pytest.mark.xdist_group("autodiff"))
