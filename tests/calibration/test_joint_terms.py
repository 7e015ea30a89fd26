"""Calibration beyond geometry: joint compliance under gravity and backlash (issue 22).

Exact recovery of simulated compliance and backlash from noise-free data, the analytic columns
of the terms against finite differences, the identifiability of a vertical first axis, the
calibrated description carrying the terms as data (evaluate applies them), and the real TIAGo
sessions (training -> validation) for the default model."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kinchain
from kc_helpers import example_robots_dir, run_cli, tiago_files
from kinchain.calibration import Observations, PointRows, as_model, calibrate, simulate
from kinchain.calibration.blocks import blocks_of
from kinchain.calibration.joints import joint_terms
from kinchain.calibration.problem import Problem
from kinchain.description import load_description, save_description


@pytest.fixture(scope="module")
def ur5():
    d = example_robots_dir()
    if d is None:
        pytest.skip("example-robot-data missing")
    return kinchain.load(d / "ur_description/urdf/ur5_robot.urdf", tip="tool0")


def _terms_truth(chain):
    n = chain.dof
    c = np.zeros(n)
    c[1:4] = [4e-4, 7e-4, -3e-4]  # shoulder, elbow, wrist 1 (rad/N m)
    b = np.zeros(n)
    b[2] = 0.004  # half the free play of the elbow (rad)
    return c, b


def _identifiable_truth(chain, n, seed, **terms):
    """A simulation whose true robot differs from nominal only along parameters the poses
    identify: the others (a1, which the base's x absorbs, ...) change nothing geometrically, but
    they move the masses against the joint axes, so a true deviation along them would leave a
    residual of ~1e-7 m that no identifiable parameter can take."""
    sim = simulate(chain, n, seed=seed)
    idf = calibrate(chain, sim.measurements, max_iter=0).identifiability
    dev = np.array(sim.deviation, copy=True)
    names = sim.nominal.param_names()
    for nm in [*idf.unidentifiable, *idf.fixed_by_model]:
        dev[names.index(nm)] = 0.0
    return simulate(chain, n, seed=seed, deviation=dev, **terms)


def test_simulated_compliance_and_backlash_are_recovered_exactly(ur5):
    c, b = _terms_truth(ur5)
    sim = _identifiable_truth(ur5, 80, 3, compliance=c, backlash=b)
    res = calibrate(ur5, sim.measurements, compliance=[2, 3, 4], backlash=[3])
    assert res.converged, res.reason
    est = dict(zip(res.joint_terms.names, res.joint_terms.values, strict=True))
    for j in (1, 2, 3):
        assert est[f"compliance{j + 1}"] == pytest.approx(c[j], abs=1e-10)
    assert est["backlash3"] == pytest.approx(b[2], abs=1e-9)
    # and the geometry as well: the same tool poses as the truth at new configurations, with
    # the deflection of the calibrated table's own torques
    q = np.random.default_rng(1).uniform(-2, 2, (30, ur5.dof))
    T_true = sim.true_model.fk(sim.true_model.effective_q(q))
    T_cal = res.model.fk(res.model.effective_q(q))
    assert np.abs(T_cal[:, :3, 3] - T_true[:, :3, 3]).max() < 1e-9
    assert res.fit_after.pos_rms < 1e-9


def test_a_vertical_first_axis_has_no_identifiable_compliance(ur5):
    c, _ = _terms_truth(ur5)
    sim = simulate(ur5, 60, compliance=c, seed=4)
    res = calibrate(ur5, sim.measurements, compliance=True)
    idf = res.identifiability_refined or res.identifiability
    # joint 1 of the UR5 is vertical: gravity exerts no torque about it; True leaves it out,
    # and asked for by name it is named unidentifiable
    assert "compliance1" not in res.joint_terms.names
    res1 = calibrate(ur5, sim.measurements, compliance=[1, 2, 3, 4])
    idf = res1.identifiability_refined or res1.identifiability
    assert "does not vary over these poses" in idf.fixed_by_model["compliance1"]
    status = {p["name"]: p["status"] for p in res1.parameters}
    assert status["compliance1"] == "held (torque)" and status["compliance2"] == "estimated"


@pytest.mark.parametrize("kind", ["pose", "points", "distances"])
def test_term_columns_match_finite_differences(ur5, kind):
    from kinchain.calibration.simulate import simulate_observations

    model = as_model(ur5)
    terms = joint_terms(model, compliance=True, backlash=[3], chain=ur5)
    if kind == "pose":
        data = simulate(ur5, 10, seed=2).measurements
    elif kind == "points":
        data = simulate_observations(model, points=10, markers=[[0, 0, 0], [0.05, 0, 0.01]], seed=1)
    else:
        data = simulate_observations(model, distances=10, seed=2)
    pr = Problem(model, blocks_of(data), terms)
    st = pr.initial_states(model)
    st[-1] = st[-1] + np.linspace(1e-4, 3e-4, len(st[-1]))
    A = pr.evaluate(model, st).A
    h = 1e-7
    for k, col in enumerate(pr.term_cols):
        d = np.zeros(len(pr.names))
        d[col] = h
        ep = pr.evaluate(*pr.updated(model, st, d)).e
        em = pr.evaluate(*pr.updated(model, st, -d)).e
        np.testing.assert_allclose(A[:, col], -(ep - em) / (2 * h), atol=1e-6, err_msg=pr.terms.names[k])


def test_the_calibrated_table_carries_the_terms_as_data(ur5, tmp_path):
    c, b = _terms_truth(ur5)
    sim = _identifiable_truth(ur5, 60, 5, compliance=c, backlash=b)
    res = calibrate(ur5, sim.measurements, compliance=[2, 3, 4], backlash=[3])
    path = tmp_path / "cal.toml"
    save_description(res.model, path)
    text = path.read_text()
    assert "compliance = " in text and "backlash = " in text and "mass = " in text and "gravity = " in text
    table = load_description(path, as_model=True)
    assert table.has_deflection
    np.testing.assert_allclose(table.compliance, res.model.compliance, rtol=0, atol=0)
    q = sim.measurements.q
    np.testing.assert_allclose(table.effective_q(q), res.model.effective_q(q), atol=1e-15)
    # on the nominal geometry, the table's masses give the robot's own torques (the masses
    # re-expressed in the DH frames {i})
    np.testing.assert_allclose(as_model(ur5).replace(inertials=table.inertials).gravity_torques(q),
                               ur5.gravity_torques(q), atol=1e-9)
    # evaluate applies them: noise-free data, so the error is the calibration's
    from kinchain.calibration import evaluate

    ev = evaluate(table, sim.measurements)
    assert ev.position["rms"] < 1e-9
    assert any("compliance" in n for n in ev.notes)
    geometric = evaluate(as_model(table).replace(compliance=None, backlash=None), sim.measurements)
    assert geometric.position["rms"] > 1e-4  # without the deflection the model misses by far


def test_default_command_on_the_real_four_marker_session(tmp_path, capsys):
    """The documented default (no options: full level, default prior, compliance where the
    robot has inertials, the noise where the fit's residual matches it, every marker, every row)
    scored on the other day's session by `kinchain evaluate` of the written file."""
    urdf, data = tiago_files()
    out = tmp_path / "default.toml"
    code, text, err = run_cli(capsys, "calibrate", urdf, "--tip", "wrist_ft_tool_link",
                              data / "training_2021-11-30.csv", "-q", "-o", out, "--json", tmp_path / "r.json")
    assert code == 0, err
    assert "37 rows fitted, 0 held out; points" in text
    rep = json.loads((tmp_path / "r.json").read_text())
    names = rep["joint_terms"]["names"]
    assert names == [f"compliance{j}" for j in range(3, 9)]  # arm_2 .. arm_7 (the torso and arm_1 carry none)
    code, ev_text, err = run_cli(capsys, "evaluate", out, data / "validation_2021-11-26.csv",
                                 "--columns", "x=x1,y=y1,z=z1", "--json", "-")
    ev = json.loads(ev_text)
    # FIGAROH's full model on this session: 3.07 mm; geometry alone with the prior: 3.09 mm
    assert ev["position"]["rms"] * 1e3 == pytest.approx(2.496, abs=0.01)
    # marker 1 alone, the same default
    one = tmp_path / "one.toml"
    code, text, err = run_cli(capsys, "calibrate", urdf, "--tip", "wrist_ft_tool_link",
                              data / "training_2021-11-30.csv", "--columns", "x=x1,y=y1,z=z1", "-q", "-o", one)
    assert code == 0, err
    code, ev_text, err = run_cli(capsys, "evaluate", one, data / "validation_2021-11-26.csv",
                                 "--columns", "x=x1,y=y1,z=z1", "--json", "-")
    assert json.loads(ev_text)["position"]["rms"] * 1e3 == pytest.approx(2.630, abs=0.01)


def test_compliance_needs_inertials(tmp_path):
    sim = simulate(kinchain.robots.puma560(), 20, seed=1)
    with pytest.raises(kinchain.KinchainError, match="inertials"):
        calibrate(kinchain.robots.puma560(), sim.measurements, compliance=True)
    obs = Observations(points=PointRows(q=sim.measurements.q, points=sim.measurements.position[:, None]))
    with pytest.raises(kinchain.KinchainError, match="inertials"):
        calibrate("puma560", obs, compliance=[2])


def test_compensated_commands_include_the_deflection(ur5):
    from kinchain.deploy import compensate

    c, b = _terms_truth(ur5)
    sim = _identifiable_truth(ur5, 60, 6, compliance=c, backlash=b)
    res = calibrate(ur5, sim.measurements, compliance=[2, 3, 4], backlash=[3])
    table = res.model
    commands = np.random.default_rng(2).uniform(-1.5, 1.5, (5, ur5.dof))
    out = compensate(table, ur5, commands)
    assert out.success.all()
    # the calibrated robot, deflecting under gravity at the corrected commands, reaches what the
    # nominal model promises for the commands
    T = table.fk(table.effective_q(out.q))
    np.testing.assert_allclose(T, ur5.fk(commands), atol=1e-9)
    # with a payload the commands change (the arm bends further)
    heavy = compensate(table, ur5, commands, payload=2.0)
    assert np.abs(heavy.q - out.q).max() > 1e-4
    np.testing.assert_allclose(table.fk(table.effective_q(heavy.q, 2.0)), ur5.fk(commands), atol=1e-9)


def test_a_payload_column_per_row_enters_the_torques(ur5, tmp_path):
    from kinchain.calibration import Measurements, read_measurements, write_measurements

    c, _ = _terms_truth(ur5)
    sim = _identifiable_truth(ur5, 60, 7, compliance=c)
    true, m = sim.true_model, sim.measurements
    payload = np.random.default_rng(3).uniform(0.0, 3.0, m.n_poses)  # kg, a different load per row
    T = true.fk(true.effective_q(m.q, payload))
    data = Measurements(q=m.q, position=T[:, :3, 3], rotation=T[:, :3, :3], payload=payload)
    res = calibrate(ur5, data, compliance=[2, 3, 4])
    est = dict(zip(res.joint_terms.names, res.joint_terms.values, strict=True))
    for j in (1, 2, 3):
        assert est[f"compliance{j + 1}"] == pytest.approx(c[j], abs=1e-10)
    # without the column the same data cannot be fitted (the load changes the deflection)
    bare = calibrate(ur5, Measurements(q=m.q, position=T[:, :3, 3], rotation=T[:, :3, :3]), compliance=[2, 3, 4])
    assert bare.fit_after.pos_rms > 1e3 * max(res.fit_after.pos_rms, 1e-12)
    # a `payload` column of a file is read as that
    path = tmp_path / "m.csv"
    write_measurements(path, data)
    lines = path.read_text().splitlines()
    head = next(i for i, t in enumerate(lines) if t and not t.startswith("#"))
    rows = iter(payload.tolist())
    lines = [*lines[:head], lines[head] + ",payload",
             *(f"{t},{next(rows)!r}" if t and not t.startswith("#") else t for t in lines[head + 1:])]
    path.write_text("\n".join(lines) + "\n")
    back = read_measurements(path, ur5)
    np.testing.assert_array_equal(back.payload, payload)


def test_marker_rows_read_a_payload_column(tmp_path):
    from kinchain.calibration import read_observations

    robot = kinchain.robots.puma560()
    lines = [",".join([*robot.joint_names, "x1", "y1", "z1", "x2", "y2", "z2", "payload"])]
    for i in range(4):
        lines.append(",".join(["0.1"] * 6 + ["0.5", "0.1", "0.2", "0.6", "0.1", "0.2", f"{i * 0.5}"]))
    f = tmp_path / "markers.csv"
    f.write_text("\n".join(lines) + "\n")
    obs = read_observations(f, robot)
    np.testing.assert_array_equal(obs.points.payload, [0.0, 0.5, 1.0, 1.5])
    from kinchain.calibration.blocks import blocks_of, data_subset

    np.testing.assert_array_equal(blocks_of(data_subset(obs, [1, 3]))[0].payload(), [0.5, 1.5])


def test_compliance_is_a_cross_validated_candidate(ur5):
    from kinchain.calibration import select_model

    c, _ = _terms_truth(ur5)
    sim = _identifiable_truth(ur5, 40, 8, compliance=c)
    cands = [{"level": "full", "prior": 1.0}, {"level": "full", "prior": 1.0, "compliance": True},
             {"level": "full", "prior": 1.0, "compliance": True, "backlash": True}]
    sel = select_model(ur5, sim.measurements, candidates=cands, k=4, repeats=1, gravity_model=ur5,
                       sigma_pos=1e-4, sigma_rot=1e-4)
    labels = [row["label"] for row in sel.table]
    assert labels == ["full, prior x1", "full, prior x1, compliance", "full, prior x1, compliance, backlash"]
    assert sel.choice.get("compliance") is True  # the data deflect: compliance predicts them
    assert sel.table[1]["cv_pos_rms"] < 0.1 * sel.table[0]["cv_pos_rms"]


def test_measured_torques_replace_the_gravity_model(ur5, tmp_path):
    from kinchain.calibration import Measurements, read_measurements, write_measurements
    from kinchain.kinematics.deflection import deflection

    c, _ = _terms_truth(ur5)
    sim = _identifiable_truth(ur5, 60, 9, compliance=c)
    true, m = sim.true_model, sim.measurements
    # motor torques: gravity plus what the model does not know (a held cable, friction)
    tau = true.gravity_torques(m.q) + np.random.default_rng(4).normal(0.0, 5.0, m.q.shape)
    T = true.fk(m.q + deflection(tau, true.compliance, np.zeros(ur5.dof)))
    data = Measurements(q=m.q, position=T[:, :3, 3], rotation=T[:, :3, :3], torque=tau)
    res = calibrate(ur5, data, compliance=[2, 3, 4])
    est = dict(zip(res.joint_terms.names, res.joint_terms.values, strict=True))
    for j in (1, 2, 3):
        assert est[f"compliance{j + 1}"] == pytest.approx(c[j], abs=1e-10)
    # evaluate on the same rows uses them too
    from kinchain.calibration import evaluate

    assert evaluate(res.model, data).position["rms"] < 1e-9
    # tau_<joint> columns of a file are read as measured torques
    path = tmp_path / "m.csv"
    write_measurements(path, data)
    lines = path.read_text().splitlines()
    head = next(i for i, t in enumerate(lines) if t and not t.startswith("#"))
    rows = iter(tau.tolist())
    extra = ",".join(f"tau_{j}" for j in ur5.joint_names)
    lines = [*lines[:head], f"{lines[head]},{extra}",
             *(f"{t}," + ",".join(repr(x) for x in next(rows)) if t and not t.startswith("#") else t
               for t in lines[head + 1:])]
    path.write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(read_measurements(path, ur5).torque, tau)
