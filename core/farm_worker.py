"""What runs on a farm worker: the environment check and the direct-pass task.

A worker has only Python, ``dask[distributed]``, numpy and embreex; the client
uploads this core as package :data:`.executors.ALIAS` (:func:`core_zip`).  Task
graphs name only builtins (``operator.call`` of a function the worker
unpickles from bytes, :mod:`.farm`), so the scheduler never imports this
package; :func:`guarded` keeps this package's exceptions out of what workers
send back (a scheduler could not unpickle them).

Nothing here imports Dask or Blender.
"""
from __future__ import annotations

import collections
import functools
import hashlib
import importlib.metadata
import importlib.resources
import io
import json
import os
import platform
import sys
import threading
import zipfile

import numpy as np

from . import __version__ as CORE_VERSION
from . import executors as executors_mod
from . import farm_trust
from . import plain as plain_mod
from . import views as views_mod
from .bake.input import BakeInput
from .bake.tasks import Context, Task, run_task
from .bake.worker import result_fields
from . import visibility

__all__ = ["FarmError", "core_digest", "core_zip", "environment", "check_environment",
           "guarded", "verified", "face_task", "worker_stats", "worker_info"]


class FarmError(RuntimeError):
    """The farm cannot be used or failed; the message says what to do."""


# --------------------------------------------------------- environment ---


def _sources():
    """``[(path, bytes)]`` of this package's ``*.py`` files and its subpackages'
    (directories with an ``__init__.py``, at any depth), ``path`` relative with
    ``/``, sorted: the same list on every machine."""
    out = []

    def walk(folder, prefix):
        for p in folder.iterdir():
            if p.is_file() and p.name.endswith(".py"):
                out.append((prefix + p.name, p.read_bytes()))
            elif p.is_dir() and p.joinpath("__init__.py").is_file():
                walk(p, prefix + p.name + "/")

    walk(importlib.resources.files(__package__), "")
    return sorted(out)


@functools.lru_cache(maxsize=None)
def core_digest():
    """SHA-1 (hex) of this core package's sources (subpackages included: the
    relative path and content of every file :func:`core_zip` ships), as loaded
    in this process (computed once)."""
    h = hashlib.sha1()
    for name, data in _sources():
        h.update(name.encode() + b"\0" + hashlib.sha1(data).digest())
    return h.hexdigest()


def core_zip():
    """This core's ``*.py``, subpackages included, as package
    :data:`.executors.ALIAS`, zip bytes (deterministic: fixed timestamps, sorted
    names)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in _sources():
            info = zipfile.ZipInfo(f"{executors_mod.ALIAS}/{name}", (1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data)
    return buf.getvalue()


def _version(dist):
    try:
        return importlib.metadata.version(dist)
    except Exception:                      # noqa: BLE001 - not installed
        return None


def environment():
    """What decides a task's numbers here: a dict of str / list.

    ``core`` (content hash), ``core_version``, ``python`` (major.minor),
    ``numpy``, ``distributed``, ``backends`` (usable visibility backends),
    ``embreex`` (version or None), plus ``host`` and ``pid``.
    """
    return dict(_process_environment(), pid=os.getpid())


@functools.lru_cache(maxsize=None)
def _process_environment():
    """:func:`environment` less the pid, found once per process (callers copy it)."""
    return {"core": core_digest(), "core_version": CORE_VERSION,
            "python": "%d.%d" % sys.version_info[:2], "numpy": np.__version__,
            "distributed": _version("distributed"),
            "backends": visibility.available_backends(),
            "embreex": _version("embreex"), "host": platform.node()}


def check_environment(want, have):
    """Differences that make a worker's numbers differ from the client's.

    Parameters
    ----------
    want : dict
        The client's task environment (:meth:`DaskExecutor.env`: ``core``,
        ``python``, ``numpy``, ``distributed``, ``backend``, ``embreex``).
    have : dict
        A worker's :func:`environment`.

    Returns
    -------
    list of str, empty when compatible.
    """
    problems = []
    for k in ("core", "python", "numpy", "distributed"):
        if want.get(k) != have.get(k):
            w, h = want.get(k), have.get(k)
            if k == "core":
                w, h = (w or "?")[:12], (h or "?")[:12]
            problems.append(f"{k} {h} (this session: {w})")
    backend = want.get("backend")
    pkg = visibility.backend_package(backend)
    if backend not in (have.get("backends") or []):
        problems.append(f"no {backend!r} visibility backend"
                        + (f" (install {pkg}=={want.get(pkg)})" if pkg else ""))
    elif pkg and want.get(pkg) != have.get(pkg):
        problems.append(f"{pkg} {have.get(pkg)} (this session: {want.get(pkg)})")
    return problems



def _decode(blob):
    return plain_mod.load_plain(io.BytesIO(blob))


# ---------------------------------------------------------- worker side ---
# Process-local caches of a farm worker: scenes and face contexts keyed by content
# hash (a key names immutable data, so a cached entry is never out of date), a few
# at most, and counters of this process's work (`worker_stats`). They are the
# worker process's own, not state of the add-on: nothing outside the worker reads
# or resets them, and a new process starts empty.
_W_LOCK = threading.Lock()
_SCENES = collections.OrderedDict()     # scene hash -> [plain dict, tracer]
_FACES = collections.OrderedDict()      # (scene, face, irradiance, quality) -> context
_WSTATS = {"tasks": 0, "scene_loads": 0, "tracer_builds": 0}


class _FaceContext(Context):
    """A one-face bake context whose tracer covers the whole scene."""

    def __init__(self, bake_input, irradiance, quality, scene_tracer):
        super().__init__(bake_input, irradiance, quality)
        self._scene_tracer = scene_tracer

    @property
    def tracer(self):
        return self._scene_tracer()


def _scene(blob, scene_hash, backend):
    with _W_LOCK:
        entry = _SCENES.get(scene_hash)
        if entry is not None:
            _SCENES.move_to_end(scene_hash)
            return entry
    plain = _decode(blob)
    if plain_mod.hash_plain(plain) != scene_hash:
        raise FarmError("the scene sent to the farm does not match its hash")
    scene = plain_mod.from_plain(plain)
    entry = {"scene": scene, "tracer": None, "lock": threading.Lock(), "backend": backend}
    with _W_LOCK:
        _WSTATS["scene_loads"] += 1
        entry = _SCENES.setdefault(scene_hash, entry)
        while len(_SCENES) > 2:
            _SCENES.popitem(last=False)
    return entry


def _scene_tracer(entry):
    def get():
        with entry["lock"]:
            if entry["tracer"] is None:
                entry["tracer"] = visibility.build(entry["scene"]["triangles"],
                                                   backend=entry["backend"])
                with _W_LOCK:
                    _WSTATS["tracer_builds"] += 1
            return entry["tracer"]
    return get


def _faces_input(scene, specs):
    """A bake input of the task's faces only (faces 0..k-1, their triangles in
    task order) over the scene's values; the tracer covers the whole scene."""
    tris = [np.asarray(sp["tris"], np.int64) for sp in specs]
    allt = np.concatenate(tris) if tris else np.zeros(0, np.int64)
    tri_face = np.repeat(np.arange(len(specs)), [len(t) for t in tris])

    def sub(name):
        a = scene[name]
        return None if a is None else np.asarray(a)[allt]

    view = {name: np.concatenate([np.asarray(sp["view"][name]) for sp in specs])
            for name in specs[0]["view"]}
    return BakeInput(
        triangles=sub("triangles"), tri_face=tri_face,
        tri_albedo=sub("tri_albedo"), tri_emission=sub("tri_emission"),
        views=views_mod.Views(**view), atlas=None, emitters=scene["emitters"],
        tri_texture=sub("tri_texture"), tri_uv=sub("tri_uv"),
        textures=scene["textures"], tri_normals=sub("tri_normals"),
        supersample=scene["supersample"], edge_samples=scene.get("edge_samples", 1),
        directional=bool(scene.get("directional", False))), allt


def face_task(blob, scene_hash, specs, face_hashes, rows, quality, irradiance, env, nonce="",
              key=""):
    """Worker entry: one task's values (docs/farm.md, How a task travels), its faces numbered
    0..k-1 in task order and its triangles as the sub-input's.

    Returns the :class:`.bake.tasks.TaskResult` fields after ``index`` (texel keys and
    triangles local to the task: the client maps them back), then their
    :func:`.farm_trust.tag` under ``nonce`` and ``key`` (the client's check)."""
    with _W_LOCK:
        _WSTATS["tasks"] += 1
    problems = check_environment(env, environment())
    if problems:
        raise FarmError(f"worker {platform.node()} differs from the client: "
                        + "; ".join(problems))
    entry = _scene(blob, scene_hash, env["backend"])
    ckey = (scene_hash, tuple(face_hashes), json.dumps(irradiance, sort_keys=True),
            float(quality))
    with _W_LOCK:
        ctx = _FACES.get(ckey)
        if ctx is not None:
            _FACES.move_to_end(ckey)
    if ctx is None:
        bi, _ = _faces_input(entry["scene"], specs)
        ctx = _FaceContext(bi, plain_mod.from_plain(irradiance), quality, _scene_tracer(entry))
        with _W_LOCK:
            _FACES[ckey] = ctx
            while len(_FACES) > 16:
                _FACES.popitem(last=False)
    k = len(specs)
    r0 = tuple(int(a) for a, _ in rows)
    r1 = tuple(int(b) for _, b in rows)
    r = run_task(Task(0, tuple(range(k)), r0, r1, 0), ctx)
    fields = tuple(result_fields(r)[1:])
    return fields + (farm_trust.tag(nonce, key, fields),)


def worker_stats():
    """This process's farm counters: ``tasks`` (task executions started),
    ``scene_loads``, ``tracer_builds``, ``pid``."""
    with _W_LOCK:
        return dict(_WSTATS, pid=os.getpid())


def worker_info():
    """:func:`environment` plus :func:`worker_stats` (run on workers)."""
    return dict(environment(), stats=worker_stats())


def verified(digest, fn, *args):
    """:func:`guarded` ``fn(*args)`` once this worker's core is the client's
    (``digest``, :func:`core_digest`); else a FarmError, nothing run."""
    if core_digest() != digest:
        raise RuntimeError(f"FarmError: worker {platform.node()} runs core "
                           f"{core_digest()[:12]}, not this session's {str(digest)[:12]}")
    return guarded(fn, *args)


def guarded(fn, *args):
    """``fn(*args)``; an exception of a class outside the builtins (this package's,
    numpy's) comes back as a RuntimeError ``"<class name>: <message>"``, which any
    scheduler and client can unpickle."""
    executors_mod.release_freed_memory()
    try:
        return fn(*args)
    except Exception as exc:                       # noqa: BLE001 - re-raised as builtin
        if type(exc).__module__ == "builtins":
            raise
        raise RuntimeError(f"{type(exc).__name__}: {exc}") from None
