"""``kinchain measurements`` and ``kinchain calibrate ROBOT BAG``, end to end: a simulated robot's
postures written as a bag calibrate to the same numbers as the same postures in a CSV file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from bag_streams import Session, write_bag

from kc_helpers import run_cli

pytest.importorskip("rosbags")

from kinchain.calibration import read_measurements
from kinchain.rosbag import read_bag

N = 20


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """A perturbed ur5 measured at N postures (kinchain simulate), the CSV of them without σ
    and the same postures as a ROS 1 bag (noise-free streams: every sample of a posture is its
    measured value, so the bag's averages are the CSV's numbers exactly)."""
    import kinchain
    from kinchain.cli import main

    tmp = tmp_path_factory.mktemp("sim")
    sim = tmp / "sim.csv"
    assert main(["simulate", "ur5", "-o", str(sim), "-n", str(N), "--position-only", "--seed", "1"]) == 0
    robot = kinchain.load("ur5")
    m = read_measurements(str(sim), robot)
    names = list(robot.joint_names)
    csv = tmp / "postures.csv"
    csv.write_text(",".join([*names, "x", "y", "z"]) + "\n" + "".join(
        ",".join(repr(float(v)) for v in [*q, *p]) + "\n" for q, p in zip(m.q, m.position, strict=True)))
    s = Session(names, m.q, m.position[:, None, :], hold=np.full(N, 2.0), move=1.5, noise=0.0, joint_noise=0.0,
                jitter=1e-3, offset=0.05)
    urdf = tmp / "ur5.urdf"
    assert main(["export", "ur5", "-o", str(urdf)]) == 0
    bag = tmp / "session.bag"
    write_bag(bag, s, storage="ros1", urdf=urdf.read_text())
    return dict(tmp=tmp, csv=csv, bag=bag, urdf=urdf, m=m)


def test_the_bag_table_is_the_csv(simulated, tmp_path, capsys):
    out = tmp_path / "t.csv"
    code, stdout, err = run_cli(capsys, "measurements", simulated["bag"], "--robot", "ur5", "--points",
                                "/mocap/marker1", "-o", out)
    assert code == 0, err
    assert f"postures found: {N} (held" in stdout and "dropped: " in stdout
    table = read_measurements(str(out), __import__("kinchain").load("ur5"))
    np.testing.assert_array_equal(table.q, simulated["m"].q)
    np.testing.assert_array_equal(table.position, simulated["m"].position)
    assert table.sigma_pos is not None and np.all(table.sigma_pos == 1e-6)  # noise-free: the floor
    # without -o: the table on stdout, the report on stderr; --row-sigma none: no σ column
    code, stdout, err = run_cli(capsys, "measurements", simulated["bag"], "--joint-names",
                                "shoulder_pan,shoulder_lift,elbow,wrist_1,wrist_2,wrist_3",
                                "--points", "/mocap/marker1", "--row-sigma", "none")
    assert code == 0 and stdout == simulated["csv"].read_text() and "postures found" in err


def _calibrate(capsys, tmp, robot, data, *extra):
    rep = tmp / f"rep_{abs(hash((str(robot), str(data)))) % 10**6}.json"
    out = rep.with_suffix(".toml")
    code, _stdout, err = run_cli(capsys, "calibrate", robot, data, "--level", "full", "-q", "--json", rep,
                                "-o", out, *extra)
    assert code == 0, err
    report = json.loads(rep.read_text())
    report.pop("measurements")  # the file read: the CSV or the bag
    report.pop("output", None)
    return report, out.read_text().split("\n", 1)[1], err  # the model less its "calibrated from" line


def test_calibrate_from_the_bag_equals_calibrate_from_the_csv(simulated, tmp_path, capsys):
    a, model_a, _ = _calibrate(capsys, tmp_path, "ur5", simulated["csv"])
    b, model_b, err = _calibrate(capsys, tmp_path, "ur5", simulated["bag"], "--points", "/mocap/marker1")
    assert a == b and model_a == model_b  # the same numbers, to the last digit
    assert f"kinchain: postures found: {N}" in err
    # ROBOT '-': the URDF from /robot_description, the same as the file it was written from
    c, model_c, _ = _calibrate(capsys, tmp_path, "-", simulated["bag"], "--points", "/mocap/marker1")
    d, model_d, _ = _calibrate(capsys, tmp_path, simulated["urdf"], simulated["bag"], "--points", "/mocap/marker1")
    assert c == d and model_c == model_d


@pytest.mark.parametrize(("args", "match"), [
    (["calibrate", "ur5", "{bag}", "--points", "/nope"], r"session\.bag: no topic /nope \(a measured point\)"),
    (["calibrate", "ur5", "{bag}"], r"session\.bag: a ROS bag needs the measurement topic\(s\): --points"),
    (["calibrate", "ur5", "{csv}", "--points", "/m"], r"--points needs a ROS bag; .*postures\.csv is not one"),
    (["calibrate", "-", "{csv}"], r"ROBOT '-' needs a ROS bag"),
    (["calibrate", "ur5", "{bag}", "--points", "/mocap/marker1", "--min-still", "5"], r"no usable posture"),
    (["calibrate", "ur5", "{bag}", "--points", "/mocap/marker1", "-o", "{bag}"], r"is the input file"),
    (["measurements", "{bag}", "--points", "/mocap/marker1", "--joints", "/mocap/marker1"],
     r"topic /mocap/marker1 \(the joint states\) has messages of type geometry_msgs/PointStamped"),
    (["measurements", "{bag}", "--pose", "/joint_states"], r"expected geometry_msgs/PoseStamped or"),
    (["calibrate", "ur5", "{bag}", "--points", "/mocap/marker1", "--robot-description", "/rd"],
     r"--robot-description is read for ROBOT '-' only"),
])
def test_errors_are_one_line_and_exit_2(simulated, capsys, args, match):
    import re

    argv = [a.format(bag=simulated["bag"], csv=simulated["csv"]) for a in args]
    code, stdout, err = run_cli(capsys, *argv)
    assert code == 2 and stdout == ""
    lines = [ln for ln in err.splitlines() if ln.startswith("kinchain: error")]
    assert len(lines) == 1 and re.search(match, lines[0]), err


def test_read_bag_agrees_with_the_command(simulated, tmp_path, capsys):
    out = tmp_path / "t.csv"
    assert run_cli(capsys, "measurements", simulated["bag"], "--points", "/mocap/marker1", "--robot", "-",
                   "-o", out)[0] == 0
    import kinchain

    names = kinchain.load(str(simulated["urdf"])).joint_names
    assert out.read_text() == read_bag(simulated["bag"], points=["/mocap/marker1"], joint_names=names).to_csv()
