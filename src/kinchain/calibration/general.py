"""Calibration from `Observations` (several tool points per pose, distances, planes, fixed
points, in any mix): one residual, one analytic calibration matrix, one identifiability
analysis and one Levenberg-Marquardt solver for all of them (see
`kinchain.calibration.observations` for each residual).

The parameters are the model's (``KinematicModel.param_names``) followed by those the
observations bring: ``marker2.x …`` (marker offsets in the tool frame), ``distance.scale``,
``plane<ID>.a/.b/.c``, ``point<G>.x/.y/.z``. Each row of the stacked matrix is
``A = −∂e/∂ζ`` (checked against finite differences in the tests): the model columns are the
screw motion of each parameter evaluated at the tool point concerned (the construction of
`kinchain.calibration.regressor`), the extra columns are direct. Columns are scaled to unit
norm and chosen greedily in priority order (base, tool, rows, then the extras), as in
`kinchain.calibration.identifiability`, so the same counts and explanations come out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.identifiability import (
    DEFAULT_RANK_TOL,
    Identifiability,
    analyse_columns,
    observability_indices,
    resolve_fixed,
)
from kinchain.calibration.model import KinematicModel, as_model, check_joint_count
from kinchain.calibration.observations import Observations
from kinchain.calibration.regressor import _columns

__all__ = [
    "GeneralResult",
    "calibrate_observations",
    "observation_matrix",
    "plan_observations",
    "select_observations",
]


def tool_points(model: KinematicModel, q: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Points ``T_sb(q) [u; 1]`` (m, 3), their calibration matrix ``∂p/∂ζ`` (m, 3, N) and the
    tool rotations (m, 3, 3); u is (m, 3) or (3,) in the tool frame."""
    U, C, rot, Tb = _columns(model, q)
    R, pb = Tb[:, :3, :3], Tb[:, :3, 3]
    u = np.broadcast_to(np.asarray(u, dtype=float), (q.shape[0], 3))
    p = np.einsum("mij,mj->mi", R, u) + pb
    vel = np.where(rot[None, :, None], np.cross(U, p[:, None, :] - C), U)
    return p, np.swapaxes(vel, 1, 2), R


@dataclass
class _State:
    """The model and the values of the extra parameters."""

    model: KinematicModel
    markers: dict[int, FloatArray] = field(default_factory=dict)  # k (2..K) -> u_k
    scale: float = 1.0
    planes: dict[str, tuple[FloatArray, float]] = field(default_factory=dict)  # unknown ones
    points: dict[str, FloatArray] = field(default_factory=dict)

    def copy(self) -> _State:
        return _State(
            self.model,
            {k: v.copy() for k, v in self.markers.items()},
            self.scale,
            {k: (n.copy(), c) for k, (n, c) in self.planes.items()},
            {k: v.copy() for k, v in self.points.items()},
        )


def _tangent(n: FloatArray) -> tuple[FloatArray, FloatArray]:
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def extra_names(obs: Observations) -> list[str]:
    """Names of the parameters that `obs` brings besides the model's."""
    names: list[str] = []
    if obs.points is not None:
        for k in range(2, obs.points.k + 1):
            names += [f"marker{k}.{c}" for c in "xyz"]
    if obs.distances is not None and obs.distances.unknown_scale:
        names.append("distance.scale")
    if obs.planes is not None:
        for pid in obs.planes.ids:
            if pid not in obs.planes.known:
                names += [f"plane{pid}.{c}" for c in "abc"]
    if obs.fixed is not None:
        for g in obs.fixed.ids:
            names += [f"point{g}.{c}" for c in "xyz"]
    return names


def observation_matrix(state: _State, obs: Observations) -> tuple[FloatArray, FloatArray, FloatArray, list[str]]:
    """Residuals e (M,), ``A = −∂e/∂ζ`` (M, N + E), weights 1/σ (M,) and the type of each row."""
    model = state.model
    N = len(model.param_names())
    ex = extra_names(obs)
    col = {nm: N + j for j, nm in enumerate(ex)}
    E_rows: list[FloatArray] = []
    A_rows: list[FloatArray] = []
    W_rows: list[FloatArray] = []
    kinds: list[str] = []

    def add(e: FloatArray, A: FloatArray, w: FloatArray, kind: str) -> None:
        """Rows of one observation type: residuals, their −∂e/∂ζ rows and weights."""
        E_rows.append(e.reshape(-1))
        A_rows.append(A.reshape(-1, N + len(ex)))
        W_rows.append(w)
        kinds.extend([kind] * e.size)

    if obs.points is not None:
        pr = obs.points
        for k in range(pr.k):
            rows = np.flatnonzero(pr.seen[:, k])
            if rows.size == 0:
                continue
            u = np.zeros(3) if k == 0 else state.markers[k + 1]
            p, Phi, R = tool_points(model, pr.q[rows], u)
            e = pr.points[rows, k] - p  # (m, 3)
            A = np.zeros((rows.size, 3, N + len(ex)))
            A[:, :, :N] = Phi
            if k > 0:
                j = col[f"marker{k + 1}.x"]
                A[:, :, j : j + 3] = R
            add(e, A, np.repeat(1.0 / pr.sigma[rows, k], 3), "point")
    if obs.distances is not None:
        dr = obs.distances
        pa, Pa, _ = tool_points(model, dr.q_a, np.zeros(3))
        pb, Pb, _ = tool_points(model, dr.q_b, np.zeros(3))
        delta = pa - pb
        L = np.linalg.norm(delta, axis=1)
        n = delta / np.where(L > 0, L, 1.0)[:, None]
        e = state.scale * dr.distance - L
        A = np.zeros((len(L), N + len(ex)))
        A[:, :N] = np.einsum("mi,min->mn", n, Pa - Pb)
        if dr.unknown_scale:
            A[:, col["distance.scale"]] = -dr.distance
        add(e, A, 1.0 / dr.sigma, "distance")
    if obs.planes is not None:
        pl = obs.planes
        p, Phi, _ = tool_points(model, pl.q, np.zeros(3))
        e = np.empty(len(p))
        A = np.zeros((len(p), N + len(ex)))
        for i, pid in enumerate(pl.plane):
            nrm, c = pl.known[pid] if pid in pl.known else state.planes[pid]
            e[i] = c - nrm @ p[i]
            A[i, :N] = nrm @ Phi[i]
            if pid not in pl.known:
                t1, t2 = _tangent(nrm)
                j = col[f"plane{pid}.a"]
                A[i, j : j + 3] = [t1 @ p[i], t2 @ p[i], -1.0]
        add(e, A, 1.0 / pl.sigma, "plane")
    if obs.fixed is not None:
        fx = obs.fixed
        p, Phi, _ = tool_points(model, fx.q, np.zeros(3))
        e = np.stack([state.points[g] for g in fx.group]) - p
        A = np.zeros((len(p), 3, N + len(ex)))
        A[:, :, :N] = Phi
        for i, g in enumerate(fx.group):
            j = col[f"point{g}.x"]
            A[i, :, j : j + 3] = -np.eye(3)
        add(e, A, np.repeat(1.0 / fx.sigma, 3), "fixed")
    return np.concatenate(E_rows), np.concatenate(A_rows), np.concatenate(W_rows), kinds


def _updated(state: _State, delta: FloatArray, obs: Observations) -> _State:
    N = len(state.model.param_names())
    new = state.copy()
    new.model = state.model.updated(delta[:N])
    ex = extra_names(obs)
    d = dict(zip(ex, delta[N:], strict=True))
    for k in new.markers:
        new.markers[k] = new.markers[k] + np.array([d[f"marker{k}.{c}"] for c in "xyz"])
    if "distance.scale" in d:
        new.scale = state.scale + d["distance.scale"]
    for pid, (nrm, c) in state.planes.items():
        t1, t2 = _tangent(nrm)
        n2 = nrm + d[f"plane{pid}.a"] * t1 + d[f"plane{pid}.b"] * t2
        new.planes[pid] = (n2 / np.linalg.norm(n2), c + d[f"plane{pid}.c"])
    for g in new.points:
        new.points[g] = new.points[g] + np.array([d[f"point{g}.{c}"] for c in "xyz"])
    return new


def _initial_state(model: KinematicModel, obs: Observations, register: bool) -> tuple[_State, Any]:
    """The registered model (from marker 1, when there are points) and first extras."""
    from kinchain.calibration.measurements import Measurements
    from kinchain.calibration.registration import register as reg_frames

    reg = None
    if register and obs.points is not None:
        rows = np.flatnonzero(obs.points.seen[:, 0])
        if rows.size >= 3:
            reg = reg_frames(model, Measurements(q=obs.points.q[rows], position=obs.points.points[rows, 0]))
            model = reg.model
    st = _State(model)
    if obs.points is not None:
        pr = obs.points
        for k in range(1, pr.k):
            rows = np.flatnonzero(pr.seen[:, k])
            if rows.size == 0:
                raise KinchainError(f"marker {k + 1} is not seen in any row")
            T = model.fk(pr.q[rows])
            # u_k = Rᵀ (P − p): exact least squares for the marker's point in the tool frame.
            st.markers[k + 1] = np.mean(np.einsum("mji,mj->mi", T[:, :3, :3], pr.points[rows, k] - T[:, :3, 3]), axis=0)
    if obs.planes is not None:
        pl = obs.planes
        for pid in pl.ids:
            if pid in pl.known:
                continue
            on = [i for i, x in enumerate(pl.plane) if x == pid]
            if len(on) < 3:
                raise KinchainError(f"plane {pid!r}: an unknown plane needs at least 3 contacts, got {len(on)}")
            p = model.fk(pl.q[on])[:, :3, 3]
            cen = p.mean(axis=0)
            nrm = np.linalg.svd(p - cen)[2][-1]
            nrm = nrm if nrm[np.argmax(np.abs(nrm))] > 0 else -nrm
            st.planes[pid] = (nrm, float(nrm @ cen))
    if obs.fixed is not None:
        fx = obs.fixed
        for g in fx.ids:
            grp = [i for i, x in enumerate(fx.group) if x == g]
            st.points[g] = model.fk(fx.q[grp])[:, :3, 3].mean(axis=0)
    return st, reg


@dataclass(frozen=True, eq=False)
class GeneralResult:
    """The outcome of `calibrate_observations`.

    Attributes
    ----------
    model : KinematicModel
        The calibrated model (its tool is marker 1, or the touching / socket point).
    nominal : KinematicModel
    identifiability : Identifiability
        Over every parameter (the model's and the extras), at the last stage's start.
    parameters : list of dict
        name, estimate, change (against the start of the fit), stderr, status.
    extras : dict
        Estimated marker offsets (tool frame), distance scale, planes (n, c), fixed points.
    errors : dict
        Per type: RMS of the residuals (m) before (registered nominal) and after.
    converged, reason, iterations, level, registration, sigma_hat
    """

    model: KinematicModel
    nominal: KinematicModel
    identifiability: Identifiability
    parameters: list[dict[str, Any]]
    extras: dict[str, Any]
    errors: dict[str, dict[str, float]]
    converged: bool
    reason: str
    iterations: int
    level: str
    registration: Any
    sigma_hat: float | None

    def __repr__(self) -> str:
        errs = ", ".join(f"{k} RMS {v['before'] * 1e3:.4g} → {v['after'] * 1e3:.4g} mm" for k, v in self.errors.items())
        return (
            f"<GeneralResult of {self.nominal.name!r}: level {self.level}, "
            f"{'converged' if self.converged else 'NOT converged'}, "
            f"{self.identifiability.n_identifiable} identifiable; {errs}>"
        )

    def summary(self) -> str:
        L = [repr(self)]
        idf = self.identifiability
        L.append(f"  {idf.n_identifiable} of {len(idf.names)} parameters identifiable (rank {idf.rank})")
        for k, why in idf.unidentifiable.items():
            L.append(f"    {k}: {why}")
        for k, v in self.extras.items():
            L.append(f"  {k}: {v}")
        return "\n".join(L) + "\n"


def _rms_by_kind(e: FloatArray, kinds: list[str]) -> dict[str, float]:
    out = {}
    k_arr = np.array(kinds)
    for kind in dict.fromkeys(kinds):
        x = e[k_arr == kind]
        per = 3 if kind in ("point", "fixed") else 1
        out[kind] = float(np.sqrt(np.mean(np.sum(x.reshape(-1, per) ** 2, axis=1))))
    return out


def calibrate_observations(
    robot: Any,
    obs: Observations,
    *,
    level: str = "full",
    register: bool = True,
    fixed: Any = None,
    prior: Any = None,
    max_iter: int = 100,
    rank_tol: float = DEFAULT_RANK_TOL,
    xtol: float = 1e-12,
    ftol: float = 1e-14,
) -> GeneralResult:
    """Calibrate `robot` from any mix of observations (see the module docstring).

    Stages as in `kinchain.calibration.calibrate`: registration (from marker 1 when there are
    point rows, in closed form), then base, tool and the extras, then the encoder offsets,
    then every identifiable parameter, up to `level`. `prior` as in `calibrate` (a MAP
    estimate of the joint parameters; the observations' own parameters take none).
    """
    from kinchain.calibration.solver import LEVELS, level_fixed

    if not isinstance(obs, Observations):
        raise KinchainError(f"expected `obs` to be Observations, got {type(obs).__name__}")
    if level not in LEVELS:
        raise KinchainError(f"expected `level` to be one of {', '.join(LEVELS)}, got {level!r}")
    nominal = as_model(robot)
    check_joint_count(obs.source, obs.dof, nominal)
    names = nominal.param_names() + extra_names(obs)
    N = len(nominal.param_names())
    user_fixed = resolve_fixed(names, fixed)
    psig = None
    if prior is not None:
        from kinchain.calibration.priors import prior_sigmas

        psig = prior_sigmas(nominal, prior)
    center = nominal.param_vector()
    state, reg = _initial_state(nominal, obs, register)
    e0, _, _w0, kinds = observation_matrix(state, obs)
    before = _rms_by_kind(e0, kinds)
    held_model = [f"d{i}" for i in nominal.hayati_d_rows]
    if obs.points is not None and obs.points.k > 1:
        held_model += ["tool.rx", "tool.ry", "tool.rz"]  # absorbed by the marker offsets
    if obs.points is None and obs.fixed is None and obs.planes is None:
        held_model += [f"base.{c}" for c in ("rx", "ry", "rz", "x", "y", "z")]  # distances do not see it
    it_total = 0
    converged, reason = True, "no iterations"
    ident: Identifiability | None = None
    cov = None
    free: list[int] = []
    for stage in LEVELS[: LEVELS.index(level) + 1]:
        held = set(user_fixed) | set(level_fixed(nominal, stage)) | set(held_model)
        stage_prior = psig if stage != "registration" else None
        state, ident, free, cov, converged, reason, its = _lm(
            state, obs, names, N, held, user_fixed, rank_tol, max_iter, xtol, ftol, stage_prior, center
        )
        it_total += its
        # Identifiability at the solution: constraints such as fixed points and distances hide
        # redundancies (a rigid motion of the base and the sockets, the ballbar's scale against
        # the arm's size) that exist exactly only where the constraints are met; away from it
        # they look identifiable. Hold what the solution cannot identify and solve again.
        if its:
            _, A1, w1, _ = observation_matrix(state, obs)
            again, kept, _ = _identify(A1 * w1[:, None], names, held, user_fixed, rank_tol, obs.n_rows, state.model)
            if len(kept) < len(free):
                state, ident, free, cov, converged, reason, its = _lm(
                    state, obs, names, N, held | (set(names[j] for j in free) - set(names[j] for j in kept)),
                    user_fixed, rank_tol, max_iter, xtol, ftol, stage_prior, center,
                )
                ident = again if len(ident.identifiable) >= len(again.identifiable) else ident
                it_total += its
    assert ident is not None
    e, _A, w, kinds = observation_matrix(state, obs)
    after = _rms_by_kind(e, kinds)
    dof_res = len(e) - len(free)
    s2 = float(np.sum((e * w) ** 2)) / dof_res if dof_res > 0 else None
    se = None
    if cov is not None:
        se = np.sqrt(np.clip(np.diag(cov), 0, None)) * (math.sqrt(s2) if s2 is not None else np.nan)
    vec0, vec = nominal.param_vector(), state.model.param_vector()
    params = []
    for j, nm in enumerate(names):
        status = (
            "fixed by user" if nm in user_fixed else "estimated" if j in free
            else "held" if nm in held_model or nm in level_fixed(nominal, level) else "not identifiable"
        )
        row: dict[str, Any] = {"name": nm, "status": status}
        if j < N and j >= 12:
            row["nominal"], row["estimate"], row["change"] = float(vec0[j]), float(vec[j]), float(vec[j] - vec0[j])
        if se is not None and j in free:
            row["stderr"] = float(se[free.index(j)])
        params.append(row)
    extras: dict[str, Any] = {}
    for k, u in state.markers.items():
        extras[f"marker{k}"] = u.tolist()
    if obs.distances is not None and obs.distances.unknown_scale:
        extras["distance.scale"] = state.scale
    for pid, (nrm, c) in state.planes.items():
        extras[f"plane{pid}"] = {"normal": nrm.tolist(), "offset": c}
    for g, P in state.points.items():
        extras[f"point{g}"] = P.tolist()
    return GeneralResult(
        model=state.model,
        nominal=nominal,
        identifiability=ident,
        parameters=params,
        extras=extras,
        errors={k: {"before": before[k], "after": after[k]} for k in after},
        converged=converged,
        reason=reason,
        iterations=it_total,
        level=level,
        registration=reg,
        sigma_hat=None if s2 is None else math.sqrt(s2),
    )


def _identify(
    A: FloatArray, names: list[str], held: set[str], user_fixed: list[str], rank_tol: float, n_rows: int, model: Any
) -> tuple[Identifiability, list[int], FloatArray]:
    """`kinchain.calibration.identifiability.analyse_columns` of the stacked matrix."""
    free_all = [j for j, nm in enumerate(names) if nm not in held]
    kept, unident, s_all, s_id, rank, cond, scale, notes = analyse_columns(A, names, free_all, rank_tol)
    ident = Identifiability(
        names=names,
        fixed_by_user=list(user_fixed),
        fixed_by_model={nm: "held by the observation types" for nm in sorted(held - set(user_fixed))},
        identifiable=[names[j] for j in kept],
        unidentifiable=unident,
        singular_values=s_all,
        singular_values_identifiable=s_id,
        rank=rank,
        condition_number=cond,
        indices=observability_indices(s_id, n_rows),
        scale=scale,
        hayati_rows=model.hayati_rows,
        n_poses=n_rows,
        r=3,
        rank_tol=rank_tol,
        warnings=notes,
    )
    return ident, kept, scale


def _lm(
    state: _State, obs: Observations, names: list[str], N: int, held: set[str], user_fixed: list[str],
    rank_tol: float, max_iter: int, xtol: float, ftol: float,
    psig: FloatArray | None = None, center: FloatArray | None = None,
) -> tuple[_State, Identifiability, list[int], FloatArray | None, bool, str, int]:
    """LM on the observations; `psig` (N,) the prior's standard deviation of each model
    parameter about `center` (inf: none; see `kinchain.calibration.priors`)."""
    from kinchain.calibration.solver import damped_steps, damping_search

    e, A, w, _ = observation_matrix(state, obs)
    ident, free, scale = _identify(A * w[:, None], names, held, user_fixed, rank_tol, obs.n_rows, state.model)
    D = scale[free]
    fm = [k for k, j in enumerate(free) if j < N and psig is not None and np.isfinite(psig[j])]

    def prior_res(st: _State) -> FloatArray:
        if not fm:
            return np.zeros(0)
        assert psig is not None and center is not None
        cols = [free[k] for k in fm]
        return (st.model.param_vector()[cols] - center[cols]) / psig[cols]

    def total(e_: FloatArray, w_: FloatArray, st: _State) -> float:
        return 0.5 * float(np.sum((e_ * w_) ** 2)) + 0.5 * float(np.sum(prior_res(st) ** 2))

    def trial_cost(st: _State, full: FloatArray) -> tuple[float, Any]:
        """The cost of st updated by the step `full`, and (state, e, A, w) there."""
        trial = _updated(st, full, obs)
        e_t, A_t, w_t, _ = observation_matrix(trial, obs)
        return total(e_t, w_t, trial), (trial, e_t, A_t, w_t)

    Jp = np.zeros((len(fm), len(free)))
    for r_, k in enumerate(fm):
        assert psig is not None
        Jp[r_, k] = 1.0 / (psig[free[k]] * D[k])
    cost = total(e, w, state)
    lam = 1e-3
    converged, reason = False, f"maximum number of iterations ({max_iter}) reached"
    it = 0
    while it < max_iter:
        it += 1
        J = np.concatenate([(A * w[:, None])[:, free] / D, Jp])
        b = np.concatenate([e * w, -prior_res(state)])
        accepted, step, lam, cost_t, (trial, e_t, A_t, w_t) = damping_search(
            damped_steps(J, b), lam, free, D, len(names), partial(trial_cost, state), cost, xtol
        )
        if not accepted:
            converged, reason = True, "no step reduces the cost further; at a minimum"
            break
        old = cost
        state, e, A, w, cost = trial, e_t, A_t, w_t, cost_t
        lam = max(lam / 10.0, 1e-12)
        if step < xtol:
            converged, reason = True, f"step below tolerance {xtol:g}"
            break
        if old - cost <= ftol * max(old, 1e-300):
            converged, reason = True, f"relative cost decrease below {ftol:g}"
            break
    J = np.concatenate([(A * w[:, None])[:, free] / D, Jp])
    try:
        cov = np.linalg.inv(J.T @ J) / np.outer(D, D)
    except np.linalg.LinAlgError:
        cov = None
    return state, ident, free, cov, converged, reason, it


def _subset(obs: Observations, kind: str, idx: Any) -> Any:
    """The rows `idx` of one observation type of `obs`."""
    from dataclasses import replace as dc_replace

    part = getattr(obs, kind)
    idx = np.asarray(idx, dtype=int)
    if kind == "points":
        return dc_replace(part, q=part.q[idx], points=part.points[idx], sigma=part.sigma[idx], lines=part.lines[idx])
    if kind == "distances":
        return dc_replace(part, q_a=part.q_a[idx], q_b=part.q_b[idx], distance=part.distance[idx],
                          sigma=part.sigma[idx], lines=part.lines[idx])
    if kind == "planes":
        return dc_replace(part, q=part.q[idx], plane=tuple(part.plane[i] for i in idx), sigma=part.sigma[idx],
                          lines=part.lines[idx])
    return dc_replace(part, q=part.q[idx], group=tuple(part.group[i] for i in idx), sigma=part.sigma[idx],
                      lines=part.lines[idx])


def plan_observations(robot: Any, candidates: Observations, k: int, *, register: bool = False) -> Observations:
    """Choose `k` of the candidate observations (rows; pairs for distances) that make the
    parameters best identifiable: greedy D-optimal selection (the O1 index, the product of the
    singular values) on the scaled calibration matrix of every type, at the nominal model.

    The candidates are observations that can be made (configurations that reach the plane or the
    socket, pairs within the ballbar's reach); their measured values are not used, only where
    the rows are. Returns the chosen subset, of the same types.
    """
    nominal = as_model(robot)
    state, _ = _initial_state(nominal, candidates, register)
    names = nominal.param_names() + extra_names(candidates)
    held = {f"d{i}" for i in nominal.hayati_d_rows}
    if candidates.points is not None and candidates.points.k > 1:
        held |= {"tool.rx", "tool.ry", "tool.rz"}
    if candidates.points is None and candidates.fixed is None and candidates.planes is None:
        held |= {f"base.{c}" for c in ("rx", "ry", "rz", "x", "y", "z")}
    _, A, w, _ = observation_matrix(state, candidates)
    Aw = A * w[:, None]
    _, free, scale = _identify(Aw, names, held, [], DEFAULT_RANK_TOL, candidates.n_rows, nominal)
    As = Aw[:, free] / scale[free]
    # the rows of each unit (a row of a type; a pair for distances), in observation_matrix order
    units: list[tuple[str, int, Any]] = []
    r0 = 0
    if candidates.points is not None:
        pr = candidates.points
        row_of = np.full(pr.points.shape[:2], -1)
        for kk in range(pr.k):
            rows = np.flatnonzero(pr.seen[:, kk])
            row_of[rows, kk] = r0 + 3 * np.arange(rows.size)
            r0 += 3 * rows.size
        for i in range(len(pr.q)):
            idx = np.concatenate([np.arange(s, s + 3) for s in row_of[i] if s >= 0])
            units.append(("points", i, idx))
    for kind, per in (("distances", 1), ("planes", 1), ("fixed", 3)):
        part = getattr(candidates, kind)
        if part is None:
            continue
        n = len(part.distance) if kind == "distances" else len(part.q)
        for i in range(n):
            units.append((kind, i, np.arange(r0 + per * i, r0 + per * (i + 1))))
        r0 += per * n
    k = int(k)
    if not 1 <= k <= len(units):
        raise KinchainError(f"expected 1 <= k <= {len(units)} (the candidates), got {k}")
    p = As.shape[1]
    H = 1e-9 * np.eye(p)
    chosen: list[int] = []
    for _ in range(k):
        Hinv = np.linalg.inv(H)
        best, best_gain = -1, -np.inf
        for u, (_, _, idx) in enumerate(units):
            if u in chosen:
                continue
            B = As[idx]
            gain = np.linalg.slogdet(np.eye(len(idx)) + B @ Hinv @ B.T)[1]  # determinant lemma
            if gain > best_gain:
                best, best_gain = u, gain
        chosen.append(best)
        B = As[units[best][2]]
        H = H + B.T @ B
    parts: dict[str, Any] = {}
    for kind in ("points", "distances", "planes", "fixed"):
        sel = sorted(i for u in chosen for (kd, i, _) in [units[u]] if kd == kind)
        if sel:
            parts[kind] = _subset(candidates, kind, sel)
    return Observations(**parts, source=f"{candidates.source} (planned: {k} of {len(units)})")


def _marker_errors(res: GeneralResult, rows: Any) -> FloatArray:
    """Squared errors (m²) of every seen marker of `rows` (PointRows) under a fitted result."""
    T = res.model.fk(rows.q)
    out = []
    for kk in range(rows.k):
        seen = rows.seen[:, kk]
        u = np.zeros(3) if kk == 0 else np.asarray(res.extras[f"marker{kk + 1}"])
        p = T[seen, :3, :3] @ u + T[seen, :3, 3]
        out.append(np.sum((rows.points[seen, kk] - p) ** 2, axis=1))
    return np.concatenate(out)


def select_observations(
    robot: Any,
    obs: Observations,
    *,
    candidates: Any = None,
    k: int = 10,
    seed: int = 0,
    repeats: int = 3,
    progress: Any = None,
    **options: Any,
) -> Any:
    """``level="auto"`` for marker rows: k-fold cross-validation (over the rows, `repeats`
    fold assignments) of the candidates of `kinchain.calibration.selection.DEFAULT_CANDIDATES`
    without the significance selection, scored on the held-out rows' markers; returns a
    `kinchain.calibration.selection.Selection` whose choice goes to `calibrate_observations`."""
    from kinchain.calibration.selection import DEFAULT_CANDIDATES, _folds, choose

    if obs.points is None or obs.kinds != ["points"]:
        raise KinchainError(
            "--level auto with several markers needs marker rows only; with distances, planes or fixed "
            "points choose --level registration, offsets or full (and --prior)"
        )
    nominal = as_model(robot)
    pr = obs.points
    n = len(pr.q)
    k = min(int(k), n)
    if k < 3:
        raise KinchainError(f"{obs.source}: model choice by cross-validation needs at least 3 rows")
    cands = [dict(c) for c in (candidates or DEFAULT_CANDIDATES) if "select" not in c]
    folds = [idx for rep in range(int(repeats)) for idx in _folds(n, k, seed + rep)]
    def score(c: dict[str, Any]) -> tuple[float, None]:
        sq: list[FloatArray] = []
        for idx in folds:
            keep = np.setdiff1d(np.arange(n), idx)
            part = Observations(points=_subset(obs, "points", keep), source=obs.source)
            res = calibrate_observations(nominal, part, level=c["level"], prior=c.get("prior"), **options)
            sq.append(_marker_errors(res, _subset(obs, "points", idx)))
        return float(np.sqrt(np.mean(np.concatenate(sq)))), None

    return choose(cands, score, k=k, repeats=int(repeats), source=obs.source, progress=progress)
