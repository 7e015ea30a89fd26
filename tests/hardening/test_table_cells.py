"""Every bad value of every table reader is reported with its line and column, numbers that
overflow to infinity (``1e309``) included; every message printed stays within its bound,
prefix included."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from kinchain import KinchainError
from kinchain._table import cell, is_number, number_error, parse_float
from kinchain._validation import MAX_MESSAGE_CHARS, safe_text
from kinchain.calibration.tables import read_configurations, read_measurements
from kinchain.cli import main
from kinchain.cli.fk_cmd import CHUNK_ROWS

UR5_HEADER = "shoulder_pan,shoulder_lift,elbow,wrist_1,wrist_2,wrist_3"


@pytest.mark.parametrize("text", ["1e309", "-1e309", "1.8e308", "12345" + "0" * 400, "1,5e309"])
def test_overflow_is_refused_as_such(text):
    sep = ";" if "," in text else ","
    assert is_number(text, sep)
    with pytest.raises(ValueError):
        parse_float(text, sep)
    assert "overflows to infinity" in number_error(text, sep)


@pytest.mark.parametrize(
    ("text", "needle"),
    [("", "empty"), ("nan", "finite"), ("-inf", "finite"), ("1_0", "not a number"), ("١", "not a number")],
)
def test_number_error_says_why(text, needle):
    with pytest.raises(ValueError):
        parse_float(text)
    assert needle in number_error(text)


def test_largest_float_is_a_value():
    assert parse_float("1.7976931348623157e308") == np.finfo(float).max
    assert cell(3, 1) == "line 3, column 2" and cell(3, 1, ["a", "b"]) == "line 3, column 2 ('b')"


def _err(capsys, argv) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # nothing on stdout from a refused input
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and len(err) <= MAX_MESSAGE_CHARS
    return err


@pytest.mark.parametrize("header", [None, UR5_HEADER])
@pytest.mark.parametrize("value", ["1e309", "-1e309", "nan", "x"])
def test_fk_q_file_names_line_and_column(tmp_path, capsys, header, value):
    rows = ["0,0,0,0,0,0", "0,0,0,0,0,0", f"0,{value},0,0,0,0"]
    p = tmp_path / "q.csv"
    p.write_text("\n".join(([header] if header else []) + rows) + "\n")
    err = _err(capsys, ["fk", "ur5", "--q-file", str(p)])
    line = 4 if header else 3
    assert f"q.csv: line {line}, column 2" in err, err
    assert ("('shoulder_lift')" in err) == bool(header)
    assert "index" not in err


def test_fk_q_file_first_line_overflow_is_data_not_a_header(tmp_path, capsys):
    p = tmp_path / "q.csv"
    p.write_text("0,0,1e309,0,0,0\n")
    assert "line 1, column 3: '1e309' is beyond the range" in _err(capsys, ["fk", "ur5", "--q-file", str(p)])


def test_fk_q_file_decimal_comma_on_the_first_line_is_data(tmp_path, capsys):
    # a first line of numbers with decimal commas was taken for a header ("no joint columns")
    p = tmp_path / "q.csv"
    p.write_text("0;1,5;0;0;0;0\n")
    assert main(["fk", "ur5", "--q-file", str(p)]) == 0
    row = [float(v) for v in capsys.readouterr().out.splitlines()[1].split(",")]
    assert main(["fk", "ur5", "--q", "0", "1.5", "0", "0", "0", "0", "--json"]) == 0
    np.testing.assert_allclose(row[:3], json.loads(capsys.readouterr().out)["position"], atol=1e-12)


def test_bad_row_in_a_later_chunk_names_its_file_line(tmp_path, capsys):
    n = CHUNK_ROWS + 7
    rows = ["0.3,0.2,0.5,1,0,0,0"] * n
    rows[-3] = "0.3,0.2,0.5,1,1,0,0"  # not a unit quaternion
    p = tmp_path / "poses.csv"
    p.write_text("# targets\nx,y,z,qw,qx,qy,qz\n" + "\n".join(rows) + "\n")
    err = _err(capsys, ["ik", "ur5", "--poses-file", str(p), "--seeds", "1", "--max-iter", "1"])
    assert f"poses.csv: line {n - 3 + 3}: expected a unit quaternion" in err, err


@pytest.mark.parametrize(("value", "needle"), [("1e309", "overflows"), ("nan", "finite"), ("1_0", "not a number")])
def test_ik_poses_file_names_line_and_column(tmp_path, capsys, value, needle):
    p = tmp_path / "p.csv"
    p.write_text(f"x,y,z\n0.3,0.2,0.5\n0.3,{value},0.5\n")
    err = _err(capsys, ["ik", "ur5", "--poses-file", str(p)])
    assert "p.csv: line 3, column 2 ('y')" in err and needle in err, err
    q = tmp_path / "q.txt"
    q.write_text(f"0.3 0.2 0.5\n\n0.3 {value} 0.5\n")  # no header, white space
    assert "q.txt: line 3, column 2:" in _err(capsys, ["ik", "ur5", "--poses-file", str(q)])


def test_ik_poses_file_bad_matrix_names_its_line(tmp_path, capsys):
    good = "1,0,0,0,1,0,0,0,1,0.3,0.2,0.5"
    p = tmp_path / "m.csv"
    p.write_text(f"{good}\n{good}\n2,0,0,0,1,0,0,0,1,0.3,0.2,0.5\n")
    assert "m.csv: line 3: expected `target (r11..r33)" in _err(capsys, ["ik", "ur5", "--poses-file", str(p)])


def test_compensate_names_line_and_column(tmp_path, capsys):
    p = tmp_path / "c.csv"
    p.write_text(f"{UR5_HEADER}\n0,0,0,0,0,0\n0,0,0,1e309,0,0\n")
    err = _err(capsys, ["compensate", "ur5", "--nominal", "ur5", str(p)])
    assert "c.csv: line 3, column 4 ('wrist_1'): '1e309' is beyond" in err, err
    p.write_text(f"{UR5_HEADER}\n0,0,0,0,0,0\n0,0,0,400,0,0\n")
    err = _err(capsys, ["compensate", "ur5", "--nominal", "ur5", str(p), "--degrees"])
    assert "c.csv: line 3: joint 'wrist_1' = 400 is outside the joint limits [-360, 360]" in err, err


@pytest.mark.parametrize("value", ["1e309", "nan", "zero"])
def test_configuration_reader_names_line_and_column(tmp_path, value):
    p = tmp_path / "conf.csv"
    p.write_text(f"q1,q2,q3\n0,0,0\n0,0,{value}\n")
    with pytest.raises(KinchainError, match=r"line 3: column 3 \('q3'\)") as exc:
        read_configurations(p, 3)
    assert ("overflows" in str(exc.value)) == (value == "1e309")


def test_measurement_reader_names_line_and_column_of_an_overflow(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("q1,x,y,z\n0,0.1,0.2,0.3\n0,0.1,1e309,0.3\n")
    with pytest.raises(KinchainError, match=r"line 3: column 'y'"):
        read_measurements(p, n_joints=1)


def test_cut_messages_count_what_is_missing_through_prefixes():
    text = "<" + "x" * 100_000 + ">"
    once = safe_text(text)
    twice = safe_text("some/file.toml: line 4: " + once)
    thrice = safe_text("kinchain: error: " + twice)
    for t in (once, twice, thrice):
        assert len(t) <= MAX_MESSAGE_CHARS and t.endswith(">") and t.count("characters cut") == 1
    for t, prefix in ((twice, 24), (thrice, 41)):
        shown = len(t) - len(re.search(r" \.\.\.\(\d+ characters cut\)\.\.\. ", t).group())
        cut = int(re.search(r"(\d+) characters cut", t).group(1))
        assert shown + cut == len(text) + prefix  # every character is either shown or counted


def test_printed_error_about_a_long_array_is_within_the_bound(tmp_path, capsys):
    # the error about a 100,000-entry list printed 2,009 characters with "kinchain: error: "
    p = tmp_path / "long.toml"
    p.write_text('kind = "poe"\nM = [[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n'
                 "[[joints]]\nscrew = [" + ", ".join(["1"] * 100_000) + "]\n")
    err = _err(capsys, ["fk", str(p), "--q", "0"])
    assert err.startswith("kinchain: error: ") and "characters cut" in err
