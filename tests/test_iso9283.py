"""ISO 9283 static characteristics and test layout (kinchain.calibration.iso9283, _plan, the CLI).

The formulas are checked against a second implementation written here from the standard's text
(ISO 9283:1998, 7.2.1-7.2.5 and 7.3: loops over the visits, no shared helper), on simulated test
runs whose answers are known by construction (a visit pattern with equal distances from its
mean, a linear drift, offsets per approach direction) and on random ones.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinchain
from kinchain import KinchainError
from kinchain.calibration import Measurements, accuracy_repeatability
from kinchain.calibration.iso9283 import (
    Iso9283Data,
    distance_characteristics,
    drift_characteristics,
    iso9283_report,
    multidirectional_variation,
    pose_characteristics,
    read_iso9283,
)
from kinchain.calibration.iso9283_plan import CORNER_SIGNS, MIN_MARGIN, command_rows, plan_iso9283
from kinchain.cli import main
from kinchain.lie.coords import matrix_from_euler

# ------------------------------------------------------------ the standard's formulas, again


def iso_ap_rp(P, Pc):
    """7.2.1 / 7.2.2 written out: x̄ = Σx_j/n, AP_x = x̄ − x_c, AP_P = √(ΣAP_k²),
    l_j = √(Σ(x_j − x̄)²), RP_l = l̄ + 3 S_l, S_l = √(Σ(l_j − l̄)²/(n − 1))."""
    n = len(P)
    mean = [sum(p[k] for p in P) / n for k in range(3)]
    ap = [mean[k] - Pc[k] for k in range(3)]
    l = [math.sqrt(sum((p[k] - mean[k]) ** 2 for k in range(3))) for p in P]
    lbar = sum(l) / n
    S = math.sqrt(sum((x - lbar) ** 2 for x in l) / (n - 1))
    return math.sqrt(sum(a * a for a in ap)), ap, lbar + 3 * S


def iso_angle_stats(A, Ac):
    """AP_a = ā − a_c, RP_a = 3 √(Σ(a_j − ā)²/(n − 1)) for one angle."""
    n = len(A)
    abar = sum(A) / n
    return abar - Ac, 3 * math.sqrt(sum((a - abar) ** 2 for a in A) / (n - 1))


def iso_distance(P1, P2, C1, C2):
    """7.3: D_j = |P_1j − P_2j|, AD = D̄ − D_c, RD = 3 S_D; per axis D_xj = |x_1j − x_2j|."""
    n = len(P1)
    D = [math.dist(a, b) for a, b in zip(P1, P2, strict=True)]
    Dbar = sum(D) / n
    out = {"AD": Dbar - math.dist(C1, C2), "RD": 3 * math.sqrt(sum((d - Dbar) ** 2 for d in D) / (n - 1))}
    for k, ax in enumerate("xyz"):
        Dk = [abs(a[k] - b[k]) for a, b in zip(P1, P2, strict=True)]
        m = sum(Dk) / n
        out[f"AD{ax}"] = m - abs(C1[k] - C2[k])
        out[f"RD{ax}"] = 3 * math.sqrt(sum((d - m) ** 2 for d in Dk) / (n - 1))
    return out


# ------------------------------------------------------------ known answers


def test_rp_of_a_pattern_at_equal_distance_is_that_distance_and_ap_the_offset():
    pc = np.array([0.4, -0.1, 0.6])
    off = np.array([3e-4, -4e-4, 1.2e-3])
    r = 5e-5
    pattern = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]) * r
    P = pc + off + np.tile(pattern, (5, 1))  # 30 visits, every one r from the mean, S_l = 0
    out = pose_characteristics(P, pc)
    assert out["AP"] == pytest.approx(np.linalg.norm(off), rel=1e-9)
    assert [out["APx"], out["APy"], out["APz"]] == pytest.approx(off.tolist(), rel=1e-9)
    assert out["RP"] == pytest.approx(r, rel=1e-9)
    assert out["S_l"] == pytest.approx(0.0, abs=1e-15)
    assert out["n"] == 30


def test_pose_characteristics_equal_the_written_out_formulas_on_random_runs():
    rng = np.random.default_rng(1)
    for n in (2, 3, 12, 30):
        pc = rng.normal(size=3)
        P = pc + rng.normal(0, 1e-3, 3) + rng.normal(0, 5e-5, (n, 3)) * rng.uniform(0.2, 2.0, 3)
        ap, apk, rp = iso_ap_rp(P.tolist(), pc.tolist())
        out = pose_characteristics(P, pc)
        assert out["AP"] == pytest.approx(ap, rel=1e-10)
        assert [out["APx"], out["APy"], out["APz"]] == pytest.approx(apk, rel=1e-10)
        assert out["RP"] == pytest.approx(rp, rel=1e-10)


def test_orientation_accuracy_and_repeatability_per_angle():
    rng = np.random.default_rng(2)
    n = 30
    abc_c = np.array([0.3, -0.4, 1.1])
    d = np.array([2e-3, -1e-3, 5e-4])
    spread = rng.normal(0, 1e-4, (n, 3)) * [1.0, 2.0, 0.5]
    abc = abc_c + d + spread
    R, Rc = matrix_from_euler(abc, "xyz"), matrix_from_euler(abc_c, "xyz")
    P = np.tile([0.5, 0.0, 0.3], (n, 1)) + rng.normal(0, 1e-5, (n, 3))
    out = pose_characteristics(P, np.array([0.5, 0.0, 0.3]), R, Rc)
    for k, ang in enumerate("abc"):
        ap, rp = iso_angle_stats(abc[:, k].tolist(), abc_c[k])
        assert out[f"AP{ang}"] == pytest.approx(ap, rel=1e-8)
        assert out[f"RP{ang}"] == pytest.approx(rp, rel=1e-8)
    # R = Rz(c) Ry(b) Rx(a): a turn about x alone is an error in a only
    R1 = matrix_from_euler(np.array([[1e-3, 0, 0], [-1e-3, 0, 0]]), "xyz")
    o1 = pose_characteristics(np.zeros((2, 3)), np.zeros(3), R1 @ matrix_from_euler([0, 0, 0.0], "xyz"), np.eye(3))
    assert o1["RPa"] == pytest.approx(3 * math.sqrt(2) * 1e-3, rel=1e-9)
    assert o1["RPb"] == pytest.approx(0, abs=1e-12) and o1["APa"] == pytest.approx(0, abs=1e-12)


def test_orientation_near_a_equals_pi_does_not_average_to_zero():
    n = 10
    a = np.pi + np.linspace(-1e-3, 1e-3, n) + 2e-4  # straddles ±π
    R = matrix_from_euler(np.stack([a, np.zeros(n), np.zeros(n)], axis=1), "xyz")
    out = pose_characteristics(np.zeros((n, 3)), np.zeros(3), R, matrix_from_euler([np.pi, 0, 0], "xyz"))
    assert out["APa"] == pytest.approx(2e-4, abs=1e-10)
    assert out["RPa"] == pytest.approx(3 * np.std(a, ddof=1), rel=1e-6)


def test_vap_is_the_largest_distance_between_direction_means():
    pc = np.array([0.2, 0.3, 0.4])
    base = np.random.default_rng(3).normal(0, 2e-5, (30, 3))
    base -= base.mean(axis=0)  # means exactly pc + offset
    offs = {"+x": np.array([1e-4, 0, 0]), "-y": np.array([0, -2e-4, 0]), "-z": np.array([0, 0, 5e-5])}
    out = multidirectional_variation({h: pc + o + base for h, o in offs.items()})
    want = max(np.linalg.norm(offs[h] - offs[k]) for h in offs for k in offs)
    assert out["vAP"] == pytest.approx(want, rel=1e-9)
    assert set(out["pair"]) == {"+x", "-y"}
    with pytest.raises(KinchainError, match="at least 2 approach directions"):
        multidirectional_variation({"+x": base})


def test_distance_accuracy_and_repeatability():
    rng = np.random.default_rng(4)
    n = 30
    c1, c2 = np.array([0.3, 0.1, 0.2]), np.array([0.5, 0.35, 0.45])
    P1 = c1 + np.array([1e-4, 0, 0]) + rng.normal(0, 3e-5, (n, 3))
    P2 = c2 + np.array([-1e-4, 2e-4, 0]) + rng.normal(0, 3e-5, (n, 3))
    out = distance_characteristics(P1, P2, c1, c2)
    want = iso_distance(P1.tolist(), P2.tolist(), c1.tolist(), c2.tolist())
    for k, v in want.items():
        assert out[k] == pytest.approx(v, rel=1e-9, abs=1e-15), k
    # known answer: no scatter, pose 2 reached 0.3 mm farther along the line → AD = +0.3 mm, RD = 0
    u = (c2 - c1) / np.linalg.norm(c2 - c1)
    exact = distance_characteristics(np.tile(c1, (5, 1)), np.tile(c2 + 3e-4 * u, (5, 1)), c1, c2)
    assert exact["AD"] == pytest.approx(3e-4, rel=1e-9)
    assert exact["RD"] == pytest.approx(0.0, abs=1e-15)
    assert exact["ADx"] == pytest.approx(3e-4 * u[0], rel=1e-9)


def test_drift_of_a_linear_drift():
    n, delta = 30, 1e-6
    pc = np.zeros(3)
    P = np.array([[k * delta, 0.0, 0.0] for k in range(n)])
    d = drift_characteristics(P, pc, np.arange(n) * 60.0, block=10)
    # groups of 10: AP_1 = 4.5 δ, AP_3 = 24.5 δ; the spread of each group is the same
    assert [g["AP"] for g in d["groups"]] == pytest.approx([4.5 * delta, 14.5 * delta, 24.5 * delta], rel=1e-9)
    assert d["dAP"] == pytest.approx(20 * delta, rel=1e-9)
    assert d["dRP"] == pytest.approx(0.0, abs=1e-15)
    # the order is that of the time stamps, not of the rows
    perm = np.random.default_rng(0).permutation(n)
    d2 = drift_characteristics(P[perm], pc, (np.arange(n) * 60.0)[perm], block=10)
    assert d2["dAP"] == pytest.approx(d["dAP"], rel=1e-9)
    assert drift_characteristics(P[:10], pc, np.arange(10), block=10) is None
    # a last group shorter than half a block joins the one before
    assert [g["n"] for g in drift_characteristics(P[:23], pc, np.arange(23), block=10)["groups"]] == [10, 13]
    assert [g["n"] for g in drift_characteristics(P[:25], pc, np.arange(25), block=10)["groups"]] == [10, 10, 5]
    with pytest.raises(KinchainError, match="block"):
        drift_characteristics(P, pc, np.arange(n), block=1)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3), st.integers(2, 15), st.integers(0, 10**6))
def test_repeatability_ignores_a_shift_and_accuracy_follows_it(shift, n, seed):
    rng = np.random.default_rng(seed)
    pc = rng.normal(size=3)
    P = pc + rng.normal(0, 1e-4, (n, 3))
    a = pose_characteristics(P, pc, intervals=False)
    b = pose_characteristics(P + shift, pc, intervals=False)
    c = pose_characteristics(P + shift, pc + shift, intervals=False)
    assert b["RP"] == pytest.approx(a["RP"], rel=1e-6, abs=1e-12)
    assert c["AP"] == pytest.approx(a["AP"], rel=1e-6, abs=1e-12)
    assert b["APx"] == pytest.approx(a["APx"] + shift[0], abs=1e-9)
    # and the order of the visits does not matter
    d = pose_characteristics(P[::-1], pc, intervals=False)
    assert d["RP"] == pytest.approx(a["RP"], rel=1e-9, abs=1e-15)


def test_confidence_intervals_hold_the_estimates():
    rng = np.random.default_rng(6)
    pc = np.zeros(3)
    P = pc + np.array([2e-4, 0, 0]) + rng.normal(0, 3e-5, (30, 3))
    out = pose_characteristics(P, pc)
    ci = out["ci"]
    for k in ("APx", "APy", "APz", "AP", "RP"):
        assert ci[k][0] <= out[k] <= ci[k][1], k
    assert ci["S_l"][0] < out["S_l"] < ci["S_l"][1]
    assert "AP" not in pose_characteristics(P[:5], pc)["ci"]  # no bootstrap for n < 10


def test_pose_characteristics_refuse_bad_input():
    with pytest.raises(KinchainError, match="at least 2 visits"):
        pose_characteristics(np.zeros((1, 3)), np.zeros(3))
    with pytest.raises(KinchainError, match=r"shape \(n, 3\)"):
        pose_characteristics(np.zeros((4, 2)), np.zeros(3))


# ------------------------------------------------------------ a simulated test run


@functools.lru_cache(maxsize=4)
def _plan(robot):
    return plan_iso9283(kinchain.load(robot))


def _simulated_run(robot="puma560", cycles=10, seed=0, offset=(4e-4, -2e-4, 1e-4), noise=2e-5, vap_shift=5e-5,
                   drift=0.0):
    """A plan's command rows with attained poses: offset + noise, direction +x shifted, drift in x."""
    plan = dataclasses.replace(_plan(robot), cycles=cycles)
    header, rows = command_rows(plan)
    rng = np.random.default_rng(seed)
    out = []
    for k, r in enumerate(rows):
        d = dict(zip(header, r, strict=True))
        p = np.array([d["cmd_x"], d["cmd_y"], d["cmd_z"]]) + offset + rng.normal(0, noise, 3)
        if d["direction"] == "+x":
            p[0] += vap_shift
        p[0] += drift * k
        out.append({**d, "x": p[0], "y": p[1], "z": p[2], "qw": d["cmd_qw"], "qx": d["cmd_qx"], "qy": d["cmd_qy"],
                    "qz": d["cmd_qz"], "time": 5.0 * k})
    return plan, out


def _write(path, rows):
    keys = list(rows[0])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in rows:
            w.writerow([r[k] if isinstance(r[k], str) else repr(float(r[k])) if not isinstance(r[k], int) else r[k]
                        for k in keys])


def test_report_of_a_simulated_run_against_the_written_out_formulas(tmp_path):
    plan, rows = _simulated_run()
    path = tmp_path / "run.csv"
    _write(path, rows)
    data = read_iso9283(path)
    assert data.direction is not None and data.cycle is not None and data.time is not None
    rep = iso9283_report(data)
    assert [p["pose_id"] for p in rep.poses] == ["P1", "P5", "P4", "P3", "P2"]
    for p in rep.poses:
        vis = [r for r in rows if r["pose_id"] == p["pose_id"] and r["direction"] == "cycle"]
        P = [[r["x"], r["y"], r["z"]] for r in vis]
        ap, _, rp = iso_ap_rp(P, [vis[0]["cmd_x"], vis[0]["cmd_y"], vis[0]["cmd_z"]])
        assert p["n"] == 10
        assert p["AP"] == pytest.approx(ap, rel=1e-9)
        assert p["RP"] == pytest.approx(rp, rel=1e-9)
        assert p["APx"] == pytest.approx(4e-4, abs=4 * 2e-5 / math.sqrt(10))
        assert abs(p["APa"]) < 1e-9  # orientation reached as commanded
    assert {v["pose_id"] for v in rep.vap} == {"P1", "P2", "P4"}
    for v in rep.vap:
        assert set(v["n"]) == {"+x", "+y", "+z", "-x", "-y", "-z"} & set(v["n"])
        assert len(v["n"]) == 3 and "cycle" not in v["n"]
        means = {}
        for h in v["n"]:
            vis = [[r["x"], r["y"], r["z"]] for r in rows if r["pose_id"] == v["pose_id"] and r["direction"] == h]
            means[h] = np.mean(vis, axis=0)
        want = max(np.linalg.norm(means[h] - means[k]) for h in means for k in means)
        assert v["vAP"] == pytest.approx(want, rel=1e-9)
    (dist,) = rep.distance
    assert (dist["pose_from"], dist["pose_to"]) == ("P2", "P4")
    by_cycle = {}
    for r in rows:
        if r["direction"] == "cycle" and r["pose_id"] in ("P2", "P4"):
            by_cycle.setdefault(r["cycle"], {})[r["pose_id"]] = [r["x"], r["y"], r["z"]]
    cyc = sorted(by_cycle)
    want = iso_distance([by_cycle[c]["P2"] for c in cyc], [by_cycle[c]["P4"] for c in cyc],
                        plan.poses["P2"][:3, 3].tolist(), plan.poses["P4"][:3, 3].tolist())
    for k, v in want.items():
        assert dist[k] == pytest.approx(v, rel=1e-8, abs=1e-13), k
    assert len(rep.drift) == 0  # 10 visits per pose: one group of 10
    assert "AP" in rep.text() and "vAP" in rep.text()


def test_drift_found_in_a_run_with_time_stamps(tmp_path):
    _, rows = _simulated_run(cycles=30, noise=1e-6, drift=1e-7, vap_shift=0.0)
    _write(tmp_path / "run.csv", rows)
    rep = iso9283_report(read_iso9283(tmp_path / "run.csv"), drift_block=10)
    d = {x["pose_id"]: x for x in rep.drift}
    assert set(d) == {"P1", "P2", "P3", "P4", "P5"} and d["P1"]["key"] == "time"
    # each pose is visited every 5 rows: 20 groups-of-10 ... the x offset grows 5·10·1e-7 per group
    assert d["P1"]["dAP"] == pytest.approx(abs(d["P1"]["groups"][-1]["AP"] - d["P1"]["groups"][0]["AP"]))
    assert d["P1"]["dAP"] > 5e-6


def test_read_iso9283_errors_name_file_and_line(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("pose_id,cycle,x,y,z,cmd_x,cmd_y,cmd_z\nP1,1,0,0,0,0,0,0\nP1,1.5,0,0,0,0,0,0\n")
    with pytest.raises(KinchainError, match=r"bad.csv.*line 3.*cycle"):
        read_iso9283(p)
    p.write_text("x,y,z\n0,0,0\n0,0,0\n")
    with pytest.raises(KinchainError, match="pose_id"):
        read_iso9283(p)
    p.write_text("pose_id,x,y,z,cmd_x,cmd_y,cmd_z\nA,0,0,0,0,0,0\nA,0,0,0,1,0,0\n")
    with pytest.raises(KinchainError, match="commanded positions differ"):
        iso9283_report(read_iso9283(p))


def test_the_accuracy_command_uses_the_same_numbers():
    rng = np.random.default_rng(8)
    n = 20
    pc = np.array([0.3, 0.2, 0.1])
    P = pc + np.array([1e-4, 0, 0]) + rng.normal(0, 2e-5, (n, 3))
    m = Measurements(q=np.zeros((n, 0)), position=P, pose_id=("A",) * n, cmd_position=np.tile(pc, (n, 1)))
    acc = accuracy_repeatability(m).poses[0]
    iso = iso9283_report(Iso9283Data(m)).poses[0]
    assert acc["AP_p"] == iso["AP"] and acc["RP_l"] == iso["RP"] and acc["APx"] == iso["APx"]


# ------------------------------------------------------------ plans for built-in robots


def _check_layout(plan, chain):
    c, s, f = plan.center, plan.side, plan.fraction
    C = plan.corners
    assert np.allclose(C, c + 0.5 * s * CORNER_SIGNS)
    L = math.sqrt(3) * s
    P = {k: T[:3, 3] for k, T in plan.poses.items()}
    assert np.allclose(P["P1"], c)
    for pid, (corner, other) in {"P2": (0, 6), "P3": (1, 7), "P4": (6, 0), "P5": (7, 1)}.items():
        assert np.linalg.norm(P[pid] - C[corner]) == pytest.approx(f * L, rel=1e-9)
        assert np.linalg.norm(P[pid] - C[other]) == pytest.approx((1 - f) * L, rel=1e-9)  # on the diagonal
    # the test plane C1-C2-C7-C8 holds all five poses
    nrm = np.cross(C[1] - C[0], C[7] - C[0])
    for p in P.values():
        assert abs(np.dot(p - C[0], nrm)) < 1e-9 * s**2
    # one orientation for all, reached within the joint limits
    R0 = plan.poses["P1"][:3, :3]
    lim = chain.coordinate_limits
    for pid, T in plan.poses.items():
        q = plan.q[pid]
        Tq = chain.fk(q)
        assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < 1e-6
        if plan.orientation == "fixed":
            assert np.allclose(T[:3, :3], R0)
            assert np.allclose(Tq[:3, :3], T[:3, :3], atol=1e-6)
        if lim is not None:
            assert np.all(q >= lim[:, 0] - 1e-12) and np.all(q <= lim[:, 1] + 1e-12)
            room = np.min(np.minimum(q - lim[:, 0], lim[:, 1] - q) / (lim[:, 1] - lim[:, 0]))
            assert room >= MIN_MARGIN or any(pid in n for n in plan.notes)
    for a in plan.approaches:
        assert a["pose_id"] in ("P1", "P2", "P4")
        move = plan.poses[a["pose_id"]][:3, 3] - a["start"]
        assert np.count_nonzero(np.abs(move) > 1e-12) == 1  # parallel to a base axis
        assert np.linalg.norm(chain.fk(a["q_start"])[:3, 3] - a["start"]) < 1e-6
    assert len({a["direction"] for a in plan.approaches if a["pose_id"] == "P1"}) == 3


@pytest.mark.parametrize("name", ["ur5", "puma560", "panda", "rrrp"])
def test_plan_for_builtin_robots(name):
    chain = kinchain.load(name)
    plan = plan_iso9283(chain)
    assert plan.ok, [c for c in plan.checks if not c["success"]]
    assert plan.side > 0.05
    _check_layout(plan, chain)
    assert plan.orientation == ("fixed" if chain.dof >= 6 else "free")


def test_plan_of_a_given_cube_and_one_out_of_reach():
    chain = kinchain.load("ur5")
    plan = plan_iso9283(chain, center=[0.1, 0.4, 0.2], side=0.3, fraction=0.12, cycles=3)
    assert plan.ok and not plan.searched and plan.side == 0.3
    _check_layout(plan, chain)
    far = plan_iso9283(chain, center=[3.0, 0.0, 0.0], side=0.2)
    assert not far.ok and not any(c["success"] for c in far.checks if c["what"].startswith("P"))
    with pytest.raises(KinchainError, match="fraction"):
        plan_iso9283(chain, fraction=0.2)
    with pytest.raises(KinchainError, match="no cube"):
        plan_iso9283(kinchain.load("planar3r"))


def test_command_rows_cycle_and_directions():
    plan = dataclasses.replace(_plan("puma560"), cycles=4)
    header, rows = command_rows(plan)
    pose = [r for r in rows if r[1] == "pose"]
    assert [r[3] for r in pose[:5]] == ["P1", "P5", "P4", "P3", "P2"]  # the standard's cycle
    assert len(pose) == 20 and len(rows) == 20 + 9 * 4
    assert {r[2] for r in rows} == {1, 2, 3, 4}
    assert header[:5] == ["step", "test", "cycle", "pose_id", "direction"]


# ------------------------------------------------------------ the CLI


def test_cli_plan_then_report(tmp_path, capsys):
    cmd = tmp_path / "cmd.csv"
    argv = ["iso9283", "plan", "puma560", "--cycles", "10", "-o", str(cmd), "--json", str(tmp_path / "plan.json")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "test plane C1-C2-C7-C8" in out and "reached within the joint limits" in out
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert plan["ok"] and set(plan["poses"]) == {"P1", "P2", "P3", "P4", "P5"}
    lines = [ln for ln in cmd.read_text().splitlines() if not ln.startswith("#")]
    assert len(lines) == 1 + 50 + 90
    # the command file with measured columns added is a test run
    _, rows = _simulated_run(cycles=10)
    _write(tmp_path / "run.csv", rows)
    assert main(["iso9283", "report", str(tmp_path / "run.csv"), "--json", str(tmp_path / "rep.json")]) == 0
    out = capsys.readouterr().out
    assert "pose accuracy AP" in out
    rep = json.loads((tmp_path / "rep.json").read_text())
    api = iso9283_report(read_iso9283(tmp_path / "run.csv")).to_dict()
    assert rep["poses"][0]["AP"] == api["poses"][0]["AP"]
    assert rep["provenance"]["sha256"] and rep["standard"] == "ISO 9283:1998"
    # without cmd_* columns the commanded poses are --robot's FK at the rows' joint values
    _write(tmp_path / "runq.csv", [{k: v for k, v in r.items() if not k.startswith("cmd_")} for r in rows])
    assert main(["iso9283", "report", str(tmp_path / "runq.csv"), "--robot", "puma560", "--json",
                 str(tmp_path / "repq.json")]) == 0
    repq = json.loads((tmp_path / "repq.json").read_text())
    assert [p["AP"] for p in repq["poses"]] == pytest.approx([p["AP"] for p in rep["poses"]], rel=1e-6)
    assert main(["iso9283", "report", str(tmp_path / "run.csv"), "--pairs", "P1:nope"]) == 2
    assert "nope" in capsys.readouterr().err
