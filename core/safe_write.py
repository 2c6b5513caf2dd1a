"""Writing a file whole, with the user's umask, never through a link (issue 32,
findings 8 and 10).

:func:`write_bytes` refuses a path that is a symbolic link (:class:`LinkError`),
writes a temporary file beside it (mode ``0666 & ~umask``, as ``open`` makes),
flushes it to disk and moves it into place with ``os.replace``, which replaces the
directory entry itself: a reader sees the old file or the new one, never half.
"""
from __future__ import annotations

import contextlib
import os
import tempfile

__all__ = ["LinkError", "write_bytes", "write_temp", "check_target", "TEMP_PREFIX",
           "TEMP_SUFFIX"]


class LinkError(OSError):
    """The path to write is a symbolic link (never written through)."""


def check_target(path):
    """Raise :class:`LinkError` when ``path`` is a link, :class:`OSError` when its
    folder is missing or not writable: what a later write would meet, found first."""
    path = os.fspath(path)
    if os.path.islink(path):
        raise LinkError(f"{path} is a symbolic link: Shadow Maps never writes through "
                        "links; remove the link or name another file")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise OSError(f"{folder} does not exist: create the folder first")
    if not os.access(folder, os.W_OK):
        raise OSError(f"{folder} is not writable: name a file in a folder you can write")


#: Temporary files' names: ``.shadow_maps_<random>.tmp`` beside the file they become.
TEMP_PREFIX, TEMP_SUFFIX = ".shadow_maps_", ".tmp"


def write_temp(folder, data):
    """``data`` (bytes) in a new temporary file in ``folder``, flushed to disk,
    mode ``0666 & ~umask``; returns its path (the caller moves it into place)."""
    fd, temp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=TEMP_SUFFIX, dir=folder)
    try:
        mask = os.umask(0)
        os.umask(mask)
        with contextlib.suppress(OSError, AttributeError):
            os.fchmod(fd, 0o666 & ~mask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temp)
        raise
    return temp


def write_bytes(path, data):
    """Write ``data`` (bytes) at ``path`` whole (see the module doc)."""
    path = os.fspath(path)
    check_target(path)
    temp = write_temp(os.path.dirname(os.path.abspath(path)), data)
    try:
        os.replace(temp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temp)
        raise
