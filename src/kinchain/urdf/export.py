"""Writing URDF: any `Chain` (from DH, PoE, a built-in or a URDF) and whole `UrdfRobot` models.

`chain_to_urdf` turns the chain's space screws and frame home poses into URDF links and joints:
each named frame becomes a link; a moving joint's child link is the first frame after it when
that frame lies on the joint axis (always so for chains read from URDF, so a round trip keeps
the links), otherwise an extra link ``<joint>_axis`` is placed on the axis, at the point nearest
the previous link's origin, with the previous link's orientation, and the named frame hangs from
it by a fixed joint. Origins are written as ``xyz``/``rpy`` with the shortest text that reads back exactly (17
significant digits at most), values within 1e-12 of an integer or a short decimal as that
number (``0.68``, not ``0.6799999999999999``), so that the URDF forward kinematics equals the
chain's to ~1e-12.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from kinchain._validation import KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.urdf.tree import Geometry, Link, Material, Origin, UrdfTree

__all__ = ["chain_to_urdf", "origin_from_matrix", "robot_to_urdf", "save_urdf", "to_urdf"]

#: Stand-in for an infinite limit of a prismatic joint in a URDF file (which has no ``inf``).
UNBOUNDED = 1e300


#: A value within this of a round number (an integer or a decimal of at most 6 places) is
#: written as that number: ``0.6799999999999999`` as ``0.68``, ``-3.77e-49`` as ``0``. (A
#: value that is not rounding noise lands that close to a 6-place decimal with a chance of
#: 2e-6, so measured geometry is left as it is.)
CLEAN_TOL = 1e-12


def _num(x: float) -> str:
    """Shortest text of `x` that reads back exactly (repr), after snapping rounding noise."""
    x = float(x)
    for k in range(7):
        r = round(x, k)
        if abs(x - r) <= CLEAN_TOL:
            x = r
            break
    if x == 0.0:
        return "0"
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def _vec(v: Any) -> str:
    return " ".join(_num(x) for x in v)


def origin_from_matrix(T: Any) -> Origin:
    """The URDF origin (xyz, rpy) of a transform, ``R = Rz(y) Ry(p) Rx(r)``.

    Yaw comes from the first column; pitch and roll are then read off ``Rz(-y) R = Ry(p) Rx(r)``,
    whose entries stay well conditioned even at pitch = ±π/2 (where yaw is arbitrary), so that
    the rotation is rebuilt to ~1e-16 everywhere.
    """
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    yaw = float(np.arctan2(R[1, 0], R[0, 0])) if abs(R[1, 0]) + abs(R[0, 0]) > 1e-300 else 0.0
    cy, sy = np.cos(yaw), np.sin(yaw)
    Rp = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]]) @ R  # Rz(-yaw) R
    pitch = float(np.arctan2(-Rp[2, 0], Rp[0, 0]))
    roll = float(np.arctan2(-Rp[1, 2], Rp[1, 1]))
    p = T[:3, 3]
    return Origin((float(p[0]), float(p[1]), float(p[2])), (roll, pitch, yaw))


def _origin_xml(o: Origin, indent: str) -> str:
    if o.is_identity:
        return ""
    return f'{indent}<origin xyz="{_vec(o.xyz)}" rpy="{_vec(o.rpy)}"/>\n'


def _unique(name: str, used: set[str]) -> str:
    out, k = name, 1
    while out in used:
        k += 1
        out = f"{name}_{k}"
    used.add(out)
    return out


def _limit_value(x: float) -> float:
    return float(np.clip(x, -UNBOUNDED, UNBOUNDED))


def chain_to_urdf(chain: Chain, *, name: str | None = None) -> str:
    """URDF text for a `Chain`, whose forward kinematics equals the chain's.

    Parameters
    ----------
    chain : Chain
    name : str, optional
        The robot name (default: ``chain.name``).

    Returns
    -------
    str
        A URDF document: the chain's frames are links (the first frame is the root when its
        home pose is the identity, otherwise a root link ``world`` is added), moving joints
        are ``revolute`` (``continuous`` when unbounded) or ``prismatic``, mimic couplings are
        ``<mimic>`` elements. Prismatic joints without limits get ±1e300.

    Raises
    ------
    KinchainError
        A helical screw (pitch ≠ 0) or a coupling that is not one ``multiplier · q + offset``
        per joint, which URDF cannot express.
    """
    if not isinstance(chain, Chain):
        raise KinchainError(f"expected `chain` to be a Chain, got {type(chain).__name__}")
    rname = chain.name if name is None else str(name)
    n = chain.n_joints
    homes = chain.frame_homes
    fj = chain.frame_joints
    mimic = _mimic_rows(chain)
    used_links: set[str] = set(chain.frame_names)
    used_joints: set[str] = set(chain.joint_names)
    links: list[str] = []
    joints: list[str] = []

    k0 = 0
    if fj[0] == 0 and np.array_equal(homes[0], np.eye(4)):
        root = chain.frame_names[0]
        k0 = 1
    else:
        root = _unique("world", used_links)
    links.append(root)
    cur, T_cur = root, np.eye(4)

    def fixed(child: str, T_child: np.ndarray) -> None:
        nonlocal cur, T_cur
        jn = _unique(f"{cur}_to_{child}", used_joints)
        o = origin_from_matrix(np.linalg.solve(T_cur, T_child))
        joints.append(
            f'  <joint name={quoteattr(jn)} type="fixed">\n'
            f"    <parent link={quoteattr(cur)}/>\n    <child link={quoteattr(child)}/>\n"
            f"{_origin_xml(o, '    ')}  </joint>\n"
        )
        cur, T_cur = child, T_child

    k = k0
    while k < len(fj) and fj[k] == 0:
        links.append(chain.frame_names[k])
        fixed(chain.frame_names[k], homes[k])
        k += 1
    for i in range(n):
        S = chain.screws[i]
        jtype = chain.joint_types[i]
        jname = chain.joint_names[i]
        w, v = S[:3], S[3:]
        R_cur, o_cur = T_cur[:3, :3], T_cur[:3, 3]
        if jtype == "revolute":
            pitch = float(np.dot(w, v))
            if abs(pitch) > 1e-12:
                raise KinchainError(
                    f"joint {jname!r}: the screw has pitch {pitch:.3g} (helical); "
                    "URDF has no such joint"
                )
            p0 = np.cross(w, v)  # the point of the axis nearest the space origin
            on_axis = p0 + w * np.dot(o_cur - p0, w)
        # the first named frame after this joint is its child if it lies on the axis
        child: str | None = None
        if k < len(fj) and fj[k] == i + 1:
            pk = homes[k][:3, 3]
            if jtype == "prismatic":
                child = chain.frame_names[k]
            else:
                d = (pk - p0) - w * np.dot(pk - p0, w)
                if np.linalg.norm(d) <= 1e-12 * max(1.0, float(np.linalg.norm(pk))):
                    child = chain.frame_names[k]
        if child is not None:
            T_child = homes[k]
            k += 1
        else:
            child = _unique(f"{jname}_axis", used_links)
            T_child = np.eye(4)
            T_child[:3, :3] = R_cur
            T_child[:3, 3] = o_cur if jtype == "prismatic" else on_axis
        links.append(child)
        axis = T_child[:3, :3].T @ (v if jtype == "prismatic" else w)
        axis = np.where(np.abs(axis) < 1e-15, 0.0, axis)  # round-off of a rotated unit axis
        axis = axis / np.linalg.norm(axis)
        lo, hi = (-np.inf, np.inf) if chain.limits is None else chain.limits[i]
        note = ""
        if jtype == "revolute" and np.isinf(lo) and np.isinf(hi):
            # URDF's revolute joint needs limits; a joint whose source gives none is continuous
            # (which pinocchio, for one, models with two coordinates, cos and sin)
            utype, limit = "continuous", ""
            note = "  <!-- continuous: the source gives no limits for this joint -->\n"
        else:
            utype = jtype
            limit = (
                f'    <limit lower="{_num(_limit_value(lo))}" upper="{_num(_limit_value(hi))}" '
                'effort="0" velocity="0"/>\n'
            )
        o = origin_from_matrix(np.linalg.solve(T_cur, T_child))
        mim = ""
        if i in mimic:
            ref, mult, off = mimic[i]
            mim = (
                f"    <mimic joint={quoteattr(ref)} "
                f'multiplier="{_num(mult)}" offset="{_num(off)}"/>\n'
            )
        joints.append(
            f'{note}  <joint name={quoteattr(jname)} type="{utype}">\n'
            f"    <parent link={quoteattr(cur)}/>\n    <child link={quoteattr(child)}/>\n"
            f'{_origin_xml(o, "    ")}    <axis xyz="{_vec(axis)}"/>\n{limit}{mim}  </joint>\n'
        )
        cur, T_cur = child, T_child
        while k < len(fj) and fj[k] == i + 1:
            links.append(chain.frame_names[k])
            fixed(chain.frame_names[k], homes[k])
            k += 1
    body = "".join(f"  <link name={quoteattr(lk)}/>\n" for lk in links) + "".join(joints)
    return (
        f'<?xml version="1.0"?>\n<!-- written by kinchain from chain {escape(chain.name)} -->\n'
        f"<robot name={quoteattr(rname)}>\n{body}</robot>\n"
    )


def _mimic_rows(chain: Chain) -> dict[int, tuple[str, float, float]]:
    """Joint index -> (reference joint, multiplier, offset) for each mimic joint."""
    if chain.coupling is None:
        return {}
    A, off = chain.coupling, chain.coupling_offset
    assert off is not None
    coords = chain.coordinate_names
    coord_rows = {chain.joint_names.index(c) for c in coords}
    out = {}
    for i in range(chain.n_joints):
        nz = np.flatnonzero(A[i])
        if i in coord_rows:
            if off[i] != 0.0:
                raise KinchainError(
                    f"joint {chain.joint_names[i]!r}: a coordinate with a constant offset "
                    f"{off[i]:.6g} cannot be written as URDF"
                )
            continue
        if len(nz) > 1:
            raise KinchainError(
                f"joint {chain.joint_names[i]!r} depends on several coordinates "
                f"{[coords[c] for c in nz]}; URDF <mimic> takes one"
            )
        c = int(nz[0]) if len(nz) else 0
        if not coords:
            raise KinchainError(
                f"joint {chain.joint_names[i]!r} is constant; URDF cannot express it"
            )
        out[i] = (coords[c], float(A[i, c]) if len(nz) else 0.0, float(off[i]))
    return out


# ------------------------------------------------------------------------------ whole robots
def _geometry_xml(g: Geometry | None, ind: str) -> str:
    if g is None:
        return ""
    if g.kind == "box":
        shape = f'<box size="{_vec(g.size or (0, 0, 0))}"/>'
    elif g.kind in ("cylinder", "capsule"):
        shape = f'<{g.kind} radius="{_num(g.radius or 0)}" length="{_num(g.length or 0)}"/>'
    elif g.kind == "sphere":
        shape = f'<sphere radius="{_num(g.radius or 0)}"/>'
    elif g.kind == "mesh":
        sc = "" if g.scale is None else f' scale="{_vec(g.scale)}"'
        shape = f"<mesh filename={quoteattr(g.filename or '')}{sc}/>"
    else:
        shape = f"<{g.kind}/>"
    return f"{ind}<geometry>\n{ind}  {shape}\n{ind}</geometry>\n"


def _material_xml(m: Material, ind: str) -> str:
    attr = "" if m.name is None else f" name={quoteattr(m.name)}"
    inner = ""
    if m.rgba is not None:
        inner += f'{ind}  <color rgba="{_vec(m.rgba)}"/>\n'
    if m.texture is not None:
        inner += f"{ind}  <texture filename={quoteattr(m.texture)}/>\n"
    if not inner:
        return f"{ind}<material{attr}/>\n"
    return f"{ind}<material{attr}>\n{inner}{ind}</material>\n"


def _link_xml(lk: Link) -> str:
    parts = []
    if lk.inertial is not None:
        ii = lk.inertial
        names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        inertia = " ".join(f'{k}="{_num(v)}"' for k, v in zip(names, ii.inertia, strict=True))
        parts.append(
            f"    <inertial>\n{_origin_xml(ii.origin, '      ')}"
            f'      <mass value="{_num(ii.mass)}"/>\n      <inertia {inertia}/>\n    </inertial>\n'
        )
    for vis in lk.visuals:
        nm = "" if vis.name is None else f" name={quoteattr(vis.name)}"
        mat = "" if vis.material is None else _material_xml(vis.material, "      ")
        parts.append(
            f"    <visual{nm}>\n{_origin_xml(vis.origin, '      ')}"
            f"{_geometry_xml(vis.geometry, '      ')}{mat}    </visual>\n"
        )
    for col in lk.collisions:
        nm = "" if col.name is None else f" name={quoteattr(col.name)}"
        parts.append(
            f"    <collision{nm}>\n{_origin_xml(col.origin, '      ')}"
            f"{_geometry_xml(col.geometry, '      ')}    </collision>\n"
        )
    if not parts:
        return f"  <link name={quoteattr(lk.name)}/>\n"
    return f"  <link name={quoteattr(lk.name)}>\n{''.join(parts)}  </link>\n"


def robot_to_urdf(robot: UrdfTree) -> str:
    """The whole `UrdfRobot` as URDF text (links with inertials and geometry, every joint).

    Axes are written normalised (as kinchain uses them); elements kinchain does not model
    (``<transmission>``, ``<gazebo>``, ``<safety_controller>``, ``<calibration>``) are left out.
    """
    if not isinstance(robot, UrdfTree):
        raise KinchainError(f"expected `robot` to be a UrdfRobot, got {type(robot).__name__}")
    out = [f'<?xml version="1.0"?>\n<robot name={quoteattr(robot.name)}>\n']
    out += [_material_xml(m, "  ") for m in robot.materials]
    out += [_link_xml(lk) for lk in robot.links]
    for j in robot.joints:
        inner = (
            f"    <parent link={quoteattr(j.parent)}/>\n    <child link={quoteattr(j.child)}/>\n"
            f"{_origin_xml(j.origin, '    ')}"
        )
        if j.type != "fixed":
            inner += f'    <axis xyz="{_vec(j.axis)}"/>\n'
        if j.limit is not None:
            lm = j.limit
            inner += (
                f'    <limit lower="{_num(lm.lower)}" upper="{_num(lm.upper)}" '
                f'effort="{_num(lm.effort)}" velocity="{_num(lm.velocity)}"/>\n'
            )
        if j.dynamics is not None:
            inner += (
                f'    <dynamics damping="{_num(j.dynamics.damping)}" '
                f'friction="{_num(j.dynamics.friction)}"/>\n'
            )
        if j.mimic is not None:
            inner += (
                f"    <mimic joint={quoteattr(j.mimic.joint)} multiplier="
                f'"{_num(j.mimic.multiplier)}" offset="{_num(j.mimic.offset)}"/>\n'
            )
        out.append(f'  <joint name={quoteattr(j.name)} type="{j.type}">\n{inner}  </joint>\n')
    out.append("</robot>\n")
    return "".join(out)


def to_urdf(model: Any, *, name: str | None = None) -> str:
    """URDF text for a `Chain`, a `DHRobot` (via its chain) or a `UrdfRobot`."""
    from kinchain.kinematics.dh import DHRobot

    if isinstance(model, UrdfTree):
        return robot_to_urdf(model)
    if isinstance(model, DHRobot):
        model = model.to_chain()
    return chain_to_urdf(model, name=name)


def save_urdf(model: Any, path: str | os.PathLike[str], *, name: str | None = None) -> Path:
    """Write `to_urdf(model)` to `path` atomically (complete or not at all); return the path."""
    from kinchain.description import write_atomic

    text = to_urdf(model, name=name)
    p = Path(path)
    write_atomic(p, text)
    return p
