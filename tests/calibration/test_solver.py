"""Calibration on simulated robots: exact recovery, noise level, outliers, unidentifiable data."""

from __future__ import annotations

import numpy as np
import pytest
from calib_robots import generic_6r, panda_tool, ur_like

from kinchain.calibration import calibrate, random_configurations, simulate
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import as_model
from kinchain.calibration.simulate import simulate_measurements


def _holdout_error(sim, model, n=100, seed=99, q=None):
    if q is None:
        q = random_configurations(sim.nominal, n, np.random.default_rng(seed))
    Tt, Tc = sim.true_model.fk(q), model.fk(q)
    return np.abs(Tt[:, :3, 3] - Tc[:, :3, 3]).max(), np.abs(Tt[:, :3, :3] - Tc[:, :3, :3]).max()


@pytest.mark.parametrize("make", [ur_like, panda_tool, generic_6r])
@pytest.mark.parametrize("method", ["lm", "gn"])
def test_noise_free_data_is_recovered_exactly(make, method):
    sim = simulate(make(), 60, seed=5)
    res = calibrate(make(), sim.measurements, method=method)
    assert res.converged, res.reason
    ep, er = _holdout_error(sim, res.model)
    assert ep < 1e-9 and er < 1e-9
    assert res.fit_after.pos_max < 1e-10


def test_noise_free_position_only_recovers_positions():
    sim = simulate(ur_like(), 60, seed=6, position_only=True)
    res = calibrate(ur_like(), sim.measurements)
    assert res.identifiability.n_identifiable == 27
    q = random_configurations(sim.nominal, 100, np.random.default_rng(1))
    err = np.abs(sim.true_model.fk(q)[:, :3, 3] - res.model.fk(q)[:, :3, 3]).max()
    assert err < 1e-9


def test_noisy_data_reaches_the_noise_level():
    sp, sr = 1e-4, 2e-4
    sim = simulate(ur_like(), 150, sigma_pos=sp, sigma_rot=sr, seed=7)
    ho = simulate_measurements(
        sim.true_model,
        random_configurations(sim.nominal, 100, np.random.default_rng(8)),
        sigma_pos=sp,
        sigma_rot=sr,
        seed=9,
    )
    res = calibrate(ur_like(), sim.measurements, holdout=ho)
    assert res.converged
    # Before: millimetres; after: the held-out RMS equals the noise RMS √3 σ within 15 %.
    assert res.holdout_before.pos_rms > 20 * np.sqrt(3) * sp
    assert res.holdout_after.pos_rms == pytest.approx(np.sqrt(3) * sp, rel=0.15)
    assert res.holdout_after.rot_rms == pytest.approx(np.sqrt(3) * sr, rel=0.15)
    assert res.sigma_hat == pytest.approx(1.0, abs=0.1)
    # The model itself is far closer to the truth than one measurement.
    ep, _ = _holdout_error(sim, res.model)
    assert ep < 3 * sp
    assert not res.outliers


def test_standard_errors_cover_the_true_encoder_offsets():
    sim = simulate(generic_6r(), 200, sigma_pos=1e-4, sigma_rot=1e-4, seed=11)
    res = calibrate(generic_6r(), sim.measurements)
    true_theta = sim.true_model.theta
    z = []
    for p in res.parameters:
        if p["name"].startswith("theta") and p["status"] == "estimated":
            i = int(p["name"][5:]) - 1
            z.append((p["estimate"] - true_theta[i]) / p["stderr"])
    assert len(z) == 4 and np.all(np.abs(z) < 5)


def test_gross_outliers_with_a_robust_loss():
    sp = 1e-4
    sim = simulate(ur_like(), 120, sigma_pos=sp, sigma_rot=sp, seed=12)
    m = sim.measurements
    pos = m.position.copy()
    bad = np.array([5, 40, 77, 101])
    pos[bad] += [[0.01, 0, 0], [0, -0.008, 0], [0, 0, 0.012], [0.006, 0.006, 0]]
    dirty = Measurements(
        q=m.q, position=pos, rotation=m.rotation, sigma_pos=m.sigma_pos, sigma_rot=m.sigma_rot
    )
    plain = calibrate(ur_like(), dirty)
    robust = calibrate(ur_like(), dirty, loss="cauchy")
    # Both name the corrupted rows (1-based rows here; file lines for files).
    assert set(bad + 1) <= set(plain.outliers)
    assert sorted(robust.outliers) == sorted(bad + 1)
    e_plain, _ = _holdout_error(sim, plain.model)
    e_robust, _ = _holdout_error(sim, robust.model)
    assert e_robust < 4 * sp < e_plain


@pytest.mark.parametrize("loss", ["huber", "soft_l1", "cauchy"])
def test_robust_losses_still_recover_clean_data_exactly(loss):
    sim = simulate(generic_6r(), 50, seed=13)
    res = calibrate(generic_6r(), sim.measurements, loss=loss)
    assert _holdout_error(sim, res.model)[0] < 1e-9


def test_data_with_one_joint_fixed():
    rng = np.random.default_rng(14)
    nominal = generic_6r()
    sim0 = simulate(nominal, 1, seed=14)
    q = random_configurations(sim0.nominal, 80, rng)
    q[:, 3] = 0.7
    meas = simulate_measurements(sim0.true_model, q)
    res = calibrate(nominal, meas)
    assert res.converged
    ident = res.identifiability
    assert ident.n_identifiable < 30 and "theta4" in ident.unidentifiable
    assert res.encoder_offsets["joint4"] == 0.0  # not estimated, said so
    # Exact on new poses that keep joint 4 where it was measured.
    qh = random_configurations(sim0.nominal, 50, rng)
    qh[:, 3] = 0.7
    assert _holdout_error(sim0, res.model, q=qh)[0] < 1e-9


def test_not_converging_returns_a_result():
    sim = simulate(ur_like(), 40, sigma_pos=1e-4, seed=15)
    res = calibrate(ur_like(), sim.measurements, max_iter=1)
    assert not res.converged and "maximum number of iterations" in res.reason
    # one iteration in each of the three stages (registration, offsets, full)
    assert [st["iterations"] for st in res.stages] == [1, 1, 1]
    assert res.iterations == 3 and len(res.history) == 4


def test_user_fixed_tool_is_kept():
    sim = simulate(generic_6r(), 60, seed=16, deviation=None)
    res = calibrate(generic_6r(), sim.measurements, fixed="tool.*")
    rows = {p["name"]: p for p in res.parameters}
    assert rows["tool.x"]["status"] == "fixed by user" and rows["tool.x"]["change"] == 0.0
    np.testing.assert_array_equal(res.model.tool, res.nominal.tool)


def test_fixed_given_as_an_iterator_stays_fixed_after_the_second_look():
    # `fixed` is read twice (identifiability at the nominal and at the calibrated model); an
    # iterator must hold a2 in both, as a list does (a2 was estimated in the second pass).
    sim = simulate(generic_6r(), 60, seed=3)
    by_list = calibrate(sim.nominal, sim.measurements, fixed=["a2"])
    by_iter = calibrate(sim.nominal, sim.measurements, fixed=iter(["a2"]))
    rows = {p["name"]: p for p in by_iter.parameters}
    assert rows["a2"]["status"] == "fixed by user" and rows["a2"]["change"] == 0.0
    np.testing.assert_array_equal(by_iter.model.param_vector(), by_list.model.param_vector())


def test_bad_arguments():
    from kinchain import KinchainError

    sim = simulate(generic_6r(), 10, seed=1)
    with pytest.raises(KinchainError, match="method"):
        calibrate(generic_6r(), sim.measurements, method="bfgs")
    with pytest.raises(KinchainError, match="loss"):
        calibrate(generic_6r(), sim.measurements, loss="l2")
    with pytest.raises(KinchainError, match="joint"):
        calibrate(panda_tool(), sim.measurements)
    # the same one-line message wherever rows and model disagree: fit, held-out rows, evaluate,
    # observation rows
    from kinchain.calibration import evaluate
    from kinchain.calibration.general import calibrate_observations
    from kinchain.calibration.observations import Observations, PointRows

    msg = r"6 joint values per row, but '\w+' has 7 joints"
    with pytest.raises(KinchainError, match=msg):
        calibrate(panda_tool(), sim.measurements)
    other = simulate(panda_tool(), 10, seed=2).measurements
    with pytest.raises(KinchainError, match=msg):
        calibrate(panda_tool(), other, holdout=sim.measurements)
    with pytest.raises(KinchainError, match=msg):
        evaluate(panda_tool(), sim.measurements)
    m = sim.measurements
    with pytest.raises(KinchainError, match=msg):
        calibrate_observations(panda_tool(), Observations(points=PointRows(q=m.q, points=m.position[:, None])))


def test_special_nominal_geometry_gets_a_second_pass():
    # The Panda flange point lies on joint 7's axis: at the nominal model, position data cannot
    # see a7/alpha7 (29 parameters); the perturbed real robot can (31), so a second pass at
    # the calibrated model estimates them and the recovery is exact.
    import kinchain.robots

    panda = kinchain.robots.panda()
    sim = simulate(panda, 80, seed=17, position_only=True)
    from kinchain.calibration.identifiability import identifiability

    assert identifiability(as_model(panda), sim.measurements.q, r=3).n_identifiable == 29
    # One solve from the nominal: 29 at the nominal, 31 in the second pass.
    res = calibrate(panda, sim.measurements, register=False, level="registration")
    assert res.stages[0]["n_estimated"] == 9  # base and the tool point
    res = calibrate(panda, sim.measurements, register=False)
    final = res.identifiability_refined or res.identifiability
    assert final.n_identifiable == 31 and {"a7", "alpha7"} <= set(final.identifiable)
    q = random_configurations(sim.nominal, 100, np.random.default_rng(2))
    assert np.abs(sim.true_model.fk(q)[:, :3, 3] - res.model.fk(q)[:, :3, 3]).max() < 1e-9
    # A generic nominal needs no second pass.
    assert (
        calibrate(
            generic_6r(), simulate(generic_6r(), 40, seed=3).measurements
        ).identifiability_refined
        is None
    )
