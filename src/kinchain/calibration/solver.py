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
from dataclasses import dataclass, replace
from functools import lru_cache, partial
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.blocks import (
    DEFAULT_SIGMA_POS,
    DEFAULT_SIGMA_ROT,
    Block,
    PlaneBlock,
    PointBlock,
    PoseBlock,
    blocks_of,
)
from kinchain.calibration.identifiability import (
    DEFAULT_RANK_TOL,
    Identifiability,
    analyse,
    hayati_held,
    identifiability,
    resolve_fixed,
)
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import (
    DEFAULT_HAYATI_THRESHOLD,
    FRAME_PARAMS,
    KinematicModel,
    as_model,
    check_joint_count,
)
from kinchain.calibration.observations import Observations
from kinchain.calibration.problem import Problem, _Stack
from kinchain.calibration.result import (
    CalibrationResult,
    ErrorStats,
    GeneralResult,
    IterationRecord,
    error_stats,
    pose_errors,
)
from kinchain.lie.se3 import _inv, _log

__all__ = [
    "DEFAULT_SIGMA_POS",
    "DEFAULT_SIGMA_ROT",
    "LEVELS",
    "LOSSES",
    "CalibrationResult",
    "ErrorStats",
    "GeneralResult",
    "Problem",
    "calibrate",
    "error_stats",
    "pose_errors",
]

LOSSES = ("linear", "huber", "soft_l1", "cauchy")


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


def _chi2_ppf(p: float, k: Any) -> Any:
    """Quantile of χ²_k: ``2 P⁻¹(k/2, p)`` with the regularised incomplete gamma (no scipy.stats)."""
    k = np.asarray(k, dtype=float)
    if k.ndim != 1:
        from scipy.special import gammaincinv

        return 2.0 * gammaincinv(k / 2.0, p)
    # once per distinct (p, k): a solve asks for three quantiles of the few unit sizes (6, 3, 1)
    ks, back = np.unique(k, return_inverse=True)
    return np.array([_chi2_quantile(p, float(x)) for x in ks])[back]


@lru_cache(maxsize=256)
def _chi2_quantile(p: float, k: float) -> float:
    from scipy.special import gammaincinv

    return float(2.0 * gammaincinv(np.array([k]) / 2.0, p)[0])


def _loss_weights(loss: str, u: FloatArray, c: Any) -> FloatArray:
    if loss == "linear":
        return np.ones_like(u)
    z = u / c
    if loss == "huber":
        return np.where(z <= 1.0, 1.0, 1.0 / np.maximum(z, 1e-300))
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z * z)
    return 1.0 / (1.0 + z * z)  # cauchy


@dataclass
class _Solution:
    model: KinematicModel
    states: list[Any]
    ident: Identifiability
    refined: Identifiability | None
    converged: bool
    reason: str
    iterations: int
    history: list[IterationRecord]
    free: Any
    cov: FloatArray
    stderr: FloatArray
    sigma_hat: float | None
    unit_weights: FloatArray
    threshold: float
    outlier_mask: Any
    #: the evaluation (with Φ) at `model` and `states`, and the one without Φ where the solve
    #: made it (the accepted trial step's; None otherwise): what `record` and the next stage
    #: would compute again
    stack: _Stack | None = None
    plain: _Stack | None = None
    #: the leave-one-out position error (`_leave_one_out`), computed when asked: only the last
    #: solve of a calibration reports it (the stages before and the re-solves are discarded)
    loo: Callable[[], float | None] = lambda: None


def _analyse(
    problem: Problem, model: KinematicModel, stack: _Stack, fixed: list[str], by_model: dict[str, str], rank_tol: float
) -> Identifiability:
    assert stack.A is not None
    return analyse(
        stack.A * stack.w[:, None], problem.names, model, problem.configurations(), fixed_by_user=fixed,
        fixed_by_model=by_model, n_units=problem.n_units, r=problem.r, rank_tol=rank_tol,
    )


def _solve(
    problem: Problem,
    model: KinematicModel,
    states: list[Any],
    *,
    fixed: list[str],
    by_model: dict[str, str],
    method: str,
    loss: str,
    f_scale: float | None,
    max_iter: int,
    tol: float,
    xtol: float,
    ftol: float,
    gtol: float,
    rank_tol: float,
    callback: Callable[[IterationRecord], None] | None,
    prior: FloatArray | None = None,
    prior_center: FloatArray | None = None,
    start: _Stack | None = None,
) -> _Solution:
    """One Levenberg-Marquardt / Gauss-Newton solve of `problem` from `model` and `states`.

    `start`: the problem's evaluation at `model` and `states` where the caller has it (the
    previous stage's solution; used where the problem has no joint terms, whose columns
    depend on the parameters a solve estimates).

    `prior` (len(names),) holds the standard deviation of a Gaussian prior on each parameter
    centred on `prior_center` (the model's ``param_vector`` values; inf: none); it adds the rows
    ``(ζ_j − ζ0_j) / σ_j`` to the residual (a MAP estimate). Base, tool and the blocks'
    own unknowns take no prior.

    Converged means a stationary point: the residual below `tol`, the scaled step below
    `xtol`, the relative cost decrease below `ftol`, or the decrease a full Gauss-Newton step
    still promises below `gtol` (χ² units, and relative to the cost: the gradient at the noise
    level); or no damping makes a step that lowers the cost. `max_iter` is a safety net.
    """
    N = problem.N
    n_all = len(problem.names)
    held = set(fixed) | set(by_model)
    not_held = [j for j, nm in enumerate(problem.names) if nm not in held]
    problem.active = not_held
    if problem.frozen is None:  # kept through the re-solves of one stage (see Problem.freeze)
        problem.freeze(model, states)
    stack = start if start is not None and problem.terms is None else problem.evaluate(model, states)
    ident = _analyse(problem, model, stack, fixed, by_model, rank_tol)
    plain: _Stack | None = None  # the evaluation without Φ at `model`, where a step made it
    free = np.flatnonzero(ident.mask())
    problem.active = free
    D = ident.scale[free]
    dims = stack.dims
    c = np.full(len(dims), float(f_scale)) if f_scale is not None else np.sqrt(_chi2_ppf(0.99, np.maximum(dims, 1)))
    if not np.all(c > 0):
        raise KinchainError(f"expected `f_scale` > 0, got {f_scale}")
    chi_med = np.sqrt(_chi2_ppf(0.5, np.maximum(dims, 1)))

    def robust_scale(d: FloatArray) -> float:
        """s with ‖e_g‖/s ~ χ_dims for Gaussian inliers: the median of ‖e_g‖/√(χ²_dims median)."""
        return float(np.median(d / chi_med))

    def weights(st: _Stack) -> FloatArray:
        d = st.unit_norms()
        if loss == "linear":
            return np.ones_like(d)  # (_loss_weights' own, whatever the scale)
        s = max(robust_scale(d), 1e-300)
        return _loss_weights(loss, d / s, c)

    # The prior's centre and σ over every column: the model's parameters (centre: the nominal
    # values) and the joint terms (centre 0); the measurement types' own unknowns take none.
    center = np.zeros(n_all)
    center[:N] = model.param_vector() if prior_center is None else np.asarray(prior_center, dtype=float)[:N]
    psig = np.full(n_all, np.inf)
    if prior is not None:
        pv = np.asarray(prior, dtype=float)
        psig[: len(pv)] = pv
    psig[:12] = np.inf  # base and tool: no prior (the measurement frame may be anywhere)
    has_prior = prior is not None and bool(np.any(np.isfinite(psig)))
    tc = problem.term_cols

    def values(m: KinematicModel, sts: list[Any]) -> FloatArray:
        v = np.full(n_all, np.nan)
        v[:N] = m.param_vector()
        if len(tc):
            v[tc] = sts[-1]
        return v

    def prior_residual(m: KinematicModel, sts: list[Any], cols: Any) -> FloatArray:
        """``(ζ_j − ζ0_j) / σ_j`` of the parameters `cols` (0 where no prior)."""
        cols = np.asarray(cols, dtype=int)
        sig = psig[cols]
        has = np.isfinite(sig)
        v = np.where(has, values(m, sts)[cols] - center[cols], 0.0)
        return np.where(has, v / np.where(has, sig, 1.0), 0.0)

    def prior_cost(m: KinematicModel, sts: list[Any]) -> float:
        return 0.5 * float(np.sum(prior_residual(m, sts, free) ** 2)) if has_prior else 0.0

    def data_cost(st: _Stack, w: FloatArray) -> float:
        return 0.5 * float(np.sum(w * st.unit_norms() ** 2))

    def trial_cost(m: KinematicModel, sts: list[Any], w: FloatArray, full: FloatArray) -> tuple[float, Any]:
        """The cost after the step `full` under the unit weights w, and (model, states, stack)."""
        m_t, s_t = problem.updated(m, sts, full)
        st_t = problem.evaluate(m_t, s_t, jacobian=False)
        return data_cost(st_t, w) + prior_cost(m_t, s_t), (m_t, s_t, st_t)

    def pos_rot(st: _Stack) -> tuple[float, float | None]:
        return problem.rms(st)

    def system(m: KinematicModel, sts: list[Any], st: _Stack, w: FloatArray) -> tuple[FloatArray, FloatArray]:
        assert st.A is not None
        sw = np.sqrt(w[st.group]) * st.w
        J = st.A[:, free] / D * sw[:, None]
        b = st.e * sw
        if has_prior:
            # Prior rows: minimise ‖r_p + Δζ/σ‖² with Δζ = δ/D (see the docstring).
            sig = psig[free]
            J = np.concatenate([J, np.diag(np.where(np.isfinite(sig), 1.0 / (sig * D), 0.0))])
            b = np.concatenate([b, -prior_residual(m, sts, free)])
        return J, b

    def stationary(J: FloatArray, b: FloatArray, damped: Callable[[float], FloatArray] | None) -> bool:
        """The gradient at the noise level: the cost decrease that a full Gauss-Newton step
        still promises, ``½ ‖J J⁺ b‖²`` (in units of the weighted χ², i.e. of the stated σ²),
        is below `gtol` and below `gtol` times the cost: the parameters are then within about
        √(2 gtol) standard errors of the stationary point. (Noise-free data never meet the
        relative part before the residual tolerance.) `damped`: `damped_steps` of J, b (the
        iteration's one SVD, which its damping search uses too; None where J has no column or
        b is 0: stationary)."""
        if damped is None:
            return True
        gain = 0.5 * float(np.sum((J @ damped(0.0)) ** 2))
        cost_now = 0.5 * float(b @ b)
        return gain <= gtol and gain <= gtol * cost_now

    w = weights(stack)
    cost = data_cost(stack, w) + prior_cost(model, states)
    lam = 1e-3 if method == "lm" else 0.0
    history = [IterationRecord(0, cost, *pos_rot(stack), 0.0, lam, True)]
    if callback:
        callback(history[0])
    converged, reason = False, f"maximum number of iterations ({max_iter}) reached"
    it = 0
    if np.max(np.abs(stack.e)) < tol:
        converged, reason = True, "residual below tolerance at the start"
    refined: Identifiability | None = None
    final_ident = ident
    while True:
        while not converged and it < max_iter:
            J, b = system(model, states, stack, w)
            damped = damped_steps(J, b) if J.shape[1] and np.any(b) else None
            if stationary(J, b, damped):
                converged = True
                reason = f"a Gauss-Newton step would lower the cost by less than {gtol:g} (a stationary point)"
                break
            it += 1
            assert damped is not None  # (not stationary)
            accepted, step, lam, cost_t, (trial, s_t, st_t) = damping_search(
                damped, lam, free, D, n_all, partial(trial_cost, model, states, w), cost, xtol,
                always=method == "gn",
            )
            if not accepted:
                history.append(IterationRecord(it, cost, *pos_rot(stack), step, lam, False))
                if callback:
                    callback(history[-1])
                converged, reason = True, "no step reduces the cost further (damping above 1e10); at a minimum"
                break
            old_cost = cost
            model, states, plain = trial, s_t, st_t
            stack = problem.evaluate(model, states) if st_t.A is None else st_t
            cost_same_w = cost_t
            w = weights(stack)
            cost = data_cost(stack, w) + prior_cost(model, states)
            if method == "lm":
                lam = max(lam / 10.0, 1e-12)
            history.append(IterationRecord(it, cost, *pos_rot(stack), step, lam, True))
            if callback:
                callback(history[-1])
            if np.max(np.abs(stack.e)) < tol:
                converged, reason = True, f"residual below tolerance {tol:g}"
            elif step < xtol:
                converged, reason = True, f"step below tolerance {xtol:g}"
            elif loss == "linear" and old_cost - cost_same_w <= ftol * old_cost:
                converged, reason = True, f"relative cost decrease below {ftol:g}"
            elif loss != "linear" and abs(old_cost - cost_same_w) <= ftol * old_cost and step < 1e-6:
                converged, reason = True, f"relative cost decrease below {ftol:g}"
        if refined is not None or not converged or it == 0 or it >= max_iter:
            break
        # A second look at the solution. A nominal with special geometry (the measured point
        # exactly on the last joint axis) hides parameters that the real robot shows; and
        # constraints such as fixed points and distances hide redundancies (a rigid motion of
        # the base with the sockets, a ballbar's scale against the arm's size) that exist
        # exactly only where they are met. Where the analysis here differs, solve again with
        # the parameters it keeps.
        problem.active = not_held
        problem.freeze(model, states)
        # (without joint terms the evaluation does not depend on the estimated set: `stack` is it)
        at = stack if problem.terms is None else problem.evaluate(model, states)
        again = _analyse(problem, model, at, ident.fixed_by_user, by_model, rank_tol)
        problem.active = free
        if set(again.identifiable) == set(final_ident.identifiable):
            break
        refined = final_ident = again
        free = np.flatnonzero(again.mask())
        problem.active = free
        D = again.scale[free]
        converged = False
        reason = f"maximum number of iterations ({max_iter}) reached"
        lam = 1e-3 if method == "lm" else 0.0
    # Covariance and standard errors at the solution.
    J, b_all = system(model, states, stack, w)
    M = len(stack.e)
    Jd, Jp = J[:M], J[M:]
    ssr = float(np.sum(w * stack.unit_norms() ** 2))
    try:
        H_inv = np.linalg.inv(Jd.T @ Jd + Jp.T @ Jp)
        # The effective number of parameters (the trace of the hat matrix; len(free) without a
        # prior) is what the residual's degrees of freedom lose.
        p_eff = float(np.trace(Jd @ H_inv @ Jd.T)) if len(free) else 0.0
    except np.linalg.LinAlgError:
        H_inv, p_eff = None, float(len(free))
    dof_res = M - p_eff
    s2 = ssr / dof_res if dof_res > 0.5 else None
    if H_inv is not None and s2 is not None:
        # Data rows scaled by 1/σ̂ (the noise the residuals show), prior rows as stated.
        cov = np.linalg.inv(Jd.T @ Jd / s2 + Jp.T @ Jp) / np.outer(D, D)
    else:
        cov = np.full((len(free), len(free)), np.nan)
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    sw_rows = np.sqrt(w[stack.group]) * stack.w
    loo: Callable[[], float | None] = (
        (lambda: None) if H_inv is None else partial(_leave_one_out, problem, stack, Jd, b_all[:M], H_inv, sw_rows)
    )
    # Outliers: units far beyond the robust scale (and beyond the stated σ).
    d = stack.unit_norms()
    threshold = max(robust_scale(d), 1.0)
    thr_units = np.sqrt(_chi2_ppf(1.0 - 1e-5, np.maximum(dims, 1))) * threshold
    return _Solution(
        model=model, states=states, ident=ident, refined=refined, converged=converged, reason=reason, iterations=it,
        history=history, free=free, cov=cov, stderr=stderr, sigma_hat=None if s2 is None else float(np.sqrt(s2)),
        unit_weights=w, threshold=threshold, outlier_mask=d > thr_units, loo=loo, stack=stack, plain=plain,
    )


def _leave_one_out(
    problem: Problem, stack: _Stack, J: FloatArray, r: FloatArray, H_inv: FloatArray, sw: FloatArray
) -> float | None:
    """The leave-one-unit-out position error (m RMS) of the fit, in closed form.

    For the least-squares problem linearised at the solution (weighted rows J, residual r,
    ``H = JᵀJ + J_pᵀJ_p`` with the prior's rows), the residual of unit g when the fit leaves g
    out is ``(I − J_g H⁻¹ J_gᵀ)⁻¹ r_g`` (the grouped form of the PRESS identity, exact for a
    linear model with a quadratic prior: Allen 1974; Hastie, Tibshirani & Friedman, *The
    Elements of Statistical Learning*, 2009, eq. 7.52). Unwhitened and reduced to the units'
    positions (every marker, pose position, distance, contact), it estimates the k-fold
    cross-validation error of `kinchain.calibration.selection.cross_validate` at the cost of
    one fit. None where a unit's hat block is singular (a unit that alone fixes a parameter).
    """
    e = np.empty(len(r))
    order = np.argsort(stack.group, kind="stable")
    dims = stack.dims
    if dims.size and dims[0] > 0 and np.all(dims == dims[0]):
        # units of one size (poses, points): every unit's solve at once, the same numbers
        idx = order.reshape(len(dims), int(dims[0]))
        Jg = J[idx]
        Hgg = Jg @ H_inv @ np.swapaxes(Jg, 1, 2)
        try:
            rg = np.linalg.solve(np.eye(idx.shape[1]) - Hgg, r[idx][..., None])[..., 0]
        except np.linalg.LinAlgError:
            return None
        e[idx] = rg / sw[idx]
    else:
        bounds = np.cumsum(np.concatenate([[0], dims]))
        for g in range(len(dims)):
            idx = order[bounds[g] : bounds[g + 1]]
            Jg = J[idx]
            Hgg = Jg @ H_inv @ Jg.T
            try:
                rg = np.linalg.solve(np.eye(len(idx)) - Hgg, r[idx])
            except np.linalg.LinAlgError:
                return None
            e[idx] = rg / sw[idx]
    if not np.all(np.isfinite(e)):
        return None
    # position rows and the number of measured points (a 3-vector or a 1-d distance/contact each)
    sq, n_pts, start = 0.0, 0, 0
    for blk, ev in zip(problem.blocks, stack.evals, strict=True):
        m = len(ev.e)
        eb = e[start : start + m]
        start += m
        if isinstance(blk, PoseBlock) and blk.r == 6:
            sq += float(np.sum(eb.reshape(-1, 6)[:, 3:] ** 2))
            n_pts += blk.n_units
        elif blk.r == 1:
            sq += float(np.sum(eb**2))
            n_pts += m
        else:
            sq += float(np.sum(eb**2))
            n_pts += m // 3
    return float(np.sqrt(sq / max(n_pts, 1)))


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


def held_by_types(model: KinematicModel, blocks: list[Block], fixed: list[str]) -> dict[str, str]:
    """Parameters that the measurement types cannot see, with the reason: the d that Hayati's
    β replaces; the tool orientation with several markers (their offsets absorb it); the base
    when only distances are measured."""
    held = hayati_held(model, fixed)
    kinds = {b.kind for b in blocks}
    if any(isinstance(b, PointBlock) and b.rows.k > 1 for b in blocks):
        for c in ("rx", "ry", "rz"):
            held.setdefault(
                f"tool.{c}", "held (markers): the marker offsets in the tool frame absorb the tool orientation"
            )
    if kinds == {"distances"}:
        for c in FRAME_PARAMS:
            held.setdefault(f"base.{c}", "held (distances): distances between tool points do not see the base")
    if not any(b.length_reference for b in blocks):
        # No length reference: the arm's size is a gauge (Zhuang & Roth, "Camera-aided robot
        # calibration", 1996, ch. on point constraints: one length must be given). Hold the
        # longest of its lengths, which carries the scale with the least relative error.
        # (not row 1's a, d or the last row's d: the base and tool corrections absorb them)
        lengths = [
            (abs(float(getattr(model, col)[i])), f"{col}{i + 1}")
            for col in ("a", "d")
            for i in range(1, model.dof)
            if not (col == "d" and (model.joint_types[i] == "prismatic" or i == model.dof - 1))
        ]
        free = [(v, nm) for v, nm in lengths if nm not in held and nm not in fixed and v > 0]
        if free:
            v, nm = max(free)
            held.setdefault(
                nm, f"held (scale): no measurement has a length reference (fixed points, unknown planes, distances "
                f"of unknown scale), so the arm's size is unobservable; its longest length ({v:.4g} m) keeps the scale",
            )
    return {k: v for k, v in held.items() if k not in fixed}


def _registration(nominal: KinematicModel, blocks: list[Block], user_fixed: list[str]) -> Any:
    """The closed-form start (`kinchain.calibration.registration`) from the first type that
    gives one: poses or points (marker 1), else known planes; None when no type needs one
    (distances and fixed points do not see the measurement frame)."""
    from kinchain.calibration.registration import register as register_frames
    from kinchain.calibration.registration import register_planes

    for b in blocks:
        meas = b.tool_measurements(3)
        if meas is not None:
            # A frame the user holds (any of its components) keeps its nominal value.
            tool_comps = ("tool.x", "tool.y", "tool.z") if meas.r == 3 else tuple(f"tool.{c}" for c in FRAME_PARAMS)
            return register_frames(
                nominal,
                meas,
                base=not any(n.startswith("base.") for n in user_fixed),
                tool=not any(n in tool_comps for n in user_fixed),
            )
    for b in blocks:
        if isinstance(b, PlaneBlock) and not any(n.startswith("base.") for n in user_fixed):
            on = [i for i, pid in enumerate(b.rows.plane) if pid in b.rows.known]
            if len(on) >= 12:
                nc = [b.rows.known[b.rows.plane[i]] for i in on]
                n = np.array([x for x, _ in nc])
                if np.linalg.matrix_rank(n, tol=1e-6) == 3:
                    return register_planes(nominal, b.rows.q[on], n, np.array([c for _, c in nc]))
    return None


def calibrate(
    robot: Any,
    measurements: Any,
    *,
    level: str = "full",
    register: bool = True,
    fixed: Iterable[str] | str | None = None,
    prior: Any = None,
    method: str = "lm",
    loss: str = "linear",
    f_scale: float | None = None,
    max_iter: int = 100,
    tol: float = 1e-12,
    xtol: float = 1e-10,
    ftol: float = 1e-12,
    gtol: float = 1e-8,
    sigma_pos: float | None = None,
    sigma_rot: float | None = None,
    hayati: Any = "auto",
    hayati_threshold: float = DEFAULT_HAYATI_THRESHOLD,
    rank_tol: float = DEFAULT_RANK_TOL,
    position_only: bool = False,
    holdout: Any = None,
    checks: bool = True,
    select: float | None = None,
    callback: Callable[[IterationRecord], None] | None = None,
    compliance: Any = None,
    backlash: Any = None,
    payload: Any = None,
    gravity: Any = None,
    gravity_model: Any = None,
    sigma_from_fit: bool = False,
    predict: bool = True,
) -> CalibrationResult:
    """Calibrate the kinematic parameters of `robot` from measurements of any type.

    One pipeline for every measurement type: each type is a residual block
    (`kinchain.calibration.blocks`: full poses, positions, several marker points per pose,
    distances, points on planes, fixed points, in any mix), stacked into one problem. The fit
    runs in stages so that its result never depends on where the measurement frame is: a
    closed-form registration (`kinchain.calibration.registration`: the measurement frame
    ``T_m0`` and the tool point or frame, from poses, marker 1 or known planes), then
    Levenberg-Marquardt on base, tool and the types' own unknowns, then on those and the
    encoder offsets, then on every identifiable parameter, each stage starting where the
    previous one ended and stopping at `level`.

    Parameters
    ----------
    robot : KinematicModel, DHRobot, Chain, built-in name or description file
        The nominal model (modified DH; Hayati's β added on nearly parallel axes, see
        `kinchain.calibration.KinematicModel`).
    measurements : Measurements, Observations or list of blocks
        Joint values and what was measured (see `read_measurements`, `read_observations`).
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
        Robust loss on each unit's weighted residual norm (IRLS; a unit is a pose, a marker
        row, a distance pair, a contact); "cauchy" resists gross outliers.
    f_scale : float, optional
        Loss threshold in units of the robust residual scale; default ``√χ²_r(0.99)`` with r
        the unit's number of residuals.
    max_iter, tol, xtol, ftol, gtol
        Iteration limit per stage (a safety net: convergence is judged on the stationary
        point, see `_solve`); residual (m/rad), scaled-step, relative-cost and gradient
        tolerances.
    sigma_pos, sigma_rot : float, optional
        Standard deviations (m, rad) of poses where the file has no ``sigma_pos``/``sigma_rot``
        columns; default 1e-4 each. (Observation rows carry their own σ.)
    hayati, hayati_threshold
        Which rows get Hayati's β (see `KinematicModel.from_dh`).
    rank_tol : float
        Rank tolerance of the identifiability step.
    position_only : bool
        Use only the positions of full-pose data.
    holdout : same type as `measurements`, optional
        Held-out rows (in the same measurement frame) for the before/after validation errors.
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
    compliance, backlash : None, True or joints
        Joint terms beyond geometry (`kinchain.calibration.joints`): a compliance c_j (rad/Nm)
        with ``q_eff = q + c_j τ_j(q)``, and a backlash b_j (rad) with ``+ b_j tanh(τ_j/τ₀)``,
        τ the static gravity torques of the robot's inertials; True: every revolute joint whose
        torque varies over the poses; or joint names / 1-based numbers (one whose torque does
        not vary is held, with the reason). Estimated at the offsets and full levels.
    payload : None, float or (4,)
        A payload in the tool frame for the gravity torques: a mass (kg) at the tool origin
        or ``(mass, cx, cy, cz)`` (see `kinchain.Chain.gravity_torques`).
    gravity : (3,), optional
        Gravity in the robot's base frame (m/s²; default ``(0, 0, -9.81)``).
    gravity_model : Chain, optional
        The chain whose inertials give the torques (default: `robot` when it is a Chain with
        inertials, or the file or built-in robot `robot` names).
    sigma_from_fit : bool
        Where no noise is stated: scale the σ of the rows until the fit's own residual matches
        them (σ ← σ σ̂, repeated until σ̂ is within 2 % of 1, at most 8 fits): the level of
        noise and unmodelled error the model leaves, to which a prior's strength is relative
        (an empirical-Bayes choice of the noise). ``warnings`` says what was used.

    Returns
    -------
    CalibrationResult
        ``fit_before``/``holdout_before`` are the errors of the nominal model placed by the
        registration (of the nominal as given with ``register=False``).
    """
    from kinchain.calibration.priors import prior_sigmas
    from kinchain.calibration.sanity import check_measurements

    if method not in ("lm", "gn"):
        raise KinchainError(f"expected `method` to be 'lm' or 'gn', got {method!r}")
    if loss not in LOSSES:
        raise KinchainError(f"expected `loss` to be one of {LOSSES}, got {loss!r}")
    if not isinstance(measurements, (Measurements, Observations, list, tuple)):
        raise KinchainError(
            f"expected `measurements` to be Measurements or Observations, got {type(measurements).__name__}"
        )
    if isinstance(max_iter, bool) or int(max_iter) < 0:
        raise KinchainError(f"expected `max_iter` >= 0, got {max_iter}")
    if level not in LEVELS:
        raise KinchainError(f"expected `level` to be one of {', '.join(LEVELS)}, got {level!r}")
    for nm, v in (("sigma_pos", sigma_pos), ("sigma_rot", sigma_rot)):
        if v is not None and not v > 0:
            raise KinchainError(f"expected `{nm}` > 0, got {v}")
    for nm, v in (("tol", tol), ("xtol", xtol), ("ftol", ftol), ("gtol", gtol)):
        if not (isinstance(v, (int, float)) and v >= 0):
            raise KinchainError(f"expected `{nm}` >= 0, got {v!r}")
    if holdout is not None and type(holdout) is not type(measurements):
        raise KinchainError(
            f"expected `holdout` of the same type as the measurements ({type(measurements).__name__}), "
            f"got {type(holdout).__name__}"
        )
    nominal = as_model(robot, hayati=hayati, threshold=hayati_threshold)
    if position_only:
        if not isinstance(measurements, Measurements):
            raise KinchainError("`position_only` applies to pose tables; observation rows are points already")
        measurements = measurements.position_only()
        holdout = None if holdout is None else holdout.position_only()  # type: ignore[union-attr]
    terms = None
    if compliance not in (None, False) or backlash not in (None, False):
        from kinchain.calibration.joints import joint_terms

        terms = joint_terms(
            nominal, compliance=compliance, backlash=backlash, chain=_gravity_chain(robot, gravity_model),
            gravity=gravity, payload=payload,
        )
    blocks = blocks_of(measurements, sigma_pos, sigma_rot)
    for b in blocks:
        q = b.configurations()
        check_joint_count(b.source, q.shape[1], nominal)
    ho_blocks = None if holdout is None else blocks_of(holdout, sigma_pos, sigma_rot)
    for b in ho_blocks or []:
        check_joint_count(b.source, b.configurations().shape[1], nominal)
    if ho_blocks is not None and [b.kind for b in ho_blocks] != [b.kind for b in blocks]:
        raise KinchainError("expected `holdout` with the same measurement types as the fitting data")
    if terms is not None:
        terms, silent = _varying_terms(terms, blocks, auto=compliance is True or backlash is True)
    problem = Problem(nominal, blocks, terms)
    names = problem.names
    N = problem.N
    user_fixed = resolve_fixed(names, fixed)
    psig = None
    if prior is not None:
        psig = np.full(len(names), np.inf)
        psig[:N] = prior_sigmas(nominal, prior)
        if terms is not None:
            psig[problem.term_cols] = prior_sigmas(nominal, prior, names=list(terms.names))
    by_model = held_by_types(nominal, blocks, user_fixed)
    if terms is not None:
        by_model.update({nm: why for nm, why in silent.items() if nm not in user_fixed})
    if checks:
        # The unit and data checks on what measures the tool's position: the poses, or
        # marker 1 (a file in millimetres must not "converge" at kilometres).
        for b in blocks:
            meas = b.tool_measurements(2)
            if meas is not None:
                n_gen = generic_count(nominal, meas.r, user_fixed + level_fixed(nominal, level))
                # the equation count of a pose table here, of observations over all their types
                check_measurements(nominal, meas, n_params=n_gen if isinstance(b, PoseBlock) else 0, level=level)
                break
        if isinstance(measurements, Observations):
            n_par = generic_count(nominal, 3, user_fixed + level_fixed(nominal, level)) + len(names) - N
            eq = measurements.n_equations
            if eq <= n_par:
                raise KinchainError(
                    f"{measurements.source}: {measurements.n_rows} rows give {eq} equations for about {n_par} "
                    f"parameters of the {level} level (the model's and the measurement types' own): measure more "
                    "rows, or choose a lower --level"
                )
    reg = _registration(nominal, blocks, user_fixed) if register else None
    start = nominal if reg is None else reg.model
    states = problem.initial_states(start)
    states0 = states
    nom_vec = nominal.param_vector()
    common: dict[str, Any] = dict(
        method=method, loss=loss, f_scale=f_scale, max_iter=max_iter, tol=tol, xtol=xtol,
        ftol=ftol, gtol=gtol, rank_tol=rank_tol, callback=callback, by_model=by_model,
    )
    stages: list[dict[str, Any]] = []
    history: list[IterationRecord] = []

    def record(sol: _Solution, new_stage: str | None) -> None:
        offset = history[-1].iteration if history else 0
        history.extend(
            IterationRecord(h.iteration + offset, h.cost, h.pos_rms, h.rot_rms, h.step, h.damping, h.accepted)
            for h in (sol.history if not history else sol.history[1:])
        )
        stack = sol.plain if sol.plain is not None else problem.evaluate(sol.model, sol.states, jacobian=False)
        st = problem.stats(stack)
        row = {
            "iterations": sol.iterations, "converged": sol.converged, "reason": sol.reason,
            "n_estimated": len(sol.free), "fit_pos_rms": st.pos_rms, "fit_rot_rms": st.rot_rms,
        }
        if new_stage is not None:
            stages.append({"level": new_stage, **row})
        else:
            stages[-1].update(row, iterations=stages[-1]["iterations"] + sol.iterations)

    sol: _Solution | None = None
    held: list[str] = []
    m_cur = start
    for stage in LEVELS[: LEVELS.index(level) + 1]:
        held = sorted(
            set(user_fixed) | set(level_fixed(nominal, stage)) | (set(terms.names) if terms and stage == "registration"
                                                                  else set()),
            key=names.index,
        )
        problem.freeze(None)  # each stage starts from its own geometry
        sol = _solve(
            problem, m_cur, states, fixed=held, prior=psig if stage != "registration" else None,
            prior_center=nom_vec, start=None if sol is None else sol.stack, **common,
        )
        record(sol, stage)
        m_cur, states = sol.model, sol.states
    assert sol is not None
    noise_note = None
    if sigma_from_fit:
        # The noise where the fit's own residual matches it: scale every σ by σ̂ and solve the
        # last stage again from where it ended, until σ̂ is within 2 % of 1 (each re-solve
        # takes a few iterations; the stages before only bring the fit there).
        for _ in range(8):
            if sol.sigma_hat is None or not np.isfinite(sol.sigma_hat):
                break
            if abs(sol.sigma_hat - 1.0) < 0.02:
                break
            # (noise-free data: σ̂ stays far below 1 until σ reaches the rounding level; the
            # prior then weighs nothing, as it should)
            problem.noise_scale *= max(sol.sigma_hat, 1e-6)
            sol = _solve(problem, sol.model, sol.states, fixed=held, prior=psig, prior_center=nom_vec, **common)
            record(sol, None)
        noise_note = _noise_note(problem)

    def again(sol: _Solution, reset: list[str], held: list[str]) -> _Solution:
        """Reset `reset` to nominal and solve the last stage again from there, holding `held`."""
        vec = sol.model.param_vector()
        delta = np.zeros(N)
        for nm in reset:
            j = names.index(nm)
            delta[j] = nom_vec[j] - vec[j]
        problem.freeze(None)
        out = _solve(
            problem, sol.model.updated(delta), sol.states, fixed=held, prior=psig, prior_center=nom_vec, **common
        )
        record(out, None)
        return out

    def status_of(s: _Solution) -> dict[str, str]:
        idf = s.refined or s.ident
        est = {names[j] for j in s.free}
        return {
            nm: "fixed by user" if nm in idf.fixed_by_user else
            by_model[nm].split(":")[0] if nm in by_model and nm not in est else
            "estimated" if nm in est else "not identifiable"
            for nm in names
        }

    # A parameter the last stage cannot identify stays at its nominal value, as the report says,
    # although an earlier, smaller stage may have moved it: reset those and solve the stage again.
    vec = sol.model.param_vector()
    st_now = status_of(sol)
    moved = [
        nm for j, nm in enumerate(names[:N]) if j >= 12 and st_now[nm] == "not identifiable" and vec[j] != nom_vec[j]
    ]
    if moved and len(stages) > 1:
        sol = again(sol, moved, held)
    # Parameter selection for prediction: backward elimination of the joint parameters whose
    # estimate the data do not resolve (|change| / standard error below `select`), a few at a
    # time, each round re-estimating the rest.
    selection: dict[str, str] = {}
    if select is not None and level != "registration":
        if not (isinstance(select, (int, float)) and select > 0):
            raise KinchainError(f"expected `select` (a t threshold) > 0, got {select}")
        for _ in range(N):
            vec = sol.model.param_vector()
            se_of = {names[j]: float(sol.stderr[k]) for k, j in enumerate(sol.free)}
            weak: list[tuple[float, str, float, float]] = []
            for j in sol.free:
                if j < 12 or j >= N:
                    continue
                nm = names[j]
                change, se_j = vec[j] - nom_vec[j], se_of[nm]
                t = abs(change) / se_j if se_j and np.isfinite(se_j) else math.inf
                if t < select:
                    weak.append((t, nm, change, se_j or 0.0))
            if not weak:
                break
            weak.sort()
            drop = weak[: max(1, len(weak) // 3)]
            eff = _effects(sol.model, problem.configurations(), [nm for _, nm, _, _ in drop],
                           {nm: ch for _, nm, ch, _ in drop})
            for t, nm, ch, se_j in drop:
                unit, f = ("mrad", 1e3) if _is_angle(nm) else ("mm", 1e3)
                selection[nm] = (
                    f"change {ch * f:+.3g} ± {se_j * f:.3g} {unit} (t = {t:.2f} < {select:g}): its effect over "
                    f"these poses is {eff[nm] * 1e3:.3g} mm RMS, below what the data resolve; held at nominal"
                )
            held = sorted(set(held) | {nm for _, nm, _, _ in drop}, key=names.index)
            sol = again(sol, [nm for _, nm, _, _ in drop], held)
    problem.freeze(None)
    model = sol.model
    if terms is not None:
        model = _with_deflection(model, nominal, terms.with_values(sol.states[-1]))
    for b, st in zip(blocks, sol.states, strict=False):
        if isinstance(b, PointBlock) and b.rows.k > 1:
            # the marker body's other points, so that the table scores every marker of a session
            model = model.replace(markers=np.array([st[k] for k in sorted(st)]))
    # The parameter table against the nominal as given (the stages each start elsewhere).
    status = status_of(sol)
    lvl_held = set(level_fixed(nominal, level)) - set(user_fixed)
    for nm in lvl_held:
        status[nm] = f"held ({level} level)"
    for nm in selection:
        status[nm] = "held (selection)"
    se: dict[str, float | None] = {names[j]: float(sol.stderr[k]) for k, j in enumerate(sol.free)}
    extra0 = np.concatenate([b.extra_values(s) for b, s in zip(blocks, states0, strict=False)] + [np.zeros(0)])
    extra1 = np.concatenate([b.extra_values(s) for b, s in zip(blocks, sol.states, strict=False)] + [np.zeros(0)])
    if terms is not None:
        extra0 = np.concatenate([extra0, states0[-1]])
        extra1 = np.concatenate([extra1, sol.states[-1]])
    params = _parameter_table(nominal, model, names, se, status, extra0, extra1)
    offsets = {}
    for i, jn in enumerate(nominal.joint_names):
        key = "theta" if nominal.joint_types[i] == "revolute" else "d"
        offsets[jn] = float(getattr(model, key)[i] - getattr(nominal, key)[i])
    before = reg.model if reg is not None else nominal
    stack_before = problem.evaluate(before, states0, jacobian=False)
    stack_after = problem.evaluate(model, sol.states, jacobian=False)
    errs_b, errs_a = problem.errors_by_kind(stack_before), problem.errors_by_kind(stack_after)
    errors: dict[str, dict[str, float]] = {k: {"before": errs_b[k], "after": errs_a[k]} for k in errs_a}
    lines = problem.lines()
    out_mask = sol.outlier_mask
    fit_inl = None
    if out_mask.any() and (~out_mask).any():
        keep_units = np.flatnonzero(~out_mask)
        fit_inl = problem.stats(_unit_subset(problem, keep_units, model, sol.states))
    ho_b = ho_a = ho_inl = None
    ho_outliers: list[int] = []
    if ho_blocks is not None:
        hp = Problem(nominal, ho_blocks, terms)
        sb = hp.evaluate(before, states0, jacobian=False)
        sa = hp.evaluate(model, sol.states, jacobian=False)
        ho_b, ho_a = hp.stats(sb), hp.stats(sa)
        for k, v in hp.errors_by_kind(sa).items():
            errors[k].update(holdout_before=hp.errors_by_kind(sb)[k], holdout_after=v)
        dims = np.maximum(sa.dims, 1)
        ho_mask = sa.unit_norms() > np.sqrt(_chi2_ppf(1.0 - 1e-5, dims)) * sol.threshold
        ho_outliers = [int(x) for x in hp.lines()[ho_mask]]
        if ho_mask.any() and (~ho_mask).any():
            ho_inl = hp.stats(_unit_subset(hp, np.flatnonzero(~ho_mask), model, sol.states))
    idf = sol.ident
    warnings = list((sol.refined or idf).warnings)
    fit_after = problem.stats(stack_after)
    if sol.sigma_hat is not None and sol.sigma_hat > 3.0:
        warnings.append(_sigma_warning(problem, stack_after, fit_after, sol.sigma_hat))
    if sol.sigma_hat is None:
        warnings.append(
            f"{problem.n_units} poses give no more equations than parameters: σ̂ and standard errors "
            "are unavailable; measure more poses"
        )
    if noise_note is not None:
        warnings.append(noise_note)
    result = CalibrationResult(
        model=model,
        nominal=nominal,
        identifiability=idf,
        identifiability_refined=sol.refined,
        converged=all(st["converged"] for st in stages),
        reason=sol.reason if sol.converged else f"{stages[-1]['level']} stage: {sol.reason}",
        iterations=sum(st["iterations"] for st in stages),
        history=history,
        parameters=params,
        encoder_offsets=offsets,
        sigma_hat=sol.sigma_hat,
        outliers=[int(x) for x in lines[out_mask]],
        fit_before=problem.stats(stack_before),
        fit_after=fit_after,
        holdout_before=ho_b,
        holdout_after=ho_a,
        fit_after_inliers=fit_inl,
        holdout_outliers=ho_outliers,
        holdout_after_inliers=ho_inl,
        loss=loss,
        method=method,
        covariance=sol.cov,
        level=level,
        registration=reg,
        registered=before,
        stages=stages,
        warnings=warnings,
        selection=selection,
        prior=None if psig is None else {n: float(v) for n, v in zip(names, psig, strict=False) if np.isfinite(v)},
        kinds=problem.kinds,
        extras={k: v for b, s in zip(blocks, sol.states, strict=False) for k, v in b.describe(s).items()},
        joint_terms=None if terms is None else terms.with_values(sol.states[-1]),
        deflections=None if terms is None else _deflection_summary(problem, model, sol.states),
        errors=errors,
        states=sol.states,
        n_units=problem.n_units,
        loo_pos_rms=sol.loo(),
        noise_scale=problem.noise_scale,
    )
    if not predict:
        return result
    from kinchain.calibration.prediction import predicted_summary

    return replace(result, predicted=predicted_summary(result, problem.configurations()))


def _noise_note(problem: Problem) -> str:
    """What `sigma_from_fit` chose, for the warnings."""
    f = problem.noise_scale
    parts = []
    for b in problem.blocks:
        if isinstance(b, PoseBlock):
            parts.append(f"σ_pos = {float(np.median(b.sp)) * f * 1e3:.4g} mm")
            if b.r == 6:
                parts.append(f"σ_rot = {float(np.median(b.sr)) * f:.4g} rad")
        else:
            sig = b.rows.sigma  # type: ignore[attr-defined]
            parts.append(f"σ = {float(np.median(sig)) * f * 1e3:.4g} mm ({b.kind})")
    return (f"no measurement noise stated: {', '.join(parts)}, where the fit's own residual matches it (σ̂ = 1); "
            "the prior's strength is relative to it")


def _sigma_warning(problem: Problem, stack: _Stack, stats: ErrorStats, sigma_hat: float) -> str:
    """The σ̂ warning, naming the component whose residual is out of line with its stated σ."""
    ev_pose = [(b, ev) for b, ev in zip(problem.blocks, stack.evals, strict=True) if isinstance(b, PoseBlock)]
    parts = []
    for b, ev in ev_pose:
        e = ev.e.reshape(-1, b.r)
        if b.r == 6:
            ratio_r = float(np.sqrt(np.mean((e[:, :3] / b.sr[:, None]) ** 2)))
            ratio_p = float(np.sqrt(np.mean((e[:, 3:] / b.sp[:, None]) ** 2)))
            if ratio_r > ratio_p:
                return (
                    f"the rotation residual (RMS {stats.rot_rms or 0.0:.3g} rad) is {ratio_r:.3g} times the "
                    f"stated rotation noise (σ_rot = {float(np.median(b.sr)):.3g} rad; position: {ratio_p:.3g} "
                    "times σ_pos): is σ_rot stated too low (--sigma-rot), or the orientations in another "
                    "convention or frame?"
                )
            parts.append(f"σ_pos = {float(np.median(b.sp)) * 1e3:.4g} mm")
        else:
            parts.append(f"σ_pos = {float(np.median(b.sp)) * 1e3:.4g} mm")
    stated = f" ({', '.join(parts)})" if parts else ""
    return (
        f"the residual (position RMS {stats.pos_rms * 1e3:.4g} mm) is {sigma_hat:.3g} times the stated "
        f"measurement noise{stated}: wrong units or frame, outliers, unmodelled effects, or a noise level "
        "stated too low?"
    )


def _unit_subset(problem: Problem, units: Any, model: KinematicModel, states: list[Any]) -> _Stack:
    """The stack of the units `units` (global unit indices) only, for statistics."""
    subs, sub_states = [], []
    start = 0
    for b, st in zip(problem.blocks, states, strict=False):
        mine = units[(units >= start) & (units < start + b.n_units)] - start
        if mine.size:
            subs.append(b.subset(mine))
            sub_states.append(st)
        start += b.n_units
    if problem.terms is not None:
        sub_states.append(states[-1])
    return Problem(problem.nominal, subs, problem.terms).evaluate(model, sub_states, jacobian=False)


def _is_angle(name: str) -> bool:
    return name.split(".")[-1] in ("rx", "ry", "rz") or name.startswith(("alpha", "beta", "theta", "backlash"))


def _unit_of(name: str) -> str:
    if name.startswith("compliance"):
        return "rad/Nm"
    return "rad" if _is_angle(name) else "1" if name == "distance.scale" else "m"


def _effects(model: KinematicModel, q: FloatArray, names: list[str], change: dict[str, float]) -> dict[str, float]:
    """RMS over the configurations q of the tool-point displacement (m) that each parameter's
    change makes."""
    from kinchain.calibration.regressor import calibration_matrix

    Phi, _ = calibration_matrix(model, q, r=3)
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
    extra_start: FloatArray | None = None,
    extra_end: FloatArray | None = None,
) -> list[dict[str, Any]]:
    """One row per parameter: nominal, estimate, change (against `nominal`), stderr, status.

    The measurement types' own unknowns (after the model's) take their closed-form start as
    "nominal" (`extra_start`, `extra_end`: their values; NaN for a tangent-plane step)."""
    N = len(nominal.param_names())
    xi = {
        "base": _log(_inv(nominal.base) @ model.base),
        "tool": _log(_inv(nominal.tool) @ model.tool),
    }
    vals_nom = nominal.param_vector()
    vals_new = model.param_vector()
    rows = []
    for j, nm in enumerate(names):
        if j >= N:
            assert extra_start is not None and extra_end is not None
            a, b = float(extra_start[j - N]), float(extra_end[j - N])
            nomv, change = (a, b - a) if np.isfinite(a) and np.isfinite(b) else (math.nan, math.nan)
        elif nm.startswith(("base.", "tool.")):
            frame, comp = nm.split(".")
            k = ("rx", "ry", "rz", "x", "y", "z").index(comp)
            nomv, change = 0.0, float(xi[frame][k])
        else:
            nomv, change = float(vals_nom[j]), float(vals_new[j] - vals_nom[j])
        se = stderr.get(nm)
        rows.append(
            {
                "name": nm,
                "nominal": None if math.isnan(nomv) else nomv,
                "estimate": None if math.isnan(nomv) else nomv + change,
                "change": None if math.isnan(change) else change,
                "stderr": None if se is None or not np.isfinite(se) else float(se),
                "status": status.get(nm, "not identifiable"),
                "unit": _unit_of(nm),
            }
        )
    return rows


def _gravity_chain(robot: Any, given: Any) -> Any:
    """The chain whose inertials give the gravity torques: `given`, `robot` itself when it is a
    Chain, or the file or built-in robot that `robot` names (None when it has no inertials)."""
    from kinchain.kinematics.chain import Chain

    if given is not None:
        return given
    if isinstance(robot, Chain):
        return robot
    if isinstance(robot, str):
        from kinchain.loader import load

        got = load(robot)
        return got if isinstance(got, Chain) else None
    return None


def _deflection_summary(problem: Problem, model: KinematicModel, states: list[Any]) -> dict[str, dict[str, float]]:
    """Per joint term: the largest joint deflection over the fitting configurations (rad) and
    the tool displacement it makes there (m)."""
    from kinchain.calibration.regressor import calibration_matrix

    assert problem.terms is not None
    q = problem.configurations()
    feats = np.concatenate(problem.features(model))
    p = np.asarray(states[-1], dtype=float)
    Phi, _ = calibration_matrix(model, q, r=3)
    out = {}
    for k, nm in enumerate(problem.terms.names):
        d = feats[:, k] * p[k]
        col = Phi[:, :, problem.offset_col[k]]
        tool = np.linalg.norm(col * d[:, None], axis=1)
        out[nm] = {"max_deflection": float(np.max(np.abs(d))), "max_tool_displacement": float(np.max(tool))}
    return out





def _with_deflection(model: KinematicModel, nominal: KinematicModel, terms: Any) -> KinematicModel:
    """The calibrated model carrying its joint terms as data (`HayatiRobot.inertials`,
    ``compliance``, ``backlash``, ``gravity``): what a calibrated description writes and
    `evaluate` and `compensate` use. The masses are the robot's, their centres expressed in the
    frames {i} of the nominal table (the bodies the joints move); gravity is turned into the
    model's base frame (the measurement frame after a registration)."""
    from kinchain.calibration.joints import dh_inertials

    rows = dh_inertials(terms.chain, nominal)
    c = np.zeros(model.dof)
    b = np.zeros(model.dof)
    for k, (j, kind) in enumerate(zip(terms.joints, terms.kinds, strict=True)):
        (c if kind == "compliance" else b)[j] += terms.values[k]
    R_ms = model.base[:3, :3] @ nominal.base[:3, :3].T
    return model.replace(
        inertials=rows,
        compliance=c if "compliance" in terms.kinds else None,
        backlash=b if "backlash" in terms.kinds else None,
        gravity=R_ms @ np.asarray(terms.gravity, dtype=float),
        torque_smoothing=terms.smoothing,
    )


def _varying_terms(terms: Any, blocks: list[Block], auto: bool) -> tuple[Any, dict[str, str]]:
    """The joint terms whose torque varies over the configurations (the robot's own torques):
    a joint about which gravity exerts no torque that changes from pose to pose (a vertical
    first axis) cannot be told from its encoder offset. With `auto` (joints chosen by True)
    those terms are left out; named ones are held with the reason."""
    from kinchain.calibration.joints import JointTerms

    q = np.concatenate([b.configurations() for b in blocks])
    tau = terms.torques(q)
    spread = np.ptp(tau, axis=0)
    quiet = spread[terms.joints] <= 1e-6 * max(float(spread.max()), 1e-300)
    if not quiet.any():
        return terms, {}
    if auto:
        keep = ~quiet
        return JointTerms(tuple(np.array(terms.names)[keep]), terms.joints[keep], tuple(np.array(terms.kinds)[keep]),
                          terms.chain, terms.gravity, terms.payload, terms.smoothing), {}
    return terms, {
        nm: f"held (torque): the gravity torque on joint {j + 1} does not vary over these poses (a vertical axis?)"
        for nm, j, qt in zip(terms.names, terms.joints, quiet, strict=True) if qt
    }
