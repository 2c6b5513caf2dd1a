"""Analytic point-to-polygon form factors (Jacob 1993, EQ.7 and appendix 7.4).

``F = (1/pi) integral_A cos(theta_r) cos(theta_e) / r**2 dA`` from a receiver at ``P``
(unit normal ``N``) to a Lambertian polygon ``A`` (scene units; a polygon of uniform
radiance ``L`` gives ``E = pi L F``), as the report's edge sum over the polygon clipped
to the receiver's tangent plane (the sums: `formfactor_edges`; padded polygons:
`polygon_arrays`); this module sets up the local frames, culls, batches and stores.
Orientation: an emitter's front is the side its vertex order makes counter-clockwise
(right-hand rule).  Limiting cases are finite: 0 in the emitter's plane, behind a
one-sided emitter and for degenerate polygons; the continuous limit for vertices in the
tangent plane; a bent polygon is the fan of its triangles from vertex 0
(`NONPLANAR_TOL`).  The derivation and the clip: ``docs/bake.md``, "Form factors".

Nothing here imports Blender.
"""
import math

import numpy as np

from .formfactor_edges import clip_sum_general, clip_sum_planar, edge_sum
from .polygon_arrays import pad_polygons, polygon_geometry
from .vectors import tangent_frames

__all__ = [
    "PLANE_TOL",
    "NONPLANAR_TOL",
    "polygon_form_factors",
    "polygon_form_factor",
]

#: A receiver closer than ``PLANE_TOL * size`` to an emitter's plane counts as
#: lying in it (factor 0); ``size`` is the polygon's radius about its centroid.
PLANE_TOL = 1e-9
#: A polygon whose vertices leave its mean plane by more than
#: ``NONPLANAR_TOL * size`` is evaluated as the fan of triangles from its
#: vertex 0 (the surface a renderer draws for a bent quad).
NONPLANAR_TOL = 1e-6

_INV_2PI = 1.0 / (2.0 * math.pi)
# Receiver x polygon pairs per work slab: small enough that the ~25 slab-sized
# temporaries stay in the L2 cache, large enough to amortise numpy's per-call
# overhead.  Memory per slab is about (3 K + 16) * 8 * _SLAB bytes (~2.7 MB
# for quads); straddling pairs are clipped in batches of _SLAB / 2.
_SLAB = 12288


class _Work:
    """Preallocated flat buffers for chunks of up to n x m pairs, K vertices."""

    _FLOAT = ("cx", "cy", "cz", "s", "dt", "g", "t", "acc", "zmin", "zmax", "h")
    _BOOL = ("b1", "b2", "b3")

    def __init__(self, n, m, K):
        self.n, self.m, self.K = n, m, K
        cap = n * m
        self.Lf = np.empty((K, 3 * cap))        # local x, y, z rows per vertex
        self.hfull = np.empty((n, m))           # plane side, all polygons
        self.habs = np.empty((n, m))
        self.flat = {k: np.empty(cap) for k in self._FLOAT}
        self.flat.update({k: np.empty(cap, dtype=bool) for k in self._BOOL})
        self.cur = None

    def xyz_offsets(self, m):
        """Flat offsets in ``Lf`` of X_0..X_K-1, Y_0.., Z_0.. for m polygons."""
        nm, row = self.n * m, self.Lf.shape[1]
        k = np.arange(self.K) * row
        return np.concatenate([k, k + nm, k + 2 * nm])

    def views(self, m):
        """Set the (n, m) slab views for ``m`` polygons."""
        if self.cur == m:
            return
        n, c = self.n, self.n * m
        for k, buf in self.flat.items():
            setattr(self, k, buf[:c].reshape(n, m))
        self.L = [self.Lf[k, :3 * c].reshape(3 * n, m) for k in range(self.K)]
        self.X = [x[:n] for x in self.L]
        self.Y = [x[n:2 * n] for x in self.L]
        self.Z = [x[2 * n:] for x in self.L]
        self.cur = m


def polygon_form_factors(points, normals, polygons, counts=None, two_sided=False):
    """Form factors from differential receivers to polygons, F (N, M).

    Parameters
    ----------
    points : array_like, (N, 3)
        Receiver positions.
    normals : array_like, (N, 3)
        Receiver normals (normalised here; a zero normal gives 0).
    polygons : array_like, (M, K, 3)
        Emitter vertices, padded to ``K``.  The front is the side from which
        the vertices run counter-clockwise (right-hand rule).
    counts : array_like of int, (M,), optional
        Valid vertex count per polygon (default ``K``); fewer than 3 gives 0.
    two_sided : bool
        ``False``: receivers behind an emitter's plane get 0 (Blender area
        lights).  ``True``: emission from both sides (Cycles treats emissive
        mesh faces so).

    Returns
    -------
    F : ndarray of float64, (N, M)
        Dimensionless factors in [0, 1] (up to rounding): ``E = pi * L * F``
        for an emitter of uniform radiance L.

    Notes
    -----
    The polygon is clipped to the receiver's tangent plane, so straddling and
    non-convex polygons are exact.  A non-planar polygon (vertices off its
    Newell plane by more than ``NONPLANAR_TOL`` times its size) is evaluated
    as the fan of triangles from its vertex 0, as a renderer triangulates a
    bent quad; such polygons should be convex (triangulate others first).

    Work goes in slabs of about ``_SLAB`` receiver-polygon pairs (a few MB of
    temporaries, whatever N and M are); only the (N, M) result scales.  Keep
    receivers of one face together: a slab whose receivers share a normal
    drops the polygons none of them can see before any per-pair work.
    Throughput: ``bench/bench_formfactor.py``.  Coordinates are shifted to the
    polygons' mean first vertex, so accuracy depends on distances within the
    scene, not on its offset from the origin, and each receiver's row is the
    same whatever other receivers share its call (bit for bit).
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    Nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if P.shape != Nrm.shape:
        raise ValueError("points and normals must have the same shape (N, 3)")
    polys, counts = pad_polygons(polygons, counts)
    n_rec, M = len(P), len(polys)
    out = np.zeros((n_rec, M), dtype=np.float64)
    if n_rec == 0 or M == 0:
        return out

    nlen = np.sqrt(np.einsum("ij,ij->i", Nrm, Nrm))
    good_rec = np.isfinite(nlen) & (nlen > 0) & np.all(np.isfinite(P), axis=1)
    Nu = np.zeros_like(Nrm)
    Nu[good_rec] = Nrm[good_rec] / nlen[good_rec, None]
    Nu[~good_rec] = (0.0, 0.0, 1.0)
    # one shift for everything, taken from the polygons only (never from the
    # receivers), so a receiver's factors do not depend on the rest of its batch
    first = polys[:, 0]
    finite = np.all(np.isfinite(first), axis=1)
    origin = first[finite].mean(axis=0) if finite.any() else np.zeros(3)
    Pc = np.where(good_rec[:, None], P - origin, 0.0)
    T, B = tangent_frames(Nu)
    # per receiver rows of [T | -T.P ; B | -B.P ; N | -N.P]
    A = np.empty((3, n_rec, 4))
    for r, F in enumerate((T, B, Nu)):
        A[r, :, :3] = F
        A[r, :, 3] = -np.einsum("ij,ij->i", F, Pc)
    pmax = float(np.sqrt(np.einsum("ij,ij->i", Pc, Pc).max()))

    polys = polys - origin
    ne, area, cen, rad = polygon_geometry(polys)
    finite = np.all(np.isfinite(polys.reshape(M, -1)), axis=1)
    good_poly = finite & (counts >= 3) & (area > 1e-14 * rad * rad) & (area > 0)

    # Non-planar polygons: the fan of triangles from vertex 0 (what a
    # renderer draws), each triangle with its own plane and front.
    dev = np.zeros(M)
    dev[good_poly] = np.abs(np.einsum("mkj,mj->mk", polys[good_poly] - cen[good_poly, None],
                                      ne[good_poly])).max(axis=1)
    bent = good_poly & (dev > NONPLANAR_TOL * rad)
    if np.any(bent):
        idx = np.flatnonzero(bent)
        c = counts[idx]
        owner = np.repeat(np.arange(idx.size), c - 2)
        first = np.repeat(np.cumsum(c - 2) - (c - 2), c - 2)
        i = np.arange(owner.size) - first + 1                 # 1 .. c-2
        pv = polys[idx[owner]]
        tris = np.stack([pv[:, 0], pv[np.arange(owner.size), i], pv[np.arange(owner.size), i + 1]], 1)
        Ft = polygon_form_factors(P, Nrm, tris + origin, two_sided=two_sided)
        out[:, idx] = np.add.reduceat(Ft, np.cumsum(c - 2) - (c - 2), axis=1)
        good_poly &= ~bent

    for K in np.unique(counts[good_poly]):
        gidx = np.flatnonzero(good_poly & (counts == K))
        _group(Pc, A, T, B, polys[gidx, :K], ne[gidx], cen[gidx], rad[gidx],
               pmax, int(K), two_sided, out, gidx)
    out[~good_rec] = 0.0
    return out


def _group(P, A, T, B, V, ne, cen, rad, pmax, K, two_sided, out, gidx):
    """Fill ``out[:, gidx]`` (zeros on entry) for polygons of K vertices.

    Pairs that straddle the tangent plane are collected over many chunks and
    clipped in batches (the clip path makes many numpy calls per element).
    """
    n_rec, m_all = len(P), len(V)
    # [p ; 1] per vertex, (K, 4, M): the right-hand side of the frame GEMMs
    Vo = np.ones((K, 4, m_all))
    Vo[:, :3, :] = V.transpose(1, 2, 0)
    hc = np.einsum("ij,ij->i", ne, cen)
    # non-planarity (<= NONPLANAR_TOL * rad here): largest vertex distance
    # from the mean plane
    dev = np.abs(np.einsum("mkj,mj->mk", V, ne) - hc[:, None]).max(axis=1)
    tol = PLANE_TOL * rad + 1e-13 * (np.sqrt(np.einsum("ij,ij->i", cen, cen)) + pmax)
    mc = min(m_all, _SLAB)
    nc = max(1, _SLAB // mc)
    starts = np.arange(0, n_rec, nc)
    # chunks whose receivers share one normal (texels of a flat face) can
    # drop polygons below all their tangent planes: the height of a polygon's
    # highest vertex over the chunk's lowest plane is max_k N.p_k - min_i N.P_i
    Nn, dn = A[2, :, :3], A[2, :, 3]
    shared = np.array([not np.any(Nn[a:a + nc] != Nn[a]) for a in starts])
    sn = Nn[starts[shared]]                              # (S, 3)
    dmax = np.array([dn[a:a + nc].max() for a in starts[shared]])
    pend = _Pending(K, _SLAB // 2 + _SLAB)
    for m0 in range(0, m_all, mc):
        m1 = min(m_all, m0 + mc)
        gcols = gidx[m0:m1]
        cols = gcols
        if gcols[-1] - gcols[0] == m1 - m0 - 1:        # a contiguous range
            cols = slice(int(gcols[0]), int(gcols[-1]) + 1)
        work = None
        neT = np.ascontiguousarray(ne[m0:m1].T)
        if sn.size:
            Vt = V[m0:m1].transpose(2, 1, 0).reshape(3, -1)            # (3, K m)
            tops = (sn @ Vt).reshape(len(sn), K, m1 - m0).max(axis=1) + dmax[:, None]
        si = 0
        for ci, n0 in enumerate(starts):
            n1 = min(n_rec, n0 + nc)
            if work is None or work.n != n1 - n0:
                work = _Work(n1 - n0, m1 - m0, K)
            top = None
            if shared[ci]:
                top, si = tops[si], si + 1
            blk, kept = _chunk(P[n0:n1], A[:, n0:n1], Vo[:, :, m0:m1], neT,
                               hc[None, m0:m1], tol[None, m0:m1], top, K,
                               two_sided, work, pend, n0, m0)
            if kept is None:
                out[n0:n1, cols] = blk
            elif kept.size:
                out[n0:n1, gcols[kept]] = blk
            if pend.n >= _SLAB // 2:                   # batches that stay in cache
                _flush(pend, K, two_sided, out, gidx, T, B, ne, dev)
    if pend.n:
        _flush(pend, K, two_sided, out, gidx, T, B, ne, dev)


class _Pending:
    """Straddling pairs waiting to be clipped: indices, signed h, vertices."""

    def __init__(self, K, cap):
        self.rows = np.empty(cap, dtype=np.intp)
        self.cols = np.empty(cap, dtype=np.intp)
        self.hs = np.empty(cap)
        self.xyz = np.empty((3 * K, cap))
        self.n = 0


def _flush(pend, K, two_sided, out, gidx, T, B, ne, dev):
    """Clip and store the collected straddling pairs."""
    c = pend.n
    rows, cols, hs = pend.rows[:c], pend.cols[:c], pend.hs[:c]
    XYZ = [a[:c] for a in pend.xyz]
    X, Y, Z = XYZ[:K], XYZ[K:2 * K], XYZ[2 * K:]
    pend.n = 0
    # Planar polygons (the clip points lie on one line, on one side of P)
    # take the cheaper azimuth form, with w = the emitter normal's part in
    # the tangent plane, signed so that w . X = -h > 0 on the clip line; a
    # receiver closer to a (nearly flat) polygon's mean plane than twice its
    # bend takes the general pairing.
    nc = ne[cols]
    sig = np.where(hs > 0, -1.0, 1.0)
    ex = np.einsum("ij,ij->i", T[rows], nc) * sig
    ey = np.einsum("ij,ij->i", B[rows], nc) * sig
    easy = np.abs(hs) > 2.0 * dev[cols]
    if easy.all():
        F = clip_sum_planar(X, Y, Z, ex, ey, K)
    else:
        F = np.empty(len(rows))
        e, h = np.flatnonzero(easy), np.flatnonzero(~easy)
        F[e] = clip_sum_planar([x[e] for x in X], [y[e] for y in Y], [z[e] for z in Z],
                               ex[e], ey[e], K)
        F[h] = clip_sum_general([x[h] for x in X], [y[h] for y in Y], [z[h] for z in Z], K)
    F *= -_INV_2PI
    F = np.abs(F) if two_sided else np.maximum(F, 0.0)
    np.put(out, rows * out.shape[1] + gidx[cols], F)


def _chunk(P, A, Vo, neT, hc, tol, top, K, two_sided, w, pend, n0, m0):
    """Factors for one slab: n receivers x m polygons of K vertices.

    Returns
    -------
    blk : ndarray, (n, m') or None
        Factors of the kept polygons (straddling pairs left at 0).
    kept : ndarray of int or None
        Chunk-local indices of the m' kept polygons (None: all m).  When all
        receivers of the chunk share one normal (texels of a flat face),
        ``top`` (m,) is each polygon's highest vertex over the lowest of their
        tangent planes; a polygon that none of them can see (``top <= 0``, or
        behind a one-sided emitter for all) is dropped before any per-pair
        work; its factors are 0.

    The straddling pairs that face their emitter are appended to ``pend``
    (global row, group column, signed h, local vertices) to be clipped later.
    """
    n, m0_all = len(P), Vo.shape[2]
    m = m0_all
    kept = None
    # Plane side h = ne . (P - c), compared with a tolerance below.
    hs = np.matmul(P, neT, out=w.hfull)
    hs -= hc
    h = np.abs(hs, out=w.habs) if two_sided else hs
    if top is not None:
        live = (top > 0.0) & (h.max(axis=0) > tol[0])
        if live.sum() < 0.92 * m:
            kept = np.flatnonzero(live)
            if kept.size == 0:
                return None, kept
            Vo = Vo.take(kept, axis=2)
            tol = tol.take(kept, axis=1)
            m = kept.size
            w.views(m)
            h = np.take(h, kept, axis=1, out=w.h)
    w.views(m)
    # Local-frame coordinates of every vertex for every receiver, one small
    # GEMM per vertex: [T | -T.P ; B | -B.P ; N | -N.P] (3n, 4) @ [p ; 1]
    # (4, m) -> (3n, m), whose three row blocks are contiguous (n, m) slabs
    # (strided views would be ~40 % slower).
    A2 = A.reshape(3 * n, 4)
    for k in range(K):
        np.matmul(A2, Vo[k], out=w.L[k])
    X, Y, Z = w.X, w.Y, w.Z

    S = edge_sum(X, Y, Z, K, w)

    # Pairs entirely at or below the tangent plane (zmax <= 0) see nothing;
    # pairs with a vertex below it (zmin < 0) are clipped later.
    keep = np.greater(h, tol, out=w.b1)
    keep &= np.greater(w.zmax, 0.0, out=w.b2)
    above = np.greater_equal(w.zmin, 0.0, out=w.b2)
    F = np.multiply(S, -_INV_2PI, out=S)
    if not above.all():
        part = np.logical_not(above, out=w.b3)
        part &= keep                        # straddling and facing
        keep &= above
        if part.any():
            flat = np.flatnonzero(part)                  # faster than 2-D nonzero
            ii, jl = np.divmod(flat, m)
            jj = jl if kept is None else kept[jl]
            o, c = pend.n, flat.size
            pend.rows[o:o + c] = ii + n0
            pend.cols[o:o + c] = jj + m0
            pend.hs[o:o + c] = hs.ravel().take(ii * m0_all + jj)
            # X_k, Y_k, Z_k start at k * 3 cap + (0, 1, 2) * n m in w.Lf
            pend.xyz[:, o:o + c] = w.Lf.ravel().take(w.xyz_offsets(m)[:, None] + flat)
            pend.n = o + c
    if not keep.all():
        np.multiply(F, keep, out=F)
    if two_sided:
        np.abs(F, out=F)
    else:
        np.maximum(F, 0.0, out=F)
    return F, kept


def polygon_form_factor(point, normal, polygon, two_sided=False):
    """Form factor from one differential receiver to one polygon.

    Parameters
    ----------
    point, normal : array_like, (3,)
        Receiver position and normal.
    polygon : array_like, (K, 3)
        Emitter vertices, front by the right-hand rule.
    two_sided : bool
        See `polygon_form_factors`.

    Returns
    -------
    float
        F, with ``E = pi * L * F``.
    """
    poly = np.asarray(polygon, dtype=np.float64)[None]
    return float(polygon_form_factors(np.reshape(point, (1, 3)),
                                      np.reshape(normal, (1, 3)), poly,
                                      two_sided=two_sided)[0, 0])
