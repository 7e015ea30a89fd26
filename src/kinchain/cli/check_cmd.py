"""``kinchain check ROBOT.urdf``: every problem of a URDF (or xacro) file, with its line."""

from __future__ import annotations

import argparse
import warnings
from typing import Any

from kinchain._validation import KinchainError
from kinchain.cli._common import add_robot_argument, allow_xacro, is_mjcf, is_urdf, robot_params
from kinchain.loader import MJCF_SUFFIXES, URDF_SUFFIXES


def register(sub: Any) -> None:
    p = sub.add_parser(
        "check",
        help="report every problem of a URDF/xacro file (exit 1 if there is an error)",
        description="Report every problem of a URDF or xacro file at once (dangling links, "
        "duplicate names, cycles, several roots, non-unit or zero axes, bad numbers, mimic loops, "
        "unknown joint types), one per line as FILE:LINE: SEVERITY: ELEMENT: MESSAGE. With "
        "--base/--tip the chain between those links is checked too. Exit status: 0 without "
        "errors (warnings allowed), 1 with errors, 2 when the file cannot be read.",
    )
    add_robot_argument(p)
    p.add_argument("--strict", action="store_true", help="treat warnings as errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinchain.urdf.parse import Problem, check_and_build

    if is_mjcf(args):
        return _check_mjcf(args)
    if not is_urdf(args):
        raise KinchainError(
            f"{args.robot}: `kinchain check` reads URDF, xacro or MJCF files "
            f"({', '.join(URDF_SUFFIXES + MJCF_SUFFIXES)})"
        )
    params = robot_params(args)
    if set(params) - {"xacro_args"}:
        raise KinchainError("--param is for built-in robots, not for URDF files")
    robot, problems = check_and_build(
        args.robot, xacro_args=params.get("xacro_args"), allow_xacro=allow_xacro(args)
    )
    chain_note = ""
    if robot is not None and (args.base is not None or args.tip is not None):
        try:
            with warnings.catch_warnings():  # as before: chain warnings are not listed
                warnings.simplefilter("ignore")
                chain = robot.chain(args.base, args.tip)
            chain_note = (
                f"; chain {chain.frame_names[0]} -> {chain.frame_names[-1]}: "
                f"{chain.dof} DOF ({', '.join(chain.coordinate_names)})"
            )
        except KinchainError as exc:
            problems.append(
                Problem("error", str(exc).split(": ", 1)[-1], "chain", None, str(args.robot))
            )
    for p in problems:
        print(p)
    n_err = sum(p.severity == "error" for p in problems)
    n_warn = len(problems) - n_err
    print(
        f"{args.robot}: {n_err} error{'s' * (n_err != 1)}, "
        f"{n_warn} warning{'s' * (n_warn != 1)}{chain_note}"
    )
    if n_err or (args.strict and n_warn):
        return 1
    return 0


def _check_mjcf(args: argparse.Namespace) -> int:
    """An MJCF file: its first error (the reader stops there) or its warnings, then a summary."""
    from pathlib import Path

    from kinchain.mjcf import parse_mjcf

    if robot_params(args):
        raise KinchainError("--param and --xacro-arg are not for MJCF files")
    if not Path(args.robot).is_file():
        raise KinchainError(f"{args.robot}: no such file")
    errors: list[str] = []
    note = ""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            model = parse_mjcf(args.robot)
            if args.base is not None or args.tip is not None:
                chain = model.chain(args.base, args.tip)
                note = (
                    f"; chain {chain.frame_names[0]} -> {chain.frame_names[-1]}: "
                    f"{chain.dof} DOF ({', '.join(chain.coordinate_names)})"
                )
        except KinchainError as exc:
            errors.append(str(exc))
    for w in caught:  # "FILE:LINE: ELEMENT: MESSAGE" -> "FILE:LINE: warning: ELEMENT: MESSAGE"
        text = str(w.message)
        head, sep, rest = text.partition(": ")
        where, _, line = head.rpartition(":")
        print(f"{head}: warning: {rest}" if sep and where and line.isdigit() else f"warning: {text}")
    for e in errors:
        print(e)
    n_err, n_warn = len(errors), len(caught)
    print(f"{args.robot}: {n_err} error{'s' * (n_err != 1)}, {n_warn} warning{'s' * (n_warn != 1)}{note}")
    if n_err or (args.strict and n_warn):
        return 1
    return 0
