"""Farm baking on a Dask distributed scheduler (the report's §4.4 map server).

The scheduler plays the map server, each Blender session is a client, the
workers run only this ``core`` package (numpy, no Blender).  Nothing here
imports Dask at module level: :class:`DaskExecutor` imports ``distributed``
when it is made, so the extension works without the farm.

Tasks and keys
--------------
A bake task (:class:`.bake.Task`: rows of one face, or a block of whole small
faces of one object) is sent as what its values depend on and nothing else:

* the **scene** -- every triangle with albedo, emission, textures, UVs,
  shading normals, the emitters, the supersampling (:func:`scene_plain`):
  one Dask task of key ``shadow_maps_scene-<hash>`` that returns the scene
  as ``.npz`` bytes (no pickles), so the farm holds each scene once however
  many clients bake it, and recomputes it from its spec if a worker dies;
* each of its **faces** -- the global indices of its triangles (into the
  scene) and its view (every :class:`.views.Views` field, one row;
  :func:`face_spec`);
* the rows, quality, irradiance function, and the environment (core
  content hash, numpy version, visibility backend and Embree version).

Not the faces' indices in the bake nor their atlas placement: a worker bakes
the task's faces as faces 0..k-1 of a bake input holding only their triangles
(values and order as in the scene; the tracer is built from the whole scene),
which gives the same numbers bit for bit (see :mod:`.bake`: a texel depends
only on its face's triangles, view and the scene), and the client re-labels
the result with its own task index, faces and triangles.  The task's Dask key
is the SHA-1 of all that (:func:`task_key`), so two sessions baking
overlapping selections submit the same keys for the tasks they share (the
bake's tasks never mix objects: an object's blocks are the same whatever else
is baked) and the scheduler runs each once; results also go to a
:class:`.task_cache.TaskCache` on the client, consulted before submitting.

How the core reaches the workers
--------------------------------
The client zips its own ``core/*.py`` as package :data:`.executors.ALIAS`
and registers it as a Dask ``UploadFile`` worker plugin (named by the core's
content hash, so workers started later, or restarted by their nanny after a
crash, get it too).  A worker only needs Python 3.11 with
``dask[distributed]``, numpy and (for the Embree backend) embreex of the
pinned versions.  :func:`environment` is compared between client and every
worker at connect time and again inside every task; a mismatch raises
:class:`FarmError` naming the difference.

Security: Dask pickles task specs and results between client, scheduler
and workers, so a farm must be trusted; bind it to loopback or a private
network, or use ``tls://`` with certificates (docs/farm.md).  Nothing here
unpickles data from outside the farm: scenes and cached results are
``.npz`` files read with ``allow_pickle=False``.
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import dataclasses
import hashlib
import importlib.resources
import io
import json
import os
import platform
import sys
import tempfile
import threading
import time
import zipfile

import numpy as np

from . import __version__ as CORE_VERSION
from . import bake as bake_mod
from . import executors as executors_mod
from . import plain as plain_mod
from . import sampling
from . import task_cache as task_cache_mod
from . import views as views_mod

__all__ = ["DaskExecutor", "FarmError", "DASK_VERSION", "DEFAULT_TIMEOUT",
           "core_digest", "core_zip", "environment", "check_environment",
           "scene_plain", "face_spec", "spec_hash", "task_key", "worker_stats", "worker_info"]

#: The Dask / distributed version the extension bundles and workers need.
DASK_VERSION = "2025.12.0"
#: Seconds to wait for the scheduler (and for a first worker).
DEFAULT_TIMEOUT = 5.0
KEY_PREFIX = "shadow_maps"
SCENE_PREFIX = "shadow_maps_scene"
_KEY_VERSION = 2
#: BakeInput fields every task of a scene depends on.
SCENE_FIELDS = ("triangles", "tri_albedo", "tri_emission", "tri_texture", "tri_uv",
                "textures", "tri_normals", "emitters", "supersample", "edge_samples")


class FarmError(RuntimeError):
    """The farm cannot be used or failed; the message says what to do."""


# --------------------------------------------------------- environment ---
_DIGEST = []
_ENV = []


def _sources():
    """``[(name, bytes)]`` of this package's ``*.py`` files, sorted by name."""
    root = importlib.resources.files(__package__)
    return sorted((p.name, p.read_bytes()) for p in root.iterdir()
                  if p.name.endswith(".py") and p.is_file())


def core_digest():
    """SHA-1 (hex) of this core package's sources, as loaded in this process."""
    if not _DIGEST:
        h = hashlib.sha1()
        for name, data in _sources():
            h.update(name.encode() + b"\0" + hashlib.sha1(data).digest())
        _DIGEST.append(h.hexdigest())
    return _DIGEST[0]


def core_zip():
    """This core's ``*.py`` as package :data:`.executors.ALIAS`, zip bytes
    (deterministic: fixed timestamps, sorted names)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in _sources():
            info = zipfile.ZipInfo(f"{executors_mod.ALIAS}/{name}", (1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data)
    return buf.getvalue()


def _version(dist):
    try:
        from importlib.metadata import version
        return version(dist)
    except Exception:                      # noqa: BLE001 - not installed
        return None


def environment():
    """What decides a task's numbers here: a dict of str / list.

    ``core`` (content hash), ``core_version``, ``python`` (major.minor),
    ``numpy``, ``distributed``, ``backends`` (usable visibility backends),
    ``embreex`` (version or None), plus ``host`` and ``pid``.
    """
    if not _ENV:
        from . import visibility
        _ENV.append({"core": core_digest(), "core_version": CORE_VERSION,
                     "python": "%d.%d" % sys.version_info[:2], "numpy": np.__version__,
                     "distributed": _version("distributed"),
                     "backends": visibility.available_backends(),
                     "embreex": _version("embreex"), "host": platform.node()})
    return dict(_ENV[0], pid=os.getpid())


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
    if backend not in (have.get("backends") or []):
        problems.append(f"no {backend!r} visibility backend (install embreex=="
                        f"{want.get('embreex')})" if backend == "embree"
                        else f"no {backend!r} visibility backend")
    elif backend == "embree" and want.get("embreex") != have.get("embreex"):
        problems.append(f"embreex {have.get('embreex')} (this session: {want.get('embreex')})")
    return problems


# ---------------------------------------------------------- task parts ---
def scene_plain(bake_input):
    """The scene part of a bake input (:data:`SCENE_FIELDS`), plain form."""
    return plain_mod.to_plain({k: getattr(bake_input, k) for k in SCENE_FIELDS})


def _encode(plain):
    buf = io.BytesIO()
    plain_mod.save_plain(buf, plain)
    return buf.getvalue()


def _decode(blob):
    return plain_mod.load_plain(io.BytesIO(blob))


def face_spec(bake_input, f, tris):
    """What a face's task depends on besides the scene.

    Parameters
    ----------
    bake_input : BakeInput
    f : int
        Face index in ``bake_input``.
    tris : (n,) int64
        Global indices of the face's triangles, ascending.

    Returns
    -------
    dict: ``tris`` (n,) int64 and ``view`` (field name -> (1, ...) array, the
    face's row of every :class:`.views.Views` field).
    """
    v = bake_input.views
    view = {fl.name: np.ascontiguousarray(np.asarray(getattr(v, fl.name))[f:f + 1])
            for fl in dataclasses.fields(v)}
    return {"tris": np.ascontiguousarray(tris, np.int64), "view": view}


def spec_hash(spec):
    """Content hash of a :func:`face_spec`."""
    return plain_mod.hash_plain(plain_mod.to_plain(spec))


def task_key(env, scene_hash, face_hashes, rows, quality, irradiance):
    """The Dask key (and cache key) of one task: ``shadow_maps-<sha1>``.

    Parameters
    ----------
    env : dict
        Task environment (``core``, ``numpy``, ``backend``, ``embreex``).
    scene_hash : str
        Content hash of :func:`scene_plain`.
    face_hashes : list of str
        Content hashes of the task's faces' :func:`face_spec`, in task order.
    rows : list of (int, int)
        Per face, the map-vertex rows ``row0 <= j < row1``.
    quality : float
    irradiance : dict
        Plain form of the irradiance function.
    """
    parts = [_KEY_VERSION, env["core"], env["numpy"], env["backend"],
             env.get("embreex") if env["backend"] == "embree" else None,
             scene_hash, list(face_hashes), [[int(a), int(b)] for a, b in rows],
             repr(float(quality)), irradiance]
    h = hashlib.sha1(json.dumps(parts, sort_keys=True).encode())
    return f"{KEY_PREFIX}-{h.hexdigest()}"


# ---------------------------------------------------------- worker side ---
_W_LOCK = threading.Lock()
_SCENES = collections.OrderedDict()     # scene hash -> [plain dict, tracer]
_FACES = collections.OrderedDict()      # (scene, face, irradiance, quality) -> context
_WSTATS = {"tasks": 0, "scene_loads": 0, "tracer_builds": 0}


class _FaceContext(bake_mod.Context):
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
                from . import visibility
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
    return bake_mod.BakeInput(
        triangles=sub("triangles"), tri_face=tri_face,
        tri_albedo=sub("tri_albedo"), tri_emission=sub("tri_emission"),
        views=views_mod.Views(**view), atlas=None, emitters=scene["emitters"],
        tri_texture=sub("tri_texture"), tri_uv=sub("tri_uv"),
        textures=scene["textures"], tri_normals=sub("tri_normals"),
        supersample=scene["supersample"], edge_samples=scene.get("edge_samples", 1)), allt


def _face_task(blob, scene_hash, specs, face_hashes, rows, quality, irradiance, env):
    """Worker entry: one task's values (see module doc), its faces numbered
    0..k-1 in task order and its triangles as the sub-input's.

    Returns the :class:`.bake.TaskResult` fields after ``index`` (texel keys and
    triangles local to the task: the client maps them back)."""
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
    r = bake_mod.run_task(bake_mod.Task(0, tuple(range(k)), r0, r1, 0), ctx)
    return bake_mod.result_fields(r)[1:]


def worker_stats():
    """This process's farm counters: ``tasks`` (task executions started),
    ``scene_loads``, ``tracer_builds``, ``pid``."""
    with _W_LOCK:
        return dict(_WSTATS, pid=os.getpid())


def worker_info():
    """:func:`environment` plus :func:`worker_stats` (run on workers)."""
    return dict(environment(), stats=worker_stats())


# ---------------------------------------------------------- client side ---
class _FarmFuture(cf.Future):
    """A concurrent future fed by a Dask future."""

    def __init__(self, dask_future):
        super().__init__()
        self.dask_future = dask_future


def _settle(fut, value=None, exc=None):
    try:
        if exc is not None:
            fut.set_exception(exc)
        else:
            fut.set_result(value)
    except cf.InvalidStateError:          # cancelled meanwhile
        pass


def _farm_error(exc, key):
    name = type(exc).__name__
    short = key[len(KEY_PREFIX) + 1:][:12] if key else "?"
    if name == "FarmError":
        return FarmError(str(exc))
    if name == "KilledWorker":
        return FarmError(f"task {short} ended the farm worker running it several times: {exc}")
    if name in ("CancelledError", "FutureCancelledError"):
        return FarmError(f"the farm dropped task {short} (lost connection to the scheduler?)"
                         f"{': ' + str(exc) if str(exc) else ''}")
    return FarmError(f"a farm worker failed on task {short}: {name}: {exc}")


def _normal_address(address):
    address = (address or "").strip()
    if not address:
        raise FarmError("no farm scheduler address (e.g. tcp://127.0.0.1:8786)")
    if "://" not in address:
        address = "tcp://" + address
    scheme = address.split("://", 1)[0]
    if scheme not in ("tcp", "tls"):
        raise FarmError(f"farm scheduler address {address!r}: use tcp:// or tls://")
    return address


class DaskExecutor(executors_mod.Executor):
    """Bake tasks on a Dask distributed scheduler.

    Parameters
    ----------
    address : str
        Scheduler address, ``tcp://host:port`` or ``tls://host:port``
        (``host:port`` means tcp).
    timeout : float
        Seconds to reach the scheduler and to see a first worker; past it a
        :class:`FarmError` (never a fallback to local work).
    cache : bool, str, path-like, TaskCache or None
        Task-result disk cache: True (default) :func:`.task_cache.default_dir`,
        a directory, a :class:`.task_cache.TaskCache`, or None / False.
    security : distributed.Security, optional
        TLS settings; default: Dask's configuration (``distributed.comm.tls``).
    backend : str, optional
        Visibility backend the workers must use; default this machine's
        :func:`.visibility.default_backend` (what a local bake uses, so the
        maps are bit-identical to a local bake).

    Attributes
    ----------
    env : dict
        Task environment sent with every task and hashed into its key.
    stats : dict
        ``submitted`` (to the farm), ``cached`` (served by the disk cache),
        ``done`` (farm results received), since construction.
    """

    local = False
    #: The bake submits all its tasks at once; the scheduler queues them.
    window = 1 << 30

    def __init__(self, address, timeout=DEFAULT_TIMEOUT, cache=True, security=None,
                 backend=None):
        try:
            import distributed
        except ImportError:
            raise FarmError(f"farm baking needs dask[distributed]=={DASK_VERSION} "
                            "(bundled with the extension; for scripts: pip install it)") from None
        from . import visibility
        self.address = _normal_address(address)
        self.timeout = float(timeout)
        if cache is True:
            cache = task_cache_mod.TaskCache()
        elif cache is False or cache is None or cache == "":
            cache = None
        elif not isinstance(cache, task_cache_mod.TaskCache):
            cache = task_cache_mod.TaskCache(cache)
        self.cache = cache
        self.stats = {"submitted": 0, "cached": 0, "done": 0}
        self._lock = threading.Lock()
        self._futures = set()
        kwargs = {"security": security} if security is not None else {}
        try:
            self.client = distributed.Client(self.address, timeout=self.timeout,
                                             set_as_default=False, name="shadow_maps", **kwargs)
        except (OSError, TimeoutError) as exc:
            raise FarmError(f"cannot reach the farm scheduler at {self.address} within "
                            f"{self.timeout:g} s ({exc})") from None
        try:
            here = environment()
            self.env = {k: here[k] for k in ("core", "python", "numpy", "distributed",
                                              "embreex")}
            self.env["backend"] = backend or visibility.default_backend()
            self._prepare_workers()
        except BaseException:
            self.client.close()
            raise

    def _prepare_workers(self):
        from distributed.diagnostics.plugin import UploadFile
        try:
            self.client.wait_for_workers(1, timeout=self.timeout)
        except (TimeoutError, OSError):
            raise FarmError(f"the farm scheduler at {self.address} has no workers: start one "
                            f"with 'dask worker {self.address} --nthreads 1'") from None
        digest = core_digest()
        with tempfile.TemporaryDirectory(prefix="shadow_maps_farm_") as tmp:
            path = os.path.join(tmp, f"shadow_maps_core-{digest[:16]}.zip")
            with open(path, "wb") as f:
                f.write(core_zip())
            plugin = UploadFile(path, load=True)
            plugin.idempotent = True            # registered once per core hash
            self.client.register_plugin(plugin, name=f"shadow_maps-core-{digest[:16]}")
        self.check_workers()

    def check_workers(self):
        """Compare every worker's environment with :attr:`env`.

        Returns ``{worker address: environment}``; raises :class:`FarmError`
        on a mismatch (or when a worker cannot load the core)."""
        try:
            infos = self.client.run(executors_mod.portable(worker_info))
        except Exception as exc:           # noqa: BLE001 - a worker could not import
            raise FarmError(f"farm workers cannot run this core: {type(exc).__name__}: "
                            f"{exc}") from None
        bad = []
        for addr, info in sorted(infos.items()):
            problems = check_environment(self.env, info)
            if problems:
                bad.append(f"{addr}: " + "; ".join(problems))
        if bad:
            raise FarmError("farm workers differ from this session (their maps would "
                            "differ): " + " | ".join(bad))
        self.max_workers = max(1, sum(
            w.get("nthreads", 1) for w in self.client.scheduler_info(n_workers=-1)
            ["workers"].values()))
        return infos

    # -- futures ----------------------------------------------------------
    def _link(self, dask_future, on_result, key=""):
        fut = _FarmFuture(dask_future)
        with self._lock:
            self._futures.add(fut)

        def done(df):
            with self._lock:
                self._futures.discard(fut)
            if fut.cancelled():
                return
            try:
                if df.cancelled():
                    raise FarmError(f"the farm dropped task {key[-40:] or '?'} "
                                    "(lost connection to the scheduler?)")
                value = on_result(df.result())
            except BaseException as exc:   # noqa: BLE001 - delivered via future
                _settle(fut, exc=exc if isinstance(exc, FarmError) else _farm_error(exc, key))
            else:
                _settle(fut, value)
            fut.dask_future = None            # no reference cycle through the callback
        dask_future.add_done_callback(done)
        return fut

    def submit(self, fn, *args):
        """Run ``fn(*args)`` on a worker (``fn`` of this core, or importable
        there).  Returns a concurrent.futures.Future."""
        df = self.client.submit(executors_mod.portable(fn), *args, pure=False)
        return self._link(df, lambda r: r, df.key if isinstance(df.key, str) else "")

    def cancel_all(self):
        with self._lock:
            futs = list(self._futures)
        n = sum(1 for f in futs if f.cancel())
        self._cancel_dask([f.dask_future for f in futs if f.dask_future is not None])
        return n

    def _cancel_dask(self, futures):
        futures = [f for f in futures if not f.done()]
        if futures:
            try:
                self.client.cancel(futures)
            except Exception:              # noqa: BLE001 - connection already gone
                pass

    def bake_submitter(self, bake):
        """The :class:`.bake.Bake` hook: ``(submit(task) -> future,
        wrap(result) -> TaskResult, release())``; see the module doc."""
        bi = bake.input
        plain = scene_plain(bi)
        scene_hash = plain_mod.hash_plain(plain)
        irr = plain_mod.to_plain(bake.irradiance)
        quality = float(bake.quality)
        ft = sampling.FaceTriangles(bi.tri_face, bi.n_faces)
        specs = {}
        held = []
        state = {"scene": None}
        fn = executors_mod.portable(_face_task)
        cache = self.cache
        names = [f.name for f in dataclasses.fields(bake_mod.TaskResult)][1:]

        def spec_of(f):
            if f not in specs:
                spec = face_spec(bi, f, ft.of(f))
                specs[f] = (spec, spec_hash(spec))
            return specs[f]

        def relabel(t, fields):
            """Task-local faces and triangles back to the bake's."""
            out = dict(zip(names, fields))
            faces = np.asarray(t.faces, np.int64)
            lf, i, j = sampling.key_parts(out["keys"])
            out["keys"] = sampling.texel_keys(faces[lf], i, j)
            tris = np.concatenate([specs[f][0]["tris"] for f in t.faces])
            out["tri"] = tris[np.asarray(out["tri"], np.int64)]
            return (int(t.index),) + tuple(out[n] for n in names)

        def submit(t):
            pairs = [spec_of(int(f)) for f in t.faces]
            face_hashes = [h for _, h in pairs]
            rows = [(int(a), int(b)) for a, b in zip(t.row0, t.row1)]
            key = task_key(self.env, scene_hash, face_hashes, rows, quality, irr)
            hit = cache.get(key) if cache is not None else None
            if hit is not None and all(n in hit for n in names[:-2]):
                fut = cf.Future()
                fut.set_result(relabel(t, [hit[n] for n in names[:-2]]
                                       + [float(hit["seconds"]), 0.0]))
                with self._lock:
                    self.stats["cached"] += 1
                return fut
            if state["scene"] is None:
                state["scene"] = self.client.submit(bytes, _encode(plain), pure=False,
                                                    key=f"{SCENE_PREFIX}-{scene_hash}")
                held.append(state["scene"])
            df = self.client.submit(fn, state["scene"], scene_hash, [sp for sp, _ in pairs],
                                    face_hashes, rows, quality, irr, self.env,
                                    key=key, pure=False)
            held.append(df)
            with self._lock:
                self.stats["submitted"] += 1

            def on_result(r):
                if cache is not None:
                    cache.put(key, dict(zip(names, r)))
                with self._lock:
                    self.stats["done"] += 1
                return relabel(t, r)
            return self._link(df, on_result, key)

        def release():
            # cancel what is pending, and tell the scheduler this client no longer
            # wants the rest (results are not kept past the bake: the cache keeps them)
            self._cancel_dask(held)
            for df in held:
                try:
                    df.release()
                except Exception:          # noqa: BLE001 - connection already gone
                    pass
            held.clear()
            state["scene"] = None

        return submit, (lambda r: bake_mod.TaskResult(*r)), release

    # -- status -----------------------------------------------------------
    def progress(self):
        """``{"workers": n, "busy": workers running a task, "submitted",
        "cached", "done"}`` (one scheduler round trip)."""
        try:
            processing = self.client.processing()
        except Exception:                  # noqa: BLE001 - shown as unknown
            processing = {}
        with self._lock:
            out = dict(self.stats)
        out["workers"] = len(processing)
        out["busy"] = sum(1 for keys in processing.values() if keys)
        return out

    def worker_stats(self):
        """``{worker address: worker_stats()}`` (task executions counted on
        the workers since they started)."""
        return self.client.run(executors_mod.portable(worker_stats))

    def shutdown(self, wait=True, cancel=True):
        """Cancel this client's pending tasks (``cancel``) and disconnect."""
        client = getattr(self, "client", None)
        if client is None:
            return
        if cancel:
            self.cancel_all()
        self.client = None
        try:
            client.close(timeout=self.timeout)
        except Exception:                  # noqa: BLE001 - already gone
            pass
