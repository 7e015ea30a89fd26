"""The `kinchain fk`, `kinchain robots` and `kinchain --version` commands, as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kinchain
from kinchain import robots
from kinchain.cli import main

UR5_GOLDEN = np.array([[0, -1, 0, 0.095], [1, 0, 0, 0.109], [0, 0, 1, 0.988], [0, 0, 0, 1.0]])


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert kinchain.__version__ in capsys.readouterr().out


def test_robots_lists_every_builtin(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "robots")
    assert code == 0
    listed = [line.split()[0] for line in out.splitlines()]
    assert listed == robots.names()


def test_fk_json_golden_ur5(capsys: pytest.CaptureFixture[str]) -> None:
    # Modern Robotics Example 4.5: θ2 = -π/2, θ5 = π/2.
    code, out, _ = run(capsys, "fk", "ur5", "--q", "0", str(-np.pi / 2), "0", "0", str(np.pi / 2), "0", "--json")
    assert code == 0
    r = json.loads(out)
    for key in ("joint_names", "q", "T", "position", "quaternion_wxyz", "rpy", "exp_coords", "euler"):
        assert key in r
    np.testing.assert_allclose(r["T"], UR5_GOLDEN, atol=1e-9)
    np.testing.assert_allclose(r["position"], [0.095, 0.109, 0.988], atol=1e-9)
    # R is a rotation of +90° about z: q = (cos 45°, 0, 0, sin 45°), rpy = (0, 0, π/2).
    np.testing.assert_allclose(r["quaternion_wxyz"], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-9)
    np.testing.assert_allclose(r["rpy"], [0, 0, np.pi / 2], atol=1e-9)
    np.testing.assert_allclose(r["exp_coords"], [0, 0, np.pi / 2], atol=1e-9)
    assert r["euler"]["sequence"] == "ZYX"
    np.testing.assert_allclose(r["euler"]["angles"], [np.pi / 2, 0, 0], atol=1e-9)
    assert r["joint_names"] == list(kinchain.load("ur5").joint_names)


def test_fk_degrees_equals_radians(capsys: pytest.CaptureFixture[str]) -> None:
    _, a, _ = run(capsys, "fk", "ur5", "--q", "0", "-90", "0", "0", "90", "0", "--degrees", "--json")
    _, b, _ = run(capsys, "fk", "ur5", "--q", "0", str(-np.pi / 2), "0", "0", str(np.pi / 2), "0", "--json")
    np.testing.assert_allclose(json.loads(a)["T"], json.loads(b)["T"], atol=1e-15)
    np.testing.assert_allclose(json.loads(a)["q"], json.loads(b)["q"], atol=1e-15)


def test_fk_degrees_leave_prismatic_in_metres(capsys: pytest.CaptureFixture[str]) -> None:
    _, out, _ = run(capsys, "fk", "rrprrr", "--q", "90", "0", "0.5", "0", "0", "0", "--degrees", "--json")
    np.testing.assert_allclose(json.loads(out)["q"], [np.pi / 2, 0, 0.5, 0, 0, 0], atol=1e-15)


def test_fk_text_output_is_readable(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "fk", "ur5", "--q", "0", "-1.5708", "0", "0", "1.5708", "0")
    assert code == 0
    for label in ("T_sb =", "position [m]", "quaternion (w, x, y, z)", "Euler ZYX (intrinsic)",
                  "roll-pitch-yaw (URDF)", "exponential coords"):
        assert label in out


@pytest.mark.parametrize("name", ["puma560", "panda", "rrrp", "ur5", "rrprrr"])
def test_fk_methods_agree(capsys: pytest.CaptureFixture[str], name: str) -> None:
    dof = kinchain.load(name).dof
    q = [str(v) for v in np.linspace(-1.2, 1.3, dof)]
    Ts = [json.loads(run(capsys, "fk", name, "--q", *q, "--method", m, "--json")[1])["T"]
          for m in ("space", "body", "dh")]
    np.testing.assert_allclose(Ts[0], Ts[1], atol=1e-12)
    np.testing.assert_allclose(Ts[0], Ts[2], atol=1e-12)


def test_fk_euler_sequence_and_gimbal_lock(capsys: pytest.CaptureFixture[str]) -> None:
    # planar3r at 0: R = I; ask an extrinsic sequence.
    _, out, _ = run(capsys, "fk", "planar3r", "--q", "0", "0", "0", "--euler", "xyz", "--json")
    r = json.loads(out)
    assert r["euler"]["sequence"] == "xyz"
    # spatial3r with θ3 = 0: R = Ry(π/2)-like end frame -> ZYX pitch ±π/2 is a gimbal lock
    code, out, err = run(capsys, "fk", "spatial3r", "--q", "0", "0", "0", "--json")
    r = json.loads(out)
    assert code == 0
    assert r["euler"]["gimbal_lock"] is True
    assert "gimbal lock" in err
    R = np.array(r["T"])[:3, :3]
    np.testing.assert_allclose(kinchain.coords.matrix_from_euler(r["euler"]["angles"], "ZYX"), R, atol=1e-12)


def test_fk_frame_option(capsys: pytest.CaptureFixture[str]) -> None:
    _, out, _ = run(capsys, "fk", "planar3r", "--q", str(np.pi / 2), "0", "0", "--frame", "link2", "--json")
    np.testing.assert_allclose(json.loads(out)["position"], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["fk", "nosuchrobot", "--q", "0"], "unknown robot 'nosuchrobot'"),
        (["fk", "ur5", "--q", "1", "2"], "expected 6 joint values"),
        (["fk", "ur5", "--q", "1", "2", "3", "4", "5", "x"], "not a number: 'x'"),
        (["fk", "ur5", "--q", "1", "2", "3", "4", "5", "nan"], "finite"),
        (["fk", "ur5", "--q", "1", "2", "3", "4", "5", "inf"], "finite"),
        (["fk", "ur5", "--q", "0", "0", "0", "0", "0", "0", "--euler", "ABC"], "--euler"),
        (["fk", "ur5", "--q", "0", "0", "0", "0", "0", "0", "--frame", "nope"], "unknown frame 'nope'"),
        (["fk", "ur5", "--q-file", "/nonexistent/q.csv"], "no such file"),
        (["fk", "missing.toml", "--q", "0"], "no such file"),
        (["fk", "ur5", "--q", "0", "0", "0", "0", "0", "0", "--out", "x.csv"], "--out goes with --q-file"),
        (["fk", "planar3r", "--param", "L1=-1", "--q", "0", "0", "0"], "positive"),
        (["fk", "planar3r", "--param", "L9=1", "--q", "0", "0", "0"], "does not take"),
    ],
)
def test_fk_bad_input_one_line(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert out == ""
    assert needle in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_fk_argparse_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["fk", "ur5"])  # neither --q nor --q-file
    assert exc.value.code == 2


# ------------------------------------------------------------------------------- batch mode
def _write(path: Path, rows: np.ndarray, header: str | None = None) -> None:
    text = (header + "\n" if header else "") + "\n".join(",".join(repr(float(x)) for x in r) for r in rows)
    path.write_text(text + "\n")


def test_batch_matches_python_api(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    chain = kinchain.load("panda")
    q = np.random.default_rng(3).uniform(-2, 2, (1000, 7))
    _write(tmp_path / "q.csv", q, header=",".join(chain.joint_names))
    code, _, err = run(capsys, "fk", "panda", "--q-file", str(tmp_path / "q.csv"), "--out", str(tmp_path / "p.csv"))
    assert code == 0
    assert "1,000 configurations" in err
    data = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1)
    T = chain.fk(q)
    np.testing.assert_allclose(data[:, :3], T[:, :3, 3], atol=1e-15)
    np.testing.assert_allclose(kinchain.coords.matrix_from_quat(data[:, 3:]), T[:, :3, :3], atol=1e-14)
    assert (tmp_path / "p.csv").read_text().splitlines()[0] == "x,y,z,qw,qx,qy,qz"


def test_batch_header_in_any_order_and_matrix_format(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    chain = kinchain.load("planar3r")
    q = np.random.default_rng(4).uniform(-3, 3, (50, 3))
    _write(tmp_path / "q.csv", q[:, [2, 0, 1]], header="joint3,joint1,joint2")
    code, out, _ = run(capsys, "fk", "planar3r", "--q-file", str(tmp_path / "q.csv"), "--out-format", "matrix")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("r11,")
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    T = chain.fk(q)
    np.testing.assert_allclose(data[:, :9], T[:, :3, :3].reshape(-1, 9), atol=1e-15)
    np.testing.assert_allclose(data[:, 9:], T[:, :3, 3], atol=1e-15)


def test_batch_degrees_and_whitespace(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "q.txt").write_text("# comment\n90 0 0\n\n0 90 0\n")
    code, out, _ = run(capsys, "fk", "planar3r", "--q-file", str(tmp_path / "q.txt"), "--degrees")
    assert code == 0
    data = np.array([[float(x) for x in ln.split(",")] for ln in out.splitlines()[1:]])
    np.testing.assert_allclose(data[:, :3], [[0, 3, 0], [1, 2, 0]], atol=1e-12)


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("0,0,0\n0,0\n0,0,0\n", "line 2: expected 3 values, got 2"),
        ("0,0,0\n0,0,0\n0,abc,0\n", "line 3, column 2: not a number: 'abc'"),
        ("0,0,0\nnan,0,0\n", "line 2, column 1: expected a finite number"),
        ("a,b,c\n0,0,0\n", "line 1 (header): no joint columns"),
        ("", "no configurations"),
    ],
)
def test_batch_bad_rows_leave_no_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, needle: str
) -> None:
    (tmp_path / "q.csv").write_text(content)
    out_file = tmp_path / "p.csv"
    code, _, err = run(capsys, "fk", "planar3r", "--q-file", str(tmp_path / "q.csv"), "--out", str(out_file))
    assert code == 2
    assert needle in err
    assert not out_file.exists()
    assert list(tmp_path.iterdir()) == [tmp_path / "q.csv"]  # no temporary file left behind


def test_batch_bad_row_deep_in_large_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = ["0.1,0.2,0.3"] * 150_000
    rows[123_456] = "0.1,,0.3"
    (tmp_path / "q.csv").write_text("\n".join(rows) + "\n")
    code, _, err = run(capsys, "fk", "planar3r", "--q-file", str(tmp_path / "q.csv"), "--out", str(tmp_path / "o.csv"))
    assert code == 2
    assert "line 123457, column 2: empty field, expected a number" in err
    assert not (tmp_path / "o.csv").exists()


def test_entry_point_subprocess_no_traceback() -> None:
    ok = subprocess.run([sys.executable, "-m", "kinchain", "fk", "ur5", "--q", "0", "0", "0", "0", "0", "0"],
                        capture_output=True, text=True, check=False)
    assert ok.returncode == 0, ok.stderr
    assert "T_sb" in ok.stdout
    bad = subprocess.run([sys.executable, "-m", "kinchain", "fk", "ur5", "--q", "0"],
                         capture_output=True, text=True, check=False)
    assert bad.returncode == 2
    assert bad.stderr.startswith("kinchain: error:")
    assert "Traceback" not in bad.stderr


def test_batch_progress_shown_on_a_terminal(tmp_path: Path) -> None:
    """On a terminal (a pseudo-terminal here) a long run shows a one-line progress display."""
    pty = pytest.importorskip("pty")
    import os

    rows = "\n".join(["0.1,0.2,0.3"] * 400_000) + "\n"
    (tmp_path / "q.csv").write_text(rows)
    leader, follower = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "kinchain", "fk", "planar3r", "--q-file", str(tmp_path / "q.csv"),
         "--out", str(tmp_path / "p.csv")],
        stderr=follower, stdout=subprocess.DEVNULL,
    )
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    assert proc.wait(timeout=120) == 0
    os.close(leader)
    text = b"".join(chunks).decode()
    assert "configurations" in text and "/s" in text and "\r" in text
    assert "400,000 configurations in" in text


def test_batch_output_has_ordinary_permissions(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import os

    (tmp_path / "q.csv").write_text("0,0,0\n")
    umask = os.umask(0o022)
    try:
        q_file, out_file = str(tmp_path / "q.csv"), str(tmp_path / "p.csv")
        code, _, _ = run(capsys, "fk", "planar3r", "--q-file", q_file, "--out", out_file)
        assert code == 0
    finally:
        os.umask(umask)
    assert (tmp_path / "p.csv").stat().st_mode & 0o777 == 0o644  # not the temporary file's 0600


def test_batch_not_utf8_is_one_line_and_no_output_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src, out = tmp_path / "q.csv", tmp_path / "p.csv"
    src.write_bytes(b"0,0,0\n0,0,\xff\n")
    code, _, err = run(capsys, "fk", "planar3r", "--q-file", str(src), "--out", str(out))
    assert code == 2
    assert err.strip().splitlines() == [f"kinchain: error: {src}: not UTF-8 text (invalid start byte)"]
    assert not out.exists() and list(tmp_path.iterdir()) == [src]


@pytest.mark.parametrize("value", ["-1e-3", "-1E+0", "-.5", "-1.", "-5.6e-17", "-2"])
def test_fk_negative_numbers_in_every_float_form_are_values(
    capsys: pytest.CaptureFixture[str], value: str
) -> None:
    # argparse's own pattern took `-1e-3` for an option ("unrecognized arguments")
    code, out, err = run(capsys, "fk", "ur5", "--q", "0", value, "0", "0", "0", "0", "--json")
    assert code == 0, err
    assert json.loads(out)["q"] == [0, float(value), 0, 0, 0, 0]


def test_no_option_looks_like_a_negative_number() -> None:
    # the wider pattern is only safe while no option of any command looks like a number
    import argparse

    from kinchain.cli import NEGATIVE_NUMBER, build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    options = [s for p in [parser, *sub.choices.values()] for a in p._actions for s in a.option_strings]
    assert len(options) > 100
    assert not [s for s in options if NEGATIVE_NUMBER.match(s)]
    assert NEGATIVE_NUMBER.match("-5.6e-17") and not NEGATIVE_NUMBER.match("-x")
    assert all(p._negative_number_matcher is NEGATIVE_NUMBER for p in sub.choices.values())
