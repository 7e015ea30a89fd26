"""Joint deflection beyond geometry: compliance under load and backlash.

The encoder reads the motor side of a joint; the link sits a little further on when the joint
is loaded. With τ_j the static generalised gravity force on joint j (`kinchain.Chain.
gravity_torques`: N m, what gravity exerts), a compliance c_j (rad/N m) and half a backlash
b_j (rad)::

    q_eff,j = q_j + c_j τ_j + b_j tanh(τ_j / τ₀)

``tanh(τ/τ₀)`` is the sign of the torque smoothed over τ₀ (N m), so the gear sits on one side of
its free play or the other as the load pulls, continuously where the torque changes sign. This
is the model of `kinchain.calibration.joints` (estimated there) and of a calibrated
description (``compliance``, ``backlash`` per joint), one formula for both.
"""

from __future__ import annotations

import numpy as np

from kinchain._validation import FloatArray

__all__ = ["DEFAULT_TORQUE_SMOOTHING", "deflection"]

#: τ₀ of the smoothed sign of the backlash term (N m).
DEFAULT_TORQUE_SMOOTHING = 0.5


def deflection(
    tau: FloatArray, compliance: FloatArray, backlash: FloatArray, smoothing: float = DEFAULT_TORQUE_SMOOTHING
) -> FloatArray:
    """``c τ + b tanh(τ / τ₀)`` (..., n) for torques τ (..., n) and per-joint c, b (n,)."""
    tau = np.asarray(tau, dtype=float)
    return np.asarray(compliance, dtype=float) * tau + np.asarray(backlash, dtype=float) * np.tanh(tau / smoothing)
