"""Predicted accuracy (`kinchain.calibration.prediction`): the covariance of the estimate
propagated to the tool, checked against two independent routes: the full product Φ Σ Φᵀ
formed per configuration (its traces are what the module computes from the diagonal alone),
and, for a rank-one covariance Σ = v vᵀ, the actual first-order move of the tool when the
parameters move along v (finite differences of the model's FK, no calibration matrix)."""

from __future__ import annotations

import numpy as np
import pytest

import kinchain.robots
from kinchain.calibration.model import as_model
from kinchain.calibration.prediction import predicted_from_covariance
from kinchain.calibration.regressor import calibration_matrix
from kinchain.calibration.simulate import random_configurations

MODEL = as_model(kinchain.robots.ur5())
NAMES = MODEL.param_names()
EST = [n for n in NAMES if not n.startswith("tool.r")][3:]  # a subset, in another order below
EST = EST[::-1]


def test_traces_equal_the_full_covariance_product_per_configuration():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(len(EST), len(EST))) * 1e-3
    cov = A @ A.T
    q = random_configurations(MODEL, 7, rng)
    pos, rot = predicted_from_covariance(MODEL, EST, cov, q, r=6)
    Phi, _ = calibration_matrix(MODEL, q, r=6)
    idx = [NAMES.index(n) for n in EST]
    for k in range(len(q)):
        P = Phi[k][:, idx]
        C = P @ cov @ P.T
        assert pos[k] == pytest.approx(np.sqrt(np.trace(C[3:, 3:])), rel=1e-12)
        assert rot is not None and rot[k] == pytest.approx(np.sqrt(np.trace(C[:3, :3])), rel=1e-12)
    # batch shape kept; a batched call equals the loop
    pos2, _ = predicted_from_covariance(MODEL, EST, cov, q[:6].reshape(2, 3, 6), r=6)
    assert pos2.shape == (2, 3) and np.allclose(pos2.ravel(), pos[:6], rtol=1e-13, atol=0)
    # position-only data (r = 3): no rotation
    assert predicted_from_covariance(MODEL, EST, cov, q, r=3)[1] is None


def test_rank_one_covariance_is_the_tool_move_along_the_direction():
    rng = np.random.default_rng(4)
    v = rng.normal(size=len(EST)) * 1e-3
    q = random_configurations(MODEL, 5, rng)
    pos, _ = predicted_from_covariance(MODEL, EST, np.outer(v, v), q, r=3)
    delta = np.zeros(len(NAMES))
    delta[[NAMES.index(n) for n in EST]] = v
    h = 1e-4  # central difference, O(h²) of a displacement of ~1e-3 m
    dp = (MODEL.updated(h * delta).fk(q)[:, :3, 3] - MODEL.updated(-h * delta).fk(q)[:, :3, 3]) / (2 * h)
    assert np.allclose(pos, np.linalg.norm(dp, axis=1), rtol=1e-6, atol=0)


def test_no_covariance_is_refused_and_a_nan_one_gives_nan():
    q = np.zeros(6)
    with pytest.raises(kinchain.KinchainError, match="no covariance"):
        predicted_from_covariance(MODEL, EST, None, q)
    pos, rot = predicted_from_covariance(MODEL, EST, np.full((len(EST), len(EST)), np.nan), q)
    assert np.isnan(pos) and rot is None
