"""Benchmark: kinchain's analytic-Φ calibration vs scipy.optimize.least_squares with a
finite-difference Jacobian, on the same problem (6R arm with parallel axes 2-3-4, Hayati rows,
1000 full-pose measurements, the same identifiable parameters, weights and starting point).

Run: ``python bench/bench_calibration.py`` (pins BLAS to one thread: one core).

``python bench/bench_calibration.py --latency [--repeats 3] [--src DIR ...]`` times instead the
calibration a person waits for (issue 24): ``kinchain calibrate --level auto`` on the real TIAGo
session (``../shared/data/tiago-mocap`` beside the project root, TIAGo's URDF from
example-robot-data), the cross-validated model choice of ~330 small calibrations, in fresh
processes; each ``--src`` is a ``src`` folder to run it from (e.g. an older checkout's, for a
before/after on the same machine), default this project's. Runs alternate between the sources
(a change of load hits them alike); it prints the best and median wall and CPU time of each,
the load average, and whether every source's report and description are the same.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

_ENV = dict(os.environ)  # (the --latency runs take the caller's environment, not the pinned BLAS)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

from kinchain.calibration import calibrate, identifiability, random_configurations, simulate  # noqa: E402
from kinchain.calibration.identifiability import whitening  # noqa: E402
from kinchain.calibration.regressor import pose_error  # noqa: E402

# The same arm as the calibration tests (its joint limits ±π are the default sampling range).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "calibration"))
from calib_robots import ur_like  # noqa: E402


def best_of(fn, repeat: int = 5) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main() -> None:
    robot = ur_like()
    sim = simulate(robot, 1000, sigma_pos=1e-4, sigma_rot=1e-4, seed=1)
    meas = sim.measurements
    t_k, res = best_of(lambda: calibrate(robot, meas))
    ident = identifiability(sim.nominal, meas.q, sigma_pos=meas.sigma_pos, sigma_rot=meas.sigma_rot)
    free = np.flatnonzero(ident.mask())
    N = len(ident.names)
    W = whitening(6, meas.sigma_pos, meas.sigma_rot)
    T_meas = meas.poses

    def fun(x: np.ndarray) -> np.ndarray:
        full = np.zeros(N)
        full[free] = x
        T = sim.nominal.updated(full).fk(meas.q)
        return (pose_error(T_meas, meas.position, T, 6) * W).ravel()

    x0 = np.zeros(len(free))
    t_s, ls = best_of(
        lambda: least_squares(
            fun, x0, jac="2-point", method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12
        ),
        repeat=2,
    )
    full = np.zeros(N)
    full[free] = ls.x  # type: ignore[attr-defined]
    scipy_model = sim.nominal.updated(full)
    q_ho = random_configurations(sim.nominal, 500, np.random.default_rng(7))

    def ho_err(m) -> float:
        return float(np.abs(m.fk(q_ho)[:, :3, 3] - sim.true_model.fk(q_ho)[:, :3, 3]).max())

    cost_k = 0.5 * float(np.sum(fun_from_model(res.model, meas, T_meas, W) ** 2))
    print(
        "problem: 6R (Hayati rows 3, 4), 1000 full-pose measurements, "
        f"{len(free)} identifiable parameters, noise 0.1 mm / 1e-4 rad; one thread"
    )
    print(
        f"kinchain calibrate (LM, analytic Φ): {t_k * 1e3:8.1f} ms  {res.iterations} iterations  "
        f"cost {cost_k:.6f}  max held-out error vs truth {ho_err(res.model) * 1e3:.4f} mm"
    )
    print(
        f"scipy least_squares (trf, 2-point): {t_s * 1e3:8.1f} ms  {ls.nfev} evaluations  "  # type: ignore[attr-defined]
        f"cost {ls.cost:.6f}  max held-out error vs truth {ho_err(scipy_model) * 1e3:.4f} mm"
    )  # type: ignore[attr-defined]
    print(f"ratio scipy / kinchain: {t_s / t_k:.1f}x")


def fun_from_model(model, meas, T_meas, W):
    return (pose_error(T_meas, meas.position, model.fk(meas.q), 6) * W).ravel()


def latency(srcs: list[str], repeats: int) -> None:
    import importlib.metadata
    import statistics
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parents[1]
    data = root.parent / "shared" / "data" / "tiago-mocap" / "training_2021-11-30.csv"
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        sys.exit("--latency needs example-robot-data (the test extra)")
    robots = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    urdf = robots / "tiago_description" / "robots" / "tiago.urdf"
    if not data.exists() or not urdf.exists():
        sys.exit(f"--latency needs {data} and {urdf}")
    srcs = srcs or [str(root / "src")]
    times: dict[str, list[tuple[float, float]]] = {s: [] for s in srcs}
    outputs: dict[str, tuple[str, str]] = {}
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            for k, src in enumerate(srcs):
                out = Path(tmp) / f"cal{k}.toml"
                cmd = [sys.executable, "-m", "kinchain", "calibrate", str(urdf), "--tip", "wrist_ft_tool_link",
                       str(data), "--level", "auto", "--holdout", "0", "--sigma-pos", "1e-3", "-o", str(out),
                       "--force", "--columns", "x=x1,y=y1,z=z1", "--compliance", "none"]
                env = {**_ENV, "PYTHONPATH": src}
                t, c = time.perf_counter(), os.times()
                run = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                c2 = os.times()
                times[src].append((time.perf_counter() - t,
                                   c2.children_user - c.children_user + c2.children_system - c.children_system))
                outputs[src] = (run.stdout.replace(str(out), "OUT"), out.read_text())
    load1 = os.getloadavg()
    print(f"kinchain calibrate --level auto, TIAGo session {data.name} (37 poses), {repeats} alternating runs; "
          f"load average before {load0[0]:.2f}, after {load1[0]:.2f} ({os.cpu_count()} CPUs)")
    for src, ts in times.items():
        wall, cpu = [w for w, _ in ts], [c for _, c in ts]
        print(f"  {src}: wall best {min(wall):.2f} s, median {statistics.median(wall):.2f} s; "
              f"CPU best {min(cpu):.2f} s, median {statistics.median(cpu):.2f} s")
    if len(srcs) > 1:
        same = all(outputs[s] == outputs[srcs[0]] for s in srcs[1:])
        print(f"  reports and written descriptions identical across sources: {same}")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--latency", action="store_true",
                    help="time `kinchain calibrate --level auto` on the TIAGo session")
    ap.add_argument("--src", action="append", default=[], help="a src folder to run it from (repeatable)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if args.latency:
        latency(args.src, args.repeats)
    else:
        main()
