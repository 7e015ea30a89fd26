"""The still-interval finder and its running statistics, on synthetic streams (no bag)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinchain import KinchainError
from kinchain.rosbag.postures import PostureOptions, RunningStats, WindowIndex, find_still_intervals


def _stream(holds, moves, rate=100.0, n=2, jitter=0.0, seed=0):
    """Hold posture k for holds[k] s, then a linear move of moves[k] s at 0.5 rad/s."""
    rng = np.random.default_rng(seed)
    t, q, out = 0.0, np.zeros(n), []
    truth = []
    for k, h in enumerate(holds):
        t_start = t
        for _ in range(round(h * rate)):
            out.append((t + rng.normal(0, jitter), q.copy()))
            t += 1 / rate
        truth.append((t_start, t - 1 / rate, q.copy()))
        if k < len(moves):
            for _ in range(round(moves[k] * rate)):
                q = q + 0.5 / rate
                out.append((t + rng.normal(0, jitter), q.copy()))
                t += 1 / rate
    return out, truth


def test_the_held_postures_are_found_with_their_times_and_values():
    samples, truth = _stream([3.0, 2.0, 0.6, 4.0], [1.0, 1.0, 1.0], jitter=5e-4)
    opts = PostureOptions()
    counts: dict[str, int] = {}
    found = find_still_intervals(samples, opts, counts)
    assert counts["samples"] == len(samples)
    long = [iv for iv in found if iv.duration >= opts.min_duration]
    assert len(long) == 3  # the 0.6 s hold is too short
    for iv, (t0, t1, q) in zip(long, [truth[0], truth[1], truth[3]], strict=True):
        # the first still sample is one velocity span in (the difference quotient looks back that
        # far into the move; at the stream's start half a span is enough), the last one is the last
        # held sample
        assert iv.t0 == pytest.approx(t0 + opts.velocity_span * (0.5 if t0 == 0 else 1), abs=0.012)
        assert iv.t1 == pytest.approx(t1, abs=0.02)
        assert iv.w0 == pytest.approx(iv.t0 + opts.settle + opts.max_offset)
        assert iv.w1 == pytest.approx(iv.t1 - opts.max_offset - opts.velocity_span)
        np.testing.assert_array_equal(iv.joints.mean, q)  # constant samples: the exact mean
        assert iv.joints.n == pytest.approx((iv.w1 - iv.w0) * 100, abs=2)
    short = [iv for iv in found if iv.duration < opts.min_duration]
    assert any(abs(iv.duration - 0.6) < 0.1 for iv in short)


def test_a_gap_in_the_joint_stream_ends_an_interval_and_bad_samples_are_counted():
    samples, _ = _stream([6.0], [], n=1)
    cut = [s for s in samples if not 2.0 < s[0] < 3.0]  # 1 s without joint states
    cut.insert(10, (cut[9][0], cut[9][1]))  # a repeated stamp
    cut.insert(20, (cut[19][0] + 0.001, np.array([np.nan])))
    counts: dict[str, int] = {}
    found = find_still_intervals(cut, PostureOptions(), counts)
    assert [iv.t1 for iv in found] == pytest.approx([2.0, 5.99], abs=0.015)
    assert found[1].t0 == pytest.approx(3.01 + 0.025, abs=0.012)  # a fresh time base after the gap
    assert counts["out_of_order"] == 1 and counts["non_finite"] == 1


def test_the_threshold_and_durations_are_the_options():
    samples, _ = _stream([3.0, 3.0], [2.0])  # moves at 0.5 rad/s
    assert len(find_still_intervals(samples, PostureOptions(still_velocity=1.0))) == 1  # never moving
    found = find_still_intervals(samples, PostureOptions(still_velocity=0.4, settle=1.0, max_offset=0.0))
    assert len(found) == 2 and found[1].w0 == pytest.approx(found[1].t0 + 1.0)


@pytest.mark.parametrize("bad", [{"still_velocity": 0}, {"settle": -1}, {"max_offset": float("nan")},
                                 {"min_duration": True}, {"max_std": "1"}])
def test_options_are_checked(bad):
    with pytest.raises(KinchainError, match=next(iter(bad))):
        PostureOptions(**bad)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 200), st.floats(-1e3, 1e3), st.floats(1e-6, 1e-1), st.integers(0, 2**31))
def test_running_stats_equal_numpy_also_far_from_zero(n, centre, spread, seed):
    x = centre + spread * np.random.default_rng(seed).normal(size=(n, 3))
    rs = RunningStats(3)
    for v in x:
        rs.add(v)
    np.testing.assert_allclose(rs.mean, x.mean(axis=0), rtol=0, atol=1e-12 * (1 + abs(centre)))
    np.testing.assert_allclose(rs.std, x.std(axis=0, ddof=1), rtol=1e-6, atol=1e-15 * (1 + abs(centre)))


def test_window_index():
    samples, _ = _stream([3.0, 3.0], [1.0])
    found = find_still_intervals(samples, PostureOptions())
    idx = WindowIndex(found)
    assert idx.find(found[0].w0) == 0 and idx.find(found[1].w1) == 1
    assert idx.find(found[0].w1 + 0.01) is None and idx.find(-1.0) is None
