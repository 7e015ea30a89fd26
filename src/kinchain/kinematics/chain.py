"""`Chain`: the one model of a serial (open-chain) manipulator that every route converts into.

Conventions: the chain lives in the space (base) frame {s}. Each moving joint i has a space
screw axis ``S_i = [ω; v]`` at the home configuration (row i of ``screws``, shape (n, 6));
revolute joints have ``|ω| = 1``, prismatic joints ``ω = 0, |v| = 1``. Named frames (links,
the tool) have home poses ``T_sf(0)`` and are moved by the joints that precede them; the last
frame is the end-effector {b}, whose home pose is ``M = T_sb(0)``. Joint coordinates ``q``
(..., dof) map to joint values ``θ = coupling @ q + coupling_offset`` (the identity unless the
chain has mimic joints). Units: m and rad.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import (
    FloatArray,
    KinchainError,
    check_array,
    check_limits,
    check_transform,
    did_you_mean,
    readonly_array,
)
from kinchain.kinematics import _fast, autodiff, derivatives, gravity, poe
from kinchain.kinematics._chunks import over_batch
from kinchain.lie.se3 import _adjoint_rows, _foot, _inv, _screw_line

__all__ = ["JOINT_TYPES", "Chain"]

_gravity_torques = gravity.gravity_torques  # the method's parameter `gravity` shadows the module

JOINT_TYPES = ("revolute", "prismatic")



@dataclass(frozen=True, eq=False)
class Chain:
    """A serial kinematic chain in product-of-exponentials form.

    Build one with `Chain.from_poe`, `kinchain.DHRobot.to_chain`, `kinchain.load` or a URDF;
    the fields are validated on construction and stored read-only.

    Attributes
    ----------
    screws : ndarray, shape (n, 6)
        Space screw axes ``S_i = [ω; v]`` at θ = 0, one row per moving joint.
    frame_homes : ndarray, shape (k, 4, 4)
        Home poses ``T_sf(0)`` of the named frames; the last one is the end-effector,
        ``M = T_sb(0)``.
    frame_joints : tuple of int, length k
        Frame j is moved by joints ``0 .. frame_joints[j] - 1`` (non-decreasing; the last
        frame is moved by all n joints).
    frame_names, joint_names, joint_types : tuple of str
    limits : ndarray, shape (n, 2), or None
        Lower and upper limit of each joint value (±inf where unbounded).
    coupling : ndarray, shape (n, dof), or None
        ``θ = coupling @ q + coupling_offset``; None is the identity (dof = n).
    coupling_offset : ndarray, shape (n,), or None
    coordinate_joints : tuple of int, length dof, or None
        With a coupling: the joint whose value each coordinate of q is (its row of
        ``coupling`` is that coordinate's unit row, its offset 0). None: the first such joint
        (ambiguous only when a mimic with multiplier 1 and offset 0 precedes its reference).
    name : str
    inertials : ndarray, shape (k, 4), or None
        Lumped masses for `gravity_torques`: row f is ``(m, cx, cy, cz)``, the mass (kg) of
        everything rigidly attached to frame f (the link, links fixed to it, and subtrees of
        the robot that hang off it with their own joints at zero) and its centre of mass in
        frame f's coordinates (m); frames of one rigid body share it out as the loader likes
        (only the sum per body counts). A row of NaN marks a mass that is not known (an MJCF
        body with mesh geoms and no ``<inertial>``). None: no inertials (a kinematic model).
        Rows of frames that no joint moves cause no joint torque. See ``docs/gravity.md``.
    """

    screws: FloatArray
    frame_homes: FloatArray
    frame_joints: tuple[int, ...]
    frame_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    limits: FloatArray | None = None
    coupling: FloatArray | None = None
    coupling_offset: FloatArray | None = None
    name: str = "chain"
    coordinate_joints: tuple[int, ...] | None = None
    inertials: FloatArray | None = None
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        S = check_array(self.screws, "screws", (None, 6), batch=False)
        n = S.shape[0]
        object.__setattr__(self, "screws", readonly_array(S))
        Ts = check_transform(self.frame_homes, "frame_homes")
        if Ts.ndim != 3 or Ts.shape[0] < 1:
            raise KinchainError(f"expected `frame_homes` with shape (k, 4, 4), k >= 1, got {Ts.shape}")
        object.__setattr__(self, "frame_homes", readonly_array(Ts))
        k = Ts.shape[0]
        fj = tuple(int(j) for j in self.frame_joints)
        ordered = all(a <= b for a, b in itertools.pairwise(fj))
        if len(fj) != k or any(j < 0 or j > n for j in fj) or not ordered or fj[-1] != n:
            raise KinchainError(
                f"expected `frame_joints` to be {k} non-decreasing counts in 0..{n} ending in {n}, got {fj}"
            )
        object.__setattr__(self, "frame_joints", fj)
        for attr, length in (("frame_names", k), ("joint_names", n), ("joint_types", n)):
            vals = tuple(str(v) for v in getattr(self, attr))
            if len(vals) != length:
                raise KinchainError(f"expected `{attr}` to have {length} entries, got {len(vals)}")
            if attr != "joint_types" and len(set(vals)) != len(vals):
                dup = sorted({v for v in vals if vals.count(v) > 1})
                raise KinchainError(f"expected unique `{attr}`, got duplicates {dup}")
            object.__setattr__(self, attr, vals)
        for i, (t, s) in enumerate(zip(self.joint_types, S, strict=True)):
            name = self.joint_names[i]
            if t not in JOINT_TYPES:
                raise KinchainError(f"joint {name!r}: expected type in {JOINT_TYPES}, got {t!r}")
            w, v = np.linalg.norm(s[:3]), np.linalg.norm(s[3:])
            if t == "revolute" and abs(w - 1.0) > 1e-9:
                raise KinchainError(f"joint {name!r}: expected a revolute screw with |ω| = 1, got |ω| = {w:.12g}")
            if t == "prismatic" and (w > 1e-12 or abs(v - 1.0) > 1e-9):
                raise KinchainError(
                    f"joint {name!r}: expected a prismatic screw with ω = 0 and |v| = 1, "
                    f"got |ω| = {w:.3g}, |v| = {v:.12g}"
                )
        if self.limits is not None:
            object.__setattr__(self, "limits", readonly_array(check_limits(self.limits, n)))
        if self.coupling is not None:
            A = check_array(self.coupling, "coupling", (None,))
            if A.ndim != 2 or A.shape[0] != n:
                raise KinchainError(f"expected `coupling` with shape ({n}, dof), got {A.shape}")
            object.__setattr__(self, "coupling", readonly_array(A))
            off = np.zeros(n) if self.coupling_offset is None else self.coupling_offset
            off = check_array(off, "coupling_offset", (n,))
            object.__setattr__(self, "coupling_offset", readonly_array(off))
        elif self.coupling_offset is not None:
            raise KinchainError("`coupling_offset` given without `coupling`")
        if self.coordinate_joints is not None:
            if self.coupling is None:
                raise KinchainError("`coordinate_joints` given without `coupling`")
            idx = tuple(int(i) for i in self.coordinate_joints)
            rows, offsets = self.coupling, self.coupling_offset
            assert offsets is not None  # set with the coupling above
            dof = rows.shape[1]

            def carries(c: int, i: int) -> bool:
                return 0 <= i < n and np.array_equal(rows[i], np.eye(dof)[c]) and offsets[i] == 0

            if len(idx) != dof or not all(carries(c, i) for c, i in enumerate(idx)):
                raise KinchainError(
                    f"expected `coordinate_joints` to name, for each of the {dof} coordinates, a joint "
                    f"whose coupling row is that coordinate's unit row with offset 0, got {idx}"
                )
            object.__setattr__(self, "coordinate_joints", idx)
        if self.inertials is not None:
            object.__setattr__(self, "inertials", readonly_array(gravity.check_inertials(self.inertials, k)))

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_poe(
        cls,
        screws: ArrayLike,
        M: ArrayLike,
        *,
        joint_types: Sequence[str] | None = None,
        joint_names: Sequence[str] | None = None,
        limits: ArrayLike | None = None,
        link_homes: ArrayLike | None = None,
        name: str = "chain",
        inertials: ArrayLike | None = None,
    ) -> Chain:
        """Chain from space screws ``S`` (n, 6) and home pose ``M`` (4, 4).

        Joint types default to revolute where ``ω ≠ 0`` and prismatic where ``ω = 0``. Rows
        are normalised (a revolute row by ``|ω|``, a prismatic one by ``|v|``), so that joint
        values stay radians and metres, with a `UserWarning` where the norm was not 1 (to 1e-9).
        `link_homes` (n, 4, 4) gives the home pose of the link
        frame after each joint; by default link frame i sits on joint axis i at the point
        nearest the previous frame's origin (a prismatic joint, which has no line, keeps the
        previous origin), with the orientation of {s}. `inertials` (n, 4) gives, per link,
        ``(m, cx, cy, cz)``: its mass (kg) and centre of mass in its link frame (m), for
        `gravity_torques` (the base and the tool frame get none).

        Examples
        --------
        >>> import numpy as np
        >>> c = Chain.from_poe([[0, 0, 1, 0, 0, 0]], np.eye(4), name="turntable")
        >>> c.dof, c.joint_types
        (1, ('revolute',))
        """
        S = check_array(screws, "screws", (None, 6), batch=False)
        M = check_transform(M, "M", batch=False)
        n = S.shape[0]
        wn = np.linalg.norm(S[:, :3], axis=1)
        vn = np.linalg.norm(S[:, 3:], axis=1)
        if joint_types is None:
            joint_types = ["revolute" if w > 1e-12 else "prismatic" for w in wn]
        joint_types = list(joint_types)
        if len(joint_types) != n:
            raise KinchainError(f"expected `joint_types` to have {n} entries, got {len(joint_types)}")
        names = list(joint_names) if joint_names is not None else [f"joint{i + 1}" for i in range(n)]
        if len(names) != n:
            raise KinchainError(f"expected `joint_names` to have {n} entries, got {len(names)}")
        S = S.copy()
        for i, t in enumerate(joint_types):
            if t not in JOINT_TYPES:
                raise KinchainError(f"joint {names[i]!r}: expected type in {JOINT_TYPES}, got {t!r}")
            scale = wn[i] if t == "revolute" else vn[i]
            if scale < 1e-12:
                part = "ω" if t == "revolute" else "v"
                raise KinchainError(
                    f"joint {names[i]!r}: expected a non-zero {part} in the screw axis of a {t} "
                    f"joint, got {S[i].tolist()}"
                )
            if abs(scale - 1.0) > 1e-9:  # not rounding: say so, as the URDF loader does for <axis>
                part = "|ω|" if t == "revolute" else "|v|"
                warnings.warn(
                    f"joint {names[i]!r}: screw axis {S[i].tolist()} normalised to {part} = 1 "
                    f"(was {scale:.6g}), so that its joint value is in {'rad' if t == 'revolute' else 'm'}",
                    UserWarning,
                    stacklevel=2,
                )
            if abs(scale - 1.0) > 1e-14:  # leave unit rows bit-for-bit (exact save/load)
                S[i] /= scale
        if link_homes is None:
            link_homes = _default_link_frames(S, joint_types)
        L = check_transform(link_homes, "link_homes")
        if L.shape != (n, 4, 4):
            raise KinchainError(f"expected `link_homes` with shape ({n}, 4, 4), got {L.shape}")
        homes = np.concatenate([np.eye(4)[None], L, M[None]], axis=0)
        fnames = ["base", *[f"link{i + 1}" for i in range(n)], "tool"]
        rows = None
        if inertials is not None:
            per_link = check_array(inertials, "inertials", (n, 4), finite=False, batch=False)
            rows = np.concatenate([np.zeros((1, 4)), per_link, np.zeros((1, 4))], axis=0)
        return cls(
            screws=S,
            frame_homes=homes,
            frame_joints=tuple([0, *range(1, n + 1), n]),
            frame_names=tuple(fnames),
            joint_names=tuple(names),
            joint_types=tuple(joint_types),
            limits=cast("FloatArray | None", limits),  # checked by __post_init__
            name=name,
            inertials=rows,
        )

    # ---------------------------------------------------------------- derived quantities
    @property
    def n_joints(self) -> int:
        """Number of moving joints n (mimic joints included)."""
        return int(self.screws.shape[0])

    @property
    def dof(self) -> int:
        """Number of joint coordinates q (actuated joints; mimic joints excluded)."""
        return self.n_joints if self.coupling is None else int(self.coupling.shape[1])

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """Names of the coordinates of q: the joint names, less the mimic joints."""
        if self.coupling is None:
            return self.joint_names
        if self.coordinate_joints is not None:
            return tuple(self.joint_names[i] for i in self.coordinate_joints)
        assert self.coupling_offset is not None
        unit_rows = np.all(self.coupling[:, None, :] == np.eye(self.dof)[None], axis=2) & (
            self.coupling_offset[:, None] == 0
        )
        idx = [int(np.flatnonzero(unit_rows[:, j])[0]) for j in range(self.dof)]
        return tuple(self.joint_names[i] for i in idx)

    @property
    def home(self) -> FloatArray:
        """Home pose of the end-effector, ``M = T_sb(0)``, shape (4, 4)."""
        return self.frame_homes[-1]

    @property
    def body_screws(self) -> FloatArray:
        """Body screw axes ``B_i = [Ad_{M⁻¹}] S_i``, shape (n, 6) (derived, cached)."""
        if "B" not in self._cache:
            self._cache["B"] = readonly_array(poe.body_screws(self.screws, self.home))
        return self._cache["B"]

    @property
    def coordinate_limits(self) -> FloatArray | None:
        """Limits (dof, 2) of the coordinates q, or None."""
        if self.limits is None:
            return None
        if self.coupling is None:
            return self.limits
        names = self.coordinate_names
        return self.limits[[self.joint_names.index(c) for c in names]]

    def joint_index(self, joint: str | int) -> int:
        """Index of a joint (by name, or a negative/positive integer index) in `joint_names`;
        an unknown name is refused with the closest names as suggestions."""
        if isinstance(joint, (int, np.integer)):
            n = self.n_joints
            if not -n <= int(joint) < n:
                raise KinchainError(f"joint index {joint} out of range for {n} joints")
            return int(joint) % n
        if joint not in self.joint_names:
            raise KinchainError(
                f"unknown joint {joint!r}{did_you_mean(joint, self.joint_names)} in chain "
                f"{self.name!r}; joints are {list(self.joint_names)}"
            )
        return self.joint_names.index(joint)

    def frame_index(self, frame: str | int) -> int:
        """Index of a named frame (or a negative/positive integer index) in `frame_names`."""
        if isinstance(frame, (int, np.integer)):
            k = len(self.frame_names)
            if not -k <= int(frame) < k:
                raise KinchainError(f"frame index {frame} out of range for {k} frames")
            return int(frame) % k
        if frame not in self.frame_names:
            raise KinchainError(
                f"unknown frame {frame!r}{did_you_mean(frame, self.frame_names)} in chain "
                f"{self.name!r}; frames are {list(self.frame_names)}"
            )
        return self.frame_names.index(frame)

    # ---------------------------------------------------------------- kinematics
    def joint_values(self, q: ArrayLike) -> FloatArray:
        """Joint values θ (..., n) from coordinates q (..., dof), checking q's shape."""
        q = check_array(q, "q", (self.dof,))
        if self.coupling is None:
            return q
        return q @ self.coupling.T.astype(q.dtype) + self.coupling_offset.astype(q.dtype)  # type: ignore[union-attr]

    def fk(
        self,
        q: ArrayLike,
        *,
        method: Literal["space", "body"] = "space",
        frame: str | int | None = None,
        backend: str | None = None,
    ) -> FloatArray:
        """Pose ``T_sf(q)`` (..., 4, 4) of the end-effector (default) or of a named frame.

        `method` picks the space-form PoE ``e^[S1]θ1 ⋯ e^[Sn]θn M`` or the body form
        ``M e^[B1]θ1 ⋯ e^[Bn]θn``; both give the same pose (to ~1e-15). With the default
        `method` the compiled kernels serve the call when they are built (`backend`: None for
        the default set by ``KINCHAIN_BACKEND`` / `kinchain.set_backend`, or 'auto', 'fast',
        'numpy'; see ``docs/speed.md``); they agree with the numpy path to ~1e-15.

        A torch tensor or JAX array q gives a tensor of its kind, dtype and device, in the
        autodiff graph (see `kinchain.kinematics.autodiff` and ``docs/autodiff.md``).

        Examples
        --------
        >>> import kinchain
        >>> ur5 = kinchain.load("ur5")
        >>> T = ur5.fk([0, -np.pi / 2, 0, 0, np.pi / 2, 0])
        >>> np.round(T, 6) + 0.0
        array([[ 0.   , -1.   ,  0.   ,  0.095],
               [ 1.   ,  0.   ,  0.   ,  0.109],
               [ 0.   ,  0.   ,  1.   ,  0.988],
               [ 0.   ,  0.   ,  0.   ,  1.   ]])
        """
        if method not in ("space", "body"):
            raise KinchainError(f"expected `method` to be 'space' or 'body', got {method!r}")
        j = len(self.frame_names) - 1 if frame is None else self.frame_index(frame)
        if type(q) is not np.ndarray and autodiff.is_tensor(q):  # before any numpy work (compile)
            return autodiff.chain_call(self, "fk", q, j, "space", backend)
        if method == "space":
            out = _fast.compiled(self, backend, _fast.MODE_FK, j, q)
            if out is not None:
                return out
        else:
            _fast.check_backend(backend)
        theta = self.joint_values(q)
        n = self.n_joints
        if frame is not None:
            m = self.frame_joints[j]
            return over_batch(lambda t: poe.fk_space(self.screws[:m], self.frame_homes[j], t[..., :m]), theta, n)
        if method == "body":
            return over_batch(lambda t: poe.fk_body(self.body_screws, self.home, t), theta, n)
        return over_batch(lambda t: poe.fk_space(self.screws, self.home, t), theta, n)

    def fk_all(self, q: ArrayLike, *, backend: str | None = None) -> FloatArray:
        """Poses of every named frame, shape (..., k, 4, 4), in the order of `frame_names`
        (`backend` as in `fk`)."""
        if type(q) is not np.ndarray and autodiff.is_tensor(q):
            return autodiff.chain_call(self, "fk_all", q, 0, "space", backend)
        out = _fast.compiled(self, backend, _fast.MODE_ALL, 0, q)
        if out is not None:
            return out
        return over_batch(self._fk_all_numpy, self.joint_values(q), self.n_joints)

    def _fk_all_numpy(self, theta: FloatArray) -> FloatArray:
        E = poe.joint_exponentials(self.screws, theta)
        batch = theta.shape[:-1]
        out = np.empty((*batch, len(self.frame_names), 4, 4), dtype=theta.dtype)
        P = np.broadcast_to(np.eye(4, dtype=theta.dtype), (*batch, 4, 4))
        done = 0
        for j, m in enumerate(self.frame_joints):
            while done < m:
                P = P @ E[..., done, :, :]
                done += 1
            out[..., j, :, :] = P @ self.frame_homes[j]
        return out

    def jacobian(
        self,
        q: Any,
        frame: str | int | None = None,
        *,
        kind: Literal["space", "body", "world"] | None = None,
        backend: str | None = None,
    ) -> FloatArray:
        """Jacobian (..., 6, dof) of the end-effector (default) or of a named `frame`.

        `kind` 'space' (default): ``V_s = J_s q̇``, the spatial twist ``[ω_s; v_s]``; 'body':
        ``V_b = J_b q̇``, the twist in the frame's own axes (pinocchio's LOCAL); 'world':
        ``[ω_s; ṗ_f]``, world-aligned axes at the frame's origin (pinocchio's
        LOCAL_WORLD_ALIGNED, RTB's ``jacob0``). Columns of joints after the frame are zero.
        With mimic joints the column of a mimicking joint is added to its reference's column
        times the multiplier (``J_q = J_θ @ coupling``). `backend` as in `fk`; tensors as in
        `fk`. The old spelling ``jacobian(q, "body")`` / ``frame="space"`` (the kind) still
        works for one release with a `FutureWarning`.
        """
        if frame is None and kind is None:
            j, how = len(self.frame_names) - 1, "space"
        else:
            j, how = self._jacobian_args(frame, kind)
        if type(q) is not np.ndarray and autodiff.is_tensor(q):
            return autodiff.chain_call(self, "jacobian", q, j, how, backend)
        return self._jacobian_np(q, j, how, backend)

    def _jacobian_args(self, frame: str | int | None, kind: str | None) -> tuple[int, str]:
        if isinstance(frame, str) and frame in ("space", "body") and frame not in self.frame_names:
            if kind is not None and kind != frame:
                raise KinchainError(f"expected `kind` only, got frame={frame!r} (the old spelling) and kind={kind!r}")
            warnings.warn(
                f"jacobian(q, frame={frame!r}) is deprecated: `frame` names a frame of the chain "
                f"now; write jacobian(q, kind={frame!r})",
                FutureWarning,
                stacklevel=3,
            )
            frame, kind = None, frame
        kind = derivatives.check_kind("space" if kind is None else kind)
        j = len(self.frame_names) - 1 if frame is None else self.frame_index(frame)
        return j, kind

    def _jacobian_np(self, q: Any, j: int, kind: str, backend: str | None) -> FloatArray:
        """`jacobian` of frame index j on numpy-like q (the numpy and compiled paths)."""
        if kind == "world":  # any frame, in one kernel pass (the coupling included)
            J = _fast.compiled(self, backend, _fast.MODE_JW, j, q)
            if J is not None:
                return J
        if j == len(self.frame_names) - 1 and kind != "world":
            J = _fast.compiled(self, backend, _fast.MODE_JS if kind == "space" else _fast.MODE_JB, 0, q)
            if J is not None:
                return J
            theta = self.joint_values(q)
            if kind == "space":
                J = over_batch(lambda t: poe.jacobian_space(self.screws, t), theta, self.n_joints)
            else:
                J = over_batch(lambda t: poe.jacobian_body(self.body_screws, t), theta, self.n_joints)
        else:
            J, _ = self._space_jacobian_theta(q, backend, self.frame_joints[j])
            if kind == "world":
                J = derivatives.shift_to_world(J, self.fk(q, frame=j, backend=backend)[..., :3, 3])
            elif kind != "space":
                J = derivatives.space_to_kind(J, self.fk(q, frame=j, backend=backend), kind)
        if self.coupling is not None:
            J = J @ self.coupling.astype(J.dtype)
        return J

    def _space_jacobian_theta(
        self, q: Any, backend: str | None, m: int | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Space Jacobian in the joint values θ (..., 6, n), columns from m on zeroed, and θ."""
        theta = self.joint_values(q)
        plain = self
        if self.coupling is not None:
            plain = self._cache.get("uncoupled")  # type: ignore[assignment]
            if plain is None:
                plain = self._replace(coupling=None, coupling_offset=None)
                self._cache["uncoupled"] = plain
        J = _fast.compiled(plain, backend, _fast.MODE_JS, 0, theta)
        if J is None:
            J = poe.jacobian_space(self.screws, theta)
        if m is not None and m < self.n_joints:
            J[..., m:] = 0.0
        return J, theta

    def _derivative_args(self, q: Any, frame: str | int | None, kind: str, what: str) -> tuple[int, str]:
        if autodiff.is_tensor(q):
            raise KinchainError(
                f"{what} takes numpy arrays; for tensors differentiate `jacobian` with autodiff "
                "(torch.func.jacfwd, jax.jacfwd)"
            )
        return len(self.frame_names) - 1 if frame is None else self.frame_index(frame), derivatives.check_kind(kind)

    def hessian(
        self,
        q: Any,
        frame: str | int | None = None,
        *,
        kind: Literal["space", "body", "world"] = "space",
        backend: str | None = None,
    ) -> FloatArray:
        """Kinematic Hessian ``H[..., :, i, j] = ∂J_i/∂q_j`` (..., 6, dof, dof) of the `kind`
        Jacobian of `frame` (as `jacobian`); closed forms in `kinchain.kinematics.derivatives`,
        on the compiled space Jacobian, in the compiled kernels (`backend` as in `fk`; 'numpy'
        for the vectorised numpy reference). Tensors: `kinchain.kinematics.autodiff.hessian`.
        """
        if autodiff.is_tensor(q):  # the array-API twin, differentiable
            return autodiff.hessian(self, q, frame=frame, kind=kind)
        j, how = self._derivative_args(q, frame, kind, "hessian")
        J, _ = self._space_jacobian_theta(q, backend, self.frame_joints[j])
        T = self.fk(q, frame=j, backend=backend)
        H = derivatives.hessian_from_space(J, T, how, backend)
        return derivatives.couple_hessian(H, self.coupling)

    def jacobian_dot(
        self,
        q: Any,
        qdot: Any,
        frame: str | int | None = None,
        *,
        kind: Literal["space", "body", "world"] = "space",
        backend: str | None = None,
    ) -> FloatArray:
        """Time derivative ``J̇(q, q̇) = Σ_j ∂J/∂q_j q̇_j`` (..., 6, dof) of the `kind` Jacobian
        of `frame` (as `jacobian`), so that the frame's acceleration is ``J q̈ + J̇ q̇``.
        Tensors: `kinchain.kinematics.autodiff.jacobian_dot`."""
        if autodiff.is_tensor(q, qdot):
            return autodiff.jacobian_dot(self, q, qdot, frame=frame, kind=kind)
        j, how = self._derivative_args(q, frame, kind, "jacobian_dot")
        q = check_array(q, "q", (self.dof,))
        qd = check_array(qdot, "qdot", (self.dof,), dtype=q.dtype)
        if q.shape != qd.shape:  # q and q̇ broadcast against each other
            try:
                shape = np.broadcast_shapes(q.shape, qd.shape)
            except ValueError:
                raise KinchainError(
                    f"expected `qdot` with a batch shape that broadcasts with q's {q.shape[:-1]}, "
                    f"got {qd.shape}"
                ) from None
            q, qd = np.broadcast_to(q, shape), np.broadcast_to(qd, shape)
        J, _ = self._space_jacobian_theta(q, backend, self.frame_joints[j])
        if self.coupling is not None:
            qd = qd @ self.coupling.T.astype(qd.dtype)
        T = self.fk(q, frame=j, backend=backend)
        D = derivatives.jdot_from_space(J, T, qd, how, backend)
        if self.coupling is not None:
            D = D @ self.coupling.astype(D.dtype)
        return D

    def analytic_jacobian(
        self,
        q: Any,
        rep: str = "quat",
        *,
        seq: str | None = None,
        frame: str | int | None = None,
        return_singular: bool = False,
        backend: str | None = None,
    ) -> Any:
        """Analytic Jacobian ``ẋ = J_a q̇`` (..., k + 3, dof) of the minimum coordinates
        ``x = [φ; p] = kinchain.coords.coords_from_pose(T_sf(q), rep, seq=seq)``.

        `rep` as in `coords_from_pose`: 'quat' / 'quat_xyzw' (k = 4; no singularity, but the
        canonical sign w ≥ 0 flips at w = 0), 'euler' (with `seq`) / 'rpy' (k = 3; singular
        at a gimbal lock, where ``ω = E(φ) φ̇`` has no inverse), 'rotvec' (k = 3; the chart
        wraps at θ = π). Singular configurations (within 1e-7 rad) have NaN orientation rows
        (Euler, rpy) and are flagged: ``return_singular=True`` returns ``(J_a, singular)``,
        otherwise a `kinchain.coords.GimbalLockWarning` is issued.
        """
        derivatives.check_rep(rep, seq)
        j, _ = self._derivative_args(q, frame, "world", "analytic_jacobian")
        Jw = self._jacobian_np(q, j, "world", backend)
        T = self.fk(q, frame=j, backend=backend)
        Ja, singular = derivatives.analytic_from_world(Jw, T, rep, seq)
        if return_singular:
            return Ja, singular
        derivatives.warn_singular(singular, rep)
        return Ja

    def parameters(self, like: Any) -> autodiff.ChainParameters:
        """The screws, frame home poses and coupling as tensors of `like`'s library, dtype and
        device (copies), for `kinchain.kinematics.autodiff.fk` / `fk_all` / `jacobian` with
        ``params=``: gradients with respect to the geometry (learning, calibration)."""
        return autodiff.parameters(self, like)

    def gravity_torques(
        self,
        q: ArrayLike,
        *,
        gravity: ArrayLike = gravity.STANDARD_GRAVITY,
        payload: ArrayLike | None = None,
    ) -> FloatArray:
        """Static generalised gravity forces ``τ_j = Σ_i J_{c_i,j}ᵀ (m_i g)`` (..., dof) on the
        actuated joints (N m, N): minus pinocchio's ``computeGeneralizedGravity``. `gravity`
        (3,) is the gravity vector in {s} (default ``(0, 0, -9.81)``); `payload` a mass (kg) at
        the tool origin, ``(mass, cx, cy, cz)`` with the centre in the tool frame {b}, or such
        rows per configuration. Needs `inertials`; details in
        `kinchain.kinematics.gravity.gravity_torques` and ``docs/gravity.md``."""
        return _gravity_torques(self, q, gravity=gravity, payload=payload)

    # ---------------------------------------------------------------- base and tool
    def with_base(self, T_s0: ArrayLike) -> Chain:
        """The same chain mounted on a base: every pose becomes ``T_s0 @ T_0f``."""
        T = check_transform(T_s0, "T_s0", batch=False)
        S = _adjoint_rows(T, self.screws)
        return self._replace(screws=S, frame_homes=T @ self.frame_homes)

    def with_tool(self, T_nb: ArrayLike, name: str = "tool") -> Chain:
        """Append a tool frame ``T_sb = T_sn T_nb`` after the current end-effector."""
        T = check_transform(T_nb, "T_nb", batch=False)
        homes = np.concatenate([self.frame_homes, (self.home @ T)[None]], axis=0)
        names = list(self.frame_names)
        if name in names:
            names[names.index(name)] = f"{name}_flange"
        rows = None if self.inertials is None else np.concatenate([self.inertials, np.zeros((1, 4))])
        return self._replace(
            frame_homes=homes,
            frame_joints=(*self.frame_joints, self.n_joints),
            frame_names=(*names, name),
            inertials=rows,
        )

    def subchain(self, base: str | int | None = None, tip: str | int | None = None) -> Chain:
        """The chain from frame `base` to frame `tip`, expressed in the `base` frame.

        Joints that move `base` are dropped (they move base and tip together), as are joints
        after `tip`; poses become ``T_base,f = T_s,base⁻¹ T_sf``, valid for the remaining
        joints' coordinates. Chains with mimic couplings are cut only at the ends. Inertials:
        the kept frames keep theirs, and the masses of the frames after `tip` are added to
        `tip`'s at their home poses (joints after `tip` at zero, as the off-chain subtrees of a
        URDF), so that `gravity_torques` of the remaining joints still sees them.
        """
        b = 0 if base is None else self.frame_index(base)
        t = len(self.frame_names) - 1 if tip is None else self.frame_index(tip)
        if t < b:
            raise KinchainError(
                f"frame {self.frame_names[t]!r} is not after {self.frame_names[b]!r} in chain {self.name!r}"
            )
        j0, j1 = self.frame_joints[b], self.frame_joints[t]
        if self.coupling is not None and (j0, j1) != (0, self.n_joints):
            raise KinchainError("cutting a chain with mimic joints is not supported; cut before coupling")
        Tinv = _inv(self.frame_homes[b])
        S = _adjoint_rows(Tinv, self.screws[j0:j1])
        keep = list(range(b, t + 1))
        rows = None
        if self.inertials is not None:
            rows = self.inertials[keep].copy()
            rest = list(range(t, len(self.frame_names)))  # tip and what it carries at home
            if len(rest) > 1:
                Ht = _inv(self.frame_homes[t])
                H = Ht @ self.frame_homes[rest]
                pts = np.einsum("fij,fj->fi", H[:, :3, :3], self.inertials[rest, 1:]) + H[:, :3, 3]
                m, c = gravity.combine_masses(self.inertials[rest, 0], pts)
                rows[-1] = (m, *c) if np.isfinite(m) else np.nan
        return self._replace(
            inertials=rows,
            screws=S.reshape(-1, 6),
            frame_homes=Tinv @ self.frame_homes[keep],
            frame_joints=tuple(self.frame_joints[k] - j0 for k in keep),
            frame_names=tuple(self.frame_names[k] for k in keep),
            joint_names=self.joint_names[j0:j1],
            joint_types=self.joint_types[j0:j1],
            limits=None if self.limits is None else self.limits[j0:j1],
        )

    def _replace(self, **changes: Any) -> Chain:
        fields = {
            f: getattr(self, f)
            for f in ("screws", "frame_homes", "frame_joints", "frame_names", "joint_names",
                      "joint_types", "limits", "coupling", "coupling_offset", "name",
                      "coordinate_joints", "inertials")
        }
        if "coupling" in changes and "coordinate_joints" not in changes:
            fields["coordinate_joints"] = None  # they describe the old coupling
        fields.update(changes)
        return Chain(**fields)

    def __repr__(self) -> str:
        kinds = "".join("R" if t == "revolute" else "P" for t in self.joint_types)
        return f"Chain(name={self.name!r}, dof={self.dof}, joints={kinds}, frames={len(self.frame_names)})"

    # ---------------------------------------------------------------- inverse kinematics
    def ik(self, T: Any, q0: Any = None, *, branch_of: Any = None, **options: Any) -> Any:
        """Inverse kinematics: coordinates q with ``fk(q) = T`` for targets T (..., 4, 4) or
        positions (..., 3); returns a `kinchain.kinematics.ik.IKResult` (q, success,
        residuals). Options and the method: `kinchain.kinematics.ik.solve_ik`.

        ``branch_of=q_ref`` (dof,) or (..., dof): the solution on the same branch as q_ref
        instead (the same shoulder, elbow and wrist roots of the closed form, the 2π copy
        nearest q_ref; `kinchain.kinematics.ik_closed.ik_branch`); `tol` is its only option."""
        if branch_of is not None:
            from kinchain.kinematics.ik_closed import ik_branch

            if q0 is not None or set(options) - {"tol"}:
                raise KinchainError(f"branch_of takes no q0 or solver options, got {sorted(options)}"
                                    + (" and q0" if q0 is not None else ""))
            return ik_branch(self, T, branch_of, **options)
        from kinchain.kinematics.ik import solve_ik

        return solve_ik(self, T, q0, **options)

    def ik_all(self, T: Any, **options: Any) -> Any:
        """Every inverse-kinematics solution of targets T (..., 4, 4) (positions (..., 3) for a
        3R, 4R or 5R chain), in closed form where the geometry allows it, else from the numerical
        solver from many seeds; returns a `kinchain.kinematics.ik_closed.IKAllResult`. Options
        (q_ref, arm_angle, free, tol, seeds) and the method: `kinchain.kinematics.ik_closed.ik_all`."""
        from kinchain.kinematics.ik_closed import ik_all

        return ik_all(self, T, **options)


def _default_link_frames(S: FloatArray, joint_types: Sequence[str]) -> FloatArray:
    """Link frame i on joint axis i, at the point nearest the previous origin (axes of {s});
    a prismatic joint's frame at the previous origin."""
    n = S.shape[0]
    out = np.tile(np.eye(4), (n, 1, 1))
    prev: FloatArray = np.zeros(3)
    for i in range(n):
        if joint_types[i] == "revolute":
            z, point_on_axis, _ = _screw_line(S[i])
            p = _foot(prev, point_on_axis, z)
        else:
            p = prev
        out[i, :3, 3] = p
        prev = p
    return out
