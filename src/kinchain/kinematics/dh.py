"""Denavit-Hartenberg tables, in the modified (Craig) or standard convention, and their FK.

Conventions (the convention is a required field of every table, never guessed):

- ``"modified"`` (Craig, *Introduction to Robotics*, 1986; kinchain's default): row i holds
  ``(a_{i-1}, α_{i-1}, d_i, φ_i)`` and
  ``T_{i-1,i} = Rot(x, α_{i-1}) Trans(x, a_{i-1}) Trans(z, d_i) Rot(z, φ_i)``;
  joint i moves about / along ``ẑ_i``.
- ``"standard"`` (Denavit & Hartenberg, 1955): row i holds ``(a_i, α_i, d_i, θ_i)`` and
  ``T_{i-1,i} = Rot(z, θ_i) Trans(z, d_i) Trans(x, a_i) Rot(x, α_i)``; joint i moves about /
  along ``ẑ_{i-1}``.

For a revolute joint the joint variable is added to the angle (``φ_i = offset_i + q_i``), for a
prismatic joint to the offset (``d_i = d_i + q_i``); the table's ``theta`` column is the angle
offset of revolute joints (and the constant angle of prismatic ones). ``T_sb = T_s0 T_0n T_nb``
with the base transform ``base = T_s0`` and the tool transform ``tool = T_nb``. m and rad.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import FloatArray, KinchainError, check_array, check_limits, check_transform, readonly_array
from kinchain.kinematics import autodiff
from kinchain.kinematics.chain import JOINT_TYPES, Chain
from kinchain.lie.se3 import _adjoint

__all__ = ["CONVENTIONS", "DHRobot", "dh_link_transforms", "fk_dh"]

CONVENTIONS = ("modified", "standard")
_Z_ROT = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
_Z_TRANS = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])



@dataclass(frozen=True, eq=False)
class DHRobot:
    """A DH table with its convention, joint types, optional limits, base and tool transforms.

    Attributes
    ----------
    convention : {"modified", "standard"}
    a, alpha, d, theta : ndarray, shape (n,)
        The four DH parameters per row (see the module docstring for their meaning in each
        convention); ``theta`` and ``d`` are the constant parts, to which the joint variable
        of a revolute or prismatic joint is added.
    joint_types : tuple of {"revolute", "prismatic"}
    joint_names : tuple of str
    limits : ndarray (n, 2) or None
    base : ndarray (4, 4)
        ``T_s0``.
    tool : ndarray (4, 4)
        ``T_nb``.
    name : str

    Examples
    --------
    >>> import numpy as np
    >>> arm = DHRobot("modified", a=[0, 1], alpha=[0, 0], d=[0, 0], theta=[0, 0],
    ...               joint_types=["revolute", "revolute"], tool=np.array(
    ...               [[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
    >>> np.round(arm.fk([0, np.pi / 2])[:3, 3], 12) + 0.0
    array([1., 1., 0.])
    """

    convention: Literal["modified", "standard"]
    a: FloatArray
    alpha: FloatArray
    d: FloatArray
    theta: FloatArray
    joint_types: tuple[str, ...] = ()
    joint_names: tuple[str, ...] = ()
    limits: FloatArray | None = None
    base: FloatArray = field(default_factory=lambda: np.eye(4))
    tool: FloatArray = field(default_factory=lambda: np.eye(4))
    name: str = "dh"

    def __post_init__(self) -> None:
        if self.convention not in CONVENTIONS:
            raise KinchainError(
                f"expected `convention` to be 'modified' or 'standard', got {self.convention!r}"
            )
        cols = {}
        for key in ("a", "alpha", "d", "theta"):
            cols[key] = check_array(getattr(self, key), key, (None,), batch=False)
        n = cols["a"].shape[0]
        for key, v in cols.items():
            if v.shape != (n,):
                raise KinchainError(f"expected `{key}` with shape ({n},) like `a`, got {v.shape}")
            object.__setattr__(self, key, readonly_array(v))
        types = tuple(self.joint_types) if len(self.joint_types) else ("revolute",) * n
        if len(types) != n or any(t not in JOINT_TYPES for t in types):
            raise KinchainError(f"expected `joint_types` to be {n} of {JOINT_TYPES}, got {list(types)}")
        object.__setattr__(self, "joint_types", types)
        names = tuple(self.joint_names) if len(self.joint_names) else tuple(
            f"joint{i + 1}" for i in range(n)
        )
        if len(names) != n or len(set(names)) != n:
            raise KinchainError(f"expected {n} unique `joint_names`, got {list(names)}")
        object.__setattr__(self, "joint_names", tuple(str(s) for s in names))
        if self.limits is not None:
            object.__setattr__(self, "limits", readonly_array(check_limits(self.limits, n)))
        for key in ("base", "tool"):  # T_s0 and T_nb
            T = check_transform(getattr(self, key), key, batch=False)
            object.__setattr__(self, key, readonly_array(T))

    @property
    def dof(self) -> int:
        return int(self.a.shape[0])

    def fk(self, q: ArrayLike) -> FloatArray:
        """``T_sb(q) = T_s0 T_01(q_1) ⋯ T_{n-1,n}(q_n) T_nb``, shape (..., 4, 4)."""
        return fk_dh(self, q)

    def fk_all(self, q: ArrayLike) -> FloatArray:
        """Poses ``T_s0 T_0i`` of frames {0}, {1}, …, {n} and the tool {b}: (..., n + 2, 4, 4)."""
        if autodiff.is_tensor(q):
            return autodiff.fk_all_dh(self, q)
        return compose_all(self.base, dh_link_transforms(self, q), self.tool)

    def to_chain(self) -> Chain:
        """The exact PoE `Chain` of this table (screws, home poses of frames {0}..{n}, tool;
        see `dh_chain`)."""
        return dh_chain(self.fk_all(np.zeros(self.dof)), self.convention, self.joint_types, self.joint_names,
                        self.limits, self.name)

    def __repr__(self) -> str:
        """The table as text (m, rad): one row per joint, the joint variable marked, limits,
        and base and tool where they are not the identity."""
        mod = self.convention == "modified"
        head = (["i", "joint", "type", "a_{i-1}", "alpha_{i-1}", "d_i", "phi_i", "limits"] if mod
                else ["i", "joint", "type", "a_i", "alpha_i", "d_i", "theta_i", "limits"])

        def num(x: float) -> str:
            return f"{x + 0.0:.6g}" if abs(x) >= 1e-12 else "0"

        rows = []
        for i in range(self.dof):
            rev = self.joint_types[i] == "revolute"
            th, d = num(float(self.theta[i])), num(float(self.d[i]))
            if rev:
                th = f"q{i + 1}" if th == "0" else f"{th} + q{i + 1}"
            else:
                d = f"q{i + 1}" if d == "0" else f"{d} + q{i + 1}"
            lim = "-" if self.limits is None else "[" + ", ".join(num(float(x)) for x in self.limits[i]) + "]"
            rows.append([str(i + 1), self.joint_names[i], "R" if rev else "P", num(float(self.a[i])),
                         num(float(self.alpha[i])), d, th, lim])
        widths = [max(len(h), *(len(r[c]) for r in rows)) for c, h in enumerate(head)]
        line = "  ".join(f"{{:<{w}}}" for w in widths)
        out = [f"DHRobot {self.name!r}: {self.dof} joints, {self.convention} DH, m and rad",
               *("  " + line.format(*r).rstrip() for r in [head, *rows])]
        for key in ("base", "tool"):
            T = getattr(self, key)
            if not np.array_equal(T, np.eye(4)):
                p = "(" + ", ".join(num(float(x)) for x in T[:3, 3]) + ")"
                if np.array_equal(T[:3, :3], np.eye(3)):
                    out.append(f"  {key}: translation {p}")
                else:
                    R = ", ".join("[" + ", ".join(num(float(x)) for x in row) + "]" for row in T[:3, :3])
                    out.append(f"  {key}: p = {p}, R = [{R}]")
        return "\n".join(out)

    def replace(self, **changes: Any) -> DHRobot:
        """A copy with some fields changed (e.g. ``robot.replace(tool=T)``)."""
        fields = {
            f: getattr(self, f)
            for f in ("convention", "a", "alpha", "d", "theta", "joint_types", "joint_names",
                      "limits", "base", "tool", "name")
        }
        fields.update(changes)
        return DHRobot(**fields)


def dh_link_transforms(robot: DHRobot, q: ArrayLike) -> FloatArray:
    """The link transforms ``T_{i-1,i}(q_i)`` of every row, shape (..., n, 4, 4)."""
    if not isinstance(robot, DHRobot):
        raise KinchainError(f"expected `robot` to be a DHRobot, got {type(robot).__name__}")
    if autodiff.is_tensor(q):
        return autodiff.dh_link_transforms(robot, q)
    q = check_array(q, "q", (robot.dof,))
    prism = np.array([t == "prismatic" for t in robot.joint_types])
    ang = robot.theta + np.where(prism, 0.0, q)
    d = robot.d + np.where(prism, q, 0.0)
    a = np.broadcast_to(robot.a, ang.shape)
    ca, sa = np.cos(robot.alpha), np.sin(robot.alpha)
    ca, sa = np.broadcast_to(ca, ang.shape), np.broadcast_to(sa, ang.shape)
    c, s = np.cos(ang), np.sin(ang)
    T = np.zeros((*ang.shape, 4, 4), dtype=q.dtype)
    if robot.convention == "modified":
        # Craig (1986), eq. 3.6, multiplied out.
        T[..., 0, 0], T[..., 0, 1], T[..., 0, 3] = c, -s, a
        T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = s * ca, c * ca, -sa, -d * sa
        T[..., 2, 0], T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = s * sa, c * sa, ca, d * ca
    else:
        # Rot(z, θ) Trans(z, d) Trans(x, a) Rot(x, α), multiplied out.
        T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = c, -s * ca, s * sa, a * c
        T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = s, c * ca, -c * sa, a * s
        T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa, ca, d
    T[..., 3, 3] = 1.0
    return T


def dh_chain(
    homes: FloatArray,
    convention: str,
    joint_types: tuple[str, ...],
    joint_names: tuple[str, ...],
    limits: FloatArray | None,
    name: str,
    inertials: FloatArray | None = None,
) -> Chain:
    """The exact PoE `Chain` of a DH-like table from the home poses (n + 2, 4, 4) of its frames
    {0}, {1}, …, {n} and the tool; shared by every DH-like model, so that all of them name their
    frames alike: ``frame0`` (at ``T_s0``), ``frame1`` … ``frame<n>``, ``tool``.

    Modified DH: joint i moves about/along ``ẑ_i`` of frame {i}, so
    ``S_i = [Ad_{T_s0 T_0i(0)}] ẑ``; standard DH: about/along ``ẑ_{i-1}``, so
    ``S_i = [Ad_{T_s0 T_0,i-1(0)}] ẑ`` (ẑ the unit rotation or translation screw). No input
    checks beyond the `Chain`'s own (internal)."""
    n = len(joint_types)
    S = np.empty((n, 6))
    for i, t in enumerate(joint_types):
        frame = homes[i + 1] if convention == "modified" else homes[i]
        S[i] = _adjoint(frame) @ (_Z_ROT if t == "revolute" else _Z_TRANS)
    return Chain(
        screws=S,
        frame_homes=homes,
        frame_joints=(0, *range(1, n + 1), n),
        frame_names=("frame0", *[f"frame{i + 1}" for i in range(n)], "tool"),
        joint_names=joint_names,
        joint_types=joint_types,
        limits=limits,
        name=name,
        inertials=inertials,
    )


def compose(base: FloatArray, links: FloatArray, tool: FloatArray) -> FloatArray:
    """``base T_01 ⋯ T_{n-1,n} tool`` for link transforms (..., n, 4, 4): (..., 4, 4).

    Shared by every DH-like model (`DHRobot`, the calibration model with Hayati rows); no
    input checks (internal)."""
    T = np.broadcast_to(base.astype(links.dtype), (*links.shape[:-3], 4, 4))
    for i in range(links.shape[-3]):
        T = T @ links[..., i, :, :]
    return np.array(T @ tool.astype(links.dtype), copy=True)


def compose_all(base: FloatArray, links: FloatArray, tool: FloatArray) -> FloatArray:
    """Frames {0}, {1}, …, {n} and the tool of `compose`: (..., n + 2, 4, 4)."""
    n = links.shape[-3]
    batch = links.shape[:-3]
    out = np.empty((*batch, n + 2, 4, 4), dtype=links.dtype)
    T = np.broadcast_to(base.astype(links.dtype), (*batch, 4, 4))
    out[..., 0, :, :] = T
    for i in range(n):
        T = T @ links[..., i, :, :]
        out[..., i + 1, :, :] = T
    out[..., -1, :, :] = T @ tool
    return out


def fk_dh(robot: DHRobot, q: ArrayLike) -> FloatArray:
    """DH forward kinematics ``T_sb(q) = T_s0 T_01(q_1) ⋯ T_{n-1,n}(q_n) T_nb`` (..., 4, 4).

    A torch tensor or JAX array q gives that kind of array, differentiable
    (`kinchain.kinematics.autodiff.fk_dh`, which also takes the DH numbers as tensors)."""
    if autodiff.is_tensor(q):
        if not isinstance(robot, DHRobot):
            raise KinchainError(f"expected `robot` to be a DHRobot, got {type(robot).__name__}")
        return autodiff.fk_dh(robot, q)
    links = dh_link_transforms(robot, q)  # checks `robot` and `q` first
    return compose(robot.base, links, robot.tool)


def dh_robot(
    convention: Literal["modified", "standard"],
    rows: Sequence[Sequence[float]],
    *,
    joint_types: Sequence[str] | None = None,
    **kwargs: Any,
) -> DHRobot:
    """Build a `DHRobot` from rows ``(a, alpha, d, theta)`` (convenience)."""
    arr = check_array(rows, "rows", (4,))
    if arr.ndim > 2:
        raise KinchainError(f"expected `rows` with shape (n, 4), got {arr.shape}")
    arr = arr.reshape(-1, 4)
    return DHRobot(
        convention,
        a=arr[:, 0],
        alpha=arr[:, 1],
        d=arr[:, 2],
        theta=arr[:, 3],
        joint_types=tuple(joint_types) if joint_types is not None else (),
        **kwargs,
    )
