"""One configuration-file format across commands (fk --q-file, plan-poses, simulate,
calibrate): joint-name or q1..qn headers, the dialects spreadsheets write, strict numbers,
bounded lines, and nothing on stdout before the whole input is valid."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import kinchain
from kc_helpers import run_cli as run

Q = np.array([[0.1, 0.2, 0.3], [-0.4, 0.5, 1.0], [0.0, 0.0, 0.0]])




def poses(text: str) -> np.ndarray:
    lines = [ln for ln in text.splitlines() if ln]
    assert lines[0] == "x,y,z,qw,qx,qy,qz"
    return np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


def expected() -> np.ndarray:
    T = kinchain.load("planar3r").fk(Q)
    from kinchain.lie import coords

    return np.concatenate([T[:, :3, 3], coords.quat_from_matrix(T[:, :3, :3])], axis=1)


def write(path: Path, header: list[str] | None, rows, sep=",", bom=False, crlf=False, decimal_comma=False):
    nl = "\r\n" if crlf else "\n"
    lines = [sep.join(header)] if header else []
    for r in rows:
        vals = [repr(float(v)) for v in r]
        if decimal_comma:
            vals = [v.replace(".", ",") for v in vals]
        lines.append(sep.join(vals))
    path.write_bytes((("\ufeff" if bom else "") + nl.join(lines) + nl).encode())


@pytest.mark.parametrize(
    "how",
    [
        dict(header=["q1", "q2", "q3"]),
        dict(header=["joint3", "joint1", "joint2"], order=[2, 0, 1]),
        dict(header=["t", "joint1", "joint2", "joint3", "note"], extra=True),
        dict(header=["q1", "q2", "q3"], sep=";", decimal_comma=True),
        dict(header=None, sep="\t"),
        dict(header=["q1", "q2", "q3"], sep=" ", bom=True, crlf=True),
    ],
    ids=["q1..qn", "names in any order", "extra columns", "semicolon, decimal comma", "tab, no header",
         "spaces, BOM, CRLF"],
)
def test_fk_reads_every_dialect(tmp_path, capsys, how):
    how = dict(how)
    order = how.pop("order", [0, 1, 2])
    extra = how.pop("extra", False)
    rows = Q[:, order]
    if extra:
        rows = np.concatenate([np.full((3, 1), 7.0), Q, np.full((3, 1), 9.0)], axis=1)
    f = tmp_path / "q.csv"
    write(f, rows=rows, **how)
    code, out, err = run(capsys, "fk", "planar3r", "--q-file", f)
    assert code == 0, err
    np.testing.assert_allclose(poses(out), expected(), atol=1e-15)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("q1,q2,q3\n0,0,1_0\n", "line 2, column 3 ('q3'): not a number: '1_0'"),
        ("q1,q2,q3\n0,0,\uff11\n", "line 2, column 3 ('q3'): not a number"),
        ("q1,q2,q3\n0,0,\u0661\n", "line 2, column 3 ('q3'): not a number"),
        ("q1,q2,q3\n0,0,nan\n", "line 2, column 3 ('q3'): expected a finite number, got 'nan'"),
        ("q1,q2,q3\n0,0,0\n0,0\n", "line 3: expected 3 values, got 2"),
        ("q1,q2\n0,0\n", "joint columns ['q1', 'q2'] do not match the robot's 3 joints"),
    ],
    ids=["underscore", "full-width digit", "Arabic-Indic digit", "nan", "short row", "missing joint"],
)
def test_fk_refuses_bad_rows_before_printing_anything(tmp_path, capsys, text, needle):
    f = tmp_path / "q.csv"
    f.write_text(text, encoding="utf-8")
    code, out, err = run(capsys, "fk", "planar3r", "--q-file", f)
    assert code == 2 and needle in err and err.count("\n") == 1
    assert out == ""  # not even the header


def test_fk_bad_row_late_in_a_large_file_prints_nothing(tmp_path, capsys):
    f = tmp_path / "q.csv"
    f.write_text("q1,q2,q3\n" + "0.1,0.2,0.3\n" * 40000 + "0,0,x\n")
    code, out, err = run(capsys, "fk", "planar3r", "--q-file", f)
    assert code == 2 and "line 40002, column 3 ('q3'): not a number: 'x'" in err and out == ""


def test_fk_line_length_is_bounded(tmp_path, capsys):
    from kinchain._table import MAX_LINE

    f = tmp_path / "long.csv"
    f.write_text("0," * (MAX_LINE // 2 + 10) + "0\n")
    code, out, err = run(capsys, "fk", "planar3r", "--q-file", f)
    assert code == 2 and "line 1: longer than" in err and out == ""
    code, out, err = run(capsys, "fk", "planar3r", "--q-file", "/dev/zero")
    assert code == 2 and "line 1: longer than" in err


def test_fk_refuses_to_overwrite_its_input(tmp_path, capsys):
    f = tmp_path / "q.csv"
    write(f, ["q1", "q2", "q3"], Q)
    before = f.read_bytes()
    code, _, err = run(capsys, "fk", "planar3r", "--q-file", f, "--out", f)
    assert code == 2 and "input" in err and f.read_bytes() == before


def test_plan_poses_and_simulate_write_joint_names_that_fk_and_calibrate_read(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    code, _, err = run(capsys, "plan-poses", "ur5", "-k", "20", "-o", plan)
    assert code == 0, err
    header = next(ln for ln in plan.read_text().splitlines() if not ln.startswith("#"))
    assert header.split(",") == list(kinchain.load("ur5").joint_names)
    code, out, err = run(capsys, "fk", "ur5", "--q-file", plan)
    assert code == 0, err
    assert len(out.splitlines()) == 21
    meas = tmp_path / "m.csv"
    code, _, err = run(capsys, "simulate", "ur5", "-o", meas, "--configurations", plan, "--sigma-pos", "1e-5")
    assert code == 0, err
    assert next(ln for ln in meas.read_text().splitlines() if not ln.startswith("#")).startswith("shoulder_pan,")
    code, _, err = run(capsys, "calibrate", "ur5", meas, "-q", "--holdout", "0", "--sigma-pos", "1e-5",
                       "--level", "offsets")
    assert code == 0, err
    code, out, err = run(capsys, "fk", "ur5", "--q-file", meas)  # a measurement file is a config file too
    assert code == 0, err


def test_plan_poses_refuses_fewer_equations_than_parameters(capsys):
    code, _, err = run(capsys, "plan-poses", "ur5", "-k", "3")
    assert code == 2 and "3 poses give 18 equations for the 30 identifiable parameters" in err


def test_a_huge_field_is_one_line_with_its_line_number(tmp_path, capsys):
    f = tmp_path / "q.csv"
    f.write_text('q1,q2,q3\n0,0,0\n"' + "1" * 200_000 + '",0,0\n')
    code, out, err = run(capsys, "fk", "planar3r", "--q-file", f)
    assert code == 2 and "line 3" in err and err.count("\n") == 1 and out == ""
    from kinchain.calibration import MeasurementError, read_measurements

    m = tmp_path / "m.csv"
    m.write_text('q1,q2,q3,x,y,z\n0,0,0,1,2,3\n0,0,0,1,2,"' + "3" * 200_000 + '"\n')
    with pytest.raises(MeasurementError, match="line 3"):
        read_measurements(m, n_joints=3)
