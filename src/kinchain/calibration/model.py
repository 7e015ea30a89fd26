"""The parameterisation that calibration estimates: modified DH with Hayati's β, base and tool.

Each joint i (row i of a modified, Craig, DH table) has the link transform::

    T_{i-1,i}(q_i) = Rot(x, α_{i-1}) Trans(x, a_{i-1}) Rot(y, β_i) Trans(z, d_i) Rot(z, φ_i)

with ``φ_i = θ_i + q_i`` for a revolute joint (θ_i is the encoder offset) and ``d_i + q_i`` in
place of ``d_i`` for a prismatic one. ``β_i = 0`` is plain modified DH. Where consecutive joint
axes are (nearly) parallel, ``|sin α_{i-1}| < sin(threshold)``, the common normal is ill
defined and a tiny misalignment makes the DH ``d`` jump; such rows get Hayati's extra rotation
β about y (Hayati 1983; Hayati & Mirmirani 1985), which keeps the parameters continuous. The
then redundant ``d`` (a translation along parallel axes) is left for the identifiability step
to drop.

``T_sb(q) = T_s0 T_01(q_1) ⋯ T_{n-1,n}(q_n) T_nb``. Base and tool are estimated as local
corrections ``T_s0 ← T_s0 exp([ξ_base])`` and ``T_nb ← T_nb exp([ξ_tool])`` with
``ξ = [ω; v]`` in the frame itself; their parameter names are ``base.rx … base.z``.

Parameter names: ``a1, alpha1, beta1, d1, theta1`` are the row-1 values (``a_0, α_0, β_1,
d_1, θ_1`` in Craig's indices), …; ``base.rx, base.ry, base.rz, base.x, base.y, base.z``;
``tool.rx … tool.z``. SI units (m, rad).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, check_array, check_transform, readonly_array
from kinchain.kinematics.chain import JOINT_TYPES, Chain
from kinchain.kinematics.derive import derive_dh, standard_to_modified
from kinchain.kinematics.dh import DHRobot, compose, compose_all
from kinchain.lie.se3 import _adjoint, _exp

__all__ = [
    "DEFAULT_HAYATI_THRESHOLD",
    "FRAME_PARAMS",
    "KinematicModel",
    "as_model",
    "standard_to_modified",
]

#: Rows with ``|sin α_{i-1}| < sin(10°)`` get Hayati's β (RobWork uses 10° too).
DEFAULT_HAYATI_THRESHOLD = math.radians(10.0)
#: Components of a base or tool correction, in the order of ``ξ = [ω; v]``.
FRAME_PARAMS = ("rx", "ry", "rz", "x", "y", "z")
_JOINT_PARAMS = ("a", "alpha", "beta", "d", "theta")



@dataclass(frozen=True, eq=False)
class KinematicModel:
    """A serial arm in modified DH with optional Hayati β per row, plus base and tool.

    Attributes
    ----------
    a, alpha, beta, d, theta : ndarray (n,)
        Row i: ``a_{i-1}, α_{i-1}, β_i, d_i, θ_i`` (m, rad). ``theta`` is the joint angle
        offset of a revolute joint (the encoder correction) and the constant angle of a
        prismatic one; ``d`` the constant offset (added to q for a prismatic joint).
    hayati : tuple of bool (n,)
        Rows whose β is a parameter (β of the other rows stays 0).
    joint_types, joint_names, limits, base (T_s0), tool (T_nb), name
        As in `kinchain.DHRobot`.
    """

    a: FloatArray
    alpha: FloatArray
    beta: FloatArray
    d: FloatArray
    theta: FloatArray
    hayati: tuple[bool, ...]
    joint_types: tuple[str, ...]
    joint_names: tuple[str, ...]
    limits: FloatArray | None = None
    base: FloatArray = field(default_factory=lambda: np.eye(4))
    tool: FloatArray = field(default_factory=lambda: np.eye(4))
    name: str = "arm"
    parallel_threshold: float = DEFAULT_HAYATI_THRESHOLD

    def __post_init__(self) -> None:
        n = None
        for key in ("a", "alpha", "beta", "d", "theta"):
            v = check_array(getattr(self, key), key, (None,))
            if v.ndim != 1 or (n is not None and v.shape[0] != n):
                raise KinchainError(
                    f"expected `{key}` with shape ({n if n is not None else 'n'},), got {v.shape}"
                )
            n = v.shape[0]
            object.__setattr__(self, key, readonly_array(v))
        assert n is not None
        if len(self.hayati) != n:
            raise KinchainError(f"expected {n} entries in `hayati`, got {len(self.hayati)}")
        object.__setattr__(self, "hayati", tuple(bool(h) for h in self.hayati))
        bad = [i + 1 for i in range(n) if not self.hayati[i] and self.beta[i] != 0.0]
        if bad:
            raise KinchainError(f"rows {bad} have a non-zero beta but are not Hayati rows")
        if len(self.joint_types) != n or any(t not in JOINT_TYPES for t in self.joint_types):
            raise KinchainError(
                f"expected `joint_types` to be {n} of {JOINT_TYPES}, got {list(self.joint_types)}"
            )
        if len(self.joint_names) != n:
            raise KinchainError(f"expected {n} `joint_names`, got {list(self.joint_names)}")
        if self.limits is not None:
            object.__setattr__(
                self, "limits", readonly_array(check_array(self.limits, "limits", (2,), finite=False))
            )
        for key in ("base", "tool"):
            T = check_transform(getattr(self, key), key)
            if T.shape != (4, 4):
                raise KinchainError(f"expected `{key}` with shape (4, 4), got {T.shape}")
            object.__setattr__(self, key, readonly_array(T))

    def __repr__(self) -> str:
        kinds = "".join("R" if t == "revolute" else "P" for t in self.joint_types)
        hay = f", Hayati rows {self.hayati_rows}" if self.hayati_rows else ""
        return f"KinematicModel({self.name!r}, {kinds}, modified DH{hay}, {len(self.param_names())} parameters)"

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dh(
        cls,
        robot: DHRobot,
        *,
        hayati: bool | Sequence[bool] | str = "auto",
        threshold: float = DEFAULT_HAYATI_THRESHOLD,
    ) -> KinematicModel:
        """The model of a modified-DH `robot` (a standard table is converted first, exactly, by
        `kinchain.kinematics.derive.standard_to_modified`).

        `hayati` is ``"auto"`` (rows with ``|sin α_{i-1}| < sin(threshold)``, rows 2..n: row
        1's β duplicates the base), ``True``/``False`` for all rows, or one bool per row.
        """
        if not isinstance(robot, DHRobot):
            raise KinchainError(f"expected `robot` to be a DHRobot, got {type(robot).__name__}")
        if robot.convention != "modified":
            robot = standard_to_modified(robot)
        n = robot.dof
        # hayati_d_rows uses the threshold whichever way the Hayati rows are chosen
        if not 0.0 <= threshold < math.pi / 2:
            raise KinchainError(f"expected `threshold` in [0, π/2) rad, got {threshold}")
        if isinstance(hayati, str):
            if hayati != "auto":
                raise KinchainError(
                    f"expected `hayati` to be 'auto', a bool or {n} bools, got {hayati!r}"
                )
            flags = tuple(
                i > 0 and abs(math.sin(float(robot.alpha[i]))) < math.sin(threshold)
                for i in range(n)
            )
        elif isinstance(hayati, (bool, np.bool_)):
            flags = (bool(hayati),) * n
        else:
            flags = tuple(bool(h) for h in hayati)
            if len(flags) != n:
                raise KinchainError(f"expected {n} entries in `hayati`, got {len(flags)}")
        return cls(
            a=robot.a,
            alpha=robot.alpha,
            beta=np.zeros(n),
            d=robot.d,
            theta=robot.theta,
            hayati=flags,
            joint_types=robot.joint_types,
            joint_names=robot.joint_names,
            limits=robot.limits,
            base=robot.base,
            tool=robot.tool,
            name=robot.name,
            parallel_threshold=threshold,
        )

    # ------------------------------------------------------------------ properties
    @property
    def dof(self) -> int:
        return int(self.a.shape[0])

    @property
    def hayati_d_rows(self) -> list[int]:
        """1-based Hayati rows whose axes are nearly parallel (``|sin α_{i-1}| < sin(threshold)``):
        their ``d`` is held (Hayati's convention), β takes its place."""
        lim = math.sin(max(self.parallel_threshold, 1e-12))
        return [
            i + 1
            for i in range(self.dof)
            if self.hayati[i] and abs(math.sin(float(self.alpha[i]))) < lim
        ]

    @property
    def hayati_rows(self) -> list[int]:
        """1-based rows that carry Hayati's β."""
        return [i + 1 for i, h in enumerate(self.hayati) if h]

    def param_names(self) -> list[str]:
        """Names of every parameter, in the order of `param_vector` (base, tool, rows)."""
        names = [f"base.{c}" for c in FRAME_PARAMS] + [f"tool.{c}" for c in FRAME_PARAMS]
        for i in range(self.dof):
            for p in _JOINT_PARAMS:
                if p == "beta" and not self.hayati[i]:
                    continue
                names.append(f"{p}{i + 1}")
        return names

    def param_vector(self) -> FloatArray:
        """Current values: zeros for the base/tool corrections, then the row parameters."""
        vals = [0.0] * 12
        for i in range(self.dof):
            for p in _JOINT_PARAMS:
                if p == "beta" and not self.hayati[i]:
                    continue
                vals.append(float(getattr(self, p)[i]))
        return np.array(vals)

    def updated(self, delta: FloatArray) -> KinematicModel:
        """The model after a step `delta` (in `param_vector` order): rows add, base/tool compose."""
        delta = np.asarray(delta, dtype=float)
        if delta.shape != (len(self.param_names()),):
            raise KinchainError(
                f"expected `delta` with shape ({len(self.param_names())},), got {delta.shape}"
            )
        cols = {p: np.array(getattr(self, p), copy=True) for p in _JOINT_PARAMS}
        k = 12
        for i in range(self.dof):
            for p in _JOINT_PARAMS:
                if p == "beta" and not self.hayati[i]:
                    continue
                cols[p][i] += delta[k]
                k += 1
        base = self.base @ _exp(delta[0:6])
        tool = self.tool @ _exp(delta[6:12])
        return self.replace(base=base, tool=tool, **cols)

    def replace(self, **changes: Any) -> KinematicModel:
        fields = {
            f: getattr(self, f)
            for f in (
                "a",
                "alpha",
                "beta",
                "d",
                "theta",
                "hayati",
                "joint_types",
                "joint_names",
                "limits",
                "base",
                "tool",
                "name",
                "parallel_threshold",
            )
        }
        fields.update(changes)
        return KinematicModel(**fields)

    # ------------------------------------------------------------------ kinematics
    def link_transforms(self, q: Any) -> FloatArray:
        """``T_{i-1,i}(q_i)`` of every row, shape (..., n, 4, 4)."""
        q = check_array(q, "q", (self.dof,))
        prism = np.array([t == "prismatic" for t in self.joint_types])
        phi = self.theta + np.where(prism, 0.0, q)
        d = self.d + np.where(prism, q, 0.0)
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        cb, sb = np.cos(self.beta), np.sin(self.beta)
        c, s = np.cos(phi), np.sin(phi)
        shape = phi.shape
        ca, sa, cb, sb = (np.broadcast_to(x, shape) for x in (ca, sa, cb, sb))
        a = np.broadcast_to(self.a, shape)
        # Rot(x, α) Trans(x, a) Rot(y, β) Trans(z, d) Rot(z, φ), multiplied out.
        T = np.zeros((*shape, 4, 4))
        T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = cb * c, -cb * s, sb, a + sb * d
        T[..., 1, 0] = sa * sb * c + ca * s
        T[..., 1, 1] = -sa * sb * s + ca * c
        T[..., 1, 2] = -sa * cb
        T[..., 1, 3] = -sa * cb * d
        T[..., 2, 0] = -ca * sb * c + sa * s
        T[..., 2, 1] = ca * sb * s + sa * c
        T[..., 2, 2] = ca * cb
        T[..., 2, 3] = ca * cb * d
        T[..., 3, 3] = 1.0
        return T

    def fk(self, q: Any) -> FloatArray:
        """``T_sb(q)``, shape (..., 4, 4)."""
        return compose(self.base, self.link_transforms(q), self.tool)

    def fk_all(self, q: Any) -> FloatArray:
        """Poses of frames {0}, {1}, …, {n} and the tool {b}: (..., n + 2, 4, 4)."""
        return compose_all(self.base, self.link_transforms(q), self.tool)

    # ------------------------------------------------------------------ export
    @property
    def is_plain_dh(self) -> bool:
        """True when every β is exactly 0 (the model is a modified DH table)."""
        return bool(np.all(self.beta == 0.0))

    def to_dhrobot(self) -> DHRobot:
        """The modified-DH `DHRobot` (only when every β is 0)."""
        if not self.is_plain_dh:
            raise KinchainError(
                f"rows {[i + 1 for i in range(self.dof) if self.beta[i] != 0]} have a Hayati beta; "
                "a DH table cannot hold it (use to_chain())"
            )
        return DHRobot(
            "modified",
            a=self.a,
            alpha=self.alpha,
            d=self.d,
            theta=self.theta,
            joint_types=self.joint_types,
            joint_names=self.joint_names,
            limits=self.limits,
            base=self.base,
            tool=self.tool,
            name=self.name,
        )

    def to_chain(self) -> Chain:
        """The exact PoE `Chain`: joint i moves about/along ẑ of frame {i}."""
        homes = self.fk_all(np.zeros(self.dof))
        S = np.empty((self.dof, 6))
        for i, t in enumerate(self.joint_types):
            unit = (
                np.array([0, 0, 1.0, 0, 0, 0])
                if t == "revolute"
                else np.array([0, 0, 0, 0, 0, 1.0])
            )
            S[i] = _adjoint(homes[i + 1]) @ unit
        return Chain.from_poe(
            S,
            homes[-1],
            joint_types=self.joint_types,
            joint_names=self.joint_names,
            limits=self.limits,
            link_homes=homes[1:-1],
            name=self.name,
        )

    def to_robot(self) -> DHRobot | Chain:
        """A `DHRobot` when every β is 0, otherwise the exact PoE `Chain`."""
        return self.to_dhrobot() if self.is_plain_dh else self.to_chain()


def check_joint_count(source: str, n: int, model: KinematicModel) -> None:
    """Refuse rows of `n` joint values (from `source`, a file or a table's name) for `model`
    when it has another number of joints."""
    if n != model.dof:
        raise KinchainError(f"{source}: {n} joint values per row, but {model.name!r} has {model.dof} joints")


def as_model(
    robot: Any,
    *,
    hayati: bool | Sequence[bool] | str = "auto",
    threshold: float = DEFAULT_HAYATI_THRESHOLD,
) -> KinematicModel:
    """A `KinematicModel` from a `KinematicModel`, `DHRobot`, `Chain`, built-in name or file.

    A `Chain` (PoE, URDF) is turned into modified DH by ``kinchain.kinematics.derive``.
    """
    if isinstance(robot, KinematicModel):
        return robot
    if isinstance(robot, (str,)) or hasattr(robot, "__fspath__"):
        from kinchain.loader import load_model

        robot = load_model(robot)
    if isinstance(robot, Chain):
        robot = derive_dh(robot, convention="modified").robot
    if not isinstance(robot, DHRobot):
        raise KinchainError(
            "expected `robot` to be a KinematicModel, DHRobot, Chain, name or file, "
            f"got {type(robot).__name__}"
        )
    return KinematicModel.from_dh(robot, hayati=hayati, threshold=threshold)
