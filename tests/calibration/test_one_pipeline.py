"""One reader, one simulation, one pipeline (issue 21): every table type is read by
`read_table`, simulated by the blocks' own `simulated`, and every ``calibrate`` option is
applied to every table type or refused with the reason."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from calib_robots import generic_6r

from kc_helpers import run_cli
from kinchain.calibration import (
    MeasurementError,
    Measurements,
    Observations,
    calibrate,
    parse_table,
    read_measurements,
    read_observations,
    read_table,
    simulate,
)
from kinchain.calibration.blocks import blocks_of
from kinchain.calibration.simulate import simulate_data, simulate_observations
from kinchain.description import save_description
from kinchain.lie import se3

MARKERS = np.array([[0, 0, 0], [0.08, 0.0, 0.02], [0.0, 0.07, 0.01], [-0.05, -0.04, 0.03]])
PLANES = {
    "floor": ([0, 0, 1.0], 0.05), "wall": ([1.0, 0, 0], 0.45), "side": ([0, 1.0, 0.2], 0.3),
    "d": ([0.5, 0.5, 0.7], 0.5), "e": ([-1, 0.3, 0.1], 0.2), "f": ([0.2, -1, 0.5], 0.25),
}
FIXED = {"s1": [0.4, 0.1, 0.3], "s2": [0.3, -0.3, 0.4], "s3": [-0.2, 0.35, 0.25]}


def truth():
    sim = simulate(generic_6r(), 1, seed=5)
    return sim.nominal, sim.true_model


# ------------------------------------------------------------------------------ tables as files
def _table_text(data, names, scale=1.0):
    """CSV text of `data` (Measurements or Observations), lengths × `scale` (1000: mm)."""
    f = lambda v: repr(float(v))  # noqa: E731
    if isinstance(data, Measurements):
        from kinchain.lie.coords import quat_from_matrix

        quat = None if data.rotation is None else quat_from_matrix(data.rotation)
        head = [*names, "x", "y", "z", *(["qw", "qx", "qy", "qz"] if quat is not None else [])]
        rows = [[*map(f, q), *(f(v * scale) for v in p), *([] if quat is None else map(f, quat[i]))]
                for i, (q, p) in enumerate(zip(data.q, data.position, strict=True))]
        return ",".join(head) + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    head = [*names, "type", "pair", "distance", "plane", "group", "sigma_pos"]
    K = data.points.k if data.points is not None else 0
    head += [f"{c}{k}" for k in range(1, K + 1) for c in "xyz"]
    rows = []
    blank = [""] * (3 * K)

    def row(q, typ, pair="", dist="", plane="", group="", pts=None):
        return [*map(f, q), typ, pair, dist, plane, group, f(1e-4 * scale), *(pts if pts is not None else blank)]

    if data.points is not None:
        for q, P in zip(data.points.q, data.points.points, strict=True):
            rows.append(row(q, "point", pts=[f(v * scale) for v in P.reshape(-1)]))
    if data.distances is not None:
        d = data.distances
        for i in range(len(d.distance)):
            rows.append(row(d.q_a[i], "distance", pair=f"p{i}", dist=f(d.distance[i] * scale)))
            rows.append(row(d.q_b[i], "distance", pair=f"p{i}"))
    if data.planes is not None:
        for q, pid in zip(data.planes.q, data.planes.plane, strict=True):
            rows.append(row(q, "plane", plane=pid))
    if data.fixed is not None:
        for q, g in zip(data.fixed.q, data.fixed.group, strict=True):
            rows.append(row(q, "fixed", group=g))
    return ",".join(head) + "\n" + "\n".join(",".join(r) for r in rows) + "\n"


def _data(kind, true):
    if kind == "poses":
        q = simulate(generic_6r(), 30, seed=1).measurements.q
        from kinchain.calibration.simulate import simulate_measurements

        return simulate_measurements(true, q, sigma_pos=1e-5, sigma_rot=1e-5)
    if kind == "markers":
        return simulate_observations(true, points=30, markers=MARKERS, sigma=1e-5, seed=2)
    if kind == "distances":
        return simulate_observations(true, distances=60, sigma=1e-5, seed=2)
    if kind == "planes":
        return simulate_observations(true, planes=PLANES, plane_contacts=14, sigma=1e-5, seed=3)
    return simulate_observations(true, fixed_points=FIXED, fixed_contacts=12, sigma=1e-5, seed=4)


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    """Each table type as a CSV file (in m and in mm) with the nominal robot's description."""
    tmp = tmp_path_factory.mktemp("tables")
    nominal, true = truth()
    robot = tmp / "nominal.toml"
    save_description(nominal.to_robot(), robot)
    out = {}
    for kind in ("poses", "markers", "distances", "planes", "fixed"):
        data = _data(kind, true)
        f = tmp / f"{kind}.csv"
        f.write_text(_table_text(data, nominal.joint_names))
        mm = tmp / f"{kind}_mm.csv"
        mm.write_text(_table_text(data, nominal.joint_names, 1000.0))
        out[kind] = (f, mm, data)
    return robot, out


KINDS = ("poses", "markers", "distances", "planes", "fixed")

#: option -> the table kinds it applies to (None: all), and what the JSON report then says
OPTIONS = {
    "--loss cauchy": (None, lambda r: r["loss"] == "cauchy"),
    "--method gn": (None, lambda r: r["method"] == "gn"),
    "--no-register": (None, lambda r: r["registration"] is None),
    "--holdout 0.25": (None, lambda r: r["errors"]["holdout"] is not None),
    "--level offsets": (None, lambda r: r["level"] == "offsets"),
    "--prior default": (None, lambda r: bool(r["prior"])),
    "--fix theta2": (None, lambda r: _status(r, "theta2") == "fixed by user"),
    "--sigma-pos 2e-5": (None, lambda r: True),
    "--max-iter 0": (None, lambda r: r["iterations"] == 0),
    "--position-only": (("poses",), lambda r: r["identifiability"]["components_per_pose"] == 3),
    "--sigma-rot 2e-5": (("poses",), lambda r: True),
    "--plane floor=0,0,1,0.05": (("planes",), lambda r: "planefloor" not in r["extras"]),
    "--fixed-point s1=0.4,0.1,0.3": (("fixed",), lambda r: "points1" not in r["extras"]),
    "--unknown-scale": (("distances",), lambda r: "distance.scale" in r["extras"]),
    "--frame-from-points": (("markers",), lambda r: r["identifiability"]["components_per_pose"] == 6),
}


def _status(rep, name):
    return next(p["status"] for p in rep["parameters"] if p["name"] == name)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("option", list(OPTIONS))
def test_every_option_is_applied_to_every_table_or_refused(tables, capsys, tmp_path, kind, option):
    robot, files = tables
    f = files[kind][0]
    applies, check = OPTIONS[option]
    js = tmp_path / "r.json"
    code, _out, err = run_cli(capsys, "calibrate", robot, f, *option.split(), "--level", "full", "-q", "--json", js,
                             *(["--level", "offsets"] if option == "--level offsets" else []))
    if applies is None or kind in applies:
        assert code in (0, 3), err  # 3: not converged (--max-iter 0)
        rep = json.loads(js.read_text())
        assert check(rep), (option, kind)
    else:
        flag = option.split()[0]
        assert code == 2 and err.count("\n") == 1 and flag in err, err
        assert not js.exists()


@pytest.mark.parametrize("kind", KINDS)
def test_plot_is_drawn_for_every_table(tables, capsys, tmp_path, kind):
    pytest.importorskip("matplotlib")
    robot, files = tables
    png = tmp_path / "fit.png"
    code, _out, err = run_cli(capsys, "calibrate", robot, files[kind][0], "--level", "offsets", "-q", "--plot", png)
    assert code in (0, 3), err
    assert png.stat().st_size > 1000


@pytest.mark.parametrize("kind", KINDS)
def test_units_are_the_same_on_every_path(tables, capsys, kind):
    """A file in mm read with --length-unit mm, or with each length column's own :mm, is
    the file in m."""
    robot, files = tables
    f, mm, _ = files[kind]
    base = run_cli(capsys, "calibrate", robot, f, "--level", "offsets", "-q", "--json", "-")
    file_unit = run_cli(capsys, "calibrate", robot, mm, "--level", "offsets", "-q", "--json", "-",
                        "--length-unit", "mm")
    assert base[0] in (0, 3) and file_unit[0] == base[0], file_unit[2]
    a, b = json.loads(base[1]), json.loads(file_unit[1])
    np.testing.assert_allclose(_estimates(a), _estimates(b), atol=1e-9)
    head = mm.read_text().splitlines()[0].split(",")
    lengths = [h for h in head if h in ("x", "y", "z", "distance", "sigma_pos") or (h[:1] in "xyz" and h[1:].isdigit())]
    cols = ",".join(f"{h}={h}:mm" for h in lengths)
    per_col = run_cli(capsys, "calibrate", robot, mm, "--level", "offsets", "-q", "--json", "-", "--columns", cols)
    assert per_col[0] == base[0], per_col[2]
    c = json.loads(per_col[1])
    np.testing.assert_allclose(_estimates(a), _estimates(c), atol=1e-9)


def _estimates(rep):
    return [np.nan if p["estimate"] is None else p["estimate"] for p in rep["parameters"]]


# ------------------------------------------------------------------------------ the reader
def test_one_reader_for_every_table(tables):
    _robot, files = tables
    nominal, _ = truth()
    for kind, (f, _mm, data) in files.items():
        got = read_table(f, nominal)
        assert isinstance(got, Measurements if kind == "poses" else Observations)
        assert got.separator == "comma" and got.source == str(f)
        if kind != "poses":
            assert got.kinds == data.kinds
            # the column map and units are recorded as for pose tables
            assert all(u.startswith("[") for u in got.units.values())
    # parse_table is the same reader on text
    f = files["markers"][0]
    a, b = read_table(f, nominal), parse_table(f.read_text(), str(f), nominal)
    np.testing.assert_array_equal(a.points.points, b.points.points)
    np.testing.assert_array_equal(a.points.lines, b.points.lines)


def test_pose_and_observation_views_of_the_reader(tables):
    _robot, files = tables
    nominal, _ = truth()
    with pytest.raises(MeasurementError, match=r"observation table .*read_table or read_observations"):
        read_measurements(files["markers"][0], nominal)
    # a position table as observations: marker-1 point rows with the same numbers
    from kinchain.calibration.simulate import simulate_measurements

    m = simulate_measurements(truth()[1], np.zeros((4, 6)) + 0.3, position_only=True)
    text = _table_text(m, nominal.joint_names)
    obs = read_observations(_write(text), nominal)
    np.testing.assert_array_equal(obs.points.points[:, 0], m.position)
    with pytest.raises(MeasurementError, match="full poses"):
        read_observations(files["poses"][0], nominal)


_N = [0]


def _write(text, name="t.csv"):
    import tempfile
    from pathlib import Path

    _N[0] += 1
    p = Path(tempfile.mkdtemp()) / f"{_N[0]}{name}"
    p.write_text(text)
    return p


J = "q1,q2,q3,q4,q5,q6"
Z = "0,0,0,0,0,0"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        # pose-only quantities on an observation table are refused, never dropped
        (f"{J},type,x1,y1,z1,qw,qx,qy,qz\n{Z},point,1,2,3,1,0,0,0\n",
         r"\['qw', 'qx', 'qy', 'qz'\] belong to a table of poses"),
        (f"{J},x1,y1,z1,x2,y2,z2,pose_id\n{Z},1,2,3,1,2,3,a\n", r"\['pose_id'\] belong to a table of poses"),
        # every bad row named with its line
        (f"{J},x1,y1,z1,x2,y2,z2\n{Z},1,2,3,1,,3\n", "line 2: marker 2 has some but not all"),
        (f"{J},x1,y1,z1,x2,y2,z2\n{Z},,,,,,\n", "line 2: the row sees no marker"),
        (f"{J},type,pair,distance\n{Z},distance,a,0.5\n{Z},distance,a,0.6\n",
         "line 3: pair 'a': its rows give different"),
        (f"{J},type,pair,distance\n{Z},distance,a,\n{Z},distance,a,\n", "line 2: pair 'a': neither row gives"),
        (f"{J},type,plane\n{Z},plane,\n", "line 2: column 'plane': empty"),
        (f"{J},type,group,sigma_pos\n{Z},fixed,g,-1\n",
         "line 2: column 'sigma_pos': expected a standard deviation > 0"),
        (f"{J},type,x1,y1,z1\n{Z},bogus,1,2,3\n", "line 2: type 'bogus'"),
        (f"{J},x1,y1,z1,x2,y2,z2\n{Z},1,2,3,1,x,3\n", "line 2: column 'y2': not a number"),
        (f"{J},type,x,y,z,x1,y1,z1\n{Z},point,1,2,3,1,2,3\n", "both x, y, z and x1, y1, z1"),
    ],
)
def test_observation_tables_refuse_what_they_cannot_read(text, needle):
    with pytest.raises(MeasurementError, match=needle):
        read_table(_write(text), n_joints=6)


def test_sigma_pos_serves_every_marker_and_every_row_type():
    text = (f"{J},type,pair,distance,plane,group,sigma_pos,sigma_pos2,x1,y1,z1,x2,y2,z2\n"
            f"{Z},point,,,,,2,3,1,2,3,1,2,3\n"
            f"{Z},distance,a,500,,,4,,,,,,,\n{Z},distance,a,,,,,,,,,,,\n"
            f"{Z},plane,,,P,,5,,,,,,,\n{Z},fixed,,,,G,,,,,,,,\n")
    obs = read_table(_write(text), n_joints=6, length_unit="mm", sigma=7e-3)
    np.testing.assert_allclose(obs.points.sigma, [[2e-3, 3e-3]])
    np.testing.assert_allclose(obs.distances.sigma, [4e-3])
    np.testing.assert_allclose(obs.distances.distance, [0.5])
    np.testing.assert_allclose(obs.planes.sigma, [5e-3])
    np.testing.assert_allclose(obs.fixed.sigma, [7e-3])  # no σ of its own: the default


def test_a_pose_table_with_an_export_s_own_columns_stays_a_pose_table():
    m = read_table(_write(f"{J},x,y,z,group,distance,plane\n{Z},1,2,3,left,far,A\n"), n_joints=6)
    assert isinstance(m, Measurements) and m.unused_columns == ("group", "distance", "plane")
    with pytest.raises(MeasurementError, match="only an observation table"):
        read_table(_write(f"{J},x,y,z,g\n{Z},1,2,3,left\n"), n_joints=6, columns="group=g")


def test_a_single_marker_named_x1_is_a_pose_table_and_mapping_x_picks_marker_1(tables):
    nominal, _ = truth()
    m = read_table(_write(f"{J},x1,y1,z1\n{Z},1,2,3\n"), n_joints=6)
    assert isinstance(m, Measurements) and m.position.tolist() == [[1.0, 2.0, 3.0]]
    data = tables[1]["markers"][2]
    head = [*nominal.joint_names, *(f"{c}{k}" for k in range(1, 5) for c in "xyz")]
    rows = [",".join(map(repr, [*map(float, q), *map(float, P.reshape(-1))]))
            for q, P in zip(data.points.q, data.points.points, strict=True)]
    f = _write(",".join(head) + "\n" + "\n".join(rows) + "\n")
    assert isinstance(read_table(f, nominal), Observations)
    one = read_table(f, nominal, columns="x=x1,y=y1,z=z1")
    assert isinstance(one, Measurements) and "x2" in one.unused_columns


# ------------------------------------------------------------------------------ simulation over blocks
@pytest.mark.parametrize("kind", KINDS)
def test_simulated_data_is_what_the_true_model_measures(kind):
    """Noise-free, every block's residual at the true model and state is zero; with noise,
    its spread is the σ asked for."""
    _nominal, true = truth()
    data = _data(kind, true)
    states = {
        "points": {k + 1: MARKERS[k] for k in range(1, 4)}, "distances": 1.0, "planes": {},
        "fixed": {g: np.array(P) for g, P in FIXED.items()},
    }
    if kind == "planes":
        data = Observations(planes=replace(data.planes, known=PLANES))
    exact = simulate_data(true, data, states=states, seed=1)
    for b in blocks_of(exact):
        ev = b.evaluate(true, states.get(b.kind), jacobian=False)
        assert np.abs(ev.e).max() < 1e-10, b.kind
    noisy = simulate_data(true, data, states=states, sigma_pos=1e-3, sigma_rot=1e-3, seed=1)
    for b in blocks_of(noisy):
        e = b.evaluate(true, states.get(b.kind), jacobian=False).e
        assert abs(np.std(e) / 1e-3 - 1) < 0.25, (b.kind, np.std(e))
    # the template's configurations and ids are kept where they are not what is measured
    if kind in ("markers", "distances"):
        src, got = blocks_of(data)[0].configurations(), blocks_of(noisy)[0].configurations()
        np.testing.assert_array_equal(src, got)


# ------------------------------------------------------------------------------ scale and known fixed points
def test_without_a_length_reference_one_length_keeps_the_scale():
    nominal, true = truth()
    obs = simulate_observations(true, fixed_points=FIXED, fixed_contacts=20, sigma=1e-5, seed=4)
    res = calibrate(nominal, obs)
    assert res.converged, res.reason
    held = [p for p in res.parameters if p["status"].startswith("held (scale)")]
    assert len(held) == 1 and held[0]["name"][0] in "ad"
    # a known distance gives the scale: nothing held for it
    both = Observations(fixed=obs.fixed, distances=simulate_observations(true, distances=30, seed=5).distances)
    assert not any(p["status"].startswith("held (scale)") for p in calibrate(nominal, both).parameters)
    # a bar of unknown length does not
    bar = simulate_observations(true, distances=80, unknown_scale=1.2, sigma=1e-5, seed=6)
    assert any(p["status"].startswith("held (scale)") for p in calibrate(nominal, bar).parameters)


def test_known_fixed_points_register_in_closed_form_far_away():
    nominal, true = truth()
    obs = simulate_observations(true, fixed_points=FIXED, fixed_contacts=20, sigma=1e-5, seed=4)
    axis = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    G = se3.exp(np.concatenate([axis * np.radians(120.0), [2.0, -1.2, 0.8]]))

    def known(T):
        return Observations(fixed=replace(obs.fixed, known={g: T[:3, :3] @ P + T[:3, 3] for g, P in FIXED.items()}))

    a, b = calibrate(nominal, known(np.eye(4))), calibrate(nominal, known(G))
    assert a.converged and b.converged, (a.reason, b.reason)
    np.testing.assert_allclose(a.model.param_vector()[12:], b.model.param_vector()[12:], atol=1e-7)
    assert b.fit_before.pos_rms == pytest.approx(a.fit_before.pos_rms, rel=1e-6)
    assert b.fit_before.pos_rms < 0.02  # the closed-form start, not metres away
    assert not any(p["status"].startswith("held (scale)") for p in a.parameters)


def test_fixed_point_option_gives_known_points(tables, capsys):
    robot, files = tables
    f = files["fixed"][0]
    spec = [a for g, P in FIXED.items() for a in ("--fixed-point", f"{g}={P[0]},{P[1]},{P[2]}")]
    code, out, err = run_cli(capsys, "calibrate", robot, f, *spec, "-q", "--json", "-")
    assert code == 0, err
    assert json.loads(out)["extras"] == {}  # every point known: none estimated
    code, _, err = run_cli(capsys, "calibrate", robot, f, "--fixed-point", "nope=0,0,0", "-q")
    assert code == 2 and "--fixed-point gives ['nope']" in err
    code, _, err = run_cli(capsys, "calibrate", robot, f, "--fixed-point", "s1=0,0", "-q")
    assert code == 2 and "ID=X,Y,Z" in err


def test_evaluate_numbers_rows_by_their_file_line_everywhere(tables, capsys, tmp_path, monkeypatch):
    """--rows, the JSON and the --plot axis all count rows by their line in the file (as
    calibrate names outliers), not from 0."""
    pytest.importorskip("matplotlib")
    from kinchain.plot import style

    robot, files = tables
    f = files["poses"][0]
    drawn = {}
    real = style.save_figure
    monkeypatch.setattr(style, "save_figure", lambda fig, target: (drawn.setdefault("fig", fig), real(fig, target)))
    code, out, err = run_cli(capsys, "evaluate", robot, f, "--rows", "--plot", tmp_path / "e.png",
                             "--json", tmp_path / "e.json")
    assert code == 0, err
    lines = [r["line"] for r in json.loads((tmp_path / "e.json").read_text())["rows"]]
    assert lines[0] == 2 and lines == list(range(2, 2 + len(lines)))  # the header is line 1
    printed = [int(t.split()[0]) for t in out.splitlines() if t.strip() and t.split()[0].isdigit()]
    assert printed == lines
    x = drawn["fig"].axes[0].lines[0].get_xdata()
    assert list(map(int, x)) == lines


@pytest.mark.parametrize("kind", ["poses", "markers", "distances"])
def test_parquet_and_arrow_tables_calibrate_as_their_csv(tables, capsys, tmp_path, kind):
    """A Parquet or Arrow copy of a table (pyarrow's own CSV reading and writing: numbers,
    text ids, empty fields as nulls) goes through the one reader to the same calibration."""
    pa = pytest.importorskip("pyarrow")
    import pyarrow.csv as pcsv
    import pyarrow.feather as feather
    import pyarrow.parquet as pq

    robot, files = tables
    f = files[kind][0]
    table = pcsv.read_csv(f, convert_options=pcsv.ConvertOptions(strings_can_be_null=False))
    pq.write_table(table, tmp_path / "t.parquet")
    feather.write_feather(table, tmp_path / "t.arrow")
    ds = tmp_path / "ds"
    ds.mkdir()
    half = table.num_rows // 2 // 2 * 2  # distance pairs stay together
    pq.write_table(table.slice(0, half), ds / "part-0.parquet")
    pq.write_table(table.slice(half), ds / "part-1.parquet")
    assert isinstance(table.schema, pa.Schema)

    def fit(path):
        code, out, err = run_cli(capsys, "calibrate", robot, path, "--level", "offsets", "-q", "--json", "-")
        assert code in (0, 3), err
        return _estimates(json.loads(out))

    ref = fit(f)
    for path in (tmp_path / "t.parquet", tmp_path / "t.arrow", ds):
        np.testing.assert_allclose(fit(path), ref, atol=1e-12, err_msg=str(path))
    # a bad value names its row
    bad = table.set_column(0, table.schema.names[0], pa.array([float("nan")] + [0.0] * (table.num_rows - 1)))
    pq.write_table(bad, tmp_path / "bad.parquet")
    code, _, err = run_cli(capsys, "calibrate", robot, tmp_path / "bad.parquet", "-q")
    assert code == 2 and "line 1" in err and "finite" in err, err
