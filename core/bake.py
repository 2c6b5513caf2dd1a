"""The bake: radiosity at every map vertex, as independent tasks.

Data flow (report §4.3): every map vertex ``r_ij`` of every baked face is
turned into a surface point (:mod:`.sampling`), the irradiance there is
evaluated on both sides of the surface (:mod:`.direct`), and the outgoing
radiance ``emission + albedo * E / pi`` of the chosen side is written to the
face's texel ``offset_f + (i, j)`` of its atlas page.  The remaining texels
of a face's rectangle and its margin ring are filled by dilation (``margin``
passes; each empty texel takes the mean of its filled 8-neighbours of the
same face; the ring is exclusive to the face, see :mod:`.atlas`, so two faces
never mix).

Sides
-----
The irradiance function returns E on the normal's side (``front``) and on
the opposite side (``back``) of every sample; ``front`` is the side of the
face's **view normal** (triangle normals are oriented to agree with it).
Cycles lights and shows a single-sided surface from both sides, a map holds
one value per texel, so one side is baked per face.  Rule: the side with the
larger received power over the face, ``sum(Y(E)) * texel_size**2`` over the
map vertices in the interior of the face (inside vertices whose four
neighbours are inside too; ``Y`` = Rec.709 luminance).  Faces without
interior vertices use their inside vertices, faces without those their
footprint vertices; ties go to the front.  Vertices on the face's boundary
are left out of the rule because shadow rays from the back of a solid's
convex corner edge can leak (measured on the Cornell box blocks: the back of
a block face gets light along its corner column only), which would flip a
face that gets no front light to its back.  A room box with outward normals
lit from inside therefore bakes its inside; a floor lit from above its upper
side.  ``BakeResult.two_sided`` lists the faces whose weaker side still
receives more than ``significant`` (10 %) of the stronger side's power, for
the UI to report.  Emission is counted once on either side (Blender's
emissive faces emit on both sides).

Tasks and determinism
---------------------
:func:`make_tasks` cuts the baked faces, in index order, into blocks of about
``texels_per_task`` map vertices: many small faces share a block, a large
face is split by rows; blocks never mix faces of different ``face_group``
(objects), so a block depends only on its own object's faces.  :func:`run_task`
samples all rows of a block at once, evaluates the irradiance of all its
points in one call and returns one row per map vertex.  A texel's value
depends only on the input and the texel: its sample (its face's triangles),
its own shadow rays (keyed by its position), the first-stage verdict of its
neighbours within two texels (the penumbra ring, `direct.HALO`) and their
first-stage irradiance (where the light jumps, :func:`abrupt_texels`); a
block sees two rows around every split face, so no value depends on the
block split, the executor, the worker count or the completion order.  Per-
face power sums (the side rule) are added in texel order after the bake:
identical whatever the split.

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

Workers (:class:`.executors.ProcessExecutor`) get the input once: the parent
writes it, as plain arrays (:meth:`BakeInput.save`, an ``.npz`` without
pickles), to a temporary directory; each task names the file and the
content hash; a worker loads it and builds the tracer once and caches both
under the hash (:data:`_CONTEXTS`).

Nothing here imports Blender.
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import dataclasses
import inspect
import json
import math
import os
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import executors as executors_mod
from . import plain as plain_mod
from . import sampling

__all__ = ["BakeInput", "Task", "TaskResult", "BakeResult", "Texels", "Context", "Bake",
           "bake", "make_tasks", "run_task", "abrupt_texels", "texel_mean",
           "default_irradiance", "luminance", "worker_cache_info", "SIGNIFICANT",
           "EDGE_CONTRAST"]

#: A face's weaker side counts as lit when it gets more than this fraction
#: of the stronger side's power.
SIGNIFICANT = 0.1
#: Map vertices per task: a block of many small faces, or rows of a large one.
TEXELS_PER_TASK = 8192
_LUMA = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb):
    """Rec.709 luminance of (..., 3) linear RGB."""
    return np.asarray(rgb, np.float64) @ _LUMA


# ----------------------------------------------------------------- input ---
@dataclass
class BakeInput:
    """Everything a bake needs, as plain arrays.

    Attributes
    ----------
    triangles : (T, 3, 3) float64
        All scene triangles, world units (visibility uses all of them).
    tri_face : (T,) int64
        Face (index into ``views`` / ``atlas``) of each triangle, -1 for
        triangles that get no map (objects not being baked).
    tri_albedo : (T, 3) float64
        Diffuse albedo, linear RGB.
    tri_emission : (T, 3) float64
        Emitted radiance, linear RGB (both sides).
    views : views.Views
        Views of the faces being baked (F faces).
    atlas : atlas.Atlas
        Their atlas placement.
    emitters : list
        Passed to the irradiance function unchanged (``emitters.Emitter``
        records for the default).  Emissive triangles are not turned into
        emitters here: add ``emitters.mesh_emitters(...)`` for them;
        ``tri_emission`` only adds their own glow to their maps.
    tri_texture : (T,) int64, optional
        Albedo texture index per triangle (-1: none).  A textured
        triangle's albedo is ``tri_albedo * texture(uv)``.
    tri_uv : (T, 3, 2) float64, optional
        The object's own UVs per corner, for the textures.
    textures : list of (h, w, 3) float32
        Albedo textures; row ``y`` grows with V (Blender's ``Image.pixels``
        order), bilinear lookup with repeat wrap, texel centres at
        ``(x + 0.5) / w``.
    tri_normals : (T, 3, 3) float64, optional
        Shading normals per corner (smooth shading); default the geometric
        normal.
    supersample : int
        1: a map vertex holds the radiance at its surface point. k > 1: the
        mean of k × k points: the cell centres of a k × k grid over the
        central half of its texel (offsets ±1/8 texel for k = 2), about the
        footprint a Cycles bake averages;
        smooths aliasing of sharp shadows at k² the cost.
    edge_samples : int
        k > 1: where the light jumps within about a texel
        (:func:`abrupt_texels`: an object standing on the face, a hard shadow
        edge) a map vertex holds the mean of the k × k points that
        ``supersample=k`` would use, which is what a Cycles bake stores there
        (measured on the Cornell box: that grid over the central half matches
        Cycles better than one over the whole texel); elsewhere the point
        value, which equals that mean where the light varies smoothly.
        Used where larger than ``supersample``; 1: point values everywhere.
    face_group : (F,) int64, optional
        Group of each face (its object): tasks never mix groups, so the
        tasks of an object are the same whatever else is baked with it.
    """

    triangles: np.ndarray
    tri_face: np.ndarray
    tri_albedo: np.ndarray
    tri_emission: np.ndarray
    views: object
    atlas: object
    emitters: list = field(default_factory=list)
    tri_texture: np.ndarray = None
    tri_uv: np.ndarray = None
    textures: list = field(default_factory=list)
    tri_normals: np.ndarray = None
    supersample: int = 1
    edge_samples: int = 3
    face_group: np.ndarray = None

    def __post_init__(self):
        self.triangles = np.ascontiguousarray(self.triangles, np.float64).reshape(-1, 3, 3)
        T = len(self.triangles)
        self.tri_face = np.asarray(self.tri_face, np.int64).reshape(T)
        self.tri_albedo = np.broadcast_to(
            np.asarray(self.tri_albedo, np.float64), (T, 3)).copy()
        self.tri_emission = np.broadcast_to(
            np.asarray(self.tri_emission, np.float64), (T, 3)).copy()
        if self.tri_texture is not None:
            self.tri_texture = np.asarray(self.tri_texture, np.int64).reshape(T)
            if self.tri_uv is None:
                raise ValueError("tri_texture needs tri_uv")
            self.tri_uv = np.asarray(self.tri_uv, np.float64).reshape(T, 3, 2)
            if len(self.tri_texture) and self.tri_texture.max() >= len(self.textures):
                raise ValueError("tri_texture refers to a missing texture")
        self.textures = [np.asarray(t, np.float32) for t in (self.textures or [])]
        if self.tri_normals is not None:
            self.tri_normals = np.asarray(self.tri_normals, np.float64).reshape(T, 3, 3)
        F = self.views.n_faces
        if T and self.tri_face.max() >= F:
            raise ValueError(f"tri_face refers to face {self.tri_face.max()} >= {F}")
        self.emitters = list(self.emitters or [])
        self.supersample = max(1, int(self.supersample))
        self.edge_samples = max(1, int(self.edge_samples))
        if self.face_group is not None:
            self.face_group = np.asarray(self.face_group, np.int64).reshape(F)

    @property
    def n_faces(self):
        return self.views.n_faces

    def n_texels(self):
        """Map vertices of the faces that have triangles."""
        res = np.asarray(self.views.resolution)
        has = np.zeros(self.n_faces, bool)
        has[self.tri_face[self.tri_face >= 0]] = True
        return int(np.prod(res[has], axis=1).sum())

    # -- plain form ------------------------------------------------------
    def to_plain(self):
        """Builtins and numpy arrays only (no project classes): see
        :func:`.plain.to_plain`."""
        return plain_mod.to_plain({f.name: getattr(self, f.name)
                                   for f in dataclasses.fields(self)})

    @classmethod
    def from_plain(cls, plain):
        return cls(**plain_mod.from_plain(plain))

    def content_hash(self):
        """SHA-1 (hex) of the plain form."""
        return plain_mod.hash_plain(self.to_plain())

    def save(self, path):
        """Write as ``.npz``: arrays as entries, the structure as JSON
        (loads with ``allow_pickle=False``)."""
        plain_mod.save_plain(path, self.to_plain())

    @classmethod
    def load(cls, path):
        return cls.from_plain(plain_mod.load_plain(path))




# --------------------------------------------------------------- context ---
def default_irradiance():
    """``direct.direct_irradiance``."""
    from . import direct
    return direct.direct_irradiance


def _takes(fn, name):
    try:
        return name in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


class Context:
    """Per-process state of one bake input: the faces' triangles, the tracer.

    Built once per process (serial: in the parent; workers: cached by the
    input's content hash).  ``tracer`` is built on first use.
    """

    def __init__(self, bake_input, irradiance=None, quality=1.0):
        self.input = bake_input
        self.irradiance = irradiance if irradiance is not None else default_irradiance()
        self.quality = float(quality)
        #: the irradiance function takes a penumbra ring (``direct.direct_irradiance``)
        self.ring = _takes(self.irradiance, "ring")
        self.faces = sampling.FaceTriangles(bake_input.tri_face, bake_input.n_faces)
        self._tracer = None
        self._lock = threading.Lock()

    @property
    def tracer(self):
        with self._lock:
            if self._tracer is None:
                from . import visibility
                self._tracer = visibility.build(self.input.triangles)
            return self._tracer


# ----------------------------------------------------------------- tasks ---
@dataclass(frozen=True)
class Task:
    """Map-vertex rows ``row0[k] <= j < row1[k]`` of faces ``faces[k]``."""
    index: int
    faces: tuple
    row0: tuple
    row1: tuple
    n_texels: int          # map vertices in the rows (upper bound of work)


@dataclass
class TaskResult:
    """What :func:`run_task` returns: one row per evaluated map vertex.

    Attributes
    ----------
    index : int
    keys : (n,) int64
        Texel keys (`sampling.texel_keys`: face, i, j), ascending.
    tri : (n,) int64
    bary : (n, 3) float64
        The sample (after the edge inset; `sampling.surface` rebuilds its point).
    inside, interior : (n,) bool
    radiance : (n, 2, 3) float32
        Outgoing radiance on the front (``[:, 0]``, the view normal's side)
        and back (``[:, 1]``) side.
    luma : (n, 2) float64
        Luminance of the irradiance on either side (the side rule's power).
    seconds, sample_seconds : float
        Wall time of the task, and of its sampling part (not part of the
        deterministic output).
    """
    index: int
    keys: np.ndarray
    tri: np.ndarray
    bary: np.ndarray
    inside: np.ndarray
    interior: np.ndarray
    radiance: np.ndarray
    luma: np.ndarray
    seconds: float = 0.0
    sample_seconds: float = 0.0


def make_tasks(bake_input, texels_per_task=4096):
    """Cut the baked faces (those with triangles) into blocks of about
    ``texels_per_task`` map vertices: consecutive small faces of one
    ``face_group`` share a block, a face with more map vertices is split into
    row ranges.  Returns a list of :class:`Task`, ordered by face then row."""
    bi = bake_input
    res = np.asarray(bi.views.resolution, np.int64).reshape(-1, 2)
    has = np.zeros(bi.n_faces, bool)
    tf = bi.tri_face
    has[tf[tf >= 0]] = True
    faces = np.flatnonzero(has)
    n = max(1, int(texels_per_task))
    ru, rv = res[faces, 0], res[faces, 1]
    size = ru * rv
    # segments: whole small faces, row ranges of large ones
    rows = np.where(size > n, np.maximum(1, np.minimum(rv, np.round(n / ru))), rv).astype(np.int64)
    pieces = -(-rv // rows)
    seg_face = np.repeat(faces, pieces)
    k = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    seg_r0 = k * np.repeat(rows, pieces)
    seg_r1 = np.minimum(seg_r0 + np.repeat(rows, pieces), np.repeat(rv, pieces))
    seg_n = (seg_r1 - seg_r0) * np.repeat(ru, pieces)
    big = np.repeat(size > n, pieces)
    group = (np.zeros(len(seg_face), np.int64) if bi.face_group is None
             else bi.face_group[seg_face])
    # a new block at a split face, a new group, or when the running count passes n
    tasks = []
    cur, cur_n = [], 0
    for s in range(len(seg_face)):
        start = (not cur or big[s] or big[cur[-1]] or group[s] != group[cur[-1]]
                 or cur_n + seg_n[s] > n)
        if start and cur:
            tasks.append(cur)
            cur, cur_n = [], 0
        cur.append(s)
        cur_n += int(seg_n[s])
    if cur:
        tasks.append(cur)
    return [Task(t, tuple(seg_face[c].tolist()), tuple(seg_r0[c].tolist()),
                 tuple(seg_r1[c].tolist()), int(seg_n[c].sum()))
            for t, c in enumerate(tasks)]


#: Grid offsets of the receivers a penumbra texel sends to a second look
#: (within `direct.HALO` = 2 texels).
_RING = np.array([(di, dj) for dj in range(-2, 3) for di in range(-2, 3)
                  if 0 < di * di + dj * dj <= 4], np.int64)


def _grid_ring(keys, core):
    """``ring(seeds)`` for ``direct.direct_irradiance``: the ``core`` texels
    within two texels of a seed on the same face (``keys`` sorted)."""
    def ring(seeds):
        out = np.zeros(len(keys), bool)
        if seeds.any():
            at = sampling.find_keys(keys, sampling.neighbour_keys(keys[seeds], _RING))
            out[at[at >= 0]] = True
        return out & core & ~seeds
    return ring


def _rows_with_pad(bi, task, pad):
    faces = np.asarray(task.faces, np.int64)
    r0 = np.asarray(task.row0, np.int64)
    r1 = np.asarray(task.row1, np.int64)
    rv = np.asarray(bi.views.resolution, np.int64)[faces, 1]
    return faces, r0, r1, np.maximum(r0 - pad, 0), np.minimum(r1 + pad, rv)


def _radiance(bi, s, E):
    """(n, 2, 3) outgoing radiance of samples ``s`` with irradiance E (n, 2, 3)."""
    alb = sampling.albedo(bi, s)
    return bi.tri_emission[s.tri][:, None, :] + alb[:, None, :] * E * (1.0 / math.pi)


def _irradiance(context, s, ring=None, first_stage=False):
    """Both sides' irradiance (n, 2, 3) of samples ``s`` [and the first stage's]."""
    bi = context.input
    kw = {"ring": ring} if (ring is not None and context.ring) else {}
    if first_stage and context.ring:
        kw["first_stage"] = True
        ef, eb, f1, b1 = context.irradiance(s.points, s.normals, bi.emitters, context.tracer,
                                            quality=context.quality, **kw)
        E1 = np.stack([np.asarray(f1, np.float64).reshape(-1, 3),
                       np.asarray(b1, np.float64).reshape(-1, 3)], axis=1)
    else:
        ef, eb = context.irradiance(s.points, s.normals, bi.emitters, context.tracer,
                                    quality=context.quality, **kw)
        E1 = None
    E = np.stack([np.asarray(ef, np.float64).reshape(-1, 3),
                  np.asarray(eb, np.float64).reshape(-1, 3)], axis=1)
    if first_stage:
        return E, (E if E1 is None else E1)
    return E


def run_task(task, context):
    """Compute one task: its map vertices' radiance on both sides.

    ``context`` is a :class:`Context` (or a :class:`BakeInput`, then one is
    made with the default irradiance).
    """
    if isinstance(context, BakeInput):
        context = Context(context)
    t0 = time.perf_counter()
    bi = context.input
    edge = bi.edge_samples > bi.supersample
    # rows around split faces: the ring's and the edge test's neighbours
    pad = 2 if (context.ring or edge) else 0
    faces, r0, r1, p0, p1 = _rows_with_pad(bi, task, pad)

    def core_of(samples):           # the task's own rows (faces are ascending)
        seg = np.searchsorted(faces, samples.face)
        return (samples.j >= r0[seg]) & (samples.j < r1[seg])

    s_all = sampling.surface(bi, sampling.sample_rows(bi, context.faces, faces, p0, p1))
    s = s_all.take(core_of(s_all))
    t1 = time.perf_counter()
    n = len(s)
    rad = np.zeros((n, 2, 3))
    E = np.zeros((n, 2, 3))
    if n:
        offsets = sampling.subsample_offsets(bi.supersample)
        hits = np.zeros(n)
        first = None
        keys = s.keys
        for offset in offsets:
            so = s_all if not offset.any() else sampling.surface(bi, sampling.sample_rows(
                bi, context.faces, faces, p0, p1, offset=offset))
            ko = so.keys
            Eo, E1 = _irradiance(context, so, ring=_grid_ring(ko, core_of(so)),
                                 first_stage=True)
            if first is None:
                first = (ko, so.inside, E1)
            at = sampling.find_keys(keys, ko)
            ok = at >= 0
            if not ok.any():
                continue
            rad[at[ok]] += _radiance(bi, so.take(ok), Eo[ok])
            E[at[ok]] += Eo[ok]
            hits[at[ok]] += 1.0
        hits = np.maximum(hits, 1.0)
        rad /= hits[:, None, None]
        E /= hits[:, None, None]
        if edge:
            jump = np.flatnonzero(abrupt_texels(keys, *first) & s.inside)
            if len(jump):
                got, r_edge, E_edge = texel_mean(bi, context, s.take(jump))
                rad[jump[got]], E[jump[got]] = r_edge, E_edge
    return TaskResult(task.index, s.keys, s.tri, s.bary, s.inside, s.interior,
                      rad.astype(np.float32), luminance(E),
                      time.perf_counter() - t0, t1 - t0)


#: A map vertex holds its texel's mean (``edge_samples``) where the
#: luminance range over its 3 x 3 neighbourhood exceeds this fraction of the
#: largest value in its 5 x 5 one: the light jumps within about a texel.  A
#: smooth ramp (a penumbra wider than a few texels) stays below it.
EDGE_CONTRAST = 0.6
_WIN5 = np.array([(di, dj) for dj in range(-2, 3) for di in range(-2, 3)], np.int64)
_IN3 = (np.abs(_WIN5) <= 1).all(axis=1)


def abrupt_texels(keys, near_keys, near_inside, E_near):
    """(n,) bool: texels ``keys`` where the light jumps within about a texel, on
    either side (:data:`EDGE_CONTRAST`), judged from the inside map vertices of a
    sampling around them (``near_keys`` ascending, two rows more on each side)
    and their first-stage irradiance ``E_near`` (m, 2, 3).

    A map vertex's point value is its texel's mean wherever the light varies
    smoothly (linearly) across the texel; not where it jumps: a box standing on
    the face buries part of the texel, a hard shadow edge crosses it.
    """
    keys = np.asarray(keys, np.int64)
    n = len(keys)
    if not n or not np.any(near_inside):
        return np.zeros(n, bool)
    Y = luminance(E_near)                                   # (m, 2)
    at = sampling.find_keys(near_keys, sampling.neighbour_keys(keys, _WIN5))   # (n, 25)
    ok = at >= 0
    ok[ok] = np.asarray(near_inside)[at[ok]]
    v = Y[np.maximum(at, 0)]                                # (n, 25, 2)
    hi = np.where(ok[..., None], v, -np.inf)
    lo = np.where(ok[..., None], v, np.inf)
    top5 = hi.max(axis=1)
    top3 = hi[:, _IN3].max(axis=1)
    low3 = lo[:, _IN3].min(axis=1)
    return ((top5 > 0) & (top3 - low3 > EDGE_CONTRAST * top5)).any(axis=1)


def texel_mean(bi, context, s):
    """Radiance and irradiance of map vertices ``s`` averaged over
    ``edge_samples`` x ``edge_samples`` points of their texels
    (`sampling.subsample_offsets`; those off the face are left out; each point's
    irradiance computed on its own, at the bake's quality).

    Returns ``got`` (n,) bool (False: no point on the face, keep the point
    value), radiance and irradiance (k, 2, 3) of the others.
    """
    off = sampling.subsample_offsets(int(bi.edge_samples))
    n = len(s)
    q = (np.stack([s.i, s.j], 1).astype(np.float64)[:, None, :] + off[None]).reshape(-1, 2)
    owner = np.repeat(np.arange(n), len(off))
    tri, bary = sampling.locate(bi, context.faces, s.face[owner], q)
    ok = tri >= 0
    owner, tri, bary = owner[ok], tri[ok], bary[ok]
    sub = sampling.Samples(s.face[owner], s.i[owner], s.j[owner], tri, bary,
                           np.ones(len(tri), bool), np.zeros(len(tri), bool))
    sub = sampling.surface(bi, sub)
    Eo = _irradiance(context, sub)
    r = _radiance(bi, sub, Eo)
    cnt = np.bincount(owner, minlength=n).astype(np.float64)
    got = cnt > 0
    R = np.zeros((n, 6))
    Es = np.zeros((n, 6))
    for k in range(6):
        R[:, k] = np.bincount(owner, r.reshape(-1, 6)[:, k], minlength=n)
        Es[:, k] = np.bincount(owner, Eo.reshape(-1, 6)[:, k], minlength=n)
    R = (R[got] / cnt[got, None]).reshape(-1, 2, 3)
    Es = (Es[got] / cnt[got, None]).reshape(-1, 2, 3)
    return got, R, Es


# -- worker side: plain arguments in, plain results out ----------------------
_CONTEXTS = collections.OrderedDict()     # content hash -> Context (workers)
_CTX_LOCK = threading.Lock()
_STATS = {"loads": 0}


def worker_cache_info():
    """This process's input cache: ``pid``, ``loads`` (input files read),
    ``cached`` (number of cached inputs)."""
    with _CTX_LOCK:
        return {"pid": os.getpid(), "loads": _STATS["loads"], "cached": len(_CONTEXTS)}


def _worker_context(ref):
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


def _worker_run(task_tuple, ref):
    """Worker entry: ``task_tuple`` = Task fields, ``ref`` = (input path,
    content hash, plain irradiance function, quality).  Returns the
    TaskResult's fields as a tuple."""
    ctx = _worker_context(ref)
    return result_fields(run_task(Task(*task_tuple), ctx))


# ---------------------------------------------------------------- result ---
@dataclass
class Texels:
    """Every baked map vertex of a finished bake (N rows, sorted by key).

    Attributes
    ----------
    keys : (N,) int64
        `sampling.texel_keys` (face, i, j).
    tri : (N,) int64
    bary : (N, 3) float64
        The sample, as baked (edge inset applied).
    inside, interior : (N,) bool
    radiance : (N, 3) float32
        Outgoing radiance of the baked side (emission included).
    """
    keys: np.ndarray
    tri: np.ndarray
    bary: np.ndarray
    inside: np.ndarray
    interior: np.ndarray
    radiance: np.ndarray

    def __len__(self):
        return len(self.keys)

    def samples(self):
        """As `sampling.Samples` (no points)."""
        f, i, j = sampling.key_parts(self.keys)
        return sampling.Samples(f, i, j, self.tri, self.bary, self.inside, self.interior)


@dataclass
class BakeResult:
    """A finished bake.

    Attributes
    ----------
    pages : list of (H, W, 4) float32
        One image per atlas page, row ``y`` grows with V; RGB = radiance of
        the baked side, alpha 1 on baked texels (map vertices and the
        dilated margin), 0 elsewhere.
    side : (F,) int8
        Baked side per face: 0 front (view normal), 1 back, -1 not baked.
    power : (F, 2) float64
        Received power per face and side, over the vertex class the side
        rule used (interior, else inside, else footprint; module doc),
        summed in texel order (the same whatever the task split).
    two_sided : list of int
        Faces whose weaker side gets > ``significant`` of the stronger's.
    texels : int
        Map vertices evaluated.
    seconds : float
        Wall time from the first step to the end of assembly.
    task_seconds, sample_seconds : float
        Sums over tasks of their wall time and of its sampling part.
    n_tasks : int
    baked : Texels
        Every map vertex with its sample and radiance (the indirect pass
        starts from it).
    """
    pages: list
    side: np.ndarray
    power: np.ndarray
    two_sided: list
    texels: int
    seconds: float
    task_seconds: float
    sample_seconds: float
    n_tasks: int
    baked: Texels = None


_AROUND8 = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dx or dy]


def dilate(img, filled, owner, passes):
    """``passes`` rounds of 8-neighbour mean dilation of a page ``img`` (H, W, C)
    where ``filled`` (H, W); a texel takes only neighbours of the same
    ``owner`` (H, W) int (-1: nobody's, never filled).  Returns (img, filled)."""
    H, W = filled.shape
    img = np.array(img, np.float64)
    filled = np.array(filled, bool)
    for _ in range(int(passes)):
        todo = (~filled) & (owner >= 0)
        if not todo.any():
            break
        acc = np.zeros_like(img)
        cnt = np.zeros((H, W))
        for dy, dx in _AROUND8:
            ys = slice(max(dy, 0), H + min(dy, 0))        # target rows
            yn = slice(max(-dy, 0), H + min(-dy, 0))      # their neighbours' rows
            xs = slice(max(dx, 0), W + min(dx, 0))
            xn = slice(max(-dx, 0), W + min(-dx, 0))
            ok = filled[yn, xn] & (owner[yn, xn] == owner[ys, xs])
            acc[ys, xs] += np.where(ok[..., None], img[yn, xn], 0.0)
            cnt[ys, xs] += ok
        new = todo & (cnt > 0)
        img = np.where(new[..., None], acc / np.maximum(cnt, 1)[..., None], img)
        filled = filled | new
    return img, filled


def window_pixels(atlas, views, faces):
    """Every page pixel of the windows (map plus margin ring) of ``faces``:
    (owner position in ``faces``, page, x, y) as (n,) int64 arrays."""
    faces = np.asarray(faces, np.int64)
    m = int(atlas.margin)
    res = np.asarray(views.resolution, np.int64)[faces]
    w, h = res[:, 0] + 2 * m, res[:, 1] + 2 * m
    n = w * h
    owner = np.repeat(np.arange(len(faces)), n)
    local = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    off = np.asarray(atlas.offset, np.int64)[faces]
    x = off[owner, 0] - m + local % w[owner]
    y = off[owner, 1] - m + local // w[owner]
    return owner, np.asarray(atlas.page, np.int64)[faces][owner], x, y


def fill_pages(bi, faces, keys, values, pages=None, add=False):
    """Write per-map-vertex ``values`` (N, 3) at ``keys`` into atlas pages, each
    face's window dilated as the bake fills it.

    ``pages`` given: values are written (``add``: added) into copies of them;
    else new float32 RGBA pages with alpha 1 where filled.  ``faces``: the
    faces whose windows are filled (every face of ``keys``).
    """
    views, atlas = bi.views, bi.atlas
    faces = np.asarray(faces, np.int64)
    new = pages is None
    out = ([np.zeros((int(h), int(w), 4), np.float32) for w, h in np.asarray(atlas.page_sizes)]
           if new else [p.copy() for p in pages])
    f, i, j = sampling.key_parts(keys)
    fpage = np.asarray(atlas.page, np.int64)
    off = np.asarray(atlas.offset, np.int64)
    owner, wpage, wx, wy = window_pixels(atlas, views, faces)
    tpage, tx, ty = fpage[f], off[f, 0] + i, off[f, 1] + j
    for p in np.unique(wpage).tolist():
        H, W = out[p].shape[:2]
        sel = wpage == p
        ys, xs = wy[sel], wx[sel]
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        own = np.full((y1 - y0, x1 - x0), -1, np.int64)
        own[ys - y0, xs - x0] = faces[owner[sel]]
        img = np.zeros((y1 - y0, x1 - x0, 3))
        filled = np.zeros((y1 - y0, x1 - x0), bool)
        t = tpage == p
        img[ty[t] - y0, tx[t] - x0] = values[t]
        filled[ty[t] - y0, tx[t] - x0] = True
        img, filled = dilate(img, filled, own, atlas.margin)
        sub = out[p][y0:y1, x0:x1]
        if add:
            sub[..., :3] += np.where(filled[..., None], img, 0.0).astype(np.float32)
        else:
            sub[..., :3] = np.where(filled[..., None], img, sub[..., :3])
        if new:
            sub[..., 3] = np.where(filled, 1.0, sub[..., 3])
    return out


def _assemble(bi, results, significant, t_start):
    views = bi.views
    F = bi.n_faces
    fields = [np.concatenate([getattr(r, name) for r in results]) if results else None
              for name in ("keys", "tri", "bary", "inside", "interior", "radiance", "luma")]
    if not results or not len(fields[0]):
        keys = np.zeros(0, np.int64)
        fields = [keys, keys, np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0, bool),
                  np.zeros((0, 2, 3), np.float32), np.zeros((0, 2))]
    order = np.argsort(fields[0], kind="stable")
    keys, tri, bary, inside, interior, rad, luma = (a[order] for a in fields)
    face = keys >> 42
    cls = np.where(interior, 0, np.where(inside, 1, 2))
    slot = face * 3 + cls
    area = np.asarray(views.texel_size, np.float64)[face] ** 2
    power = np.stack([np.bincount(slot, luma[:, k] * area, minlength=3 * F)
                      for k in range(2)], axis=1).reshape(F, 3, 2)
    counts = np.bincount(slot, minlength=3 * F).reshape(F, 3)
    baked = counts.sum(axis=1) > 0
    first = np.argmax(counts > 0, axis=1)                  # first class with samples
    pw = power[np.arange(F), first]
    side = np.where(pw[:, 1] > pw[:, 0], 1, 0).astype(np.int8)
    side[~baked] = -1
    hi, lo = pw.max(axis=1), pw.min(axis=1)
    two_sided = np.flatnonzero(baked & (hi > 0) & (lo > significant * hi)).tolist()
    mine = rad[np.arange(len(keys)), np.maximum(side[face], 0)]
    pages = fill_pages(bi, np.flatnonzero(baked), keys, mine)
    texels = Texels(keys, tri, bary, inside, interior, mine.astype(np.float32))
    return BakeResult(pages=pages, side=side, power=pw, two_sided=two_sided,
                      texels=len(keys), seconds=time.perf_counter() - t_start,
                      task_seconds=float(sum(r.seconds for r in results)),
                      sample_seconds=float(sum(r.sample_seconds for r in results)),
                      n_tasks=len(results), baked=texels)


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
        self._result = None
        self._started = False
        self._cancelled = False
        self._tmp = None
        self._pending = set()
        self._release = None

    @property
    def cancelled(self):
        return self._cancelled

    @property
    def finished(self):
        return self._result is not None

    def _submitter(self):
        ex = self._executor
        hook = getattr(ex, "bake_submitter", None)
        if hook is not None:      # the executor submits itself (core.farm.DaskExecutor)
            submit, wrap, self._release = hook(self)
            return submit, wrap
        if ex.local:
            ctx = Context(self.input, self.irradiance, self.quality)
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
        fn = executors_mod.portable(_worker_run)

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
                    done_tex += self.tasks[r.index].n_texels
                yield done_tex, self.total
            if not self._cancelled:
                self._result = _assemble(self.input, self._results,
                                         self.significant, t_start)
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

    def run(self, progress=None):
        """Run to completion; ``progress(done, total)`` after each step."""
        for done, total in self.steps():
            if progress is not None:
                progress(done, total)
        return self.result()


def bake(bake_input, executor=None, progress=None, **kwargs):
    """Run a :class:`Bake` to completion and return its :class:`BakeResult`."""
    return Bake(bake_input, executor, **kwargs).run(progress)


