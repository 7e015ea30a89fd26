"""Gauss-Newton / Levenberg-Marquardt calibration on the stacked kinematic calibration matrix.

Each iteration k linearises the weighted residual ``Δx̄ = W (x_meas ⊖ x_model(ζ))`` (stacked over
the l poses, ⊖ as in `kinchain.calibration.regressor`) and solves, for the identifiable
parameters only, with unit-norm column scaling D::

    min_δ ‖Φ̄ D δ − Δx̄‖² + λ ‖δ‖²,   Δζ = D δ,   ζ ← ζ ⊕ Δζ

(λ = 0 is Gauss-Newton, ``Δζ = Φ̄⁺ Δx̄``; base and tool corrections compose on SE(3)). With a
robust loss, each pose's weighted residual block is reweighted each iteration (IRLS) by the
loss' weight at ``u = ‖Δx̄_i‖ / s``, s a robust (median) scale of the pose residuals. Stops when
the largest residual component is below `tol` (exact data), the scaled step is below
`xtol`, the relative cost decrease is below `ftol`, or after `max_iter` iterations; it never
raises just because it did not converge (see ``CalibrationResult.converged`` and ``reason``).
Standard errors come from ``σ̂² (Φ̄ᵀΦ̄)⁻¹`` at the solution, ``σ̂² = Σ w‖Δx̄‖² / (l r − p)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.identifiability import (
    DEFAULT_RANK_TOL,
    Identifiability,
    identifiability,
    resolve_fixed,
    weighted_matrix,
    whitening,
)
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import (
    DEFAULT_HAYATI_THRESHOLD,
    FRAME_PARAMS,
    KinematicModel,
    as_model,
    check_joint_count,
)
from kinchain.calibration.regressor import pose_error
from kinchain.lie.se3 import _inv, _log

__all__ = ["LOSSES", "CalibrationResult", "ErrorStats", "calibrate", "error_stats", "pose_errors"]

LOSSES = ("linear", "huber", "soft_l1", "cauchy")
DEFAULT_SIGMA_POS = 1e-4
DEFAULT_SIGMA_ROT = 1e-4


@dataclass(frozen=True)
class ErrorStats:
    """Mean, RMS and max of the position (m) and orientation (rad) errors over a set of poses."""

    n: int
    pos_mean: float
    pos_rms: float
    pos_max: float
    rot_mean: float | None = None
    rot_rms: float | None = None
    rot_max: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def pose_errors(model: KinematicModel, meas: Measurements) -> tuple[FloatArray, FloatArray | None]:
    """Per-pose position error norms (m) and rotation error angles (rad, None for r = 3)."""
    T = model.fk(meas.q)
    dp = np.linalg.norm(meas.position - T[:, :3, 3], axis=1)
    if meas.rotation is None:
        return dp, None
    e = pose_error(meas.poses, meas.position, T, 6)
    return dp, np.linalg.norm(e[:, :3], axis=1)


def error_stats(model: KinematicModel, meas: Measurements) -> ErrorStats:
    """`ErrorStats` of `model` against `meas`."""
    dp, dr = pose_errors(model, meas)

    def s(x: FloatArray) -> tuple[float, float, float]:
        return float(np.mean(x)), float(np.sqrt(np.mean(x * x))), float(np.max(x))

    if dr is None:
        return ErrorStats(len(dp), *s(dp))
    return ErrorStats(len(dp), *s(dp), *s(dr))


@dataclass(frozen=True)
class IterationRecord:
    """One iteration: cost ½ Σ ρ, RMS errors, step size, damping, whether the step was taken."""

    iteration: int
    cost: float
    pos_rms: float
    rot_rms: float | None
    step: float
    damping: float
    accepted: bool

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """The outcome of `calibrate`.

    Attributes
    ----------
    model : KinematicModel
        The calibrated model (``model.to_robot()`` gives a DHRobot or, with Hayati β, a Chain).
    nominal : KinematicModel
    identifiability : Identifiability
        At the nominal model and the fitting poses.
    identifiability_refined : Identifiability or None
        At the calibrated model, when it found more identifiable parameters than the nominal
        one (a nominal with special geometry); those were then estimated in a second pass.
    converged : bool
    reason : str
    iterations : int
    history : list of IterationRecord
        Iteration 0 is the nominal model.
    parameters : list of dict
        name, nominal, estimate, change, stderr (None where not estimated), status
        ("estimated", "fixed by user", "held (Hayati)", "not identifiable").
    encoder_offsets : dict
        joint name -> the change of its offset (rad for θ of a revolute joint, m for d of a
        prismatic one); 0 where the offset was not identifiable (see `identifiability`).
    sigma_hat : float or None
        √(reduced χ²): about 1 when the given standard deviations match the residuals; None
        when there are no more equations than parameters (it is then undefined).
    outliers : list of int
        Source lines (rows) of poses whose residual is far beyond the rest.
    fit_before, fit_after : ErrorStats
    holdout_before, holdout_after : ErrorStats or None
    fit_after_inliers, holdout_after_inliers : ErrorStats or None
        The errors after calibration without the suspected outliers (None when there are none).
    holdout_outliers : list of int
        Source lines of held-out poses that the calibrated model misses by as much.
    loss : str
    """

    model: KinematicModel
    nominal: KinematicModel
    identifiability: Identifiability
    converged: bool
    reason: str
    iterations: int
    history: list[IterationRecord]
    parameters: list[dict[str, Any]]
    encoder_offsets: dict[str, float]
    sigma_hat: float | None
    outliers: list[int]
    fit_before: ErrorStats
    fit_after: ErrorStats
    holdout_before: ErrorStats | None = None
    holdout_after: ErrorStats | None = None
    identifiability_refined: Identifiability | None = None
    fit_after_inliers: ErrorStats | None = None
    holdout_outliers: list[int] = field(default_factory=list)
    holdout_after_inliers: ErrorStats | None = None
    loss: str = "linear"
    method: str = "lm"
    covariance: FloatArray | None = field(default=None, repr=False)
    level: str = "full"
    registration: Any = None
    registered: KinematicModel | None = None
    stages: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    selection: dict[str, str] = field(default_factory=dict)
    prior: dict[str, float] | None = None
    cross_validation: Any = None
    predicted: dict[str, float | None] | None = None

    def __repr__(self) -> str:
        ho = (
            f", held-out pos RMS {self.holdout_after.pos_rms * 1e3:.4g} mm"
            if self.holdout_after is not None
            else ""
        )
        n_est = sum(1 for p in self.parameters if p["status"] == "estimated")
        return (
            f"<CalibrationResult of {self.nominal.name!r}: level {self.level}, "
            f"{'converged' if self.converged else 'NOT converged'} in {self.iterations} iterations, "
            f"{n_est} parameters estimated, fit pos RMS {self.fit_before.pos_rms * 1e3:.4g} → "
            f"{self.fit_after.pos_rms * 1e3:.4g} mm{ho}>"
        )

    def summary(self, **kwargs: Any) -> str:
        """The text report that ``kinchain calibrate`` prints (see `report.text_report`)."""
        from kinchain.calibration.report import text_report

        return text_report(self, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {
            "converged": self.converged,
            "reason": self.reason,
            "iterations": self.iterations,
            "method": self.method,
            "loss": self.loss,
            "sigma_hat": self.sigma_hat,
            "level": self.level,
            "stages": self.stages,
            "warnings": self.warnings,
            "selection": self.selection,
            "prior": self.prior,
            "predicted_model_error": self.predicted,
            "covariance": None
            if self.covariance is None
            else {
                "parameters": [p["name"] for p in self.parameters if p["status"] == "estimated"],
                "components_per_pose": self.identifiability.r,
                "matrix": self.covariance.tolist(),
                "units": "m and rad (squared)",
            },
            "cross_validation": None if self.cross_validation is None else self.cross_validation.to_dict(),
            "registration": None
            if self.registration is None
            else {
                "T_m0": self.registration.base.tolist(),
                "tool": self.registration.tool.tolist(),
                "pos_rms": self.registration.pos_rms,
                "rot_rms": self.registration.rot_rms,
                "method": self.registration.method,
            },
            "measurement_frame": {"T_m0": self.model.base.tolist()},
            "hayati_rows": self.model.hayati_rows,
            "identifiability": self.identifiability.to_dict(),
            "identifiability_at_calibrated_model": None
            if self.identifiability_refined is None
            else self.identifiability_refined.to_dict(),
            "history": [h.to_dict() for h in self.history],
            "parameters": self.parameters,
            "calibrated_model": {
                "convention": "modified DH with Hayati beta (a, alpha, beta, d, theta per row)",
                **{
                    k: getattr(self.model, k).tolist() for k in ("a", "alpha", "beta", "d", "theta")
                },
                "joint_types": list(self.model.joint_types),
                "base": self.model.base.tolist(),
                "tool": self.model.tool.tolist(),
            },
            "encoder_offsets": self.encoder_offsets,
            "outlier_lines": self.outliers,
            "holdout_outlier_lines": self.holdout_outliers,
            "errors": {
                "fit": {
                    "before": self.fit_before.to_dict(),
                    "after": self.fit_after.to_dict(),
                    "after_without_outliers": None
                    if self.fit_after_inliers is None
                    else self.fit_after_inliers.to_dict(),
                },
                "holdout": None
                if self.holdout_before is None or self.holdout_after is None
                else {
                    "before": self.holdout_before.to_dict(),
                    "after": self.holdout_after.to_dict(),
                    "after_without_outliers": None
                    if self.holdout_after_inliers is None
                    else self.holdout_after_inliers.to_dict(),
                },
            },
        }


def damped_steps(J: FloatArray, b: FloatArray) -> Callable[[float], FloatArray]:
    """The Levenberg-Marquardt step ``δ(λ) = argmin ‖J δ − b‖² + λ‖δ‖²`` for any damping λ
    from one SVD: ``δ = V diag(s / (s² + λ)) Uᵀ b`` (λ = 0: the pseudo-inverse, Gauss-Newton),
    singular values below 1e-12 s₁ cut, so each damping trial is a cheap filter."""
    U_, s_, Vt_ = np.linalg.svd(J, full_matrices=False)
    Utb = U_.T @ b
    cut = s_ > s_[0] * 1e-12 if s_.size else s_ > 0

    def step(lam: float) -> FloatArray:
        return Vt_.T @ (np.where(cut, s_ / np.where(cut, s_ * s_ + lam, 1.0), 0.0) * Utb)

    return step


def damping_search(
    damped: Callable[[float], FloatArray],
    lam: float,
    free: Any,
    D: FloatArray,
    n: int,
    evaluate: Callable[[FloatArray], tuple[float, Any]],
    cost: float,
    xtol: float,
    always: bool = False,
) -> tuple[bool, float, float, float, Any]:
    """One Levenberg-Marquardt iteration's search over the damping: from λ = `lam`, try the
    step δ(λ) of `damped` (scaled back by `D` into the `n` parameters at `free`), and raise
    λ tenfold (from at least 1e-6) until `evaluate(step)` -> (cost, payload) is no worse than
    `cost`, the step is below `xtol`, or `always` (Gauss-Newton takes the first step).

    Returns (accepted, |δ|, λ, the trial's cost, its payload); not accepted once λ passes 1e10.
    """
    while True:
        delta = damped(lam)
        step = float(np.linalg.norm(delta))
        full = np.zeros(n)
        full[free] = delta / D
        cost_t, payload = evaluate(full)
        if always or cost_t <= cost or step < xtol:
            return True, step, lam, cost_t, payload
        lam = max(lam, 1e-6) * 10.0
        if lam > 1e10:
            return False, step, lam, cost_t, payload


def _loss_weights(loss: str, u: FloatArray, c: float) -> FloatArray:
    if loss == "linear":
        return np.ones_like(u)
    z = u / c
    if loss == "huber":
        return np.where(z <= 1.0, 1.0, 1.0 / np.maximum(z, 1e-300))
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z * z)
    return 1.0 / (1.0 + z * z)  # cauchy


def _robust_scale(d: FloatArray, r: int) -> float:
    """Scale s with ‖e_i‖/s ~ χ_r for Gaussian inliers: median(‖e_i‖)/√(χ²_r median)."""
    from scipy.stats import chi2  # see _solve

    return float(np.median(d) / np.sqrt(chi2.ppf(0.5, r)))


def _solve(
    nominal: KinematicModel,
    meas: Measurements,
    *,
    fixed: list[str],
    method: str,
    loss: str,
    f_scale: float | None,
    max_iter: int,
    tol: float,
    xtol: float,
    ftol: float,
    sigma_pos: float | None,
    sigma_rot: float | None,
    rank_tol: float,
    holdout: Measurements | None,
    callback: Callable[[IterationRecord], None] | None,
    prior: FloatArray | None = None,
    prior_center: FloatArray | None = None,
) -> CalibrationResult:
    """One Levenberg-Marquardt / Gauss-Newton solve from `nominal` (see `calibrate`).

    `prior` (N,) holds the standard deviation of a Gaussian prior on each parameter centred
    on `prior_center` (the values of `param_vector`; inf: none); it adds the rows
    ``(ζ_j − ζ0_j) / σ_j`` to the residual (a MAP estimate). Base and tool take no prior.
    """
    from scipy.stats import chi2  # here, not at the top: scipy.stats takes ~1 s to import

    if method not in ("lm", "gn"):
        raise KinchainError(f"expected `method` to be 'lm' or 'gn', got {method!r}")
    if loss not in LOSSES:
        raise KinchainError(f"expected `loss` to be one of {LOSSES}, got {loss!r}")
    check_joint_count(meas.source, meas.q.shape[1], nominal)
    r = meas.r
    l = meas.n_poses
    if l < 1:
        raise KinchainError(f"{meas.source}: no poses to calibrate from")
    sp = (
        meas.sigma_pos if meas.sigma_pos is not None else np.full(l, sigma_pos or DEFAULT_SIGMA_POS)
    )
    sr = (
        meas.sigma_rot if meas.sigma_rot is not None else np.full(l, sigma_rot or DEFAULT_SIGMA_ROT)
    )
    for nm, v in (("sigma_pos", sigma_pos), ("sigma_rot", sigma_rot)):
        if v is not None and not v > 0:
            raise KinchainError(f"expected `{nm}` > 0, got {v}")
    ident = identifiability(
        nominal, meas.q, r=r, fixed=fixed, sigma_pos=sp, sigma_rot=sr, rank_tol=rank_tol
    )
    mask = ident.mask()
    free = np.flatnonzero(mask)
    D = ident.scale[free]
    W = whitening(r, sp, sr)  # (l, r)
    T_meas = meas.poses
    c = float(f_scale) if f_scale is not None else float(np.sqrt(chi2.ppf(0.99, r)))
    if not c > 0:
        raise KinchainError(f"expected `f_scale` > 0, got {f_scale}")
    N = len(ident.names)

    def residual(m: KinematicModel) -> tuple[FloatArray, FloatArray]:
        T = m.fk(meas.q)
        return pose_error(T_meas, meas.position, T, r), T

    def rms(e: FloatArray) -> tuple[float, float | None]:
        pos = float(np.sqrt(np.mean(np.sum(e[:, -3:] ** 2, axis=1))))
        rot = float(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1)))) if r == 6 else None
        return pos, rot

    def weights(ew: FloatArray) -> FloatArray:
        d = np.linalg.norm(ew, axis=1)
        s = max(_robust_scale(d, r), 1e-300)
        return _loss_weights(loss, d / s, c)

    center = nominal.param_vector() if prior_center is None else np.asarray(prior_center, dtype=float)
    psig = np.full(N, np.inf) if prior is None else np.asarray(prior, dtype=float)
    psig[:12] = np.inf  # base and tool: no prior (the measurement frame may be anywhere)

    def prior_residual(m: KinematicModel, cols: Any) -> FloatArray:
        """``(ζ_j − ζ0_j) / σ_j`` of the parameters `cols` (0 where no prior)."""
        sig = psig[cols]
        has = np.isfinite(sig)
        return np.where(has, (m.param_vector()[cols] - center[cols]) / np.where(has, sig, 1.0), 0.0)

    def prior_cost(m: KinematicModel) -> float:
        return 0.5 * float(np.sum(prior_residual(m, free) ** 2)) if prior is not None else 0.0

    def trial_cost(m: KinematicModel, w: FloatArray, full: FloatArray) -> tuple[float, Any]:
        """The cost of m updated by the step `full` under the weights w, and (model, e, e W)."""
        trial = m.updated(full)
        e_t, _ = residual(trial)
        ew_t = e_t * W
        return 0.5 * float(np.sum(w * np.sum(ew_t * ew_t, axis=1))) + prior_cost(trial), (trial, e_t, ew_t)

    model = nominal
    e, _ = residual(model)
    ew = e * W
    w = weights(ew)
    cost = 0.5 * float(np.sum(w * np.sum(ew * ew, axis=1))) + prior_cost(model)
    lam = 1e-3 if method == "lm" else 0.0
    history = [IterationRecord(0, cost, *rms(e), 0.0, lam, True)]
    if callback:
        callback(history[0])
    converged, reason = False, f"maximum number of iterations ({max_iter}) reached"
    it = 0
    if np.max(np.abs(e)) < tol:
        converged, reason = True, "residual below tolerance at the nominal model"
    refined: Identifiability | None = None
    final_ident = ident
    while True:
        while not converged and it < max_iter:
            it += 1
            A, _ = weighted_matrix(model, meas.q, r, sp, sr, rot_err=e[:, :3] if r == 6 else None)
            sw = np.sqrt(np.repeat(w, r))
            J = A[:, free] / D * sw[:, None]
            b = ew.reshape(-1) * sw
            if prior is not None:
                # Prior rows: minimise ‖r_p + Δζ/σ‖² with Δζ = δ/D (see the docstring).
                sig = psig[free]
                J = np.concatenate([J, np.diag(np.where(np.isfinite(sig), 1.0 / (sig * D), 0.0))])
                b = np.concatenate([b, -prior_residual(model, free)])
            accepted, step, lam, cost_t, (trial, e_t, ew_t) = damping_search(
                damped_steps(J, b), lam, free, D, N, partial(trial_cost, model, w), cost, xtol,
                always=method == "gn",
            )
            if not accepted:
                history.append(IterationRecord(it, cost, *rms(e), step, lam, False))
                if callback:
                    callback(history[-1])
                converged, reason = (
                    True,
                    "no step reduces the cost further (damping above 1e10); at a minimum",
                )
                break
            old_cost = cost
            model, e, ew = trial, e_t, ew_t
            w_new = weights(ew)
            cost_same_w = cost_t
            w = w_new
            cost = 0.5 * float(np.sum(w * np.sum(ew * ew, axis=1))) + prior_cost(model)
            if method == "lm":
                lam = max(lam / 10.0, 1e-12)
            history.append(IterationRecord(it, cost, *rms(e), step, lam, True))
            if callback:
                callback(history[-1])
            if np.max(np.abs(e)) < tol:
                converged, reason = True, f"residual below tolerance {tol:g}"
            elif step < xtol:
                converged, reason = True, f"step below tolerance {xtol:g}"
            elif loss == "linear" and old_cost - cost_same_w <= ftol * old_cost:
                converged, reason = True, f"relative cost decrease below {ftol:g}"
            elif (
                loss != "linear" and abs(old_cost - cost_same_w) <= ftol * old_cost and step < 1e-6
            ):
                converged, reason = True, f"relative cost decrease below {ftol:g}"
        if refined is not None or not converged or it >= max_iter:
            break
        # A second look at the calibrated model: a nominal with special geometry (e.g. the
        # measured point exactly on the last joint axis) hides parameters that the real robot
        # shows; if more are identifiable here, estimate them too.
        again = identifiability(
            model,
            meas.q,
            r=r,
            fixed=ident.fixed_by_user,  # resolved once: `fixed` may be a spent iterator
            sigma_pos=sp,
            sigma_rot=sr,
            rank_tol=rank_tol,
        )
        if not set(again.identifiable) > set(ident.identifiable):
            break
        refined = final_ident = again
        free = np.flatnonzero(again.mask())
        D = again.scale[free]
        converged = False
        reason = f"maximum number of iterations ({max_iter}) reached"
        lam = 1e-3 if method == "lm" else 0.0

    # Covariance and standard errors at the solution.
    A, _ = weighted_matrix(model, meas.q, r, sp, sr, rot_err=e[:, :3] if r == 6 else None)
    sw = np.sqrt(np.repeat(w, r))
    J = A[:, free] / D * sw[:, None]
    Jp = (
        np.diag(np.where(np.isfinite(psig[free]), 1.0 / (psig[free] * D), 0.0))
        if prior is not None
        else np.zeros((0, len(free)))
    )
    ssr = float(np.sum(w * np.sum(ew * ew, axis=1)))
    try:
        H_inv = np.linalg.inv(J.T @ J + Jp.T @ Jp)
        # Effective number of parameters (the trace of the hat matrix; len(free) without a
        # prior): the residual degrees of freedom that σ̂ divides by.
        p_eff = float(np.trace(J @ H_inv @ J.T)) if len(free) else 0.0
    except np.linalg.LinAlgError:
        H_inv, p_eff = None, float(len(free))
    dof_res = l * r - p_eff
    s2 = ssr / dof_res if dof_res > 0.5 else None
    if H_inv is not None and s2 is not None:
        # Data rows scaled by 1/σ̂ (the noise the residuals show), prior rows as stated.
        cov = np.linalg.inv(J.T @ J / s2 + Jp.T @ Jp) / np.outer(D, D)
    else:
        cov = np.full((len(free), len(free)), np.nan)
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    # Outliers: poses far beyond the robust scale (and beyond the stated σ).
    d = np.linalg.norm(ew, axis=1)
    s = _robust_scale(d, r)
    thr = float(np.sqrt(chi2.ppf(1.0 - 1e-5, r))) * max(s, 1.0)
    out_mask = d > thr
    outliers = [int(x) for x in meas.lines[out_mask]]
    fit_inl = (
        error_stats(model, meas.subset(~out_mask)) if out_mask.any() and (~out_mask).any() else None
    )
    names_all = final_ident.names
    se_by: dict[str, float | None] = {names_all[j]: float(stderr[k]) for k, j in enumerate(free)}
    status_by = {
        nm: "fixed by user"
        if nm in final_ident.fixed_by_user
        else "held (Hayati)"
        if nm in final_ident.fixed_by_model
        else "estimated"
        if nm in se_by
        else "not identifiable"
        for nm in names_all
    }
    params = _parameter_table(nominal, model, names_all, se_by, status_by)
    offsets = {}
    for i, jn in enumerate(nominal.joint_names):
        key = "theta" if nominal.joint_types[i] == "revolute" else "d"
        offsets[jn] = float(getattr(model, key)[i] - getattr(nominal, key)[i])
    ho_b = ho_a = ho_inl = None
    ho_outliers: list[int] = []
    if holdout is not None:
        ho = holdout.position_only() if meas.rotation is None else holdout
        ho_b, ho_a = error_stats(nominal, ho), error_stats(model, ho)
        lh = ho.n_poses
        sph = (
            ho.sigma_pos
            if ho.sigma_pos is not None
            else np.full(lh, sigma_pos or DEFAULT_SIGMA_POS)
        )
        srh = (
            ho.sigma_rot
            if ho.sigma_rot is not None
            else np.full(lh, sigma_rot or DEFAULT_SIGMA_ROT)
        )
        eh = pose_error(ho.poses, ho.position, model.fk(ho.q), r) * whitening(r, sph, srh)
        ho_mask = np.linalg.norm(eh, axis=1) > thr
        ho_outliers = [int(x) for x in ho.lines[ho_mask]]
        if ho_mask.any() and (~ho_mask).any():
            ho_inl = error_stats(model, ho.subset(~ho_mask))
    return CalibrationResult(
        model=model,
        nominal=nominal,
        identifiability=ident,
        identifiability_refined=refined,
        converged=converged,
        reason=reason,
        iterations=it,
        history=history,
        parameters=params,
        encoder_offsets=offsets,
        sigma_hat=None if s2 is None else float(np.sqrt(s2)),
        outliers=outliers,
        fit_before=error_stats(nominal, meas),
        fit_after=error_stats(model, meas),
        holdout_before=ho_b,
        holdout_after=ho_a,
        fit_after_inliers=fit_inl,
        holdout_outliers=ho_outliers,
        holdout_after_inliers=ho_inl,
        loss=loss,
        method=method,
        covariance=cov,
    )


LEVELS = ("registration", "offsets", "full")


def offset_names(model: KinematicModel) -> list[str]:
    """The encoder-offset parameters: θ of revolute joints, d of prismatic ones."""
    return [
        f"theta{i + 1}" if t == "revolute" else f"d{i + 1}" for i, t in enumerate(model.joint_types)
    ]


def level_fixed(model: KinematicModel, level: str) -> list[str]:
    """Parameters that `level` holds at nominal: every joint parameter at ``registration``
    (base and tool only), all but the encoder offsets at ``offsets``, none at ``full``."""
    if level not in LEVELS:
        raise KinchainError(f"expected `level` to be one of {', '.join(LEVELS)}, got {level!r}")
    if level == "full":
        return []
    keep = set(offset_names(model)) if level == "offsets" else set()
    return [n for n in model.param_names() if not n.startswith(("base.", "tool.")) and n not in keep]


def generic_count(model: KinematicModel, r: int, fixed: list[str]) -> int:
    """How many parameters not in `fixed` are identifiable from generic poses (200 random
    configurations within the limits): the most that any set of measurements can identify."""
    from kinchain.calibration.simulate import random_configurations

    q = random_configurations(model, 200, np.random.default_rng(0))
    # A tool point exactly on the last joint axis (a flange origin) hides parameters that a real
    # marker shows: count with the point moved off it.
    off = np.eye(4)
    off[:3, 3] = [0.011, 0.013, 0.017]
    generic = model.replace(tool=model.tool @ off)
    return identifiability(generic, q, r=r, fixed=sorted(set(fixed))).n_identifiable


def calibrate(
    robot: Any,
    measurements: Measurements,
    *,
    level: str = "full",
    register: bool = True,
    fixed: Iterable[str] | str | None = None,
    prior: Any = None,
    method: str = "lm",
    loss: str = "linear",
    f_scale: float | None = None,
    max_iter: int = 50,
    tol: float = 1e-12,
    xtol: float = 1e-10,
    ftol: float = 1e-12,
    sigma_pos: float | None = None,
    sigma_rot: float | None = None,
    hayati: Any = "auto",
    hayati_threshold: float = DEFAULT_HAYATI_THRESHOLD,
    rank_tol: float = DEFAULT_RANK_TOL,
    position_only: bool = False,
    holdout: Measurements | None = None,
    checks: bool = True,
    select: float | None = None,
    callback: Callable[[IterationRecord], None] | None = None,
) -> CalibrationResult:
    """Calibrate the kinematic parameters of `robot` from measured poses.

    The fit runs in stages so that its result never depends on where the measurement frame
    is: a closed-form registration (`kinchain.calibration.registration`: the measurement
    frame ``T_m0`` and the tool point or frame), then Levenberg-Marquardt on base and tool,
    then on base, tool and the encoder offsets, then on every identifiable parameter, each
    stage starting where the previous one ended and stopping at `level`.

    Parameters
    ----------
    robot : KinematicModel, DHRobot, Chain, built-in name or description file
        The nominal model (modified DH; Hayati's β added on nearly parallel axes, see
        `kinchain.calibration.KinematicModel`).
    measurements : Measurements
        Joint values and measured tool poses (see `read_measurements`).
    level : {"registration", "offsets", "full"}
        What to estimate: base and tool only; plus the encoder offsets (θ of revolute, d of
        prismatic joints); or every identifiable parameter. (``"auto"`` is
        `kinchain.calibration.select_model`.)
    register : bool
        Start from the closed-form registration (default). False starts from the nominal
        base and tool, which must then be close to the truth.
    fixed : names or shell patterns
        Parameters held at their nominal values, e.g. ``["base.*", "tool.r?"]``, on top of
        those the level holds.
    prior : None, "default", float or dict
        A Gaussian prior on the joint parameters (a MAP estimate, see `priors`): "default"
        (the manufacturing-tolerance defaults of `DEFAULT_PRIOR`), a float (those defaults
        times it), or a dict of group or parameter names to standard deviations (m, rad).
    method : {"lm", "gn"}
        Levenberg-Marquardt (default: damped, monotone, more reliable far from the solution)
        or plain Gauss-Newton (``Δζ = Φ̄⁺ Δx̄``, every step taken).
    loss : {"linear", "huber", "soft_l1", "cauchy"}
        Robust loss on each pose's weighted residual norm (IRLS); "cauchy" resists gross outliers.
    f_scale : float, optional
        Loss threshold in units of the robust residual scale; default ``√χ²_r(0.99)``.
    max_iter, tol, xtol, ftol
        Iteration limit (per stage); residual (m/rad), scaled-step and relative-cost tolerances.
    sigma_pos, sigma_rot : float, optional
        Standard deviations (m, rad) where the file has no ``sigma_pos``/``sigma_rot``
        columns; default 1e-4 each.
    hayati, hayati_threshold
        Which rows get Hayati's β (see `KinematicModel.from_dh`).
    rank_tol : float
        Rank tolerance of the identifiability step.
    position_only : bool
        Use only the positions of full-pose data.
    holdout : Measurements, optional
        Held-out poses (in the same measurement frame) for the before/after validation errors.
    select : float, optional
        Parameter selection for prediction: joint parameters whose estimate is below `select`
        standard errors from nominal are held at nominal (backward elimination, the rest
        re-estimated each round); ``CalibrationResult.selection`` says why for each, with its
        effect on these poses. 2 is a usual threshold; None (default) keeps every one.
    checks : bool
        Stop before solving on likely unit or data mistakes (see
        `kinchain.calibration.sanity.check_measurements`).
    callback : callable, optional
        Called with each `IterationRecord` (progress display).

    Returns
    -------
    CalibrationResult
        ``fit_before``/``holdout_before`` are the errors of the nominal model placed by the
        registration (of the nominal as given with ``register=False``).
    """
    from kinchain.calibration.priors import prior_sigmas
    from kinchain.calibration.registration import register as register_frames
    from kinchain.calibration.sanity import check_measurements

    if method not in ("lm", "gn"):
        raise KinchainError(f"expected `method` to be 'lm' or 'gn', got {method!r}")
    if loss not in LOSSES:
        raise KinchainError(f"expected `loss` to be one of {LOSSES}, got {loss!r}")
    if not isinstance(measurements, Measurements):
        raise KinchainError(
            f"expected `measurements` to be Measurements, got {type(measurements).__name__}"
        )
    if isinstance(max_iter, bool) or int(max_iter) < 0:
        raise KinchainError(f"expected `max_iter` >= 0, got {max_iter}")
    if level not in LEVELS:
        raise KinchainError(f"expected `level` to be one of {', '.join(LEVELS)}, got {level!r}")
    for nm, v in (("sigma_pos", sigma_pos), ("sigma_rot", sigma_rot)):
        if v is not None and not v > 0:
            raise KinchainError(f"expected `{nm}` > 0, got {v}")
    nominal = as_model(robot, hayati=hayati, threshold=hayati_threshold)
    meas = measurements.position_only() if position_only else measurements
    check_joint_count(meas.source, meas.q.shape[1], nominal)
    if holdout is not None:
        check_joint_count(holdout.source, holdout.q.shape[1], nominal)
    names = nominal.param_names()
    user_fixed = resolve_fixed(names, fixed)
    psig = None if prior is None else prior_sigmas(nominal, prior)
    if checks:
        check_measurements(
            nominal, meas, n_params=generic_count(nominal, meas.r, user_fixed + level_fixed(nominal, level)),
            level=level,
        )
    reg = None
    start = nominal
    if register:
        # A frame the user holds (any of its components) keeps its nominal value.
        tool_comps = ("tool.x", "tool.y", "tool.z") if meas.r == 3 else tuple(f"tool.{c}" for c in FRAME_PARAMS)
        reg = register_frames(
            nominal,
            meas,
            base=not any(n.startswith("base.") for n in user_fixed),
            tool=not any(n in tool_comps for n in user_fixed),
        )
        start = reg.model
    ho = None if holdout is None else holdout.position_only() if position_only else holdout
    common: dict[str, Any] = dict(
        method=method, loss=loss, f_scale=f_scale, max_iter=max_iter, tol=tol, xtol=xtol,
        ftol=ftol, sigma_pos=sigma_pos, sigma_rot=sigma_rot, rank_tol=rank_tol,
        holdout=ho, callback=callback,
    )
    stages: list[dict[str, Any]] = []
    history: list[IterationRecord] = []
    res: CalibrationResult | None = None
    for stage in LEVELS[: LEVELS.index(level) + 1]:
        held = sorted(set(user_fixed) | set(level_fixed(nominal, stage)), key=names.index)
        res = _solve(
            start,
            meas,
            fixed=held,
            prior=psig if stage != "registration" else None,
            prior_center=nominal.param_vector(),
            **common,
        )
        offset = history[-1].iteration if history else 0
        history += [
            IterationRecord(h.iteration + offset, h.cost, h.pos_rms, h.rot_rms, h.step, h.damping, h.accepted)
            for h in (res.history if not history else res.history[1:])
        ]
        stages.append(
            {
                "level": stage,
                "iterations": res.iterations,
                "converged": res.converged,
                "reason": res.reason,
                "n_estimated": sum(1 for p in res.parameters if p["status"] == "estimated"),
                "fit_pos_rms": res.fit_after.pos_rms,
                "fit_rot_rms": res.fit_after.rot_rms,
            }
        )
        start = res.model
    assert res is not None
    nom_vec = nominal.param_vector()

    def again(res: CalibrationResult, reset: list[str], held: list[str]) -> CalibrationResult:
        """Reset `reset` to nominal and solve the last stage again from there, holding `held`."""
        vec = res.model.param_vector()
        delta = np.zeros(len(names))
        for nm in reset:
            j = names.index(nm)
            delta[j] = nom_vec[j] - vec[j]
        out = _solve(
            res.model.updated(delta), meas, fixed=held, prior=psig, prior_center=nom_vec, **common
        )
        stages[-1].update(
            iterations=stages[-1]["iterations"] + out.iterations,
            converged=out.converged,
            reason=out.reason,
            n_estimated=sum(1 for p in out.parameters if p["status"] == "estimated"),
            fit_pos_rms=out.fit_after.pos_rms,
            fit_rot_rms=out.fit_after.rot_rms,
        )
        history.extend(
            IterationRecord(h.iteration + history[-1].iteration, h.cost, h.pos_rms, h.rot_rms, h.step,
                            h.damping, h.accepted)
            for h in out.history[1:]
        )
        return out

    # A parameter the last stage cannot identify stays at its nominal value, as the report says,
    # although an earlier, smaller stage may have moved it: reset those and solve the stage again.
    vec = res.model.param_vector()
    moved = [
        p["name"]
        for j, p in enumerate(res.parameters)
        if p["status"] == "not identifiable" and j >= 12 and vec[j] != nom_vec[j]
    ]
    if moved and len(stages) > 1:
        res = again(res, moved, held)
    # Parameter selection for prediction: backward elimination of the joint parameters whose
    # estimate the data do not resolve (|change| / standard error below `select`), a few at a
    # time, each round re-estimating the rest.
    selection: dict[str, str] = {}
    if select is not None and level != "registration":
        if not (isinstance(select, (int, float)) and select > 0):
            raise KinchainError(f"expected `select` (a t threshold) > 0, got {select}")
        for _ in range(len(names)):
            vec = res.model.param_vector()
            weak: list[tuple[float, str, float, float]] = []
            for j, p in enumerate(res.parameters):
                if j < 12 or p["status"] != "estimated":
                    continue
                change, se_j = vec[j] - nom_vec[j], p["stderr"]
                t = abs(change) / se_j if se_j else math.inf
                if t < select:
                    weak.append((t, p["name"], change, se_j or 0.0))
            if not weak:
                break
            weak.sort()
            drop = weak[: max(1, len(weak) // 3)]
            eff = _effects(res.model, meas, [nm for _, nm, _, _ in drop], {nm: ch for _, nm, ch, _ in drop})
            for t, nm, ch, se_j in drop:
                unit, f = ("mrad", 1e3) if _is_angle(nm) else ("mm", 1e3)
                selection[nm] = (
                    f"change {ch * f:+.3g} ± {se_j * f:.3g} {unit} (t = {t:.2f} < {select:g}): its effect over "
                    f"these poses is {eff[nm] * 1e3:.3g} mm RMS, below what the data resolve; held at nominal"
                )
            held = sorted(set(held) | {nm for _, nm, _, _ in drop}, key=names.index)
            res = again(res, [nm for _, nm, _, _ in drop], held)
    model = res.model
    # The parameter table against the nominal as given (the stages each start elsewhere).
    se = {p["name"]: p["stderr"] for p in res.parameters}
    status = {p["name"]: p["status"] for p in res.parameters}
    for nm in user_fixed:
        status[nm] = "fixed by user"
    lvl_held = set(level_fixed(nominal, level)) - set(user_fixed)
    for nm in lvl_held:
        status[nm] = f"held ({level} level)"
    for nm in selection:
        status[nm] = "held (selection)"
    params = _parameter_table(nominal, model, names, se, status)
    offsets = {}
    for i, jn in enumerate(nominal.joint_names):
        key = "theta" if nominal.joint_types[i] == "revolute" else "d"
        offsets[jn] = float(getattr(model, key)[i] - getattr(nominal, key)[i])
    before = reg.model if reg is not None else nominal
    warnings = list(res.identifiability.warnings)
    sp_stated = (
        float(np.median(meas.sigma_pos)) if meas.sigma_pos is not None else (sigma_pos or DEFAULT_SIGMA_POS)
    )
    if res.sigma_hat is not None and res.sigma_hat > 3.0:
        warnings.append(
            f"the residual (position RMS {res.fit_after.pos_rms * 1e3:.4g} mm) is "
            f"{res.sigma_hat:.3g} times the stated measurement noise (σ_pos = {sp_stated * 1e3:.4g} mm): "
            "wrong units or frame, outliers, unmodelled effects, or a noise level stated too low?"
        )
    if res.sigma_hat is None:
        warnings.append(
            f"{meas.n_poses} poses give no more equations than parameters: σ̂ and standard errors "
            "are unavailable; measure more poses"
        )
    out = replace(
        res,
        nominal=nominal,
        registered=before,
        iterations=sum(st["iterations"] for st in stages),
        history=history,
        converged=all(st["converged"] for st in stages),
        reason=res.reason if res.converged else f"{stages[-1]['level']} stage: {res.reason}",
        parameters=params,
        encoder_offsets=offsets,
        fit_before=error_stats(before, meas),
        holdout_before=None if ho is None else error_stats(before, ho),
        level=level,
        registration=reg,
        stages=stages,
        warnings=warnings,
        selection=selection,
        prior=None if psig is None else {n: float(v) for n, v in zip(names, psig, strict=True) if np.isfinite(v)},
    )
    from kinchain.calibration.prediction import predicted_summary

    return replace(out, predicted=predicted_summary(out, meas.q))


def _is_angle(name: str) -> bool:
    return name.split(".")[-1] in ("rx", "ry", "rz") or name.startswith(("alpha", "beta", "theta"))


def _effects(model: KinematicModel, meas: Measurements, names: list[str], change: dict[str, float]) -> dict[str, float]:
    """RMS over the poses of the tool-point displacement (m) that each parameter's change makes."""
    from kinchain.calibration.regressor import calibration_matrix

    Phi, _ = calibration_matrix(model, meas.q, r=3)
    allnames = model.param_names()
    return {
        nm: float(np.sqrt(np.mean(np.sum((Phi[:, :, allnames.index(nm)] * change[nm]) ** 2, axis=1))))
        for nm in names
    }


def _parameter_table(
    nominal: KinematicModel,
    model: KinematicModel,
    names: list[str],
    stderr: dict[str, float | None],
    status: dict[str, str],
) -> list[dict[str, Any]]:
    """One row per parameter: nominal, estimate, change (against `nominal`), stderr, status."""
    xi = {
        "base": _log(_inv(nominal.base) @ model.base),
        "tool": _log(_inv(nominal.tool) @ model.tool),
    }
    vals_nom = nominal.param_vector()
    vals_new = model.param_vector()
    rows = []
    for j, nm in enumerate(names):
        if nm.startswith(("base.", "tool.")):
            frame, comp = nm.split(".")
            k = ("rx", "ry", "rz", "x", "y", "z").index(comp)
            nomv, change = 0.0, float(xi[frame][k])
        else:
            nomv, change = float(vals_nom[j]), float(vals_new[j] - vals_nom[j])
        se = stderr.get(nm)
        rows.append(
            {
                "name": nm,
                "nominal": nomv,
                "estimate": nomv + change,
                "change": change,
                "stderr": None if se is None or not np.isfinite(se) else float(se),
                "status": status.get(nm, "not identifiable"),
                "unit": "rad"
                if nm.split(".")[-1] in ("rx", "ry", "rz")
                or nm.startswith(("alpha", "beta", "theta"))
                else "m",
            }
        )
    return rows
