"""Compiled fast path for `Chain.fk`, `Chain.fk_all` and `Chain.jacobian` (internal).

The kernels live in the C extension `kinchain.kinematics._ckernels`, built by ``pip install``
when a C compiler is present (the build is optional). Without it, or with the environment
variable ``KINCHAIN_BACKEND=numpy`` (or `set_backend("numpy")`), every call takes the pure
numpy reference path of `kinchain.kinematics.poe`; the test suite checks that both agree to
1e-12 on every built-in robot and on random chains.

How the chain is factored for the kernels. Each joint screw ``S_i`` is written as
``S_i = Ad(G_i) ξ_i`` with ``G_i`` a frame whose z axis is the joint axis (origin on it, for a
revolute joint) and ``ξ_i`` the unit z screw (with its pitch ``h_i = ω·v``), so that
``e^{[S_i]θ} = G_i Z_i(θ) G_i⁻¹`` with ``Z_i(θ)`` a rotation by θ about z and a translation
``h_i θ`` (or θ, prismatic) along z. The product of exponentials times a home pose ``H_f``
becomes ``X_1 Z_1 X_2 Z_2 ⋯ X_m Z_m D_f`` with constant ``X_i = G_{i-1}⁻¹ G_i`` and
``D_f = G_m⁻¹ H_f``: one sin/cos pair and one rigid-transform product per joint, carried as
(R, p). The kernels work on blocks of 64 configurations in structure-of-arrays scratch (a
few tens of KiB), allocate nothing but the output, check q for non-finite entries as they
read it, and split batches of at least `PARALLEL_MIN` configurations over threads
(``KINCHAIN_NUM_THREADS``, default: the usable cores). Internally everything is float64; a
float32 q gives float32 results, the float64 results rounded once.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, not_finite
from kinchain.lie.se3 import _inv, _screw_line, cross3

if TYPE_CHECKING:
    from concurrent.futures import ThreadPoolExecutor

    from kinchain.kinematics.chain import Chain

try:
    from kinchain.kinematics import _ckernels as _ck  # type: ignore[attr-defined]
except ImportError:  # no compiler at install time: the numpy path serves every call
    _ck = None

__all__ = ["BACKENDS", "PARALLEL_MIN", "available", "get_backend", "set_backend"]

BACKENDS = ("auto", "fast", "numpy")
#: Batches at least this large are split over threads.
PARALLEL_MIN = 8192
#: The smallest piece of a batch that one thread takes at a time.
PIECE_MIN = 2048

#: Kernel modes: poses of one frame, of every frame, the space, body (end-effector) and
#: world-aligned (any frame: ``[ω; ṗ]`` at its origin) Jacobians.
MODE_FK, MODE_ALL, MODE_JS, MODE_JB, MODE_JW = 0, 1, 2, 3, 4

_backend = "auto"
#: True when Chain methods called without `backend=` take the compiled path.
ENABLED = False


def available() -> bool:
    """Whether the compiled kernels were built and import."""
    return _ck is not None


def get_backend() -> str:
    """The default backend of `Chain.fk`, `fk_all` and `jacobian`: 'auto', 'fast' or 'numpy'."""
    return _backend


def set_backend(name: str) -> None:
    """Set the default backend: 'auto' (compiled when available), 'fast' (compiled, or an
    error when it is not built) or 'numpy' (the reference path). The environment variable
    ``KINCHAIN_BACKEND`` sets the initial value."""
    global _backend, ENABLED
    if name not in BACKENDS:
        raise KinchainError(f"expected a backend in {BACKENDS}, got {name!r}")
    if name == "fast" and _ck is None:
        raise KinchainError(
            "the compiled kernels of kinchain are not built; reinstall with a C compiler "
            "present (pip install --force-reinstall --no-deps kinchain), or use backend 'numpy'"
        )
    _backend = name
    ENABLED = name != "numpy" and _ck is not None


def _init_from_env() -> None:
    name = os.environ.get("KINCHAIN_BACKEND", "auto").strip().lower() or "auto"
    if name not in BACKENDS:
        raise KinchainError(f"expected KINCHAIN_BACKEND to be one of {BACKENDS}, got {name!r}")
    set_backend(name)


_init_from_env()


def check_backend(backend: str | None) -> None:
    """Refuse a `backend` argument that is not None or one of `BACKENDS`."""
    if backend is not None and backend not in BACKENDS:
        raise KinchainError(f"expected `backend` in {BACKENDS}, got {backend!r}")


def compiled(chain: Chain, backend: str | None, mode: int, frame: int, q: Any) -> FloatArray | None:
    """Kernel `mode` (a ``MODE_*``) of `chain` for frame index `frame` on q (..., dof), or
    None where the numpy path serves the call: `backend` 'numpy' (or None with the default
    'numpy'), kernels not built ('auto'), or q needing the reference path's checks (bad
    shape or type). 'fast' without the kernels raises."""
    if backend is None:
        if not ENABLED:
            return None
        kern = chain._cache.get("fast") or kernels(chain)
    else:
        check_backend(backend)
        if backend == "numpy":
            return None
        if _ck is None:
            if backend == "fast":
                set_backend("fast")  # raises the explanatory error
            return None
        kern = kernels(chain)
    if isinstance(q, np.ndarray) and not (q.flags.aligned and q.flags.c_contiguous):
        q = np.require(q, requirements=["C", "A"])  # e.g. a view into a packed buffer
    out = _ck.one(kern.cap, mode, frame, q)  # one configuration: the hot case
    return out if out is not None else kern.run(mode, frame, q)


# ---------------------------------------------------------------------- chain factoring
def _axis_frame(z: FloatArray, origin: FloatArray) -> FloatArray:
    """A frame with unit z axis `z` and the given origin (x, y completed deterministically)."""
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = a - np.dot(a, z) * z
    x /= np.linalg.norm(x)
    y = cross3(z, x)
    G = np.eye(4)
    G[:3, 0], G[:3, 1], G[:3, 2], G[:3, 3] = x, y, z, origin
    return G


def _flat12(T: FloatArray) -> FloatArray:
    return np.concatenate([T[:3, :3].reshape(9), T[:3, 3]])


def factor(chain: Chain) -> FloatArray:
    """The parameter vector of the kernels (layout documented in _ckernels.c: `prepare`)."""
    n, k = chain.n_joints, len(chain.frame_names)
    G = []
    rot = np.zeros(n)
    tr = np.zeros(n)
    for i, (s, t) in enumerate(zip(chain.screws, chain.joint_types, strict=True)):
        if t == "revolute":
            z, p, h = _screw_line(s)
            G.append(_axis_frame(z, p))
            rot[i], tr[i] = 1.0, h
        else:
            G.append(_axis_frame(s[3:] / np.linalg.norm(s[3:]), np.zeros(3)))
            rot[i], tr[i] = 0.0, 1.0
    X = [G[0] if i == 0 else _inv(G[i - 1]) @ G[i] for i in range(n)]
    D = []
    for f in range(k):
        m = chain.frame_joints[f]
        H = chain.frame_homes[f]
        D.append(H if m == 0 else _inv(G[m - 1]) @ H)
    coupled = chain.coupling is not None
    parts = [
        np.array([n, chain.dof, k, 1.0 if coupled else 0.0]),
        np.array([_flat12(x) for x in X]).reshape(-1),
        rot,
        tr,
        np.array([_flat12(d) for d in D]).reshape(-1),
        np.array(chain.frame_joints, dtype=float),
    ]
    if coupled:
        parts += [np.asarray(chain.coupling).reshape(-1), np.asarray(chain.coupling_offset)]
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)


def kernels(chain: Chain) -> Kernels:
    """The compiled kernels of `chain` (built once, cached on the chain)."""
    kern = chain._cache.get("fast")
    if kern is None:
        kern = Kernels(chain)
        chain._cache["fast"] = kern
    return kern


# ---------------------------------------------------------------------- threads
_pool: ThreadPoolExecutor | None = None


def _forget_pool() -> None:
    """In a forked child the parent's worker threads do not exist: start a new pool there."""
    global _pool
    _pool = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def _num_threads() -> int:
    env = os.environ.get("KINCHAIN_NUM_THREADS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise KinchainError(
                f"expected KINCHAIN_NUM_THREADS to be an integer, got {env!r}"
            ) from None
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _dispatch(cap: Any, mode: int, frame: int, q: FloatArray, out: FloatArray, rows: int) -> int:
    global _pool
    nt = _num_threads() if rows >= PARALLEL_MIN else 1
    if nt <= 1:
        return int(_ck.run(cap, mode, frame, q, out, 0, rows))
    if _pool is None or _pool._max_workers < nt - 1:
        from concurrent.futures import ThreadPoolExecutor  # lazily: ~5 ms of import time

        _pool = ThreadPoolExecutor(max_workers=nt - 1, thread_name_prefix="kinchain")
    # pieces of whole kernel blocks, several per thread, taken from a shared iterator: a
    # thread that the OS holds back (a shared machine) leaves its share to the others
    step = max(PIECE_MIN, -(-rows // (4 * nt)))
    step = -(-step // 64) * 64
    pieces = iter([(lo, min(lo + step, rows)) for lo in range(0, rows, step)])

    def work() -> int:
        first = -1
        for lo, hi in pieces:  # next() on a list iterator is atomic under the GIL
            r = int(_ck.run(cap, mode, frame, q, out, lo, hi))
            if r >= 0 and (first < 0 or r < first):
                first = r
        return first

    futs = [_pool.submit(work) for _ in range(nt - 1)]
    res = [work()]
    res += [f.result() for f in futs]
    bad = [r for r in res if r >= 0]
    return min(bad) if bad else -1


# ---------------------------------------------------------------------- kernels of a chain
class Kernels:
    """Compiled FK / Jacobian kernels bound to one chain."""

    __slots__ = ("cap", "dof", "k", "n", "params")

    def __init__(self, chain: Chain | None = None, params: FloatArray | None = None) -> None:
        self.params = factor(chain) if chain is not None else np.asarray(params, dtype=np.float64)
        self.cap = _ck.prepare(self.params)
        n, dof, k = (int(v) for v in self.params[:3])
        self.dof, self.n, self.k = dof, n, k

    def __reduce__(self) -> tuple[Any, ...]:
        # a Chain that has been used is still picklable (multiprocessing): rebuild the capsule
        return (Kernels, (None, self.params))

    def run(self, mode: int, frame: int, q: Any) -> FloatArray | None:
        """Batched kernel; None when q needs the reference path's checks (bad shape/type)."""
        if type(q) is not np.ndarray:
            if type(q).__module__.startswith(("torch", "jax")):
                return None  # tensors: the caller's autodiff path
            try:
                q = np.asarray(q)
            except (TypeError, ValueError):
                return None
        if q.dtype != np.float64 and q.dtype != np.float32:
            if q.dtype.kind not in "biu":
                return None
            q = q.astype(np.float64)
        if q.ndim == 0 or q.shape[-1] != self.dof or self.dof == 0:
            return None
        if not (q.flags.c_contiguous and q.flags.aligned):
            q = np.require(q, requirements=["C", "A"])  # e.g. a tensor's unaligned memory
        batch = q.shape[:-1]
        if mode == MODE_FK:
            tail: tuple[int, ...] = (4, 4)
        elif mode == MODE_ALL:
            tail = (self.k, 4, 4)
        else:
            tail = (6, self.dof)  # J_q = J_θ @ coupling, formed in the kernel
        out = np.empty((*batch, *tail), dtype=q.dtype)
        rows = q.size // self.dof
        if rows:
            bad = _dispatch(self.cap, mode, frame, q.reshape(-1), out.reshape(-1), rows)
            if bad >= 0:
                raise not_finite("q", q, bad)
        return out
