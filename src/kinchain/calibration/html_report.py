"""Self-contained HTML reports a person can hand over: ISO 9283 test runs (`kinchain iso9283
report --html`), calibrations (`kinchain calibrate --html`) and evaluations (`kinchain
evaluate --html`).

One file, nothing fetched when it is opened (no script, no font, no style sheet from a
network; figures are PNG images inside the file as ``data:`` URLs), readable on a laptop and
a phone (the tables scroll sideways inside their box, the figures shrink to the width). Every
text that comes from an input (robot, link, joint and pose names, file and column names,
messages quoting them) passes through `html.escape`, and the page holds no script at all, so
a robot named ``<script>…</script>`` shows as text. Every number of a table carries its SI
value, exactly as the JSON report writes it, in a ``data-value`` attribute (the text shows mm
and degrees). The figures need matplotlib (the ``plot`` extra); without it the report says
so and has the tables only.
"""

from __future__ import annotations

import base64
import datetime as _dt
import hashlib
import html
import io
import math
import os
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from kinchain._validation import KinchainError

__all__ = [
    "Page",
    "calibration_html",
    "evaluation_html",
    "figure_png",
    "iso9283_html",
    "provenance",
]

_DEG = 180.0 / math.pi

_CSS = """
:root { color-scheme: light; --fg: #1b1b1b; --muted: #5a5a5a; --line: #d0d0d0; --head: #f1f3f5; }
* { box-sizing: border-box; }
body { margin: 0 auto; max-width: 72rem; padding: 1rem; font: 15px/1.45 system-ui, -apple-system,
  "Segoe UI", Roboto, Helvetica, Arial, sans-serif; color: var(--fg); background: #fff; }
h1 { font-size: 1.5rem; margin: 0.2rem 0 0.6rem; overflow-wrap: anywhere; }
h2 { font-size: 1.2rem; margin: 1.6rem 0 0.5rem; border-bottom: 1px solid var(--line); overflow-wrap: anywhere; }
h3 { font-size: 1.05rem; margin: 1rem 0 0.4rem; overflow-wrap: anywhere; }
p, li { overflow-wrap: anywhere; }
.muted { color: var(--muted); }
.scroll { overflow-x: auto; -webkit-overflow-scrolling: touch; margin: 0.4rem 0 0.8rem; }
table { border-collapse: collapse; font-variant-numeric: tabular-nums; font-size: 0.9rem; }
caption { text-align: left; color: var(--muted); padding: 0.2rem 0; caption-side: top; }
th, td { border: 1px solid var(--line); padding: 0.25rem 0.5rem; text-align: right; white-space: nowrap; }
th { background: var(--head); }
td.text, th.text { text-align: left; white-space: normal; overflow-wrap: break-word; min-width: 3.5rem; }
figure { margin: 0.8rem 0; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid var(--line); }
figcaption { color: var(--muted); font-size: 0.85rem; margin-top: 0.3rem; }
pre { background: #f7f7f7; border: 1px solid var(--line); padding: 0.6rem; overflow-x: auto;
  font-size: 0.8rem; white-space: pre; }
.cols { display: grid; grid-template-columns: repeat(auto-fit, minmax(min(100%, 30rem), 1fr)); gap: 1rem; }
dl.prov { display: grid; grid-template-columns: max-content 1fr; gap: 0.2rem 1rem; }
dl.prov dt { font-weight: 600; }
dl.prov dd { margin: 0; overflow-wrap: anywhere; font-family: ui-monospace, monospace; }
@media (max-width: 40rem) { body { padding: 0.6rem; font-size: 14px; } th, td { padding: 0.2rem 0.35rem; } }
@media print { .scroll { overflow: visible; } }
"""


def esc(x: Any) -> str:
    """Text for HTML (``&``, ``<``, ``>``, quotes escaped)."""
    return html.escape(str(x), quote=True)


def provenance(path: str | None, *, robot: str | None = None, command: str | None = None) -> dict[str, Any]:
    """Where a report's data came from: file, size, sha256, the date of the report (UTC),
    robot, kinchain version and the command."""
    from kinchain import __version__

    out: dict[str, Any] = {"file": path}
    if path is not None and path != "-" and os.path.isfile(path):
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        out["sha256"] = h.hexdigest()
        out["bytes"] = os.path.getsize(path)
        out["modified"] = _dt.datetime.fromtimestamp(os.path.getmtime(path), _dt.timezone.utc).isoformat(
            timespec="seconds")
    out["date"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    out["robot"] = robot
    out["kinchain"] = __version__
    if command is not None:
        out["command"] = command
    return out


def figure_png(fig: Any, dpi: float = 96.0) -> bytes:
    """A matplotlib figure as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _num(v: Any, scale: float = 1.0, digits: int = 4, signed: bool = False) -> str:
    """A table cell with the SI value in data-value and the scaled value shown."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return '<td class="na">–</td>'
    v = float(v)
    shown = f"{v * scale:+.{digits}f}" if signed else f"{v * scale:.{digits}f}"
    return f'<td data-value="{v!r}">{shown}</td>'


class Page:
    """An HTML page built from sections; `render` gives the document."""

    def __init__(self, title: str) -> None:
        self.title = title
        self.parts: list[str] = []

    def h2(self, text: str, id: str | None = None) -> None:
        ident = f' id="{esc(id)}"' if id else ""
        self.parts.append(f"<h2{ident}>{esc(text)}</h2>")

    def h3(self, text: str) -> None:
        self.parts.append(f"<h3>{esc(text)}</h3>")

    def p(self, text: str, cls: str | None = None) -> None:
        c = f' class="{cls}"' if cls else ""
        self.parts.append(f"<p{c}>{esc(text)}</p>")

    def pre(self, text: str) -> None:
        self.parts.append(f"<pre>{esc(text)}</pre>")

    def raw(self, markup: str) -> None:
        """Markup built here from escaped parts (never input text)."""
        self.parts.append(markup)

    def table(self, headers: Sequence[str], rows: Iterable[Sequence[str]], caption: str = "",
              id: str | None = None) -> None:
        """A table; `rows` hold cells made by `text_cell` / `_num` (already markup)."""
        ident = f' id="{esc(id)}"' if id else ""
        cap = f"<caption>{esc(caption)}</caption>" if caption else ""
        head = "".join(f'<th scope="col"{" class=text" if k == 0 else ""}>{esc(h)}</th>'
                       for k, h in enumerate(headers))
        body = "".join("<tr>" + "".join(r) + "</tr>" for r in rows)
        self.parts.append(f'<div class="scroll"><table{ident}>{cap}<thead><tr>{head}</tr></thead>'
                          f"<tbody>{body}</tbody></table></div>")

    def figure(self, png: bytes, alt: str, caption: str = "") -> None:
        data = base64.b64encode(png).decode("ascii")
        cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
        self.parts.append(f'<figure><img src="data:image/png;base64,{data}" alt="{esc(alt)}">{cap}</figure>')

    def provenance(self, prov: dict[str, Any]) -> None:
        self.h2("Provenance", id="provenance")
        items = "".join(f"<dt>{esc(k)}</dt><dd>{esc('–' if v is None else v)}</dd>" for k, v in prov.items())
        self.parts.append(f'<dl class="prov">{items}</dl>')

    def render(self) -> str:
        return (
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            # no script, no network: forbid both, so that nothing injected could run or fetch
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
            "img-src data:; style-src 'unsafe-inline'\">\n"
            f"<title>{esc(self.title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            f"<h1>{esc(self.title)}</h1>\n" + "\n".join(self.parts) + "\n</body>\n</html>\n"
        )


def text_cell(text: Any) -> str:
    return f'<td class="text">{esc(text)}</td>'


def _have_matplotlib() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


# ---------------------------------------------------------------------------- ISO 9283


def _pose_table(page: Page, rep: dict[str, Any], label: str, key: str) -> None:
    poses = rep["poses"]
    rows = []
    for p in poses:
        ci = p.get("ci", {})

        def iv(k: str, scale: float, ci: dict[str, Any] = ci) -> str:
            if k not in ci:
                return '<td class="na">–</td>'
            lo, hi = ci[k]
            return f'<td data-low="{float(lo)!r}" data-high="{float(hi)!r}">{lo * scale:.4f} … {hi * scale:.4f}</td>'

        rows.append([text_cell(p["pose_id"]), f'<td data-value="{p["n"]}">{p["n"]}</td>',
                     _num(p["AP"], 1e3), iv("AP", 1e3), _num(p["APx"], 1e3, signed=True),
                     _num(p["APy"], 1e3, signed=True), _num(p["APz"], 1e3, signed=True),
                     _num(p["RP"], 1e3), iv("RP", 1e3), _num(p["l_mean"], 1e3), _num(p["S_l"], 1e3), iv("S_l", 1e3)])
    page.table(["pose", "n", "AP_P [mm]", "95 % CI", "AP_x [mm]", "AP_y [mm]", "AP_z [mm]", "RP_l [mm]", "95 % CI",
                "l̄ [mm]", "S_l [mm]", "95 % CI of S_l"], rows,
               caption=f"{label}: pose accuracy AP (7.2.1) and repeatability RP_l = l̄ + 3 S_l (7.2.2)",
               id=f"{key}-poses")
    if any("APa" in p for p in poses):
        rows = []
        for p in poses:
            if "APa" not in p:
                continue
            rows.append([text_cell(p["pose_id"])] + [_num(p[k], _DEG, 5, signed=k.startswith("AP"))
                                                     for k in ("APa", "APb", "APc", "RPa", "RPb", "RPc")])
        page.table(["pose", "AP_a [deg]", "AP_b [deg]", "AP_c [deg]", "RP_a (±) [deg]", "RP_b (±) [deg]",
                    "RP_c (±) [deg]"], rows,
                   caption=f"{label}: orientation accuracy and repeatability (angles a, b, c about x, y, z)",
                   id=f"{key}-orientation")
    if rep["vAP"]:
        rows = [[text_cell(v["pose_id"]), text_cell(", ".join(f"{h} ({n})" for h, n in v["n"].items())),
                 _num(v["vAP"], 1e3)] + [_num(v.get(f"vAP{a}"), _DEG, 5) for a in "abc"] for v in rep["vAP"]]
        page.table(["pose", "directions (visits)", "vAP_P [mm]", "vAP_a [deg]", "vAP_b [deg]", "vAP_c [deg]"], rows,
                   caption=f"{label}: multi-directional pose accuracy variation vAP (7.2.3)", id=f"{key}-vap")
    if rep["distance"]:
        rows = [[text_cell(f"{d['pose_from']} – {d['pose_to']}"), f'<td data-value="{d["n"]}">{d["n"]}</td>',
                 _num(d["Dc"], 1e3, 3), _num(d["AD"], 1e3, signed=True), _num(d["ADx"], 1e3, signed=True),
                 _num(d["ADy"], 1e3, signed=True), _num(d["ADz"], 1e3, signed=True), _num(d["RD"], 1e3),
                 _num(d["RDx"], 1e3), _num(d["RDy"], 1e3), _num(d["RDz"], 1e3)] for d in rep["distance"]]
        page.table(["poses", "n", "D_c [mm]", "AD_P [mm]", "AD_x [mm]", "AD_y [mm]", "AD_z [mm]", "RD_P (±) [mm]",
                    "RD_x (±) [mm]", "RD_y (±) [mm]", "RD_z (±) [mm]"], rows,
                   caption=f"{label}: distance accuracy AD and repeatability RD (7.3)", id=f"{key}-distance")
    if rep["drift"]:
        rows = [[text_cell(d["pose_id"]), f'<td data-value="{len(d["groups"])}">{len(d["groups"])}</td>',
                 _num(d["dAP"], 1e3), _num(d["dRP"], 1e3)] for d in rep["drift"]]
        page.table(["pose", "groups", "dAP [mm]", "dRP [mm]"], rows,
                   caption=f"{label}: drift of pose accuracy and repeatability (7.2.5), groups of "
                   f"{rep['drift'][0]['block']} visits in time order", id=f"{key}-drift")
    for n in rep.get("notes", []):
        page.p(f"note: {n}", "muted")


def _cloud_figure(rep: dict[str, Any], positions: dict[str, np.ndarray], title: str) -> Any:
    from kinchain.plot import style

    poses = rep["poses"][:12]
    k = len(poses)
    cols = min(k, 3)
    rows = math.ceil(k / cols)
    fig, _ = style.new_figure("2d", size=(3.6 * cols, 3.4 * rows + 0.4), dpi=96.0)
    fig.clear()
    u, v = np.mgrid[0 : 2 * np.pi : 16j, 0 : np.pi : 9j]
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
    for i, p in enumerate(poses):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        pts = (positions[p["pose_id"]] - np.asarray(p["cmd_position"])) * 1e3
        m = (np.asarray(p["mean_position"]) - np.asarray(p["cmd_position"])) * 1e3
        ax.scatter(*pts.T, s=6, color=style.SERIES_COLORS[0], depthshade=False, label="visits")
        ax.scatter(*m, s=30, marker="o", color=style.SERIES_COLORS[1], label="mean")
        ax.scatter(0, 0, 0, s=40, marker="x", color="black", label="commanded")
        r = p["RP"] * 1e3
        ax.plot_wireframe(m[0] + r * sphere[0], m[1] + r * sphere[1], m[2] + r * sphere[2], color="grey",
                          lw=0.3, alpha=0.6)
        allp = np.vstack([pts, m[None], np.zeros((1, 3)), m + r, m - r])
        style.set_equal_3d(ax, allp)
        ax.set_title(f"{p['pose_id']}: AP {p['AP'] * 1e3:.3f} mm, RP {r:.3f} mm", fontsize=style.FONT_SIZE)
        ax.set_xlabel("x [mm]", fontsize=style.FONT_SIZE - 1)
        ax.set_ylabel("y [mm]", fontsize=style.FONT_SIZE - 1)
        ax.set_zlabel("z [mm]", fontsize=style.FONT_SIZE - 1)
        ax.tick_params(labelsize=style.FONT_SIZE - 2)
        if i == 0:
            ax.legend(fontsize=style.FONT_SIZE - 2, loc="upper left")
    fig.suptitle(title, fontsize=style.TITLE_SIZE)
    fig.tight_layout()
    return fig


def _bar_figure(reps: list[tuple[str, dict[str, Any]]]) -> Any:
    from kinchain.plot import style

    ids = list(dict.fromkeys(p["pose_id"] for _, r in reps for p in r["poses"]))
    fig, _ = style.new_figure("2d", size=(8.0, 3.2), dpi=96.0)
    fig.clear()
    axes = [style.apply(fig.add_subplot(1, 2, k + 1)) for k in range(2)]
    w = 0.8 / len(reps)
    x = np.arange(len(ids))
    for j, (label, r) in enumerate(reps):
        by = {p["pose_id"]: p for p in r["poses"]}
        for ax, key in zip(axes, ("AP", "RP"), strict=True):
            vals = [by[i][key] * 1e3 if i in by else 0.0 for i in ids]
            ax.bar(x + (j - (len(reps) - 1) / 2) * w, vals, w, color=style.SERIES_COLORS[j % len(style.SERIES_COLORS)],
                   label=label)
    for ax, key in zip(axes, ("pose accuracy AP_P [mm]", "pose repeatability RP_l [mm]"), strict=True):
        ax.set_xticks(x, [str(i) for i in ids])
        ax.set_ylabel(key)
        if len(reps) > 1:
            ax.legend(fontsize=style.FONT_SIZE - 2)
    fig.tight_layout()
    return fig


def _drift_figure(reps: list[tuple[str, dict[str, Any]]]) -> Any:
    from kinchain.plot import style

    fig, _ = style.new_figure("2d", size=(8.0, 3.2), dpi=96.0)
    fig.clear()
    axes = [style.apply(fig.add_subplot(1, 2, k + 1)) for k in range(2)]
    c = 0
    for label, r in reps:
        for d in r["drift"]:
            t = [g["t"] for g in d["groups"]]
            for ax, key in zip(axes, ("AP", "RP"), strict=True):
                ax.plot(t, [g[key] * 1e3 for g in d["groups"]], "o-", ms=3,
                        color=style.SERIES_COLORS[c % len(style.SERIES_COLORS)],
                        label=f"{d['pose_id']}" + (f" ({label})" if len(reps) > 1 else ""))
            c += 1
    key = reps[0][1]["drift"][0]["key"] if reps[0][1]["drift"] else "cycle"
    for ax, lab in zip(axes, ("AP_t [mm]", "RP_t [mm]"), strict=True):
        ax.set_xlabel("time [s]" if key == "time" else "cycle")
        ax.set_ylabel(lab)
        ax.legend(fontsize=style.FONT_SIZE - 2)
    fig.tight_layout()
    return fig


def _robot_figure(robot: Any, qs: dict[str, np.ndarray], cube: tuple[np.ndarray, float] | None,
                  points: dict[str, Any] | None = None) -> Any:
    from kinchain.plot.chain3d import plot_chain

    names = list(qs)
    first = names[0]
    fig = plot_chain(robot, qs[first], frames="none", overlay=np.array([qs[k] for k in names[1:]]) if len(names) > 1
                     else None, title=f"{getattr(robot, 'name', 'robot')} in the test poses", size=(6.0, 5.0),
                     dpi=96.0, detail=False)
    ax = fig.axes[0]
    from kinchain.calibration.iso9283_plan import CORNER_SIGNS

    if cube is not None:
        c, s = cube
        C = c + 0.5 * s * CORNER_SIGNS
        for a in range(8):
            for b in range(a + 1, 8):
                if np.sum(CORNER_SIGNS[a] != CORNER_SIGNS[b]) == 1:
                    ax.plot(*np.stack([C[a], C[b]]).T, color="grey", lw=0.6)
        plane = C[[0, 1, 6, 7, 0]]
        ax.plot(*plane.T, color="#e07b00", lw=0.9)
    for name, p in (points or {}).items():
        ax.scatter(*np.asarray(p, dtype=float), s=14, color="#e07b00")
        ax.text(*np.asarray(p, dtype=float), f" {name}", fontsize=8, color="#a05000")
    return fig


def _positions_by_pose(data: Any, rep: dict[str, Any]) -> dict[str, np.ndarray]:
    pos = data.meas.position
    idx = {int(line): k for k, line in enumerate(data.meas.lines)}
    return {p["pose_id"]: pos[[idx[int(line)] for line in p["lines"]]] for p in rep["poses"]}


def iso9283_html(
    report: Any,
    data: Any,
    prov: dict[str, Any],
    *,
    before: tuple[Any, Any, dict[str, Any]] | None = None,
    robot: Any = None,
    robot_q: dict[str, np.ndarray] | None = None,
    cube: tuple[np.ndarray, float] | None = None,
    text: str = "",
) -> str:
    """The HTML report of an ISO 9283 test run.

    Parameters
    ----------
    report : Iso9283Report
    data : Iso9283Data
        The run (for the error clouds).
    prov : dict
        `provenance` of the file.
    before : (Iso9283Report, Iso9283Data, provenance), optional
        A second session, shown beside this one (e.g. the nominal controller).
    robot, robot_q : optional
        A robot and its joint values per pose: the robot drawn in its test poses.
    cube : (centre, side), optional
        The ISO cube, drawn with the robot.
    text : str
        The text report, appended as it is.
    """
    sessions = [("after", report, data, prov)] if before is not None else [("session", report, data, prov)]
    if before is not None:
        sessions.insert(0, ("before", before[0], before[1], before[2]))
    title = "ISO 9283 performance test"
    if robot is not None:
        title += f" of {getattr(robot, 'name', '')}"
    page = Page(title)
    page.p("Pose characteristics of ISO 9283:1998 (Manipulating industrial robots — Performance criteria and "
           "related test methods), computed by kinchain; the formulas are in docs/iso9283.md. Lengths in mm, "
           "angles in degrees; intervals are 95 % confidence intervals (Student t, chi-square, bootstrap).", "muted")
    dicts = [(lab, r.to_dict()) for lab, r, _, _ in sessions]
    if before is not None:
        page.h2("Before and after", id="compare")
        b, a = dicts[0][1]["summary"], dicts[1][1]["summary"]
        rows = []
        for key, scale, unit in (("AP_max", 1e3, "mm"), ("RP_max", 1e3, "mm"), ("vAP_max", 1e3, "mm"),
                                 ("APa_max", _DEG, "deg"), ("RPa_max", _DEG, "deg")):
            if key in a or key in b:
                rows.append([text_cell(f"{key.replace('_max', '')} (worst pose) [{unit}]"),
                             _num(b.get(key), scale), _num(a.get(key), scale)])
        page.table(["characteristic", "before", "after"], rows, caption="worst pose of each session",
                   id="compare-table")
    figs_ok = _have_matplotlib()
    page.raw('<div class="cols">' if before is not None else "<div>")
    for (lab, rd), (_, _, dat, pv) in zip(dicts, sessions, strict=True):
        page.raw("<section>")
        page.h2(f"{lab}: {pv.get('file')}" if before is not None else f"Results: {pv.get('file')}", id=f"{lab}-results")
        _pose_table(page, rd, lab, lab)
        if figs_ok:
            page.figure(figure_png(_cloud_figure(rd, _positions_by_pose(dat, rd), f"{lab}: error clouds")),
                        f"error clouds of the poses ({lab})",
                        "Visits around the commanded pose (×) and their mean (●); the sphere has radius RP_l "
                        "about the mean.")
        page.raw("</section>")
    page.raw("</div>")
    if figs_ok:
        page.h2("Per pose", id="bars")
        page.figure(figure_png(_bar_figure([(lab, d) for lab, d in dicts])), "AP and RP per pose",
                    "Pose accuracy and repeatability of each pose" + (" before and after" if before else ""))
        if any(d["drift"] for _, d in dicts):
            page.h2("Drift", id="drift")
            page.figure(figure_png(_drift_figure([(lab, d) for lab, d in dicts if d["drift"]])),
                        "AP and RP over time", "AP and RP of consecutive groups of visits")
        if robot is not None and robot_q:
            page.h2("The robot in the test poses", id="robot")
            joints = ", ".join(map(str, getattr(robot, "joint_names", ())))
            page.p(f"{getattr(robot, 'name', 'robot')}: joints {joints}")
            marks = {p["pose_id"]: p["cmd_position"] for p in dicts[-1][1]["poses"]}
            page.figure(figure_png(_robot_figure(robot, robot_q, cube, marks)), "the robot in its test poses",
                        "First pose drawn in full, the others faded, the commanded positions marked; the ISO cube and "
                        "its test plane C1-C2-C7-C8" if cube is not None else
                        "First pose drawn in full, the others faded, the commanded positions marked")
    else:
        page.p("figures left out: matplotlib is not installed (pip install 'kinchain[plot]')", "muted")
    if text:
        page.h2("Text report", id="text")
        page.pre(text)
    for lab, _, _, pv in sessions:
        page.provenance({"session": lab, **pv})
    return page.render()


# ---------------------------------------------------------------------------- calibration


def _stats_rows(d: dict[str, Any]) -> list[list[str]]:
    rows = []
    for label, key in (("fitting rows, before", "fit_before"), ("fitting rows, after", "fit_after"),
                       ("held-out rows, before", "holdout_before"), ("held-out rows, after", "holdout_after")):
        s = d.get(key)
        if not s:
            continue
        rows.append([text_cell(label), _num(s.get("pos_mean"), 1e3), _num(s.get("pos_rms"), 1e3),
                     _num(s.get("pos_max"), 1e3), _num(s.get("rot_rms"), _DEG, 5), _num(s.get("rot_max"), _DEG, 5)])
    return rows


def calibration_html(
    res: Any,
    fit: Any,
    holdout: Any = None,
    *,
    source: str = "",
    text: str = "",
    sigma: tuple[float, float | None] | None = None,
    command: str | None = None,
) -> str:
    """The HTML report of a calibration: errors before and after on the fitting and held-out
    rows, the parameters, identifiability, the `--plot` figure, the text report, provenance."""
    from kinchain.calibration.report import report_dict
    from kinchain.calibration.result import CalibrationResult

    if not isinstance(res, CalibrationResult):
        raise KinchainError(f"expected `res` to be a CalibrationResult, got {type(res).__name__}")
    d = report_dict(res, source=source)
    page = Page(f"Calibration of {res.nominal.name}")
    page.p(f"{'converged' if res.converged else 'NOT converged'} ({res.reason}) in {res.iterations} iterations; "
           f"level {res.level}; measurements {', '.join(res.kinds)}.")
    page.h2("Errors before and after", id="errors")
    st = {k: getattr(res, k).to_dict() if getattr(res, k) is not None else None
          for k in ("fit_before", "fit_after", "holdout_before", "holdout_after")}
    page.table(["rows", "mean [mm]", "RMS [mm]", "max [mm]", "rot RMS [deg]", "rot max [deg]"], _stats_rows(st),
               caption="position (and rotation) errors of the nominal (registered) and calibrated models",
               id="errors-table")
    page.h2("Parameters", id="parameters")
    rows = []
    for p in res.parameters:
        rows.append([text_cell(p["name"]), text_cell(p["status"]), _num(p.get("nominal"), 1.0, 6),
                     _num(p.get("estimate"), 1.0, 6), _num(p.get("change"), 1.0, 6), _num(p.get("stderr"), 1.0, 6)])
    page.table(["parameter", "status", "nominal", "estimate", "change", "std. error"], rows,
               caption="SI units (m, rad)", id="parameters-table")
    page.h2("Identifiability", id="identifiability")
    idf = d.get("identifiability") or {}
    scalars = [(k, v) for k, v in idf.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    page.table(["quantity", "value"],
               [[text_cell(k), _num(v, 1.0, 0 if isinstance(v, int) else 6)] for k, v in scalars],
               caption="at the nominal model and the fitting rows", id="identifiability-table")
    for k, v in idf.items():
        if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
            page.p(f"{k}: {', '.join(v)}")
    if _have_matplotlib():
        import tempfile

        from kinchain.calibration.figure import plot_report

        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "calibration.png")
            plot_report(res, fit, path, holdout, sigma=sigma)
            with open(path, "rb") as fh:
                png = fh.read()
        page.h2("Figure", id="figure")
        page.figure(png, "errors per row before and after, singular values",
                    "Errors per row before (open) and after (filled); singular values of the estimated parameters")
    if text:
        page.h2("Text report", id="text")
        page.pre(text)
    page.provenance(provenance(source or None, robot=res.nominal.name, command=command))
    return page.render()


def evaluation_html(ev: Any, *, text: str = "", robot: str | None = None, command: str | None = None) -> str:
    """The HTML report of `kinchain evaluate`: the scores, the per-row errors, the figure."""
    from kinchain.calibration.evaluate import Evaluation

    if not isinstance(ev, Evaluation):
        raise KinchainError(f"expected `ev` to be an Evaluation, got {type(ev).__name__}")
    d = ev.to_dict()
    page = Page(f"Evaluation of {robot or 'a model'} on {ev.source}")
    page.h2("Scores", id="scores")
    rows = []
    for what, stats, scale, unit in (("position", d["position"], 1e3, "mm"), ("rotation", d["rotation"], _DEG, "deg")):
        if not stats:
            continue
        for k, v in stats.items():
            rows.append([text_cell(f"{what} {k} [{unit}]"), _num(v, scale, 5)])
    page.table(["score", "value"], rows, caption=f"{d['n']} rows", id="scores-table")
    if _have_matplotlib():
        import tempfile

        from kinchain.calibration.figure import plot_evaluation

        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "evaluate.png")
            plot_evaluation(ev, path)
            with open(path, "rb") as fh:
                page.h2("Figure", id="figure")
                page.figure(fh.read(), "position error per row")
    page.h2("Rows", id="rows")
    page.table(["line", "|dp| [mm]", "dx [mm]", "dy [mm]", "dz [mm]"],
               [[f'<td data-value="{r["line"]}">{r["line"]}</td>', _num(r["position_error"], 1e3),
                 _num(r["dx"], 1e3, signed=True), _num(r["dy"], 1e3, signed=True), _num(r["dz"], 1e3, signed=True)]
                for r in d["rows"]], id="rows-table")
    if text:
        page.h2("Text report", id="text")
        page.pre(text)
    page.provenance(provenance(ev.source, robot=robot, command=command))
    return page.render()
