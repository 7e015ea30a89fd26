"""Reading URDF (and xacro) files into a `UrdfRobot`, safely, with line numbers.

The XML layer, shared with the MJCF reader, is `kinchain._xml`: `defusedxml.sax` with document
type declarations refused outright (no entities to expand, no external entities or DTDs to
fetch), inputs larger than `max_bytes` refused before parsing, and an element tree that keeps
the line of every start tag, so that every problem names the file, the element and the line.

One pass over that tree both builds the model and collects every problem (`Problem`):
`parse_urdf` raises on the first error (warnings go through `warnings.warn`), while
`check_urdf` returns them all.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from kinchain._optional import require
from kinchain._validation import KinchainError
from kinchain._xml import Node, ReadError, clip, cycles, name_list, parse_xml, read_bounded
from kinchain.urdf.model import (
    URDF_JOINT_TYPES,
    Collision,
    Dynamics,
    Geometry,
    Inertial,
    Joint,
    Limit,
    Link,
    Material,
    Mimic,
    Origin,
    UrdfRobot,
    UrdfWarning,
    Visual,
)

__all__ = [
    "DEFAULT_MAX_BYTES",
    "Problem",
    "UrdfWarning",
    "XacroWarning",
    "check_urdf",
    "parse_urdf",
    "read_urdf_text",
]

#: Largest URDF (or xacro) input accepted, in bytes (16 MiB; published robots are under 1 MiB).
DEFAULT_MAX_BYTES = 16 * 1024 * 1024
#: |axis| may differ from 1 by this much before normalising it warns.
AXIS_WARN_TOL = 1e-6


@dataclass(frozen=True)
class Problem:
    """One problem found in a URDF file.

    Attributes
    ----------
    severity : {"error", "warning"}
    message : str
    element : str
        What it is about, e.g. ``joint 'elbow'`` or ``<robot>``.
    line : int or None
        Line of the element's start tag in the source.
    source : str
        The file name (or ``<string>``).
    """

    severity: Literal["error", "warning"]
    message: str
    element: str
    line: int | None
    source: str

    def __str__(self) -> str:
        return f"{self.where}: {self.severity}: {self.element}: {self.message}"

    @property
    def where(self) -> str:
        """``file:line`` (or just the file)."""
        return self.source if self.line is None else f"{self.source}:{self.line}"


def _read_bytes(path: Path, max_bytes: int) -> bytes:
    try:
        data = read_bounded(path, max_bytes)
    except ReadError as exc:
        raise KinchainError(f"{path}: {exc}") from None
    if len(data) > max_bytes:
        raise KinchainError(f"{path}: larger than the limit of {max_bytes} bytes (max_bytes)")
    return data


def _is_xml_text(src: Any) -> bool:
    return isinstance(src, str) and src.lstrip().startswith("<")


def read_urdf_text(
    src: str | os.PathLike[str] | bytes,
    *,
    xacro_args: Mapping[str, str] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    allow_xacro: bool = False,
) -> tuple[bytes, str]:
    """The URDF bytes of `src` and a name for messages.

    `src` is a path to a ``.urdf`` file, a ``.xacro`` file (expanded with the `xacro`
    package, passing `xacro_args`, only with ``allow_xacro=True``: expansion evaluates the
    file's Python expressions; see `_expand_xacro`), or URDF text (a string starting with
    ``<``, or bytes).
    """
    if not isinstance(max_bytes, int) or max_bytes <= 0:
        raise KinchainError(f"expected `max_bytes` to be a positive integer, got {max_bytes!r}")
    if isinstance(src, bytes):
        if len(src) > max_bytes:
            raise KinchainError(f"<bytes>: larger than the limit of {max_bytes} bytes (max_bytes)")
        return src, "<bytes>"
    if _is_xml_text(src):
        data = str(src).encode("utf-8")
        if len(data) > max_bytes:
            raise KinchainError(f"<string>: larger than the limit of {max_bytes} bytes (max_bytes)")
        return data, "<string>"
    if not isinstance(src, (str, os.PathLike)):
        raise KinchainError(f"expected a URDF path, URDF text or bytes, got {type(src).__name__}")
    path = Path(src)
    data = _read_bytes(path, max_bytes)
    if path.name.lower().endswith(".xacro"):
        return _expand_xacro(path, data, xacro_args, max_bytes, allow_xacro), f"{path} (xacro output)"
    if xacro_args:
        raise KinchainError(f"{path}: xacro arguments given for a file that is not .xacro")
    return data, str(path)


class XacroWarning(UserWarning):
    """Expanding a xacro file (with ``allow_xacro=True``): its Python expressions are run."""


#: Wall-clock and CPU seconds, and address space in bytes, of the process that expands a xacro
#: file (see `kinchain.urdf._xacro_sandbox`); published robots expand in well under a second.
XACRO_TIMEOUT_S = 10
XACRO_MEMORY_BYTES = 1024**3

_XACRO_REFUSED = (
    "refusing to expand a xacro file without an explicit opt-in: xacro evaluates the Python "
    "expressions in the file, so a hostile file can run code; pass allow_xacro=True "
    "(command line: --allow-xacro) for a file you trust"
)


def _expand_xacro(
    path: Path, data: bytes, args: Mapping[str, str] | None, max_bytes: int, allow: bool
) -> bytes:
    if not allow:
        raise KinchainError(f"{path}: {_XACRO_REFUSED}")
    parse_xml(data, str(path), "URDF")  # the same refusals (DTD, entities) before xacro sees the file
    xacro: Any = require("xacro", "xacro", f"{path}: expanding a .xacro file")
    warnings.warn(
        f"{path}: expanding xacro runs the Python expressions in the file (allow_xacro); they run "
        f"restricted, in a separate process limited to {XACRO_TIMEOUT_S} s and "
        f"{XACRO_MEMORY_BYTES >> 20} MiB",
        XacroWarning,
        stacklevel=4,
    )
    request = {
        "path": str(path),
        "args": {str(k): str(v) for k, v in (args or {}).items()},
        "max_bytes": max_bytes,
        "cpu_s": XACRO_TIMEOUT_S,
        "memory": XACRO_MEMORY_BYTES,
        # the worker runs isolated (-I -S): give it our module path (xacro may come from
        # PYTHONPATH, as in a ROS installation) and the folder holding xacro first
        "sys_path": [str(Path(xacro.__file__).resolve().parent.parent), *sys.path],
    }
    out, err, code = _run_limited(
        [sys.executable, "-I", "-S", str(Path(__file__).with_name("_xacro_sandbox.py"))],
        json.dumps(request).encode("utf-8"),
        timeout=XACRO_TIMEOUT_S,
        max_out=max_bytes,
        env={k: v for k, v in os.environ.items() if k.startswith(("ROS_", "AMENT_"))},
    )
    if code == "timeout" or code == -getattr(signal, "SIGXCPU", 24):  # wall clock, or RLIMIT_CPU
        raise KinchainError(f"{path}: xacro expansion took longer than {XACRO_TIMEOUT_S} s; stopped")
    if code == "too large":
        raise KinchainError(f"{path}: the xacro output is larger than {max_bytes} bytes (max_bytes)")
    lines = err.decode("utf-8", "replace").splitlines()
    from kinchain.urdf._xacro_sandbox import ERROR_PREFIX

    mine = [ln[len(ERROR_PREFIX) :] for ln in lines if ln.startswith(ERROR_PREFIX)]
    if code != 0 or mine:
        if mine:
            raise KinchainError(f"{path}: {mine[-1]}")
        why = "ran out of its time or memory limit" if code in (-9, -24, 137, 152) else f"exit {code}"
        raise KinchainError(f"{path}: xacro expansion failed ({why})")
    for ln in [ln for ln in lines if ln.strip()][:5]:
        warnings.warn(f"{path}: xacro: {ln.strip()}", XacroWarning, stacklevel=4)
    return out


def _run_limited(
    cmd: list[str], stdin: bytes, *, timeout: float, max_out: int, env: dict[str, str]
) -> tuple[bytes, bytes, int | str]:
    """Run `cmd`, feeding `stdin`; its stdout (at most `max_out` bytes), stderr (at most 64 KiB)
    and exit code, or "timeout"/"too large" (the process is killed)."""
    import selectors
    import subprocess
    import time

    proc = subprocess.Popen(
        cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env
    )
    assert proc.stdin and proc.stdout and proc.stderr
    if os.name == "nt":  # pragma: no cover - selectors do not take pipes on Windows
        try:
            out, err = proc.communicate(stdin, timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            return b"", b"", "timeout"
        if len(out) > max_out:
            return b"", b"", "too large"
        return out, err[:65536], proc.returncode
    try:
        proc.stdin.write(stdin)
        proc.stdin.close()
    except BrokenPipeError:  # pragma: no cover - the worker died at once
        pass
    out_fd, err_fd = proc.stdout.fileno(), proc.stderr.fileno()
    bufs: dict[int, bytearray] = {out_fd: bytearray(), err_fd: bytearray()}
    caps = {out_fd: max_out, err_fd: 65536}
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    sel.register(proc.stderr, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    result: int | str | None = None
    try:
        while sel.get_map():
            left = deadline - time.monotonic()
            if left <= 0:
                result = "timeout"
                break
            for key, _ in sel.select(min(left, 1.0)):
                chunk = os.read(key.fd, 65536)
                if not chunk:
                    sel.unregister(key.fileobj)
                    continue
                buf = bufs[key.fd]
                buf += chunk
                if len(buf) > caps[key.fd]:
                    if key.fd == out_fd:
                        result = "too large"
                        break
                    del buf[caps[key.fd] :]
            if result is not None:
                break
    except BaseException:  # an interrupt or SIGTERM: the worker must not outlive us
        result = "interrupted"
        raise
    finally:
        sel.close()
        if result is not None:
            proc.kill()
        try:
            code = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:  # pragma: no cover - closed its pipes but runs on
            proc.kill()
            code = proc.wait()
            result = result or "timeout"
        proc.stdout.close()
        proc.stderr.close()
    if result is not None:
        return b"", b"", result
    return bytes(bufs[out_fd]), bytes(bufs[err_fd]), code


# ------------------------------------------------------------------------------ model layer
class _Builder:
    def __init__(self, source: str) -> None:
        self.source = source
        self.problems: list[Problem] = []

    def error(self, element: str, line: int | None, msg: str) -> None:
        self.problems.append(
            Problem("error", clip(msg, 600), clip(element, 120), line, self.source)
        )

    def warn(self, element: str, line: int | None, msg: str) -> None:
        self.problems.append(
            Problem("warning", clip(msg, 600), clip(element, 120), line, self.source)
        )

    # ---- numbers
    def floats(
        self,
        node: Node | None,
        attr: str,
        n: int,
        default: tuple[float, ...],
        what: str,
        *,
        required: bool = False,
        allow_inf: bool = False,
    ) -> tuple[float, ...]:
        if node is None:
            return default
        text = node.attrib.get(attr)
        if text is None:
            if required:
                self.error(what, node.line, f"<{node.tag}> is missing the attribute `{attr}`")
            return default
        parts = text.split(maxsplit=n)  # never more than n + 1 pieces, whatever the length
        if len(parts) != n:
            got = str(len(parts)) if len(parts) <= n else "more"
            self.error(
                what,
                node.line,
                f'<{node.tag} {attr}="{clip(text, 80)}">: expected {n} '
                f"number{'s' if n > 1 else ''}, got {got}",
            )
            return default
        out = []
        for p in parts:
            try:
                if "_" in p:  # Python's float() takes "1_000"; URDF readers do not
                    raise ValueError(p)
                x = float(p)
            except ValueError:
                self.error(
                    what,
                    node.line,
                    f'<{node.tag} {attr}="{clip(text, 80)}">: {p!r} is not a number',
                )
                return default
            if math.isnan(x) or (math.isinf(x) and not allow_inf):
                self.error(
                    what,
                    node.line,
                    f'<{node.tag} {attr}="{clip(text, 80)}">: expected finite numbers, got {p!r}',
                )
                return default
            out.append(x)
        return tuple(out)

    def number(
        self,
        node: Node | None,
        attr: str,
        default: float,
        what: str,
        *,
        required: bool = False,
        allow_inf: bool = False,
    ) -> float:
        return self.floats(node, attr, 1, (default,), what, required=required, allow_inf=allow_inf)[
            0
        ]

    def origin(self, parent: Node, what: str) -> Origin:
        nodes = parent.findall("origin")
        if not nodes:
            return Origin()
        if len(nodes) > 1:
            self.warn(what, nodes[1].line, "several <origin> elements; the first one is used")
        o = nodes[0]
        xyz = self.floats(o, "xyz", 3, (0.0, 0.0, 0.0), what)
        rpy = self.floats(o, "rpy", 3, (0.0, 0.0, 0.0), what)
        return Origin(xyz=(xyz[0], xyz[1], xyz[2]), rpy=(rpy[0], rpy[1], rpy[2]))

    # ---- links
    def geometry(self, parent: Node, what: str) -> Geometry | None:
        g = parent.find("geometry")
        if g is None:
            self.warn(what, parent.line, f"<{parent.tag}> has no <geometry>")
            return None
        shapes = [c for c in g.children]
        if len(shapes) != 1:
            self.warn(what, g.line, f"<geometry> should hold exactly one shape, got {len(shapes)}")
            if not shapes:
                return None
        s = shapes[0]
        if s.tag == "box":
            size = self.floats(s, "size", 3, (0.0, 0.0, 0.0), what, required=True)
            return Geometry("box", size=(size[0], size[1], size[2]))
        if s.tag in ("cylinder", "capsule"):
            return Geometry(
                s.tag,
                radius=self.number(s, "radius", 0.0, what, required=True),
                length=self.number(s, "length", 0.0, what, required=True),
            )
        if s.tag == "sphere":
            return Geometry("sphere", radius=self.number(s, "radius", 0.0, what, required=True))
        if s.tag == "mesh":
            fn = s.attrib.get("filename")
            if not fn:
                self.error(what, s.line, "<mesh> is missing the attribute `filename`")
            scale = None
            if "scale" in s.attrib:
                sc = self.floats(s, "scale", 3, (1.0, 1.0, 1.0), what)
                scale = (sc[0], sc[1], sc[2])
            return Geometry("mesh", filename=fn, scale=scale)
        self.warn(what, s.line, f"unknown geometry <{s.tag}>; kept as a named shape only")
        return Geometry(s.tag)

    def material(self, m: Node, what: str) -> Material:
        rgba = None
        c = m.find("color")
        if c is not None:
            v = self.floats(c, "rgba", 4, (0.0, 0.0, 0.0, 1.0), what, required=True)
            rgba = (v[0], v[1], v[2], v[3])
        t = m.find("texture")
        return Material(
            name=m.attrib.get("name"),
            rgba=rgba,
            texture=None if t is None else t.attrib.get("filename"),
        )

    def link(self, node: Node) -> Link | None:
        name = node.attrib.get("name")
        if not name:
            self.error("<link>", node.line, "a <link> is missing the attribute `name`")
            return None
        what = f"link {name!r}"
        inertial = None
        inn = node.find("inertial")
        if inn is not None:
            mass_node = inn.find("mass")
            if mass_node is None:
                self.error(what, inn.line, "<inertial> has no <mass>")
            mass = self.number(mass_node, "value", 0.0, what, required=True)
            if mass < 0:
                self.error(what, inn.line, f"negative mass {mass}")
            ine = inn.find("inertia")
            if ine is None:
                self.error(what, inn.line, "<inertial> has no <inertia>")
            inertia = tuple(
                self.number(ine, k, 0.0, what, required=True)
                for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            )
            inertial = Inertial(self.origin(inn, what), mass, inertia)  # type: ignore[arg-type]
        visuals = []
        for v in node.findall("visual"):
            mat = v.find("material")
            visuals.append(
                Visual(
                    self.origin(v, what),
                    self.geometry(v, what),
                    v.attrib.get("name"),
                    None if mat is None else self.material(mat, what),
                )
            )
        collisions = [
            Collision(self.origin(c, what), self.geometry(c, what), c.attrib.get("name"))
            for c in node.findall("collision")
        ]
        return Link(name, inertial, tuple(visuals), tuple(collisions), node.line)

    # ---- joints
    def joint(self, node: Node) -> Joint | None:
        name = node.attrib.get("name")
        if not name:
            self.error("<joint>", node.line, "a <joint> is missing the attribute `name`")
            return None
        what = f"joint {name!r}"
        jtype = node.attrib.get("type")
        if jtype is None:
            self.error(what, node.line, "missing the attribute `type`")
        elif jtype not in URDF_JOINT_TYPES:
            self.error(
                what,
                node.line,
                f"unknown joint type {jtype!r}; expected one of {list(URDF_JOINT_TYPES)}",
            )
        ends = {}
        for end in ("parent", "child"):
            e = node.find(end)
            link = None if e is None else e.attrib.get("link")
            if not link:
                self.error(what, node.line if e is None else e.line, f'missing <{end} link="...">')
            ends[end] = link
        origin = self.origin(node, what)
        axis_node = node.find("axis")
        raw = self.floats(
            axis_node, "xyz", 3, (1.0, 0.0, 0.0), what, required=axis_node is not None
        )
        axis_raw = (raw[0], raw[1], raw[2])
        axis = axis_raw
        norm = math.sqrt(sum(a * a for a in raw))
        if jtype in ("revolute", "continuous", "prismatic", "planar"):
            line = node.line if axis_node is None else axis_node.line
            if not math.isfinite(norm):
                self.error(what, line, f"the axis {list(raw)} has a non-finite length (it overflows)")
            elif norm < 1e-12:
                self.error(what, line, f"the axis {list(raw)} is zero")
            else:
                if abs(norm - 1.0) > AXIS_WARN_TOL:
                    self.warn(
                        what,
                        line,
                        f"the axis {list(raw)} has length {norm:.6g}; it is normalised to "
                        f"{[round(a / norm, 6) for a in raw]} so that q stays an angle (rad) "
                        "or a distance (m)",
                    )
                if norm != 1.0:
                    axis = (raw[0] / norm, raw[1] / norm, raw[2] / norm)
        limit = None
        ln = node.find("limit")
        if ln is not None:
            limit = Limit(
                lower=self.number(ln, "lower", 0.0, what, allow_inf=True),
                upper=self.number(ln, "upper", 0.0, what, allow_inf=True),
                effort=self.number(ln, "effort", 0.0, what, allow_inf=True),
                velocity=self.number(ln, "velocity", 0.0, what, allow_inf=True),
            )
            if jtype in ("revolute", "prismatic") and not {"lower", "upper"} <= set(ln.attrib):
                missing = sorted({"lower", "upper"} - set(ln.attrib))
                self.warn(
                    what,
                    ln.line,
                    f"<limit> without {' and '.join(missing)}: taken as 0 (the URDF default), "
                    f"so the limits are [{limit.lower:g}, {limit.upper:g}]",
                )
            if limit.lower > limit.upper and jtype in ("revolute", "prismatic"):
                self.error(what, ln.line, f"lower limit {limit.lower} > upper limit {limit.upper}")
        elif jtype in ("revolute", "prismatic"):
            self.warn(what, node.line, f"a {jtype} joint without <limit>; taken as unbounded")
        dyn = None
        dn = node.find("dynamics")
        if dn is not None:
            dyn = Dynamics(
                self.number(dn, "damping", 0.0, what), self.number(dn, "friction", 0.0, what)
            )
        mimic = None
        mn = node.find("mimic")
        if mn is not None:
            ref = mn.attrib.get("joint")
            if not ref:
                self.error(what, mn.line, "<mimic> is missing the attribute `joint`")
            else:
                mimic = Mimic(
                    ref,
                    self.number(mn, "multiplier", 1.0, what),
                    self.number(mn, "offset", 0.0, what),
                )
        if not (ends["parent"] and ends["child"]):
            return None
        # a joint with errors is still returned, so that the tree checks see its links; the
        # errors recorded above keep it out of any model
        return Joint(
            name,
            jtype or "<missing>",
            ends["parent"],
            ends["child"],
            origin,
            axis,
            axis_raw,
            limit,
            dyn,
            mimic,
            node.line,
        )

    # ---- the whole robot
    def robot(self, root: Node) -> UrdfRobot | None:
        if root.tag != "robot":
            self.error(f"<{root.tag}>", root.line, "the root element is not <robot>")
            return None
        name = root.attrib.get("name")
        if not name:
            self.warn("<robot>", root.line, "the <robot> has no `name`")
        links: list[Link] = []
        joints: list[Joint] = []
        materials: list[Material] = []
        link_lines: dict[str, int] = {}
        joint_lines: dict[str, int] = {}
        for node in root.children:
            if node.tag == "link":
                lk = self.link(node)
                if lk is None:
                    continue
                if lk.name in link_lines:
                    self.error(
                        f"link {lk.name!r}",
                        node.line,
                        f"duplicate link name (first at line {link_lines[lk.name]})",
                    )
                    continue
                link_lines[lk.name] = node.line
                links.append(lk)
            elif node.tag == "joint":
                jn = node.attrib.get("name")
                if jn and jn in joint_lines:
                    self.error(
                        f"joint {jn!r}",
                        node.line,
                        f"duplicate joint name (first at line {joint_lines[jn]})",
                    )
                    continue
                if jn:
                    joint_lines[jn] = node.line
                j = self.joint(node)
                if j is not None:
                    joints.append(j)
            elif node.tag == "material":
                materials.append(self.material(node, f"material {node.attrib.get('name')!r}"))
            elif node.tag.startswith("xacro:"):
                self.error(
                    f"<{node.tag}>",
                    node.line,
                    "an unexpanded xacro element; load the .xacro file "
                    "(pip install 'kinchain[xacro]')",
                )
        if not links:
            self.error("<robot>", root.line, "the robot has no links")
        self._check_tree(links, joints, root)
        self._check_mimic(joints)
        if any(p.severity == "error" for p in self.problems):
            return None
        return UrdfRobot(
            name or "robot", tuple(links), tuple(joints), tuple(materials), self.source
        )

    def _check_tree(self, links: list[Link], joints: list[Joint], root: Node) -> None:
        names = {lk.name for lk in links}
        parent_of: dict[str, Joint] = {}
        for j in joints:
            what = f"joint {j.name!r}"
            for end, link in (("parent", j.parent), ("child", j.child)):
                if link not in names:
                    self.error(what, j.line, f"the {end} link {link!r} is not defined")
            if j.parent == j.child:
                self.error(what, j.line, f"the parent and the child are the same link {j.parent!r}")
                continue
            if j.child in parent_of:
                self.error(
                    what,
                    j.line,
                    f"link {j.child!r} already has the parent joint "
                    f"{parent_of[j.child].name!r} (line {parent_of[j.child].line}); "
                    "a URDF must be a tree",
                )
                continue
            parent_of[j.child] = j
        # cycles: each link has one parent, so following parents finds every cycle in O(n)
        up = {child: j.parent for child, j in parent_of.items()}
        on_cycle: set[str] = set()
        for cyc in cycles(up):
            on_cycle.update(cyc)
            js = [parent_of[lk].name for lk in cyc]
            self.error(
                f"joint {js[0]!r}",
                parent_of[cyc[0]].line,
                f"the joints {name_list(js)} form a cycle through links {name_list(cyc)}",
            )
        roots = [lk.name for lk in links if lk.name not in parent_of]
        if len(roots) > 1:
            self.error(
                "<robot>",
                root.line,
                f"several root links {name_list(roots)} (links that are no joint's child); "
                "a URDF must be one tree",
            )
        elif not roots and links and not on_cycle:  # pragma: no cover - implies a cycle
            self.error("<robot>", root.line, "no root link")

    def _check_mimic(self, joints: list[Joint]) -> None:
        by_name = {j.name: j for j in joints}
        nxt: dict[str, str] = {}
        for k, j in enumerate(joints):
            if j.mimic is None:
                continue
            what = f"joint {j.name!r}"
            ref = by_name.get(j.mimic.joint)
            if j.type not in ("revolute", "continuous", "prismatic"):
                self.warn(what, j.line, f"<mimic> on a {j.type} joint is ignored")
                continue
            if ref is None:
                self.warn(
                    what,
                    j.line,
                    f"mimics the unknown joint {j.mimic.joint!r}; the <mimic> is "
                    "ignored and the joint is an actuated coordinate",
                )
                joints[k] = by_name[j.name] = replace(j, mimic=None)
                continue
            if ref.name == j.name:
                self.error(what, j.line, "mimics itself")
                continue
            if not ref.is_moving:
                self.error(what, j.line, f"mimics the {ref.type} joint {ref.name!r}")
                continue
            nxt[j.name] = ref.name
        for cyc in cycles(nxt):
            j = by_name[cyc[0]]
            self.error(f"joint {j.name!r}", j.line, f"mimic loop {name_list([*cyc, cyc[0]])}")


def _build(
    src: Any, xacro_args: Mapping[str, str] | None, max_bytes: int, allow_xacro: bool = False
) -> tuple[UrdfRobot | None, list[Problem]]:
    data, source = read_urdf_text(
        src, xacro_args=xacro_args, max_bytes=max_bytes, allow_xacro=allow_xacro
    )
    root = parse_xml(data, source, "URDF")
    b = _Builder(source)
    robot = b.robot(root)
    return robot, b.problems


def parse_urdf(
    src: str | os.PathLike[str] | bytes,
    *,
    xacro_args: Mapping[str, str] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    allow_xacro: bool = False,
) -> UrdfRobot:
    """Parse a URDF file, a xacro file or URDF text into a `UrdfRobot`.

    Parameters
    ----------
    src : str, path or bytes
        A ``.urdf`` path, a ``.xacro`` path (expanded with the `xacro` package, an optional
        extra: ``pip install 'kinchain[xacro]'``), or URDF text (a string starting with ``<``).
    xacro_args : mapping, optional
        xacro arguments (``name -> value``) for a ``.xacro`` file.
    max_bytes : int
        Inputs larger than this are refused.
    allow_xacro : bool
        A ``.xacro`` file is refused unless this is True: xacro evaluates the Python
        expressions in the file. With it, expansion runs in a separate, restricted,
        time- and memory-limited process and a `XacroWarning` says so.

    Raises
    ------
    KinchainError
        On the first error, as ``file:line: error: element: message`` (with the number of
        further problems; `check_urdf` lists them all). Warnings (e.g. a non-unit axis that
        was normalised) are issued as `UrdfWarning`.

    Examples
    --------
    >>> robot = parse_urdf('<robot name="r"><link name="a"/><link name="b"/>'
    ...     '<joint name="j" type="continuous"><parent link="a"/><child link="b"/>'
    ...     '<axis xyz="0 0 1"/></joint></robot>')
    >>> robot.root, robot.leaves, robot.dof
    ('a', ('b',), 1)
    """
    robot, problems = _build(src, xacro_args, max_bytes, allow_xacro)
    # detection order: element errors come before the tree errors they cause
    errors = [p for p in problems if p.severity == "error"]
    if errors:
        more = len(errors) - 1
        extra = (
            f" (and {more} more error{'s' if more > 1 else ''}; `kinchain check` lists them)"
            if more
            else ""
        )
        raise KinchainError(f"{errors[0]}{extra}")
    for p in problems:
        warnings.warn(f"{p.where}: {p.element}: {p.message}", UrdfWarning, stacklevel=2)
    assert robot is not None
    return robot


def check_urdf(
    src: str | os.PathLike[str] | bytes,
    *,
    xacro_args: Mapping[str, str] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    allow_xacro: bool = False,
) -> list[Problem]:
    """Every problem in a URDF: a list of `Problem` (errors and warnings), empty if none.

    A file that is not well-formed XML (or is refused: DTD, too large) gives a single error,
    since nothing after that point can be read. A file that cannot be read raises
    `KinchainError`.
    """
    return check_and_build(src, xacro_args=xacro_args, max_bytes=max_bytes, allow_xacro=allow_xacro)[1]


def check_and_build(
    src: str | os.PathLike[str] | bytes,
    *,
    xacro_args: Mapping[str, str] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    allow_xacro: bool = False,
) -> tuple[UrdfRobot | None, list[Problem]]:
    """`check_urdf`'s problems and, when none is an error, the `UrdfRobot` (else None), from
    one read (and xacro expansion) of the file; warnings are listed, not issued."""
    try:
        robot, problems = _build(src, xacro_args, max_bytes, allow_xacro)
        problems = _by_line(problems)
    except KinchainError as exc:
        text = str(exc)
        if (
            isinstance(src, (str, os.PathLike))
            and not _is_xml_text(src)
            and not Path(src).is_file()
        ):
            raise
        source, line, msg = _split_location(text)
        element = "<xacro>" if "xacro" in msg.split(":")[0] else "<xml>"
        return None, [Problem("error", msg, element, line, source)]
    return robot, problems


def _by_line(problems: list[Problem]) -> list[Problem]:
    """Problems in the order of their lines (stable: same line, order of detection)."""
    return sorted(problems, key=lambda p: 0 if p.line is None else p.line)


def _split_location(text: str) -> tuple[str, int | None, str]:
    head, sep, msg = text.partition(": ")
    if not sep:
        return "<urdf>", None, text
    src, colon, line = head.rpartition(":")
    if colon and line.isdigit():
        return src, int(line), msg
    return head, None, msg
