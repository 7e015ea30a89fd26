"""Workspace clouds: tip positions of uniformly sampled configurations (batched FK).

`sample_configurations` draws q uniformly within the joint limits; `tip_positions` evaluates
the batched forward kinematics in chunks; `plot_workspace` draws the cloud (coloured by
height z) with the chain at a reference configuration on top.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from kinchain._validation import FloatArray, KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot
from kinchain.plot import style
from kinchain.plot.chain3d import as_chain, draw_chain, scene_scale

__all__ = ["plot_workspace", "sample_configurations", "sampling_ranges", "tip_positions"]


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


def tip_positions(robot: Chain | DHRobot, Q: Any, *, chunk: int = 20000) -> FloatArray:
    """Tip (end-effector origin) positions (m, 3) of configurations `Q` (m, dof), batched FK."""
    chain = as_chain(robot)
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != chain.dof:
        raise KinchainError(f"expected `Q` with shape (m, {chain.dof}), got {Q.shape}")
    out = np.empty((Q.shape[0], 3))
    for s in range(0, Q.shape[0], chunk):
        out[s : s + chunk] = chain.fk(Q[s : s + chunk])[:, :3, 3]
    return out


def plot_workspace(
    robot: Chain | DHRobot,
    n: int = 20000,
    *,
    seed: int | None = 0,
    q: Any = None,
    prismatic_range: tuple[float, float] | None = None,
    title: str | None = None,
    view: tuple[float, float] | None = None,
    size: tuple[float, float] = (7.0, 6.4),
    dpi: float = 110.0,
) -> Any:
    """A figure of the cloud of `n` sampled tip positions, with the chain drawn at `q`.

    Returns the `matplotlib.figure.Figure`; its axes carries the points as
    ``kinchain_points`` (n, 3). The cloud is rasterised in vector output, so that an SVG or
    PDF of 100 000 points stays small.
    """
    chain = as_chain(robot)
    Q = sample_configurations(chain, n, seed=seed, prismatic_range=prismatic_range)
    P = tip_positions(chain, Q)
    fig, ax = style.new_figure("3d", size=size, dpi=dpi)
    m = P.shape[0]
    ms = float(np.clip(350.0 / np.sqrt(m), 0.8, 8.0))
    alpha = float(np.clip(80.0 / np.sqrt(m), 0.2, 0.8))
    cloud = ax.scatter(
        P[:, 0],
        P[:, 1],
        P[:, 2],
        c=P[:, 2],
        cmap=style.CLOUD_CMAP,
        s=ms,
        alpha=alpha,
        linewidths=0,
        depthshade=False,
        rasterized=True,
    )
    cloud.set_gid("kinchain-workspace-cloud")
    cloud.set_zorder(0)
    ax.computed_zorder = False  # the chain is drawn over the cloud, not buried in it
    L = max(scene_scale(chain, q), float(np.max(P.max(0) - P.min(0))) / 2)
    drawing = draw_chain(ax, chain, q, frames="none", scale=L, joint_labels=False)
    style.set_equal_3d(ax, np.concatenate([P, drawing.points]))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    style.set_view(ax, view)
    if title is None:
        title = f"{chain.name}: workspace, {m:,} tip positions (uniform q within limits)"
    fig.suptitle(title, fontsize=style.TITLE_SIZE, y=0.985)
    cb = fig.colorbar(cloud, ax=ax, shrink=0.55, pad=0.08)
    cb.set_label("tip z [m]", fontsize=style.FONT_SIZE)
    cb.solids.set_alpha(1.0)
    cb.ax.tick_params(labelsize=style.FONT_SIZE - 1)
    ax.kinchain_points = P
    ax.kinchain_drawing = drawing
    return fig
