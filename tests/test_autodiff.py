"""Kinematics on torch tensors and JAX arrays: outputs equal the numpy path, kind/dtype are
kept, gradients equal the analytic Jacobian (1e-12, float64) — also at θ = 0 — and through the
geometric parameters (against finite differences), jit / vmap / torch.compile on batches."""

from __future__ import annotations

import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kinchain
from kc_helpers import BATCH_SHAPES
from kinchain import se3
from kinchain.kinematics import autodiff, dh


class _Library:
    """The module `name`, imported at its first use in a test (the test skips where it is
    missing), not at collection: every xdist worker collects this file, and torch and JAX take
    2-2.5 s each to import, but one worker runs these tests (``--dist loadgroup``, conftest)."""

    def __init__(self, name: str, setup=None) -> None:
        self._name, self._setup, self._module = name, setup, None

    def __getattr__(self, attr: str):
        if self._module is None:
            if attr.startswith("_"):  # pytest's look-ups while it collects (fixtures, mocks)
                raise AttributeError(attr)
            module = pytest.importorskip(self._name)
            if self._setup is not None:
                self._setup(module)
            self._module = module
        return getattr(self._module, attr)


def _jax_setup(jax_module) -> None:
    # XLA's optimisation passes are JAX's, not what these tests check (kinchain's values and
    # derivatives traced through JAX): without most of them a compile takes 0.6 s instead of
    # 0.9-1.7 s here. bench/bench_autodiff.py times JAX with its default optimisations.
    jax_module.config.update("jax_disable_most_optimizations", True)


torch = _Library("torch")
jax = _Library("jax", _jax_setup)
jnp = _Library("jax.numpy", lambda _: jax.config)  # JAX's set-up first


@pytest.fixture(autouse=True)
def _x64():
    jax.config.update("jax_enable_x64", True)
    yield


def _chains():
    mixed = kinchain.Chain.from_poe(
        [[0, 0, 1, 0, 0, 0], [0, 0, 0, 0.6, 0, 0.8], [1, 0, 0, 0, 0.3, -0.2]],
        se3.exp([0.1, -0.2, 0.3, 0.4, 0.5, 0.6]),
    )
    ur5 = kinchain.load("ur5")
    A = np.zeros((6, 5))
    A[:5, :5] = np.eye(5)
    A[5, 1] = -0.5
    mimic = ur5._replace(coupling=A, coupling_offset=np.array([0, 0, 0, 0, 0, 0.2]))
    return {"ur5": ur5, "mixed": mixed, "mimic": mimic}


CHAINS = _chains()
KINDS = ("space", "body", "world")


def _q(chain, shape, seed=0):
    return np.random.default_rng(seed).uniform(-2, 2, (*shape, chain.dof))


def _np(x):
    return x.detach().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


TORCH_BACKENDS = [None, "numpy"]  # compiled kernels + analytic backward / the array-API path


# JAX compiles every op for every new shape and dtype on first use (~5 s a set): for JAX the
# unbatched and the largest batch shape of the small chain, the largest for the others, and
# float32 at the largest only; the array-API code they run is the same for every shape and
# dtype, which torch-xp covers at all of them
OUTPUT_CASES = [(name, shape, lib) for name in sorted(CHAINS) for shape in BATCH_SHAPES
                for lib in ("torch-fast", "torch-xp", "jax")
                if lib != "jax" or shape == BATCH_SHAPES[-1] or (name == "mixed" and shape == BATCH_SHAPES[0])]


@pytest.mark.parametrize("name, shape, lib", OUTPUT_CASES)
def test_outputs_equal_the_numpy_path(name, shape, lib):
    chain = CHAINS[name]
    q = _q(chain, shape)
    backend = "numpy" if lib == "torch-xp" else None
    dtypes = ((np.float64, 1e-13), (np.float32, 2e-6))
    for dtype, tol in dtypes if lib != "jax" or (name == "mixed" and shape == BATCH_SHAPES[-1]) else dtypes[:1]:
        x = q.astype(dtype)
        t = torch.from_numpy(x.copy()) if lib.startswith("torch") else jnp.asarray(x)
        calls = {
            "fk": (lambda a, **k: chain.fk(a, **k), {}),
            "fk frame": (lambda a, **k: chain.fk(a, frame=2, **k), {}),
            "fk_all": (lambda a, **k: chain.fk_all(a, **k), {}),
            **{f"jac {kind} {f}": ((lambda a, f=f, kind=kind, **k: chain.jacobian(a, f, kind=kind, **k)), {})
               for kind in KINDS for f in (None, 2)},
        }
        for what, (f, _) in calls.items():
            out = f(t, backend=backend)
            assert type(out) is type(t), what
            assert str(out.dtype).endswith("float64" if dtype == np.float64 else "float32"), what
            ref = f(x.astype(np.float64), backend="numpy")
            assert out.shape == ref.shape, what
            np.testing.assert_allclose(_np(out).astype(np.float64), ref, atol=tol, err_msg=what)


def _dT_from_jacobian(chain, q, frame=None):
    """∂T/∂q_i = [J_s,i] T (..., dof, 4, 4), from the analytic space Jacobian (numpy)."""
    Js = chain.jacobian(q, frame)
    T = chain.fk(q, frame=frame)
    return se3.hat(np.swapaxes(Js, -1, -2)) @ T[..., None, :, :]


@pytest.mark.parametrize("name", sorted(CHAINS))
@pytest.mark.parametrize("backend", TORCH_BACKENDS)
def test_torch_pose_gradients_equal_the_analytic_jacobian(name, backend):
    chain = CHAINS[name]
    rng = np.random.default_rng(1)
    q = _q(chain, (3, 2), seed=1)
    for frame in (None, 2):
        W = rng.normal(size=(3, 2, 4, 4))
        qt = torch.tensor(q, requires_grad=True)
        loss = (chain.fk(qt, frame=frame, backend=backend) * torch.from_numpy(W)).sum()
        (g,) = torch.autograd.grad(loss, qt)
        ref = np.einsum("...iab,...ab->...i", _dT_from_jacobian(chain, q, frame), W)
        np.testing.assert_allclose(g.numpy(), ref, atol=1e-12, rtol=0)
    # a plain sum: torch hands the backward an expanded (stride-0) gradient; float32 too
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-4)):
        qt = torch.tensor(q, dtype=dtype, requires_grad=True)
        (g,) = torch.autograd.grad(chain.fk(qt, backend=backend).sum(), qt)
        assert g.dtype == dtype
        ref = np.einsum("...iab->...i", _dT_from_jacobian(chain, q))
        np.testing.assert_allclose(g.numpy(), ref, atol=tol, rtol=0)
    # fk_all: the sum over the frames
    W = rng.normal(size=(3, 2, len(chain.frame_names), 4, 4))
    qt = torch.tensor(q, requires_grad=True)
    (g,) = torch.autograd.grad((chain.fk_all(qt, backend=backend) * torch.from_numpy(W)).sum(), qt)
    ref = sum(np.einsum("...iab,...ab->...i", _dT_from_jacobian(chain, q, f), W[..., f, :, :])
              for f in range(len(chain.frame_names)))
    np.testing.assert_allclose(g.numpy(), ref, atol=1e-12, rtol=0)


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_torch_jacobian_gradients_equal_the_hessian(name):
    chain = CHAINS[name]
    q = _q(chain, (2,), seed=2)
    W = np.random.default_rng(3).normal(size=(2, 6, chain.dof))
    for kind in KINDS:
        ref = np.einsum("...ai,...aij->...j", W, chain.hessian(q, 2, kind=kind))
        for backend in TORCH_BACKENDS:
            qt = torch.tensor(q, requires_grad=True)
            J = chain.jacobian(qt, 2, kind=kind, backend=backend)
            (g,) = torch.autograd.grad((J * torch.from_numpy(W)).sum(), qt)
            np.testing.assert_allclose(g.numpy(), ref, atol=1e-12, rtol=0, err_msg=f"{kind} {backend}")


@pytest.mark.parametrize("name", ["mixed", "mimic"])
def test_jax_gradients_equal_the_analytic_jacobian(name):
    chain = CHAINS[name]
    q = _q(chain, (4,), seed=4)
    dT = jax.jit(jax.vmap(jax.jacfwd(lambda x: chain.fk(x, frame=2))))(jnp.asarray(q))  # (4, 4, 4, dof)
    np.testing.assert_allclose(np.moveaxis(np.asarray(dT), -1, -3), _dT_from_jacobian(chain, q, 2), atol=1e-12)
    g = jax.jit(jax.grad(lambda x: chain.fk(x)[..., :3, 3].sum()))(jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(g), chain.jacobian(q, kind="world")[..., 3:, :].sum(-2), atol=1e-12)
    H = jax.jit(jax.vmap(jax.jacfwd(lambda x: chain.jacobian(x, kind="body"))))(jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(H), chain.hessian(q, kind="body"), atol=1e-12)


def test_gradients_at_zero_are_finite_and_exact():
    # θ = 0 exactly: the small-angle series' branch; a prismatic joint's ω = 0 always
    chain = CHAINS["mixed"]
    z = np.zeros(chain.dof)
    ref = _dT_from_jacobian(chain, z)
    # under jit: one compile of each derivative instead of one per op (the same values at 0)
    dT = jax.jit(jax.jacfwd(lambda x: chain.fk(x)))(jnp.zeros(chain.dof))
    np.testing.assert_allclose(np.moveaxis(np.asarray(dT), -1, -3), ref, atol=1e-15)
    dT = jax.jit(jax.jacrev(lambda x: chain.fk(x)))(jnp.zeros(chain.dof))
    np.testing.assert_allclose(np.moveaxis(np.asarray(dT), -1, -3), ref, atol=1e-15)
    qt = torch.zeros(chain.dof, dtype=torch.float64)
    J = torch.autograd.functional.jacobian(lambda x: chain.fk(x, backend="numpy"), qt)
    np.testing.assert_allclose(np.moveaxis(J.numpy(), -1, -3), ref, atol=1e-15)
    # second derivatives at 0 too: the Hessian of the tip Jacobian
    H = jax.jit(jax.jacfwd(lambda x: chain.jacobian(x)))(jnp.zeros(chain.dof))
    np.testing.assert_allclose(np.asarray(H), chain.hessian(z), atol=1e-15)
    # and a screw exponent of any size through the parameters: gradient w.r.t. S at q = 0
    S, M = chain.screws, chain.home
    gS = jax.jit(jax.grad(lambda s: kinchain.fk_space(s, M, jnp.zeros(3))[:3, 3].sum()))(jnp.asarray(S))
    assert np.all(np.isfinite(np.asarray(gS)))


def test_gradients_through_screws_and_home_against_finite_differences():
    chain = CHAINS["ur5"]
    q = _q(chain, (3,), seed=5)
    W = np.random.default_rng(6).normal(size=(3, 4, 4))

    def loss_np(S, M):
        return float(np.sum(kinchain.fk_space(S, M, q) * W))

    S0, M0 = np.array(chain.screws), np.array(chain.home)
    St = torch.tensor(S0, requires_grad=True)
    Mt = torch.tensor(M0, requires_grad=True)
    loss = (kinchain.fk_space(St, Mt, torch.from_numpy(q)) * torch.from_numpy(W)).sum()
    gS, gM = torch.autograd.grad(loss, (St, Mt))
    h = 1e-6
    fdS = np.zeros_like(S0)
    for idx in np.ndindex(*S0.shape):
        E = np.zeros_like(S0)
        E[idx] = h
        fdS[idx] = (loss_np(S0 + E, M0) - loss_np(S0 - E, M0)) / (2 * h)
    np.testing.assert_allclose(gS.numpy(), fdS, atol=1e-7)
    P = chain.fk(q) @ np.linalg.inv(M0)  # T = P M, so ∂L/∂M = Σ Pᵀ W
    np.testing.assert_allclose(gM.numpy()[:3], (np.swapaxes(P, -1, -2) @ W).sum(0)[:3], atol=1e-12)
    assert np.all(gM.numpy()[3] == 0)  # the constant row [0 0 0 1] of a transform is not read
    # the same through a chain's parameters (JAX): fk with params equals fk, grads finite
    P = chain.parameters(jnp.zeros(1))
    f = jax.jit(lambda P, x: autodiff.fk(chain, x, params=P)[..., :3, 3].sum())
    np.testing.assert_allclose(float(f(P, jnp.asarray(q))), chain.fk(q)[..., :3, 3].sum(), atol=1e-12)
    gP = jax.grad(f)(P, jnp.asarray(q))
    assert np.all(np.isfinite(np.asarray(gP.screws))) and np.asarray(gP.frame_homes).shape == P.frame_homes.shape
    # body form and the body Jacobian through B
    Bt = torch.tensor(np.array(chain.body_screws), requires_grad=True)
    Jb = kinchain.jacobian_body(Bt, torch.from_numpy(q))
    np.testing.assert_allclose(Jb.detach().numpy(), chain.jacobian(q, kind="body"), atol=1e-13)
    np.testing.assert_allclose(kinchain.fk_body(Bt, M0, torch.from_numpy(q)).detach().numpy(), chain.fk(q), atol=1e-13)


def test_dh_on_tensors_and_gradients_through_the_table():
    robot = dh.dh_robot("modified", [[0, 0, 0.1, 0], [0.4, -np.pi / 2, 0, 0.2], [0.3, 0, 0.05, 0]],
                        joint_types=["revolute", "prismatic", "revolute"], base=se3.exp([0, 0, 0.3, 0.1, 0, 0.2]))
    q = _q(robot, (2, 3), seed=7)
    for conv in ("modified", "standard"):
        r = robot.replace(convention=conv)
        qt = torch.from_numpy(q)
        np.testing.assert_allclose(r.fk(qt).numpy(), r.fk(q), atol=1e-13)
        np.testing.assert_allclose(r.fk_all(jnp.asarray(q)), r.fk_all(q), atol=1e-13)
        np.testing.assert_allclose(dh.fk_dh(r, jnp.asarray(q)), dh.fk_dh(r, q), atol=1e-13)
        P = autodiff.dh_parameters(r, torch.zeros(1, dtype=torch.float64))
        for p in P:
            p.requires_grad_(True)
        loss = autodiff.fk_dh(r, qt, params=P)[..., :3, 3].sum()
        g = torch.autograd.grad(loss, list(P))
        h = 1e-6
        for field, gf in zip(P._fields[:4], g[:4], strict=True):
            base = np.array(getattr(r, field))
            fd = np.zeros_like(base)
            for i in range(base.size):
                e = np.zeros_like(base)
                e[i] = h
                up = r.replace(**{field: base + e}).fk(q)[..., :3, 3].sum()
                dn = r.replace(**{field: base - e}).fk(q)[..., :3, 3].sum()
                fd[i] = (up - dn) / (2 * h)
            np.testing.assert_allclose(gf.numpy(), fd, atol=1e-7, err_msg=f"{conv} {field}")


def test_jit_vmap_and_torch_compile_on_batches():
    chain = CHAINS["mimic"]
    q = _q(chain, (5, 2), seed=8)
    f = jax.jit(jax.vmap(lambda x: chain.jacobian(x, 3, kind="world")))
    np.testing.assert_allclose(f(jnp.asarray(q)), chain.jacobian(q, 3, kind="world"), atol=1e-13)
    np.testing.assert_allclose(jax.jit(chain.fk_all)(jnp.asarray(q)), chain.fk_all(q), atol=1e-13)
    small = CHAINS["mixed"]
    qs = _q(small, (4,), seed=9)
    # fullgraph: one graph, no graph break, or torch.compile raises (what dynamo.explain counted,
    # without tracing the function a second time). The graph goes through AOT autograd
    # (aot_eager), not inductor's C++ code generation: that is torch's, and with an empty
    # inductor cache its gcc run alone took 35-45 s of the suite. FK and the Jacobian in one
    # graph (one compile), of a tensor that requires grad: FK's eager latency path must step
    # aside under the compiler (its is_neg check was a graph break there)
    compiled = torch.compile(lambda x: (small.fk(x), small.jacobian(x, kind="body")), backend="aot_eager",
                             dynamic=False, fullgraph=True)
    qt = torch.tensor(qs, requires_grad=True)
    T, J = compiled(qt)
    # a second call runs the same graph: nothing that the trace read (kinchain's memos were)
    # changed after it, here after eager calls of every kind earlier in the process
    with torch._dynamo.config.patch(error_on_recompile=True):
        T2, _ = compiled(torch.tensor(qs[::-1].copy(), requires_grad=True))
    np.testing.assert_allclose(T2.detach().numpy(), small.fk(qs[::-1]), atol=1e-13)
    np.testing.assert_allclose(T.detach().numpy(), small.fk(qs), atol=1e-13)
    np.testing.assert_allclose(J.detach().numpy(), small.jacobian(qs, kind="body"), atol=1e-13)
    (g,) = torch.autograd.grad(J.sum(), qt, retain_graph=True)
    np.testing.assert_allclose(g.numpy(), small.hessian(qs, kind="body").sum(axis=(-3, -2)), atol=1e-12)
    (g,) = torch.autograd.grad(T.sum(), qt)
    np.testing.assert_allclose(g.numpy(), np.einsum("...iab->...i", _dT_from_jacobian(small, qs)), atol=1e-12)


@pytest.mark.parametrize("name", ["mixed", "mimic"])
def test_torch_func_transforms_take_the_array_api_path(name):
    # inside torch.func.grad / vmap / jacrev the tensors are functorch wrappers, and torch
    # refuses kinchain's autograd.Functions there: the array-API code must serve (torch 2.13 has
    # no are_transforms_active; a check that fell back to "never" sent them to the Functions)
    chain = CHAINS[name]
    q = _q(chain, (3,), seed=12)
    qt = torch.tensor(q)
    grad = torch.func.grad(lambda x: (chain.fk(x) ** 2).sum())(qt)
    dT = _dT_from_jacobian(chain, q)
    np.testing.assert_allclose(grad.numpy(), np.einsum("...iab,...ab->...i", dT, 2 * chain.fk(q)), atol=1e-12)
    jac = torch.func.vmap(torch.func.jacrev(lambda x: chain.fk(x)))(qt)  # (3, 4, 4, dof)
    np.testing.assert_allclose(np.moveaxis(jac.numpy(), -1, -3), dT, atol=1e-12)
    J = torch.func.vmap(lambda x: chain.jacobian(x, kind="world"))(qt)
    np.testing.assert_allclose(J.numpy(), chain.jacobian(q, kind="world"), atol=1e-13)


def test_torch_compile_as_the_first_call_of_a_process_has_no_graph_break_nor_recompile():
    # the array-API namespace is found on first use; inside a compiled function that first use
    # must not call builtins.__import__ (a graph break that fullgraph=True refuses)
    code = (
        "import torch, kinchain\n"
        "chain = kinchain.Chain.from_poe([[0, 0, 1, 0, 0, 0], [1, 0, 0, 0, 0.3, -0.2]], kinchain.se3.exp([0.1] * 6))\n"
        "f = torch.compile(lambda x: chain.fk(x), backend='eager', fullgraph=True)\n"
        "q = torch.tensor([[0.3, -0.2]], dtype=torch.float64)\n"
        "assert torch.allclose(f(q), torch.from_numpy(chain.fk(q.numpy())), atol=1e-13)\n"
        # and no second compile: the first trace, in a fresh process, left kinchain's state
        # as it found it (memos it filled made each compiled function compile twice), also
        # after eager calls with tensors of both libraries
        "torch._dynamo.config.error_on_recompile = True\n"
        "assert torch.allclose(f(2 * q), torch.from_numpy(chain.fk(2 * q.numpy())), atol=1e-13)\n"
        "chain.fk(q), chain.fk(q.requires_grad_()), chain.jacobian(q, backend='numpy'), chain.fk([0.1, 0.2])\n"
        "import jax.numpy as jnp\n"
        "chain.fk(jnp.zeros(2))\n"
        "assert torch.allclose(f(3 * q.detach()), torch.from_numpy(chain.fk(3 * q.detach().numpy())), atol=1e-13)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_modules_left_out_of_doctest_collection_have_no_examples():
    # the root conftest.py keeps `_torch` out of --doctest-modules (it imports torch at import):
    # an example added there would never run
    root = Path(__file__).resolve().parent.parent
    ignored = runpy.run_path(str(root / "conftest.py"))["collect_ignore"]
    assert ignored == ["src/kinchain/kinematics/_torch.py"]
    for rel in ignored:
        assert ">>>" not in (root / rel).read_text(encoding="utf-8"), rel


def test_bad_tensor_inputs_are_refused():
    chain = CHAINS["ur5"]
    with pytest.raises(kinchain.KinchainError, match=r"expected `q` with shape \(\.\.\., 6\), got \(5,\)"):
        chain.fk(torch.zeros(5, dtype=torch.float64))
    with pytest.raises(kinchain.KinchainError, match=r"`q` with shape"):
        chain.jacobian(jnp.zeros((2, 3)))
    with pytest.raises(kinchain.KinchainError, match="one library"):
        kinchain.fk_space(torch.tensor(np.array(chain.screws)), np.eye(4), jnp.zeros(6))
    with pytest.raises(kinchain.KinchainError, match="`S` with shape"):
        kinchain.fk_space(torch.zeros((6, 5)), np.eye(4), torch.zeros(6))
    with pytest.raises(kinchain.KinchainError, match="analytic_jacobian takes numpy"):
        chain.analytic_jacobian(torch.zeros(6))
    with pytest.raises(kinchain.KinchainError, match="`qdot` with shape"):
        chain.jacobian_dot(torch.zeros(6, dtype=torch.float64), torch.zeros(5, dtype=torch.float64))
    with pytest.raises(kinchain.KinchainError, match="`backend`"):
        chain.fk(torch.zeros(6), backend="gpu")
    # integer tensors are joint values like any other
    np.testing.assert_allclose(chain.fk(torch.zeros(6, dtype=torch.int64)).numpy(), chain.fk(np.zeros(6)))


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_tensor_hessian_and_jdot_equal_the_numpy_path(name):
    chain = CHAINS[name]
    q, qd = _q(chain, (3, 1), seed=13), _q(chain, (3, 1), seed=14)
    for kind in KINDS:
        for frame in (None, 2):
            H = chain.hessian(q, frame, kind=kind)
            D = chain.jacobian_dot(q, qd, frame, kind=kind)
            Ht = chain.hessian(torch.from_numpy(q), frame, kind=kind)
            Dt = chain.jacobian_dot(torch.from_numpy(q), torch.from_numpy(qd), frame, kind=kind)
            assert isinstance(Ht, torch.Tensor) and isinstance(Dt, torch.Tensor)
            np.testing.assert_allclose(Ht.numpy(), H, atol=1e-13)
            np.testing.assert_allclose(Dt.numpy(), D, atol=1e-13)
    Hj = jax.jit(lambda x: chain.hessian(x, 2, kind="world"))(jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(Hj), chain.hessian(q, 2, kind="world"), atol=1e-13)
    Dj = jax.jit(lambda x, v: chain.jacobian_dot(x, v, kind="body"))(jnp.asarray(q), jnp.asarray(qd))
    np.testing.assert_allclose(np.asarray(Dj), chain.jacobian_dot(q, qd, kind="body"), atol=1e-13)


def test_compiled_route_is_first_order_and_checks_finiteness():
    chain = CHAINS["ur5"]
    qt = torch.tensor(_q(chain, (2,)), requires_grad=True)
    for loss in (lambda T: T.sum(), lambda T: (T * T).sum()):
        with pytest.raises(kinchain.KinchainError, match="create_graph"):
            torch.autograd.grad(loss(chain.fk(qt)), qt, create_graph=True)
        with pytest.raises(kinchain.KinchainError, match="create_graph"):
            torch.autograd.grad(loss(chain.jacobian(qt)), qt, create_graph=True)
    # the array-API route differentiates twice: d²/dq² of a pose entry, against the Hessian
    x = torch.tensor(_q(chain, ()), requires_grad=True)
    H = torch.autograd.functional.hessian(lambda v: chain.fk(v, backend="numpy")[0, 3], x)
    q0 = x.detach().numpy()
    Jw = chain.hessian(q0, kind="world")  # ∂J_i/∂q_j; row 3 is ∂ṗ_x: the Hessian of T[0, 3]
    ref = Jw[3]
    np.testing.assert_allclose(H.numpy(), ref, atol=1e-8)
    bad = torch.zeros(6, dtype=torch.float64)
    bad[2] = float("nan")
    with pytest.raises(kinchain.KinchainError, match="finite"):
        chain.fk(bad)


# ---------------------------------------------------------------- the compiled torch routes
# Few configurations with a gradient take one compiled pass (`_torch._PoseOne`: poses and a
# private record, contracted by the backward); many take the vectorised FK and Jacobian calls
# (`_torch._Pose`). Both must give the analytic gradient, in every shape and memory layout.
_ROUTES = {"one pass": 10**9, "vectorised": 0}


@pytest.mark.parametrize("route", sorted(_ROUTES))
@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("name", sorted(CHAINS))
def test_both_compiled_routes_give_the_analytic_gradient(name, shape, route, monkeypatch):
    from kinchain.kinematics import _torch

    monkeypatch.setattr(_torch, "_ONE_ROWS", _ROUTES[route])
    chain = CHAINS[name]
    chain._cache.pop("torch", None)  # the row limit is cached per chain
    try:
        q = _q(chain, shape, seed=21)
        W = np.random.default_rng(22).normal(size=(*shape, 4, 4))
        for frame in (None, 2, 0):
            ref = np.einsum("...iab,...ab->...i", _dT_from_jacobian(chain, q, frame), W)
            for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-4)):
                qt = torch.tensor(q, dtype=dtype, requires_grad=True)
                T = chain.fk(qt, frame=frame)
                assert T.dtype == dtype and T.shape == (*shape, 4, 4)
                np.testing.assert_allclose(T.detach().double().numpy(), chain.fk(q, frame=frame),
                                           atol=1e-13 if dtype == torch.float64 else 2e-6)
                (g,) = torch.autograd.grad((T * torch.from_numpy(W).to(dtype)).sum(), qt)
                assert g.dtype == dtype and g.shape == qt.shape
                np.testing.assert_allclose(g.double().numpy(), ref, atol=tol, rtol=0,
                                           err_msg=f"{frame} {dtype}")
    finally:
        chain._cache.pop("torch", None)


def test_one_pass_route_serves_small_batches_and_the_vectorised_one_large():
    from kinchain.kinematics import _torch

    chain = CHAINS["ur5"]
    small = torch.zeros((3, 6), dtype=torch.float64, requires_grad=True)
    large = torch.zeros((_torch._ONE_ROWS + 1, 6), dtype=torch.float64, requires_grad=True)
    assert type(chain.fk(small).grad_fn).__name__ == "_PoseOneBackward"
    assert type(chain.fk(large).grad_fn).__name__ == "_PoseBackward"
    # no gradient wanted: no graph at all
    assert chain.fk(small.detach()).grad_fn is None


@pytest.mark.parametrize("rows", [2, 300])  # the one-pass and the vectorised route
def test_compiled_routes_take_any_memory_layout(rows):
    chain = CHAINS["mimic"]
    q = _q(chain, (rows,), seed=23)
    W = np.random.default_rng(24).normal(size=(rows, 4, 4))
    ref = np.einsum("...iab,...ab->...i", _dT_from_jacobian(chain, q), W)
    Wt = torch.from_numpy(W)
    # a transposed (non-contiguous) q, through a differentiable view
    base = torch.tensor(q.T.copy(), requires_grad=True)
    (g,) = torch.autograd.grad((chain.fk(base.T) * Wt).sum(), base)
    np.testing.assert_allclose(g.numpy().T, ref, atol=1e-12, rtol=0)
    # a q whose memory is not aligned for float64 (torch.frombuffer at an odd byte offset)
    buf = bytearray(1 + q.nbytes)
    buf[1:] = q.tobytes()
    qt = torch.frombuffer(buf, dtype=torch.float64, offset=1).view(rows, chain.dof).requires_grad_(True)
    assert qt.data_ptr() % 8 != 0
    (g,) = torch.autograd.grad((chain.fk(qt) * Wt).sum(), qt)
    np.testing.assert_allclose(g.numpy(), ref, atol=1e-12, rtol=0)
    # a lazily negated q (torch's negative bit): the values, not the memory, count
    x = torch.tensor(-q, requires_grad=True)
    neg = torch._neg_view(x)
    assert neg.is_neg()
    T = chain.fk(neg)
    np.testing.assert_allclose(T.detach().numpy(), chain.fk(q), atol=1e-13)
    (g,) = torch.autograd.grad((T * Wt).sum(), x)
    np.testing.assert_allclose(g.numpy(), -ref, atol=1e-12, rtol=0)
    # gradients that arrive non-contiguous (a transposed upstream) or lazily negated
    qt = torch.tensor(q, requires_grad=True)
    (g,) = torch.autograd.grad((chain.fk(qt).transpose(-1, -2) * Wt.transpose(-1, -2)).sum(), qt)
    np.testing.assert_allclose(g.numpy(), ref, atol=1e-12, rtol=0)
    (g,) = torch.autograd.grad(chain.fk(qt), qt, grad_outputs=torch._neg_view(-Wt))
    np.testing.assert_allclose(g.numpy(), ref, atol=1e-12, rtol=0)


@pytest.mark.parametrize("rows", [2, 300])  # the one-pass and the vectorised route
def test_compiled_routes_take_expanded_inputs_and_gradients(rows):
    """A q broadcast along the batch (stride 0) and an expanded incoming gradient (the
    backward of ``T.sum()``): the gradient of the broadcast row is the sum over the rows."""
    chain = CHAINS["mimic"]
    q0 = _q(chain, (), seed=27)
    base = torch.tensor(q0, requires_grad=True)
    q = base.expand(rows, chain.dof)
    assert q.stride(0) == 0
    T = chain.fk(q)
    np.testing.assert_allclose(T.detach().numpy(), np.broadcast_to(chain.fk(q0), (rows, 4, 4)), atol=1e-13)
    (g,) = torch.autograd.grad(T.sum(), base)  # the incoming gradient: ones, expanded
    ref = rows * _dT_from_jacobian(chain, q0).sum(axis=(-2, -1))
    np.testing.assert_allclose(g.numpy(), ref, atol=1e-11, rtol=0)
    (g32,) = torch.autograd.grad(chain.fk(base.float().expand(rows, chain.dof)).sum(), base)
    assert g32.dtype == torch.float64  # through the differentiable cast
    np.testing.assert_allclose(g32.numpy(), ref, atol=2e-3 * rows, rtol=0)


@pytest.mark.parametrize("rows", [2, 300])
def test_changing_the_pose_in_place_does_not_corrupt_the_gradient(rows):
    """The backward needs the poses: the one-pass route keeps a private copy (the gradient
    stays right), the vectorised one saves the output, so torch refuses a changed one."""
    chain = CHAINS["ur5"]
    q = _q(chain, (rows,), seed=25)
    W = torch.from_numpy(np.random.default_rng(26).normal(size=(rows, 4, 4)))
    qt = torch.tensor(q, requires_grad=True)
    T = chain.fk(qt)
    T.mul_(2.0)
    loss = (T * W).sum()
    if rows <= 128:
        (g,) = torch.autograd.grad(loss, qt)
        ref = 2 * np.einsum("...iab,...ab->...i", _dT_from_jacobian(chain, q), W.numpy())
        np.testing.assert_allclose(g.numpy(), ref, atol=1e-12, rtol=0)
    else:
        with pytest.raises(RuntimeError, match="inplace"):
            torch.autograd.grad(loss, qt)


def test_one_pass_route_refuses_non_finite_q_and_second_derivatives():
    chain = CHAINS["ur5"]
    bad = torch.zeros((2, 6), dtype=torch.float32)
    bad[1, 4] = float("inf")
    with pytest.raises(kinchain.KinchainError, match=r"finite, got inf at index \(1, 4\)"):
        chain.fk(bad.requires_grad_(True))
    qt = torch.zeros(6, dtype=torch.float64, requires_grad=True)
    with pytest.raises(kinchain.KinchainError, match="create_graph"):
        torch.autograd.grad((chain.fk(qt) ** 2).sum(), qt, create_graph=True)
    # an empty batch: empty poses and an empty gradient
    e = torch.zeros((0, 6), dtype=torch.float64, requires_grad=True)
    T = chain.fk(e)
    assert T.shape == (0, 4, 4)
    (g,) = torch.autograd.grad(T.sum(), e)
    assert g.shape == (0, 6)


def test_a_chain_without_joints_on_tensors():
    chain = kinchain.Chain.from_poe(np.zeros((0, 6)), se3.exp([0.1, 0.2, 0.3, 1.0, 2.0, 3.0]))
    for dtype in (torch.float64, torch.float32):
        q = torch.zeros((3, 0), dtype=dtype, requires_grad=True)
        T = chain.fk(q)
        assert T.shape == (3, 4, 4) and T.dtype == dtype
        np.testing.assert_allclose(T.detach().double().numpy()[1], chain.home, atol=1e-6)
        assert chain.jacobian(q).shape == (3, 6, 0)


@pytest.mark.parametrize("rows", [2, 200])  # the one-pass and the vectorised route
def test_compiled_routes_pass_torch_gradcheck_and_reuse_their_graph(rows):
    chain = CHAINS["mixed"]
    qt = torch.tensor(_q(chain, (rows,), seed=27), requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: chain.fk(x), (qt,), eps=1e-6, atol=1e-7)
    assert torch.autograd.gradcheck(lambda x: chain.fk(x, frame=2), (qt,), eps=1e-6, atol=1e-7)
    T = chain.fk(qt)
    (g1,) = torch.autograd.grad(T.sum(), qt, retain_graph=True)
    (g2,) = torch.autograd.grad(T.sum(), qt)
    assert torch.equal(g1, g2)
