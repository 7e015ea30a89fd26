"""Pieces shared by the subcommands: the ROBOT argument and its loading, joint-value parsing,
checks of output paths and writing of outputs (to a file, atomically, or to stdout)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from kinchain._validation import KinchainError
from kinchain.kinematics.chain import Chain
from kinchain.kinematics.dh import DHRobot
from kinchain.loader import DESCRIPTION_SUFFIXES, MJCF_SUFFIXES, URDF_SUFFIXES, load, load_model

if TYPE_CHECKING:
    from kinchain.urdf.model import UrdfRobot


#: Exit status of a command whose numerical goal was not met: a calibration that did not
#: converge (`kinchain calibrate`), a target or command that inverse kinematics did not reach
#: within the tolerance (`kinchain ik`, `kinchain compensate`). 2 is bad input, 0 success.
NOT_CONVERGED = 3


def add_robot_argument(p: argparse.ArgumentParser) -> None:
    """ROBOT (built-in name or file) plus --base/--tip (URDF links or frames) and --xacro-arg."""
    p.add_argument("robot", metavar="ROBOT", help="built-in robot name (see `kinchain robots`), "
                   "a TOML description, a URDF/xacro file or a MuJoCo MJCF file (.xml)")
    p.add_argument("--base", help="base link/frame (MJCF: body or site) of the chain (default: the root)")
    p.add_argument("--tip", help="tip link/frame (MJCF: body or site) of the chain (default: the single leaf)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="link length of a parameterised built-in robot, e.g. --param L1=0.5 (m)")
    p.add_argument("--xacro-arg", action="append", default=[], metavar="NAME:=VALUE",
                   help="argument passed to xacro when ROBOT is a .xacro file")
    p.add_argument("--allow-xacro", action="store_true",
                   help="expand a .xacro ROBOT (refused otherwise): xacro runs the Python "
                   "expressions in the file, so only for files you trust (they run restricted, "
                   "in a separate time- and memory-limited process)")


def robot_params(args: argparse.Namespace) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for item in getattr(args, "param", []) or []:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise KinchainError(f"--param expects NAME=VALUE, got {item!r}")
        params[key] = parse_float(val, f"--param {key}")
    xargs = getattr(args, "xacro_arg", []) or []
    if xargs:
        if not is_urdf(args):
            raise KinchainError("--xacro-arg is only for .xacro/.urdf files")
        mapping = {}
        for item in xargs:
            key, sep, val = item.partition(":=")
            if not sep:
                key, sep, val = item.partition("=")
            if not sep or not key:
                raise KinchainError(f"--xacro-arg expects NAME:=VALUE, got {item!r}")
            mapping[key] = val
        params["xacro_args"] = mapping
    return params


def is_urdf(args: argparse.Namespace) -> bool:
    """Whether ROBOT is a URDF or xacro file (by its suffix)."""
    return str(args.robot).lower().endswith(URDF_SUFFIXES)


def is_mjcf(args: argparse.Namespace) -> bool:
    """Whether ROBOT is a MuJoCo MJCF file (by its suffix)."""
    return str(args.robot).lower().endswith(MJCF_SUFFIXES)


def parse_robot_urdf(args: argparse.Namespace) -> UrdfRobot:
    """The whole URDF tree of ROBOT (a URDF/xacro file), expanded with --xacro-arg."""
    from kinchain.urdf import parse_urdf

    return parse_urdf(
        args.robot, xacro_args=robot_params(args).get("xacro_args"), allow_xacro=allow_xacro(args)
    )


def allow_xacro(args: argparse.Namespace) -> bool:
    """Whether --allow-xacro was given."""
    return bool(getattr(args, "allow_xacro", False))


def load_robot(args: argparse.Namespace) -> Chain:
    """The `Chain` that ROBOT, --base, --tip, --param and --xacro-arg select."""
    return load(args.robot, base=args.base, tip=args.tip, allow_xacro=allow_xacro(args), **robot_params(args))


def load_robot_model(args: argparse.Namespace) -> Chain | DHRobot:
    """The robot as described (a `DHRobot` for DH sources); --base/--tip refused for DH."""
    if args.base is None and args.tip is None:
        return load_model(args.robot, allow_xacro=allow_xacro(args), **robot_params(args))
    return load_robot(args)


def parse_float(text: str, what: str) -> float:
    """A finite float from text, or a one-line error naming `what`."""
    try:
        x = float(text)
    except ValueError:
        raise KinchainError(f"{what}: not a number: {text!r}") from None
    if not math.isfinite(x):
        raise KinchainError(f"{what}: expected a finite number, got {text!r}")
    return x


def positive_float(text: str) -> float:
    """argparse ``type=``: a finite number > 0 (a bad value is one argparse error line)."""
    x = _finite_float(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return x


def geom_tolerance(text: str) -> float:
    """argparse ``type=``: a geometric tolerance, a number in (0, 0.1) (rad, and relative to the
    robot's size for distances)."""
    x = _finite_float(text)
    if not 0 < x < 0.1:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 0.1) (rad), got {text!r}")
    return x


def nonnegative_float(text: str) -> float:
    """argparse ``type=``: a finite number >= 0 (a bad value is one argparse error line)."""
    x = _finite_float(text)
    if not x >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return x


def _finite_float(text: str) -> float:
    try:
        return parse_float(text, "value")
    except KinchainError:
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}") from None


def parse_q(values: list[str], chain: Chain, degrees: bool) -> np.ndarray:
    """Joint coordinates from --q strings (radians, or degrees for revolute joints if asked)."""
    if len(values) != chain.dof:
        raise KinchainError(
            f"expected {chain.dof} joint values for {chain.name} "
            f"({', '.join(chain.coordinate_names)}), got {len(values)}"
        )
    q = np.array([parse_float(v, f"--q value {i + 1}") for i, v in enumerate(values)])
    return to_radians(q, chain) if degrees else q


def q_option(args: argparse.Namespace, chain: Chain) -> np.ndarray | None:
    """--q (revolute values in degrees with --degrees) in rad and m, or None when not given."""
    return None if args.q is None else parse_q(args.q, chain, args.degrees)


def revolute_mask(chain: Chain) -> np.ndarray:
    """Which coordinates of q are revolute (degrees apply to those only)."""
    names = chain.coordinate_names
    return np.array([chain.joint_types[chain.joint_names.index(n)] == "revolute" for n in names])


def to_radians(q: np.ndarray, chain: Chain) -> np.ndarray:
    """q (..., dof) with revolute values in degrees -> in radians (prismatic ones unchanged)."""
    return np.where(revolute_mask(chain), np.deg2rad(q), q)


def to_degrees(q: np.ndarray, chain: Chain) -> np.ndarray:
    """q (..., dof) in radians -> revolute values in degrees (prismatic ones unchanged)."""
    return np.where(revolute_mask(chain), np.rad2deg(q), q)


def split_names(items: Iterable[str]) -> list[str]:
    """Names from repeatable options that also take comma- or space-separated lists (--fix)."""
    return [s for item in items for s in item.replace(",", " ").split()]


def check_description_output(
    path: str, inputs: Iterable[str] = (), *, force: bool = False, what: str = "a description file"
) -> None:
    """Refuse an output path that is not a description file (.toml, .yaml, .yml), one that
    `check_outputs` refuses and, without `force`, one that is the same file as one of
    `inputs`; call before any work is done."""
    if not path.lower().endswith(DESCRIPTION_SUFFIXES):
        raise KinchainError(
            f"{path}: expected {what} ending in {', '.join(DESCRIPTION_SUFFIXES)} (TOML or YAML)"
        )
    check_outputs({"the output": path}, inputs, force)


def check_outputs(
    outputs: dict[str, str | None], inputs: Iterable[str | None], force: bool | None = None
) -> None:
    """Refuse two outputs on one path, an output in a missing folder, an output that cannot be
    written (a directory, a socket, a read-only file: `kinchain._atomic.check_writable`) and
    an output on an input file, through symbolic or hard links too (unless `force`; None: the
    command has no --force). Run before anything is written, so that a command writes every
    output file or none. ``-`` (stdout) is always fine."""
    from kinchain._atomic import check_writable

    seen: dict[str, str] = {}
    sources = [src for src in inputs if src and src != "-"]
    for flag, path in outputs.items():
        if path is None or path == "-":
            continue
        out = Path(path)
        key = os.path.realpath(out)
        if key in seen:
            raise KinchainError(f"{path}: given to both {seen[key]} and {flag}")
        seen[key] = flag
        if not Path(key).parent.is_dir():
            raise KinchainError(f"{path}: cannot write {flag}: no folder {str(out.parent)!r}")
        check_writable(out)
        if force or not out.exists():
            continue
        for src in sources:
            if _same_file(out, src):
                hint = " (use --force)" if force is not None else ""
                raise KinchainError(f"{path}: is the input file {src}; refusing to overwrite it{hint}")


def _same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name one file (links followed); False when either is missing."""
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return False


def check_count(n: int, flag: str, per_item: int, *, minimum: int = 1, what: str = "samples") -> None:
    """Refuse a count option below `minimum`, or one whose ``n x per_item`` numbers (what one
    sample, pose or row costs) pass `kinchain.kinematics.derive.MAX_SAMPLED_VALUES`; checked
    before anything is allocated, so ``-n 1000000000`` is one line, not a MemoryError."""
    from kinchain.kinematics.derive import MAX_SAMPLED_VALUES

    if n < minimum:
        expected = f"a positive number of {what}" if minimum == 1 else f"at least {minimum} {what}"
        raise KinchainError(f"{flag}: expected {expected}, got {n}")
    most = MAX_SAMPLED_VALUES // max(int(per_item), 1)
    if n > most:
        raise KinchainError(
            f"{flag}: at most {most} for this robot ({per_item} numbers each; "
            f"{MAX_SAMPLED_VALUES:.0e} in all bounds time and memory), got {n}"
        )


def dumps_json(obj: Any, what: str = "the result", **kwargs: Any) -> str:
    """`json.dumps` that refuses non-finite numbers: JSON has no Infinity or NaN (Python's
    default writes them, and strict readers reject the file). `what` names the data in the
    one-line error (e.g. a pose that overflowed)."""
    import json

    try:
        return json.dumps(obj, allow_nan=False, **kwargs)
    except ValueError:
        raise KinchainError(
            f"{what} holds non-finite numbers (inf or nan, e.g. an overflow), which JSON cannot "
            "represent; refusing to write invalid JSON"
        ) from None


def write_output(path: str, text: str) -> bool:
    """Write `text` to `path` completely or not at all, or to stdout when `path` is ``"-"``;
    True when a file was written."""
    if path == "-":
        sys.stdout.write(text)
        return False
    from kinchain._atomic import write_atomic

    write_atomic(path, text)
    return True


@contextlib.contextmanager
def stdout_when_done() -> Iterator[IO[str]]:
    """A text buffer that is copied to stdout when the block ends without an error, so that
    nothing reaches stdout before the whole input is read and valid (the rows are kept in memory
    up to 64 MB, then in a temporary file)."""
    import shutil
    import tempfile

    with tempfile.SpooledTemporaryFile(max_size=64 << 20, mode="w+", encoding="utf-8", newline="") as buf:
        yield buf
        buf.seek(0)
        shutil.copyfileobj(buf, sys.stdout)
