"""Inverse kinematics, side by side in one run: kinchain `Chain.ik` (compiled kernel, and the
batched numpy reference), Robotics
Toolbox for Python's compiled `ik_LM` / `ik_NR` (C++ behind `ETS`), and pinocchio's CLIK loop
(the damped-pseudo-inverse loop of pinocchio's documentation, in Python over pinocchio's C++
FK/Jacobian).

The same robots for all three: RTB's DH models of the UR5 and the Panda (`rtb.models.DH`),
rebuilt as a kinchain `DHRobot` (FK checked equal to 1e-12) and exported to URDF for
pinocchio. Targets: FK of configurations uniform within the joint limits (reachable). Success:
position residual <= 1e-10 m and rotation residual <= 1e-10 rad, checked here by kinchain's FK
for every solver, with up to 10 seeds (random restarts within the limits). Time per solved
target = wall time of the whole batch / number solved.

    python bench/bench_ik.py [--n 500] [--n-pin 100]

Needs the `bench` extra: pip install 'kinchain[bench]'.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings

import numpy as np

import kinchain
import kinchain.urdf
from kinchain.lie.so3 import _log

TOL = 1e-10


def kinchain_robot(r):
    conv = "modified" if r.mdh else "standard"
    n = r.n
    return kinchain.DHRobot(
        conv,
        a=[lk.a for lk in r.links], alpha=[lk.alpha for lk in r.links], d=[lk.d for lk in r.links],
        theta=[lk.offset for lk in r.links], joint_types=["revolute"] * n,
        limits=np.asarray(r.qlim).T, base=r.base.A, tool=r.tool.A, name=r.name,
    ).to_chain()


def residuals(chain, q, T):
    Tq = chain.fk(q)
    pe = np.linalg.norm(Tq[:, :3, 3] - T[:, :3, 3], axis=1)
    re = np.linalg.norm(_log(T[:, :3, :3] @ np.swapaxes(Tq[:, :3, :3], 1, 2)), axis=1)
    return pe, re


def run_rtb(r, chain, T, lo, hi, method):
    ets = r.ets()
    rng = np.random.default_rng(0)
    qs = np.zeros((len(T), chain.dof))
    t0 = time.perf_counter()
    for i, Ti in enumerate(T):
        q0 = rng.uniform(lo, hi)
        # tol on E = ½ eᵀe: 1e-22 asks for |e| ≲ 1.4e-11
        sol = getattr(ets, method)(Ti, q0=q0, ilimit=100, slimit=10, tol=1e-22, joint_limits=True)
        qs[i] = sol.q
    return qs, time.perf_counter() - t0


def run_pin(chain, T, lo, hi, n_seeds=10):
    import pinocchio as pin

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = pin.buildModelFromXML(kinchain.urdf.chain_to_urdf(chain))
    data = model.createData()
    fid = model.getFrameId(chain.frame_names[-1])
    rng = np.random.default_rng(0)
    qs = np.zeros((len(T), chain.dof))
    t0 = time.perf_counter()
    for i, Ti in enumerate(T):
        oMdes = pin.SE3(Ti[:3, :3], Ti[:3, 3])
        q = pin.neutral(model)
        for _s in range(n_seeds):
            for _it in range(200):  # the CLIK loop of pinocchio's documentation (DT = 1)
                pin.framesForwardKinematics(model, data, q)
                iMd = data.oMf[fid].actInv(oMdes)
                err = pin.log(iMd).vector
                if np.linalg.norm(err) < TOL / 2:
                    break
                J = pin.computeFrameJacobian(model, data, q, fid)
                J = -np.dot(pin.Jlog6(iMd.inverse()), J)
                v = -J.T.dot(np.linalg.solve(J.dot(J.T) + 1e-12 * np.eye(6), err))
                q = np.clip(pin.integrate(model, q, v), lo, hi)
            else:
                q = rng.uniform(lo, hi)
                continue
            break
        qs[i] = q
    return qs, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--n-pin", type=int, default=100)
    args = ap.parse_args()
    import roboticstoolbox as rtb

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.2f}; kinchain backend {kinchain.get_backend()}, "
          f"compiled kernels {'yes' if kinchain.kinematics._fast.available() else 'no'}")
    print("| robot | solver | targets | success | max residual (solved) m / rad | time per solved target |")
    print("|---|---|---:|---:|---:|---:|")
    for r in (rtb.models.DH.UR5(), rtb.models.DH.Panda()):
        chain = kinchain_robot(r)
        lo, hi = np.asarray(r.qlim)
        rng = np.random.default_rng(1)
        qt = rng.uniform(lo, hi, (args.n, chain.dof))
        T = chain.fk(qt)
        assert np.abs(np.array([r.fkine(q).A for q in qt[:20]]) - T[:20]).max() < 1e-12
        rows = []
        variants = [
            ("kinchain Chain.ik, compiled, 1 thread", {"backend": "fast"}, "1"),
            ("kinchain Chain.ik, compiled, all threads", {"backend": "fast"}, ""),
            ("kinchain Chain.ik, numpy reference", {"backend": "numpy"}, "1"),
        ]
        for label, kw, threads in variants:
            os.environ["KINCHAIN_NUM_THREADS"] = threads
            t0 = time.perf_counter()
            res = chain.ik(T, seeds=10, **kw)
            rows.append((label, res.q, time.perf_counter() - t0, len(T)))
        os.environ["KINCHAIN_NUM_THREADS"] = ""
        for m in ("ik_LM", "ik_NR"):
            q, dt = run_rtb(r, chain, T, lo, hi, m)
            rows.append((f"RTB {m} (C++)", q, dt, len(T)))
        q, dt = run_pin(chain, T[: args.n_pin], lo, hi)
        rows.append(("pinocchio CLIK loop", q, dt, args.n_pin))
        for name, q, dt, k in rows:
            pe, re = residuals(chain, q, T[:k])
            inside = np.all((q >= lo - 1e-12) & (q <= hi + 1e-12), axis=1)
            ok = (pe <= TOL) & (re <= TOL) & inside
            worst = f"{pe[ok].max():.1e} / {re[ok].max():.1e}" if ok.any() else "-"
            per = f"{dt / max(ok.sum(), 1) * 1e6:,.1f} µs"
            print(f"| {r.name} | {name} | {k} | {100 * ok.mean():.1f} % | {worst} | {per} |", flush=True)


if __name__ == "__main__":
    main()
