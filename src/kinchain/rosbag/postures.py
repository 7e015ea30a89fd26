"""Static postures in time series: where the joints stood still, and the averages over it.

Pure numpy, no bag library: `kinchain.rosbag.read_bag` feeds it the samples it streams from a
bag, and the tests feed it synthetic streams directly.

The rules (docs/rosbag.md, "How postures are found"):

* the joint velocity of a sample is the difference quotient to the newest sample at least
  `PostureOptions.velocity_span` older (a span, not the previous sample: at 100 Hz with
  timestamp jitter the quotient of neighbouring samples amplifies encoder noise);
* a sample is still when every joint's |velocity| is below `still_velocity` (rad/s, or m/s
  for prismatic joints); a still interval is a maximal run of still samples with no gap in the
  joint stream longer than `max_gap`; it runs from its first still sample t0 to its last t1;
* an interval shorter than `min_duration` (t1 − t0) is dropped as too short;
* both streams are averaged over the window [t0 + settle + max_offset,
  t1 − max_offset − velocity_span]: the robot has settled, a move that starts slowly is not in
  it (the velocity sees it up to one span late), and a measurement whose clock is off by up to
  `max_offset` from the joints' still comes from the still robot (every measurement sample
  stamped in the window is used: the nearest one to each joint sample and its neighbours);
* the clock offset of the measurements, unless given, is estimated first from where the
  measured point stands still (`estimate_offset`);
* the σ of a row is the standard deviation of the measurement samples in the window (per
  position component, the root mean square of the three; `sigma_floor` at least); a posture
  whose measurement spread exceeds `max_std` is dropped as moving, one with fewer than two
  measurement samples in its window as marker missing (with several markers: that marker's
  field is left empty, and the posture dropped only when every marker is missing).

Memory: running sums per interval (`RunningStats`), plus the joint samples of the last
``max_offset + velocity_span`` seconds and one block of samples (`StillFinder` takes the stream
in blocks and works on each with array operations, to the same doubles as one sample at a
time); never the whole stream.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from kinchain._validation import KinchainError

__all__ = [
    "MARKER_VELOCITY_SPAN",
    "PostureOptions",
    "RunningStats",
    "StillFinder",
    "StillInterval",
    "WindowIndex",
    "estimate_offset",
    "find_still_intervals",
    "marker_options",
]

#: Time base of a measured point's velocity (s): long enough that 1 mm of marker noise stays
#: well below the still threshold (√2 σ / span = 6 mm/s).
MARKER_VELOCITY_SPAN = 0.25

#: Samples `find_still_intervals` hands to `StillFinder` at once.
_BLOCK = 4096


@dataclass(frozen=True)
class PostureOptions:
    """How still postures are found and averaged (the module docstring gives the rules).

    Parameters
    ----------
    still_velocity : float
        Every joint below this speed (rad/s; m/s for prismatic joints) counts as still.
    min_duration : float
        Shortest still interval kept (s, t1 − t0).
    settle : float
        Time after the start of a still interval before averaging starts (s).
    max_offset : float
        Largest clock offset between the joint and measurement streams tolerated (s); trims
        both ends of the averaging window.
    time_offset : float or None
        Offset added to the measurement stamps to bring them to the joint clock (s); None (the
        default): estimated from the bag (`estimate_offset`), 0 where it cannot be.
    max_std : float
        A measurement spread (RMS of the per-component standard deviations, m) above this marks
        the posture as moving.
    sigma_floor : float
        Smallest σ written (m; rad for orientations): a noise-free stream still gets a σ > 0.
    velocity_span : float
        Time base of the velocity's difference quotient (s).
    max_gap : float
        A longer gap in the joint stream ends a still interval (s).
    """

    still_velocity: float = 0.01
    min_duration: float = 1.0
    settle: float = 0.5
    max_offset: float = 0.1
    time_offset: float | None = None
    max_std: float = 0.005
    sigma_floor: float = 1e-6
    velocity_span: float = 0.05
    max_gap: float = 0.5

    def __post_init__(self) -> None:
        for name in ("still_velocity", "min_duration", "settle", "max_offset", "max_std", "sigma_floor",
                     "velocity_span", "max_gap", "time_offset"):
            v = getattr(self, name)
            if name == "time_offset" and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise KinchainError(f"PostureOptions.{name} expects a finite number, got {v!r}")
        for name in ("still_velocity", "max_std", "sigma_floor", "velocity_span", "max_gap"):
            if not getattr(self, name) > 0:
                raise KinchainError(f"PostureOptions.{name} expects a number > 0, got {getattr(self, name)!r}")
        for name in ("min_duration", "settle", "max_offset"):
            if getattr(self, name) < 0:
                raise KinchainError(f"PostureOptions.{name} expects a number >= 0, got {getattr(self, name)!r}")


class RunningStats:
    """Mean and standard deviation of a stream of vectors from running sums.

    The sums are of the samples less the first one (shifted data: the textbook one-pass
    formula loses every digit when the spread is small against the values, e.g. 0.1 mm noise
    on a marker 2 m away; Chan, Golub & LeVeque, "Algorithms for computing the sample
    variance", The American Statistician 37(3), 1983).
    """

    __slots__ = ("n", "ref", "s1", "s2")

    def __init__(self, dim: int) -> None:
        self.n = 0
        self.ref = np.zeros(dim)
        self.s1 = np.zeros(dim)
        self.s2 = np.zeros(dim)

    def add(self, x: np.ndarray) -> None:
        if self.n == 0:
            self.ref = np.array(x, dtype=float)
        d = x - self.ref
        self.s1 += d
        self.s2 += d * d
        self.n += 1

    def add_many(self, x: np.ndarray) -> None:
        """Add the rows of `x` (m, dim) in order: the same doubles as `add` row by row (the
        sums are accumulated one row after the other, ``np.add.accumulate``, not pairwise)."""
        x = np.asarray(x, dtype=float).reshape(-1, self.s1.shape[0])
        if not len(x):
            return
        if self.n == 0:
            self.ref = np.array(x[0], dtype=float)
        d = x - self.ref
        self.s1 = np.add.accumulate(np.vstack([self.s1, d]), axis=0)[-1]
        self.s2 = np.add.accumulate(np.vstack([self.s2, d * d]), axis=0)[-1]
        self.n += len(x)

    @property
    def mean(self) -> np.ndarray:
        return self.ref + self.s1 / self.n

    @property
    def std(self) -> np.ndarray:
        """Per-component sample standard deviation (ddof 1; 0 for one sample)."""
        if self.n < 2:
            return np.zeros_like(self.s1)
        var = (self.s2 - self.s1 * self.s1 / self.n) / (self.n - 1)
        return np.sqrt(np.maximum(var, 0.0))


@dataclass
class StillInterval:
    """One still interval of the joint stream (times on the joint clock, s).

    ``joints`` holds the running statistics of the joint samples in the averaging window
    ``[w0, w1]``; ``n_still`` counts the still samples of the whole interval."""

    t0: float
    t1: float
    w0: float
    w1: float
    joints: RunningStats
    n_still: int

    @property
    def duration(self) -> float:
        return self.t1 - self.t0


@dataclass
class _Open:
    """The still interval being read: its first and last still times, how many still samples,
    the sums of those in its averaging window, and those of the last `end_at` seconds, not yet
    known to be in it."""

    t0: float
    t_last: float
    n: int
    stats: RunningStats
    pending_t: np.ndarray
    pending_q: np.ndarray


class StillFinder:
    """`find_still_intervals` fed block by block: `feed` each block of the stream in order,
    then `finish` for the intervals.

    A block is worked on with array operations, to the same intervals and the same doubles as
    the rules applied one sample at a time (the module docstring): the velocity's time base of
    a sample is the newest one at least `velocity_span` older in its run without a gap (or the
    run's first, or the previous sample: a sorted search), its still test elementwise, the
    intervals are the runs of still samples, and their sums are accumulated row after row
    (`RunningStats.add_many`). What is kept between blocks: the samples of the last
    `velocity_span` seconds (the time bases to come) and the open interval's samples of the
    last ``max_offset + velocity_span`` seconds.

    Parameters
    ----------
    opts : PostureOptions
    counts : dict, optional
        Filled with ``samples``, ``out_of_order``, ``non_finite`` (`find_still_intervals`).
    """

    def __init__(self, opts: PostureOptions, counts: dict[str, int] | None = None) -> None:
        self.opts = opts
        self.counts = counts if counts is not None else {}
        for key in ("samples", "out_of_order", "non_finite"):
            self.counts.setdefault(key, 0)
        self._out: list[StillInterval] = []
        self._t_prev = -math.inf
        # the tail of the current run without a gap: the time bases of the samples to come
        self._tail_t = np.empty(0)
        self._tail_q: np.ndarray | None = None
        self._cur: _Open | None = None
        self._start_at = opts.settle + opts.max_offset  # window start after t0
        # window end before t1: the clock offset, and the velocity's time base (a move that
        # starts slowly is seen up to that much late)
        self._end_at = opts.max_offset + opts.velocity_span

    def feed(self, t: np.ndarray, q: np.ndarray) -> None:
        """The next samples of the stream: times `t` (m,) (s) and positions `q` (m, n), in
        stream order. A sample not later than the previous one is skipped (counted as
        ``out_of_order``), a non-finite one too (``non_finite``)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        self.counts["samples"] += len(t)
        if not len(t):
            return
        q = np.asarray(q, dtype=float).reshape(len(t), -1)
        ok = np.isfinite(t) & np.isfinite(q).all(axis=1)
        if not ok.all():
            self.counts["non_finite"] += int(len(t) - np.count_nonzero(ok))
            t, q = t[ok], q[ok]
        # a sample is in order when later than every earlier one (a skipped sample is never
        # later than the one before it, so the running maximum is the previous kept time)
        before = np.maximum.accumulate(np.concatenate(([self._t_prev], t)))[:-1]
        ok = t > before
        if not ok.all():
            self.counts["out_of_order"] += int(len(t) - np.count_nonzero(ok))
            t, q = t[ok], q[ok]
        if not len(t):
            return
        # a hole in the stream: nothing is known across it
        gap = t - np.concatenate(([self._t_prev], t[:-1])) > self.opts.max_gap
        self._t_prev = float(t[-1])
        cuts = [0, *np.flatnonzero(gap).tolist(), len(t)]
        for a, b in itertools.pairwise(cuts):
            if a == b:
                continue
            if gap[a]:
                self._close()
                self._tail_t, self._tail_q = np.empty(0), None
            self._run(t[a:b], q[a:b])

    def finish(self) -> list[StillInterval]:
        """Every still interval of the stream fed, in time order (short ones included)."""
        self._close()
        return self._out

    def _run(self, t: np.ndarray, q: np.ndarray) -> None:
        """Samples without a gap, continuing the tail kept."""
        opts = self.opts
        c0 = len(self._tail_t)
        if c0:
            assert self._tail_q is not None
            tc, qc = np.concatenate((self._tail_t, t)), np.vstack((self._tail_q, q))
        else:
            tc, qc = t, q
        # the newest sample at least velocity_span older, at most the previous one, at least
        # the run's first
        i = np.arange(c0, len(tc))
        base = np.maximum(0, np.minimum(i - 1, np.searchsorted(tc, t - opts.velocity_span, side="right") - 1))
        dt = t - tc[base]
        # not yet a time base for the velocity (start of the stream or after a gap)
        timed = ~(dt < 0.5 * opts.velocity_span)
        still = timed & np.all(np.abs(q - qc[base]) < (opts.still_velocity * dt)[:, None], axis=1)
        # the tail: from the newest sample at least velocity_span older than the last one
        keep = max(0, int(np.searchsorted(tc, tc[-1] - opts.velocity_span, side="right")) - 1)
        self._tail_t, self._tail_q = tc[keep:], qc[keep:]
        moving = np.flatnonzero(timed & ~still)
        stills = np.flatnonzero(still)
        if not len(stills):
            if len(moving):
                self._close()
            return
        # still samples with the same number of moving ones before them: one interval
        group = np.searchsorted(moving, stills)
        cuts = [0, *(np.flatnonzero(np.diff(group)) + 1).tolist(), len(stills)]
        for a, b in itertools.pairwise(cuts):
            if group[a] > 0:  # a moving sample since the last still one
                self._close()
            self._extend(t[stills[a:b]], q[stills[a:b]])
        if len(moving) and moving[-1] > stills[-1]:
            self._close()

    def _extend(self, t: np.ndarray, q: np.ndarray) -> None:
        """Still samples of the open interval (one opened when none is)."""
        cur = self._cur
        if cur is None:
            cur = self._cur = _Open(float(t[0]), float(t[0]), 0, RunningStats(q.shape[1]), t[:0], q[:0])
        cur.t_last = float(t[-1])
        cur.n += len(t)
        pt, pq = np.concatenate((cur.pending_t, t)), np.vstack((cur.pending_q, q))
        # a sample end_at older than the newest still one is inside [.., t1 - end_at]
        done = int(np.searchsorted(pt, cur.t_last - self._end_at, side="right"))
        if done:
            use = pt[:done] >= cur.t0 + self._start_at
            cur.stats.add_many(pq[:done][use])
        cur.pending_t, cur.pending_q = pt[done:], pq[done:]

    def _close(self) -> None:
        c = self._cur
        if c is None:
            return
        self._cur = None
        w0, w1 = c.t0 + self._start_at, c.t_last - self._end_at
        # the last end_at seconds: only those in the window
        use = (w0 <= c.pending_t) & (c.pending_t <= w1)
        c.stats.add_many(c.pending_q[use])
        self._out.append(StillInterval(c.t0, c.t_last, w0, w1, c.stats, c.n))


def find_still_intervals(
    samples: Iterable[tuple[float, np.ndarray]], opts: PostureOptions, counts: dict[str, int] | None = None
) -> list[StillInterval]:
    """Every still interval of a joint stream, in time order (short ones included: the caller
    drops them with their reason).

    Parameters
    ----------
    samples : iterable of (t, q)
        Joint samples: time (s) and positions (n,), in stream order. A sample not later than
        the previous one is skipped (counted in ``counts["out_of_order"]``); a non-finite one
        too (``counts["non_finite"]``).
    opts : PostureOptions
    counts : dict, optional
        Filled with ``samples``, ``out_of_order``, ``non_finite``.

    See Also
    --------
    StillFinder : the same, fed block by block (what this function does with the samples).
    """
    finder = StillFinder(opts, counts)
    it = iter(samples)
    while block := list(itertools.islice(it, _BLOCK)):
        t = np.array([float(s[0]) for s in block])
        finder.feed(t, np.array([np.asarray(s[1], dtype=float) for s in block]))
    return finder.finish()


class WindowIndex:
    """Which averaging window a measurement time falls in (windows sorted and disjoint)."""

    def __init__(self, intervals: Sequence[StillInterval]) -> None:
        self._w0 = [iv.w0 for iv in intervals]
        self._w1 = [iv.w1 for iv in intervals]

    def find(self, t: float) -> int | None:
        k = bisect.bisect_right(self._w0, t) - 1
        if k >= 0 and t <= self._w1[k]:
            return k
        return None

    def find_many(self, t: np.ndarray) -> np.ndarray:
        """`find` of each time of `t` (m,): the window's index, -1 for none."""
        t = np.asarray(t, dtype=float)
        if not self._w0:
            return np.full(t.shape, -1)
        k = np.searchsorted(np.asarray(self._w0), t, side="right") - 1
        inside = (k >= 0) & (t <= np.asarray(self._w1)[np.maximum(k, 0)])
        return np.where(inside, k, -1)


def marker_options(opts: PostureOptions) -> PostureOptions:
    """The options that find where a measured point stands still (m/s, the same threshold
    number as the joints', over `MARKER_VELOCITY_SPAN`)."""
    return PostureOptions(still_velocity=opts.still_velocity, min_duration=0.0, settle=0.0, max_offset=0.0,
                          velocity_span=MARKER_VELOCITY_SPAN, max_gap=opts.max_gap, time_offset=0.0)


def estimate_offset(joint: Sequence[StillInterval], marker: Sequence[StillInterval],
                    opts: PostureOptions) -> tuple[float, int] | None:
    """The clock offset of the measurement stream, to add to its stamps (s), and how many
    postures gave it; None where no posture is seen in both streams.

    Each still interval of the joints (at least `min_duration` long) is paired with the still
    interval of the measured point whose midpoint is nearest to its own, closer than half the
    way to the neighbouring postures' (so that the pairing is unambiguous: offsets up to half
    the time between postures); the offset is the median of the midpoint differences. Midpoints, because a
    still interval is seen late at both ends by about half the velocity's time base (a move's
    end and the next one's start alike); that half of each stream's time base is taken off.
    """
    mids = sorted((iv.t0 + iv.t1) / 2 for iv in marker if iv.duration >= 0.5 * opts.min_duration)
    lag = 0.5 * (MARKER_VELOCITY_SPAN - opts.velocity_span)
    diffs = []
    jmids = [(iv.t0 + iv.t1) / 2 for iv in joint if iv.duration >= max(opts.min_duration, 1e-9)]
    for i, mid in enumerate(jmids):
        bound = 0.5 * min(mid - jmids[i - 1] if i > 0 else math.inf,
                          jmids[i + 1] - mid if i + 1 < len(jmids) else math.inf)
        k = bisect.bisect_left(mids, mid)
        near = mids[max(k - 1, 0):k + 1]
        if not near:
            continue
        best = min(near, key=lambda m: abs(m - mid))
        if abs(best - mid) < bound:
            diffs.append(best - lag - mid)
    if not diffs:
        return None
    return -float(np.median(diffs)), len(diffs)
