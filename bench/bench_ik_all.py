"""All IK solutions (`Chain.ik_all`, the numpy closed forms of kinchain.kinematics.ik_closed)
against the numerical solver (`Chain.ik`, compiled kernel, one solution per target, 10 seeds)
and the numerical fallback of `ik_all` (200 seeds, clustered).

Robots: the built-in UR5 (limits ±2π: 64 copies of each solution) and the same screws with
±π limits, the UR10 and an OPW-type arm (standard DH, ±π), the PUMA 560 (its own limits), a
calibrated-like OPW arm and UR10 (every axis turned by ~1e-3 rad and moved by ~1 mm: idealised
geometry then refinement) and a KUKA iiwa-like S-R-S 7R, exact and calibrated-like (each target
at its own configuration's arm angle). Targets: FK of configurations
uniform within the limits; "own q found": the configuration a target came from is among its
solutions (to 1e-6 rad: near a wrist singularity q4 and q6 are ill-conditioned). Time per
target = wall time of the batch / targets (best of 3).

    python bench/bench_ik_all.py [--n 1000] [--n-fallback 20] [--kernel-sizes 1000 10000] [--kernel-only]
    python bench/bench_ik_all.py --position-only [--n 1000] [--n-fallback 10]   # 4R/5R position families

The first table: the classes with `ik_all` in the compiled kernel (candidates, refinement,
de-duplication, 2π copies and sorting in C: `closed6` for the exact 6R classes, `closed6_cal`
for the calibrated 6R arms with their self-motion and numerical seeds, `srs7` for the S-R-S
arms at each target's own arm angle), the numpy path (the kernel's `closed6` removed, which
turns all three off, everything else as built) and the numerical `Chain.ik`, per target at each
batch size (best of 3; threads: KINCHAIN_NUM_THREADS, default all usable cores).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import os
import platform
import time
from pathlib import Path

import numpy as np

import kinchain
from kinchain import Chain, DHRobot
from kinchain.kinematics.ik_closed import arm_angle

PI = np.pi


def _dh(a, alpha, d, name, limits=None):
    return DHRobot("standard", a=np.array(a, float), alpha=np.array(alpha, float), d=np.array(d, float),
                   theta=np.zeros(len(a)), limits=limits, name=name).to_chain()


def robots():
    pm = np.tile([-PI, PI], (6, 1))
    ur5 = kinchain.load("ur5")
    opw = _dh([0.025, 0.455, 0.035, 0, 0, 0], [-PI / 2, 0, -PI / 2, PI / 2, -PI / 2, 0],
              [0.4, 0.03, 0, 0.42, 0, 0.08], "opw", pm)
    ur10 = _dh([0, -0.612, -0.5723, 0, 0, 0], [PI / 2, 0, 0, PI / 2, -PI / 2, 0],
               [0.1273, 0, 0, 0.163941, 0.1157, 0.0922], "ur10", pm)
    iiwa = _dh([0] * 7, [-PI / 2, PI / 2, PI / 2, -PI / 2, -PI / 2, PI / 2, 0],
               [0.36, 0, 0.42, 0, 0.4, 0, 0.126], "iiwa", np.tile([-2.9, 2.9], (7, 1)))
    return [
        ("ur5 (±2π)", ur5),
        ("ur5 (±π)", Chain.from_poe(ur5.screws, ur5.home, limits=pm, name="ur5pi")),
        ("ur10", ur10),
        ("puma560", kinchain.load("puma560")),
        ("opw", opw),
        ("opw calibrated", calibrated(opw, 0)),
        ("ur10 calibrated", calibrated(ur10, 1)),
        ("iiwa S-R-S", iiwa),
        ("iiwa S-R-S calibrated", calibrated(iiwa, 2)),
    ]


def calibrated(chain, seed):
    """A calibrated-like copy: every axis turned by ~1e-3 rad and moved by ~1 mm."""
    rng = np.random.default_rng(seed)
    S = np.array(chain.screws)
    w = S[:, :3] + rng.normal(0, 1e-3, (chain.dof, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    p = np.cross(S[:, :3], S[:, 3:]) + rng.normal(0, 1e-3, (chain.dof, 3))
    return Chain.from_poe(np.concatenate([w, -np.cross(w, p)], axis=1), chain.home, limits=chain.limits,
                          name=chain.name + "-calibrated")


def per_target(f, n, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


@contextlib.contextmanager
def numpy_closed_forms():
    """ik_all's numpy path: the compiled closed-form kernel hidden (as when it is not built)."""
    from kinchain.kinematics import _fast

    fn = getattr(_fast._ck, "closed6", None)
    if fn is not None:
        del _fast._ck.closed6
    try:
        yield
    finally:
        if fn is not None:
            _fast._ck.closed6 = fn


def kernel_table(sizes) -> None:
    from kinchain.kinematics import _fast

    if not (_fast.available() and hasattr(_fast._ck, "closed6")):
        print("(the compiled closed-form kernel is not built: no kernel table)\n")
        return
    load0 = os.getloadavg()[0]
    print("| robot | class | batch | solutions per target (mean) | `ik_all` compiled µs/target "
          "| `ik_all` compiled, CPU µs/target (1 thread) | `ik_all` numpy µs/target | speed-up "
          "| `ik` (numerical, 1 solution) µs/target |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for label, c in robots():
        lim = c.coordinate_limits
        for n in sizes:
            q = np.random.default_rng(1).uniform(lim[:, 0], lim[:, 1], (n, c.dof))
            T = c.fk(q)
            o = {"arm_angle": arm_angle(c, q)} if c.dof == 7 else {}  # each target's own arm angle
            res = c.ik_all(T, **o)
            tk = per_target(lambda c=c, T=T, o=o: c.ik_all(T, **o), n)
            tc = cpu_per_target(lambda c=c, T=T, o=o: c.ik_all(T, **o), n)
            slow = n * res.count.mean() > 1e6 or ("calibrated" in label and n > 1000)
            with numpy_closed_forms():
                tnp = per_target(lambda c=c, T=T, o=o: c.ik_all(T, **o), n, 1 if slow else 3)
            tn = per_target(lambda c=c, T=T: c.ik(T), n)
            print(f"| {label} | {res.method.replace('closed-form ', '')} | {n:,} | {res.count.mean():.1f} "
                  f"| {tk:,.1f} | {tc:,.1f} | {tnp:,.1f} | {tnp / tk:.1f}x | {tn:,.1f} |", flush=True)
    print(f"\nLoad average {load0:.1f} before the table, {os.getloadavg()[0]:.1f} after.\n")


def cpu_per_target(f, n, repeat=3):
    """CPU time of this process per target (µs), one kernel thread: what a target costs on a
    core of its own, whatever the other processes on a shared machine take of the wall time."""
    old = os.environ.get("KINCHAIN_NUM_THREADS")
    os.environ["KINCHAIN_NUM_THREADS"] = "1"
    try:
        best = np.inf
        for _ in range(repeat):
            t0 = time.process_time()
            f()
            best = min(best, time.process_time() - t0)
    finally:
        if old is None:
            del os.environ["KINCHAIN_NUM_THREADS"]
        else:
            os.environ["KINCHAIN_NUM_THREADS"] = old
    return best / n * 1e6


def rtb_table(n: int = 200) -> None:
    """Robotics Toolbox's analytic `ikine_a` of its DH Puma560 (one call per configuration
    letter set, 8 for all solutions) against `ik_all` of kinchain's puma560 (the same arm; RTB's
    table differs by ~3e-5 m), per target. Skipped without roboticstoolbox (bench extra)."""
    try:
        import roboticstoolbox as rtb
    except ImportError:
        print("(roboticstoolbox not installed: no RTB comparison)\n")
        return
    p560 = rtb.models.DH.Puma560()
    chain = kinchain.load("puma560")
    q = np.random.default_rng(2).uniform(-1.0, 1.0, (n, 6))
    T = chain.fk(q)
    configs = [a + b + c for a in "lr" for b in "ud" for c in "nf"]
    sub = T[: max(5, n // 20)]
    t0 = time.perf_counter()
    found = [sum(bool(p560.ikine_a(Ti, config=c).success) for c in configs) for Ti in sub]
    t_rtb = (time.perf_counter() - t0) / len(sub) * 1e6
    t_k = per_target(lambda: chain.ik_all(T), n)
    res = chain.ik_all(T)
    print("| robot | RTB `ikine_a`, 8 configurations µs/target | RTB solutions (mean) | kinchain `ik_all` "
          "µs/target (batch) | kinchain solutions (mean) | ratio |")
    print("|---|---:|---:|---:|---:|---:|")
    print(f"| puma560 | {t_rtb:,.0f} | {np.mean(found):.1f} | {t_k:,.1f} | {res.count.mean():.1f} | "
          f"{t_rtb / t_k:,.0f}x |")
    print(f"\nLoad average {os.getloadavg()[0]:.1f}.\n")


def position_robots():
    """4R/5R arms of the position families (standard DH, ±π; calibrated-like copies: every axis
    turned by ~1e-3 rad and moved by ~1 mm) and example-robot-data's SO-100 where installed."""

    def dh(a, alpha, d, name, theta=None):
        k = len(a)
        return DHRobot("standard", a=np.array(a, float), alpha=np.array(alpha, float), d=np.array(d, float),
                       theta=np.zeros(k) if theta is None else np.array(theta, float),
                       limits=np.tile([-PI, PI], (k, 1)), name=name).to_chain()

    def calibrated(c):
        rng = np.random.default_rng(2)
        S = np.array(c.screws)
        w = S[:, :3] + rng.normal(0, 1e-3, S[:, :3].shape)
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        p = np.cross(S[:, :3], S[:, 3:]) + rng.normal(0, 1e-3, w.shape)
        return Chain.from_poe(np.concatenate([w, -np.cross(w, p)], axis=1), c.home, limits=c.limits,
                              name=c.name + "-calibrated")

    off = np.arctan2(0.024, 0.128)
    omx = dh([0, np.hypot(0.128, 0.024), 0.124, 0.126], [PI / 2, 0, 0, 0], [0.077, 0, 0, 0], "omx",
             [0, -off, off, 0])
    wx = dh([0, 0.2, 0.2, 0, 0], [PI / 2, 0, 0, PI / 2, 0], [0.11, 0, 0, 0, 0.15], "wx5")
    out = [("OpenManipulator-X-like 4R", omx), ("WidowX-like 5R", wx),
           ("5R, tool 30 mm off the roll axis", dh([0, 0.11, 0.13, 0, 0.03], [PI / 2, 0, 0, PI / 2, 0],
                                                    [0.09, 0, 0, 0, 0.1], "so100ish", [0, 0.3, -0.3, PI / 2, 0])),
           ("4R, axes 1 ∩ 2 (q4 free)", dh([0, 0.3, 0.1, 0.08], [PI / 2, 0.4, -PI / 2, 0.7], [0.2, 0.0, 0.1, 0.05],
                                           "core12")),
           ("OpenManipulator-X-like calibrated", calibrated(omx)), ("WidowX-like calibrated", calibrated(wx))]
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        urdf = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))) / \
            "so_arm_description" / "urdf" / "so100.urdf"
        if urdf.is_file():
            out.append(("SO-100 (example-robot-data URDF)", kinchain.load(str(urdf), tip="gripper")))
    except importlib.metadata.PackageNotFoundError:
        pass
    return out


def position_table(n: int, n_fallback: int) -> None:
    """Position targets of 4R/5R arms (the position families: a closed-form core, the free
    parameters at the values of each target's own configuration) against the numerical solver's
    one solution and the 200-seed fallback that such a chain took before (clustered: a sample of
    the continuum, not the solutions at given free values)."""
    from kinchain.kinematics import ik as _ikm
    from kinchain.kinematics.ik_closed import _fallback, closed_form

    load0 = os.getloadavg()[0]
    print("| robot | class (core) | free parameters | solutions per target (mean) | own q found "
          "| `ik_all` 1 target µs | `ik_all` batch µs/target | `ik` (numerical, 1 solution) µs/target "
          "| fallback (200 seeds) µs/target |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    for label, c in position_robots():
        cf = closed_form(c)
        lim = c.coordinate_limits
        q = np.random.default_rng(1).uniform(lim[:, 0], lim[:, 1], (n, c.dof))
        p = c.fk(q)[:, :3, 3]
        v = q @ cf.free_rows.T
        res = c.ik_all(p, free=v)
        found = np.mean([res.count[i] > 0 and np.abs(res.solutions((i,)) - q[i]).max(axis=1).min() < 1e-6
                         for i in range(n)])
        t1 = per_target(lambda c=c, p=p, v=v: c.ik_all(p[0], free=v[0]), 1, 20)
        tb = per_target(lambda c=c, p=p, v=v: c.ik_all(p, free=v), n)
        tn = per_target(lambda c=c, p=p: c.ik(p), n)
        t0 = time.perf_counter()
        _fallback(c, p[:n_fallback], True, np.tile(_ikm._mid(c), (n_fallback, 1)), 1e-10, 200, 0)
        tf = (time.perf_counter() - t0) / n_fallback * 1e6
        print(f"| {label} | {res.method.replace('closed-form ', '')} ({cf.core_case}) | {', '.join(cf.free_names)} "
              f"| {res.count.mean():.1f} | {100 * found:.1f} % | {t1:,.0f} | {tb:,.1f} | {tn:,.1f} | {tf:,.0f} |",
              flush=True)
    print(f"\nLoad average {load0:.1f} before the table, {os.getloadavg()[0]:.1f} after; {n} targets per robot "
          f"({n_fallback} for the fallback).\n")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--n-fallback", type=int, default=20)
    ap.add_argument("--kernel-sizes", type=int, nargs="*", default=[1000, 10000])
    ap.add_argument("--kernel-only", action="store_true")
    ap.add_argument("--position-only", action="store_true", help="only the 4R/5R position families' table")
    args = ap.parse_args()
    print(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"numpy {np.__version__}, Python {platform.python_version()}, "
          f"KINCHAIN_NUM_THREADS={os.environ.get('KINCHAIN_NUM_THREADS', '(all cores)')}.\n")
    if args.position_only:
        position_table(args.n, args.n_fallback)
        return
    kernel_table(args.kernel_sizes)
    rtb_table()
    if args.kernel_only:
        return
    load0 = os.getloadavg()[0]
    t_start = time.perf_counter()
    rows = []
    for label, c in robots():
        lim = c.coordinate_limits
        q = np.random.default_rng(1).uniform(lim[:, 0], lim[:, 1], (args.n, c.dof))
        T = c.fk(q)
        opts = {}
        if c.dof == 7:  # the arm angle of each target's own configuration
            opts["arm_angle"] = arm_angle(c, q)
        res = c.ik_all(T, **opts)
        found = np.mean([np.abs(res.solutions((i,)) - q[i]).max(axis=1).min() < 1e-6 if res.count[i] else False
                         for i in range(args.n)])
        t1 = per_target(lambda c=c, T=T: c.ik_all(T[0]), 1, 20)
        tb = per_target(lambda c=c, T=T, o=opts: c.ik_all(T, **o), args.n)
        tbr = per_target(lambda c=c, T=T, q=q: c.ik(T, branch_of=q), args.n)
        tn = per_target(lambda c=c, T=T: c.ik(T), args.n)
        nf = args.n_fallback
        t0 = time.perf_counter()
        fb = kinchain.kinematics.ik_closed._fallback(
            c, T[:nf], False, np.tile(kinchain.kinematics.ik._mid(c), (nf, 1)), 1e-10, 200, 0)
        tf = (time.perf_counter() - t0) / nf * 1e6
        rows.append((label, res.method.replace("closed-form ", ""), float(res.count.mean()), found, t1, tb, tbr, tn,
                     tf, float(fb[1].mean())))
    print(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
          f"(shared with other agents: load average {load0:.1f} before, {os.getloadavg()[0]:.1f} after), "
          f"numpy {np.__version__}, Python {platform.python_version()}. {args.n} targets per robot.\n")
    print("| robot | class | solutions per target (mean) | own q found | `ik_all` 1 target µs "
          "| `ik_all` batch µs/target | `ik(branch_of=)` batch µs/target | `ik` (numerical, 1 solution) µs/target "
          "| fallback (200 seeds) µs/target | fallback solutions (mean) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.1f} | {100 * r[3]:.1f} % | {r[4]:,.0f} | {r[5]:,.1f} | {r[6]:,.1f} | "
              f"{r[7]:,.1f} | {r[8]:,.0f} | {r[9]:.1f} |")
    print(f"\nWall time {time.perf_counter() - t_start:.0f} s.")


if __name__ == "__main__":
    main()
