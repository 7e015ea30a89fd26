"""Compensation (kinchain.deploy.compensate, `kinchain compensate`) and `kinchain ik` on a
simulated true robot: the corrected commands bring the real pose onto the nominal one."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kinchain
from kinchain import save_description
from kinchain.calibration import perturb, random_configurations
from kinchain.calibration.model import as_model
from kinchain.cli import main
from kinchain.deploy import compensate


def _commands(name, n, seed):
    nominal = kinchain.load(name)
    q = random_configurations(as_model(name), 4 * n, np.random.default_rng(seed), margin=0.05)
    # away from singular configurations, where a millimetre needs a large joint motion
    s = np.linalg.svd(nominal.jacobian(q), compute_uv=False)[:, -1]
    return q[s > 0.05][:n]


@pytest.mark.parametrize("name", ["ur5", "puma560", "panda"])
def test_held_out_commands_reach_the_nominal_pose(name):
    true, _ = perturb(name, length_dev=5e-4, angle_dev=1e-3, offset_dev=1e-3, seed=11)
    nominal = kinchain.load(name)
    q = _commands(name, 100, seed=12)
    before = np.linalg.norm(true.fk(q)[:, :3, 3] - nominal.fk(q)[:, :3, 3], axis=1)
    assert 1e-4 < np.median(before) < 2e-2  # millimetres
    out = compensate(true, name, q)
    assert out.success.all()
    T = true.to_chain().fk(out.q)
    after = np.linalg.norm(T[:, :3, 3] - nominal.fk(q)[:, :3, 3], axis=1)
    assert after.max() < 1e-9
    np.testing.assert_allclose(after, out.position_error, atol=1e-12)
    lim = nominal.coordinate_limits
    assert np.all(out.q >= lim[:, 0]) and np.all(out.q <= lim[:, 1])
    assert np.abs(out.q - q).max() < 0.2  # the small correction next to the command


def test_targets_instead_of_commands():
    true, _ = perturb("ur5", length_dev=5e-4, angle_dev=1e-3, offset_dev=1e-3, seed=3)
    q = _commands("ur5", 20, seed=4)
    T = kinchain.load("ur5").fk(q)
    out = compensate(true, targets=T, commands=q)
    assert out.success.all()
    np.testing.assert_allclose(true.fk(out.q), T, atol=1e-9)


def test_errors():
    with pytest.raises(kinchain.KinchainError, match="nominal"):
        compensate("ur5", None, np.zeros(6))
    with pytest.raises(kinchain.KinchainError, match="same number"):
        compensate("ur5", "panda", np.zeros(6))
    with pytest.raises(kinchain.KinchainError, match="joint limits"):
        compensate("ur5", "ur5", np.full(6, 10.0))


def test_cli_ik_pose_pasted_from_fk_json_and_degrees(capsys):
    # fk --json prints values like -6.6e-18, which argparse took for options
    q = np.array([-np.pi / 2, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0])
    assert main(["fk", "panda", "--q", *map(str, q), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    pose = [repr(v) for v in r["position"] + r["quaternion_wxyz"]]
    assert pose[0].startswith("-") and "e-" in pose[0]  # x = -6.6e-18, as pasted by a user
    q0 = [str(v) for v in np.rad2deg(q + np.array([0.05, 0.05, 0.05, -0.05, 0.05, 0.05, 0.05]))]
    assert main(["ik", "panda", "--pose", *pose, "--q0", *q0, "--degrees", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["success"]
    np.testing.assert_allclose(kinchain.load("panda").fk(got["q"]), r["T"], atol=1e-9)  # --json in rad
    assert main(["ik", "panda", "--pose", *pose, "--q0", *q0, "--degrees"]) == 0
    text = capsys.readouterr().out
    assert "q [deg for revolute, m]" in text
    shown = [float(f.split("=")[1]) for f in text.splitlines()[1].split(": ", 1)[1].split(", ")]
    np.testing.assert_allclose(np.deg2rad(shown), got["q"], atol=1e-9)


def test_cli_ik_degrees_in_the_output_file(tmp_path, capsys):
    poses = tmp_path / "p.csv"
    poses.write_text("x,y,z\n0.3,0.2,0.5\n0.4,-0.1,0.3\n")
    rad, deg = tmp_path / "rad.csv", tmp_path / "deg.csv"
    assert main(["ik", "ur5", "--poses-file", str(poses), "-o", str(rad)]) == 0
    assert main(["ik", "ur5", "--poses-file", str(poses), "-o", str(deg), "--degrees"]) == 0
    a, b = (np.loadtxt(f, delimiter=",", skiprows=1) for f in (rad, deg))
    np.testing.assert_allclose(np.deg2rad(b[:, :6]), a[:, :6], atol=1e-12)
    np.testing.assert_array_equal(b[:, 6:], a[:, 6:])


def _twice_as_large(chain):
    """The chain scaled by 2 (screw v parts and home translation): its poses are out of reach of
    the original."""
    home = chain.home.copy()
    home[:3, 3] *= 2
    return kinchain.Chain.from_poe(chain.screws * [1, 1, 1, 2, 2, 2], home, limits=chain.limits)


def test_cli_ik_and_compensate_exit_3_when_not_reached(tmp_path, capsys):
    # 3: the goal was not met, as `kinchain calibrate` that did not converge; output still given
    assert main(["ik", "ur5", "--pose", "3", "0", "0", "--seeds", "2"]) == 3
    out, err = capsys.readouterr()
    assert "success: False" in out and "exit status 3" in err
    assert main(["ik", "ur5", "--pose", "3", "0", "0", "--seeds", "2", "--json"]) == 3
    assert '"success": false' in capsys.readouterr().out
    poses = tmp_path / "p.csv"
    poses.write_text("x,y,z\n0.3,0.2,0.5\n3,0,0\n")
    qout = tmp_path / "q.csv"
    assert main(["ik", "ur5", "--poses-file", str(poses), "-o", str(qout), "--seeds", "2"]) == 3
    np.testing.assert_array_equal(np.loadtxt(qout, delimiter=",", skiprows=1)[:, 6], [1, 0])
    assert "1 of 2 rows not reached" in capsys.readouterr().err
    # compensate: commands planned on a model twice as large are out of the robot's reach
    big = tmp_path / "big.toml"
    save_description(_twice_as_large(kinchain.load("ur5")), big)
    q = np.zeros((3, 6))
    q[1, 1], q[2, 1] = -np.pi / 2, -0.3  # stretched out: twice as far as the UR5 reaches
    cmd = tmp_path / "commands.csv"
    np.savetxt(cmd, q, delimiter=",")
    out_csv = tmp_path / "out.csv"
    assert main(["compensate", "ur5", "--nominal", "ur5", str(cmd), "-o", str(out_csv)]) == 0
    assert np.all(np.loadtxt(out_csv, delimiter=",", skiprows=1)[:, 6] == 1)
    capsys.readouterr()
    assert main(["compensate", "ur5", "--nominal", str(big), str(cmd), "-o", str(out_csv), "--seeds", "1"]) == 3
    assert np.all(np.loadtxt(out_csv, delimiter=",", skiprows=1)[:, 6] == 0)
    assert "3 of 3 rows not reached" in capsys.readouterr().err
    far = tmp_path / "far.csv"
    np.savetxt(far, np.array([[3.0, 0, 0], [0.3, 0.2, 0.5]]), delimiter=",")
    assert main(["compensate", "ur5", str(far), "--poses", "-o", str(out_csv), "--seeds", "2"]) == 3
    assert np.loadtxt(out_csv, delimiter=",", skiprows=1)[:, 6].tolist() == [0, 1]
    assert "exit status 3" in capsys.readouterr().err


def test_cli_compensate_and_ik(tmp_path, capsys):
    true, _ = perturb("ur5", length_dev=5e-4, angle_dev=1e-3, offset_dev=1e-3, seed=5)
    cal = tmp_path / "true.toml"
    save_description(true, cal)  # the calibrated table itself: modified DH with β, base and tool
    q = _commands("ur5", 30, seed=6)
    names = kinchain.load("ur5").coordinate_names
    cmd = tmp_path / "commands.csv"
    np.savetxt(cmd, q, delimiter=",", header=",".join(names), comments="")
    out = tmp_path / "corrected.csv"
    assert main(["compensate", str(cal), "--nominal", "ur5", str(cmd), "-o", str(out)]) == 0
    head = out.read_text().splitlines()[0].split(",")
    assert head == [*names, "success", "position_error", "rotation_error", "max_correction"]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert np.all(data[:, 6] == 1)
    np.testing.assert_allclose(data[:, 9], np.abs(data[:, :6] - q).max(axis=1), rtol=1e-2)
    # --degrees: commands and output in degrees, the same correction
    cmd_deg = tmp_path / "commands_deg.csv"
    np.savetxt(cmd_deg, np.rad2deg(q), delimiter=",", header=",".join(names), comments="")
    out_deg = tmp_path / "corrected_deg.csv"
    assert main(["compensate", str(cal), "--nominal", "ur5", str(cmd_deg), "-o", str(out_deg), "--degrees"]) == 0
    np.testing.assert_allclose(np.deg2rad(np.loadtxt(out_deg, delimiter=",", skiprows=1)[:, :6]), data[:, :6],
                               atol=1e-9)
    T = kinchain.load(str(cal)).fk(data[:, :6])
    np.testing.assert_allclose(T, kinchain.load("ur5").fk(q), atol=1e-9)
    # ik: the poses `fk --out` writes are read back
    poses = tmp_path / "poses.csv"
    assert main(["fk", "ur5", "--q-file", str(cmd), "--out", str(poses)]) == 0
    qout = tmp_path / "q.csv"
    assert main(["ik", "ur5", "--poses-file", str(poses), "-o", str(qout)]) == 0
    got = np.loadtxt(qout, delimiter=",", skiprows=1)
    assert np.all(got[:, 6] == 1)
    np.testing.assert_allclose(kinchain.load("ur5").fk(got[:, :6]), kinchain.load("ur5").fk(q), atol=1e-9)
    capsys.readouterr()
    assert main(["ik", "ur5", "--pose", "0.3", "0.2", "0.5", "0", "1", "0", "0", "--json"]) == 0
    assert '"success": true' in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["ik", "ur5", "--pose", "1", "2"], "--pose expects"),
        (["ik", "ur5", "--pose", "0.3", "0.2", "0.5", "1", "1", "0", "0"], "unit quaternion"),
        (["ik", "ur5", "--pose", "0.3", "0.2", "0.5", "--seeds", "0"], "--seeds"),
        (["compensate", "ur5", "nothere.csv"], "--nominal"),
    ],
)
def test_cli_errors(argv, match, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1


def test_cli_compensate_pairs_a_calibrated_table_with_its_urdf(tmp_path, capsys):
    """A calibrated description (its own frames) and the URDF nominal with its own --nominal-tip."""
    from kc_helpers import example_robots_dir

    d = example_robots_dir()
    if d is None:
        pytest.skip("example-robot-data missing")
    urdf = d / "ur_description/urdf/ur5_robot.urdf"
    nominal = kinchain.load(urdf, base="base_link", tip="ee_link")
    true, _ = perturb(nominal, length_dev=2e-4, angle_dev=1e-3, offset_dev=1e-3, seed=4)  # (small: every row reachable)
    cal = tmp_path / "cal.toml"
    save_description(true, cal)
    q = random_configurations(as_model(nominal), 5, np.random.default_rng(1), margin=0.1)
    cmds = tmp_path / "cmds.csv"
    cmds.write_text(",".join(nominal.joint_names) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in q)
                    + "\n")
    out = tmp_path / "corr.csv"
    code = main(["compensate", str(cal), str(cmds), "--nominal", str(urdf), "--nominal-base", "base_link",
                 "--nominal-tip", "ee_link", "-o", str(out)])
    assert code == 0, capsys.readouterr().err
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    T = as_model(kinchain.load_description(cal, as_model=True)).fk(rows[:, : nominal.dof])
    np.testing.assert_allclose(T, nominal.fk(q), atol=1e-8)
    assert main(["compensate", str(cal), str(cmds), "--nominal-tip", "ee_link"]) == 2


@pytest.mark.parametrize("name", ["ur5", "puma560"])
def test_compensate_keeps_the_branch_of_each_command(name):
    """Where the calibrated arm has a closed form, the corrected command is the command's own
    branch (kinchain.kinematics.ik_closed.ik_branch), also next to the wrist singularity,
    where a seeded solve may flip the wrist."""
    from kinchain.kinematics.ik_closed import closed_form, ik_branch

    true, _ = perturb(name, length_dev=5e-4, angle_dev=1e-3, offset_dev=1e-3, seed=11)
    cal = true.to_chain()
    assert closed_form(cal).kind is not None  # calibrated: near the class, refined on the true chain
    q = _commands(name, 30, seed=13)
    q[:10, 4] = np.linspace(-0.02, 0.02, 10)  # the wrist almost straight: the flip is one step away
    out = compensate(true, name, q)
    ref = ik_branch(cal, kinchain.load(name).fk(q), q)
    # (next to the singularity the branch's refinement can miss 1e-10: the seeded solve serves)
    assert out.success.all() and ref.success.mean() > 0.9
    np.testing.assert_allclose(out.q[ref.success], ref.q[ref.success], atol=1e-9)
    # no correction flips the wrist (the sign of joint 5 is the wrist's branch); next to the
    # singularity joints 4 and 6 trade a lot for a millimetre, away from it every step is small
    assert np.all(np.sign(out.q[:10, 4]) == np.sign(q[:10, 4]))
    assert np.abs(out.q[10:] - q[10:]).max() < 0.05
