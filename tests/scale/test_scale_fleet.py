"""Fleet calibration (`kinchain.scale.fleet`, ``kinchain fleet calibrate``) on simulated robots:
each robot's fit recovers its true geometry, one robot's bad data is a per-robot error, the
parallel run equals the serial one to 1e-12, a rerun reuses unchanged robots (content hash)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from kinchain import KinchainError
from kinchain.calibration import simulate, write_measurements
from kinchain.calibration.simulate import random_configurations, simulate_measurements
from kinchain.cli import main
from kinchain.loader import load
from kinchain.scale import open_executor
from kinchain.scale.fleet import fleet_calibrate, read_fleet_manifest

CHAIN = load("ur5")
SIGMA = 2e-5
SESSIONS = (("2026-01-10", "fit"), ("2026-03-10", "holdout"), ("2026-06-10", "holdout"))


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three perturbed UR5s, each measured in three sessions; robot 'bad' has a malformed row."""
    root = tmp_path_factory.mktemp("fleet")
    (root / "data").mkdir()
    rows = ["robot,description,session,date,role"]
    for k, rid in enumerate(("a", "bad", "c")):
        sim = simulate(CHAIN, 30, sigma_pos=SIGMA, sigma_rot=SIGMA, seed=20 + k)
        for j, (date, role) in enumerate(SESSIONS):
            q = random_configurations(sim.nominal, 30, np.random.default_rng(100 * k + j))
            m = simulate_measurements(sim.true_model, q, sigma_pos=SIGMA, sigma_rot=SIGMA, seed=100 * k + j)
            name = f"data/{rid}_{j}.csv"
            write_measurements(root / name, m, joint_names=list(CHAIN.coordinate_names))
            rows.append(f"{rid},ur5,{name},{date},{role}")
    bad = root / "data/bad_0.csv"
    lines = bad.read_text().splitlines()
    lines[4] = lines[4].replace(",", ",x", 1)
    bad.write_text("\n".join(lines) + "\n")
    (root / "fleet.csv").write_text("\n".join(rows) + "\n")
    return root


@pytest.fixture(scope="module")
def serial(fleet: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    return fleet_calibrate(read_fleet_manifest(fleet / "fleet.csv"), tmp_path_factory.mktemp("serial"))


def test_bad_robot_reported_others_fine(serial: dict) -> None:
    by = {r["robot"]: r for r in serial["robots"]}
    assert [r["robot"] for r in serial["robots"]] == ["a", "bad", "c"]
    assert by["bad"]["status"] == "error" and "bad_0.csv" in by["bad"]["error"] and "line 5" in by["bad"]["error"]
    assert list(serial["errors"]) == ["bad"]
    for rid in ("a", "c"):
        r = by[rid]
        assert r["status"] == "ok" and r["converged"]
        # a good fit: the fit residual and the held-out error at the noise level (mm-level before)
        assert r["fit"]["position_rms_before"] > 1e-3
        assert r["fit"]["position_rms_after"] < 3 * SIGMA
        assert r["holdout_position_rms"] < 5 * SIGMA
        assert [s["date"] for s in r["sessions"]] == [d for d, _ in SESSIONS]
        assert all(s["nominal"]["position"]["rms"] > 10 * s["calibrated"]["position"]["rms"] for s in r["sessions"])
        assert len(r["drift"]) == 1 and Path(r["model"]).is_file()
        # the written model is what was fitted: it scores the same on a held-out session
        from kinchain.calibration import evaluate, read_measurements

        hold = r["sessions"][1]
        ev = evaluate(r["model"], read_measurements(hold["file"], CHAIN))
        assert ev.position["rms"] == pytest.approx(hold["calibrated"]["position"]["rms"], rel=1e-6)
    assert serial["outside_tolerance"] == []


def test_parallel_equals_serial(fleet: Path, serial: dict, tmp_path: Path) -> None:
    with open_executor("process", workers=2) as ex:
        par = fleet_calibrate(read_fleet_manifest(fleet / "fleet.csv"), tmp_path, executor=ex)
    for a, b in zip(serial["robots"], par["robots"], strict=True):
        assert a["status"] == b["status"] and a["robot"] == b["robot"]
        if a["status"] != "ok":
            assert a["error"] == b["error"]
            continue
        assert a["parameters"].keys() == b["parameters"].keys()
        diff = max(abs(a["parameters"][k] - b["parameters"][k]) for k in a["parameters"])
        assert diff <= 1e-12
        assert a["holdout_position_rms"] == pytest.approx(b["holdout_position_rms"], abs=1e-12)


def test_resume_by_content_hash(fleet: Path, tmp_path: Path) -> None:
    jobs = read_fleet_manifest(fleet / "fleet.csv")
    first = fleet_calibrate(jobs, tmp_path)
    res_a, res_c = tmp_path / "robots/a/result.json", tmp_path / "robots/c/result.json"
    stamp = {p: os.stat(p).st_mtime_ns for p in (res_a, res_c)}
    again = fleet_calibrate(jobs, tmp_path)
    assert again["robots"] == first["robots"]
    assert {p: os.stat(p).st_mtime_ns for p in (res_a, res_c)} == stamp  # reused, not recomputed
    # a changed session of robot c: c is recomputed (another hash), a is reused
    data = tmp_path / "c_copy"
    data.mkdir()
    for j in range(3):
        (data / f"c_{j}.csv").write_bytes((fleet / f"data/c_{j}.csv").read_bytes())
    text = (data / "c_2.csv").read_text().splitlines()
    (data / "c_2.csv").write_text("\n".join(text[:-1]) + "\n")  # one row fewer
    manifest = (fleet / "fleet.csv").read_text().replace("data/c_", str(data) + "/c_")
    (tmp_path / "fleet2.csv").write_text(manifest)
    third = fleet_calibrate(read_fleet_manifest(tmp_path / "fleet2.csv"), tmp_path)
    assert os.stat(res_a).st_mtime_ns == stamp[res_a]
    assert os.stat(res_c).st_mtime_ns != stamp[res_c]
    c_old, c_new = first["robots"][2], third["robots"][2]
    assert c_old["hash"] != c_new["hash"] and c_new["sessions"][2]["calibrated"]["rows"] == 29


def test_cli_fleet_reports_and_yaml(fleet: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    yaml = pytest.importorskip("yaml")
    out = tmp_path / "out"
    rc = main(["fleet", "calibrate", str(fleet / "fleet.csv"), "--out", str(out), "--workers", "1",
               "--tolerance", "1e-6"])
    text = capsys.readouterr().out
    assert rc == 1  # one robot failed, the others are outside a tolerance of 1 µm
    assert "bad              ERROR" in text and "outside the tolerance: a, c" in text
    report = json.loads((out / "fleet.json").read_text())
    assert report["outside_tolerance"] == ["a", "c"] and (out / "fleet.png").stat().st_size > 10_000
    assert (out / "fleet.txt").read_text() == text
    robots: dict = {}
    for line in (fleet / "fleet.csv").read_text().splitlines()[1:]:
        rid, desc, f, d, role = line.split(",")
        robots.setdefault(rid, {"id": rid, "description": desc, "sessions": []})["sessions"].append(
            {"file": f, "date": d, "role": role})
    (fleet / "fleet.yaml").write_text(yaml.safe_dump({"robots": list(robots.values())}))
    a = read_fleet_manifest(fleet / "fleet.csv")
    b = read_fleet_manifest(fleet / "fleet.yaml")
    assert [(j.id, j.description, [(s.file, s.date, s.role) for s in j.sessions]) for j in a] == \
        [(j.id, j.description, [(s.file, s.date, s.role) for s in j.sessions]) for j in b]


@pytest.mark.parametrize(("row", "message"), [
    ("a,ur5,x.csv,2026-13-01,fit", "line 2: date: expected an ISO date"),
    ("a,ur5,x.csv,2026-01-01,train", "line 2: role: expected one of fit, holdout"),
    ("a b,ur5,x.csv,2026-01-01,fit", "robot id 'a b'"),
])
def test_bad_manifest_names_line(tmp_path: Path, row: str, message: str) -> None:
    (tmp_path / "m.csv").write_text("robot,description,session,date,role\n" + row + "\n")
    with pytest.raises(KinchainError, match=message):
        read_fleet_manifest(tmp_path / "m.csv")


def test_robot_without_fit_session_is_an_error(fleet: Path, tmp_path: Path) -> None:
    text = "robot,description,session,date,role\n" + f"z,ur5,{fleet}/data/a_1.csv,2026-01-01,holdout\n"
    (tmp_path / "m.csv").write_text(text)
    report = fleet_calibrate(read_fleet_manifest(tmp_path / "m.csv"), tmp_path / "o")
    assert "no fitting session" in report["errors"]["z"]


def test_dask_local_cluster_equals_serial(fleet: Path, serial: dict, tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    with open_executor("dask", workers=2) as ex:
        par = fleet_calibrate(read_fleet_manifest(fleet / "fleet.csv"), tmp_path, executor=ex)
    for a, b in zip(serial["robots"], par["robots"], strict=True):
        assert a["status"] == b["status"]
        if a["status"] == "ok":
            assert max(abs(a["parameters"][k] - b["parameters"][k]) for k in a["parameters"]) <= 1e-12
