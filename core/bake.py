"""The bake: radiosity at every map vertex, as independent tasks.

Data flow (report §4.3): for every face being baked, every map vertex
``r_ij`` of its view is turned into a surface point, the irradiance there is
evaluated on both sides of the surface, and the outgoing radiance
``emission + albedo * E / pi`` of the chosen side is written to the face's
texel ``offset_f + (i, j)`` of its atlas page.

Sampling (:func:`sample_face`)
------------------------------
Our views are orthographic along the view normal, so the report's ray from
the view point through ``r_ij`` hits the face where the face's own
triangles, projected into the map's texel grid (:func:`.views.project`),
contain ``(i, j)``.  :func:`.uv_raster.texel_hits` (centre sampling, on the
face's whole grid, so the result never depends on how the bake is split into
tasks) gives the containing triangle (ties: the lowest triangle index);
barycentrics in the projection give the exact 3-D point, and the triangle
gives normal, albedo and emission.  No ray is cast, so no other surface can
be hit in front of the face.  A sample on a triangle edge (the face's border) is
moved :data:`EDGE_INSET` texels into its triangle (see :func:`_inset`).

Map vertices outside every triangle of the face but in its bilinear
footprint (``texel_hits(halfwidth=1)``: bilinear filtering at some point of
the face reads them) are evaluated at the **nearest point of the face** in
the projection (closest point over the face's triangles, ties: lowest
index), not at the extrapolated plane point, which can lie inside a
neighbouring wall.  The remaining texels of the face's rectangle and its
margin ring are filled by dilation (``atlas.margin`` passes; each empty
texel takes the mean of its filled 8-neighbours of the same face; the ring
is exclusive to the face, see :mod:`.atlas`, and the dilation runs on the
face's own window, so two faces never mix).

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
face that gets no front light to its back.  A room
box with outward normals lit from inside therefore bakes its inside; a floor
lit from above its upper side.  ``BakeResult.two_sided`` lists the faces
whose weaker side still receives more than ``significant`` (10 %) of the
stronger side's power, for the UI to report.  Emission is counted once on
either side (Blender's emissive faces emit on both sides).

Tasks and determinism
---------------------
:func:`make_tasks` splits every face's map-vertex rows into chunks of about
``texels_per_task`` map vertices (one face per task).  :func:`run_task`
computes one chunk.  A texel's value depends only on the input and the
texel (its face's full-grid sampling, its own surface point); nothing is
shared between tasks and nothing depends on call order, so the result is
bit-identical whatever the executor, worker count, task size or completion
order -- provided the irradiance function computes each point
independently of the other points of its batch (``emitters`` keys its sample
sequences by point; a numpy reduction over a batch would break this).
Per-face power sums (diagnostics and the side rule) are added in task
order: identical for a given task size, equal up to rounding across task
sizes (a face whose two sides tie to the last bit could flip).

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
import hashlib
import importlib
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
from . import uv_raster
from . import views as views_mod

__all__ = ["BakeInput", "Task", "TaskResult", "BakeResult", "Samples",
           "Context", "Bake", "bake", "make_tasks", "run_task", "sample_face",
           "point_light_irradiance", "shadowed_point_irradiance",
           "default_irradiance", "luminance", "worker_cache_info",
           "SIGNIFICANT"]

#: A face's weaker side counts as lit when it gets more than this fraction
#: of the stronger side's power.
SIGNIFICANT = 0.1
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
        :func:`_to_plain`."""
        return _to_plain({f.name: getattr(self, f.name)
                          for f in dataclasses.fields(self)})

    @classmethod
    def from_plain(cls, plain):
        return cls(**_from_plain(plain))

    def content_hash(self):
        """SHA-1 (hex) of the plain form."""
        return _hash_plain(self.to_plain())

    def save(self, path):
        """Write as ``.npz``: arrays as entries, the structure as JSON
        (loads with ``allow_pickle=False``)."""
        _save_plain(path, self.to_plain())

    @classmethod
    def load(cls, path):
        return cls.from_plain(_load_plain(path))


# -- plain codec: dataclasses / functions of this core package travel by name
def _core_sub(modname):
    """``X`` for a module of this core package (any alias), else None."""
    pkg = __package__ or ""
    for root in {pkg, executors_mod.ALIAS}:
        if root and modname.startswith(root + "."):
            return modname[len(root) + 1:]
    return None


def _resolve(kind_mod, name):
    if kind_mod.startswith("core:"):
        mod = importlib.import_module("." + kind_mod[5:], __package__)
    else:
        mod = importlib.import_module(kind_mod)
    obj = mod
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def _modref(modname):
    sub = _core_sub(modname)
    return "core:" + sub if sub is not None else modname


def _to_plain(obj):
    if obj is None or isinstance(obj, (bool, int, float, str, np.ndarray)):
        return obj
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {"__kind__": "dict",
                "items": [[_to_plain(k), _to_plain(v)] for k, v in obj.items()]}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        cls = type(obj)
        return {"__kind__": "dataclass", "module": _modref(cls.__module__),
                "name": cls.__qualname__,
                "fields": {f.name: _to_plain(getattr(obj, f.name))
                           for f in dataclasses.fields(obj)}}
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        cls = type(obj)
        return {"__kind__": "namedtuple", "module": _modref(cls.__module__),
                "name": cls.__qualname__,
                "fields": {k: _to_plain(v) for k, v in zip(obj._fields, obj)}}
    if isinstance(obj, (list, tuple)):
        return {"__kind__": type(obj).__name__, "items": [_to_plain(v) for v in obj]}
    if callable(obj) and hasattr(obj, "__qualname__") and hasattr(obj, "__module__"):
        return {"__kind__": "function", "module": _modref(obj.__module__),
                "name": obj.__qualname__}
    raise TypeError(f"cannot send {type(obj).__name__} to a worker")


def _from_plain(obj):
    if not isinstance(obj, dict):
        return obj
    kind = obj.get("__kind__")
    if kind == "dict":
        return {_from_plain(k): _from_plain(v) for k, v in obj["items"]}
    if kind == "list":
        return [_from_plain(v) for v in obj["items"]]
    if kind == "tuple":
        return tuple(_from_plain(v) for v in obj["items"])
    if kind == "function":
        return _resolve(obj["module"], obj["name"])
    if kind in ("dataclass", "namedtuple"):
        cls = _resolve(obj["module"], obj["name"])
        vals = {k: _from_plain(v) for k, v in obj["fields"].items()}
        if kind == "namedtuple":
            return cls(**vals)
        init = {f.name for f in dataclasses.fields(cls) if f.init}
        inst = cls(**{k: v for k, v in vals.items() if k in init})
        for k, v in vals.items():
            if k not in init:
                object.__setattr__(inst, k, v)
        return inst
    if kind is None and not obj:
        return {}
    raise ValueError(f"bad plain object {kind!r}")


def _split_arrays(obj, arrays):
    if isinstance(obj, np.ndarray):
        arrays.append(obj)
        return {"__array__": len(arrays) - 1}
    if isinstance(obj, dict):
        return {k: _split_arrays(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_split_arrays(v, arrays) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return {"__float__": repr(obj)}
    return obj


def _join_arrays(obj, arrays):
    if isinstance(obj, dict):
        if "__array__" in obj and len(obj) == 1:
            return arrays[obj["__array__"]]
        if "__float__" in obj and len(obj) == 1:
            return float(obj["__float__"])
        return {k: _join_arrays(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_join_arrays(v, arrays) for v in obj]
    return obj


def _hash_plain(plain):
    arrays = []
    meta = json.dumps(_split_arrays(plain, arrays), sort_keys=True)
    h = hashlib.sha1(meta.encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _save_plain(path, plain):
    arrays = []
    meta = json.dumps(_split_arrays(plain, arrays))
    np.savez(path, __meta__=np.array(meta),
             **{f"a{k}": a for k, a in enumerate(arrays)})


def _load_plain(path):
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["__meta__"]))
        n = sum(1 for k in z.files if k.startswith("a"))
        arrays = [z[f"a{k}"] for k in range(n)]
    return _join_arrays(meta, arrays)


# --------------------------------------------------------------- context ---
def default_irradiance():
    """``emitters.direct_irradiance`` (ImportError while it does not exist)."""
    from . import emitters                 # noqa: PLC0415 - optional, later
    return emitters.direct_irradiance


def default_halo():
    """Texels around a receiver whose first rays `emitters.direct_irradiance`
    looks at (``emitters.HALO``)."""
    from . import emitters                 # noqa: PLC0415 - optional, later
    return emitters.HALO


class Context:
    """Per-process state of one bake input: face -> triangles, the tracer.

    Built once per process (serial: in the parent; workers: cached by the
    input's content hash).  ``tracer`` is built on first use.
    """

    def __init__(self, bake_input, irradiance=None, quality=1.0):
        self.input = bake_input
        self.irradiance = irradiance if irradiance is not None else default_irradiance()
        self.quality = float(quality)
        try:                      # irradiance functions that grow penumbrae over neighbours
            self._spacing = "spacing" in inspect.signature(self.irradiance).parameters
        except (TypeError, ValueError):
            self._spacing = False
        #: rows around a task such a function looks at (``emitters.HALO`` texels)
        self.halo_rows = int(math.ceil(default_halo())) if self._spacing else 0
        tf = bake_input.tri_face
        order = np.argsort(tf, kind="stable")
        F = bake_input.n_faces
        valid = order[tf[order] >= 0]
        self._face_tris = valid
        self._face_off = np.searchsorted(tf[valid], np.arange(F + 1))
        self._tracer = None
        self._lock = threading.Lock()
        self._samples = collections.OrderedDict()   # face -> full-grid samples

    def face_triangles(self, f):
        """Global indices of face ``f``'s triangles, ascending."""
        return self._face_tris[self._face_off[f]:self._face_off[f + 1]]

    @property
    def tracer(self):
        with self._lock:
            if self._tracer is None:
                from . import visibility
                self._tracer = visibility.build(self.input.triangles)
            return self._tracer

    def face_samples(self, f, offset=(0.0, 0.0)):
        """Full-grid :class:`Samples` of face ``f`` at a sub-texel offset (LRU cache)."""
        key = (f, float(offset[0]), float(offset[1]))
        keep = 2 * len(subsample_offsets(self.input.supersample)) + 1
        with self._lock:
            s = self._samples.get(key)
            if s is not None:
                self._samples.move_to_end(key)
                return s
        s = _sample_face_full(self.input, f, self.face_triangles(f), offset)
        with self._lock:
            self._samples[key] = s
            while len(self._samples) > keep:
                self._samples.popitem(last=False)
        return s


# -------------------------------------------------------------- sampling ---
@dataclass
class Samples:
    """Surface points of a face's map vertices (one row per texel).

    Attributes
    ----------
    texel : (n,) int64
        Flat map index ``j * res_u + i``, ascending.
    i, j : (n,) int64
    tri : (n,) int64
        Global index of the triangle the point lies on.
    bary : (n, 3) float64
        Barycentrics of the point in that triangle (>= 0, sum 1).
    inside : (n,) bool
        True: ``(i, j)`` lies in the projected face (the point projects to
        it); False: footprint vertex, evaluated at the face's nearest point.
    interior : (n,) bool
        Inside, and so are its four grid neighbours.
    points, normals : (n, 3) float64
        Surface point and unit normal (oriented to the view normal); only
        filled by :func:`sample_face`.
    """

    texel: np.ndarray
    i: np.ndarray
    j: np.ndarray
    tri: np.ndarray
    bary: np.ndarray
    inside: np.ndarray
    interior: np.ndarray
    points: np.ndarray = None
    normals: np.ndarray = None

    def take(self, sel):
        return Samples(*(None if getattr(self, f.name) is None
                         else getattr(self, f.name)[sel]
                         for f in dataclasses.fields(self)))


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _bary2(p, a, b, c):
    """Barycentrics of p in 2-D triangles (nan where degenerate)."""
    d = _cross2(b - a, c - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = _cross2(p - a, c - a) / d
        l2 = _cross2(b - a, p - a) / d
    return np.stack([1.0 - l1 - l2, l1, l2], axis=-1), d


def _closest2(p, a, b, c):
    """Closest point of 2-D triangles to p: barycentrics (K,3), squared dist."""
    bary, d = _bary2(p, a, b, c)
    inside = (d != 0) & np.all(bary >= 0, axis=-1)
    best = np.full(len(p), np.inf)
    out = np.zeros((len(p), 3))
    V = (a, b, c)
    for k0, k1 in ((0, 1), (1, 2), (2, 0)):
        P, Q = V[k0], V[k1]
        e = Q - P
        ee = np.einsum("ij,ij->i", e, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", p - P, e) / ee
        t = np.where(ee > 0, np.clip(t, 0.0, 1.0), 0.0)
        q = P + t[:, None] * e
        d2 = np.einsum("ij,ij->i", p - q, p - q)
        better = d2 < best
        best = np.where(better, d2, best)
        nb = np.zeros((len(p), 3))
        nb[:, k0] = 1.0 - t
        nb[:, k1] = t
        out = np.where(better[:, None], nb, out)
    out = np.where(inside[:, None], bary, out)
    best = np.where(inside, 0.0, best)
    return out, best


def _first_per_texel(lin, key2=None, tri=None):
    """Index of the first entry per distinct ``lin`` after sorting by
    (lin, key2, tri)."""
    keys = [k for k in (tri, key2) if k is not None] + [lin]
    o = np.lexsort(keys)
    ls = lin[o]
    first = np.ones(len(ls), bool)
    first[1:] = ls[1:] != ls[:-1]
    return o[first]


def subsample_offsets(k):
    """(k*k, 2) offsets in texels: a k × k grid over the central half of a texel."""
    if k <= 1:
        return np.zeros((1, 2))
    c = ((np.arange(k) + 0.5) / k - 0.5) * 0.5
    return np.stack(np.meshgrid(c, c, indexing="xy"), axis=-1).reshape(-1, 2)


def _sample_face_full(bi, f, tris, offset=(0.0, 0.0)):
    """Samples of all map vertices of face f (no points/normals yet).

    ``offset`` (texels): sample the plane position ``(i, j) + offset`` for map
    vertex ``(i, j)`` instead of the vertex itself (supersampling).
    """
    ru, rv = (int(x) for x in bi.views.resolution[f])
    empty = np.zeros(0, np.int64)
    if len(tris) == 0:
        return Samples(empty, empty, empty, empty, np.zeros((0, 3)),
                       np.zeros(0, bool), np.zeros(0, bool))
    V = bi.triangles[tris]
    st = views_mod.project(V.reshape(-1, 3), np.full(3 * len(tris), f),
                           bi.views).reshape(-1, 3, 2) - np.asarray(offset, np.float64)
    px = st + 0.5                                   # texel centres at +0.5
    # inside: centre sampling, non-degenerate projections only
    t_in, y_in, x_in = uv_raster.texel_hits(px, ru, rv, halfwidth=0.0)
    p_in = np.stack([x_in, y_in], axis=1).astype(np.float64)
    b_in, d_in = _bary2(p_in, st[t_in, 0], st[t_in, 1], st[t_in, 2])
    ok = d_in != 0
    t_in, p_in, b_in = t_in[ok], p_in[ok], b_in[ok]
    lin_in = (y_in[ok] * ru + x_in[ok]).astype(np.int64)
    k = _first_per_texel(lin_in, tri=t_in)
    lin_in, t_in, b_in = lin_in[k], t_in[k], b_in[k]
    b_in = np.clip(b_in, 0.0, None)
    b_in /= b_in.sum(axis=1, keepdims=True)
    # footprint: halfwidth 1, minus inside; candidates within 1.5 (any
    # triangle nearer than the L-inf-1 one is within sqrt(2) < 1.5)
    _, ys, xs = uv_raster.texel_hits(px, ru, rv, halfwidth=1.0)
    lin_sup = np.unique(ys * ru + xs)
    lin_out = np.setdiff1d(lin_sup, lin_in, assume_unique=True)
    if len(lin_out):
        tc, yc, xc = uv_raster.texel_hits(px, ru, rv, halfwidth=1.5)
        lc = yc * ru + xc
        keep = np.isin(lc, lin_out)
        tc, lc = tc[keep], lc[keep]
        pc = np.stack([lc % ru, lc // ru], axis=1).astype(np.float64)
        bc, d2 = _closest2(pc, st[tc, 0], st[tc, 1], st[tc, 2])
        k = _first_per_texel(lc, key2=d2, tri=tc)
        lin_o, t_o, b_o = lc[k], tc[k], bc[k]
    else:
        lin_o, t_o, b_o = empty, empty, np.zeros((0, 3))
    lin = np.concatenate([lin_in, lin_o])
    tri = np.concatenate([t_in, t_o])
    bary = np.concatenate([b_in, b_o])
    inside = np.concatenate([np.ones(len(lin_in), bool), np.zeros(len(lin_o), bool)])
    o = np.argsort(lin, kind="stable")
    lin = lin[o]
    inside = inside[o]
    g = np.zeros((rv + 2, ru + 2), bool)
    g[1 + lin[inside] // ru, 1 + lin[inside] % ru] = True
    core = (g[1:-1, 1:-1] & g[:-2, 1:-1] & g[2:, 1:-1] & g[1:-1, :-2]
            & g[1:-1, 2:]).reshape(-1)
    return Samples(texel=lin, i=lin % ru, j=lin // ru, tri=tris[tri[o]],
                   bary=bary[o], inside=inside, interior=core[lin])


#: Samples on a triangle's edge are moved this far into it (in texels).
EDGE_INSET = 1e-3


def _inset(bi, s):
    """Barycentrics (n,3) with samples on a triangle edge moved :data:`EDGE_INSET`
    texels towards the triangle's centroid.

    A map vertex on a face's border (and a footprint vertex, evaluated at the
    face's nearest point) lies on a triangle edge; at a wall junction that point
    also lies in the neighbouring wall's plane, where the wall's form factor is 0
    instead of its limit, and the junction would bake dark.
    """
    b = s.bary
    edge = b.min(axis=1) <= 1e-12
    if not edge.any():
        return b
    V = bi.triangles[s.tri[edge]]
    P = np.einsum("nk,nkd->nd", b[edge], V)
    d = np.linalg.norm(V.mean(axis=1) - P, axis=1)
    h = np.asarray(bi.views.texel_size)[bi.tri_face[s.tri[edge]]]
    lam = np.minimum(EDGE_INSET * h / np.maximum(d, 1e-300), 0.5)[:, None]
    out = b.copy()
    out[edge] = (1.0 - lam) * b[edge] + lam / 3.0
    return out


def _tri_geometry(bi, s):
    """Points and oriented unit normals of samples (barycentrics as given)."""
    V = bi.triangles[s.tri]
    P = np.einsum("nk,nkd->nd", s.bary, V)
    g = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    gl = np.linalg.norm(g, axis=1)
    vn = np.asarray(bi.views.normal)[bi.tri_face[s.tri]]
    g = np.where(gl[:, None] > 0, g / np.where(gl > 0, gl, 1.0)[:, None], vn)
    sign = np.where(np.einsum("ij,ij->i", g, vn) < 0, -1.0, 1.0)
    if bi.tri_normals is not None:
        n = np.einsum("nk,nkd->nd", s.bary, bi.tri_normals[s.tri])
        nl = np.linalg.norm(n, axis=1)
        n = np.where(nl[:, None] > 0, n / np.where(nl > 0, nl, 1.0)[:, None], g)
    else:
        n = g
    return P, n * sign[:, None]


def sample_face(bake_input, f, rows=None, context=None, offset=(0.0, 0.0)):
    """Surface points of face ``f``'s map vertices (module doc).

    Parameters
    ----------
    bake_input : BakeInput
    f : int
    rows : (int, int), optional
        Only map-vertex rows ``j0 <= j < j1``.
    context : Context, optional
        Reuses its cached full-grid sampling.

    Returns
    -------
    Samples, with ``points`` and ``normals``.
    """
    if context is not None:
        full = context.face_samples(int(f), offset)
    else:
        tf = bake_input.tri_face
        full = _sample_face_full(bake_input, int(f), np.flatnonzero(tf == f), offset)
    s = full
    if rows is not None:
        j0, j1 = rows
        ru = int(bake_input.views.resolution[f][0])
        a, b = np.searchsorted(full.texel, [j0 * ru, j1 * ru])
        s = full.take(slice(a, b))
    s = dataclasses.replace(s, bary=_inset(bake_input, s))
    P, N = _tri_geometry(bake_input, s)
    s = dataclasses.replace(s, points=P, normals=N)
    return s


def _albedo(bi, s):
    alb = bi.tri_albedo[s.tri]
    if bi.tri_texture is None or not len(s.tri):
        return alb
    tex = bi.tri_texture[s.tri]
    out = alb.copy()
    for k in np.unique(tex[tex >= 0]):
        sel = np.flatnonzero(tex == k)
        uv = np.einsum("nk,nkd->nd", s.bary[sel], bi.tri_uv[s.tri[sel]])
        out[sel] *= _bilinear_repeat(bi.textures[k], uv)
    return out


def _bilinear_repeat(img, uv):
    h, w = img.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    x0 = x0.astype(np.int64) % w
    y0 = y0.astype(np.int64) % h
    x1 = (x0 + 1) % w
    y1 = (y0 + 1) % h
    im = img.astype(np.float64)[..., :3]
    return ((im[y0, x0] * (1 - fx) + im[y0, x1] * fx) * (1 - fy)
            + (im[y1, x0] * (1 - fx) + im[y1, x1] * fx) * fy)


# ----------------------------------------------------------------- tasks ---
@dataclass(frozen=True)
class Task:
    """Map-vertex rows ``row0 <= j < row1`` of one face."""
    index: int
    face: int
    row0: int
    row1: int
    n_texels: int          # map vertices in the rows (upper bound of work)


@dataclass
class TaskResult:
    """What :func:`run_task` returns.

    Attributes
    ----------
    index, face : int
    texels : (n,) int64
        Flat map index ``j * res_u + i`` of each computed map vertex.
    radiance : (n, 2, 3) float64
        Outgoing radiance on the front (``[:, 0]``, the view normal's side)
        and back (``[:, 1]``) side.
    inside : (n,) bool
    power : (3, 2) float64
        ``power[k, side]``: ``sum(Y(E)) * texel**2`` over interior (k=0),
        other inside (k=1) and footprint (k=2) samples.
    counts : (3,) int64
        Number of samples of each class.
    seconds, sample_seconds : float
        Wall time of the task, and of its sampling part (not part of the
        deterministic output).
    """
    index: int
    face: int
    texels: np.ndarray
    radiance: np.ndarray
    inside: np.ndarray
    power: np.ndarray
    counts: np.ndarray
    seconds: float = 0.0
    sample_seconds: float = 0.0


def make_tasks(bake_input, texels_per_task=4096):
    """Split every face's map into row chunks of ~``texels_per_task``.

    Faces without triangles get no task.  Returns a list of :class:`Task`
    ordered by face, then row.
    """
    res = np.asarray(bake_input.views.resolution, np.int64)
    has = np.zeros(bake_input.n_faces, bool)
    tf = bake_input.tri_face
    has[tf[tf >= 0]] = True
    tasks = []
    n = max(1, int(texels_per_task))
    for f in np.flatnonzero(has).tolist():
        ru, rv = int(res[f, 0]), int(res[f, 1])
        rows = max(1, min(rv, int(round(n / ru))))
        for r0 in range(0, rv, rows):
            r1 = min(rv, r0 + rows)
            tasks.append(Task(len(tasks), f, r0, r1, (r1 - r0) * ru))
    return tasks


def run_task(task, context):
    """Compute one task: its map vertices' radiance on both sides.

    ``context`` is a :class:`Context` (or a :class:`BakeInput`, then one is
    made with the default irradiance).
    """
    if isinstance(context, BakeInput):
        context = Context(context)
    t0 = time.perf_counter()
    bi = context.input
    f = int(task.face)
    s = sample_face(bi, f, (task.row0, task.row1), context=context)
    t1 = time.perf_counter()
    n = len(s.texel)
    rad = np.zeros((n, 2, 3))
    power = np.zeros((3, 2))
    cls = np.where(s.interior, 0, np.where(s.inside, 1, 2))
    counts = np.bincount(cls, minlength=3).astype(np.int64)
    if n:
        offsets = subsample_offsets(bi.supersample)
        rad = np.zeros((n, 2, 3))
        E = np.zeros((n, 2, 3))
        hits = np.zeros(n)
        # an irradiance that looks at neighbouring receivers (penumbra halo) sees
        # the rows around the task too, so no value depends on the task split
        # edge texels compare their neighbours' values: two rows around the task
        pad = max(context.halo_rows, 2 if bi.edge_samples > bi.supersample else 0)
        rv = int(bi.views.resolution[f][1])
        rows = (max(0, task.row0 - pad), min(rv, task.row1 + pad))
        extra = {"spacing": float(bi.views.texel_size[f])} if context._spacing else {}
        first = None
        for offset in offsets:
            # texels of this task sampled at the offset (a texel without such a
            # sample, at the edge of the footprint, averages the others)
            so = s if not (offset.any() or pad) else sample_face(
                bi, f, rows, context=context, offset=offset)
            ef, eb = context.irradiance(so.points, so.normals, bi.emitters,
                                        context.tracer, quality=context.quality, **extra)
            Eo = np.stack([np.asarray(ef, np.float64).reshape(-1, 3),
                           np.asarray(eb, np.float64).reshape(-1, 3)], axis=1)
            if first is None:
                first = (so, Eo)
            at = np.searchsorted(s.texel, so.texel)
            ok = (at < n) & (s.texel[np.minimum(at, n - 1)] == so.texel)
            if not ok.all():
                so, at, Eo = so.take(ok), at[ok], Eo[ok]
            if not len(at):
                continue
            alb = _albedo(bi, so)
            emi = bi.tri_emission[so.tri]
            rad[at] += emi[:, None, :] + alb[:, None, :] * Eo * (1.0 / math.pi)
            E[at] += Eo
            hits[at] += 1.0
        hits = np.maximum(hits, 1.0)
        rad /= hits[:, None, None]
        E /= hits[:, None, None]
        if bi.edge_samples > bi.supersample:
            edge = np.flatnonzero(abrupt_texels(s, *first) & s.inside)
            if len(edge):
                got, r_edge, E_edge = texel_mean(bi, context, f, s.take(edge))
                rad[edge[got]], E[edge[got]] = r_edge, E_edge
        area = float(bi.views.texel_size[f]) ** 2
        Y = luminance(E)                                 # (n, 2)
        for k in range(3):
            power[k] = Y[cls == k].sum(axis=0) * area
    return TaskResult(task.index, f, s.texel, rad, s.inside, power, counts,
                      time.perf_counter() - t0, t1 - t0)


#: A map vertex holds its texel's mean (``edge_samples``) where the
#: luminance range over its 3 x 3 neighbourhood exceeds this fraction of the
#: largest value in its 5 x 5 one: the light jumps within about a texel.  A
#: smooth ramp (a penumbra wider than a few texels) stays below it.
EDGE_CONTRAST = 0.6


def _window(G, r, op):
    """``op``-reduce (np.maximum / np.minimum) of a (2, H + 2r, W + 2r) grid
    over (2r+1)^2 windows: (2, H, W)."""
    H, W = G.shape[1] - 2 * r, G.shape[2] - 2 * r
    out = G[:, r:r + H, r:r + W].copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dx or dy:
                op(out, G[:, r + dy:r + dy + H, r + dx:r + dx + W], out=out)
    return out


def abrupt_texels(s, near, E_near):
    """(n,) bool: map vertices of ``s`` where the light jumps within about a
    texel, on either side (:data:`EDGE_CONTRAST`), judged from the inside map
    vertices of ``near`` -- a sampling of the same face's rows around them
    (two rows more on each side) -- and their irradiance ``E_near`` (m, 2, 3).

    A map vertex's point value is its texel's mean wherever the light varies
    smoothly (linearly) across the texel; not where it jumps: a box standing on
    the face buries part of the texel, a hard shadow edge crosses it.
    """
    n = len(s.texel)
    keep = near.inside
    if not n or not keep.any():
        return np.zeros(n, bool)
    Y = luminance(E_near[keep])                            # (m, 2)
    ii, jj = near.i[keep], near.j[keep]
    i0, j0 = min(ii.min(), s.i.min()), min(jj.min(), s.j.min())
    W = max(ii.max(), s.i.max()) - i0 + 1
    H = max(jj.max(), s.j.max()) - j0 + 1
    hi = np.full((2, H + 4, W + 4), -np.inf)
    hi[:, jj - j0 + 2, ii - i0 + 2] = Y.T
    lo = np.where(np.isfinite(hi), hi, np.inf)
    top3 = _window(hi[:, 1:-1, 1:-1], 1, np.maximum)
    low3 = _window(lo[:, 1:-1, 1:-1], 1, np.minimum)
    top5 = _window(hi, 2, np.maximum)
    at = (slice(None), s.j - j0, s.i - i0)
    t5 = top5[at]
    return ((t5 > 0) & (top3[at] - low3[at] > EDGE_CONTRAST * t5)).any(axis=0)


def _locate(bi, context, f, q):
    """Triangle (global index, -1: off the face) and barycentrics (m, 3) of
    texel-grid points ``q`` (m, 2) on face ``f`` (lowest triangle on ties)."""
    tris = context.face_triangles(f) if context is not None else np.flatnonzero(bi.tri_face == f)
    m = len(q)
    tri = np.full(m, -1, np.int64)
    bary = np.zeros((m, 3))
    if not len(tris) or not m:
        return tri, bary
    st = views_mod.project(bi.triangles[tris].reshape(-1, 3), np.full(3 * len(tris), f),
                           bi.views).reshape(-1, 3, 2)
    a, d, e = st[:, 0], st[:, 1] - st[:, 0], st[:, 2] - st[:, 0]
    den = _cross2(d, e)
    good = np.abs(den) > 1e-12 * np.maximum(1.0, np.abs(d).sum(1) * np.abs(e).sum(1))
    safe = np.where(good, den, 1.0)
    step = max(1, (1 << 20) // len(tris))
    for c0 in range(0, m, step):
        x = q[c0:c0 + step, None, :] - a[None]              # (c, T, 2)
        w1 = _cross2(x, e[None]) / safe
        w2 = _cross2(d[None], x) / safe
        w0 = 1.0 - w1 - w2
        tol = -1e-9
        hit = good[None] & (w0 >= tol) & (w1 >= tol) & (w2 >= tol)
        k = np.argmax(hit, axis=1)
        ok = hit[np.arange(len(k)), k]
        r = np.arange(len(k))[ok]
        tri[c0 + r] = tris[k[ok]]
        b = np.stack([w0[r, k[ok]], w1[r, k[ok]], w2[r, k[ok]]], 1)
        b = np.maximum(b, 0.0)
        bary[c0 + r] = b / b.sum(axis=1, keepdims=True)
    return tri, bary


def texel_mean(bi, context, f, s):
    """Radiance and irradiance of map vertices ``s`` of face ``f`` averaged over
    ``edge_samples`` x ``edge_samples`` points of their texels
    (:func:`subsample_offsets`; those off the face are left out; each point's
    irradiance computed on its own, at the bake's quality).

    Returns ``got`` (n,) bool (False: no point on the face, keep the point
    value), radiance and irradiance (k, 2, 3) of the others.
    """
    off = subsample_offsets(int(bi.edge_samples))
    n = len(s.texel)
    q = (np.stack([s.i, s.j], 1).astype(np.float64)[:, None, :] + off[None]).reshape(-1, 2)
    tri, bary = _locate(bi, context, f, q)
    owner = np.repeat(np.arange(n), len(off))
    ok = tri >= 0
    owner, tri, bary = owner[ok], tri[ok], bary[ok]
    sub = Samples(s.texel[owner], s.i[owner], s.j[owner], tri, bary,
                  np.ones(len(tri), bool), np.zeros(len(tri), bool))
    sub = dataclasses.replace(sub, bary=_inset(bi, sub))
    P, N = _tri_geometry(bi, sub)
    ef, eb = context.irradiance(P, N, bi.emitters, context.tracer,
                                quality=context.quality)
    Eo = np.stack([np.asarray(ef, np.float64).reshape(-1, 3),
                   np.asarray(eb, np.float64).reshape(-1, 3)], axis=1)
    r = bi.tri_emission[tri][:, None, :] + _albedo(bi, sub)[:, None, :] * Eo * (1.0 / math.pi)
    cnt = np.bincount(owner, minlength=n).astype(np.float64)
    got = cnt > 0
    R = np.zeros((n, 6)); Es = np.zeros((n, 6))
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
    irr = _from_plain(irradiance)
    ctx = Context(bi, irr, quality)
    with _CTX_LOCK:
        _CONTEXTS[key] = ctx
        while len(_CONTEXTS) > 2:
            _CONTEXTS.popitem(last=False)
    return ctx


def _worker_run(task_tuple, ref):
    """Worker entry: ``task_tuple`` = Task fields, ``ref`` = (input path,
    content hash, plain irradiance function, quality).  Returns the
    TaskResult's fields as a tuple."""
    ctx = _worker_context(ref)
    r = run_task(Task(*task_tuple), ctx)
    return (r.index, r.face, r.texels, r.radiance, r.inside, r.power, r.counts,
            r.seconds, r.sample_seconds)


# ---------------------------------------------------------------- result ---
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
        rule used (interior, else inside, else footprint; module doc).
        Summed per task in task order: exactly reproducible for a given
        task size, equal up to rounding across task sizes.
    two_sided : list of int
        Faces whose weaker side gets > ``significant`` of the stronger's.
    texels : int
        Map vertices evaluated.
    seconds : float
        Wall time from the first step to the end of assembly.
    task_seconds, sample_seconds : float
        Sums over tasks of their wall time and of its sampling part.
    n_tasks : int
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


def _dilate(img, filled, passes):
    """``passes`` rounds of 8-neighbour mean dilation on one window."""
    h, w = filled.shape
    for _ in range(int(passes)):
        if filled.all():
            break
        acc = np.zeros((h + 2, w + 2, img.shape[2]))
        cnt = np.zeros((h + 2, w + 2))
        fv = np.where(filled[..., None], img, 0.0)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx == 0 and dy == 0:
                    continue
                acc[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx] += fv
                cnt[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx] += filled
        acc = acc[1:h + 1, 1:w + 1]
        cnt = cnt[1:h + 1, 1:w + 1]
        new = (~filled) & (cnt > 0)
        img = np.where(new[..., None], acc / np.maximum(cnt, 1)[..., None], img)
        filled = filled | new
    return img, filled


def _assemble(bi, results, significant, t_start):
    views, atlas = bi.views, bi.atlas
    F = bi.n_faces
    results = sorted(results, key=lambda r: r.index)
    power = np.zeros((F, 3, 2))
    counts = np.zeros((F, 3), np.int64)
    baked = np.zeros(F, bool)
    by_face = collections.defaultdict(list)
    for r in results:                         # task order: deterministic sums
        power[r.face] += r.power
        counts[r.face] += r.counts
        baked[r.face] = True
        by_face[r.face].append(r)
    cls = np.argmax(counts > 0, axis=1)       # first class with samples
    pw = power[np.arange(F), cls]
    side = np.where(pw[:, 1] > pw[:, 0], 1, 0).astype(np.int8)
    side[~baked] = -1
    hi = pw.max(axis=1)
    lo = pw.min(axis=1)
    two_sided = np.flatnonzero(baked & (hi > 0) & (lo > significant * hi)).tolist()
    pages = [np.zeros((int(h), int(w), 4), np.float32)
             for w, h in np.asarray(atlas.page_sizes)]
    m = int(atlas.margin)
    texels = 0
    for f, rs in by_face.items():
        ru, rv = (int(x) for x in views.resolution[f])
        win = np.zeros((rv + 2 * m, ru + 2 * m, 3))
        filled = np.zeros((rv + 2 * m, ru + 2 * m), bool)
        for r in rs:
            j, i = np.divmod(r.texels, ru)
            win[j + m, i + m] = r.radiance[:, side[f]]
            filled[j + m, i + m] = True
            texels += len(r.texels)
        win, filled = _dilate(win, filled, m)
        ox, oy = (int(x) for x in atlas.offset[f])
        page = pages[int(atlas.page[f])]
        sub = page[oy - m:oy + rv + m, ox - m:ox + ru + m]
        sub[..., :3] = np.where(filled[..., None], win, sub[..., :3])
        sub[..., 3] = np.where(filled, 1.0, sub[..., 3])
    return BakeResult(pages=pages, side=side, power=pw, two_sided=two_sided,
                      texels=texels, seconds=time.perf_counter() - t_start,
                      task_seconds=float(sum(r.seconds for r in results)),
                      sample_seconds=float(sum(r.sample_seconds for r in results)),
                      n_tasks=len(results))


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
        E_back)``; default ``emitters.direct_irradiance``.  With a process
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
                 texels_per_task=4096, significant=SIGNIFICANT, window=None):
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
        key = _hash_plain(plain)
        path = os.path.join(self._tmp, f"{key}.npz")
        _save_plain(path, plain)
        irr = _to_plain(self.irradiance)
        # workers cache (input, irradiance, quality) under this key
        ctx_key = f"{key}:{json.dumps(irr, sort_keys=True)}:{self.quality!r}"
        ref = (path, ctx_key, irr, self.quality)
        fn = executors_mod.portable(_worker_run)

        def submit(t):
            return ex.submit(fn, dataclasses.astuple(t), ref)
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


# ------------------------------------------------------------- stand-in ---
def point_light_irradiance(points, normals, emitters, tracer=None, quality=1.0):
    """Stand-in irradiance: unoccluded point lights, both sides.

    ``emitters``: dicts ``{"position": (3,), "intensity": (3,) W/sr}``;
    ``E = I * max(+-cos, 0) / d**2`` on the front (+) and back (-) side.
    For benches and tests while ``emitters.direct_irradiance`` is missing.
    """
    P = np.asarray(points, np.float64)
    N = np.asarray(normals, np.float64)
    Ef = np.zeros((len(P), 3))
    Eb = np.zeros((len(P), 3))
    for e in emitters:
        d = np.asarray(e["position"], np.float64) - P
        r2 = np.einsum("ij,ij->i", d, d)
        c = np.einsum("ij,ij->i", d, N) / np.sqrt(r2)
        I = np.asarray(e["intensity"], np.float64)
        Ef += I * (np.maximum(c, 0.0) / r2)[:, None]
        Eb += I * (np.maximum(-c, 0.0) / r2)[:, None]
    return Ef, Eb


def shadowed_point_irradiance(points, normals, emitters, tracer, quality=1.0):
    """Stand-in irradiance: point lights (as :func:`point_light_irradiance`)
    with one shadow ray per point and light through ``tracer``."""
    from . import visibility
    P = np.asarray(points, np.float64)
    N = np.asarray(normals, np.float64)
    Ef = np.zeros((len(P), 3))
    Eb = np.zeros((len(P), 3))
    for e in emitters:
        L = np.broadcast_to(np.asarray(e["position"], np.float64), P.shape)
        d = L - P
        r2 = np.einsum("ij,ij->i", d, d)
        c = np.einsum("ij,ij->i", d, N) / np.sqrt(r2)
        O, E, eps = visibility.shadow_segments(P, N, L, tracer.scale, two_sided=True)
        vis = ~tracer.occluded(O, E, eps)
        I = np.asarray(e["intensity"], np.float64)
        Ef += I * (np.where(vis, np.maximum(c, 0.0), 0.0) / r2)[:, None]
        Eb += I * (np.where(vis, np.maximum(-c, 0.0), 0.0) / r2)[:, None]
    return Ef, Eb
