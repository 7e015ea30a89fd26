"""The calibration figure (`kinchain calibrate --plot`): errors per row before and after, and
the singular values of the estimated parameters; any measurement type."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kinchain.calibration.result import CalibrationResult

__all__ = ["plot_evaluation", "plot_report"]

_DEG = 180.0 / math.pi


def plot_report(
    res: CalibrationResult,
    fit: Any,
    path: str,
    holdout: Any = None,
    sigma: tuple[float, float | None] | None = None,
) -> None:
    """The calibration figure, to a .png/.svg/.pdf file (house style of `kinchain.plot.style`,
    written atomically).

    Panels: the position (and rotation) error per pose before (nominal, registered: open
    circles) and after (filled), the fitting poses on the left and the held-out poses on the
    right of a gap, each set in its own colour, with the stated measurement noise (the RMS a
    perfect model would show, √3 σ) as a dashed line; and the singular values of the scaled
    calibration matrix of the estimated parameters at the calibrated model.
    """
    from kinchain.calibration.blocks import blocks_of
    from kinchain.calibration.problem import Problem, states_for
    from kinchain.plot import style

    target = style.check_output_path(path)
    fit_blocks = blocks_of(fit, *(sigma if sigma else (None, None)))
    rows = 3 if res.kinds == ["pose"] else 2
    fig, _ = style.new_figure("2d", size=(8.5, 3.2 * rows), dpi=110.0)
    fig.clear()
    axes = [style.apply(fig.add_subplot(rows, 1, k + 1)) for k in range(rows)]
    sets = [("fitting rows", fit_blocks)] + (
        [("held-out rows", blocks_of(holdout, *(sigma if sigma else (None, None))))] if holdout is not None else []
    )
    x0 = 0
    ticks = []
    for (label, blocks), color in zip(sets, style.SERIES_COLORS, strict=False):
        states = states_for(res, blocks)
        pr = Problem(res.nominal, blocks)
        sb = pr.evaluate(res.registered or res.nominal, states, jacobian=False)
        sa = pr.evaluate(res.model, states, jacobian=False)
        pb = np.concatenate([ev.pos for ev in sb.evals])
        pa = np.concatenate([ev.pos for ev in sa.evals])
        n = len(pa)
        x = x0 + np.arange(n)
        ticks.append((x0 + (n - 1) / 2, f"{label} ({n})"))
        panels = [(axes[0], pb * 1e3, pa * 1e3)]
        if rows == 3:
            rb = np.concatenate([ev.rot for ev in sb.evals if ev.rot is not None])
            ra = np.concatenate([ev.rot for ev in sa.evals if ev.rot is not None])
            panels.append((axes[1], rb * _DEG, ra * _DEG))
        for ax, before, after in panels:
            ax.semilogy(x, before, "o", ms=4, mfc="none", mec=color, mew=0.8, label=f"{label}, before")
            ax.semilogy(x, after, "o", ms=3.5, color=color, label=f"{label}, after")
        x0 += n + max(3, n // 10)  # a gap between the sets
    if sigma is not None:
        sp, sr = sigma
        axes[0].axhline(math.sqrt(3) * sp * 1e3, color="grey", ls="--", lw=0.9, label="stated noise (√3 σ)")
        if rows == 3 and sr is not None:
            axes[1].axhline(math.sqrt(3) * sr * _DEG, color="grey", ls="--", lw=0.9, label="stated noise (√3 σ)")
    for k, ax in enumerate(axes[:-1]):
        ax.set_ylabel("position error [mm]" if k == 0 else "rotation error [deg]")
        ax.set_xticks([t for t, _ in ticks], [lab for _, lab in ticks])
        # plain numbers on the log axis (not 6×10^0), and the legend above the points
        ax.yaxis.set_major_formatter(_plain_formatter())
        ax.yaxis.set_minor_formatter(_plain_formatter(minor=True))
        ax.legend(fontsize=style.FONT_SIZE - 3, ncol=3, loc="lower left", bbox_to_anchor=(0.0, 1.0), frameon=False)
    # Singular values of the estimated subset, at the calibrated model (what the fit used).
    est = [p["name"] for p in res.parameters if p["status"] == "estimated"]
    pr = Problem(res.nominal, fit_blocks)
    cols = [pr.names.index(n) for n in est if n in pr.names]
    ax = axes[-1]
    if cols:
        st = pr.evaluate(res.model, states_for(res, fit_blocks))
        assert st.A is not None
        A = (st.A * st.w[:, None])[:, cols]
        A = A / np.where(np.linalg.norm(A, axis=0) > 0, np.linalg.norm(A, axis=0), 1.0)
        s = np.linalg.svd(A, compute_uv=False)
        ax.semilogy(np.arange(1, len(s) + 1), np.maximum(s, 1e-17), "o-", ms=3, color=style.LINK_COLOR)
        ax.set_title(
            f"{len(cols)} estimated parameters at the calibrated model: condition number {s[0] / s[-1]:.3g}",
            fontsize=style.FONT_SIZE,
        )
    ax.set_xlabel("index")
    ax.set_ylabel("singular value (scaled Φ̄)")
    ax.yaxis.set_major_formatter(_plain_formatter())
    ax.yaxis.set_minor_formatter(_plain_formatter(minor=True))
    model_txt = f"level {res.level}" + (", with a prior" if res.prior else "")
    fig.suptitle(f"kinchain calibration of {res.nominal.name} ({model_txt})", fontsize=style.TITLE_SIZE)
    fig.tight_layout()
    style.save_figure(fig, target)


def plot_evaluation(ev: Any, path: str) -> None:
    """The figure of `kinchain evaluate --plot`: the position error per row (and the model
    error the covariance predicts, where given), to a .png/.svg/.pdf file."""
    from kinchain.plot import style

    target = style.check_output_path(path)
    fig, ax = style.new_figure("2d", size=(8.0, 3.6), dpi=110.0)
    ax = style.apply(ax)
    # rows by their line in the file, as `evaluate --rows`, the JSON and calibrate's outliers
    x = np.asarray(ev.lines, dtype=int)
    norms = np.linalg.norm(ev.position_error, axis=1) * 1e3
    ax.plot(x, norms, "o", ms=3, color=style.SERIES_COLORS[0], label="measured error")
    if ev.predicted is not None:
        ax.plot(x, ev.predicted * 1e3, "_", ms=8, color=style.SERIES_COLORS[1], label="predicted model error (RMS)")
    ax.axhline(ev.position["rms"] * 1e3, color="grey", ls="--", lw=0.8, label=f"RMS {ev.position['rms'] * 1e3:.3g} mm")
    ax.set_xlabel("line in the file")
    ax.set_ylabel("position error [mm]")
    ax.legend(fontsize=style.FONT_SIZE - 2)
    ax.set_title(f"kinchain evaluate: {ev.source}", fontsize=style.TITLE_SIZE)
    fig.tight_layout()
    style.save_figure(fig, target)


def _plain_formatter(minor: bool = False) -> Any:
    """Tick labels of a log axis as plain numbers (0.5, 2, 6), minor ticks only at 2 and 5."""
    from matplotlib.ticker import FuncFormatter

    def fmt(v: float, _pos: Any) -> str:
        if v <= 0:
            return ""
        lead = v / 10 ** math.floor(math.log10(v) + 1e-9)
        if minor and round(lead) not in (2, 5):
            return ""
        return f"{v:.3g}"

    return FuncFormatter(fmt)
