"""The optional torch extension (`kinchain.kinematics.torch_extension`): a native autograd node
for FK with a gradient at small batches, built once for the module (~20 s, in a folder of the
test run; or taken from this machine's cache where it is built for these sources and this
torch) and checked against the Python node (`_torch._PoseOne`) that serves the same
calls without it: the same poses and gradients bit for bit (both call the same C passes), the
same errors, the same fall-backs; and the rules of building and loading it."""

from __future__ import annotations

import os
import shutil
import zlib

import numpy as np
import pytest

import kinchain
from kinchain import KinchainError, se3

torch = pytest.importorskip("torch")
pytest.importorskip("kinchain.kinematics._ckernels")  # the node calls the compiled kernels

from kinchain.kinematics import _torch, torch_extension  # noqa: E402

pytestmark = pytest.mark.xdist_group("torch_extension")  # one worker builds it, once

NODE_NAME = "kinchain::FkPoseBackward"


def _compiler_available() -> bool:
    return shutil.which(os.environ.get("CXX") or "c++") is not None


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(the loaded module, its path, the cache folder) of the extension: the one this machine's
    cache holds for these sources and this torch (built by ``kinchain torch-extension build``
    or the benchmark: the same `build` of the same files), else one compiled here into a folder
    of this test run (~20 s). Nothing here writes to this machine's cache."""
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("KINCHAIN_CACHE_DIR", raising=False)
        try:
            mod, path, cache = torch_extension._load(enabled=True), torch_extension.library_path(), None
        except KinchainError:  # no cache folder here
            mod = None
        if mod is not None:
            cache = path.parents[2]  # <cache>/torch-extension/<key>/<library>
            mp.setenv("KINCHAIN_CACHE_DIR", str(cache))
            assert torch_extension.library_path() == path
            yield mod, path, cache
            return
    if not _compiler_available():  # a failure in CI (KINCHAIN_REQUIRE_ALL), where one is installed
        pytest.skip("no C++ compiler ($CXX or c++) to build the torch extension")
    cache = tmp_path_factory.mktemp("kinchain-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("KINCHAIN_CACHE_DIR", str(cache))
        path = torch_extension.build()
        mod = torch_extension._load(enabled=True)
        assert mod is not None
        yield mod, path, cache


@pytest.fixture
def node(built, monkeypatch):
    """The native node serves `Chain.fk` on tensors for the test."""
    monkeypatch.setattr(_torch, "_NODE", built[0])
    return built[0]


def _chains() -> dict[str, kinchain.Chain]:
    ur5 = kinchain.load("ur5")
    A = np.zeros((6, 5))
    A[:5, :5] = np.eye(5)
    A[5, 1] = -0.5
    mixed = kinchain.Chain.from_poe(  # a prismatic joint, non-unit screw, arbitrary home
        [[0, 0, 1, 0, 0, 0], [0, 0, 0, 0.6, 0, 0.8], [1, 0, 0, 0, 0.3, -0.2]],
        se3.exp([0.1, -0.2, 0.3, 0.4, 0.5, 0.6]),
    )
    return {"ur5": ur5, "panda": kinchain.load("panda"), "rrprrr": kinchain.load("rrprrr"), "mixed": mixed,
            "mimic": ur5._replace(coupling=A, coupling_offset=np.array([0, 0, 0, 0, 0, 0.2]))}


CHAINS = _chains()


def _fk_and_grad(chain, base, make, loss, *, native, monkeypatch, frame=None):
    """(T, dL/d(base), the name of T's grad_fn) for q = make(base leaf), the node on or off."""
    monkeypatch.setattr(_torch, "_NODE", native)
    leaf = base.detach().clone().requires_grad_(base.requires_grad)
    T = chain.fk(make(leaf), frame=frame)
    name = T.grad_fn.name() if T.grad_fn is not None else None
    if leaf.requires_grad:
        loss(T).backward()
    return T.detach(), leaf.grad, name


def _same(chain, base, monkeypatch, built, *, make=lambda q: q, loss=None, frame=None):
    """Both routes on q = make(base): bit-equal poses and gradients; returns the grad_fn's name
    on the native route."""
    q = make(base)
    W = torch.as_tensor(np.random.default_rng(1).normal(size=(*q.shape[:-1], 4, 4)), dtype=q.dtype)
    loss = loss or (lambda T: (T * W).sum())
    Tn, gn, name = _fk_and_grad(chain, base, make, loss, native=built[0], monkeypatch=monkeypatch, frame=frame)
    Tp, gp, name_p = _fk_and_grad(chain, base, make, loss, native=None, monkeypatch=monkeypatch, frame=frame)
    assert name_p is None or name_p != NODE_NAME
    assert Tn.dtype == Tp.dtype == q.dtype and Tn.shape == Tp.shape == (*q.shape[:-1], 4, 4)
    assert torch.equal(Tn, Tp)
    if gp is None:
        assert gn is None
    else:
        assert gn.dtype == gp.dtype == base.dtype and gn.shape == base.shape
        assert torch.equal(gn, gp)
    return name


@pytest.mark.parametrize("robot", sorted(CHAINS))
@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("shape", [(1,), (), (2, 3), (128,)])
def test_native_node_equals_python_node(built, monkeypatch, robot, dtype, shape):
    chain = CHAINS[robot]
    rng = np.random.default_rng(zlib.crc32(f"{robot}{shape}".encode()))  # the same q in every run
    q = torch.as_tensor(rng.uniform(-np.pi, np.pi, (*shape, chain.dof)), dtype=getattr(torch, dtype))
    assert _same(chain, q.requires_grad_(True), monkeypatch, built) == NODE_NAME


def test_native_gradient_matches_finite_differences(node):
    chain = CHAINS["mixed"]
    q = torch.tensor([[0.3, -0.7, 1.1], [np.pi, 0.0, -np.pi]], dtype=torch.float64, requires_grad=True)
    assert chain.fk(q).grad_fn.name() == NODE_NAME
    assert torch.autograd.gradcheck(lambda x: chain.fk(x), (q,), eps=1e-6, atol=1e-8)


def test_native_node_frames(built, monkeypatch):
    chain = CHAINS["panda"]
    q = torch.rand(2, chain.dof, dtype=torch.float64, requires_grad=True)
    for frame in range(len(chain.frame_names)):
        assert _same(chain, q, monkeypatch, built, frame=frame) == NODE_NAME


@pytest.mark.parametrize(
    ("rows", "cols", "make", "grad"),
    [
        pytest.param(129, 6, lambda q: q, True, id="129 rows: the vectorised kernels"),
        pytest.param(2, 12, lambda q: q[..., ::2], True, id="not contiguous"),
        pytest.param(2, 6, lambda q: torch._neg_view(q), True, id="a lazily negated view"),
        pytest.param(2, 6, lambda q: q, False, id="no gradient"),
    ],
)
def test_tensors_the_node_leaves_to_the_python_path(built, monkeypatch, rows, cols, make, grad):
    base = torch.as_tensor(np.random.default_rng(2).uniform(-3, 3, (rows, cols))).requires_grad_(grad)
    name = _same(CHAINS["ur5"], base, monkeypatch, built, make=make)
    assert name != NODE_NAME


class _Sub(torch.Tensor):
    pass


def test_subclass_and_no_grad_mode_take_the_python_path(built, monkeypatch):
    # a subclass may mean something else by its operations: the node takes torch.Tensor only
    base = torch.rand(1, 6, dtype=torch.float64).as_subclass(_Sub).requires_grad_(True)
    assert _same(CHAINS["ur5"], base, monkeypatch, built) != NODE_NAME
    monkeypatch.setattr(_torch, "_NODE", built[0])
    with torch.no_grad():
        assert CHAINS["ur5"].fk(torch.rand(1, 6, requires_grad=True, dtype=torch.float64)).grad_fn is None


@pytest.mark.parametrize(
    "loss",
    [
        pytest.param(lambda T: (T.transpose(-1, -2) * torch.arange(16.0).reshape(4, 4)).sum(), id="G transposed"),
        pytest.param(lambda T: T.sum(), id="G expanded (stride 0)"),
        pytest.param(lambda T: (T.double() ** 2).sum(), id="G cast from float64"),
        pytest.param(lambda T: T[..., :3, 3].norm(), id="G of the position only"),
    ],
)
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_incoming_gradients_of_any_layout(built, monkeypatch, loss, dtype):
    chain = CHAINS["panda"]
    q = torch.as_tensor(np.random.default_rng(3).uniform(-2, 2, (3, 7)), dtype=getattr(torch, dtype))
    assert _same(chain, q.requires_grad_(True), monkeypatch, built, loss=loss) == NODE_NAME


def test_errors_are_the_python_paths(built, monkeypatch):
    chain = CHAINS["ur5"]
    q = torch.tensor([[0.0, 0.1, np.nan, 0.0, 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    messages = []
    for native in (built[0], None):
        monkeypatch.setattr(_torch, "_NODE", native)
        with pytest.raises(KinchainError, match="finite") as e:
            chain.fk(q)
        messages.append(str(e.value))
        x = torch.rand(1, 6, dtype=torch.float64, requires_grad=True)
        T = chain.fk(x)
        with pytest.raises(KinchainError, match="create_graph"):
            torch.autograd.grad((T * T).sum(), x, create_graph=True)
        with pytest.raises(KinchainError, match=r"expected `q` with shape \(\.\.\., 6\)"):
            chain.fk(torch.rand(1, 5, dtype=torch.float64, requires_grad=True))
    assert messages[0] == messages[1]


def test_retained_graph_and_repeated_backward(node):
    chain = CHAINS["ur5"]
    q = torch.rand(2, 6, dtype=torch.float64, requires_grad=True)
    T = chain.fk(q)
    assert T.grad_fn.name() == NODE_NAME
    loss = (T * T).sum()
    loss.backward(retain_graph=True)
    g1 = q.grad.clone()
    loss.backward()
    assert torch.equal(q.grad, 2 * g1)
    # a non-leaf q: the gradient flows on through q's own graph
    p = torch.rand(2, 6, dtype=torch.float64, requires_grad=True)
    chain.fk(p * 2.0).sum().backward()
    x = (p * 2.0).detach().requires_grad_(True)
    chain.fk(x).sum().backward()
    assert torch.equal(p.grad, 2.0 * x.grad)


def test_load_rules(built, monkeypatch, tmp_path):
    _, path, cache = built
    monkeypatch.setenv("KINCHAIN_CACHE_DIR", str(cache))
    assert torch_extension.library_path() == path
    assert torch_extension._load(enabled=False) is None
    monkeypatch.setenv("KINCHAIN_TORCH_EXTENSION", "0")
    assert torch_extension._load() is None and torch_extension.status()["disabled"]
    monkeypatch.setenv("KINCHAIN_TORCH_EXTENSION", "1")
    assert torch_extension._load() is not None
    # another cache: not built there, nothing loads and nothing warns
    other = tmp_path / "other"
    monkeypatch.setenv("KINCHAIN_CACHE_DIR", str(other))
    assert not torch_extension.status()["built"] and torch_extension._load() is None
    # a library that others may write to is not loaded (loading it runs its code)
    target = torch_extension.library_path()
    target.parent.mkdir(parents=True)
    shutil.copy(path, target)
    os.chmod(target, 0o775)
    with pytest.warns(UserWarning, match="writable by others"):
        assert torch_extension._load() is None
    os.chmod(target, 0o755)
    os.chmod(target.parent, 0o777)
    with pytest.warns(UserWarning, match="writable by others"):
        assert torch_extension._load() is None
    os.chmod(target.parent, 0o700)
    # a broken file: a warning that says how to rebuild, and the Python node
    target.write_bytes(b"not a shared library")
    with pytest.warns(UserWarning, match="torch-extension build"):
        assert torch_extension._load() is None


def test_library_name_follows_torch_and_sources(built, monkeypatch):
    monkeypatch.setenv("KINCHAIN_CACHE_DIR", str(built[2]))
    a = torch_extension.library_path()
    monkeypatch.setattr(torch, "__version__", torch.__version__ + ".other")
    b = torch_extension.library_path()
    assert a != b and a.parent.parent == b.parent.parent


def test_build_errors(built, monkeypatch, tmp_path):
    monkeypatch.setenv("KINCHAIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    with pytest.raises(KinchainError, match="C\\+\\+ compiler"):
        torch_extension.build()
    failing = shutil.which("false")
    assert failing is not None
    monkeypatch.setenv("CXX", failing)
    with pytest.raises(KinchainError, match=r"did not compile.*build\.log"):
        torch_extension.build(force=True)
    target = torch_extension.library_path()
    assert not target.exists() and (target.parent / "build.log").is_file()
    assert [p.name for p in target.parent.iterdir()] == ["build.log"]  # no temporary file left
    # built already: no compile (CXX is still the failing one)
    monkeypatch.setenv("KINCHAIN_CACHE_DIR", str(built[2]))
    assert torch_extension.build() == built[1]


def test_cli(built, monkeypatch, capsys):
    from kinchain.cli import main

    monkeypatch.setenv("KINCHAIN_CACHE_DIR", str(built[2]))
    assert main(["torch-extension", "build"]) == 0
    assert str(built[1]) in capsys.readouterr().out
    assert main(["torch-extension", "status"]) == 0
    out = capsys.readouterr().out
    assert f"path: {built[1]}" in out and "built: True" in out and "disabled: True" in out


def test_compiler_and_transforms_step_around_the_node(built, monkeypatch):
    # torch.compile traces the array-API code (a call of the node would be a graph break, which
    # fullgraph refuses), and torch.func transforms take it too: the same values as without
    # the node, and no recompile at the second call
    chain = CHAINS["mixed"]
    q = torch.as_tensor(np.random.default_rng(4).uniform(-2, 2, (3, 3)))
    monkeypatch.setattr(_torch, "_NODE", built[0])
    f = torch.compile(lambda x: chain.fk(x), backend="eager", dynamic=False, fullgraph=True)
    x = q.clone().requires_grad_(True)
    T = f(x)
    assert T.grad_fn is None or T.grad_fn.name() != NODE_NAME
    with torch._dynamo.config.patch(error_on_recompile=True):
        T2 = f(q.flip(0).contiguous().requires_grad_(True))
    (g,) = torch.autograd.grad(T.sum(), x)
    grad = torch.func.grad(lambda y: chain.fk(y).sum())(q)
    jac = torch.func.vmap(torch.func.jacrev(lambda y: chain.fk(y)))(q)
    monkeypatch.setattr(_torch, "_NODE", None)
    y = q.clone().requires_grad_(True)
    (g_ref,) = torch.autograd.grad(chain.fk(y).sum(), y)
    torch.testing.assert_close(T.detach(), chain.fk(q), rtol=0, atol=1e-13)
    torch.testing.assert_close(T2.detach(), chain.fk(q.flip(0).contiguous()), rtol=0, atol=1e-13)
    torch.testing.assert_close(g, g_ref, rtol=0, atol=1e-12)
    torch.testing.assert_close(grad, g_ref, rtol=0, atol=1e-12)
    torch.testing.assert_close(jac.sum(dim=(1, 2)), g_ref, rtol=0, atol=1e-12)


def test_nothing_to_load_is_quiet(monkeypatch, tmp_path, recwarn):
    # no sources beside the module (an install without them) or no cache folder: no library can
    # have been built, so kinchain uses the Python node without a word
    monkeypatch.setenv("KINCHAIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(torch_extension, "_SOURCES", (tmp_path / "missing.cpp",))
    assert torch_extension._load(enabled=True) is None
    monkeypatch.undo()
    monkeypatch.delenv("KINCHAIN_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(torch_extension.Path, "home", staticmethod(no_home))
    assert torch_extension._load(enabled=True) is None
    with pytest.raises(KinchainError, match="KINCHAIN_CACHE_DIR"):
        torch_extension.library_path()
    assert not [w for w in recwarn if "torch extension" in str(w.message)]


@pytest.mark.parametrize("action", ["status", "build"])
def test_cli_without_torch_is_one_line(action, tmp_path):
    # a fresh process in which torch cannot be imported: one line on stderr, exit 2, no traceback
    import subprocess
    import sys

    code = ("import sys; sys.modules['torch'] = None\n"
            "from kinchain.cli import main\n"
            f"sys.exit(main(['torch-extension', '{action}']))\n")
    env = {**os.environ, "KINCHAIN_CACHE_DIR": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "needs torch" in proc.stderr and "kinchain[torch]" in proc.stderr
    assert not any(tmp_path.iterdir())
