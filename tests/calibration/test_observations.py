"""Several markers, distances, planes and fixed points: analytic Φ against finite
differences, exact recovery from noise-free data, identifiable counts against an independent
(finite-difference) rank, and the real four-marker TIAGo data."""

from __future__ import annotations

import numpy as np
import pytest
from calib_robots import generic_6r

from kinchain.calibration import simulate
from kinchain.calibration.blocks import blocks_of
from kinchain.calibration.general import calibrate_observations
from kinchain.calibration.observations import Observations, PlaneRows, PointRows
from kinchain.calibration.problem import Problem
from kinchain.calibration.simulate import random_configurations, simulate_observations
from kinchain.calibration.solver import _registration

MARKERS = np.array([[0, 0, 0], [0.08, 0.0, 0.02], [0.0, 0.07, 0.01], [-0.05, -0.04, 0.03]])
# Six datum faces of different normals (three leave a family of exact solutions on this arm);
# the plane is nᵀ p = c in the measurement frame, n need not be unit.
PLANES = {
    "floor": ([0, 0, 1.0], 0.05), "wall": ([1.0, 0, 0], 0.45), "side": ([0, 1.0, 0.2], 0.3),
    "d": ([0.5, 0.5, 0.7], 0.5), "e": ([-1, 0.3, 0.1], 0.2), "f": ([0.2, -1, 0.5], 0.25),
}
FIXED = {"s1": [0.4, 0.1, 0.3], "s2": [0.3, -0.3, 0.4]}


def truth():
    sim = simulate(generic_6r(), 1, seed=5)
    true = sim.true_model.replace(base=sim.true_model.base)
    return sim.nominal, true


def kinds_obs(true, kind):
    if kind == "points":
        return simulate_observations(true, points=40, markers=MARKERS, seed=1)
    if kind == "distances":
        return simulate_observations(true, distances=150, seed=2)
    if kind == "distances, unknown scale":
        return simulate_observations(true, distances=150, unknown_scale=1.3, seed=2)
    if kind == "planes":
        return simulate_observations(true, planes=PLANES, plane_contacts=30, seed=3)
    if kind == "fixed":
        return simulate_observations(true, fixed_points=FIXED, fixed_contacts=25, seed=4)
    # mixed: points of one marker, distances, planes and fixed points together
    parts = [
        simulate_observations(true, points=15, seed=5),
        simulate_observations(true, distances=30, seed=6),
        simulate_observations(true, planes=PLANES, plane_contacts=5, seed=7),
        simulate_observations(true, fixed_points=FIXED, fixed_contacts=10, seed=8),
    ]
    return Observations(points=parts[0].points, distances=parts[1].distances, planes=parts[2].planes,
                        fixed=parts[3].fixed)


def start(nominal, obs):
    """The one pipeline's problem, its registered start model and the blocks' first unknowns."""
    blocks = blocks_of(obs)
    pr = Problem(nominal, blocks)
    reg = _registration(nominal, blocks, [])
    m = nominal if reg is None else reg.model
    return pr, m, pr.initial_states(m)


def stacked(pr, m, st):
    s = pr.evaluate(m, st)
    return s.e, s.A, s.w


KINDS = ["points", "distances", "distances, unknown scale", "planes", "fixed", "mixed"]


def with_known_planes(obs, planes=PLANES):
    if obs.planes is None:
        return obs
    pl = obs.planes
    return Observations(points=obs.points, distances=obs.distances, fixed=obs.fixed,
                        planes=PlaneRows(q=pl.q, plane=pl.plane, known=planes))


@pytest.mark.parametrize("kind", KINDS)
def test_analytic_rows_match_finite_differences(kind):
    nominal, true = truth()
    obs = kinds_obs(true, kind)
    pr, m, st = start(nominal, obs)
    # move away from the start so that no column is degenerate by symmetry
    rng = np.random.default_rng(0)
    names = pr.names
    m, st = pr.updated(m, st, rng.normal(0, 1e-3, len(names)))
    _e, A, _ = stacked(pr, m, st)
    h = 1e-7
    fd = np.empty_like(A)
    for j in range(len(names)):
        d = np.zeros(len(names))
        d[j] = h
        ep = stacked(pr, *pr.updated(m, st, d))[0]
        em = stacked(pr, *pr.updated(m, st, -d))[0]
        fd[:, j] = -(ep - em) / (2 * h)
    np.testing.assert_allclose(A, fd, atol=1e-6)


def aligned_error(a: np.ndarray, b: np.ndarray, scale: bool = False) -> float:
    """Largest distance between point sets a and b after the best rigid (or, with `scale`,
    similarity: Umeyama 1991) alignment of a onto b."""
    from kinchain.calibration.registration import _kabsch

    s = 1.0
    if scale:
        s = np.sqrt(np.sum((b - b.mean(0)) ** 2) / np.sum((a - a.mean(0)) ** 2))
    R, t = _kabsch(a * s, b)
    return float(np.abs(a * s @ R.T + t - b).max())


@pytest.mark.parametrize("kind", KINDS)
def test_exact_recovery_from_noise_free_data(kind):
    nominal, true = truth()
    obs = kinds_obs(true, kind)
    if kind in ("planes", "mixed"):
        obs = with_known_planes(obs)
    res = calibrate_observations(nominal, obs)
    assert res.converged, res.reason
    q = random_configurations(nominal, 200, np.random.default_rng(9), margin=0.05)
    p_true, p_cal = true.fk(q)[:, :3, 3], res.model.fk(q)[:, :3, 3]
    if kind in ("points", "planes", "mixed"):
        # the measurement frame is seen (points, known planes): the same tool positions
        assert np.abs(p_cal - p_true).max() < 1e-9
    elif kind == "distances, unknown scale":
        # a ballbar of unknown length: at a perfect fit the scale and the arm's size trade off
        # exactly, so the geometry is recovered up to a rigid motion and a scale
        assert max(v["after"] for v in res.errors.values()) < 1e-9
        assert aligned_error(p_cal, p_true, scale=True) < 1e-9
    elif kind == "fixed":
        # unknown sockets see neither the base nor a length: the same up to a rigid motion and a
        # scale (a known length, such as a marker point, fixes it: see "mixed")
        assert aligned_error(p_cal, p_true, scale=True) < 1e-9
    else:
        # distances do not see the base: the same up to a rigid motion
        assert aligned_error(p_cal, p_true) < 1e-9
    if kind == "points":
        # every marker where the true one is, at held-out poses (its offset is in the tool frame,
        # whose orientation the offsets absorb)
        T_cal, T_true = res.model.fk(q), true.fk(q)
        for k in (2, 3, 4):
            u = np.asarray(res.extras[f"marker{k}"])
            m_cal = T_cal[:, :3, :3] @ u + T_cal[:, :3, 3]
            m_true = T_true[:, :3, :3] @ MARKERS[k - 1] + T_true[:, :3, 3]
            assert np.abs(m_cal - m_true).max() < 1e-9



def fd_rank(nominal, obs, held) -> int:
    """Numerical rank of the finite-difference Jacobian over the parameters not held."""
    pr, m, st = start(nominal, obs)
    names = pr.names
    _, _, w = stacked(pr, m, st)
    cols = []
    for j, nm in enumerate(names):
        if nm in held:
            continue
        d = np.zeros(len(names))
        d[j] = 1e-6
        ep = stacked(pr, *pr.updated(m, st, d))[0]
        em = stacked(pr, *pr.updated(m, st, -d))[0]
        cols.append((ep - em) * w / 2e-6)
    C = np.array(cols).T
    norms = np.linalg.norm(C, axis=0)
    # a column that finite differences see as rounding noise (a rigid motion of the data) is 0
    C = C[:, norms > 1e-6 * norms.max()] / norms[norms > 1e-6 * norms.max()]
    s = np.linalg.svd(C, compute_uv=False)
    return int(np.sum(s > 1e-5 * s[0]))


@pytest.mark.parametrize("kind", KINDS)
def test_identifiable_counts_match_an_independent_rank(kind):
    nominal, true = truth()
    obs = kinds_obs(true, kind)
    res = calibrate_observations(nominal, obs, max_iter=0)
    idf = res.identifiability
    held = set(idf.fixed_by_model) | set(idf.fixed_by_user)
    assert idf.n_identifiable == idf.rank == fd_rank(nominal, obs, held)


def test_what_each_type_identifies():
    nominal, true = truth()
    n = {k: calibrate_observations(nominal, kinds_obs(true, k), max_iter=0).identifiability for k in KINDS}
    # generic 6R: 4R + 2P + 6 = 30 from full poses; one point per row: 27 (no tool orientation)
    one = calibrate_observations(nominal, simulate_observations(true, points=40, seed=1), max_iter=0)
    assert one.identifiability.n_identifiable == 27
    # four markers: the 27 and the 9 marker offsets (the tool orientation goes into them)
    assert n["points"].n_identifiable == 27 + 9
    # distances cannot identify the base (held) and see less of the rest
    assert all(nm.startswith("base.") for nm in n["distances"].fixed_by_model if nm.startswith("base"))
    assert n["distances"].n_identifiable < 27 - 3
    # a plane fixes one direction per contact, a point three: from the same 30 configurations
    # on each plane, the known planes identify fewer model parameters than points would
    model_names = set(nominal.param_names())
    on_planes = with_known_planes(kinds_obs(true, "planes"))
    pl = calibrate_observations(nominal, on_planes, max_iter=0).identifiability
    q_pl = on_planes.planes.q
    as_points = Observations(points=PointRows(q=q_pl, points=true.fk(q_pl)[:, None, :3, 3]))
    pt = calibrate_observations(nominal, as_points, max_iter=0).identifiability
    assert len(model_names & set(pl.identifiable)) <= len(model_names & set(pt.identifiable)) == 27
    # unknown planes and sockets trade with the base: the analysis says which are dropped
    assert any(nm.startswith("plane") for nm in n["planes"].unidentifiable) or any(
        nm.startswith("base.") for nm in n["planes"].unidentifiable
    )


def test_four_markers_beat_marker_one_on_the_real_data():
    import csv

    import kinchain
    from kc_helpers import tiago_files
    from kinchain.calibration import Measurements, calibrate, evaluate

    urdf, data = tiago_files()
    chain = kinchain.load(urdf, tip="wrist_ft_tool_link")

    def load(name):
        rows = list(csv.DictReader((data / name).open()))
        q = np.array([[float(r[j]) for j in chain.joint_names] for r in rows])
        P = np.array([[[float(r[f"{c}{k}"]) for c in "xyz"] for k in range(1, 5)] for r in rows])
        return q, P

    qt, Pt = load("training_2021-11-30.csv")
    qv, Pv = load("validation_2021-11-26.csv")
    valid = Measurements(q=qv, position=Pv[:, 0])
    for level in ("registration", "offsets", "full"):
        four = calibrate_observations(chain, Observations(points=PointRows(q=qt, points=Pt, sigma=1e-3)), level=level)
        one = calibrate(chain, Measurements(q=qt, position=Pt[:, 0]), level=level, sigma_pos=1e-3)
        e4 = evaluate(four.model, valid).position["rms"]
        e1 = evaluate(one.model, valid).position["rms"]
        assert e4 < e1, (level, e4, e1)


def _write_mixed(path, obs, names):
    """A mixed observation table as a user would write it (type, pair, plane, group columns)."""
    head = [*names, "type", "x1", "y1", "z1", "pair", "distance", "plane", "group"]
    lines = [",".join(head)]

    def row(q, typ, p=("", "", ""), pair="", dist="", plane="", group=""):
        vals = [repr(float(v)) for v in q] + [typ, *[v if isinstance(v, str) else repr(float(v)) for v in p]]
        return ",".join([*vals, pair, dist, plane, group])

    pr = obs.points
    for i in range(len(pr.q)):
        lines.append(row(pr.q[i], "point", pr.points[i, 0]))
    dr = obs.distances
    for j in range(len(dr.distance)):
        lines.append(row(dr.q_a[j], "distance", pair=f"p{j}", dist=repr(float(dr.distance[j]))))
        lines.append(row(dr.q_b[j], "distance", pair=f"p{j}"))
    for i, pid in enumerate(obs.planes.plane):
        lines.append(row(obs.planes.q[i], "plane", plane=pid))
    for i, g in enumerate(obs.fixed.group):
        lines.append(row(obs.fixed.q[i], "fixed", group=g))
    path.write_text("\n".join(lines) + "\n")


def test_mixed_file_through_the_command_line(tmp_path, capsys):
    import kinchain
    from kinchain.cli import main
    from kinchain.description import save_description

    nominal, true = truth()
    obs = kinds_obs(true, "mixed")
    robot = tmp_path / "nominal.toml"
    save_description(nominal.to_robot(), robot)
    f = tmp_path / "mixed.csv"
    _write_mixed(f, obs, nominal.joint_names)
    # simulated in the robot's own frame, of its own tool point: the base and tool corrections
    # are the robot's geometry (by default they are the measurement setup's, kept apart)
    args = ["calibrate", robot, f, "-q", "-o", tmp_path / "cal.toml", "--measurement-frame-is-root", "--marker-is-tip"]
    for pid, (n, c) in PLANES.items():
        args += ["--plane", f"{pid}={n[0]},{n[1]},{n[2]},{c}"]
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "points, distances, planes, fixed" in out
    cal = kinchain.load(tmp_path / "cal.toml")
    q = random_configurations(nominal, 100, np.random.default_rng(3), margin=0.05)
    assert np.abs(cal.fk(q)[:, :3, 3] - true.fk(q)[:, :3, 3]).max() < 1e-6
    # a bad row is reported with its line
    f.write_text(f.read_text().replace("\nx", "\n") + ",".join(["0"] * 6) + ",cube,,,,,,,\n")
    assert main(["calibrate", str(robot), str(f), "-q"]) == 2
    assert "type 'cube'" in capsys.readouterr().err


def test_real_four_marker_file_read_unchanged(tmp_path, capsys):
    import json

    from kc_helpers import tiago_files
    from kinchain.cli import main

    urdf, data = tiago_files()
    model = tmp_path / "four.toml"
    code = main([str(a) for a in ["calibrate", urdf, "--tip", "wrist_ft_tool_link", data / "training_2021-11-30.csv",
                                  "--level", "offsets", "--sigma-pos", "1e-3", "--holdout", "0", "-q", "-o", model]])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "37 rows fitted, 0 held out; points" in out
    code = main([str(a) for a in ["evaluate", model, data / "validation_2021-11-26.csv", "--columns", "x=x1,y=y1,z=z1",
                                  "--json", "-"]])
    ev = json.loads(capsys.readouterr().out)
    assert ev["position"]["rms"] * 1e3 < 4.125 - 0.1  # marker 1 alone at this level: 4.125 mm


def test_planning_chooses_better_observations_than_random():
    from kinchain.calibration.blocks import data_subset
    from kinchain.calibration.general import plan_observations

    nominal, true = truth()
    cand = with_known_planes(kinds_obs(true, "mixed"))
    plan = plan_observations(nominal, cand, 25)
    assert plan.n_rows == 25

    def o1(obs):
        res = calibrate_observations(nominal, obs, max_iter=0)
        return res.identifiability.indices["O1"], res.identifiability.n_identifiable

    rng = np.random.default_rng(0)
    o_plan, n_plan = o1(plan)
    for _ in range(3):
        # a random choice of 25 units over the same types
        parts = {}
        left = 25
        for kind in ("points", "distances", "planes", "fixed"):
            part = getattr(cand, kind)
            n = len(part.distance) if kind == "distances" else len(part.q)
            take = min(n, left if kind == "fixed" else 6)
            left -= take
            sub = data_subset(Observations(**{kind: part}), np.sort(rng.choice(n, take, replace=False)))
            parts[kind] = getattr(sub, kind)
        o_rand, n_rand = o1(Observations(**parts))
        assert n_plan >= n_rand and o_plan > o_rand


def test_prior_and_auto_on_marker_rows():
    from kinchain.calibration.general import select_observations

    nominal, true = truth()
    obs = simulate_observations(true, points=25, markers=MARKERS, sigma=1e-4, seed=11)
    res = calibrate_observations(nominal, obs, prior="default")
    assert res.converged
    sel = select_observations(nominal, obs, k=3, repeats=1,
                              candidates=[{"level": "offsets"}, {"level": "full"}, {"level": "full", "prior": 1.0}])
    assert [row["label"] for row in sel.table] == ["offsets", "full", "full, prior x1"]
    assert sel.choice["level"] == "full"  # noise-free enough: the offsets alone cannot fit the truth
    # the same model choice serves every type (here distances: offsets or full by cross-validation)
    sel = select_observations(nominal, kinds_obs(true, "distances"), k=3, repeats=1,
                              candidates=[{"level": "offsets"}, {"level": "full"}])
    assert sel.choice["level"] == "full" and all(np.isfinite(r["cv_pos_rms"]) for r in sel.table)


def test_four_real_markers_with_the_prior(tmp_path, capsys):
    import json

    from kc_helpers import tiago_files
    from kinchain.cli import main

    urdf, data = tiago_files()
    model = tmp_path / "four.toml"
    code = main([str(a) for a in ["calibrate", urdf, "--tip",
                                  "wrist_ft_tool_link", data / "training_2021-11-30.csv", "--level", "full", "--prior",
                                  "1", "--sigma-pos", "1e-3", "--holdout", "0", "-q", "-o", model]])
    assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    main([str(a) for a in ["evaluate", model, data / "validation_2021-11-26.csv", "--columns", "x=x1,y=y1,z=z1",
                           "--json", "-"]])
    ev = json.loads(capsys.readouterr().out)
    assert ev["position"]["rms"] * 1e3 == pytest.approx(3.062, abs=0.01)
