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
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.calibration.blocks import blocks_of, data_of
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import KinematicModel, as_model

__all__ = [
    "Simulation",
    "perturb",
    "random_configurations",
    "simulate",
    "simulate_data",
    "simulate_measurements",
    "simulate_observations",
]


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


def simulate_data(
    true_model: Any,
    data: Any,
    *,
    states: Mapping[str, Any] | None = None,
    sigma_pos: float = 0.0,
    sigma_rot: float = 0.0,
    seed: int | None = 0,
    deflection: Any = None,
) -> Any:
    """Data of any type (`Measurements`, `Observations`) as `true_model` measures it: the
    template `data` gives the configurations (the start for contacts), the ids and the stated
    σ's; every residual block (`kinchain.calibration.blocks`) fills in its measurement with
    Gaussian noise (`sigma_pos` m on lengths and contacts, `sigma_rot` rad on rotations).

    `states` gives the blocks' own true unknowns by block kind (``{"points": {2: u_2, …},
    "distances": s, "planes": {}, "fixed": {"s1": P}}``; planes known to the template are
    its planes); the links follow `true_model.effective_q` (its compliance, backlash), or
    ``q + deflection`` of a pose table where `deflection` is given. Contacts that cannot be
    reached raise; `simulate_observations` picks the reachable ones."""
    model = as_model(true_model)
    rng = np.random.default_rng(seed)
    blocks, oks = _simulate_blocks(model, blocks_of(data), rng, states, sigma_pos, sigma_rot, deflection)
    for b, ok in zip(blocks, oks, strict=True):
        if not np.all(ok):
            raise KinchainError(f"{b.kind}: {int(np.sum(~np.asarray(ok)))} of {len(ok)} contacts cannot be reached")
    return data_of(blocks, like=data)


def _simulate_blocks(
    model: KinematicModel, blocks: list[Any], rng: np.random.Generator, states: Mapping[str, Any] | None,
    sigma_pos: float, sigma_rot: float, deflection: Any = None,
) -> tuple[list[Any], list[Any]]:
    if sigma_pos < 0 or sigma_rot < 0:
        raise KinchainError(f"expected noise levels >= 0, got sigma_pos={sigma_pos}, sigma_rot={sigma_rot}")
    out, oks = [], []
    for b in blocks:
        state = dict(states or {}).get(b.kind) if b.kind in (states or {}) else b.initial_state(model)
        if deflection is not None:
            dq = np.asarray(deflection, dtype=float)
        elif b.kind in ("planes", "fixed"):
            dq = None  # the contact solve follows the model's joint terms at every step
        else:
            cfg = b.configurations()
            dq = model.effective_q(cfg, b.payload(), b.torque()) - cfg if model.has_deflection else None
        nb, ok = b.simulated(model, state, rng, sigma_pos, sigma_rot, dq=dq)
        out.append(nb)
        oks.append(ok)
    return out, oks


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
    """Measurements of `true_model` at joint values q (l, n) with Gaussian noise (`simulate_data`
    of a pose table); the links at ``q + deflection`` where given, else at the model's own
    `effective_q` (compliance, backlash). With `record_sigma` the noise levels are the rows'
    stated σ's."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != true_model.dof:
        raise KinchainError(f"expected `q` with shape (l, {true_model.dof}), got {q.shape}")
    l = len(q)
    sp = np.full(l, sigma_pos) if record_sigma and sigma_pos > 0 else None
    sr = np.full(l, sigma_rot) if record_sigma and sigma_rot > 0 and not position_only else None
    R = None if position_only else np.tile(np.eye(3), (l, 1, 1))
    template = Measurements(q=q, position=np.zeros((l, 3)), rotation=R, sigma_pos=sp, sigma_rot=sr)
    return simulate_data(true_model, template, sigma_pos=sigma_pos, sigma_rot=sigma_rot,
                         seed=None if seed is None else seed + 1, deflection=deflection)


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
    sig = max(noise, 1e-6)
    # the templates: configurations drawn (3 starts per contact wanted), ids, σ's
    parts: dict[str, Any] = {}
    states: dict[str, Any] = {}
    if points:
        U = np.zeros((1, 3)) if markers is None else np.asarray(markers, dtype=float)
        if U.ndim != 2 or U.shape[1] != 3 or np.any(U[0] != 0):
            raise KinchainError("expected `markers` (K, 3) with marker 1 at the tool origin [0, 0, 0]")
        q = random_configurations(model, points, rng, margin=0.05)
        parts["points"] = PointRows(q=q, points=np.zeros((len(q), len(U), 3)), sigma=sig)
        states["points"] = {k + 1: U[k] for k in range(1, len(U))}
    if distances:
        qa = random_configurations(model, distances, rng, margin=0.05)
        qb = random_configurations(model, distances, rng, margin=0.05)
        s = 1.0 if unknown_scale is None else float(unknown_scale)
        parts["distances"] = DistanceRows(q_a=qa, q_b=qb, distance=np.ones(len(qa)), sigma=sig / s,
                                          unknown_scale=unknown_scale is not None)
        states["distances"] = s
    want: dict[str, tuple[str, int]] = {}
    if planes:
        ids = [str(pid) for pid in dict(planes) for _ in range(plane_contacts * 3)]
        parts["planes"] = PlaneRows(q=random_configurations(model, len(ids), rng, margin=0.1), plane=tuple(ids),
                                    sigma=sig, known=dict(planes))
        states["planes"] = {}
        want["planes"] = ("plane", plane_contacts)
    if fixed_points:
        ids = [str(g) for g in dict(fixed_points) for _ in range(fixed_contacts * 3)]
        parts["fixed"] = FixedPointRows(q=random_configurations(model, len(ids), rng, margin=0.1), group=tuple(ids),
                                        sigma=sig)
        states["fixed"] = {str(g): np.asarray(P, dtype=float) for g, P in dict(fixed_points).items()}
        want["fixed"] = ("fixed point", fixed_contacts)
    if not parts:
        raise KinchainError("simulate_observations: ask for at least one kind of observation")
    blocks, oks = _simulate_blocks(model, blocks_of(Observations(**parts)), rng, states, noise, 0.0)
    out: dict[str, Any] = {}
    for b, ok in zip(blocks, oks, strict=True):
        rows = b.rows
        if b.kind in want:
            what, n = want[b.kind]
            ids_of = rows.plane if b.kind == "planes" else rows.group
            keep: list[int] = []
            for pid in dict.fromkeys(ids_of):
                mine = [i for i, x in enumerate(ids_of) if x == pid and ok[i]][:n]
                if len(mine) < n:
                    raise KinchainError(f"{what} {pid!r}: only {len(mine)} of {n} contacts reachable")
                keep += mine
            rows = b.subset(np.array(keep)).rows
            if b.kind == "planes":
                rows = replace(rows, known={})  # the planes are the calibration's to find (or to give)
        out[b.kind] = rows
    return Observations(**out, source="<simulated>")
