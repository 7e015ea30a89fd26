"""The compiled kernels (kinchain.kinematics._fast / _ckernels) against the numpy reference.

Every check compares the compiled path with the pure numpy path of `kinchain.kinematics.poe`
(``backend="numpy"``), an independent route: the kernels factor the chain into constant
frames and z-axis joint motions, the reference multiplies matrix exponentials.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import pickle
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinchain
from kinchain import KinchainError, robots
from kinchain.kinematics import _fast, poe
from kinchain.kinematics.chain import Chain
from kinchain.lie.se3 import _exp

pytestmark = pytest.mark.skipif(
    not _fast.available() and not os.environ.get("KINCHAIN_REQUIRE_FAST"),
    reason="compiled kernels not built (set KINCHAIN_REQUIRE_FAST=1 to fail instead)",
)

TOL = 1e-12


def test_kernels_are_built() -> None:
    assert _fast.available(), "kinchain.kinematics._ckernels did not build or import"
    assert _fast._ck.ISA in ("baseline", "avx2", "avx512")


def _random_q(
    chain: Chain, shape: tuple[int, ...], seed: int = 0, scale: float = np.pi
) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-scale, scale, (*shape, chain.dof))


def _assert_all_routes(chain: Chain, q: np.ndarray, tol: float = TOL) -> None:
    """fk (tip and every frame), fk_all, space and body Jacobians, the world-aligned Jacobian
    of every frame: fast == numpy."""
    np.testing.assert_allclose(chain.fk(q), chain.fk(q, backend="numpy"), rtol=0, atol=tol)
    for f in chain.frame_names:
        np.testing.assert_allclose(
            chain.fk(q, frame=f), chain.fk(q, frame=f, backend="numpy"), rtol=0, atol=tol
        )
        np.testing.assert_allclose(chain.jacobian(q, f, kind="world"),
                                   chain.jacobian(q, f, kind="world", backend="numpy"), rtol=0, atol=tol)
    np.testing.assert_allclose(chain.fk_all(q), chain.fk_all(q, backend="numpy"), rtol=0, atol=tol)
    for frame in ("space", "body"):
        np.testing.assert_allclose(
            chain.jacobian(q, kind=frame), chain.jacobian(q, kind=frame, backend="numpy"), rtol=0, atol=tol
        )


@pytest.mark.parametrize("name", robots.names())
def test_builtin_robots_match_reference(name: str) -> None:
    chain = kinchain.load(name)
    q = _random_q(chain, (200,), seed=1)
    _assert_all_routes(chain, q)
    # the reference formulas themselves, without Chain's plumbing
    np.testing.assert_allclose(
        chain.fk(q), poe.fk_space(chain.screws, chain.home, q), rtol=0, atol=TOL
    )


@pytest.mark.parametrize("name", robots.names())
def test_single_configuration_routes(name: str) -> None:
    chain = kinchain.load(name)
    for q in _random_q(chain, (20,), seed=2):
        ref = chain.fk(q, backend="numpy")
        for variant in (q, q.tolist(), tuple(q.tolist())):
            T = chain.fk(variant)
            assert T.shape == (4, 4) and T.dtype == np.float64
            np.testing.assert_allclose(T, ref, rtol=0, atol=TOL)
        for variant in (q, q.tolist()):
            for frame in ("space", "body"):
                np.testing.assert_allclose(
                    chain.jacobian(variant, kind=frame), chain.jacobian(q, kind=frame, backend="numpy"),
                    rtol=0, atol=TOL,
                )
            np.testing.assert_allclose(
                chain.fk_all(variant), chain.fk_all(q, backend="numpy"), rtol=0, atol=TOL
            )
            f = chain.frame_names[len(chain.frame_names) // 2]
            np.testing.assert_allclose(
                chain.fk(variant, frame=f), chain.fk(q, frame=f, backend="numpy"), rtol=0, atol=TOL
            )


def test_single_configuration_is_a_fresh_array() -> None:
    ur5 = kinchain.load("ur5")
    q = np.zeros(6)
    a = ur5.fk(q)
    b = ur5.fk(q)
    assert a is not b and not np.shares_memory(a, b)
    a[0, 0] = 42.0
    assert b[0, 0] != 42.0


# ---------------------------------------------------------------------- random chains
def _random_chain(seed: int, n: int, prismatic: float = 0.3, pitch: bool = True) -> Chain:
    rng = np.random.default_rng(seed)
    S = np.zeros((n, 6))
    types = []
    for i in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        if rng.random() < prismatic:
            S[i, 3:] = axis
            types.append("prismatic")
        else:
            point = rng.normal(size=3)
            h = rng.normal() * 0.1 if pitch and rng.random() < 0.3 else 0.0
            S[i, :3] = axis
            S[i, 3:] = -np.cross(axis, point) + h * axis
            types.append("revolute")
    M = _exp(rng.normal(size=6))
    return Chain.from_poe(S, M, joint_types=types, name=f"random{seed}")


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 9))
def test_random_chains_with_prismatic_and_pitched_joints(seed: int, n: int) -> None:
    chain = _random_chain(seed, n)
    _assert_all_routes(chain, _random_q(chain, (17,), seed=seed, scale=3.0))


def test_long_chain_takes_the_heap_scratch_path() -> None:
    chain = _random_chain(7, 40)  # scratch larger than the kernels' stack buffer
    _assert_all_routes(chain, _random_q(chain, (70,), seed=3), tol=1e-11)


def test_base_tool_and_subchain_frames() -> None:
    ur5 = kinchain.load("ur5")
    T0 = _exp(np.array([0.1, -0.2, 0.3, 0.5, 0.0, 1.0]))
    c = ur5.with_base(T0).with_tool(_exp(np.array([0.0, 0.0, 0.4, 0.0, 0.0, 0.1])), name="gripper")
    _assert_all_routes(c, _random_q(c, (30,), seed=4))
    sub = c.subchain(base=c.frame_names[2], tip="gripper")
    _assert_all_routes(sub, _random_q(sub, (30,), seed=5))


def test_mimic_coupling() -> None:
    ur5 = kinchain.load("ur5")
    # joint 6 mimics joint 5 (θ6 = -2 q5 + 0.3), joint 4 mimics joint 2 (θ4 = 0.5 q2 - 0.1)
    A = np.zeros((6, 4))
    A[0, 0] = A[1, 1] = A[2, 2] = A[4, 3] = 1.0
    A[3, 1], A[5, 3] = 0.5, -2.0
    off = np.array([0.0, 0.0, 0.0, -0.1, 0.0, 0.3])
    c = ur5._replace(coupling=A, coupling_offset=off)
    q = _random_q(c, (50,), seed=6)
    _assert_all_routes(c, q)
    theta = q @ A.T + off
    np.testing.assert_allclose(c.fk(q), ur5.fk(theta), atol=TOL)
    np.testing.assert_allclose(c.jacobian(q), ur5.jacobian(theta) @ A, atol=TOL)
    np.testing.assert_allclose(c.fk(q[0]), c.fk(q[0], backend="numpy"), atol=TOL)


# ---------------------------------------------------------------------- shapes and inputs
@pytest.mark.parametrize("shape", [(), (1,), (0,), (3, 1), (2, 3, 4)])
def test_batch_shapes(shape: tuple[int, ...]) -> None:
    panda = kinchain.load("panda")
    q = _random_q(panda, shape, seed=8)
    k = len(panda.frame_names)
    assert panda.fk(q).shape == (*shape, 4, 4)
    assert panda.fk_all(q).shape == (*shape, k, 4, 4)
    assert panda.jacobian(q).shape == (*shape, 6, 7)
    _assert_all_routes(panda, q)


def test_non_contiguous_and_integer_inputs() -> None:
    ur5 = kinchain.load("ur5")
    big = _random_q(ur5, (40,), seed=9).repeat(2, axis=1)
    q = big[:, ::2]  # a strided view
    assert not q.flags.c_contiguous
    np.testing.assert_allclose(ur5.fk(q), ur5.fk(np.ascontiguousarray(q)), atol=0)
    qi = np.arange(24).reshape(4, 6) - 12
    np.testing.assert_allclose(ur5.fk(qi), ur5.fk(qi.astype(float), backend="numpy"), atol=TOL)
    np.testing.assert_allclose(ur5.fk([1, 2, 3, 4, 5, 6]), ur5.fk(np.arange(1.0, 7.0)), atol=0)


def test_threaded_batches_equal_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    ur5 = kinchain.load("ur5")
    q = _random_q(ur5, (_fast.PARALLEL_MIN + 123,), seed=10)
    ref = ur5.fk(q, backend="numpy")
    monkeypatch.setenv("KINCHAIN_NUM_THREADS", "3")
    np.testing.assert_allclose(ur5.fk(q), ref, atol=TOL)
    Jt = ur5.jacobian(q, kind="body")
    monkeypatch.setenv("KINCHAIN_NUM_THREADS", "1")
    np.testing.assert_array_equal(ur5.fk(q), ur5.fk(q))
    np.testing.assert_array_equal(ur5.jacobian(q, kind="body"), Jt)  # threads change nothing


@pytest.mark.parametrize("shape", [(6,), (5, 6), (_fast.PARALLEL_MIN + 5, 6)])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_q_is_refused_with_its_index(shape: tuple[int, ...], bad: float) -> None:
    ur5 = kinchain.load("ur5")
    q = np.zeros(shape)
    idx = tuple(s - 1 for s in shape)
    q[idx] = bad
    for call in (ur5.fk, ur5.fk_all, ur5.jacobian):
        pattern = r"expected `q` to be finite.*at index " + re.escape(str(idx))
        with pytest.raises(KinchainError, match=pattern):
            call(q)
    with pytest.raises(KinchainError, match="finite"):
        ur5.fk(q.reshape(-1, 6)[-1].tolist())


def test_bad_shapes_give_the_reference_errors() -> None:
    ur5 = kinchain.load("ur5")
    bad = (np.zeros(5), np.zeros((3, 7)), 1.0, [[0.0] * 6, [0.0] * 5], "abc", np.zeros(6, complex))
    for q in bad:
        with pytest.raises(KinchainError) as fast_err:
            ur5.fk(q)
        with pytest.raises(KinchainError) as ref_err:
            ur5.fk(q, backend="numpy")
        assert str(fast_err.value) == str(ref_err.value)


# ---------------------------------------------------------------------- numerics
def test_large_angles_and_quadrant_boundaries() -> None:
    ur5 = kinchain.load("ur5")
    k = np.arange(-40, 41)
    q = np.stack([k * np.pi / 2, k * np.pi / 2 + 1e-9, -k * np.pi / 4, k * 1.0,
                  np.full(k.shape, 123456.789) * np.sign(k + 0.5), k * 2.5e4], axis=-1)
    _assert_all_routes(ur5, q, tol=1e-9)  # |θ| up to 1e6: the reference's own error is ~1e-10


def test_float32_accuracy() -> None:
    """float32 in, float32 out: the float64 result (of the float32 q) rounded once, so every
    entry is within half a float32 ulp (2^-24 relative) of the float64 pose."""
    for name in ("ur5", "panda", "rrprrr"):
        chain = kinchain.load(name)
        q32 = _random_q(chain, (300,), seed=11).astype(np.float32)
        exact = chain.fk(q32.astype(np.float64), backend="numpy")
        for got, ref in (
            (chain.fk(q32), exact),
            (chain.fk_all(q32), chain.fk_all(q32.astype(np.float64), backend="numpy")),
            (chain.jacobian(q32, kind="body"), chain.jacobian(q32.astype(np.float64), kind="body",
                                                          backend="numpy")),
        ):
            assert got.dtype == np.float32
            err = np.abs(got.astype(np.float64) - ref)
            assert np.all(err <= 2.0**-24 * np.abs(ref) + 1e-15)
        # the numpy float32 path computes in float32 and is much less accurate
        ref32 = chain.fk(q32, backend="numpy")
        assert ref32.dtype == np.float32
        np.testing.assert_allclose(chain.fk(q32), ref32, atol=1e-5)


# ---------------------------------------------------------------------- backend selection
def test_backend_argument_and_default(monkeypatch: pytest.MonkeyPatch) -> None:
    ur5 = kinchain.load("ur5")
    q = _random_q(ur5, (4,), seed=12)
    previous = _fast.get_backend()
    _fast.set_backend("auto")  # whatever KINCHAIN_BACKEND says in this run
    with pytest.raises(KinchainError, match="backend"):
        ur5.fk(q, backend="gpu")
    with pytest.raises(KinchainError, match="backend"):
        ur5.fk(q, method="body", backend="gpu")  # refused too, though the body form is numpy
    with pytest.raises(KinchainError, match="backend"):
        _fast.set_backend("gpu")

    def boom(*args: object) -> None:
        raise AssertionError("the compiled path was used")

    monkeypatch.setattr(_fast.Kernels, "run", boom)
    with pytest.raises(AssertionError):
        ur5.fk(q)
    ur5.fk(q, backend="numpy")
    ur5.fk(q, method="body")  # the body form is always the reference formula
    try:
        _fast.set_backend("numpy")
        assert _fast.get_backend() == "numpy"
        ur5.fk(q), ur5.fk(q[0]), ur5.fk_all(q), ur5.jacobian(q)
        with pytest.raises(AssertionError):
            ur5.fk(q, backend="fast")
    finally:
        _fast.set_backend(previous)


def test_env_variable_is_validated(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("KINCHAIN_BACKEND", "numba")
    with pytest.raises(KinchainError, match="KINCHAIN_BACKEND"):
        _fast._init_from_env()
    monkeypatch.setenv("KINCHAIN_BACKEND", "numpy")
    try:
        _fast._init_from_env()
        assert not _fast.ENABLED
    finally:
        _fast.set_backend("auto")
    monkeypatch.setenv("KINCHAIN_NUM_THREADS", "two")
    ur5 = kinchain.load("ur5")
    with pytest.raises(KinchainError, match="KINCHAIN_NUM_THREADS"):
        ur5.fk(np.zeros((_fast.PARALLEL_MIN, 6)))


def test_used_chains_stay_picklable() -> None:
    ur5 = kinchain.load("ur5")
    q = _random_q(ur5, (3,), seed=15)
    T = ur5.fk(q)
    clone = pickle.loads(pickle.dumps(ur5))
    np.testing.assert_array_equal(clone.fk(q), T)
    np.testing.assert_array_equal(clone.jacobian(q[0]), ur5.jacobian(q[0]))


#: Run in a fresh interpreter: the test process may hold JAX's or torch's threads (test_autodiff
#: imports them), and forking a process with foreign threads is what JAX warns about ("os.fork()
#: was called ... will likely lead to a deadlock"). The child checks kinchain's own pool only.
_FORK_SCRIPT = """
import multiprocessing, sys
import numpy as np
import kinchain
from kinchain.kinematics import _fast

def fk_sum(n):
    return float(kinchain.load("ur5").fk(np.full((n, 6), 0.25)).sum())

n = 2 * _fast.PARALLEL_MIN
expected = fk_sum(n)  # the parent's thread pool exists now
with multiprocessing.get_context("fork").Pool(1) as pool:
    got = pool.apply_async(fk_sum, (n,)).get(timeout=60)
assert "jax" not in sys.modules and "torch" not in sys.modules
print(repr(got), repr(expected))
"""


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_threaded_batches_work_in_a_forked_child() -> None:
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", _FORK_SCRIPT], capture_output=True, text=True,
                         timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    got, expected = run.stdout.split()
    assert got == expected and float(got) > 0
    assert "Warning" not in run.stderr, run.stderr


def test_batched_calls_allocate_only_their_output() -> None:
    import tracemalloc

    ur5 = kinchain.load("ur5")
    Q = _random_q(ur5, (50_000,), seed=16)
    for call, nbytes in ((ur5.fk, 50_000 * 128), (ur5.jacobian, 50_000 * 288),
                         (ur5.fk_all, 50_000 * 8 * 128)):
        call(Q)
        tracemalloc.start()
        try:
            out = call(Q)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert out.nbytes == nbytes
        assert peak < nbytes + 256 * 1024, (call.__name__, peak - nbytes)
    # a mimic chain's Jacobian (6, dof) is formed in the kernel, without a (6, n) temporary
    A = np.vstack([np.eye(5), [[0, 0, 0, 0, -1.0]]])
    mimic = ur5._replace(coupling=A, coupling_offset=np.zeros(6))
    Qm = _random_q(mimic, (50_000,), seed=17)
    mimic.jacobian(Qm)
    tracemalloc.start()
    try:
        J = mimic.jacobian(Qm, kind="body")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert J.shape == (50_000, 6, 5) and peak < J.nbytes + 256 * 1024


def test_kernels_are_cached_per_chain() -> None:
    ur5 = kinchain.load("ur5")
    assert _fast.kernels(ur5) is _fast.kernels(ur5)
    assert _fast.kernels(ur5) is not _fast.kernels(kinchain.load("ur5"))


# ---------------------------------------------------------------------- URDF chains
def _urdf_files() -> list[Path]:
    """The URDFs under tests/ and, when installed, every URDF of example-robot-data."""
    files = sorted(Path(__file__).parent.rglob("*.urdf"))
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        robots_dir = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
        files += sorted(robots_dir.rglob("*.urdf")) if robots_dir.is_dir() else []
    except importlib.metadata.PackageNotFoundError:
        pass
    return files


def _leaf_chains(path: Path) -> list[Chain]:
    import kinchain.urdf as ku

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            robot = ku.parse_urdf(path)
        except KinchainError:  # files that are broken on purpose (or in the package)
            return []
        out = []
        for _root, leaf, moving in robot.chains():
            if moving:
                with contextlib.suppress(KinchainError):
                    out.append(robot.chain(None, leaf))
        return out


# Only files with at least one serial chain of moving joints (some package files are stubs
# with no links, or broken on purpose); decided at collection so that no case is skipped.
_URDF_WITH_CHAINS = [p for p in _urdf_files() if _leaf_chains(p)]


def test_urdf_files_were_found() -> None:
    assert len(_URDF_WITH_CHAINS) >= 2  # the hand-written URDFs under tests/ at least


@pytest.mark.parametrize("path", _URDF_WITH_CHAINS, ids=lambda p: p.name)
def test_urdf_chains_match_reference(path: Path) -> None:
    chains = _leaf_chains(path)
    for i, chain in enumerate(chains):
        _assert_all_routes(chain, _random_q(chain, (9,), seed=13 + i))


def test_batched_calls_equal_the_loop_bit_for_bit() -> None:
    """Same rounding in every lane, block position, thread and single-configuration path."""
    for name in ("ur5", "panda", "rrprrr"):
        chain = kinchain.load(name)
        Q = _random_q(chain, (_fast.PARALLEL_MIN + 77,), seed=14)
        F, A = chain.fk(Q), chain.fk_all(Q)
        Js, Jb = chain.jacobian(Q), chain.jacobian(Q, kind="body")
        F32 = chain.fk(Q.astype(np.float32))
        for i in range(0, len(Q), 331):
            np.testing.assert_array_equal(F[i], chain.fk(Q[i]))
            np.testing.assert_array_equal(F[i], chain.fk(Q[i].tolist()))
            np.testing.assert_array_equal(F[i], chain.fk(Q[i : i + 1])[0])
            np.testing.assert_array_equal(A[i], chain.fk_all(Q[i]))
            np.testing.assert_array_equal(Js[i], chain.jacobian(Q[i]))
            np.testing.assert_array_equal(Jb[i], chain.jacobian(Q[i], kind="body"))
            np.testing.assert_array_equal(F32[i], chain.fk(Q[i].astype(np.float32)))


@pytest.mark.parametrize("name", robots.names())
def test_world_aligned_jacobian_kernel_equals_the_reference(name: str) -> None:
    """The world-aligned Jacobian of the compiled kernel (``MODE_JW``: the space columns moved
    to the frame's origin in the same pass) equals the numpy reference (the space Jacobian
    shifted by `derivatives.shift_to_world`) for every frame (those fixed to the base and those
    before the last joint included), batch shape, float dtype and a threaded batch."""
    chain = kinchain.load(name)
    rng = np.random.default_rng(3)
    kern = _fast.kernels(chain)
    for shape in ((chain.dof,), (1, chain.dof), (2, 3, chain.dof), (70, chain.dof)):
        q = rng.uniform(-2.0, 2.0, shape)
        for frame in {0, 1, len(chain.frame_names) // 2, len(chain.frame_names) - 1}:
            ref = chain.jacobian(q, frame=frame, kind="world", backend="numpy")
            got = kern.run(_fast.MODE_JW, frame, q)
            assert got is not None and got.shape == ref.shape
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
            np.testing.assert_allclose(chain.jacobian(q, frame=frame, kind="world"), ref, rtol=0, atol=1e-12)
        g32 = chain.jacobian(q.astype(np.float32), kind="world")
        assert g32.dtype == np.float32
        np.testing.assert_allclose(g32, chain.jacobian(q, kind="world"), rtol=0, atol=2e-5)
    big = rng.uniform(-2.0, 2.0, (_fast.PARALLEL_MIN + 77, chain.dof))
    J = chain.jacobian(big, kind="world")
    np.testing.assert_allclose(J, chain.jacobian(big, kind="world", backend="numpy"), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(J[5], chain.jacobian(big[5], kind="world"))  # every path rounds alike
    with pytest.raises(KinchainError, match="finite"):
        chain.jacobian(np.full(chain.dof, np.nan), kind="world")
