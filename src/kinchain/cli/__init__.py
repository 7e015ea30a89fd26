"""The ``kinchain`` command line. Only this package prints or reads argv.

Each subcommand lives in its own module here with a ``register(subparsers)`` function that adds
its parser and sets ``func`` to a callable ``(args) -> int``. Errors that kinchain raises on
bad input (`KinchainError`, `OSError`) become one line on stderr and exit status 2; no
traceback reaches the user.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from collections.abc import Sequence

from kinchain import __version__
from kinchain._validation import KinchainError

#: Modules of this package that register subcommands, in the order of ``kinchain --help``.
COMMAND_MODULES = (
    "robots_cmd",
    "fk_cmd",
    "info_cmd",
    "dh_cmd",
    "check_cmd",
    "export_cmd",
    "calibrate_cmd",
    "simulate_cmd",
    "plan_poses_cmd",
    "accuracy_cmd",
    "evaluate_cmd",
    "plot_cmd",
    "view_cmd",
    "ik_cmd",
    "patch_urdf_cmd",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"kinchain: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="kinchain",
        description="Forward kinematics, Jacobians and calibration of serial robot manipulators.",
    )
    parser.add_argument("--version", action="version", version=f"kinchain {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for mod in COMMAND_MODULES:
        importlib.import_module(f"kinchain.cli.{mod}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``kinchain`` script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _show_warning
        try:
            return int(args.func(args) or 0)
        except BrokenPipeError:
            # The reader of our stdout went away (e.g. `| head`): stop quietly, as cat does.
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return 0
        except (KinchainError, OSError, ValueError) as exc:
            print(f"kinchain: error: {exc}", file=sys.stderr)
        except KeyboardInterrupt:
            print("kinchain: interrupted", file=sys.stderr)
            return 130
    return 2


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"kinchain: warning: {message}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
