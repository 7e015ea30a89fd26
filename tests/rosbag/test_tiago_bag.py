"""The real TIAGo session (../shared/data/tiago-mocap, README there) recorded as a ROS bag: the 37
static postures of training_2021-11-30.csv held for their recorded durations and joined by
3 s moves, as 100 Hz joint states (an extra gripper joint, names shuffled, 1e-5 rad noise, 2 ms
stamp jitter) and four 100 Hz marker topics (each posture's recorded marker spread as noise, a
50 ms clock offset, marker 3 not seen during posture 6).

The postures found must be the recorded ones, and the calibration from the bag must predict the
validation session (marker 1) as the calibration from the CSV does, to 0.05 mm.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from bag_streams import Session, write_bag

from kc_helpers import run_cli, tiago_files

pytest.importorskip("rosbags")
pytestmark = pytest.mark.slow  # writes a 36 000-message bag, calibrates twice: about a minute of CPU

from kinchain.rosbag import read_bag  # noqa: E402

JOINTS = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
MARKERS = [f"/mocap/marker{k}" for k in range(1, 5)]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    urdf, data = tiago_files()
    rows = list(csv.DictReader(open(data / "training_2021-11-30.csv")))
    q = np.array([[float(r[j]) for j in JOINTS] for r in rows])
    P = np.array([[[float(r[f"{c}{k}"]) for c in "xyz"] for k in range(1, 5)] for r in rows])
    hold = np.array([float(r["t_end_robot"]) - float(r["t_start_robot"]) for r in rows])
    noise = np.array([float(r["marker_std_mm"]) for r in rows]) * 1e-3
    s = Session(JOINTS, q, P, hold=hold, move=3.0, noise=noise, joint_noise=1e-5, jitter=2e-3, offset=0.05,
                drop={(5, 2)}, seed=3)
    bag = tmp_path_factory.mktemp("tiago") / "tiago_session"
    write_bag(bag, s, storage="mcap")
    return dict(urdf=urdf, data=data, bag=bag, s=s, noise=noise)


def test_the_recorded_postures_are_found(session):
    s = session["s"]
    t = read_bag(session["bag"], points=MARKERS, joint_names=JOINTS)
    assert len(t.rows) == 37 and len(t.report.postures) == 37
    assert not [d for d in t.report.dropped if d.duration > 0.2]
    np.testing.assert_allclose(t.rows[:, :8], s.q, atol=2.5e-6)  # 6 σ of 1e-5 rad noise over 550 samples
    P = t.rows[:, 8:20].reshape(-1, 4, 3)
    seen = ~np.isnan(P[..., 0])
    assert seen.sum() == 37 * 4 - 1 and not seen[5, 2]
    tol = 5 * session["noise"][:, None, None] / np.sqrt(500)
    assert np.all(np.abs(P - s.points)[seen] <= np.broadcast_to(tol, P.shape)[seen])
    sig = t.rows[:, 20:]
    np.testing.assert_allclose(sig[seen], np.broadcast_to(session["noise"][:, None], sig.shape)[seen], rtol=0.15)
    for p, h in zip(t.report.postures, s.hold, strict=True):
        # a short move is slower than the threshold for longer at its ends (a cosine profile)
        assert -0.1 < p.duration - h < 0.5


def _held_out_mm(capsys, tmp, urdf, data, measurements, *extra):
    model = tmp / f"cal_{len(extra)}.toml"
    code, _, err = run_cli(capsys, "calibrate", urdf, "--tip", "wrist_ft_tool_link", measurements, "-q",
                           "-o", model, *extra)
    assert code == 0, err
    code, out, err = run_cli(capsys, "evaluate", model, data / "validation_2021-11-26.csv", "--columns",
                             "x=x1,y=y1,z=z1", "--json", "-")
    assert code == 0, err
    return json.loads(out)["position"]["rms"] * 1e3


def test_calibration_from_the_bag_predicts_as_from_the_csv(session, tmp_path, capsys):
    """The default model (about 20 s per calibration on two cores: the slowest test here)."""
    urdf, data = session["urdf"], session["data"]
    from_csv = _held_out_mm(capsys, tmp_path, urdf, data, data / "training_2021-11-30.csv")
    points = [a for m in MARKERS for a in ("--points", m)]
    from_bag = _held_out_mm(capsys, tmp_path, urdf, data, session["bag"], *points)
    assert from_bag == pytest.approx(from_csv, abs=0.05)
    assert 2.0 < from_csv < 3.0  # the default model on this session (docs/calibration.md: 2.496 mm)
