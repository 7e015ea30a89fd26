"""The HTML reports (`kinchain iso9283 report --html`, `calibrate --html`, `evaluate --html`) in a
real headless browser: they load without console errors, every figure is drawn, the numbers of the
tables are those of the JSON report, the page fits a phone's width, and a robot, pose and file
named like markup show as text and run nothing.

Needs Debian's Chromium (``.ci/install-browser``), matplotlib (the ``plot`` extra) and playwright
(the ``view-test`` extra); skipped with the reason when one is missing. Playwright drives
/usr/bin/chromium (or $KINCHAIN_CHROMIUM); it never downloads a browser.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
import tempfile

import pytest

pytest.importorskip("matplotlib", reason="the plot extra (matplotlib) is not installed")
sync_api = pytest.importorskip("playwright.sync_api", reason="the view-test extra (playwright) is not installed")
CHROMIUM = os.environ.get("KINCHAIN_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
if not os.path.exists(CHROMIUM):
    pytest.skip("Chromium is not installed (run .ci/install-browser)", allow_module_level=True)

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from test_iso9283 import _plan, _simulated_run, _write  # noqa: E402

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]
HOSTILE = "<script>alert(1)</script>"
HOSTILE_POSE = '<img src=x onerror="alert(2)">'


@pytest.fixture(scope="module")
def browser():
    with tempfile.TemporaryDirectory() as profile, sync_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=FLAGS, headless=True,
                                                    timeout=60_000)
        try:
            yield ctx
        finally:
            ctx.close()


def _open(ctx, path, width=1200):
    """The page at `path` and the console errors, page errors, dialogs and requests it caused."""
    page = ctx.new_page()
    page.set_viewport_size({"width": width, "height": 900})
    events = {"errors": [], "dialogs": [], "requests": []}
    page.on("console", lambda m: events["errors"].append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: events["errors"].append(str(e)))
    page.on("dialog", lambda d: (events["dialogs"].append(d.message), d.dismiss()))
    page.on("request", lambda r: events["requests"].append(r.url))
    page.goto("file://" + str(path))
    page.wait_for_load_state("load")
    return page, events


def _check_page(page, events, n_images):
    assert events["errors"] == [] and events["dialogs"] == []
    # nothing fetched but the file itself (figures are data: URLs)
    assert [u for u in events["requests"] if not u.startswith(("file://", "data:"))] == []
    assert page.evaluate("document.querySelectorAll('script').length") == 0
    imgs = page.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight,"
                         " i.getBoundingClientRect().width])")
    assert len(imgs) == n_images
    for complete, w, h, shown in imgs:
        assert complete and w > 0 and h > 0 and shown > 0


def _cells(page, table_id):
    """Rows of a table: the cells' data-value (None where absent) and text."""
    return page.evaluate(
        """id => Array.from(document.querySelectorAll('#' + CSS.escape(id) + ' tbody tr')).map(tr =>
               Array.from(tr.cells).map(td => [td.getAttribute('data-value'), td.textContent]))""",
        table_id,
    )


def _hostile_run(tmp_path, cycles=20, seed=0, offset=(4e-4, -2e-4, 1e-4)):
    _, rows = _simulated_run(cycles=cycles, seed=seed, offset=offset)
    for r in rows:
        if r["pose_id"] == "P3":
            r["pose_id"] = HOSTILE_POSE
    return rows


def _hostile_robot(tmp_path):
    from kinchain.cli import main

    path = tmp_path / "robot.urdf"
    assert main(["export", "puma560", "-o", str(path)]) == 0
    text = path.read_text()
    text = re.sub(r'<robot name="[^"]*"', '<robot name="&lt;script&gt;alert(1)&lt;/script&gt;"', text)
    text = text.replace('"joint2"', '"&lt;b&gt;j2&lt;/b&gt;"')
    path.write_text(text)
    return path


def test_iso9283_report_in_the_browser(tmp_path, browser, capsys):
    from kinchain.cli import main

    robot = _hostile_robot(tmp_path)
    run = tmp_path / "run<b>x&amp;.csv"
    _write(run, _hostile_run(tmp_path))
    html, js, plan = tmp_path / "rep.html", tmp_path / "rep.json", tmp_path / "plan.json"
    plan.write_text(json.dumps(_plan("puma560").to_dict()))
    assert main(["iso9283", "report", str(run), "--robot", str(robot), "--plan", str(plan), "--html", str(html),
                 "--json", str(js)]) == 0
    capsys.readouterr()
    rep = json.loads(js.read_text())
    assert rep["provenance"]["robot"] == HOSTILE
    page, events = _open(browser, html)
    _check_page(page, events, n_images=4)  # error clouds, bars, drift, the robot
    body = page.inner_text("body")
    assert HOSTILE in page.inner_text("h1")
    assert HOSTILE_POSE in body and "<b>j2</b>" in body and "run<b>x&amp;.csv" in body
    assert page.evaluate("document.querySelectorAll('b, img:not([src^=\"data:\"])').length") == 0
    # the table holds the JSON's numbers: SI in data-value, mm in the text
    rows = _cells(page, "session-poses")
    assert len(rows) == len(rep["poses"]) == 5
    for row, p in zip(rows, rep["poses"], strict=True):
        assert row[0][1] == p["pose_id"]
        for col, key in ((2, "AP"), (4, "APx"), (5, "APy"), (6, "APz"), (7, "RP"), (10, "S_l")):
            assert float(row[col][0]) == p[key], key
            assert float(row[col][1]) == pytest.approx(p[key] * 1e3, abs=5.1e-5)
    vap = _cells(page, "session-vap")
    assert [float(r[2][0]) for r in vap] == [v["vAP"] for v in rep["vAP"]]
    dist = _cells(page, "session-distance")
    assert [float(dist[0][k][0]) for k in (3, 7)] == [rep["distance"][0]["AD"], rep["distance"][0]["RD"]]
    drift = _cells(page, "session-drift")
    assert [float(r[2][0]) for r in drift] == [d["dAP"] for d in rep["drift"]]
    assert page.inner_text("#provenance + dl").count(rep["provenance"]["sha256"]) == 1
    page.close()
    # a phone: the page does not overflow sideways (the tables scroll inside their box)
    page, events = _open(browser, html, width=390)
    _check_page(page, events, n_images=4)
    assert page.evaluate("document.documentElement.scrollWidth") <= 391
    page.close()


def test_before_and_after_side_by_side(tmp_path, browser, capsys):
    from kinchain.cli import main

    before, after = tmp_path / "before.csv", tmp_path / "after.csv"
    _write(before, _hostile_run(tmp_path, seed=1, offset=(2e-3, -1e-3, 5e-4)))
    _write(after, _hostile_run(tmp_path, seed=2))
    html, js = tmp_path / "cmp.html", tmp_path / "cmp.json"
    assert main(["iso9283", "report", str(after), "--before", str(before), "--html", str(html), "--json", str(js)]) == 0
    capsys.readouterr()
    rep = json.loads(js.read_text())
    page, events = _open(browser, html)
    _check_page(page, events, n_images=4)  # two cloud figures, bars, drift
    cmp = _cells(page, "compare-table")
    assert cmp[0][0][1].startswith("AP")
    assert float(cmp[0][1][0]) == rep["before"]["summary"]["AP_max"]
    assert float(cmp[0][2][0]) == rep["after"]["summary"]["AP_max"]
    for lab in ("before", "after"):
        rows = _cells(page, f"{lab}-poses")
        assert [float(r[2][0]) for r in rows] == [p["AP"] for p in rep[lab]["poses"]]
    page.close()


def test_calibration_and_evaluation_reports(tmp_path, browser, capsys):
    from kinchain.cli import main

    meas = tmp_path / "m.csv"
    assert main(["simulate", "puma560", "-o", str(meas), "-n", "40", "--seed", "2"]) == 0
    html, js, model = tmp_path / "cal.html", tmp_path / "cal.json", tmp_path / "cal.toml"
    assert main(["calibrate", "puma560", str(meas), "--holdout", "0.25", "--html", str(html), "--json", str(js),
                 "-o", str(model)]) == 0
    capsys.readouterr()
    rep = json.loads(js.read_text())
    page, events = _open(browser, html)
    _check_page(page, events, n_images=1)
    rows = _cells(page, "errors-table")
    assert [r[0][1] for r in rows] == ["fitting rows, before", "fitting rows, after", "held-out rows, before",
                                       "held-out rows, after"]
    assert float(rows[1][2][0]) == rep["errors"]["fit"]["after"]["pos_rms"]
    assert float(rows[3][2][0]) == rep["errors"]["holdout"]["after"]["pos_rms"]
    params = {r[0][1]: r for r in _cells(page, "parameters-table")}
    assert len(params) == len(rep["parameters"])
    page.close()
    html2, js2 = tmp_path / "ev.html", tmp_path / "ev.json"
    assert main(["evaluate", str(model), str(meas), "--html", str(html2), "--json", str(js2)]) == 0
    capsys.readouterr()
    ev = json.loads(js2.read_text())
    page, events = _open(browser, html2)
    _check_page(page, events, n_images=1)
    scores = {r[0][1]: float(r[1][0]) for r in _cells(page, "scores-table")}
    assert scores["position rms [mm]"] == ev["position"]["rms"]
    rows = _cells(page, "rows-table")
    assert [float(r[1][0]) for r in rows] == [r["position_error"] for r in ev["rows"]]
    page.close()
