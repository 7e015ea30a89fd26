"""Checks before a calibration: the mistakes that run to the end with kilometre errors.

Each check stops with one line that says what looks wrong and which option fixes it:
joint values far outside the joint limits (degrees read as radians), measured points whose
spread differs from the robot's reach by a unit factor (millimetres read as metres), too few
equations for the parameters, and rows that repeat exactly.
"""

from __future__ import annotations

import math

import numpy as np

from kinchain._validation import KinchainError
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import KinematicModel

__all__ = ["check_duplicates", "check_measurements"]

#: Unit factors a length can be off by, with the option that fixes each.
_LENGTH_HINTS = ((1000.0, "millimetres", "mm"), (100.0, "centimetres", "cm"), (1 / 0.0254, "inches", "in"))


def _spread_ratio(model: KinematicModel, q: np.ndarray, p: np.ndarray) -> float | None:
    """RMS spread of the measured points over that of the model's tool points (None when the
    model's points hardly move)."""
    p_nom = model.fk(q)[:, :3, 3]
    s_nom = float(np.sqrt(np.mean(np.sum((p_nom - p_nom.mean(axis=0)) ** 2, axis=1))))
    s_meas = float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))
    return s_meas / s_nom if s_nom > 1e-6 and s_meas > 0 else None


def check_measurements(
    model: KinematicModel, meas: Measurements, *, n_params: int, level: str = "full", duplicates: bool = True
) -> None:
    """Raise `KinchainError` (one line) on a likely unit or data mistake in `meas`."""
    src = meas.source
    q = meas.q
    deg = math.pi / 180.0
    # 1. Joint values against the limits (or, without limits, against a few turns).
    for i, (name, kind) in enumerate(zip(model.joint_names, model.joint_types, strict=True)):
        v = q[:, i]
        lo, hi = (model.limits[i] if model.limits is not None else (-np.inf, np.inf))
        finite = math.isfinite(lo) and math.isfinite(hi)
        if kind == "revolute":
            span = (hi - lo) if finite else 4 * math.pi
            lo_, hi_ = (lo, hi) if finite else (-2 * math.pi, 2 * math.pi)
            margin = max(0.25 * span, 0.2)
            if np.any(v < lo_ - margin) or np.any(v > hi_ + margin):
                looks_deg = np.all((v * deg >= lo_ - margin) & (v * deg <= hi_ + margin))
                what = (
                    f"limits [{lo:.4g}, {hi:.4g}] rad" if finite else "a few turns (|q| ≤ 2π rad)"
                )
                hint = (
                    "these look like degrees: --angle-unit deg (Python: angle_unit='deg')"
                    if looks_deg
                    else "wrong joint columns or units?"
                )
                raise KinchainError(
                    f"{src}: joint {name!r} takes values in [{v.min():.4g}, {v.max():.4g}], far outside "
                    f"{what}: {hint}"
                )
        elif finite:
            span = hi - lo
            margin = max(0.25 * span, 0.01)
            if np.any(v < lo - margin) or np.any(v > hi + margin):
                looks_mm = np.all((v * 1e-3 >= lo - margin) & (v * 1e-3 <= hi + margin))
                hint = "wrong joint columns or units?"
                if looks_mm:
                    q_si = q.copy()
                    q_si[:, i] *= 1e-3
                    ratio = _spread_ratio(model, q_si, meas.position)
                    hint = (
                        "millimetres? --length-unit mm --joint-length-unit mm (Python: length_unit='mm', "
                        "joint_length_unit='mm'): the positions look like millimetres too"
                        if ratio is not None and 500 < ratio < 2000
                        else "these look like millimetres: --joint-length-unit mm (or give the column its unit, "
                        f"--columns {name}={name}:mm)"
                    )
                raise KinchainError(
                    f"{src}: prismatic joint {name!r} takes values in [{v.min():.4g}, {v.max():.4g}] m, far "
                    f"outside its limits [{lo:.4g}, {hi:.4g}] m: {hint}"
                )
            moved = float(np.ptp(v))
            if 0 < moved <= 2e-3 * span and np.max(np.abs(v)) <= 2e-3 * max(abs(lo), abs(hi), span):
                # e.g. a torso's 0-0.35 m read as millimetres: 0-0.35 mm, inside the limits
                raise KinchainError(
                    f"{src}: prismatic joint {name!r} moves over {moved:.3g} m, a thousandth of its range "
                    f"[{lo:.4g}, {hi:.4g}] m: metres read as millimetres? Joint values have their own unit, "
                    "--joint-length-unit (default m; Python: joint_length_unit=)"
                )
    # 2. The spread of the measured points against the spread the model predicts.
    if meas.n_poses >= 3:
        ratio = _spread_ratio(model, q, meas.position)
        if ratio is not None:
            if not 1 / 3 < ratio < 3:
                hint = "wrong length unit, or the wrong robot or columns?"
                for f, unit, opt in _LENGTH_HINTS:
                    if f / 2 < ratio < f * 2:
                        hint = f"{unit}? --length-unit {opt} (Python: length_unit={opt!r})"
                        break
                raise KinchainError(
                    f"{src}: the measured points spread {ratio:.3g} times as far as the robot's tool over "
                    f"these joint values (file units read as m): {hint}"
                )
    # 3. Enough equations for the parameters.
    eq = meas.n_poses * meas.r
    if eq <= n_params:
        need = n_params // meas.r + 1
        raise KinchainError(
            f"{src}: {meas.n_poses} poses give {eq} equations for the {n_params} parameters of the "
            f"{level} level: measure at least {need} poses (several times that for a useful fit), "
            "or choose a lower --level"
        )
    if duplicates:
        check_duplicates(meas)


def check_duplicates(meas: Measurements) -> None:
    """Raise `KinchainError` when rows repeat an earlier row exactly (a copy-paste or export
    mistake; a repeated measurement has values of its own)."""
    q = meas.q
    parts = [q, meas.position] + ([meas.rotation.reshape(-1, 9)] if meas.rotation is not None else [])
    data = np.concatenate(parts, axis=1)
    _, first, counts = np.unique(data, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup_rows = [k for k in range(meas.n_poses) if k not in set(first.tolist())]
        lines = sorted(int(meas.lines[k]) for k in dup_rows)
        shown = ", ".join(map(str, lines[:10])) + (" …" if len(lines) > 10 else "")
        raise KinchainError(
            f"{meas.source}: {len(lines)} row(s) repeat an earlier row exactly (lines {shown}): remove the "
            "duplicates (a repeated measurement has its own values)"
        )
