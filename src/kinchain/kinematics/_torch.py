"""Torch CPU tensors through the compiled kernels, with analytic backward passes (internal).

For float32/float64 CPU tensors in eager mode, `Chain.fk`, `fk_all` and `jacobian` run the
compiled kernels on the tensor's memory (no copy) inside a `torch.autograd.Function`, whose
backward is the analytic one: for a scalar loss L of poses ``T_f(q)``,
``∂T_f/∂θ_i = [J_s,i] T_f`` (i below the frame's joint count), so
``∂L/∂θ_i = J_s,iᵀ g_f`` with g_f the 6-vector of ``G_f T_fᵀ`` paired with the twist's hat
(``G_f = ∂L/∂T_f``), computed per configuration by ``_ckernels.posevjp`` on the Jacobian the
forward kept; for a loss of a Jacobian, the kinematic Hessian is contracted instead.
The backward is first order (a ``create_graph=True`` backward raises); `torch.compile`, `torch.func`
transforms, other devices and ``backend="numpy"`` take the array-API path of
`kinchain.kinematics.autodiff`, which autograd differentiates to any order.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from kinchain._validation import KinchainError
from kinchain.kinematics import _fast

if TYPE_CHECKING:
    from kinchain.kinematics.chain import Chain


_FLOATS = (torch.float32, torch.float64)
_compiling = torch.compiler.is_compiling
_transforms_active = getattr(torch._C._functorch, "are_transforms_active", lambda: False)


def usable(q: Any, backend: str | None) -> bool:
    """Whether `q` goes through the compiled kernels here: a float32/float64 strided CPU
    tensor, eager mode (not traced by `torch.compile`, no `torch.func` transform active)."""
    if backend == "numpy" or _fast._ck is None or (backend is None and not _fast.ENABLED):
        return False
    if q.dtype not in _FLOATS or q.device.type != "cpu" or q.layout != torch.strided:
        return False
    return not (_compiling() or _transforms_active())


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


_HAS_VJP = hasattr(_fast._ck, "posevjp")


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
    if mode == _fast.MODE_FK and _HAS_VJP:
        dt = Js.dtype  # float64 or float32 (q's), like T: the kernels' own fresh outputs
        out = np.empty(Js.shape[:-2] + Js.shape[-1:], dtype=dt)
        _fast._ck.posevjp(Js, np.ascontiguousarray(T, dtype=dt), np.ascontiguousarray(G, dtype=dt), out)
        gth = out
    elif mode == _fast.MODE_FK:
        gth = np.sum(_g6(G, T)[..., :, None] * Js, axis=-2)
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
        ctx.chain, ctx.mode, ctx.out, ctx.dtype = chain, mode, out, qn.dtype
        ctx.Js = _pose_jacobian(chain, qn, mode, j)  # one more kernel call, ~the cost of the FK
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx: Any, G: torch.Tensor) -> tuple[Any, ...]:
        _first_order()
        g = _pose_vjp(ctx.chain, ctx.Js, ctx.out, G.detach().numpy(), ctx.mode)
        if g.dtype != ctx.dtype or not g.flags.c_contiguous:
            g = np.ascontiguousarray(g, dtype=ctx.dtype)
        return torch.from_numpy(g), None, None, None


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
        qn, Gn = ctx.qn, G.detach().numpy()
        batch = qn.shape[:-1]
        qf, Gf = qn.reshape(-1, qn.shape[-1]), Gn.reshape(-1, *Gn.shape[-2:])
        out = np.empty_like(qf)
        step = 8192  # bounds the (rows, 6, dof, dof) Hessian in memory
        for lo in range(0, qf.shape[0], step):
            H = ctx.chain.hessian(qf[lo:lo + step], frame=ctx.j, kind=ctx.kind)
            out[lo:lo + step] = np.einsum("...ai,...aij->...j", Gf[lo:lo + step], H)
        return torch.from_numpy(out.reshape(*batch, -1)), None, None, None


def pose(chain: Chain, q: torch.Tensor, mode: int, j: int) -> torch.Tensor:
    """`Chain.fk` (mode FK, frame j) or `fk_all` (mode ALL) of a CPU tensor."""
    if q.requires_grad and torch.is_grad_enabled():
        return _Pose.apply(q, chain, mode, j)
    return torch.from_numpy(_fast.kernels(chain).run(mode, j, q.detach().numpy()))


def jacobian(chain: Chain, q: torch.Tensor, j: int, kind: str) -> torch.Tensor:
    """`Chain.jacobian` of a CPU tensor."""
    if q.requires_grad and torch.is_grad_enabled():
        return _Jac.apply(q, chain, j, kind)
    return torch.from_numpy(np.ascontiguousarray(chain._jacobian_np(q.detach().numpy(), j, kind, None)))
