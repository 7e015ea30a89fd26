"""Workspace pictures: tip positions of uniformly sampled configurations (batched FK), as
sections through the base axis and across it, and as a 3D cloud.

`sample_configurations` draws q uniformly within the joint limits; `tip_positions` evaluates
the batched forward kinematics in chunks; `sample_metric` gives each sample a dexterity value
(manipulability or inverse condition number of the position Jacobian); `vertical_section`
and `horizontal_section` cut the workspace; `plot_workspace` draws them.

Sections are taken in the frame of joint 1 (`section_frame`): its axis u (the base axis;
ẑ_s when joint 1 is prismatic), the height h along u above the floor (the plane through the
origin of {s} perpendicular to u) and the distance r from the axis. When joint 1 is revolute
(no pitch, no mimic coupling), turning it turns the whole arm rigidly about u, so every sample
can be turned into the section plane where joint 1's limits allow: the vertical section uses
every sample (a sample at azimuth φ lies in the half-plane at azimuth φ0 after turning joint 1
by φ0 - φ, if q1 + φ0 - φ is within the limits, modulo 2π), and the horizontal section
redraws joint 1 uniformly for the samples within a thin slab of height (which is the uniform
distribution again, since h does not depend on q1). `plot_workspace` cuts its sections from
ten times more configurations than its cloud shows (at most 400 000 more), as a section is
thin. Otherwise the sections keep the samples
within a slab of thickness `thickness` around the plane.

Shading per cell of a square grid: ``density`` (the share of configurations that reach the
cell, relative to the densest cell, log scale: a proxy for dexterity), ``reach`` (reached or
not), ``manipulability`` (mean over the cell of ``w = σ1 σ2 σ3`` of the 3 x dof position
Jacobian, Yoshikawa 1985; ``σ1 σ2`` for a planar arm), ``condition`` (mean of the inverse
condition number ``σ_min / σ_max`` of that Jacobian: 1 isotropic, 0 singular) or ``height``.
Empty cells are white: holes and the space beyond reach; a dark line outlines the reached
region. The grid adapts to the number of points (the sparsest tenth of the reached cells
hold three points or more), so that thin sampling does not punch false holes, and an empty
cell with at least seven reached
neighbours is shown as reached (a hole of one cell is below the grid's resolution), as is a
cell next to axis 1 whose emptiness its neighbours make likely by chance (`_grid`). The floor
(hatched, with the region below it greyed), the base, axis 1 and the chain at q are drawn on
the sections. Units: m and rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot
from kinchain.lie.se3 import _screw_line
from kinchain.plot import style
from kinchain.plot.chain3d import as_chain, draw_chain, place_labels, scene_scale

__all__ = [
    "LAYOUTS",
    "METRICS",
    "SectionFrame",
    "horizontal_section",
    "plot_workspace",
    "sample_configurations",
    "sample_metric",
    "sampling_ranges",
    "section_frame",
    "tip_positions",
    "vertical_section",
]

#: Shadings of `plot_workspace` (see the module docstring).
METRICS = ("density", "reach", "manipulability", "condition", "height")
#: Layouts of `plot_workspace`: 3D cloud and both sections, the sections only, the cloud only.
LAYOUTS = ("both", "sections", "cloud")
Metric = Literal["density", "reach", "manipulability", "condition", "height"]
Layout = Literal["both", "sections", "cloud"]


def sampling_ranges(chain: Chain, prismatic_range: tuple[float, float] | None = None) -> FloatArray:
    """Ranges (dof, 2) that `sample_configurations` draws each coordinate from.

    The chain's finite coordinate limits; where a limit is infinite or missing, ``[-π, π]``
    for a revolute coordinate and `prismatic_range` for a prismatic one (default ``[0, L]``,
    L the largest extent of the frame origins at home, `scene_scale`).
    """
    names = chain.coordinate_names
    types = [chain.joint_types[chain.joint_names.index(n)] for n in names]
    lim = chain.coordinate_limits
    if prismatic_range is None:
        prismatic_range = (0.0, scene_scale(chain))
    lo_p, hi_p = (float(x) for x in prismatic_range)
    if not (np.isfinite(lo_p) and np.isfinite(hi_p) and lo_p <= hi_p):
        raise KinchainError(f"expected a finite `prismatic_range` (lo <= hi), got {prismatic_range}")
    out = np.empty((chain.dof, 2))
    for i, t in enumerate(types):
        default = (-np.pi, np.pi) if t == "revolute" else (lo_p, hi_p)
        for k in range(2):
            x = np.nan if lim is None else lim[i, k]
            out[i, k] = x if np.isfinite(x) else default[k]
    return out


def sample_configurations(
    robot: Chain | DHRobot,
    n: int,
    *,
    seed: int | None = 0,
    prismatic_range: tuple[float, float] | None = None,
) -> FloatArray:
    """`n` configurations (n, dof) drawn uniformly from `sampling_ranges` (seeded, reproducible)."""
    chain = as_chain(robot)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise KinchainError(f"expected `n` to be a positive integer, got {n!r}")
    from kinchain.kinematics.derive import MAX_SAMPLED_VALUES

    if n * max(chain.dof, 1) > MAX_SAMPLED_VALUES:  # checked before allocating
        raise KinchainError(
            f"expected `n` at most {MAX_SAMPLED_VALUES // max(chain.dof, 1)} for {chain.dof} "
            f"coordinates (n x coordinates <= {MAX_SAMPLED_VALUES:.0e}), got {n}"
        )
    r = sampling_ranges(chain, prismatic_range)
    rng = np.random.default_rng(seed)
    return r[:, 0] + (r[:, 1] - r[:, 0]) * rng.random((int(n), chain.dof))


def tip_positions(robot: Chain | DHRobot, Q: ArrayLike, *, chunk: int = 20000) -> FloatArray:
    """Tip (end-effector origin) positions (m, 3) of configurations `Q` (m, dof), batched FK."""
    chain = as_chain(robot)
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != chain.dof:
        raise KinchainError(f"expected `Q` with shape (m, {chain.dof}), got {Q.shape}")
    out = np.empty((Q.shape[0], 3))
    for s in range(0, Q.shape[0], chunk):
        out[s : s + chunk] = chain.fk(Q[s : s + chunk])[:, :3, 3]
    return out


# ------------------------------------------------------------------------------ section frame
@dataclass(frozen=True)
class SectionFrame:
    """The frame the sections are cut in (see the module docstring).

    Attributes
    ----------
    origin : ndarray (3,)
        The point of axis 1 nearest the origin of {s} (the floor is the plane through the
        origin of {s} perpendicular to `axis`, at height 0).
    axis : ndarray (3,)
        u: joint 1's axis (pointing up, ``u · ẑ_s >= 0``), or ẑ_s when joint 1 is prismatic.
    e1, e2 : ndarray (3,)
        Azimuth 0 and 90° directions, perpendicular to u (e1: x̂_s made perpendicular to u).
    rotates : bool
        Whether joint 1 turns the whole arm rigidly about u (revolute, no pitch, no coupling).
    q1_range : (float, float)
        The range joint 1 is sampled in (rad).
    axis_name : str
        "axis 1", or "the z axis of {s}" when joint 1 is prismatic (for titles).
    """

    origin: FloatArray
    axis: FloatArray
    e1: FloatArray
    e2: FloatArray
    rotates: bool
    q1_range: tuple[float, float]
    axis_name: str = "axis 1"

    def coordinates(self, P: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Height h, and the in-plane coordinates x (along e1) and y (along e2) of points (m, 3)."""
        d = np.asarray(P, dtype=float) - self.origin
        return d @ self.axis, d @ self.e1, d @ self.e2


def section_frame(robot: Chain | DHRobot, prismatic_range: tuple[float, float] | None = None) -> SectionFrame:
    """The `SectionFrame` of a chain: axis 1 and the floor through the origin of {s}."""
    chain = as_chain(robot)
    ez = np.array([0.0, 0.0, 1.0])
    rev = chain.n_joints > 0 and chain.joint_types[0] == "revolute"
    pitch = 0.0
    if rev:
        u, c, pitch = _screw_line(chain.screws[0])
    else:
        u, c = ez, np.zeros(3)
    if float(u @ ez) < 0:
        u = -u
    ref = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - u * (ref @ u)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    rotates = bool(rev and abs(pitch) < 1e-12 and chain.coupling is None and chain.dof > 0)
    lo, hi = sampling_ranges(chain, prismatic_range)[0] if chain.dof else (0.0, 0.0)
    return SectionFrame(origin=c, axis=u, e1=e1, e2=e2, rotates=rotates, q1_range=(float(lo), float(hi)),
                        axis_name="axis 1" if rev else "the z axis of {s}")


# ------------------------------------------------------------------------------ metrics
def sample_metric(robot: Chain | DHRobot, Q: ArrayLike, metric: Metric, *, chunk: int = 20000) -> FloatArray | None:
    """The shading value of each configuration (m,), or None for "density" and "reach".

    "manipulability": ``σ1 ⋯ σk`` of the position rows (3 x dof) of the Jacobian of the tip
    point, k its generic rank over the samples (3 in space, 2 for a planar arm); "condition":
    ``σk / σ1`` (1 isotropic, 0 singular); "height": the tip's height above the floor.
    """
    if metric not in METRICS:
        raise KinchainError(f"expected `metric` to be one of {METRICS}, got {metric!r}")
    if metric in ("density", "reach"):
        return None
    chain = as_chain(robot)
    Q = np.asarray(Q, dtype=float)
    if metric == "height":
        h, _, _ = section_frame(chain).coordinates(tip_positions(chain, Q, chunk=chunk))
        return h
    from kinchain.kinematics.analysis import point_jacobian

    s = np.empty((Q.shape[0], min(3, chain.dof)))
    for a in range(0, Q.shape[0], chunk):
        Jp = point_jacobian(chain, Q[a : a + chunk])[:, :3, :]
        s[a : a + chunk] = np.linalg.svd(Jp, compute_uv=False)
    smax = float(s.max()) if s.size else 0.0
    if smax == 0.0:
        return np.zeros(Q.shape[0])
    k = int(np.max(np.sum(s > 1e-8 * smax, axis=1)))
    if metric == "manipulability":
        return np.prod(s[:, :k], axis=1)
    return s[:, k - 1] / np.maximum(s[:, 0], 1e-300)


# ------------------------------------------------------------------------------ sections
def _wrap(a: FloatArray) -> FloatArray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _turnable(q1: FloatArray, delta: FloatArray, lo: float, hi: float) -> FloatArray:
    """Whether q1 + delta (modulo 2π) can be reached within [lo, hi]."""
    ok = np.zeros(q1.shape, dtype=bool)
    for k in range(-3, 4):
        t = q1 + delta + 2 * np.pi * k
        ok |= (t >= lo - 1e-12) & (t <= hi + 1e-12)
    return ok


def vertical_section(
    frame: SectionFrame,
    Q: ArrayLike,
    P: ArrayLike,
    values: ArrayLike | None = None,
    *,
    azimuth: float = 0.0,
    thickness: float | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Points of the section by the plane through axis 1 at `azimuth` (rad, from e1).

    Returns ``(s, h, values)``: the signed distance s from the axis in that plane (positive
    on the `azimuth` side), the height h above the floor, and the samples' values (or None).
    With ``frame.rotates`` each sample is turned into the plane by joint 1 where its limits
    allow (on either side); otherwise the samples within ``thickness`` of the plane are kept.
    """
    Q = np.asarray(Q, dtype=float)
    h, x, y = frame.coordinates(np.asarray(P, dtype=float))
    v = None if values is None else np.asarray(values, dtype=float)
    if frame.rotates:
        r, phi = np.hypot(x, y), np.arctan2(y, x)
        lo, hi = frame.q1_range
        parts_s, parts_h, parts_v = [], [], []
        for sign, target in ((1.0, azimuth), (-1.0, azimuth + np.pi)):
            ok = np.asarray(_turnable(Q[:, 0], _wrap(target - phi), lo, hi), dtype=bool)
            parts_s.append(sign * r[ok])
            parts_h.append(h[ok])
            if v is not None:
                parts_v.append(v[ok])
        return np.concatenate(parts_s), np.concatenate(parts_h), (np.concatenate(parts_v) if v is not None else None)
    if thickness is None:
        raise KinchainError("expected a `thickness` (m) for a section without a revolute joint 1")
    c, s_ = np.cos(azimuth), np.sin(azimuth)
    along = c * x + s_ * y
    across = -s_ * x + c * y
    ok = np.abs(across) < thickness
    return along[ok], h[ok], (v[ok] if v is not None else None)


def horizontal_section(
    frame: SectionFrame,
    Q: ArrayLike,
    P: ArrayLike,
    values: ArrayLike | None = None,
    *,
    height: float,
    thickness: float,
    copies: int = 1,
    seed: int | None = 0,
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Points (x along e1, y along e2) of the section at `height` above the floor.

    The samples whose tip lies within `thickness` of that height; with ``frame.rotates``
    each of them `copies` times with joint 1 redrawn uniformly within its range (still a
    uniform sample of the configurations, as h does not depend on q1).
    """
    Q = np.asarray(Q, dtype=float)
    h, x, y = frame.coordinates(np.asarray(P, dtype=float))
    v = None if values is None else np.asarray(values, dtype=float)
    ok = np.abs(h - height) < thickness
    x, y, q1 = x[ok], y[ok], Q[ok, 0]
    v = None if v is None else v[ok]
    if frame.rotates and copies > 1 and x.size:
        rng = np.random.default_rng(seed)
        lo, hi = frame.q1_range
        turn = lo + (hi - lo) * rng.random((copies, x.size)) - q1
        c, s = np.cos(turn), np.sin(turn)
        x, y = (c * x - s * y).ravel(), (s * x + c * y).ravel()
        v = None if v is None else np.tile(v, copies)
    return x, y, v


def _grid(X: FloatArray, Y: FloatArray, V: FloatArray | None, extent: tuple[float, float, float, float],
          metric: str, axis_rings: bool = False, centre: tuple[Any, ...] | None = None
          ) -> tuple[FloatArray, FloatArray, np.ma.MaskedArray, FloatArray]:
    """Cell edges, the masked cell statistic and the counts of points on a square grid over
    `extent` (with an edge at x = 0), with cells as small as the sparse cells allow (40-160
    across): the 10th percentile of the counts of reached cells is at least three.

    `axis_rings`: the points are rings about the axis x = 0 turned into the plane (the
    vertical section), so a cell's expected count grows with its distance from the axis (the
    ring's volume, ∝ 2k + 1 for the k-th column from the axis); an empty cell of the four
    columns next to the axis is filled with the count its outer neighbour implies when that
    is below three (a zero is then not unlikely: e^-3 = 5 %) and the column as a whole holds
    at least 30 % of the points its neighbour implies; otherwise it is kept empty (a hole,
    such as the cylinder about axis 1 that an arm with a shoulder offset cannot reach).

    `centre`: ``(r, φ, q1, (lo, hi))`` of the distinct samples of a horizontal section whose
    points were turned about the axis; a cell within four cells of the axis (where few
    samples fall, as their share grows with the radius) counts as reached when one of them,
    turned within joint 1's range, passes through it."""
    x0, x1, y0, y1 = extent
    span = max(x1 - x0, y1 - y0)
    cells = 160
    while True:
        size = span / cells
        xe = np.concatenate([-np.arange(size, -x0 + size, size)[::-1], np.arange(0.0, x1 + size, size)])
        ye = np.arange(y0, y1 + size, size)
        counts, _, _ = np.histogram2d(X, Y, bins=[xe, ye])
        far = counts[np.abs((xe[:-1] + xe[1:]) / 2) > 4 * size] if axis_rings else counts
        hit = far[far > 0]
        # coarser until the sparsest reached cells (10th percentile) hold three points
        if cells <= 40 or hit.size == 0 or np.percentile(hit, 10) >= 3:
            break
        cells = max(40, int(cells * 0.85))
    if axis_rings:
        counts = _fill_axis(counts, xe)
    if centre is not None:
        counts = _fill_centre(counts, xe, ye, *centre)
    counts = _fill_pinholes(counts)
    if metric == "density":
        stat = counts / max(float(counts.max()), 1.0)
    elif metric == "reach":
        stat = (counts > 0).astype(float)
    else:
        assert V is not None
        sums, _, _ = np.histogram2d(X, Y, bins=[xe, ye], weights=V)
        raw, _, _ = np.histogram2d(X, Y, bins=[xe, ye])
        stat = sums / np.maximum(raw, 1)
        filled = (raw == 0) & (counts > 0)
        if filled.any():  # a filled pinhole takes the mean value of its neighbours
            pad = np.pad(stat, 1)
            has = np.pad(raw > 0, 1).astype(float)
            num = sum(np.roll(np.roll(pad * has, a, 0), b, 1) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b)
            den = sum(np.roll(np.roll(has, a, 0), b, 1) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b)
            stat = np.where(filled, (num / np.maximum(den, 1))[1:-1, 1:-1], stat)
    return xe, ye, np.ma.masked_where(counts == 0, stat), counts


def _fill_axis(counts: FloatArray, xe: FloatArray) -> FloatArray:
    """Fill the thinly sampled cells next to the axis x = 0 (see `_grid`)."""
    counts = counts.copy()
    j0 = int(np.argmin(np.abs(xe)))  # the edge at x = 0: columns j0 + k and j0 - 1 - k
    for k in range(3, -1, -1):
        for inner, outer in ((j0 + k, j0 + k + 1), (j0 - 1 - k, j0 - 2 - k)):
            if not (0 <= inner < counts.shape[0] and 0 <= outer < counts.shape[0]):
                continue
            lam = counts[outer] * (2 * k + 1) / (2 * k + 3)
            rows = counts[outer] > 0
            if counts[inner][rows].sum() < 0.3 * lam[rows].sum():
                continue  # the column holds far fewer points than its neighbour implies: a hole
            fill = (counts[inner] == 0) & rows & (lam < 3)
            counts[inner] = np.where(fill, lam, counts[inner])
    return counts


def _fill_centre(counts: FloatArray, xe: FloatArray, ye: FloatArray, r: FloatArray, phi: FloatArray,
                 q1: FloatArray, q1_range: tuple[float, float]) -> FloatArray:
    """Mark reached the empty cells near the axis that a sample passes through (see `_grid`)."""
    counts = counts.copy()
    size = float(xe[1] - xe[0])
    xc, yc = (xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2
    lo, hi = q1_range
    for i in np.flatnonzero(np.abs(xc) < 4 * size):
        for j in np.flatnonzero(np.abs(yc) < 4 * size):
            rc = float(np.hypot(xc[i], yc[j]))
            if counts[i, j] > 0 or rc > 4 * size:
                continue
            near = np.abs(r - rc) < size / np.sqrt(2)
            if not near.any():
                continue
            turn = (np.arctan2(yc[j], xc[i]) - phi[near] + np.pi) % (2 * np.pi) - np.pi
            if _turnable(q1[near], turn, lo, hi).any():
                counts[i, j] = 1.0
    return counts


def _fill_pinholes(counts: FloatArray) -> FloatArray:
    """Counts with every empty cell that has at least seven reached neighbours (of eight) given
    the mean count of its neighbours: a hole of one cell is below the grid's resolution and is
    mostly thin sampling near the boundary; larger holes are kept."""
    reached = np.pad(counts > 0, 1).astype(int)
    padded = np.pad(counts, 1)
    near = sum(np.roll(np.roll(reached, a, 0), b, 1) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b)
    total = sum(np.roll(np.roll(padded, a, 0), b, 1) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b)
    fill = (reached == 0) & (near >= 7)
    out = np.where(fill, total / np.maximum(near, 1), padded)
    return np.asarray(out[1:-1, 1:-1])


def _norm(metric: str, values: FloatArray | None) -> tuple[Any, str, str]:
    """Colour norm, colour map and colour-bar label of a metric."""
    from matplotlib.colors import LogNorm, Normalize

    cmap = style.CLOUD_CMAP
    if metric == "density":
        return LogNorm(vmin=1e-3, vmax=1.0), cmap, "share of configurations per cell\n(relative to the densest, log)"
    if metric == "reach":
        return Normalize(0.0, 1.0), "Blues", "reached"
    assert values is not None
    lo, hi = float(np.min(values)), float(np.max(values))
    if metric == "condition":
        return Normalize(0.0, 1.0), cmap, "inverse condition number σmin/σmax\nof the position Jacobian (mean per cell)"
    if metric == "manipulability":
        label = "manipulability σ1σ2σ3 of the position\nJacobian [m³ per rad³] (mean per cell)"
        return Normalize(0.0, hi if hi > 0 else 1.0), cmap, label
    return Normalize(lo, hi if hi > lo else lo + 1.0), cmap, "tip height above the floor [m]"


def _draw_section(ax: Any, X: FloatArray, Y: FloatArray, V: FloatArray | None, metric: str,
                  extent: tuple[float, float, float, float], norm: Any, cmap: str, gid: str,
                  axis_rings: bool = False, centre: tuple[Any, ...] | None = None) -> Any:
    xe, ye, stat, counts = _grid(X, Y, V, extent, metric, axis_rings, centre)
    mesh = ax.pcolormesh(xe, ye, stat.T, cmap=cmap, norm=norm, shading="flat", rasterized=True)
    mesh.set_gid(gid)
    if np.count_nonzero(counts):
        xc, yc = (xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2
        outline = ax.contour(xc, yc, (counts > 0).T.astype(float), levels=[0.5], colors="0.15", linewidths=0.8)
        outline.set_gid(f"{gid}-outline")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.kinchain_cells = (xe, ye, counts)
    return mesh


# ------------------------------------------------------------------------------ the figure
def plot_workspace(
    robot: Chain | DHRobot,
    n: int = 20000,
    *,
    seed: int | None = 0,
    q: ArrayLike | None = None,
    prismatic_range: tuple[float, float] | None = None,
    title: str | None = None,
    view: tuple[float, float] | None = None,
    size: tuple[float, float] | None = None,
    dpi: float = 110.0,
    layout: Layout = "both",
    metric: Metric = "density",
    azimuth: float = 0.0,
    height: float | None = None,
) -> Any:
    """A figure of the workspace from `n` sampled configurations, with the chain at `q`.

    Parameters
    ----------
    robot : Chain or DHRobot
    n : int
        Configurations drawn uniformly within the joint limits (`sample_configurations`).
    seed, prismatic_range
        As in `sample_configurations`.
    q : array_like (dof,), optional
        The configuration the chain is drawn at (zeros if None).
    title, view, size, dpi
        Figure title (default: robot, samples, shading), 3D viewing angles (degrees), size in
        inches (default by layout) and resolution of raster output.
    layout : {"both", "sections", "cloud"}
        The 3D cloud beside the two sections (default), the sections only, or the cloud only.
        A planar arm (no height to cut) has only the horizontal section.
    metric : {"density", "reach", "manipulability", "condition", "height"}
        Shading of the sections and colour of the cloud (see the module docstring).
    azimuth : float
        Azimuth (rad, from e1 of `section_frame`: x̂_s for a vertical axis 1) of the vertical
        section's plane.
    height : float, optional
        Height (m above the floor) of the horizontal section; default the height at which the
        samples reach farthest from axis 1 (the shoulder of most arms).

    Returns
    -------
    matplotlib.figure.Figure
        With ``kinchain_points`` (n, 3) on the 3D axes (when drawn) and on the figure, and
        ``kinchain_sections`` on the figure: a dict of the section axes ("vertical",
        "horizontal"), each with ``kinchain_cells`` = (x edges, y edges, counts). The cloud and
        the cells are rasterised in vector output, so that an SVG or PDF stays small.
    """
    chain = as_chain(robot)
    if layout not in LAYOUTS:
        raise KinchainError(f"expected `layout` to be one of {LAYOUTS}, got {layout!r}")
    if metric not in METRICS:
        raise KinchainError(f"expected `metric` to be one of {METRICS}, got {metric!r}")
    Q = sample_configurations(chain, n, seed=seed, prismatic_range=prismatic_range)
    P = tip_positions(chain, Q)
    values = sample_metric(chain, Q, metric)
    frame = section_frame(chain, prismatic_range)
    h, x, y = frame.coordinates(P)
    L = max(scene_scale(chain, q), float(np.max(P.max(0) - P.min(0))) / 2)
    planar = float(np.ptp(h)) < 1e-6 * L
    norm, cmap, cb_label = _norm(metric, values)
    if metric == "manipulability" and (planar or chain.dof < 3):
        k = min(2 if planar else 3, chain.dof)
        sig = "".join(f"σ{i + 1}" for i in range(k))
        cb_label = (f"manipulability {sig} of the position\nJacobian [m{'²' if k == 2 else ''} per "
                    f"rad{'²' if k == 2 else ''}] (mean per cell)")
    m = P.shape[0]
    with_cloud = layout in ("both", "cloud")
    sections = [] if layout == "cloud" else (["horizontal"] if planar else ["vertical", "horizontal"])
    if height is None:
        height = 0.0 if planar else float(h[np.argmax(np.hypot(x, y))])
    if size is None:
        size = (7.0, 6.4) if not sections else (5.2 * len(sections) + (6.0 if with_cloud else 0.0) + 0.8, 5.6)
    fig, ax3 = style.new_figure("3d" if with_cloud else "2d", size=size, dpi=dpi)
    if sections:
        fig.clear()
        ratios = ([1.25] if with_cloud else []) + [1.0] * len(sections) + [0.045]
        gs = fig.add_gridspec(1, len(ratios), width_ratios=ratios, left=0.02 if with_cloud else 0.07,
                              right=0.93, bottom=0.1, top=0.84, wspace=0.28)
        ax3 = fig.add_subplot(gs[0, 0], projection="3d") if with_cloud else None
        if ax3 is not None:
            style.apply(ax3)
    mappable = None
    if ax3 is not None:
        mappable = _draw_cloud(ax3, chain, P, h, values, metric, norm, cmap, q, L, frame, view,
                               azimuth if "vertical" in sections else None,
                               height if sections else None)
    sec_axes: dict[str, Any] = {}
    Qs, Ps, Vs = Q, P, values
    if sections:  # sections are thin: ten times more configurations (FK only)
        Qx = sample_configurations(chain, int(min(10 * m, 400_000)), seed=None if seed is None else seed + 1,
                                   prismatic_range=prismatic_range)
        Qs, Ps = np.concatenate([Q, Qx]), np.concatenate([P, tip_positions(chain, Qx)])
        if values is not None:
            Vs = np.concatenate([values, sample_metric(chain, Qx, metric)])
    R = float(np.max(np.hypot(x, y))) * 1.06 + 0.02 * L
    band = 0.035 * L
    for k, which in enumerate(sections):
        ax = fig.add_subplot(gs[0, k + (1 if with_cloud else 0)])
        style.apply(ax)
        ax.grid(False)
        if which == "vertical":
            S, H, V = vertical_section(frame, Qs, Ps, Vs, azimuth=azimuth, thickness=0.03 * L)
            top = max(float(h.max()), 0.0) + 0.06 * L
            bottom = min(float(h.min()), 0.0) - 0.06 * L - band
            mesh = _draw_section(ax, S, H, V, metric, (-R, R, bottom, top), norm, cmap, "kinchain-section-vertical",
                                 axis_rings=frame.rotates)
            _vertical_decor(ax, chain, q, frame, azimuth, R, bottom, band, L, height)
            # what the panel shows: its configurations (ten times the cloud's, see above) and
            # the points they give (turned onto both sides of the axis where joint 1 allows)
            how = (f"{len(Qs):,} configurations turned into the plane by joint 1\n"
                   f"({len(S):,} points: onto both sides of the axis, where joint 1 allows)"
                   if frame.rotates
                   else f"{len(S):,} of {len(Qs):,} configurations within ±{0.03 * L:.2g} m of the plane")
            ax.set_title(f"vertical section through {frame.axis_name} (azimuth {np.degrees(azimuth):.0f}°)\n{how}",
                         fontsize=style.FONT_SIZE)
            ax.set_xlabel(f"distance from {frame.axis_name} in the section plane [m]")
            ax.set_ylabel("height above the floor [m]")
        else:
            thick = 0.02 * L if not planar else 1e-6 * L + 1e-12
            in_slab = int(np.count_nonzero(np.abs(frame.coordinates(Ps)[0] - height) < thick))
            copies = int(np.clip(np.ceil(min(50 * m, 2_000_000) / max(in_slab, 1)), 1, 512))
            X, Y, V = horizontal_section(frame, Qs, Ps, Vs, height=height, thickness=thick,
                                         copies=copies, seed=seed)
            centre = None
            if frame.rotates:  # the distinct samples of the slab, to decide the cells at the axis
                hs, xs, ys = frame.coordinates(Ps)
                inside = np.abs(hs - height) < thick
                centre = (np.hypot(xs, ys)[inside], np.arctan2(ys, xs)[inside], Qs[inside, 0], frame.q1_range)
            mesh = _draw_section(ax, X, Y, V, metric, (-R, R, -R, R), norm, cmap, "kinchain-section-horizontal",
                                 centre=centre)
            _horizontal_decor(ax, chain, q, frame, L, azimuth if "vertical" in sections else None, R)
            redrawn = frame.rotates and copies > 1 and in_slab > 0
            how = (f"{in_slab:,} of {len(Qs):,} configurations in the slab"
                   if not planar else f"{in_slab:,} configurations")
            if redrawn:
                how += f",\neach with joint 1 redrawn {copies} times ({len(X):,} points)"
            if planar:
                ax.set_title(f"the plane of the arm\n{how}", fontsize=style.FONT_SIZE)
            else:
                ax.set_title(f"horizontal section at {height:.3g} m above the floor (±{thick:.2g} m)\n{how}",
                             fontsize=style.FONT_SIZE)
            aligned = abs(float(frame.axis[2])) > 1 - 1e-9
            ax.set_xlabel(("x" if aligned else "along e1") + " [m]")
            ax.set_ylabel("y [m]" if aligned else "along e2 [m]")
        ax.tick_params(labelsize=style.FONT_SIZE - 1)
        sec_axes[which] = ax
        mappable = mesh
    if sections and metric != "reach" and mappable is not None:
        cax = fig.add_subplot(gs[0, -1])
        cb = fig.colorbar(mappable, cax=cax)
        cb.set_label(cb_label, fontsize=style.FONT_SIZE - 0.5)
        cb.ax.tick_params(labelsize=style.FONT_SIZE - 1)
    elif not sections and mappable is not None and metric not in ("density", "reach"):
        cb = fig.colorbar(mappable, ax=ax3, shrink=0.55, pad=0.08)
        cb.set_label(cb_label, fontsize=style.FONT_SIZE - 0.5)
        cb.solids.set_alpha(1.0)
        cb.ax.tick_params(labelsize=style.FONT_SIZE - 1)
    if title is None:
        shade = {"density": "shaded by the density of configurations", "reach": "reached cells",
                 "manipulability": "shaded by manipulability", "condition": "shaded by the inverse condition number",
                 "height": "shaded by height"}[metric]
        counts = f"{m:,} configurations" if not sections else (
            f"{m:,} configurations in the cloud, {len(Qs):,} in the sections" if with_cloud
            else f"{len(Qs):,} configurations")
        title = f"{chain.name}: workspace of {counts} (uniform within the joint limits), {shade}"
    fig.suptitle(title, fontsize=style.TITLE_SIZE, y=0.985)
    fig.kinchain_points = P
    fig.kinchain_sections = sec_axes
    if ax3 is not None:
        place_labels(fig)
    return fig


def _draw_cloud(ax: Any, chain: Chain, P: FloatArray, h: FloatArray, values: FloatArray | None,
                metric: str, norm: Any, cmap: str, q: ArrayLike | None, L: float, frame: SectionFrame,
                view: tuple[float, float] | None, azimuth: float | None, height: float | None) -> Any:
    """The 3D cloud: coloured by the metric (or one colour, grey below the floor), the floor,
    the section planes and the chain."""
    m = P.shape[0]
    ms = float(np.clip(250.0 / np.sqrt(m), 0.5, 6.0))
    alpha = float(np.clip(40.0 / np.sqrt(m), 0.08, 0.6))
    if values is None:
        colors: Any = np.where((h < -1e-9 * L)[:, None], [[0.6, 0.6, 0.6, 1.0]],
                               [list(_rgba(style.SERIES_COLORS[0]))])
        kw: dict[str, Any] = {"c": colors}
    else:
        kw = {"c": values, "cmap": cmap, "norm": norm}
    cloud = ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=ms, alpha=alpha, linewidths=0, depthshade=False,
                       rasterized=True, **kw)
    cloud.set_gid("kinchain-workspace-cloud")
    cloud.set_zorder(0)
    ax.computed_zorder = False  # the chain is drawn over the cloud, not buried in it
    R = float(np.max(np.linalg.norm(P - frame.origin - np.outer(frame.coordinates(P)[0], frame.axis), axis=1)))
    R = max(R, 0.1 * L)
    # the floor: a square of side 2R in the plane h = 0, and the section planes' outlines
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    def square(center: FloatArray, a: FloatArray, b: FloatArray, ra: float, rb: float) -> FloatArray:
        return np.array([center + sa * ra * a + sb * rb * b for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])

    foot = frame.origin  # h = 0 on the axis
    floor = Poly3DCollection([square(foot, frame.e1, frame.e2, R, R)], facecolor=(0.5, 0.5, 0.5, 0.12),
                             edgecolor=(0.35, 0.35, 0.35, 0.6), linewidths=0.8)
    floor.set_gid("kinchain-workspace-floor")
    ax.add_collection3d(floor)
    hmin, hmax = float(h.min()), float(h.max())
    if azimuth is not None:
        d = np.cos(azimuth) * frame.e1 + np.sin(azimuth) * frame.e2
        mid = foot + frame.axis * (hmin + hmax) / 2
        plane = square(mid, d, frame.axis, R, max((hmax - hmin) / 2, 1e-3 * L))
        ln = ax.plot(*np.vstack([plane, plane[:1]]).T, color="0.2", linewidth=0.9, linestyle=(0, (5, 3)))[0]
        ln.set_gid("kinchain-workspace-plane-vertical")
    if height is not None:
        plane = square(foot + frame.axis * height, frame.e1, frame.e2, R, R)
        ln = ax.plot(*np.vstack([plane, plane[:1]]).T, color="0.2", linewidth=0.9, linestyle=(0, (1, 2)))[0]
        ln.set_gid("kinchain-workspace-plane-horizontal")
    drawing = draw_chain(ax, chain, q, frames="none", scale=L, joint_labels=False)
    corners = np.array([foot + sa * R * frame.e1 + sb * R * frame.e2 for sa in (-1, 1) for sb in (-1, 1)])
    style.set_equal_3d(ax, np.concatenate([P, drawing.points, corners]))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    style.set_view(ax, view)
    ax.kinchain_points = P
    ax.kinchain_drawing = drawing
    if values is None:
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], marker="o", linestyle="", color=style.SERIES_COLORS[0], label="tip positions")]
        if np.any(h < -1e-9 * L):
            handles.append(Line2D([], [], marker="o", linestyle="", color="0.6", label="below the floor"))
        ax.legend(handles=handles, loc="upper left", fontsize=style.FONT_SIZE - 1, frameon=False)
    return cloud


def _rgba(color: str) -> tuple[float, float, float, float]:
    from matplotlib.colors import to_rgba

    r, g, b, a = to_rgba(color)
    return (r, g, b, a)


def _chain_in_plane(chain: Chain, q: ArrayLike | None, frame: SectionFrame, azimuth: float | None
                    ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Height, x and y of the chain's frame origins at q, turned by joint 1 so that the tip lies
    at `azimuth` when joint 1 rotates the arm (a drawing aid; None: as it is)."""
    qq = np.zeros(chain.dof) if q is None else np.asarray(q, dtype=float)
    O = chain.fk_all(qq)[:, :3, 3]
    h, x, y = frame.coordinates(O)
    if azimuth is not None and frame.rotates:
        t = azimuth - float(np.arctan2(y[-1], x[-1])) if np.hypot(x[-1], y[-1]) > 1e-12 else 0.0
        moved = np.array(chain.frame_joints) >= 1  # frames that joint 1 turns
        c, s = np.cos(t), np.sin(t)
        x, y = np.where(moved, c * x - s * y, x), np.where(moved, s * x + c * y, y)
    return h, x, y


def _vertical_decor(ax: Any, chain: Chain, q: ArrayLike | None, frame: SectionFrame, azimuth: float,
                    R: float, bottom: float, band: float, L: float, height: float) -> None:
    """Floor (line and hatched band, below it a grey veil), base pedestal, axis 1, the chain
    turned into the plane, and the height of the horizontal section."""
    from matplotlib.patches import Rectangle

    ax.axhspan(bottom, 0.0, color="0.55", alpha=0.13, linewidth=0, zorder=2)
    hatch = Rectangle((-R, -band), 2 * R, band, facecolor="none", edgecolor="0.45", hatch="////",
                      linewidth=0, zorder=3)
    hatch.set_gid("kinchain-section-floor")
    ax.add_patch(hatch)
    ax.axhline(0.0, color="0.2", linewidth=1.3, zorder=4)
    ax.text(-R + 0.02 * R, bottom + 0.01 * L, "below the floor", fontsize=style.FONT_SIZE - 1.5, va="bottom",
            color="0.25", zorder=5)
    ax.axvline(0.0, color="0.3", linewidth=0.8, linestyle=(0, (8, 3, 2, 3)), zorder=4)
    h, x, y = _chain_in_plane(chain, q, frame, azimuth)
    d = np.array([np.cos(azimuth), np.sin(azimuth)])
    s = x * d[0] + y * d[1]
    ped_top = 0.05 * L  # a token pedestal: the base is drawn, not modelled
    base = Rectangle((-0.05 * L, -band), 0.1 * L, ped_top + band, facecolor="0.3", edgecolor="0.1",
                     linewidth=0.8, zorder=5)
    base.set_gid("kinchain-section-base")
    ax.add_patch(base)
    ax.plot(s, h, color=style.LINK_COLOR, linewidth=2.2, marker="o", markersize=3.2, markerfacecolor="white",
            zorder=6, solid_capstyle="round")[0].set_gid("kinchain-section-chain")
    ax.axhline(height, color="0.2", linewidth=0.8, linestyle=(0, (1, 2)), zorder=4)
    ax.text(-R * 0.98, height + 0.01 * L, "horizontal section", fontsize=style.FONT_SIZE - 2, ha="left",
            va="bottom", color="0.2", zorder=5)


def _horizontal_decor(ax: Any, chain: Chain, q: ArrayLike | None, frame: SectionFrame, L: float,
                      azimuth: float | None, R: float) -> None:
    """Base footprint and axis 1, the chain seen from above, the trace of the vertical section."""
    from matplotlib.patches import Circle

    base = Circle((0.0, 0.0), 0.06 * L, facecolor="0.3", edgecolor="0.1", linewidth=0.8, zorder=5)
    base.set_gid("kinchain-section-base")
    ax.add_patch(base)
    ax.plot([0], [0], marker="+", color="white", markersize=6, zorder=6)
    _, x, y = _chain_in_plane(chain, q, frame, azimuth)
    ax.plot(x, y, color=style.LINK_COLOR, linewidth=2.0, marker="o", markersize=3, markerfacecolor="white",
            zorder=6, alpha=0.8)[0].set_gid("kinchain-section-chain")
    if azimuth is not None:
        d = np.array([np.cos(azimuth), np.sin(azimuth)]) * R
        ax.plot([-d[0], d[0]], [-d[1], d[1]], color="0.2", linewidth=0.8, linestyle=(0, (5, 3)), zorder=4)
        ax.text(-d[0] * 0.97, -d[1] * 0.97 + 0.01 * R, "vertical section", fontsize=style.FONT_SIZE - 2,
                ha="left" if d[0] >= 0 else "right", va="bottom", color="0.2", zorder=5, rotation_mode="anchor")
