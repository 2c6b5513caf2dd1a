"""The bake: radiosity at every map vertex, as independent tasks.

Data flow (report §4.3): every map vertex ``r_ij`` of every baked face is
turned into a surface point (:mod:`.map_points`), the irradiance there is
evaluated on both sides of the surface (:mod:`.direct`), and the outgoing
radiance ``emission + albedo * E / pi`` of the chosen side is written to the
face's texel ``offset_f + (i, j)`` of its atlas page.  The remaining texels
of a face's rectangle and its margin ring are filled by dilation (``margin``
passes; each empty texel takes the mean of its filled 8-neighbours of the
same face; the ring is exclusive to the face, see :mod:`.atlas`, so two faces
never mix).

The input is :class:`.input.BakeInput`; the tasks and their computation
are :mod:`.tasks`, the worker side :mod:`.worker`, the assembly of
results into pages and the side rule :mod:`.assembly`.  The running of a
bake (:class:`Bake`) is :mod:`.runner`; this package's front re-exports
the public names of all five.

Running it
----------
::

    run = Bake(bake_input, executor)          # executor=None: own process pool
    for done, total in run.steps():          # texels done / total
        ...                                  # stop iterating (or run.cancel()) = cancel
    res = run.result()                        # BakeResult

or ``res = bake(bake_input)``.  Stopping early (``break``, closing the
generator, :meth:`Bake.cancel`) cancels every pending task of this bake; a
pool the bake created itself is shut down (its workers exit once their
running task is done); the temporary input file is removed.  A modal
operator keeps the generator and calls ``next(gen)`` from its timer;
``steps(timeout=0.0)`` never waits for a task to finish (with a process
pool; a serial executor runs one whole task per step).

Nothing here imports Blender.
"""

from .assembly import BakeResult, BakedTexels, assemble, dilate, fill_pages, window_pixels
from .input import BakeInput
from .runner import SIGNIFICANT, TEXELS_PER_TASK, Bake, bake
from .tasks import (EDGE_CONTRAST, Context, Task, TaskResult, abrupt_texels,
                    default_irradiance, luminance, make_tasks, run_task, texel_mean)
from .worker import result_fields, worker_cache_info, worker_run

__all__ = ["BakeInput", "Task", "TaskResult", "BakeResult", "BakedTexels", "Context", "Bake",
           "bake", "make_tasks", "run_task", "abrupt_texels", "texel_mean",
           "default_irradiance", "luminance", "worker_cache_info", "SIGNIFICANT",
           "EDGE_CONTRAST", "TEXELS_PER_TASK", "assemble", "dilate", "fill_pages",
           "window_pixels", "result_fields", "worker_run"]
