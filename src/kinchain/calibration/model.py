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
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.derive import derive_dh, standard_to_modified
from kinchain.kinematics.dh import DHRobot
from kinchain.kinematics.hayati import HayatiRobot
from kinchain.lie.se3 import _exp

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
#: The fields of the table (`HayatiRobot`'s), in order.
_GEOMETRY = tuple(f.name for f in fields(HayatiRobot))



@dataclass(frozen=True, eq=False)
class KinematicModel(HayatiRobot):
    """A serial arm in modified DH with optional Hayati β per row, plus base and tool, as the
    calibration parameterises it.

    The geometry (the table, `fk`, `fk_all`, `link_transforms`, `to_chain`, `to_dhrobot`,
    `to_robot`) is `kinchain.kinematics.hayati.HayatiRobot`'s; this adds the parameters.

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
    parallel_threshold : float
        Hayati rows with ``|sin α_{i-1}| < sin(parallel_threshold)`` hold their ``d``.
    """

    parallel_threshold: float = DEFAULT_HAYATI_THRESHOLD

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
            hayati = tuple(
                i > 0 and abs(math.sin(float(robot.alpha[i]))) < math.sin(threshold)
                for i in range(n)
            )
        table = HayatiRobot.from_dh(robot, hayati=hayati)
        return cls(**{f: getattr(table, f) for f in _GEOMETRY}, parallel_threshold=threshold)

    # ------------------------------------------------------------------ properties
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

    def _layout(self) -> tuple[list[str], list[tuple[str, int]], tuple[Any, Any]]:
        """The parameter names and, for each row parameter (after the 12 of base and tool), its
        (field, row): fixed by the rows' Hayati flags, so computed once per model (the model is
        immutable; `updated` hands it on to the models it makes)."""
        got = self.__dict__.get("_param_layout")
        if got is None:
            names = [f"base.{c}" for c in FRAME_PARAMS] + [f"tool.{c}" for c in FRAME_PARAMS]
            slots = []
            for i in range(self.dof):
                for p in _JOINT_PARAMS:
                    if p == "beta" and not self.hayati[i]:
                        continue
                    names.append(f"{p}{i + 1}")
                    slots.append((p, i))
            # (and the slots as indices into the table stacked as _JOINT_PARAMS rows)
            index = (np.array([_JOINT_PARAMS.index(p) for p, _ in slots], dtype=int),
                     np.array([i for _, i in slots], dtype=int))
            got = (names, slots, index)
            object.__setattr__(self, "_param_layout", got)
        return got

    def param_names(self) -> list[str]:
        """Names of every parameter, in the order of `param_vector` (base, tool, rows)."""
        return list(self._layout()[0])

    def param_vector(self) -> FloatArray:
        """Current values: zeros for the base/tool corrections, then the row parameters."""
        rows, cols = self._layout()[2]
        table = np.stack([getattr(self, p) for p in _JOINT_PARAMS])
        return np.concatenate([np.zeros(12), table[rows, cols]])

    def updated(self, delta: FloatArray) -> KinematicModel:
        """The model after a step `delta` (in `param_vector` order): rows add, base/tool compose."""
        delta = np.asarray(delta, dtype=float)
        layout = self._layout()
        names, slots = layout[0], layout[1]
        if delta.shape != (len(names),):
            raise KinchainError(
                f"expected `delta` with shape ({len(names)},), got {delta.shape}"
            )
        cols = {p: np.array(getattr(self, p), copy=True) for p in _JOINT_PARAMS}
        for k, (p, i) in enumerate(slots, start=12):
            cols[p][i] += delta[k]
        E = _exp(delta[:12].reshape(2, 6))  # (the same numbers as one call each)
        base = self.base @ E[0]
        tool = self.tool @ E[1]
        return self._made(base=base, tool=tool, **cols)

    def _made(self, **changes: FloatArray) -> KinematicModel:
        """A copy with new values of the table (``a, alpha, beta, d, theta``: float arrays (n,))
        or of ``base`` and ``tool`` (rigid transforms (4, 4)) that the calibration computed
        itself from this checked model (a step, a registration): every field keeps its shape
        and kind, so the copy skips the constructor's checks (which cost more than a solver
        iteration's arithmetic; `replace` and the constructor still check). The arrays must be
        the caller's own (they become read-only); a non-finite one goes through `replace`,
        whose checks name it."""
        if not all(np.isfinite(v).all() for v in changes.values()):
            return self.replace(**changes)
        new = object.__new__(KinematicModel)
        for f in (*_GEOMETRY, "parallel_threshold"):
            object.__setattr__(new, f, getattr(self, f))
        for f, v in changes.items():
            assert f in ("a", "alpha", "beta", "d", "theta", "base", "tool") and v.dtype == np.float64
            v.setflags(write=False)
            object.__setattr__(new, f, v)
        object.__setattr__(new, "_param_layout", self._layout())  # (the same rows and Hayati flags)
        return new

    def replace(self, **changes: Any) -> KinematicModel:
        fields = {f: getattr(self, f) for f in (*_GEOMETRY, "parallel_threshold")}
        fields.update(changes)
        return KinematicModel(**fields)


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
    """A `KinematicModel` from a `KinematicModel`, `HayatiRobot` (a table with β, as a calibrated
    description loads with ``as_model=True``), `DHRobot`, `Chain`, built-in name or file.

    A `Chain` (PoE, URDF) is turned into modified DH by ``kinchain.kinematics.derive``; a
    `HayatiRobot` keeps its table and its β rows.
    """
    if isinstance(robot, KinematicModel):
        return robot
    if isinstance(robot, HayatiRobot):
        return KinematicModel(**{f: getattr(robot, f) for f in _GEOMETRY})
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
