"""Executors: where the bake's independent tasks run.

Interface (duck-typed; :class:`Executor` is the base):

* ``submit(fn, *args) -> concurrent.futures.Future``
* ``map_unordered(fn, iterable, window=None)`` -- generator of results in
  completion order, at most ``window`` calls in flight; closing the
  generator cancels what it has not started;
* ``cancel_all()`` -- cancel every pending (not yet running) call;
* ``shutdown(wait=True, cancel=True)``; context manager (``with``);
* ``max_workers`` (int) and ``local`` (True: calls run in this process, so
  arguments need not be picklable).

Executors
---------
:class:`SerialExecutor`
    Runs every call at ``submit`` in the calling thread (the future is done
    when returned).  For tests, debugging and tiny bakes.
:class:`ProcessExecutor`
    A local pool of ``spawn``-ed worker processes (default: ``os.cpu_count()``
    workers).  Workers need only numpy: they never import ``bpy`` or the
    extension's package.  Each worker runs :data:`BOOTSTRAP_SOURCE` as its
    initializer, which loads this ``core`` directory **by path** as the
    private top-level package :data:`ALIAS` (``_shadow_maps_core``).  In the
    parent, :func:`core_alias` loads the same directory under the same name,
    and :meth:`ProcessExecutor.submit` replaces a function of this core
    package (whatever the parent calls it: ``shadow_maps.core``,
    ``bl_ext.user_default.shadow_maps.core``) by the alias's copy
    (:func:`portable`), so the pickled reference
    ``_shadow_maps_core.bake.<fn>`` resolves in the worker.  Arguments must be
    picklable without the parent's package: plain Python, numpy arrays
    (the bake sends exactly that, see :mod:`.bake`).  Workers do not re-run
    the parent's ``__main__`` (see :func:`_neutral_main`).

Nothing here imports Blender.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import importlib
import importlib.util
import multiprocessing
import os
import pathlib
import sys
import threading
import types

__all__ = ["Executor", "SerialExecutor", "ProcessExecutor", "ALIAS",
           "BOOTSTRAP_SOURCE", "core_alias", "portable", "probe",
           "default_workers"]

#: Top-level package name under which workers (and the parent, for pickling)
#: load this ``core`` directory.
ALIAS = "_shadow_maps_core"
CORE_DIR = str(pathlib.Path(__file__).resolve().parent)

#: Worker initializer source (run with ``exec``): single-threaded BLAS, then
#: ``core`` registered by path as package :data:`ALIAS`, freed memory returned at once
#: (:func:`release_freed_memory`).
BOOTSTRAP_SOURCE = f'''
import importlib.util, os, sys
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
if {ALIAS!r} not in sys.modules:
    _spec = importlib.util.spec_from_file_location(
        {ALIAS!r}, os.path.join({CORE_DIR!r}, "__init__.py"),
        submodule_search_locations=[{CORE_DIR!r}])
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules[{ALIAS!r}] = _mod
    _spec.loader.exec_module(_mod)
importlib.import_module({ALIAS!r} + ".executors").release_freed_memory()
'''

_ALIAS_LOCK = threading.Lock()


def core_alias():
    """This ``core`` directory loaded as package :data:`ALIAS` in this process.

    Returns the package module (submodules import on demand:
    ``importlib.import_module(ALIAS + ".bake")``).
    """
    with _ALIAS_LOCK:
        mod = sys.modules.get(ALIAS)
        if mod is None:
            exec(BOOTSTRAP_SOURCE, {"__name__": "_shadow_maps_bootstrap"})
            mod = sys.modules[ALIAS]
        return mod


def portable(fn):
    """The alias's copy of a function of this core package, else ``fn``.

    A module-level function whose ``__module__`` is ``<this core package>.X``
    becomes ``_shadow_maps_core.X.<qualname>``, which a worker can unpickle.
    Any other callable is returned unchanged (it must be importable in a
    worker on its own).
    """
    mod = getattr(fn, "__module__", None) or ""
    pkg = __package__ or ""
    if not pkg or pkg == ALIAS or not mod.startswith(pkg + "."):
        return fn
    core_alias()
    sub = importlib.import_module(ALIAS + mod[len(pkg):])
    obj = sub
    for part in fn.__qualname__.split("."):
        obj = getattr(obj, part)
    return obj


#: glibc ``mallopt`` parameter: the size from which ``malloc`` maps memory of its own.
_M_MMAP_THRESHOLD = -3


def release_freed_memory(threshold=16 << 20):
    """Have freed arrays of ``threshold`` bytes or more go back to the system at
    once (glibc's ``malloc``: a fixed mmap threshold; elsewhere nothing).

    glibc raises its threshold with every large block freed, up to 32 MiB; after
    that a freed array of millions of texels stays in the process's heap, where
    only a block of the same size can reuse it: a bake of 3.9 million texels
    held 5 GB resident for about 3 GB of live arrays.  A low threshold costs
    time instead: every array above it is mapped afresh, its pages faulted in and
    zeroed (at 1 MiB the atrium's 23 cm bake spent 45 s of 120 s in the kernel);
    16 MiB keeps the big arrays' memory going back (docs/bake.md, "Memory").
    Returns True where set."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, int(threshold)))
    except (OSError, AttributeError):
        return False


class _MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks",
        "uordblks", "fordblks", "keepcost")]


def trim_memory(above=0):
    """Give the free pages inside the heap back to the system (glibc's
    ``malloc_trim``; elsewhere nothing): arrays below the mmap threshold
    (:func:`release_freed_memory`) freed in between live ones stay resident
    otherwise.  A few milliseconds; ``above``: only when the heap holds more than
    that many free bytes (glibc 2.33's ``mallinfo2``).  Returns True where it ran."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        if above > 0:
            libc.mallinfo2.restype = _MallInfo2
            if libc.mallinfo2().fordblks <= above:
                return False
        libc.malloc_trim(0)
        return True
    except (OSError, AttributeError):
        return False


def _trimmed(fn, *args):
    """``fn(*args)`` in a pool worker, then its heap's free pages (over 32 MiB) back
    to the system: an idle worker held the memory of its largest task."""
    try:
        return fn(*args)
    finally:
        trim_memory(above=32 << 20)


def default_workers():
    """Default worker count: ``os.cpu_count()`` (at least 1)."""
    return max(1, os.cpu_count() or 1)


def probe():
    """What a worker sees: pid and whether Blender/the extension are loaded.

    Returns a dict: ``pid``, ``package`` (the package this module was loaded
    as), ``shadow_maps`` / ``bpy`` / ``bl_ext`` (any such module in
    ``sys.modules``).
    """
    names = list(sys.modules)

    def has(root):
        return any(n == root or n.startswith(root + ".") for n in names)

    return {"pid": os.getpid(), "package": __package__,
            "shadow_maps": has("shadow_maps"), "bpy": has("bpy"),
            "bl_ext": has("bl_ext"), "mathutils": has("mathutils")}


@contextlib.contextmanager
def _neutral_main():
    """Hide the parent's ``__main__`` while workers are spawned.

    ``spawn`` re-runs the parent's main script (or module) in every worker
    before anything else; inside Blender that may be a ``--python`` script
    that imports ``bpy``, and any script without a ``__main__`` guard would
    start a pool from every worker.  With a bare stand-in registered as
    ``__main__`` during process start, workers import nothing of the
    parent's (functions defined in the parent's ``__main__`` cannot be
    submitted; they could not inside Blender anyway).
    """
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main


class Executor:
    """Base class: the executor interface (see module doc)."""

    max_workers = 1
    local = True

    def submit(self, fn, *args):          # pragma: no cover - interface
        raise NotImplementedError

    def map_unordered(self, fn, iterable, window=None):
        """Results of ``fn(item)`` in completion order.

        At most ``window`` (default ``2 * max_workers``) calls are in flight;
        closing the generator early cancels the pending ones.
        """
        window = max(1, int(window or 2 * self.max_workers))
        it = iter(iterable)
        pending = set()
        try:
            exhausted = False
            while True:
                while not exhausted and len(pending) < window:
                    try:
                        item = next(it)
                    except StopIteration:
                        exhausted = True
                        break
                    pending.add(self.submit(fn, item))
                if not pending:
                    return
                done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
        finally:
            for fut in pending:
                fut.cancel()

    def cancel_all(self):
        """Cancel every call not yet started.  Returns how many."""
        return 0

    def shutdown(self, wait=True, cancel=True):
        """Release the executor's resources."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown(wait=True, cancel=True)
        return False


class SerialExecutor(Executor):
    """Runs each call immediately in the calling thread."""

    max_workers = 1
    local = True

    def submit(self, fn, *args):
        fut = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:      # noqa: BLE001 - delivered via future
            fut.set_exception(exc)
        return fut


class ProcessExecutor(Executor):
    """Local pool of spawn-ed worker processes running ``core`` by path.

    Parameters
    ----------
    workers : int, optional
        Number of worker processes (default ``os.cpu_count()``).  Workers are
        started on demand by the first submits and live until
        :meth:`shutdown`, so a pool kept across bakes keeps its per-worker
        caches (the bake's input and tracer, keyed by content hash).
    """

    local = False

    def __init__(self, workers=None):
        self.max_workers = int(workers) if workers else default_workers()
        if self.max_workers < 1:
            raise ValueError("workers must be >= 1")
        self._pool = None
        self._futures = set()
        self._lock = threading.Lock()

    def _ensure(self):
        if self._pool is None:
            core_alias()
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.max_workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=exec,
                initargs=(BOOTSTRAP_SOURCE, {"__name__": "_shadow_maps_bootstrap"}))
        return self._pool

    def submit(self, fn, *args):
        pool = self._ensure()
        fn = portable(fn)
        with _neutral_main():             # workers may be spawned here
            fut = pool.submit(portable(_trimmed), fn, *args)
        with self._lock:
            self._futures.add(fut)
        fut.add_done_callback(self._forget)
        return fut

    def _forget(self, fut):
        with self._lock:
            self._futures.discard(fut)

    def cancel_all(self):
        with self._lock:
            futs = list(self._futures)
        return sum(1 for f in futs if f.cancel())

    def pids(self):
        """Pids of the live worker processes (empty before the first submit)."""
        pool = self._pool
        procs = getattr(pool, "_processes", None) or {}
        return sorted(p.pid for p in list(procs.values()) if p.is_alive())

    def shutdown(self, wait=True, cancel=True):
        """Stop the pool: pending calls are cancelled (``cancel``), running
        ones finish (``wait``: block until the workers have exited)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=wait, cancel_futures=cancel)

    def kill(self):
        """Terminate the workers at once (running calls are lost)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(5)
