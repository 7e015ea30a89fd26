"""Simulated calibration data: a "true" robot perturbed from a nominal one, and noisy measurements.

Deviations are Gaussian with the given standard deviations, drawn from ``numpy.random
.default_rng(seed)``: lengths (a, d) `length_dev` m, angles (α, Hayati β) `angle_dev` rad,
joint offsets (θ of revolute joints, the encoder offsets; d of prismatic ones)
`offset_dev` rad (m), and base/tool corrections ``exp([ξ])`` with rotation components
`angle_dev` and translation components `length_dev`. Measurement noise: each position
component ``N(0, sigma_pos²)``; the orientation ``R_meas = exp([n]) R_true`` with
``n ~ N(0, sigma_rot² I₃)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import KinematicModel, as_model
from kinchain.lie.so3 import _exp as _so3_exp

__all__ = ["Simulation", "perturb", "random_configurations", "simulate", "simulate_measurements"]


@dataclass(frozen=True, eq=False)
class Simulation:
    """`true_model`, the `nominal` one, the `measurements` and the `deviation` vector used
    (in ``nominal.param_names()`` order)."""

    nominal: KinematicModel
    true_model: KinematicModel
    measurements: Measurements
    deviation: FloatArray


def random_configurations(
    model: KinematicModel, n: int, rng: np.random.Generator, margin: float = 0.0
) -> FloatArray:
    """n configurations uniform within the joint limits (±π rad, 0..0.5 m where unlimited)."""
    lo = np.where(np.array([t == "revolute" for t in model.joint_types]), -math.pi, 0.0)
    hi = np.where(np.array([t == "revolute" for t in model.joint_types]), math.pi, 0.5)
    if model.limits is not None:
        lim = np.asarray(model.limits)
        lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], lo)
        hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], hi)
        span = hi - lo
        lo, hi = lo + margin * span, hi - margin * span
    return rng.uniform(lo, hi, size=(int(n), model.dof))


def perturb(
    nominal: Any,
    *,
    length_dev: float = 1e-3,
    angle_dev: float = math.radians(0.5),
    offset_dev: float = math.radians(0.5),
    deviation: Any = None,
    seed: int | None = 0,
) -> tuple[KinematicModel, FloatArray]:
    """A "true" model: the nominal plus `deviation` (given) or Gaussian deviations (drawn)."""
    model = as_model(nominal)
    names = model.param_names()
    if deviation is None:
        rng = np.random.default_rng(seed)
        sd = np.empty(len(names))
        for j, nm in enumerate(names):
            if nm.startswith(("base.", "tool.")):
                sd[j] = angle_dev if nm[-2] == "r" else length_dev
            elif nm.startswith("theta"):
                i = int(nm[5:]) - 1
                sd[j] = offset_dev if model.joint_types[i] == "revolute" else angle_dev
            elif nm.startswith("d"):
                i = int(nm[1:]) - 1
                sd[j] = offset_dev if model.joint_types[i] == "prismatic" else length_dev
            elif nm.startswith("a") and not nm.startswith("alpha"):
                sd[j] = length_dev
            else:  # alpha, beta
                sd[j] = angle_dev
        dev = rng.normal(0.0, 1.0, len(names)) * sd
    else:
        dev = np.asarray(deviation, dtype=float)
        if dev.shape != (len(names),):
            raise KinchainError(
                f"expected `deviation` with shape ({len(names)},) (order {names}), got {dev.shape}"
            )
    return model.updated(dev), dev


def simulate_measurements(
    true_model: KinematicModel,
    q: Any,
    *,
    sigma_pos: float = 0.0,
    sigma_rot: float = 0.0,
    position_only: bool = False,
    seed: int | None = 0,
    record_sigma: bool = True,
    deflection: Any = None,
) -> Measurements:
    """Measurements of `true_model` at joint values q (l, n) with Gaussian noise; the links at
    ``q + deflection`` where given, else at the model's own `effective_q` (compliance, backlash)."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != true_model.dof:
        raise KinchainError(f"expected `q` with shape (l, {true_model.dof}), got {q.shape}")
    if sigma_pos < 0 or sigma_rot < 0:
        raise KinchainError(
            f"expected noise levels >= 0, got sigma_pos={sigma_pos}, sigma_rot={sigma_rot}"
        )
    rng = np.random.default_rng(None if seed is None else seed + 1)
    q_links = true_model.effective_q(q) if deflection is None else q + np.asarray(deflection, dtype=float)
    T = true_model.fk(q_links)
    p = T[:, :3, 3] + rng.normal(0.0, 1.0, (len(q), 3)) * sigma_pos
    R = _so3_exp(rng.normal(0.0, 1.0, (len(q), 3)) * sigma_rot) @ T[:, :3, :3]
    sp = np.full(len(q), sigma_pos) if record_sigma and sigma_pos > 0 else None
    sr = (
        np.full(len(q), sigma_rot) if record_sigma and sigma_rot > 0 and not position_only else None
    )
    return Measurements(
        q=q, position=p, rotation=None if position_only else R, sigma_pos=sp, sigma_rot=sr
    )


def simulate(
    nominal: Any,
    n_poses: int,
    *,
    sigma_pos: float = 0.0,
    sigma_rot: float = 0.0,
    position_only: bool = False,
    length_dev: float = 1e-3,
    angle_dev: float = math.radians(0.5),
    offset_dev: float = math.radians(0.5),
    deviation: Any = None,
    q: Any = None,
    seed: int | None = 0,
    compliance: Any = None,
    backlash: Any = None,
    gravity_model: Any = None,
    gravity: Any = None,
) -> Simulation:
    """Perturb `nominal` into a true robot and measure it at `n_poses` random configurations.

    With `compliance` and/or `backlash` (n,) per joint (rad/N m, rad; 0 where none), the true
    robot also deflects under gravity (`kinchain.kinematics.deflection`), with the torques of
    `gravity_model` (default: `nominal` when it is a Chain with inertials), so that
    `calibrate(compliance=..., backlash=...)` can be checked against known values.

    Examples
    --------
    >>> import kinchain.robots
    >>> sim = simulate(kinchain.robots.panda(), 20, sigma_pos=1e-4, sigma_rot=1e-4, seed=1)
    >>> sim.measurements.q.shape, sim.measurements.r
    ((20, 7), 6)
    """
    if int(n_poses) < 1 and q is None:
        raise KinchainError(f"expected `n_poses` >= 1, got {n_poses}")
    model = as_model(nominal)
    true, dev = perturb(
        model,
        length_dev=length_dev,
        angle_dev=angle_dev,
        offset_dev=offset_dev,
        deviation=deviation,
        seed=seed,
    )
    rng = np.random.default_rng(None if seed is None else seed + 2)
    qs = random_configurations(model, n_poses, rng) if q is None else np.asarray(q, dtype=float)
    dq = None
    if compliance is not None or backlash is not None:
        from kinchain.calibration.joints import dh_inertials

        chain = gravity_model if gravity_model is not None else nominal
        if getattr(chain, "inertials", None) is None:
            raise KinchainError("simulating compliance or backlash needs a robot with inertials (`gravity_model`)")
        g = np.array([0.0, 0.0, -9.81]) if gravity is None else np.asarray(gravity, dtype=float)
        c = np.zeros(model.dof) if compliance is None else np.asarray(compliance, dtype=float)
        b = np.zeros(model.dof) if backlash is None else np.asarray(backlash, dtype=float)
        # the true robot deflects under the torques of its own geometry (the nominal's masses,
        # re-expressed in its frames), gravity in its base frame
        true = true.replace(
            inertials=dh_inertials(chain, model), compliance=None if compliance is None else c,
            backlash=None if backlash is None else b, gravity=true.base[:3, :3] @ model.base[:3, :3].T @ g,
        )
        dq = true.effective_q(qs) - qs
    meas = simulate_measurements(
        true, qs, sigma_pos=sigma_pos, sigma_rot=sigma_rot, position_only=position_only, seed=seed, deflection=dq
    )
    return Simulation(nominal=model, true_model=true, measurements=meas, deviation=dev)


def _joint_columns(model: KinematicModel) -> list[int]:
    """Indices (in `param_names`) of the parameters that move like the joints: θ of a revolute
    joint, d of a prismatic one (their Φ columns are the joint's tool velocity)."""
    names = model.param_names()
    return [
        names.index(f"theta{i + 1}" if t == "revolute" else f"d{i + 1}") for i, t in enumerate(model.joint_types)
    ]


def reach_points(
    model: KinematicModel, q0: FloatArray, target: FloatArray, *, select: Any = None, iters: int = 100
) -> tuple[FloatArray, FloatArray]:
    """Joint values near `q0` (m, n) whose tool point reaches `target`: (m, 3) points, or with
    `select` (m, 3) unit normals the planes ``selectᵀ p = target`` (target (m,)). Damped least
    squares on the joints; returns q and the remaining error (m)."""
    from kinchain.calibration.blocks import tool_points

    cols = _joint_columns(model)
    q = np.array(q0, dtype=float, copy=True)
    err = np.full(len(q), np.inf)
    for _ in range(iters):
        p, Phi, _ = tool_points(model, q, np.zeros(3))
        J = Phi[:, :, cols]  # (m, 3, n): ∂p/∂q
        if select is None:
            r = target - p
        else:
            r = (target - np.einsum("mi,mi->m", select, p))[:, None]
            J = np.einsum("mi,min->mn", select, J)[:, None, :]
        err = np.linalg.norm(r, axis=1)
        if np.all(err < 1e-13):
            break
        JJt = J @ np.swapaxes(J, 1, 2) + 1e-9 * np.eye(J.shape[1])
        q += np.einsum("mni,mi->mn", np.swapaxes(J, 1, 2), np.linalg.solve(JJt, r[..., None])[..., 0])
    return q, err


def simulate_observations(
    true_model: Any,
    *,
    points: int = 0,
    markers: Any = None,
    distances: int = 0,
    unknown_scale: float | None = None,
    planes: Any = None,
    plane_contacts: int = 0,
    fixed_points: Any = None,
    fixed_contacts: int = 0,
    sigma: float = 0.0,
    seed: int = 0,
) -> Any:
    """Observations of `true_model` of every type (see `kinchain.calibration.observations`).

    Parameters
    ----------
    points : int
        Rows of marker points; `markers` (K, 3) are the markers in the tool frame (marker 1 at
        the origin), default one marker.
    distances : int
        Pairs of random configurations with their tool-point distance; with `unknown_scale`
        s the file holds ``d / s`` (a ballbar of unknown length).
    planes, plane_contacts
        Planes ``{id: (n, c)}`` in the measurement frame and contacts per plane (configurations
        whose tool point lies on it, found from random ones by damped least squares).
    fixed_points, fixed_contacts
        Points ``{id: (3,)}`` and configurations per point whose tool point is there.
    sigma : float
        Gaussian noise (m) on every measured coordinate, distance and contact.
    """
    from kinchain.calibration.observations import (
        DistanceRows,
        FixedPointRows,
        Observations,
        PlaneRows,
        PointRows,
    )

    model = as_model(true_model)
    rng = np.random.default_rng(seed)
    noise = float(sigma)
    parts: dict[str, Any] = {}
    sig = max(noise, 1e-6)
    if points:
        U = np.zeros((1, 3)) if markers is None else np.asarray(markers, dtype=float)
        if U.ndim != 2 or U.shape[1] != 3 or np.any(U[0] != 0):
            raise KinchainError("expected `markers` (K, 3) with marker 1 at the tool origin [0, 0, 0]")
        q = random_configurations(model, points, rng, margin=0.05)
        T = model.fk(q)
        P = np.einsum("lij,kj->lki", T[:, :3, :3], U) + T[:, None, :3, 3]
        parts["points"] = PointRows(q=q, points=P + rng.normal(0, 1, P.shape) * noise, sigma=sig)
    if distances:
        qa = random_configurations(model, distances, rng, margin=0.05)
        qb = random_configurations(model, distances, rng, margin=0.05)
        L = np.linalg.norm(model.fk(qa)[:, :3, 3] - model.fk(qb)[:, :3, 3], axis=1)
        s = 1.0 if unknown_scale is None else float(unknown_scale)
        parts["distances"] = DistanceRows(
            q_a=qa, q_b=qb, distance=(L + rng.normal(0, 1, L.shape) * noise) / s, sigma=sig / s,
            unknown_scale=unknown_scale is not None,
        )
    if planes:
        qs, ids = [], []
        for pid, (n, c) in dict(planes).items():
            # the plane nᵀ p = c, as `PlaneRows.known` takes it (n need not be unit)
            n_norm = float(np.linalg.norm(n))
            n = np.asarray(n, dtype=float) / n_norm
            q0 = random_configurations(model, plane_contacts * 3, rng, margin=0.1)
            q, err = reach_points(model, q0, np.full(len(q0), float(c) / n_norm), select=np.tile(n, (len(q0), 1)))
            ok = np.flatnonzero(err < 1e-10)[:plane_contacts]
            if len(ok) < plane_contacts:
                raise KinchainError(f"plane {pid!r}: only {len(ok)} of {plane_contacts} contacts reachable")
            qs.append(q[ok])
            ids += [str(pid)] * len(ok)
        qq = np.concatenate(qs)
        parts["planes"] = PlaneRows(q=qq, plane=tuple(ids), sigma=sig)
    if fixed_points:
        qs, ids = [], []
        for g, P in dict(fixed_points).items():
            q0 = random_configurations(model, fixed_contacts * 3, rng, margin=0.1)
            q, err = reach_points(model, q0, np.tile(np.asarray(P, dtype=float), (len(q0), 1)))
            ok = np.flatnonzero(err < 1e-10)[:fixed_contacts]
            if len(ok) < fixed_contacts:
                raise KinchainError(f"fixed point {g!r}: only {len(ok)} of {fixed_contacts} configurations reachable")
            qs.append(q[ok])
            ids += [str(g)] * len(ok)
        parts["fixed"] = FixedPointRows(q=np.concatenate(qs), group=tuple(ids), sigma=sig)
    if not parts:
        raise KinchainError("simulate_observations: ask for at least one kind of observation")
    return Observations(**parts, source="<simulated>")
