"""Workspace sections (geometry cross-checked with FK and with known holes) and label placement
(no two label boxes overlap in display coordinates), issue 17 item 6."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

import kinchain
from kinchain.lie.se3 import screw_axis
from kinchain.plot import chain3d, workspace
from kinchain.plot.workspace import (
    horizontal_section,
    plot_workspace,
    sample_configurations,
    sample_metric,
    section_frame,
    tip_positions,
    vertical_section,
)

pytest.importorskip("matplotlib", reason="the plot extra (matplotlib) is not installed")


# ------------------------------------------------------------------------------ labels
def _boxes(fig):
    """Display boxes of the visible chain labels, computed here from the matplotlib API: the 3D
    anchor projected with the axes' projection matrix, then the text's own 2D extent."""
    from matplotlib.text import Text
    from mpl_toolkits.mplot3d import proj3d

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    out = []
    for ax in fig.axes:
        d = getattr(ax, "kinchain_drawing", None)
        if d is None:
            continue
        lims = (ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d())
        for txt, anchor, _ in d.label_anchors:
            if not (txt.get_visible() and txt.get_text() and txt.figure is not None):
                continue
            clipped = getattr(txt, "_axlim_clip", False)  # the inset hides what is outside its box
            if clipped and not all(min(a, b) <= x <= max(a, b) for x, (a, b) in zip(anchor, lims, strict=True)):
                continue
            x, y, _ = proj3d.proj_transform(*anchor, ax.get_proj())
            saved = txt._x, txt._y
            txt._x, txt._y = x, y
            try:
                out.append((txt.get_text(), Text.get_window_extent(txt, renderer)))
            finally:
                txt._x, txt._y = saved
    return out


def _overlap(a, b):
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return w * h if w > 0 and h > 0 else 0.0


CASES = [
    ("ur5", None, "links", None),
    ("ur5", None, "dh", None),
    ("puma560", None, "dh", None),
    ("panda", None, "dh", None),
    ("panda", [0, -0.3, 0, -2.2, 0, 2.0, 0.8], "dh", (10, -80)),
    ("rrprrr", None, "links", None),
    ("rrrp", None, "dh", (90, -90)),
    ("spatial3r", None, "dh", None),
    ("planar3r", [0.3, 0.4, -0.2], "dh", (90, -90)),
]


@pytest.mark.parametrize(("name", "q", "frames", "view"), CASES)
def test_no_two_labels_overlap(name, q, frames, view):
    model = kinchain.load_model(name)
    fig = chain3d.plot_chain(model, q, frames=frames, view=view)
    boxes = _boxes(fig)
    assert len(boxes) >= 2
    for (ta, a), (tb, b) in itertools.combinations(boxes, 2):
        assert _overlap(a, b) < 0.5, f"{ta!r} overlaps {tb!r}"
    # every label stays inside the figure
    W, H = fig.canvas.get_width_height()
    for text, b in boxes:
        assert b.x0 >= -1 and b.y0 >= -1 and b.x1 <= W + 1 and b.y1 <= H + 1, text


def test_the_library_boxes_agree_with_the_independent_ones():
    fig = chain3d.plot_chain(kinchain.load_model("puma560"), frames="dh")
    ours = sorted((t.get_text(), round(b.x0, 3), round(b.y0, 3)) for t, b in chain3d.label_boxes(fig))
    theirs = sorted((t, round(b.x0, 3), round(b.y0, 3)) for t, b in _boxes(fig))
    assert ours == theirs


def test_coincident_frames_and_axes_are_merged_not_stacked():
    # PUMA 560 DH frames {0}, {1} sit at one point with {s}... on the base; {4} {5} {6} at the wrist
    fig = chain3d.plot_chain(kinchain.load_model("puma560"), frames="dh", detail=False)
    texts = [t for t, _ in _boxes(fig)]
    assert any("{4}" in t and "{5}" in t and "{6}" in t for t in texts), texts
    every = " ".join(texts)
    for k in range(7):  # each DH frame is labelled exactly once
        assert len(re.findall(rf"\{{{k}\}}", every)) == 1, every
    # two axes that project onto one spot share a label (J4,J6 on the RRPRRR at home)
    fig = chain3d.plot_chain(kinchain.load("rrprrr"))
    joint_text = ",".join(t for t, _ in _boxes(fig) if t.startswith("J"))
    assert sorted(joint_text.split(",")) == sorted(f"J{i}" for i in range(1, 7))


def test_place_labels_merges_labels_that_land_on_one_spot():
    # seen from straight above, frames 0.5 m apart in z project onto one spot: one label
    fig, ax = kinchain.plot.style.new_figure("3d")
    frames = [("{3}", kinchain.se3.from_rp(np.eye(3), [1.0, 1.0, 0.0])),
              ("{4}", kinchain.se3.from_rp(np.eye(3), [1.0, 1.0, 0.5]))]
    d = chain3d.draw_chain(ax, kinchain.load("planar3r"), frames=frames)
    ax.kinchain_drawing = d
    kinchain.plot.style.set_equal_3d(ax, d.points)
    kinchain.plot.style.set_view(ax, (90, -90))
    assert chain3d.place_labels(fig) == 1
    texts = [t.get_text() for t, _, _ in d.label_anchors]
    assert "{3} {4}" in texts and "{3}" not in texts and "{4}" not in texts


# ------------------------------------------------------------------------------ sections
def _two_link(L=0.5, h=0.3, limits=None):
    """Joint 1 about ẑ through the origin, joint 2 about ŷ at height h; tip at distance L from
    the shoulder: the workspace is the sphere |p - (0, 0, h)| = L (a surface: inside is a hole)."""
    S = np.array([screw_axis([0, 0, 1], [0, 0, 0]), screw_axis([0, 1, 0], [0, 0, h])])
    M = np.eye(4)
    M[:3, 3] = [L, 0, h]
    return kinchain.Chain.from_poe(S, M, limits=limits, name="two_link")


def test_turning_into_the_plane_is_a_real_configuration():
    chain = _two_link(limits=[[-1.0, 2.0], [-np.pi, np.pi]])
    frame = section_frame(chain)
    assert frame.rotates and np.allclose(frame.axis, [0, 0, 1])
    Q = sample_configurations(chain, 400, seed=3)
    P = tip_positions(chain, Q)
    s, h, _ = vertical_section(frame, Q, P, azimuth=0.3)
    # each section point is the tip of a configuration within the limits: find it by turning
    # joint 1 and compare with FK
    hs, xs, ys = frame.coordinates(P)
    r, phi = np.hypot(xs, ys), np.arctan2(ys, xs)
    found = 0
    for si, hi in zip(s, h, strict=True):
        k = int(np.argmin(np.abs(r - abs(si)) + np.abs(hs - hi)))
        target = 0.3 if si > 0 else 0.3 + np.pi
        for m in range(-2, 3):
            q1 = Q[k, 0] + ((target - phi[k] + np.pi) % (2 * np.pi) - np.pi) + 2 * np.pi * m
            if -1.0 - 1e-12 <= q1 <= 2.0 + 1e-12:
                p = chain.fk([q1, Q[k, 1]])[:3, 3]
                assert np.allclose(p, [abs(si) * np.cos(target), abs(si) * np.sin(target), hi], atol=1e-12)
                found += 1
                break
    assert found == len(s)
    # joint 1 limited to 3 rad: fewer than all samples can be turned onto the far side
    assert 0 < len(s) < 2 * len(Q)


def test_sphere_surface_sections_have_the_hole_inside():
    L, h0 = 0.5, 0.3
    chain = _two_link(L, h0)
    fig = plot_workspace(chain, 4000, layout="sections", metric="reach", seed=1)
    for which in ("vertical", "horizontal"):
        ax = fig.kinchain_sections[which]
        xe, ye, counts = ax.kinchain_cells
        xc, yc = (xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2
        X, Y = np.meshgrid(xc, yc, indexing="ij")
        size = xe[1] - xe[0]
        if which == "vertical":
            dist = np.abs(np.hypot(X, Y - h0) - L)  # the circle of radius L about the shoulder
        else:
            height = float(re.search(r"at ([-\d.]+) m", ax.get_title()).group(1))
            rad = np.sqrt(max(L**2 - (height - h0) ** 2, 0.0))
            dist = np.abs(np.hypot(X, Y) - rad)
        reached = counts > 0
        assert reached.any()
        assert np.all(dist[reached] < 1.5 * size)  # only the surface is reached
        assert not reached[dist > 3 * size].any()  # the inside (a hole) stays empty


def test_ur5_sections_show_the_cylinder_about_axis_1_it_cannot_reach():
    # the UR5's offsets leave the tip at least W1 - W2 = 0.109 - 0.082 = 0.027 m from axis 1
    fig = plot_workspace(kinchain.load("ur5"), 20000, layout="sections", seed=0)
    xe, _, counts = fig.kinchain_sections["vertical"].kinchain_cells
    xc = (xe[:-1] + xe[1:]) / 2
    assert not counts[np.abs(xc) < 0.015].any()
    # and the sections are not riddled with false holes: inside the reach, at the height of
    # the horizontal section, every cell between 0.1 and 0.75 m from the axis is reached
    hx, hy, hc = fig.kinchain_sections["horizontal"].kinchain_cells
    X, Y = np.meshgrid((hx[:-1] + hx[1:]) / 2, (hy[:-1] + hy[1:]) / 2, indexing="ij")
    ring = (np.hypot(X, Y) > 0.1) & (np.hypot(X, Y) < 0.75)
    assert np.all(hc[ring] > 0)


def test_planar_arm_has_only_its_plane():
    fig = plot_workspace(kinchain.load("planar3r"), 3000, layout="sections")
    assert list(fig.kinchain_sections) == ["horizontal"]
    xe, ye, counts = fig.kinchain_sections["horizontal"].kinchain_cells
    X, Y = np.meshgrid((xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2, indexing="ij")
    assert np.all(counts[np.hypot(X, Y) < 2.8] > 0)  # the disk of radius 3 is all reached
    assert not counts[np.hypot(X, Y) > 3.1].any()


def test_horizontal_section_redraws_joint_1_within_its_limits():
    chain = _two_link(limits=[[0.0, 0.5], [-np.pi, np.pi]])
    frame = section_frame(chain)
    Q = sample_configurations(chain, 3000, seed=2)
    P = tip_positions(chain, Q)
    x, y, _ = horizontal_section(frame, Q, P, height=0.3, thickness=0.02, copies=20, seed=0)
    assert x.size > 0
    # at q1 = 0 the tip is at azimuth 0 or π (joint 2 turned it over); q1 adds to it
    az = np.mod(np.arctan2(y, x), np.pi)
    assert np.all((az >= -1e-9) & (az <= 0.5 + 1e-9))
    assert az.max() > 0.4 and az.min() < 0.1  # and the whole range of joint 1 is used


def test_metric_matches_finite_difference_jacobian():
    chain = kinchain.load("ur5")
    Q = sample_configurations(chain, 5, seed=4)
    w = sample_metric(chain, Q, "manipulability")
    c = sample_metric(chain, Q, "condition")
    eps = 1e-6
    for k, q in enumerate(Q):
        J = np.empty((3, 6))
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = eps
            J[:, i] = (chain.fk(q + dq)[:3, 3] - chain.fk(q - dq)[:3, 3]) / (2 * eps)
        s = np.linalg.svd(J, compute_uv=False)
        assert w[k] == pytest.approx(np.prod(s), rel=1e-6)
        assert c[k] == pytest.approx(s[-1] / s[0], rel=1e-6)
    assert sample_metric(chain, Q, "density") is None


def test_workspace_cli_layouts_and_shadings(cli, tmp_path):
    svg = tmp_path / "ws.svg"
    assert cli(["workspace", "puma560", "-n", "1500", "--color", "manipulability", "--azimuth", "30",
                "--height", "0.6", "-o", str(svg)]) == 0
    text = svg.read_text()
    for gid in ("kinchain-section-vertical", "kinchain-section-horizontal", "kinchain-section-floor",
                "kinchain-section-base", "kinchain-workspace-floor"):
        assert f'id="{gid}' in text, gid
    assert "<image" in text  # the cloud and the cells are rasterised
    png = tmp_path / "ws.png"
    assert cli(["workspace", "rrrp", "-n", "800", "--layout", "sections", "--color", "condition",
                "--prismatic-range", "0", "0.5", "-o", str(png)]) == 0
    assert png.stat().st_size > 20_000
    cloud = tmp_path / "cloud.png"
    assert cli(["workspace", "ur5", "-n", "800", "--layout", "cloud", "-o", str(cloud)]) == 0


def test_bad_workspace_options_are_refused(cli, tmp_path, capsys):
    assert cli(["workspace", "ur5", "--azimuth", "north", "-o", str(tmp_path / "a.png")]) == 2
    assert "--azimuth" in capsys.readouterr().err
    with pytest.raises(kinchain.KinchainError, match="layout"):
        plot_workspace(kinchain.load("ur5"), 10, layout="round")
    with pytest.raises(kinchain.KinchainError, match="metric"):
        workspace.sample_metric(kinchain.load("ur5"), np.zeros((1, 6)), "beauty")


def test_cartesian_arm_sections_are_slabs_of_its_box():
    # PPP: no revolute joint 1, so the sections keep the samples near the plane (a slab); the
    # workspace is the box [0, 1] x [0, 0.5] x [0, 0.3]
    ppp = kinchain.Chain.from_poe([[0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]], np.eye(4),
                                  limits=[[0, 1], [0, 0.5], [0, 0.3]], name="ppp")
    frame = section_frame(ppp)
    assert not frame.rotates and frame.axis_name == "the z axis of {s}"
    fig = plot_workspace(ppp, 4000, layout="sections", metric="reach", seed=0)
    assert "through the z axis of {s}" in fig.kinchain_sections["vertical"].get_title()
    for which, (lo, hi) in (("vertical", ((0, 1), (0, 0.3))), ("horizontal", ((0, 1), (0, 0.5)))):
        xe, ye, counts = fig.kinchain_sections[which].kinchain_cells
        X, Y = np.meshgrid((xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2, indexing="ij")
        size = xe[1] - xe[0]
        inside = (X > lo[0] - size) & (X < lo[1] + size) & (Y > hi[0] - size) & (Y < hi[1] + size)
        assert counts[~inside].sum() == 0 and counts.sum() > 0


def test_section_titles_count_what_the_panels_show():
    # the panels were labelled "(1,000,000 points)" / "(2,010,744 points)" for 100,000
    # configurations: they show ten times more configurations, turned and redrawn by joint 1
    ur5 = kinchain.load("ur5")
    fig = plot_workspace(ur5, 2000, layout="both", seed=0)
    n_sections = 2000 + 20000
    assert "2,000 configurations in the cloud, 22,000 in the sections" in fig._suptitle.get_text()
    for which in ("vertical", "horizontal"):
        ax = fig.kinchain_sections[which]
        assert "points" not in ax.get_xlabel()
        assert f"{n_sections:,} configurations" in ax.get_title(), ax.get_title()
    # the vertical section's points, recomputed from the same samples
    Q = np.concatenate([sample_configurations(ur5, 2000, seed=0), sample_configurations(ur5, 20000, seed=1)])
    s, _, _ = vertical_section(section_frame(ur5), Q, tip_positions(ur5, Q), azimuth=0.0)
    assert f"({len(s):,} points: onto both sides" in fig.kinchain_sections["vertical"].get_title()
    assert len(Q) < len(s) <= 2 * len(Q)
    hz = fig.kinchain_sections["horizontal"].get_title()
    in_slab, copies = (int(re.search(p, hz).group(1).replace(",", ""))
                       for p in (r"([\d,]+) of [\d,]+ configurations in the slab", r"redrawn (\d+) times"))
    assert f"({in_slab * copies:,} points)" in hz
    # a cloud alone counts its own configurations only
    cloud = plot_workspace(kinchain.load("ur5"), 500, layout="cloud", seed=0)
    assert "workspace of 500 configurations" in cloud._suptitle.get_text()


def _joint_label_strays(fig, chain, q):
    """Joint labels whose box centre is nearer another joint's point (on screen) than their own:
    (label, nearest other joint)."""
    from mpl_toolkits.mplot3d import proj3d

    pts, _ = chain3d.joint_axes_at(chain, q)
    out = []
    boxes = chain3d.label_boxes(fig)
    for ax in fig.axes:
        if getattr(ax, "kinchain_drawing", None) is None:
            continue
        M = ax.get_proj()
        disp = np.array([ax.transData.transform(proj3d.proj_transform(*p, M)[:2]) for p in pts])
        for t, b in boxes:
            if t.axes is not ax or not t.get_text().startswith("J"):
                continue
            own = [int(s[1:]) - 1 for s in t.get_text().split(",")]
            dist = np.hypot(*(disp - [(b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2]).T)
            # joints that project onto the label's own joint cannot be told apart: left out
            others = [k for k in range(len(pts)) if k not in own and np.hypot(*(disp[k] - disp[own[0]])) > 8]
            if others and dist[own].min() >= dist[others].min():
                out.append((t.get_text(), f"J{others[int(np.argmin(dist[others]))] + 1}"))
    return out


@pytest.mark.parametrize(("name", "q", "frames", "view"), [*CASES, ("panda", None, "links", None)])
def test_joint_labels_sit_at_their_own_joint(name, q, frames, view):
    # Panda's J1 label sat by J3/J4 (0.2 L up its axis, beyond its arrow)
    model = kinchain.load_model(name)
    chain = model if isinstance(model, kinchain.Chain) else model.to_chain()
    fig = chain3d.plot_chain(model, q, frames=frames, view=view)
    assert _joint_label_strays(fig, chain, q) == []
