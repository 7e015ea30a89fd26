"""Side-by-side benchmark: kinchain's FK and Jacobians against the established libraries.

Installs nothing. Each anchor is used when it imports (``pip install -e '.[bench]'``):
pinocchio (``pin``), Robotics Toolbox for Python (``roboticstoolbox-python``) and
``pytorch-kinematics`` (with a CPU torch). Every contender gets the same random
configurations in the same process; contenders are run alternately, several repeats, and
medians are reported (the machine may be shared: the load average is recorded too).

The anchors are given the same kinematics as kinchain's built-in UR5 and Panda: kinchain
factors each chain into constant frames and z-axis joints (``kinchain.kinematics._fast``),
and the anchors are built from exactly those frames (a URDF with z-axis revolute joints for
pinocchio and pytorch-kinematics, an ETS of ``SE3 · Rz`` pairs for the Robotics Toolbox):
the leanest model each library accepts, so the comparison favours the anchors. Their
results are checked against kinchain's before anything is timed.

Usage::

    python bench/bench_fk.py            # full run, writes bench/RESULTS.md (its FK section)
    python bench/bench_fk.py --quick    # smaller batches, fewer repeats (a smoke test)
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# torch's OpenMP threads would otherwise spin after each call and steal the cores from
# whichever contender runs next; passive waiting costs torch itself nothing measurable here.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np

import kinchain
from kinchain.kinematics import _fast

HERE = Path(__file__).resolve().parent
BEGIN, END = "<!-- bench_fk:begin -->", "<!-- bench_fk:end -->"


# ---------------------------------------------------------------------- timing
def per_call(fn: Callable[[], Any], number: int) -> float:
    """Seconds per call of `fn`, over `number` back-to-back calls."""
    t0 = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t0) / number


def alternate(contenders: dict[str, tuple[Callable[[], Any], int, int]], repeats: int) -> dict[str, float]:
    """Median µs per configuration of each contender, run in turn `repeats` times.

    `contenders` maps a label to (fn, calls per measurement, configurations per call)."""
    samples: dict[str, list[float]] = {k: [] for k in contenders}
    for fn, _n, _c in contenders.values():  # warm-up (allocations, caches, lazy setup)
        fn()
    for _ in range(repeats):
        for label, (fn, number, configs) in contenders.items():
            samples[label].append(per_call(fn, number) / configs * 1e6)
    return {k: statistics.median(v) for k, v in samples.items()}


# ---------------------------------------------------------------------- anchors' models
def factored(chain: kinchain.Chain) -> tuple[list[np.ndarray], np.ndarray]:
    """kinchain's factorisation: constant frames X_i (before joint i) and the tip offset."""
    p = _fast.factor(chain)
    n, k = chain.n_joints, len(chain.frame_names)

    def T(v: np.ndarray) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3] = v[:9].reshape(3, 3)
        out[:3, 3] = v[9:12]
        return out

    X = [T(p[4 + 12 * i: 16 + 12 * i]) for i in range(n)]
    d0 = 4 + 14 * n + 12 * (k - 1)
    return X, T(p[d0: d0 + 12])


def urdf_text(chain: kinchain.Chain) -> str:
    """A URDF with the chain's kinematics: z-axis revolute joints between constant frames."""
    from scipy.spatial.transform import Rotation

    X, D = factored(chain)
    assert all(t == "revolute" for t in chain.joint_types)

    def origin(T: np.ndarray) -> str:
        rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
        return (f'<origin xyz="{" ".join(repr(float(v)) for v in T[:3, 3])}" '
                f'rpy="{" ".join(repr(float(v)) for v in rpy)}"/>')

    inertial = ('<inertial><mass value="1"/><origin xyz="0 0 0"/>'
                '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>')
    links = ["base"] + [f"l{i + 1}" for i in range(len(X))] + ["tool"]
    parts = [f'<robot name="{chain.name}">']
    parts += [f'<link name="{name}">{inertial}</link>' for name in links]
    for i, Xi in enumerate(X):
        parts.append(
            f'<joint name="j{i + 1}" type="revolute"><parent link="{links[i]}"/>'
            f'<child link="{links[i + 1]}"/>{origin(Xi)}<axis xyz="0 0 1"/>'
            f'<limit lower="-10" upper="10" effort="1" velocity="1"/></joint>'
        )
    parts.append(f'<joint name="tool_joint" type="fixed"><parent link="{links[-2]}"/>'
                 f'<child link="tool"/>{origin(D)}</joint>')
    parts.append("</robot>")
    return "\n".join(parts)


def try_import(name: str) -> Any:
    try:
        return importlib.import_module(name)
    except Exception:  # an anchor that is missing or broken is skipped
        return None


class Pinocchio:
    def __init__(self, chain: kinchain.Chain) -> None:
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromXML(urdf_text(chain))
        self.data = self.model.createData()
        self.fid = self.model.getFrameId("tool")

    def fk(self, q: np.ndarray) -> np.ndarray:
        pin = self.pin
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.fid)
        return self.data.oMf[self.fid].homogeneous

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        J = self.pin.computeFrameJacobian(self.model, self.data, q, self.fid, self.pin.WORLD)
        return np.concatenate([J[3:], J[:3]])  # pinocchio's rows are [v; ω]


class RTB:
    def __init__(self, chain: kinchain.Chain) -> None:
        import spatialmath as sm
        from roboticstoolbox import ET

        X, D = factored(chain)
        ets = ET.SE3(sm.SE3(X[0], check=False)) * ET.Rz()
        for Xi in X[1:]:
            ets = ets * ET.SE3(sm.SE3(Xi, check=False)) * ET.Rz()
        self.ets = ets * ET.SE3(sm.SE3(D, check=False))


class TorchPK:
    def __init__(self, chain: kinchain.Chain) -> None:
        import pytorch_kinematics as pk
        import torch

        self.torch = torch
        self.chain = pk.build_serial_chain_from_urdf(urdf_text(chain).encode(), "tool").to(
            dtype=torch.float64
        )

    def fk(self, Q: np.ndarray) -> np.ndarray:
        with self.torch.no_grad():
            return self.chain.forward_kinematics(self.torch.from_numpy(Q)).get_matrix().numpy()


# ---------------------------------------------------------------------- machine
def machine() -> list[str]:
    lines = []
    try:
        ls = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        keep = ("Model name", "CPU(s):", "Thread(s) per core", "Core(s) per socket", "L1d", "L2",
                "L3", "Hypervisor", "CPU max MHz")
        lines += [" ".join(x.split()) for x in ls.splitlines() if x.strip().startswith(keep)]
        flags = next((x for x in ls.splitlines() if x.startswith("Flags")), "")
        isa = [f for f in ("avx2", "fma", "avx512f") if f" {f} " in f" {flags} "]
        lines.append("SIMD flags: " + ", ".join(isa))
    except OSError:
        lines.append(platform.processor() or platform.machine())
    try:
        lines.append(f"usable cores: {len(os.sched_getaffinity(0))}")
    except AttributeError:
        pass
    lines.append(f"Python {platform.python_version()}, numpy {np.__version__}, kinchain "
                 f"{kinchain.__version__} (compiled kernels: "
                 f"{getattr(_fast._ck, 'ISA', 'not built')})")
    from importlib import metadata

    for dist in ("pin", "roboticstoolbox-python", "pytorch-kinematics", "torch"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            lines.append(f"{dist} {metadata.version(dist)}")
    env = {k: os.environ[k] for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "KINCHAIN_NUM_THREADS",
                                      "OMP_NUM_THREADS") if k in os.environ}
    lines.append(f"environment: {env or 'none of OPENBLAS_CORETYPE/OPENBLAS_L2_SIZE/KINCHAIN_NUM_THREADS set'}")
    return lines


def limits(chain: kinchain.Chain, repeats: int) -> dict[str, float]:
    """The machine's limit per configuration, in ns: arithmetic and memory traffic."""
    n = chain.n_joints
    # flops of the factored chain: (n-1) 3x4 products (63), n joint rotations (18) and sin/cos
    # pairs (~40 with the polynomial), one tip offset (63)
    flops = 63 * (n - 1) + 18 * n + 40 * n + 63
    A = np.random.default_rng(0).random((1500, 1500))
    gemm = min(per_call(lambda: A @ A, 3) for _ in range(repeats))
    gflops = 2 * 1500**3 / gemm / 1e9
    big = np.empty(2**25)  # 256 MiB, pages touched once below
    big.fill(0.0)
    fill = min(per_call(lambda: big.fill(1.0), 1) for _ in range(repeats))
    fresh = min(per_call(lambda: np.empty(2**25).fill(1.0), 1) for _ in range(repeats))
    bw, bw_fresh = big.nbytes / fill / 1e9, big.nbytes / fresh / 1e9
    bytes_fk = 8 * (chain.dof + 16)  # read q, write the 4x4
    return {
        "flops": flops,
        "gflops": gflops,
        "bw": bw,
        "bw_fresh": bw_fresh,
        "ns_flops": flops / gflops,
        "ns_mem": bytes_fk / bw,
        "ns_mem_fresh": bytes_fk / bw_fresh,
        "ns_mem_3x4": 8 * 12 / bw,
    }


def import_times(repeats: int) -> dict[str, float]:
    """Median wall times (ms) of fresh interpreters: import, and import + first fk call."""
    code_first = ("import time; t=time.perf_counter(); import kinchain; "
                  "kinchain.load('ur5').fk([0.1]*6); print(time.perf_counter()-t)")
    code_import = "import time; t=time.perf_counter(); import kinchain; print(time.perf_counter()-t)"
    out: dict[str, list[float]] = {"import": [], "import_numpy": [], "first": [], "first_numpy": []}
    for _ in range(repeats):
        for key, code, backend in (("import", code_import, "auto"), ("import_numpy", code_import, "numpy"),
                                   ("first", code_first, "auto"), ("first_numpy", code_first, "numpy")):
            env = dict(os.environ, KINCHAIN_BACKEND=backend)
            r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                               check=True)
            out[key].append(float(r.stdout.strip()) * 1e3)
    return {k: statistics.median(v) for k, v in out.items()}


# ---------------------------------------------------------------------- the benchmark
def fmt(x: float | None) -> str:
    if x is None:
        return "—"
    return f"{x:.4f}" if x < 0.1 else f"{x:.3f}" if x < 10 else f"{x:.1f}"


def ratio(a: float | None, b: float | None) -> str:
    return "—" if a is None or b is None else f"{a / b:.1f}x"


def bench_robot(name: str, sizes: list[int], repeats: int, anchors: dict[str, Any],
                loop_n: int) -> tuple[list[str], dict[str, Any]]:
    chain = kinchain.load(name)
    rng = np.random.default_rng(2024)
    n = chain.dof
    rows: list[str] = []
    found: dict[str, Any] = {}
    pin_m = Pinocchio(chain) if anchors["pinocchio"] else None
    rtb_m = RTB(chain) if anchors["roboticstoolbox"] else None
    pk_m = TorchPK(chain) if anchors["pytorch_kinematics"] else None

    # correctness of the anchors' models (same poses as kinchain) before timing anything
    Qc = rng.uniform(-np.pi, np.pi, (50, n))
    ref = chain.fk(Qc)
    Jref = chain.jacobian(Qc)
    if pin_m:
        assert np.abs(np.array([pin_m.fk(q) for q in Qc]) - ref).max() < 1e-9
        assert np.abs(np.array([pin_m.jacobian(q) for q in Qc]) - Jref).max() < 1e-9
    if rtb_m:
        assert np.abs(rtb_m.ets.eval(Qc) - ref).max() < 1e-9
        # RTB's jacob0 is [v of the end-effector point; ω]: v = v_s + ω × p
        w, v = Jref[:, :3], Jref[:, 3:]
        wxp = np.cross(w.transpose(0, 2, 1), ref[:, None, :3, 3]).transpose(0, 2, 1)
        geo = np.concatenate([v + wxp, w], axis=1)
        assert np.abs(np.array([rtb_m.ets.jacob0(q) for q in Qc]) - geo).max() < 1e-9
    if pk_m:
        # pytorch-kinematics parses the URDF's constant frames in float32 (~1e-7), then casts
        assert np.abs(pk_m.fk(Qc) - ref).max() < 1e-5

    # one configuration from Python
    q = rng.uniform(-np.pi, np.pi, n)
    ql = q.tolist()
    single: dict[str, tuple[Callable[[], Any], int, int]] = {
        "kinchain Chain.fk(q)": (lambda: chain.fk(q), 5000, 1),
        "kinchain Chain.fk(list)": (lambda: chain.fk(ql), 5000, 1),
        "kinchain numpy reference": (lambda: chain.fk(q, backend="numpy"), 200, 1),
    }
    if pin_m:
        single["pinocchio FK + frame + homogeneous"] = (lambda: pin_m.fk(q), 5000, 1)
    if rtb_m:
        single["RTB ETS.eval(q)"] = (lambda: rtb_m.ets.eval(q), 2000, 1)
    if pk_m:
        q1 = q[None]
        single["pytorch-kinematics (1, n)"] = (lambda: pk_m.fk(q1), 200, 1)
    s = alternate(single, repeats)
    kc = s["kinchain Chain.fk(q)"]
    rows.append(f"\n#### {name}: one configuration from Python (µs per call)\n")
    rows.append("| contender | µs | ÷ kinchain |\n|---|---:|---:|")
    rows += [f"| {k} | {fmt(v)} | {v / kc:.2f} |" for k, v in s.items()]
    found["single"] = s

    # a Python loop over configurations
    QL = rng.uniform(-np.pi, np.pi, (loop_n, n))
    loop: dict[str, tuple[Callable[[], Any], int, int]] = {
        "kinchain [fk(q) for q in Q]": (lambda: [chain.fk(x) for x in QL], 1, loop_n),
    }
    if pin_m:
        loop["pinocchio loop"] = (lambda: [pin_m.fk(x).copy() for x in QL], 1, loop_n)
    if rtb_m:
        loop["RTB eval loop"] = (lambda: [rtb_m.ets.eval(x) for x in QL], 1, loop_n)
    lp = alternate(loop, repeats)
    found["loop"] = lp

    # batched tip FK
    rows.append(f"\n#### {name}: batched tip FK, float64 (µs per configuration)\n")
    head = "| N | kinchain | kinchain numpy ref | RTB eval(Q) | pinocchio loop | pytorch-kinematics |"
    rows.append(head + " RTB ÷ kinchain | pinocchio loop ÷ kinchain |")
    rows.append("|---:|---:|---:|---:|---:|---:|---:|---:|")
    found["batch"] = {}
    pin_loop = lp.get("pinocchio loop")
    for N in sizes:
        Q = rng.uniform(-np.pi, np.pi, (N, n))
        sub = Q[: min(N, 100_000)]
        c: dict[str, tuple[Callable[[], Any], int, int]] = {
            "kinchain": (lambda Q=Q: chain.fk(Q), 1 if N >= 10**6 else 3 if N >= 10**5 else 10, N),
            "numpy": (lambda sub=sub: chain.fk(sub, backend="numpy"), 1, len(sub)),
        }
        if rtb_m:
            c["rtb"] = (lambda sub=sub: rtb_m.ets.eval(sub), 1, len(sub))
        if pk_m:
            sub_pk = Q[: min(N, 20_000)]
            c["pk"] = (lambda s_=sub_pk: pk_m.fk(s_), 1, len(sub_pk))
        b = alternate(c, repeats)
        found["batch"][N] = b
        rows.append(
            f"| {N:.0e} | {fmt(b['kinchain'])} | {fmt(b['numpy'])} | {fmt(b.get('rtb'))} | "
            f"{fmt(pin_loop)} | {fmt(b.get('pk'))} | {ratio(b.get('rtb'), b['kinchain'])} | "
            f"{ratio(pin_loop, b['kinchain'])} |"
        )

    # float32, all frames and the body Jacobian (kinchain only, for the record)
    N = sizes[0]
    Q = rng.uniform(-np.pi, np.pi, (N, n))
    Q32 = Q.astype(np.float32)
    other = alternate({
        "fk float32": (lambda: chain.fk(Q32), 1, N),
        "fk_all": (lambda: chain.fk_all(Q), 1, N),
        "jacobian body": (lambda: chain.jacobian(Q, kind="body"), 1, N),
    }, repeats)
    found["other"] = other

    # batched space Jacobian
    NJ = sizes[0]
    Q = rng.uniform(-np.pi, np.pi, (NJ, n))
    QS = Q[:loop_n]
    jc: dict[str, tuple[Callable[[], Any], int, int]] = {
        "kinchain jacobian(Q)": (lambda: chain.jacobian(Q), 3, NJ),
        "kinchain [jacobian(q) for q]": (lambda: [chain.jacobian(x) for x in QS], 1, len(QS)),
    }
    if rtb_m:
        jc["RTB jacob0 loop"] = (lambda: [rtb_m.ets.jacob0(x) for x in QS], 1, len(QS))
    if pin_m:
        jc["pinocchio computeFrameJacobian loop"] = (
            lambda: [pin_m.pin.computeFrameJacobian(pin_m.model, pin_m.data, x, pin_m.fid,
                                                    pin_m.pin.WORLD) for x in QS], 1, len(QS))
    j = alternate(jc, repeats)
    found["jac"] = j
    kj = j["kinchain jacobian(Q)"]
    rows.append(f"\n#### {name}: space Jacobian (µs per configuration; kinchain batched N = {NJ:.0e}, "
                f"loops over {len(QS)} configurations)\n")
    rows.append("| contender | µs | ÷ kinchain batched |\n|---|---:|---:|")
    rows += [f"| {k} | {fmt(v)} | {v / kj:.1f} |" for k, v in j.items()]

    rows.append(f"\n#### {name}: other kinchain batched calls, N = {N:.0e} (µs per configuration)\n")
    rows.append("| call | µs |\n|---|---:|")
    rows += [f"| {k} | {fmt(v)} |" for k, v in other.items()]
    rows.append(f"\nPython loops over {loop_n} configurations (µs per configuration): "
                + ", ".join(f"{k} {fmt(v)}" for k, v in lp.items()) + ".")
    return rows, found


def urdf_loading(repeats: int, anchors: dict[str, Any]) -> list[str]:
    rows = ["\n### URDF loading (ms per load, median)\n"]
    try:
        importlib.import_module("kinchain.urdf")
        have = True
    except ImportError:
        have = False
    with tempfile.TemporaryDirectory() as tmp:
        table = ["| robot | kinchain.load | pinocchio buildModelFromUrdf | pytorch-kinematics |",
                 "|---|---:|---:|---:|"]
        for name in ("ur5", "panda"):
            path = Path(tmp) / f"{name}.urdf"
            path.write_text(urdf_text(kinchain.load(name)))
            text = path.read_bytes()
            c: dict[str, tuple[Callable[[], Any], int, int]] = {}
            if have:
                c["kc"] = (lambda p=path: kinchain.load(p), 20, 1)
            if anchors["pinocchio"]:
                import pinocchio as pin

                c["pin"] = (lambda p=path: pin.buildModelFromUrdf(str(p)), 20, 1)
            if anchors["pytorch_kinematics"]:
                import pytorch_kinematics as pk

                c["pk"] = (lambda t=text: pk.build_serial_chain_from_urdf(t, "tool"), 20, 1)
            r = alternate(c, repeats) if c else {}
            table.append(f"| {name} | {fmt(r['kc'] / 1e3) if 'kc' in r else 'kinchain.urdf absent'} | "
                         f"{fmt(r['pin'] / 1e3) if 'pin' in r else '—'} | "
                         f"{fmt(r['pk'] / 1e3) if 'pk' in r else '—'} |")
        rows += table
    return rows


def cli_stream(rows: int) -> list[str]:
    """`kinchain fk --q-file` on a CSV of `rows` configurations: wall time and peak memory of
    the process, with the compiled kernels and with the numpy path."""
    import shutil

    exe = shutil.which("kinchain") or str(Path(sys.executable).with_name("kinchain"))
    if not Path(exe).exists():
        return ["\n### CLI streaming\n", "- skipped: no `kinchain` command found"]
    out = ["\n### CLI streaming: `kinchain fk ur5 --q-file FILE --out FILE`\n",
           "| backend | rows | wall s | configurations / s | peak RSS MB |", "|---|---:|---:|---:|---:|"]
    with tempfile.TemporaryDirectory() as tmp:
        qf = Path(tmp) / "q.csv"
        np.savetxt(qf, np.random.default_rng(5).uniform(-3, 3, (rows, 6)), delimiter=",", fmt="%.9f")
        timer = ["/usr/bin/time", "-f", "%M"] if Path("/usr/bin/time").exists() else []
        for backend in ("auto", "numpy"):
            env = dict(os.environ, KINCHAIN_BACKEND=backend)
            cmd = [exe, "fk", "ur5", "--q-file", str(qf), "--out", str(Path(tmp) / "o.csv")]
            t0 = time.perf_counter()
            r = subprocess.run(timer + cmd, capture_output=True, text=True, env=env, check=False)
            wall = time.perf_counter() - t0
            if r.returncode != 0:
                out.append(f"| {backend} | {rows} | failed: {r.stderr.strip()[:80]} | | |")
                continue
            last = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""
            peak = f"{int(last) / 1024:.0f}" if timer and last.isdigit() else "—"
            out.append(f"| {backend} | {rows} | {wall:.2f} | {rows / wall:,.0f} | {peak} |")
    out.append("\nThe CLI's time goes to reading and writing CSV; the FK itself is ~0.05 µs a row.")
    return out


def write_results(text: str, path: Path) -> None:
    """Replace this script's section of RESULTS.md (other scripts own the rest), atomically."""
    old = path.read_text() if path.exists() else "# Benchmark results\n"
    block = f"{BEGIN}\n{text.strip()}\n{END}"
    if BEGIN in old and END in old:
        new = old[: old.index(BEGIN)] + block + old[old.index(END) + len(END):]
    else:
        new = old.rstrip() + "\n\n" + block + "\n"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(new)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small batches, 3 repeats")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--out", type=Path, default=HERE / "RESULTS.md")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 9)
    sizes = [10**4, 10**5] if args.quick else [10**5, 10**6]
    loop_n = 300 if args.quick else 2000
    with contextlib.redirect_stderr(open(os.devnull, "w")):
        anchors = {m: try_import(m) for m in ("pinocchio", "roboticstoolbox", "pytorch_kinematics")}
    if anchors["pytorch_kinematics"]:
        import torch

        torch.set_num_threads(len(os.sched_getaffinity(0)))
    load0 = os.getloadavg()
    t0 = time.time()
    out = [f"## FK and Jacobians (bench/bench_fk.py{' --quick' if args.quick else ''})\n",
           f"Run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {repeats} alternating "
           "repeats, medians. Anchors missing from this run are shown as —.\n",
           "Machine:\n"]
    out += [f"- {x}" for x in machine()]
    found: dict[str, Any] = {}
    for name in ("ur5", "panda"):
        rows, found[name] = bench_robot(name, sizes, repeats, anchors, loop_n)
        out += [f"\n### {name}", *rows]
    lim = limits(kinchain.load("ur5"), 3)
    out.append("\n### The machine's limit (UR5, float64 tip FK)\n")
    out.append(
        f"- arithmetic: {lim['flops']} flops per configuration (the factored chain); the "
        f"machine's dgemm reaches {lim['gflops']:.0f} GFLOP/s on all cores → "
        f"{lim['ns_flops']:.1f} ns per configuration"
    )
    out.append(
        f"- memory: write bandwidth {lim['bw']:.1f} GB/s into touched pages, "
        f"{lim['bw_fresh']:.1f} GB/s into a fresh allocation (page faults included); "
        f"q in + a 4x4 out = {8 * 22} bytes → {lim['ns_mem']:.1f} ns ({lim['ns_mem_fresh']:.1f} ns "
        f"fresh); a 3x4 output alone {lim['ns_mem_3x4']:.1f} ns"
    )
    limit = max(lim["ns_flops"], lim["ns_mem_fresh"])
    for name in ("ur5", "panda"):
        for N, b in found[name]["batch"].items():
            out.append(f"- {name} N = {N:.0e}: kinchain {b['kinchain'] * 1e3:.1f} ns per configuration"
                       f" = {b['kinchain'] * 1e3 / limit:.1f}x the limit of "
                       f"{limit:.1f} ns (max of arithmetic and fresh-memory bounds)")
    it = import_times(5 if not args.quick else 3)
    out.append("\n### Start-up (fresh interpreter, ms, median)\n")
    out.append(f"- `import kinchain`: {it['import']:.0f} ms (compiled path), "
               f"{it['import_numpy']:.0f} ms (KINCHAIN_BACKEND=numpy)")
    out.append(f"- `import kinchain` + `load('ur5').fk(q)`: {it['first']:.0f} ms, "
               f"{it['first_numpy']:.0f} ms (numpy)")
    out += urdf_loading(repeats, anchors)
    out += cli_stream(20_000 if args.quick else 200_000)
    out.append(f"\nLoad average before / after: {load0[0]:.2f} / {os.getloadavg()[0]:.2f} "
               f"(the machine has {os.cpu_count()} CPUs; > 0 means other work ran meanwhile). "
               f"Wall time {time.time() - t0:.0f} s.")
    text = "\n".join(out)
    write_results(text, args.out)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
