"""Torch CPU tensors through the compiled kernels, with analytic backward passes (internal).

For float32/float64 CPU tensors in eager mode, `Chain.fk`, `fk_all` and `jacobian` run the
compiled kernels on the tensor's memory (no copy) inside a `torch.autograd.Function`, whose
backward is the analytic one: for a scalar loss L of poses ``T_f(q)``,
``∂T_f/∂θ_i = [J_s,i] T_f`` (i below the frame's joint count), so
``∂L/∂θ_i = J_s,iᵀ g_f`` with g_f the 6-vector of ``G_f T_fᵀ`` paired with the twist's hat
(``G_f = ∂L/∂T_f``); for a loss of a Jacobian, the kinematic Hessian is contracted instead.

Two routes for the FK of one frame with a gradient:

- up to `_ONE_ROWS` configurations (`_PoseOne`, the latency case): one scalar pass of
  ``_ckernels.fkgrad`` gives the poses and a private record (R and the world-aligned Jacobian
  ``[ω_i; ∂p/∂q_i]`` of each configuration, for which ``Ṙ = [ω_i] R``); the backward,
  ``fkgrad_vjp``, contracts it. Two kernel calls in all, reading the tensors through
  ``data_ptr``. At batch 1 the cost is then mostly torch's (callgrind, UR5, one FK + backward
  of ``(T * W).sum()``: 262k instructions, of which the loss and its backward on a fixed pose
  take 180k and one `autograd.Function` node that does nothing 57k), so that path is kept
  short: the checks of `call` in one run, the record carrying q's shape and dtype, the
  attributes that torch looks up on the class at every call defined on it, and the engine
  calling `backward` directly (`_direct_backward`);
- more (`_Pose`): the vectorised, threaded FK and space-Jacobian kernels, and
  ``_ckernels.posevjp`` in the backward.

Where the optional torch extension is built (`kinchain.kinematics.torch_extension`), `_NODE`
serves the first route instead: the same two C passes (through the kernels' C API) in a C++
autograd node, which checks q itself and returns None for what it does not take; torch's cost
of a Python-defined node (~15-20 µs of the ~55 of an FK + backward at batch 1) is then gone.

The backward is first order (a ``create_graph=True`` backward raises); `torch.compile`, `torch.func`
transforms, other devices and ``backend="numpy"`` take the array-API path of
`kinchain.kinematics.autodiff`, which autograd differentiates to any order.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from kinchain._validation import KinchainError, not_finite
from kinchain.kinematics import _fast, torch_extension

if TYPE_CHECKING:
    from kinchain.kinematics.chain import Chain


_compiling = torch.compiler.is_compiling


def _transforms_check() -> Any:
    """A function: is a torch.func transform (grad, vmap, jacrev, ...) active? Inside one, the
    autograd.Functions here do not serve (torch refuses them), the array-API code does. torch
    2.13 has no ``are_transforms_active``: its functorch level is the test there (None outside
    every transform; forward-mode dual levels are not transforms)."""
    f = torch._C._functorch
    active = getattr(f, "are_transforms_active", None)
    if active is not None:
        return active
    level = getattr(f, "maybe_current_level", None)
    if level is not None:
        return lambda: level() is not None
    raise ImportError(f"kinchain: torch {torch.__version__} has no way to tell an active torch.func transform")


_transforms_active = _transforms_check()


def _g6(G: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The 6-vector g with ``<G, [V] T> = g · V`` for every twist V (see module doc)."""
    # rows/columns 0-2 of G Tᵀ, elementwise: numpy's batched matmul of 4x4s is slow
    A = np.sum(G[..., :3, None, :] * T[..., None, :3, :], axis=-1)
    g = np.empty((*A.shape[:-2], 6), dtype=A.dtype)
    g[..., 0] = A[..., 2, 1] - A[..., 1, 2]
    g[..., 1] = A[..., 0, 2] - A[..., 2, 0]
    g[..., 2] = A[..., 1, 0] - A[..., 0, 1]
    g[..., 3:] = G[..., :3, 3]  # (G Tᵀ)_{a3} = G_{a3}: T's last row is [0 0 0 1]
    return g


_ck: Any = _fast._ck
_ONE_ROWS = 128  # up to ~here one scalar pass (fkgrad) beats the vectorised FK and Jacobian calls


def _numpy(G: torch.Tensor) -> np.ndarray:
    """The values of the incoming gradient G as an array on its memory where it can be."""
    G = G.detach()
    return (G.resolve_neg() if G.is_neg() else G).numpy()


def _first_order() -> None:
    """Refuse ``create_graph=True`` (autograd enables grad mode in a backward only then): the
    analytic backward is not itself differentiable, and a gradient without a graph would be
    taken for a constant by a second differentiation."""
    if torch.is_grad_enabled():
        raise KinchainError(
            "second derivatives (create_graph=True) through kinchain's compiled CPU path are not "
            "available; pass backend='numpy' to fk / fk_all / jacobian for the array-API path, "
            "which autograd differentiates to any order"
        )


def _pose_jacobian(chain: Chain, q: np.ndarray, mode: int, j: int) -> np.ndarray:
    """The space Jacobian in θ that the backward of `_Pose` contracts (..., 6, n)."""
    m = chain.frame_joints[j] if mode == _fast.MODE_FK else None
    if chain.coupling is None:  # q is θ, already checked by the FK kernel: straight to the kernel
        J = _fast.kernels(chain).run(_fast.MODE_JS, 0, q)
        if J is not None:
            if m is not None and m < chain.n_joints:
                J[..., m:] = 0.0
            return J
    return chain._space_jacobian_theta(q, None, m)[0]


def _pose_vjp(chain: Chain, Js: np.ndarray, T: np.ndarray, G: np.ndarray, mode: int) -> np.ndarray:
    if mode == _fast.MODE_FK:
        dt = Js.dtype  # float64 or float32 (q's), like T: the kernels' own fresh outputs
        gth = np.empty(Js.shape[:-2] + Js.shape[-1:], dtype=dt)
        _ck.posevjp(Js, np.ascontiguousarray(T, dtype=dt), np.ascontiguousarray(G, dtype=dt), gth)
    else:
        g = _g6(G, T)
        n = chain.n_joints
        W = (np.asarray(chain.frame_joints)[:, None] > np.arange(n)[None, :]).astype(Js.dtype)
        k = W.shape[0]
        gsum = (np.swapaxes(g, -1, -2).reshape(-1, k) @ W).reshape(*g.shape[:-2], 6, n)  # Σ over frames
        gth = np.sum(Js * gsum, axis=-2)
    if chain.coupling is not None:
        gth = gth @ chain.coupling.astype(gth.dtype)
    return gth


class _Pose(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, q: torch.Tensor, chain: Chain, mode: int, j: int) -> torch.Tensor:
        qn = q.detach().numpy()
        out = _fast.kernels(chain).run(mode, j, qn)
        ctx.chain, ctx.mode, ctx.dtype = chain, mode, qn.dtype
        ctx.Js = _pose_jacobian(chain, qn, mode, j)  # one more kernel call, ~the cost of the FK
        T = torch.from_numpy(out)
        ctx.save_for_backward(T)  # the backward needs T: an in-place change of it must raise
        return T

    @staticmethod
    def backward(ctx: Any, G: torch.Tensor) -> tuple[Any, ...]:
        _first_order()
        (T,) = ctx.saved_tensors
        g = _pose_vjp(ctx.chain, ctx.Js, T.numpy(), _numpy(G), ctx.mode)
        if g.dtype != ctx.dtype or not g.flags.c_contiguous:
            g = np.ascontiguousarray(g, dtype=ctx.dtype)
        return torch.from_numpy(g), None, None, None


class _PoseOne(torch.autograd.Function):
    """`_Pose` for FK of a few configurations (the latency case): one pass of the compiled
    ``fkgrad`` gives the poses and a private record (R and the world-aligned Jacobian of each
    configuration, with q's shape and dtype) that the backward, ``fkgrad_vjp``, contracts: two
    kernel calls in all, on the tensors' memory (``data_ptr``; `forward` gets q contiguous,
    float64/float32, CPU, and ``a = (chain capsule, frame, q.shape, q is float32)``)."""

    # torch looks these up on the class at every call (by a fresh name string, which misses
    # the type cache): found here, not four classes up the MRO. Their documented defaults.
    setup_context = torch.autograd.function._SingleLevelFunction.__dict__["setup_context"]
    clear_saved_tensors_on_access = False
    boxed_grads_call = False

    @staticmethod
    def forward(ctx: Any, q: torch.Tensor, a: tuple[Any, int, Any, bool]) -> torch.Tensor:
        cap, j, shape, f32 = a
        res = _ck.fkgrad(cap, j, q.data_ptr(), shape, f32)
        if type(res) is int:
            raise not_finite("q", q.detach().numpy(), res)
        ctx.rec = res[1]  # (S, f32, shape): all that the backward needs
        return torch.from_numpy(res[0])

    @staticmethod
    def backward(ctx: Any, G: torch.Tensor) -> tuple[Any, ...]:
        if _grad_enabled():
            _first_order()
        if not (G.is_contiguous() and G.layout is _STRIDED and not G.is_neg() and G.is_cpu
                and G.dtype is (_F32 if ctx.rec[1] else _F64)):
            G = G.detach().resolve_neg().to(device="cpu", dtype=_F32 if ctx.rec[1] else _F64)
            G = G.to_dense().contiguous() if G.layout is not _STRIDED else G.contiguous()
        return torch.from_numpy(_ck.fkgrad_vjp(ctx.rec, G.data_ptr())), None  # G alive across the call


def _direct_backward(cls: Any) -> None:
    """Let the engine call ``cls.backward`` itself: `BackwardCFunction.apply`, which it calls
    otherwise, only looks the method up again (two class look-ups, a ``getattr``, a frame:
    ~1 µs a call). Left alone where torch's internals differ from those assumed here."""
    bw = getattr(cls, "_backward_cls", None)
    base = getattr(torch.autograd.function, "BackwardCFunction", None)
    if bw is not None and base is not None and "apply" not in bw.__dict__ and bw.apply is base.apply:
        bw.apply = cls.backward  # a plain function: bound to the ctx, called (ctx, *grads)


_direct_backward(_PoseOne)

# the C-level apply: `Function.apply` adds only what `call` has already settled here (no
# torch.func transform active, no setup_context); a wrapper left by a finished transform
# goes the public way, which unwraps it
_c_apply = getattr(getattr(torch._C, "_FunctionBase", None), "__dict__", {}).get("apply")
# (the public `_PoseOne.apply` where a torch release has no such C-level method)
_apply_one = _PoseOne.apply if _c_apply is None else _c_apply.__get__(None, _PoseOne)
_is_wrapped = getattr(torch._C._functorch, "is_functorch_wrapped_tensor", lambda t: False)
_grad_enabled = torch.is_grad_enabled
_STRIDED = torch.strided
_F64, _F32 = torch.float64, torch.float32

# the native node of the optional torch extension (`torch_extension`), when built for this
# torch: the latency case as one C++ autograd node (~12 µs less per FK + backward than
# `_PoseOne`, the same numbers); None without it
_NODE: Any = torch_extension._load() if _ck is not None else None


def _setup(chain: Chain) -> tuple[Any, int, int]:
    """(kernels, dof, a bound on the elements of q that `_PoseOne` takes: q.numel() < it) of
    `chain`, cached on it; (None, 0, 0) for a chain without joints (the array-API path) or
    without the compiled kernels."""
    kern = _fast.kernels(chain) if _ck is not None else None
    if kern is None or kern.dof == 0:
        info: tuple[Any, int, int] = (None, 0, 0)
    else:
        one = _ONE_ROWS * kern.dof + 1 if kern.n <= 64 and kern.dof <= 64 else 0
        info = (kern, kern.dof, one)
    chain._cache["torch"] = info
    return info


def call(chain: Chain, op: str, q: torch.Tensor, j: int, kind: str, backend: str | None) -> Any:
    """`Chain.fk` ("fk", frame index j), `fk_all` or `jacobian` of the torch tensor q through
    the compiled kernels, or None where the array-API path serves it: q not a float32/float64
    strided CPU tensor, `backend` 'numpy', the kernels not built or disabled, or not eager
    mode (traced by `torch.compile`, a `torch.func` transform active). The latency of one
    configuration (FK + backward ~ torch's own cost of the loss) is the point of its shape."""
    # the latency case first, in as few steps as its checks allow: FK with a gradient of a
    # few configurations of a contiguous float CPU tensor, default backend, eager mode (under
    # torch.compile first: dynamo cannot trace the bool of is_neg, a graph break)
    if op == "fk" and backend is None and q.requires_grad and _grad_enabled() and _fast.ENABLED and not _compiling():
        kern, dof, one = chain._cache.get("torch") or _setup(chain)
        if one and not _transforms_active():
            if _NODE is not None:  # the native node checks the rest of q itself
                T = _NODE.fk(kern.cap, j, q, one)
                if T is not None:
                    if type(T) is int:
                        raise not_finite("q", q.detach().numpy(), T)
                    return T
            dt = q.dtype
            if ((dt is _F64 or dt is _F32) and q.is_cpu and q.layout is _STRIDED and q.is_contiguous()
                    and not q.is_neg()):
                shape = q.shape
                if q.numel() < one and shape and shape[-1] == dof:
                    a = (kern.cap, j, shape, dt is _F32)
                    return _PoseOne.apply(q, a) if _is_wrapped(q) else _apply_one(q, a)
    dt = q.dtype
    if (dt is not _F64 and dt is not _F32) or not q.is_cpu or q.layout is not _STRIDED:
        return None
    if backend == "numpy" or (backend is None and not _fast.ENABLED) or _ck is None:
        return None
    if _compiling() or _transforms_active():
        return None
    kern, dof, one = chain._cache.get("torch") or _setup(chain)
    if kern is None:
        return None
    shape = q.shape
    if not shape or shape[-1] != dof:
        raise KinchainError(f"expected `q` with shape (..., {dof}), got {tuple(shape)}")
    if q.is_neg():  # torch's lazy negation: the memory holds -q
        q = q.resolve_neg()  # differentiable, like the copy below
    if q.requires_grad and torch.is_grad_enabled():
        if op == "fk" and q.numel() < one:
            if not q.is_contiguous():
                q = q.contiguous()
            a = (kern.cap, j, q.shape, dt is _F32)
            return _PoseOne.apply(q, a) if _is_wrapped(q) else _apply_one(q, a)
        if op == "jacobian":
            return _Jac.apply(q, chain, j, kind)
        return _Pose.apply(q, chain, _fast.MODE_FK if op == "fk" else _fast.MODE_ALL, j)
    if op == "jacobian":
        return torch.from_numpy(np.ascontiguousarray(chain._jacobian_np(q.detach().numpy(), j, kind, None)))
    return torch.from_numpy(kern.run(_fast.MODE_FK if op == "fk" else _fast.MODE_ALL, j, q.detach().numpy()))


class _Jac(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, q: torch.Tensor, chain: Chain, j: int, kind: str) -> torch.Tensor:
        qn = q.detach().numpy()
        out = chain._jacobian_np(qn, j, kind, None)
        ctx.chain, ctx.j, ctx.kind, ctx.qn = chain, j, kind, qn
        return torch.from_numpy(np.ascontiguousarray(out))

    @staticmethod
    def backward(ctx: Any, G: torch.Tensor) -> tuple[Any, ...]:
        _first_order()
        qn, Gn = ctx.qn, _numpy(G)
        batch = qn.shape[:-1]
        qf, Gf = qn.reshape(-1, qn.shape[-1]), Gn.reshape(-1, *Gn.shape[-2:])
        out = np.empty_like(qf)
        step = 8192  # bounds the (rows, 6, dof, dof) Hessian in memory
        for lo in range(0, qf.shape[0], step):
            H = ctx.chain.hessian(qf[lo:lo + step], frame=ctx.j, kind=ctx.kind)
            out[lo:lo + step] = np.einsum("...ai,...aij->...j", Gf[lo:lo + step], H)
        return torch.from_numpy(out.reshape(*batch, -1)), None, None, None
