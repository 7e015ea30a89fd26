"""The parsed robot: frozen dataclasses for every link and joint of a URDF file.

Conventions (those of the URDF specification, ROS REP 103/120 and the seed notes): an
`Origin` is the pose of a child frame in its parent frame, ``T = Trans(xyz) Rz(yaw) Ry(pitch)
Rx(roll)`` with ``rpy = (roll, pitch, yaw)`` about the fixed X, Y, Z axes; a joint's `origin`
is the child link frame in the parent link frame at q = 0, its `axis` is a unit vector in the
child (joint) frame. Units: m, rad, kg, kg m².

The model keeps the whole robot (inertials, visual and collision geometry, mesh file names as
text, joint limits, dynamics, mimic) so that it can be inspected and written back; `UrdfTree`
adds the tree queries (roots, leaves, paths). This module is the data the URDF readers and
writers share (`kinchain.urdf.chain`, `kinchain.urdf.export` work on a `UrdfTree`);
`kinchain.urdf.model.UrdfRobot` is the tree with those conversions as methods.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError, did_you_mean
from kinchain._xml import name_list

__all__ = [
    "MOVING_TYPES",
    "URDF_JOINT_TYPES",
    "Collision",
    "Dynamics",
    "Geometry",
    "Inertial",
    "Joint",
    "Limit",
    "Link",
    "Material",
    "Mimic",
    "Origin",
    "UrdfTree",
    "UrdfWarning",
    "Visual",
]

class UrdfWarning(UserWarning):
    """Something in a URDF file that kinchain fixed or ignored (e.g. a non-unit axis)."""


#: The joint types of the URDF specification.
URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
#: Joint types that are one coordinate of a serial chain.
MOVING_TYPES = ("revolute", "continuous", "prismatic")


def rpy_matrix(rpy: tuple[float, float, float]) -> FloatArray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` for URDF ``rpy = (roll, pitch, yaw)`` (closed form)."""
    r, p, y = rpy
    cr, sr = np.cos(r), np.sin(r)
    cp, sp = np.cos(p), np.sin(p)
    cy, sy = np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True)
class Origin:
    """Pose of a frame in its parent frame: translation `xyz` (m), fixed-axis `rpy` (rad)."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def matrix(self) -> FloatArray:
        """The 4x4 homogeneous transform ``[Rz(y) Ry(p) Rx(r), xyz; 0, 1]``."""
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(self.rpy)
        T[:3, 3] = self.xyz
        return T

    @property
    def is_identity(self) -> bool:
        return self.xyz == (0.0, 0.0, 0.0) and self.rpy == (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Inertial:
    """Mass (kg), centre-of-mass frame `origin` in the link frame, inertia about the COM
    expressed in that frame: ``(ixx, ixy, ixz, iyy, iyz, izz)`` (kg m²)."""

    origin: Origin = Origin()
    mass: float = 0.0
    inertia: tuple[float, float, float, float, float, float] = (0.0,) * 6

    @property
    def inertia_matrix(self) -> FloatArray:
        ixx, ixy, ixz, iyy, iyz, izz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@dataclass(frozen=True)
class Geometry:
    """A shape: `kind` is ``box`` (size), ``cylinder`` (radius, length), ``sphere`` (radius),
    ``mesh`` (filename as written, scale) or ``capsule``; the file is never opened."""

    kind: str
    size: tuple[float, float, float] | None = None
    radius: float | None = None
    length: float | None = None
    filename: str | None = None
    scale: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Material:
    name: str | None = None
    rgba: tuple[float, float, float, float] | None = None
    texture: str | None = None


@dataclass(frozen=True)
class Visual:
    origin: Origin = Origin()
    geometry: Geometry | None = None
    name: str | None = None
    material: Material | None = None


@dataclass(frozen=True)
class Collision:
    origin: Origin = Origin()
    geometry: Geometry | None = None
    name: str | None = None


@dataclass(frozen=True)
class Link:
    """A link: its name, inertial, visual and collision elements; `line` in the source file."""

    name: str
    inertial: Inertial | None = None
    visuals: tuple[Visual, ...] = ()
    collisions: tuple[Collision, ...] = ()
    line: int | None = None


@dataclass(frozen=True)
class Limit:
    """Joint limits: `lower`/`upper` (rad or m; URDF default 0), `effort` (N m or N) and
    `velocity` (rad/s or m/s)."""

    lower: float = 0.0
    upper: float = 0.0
    effort: float = 0.0
    velocity: float = 0.0


@dataclass(frozen=True)
class Dynamics:
    damping: float = 0.0
    friction: float = 0.0


@dataclass(frozen=True)
class Mimic:
    """``q_joint = multiplier * q_<joint> + offset``."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Joint:
    """A joint: `type` in `URDF_JOINT_TYPES`, the `parent` and `child` link names, `origin`
    (child frame in parent frame at q = 0), unit `axis` in the child frame (the file's axis,
    normalised; `axis_raw` as written), and optional limit, dynamics and mimic."""

    name: str
    type: str
    parent: str
    child: str
    origin: Origin = Origin()
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    axis_raw: tuple[float, float, float] | None = None
    limit: Limit | None = None
    dynamics: Dynamics | None = None
    mimic: Mimic | None = None
    line: int | None = None

    @property
    def is_moving(self) -> bool:
        return self.type in MOVING_TYPES

    @property
    def limits(self) -> tuple[float, float]:
        """``(lower, upper)`` of the joint value; ±inf for continuous or limit-less joints."""
        if self.type == "continuous" or self.limit is None:
            return (-np.inf, np.inf)
        return (self.limit.lower, self.limit.upper)


@dataclass(frozen=True, eq=False)
class UrdfTree:
    """A whole URDF robot: links and joints in file order, and the tree they form.

    Build one with `kinchain.urdf.parse_urdf`; the tree is checked on construction (unique
    names, known links, one parent per link, no cycles, exactly one root).
    """

    name: str
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    materials: tuple[Material, ...] = ()
    source: str = "<urdf>"
    _index: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        links = {lk.name: lk for lk in self.links}
        joints = {j.name: j for j in self.joints}
        if len(links) != len(self.links) or len(joints) != len(self.joints):
            raise KinchainError(f"{self.source}: duplicate link or joint names")
        parent_joint: dict[str, Joint] = {}
        children: dict[str, list[Joint]] = {name: [] for name in links}
        for j in self.joints:
            for end in (j.parent, j.child):
                if end not in links:
                    raise KinchainError(
                        f"{self.source}: joint {j.name!r} refers to unknown link {end!r}"
                    )
            if j.child in parent_joint:
                raise KinchainError(
                    f"{self.source}: link {j.child!r} is the child of two joints, "
                    f"{parent_joint[j.child].name!r} and {j.name!r}"
                )
            parent_joint[j.child] = j
            children[j.parent].append(j)
        roots = [name for name in links if name not in parent_joint]
        if len(roots) != 1:
            what = (
                "no root link (the joints form a cycle)"
                if not roots
                else f"several root links {roots}"
            )
            raise KinchainError(f"{self.source}: expected one root link, got {what}")
        # every link reachable from the root: otherwise there is a cycle
        seen = {roots[0]}
        stack = [roots[0]]
        while stack:
            for j in children[stack.pop()]:
                seen.add(j.child)
                stack.append(j.child)
        if len(seen) != len(links):
            lost = sorted(set(links) - seen)
            raise KinchainError(f"{self.source}: links {lost} are on a cycle of joints")
        self._index.update(
            links=links, joints=joints, parent=parent_joint, children=children, root=roots[0]
        )

    # ---------------------------------------------------------------- tree queries
    @property
    def root(self) -> str:
        """Name of the root link (the one link that is nobody's child)."""
        return str(self._index["root"])

    @property
    def roots(self) -> tuple[str, ...]:
        return (self.root,)

    @property
    def leaves(self) -> tuple[str, ...]:
        """Links without child joints, in file order."""
        if "leaves" not in self._index:
            ch = self._index["children"]
            self._index["leaves"] = tuple(lk.name for lk in self.links if not ch[lk.name])
        return tuple(self._index["leaves"])

    def link(self, name: str) -> Link:
        try:
            return self._index["links"][name]
        except KeyError:
            raise KinchainError(
                f"{self.source}: no link {name!r}{did_you_mean(name, (lk.name for lk in self.links))}; "
                f"links are {name_list([lk.name for lk in self.links], 30)}"
            ) from None

    def joint(self, name: str) -> Joint:
        try:
            return self._index["joints"][name]
        except KeyError:
            raise KinchainError(
                f"{self.source}: no joint {name!r}{did_you_mean(name, (j.name for j in self.joints))}; "
                f"joints are {name_list([j.name for j in self.joints], 30)}"
            ) from None

    def parent_joint(self, link: str) -> Joint | None:
        """The joint whose child is `link` (None for the root)."""
        self.link(link)
        return self._index["parent"].get(link)

    def child_joints(self, link: str) -> tuple[Joint, ...]:
        self.link(link)
        return tuple(self._index["children"][link])

    def ancestors(self, link: str) -> tuple[str, ...]:
        """Links from the root down to `link` (both included)."""
        out = [link]
        j = self.parent_joint(link)
        while j is not None:
            out.append(j.parent)
            j = self._index["parent"].get(j.parent)
        return tuple(reversed(out))

    def leaves_below(self, link: str) -> tuple[str, ...]:
        """Leaves of the subtree under `link` (itself if it is a leaf), in file order."""
        self.link(link)
        ch = self._index["children"]
        below, stack = set(), [link]  # one walk of the subtree: O(its size)
        while stack:
            lk = stack.pop()
            below.add(lk)
            stack.extend(j.child for j in ch[lk])
        return tuple(lf for lf in self.leaves if lf in below)

    def path(self, base: str, tip: str) -> tuple[Joint, ...]:
        """The joints from link `base` down to link `tip`, in order.

        Raises `KinchainError` unless `base` is `tip` or one of its ancestors.
        """
        self.link(base)
        up = self.ancestors(tip)
        if base not in up:
            base_up = self.ancestors(base)
            common = [lk for lk in base_up if lk in up][-1]
            raise KinchainError(
                f"{self.source}: link {tip!r} is not below link {base!r} (their common ancestor "
                f"is {common!r}); a chain runs from a base down to a tip below it; "
                f"tips below {base!r}: {list(self.leaves_below(base))}"
            )
        links = up[up.index(base) + 1 :]
        return tuple(self._index["parent"][lk] for lk in links)

    def chains(self) -> tuple[tuple[str, str, int], ...]:
        """Candidate chains ``(root, leaf, number of moving joints)``, one per leaf."""
        moving = self._moving_depth()
        return tuple((self.root, lf, moving[lf]) for lf in self.leaves)

    def _moving_depth(self) -> dict[str, int]:
        """Moving joints from the root to each link, from one walk of the tree (O(n), where a
        path per leaf would be O(leaves x depth))."""
        if "moving_depth" not in self._index:
            ch = self._index["children"]
            depth = {self.root: 0}
            stack = [self.root]
            while stack:
                lk = stack.pop()
                for j in ch[lk]:
                    depth[j.child] = depth[lk] + int(j.is_moving)
                    stack.append(j.child)
            self._index["moving_depth"] = depth
        return dict(self._index["moving_depth"])

    @property
    def moving_joints(self) -> tuple[Joint, ...]:
        return tuple(j for j in self.joints if j.is_moving)

    @property
    def dof(self) -> int:
        """Actuated coordinates of the whole tree: moving joints that are not mimic joints."""
        return sum(1 for j in self.moving_joints if j.mimic is None)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(name={self.name!r}, links={len(self.links)}, joints={len(self.joints)}, "
            f"root={self.root!r}, leaves={list(self.leaves)})"
        )
