"""read_bag on bags written by rosbags' own writers (rosbag2 SQLite3 and MCAP, ROS 1) from known
postures: moves between them, 100 Hz streams with noise and jitter, a clock offset between the
streams, a dropped marker, an extra (moving) gripper joint; and on broken and hostile bags."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from bag_streams import Session, write_bag

pytest.importorskip("rosbags")

from kinchain import KinchainError
from kinchain.calibration.tables import parse_measurements, read_observations
from kinchain.rosbag import PostureOptions, bag_kind, is_bag, read_bag, robot_description

STORAGES = ["sqlite3", "mcap", "ros1"]
NAMES = ["shoulder", "elbow", "wrist"]
ROBOT_ORDER = ["wrist", "shoulder", "elbow"]  # the robot's order differs from the bag's
NOISE = 2e-4


class _Robot:
    """What the table readers ask of a robot: its joints."""

    joint_names = ROBOT_ORDER
    joint_types = ("revolute",) * 3
    dof = 3


def _session(m=5, K=2, **kw):
    rng = np.random.default_rng(7)
    q = rng.uniform(-1, 1, (m, 3))
    P = rng.uniform(-0.5, 0.5, (m, K, 3)) + np.array([1.5, -0.7, 0.9])  # far from the origin
    args = dict(hold=np.linspace(2.5, 4.0, m), noise=NOISE, offset=0.04, jitter=1e-3, drop={(2, 1)} if K > 1 else set())
    args.update(kw)
    return Session(NAMES, q, P, **args)


def _path(tmp_path, storage, name="session"):
    return tmp_path / (name + (".bag" if storage == "ros1" else ""))


@pytest.fixture(scope="module", params=STORAGES)
def two_marker_bag(request, tmp_path_factory):
    s = _session()
    path = _path(tmp_path_factory.mktemp(request.param), request.param)
    specs = write_bag(path, s, storage=request.param)
    return request.param, path, specs, s


def test_the_recorded_postures_are_found(two_marker_bag):
    storage, path, specs, s = two_marker_bag
    assert bag_kind(path) == ("ros1" if storage == "ros1" else "rosbag2")
    table = read_bag(path, points=specs, joint_names=ROBOT_ORDER)
    rep = table.report
    assert table.header == ("wrist", "shoulder", "elbow", "x1", "y1", "z1", "x2", "y2", "z2",
                            "sigma_pos1", "sigma_pos2")
    assert len(rep.postures) == len(s.q) == len(table.rows)
    assert not [d for d in rep.dropped if d.duration > 0.2]  # only blips inside the moves
    order = [NAMES.index(n) for n in ROBOT_ORDER]
    # joint means: the joint noise (1e-6 rad) averaged; marker means: 2e-4 m noise over ~200 samples
    np.testing.assert_allclose(table.rows[:, :3], s.q[:, order], atol=1e-6)
    P = table.rows[:, 3:9].reshape(-1, 2, 3)
    seen = ~np.isnan(P[..., 0])
    assert seen.sum() == 9 and not seen[2, 1]  # marker 2 dropped out during posture 3
    np.testing.assert_allclose(P[seen], s.points[seen], atol=5 * NOISE / np.sqrt(150))
    sig = table.rows[:, 9:]
    np.testing.assert_allclose(sig[seen], NOISE, rtol=0.15)  # the per-component spread
    assert np.isnan(sig[2, 1])
    for p, hold in zip(rep.postures, s.hold, strict=True):
        assert abs(p.duration - hold) < 0.15
        assert p.n_joint_samples == pytest.approx((p.window[1] - p.window[0]) * 100, rel=0.05)
    assert rep.postures[2].n_samples[1] == 0
    assert rep.time_offset == pytest.approx(-s.offset, abs=0.02) and rep.offset_postures == 5
    assert rep.n_joint_messages == len(s.streams()["t"])


def test_the_table_round_trips_through_the_calibration_reader(two_marker_bag, tmp_path):
    _, path, specs, _s = two_marker_bag
    table = read_bag(path, points=specs, joint_names=ROBOT_ORDER)
    f = tmp_path / "t.csv"
    f.write_text(table.to_csv())

    obs = read_observations(str(f), _Robot())
    pts = obs.points
    np.testing.assert_array_equal(pts.q, table.rows[:, :3])  # repr floats: the same doubles
    want = table.rows[:, 3:9].reshape(-1, 2, 3)
    got = np.asarray(pts.points)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_array_equal(got[~np.isnan(got)], want[~np.isnan(want)])
    np.testing.assert_array_equal(np.asarray(pts.sigma)[~np.isnan(want[..., 0])],
                                  table.rows[:, 9:][~np.isnan(want[..., 0])])


def test_without_a_robot_the_bag_order_and_every_joint(tmp_path):
    s = _session(K=1, gripper=False)
    path = _path(tmp_path, "mcap")
    specs = write_bag(path, s, storage="mcap", shuffle_names=False)
    table = read_bag(path, points=specs)
    assert table.header == (*NAMES, "x", "y", "z", "sigma_pos")
    np.testing.assert_allclose(table.rows[:, :3], s.q, atol=1e-6)


def test_a_moving_gripper_joint_outside_the_robot_breaks_stillness_only_without_a_robot(tmp_path):
    s = _session(K=1)
    path = _path(tmp_path, "sqlite3")
    specs = write_bag(path, s, storage="sqlite3")
    assert len(read_bag(path, points=specs, joint_names=NAMES).rows) == len(s.q)
    # every joint of the messages decides when no robot names the joints: the gripper never rests long
    with pytest.raises(KinchainError, match="no usable posture"):
        read_bag(path, points=specs)


@pytest.mark.parametrize("marker_type", ["pose", "tf", "transform"])
def test_pose_and_transform_topics_as_points(tmp_path, marker_type):
    s = _session(m=3, K=2, drop=set())
    path = _path(tmp_path, "ros1")
    specs = write_bag(path, s, storage="ros1", marker_type=marker_type)
    table = read_bag(path, points=specs, joint_names=NAMES)
    P = table.rows[:, 3:9].reshape(-1, 2, 3)
    np.testing.assert_allclose(P, s.points, atol=5 * NOISE / np.sqrt(150))
    if marker_type == "tf":
        assert table.report.skipped["frame_not_named"] > 0  # the other frames of /tf


@pytest.mark.parametrize("storage", ["mcap", "ros1"])
def test_a_measured_pose_gives_a_pose_table(tmp_path, storage):
    from kinchain.lie import coords, so3

    rng = np.random.default_rng(3)
    quats = np.array([coords.quat_from_matrix(so3.exp(rng.normal(size=3))) for _ in range(3)])
    s = _session(m=3, K=1, quats=quats, drop=set())
    path = _path(tmp_path, storage)
    write_bag(path, s, storage=storage, marker_type="pose")
    table = read_bag(path, pose="/mocap/marker1", joint_names=NAMES)
    assert table.header[3:] == ("x", "y", "z", "qw", "qx", "qy", "qz", "sigma_pos", "sigma_rot")
    q4 = table.rows[:, 6:10]
    np.testing.assert_allclose(np.abs(np.sum(q4 * quats, axis=1)), 1.0, atol=1e-12)  # q or -q
    assert np.all(table.rows[:, -1] == 1e-6)  # noise-free orientation: the σ floor
    m = parse_measurements(table.to_csv(), "bag.csv", robot=_Robot())
    assert m.rotation is not None and len(m.q) == 3
    np.testing.assert_allclose(m.rotation, coords.matrix_from_quat(q4), atol=1e-12)


def test_a_clock_offset_is_estimated_and_one_beyond_the_window_drops_postures_as_moving(tmp_path):
    s = _session(m=3, K=1, offset=1.5, noise=1e-5)
    path = _path(tmp_path, "mcap")
    specs = write_bag(path, s, storage="mcap")
    t = read_bag(path, points=specs, joint_names=NAMES)
    assert t.report.time_offset == pytest.approx(-1.5, abs=0.03) and t.report.offset_postures == 3
    np.testing.assert_allclose(t.rows[:, 3:6], s.points[:, 0], atol=1e-5)
    t = read_bag(path, points=specs, joint_names=NAMES, options=PostureOptions(time_offset=0.0))
    assert t.report.offset_postures is None
    # the markers of postures 2 and 3 come from the moves (1.5 s later on the robot's clock); the
    # first one's from the start of the bag, where the robot already stood
    assert t.report.dropped_counts()["moving"] == 2 and len(t.rows) == 1
    assert "spread" in next(d.detail for d in t.report.dropped if d.reason == "moving")
    t = read_bag(path, points=specs, joint_names=NAMES, options=PostureOptions(time_offset=-1.5))
    np.testing.assert_allclose(t.rows[:, 3:6], s.points[:, 0], atol=1e-5)


def test_a_marker_missing_for_a_whole_posture_drops_it_with_one_marker(tmp_path):
    s = _session(m=4, K=1, drop={(1, 0)})
    path = _path(tmp_path, "sqlite3")
    specs = write_bag(path, s, storage="sqlite3")
    t = read_bag(path, points=specs, joint_names=NAMES)
    assert len(t.rows) == 3
    assert [d.reason for d in t.report.dropped if d.duration > 1] == ["marker missing"]


def test_content_not_the_name_tells_the_format(tmp_path):
    s = _session(m=2, K=1)
    ros1 = _path(tmp_path, "ros1")
    specs = write_bag(ros1, s, storage="ros1")
    r2 = tmp_path / "r2"
    write_bag(r2, s, storage="mcap")
    mcap = next(r2.glob("*.mcap"))
    for src, kind in ((ros1, "ros1"), (mcap, "mcap")):
        odd = tmp_path / f"recording_{kind}.dat"
        shutil.copy(src, odd)
        assert bag_kind(odd) == kind
        assert len(read_bag(odd, points=specs, joint_names=NAMES).rows) == 2
    csv = tmp_path / "t.csv"
    csv.write_text("q1,x,y,z\n0,1,2,3\n")
    assert not is_bag(csv) and not is_bag(tmp_path) and not is_bag(tmp_path / "missing")
    with pytest.raises(KinchainError, match="not a ROS bag"):
        read_bag(csv, points=specs)


def test_robot_description(tmp_path):
    path = _path(tmp_path, "mcap")
    write_bag(path, _session(m=2, K=1), storage="mcap", urdf="<robot name='r'/>")
    assert robot_description(path) == "<robot name='r'/>"
    with pytest.raises(KinchainError, match="no topic /other"):
        robot_description(path, "/other")


# --- errors: one line naming the bag and the topic ------------------------------------------------

@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("small") / "b.bag"
    specs = write_bag(path, _session(m=2, K=1, gripper=False), storage="ros1", marker_type="tf")
    return path, specs


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"points": ["/mocap/nothing"]}, r"b\.bag: no topic /mocap/nothing \(a measured point\); the bag's topics: "),
    ({"points": ["/tf:marker1"], "joints": "/tf"}, r"topic /tf \(the joint states\) has messages of type "
                                                    r"tf2_msgs/TFMessage; expected sensor_msgs/JointState"),
    ({"points": ["/joint_states"]}, r"topic /joint_states \(a measured point\) has messages of type sensor_msgs/"),
    ({"points": ["/tf"]}, r"carries transforms of several frames; name the one measured: /tf:FRAME"),
    ({"points": ["/tf:nope"]}, r"topic /tf has no measurement for frame nope"),
    ({"points": []}, "no measurement topic"),
    ({"points": ["/tf:marker1"], "joint_names": ["shoulder", "hip"]}, r"no joint state names every joint"),
    ({"points": ["/tf:marker1"], "options": PostureOptions(min_duration=60)}, r"no usable posture .*2 too short"),
    ({"points": ["/tf:marker1"], "pose": "/tf:marker1"}, "not both"),
    ({"points": ["/tf:marker1", "/tf:marker1"]}, "given twice"),
    ({"points": "/tf:marker1", "joint_names": "shoulder"}, "expects a sequence of names"),
    ({"points": ["/tf:"]}, "expected a topic TOPIC or TOPIC:FRAME"),
])
def test_errors_are_one_line_naming_the_bag_and_topic(small_bag, kwargs, match):
    path, _ = small_bag
    with pytest.raises(KinchainError, match=match) as exc:
        read_bag(path, **kwargs)
    assert "\n" not in str(exc.value)


def _truncated(src, dst, frac):
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * frac)])


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("frac", [0.02, 0.5, 0.97])
def test_truncated_bags_give_one_line(tmp_path, storage, frac):
    s = _session(m=2, K=1)
    path = _path(tmp_path, storage)
    specs = write_bag(path, s, storage=storage)
    f = path if storage == "ros1" else next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    _truncated(f, f, frac)
    with pytest.raises(KinchainError, match=r"session") as exc:
        read_bag(path, points=specs)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_corrupted_bytes_give_one_line(tmp_path, storage, seed):
    s = _session(m=2, K=1)
    path = _path(tmp_path, storage)
    specs = write_bag(path, s, storage=storage)
    f = path if storage == "ros1" else next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    data = bytearray(f.read_bytes())
    rng = np.random.default_rng(seed)
    for i in rng.integers(64, len(data), [400, 40, 4, 4000][seed]):
        data[i] = rng.integers(0, 256)
    f.write_bytes(bytes(data))
    try:
        read_bag(path, points=specs)
    except KinchainError as exc:
        assert "\n" not in str(exc)
    # or the corruption hit only values and the table is read: never another exception


@pytest.mark.parametrize("storage", STORAGES)
def test_a_message_of_another_type_under_the_topic(tmp_path, storage):
    """The connection says PointStamped; the bytes are a string."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    s = _session(m=2, K=1)
    path = _path(tmp_path, storage)
    write_bag(path, s, storage=storage, marker_topics=["/mocap/good"])
    # a second bag with the same streams and one bad marker topic
    bad = _path(tmp_path, storage, "bad")
    if ros1:
        from rosbags.rosbag1 import Writer as W

        writer = W(bad)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        writer = W2(bad, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    String = ts.types["std_msgs/msg/String"]
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    with writer:
        c = writer.add_connection("/mocap/marker1", "geometry_msgs/msg/PointStamped", typestore=ts)
        j = writer.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        JS = ts.types["sensor_msgs/msg/JointState"]
        from bag_streams import _header

        writer.write(j, 1, ser(JS(header=_header(ts, 1), name=["a"], position=np.zeros(1), velocity=np.zeros(0),
                                  effort=np.zeros(0)), JS.__msgtype__))
        writer.write(c, 2, ser(String(data="x" * 3), String.__msgtype__))
    with pytest.raises(KinchainError, match=r"topic /mocap/marker1: cannot read message 1") as exc:
        read_bag(bad, points=["/mocap/marker1"])
    assert "\n" not in str(exc.value)


def _big_bag(path, storage, compression):
    """A bag with one joint state of 4 MiB of zeros (compresses to almost nothing)."""
    from bag_streams import _header
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer as W

        writer = W(path)
        writer.set_compression(W.CompressionFormat[compression])
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        writer = W2(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
        from rosbags.rosbag2 import CompressionFormat, CompressionMode

        writer.set_compression(CompressionMode[compression], CompressionFormat.ZSTD)
    JS = ts.types["sensor_msgs/msg/JointState"]
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    with writer:
        j = writer.add_connection("/joint_states", JS.__msgtype__, typestore=ts)
        m = writer.add_connection("/m", "geometry_msgs/msg/PointStamped", typestore=ts)
        big = JS(header=_header(ts, 1), name=["a"], position=np.zeros(1 << 19), velocity=np.zeros(0),
                 effort=np.zeros(0))
        writer.write(j, 1, ser(big, JS.__msgtype__))
        del m


@pytest.mark.parametrize(("storage", "compression"), [
    ("ros1", "BZ2"), ("ros1", "LZ4"), ("sqlite3", "MESSAGE"), ("mcap", "MESSAGE"), ("sqlite3", "FILE"),
])
def test_a_compression_bomb_is_refused(tmp_path, monkeypatch, storage, compression):
    import kinchain.rosbag.reader as reader

    path = _path(tmp_path, storage)
    _big_bag(path, storage, compression)
    size = sum(p.stat().st_size for p in ([path] if path.is_file() else path.iterdir()))
    assert size < 200_000  # 4 MiB of zeros, compressed
    monkeypatch.setattr(reader, "MAX_DECOMPRESSED_BYTES", 1 << 20)
    monkeypatch.setattr(reader, "MAX_DECOMPRESSED_FILE_BYTES", 1 << 20)
    with pytest.raises(KinchainError, match="decompresses to more than 1048576 bytes") as exc:
        read_bag(path, points=["/m"])
    assert "\n" not in str(exc.value)
    monkeypatch.setattr(reader, "MAX_DECOMPRESSED_BYTES", 1 << 23)  # 8 MiB: read, then the message bound
    monkeypatch.setattr(reader, "MAX_DECOMPRESSED_FILE_BYTES", 1 << 23)
    monkeypatch.setattr(reader, "MAX_MESSAGE_BYTES", 1 << 20)
    with pytest.raises(KinchainError, match=r"topic /joint_states: message 1 has 4194\d+ bytes"):
        read_bag(path, points=["/m"])


def test_the_library_tables_are_restored_after_reading(small_bag):
    from rosbags.rosbag1 import reader as r1
    from rosbags.rosbag2 import reader as r2
    from rosbags.rosbag2 import storage_mcap as mc

    before = (dict(r1.decompressors), dict(mc.DECOMPRESSORS), r2.zstd)
    path, specs = small_bag
    read_bag(path, points=specs[:1])
    with pytest.raises(KinchainError):
        read_bag(path, points=["/missing"])
    assert (dict(r1.decompressors), dict(mc.DECOMPRESSORS), r2.zstd) == before


def test_measurements_on_another_clock_say_where_both_lie(tmp_path):
    s = _session(m=2, K=1, offset=-500.0)  # the tracker's clock 500 s behind the robot's
    path = _path(tmp_path, "mcap")
    specs = write_bag(path, s, storage="mcap")
    with pytest.raises(KinchainError,
                       match=r"2 marker missing.*measurements from -500\.\d+ to -491\.\d+ s .*--stamps bag"):
        read_bag(path, points=specs, joint_names=NAMES)
    # the record times are on one clock
    assert len(read_bag(path, points=specs, joint_names=NAMES, stamps="bag").rows) == 2
