"""The bake's tasks: blocks of map vertices, each computed on its own.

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

Nothing here imports Blender.
"""
from __future__ import annotations

import inspect
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from .. import map_points

from .. import packed_keys
from .input import BakeInput
from ..color import luminance
from .. import direct
from .. import visibility

__all__ = ["Context", "Task", "TaskResult", "make_tasks", "run_task", "abrupt_texels",
           "texel_mean", "default_irradiance", "EDGE_CONTRAST"]


# --------------------------------------------------------------- context ---
def default_irradiance():
    """``direct.direct_irradiance``."""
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
        #: light vectors too (``bake_input.directional``; `directional`)
        self.directional = (bool(getattr(bake_input, "directional", False))
                            and _takes(self.irradiance, "directions"))
        self.faces = map_points.FaceTriangles.of_input(bake_input)
        self._tracer = None
        self._lock = threading.Lock()

    @property
    def tracer(self):
        with self._lock:
            if self._tracer is None:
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
        Texel keys (`packed_keys.texel_keys`: face, i, j), ascending.
    tri : (n,) int64
    bary : (n, 3) float64
        The sample (after the edge inset; `map_points.surface` rebuilds its point).
    inside, interior : (n,) bool
    radiance : (n, 2, 3) float32
        Outgoing radiance on the front (``[:, 0]``, the view normal's side)
        and back (``[:, 1]``) side.
    luma : (n, 2) float64
        Luminance of the irradiance on either side (the side rule's power).
    direction : (n, 2, 4) float32 or None
        Directional bakes (``BakeInput.directional``): per side the summed light
        vectors ``V`` (3) and ``Y_d`` (1), W/m^2 (`directional`), averaged as the
        irradiance is; None otherwise.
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
    direction: np.ndarray = None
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
            at = packed_keys.find_keys(keys, packed_keys.neighbour_keys(keys[seeds], _RING))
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
    alb = map_points.albedo(bi, s)
    return bi.tri_emission[s.tri][:, None, :] + alb[:, None, :] * E * (1.0 / math.pi)


def _irradiance(context, s, ring=None, first_stage=False):
    """Both sides' irradiance (n, 2, 3) of samples ``s`` [and the first stage's]
    [and, when ``context.directional``, the light vectors (n, 2, 4), last]."""
    bi = context.input
    kw = {"ring": ring} if (ring is not None and context.ring) else {}
    if context.directional:
        kw["directions"] = True
    if first_stage and context.ring:
        kw["first_stage"] = True
        ef, eb, f1, b1, *dirs = context.irradiance(s.points, s.normals, bi.emitters,
                                                   context.tracer, quality=context.quality,
                                                   **kw)
        E1 = np.stack([np.asarray(f1, np.float64).reshape(-1, 3),
                       np.asarray(b1, np.float64).reshape(-1, 3)], axis=1)
    else:
        ef, eb, *dirs = context.irradiance(s.points, s.normals, bi.emitters, context.tracer,
                                           quality=context.quality, **kw)
        E1 = None
    E = np.stack([np.asarray(ef, np.float64).reshape(-1, 3),
                  np.asarray(eb, np.float64).reshape(-1, 3)], axis=1)
    out = (E, (E if E1 is None else E1)) if first_stage else (E,)
    if context.directional:
        out += (np.stack([np.asarray(d, np.float64).reshape(-1, 4) for d in dirs], axis=1),)
    return out if len(out) > 1 else E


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

    s_all = map_points.surface(bi, map_points.sample_rows(bi, context.faces, faces, p0, p1))
    s = s_all.take(core_of(s_all))
    t1 = time.perf_counter()
    n = len(s)
    rad = np.zeros((n, 2, 3))
    E = np.zeros((n, 2, 3))
    D = np.zeros((n, 2, 4)) if context.directional else None
    if n:
        offsets = map_points.subsample_offsets(bi.supersample)
        hits = np.zeros(n)
        first = None
        keys = s.keys
        for offset in offsets:
            so = s_all if not offset.any() else map_points.surface(bi, map_points.sample_rows(
                bi, context.faces, faces, p0, p1, offset=offset))
            ko = so.keys
            Eo, E1, *Do = _irradiance(context, so, ring=_grid_ring(ko, core_of(so)),
                                      first_stage=True)
            if first is None:
                first = (ko, so.inside, E1)
            at = packed_keys.find_keys(keys, ko)
            ok = at >= 0
            if not ok.any():
                continue
            rad[at[ok]] += _radiance(bi, so.take(ok), Eo[ok])
            E[at[ok]] += Eo[ok]
            if D is not None:
                D[at[ok]] += Do[0][ok]
            hits[at[ok]] += 1.0
        hits = np.maximum(hits, 1.0)
        rad /= hits[:, None, None]
        E /= hits[:, None, None]
        if D is not None:
            D /= hits[:, None, None]
        if edge:
            jump = np.flatnonzero(abrupt_texels(keys, *first) & s.inside)
            if len(jump):
                got, r_edge, E_edge, *D_edge = texel_mean(bi, context, s.take(jump))
                rad[jump[got]], E[jump[got]] = r_edge, E_edge
                if D is not None:
                    D[jump[got]] = D_edge[0]
    return TaskResult(task.index, s.keys, s.tri, s.bary, s.inside, s.interior,
                      rad.astype(np.float32), luminance(E),
                      None if D is None else D.astype(np.float32),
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
    at = packed_keys.find_keys(near_keys, packed_keys.neighbour_keys(keys, _WIN5))   # (n, 25)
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
    (`map_points.subsample_offsets`; those off the face are left out; each point's
    irradiance computed on its own, at the bake's quality).

    Returns ``got`` (n,) bool (False: no point on the face, keep the point
    value), radiance and irradiance (k, 2, 3) of the others [and, when
    ``context.directional``, their light vectors (k, 2, 4)].
    """
    off = map_points.subsample_offsets(int(bi.edge_samples))
    n = len(s)
    q = (np.stack([s.i, s.j], 1).astype(np.float64)[:, None, :] + off[None]).reshape(-1, 2)
    owner = np.repeat(np.arange(n), len(off))
    tri, bary = map_points.locate(bi, context.faces, s.face[owner], q)
    ok = tri >= 0
    owner, tri, bary = owner[ok], tri[ok], bary[ok]
    sub = map_points.Samples(s.face[owner], s.i[owner], s.j[owner], tri, bary,
                           np.ones(len(tri), bool), np.zeros(len(tri), bool))
    sub = map_points.surface(bi, sub)
    Eo, *Do = (_irradiance(context, sub),) if not context.directional else _irradiance(
        context, sub)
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
    if not context.directional:
        return got, R, Es
    Ds = np.stack([np.bincount(owner, Do[0].reshape(-1, 8)[:, k], minlength=n)
                   for k in range(8)], axis=1)
    return got, R, Es, (Ds[got] / cnt[got, None]).reshape(-1, 2, 4)
