"""Write a calibration back into the user's own URDF: only the chain's joint origins change.

`patch_urdf` keeps every byte of the original file (comments, formatting, meshes, inertials,
limits, mimic joints, materials, everything outside the chain) and substitutes the values of
the ``xyz`` / ``rpy`` attributes of the ``<origin>`` elements of the joints on the chain (and of
``<axis xyz>`` where it must change), at the byte positions the XML parser reports for those
elements. The result is parsed again and its forward kinematics checked against the
calibrated model before it is returned.

The geometry (all poses at q = 0 in the chain's base frame, ``T_ab`` the pose of b in a).
The calibrated model (a `KinematicModel`, e.g. modified DH with Hayati β, base and tool, or
any `Chain`) fixes the joint lines (screws ``S'_i``) and the tip pose ``M'``; the link frames
in between are free (a "gauge") as long as the child frame of each moving joint carries the
calibrated axis. They are chosen next to the original link frames, so that meshes stay where
they were up to the calibration's own change (no far-away frames):

* the child frame of moving joint i: the original frame ``(R_k, p_k)`` rotated by the smallest
  rotation that takes the original axis direction ``R_k a_i`` onto the calibrated one (so the
  child frame keeps its orientation relative to the axis and ``<axis>`` is unchanged), its
  origin moved to the nearest point of the calibrated axis line (revolute; a prismatic joint
  keeps its origin, its line having no position);
* a link fixed to such a child (or to a link before the first moving joint) moves with it:
  its joint origin is unchanged;
* the tip: ``M'`` (its joint origin absorbs the tool correction); when the tip is the child of
  the last moving joint, its origin must lie on the calibrated axis and ``<axis>`` is rotated
  into the tip frame;
* a link of the chain that the calibrated chain names too (a calibrated `Chain` read from this
  URDF) takes the calibrated frame itself, when it is consistent with the axis.

Then ``T_base,link(q)`` of the patched file is ``e^[S'_1]q_1 ⋯ M'``-consistent at every link:
the product of exponentials of the child frames' axes equals the URDF composition (Lynch &
Park, *Modern Robotics*, sec. 4.1), and the tip's home pose is ``M'``.
"""

from __future__ import annotations

import os
import re
import warnings
import xml.parsers.expat
from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.lie.se3 import _inv, _screw_line
from kinchain.urdf.chain import chain_from_urdf
from kinchain.urdf.export import _num, origin_from_matrix
from kinchain.urdf.parse import UrdfWarning, parse_urdf, read_urdf_text

__all__ = ["frame_displacement", "patch_urdf", "patched_geometry"]

#: A calibrated model whose tip (at q = 0) lies farther than this (m) from the URDF's is not a
#: correction of it: most likely a table fitted in a measurement frame that does not carry the
#: frame apart (see `patch_urdf`).
_FAR = 0.1

#: Changes below this (m, rad, per matrix entry) leave an origin's text as it was: far below
#: what a calibration resolves, and above the rounding that carrying frames through long fixed
#: chains accumulates (~1e-13), so that patching a patched file again changes no byte.
_KEEP = 1e-11


def _minimal_rotation(a: FloatArray, b: FloatArray) -> FloatArray:
    """The smallest rotation taking unit vector `a` to unit vector `b` (about a × b)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-12:
        raise KinchainError("a calibrated joint axis points opposite to the original one")
    V = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + V + V @ V / (1.0 + c)  # Rodrigues with sin = |v|, 1 - cos = |v|²/(1 + c)


def _as_calibrated_chain(calibrated: Any) -> Chain:
    from kinchain.deploy import as_chain

    return as_chain(calibrated, "calibrated")


def frame_displacement(a: Chain, b: Chain, samples: int = 64, seed: int = 0) -> float:
    """The largest distance (m) between the same frame of chains `a` and `b` (the same joints
    and frames, e.g. a URDF chain before and after patching) over q = 0 and `samples` random
    configurations within the joint limits (±π where a joint has none, ±1 m for a slide)."""
    rng = np.random.default_rng(seed)
    lim = a.coordinate_limits
    lo = np.where(np.array(a.joint_types[: a.dof]) == "revolute", -np.pi, -1.0) if lim is None else lim[:, 0]
    hi = -lo if lim is None else lim[:, 1]
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    q = np.concatenate([np.clip(np.zeros((1, a.dof)), lo, hi), rng.uniform(lo, hi, (samples, a.dof))])
    d = a.fk_all(q)[..., :3, 3] - b.fk_all(q)[..., :3, 3]
    return float(np.linalg.norm(d, axis=-1).max())


def patched_geometry(
    nominal: Chain, moving_axes: list[FloatArray | None], calibrated: Chain
) -> tuple[FloatArray, list[FloatArray | None]]:
    """New home poses (k, 4, 4) of the nominal chain's frames and new axes (per frame: the
    child-frame axis of its joint when it must change, else None). `moving_axes` holds, per
    frame, the URDF axis (child frame) of the moving joint whose child it is, else None."""
    n = nominal.n_joints
    H = np.asarray(nominal.frame_homes)
    k = H.shape[0]
    Hn = H.copy()
    axes: list[FloatArray | None] = [None] * k
    fj = nominal.frame_joints
    tip = k - 1
    cal_names = {nm: i for i, nm in enumerate(calibrated.frame_names)}
    last_moving = max((f for f in range(k) if moving_axes[f] is not None), default=None)
    joint = 0
    for f in range(1, k):
        a = moving_axes[f]
        if a is None:  # fixed to its parent: carried along (origin unchanged)
            Hn[f] = Hn[f - 1] @ _inv(H[f - 1]) @ H[f]
        else:
            i = joint
            joint += 1
            S = calibrated.screws[i]
            R, p = H[f][:3, :3], H[f][:3, 3]
            if calibrated.joint_types[i] == "revolute":
                w, point, pitch = _screw_line(S)
                if abs(pitch) > 1e-12:
                    raise KinchainError(
                        f"joint {nominal.joint_names[i]!r}: the calibrated screw has pitch {pitch:.3g}; "
                        "URDF has no helical joint"
                    )
                Rn = _minimal_rotation(R @ a, w) @ R
                pn = point + np.dot(p - point, w) * w
            else:
                w = S[3:] / np.linalg.norm(S[3:])
                Rn = _minimal_rotation(R @ a, w) @ R
                pn = p
            Hn[f] = np.eye(4)
            Hn[f][:3, :3], Hn[f][:3, 3] = Rn, pn
        name = nominal.frame_names[f]
        c = cal_names.get(name)
        if c is not None and calibrated.frame_joints[c] == fj[f] and f != tip:
            G = np.asarray(calibrated.frame_homes[c])
            if a is None or _on_axis(G, a, calibrated, joint - 1):
                Hn[f] = G
    # the tip is the calibrated end-effector
    M = np.asarray(calibrated.home)
    if moving_axes[tip] is not None:
        i = n - 1
        S = calibrated.screws[i]
        w = S[:3] if calibrated.joint_types[i] == "revolute" else S[3:] / np.linalg.norm(S[3:])
        if calibrated.joint_types[i] == "revolute":
            _, point, _ = _screw_line(S)
            off = M[:3, 3] - point - np.dot(M[:3, 3] - point, w) * w
            if np.linalg.norm(off) > 1e-9:
                raise KinchainError(
                    f"the calibrated tip pose lies {np.linalg.norm(off):.3g} m off the axis of joint "
                    f"{nominal.joint_names[i]!r}, whose child is the tip link {nominal.frame_names[tip]!r}; "
                    "a URDF child frame sits on its joint axis: choose a tip link fixed after it "
                    "(e.g. a flange or tool0 link), or calibrate without the tool position"
                )
        new_axis = M[:3, :3].T @ w
        assert last_moving == tip
        if np.abs(new_axis - moving_axes[tip]).max() > _KEEP:
            axes[tip] = new_axis
    Hn[tip] = M
    return Hn, axes


def _on_axis(G: FloatArray, a: FloatArray, calibrated: Chain, i: int) -> bool:
    S = calibrated.screws[i]
    w = G[:3, :3] @ a
    if calibrated.joint_types[i] == "prismatic":
        return bool(np.abs(w - S[3:]).max() < 1e-9)
    _, point, _ = _screw_line(S)
    d = G[:3, 3] - point
    return bool(np.abs(w - S[:3]).max() < 1e-9 and np.linalg.norm(d - np.dot(d, w) * w) < 1e-9)


# ------------------------------------------------------------------------------ text edits
def _locate(data: bytes) -> dict[str, dict[str, int]]:
    """Byte offsets of each top-level ``<joint>`` start tag and of its ``<origin>`` / ``<axis>``
    children (expat's CurrentByteIndex at each start tag). The file has already been parsed
    by `parse_urdf` (DTDs and entities refused), so plain expat is safe here."""
    out: dict[str, dict[str, int]] = {}
    stack: list[str] = []
    current: list[str | None] = [None]
    p = xml.parsers.expat.ParserCreate()

    def start(tag: str, attrs: dict[str, str]) -> None:
        depth = len(stack)
        if depth == 1 and tag == "joint" and stack[0] == "robot":
            current[0] = attrs.get("name")
            if current[0] is not None:
                out[current[0]] = {"joint": p.CurrentByteIndex}
        elif depth == 2 and stack[1] == "joint" and current[0] is not None and tag in ("origin", "axis"):
            out[current[0]].setdefault(tag, p.CurrentByteIndex)
        stack.append(tag)

    def end(tag: str) -> None:
        stack.pop()
        if len(stack) == 1:
            current[0] = None

    p.StartElementHandler = start
    p.EndElementHandler = end
    p.Parse(data, True)
    return out


_TAG_END = re.compile(rb"""(?:[^>"']|"[^"]*"|'[^']*')*>""")


def _start_tag(data: bytes, pos: int) -> tuple[int, int]:
    """[pos, end) of the start tag beginning at `pos` (quotes may hold '>')."""
    m = _TAG_END.match(data, pos)
    if m is None or data[pos : pos + 1] != b"<":
        raise KinchainError(f"cannot find the start tag at byte {pos}")  # pragma: no cover
    return pos, m.end()


def _set_attrs(tag: bytes, values: dict[str, str]) -> bytes:
    """The start tag with attribute values replaced (or added after the element name)."""
    for name, val in values.items():
        pat = re.compile(rb"(\s" + name.encode() + rb"\s*=\s*)(\"[^\"]*\"|'[^']*')")
        m = pat.search(tag)
        if m:
            q = m.group(2)[:1]
            tag = tag[: m.start(2)] + q + val.encode() + q + tag[m.end(2) :]
        else:
            m2 = re.match(rb"<[\w:.-]+", tag)
            assert m2 is not None
            tag = tag[: m2.end()] + f' {name}="{val}"'.encode() + tag[m2.end() :]
    return tag


def _vec(v: Any) -> str:
    return " ".join(_num(x) for x in v)


def _line_indent(data: bytes, pos: int) -> bytes:
    start = data.rfind(b"\n", 0, pos) + 1
    m = re.match(rb"[ \t]*", data[start:pos])
    return m.group(0) if m else b""


def patch_urdf(
    original: str | os.PathLike[str] | bytes,
    calibrated: Any,
    *,
    base: str | None = None,
    tip: str | None = None,
    check_tol: float = 1e-9,
    root_measured: bool = False,
    tip_measured: bool = False,
    measurement_link: str | None = None,
    marker_link: str | None = None,
) -> str:
    """The original URDF text with the calibrated geometry written into its chain's joints.

    The patched file is the robot's own: a calibration from external measurements (motion
    capture, a tracker) fits where the measurement system stands (``T_ms``) and where the
    measured marker sits on the tool (``T_bm``) together with the robot's geometry. Those are
    the measurement setup's, not the robot's, and are not written into its joints: a
    `CalibrationResult` is split (`CalibrationResult.robot_model`), a calibrated description
    carries them apart (``measurement_frame``, ``marker_frame``, as ``kinchain calibrate -o``
    writes it). Only the chain's calibrated change goes into the joint origins, and every link
    of the chain moves by what that change implies (millimetres). On request the setup is
    added as fixed links of its own (`measurement_link`, `marker_link`), which change no link
    of the robot.

    Parameters
    ----------
    original : path or str or bytes
        The user's URDF file (a ``.urdf`` path) or its text. A xacro file is refused: patch the
        URDF it expands to.
    calibrated : CalibrationResult, KinematicModel, Chain, name or file
        The calibrated robot: a `kinchain.calibration.calibrate` result or its
        `KinematicModel` (``result.model``), a `Chain`, or anything `kinchain.load` takes (a
        calibrated description file). Its joints
        are those of the chain `base` -> `tip` of the URDF, in order, in the same base frame.
    base, tip : str, optional
        The chain in the URDF (defaults as in `kinchain.load`).
    check_tol : float
        The patched file's FK must equal the calibrated model's to this (m, rad).
    root_measured : bool
        The measurements were taken in the robot's base frame itself (the chain's base link;
        no motion-capture registration): the calibrated base correction is then the robot's
        geometry and goes into the first joint's origin.
    tip_measured : bool
        The measured point or frame is the tip link's own frame (e.g. a tracked tool centre
        point): the calibrated tool correction goes into the tip joint's origin. By default the
        tip link keeps its frame on the calibrated chain and the marker stays apart.
    measurement_link, marker_link : str, optional
        Add a link of this name for the measurement frame (a child of the chain's base link, by
        a fixed joint ``<base>_to_<name>`` whose origin is ``T_sm``) and for the marker (a
        child of the tip link, fixed joint ``<tip>_to_<name>``, origin ``T_bm``), inserted
        before ``</robot>``. Needs a calibrated model that carries its setup.

    Returns
    -------
    str
        The patched URDF: the same bytes as the original except the ``xyz`` / ``rpy`` values of
        the chain joints' ``<origin>`` (an ``<origin>`` element is added to a chain joint that
        had none) and, where it must change, ``<axis xyz>``.

    Raises
    ------
    KinchainError
        A chain with mimic joints, a calibrated model with other joints, a calibrated tip that
        the URDF cannot hold (see `patched_geometry`), or a failed FK check.
    """
    if isinstance(original, (str, os.PathLike)) and not str(original).lstrip().startswith("<"):
        if str(original).lower().endswith(".xacro"):
            raise KinchainError(
                f"{original}: a xacro file cannot be patched in place; expand it first "
                "(xacro file.xacro > file.urdf) and patch the URDF"
            )
    data, source = read_urdf_text(original)
    robot = parse_urdf(original)
    nominal = chain_from_urdf(robot, base, tip)
    base = nominal.frame_names[0]
    tip = nominal.frame_names[-1]
    if nominal.coupling is not None:
        raise KinchainError(
            f"{source}: the chain {base!r} -> {tip!r} has mimic joints; patching it is not supported"
        )
    from kinchain.deploy import robot_frame_table

    table = robot_frame_table(calibrated, root_measured=root_measured, tip_measured=tip_measured)
    cal = _as_calibrated_chain(calibrated if table is None else table)
    if cal.n_joints != nominal.n_joints or cal.joint_types != nominal.joint_types:
        raise KinchainError(
            f"the calibrated model has joints {list(cal.joint_types)}, the URDF chain {base!r} -> {tip!r} "
            f"has {list(nominal.joint_types)}"
        )
    if cal.coupling is not None:
        raise KinchainError("a calibrated chain with mimic couplings cannot be patched into a URDF")
    setup = table is not None and table.has_setup
    if (measurement_link or marker_link) and not setup:
        raise KinchainError(
            "--measurement-frame/--marker-link (measurement_link/marker_link) need a calibrated model that "
            "carries its measurement setup (a CalibrationResult, or a description written by kinchain calibrate -o)"
        )
    names = {lk.name for lk in robot.links} | {j.name for j in robot.joints}
    for new_link, parent in ((measurement_link, base), (marker_link, tip)):
        if new_link is None:
            continue
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.:/-]*", new_link):
            raise KinchainError(f"expected a link name of letters, digits and _ . : / -, got {new_link!r}")
        for nm in (new_link, f"{parent}_to_{new_link}"):
            if nm in names:
                raise KinchainError(f"{source}: {nm!r} exists already; name a new link for the measurement setup")
    if measurement_link is not None and measurement_link == marker_link:
        raise KinchainError(f"expected two different link names for the measurement frame and the marker, "
                            f"got {measurement_link!r} for both")
    if not setup:
        far = float(np.linalg.norm(cal.home[:3, 3] - nominal.home[:3, 3]))
        if far > _FAR:
            warnings.warn(
                f"the calibrated model's tip lies {far * 1e3:.1f} mm from the URDF's at q = 0 and it carries no "
                "measurement_frame: a model fitted in a measurement frame (a description written before kinchain "
                "kept the frame apart)? The patched links would move by as much; write the calibration again with "
                "`kinchain calibrate ... -o CAL.toml` and patch from that",
                UrdfWarning,
                stacklevel=2,
            )
    path = robot.path(base, tip)
    moving_axes: list[FloatArray | None] = [None]
    for j in path:
        moving_axes.append(np.asarray(j.axis, dtype=float) if j.is_moving else None)
    Hn, new_axes = patched_geometry(nominal, moving_axes, cal)

    where = _locate(data)
    nl = b"\r\n" if b"\r\n" in data else b"\n"  # an added element follows the file's line ends
    edits: list[tuple[int, int, bytes]] = []
    for f, j in enumerate(path, start=1):
        old = j.origin.matrix
        new = _inv(Hn[f - 1]) @ Hn[f]
        loc = where.get(j.name)
        if loc is None:  # pragma: no cover - parse_urdf read it from the same bytes
            raise KinchainError(f"{source}: joint {j.name!r} not found in the text")
        if np.abs(new - old).max() > _KEEP:
            o = origin_from_matrix(new)
            vals = {"xyz": _vec(o.xyz), "rpy": _vec(o.rpy)}
            if "origin" in loc:
                a, b = _start_tag(data, loc["origin"])
                edits.append((a, b, _set_attrs(data[a:b], vals)))
            else:
                a, b = _start_tag(data, loc["joint"])
                ind = _line_indent(data, a)
                elem = f'<origin xyz="{vals["xyz"]}" rpy="{vals["rpy"]}"/>'.encode()
                edits.append((b, b, nl + ind + b"  " + elem))
        ax = new_axes[f]
        if ax is not None:
            if "axis" in loc:
                a, b = _start_tag(data, loc["axis"])
                edits.append((a, b, _set_attrs(data[a:b], {"xyz": _vec(ax)})))
            else:
                a, b = _start_tag(data, loc["joint"])
                ind = _line_indent(data, a)
                edits.append((b, b, nl + ind + b"  " + f'<axis xyz="{_vec(ax)}"/>'.encode()))
    extra: list[tuple[str, str, FloatArray]] = []
    if setup:
        assert table is not None
        E = np.eye(4) if table.measurement_frame is None else np.asarray(table.measurement_frame)
        mk = np.eye(4) if table.marker_frame is None else np.asarray(table.marker_frame)
        if measurement_link is not None:
            extra.append((base, measurement_link, _inv(E)))
        if marker_link is not None:
            extra.append((tip, marker_link, mk))
    if extra:
        end = data.rfind(b"</robot>")
        if end < 0:  # pragma: no cover - parse_urdf read a <robot> element
            raise KinchainError(f"{source}: no </robot> end tag")
        ind = _line_indent(data, data.rfind(b"<joint", 0, end)) or b"  "
        block = b""
        for parent, child, T in extra:
            o = origin_from_matrix(T)
            block += (
                ind + f'<link name="{child}"/>'.encode() + nl
                + ind + f'<joint name="{parent}_to_{child}" type="fixed">'.encode() + nl
                + ind + f'  <parent link="{parent}"/>'.encode() + nl
                + ind + f'  <child link="{child}"/>'.encode() + nl
                + ind + f'  <origin xyz="{_vec(o.xyz)}" rpy="{_vec(o.rpy)}"/>'.encode() + nl
                + ind + b"</joint>" + nl
            )
        start = data.rfind(b"\n", 0, end) + 1
        at = start if not data[start:end].strip() else end
        edits.append((at, at, block))
    out = bytearray(data)
    for a, b, rep in sorted(edits, key=lambda e: e[0], reverse=True):
        out[a:b] = rep
    text = bytes(out)
    _check(text, cal, base, tip, check_tol)
    for parent, child, T in extra:
        _check_fixed(text, parent, child, T, check_tol)
    try:
        return text.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise KinchainError(f"{source}: not UTF-8 text ({exc.reason} at byte {exc.start}); "
                            "convert the URDF to UTF-8 to patch it") from None


def _check_fixed(text: bytes, parent: str, child: str, T: FloatArray, tol: float) -> None:
    """The added link `child` sits at `T` in `parent`."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UrdfWarning)
        robot = parse_urdf(text)
    got = robot.joint(f"{parent}_to_{child}").origin.matrix
    err = np.abs(got - T).max()
    if not err <= max(tol, 1e-9):
        raise KinchainError(  # pragma: no cover - a defect, not an input error
            f"patched URDF: link {child!r} is {err:.3g} off the measurement setup"
        )


def _check(text: bytes, cal: Chain, base: str, tip: str, tol: float) -> None:
    """The patched file's FK equals the calibrated chain's at the tip (random q and q = 0)."""
    with warnings.catch_warnings():  # the original's warnings were issued once already
        warnings.simplefilter("ignore", UrdfWarning)
        got = chain_from_urdf(parse_urdf(text), base, tip)
    rng = np.random.default_rng(0)
    q = np.concatenate([np.zeros((1, cal.dof)), rng.uniform(-np.pi, np.pi, (64, cal.dof))])
    err = np.abs(got.fk(q) - cal.fk(q)).max()
    if not err <= tol:
        raise KinchainError(  # pragma: no cover - a defect, not an input error
            f"patched URDF: FK differs from the calibrated model by {err:.3g} (> {tol:g})"
        )
