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
from typing import TYPE_CHECKING, Any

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
    signed = W * np.where(W @ W[0] < 0, -1.0, 1.0)[:, None]  # (not np.sign: 0 for a perpendicular one)
    h = signed.sum(axis=0)
    h /= np.linalg.norm(h)
    return h, float(max(math.asin(min(1.0, float(np.linalg.norm(_cross(h, w))))) for w in signed))


def _angle(a: FloatArray, b: FloatArray) -> float:
    """The angle (rad) between two lines' directions, in [0, π/2]."""
    return float(math.asin(min(1.0, float(np.linalg.norm(_cross(a, b))))))


def _null_basis(C: FloatArray) -> FloatArray:
    """An orthonormal basis (n, n - k) of the joint motions that keep the free parameters
    ``C q`` (C (k, n), full rank)."""
    return np.linalg.svd(C)[2][C.shape[0]:].T


def _moves_point(chain: Chain, N: FloatArray) -> bool:
    """Whether the joint motions N (n, r) move the end-effector's point in three independent
    directions at a generic configuration (any of 5 seeded random ones): else the point's
    reach within them is a surface (three axes through one point, all axes parallel) and its
    solutions a continuum, not the discrete ones of a closed form."""
    q = np.random.default_rng(0).uniform(-math.pi, math.pi, (5, chain.dof))
    J = np.asarray(chain.jacobian(q, kind="world"))[:, 3:, :] @ N  # the point's velocity rows
    sv = np.linalg.svd(J, compute_uv=False)
    return bool((sv[:, -1] > 1e-6 * sv[:, 0]).any()) if sv.shape[-1] >= 3 else False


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
        ``"spherical wrist"``, ``"three parallel axes"``, ``"S-R-S"``, ``"3R position"``,
        ``"4R position"``, ``"5R position"``; None: no class (`reason` says why).
    arm : str
        The sub-case of the first joints (``"2 ∥ 3"``, ``"1 ∩ 2"``, ...), '' where none.
    reason : str
        The geometry that decided it, with the deviation from the class, or why none applies.
    deviation : float
        Largest deviation from the class: an angle (rad) or a distance relative to the robot's
        size; 0 when exact (within `EXACT_TOL`).
    solutions : int
        Solutions of a generic reachable target (per arm angle for S-R-S, per value of the free
        parameters for the position families), 0 without a class.
    core, core_case, free_rows, free_names
        Position families of 4R and 5R chains (``"4R position"``, ``"5R position"``): the
        joints solved in closed form, their sub-case, and the free parameters of the family
        (values ``free_rows @ q``, (k, n)): the tool pitch (the signed sum of three parallel
        joints' angles, the rotation of the links after them about the common direction from
        home) and the joints outside the core, each at a given value.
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
    #: Position families ("4R position", "5R position"): the joints solved in closed form (3,
    #: or 4 for a pitch core), the core's sub-case relative to it ("2 ∥ 3", ..., or "pitch":
    #: a first joint then three parallel ones, "pitch last": three parallel then one), the
    #: free parameters' rows (k, n) (their values are ``free_rows @ q``) and names.
    core: tuple[int, ...] = ()
    core_case: str = ""
    free_rows: FloatArray | None = field(default=None, repr=False)
    free_names: tuple[str, ...] = ()

    @property
    def exact(self) -> bool:
        return self.kind is not None and self.deviation <= EXACT_TOL

    def summary(self) -> str:
        if self.kind is None:
            return f"closed-form IK: none ({self.reason}); ik_all uses the numerical solver from many seeds"
        per = " per arm angle" if self.kind == "S-R-S" else ""
        if self.free_names:
            per = f" per value of the free parameters ({', '.join(self.free_names)})"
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
        if not _moves_point(chain, np.eye(3)):
            return none("3R: the joints move the point in fewer than three directions (its reach is a surface: "
                        "the axes meet in one point, or all are parallel)")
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
    if n in (4, 5):
        return _position_family(chain, W, P, L)
    return none(f"{n} joints: the classes are 3R, 4R and 5R (position), 6R and 7R")


def _position_family(chain: Chain, W: FloatArray, P: FloatArray, L: float) -> ClosedForm:
    """4R and 5R chains and position targets: a core of consecutive joints solved in closed
    form, every other joint a free parameter at a given value (the joints before the core move
    the target back, those after it move the point), and for a core of a first joint and three
    parallel ones (or three parallel and a last one) the tool pitch, the signed sum of the
    parallel angles, as a free parameter too (base yaw + three pitch axes: OpenManipulator-X,
    Dobot-like arms; with a wrist roll: WidowX/ReactorX 5-DOF, SO-100/Koch-style). The core
    preferred: the fewest free joints that move the point (a trailing joint whose axis passes
    through the point does not), then a pitch core, then the smallest deviation."""
    n = W.shape[0]
    x0 = np.asarray(chain.home)[:3, 3]
    off = [float(np.linalg.norm(_cross(x0 - P[j], W[j]))) for j in range(n)]
    m = n  # joints 0..m-1 move the point; the trailing ones after them have axes through it
    while m > 0 and off[m - 1] <= NEAR_TOL * L:
        m -= 1

    def nums(js: Any) -> str:
        return ", ".join(str(j + 1) for j in js)

    def none(reason: str) -> ClosedForm:
        return ClosedForm(None, "", f"{n}R: {reason}", math.nan, 0, W, P)

    if m < 3:
        return none(f"only joints {nums(range(m))} move the point (its reach is a surface, not a volume)"
                    if m else "no joint moves the point")
    if _parallel_dev(W[:m])[1] <= 1e-3:
        return none(f"axes {nums(range(m))} are all parallel (a planar arm: its reach is a plane, not a volume)")
    best: tuple[tuple[Any, ...], ClosedForm] | None = None
    fails: list[str] = []
    for s in range(m - 3):  # pitch cores: s + 3 <= m - 1
        for last in (False, True):
            par = list(range(s, s + 3)) if last else list(range(s + 1, s + 4))
            other = s + 3 if last else s
            h, pdev = _parallel_dev(W[par])
            if _angle(W[other], h) <= 1e-3:
                fails.append(f"axes {nums(par)} are parallel to axis {other + 1} too")
                continue
            if pdev > NEAR_TOL:
                fails.append(f"axes {nums(par)} not parallel ({pdev:.2g} rad)")
                continue
            signs = np.where(W[par] @ W[par[0]] < 0, -1.0, 1.0)
            name = "pitch " + "".join(("" if i == 0 and sg > 0 else ("+" if sg > 0 else "-")) + f"q{j + 1}"
                                      for i, (j, sg) in enumerate(zip(par, signs, strict=True)))
            arm = (f"axes {nums(par)} parallel, then axis {other + 1}" if last
                   else f"axis {other + 1}, then axes {nums(par)} parallel")
            text = f"{arm} within {_rad(pdev)}"
            cand = _family(n, m, tuple(range(s, s + 4)), "pitch last" if last else "pitch", arm, text, pdev,
                           W, P, off, L, (par, signs, name), None)
            key = (sum(1 for j in range(n) if j not in cand.core and j < m), 0, pdev > EXACT_TOL, pdev, s)
            if (best is None or key < best[0]) and _keep_core(chain, cand, fails):
                best = (key, cand)
    for s in range(m - 2):  # 3R cores: s + 2 <= m - 1
        case, dev, text, pt = _arm3(W, P, L, (s, s + 1, s + 2))
        if not case or dev > NEAR_TOL:
            fails.append(f"of axes {nums(range(s, s + 3))} no two consecutive are parallel or intersect")
            continue
        core = (s, s + 1, s + 2)
        a, b = (core[int(case[0]) - 1], core[int(case[-1]) - 1])
        arm = f"axes {a + 1} {case[2]} {b + 1}"
        cand = _family(n, m, core, case, arm, f"{arm}{text[len('axes ' + case):]}", dev, W, P, off, L, None, pt)
        key = (sum(1 for j in range(n) if j not in core and j < m), 1, dev > EXACT_TOL, dev, s)
        if (best is None or key < best[0]) and _keep_core(chain, cand, fails):
            best = (key, cand)
    if best is None:
        fails.append(f"axis {m} does not pass through the point ({_mm(off[m - 1])} away)")
        return none("; ".join(dict.fromkeys(fails)))
    return best[1]


def _keep_core(chain: Chain, cand: ClosedForm, fails: list[str]) -> bool:
    """Whether a candidate core moves the point in three directions with its free parameters
    held (`_moves_point`); else its reason joins `fails`."""
    assert cand.free_rows is not None
    if _moves_point(chain, _null_basis(cand.free_rows)):
        return True
    fails.append(f"joints {', '.join(str(j + 1) for j in cand.core)} move the point in fewer than three directions "
                 "(their axes meet in one point: its reach is a surface)")
    return False


def _family(n: int, m: int, core: tuple[int, ...], case: str, arm: str, text: str, dev: float, W: FloatArray,
            P: FloatArray, off: list[float], L: float, pitch: tuple[list[int], FloatArray, str] | None,
            pt: FloatArray | None) -> ClosedForm:
    """The `ClosedForm` of a position family with core joints `core`: free rows and names, the
    reason (which free joints do not move the point)."""
    rows, names = [], []
    if pitch is not None:
        par, signs, name = pitch
        r = np.zeros(n)
        r[par] = signs
        rows.append(r)
        names.append(name)
    free = [j for j in range(n) if j not in core]
    for j in free:
        rows.append(np.eye(n)[j])
        names.append(f"q{j + 1}")
    still = [j for j in free if j >= m]
    notes = [text, _dev(dev)]
    if still:
        notes.append("the axis of joint" + "s" * (len(still) > 1) + " " + ", ".join(str(j + 1) for j in still)
                     + f" through the point (within {_mm(max(off[j] for j in still))}): "
                     + ("they do not" if len(still) > 1 else "it does not") + " move it")
    return ClosedForm(f"{n}R position", arm, "; ".join(notes), dev, 4, W, P, None, pt, core, case,
                      np.array(rows).reshape(len(rows), n), tuple(names))


def _mm(d: float) -> str:
    """A distance (m) for the reasons: in mm, 0 below rounding."""
    return "0 mm" if d < 1e-12 else f"{d * 1e3:.3g} mm"


def _rad(a: float) -> str:
    return "0 rad" if a < 1e-12 else f"{a:.2g} rad"


def _dev(d: float) -> str:
    return "exact" if d <= EXACT_TOL else f"deviation {d:.2g} from the class"
