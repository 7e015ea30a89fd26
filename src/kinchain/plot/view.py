"""Interactive browser view of a chain with a slider per joint (extra ``kinchain[view]``, viser).

`ChainViewer` serves a page on the loopback interface only (127.0.0.1): a 3D scene with the
chain's links, joint axes (revolute purple, prismatic orange arrows), its frames as RGB
triads (x red, y green, z blue), {s} and {b} labelled, and the URDF's visual meshes when the
robot came from a URDF whose mesh files are found; a panel with one slider per joint
coordinate (within its limits) and the current pose ``T_sb(q)`` printed in the chosen
minimum coordinates (`kinchain.coords.coords_from_pose`). Moving a slider updates the scene
and the printed pose live.

The server runs in background threads; `ChainViewer.serve_forever` blocks until Ctrl-C,
`ChainViewer.close` stops it.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kinchain._optional import require
from kinchain._validation import FloatArray, KinchainError, check_array
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot
from kinchain.lie.coords import coords_from_pose
from kinchain.plot import style
from kinchain.plot.chain3d import as_chain, joint_axes_at, scene_scale
from kinchain.plot.workspace import sampling_ranges

__all__ = ["REPS", "ChainViewer", "pose_text", "require_viser"]

#: Minimum-coordinate representations the viewer can print (see `coords_from_pose`).
REPS = ("rpy", "euler", "quat", "rotvec")

def require_viser() -> Any:
    """Import viser (the ``view`` extra), or raise a `KinchainError` saying what to install."""
    return require("viser", "view", "the browser view")


def _rgb(hex_color: str) -> tuple[int, int, int]:
    h = hex_color.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


def _allowed(port: int) -> tuple[set[str], set[str]]:
    """The Host headers and the Origins of this server's own page on `port`."""
    hosts = {f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}"}
    return hosts, {f"http://{h}" for h in hosts}


def _guard_request(inner: Any) -> Any:
    """A websockets ``process_request`` that refuses (403) a request whose Host header is not
    this loopback server's (DNS rebinding: a foreign name that resolves to 127.0.0.1) and one
    whose Origin, which browsers send with every websocket handshake, is not the page's own
    (another web site open in the same browser); then hands over to viser's own handler.
    Clients that send no Origin (not browsers: local programs, which could connect anyway)
    pass the Origin check."""
    import http

    def process_request(connection: Any, request: Any) -> Any:
        local = connection.local_address
        hosts, origins = _allowed(int(local[1]) if local else 0)
        host = (request.headers.get("Host") or "").lower()
        origin = request.headers.get("Origin")
        if host not in hosts or (origin is not None and origin.lower() not in origins):
            return connection.respond(
                http.HTTPStatus.FORBIDDEN, "kinchain view: refused a foreign Host or Origin\n"
            )
        return None if inner is None else inner(connection, request)

    return process_request


@contextlib.contextmanager
def _origin_guard() -> Iterator[None]:
    """While viser starts its server, give `websockets.asyncio.server.serve` (which viser calls
    by that name) the `_guard_request` check in front of viser's request handler; viser has no
    option for it. The server keeps the check after the patch is undone."""
    import websockets.asyncio.server as wss

    original = wss.serve

    def serve(*args: Any, **kwargs: Any) -> Any:
        kwargs["process_request"] = _guard_request(kwargs.get("process_request"))
        return original(*args, **kwargs)

    wss.serve = serve  # type: ignore[assignment,misc]
    try:
        yield
    finally:
        wss.serve = original  # type: ignore[misc]


def _check_loopback(host: str) -> str:
    if host == "localhost":
        return "127.0.0.1"
    try:
        ok = ipaddress.ip_address(host).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise KinchainError(
            f"expected a loopback `host` (127.0.0.1, ::1 or localhost), got {host!r}; "
            "the viewer serves on this machine only"
        )
    return host


def pose_text(chain: Chain, q: ArrayLike, rep: str = "rpy", *, seq: str = "ZYX", digits: int = 4) -> str:
    """The pose ``T_sb(q)`` of the end-effector as text in minimum coordinates.

    Parameters
    ----------
    chain : Chain
    q : array_like, shape (dof,)
    rep : {"rpy", "euler", "quat", "rotvec"}
        Orientation part: URDF roll-pitch-yaw (rad), Euler angles of sequence `seq` (rad),
        quaternion (w, x, y, z), or exponential coordinates ω̂θ (rad).
    seq : str
        Euler sequence for ``rep="euler"`` (scipy's convention: upper case intrinsic).

    Returns
    -------
    str
        Lines ``name = value``, orientation first, then the position x, y, z (m).

    Examples
    --------
    >>> import kinchain
    >>> print(pose_text(kinchain.load("planar3r"), [0, 0, 0]))
    roll = 0.0000 rad
    pitch = 0.0000 rad
    yaw = 0.0000 rad
    x = 3.0000 m
    y = 0.0000 m
    z = 0.0000 m
    """
    if rep not in REPS:
        raise KinchainError(f"expected `rep` to be one of {REPS}, got {rep!r}")
    q = check_array(q, "q", (chain.dof,))
    x = coords_from_pose(chain.fk(q), rep, seq=seq)
    if rep == "rpy":
        names, unit = ["roll", "pitch", "yaw"], " rad"
    elif rep == "euler":
        names, unit = [f"{seq}[{k}] ({c})" for k, c in enumerate(seq)], " rad"
    elif rep == "quat":
        names, unit = ["qw", "qx", "qy", "qz"], ""
    else:
        names, unit = ["rx", "ry", "rz"], " rad"
    lines = [f"{n} = {float(v) + 0.0:.{digits}f}{unit}" for n, v in zip(names, x[:-3], strict=True)]
    lines += [f"{n} = {float(v) + 0.0:.{digits}f} m" for n, v in zip("xyz", x[-3:], strict=True)]
    return "\n".join(lines)


def _find_urdf_meshes(path: Path) -> Any:
    """A yourdfpy URDF with its visual meshes, or None (with the reason) when they cannot be had."""
    try:
        import yourdfpy
    except ImportError:
        return None, "yourdfpy is not installed"
    from functools import partial

    log = logging.getLogger("yourdfpy")
    old = log.level
    log.setLevel(logging.CRITICAL)
    try:
        urdf = yourdfpy.URDF.load(
            str(path),
            build_scene_graph=True,
            load_meshes=True,
            filename_handler=partial(yourdfpy.filename_handler_magic, dir=path.parent),
        )
    except Exception as exc:  # a URDF yourdfpy cannot read: fall back to plain geometry
        return None, f"the URDF's meshes could not be loaded ({type(exc).__name__}: {exc})"
    finally:
        log.setLevel(old)
    geoms = getattr(urdf.scene, "geometry", {}) if urdf.scene is not None else {}
    if not geoms:
        return None, "no visual mesh files were found"
    return urdf, f"{len(geoms)} visual meshes"


class ChainViewer:
    """A browser page showing `robot` with one slider per joint coordinate.

    Parameters
    ----------
    robot : Chain or DHRobot
    port : int
        TCP port (viser moves to the next free one if it is taken; see `url`).
    host : str
        Loopback address to bind (127.0.0.1, ::1 or localhost); nothing else is accepted.
    rep, seq : str
        Minimum coordinates of the printed pose (see `pose_text`); changeable in the page.
    degrees : bool
        Revolute sliders in degrees instead of radians.
    urdf : path, optional
        The URDF the chain came from, for its visual meshes (when yourdfpy is installed and
        the mesh files are found; otherwise only the plain geometry is shown). The chain's
        joint names are matched to the URDF's; the chain must start at the URDF's root.
    q : array_like, optional
        Initial configuration (default: zeros clipped into the limits).

    Attributes
    ----------
    server : viser.ViserServer
    sliders : list of slider handles, one per coordinate of q
    mesh_status : str
        Whether meshes are shown, and why not.
    """

    def __init__(
        self,
        robot: Chain | DHRobot,
        *,
        port: int = 8080,
        host: str = "127.0.0.1",
        rep: str = "rpy",
        seq: str = "ZYX",
        degrees: bool = False,
        urdf: str | os.PathLike[str] | None = None,
        q: Any = None,
    ) -> None:
        viser = require_viser()
        self.chain = chain = as_chain(robot)
        if rep not in REPS:
            raise KinchainError(f"expected `rep` to be one of {REPS}, got {rep!r}")
        if isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536:
            raise KinchainError(f"expected `port` to be an integer in 1..65535, got {port!r}")
        host = _check_loopback(host)
        self.rep, self.seq, self.degrees = rep, seq, bool(degrees)
        self._lock = threading.Lock()
        self._update_lock = threading.RLock()
        names = chain.coordinate_names
        self._revolute = np.array([chain.joint_types[chain.joint_names.index(n)] == "revolute" for n in names])
        ranges = sampling_ranges(chain)
        q0 = np.zeros(chain.dof) if q is None else check_array(q, "q", (chain.dof,))
        q0 = np.clip(q0, ranges[:, 0], ranges[:, 1])
        self._q = q0.copy()
        self.L = scene_scale(chain, q0)

        with _origin_guard():
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        try:
            self._build_scene(viser, urdf)
            self._build_gui(ranges)
            self._update()
        except BaseException:
            self.server.stop()
            raise

    # ------------------------------------------------------------------ public
    @property
    def url(self) -> str:
        """The page's address, e.g. ``http://127.0.0.1:8080``."""
        host = self.server.get_host()
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.server.get_port()}"

    @property
    def q(self) -> FloatArray:
        """The current configuration (rad, m)."""
        with self._lock:
            return self._q.copy()

    def set_q(self, q: ArrayLike) -> None:
        """Move the sliders (and the scene) to configuration `q` (rad, m)."""
        q = check_array(q, "q", (self.chain.dof,))
        for s, x, rev in zip(self.sliders, q, self._revolute, strict=True):
            s.value = float(np.rad2deg(x)) if (rev and self.degrees) else float(x)
        self._read_sliders()

    def pose_text(self) -> str:
        """The pose text that the page shows now."""
        return pose_text(self.chain, self.q, self.rep, seq=self.seq)

    def serve_forever(self) -> bool:
        """Block until interrupted (Ctrl-C), then stop the server (see `close`)."""
        try:
            while True:
                time.sleep(0.5)
        except KeyboardInterrupt:
            return self.close()

    def close(self, timeout: float = 5.0) -> bool:
        """Stop the server and its threads; False if that did not finish within `timeout` s.

        viser's ``stop`` waits for its event loop, which can linger on a browser connection
        that went away uncleanly; it runs in a daemon thread here so that closing never hangs.
        """
        done = threading.Event()

        def _stop() -> None:
            self.server.stop()
            done.set()

        threading.Thread(target=_stop, name="kinchain-view-stop", daemon=True).start()
        return done.wait(timeout)

    def __enter__(self) -> ChainViewer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ scene
    def _build_scene(self, viser: Any, urdf: Any) -> None:
        chain, L, sc = self.chain, self.L, self.server.scene
        sc.set_up_direction("+z")
        sc.add_grid(
            "/grid",
            width=4 * L,
            height=4 * L,
            cell_size=L / 10,
            section_size=L / 2,
            position=(0.0, 0.0, float(min(0.0, chain.frame_homes[:, 2, 3].min()))),
        )
        homes = chain.frame_homes[:, :3, 3]
        center = 0.5 * (homes.min(axis=0) + homes.max(axis=0))
        cam = self.server.initial_camera
        cam.look_at = tuple(float(x) for x in center)
        cam.position = tuple(float(x) for x in center + L * np.array([0.75, -1.05, 0.6]))
        k = len(chain.frame_names)
        self._links = sc.add_line_segments(
            "/chain/links",
            np.zeros((max(k - 1, 1), 2, 3), np.float32),
            _rgb(style.LINK_COLOR),
            thickness=0.018 * L,
        )
        colors = np.array(
            [_rgb(style.REVOLUTE_COLOR if t == "revolute" else style.PRISMATIC_COLOR) for t in chain.joint_types],
            dtype=np.uint8,
        )
        self._axes = sc.add_arrows(
            "/chain/joint_axes",
            np.zeros((chain.n_joints, 2, 3), np.float32),
            colors,
            shaft_radius=0.006 * L,
            head_radius=0.016 * L,
            head_length=0.035 * L,
        )
        self._frames = []
        for j, name in enumerate(chain.frame_names):
            special = j in (0, k - 1)
            f = sc.add_frame(
                f"/chain/frames/{j}_{name}",
                axes_length=(0.12 if special else 0.08) * L,
                axes_radius=(0.006 if special else 0.004) * L,
                origin_radius=0.008 * L,
            )
            self._frames.append(f)
        self._label_s = sc.add_label("/chain/labels/s", "{s}", anchor="top-right")
        self._label_b = sc.add_label("/chain/labels/b", "{b}", anchor="top-right")
        self._joint_labels = [
            sc.add_label(f"/chain/labels/J{i + 1}", f"J{i + 1}", anchor="bottom-center") for i in range(chain.n_joints)
        ]
        self._urdf_vis = None
        self.mesh_status = "no URDF: plain geometry"
        if urdf is not None:
            model, why = _find_urdf_meshes(Path(urdf))
            if model is None:
                self.mesh_status = f"plain geometry ({why})"
            else:
                from viser.extras import ViserUrdf

                self._urdf_vis = ViserUrdf(self.server, model, root_node_name="/meshes")
                self._urdf_joint_names = list(self._urdf_vis.get_actuated_joint_names())
                self.mesh_status = f"URDF meshes shown ({why})"

    def _build_gui(self, ranges: FloatArray) -> None:
        gui = self.server.gui
        chain = self.chain
        gui.add_markdown(f"**{chain.name}**: {chain.dof} joints; frames x red, y green, z blue; {self.mesh_status}.")
        self.sliders = []
        with gui.add_folder("Joints"):
            for i, name in enumerate(chain.coordinate_names):
                lo, hi = ranges[i]
                rev = bool(self._revolute[i])
                if rev and self.degrees:
                    lo, hi, unit, x = np.rad2deg(lo), np.rad2deg(hi), "°", np.rad2deg(self._q[i])
                else:
                    unit, x = ("rad" if rev else "m"), self._q[i]
                step = float((hi - lo) / 1000.0) or 1e-3
                s = gui.add_slider(
                    f"{name} [{unit}]",
                    min=float(lo),
                    max=float(hi),
                    step=step,
                    initial_value=float(x),
                )
                s.on_update(lambda _e: self._read_sliders())
                self.sliders.append(s)
            reset = gui.add_button("Zero")
            reset.on_click(lambda _e: self.set_q(np.clip(np.zeros(chain.dof), ranges[:, 0], ranges[:, 1])))
        with gui.add_folder("Pose of {b} in {s}"):
            self._rep_dropdown = gui.add_dropdown("coordinates", REPS, initial_value=self.rep)
            self._rep_dropdown.on_update(lambda _e: self._set_rep(self._rep_dropdown.value))
            self._pose_md = gui.add_markdown("")
        if self._urdf_vis is not None:
            cb = gui.add_checkbox("show meshes", True)
            cb.on_update(lambda _e: setattr(self._urdf_vis, "show_visual", cb.value))

    def _set_rep(self, rep: str) -> None:
        self.rep = rep
        self._update()

    def _read_sliders(self) -> None:
        vals = np.array([float(s.value) for s in self.sliders])
        q = np.where(self._revolute & self.degrees, np.deg2rad(vals), vals)
        with self._lock:
            self._q = q
        self._update()

    def _update(self) -> None:
        with self._update_lock:
            self._update_locked()

    def _update_locked(self) -> None:
        chain, L = self.chain, self.L
        q = self.q
        Ts = chain.fk_all(q)
        O = Ts[:, :3, 3]
        with self.server.atomic():
            if len(O) > 1:
                self._links.points = np.stack([O[:-1], O[1:]], axis=1).astype(np.float32)
            pts, dirs = joint_axes_at(chain, q)
            a = pts - 0.1 * L * dirs
            b = pts + 0.18 * L * dirs
            self._axes.points = np.stack([a, b], axis=1).astype(np.float32)
            for f, T in zip(self._frames, Ts, strict=True):
                f.position = T[:3, 3]
                f.wxyz = coords_from_pose(T, "quat")[:4]
            self._label_s.position = O[0]
            self._label_b.position = O[-1]
            for lab, p in zip(self._joint_labels, b, strict=True):
                lab.position = p
            if self._urdf_vis is not None:
                theta = chain.joint_values(q)
                by_name = dict(zip(chain.joint_names, theta, strict=True))
                self._urdf_vis.update_cfg(np.array([by_name.get(n, 0.0) for n in self._urdf_joint_names]))
            text = pose_text(chain, q, self.rep, seq=self.seq)
            self._pose_md.content = f"```\n{text}\n```"
