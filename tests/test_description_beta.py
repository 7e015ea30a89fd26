"""DH descriptions with Hayati's β (issue 13 item 3): a calibrated table is data that kinchain
reads back exactly, and `kinchain dh` prints it in the modified convention with β."""

from __future__ import annotations

import numpy as np
import pytest

import kinchain
from kinchain.calibration import perturb
from kinchain.cli import main
from kinchain.description import DescriptionError, dumps_description, loads_description


@pytest.mark.parametrize("fmt", ["toml", "yaml"])
def test_beta_table_round_trip_is_exact(fmt):
    true, _ = perturb("ur5", seed=3)  # the UR5's parallel axes 2-3-4 carry β on rows 3, 4
    assert true.hayati_rows == [3, 4] and np.any(true.beta != 0)
    text = dumps_description(true, fmt)
    assert text.count("beta") == 2
    model = loads_description(text, fmt=fmt, as_model=True)
    for key in ("a", "alpha", "beta", "d", "theta", "base", "tool", "limits"):
        np.testing.assert_array_equal(getattr(model, key), getattr(true, key))
    assert model.hayati == true.hayati and model.joint_names == true.joint_names
    chain = loads_description(text, fmt=fmt)  # what kinchain.load gives: the exact chain
    assert isinstance(chain, kinchain.Chain)
    q = np.random.default_rng(0).uniform(-3, 3, (50, 6))
    np.testing.assert_allclose(chain.fk(q), true.fk(q), atol=1e-14)


def test_zero_beta_is_a_plain_dh_robot():
    nominal = perturb("puma560", seed=1, length_dev=0, angle_dev=0, offset_dev=0)[0]
    text = dumps_description(nominal)
    robot = loads_description(text)
    assert isinstance(robot, kinchain.DHRobot)
    q = np.random.default_rng(1).uniform(-1, 1, (10, 6))
    np.testing.assert_allclose(robot.fk(q), nominal.fk(q), atol=1e-14)


def test_beta_needs_the_modified_convention():
    text = """kind = "dh"\nconvention = "standard"\n[[joints]]\na = 0.1\nalpha = 0\nbeta = 0.01\nd = 0\ntheta = 0\n"""
    with pytest.raises(DescriptionError, match="beta"):
        loads_description(text)


def test_kinchain_dh_prints_the_beta_table(tmp_path, capsys):
    true, _ = perturb("ur5", seed=3)
    path = tmp_path / "cal.toml"
    path.write_text(dumps_description(true))
    assert main(["dh", str(path), "--format", "json"]) == 0
    import json

    data = json.loads(capsys.readouterr().out)
    assert data["convention"] == "modified+beta" and data["self_check"]["max_error"] < 1e-12
    np.testing.assert_allclose([r["beta"] for r in data["rows"]], true.beta)
    np.testing.assert_allclose(data["tool"], true.tool)
    out = tmp_path / "again.toml"
    assert main(["dh", str(path), "-o", str(out)]) == 0
    assert "Rot(y, β_i)" in capsys.readouterr().out
    assert out.read_text() == path.read_text()
    assert main(["dh", str(path), "--convention", "standard"]) == 2
    assert "standard convention cannot hold" in capsys.readouterr().err


def test_a_beta_table_names_its_frames_as_every_dh_table():
    """One frame naming for DH-like tables (issue 21 item 4): frame0 at T_s0, frame1..frame<n>,
    tool, whether the table has a β column or not, with fk_all equal to the table's own."""
    true, _ = perturb("ur5", seed=3)
    assert not np.array_equal(true.base, np.eye(4))  # so that frame0 ≠ {s} is tested
    beta_chain = loads_description(dumps_description(true))
    plain = true.replace(beta=np.zeros(6), hayati=(False,) * 6)
    plain_chain = loads_description(dumps_description(plain)).to_chain()
    assert beta_chain.frame_names == plain_chain.frame_names == (
        "frame0", "frame1", "frame2", "frame3", "frame4", "frame5", "frame6", "tool")
    q = np.random.default_rng(4).uniform(-3, 3, (20, 6))
    np.testing.assert_allclose(beta_chain.fk_all(q), true.fk_all(q), atol=1e-13)
    np.testing.assert_allclose(plain_chain.fk_all(q), plain.fk_all(q), atol=1e-13)
    np.testing.assert_allclose(beta_chain.fk(q, frame="frame0"), np.broadcast_to(true.base, (20, 4, 4)), atol=1e-15)


def test_the_table_as_data_is_kinematics_and_becomes_the_calibration_model():
    """`as_model=True` gives the table (kinchain.kinematics.HayatiRobot, description needs no
    calibration import); `kinchain.calibration.as_model` makes it the model, β rows kept."""
    from kinchain.calibration import KinematicModel, as_model
    from kinchain.kinematics import HayatiRobot

    true, _ = perturb("ur5", seed=3)
    table = loads_description(dumps_description(true), as_model=True)
    assert type(table) is HayatiRobot and isinstance(true, HayatiRobot)
    model = as_model(table)
    assert type(model) is KinematicModel and model.param_names() == true.param_names()
    np.testing.assert_array_equal(model.param_vector(), true.param_vector())
    plain = loads_description(dumps_description(true.replace(beta=np.zeros(6))).replace("beta", "# b"),
                              as_model=True)
    assert plain.hayati == (False,) * 6 and as_model(plain).hayati_rows == []


def test_simulate_writes_the_true_table_with_its_beta(tmp_path):
    meas, true_path = tmp_path / "m.csv", tmp_path / "true.toml"
    assert main(["simulate", "ur5", "-o", str(meas), "-n", "5", "--seed", "3", "--true-model", str(true_path)]) == 0
    true = loads_description(true_path.read_text(), as_model=True)
    assert true.hayati_rows == [3, 4] and not np.array_equal(true.base, np.eye(4))
    chain = kinchain.load(true_path)
    q = np.random.default_rng(2).uniform(-3, 3, (10, 6))
    np.testing.assert_allclose(chain.fk(q), true.fk(q), atol=1e-13)


def test_kinchain_dh_prints_the_beta_table_in_mm_and_degrees(tmp_path, capsys):
    """Issue 28 item 3: `kinchain dh` honours --mm/--degrees for a table with β, in every
    format and in the -o file (which states its units and reads back to the same robot)."""
    import json
    import math

    true, _ = perturb("ur5", seed=3)
    path = tmp_path / "cal.toml"
    path.write_text(dumps_description(true))
    assert main(["dh", str(path), "--mm", "--degrees"]) == 0
    out = capsys.readouterr().out
    assert "a_{i-1} [mm]" in out and "β_i [deg]" in out and "translation in mm" in out
    assert f"{true.a[2] * 1e3:.6g}" in out and f"{math.degrees(true.beta[2]):.6g}" in out
    assert main(["dh", str(path), "--mm", "--format", "csv"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "i,joint,type,alpha_{i-1}_rad,a_{i-1}_mm,beta_i_rad,d_i_mm,phi_i_rad,variable"
    vals = np.array([[float(x) for x in ln.split(",")[3:8]] for ln in lines[1:]])
    np.testing.assert_allclose(vals, np.c_[true.alpha, true.a * 1e3, true.beta, true.d * 1e3, true.theta], rtol=1e-15)
    out_file = tmp_path / "cal_mm.yaml"
    assert main(["dh", str(path), "--mm", "--degrees", "--format", "json", "-o", str(out_file)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["units"] == {"length": "mm", "angle": "deg"} and data["convention"] == "modified+beta"
    np.testing.assert_allclose([r["beta"] for r in data["rows"]], np.degrees(true.beta), rtol=1e-14)
    np.testing.assert_allclose([r["d_i"] for r in data["rows"]], true.d * 1e3, rtol=1e-14)
    np.testing.assert_allclose(np.array(data["base"])[:3, 3], true.base[:3, 3] * 1e3, rtol=1e-14)
    assert "length_unit: \"mm\"" in out_file.read_text() and "angle_unit: \"deg\"" in out_file.read_text()
    back = loads_description(out_file.read_text(), fmt="yaml", as_model=True)
    assert back.hayati == true.hayati
    q = np.random.default_rng(5).uniform(-3, 3, (20, 6))
    np.testing.assert_allclose(back.fk(q), true.fk(q), atol=1e-12)
