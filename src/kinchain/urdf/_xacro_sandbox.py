"""Worker that expands one xacro file in a separate, resource-limited Python process.

Run by `kinchain.urdf.parse` as ``python -I -S _xacro_sandbox.py`` with a JSON request on stdin;
it writes the URDF text to stdout, or one error line (prefixed ``ERROR_PREFIX``) to stderr and
exits 1. It imports only the standard library, xacro and (if present) PyYAML, so it must stay
free of kinchain imports (it runs by path, not as part of the package).

Why a subprocess: xacro evaluates the ``${...}`` and ``$(eval ...)`` expressions of the file as
Python. xacro 2.1.1 forbids names that start with ``__`` in the outer expression only, so
``${[f.__self__.__import__('os').system('...') for f in [len]][0]}`` (names inside a
comprehension live in a nested code object) or ``$(eval getattr(...))`` (full builtins) runs
any code. Here:

* the expression evaluators are replaced by ones that check the whole syntax tree first: no
  name starting with ``__``, no attribute starting with ``_`` and none of the frame/code
  introspection attributes (``gi_frame``, ``f_globals``, ``format``, ...), no builtins beyond
  the few xacro lists (``vars`` and ``type`` removed: they reach attributes by string);
* after xacro is imported no further module can be imported, and ``os.system``, ``fork``,
  ``exec*``, ``spawn*`` and ``popen`` are removed;
* the process runs under ``setrlimit``: CPU seconds, address space, no file may be written
  (``RLIMIT_FSIZE`` 0), no child processes (``RLIMIT_NPROC`` 0, not effective for root), and
  the parent kills it after a wall-clock timeout or when its output passes ``max_bytes``;
* its environment holds only the ``ROS_*``/``AMENT_*`` variables (``$(env ...)`` sees nothing
  else).

This is containment, not a proof: a file that escapes the checks still runs inside those
limits. Untrusted xacro files are refused unless the caller opts in (``allow_xacro=True``).
"""

from __future__ import annotations

import ast
import json
import os
import re
import sys
from typing import Any

ERROR_PREFIX = "kinchain-xacro-error: "

#: Attribute names an expression may not use (besides any starting with "_"): they reach
#: frames, code objects, globals or attribute access by string, and from there builtins.
_BLOCKED_ATTR_PREFIXES = ("_", "f_", "gi_", "cr_", "ag_", "co_", "tb_", "func_", "im_")
_BLOCKED_ATTRS = frozenset({"mro", "format", "format_map"})


class RefusedExpression(Exception):
    """An expression that uses something the restricted evaluator does not allow."""


def check_expression(expr: str) -> Any:
    """Compile `expr` (mode "eval") after checking every node of its syntax tree."""
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError as exc:
        raise RefusedExpression(f"invalid expression {expr.strip()[:80]!r}: {exc.msg}") from None
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and (
            node.attr.startswith(_BLOCKED_ATTR_PREFIXES) or node.attr in _BLOCKED_ATTRS
        ):
            raise RefusedExpression(f"attribute .{node.attr} is not allowed in xacro expressions")
        if isinstance(node, ast.Name) and node.id.startswith("__"):
            raise RefusedExpression(f"name {node.id} is not allowed in xacro expressions")
    return compile(tree, "<expression>", "eval")


def _limit(max_cpu_s: int, max_memory: int) -> None:
    try:
        import resource
        import signal
    except ImportError:  # pragma: no cover - not POSIX: only the parent's timeout applies
        return
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a file write fails (EFBIG), no core dump
    # CPU: the soft limit sends SIGXCPU (the parent reports the time limit); the hard limit,
    # two seconds later, SIGKILL (with soft == hard Linux sends SIGKILL at once)
    for name, soft, hard in (
        ("RLIMIT_CPU", max_cpu_s, max_cpu_s + 2),
        ("RLIMIT_AS", max_memory, max_memory),
        ("RLIMIT_FSIZE", 0, 0),
        ("RLIMIT_CORE", 0, 0),
        ("RLIMIT_NPROC", 0, 0),
    ):
        which = getattr(resource, name, None)
        if which is None:  # pragma: no cover
            continue
        try:
            resource.setrlimit(which, (soft, hard))
        except (ValueError, OSError):  # pragma: no cover - a hard limit below ours
            pass


def _find_package(pkg: str, start: str) -> str | None:
    """Directory of ROS package `pkg` without ROS: a folder named `pkg` that is the xacro file's
    ancestor or a child of one, or one in ``ROS_PACKAGE_PATH``."""
    here = os.path.dirname(os.path.realpath(start))
    while True:
        if os.path.basename(here) == pkg:
            return here
        if os.path.isdir(os.path.join(here, pkg)):
            return os.path.join(here, pkg)
        up = os.path.dirname(here)
        if up == here:
            break
        here = up
    for r in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if r and os.path.isdir(os.path.join(r, pkg)):
            return os.path.join(r, pkg)
    return None


def _restrict(xacro: Any, sa: Any, path: str) -> None:
    """Replace xacro's evaluators by checked ones and remove the escape hatches."""
    import builtins

    def safe_eval(expr: str, globals: Any, locals: Any = None) -> Any:
        code = check_expression(expr)
        globals.update(__builtins__={})
        return eval(code, globals, locals)

    xacro.safe_eval = safe_eval
    symbols = xacro._global_symbols
    for table in (symbols, symbols.get("python")):
        if table is not None:
            for name in ("vars", "type"):
                dict.pop(table, name, None)

    allowed = {k: v for k, v in sa._eval_dict["__builtins__"].items()}

    def subst_eval(s: str, context: Any) -> str:
        code = check_expression(s)
        context.setdefault("arg", {})

        def arg(name: str) -> Any:
            return sa.convert_value(sa._eval_arg(name, args=context["arg"]), "auto")

        functions = {"arg": arg, "dirname": lambda: sa._eval_dirname(context["filename"])}
        functions.update({k: v for k, v in sa._eval_dict.items() if k != "__builtins__"})
        return str(eval(code, {"__builtins__": dict(allowed)}, sa._DictWrapper(context["arg"], functions)))

    sa._eval = subst_eval

    original_find = sa._eval_find

    def find(pkg: str) -> str:
        try:
            return str(original_find(pkg))
        except Exception:  # no ament/rospkg, or the package is unknown to them
            found = _find_package(pkg, path)
            if found is None:
                raise RuntimeError(
                    f"$(find {pkg}): no folder {pkg!r} next to or above {path}, nor in ROS_PACKAGE_PATH"
                ) from None
            return found

    sa._eval_find = find
    for mod in (os, sys.modules.get("posix")):
        for name in list(vars(mod)):
            if name in ("system", "popen", "fork", "forkpty", "kill", "killpg") or name.startswith(
                ("exec", "spawn", "posix_spawn")
            ):
                try:
                    delattr(mod, name)
                except AttributeError:  # pragma: no cover
                    pass
    real_import = builtins.__import__

    def no_new_imports(name: str, globals: Any = None, locals: Any = None, fromlist: Any = (), level: int = 0) -> Any:
        if level == 0 and name not in sys.modules:
            raise ImportError(f"importing {name!r} is not allowed while expanding xacro")
        return real_import(name, globals, locals, fromlist, level)

    builtins.__import__ = no_new_imports


def main() -> int:
    request = json.loads(sys.stdin.read())
    _limit(int(request["cpu_s"]), int(request["memory"]))
    sys.path[:] = [p for p in request["sys_path"] if p]
    path = request["path"]
    try:
        import xml.dom.expatbuilder
        import xml.dom.minidom
        import xml.parsers.expat  # noqa: F401

        import xacro
        import xacro.substitution_args as sa

        try:
            import yaml  # noqa: F401 - xacro.load_yaml imports it lazily
        except ImportError:
            pass
    except ImportError as exc:
        print(f"{ERROR_PREFIX}cannot import xacro: {exc}", file=sys.stderr)
        return 1
    _restrict(xacro, sa, path)
    try:
        doc = xacro.process_file(path, mappings=request["args"])
        out = doc.toxml().encode("utf-8")
    except SystemExit as exc:  # xacro exits on some errors
        print(f"{ERROR_PREFIX}xacro failed (exit {exc.code})", file=sys.stderr)
        return 1
    except MemoryError:
        print(f"{ERROR_PREFIX}xacro expansion ran out of its memory limit", file=sys.stderr)
        return 1
    except RecursionError:
        print(f"{ERROR_PREFIX}xacro expansion nests too deeply", file=sys.stderr)
        return 1
    except Exception as exc:  # xacro raises assorted exception types
        inner: Any = exc
        while inner is not None and not isinstance(inner, (MemoryError, RecursionError)):
            inner = getattr(inner, "exc", None) or inner.__cause__ or inner.__context__
        if inner is not None:
            why = "ran out of its memory limit" if isinstance(inner, MemoryError) else "nests too deeply"
            print(f"{ERROR_PREFIX}xacro expansion {why}", file=sys.stderr)
            return 1
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        msg = re.sub(r"^<class '[\w.]+'>: ", "", msg)  # xacro wraps other errors so
        print(f"{ERROR_PREFIX}xacro failed: {msg.strip()}", file=sys.stderr)
        return 1
    if len(out) > int(request["max_bytes"]):
        limit = request["max_bytes"]
        print(f"{ERROR_PREFIX}the xacro output is larger than {limit} bytes (max_bytes)", file=sys.stderr)
        return 1
    sys.stdout.buffer.write(out)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
