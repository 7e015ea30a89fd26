"""Choosing the model from the training data alone: k-fold cross-validation over the levels
(registration, offsets, full) and the prior strength, and ``level="auto"``.

Each candidate is calibrated k times, each time without one fold of the poses, and scored on
the poses it left out (in the same measurement frame, no re-registration): the
cross-validated RMS position error (and rotation error for full poses, combined with the
stated noise as weights) estimates how the candidate predicts poses it was not fitted on.
The candidate with the lowest cross-validated error is chosen. Held-out sessions are never
used in the choice.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import KinematicModel, as_model

__all__ = ["DEFAULT_CANDIDATES", "JOINT_TERM_CANDIDATES", "Selection", "cross_validate", "select_model"]

#: Candidates tried by ``level="auto"`` (keywords of `calibrate`): the three levels by least
#: squares, the full model with parameter selection (t < 2), and the full model with the
#: default prior at strengths a factor √2 apart, × 0.5 … 4 (factors of `DEFAULT_PRIOR`).
DEFAULT_CANDIDATES: tuple[dict[str, Any], ...] = (
    {"level": "registration"},
    {"level": "offsets"},
    {"level": "full"},
    {"level": "full", "select": 2.0},
    *({"level": "full", "prior": round(2.0 ** (k / 2), 3)} for k in range(-2, 5)),
)

#: Candidates added where the robot has inertials (`kinchain.calibration.joints`): joint
#: compliance with the prior at three strengths, and compliance with backlash.
JOINT_TERM_CANDIDATES: tuple[dict[str, Any], ...] = (
    *({"level": "full", "prior": f, "compliance": True} for f in (1.0, 2.0, 4.0)),
    {"level": "full", "prior": 2.0, "compliance": True, "backlash": True},
)


def _label(c: dict[str, Any]) -> str:
    out = c["level"]
    if c.get("prior") is not None:
        pr = c["prior"]
        out += f", prior x{pr:g}" if isinstance(pr, (int, float)) else f", prior {pr}"
    if c.get("select") is not None:
        out += f", select t<{c['select']:g}"
    if c.get("compliance") not in (None, False):
        out += ", compliance"
    if c.get("backlash") not in (None, False):
        out += ", backlash"
    return out


@dataclass(frozen=True, eq=False)
class Selection:
    """Cross-validated errors of each candidate and the choice.

    Attributes
    ----------
    table : list of dict
        One row per candidate: level, prior, label, cv_pos_rms (m), cv_rot_rms (rad or None),
        folds.
    choice : dict
        The chosen candidate as `calibrate` keywords: ``{"level": ..., "prior": ...}``.
    k : int
        Number of folds.
    """

    table: list[dict[str, Any]]
    choice: dict[str, Any]
    k: int
    repeats: int = 1
    notes: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        best = _label(self.choice)
        return f"<Selection ({self.k}-fold CV over {len(self.table)} candidates): {best}>"

    def summary(self) -> str:
        L = [
            f"Model choice by {self.k}-fold cross-validation ({self.repeats} repeat(s)) on the fitting poses "
            "(held-out sessions unused)"
        ]
        L.append(f"  {'candidate':<32} {'CV pos RMS [mm]':>16}")
        for row in self.table:
            mark = "  <- chosen" if row["label"] == _label(self.choice) else ""
            val = f"{row['cv_pos_rms'] * 1e3:16.4f}" if np.isfinite(row["cv_pos_rms"]) else f"{'failed':>16}"
            L.append(f"  {row['label']:<32} {val}{mark}")
        return "\n".join(L) + "\n"

    def to_dict(self) -> dict[str, Any]:
        return {"k": self.k, "repeats": self.repeats, "table": self.table, "choice": self.choice, "notes": self.notes}


def _folds(n: int, k: int, seed: int) -> list[np.ndarray]:
    perm = np.random.default_rng(seed).permutation(n)
    return [np.sort(perm[i::k]) for i in range(k)]


def cross_validate(
    robot: Any,
    meas: Any,
    *,
    k: int = 10,
    seed: int = 0,
    repeats: int = 1,
    **options: Any,
) -> tuple[float, float | None]:
    """k-fold cross-validated RMS position (m) and rotation (rad) error of one candidate
    (`options`: `calibrate` keywords such as level, prior, select), over `repeats` random
    fold assignments (seeds ``seed, seed + 1, …``).

    `meas` is `Measurements` or `Observations`; folds take rows (units: poses, marker rows,
    pairs, contacts). The score is over what the held-out rows measure: the tool positions
    (and orientations) of poses, every seen marker of marker rows, the distance, plane and
    fixed-point residuals of the others, with the fit's own unknowns (marker offsets, planes,
    points) as the fit estimated them.
    """
    from kinchain.calibration.blocks import PointBlock, blocks_of, data_rows, data_subset
    from kinchain.calibration.problem import Problem, states_for
    from kinchain.calibration.solver import calibrate

    nominal = as_model(robot) if not isinstance(robot, KinematicModel) else robot
    n = data_rows(meas)
    k = int(k)
    if not 2 <= k <= n:
        raise KinchainError(f"expected 2 <= k <= {n} (the number of poses), got {k}")
    # (any calibrate keywords; a fold's fit needs no predicted-error summary: only its model
    # and unknowns score the held-out rows)
    options = {**options, "checks": False, "callback": None, "predict": False}
    sq_p: list[FloatArray] = []
    sq_r: list[FloatArray] = []
    folds = [idx for rep in range(int(repeats)) for idx in _folds(n, k, seed + rep)]
    for idx in folds:
        keep = np.setdiff1d(np.arange(n), idx)
        res = calibrate(nominal, data_subset(meas, keep), **options)
        left = data_subset(meas, idx)
        if options.get("position_only") and isinstance(left, Measurements):
            left = left.position_only()
        blocks = blocks_of(left, options.get("sigma_pos"), options.get("sigma_rot"))
        states = states_for(res, blocks)
        for b, st in zip(blocks, states, strict=False):  # (states ends with the joint terms')
            if isinstance(b, PointBlock):
                q = b.configurations()
                dq = res.model.effective_q(q, b.payload()) - q if res.model.has_deflection else None
                sq_p.append(b.marker_errors(res.model, st, dq) ** 2)
                continue
            ev = Problem(nominal, [b]).evaluate(res.model, [st], jacobian=False).evals[0]
            sq_p.append(ev.pos**2)
            if ev.rot is not None:
                sq_r.append(ev.rot**2)
    pos = float(np.sqrt(np.mean(np.concatenate(sq_p))))
    rot = float(np.sqrt(np.mean(np.concatenate(sq_r)))) if sq_r else None
    return pos, rot


def estimated_noise(nominal: KinematicModel, meas: Any, options: dict[str, Any]) -> dict[str, float]:
    """``{"sigma_pos": …, "sigma_rot": …}`` from the residual of an offsets-level fit, for the
    components whose noise neither the file (sigma columns) nor `options` states; {} if stated
    (observation rows always carry their σ)."""
    from kinchain.calibration.solver import calibrate

    if not isinstance(meas, Measurements):
        return {}
    want_pos = meas.sigma_pos is None and options.get("sigma_pos") is None
    want_rot = meas.rotation is not None and meas.sigma_rot is None and options.get("sigma_rot") is None
    if not (want_pos or want_rot):
        return {}
    opts: dict[str, Any] = {**options, "level": "offsets", "checks": False, "callback": None, "predict": False}
    res = calibrate(nominal, meas, **opts)
    n_est = sum(1 for p in res.parameters if p["status"] == "estimated")
    r = 3 if meas.rotation is None or options.get("position_only") else 6
    dof = max(meas.n_poses * r - n_est, 1)
    share = meas.n_poses * r / dof  # the residual's degrees of freedom
    out: dict[str, float] = {}
    if want_pos:
        out["sigma_pos"] = max(float(res.fit_after.pos_rms) * np.sqrt(share / 3.0), 1e-9)
    if want_rot and res.fit_after.rot_rms is not None:
        out["sigma_rot"] = max(float(res.fit_after.rot_rms) * np.sqrt(share / 3.0), 1e-12)
    return out


def select_model(
    robot: Any,
    meas: Any,
    *,
    candidates: Any = DEFAULT_CANDIDATES,
    k: int = 10,
    seed: int = 0,
    repeats: int = 3,
    progress: Any = None,
    **options: Any,
) -> Selection:
    """Cross-validate each candidate (`calibrate` keywords) on `meas` (`Measurements` or
    `Observations`) and choose the lowest error.

    `options` go to `calibrate` (fixed, loss, sigma_pos, …). With fewer than 2k rows the
    folds are leave-one-out-like (k = number of rows, at least 3 needed).
    """
    from kinchain.calibration.blocks import data_rows

    nominal = as_model(robot) if not isinstance(robot, KinematicModel) else robot
    options = {
        key: v for key, v in options.items()
        if key not in ("level", "prior", "select", "holdout", "callback", "compliance", "backlash", "sigma_from_fit")
    }
    k = min(int(k), data_rows(meas))
    if k < 3:
        raise KinchainError(f"{meas.source}: model choice by cross-validation needs at least 3 poses")
    notes: list[str] = []
    # A prior's strength is relative to the stated measurement noise (the MAP cost is
    # Σ(e/σ)² + Σ(δ/σ_prior)²): where none is stated, use the noise the data show at the offsets
    # level, so that the prior factors mean the same whatever default σ would have applied.
    noise = estimated_noise(nominal, meas, options)
    options.update(noise)
    if noise:
        notes.append(
            "no measurement noise stated: using the residual noise of the offsets-level fit, "
            + ", ".join(
                f"sigma_pos = {v * 1e3:.4g} mm" if key == "sigma_pos" else f"sigma_rot = {v:.4g} rad"
                for key, v in noise.items()
            )
        )
    sel = choose(
        candidates,
        lambda c: cross_validate(nominal, meas, k=k, seed=seed, repeats=repeats, **options, **c),
        k=k, repeats=int(repeats), source=meas.source, progress=progress, notes=notes,
    )
    sel.choice.update(noise)  # the final fit uses the same noise as the candidates
    return sel


def choose(
    candidates: Any,
    score: Any,
    *,
    k: int,
    repeats: int,
    source: str,
    progress: Any = None,
    notes: list[str] | None = None,
) -> Selection:
    """The `Selection` of the candidate with the lowest `score(candidate)` (its cross-validated
    ``(position RMS, rotation RMS or None)``); a candidate whose score fails is noted and out."""
    notes = [] if notes is None else notes
    table: list[dict[str, Any]] = []
    for cand in candidates:
        c = {"level": "full", **dict(cand)}
        try:
            pos, rot = score(c)
        except KinchainError as exc:
            pos, rot = float("inf"), None
            notes.append(f"{_label(c)}: {exc}")
        table.append({**c, "label": _label(c), "cv_pos_rms": pos, "cv_rot_rms": rot})
        if progress is not None:
            progress(table[-1])
    best = min(table, key=lambda row: row["cv_pos_rms"])
    if not np.isfinite(best["cv_pos_rms"]):
        raise KinchainError(f"{source}: no candidate model could be cross-validated: {'; '.join(notes)}")
    choice = {
        key: best[key] for key in ("level", "prior", "select", "compliance", "backlash") if best.get(key) is not None
    }
    choice.setdefault("level", "full")
    return Selection(table=table, choice=choice, k=k, repeats=repeats, notes=notes)
