"""The bake's worker side: plain arguments in, plain results out.

Workers (:class:`.executors.ProcessExecutor`) get the input once: the parent
writes it, as plain arrays (:meth:`BakeInput.save`, an ``.npz`` without
pickles), to a temporary directory; each task names the file and the
content hash; a worker loads it and builds the tracer once and caches both
under the hash (:data:`_CONTEXTS`).

Nothing here imports Blender.
"""
from __future__ import annotations

import collections
import dataclasses
import os
import threading

from .. import plain as plain_mod
from .input import BakeInput
from .tasks import Context, Task, run_task

__all__ = ["worker_run", "worker_context", "result_fields", "worker_cache_info"]

# A worker process's own cache (two inputs at most) and counter: the key is the
# input file's content hash, so an entry never goes out of date; nothing outside
# this process reads or resets them.
_CONTEXTS = collections.OrderedDict()     # content hash -> Context (workers)
_CTX_LOCK = threading.Lock()
_STATS = {"loads": 0}


def worker_cache_info():
    """This process's input cache: ``pid``, ``loads`` (input files read),
    ``cached`` (number of cached inputs)."""
    with _CTX_LOCK:
        return {"pid": os.getpid(), "loads": _STATS["loads"], "cached": len(_CONTEXTS)}


def worker_context(ref):
    """The :class:`.tasks.Context` of ``ref`` = (input path, content hash,
    plain irradiance function, quality), loaded once and cached (two inputs
    at most)."""
    path, key, irradiance, quality = ref
    with _CTX_LOCK:
        ctx = _CONTEXTS.get(key)
        if ctx is not None:
            _CONTEXTS.move_to_end(key)
            return ctx
    bi = BakeInput.load(path)
    _STATS["loads"] += 1
    irr = plain_mod.from_plain(irradiance)
    ctx = Context(bi, irr, quality)
    with _CTX_LOCK:
        _CONTEXTS[key] = ctx
        while len(_CONTEXTS) > 2:
            _CONTEXTS.popitem(last=False)
    return ctx


def result_fields(r):
    """A :class:`TaskResult` as a tuple of its fields (no copies)."""
    return tuple(getattr(r, f.name) for f in dataclasses.fields(r))


def worker_run(task_tuple, ref):
    """Worker entry: ``task_tuple`` = Task fields, ``ref`` = (input path,
    content hash, plain irradiance function, quality).  Returns the
    TaskResult's fields as a tuple."""
    ctx = worker_context(ref)
    return result_fields(run_task(Task(*task_tuple), ctx))
