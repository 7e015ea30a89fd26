"""Modified DH tables with Hayati's β: the geometry of a calibrated serial arm.

Each joint i (row i of a modified, Craig, DH table) has the link transform::

    T_{i-1,i}(q_i) = Rot(x, α_{i-1}) Trans(x, a_{i-1}) Rot(y, β_i) Trans(z, d_i) Rot(z, φ_i)

with ``φ_i = θ_i + q_i`` for a revolute joint (θ_i is the encoder offset) and ``d_i + q_i`` in
place of ``d_i`` for a prismatic one. ``β_i = 0`` is plain modified DH (Craig 1986, eq. 3.6).
Hayati's extra rotation about y (Hayati 1983; Hayati & Mirmirani 1985) keeps the parameters of
a row continuous where consecutive joint axes are (nearly) parallel and the common normal, hence
the DH ``d``, is ill defined. ``T_sb(q) = T_s0 T_01(q_1) ⋯ T_{n-1,n}(q_n) T_nb``. SI units.

This is the table as data (what a calibrated description file holds); the calibration's
parameterisation of it (parameter names and vector, steps) is
`kinchain.calibration.KinematicModel`, a subclass.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, check_array, check_transform, readonly_array
from kinchain.kinematics.chain import JOINT_TYPES, Chain
from kinchain.kinematics.dh import DHRobot, compose, compose_all, dh_chain

__all__ = ["HayatiRobot"]

#: The fields of a `HayatiRobot`, in order (a subclass adds its own after them).
_FIELDS = ("a", "alpha", "beta", "d", "theta", "hayati", "joint_types", "joint_names", "limits",
           "base", "tool", "name", "inertials", "compliance", "backlash", "gravity", "torque_smoothing",
           "markers", "measurement_frame", "marker_frame")


@dataclass(frozen=True, eq=False)
class HayatiRobot:
    """A serial arm in modified DH with Hayati's β on some rows, plus base and tool.

    Attributes
    ----------
    a, alpha, beta, d, theta : ndarray (n,)
        Row i: ``a_{i-1}, α_{i-1}, β_i, d_i, θ_i`` (m, rad). ``theta`` is the joint angle
        offset of a revolute joint (the encoder correction) and the constant angle of a
        prismatic one; ``d`` the constant offset (added to q for a prismatic joint).
    hayati : tuple of bool (n,)
        Rows that carry β (a ``beta`` column in a description); β of the other rows is 0.
    joint_types, joint_names, limits, base (T_s0), tool (T_nb), name
        As in `kinchain.DHRobot`.
    inertials : ndarray (n, 4) or None
        Row i: the mass (kg) and centre of mass (m, in frame {i}) of everything joint i moves
        rigidly (its link and what hangs on it), for `gravity_torques`.
    compliance, backlash : ndarray (n,) or None
        Joint deflection beyond geometry (`kinchain.kinematics.deflection`): the joint value
        the links follow is ``q + c τ(q) + b tanh(τ(q)/τ₀)`` (rad/N m, rad; revolute joints).
    gravity : ndarray (3,)
        Gravity in {s} (m/s²) for the torques; ``torque_smoothing`` is τ₀ (N m).
    markers : ndarray (K - 1, 3) or None
        Markers 2..K of a calibration's marker body in the measured frame (the tool frame {b}
        composed with `marker_frame`; m; marker 1 is that frame's origin), so that a calibrated
        table scores every marker of a session.
    measurement_frame : ndarray (4, 4) or None
        The measurement setup's extrinsic ``T_ms``: the robot's base frame {s} (the frame `base`
        is given in: the root of its URDF, or the chain's base link) in the frame the
        measurements were taken in (a motion-capture or tracker frame). None: the table carries
        no measurement setup (a description from before kinchain 0.x wrote it, or one written by
        hand), its `base` is then whatever frame the file was made in.
    marker_frame : ndarray (4, 4) or None
        The measured point or frame on the tool, ``T_bm``: where the marker (or the tracked
        target) sits in the tool frame {b}. A measurement-setup quantity like
        `measurement_frame`: `fk` and `to_chain` leave it out (the robot's own tool frame),
        `measurement_model` puts it in.

    Examples
    --------
    >>> import numpy as np
    >>> arm = HayatiRobot(a=[0, 1], alpha=[0, 0], beta=[0, 0.1], d=[0, 0], theta=[0, 0],
    ...                   hayati=(False, True), joint_types=("revolute",) * 2,
    ...                   joint_names=("j1", "j2"))
    >>> bool(np.allclose(arm.to_chain().fk([0.3, -0.2]), arm.fk([0.3, -0.2]), atol=1e-12))
    True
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
    inertials: FloatArray | None = None
    compliance: FloatArray | None = None
    backlash: FloatArray | None = None
    gravity: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    torque_smoothing: float = 0.5
    markers: FloatArray | None = None
    measurement_frame: FloatArray | None = None
    marker_frame: FloatArray | None = None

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
        for key in ("base", "tool", "measurement_frame", "marker_frame"):
            if getattr(self, key) is None and key in ("measurement_frame", "marker_frame"):
                continue
            T = check_transform(getattr(self, key), key)
            if T.shape != (4, 4):
                raise KinchainError(f"expected `{key}` with shape (4, 4), got {T.shape}")
            object.__setattr__(self, key, readonly_array(T))
        if self.inertials is not None:
            rows = check_array(self.inertials, "inertials", (4,))
            if rows.shape != (n, 4) or np.any(rows[:, 0] < 0):
                raise KinchainError(
                    f"expected `inertials` rows (mass >= 0, cx, cy, cz), shape ({n}, 4), got {rows.shape}"
                )
            object.__setattr__(self, "inertials", readonly_array(rows))
        for key in ("compliance", "backlash"):
            v = getattr(self, key)
            if v is None:
                continue
            v = check_array(v, key, ())
            if v.shape != (n,):
                raise KinchainError(f"expected `{key}` with shape ({n},), got {v.shape}")
            if np.any((v != 0) & (np.array(self.joint_types) != "revolute")):
                raise KinchainError(f"`{key}` is for revolute joints; a prismatic joint has a non-zero value")
            object.__setattr__(self, key, readonly_array(v))
        if (self.compliance is not None or self.backlash is not None) and self.inertials is None:
            raise KinchainError("joint compliance and backlash need the `inertials` for the gravity torques")
        g = check_array(self.gravity, "gravity", ())
        if g.shape != (3,):
            raise KinchainError(f"expected `gravity` with shape (3,), got {g.shape}")
        object.__setattr__(self, "gravity", readonly_array(g))
        if self.markers is not None:
            mk = check_array(self.markers, "markers", (3,))
            if mk.ndim != 2:
                raise KinchainError(f"expected `markers` with shape (K - 1, 3), got {mk.shape}")
            object.__setattr__(self, "markers", readonly_array(mk))
        if not (np.isfinite(self.torque_smoothing) and self.torque_smoothing > 0):
            raise KinchainError(f"expected `torque_smoothing` > 0 (N m), got {self.torque_smoothing}")

    def __repr__(self) -> str:
        kinds = "".join("R" if t == "revolute" else "P" for t in self.joint_types)
        hay = f", Hayati rows {self.hayati_rows}" if self.hayati_rows else ""
        return f"HayatiRobot({self.name!r}, {kinds}, modified DH{hay})"

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dh(cls, robot: DHRobot, *, hayati: bool | Sequence[bool] = False) -> HayatiRobot:
        """The table of a DH `robot` (a standard table is converted first, exactly, by
        `kinchain.kinematics.derive.standard_to_modified`) with β = 0, carried by the rows
        `hayati` (True/False for all rows, or one bool per row)."""
        if not isinstance(robot, DHRobot):
            raise KinchainError(f"expected `robot` to be a DHRobot, got {type(robot).__name__}")
        if robot.convention != "modified":
            from kinchain.kinematics.derive import standard_to_modified  # (imported on first use)

            robot = standard_to_modified(robot)
        n = robot.dof
        if isinstance(hayati, (bool, np.bool_)):
            flags = (bool(hayati),) * n
        else:
            flags = tuple(bool(h) for h in hayati)
            if len(flags) != n:
                raise KinchainError(f"expected {n} entries in `hayati`, got {len(flags)}")
        return cls(a=robot.a, alpha=robot.alpha, beta=np.zeros(n), d=robot.d, theta=robot.theta,
                   hayati=flags, joint_types=robot.joint_types, joint_names=robot.joint_names,
                   limits=robot.limits, base=robot.base, tool=robot.tool, name=robot.name)

    def replace(self, **changes: Any) -> HayatiRobot:
        """A copy with some fields changed (e.g. ``robot.replace(tool=T)``)."""
        fields = {f: getattr(self, f) for f in _FIELDS}
        fields.update(changes)
        return HayatiRobot(**fields)

    # ------------------------------------------------------------------ measurement setup
    @property
    def has_setup(self) -> bool:
        """Whether the table carries its measurement setup (`measurement_frame` or
        `marker_frame`) apart from the robot's geometry."""
        return self.measurement_frame is not None or self.marker_frame is not None

    def measurement_model(self) -> HayatiRobot:
        """The table as the measurements see it: base ``T_ms T_s0``, tool ``T_nb T_bm``, gravity
        turned into the measurement frame, no setup fields (the table itself when it has none).

        ``measurement_model().fk(q)`` is the pose of the measured frame in the measurement
        frame: what `kinchain.calibration.evaluate` compares with the measurements."""
        if not self.has_setup:
            return self
        E = np.eye(4) if self.measurement_frame is None else np.asarray(self.measurement_frame)
        mk = np.eye(4) if self.marker_frame is None else np.asarray(self.marker_frame)
        return self.replace(base=E @ self.base, tool=self.tool @ mk, gravity=E[:3, :3] @ self.gravity,
                            measurement_frame=None, marker_frame=None)

    def robot_frame(self, nominal_base: Any, nominal_tool: Any, *, root_measured: bool = False,
                    tip_measured: bool = False) -> HayatiRobot:
        """The table split into the robot's own geometry and the measurement setup.

        A table fitted to external measurements (motion capture, a tracker) has the base
        ``T_m0`` (frame {0} in the measurement frame {m}) and the tool ``T_nm`` (the measured
        marker or target in frame {n}). The six parameters of the base cannot be told apart
        from where {m} stands, and a marker's offset is not the robot's tool: by default the
        robot keeps its nominal base ``B₀ = T_s0`` and tool ``T₀ = T_nb`` and the rest becomes
        the setup::

            measurement_frame = T_m0 B₀⁻¹   (T_ms, the robot's base frame in {m})
            marker_frame      = T₀⁻¹ T_nm   (T_bm, the marker in the tool frame)

        so that ``measurement_frame · fk(q) · marker_frame`` is the fitted model exactly, and
        `fk` moves the robot's links only by the calibrated change of the joint rows.

        Parameters
        ----------
        nominal_base, nominal_tool : (4, 4)
            ``T_s0`` and ``T_nb`` of the nominal table the calibration started from.
        root_measured : bool
            The measurements are in the robot's base frame {s} itself (no registration): the
            base correction is then the robot's geometry and stays in `base`
            (``measurement_frame`` = identity).
        tip_measured : bool
            The measured point or frame is the tool frame itself (a probe at the calibrated
            tool centre point): the tool correction is geometry (``marker_frame`` = identity).

        Returns
        -------
        HayatiRobot
            The same type (a `kinchain.calibration.KinematicModel` stays one).
        """
        if self.has_setup:
            raise KinchainError(
                f"{self.name!r} is split already (it has a measurement_frame or marker_frame); "
                "measurement_model() gives the table in the measurement frame"
            )
        B0 = check_transform(nominal_base, "nominal_base")
        T0 = check_transform(nominal_tool, "nominal_tool")
        for key, T in (("nominal_base", B0), ("nominal_tool", T0)):
            if T.shape != (4, 4):
                raise KinchainError(f"expected `{key}` with shape (4, 4), got {T.shape}")
        base = np.asarray(self.base) if root_measured else B0
        tool = np.asarray(self.tool) if tip_measured else T0
        E = np.asarray(self.base) @ np.linalg.inv(base)
        mk = np.linalg.inv(tool) @ np.asarray(self.tool)
        if root_measured:
            E = np.eye(4)
        if tip_measured:
            mk = np.eye(4)
        E[3], mk[3] = (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0)
        return self.replace(base=base, tool=tool, gravity=E[:3, :3].T @ self.gravity,
                            measurement_frame=E, marker_frame=mk)

    # ------------------------------------------------------------------ properties
    @property
    def dof(self) -> int:
        return int(self.a.shape[0])

    @property
    def hayati_rows(self) -> list[int]:
        """1-based rows that carry Hayati's β."""
        return [i + 1 for i, h in enumerate(self.hayati) if h]

    @property
    def is_plain_dh(self) -> bool:
        """True when every β is exactly 0 (the table is a modified DH table)."""
        return bool(np.all(self.beta == 0.0))

    # ------------------------------------------------------------------ kinematics
    def _row_constants(self) -> dict[str, Any]:
        """What `link_transforms` needs of the table alone (the trigonometry of α and β and
        their products), computed once: the table is immutable."""
        got = self.__dict__.get("_rows")
        if got is None:
            prism = np.array([t == "prismatic" for t in self.joint_types])
            ca, sa = np.cos(self.alpha), np.sin(self.alpha)
            cb, sb = np.cos(self.beta), np.sin(self.beta)
            got = {
                "prism": prism, "any_prism": bool(prism.any()), "d0": self.d + 0.0,
                "ca": ca, "sa": sa, "cb": cb, "sb": sb, "ncb": -cb, "sasb": sa * sb, "nsasb": -sa * sb,
                "nsacb": -sa * cb, "ncasb": -ca * sb, "casb": ca * sb, "cacb": ca * cb,
            }
            object.__setattr__(self, "_rows", got)
        return got

    def link_transforms(self, q: Any) -> FloatArray:
        """``T_{i-1,i}(q_i)`` of every row, shape (..., n, 4, 4)."""
        q = check_array(q, "q", (self.dof,))
        k = self._row_constants()
        if k["any_prism"]:
            phi = self.theta + np.where(k["prism"], 0.0, q)
            d = self.d + np.where(k["prism"], q, 0.0)
        else:  # (the same numbers: d + 0 is d0, θ + q is φ)
            phi = self.theta + q
            d = k["d0"]
        c, s = np.cos(phi), np.sin(phi)
        ca, sa, sb = k["ca"], k["sa"], k["sb"]
        # Rot(x, α) Trans(x, a) Rot(y, β) Trans(z, d) Rot(z, φ), multiplied out (the row
        # constants, of shape (n,), broadcast over the batch).
        T = np.zeros((*phi.shape, 4, 4))
        T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = k["cb"] * c, k["ncb"] * s, sb, self.a + sb * d
        T[..., 1, 0] = k["sasb"] * c + ca * s
        T[..., 1, 1] = k["nsasb"] * s + ca * c
        T[..., 1, 2] = k["nsacb"]
        T[..., 1, 3] = k["nsacb"] * d
        T[..., 2, 0] = k["ncasb"] * c + sa * s
        T[..., 2, 1] = k["casb"] * s + sa * c
        T[..., 2, 2] = k["cacb"]
        T[..., 2, 3] = k["cacb"] * d
        T[..., 3, 3] = 1.0
        return T

    def fk(self, q: Any) -> FloatArray:
        """``T_sb(q)``, shape (..., 4, 4)."""
        return compose(self.base, self.link_transforms(q), self.tool)

    def fk_all(self, q: Any) -> FloatArray:
        """Poses of frames {0}, {1}, …, {n} and the tool {b}: (..., n + 2, 4, 4)."""
        return compose_all(self.base, self.link_transforms(q), self.tool)

    # ------------------------------------------------------------------ export
    def to_dhrobot(self) -> DHRobot:
        """The modified-DH `DHRobot` (only when every β is 0)."""
        if not self.is_plain_dh:
            raise KinchainError(
                f"rows {[i + 1 for i in range(self.dof) if self.beta[i] != 0]} have a Hayati beta; "
                "a DH table cannot hold it (use to_chain())"
            )
        return DHRobot("modified", a=self.a, alpha=self.alpha, d=self.d, theta=self.theta,
                       joint_types=self.joint_types, joint_names=self.joint_names, limits=self.limits,
                       base=self.base, tool=self.tool, name=self.name)

    def to_chain(self) -> Chain:
        """The exact PoE `Chain`: joint i moves about/along ẑ of frame {i}; its frames are those
        of `DHRobot.to_chain` (``frame0`` at ``T_s0``, ``frame1`` … ``frame<n>``, ``tool``)."""
        rows = None
        if self.inertials is not None:  # frame0, frame1 … frame<n>, tool
            rows = np.concatenate([np.zeros((1, 4)), self.inertials, np.zeros((1, 4))])
        return dh_chain(self.fk_all(np.zeros(self.dof)), "modified", self.joint_types, self.joint_names,
                        self.limits, self.name, inertials=rows)

    @property
    def has_deflection(self) -> bool:
        """Whether the table carries compliance or backlash (see `effective_q`)."""
        return self.compliance is not None or self.backlash is not None

    def gravity_torques(self, q: Any, payload: Any = None) -> FloatArray:
        """Static gravity torques (..., n) of the `inertials` at q (see `kinchain.Chain.gravity_torques`)."""
        if self.inertials is None:
            raise KinchainError(f"{self.name!r} carries no inertials, which gravity torques need")
        return self.to_chain().gravity_torques(q, gravity=self.gravity, payload=payload)

    def effective_q(self, q: Any, payload: Any = None, torque: Any = None) -> FloatArray:
        """The joint values the links follow: ``q + c τ(q) + b tanh(τ(q)/τ₀)`` (q itself without
        compliance and backlash); τ the gravity torques at the encoder values q, with an
        optional payload, or the measured joint torques `torque` (..., n) where given."""
        from kinchain.kinematics.deflection import deflection

        q = np.asarray(q, dtype=float)
        if not self.has_deflection:
            return q
        zero = np.zeros(self.dof)
        c = zero if self.compliance is None else self.compliance
        b = zero if self.backlash is None else self.backlash
        tau = self.gravity_torques(q, payload) if torque is None else np.asarray(torque, dtype=float)
        return q + deflection(tau, c, b, self.torque_smoothing)

    def to_robot(self) -> DHRobot | Chain:
        """A `DHRobot` when every β is 0, otherwise the exact PoE `Chain`."""
        return self.to_dhrobot() if self.is_plain_dh else self.to_chain()
