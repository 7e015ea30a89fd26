"""Reading MuJoCo MJCF files into kinchain's robot model, safely, with line numbers.

The XML layer is the one shared with the URDF reader (`kinchain._xml`): `defusedxml.sax` with
document type declarations refused (no entities, no external references), a size limit before
parsing, and the file and line of every start tag from the SAX locator. On top of it this module implements the part
of MJCF that fixes the kinematic tree, with MuJoCo's semantics (the MuJoCo XML reference,
mujoco.readthedocs.io/en/stable/XMLreference.html, and its ``mj_kinematics``):

* ``<include file>`` is replaced by the children of the included file's top element. The file
  is looked up relative to the main file's folder, then relative to the including file's folder
  (the order MuJoCo 4 follows); include loops, more than `MAX_INCLUDE_DEPTH` levels or
  `MAX_INCLUDES` files, and more than `max_bytes` in all are refused. Nothing else is read.
* ``<compiler>``: ``angle`` (``degree``, MJCF's default, or ``radian``) applies to ``euler``,
  the angle of ``axisangle``, and a hinge's ``range``, ``ref`` and ``springref``; ``eulerseq``
  (default ``xyz``: lower case = axes of the rotating frame, upper case = fixed axes, mixed
  allowed); ``autolimits`` (default true: a joint with a ``range`` is limited).
* ``<default>`` classes, nested (a class inherits its parent's values) and chosen by an
  element's ``class``, else by the nearest ``childclass`` of an enclosing body or frame, else
  ``main``.
* Orientation: ``quat`` (w x y z, normalised), ``axisangle``, ``euler``, ``xyaxes`` (y made
  orthogonal to x), ``zaxis`` (the smallest rotation taking z to it; within 1e-7 of ±z MuJoCo
  takes the identity or π about x), ``fromto`` for sites; at most one per element.
* A body's pose in its parent is ``T = Trans(pos) R``; its joints act in order, each in the
  frame left by the previous one: a hinge turns by ``qpos - ref`` about ``axis`` through
  ``pos``, a slide moves by ``(qpos - ref) axis`` (``qpos0 = ref``), so that kinchain's joint
  value is MuJoCo's ``qpos``. ``springref`` does not move anything.

The result is a `UrdfRobot` (the same tree and chain machinery as URDF): a link per body (the
world body is ``world``), per named site (a fixed joint from its body) and per joint frame of a
body whose joints are not all at the body origin; hinge -> ``revolute`` (limited) or
``continuous``, slide -> ``prismatic``, no joint -> ``fixed``, ball and free -> ``floating``
(refused on a chain; a free joint at the root is the base, or held at ``qpos0`` from the world).
Named ``<frame>`` elements are kept in `MjcfModel.frames`: sites and frames can be the base or
the tip of a chain. ``<equality><joint>`` constraints with a linear ``polycoef``
become mimic joints: ``y - y0 = a0 + a1 (x - x0)`` gives ``y = a1 x + (y0 + a0 - a1 x0)``.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain._xml import Node, ReadError, clip, cycles, name_list, parse_xml, read_bounded
from kinchain.kinematics.gravity import combine_masses
from kinchain.lie.se3 import from_rp, inv
from kinchain.urdf.model import Inertial, Joint, Limit, Link, Mimic, Origin, UrdfRobot
from kinchain.urdf.parse import UrdfWarning

_I3, _O3 = np.eye(3), np.zeros(3)  # rotation / translation of a pure translation / rotation
_I3.flags.writeable = _O3.flags.writeable = False

if TYPE_CHECKING:
    from kinchain.kinematics.chain import Chain

__all__ = [
    "DEFAULT_MAX_BYTES",
    "MAX_INCLUDES",
    "MAX_INCLUDE_DEPTH",
    "MjcfModel",
    "MjcfWarning",
    "parse_mjcf",
]

#: Largest MJCF input accepted, all included files together, in bytes (16 MiB).
DEFAULT_MAX_BYTES = 16 * 1024 * 1024
#: Deepest nesting of ``<include>`` (a file that includes a file that includes ...).
MAX_INCLUDE_DEPTH = 16
#: Most ``<include>`` elements followed in one model.
MAX_INCLUDES = 256
#: Deepest nesting of bodies and frames.
MAX_BODY_DEPTH = 1000
#: MuJoCo's threshold for `zaxis` near ±z (found against MuJoCo 4.0: |z0 × z| < 1e-7).
ZAXIS_EPS = 1e-7

_JOINT_TYPES = ("hinge", "slide", "ball", "free")
_BODY_CHILDREN = {
    "body", "frame", "joint", "freejoint", "geom", "site", "camera", "light", "inertial",
    "plugin", "attach", "composite", "flexcomp", "replicate",
}
_FRAME_CHILDREN = {
    "body", "frame", "joint", "freejoint", "geom", "site", "camera", "light", "attach", "replicate", "plugin",
    "composite", "flexcomp",
}
_TOP = {
    "compiler", "option", "size", "visual", "statistic", "default", "extension", "custom",
    "asset", "worldbody", "contact", "deformable", "equality", "tendon", "actuator", "sensor",
    "keyframe", "plugin",
}
_TREE = ("body", "frame", "site", "joint", "freejoint", "attach", "composite", "flexcomp", "replicate")
_ORIENT = ("quat", "axisangle", "euler", "xyaxes", "zaxis")


class MjcfWarning(UrdfWarning):
    """Something in an MJCF file that kinchain ignored or interpreted (e.g. a nonlinear
    joint coupling, kept as an independent coordinate)."""


def _fail(el: Node | None, what: str, msg: str, source: str = "<mjcf>") -> KinchainError:
    where = source if el is None else f"{el.source}:{el.line}"
    return KinchainError(f"{where}: error: {clip(what, 120)}: {clip(msg, 600)}")


def _describe(el: Node) -> str:
    name = el.attrib.get("name")
    return f"{el.tag} {clip(name, 80)!r}" if name else f"<{el.tag}>"


# ------------------------------------------------------------------------------ reading
def _read_file(path: Path, budget: list[int], max_bytes: int, el: Node | None, what: str) -> bytes:
    try:
        data = read_bounded(path, budget[0])
    except ReadError as exc:
        raise _fail(el, what, f"{str(path)!r}: {exc}", str(path)) from None
    if len(data) > budget[0]:
        where = str(path) if el is None else f"{el.source}:{el.line}"
        raise KinchainError(
            f"{where}: error: {what}: the model is larger than the limit of {max_bytes} bytes "
            "(max_bytes), included files counted"
        )
    budget[0] -= len(data)
    return data


def _xml(data: bytes, source: str) -> Node:
    return parse_xml(data, source, "MJCF")


def _is_file(p: Path) -> bool:
    try:
        return p.is_file()
    except (OSError, ValueError):  # a name too long for the file system, a NUL byte
        return False


def _expand_includes(root: Node, main_dir: Path | None, budget: list[int], max_bytes: int) -> None:
    """Replace every ``<include>`` by the children of the included file's top element."""
    count = [0]
    top_file = None if main_dir is None else root.source

    def expand(children: list[Node], depth: int, files: tuple[str, ...]) -> list[Node]:
        out: list[Node] = []
        for c in children:
            if c.tag != "include":
                out.append(c)
                pending.append((c, depth, files))
                continue
            what = "<include>"
            name = c.attrib.get("file")
            if not name:
                raise _fail(c, what, "missing the attribute `file`")
            if main_dir is None:
                raise _fail(c, what, "an include needs the model to be read from a file (a path)")
            if c.children:
                raise _fail(c, what, "an <include> cannot have child elements")
            p = Path(name)
            candidates = [p] if p.is_absolute() else [main_dir / p, Path(c.source).parent / p]
            found = next((q for q in candidates if _is_file(q)), None)
            if found is None:
                looked = " or ".join(repr(clip(str(q), 300)) for q in dict.fromkeys(candidates))
                raise _fail(c, what, f"included file {clip(name, 200)!r} not found (looked for {looked})")
            try:
                real = str(found.resolve())
            except (OSError, RuntimeError) as exc:  # e.g. a symlink loop
                raise _fail(c, what, f"cannot resolve {clip(str(found), 300)!r}: {exc}") from None
            if real in files:
                loop = " -> ".join(Path(f).name for f in (*files, real))
                raise _fail(c, what, f"include loop: {loop}")
            if depth + 1 > MAX_INCLUDE_DEPTH:
                raise _fail(c, what, f"includes nested deeper than {MAX_INCLUDE_DEPTH} levels")
            count[0] += 1
            if count[0] > MAX_INCLUDES:
                raise _fail(c, what, f"more than {MAX_INCLUDES} included files")
            sub = _xml(_read_file(found, budget, max_bytes, c, what), str(found))
            out.extend(expand(sub.children, depth + 1, (*files, real)))
        return out

    pending: list[tuple[Node, int, tuple[str, ...]]] = []
    start = (str(Path(top_file).resolve()),) if top_file else ()
    root.children = expand(root.children, 0, start)
    while pending:
        el, depth, files = pending.pop()
        if el.children:
            el.children = expand(el.children, depth, files)


# ------------------------------------------------------------------------------ numbers
def _floats(el: Node, attr: str, text: str, n: int | tuple[int, int], what: str) -> tuple[float, ...]:
    lo, hi = (n, n) if isinstance(n, int) else n
    parts = text.split(maxsplit=hi)
    if not lo <= len(parts) <= hi:
        got = str(len(parts)) if len(parts) <= hi else "more"
        want = str(lo) if lo == hi else f"{lo} to {hi}"
        raise _fail(el, what, f'{attr}="{clip(text, 80)}": expected {want} numbers, got {got}')
    out = []
    for p in parts:
        try:
            if "_" in p:  # Python's float() takes "1_000"; MuJoCo does not
                raise ValueError(p)
            x = float(p)
        except ValueError:
            raise _fail(el, what, f'{attr}="{clip(text, 80)}": {clip(p, 40)!r} is not a number') from None
        if not math.isfinite(x):
            raise _fail(el, what, f'{attr}="{clip(text, 80)}": expected finite numbers, got {p!r}')
        out.append(x)
    return tuple(out)


def _keyword(el: Node, attr: str, text: str, allowed: tuple[str, ...], what: str) -> str:
    if text not in allowed:
        raise _fail(el, what, f'{attr}="{clip(text, 40)}": expected one of {list(allowed)}')
    return text


def _unit(v: FloatArray, el: Node, what: str, attr: str, eps: float = 1e-14) -> FloatArray:
    n = float(np.linalg.norm(v))
    if n < eps:
        raise _fail(el, what, f"{attr}: the vector {[float(x) for x in v]} is too small")
    return v / n


def _rot(axis: FloatArray, angle: float) -> FloatArray:
    """Rotation by `angle` about the unit `axis` (Rodrigues' formula)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def _quat_matrix(q: FloatArray) -> FloatArray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class _MatrixOrigin(Origin):
    """An `Origin` that keeps its exact rotation matrix (MJCF quaternions are not rpy
    angles: going through rpy would lose digits near pitch = ±π/2); `rpy` is for display and
    export."""

    rot: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)

    @property
    def matrix(self) -> FloatArray:
        return from_rp(np.array(self.rot).reshape(3, 3), self.xyz)

    @property
    def is_identity(self) -> bool:
        return self.xyz == (0.0, 0.0, 0.0) and self.rot == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _rpy(R: FloatArray) -> tuple[float, float, float]:
    """URDF ``(roll, pitch, yaw)`` of ``R = Rz(y) Ry(p) Rx(r)``, for display and export only.

    The closed form (e.g. Siciliano et al., *Robotics*, eq. 2.23), not `euler_from_matrix`: that
    one validates and batches through scipy, 1 ms a call, which dominated reading models with
    thousands of bodies. At pitch = ±π/2, yaw = 0 as in `euler_from_matrix`.
    """
    c = math.hypot(R[0, 0], R[1, 0])
    pitch = math.atan2(-R[2, 0], c)
    if c < 1e-12:
        return (math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0)  # Ry(±π/2) Rx(r): r11 = cos r, r12 = -sin r
    return (math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0]))


def _origin(T: FloatArray) -> Origin:
    R = T[:3, :3]
    rpy = _rpy(R)
    xyz = (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]))
    return _MatrixOrigin(
        xyz=xyz,
        rpy=(float(rpy[0]), float(rpy[1]), float(rpy[2])),
        rot=tuple(float(v) for v in R.reshape(9)),
    )


# ------------------------------------------------------------------------------ the model
@dataclass(frozen=True, eq=False)
class MjcfModel:
    """An MJCF model as kinchain sees it: the kinematic tree as a `UrdfRobot` plus what MJCF
    adds (joint kinds, which links are bodies and sites).

    Attributes
    ----------
    robot : UrdfRobot
        Links: ``world``, every body, every named site, and joint frames ``BODY:JOINT`` (the
        frame after joint JOINT of a body with several joints or an off-origin hinge).
    bodies : tuple of str
        Link names of the bodies, in MuJoCo's body order (``bodies[i]`` is body id ``i``;
        unnamed bodies are called ``body<i>``).
    sites : dict
        MuJoCo site name -> link name (the same, unless it clashes with a body name: then
        ``site:NAME``).
    joint_kinds : dict
        Joint name -> MJCF type (``hinge``, ``slide``, ``ball``, ``free``).
    locked : dict
        Joints that an ``<equality><joint>`` without ``joint2`` holds at ``qpos = ref + a0``
        (fixed joints in `robot`) -> that value.
    source : str
    frames : dict
        Named ``<frame>`` -> (link name of its body, its pose (4, 4) in that body). Frames are
        no links of `robot` (MuJoCo compiles them away); a chain can start or end at one.
    unknown_mass : tuple of str
        Bodies whose mass kinchain does not compute (mesh or other non-primitive geoms and no
        ``<inertial>``); a chain that carries one has NaN inertials there, which
        `Chain.gravity_torques` refuses. The links' `Inertial` hold the rest (see
        ``docs/gravity.md``).
    """

    robot: UrdfRobot
    bodies: tuple[str, ...]
    sites: dict[str, str]
    joint_kinds: dict[str, str]
    locked: dict[str, float]
    source: str
    frames: dict[str, tuple[str, FloatArray]] = field(default_factory=dict)
    unknown_mass: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.robot.name

    def frame(self, name: str) -> str:
        """The link name of body or site `name` (bodies first)."""
        try:
            return self.robot.link(name).name  # a body (or a joint frame BODY:JOINT)
        except KinchainError:
            pass
        if name in self.sites:
            return self.sites[name]
        raise KinchainError(
            f"{self.source}: no body or site {clip(name, 80)!r}; bodies are {name_list(list(self.bodies), 20)}, "
            f"sites {name_list(list(self.sites), 20)}"
            + (f", frames {name_list(list(self.frames), 20)}" if self.frames else "")
        )

    def _end(self, name: str, base: bool) -> tuple[str, str, FloatArray | None]:
        """(the frame's name in a chain, the link it sits on, its pose in that link or None
        when it is the link itself) of a body, site or named ``<frame>``.

        A site is a link on a fixed joint from its body (so that it is a tip as it is); as a
        base, it is its body with the site's pose as the base frame, as a ``<frame>`` is."""
        try:
            link = self.frame(name)
        except KinchainError:
            if name not in self.frames:
                raise
            body, T = self.frames[name]
            return name, body, T
        j = self.robot.parent_joint(link)
        if base and link in self.sites.values() and j is not None:
            return link, j.parent, j.origin.matrix
        return link, link, None

    def chain(self, base: str | None = None, tip: str | None = None) -> Chain:
        """The serial chain from body/site/frame `base` to body/site/frame `tip`, in the `base`
        frame.

        `base` defaults to the world, or to the body of a free joint that the path from the
        world to `tip` starts with (a floating base: the chain is then in that body's frame);
        `tip` defaults to the single leaf below `base` (several: an error lists them). A site
        or named ``<frame>`` as the base: the chain runs from its body, in the site's (frame's)
        pose, which is the chain's first frame. With ``base="world"`` given, a free joint at
        the root is held at its initial pose (MuJoCo's ``qpos0``: the body's ``pos`` and
        normalised orientation), with a `MjcfWarning`, so that poses are MuJoCo's world poses.
        Ball joints, and free joints elsewhere, on the chain are refused.
        """
        from kinchain.urdf.chain import chain_from_urdf, default_tip

        robot = self.robot
        b_name, b, T_base = (None, None, None) if base is None else self._end(str(base), True)
        t_name, t, T_tip = (None, None, None) if tip is None else self._end(str(tip), False)
        if b_name is not None and b_name == t_name:
            raise KinchainError(f"{self.source}: the base and the tip are the same frame {clip(b_name, 80)!r}")
        if b is None:
            b = robot.root
            if t is not None:
                path = robot.path(b, t)
                if path and self.joint_kinds.get(path[0].name) == "free":
                    b = path[0].child
            else:
                free = [j for j in robot.child_joints(b) if self.joint_kinds.get(j.name) == "free"]
                others = [j for j in robot.child_joints(b) if j not in free]
                if len(free) == 1 and not any(robot.leaves_below(j.child) for j in others):
                    b = free[0].child
        if t is None:
            t = default_tip(robot, b)
        held = []
        for k, j in enumerate(robot.path(b, t)):
            kind = self.joint_kinds.get(j.name)
            if kind == "free" and k == 0 and base is not None:
                held.append(j)
            elif kind in ("ball", "free"):
                raise KinchainError(
                    f"{self.source}: joint {j.name!r} on the chain {b!r} -> {t!r} is a {kind} joint; "
                    "a serial chain takes hinge, slide and fixed (weld) joints only"
                    + (" (a free joint at the root is the base: leave base unset or pick a body below it)"
                       if kind == "free" else " (pick a base below it with base=...)")
                )
        if held:
            j = held[0]
            warnings.warn(
                f"{self.source}: free joint {j.name!r} of body {j.child!r} is held at its initial pose "
                "(MuJoCo's qpos0: the body's pos and normalised orientation); the chain is in the world frame",
                MjcfWarning,
                stacklevel=2,
            )
            joints = tuple(replace(x, type="fixed") if x is j else x for x in robot.joints)
            robot = UrdfRobot(robot.name, robot.links, joints, robot.materials, robot.source)
        chain = chain_from_urdf(robot, b, t, unknown_mass=self.unknown_mass)
        if T_tip is not None:
            assert t_name is not None
            chain = chain.with_tool(T_tip, name=t_name)
        if T_base is not None:
            assert b_name is not None
            chain = _in_frame(chain, T_base, b_name)
        return chain

    def to_urdf(self) -> str:
        """The whole kinematic tree written as URDF text (links = bodies, sites and joint frames;
        couplings as ``<mimic>``; a free joint as a floating joint). Explicit ``<inertial>``
        elements are carried over, masses inferred from geoms with their centre and a zero
        inertia; geometry is not. Raises `KinchainError` for ball joints, which URDF cannot express."""
        from kinchain.urdf.export import robot_to_urdf

        balls = [n for n, k in self.joint_kinds.items() if k == "ball"]
        if balls:
            raise KinchainError(
                f"{self.source}: ball joints {name_list(balls, 5)} have no URDF equivalent; "
                "export a chain without them (--base/--tip) instead"
            )
        return robot_to_urdf(self.robot)

    def __repr__(self) -> str:
        return (
            f"MjcfModel(name={self.name!r}, bodies={len(self.bodies)}, sites={len(self.sites)}, "
            f"joints={len(self.joint_kinds)}, leaves={list(self.robot.leaves)[:10]})"
        )


def _in_frame(chain: Chain, T_bf: FloatArray, name: str) -> Chain:
    """`chain` expressed in frame `name`, whose pose in the chain's base frame is `T_bf`; that
    frame becomes the chain's first (poses ``T_f,x = T_bf⁻¹ T_b,x``, screws moved alike)."""
    from kinchain.kinematics.chain import Chain

    moved = chain.with_base(inv(T_bf))
    return Chain(
        screws=moved.screws,
        frame_homes=np.concatenate([np.eye(4)[None], moved.frame_homes]),
        frame_joints=(0, *moved.frame_joints),
        frame_names=(name, *moved.frame_names),
        joint_names=moved.joint_names,
        joint_types=moved.joint_types,
        limits=moved.limits,
        coupling=moved.coupling,
        coupling_offset=moved.coupling_offset,
        coordinate_joints=moved.coordinate_joints,
        name=moved.name,
    )


class _Reader:
    """One pass over the expanded element tree: compiler, defaults, bodies, equalities."""

    def __init__(self, root: Node, source: str) -> None:
        self.root = root
        self.source = source
        self.angle_scale = math.pi / 180.0  # MJCF's default angle unit is the degree
        self.eulerseq = "xyz"
        self.autolimits = True
        self.classes: dict[str, dict[str, dict[str, str]]] = {}
        self.links: list[Link] = []
        self.joints: list[Joint] = []
        self.link_names: set[str] = set()
        self.joint_names: set[str] = set()
        self.bodies: list[str] = []
        self.sites: dict[str, str] = {}
        self.kinds: dict[str, str] = {}
        self.refs: dict[str, float] = {}
        self.locked: dict[str, float] = {}
        self.frames: dict[str, tuple[str, FloatArray]] = {}
        self.inertia_from_geom = "auto"
        self.inertia_groups = (0, 5)
        self.unknown_mass: list[str] = []

    # ---- compiler and defaults
    def compiler(self) -> None:
        for el in self.root.children:
            if el.tag != "compiler":
                continue
            what = "<compiler>"
            a = el.attrib
            if "angle" in a:
                unit = _keyword(el, "angle", a["angle"], ("degree", "radian"), what)
                self.angle_scale = math.pi / 180.0 if unit == "degree" else 1.0
            if "eulerseq" in a:
                seq = a["eulerseq"]
                if len(seq) != 3 or any(ch not in "xyzXYZ" for ch in seq):
                    raise _fail(el, what, f'eulerseq="{clip(seq, 20)}": expected 3 letters of xyzXYZ')
                self.eulerseq = seq
            if "autolimits" in a:
                self.autolimits = _keyword(el, "autolimits", a["autolimits"], ("true", "false"), what) == "true"
            if "inertiafromgeom" in a:
                self.inertia_from_geom = _keyword(el, "inertiafromgeom", a["inertiafromgeom"],
                                                  ("false", "true", "auto"), what)
            if "inertiagrouprange" in a:
                lo, hi = _floats(el, "inertiagrouprange", a["inertiagrouprange"], 2, what)
                self.inertia_groups = (int(lo), int(hi))
            for k in ("settotalmass", "boundmass", "boundinertia"):
                if k in a and _floats(el, k, a[k], 1, what)[0] > 0:
                    _warn(el, what, f"{k} is not applied to the masses kinchain reads (gravity torques "
                          "use the masses of <inertial> and geoms as written)")
            if a.get("coordinate", "local") != "local":
                raise _fail(el, what, f'coordinate="{clip(a["coordinate"], 20)}": only local coordinates '
                            "are supported (MuJoCo removed global coordinates in 2.3.3)")

    def defaults(self) -> None:
        self.classes["main"] = {}
        stack: list[tuple[Node, str]] = []
        for el in self.root.children:
            if el.tag == "default":
                cls = el.attrib.get("class", "main")
                if cls != "main":
                    raise _fail(el, "<default>", f"the top-level default class is 'main', it cannot be "
                                f"renamed {clip(cls, 80)!r} (as in MuJoCo)")
                stack.append((el, "main"))
        while stack:
            el, cls = stack.pop()
            # the class's own values first: a nested class inherits them wherever they stand
            for c in el.children:
                if c.tag != "default":
                    self.classes[cls].setdefault(c.tag, {}).update(c.attrib)
            for c in el.children:
                if c.tag == "default":
                    sub = c.attrib.get("class")
                    if not sub:
                        raise _fail(c, "<default>", "a nested <default> needs a `class`")
                    self._add_class(c, sub, cls)
                    stack.append((c, sub))

    def _add_class(self, el: Node, name: str, parent: str) -> None:
        if name in self.classes:
            raise _fail(el, "<default>", f"repeated default class {clip(name, 80)!r}")
        # a class starts from its parent's values (complete: a parent's own values are read
        # before its nested classes are made)
        self.classes[name] = {tag: dict(d) for tag, d in self.classes[parent].items()}

    def attrs(self, el: Node, childclass: str | None, tag: str | None = None) -> dict[str, str]:
        """The element's attributes over its default class's (for `tag`, default its own)."""
        cls = el.attrib.get("class", childclass or "main")
        if cls not in self.classes:
            raise _fail(el, _describe(el), f"unknown default class {clip(cls, 80)!r}")
        out = dict(self.classes[cls].get(tag or el.tag, {}))
        out.pop("class", None)
        out.update(el.attrib)
        return out

    # ---- orientation
    def orientation(self, el: Node, a: dict[str, str], what: str, own: dict[str, str]) -> FloatArray:
        """The rotation that `el`'s attributes give (its own attributes win over defaults)."""
        mine = [k for k in _ORIENT if k in own]
        keys = mine or [k for k in _ORIENT if k in a]
        src = own if mine else a
        if len(keys) > 1:
            raise _fail(el, what, f"several orientations given ({', '.join(keys)}); MJCF allows one")
        if not keys:
            return np.eye(3)
        k = keys[0]
        text = src[k]
        if k == "quat":
            q = np.array(_floats(el, k, text, 4, what))
            n = float(np.linalg.norm(q))
            if n < 1e-14:
                raise _fail(el, what, "quat: a zero quaternion is not a rotation")
            return _quat_matrix(q / n)
        if k == "axisangle":
            v = _floats(el, k, text, 4, what)
            return _rot(_unit(np.array(v[:3]), el, what, k), v[3] * self.angle_scale)
        if k == "euler":
            v = _floats(el, k, text, 3, what)
            R = np.eye(3)
            for ang, ax in zip(v, self.eulerseq, strict=True):
                e = np.zeros(3)
                e["xyz".index(ax.lower())] = 1.0
                Ri = _rot(e, ang * self.angle_scale)
                # lower case: about the rotating frame's axes (post-multiply); upper: fixed axes
                R = R @ Ri if ax.islower() else Ri @ R
            return R
        if k == "xyaxes":
            xy = np.array(_floats(el, k, text, 6, what))
            x = _unit(xy[:3], el, what, "xyaxes (x)")
            y = _unit(xy[3:] - x * float(x @ xy[3:]), el, what, "xyaxes (y, orthogonal to x)")
            return np.column_stack([x, y, np.cross(x, y)])
        # zaxis: the minimal rotation taking (0, 0, 1) to z
        z = _unit(np.array(_floats(el, k, text, 3, what)), el, what, k)
        return _z2rot(z)

    def pose(self, el: Node, a: dict[str, str], what: str) -> FloatArray:
        if "fromto" in a and el.tag == "site":
            v = np.array(_floats(el, "fromto", a["fromto"], 6, what))
            d = v[:3] - v[3:]  # MuJoCo's frame for fromto has z from `to` towards `from`
            if float(np.linalg.norm(d)) < 1e-14:
                raise _fail(el, what, "fromto: the two points coincide")
            return from_rp(_z2rot(d / np.linalg.norm(d)), (v[:3] + v[3:]) / 2)
        p = _floats(el, "pos", a["pos"], 3, what) if "pos" in a else (0.0, 0.0, 0.0)
        return from_rp(self.orientation(el, a, what, el.attrib), p)

    # ---- names
    @staticmethod
    def _free_name(name: str, taken: set[str], named: set[str]) -> str:
        """`name`, or `name~2`, `name~3`, ... if in `taken` or `named` (the file's own names);
        the result is added to `taken`."""
        out, k = name, 2
        while out in taken or out in named:
            out, k = f"{name}~{k}", k + 1
        taken.add(out)
        return out

    def _link_name(self, name: str) -> str:
        """A free link name (see `_free_name`) beside the links and the bodies named in the file."""
        return self._free_name(name, self.link_names, self._real_bodies)

    def _joint_name_free(self, name: str) -> str:
        """A free joint name (see `_free_name`) beside the joints and those named in the file."""
        return self._free_name(name, self.joint_names, self._real_joints)

    def add_link(self, name: str, el: Node | None, inertial: Inertial | None = None) -> None:
        self.links.append(Link(name, inertial, line=None if el is None else el.line))

    # ---- masses (for gravity torques)
    def _inertial(self, el: Node, name: str, cc: str | None, what: str) -> Inertial | None:
        """The body's `<inertial>` (mass, pose, inertia), or, as MuJoCo's ``inertiafromgeom``
        says, the mass and centre of mass of its primitive geoms (inertia left 0); a body
        whose geoms include a mesh (or another non-primitive shape) is noted in `unknown_mass`."""
        own = [c for c in el.children if c.tag == "inertial"]
        if len(own) > 1:
            raise _fail(own[1], what, "a body has at most one <inertial>")
        if own and self.inertia_from_geom != "true":
            return self._explicit_inertial(own[0], what)
        if self.inertia_from_geom == "false":
            return None
        masses: list[float] = []
        points: list[FloatArray] = []
        stack: list[tuple[Node, FloatArray, str | None]] = [(el, np.eye(4), cc)]
        while stack:  # the body's geoms and those of the frames inside it
            e, T, c = stack.pop()
            for ch in e.children:
                if ch.tag == "geom":
                    got = self._geom_mass(ch, T, c)
                    if got is None:
                        self.unknown_mass.append(name)
                        return None
                    if got[0] > 0:
                        masses.append(got[0])
                        points.append(got[1])
                elif ch.tag == "frame":
                    stack.append((ch, T @ self.pose(ch, ch.attrib, _describe(ch)), ch.attrib.get("childclass", c)))
        if not masses:
            return None
        m, com = combine_masses(masses, points)
        return Inertial(Origin(xyz=(float(com[0]), float(com[1]), float(com[2]))), m)

    def _explicit_inertial(self, el: Node, what: str) -> Inertial:
        a = el.attrib
        w = f"{what} <inertial>"
        for k in ("pos", "mass"):
            if k not in a:
                raise _fail(el, w, f"missing the attribute `{k}`")
        mass = _floats(el, "mass", a["mass"], 1, w)[0]
        if mass < 0:
            raise _fail(el, w, f"negative mass {mass:g}")
        if "fullinertia" in a and any(k in a for k in _ORIENT):
            raise _fail(el, w, "fullinertia takes no orientation (it is in the body frame), as in MuJoCo")
        T = self.pose(el, a, w)
        inertia = (0.0,) * 6
        if "fullinertia" in a:  # MJCF order ixx iyy izz ixy ixz iyz; URDF's ixx ixy ixz iyy iyz izz
            xx, yy, zz, xy, xz, yz = _floats(el, "fullinertia", a["fullinertia"], 6, w)
            inertia = (xx, xy, xz, yy, yz, zz)
        elif "diaginertia" in a:
            xx, yy, zz = _floats(el, "diaginertia", a["diaginertia"], 3, w)
            inertia = (xx, 0.0, 0.0, yy, 0.0, zz)
        return Inertial(_origin(T), mass, inertia)

    def _geom_mass(self, g: Node, T: FloatArray, cc: str | None) -> tuple[float, FloatArray] | None:
        """(mass, centre in the body frame) of a geom, from its volume (MuJoCo's primitive
        formulas) times ``density`` unless ``mass`` is given; (0, ·) for a geom outside the
        compiler's ``inertiagrouprange``; None for shapes kinchain does not integrate."""
        a = self.attrs(g, cc)
        what = f"geom {clip(a['name'], 80)!r}" if a.get("name") else "<geom>"
        group = int(_floats(g, "group", a["group"], 1, what)[0]) if "group" in a else 0
        if not self.inertia_groups[0] <= group <= self.inertia_groups[1]:
            return 0.0, np.zeros(3)
        kind = a.get("type", "sphere")
        if kind not in ("sphere", "capsule", "cylinder", "ellipsoid", "box") or a.get("shellinertia") == "true":
            return None
        size = [*_floats(g, "size", a.get("size", "0 0 0"), (1, 3), what), 0.0, 0.0]
        if "fromto" in a and kind != "sphere":
            v = np.array(_floats(g, "fromto", a["fromto"], 6, what))
            centre = (v[:3] + v[3:]) / 2
            half = float(np.linalg.norm(v[3:] - v[:3])) / 2
            size[1 if kind in ("capsule", "cylinder") else 2] = half
        else:
            centre = np.array(_floats(g, "pos", a["pos"], 3, what)) if "pos" in a else np.zeros(3)
        r = size[0]
        volume = {
            "sphere": 4 / 3 * math.pi * r**3,
            "capsule": math.pi * r * r * 2 * size[1] + 4 / 3 * math.pi * r**3,
            "cylinder": math.pi * r * r * 2 * size[1],
            "ellipsoid": 4 / 3 * math.pi * size[0] * size[1] * size[2],
            "box": 8 * size[0] * size[1] * size[2],
        }[kind]
        if "mass" in a:
            mass = _floats(g, "mass", a["mass"], 1, what)[0]
        else:
            mass = (_floats(g, "density", a["density"], 1, what)[0] if "density" in a else 1000.0) * volume
        if mass < 0:
            raise _fail(g, what, f"negative mass {mass:g}")
        return mass, T[:3, :3] @ centre + T[:3, 3]

    def add_joint(self, name: str, jtype: str, parent: str, child: str, T: FloatArray, el: Node | None,
                  axis: FloatArray | None = None, limit: Limit | None = None) -> None:
        ax = (1.0, 0.0, 0.0) if axis is None else (float(axis[0]), float(axis[1]), float(axis[2]))
        self.joints.append(
            Joint(name, jtype, parent, child, _origin(T), ax, ax, limit, None, None,
                  None if el is None else el.line)
        )

    # ---- the body tree
    def worldbody(self) -> None:
        self.link_names.add("world")
        self.add_link("world", None)
        self.bodies.append("world")
        worlds = [el for el in self.root.children if el.tag == "worldbody"]
        # names first: generated names (unnamed bodies, joints) must not take a real one
        for w in worlds:
            stack = list(w.children)
            while stack:
                el = stack.pop()
                if el.tag in ("body", "joint") and el.attrib.get("name"):
                    (self._real_bodies if el.tag == "body" else self._real_joints).add(el.attrib["name"])
                stack.extend(el.children)
        # bodies in MuJoCo's order (depth first, document order)
        todo: list[tuple[Node, str, FloatArray, str | None, int]] = []
        for w in reversed(worlds):
            if "childclass" in w.attrib or "class" in w.attrib:
                raise _fail(w, "<worldbody>", "the world body takes no class or childclass")
            todo.extend(self._children_todo(w, "world", np.eye(4), None, 0))
        while todo:
            el, parent, T, cc, depth = todo.pop()
            if depth > MAX_BODY_DEPTH:
                raise _fail(el, _describe(el), f"bodies and frames nested deeper than {MAX_BODY_DEPTH}")
            if el.tag == "frame":
                Tf = T @ self.pose(el, el.attrib, _describe(el))
                self.frame(el, parent, Tf)
                todo.extend(self._children_todo(el, parent, Tf, el.attrib.get("childclass", cc), depth + 1))
            elif el.tag == "body":
                todo.extend(self.body(el, parent, T, cc, depth))
            elif el.tag == "site":
                self.site(el, parent, T, cc)
            elif el.tag in ("joint", "freejoint"):
                if parent == "world":  # inside a body, the body has taken its joints already
                    raise _fail(el, _describe(el), "a joint in the world body (joints belong to bodies)")
            else:
                raise _fail(el, f"<{el.tag}>", f"<{el.tag}> is not supported by kinchain's MJCF reader "
                            "(expand it into plain bodies first, e.g. save the compiled model with MuJoCo)")

    def _children_todo(self, el: Node, parent: str, T: FloatArray, cc: str | None,
                       depth: int) -> list[tuple[Node, str, FloatArray, str | None, int]]:
        allowed = _BODY_CHILDREN if el.tag == "body" else _FRAME_CHILDREN
        for c in el.children:
            if c.tag not in allowed:
                raise _fail(c, f"<{clip(c.tag, 40)}>", f"unknown element in <{el.tag}>")
        return [(c, parent, T, cc, depth) for c in reversed(el.children) if c.tag in _TREE]

    def _collect_joints(self, el: Node, cc: str | None) -> list[tuple[Node, FloatArray, str | None]]:
        """The body's joints in document order, with the pose of the frame that holds them."""
        out = []
        stack: list[tuple[Node, FloatArray, str | None]] = [(el, np.eye(4), cc)]
        while stack:
            e, T, c = stack.pop()
            for ch in e.children:
                if ch.tag in ("joint", "freejoint"):
                    out.append((ch, T, c))
            for ch in reversed(e.children):
                if ch.tag == "frame":
                    stack.append((ch, T @ self.pose(ch, ch.attrib, _describe(ch)),
                                  ch.attrib.get("childclass", c)))
        # a frame's joints follow the joints before it in the document: sort by position
        order = {id(j): k for k, j in enumerate(_walk_joints(el))}
        out.sort(key=lambda t: order[id(t[0])])
        return out

    def body(self, el: Node, parent: str, T_container: FloatArray, cc: str | None,
             depth: int) -> list[tuple[Node, str, FloatArray, str | None, int]]:
        idx = len(self.bodies)
        raw = el.attrib.get("name")
        if raw:
            if raw == "world":
                raise _fail(el, _describe(el), "the name 'world' is the world body's")
            if raw in self._seen_bodies:
                raise _fail(el, _describe(el), "repeated body name")
            self._seen_bodies.add(raw)
            self.link_names.add(raw)
            name = raw
        else:
            name = self._link_name(f"body{idx}")
        self.bodies.append(name)
        what = f"body {clip(name, 80)!r}"
        if "class" in el.attrib:
            raise _fail(el, what, "a body takes `childclass`, not `class`")
        mycc = el.attrib.get("childclass", cc)
        if mycc is not None and mycc not in self.classes:
            raise _fail(el, what, f"unknown default class {clip(mycc, 80)!r} in childclass")
        T_pb = T_container @ self.pose(el, el.attrib, what)
        self.add_link(name, el, self._inertial(el, name, mycc, what))
        self._body_joints(el, name, parent, T_pb, self._collect_joints(el, mycc))
        return self._children_todo(el, name, np.eye(4), mycc, depth + 1)

    def _joint_name(self, j: Node, body: str, k: int) -> str:
        raw = j.attrib.get("name")
        if raw:
            if raw in self.kinds:
                raise _fail(j, f"joint {clip(raw, 80)!r}", "repeated joint name")
            self.joint_names.add(raw)
            return raw
        return self._joint_name_free(f"{body}:joint{k}")

    def _body_joints(self, el: Node, body: str, parent: str, T_pb: FloatArray,
                     jels: list[tuple[Node, FloatArray, str | None]]) -> None:
        if not jels:
            self.add_joint(self._joint_name_free(f"{body}:weld"), "fixed", parent, body, T_pb, el)
            return
        residual = T_pb
        prev = parent
        for k, (j, Tf, cc) in enumerate(jels):
            name = self._joint_name(j, body, k)
            what = f"joint {clip(name, 80)!r}"
            if j.tag == "freejoint":
                jtype = "free"
                a = dict(j.attrib)
            else:
                a = self.attrs(j, cc)
                jtype = _keyword(j, "type", a.get("type", "hinge"), _JOINT_TYPES, what)
            self.kinds[name] = jtype
            if jtype == "free":
                if parent != "world":
                    raise _fail(j, what, "a free joint can only be used on a top-level body (a child of the world)")
                if len(jels) > 1:
                    raise _fail(j, what, "a free joint must be its body's only joint")
                self.add_joint(name, "floating", parent, body, residual, j)
                return
            p = np.array(_floats(j, "pos", a["pos"], 3, what)) if "pos" in a else np.zeros(3)
            axis = np.array(_floats(j, "axis", a["axis"], 3, what)) if "axis" in a else np.array([0.0, 0.0, 1.0])
            p = Tf[:3, :3] @ p + Tf[:3, 3]  # a joint in a <frame>: the frame's pose in the body
            axis = Tf[:3, :3] @ axis
            scale = self.angle_scale if jtype == "hinge" else 1.0
            ref = _floats(j, "ref", a["ref"], 1, what)[0] * scale if "ref" in a else 0.0
            if "springref" in a:  # checked; it moves nothing (a spring's rest position)
                _floats(j, "springref", a["springref"], 1, what)
            limit = None
            if jtype in ("hinge", "slide"):
                axis = _unit(axis, j, what, "axis", 1e-14)
                limit = self._limit(j, a, what, scale)
            self.refs[name] = ref
            last = k == len(jels) - 1
            after: FloatArray | None
            if jtype == "slide":
                # MuJoCo: xpos += axis (qpos - qpos0); the joint's pos moves nothing
                origin = residual @ from_rp(_I3, -axis * ref)
                after = None
                utype = "prismatic"
            else:
                # MuJoCo: turn by qpos - qpos0 about axis through pos (in the current frame)
                origin = residual @ from_rp(_I3, p) @ (np.eye(4) if jtype == "ball" else from_rp(_rot(axis, -ref), _O3))
                after = None if not p.any() else from_rp(_I3, -p)
                utype = "floating" if jtype == "ball" else ("revolute" if limit is not None else "continuous")
            child = body if (last and after is None) else self._link_name(f"{body}:{name}")
            if child != body:
                self.add_link(child, j)
            self.add_joint(name, utype, prev, child, origin, j, axis if jtype != "ball" else None, limit)
            prev = child
            residual = np.eye(4) if after is None else after
        if prev != body:
            self.add_joint(self._joint_name_free(f"{body}:offset"), "fixed", prev, body, residual, el)

    def _limit(self, j: Node, a: dict[str, str], what: str, scale: float) -> Limit | None:
        lim = _keyword(j, "limited", a.get("limited", "auto"), ("true", "false", "auto"), what)
        lo, hi = _floats(j, "range", a["range"], 2, what) if "range" in a else (0.0, 0.0)
        if lim == "auto":
            # MuJoCo: a range is "given" when lower < upper (the default is 0 0)
            if lo < hi and not self.autolimits:
                raise _fail(j, what, "a `range` without `limited` while the compiler's autolimits is "
                            'false; set limited="true" or "false", or autolimits="true"')
            if not lo < hi and (lo, hi) != (0.0, 0.0):
                _warn(j, what, f"range {lo:g} {hi:g} is empty: the joint is not limited (as in MuJoCo)")
            lim = "true" if lo < hi else "false"
        if lim == "false":
            return None
        if not lo < hi:
            raise _fail(j, what, f"range: the lower limit {lo:g} is not below the upper limit {hi:g}"
                        + ("" if "range" in a else ' (limited="true" needs a range)'))
        return Limit(lower=lo * scale, upper=hi * scale)

    def frame(self, el: Node, parent: str, T: FloatArray) -> None:
        """Record a named ``<frame>`` (its body's link and its pose there)."""
        raw = el.attrib.get("name")
        if not raw:
            return
        if raw in self.frames:
            raise _fail(el, f"frame {clip(raw, 80)!r}", "repeated frame name")
        T = T.copy()
        T.flags.writeable = False
        self.frames[raw] = (parent, T)

    def site(self, el: Node, parent: str, T: FloatArray, cc: str | None) -> None:
        raw = el.attrib.get("name")
        a = self.attrs(el, cc)
        what = f"site {clip(raw, 80)!r}" if raw else "<site>"
        Ts = T @ self.pose(el, a, what)
        if not raw:
            return  # an unnamed site cannot be asked for
        if raw in self.sites:
            raise _fail(el, what, "repeated site name")
        clash = raw in self.link_names or raw in self._real_bodies or raw == "world"
        link = self._link_name(f"site:{raw}" if clash else raw)
        self.sites[raw] = link
        self.add_link(link, el)
        self.add_joint(self._joint_name_free(f"{link}:site"), "fixed", parent, link, Ts, el)

    # ---- equality couplings
    def equalities(self) -> None:
        by_name = {j.name: i for i, j in enumerate(self.joints)}
        coupled: dict[str, Node] = {}
        for sec in self.root.children:
            if sec.tag != "equality":
                continue
            for el in sec.children:
                if el.tag != "joint":
                    continue
                a = self.attrs(el, None, "equality")
                what = f"equality {clip(el.attrib['name'], 80)!r}" if el.attrib.get("name") else "<equality><joint>"
                if _keyword(el, "active", a.get("active", "true"), ("true", "false"), what) == "false":
                    continue
                y = a.get("joint1")
                if not y:
                    raise _fail(el, what, "missing the attribute `joint1`")
                x = a.get("joint2")
                for nm in (y, x):
                    if nm is not None and nm not in self.kinds:
                        raise _fail(el, what, f"unknown joint {clip(nm, 80)!r}")
                c = _floats(el, "polycoef", a.get("polycoef", "0 1 0 0 0"), (1, 5), what)
                c = c + (0.0, 1.0, 0.0, 0.0, 0.0)[len(c):]  # missing coefficients keep their defaults (MuJoCo)
                kinds = {self.kinds[y], *(() if x is None else (self.kinds[x],))}
                if not kinds <= {"hinge", "slide"}:
                    _warn(el, what, f"a coupling of {'/'.join(sorted(kinds))} joints is ignored")
                    continue
                if y in coupled:
                    _warn(el, what, f"joint {y!r} is already coupled (line {coupled[y].line}); "
                          "this coupling is ignored")
                    continue
                if x is not None and any(c[2:]):
                    _warn(el, what, f"the coupling of {y!r} to {x!r} is not linear (polycoef {list(c)}); "
                          f"it is ignored and {y!r} stays an independent coordinate")
                    continue
                if x == y:
                    raise _fail(el, what, f"joint {y!r} is coupled to itself")
                coupled[y] = el
                i = by_name[y]
                j = self.joints[i]
                y0 = self.refs[y]
                if x is None:  # y is held at y0 + a0: a fixed joint there
                    v = y0 + c[0]
                    _warn(el, what, f"joint {y!r} is locked at {v:g} by this constraint; it is taken as fixed")
                    self._lock(i, v)
                    continue
                x0 = self.refs[x]
                self.joints[i] = Joint(j.name, j.type, j.parent, j.child, j.origin, j.axis, j.axis_raw,
                                       j.limit, None, Mimic(x, c[1], y0 + c[0] - c[1] * x0), j.line)
        nxt = {j.name: j.mimic.joint for j in self.joints if j.mimic is not None}
        changed = True
        while changed:  # a joint coupled to a locked joint is locked too
            changed = False
            for i, j in enumerate(self.joints):
                if j.mimic is not None and j.mimic.joint in self.locked:
                    self._lock(i, j.mimic.multiplier * self.locked[j.mimic.joint] + j.mimic.offset)
                    changed = True
        for cyc in cycles(nxt):
            raise _fail(coupled[cyc[0]], "<equality><joint>", f"joint couplings form a loop {[*cyc, cyc[0]]}")

    def _lock(self, i: int, v: float) -> None:
        """Make joint `i` a fixed joint at the value (qpos) `v`."""
        j = self.joints[i]
        axis = np.array(j.axis)
        M = from_rp(_I3, axis * v) if j.type == "prismatic" else from_rp(_rot(axis, v), _O3)
        self.locked[j.name] = v
        self.joints[i] = Joint(j.name, "fixed", j.parent, j.child, _origin(j.origin.matrix @ M),
                               j.axis, j.axis_raw, None, None, None, j.line)

    # ---- everything
    def read(self) -> MjcfModel:
        root = self.root
        if root.tag != "mujoco":
            hint = " (a URDF document: kinchain reads those from .urdf files)" if root.tag == "robot" else ""
            raise _fail(root, f"<{clip(root.tag, 40)}>", f"the root element is not <mujoco>{hint}")
        for el in root.children:
            if el.tag not in _TOP:
                raise _fail(el, f"<{clip(el.tag, 40)}>", "unknown element in <mujoco>")
        self._real_bodies: set[str] = set()
        self._real_joints: set[str] = set()
        self._seen_bodies: set[str] = set()
        self.compiler()
        self.defaults()
        self.worldbody()
        self.equalities()
        name = root.attrib.get("model") or (Path(self.source).stem if self.source[:1] != "<" else "mjcf")
        try:
            robot = UrdfRobot(name, tuple(self.links), tuple(self.joints), (), self.source)
        except KinchainError as exc:  # pragma: no cover - the reader builds a tree
            raise KinchainError(f"{self.source}: error: {exc}") from None
        return MjcfModel(robot, tuple(self.bodies), dict(self.sites), dict(self.kinds), dict(self.locked),
                         self.source, dict(self.frames), tuple(self.unknown_mass))


def _z2rot(z: FloatArray) -> FloatArray:
    """The smallest rotation taking (0, 0, 1) to the unit vector `z` (MuJoCo's ``zaxis``)."""
    axis = np.array([-z[1], z[0], 0.0])  # (0, 0, 1) × z
    s = float(np.linalg.norm(axis))
    if s < ZAXIS_EPS:  # as MuJoCo: ±z within 1e-7 is the identity or a half turn about x
        return np.eye(3) if z[2] > 0 else _rot(np.array([1.0, 0.0, 0.0]), math.pi)
    return _rot(axis / s, math.atan2(s, float(z[2])))


def _walk_joints(body: Node) -> list[Node]:
    """The joints of `body` and of the frames inside it (not of child bodies), document order."""
    out = []
    stack = [body]
    while stack:
        e = stack.pop()
        if e.tag in ("joint", "freejoint"):
            out.append(e)
        elif e is body or e.tag == "frame":
            stack.extend(reversed(e.children))
    return out


def _warn(el: Node, what: str, msg: str) -> None:
    warnings.warn(f"{el.source}:{el.line}: {what}: {msg}", MjcfWarning, stacklevel=5)


def _read_source(src: Any, max_bytes: int) -> tuple[Node, Path | None, list[int]]:
    if not isinstance(max_bytes, int) or isinstance(max_bytes, bool) or max_bytes <= 0:
        raise KinchainError(f"expected `max_bytes` to be a positive integer, got {max_bytes!r}")
    budget = [max_bytes]
    if isinstance(src, bytes):
        if len(src) > max_bytes:
            raise KinchainError(f"<bytes>: larger than the limit of {max_bytes} bytes (max_bytes)")
        return _xml(src, "<bytes>"), None, budget
    if isinstance(src, str) and src.lstrip().startswith("<"):
        data = src.encode("utf-8")
        if len(data) > max_bytes:
            raise KinchainError(f"<string>: larger than the limit of {max_bytes} bytes (max_bytes)")
        return _xml(data, "<string>"), None, budget
    if not isinstance(src, (str, os.PathLike)):
        raise KinchainError(f"expected an MJCF path, MJCF text or bytes, got {type(src).__name__}")
    path = Path(src)
    try:
        exists = path.exists()
    except (OSError, ValueError) as exc:
        raise KinchainError(f"{clip(str(path), 300)}: cannot open: {exc.__class__.__name__}") from None
    if not exists:
        raise KinchainError(f"{clip(str(path), 300)}: no such file")
    data = _read_file(path, budget, max_bytes, None, "<mujoco>")
    return _xml(data, str(path)), path.parent, budget


def parse_mjcf(src: str | os.PathLike[str] | bytes, *, max_bytes: int = DEFAULT_MAX_BYTES) -> MjcfModel:
    """Parse an MJCF file (or MJCF text) into an `MjcfModel`.

    Parameters
    ----------
    src : str, path or bytes
        A path to an MJCF ``.xml`` file, or MJCF text (a string starting with ``<``, or bytes;
        text cannot use ``<include>``).
    max_bytes : int
        Inputs larger than this, all included files together, are refused.

    Raises
    ------
    KinchainError
        On the first problem, as one line ``file:line: error: element: message``.

    Examples
    --------
    >>> model = parse_mjcf('<mujoco><compiler angle="radian"/><worldbody><body name="a">'
    ...     '<joint name="j" range="-1 1"/><site name="tool" pos="0 0 1"/></body></worldbody></mujoco>')
    >>> model.robot.leaves, model.joint_kinds
    (('tool',), {'j': 'hinge'})
    >>> model.chain().limits
    array([[-1.,  1.]])
    """
    root, main_dir, budget = _read_source(src, max_bytes)
    _expand_includes(root, main_dir, budget, max_bytes)
    return _Reader(root, root.source).read()

