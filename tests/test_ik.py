"""Inverse kinematics (kinchain.kinematics.ik, Chain.ik): reached targets checked by forward
kinematics (an independent route), limits, batching, seeds, null space, errors."""

from __future__ import annotations

import numpy as np
import pytest

import kinchain
from kinchain.kinematics.ik import seed_range, solve_ik


def _targets(chain, n, seed=1):
    lo, hi = seed_range(chain)
    q = np.random.default_rng(seed).uniform(lo, hi, (n, chain.dof))
    return q, chain.fk(q)


@pytest.mark.parametrize(("name", "rate"), [("ur5", 0.98), ("panda", 0.98), ("puma560", 0.9), ("rrprrr", 0.98)])
def test_random_reachable_poses_are_reached(name, rate):
    # the PUMA's narrow joint ranges leave local minima against the limits: fewer are reached
    # with 10 seeds (98 % with 20, measured on 1000 targets)
    chain = kinchain.load(name)
    _, T = _targets(chain, 200)
    r = chain.ik(T)
    assert r.success.mean() >= rate
    ok = r.success
    assert np.all(r.position_error[ok] <= 1e-10) and np.all(r.rotation_error[ok] <= 1e-10)
    # the reported residuals are those of the returned q (FK, the independent route)
    Tq = chain.fk(r.q)
    np.testing.assert_allclose(Tq[ok], T[ok], atol=1e-9)
    np.testing.assert_allclose(r.position_error, np.linalg.norm(Tq[:, :3, 3] - T[:, :3, 3], axis=1), atol=1e-12)
    lim = chain.coordinate_limits
    if lim is not None:
        assert np.all(r.q >= lim[:, 0]) and np.all(r.q <= lim[:, 1])


def test_position_targets():
    chain = kinchain.load("ur5")
    _, T = _targets(chain, 100, seed=2)
    r = chain.ik(T[:, :3, 3])
    assert r.success.all()
    np.testing.assert_allclose(chain.fk(r.q)[:, :3, 3], T[:, :3, 3], atol=1e-10)
    assert np.all(r.rotation_error == 0)


def test_batched_equals_loop():
    chain = kinchain.load("puma560")
    _, T = _targets(chain, 6, seed=3)
    r = chain.ik(T.reshape(2, 3, 4, 4))
    assert r.q.shape == (2, 3, 6) and r.success.shape == (2, 3)
    for i in range(6):
        one = chain.ik(T[i])
        assert bool(one.success) == bool(r.success.reshape(-1)[i])
        np.testing.assert_allclose(one.q, r.q.reshape(-1, 6)[i], atol=1e-9)


def test_seed_q0_gives_the_nearby_solution():
    chain = kinchain.load("ur5")
    q = np.array([0.3, -1.2, 1.0, -0.5, 0.8, 0.1])
    r = chain.ik(chain.fk(q), q0=q + 0.01)
    assert r.success and r.seeds_used == 1
    np.testing.assert_allclose(r.q, q, atol=1e-9)


def test_nullspace_moves_towards_the_reference():
    panda = kinchain.load("panda")
    q_true, T = _targets(panda, 50, seed=4)
    q0 = q_true + np.random.default_rng(5).normal(0, 0.2, q_true.shape)
    q0 = np.clip(q0, panda.coordinate_limits[:, 0], panda.coordinate_limits[:, 1])
    free = panda.ik(T, q0, nullspace=False)
    held = panda.ik(T, q0)
    both = free.success & held.success
    assert both.mean() > 0.9
    np.testing.assert_allclose(panda.fk(held.q[both]), T[both], atol=1e-9)
    d_free = np.linalg.norm(free.q[both] - q0[both], axis=1)
    d_held = np.linalg.norm(held.q[both] - q0[both], axis=1)
    assert np.all(d_held <= d_free + 1e-9) and d_held.mean() < d_free.mean()


def test_intermediate_frame():
    chain = kinchain.load("panda")
    q, _ = _targets(chain, 20, seed=6)
    T4 = chain.fk(q, frame="frame4")
    r = chain.ik(T4[:, :3, 3], frame="frame4")
    assert r.success.all()
    np.testing.assert_allclose(chain.fk(r.q, frame="frame4")[:, :3, 3], T4[:, :3, 3], atol=1e-10)


def test_unreachable_target_is_flagged():
    chain = kinchain.load("ur5")
    T = np.eye(4)
    T[:3, 3] = [5.0, 0, 0]  # far beyond the reach (~1 m)
    r = chain.ik(T, seeds=3)
    assert not r.success and r.position_error > 3.0 and r.seeds_used == 3


def test_deterministic():
    chain = kinchain.load("panda")
    _, T = _targets(chain, 30, seed=7)
    a, b = chain.ik(T), chain.ik(T)
    np.testing.assert_array_equal(a.q, b.q)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"target": np.zeros((2, 5))}, "target"),
        ({"target": np.eye(4), "q0": np.zeros(5)}, "q0"),
        ({"target": np.eye(4), "seeds": 0}, "seeds"),
        ({"target": np.eye(4), "tol_position": -1.0}, "tol_position"),
        ({"target": np.eye(4), "q0": np.full(6, 10.0)}, "within the joint limits"),
    ],
)
def test_bad_inputs(kwargs, match):
    chain = kinchain.load("ur5")
    with pytest.raises(kinchain.KinchainError, match=match):
        solve_ik(chain, **kwargs)
