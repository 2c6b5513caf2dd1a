"""Farm baking on a Dask distributed scheduler (the report's §4.4 map server).

The scheduler plays the map server, each Blender session is a client, the
workers run only this ``core`` package (uploaded by the client, numpy, no
Blender).  :class:`DaskExecutor` is an :class:`.executors.Executor`; it imports
``distributed`` when it is made, so the extension works without the farm.
A bake task is sent as what its values depend on (:func:`scene_plain`,
:func:`face_spec`, rows, quality, irradiance, environment) and keyed by their
SHA-1 (:func:`task_key`), so sessions share the tasks they have in common and
results are cached on disk (:class:`.task_cache.TaskCache`).  Task graphs name
only builtins, workers send back only builtin exceptions, nothing unpickles
data from outside the farm.  How and why: ``docs/farm.md``.
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import functools
import hashlib
import io
import json
import operator
import os
import pickle
import tempfile
import threading

import numpy as np

from . import executors as executors_mod
from . import farm_trust
from . import plain as plain_mod
from . import map_points
from . import packed_keys
from . import task_cache as task_cache_mod
from . import visibility
from .bake.tasks import TaskResult
from .farm_worker import (FarmError, check_environment, core_digest, core_zip, environment,
                          face_task, verified, worker_info, worker_stats)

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


# ---------------------------------------------------------- task parts ---
def scene_plain(bake_input):
    """The scene part of a bake input (:data:`SCENE_FIELDS`, and ``directional``
    when it is on: the scene of a bake without it keeps its hash), plain form."""
    part = {k: getattr(bake_input, k) for k in SCENE_FIELDS}
    if getattr(bake_input, "directional", False):
        part["directional"] = True
    return plain_mod.to_plain(part)


def _encode(plain):
    buf = io.BytesIO()
    plain_mod.save_plain(buf, plain)
    return buf.getvalue()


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


def task_key(env, scene_hash, face_hashes, rows, quality, irradiance, secret=None):
    """The Dask key (and cache key) of one task: ``shadow_maps-<hash>``, the SHA-1
    of what it depends on, or with ``secret`` (bytes) its HMAC under it
    (:func:`.farm_trust.keyed`: what the executor uses, unguessable to others).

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
    pkg = visibility.backend_package(env["backend"])
    parts = [_KEY_VERSION, env["core"], env["numpy"], env["backend"],
             env.get(pkg) if pkg else None,
             scene_hash, list(face_hashes), [[int(a), int(b)] for a, b in rows],
             repr(float(quality)), irradiance]
    h = hashlib.sha1(json.dumps(parts, sort_keys=True).encode()).hexdigest()
    if secret is not None:
        h = farm_trust.keyed(secret, h)
    return f"{KEY_PREFIX}-{h}"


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


def _one_line(text):
    return " ".join(str(text).split())


def _farm_error(exc, key):
    """The FarmError a client reports for ``exc`` from task ``key``: one line, with
    what to do."""
    name, text = type(exc).__name__, _one_line(exc)
    short = key.rsplit("-", 1)[-1][:12] if key else "?"
    if name == "RuntimeError" and text.startswith("FarmError: "):    # from guarded()
        return FarmError(text[len("FarmError: "):])
    if name == "FarmError":
        return FarmError(text)
    if "deserializ" in text and "task graph" in text:
        return FarmError(f"the farm scheduler could not read task {short} ({text}); it needs "
                         f"only Python 3.11 and dask[distributed]=={DASK_VERSION}: check its "
                         "log and restart it")
    if name == "KilledWorker":
        return FarmError(f"task {short} ended the farm worker running it several times "
                         f"({text}); check the workers' logs (memory?)")
    if name in ("CancelledError", "FutureCancelledError"):
        return FarmError(f"the farm dropped task {short}{' (' + text + ')' if text else ''}: "
                         "the connection to the scheduler was lost; check that it runs")
    return FarmError(f"a farm worker failed on task {short}: {name}: {text}; check that "
                     "worker's log")


def _normal_address(address):
    address = (address or "").strip()
    if not address:
        raise FarmError("no farm scheduler address (e.g. tcp://127.0.0.1:8786)")
    if "://" not in address:
        address = "tcp://" + address
    scheme, rest = address.split("://", 1)
    if scheme not in ("tcp", "tls"):
        raise FarmError(f"farm scheduler address {address!r}: use tcp:// or tls://")
    if rest.startswith("["):
        host, close, tail = rest[1:].partition("]")
        port = tail[1:] if tail.startswith(":") else None
        ok = bool(close) and bool(host) and (tail == "" or port is not None)
    else:
        host, _, port = rest.rpartition(":") if ":" in rest else (rest, "", None)
        ok = bool(host) and ":" not in host
    if ok and port is not None:
        ok = port.isdigit() and 1 <= int(port) <= 65535
    if not ok:
        raise FarmError(f"farm scheduler address {address!r} is not tcp://host:port or "
                        "tls://host:port (a port from 1 to 65535; IPv6 as [::1]:8786).")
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
    secret : bytes, optional
        Key of the task names and result tags (:mod:`.farm_trust`); default
        the cache's, else this user's :func:`.farm_trust.secret`.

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
                 backend=None, secret=None):
        try:
            import distributed         # lazy: optional (the farm only)
        except ImportError:
            raise FarmError(f"farm baking needs dask[distributed]=={DASK_VERSION} "
                            "(bundled with the extension; for scripts: pip install it)") from None
        self.address = _normal_address(address)
        self.timeout = float(timeout)
        if cache is True:
            cache = task_cache_mod.TaskCache()
        elif cache is False or cache is None or cache == "":
            cache = None
        elif not isinstance(cache, task_cache_mod.TaskCache):
            cache = task_cache_mod.TaskCache(cache)
        self.cache = cache
        self.secret = secret or (cache.secret if cache is not None else farm_trust.secret())
        self._token = farm_trust.token()         # this session's function and data names
        self.stats = {"submitted": 0, "cached": 0, "done": 0}
        self._lock = threading.Lock()
        self._futures = set()
        self._held = {}                     # key -> Dask future kept until shutdown
        kwargs = {"security": security} if security is not None else {}
        try:
            self.client = distributed.Client(self.address, timeout=self.timeout,
                                             set_as_default=False, name="shadow_maps", **kwargs)
        except TypeError as exc:           # tls:// without a certificate configured
            raise FarmError(f"the farm scheduler at {self.address} needs TLS: set Dask's "
                            "distributed.comm.tls ca-file, client.cert and client.key "
                            f"(docs/farm.md, Security) ({_one_line(exc)})") from None
        except (OSError, TimeoutError) as exc:
            raise FarmError(f"cannot reach the farm scheduler at {self.address} within "
                            f"{self.timeout:g} s ({_one_line(exc)}): check that it runs and "
                            "that this machine may reach it") from None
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
        from distributed.diagnostics.plugin import UploadFile   # lazy: optional (the farm only)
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
                            f"{_one_line(exc)}; check the workers' logs") from None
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
                    raise FarmError(f"the farm dropped task {key.rsplit('-', 1)[-1][:12]}: "
                                    "the connection to the scheduler was lost; check that "
                                    "it runs")
                value = on_result(df.result())
            except BaseException as exc:   # noqa: BLE001 - delivered via future
                _settle(fut, exc=exc if isinstance(exc, FarmError) else _farm_error(exc, key))
            else:
                _settle(fut, value)
            fut.dask_future = None            # no reference cycle through the callback
        dask_future.add_done_callback(done)
        return fut

    def _hold(self, key, make):
        with self._lock:
            fut = self._held.get(key)
        if fut is None:
            fut = make()
            with self._lock:
                fut = self._held.setdefault(key, fut)
        return fut

    def remote(self, fn):
        """A Dask future whose value, on a worker, is ``fn`` (a function of this core):
        a task ``pickle.loads(<fn by reference>)``, so that graphs calling it name
        only builtins (the scheduler unpickles graphs, and has no such package).
        Wrapped in :func:`.farm_worker.verified` (the worker's core must be this
        one's); one task per function and session, its name carrying a random
        token (no other client can plant a function under it)."""
        fn = executors_mod.portable(fn)
        name = f"{fn.__module__}.{fn.__qualname__}"
        key = f"{KEY_PREFIX}_fn-{self._token}-{name}"
        blob = pickle.dumps(functools.partial(executors_mod.portable(verified), core_digest(),
                                              fn))
        return self._hold(key, lambda: self.client.submit(pickle.loads, blob, key=key,
                                                          pure=False))

    def share(self, name, blob):
        """Bytes every task may take as an argument (the Dask future to pass):
        one task per ``name`` (a content hash), held until :meth:`shutdown`."""
        key = f"{KEY_PREFIX}_data-{self._token}-{name}"
        return self._hold(key, lambda: self.client.submit(bytes, blob, key=key, pure=False))

    def submit(self, fn, *args):
        """Run ``fn(*args)`` on a worker (``fn`` a module-level function of this
        core).  Returns a concurrent.futures.Future."""
        df = self.client.submit(operator.call, self.remote(fn), *args, pure=False)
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
        wrap(result) -> TaskResult, release())``; what is sent: docs/farm.md."""
        bi = bake.input
        plain = scene_plain(bi)
        scene_hash = plain_mod.hash_plain(plain)
        irr = plain_mod.to_plain(bake.irradiance)
        quality = float(bake.quality)
        directional = bool(getattr(bi, "directional", False))
        ft = map_points.FaceTriangles.of_input(bi)
        specs = {}
        held = []
        state = {"scene": None}
        fn = self.remote(face_task)
        cache = self.cache
        names = [f.name for f in dataclasses.fields(TaskResult)][1:]

        def spec_of(f):
            if f not in specs:
                spec = face_spec(bi, f, ft.of(f))
                specs[f] = (spec, spec_hash(spec))
            return specs[f]

        def relabel(t, fields):
            """Task-local faces and triangles back to the bake's."""
            out = dict(zip(names, fields))
            faces = np.asarray(t.faces, np.int64)
            lf, i, j = packed_keys.key_parts(out["keys"])
            out["keys"] = packed_keys.texel_keys(faces[lf], i, j)
            tris = np.concatenate([specs[f][0]["tris"] for f in t.faces])
            out["tri"] = tris[np.asarray(out["tri"], np.int64)]
            return (int(t.index),) + tuple(out[n] for n in names)

        def submit(t):
            pairs = [spec_of(int(f)) for f in t.faces]
            face_hashes = [h for _, h in pairs]
            rows = [(int(a), int(b)) for a, b in zip(t.row0, t.row1)]
            key = task_key(self.env, scene_hash, face_hashes, rows, quality, irr, self.secret)
            # the worker tags its result under this: sessions of this user share tasks
            nonce = farm_trust.keyed(self.secret, "tag-" + key, 64)
            hit = cache.get(key) if cache is not None else None
            if hit is not None and directional:
                hit = hit if "direction" in hit else None
            elif hit is not None:
                hit["direction"] = None
            if hit is not None and all(n in hit for n in names[:-2]):
                fut = cf.Future()
                fut.set_result(relabel(t, [hit[n] for n in names[:-2]]
                                       + [float(hit["seconds"]), 0.0]))
                with self._lock:
                    self.stats["cached"] += 1
                return fut
            if state["scene"] is None:
                state["scene"] = self.client.submit(
                    bytes, _encode(plain), pure=False,
                    key=f"{SCENE_PREFIX}-{farm_trust.keyed(self.secret, scene_hash)}")
                held.append(state["scene"])
            df = self.client.submit(operator.call, fn, state["scene"], scene_hash, [sp for sp, _ in pairs],
                                    face_hashes, rows, quality, irr, self.env, nonce, key,
                                    key=key, pure=False)
            held.append(df)
            with self._lock:
                self.stats["submitted"] += 1

            def on_result(r):
                r, got = tuple(r[:-1]), r[-1]
                if not farm_trust.same(got, farm_trust.tag(nonce, key, r)):
                    raise FarmError(
                        f"task {key.rsplit('-', 1)[-1][:12]} came back with a result this "
                        "session did not ask for (another client of the scheduler submitted "
                        "a task under its name); nothing was used or cached: keep other "
                        "users off the scheduler (docs/farm.md, Security)")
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

        return submit, (lambda r: TaskResult(*r)), release

    # -- status -----------------------------------------------------------
    def trust_warnings(self):
        """At most one warning (list of str) about bad cache entries removed."""
        removed = list(self.cache.removed) if self.cache is not None else []
        if not removed:
            return []
        return [f"{len(removed)} bad farm cache entries (unreadable or not written by this "
                f"user, e.g. {removed[0]}) were removed and computed again"]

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
        with self._lock:
            held, self._held = list(self._held.values()), {}
        for df in held:
            try:
                df.release()
            except Exception:              # noqa: BLE001 - connection already gone
                pass
        self.client = None
        try:
            client.close(timeout=self.timeout)
        except Exception:                  # noqa: BLE001 - already gone
            pass
