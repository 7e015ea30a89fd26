"""The static performance characteristics of ISO 9283:1998 (*Manipulating industrial robots —
Performance criteria and related test methods*) from a test run: repeated visits of commanded
poses, one row per visit.

Symbols as in the standard (section numbers of ISO 9283:1998). For a commanded pose with
position ``(x_c, y_c, z_c)`` and orientation angles ``(a_c, b_c, c_c)``, visited n times
(attained ``(x_j, y_j, z_j, a_j, b_j, c_j)``, j = 1..n):

- mean attained pose (7.2.1): ``x̄ = (1/n) Σ x_j`` (likewise ȳ, z̄, ā, b̄, c̄);
- pose accuracy AP (7.2.1): ``AP_P = √((x̄ − x_c)² + (ȳ − y_c)² + (z̄ − z_c)²)``,
  ``AP_x = x̄ − x_c``, ``AP_y = ȳ − y_c``, ``AP_z = z̄ − z_c``, and for the orientation
  ``AP_a = ā − a_c``, ``AP_b = b̄ − b_c``, ``AP_c = c̄ − c_c``;
- pose repeatability RP (7.2.2): ``RP_l = l̄ + 3 S_l`` with ``l_j = √((x_j − x̄)² + (y_j − ȳ)² +
  (z_j − z̄)²)``, ``l̄ = (1/n) Σ l_j`` and ``S_l = √(Σ (l_j − l̄)² / (n − 1))``; orientation
  ``RP_a = ±3 S_a = ±3 √(Σ (a_j − ā)² / (n − 1))`` (likewise b, c);
- multi-directional pose accuracy variation vAP (7.2.3), the pose approached from directions
  h = 1..3 (the means x̄_h, ... of the visits from direction h):
  ``vAP_P = max √((x̄_h − x̄_k)² + (ȳ_h − ȳ_k)² + (z̄_h − z̄_k)²)`` over pairs h, k, and
  ``vAP_a = max |ā_h − ā_k|`` (likewise b, c);
- distance accuracy AD (7.3.1) between commanded poses P_c1 and P_c2, visited in pairs
  (P_1j, P_2j) (here: the visits of the same cycle): ``D_j = |P_1j − P_2j|``,
  ``D_c = |P_c1 − P_c2|``, ``D̄ = (1/n) Σ D_j``, ``AD_P = D̄ − D_c``; per axis
  ``D_xj = |x_1j − x_2j|``, ``D_cx = |x_c1 − x_c2|``, ``AD_x = D̄_x − D_cx`` (likewise y, z),
  and ``AD_a = D̄_a − D_ca`` with ``D_aj = |a_1j − a_2j|`` (likewise b, c);
- distance repeatability RD (7.3.2): ``RD = ±3 S_D = ±3 √(Σ (D_j − D̄)² / (n − 1))``, and
  RD_x, RD_y, RD_z, RD_a, RD_b, RD_c from D_xj, ..., D_cj in the same way;
- drift of pose characteristics (7.2.5): ``dAP = |AP_{t=1} − AP_{t=T}|`` and
  ``dRP = |RP_{t=1} − RP_{t=T}|``, AP and RP of the first and last group of visits in time.
  The standard measures the groups at intervals over hours; here the visits of a pose, in
  the order of their time stamps (else of their cycles, else of the file), are split into
  consecutive groups of `drift_block` visits (default 10), and every group's AP_t and RP_t
  is reported (the curve the drift figure draws).

Orientation angles a, b, c are turns about the x, y and z axes of the base frame,
``R = R_z(c) R_y(b) R_x(a)`` (`kinchain.lie.coords.euler_from_matrix` with ``"xyz"``). Angle
differences are taken on the circle (each ``a_j`` as ``a_c + wrap(a_j − a_c)``), so a pose
near a = ±π does not average to 0. Near the gimbal lock (b = ±π/2) a and c are not defined
and the orientation characteristics of that pose are left out, with a note.

Confidence intervals (95 %, two-sided; not part of the standard): Student-t intervals of the
mean for the signed per-axis characteristics (AP_x ... AP_c, n ≥ 2); chi-square intervals of
the standard deviation for S_l and the ±3 S values (n ≥ 2); percentile bootstrap intervals
(1000 resamples, seed 0, deterministic) for AP_P and RP_l where n ≥ 10.

Units: m and rad.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.calibration.measurements import MeasurementError, Measurements
from kinchain.calibration.tables import read_measurements

__all__ = [
    "CYCLE_COL",
    "DIRECTION_COL",
    "TIME_COL",
    "Iso9283Data",
    "Iso9283Report",
    "abc_angles",
    "commanded_poses",
    "distance_characteristics",
    "drift_characteristics",
    "iso9283_report",
    "multidirectional_variation",
    "pose_characteristics",
    "read_iso9283",
]

#: Columns of a test-run file besides those of a measurement file: the approach direction
#: (a label), the cycle (an integer) and the time stamp (s).
DIRECTION_COL, CYCLE_COL, TIME_COL = "direction", "cycle", "time"
#: The direction label of the pose test's visits (the cycle P1, P5, P4, P3, P2), as `kinchain
#: iso9283 plan` writes it: AP and RP use these visits; vAP the other directions.
POSE_TEST_DIRECTION = "cycle"
AXES = ("x", "y", "z")
ANGLES = ("a", "b", "c")
#: Lowest n for the bootstrap intervals of AP_P and RP_l.
BOOTSTRAP_MIN_N = 10
BOOTSTRAP_RESAMPLES = 1000


@dataclass(frozen=True, eq=False)
class Iso9283Data:
    """A test run: the measurements (with ``pose_id`` and, where given, ``cmd_*``) and the
    per-row approach direction labels, cycle numbers and time stamps (None where absent)."""

    meas: Measurements
    direction: tuple[str, ...] | None = None
    cycle: np.ndarray | None = None
    time: np.ndarray | None = None
    columns: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.meas, Measurements):
            raise KinchainError(f"expected `meas` to be Measurements, got {type(self.meas).__name__}")
        n = self.meas.n_poses
        if self.direction is not None:
            d = tuple(str(v) for v in self.direction)
            if len(d) != n:
                raise KinchainError(f"expected `direction` with {n} labels, got {len(d)}")
            object.__setattr__(self, "direction", d)
        for key in ("cycle", "time"):
            v = getattr(self, key)
            if v is None:
                continue
            a = np.asarray(v, dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise KinchainError(f"expected `{key}` with {n} finite values, got shape {a.shape}")
            if key == "cycle" and np.any(a != np.round(a)):
                raise KinchainError(f"expected integer `cycle` numbers, got {a[a != np.round(a)][0]}")
            object.__setattr__(self, key, a)


def read_iso9283(path: str | os.PathLike[str], **options: Any) -> Iso9283Data:
    """Read a test-run file: a measurement table (`read_measurements`, `options` as there)
    with a ``pose_id`` column, optionally ``cmd_*``, ``direction``, ``cycle`` and ``time``
    columns and joint columns ``q1..qn`` (which a test run need not have).

    Raises `MeasurementError` naming the file and the line of a bad row.
    """
    p = str(path)
    robot = options.pop("robot", None)
    if robot is None and "n_joints" not in options:
        # a test run need not have joint columns: q1..qn where it has them, else none
        options["n_joints"] = None if _has_q_columns(p) else 0
    meas = read_measurements(p, robot, **options)
    if meas.pose_id is None:
        raise MeasurementError(f"{p}: an ISO 9283 test run needs a `pose_id` column")
    return Iso9283Data(meas, direction=meas.direction, cycle=meas.cycle, time=meas.time,
                       columns=tuple(meas.units) + meas.unused_columns)


def _has_q_columns(path: str) -> bool:
    """Whether the table's header names joint columns ``q1..`` (a peek at its first line)."""
    from kinchain._table import open_table, read_header, table_lines

    try:
        fh = open_table(path)
    except KinchainError as exc:
        raise MeasurementError(str(exc)) from None
    try:
        _, _, header = read_header(table_lines(fh, path), path, "no header line")
    except KinchainError as exc:
        raise MeasurementError(str(exc)) from None
    finally:
        fh.close()
    return any(h.startswith("q") and h[1:].isdigit() for h in header)


def abc_angles(R: Any) -> tuple[np.ndarray, np.ndarray]:
    """ISO 9283's orientation angles (a, b, c) of rotations R (..., 3, 3), ``R = R_z(c) R_y(b)
    R_x(a)`` (rad), and the gimbal-lock flags (b within the lock tolerance of ±π/2)."""
    from kinchain.lie.coords import euler_from_matrix

    angles, locked = euler_from_matrix(np.asarray(R, dtype=float), "xyz", return_gimbal_lock=True)
    return angles, locked


def _wrap(a: Any) -> Any:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _t975(dof: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def _std_ci(s: float, n: int) -> list[float]:
    """95 % chi-square interval of a standard deviation s of n samples."""
    from scipy.stats import chi2

    return [s * math.sqrt((n - 1) / chi2.ppf(0.975, n - 1)), s * math.sqrt((n - 1) / chi2.ppf(0.025, n - 1))]


def _mean_ci(v: np.ndarray, offset: float = 0.0) -> list[float]:
    n = v.size
    h = _t975(n - 1) * float(v.std(ddof=1)) / math.sqrt(n)
    m = float(v.mean()) - offset
    return [m - h, m + h]


def _rp(p: np.ndarray) -> tuple[float, float, float]:
    """(RP_l, l̄, S_l) of positions p (n, 3) (7.2.2)."""
    lj = np.linalg.norm(p - p.mean(axis=0), axis=1)
    lbar, S = float(lj.mean()), float(lj.std(ddof=1))
    return lbar + 3.0 * S, lbar, S


def pose_characteristics(
    p: Any, pc: Any, R: Any = None, Rc: Any = None, *, intervals: bool = True
) -> dict[str, Any]:
    """ISO 9283 pose accuracy and repeatability (7.2.1, 7.2.2) of n visits of one pose.

    Parameters
    ----------
    p : array_like (n, 3)
        Attained positions (m), n ≥ 2.
    pc : array_like (3,)
        Commanded position.
    R, Rc : array_like (n, 3, 3) and (3, 3), optional
        Attained and commanded orientations; both given: the orientation characteristics
        (a, b, c angles, see the module notes).
    intervals : bool
        Add 95 % confidence intervals (``ci``: key -> [low, high]).

    Returns
    -------
    dict
        ``n``, ``AP`` (AP_P), ``APx``, ``APy``, ``APz``, ``RP`` (RP_l), ``l_mean`` (l̄),
        ``S_l``, ``mean_position`` (x̄, ȳ, z̄); with orientation ``APa``, ``APb``, ``APc``,
        ``RPa``, ``RPb``, ``RPc`` (3 S, the ± is implied), ``mean_abc``, ``cmd_abc``; and
        ``ci``. m and rad.
    """
    p = np.asarray(p, dtype=float)
    pc = np.asarray(pc, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise KinchainError(f"expected `p` with shape (n, 3), got {p.shape}")
    if p.shape[0] < 2:
        raise KinchainError(f"expected at least 2 visits of a pose in `p`, got {p.shape[0]}")
    if pc.shape != (3,):
        raise KinchainError(f"expected `pc` with shape (3,), got {pc.shape}")
    n = p.shape[0]
    pbar = p.mean(axis=0)
    d = pbar - pc
    rp, lbar, S = _rp(p)
    out: dict[str, Any] = {
        "n": n,
        "AP": float(np.linalg.norm(d)),
        "APx": float(d[0]),
        "APy": float(d[1]),
        "APz": float(d[2]),
        "RP": rp,
        "l_mean": lbar,
        "S_l": S,
        "mean_position": pbar.tolist(),
        "cmd_position": pc.tolist(),
    }
    ci: dict[str, list[float]] = {}
    if intervals:
        for k, ax in enumerate(AXES):
            ci[f"AP{ax}"] = _mean_ci(p[:, k], pc[k])
        ci["S_l"] = _std_ci(S, n)
        if n >= BOOTSTRAP_MIN_N:
            rng = np.random.default_rng(0)
            idx = rng.integers(0, n, (BOOTSTRAP_RESAMPLES, n))
            ps = p[idx]  # (B, n, 3)
            mb = ps.mean(axis=1)
            ap_b = np.linalg.norm(mb - pc, axis=1)
            lj = np.linalg.norm(ps - mb[:, None], axis=2)
            rp_b = lj.mean(axis=1) + 3.0 * lj.std(axis=1, ddof=1)
            ci["AP"] = np.percentile(ap_b, [2.5, 97.5]).tolist()
            ci["RP"] = np.percentile(rp_b, [2.5, 97.5]).tolist()
    if R is not None and Rc is not None:
        abc, locked = abc_angles(R)
        abc_c, locked_c = abc_angles(Rc)
        if np.any(locked) or bool(locked_c):
            out["note"] = "orientation near the gimbal lock of the a, b, c angles (b = ±90°): left out"
        else:
            rel = _wrap(abc - abc_c)  # a_j − a_c on the circle
            mean = rel.mean(axis=0)
            sd = rel.std(axis=0, ddof=1)
            for k, ang in enumerate(ANGLES):
                out[f"AP{ang}"] = float(mean[k])
                out[f"RP{ang}"] = float(3.0 * sd[k])
                if intervals:
                    ci[f"AP{ang}"] = _mean_ci(rel[:, k])
                    ci[f"RP{ang}"] = [3.0 * v for v in _std_ci(float(sd[k]), n)]
            out["mean_abc"] = _wrap(abc_c + mean).tolist()
            out["cmd_abc"] = np.asarray(abc_c).tolist()
    if intervals:
        out["ci"] = ci
    return out


def multidirectional_variation(
    positions: Mapping[str, Any], angles: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """vAP (7.2.3) of one pose from the visits of each approach direction.

    Parameters
    ----------
    positions : mapping direction -> array_like (n_h, 3)
        Attained positions per approach direction (at least 2 directions, n_h ≥ 1).
    angles : mapping direction -> array_like (n_h, 3), optional
        Attained a, b, c angles (rad) per direction, already unwrapped about a common value.

    Returns
    -------
    dict
        ``vAP`` (vAP_P), ``pair`` (the two directions that give it), ``means`` (direction ->
        mean position), ``n`` (direction -> n_h); with `angles` ``vAPa``, ``vAPb``, ``vAPc``.
    """
    if len(positions) < 2:
        raise KinchainError(f"expected visits from at least 2 approach directions, got {len(positions)}")
    means = {}
    for h, v in positions.items():
        a = np.asarray(v, dtype=float)
        if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 1:
            raise KinchainError(f"expected the positions of direction {h!r} with shape (n, 3), got {a.shape}")
        means[h] = a.mean(axis=0)
    best, pair = -1.0, ("", "")
    for h, k in itertools.combinations(means, 2):
        dist = float(np.linalg.norm(means[h] - means[k]))
        if dist > best:
            best, pair = dist, (h, k)
    out: dict[str, Any] = {
        "vAP": best,
        "pair": list(pair),
        "means": {h: m.tolist() for h, m in means.items()},
        "n": {h: int(np.asarray(v).shape[0]) for h, v in positions.items()},
    }
    if angles is not None:
        am = {h: np.asarray(v, dtype=float).mean(axis=0) for h, v in angles.items()}
        for i, ang in enumerate(ANGLES):
            out[f"vAP{ang}"] = float(max(abs(am[h][i] - am[g][i]) for h, g in itertools.combinations(am, 2)))
    return out


def distance_characteristics(
    p1: Any, p2: Any, pc1: Any, pc2: Any, abc1: Any = None, abc2: Any = None,
    abc_c1: Any = None, abc_c2: Any = None,
) -> dict[str, Any]:
    """Distance accuracy AD and repeatability RD (7.3) between two commanded poses.

    Parameters
    ----------
    p1, p2 : array_like (n, 3)
        Attained positions of the paired visits (row j of both: the j-th pair), n ≥ 2.
    pc1, pc2 : array_like (3,)
        Commanded positions.
    abc1, abc2, abc_c1, abc_c2 : array_like (n, 3) and (3,), optional
        Attained and commanded a, b, c angles (rad) for the orientation characteristics.

    Returns
    -------
    dict
        ``n``, ``Dc``, ``D_mean``, ``AD`` (AD_P), ``ADx``, ``ADy``, ``ADz``, ``RD`` (RD_P, 3 S_D),
        ``RDx``, ``RDy``, ``RDz``; with angles ``ADa`` ... ``RDc``.
    """
    p1, p2 = np.asarray(p1, dtype=float), np.asarray(p2, dtype=float)
    if p1.shape != p2.shape or p1.ndim != 2 or p1.shape[1] != 3:
        raise KinchainError(f"expected `p1` and `p2` with one shape (n, 3), got {p1.shape} and {p2.shape}")
    n = p1.shape[0]
    if n < 2:
        raise KinchainError(f"expected at least 2 pairs of visits, got {n}")
    pc1, pc2 = np.asarray(pc1, dtype=float), np.asarray(pc2, dtype=float)
    Dj = np.linalg.norm(p1 - p2, axis=1)
    Dc = float(np.linalg.norm(pc1 - pc2))
    out: dict[str, Any] = {
        "n": n,
        "Dc": Dc,
        "D_mean": float(Dj.mean()),
        "AD": float(Dj.mean() - Dc),
        "RD": float(3.0 * Dj.std(ddof=1)),
    }
    for k, ax in enumerate(AXES):
        Dk = np.abs(p1[:, k] - p2[:, k])
        out[f"AD{ax}"] = float(Dk.mean() - abs(pc1[k] - pc2[k]))
        out[f"RD{ax}"] = float(3.0 * Dk.std(ddof=1))
    if abc1 is not None and abc2 is not None and abc_c1 is not None and abc_c2 is not None:
        a1, a2 = np.asarray(abc1, dtype=float), np.asarray(abc2, dtype=float)
        c1, c2 = np.asarray(abc_c1, dtype=float), np.asarray(abc_c2, dtype=float)
        for k, ang in enumerate(ANGLES):
            Dk = np.abs(_wrap(a1[:, k] - a2[:, k]))
            out[f"AD{ang}"] = float(Dk.mean() - abs(float(_wrap(c1[k] - c2[k]))))
            out[f"RD{ang}"] = float(3.0 * Dk.std(ddof=1))
    return out


def drift_characteristics(p: Any, pc: Any, t: Any, block: int = 10) -> dict[str, Any] | None:
    """Drift of pose accuracy and repeatability (7.2.5) of one pose: the visits in the order
    of `t` in consecutive groups of `block`; ``dAP = |AP_{t=1} − AP_{t=T}|``, ``dRP =
    |RP_{t=1} − RP_{t=T}|``. None when fewer than two groups (a last group shorter than half a
    block is merged into the one before).

    Returns
    -------
    dict or None
        ``dAP``, ``dRP``, ``block``, ``groups`` (list of {t, n, AP, RP}: t the groups' mean
        time or order key).
    """
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 2:
        raise KinchainError(f"expected `block` to be an integer >= 2, got {block!r}")
    p = np.asarray(p, dtype=float)
    t = np.asarray(t, dtype=float)
    pc = np.asarray(pc, dtype=float)
    order = np.argsort(t, kind="stable")
    starts = list(range(0, len(order), block))
    chunks = [order[s : s + block] for s in starts]
    if len(chunks) > 1 and len(chunks[-1]) < max(2, block // 2):
        chunks[-2] = np.concatenate([chunks[-2], chunks[-1]])
        chunks.pop()
    if len(chunks) < 2:
        return None
    groups = []
    for c in chunks:
        pg = p[c]
        groups.append(
            {"t": float(t[c].mean()), "n": int(c.size), "AP": float(np.linalg.norm(pg.mean(axis=0) - pc)),
             "RP": _rp(pg)[0]}
        )
    return {
        "dAP": abs(groups[0]["AP"] - groups[-1]["AP"]),
        "dRP": abs(groups[0]["RP"] - groups[-1]["RP"]),
        "block": int(block),
        "groups": groups,
    }


def commanded_poses(meas: Measurements, model: Any = None) -> dict[str, tuple[np.ndarray, np.ndarray | None]]:
    """Pose id -> (commanded position (3,), commanded rotation (3, 3) or None), in file order:
    from the ``cmd_*`` columns (which must agree within a pose id), or else the FK of `model`
    at the rows' joint values (which must then agree within a pose id)."""
    if not isinstance(meas, Measurements):
        raise KinchainError(f"expected `meas` to be Measurements, got {type(meas).__name__}")
    if meas.pose_id is None:
        raise KinchainError(
            f"{meas.source}: accuracy/repeatability needs a `pose_id` column that groups "
            "repeated measurements of one commanded pose"
        )
    if meas.cmd_position is not None and model is not None:
        raise KinchainError(
            f"{meas.source}: the file gives the commanded poses (cmd_* columns), so a robot model "
            "would not be used: leave out the model (--robot), or drop the cmd_* columns to take the "
            "commanded poses from its FK"
        )
    if meas.cmd_position is None and model is None:
        raise KinchainError(
            f"{meas.source}: no commanded pose: give cmd_x, cmd_y, cmd_z (and cmd_qw..cmd_qz) "
            "columns or a robot model whose FK at q is the commanded pose"
        )
    ids = np.asarray(meas.pose_id, dtype=object)
    out = {}
    for pid in dict.fromkeys(meas.pose_id):
        rows = np.flatnonzero(ids == pid)
        if meas.cmd_position is not None:
            pcs = meas.cmd_position[rows]
            if np.abs(pcs - pcs[0]).max() > 1e-9:
                raise KinchainError(
                    f"{meas.source}: pose_id {pid!r}: the rows' commanded positions differ "
                    f"(lines {meas.lines[rows].tolist()[:10]}); one pose id needs one commanded pose"
                )
            Rc = meas.cmd_rotation[rows[0]] if meas.cmd_rotation is not None else None
            out[str(pid)] = (pcs[0], Rc)
        else:
            qs = meas.q[rows]
            if np.abs(qs - qs[0]).max() > 1e-9:
                raise KinchainError(
                    f"{meas.source}: pose_id {pid!r}: the rows' joint values differ "
                    f"(lines {meas.lines[rows].tolist()}); one commanded pose needs one q"
                )
            Tc = np.asarray(model.fk(qs[0]))
            out[str(pid)] = (Tc[:3, 3], Tc[:3, :3])
    return out


@dataclass(frozen=True)
class Iso9283Report:
    """The characteristics of a test run (dicts of `pose_characteristics` and friends, SI)."""

    source: str
    poses: list[dict[str, Any]]
    vap: list[dict[str, Any]]
    distance: list[dict[str, Any]]
    drift: list[dict[str, Any]]
    summary: dict[str, Any]
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "standard": "ISO 9283:1998",
            "source": self.source,
            "units": "m, rad",
            "poses": self.poses,
            "vAP": self.vap,
            "distance": self.distance,
            "drift": self.drift,
            "summary": self.summary,
            "notes": self.notes,
        }

    def text(self) -> str:
        """The report for reading (mm and degrees)."""
        deg = 180.0 / math.pi
        L = [f"ISO 9283 performance characteristics of {self.source}",
             "pose accuracy AP and repeatability RP (7.2.1, 7.2.2) [mm]",
             f"{'pose':>8} {'n':>4} {'AP':>9} {'APx':>9} {'APy':>9} {'APz':>9} {'RP':>9}"]
        for p in self.poses:
            L.append(f"{p['pose_id']:>8} {p['n']:4d} " + " ".join(
                f"{p[k] * 1e3:9.4f}" for k in ("AP", "APx", "APy", "APz", "RP")))
        if any("APa" in p for p in self.poses):
            L.append("orientation [deg]")
            L.append(f"{'pose':>8} {'APa':>9} {'APb':>9} {'APc':>9} {'RPa':>9} {'RPb':>9} {'RPc':>9}")
            for p in self.poses:
                if "APa" in p:
                    L.append(f"{p['pose_id']:>8} " + " ".join(
                        f"{p[k] * deg:9.5f}" for k in ("APa", "APb", "APc", "RPa", "RPb", "RPc")))
        if self.vap:
            L.append("multi-directional pose accuracy variation vAP (7.2.3)")
            for v in self.vap:
                extra = "".join(f", vAP{a} {v[f'vAP{a}'] * deg:.5f} deg" for a in ANGLES if f"vAP{a}" in v)
                L.append(f"{v['pose_id']:>8}: vAP {v['vAP'] * 1e3:.4f} mm ({len(v['n'])} directions){extra}")
        for d in self.distance:
            L.append(f"distance {d['pose_from']} - {d['pose_to']} (7.3, n = {d['n']}): Dc {d['Dc'] * 1e3:.3f} mm, "
                     f"AD {d['AD'] * 1e3:.4f} mm (x {d['ADx'] * 1e3:.4f}, y {d['ADy'] * 1e3:.4f}, "
                     f"z {d['ADz'] * 1e3:.4f}), RD ±{d['RD'] * 1e3:.4f} mm")
        for d in self.drift:
            L.append(f"drift {d['pose_id']} (7.2.5, {len(d['groups'])} groups of {d['block']}): "
                     f"dAP {d['dAP'] * 1e3:.4f} mm, dRP {d['dRP'] * 1e3:.4f} mm")
        s = self.summary
        L.append(f"worst: AP {s['AP_max'] * 1e3:.4f} mm, RP {s['RP_max'] * 1e3:.4f} mm")
        L.extend(f"note: {n}" for n in self.notes)
        return "\n".join(L) + "\n"


def _pairs(ids: Sequence[str], pairs: Sequence[tuple[str, str]] | None) -> list[tuple[str, str]]:
    if pairs is None:
        if "P2" in ids and "P4" in ids:
            return [("P2", "P4")]  # the standard's poses for distance accuracy
        return [(ids[0], ids[1])] if len(ids) >= 2 else []
    for a, b in pairs:
        for x in (a, b):
            if x not in ids:
                raise KinchainError(f"expected pose ids of the file in `pairs`, got {x!r} (ids: {', '.join(ids)})")
    return [(str(a), str(b)) for a, b in pairs]


def iso9283_report(
    data: Iso9283Data | Measurements,
    model: Any = None,
    *,
    pairs: Sequence[tuple[str, str]] | None = None,
    drift_block: int = 10,
    intervals: bool = True,
) -> Iso9283Report:
    """The ISO 9283 static characteristics of a test run.

    Parameters
    ----------
    data : Iso9283Data or Measurements
        The visits (``pose_id``; commanded poses from ``cmd_*`` or `model`).
    model : optional
        A model whose FK at q is the commanded pose (when no ``cmd_*`` columns).
    pairs : sequence of (pose id, pose id), optional
        Pose pairs for AD and RD (default: P2-P4 as the standard, else the first two poses).
        Visits are paired by cycle where cycles are given, else by their order.
    drift_block : int
        Visits per group for the drift (see the module notes).
    intervals : bool
        Add confidence intervals.

    Notes
    -----
    AP and RP of a pose use the visits of the pose test (direction label ``cycle``, as `kinchain
    iso9283 plan` writes it), else those of the pose's first direction in the file; vAP uses
    the directions other than ``cycle`` (all of them where fewer than two others), where a pose
    has two or more.
    """
    if isinstance(data, Measurements):
        data = Iso9283Data(data)
    if not isinstance(data, Iso9283Data):
        raise KinchainError(f"expected `data` to be Iso9283Data or Measurements, got {type(data).__name__}")
    meas = data.meas
    cmd = commanded_poses(meas, model)
    ids = np.asarray(meas.pose_id, dtype=object)
    dirs = np.asarray(data.direction if data.direction is not None else ("",) * meas.n_poses, dtype=object)
    have_rot = meas.rotation is not None
    notes: list[str] = []
    poses, vap, drift = [], [], []
    main_rows: dict[str, np.ndarray] = {}
    abc_all = abc_angles(meas.rotation)[0] if have_rot else None
    for pid, (pc, Rc) in cmd.items():
        rows = np.flatnonzero(ids == pid)
        labels = list(dict.fromkeys(dirs[rows]))
        if POSE_TEST_DIRECTION in labels:  # the pose test's visits first
            labels.remove(POSE_TEST_DIRECTION)
            labels.insert(0, POSE_TEST_DIRECTION)
        main = rows[dirs[rows] == labels[0]]
        if main.size < 2:
            raise KinchainError(
                f"{meas.source}: pose_id {pid!r} (line {meas.lines[rows[0]]}) has {main.size} visit(s)"
                + (f" from direction {labels[0]!r}" if labels[0] else "")
                + "; repeatability needs at least 2"
            )
        main_rows[pid] = main
        R = meas.rotation[main] if meas.rotation is not None and Rc is not None else None
        rec = {"pose_id": pid, "direction": str(labels[0]),
               **pose_characteristics(meas.position[main], pc, R, Rc, intervals=intervals)}
        rec["lines"] = meas.lines[main].tolist()
        if "note" in rec:
            notes.append(f"{pid}: {rec['note']}")
        poses.append(rec)
        vlabels = [h for h in labels if h != POSE_TEST_DIRECTION]
        if len(vlabels) < 2:
            vlabels = labels
        if len(vlabels) >= 2:
            labels = vlabels
            posd = {str(h): meas.position[rows[dirs[rows] == h]] for h in labels}
            angd = None
            if abc_all is not None and Rc is not None and "APa" in rec:
                ac = abc_angles(Rc)[0]
                angd = {str(h): ac + _wrap(abc_all[rows[dirs[rows] == h]] - ac) for h in labels}
            vap.append({"pose_id": pid, **multidirectional_variation(posd, angd)})
        order_key = data.time if data.time is not None else data.cycle
        if order_key is not None:
            d = drift_characteristics(meas.position[main], pc, order_key[main], drift_block)
            if d is not None:
                drift.append({"pose_id": pid, "key": "time" if data.time is not None else "cycle", **d})
    dist = []
    for a, b in _pairs(list(cmd), pairs):
        ra, rb = main_rows[a], main_rows[b]
        if data.cycle is not None:
            ca = {int(c): r for c, r in zip(data.cycle[ra], ra, strict=True)}
            cb = {int(c): r for c, r in zip(data.cycle[rb], rb, strict=True)}
            common = sorted(set(ca) & set(cb))
            ra = np.array([ca[c] for c in common], dtype=int)
            rb = np.array([cb[c] for c in common], dtype=int)
        else:
            m = min(ra.size, rb.size)
            ra, rb = ra[:m], rb[:m]
        if ra.size < 2:
            notes.append(f"distance {a}-{b}: fewer than 2 pairs of visits (by cycle): left out")
            continue
        ang: tuple[Any, ...] = ()
        if abc_all is not None and cmd[a][1] is not None and cmd[b][1] is not None:
            ang = (abc_all[ra], abc_all[rb], abc_angles(cmd[a][1])[0], abc_angles(cmd[b][1])[0])
        dist.append({"pose_from": a, "pose_to": b,
                     **distance_characteristics(meas.position[ra], meas.position[rb], cmd[a][0], cmd[b][0], *ang)})
    summary: dict[str, Any] = {"n_poses": len(poses), "n_rows": int(meas.n_poses)}
    for key in ("AP", "RP", "APa", "APb", "APc", "RPa", "RPb", "RPc"):
        vals = [abs(p[key]) for p in poses if key in p]
        if vals:
            summary[f"{key}_max"] = float(max(vals))
    if vap:
        summary["vAP_max"] = float(max(v["vAP"] for v in vap))
    return Iso9283Report(meas.source, poses, vap, dist, drift, summary, notes)
