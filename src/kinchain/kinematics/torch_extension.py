"""kinchain's optional torch extension: FK + backward of a few configurations as a native node.

At batch 1, FK of a torch tensor with a gradient costs what torch's autograd machinery costs,
not the kinematics (~1 µs in the compiled kernels): a Python-defined `torch.autograd.Function`
node adds ~25 µs per FK + backward, a native one ~12 µs (``bench/RESULTS.md``). This module
builds that native node (``_torch_node.cpp``, a few dozen lines around the C kernels' own FK and
backward passes) against the torch installed here, once per machine; `kinchain` loads it at its
first tensor call when it is there, and serves the same calls the same way without it (the
numbers are the same to the last bit: both call the same C passes).

The build needs a C++ compiler (``$CXX``, else ``c++``) and torch's headers (they come with the
torch wheel); it takes ~20-60 s. From the shell::

    kinchain torch-extension build      # compile it (once per torch version)
    kinchain torch-extension status     # where it is, whether it loads

The library goes to ``$KINCHAIN_CACHE_DIR`` (default ``$XDG_CACHE_HOME/kinchain``, else
``~/.cache/kinchain``), under a name that hashes the torch build, the Python ABI and the
extension's sources: another torch, Python or kinchain version finds no library and uses the
Python node until it is built again. A library is loaded only from a folder and file owned by
the current user and writable by no one else (loading one is running its code).
``KINCHAIN_TORCH_EXTENSION=0`` turns the extension off (the Python node serves every call).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import stat
import sys
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

from kinchain._atomic import write_atomic
from kinchain._validation import KinchainError

__all__ = ["build", "library_path", "status"]

_HERE = Path(__file__).resolve().parent
_SOURCES = (_HERE / "_torch_node.cpp", _HERE / "_ckernels_api.h")
_MODULE = "kinchain.kinematics._torch_node"


def _cache_root() -> Path:
    env = os.environ.get("KINCHAIN_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg).expanduser() / "kinchain"
    try:
        home = Path.home()
    except RuntimeError as e:  # no HOME and no passwd entry
        raise KinchainError("no folder for kinchain's cache: set KINCHAIN_CACHE_DIR") from e
    return home / ".cache" / "kinchain"


def _torch() -> Any:
    try:
        import torch
    except ImportError as e:
        raise KinchainError("the torch extension needs torch: pip install 'kinchain[torch]'") from e
    return torch


def _key(torch: Any) -> str:
    """A hash of everything the library depends on: torch's build, its C++ ABI, the Python ABI,
    the machine, and the extension's sources."""
    h = hashlib.sha256(b"kinchain-torch-extension-1\0")
    parts = [torch.__version__, str(getattr(torch.version, "git_version", "")),
             str(getattr(torch._C, "_GLIBCXX_USE_CXX11_ABI", "")), str(Path(torch.__file__).resolve().parent),
             sys.implementation.cache_tag or "", importlib.machinery.EXTENSION_SUFFIXES[0], _machine()]
    for p in parts:
        h.update(p.encode() + b"\0")
    for src in _SOURCES:
        h.update(src.read_bytes() + b"\0")
    return h.hexdigest()[:20]


def _machine() -> str:
    return os.uname().machine if hasattr(os, "uname") else sys.platform


def library_path() -> Path:
    """Where the library for the torch installed here is (or would be) built."""
    torch = _torch()
    return _cache_root() / "torch-extension" / _key(torch) / ("_torch_node" + importlib.machinery.EXTENSION_SUFFIXES[0])


def _compiler() -> str:
    import shutil

    cxx = os.environ.get("CXX") or "c++"
    found = shutil.which(cxx)
    if found is None:
        raise KinchainError(f"the torch extension needs a C++ compiler: {cxx!r} (from $CXX, else c++) was not found")
    return found


def _command(torch: Any, cxx: str, out: Path) -> list[str]:
    import sysconfig

    tdir = Path(torch.__file__).resolve().parent
    inc = [tdir / "include", tdir / "include" / "torch" / "csrc" / "api" / "include",
           Path(sysconfig.get_paths()["include"]), _HERE]
    lib = tdir / "lib"
    abi = int(bool(getattr(torch._C, "_GLIBCXX_USE_CXX11_ABI", True)))
    cmd = [cxx, "-O2", "-std=c++17", "-fPIC", "-shared", "-fvisibility=hidden", "-w",
           f"-D_GLIBCXX_USE_CXX11_ABI={abi}"]
    cmd += [f"-I{p}" for p in inc]
    cmd += [str(_SOURCES[0]), "-o", str(out), f"-L{lib}", "-lc10", "-ltorch_cpu", "-ltorch", "-ltorch_python",
            f"-Wl,-rpath,{lib}"]
    if sys.platform == "darwin":  # the Python symbols come from the interpreter at load
        cmd.insert(1, "-undefined")
        cmd.insert(2, "dynamic_lookup")
    return cmd


def build(*, force: bool = False) -> Path:
    """Compile the extension for the torch installed here (unless it is built already, or
    `force`), and return the library's path. Raises `KinchainError` (with the compiler's
    output) where it cannot be built: no torch, no C++ compiler, Windows, or a failed compile.
    Concurrent builds are safe: each writes a temporary file that is renamed into place."""
    import subprocess
    import tempfile

    if sys.platform == "win32":
        raise KinchainError("the torch extension is built on Linux and macOS only; on Windows the "
                            "Python node serves every call")
    torch = _torch()
    target = library_path()
    if target.exists() and not force:
        return target
    cxx = _compiler()
    target.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    # not `atomic_output`: a library gets its own mode (0755, never group-writable, or it would
    # not load), and a link at its path is replaced, not written through
    fd, tmp = tempfile.mkstemp(prefix=".build-", suffix=target.suffix, dir=target.parent)
    os.close(fd)
    try:
        cmd = _command(torch, cxx, Path(tmp))
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            log = target.parent / "build.log"
            write_atomic(log, " ".join(cmd) + "\n\n" + proc.stdout + proc.stderr)
            first = next((ln for ln in proc.stderr.splitlines() if "error" in ln), proc.stderr.strip()[:200])
            raise KinchainError(f"the torch extension did not compile ({cxx}, exit {proc.returncode}): {first} "
                                f"(the compiler's whole output is in {log})")
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _trusted(path: Path) -> str | None:
    """None if `path` and its folder are the current user's and writable by no one else; else
    the reason not to load it."""
    uid = os.getuid() if hasattr(os, "getuid") else None
    for p in (path, path.parent):
        st = os.stat(p)
        if uid is not None and st.st_uid != uid:
            return f"{p} is not owned by the current user"
        if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
            return f"{p} is writable by others"
    return None


def _load(*, enabled: bool | None = None) -> ModuleType | None:
    """The built extension, initialised, or None: turned off (`enabled` False, or None and
    ``KINCHAIN_TORCH_EXTENSION=0``), not built for this torch, or not loadable (then with a
    warning that says why and how to rebuild it)."""
    if not (enabled if enabled is not None else not _disabled()):
        return None
    try:
        path = library_path()
    except (OSError, KinchainError):  # no sources (a build without them), no cache folder: none built
        return None
    try:
        if not path.is_file():
            return None
        reason = _trusted(path)
        if reason is not None:
            raise ImportError(f"not loaded: {reason}")
        spec = importlib.util.spec_from_file_location(_MODULE, path)
        if spec is None or spec.loader is None:
            raise ImportError(f"no loader for {path}")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        mod.init(KinchainError)
        return mod
    except (ImportError, OSError, KinchainError) as e:
        warnings.warn(f"kinchain's torch extension did not load ({e}); the Python node serves the calls "
                      "(the same numbers, slower at small batches). Rebuild it with "
                      "`kinchain torch-extension build --force`, or set KINCHAIN_TORCH_EXTENSION=0.", stacklevel=3)
        return None


def _disabled() -> bool:
    return os.environ.get("KINCHAIN_TORCH_EXTENSION", "").strip().lower() in ("0", "off", "false", "no")


def status() -> dict[str, Any]:
    """Where the library for the torch installed here is (``path``), whether it is ``built``,
    whether kinchain's calls on tensors use it in this process (``loaded``: kinchain loads it at
    its first call on a tensor), and whether ``KINCHAIN_TORCH_EXTENSION`` turns it off
    (``disabled``)."""
    path = library_path()
    mod = sys.modules.get("kinchain.kinematics._torch")
    return {"path": str(path), "built": path.is_file(),
            "loaded": bool(mod is not None and getattr(mod, "_NODE", None) is not None),
            "disabled": _disabled()}
