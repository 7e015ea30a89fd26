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

__all__ = ["predicted_error", "predicted_error_components"]


def predicted_error_components(result: Any, q: Any) -> tuple[FloatArray, FloatArray | None]:
    """Predicted position RMS (m) and rotation RMS (rad, None for position data) per
    configuration; q is (..., n)."""
    model = result.model
    q = check_array(q, "q", (model.dof,))
    shape = q.shape[:-1]
    qf = q.reshape(-1, model.dof)
    cov = result.covariance
    names = model.param_names()
    est = [p["name"] for p in result.parameters if p["status"] == "estimated"]
    if cov is None or cov.shape != (len(est), len(est)):
        raise KinchainError("this result has no covariance of its estimate")
    idx = [names.index(n) for n in est]
    if not np.all(np.isfinite(cov)):
        nan = np.full(shape, np.nan)
        return nan, None
    Phi, _ = calibration_matrix(model, qf, r=6)
    P = Phi[:, :, idx]  # (l, 6, p)
    C = np.einsum("lip,pq,ljq->lij", P, cov, P)
    pos = np.sqrt(np.clip(np.trace(C[:, 3:, 3:], axis1=1, axis2=2), 0, None)).reshape(shape)
    rot = None
    if result.identifiability.r == 6:
        rot = np.sqrt(np.clip(np.trace(C[:, :3, :3], axis1=1, axis2=2), 0, None)).reshape(shape)
    return pos, rot


def predicted_error(result: Any, q: Any) -> FloatArray:
    """Predicted position error RMS (m) of the calibrated model at each configuration."""
    return predicted_error_components(result, q)[0]
