"""Visibility: batched ray queries over all scene triangles.

``build(triangles, backend="auto")`` returns a :class:`Tracer` (a
:class:`NumpyTracer` over :class:`~.bvh.BVH`, or an :class:`EmbreeTracer`
when ``embreex`` imports; chosen once) with

* ``occluded(origins, ends, eps=None) -> (R,) bool``: any hit on the
  segment origin -> end, trimmed (or, with a negative ``eps``, extended) at
  both ends;
* ``intersect(origins, dirs, tmax=None) -> (t, tri, u, v)``: closest hit.

Coordinates are scene units, arrays (R, 3) float64.  Shadow rays are offset
by fractions of the scene size (``OFFSET_REL``, ``CONTACT_REL``:
:func:`shadow_segments`), closest-hit rays from a surface by ``CAST_REL``.  The numpy backend is deterministic; Embree gives
bit-identical answers for the same triangles.  Backends, their measurements,
the offset scheme and its limits: ``docs/visibility.md``.
"""

import numpy as np

from .bvh import BVH
from .ray_triangle import barycentrics, plucker_data, triangle_hits

__all__ = ["build", "available_backends", "default_backend", "backend_package",
           "Tracer", "NumpyTracer", "EmbreeTracer",
           "offset_points", "shadow_segments", "dilate_triangles",
           "OFFSET_REL", "CONTACT_REL", "CAST_REL", "DILATE_REL"]

# Offsets, as fractions of the scene size ``Tracer.scale`` (docs/visibility.md, "Offsets"):
OFFSET_REL = 1e-5    # shadow rays: receivers and emitter samples move off their surface by this
CONTACT_REL = 1e-6   # shadow segments are then extended by this at both ends
CAST_REL = 1e-6      # closest-hit rays cast from a surface (hemicubes, reach, burial) start this far off it
DILATE_REL = 1e-6    # Embree's triangles grow in their planes by this
_CHUNK = 1 << 14


def _embree_modules():
    try:
        from embreex import rtcore_scene   # lazy: optional backend
        from embreex.mesh_construction import TriangleMesh   # lazy: optional backend
    except Exception:          # ImportError, or a broken binary wheel
        return None
    return rtcore_scene, TriangleMesh


def available_backends():
    """Names of the usable backends, fastest first (list of str)."""
    return [name for name, cls in _BACKENDS.items() if cls.available()]


def default_backend():
    """The backend ``"auto"`` resolves to (str)."""
    return available_backends()[0]


def dilate_triangles(triangles, delta, cap=16.0):
    """Grow triangles in their planes: every edge moves out by ``delta``.

    Parameters
    ----------
    triangles : (T, 3, 3) float64
    delta : float
        Outward shift of each edge line (scene units).
    cap : float
        A vertex moves at most ``cap * delta`` (sharp corners).

    Returns
    -------
    (T, 3, 3) float64
        Degenerate triangles are returned unchanged.
    """
    t = np.asarray(triangles, np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    nl = np.linalg.norm(n, axis=1, keepdims=True)
    good = nl[:, 0] > 0
    n = np.where(good[:, None], n / np.where(nl > 0, nl, 1.0), 0.0)
    e = t[:, [1, 2, 0]] - t                        # edge k: p_k -> p_{k+1}
    el = np.linalg.norm(e, axis=2, keepdims=True)
    out_n = np.cross(e, n[:, None, :])             # in-plane, outward for CCW
    out_n = out_n / np.where(el > 0, el, 1.0)
    a = out_n[:, [2, 0, 1]]                        # edge before vertex k
    b = out_n                                      # edge after vertex k
    dot = np.einsum("tkj,tkj->tk", a, b)
    shift = (a + b) / np.maximum(1.0 + dot, 1e-300)[..., None]
    sl = np.linalg.norm(shift, axis=2, keepdims=True)
    shift = np.where(sl > cap, shift * (cap / np.maximum(sl, 1e-300)), shift)
    ok = good & (el[..., 0] > 0).all(axis=1)
    return np.where(ok[:, None, None], t + delta * shift, t)


def offset_points(points, normals, scale, rel=OFFSET_REL):
    """Move points off their surface along their normals.

    Parameters
    ----------
    points, normals : (N, 3) float64
        Positions and unit normals (the side to move to).
    scale : float
        Scene size (e.g. ``Tracer.scale``).
    rel : float
        Offset as a fraction of ``scale``.

    Returns
    -------
    (N, 3) float64
        ``points + rel * scale * normals``.
    """
    return (np.asarray(points, np.float64)
            + (rel * float(scale)) * np.asarray(normals, np.float64))


def shadow_segments(points, normals, ends, scale, end_normals=None,
                    two_sided=False):
    """Offset shadow-ray endpoints and the ``eps`` to trace them with.

    Parameters
    ----------
    points, normals : (R, 3) float64
        Receiver positions and unit normals.
    ends : (R, 3) float64
        Emitter sample positions.
    scale : float
        Scene size.
    end_normals : (R, 3) float64, optional
        Emitter normals at the samples (any sign); when given the samples
        are moved toward the receiver side.
    two_sided : bool
        Move receivers to the side facing the sample (else always along
        ``normals``).

    Returns
    -------
    origins, ends : (R, 3) float64
    eps : tuple (float, float)
        Start and end trim for :meth:`Tracer.occluded` (negative: extend).
    """
    P = np.asarray(points, np.float64)
    N = np.asarray(normals, np.float64)
    E = np.asarray(ends, np.float64)
    off = OFFSET_REL * float(scale)
    if two_sided:
        s = np.where(np.einsum("ij,ij->i", N, E - P) < 0, -1.0, 1.0)
        N = N * s[:, None]
    O = P + off * N
    contact = -CONTACT_REL * float(scale)
    if end_normals is None:
        return O, E, (contact, off)
    M = np.asarray(end_normals, np.float64)
    s = np.where(np.einsum("ij,ij->i", M, P - E) < 0, -1.0, 1.0)
    return O, E + off * s[:, None] * M, (contact, contact)


class Tracer:
    """Ray queries against a fixed set of triangles; one subclass per backend.

    Build with :func:`build`.  Picklable (an Embree tracer rebuilds its
    scene when unpickled).

    Attributes
    ----------
    backend : str
        The backend's name (class attribute of the subclass).
    n_triangles : int
    center : (3,) float64
        Box centre subtracted from all coordinates internally.
    scale : float
        Diagonal of the triangles' bounding box (scene units), > 0.
    eps : float
        Default trim of :meth:`occluded`, ``CONTACT_REL * scale``.
    """

    backend = None
    package = None          # the distribution that pins its numbers (farm check)
    _dir_dtype = np.float64  # precision of segment directions in occluded()

    @classmethod
    def available(cls):
        """Whether this backend can be built here (bool)."""
        return True

    def __init__(self, triangles):
        tris = np.ascontiguousarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
        self.n_triangles = len(tris)
        if len(tris):
            lo = tris.reshape(-1, 3).min(0)
            hi = tris.reshape(-1, 3).max(0)
        else:
            lo = hi = np.zeros(3)
        self.center = 0.5 * (lo + hi)
        self.scale = max(float(np.linalg.norm(hi - lo)), 1e-12)
        self.eps = CONTACT_REL * self.scale
        self._tris = tris - self.center          # centred, float64
        self._setup()

    def _setup(self):
        """Build the backend's structure over ``self._tris``."""
        raise NotImplementedError

    def _occluded_valid(self, O, D, e0, e1, inv, span):
        """Backend any-hit on segments of positive length with ``span >= 0``:
        ``O`` (R, 3) uncentred origins, ``D`` (R, 3) end - origin (``_dir_dtype``),
        ``inv`` = 1 / |D|, ``span`` = 1 - (e0 + e1) * inv.  (R,) bool."""
        raise NotImplementedError

    def _intersect(self, O, D, t0, t1):
        """Backend closest hit: ``O`` centred origins, ``t0``/``t1`` (R,) bounds;
        returns as :meth:`intersect`."""
        raise NotImplementedError

    # -- queries -----------------------------------------------------------
    def occluded(self, origins, ends, eps=None):
        """Any hit on the segment origin -> end, trimmed at both ends.

        Parameters
        ----------
        origins, ends : (R, 3) float64
            Segment endpoints, scene units.
        eps : float or (float, float), optional
            Trim (scene units) at the start and at the end of each segment:
            hits with distance from the origin in ``[eps0, L - eps1]`` count,
            ``L = |end - origin|``.  Negative values extend the segment.
            Default ``self.eps`` at both ends (``CONTACT_REL * scale``).
            For shadow rays use :func:`shadow_segments`.

        Returns
        -------
        (R,) bool
            True where something blocks the segment.
        """
        O = np.asarray(origins, np.float64).reshape(-1, 3)
        E = np.asarray(ends, np.float64).reshape(-1, 3)
        if eps is None:
            eps = self.eps
        e0, e1 = (float(eps), float(eps)) if np.ndim(eps) == 0 else map(float, eps)
        R = len(O)
        out = np.zeros(R, bool)
        if self.n_triangles == 0 or R == 0:
            return out
        for a in range(0, R, _CHUNK):      # cache-sized pieces: less overhead
            b = min(R, a + _CHUNK)
            out[a:b] = self._occluded_chunk(O[a:b], E[a:b], e0, e1)
        return out

    def _occluded_chunk(self, O, E, e0, e1):
        D = (E - O).astype(self._dir_dtype, copy=False)
        L = np.sqrt(np.einsum("ij,ij->i", D, D))
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / L
            span = 1.0 - (e0 + e1) * inv
        valid = (L > 0) & (span >= 0)       # False for NaN (zero length)
        if not valid.all():
            res = np.zeros(len(O), bool)
            idx = np.flatnonzero(valid)
            if idx.size:
                res[idx] = self._occluded_chunk(O[idx], E[idx], e0, e1)
            return res
        return self._occluded_valid(O, D, e0, e1, inv, span)

    def intersect(self, origins, dirs, tmax=None):
        """Closest hit along rays.

        Parameters
        ----------
        origins, dirs : (R, 3) float64
            Ray origins and directions (any non-zero length); distances are
            in units of ``|dir|``.
        tmax : float or (R,) float64, optional
            Largest accepted ``t`` (default: unbounded).

        Returns
        -------
        t : (R,) float64
            Hit parameter, ``inf`` on a miss.
        tri : (R,) int64
            Index of the hit triangle, -1 on a miss.
        u, v : (R,) float64
            Barycentrics of the hit point:
            ``(1-u-v) p0 + u p1 + v p2`` (0 on a miss).
        """
        O = np.asarray(origins, np.float64).reshape(-1, 3) - self.center
        D = np.asarray(dirs, np.float64).reshape(-1, 3)
        R = len(O)
        if tmax is None:
            tmax = np.inf
        t1 = np.broadcast_to(np.asarray(tmax, np.float64), (R,)).copy()
        t0 = np.zeros(R)
        if self.n_triangles == 0 or R == 0:
            return np.full(R, np.inf), np.full(R, -1, np.int64), np.zeros(R), np.zeros(R)
        return self._intersect(O, D, t0, t1)


class NumpyTracer(Tracer):
    """The numpy backend: a :class:`~.bvh.BVH` over the centred triangles."""

    backend = "numpy"

    def _setup(self):
        self._bvh = BVH(self._tris)

    def _occluded_valid(self, O, D, e0, e1, inv, span):
        t0 = e0 * inv
        return self._bvh.occluded(O - self.center, D, t0, 1.0 - e1 * inv)

    def _intersect(self, O, D, t0, t1):
        return self._bvh.intersect(O, D, t0, t1)


class EmbreeTracer(Tracer):
    """The Embree backend: a robust Embree scene of the dilated triangles in
    float32; closest hits re-measured in float64 with :mod:`.ray_triangle`."""

    backend = "embree"
    package = "embreex"
    _dir_dtype = np.float32      # Embree works in float32 anyway

    @classmethod
    def available(cls):
        return _embree_modules() is not None

    def _setup(self):
        self._data = plucker_data(self._tris) if self.n_triangles else None
        rs, TriangleMesh = _embree_modules()
        self._scene = rs.EmbreeScene(robust=True)
        if self.n_triangles:
            grown = dilate_triangles(self._tris, DILATE_REL * self.scale)
            TriangleMesh(self._scene, grown.astype(np.float32))
        # commit now (the first run commits); keeps build cost out of queries
        self._scene.run(np.zeros((1, 3), np.float32),
                        np.array([[0, 0, 1]], np.float32),
                        dists=np.zeros(1, np.float32),
                        query="OCCLUDED")

    def __getstate__(self):
        st = self.__dict__.copy()
        st.pop("_scene", None)          # the Embree scene is rebuilt
        st.pop("_data", None)
        return st

    def __setstate__(self, st):
        self.__dict__.update(st)
        self._setup()

    def _occluded_valid(self, O, D, e0, e1, inv, span):
        o = (O - self.center).astype(np.float32)
        if e0 != 0.0:
            o += (e0 * inv)[:, None] * D
        res = self._scene.run(o, D, dists=span, query="OCCLUDED")
        return res != -1

    def _intersect(self, O, D, t0, t1):
        R = len(O)
        d32 = np.ascontiguousarray(D, np.float32)
        lim = np.minimum(t1, np.float32(3.0e38)).astype(np.float32)
        res = self._scene.run(np.ascontiguousarray(O, np.float32), d32,
                              dists=lim, output=1)
        tri = res["primID"].astype(np.int64)
        t = np.full(R, np.inf)
        u = np.zeros(R)
        v = np.zeros(R)
        h = np.flatnonzero(tri >= 0)
        if h.size:
            m = np.cross(O[h], D[h])
            _, tt, s = triangle_hits(self._data[tri[h]], O[h], D[h], m,
                                     np.full(h.size, -np.inf),
                                     np.full(h.size, np.inf))
            uu, vv = barycentrics(s)
            t[h], u[h], v[h] = tt, uu, vv
        return t, tri, u, v


_BACKENDS = {c.backend: c for c in (EmbreeTracer, NumpyTracer)}   # fastest first


def backend_package(backend):
    """The distribution whose version pins a backend's numbers (str), or None
    (also for an unknown name)."""
    cls = _BACKENDS.get(backend)
    return cls.package if cls is not None else None


def build(triangles, backend="auto"):
    """Build a :class:`Tracer` over triangles.

    Parameters
    ----------
    triangles : (T, 3, 3) float64
        Scene triangles (scene units).
    backend : {"auto", "numpy", "embree"}

    Returns
    -------
    Tracer
        A :class:`NumpyTracer` or an :class:`EmbreeTracer`.
    """
    if backend == "auto":
        backend = default_backend()
    cls = _BACKENDS.get(backend)
    if cls is None:
        raise ValueError(f"unknown backend {backend!r}")
    if not cls.available():
        raise RuntimeError(f"backend {backend!r} needs the {cls.package} package")
    return cls(triangles)
