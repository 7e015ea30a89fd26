"""Output files written completely or not at all (one mechanism for every writer in kinchain).

`atomic_output` gives a temporary path to write; when the block ends without an error the
content goes to the target, and on any error, an interrupt, SIGTERM or SIGHUP (the CLI turns
those into an exception) the temporary file is removed and an existing target stays untouched.
What "goes to the target" means depends on what the target is:

* a new file, or an existing regular file with one link: the temporary file is made in the
  folder of the resolved target, given the existing file's mode and owner (or 0666 less the
  umask for a new file), and renamed over it (atomic on POSIX);
* a symbolic link: followed (to the end of a chain, even a dangling one); the link stays and
  its target is written as above;
* a regular file with several hard links: written through (truncated and rewritten in place,
  after the complete content is ready), so every link sees the new content; this one step is
  not atomic;
* a device, a FIFO (named pipe) or another non-regular file (``/dev/null``, ``/dev/stdout``):
  written through, never replaced (the temporary file then lies in the system's temporary
  folder); a socket is refused;
* a directory, or an existing file without write permission (for root: without any write
  bit): refused with a `KinchainError`, before anything is written.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from kinchain._validation import KinchainError

__all__ = ["atomic_output", "check_writable", "write_atomic"]


def _describe(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def check_writable(
    path: str | os.PathLike[str], *, overwrite: bool = True
) -> tuple[Path, os.stat_result | None, bool]:
    """The resolved target of `path` (symlinks followed), its `os.stat` (None if missing) and
    whether it must be written through (not a regular file, several hard links, or reached
    through a ``/proc`` link such as ``/dev/stdout``); raise `KinchainError` for a target
    `atomic_output` refuses (directory, socket, read-only file, an existing file without
    `overwrite`)."""
    target = Path(path)
    real = Path(os.path.realpath(target))
    try:
        st: os.stat_result | None = os.stat(target)  # the kernel follows every link
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise KinchainError(f"{target}: cannot write: {exc.strerror or exc}") from None
    if st is None:
        return real, None, False
    try:
        rst = os.stat(real)
        same = (rst.st_dev, rst.st_ino) == (st.st_dev, st.st_ino)
    except OSError:
        same = False
    if not same:  # e.g. /dev/stdout -> /proc/self/fd/1 -> "pipe:[...]": open it as given
        real = target
    if stat.S_ISDIR(st.st_mode):
        raise KinchainError(f"{target}: is a directory")
    if stat.S_ISSOCK(st.st_mode):
        raise KinchainError(f"{target}: is a socket; refusing to write to it")
    if not overwrite:
        raise KinchainError(f"{target}: exists; refusing to overwrite it")
    # os.access says yes to root for any file, so root honours the write bits themselves
    root = hasattr(os, "geteuid") and os.geteuid() == 0
    if stat.S_ISREG(st.st_mode) and (not st.st_mode & 0o222 if root else not os.access(real, os.W_OK)):
        raise KinchainError(f"{target}: is read-only; refusing to overwrite it")
    return real, st, not same or not stat.S_ISREG(st.st_mode) or st.st_nlink > 1


@contextmanager
def atomic_output(path: str | os.PathLike[str], *, overwrite: bool = True, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary file path to write; on success its content goes to `path` (see the
    module docstring for links, devices and FIFOs).

    `suffix` ends the temporary name (e.g. ``".tmp.png"`` for writers that pick a format by
    suffix). OS errors become a `KinchainError` naming the target.
    """
    # imported here: tempfile and shutil (with bz2, lzma, random) cost ~7 ms at the start-up of
    # every command that can write a file, most of which print to the terminal instead
    import shutil
    import tempfile

    target = Path(path)
    real, st, through = check_writable(target, overwrite=overwrite)
    # written through: the temporary file goes to the system's temporary folder (never create
    # files in /dev and the like); otherwise next to the resolved target, for the rename
    folder = Path(tempfile.gettempdir()) if through else real.parent
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=f".{real.name}.", suffix=suffix)
    except OSError as exc:
        raise KinchainError(f"{target}: cannot write: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if through:
            # write through: the node (device, FIFO, hard-linked file) stays what it is
            with open(tmp, "rb") as src, open(real, "wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
            tmp.unlink()
            return
        if st is None:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
        else:
            os.chmod(tmp, stat.S_IMODE(st.st_mode))
            if hasattr(os, "getuid") and (st.st_uid, st.st_gid) != (os.getuid(), os.getgid()):
                try:
                    os.chown(tmp, st.st_uid, st.st_gid)
                except PermissionError:  # not ours to give away: keep the group at least
                    try:
                        os.chown(tmp, -1, st.st_gid)
                    except PermissionError:
                        pass
        os.replace(tmp, real)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise KinchainError(f"{target}: cannot write: {exc.strerror or exc}") from None
        raise


def write_atomic(path: str | os.PathLike[str], text: str, *, overwrite: bool = True) -> None:
    """Write text (UTF-8) to `path` completely or not at all (see `atomic_output`)."""
    with atomic_output(path, overwrite=overwrite) as tmp:
        tmp.write_text(text, encoding="utf-8")
