"""The commands on an MJCF robot (tests/mjcf/data/arm6.xml): info, dh, fk, plot, view, simulate
and calibrate take the file and --base/--tip (bodies or sites) as they take a URDF."""

from __future__ import annotations

import socket
import urllib.request
import warnings
from pathlib import Path

import numpy as np
import pytest

import kinchain
from kc_helpers import run_cli as run

from .oracle import compare

ARM = Path(__file__).parent / "data" / "arm6.xml"




def test_the_test_arm_matches_mujoco():
    import kinchain.mjcf as km

    model = km.parse_mjcf(ARM)
    for tip in model.robot.leaves:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", kinchain.urdf.UrdfWarning)  # the right finger's mimic
            chain = model.chain(tip=tip)
        err, k = compare(ARM, model, chain)
        assert err < 1e-12 and k >= 8


def test_python_load_with_base_and_tip():
    chain = kinchain.load(ARM, tip="tcp")
    assert chain.dof == 6 and chain.frame_names[-1] == "tcp"
    np.testing.assert_allclose(chain.limits[0], np.radians([-170, 170]))  # degrees in the file
    sub = kinchain.load(ARM, base="link2", tip="tcp")
    assert sub.joint_names == ("j3", "j4", "j5", "j6")
    q = np.random.default_rng(1).uniform(-1, 1, 6)
    full = chain.fk_all(q)
    i = chain.frame_names.index("link2")
    np.testing.assert_allclose(sub.fk(q[2:]), np.linalg.inv(full[i]) @ full[-1], atol=1e-14)
    # the coupled finger's reference is off this chain: its own value is the coordinate
    with pytest.warns(kinchain.urdf.UrdfWarning, match="'finger_r' mimics joint 'finger_l'"):
        grip = kinchain.load(ARM, tip="right_finger")
    assert grip.dof == 7 and grip.coordinate_names[-1] == "finger_r"


def test_info_shows_the_tree_then_analyses_a_chain(capsys):
    rc, out, _ = run(capsys, "info", ARM)
    assert rc == 0
    assert "MJCF tree:" in out and "leaves: tcp, left_finger, right_finger" in out
    assert "mimic 1 * finger_l + 0" in out and "several tips" in out
    rc, out, _ = run(capsys, "info", ARM, "--tip", "tcp")
    assert rc == 0
    assert "robot: arm6 (RRRRRR), 6 DOF" in out and "redundancy:" in out


def test_dh_of_the_mjcf_chain_reproduces_it(capsys):
    rc, out, _ = run(capsys, "dh", ARM, "--tip", "tcp")
    assert rc == 0
    assert "DH table of 'arm6'" in out
    err = float(out.split("max position error ")[1].split()[0])
    assert err < 1e-12


def test_fk_with_base_and_tip(capsys):
    rc, out, _ = run(capsys, "fk", ARM, "--base", "link1", "--tip", "tcp", "--q", "0.1", "0.2", "0.3", "0.4", "0.5")
    assert rc == 0 and "frame: tcp" in out
    T = kinchain.load(ARM, base="link1", tip="tcp").fk([0.1, 0.2, 0.3, 0.4, 0.5])
    assert f"{T[0, 3]:.9f}" in out


def test_plot_writes_a_figure(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "arm6.png"
    rc, _, err = run(capsys, "plot", ARM, "--tip", "tcp", "-o", out)
    assert rc == 0 and f"wrote {out}" in err
    assert out.read_bytes().startswith(b"\x89PNG")


def test_view_serves_the_chain(capsys, monkeypatch):
    pytest.importorskip("viser")
    from kinchain.plot import view

    seen = {}

    def serve(self):  # instead of blocking until Ctrl-C: look at the page, then stop
        seen["page"] = urllib.request.urlopen(self.url, timeout=10).read()
        seen["sliders"] = len(self.sliders)
        seen["frames"] = self.chain.frame_names
        return self.close()

    monkeypatch.setattr(view.ChainViewer, "serve_forever", serve)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    rc, _, err = run(capsys, "view", ARM, "--tip", "tcp", "--port", port)
    assert rc == 0, err
    assert b"<html" in seen["page"].lower() and seen["sliders"] == 6
    assert seen["frames"][-1] == "tcp"


def test_simulate_then_calibrate(capsys, tmp_path):
    meas, out, true = tmp_path / "m.csv", tmp_path / "cal.toml", tmp_path / "true.toml"
    rc, _, err = run(capsys, "simulate", ARM, "--tip", "tcp", "-o", meas, "-n", "50", "--seed", "2",
                     "--sigma-pos", "0", "--sigma-rot", "0", "--true-model", true)
    assert rc == 0, err
    # simulated in the robot's frame of its tool: base and tool corrections are its geometry
    rc, _, err = run(capsys, "calibrate", ARM, meas, "--tip", "tcp", "-o", out, "-q", "--holdout", "0",
                     "--measurement-frame-is-root", "--marker-is-tip")
    assert rc == 0, err
    cal, tru = kinchain.load(out), kinchain.load(true)
    q = np.random.default_rng(0).uniform(-2, 2, (30, 6))
    assert np.abs(cal.fk(q)[..., :3, 3] - tru.fk(q)[..., :3, 3]).max() < 1e-6


def test_export_tree_mjcf_to_urdf_keeps_every_chain(capsys, tmp_path):
    out = tmp_path / "arm6.urdf"
    rc, _, err = run(capsys, "export", ARM, "--tree", "-o", out)
    assert rc == 0, err
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", kinchain.urdf.UrdfWarning)  # limit-less prismatic, mimic
        robot = kinchain.urdf.parse_urdf(out)
        assert robot.leaves == ("tcp", "left_finger", "right_finger")
        q = np.random.default_rng(3).uniform(-1, 1, (20, 7))
        for tip in robot.leaves:
            a, b = kinchain.load(ARM, tip=tip), robot.chain(tip=tip)
            assert a.frame_names == b.frame_names and a.coordinate_names == b.coordinate_names
            np.testing.assert_allclose(a.fk_all(q[:, : a.dof]), b.fk_all(q[:, : b.dof]), atol=1e-14)


def test_export_tree_refuses_ball_joints(capsys, tmp_path):
    p = tmp_path / "ball.xml"
    p.write_text('<mujoco><worldbody><body name="a"><joint name="sh" type="ball"/></body></worldbody></mujoco>')
    rc, _, err = run(capsys, "export", p, "--tree", "-o", tmp_path / "x.urdf")
    assert rc == 2 and "ball joints ['sh'] have no URDF equivalent" in err


def test_check_reports_the_error_with_its_line_or_a_clean_file(capsys, tmp_path):
    rc, out, _ = run(capsys, "check", ARM, "--tip", "tcp")
    assert rc == 0 and out.strip() == f"{ARM}: 0 errors, 0 warnings; chain world -> tcp: 6 DOF (j1, j2, j3, j4, j5, j6)"
    bad = tmp_path / "bad.xml"
    bad.write_text('<mujoco><worldbody>\n<body name="a"><geom size="1"/>\n<joint name="j" axis="0 0 0"/></body>'
                   "</worldbody></mujoco>")
    rc, out, _ = run(capsys, "check", bad)
    assert rc == 1
    assert out.splitlines() == [
        f"{bad}:3: error: joint 'j': axis: the vector [0.0, 0.0, 0.0] is too small",
        f"{bad}: 1 error, 0 warnings",
    ]
    nonlinear = tmp_path / "nl.xml"
    nonlinear.write_text('<mujoco><worldbody><body name="a"><joint name="x"/><joint name="y"/></body></worldbody>\n'
                         '<equality><joint joint1="y" joint2="x" polycoef="0 1 1 0 0"/></equality></mujoco>')
    rc, out, _ = run(capsys, "check", nonlinear, "--strict")
    assert rc == 1 and out.startswith(f"{nonlinear}:2: warning: <equality><joint>: the coupling of 'y' to 'x' is not")


SITE_BASE = """<mujoco><compiler angle="radian"/><worldbody>
<body name="base" pos="0.1 0.2 0.3" quat="3 0.2 -0.4 1"><geom size="0.05"/>
 <site name="base_mark" pos="0.05 -0.02 0.01" quat="1 2 3 4"/>
 <body name="l1" pos="0 0 0.2"><geom size="0.05"/><joint name="j1" axis="0 1 0"/>
  <body name="l2" pos="0 0.3 0.2" quat="0.5 0.5 0 0"><geom size="0.05"/><joint name="j2" axis="1 0 0"/>
   <frame name="flange" pos="0 0 0.1" zaxis="1 1 0"><site name="at_flange"/></frame>
   <site name="tcp" pos="0 0 0.3"/></body></body></body>
<body name="drone" pos="1 2 3" quat="2 0.3 0.1 0.5"><freejoint/><geom size="0.05"/>
 <body name="arm" pos="0 0 0.2"><geom size="0.05"/><joint name="k1" axis="0 1 0"/>
  <site name="grip" pos="0 0 0.3"/></body></body>
</worldbody></mujoco>"""


@pytest.mark.parametrize(
    ("base", "tip", "mj_base", "mj_tip", "q"),
    [
        ("base_mark", "tcp", "base_mark", "tcp", [0.3, -1.1]),  # a site as the base
        ("base_mark", "flange", "base_mark", "at_flange", [0.3, -1.1]),  # a <frame> as the tip
        ("world", "grip", None, "grip", [0.7]),  # through a free-joint root with an unnormalised quat
    ],
)
def test_fk_from_a_site_or_the_world_is_mujocos(capsys, tmp_path, base, tip, mj_base, mj_tip, q):
    """Issue 28 item 1, on the command line: `kinchain fk --base/--tip` with sites, frames and a
    free-joint root against MuJoCo's mj_kinematics."""
    import json

    import mujoco

    path = tmp_path / "scene.xml"
    path.write_text(SITE_BASE)
    rc, out, err = run(capsys, "fk", path, "--base", base, "--tip", tip, "--q", *map(str, q), "--json")
    assert rc == 0, err
    assert ("held at its initial pose" in err) == (base == "world")
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    adr = {m.jnt(k).name: m.jnt_qposadr[k] for k in range(m.njnt)}
    for name, v in zip(("k1",) if base == "world" else ("j1", "j2"), q, strict=True):
        d.qpos[adr[name]] = v
    mujoco.mj_kinematics(m, d)

    def pose(site):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = d.site_xmat[m.site(site).id].reshape(3, 3), d.site_xpos[m.site(site).id]
        return T

    T_ref = (np.eye(4) if mj_base is None else np.linalg.inv(pose(mj_base))) @ pose(mj_tip)
    np.testing.assert_allclose(json.loads(out)["T"], T_ref, atol=1e-12)
