"""Reading ROS bags (rosbag2 SQLite3/MCAP, ROS 1) with the `rosbags` library, streamed.

`rosbags` (pure Python, no ROS installation; ``pip install 'kinchain[ros]'``) is imported
when a bag is opened, never at ``import kinchain``. A bag is untrusted input: every error of
the library (a truncated or corrupted file, a message that does not deserialize as its
declared type) becomes one `KinchainError` naming the bag and topic, and what is decompressed
is bounded (`MAX_DECOMPRESSED_BYTES` per chunk or message in memory; a rosbag2 file compressed
whole, which rosbags decompresses to a temporary file, `MAX_DECOMPRESSED_FILE_BYTES` and half
the free space of the temporary folder), so that a compression bomb is refused instead of
filling the memory or the disk.
"""

from __future__ import annotations

import array
import contextlib
import dataclasses
import math
import os
import tempfile
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.lie import coords, so3
from kinchain.rosbag.postures import (
    PostureOptions,
    RunningStats,
    StillFinder,
    WindowIndex,
    estimate_offset,
    marker_options,
)
from kinchain.rosbag.table import BagTable, DroppedPosture, Posture, PostureReport

__all__ = [
    "MAX_DECOMPRESSED_BYTES",
    "MAX_DECOMPRESSED_FILE_BYTES",
    "MAX_KEPT_BYTES",
    "MAX_MESSAGE_BYTES",
    "TopicSpec",
    "bag_kind",
    "is_bag",
    "read_bag",
    "robot_description",
]

#: Most bytes of measurement samples kept while the bag is read, until the clock offset is
#: known (time, position and orientation: 32 or 64 bytes a sample, a million or two); a bag
#: with more is read a second time for them, so that the memory stays bounded whatever the bag
#: (a small, highly compressed bag of many messages cannot ask for more).
MAX_KEPT_BYTES = 64 << 20
#: Largest raw message read (bytes): joint states and markers are tiny, a URDF a few MB.
MAX_MESSAGE_BYTES = 64 << 20
#: Largest output of one decompression (a ROS 1 chunk, an MCAP chunk, a rosbag2 message or a
#: rosbag2 file compressed whole): recorders write chunks of about 1 MB.
MAX_DECOMPRESSED_BYTES = 1 << 30
#: Largest rosbag2 storage file decompressed to disk (``compression_mode: file``), and never
#: more than half the free space of the temporary folder.
MAX_DECOMPRESSED_FILE_BYTES = 1 << 36

_MAGIC = {
    b"#ROSBAG V2.0\n": "ros1",
    b"\x89MCAP0\r\n": "mcap",
    b"SQLite format 3\x00": "sqlite3",
}
_SUFFIX = {"ros1": ".bag", "mcap": ".mcap", "sqlite3": ".db3"}

POINT_TYPES = ("geometry_msgs/PointStamped",)
POSE_TYPES = ("geometry_msgs/PoseStamped", "geometry_msgs/TransformStamped", "tf2_msgs/TFMessage")
JOINT_TYPE = "sensor_msgs/JointState"
STRING_TYPE = "std_msgs/String"


def bag_kind(path: str | os.PathLike[str]) -> str | None:
    """``"rosbag2"`` (a folder with ``metadata.yaml``), ``"mcap"``, ``"sqlite3"`` or ``"ros1"``
    (a file, told by its first bytes, whatever its name), or None for anything else."""
    p = Path(path)
    try:
        if p.is_dir():
            return "rosbag2" if (p / "metadata.yaml").is_file() else None
        with open(p, "rb") as fh:
            head = fh.read(16)
    except OSError:
        return None
    for magic, kind in _MAGIC.items():
        if head.startswith(magic):
            return kind
    return None


def is_bag(path: str | os.PathLike[str]) -> bool:
    """True when `path` is a ROS bag `read_bag` can open (`bag_kind`)."""
    return bag_kind(path) is not None


@dataclass(frozen=True)
class TopicSpec:
    """A measurement topic, with the child frame to take from transform messages.

    Written ``TOPIC`` or ``TOPIC:FRAME`` (ROS names have no colon), e.g. ``/mocap/marker1``,
    ``/tf:marker1``."""

    topic: str
    frame: str | None = None

    @classmethod
    def parse(cls, text: str | TopicSpec) -> TopicSpec:
        if isinstance(text, TopicSpec):
            return text
        if not isinstance(text, str) or not text.strip():
            raise KinchainError(f"expected a topic TOPIC or TOPIC:FRAME, got {text!r}")
        topic, sep, frame = text.strip().partition(":")
        if not topic or (sep and not frame):
            raise KinchainError(f"expected a topic TOPIC or TOPIC:FRAME, got {text!r}")
        return cls(topic, frame or None)

    def __str__(self) -> str:
        return self.topic if self.frame is None else f"{self.topic}:{self.frame}"


def _short_type(msgtype: str) -> str:
    """``geometry_msgs/msg/PointStamped`` (rosbag2, rosbags' names) -> ``geometry_msgs/PointStamped``."""
    parts = msgtype.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 and parts[1] == "msg" else msgtype


# --- bounded decompression -------------------------------------------------------------------

def _bounded(make: Callable[[], Any], data: bytes, limit: int, what: str) -> bytes:
    """Decompress every frame/stream of `data`, at most `limit` bytes of output."""
    out = bytearray()
    while True:
        dec = make()
        out += dec.decompress(data, max_length=limit + 1 - len(out))
        if len(out) > limit:
            raise _BombError(f"{what} decompresses to more than {limit} bytes")
        if not dec.eof:
            raise _BombError(f"{what} data is truncated")
        data = dec.unused_data
        if not data:
            return bytes(out)


class _BombError(Exception):
    pass


class _BoundedZstd:
    """Stands in for the ``zstd`` module in rosbags' rosbag2 reader: `decompress` and `open`
    with a bound on the output."""

    def __init__(self, zstd: Any, limit: int) -> None:
        self._zstd = zstd
        self._limit = limit

    def decompress(self, data: bytes) -> bytes:
        return _bounded(self._zstd.ZstdDecompressor, data, self._limit, "zstd")

    def open(self, fileobj: Any, mode: str = "rb", **kw: Any) -> Any:
        import shutil

        inner = self._zstd.open(fileobj, mode, **kw)
        limit = min(MAX_DECOMPRESSED_FILE_BYTES, shutil.disk_usage(tempfile.gettempdir()).free // 2)

        class _Reader:
            def __init__(self) -> None:
                self.n = 0

            def read(self, size: int = -1) -> bytes:
                block = inner.read(size if size and size > 0 else 1 << 20)
                self.n += len(block)
                if self.n > limit:
                    raise _BombError(f"the compressed bag file decompresses to more than {limit} bytes")
                return bytes(block)

            def __enter__(self) -> Any:
                return self

            def __exit__(self, *exc: Any) -> None:
                inner.close()

        return _Reader()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._zstd, name)


@contextlib.contextmanager
def _bounded_decompression(limit: int) -> Iterator[None]:
    """Replace the decompressors that rosbags calls with bounded ones while reading.

    rosbags decompresses whole chunks (ROS 1: bz2/lz4, MCAP: lz4/zstd) and zstd messages/files
    (rosbag2) without a bound; the replacements stop at `limit` bytes. They are module-level
    tables of the library, swapped for the duration of the read (not thread-safe across
    concurrent reads with different limits)."""
    import bz2

    import lz4.frame  # a dependency of rosbags
    from rosbags.rosbag1 import reader as r1
    from rosbags.rosbag2 import reader as r2
    from rosbags.rosbag2 import storage_mcap as mc

    zstd = r2.zstd
    saved: list[tuple[Any, Any, Any]] = []

    def swap(table: dict[str, Any], key: str, func: Any) -> None:
        if key in table:
            saved.append((table, key, table[key]))
            table[key] = func

    r1_tab = getattr(r1, "decompressors", {})
    swap(r1_tab, "bz2", lambda x: _bounded(bz2.BZ2Decompressor, x, limit, "bz2 chunk"))
    swap(r1_tab, "lz4", lambda x: _bounded(lz4.frame.LZ4FrameDecompressor, x, limit, "lz4 chunk"))
    mc_tab = getattr(mc, "DECOMPRESSORS", {})
    swap(mc_tab, "lz4", lambda x, _: _bounded(lz4.frame.LZ4FrameDecompressor, x, limit, "lz4 chunk"))
    swap(mc_tab, "zstd", lambda x, _: _bounded(zstd.ZstdDecompressor, x, limit, "zstd chunk"))
    r2.zstd = _BoundedZstd(zstd, limit)  # type: ignore[assignment]
    try:
        yield
    finally:
        r2.zstd = zstd
        for table, key, func in reversed(saved):
            table[key] = func


# --- opening -----------------------------------------------------------------------------------

class _Bag:
    """An open bag: the reader, its kind and where errors name it."""

    def __init__(self, reader: Any, name: str, kind: str) -> None:
        self.reader = reader
        self.name = name
        self.kind = kind
        self.start_ns = int(reader.start_time) if reader.message_count else 0

    def message_count(self, topic: str) -> int:
        """The number of messages of `topic` the bag's index gives (0 where it gives none)."""
        try:
            return max(0, int(self.reader.topics[topic].msgcount or 0))
        except Exception:  # untrusted file: an index that does not say
            return 0

    def topic_type(self, topic: str, accepted: Sequence[str], role: str) -> str:
        """The (short) message type of `topic`, refused unless one of `accepted`."""
        topics = self.reader.topics
        if topic not in topics:
            have = ", ".join(sorted(topics)) or "none"
            raise KinchainError(f"{self.name}: no topic {topic} ({role}); the bag's topics: {have}")
        typ = topics[topic].msgtype
        short = _short_type(typ) if typ else "several types"
        if short not in accepted:
            raise KinchainError(
                f"{self.name}: topic {topic} ({role}) has messages of type {short}; expected {' or '.join(accepted)}"
            )
        return short

    def messages(self, topics: Sequence[str], failed: dict[str, KinchainError] | None = None,
                 defer: Collection[str] = (), skip: Collection[str] = ()) -> Iterator[tuple[int, int, Any]]:
        """(index into `topics`, bag time ns, message) of every message of `topics`,
        deserialized, in bag order: one pass over the bag for all of them.

        Each library error is one `KinchainError` naming the bag and topic, raised; for a
        topic of `defer` it is put in `failed` under the topic instead (the first one), and
        that topic is read no further, nor one the caller has put in `failed` (so that the
        caller can say what went wrong in the order of its own steps, not of the bag), nor one
        the caller has put in `skip` (a collection it may add to while reading)."""
        failed = failed if failed is not None else {}
        index = {t: i for i, t in enumerate(topics)}
        conns = [c for c in self.reader.connections if c.topic in index]
        it = self.reader.messages(connections=conns)
        counts = [0] * len(topics)
        deserialize = self.reader.deserialize
        while True:
            try:
                item = next(it, None)
            except Exception as exc:  # untrusted file: anything the library raises
                if len(topics) == 1:
                    where = f"topic {topics[0]}: cannot read message {counts[0] + 1}"
                else:
                    where = f"topics {', '.join(topics)}: cannot read message {sum(counts) + 1} of them"
                raise KinchainError(f"{self.name}: {where}: {_describe(exc)}") from None
            if item is None:
                return
            conn, t_ns, raw = item
            topic = conn.topic
            if topic in failed or topic in skip:
                continue
            i = index[topic]
            counts[i] += 1
            try:
                if len(raw) > MAX_MESSAGE_BYTES:
                    raise KinchainError(
                        f"{self.name}: topic {topic}: message {counts[i]} has {len(raw)} bytes "
                        f"(more than {MAX_MESSAGE_BYTES})"
                    )
                try:
                    msg = deserialize(raw, conn.msgtype)
                except Exception as exc:  # untrusted file: anything the library raises
                    raise KinchainError(
                        f"{self.name}: topic {topic}: cannot read message {counts[i]}: {_describe(exc)}"
                    ) from None
            except KinchainError as exc:
                if topic not in defer:
                    raise
                failed[topic] = exc
                continue
            yield i, int(t_ns), msg


def _describe(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    if isinstance(exc, MemoryError):
        text = "a record larger than the memory"
    return f"{text} ({type(exc).__name__})" if type(exc).__name__ not in text else text


@contextlib.contextmanager
def _open(path: str | os.PathLike[str]) -> Iterator[_Bag]:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise KinchainError("reading ROS bags needs rosbags: pip install 'kinchain[ros]'") from None
    name = os.fspath(path)
    kind = bag_kind(path)
    if kind is None:
        if not os.path.exists(name):
            raise KinchainError(f"{name}: no such file or folder")
        raise KinchainError(
            f"{name}: not a ROS bag (expected a rosbag2 folder with metadata.yaml, or an .mcap, .db3 or "
            "ROS 1 .bag file)"
        )
    with contextlib.ExitStack() as stack:
        p = Path(name)
        if kind != "rosbag2" and p.suffix != _SUFFIX[kind]:
            # rosbags tells the storage by the name: give it a link with the right one
            tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="kinchain-bag-"))
            link = Path(tmp) / ("bag" + _SUFFIX[kind])
            link.symlink_to(p.resolve())
            p = link
        stack.enter_context(_bounded_decompression(MAX_DECOMPRESSED_BYTES))
        try:
            # rosbag2 files written without their message definitions are read with the
            # standard message types (those kinchain reads are the same in every distribution)
            reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader.open()
        except Exception as exc:  # untrusted file: anything the library raises
            raise KinchainError(f"{name}: cannot read the bag: {_describe(exc)}") from None
        stack.callback(_close_quietly, reader)
        yield _Bag(reader, name, kind)


def _close_quietly(reader: Any) -> None:
    with contextlib.suppress(Exception):
        reader.close()


def robot_description(path: str | os.PathLike[str], topic: str = "/robot_description") -> str:
    """The robot description text in a bag: the first ``std_msgs/String`` message on `topic`
    (robot_state_publisher's latched topic)."""
    with _open(path) as bag:
        bag.topic_type(topic, (STRING_TYPE,), "the robot description")
        for _i, _t, msg in bag.messages([topic]):
            text = getattr(msg, "data", None)
            if not isinstance(text, str) or not text.strip():
                raise KinchainError(f"{bag.name}: topic {topic}: the robot description is empty")
            return text
        raise KinchainError(f"{bag.name}: topic {topic} has no message")


# --- reading a table ---------------------------------------------------------------------------

def _stamp_ns(msg: Any) -> int | None:
    """The header stamp (ns), or None where the message has none or it is zero."""
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return ns or None


# plain floats per message; the arrays are made per block of samples
def _vec(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _quat(o: Any) -> tuple[float, float, float, float]:
    return (float(o.w), float(o.x), float(o.y), float(o.z))


def _samples(msg: Any, typ: str, frame: str | None,
             counts: dict[str, int]) -> list[tuple[int | None, tuple[float, ...], tuple[float, ...] | None]]:
    """(stamp ns or None, position, quaternion wxyz or None) of the measurement(s) in `msg`."""
    if typ == "geometry_msgs/PointStamped":
        return [(_stamp_ns(msg), _vec(msg.point), None)]
    if typ == "geometry_msgs/PoseStamped":
        return [(_stamp_ns(msg), _vec(msg.pose.position), _quat(msg.pose.orientation))]
    transforms = [msg] if typ == "geometry_msgs/TransformStamped" else list(msg.transforms)
    out: list[tuple[int | None, tuple[float, ...], tuple[float, ...] | None]] = []
    for tf in transforms:
        if frame is not None and tf.child_frame_id.strip("/") != frame.strip("/"):
            counts["frame_not_named"] = counts.get("frame_not_named", 0) + 1
            continue
        out.append((_stamp_ns(tf), _vec(tf.transform.translation), _quat(tf.transform.rotation)))
    return out


class _PoseStats:
    """Running statistics of poses: the position as `RunningStats`, the orientation by the
    eigenvector of Σ q qᵀ (the mean rotation of Markley, Cheng, Crassidis & Oshman, "Averaging
    quaternions", J. Guidance, Control, and Dynamics 30(4), 2007; sign-free), and its spread
    from the rotation vectors relative to the first sample."""

    def __init__(self) -> None:
        self.pos = RunningStats(3)
        self.rot = RunningStats(3)
        self.M = np.zeros((4, 4))
        self.R0: np.ndarray | None = None

    def add_many(self, p: np.ndarray, q: np.ndarray | None) -> None:
        """Samples in order: positions `p` (m, 3), quaternions `q` (m, 4) or None (points)."""
        self.pos.add_many(p)
        for qk in () if q is None else q:  # the orientation one sample after the other
            qk = qk / np.linalg.norm(qk)
            self.M += np.outer(qk, qk)
            R = coords.matrix_from_quat(qk)
            if self.R0 is None:
                self.R0 = R
            self.rot.add(so3.log(self.R0.T @ R))

    @property
    def n(self) -> int:
        return self.pos.n

    def quat_mean(self) -> np.ndarray:
        _w, v = np.linalg.eigh(self.M)
        q = v[:, -1]
        return q if q[0] >= 0 else -q


#: Samples of a stream collected before they are handed over as arrays.
_BLOCK = 4096


class _JointStream:
    """The joint states of a bag as samples (t, q) of the joints `want` (None: those of the
    first complete joint state), handed to `sink` in blocks of arrays."""

    def __init__(self, bag: _Bag, topic: str, want: list[str] | None, stamps: str, skipped: dict[str, int],
                 sink: Callable[[np.ndarray, np.ndarray], None]) -> None:
        self.bag, self.topic, self.want, self.stamps, self.skipped, self.sink = bag, topic, want, stamps, skipped, sink
        self.names: list[str] | None = None  # the joints of the samples, once there is one
        self.n_msgs = 0
        # flat arrays of doubles, not lists of tuples: no object per sample for the garbage
        # collector to go through again and again while the block fills
        self._t = array.array("d")
        self._q = array.array("d")

    def add(self, t_ns: int, msg: Any) -> None:
        self.n_msgs += 1
        try:
            names = [str(n) for n in msg.name]
            pos = np.asarray(msg.position, dtype=float).reshape(-1)
        except (AttributeError, TypeError, ValueError):
            raise KinchainError(
                f"{self.bag.name}: topic {self.topic}: message {self.n_msgs} is not a sensor_msgs/JointState"
            ) from None
        want = self.want
        if want is None:
            if not names or len(set(names)) != len(names) or len(pos) != len(names):
                self.skipped["joints_incomplete"] = self.skipped.get("joints_incomplete", 0) + 1
                return
            want = self.want = names
        idx = {n: i for i, n in enumerate(names)}
        if len(pos) != len(names) or any(n not in idx for n in want):
            self.skipped["joints_incomplete"] = self.skipped.get("joints_incomplete", 0) + 1
            return
        if self.names is None:
            self.names = want
        vals = pos.tolist()
        ns = _stamp_ns(msg) if self.stamps == "header" else None
        self._t.append(((ns if ns is not None else t_ns) - self.bag.start_ns) * 1e-9)
        self._q.extend([vals[idx[n]] for n in want])
        if len(self._t) >= _BLOCK:
            self.flush()

    def flush(self) -> None:
        if self._t:
            assert self.names is not None
            self.sink(np.array(self._t), np.array(self._q).reshape(len(self._t), len(self.names)))
            self._t, self._q = array.array("d"), array.array("d")


class _MeasuredStream:
    """The finite measurements of one topic (`TopicSpec`) as samples: time on the bag's clock
    less its start (s), position, quaternion (for `sink`: None where the topic has none),
    handed to `sink` in blocks of arrays. A message that is not of the topic's type is kept as
    `error` (the topic is read no further)."""

    def __init__(self, bag: _Bag, spec: TopicSpec, typ: str, stamps: str, counts: dict[str, int],
                 sink: Callable[[np.ndarray, np.ndarray, np.ndarray | None], None]) -> None:
        self.bag, self.spec, self.typ, self.stamps, self.counts, self.sink = bag, spec, typ, stamps, counts, sink
        self.count = 0
        self.error: KinchainError | None = None
        self._t = array.array("d")  # flat arrays of doubles (`_JointStream`)
        self._p = array.array("d")
        self._q = array.array("d")

    def add(self, t_ns: int, msg: Any) -> None:
        if self.error is not None:
            return
        try:
            found = _samples(msg, self.typ, self.spec.frame, self.counts)
        except AttributeError:
            self.error = KinchainError(f"{self.bag.name}: topic {self.spec.topic}: a message is not a {self.typ}")
            return
        isfinite = math.isfinite
        for ns, p, qt in found:
            if not (isfinite(p[0]) and isfinite(p[1]) and isfinite(p[2]) and
                    (qt is None or (np.all(np.isfinite(qt)) and np.linalg.norm(qt) > 0.5))):
                self.counts["measurement_non_finite"] = self.counts.get("measurement_non_finite", 0) + 1
                continue
            use = ns if (ns is not None and self.stamps == "header") else t_ns
            self.count += 1
            self._t.append((use - self.bag.start_ns) * 1e-9)
            self._p.extend(p)
            if qt is not None:
                self._q.extend(qt)
        if len(self._t) >= _BLOCK:
            self.flush()

    def flush(self) -> None:
        if self._t:
            m = len(self._t)
            self.sink(np.array(self._t), np.array(self._p).reshape(m, 3),
                      np.array(self._q).reshape(m, 4) if self._q else None)
            self._t, self._p, self._q = array.array("d"), array.array("d"), array.array("d")


def _readers(streams: list[_MeasuredStream], topics: Sequence[str],
             only: _MeasuredStream | None = None) -> list[list[_MeasuredStream]]:
    """For each topic of `topics`, the streams that read its messages (of them only `only`,
    where given)."""
    return [[m for m in streams if m.spec.topic == topic and (only is None or m is only)] for topic in topics]


def _rms(std: np.ndarray) -> float:
    return float(np.sqrt(np.mean(std * std)))


def read_bag(
    path: str | os.PathLike[str],
    *,
    joints: str = "/joint_states",
    points: Sequence[str | TopicSpec] = (),
    pose: str | TopicSpec | None = None,
    joint_names: Sequence[str] | None = None,
    options: PostureOptions | None = None,
    stamps: str = "header",
) -> BagTable:
    """The static postures of a bag as a measurement table (kinchain's CSV layout).

    Parameters
    ----------
    path : str or path
        A rosbag2 folder (SQLite3 or MCAP storage), an ``.mcap`` or ``.db3`` file, or a ROS 1
        bag (told by content, `bag_kind`).
    joints : str
        The ``sensor_msgs/JointState`` topic.
    points : sequence of str or TopicSpec
        Measured points, one topic per marker (``TOPIC`` or ``TOPIC:FRAME`` for transform
        topics): ``geometry_msgs/PointStamped``, ``PoseStamped`` (its position),
        ``TransformStamped`` or ``tf2_msgs/TFMessage`` (the child frame FRAME). One gives
        columns ``x, y, z``; K > 1 give ``x1, y1, z1 … xK, yK, zK``.
    pose : str or TopicSpec, optional
        A measured pose instead (``PoseStamped``, ``TransformStamped``, ``TFMessage``):
        columns ``x, y, z, qw, qx, qy, qz``.
    joint_names : sequence of str, optional
        The robot's joints, in its order (the table's joint columns; other joints of the
        messages are ignored, and only these decide stillness). Default: the joints of the
        first joint state, in its order.
    options : PostureOptions, optional
        How postures are found (`kinchain.rosbag.postures`).
    stamps : {"header", "bag"}
        Time of a message: its header stamp (the bag time where the stamp is zero), or the
        time it was recorded.

    Returns
    -------
    BagTable
        ``header``, ``rows`` and the ``report`` (postures found, dropped and why).

    Raises
    ------
    KinchainError
        A missing topic, a topic of another type, an unreadable or hostile bag, no usable
        posture: one line naming the bag and topic.
    """
    opts = options if options is not None else PostureOptions()
    if not isinstance(opts, PostureOptions):
        raise KinchainError(f"`options` expects a PostureOptions, got {type(opts).__name__}")
    if stamps not in ("header", "bag"):
        raise KinchainError(f"`stamps` expects 'header' or 'bag', got {stamps!r}")
    if isinstance(points, (str, TopicSpec)):
        points = [points]  # one topic
    specs = [TopicSpec.parse(s) for s in points]
    if pose is not None:
        if specs:
            raise KinchainError("give measured points or one measured pose, not both")
        specs = [TopicSpec.parse(pose)]
    if not specs:
        raise KinchainError("no measurement topic: give one or more point topics or a pose topic")
    if len({str(s) for s in specs}) != len(specs):
        raise KinchainError(f"a measurement topic is given twice: {', '.join(map(str, specs))}")
    if joint_names is not None:
        if isinstance(joint_names, str):
            raise KinchainError(f"`joint_names` expects a sequence of names, got the string {joint_names!r}")
        joint_names = [str(j) for j in joint_names]
        if not joint_names or len(set(joint_names)) != len(joint_names):
            raise KinchainError(f"`joint_names` expects distinct names, got {joint_names}")
    with _open(path) as bag:
        bag.topic_type(joints, (JOINT_TYPE,), "the joint states")
        types = []
        for s in specs:
            accepted = POSE_TYPES if pose is not None else POINT_TYPES + POSE_TYPES
            typ = bag.topic_type(s.topic, accepted, "a measured pose" if pose is not None else "a measured point")
            if typ == "tf2_msgs/TFMessage" and s.frame is None:
                raise KinchainError(
                    f"{bag.name}: topic {s.topic} carries transforms of several frames; name the one measured: "
                    f"{s.topic}:FRAME"
                )
            types.append(typ)
        want = list(joint_names) if joint_names is not None else None
        # one read of the bag: the joint stream -> still intervals; the first measurement
        # stream -> where the point stands still (unless the clock offset is given); every
        # measurement stream kept as arrays, up to MAX_KEPT_BYTES (then only the first one is
        # read on, and the measurements are read again once the offset is known)
        skipped: dict[str, int] = {}
        jcounts: dict[str, int] = {}
        jfinder = StillFinder(opts, jcounts)
        jstream = _JointStream(bag, joints, want, stamps, skipped, jfinder.feed)
        mfinder = StillFinder(marker_options(opts)) if opts.time_offset is None else None
        # what the bag's index says there is to keep (the limit is checked as it comes too)
        expected = sum(bag.message_count(s.topic) * (32 if typ in POINT_TYPES else 64)
                       for s, typ in zip(specs, types, strict=True))
        kept: list[list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]] | None = None
        kept_bytes = 0
        if expected <= MAX_KEPT_BYTES:
            kept = [[] for _ in specs]
            topics = [joints, *dict.fromkeys(s.topic for s in specs)]
        else:
            topics = [joints, specs[0].topic] if mfinder is not None else [joints]
        skip: set[str] = set()

        def keep(k: int) -> Callable[[np.ndarray, np.ndarray, np.ndarray | None], None]:
            def add(t: np.ndarray, p: np.ndarray, qt: np.ndarray | None) -> None:
                nonlocal kept, kept_bytes
                if k == 0 and mfinder is not None:
                    mfinder.feed(t, p)
                if kept is None:
                    return
                kept_bytes += t.nbytes + p.nbytes + (0 if qt is None else qt.nbytes)
                if kept_bytes <= MAX_KEPT_BYTES:
                    kept[k].append((t, p, qt))
                    return
                # too many to keep: read on only what the offset needs
                kept = None
                need = {specs[0].topic} if mfinder is not None else set()
                skip.update(set(topics[1:]) - need)
                of_topic[1:] = _readers(streams, topics[1:], streams[0]) if need else [[] for _ in topics[1:]]
            return add

        counts: list[dict[str, int]] = [{} for _ in specs]
        streams = [_MeasuredStream(bag, s, typ, stamps, counts[k], keep(k))
                   for k, (s, typ) in enumerate(zip(specs, types, strict=True))]
        of_topic = [[], *_readers(streams, topics[1:], None if kept is not None else streams[0])]
        failed: dict[str, KinchainError] = {}
        for i, t_ns, msg in bag.messages(topics, failed, defer=topics[1:], skip=skip):
            if i == 0:
                jstream.add(t_ns, msg)
            else:
                for m in of_topic[i]:
                    m.add(t_ns, msg)
        jstream.flush()
        for m in streams:
            m.flush()
        intervals = jfinder.finish()
        for key in ("non_finite", "out_of_order"):
            if jcounts.get(key):
                skipped[key] = skipped.get(key, 0) + jcounts[key]
        if jstream.names is None:
            if jstream.n_msgs == 0:
                raise KinchainError(f"{bag.name}: topic {joints} has no message")
            if joint_names is not None:
                raise KinchainError(
                    f"{bag.name}: topic {joints}: no joint state names every joint of the robot "
                    f"({', '.join(joint_names)})"
                )
            raise KinchainError(f"{bag.name}: topic {joints}: no joint state with names and positions")
        names_used = jstream.names

        # the clock offset: where the first measured point stands still, against the joints
        offset, n_offset = opts.time_offset, None
        if mfinder is not None:
            err = streams[0].error or failed.get(specs[0].topic)
            if err is not None:
                raise err from None
            got = estimate_offset(intervals, mfinder.finish(), opts)
            offset, n_offset = (0.0, 0) if got is None else got
        assert offset is not None
        # each measurement stream -> sums per averaging window
        index = WindowIndex(intervals)
        stats = [[_PoseStats() for _ in intervals] for _ in specs]
        span = [math.inf, -math.inf]  # of the measurement times (s), for the message below

        def binned(k: int) -> Callable[[np.ndarray, np.ndarray, np.ndarray | None], None]:
            def add(t: np.ndarray, p: np.ndarray, qt: np.ndarray | None) -> None:
                t = t + offset
                span[0], span[1] = min(span[0], float(t.min())), max(span[1], float(t.max()))
                where = index.find_many(t)
                for j in np.unique(where[where >= 0]).tolist():
                    sel = where == j
                    stats[k][j].add_many(p[sel], qt[sel] if pose is not None and qt is not None else None)
            return add

        if kept is not None:
            for k, blocks in enumerate(kept):
                for block in blocks:
                    binned(k)(*block)
        else:  # a second read of the bag, of the measurement topics
            counts = [{} for _ in specs]
            streams = [_MeasuredStream(bag, s, typ, stamps, counts[k], binned(k))
                       for k, (s, typ) in enumerate(zip(specs, types, strict=True))]
            topics = list(dict.fromkeys(s.topic for s in specs))
            of_topic = _readers(streams, topics)
            failed = {}
            for i, t_ns, msg in bag.messages(topics, failed, defer=topics):
                for m in of_topic[i]:
                    m.add(t_ns, msg)
            for m in streams:
                m.flush()
        n_meas = []
        for k, m in enumerate(streams):
            for key, n in counts[k].items():  # in the order of the topics, as read one by one
                skipped[key] = skipped.get(key, 0) + n
            err = m.error or failed.get(m.spec.topic)
            if err is not None:
                raise err from None
            if m.count == 0:
                frame = f" for frame {m.spec.frame}" if m.spec.frame else ""
                raise KinchainError(f"{bag.name}: topic {m.spec.topic} has no measurement{frame}")
            n_meas.append(m.count)
    try:
        table = _assemble(bag.name, bag.kind, joints, specs, names_used, jstream.n_msgs, n_meas, intervals, stats,
                          pose is not None, opts, skipped)
        report = dataclasses.replace(table.report, time_offset=offset, offset_postures=n_offset)
        return dataclasses.replace(table, report=report)
    except KinchainError as exc:
        if "marker missing" not in str(exc) or not intervals:
            raise
        # measurement stamps on another clock than the joints'? say where both lie
        raise KinchainError(
            f"{exc}; still intervals from {intervals[0].t0:.3f} to {intervals[-1].t1:.3f} s, measurements "
            f"from {span[0]:.3f} to {span[1]:.3f} s (from the bag's start): --stamps bag or --time-offset "
            "if the clocks differ"
        ) from None


def _assemble(name: str, kind: str, joints: str, specs: list[TopicSpec], names: list[str], n_msgs: int,
              n_meas: list[int], intervals: list[Any], stats: list[list[_PoseStats]], is_pose: bool,
              opts: PostureOptions, skipped: dict[str, int]) -> BagTable:
    K = len(specs)
    kept: list[Posture] = []
    dropped: list[DroppedPosture] = []
    rows = []
    for j, iv in enumerate(intervals):
        if iv.duration <= 0:
            continue  # a single still sample within a move: not a posture
        if iv.duration < opts.min_duration or iv.joints.n < 2:
            why = (f"still {iv.duration:.3f} s < {opts.min_duration:g} s" if iv.duration < opts.min_duration
                   else "no joint sample left after the settle time")
            dropped.append(DroppedPosture(iv.t0, iv.t1, "too short", why))
            continue
        per = [stats[k][j] for k in range(K)]
        missing = [k for k in range(K) if per[k].n < 2]
        if len(missing) == K or (K == 1 and missing):
            which = ", ".join(str(specs[k]) for k in missing)
            dropped.append(DroppedPosture(iv.t0, iv.t1, "marker missing", f"fewer than 2 samples of {which}"))
            continue
        spread = [_rms(per[k].pos.std) if per[k].n >= 2 else math.nan for k in range(K)]
        moved = [k for k in range(K) if spread[k] > opts.max_std]
        if moved:
            detail = "; ".join(f"{specs[k]} spread {spread[k] * 1e3:.3f} mm > {opts.max_std * 1e3:g} mm" for k in moved)
            dropped.append(DroppedPosture(iv.t0, iv.t1, "moving", detail))
            continue
        row = list(iv.joints.mean)
        sig = []
        for k in range(K):
            st = per[k]
            if st.n < 2:
                row += [math.nan] * 3
                sig.append(math.nan)
                continue
            row += list(st.pos.mean)
            sig.append(max(spread[k], opts.sigma_floor))
        if is_pose:
            st = per[0]
            row += list(st.quat_mean())
            row += [sig[0], max(_rms(st.rot.std), opts.sigma_floor)]
        else:
            row += sig
        rows.append(row)
        kept.append(Posture(iv.t0, iv.t1, (iv.w0, iv.w1), iv.joints.n, tuple(p.n for p in per), tuple(spread)))
    if is_pose:
        header = [*names, "x", "y", "z", "qw", "qx", "qy", "qz", "sigma_pos", "sigma_rot"]
    elif K == 1:
        header = [*names, "x", "y", "z", "sigma_pos"]
    else:
        header = [*names, *(f"{c}{k}" for k in range(1, K + 1) for c in "xyz"),
                  *(f"sigma_pos{k}" for k in range(1, K + 1))]
    report = PostureReport(
        bag=name, storage=kind, joints_topic=joints, measurement_topics=tuple(str(s) for s in specs),
        joint_names=tuple(names), n_joint_messages=n_msgs, n_measurement_samples=tuple(n_meas),
        postures=tuple(kept), dropped=tuple(dropped), skipped=dict(skipped), options=opts,
    )
    if not rows:
        counts = ", ".join(f"{n} {r}" for r, n in report.dropped_counts().items()) or "no still interval"
        raise KinchainError(
            f"{name}: no usable posture on {joints} and {', '.join(map(str, specs))} ({counts}; "
            f"joints still below {opts.still_velocity:g} per s for {opts.min_duration:g} s)"
        )
    return BagTable(tuple(header), np.array(rows, dtype=float), report)
