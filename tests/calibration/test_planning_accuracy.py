"""Pose planning and ISO 9283 style accuracy/repeatability."""

from __future__ import annotations

import numpy as np
import pytest
from calib_robots import generic_6r

from kinchain import KinchainError
from kinchain.calibration import Measurements, accuracy_repeatability, identifiability, plan_poses
from kinchain.calibration.model import as_model
from kinchain.lie import so3


def test_planned_poses_beat_random_ones():
    plan = plan_poses(generic_6r(), 12, candidates=300, seed=3)
    assert plan.q.shape == (12, 6) and len(set(plan.chosen.tolist())) == 12
    assert plan.indices["O1"] > plan.random_indices["O1"]
    # The planned set identifies everything the candidates can.
    ident = identifiability(as_model(generic_6r()), plan.q)
    assert ident.n_identifiable == plan.identifiability.n_identifiable == 30


@pytest.mark.parametrize("index", ["O2", "O3"])
def test_planning_other_indices(index):
    plan = plan_poses(generic_6r(), 10, candidates=150, index=index, seed=4)
    assert plan.indices[index] >= plan.random_indices[index]


def _greedy_by_eigenvalues(G, k, passes):
    """The D-optimal greedy + exchange choice the slow way: the log-determinant of every
    candidate sum from its eigenvalues (the planner uses the determinant lemma instead)."""
    K, p = G.shape[:2]
    eps = 1e-9 * np.trace(G.sum(0)) / p

    def ld(M):
        return np.sum(np.log(np.linalg.eigvalsh(M)), axis=-1)

    chosen, M = [], eps * np.eye(p)
    for _ in range(k):
        avail = np.setdiff1d(np.arange(K), chosen)
        j = int(avail[np.argmax(ld(M + G[avail]))])
        chosen.append(j)
        M = M + G[j]
    for _ in range(passes):
        improved = False
        for pos in range(k):
            Mi = M - G[chosen[pos]]
            avail = np.setdiff1d(np.arange(K), chosen)
            sc = ld(Mi + G[avail])
            if sc.max() > ld(M) * (1 + 1e-9) + 1e-12:
                chosen[pos] = int(avail[np.argmax(sc)])
                M, improved = Mi + G[chosen[pos]], True
        if not improved:
            break
    return chosen


@pytest.mark.parametrize("rows", [1, 3, 9])  # rank-deficient units, and full-rank ones (9 > p)
def test_determinant_lemma_choice_equals_the_eigenvalue_one(rows):
    from kinchain.calibration.planning import choose_units

    rng = np.random.default_rng(rows)
    B = rng.normal(size=(60, rows, 8)) * rng.uniform(0.1, 3.0, size=(1, 1, 8))
    G = np.swapaxes(B, 1, 2) @ B
    k = 12 if rows > 1 else 10  # rows = 1: the first 7 choices are before full rank
    assert choose_units(G, k, "O1", rows, 2) == _greedy_by_eigenvalues(G, k, 2)


def test_planning_from_given_candidates_and_errors():
    cand = np.random.default_rng(0).uniform(-1, 1, (40, 6))
    plan = plan_poses(generic_6r(), 8, candidates=cand)
    assert all(any(np.array_equal(row, c) for c in cand) for row in plan.q)
    with pytest.raises(KinchainError, match="k <= 40"):
        plan_poses(generic_6r(), 41, candidates=cand)
    with pytest.raises(KinchainError, match="index"):
        plan_poses(generic_6r(), 5, candidates=cand, index="O9")


def test_accuracy_and_repeatability_against_hand_computation():
    rng = np.random.default_rng(5)
    n = 30
    pc = np.array([0.5, 0.1, 0.3])
    Rc = so3.exp([0.1, 0.2, 0.3])
    offset = np.array([1e-3, -2e-3, 0.5e-3])
    spread = rng.normal(0, 2e-5, (n, 3))
    p = pc + offset + spread
    rot_off = np.array([0.0, 0.0, 1e-3])
    R = so3.exp(rot_off) @ so3.exp(rng.normal(0, 1e-5, (n, 3))) @ Rc
    m = Measurements(
        q=np.zeros((n, 1)),
        position=p,
        rotation=R,
        pose_id=("A",) * n,
        cmd_position=np.tile(pc, (n, 1)),
        cmd_rotation=np.tile(Rc, (n, 1, 1)),
    )
    rep = accuracy_repeatability(m)
    pose = rep.poses[0]
    pbar = p.mean(axis=0)
    assert pose["AP_p"] == pytest.approx(np.linalg.norm(pbar - pc), rel=1e-12)
    lj = np.linalg.norm(p - pbar, axis=1)
    assert pose["RP_l"] == pytest.approx(lj.mean() + 3 * lj.std(ddof=1), rel=1e-12)
    assert pose["AP_r"] == pytest.approx(1e-3, rel=0.05)
    assert 1e-5 < pose["RP_r"] < 1e-4
    assert rep.summary["AP_p_max"] == pose["AP_p"]


def test_accuracy_from_the_model_fk_and_errors():
    model = as_model(generic_6r())
    q = np.tile([0.1, 0.2, 0.3, 0.4, 0.5, 0.6], (4, 1))
    T = model.fk(q)
    m = Measurements(
        q=q,
        position=T[:, :3, 3] + [[1e-4, 0, 0], [-1e-4, 0, 0], [0, 1e-4, 0], [0, -1e-4, 0]],
        rotation=T[:, :3, :3],
        pose_id=("1",) * 4,
    )
    rep = accuracy_repeatability(m, model)
    assert rep.poses[0]["AP_p"] == pytest.approx(0.0, abs=1e-15)
    assert rep.poses[0]["RP_l"] == pytest.approx(1e-4, rel=1e-9)  # all at 0.1 mm, no spread
    with pytest.raises(KinchainError, match="pose_id"):
        accuracy_repeatability(Measurements(q=q, position=T[:, :3, 3]), model)
    with pytest.raises(KinchainError, match="no commanded pose"):
        accuracy_repeatability(m)
