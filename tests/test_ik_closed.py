"""All IK solutions (kinchain.kinematics.ik_closed, Chain.ik_all): every solution that a dense
multi-seed numerical search finds is among ik_all's, each verified by FK (an independent
route); counts, singular flags, 2π copies, branch keeping, calibrated and non-class chains."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import kinchain
from kc_helpers import perturbed, tilted, wrapped
from kinchain import Chain, DHRobot, KinchainError
from kinchain.kinematics import _fast
from kinchain.kinematics import ik_closed as _ic
from kinchain.kinematics.ik import seed_range
from kinchain.kinematics.ik_closed import arm_angle, closed_form, sweep_arm_angle

PI = np.pi


def _dh(a, alpha, d, name, limits=None):
    return DHRobot("standard", a=np.array(a, float), alpha=np.array(alpha, float), d=np.array(d, float),
                   theta=np.zeros(len(a)), limits=limits, name=name).to_chain()


def ur10():
    # Universal Robots' published DH parameters of the UR10 (support article "Parameters for
    # calculations of kinematics and dynamics")
    return _dh([0, -0.612, -0.5723, 0, 0, 0], [PI / 2, 0, 0, PI / 2, -PI / 2, 0],
               [0.1273, 0, 0, 0.163941, 0.1157, 0.0922], "ur10", np.tile([-PI, PI], (6, 1)))


def opw():
    # an OPW-type arm (KUKA-like: shoulder offset a1, elbow offset a3, lateral offset d2) with
    # a tool offset along axis 6
    return _dh([0.025, 0.455, 0.035, 0, 0, 0], [-PI / 2, 0, -PI / 2, PI / 2, -PI / 2, 0],
               [0.4, 0.03, 0, 0.42, 0, 0.08], "opw", np.tile([-PI, PI], (6, 1)))


def iiwa():
    # KUKA LBR iiwa 14 R820: standard DH with zero link lengths (shoulder, elbow, wrist points)
    return _dh([0] * 7, [-PI / 2, PI / 2, PI / 2, -PI / 2, -PI / 2, PI / 2, 0],
               [0.36, 0, 0.42, 0, 0.4, 0, 0.126], "iiwa")


def dense_search(chain, T, seeds=400, seed=0):
    """Distinct solutions that the numerical solver reaches from many random seeds."""
    lo, hi = seed_range(chain)
    q0 = np.random.default_rng(seed).uniform(lo, hi, (seeds, chain.dof))
    r = chain.ik(np.broadcast_to(T, (seeds, *np.shape(T))), q0, seeds=1, nullspace=False, wrap=False)
    found = r.q[r.success]
    out: list[np.ndarray] = []
    for q in found:
        if not any(np.abs(q - o).max() < 1e-6 for o in out):
            out.append(q)
    return np.array(out).reshape(-1, chain.dof)


def _check_complete(chain, T, res, index=()):
    sols = res.solutions(index)
    assert sols.shape[0] == int(res.count[index]) > 0
    # each verified by FK (the product of exponentials, another route than the subproblems)
    Tq = chain.fk(sols)
    np.testing.assert_allclose(Tq, np.broadcast_to(T, Tq.shape), atol=1e-10)
    lim = chain.coordinate_limits
    if lim is not None:
        assert np.all(sols >= lim[:, 0] - 1e-12) and np.all(sols <= lim[:, 1] + 1e-12)
    found = dense_search(chain, T)
    assert found.shape[0] > 0
    for q in found:  # none missing
        assert np.abs(sols - q).max(axis=1).min() < 1e-6, (q, sols)
    return sols, found


@pytest.mark.parametrize("make", [lambda: kinchain.load("ur5"), ur10, lambda: kinchain.load("puma560"), opw,
                                  lambda: tilted(opw()), lambda: tilted(ur10())])
def test_every_numerical_solution_is_found(make):
    chain = make()
    assert closed_form(chain).exact
    lim = chain.coordinate_limits
    q = np.random.default_rng(3).uniform(lim[:, 0] * 0.8, lim[:, 1] * 0.8, (3, 6))
    T = chain.fk(q)
    res = chain.ik_all(T)
    assert res.method.startswith("closed-form") and res.q.shape[:1] == (3,)
    for i in range(3):
        sols, _ = _check_complete(chain, T[i], res, (i,))
        assert np.abs(sols - q[i]).max(axis=1).min() < 1e-9  # the configuration the pose came from


_OPW, _UR10 = opw(), ur10()


@settings(max_examples=40, deadline=None, derandomize=True)
@given(arrays(np.float64, 6, elements=st.floats(-3.0, 3.0)), st.booleans())
def test_the_source_configuration_is_always_a_solution(q, ur):
    # identity: q is among the solutions of fk(q), whatever q (singular ones included: then
    # the solution may stand for q's continuum, so only FK is compared there)
    chain = _UR10 if ur else _OPW
    T = chain.fk(q)
    res = chain.ik_all(T)
    sols = res.solutions()
    np.testing.assert_allclose(chain.fk(sols), np.broadcast_to(T, (sols.shape[0], 4, 4)), atol=1e-10)
    if not res.singular[: sols.shape[0]].any():
        assert np.abs(wrapped(sols - q)).max(axis=1).min() < 1e-6


def test_classes_from_the_geometry():
    assert closed_form(kinchain.load("ur5")).kind == "three parallel axes"
    assert closed_form(ur10()).kind == "three parallel axes"
    cf = closed_form(tilted(kinchain.load("puma560")))
    assert (cf.kind, cf.arm, cf.solutions) == ("spherical wrist", "2 ∥ 3", 8)
    assert closed_form(iiwa()).kind == "S-R-S"
    assert closed_form(kinchain.load("panda")).kind is None  # the Panda's offsets: no S-R-S


def test_urdf_round_trip_keeps_the_class(tmp_path):
    # the classes come from the geometry, whichever route built the chain: a URDF of the
    # tilted OPW arm (rpy origins, numbers as the exporter writes them)
    from kinchain.urdf.export import chain_to_urdf

    chain = tilted(opw())
    path = tmp_path / "opw.urdf"
    path.write_text(chain_to_urdf(chain, name="opw"), encoding="utf-8")
    back = kinchain.load(str(path))
    cf = closed_form(back)
    assert cf.kind == "spherical wrist" and cf.arm == "2 ∥ 3"
    q = np.array([0.3, -0.9, 0.6, 0.4, 0.7, 0.2])
    T = back.fk(q)
    sols, _ = _check_complete(back, T, back.ik_all(T))
    assert sols.shape[0] == 8


def test_eight_solutions_for_a_generic_pose():
    for chain in (ur10(), opw(), tilted(opw())):
        free = Chain.from_poe(chain.screws, chain.home)  # no limits: one copy per solution
        T = free.fk([0.3, -0.9, 0.6, 0.4, 0.7, 0.2])
        res = free.ik_all(T)
        assert int(res.count) == 8
        assert sorted(res.branch[:8].tolist()) == list(range(8))
        np.testing.assert_allclose(free.fk(res.solutions()), np.broadcast_to(T, (8, 4, 4)), atol=1e-10)
        assert np.all(res.position_error <= 1e-12) and np.all(res.rotation_error <= 1e-12)


def test_sorted_by_distance_to_the_reference():
    chain = ur10()
    q = np.array([0.3, -0.9, 0.6, 0.4, 0.7, 0.2])
    res = chain.ik_all(chain.fk(q), q_ref=q)
    np.testing.assert_allclose(res.q[0], q, atol=1e-10)
    d = np.linalg.norm(res.solutions() - q, axis=1)
    assert np.all(np.diff(d) >= 0)


def test_wrist_singularity_is_flagged():
    # the joints that the singular continuum leaves fixed: PUMA q4 and q6 trade off; UR q2, q3,
    # q4 and q6 (axis 6 then parallel to axes 2-4)
    for chain, arm in ((kinchain.load("puma560"), [0, 1, 2, 4]), (ur10(), [0, 4])):
        q = np.array([0.2, -0.5, 0.4, 0.3, 0.0, 0.1])  # q5 = 0: axes 4 and 6 line up
        res = chain.ik_all(chain.fk(q))
        n = int(res.count)
        sols = res.solutions()
        near = np.argmin(np.abs(wrapped(sols[:, arm] - q[arm])).max(axis=1))
        assert np.abs(wrapped(sols[near, arm] - q[arm])).max() < 1e-9 and res.flags["wrist"][near]
        # flagged: exactly the solutions whose q5 is 0 or π (the wrist axes 4 and 6 line up)
        np.testing.assert_array_equal(res.flags["wrist"][:n], np.abs(np.sin(sols[:, 4])) < 1e-6)
        assert not res.flags["shoulder"][near] and not res.flags["elbow"][near]
        np.testing.assert_allclose(chain.fk(res.solutions()), np.broadcast_to(chain.fk(q), (n, 4, 4)), atol=1e-10)
        generic = chain.ik_all(chain.fk(q + np.array([0, 0, 0, 0, 0.5, 0])))
        assert not generic.flags["wrist"].any()


def test_two_pi_copies_within_the_limits():
    ur5 = kinchain.load("ur5")  # limits ±2π: every solution twice per joint
    q = np.array([0.3, -1.2, 1.0, -0.5, 0.8, 0.1])
    res = ur5.ik_all(ur5.fk(q))
    sols = res.solutions()
    distinct = np.unique(np.round(wrapped(sols), 7), axis=0)
    assert sols.shape[0] == 64 * distinct.shape[0]
    for shift in ([-2 * PI, 0, 0, 0, 0, 0], [0, 2 * PI, 0, 0, 0, -2 * PI]):
        assert np.abs(sols - (q + shift)).max(axis=1).min() < 1e-9
    # a joint limited to less than a turn keeps one copy or none
    lim = np.tile([-PI, PI], (6, 1))
    lim[0] = [0.0, 1.0]
    narrow = Chain.from_poe(ur5.screws, ur5.home, limits=lim)
    sols = narrow.ik_all(ur5.fk(q)).solutions()
    assert np.all((sols[:, 0] >= 0) & (sols[:, 0] <= 1.0)) and np.abs(sols - q).max(axis=1).min() < 1e-9


def test_batched_equals_loop():
    chain = opw()
    q = np.random.default_rng(5).uniform(-2, 2, (2, 3, 6))
    T = chain.fk(q)
    res = chain.ik_all(T)
    assert res.q.shape[:2] == (2, 3) and res.count.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            one = chain.ik_all(T[i, j])
            n = int(one.count)
            assert n == res.count[i, j]
            np.testing.assert_allclose(one.q, res.q[i, j, :n], atol=1e-12)


def test_branch_of_keeps_the_branch_along_a_path():
    for chain in (kinchain.load("ur5"), opw(), tilted(kinchain.load("puma560"))):
        q0 = np.array([0.4, -0.8, 0.9, 0.5, 0.9, 0.3])
        path = q0 + np.linspace(0, 1, 20)[:, None] * np.array([0.5, 0.3, -0.4, 0.6, 0.5, -0.8])
        T = chain.fk(path)
        r = chain.ik(T, branch_of=q0)
        assert r.success.all()
        np.testing.assert_allclose(r.q, path, atol=1e-9)
        # step by step, each from the previous solution
        q = q0
        for k in range(20):
            one = chain.ik(T[k], branch_of=q)
            assert one.success
            q = one.q
        np.testing.assert_allclose(q, path[-1], atol=1e-9)


def test_branch_of_other_branches():
    chain = opw()
    q = np.array([0.3, -0.9, 0.6, 0.4, 0.7, 0.2])
    T = chain.fk(q)
    res = chain.ik_all(T)
    for other in res.solutions():
        r = chain.ik(chain.fk(other + 0.01), branch_of=other)
        assert r.success and np.abs(r.q - other).max() < 0.1


@pytest.mark.parametrize("make", [kinchain.load("ur5").__class__ and (lambda: Chain.from_poe(
    kinchain.load("ur5").screws, kinchain.load("ur5").home, limits=np.tile([-PI, PI], (6, 1)))), opw])
def test_calibrated_chain_still_gives_every_branch(make):
    nominal = make()
    cal = perturbed(nominal)
    cf = closed_form(cal)
    assert cf.kind == closed_form(nominal).kind and not cf.exact and 1e-5 < cf.deviation < 1e-2
    q = np.array([[0.3, -0.9, 0.6, 0.4, 0.7, 0.2], [-1.0, -1.5, 1.2, -0.5, 1.1, 2.0]])
    T = cal.fk(q)
    res = cal.ik_all(T)
    assert "idealised" in res.method and res.deviation == cf.deviation
    for i in range(2):
        sols, _ = _check_complete(cal, T[i], res, (i,))
        assert np.abs(sols - q[i]).max(axis=1).min() < 1e-9


def test_numpy_refinement_equals_the_compiled_one():
    cal = perturbed(opw(), 4)
    T = cal.fk(np.random.default_rng(6).uniform(-2, 2, (5, 6)))
    fast = cal.ik_all(T)
    before = kinchain.get_backend()
    kinchain.set_backend("numpy")
    try:
        ref = Chain.from_poe(cal.screws, cal.home, limits=cal.limits).ik_all(T)  # a fresh cache
    finally:
        kinchain.set_backend(before)
    np.testing.assert_array_equal(fast.count, ref.count)
    np.testing.assert_allclose(fast.q, ref.q, atol=1e-9)


def test_non_class_chain_falls_back():
    # the PUMA with its wrist axes 4 and 5 moved 30 mm apart
    base = kinchain.load("puma560")
    arm = _dh([0, 0.4318, 0.0203, 0.03, 0, 0], [PI / 2, 0, -PI / 2, PI / 2, -PI / 2, 0],
              [0.6718, 0, 0.15005, 0.4318, 0, 0], "offset wrist", base.limits)
    cf = closed_form(arm)
    assert cf.kind is None and re.search(r"axes 4, 5, 6 do not intersect: \d+ mm apart", cf.reason)
    q = np.array([0.2, -0.4, 0.3, 0.5, 0.6, -0.2])
    res = arm.ik_all(arm.fk(q), seeds=100)
    assert res.method == "numerical fallback" and "do not intersect" in res.reason
    sols = res.solutions()
    np.testing.assert_allclose(arm.fk(sols), np.broadcast_to(arm.fk(q), (sols.shape[0], 4, 4)), atol=1e-10)
    assert np.abs(sols - q).max(axis=1).min() < 1e-8
    assert np.all(res.branch[: sols.shape[0]] == -1)


def test_srs_arm_angle():
    chain = iiwa()
    q = np.array([0.4, 0.7, -0.3, 1.1, 0.5, -0.6, 0.2])
    T = chain.fk(q)
    psi = float(arm_angle(chain, q))
    res = chain.ik_all(T, arm_angle=psi)
    assert res.method == "closed-form S-R-S" and int(res.count) == 8
    sols = res.solutions()
    np.testing.assert_allclose(chain.fk(sols), np.broadcast_to(T, (8, 4, 4)), atol=1e-10)
    np.testing.assert_allclose(wrapped(arm_angle(chain, sols) - psi), 0, atol=1e-9)
    assert np.abs(sols - q).max(axis=1).min() < 1e-9
    sweep = sweep_arm_angle(chain, T, 12)
    assert sweep.q.shape[0] == 12 and np.all(sweep.count > 0)
    for k in range(12):
        s = sweep.solutions((k,))
        np.testing.assert_allclose(chain.fk(s), np.broadcast_to(T, (s.shape[0], 4, 4)), atol=1e-10)
    r = chain.ik(chain.fk(q + 0.02), branch_of=q)  # the same roots at the same arm angle
    assert r.success and np.abs(r.q - q).max() < 0.2
    np.testing.assert_allclose(arm_angle(chain, r.q), psi, atol=1e-9)


def test_calibrated_srs_keeps_the_arm_angle():
    cal = perturbed(iiwa(), 1)
    assert not closed_form(cal).exact and closed_form(cal).kind == "S-R-S"
    q = np.random.default_rng(0).uniform(-2, 2, (4, 7))
    T = cal.fk(q)
    psi = arm_angle(cal, q)
    res = cal.ik_all(T, arm_angle=psi)
    assert "idealised" in res.method
    for i in range(4):
        sols = res.solutions((i,))
        np.testing.assert_allclose(cal.fk(sols), np.broadcast_to(T[i], (sols.shape[0], 4, 4)), atol=1e-10)
        np.testing.assert_allclose(wrapped(arm_angle(cal, sols) - psi[i]), 0, atol=1e-10)
        assert np.abs(sols - q[i]).max(axis=1).min() < 1e-9
    r = cal.ik(T, branch_of=q)
    assert r.success.all() and np.abs(r.q - q).max() < 1e-9


def test_position_of_a_3r_arm():
    arm = _dh([0.05, 0.4, 0.3], [PI / 2, 0, 0], [0.3, 0.0, 0.0], "3r")
    cf = closed_form(arm)
    assert cf.kind == "3R position"
    q = np.array([0.5, -0.4, 1.5])
    p = arm.fk(q)[:3, 3]
    res = arm.ik_all(p)
    sols = res.solutions()
    assert sols.shape[0] == 4
    np.testing.assert_allclose(arm.fk(sols)[:, :3, 3], np.broadcast_to(p, (4, 3)), atol=1e-10)
    for qf in dense_search(arm, p):
        assert np.abs(wrapped(sols - qf)).max(axis=1).min() < 1e-6


def test_unreachable_and_empty():
    far = np.eye(4)
    far[:3, 3] = [5.0, 0, 0]
    for chain in (kinchain.load("ur5"), kinchain.load("puma560"), iiwa()):
        res = chain.ik_all(far)
        assert int(res.count) == 0 and res.solutions().shape == (0, chain.dof)
        empty = chain.ik_all(np.broadcast_to(np.eye(4), (0, 4, 4)))
        assert empty.q.shape == (0, 0, chain.dof) and empty.count.shape == (0,)
        r = chain.ik(far, branch_of=np.full(chain.dof, 0.1))
        assert not r.success and np.all(r.q == 0.1)  # the reference is given back
    panda = kinchain.load("panda")  # no class: the numerical solver seeded with branch_of
    r = panda.ik(far, branch_of=np.zeros(7))  # (outside the Panda's limits: clipped to seed)
    assert not r.success


def test_errors():
    ur5 = kinchain.load("ur5")
    with pytest.raises(KinchainError, match="`T`"):
        ur5.ik_all(np.eye(4)[:3])
    with pytest.raises(KinchainError, match="q_ref"):
        ur5.ik_all(np.eye(4), q_ref=[0, 0])
    with pytest.raises(KinchainError, match="S-R-S"):
        arm_angle(ur5, np.zeros(6))
    with pytest.raises(KinchainError, match="branch_of"):
        ur5.ik(np.eye(4), branch_of=[0, 0])


def test_cli_all_and_info(capsys):
    import json
    import shlex
    from pathlib import Path

    from kinchain.cli import main

    doc = (Path(__file__).parents[1] / "docs" / "deploy.md").read_text(encoding="utf-8")
    (line,) = [ln.strip() for ln in doc.splitlines() if ln.startswith("kinchain ik puma560") and "--all" in ln]
    assert main([*shlex.split(line)[1:], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    puma = kinchain.load("puma560")
    q = np.array(out["q"])
    assert out["method"] == "closed-form spherical wrist" and out["count"] == q.shape[0] > 1
    np.testing.assert_allclose(puma.fk(q), np.broadcast_to(puma.fk(q[0]), (q.shape[0], 4, 4)), atol=1e-12)
    assert np.abs(q - [0.3, -0.5, 0.4, 0.2, 0.6, -0.1]).max(axis=1).min() < 1e-6  # the pose's source
    assert main(["ik", "ur5", "--poses-file", "x.csv", "--all"]) == 2
    assert "--all is for one --pose" in capsys.readouterr().err
    assert main(["info", "ur5"]) == 0
    assert "closed-form IK: three parallel axes (2 ∥ 3 ∥ 4), up to 8 solutions" in capsys.readouterr().out
    assert main(["info", "panda", "--json"]) == 0
    cf = json.loads(capsys.readouterr().out)["closed_form_ik"]
    assert cf["class"] is None and "do not meet" in cf["reason"]


# ------------------------------------------------------------------------------ compiled kernel
# The 6R closed forms also run in the compiled kernel (_ckernels_closed.h): the same subproblem
# chain, refinement, de-duplication, 2π copies and sorting, one target at a time in C. The numpy
# path is the reference: "no kernel" below is that path (the kernel's attribute removed, the
# rest of the compiled kernels kept), "numpy" the whole numpy backend on a fresh chain.
_kernel_built = pytest.mark.skipif(not (_fast.available() and hasattr(_fast._ck, "closed6")),
                                   reason="compiled kernels not built")
_PM = np.tile([-PI, PI], (6, 1))


def _ur5pi():
    ur5 = kinchain.load("ur5")
    return Chain.from_poe(ur5.screws, ur5.home, limits=_PM, name="ur5pi")


def _arm(case):
    # spherical wrists behind the other three sub-cases of the first joints
    a, alpha, d = {
        "1 ∩ 2": ([0, 0.4, 0.05], [PI / 2, PI / 2, -PI / 2], [0.4, 0.1, 0.05]),
        "2 ∩ 3": ([0.1, 0, 0.05], [PI / 2, PI / 2, -PI / 2], [0.4, 0.1, 0.3]),
        "1 ∥ 2": ([0.3, 0.25, 0.05], [0, PI / 2, -PI / 2], [0.4, 0.1, 0.05]),
    }[case]
    return _dh([*a, 0, 0, 0], [*alpha, PI / 2, -PI / 2, 0], [*d, 0.35, 0, 0.08], case, _PM)


def _mixed_limits(chain):
    # unbounded, narrow, one-sided and 3-turn ranges: every branch of the 2π-copy rules
    lim = np.array([[-np.inf, np.inf], [0.0, 1.0], [-PI, np.inf], [-3 * PI, 3 * PI], [-np.inf, 2.0], [-PI, PI]])
    return Chain.from_poe(chain.screws, chain.home, limits=lim, name=chain.name + "-mixed")


_KERNEL_CHAINS = {
    "ur5": lambda: kinchain.load("ur5"), "ur5pi": _ur5pi, "ur10": ur10, "puma560": lambda: kinchain.load("puma560"),
    "opw": opw, "tilted opw": lambda: tilted(opw()), "tilted ur10": lambda: tilted(ur10()),
    "1 ∩ 2": lambda: _arm("1 ∩ 2"), "2 ∩ 3": lambda: _arm("2 ∩ 3"), "1 ∥ 2": lambda: _arm("1 ∥ 2"),
    "calibrated ur5pi": lambda: perturbed(_ur5pi()), "calibrated opw": lambda: perturbed(opw(), 2),
    "mixed-limits ur5": lambda: _mixed_limits(kinchain.load("ur5")),
    "mixed-limits puma560": lambda: _mixed_limits(kinchain.load("puma560")),
}


def _targets(chain, n, seed=0):
    """n random configurations, then wrist- (q5 = 0) and elbow-singular (q3 = 0) ones, their poses,
    the home pose and an unreachable one."""
    q = np.random.default_rng(seed).uniform(-2.5, 2.5, (n, 6))
    sing = np.concatenate([q[:4], q[:4]])
    sing[:4, 4] = 0.0
    sing[4:, 2] = 0.0
    T = chain.fk(np.concatenate([q, sing]))
    far = chain.fk(np.zeros(6))
    far[:3, 3] *= 10
    return np.concatenate([T, chain.fk(np.zeros(6))[None], far[None]]), n


def _no_kernel(monkeypatch, chain, T, **options):
    with monkeypatch.context() as m:
        m.delattr(_fast._ck, "closed6")
        assert not _ic._kernel(chain)
        return chain.ik_all(T, **options)


def _assert_same(chain, T, a, b, generic):
    """Same solutions of the targets [0, generic) (count, flags, branch, q to 1e-10 where the
    Jacobian is well conditioned: FK's rounding, ~1e-14 here, moves q by that over σ_min of the
    Jacobian, the refinement accepting any q within it); at the singular targets
    after them both sets are verified by FK and agree on their regular solutions."""
    np.testing.assert_array_equal(a.count[:generic], b.count[:generic])
    for i in range(a.count.shape[0]):
        sa, sb = a.solutions((i,)), b.solutions((i,))
        for s in (sa, sb):
            np.testing.assert_allclose(chain.fk(s), np.broadcast_to(T[i], (len(s), 4, 4)), atol=1e-10)
        tol = 1e-10 + 1e-13 / np.maximum(np.linalg.svd(chain.jacobian(sa), compute_uv=False)[:, -1], 1e-300) \
            if sa.size else np.zeros(0)
        if i < generic:
            np.testing.assert_array_less(np.abs(sa - sb).max(axis=1), tol)
            for k in _ic.FLAG_NAMES:
                np.testing.assert_array_equal(a.flags[k][i, : len(sa)], b.flags[k][i, : len(sb)])
            np.testing.assert_array_equal(a.branch[i, : len(sa)], b.branch[i, : len(sb)])
        else:
            for x, y, fx in ((sa, sb, a.singular[i, : len(sa)]), (sb, sa, b.singular[i, : len(sb)])):
                for qq in x[~fx]:  # a singular solution stands for a continuum: its representative is free
                    assert y.size and np.abs(wrapped(y - qq)).max(axis=1).min() < 1e-6
            assert a.singular[i, : len(sa)].any() == b.singular[i, : len(sb)].any()


@_kernel_built
@pytest.mark.parametrize("name", list(_KERNEL_CHAINS))
def test_compiled_kernel_equals_the_numpy_path(name, monkeypatch):
    chain = _KERNEL_CHAINS[name]()
    cf = closed_form(chain)
    assert cf.kind in ("spherical wrist", "three parallel axes") and _ic._kernel(chain)
    T, generic = _targets(chain, 4 if name == "ur5" else 30)
    # the sorting reference: the middle of the range, or a random one per target
    opts = {"q_ref": np.random.default_rng(9).uniform(-3, 3, (len(T), 6))} if "limits" in name else {}
    calls = []
    fn = "closed6" if cf.exact else "closed6_cal"  # the fused exact kernel, or the near-class one
    real = getattr(_fast._ck, fn)
    monkeypatch.setattr(_fast._ck, fn, lambda *a: calls.append(a) or real(*a))
    fast = chain.ik_all(T, **opts)
    assert calls  # the kernel ran
    monkeypatch.undo()
    ref = _no_kernel(monkeypatch, chain, T, **opts)
    assert fast.method == ref.method
    _assert_same(chain, T, fast, ref, generic)
    if cf.exact:  # the whole numpy backend (refinement and all) gives the same
        before = kinchain.get_backend()
        kinchain.set_backend("numpy")
        try:
            ref2 = Chain.from_poe(chain.screws, chain.home, limits=chain.limits).ik_all(T, **opts)
        finally:
            kinchain.set_backend(before)
        _assert_same(chain, T, fast, ref2, generic)
    # the unreachable target: no solution either way
    assert fast.count[-1] == ref.count[-1] == 0


@_kernel_built
@pytest.mark.parametrize("name", ["ur10", "opw", "1 ∩ 2", "2 ∩ 3", "1 ∥ 2", "calibrated opw"])
def test_compiled_candidates_equal_the_numpy_ones(name, monkeypatch):
    # the raw candidates (before any refinement): same ok, margins and q on every slot
    chain = _KERNEL_CHAINS[name]()
    cf = closed_form(chain)
    T, _ = _targets(chain, 50, seed=1)
    qk, ok, mk = _ic._candidates(chain, cf, T, None)
    with monkeypatch.context() as m:
        m.delattr(_fast._ck, "closed6")
        qn, okn, mn = _ic._candidates(chain, cf, T, None)
    np.testing.assert_array_equal(ok, okn & np.all(np.isfinite(qn), axis=-1))
    np.testing.assert_allclose(mk, mn, rtol=0, atol=1e-7)  # sqrt(1 - r²): 1e-14 in r is 1e-7 at r = 1
    regular = ok & (mn.min(axis=-1) > 1e-3)
    np.testing.assert_allclose(wrapped(qk - qn)[regular], 0.0, atol=1e-10)
    assert regular.sum() > 0.5 * ok.sum()


@_kernel_built
@pytest.mark.parametrize("name", ["opw", "calibrated opw", "calibrated ur5pi", "iiwa", "calibrated iiwa"])
def test_compiled_kernel_batches_over_threads(name, monkeypatch):
    # a batch split over threads (pieces of rows) equals the one-thread batch, and the loop
    srs = "iiwa" in name
    chain = {"iiwa": iiwa, "calibrated iiwa": lambda: perturbed(iiwa(), 1)}[name]() if srs else _KERNEL_CHAINS[name]()
    if srs:
        q = np.random.default_rng(2).uniform(-2.5, 2.5, (100, 7))
        T, opts = chain.fk(q), {"arm_angle": arm_angle(chain, q)}
    else:
        T, opts = _targets(chain, 200 if name == "opw" else 100, seed=2)[0], {}
    monkeypatch.setenv("KINCHAIN_NUM_THREADS", "1")
    one = chain.ik_all(T, **opts)
    monkeypatch.setenv("KINCHAIN_NUM_THREADS", "3")
    many = chain.ik_all(T, **opts)
    np.testing.assert_array_equal(one.count, many.count)
    np.testing.assert_array_equal(one.q, many.q)
    for i in (0, 7, 90):
        o = {"arm_angle": opts["arm_angle"][i]} if srs else {}
        np.testing.assert_array_equal(chain.ik_all(T[i], **o).solutions(), one.q[i, : int(one.count[i])])


def test_without_the_kernel_the_numpy_path_serves(monkeypatch):
    # the kernels not built (or the numpy backend): ik_all and ik(branch_of=) still answer, from numpy
    chain = ur10()
    q = np.array([0.3, -0.9, 0.6, 0.4, 0.7, 0.2])
    T = chain.fk(q)
    monkeypatch.setattr(_fast, "ENABLED", False)
    assert not _ic._kernel(chain)
    res = chain.ik_all(T)
    assert int(res.count) == 8 and np.abs(res.solutions() - q).max(axis=1).min() < 1e-10
    r = chain.ik(T, branch_of=q + 0.01)
    assert r.success and np.abs(r.q - q).max() < 1e-10


# the near-class (calibrated) 6R arms and the S-R-S 7R in the compiled kernel (closed6_cal, srs7)
_CAL_CHAINS = {
    "calibrated ur10": lambda: perturbed(ur10(), 5),
    "calibrated puma560": lambda: perturbed(kinchain.load("puma560"), 6),
    "calibrated tilted opw": lambda: perturbed(tilted(opw()), 7),
    "calibrated mixed-limits ur5": lambda: _mixed_limits(perturbed(kinchain.load("ur5"), 8)),
    "calibrated mixed-limits puma560": lambda: _mixed_limits(perturbed(kinchain.load("puma560"), 9)),
}


@_kernel_built
@pytest.mark.parametrize("name", list(_CAL_CHAINS))
def test_compiled_calibrated_kernel_equals_the_numpy_path(name, monkeypatch):
    chain = _CAL_CHAINS[name]()
    cf = closed_form(chain)
    assert not cf.exact and _ic._cal_kernel(chain)
    T, generic = _targets(chain, 30, seed=3)
    # the sorting reference: the middle of the range, or a random one per target
    opts = {"q_ref": np.random.default_rng(9).uniform(-3, 3, (len(T), 6))} if "limits" in name else {}
    calls = []
    real = _fast._ck.closed6_cal
    monkeypatch.setattr(_fast._ck, "closed6_cal", lambda *a: calls.append(a) or real(*a))
    fast = chain.ik_all(T, **opts)
    assert calls
    monkeypatch.undo()
    ref = _no_kernel(monkeypatch, chain, T, **opts)
    assert fast.method == ref.method and "idealised" in fast.method and fast.deviation == ref.deviation
    _assert_same(chain, T, fast, ref, generic)
    # the numerical seeds' solutions (branch -1) are there too, where the numpy path has them
    assert (fast.branch == -1).sum() == (ref.branch == -1).sum()


@_kernel_built
@pytest.mark.parametrize("make", [lambda: perturbed(_ur5pi(), 8), lambda: perturbed(opw(), 9)])
def test_compiled_calibrated_kernel_finds_every_solution_near_singularities(make):
    # wrist (q5 ~ 0) and elbow (q3 ~ 0) near-singular targets of calibrated arms: the kernel's
    # answer holds every solution that a dense multi-seed search finds, each verified by FK
    chain = make()
    assert _ic._cal_kernel(chain)
    q = np.array([[0.3, -0.9, 0.6, 0.4, 2e-3, 0.2], [-1.0, -1.5, 1e-3, -0.5, 1.1, 2.0],
                  [0.8, 0.4, -0.7, 1.2, -0.9, -0.4]])
    T = chain.fk(q)
    res = chain.ik_all(T)
    for i in range(len(q)):
        sols, _ = _check_complete(chain, T[i], res, (i,))
        # its own configuration (near the singularity q is determined to ~1e-13 / σ_min)
        assert np.abs(sols - q[i]).max(axis=1).min() < 1e-6


def _srs_tol(chain, sols, psi):
    # 1e-10, or FK's rounding over σ_min of the Jacobian with the arm angle's gradient as a 7th row
    if not sols.size:
        return np.zeros(0)
    h = 1e-6
    g = np.stack([wrapped(arm_angle(chain, sols + h * d) - arm_angle(chain, sols - h * d)) / (2 * h)
                  for d in np.eye(7)], axis=-1)
    J = np.concatenate([chain.jacobian(sols), g[:, None, :]], axis=1)
    return 1e-10 + 1e-13 / np.maximum(np.linalg.svd(J, compute_uv=False)[:, -1], 1e-300)


@_kernel_built
@pytest.mark.parametrize("make", [iiwa, lambda: perturbed(iiwa(), 1), lambda: tilted(iiwa())])
def test_compiled_srs_equals_the_numpy_path(make, monkeypatch):
    chain = make()
    cf = closed_form(chain)
    assert cf.kind == "S-R-S" and _ic._srs_kernel(chain)
    rng = np.random.default_rng(4)
    q = rng.uniform(-2.5, 2.5, (40, 7))
    # each target at its own arm angle, at another one (often out of reach), and one target swept
    T = np.concatenate([chain.fk(q), chain.fk(q[:20]), np.broadcast_to(chain.fk(q[0]), (12, 4, 4))])
    psi = np.concatenate([arm_angle(chain, q), rng.uniform(-PI, PI, 20), np.linspace(-PI, PI, 12, endpoint=False)])
    calls = []
    real = _fast._ck.srs7
    monkeypatch.setattr(_fast._ck, "srs7", lambda *a: calls.append(a) or real(*a))
    fast = chain.ik_all(T, arm_angle=psi)
    assert calls
    monkeypatch.undo()
    with monkeypatch.context() as m:
        m.delattr(_fast._ck, "srs7")
        assert not _ic._srs_kernel(chain)
        ref = chain.ik_all(T, arm_angle=psi)
    assert fast.method == ref.method
    np.testing.assert_array_equal(fast.count, ref.count)
    assert fast.count[:40].min() > 0 and fast.count.sum() > 300
    for i in range(len(T)):
        sa, sb = fast.solutions((i,)), ref.solutions((i,))
        np.testing.assert_allclose(chain.fk(sa), np.broadcast_to(T[i], (len(sa), 4, 4)), atol=1e-10)
        np.testing.assert_allclose(wrapped(arm_angle(chain, sa) - psi[i]), 0, atol=1e-9)
        np.testing.assert_array_less(np.abs(sa - sb).max(axis=1), _srs_tol(chain, sa, psi[i]))
        np.testing.assert_array_equal(fast.branch[i, : len(sa)], ref.branch[i, : len(sb)])
        for k in _ic.FLAG_NAMES:
            np.testing.assert_array_equal(fast.flags[k][i, : len(sa)], ref.flags[k][i, : len(sb)])
    for i in range(40):  # the configuration each target came from, at its own arm angle
        assert np.abs(fast.solutions((i,)) - q[i]).max(axis=1).min() < 1e-8


def _dense_srs(chain, T, psi, seeds=300, seed=0):
    """Distinct solutions at arm angle psi that the refinement with the arm angle as a 7th
    equation reaches from many random seeds (a search independent of the closed form)."""
    q0 = np.random.default_rng(seed).uniform(-PI, PI, (seeds, 7))
    qr, pe, re = _ic._refine(chain, q0, np.repeat(T[None], seeds, 0), False, iters=80, psi=np.full(seeds, psi))
    out: list[np.ndarray] = []
    for q in wrapped(qr[(pe < 1e-10) & (re < 1e-10)]):
        if not any(np.abs(wrapped(q - o)).max() < 1e-6 for o in out):
            out.append(q)
    return np.array(out).reshape(-1, 7)


@pytest.mark.parametrize("seed", [3, 4])
def test_calibrated_srs_finds_every_solution_at_the_arm_angle(seed):
    # random, elbow-near (q4 ~ 0.05: S, E, W nearly on a line, the idealised elbow often just out
    # of reach), shoulder-near (q2 ~ 0) and wrist-near (q6 ~ 0) targets of calibrated iiwa arms
    chain = perturbed(iiwa(), seed)
    q = np.random.default_rng(seed).uniform(-2.5, 2.5, (5, 7))
    q[1, 3], q[2, 3], q[3, 1], q[4, 5] = 0.05, -0.03, 0.02, -0.02
    T, psi = chain.fk(q), arm_angle(chain, q)
    res = chain.ik_all(T, arm_angle=psi)
    for i in range(len(q)):
        sols = res.solutions((i,))
        np.testing.assert_allclose(chain.fk(sols), np.broadcast_to(T[i], (len(sols), 4, 4)), atol=1e-10)
        np.testing.assert_allclose(wrapped(arm_angle(chain, sols) - psi[i]), 0, atol=1e-9)
        found = _dense_srs(chain, T[i], psi[i], seed=i)
        assert found.shape[0] > 0
        for f in found:  # none missing
            assert np.abs(wrapped(sols - f)).max(axis=1).min() < 1e-6, (i, f, sols)
        assert np.abs(wrapped(sols - q[i])).max(axis=1).min() < 1e-8
