"""Calibration on real data: the TIAGo motion-capture sessions in ../shared/data/tiago-mocap/
(fit on the training session, score on the validation session), read unchanged through the
command line, and the same data rigidly moved, re-exported and broken on purpose.

The pinned numbers are what kinchain computes on these two sessions (held-out position RMS of
marker 1 on the validation session, mm); the peer toolbox FIGAROH published its numbers on
other sessions, which are held out for judging and not used here.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kc_helpers import example_robots_dir, tiago_data_dir

DATA = tiago_data_dir()
TRAIN = DATA / "training_2021-11-30.csv"
VALID = DATA / "validation_2021-11-26.csv"
ROBOTS = example_robots_dir()
COLS = "x=x1,y=y1,z=z1"

pytestmark = [
    pytest.mark.skipif(not TRAIN.exists(), reason=f"real data not found at {DATA}"),
    pytest.mark.skipif(ROBOTS is None, reason="example-robot-data (test extra) is not installed"),
]

#: Held-out RMS (mm) on the validation session after fitting the training session, per level.
PINNED = {"registration": 4.436, "offsets": 4.125, "full": 4.172}


@pytest.fixture(scope="module")
def urdf() -> str:
    assert ROBOTS is not None
    return str(ROBOTS / "tiago_description" / "robots" / "tiago.urdf")


@pytest.fixture
def cli(monkeypatch):
    import kinchain.cli as c

    return c.main


def run(cli, args, capsys) -> tuple[int, str, str]:
    code = cli([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def calibrate_and_score(cli, capsys, tmp, urdf, train, valid, level, *extra, eval_extra=(), cal_extra=()):
    model = tmp / f"cal_{level}_{abs(hash((str(train), extra))) % 10**8}.toml"
    code, out, err = run(
        cli,
        ["calibrate", urdf, "--tip", "wrist_ft_tool_link", train, "--level", level, "--holdout", "0",
         "--sigma-pos", "1e-3", "-q", "-o", model, *extra, *cal_extra],
        capsys,
    )
    assert code == 0, err
    code, out, err = run(cli, ["evaluate", model, valid, "--json", "-", *extra, *eval_extra], capsys)
    assert code == 0, err
    return json.loads(out), model


@pytest.mark.parametrize("level", ["registration", "offsets", "full"])
def test_levels_on_the_real_sessions(cli, capsys, tmp_path, urdf, level):
    ev, model = calibrate_and_score(cli, capsys, tmp_path, urdf, TRAIN, VALID, level, "--columns", COLS)
    assert ev["n"] == 62
    assert ev["position"]["rms"] * 1e3 == pytest.approx(PINNED[level], abs=0.01)
    # Against an independent computation: the written model loaded as a kinchain Chain (PoE
    # route, not the DH model evaluate uses: the robot in its own frame), its tool positions
    # at the validation joints carried into the measurement frame by the file's setup fields.
    import kinchain
    from kinchain.description import load_description

    chain = kinchain.load(model)
    table = load_description(model, as_model=True)
    E, mk = np.asarray(table.measurement_frame), np.asarray(table.marker_frame)
    rows = list(csv.DictReader(VALID.open()))
    q = np.array([[float(r[n]) for n in chain.joint_names] for r in rows])
    p = np.array([[float(r[c]) for c in ("x1", "y1", "z1")] for r in rows])
    err = np.linalg.norm(p - (E @ chain.fk(q) @ mk)[:, :3, 3], axis=1)
    assert np.sqrt(np.mean(err**2)) == pytest.approx(ev["position"]["rms"], abs=1e-9)
    assert np.percentile(err, 95) == pytest.approx(ev["position"]["p95"], abs=1e-9)
    assert err.max() == pytest.approx(ev["position"]["max"], abs=1e-9)


def test_auto_level_chooses_from_training_alone(cli, capsys, tmp_path, urdf):
    # the geometric candidates (the joint-term ones are cross-validated in test_joint_terms.py;
    # on this training day they score 3.18-3.81 mm, the chosen prior x1.41 3.13 mm)
    ev, _ = calibrate_and_score(cli, capsys, tmp_path, urdf, TRAIN, VALID, "auto", "--columns", COLS,
                                cal_extra=("--compliance", "none"))
    rms = ev["position"]["rms"] * 1e3
    # better than every fixed least-squares level on the validation session
    assert rms < min(PINNED.values()) - 0.5
    assert rms == pytest.approx(3.240, abs=0.01)


def _moved(src: Path, dst: Path, T: np.ndarray) -> None:
    """`src` with every marker point moved by the rigid transform T (4x4), else unchanged."""
    rows = list(csv.reader(src.open()))
    head = rows[0]
    out = [head]
    for r in rows[1:]:
        r = list(r)
        for k in range(1, 5):
            idx = [head.index(f"{c}{k}") for c in "xyz"]
            p = np.array([float(r[i]) for i in idx])
            q = T[:3, :3] @ p + T[:3, 3]
            for i, v in zip(idx, q, strict=True):
                r[i] = repr(float(v))
        out.append(r)
    with dst.open("w", newline="") as fh:
        csv.writer(fh).writerows(out)


FRAMES = [
    ("yaw 180, 3 m away", Rotation.from_euler("z", 180, degrees=True), [3.0, -2.0, 0.5]),
    ("upside down", Rotation.from_euler("x", 180, degrees=True), [0.0, 0.0, 2.0]),
    ("random", Rotation.random(random_state=7), [-4.0, 5.0, 1.5]),
]


@pytest.mark.parametrize(("name", "rot", "shift"), FRAMES, ids=[f[0] for f in FRAMES])
def test_any_measurement_frame_gives_the_same_held_out_error(cli, capsys, tmp_path, urdf, name, rot, shift):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rot.as_matrix(), shift
    tr, va = tmp_path / "train.csv", tmp_path / "valid.csv"
    _moved(TRAIN, tr, T)
    _moved(VALID, va, T)
    for level in ("registration", "offsets", "full"):
        ev, _ = calibrate_and_score(cli, capsys, tmp_path, urdf, tr, va, level, "--columns", COLS)
        assert ev["position"]["rms"] * 1e3 == pytest.approx(PINNED[level], abs=0.01), level
    # A model fitted in the original frame scores a moved session as the original one, once the
    # measurement frame is registered on it (--register: the same closed form, equivariant).
    _, model = calibrate_and_score(cli, capsys, tmp_path, urdf, TRAIN, VALID, "full", "--columns", COLS)
    scores = []
    for f in (VALID, va):
        code, out, err = run(cli, ["evaluate", model, f, "--columns", COLS, "--register", "--json", "-"], capsys)
        assert code == 0, err
        scores.append(json.loads(out)["position"]["rms"])
    assert scores[1] == pytest.approx(scores[0], abs=1e-8)


def _export(src: Path, dst: Path, *, sep=",", bom=False, crlf=False, mm=False, deg=False, decimal_comma=False):
    """Re-export `src` as a spreadsheet would: separator, BOM, CRLF, millimetres, degrees."""
    rows = list(csv.reader(src.open()))
    head = rows[0]
    lines = [sep.join(head)]
    for r in rows[1:]:
        vals = []
        for h, v in zip(head, r, strict=True):
            x = float(v)
            if mm and (h[0] in "xyz" and h[1:].isdigit()):
                x *= 1000.0
            if mm and h == "torso_lift_joint":
                x *= 1000.0
            if deg and h.startswith("arm_"):
                x = float(np.degrees(x))
            s = repr(x)
            if decimal_comma:
                s = s.replace(".", ",")
            vals.append(s)
        lines.append(sep.join(vals))
    nl = "\r\n" if crlf else "\n"
    dst.write_bytes((("\ufeff" if bom else "") + nl.join(lines) + nl).encode("utf-8"))


EXPORTS = [
    ("BOM, CRLF", dict(bom=True, crlf=True), []),
    ("semicolon, decimal comma", dict(sep=";", decimal_comma=True), []),
    ("tab", dict(sep="\t"), []),
    ("white space", dict(sep=" "), []),
    ("mm and degrees", dict(mm=True, deg=True), ["--length-unit", "mm", "--joint-length-unit", "mm", "--angle-unit",
                                                 "deg"]),
]


@pytest.mark.parametrize(("name", "how", "opts"), EXPORTS, ids=[e[0] for e in EXPORTS])
def test_exports_read_unchanged(cli, capsys, tmp_path, urdf, name, how, opts):
    tr, va = tmp_path / "train.csv", tmp_path / "valid.csv"
    _export(TRAIN, tr, **how)
    _export(VALID, va, **how)
    ev, _ = calibrate_and_score(cli, capsys, tmp_path, urdf, tr, va, "offsets", "--columns", COLS, *opts)
    assert ev["position"]["rms"] * 1e3 == pytest.approx(PINNED["offsets"], abs=0.01)


def test_the_report_states_columns_units_and_the_frame(cli, capsys, tmp_path, urdf):
    code, out, err = run(
        cli,
        ["calibrate", urdf, "--tip", "wrist_ft_tool_link", TRAIN, "--columns", COLS + ",sigma_pos=marker_std_mm:mm",
         "--level", "offsets", "--holdout", "0"],
        capsys,
    )
    assert code == 0, err
    assert "columns not used: x2, y2, z2, x3" in out and "t_start_robot" in out
    assert "x1 x [m]" in out and "marker_std_mm sigma_pos [mm]" in out and "arm_1_joint [rad]" in out
    assert "measurement frame (closed-form registration" in out
    # marker_std_mm (0.1-0.5 mm) is far below the real residual (mm): said, not hidden
    assert "times the stated measurement noise" in err


@pytest.mark.parametrize(
    ("how", "opts", "message"),
    [
        (dict(mm=True), [], "millimetres? --length-unit mm"),
        (dict(deg=True), [], "look like degrees: --angle-unit deg"),
    ],
    ids=["mm read as m", "degrees read as rad"],
)
def test_unit_mistakes_stop_with_one_line(cli, capsys, tmp_path, urdf, how, opts, message):
    tr = tmp_path / "train.csv"
    _export(TRAIN, tr, **how)
    code, out, err = run(cli, ["calibrate", urdf, "--tip", "wrist_ft_tool_link", tr, "--columns", COLS, "-q"], capsys)
    assert code == 2 and message in err and err.count("\n") == 1 and not out


def test_too_few_poses_and_duplicates(cli, capsys, tmp_path, urdf):
    rows = TRAIN.read_text().splitlines()
    few = tmp_path / "few.csv"
    few.write_text("\n".join(rows[:6]) + "\n")
    code, _, err = run(cli, ["calibrate", urdf, "--tip", "wrist_ft_tool_link", few, "--columns", COLS, "-q",
                             "--holdout", "0"], capsys)
    assert code == 2 and "5 poses give 15 equations for the 33 parameters" in err and "at least 12 poses" in err
    code, _, err = run(cli, ["calibrate", urdf, "--tip", "wrist_ft_tool_link", few, "--columns", COLS, "-q",
                             "--holdout", "0", "--level", "registration"], capsys)
    assert code == 0, err
    dup = tmp_path / "dup.csv"
    dup.write_text("\n".join([*rows, rows[5]]) + "\n")
    code, _, err = run(cli, ["calibrate", urdf, "--tip", "wrist_ft_tool_link", dup, "--columns", COLS, "-q"], capsys)
    assert code == 2 and "repeat an earlier row exactly (lines 39)" in err


def test_not_converged_has_its_own_exit_status(cli, capsys, tmp_path, urdf):
    code, _, err = run(cli, ["calibrate", urdf, "--tip", "wrist_ft_tool_link", TRAIN, "--columns", COLS, "-q",
                             "--max-iter", "1"], capsys)
    assert code == 3 and "did NOT converge" in err


def test_python_reader_takes_the_same_mapping(urdf):
    import kinchain
    from kinchain.calibration import read_measurements

    chain = kinchain.load(urdf, tip="wrist_ft_tool_link")
    m = read_measurements(TRAIN, chain, columns={"x": "x2", "y": "y2", "z": "z2"})
    assert m.n_poses == 37 and m.q.shape == (37, 8)
    assert "x1" in m.unused_columns and "x2" not in m.unused_columns
    with open(TRAIN) as fh:
        first = next(csv.DictReader(fh))
    assert m.position[0, 0] == float(first["x2"]) and m.q[0, 0] == float(first["torso_lift_joint"])


def test_the_prior_helps_with_few_poses_and_costs_nothing_with_many():
    """bench/study_calibration.py in small: the Panda, tool positions with noise and an
    unmodelled backlash on joint 2, MAP (default prior) against least squares."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from study_calibration import held_out, measure

    import kinchain.robots
    from kinchain.calibration import calibrate, perturb
    from kinchain.calibration.model import as_model
    from kinchain.calibration.simulate import random_configurations

    nominal = as_model(kinchain.robots.panda())
    for n, bound in ((12, 0.9), (80, 1.01)):
        ls_err, map_err = [], []
        for seed in range(2):
            rng = np.random.default_rng(1000 * seed + n)
            true, _ = perturb(nominal, seed=seed)
            q = random_configurations(nominal, n, rng, margin=0.05)
            meas = measure(true, q, rng)
            qh = random_configurations(nominal, 300, rng, margin=0.05)
            ls_err.append(held_out(true, calibrate(nominal, meas, checks=False).model, qh))
            map_err.append(held_out(true, calibrate(nominal, meas, prior="default", checks=False).model, qh))
        # few poses: at least 10 % better; many: no worse than 1 %
        assert np.mean(map_err) < bound * np.mean(ls_err), (n, map_err, ls_err)


def test_evaluate_shows_the_predicted_error_beside_the_measured(cli, capsys, tmp_path, urdf):
    model, report = tmp_path / "cal.toml", tmp_path / "cal.json"
    code, _, err = run(cli, ["calibrate", urdf, "--tip", "wrist_ft_tool_link", TRAIN, "--columns", COLS, "--prior",
                             "1.414", "--level", "full", "--holdout", "0", "--sigma-pos", "1e-3", "-q", "-o", model,
                             "--json", report],
                       capsys)
    assert code == 0, err
    code, out, err = run(cli, ["evaluate", model, VALID, "--columns", COLS, "--covariance", report, "--json", "-"],
                         capsys)
    assert code == 0, err
    ev = json.loads(out)
    assert ev["position"]["rms"] * 1e3 == pytest.approx(3.240, abs=0.01)
    # the model's own predicted error is well below the measured one: the rest is what geometry
    # does not explain (backlash, see the data's README)
    assert 0.3e-3 < ev["predicted_position_rms"] < ev["position"]["rms"]
    assert all("predicted_position_rms" in row for row in ev["rows"])
    code, _, err = run(cli, ["evaluate", model, VALID, "--columns", COLS, "--covariance", VALID], capsys)
    assert code == 2 and "not a `kinchain calibrate --json` report" in err
