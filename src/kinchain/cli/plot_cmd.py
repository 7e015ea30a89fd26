"""``kinchain plot`` and ``kinchain workspace``: pictures of a chain (extra ``kinchain[plot]``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.cli._common import (
    add_robot_argument,
    check_count,
    check_outputs,
    load_robot,
    load_robot_model,
    parse_float,
    q_option,
    to_radians,
)
from kinchain.kinematics.chain import Chain


def register(sub: Any) -> None:
    p = sub.add_parser(
        "plot",
        help="draw the chain, its joint axes and frames at a configuration (png/svg/pdf)",
        description="Draw ROBOT at configuration q: links between successive frame origins, every "
        "joint axis with its positive direction (revolute: circular arrow, prismatic: sleeve), "
        "frames as RGB triads (x red, y green, z blue), {s} and {b} labelled, equal scaling.",
    )
    add_robot_argument(p)
    _add_q_arguments(p)
    p.add_argument(
        "--q-file",
        metavar="FILE",
        help="more configurations to overlay, faded, with the tip's path: a text file, "
        "one q per line (spaces or commas, # comments), or a .npy array (m, dof)",
    )
    p.add_argument(
        "--frames",
        choices=("links", "dh", "none"),
        default="links",
        help="frames to draw besides {s} and {b}: the chain's link frames (default), "
        "the DH frames {0}..{n} of its (derived) DH table, or none",
    )
    p.add_argument(
        "--detail",
        choices=("auto", "on", "off"),
        default="auto",
        help="zoomed inset of the wrist: when it is small next to the arm (auto), always, never",
    )
    p.add_argument(
        "--axes",
        action="store_true",
        help="also draw every joint's screw axis as a dashed line across the scene",
    )
    _add_figure_arguments(p)
    p.set_defaults(func=run_plot)

    w = sub.add_parser(
        "workspace",
        help="draw the workspace: sections through and across the base axis, and the 3D cloud",
        description="Sample N configurations uniformly within the joint limits (revolute joints "
        "without limits: [-pi, pi]; prismatic: --prismatic-range), compute the tip positions with "
        "the batched forward kinematics and draw a vertical section through axis 1 and a "
        "horizontal section (shaded by the density of configurations, reach, manipulability or "
        "condition number; white: not reached), with the floor, the base and the chain at q, "
        "beside the 3D cloud.",
    )
    add_robot_argument(w)
    _add_q_arguments(w)
    w.add_argument(
        "-n",
        "--samples",
        type=int,
        default=20000,
        metavar="N",
        help="number of sampled configurations (default 20000)",
    )
    w.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    w.add_argument(
        "--prismatic-range",
        nargs=2,
        metavar=("LO", "HI"),
        help="range (m) of prismatic joints without limits (default 0 to the chain's size)",
    )
    w.add_argument(
        "--layout",
        choices=("both", "sections", "cloud"),
        default="both",
        help="the 3D cloud beside the two sections (default), the sections only, or the cloud only",
    )
    w.add_argument(
        "--color",
        choices=("density", "reach", "manipulability", "condition", "height"),
        default="density",
        help="shading: density of configurations (default), reach only, manipulability or "
        "inverse condition number of the position Jacobian, or height",
    )
    w.add_argument(
        "--azimuth", metavar="DEG", default="0",
        help="azimuth of the vertical section's plane about axis 1, degrees from x (default 0)",
    )
    w.add_argument(
        "--height", metavar="H",
        help="height (m above the floor) of the horizontal section (default: where the arm "
        "reaches farthest)",
    )
    _add_figure_arguments(w, required=False)
    m = w.add_argument_group(
        "reachability/dexterity map",
        "a voxel map of the tip positions of many samples (extra kinchain[parquet] not needed), reduced "
        "over partitions in parallel with the memory of the map: --map-out alone writes no picture",
    )
    m.add_argument("--map-out", metavar="FILE.npz", help="write the voxel map (counts, manipulability) here")
    m.add_argument("--map-samples", metavar="N", help="samples of the map, e.g. 1e9 (default: -n)")
    m.add_argument("--voxel", metavar="M", help="voxel edge in m (default: 1/64 of the reached box)")
    m.add_argument("--dexterity", action="store_true",
                   help="also the mean and largest manipulability per voxel (6 x dof space Jacobian)")
    m.add_argument("--partition-size", default="100000", metavar="K", help="samples per task (default 1e5)")
    from kinchain.cli._scale import add_executor_arguments

    add_executor_arguments(m)
    w.set_defaults(func=run_workspace)


def _add_q_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--q",
        nargs="+",
        metavar="Q",
        help="joint coordinates, one per joint (rad, m; default all zero)",
    )
    p.add_argument(
        "--degrees", action="store_true", help="revolute values of --q/--q-file in degrees"
    )


def _add_figure_arguments(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument(
        "-o", "--output", required=required, metavar="FILE", help="output figure: .png, .svg or .pdf"
    )
    p.add_argument(
        "--view",
        nargs=2,
        metavar=("ELEV", "AZIM"),
        help="viewing angles in degrees (default 24 -58)",
    )
    p.add_argument("--title", help="figure title (default: robot name and q)")
    p.add_argument(
        "--dpi", type=float, default=110.0, help="resolution of .png output (default 110)"
    )


def _float_pair(values: list[str] | None, first: str, second: str) -> tuple[float, float] | None:
    """The two numbers of a ``nargs=2`` option (None when not given), errors naming each."""
    if values is None:
        return None
    return parse_float(values[0], first), parse_float(values[1], second)


def _view(args: argparse.Namespace) -> tuple[float, float] | None:
    return _float_pair(args.view, "--view ELEV", "--view AZIM")


def _write_figure(args: argparse.Namespace, draw: Callable[[], Any]) -> int:
    """Check -o and the plot extra before any work, draw the figure and save it atomically."""
    from kinchain.plot import style

    out = style.check_output_path(args.output)
    check_outputs({"-o": args.output}, [args.robot, getattr(args, "q_file", None)])
    style.require_matplotlib()
    style.save_figure(draw(), out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


#: Largest --q-file of `kinchain plot` (a figure shows at most some thousand configurations).
MAX_Q_FILE_BYTES = 64 * 1024 * 1024


def read_q_file(path: str, chain: Chain, degrees: bool) -> np.ndarray:
    """Configurations (m, dof) from a text or .npy file, with errors naming the file and line."""
    p = Path(path)
    if not p.is_file():
        raise KinchainError(f"{path}: no such file")
    size = p.stat().st_size
    if size > MAX_Q_FILE_BYTES:
        raise KinchainError(
            f"{path}: {size} bytes, more than the {MAX_Q_FILE_BYTES} bytes a figure's --q-file may hold"
        )
    if p.suffix.lower() == ".npy":
        try:
            # memory-mapped first: a header that claims more data than the file holds fails
            # here, before anything of that size is allocated
            raw = np.array(np.load(p, allow_pickle=False, mmap_mode="r"))
        except (ValueError, EOFError) as exc:  # not a .npy file, empty, or pickled objects
            raise KinchainError(f"{path}: not a numeric .npy array: {exc}") from None
        if raw.dtype.kind not in "biuf":
            raise KinchainError(f"{path}: expected a real numeric array, got dtype {raw.dtype}")
        Q = np.atleast_2d(raw.astype(float))
        if Q.ndim != 2 or Q.shape[1] != chain.dof:
            raise KinchainError(
                f"{path}: expected an array of shape (m, {chain.dof}), got {Q.shape}"
            )
        if not np.all(np.isfinite(Q)):
            i, j = (int(k) for k in np.argwhere(~np.isfinite(Q))[0])
            raise KinchainError(f"{path}: row {i + 1}, column {j + 1}: expected a finite number, got {Q[i, j]}")
    else:
        rows = []
        try:
            lines = p.read_text(encoding="utf-8").splitlines()
        except UnicodeDecodeError as exc:
            raise KinchainError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        for lineno, line in enumerate(lines, 1):
            text = line.split("#", 1)[0].replace(",", " ").split()
            if not text:
                continue
            if len(text) != chain.dof:
                raise KinchainError(
                    f"{path}, line {lineno}: expected {chain.dof} joint values for "
                    f"{chain.name}, got {len(text)}"
                )
            rows.append([parse_float(t, f"{path}: line {lineno}, column {k + 1}") for k, t in enumerate(text)])
        if not rows:
            raise KinchainError(f"{path}: no configurations found")
        Q = np.array(rows)
    return to_radians(Q, chain) if degrees else Q


def run_plot(args: argparse.Namespace) -> int:
    return _write_figure(args, lambda: _draw_plot(args))


def _draw_plot(args: argparse.Namespace) -> Any:
    from kinchain.plot import chain3d

    model = load_robot_model(args) if args.frames == "dh" else load_robot(args)
    chain = chain3d.as_chain(model)
    q = q_option(args, chain)
    overlay = read_q_file(args.q_file, chain, args.degrees) if args.q_file else None
    if q is None and overlay is not None:
        q = overlay[-1]
    return chain3d.plot_chain(
        model,
        q,
        frames=args.frames,
        screw_axes=args.axes,
        detail={"auto": None, "on": True, "off": False}[args.detail],
        overlay=overlay,
        title=args.title,
        degrees=args.degrees,
        view=_view(args),
        dpi=args.dpi,
    )


def run_workspace(args: argparse.Namespace) -> int:
    if args.output is None and args.map_out is None:
        raise KinchainError("expected -o FILE (the picture), --map-out FILE.npz (the voxel map), or both")
    if args.map_out is not None:
        _write_map(args)
    if args.output is None:
        return 0
    return _write_figure(args, lambda: _draw_workspace(args))


def _write_map(args: argparse.Namespace) -> None:
    """The voxel map of --map-samples samples (`kinchain.scale.maps`), written to --map-out."""
    import time

    from kinchain.cli._scale import ProgressBar, executor_of, parse_count
    from kinchain.scale.maps import grid_for, workspace_map
    from kinchain.scale.sample import SampleSpec

    if not str(args.map_out).lower().endswith(".npz"):
        raise KinchainError(f"--map-out: expected a file name ending in .npz, got {args.map_out!r}")
    check_outputs({"--map-out": args.map_out}, [args.robot])
    n = parse_count(args.map_samples, "--map-samples") if args.map_samples is not None else int(args.samples)
    k = parse_count(args.partition_size, "--partition-size")
    chain = load_robot(args)
    from kinchain.plot.workspace import sampling_ranges

    ranges = sampling_ranges(chain, _float_pair(args.prismatic_range, "--prismatic-range LO", "--prismatic-range HI"))
    spec = SampleSpec(chain, n, partition_size=min(k, n), seed=args.seed, ranges=ranges)
    grid = grid_for(spec, None if args.voxel is None else parse_float(args.voxel, "--voxel"))
    bar = ProgressBar("partitions", not args.no_progress)
    t0 = time.perf_counter()
    try:
        with executor_of(args) as ex:
            vmap = workspace_map(spec, grid, dexterity=args.dexterity, executor=ex, progress=bar)
    finally:
        bar.close()
    vmap.save(args.map_out)
    g = vmap.grid
    print(f"kinchain: map of {vmap.samples:,} samples in {time.perf_counter() - t0:.2f} s: "
          f"{int(vmap.reached.sum()):,} of {g.size:,} voxels ({g.voxel:.4g} m) reached, "
          f"{vmap.outside:,} samples outside the grid; wrote {args.map_out}", file=sys.stderr)


def _draw_workspace(args: argparse.Namespace) -> Any:
    from kinchain.plot import workspace

    chain = load_robot(args)
    check_count(args.samples, "-n/--samples", 4 * (chain.dof + 16))  # q, poses, drawing
    return workspace.plot_workspace(
        chain,
        args.samples,
        seed=args.seed,
        q=q_option(args, chain),
        prismatic_range=_float_pair(args.prismatic_range, "--prismatic-range LO", "--prismatic-range HI"),
        title=args.title,
        view=_view(args),
        dpi=args.dpi,
        layout=args.layout,
        metric=args.color,
        azimuth=float(np.radians(parse_float(args.azimuth, "--azimuth"))),
        height=None if args.height is None else parse_float(args.height, "--height"),
    )
