"""Output files written whole or not at all.

Every file micromech writes (CSV, JSON, PNG, TOML) goes through :func:`atomic_write`: the
content is written to a temporary file beside the target, which then replaces it in one
step (``os.replace``), so a reader sees the previous file or the new one, never a part.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
import threading
from collections.abc import Callable

_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    """The process's umask, read without changing it where Linux tells it (setting it
    to 0 and back is not thread-safe: two threads doing so left it at 0, and every file
    made after that writable by all); elsewhere set and restored under a lock."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    with _UMASK_LOCK:
        mask = os.umask(0)
        os.umask(mask)
        return mask


def write_target(path) -> str:
    """The file that writing ``path`` replaces: a symbolic link's target (the link is
    kept and written through). An existing path that is not a regular file (a directory,
    a device, a pipe) raises a FileExistsError that names it: replacing /dev/null or a
    directory with a CSV is never what was meant."""
    text = os.fspath(path)
    if not text:
        raise FileNotFoundError(errno.ENOENT, "an empty path names no file", text)
    final = os.path.realpath(text)
    if os.path.islink(final):  # (realpath stops at a link that leads back to itself)
        raise OSError(errno.ELOOP, "is a symbolic link that leads back to itself", text)
    if os.path.exists(final) and not os.path.isfile(final):
        raise FileExistsError(errno.EEXIST, "exists and is not a regular file", text)
    return final


def input_named_by(out, inputs: dict):
    """The name (a key of ``inputs``: name -> path, None where not given) of the input
    file that the output path ``out`` is, by name or through a link, or None: writing
    ``out`` would replace that input. An input that is not there is none."""
    if not os.path.exists(out):
        return None
    for name, path in inputs.items():
        with contextlib.suppress(OSError):
            if path is not None and os.path.samefile(out, path):
                return name
    return None


def temporary_beside(final: str) -> tuple[int, str]:
    """A new temporary file beside ``final`` (:func:`write_target`'s path), named after
    it: (descriptor, path)."""
    directory = os.path.dirname(final)
    return tempfile.mkstemp(prefix=f".{os.path.basename(final)}.", suffix=".tmp", dir=directory)


def atomic_write(path, write: Callable, *, binary: bool = False) -> str:
    """Write ``path`` whole or not at all: ``write(fh)`` fills a temporary file in the
    same directory (opened for text in UTF-8, or ``binary``), which then replaces the
    target (:func:`write_target`). The new file has the mode of the one it replaces, or
    the mode a plain ``open`` gives (0o666 less the umask). On any error the temporary
    file is removed and the target left as it was. Returns the path written."""
    final = write_target(path)
    fd, tmp = temporary_beside(final)
    try:
        try:
            mode = stat.S_IMODE(os.stat(final).st_mode)
        except FileNotFoundError:
            mode = 0o666 & ~_umask()
        os.fchmod(fd, mode)
        with (
            os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="\n")
        ) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return final
