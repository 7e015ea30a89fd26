"""The calibrate / simulate / plan-poses / accuracy commands, end to end."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
from calib_robots import ur_like

import kinchain
from kinchain.calibration import read_measurements


@pytest.fixture
def cli(monkeypatch):
    import kinchain.cli as c

    mods = tuple(
        m for m in c.COMMAND_MODULES if importlib.util.find_spec(f"kinchain.cli.{m}") is not None
    )
    monkeypatch.setattr(c, "COMMAND_MODULES", mods)
    return c.main


@pytest.fixture
def robot_file(tmp_path):
    path = tmp_path / "ur_like.toml"
    kinchain.save_description(ur_like(), path)
    return path


def test_simulate_then_calibrate_round_trip(cli, tmp_path, robot_file, capsys):
    meas, true, out, rep = (tmp_path / n for n in ("m.csv", "true.toml", "cal.toml", "rep.json"))
    assert (
        cli(
            [
                "simulate",
                str(robot_file),
                "-o",
                str(meas),
                "-n",
                "60",
                "--sigma-pos",
                "0",
                "--sigma-rot",
                "0",
                "--seed",
                "3",
                "--true-model",
                str(true),
            ]
        )
        == 0
    )
    # simulated in the robot's frame of its tool: base and tool corrections are its geometry
    assert cli(["calibrate", str(robot_file), str(meas), "-o", str(out), "--json", str(rep), "--holdout", "0.2",
                "--measurement-frame-is-root", "--marker-is-tip"]) == 0
    captured = capsys.readouterr()
    assert "iteration   1" in captured.err  # progress per iteration on stderr
    assert "30 identifiable (rank 30)" in captured.out
    assert "Hayati β on rows 3, 4" in captured.out
    assert "held out, after" in captured.out
    # With Hayati β the calibrated model is written as an exact PoE description.
    cal, tru = kinchain.load(out), kinchain.load(true)
    q = np.random.default_rng(0).uniform(-3, 3, (50, 6))
    assert np.abs(cal.fk(q) - tru.fk(q)).max() < 1e-9
    report = json.loads(rep.read_text())
    assert report["converged"] is True
    assert report["identifiability"]["n_identifiable"] == 30
    assert report["errors"]["holdout"]["after"]["pos_max"] < 1e-9
    assert {p["name"] for p in report["parameters"] if p["status"] == "not identifiable"} >= {
        "d1",
        "theta1",
    }


def test_plain_dh_output_and_position_only(cli, tmp_path, capsys):
    meas, out = tmp_path / "m.csv", tmp_path / "cal.toml"
    assert cli(["simulate", "panda", "-o", str(meas), "-n", "40", "--position-only"]) == 0
    assert cli(["calibrate", "panda", str(meas), "-o", str(out), "-q", "--holdout", "0"]) == 0
    assert 'kind = "dh"' in out.read_text()
    assert isinstance(kinchain.load_model(out), kinchain.DHRobot)
    text = capsys.readouterr().out
    assert "position only (r = 3)" in text and "tool.rx" in text


def test_input_model_is_never_overwritten(cli, tmp_path, robot_file, capsys):
    meas = tmp_path / "m.csv"
    cli(["simulate", str(robot_file), "-o", str(meas), "-n", "30"])
    before = robot_file.read_text()
    assert cli(["calibrate", str(robot_file), str(meas), "-o", str(robot_file), "-q"]) == 2
    err = capsys.readouterr().err
    assert "refusing to overwrite" in err and "Traceback" not in err
    assert robot_file.read_text() == before
    assert (
        cli(["calibrate", str(robot_file), str(meas), "-o", str(robot_file), "-q", "--force"]) == 0
    )
    assert robot_file.read_text() != before


def test_yaml_output_reads_back(cli, tmp_path, capsys):
    pytest.importorskip("yaml", reason="the yaml extra (PyYAML) is not installed")
    meas = tmp_path / "m.csv"
    cli(["simulate", "panda", "-o", str(meas), "-n", "40"])
    assert cli(["calibrate", "panda", str(meas), "-o", str(tmp_path / "c.yaml"), "-q"]) == 0
    import kinchain

    calibrated = kinchain.load(tmp_path / "c.yaml")
    assert calibrated.dof == 7


def test_unknown_model_suffix_is_refused(cli, tmp_path, capsys):
    meas = tmp_path / "m.csv"
    cli(["simulate", "panda", "-o", str(meas), "-n", "20"])
    assert cli(["calibrate", "panda", str(meas), "-o", str(tmp_path / "c.json")]) == 2
    assert ".toml" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()


def test_bad_measurement_file_is_one_line_error(cli, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "q1,q2,q3,q4,q5,q6,q7,x,y,z\n" + ",".join(["0"] * 10) + "\n" + ",".join(["0"] * 9) + "\n"
    )
    assert cli(["calibrate", "panda", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.csv" in err[0] and "line 3" in err[0]


def test_outliers_flagged_and_robust_loss(cli, tmp_path, robot_file, capsys):
    meas = tmp_path / "m.csv"
    cli(["simulate", str(robot_file), "-o", str(meas), "-n", "100", "--outliers", "3", "--seed", "4"])
    capsys.readouterr()

    def calibrate_json(holdout: str) -> dict:
        args = ["-q", "--holdout", holdout, "--loss", "cauchy", "--json", "-"]
        assert cli(["calibrate", str(robot_file), str(meas), *args]) == 0
        return json.loads(capsys.readouterr().out)

    report = calibrate_json("0")
    assert len(report["outlier_lines"]) == 3
    fit = report["errors"]["fit"]
    assert fit["after_without_outliers"]["pos_rms"] < 2.5e-4 < fit["after"]["pos_rms"]
    # Outliers that land in the held-out split are named there.
    report = calibrate_json("0.5")
    assert len(report["outlier_lines"]) + len(report["holdout_outlier_lines"]) == 3


def test_plan_poses_feeds_simulate_and_accuracy(cli, tmp_path, capsys):
    poses, meas = tmp_path / "poses.csv", tmp_path / "acc.csv"
    assert cli(["plan-poses", "panda", "-k", "10", "--candidates", "200", "-o", str(poses)]) == 0
    assert "identifiable parameters" in capsys.readouterr().err
    assert (
        cli(["simulate", "panda", "-o", str(meas), "--configurations", str(poses), "--repeat", "4"])
        == 0
    )
    m = read_measurements(meas)
    assert m.n_poses == 40 and m.pose_id is not None and m.cmd_position is not None
    capsys.readouterr()
    assert cli(["accuracy", str(meas), "--json", "-"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["summary"]["n_poses"] == 10
    # Uncalibrated: the accuracy error (mm) dwarfs the repeatability (0.1 mm noise).
    assert rep["summary"]["AP_p_mean"] > 3 * rep["summary"]["RP_l_mean"]
    assert cli(["accuracy", str(meas)]) == 0
    assert "AP_p" in capsys.readouterr().out
    before = meas.read_bytes()
    assert cli(["accuracy", str(meas), "--json", str(meas)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert meas.read_bytes() == before


@pytest.mark.skipif(
    importlib.util.find_spec("matplotlib") is None, reason="matplotlib not installed"
)
def test_plot(cli, tmp_path):
    meas, png = tmp_path / "m.csv", tmp_path / "r.png"
    cli(["simulate", "panda", "-o", str(meas), "-n", "30"])
    assert cli(["calibrate", "panda", str(meas), "-q", "--plot", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert png.stat().st_size > 10_000


def test_plot_shares_the_house_style_and_checks_its_suffix(cli, tmp_path, capsys, monkeypatch):
    """The calibration figure is made by kinchain.plot.style (issue 7: same style as the
    chain drawings), and a bad --plot suffix is refused before calibrating."""
    pytest.importorskip("matplotlib")
    from kinchain.plot import style

    made = []
    real_apply = style.apply
    monkeypatch.setattr(style, "apply", lambda ax: made.append(ax) or real_apply(ax))
    meas, svg = tmp_path / "m.csv", tmp_path / "r.svg"
    cli(["simulate", "panda", "-o", str(meas), "-n", "30"])
    assert cli(["calibrate", "panda", str(meas), "-q", "--plot", str(svg)]) == 0
    assert len(made) >= 3  # the position, rotation and singular-value panels
    assert svg.read_text().lstrip().startswith("<?xml")
    capsys.readouterr()
    assert cli(["calibrate", "panda", str(meas), "-q", "--plot", str(tmp_path / "r.gif"),
                "-o", str(tmp_path / "c.toml")]) == 2
    assert "unknown figure format" in capsys.readouterr().err
    assert not (tmp_path / "c.toml").exists()


def test_too_few_poses(cli, tmp_path, capsys):
    meas = tmp_path / "m.csv"
    cli(["simulate", "panda", "-o", str(meas), "-n", "3"])
    assert cli(["calibrate", "panda", str(meas), "-q", "--holdout", "0.9"]) == 2
    assert "leaves none of the 3 poses" in capsys.readouterr().err
    # 3 full poses: 18 equations for the 34 parameters generic poses identify: refused
    assert cli(["calibrate", "panda", str(meas), "-q", "--holdout", "0"]) == 2
    assert "give 18 equations for the 34 parameters" in capsys.readouterr().err


def test_simulate_writes_every_file_or_none(cli, tmp_path, robot_file, capsys):
    before = robot_file.read_bytes()
    m, t = str(tmp_path / "m.csv"), str(tmp_path / "t.toml")
    cases = [
        (["-o", m, "--true-model", m], "given to both -o and --true-model"),
        (["-o", m, "--true-model", str(tmp_path / "no" / "t.toml")], "no folder"),
        (["-o", str(robot_file)], "is the input file"),
        (["-o", m, "--true-model", str(robot_file)], "is the input file"),
    ]
    for extra, msg in cases:
        assert cli(["simulate", str(robot_file), "-n", "5", *extra]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1
        assert not (tmp_path / "m.csv").exists() and not (tmp_path / "t.toml").exists()
    assert robot_file.read_bytes() == before
    assert cli(["simulate", str(robot_file), "-n", "5", "-o", m, "--true-model", t]) == 0
    assert read_measurements(m).n_poses == 5 and kinchain.load(t).dof == 6


def test_calibrate_checks_every_output_before_it_runs(cli, tmp_path, robot_file, capsys):
    meas = tmp_path / "m.csv"
    assert cli(["simulate", str(robot_file), "-o", str(meas), "-n", "30"]) == 0
    capsys.readouterr()
    before = meas.read_bytes()
    cal, rep = str(tmp_path / "cal.toml"), str(tmp_path / "rep.txt")
    cases = [
        (["--report", str(meas)], "is the input file"),
        (["--json", str(robot_file)], "is the input file"),
        (["-o", cal, "--report", cal], "given to both -o and --report"),
        (["-o", cal, "--json", str(tmp_path / "no" / "r.json")], "no folder"),
    ]
    for extra, msg in cases:
        assert cli(["calibrate", str(robot_file), str(meas), "-q", *extra]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1
        assert not (tmp_path / "cal.toml").exists()
    assert meas.read_bytes() == before
    assert cli(["calibrate", str(robot_file), str(meas), "-q", "-o", cal, "--report", rep]) == 0
    assert kinchain.load(cal).dof == 6 and "calibrated model written" in open(rep).read()


def test_fix_takes_comma_lists_and_repeats(cli, tmp_path, robot_file, capsys):
    meas, rep = tmp_path / "m.csv", tmp_path / "rep.json"
    assert cli(["simulate", str(robot_file), "-o", str(meas), "-n", "30"]) == 0
    args = ["--fix", "tool.r?, d1", "--fix", "theta2", "--json", str(rep), "-q"]
    assert cli(["calibrate", str(robot_file), str(meas), *args]) == 0
    report = json.loads(rep.read_text())
    fixed = {p["name"] for p in report["parameters"] if p["status"] == "fixed by user"}
    assert fixed == {"tool.rx", "tool.ry", "tool.rz", "d1", "theta2"}
    capsys.readouterr()
    assert cli(["plan-poses", str(robot_file), "-k", "40", "--fix", "nope"]) == 2
    assert "'nope' matches no parameter" in capsys.readouterr().err
    assert cli(["plan-poses", str(robot_file), "-k", "40", "-o", str(robot_file)]) == 2
    assert "is the input file" in capsys.readouterr().err
