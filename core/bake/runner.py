"""Running a bake: :class:`Bake` (step by step, cancellable) and :func:`bake`.

The package's front (:mod:`.`, ``core/bake/__init__.py``) says what a bake
computes and how to run it; this module is the running: the tasks
(:mod:`.tasks`) sent to an executor, their results assembled into pages
(:mod:`.assembly`).

Nothing here imports Blender.
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import dataclasses
import json
import os
import shutil
import tempfile
import time

from .. import executors as executors_mod
from .. import plain as plain_mod
from .assembly import assemble
from .tasks import Context, TaskResult, default_irradiance, make_tasks, run_task
from .worker import worker_run

__all__ = ["Bake", "bake", "SIGNIFICANT", "TEXELS_PER_TASK"]

#: A face's weaker side counts as lit when it gets more than this fraction
#: of the stronger side's power.
SIGNIFICANT = 0.1
#: Map vertices per task: a block of many small faces, or rows of a large one.
TEXELS_PER_TASK = 8192


# ------------------------------------------------------------------ Bake ---
class Bake:
    """A bake that runs step by step (for a modal operator) and can stop.

    Parameters
    ----------
    bake_input : BakeInput
    executor : executors.Executor, optional
        Default: a :class:`.executors.ProcessExecutor` owned by this bake
        (shut down when the bake ends or is cancelled).  A passed executor
        is left running (its other work untouched); only this bake's
        pending tasks are cancelled.
    irradiance : callable, optional
        ``f(points, normals, emitters, tracer, quality=...) -> (E_front,
        E_back)``; default ``direct.direct_irradiance``.  With a process
        executor it must be a module-level function importable in a worker
        (functions of this core package always are).
    quality : float
        Passed to the irradiance function.
    texels_per_task : int
    significant : float
        Threshold of ``two_sided`` (default :data:`SIGNIFICANT`).
    window : int, optional
        Tasks in flight (default ``2 * executor.max_workers``).
    """

    def __init__(self, bake_input, executor=None, irradiance=None, quality=1.0,
                 texels_per_task=TEXELS_PER_TASK, significant=SIGNIFICANT, window=None):
        self.input = bake_input
        self.irradiance = irradiance if irradiance is not None else default_irradiance()
        self.quality = float(quality)
        self.tasks = make_tasks(bake_input, texels_per_task)
        self.total = int(sum(t.n_texels for t in self.tasks))
        self.significant = float(significant)
        self._executor = executor
        self._owned = executor is None
        self._window = window
        self._results = []
        self._n_results = 0
        self._result = None
        self._started = False
        self._cancelled = False
        self._tmp = None
        self._pending = set()
        self._release = None
        #: the :class:`Context` the tasks ran with when they ran in this process
        #: (its tracer serves the passes after this one); None otherwise
        self.context = None

    @property
    def cancelled(self):
        return self._cancelled

    @property
    def finished(self):
        return self._result is not None

    @property
    def results_in(self):
        """How many tasks' results have come back."""
        return self._n_results

    @property
    def pending(self):
        """The futures of the tasks submitted and not collected yet (a frozenset)."""
        return frozenset(self._pending)

    @property
    def input_dir(self):
        """The temporary directory the workers read the input from (None: not made
        yet, or removed once the bake ended or was cancelled)."""
        return self._tmp

    @property
    def executor(self):
        """Where the tasks run: the executor passed in, or the pool this bake
        started (None until :meth:`steps` starts one)."""
        return self._executor

    def _submitter(self):
        ex = self._executor
        hook = getattr(ex, "bake_submitter", None)
        if hook is not None:      # the executor submits itself (core.farm.DaskExecutor)
            submit, wrap, self._release = hook(self)
            return submit, wrap
        if ex.local:
            ctx = self.context = Context(self.input, self.irradiance, self.quality)
            return lambda t: ex.submit(run_task, t, ctx), lambda r: r
        self._tmp = tempfile.mkdtemp(prefix="shadow_maps_bake_")
        plain = self.input.to_plain()
        key = plain_mod.hash_plain(plain)
        path = os.path.join(self._tmp, f"{key}.npz")
        plain_mod.save_plain(path, plain)
        irr = plain_mod.to_plain(self.irradiance)
        # workers cache (input, irradiance, quality) under this key
        ctx_key = f"{key}:{json.dumps(irr, sort_keys=True)}:{self.quality!r}"
        ref = (path, ctx_key, irr, self.quality)
        fn = executors_mod.portable(worker_run)

        def submit(t):
            return ex.submit(fn, tuple(getattr(t, f.name) for f in dataclasses.fields(t)), ref)
        return submit, lambda r: TaskResult(*r)

    def steps(self, timeout=None):
        """Generator of ``(texels_done, texels_total)``.

        Yields once before any work, then after each batch of finished
        tasks; with ``timeout`` (seconds) also when nothing finished within
        it, so a modal operator's timer callback never blocks longer than
        that (a serial executor still runs one whole task per step).
        Stopping the iteration early (``break``, ``close()``) cancels the
        bake."""
        if self._started:
            raise RuntimeError("a Bake runs once")
        self._started = True
        t_start = time.perf_counter()
        if self._executor is None:
            self._executor = executors_mod.ProcessExecutor()
        done_tex = 0
        ok = False
        try:
            submit, wrap = self._submitter()
            window = max(1, int(self._window or getattr(self._executor, "window", 0)
                                or 2 * self._executor.max_workers))
            if self._executor.local:
                window = 1
            todo = collections.deque(self.tasks)
            yield 0, self.total
            while (todo or self._pending) and not self._cancelled:
                while todo and len(self._pending) < window:
                    self._pending.add(submit(todo.popleft()))
                done, self._pending = cf.wait(self._pending, timeout=timeout,
                                              return_when=cf.FIRST_COMPLETED)
                for fut in sorted(done, key=id):
                    r = wrap(fut.result())
                    self._results.append(r)
                    self._n_results += 1
                    done_tex += self.tasks[r.index].n_texels
                yield done_tex, self.total
            if not self._cancelled:
                results, self._results = self._results, []
                self._result = assemble(self.input, results, self.significant, t_start)
                del results              # every texel's record twice (82 bytes a texel)
                executors_mod.trim_memory()
                ok = True
        finally:
            if not ok:
                self._cancelled = True
            self._cleanup()

    def _cleanup(self):
        for fut in self._pending:
            fut.cancel()
        release, self._release = self._release, None
        if release is not None:   # the executor's hook: cancel and drop its futures
            release()
        if self._owned and self._executor is not None:
            self._executor.shutdown(wait=True, cancel=True)
        self._pending = set()
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def cancel(self):
        """Cancel (also done by stopping the :meth:`steps` iteration)."""
        if self._result is None:
            self._cancelled = True
            self._cleanup()

    def result(self):
        """The :class:`BakeResult` (RuntimeError before the bake finished)."""
        if self._result is None:
            raise RuntimeError("the bake was cancelled" if self._cancelled
                               else "the bake has not finished")
        return self._result

    def adopt(self, result):
        """Replace the finished bake's result (`two_sided.split`: with back faces)."""
        if self._result is None:
            raise RuntimeError("the bake has not finished")
        self._result = result

    def run(self, progress=None):
        """Run to completion; ``progress(done, total)`` after each step."""
        for done, total in self.steps():
            if progress is not None:
                progress(done, total)
        return self.result()


def bake(bake_input, executor=None, progress=None, **kwargs):
    """Run a :class:`Bake` to completion and return its :class:`BakeResult`."""
    return Bake(bake_input, executor, **kwargs).run(progress)
