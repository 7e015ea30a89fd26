"""`StillFinder` works on blocks of samples with array operations: it must give the same
intervals and the same doubles as the rules applied one sample at a time (a plain reference
below, the module docstring's rules as a loop), however the stream is cut into blocks."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kinchain.rosbag.postures import (
    PostureOptions,
    RunningStats,
    StillFinder,
    WindowIndex,
    find_still_intervals,
)


def _reference(samples, opts):
    """The rules one sample at a time: the velocity over the newest sample at least
    velocity_span older, runs of still samples without a gap, sums of the samples in
    [t0 + settle + max_offset, t1 - max_offset - velocity_span] in stream order."""
    out, counts = [], {"samples": 0, "out_of_order": 0, "non_finite": 0}
    recent, run, t_prev = deque(), None, -math.inf
    start_at, end_at = opts.settle + opts.max_offset, opts.max_offset + opts.velocity_span

    def close(run):
        t0, t1, still = run
        w0, w1 = t0 + start_at, t1 - end_at
        rs = RunningStats(len(still[0][1]))
        for t, q in still:
            if w0 <= t <= w1:
                rs.add(q)
        out.append((t0, t1, w0, w1, len(still), rs))

    for t, q in samples:
        counts["samples"] += 1
        if not (math.isfinite(t) and np.all(np.isfinite(q))):
            counts["non_finite"] += 1
            continue
        if t <= t_prev:
            counts["out_of_order"] += 1
            continue
        if t - t_prev > opts.max_gap:
            if run is not None:
                close(run)
                run = None
            recent.clear()
        t_prev = t
        recent.append((t, q))
        while len(recent) > 2 and recent[1][0] <= t - opts.velocity_span:
            recent.popleft()
        t_old, q_old = recent[0]
        if t - t_old < 0.5 * opts.velocity_span:
            continue
        if np.all(np.abs(q - q_old) < opts.still_velocity * (t - t_old)):
            if run is None:
                run = (t, t, [])
            run = (run[0], t, run[2] + [(t, q)])
        elif run is not None:
            close(run)
            run = None
    if run is not None:
        close(run)
    return out, counts


def _stream(seed):
    """Holds and moves with noise, jitter, gaps, repeated stamps and non-finite samples."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5))
    t, q, out = 0.0, np.zeros(n), []
    for _ in range(int(rng.integers(1, 6))):
        for _ in range(int(rng.integers(0, 300))):
            out.append((t + rng.normal(0, rng.choice([0.0, 1e-3, 5e-3])), q + rng.normal(0, 1e-5, n)))
            t += 0.7 if rng.random() < 0.005 else 0.01  # now and then a gap
        for _ in range(int(rng.integers(0, 150))):
            q = q + rng.choice([0.5, 0.005, 0.02]) / 100
            out.append((t, q.copy()))
            t += 0.01
    for _ in range(int(rng.integers(0, 4))):
        if out:
            i = int(rng.integers(len(out)))
            out.insert(i, (out[i][0] - 0.05 * rng.random(), out[i][1]))  # out of order
    for _ in range(int(rng.integers(0, 3))):
        if out:
            i = int(rng.integers(len(out)))
            bad = out[i][1].copy()
            bad[0] = np.nan
            out.insert(i, (out[i][0] + 1e-4, bad))
    return out


def _same(found, ref):
    assert len(found) == len(ref)
    for iv, (t0, t1, w0, w1, n_still, rs) in zip(found, ref, strict=True):
        assert (iv.t0, iv.t1, iv.w0, iv.w1, iv.n_still, iv.joints.n) == (t0, t1, w0, w1, n_still, rs.n)
        assert type(iv.t0) is float and type(iv.joints.n) is int
        if rs.n:  # to the bit
            for a, b in ((iv.joints.ref, rs.ref), (iv.joints.s1, rs.s1), (iv.joints.s2, rs.s2)):
                assert a.tobytes() == b.tobytes()


OPTS = st.builds(PostureOptions, velocity_span=st.sampled_from([0.01, 0.05, 0.3]),
                 max_gap=st.sampled_from([0.015, 0.5]), settle=st.sampled_from([0.0, 0.5, 0.9]),
                 max_offset=st.sampled_from([0.0, 0.1]), still_velocity=st.sampled_from([0.01, 0.5]))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), OPTS, st.lists(st.integers(1, 700), min_size=1, max_size=6))
def test_blocks_give_the_intervals_and_doubles_of_one_sample_at_a_time(seed, opts, sizes):
    samples = _stream(seed)
    ref, ref_counts = _reference(samples, opts)
    counts: dict[str, int] = {}
    finder = StillFinder(opts, counts)
    k, i = 0, 0
    while k < len(samples):  # blocks of the sizes drawn, in turn, and now and then an empty one
        size = sizes[i % len(sizes)] if i % 3 else 0
        block = samples[k:k + size]
        q = np.array([q for _, q in block]) if block else np.empty((0, 1))
        finder.feed(np.array([t for t, _ in block]), q)
        k, i = k + size, i + 1
    _same(finder.finish(), ref)
    assert counts == ref_counts
    _same(find_still_intervals(samples, opts), ref)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 300), st.integers(1, 8), st.floats(-1e6, 1e6), st.integers(0, 2**31),
       st.integers(1, 300))
def test_add_many_is_add_row_by_row_to_the_bit(n, dim, centre, seed, cut):
    x = centre + np.random.default_rng(seed).normal(size=(n, dim))
    one, many = RunningStats(dim), RunningStats(dim)
    for v in x:
        one.add(v)
    many.add_many(x[:cut])
    many.add_many(x[cut:])
    many.add_many(x[:0])
    assert many.n == one.n == n
    for a, b in ((many.ref, one.ref), (many.s1, one.s1), (many.s2, one.s2)):
        assert a.tobytes() == b.tobytes()


def test_find_many_is_find():
    samples = [(0.01 * i, np.array([0.0 if i < 300 or i > 500 else 0.005 * (i - 300)])) for i in range(900)]
    found = find_still_intervals(samples, PostureOptions())
    assert len(found) == 2
    idx = WindowIndex(found)
    t = np.concatenate([np.linspace(-1, 10, 2001), [iv.w0 for iv in found], [iv.w1 for iv in found]])
    assert idx.find_many(t).tolist() == [-1 if (k := idx.find(v)) is None else k for v in t.tolist()]
    assert WindowIndex([]).find_many(t).tolist() == [-1] * len(t)
