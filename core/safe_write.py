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

__all__ = ["LinkError", "write_bytes", "check_target"]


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


def write_bytes(path, data):
    """Write ``data`` (bytes) at ``path`` whole (see the module doc)."""
    path = os.fspath(path)
    check_target(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, temp = tempfile.mkstemp(prefix=".shadow_maps_", suffix=".tmp", dir=folder)
    try:
        mask = os.umask(0)
        os.umask(mask)
        with contextlib.suppress(OSError, AttributeError):
            os.fchmod(fd, 0o666 & ~mask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(temp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temp)
        raise
