"""Content-addressed disk cache of bake task results (the report's maps).

A task's key (:func:`.farm.task_key`) is the hash of everything its values
depend on, so a result stored under it is valid for any bake that asks for
the same key: a repeated bake, a selection already baked, another Blender
session on the same machine.  One ``.npz`` file per key under
``<dir>/<key[-2:]>/<key>.npz``, written atomically (temporary file, then
``os.replace``) and read with ``allow_pickle=False``.  Each entry carries
a tag (:func:`.farm_trust.tag`, an HMAC under the user's farm secret over
its key and arrays); a file that cannot be read, lacks the expected arrays,
dtypes and shapes, or whose tag does not verify is treated as missing and
removed (:attr:`TaskCache.removed` lists it, for one warning).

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

from . import farm_trust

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
    removed : list of pathlib.Path
        Bad entries removed since construction.
    """

    def __init__(self, directory=None, secret=None):
        self.directory = pathlib.Path(directory) if directory else default_dir()
        self.hits = self.misses = self.writes = self.corrupt = 0
        self.removed = []
        self._secret = secret
        self._lock = threading.Lock()

    @property
    def secret(self):
        """The key of the entries' tags (bytes): given, else :func:`.farm_trust.secret`."""
        if self._secret is None:
            self._secret = farm_trust.secret()
        return self._secret

    def _tag(self, key, arrays):
        return farm_trust.tag(self.secret, key, [arrays.get(k) for k in (*FIELDS, *OPTIONAL)])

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
        stored = None
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
            with os.fdopen(fd, "rb") as f, np.load(f, allow_pickle=False) as z:
                arrays = {k: z[k] for k in (*FIELDS, *OPTIONAL) if k in z.files}
                stored = str(z["tag"]) if "tag" in z.files else None
        except FileNotFoundError:
            with self._lock:
                self.misses += 1
            return None
        except Exception:                  # noqa: BLE001 - any unreadable entry is bad
            arrays = {}
        if (not _valid(arrays) or any(arrays[k].dtype != np.dtype(t) for k, t in
                                      (*FIELDS.items(), *OPTIONAL.items()) if k in arrays)
                or stored is None or not farm_trust.same(stored, self._tag(key, arrays))):
            with self._lock:
                self.corrupt += 1
                self.misses += 1
                self.removed.append(path)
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
        data["tag"] = np.array(self._tag(key, data))
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **data)
            os.replace(tmp, path)          # replaces a link itself, never writes through it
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
