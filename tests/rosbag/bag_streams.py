"""Synthetic recording sessions and the bags they are written to (with rosbags' own writers).

A session: static postures (joint values and the measured points of each), turned into 100 Hz
streams: the robot holds each posture for a while, then moves to the next one on a smooth
(cosine) profile; joint states and markers get noise and timestamp jitter, the marker clock an
offset, a joint not in the robot (a gripper) moves on its own, and a marker may drop out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Session:
    """Postures and how they are streamed.

    q : (m, n) joint values; points : (m, K, 3) markers (m); hold : (m,) seconds held;
    move : seconds per move; rate : Hz; noise : marker noise σ (m, per component; a scalar or
    (m,) per posture); joint_noise : rad; jitter : σ of the stamp jitter (s); offset : marker
    clock minus robot clock (s); drop : {(posture, marker)} not seen during that posture."""

    joint_names: list[str]
    q: np.ndarray
    points: np.ndarray
    hold: np.ndarray
    move: float = 2.0
    rate: float = 100.0
    noise: float | np.ndarray = 1e-4
    joint_noise: float = 1e-6
    jitter: float = 1e-3
    offset: float = 0.03
    gripper: bool = True
    drop: set[tuple[int, int]] = field(default_factory=set)
    seed: int = 0
    quats: np.ndarray | None = None  # (m, 4) wxyz, for pose streams

    def streams(self) -> dict[str, object]:
        """Time axis and the sampled streams: t (robot clock, s), q (T, n), the still flag of
        each sample's posture index (-1 while moving), markers (T, K, 3), marker times."""
        rng = np.random.default_rng(self.seed)
        m = len(self.q)
        dt = 1.0 / self.rate
        ts, qs, idx, ps = [], [], [], []
        t = 0.0
        for i in range(m):
            n_hold = round(self.hold[i] * self.rate)
            for _ in range(n_hold):
                ts.append(t)
                qs.append(self.q[i])
                idx.append(i)
                ps.append(self.points[i])
                t += dt
            if i + 1 < m:
                n_move = round(self.move * self.rate)
                for k in range(1, n_move):
                    s = 0.5 - 0.5 * np.cos(np.pi * k / n_move)
                    ts.append(t)
                    qs.append((1 - s) * self.q[i] + s * self.q[i + 1])
                    idx.append(-1)
                    ps.append((1 - s) * self.points[i] + s * self.points[i + 1])  # not rigid: fine, it moves
                    t += dt
        T = np.array(ts)
        Q = np.array(qs) + rng.normal(0, self.joint_noise, (len(ts), self.q.shape[1]))
        I = np.array(idx)
        noise = np.broadcast_to(np.asarray(self.noise, dtype=float), (m,))
        sig = np.where(I >= 0, noise[np.maximum(I, 0)], noise.mean())
        P = np.array(ps) + rng.normal(0, 1, (len(ts), *self.points.shape[1:])) * sig[:, None, None]
        seen = np.ones(P.shape[:2], dtype=bool)
        for i, k in self.drop:
            seen[I == i, k] = False
        t_joint = T + rng.normal(0, self.jitter, len(T))
        t_marker = T + self.offset + rng.normal(0, self.jitter, len(T))
        grip = 0.02 + 0.02 * np.sin(T * 2.0)  # up to 0.04 m/s: never still for long
        return dict(t=T, t_joint=t_joint, q=Q, idx=I, P=P, seen=seen, t_marker=t_marker, grip=grip)


def _time(typestore, ns: int):
    Time = typestore.types["builtin_interfaces/msg/Time"]
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _header(typestore, ns: int, frame: str = "world"):
    Header = typestore.types["std_msgs/msg/Header"]
    if "seq" in Header.__dataclass_fields__:  # ROS 1
        return Header(seq=0, stamp=_time(typestore, ns), frame_id=frame)
    return Header(stamp=_time(typestore, ns), frame_id=frame)


T0_NS = 1_638_287_278_000_000_000  # a date in 2021, as the real session's clock


def write_bag(path: Path, session: Session, *, storage: str = "sqlite3", marker_type: str = "point",
              pose: bool = False, urdf: str | None = None, joint_topic: str = "/joint_states",
              marker_topics: list[str] | None = None, shuffle_names: bool = True) -> list[str]:
    """Write `session` as a bag: storage ``sqlite3`` or ``mcap`` (rosbag2) or ``ros1``.

    marker_type: ``point`` (PointStamped on /mocap/markerK), ``pose`` (PoseStamped), ``tf``
    (one tf2_msgs/TFMessage topic /tf with child frames markerK, beside a distractor frame),
    ``transform`` (TransformStamped per marker). Returns the marker topic specs to give
    `read_bag` (``TOPIC`` or ``TOPIC:FRAME``)."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # rosbags' ROS 1 store lacks it
        from rosbags.typesys import get_types_from_msg

        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Point = ts.types["geometry_msgs/msg/Point"]
    PointStamped = ts.types["geometry_msgs/msg/PointStamped"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    PoseStamped = ts.types["geometry_msgs/msg/PoseStamped"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    Transform = ts.types["geometry_msgs/msg/Transform"]
    TransformStamped = ts.types["geometry_msgs/msg/TransformStamped"]
    TFMessage = ts.types["tf2_msgs/msg/TFMessage"]
    String = ts.types["std_msgs/msg/String"]
    s = session.streams()
    K = s["P"].shape[1]
    if marker_type == "tf":
        topics = ["/tf"] * K
        specs = [f"/tf:marker{k + 1}" for k in range(K)]
    else:
        topics = marker_topics or [f"/mocap/marker{k + 1}" for k in range(K)]
        specs = list(topics)
    rng = np.random.default_rng(session.seed + 1)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr

    if ros1:
        from rosbags.rosbag1 import Writer as W1

        writer = W1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = W2(path, version=9, storage_plugin=plugin)
    quats = session.quats
    with writer:
        mtype = {"point": PointStamped, "pose": PoseStamped, "tf": TFMessage,
                 "transform": TransformStamped}[marker_type]
        jc = writer.add_connection(joint_topic, JointState.__msgtype__, typestore=ts)
        conns = {}
        for tp in dict.fromkeys(topics):
            conns[tp] = writer.add_connection(tp, mtype.__msgtype__, typestore=ts)
        msgs: list[tuple[int, object, bytes]] = []
        if urdf is not None:
            rc = writer.add_connection("/robot_description", String.__msgtype__, typestore=ts)
            msgs.append((T0_NS, rc, ser(String(data=urdf), String.__msgtype__)))
        names = [*session.joint_names, "gripper_joint"] if session.gripper else list(session.joint_names)
        for j in range(len(s["t"])):
            ns = T0_NS + round(s["t_joint"][j] * 1e9)
            vals = [*s["q"][j], s["grip"][j]] if session.gripper else list(s["q"][j])
            order = rng.permutation(len(names)) if shuffle_names else np.arange(len(names))
            msg = JointState(header=_header(ts, ns, ""), name=[names[i] for i in order],
                             position=np.array([vals[i] for i in order], dtype=float),
                             velocity=np.zeros(0), effort=np.zeros(0))
            bag_ns = T0_NS + round(s["t"][j] * 1e9) + 2_000_000  # received 2 ms later
            msgs.append((bag_ns, jc, ser(msg, JointState.__msgtype__)))
            mns = T0_NS + round(s["t_marker"][j] * 1e9)
            mbag = T0_NS + round(s["t"][j] * 1e9) + 4_000_000
            i = s["idx"][j]
            quat = quats[i] if (quats is not None and i >= 0) else np.array([1.0, 0, 0, 0])
            tfs = []
            for k in range(K):
                if not s["seen"][j, k]:
                    continue
                p = s["P"][j, k]
                if marker_type == "point":
                    m = PointStamped(header=_header(ts, mns), point=Point(x=p[0], y=p[1], z=p[2]))
                    msgs.append((mbag, conns[topics[k]], ser(m, mtype.__msgtype__)))
                    continue
                q4 = Quaternion(x=quat[1], y=quat[2], z=quat[3], w=quat[0])
                if marker_type == "pose":
                    m = PoseStamped(header=_header(ts, mns), pose=Pose(position=Point(x=p[0], y=p[1], z=p[2]),
                                                                       orientation=q4))
                    msgs.append((mbag, conns[topics[k]], ser(m, mtype.__msgtype__)))
                    continue
                tf = TransformStamped(header=_header(ts, mns), child_frame_id=f"marker{k + 1}",
                                      transform=Transform(translation=Vector3(x=p[0], y=p[1], z=p[2]), rotation=q4))
                if marker_type == "transform":
                    msgs.append((mbag, conns[topics[k]], ser(tf, mtype.__msgtype__)))
                else:
                    tfs.append(tf)
            if marker_type == "tf" and tfs:
                distractor = TransformStamped(header=_header(ts, mns), child_frame_id="base_link",
                                              transform=Transform(translation=Vector3(x=9.0, y=9.0, z=9.0),
                                                                  rotation=Quaternion(x=0, y=0, z=0, w=1)))
                m = TFMessage(transforms=[distractor, *tfs])
                msgs.append((mbag, conns["/tf"], ser(m, mtype.__msgtype__)))
        msgs.sort(key=lambda x: x[0])
        for ns, conn, raw in msgs:
            writer.write(conn, ns, raw)
    return specs


def table_of(session: Session, *, ordered: bool = True) -> str:
    """The CSV a careful user would write by hand from the postures (joints, markers)."""
    K = session.points.shape[1]
    head = list(session.joint_names) + (["x", "y", "z"] if K == 1 else
                                        [f"{c}{k}" for k in range(1, K + 1) for c in "xyz"])
    lines = [",".join(head)]
    for q, P in zip(session.q, session.points, strict=True):
        lines.append(",".join(repr(float(v)) for v in [*q, *P.reshape(-1)]))
    return "\n".join(lines) + "\n"
