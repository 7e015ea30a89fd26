"""Fleets: calibrate every robot of a manifest on its fitting sessions, evaluate it on its
held-out sessions, write its model, and report the fleet (``kinchain fleet calibrate``).

The manifest is a table, one row per measurement session (CSV/TSV with a header, or YAML)::

    robot,description,session,date,role
    cell3_a,robots/cell3_a.toml,data/cell3_a_2026-03.csv,2026-03-02,fit
    cell3_a,robots/cell3_a.toml,data/cell3_a_2026-06.csv,2026-06-11,holdout

``robot`` the robot's id (letters, digits, ``._-``), ``description`` a built-in name, a
description file or a URDF (``description``/``session`` paths relative to the manifest),
``session`` a measurement table (`kinchain.calibration.read_measurements`), ``date`` its ISO
date (YYYY-MM-DD), ``role`` ``fit`` or ``holdout``. In YAML: ``robots: [{id, description,
sessions: [{file, date, role}]}]``.

Each robot is one task (`calibrate_robot`) that calls `kinchain.calibration.calibrate` on the
rows of its fitting sessions (in manifest order) and `kinchain.calibration.evaluate` on every
session (the calibrated and the nominal model), and writes ``robots/<id>/model.toml`` and
``robots/<id>/result.json`` atomically. A robot's bad data (a missing file, a malformed row,
a fit that fails) gives a per-robot error in the report and never stops the fleet. A result
carries the SHA-256 of its inputs (the description file's bytes, not of files it includes;
the session files' bytes, dates, roles, options, kinchain version): a rerun reuses a robot's
result when that hash is unchanged (resume). The tasks are independent and deterministic, so
the fleet equals a serial run.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import itertools
import json
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kinchain._atomic import write_atomic
from kinchain._table import open_table, read_header, split_fields, table_lines
from kinchain._validation import KinchainError

__all__ = [
    "ROLES",
    "RobotJob",
    "Session",
    "calibrate_robot",
    "fleet_calibrate",
    "fleet_figure",
    "fleet_text",
    "job_hash",
    "read_fleet_manifest",
]

ROLES = ("fit", "holdout")
_ID = re.compile(r"[A-Za-z0-9_.-]+")
_CSV_COLUMNS = {"robot": ("robot", "id", "robot_id"), "description": ("description", "model", "urdf"),
                "session": ("session", "file", "measurements"), "date": ("date",), "role": ("role",)}


@dataclass(frozen=True)
class Session:
    """One measurement session: its file, ISO date, role (fit or holdout) and manifest place."""

    file: str
    date: str
    role: str
    where: str = ""


@dataclass(frozen=True)
class RobotJob:
    """One robot of a fleet: id, description (name or path) and its sessions."""

    id: str
    description: str
    sessions: tuple[Session, ...]
    where: str = ""


def _resolve(base: Path, text: str) -> str:
    p = Path(text)
    if p.is_absolute():
        return str(p)
    candidate = base / p
    # a built-in robot name ("ur5") is no path: keep it when no such file exists
    return str(candidate) if candidate.exists() or "/" in text or p.suffix else text


def _check_session(s: Session) -> None:
    if s.role not in ROLES:
        raise KinchainError(f"{s.where}: role: expected one of {', '.join(ROLES)}, got {s.role!r}")
    try:
        datetime.date.fromisoformat(s.date)
    except ValueError:
        raise KinchainError(f"{s.where}: date: expected an ISO date YYYY-MM-DD, got {s.date!r}") from None


def read_fleet_manifest(path: str | os.PathLike[str]) -> list[RobotJob]:
    """The robots of a fleet manifest (CSV/TSV table or YAML, see the module docstring), in
    the order of their first row; errors name the file and the line."""
    p = Path(path)
    base = p.parent
    jobs: dict[str, dict[str, Any]] = {}
    if p.suffix.lower() in (".yaml", ".yml"):
        from kinchain._optional import require

        yaml = require("yaml", "yaml", "a YAML fleet manifest")
        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise KinchainError(f"{path}: no such file") from None
        except yaml.YAMLError as exc:
            raise KinchainError(f"{path}: not valid YAML ({exc})") from None
        robots = data.get("robots") if isinstance(data, dict) else None
        if not isinstance(robots, list):
            raise KinchainError(f"{path}: expected a mapping with a list 'robots'")
        for k, r in enumerate(robots):
            where = f"{path}: robots[{k}]"
            if not isinstance(r, dict) or not {"id", "description", "sessions"} <= set(r):
                raise KinchainError(f"{where}: expected id, description and sessions")
            sessions = []
            for j, s in enumerate(r["sessions"] or []):
                if not isinstance(s, dict) or not {"file", "date", "role"} <= set(s):
                    raise KinchainError(f"{where}.sessions[{j}]: expected file, date and role")
                sessions.append(Session(_resolve(base, str(s["file"])), str(s["date"]), str(s["role"]),
                                        f"{where}.sessions[{j}]"))
            rid = str(r["id"])
            if rid in jobs:
                raise KinchainError(f"{where}: robot {rid!r} given twice")
            jobs[rid] = {"description": _resolve(base, str(r["description"])), "sessions": sessions, "where": where}
    else:
        fh = open_table(str(path))
        with fh:
            lines = table_lines(fh, str(path))
            lineno, sep, header = read_header(lines, str(path), "an empty fleet manifest")
            col = {}
            for key, names in _CSV_COLUMNS.items():
                found = [h for h in header if h.lower() in names]
                if not found:
                    raise KinchainError(f"{path}: line {lineno} (header): no column {key!r} "
                                        f"(expected robot, description, session, date, role; got {', '.join(header)})")
                col[key] = header.index(found[0])
            for ln, text in lines:
                fields = split_fields(text, sep)
                where = f"{path}: line {ln}"
                if len(fields) != len(header):
                    raise KinchainError(f"{where}: expected {len(header)} fields, got {len(fields)}")
                rid, desc = fields[col["robot"]], _resolve(base, fields[col["description"]])
                s = Session(_resolve(base, fields[col["session"]]), fields[col["date"]], fields[col["role"]].lower(),
                            where)
                job = jobs.setdefault(rid, {"description": desc, "sessions": [], "where": where})
                if job["description"] != desc:
                    raise KinchainError(f"{where}: robot {rid!r} has another description than on {job['where']}")
                job["sessions"].append(s)
    out = []
    for rid, entry in jobs.items():
        if not _ID.fullmatch(rid):
            raise KinchainError(f"{entry['where']}: robot id {rid!r}: expected letters, digits, '.', '_' or '-'")
        for session in entry["sessions"]:
            _check_session(session)
        out.append(RobotJob(rid, entry["description"], tuple(entry["sessions"]), entry["where"]))
    if not out:
        raise KinchainError(f"{path}: no robots")
    return out


def _file_digest(path: str) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except OSError as exc:
        return f"unreadable: {exc.strerror or exc}"
    return h.hexdigest()


def job_hash(job: RobotJob, options: dict[str, Any]) -> str:
    """SHA-256 of a robot's inputs: description (file bytes or name), sessions (file bytes,
    dates, roles), the calibration options and the kinchain version."""
    from kinchain import __version__

    desc = _file_digest(job.description) if os.path.isfile(job.description) else f"name:{job.description}"
    data = {"description": desc, "sessions": [[_file_digest(s.file), s.date, s.role] for s in job.sessions],
            "options": options, "kinchain": __version__}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _concat(parts: Sequence[Any]) -> Any:
    """The rows of several `Measurements` as one (orientations kept if every part has them)."""
    from kinchain.calibration.measurements import Measurements

    if len(parts) == 1:
        return parts[0]
    rot = all(m.rotation is not None for m in parts)

    def cat(name: str) -> Any:
        vals = [getattr(m, name) for m in parts]
        return None if any(v is None for v in vals) else np.concatenate(vals)

    return Measurements(q=cat("q"), position=cat("position"), rotation=cat("rotation") if rot else None,
                        sigma_pos=cat("sigma_pos"), sigma_rot=cat("sigma_rot") if rot else None,
                        lines=np.arange(1, sum(m.n_poses for m in parts) + 1),
                        source=" + ".join(m.source for m in parts))


def _stats(ev: Any) -> dict[str, Any]:
    return {"position": dict(ev.position), "rotation": None if ev.rotation is None else dict(ev.rotation),
            "rows": int(ev.position_error.shape[0])}


def calibrate_robot(job: RobotJob, options: dict[str, Any], out: str) -> dict[str, Any]:
    """Task: calibrate and evaluate one robot, write its model and result (see the module
    docstring); returns the result. Bad data of this robot gives ``status: "error"`` with the
    message, never an exception; an unchanged result on disk (same input hash) is reused."""
    digest = job_hash(job, options)
    folder = Path(out) / "robots" / job.id
    rpath = folder / "result.json"
    try:
        old = json.loads(rpath.read_text(encoding="utf-8"))
        if old.get("hash") == digest and old.get("status") == "ok":
            return dict(old)
    except (OSError, ValueError):
        pass
    base: dict[str, Any] = {"robot": job.id, "description": job.description, "hash": digest}
    try:
        res = _calibrate(job, options, folder)
    except Exception as exc:
        msg = str(exc) or type(exc).__name__
        return {**base, "status": "error", "error": f"{type(exc).__name__}: {msg}" if not isinstance(
            exc, KinchainError) else msg}
    result = {**base, "status": "ok", **res}
    folder.mkdir(parents=True, exist_ok=True)
    write_atomic(rpath, json.dumps(result, indent=1, sort_keys=True) + "\n")
    return result


def _calibrate(job: RobotJob, options: dict[str, Any], folder: Path) -> dict[str, Any]:
    from kinchain.calibration import calibrate, evaluate, read_measurements
    from kinchain.description import dumps_description
    from kinchain.loader import load

    fits = [s for s in job.sessions if s.role == "fit"]
    if not fits:
        raise KinchainError(f"{job.where}: robot {job.id!r} has no fitting session (role fit)")
    chain = load(job.description)
    data = {s.file: read_measurements(s.file, chain) for s in job.sessions}
    res = calibrate(chain, _concat([data[s.file] for s in fits]), level=options.get("level", "full"))
    sessions: list[dict[str, Any]] = []
    for ses in sorted(job.sessions, key=lambda x: (x.date, x.role, x.file)):
        m = data[ses.file]
        sessions.append({"file": ses.file, "date": ses.date, "role": ses.role,
                         "calibrated": _stats(evaluate(res, m, register=options.get("register"))),
                         "nominal": _stats(evaluate(chain, m, register=options.get("register")))})
    hold = [x for x in sessions if x["role"] == "holdout"]
    drift = [{"from": a["date"], "to": b["date"],
              "position_rms_change": b["calibrated"]["position"]["rms"] - a["calibrated"]["position"]["rms"]}
             for a, b in itertools.pairwise(hold)]
    # the model is written once everything of this robot succeeded (never beside an error)
    folder.mkdir(parents=True, exist_ok=True)
    write_atomic(folder / "model.toml", dumps_description(res.model, "toml"))
    return {
        "converged": bool(res.converged),
        "fit": {"rows": int(sum(data[s.file].n_poses for s in fits)),
                "position_rms_before": float(res.fit_before.pos_rms),
                "position_rms_after": float(res.fit_after.pos_rms)},
        "parameters": {p["name"]: float(p["estimate"]) for p in res.parameters},
        "model": str(folder / "model.toml"),
        "sessions": sessions,
        "holdout_position_rms": max((x["calibrated"]["position"]["rms"] for x in hold), default=None),
        "drift": drift,
        "warnings": [str(w) for w in res.warnings],
    }


def fleet_calibrate(
    jobs: Sequence[RobotJob],
    out: str | os.PathLike[str],
    *,
    options: dict[str, Any] | None = None,
    tolerance: float = 1e-3,
    executor: Any = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Calibrate every robot of `jobs` (one task each, on `executor`; None: here, one after
    the other) and return the fleet report (also written as ``fleet.json`` in `out`).

    `tolerance` (m): a robot whose worst held-out position RMS exceeds it is listed as outside.
    """
    from kinchain.scale.executor import run_tasks

    if not (np.isfinite(tolerance) and tolerance > 0):
        raise KinchainError(f"--tolerance: expected a positive length in m, got {tolerance!r}")
    options = dict(options or {})
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    task = functools.partial(calibrate_robot, options=options, out=str(root))
    results = []
    for k, (_, r) in enumerate(run_tasks(task, list(jobs), executor, window=max(4, len(jobs)))):
        results.append(r)
        if progress is not None:
            progress(k + 1, len(jobs))
    outside = [r["robot"] for r in results if r["status"] == "ok" and r["holdout_position_rms"] is not None
               and r["holdout_position_rms"] > tolerance]
    report = {"format": "kinchain-fleet-report/1", "tolerance_m": tolerance, "options": options,
              "robots": results, "outside_tolerance": outside,
              "errors": {r["robot"]: r["error"] for r in results if r["status"] == "error"}}
    write_atomic(root / "fleet.json", json.dumps(report, indent=1, sort_keys=True) + "\n")
    return report


def fleet_text(report: dict[str, Any]) -> str:
    """The fleet report as text: one line per robot (mm), then the robots outside the
    tolerance and the errors."""
    tol = report["tolerance_m"]
    lines = [f"fleet of {len(report['robots'])} robots; tolerance {tol * 1e3:.4g} mm (worst held-out "
             "position RMS)",
             f"{'robot':<16} {'status':<8} {'fit before':>11} {'fit after':>10} {'holdout':>10} "
             f"{'drift':>10}  sessions"]
    for r in report["robots"]:
        if r["status"] != "ok":
            lines.append(f"{r['robot']:<16} {'ERROR':<8} {r['error']}")
            continue
        h = r["holdout_position_rms"]
        d = r["drift"][-1]["position_rms_change"] if r["drift"] else None
        flag = "  OUTSIDE" if r["robot"] in report["outside_tolerance"] else ""
        before, after = r["fit"]["position_rms_before"] * 1e3, r["fit"]["position_rms_after"] * 1e3
        hold = "-" if h is None else f"{h * 1e3:.4f}"
        drift = "-" if d is None else f"{d * 1e3:+.4f}"
        lines.append(f"{r['robot']:<16} {'ok':<8} {before:>8.4f} mm {after:>7.4f} mm {hold:>7} mm {drift:>7} mm"
                     f"  {len(r['sessions'])}{flag}")
    lines.append(f"outside the tolerance: {', '.join(report['outside_tolerance']) or 'none'}")
    lines.append(f"errors: {len(report['errors'])}" + "".join(f"\n  {k}: {v}" for k, v in report["errors"].items()))
    return "\n".join(lines) + "\n"


def fleet_figure(report: dict[str, Any]) -> Any:
    """One picture: the worst held-out position RMS per robot (bars, the tolerance line, robots
    outside it in red, failed robots marked) and the held-out RMS of each robot over time."""
    from kinchain.plot import style

    style.require_matplotlib()
    fig, _ = style.new_figure("2d", size=(11.0, 4.6), dpi=110)
    fig.clear()
    a1, a2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    tol = report["tolerance_m"] * 1e3
    robots = report["robots"]
    names = [r["robot"] for r in robots]
    vals = [(r.get("holdout_position_rms") or 0.0) * 1e3 if r["status"] == "ok" else 0.0 for r in robots]
    colors = ["#c0392b" if n in report["outside_tolerance"] else ("0.75" if r["status"] != "ok" else "#2e6fba")
              for n, r in zip(names, robots, strict=True)]
    a1.bar(range(len(names)), vals, color=colors)
    for i, r in enumerate(robots):
        if r["status"] != "ok":
            a1.text(i, tol * 0.05, "error", rotation=90, ha="center", va="bottom", fontsize=8, color="0.2")
    a1.axhline(tol, color="0.2", linestyle="--", linewidth=1.0, label=f"tolerance {tol:.3g} mm")
    a1.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=8)
    a1.set_ylabel("worst held-out position RMS [mm]")
    a1.set_title("accuracy per robot (red: outside the tolerance)", fontsize=10)
    a1.legend(fontsize=8, frameon=False)
    for r in robots:
        if r["status"] != "ok":
            continue
        hold = [s for s in r["sessions"] if s["role"] == "holdout"]
        if hold:
            dates = [datetime.date.fromisoformat(s["date"]) for s in hold]
            a2.plot(dates, [s["calibrated"]["position"]["rms"] * 1e3 for s in hold], marker="o", linewidth=1.0,
                    label=r["robot"])
    a2.axhline(tol, color="0.2", linestyle="--", linewidth=1.0)
    a2.set_ylabel("held-out position RMS [mm]")
    a2.set_title("accuracy over time (drift between campaigns)", fontsize=10)
    a2.tick_params(axis="x", labelrotation=30, labelsize=8)
    if len(robots) <= 12:
        a2.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    return fig
