"""Forward kinematics and Jacobians on torch tensors and JAX arrays, differentiable (array API).

One implementation, written against the Python array API standard through
`array_api_compat` (``pip install 'kinchain[torch]'`` or ``'kinchain[jax]'``): the same code
runs on numpy, torch (CPU or CUDA) and JAX (under `jax.jit`, `jax.vmap`, `jax.grad`), and
returns arrays of the kind, dtype and device of `q`. Only the joints are looped over in
Python, never the batch, so the functions trace into `jax.jit` and `torch.compile` graphs.

`kinchain.Chain.fk`, `fk_all`, `jacobian` and the functional forms `kinchain.fk_space`,
`fk_body`, `jacobian_space`, `jacobian_body`, `fk_dh` send tensors here; numpy input keeps
its numpy/compiled path. Gradients flow through `q` and through the geometric parameters
when they are tensors too: pass ``S``/``M`` tensors to the functional forms, or the tensors
of `parameters` (``chain.parameters(like=q)``) to `fk`, `fk_all`, `jacobian` of this module.

Conventions as in `kinchain.kinematics.poe`: screws ``[ω; v]`` rows (n, 6) in the space
frame, ``M = T_sb(0)``, q (..., n), Jacobians (..., 6, n) with rows ``[ω; v]``, Modern
Robotics eqs. 4.14, 4.16, 5.11, 5.18. Units m and rad. Inputs are checked for shape, not for
finiteness (a check would force a device sync and cannot run under `jit`): NaN propagates.

Small angles. The exponential uses the ratios ``A = sin θ/θ``, ``B = (1 - cos θ)/θ²``,
``C = (θ - sin θ)/θ³`` of ``θ² = |ω θ|²``, replaced below `SMALL_ANGLE` by their Taylor
series in θ². Both branches of a ``where`` are differentiated, so the untaken one must stay
finite too: the ratios are evaluated at ``θ² = 1`` wherever the series is taken (the
"double where", JAX FAQ "Gradients contain NaN where using where"), and the series is in θ²
so that no square root of 0 is ever differentiated. Gradients at θ = 0 are finite and exact.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from kinchain._optional import require
from kinchain._validation import KinchainError
from kinchain.kinematics import _fast
from kinchain.lie.so3 import SMALL_ANGLE

if TYPE_CHECKING:
    from kinchain.kinematics.chain import Chain
    from kinchain.kinematics.dh import DHRobot

__all__ = [
    "ChainParameters",
    "DHParameters",
    "dh_link_transforms",
    "dh_parameters",
    "fk",
    "fk_all",
    "fk_all_dh",
    "fk_body",
    "fk_dh",
    "fk_space",
    "hessian",
    "is_tensor",
    "jacobian",
    "jacobian_body",
    "jacobian_dot",
    "jacobian_space",
    "parameters",
]

_FOREIGN = ("torch", "jax", "jaxlib")


# No memo here (of a type's library, a namespace, the `_torch` module): what `torch.compile`
# reads while it traces becomes a guard of the compiled graph, so a memo that was empty at the
# first trace, or that grew after it (a new type, a new library), made every compiled function
# of kinchain compile a second time, at its second call. A type's library is a pure function of
# the type (its module's name), which a trace folds without a guard, and as fast as a dict look-up
# (~0.1 µs); the namespaces and `_torch` are import statements, which a trace runs (~0.2-0.4 µs).
def _library(t: type) -> str:
    """The library of type `t`: "torch", "jax", "jaxlib" or "" (by its module's name, or that of
    a base class: a subclass of torch.Tensor defined anywhere is a torch tensor)."""
    m = t.__module__
    if m == "torch":  # torch.Tensor: the common case first
        return m
    lib = m.partition(".")[0]
    if lib in _FOREIGN:
        return lib
    for base in t.__mro__[1:-1]:  # a user's subclass of torch.Tensor (object, last, is no tensor)
        lib = base.__module__.partition(".")[0]
        if lib in _FOREIGN:
            return lib
    return ""


def is_tensor(*xs: Any) -> bool:
    """True when any argument is a torch tensor or a JAX array (or tracer): the arrays served
    here. Cheap (the type's module's name; nothing is imported)."""
    for x in xs:
        if _library(type(x)):
            return True
    return False


def _compat() -> Any:
    return require("array_api_compat", "torch", "kinematics on torch tensors or JAX arrays")


def _lib_namespace(lib: str) -> Any:
    # import statements, which torch.compile traces (it runs them), where the first call of a
    # process is inside a compiled function; `require`'s call of builtins.__import__ it cannot
    # trace (a graph break), so that is only for the message when one is missing
    xp: Any
    try:
        import array_api_compat  # noqa: F401

        if lib == "torch":
            from array_api_compat import torch as xp
        elif lib == "jax":
            import jax.numpy as xp
        else:
            from array_api_compat import numpy as xp
    except ImportError:
        _compat()  # array_api_compat missing: the error that names the extra
        raise
    return xp


def namespace(*xs: Any) -> Any:
    """The array-API namespace of the tensor arguments (numpy ones are converted to it):
    `array_api_compat.torch` for torch, `jax.numpy` (array-API compliant) for JAX. Picked by
    module name, not by `array_api_compat.array_namespace`, whose cached type lookup breaks
    `torch.compile` graphs."""
    libs = {_library(type(x)) for x in xs} - {""}
    if libs == {"torch"}:
        return _lib_namespace("torch")
    if libs and libs <= {"jax", "jaxlib"}:
        return _lib_namespace("jax")
    if not libs:
        return _lib_namespace("numpy")
    raise KinchainError(f"expected arrays of one library, got a mix of {sorted(libs)}")


def _ref(*xs: Any) -> Any:
    """The first tensor argument: the one whose dtype and device the others follow."""
    for x in xs:
        if is_tensor(x):
            return x
    raise KinchainError("expected a torch tensor or JAX array")  # internal use only


def _as(xp: Any, x: Any, ref: Any) -> Any:
    """`x` as an array of `ref`'s namespace, floating dtype and device."""
    if is_tensor(x) and x.dtype == ref.dtype:
        return x
    dtype = ref.dtype if _is_float(xp, ref) else xp.float64
    if type(ref).__module__.startswith("torch"):
        import torch

        if is_tensor(x):
            return x.to(dtype=dtype, device=ref.device)
        return torch.as_tensor(np.array(x), dtype=dtype, device=ref.device)
    return xp.asarray(x, dtype=dtype)


def _is_float(xp: Any, x: Any) -> bool:
    return bool(xp.isdtype(x.dtype, "real floating"))


def _float_q(xp: Any, q: Any, n: int, name: str = "q") -> Any:
    if q.ndim < 1 or q.shape[-1] != n:
        raise KinchainError(f"expected `{name}` with shape (..., {n}), got {tuple(q.shape)}")
    if not _is_float(xp, q):
        if not (xp.isdtype(q.dtype, "integral") or xp.isdtype(q.dtype, "bool")):
            raise KinchainError(f"expected `{name}` to be a real numeric array, got dtype {q.dtype}")
        q = xp.astype(q, xp.float64)
    return q


def _check_shape(x: Any, name: str, shape: tuple[int | None, ...]) -> None:
    got = tuple(x.shape)
    if len(got) != len(shape) or any(s is not None and g != s for g, s in zip(got, shape, strict=True)):
        want = ", ".join("n" if s is None else str(s) for s in shape)
        raise KinchainError(f"expected `{name}` with shape ({want}), got {got}")


# ---------------------------------------------------------------------------- building blocks
def _cross(xp: Any, a: Any, b: Any) -> Any:
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return xp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _mv(R: Any, v: Any) -> Any:
    """R (..., 3, 3) times v (..., 3)."""
    return (R @ v[..., None])[..., 0]


def _rt(xp: Any, R: Any, p: Any) -> Any:
    """Transforms (..., 4, 4) from R (..., 3, 3) and p (..., 3)."""
    top = xp.concat([R, p[..., None]], axis=-1)
    bottom = xp.zeros((*top.shape[:-2], 1, 4), dtype=R.dtype)
    one = xp.concat([bottom[..., :3], bottom[..., 3:] + 1], axis=-1)
    return xp.concat([top, one], axis=-2)


def _exp_parts(xp: Any, w: Any, v: Any) -> tuple[Any, Any]:
    """R, p of ``exp([V])`` for twists ``V = [w; v]`` (..., 3) of any magnitude (Modern
    Robotics eq. 3.88 for a non-unit ω), with the double-where small-angle branch."""
    t2 = xp.sum(w * w, axis=-1)
    small = t2 < SMALL_ANGLE * SMALL_ANGLE
    t2s = xp.where(small, xp.ones_like(t2), t2)  # the untaken branch sees θ² = 1: finite grads
    t = xp.sqrt(t2s)
    st, half = xp.sin(t), xp.sin(0.5 * t)
    A = xp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, st / t)
    B = xp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 2.0 * half * half / t2s)
    C = xp.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - st) / (t2s * t))
    # [w] x = w × x, [w]² x = w (w·x) - θ² x: no 3x3 products needed for p.
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    A_, B_ = A[..., None, None], B[..., None, None]
    zero = xp.zeros_like(wx)
    W = xp.reshape(xp.stack([zero, -wz, wy, wz, zero, -wx, -wy, wx, zero], axis=-1), (*wx.shape, 3, 3))
    WW = w[..., :, None] * w[..., None, :]
    eye = xp.eye(3, dtype=w.dtype)
    W2 = WW - t2[..., None, None] * eye
    R = eye + A_ * W + B_ * W2
    wv = xp.sum(w * v, axis=-1)
    p = v + B[..., None] * _cross(xp, w, v) + C[..., None] * (w * wv[..., None] - t2[..., None] * v)
    return R, p


def _joint_exps(xp: Any, S: Any, q: Any) -> list[tuple[Any, Any]]:
    """[(R_i, p_i)] of ``e^{[S_i] q_i}`` for every joint (each (..., 3, 3), (..., 3))."""
    out = []
    for i in range(S.shape[0]):
        qi = q[..., i, None]
        out.append(_exp_parts(xp, S[i, :3] * qi, S[i, 3:] * qi))
    return out


def _compose(R1: Any, p1: Any, R2: Any, p2: Any) -> tuple[Any, Any]:
    return R1 @ R2, _mv(R1, p2) + p1


def _ad_apply(xp: Any, R: Any, p: Any, s: Any) -> Any:
    """``[Ad_(R, p)] s`` for one screw s (6,) and poses (..., ): (..., 6)."""
    w = _mv(R, xp.broadcast_to(s[:3], (*R.shape[:-2], 3)))
    v = _mv(R, xp.broadcast_to(s[3:], (*R.shape[:-2], 3))) + _cross(xp, p, w)
    return xp.concat([w, v], axis=-1)


def _prep(S: Any, M: Any, q: Any, sname: str = "S") -> tuple[Any, Any, Any, Any]:
    xp = namespace(S, M, q)
    ref = _ref(q, S, M)
    if not is_tensor(q):
        q = _as(xp, np.asarray(q, dtype=np.float64), ref)
    if not is_tensor(S):
        S = np.asarray(S, dtype=np.float64)
    _check_shape(S, sname, (None, 6))
    q = _float_q(xp, q, S.shape[0])
    S = _as(xp, S, q)
    if M is not None:
        if not is_tensor(M):
            M = np.asarray(M, dtype=np.float64)
        _check_shape(M, "M", (4, 4))
        M = _as(xp, M, q)
    return xp, S, M, q


# ---------------------------------------------------------------------------- functional forms
def fk_space(S: Any, M: Any, q: Any) -> Any:
    """Space-form PoE ``e^{[S_1]q_1} ⋯ e^{[S_n]q_n} M`` (..., 4, 4); S (n, 6), M (4, 4),
    q (..., n), any of them tensors (differentiable in all three)."""
    xp, S, M, q = _prep(S, M, q)
    R, p = M[:3, :3], M[:3, 3]
    for Ri, pi in reversed(_joint_exps(xp, S, q)):
        R, p = _compose(Ri, pi, R, p)
    R = xp.broadcast_to(R, (*q.shape[:-1], 3, 3))
    p = xp.broadcast_to(p, (*q.shape[:-1], 3))
    return _rt(xp, R, p)


def fk_body(B: Any, M: Any, q: Any) -> Any:
    """Body-form PoE ``M e^{[B_1]q_1} ⋯ e^{[B_n]q_n}`` (..., 4, 4) (shapes as `fk_space`)."""
    xp, B, M, q = _prep(B, M, q, "B")
    R, p = M[:3, :3], M[:3, 3]
    for Ri, pi in _joint_exps(xp, B, q):
        R, p = _compose(R, p, Ri, pi)
    R = xp.broadcast_to(R, (*q.shape[:-1], 3, 3))
    p = xp.broadcast_to(p, (*q.shape[:-1], 3))
    return _rt(xp, R, p)


def _space_columns(xp: Any, S: Any, q: Any, m: int | None = None) -> tuple[list[Any], Any, Any]:
    """Columns ``[Ad_{e^{[S_1]q_1}⋯e^{[S_{i-1}]q_{i-1}}}] S_i`` for i < m, and the pose
    (R, p) of the product of the first m exponentials."""
    n = S.shape[0] if m is None else m
    batch = q.shape[:-1]
    R = xp.broadcast_to(xp.eye(3, dtype=q.dtype), (*batch, 3, 3))
    p = xp.zeros((*batch, 3), dtype=q.dtype)
    cols = []
    for i in range(n):
        cols.append(_ad_apply(xp, R, p, S[i]))
        Ri, pi = _exp_parts(xp, S[i, :3] * q[..., i, None], S[i, 3:] * q[..., i, None])
        R, p = _compose(R, p, Ri, pi)
    return cols, R, p


def jacobian_space(S: Any, q: Any) -> Any:
    """Space Jacobian ``J_s(q)`` (..., 6, n) (Modern Robotics eq. 5.11)."""
    xp, S, _, q = _prep(S, None, q)
    cols, _, _ = _space_columns(xp, S, q)
    if not cols:
        return xp.zeros((*q.shape[:-1], 6, 0), dtype=q.dtype)
    return xp.stack(cols, axis=-1)


def jacobian_body(B: Any, q: Any) -> Any:
    """Body Jacobian ``J_b(q)`` (..., 6, n) (Modern Robotics eq. 5.18)."""
    xp, B, _, q = _prep(B, None, q, "B")
    n = B.shape[0]
    batch = q.shape[:-1]
    R = xp.broadcast_to(xp.eye(3, dtype=q.dtype), (*batch, 3, 3))
    p = xp.zeros((*batch, 3), dtype=q.dtype)
    cols: list[Any] = [None] * n
    for i in range(n - 1, -1, -1):
        cols[i] = _ad_apply(xp, R, p, B[i])
        Ri, pi = _exp_parts(xp, -B[i, :3] * q[..., i, None], -B[i, 3:] * q[..., i, None])
        R, p = _compose(R, p, Ri, pi)
    if not cols:
        return xp.zeros((*batch, 6, 0), dtype=q.dtype)
    return xp.stack(cols, axis=-1)


# ---------------------------------------------------------------------------- chains
class ChainParameters(NamedTuple):
    """The geometric parameters of a `Chain` as arrays of one library (see `parameters`).

    screws : (n, 6) space screws; frame_homes : (k, 4, 4) home poses of the named frames;
    coupling : (n, dof) or None; coupling_offset : (n,) or None (``θ = coupling q + offset``).
    """

    screws: Any
    frame_homes: Any
    coupling: Any = None
    coupling_offset: Any = None


def parameters(chain: Chain, like: Any) -> ChainParameters:
    """The chain's parameters as arrays of `like`'s library, dtype and device (copies: set
    ``requires_grad`` on them in torch, or differentiate a function of them in JAX, to get
    gradients with respect to the screws and home poses)."""
    xp = namespace(like)
    if not is_tensor(like):
        raise KinchainError(f"expected `like` to be a torch tensor or a JAX array, got {type(like).__name__}")
    ref = like if _is_float(xp, like) else xp.astype(like, xp.float64)

    def conv(a: Any) -> Any:
        return None if a is None else _as(xp, np.array(a, dtype=np.float64), ref)

    return ChainParameters(conv(chain.screws), conv(chain.frame_homes), conv(chain.coupling),
                           conv(chain.coupling_offset))


def _cached_parameters(chain: Chain, q: Any) -> ChainParameters:
    """`parameters(chain, q)`, kept on the chain per torch dtype and device outside of
    `torch.compile` tracing (a host-to-device copy per call would dominate on a GPU)."""
    if _library(type(q)) != "torch":
        return parameters(chain, q)
    import torch

    if torch.compiler.is_compiling():
        return parameters(chain, q)
    key = f"torch-parameters {q.dtype} {q.device}"
    P = chain._cache.get(key)
    if P is None:
        P = chain._cache[key] = parameters(chain, q)
    return P


def _chain_setup(chain: Chain, q: Any, params: ChainParameters | None) -> tuple[Any, ChainParameters, Any]:
    xp = namespace(q, *(() if params is None else [p for p in params if p is not None]))
    if not is_tensor(q):
        q = _as(xp, np.asarray(q, dtype=np.float64), _ref(*params))  # type: ignore[misc]
    q = _float_q(xp, q, chain.dof)
    if params is None:
        P = _cached_parameters(chain, q)
    else:
        P = ChainParameters(*(None if a is None else _as(xp, a, q) for a in params))
    _check_shape(P.screws, "params.screws", (chain.n_joints, 6))
    _check_shape(P.frame_homes, "params.frame_homes", (len(chain.frame_names), 4, 4))
    if P.coupling is not None:
        theta = q @ xp.matrix_transpose(P.coupling) + P.coupling_offset
    else:
        theta = q
    return xp, P, theta


def _frame(chain: Chain, frame: str | int | None) -> int:
    return len(chain.frame_names) - 1 if frame is None else chain.frame_index(frame)


def fk(chain: Chain, q: Any, *, frame: str | int | None = None, params: ChainParameters | None = None) -> Any:
    """Pose ``T_sf(q)`` (..., 4, 4) of the end-effector or a named frame; `params` (from
    `parameters`) replaces the chain's numbers, for gradients through them."""
    j = _frame(chain, frame)
    xp, P, theta = _chain_setup(chain, q, params)
    m = chain.frame_joints[j]
    _, R, p = _space_columns(xp, P.screws, theta, m)
    H = P.frame_homes[j]
    return _rt(xp, R @ H[:3, :3], _mv(R, xp.broadcast_to(H[:3, 3], p.shape)) + p)


def fk_all(chain: Chain, q: Any, *, params: ChainParameters | None = None) -> Any:
    """Poses of every named frame (..., k, 4, 4), in the order of `chain.frame_names`."""
    xp, P, theta = _chain_setup(chain, q, params)
    batch = theta.shape[:-1]
    R = xp.broadcast_to(xp.eye(3, dtype=theta.dtype), (*batch, 3, 3))
    p = xp.zeros((*batch, 3), dtype=theta.dtype)
    exps = _joint_exps(xp, P.screws, theta)
    done = 0
    out = []
    for j, m in enumerate(chain.frame_joints):
        while done < m:
            R, p = _compose(R, p, *exps[done])
            done += 1
        H = P.frame_homes[j]
        out.append(_rt(xp, R @ H[:3, :3], _mv(R, xp.broadcast_to(H[:3, 3], p.shape)) + p))
    return xp.stack(out, axis=-3)


def jacobian(
    chain: Chain,
    q: Any,
    *,
    frame: str | int | None = None,
    kind: str = "space",
    params: ChainParameters | None = None,
) -> Any:
    """Jacobian (..., 6, dof) of a named frame (default: the end-effector) of `kind`
    'space' (``V_s``), 'body' (``V_b`` in the frame) or 'world' (world-aligned axes at the
    frame's origin: ``[ω_s; ṗ]``), as `kinchain.Chain.jacobian`."""
    j = _frame(chain, frame)
    xp, P, theta = _chain_setup(chain, q, params)
    m = chain.frame_joints[j]
    cols, R, p = _space_columns(xp, P.screws, theta, m)
    batch = theta.shape[:-1]
    zero = xp.zeros((*batch, 6), dtype=theta.dtype)
    cols = cols + [zero] * (chain.n_joints - m)
    J = xp.stack(cols, axis=-1) if cols else xp.zeros((*batch, 6, 0), dtype=theta.dtype)
    if kind != "space":
        H = P.frame_homes[j]
        Rf = R @ H[:3, :3]
        pf = _mv(R, xp.broadcast_to(H[:3, 3], p.shape)) + p
        w, v = J[..., :3, :], J[..., 3:, :]
        # v_w = v_s + ω × p_f: the velocity of the point at the frame's origin
        pw = xp.broadcast_to(pf[..., :, None], v.shape)
        vw = v + xp.stack([w[..., 1, :] * pw[..., 2, :] - w[..., 2, :] * pw[..., 1, :],
                           w[..., 2, :] * pw[..., 0, :] - w[..., 0, :] * pw[..., 2, :],
                           w[..., 0, :] * pw[..., 1, :] - w[..., 1, :] * pw[..., 0, :]], axis=-2)
        if kind == "world":
            J = xp.concat([w, vw], axis=-2)
        else:  # body: both parts expressed in the frame's axes
            Rt = xp.matrix_transpose(Rf)
            J = xp.concat([Rt @ w, Rt @ vw], axis=-2)
    if P.coupling is not None:
        J = J @ P.coupling
    return J


def _ad(xp: Any, a: Any, b: Any) -> Any:
    """``[ad_a] b = [ω_a × ω_b; v_a × ω_b + ω_a × v_b]`` on (..., 6)."""
    wa, va, wb, vb = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return xp.concat([_cross(xp, wa, wb), _cross(xp, va, wb) + _cross(xp, wa, vb)], axis=-1)


def _frame_columns(chain: Chain, q: Any, frame: str | int | None, kind: str,
                   params: ChainParameters | None) -> tuple[Any, ChainParameters, list[Any], list[Any], Any]:
    """xp, P, the columns (each (..., 6)) used by the bracket formulas (space columns for
    'space' and 'world', body columns for 'body'), the world columns, and the frame origin."""
    from kinchain.kinematics.derivatives import check_kind

    check_kind(kind)
    j = _frame(chain, frame)
    xp, P, theta = _chain_setup(chain, q, params)
    m = chain.frame_joints[j]
    cols, R, p = _space_columns(xp, P.screws, theta, m)
    zero = xp.zeros((*theta.shape[:-1], 6), dtype=theta.dtype)
    cols = cols + [zero] * (chain.n_joints - m)
    H = P.frame_homes[j]
    pf = _mv(R, xp.broadcast_to(H[:3, 3], p.shape)) + p
    Rt = xp.matrix_transpose(R @ H[:3, :3])
    world = [xp.concat([c[..., :3], c[..., 3:] + _cross(xp, c[..., :3], pf)], axis=-1) for c in cols]
    if kind == "body":
        cols = [xp.concat([_mv(Rt, c[..., :3]), _mv(Rt, c[..., 3:])], axis=-1) for c in world]
    return xp, P, cols, world, pf


def hessian(chain: Chain, q: Any, *, frame: str | int | None = None, kind: str = "space",
            params: ChainParameters | None = None) -> Any:
    """Kinematic Hessian ``H[..., :, i, j] = ∂J_i/∂q_j`` (..., 6, dof, dof) on tensors, the
    closed forms of `kinchain.kinematics.derivatives` (as `kinchain.Chain.hessian`)."""
    xp, P, C, Cw, pf = _frame_columns(chain, q, frame, kind, params)
    n = len(C)
    if not n:
        return xp.zeros((*pf.shape[:-1], 6, 0, 0), dtype=pf.dtype)
    zero = xp.zeros_like(C[0])
    rows = []
    for i in range(n):
        row = []
        for j in range(n):
            if kind == "body":
                h = _ad(xp, C[i], C[j]) if i < j else zero
            else:
                h = _ad(xp, C[j], C[i]) if j < i else zero
                if kind == "world":
                    lin = h[..., 3:] + _cross(xp, h[..., :3], pf) + _cross(xp, Cw[i][..., :3], Cw[j][..., 3:])
                    h = xp.concat([h[..., :3], lin], axis=-1)
            row.append(h)
        rows.append(xp.stack(row, axis=-2))
    Hm = xp.stack(rows, axis=-3)  # (..., n, n, 6)
    nd = Hm.ndim
    Hm = xp.permute_dims(Hm, (*range(nd - 3), nd - 1, nd - 3, nd - 2))
    if P.coupling is not None:
        Hm = xp.matrix_transpose(P.coupling) @ Hm @ P.coupling
    return Hm


def jacobian_dot(chain: Chain, q: Any, qdot: Any, *, frame: str | int | None = None, kind: str = "space",
                 params: ChainParameters | None = None) -> Any:
    """``J̇(q, q̇)`` (..., 6, dof) on tensors (as `kinchain.Chain.jacobian_dot`), in O(n)."""
    xp, P, C, Cw, pf = _frame_columns(chain, q, frame, kind, params)
    qd = qdot if is_tensor(qdot) else np.asarray(qdot, dtype=np.float64)
    qd = _as(xp, qd, pf)
    qd = _float_q(xp, qd, chain.dof, "qdot")
    if P.coupling is not None:
        qd = qd @ xp.matrix_transpose(P.coupling)
    n = len(C)
    if not n:
        return xp.zeros((*pf.shape[:-1], 6, 0), dtype=pf.dtype)
    acc = xp.zeros_like(C[0] * qd[..., :1])
    D: list[Any] = [None] * n
    if kind == "body":
        for i in range(n - 1, -1, -1):
            D[i] = _ad(xp, C[i], acc)
            acc = acc + C[i] * qd[..., i, None]
    else:
        pdot = sum(Cw[i][..., 3:] * qd[..., i, None] for i in range(n))
        for i in range(n):
            d = _ad(xp, acc, C[i])
            acc = acc + C[i] * qd[..., i, None]
            if kind == "world":
                lin = d[..., 3:] + _cross(xp, d[..., :3], pf) + _cross(xp, Cw[i][..., :3], pdot)
                d = xp.concat([d[..., :3], lin], axis=-1)
            D[i] = d
    out = xp.stack(D, axis=-1)
    if P.coupling is not None:
        out = out @ P.coupling
    return out


# ---------------------------------------------------------------------------- DH
class DHParameters(NamedTuple):
    """The numbers of a `DHRobot` as arrays of one library (see `dh_parameters`)."""

    a: Any
    alpha: Any
    d: Any
    theta: Any
    base: Any
    tool: Any


def dh_parameters(robot: DHRobot, like: Any) -> DHParameters:
    """The DH table, base and tool as arrays of `like`'s library, dtype and device."""
    if not is_tensor(like):
        raise KinchainError(f"expected `like` to be a torch tensor or a JAX array, got {type(like).__name__}")
    xp = namespace(like)
    ref = like if _is_float(xp, like) else xp.astype(like, xp.float64)
    return DHParameters(*(_as(xp, np.array(getattr(robot, f), dtype=np.float64), ref)
                          for f in DHParameters._fields))


def dh_link_transforms(robot: DHRobot, q: Any, *, params: DHParameters | None = None) -> Any:
    """Link transforms ``T_{i-1,i}(q_i)`` (..., n, 4, 4), as `kinchain.kinematics.dh`."""
    xp = namespace(q, *(() if params is None else params))
    if not is_tensor(q):
        q = _as(xp, np.asarray(q, dtype=np.float64), _ref(*params))  # type: ignore[misc]
    q = _float_q(xp, q, robot.dof)
    P = dh_parameters(robot, q) if params is None else DHParameters(*(_as(xp, a, q) for a in params))
    prism = _as(xp, np.array([t == "prismatic" for t in robot.joint_types], dtype=np.float64), q)
    ang = P.theta + (1.0 - prism) * q
    d = P.d + prism * q
    a = P.a + xp.zeros_like(ang)
    ca, sa = xp.cos(P.alpha) + xp.zeros_like(ang), xp.sin(P.alpha) + xp.zeros_like(ang)
    c, s = xp.cos(ang), xp.sin(ang)
    z, o = xp.zeros_like(ang), xp.ones_like(ang)
    if robot.convention == "modified":  # Craig (1986), eq. 3.6
        rows = [c, -s, z, a, s * ca, c * ca, -sa, -d * sa, s * sa, c * sa, ca, d * ca]
    else:  # Rot(z, θ) Trans(z, d) Trans(x, a) Rot(x, α)
        rows = [c, -s * ca, s * sa, a * c, s, c * ca, -c * sa, a * s, z, sa, ca, d]
    T = xp.stack([*rows, z, z, z, o], axis=-1)
    return xp.reshape(T, (*ang.shape, 4, 4))


def fk_dh(robot: DHRobot, q: Any, *, params: DHParameters | None = None) -> Any:
    """``T_s0 T_01(q_1) ⋯ T_{n-1,n}(q_n) T_nb`` (..., 4, 4), differentiable in q and in the
    DH parameters, base and tool when `params` (from `dh_parameters`) carries tensors."""
    links = dh_link_transforms(robot, q, params=params)
    xp = namespace(links)
    P = dh_parameters(robot, links) if params is None else DHParameters(*(_as(xp, a, links) for a in params))
    T = P.base
    for i in range(links.shape[-3]):
        T = T @ links[..., i, :, :]
    T = T @ P.tool
    return xp.broadcast_to(T, (*links.shape[:-3], 4, 4))


def fk_all_dh(robot: DHRobot, q: Any, *, params: DHParameters | None = None) -> Any:
    """Frames {0}, {1}, …, {n} and the tool: (..., n + 2, 4, 4)."""
    links = dh_link_transforms(robot, q, params=params)
    xp = namespace(links)
    P = dh_parameters(robot, links) if params is None else DHParameters(*(_as(xp, a, links) for a in params))
    batch = links.shape[:-3]
    T = xp.broadcast_to(P.base, (*batch, 4, 4))
    out = [T]
    for i in range(links.shape[-3]):
        T = T @ links[..., i, :, :]
        out.append(T)
    out.append(T @ P.tool)
    return xp.stack(out, axis=-3)


# ---------------------------------------------------------------------------- Chain dispatch
def chain_call(chain: Chain, op: str, q: Any, j: int, kind: str, backend: str | None) -> Any:
    """`Chain.fk` ("fk", frame index j), `fk_all` or `jacobian` (frame j, `kind`) of a tensor:
    CPU float torch tensors in eager mode through the compiled kernels (`_torch`), everything
    else through the array-API code above."""
    if backend is not None:
        _fast.check_backend(backend)
    if _library(type(q)) == "torch":
        import kinchain.kinematics._torch as _torch  # (see _library: no memo of it)

        out = _torch.call(chain, op, q, j, kind, backend)  # a float CPU tensor: the compiled kernels
        if out is not None:
            return out
    xp = namespace(q)
    q = _float_q(xp, q, chain.dof)
    if _library(type(q)) == "torch":  # an integer q, now float
        import kinchain.kinematics._torch as _torch

        out = _torch.call(chain, op, q, j, kind, backend)
        if out is not None:
            return out
    if op == "fk":
        return fk(chain, q, frame=j)
    if op == "fk_all":
        return fk_all(chain, q)
    return jacobian(chain, q, frame=j, kind=kind)
