"""kinchain on torch tensors against pytorch_kinematics, side by side in one run.

For each robot, dtype (float32, float64) and batch (1, 1e3, 1e5): FK of the tip, the tip's
world-aligned Jacobian (``[ω; ṗ]``, pytorch_kinematics' own ``jacobian``: like for like), the
space Jacobian (``[ω_s; v_s]``; for pytorch_kinematics its world-aligned Jacobian and tip pose,
shifted to the origin ``v_s = ṗ + p × ω``), and FK + backward of a loss on the tip pose
(``(T * W).sum()``, W fixed), for

- kinchain, default path (CPU tensors through the compiled kernels, analytic backward),
- kinchain, ``backend="numpy"`` (the pure array-API torch code: what runs on a GPU, under
  ``torch.compile`` and ``torch.func``),
- pytorch_kinematics (built from a URDF of the same kinematics, as in bench_fk.py),
- and beside them kinchain on JAX arrays under ``jax.jit`` (single-call latency of the
  compiled function, the array-API path; the gradient by ``jax.grad``).

Robots: built-in names (their kinematics written out as a URDF for pytorch_kinematics), and
``kinova`` (default third robot): the Kinova Jaco 2 arm (j2s6s200, 6 DOF) of the
``example-robot-data`` package, a URDF arm that is not a built-in, read by kinchain's URDF
reader and by pytorch_kinematics' ``build_serial_chain_from_urdf`` from the same file, base
to ``j2s6s200_end_effector`` (a stand-in for an arbitrary user URDF).

Times are the best of several repeats (µs per call), kinchain's, pytorch_kinematics' and torch's
own loss + backward taken in interleaved rounds (the same machine state for all), JAX's after
them (its thread pool spins on after a call and slowed the next one in the rounds).
``--device cuda`` runs the same on a GPU (kinchain then takes its array-API path). ``--write``
appends the tables to bench/RESULTS.md between the ``bench_autodiff`` markers (replacing an
earlier run's section).

``kinchain``'s torch extension is built first (``kinchain torch-extension build``; ~20-60 s
once, then found built); ``--no-extension`` leaves it out. The FK + backward rows of up to 128
configurations also time kinchain without it, in the same interleaved rounds. ``--robots``
takes built-in names, the keys of `URDF_ARMS`, and ``PATH.urdf:TIP`` for any URDF arm.

    python bench/bench_autodiff.py [--robots ur5 panda kinova arm.urdf:tool0] [--device cpu] [--write]
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import importlib.metadata
import io
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import torch
from bench_fk import machine, urdf_text

import kinchain

BATCHES = (1, 1000, 100_000)
BUDGET_S = 0.4  # per measurement
#: URDF arms of the example-robot-data package: name -> (file under its robots/ folder, tip link)
URDF_ARMS = {
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    # (more stand-ins for a user's URDF, by --robots: none of them is a built-in)
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "tool0"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
    "z1": ("z1_description/urdf/z1.urdf", "link06"),
}


def robot(name: str) -> tuple[kinchain.Chain, bytes, str]:
    """(kinchain's chain, the URDF text for pytorch_kinematics, its tip link) of `name`: a
    built-in, a key of `URDF_ARMS`, or ``PATH.urdf:TIP`` (any URDF arm, base to link TIP)."""
    if ".urdf:" in name:
        file, tip = name.rsplit(":", 1)
        return kinchain.load(file, tip=tip), Path(file).read_bytes(), tip
    if name not in URDF_ARMS:
        chain = kinchain.load(name)
        return chain, urdf_text(chain).encode(), "tool"
    rel, tip = URDF_ARMS[name]
    dist = importlib.metadata.distribution("example-robot-data")
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))) / rel
    return kinchain.load(path, tip=tip), path.read_bytes(), tip


def pk_chain(pk, text: bytes, tip: str, dtype, device):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return pk.build_serial_chain_from_urdf(text, tip).to(dtype=dtype, device=device)  # it prints unknown tags


def best_time(f, sync, budget: float = BUDGET_S, min_reps: int = 3, warm: bool = True) -> float:
    if warm:
        f()
        sync()
    t0 = time.perf_counter()
    f()
    sync()
    first = time.perf_counter() - t0
    # many tries of the fast calls: the stalls of a shared machine drop out of the best
    reps = int(max(min_reps, min(2000, budget / max(first, 1e-7))))
    best = first
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        sync()
        best = min(best, time.perf_counter() - t0)
    return best * 1e6


ROUNDS = 4
#: rounds for calls of a few ms or less: this shared machine runs in phases of ~1-3 s in which
#: every call is ~1.4x slower (measured 2026-12-21: a 40 µs FK + backward at 58 µs, torch's
#: 30 µs loss + backward at 44 µs); with 4 windows of 0.1 s a function could draw slow phases
#: only while the next one drew a fast one, and a ratio moved by that much. 16 windows of
#: 0.1 s spread each function over the phases (the best of each then comes from a fast one).
ROUNDS_FAST = 16


def best_times(fs: list, syncs: list) -> list[float]:
    """`best_time` of each function, their repeats taken in interleaved rounds (A B C A B C
    ...), so that the load of a shared machine falls on all of them alike and the ratios compare
    like with like: `ROUNDS_FAST` rounds of `BUDGET_S` / 4 each where every call takes under 5 ms,
    else `ROUNDS` rounds of `BUDGET_S` / `ROUNDS`; None entries give NaN."""
    best = [float("inf") if f is not None else float("nan") for f in fs]
    first = []
    for f, sync in zip(fs, syncs, strict=True):  # warm-up, and the call's cost
        if f is not None:
            f()
            sync()
            t0 = time.perf_counter()
            f()
            sync()
            first.append(time.perf_counter() - t0)
    fast = max(first, default=0.0) < 5e-3
    rounds = ROUNDS_FAST if fast else ROUNDS
    for _ in range(rounds):
        for i, (f, sync) in enumerate(zip(fs, syncs, strict=True)):
            if f is not None:  # the slow calls (1e5 rows) once a round: as many as before in all
                best[i] = min(best[i], best_time(f, sync, BUDGET_S / ROUNDS, 0, warm=False))
    return best


def run(robots: list[str], device: str, batches: tuple[int, ...] = BATCHES) -> tuple[list[str], list[tuple]]:
    import pytorch_kinematics as pk

    from kinchain.kinematics import _torch  # here: it loads the torch extension that main() built

    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    rows = []
    for name in robots:
        chain, text, tip = robot(name)
        for dtype in (torch.float32, torch.float64):
            pkc = pk_chain(pk, text, tip, dtype, device)
            rng = np.random.default_rng(0)
            for B in batches:
                q = torch.as_tensor(rng.uniform(-np.pi, np.pi, (B, chain.dof)), dtype=dtype, device=device)
                W = torch.as_tensor(rng.normal(size=(B, 4, 4)), dtype=dtype, device=device)
                # the same poses, or the comparison means nothing
                with torch.no_grad():
                    Tk = chain.fk(q).cpu().double().numpy()
                    Tp = pkc.forward_kinematics(q).get_matrix().cpu().double().numpy()
                # pytorch_kinematics parses the URDF's constant frames in float32 (~1e-7), then casts
                tol = 1e-4 if dtype == torch.float32 else 1e-5
                assert np.abs(Tk - Tp).max() < tol, (name, dtype, np.abs(Tk - Tp).max())

                def k_fk(backend=None, chain=chain, q=q):
                    with torch.no_grad():
                        chain.fk(q, backend=backend)

                def k_jac(backend=None, chain=chain, q=q):
                    with torch.no_grad():
                        chain.jacobian(q, kind="world", backend=backend)

                def k_jac_s(backend=None, chain=chain, q=q):
                    with torch.no_grad():
                        chain.jacobian(q, kind="space", backend=backend)

                def k_bwd(backend=None, chain=chain, q=q, W=W):
                    x = q.detach().requires_grad_(True)
                    (chain.fk(x, backend=backend) * W).sum().backward()

                def k_bwd_py(chain=chain, q=q, W=W):  # the same without the torch extension
                    node = _torch._NODE
                    _torch._NODE = None
                    try:
                        k_bwd(chain=chain, q=q, W=W)
                    finally:
                        _torch._NODE = node

                def p_fk(pkc=pkc, q=q):
                    with torch.no_grad():
                        pkc.forward_kinematics(q).get_matrix()

                def p_jac(pkc=pkc, q=q):
                    with torch.no_grad():
                        pkc.jacobian(q)

                def p_jac_s(pkc=pkc, q=q):
                    with torch.no_grad():
                        J, T = pkc.jacobian(q, ret_eef_pose=True)
                        p = T[:, :3, 3]
                        torch.cat([J[:, 3:], J[:, :3] + torch.linalg.cross(p[:, :, None].expand_as(J[:, 3:]),
                                                                          J[:, 3:], dim=1)], dim=1)

                with torch.no_grad():  # the same Jacobians, or the comparison means nothing
                    Jk = chain.jacobian(q, kind="world").cpu().double().numpy()
                    Jp = pkc.jacobian(q).cpu().double().numpy()
                    assert np.abs(Jk - np.concatenate([Jp[:, 3:], Jp[:, :3]], axis=1)).max() < 10 * tol, name

                def p_bwd(pkc=pkc, q=q, W=W):
                    x = q.detach().requires_grad_(True)
                    (pkc.forward_kinematics(x).get_matrix() * W).sum().backward()

                T0 = torch.as_tensor(Tk, dtype=dtype, device=device)

                def floor(T0=T0, W=W):  # the loss and its backward alone, on a leaf pose: torch's own share
                    x = T0.detach().requires_grad_(True)
                    (x * W).sum().backward()

                jx = jax_calls(chain, q.cpu().numpy(), W.cpu().numpy()) if device == "cpu" else {}
                for op, kf, pf in (("FK", k_fk, p_fk), ("Jacobian (world-aligned)", k_jac, p_jac),
                                   ("Jacobian (space)", k_jac_s, p_jac_s), ("FK+backward", k_bwd, p_bwd)):
                    bwd = op == "FK+backward"
                    tk, tp, tf, tn = best_times(
                        [kf, pf, floor if bwd else None,
                         k_bwd_py if bwd and _torch._NODE is not None and B <= 128 else None],
                        [sync, sync, sync, sync])
                    # JAX apart, after the others: its CPU thread pool keeps spinning for a while after
                    # each call, and in the rounds it slowed whichever call came next (up to 2x a
                    # 40 µs kinchain call on this 2-core machine)
                    tj = best_time(jx[op], lambda: None) if op in jx else float("nan")
                    tx = best_time(lambda kf=kf: kf("numpy"), sync)  # far slower: apart, once
                    rows.append((name, str(dtype).replace("torch.", ""), B, op, tk, tx, tp, tf, tj, tn))
                    print(f"{name:6s} {rows[-1][1]:8s} {B:>7d} {op:12s} kinchain {tk:12.1f} µs  "
                          f"array-API {tx:12.1f} µs  pytorch_kinematics {tp:12.1f} µs  ratio {tp / tk:8.1f}x",
                          flush=True)
    return machine(), rows


def jax_calls(chain, q: np.ndarray, W: np.ndarray) -> dict:
    """The four operations on JAX arrays, each a `jax.jit`-compiled function (compiled here,
    so that the timing is a call's latency), keyed as the table's rows; {} without JAX."""
    try:
        import jax
        import jax.numpy as jnp
    except ImportError:
        return {}
    jax.config.update("jax_enable_x64", True)
    qj, Wj = jnp.asarray(q), jnp.asarray(W)
    fns = {
        "FK": jax.jit(lambda x: chain.fk(x)),
        "Jacobian (world-aligned)": jax.jit(lambda x: chain.jacobian(x, kind="world")),
        "Jacobian (space)": jax.jit(lambda x: chain.jacobian(x, kind="space")),
        "FK+backward": jax.jit(jax.grad(lambda x: (chain.fk(x) * Wj).sum())),
    }
    out = {}
    for op, f in fns.items():
        f(qj).block_until_ready()  # compile outside the timing
        out[op] = lambda f=f: f(qj).block_until_ready()
    return out


def derivative_rows(robots: list[str], batches: tuple[int, ...] = BATCHES) -> list[tuple]:
    """Hessian and J̇ of the tip (numpy on the compiled space Jacobian) against a pinocchio
    loop (computeJointKinematicHessians / computeJointJacobiansTimeVariation per configuration),
    float64; pinocchio's time is per configuration times the batch."""
    import pinocchio as pin

    out = []
    for name in robots:
        chain = robot(name)[0]
        model = pin.buildModelFromXML(urdf_text(chain))  # the same kinematics, tip frame "tool"
        data = model.createData()
        fid = model.getFrameId("tool")
        jid = model.frames[fid].parentJoint
        rng = np.random.default_rng(1)
        for B in batches:
            Q = rng.uniform(-np.pi, np.pi, (B, chain.dof))
            Qd = rng.normal(size=(B, chain.dof))
            sub = min(B, 200)

            def pin_h(Q=Q, sub=sub, model=model, data=data, jid=jid):
                for q in Q[:sub]:
                    pin.computeJointKinematicHessians(model, data, q)
                    pin.getJointKinematicHessian(model, data, jid, pin.WORLD)

            def pin_d(Q=Q, Qd=Qd, sub=sub, model=model, data=data, fid=fid):
                for q, v in zip(Q[:sub], Qd[:sub], strict=True):
                    pin.computeJointJacobiansTimeVariation(model, data, q, v)
                    pin.getFrameJacobianTimeVariation(model, data, fid, pin.WORLD)

            th = best_time(lambda Q=Q, chain=chain: chain.hessian(Q), lambda: None)
            tph = best_time(pin_h, lambda: None) * B / sub
            td = best_time(lambda Q=Q, Qd=Qd, chain=chain: chain.jacobian_dot(Q, Qd), lambda: None)
            tpd = best_time(pin_d, lambda: None) * B / sub
            out.append((name, B, th, tph, td, tpd))
            print(f"{name:6s} {B:>7d} hessian {th:12.1f} µs (pinocchio loop {tph:12.1f})  "
                  f"jdot {td:12.1f} µs (pinocchio loop {tpd:12.1f})", flush=True)
    return out


ROBOTS_LINE = ("Robots: the built-ins written out as a URDF of the same kinematics for pytorch_kinematics, "
               "and *kinova*, the Kinova Jaco 2 URDF (j2s6s200) of example-robot-data, not a built-in, read by "
               "kinchain's URDF reader and by pytorch_kinematics' `build_serial_chain_from_urdf` from the same file.")
NOTES = (
    "*FK+backward at batch 1* is bounded by torch, not by the kernels. Counted with callgrind "
    "(instructions per call, UR5, float64, 2026-12-21): torch's loss and backward on a fixed pose (the "
    "column beside) 179k; kinchain with the torch extension's native node 227k, with the Python node "
    "268k; pytorch_kinematics 2,610k. A Python `torch.autograd.Function` that does nothing already adds "
    "57k to torch's 179k, so no Python-defined node passes ~11x here; in time the native node gains more "
    "than the instructions say (no GIL taken in the backward). The world-aligned Jacobian of a tensor is "
    "one pass of the vectorised kernel at every batch size (the space columns moved to the frame's origin "
    "in the kernel)."
)


def markdown(info: list[str], rows: list[tuple], device: str, wall: float, load: tuple,
             drows: list[tuple] | None = None) -> str:
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    out = ["<!-- bench_autodiff:start -->", "", "## kinchain on torch tensors vs pytorch_kinematics "
           "(bench/bench_autodiff.py)", "", f"Run {now}, device `{device}`. Machine:", ""]
    out += [f"- {x}" for x in info]
    out += ["", f"Command: `python bench/bench_autodiff.py {' '.join(sys.argv[1:])}`. {ROBOTS_LINE}"]
    out += ["", "µs per call, best of several repeats (kinchain, pytorch_kinematics and torch's loss + backward "
            "in interleaved rounds, JAX after them). *kinchain*: the default path (compiled kernels on "
            "the tensor's memory, analytic backward; FK with a gradient of up to 128 configurations as the "
            "native autograd node of the torch extension, `kinchain torch-extension build`, where it is built; "
            "*without the extension*: the same kernels in a Python `torch.autograd.Function`); "
            "*array API*: `backend=\"numpy\"`, the pure torch code "
            "(GPU, `torch.compile`, `torch.func`). Ratio = pytorch_kinematics / kinchain. *JAX jit*: kinchain "
            "on JAX arrays, one call of the `jax.jit`-compiled function (compiled beforehand; FK+backward is "
            "`jax.grad` of the loss).", "",
            "| robot | dtype | batch | operation | kinchain µs | array API µs | pytorch_kinematics µs | ratio "
            "| kinchain without the extension µs (ratio) | torch's loss + backward alone µs | JAX jit µs |",
            "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, dt, B, op, tk, tx, tp, tf, tj, tn in rows:
        fl = "" if tf != tf else f"{tf:,.1f}"
        jl = "" if tj != tj else f"{tj:,.1f}"
        nl = "" if tn != tn else f"{tn:,.1f} ({tp / tn:,.1f}x)"
        out.append(f"| {name} | {dt} | {B:,} | {op} | {tk:,.1f} | {tx:,.1f} | {tp:,.1f} | {tp / tk:,.1f}x "
                   f"| {nl} | {fl} | {jl} |")
    ratios = [r[6] / r[4] for r in rows]
    out += ["", NOTES]
    if drows:
        out += ["", "Kinematic Hessian and J̇ of the tip (space form, float64; the compiled space Jacobian "
                "and FK, then the compiled `jderiv` loop, from Python) against a pinocchio loop "
                "(per-configuration time x batch, measured on up to 200 configurations):", "",
                "| robot | batch | `hessian` µs | pinocchio Hessian loop µs | `jacobian_dot` µs | "
                "pinocchio J̇ loop µs |", "|---|---:|---:|---:|---:|---:|"]
        out += [f"| {n} | {B:,} | {a:,.1f} | {b:,.1f} | {c:,.1f} | {d:,.1f} |" for n, B, a, b, c, d in drows]
    out += ["", f"Smallest ratio {min(ratios):.1f}x, largest {max(ratios):.1f}x. Load average before / after: "
            f"{load[0]:.2f} / {load[1]:.2f} (the machine is shared). Wall time {wall:.0f} s.", "",
            "<!-- bench_autodiff:end -->", ""]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="+", default=["ur5", "panda", "kinova"])
    ap.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    ap.add_argument("--write", action="store_true", help="append the tables to bench/RESULTS.md")
    ap.add_argument("--batches", nargs="+", type=int, default=list(BATCHES), help="batch sizes (default 1 1000 100000)")
    ap.add_argument("--threads", type=int, default=1,
                    help="threads for torch's intra-op pool and for kinchain's kernels alike (default 1: "
                         "on a shared 2-core machine torch's pool spins against other work, 5x slower)")
    ap.add_argument("--no-extension", action="store_true",
                    help="leave kinchain's torch extension unbuilt and unused (the Python node serves FK + backward)")
    args = ap.parse_args()
    if args.no_extension:
        os.environ["KINCHAIN_TORCH_EXTENSION"] = "0"
    elif os.environ.get("KINCHAIN_TORCH_EXTENSION", "") != "0":
        from kinchain.kinematics import torch_extension

        tb = time.time()
        built = torch_extension.library_path().is_file()
        path = torch_extension.build()  # once per torch version; then loaded by kinchain itself
        print(f"torch extension: {path} ({'built before' if built else f'built in {time.time() - tb:.0f} s'})")
    torch.set_num_threads(args.threads)
    os.environ["KINCHAIN_NUM_THREADS"] = str(args.threads)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit("bench_autodiff: --device cuda, but torch sees no CUDA device")
    l0 = os.getloadavg()[0]
    t0 = time.time()
    info, rows = run(args.robots, args.device, tuple(args.batches))
    info.append(f"threads: torch.set_num_threads({args.threads}), KINCHAIN_NUM_THREADS={args.threads}")
    from kinchain.kinematics import _torch

    info.append("kinchain's torch extension: " + ("loaded" if _torch._NODE is not None else "not used"))
    drows = derivative_rows(args.robots, tuple(args.batches)) if args.device == "cpu" else None
    text = markdown(info, rows, args.device, time.time() - t0, (l0, os.getloadavg()[0]), drows)
    print(text)
    if args.write:
        path = Path(__file__).parent / "RESULTS.md"
        old = path.read_text()
        if "<!-- bench_autodiff:start -->" in old:
            head, rest = old.split("<!-- bench_autodiff:start -->", 1)
            old = head + rest.split("<!-- bench_autodiff:end -->", 1)[1].lstrip("\n")
        tmp = path.with_suffix(".md.tmp")
        tmp.write_text(old.rstrip("\n") + "\n\n" + text)
        tmp.replace(path)


if __name__ == "__main__":
    main()
