"""Content-addressed disk cache of bake task results (the report's maps).

A task's key (:func:`.farm.task_key`) is the hash of everything its values
depend on, so a result stored under it is valid for any bake that asks for
the same key: a repeated bake, a selection already baked, another Blender
session on the same machine.  One ``.npz`` file per key under
``<dir>/<key[-2:]>/<key>.npz``, written atomically (temporary file, then
``os.replace``) and read with ``allow_pickle=False``; a file that does not
have the expected arrays, dtypes and shapes is treated as missing (and
removed).

Location: :func:`default_dir` (``$SHADOW_MAPS_CACHE``, else the user's cache
directory), never inside the extension.  Nothing here imports Blender or
Dask.
"""
from __future__ import annotations

import os
import pathlib
import re
import sys
import tempfile
import threading

import numpy as np

__all__ = ["TaskCache", "default_dir", "ENV_VAR", "FIELDS"]

#: Environment variable naming the cache directory.
ENV_VAR = "SHADOW_MAPS_CACHE"
#: Stored arrays of one task result: name -> dtype.
FIELDS = {"keys": np.int64, "tri": np.int64, "bary": np.float64, "inside": np.bool_,
          "interior": np.bool_, "radiance": np.float32, "luma": np.float64,
          "seconds": np.float64}
#: Stored only by directional bakes: name -> dtype.
OPTIONAL = {"direction": np.float32}
_KEY = re.compile(r"[0-9A-Za-z_.\-]{8,200}")


def default_dir():
    """The cache directory: ``$SHADOW_MAPS_CACHE``, else the user cache dir.

    Returns
    -------
    pathlib.Path
        Linux ``$XDG_CACHE_HOME/shadow_maps/tasks`` (``~/.cache``), macOS
        ``~/Library/Caches/shadow_maps/tasks``, Windows
        ``%LOCALAPPDATA%\\shadow_maps\\cache\\tasks``.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        return pathlib.Path(env).expanduser()
    home = pathlib.Path.home()
    if sys.platform == "win32":
        base = pathlib.Path(os.environ.get("LOCALAPPDATA") or home / "AppData" / "Local")
        return base / "shadow_maps" / "cache" / "tasks"
    if sys.platform == "darwin":
        return home / "Library" / "Caches" / "shadow_maps" / "tasks"
    base = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or home / ".cache")
    return base / "shadow_maps" / "tasks"


def _valid(arrays):
    try:
        n = arrays["keys"].shape
        return (len(n) == 1 and arrays["tri"].shape == n and arrays["bary"].shape == (n[0], 3)
                and arrays["inside"].shape == n and arrays["interior"].shape == n
                and arrays["radiance"].shape == (n[0], 2, 3) and arrays["luma"].shape == (n[0], 2)
                and arrays["seconds"].shape == ()
                and ("direction" not in arrays or arrays["direction"].shape == (n[0], 2, 4)))
    except (KeyError, AttributeError):
        return False


class TaskCache:
    """Task results on disk, by key.

    Parameters
    ----------
    directory : str or path-like, optional
        Default :func:`default_dir`.  Created on the first write.

    Attributes
    ----------
    hits, misses, writes, corrupt : int
        Counters since construction (this process).
    """

    def __init__(self, directory=None):
        self.directory = pathlib.Path(directory) if directory else default_dir()
        self.hits = self.misses = self.writes = self.corrupt = 0
        self._lock = threading.Lock()

    def path(self, key):
        """File of ``key`` (ValueError for a key that is not a plain name)."""
        if not _KEY.fullmatch(str(key)):
            raise ValueError(f"bad cache key {key!r}")
        return self.directory / key[-2:] / f"{key}.npz"

    def get(self, key):
        """The stored result of ``key``: dict of :data:`FIELDS` arrays, or None.

        The :class:`.bake.TaskResult` arrays of a task as its worker returned
        them (faces and triangles local to the task): ``keys`` (n,) int64,
        ``tri`` (n,) int64, ``bary`` (n, 3) float64, ``inside``, ``interior``
        (n,) bool, ``radiance`` (n, 2, 3) float32, ``luma`` (n, 2) float64, and
        ``seconds`` () float64 (the task's wall time when it ran); directional
        bakes also ``direction`` (n, 2, 4) float32.
        """
        path = self.path(key)
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in (*FIELDS, *OPTIONAL) if k in z.files}
        except FileNotFoundError:
            with self._lock:
                self.misses += 1
            return None
        except (OSError, ValueError, EOFError):
            arrays = {}
        if not _valid(arrays) or any(arrays[k].dtype != np.dtype(t) for k, t in
                                     (*FIELDS.items(), *OPTIONAL.items()) if k in arrays):
            with self._lock:
                self.corrupt += 1
                self.misses += 1
            try:
                path.unlink()
            except OSError:
                pass
            return None
        with self._lock:
            self.hits += 1
        return arrays

    def put(self, key, arrays):
        """Store ``arrays`` (the :meth:`get` fields) under ``key``, atomically."""
        path = self.path(key)
        data = {k: np.asarray(arrays[k], t) for k, t in FIELDS.items()}
        data.update({k: np.asarray(arrays[k], t) for k, t in OPTIONAL.items()
                     if arrays.get(k) is not None})
        if not _valid(data):
            raise ValueError("task result arrays have the wrong shapes")
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **data)
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
        with self._lock:
            self.writes += 1

    def __contains__(self, key):
        return self.path(key).is_file()

    def __len__(self):
        if not self.directory.is_dir():
            return 0
        return sum(1 for _ in self.directory.glob("*/*.npz"))
