"""`kinchain view` in a real headless browser: move a slider, read the printed pose.

Needs Debian's Chromium (``.ci/install-browser``) and the ``view`` and ``view-test`` extras
(viser, playwright); skipped with the reason when one is missing. Playwright drives
/usr/bin/chromium (or $KINCHAIN_CHROMIUM); it never downloads a browser.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

import kinchain
from kinchain.plot.view import pose_text

pytest.importorskip("viser", reason="the view extra (viser) is not installed")
sync_api = pytest.importorskip("playwright.sync_api", reason="the view-test extra (playwright) is not installed")
CHROMIUM = os.environ.get("KINCHAIN_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
if not os.path.exists(CHROMIUM):
    pytest.skip("Chromium is not installed (run .ci/install-browser)", allow_module_level=True)

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def view_server(tmp_path):
    """`kinchain view planar3r` in a subprocess; yields its URL; stops it with SIGINT."""
    port = _free_port()
    log = open(tmp_path / "view.log", "w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "kinchain", "view", "planar3r", "--port", str(port)],
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
    )
    url = None
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and url is None:
            if proc.poll() is not None:
                break
            log.seek(0)
            m = re.search(r"kinchain view: planar3r at (http://127\.0\.0\.1:\d+)", log.read())
            url = m.group(1) if m else None
            time.sleep(0.2)
        if url is None:
            log.seek(0)
            pytest.fail(f"kinchain view did not start:\n{log.read()}")
        yield url, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        log.close()


def test_slider_moves_chain_and_pose(view_server):
    url, proc = view_server
    chain = kinchain.load("planar3r")
    with tempfile.TemporaryDirectory() as profile, sync_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, args=FLAGS, headless=True, timeout=60_000
        )
        try:
            page = ctx.new_page()
            page.set_default_timeout(30_000)
            page.goto(url)
            # the pose at q = 0 is printed: tip at (3, 0, 0)
            pose = page.locator("pre", has_text="x = ")
            sync_api.expect(pose).to_contain_text("x = 3.0000 m")
            sliders = page.get_by_role("slider")
            sync_api.expect(sliders).to_have_count(3)
            # move joint 1 to its upper end (pi) with the keyboard
            first = sliders.first
            first.focus()
            first.press("End")
            sync_api.expect(first).to_have_attribute("aria-valuenow", re.compile(r"^3\.14"))
            values = [float(s.get_attribute("aria-valuenow")) for s in sliders.all()]
            expected = pose_text(chain, np.array(values))
            assert "x = -3.0000 m" in expected
            # the pose follows a slider after a round trip to the server and a redraw in
            # Chromium's software WebGL: its first one stalls ~4 s here, and over Playwright's
            # default 5 s on a loaded machine (a CI failure, 2026-12-21); what is checked is that
            # it follows, not how fast
            for line in expected.splitlines():
                sync_api.expect(pose).to_contain_text(line, timeout=30_000)
            # and one step back with the arrow key: q1 = pi - step, the pose follows
            first.press("ArrowLeft")
            sync_api.expect(first).not_to_have_attribute("aria-valuenow", re.compile(r"^3\.14159"))
            values = [float(s.get_attribute("aria-valuenow")) for s in sliders.all()]
            assert values[0] < np.pi
            for line in pose_text(chain, np.array(values)).splitlines():
                sync_api.expect(pose).to_contain_text(line, timeout=30_000)
        finally:
            ctx.close()
    assert proc.poll() is None  # still serving until stopped
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 0
