"""3D drawings of a serial chain at a configuration (matplotlib, extra ``kinchain[plot]``).

What is drawn, in the style of `kinchain.plot.style`:

- links: a thick grey polyline through the origins of the chain's successive frames;
- joint axes: the axis of joint i at configuration q (the home screw axis moved by the joints
  before it, ``S_i(q) = [Ad_{e^[S_1]q_1 ⋯ e^[S_{i-1}]q_{i-1}}] S_i``), as an arrow in its
  positive direction; a revolute joint (purple) has a circular arrow around the axis in its
  positive (right-hand) sense, a prismatic joint (orange) a rectangular sleeve along it;
  each labelled ``J1``, ``J2``, ... at its own point on the axis (joints at one point, or
  whose points project onto one spot, share one label, e.g. Panda's ``J1,J2``);
- frames as RGB triads (x red, y green, z blue): the chain's link frames (``frames="links"``),
  the DH frames {0}..{n} (``frames="dh"``, labelled), or only {s} and {b} (``frames="none"``);
  the base {s} and the end-effector {b} are always drawn and labelled;
- optionally (``screw_axes=True``) each joint axis extended as a thin dashed line across the
  scene, to show where axes meet or are parallel;
- optionally faded overlays of other configurations and the path of the tip through them.

Scaling is equal on x, y and z; units are metres, angles radians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import FloatArray, KinchainError, check_array
from kinchain.kinematics import poe
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot
from kinchain.lie.se3 import _adjoint
from kinchain.plot import style

__all__ = [
    "ChainDrawing",
    "as_chain",
    "detail_region",
    "dh_frames",
    "draw_chain",
    "format_q",
    "joint_axes_at",
    "label_boxes",
    "place_labels",
    "plot_chain",
    "scene_scale",
    "symbol_scale",
]

FrameMode = Literal["links", "dh", "none"]


@dataclass
class ChainDrawing:
    """What `draw_chain` drew, for tests and for callers that restyle it.

    Attributes
    ----------
    links : list of Artist
        The link polyline (one artist per drawn configuration).
    joint_axes : list of (joint name, joint type, list of Artist)
        One entry per joint of the chain, in order.
    frames : list of (label, list of Artist)
        One entry per drawn triad ({s} and {b} included).
    labels : list of Text
    points : ndarray (m, 3)
        Every point the drawing covers (for the axis limits).
    screw_lines : list of (Line, point, direction)
    label_anchors : list of (Text, anchor (3,), kind)
        Where each label belongs (kind "frame" or "joint"); `place_labels` moves and merges
        the labels in display space so that none overlaps another.
    symbol_points : ndarray (m, 3)
        Points along the links, joint arrows and triads, which labels avoid covering.
    """

    links: list[Any] = field(default_factory=list)
    joint_axes: list[tuple[str, str, list[Any]]] = field(default_factory=list)
    frames: list[tuple[str, list[Any]]] = field(default_factory=list)
    labels: list[Any] = field(default_factory=list)
    points: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    screw_lines: list[Any] = field(default_factory=list)
    label_anchors: list[tuple[Any, FloatArray, str]] = field(default_factory=list)
    symbol_points: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))

    def clip_screw_lines(self, ax: Any) -> None:
        """Cut the dashed screw-axis lines to the axes' current x, y, z limits."""
        lo = np.array([ax.get_xlim3d()[0], ax.get_ylim3d()[0], ax.get_zlim3d()[0]])
        hi = np.array([ax.get_xlim3d()[1], ax.get_ylim3d()[1], ax.get_zlim3d()[1]])
        for line, p, d in self.screw_lines:
            seg = _clip_line(p, d, lo, hi)
            if seg is None:
                line.set_visible(False)
            else:
                line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])


def _clip_line(p: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray | None:
    """The part (2, 3) of the line p + t d inside the box [lo, hi], or None (slab method)."""
    t0, t1 = -np.inf, np.inf
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if not lo[k] <= p[k] <= hi[k]:
                return None
            continue
        a, b = (lo[k] - p[k]) / d[k], (hi[k] - p[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    if t0 >= t1:
        return None
    return np.array([p + t0 * d, p + t1 * d])


def as_chain(robot: Chain | DHRobot) -> Chain:
    """The `Chain` of a robot model (a `DHRobot` is converted exactly with ``to_chain``)."""
    if isinstance(robot, DHRobot):
        return robot.to_chain()
    if isinstance(robot, Chain):
        return robot
    raise KinchainError(f"expected `robot` to be a Chain or a DHRobot, got {type(robot).__name__}")


def _q_or_zero(chain: Chain, q: Any) -> FloatArray:
    if q is None:
        return np.zeros(chain.dof)
    q = check_array(q, "q", (chain.dof,))
    if q.ndim != 1:
        raise KinchainError(f"expected one configuration `q` with shape ({chain.dof},), got {q.shape}")
    return q


def _child_parent_frames(chain: Chain, i: int) -> tuple[int, int]:
    """Indices of the first frame moved by joint i and of the last frame before it."""
    fj = chain.frame_joints
    child = next(j for j, m in enumerate(fj) if m >= i + 1)
    parents = [j for j, m in enumerate(fj) if m <= i]
    return child, (parents[-1] if parents else child)


def joint_axes_at(chain: Chain, q: ArrayLike | None = None) -> tuple[FloatArray, FloatArray]:
    """Points on and unit directions of every joint axis at configuration q, in {s}.

    The screw of joint i at q is ``S_i(q) = [Ad_{e^[S_1]θ_1 ⋯ e^[S_{i-1}]θ_{i-1}}] S_i``. For a
    revolute joint the point is the point of its axis nearest the origin of the first frame
    that the joint moves; for a prismatic joint (whose axis has a direction only) it is the
    midpoint between the last frame before the joint and the first one after it when the joint
    slides along that link (a telescoping link), otherwise the origin of the frame after it.

    Returns
    -------
    points, directions : ndarray, shape (n, 3) each
    """
    q = _q_or_zero(chain, q)
    theta = chain.joint_values(q)
    E = poe.joint_exponentials(chain.screws, theta)
    origins = chain.fk_all(q)[:, :3, 3]
    n = chain.n_joints
    pts, dirs = np.zeros((n, 3)), np.zeros((n, 3))
    P = np.eye(4)
    for i in range(n):
        S = _adjoint(P) @ chain.screws[i]
        w, v = S[:3], S[3:]
        child, parent = _child_parent_frames(chain, i)
        if chain.joint_types[i] == "revolute":
            p0 = np.cross(w, v)
            o = origins[child]
            pts[i] = p0 + w * np.dot(o - p0, w)
            dirs[i] = w
        else:
            d = v / np.linalg.norm(v)
            seg = origins[child] - origins[parent]
            along = np.linalg.norm(seg) > 1e-9 and abs(np.dot(seg, d)) > 0.7 * np.linalg.norm(seg)
            pts[i] = 0.5 * (origins[parent] + origins[child]) if along else origins[child]
            dirs[i] = d
        P = P @ E[i]
    return pts, dirs


def dh_frames(robot: Chain | DHRobot, q: ArrayLike | None = None) -> tuple[FloatArray, list[str]]:
    """Poses (n + 2, 4, 4) and labels of the DH frames {0}..{n} and the tool {b} at q.

    A `DHRobot` gives its own frames; a `Chain` is first converted to a modified-DH table with
    `kinchain.kinematics.derive.derive_dh`.
    """
    if isinstance(robot, DHRobot):
        dh = robot
    else:
        from kinchain.kinematics.derive import derive_dh

        dh = derive_dh(as_chain(robot), convention="modified").robot
    qq = _q_or_zero_dof(dh.dof, q)
    T = np.asarray(dh.fk_all(qq))
    labels = [f"{{{i}}}" for i in range(dh.dof + 1)] + ["{b}"]
    return T, labels


def _q_or_zero_dof(dof: int, q: Any) -> FloatArray:
    if q is None:
        return np.zeros(dof)
    q = check_array(q, "q", (dof,))
    if q.ndim != 1:
        raise KinchainError(f"expected one configuration `q` with shape ({dof},), got {q.shape}")
    return q


def scene_scale(chain: Chain, q: ArrayLike | None = None) -> float:
    """A length for the symbols: the largest extent of the frame origins at q and at home (m).

    Falls back to 1 m for a chain whose frames all coincide.
    """
    P = np.concatenate([chain.fk_all(_q_or_zero(chain, q))[:, :3, 3], chain.frame_homes[:, :3, 3]])
    span = float(np.max(P.max(axis=0) - P.min(axis=0)))
    return span if span > 1e-9 else 1.0


def symbol_scale(chain: Chain, q: ArrayLike | None = None) -> float:
    """The length (m) that the symbols (joint arrows, triads) are sized by.

    The smaller of `scene_scale` and five times the median length of the chain's links (the
    non-zero distances between successive frame origins at home), so that a wrist with short
    offsets is not buried under symbols sized for the whole arm.
    """
    L = scene_scale(chain, q)
    O = chain.frame_homes[:, :3, 3]
    seg = np.linalg.norm(np.diff(O, axis=0), axis=1)
    seg = seg[seg > 1e-3 * L]
    return float(min(L, 5.0 * np.median(seg))) if seg.size else L


def format_q(chain: Chain, q: ArrayLike, *, degrees: bool = False, digits: int = 3) -> str:
    """Text of a configuration for titles: ``(0, -1.571, 0.2 m) rad`` or ``(0°, -90°, 0.2 m)``."""
    q = _q_or_zero(chain, q)
    names = chain.coordinate_names
    parts = []
    any_rev = False
    for name, x in zip(names, q, strict=True):
        rev = chain.joint_types[chain.joint_names.index(name)] == "revolute"
        val = float(np.rad2deg(x)) if (rev and degrees) else float(x)
        text = f"{round(val, digits) + 0.0:g}"
        if not rev:
            text += " m"
        elif degrees:
            text += "°"
        else:
            any_rev = True
        parts.append(text)
    return "(" + ", ".join(parts) + ")" + (" rad" if any_rev else "")


def _perp_basis(d: FloatArray) -> tuple[FloatArray, FloatArray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def _triad(ax: Any, T: FloatArray, length: float, gid: str, alpha: float = 1.0, lw: float = 1.6) -> list[Any]:
    o = T[:3, 3]
    arts = []
    for k, (color, axis_name) in enumerate(((style.X_COLOR, "x"), (style.Y_COLOR, "y"), (style.Z_COLOR, "z"))):
        d = T[:3, k] * length
        art = ax.quiver(
            o[0],
            o[1],
            o[2],
            d[0],
            d[1],
            d[2],
            color=color,
            linewidth=lw,
            arrow_length_ratio=0.25,
            alpha=alpha,
        )
        art.set_gid(f"{gid}-{axis_name}")
        arts.append(art)
    return arts


def _draw_joint(ax: Any, i: int, jtype: str, p: FloatArray, d: FloatArray, L: float, gid: str) -> list[Any]:
    arts: list[Any] = []
    color = style.REVOLUTE_COLOR if jtype == "revolute" else style.PRISMATIC_COLOR
    length = 0.16 * L
    start = p - 0.45 * length * d
    vec = 1.45 * length * d
    arrow = ax.quiver(
        start[0],
        start[1],
        start[2],
        vec[0],
        vec[1],
        vec[2],
        color=color,
        linewidth=2.2,
        arrow_length_ratio=0.22,
    )
    arrow.set_gid(f"{gid}-arrow")
    arts.append(arrow)
    e1, e2 = _perp_basis(d)
    if jtype == "revolute":
        r = 0.032 * L
        c = p + 0.55 * length * d
        t = np.linspace(0.0, 1.5 * np.pi, 40)
        ring = c + r * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)
        (line,) = ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color=color, linewidth=1.6)
        line.set_gid(f"{gid}-ring")
        arts.append(line)
        # arrowhead at the end of the ring, pointing in the positive (right-hand) sense
        tangent = -np.sin(t[-1]) * e1 + np.cos(t[-1]) * e2
        tip = ring[-1]
        back = tip - 0.35 * r * tangent * 1.8
        head = np.array(
            [
                back + 0.35 * r * (np.cos(t[-1]) * e1 + np.sin(t[-1]) * e2),
                tip,
                back - 0.35 * r * (np.cos(t[-1]) * e1 + np.sin(t[-1]) * e2),
            ]
        )
        (hd,) = ax.plot(head[:, 0], head[:, 1], head[:, 2], color=color, linewidth=1.6)
        hd.set_gid(f"{gid}-ringhead")
        arts.append(hd)
    else:
        h = 0.028 * L
        half = 0.3 * length
        corners = []
        for s in (-1.0, 1.0):
            c0 = p + s * half * d
            corners.append([c0 + h * (a * e1 + b * e2) for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
        C = np.array(corners)  # (2, 4, 3)
        segs = [C[k] for k in range(2)]
        for lines in segs:
            loop = np.vstack([lines, lines[:1]])
            (ln,) = ax.plot(loop[:, 0], loop[:, 1], loop[:, 2], color=color, linewidth=1.5)
            ln.set_gid(f"{gid}-sleeve")
            arts.append(ln)
        for k in range(4):
            (ln,) = ax.plot(C[:, k, 0], C[:, k, 1], C[:, k, 2], color=color, linewidth=1.5)
            ln.set_gid(f"{gid}-sleeve")
            arts.append(ln)
    return arts


class _ClippedAxes:
    """A 3D axes whose plot/quiver/text calls hide what is outside its limits."""

    def __init__(self, ax: Any) -> None:
        self._ax = ax

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ax, name)

    def plot(self, *args: Any, **kwargs: Any) -> Any:
        return self._ax.plot(*args, axlim_clip=True, **kwargs)

    def quiver(self, *args: Any, **kwargs: Any) -> Any:
        return self._ax.quiver(*args, axlim_clip=True, **kwargs)

    def text(self, *args: Any, **kwargs: Any) -> Any:
        return self._ax.text(*args, axlim_clip=True, **kwargs)


def _supports_axlim_clip() -> bool:
    import inspect

    from mpl_toolkits.mplot3d import Axes3D

    return "axlim_clip" in inspect.signature(Axes3D.plot).parameters


def detail_region(chain: Chain, q: ArrayLike | None = None) -> tuple[FloatArray, float, float] | None:
    """The wrist region worth a zoomed inset: ``(center (3,), half-width, symbol scale)``.

    The region covers the frames moved by the last three joints (the wrist) and their joint
    axes; it is returned when it is smaller than 30 % of the whole chain (`scene_scale`), as
    on most industrial arms, whose wrist offsets are a few centimetres. Chains with fewer than
    four joints have no wrist detail (None).
    """
    q = _q_or_zero(chain, q)
    n = chain.n_joints
    if n < 4:
        return None
    L = scene_scale(chain, q)
    Ts = chain.fk_all(q)
    sel = [j for j, m in enumerate(chain.frame_joints) if m >= n - 2]
    pts, dirs = joint_axes_at(chain, q)
    P = np.concatenate([Ts[sel, :3, 3], pts[n - 3 :]])
    extent = float(np.max(P.max(axis=0) - P.min(axis=0)))
    if extent > 0.3 * L:
        return None
    return _detail_box(P, pts[n - 3 :], dirs[n - 3 :], max(0.5 * extent, 0.05 * L))


def _detail_box(P: FloatArray, pts: FloatArray, dirs: FloatArray, half0: float) -> tuple[FloatArray, float, float]:
    """Centre, half-width and symbol scale of a cube holding P and the inset's joint symbols."""
    scale = 3.0 * half0
    ends = np.concatenate([pts - 0.12 * scale * dirs, pts + 0.3 * scale * dirs])
    Q = np.concatenate([P, ends, P - [0.0, 0.0, 0.09 * scale]])  # room for the frame labels
    lo, hi = Q.min(axis=0), Q.max(axis=0)
    return (lo + hi) / 2, 0.55 * float(np.max(hi - lo)), scale


def _in_box(p: FloatArray, box: tuple[FloatArray, float] | None) -> bool:
    return box is not None and bool(np.all(np.abs(np.asarray(p) - box[0]) <= box[1]))


def _group_key(p: FloatArray, d: FloatArray, L: float) -> tuple[Any, ...]:
    return (*np.round(p / (0.02 * L)).astype(int).tolist(), *np.round(d * 20).astype(int).tolist())


def draw_chain(
    ax: Any,
    robot: Chain | DHRobot,
    q: ArrayLike | None = None,
    *,
    frames: FrameMode | Sequence[tuple[str, Any]] = "links",
    screw_axes: bool = False,
    scale: float | None = None,
    joint_labels: bool = True,
    clip: bool = False,
    gid_prefix: str = "kinchain",
    no_labels_in: tuple[FloatArray, float] | None = None,
) -> ChainDrawing:
    """Draw `robot` at configuration `q` (zeros if None) into a 3D axes `ax`.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D
    robot : Chain or DHRobot
    q : array_like, shape (dof,), optional
        Joint coordinates (rad, m).
    frames : {"links", "dh", "none"} or sequence of (label, T (4, 4))
        Which frames to draw as triads besides {s} and {b}: the chain's link frames, the DH
        frames {0}..{n} (a `DHRobot`'s own, or derived for a `Chain`; see `dh_frames`), none,
        or the given labelled poses (labels drawn; an empty label draws no text).
    screw_axes : bool
        Also draw each joint axis as a dashed line across the scene.
    scale : float, optional
        Symbol length (m); default `symbol_scale`.
    joint_labels : bool
        Label the joint axes J1..Jn.
    clip : bool
        Hide what falls outside the axes' current limits (set them first; matplotlib >= 3.10),
        for zoomed views.
    gid_prefix : str
        Prefix of the artists' ids (``gid``), which also name the SVG elements.
    no_labels_in : (center, half-width), optional
        A cube in which joint and frame labels (other than {s} and {b}) are left out, because
        a detail inset shows them.

    Returns
    -------
    ChainDrawing
    """
    chain = as_chain(robot)
    q = _q_or_zero(chain, q)
    L = float(scale) if scale is not None else symbol_scale(chain, q)
    if clip:
        ax = _ClippedAxes(ax)
    out = ChainDrawing()
    Ts = chain.fk_all(q)
    origins = Ts[:, :3, 3]
    points = [origins]

    (link,) = ax.plot(
        origins[:, 0],
        origins[:, 1],
        origins[:, 2],
        color=style.LINK_COLOR,
        linewidth=4.0,
        solid_capstyle="round",
        alpha=0.75,
        marker="o",
        markersize=3.5,
        markerfacecolor="white",
        markeredgecolor=style.LINK_COLOR,
    )
    link.set_gid(f"{gid_prefix}-links")
    out.links.append(link)

    # joint axes
    pts, dirs = joint_axes_at(chain, q)
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i in range(chain.n_joints):
        gid = f"{gid_prefix}-joint{i + 1}-{chain.joint_types[i]}"
        arts = _draw_joint(ax, i, chain.joint_types[i], pts[i], dirs[i], L, gid)
        if screw_axes:
            reach = 3.0 * scene_scale(chain, q)  # cut to the axes' box by plot_chain
            a, b = pts[i] - reach * dirs[i], pts[i] + reach * dirs[i]
            color = style.REVOLUTE_COLOR if chain.joint_types[i] == "revolute" else style.PRISMATIC_COLOR
            (ln,) = ax.plot(
                [a[0], b[0]],
                [a[1], b[1]],
                [a[2], b[2]],
                color=color,
                linewidth=0.8,
                linestyle=(0, (4, 3)),
                alpha=0.6,
            )
            ln.set_gid(f"{gid}-screw")
            arts.append(ln)
            out.screw_lines.append((ln, pts[i], dirs[i]))
        out.joint_axes.append((chain.joint_names[i], chain.joint_types[i], arts))
        groups.setdefault(_group_key(pts[i], dirs[i], L), []).append(i)
        points.append(np.array([pts[i] - 0.1 * L * dirs[i], pts[i] + 0.22 * L * dirs[i]]))
    if joint_labels:
        for idx in groups.values():
            i = idx[0]
            # anchored at the joint's own point (`place_labels` moves it off the symbols): at the
            # arrow's tip, 0.2 L along the axis, Panda's J1 label landed by J3/J4 above it
            pos = pts[i]
            if _in_box(pts[i], no_labels_in):
                continue
            txt = ax.text(
                pos[0],
                pos[1],
                pos[2],
                ",".join(f"J{k + 1}" for k in idx),
                color=style.REVOLUTE_COLOR if chain.joint_types[i] == "revolute" else style.PRISMATIC_COLOR,
                fontsize=style.FONT_SIZE,
                fontweight="bold",
                ha="center",
                va="center",
            )
            txt.set_gid(f"{gid_prefix}-label-J{i + 1}")
            out.labels.append(txt)
            out.label_anchors.append((txt, pos, "joint"))

    # frames
    triad_len = 0.08 * L
    drawn: list[tuple[str, FloatArray]] = []
    if isinstance(frames, str):
        if frames == "links":
            drawn = [("", Ts[j]) for j in range(1, len(Ts) - 1)]
        elif frames == "dh":
            T_dh, labels = dh_frames(robot, q)
            drawn = list(zip(labels[:-1], T_dh[:-1], strict=True))
        elif frames != "none":
            raise KinchainError(f"expected `frames` to be 'links', 'dh' or 'none', got {frames!r}")
    else:
        for k, item in enumerate(frames):
            try:
                label, T = item
            except (TypeError, ValueError):
                raise KinchainError(f"expected `frames[{k}]` to be a (label, 4x4 pose) pair") from None
            T = check_array(T, f"frames[{k}] pose", (4, 4))
            drawn.append((str(label), T))
    for k, (label, T) in enumerate(drawn):
        arts = _triad(ax, T, triad_len, f"{gid_prefix}-frame{k}", alpha=0.9, lw=1.3)
        out.frames.append((label, arts))
        points.append(T[:3, 3][None])
    # {s} and {b}
    special = (("{s}", Ts[0], f"{gid_prefix}-frame-s"), ("{b}", Ts[-1], f"{gid_prefix}-frame-b"))
    for label, T, gid in special:
        arts = _triad(ax, T, 1.5 * triad_len, gid, lw=2.0)
        out.frames.append((label, arts))
    # labels of frames: combine coincident origins
    label_groups: dict[tuple[int, ...], list[str]] = {}
    positions: dict[tuple[int, ...], FloatArray] = {}
    for label, T in [*drawn, ("{s}", Ts[0]), ("{b}", Ts[-1])]:
        if not label:
            continue
        key = tuple(np.round(T[:3, 3] / (0.02 * L)).astype(int).tolist())
        label_groups.setdefault(key, []).append(label)
        positions.setdefault(key, T[:3, 3])
    offset = np.array([0.0, 0.0, -0.05 * L])
    for key, labels in label_groups.items():
        pos = positions[key] + offset
        if _in_box(positions[key], no_labels_in):
            labels = [lab for lab in labels if lab in ("{s}", "{b}")]
            if not labels:
                continue
        txt = ax.text(
            pos[0],
            pos[1],
            pos[2],
            " ".join(labels),
            color="black",
            fontsize=style.FONT_SIZE + 0.5,
            ha="center",
            va="top",
        )
        txt.set_gid(f"{gid_prefix}-label-frames")
        out.labels.append(txt)
        out.label_anchors.append((txt, pos, "frame"))
    out.points = np.concatenate([p.reshape(-1, 3) for p in points])
    t = np.linspace(0.0, 1.0, 7)[:, None]
    sym = [origins[k] + t * (origins[k + 1] - origins[k]) for k in range(len(origins) - 1)]
    length = 0.16 * L  # as in _draw_joint
    sym += [pts[i] + (-0.45 + 1.45 * t) * length * dirs[i] for i in range(chain.n_joints)]
    ring = np.linspace(0.0, 1.5 * np.pi, 7)[:, None]  # the revolute rings, as in _draw_joint
    for i in range(chain.n_joints):
        if chain.joint_types[i] == "revolute":
            e1, e2 = _perp_basis(dirs[i])
            sym.append(pts[i] + 0.55 * length * dirs[i] + 0.032 * L * (np.cos(ring) * e1 + np.sin(ring) * e2))
    for _, T in [*drawn, ("", Ts[0]), ("", Ts[-1])]:
        sym += [T[:3, 3] + t[2:] * triad_len * T[:3, k] for k in range(3)]
    out.symbol_points = np.concatenate([origins, *sym]) if sym else origins
    return out


# ------------------------------------------------------------------------------ labels
def _projected(ax: Any, P: FloatArray) -> FloatArray:
    """Display coordinates (m, 2) of 3D points (m, 3) in a drawn 3D axes."""
    from mpl_toolkits.mplot3d import proj3d

    x, y, _ = proj3d.proj_transform(P[:, 0], P[:, 1], P[:, 2], ax.get_proj())
    return np.asarray(ax.transData.transform(np.column_stack([x, y])))


def _text_box(txt: Any, ax: Any, anchor: FloatArray, renderer: Any) -> Any:
    """The display-space bounding box of a 3D text at its 3D anchor, as it will be drawn."""
    from matplotlib.text import Text
    from mpl_toolkits.mplot3d import proj3d

    x, y, _ = proj3d.proj_transform(*np.asarray(anchor, dtype=float), ax.get_proj())
    saved = txt._x, txt._y
    try:  # a Text3D is drawn as a 2D text at its projected position (as Text3D.draw does)
        txt._x, txt._y = float(x), float(y)
        return Text.get_window_extent(txt, renderer)
    finally:
        txt._x, txt._y = saved


def _shown(txt: Any, ax: Any, anchor: FloatArray) -> bool:
    """Whether a label is drawn: visible, with text, and not hidden by axis-limit clipping
    (the detail inset clips what lies outside its box)."""
    if not (txt.get_visible() and txt.get_text() and txt.figure is not None):
        return False
    if getattr(txt, "_axlim_clip", False):
        lims = (ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d())
        return all(min(lo, hi) <= float(a) <= max(lo, hi) for a, (lo, hi) in zip(anchor, lims, strict=True))
    return True


def label_boxes(fig: Any) -> list[tuple[Any, Any]]:
    """``(text, bbox)`` of every visible chain label of a figure, in display coordinates (the
    boxes the labels have when the figure is saved), for checks and callers."""
    renderer = fig.canvas.get_renderer()
    out = []
    for ax in fig.axes:
        drawing = getattr(ax, "kinchain_drawing", None)
        if drawing is None:
            continue
        for txt, anchor, _ in drawing.label_anchors:
            if _shown(txt, ax, anchor):
                out.append((txt, _text_box(txt, ax, anchor, renderer)))
    return out


#: Offsets (points) tried for a label, nearest first: its own place, then rings around it.
_OFFSETS = [(0.0, 0.0)] + [
    (r * np.cos(a), r * np.sin(a))
    for r in (7.0, 11.0, 16.0, 22.0, 30.0, 40.0)
    for a in np.radians([90, 0, 180, 270, 45, 135, 315, 225, 67.5, 22.5, 157.5, 112.5, 292.5, 247.5, 337.5, 202.5])
]


def place_labels(fig: Any, *, merge_px: float = 6.0, pad_px: float = 1.5) -> int:
    """Keep the chain labels of a figure apart; returns how many labels were merged.

    Call after the view and limits are final (`plot_chain` and `plot_workspace` do). Labels of
    one kind ("J3", "J4"; "{3}", "{4}") whose anchors fall within `merge_px` pixels of each
    other are merged into one ("J3,J4", "{3} {4}"); then each label, {s} and {b} first, takes
    the nearest display offset (in points, so it stays attached to its anchor when the figure
    is saved at another dpi) at which its box overlaps no label placed before it, nor the
    figure's legends, and stays inside its axes.
    """
    from matplotlib.transforms import offset_copy

    fig.canvas.draw()  # the 3D projections and text layouts of the final figure
    renderer = fig.canvas.get_renderer()
    obstacles = [leg.get_window_extent(renderer) for leg in fig.legends]
    merged = 0
    for ax in fig.axes:
        drawing = getattr(ax, "kinchain_drawing", None)
        if drawing is None or not drawing.label_anchors:
            continue
        items = [it for it in drawing.label_anchors if _shown(it[0], ax, it[1])]
        # merge labels of one kind that land on the same spot
        disp = _projected(ax, np.array([a for _, a, _ in items]))
        keep: list[int] = []
        for k, (txt, _, kind) in enumerate(items):
            host = next((j for j in keep if items[j][2] == kind
                         and np.hypot(*(disp[j] - disp[k])) < merge_px), None)
            if host is None:
                keep.append(k)
                continue
            sep = "," if kind == "joint" else " "
            items[host][0].set_text(items[host][0].get_text() + sep + txt.get_text())
            txt.set_visible(False)
            merged += 1
        order = sorted(keep, key=lambda k: (0 if any(s in items[k][0].get_text() for s in ("{s}", "{b}"))
                                            else 1 if items[k][2] == "joint" else 2, k))
        frame = ax.get_window_extent(renderer)
        symbols = _projected(ax, drawing.symbol_points) if len(drawing.symbol_points) else np.zeros((0, 2))
        for k in order:
            txt, anchor, kind = items[k]
            # the anchors of the other labels of its kind: a label nearer one of them than its
            # own reads as theirs (Panda's J4 beside J3)
            rivals = disp[[j for j in keep if j != k and items[j][2] == kind]]
            best, best_cost = None, np.inf
            for dx, dy in _OFFSETS:
                txt.set_transform(offset_copy(ax.transData, fig=fig, x=dx, y=dy, units="points"))
                box = _text_box(txt, ax, anchor, renderer).expanded(1.0, 1.0)
                box = box.from_extents(box.x0 - pad_px, box.y0 - pad_px, box.x1 + pad_px, box.y1 + pad_px)
                overlap = sum(_area(box, o) for o in obstacles)
                outside = box.width * box.height - _area(box, frame)
                covered = int(np.count_nonzero((symbols[:, 0] > box.x0) & (symbols[:, 0] < box.x1)
                                               & (symbols[:, 1] > box.y0) & (symbols[:, 1] < box.y1)))
                centre = np.array([(box.x0 + box.x1) / 2, (box.y0 + box.y1) / 2])
                astray = bool(len(rivals)) and float(np.min(np.hypot(*(rivals - centre).T))) < float(
                    np.hypot(*(disp[k] - centre)))
                # labels never on labels; then nearer their own anchor than any other of their
                # kind, over as few drawn symbols, as near as can be
                cost = 1e6 * (overlap + outside) + 40.0 * astray + 4.0 * covered + 0.3 * np.hypot(dx, dy)
                if cost < best_cost:
                    best, best_cost = (dx, dy, box), cost
                if overlap == 0 and outside == 0 and covered == 0 and not astray:
                    break
            assert best is not None
            dx, dy, box = best
            txt.set_transform(offset_copy(ax.transData, fig=fig, x=dx, y=dy, units="points"))
            obstacles.append(box)
    drawn = [d for d in (getattr(a, "kinchain_drawing", None) for a in fig.axes) if d is not None]
    for d in drawn:  # drop the merged-away labels from the records
        d.label_anchors = [it for it in d.label_anchors if it[0].get_visible()]
        d.labels = [t for t in d.labels if t.get_visible()]
    return merged


def _area(a: Any, b: Any) -> float:
    """Area of the intersection of two display boxes (0 when they are apart)."""
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return float(w * h) if w > 0 and h > 0 else 0.0


def _legend(fig: Any, chain: Chain) -> None:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=style.LINK_COLOR, lw=4, alpha=0.75, label="link")]
    axis_marks: dict[str, dict[str, Any]] = {
        "revolute": {"color": style.REVOLUTE_COLOR, "marker": "$\\circlearrowleft$", "markersize": 9},
        "prismatic": {"color": style.PRISMATIC_COLOR, "marker": "s", "markersize": 6, "markerfacecolor": "none"},
    }
    handles += [
        Line2D([], [], lw=2.2, label=f"{kind} axis", **mark)
        for kind, mark in axis_marks.items()
        if kind in chain.joint_types
    ]
    handles += [
        Line2D([], [], color=c, lw=2, label=n)
        for c, n in ((style.X_COLOR, "x"), (style.Y_COLOR, "y"), (style.Z_COLOR, "z"))
    ]
    fig.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.955),
        ncol=len(handles),
        frameon=False,
        fontsize=style.FONT_SIZE - 0.5,
        handlelength=1.8,
        columnspacing=1.2,
    )


def plot_chain(
    robot: Chain | DHRobot,
    q: ArrayLike | None = None,
    *,
    frames: FrameMode | Sequence[tuple[str, Any]] = "links",
    screw_axes: bool = False,
    overlay: ArrayLike | None = None,
    title: str | None = None,
    degrees: bool = False,
    view: tuple[float, float] | None = None,
    detail: bool | None = None,
    size: tuple[float, float] | None = None,
    dpi: float = 110.0,
) -> Any:
    """A figure of `robot` at configuration `q`, with optional faded overlays; returns the Figure.

    Parameters
    ----------
    robot : Chain or DHRobot
    q : array_like, shape (dof,), optional
        The configuration drawn in full (zeros if None); rad and m.
    frames, screw_axes
        As in `draw_chain`.
    overlay : array_like, shape (m, dof), optional
        More configurations (a trajectory, samples), drawn as faded links with the path of the
        tip through them.
    title : str, optional
        Default: the robot's name and q (`format_q`).
    degrees : bool
        Show revolute values of q in the title in degrees.
    view : (elevation, azimuth), optional
        Viewing angles in degrees (default (24, -58)).
    detail : bool, optional
        Add a zoomed 3D inset of the wrist (`detail_region`), its box outlined in the main
        view. None (default): when the wrist is small next to the arm (and matplotlib >= 3.10,
        which can clip 3D artists); True: whenever the chain has a wrist; False: never.
    size : (width, height), optional
        Inches; default (7, 6.4), or (10.5, 6.4) with the detail inset.

    Returns
    -------
    matplotlib.figure.Figure
        Its first axes is the main 3D view, with the `ChainDrawing` as attribute
        ``kinchain_drawing``; the detail inset, if any, is the second, with its own.

    Examples
    --------
    >>> import kinchain
    >>> from kinchain.plot.chain3d import plot_chain
    >>> fig = plot_chain(kinchain.load("ur5"))                   # doctest: +SKIP
    >>> kinchain.plot.style.save_figure(fig, "ur5.png")          # doctest: +SKIP
    """
    chain = as_chain(robot)
    q = _q_or_zero(chain, q)
    region: tuple[FloatArray, float, float] | None = None
    if detail is None or detail:
        region = detail_region(chain, q)
        if detail and region is None and chain.n_joints >= 4:
            Ts = chain.fk_all(q)
            sel = [j for j, m in enumerate(chain.frame_joints) if m >= chain.n_joints - 2]
            P = Ts[sel, :3, 3]
            jp, jd = joint_axes_at(chain, q)
            n = chain.n_joints
            half0 = max(0.5 * float(np.ptp(P, axis=0).max()), 0.05 * scene_scale(chain, q))
            region = _detail_box(P, jp[n - 3 :], jd[n - 3 :], half0)
        if region is not None and not _supports_axlim_clip():
            region = None
    if size is None:
        size = (10.5, 6.4) if region is not None else (7.0, 6.4)
    fig, ax = style.new_figure("3d", size=size, dpi=dpi)
    pts = []
    if overlay is not None:
        Q = check_array(overlay, "overlay", (chain.dof,))
        Q = Q.reshape(-1, chain.dof)
        Ts = chain.fk_all(Q)  # (m, k, 4, 4), batched
        O = Ts[..., :3, 3]
        alpha = float(np.clip(3.0 / max(len(Q), 1), 0.04, 0.35))
        for m in range(len(Q)):
            (ln,) = ax.plot(
                O[m, :, 0],
                O[m, :, 1],
                O[m, :, 2],
                color=style.LINK_COLOR,
                linewidth=1.5,
                alpha=alpha,
            )
            ln.set_gid(f"kinchain-overlay{m}")
        tip = O[:, -1]
        (path,) = ax.plot(
            tip[:, 0],
            tip[:, 1],
            tip[:, 2],
            color=style.SERIES_COLORS[3],
            linewidth=1.2,
            linestyle=(0, (2, 2)),
            marker=".",
            markersize=3,
        )
        path.set_gid("kinchain-tip-path")
        pts.append(O.reshape(-1, 3))
    drawing = draw_chain(
        ax,
        robot,
        q,
        frames=frames,
        screw_axes=screw_axes,
        no_labels_in=None if region is None else (region[0], region[1]),
    )
    pts.append(drawing.points)
    style.set_equal_3d(ax, np.concatenate(pts))
    drawing.clip_screw_lines(ax)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    style.set_view(ax, view)
    if title is None:
        title = f"{chain.name}   q = {format_q(chain, q, degrees=degrees)}"
    fig.suptitle(title, fontsize=style.TITLE_SIZE, y=0.99)
    _legend(fig, chain)
    ax.kinchain_drawing = drawing
    if region is not None:
        _add_detail(fig, ax, robot, chain, q, region, frames=frames, view=view)
    place_labels(fig)
    return fig


def _add_detail(
    fig: Any,
    ax: Any,
    robot: Chain | DHRobot,
    chain: Chain,
    q: FloatArray,
    region: tuple[FloatArray, float, float],
    *,
    frames: Any,
    view: tuple[float, float] | None,
) -> None:
    center, half, scale = region
    ax.set_position((0.0, 0.03, 0.62, 0.86))
    inset = fig.add_axes((0.58, 0.1, 0.38, 0.74), projection="3d")
    style.apply(inset)
    corners = np.array([center - half, center + half])
    style.set_equal_3d(inset, corners, margin=0.0, zoom=0.95)
    # the detail's box, outlined in the main view
    lo, hi = corners
    edges = []
    for a in range(3):
        for b0 in (lo, hi):
            for c0 in (lo, hi):
                p0 = np.empty(3)
                p1 = np.empty(3)
                b, c = [k for k in range(3) if k != a]
                p0[a], p1[a] = lo[a], hi[a]
                p0[b] = p1[b] = b0[b]
                p0[c] = p1[c] = c0[c]
                edges.append((p0, p1))
    for k, (p0, p1) in enumerate(edges):
        (ln,) = ax.plot(*np.column_stack([p0, p1]), color="0.45", linewidth=0.7, linestyle=":")
        ln.set_gid(f"kinchain-detail-box{k}")
    d = draw_chain(inset, robot, q, frames=frames, scale=scale, clip=True, gid_prefix="kinchain-detail")
    style.set_view(inset, view)
    n = chain.n_joints
    inset.set_title(f"detail: wrist, joints {n - 2}-{n}", fontsize=style.FONT_SIZE, y=1.0)
    inset.tick_params(labelsize=style.FONT_SIZE - 2)
    from matplotlib.ticker import MaxNLocator

    for axis in (inset.xaxis, inset.yaxis, inset.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    inset.kinchain_drawing = d
