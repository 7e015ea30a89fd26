"""What geometry misses at the joints: compliance under gravity and backlash.

A real arm bends under its own weight and its payload: each joint deflects by about
``c_j τ_j`` (compliance c_j in rad/Nm, τ_j the static gravity torque on the joint), and a
gearbox with free play sits on one side or the other of its backlash depending on which way
the torque pulls. Both are joint-angle terms on top of the encoder reading::

    q_eff,j = q_j + c_j τ_j(q) + b_j s(τ_j(q) / τ₀)

with ``τ_j(q)`` from the robot description's inertials (`kinchain.Chain.gravity_torques`: the
generalised gravity force, plus an optional payload in the tool frame) at the measured joint
values, or from measured joint torques; ``s = tanh``, a sign smoothed over ``τ₀`` (default
0.5 N m) so that the terms stay differentiable where the torque changes sign; ``b_j`` (rad)
half the free play. The features ``τ_j`` and ``s(τ_j/τ₀)`` are computed once per
configuration (gravity torques of the nominal geometry: the calibration changes them by a
fraction of a per cent), so each term is linear in its parameter and its column of the
calibration matrix is the feature times the joint's own encoder-offset column (θ_j or d_j:
``∂e/∂q_j``). The parameters are ``compliance<j>`` and ``backlash<j>`` (1-based joint
numbers), estimated, held and explained like any other (a joint whose torque does not vary
over the poses, such as a vertical first axis, cannot be told from its offset and is named
so by the identifiability analysis).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.deflection import DEFAULT_TORQUE_SMOOTHING

__all__ = ["DEFAULT_TORQUE_SMOOTHING", "JointTerms", "dh_inertials", "joint_terms"]



@dataclass(frozen=True, eq=False)
class JointTerms:
    """Compliance and backlash terms of some joints, and how their features are computed.

    Attributes
    ----------
    names : tuple of str
        ``compliance<j>`` / ``backlash<j>`` (1-based joints), the parameters' names.
    joints : ndarray (K,) of int
        The joint (0-based) of each term.
    kinds : tuple of str
        "compliance" or "backlash" per term.
    chain : Chain or None
        The chain whose `gravity_torques` give τ (the nominal robot with its inertials).
    gravity : ndarray (3,)
        Gravity in the robot's base frame (m/s²).
    payload : None, float or (4,)
        A payload in the tool frame (see `kinchain.Chain.gravity_torques`).
    smoothing : float
        τ₀ of the backlash sign (N m).
    values : ndarray (K,)
        The terms' values (rad/Nm, rad); 0 before a calibration.
    """

    names: tuple[str, ...]
    joints: Any
    kinds: tuple[str, ...]
    chain: Any = None
    gravity: Any = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    payload: Any = None
    smoothing: float = DEFAULT_TORQUE_SMOOTHING
    values: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "joints", np.asarray(self.joints, dtype=int))
        v = np.zeros(len(self.names)) if self.values is None else np.asarray(self.values, dtype=float)
        if v.shape != (len(self.names),) or not np.all(np.isfinite(v)):
            raise KinchainError(f"expected {len(self.names)} finite joint-term values, got {v}")
        object.__setattr__(self, "values", v)

    def __len__(self) -> int:
        return len(self.names)

    def torques(self, q: FloatArray) -> FloatArray:
        """τ (m, n) of the robot's own geometry (`chain`) at configurations q (m, n)."""
        if self.chain is None:
            raise KinchainError("joint compliance and backlash need the gravity torques of a robot with inertials")
        return np.asarray(self.chain.gravity_torques(q, gravity=self.gravity, payload=self.payload), dtype=float)

    def features_of(self, tau: FloatArray) -> FloatArray:
        """The feature (m, K) of every term from joint torques (m, n): the derivative of
        `kinchain.kinematics.deflection.deflection` by the term's parameter."""
        t = np.asarray(tau, dtype=float)[:, self.joints]
        back = np.array([k == "backlash" for k in self.kinds])
        return np.where(back, np.tanh(t / self.smoothing), t)

    def with_values(self, values: FloatArray) -> JointTerms:
        return JointTerms(self.names, self.joints, self.kinds, self.chain, self.gravity, self.payload,
                          self.smoothing, np.asarray(values, dtype=float))

    def units(self) -> list[str]:
        return ["rad/Nm" if k == "compliance" else "rad" for k in self.kinds]


def _joint_list(spec: Any, model: Any, what: str) -> list[int]:
    """Joints (0-based) from True (every revolute joint), names or 1-based numbers."""
    n = model.dof
    if spec is True or spec == "auto":
        return [i for i in range(n) if model.joint_types[i] == "revolute"]
    if isinstance(spec, str):
        spec = [s.strip() for s in spec.split(",") if s.strip()]
    out = []
    for s in spec:
        if isinstance(s, (int, np.integer)) or (isinstance(s, str) and s.isdigit()):
            i = int(s) - 1
        elif s in model.joint_names:
            i = model.joint_names.index(s)
        else:
            raise KinchainError(f"`{what}`: unknown joint {s!r}; joints: {', '.join(model.joint_names)} or 1..{n}")
        if not 0 <= i < n:
            raise KinchainError(f"`{what}`: joint number {s} not in 1..{n}")
        if model.joint_types[i] != "revolute":
            raise KinchainError(
                f"`{what}`: joint {model.joint_names[i]!r} is prismatic; these terms are for revolute joints"
            )
        out.append(i)
    return sorted(set(out))


def joint_terms(
    model: Any,
    *,
    compliance: Any = None,
    backlash: Any = None,
    chain: Any = None,
    gravity: Iterable[float] | None = None,
    payload: Any = None,
    smoothing: float = DEFAULT_TORQUE_SMOOTHING,
) -> JointTerms | None:
    """The `JointTerms` for `model` (a `KinematicModel`): `compliance` and `backlash` are None,
    True (every revolute joint; `calibrate` then leaves out those whose gravity torque does not
    vary over the poses, such as a vertical first axis), or the joints by name or 1-based
    number; None when neither is asked for."""
    if compliance in (None, False) and backlash in (None, False):
        return None
    cj = [] if compliance in (None, False) else _joint_list(compliance, model, "compliance")
    bj = [] if backlash in (None, False) else _joint_list(backlash, model, "backlash")
    if chain is None or getattr(chain, "inertials", None) is None:
        raise KinchainError(
            "joint compliance and backlash need the gravity torques of the robot: a robot description with "
            "inertials (a URDF with <inertial> elements, an MJCF model, or mass/com in a PoE file)"
        )
    if chain.dof != model.dof:
        raise KinchainError(f"the gravity model has {chain.dof} joints, the robot {model.dof}")
    g = np.array([0.0, 0.0, -9.81]) if gravity is None else np.asarray(list(gravity), dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise KinchainError(f"expected `gravity` as 3 finite numbers (m/s², base frame), got {g}")
    if not smoothing > 0:
        raise KinchainError(f"expected the torque smoothing > 0 (N m), got {smoothing}")
    names = tuple([f"compliance{i + 1}" for i in cj] + [f"backlash{i + 1}" for i in bj])
    kinds = tuple(["compliance"] * len(cj) + ["backlash"] * len(bj))
    return JointTerms(names, np.array(cj + bj, dtype=int), kinds, chain, g, payload, float(smoothing))


def dh_inertials(chain: Any, table: Any) -> FloatArray:
    """The masses of `chain` (a Chain with inertials) per frame {i} of the DH `table` of the
    same robot (a `KinematicModel` in the chain's frame): row i the mass the joint i moves
    and its centre in {i} (as `kinchain.kinematics.HayatiRobot.inertials` holds them)."""
    from kinchain.kinematics.gravity import body_masses

    if chain.coupling is not None or chain.n_joints != table.dof:
        raise KinchainError("joint compliance and backlash of a chain with mimic joints are not supported")
    masses, centres = body_masses(chain)
    F = table.fk_all(np.zeros(table.dof))  # frames {0} … {n}, tool, in the chain's frame
    rows = np.zeros((table.dof, 4))
    for i in range(table.dof):
        Ti = F[i + 1]
        rows[i, 0] = masses[i]
        rows[i, 1:] = Ti[:3, :3].T @ (centres[i] - Ti[:3, 3])
    return rows
