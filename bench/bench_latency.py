"""Latency where a person or a control loop waits for one answer, side by side in one run:

- command start-up: wall time of fresh interpreters running ``kinchain fk ur5 --q 0 0 0 0 0 0``,
  ``ik``, ``info`` and ``dh``, against ``python -c "import numpy"``, ``import kinchain`` and the
  import of pinocchio (and of the Robotics Toolbox where installed);
- the first FK, Jacobian and IK call in a fresh process (after the import and the robot's
  construction, which are timed apart), for kinchain and pinocchio;
- the single-call latency once warm (best of many calls), for the same calls.

Every contender gets the same arm: kinchain's built-in UR5, exported to URDF (bench_fk.urdf_text,
z-axis joints) for pinocchio; RTB from the same factored frames as an ETS. The IK target is the
FK of a configuration within the limits; pinocchio's IK is the CLIK loop of its documentation
(bench_ik.run_pin's), from the neutral configuration. Start-up repeats run the commands in turn
(each repeat all of them back to back, so a change of load hits all alike); the table gives the
median and the fastest.

    python bench/bench_latency.py [--repeats 9] [--note "..."] [--write]

``--write`` replaces the ``bench_latency`` section of bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
from bench_fk import factored, machine, urdf_text  # noqa: E402

import kinchain  # noqa: E402

BEGIN, END = "<!-- bench_latency:begin -->", "<!-- bench_latency:end -->"
PY = sys.executable
COMMANDS = {
    'python -c "import numpy"': [PY, "-c", "import numpy"],
    'python -c "import kinchain"': [PY, "-c", "import kinchain"],
    "kinchain fk ur5 --q 0 0 0 0 0 0": [PY, "-m", "kinchain", "fk", "ur5", "--q", *["0"] * 6],
    "kinchain ik ur5 --pose 0.4 0.1 0.4": [PY, "-m", "kinchain", "ik", "ur5", "--pose", "0.4", "0.1", "0.4"],
    "kinchain info ur5": [PY, "-m", "kinchain", "info", "ur5"],
    "kinchain dh ur5": [PY, "-m", "kinchain", "dh", "ur5"],
    'python -c "import pinocchio"': [PY, "-c", "import pinocchio"],
    'python -c "import roboticstoolbox"': [PY, "-c", "import roboticstoolbox"],
}

# The child processes of the first-call measurements: each prints one JSON line of seconds.
# Steady state: the best of `reps` timed calls (perf_counter around each).
_COMMON = r"""
import json, sys, time
t0 = time.perf_counter()
{imports}
t_import = time.perf_counter() - t0
import numpy as np
args = json.loads(sys.argv[1])
q, T = np.array(args["q"]), np.array(args["T"])
out = {{"import": t_import}}
def first(key, f):
    t = time.perf_counter(); r = f(); out[key] = time.perf_counter() - t
    return r
def steady(key, f, reps=300):
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter(); f(); best = min(best, time.perf_counter() - t)
    out[key] = best
"""

KINCHAIN_CHILD = (
    _COMMON.format(imports="import kinchain")
    + r"""
chain = first("build", lambda: kinchain.load("ur5"))
first("fk", lambda: chain.fk(q))
first("jacobian", lambda: chain.jacobian(q))
res = first("ik", lambda: chain.ik(T))
ok = bool(np.all(res.success)) and np.abs(chain.fk(res.q) - T).max() < 1e-9
steady("fk_warm", lambda: chain.fk(q))
steady("jacobian_warm", lambda: chain.jacobian(q))
steady("ik_warm", lambda: chain.ik(T), reps=100)
out["ok"] = bool(ok)
print(json.dumps(out))
"""
)

PIN_CHILD = (
    _COMMON.format(imports="import pinocchio as pin")
    + r"""
import warnings
def build():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = pin.buildModelFromXML(open(args["urdf"]).read())
    return m, m.createData(), m.getFrameId("tool")
model, data, fid = first("build", build)
lo, hi = model.lowerPositionLimit, model.upperPositionLimit
def fk():
    pin.forwardKinematics(model, data, q)
    return pin.updateFramePlacement(model, data, fid).homogeneous
def jac():
    return pin.computeFrameJacobian(model, data, q, fid, pin.WORLD)
def ik():  # the CLIK loop of pinocchio's documentation (as bench/bench_ik.py), restarts at random
    rng = np.random.default_rng(0)
    oMdes = pin.SE3(T[:3, :3], T[:3, 3])
    x = pin.neutral(model)
    for _s in range(10):
        for _it in range(200):
            pin.framesForwardKinematics(model, data, x)
            iMd = data.oMf[fid].actInv(oMdes)
            err = pin.log(iMd).vector
            if np.linalg.norm(err) < 5e-11:
                return x
            J = -np.dot(pin.Jlog6(iMd.inverse()), pin.computeFrameJacobian(model, data, x, fid))
            v = -J.T.dot(np.linalg.solve(J.dot(J.T) + 1e-12 * np.eye(6), err))
            x = np.clip(pin.integrate(model, x, v), lo, hi)
        x = rng.uniform(lo, hi)
    return x
first("fk", fk)
first("jacobian", jac)
x = first("ik", ik)
pin.forwardKinematics(model, data, x)
ok = np.abs(pin.updateFramePlacement(model, data, fid).homogeneous - T).max() < 1e-9
steady("fk_warm", fk)
steady("jacobian_warm", jac)
steady("ik_warm", ik, reps=30)
out["ok"] = bool(ok)
print(json.dumps(out))
"""
)

RTB_CHILD = (
    _COMMON.format(imports="import roboticstoolbox as rtb")
    + r"""
from spatialmath import SE3
def build():
    ets = rtb.ETS()
    for F in args["frames"]:
        ets = ets * rtb.ET.SE3(SE3(np.array(F), check=False)) * rtb.ET.Rz()
    return ets * rtb.ET.SE3(SE3(np.array(args["tip"]), check=False))
ets = first("build", build)
first("fk", lambda: ets.eval(q))
first("jacobian", lambda: ets.jacob0(q))
sol = first("ik", lambda: ets.ik_LM(T, ilimit=100, slimit=10, tol=1e-22))
ok = np.abs(ets.eval(sol.q) - T).max() < 1e-9
steady("fk_warm", lambda: ets.eval(q))
steady("jacobian_warm", lambda: ets.jacob0(q))
steady("ik_warm", lambda: ets.ik_LM(T, ilimit=100, slimit=10, tol=1e-22), reps=30)
out["ok"] = bool(ok)
print(json.dumps(out))
"""
)


def importable(module: str) -> bool:
    return subprocess.run([PY, "-c", f"import {module}"], capture_output=True, check=False).returncode == 0


def wall(argv: list[str]) -> float:
    t = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True, check=False)
    dt = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"bench_latency: {' '.join(argv)} failed ({r.returncode}): {r.stderr.strip()[-300:]}")
    return dt


def startup(repeats: int, have: dict[str, bool]) -> dict[str, list[float]]:
    cmds = {
        k: v
        for k, v in COMMANDS.items()
        if not ("pinocchio" in k and not have["pinocchio"]) and not ("roboticstoolbox" in k and not have["rtb"])
    }
    for argv in cmds.values():  # warm the file cache once: what a person's second call sees
        wall(argv)
    times: dict[str, list[float]] = {k: [] for k in cmds}
    for _ in range(repeats):
        for k, argv in cmds.items():
            times[k].append(wall(argv) * 1e3)
    return times


def first_calls(repeats: int, have: dict[str, bool]) -> dict[str, list[dict[str, float]]]:
    import numpy as np

    chain = kinchain.load("ur5")
    rng = np.random.default_rng(0)
    lo, hi = chain.limits[:, 0], chain.limits[:, 1]
    q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
    T = chain.fk(rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi)))
    frames, tip = factored(chain)
    with tempfile.TemporaryDirectory() as d:
        urdf = Path(d) / "ur5.urdf"
        urdf.write_text(urdf_text(chain))
        args = json.dumps(
            {
                "q": q.tolist(),
                "T": T.tolist(),
                "urdf": str(urdf),
                "frames": [np.asarray(F).tolist() for F in frames],
                "tip": np.asarray(tip).tolist(),
            }
        )
        children = {"kinchain": KINCHAIN_CHILD}
        if have["pinocchio"]:
            children["pinocchio"] = PIN_CHILD
        if have["rtb"]:
            children["RTB"] = RTB_CHILD
        runs = {k: [] for k in children}
        for _ in range(repeats):
            for k, code in children.items():
                r = subprocess.run([PY, "-c", code, args], capture_output=True, text=True, check=False)
                if r.returncode != 0:
                    raise SystemExit(f"bench_latency: the {k} child failed: {r.stderr.strip()[-500:]}")
                res = json.loads(r.stdout.strip().splitlines()[-1])
                if not res.pop("ok"):
                    raise SystemExit(f"bench_latency: {k}'s IK or FK did not reproduce the target")
                runs[k].append(res)
    return runs


def markdown(
    info: list[str],
    st: dict[str, list[float]],
    fc: dict[str, list[dict[str, float]]],
    have: dict[str, bool],
    load: tuple[float, float],
    note: str,
    wall_s: float,
) -> str:
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    med = {k: statistics.median(v) for k, v in st.items()}
    base = med['python -c "import numpy"']
    out = [
        BEGIN,
        "## Latency: start-up, first call, single call (bench/bench_latency.py)",
        "",
        f"Run {now}. Load average before / after: {load[0]:.2f} / {load[1]:.2f}"
        + (f" ({note})" if note else "")
        + ". Machine:",
        "",
    ]
    out += [f"- {x}" for x in info]
    if not have["rtb"]:
        out.append("- roboticstoolbox: not installed in this environment (its rows are left out)")
    out += [
        "",
        f"### Command start-up (wall ms of a fresh interpreter, {len(next(iter(st.values())))} repeats "
        "in turn, after one warm-up of each)",
        "",
        "`kinchain …` runs as `python -m kinchain …` (the console script does the same imports).",
        "",
        "| command | median ms | fastest ms | ÷ import numpy |",
        "|---|---:|---:|---:|",
    ]
    for k, v in st.items():
        out.append(f"| `{k}` | {med[k]:.0f} | {min(v):.0f} | {med[k] / base:.2f}x |")
    out += [
        "",
        "### First call in a fresh process, and single-call latency once warm (UR5, one configuration)",
        "",
        "First calls: median over the fresh processes, ms. Warm: the fastest of 300 calls "
        "(IK: 100 for kinchain, 30 for the others), µs. *import* and *build* (the robot from its "
        "built-in table, URDF or ETS) come before the first call and are not in it.",
        "",
        "| library | import ms | build ms | first FK ms | first Jacobian ms | first IK ms | FK µs | "
        "Jacobian µs | IK µs |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for k, runs in fc.items():
        m = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
        out.append(
            f"| {k} | {m['import'] * 1e3:.0f} | {m['build'] * 1e3:.1f} | {m['fk'] * 1e3:.3f} | "
            f"{m['jacobian'] * 1e3:.3f} | {m['ik'] * 1e3:.2f} | {m['fk_warm'] * 1e6:.2f} | "
            f"{m['jacobian_warm'] * 1e6:.2f} | {m['ik_warm'] * 1e6:.1f} |"
        )
    out += [
        "",
        "kinchain's IK is `Chain.ik` (defaults); RTB's is `ETS.ik_LM` (C++, tol 1e-22 on ½eᵀe, as "
        "bench/bench_ik.py); pinocchio has no IK of its own: a Python CLIK loop over its C++ FK and "
        "Jacobian. Each IK result is checked (FK of the solution equals the target to 1e-9) before "
        f"its time counts. Wall time of this run {wall_s:.0f} s.",
        "",
        END,
    ]
    return "\n".join(out)


def write_results(text: str, path: Path) -> None:
    old = path.read_text() if path.exists() else "# Benchmark results\n"
    if BEGIN in old and END in old:
        new = old[: old.index(BEGIN)] + text + old[old.index(END) + len(END) :]
    else:
        new = old.rstrip("\n") + "\n\n" + text + "\n"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(new)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9, help="fresh interpreters per command (default 9)")
    ap.add_argument("--first-repeats", type=int, default=5, help="fresh processes per library (default 5)")
    ap.add_argument("--note", default="", help="what else ran on the machine, written beside the load")
    ap.add_argument("--write", action="store_true", help="replace this script's section of bench/RESULTS.md")
    args = ap.parse_args(argv)
    have = {"pinocchio": importable("pinocchio"), "rtb": importable("roboticstoolbox")}
    l0, t0 = os.getloadavg()[0], time.time()
    st = startup(args.repeats, have)
    fc = first_calls(args.first_repeats, have)
    text = markdown(machine(), st, fc, have, (l0, os.getloadavg()[0]), args.note, time.time() - t0)
    print(text)
    if args.write:
        write_results(text, HERE / "RESULTS.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
