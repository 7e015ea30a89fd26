"""Measurement CSV files: exact round trip, and every bad row reported with its line."""

from __future__ import annotations

import numpy as np
import pytest
from calib_robots import ur_like

from kinchain.calibration import MeasurementError, read_measurements, simulate, write_measurements
from kinchain.calibration.tables import parse_measurements, read_configurations

HEAD = "q1,q2,x,y,z,qw,qx,qy,qz\n"


def test_round_trip_is_exact(tmp_path):
    m = simulate(ur_like(), 12, sigma_pos=1e-4, sigma_rot=1e-4, seed=1).measurements
    path = tmp_path / "m.csv"
    write_measurements(path, m, comment="test data")
    back = read_measurements(path)
    np.testing.assert_array_equal(back.q, m.q)
    np.testing.assert_array_equal(back.position, m.position)
    np.testing.assert_allclose(back.rotation, m.rotation, atol=1e-15)
    np.testing.assert_array_equal(back.sigma_pos, m.sigma_pos)
    assert back.r == 6 and back.lines[0] == 4  # two comment lines and the header come first


def test_position_only_round_trip(tmp_path):
    m = simulate(ur_like(), 5, seed=2, position_only=True).measurements
    write_measurements(tmp_path / "p.csv", m)
    back = read_measurements(tmp_path / "p.csv")
    assert back.rotation is None and back.r == 3
    np.testing.assert_array_equal(back.position, m.position)


def test_bad_rows_are_all_reported_with_their_lines():
    text = (
        "# comment\n" + HEAD + "0,0,1,2,3,1,0,0,0\n"  # line 3: fine
        "0,0,1,2,3,1,0,0\n"  # line 4: 8 columns
        "0,nan,1,2,3,1,0,0,0\n"  # line 5: NaN
        "0,0,1,2,3,0.9,0,0,0\n"  # line 6: |q| = 0.9
        "\n"
        "0,0,1,abc,3,1,0,0,0\n"  # line 8: not a number
    )
    with pytest.raises(MeasurementError) as info:
        parse_measurements(text, "m.csv")
    msg = str(info.value)
    assert msg.startswith("m.csv: 4 bad row(s)")
    assert [ln for ln, _ in info.value.errors] == [4, 5, 6, 8]
    assert "line 4: expected 9 columns, got 8" in msg
    assert "line 5: column 'q2'" in msg and "finite" in msg
    assert "line 6: quaternion" in msg and "norm 0.9" in msg
    assert "line 8: column 'y': not a number" in msg


@pytest.mark.parametrize(
    ("header", "match"),
    [
        ("q1,q2,x,y\n", "missing position"),
        ("q1,q3,x,y,z\n", "without gaps"),
        ("q1,x,y,z,qw,qx\n", "incomplete quaternion"),
        ("x,y,z\n", "no joint columns"),
    ],
)
def test_bad_headers(header, match):
    with pytest.raises(MeasurementError, match=match):
        parse_measurements(header + "0,0,0,0,0,0\n", "f.csv")


def test_joint_count_must_match_the_robot():
    with pytest.raises(MeasurementError, match="robot has 6 joints"):
        parse_measurements(HEAD + "0,0,1,2,3,1,0,0,0\n", "f.csv", n_joints=6)


def test_rotation_matrix_columns_and_sigmas():
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    cols = ",".join(f"R{i}{j}" for i in range(1, 4) for j in range(1, 4))
    text = (
        f"q1,x,y,z,{cols},sigma_pos,sigma_rot\n0.5,1,2,3,"
        + ",".join(map(str, R.ravel()))
        + ",2e-5,1e-4\n"
    )
    m = parse_measurements(text)
    np.testing.assert_allclose(m.rotation[0], R)
    assert m.sigma_pos[0] == 2e-5 and m.sigma_rot[0] == 1e-4
    with pytest.raises(MeasurementError, match=r"line 2: R11\.\.R33 is not a rotation"):
        parse_measurements(text.replace("0.5,1,2,3,0.0,", "0.5,1,2,3,0.5,"))
    with pytest.raises(MeasurementError, match="standard deviation > 0"):
        parse_measurements(text.replace("2e-5", "0"))


def test_empty_and_missing_files(tmp_path):
    with pytest.raises(MeasurementError, match="no such file"):
        read_measurements(tmp_path / "nope.csv")
    with pytest.raises(MeasurementError, match="no data rows"):
        parse_measurements(HEAD)
    with pytest.raises(MeasurementError, match="no header"):
        parse_measurements("# only a comment\n")


def test_read_configurations(tmp_path):
    (tmp_path / "c.csv").write_text("# poses\nq1,q2\n0.1,0.2\n0.3,0.4\n")
    np.testing.assert_array_equal(
        read_configurations(tmp_path / "c.csv", 2), [[0.1, 0.2], [0.3, 0.4]]
    )
    (tmp_path / "d.csv").write_text("q1,q2\n0.1\n")
    with pytest.raises(MeasurementError, match="line 2"):
        read_configurations(tmp_path / "d.csv", 2)


def test_unreadable_files_name_the_file(tmp_path):
    from kinchain.calibration.tables import read_measurements

    bad = tmp_path / "latin1.csv"
    bad.write_bytes(b"q1,q2\n0.1,\xe90.2\n")
    for read in (read_measurements, lambda f: read_configurations(f, 2)):
        with pytest.raises(MeasurementError, match=r"latin1\.csv: cannot read"):
            read(bad)
        with pytest.raises(MeasurementError, match=r"nope\.csv: no such file"):
            read(tmp_path / "nope.csv")


def test_read_configurations_counts_every_bad_row(tmp_path):
    f = tmp_path / "many.csv"
    f.write_text("q1,q2\n" + "x,1\n" * 25)
    with pytest.raises(MeasurementError, match=r"25 bad row.*and 5 more") as info:
        read_configurations(f, 2)
    assert [ln for ln, _ in info.value.errors] == list(range(2, 27))
