"""A patched URDF stays the robot's own (issue 23, part 1): the measurement setup of a
calibration (where the motion-capture system stands, the marker on the tool) is kept apart
from the robot's geometry, in the calibrated description and in the patched URDF.

Checked in pinocchio (an independent URDF reader): every link frame of the patched file lies
within the calibration's own change of the original, the patched chain's FK equals the
calibrated model in the robot's frame to 1e-9, nothing outside the chain's joint origins
changes; the extrinsic found equals the simulated one; ``compensate`` pairs a calibrated
description with its nominal URDF; old description files (no setup fields) still load.
"""

from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import kinchain
from kc_helpers import example_robots_dir, tiago_data_dir
from kinchain.calibration import calibrate, evaluate, perturb
from kinchain.calibration.measurements import Measurements
from kinchain.calibration.model import as_model
from kinchain.cli import main
from kinchain.description import dumps_description, load_description, loads_description
from kinchain.urdf import UrdfWarning
from kinchain.urdf.patch import patch_urdf

pin = pytest.importorskip("pinocchio")
ROBOTS = example_robots_dir()
pytestmark = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data (test extra) is not installed")
TIP = "wrist_ft_tool_link"
DATA = tiago_data_dir()

#: The measurement frame of the simulations: rotated 120 degrees about a tilted axis, 2 m away
#: (``T_ms``, the robot's root in the measurement frame), and the marker on the tool (``T_bm``).
E_SIM = np.eye(4)
E_SIM[:3, :3] = Rotation.from_rotvec(np.radians(120.0) * np.array([1.0, 2.0, 2.0]) / 3.0).as_matrix()
E_SIM[:3, 3] = [1.2, -1.5, 0.4]
MARKER = np.array([0.046, -0.012, 0.071])


@pytest.fixture(scope="module")
def urdf() -> str:
    assert ROBOTS is not None
    return str(ROBOTS / "tiago_description" / "robots" / "tiago.urdf")


def _load(path, base=None, tip=TIP):
    """The chain of a URDF file, or of URDF text."""
    from kinchain.urdf.chain import chain_from_urdf
    from kinchain.urdf.parse import parse_urdf

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UrdfWarning)
        if path.lstrip().startswith("<"):
            return chain_from_urdf(parse_urdf(path.encode("utf-8")), base, tip)
        return kinchain.load(path, base=base, tip=tip)


def _true_model(nominal, seed=1, rows=range(3, 8), base=None, tool=None):
    """The nominal with ~1 mm / 0.3 deg deviations of the joint rows `rows` (1-based; rows 1-2
    and the last trade with the base and the tool, which are not the robot's to estimate from
    external data), and optional base/tool corrections (6-vectors)."""
    names = nominal.param_names()
    rng = np.random.default_rng(seed)
    dev = np.zeros(len(names))
    for k, nm in enumerate(names):
        m = re.fullmatch(r"(a|alpha|beta|d|theta)(\d+)", nm)
        if m and int(m.group(2)) in rows:
            dev[k] = rng.normal() * (1e-3 if m.group(1) in ("a", "d") else np.radians(0.3))
    if base is not None:
        dev[:6] = base
    if tool is not None:
        dev[6:12] = tool
    return perturb(nominal, deviation=dev)[0]


def _sim(true, E=E_SIM, marker=MARKER, n=60, seed=2):
    """Marker positions measured in frame E of the `true` robot at n random postures."""
    lim = np.array(true.limits)
    q = np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, true.dof))
    T = true.fk(q)
    p = T[:, :3, :3] @ marker + T[:, :3, 3]
    return Measurements(q=q, position=p @ E[:3, :3].T + E[:3, 3], source="sim")


def _pin_frames(text, qs):
    """pinocchio's pose of every frame (by name) of the URDF `text` at the configurations qs."""
    model = pin.buildModelFromXML(text)
    data = model.createData()
    out: dict[str, list[np.ndarray]] = {}
    for q in qs:
        pin.framesForwardKinematics(model, data, q)
        for i, f in enumerate(model.frames):
            out.setdefault(f.name, []).append(data.oMf[i].homogeneous.copy())
    return {k: np.array(v) for k, v in out.items()}


def _configs(text, n=30, seed=0):
    model = pin.buildModelFromXML(text)
    pin.seed(seed)
    return [pin.neutral(model)] + [pin.randomConfiguration(model) for _ in range(n)]


def _chain_q(text, chain, q):
    """The chain's joint values in pinocchio's configuration q."""
    model = pin.buildModelFromXML(text)
    out = []
    for name in chain.joint_names:
        j = model.joints[model.getJointId(name)]
        out.append(np.arctan2(q[j.idx_q + 1], q[j.idx_q]) if j.nq == 2 else q[j.idx_q])
    return np.array(out)


def _link_moves(original, patched, n=30):
    """Largest displacement (m) of each frame of `original` in `patched`, over the same
    random configurations of the whole tree (pinocchio), and the configurations."""
    qs = _configs(original, n)
    a, b = _pin_frames(original, qs), _pin_frames(patched, qs)
    return {k: float(np.linalg.norm(a[k][:, :3, 3] - b[k][:, :3, 3], axis=1).max()) for k in a}, qs


def _outside_unchanged(original, patched, chain_joints, added=()):
    """Every line of `patched` equals the original's except the <origin>/<axis> of the chain's
    joints, and the links/joints `added` before </robot>."""
    for nm in added:  # the added block (a link and its fixed joint): drop it, then the files line up
        block = re.compile(rf'[ \t]*<link name="{nm}"/>\n[ \t]*<joint name="[^"]*_to_{nm}" type="fixed">.*?</joint>\n',
                           re.S)
        patched, k = block.subn("", patched)
        assert k == 1, nm
    a, b = original.splitlines(), patched.splitlines()
    assert len(a) == len(b)
    joint = None
    for la, lb in zip(a, b, strict=True):
        m = re.search(r'<joint\s+name="([^"]+)"', la)
        if m:
            joint = m.group(1)
        if la != lb:
            assert joint in chain_joints, (la, lb)
            assert lb.strip().startswith(("<origin", "<axis")), (la, lb)


# ------------------------------------------------------------------------------ simulated
@pytest.mark.parametrize("base", [None, "torso_lift_link"], ids=["from the root", "from torso_lift_link"])
def test_far_measurement_frame_stays_out_of_the_robot(urdf, base):
    chain = _load(urdf, base)
    nominal = as_model(chain)
    true = _true_model(nominal, rows=range(3, nominal.dof))
    res = calibrate(nominal, _sim(true))
    assert res.fit_after.pos_rms < 1e-7  # the simulated truth is found
    robot = res.robot_model()
    # the extrinsic reported is the simulated one; the marker is the simulated offset
    np.testing.assert_allclose(robot.measurement_frame, E_SIM, atol=1e-7)
    np.testing.assert_allclose(robot.marker_frame[:3, 3], MARKER, atol=1e-7)
    np.testing.assert_allclose(robot.base, nominal.base, atol=1e-15)
    np.testing.assert_allclose(robot.tool, nominal.tool, atol=1e-15)
    # measurement_frame · fk · marker_frame is the fitted model
    q = np.random.default_rng(3).uniform(-1, 1, (20, nominal.dof))
    np.testing.assert_allclose(robot.measurement_model().fk(q), res.model.fk(q), atol=1e-12)

    original = open(urdf).read()
    text = patch_urdf(urdf, res, base=base, tip=TIP, measurement_link="mocap", marker_link="marker1")
    moves, qs = _link_moves(original, text)
    # every link of the whole tree within the simulated change (~1 mm, 0.3 deg per row: about a
    # centimetre at the hand), where folding the 2 m registration in moves the arm by metres
    assert max(moves.values()) < 0.03
    # the chain's frames are the true robot's own, in its frame (the simulation's truth)
    patched = _load(text, base)
    assert np.abs(patched.fk(q) - true.fk(q)).max() < 1e-7
    # pinocchio's FK of the patched file equals the calibrated model in the robot's frame
    frames = _pin_frames(text, qs)
    root = base or "base_footprint"
    for k, qp in enumerate(qs):
        qc = _chain_q(text, chain, qp)
        T = np.linalg.solve(frames[root][k], frames[TIP][k])
        np.testing.assert_allclose(T, robot.fk(qc), atol=1e-9)
        # the added links: the measurement frame and the marker, as measured
        T_m = np.linalg.solve(frames["mocap"][k], frames["marker1"][k])
        np.testing.assert_allclose(T_m[:3, 3], res.model.fk(qc)[:3, 3], atol=1e-9)
    _outside_unchanged(original, text, {j.name for j in _path_joints(urdf, base)},
                       added=("mocap", "marker1"))


def _path_joints(urdf, base):
    from kinchain.urdf.parse import parse_urdf

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UrdfWarning)
        robot = parse_urdf(urdf)
    return robot.path(base or robot.root, TIP)


def test_the_old_behaviour_moved_the_arm_by_metres(urdf):
    """The same calibration with its setup folded in (what patch-urdf did before): the
    registration lands in the first joint origin and every arm link moves by about 2 m."""
    nominal = as_model(_load(urdf))
    res = calibrate(nominal, _sim(_true_model(nominal, rows=range(3, nominal.dof))))
    with pytest.warns(UrdfWarning, match="carries no measurement_frame"):
        text = patch_urdf(urdf, res.model, tip=TIP)  # the bare fitted model: no setup apart
    moves, _ = _link_moves(open(urdf).read(), text, n=5)
    assert moves["arm_4_link"] > 1.0


def test_root_measured_and_marker_is_tip_put_the_corrections_into_the_file(urdf, tmp_path):
    """Measurements in the robot's own base frame of its own tool frame: the base and tool
    corrections are then the robot's geometry and go into the joint origins."""
    nominal = as_model(_load(urdf))
    base = np.array([0.002, -0.001, 0.003, 0.004, -0.003, 0.002])
    tool = np.array([0.004, 0.001, -0.002, 0.002, 0.001, -0.003])
    true = _true_model(nominal, rows=range(3, nominal.dof), base=base, tool=tool)
    lim = np.array(true.limits)
    q = np.random.default_rng(5).uniform(lim[:, 0], lim[:, 1], (60, true.dof))
    T = true.fk(q)
    meas = Measurements(q=q, position=T[:, :3, 3], rotation=T[:, :3, :3], source="sim")
    res = calibrate(nominal, meas)
    assert res.fit_after.pos_rms < 1e-7
    robot = res.robot_model(root_measured=True, tip_measured=True)
    np.testing.assert_allclose(robot.measurement_frame, np.eye(4), atol=0)
    np.testing.assert_allclose(robot.marker_frame, np.eye(4), atol=0)
    text = patch_urdf(urdf, res, tip=TIP, root_measured=True, tip_measured=True)
    qt = np.random.default_rng(6).uniform(lim[:, 0], lim[:, 1], (20, true.dof))
    assert np.abs(_load(text).fk(qt) - true.fk(qt)).max() < 1e-7
    # by default the same base and tool corrections are the setup's: the file keeps its frames
    default = _load(patch_urdf(urdf, res, tip=TIP))
    np.testing.assert_allclose(default.fk(qt), res.robot_model().fk(qt), atol=1e-9)
    # the CLI: calibrate -o writes the split, patch-urdf's options put it back
    desc = tmp_path / "cal.toml"
    table = res.robot_model()
    desc.write_text(dumps_description(table))
    out = tmp_path / "patched.urdf"
    assert main(["patch-urdf", urdf, str(desc), "--tip", TIP, "-o", str(out), "--measurement-frame-is-root",
                 "--marker-is-tip"]) == 0
    assert np.abs(_load(str(out)).fk(qt) - true.fk(qt)).max() < 1e-7


def test_compensate_pairs_a_calibrated_description_with_its_urdf(urdf, tmp_path, capsys):
    chain = _load(urdf)
    nominal = as_model(chain)
    true = _true_model(nominal, rows=range(3, nominal.dof))
    m = _sim(true)
    csv = tmp_path / "m.csv"
    names = list(chain.coordinate_names)
    rows = [",".join([*names, "x", "y", "z"])]
    rows += [",".join(repr(float(v)) for v in (*qi, *pi)) for qi, pi in zip(m.q, m.position, strict=True)]
    csv.write_text("\n".join(rows) + "\n")
    cal = tmp_path / "cal.toml"
    setup = tmp_path / "setup.json"
    assert main(["calibrate", urdf, "--tip", TIP, str(csv), "--level", "full", "--holdout", "0", "-q",
                 "-o", str(cal), "--extrinsics", str(setup)]) == 0
    report = capsys.readouterr().out
    assert "measurement frame (T_ms" in report and "kept apart" in report
    # the setup as a file of its own: the simulated frame and marker
    doc = json.loads(setup.read_text())
    np.testing.assert_allclose(doc["measurement_frame"]["T"], E_SIM, atol=1e-6)
    np.testing.assert_allclose(doc["marker_frame"]["xyz"], MARKER, atol=1e-6)
    R = Rotation.from_quat(doc["measurement_frame"]["quaternion_wxyz"], scalar_first=True).as_matrix()
    np.testing.assert_allclose(R, E_SIM[:3, :3], atol=1e-6)
    assert doc["fit_position_rms"] < 1e-6
    table = load_description(cal, as_model=True)
    np.testing.assert_allclose(table.measurement_frame, E_SIM, atol=1e-6)
    # evaluate scores through the setup: the fitting rows are met
    ev = evaluate(str(cal), m)
    assert ev.position["rms"] < 1e-6
    # commands of the nominal URDF, compensated with the calibrated description
    lim = chain.coordinate_limits
    qc = np.random.default_rng(8).uniform(0.8 * lim[:, 0] + 0.2 * lim[:, 1], 0.2 * lim[:, 0] + 0.8 * lim[:, 1],
                                          (10, chain.dof))
    cmds = tmp_path / "cmds.csv"
    cmds.write_text(",".join(names) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in qc) + "\n")
    out = tmp_path / "out.csv"
    code = main(["compensate", str(cal), str(cmds), "--nominal", urdf, "--nominal-tip", TIP, "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "apart at the commands" not in err
    got = np.loadtxt(out, delimiter=",", skiprows=1)
    assert got[:, chain.dof].all()  # every command reached
    # the calibrated robot (the simulated truth, in its frame) reaches the nominal's poses
    np.testing.assert_allclose(true.fk(got[:, : chain.dof]), chain.fk(qc), atol=1e-8)
    assert np.abs(got[:, : chain.dof] - qc).max() < 0.05  # small corrections


def test_a_description_from_before_the_setup_fields_loads_as_before(urdf, tmp_path):
    nominal = as_model(_load(urdf))
    m = _sim(_true_model(nominal, rows=range(3, nominal.dof)))
    res = calibrate(nominal, m)
    old = tmp_path / "old.toml"
    old.write_text(dumps_description(res.model))  # what calibrate -o wrote before: the fitted model
    table = load_description(old, as_model=True)
    assert not table.has_setup and table.measurement_frame is None
    np.testing.assert_allclose(table.base, res.model.base, atol=0)
    assert evaluate(str(old), m).position["rms"] < 1e-6  # its base is the measurement frame, as before
    with pytest.warns(UrdfWarning, match="carries no measurement_frame"):
        patch_urdf(urdf, str(old), tip=TIP)
    # it has no setup to write apart
    assert main(["patch-urdf", urdf, str(old), "--tip", TIP, "-o", str(tmp_path / "p.urdf"), "--extrinsics",
                 str(tmp_path / "s.json")]) == 2
    assert not (tmp_path / "p.urdf").exists()  # refused before anything is written
    # compensate says so instead of failing silently
    with pytest.warns(UserWarning, match="apart at the commands"):
        kinchain.deploy.compensate(str(old), _load(urdf), np.zeros((1, nominal.dof)) + 0.1)


@pytest.mark.parametrize(("fmt", "unit"), [("toml", "m"), ("yaml", "m"), ("toml", "mm")])
def test_setup_fields_round_trip(fmt, unit):
    pytest.importorskip("yaml") if fmt == "yaml" else None
    nominal = as_model("panda")
    E = np.array(E_SIM)
    mk = np.eye(4)
    mk[:3, 3] = MARKER
    table = nominal.replace(measurement_frame=E, marker_frame=mk)
    back = loads_description(dumps_description(table, fmt, length_unit=unit), fmt=fmt, as_model=True)
    tol = 0 if unit == "m" else 1e-15
    np.testing.assert_allclose(back.measurement_frame, E, atol=tol)
    np.testing.assert_allclose(back.marker_frame, mk, atol=tol)
    # load() gives the robot in its own frame: the setup is not in its FK
    chain = loads_description(dumps_description(table, fmt), fmt=fmt)
    q = np.zeros((1, 7)) + 0.2
    np.testing.assert_allclose(chain.fk(q), nominal.fk(q), atol=1e-12)


def test_a_bad_setup_field_names_file_and_field():
    text = dumps_description(as_model("panda")) + "measurement_frame = [[1, 0, 0], [0, 1, 0]]\n"
    with pytest.raises(kinchain.KinchainError, match="measurement_frame"):
        loads_description(text, as_model=True)


# ------------------------------------------------------------------------------ real data
@pytest.mark.skipif(DATA is None or not (DATA / "training_2021-11-30.csv").exists(), reason="real data not found")
def test_real_tiago_session(urdf, tmp_path, capsys):
    """The TIAGo mocap session: the registration (0.2 m, 0.34 m off the robot's root) stays out
    of the arm; the chain's links move by the calibration's own change of the joint rows."""
    train = DATA / "training_2021-11-30.csv"
    valid = DATA / "validation_2021-11-26.csv"
    cal, out = tmp_path / "cal.toml", tmp_path / "patched.urdf"
    common = ["--tip", TIP, "--columns", "x=x1,y=y1,z=z1", "--level", "full", "--holdout", "0",
              "--sigma-pos", "1e-3", "-q"]
    rep = tmp_path / "rep.json"
    assert main(["calibrate", urdf, str(train), *common, "-o", str(cal), "--json", str(rep)]) == 0
    capsys.readouterr()
    assert main(["patch-urdf", urdf, str(cal), "--tip", TIP, "-o", str(out), "--measurement-frame", "mocap",
                 "--marker-link", "marker1"]) == 0
    err = capsys.readouterr().err
    assert "largest move of a chain link frame" in err
    table = load_description(cal, as_model=True)
    E = np.asarray(table.measurement_frame)
    assert np.linalg.norm(E[:3, 3]) > 0.3  # the mocap frame is far from the robot's root
    original, text = open(urdf).read(), out.read_text()
    moves, qs = _link_moves(original, text)
    # the links before the first moving joint (the mobile base, the torso's fixed part) and
    # everything not hanging on the arm stay exactly where they were
    for name in ("base_footprint", "base_link", "torso_fixed_link", "head_1_link", "head_2_link"):
        assert moves[name] < 1e-9, name
    # the arm moves by the calibrated change of its joint rows: tens of millimetres at the wrist
    # for this unregularised full-level fit (d5, d6 change by +15 mm, alpha8 by -6 deg), not
    # the 0.3-0.7 m of the folded-in registration
    assert moves["arm_1_link"] < 0.002
    assert max(moves.values()) < 0.06
    # ... and never by more than the parameter changes imply: to first order, the child link of
    # moving joint k moves by |Δa| + |Δd| of rows 1..k plus (|Δα| + |Δβ| + |Δθ|) times the lever
    # arm, the largest distance of the link from the frames the row's axes pass through
    change = {p["name"]: abs(p["change"] or 0.0) for p in json.loads(rep.read_text())["parameters"]}
    chain = _load(urdf)
    model = pin.buildModelFromXML(original)
    at = _pin_frames(original, qs)

    def child_of(jn):
        jid = model.getJointId(jn)
        return next(f.name for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == jid)

    # frame 0: joint 1's own frame (its axis passes through it), then each joint's child link
    joint1 = model.frames[model.frames[model.getFrameId(child_of(chain.joint_names[0]))].parentFrame].name
    links = [joint1] + [child_of(jn) for jn in chain.joint_names]
    tight = []
    for k in range(1, chain.dof + 1):
        pk = at[links[k]][:, :3, 3]
        bound = 0.0
        for i in range(1, k + 1):
            lever = max(np.linalg.norm(pk - at[links[j]][:, :3, 3], axis=1).max() for j in (i - 1, i))
            bound += change.get(f"a{i}", 0.0) + change.get(f"d{i}", 0.0) + lever * sum(
                change.get(f"{c}{i}", 0.0) for c in ("alpha", "beta", "theta"))
        assert moves[links[k]] <= 1.05 * bound + 1e-6, (links[k], moves[links[k]], bound)
        tight.append(moves[links[k]] / max(bound, 1e-12))
    assert max(tight) > 0.2  # the bound is one the moves come near, not a vacuous one
    chain = _load(urdf)
    frames = _pin_frames(text, qs)
    for k, qp in enumerate(qs):
        qc = _chain_q(text, chain, qp)
        T = np.linalg.solve(frames["base_footprint"][k], frames[TIP][k])
        np.testing.assert_allclose(T, table.fk(qc), atol=1e-9)
    _outside_unchanged(original, text, {j.name for j in _path_joints(urdf, None)}, added=("mocap", "marker1"))
    # the marker link, seen from the measurement-frame link, is the measured marker: the
    # patched file reproduces the mocap data as the calibrated model does
    capsys.readouterr()
    assert main(["evaluate", str(cal), str(valid), "--columns", "x=x1,y=y1,z=z1", "--json", "-"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["position"]["rms"] * 1e3 == pytest.approx(4.172, abs=0.01)  # as before the split
    import csv as _csv

    rows = list(_csv.DictReader(valid.open()))
    q = np.array([[float(r[n]) for n in chain.joint_names] for r in rows])
    p = np.array([[float(r[c]) for c in ("x1", "y1", "z1")] for r in rows])
    patched_chain = _load(text, None, "marker1")
    model_p = pin.buildModelFromXML(text)
    assert model_p.existFrame("mocap")
    T_sm = np.linalg.inv(E)
    pred = np.linalg.solve(T_sm, patched_chain.fk(q))[:, :3, 3]
    assert np.sqrt(np.mean(np.sum((p - pred) ** 2, axis=1))) * 1e3 == pytest.approx(4.172, abs=0.01)


@pytest.mark.skipif(DATA is None or not (DATA / "training_2021-11-30.csv").exists(), reason="real data not found")
def test_real_registration_alone_leaves_the_urdf_as_it_was(urdf, tmp_path):
    """At --level registration only the measurement setup is fitted: the patched URDF is the
    original, byte for byte (before, the registration moved every arm link by 0.3-0.7 m)."""
    out = tmp_path / "patched.urdf"
    assert main(["calibrate", urdf, str(DATA / "training_2021-11-30.csv"), "--tip", TIP, "--columns",
                 "x=x1,y=y1,z=z1", "--level", "registration", "--holdout", "0", "-q", "--patch-urdf", urdf,
                 "-o", str(out)]) == 0
    assert out.read_bytes() == open(urdf, "rb").read()
