"""The one calibration pipeline: every measurement type through one solver, the same answer
whichever way it is called, independent of where the measurement frame stands, and every
command-line option applied to every table type or refused with the reason."""

from __future__ import annotations

import json

import numpy as np
import pytest
from calib_robots import generic_6r

from kc_helpers import run_cli
from kinchain.calibration import (
    Measurements,
    Observations,
    PlaneRows,
    PointRows,
    calibrate,
    simulate,
)
from kinchain.calibration.general import calibrate_observations
from kinchain.calibration.simulate import random_configurations, simulate_observations
from kinchain.description import save_description
from kinchain.lie import se3

MARKERS = np.array([[0, 0, 0], [0.08, 0.0, 0.02], [0.0, 0.07, 0.01], [-0.05, -0.04, 0.03]])
PLANES = {
    "floor": ([0, 0, 1.0], 0.05), "wall": ([1.0, 0, 0], 0.45), "side": ([0, 1.0, 0.2], 0.3),
    "d": ([0.5, 0.5, 0.7], 0.5), "e": ([-1, 0.3, 0.1], 0.2), "f": ([0.2, -1, 0.5], 0.25),
}


def truth():
    sim = simulate(generic_6r(), 1, seed=5)
    return sim.nominal, sim.true_model


def test_one_marker_through_the_observation_path_equals_a_position_calibration():
    nominal, true = truth()
    obs = simulate_observations(true, points=40, sigma=1e-4, seed=1)
    pr = obs.points
    meas = Measurements(q=pr.q, position=pr.points[:, 0], sigma_pos=pr.sigma[:, 0])
    for level in ("registration", "offsets", "full"):
        a = calibrate_observations(nominal, obs, level=level, prior="default")
        b = calibrate(nominal, meas, level=level, prior="default")
        assert a.converged and b.converged
        np.testing.assert_allclose(a.model.param_vector(), b.model.param_vector(), atol=1e-9)
        np.testing.assert_allclose(a.model.base, b.model.base, atol=1e-9)
        np.testing.assert_allclose(a.model.tool, b.model.tool, atol=1e-9)
        se_a = {p["name"]: p["stderr"] for p in a.parameters}
        se_b = {p["name"]: p["stderr"] for p in b.parameters}
        assert se_a.keys() == se_b.keys()
        for k in se_a:
            assert (se_a[k] is None) == (se_b[k] is None), k
            if se_a[k] is not None:
                assert se_a[k] == pytest.approx(se_b[k], rel=1e-6), k
        assert a.sigma_hat == pytest.approx(b.sigma_hat, rel=1e-9)
        assert [p["status"] for p in a.parameters] == [p["status"] for p in b.parameters]


def _moved(obs: Observations, G: np.ndarray) -> Observations:
    """The same observations measured in a frame m' with T_m'm = G."""
    parts = {}
    if obs.points is not None:
        P = obs.points.points @ G[:3, :3].T + G[:3, 3]
        parts["points"] = PointRows(q=obs.points.q, points=P, sigma=obs.points.sigma)
    if obs.planes is not None:
        known = {}
        for pid, (n, c) in obs.planes.known.items():
            n2 = G[:3, :3] @ np.asarray(n)
            known[pid] = (n2, c + n2 @ G[:3, 3])
        parts["planes"] = PlaneRows(q=obs.planes.q, plane=obs.planes.plane, sigma=obs.planes.sigma, known=known)
    for k in ("distances", "fixed"):
        if getattr(obs, k) is not None:
            parts[k] = getattr(obs, k)
    return Observations(**parts)


def _with_known_planes(obs):
    pl = obs.planes
    return Observations(planes=PlaneRows(q=pl.q, plane=pl.plane, known=PLANES, sigma=pl.sigma))


@pytest.mark.parametrize("kind", ["points", "markers", "planes", "poses", "fixed"])
def test_a_rotated_distant_measurement_frame_gives_the_same_calibration(kind):
    nominal, true = truth()
    # the measurement frame rotated 120° about a skew axis and 2 m away
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    G = se3.exp(np.concatenate([axis * np.radians(120.0), [2.0, -1.2, 0.8]]))
    if kind == "poses":
        sim = simulate(generic_6r(), 60, seed=3, sigma_pos=1e-5, sigma_rot=1e-5)
        m = sim.measurements
        T = G @ m.poses
        moved = Measurements(q=m.q, position=T[:, :3, 3], rotation=T[:, :3, :3])
        a, b = calibrate(sim.nominal, m), calibrate(sim.nominal, moved)
        nominal = sim.nominal
    else:
        if kind == "points":
            obs = simulate_observations(true, points=40, sigma=1e-5, seed=1)
        elif kind == "markers":
            obs = simulate_observations(true, points=40, markers=MARKERS, sigma=1e-5, seed=1)
        elif kind == "fixed":
            obs = simulate_observations(true, fixed_points={"s1": [0.4, 0.1, 0.3], "s2": [0.3, -0.3, 0.4]},
                                        fixed_contacts=25, sigma=1e-5, seed=4)
        else:
            obs = _with_known_planes(simulate_observations(true, planes=PLANES, plane_contacts=30, sigma=1e-5, seed=3))
        a, b = calibrate(nominal, obs), calibrate(nominal, _moved(obs, G))
    assert a.converged and b.converged, (a.reason, b.reason)
    # the same robot: the same joint parameters, and the measurement frame moved by G
    ja, jb = a.model.param_vector()[12:], b.model.param_vector()[12:]
    np.testing.assert_allclose(ja, jb, atol=1e-7)
    q = random_configurations(nominal, 50, np.random.default_rng(0), margin=0.05)
    Ta, Tb = a.model.fk(q), b.model.fk(q)
    if kind != "fixed":  # fixed points do not see the measurement frame at all
        np.testing.assert_allclose(G[:3, :3] @ Ta[:, :3, 3].T + G[:3, 3:], Tb[:, :3, 3].T, atol=1e-7)
    assert b.fit_after.pos_rms == pytest.approx(a.fit_after.pos_rms, rel=1e-5, abs=1e-12)


def test_known_planes_register_in_closed_form():
    from kinchain.calibration.registration import register_planes

    nominal, true = truth()
    obs = _with_known_planes(simulate_observations(true, planes=PLANES, plane_contacts=30, seed=3))
    axis = np.array([0.0, 0.6, 0.8])
    G = se3.exp(np.concatenate([axis * np.radians(120.0), [2.0, 0.0, 0.0]]))
    moved = _moved(obs, G).planes
    n = np.array([moved.known[p][0] for p in moved.plane])
    c = np.array([moved.known[p][1] for p in moved.plane])
    reg = register_planes(nominal, moved.q, n, c)
    # the nominal robot is millimetres off the truth: the frame comes out within about that
    X_true = G @ true.base
    assert np.linalg.norm(reg.base[:3, 3] - X_true[:3, 3]) < 0.02
    assert np.degrees(np.linalg.norm(se3.log(np.linalg.inv(X_true) @ reg.base)[:3])) < 3.0
    with pytest.raises(Exception, match="12 contacts"):
        register_planes(nominal, moved.q[:5], n[:5], c[:5])


def _marker_table(tmp_path, unit="m"):
    nominal, true = truth()
    obs = simulate_observations(true, points=40, markers=MARKERS, sigma=1e-4, seed=2)
    robot = tmp_path / "nominal.toml"
    save_description(nominal.to_robot(), robot)
    f = tmp_path / "markers.csv"
    head = [*nominal.joint_names] + [f"{c}{k}" for k in range(1, 5) for c in "xyz"]
    scale = 1000.0 if unit == "mm" else 1.0
    rows = [",".join(head)]
    for i in range(len(obs.points.q)):
        rows.append(",".join([repr(float(v)) for v in obs.points.q[i]]
                             + [repr(float(v) * scale) for v in obs.points.points[i].reshape(-1)]))
    f.write_text("\n".join(rows) + "\n")
    return robot, f


def test_every_option_applies_to_a_marker_table(tmp_path, capsys):
    robot, f = _marker_table(tmp_path)
    png, js = tmp_path / "fit.png", tmp_path / "r.json"
    code, out, err = run_cli(capsys, "calibrate", robot, f, "--loss", "cauchy", "--method", "gn", "--no-register",
                              "--holdout", "0.2", "--plot", png, "--json", js, "-q")
    assert code in (0, 3), err
    assert "Gauss-Newton, loss cauchy" in out
    assert "32 rows fitted, 8 held out; points" in out
    assert "(nominal, registered)" not in out  # --no-register: the nominal as given
    assert png.stat().st_size > 1000
    rep = json.loads(js.read_text())
    assert rep["method"] == "gn" and rep["loss"] == "cauchy" and rep["registration"] is None
    assert rep["errors"]["holdout"] is not None
    assert set(rep["extras"]) == {"marker2", "marker3", "marker4"}
    # the parameter table and the marker offsets are in the text report, not a Python repr
    assert "<GeneralResult" not in out and "marker2" in out and "Parameters" in out


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--position-only"], "--position-only applies to tables of full poses"),
        (["--sigma-rot", "1e-3"], "--sigma-rot applies to tables of full poses"),
    ],
)
def test_options_that_do_not_apply_to_marker_rows_are_refused(tmp_path, capsys, option, message):
    robot, f = _marker_table(tmp_path)
    code, _out, err = run_cli(capsys, "calibrate", robot, f, "-q", *option)
    assert code == 2 and message in err


@pytest.mark.parametrize(
    ("option", "message"),
    [(["--plane", "a=0,0,1,0"], "--plane needs plane rows"), (["--unknown-scale"], "--unknown-scale needs distance"),
     (["--frame-from-points"], "--frame-from-points needs several markers")],
)
def test_options_that_do_not_apply_to_pose_tables_are_refused(tmp_path, capsys, option, message):
    from kinchain.calibration import write_measurements

    sim = simulate(generic_6r(), 30, seed=1)
    robot = tmp_path / "nominal.toml"
    save_description(sim.nominal.to_robot(), robot)
    f = tmp_path / "poses.csv"
    write_measurements(f, sim.measurements)
    code, _out, err = run_cli(capsys, "calibrate", robot, f, "-q", *option)
    assert code == 2 and message in err


def test_units_of_a_marker_table_column_by_column_and_for_the_file(tmp_path, capsys):
    robot, f = _marker_table(tmp_path, unit="mm")
    # the file's unit
    code, out, err = run_cli(capsys, "calibrate", robot, f, "--length-unit", "mm", "--holdout", "0", "-q")
    assert code == 0, err
    # each column's own unit, as on the pose path
    cols = ",".join(f"{c}{k}={c}{k}:mm" for k in range(1, 5) for c in "xyz")
    code2, out2, err2 = run_cli(capsys, "calibrate", robot, f, "--columns", cols, "--holdout", "0", "-q")
    assert code2 == 0, err2
    assert out.split("Iterations")[1] == out2.split("Iterations")[1]
    # read as metres, the unit check stops it (no "convergence" at kilometres)
    code3, _, err3 = run_cli(capsys, "calibrate", robot, f, "-q")
    assert code3 == 2 and "--length-unit mm" in err3


def test_the_written_model_keeps_every_marker_and_evaluate_scores_them(tmp_path, capsys):
    robot, f = _marker_table(tmp_path)
    out = tmp_path / "cal.toml"
    code, _, err = run_cli(capsys, "calibrate", robot, f, "--level", "full", "-q", "-o", out)
    assert code in (0, 3), err
    assert "\nmarkers = [[" in out.read_text()
    code, text, err = run_cli(capsys, "evaluate", out, f, "--json", "-")
    assert code == 0, err
    ev = json.loads(text)
    # 40 rows, 4 markers each, all scored; noise 0.1 mm per coordinate
    assert ev["n"] == 160 and any("4 marker(s) per row scored" in n for n in ev["notes"])
    assert ev["position"]["rms"] < 3e-4
    code, text, _ = run_cli(capsys, "evaluate", out, f, "--columns", "x=x1,y=y1,z=z1", "--json", "-")
    assert json.loads(text)["position"]["rms"] < 3e-4
    # frames fitted to the markers, as calibrate --frame-from-points does (the model's tool is
    # marker 1, not that frame: only that the option is applied, with orientations scored)
    code, text, err = run_cli(capsys, "evaluate", out, f, "--frame-from-points")
    assert code == 0, err
    assert "rotation" in text


def test_evaluate_says_when_the_frame_or_the_units_look_wrong():
    from kinchain.calibration import evaluate

    sim = simulate(generic_6r(), 30, seed=2)
    m = sim.measurements
    G = se3.exp(np.array([0.0, 0.0, 2.0, 0.4, 0.0, 0.0]))
    far = Measurements(q=m.q, position=m.position @ G[:3, :3].T + G[:3, 3])
    ev = evaluate(sim.nominal, far)
    assert any("--register" in n for n in ev.notes)
    assert not any("--register" in n for n in evaluate(sim.nominal, far, register="base").notes)
    with pytest.raises(Exception, match="--length-unit mm"):
        evaluate(sim.nominal, Measurements(q=m.q, position=m.position * 1000.0))


def test_marker_tables_name_a_missing_joint_column(tmp_path):
    from kinchain.calibration import read_observations

    robot = simulate(generic_6r(), 1, seed=1).nominal
    names = list(robot.joint_names)
    f = tmp_path / "m.csv"
    f.write_text(",".join([*names[:-1], "x1", "y1", "z1", "x2", "y2", "z2"]) + "\n" + ",".join(["0"] * 11) + "\n")
    with pytest.raises(Exception, match=rf"missing joint column\(s\) \['{names[-1]}'\]"):
        read_observations(f, robot)
