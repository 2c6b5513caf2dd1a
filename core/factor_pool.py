"""Occluded form factors of the indirect pass, in batches, here or on workers.

The patches of the indirect pass are polygon emitters: their factors go
through ``occlusion.polygon_factors``, the path a rectangular area light's
direct light takes (:func:`factor_groups`).  :class:`FactorPool` sends
batches of them (and the hemicube rows, and the patches' reach) to an
executor's worker processes, which load the scene's triangles from a file
once (:func:`_tracer_for`).  Results never depend on where they ran: factors
sample by receiver, jobs are grouped the same way everywhere.

Nothing here imports Blender.
"""
from __future__ import annotations

import hashlib
import io
import os
import shutil
import tempfile
from dataclasses import dataclass

import numpy as np

from . import executors, occlusion, visibility
from . import views as views_mod
from .emitter_samples import cosine_hemisphere, polygon_samples, sobol_2d
from .formfactor import polygon_form_factors
from .hemicube import receiver_rows
from .patches import newell
from .polygon_arrays import distinct_vertices
from .vectors import frame_directions, tangent_frames

__all__ = ["HitItems", "FactorPool", "factor_groups", "patch_reach", "GROUP", "PATCH_TOL"]


@dataclass
class HitItems:
    """What a ray hit, as a patch of the solve (for the hemicube).

    A hit on the baked side of a baked face belongs to the item (patch) of
    the element of the map vertex nearest the hit point in the face's map; a
    hit on the back of a surface, or on a triangle that was not baked, to
    nothing (-1).  Plain arrays (``vars(items)`` rebuilds it in a worker
    process); it has the fields :func:`.views.project` reads.

    Attributes
    ----------
    tri_face : (T,) int64
    lit : (T,3) float64
        :func:`lit_normals`.
    centre, u_axis, v_axis : (F,3) float64
    origin : (F,2) float64
    texel_size : (F,) float64
        The faces' views (see :func:`.views.project`).
    start, width, height : (F,) int64
        Where face f's map starts in ``element``, its ``res_u`` and ``res_v``.
    element : (sum res_u res_v,) int64
        Element of every map vertex of the baked faces (-1: none).
    item : (Ne,) int64
        The item of each element (its patch).
    tri_back : (T,) int64, optional
        `BakeInput.tri_back`: a hit on the back of a face baked on both sides
        belongs to its back face (``lit`` then holds the front's normal there:
        `cover.lit_normals` with ``both``).
    tri_other : (T,) bool, optional
        Triangles whose hits, where they are no item, are not *lost* but fall on
        surfaces the transport leaves to others (emitters: their light is the
        direct pass's and the gap light's), for :func:`.hemicube.receiver_rows`'s
        shares.
    """

    tri_face: np.ndarray
    lit: np.ndarray
    centre: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    origin: np.ndarray
    texel_size: np.ndarray
    start: np.ndarray
    width: np.ndarray
    height: np.ndarray
    element: np.ndarray
    item: np.ndarray
    tri_back: np.ndarray = None
    tri_other: np.ndarray = None

    def __call__(self, origins, dirs, t, tri):
        """Item (r,) of each ray's first hit (``tri`` >= 0 at distance ``t``)."""
        out = np.full(len(tri), -1, np.int64)
        f = self.tri_face[tri]
        facing = np.einsum("ij,ij->i", self.lit[tri], dirs)
        front = (f >= 0) & (facing < 0)
        if self.tri_back is not None:
            # the back of a face baked on both sides: its back face's map
            back = (f >= 0) & (facing > 0) & (self.tri_back[tri] >= 0)
            f = np.where(back, self.tri_back[tri], f)
            front |= back
        k = np.flatnonzero(front)
        if not len(k):
            return out
        fk = f[k]
        st = views_mod.project(origins[k] + t[k, None] * dirs[k], fk, self)  # view fields
        i = np.clip(np.rint(st[:, 0]), 0, self.width[fk] - 1).astype(np.int64)
        j = np.clip(np.rint(st[:, 1]), 0, self.height[fk] - 1).astype(np.int64)
        e = self.element[self.start[fk] + j * self.width[fk] + i]
        out[k] = np.where(e >= 0, self.item[np.maximum(e, 0)], -1)
        return out


def _hemicube_worker(ref, points, normals, items, n_items, res, shares=False):
    tracer = _tracer_for(ref)
    return receiver_rows(points, normals, tracer, HitItems(**items), n_items, res,
                         offset=visibility.CAST_REL * tracer.scale, shares=shares)


# -- factor batches, here or in worker processes ---------------------------------
# A worker process's own cache: tracers by the triangles' content hash (and backend),
# two at most. The key names immutable data, so an entry never goes out of date;
# nothing outside the process reads or resets it (a new process starts empty).
_TRACERS = {}          # worker side: triangles hash -> tracer (two at most)


def _tracer_for(ref):
    """The tracer of ``ref`` = (source, key, backend): ``source`` a ``.npz`` path or
    its bytes (a farm's shared data), ``key`` its content hash."""
    source, key, backend = ref
    key = (key, backend)
    tracer = _TRACERS.get(key)
    if tracer is None:
        if isinstance(source, (bytes, bytearray, memoryview)):
            source = io.BytesIO(source)
        with np.load(source, allow_pickle=False) as z:
            tracer = visibility.build(z["triangles"], backend=backend or "auto")
        while len(_TRACERS) >= 2:
            _TRACERS.pop(next(iter(_TRACERS)))
        _TRACERS[key] = tracer
    return tracer


#: Polygons that share a receiver set are traced together, this many at a time (a
#: solver step of 16 patches makes two groups, for two workers)
#: (fixed, so the grouping -- and the last bits of the result -- never depend on
#: where the groups run).
GROUP = 8
#: Doubling tolerance of the patches' shadow rays (``occlusion.occluded_factor_matrix``).
PATCH_TOL = 0.01


def factor_groups(tracer, points, normals, groups, min_samples, max_samples):
    """Occluded factors for ``groups`` = list of (receiver indices (n,), polygons
    list of (K,3), contours list of (p,K',3)): one (n, len(polygons)) array per
    group, ``F(points[idx] -> contour)`` (the sum over its pieces) times the
    visible fraction of the polygon through ``tracer`` (None: unoccluded).

    The patches are polygon emitters: this is `occlusion.polygon_factors`, the
    path a rectangular area light's direct light takes too."""
    out = []
    for idx, polys, contours in groups:
        out.append(occlusion.polygon_factors(points[idx], normals[idx], polys, tracer,
                                            surfaces=contours,
                                            counts=(min_samples, max_samples, PATCH_TOL)))
    return out


def patch_reach(tracer, items, polygons, ms, rays):
    """(k,) fraction of the light of patches ``ms`` whose first hit is a
    receiving surface (``items`` >= 0: the lit side of a baked face with an
    element).  ``rays`` cosine-distributed rays per patch from points spread
    over its polygon (``polygons[m]``, front = its Newell normal), a Sobol
    sequence shifted by the patch index (deterministic, whatever the batch)."""
    ms = np.asarray(ms, np.int64)
    out = np.zeros(len(ms))
    step = max(1, (1 << 18) // max(1, rays))
    for a in range(0, len(ms), step):
        part = ms[a:a + step]
        n = newell(np.asarray(polygons, np.float64)[part])
        n /= np.linalg.norm(n, axis=1, keepdims=True)                      # (k,3)
        sh = np.stack([(part * 0x9E3779B1) & 0xFFFFFFFF,
                       (part * 0x85EBCA77 + 0x165667B1) & 0xFFFFFFFF], 1).astype(np.uint32)
        t_, b_ = tangent_frames(n)
        D = frame_directions(cosine_hemisphere(sobol_2d(0, rays, sh[:, ::-1])),   # (k,R,3)
                             t_, b_, n).reshape(-1, 3)
        O = np.concatenate([polygon_samples(distinct_vertices(polygons[m]), 0, rays,
                                            sh[c:c + 1])[0]
                            for c, m in enumerate(part.tolist())])
        O += np.repeat(visibility.CAST_REL * tracer.scale * n, rays, axis=0)
        t, tri, _, _ = tracer.intersect(O, D)
        hit = np.flatnonzero(tri >= 0)
        ok = np.zeros(len(O), bool)
        if hit.size:
            ok[hit] = items(O[hit], D[hit], t[hit], tri[hit]) >= 0
        out[a:a + len(part)] = ok.reshape(len(part), rays).mean(axis=1)
    return out


def _reach_worker(ref, items, polygons, ms, rays):
    return patch_reach(_tracer_for(ref), HitItems(**items), polygons, ms, rays)


def _unoccluded_worker(ref, points, normals, polygons):
    return polygon_form_factors(points, normals, polygons)


def _factor_worker(ref, points, normals, groups, min_samples, max_samples):
    return factor_groups(_tracer_for(ref), points, normals, groups, min_samples, max_samples)


class FactorPool:
    """Runs batches of occluded factors in this process or on an executor's workers.

    Results never depend on where they ran (factors sample by receiver; jobs are
    grouped the same way everywhere).
    """

    def __init__(self, triangles, tracer, executor=None, min_samples=4, max_samples=16):
        self.tracer = tracer
        self.min_samples, self.max_samples = int(min_samples), int(max_samples)
        self.executor = executor
        self._tmp = None
        self.ref = None
        if executor is not None and not executor.local and tracer is not None:
            tri = np.ascontiguousarray(triangles, np.float64)
            key = hashlib.sha1(tri.tobytes()).hexdigest()
            backend = getattr(tracer, "backend", None)
            share = getattr(executor, "share", None)
            if share is not None:                   # a farm: the workers' own copy
                buf = io.BytesIO()
                np.savez(buf, triangles=tri)
                self.ref = (share(f"triangles-{key}", buf.getvalue()), key, backend)
            else:                                   # local worker processes: a file
                self._tmp = tempfile.mkdtemp(prefix="shadow_maps_indirect_")
                path = os.path.join(self._tmp, f"{key}.npz")
                np.savez(path, triangles=tri)
                self.ref = (path, key, backend)

    @staticmethod
    def _group(polygons, contours, jobs):
        """Consecutive jobs with the same receiver array, GROUP polygons at most:
        [(idx, [polygon, ...], [contour, ...], [job position, ...]), ...]."""
        groups = []
        for k, (m, idx) in enumerate(jobs):
            g = groups[-1] if groups else None
            c = contours[m] if contours is not None else distinct_vertices(polygons[m])[None]
            if g is not None and g[0] is idx and len(g[1]) < GROUP:
                g[1].append(distinct_vertices(polygons[m]))
                g[2].append(c)
                g[3].append(k)
            else:
                groups.append((idx, [distinct_vertices(polygons[m])], [c], [k]))
        return groups

    def factors(self, points, normals, polygons, jobs, contours=None):
        """``jobs`` = list of (polygon index, receiver indices); returns the (k,)
        factors of each job, in order.  Jobs that share one receiver array (the
        same object) are traced together.  ``contours[m]`` (p,K,3): the surface
        whose unoccluded factor is used (default: the polygon itself)."""
        groups = self._group(polygons, contours, jobs)
        plain = [(np.asarray(idx), polys, cont) for idx, polys, cont, _ in groups]
        if self.ref is None or len(plain) < 2:
            results = factor_groups(self.tracer, points, normals, plain,
                                    self.min_samples, self.max_samples)
        else:
            results = self._pooled(points, normals, plain)
        out = [None] * len(jobs)
        for (_, _, _, where), F in zip(groups, results):
            for c, k in enumerate(where):
                out[k] = F[:, c]
        return out

    def _pooled(self, points, normals, plain):
        n = max(1, min(len(plain), 2 * self.executor.max_workers))
        weight = np.cumsum([len(idx) * len(p) for idx, p, _ in plain])
        cuts = np.searchsorted(weight, weight[-1] * np.arange(1, n) / n)
        bounds = np.unique(np.concatenate([[0], cuts, [len(plain)]]))
        futures = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            chunk = plain[a:b]
            used = np.unique(np.concatenate([idx for idx, _, _ in chunk]))
            local = [(np.searchsorted(used, idx), polys, cont) for idx, polys, cont in chunk]
            futures.append(self.executor.submit(
                executors.portable(_factor_worker), self.ref, points[used], normals[used],
                local, self.min_samples, self.max_samples))
        out = []
        for fut in futures:
            out.extend(fut.result())
        return out

    def _spread(self, worker, count, job):
        """``worker(ref, *job(a, b))`` over slices [a, b) of ``count`` items (32 at
        least), on the executor's workers; the results concatenated in order."""
        n = max(1, min(count // 32, 2 * self.executor.max_workers))
        cuts = np.linspace(0, count, n + 1).astype(int)
        futures = [self.executor.submit(executors.portable(worker), self.ref, *job(a, b))
                   for a, b in zip(cuts[:-1], cuts[1:])]
        parts = [f.result() for f in futures]
        if isinstance(parts[0], tuple):
            return tuple(np.concatenate(p) for p in zip(*parts))
        return np.concatenate(parts)

    def rows(self, points, normals, items, n_items, res, shares=False):
        """(R, n_items) hemicube factors (:func:`.hemicube.receiver_rows`, with
        ``shares`` also where the rest went), receivers split over the executor's
        workers."""
        if self.ref is None or len(points) < 64:
            return receiver_rows(points, normals, self.tracer, items, n_items, res,
                                 offset=visibility.CAST_REL * self.tracer.scale,
                                 shares=shares)
        plain = vars(items)
        return self._spread(_hemicube_worker, len(points), lambda a, b: (
            points[a:b], normals[a:b], plain, n_items, res, shares))

    def unoccluded(self, points, normals, polygons):
        """(R, P) unoccluded analytic factors (:func:`.formfactor.polygon_form_factors`)
        from receivers ``points`` / ``normals`` (R, 3) to ``polygons`` (P, K, 3),
        receivers split over the executor's workers (the same bits: row by row)."""
        if self.ref is None or len(points) < 64:
            return polygon_form_factors(points, normals, polygons)
        return self._spread(_unoccluded_worker, len(points), lambda a, b: (
            points[a:b], normals[a:b], polygons))

    def reach(self, polygons, ms, items, rays):
        """:func:`patch_reach` for patches ``ms``, split over the executor's workers."""
        if self.ref is None or len(ms) < 64:
            return patch_reach(self.tracer, items, polygons, ms, rays)
        plain = vars(items)
        return self._spread(_reach_worker, len(ms), lambda a, b: (
            plain, polygons, ms[a:b], rays))

    def close(self):
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __del__(self):
        self.close()
