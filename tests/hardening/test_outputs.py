"""Outputs: links followed, devices and FIFOs written through, modes kept, read-only files,
directories and sockets refused, inputs never overwritten, temporary files removed on
SIGTERM/SIGHUP."""

from __future__ import annotations

import os
import signal
import socket
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from kinchain import KinchainError
from kinchain._atomic import atomic_output, write_atomic
from kinchain.cli import main

DATA = Path(__file__).parent.parent / "urdf" / "data"


def _no_temporaries(folder: Path) -> None:
    left = [p.name for p in folder.iterdir() if p.name.startswith(".")]
    assert not left, left


def test_symlink_is_followed_and_stays(tmp_path):
    target = tmp_path / "real.txt"
    target.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(target.name)
    write_atomic(link, "new")
    assert link.is_symlink() and os.readlink(link) == "real.txt"
    assert target.read_text() == "new"
    _no_temporaries(tmp_path)


def test_dangling_symlink_creates_its_target(tmp_path):
    (tmp_path / "sub").mkdir()
    link = tmp_path / "link.txt"
    link.symlink_to("sub/made.txt")
    write_atomic(link, "x")
    assert link.is_symlink() and (tmp_path / "sub" / "made.txt").read_text() == "x"


def test_mode_is_kept(tmp_path):
    p = tmp_path / "secret.txt"
    p.write_text("old")
    p.chmod(0o600)
    write_atomic(p, "new")
    assert stat.S_IMODE(p.stat().st_mode) == 0o600 and p.read_text() == "new"
    p.chmod(0o640)
    write_atomic(p, "newer")
    assert stat.S_IMODE(p.stat().st_mode) == 0o640


def test_hard_links_are_written_through(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old")
    os.link(a, b)
    write_atomic(b, "new")
    assert a.read_text() == "new" and a.stat().st_nlink == 2
    assert os.path.samefile(a, b)


def test_read_only_file_is_refused_even_for_root(tmp_path):
    p = tmp_path / "ro.txt"
    p.write_text("keep")
    p.chmod(0o444)
    with pytest.raises(KinchainError, match="read-only"):
        write_atomic(p, "new")
    assert p.read_text() == "keep"


def test_directory_and_socket_are_refused(tmp_path):
    with pytest.raises(KinchainError, match="is a directory"):
        write_atomic(tmp_path, "x")
    sock_path = tmp_path / "s.sock"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(sock_path))
        with pytest.raises(KinchainError, match="socket"):
            write_atomic(sock_path, "x")
        assert stat.S_ISSOCK(sock_path.stat().st_mode)


def test_devices_are_written_through(tmp_path):
    write_atomic("/dev/null", "discarded")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    _no_temporaries(tmp_path)


def test_fifo_is_written_through(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    write_atomic(fifo, "through the pipe")
    reader.join(10)
    assert got == [b"through the pipe"]
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    _no_temporaries(tmp_path)


def test_failed_write_leaves_the_target(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("keep")
    with pytest.raises(RuntimeError), atomic_output(p) as tmp:
        tmp.write_text("partial")
        raise RuntimeError("boom")
    assert p.read_text() == "keep"
    _no_temporaries(tmp_path)


def test_cli_writes_through_dev_stdout_and_null(capfd):
    assert main(["export", "ur5", "-o", "/dev/null"]) == 0
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    rc = subprocess.run(
        [sys.executable, "-m", "kinchain", "export", "ur5", "-o", "/dev/stdout"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert rc.returncode == 0 and rc.stdout.startswith("<?xml")


@pytest.mark.parametrize("how", ["same", "symlink", "hardlink"])
def test_output_on_an_input_is_refused(tmp_path, capsys, how):
    src = tmp_path / "robot.urdf"
    src.write_text((DATA / "test_robot.urdf").read_text())
    out = {"same": src, "symlink": tmp_path / "l.urdf", "hardlink": tmp_path / "h.urdf"}[how]
    if how == "symlink":
        out.symlink_to(src)
    elif how == "hardlink":
        os.link(src, out)
    before = src.read_bytes()
    rc = main(["export", str(src), "--tip", "link4", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "is the input file" in err and err.count("\n") == 1
    assert src.read_bytes() == before


def test_description_output_on_its_input_is_refused(tmp_path, capsys):
    src = tmp_path / "ur5.toml"
    assert main(["dh", "ur5", "-o", str(src)]) == 0
    capsys.readouterr()
    before = src.read_bytes()
    assert main(["dh", str(src), "-o", str(src)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert src.read_bytes() == before


def test_plot_output_checked_before_work(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    ro = tmp_path / "ro.png"
    ro.write_bytes(b"keep")
    ro.chmod(0o444)
    assert main(["plot", "planar3r", "-o", str(ro)]) == 2
    assert "read-only" in capsys.readouterr().err
    assert ro.read_bytes() == b"keep"


# The child sets Python's own Ctrl-C handler (what a process started from a terminal has): one
# started with SIGINT ignored (a shell's background job, or a parent that ignores it) inherits
# that, Python then installs no handler, and the SIGINT case waited out the 60 s sleep (seen once
# in a full run). It sleeps in short steps: the kernel may hand a process's signal to any of its
# threads (numpy's OpenBLAS starts some at import), and then only the thread that got it wakes;
# Python runs the handler in the main thread when that next runs bytecode, so one 60 s sleep
# outlasted the test's timeout (seen again, for SIGINT, in a full run).
SLOW_WRITER = """
import argparse, signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
from kinchain import cli
from kinchain._atomic import atomic_output

def slow(args):
    with atomic_output(sys.argv[1]) as tmp:
        tmp.write_text("partial")
        print("ready", flush=True)
        for _ in range(600):
            time.sleep(0.1)
    return 0

with cli._signals_unwind():
    sys.exit(cli._run(argparse.Namespace(func=slow)))
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_signals_remove_temporary_files(tmp_path, sig):
    target = tmp_path / "out.csv"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITER, str(target)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    assert any(p.name.startswith(".out.csv.") for p in tmp_path.iterdir())
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == (130 if sig == signal.SIGINT else 128 + sig), err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
