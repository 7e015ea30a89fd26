"""The ``kinchain`` command line. Only this package prints or reads argv.

Each subcommand lives in a module here with a ``register(subparsers)`` function that adds its
parser and sets ``func`` to a callable ``(args) -> int``. Only the module of the command that
runs is imported (`COMMANDS` maps each command to its module): ``kinchain fk`` does not pay for
the calibration, plotting or viewer code of the other commands. The listing of ``kinchain
--help`` comes from `COMMANDS` without importing any command module. Errors that kinchain
raises on bad input (`KinchainError`, `OSError`) become one line on stderr and exit status 2;
no traceback reaches the user.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import signal
import sys
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

from kinchain import __version__
from kinchain._validation import KinchainError, safe_text

#: The subcommands in the order of ``kinchain --help``: name, the module of this package whose
#: ``register`` adds it, and its line in the listing (the ``help`` that module gives it;
#: tests/test_startup.py checks that they agree).
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("robots", "robots_cmd", "list the built-in robots"),
    ("fk", "fk_cmd", "forward kinematics: pose and minimum coordinates for joint values"),
    ("info", "info_cmd", "joints, DOF, arm type, spherical wrist and redundancy of a robot"),
    ("dh", "dh_cmd", "derive the DH table (with base/tool transforms and a self-check) of a robot"),
    ("check", "check_cmd", "report every problem of a URDF/xacro file (exit 1 if there is an error)"),
    ("export", "export_cmd", "write a robot (or the chain --base/--tip pick) as a URDF file"),
    ("calibrate", "calibrate_cmd", "estimate DH parameters, encoder offsets, base and tool from measured poses"),
    ("measurements", "measurements_cmd", "the static postures of a ROS bag as a measurement table (CSV)"),
    ("simulate", "simulate_cmd", "perturb ROBOT into a 'true' robot and write noisy measurements of it (CSV)"),
    ("plan-poses", "plan_poses_cmd", "choose measurement configurations that maximise an observability index"),
    ("accuracy", "accuracy_cmd", "pose accuracy and repeatability (ISO 9283 style) from repeated measurements"),
    ("iso9283", "iso9283_cmd",
     "ISO 9283 performance tests: plan the cube and test poses, report AP, RP, vAP, AD, RD, drift"),
    ("evaluate", "evaluate_cmd", "score a model (nominal or calibrated) on a measurement file"),
    ("plot", "plot_cmd", "draw the chain, its joint axes and frames at a configuration (png/svg/pdf)"),
    ("workspace", "plot_cmd", "draw the workspace: sections through and across the base axis, and the 3D cloud"),
    ("view", "view_cmd", "interactive 3D view in the browser with a slider per joint (localhost only)"),
    ("ik", "ik_cmd", "inverse kinematics: joint values for target poses or positions"),
    ("compensate", "ik_cmd", "corrected joint commands: the calibrated robot reaches what the nominal model promises"),
    ("sample", "sample_cmd", "write a partitioned Parquet dataset of sampled configurations, poses and IK (resumable)"),
    ("fleet", "fleet_cmd", "calibrate and evaluate a fleet of robots from a manifest (resumable, in parallel)"),
    ("patch-urdf", "patch_urdf_cmd",
     "write a calibrated model into an existing URDF (only chain joint origins change)"),
    ("torch-extension", "torch_extension_cmd",
     "build (or locate) the optional torch extension: FK + backward at small batches as a native node"),
)

#: Modules of this package that register subcommands (a test may narrow it to the modules a
#: branch has; commands of the other modules are then left out).
COMMAND_MODULES = tuple(dict.fromkeys(module for _, module, _ in COMMANDS))


#: A negative number in any form `float` reads: ``-1``, ``-.5``, ``-1.``, ``-1e-3``, ``-5.6E+17``.
#: argparse's own pattern (``^-\d+$|^-\d*\.\d+$`` up to Python 3.12) misses the exponent
#: forms, so ``--q 0 -1e-3`` (and a pose pasted from ``fk --json``) was taken for an option.
NEGATIVE_NUMBER = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # The attribute argparse consults to tell a negative number from an option (the same
        # name from 3.8 to 3.13); no kinchain option looks like a number, so every such
        # argument is a value.
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"kinchain: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of ``kinchain``: with the name of a `command`, that of the command (and of the
    other commands its module registers), importing that module only; without one, that of
    every command (each module imported)."""
    parser, sub = _top_parser()
    modules = COMMAND_MODULES if command is None else [_module_of(command)]
    for mod in modules:
        importlib.import_module(f"kinchain.cli.{mod}").register(sub)
    return parser


def _top_parser() -> tuple[argparse.ArgumentParser, Any]:
    """The top-level parser and its (empty) subparsers action."""
    parser = _Parser(
        prog="kinchain",
        description="Forward kinematics, Jacobians and calibration of serial robot manipulators.",
    )
    parser.add_argument("--version", action="version", version=f"kinchain {__version__}")
    return parser, parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)


def _listing_parser() -> argparse.ArgumentParser:
    """The parser of ``kinchain`` without a known command first (``--help``, ``--version``, no
    argument, a misspelt command): every command listed with its line of `COMMANDS`, no
    command module imported."""
    parser, sub = _top_parser()
    for name, module, text in COMMANDS:
        if module in COMMAND_MODULES:
            sub.add_parser(name, help=text, add_help=False)
    return parser


def _module_of(command: str) -> str:
    for name, module, _ in COMMANDS:
        if name == command and module in COMMAND_MODULES:
            return module
    raise KinchainError(f"expected a kinchain command, got {command!r}")


class _Terminated(BaseException):
    """SIGTERM or SIGHUP: raised in the main thread so that the work unwinds like on Ctrl-C
    (temporary output files are removed by `kinchain._atomic`)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum: int, frame: Any) -> None:
    raise _Terminated(signum)


@contextlib.contextmanager
def _signals_unwind() -> Iterator[None]:
    old = {}
    for sig in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)):
        if sig is None:
            continue
        try:
            old[sig] = signal.signal(sig, _raise_terminated)
        except ValueError:  # not the main thread (main() called from a thread): leave it
            pass
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


class _SafeStream:
    """A text stream whose writes have their control characters escaped (newlines and tabs
    kept): names from hostile files cannot send terminal escape sequences."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        return int(self._stream.write(safe_text(text, None, keep_lines=True)))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``kinchain`` script; returns the exit status."""
    words = list(sys.argv[1:] if argv is None else argv)
    commands = {name for name, module, _ in COMMANDS if module in COMMAND_MODULES}
    # a command is the first word: the top level's only options, -h and --version, exit
    parser = build_parser(words[0]) if words and words[0] in commands else _listing_parser()
    args = parser.parse_args(words)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    # stdout carries names from files (tables, trees, problems); stderr carries kinchain's
    # own lines, whose names are escaped in `_error`/`_show_warning`, and fk's progress line,
    # whose carriage return must stay one
    out = sys.stdout
    sys.stdout = _SafeStream(out)
    try:
        with warnings.catch_warnings(), _signals_unwind(), blas_limit(words[0] if words else ""):
            warnings.simplefilter("default")
            warnings.showwarning = _show_warning
            return _run(args)
    finally:
        sys.stdout = out


#: Commands whose work is dense linear algebra on small matrices (a calibration's are thousands
#: by tens): there BLAS threads only spin against each other and the kernels' own threads. The
#: TIAGo default calibration takes 3.2 s with one OpenBLAS thread and 4.3 s with the default two
#: on an idle 2-core machine, 3.3 s against 21 s on a busy one.
ONE_BLAS_THREAD = frozenset({"calibrate", "evaluate", "simulate", "plan-poses", "accuracy", "iso9283", "fleet"})


def blas_limit(command: str) -> contextlib.AbstractContextManager[Any]:
    """One BLAS thread (threadpoolctl) while a command of `ONE_BLAS_THREAD` runs, unless the
    user chose a count (``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS``) or
    threadpoolctl is missing; no limit for the other commands (nothing to gain, start-up to lose)."""
    if command not in ONE_BLAS_THREAD or any(
        v in os.environ for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    ):
        return contextlib.nullcontext()
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        # The reader of our stdout went away (e.g. `| head`): stop quietly, as cat does.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except (KinchainError, OSError, ValueError) as exc:
        _error(str(exc) or type(exc).__name__)
    except RecursionError:
        _error("the input nests too deeply")
    except MemoryError:
        _error("out of memory (the input asks for more than this machine has)")
    except KeyboardInterrupt:
        print("kinchain: interrupted", file=sys.stderr)
        return 130
    except _Terminated as exc:
        name = signal.Signals(exc.signum).name
        print(f"kinchain: stopped by {name}", file=sys.stderr)
        return 128 + exc.signum
    except Exception as exc:  # a bug: still one line, never a traceback
        _error(f"internal error: {type(exc).__name__}: {exc} (please report this)")
    return 2


def _error(message: str) -> None:
    # the bound (MAX_MESSAGE_CHARS) holds for the whole line, prefix included
    print(safe_text(f"kinchain: error: {message}"), file=sys.stderr)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(safe_text(f"kinchain: warning: {message}"), file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
