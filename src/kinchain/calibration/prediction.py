"""Predicted accuracy: the estimate's covariance propagated to the tool at any configuration.

With Σ the covariance of the estimated parameters (`CalibrationResult.covariance`, prior
included) and Φ(q) the calibration matrix at q restricted to them, the model's position
error at q has covariance ``Φ_p(q) Σ Φ_p(q)ᵀ`` (first order), so its RMS is
``√trace(Φ_p Σ Φ_pᵀ)``; likewise for the orientation. This is the error of the calibrated
model itself: a measurement adds its own noise (``√3 σ`` RMS) on top.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, check_array
from kinchain.calibration.regressor import calibration_matrix

__all__ = ["predicted_error", "predicted_error_components", "predicted_from_covariance", "predicted_summary"]


def predicted_error_components(result: Any, q: Any) -> tuple[FloatArray, FloatArray | None]:
    """Predicted position RMS (m) and rotation RMS (rad, None for position data) per
    configuration; q is (..., n)."""
    est = [p["name"] for p in result.parameters if p["status"] == "estimated"]
    return predicted_from_covariance(result.model, est, result.covariance, q, result.identifiability.r)


def predicted_from_covariance(
    model: Any, est: list[str], cov: Any, q: Any, r: int = 6
) -> tuple[FloatArray, FloatArray | None]:
    """`predicted_error_components` from a model, the names of the estimated parameters and
    their covariance (e.g. read back from ``kinchain calibrate --json``)."""
    q = check_array(q, "q", (model.dof,))
    shape = q.shape[:-1]
    qf = q.reshape(-1, model.dof)
    names = model.param_names()
    cov = None if cov is None else np.asarray(cov, dtype=float)
    if cov is None or cov.shape != (len(est), len(est)):
        raise KinchainError("this result has no covariance of its estimate")
    # the model's own parameters: the marginal covariance is their sub-block (joint terms and
    # the measurement types' unknowns do not move the geometry's columns)
    keep = [k for k, n in enumerate(est) if n in names]
    if not keep and est:
        raise KinchainError(f"the covariance's parameters {est[:5]} are not parameters of {model.name!r}")
    cov = cov[np.ix_(keep, keep)]
    idx = [names.index(est[k]) for k in keep]
    if not np.all(np.isfinite(cov)):
        nan = np.full(shape, np.nan)
        return nan, None
    Phi, _ = calibration_matrix(model, qf, r=6)
    P = Phi[:, :, idx]  # (l, 6, p)
    # only the diagonal of Φ Σ Φᵀ enters the traces: diag_i = (Φ Σ)_i · Φ_i, one matmul, not the
    # full (l, 6, 6) product (the three-operand einsum without a contraction order was 20x slower,
    # most of the time of `calibrate --level auto`, which calls this once per fold)
    var = np.einsum("lip,lip->li", P @ cov, P)
    pos = np.sqrt(np.clip(var[:, 3:].sum(axis=1), 0, None)).reshape(shape)
    rot = None
    if r == 6:
        rot = np.sqrt(np.clip(var[:, :3].sum(axis=1), 0, None)).reshape(shape)
    return pos, rot


def predicted_error(result: Any, q: Any) -> FloatArray:
    """Predicted position error RMS (m) of the calibrated model at each configuration."""
    return predicted_error_components(result, q)[0]


def predicted_summary(result: Any, q_fit: Any, n_range: int = 2000) -> dict[str, float | None] | None:
    """Predicted RMS model errors over the fitting configurations and over the joint ranges
    (`n_range` random configurations within the limits, seeded); None without a finite
    covariance."""
    from kinchain.calibration.simulate import random_configurations

    if result.covariance is None or not np.all(np.isfinite(result.covariance)):
        return None
    q_range = random_configurations(result.model, n_range, np.random.default_rng(0))
    pf, rf = predicted_error_components(result, q_fit)
    pr, rr = predicted_error_components(result, q_range)

    def rms(x: FloatArray | None) -> float | None:
        return None if x is None else float(np.sqrt(np.mean(x * x)))

    return {
        "fit_pos_rms": rms(pf),
        "range_pos_rms": rms(pr),
        "fit_rot_rms": rms(rf),
        "range_rot_rms": rms(rr),
    }
