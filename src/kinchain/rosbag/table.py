"""What `kinchain.rosbag.read_bag` returns: the measurement table and the posture report."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["BagTable", "DroppedPosture", "Posture", "PostureReport"]


@dataclass(frozen=True)
class Posture:
    """One static posture kept (times in s from the bag's first message, joint clock).

    ``t_start``/``t_end``: the still interval; ``window``: what was averaged;
    ``n_joint_samples``: joint samples averaged; ``n_samples``: measurement samples averaged per
    measurement topic (0: that marker missing, its fields empty); ``std``: their spread (m, RMS of
    the per-component standard deviations; nan where missing)."""

    t_start: float
    t_end: float
    window: tuple[float, float]
    n_joint_samples: int
    n_samples: tuple[int, ...]
    std: tuple[float, ...]

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass(frozen=True)
class DroppedPosture:
    """A still interval not made a row: ``reason`` is ``"too short"``, ``"marker missing"`` or
    ``"moving"``, ``detail`` says which topic and by how much."""

    t_start: float
    t_end: float
    reason: str
    detail: str

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass(frozen=True)
class PostureReport:
    """How the rows of a bag's table were found (plain data; the CLI prints it).

    ``skipped`` counts samples not used, by reason (``joints_incomplete``: a joint state that
    did not name every joint, ``non_finite``, ``out_of_order``, ``measurement_non_finite``,
    ``frame_not_named``: transforms of other child frames are not counted). ``time_offset``:
    what was added to the measurement stamps (s); ``offset_postures``: how many postures
    estimated it (None: given, not estimated; 0: it could not be, 0 used)."""

    bag: str
    storage: str
    joints_topic: str
    measurement_topics: tuple[str, ...]
    joint_names: tuple[str, ...]
    n_joint_messages: int
    n_measurement_samples: tuple[int, ...]
    postures: tuple[Posture, ...]
    dropped: tuple[DroppedPosture, ...]
    skipped: dict[str, int] = field(default_factory=dict)
    options: Any = None
    time_offset: float = 0.0
    offset_postures: int | None = None

    def dropped_counts(self) -> dict[str, int]:
        """Number of dropped intervals per reason."""
        out: dict[str, int] = {}
        for d in self.dropped:
            out[d.reason] = out.get(d.reason, 0) + 1
        return out


@dataclass(frozen=True)
class BagTable:
    """A measurement table in kinchain's CSV layout (docs/calibration.md).

    Parameters
    ----------
    header : tuple of str
        Column names: the joints, then ``x, y, z`` (one point), ``x, y, z, qw, qx, qy, qz`` (a
        pose) or ``x1, y1, z1, …, xK, yK, zK`` (K markers), then the σ columns (``sigma_pos``
        [, ``sigma_rot``] or ``sigma_pos1 … sigma_posK``).
    rows : ndarray (m, len(header))
        One row per posture; nan for a marker not seen in that posture (an empty CSV field).
    report : PostureReport
    """

    header: tuple[str, ...]
    rows: np.ndarray
    report: PostureReport

    def __post_init__(self) -> None:
        rows = np.array(self.rows, dtype=float)
        rows.setflags(write=False)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "header", tuple(self.header))
        if rows.ndim != 2 or rows.shape[1] != len(self.header):
            raise ValueError(f"BagTable: rows of shape {rows.shape} do not match {len(self.header)} columns")

    def without_sigma(self) -> BagTable:
        """The table less its σ columns (the calibration then takes the noise from its
        options or its own residual, as for a table written without them)."""
        keep = [i for i, h in enumerate(self.header) if not h.startswith("sigma_")]
        return BagTable(tuple(self.header[i] for i in keep), self.rows[:, keep], self.report)

    def to_csv(self) -> str:
        """The table as CSV text: floats written with `repr` (they read back to the same
        double), an empty field for nan."""
        lines = [",".join(self.header)]
        for row in self.rows:
            lines.append(",".join("" if math.isnan(v) else repr(float(v)) for v in row))
        return "\n".join(lines) + "\n"
