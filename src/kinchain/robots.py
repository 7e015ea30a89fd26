"""Built-in robots, loadable by name with `kinchain.load` or `kinchain.robots.get`.

Each builder's docstring gives its source. PoE robots return a `Chain`; DH robots return a
`DHRobot` (call ``.to_chain()`` or use `kinchain.load`, which converts). The planar and textbook
examples take their link lengths as keyword arguments. Units: m and rad.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable

import numpy as np

from kinchain._validation import KinchainError, did_you_mean
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot
from kinchain.lie.se3 import from_rp, screw_axis

__all__ = ["ROBOTS", "get", "names"]

Robot = Chain | DHRobot


def _check_lengths(**lengths: float) -> None:
    for k, v in lengths.items():
        if isinstance(v, bool) or not (isinstance(v, numbers.Real) and np.isfinite(v) and v > 0):
            raise KinchainError(f"expected link length `{k}` to be a positive finite number, got {v!r}")


def _planar(lengths: list[float], name: str) -> Chain:
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    S = [screw_axis([0, 0, 1], [cum[i], 0, 0]) for i in range(len(lengths))]
    links = np.array([from_rp(np.eye(3), [cum[i], 0, 0]) for i in range(len(lengths))])
    return Chain.from_poe(np.array(S), from_rp(np.eye(3), [cum[-1], 0, 0]), link_homes=links, name=name)


def planar3r(L1: float = 1.0, L2: float = 1.0, L3: float = 1.0) -> Chain:
    """3R planar arm (Lynch & Park, *Modern Robotics*, Example 4.1).

    Joint axes along ẑ_s through (0, 0, 0), (L1, 0, 0), (L1 + L2, 0, 0); at θ = 0 the arm is
    stretched along x̂_s and ``M = Trans(L1 + L2 + L3, 0, 0)``.
    """
    _check_lengths(L1=L1, L2=L2, L3=L3)
    return _planar([L1, L2, L3], "planar3r")


def planar4r(L1: float = 1.0, L2: float = 1.0, L3: float = 1.0, L4: float = 1.0) -> Chain:
    """4R planar arm, intrinsically redundant in the plane (n = 4 > m = 3): *Modern Robotics*
    Example 4.1 with a fourth link.

    Like `planar3r` with a fourth parallel axis at (L1 + L2 + L3, 0, 0).
    """
    _check_lengths(L1=L1, L2=L2, L3=L3, L4=L4)
    return _planar([L1, L2, L3, L4], "planar4r")


def spatial3r(L1: float = 1.0, L2: float = 1.0) -> Chain:
    """3R spatial open chain (the geometry of *Modern Robotics* Example 4.2, Fig. 4.3).

    ``ω1 = ẑ`` through the origin, ``ω2 = -ŷ`` through (L1, 0, 0), ``ω3 = x̂`` through
    (0, 0, -L2); ``M = [[0, 0, 1, L1], [0, 1, 0, 0], [-1, 0, 0, -L2]]``.
    """
    _check_lengths(L1=L1, L2=L2)
    S = np.array([
        screw_axis([0, 0, 1], [0, 0, 0]),
        screw_axis([0, -1, 0], [L1, 0, 0]),
        screw_axis([1, 0, 0], [0, 0, -L2]),
    ])
    M = from_rp([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], [L1, 0, -L2])
    links = np.array([from_rp(np.eye(3), [0, 0, 0]), from_rp(np.eye(3), [L1, 0, 0]), from_rp(np.eye(3), [L1, 0, -L2])])
    return Chain.from_poe(S, M, link_homes=links, name="spatial3r")


def rrprrr(L1: float = 1.0, L2: float = 1.0) -> Chain:
    """Stanford-arm-like RRPRRR spatial chain (the geometry of *Modern Robotics* Example 4.3,
    Fig. 4.4).

    Joint 1 about ẑ and joint 2 about x̂, both through the origin; joint 3 slides along ŷ;
    the wrist has joint 4 about ŷ and joint 5 about x̂ through (0, L1, 0) and joint 6 about ŷ,
    so axes 4, 5, 6 meet at (0, L1, 0) (a spherical wrist); ``M = Trans(0, L1 + L2, 0)``.
    """
    _check_lengths(L1=L1, L2=L2)
    S = np.array([
        screw_axis([0, 0, 1], [0, 0, 0]),
        screw_axis([1, 0, 0], [0, 0, 0]),
        [0, 0, 0, 0, 1, 0],
        screw_axis([0, 1, 0], [0, 0, 0]),
        screw_axis([1, 0, 0], [0, L1, 0]),
        screw_axis([0, 1, 0], [0, 0, 0]),
    ])
    links = np.array([from_rp(np.eye(3), p) for p in
                      ([0, 0, 0], [0, 0, 0], [0, L1, 0], [0, L1, 0], [0, L1, 0], [0, L1, 0])])
    return Chain.from_poe(S, from_rp(np.eye(3), [0, L1 + L2, 0]), link_homes=links, name="rrprrr")


def rrrp(L1: float = 1.0, L2: float = 1.0) -> DHRobot:
    """Spatial RRRP chain as a modified-DH table (the layout of *Modern Robotics* Appendix C,
    Example C.2; the figure's dimensions are not given, so L1 and L2 are parameters).

    Rows (α_{i-1}, a_{i-1}, d_i, φ_i): (0, 0, 0, θ1), (π/2, 0, 0, θ2), (0, L1, 0, θ3),
    (π/2, L2, d4 = θ4, 0): joint 1 vertical, joints 2 and 3 parallel and perpendicular to it,
    joint 4 a slide perpendicular to axis 3.
    """
    _check_lengths(L1=L1, L2=L2)
    return DHRobot(
        "modified",
        a=np.array([0.0, 0.0, L1, L2]),
        alpha=np.array([0.0, np.pi / 2, 0.0, np.pi / 2]),
        d=np.array([0.0, 0.0, 0.0, 0.0]),
        theta=np.array([0.0, 0.0, 0.0, 0.0]),
        joint_types=("revolute", "revolute", "revolute", "prismatic"),
        name="rrrp",
    )


def ur5() -> Chain:
    """Universal Robots UR5 in PoE form, from Modern Robotics Example 4.5 (Fig. 4.6).

    W1 = 0.109, W2 = 0.082, L1 = 0.425, L2 = 0.392, H1 = 0.089, H2 = 0.095 m. Golden value from
    the book: θ2 = -π/2, θ5 = π/2, others 0 give
    ``T = [[0, -1, 0, 0.095], [1, 0, 0, 0.109], [0, 0, 1, 0.988], [0, 0, 0, 1]]``.
    """
    W1, W2, L1, L2, H1, H2 = 0.109, 0.082, 0.425, 0.392, 0.089, 0.095
    S = np.array([
        [0, 0, 1, 0, 0, 0],
        [0, 1, 0, -H1, 0, 0],
        [0, 1, 0, -H1, 0, L1],
        [0, 1, 0, -H1, 0, L1 + L2],
        [0, 0, -1, -W1, L1 + L2, 0],
        [0, 1, 0, H2 - H1, 0, L1 + L2],
    ], dtype=float)
    M = from_rp([[-1, 0, 0], [0, 0, 1], [0, 1, 0]], [L1 + L2, W1 + W2, H1 - H2])
    links = np.array([from_rp(np.eye(3), p) for p in (
        [0, 0, H1], [0, 0, H1], [L1, 0, H1], [L1 + L2, 0, H1], [L1 + L2, W1, H1], [L1 + L2, W1, H1 - H2],
    )])
    limits = np.tile([-2 * np.pi, 2 * np.pi], (6, 1))
    return Chain.from_poe(
        S, M, link_homes=links, limits=limits, name="ur5",
        joint_names=["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"],
    )


def puma560() -> DHRobot:
    """PUMA 560 in standard DH (Corke, "A Robotics Toolbox for MATLAB", IEEE RAM 3(1), 1996,
    ``mdl_puma560``; kinematic data of Armstrong, Khatib & Burdick, ICRA 1986).

    a = (0, 0.4318, 0.0203, 0, 0, 0), α = (π/2, 0, -π/2, π/2, -π/2, 0),
    d = (0.6718, 0, 0.15005, 0.4318, 0, 0) m; limits from the same model.
    """
    deg = np.pi / 180
    return DHRobot(
        "standard",
        a=np.array([0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]),
        alpha=np.array([np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0]),
        d=np.array([0.6718, 0.0, 0.15005, 0.4318, 0.0, 0.0]),
        theta=np.zeros(6),
        limits=np.array([[-160, 160], [-110, 110], [-135, 135], [-266, 266], [-100, 100], [-266, 266]]) * deg,
        name="puma560",
    )


def panda() -> DHRobot:
    """Franka Emika Panda in modified (Craig) DH, from Franka's published robot parameters
    (frankaemika.github.io, "Robot and interface specifications", Denavit-Hartenberg
    parameters), with the flange as the tool transform ``T_nb = Trans(z, 0.107 m)`` and the
    published joint limits.
    """
    return DHRobot(
        "modified",
        a=np.array([0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088]),
        alpha=np.array([0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2]),
        d=np.array([0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0]),
        theta=np.zeros(7),
        limits=np.array([[-2.8973, 2.8973], [-1.7628, 1.7628], [-2.8973, 2.8973], [-3.0718, -0.0698],
                         [-2.8973, 2.8973], [-0.0175, 3.7525], [-2.8973, 2.8973]]),
        tool=from_rp(np.eye(3), [0.0, 0.0, 0.107]),
        joint_names=tuple(f"panda_joint{i}" for i in range(1, 8)),
        name="panda",
    )


#: Name -> builder. Builders take keyword link lengths where documented.
ROBOTS: dict[str, Callable[..., Robot]] = {
    "planar3r": planar3r,
    "planar4r": planar4r,
    "spatial3r": spatial3r,
    "rrprrr": rrprrr,
    "rrrp": rrrp,
    "ur5": ur5,
    "puma560": puma560,
    "panda": panda,
}


def names() -> list[str]:
    """Names of the built-in robots."""
    return list(ROBOTS)


def get(name: str, **params: float) -> Robot:
    """Build a built-in robot by name, e.g. ``get("planar3r", L1=0.5)``."""
    if name not in ROBOTS:
        raise KinchainError(
            f"unknown robot {name!r}{did_you_mean(name, ROBOTS)}; built-in robots are {', '.join(ROBOTS)}"
        )
    try:
        return ROBOTS[name](**params)
    except TypeError as exc:
        raise KinchainError(f"robot {name!r} does not take parameters {sorted(params)}: {exc}") from exc


#: One sentence per robot for ``kinchain robots``: what it is and what it takes.
SUMMARIES: dict[str, str] = {
    "planar3r": "3R planar arm, links L1, L2, L3 (default 1 m each); Modern Robotics Example 4.1.",
    "planar4r": "4R planar arm, links L1..L4 (default 1 m each): redundant in the plane.",
    "spatial3r": "3R spatial chain of Modern Robotics Example 4.2, lengths L1, L2 (default 1 m).",
    "rrprrr": "Stanford-like arm: two revolute joints, a slide and a spherical wrist (L1, L2).",
    "rrrp": "RRRP chain as a modified-DH table (MR Appendix C, Example C.2), lengths L1, L2.",
    "ur5": "Universal Robots UR5, PoE screws of Modern Robotics Example 4.5, limits ±2π.",
    "puma560": "PUMA 560, standard DH of Corke's Robotics Toolbox, with its joint limits.",
    "panda": "Franka Emika Panda (7 DOF), Franka's modified DH, flange tool and limits.",
}


def summary(name: str) -> str:
    """One sentence about a built-in robot (what it is, its source and parameters)."""
    if name not in ROBOTS:
        raise KinchainError(
            f"unknown robot {name!r}{did_you_mean(name, ROBOTS)}; built-in robots are {', '.join(ROBOTS)}"
        )
    doc = " ".join((ROBOTS[name].__doc__ or name).split())
    return SUMMARIES.get(name) or doc.split(". ")[0].rstrip(".") + "."
