"""read_bag reads a bag once and keeps the measurement samples as arrays until the clock offset
is known, up to `MAX_KEPT_BYTES`; beyond (by the bag's index, or found while reading where the
index says less), it reads the bag a second time for them. The table and the report must be
the same, to the bit, however the bag is read."""

from __future__ import annotations

import numpy as np
import pytest
from bag_streams import Session, write_bag

pytest.importorskip("rosbags")

import kinchain.rosbag.reader as reader
from kinchain import KinchainError
from kinchain.rosbag import PostureOptions, read_bag

NAMES = ["shoulder", "elbow", "wrist"]


def _session(m=3, K=2, seed=11):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1, 1, (m, 3))
    P = rng.uniform(-0.5, 0.5, (m, K, 3)) + np.array([1.5, -0.7, 0.9])
    quats = rng.normal(size=(m, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    return Session(NAMES, q, P, hold=np.linspace(2.5, 3.5, m), noise=2e-4, offset=0.04, jitter=1e-3,
                   drop={(1, 1)}, quats=quats, seed=seed)


def _read(monkeypatch, mode, path, **kw):
    """The table and how many reads of the bag it took."""
    calls = []
    messages = reader._Bag.messages

    def counted(self, topics, *a, **k):
        calls.append(tuple(topics))
        return messages(self, topics, *a, **k)

    with monkeypatch.context() as mp:
        mp.setattr(reader._Bag, "messages", counted)
        if mode == "index says too many":
            mp.setattr(reader, "MAX_KEPT_BYTES", 0)
        elif mode == "found while reading":  # an index that says nothing: the limit is met on the way
            mp.setattr(reader, "MAX_KEPT_BYTES", 3000)
            mp.setattr(reader, "_BLOCK", 50)  # of 50 samples: the 2nd block of a topic is over it
            mp.setattr(reader._Bag, "message_count", lambda self, topic: 0)
        elif mode == "small blocks":
            mp.setattr(reader, "_BLOCK", 7)
        try:
            t = read_bag(path, **kw)
        except KinchainError as exc:
            return str(exc), len(calls)
    return (t.header, t.rows.shape, t.rows.tobytes(), repr(t.report), t.to_csv()), len(calls)


@pytest.mark.parametrize(("storage", "marker_type"), [("mcap", "point"), ("sqlite3", "pose"), ("ros1", "tf")])
def test_the_table_is_the_same_read_once_or_twice(tmp_path, monkeypatch, storage, marker_type):
    path = tmp_path / ("b.bag" if storage == "ros1" else "b")
    specs = write_bag(path, _session(), storage=storage, marker_type=marker_type)
    variants = [dict(points=specs, joint_names=NAMES),
                dict(points=specs[::-1], joint_names=NAMES, stamps="bag"),
                dict(points=specs, joint_names=NAMES, options=PostureOptions(time_offset=-0.03)),
                dict(points=specs, joint_names=["shoulder", "hip"])]  # an error
    if marker_type != "point":
        variants.append(dict(pose=specs[0], joint_names=NAMES))
    for kw in variants:
        once, n = _read(monkeypatch, "keep", path, **kw)
        assert n == 1
        for mode in ("index says too many", "found while reading", "small blocks"):
            again, n = _read(monkeypatch, mode, path, **kw)
            assert again == once, (mode, kw)
            assert n == (1 if isinstance(once, str) or mode == "small blocks" else 2)
    assert not isinstance(_read(monkeypatch, "keep", path, **variants[0])[0], str)
