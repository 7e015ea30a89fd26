"""Which closed-form inverse kinematics a chain's geometry allows (`closed_form`), read from
its joint lines at home: the classes and their tests of `kinchain.kinematics.ik_closed`, which
solves them. Kept apart from the solver so that ``kinchain info`` (which says which closed form
applies) does not load it.

Conventions as in `kinchain.kinematics.ik_closed`: SI units and radians; each joint line is its
direction ω_i and a point P_i of the screw ``S_i = [ω_i; -ω_i × P_i]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from kinchain._validation import FloatArray, KinchainError

if TYPE_CHECKING:
    from kinchain.kinematics.chain import Chain

__all__ = ["EXACT_TOL", "NEAR_TOL", "ClosedForm", "closed_form"]

#: Geometry within this of a class (rad for directions, relative to the robot's size for
#: distances) is solved as exact.
EXACT_TOL = 1e-9
#: Geometry within this of a class is solved on the idealised chain and refined on the true
#: one (a calibrated arm: deviations of 1e-5 to 1e-3); beyond it the class does not apply.
NEAR_TOL = 0.01


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a × b`` over broadcast (..., 3) arrays (np.cross's axis handling costs more than the
    product on the small arrays here)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack(np.broadcast_arrays(a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def _perp(v: FloatArray) -> FloatArray:
    a = np.eye(3)[int(np.argmin(np.abs(v)))]
    w = _cross(v, a)
    return w / np.linalg.norm(w)


# ------------------------------------------------------------------------------ geometry
def _lines(S: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit directions (n, 3) and the point nearest the origin (n, 3) of revolute screws."""
    W = S[:, :3]
    return W, _cross(W, S[:, 3:])


def _scale(chain: Chain) -> float:
    return float(max(1e-3, np.linalg.norm(chain.frame_homes[:, :3, 3], axis=-1).max()))


def _common_point(W: FloatArray, P: FloatArray) -> tuple[FloatArray | None, float]:
    """The least-squares common point of the lines (W_i, P_i) and its largest distance from
    them (m); None where the directions do not fix a point (parallel lines)."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for w, p in zip(W, P, strict=True):
        Pm = np.eye(3) - np.outer(w, w)
        A += Pm
        b += Pm @ p
    if np.linalg.svd(A, compute_uv=False)[-1] < 1e-6:
        return None, math.inf
    c = np.linalg.solve(A, b)
    return c, float(max(np.linalg.norm(_cross(c - p, w)) for w, p in zip(W, P, strict=True)))


def _parallel_dev(W: FloatArray) -> tuple[FloatArray, float]:
    """A common direction of the lines (sign of the first) and the largest angle (rad) of any
    of them from it."""
    signed = W * np.sign(W @ W[0])[:, None]
    h = signed.sum(axis=0)
    h /= np.linalg.norm(h)
    return h, float(max(math.asin(min(1.0, float(np.linalg.norm(_cross(h, w))))) for w in signed))


def _angle(a: FloatArray, b: FloatArray) -> float:
    """The angle (rad) between two lines' directions, in [0, π/2]."""
    return float(math.asin(min(1.0, float(np.linalg.norm(_cross(a, b))))))


def _line_distance(w1: FloatArray, p1: FloatArray, w2: FloatArray, p2: FloatArray) -> float:
    c = _cross(w1, w2)
    if np.linalg.norm(c) < 1e-9:
        return float(np.linalg.norm(_cross(p2 - p1, w1)))
    return float(abs(np.dot(p2 - p1, c)) / np.linalg.norm(c))


@dataclass(frozen=True, eq=False)
class ClosedForm:
    """Which closed form applies to a chain (`closed_form`).

    Attributes
    ----------
    kind : str or None
        ``"spherical wrist"``, ``"three parallel axes"``, ``"S-R-S"``, ``"3R position"``; None:
        no class (`reason` says why).
    arm : str
        The sub-case of the first joints (``"2 ∥ 3"``, ``"1 ∩ 2"``, ...), '' where none.
    reason : str
        The geometry that decided it, with the deviation from the class, or why none applies.
    deviation : float
        Largest deviation from the class: an angle (rad) or a distance relative to the robot's
        size; 0 when exact (within `EXACT_TOL`).
    solutions : int
        Solutions of a generic reachable target (per arm angle for S-R-S), 0 without a class.
    """

    kind: str | None
    arm: str
    reason: str
    deviation: float
    solutions: int
    W: FloatArray = field(repr=False)
    P: FloatArray = field(repr=False)
    point_a: FloatArray | None = field(default=None, repr=False)  # W (wrist) or u (axes 5-6)
    point_b: FloatArray | None = field(default=None, repr=False)  # S (S-R-S shoulder) or 1∩2 / 2∩3

    @property
    def exact(self) -> bool:
        return self.kind is not None and self.deviation <= EXACT_TOL

    def summary(self) -> str:
        if self.kind is None:
            return f"closed-form IK: none ({self.reason}); ik_all uses the numerical solver from many seeds"
        per = " per arm angle" if self.kind == "S-R-S" else ""
        near = "" if self.exact else ", near the class: solved on the idealised geometry and refined"
        return f"closed-form IK: {self.kind}{' (' + self.arm + ')' if self.arm else ''}, " \
               f"up to {self.solutions} solutions{per} ({self.reason}{near})"


def _arm3(
    W: FloatArray, P: FloatArray, L: float, idx: tuple[int, int, int]
) -> tuple[str, float, str, FloatArray | None]:
    """The sub-case of three revolute joints idx for a point's position: (case, deviation,
    text, intersection point); case '' where none applies."""
    a, b, c = idx
    pairs = {
        "2 ∥ 3": (_angle(W[b], W[c]), _angle(W[a], W[b])),
        "1 ∥ 2": (_angle(W[a], W[b]), _angle(W[b], W[c])),
    }
    best: tuple[str, float, str, FloatArray | None] = ("", math.inf, "", None)
    for name, (dev, other) in pairs.items():
        if other > 1e-3 and dev < best[1]:  # the third axis must not be parallel too
            best = (name, dev, f"axes {name}", None)
    for name, (i, j) in (("1 ∩ 2", (a, b)), ("2 ∩ 3", (b, c))):
        if _angle(W[i], W[j]) > 1e-3:
            pt, dev = _common_point(W[[i, j]], P[[i, j]])
            # a parallel pair within the near tolerance is kept (the same deviation scale)
            if pt is not None and dev / L < best[1] and not (best[0] and best[1] <= NEAR_TOL):
                best = (name, dev / L, f"axes {name} at {_mm(dev)}", pt)
    return best


def closed_form(chain: Chain) -> ClosedForm:
    """The closed-form class of a chain, from its joint axes at home (cached on the chain).

    Examples
    --------
    >>> import kinchain
    >>> from kinchain.kinematics.ik_geometry import closed_form
    >>> cf = closed_form(kinchain.load("ur5"))
    >>> cf.kind, cf.solutions
    ('three parallel axes', 8)
    """
    # duck-typed as `kinchain.kinematics.ik` checks a chain (importing Chain here would circle)
    if isinstance(chain, type) or not all(hasattr(chain, a) for a in ("screws", "n_joints", "_cache")):
        raise KinchainError(f"expected `chain` to be a Chain, got {type(chain).__name__}")
    hit = chain._cache.get("closed_form")
    if hit is None:
        hit = _classify(chain)
        chain._cache["closed_form"] = hit
    return hit


def _classify(chain: Chain) -> ClosedForm:
    n = chain.n_joints
    W, P = _lines(np.asarray(chain.screws)) if n else (np.zeros((0, 3)), np.zeros((0, 3)))
    L = _scale(chain)

    def none(reason: str) -> ClosedForm:
        return ClosedForm(None, "", reason, math.nan, 0, W, P)

    if chain.coupling is not None:
        return none("the chain has mimic couplings")
    if any(t != "revolute" for t in chain.joint_types):
        return none("the chain has prismatic joints (the classes are all-revolute)")
    if n == 3:
        case, dev, text, pt = _arm3(W, P, L, (0, 1, 2))
        if case and dev <= NEAR_TOL:
            return ClosedForm("3R position", case, f"{text}, {_dev(dev)}", dev, 4, W, P, None, pt)
        return none("3R: no two consecutive axes parallel or intersecting (a quartic, not solved in closed form)")
    if n == 6:
        reasons = []
        wc, wdev = _common_point(W[3:], P[3:])
        wrel = wdev / L
        par = min(_angle(W[3], W[4]), _angle(W[4], W[5]))
        if wc is not None and par > 1e-3 and wrel <= NEAR_TOL:
            case, dev, text, pt = _arm3(W, P, L, (0, 1, 2))
            if case and dev <= NEAR_TOL:
                d = max(wrel, dev)
                return ClosedForm(
                    "spherical wrist", case,
                    f"axes 4, 5, 6 meet at ({wc[0]:.4g}, {wc[1]:.4g}, {wc[2]:.4g}) m within {_mm(wdev)}; "
                    f"{text}; {_dev(d)}", d, 8, W, P, wc, pt)
            reasons.append("axes 4, 5, 6 meet, but no two of axes 1-3 are parallel or intersect")
        elif wc is None or par <= 1e-3:
            reasons.append("axes 4, 5, 6 include parallel axes")
        else:
            reasons.append(f"axes 4, 5, 6 do not intersect: {_mm(wdev)} apart")
        h, pdev = _parallel_dev(W[1:4])
        u, udev = _common_point(W[4:6], P[4:6])
        ok_dirs = _angle(W[0], h) > 1e-3 and _angle(W[4], h) > 1e-3
        if pdev <= NEAR_TOL and u is not None and udev / L <= NEAR_TOL and ok_dirs:
            d = max(pdev, udev / L)
            return ClosedForm(
                "three parallel axes", "2 ∥ 3 ∥ 4",
                f"axes 2, 3, 4 parallel within {_rad(pdev)}, axes 5, 6 meet within {_mm(udev)}; "
                f"{_dev(d)}", d, 8, W, P, u, None)
        if pdev > NEAR_TOL:
            reasons.append(f"axes 2, 3, 4 are not parallel ({pdev:.3g} rad)")
        elif u is None or udev / L > NEAR_TOL:
            reasons.append(f"axes 5, 6 do not intersect: {_mm(udev)} apart")
        else:
            reasons.append("axis 1 or axis 5 is parallel to axes 2-4")
        return none("; ".join(reasons))
    if n == 7:
        s, sdev = _common_point(W[:3], P[:3])
        w, wdev = _common_point(W[4:], P[4:])
        if s is None or sdev / L > NEAR_TOL:
            return none(f"7R: axes 1, 2, 3 do not meet in a shoulder point ({_mm(sdev)} apart)")
        if w is None or wdev / L > NEAR_TOL:
            return none(f"7R: axes 5, 6, 7 do not meet in a wrist point ({_mm(wdev)} apart)")
        if min(_angle(W[i], W[i + 1]) for i in (0, 1, 4, 5)) <= 1e-3:
            return none("7R: consecutive shoulder or wrist axes are parallel")
        for pt_, nm in ((s, "shoulder"), (w, "wrist")):
            if np.linalg.norm(_cross(pt_ - P[3], W[3])) < 1e-6 * L:
                return none(f"7R: the {nm} point lies on axis 4")
        d = max(sdev, wdev) / L
        return ClosedForm(
            "S-R-S", "",
            f"axes 1-3 meet at ({s[0]:.4g}, {s[1]:.4g}, {s[2]:.4g}) m within {_mm(sdev)}, axes 5-7 at "
            f"({w[0]:.4g}, {w[1]:.4g}, {w[2]:.4g}) m within {_mm(wdev)}; {_dev(d)}",
            d, 8, W, P, w, s)
    return none(f"{n} joints: the classes are 3R (position), 6R and 7R")


def _mm(d: float) -> str:
    """A distance (m) for the reasons: in mm, 0 below rounding."""
    return "0 mm" if d < 1e-12 else f"{d * 1e3:.3g} mm"


def _rad(a: float) -> str:
    return "0 rad" if a < 1e-12 else f"{a:.2g} rad"


def _dev(d: float) -> str:
    return "exact" if d <= EXACT_TOL else f"deviation {d:.2g} from the class"
