"""Inverse kinematics (kinchain.kinematics.ik, Chain.ik): reached targets checked by forward
kinematics (an independent route), limits, batching, seeds, null space, errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import kinchain
from kinchain.kinematics.ik import _scrambled_halton, seed_range, solve_ik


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


def test_restart_sequence_is_a_scrambled_halton_sequence():
    # Owen's digit scrambling keeps the van der Corput stratification of each coordinate: the
    # first b^m points of the base-b coordinate lie one in each interval [j/b^m, (j+1)/b^m)
    for random_state in (0, 1, 12345):
        for d, base in ((0, 2), (1, 3), (2, 5), (5, 13)):
            for m in (1, 2, 3) if base < 13 else (1, 2):
                u = _scrambled_halton(d + 1, base**m, random_state)[:, d]
                assert sorted(np.floor(u * base**m).astype(int)) == list(range(base**m))
    a = _scrambled_halton(7, 50, 0)
    assert a.shape == (50, 7) and np.all((a >= 0) & (a < 1))
    np.testing.assert_array_equal(a, _scrambled_halton(7, 50, 0))  # deterministic
    np.testing.assert_array_equal(a[:9], _scrambled_halton(7, 9, 0))  # a prefix of the sequence
    assert not np.allclose(a, _scrambled_halton(7, 50, 1))  # the seed changes the scrambling
    # scrambled, not the plain sequence (whose first point is 0 and second is (1/2, 1/3, 1/5, ...))
    assert not np.allclose(a[1], [1 / 2, 1 / 3, 1 / 5, 1 / 7, 1 / 11, 1 / 13, 1 / 17])
    # more coordinates than the built-in prime table: bases continue with the next primes
    u = _scrambled_halton(30, 113, 0)[:, 29]  # the 30th prime is 113
    assert sorted(np.floor(u * 113).astype(int)) == list(range(113))


def test_restart_sequence_needs_no_scipy_stats_or_numpy_random():
    # the first IK call in a process must not pay for importing scipy.stats (~1 s) or
    # numpy.random (~15 ms); run in a fresh interpreter so earlier imports do not hide it
    code = (
        "import sys, kinchain; c = kinchain.load('ur5'); c.ik(c.fk([0.1, -1, 1.2, -0.3, 0.5, 0.2]));"
        "print(sorted(m for m in sys.modules if m.startswith(('scipy.stats', 'numpy.random'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"target": np.zeros((2, 5))}, "target"),
        ({"target": np.eye(4), "q0": np.zeros(5)}, "q0"),
        ({"target": np.eye(4), "seeds": 0}, "seeds"),
        ({"target": np.eye(4), "tol_position": -1.0}, "tol_position"),
        ({"target": np.eye(4), "q0": np.full(6, 10.0)}, "within the joint limits"),
        ({"target": np.eye(4), "random_state": -1}, "random_state"),
        ({"target": np.eye(4), "random_state": 0.5}, "random_state"),
    ],
)
def test_bad_inputs(kwargs, match):
    chain = kinchain.load("ur5")
    with pytest.raises(kinchain.KinchainError, match=match):
        solve_ik(chain, **kwargs)


MIMIC = """<robot name="m"><link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
  <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="j2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
  <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="j3" type="revolute"><parent link="c"/><child link="d"/><origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>
  <limit lower="-2" upper="2" effort="1" velocity="1"/><mimic joint="j2" multiplier="0.5" offset="0.1"/></joint>
<joint name="j4" type="prismatic"><parent link="d"/><child link="e"/><origin xyz="0.3 0 0"/><axis xyz="1 0 0"/>
  <limit lower="0" upper="0.2" effort="1" velocity="1"/></joint>
</robot>"""


@pytest.mark.skipif(not kinchain.kinematics._fast.available(), reason="compiled kernels not built")
@pytest.mark.parametrize("name", ["ur5", "panda", "rrprrr", "mimic"])
def test_compiled_kernel_equals_numpy_reference(name):
    import kinchain.urdf as ku

    chain = ku.parse_urdf(MIMIC).chain() if name == "mimic" else kinchain.load(name)
    _, T = _targets(chain, 100, seed=8)
    target = T[:, :3, 3] if name == "mimic" else T  # 3 coordinates: positions
    a = chain.ik(target, backend="numpy", nullspace=False)
    b = chain.ik(target, backend="fast", nullspace=False)
    assert a.success.mean() >= 0.95
    same = (a.seeds_used == b.seeds_used) & a.success & b.success
    assert np.mean(a.success == b.success) >= 0.98 and same.mean() >= 0.95
    np.testing.assert_allclose(a.q[same], b.q[same], atol=1e-8)
    np.testing.assert_array_equal(a.iterations[same], b.iterations[same])
    got = chain.fk(b.q[b.success])
    if name == "mimic":
        np.testing.assert_allclose(got[:, :3, 3], target[b.success], atol=1e-10)
    else:
        np.testing.assert_allclose(got, T[b.success], atol=1e-9)


def test_wrapping_at_half_turn_limits():
    # limits of exactly ±π: the solution just past π is reached as the angle just past -π
    ur5 = kinchain.load("ur5")
    c = kinchain.Chain.from_poe(ur5.screws, ur5.home, limits=np.tile([-np.pi, np.pi], (6, 1)))
    q = np.array([3.1, -1.0, 1.2, -0.3, 0.5, -3.1])
    # from q0 the steps of joints 1 and 6 cross ∓π; clipped there they would stall
    r = c.ik(c.fk(q), q0=np.array([-3.0, -1.0, 1.2, -0.3, 0.5, 3.0]), seeds=1, backend="numpy")
    assert r.success
    np.testing.assert_allclose(r.q, q, atol=1e-9)
    r = c.ik(c.fk(q), q0=np.array([-3.0, -1.0, 1.2, -0.3, 0.5, 3.0]), seeds=1)
    assert r.success
    np.testing.assert_allclose(r.q, q, atol=1e-9)


def test_numpy_backend_warns_about_nothing():
    # the numpy reference (every install without the C extension) used the deprecated
    # jacobian(q, "space") spelling and printed a FutureWarning per solve
    import warnings

    chain = kinchain.load("panda")
    _, T = _targets(chain, 5, seed=9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = chain.ik(T, backend="numpy")
        chain.ik(T[:, :3, 3], backend="numpy", frame=chain.frame_names[4])
    assert r.success.all()


@pytest.mark.parametrize("bad", [lambda: kinchain.load_model("puma560"), lambda: "ur5", lambda: None,
                                 lambda: kinchain.Chain])
def test_a_chain_is_required(bad):
    # kinematics.ik checks the Chain by its interface (it sits below kinematics.chain)
    with pytest.raises(kinchain.KinchainError, match="expected `chain` to be a Chain"):
        solve_ik(bad(), np.eye(4))
    with pytest.raises(kinchain.KinchainError, match="expected `chain` to be a Chain"):
        seed_range(bad())
