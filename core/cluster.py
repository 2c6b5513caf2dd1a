"""Clustering of polygons into faces (the report's ``htfclust``, §4.1.1, §7.2).

Adjacent polygons whose normals differ by less than an angle ``w`` are grouped
into one *face*; every face later gets one projection map (see :mod:`.views`).
Vertices need not share indices: points closer than ``epsilon`` are welded
first.

Beyond the report's neighbour rule, two guarantees hold for every face (a
region grown by comparing neighbours only would drift, a sphere would become
one face):

* **bounded normals** -- every polygon's unit normal lies within
  ``min(w, 89.9°)`` of the face's area-weighted mean normal (its view normal);
* **projectable** -- the face's triangles, projected orthographically along
  the view normal, are all front-facing and do not overlap each other
  (checked on scan lines, see :func:`find_projection_overlaps`).

Algorithm (all steps vectorised numpy, no per-polygon Python loop):

1. weld points (:func:`weld_vertices`), find polygons sharing an *edge* by
   sorting packed edge keys (sharing only a corner is not adjacency);
2. faces = connected components of the graph "adjacent and angle < w"
   (union-find by pointer jumping, :func:`connected_components`);
3. normal bound: a face with normals beyond the bound is split and each part
   re-split into connected components, until no face violates it. A few
   outliers (<= 10 % of the area) are peeled off; a face straying at most
   1.25 x the bound is bisected in normal space between its two most
   different normals; a wider one is binned in normal space on cells of
   angular diameter <= the bound (gnomonic grid around its mean, cube map
   for normals over 60 degrees away), which satisfies the bound at once;
4. merge pass: adjacent faces (across "angle < w" edges) join their most
   similar neighbour, many at once, whenever the merged face still meets the
   bound (undoes the over-splitting of step 3, closer to the report's rule);
5. projectability: every face is scan-line tested for overlaps; an
   overlapping face is split by the plane bisecting the centroids of two
   overlapping polygons (repeated, with step 3, until none is left), then
   its pieces are merged back where the result still meets both guarantees;
6. zero-area polygons join a neighbouring face (see ``degenerate`` in
   :class:`ClusterResult`); faces are numbered by their lowest polygon index.

Cost is O(M log M) per round; a 1 M triangle scene takes a few seconds
(``bench/bench_cluster.py``).

Nothing here imports Blender.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ClusterResult", "cluster_polygons", "cluster_triangles", "weld_vertices",
    "connected_components", "polygon_area_vectors", "polygon_edges",
    "adjacent_polygon_pairs", "fan_triangles", "find_projection_overlaps",
    "merge_small_faces", "MAX_BOUND_DEG",
]

#: The normal bound is capped here so every face stays strictly front-facing.
MAX_BOUND_DEG = 89.9
_PEEL_FRACTION = 0.10      # violating area fraction below which outliers are peeled
_PEEL_ROUNDS = 4           # afterwards no peeling (guarantees fast progress)
_MAX_ROUNDS = 200          # safety net: remaining bad faces become single polygons
_MERGE_ROUNDS = 24         # merge pass rounds at most
_MERGE_MIN_FRACTION = 5e-4 # stop merging when a round merges fewer faces
_WIDE = 1.25               # faces straying beyond 1.25 x bound are binned
_ROWS_PER_TRIANGLE = 2.0   # scan lines per triangle in the overlap test
_DEGENERATE_REL = 1e-12    # |area|^2-scale threshold for zero-area polygons


# ----------------------------------------------------------------------------
# result
# ----------------------------------------------------------------------------
@dataclass
class ClusterResult:
    """Faces found by :func:`cluster_polygons`.

    Attributes
    ----------
    face : (M,) int64
        Face index of every polygon, ``0 .. n_faces-1``, faces numbered in the
        order of their lowest polygon index (deterministic).
    n_faces : int
        Number of faces F.
    degenerate : (K,) int64
        Indices of zero-area polygons (area below 1e-12 of their squared
        size, fewer than 3 corners, or non-finite points). Each one joins the
        face of its lowest-indexed non-degenerate edge neighbour (same
        material with ``keep_materials``), transitively through other
        degenerate polygons; one without such a neighbour gets a face of its
        own (connected degenerate polygons share it). They carry no normal
        and are ignored by the normal bound and the overlap test.
    normal : (F,3) float64
        Area-weighted mean unit normal of each face, right-hand rule of the
        polygon winding (for counter-clockwise polygons it points to the side
        they are seen counter-clockwise from). Zero for faces made only of
        degenerate polygons. :mod:`.views` chooses the view side.
    area : (F,) float64
        Face area (world units squared).
    max_angle_deg : (F,) float64
        Largest angle between a polygon normal of the face and ``normal``
        (degrees); never above ``min(angle_deg, MAX_BOUND_DEG)`` (+1e-6).
    point_id : (P,) int64
        Canonical welded id of every point (:func:`weld_vertices`).
    poly_normal : (M,3) float64
        Unit normal of each polygon (zero rows for degenerate ones).
    poly_area : (M,) float64
        Area of each polygon.
    stats : dict
        Counters: ``rounds``, ``bound_splits``, ``overlap_splits``,
        ``merges``, ``fallback_faces`` (faces broken into single polygons by
        the safety net; expected 0).
    """

    face: np.ndarray
    n_faces: int
    degenerate: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    max_angle_deg: np.ndarray
    point_id: np.ndarray
    poly_normal: np.ndarray
    poly_area: np.ndarray
    stats: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------
def _as_points(points):
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        if pts.size == 0:
            return np.zeros((0, 3), np.float64)
        raise ValueError(f"points must have shape (P,3), got {pts.shape}")
    return np.ascontiguousarray(pts)


def _check_csr(poly_offsets, poly_indices, n_points):
    off = np.asarray(poly_offsets)
    idx = np.asarray(poly_indices)
    if off.ndim != 1 or off.size < 1:
        raise ValueError("poly_offsets must be a 1-D array of length M+1 >= 1")
    if idx.ndim != 1:
        raise ValueError("poly_indices must be 1-D")
    if off.size and not np.issubdtype(off.dtype, np.integer):
        raise ValueError("poly_offsets must be integers")
    if idx.size and not np.issubdtype(idx.dtype, np.integer):
        raise ValueError("poly_indices must be integers")
    off = off.astype(np.int64)
    idx = idx.astype(np.int64)
    if off[0] != 0 or off[-1] != idx.size or np.any(np.diff(off) < 0):
        raise ValueError("poly_offsets must start at 0, never decrease and end "
                         "at len(poly_indices)")
    if idx.size and (idx.min() < 0 or idx.max() >= n_points):
        raise ValueError(f"poly_indices out of range [0, {n_points})")
    return off, idx


def _corner_topology(off):
    """Polygon of each corner, index of the next corner in its polygon."""
    counts = np.diff(off)
    n = int(off[-1])
    poly = np.repeat(np.arange(counts.size, dtype=np.int64), counts)
    nxt = np.arange(1, n + 1, dtype=np.int64)
    has = counts > 0
    nxt[off[1:][has] - 1] = off[:-1][has]
    first = off[:-1][poly] if n else np.zeros(0, np.int64)
    return poly, nxt, first


def _cross(a, b):
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.float64)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _unit(v):
    """Unit vectors (zero rows stay zero) and lengths."""
    n = np.sqrt(np.einsum("...i,...i->...", v, v))
    with np.errstate(invalid="ignore"):
        out = v / np.where(n > 0, n, 1.0)[..., None]
    return out, n


def _bincount3(idx, w, n):
    return np.stack([np.bincount(idx, weights=w[:, k], minlength=n)
                     for k in range(3)], axis=1)


# ----------------------------------------------------------------------------
# connected components
# ----------------------------------------------------------------------------
def connected_components(n, a, b):
    """Connected components of an undirected graph, vectorised.

    Union-find by hooking roots to the smaller root (``np.minimum.at``) and
    pointer jumping until every node points at its root.

    Parameters
    ----------
    n : int
        Number of nodes.
    a, b : (E,) int
        Edge end points.

    Returns
    -------
    (n,) int64
        Component label of every node: the smallest node index in it.
    """
    parent = np.arange(n, dtype=np.int64)
    a = np.asarray(a, dtype=np.int64).ravel()
    b = np.asarray(b, dtype=np.int64).ravel()
    while a.size:
        ra = parent[a]
        rb = parent[b]
        keep = ra != rb
        if not keep.any():
            break
        a, b, ra, rb = a[keep], b[keep], ra[keep], rb[keep]
        np.minimum.at(parent, np.maximum(ra, rb), np.minimum(ra, rb))
        while True:                       # pointer jumping to the roots
            pp = parent[parent]
            if np.array_equal(pp, parent):
                break
            parent = pp
    return parent


# ----------------------------------------------------------------------------
# welding
# ----------------------------------------------------------------------------
_FORWARD = np.array([(dx, dy, dz) for dz in (-1, 0, 1) for dy in (-1, 0, 1)
                     for dx in (-1, 0, 1)
                     if (dz, dy, dx) > (0, 0, 0)], dtype=np.int64)  # 13 offsets


def weld_vertices(points, epsilon):
    """Canonical id per point; points within ``epsilon`` share an id.

    Spatial hash on a grid of cell size ``4 epsilon`` (larger when the grid
    would need more than 2**20 cells along an axis; still exact, only
    slower): candidate pairs come from each cell and, for points within
    ``epsilon`` of a cell side, the neighbour cells on that side (13 forward
    directions); pairs with distance ``<= epsilon`` are joined, ids are
    connected components. Exact duplicates are merged first by hashing the
    coordinates, so many copies of one point cost nothing.

    The relation is **transitive** (single linkage): a chain of points, each
    within ``epsilon`` of the next, gets one id even when its ends are much
    farther apart than ``epsilon``.

    Parameters
    ----------
    points : (P,3) float
        Point positions (world units).
    epsilon : float
        Weld distance (world units, ``>= 0``; 0 welds exact duplicates only).

    Returns
    -------
    (P,) int64
        For each point the smallest point index of its welded group, so
        ``points[ids]`` are representative positions. Non-finite points keep
        their own index.
    """
    pts = _as_points(points)
    eps = float(epsilon)
    if not np.isfinite(eps) or eps < 0:
        raise ValueError(f"epsilon must be finite and >= 0, got {epsilon!r}")
    P = pts.shape[0]
    ids = np.arange(P, dtype=np.int64)
    fin = np.flatnonzero(np.isfinite(pts).all(axis=1))
    if fin.size < 2:
        return ids
    q = pts[fin] + 0.0                    # -0.0 -> 0.0 for bit hashing
    # 1) exact duplicates by hashing the float bits
    bits = q.view(np.int64)
    h = (bits[:, 0] * np.int64(-7046029254386353131)
         + bits[:, 1] * np.int64(-4658895280553007687)
         + bits[:, 2] * np.int64(6364136223846793005))
    order = np.argsort(h)
    hs = h[order]
    head = np.ones(order.size, bool)
    head[1:] = hs[1:] != hs[:-1]
    run = np.cumsum(head) - 1
    first = order[np.flatnonzero(head)][run]
    same = (q[order] == q[first]).all(axis=1)   # guards hash collisions
    rep_of = np.empty(order.size, np.int64)      # representative (into q)
    rep_of[order] = np.where(same, first, order)
    reps = np.unique(rep_of)
    rep_index = np.searchsorted(reps, rep_of)    # (len(fin),) into reps
    r = q[reps]
    U = r.shape[0]
    # 2) grid over representatives, cells of 4 epsilon: a point needs the
    #    neighbour cell in a direction only when it lies within epsilon of
    #    that side of its cell
    lo = r.min(axis=0)
    span = float((r.max(axis=0) - lo).max())
    cell = max(4.0 * eps, span / (2 ** 20 - 4))
    if not cell > 0:
        cell = 1.0
    t = (r - lo) / cell
    c = np.floor(t)
    frac = t - c
    c = c.astype(np.int64) + 1
    dims = c.max(axis=0) + 2
    key = c[:, 0] + dims[0] * (c[:, 1] + dims[1] * c[:, 2])
    order = np.argsort(key)
    ks = key[order]
    head = np.ones(U, bool)
    head[1:] = ks[1:] != ks[:-1]
    starts = np.flatnonzero(head)
    ukey = ks[starts]
    counts = np.diff(np.append(starts, U))
    eps2 = eps * eps
    near = eps / cell + 1e-9
    ea, eb = [], []

    def _pairs(ls, lc, rs, rc, self_pairs):
        """Pairs between sorted ranges [ls, ls+lc) x [rs, rs+rc)."""
        cnt = lc * rc
        if int(cnt.sum()) == 0:
            return
        csum = np.cumsum(cnt)
        chunk = 1 << 22                   # bound memory
        k0 = 0
        while k0 < cnt.size:
            k1 = int(np.searchsorted(csum, csum[k0] - cnt[k0] + chunk,
                                     side="right"))
            k1 = max(k1, k0 + 1)
            cc = cnt[k0:k1]
            tot = int(cc.sum())
            rep = np.repeat(np.arange(k0, k1), cc)
            local = np.arange(tot) - np.repeat(np.cumsum(cc) - cc, cc)
            nr = rc[rep]
            ii = ls[rep] + local // nr
            jj = rs[rep] + local % nr
            if self_pairs:
                m = ii < jj
                ii, jj = ii[m], jj[m]
            a_, b_ = order[ii], order[jj]
            d = r[a_] - r[b_]
            m = np.einsum("ij,ij->i", d, d) <= eps2
            ea.append(a_[m])
            eb.append(b_[m])
            k0 = k1

    multi = np.flatnonzero(counts > 1)
    _pairs(starts[multi], counts[multi], starts[multi], counts[multi], True)
    fs = frac[order]                      # per sorted point
    lowside = fs <= near
    highside = fs >= 1.0 - near
    for off in _FORWARD:
        sel = np.ones(U, bool)
        for ax in range(3):
            if off[ax] > 0:
                sel &= highside[:, ax]
            elif off[ax] < 0:
                sel &= lowside[:, ax]
        sp = np.flatnonzero(sel)
        if sp.size == 0:
            continue
        nk = ks[sp] + off[0] + dims[0] * (off[1] + dims[1] * off[2])
        pos = np.searchsorted(ukey, nk)
        pos_c = np.minimum(pos, ukey.size - 1)
        found = (pos < ukey.size) & (ukey[pos_c] == nk)
        sp, cj = sp[found], pos_c[found]
        if sp.size:
            _pairs(sp, np.ones(sp.size, np.int64), starts[cj], counts[cj], False)
    if ea:
        lab = connected_components(U, np.concatenate(ea), np.concatenate(eb))
    else:
        lab = np.arange(U, dtype=np.int64)
    comp = lab[rep_index]                        # component per finite point
    mins = np.full(U, np.iinfo(np.int64).max, np.int64)
    np.minimum.at(mins, comp, fin)
    ids[fin] = mins[comp]
    return ids


# ----------------------------------------------------------------------------
# polygon geometry and adjacency
# ----------------------------------------------------------------------------
def polygon_area_vectors(points, poly_offsets, poly_indices):
    """Area vector of every polygon (Newell's method).

    Parameters
    ----------
    points : (P,3) float
    poly_offsets : (M+1,) int
        CSR offsets into ``poly_indices``.
    poly_indices : (N,) int
        Point indices, polygon after polygon.

    Returns
    -------
    (M,3) float64
        Area vector: direction = right-hand normal of the winding, length =
        polygon area (world units squared). Exact for planar polygons.
    """
    pts = _as_points(points)
    off, idx = _check_csr(poly_offsets, poly_indices, pts.shape[0])
    return _area_vectors(pts, off, idx)[0]


def _area_vectors(pts, off, idx):
    M = off.size - 1
    if idx.size == 3 * M and M and np.all(np.diff(off) == 3):   # triangles
        V = pts[idx.reshape(M, 3)]
        e1 = V[:, 1] - V[:, 0]
        e2 = V[:, 2] - V[:, 0]
        av = 0.5 * _cross(e1, e2)
        scale = np.einsum("ij,ij->i", e1, e1) + np.einsum("ij,ij->i", e2, e2)
        return av, scale
    poly, nxt, first = _corner_topology(off)
    if idx.size == 0:
        return np.zeros((M, 3)), np.zeros(M)
    q = pts[idx] - pts[idx[first]]        # relative to the first corner
    cr = _cross(q, q[nxt])
    av = 0.5 * _bincount3(poly, cr, M)
    scale = np.bincount(poly, weights=np.einsum("ij,ij->i", q, q), minlength=M)
    return av, scale


def fan_triangles(poly_offsets, poly_indices):
    """Fan triangulation of polygons (``v0, vk, vk+1``).

    Returns
    -------
    tris : (T,3) int64
        Point indices.
    tri_poly : (T,) int64
        Polygon of each triangle.
    """
    off = np.asarray(poly_offsets, np.int64)
    idx = np.asarray(poly_indices, np.int64)
    poly, _, first = _corner_topology(off)
    counts = np.diff(off)
    # corner k (not the first, not the last) of a polygon starts a triangle
    pos = np.arange(idx.size, dtype=np.int64) - off[:-1][poly] if idx.size else \
        np.zeros(0, np.int64)
    sel = (pos >= 1) & (pos <= counts[poly] - 2)
    k = np.flatnonzero(sel)
    tris = np.stack([idx[first[k]], idx[k], idx[k + 1]], axis=1) if k.size else \
        np.zeros((0, 3), np.int64)
    return tris, poly[k]


def polygon_edges(point_id, poly_offsets, poly_indices):
    """Undirected edges of every polygon after welding.

    Parameters
    ----------
    point_id : (P,) int
        Welded id per point (e.g. from :func:`weld_vertices`).
    poly_offsets, poly_indices : CSR polygons.

    Returns
    -------
    key : (E,) int64
        Packed edge key ``lo * P + hi`` of the welded end ids (lo < hi);
        edges collapsed by welding are dropped.
    poly : (E,) int64
        Polygon of each edge.
    """
    pid = np.asarray(point_id, np.int64)
    off = np.asarray(poly_offsets, np.int64)
    idx = np.asarray(poly_indices, np.int64)
    poly, nxt, _ = _corner_topology(off)
    a = pid[idx]
    b = pid[idx[nxt]] if idx.size else a
    keep = a != b
    a, b, poly = a[keep], b[keep], poly[keep]
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    return lo * np.int64(max(pid.size, 1)) + hi, poly


def adjacent_polygon_pairs(point_id, poly_offsets, poly_indices):
    """Pairs of polygons sharing an edge (after welding).

    Polygons that share only a corner are not adjacent. Edges shared by more
    than two polygons (non-manifold) connect all of them pairwise.

    Returns
    -------
    (E,2) int64
        Unique pairs ``(i, j)``, ``i < j``, sorted.
    """
    key, poly = polygon_edges(point_id, poly_offsets, poly_indices)
    M = int(np.asarray(poly_offsets).size - 1)
    if key.size < 2:
        return np.zeros((0, 2), np.int64)
    order = np.argsort(key)
    ks = key[order]
    ps = poly[order]
    head = np.ones(ks.size, bool)
    head[1:] = ks[1:] != ks[:-1]
    starts = np.flatnonzero(head)
    length = np.diff(np.append(starts, ks.size))
    two = starts[length == 2]
    pa = [ps[two]]
    pb = [ps[two + 1]]
    big = np.flatnonzero(length > 2)
    if big.size:
        L = length[big]
        cnt = L * L
        rep = np.repeat(np.arange(big.size), cnt)
        local = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        i = local // L[rep]
        j = local % L[rep]
        m = i < j
        s = starts[big][rep][m]
        pa.append(ps[s + i[m]])
        pb.append(ps[s + j[m]])
    pa = np.concatenate(pa)
    pb = np.concatenate(pb)
    lo = np.minimum(pa, pb)
    hi = np.maximum(pa, pb)
    m = lo != hi
    packed = np.unique(lo[m] * np.int64(max(M, 1)) + hi[m])
    return np.stack([packed // max(M, 1), packed % max(M, 1)], axis=1)


# ----------------------------------------------------------------------------
# projection overlap test
# ----------------------------------------------------------------------------
def _plane_frames(normal):
    """Orthonormal (e1, e2) with (e1, e2, n) right-handed; (G,3) each."""
    n = normal
    ax = np.zeros_like(n)
    k = np.argmin(np.abs(n), axis=1)
    ax[np.arange(n.shape[0]), k] = 1.0
    e1, _ = _unit(_cross(ax, n))
    e2 = _cross(n, e1)
    return e1, e2


def find_projection_overlaps(pos, tris, tri_face, tri_poly, normals,
                             point_id=None, seam=0.0,
                             rows_per_triangle=_ROWS_PER_TRIANGLE):
    """Find faces whose triangles overlap when projected on their view plane.

    Each face's triangles are projected orthographically along its normal
    and cut by horizontal scan lines (jittered, spacing from the face's
    projected area so a triangle meets about ``rows_per_triangle`` lines).
    On every line the triangles' open intervals are sorted by start; two
    consecutive intervals of different polygons that overlap (by more than
    1e-7 of the line spacing plus ``seam``) are an overlap -- with an exact
    sort any
    overlap on a line shows up between consecutive intervals (the fast
    packed sort ranks starts to 2**-22 of the face's width, so overlaps
    narrower than that can hide). Overlaps thinner than the line spacing
    can be missed, and an overlap between fan triangles of one (non-convex)
    polygon is ignored and may hide another on the same line. Overlaps of
    triangles that share a vertex (folds over an edge, fans winding twice
    around a vertex) are found exactly by comparing their angular sectors
    at the vertex. A back-facing triangle counts as overlapping the face's
    first front-facing triangle.

    Parameters
    ----------
    pos : (P,3) float
        Point positions.
    tris : (T,3) int
        Triangles (point indices).
    tri_face : (T,) int
        Face of each triangle, ``0 .. G-1``.
    tri_poly : (T,) int
        Polygon of each triangle.
    normals : (G,3) float
        Unit view normal per face.
    point_id : (P,) int, optional
        Welded id per point: corners with one id count as a shared vertex.
    seam : float
        Intervals must overlap by more than this (world units) to count, so
        the gaps and overlaps of welded seams (about epsilon) are ignored.
    rows_per_triangle : float
        Scan-line density.

    Returns
    -------
    faces : (K,) int64
        Faces with an overlap (sorted).
    pairs : (K,2) int64
        For each, two overlapping polygons.
    """
    G = normals.shape[0]
    T = tris.shape[0]
    empty = (np.zeros(0, np.int64), np.zeros((0, 2), np.int64))
    if T == 0 or G == 0:
        return empty
    tri_face = np.asarray(tri_face, np.int64)
    tri_poly = np.asarray(tri_poly, np.int64)
    e1, e2 = _plane_frames(normals)
    V = pos[tris]                                        # (T,3,3)
    E1 = e1[tri_face]
    E2 = e2[tri_face]
    x = np.einsum("tki,ti->tk", V, E1)                   # (T,3)
    y = np.einsum("tki,ti->tk", V, E2)
    dx1, dy1 = x[:, 1] - x[:, 0], y[:, 1] - y[:, 0]
    dx2, dy2 = x[:, 2] - x[:, 0], y[:, 2] - y[:, 0]
    a2 = dx1 * dy2 - dy1 * dx2
    ext = np.maximum.reduce([np.abs(dx1), np.abs(dy1), np.abs(dx2), np.abs(dy2)])
    tiny = 1e-12 * ext * ext
    out_f, out_p = [], []
    back = np.flatnonzero(a2 < -tiny)
    good = np.flatnonzero(a2 > tiny)
    if back.size:
        partner = np.full(G, -1, np.int64)
        partner[tri_face[good[::-1]]] = tri_poly[good[::-1]]   # first good one
        fb = tri_face[back]
        p1, p2 = partner[fb], tri_poly[back]
        ok = (p1 >= 0) & (p1 != p2)
        out_f.append(fb[ok])
        out_p.append(np.stack([p1[ok], p2[ok]], axis=1))
    if good.size >= 2:
        ids = tris if point_id is None else np.asarray(point_id)[tris]
        fold = _vertex_overlaps(ids[good], tri_face[good], x[good], y[good])
        if fold.size:
            out_f.append(tri_face[good[fold[:, 0]]])
            out_p.append(tri_poly[good[fold]])
    if good.size >= 2:
        x, y, tf, tp = x[good], y[good], tri_face[good], tri_poly[good]
        area_f = np.bincount(tf, weights=0.5 * a2[good], minlength=G)
        n_f = np.bincount(tf, minlength=G)
        h = np.sqrt(area_f / np.maximum(n_f, 1)) / rows_per_triangle
        h = np.where(h > 0, h, 1.0)
        jit = 0.5 + 0.0123456789
        # sort the three vertices of each triangle by y
        o = np.argsort(y, axis=1)
        x = np.take_along_axis(x, o, axis=1)
        y = np.take_along_axis(y, o, axis=1)
        for _ in range(2):           # second pass: coarser lines where needed
            ht = h[tf]
            j0 = np.ceil(y[:, 0] / ht - jit).astype(np.int64)
            j1 = np.floor(y[:, 2] / ht - jit).astype(np.int64)
            cnt = np.maximum(j1 - j0 + 1, 0)
            tot_f = np.bincount(tf, weights=cnt, minlength=G)
            budget = 8.0 * rows_per_triangle * np.maximum(n_f, 1) + 16.0
            over = tot_f > budget
            if not over.any():
                break
            h = np.where(over, h * (tot_f / budget) * 1.01, h)
        fxmin = np.full(G, np.inf)
        fxmax = np.full(G, -np.inf)
        np.minimum.at(fxmin, tf, x.min(axis=1))
        np.maximum.at(fxmax, tf, x.max(axis=1))
        jmin = np.full(G, np.iinfo(np.int64).max, np.int64)
        jmax = np.full(G, np.iinfo(np.int64).min, np.int64)
        np.minimum.at(jmin, tf, j0)
        np.maximum.at(jmax, tf, j1)
        nrow = np.where(jmax >= jmin, jmax - jmin + 1, 0)
        rowbase = np.concatenate([[0], np.cumsum(nrow)[:-1]])
        total = int(cnt.sum())
        if total:
            # per triangle: x(y) on the long edge 0-2 and the short edges
            with np.errstate(divide="ignore", invalid="ignore"):
                s02 = (x[:, 2] - x[:, 0]) / (y[:, 2] - y[:, 0])
                s01 = (x[:, 1] - x[:, 0]) / (y[:, 1] - y[:, 0])
                s12 = (x[:, 2] - x[:, 1]) / (y[:, 2] - y[:, 1])
            rep = np.repeat(np.arange(tf.size), cnt)
            j = j0[rep] + (np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt))
            f = tf[rep]
            hr = h[f]
            yy = (j + jit) * hr
            y0 = y[rep, 0]
            y1 = y[rep, 1]
            with np.errstate(invalid="ignore"):
                xl = x[rep, 0] + (yy - y0) * s02[rep]
                low = yy < y1
                xs = np.where(low, x[rep, 0] + (yy - y0) * s01[rep],
                              x[rep, 1] + (yy - y1) * s12[rep])
            lo = np.minimum(xl, xs)
            hi = np.maximum(xl, xs)
            tol = 1e-7 * hr + float(seam)
            keep = np.isfinite(lo) & np.isfinite(hi) & (hi - lo > tol)
            lo, hi, rep, f, j, tol = lo[keep], hi[keep], rep[keep], f[keep], \
                j[keep], tol[keep]
            row = rowbase[f] + (j - jmin[f])
            # sort by (row, lo): lo ranked to 2**-22 of the face's span
            order = np.lexsort((lo, row)) if row.size < 4096 else \
                _sort_rows(row, lo, f, fxmin, fxmax)
            row, lo, hi, rep, tol = row[order], lo[order], hi[order], \
                rep[order], tol[order]
            same = row[1:] == row[:-1]
            # true intersection test (robust to ties in the packed sort)
            hit = np.flatnonzero(same & (lo[1:] < hi[:-1] - tol[1:])
                                 & (lo[:-1] < hi[1:] - tol[1:])
                                 & (tp[rep[1:]] != tp[rep[:-1]]))
            if hit.size:
                fh = tf[rep[hit]]
                fu, first = np.unique(fh, return_index=True)
                k = hit[first]
                out_f.append(fu)
                out_p.append(np.stack([tp[rep[k]], tp[rep[k + 1]]], axis=1))
    if not out_f:
        return empty
    fa = np.concatenate(out_f)
    pa = np.concatenate(out_p)
    fu, first = np.unique(fa, return_index=True)
    return fu, pa[first]


def _vertex_overlaps(tris, tf, x, y):
    """Pairs of triangles of one face whose projections overlap next to a
    shared vertex (exact up to rounding; covers folds over a shared edge).

    Two triangles sharing a vertex overlap iff their angular sectors at that
    vertex overlap. Sectors are grouped by (vertex, face), sorted by start
    angle and compared with their successor (and the last with the first,
    around the circle).

    Parameters
    ----------
    tris : (T,3) int
        Front-facing triangles (welded point ids), counter-clockwise in
        projection.
    tf : (T,) int
        Face per triangle.
    x, y : (T,3) float
        Projected corner coordinates.

    Returns
    -------
    (K,2) int64
        Triangle index pairs.
    """
    T = tris.shape[0]
    t = np.repeat(np.arange(T), 3)
    # corner k of every triangle: the vertex, its two edge directions
    X = np.stack([x, np.roll(x, -1, axis=1), np.roll(x, -2, axis=1)], axis=2)
    Y = np.stack([y, np.roll(y, -1, axis=1), np.roll(y, -2, axis=1)], axis=2)
    X = X.reshape(-1, 3)
    Y = Y.reshape(-1, 3)
    a1 = _pseudo_angle(X[:, 1] - X[:, 0], Y[:, 1] - Y[:, 0])
    a2 = _pseudo_angle(X[:, 2] - X[:, 0], Y[:, 2] - Y[:, 0])
    width = np.mod(a2 - a1, 4.0)                     # pseudo-angle units, 4 = 2 pi
    vid = tris.ravel()
    fe = np.asarray(tf, np.int64)[t]
    q = np.clip((a1 / 4.0 * (2 ** 30 - 1)).astype(np.int64), 0, 2 ** 30 - 1)
    # sort by (vertex, angle); vertices whose sectors all belong to one face
    # (most of them) are checked directly, the others by (vertex, face)
    if vid.max() < 2 ** 32:
        o = np.argsort((vid << 31) | q)
    else:                                           # pragma: no cover - huge
        o = np.lexsort((q, vid))
    vs, fs = vid[o], fe[o]
    head = np.ones(o.size, bool)
    head[1:] = vs[1:] != vs[:-1]
    g = np.cumsum(head) - 1
    mixed = np.bincount(g, weights=fs != fs[np.flatnonzero(head)][g]) > 0
    one = ~mixed[g]
    pairs = [_sector_hits(g[one], a1[o[one]], width[o[one]], t[o[one]])]
    if not one.all():
        sub = o[~one]
        k = (vid[sub] << 32) | fe[sub] if (vid.max() < 2 ** 31 and fe.max() < 2 ** 32) \
            else None
        o2 = np.argsort(k) if k is not None else np.lexsort((fe[sub], vid[sub]))
        s2 = sub[o2]
        h2 = np.ones(s2.size, bool)
        h2[1:] = (vid[s2][1:] != vid[s2][:-1]) | (fe[s2][1:] != fe[s2][:-1])
        rank = np.cumsum(h2) - 1
        o3 = np.argsort((rank << 31) | q[s2])
        s3 = s2[o3]
        pairs.append(_sector_hits(rank[o3], a1[s3], width[s3], t[s3]))
    return np.concatenate(pairs)


def _sector_hits(g, s0, w0, tt, tol=1e-9):
    """Overlapping sectors within groups (sorted by group, then start).

    Parameters
    ----------
    g : (K,) int
        Group per sector (non-decreasing).
    s0, w0 : (K,) float
        Start and width (pseudo-angle units, 4 = full turn).
    tt : (K,) int
        Triangle of each sector.

    Returns
    -------
    (H,2) int64
        Triangle pairs whose sectors overlap by more than ``tol``.
    """
    same = g[1:] == g[:-1]
    d = np.mod(s0[1:] - s0[:-1], 4.0)                # start of next after this
    hit = same & (d < w0[:-1] - tol) & (tt[1:] != tt[:-1])
    back = np.mod(s0[:-1] - s0[1:], 4.0)             # ties of the packed sort
    hit |= same & (back < w0[1:] - tol) & (tt[1:] != tt[:-1])
    i = np.flatnonzero(hit)
    pairs = [np.stack([tt[i], tt[i + 1]], axis=1)]
    # last sector of each group against the first (around the circle)
    head = np.ones(g.size, bool)
    head[1:] = g[1:] != g[:-1]
    first = np.flatnonzero(head)
    last = np.append(first[1:] - 1, g.size - 1)
    multi = last > first
    f_, l_ = first[multi], last[multi]
    d = np.mod(s0[f_] - s0[l_], 4.0)
    wrap = (d < w0[l_] - tol) & (tt[f_] != tt[l_])
    pairs.append(np.stack([tt[l_[wrap]], tt[f_[wrap]]], axis=1))
    return np.concatenate(pairs).astype(np.int64)


def _pseudo_angle(dx, dy):
    """Monotone stand-in for ``atan2(dy, dx)`` on [0, 4) (4 = full turn)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        p = dy / (np.abs(dx) + np.abs(dy))            # -1 .. 1
    p = np.where(dx >= 0, p, 2.0 - p)               # -1 .. 3, counter-clockwise
    return np.mod(p, 4.0)


def _sort_rows(row, lo, f, fmin, fmax):
    """argsort by (row, lo) with one packed int64 key (fast path).

    ``lo`` is ranked within its face's x range ``[fmin, fmax]`` (per face) on
    2**22 levels; intervals whose starts fall into one level keep an
    arbitrary (deterministic) order, which only matters for overlaps
    narrower than 2**-22 of the face's width.
    """
    span = np.where(fmax > fmin, fmax - fmin, 1.0)
    q = np.clip((lo - fmin[f]) / span[f] * (2 ** 22 - 1), 0, 2 ** 22 - 1)
    q = q.astype(np.int64)
    if int(row.max()) < 2 ** 40:
        return np.argsort((row << 22) | q)
    return np.lexsort((lo, row))


# ----------------------------------------------------------------------------
# clustering
# ----------------------------------------------------------------------------
def cluster_triangles(points, triangles, angle_deg, epsilon, materials=None,
                      keep_materials=False):
    """:func:`cluster_polygons` for a triangle array ``(T,3)``."""
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    off = np.arange(0, 3 * tri.shape[0] + 1, 3, dtype=np.int64)
    return cluster_polygons(points, off, tri.ravel(), angle_deg, epsilon,
                            materials=materials, keep_materials=keep_materials)


class _Segments:
    """Polygons grouped by label: sort once, reduce per group."""

    def __init__(self, lab):
        self.order = np.argsort(lab)
        ls = lab[self.order]
        head = np.ones(ls.size, bool)
        head[1:] = ls[1:] != ls[:-1]
        self.starts = np.flatnonzero(head)
        self.labels = ls[self.starts]
        self.inv = np.empty(lab.size, np.int64)           # group per item
        self.inv[self.order] = np.cumsum(head) - 1
        self.size = self.starts.size

    def first_min(self, values):
        """Item index of the minimum of each group (ties: first in order)."""
        v = values[self.order]
        mins = np.minimum.reduceat(v, self.starts)
        hit = np.flatnonzero(v == np.repeat(mins, np.diff(
            np.append(self.starts, v.size))))
        g = np.searchsorted(self.starts, hit, side="right") - 1
        first = np.ones(hit.size, bool)
        first[1:] = g[1:] != g[:-1]
        return self.order[hit[first]]


def cluster_polygons(points, poly_offsets, poly_indices, angle_deg, epsilon,
                     materials=None, keep_materials=False):
    """Group adjacent, similarly oriented polygons into faces (``htfclust``).

    Parameters
    ----------
    points : (P,3) float
        Point positions (world units). Loose points are allowed.
    poly_offsets : (M+1,) int
        CSR offsets of the polygons into ``poly_indices``.
    poly_indices : (N,) int
        Point indices of the polygons' corners, in winding order.
    angle_deg : float
        The report's ``-w``: adjacent polygons whose normals differ by less
        than this many degrees may share a face; every polygon of a face lies
        within ``min(angle_deg, 89.9)`` degrees of the face's mean normal.
    epsilon : float
        The report's ``-e`` for clustering: weld distance (world units).
    materials : (M,) int, optional
        Material index per polygon.
    keep_materials : bool
        If true, polygons of different materials never share a face (the
        report groups across materials to save maps).

    Returns
    -------
    ClusterResult

    Notes
    -----
    A polygon whose winding is flipped relative to its neighbours has a
    normal about 180 degrees off; it becomes a face of its own (or of its
    flipped neighbours). Faces of one connected mesh can therefore have view
    normals on both sides of the surface: fix the winding first.
    """
    pts = _as_points(points)
    off, idx = _check_csr(poly_offsets, poly_indices, pts.shape[0])
    M = off.size - 1
    w = float(angle_deg)
    if not np.isfinite(w) or w < 0:
        raise ValueError(f"angle_deg must be finite and >= 0, got {angle_deg!r}")
    mat = None
    if materials is not None:
        mat = np.asarray(materials).astype(np.int64).ravel()
        if mat.size != M:
            raise ValueError(f"materials must have one entry per polygon ({M}), "
                             f"got {mat.size}")
    ctx, prep = _prepare(pts, off, idx, w, w, epsilon,
                         mat if keep_materials else None)
    stats, degenerate, pa, pb = ctx.stats, prep["degenerate"], prep["pa"], prep["pb"]
    nd, Mn, sa, sb = prep["nd"], prep["Mn"], ctx.sa, ctx.sb
    av, pnormal, parea = prep["av"], prep["pnormal"], prep["parea"]
    pid = ctx.pid
    if Mn:
        lab = connected_components(Mn, sa, sb)
        lab, _ = _enforce(ctx, lab, check_overlap=False)   # normal bound
        lab = _merge_pass(ctx, lab)                        # undo over-splitting
        lab, changed = _enforce(ctx, lab, check_overlap=True)  # projectable
        if changed.any():                                  # tidy overlap splits
            lab = _merge_pass(ctx, lab, allowed=changed, check_overlap=True)
    else:
        lab = np.zeros(0, np.int64)

    # ---- degenerate polygons join a neighbour ---------------------------
    face_g = np.full(M, -1, np.int64)
    face_g[nd] = nd[lab]                      # label = lowest polygon index
    deg = np.flatnonzero(degenerate)
    if deg.size:
        dm = degenerate[pa] | degenerate[pb]
        qa, qb = pa[dm], pb[dm]
        for _ in range(256):
            ua = face_g[qa] < 0
            ub = face_g[qb] < 0
            src = np.concatenate([qb[ua & ~ub], qa[ub & ~ua]])
            dst = np.concatenate([qa[ua & ~ub], qb[ub & ~ua]])
            if dst.size == 0:
                break
            # the labelled neighbour with the lowest polygon index wins
            order = np.lexsort((src, dst))
            dst_s = dst[order]
            head = np.ones(dst_s.size, bool)
            head[1:] = dst_s[1:] != dst_s[:-1]
            face_g[dst_s[head]] = face_g[src[order][head]]
        rest = np.flatnonzero(face_g < 0)
        if rest.size:
            tmp = np.full(M, -1, np.int64)
            tmp[rest] = np.arange(rest.size)
            em = (face_g[qa] < 0) & (face_g[qb] < 0)
            cl = connected_components(rest.size, tmp[qa[em]], tmp[qb[em]])
            face_g[rest] = rest[cl]
    # ---- number faces by lowest polygon index ---------------------------
    uniq, inv = np.unique(face_g, return_inverse=True)
    F = uniq.size
    low = np.full(F, M, np.int64)
    np.minimum.at(low, inv, np.arange(M))       # a joined degenerate may be lower
    rank = np.empty(F, np.int64)
    rank[np.argsort(low)] = np.arange(F)
    face = rank[inv]
    S = _bincount3(face, av, F)
    fn, _ = _unit(S)
    farea = np.bincount(face, weights=parea, minlength=F)
    dots = np.einsum("ij,ij->i", pnormal, fn[face])
    crs = np.linalg.norm(_cross(pnormal, fn[face]), axis=1)
    ang = np.degrees(np.arctan2(crs, dots))             # accurate near 0
    ang[degenerate] = 0.0
    maxang = np.zeros(F)
    np.maximum.at(maxang, face, ang)
    return ClusterResult(face=face.astype(np.int64), n_faces=int(F),
                         degenerate=deg.astype(np.int64), normal=fn, area=farea,
                         max_angle_deg=maxang, point_id=pid,
                         poly_normal=pnormal, poly_area=parea, stats=stats)


def _prepare(pts, off, idx, neighbour_deg, bound_deg, epsilon, mat=None):
    """The shared set-up of clustering and merging: welded points, polygon
    normals and areas, "angle < neighbour_deg" edges between non-degenerate
    polygons (of one material when ``mat`` is given) and the :class:`_Context`
    for a normal bound of ``bound_deg``."""
    M = off.size - 1
    cos_sim = np.cos(np.radians(neighbour_deg))     # neighbour rule: dot > cos w
    bound = min(bound_deg, MAX_BOUND_DEG)
    cos_b = np.cos(np.radians(bound)) - 1e-12        # face rule: dot >= cos b
    bin_size = np.radians(bound) / np.sqrt(2.0) * (1.0 - 1e-9)
    stats = dict(rounds=0, bound_splits=0, overlap_splits=0, merges=0,
                 fallback_faces=0)

    pid = weld_vertices(pts, epsilon)
    with np.errstate(invalid="ignore", over="ignore"):
        av, scale = _area_vectors(pts, off, idx)
    pnormal, parea = _unit(av)
    counts = np.diff(off)
    with np.errstate(invalid="ignore", over="ignore"):
        degenerate = ~((parea * parea > _DEGENERATE_REL * scale * scale)
                       & np.isfinite(parea) & (counts >= 3))
    pnormal[degenerate] = 0.0
    parea = np.where(degenerate, 0.0, parea)
    av = np.where(degenerate[:, None], 0.0, av)

    pairs = adjacent_polygon_pairs(pid, off, idx)
    if mat is not None and pairs.size:
        pairs = pairs[mat[pairs[:, 0]] == mat[pairs[:, 1]]]
    pa, pb = pairs[:, 0], pairs[:, 1]

    # ---- non-degenerate polygons, compact numbering ---------------------
    nd = np.flatnonzero(~degenerate)
    Mn = nd.size
    loc = np.full(M, -1, np.int64)
    loc[nd] = np.arange(Mn)
    n = pnormal[nd]
    A = parea[nd]
    AV = av[nd]
    both = (~degenerate[pa]) & (~degenerate[pb])
    sa, sb = loc[pa[both]], loc[pb[both]]
    sim = np.einsum("ij,ij->i", n[sa], n[sb]) > cos_sim
    sa, sb = sa[sim], sb[sim]

    # fan triangles for the overlap test (real positions, welded vertex ids)
    tris, tri_poly = fan_triangles(off, idx)
    keep_t = ~degenerate[tri_poly]
    ctx = _Context(n=n, A=A, AV=AV, sa=sa, sb=sb, cos_b=cos_b,
                   bin_size=bin_size,
                   cos_wide=np.cos(np.radians(min(_WIDE * bound, 180.0))),
                   tris=tris[keep_t], tri_loc=loc[tri_poly[keep_t]],
                   pos=pts, pid=pid, seam=2.0 * float(epsilon),
                   centroid=lambda: _poly_centroids(pts, off, idx, nd),
                   stats=stats)
    return ctx, dict(degenerate=degenerate, pa=pa, pb=pb, nd=nd, Mn=Mn, av=av,
                     pnormal=pnormal, parea=parea)


def merge_small_faces(points, poly_offsets, poly_indices, face, small, angle_deg,
                      epsilon, groups=None, rounds=3):
    """Let small faces join their neighbours (charts of small faces).

    Faces whose maps would cost many texels for their area (narrower than a
    couple of texels: a strip of a column, a facet of a turned baluster) join
    the adjacent face of most similar normal, many at once, while the merged
    face keeps every polygon within ``angle_deg`` of its mean normal and
    projects without overlap (the two guarantees of :func:`cluster_polygons`,
    with a looser bound).  Faces that are not small take part only as targets
    of a small neighbour; which faces are small is asked again after each
    round.

    Parameters
    ----------
    points : (P,3) float
    poly_offsets, poly_indices : CSR polygons (as :func:`cluster_polygons`)
    face : (M,) int
        Face index per polygon (0..F-1).
    small : callable
        ``small(face) -> (F,) bool`` for a face labelling (M,) numbered 0..F-1.
    angle_deg : float
        Normal bound of merged faces (capped at :data:`MAX_BOUND_DEG`).
    epsilon : float
        Weld distance.
    groups : (M,) int, optional
        Polygons of different groups (objects) never share a face.
    rounds : int
        Merge passes at most.

    Returns
    -------
    (M,) int64
        New face index per polygon, numbered by lowest polygon index.
    """
    pts = _as_points(points)
    off, idx = _check_csr(poly_offsets, poly_indices, pts.shape[0])
    face = _relabel_faces(np.asarray(face, np.int64).ravel())
    M = off.size - 1
    if M == 0:
        return face
    w = float(angle_deg)
    ctx = prep = None
    for _ in range(int(rounds)):
        want = np.asarray(small(face), bool).ravel()
        if not want.any():
            break
        if ctx is None:
            ctx, prep = _prepare(pts, off, idx, min(2.0 * w, 179.0), w, epsilon,
                                 None if groups is None else np.asarray(groups, np.int64))
            nd = prep["nd"]
            if not prep["Mn"]:
                break
        f_nd = face[nd]
        first = np.full(int(face.max()) + 1, prep["Mn"], np.int64)
        np.minimum.at(first, f_nd, np.arange(prep["Mn"]))
        lab = first[f_nd]                               # lowest polygon of the face
        merges = ctx.stats["merges"]
        lab = _merge_pass(ctx, lab, allowed=want[f_nd], check_overlap=True, spread=False)
        if ctx.stats["merges"] == merges:
            break
        # every old face follows its non-degenerate polygons (degenerate ones with it)
        new_of_face = np.arange(int(face.max()) + 1, dtype=np.int64) + M
        new_of_face[f_nd] = nd[lab]
        face = _relabel_faces(new_of_face[face])
    return face


def _relabel_faces(labels):
    """Face numbers 0..F-1 in the order of each face's lowest polygon index."""
    labels = np.asarray(labels, np.int64)
    uniq, inv = np.unique(labels, return_inverse=True)
    low = np.full(uniq.size, labels.size, np.int64)
    np.minimum.at(low, inv.reshape(-1), np.arange(labels.size))
    rank = np.empty(uniq.size, np.int64)
    rank[np.argsort(low, kind="stable")] = np.arange(uniq.size)
    return rank[inv.reshape(-1)]


@dataclass
class _Context:
    """Per-call arrays shared by the clustering stages (non-degenerate polys)."""

    n: np.ndarray          # (Mn,3) unit normals
    A: np.ndarray          # (Mn,) areas
    AV: np.ndarray         # (Mn,3) area vectors
    sa: np.ndarray         # (E,) "angle < w" edges
    sb: np.ndarray
    cos_b: float           # bound: dot >= cos_b
    cos_wide: float        # faces wider than this are binned, others bisected
    bin_size: float        # normal-space bin side (radians)
    tris: np.ndarray       # (T,3) fan triangles (point indices)
    tri_loc: np.ndarray    # (T,) polygon of each triangle
    pos: np.ndarray        # (P,3) points
    pid: np.ndarray        # (P,) welded point ids
    seam: float            # overlap tolerance at welded seams (2 epsilon)
    centroid: object       # () -> (Mn,3) polygon centroids, lazy
    stats: dict
    _cen: np.ndarray = None

    def centroids(self):
        if self._cen is None:
            self._cen = self.centroid()
        return self._cen


def _enforce(ctx, lab, check_overlap):
    """Split faces until every face meets the normal bound (and, with
    ``check_overlap``, projects without overlap).

    Parameters
    ----------
    lab : (Mn,) int64
        Face label per polygon (lowest polygon index of its face).

    Returns
    -------
    lab : (Mn,) int64
        Refined labels (every face a connected part of an input face).
    changed : (Mn,) bool
        Polygons whose face was split.
    """
    n, A, AV, sa, sb, cos_b = ctx.n, ctx.A, ctx.AV, ctx.sa, ctx.sb, ctx.cos_b
    stats = ctx.stats
    Mn = lab.size
    lab = lab.copy()
    ntri = np.bincount(ctx.tri_loc, minlength=Mn)
    verified = np.zeros(Mn, bool)                     # indexed by label
    intra = lab[sa] == lab[sb]
    sa, sb = sa[intra], sb[intra]                     # edges inside faces
    changed = np.zeros(Mn, bool)                      # polygons re-split
    rounds = 0
    while True:
        act = np.flatnonzero(~verified[lab])
        if act.size == 0:
            break
        rounds += 1
        seg = _Segments(lab[act])
        fi = seg.inv
        G = seg.size
        S = _bincount3(fi, AV[act], G)
        m, L = _unit(S)
        area_f = np.bincount(fi, weights=A[act], minlength=G)
        d = np.einsum("ij,ij->i", n[act], m[fi])
        viol = d < cos_b
        nviol = np.bincount(fi, weights=viol, minlength=G)
        weak = ~(L > 1e-9 * area_f)
        bad = (nviol > 0) | weak
        ov = np.zeros(0, np.int64)
        ov_pair = np.zeros((0, 2), np.int64)
        if check_overlap:
            tcount = np.bincount(fi, weights=ntri[act], minlength=G)
            chk = np.flatnonzero(~bad & (tcount >= 2))
            if chk.size:
                gsel = np.full(Mn, -1, np.int64)
                gsel[seg.labels[chk]] = np.arange(chk.size)
                tg = gsel[lab[ctx.tri_loc]]
                tsel = np.flatnonzero(tg >= 0)
                fidx, ov_pair = find_projection_overlaps(
                    ctx.pos, ctx.tris[tsel], tg[tsel], ctx.tri_loc[tsel], m[chk],
                    point_id=ctx.pid, seam=ctx.seam)
                ov = chk[fidx]
        okg = ~bad
        okg[ov] = False
        verified[seg.labels[okg]] = True
        if not (bad.any() or ov.size):
            continue
        if rounds > _MAX_ROUNDS:                      # safety net
            sel = act[bad[fi] | np.isin(fi, ov)]
            lab[sel] = sel
            verified[sel] = True
            stats["fallback_faces"] += int(bad.sum() + ov.size)
            continue
        grp = np.zeros(Mn, np.int64)
        # ---- bound splits: peel outliers, bisect or bin in normal space --
        if bad.any():
            stats["bound_splits"] += int(bad.sum())
            frac = np.bincount(fi, weights=A[act] * viol, minlength=G) / \
                np.where(area_f > 0, area_f, 1.0)
            peel = bad & (frac <= _PEEL_FRACTION) & ~weak & (rounds <= _PEEL_ROUNDS)
            pe = peel[fi]
            grp[act[pe]] = viol[pe]
            bis = bad & ~peel
            if bis.any():
                dmin = np.ones(G)
                np.minimum.at(dmin, fi, d)
                wide = bis & ((dmin < ctx.cos_wide) | weak)
                bi = np.flatnonzero((bis & ~wide)[fi])
                if bi.size:
                    grp[act[bi]] = _bisect_normals(n[act[bi]], d[bi], fi[bi])
                bw = np.flatnonzero(wide[fi])
                if bw.size:
                    grp[act[bw]] = 2 + _normal_bins(n[act[bw]], m[fi[bw]],
                                                    ctx.bin_size)
        # ---- overlap splits: plane bisecting two polygons' centroids -----
        if ov.size:
            stats["overlap_splits"] += int(ov.size)
            cen = ctx.centroids()
            c1 = np.zeros((G, 3))
            c2 = np.zeros((G, 3))
            c1[ov] = cen[ov_pair[:, 0]]
            c2[ov] = cen[ov_pair[:, 1]]
            dd = c2[ov] - c1[ov]
            sz = np.sqrt(np.einsum("ij,ij->i", dd, dd))
            ref = np.abs(c1[ov]).max(axis=1) + np.abs(c2[ov]).max(axis=1) + 1e-300
            iso = np.full(G, -1, np.int64)
            iso[ov] = np.where(sz <= 1e-9 * ref, ov_pair[:, 1], -1)
            ino = np.zeros(G, bool)
            ino[ov] = True
            sel = np.flatnonzero(ino[fi])
            g = fi[sel]
            p = act[sel]
            side = np.einsum("ij,ij->i", cen[p] - 0.5 * (c1[g] + c2[g]),
                             c2[g] - c1[g]) > 0
            grp[p] = np.where(iso[g] >= 0, p == iso[g], side)
        # ---- re-split into connected components --------------------------
        todo = np.zeros(Mn, bool)
        todo[seg.labels[bad]] = True
        todo[seg.labels[ov]] = True
        nodes = np.flatnonzero(todo[lab])
        em = todo[lab[sa]] & (grp[sa] == grp[sb])
        sa, sb = sa[em], sb[em]
        tmp = np.full(Mn, -1, np.int64)
        tmp[nodes] = np.arange(nodes.size)
        sub = connected_components(nodes.size, tmp[sa], tmp[sb])
        lab[nodes] = nodes[sub]
        changed[nodes] = True
    stats["rounds"] += rounds
    return lab, changed


def _bisect_normals(nrm, d, grp):
    """Split groups of normals in two, between their two most different ones.

    Seed 1 is the normal farthest from the group's mean (``d`` is its dot
    with the mean), seed 2 the normal farthest from seed 1; every normal
    joins the more similar seed (ties: seed 1).

    Parameters
    ----------
    nrm : (K,3) float
        Unit normals.
    d : (K,) float
        Dot of each normal with its group's mean normal.
    grp : (K,) int
        Group of each normal.

    Returns
    -------
    (K,) int64
        0 or 1 per normal; both occur in every group with two distinct normals.
    """
    seg = _Segments(grp)
    s1 = seg.first_min(d)
    d1 = np.einsum("ij,ij->i", nrm, nrm[s1][seg.inv])
    s2 = seg.first_min(d1)
    d2 = np.einsum("ij,ij->i", nrm, nrm[s2][seg.inv])
    return (d2 > d1).astype(np.int64)


def _normal_bins(nrm, mean, s):
    """Bin id per unit normal; every bin spans at most ``s*sqrt(2)`` radians.

    Normals within 60 degrees of ``mean`` (one per normal) are binned on a
    gnomonic grid tangent at ``mean`` with a cell centred on it; the others
    on a cube map (gnomonic per axis). Gnomonic projection only stretches,
    so a cell of side ``s`` contains directions at most its diagonal apart.

    Parameters
    ----------
    nrm, mean : (K,3) float
    s : float
        Cell side (radians of tangent-plane distance), > 0.

    Returns
    -------
    (K,) int64, >= 0
    """
    s = max(float(s), 1e-9)
    H = int(np.ceil(2.0 / s)) + 2
    B = 2 * H + 1
    e1, e2 = _plane_frames(mean)
    dm = np.einsum("ij,ij->i", nrm, mean)
    local = dm > 0.5
    safe = np.where(local, dm, 1.0)
    gx = np.floor(np.einsum("ij,ij->i", nrm, e1) / safe / s + 0.5)
    gy = np.floor(np.einsum("ij,ij->i", nrm, e2) / safe / s + 0.5)
    k = np.argmax(np.abs(nrm), axis=1)
    r = np.arange(nrm.shape[0])
    big = np.abs(nrm[r, k])
    big = np.where(big > 0, big, 1.0)
    u = nrm[r, (k + 1) % 3] / big
    v = nrm[r, (k + 2) % 3] / big
    kind = np.where(local, 0, 1 + 2 * k + (nrm[r, k] > 0))
    gx = np.where(local, gx, np.floor(u / s)).astype(np.int64)
    gy = np.where(local, gy, np.floor(v / s)).astype(np.int64)
    return (kind * B + (gx + H)) * B + (gy + H)


def _poly_centroids(pts, off, idx, nd):
    poly, _, _ = _corner_topology(off)
    M = off.size - 1
    cnt = np.maximum(np.diff(off), 1)
    c = _bincount3(poly, pts[idx], M) / cnt[:, None]
    return c[nd]


def _merge_pass(ctx, lab, allowed=None, check_overlap=False, spread=True):
    """Merge adjacent faces while the normal bound still holds.

    Faces are nodes, "angle < w" edges between them are merge candidates.
    Each round every face picks the candidate whose mean normal is closest
    to its own. A face nobody picked (or only its own pick, as the higher
    index of a mutual pair) joins its pick; all faces joining one target are
    checked together (normal bound over all their polygons: accepted at once
    when every member's normal cone fits, else checked polygon by polygon;
    with ``check_overlap`` also the projection overlap). A star that fails
    falls back to its best single joiner; a pair that fails is not proposed
    again until one of its faces changes. Rounds stop after 24, or after a
    round that merged fewer than 0.05 % of the faces. Without ``check_overlap``
    projectability is checked afterwards by :func:`_enforce`.

    Parameters
    ----------
    lab : (Mn,) int64
        Face label per polygon.
    allowed : (Mn,) bool, optional
        Only pairs touching a face with an allowed polygon are candidates.
    check_overlap : bool
    spread : bool
        A face that merged an allowed face is allowed too (default); False:
        only when it was allowed itself.

    Returns
    -------
    (Mn,) int64
        Labels after merging (lowest polygon index per face).
    """
    Mn = lab.size
    fu, fi = np.unique(lab, return_inverse=True)          # face per polygon
    F = fu.size
    st = _MergeState(ctx, fi, F, check_overlap)
    ok_face = None
    if allowed is not None:
        ok_face = np.zeros(F, bool)
        ok_face[fi[allowed]] = True
    ea, eb = fi[ctx.sa], fi[ctx.sb]
    m = ea != eb                                          # inter-face edges
    ia, ib = ctx.sa[m], ctx.sb[m]
    ea, eb = ea[m], eb[m]
    if ok_face is not None:
        m = ok_face[ea] | ok_face[eb]
        cand = np.unique(np.minimum(ea[m], eb[m]) * np.int64(F)
                         + np.maximum(ea[m], eb[m]))
    else:
        cand = np.unique(np.minimum(ea, eb) * np.int64(F) + np.maximum(ea, eb))
    parent = np.arange(F, dtype=np.int64)
    ar = np.arange(F, dtype=np.int64)
    last_round = False
    for _ in range(_MERGE_ROUNDS):
        if cand.size == 0 or last_round:
            break
        ca, cb = cand // F, cand % F
        score = np.einsum("ij,ij->i", _unit(st.S[ca])[0], _unit(st.S[cb])[0])
        ends = np.concatenate([ca, cb])
        other = np.concatenate([cb, ca])
        q = np.round((1.0 - np.concatenate([score, score])) * 2 ** 23)
        key = ends * np.int64(2 ** 25) + np.clip(q, 0, 2 ** 25 - 1).astype(np.int64)
        order = np.argsort(key)
        e_s = ends[order]
        head = np.ones(e_s.size, bool)
        head[1:] = e_s[1:] != e_s[:-1]
        best = np.full(F, -1, np.int64)
        best[e_s[head]] = other[order][head]
        has = best >= 0
        bt = np.where(has, best, 0)
        inc = np.bincount(best[has], minlength=F)
        mutual = has & (best[bt] == ar)
        joiner = has & ((inc == 0) | (mutual & (inc == 1) & (ar > bt)))
        J = np.flatnonzero(joiner)
        if J.size == 0:
            break
        T = best[J]
        # stage 1: whole stars; stage 2: best single joiner of failed stars
        ok_star, star_of_j, tg1, cos1 = st.check(J, T)
        acc_j = ok_star[star_of_j]
        cos_t = np.ones(F)
        cos_t[tg1[ok_star]] = cos1[ok_star]
        rej = np.zeros(0, np.int64)
        fail = np.flatnonzero(~acc_j)
        if fail.size:
            sc = np.einsum("ij,ij->i", _unit(st.S[J[fail]])[0],
                           _unit(st.S[T[fail]])[0])
            o2 = np.lexsort((J[fail], -sc, T[fail]))
            tf_ = T[fail][o2]
            h2 = np.ones(o2.size, bool)
            h2[1:] = tf_[1:] != tf_[:-1]
            one = fail[o2[h2]]                            # index into J
            ok1, s1, tg2, cos2 = st.check(J[one], T[one])
            cos_t[tg2[ok1]] = cos2[ok1]
            good1 = ok1[s1]
            acc_j[one[good1]] = True
            bad1 = one[~good1]
            rej = np.minimum(J[bad1], T[bad1]) * np.int64(F) + \
                np.maximum(J[bad1], T[bad1])
        acc = np.flatnonzero(acc_j)
        if acc.size == 0 and rej.size == 0:
            break
        if rej.size:
            cand = cand[~np.isin(cand, rej)]
        if acc.size == 0:
            continue
        ctx.stats["merges"] += int(acc.size)
        if acc.size < _MERGE_MIN_FRACTION * F and allowed is None:
            last_round = True                     # diminishing returns
        ma, mb = T[acc], J[acc]
        st.merge(ma, mb, cos_t)
        parent[mb] = ma
        parent = parent[parent]
        st.fi = parent[st.fi]
        # relabel candidates; pairs of faces that grew are proposed again
        touched = np.zeros(F, bool)
        touched[ma] = True
        c_a, c_b = parent[cand // F], parent[cand % F]
        mk = c_a != c_b
        c_a, c_b = c_a[mk], c_b[mk]
        ea, eb = parent[ea], parent[eb]
        m = ea != eb
        ia, ib, ea, eb = ia[m], ib[m], ea[m], eb[m]
        mt = touched[ea] | touched[eb]
        if ok_face is not None:
            if spread:
                np.logical_or.at(ok_face, ma, ok_face[mb])
            mt &= ok_face[ea] | ok_face[eb]
        c_a = np.concatenate([c_a, ea[mt]])
        c_b = np.concatenate([c_b, eb[mt]])
        cand = np.unique(np.minimum(c_a, c_b) * np.int64(F) + np.maximum(c_a, c_b))
    return _relabel_min(st.fi, Mn)


class _MergeState:
    """Faces during merging: area-vector sums and normal cones.

    ``cos_r[f]`` is a lower bound of ``n . mean`` over face f's polygons
    (exact after a polygon-level check, from cone arithmetic otherwise).
    """

    def __init__(self, ctx, fi, F, check_overlap):
        self.ctx = ctx
        self.fi = fi
        self.check_overlap = check_overlap
        self.S = _bincount3(fi, ctx.AV, F)
        mu, _ = _unit(self.S)
        d = np.einsum("ij,ij->i", ctx.n, mu[fi])
        self.cos_r = np.ones(F)
        np.minimum.at(self.cos_r, fi, d)

    def check(self, J, T):
        """Check the merges ``J[k] -> T[k]`` grouped by target.

        Returns
        -------
        ok : (G,) bool
            Whether each merged group (target plus its joiners) satisfies the
            bound (and projects without overlap).
        group_of_j : (len(J),) int64
        targets : (G,) int64
        cos_new : (G,) float64
            Lower bound of ``n . mean`` of each merged group.
        """
        ctx = self.ctx
        F = self.S.shape[0]
        present = np.zeros(F, bool)
        present[T] = True
        targets = np.flatnonzero(present)
        rank = np.cumsum(present) - 1
        g_of_j = rank[T]
        G = targets.size
        mm, _ = _unit(self.S[targets] + _bincount3(g_of_j, self.S[J], G))
        # cone test: angle(member mean, merged mean) + member radius <= bound
        mem = np.concatenate([targets, J])
        gm = np.concatenate([np.arange(G), g_of_j])
        mu, _ = _unit(self.S[mem])
        ca = np.clip(np.einsum("ij,ij->i", mu, mm[gm]), -1.0, 1.0)
        cr = np.clip(self.cos_r[mem], -1.0, 1.0)
        cos_sum = ca * cr - np.sqrt(1 - ca * ca) * np.sqrt(1 - cr * cr)
        cos_sum = np.where((ca > 0) & (cr > 0), cos_sum, -1.0)   # cos(a + r)
        cos_new = np.ones(G)
        np.minimum.at(cos_new, gm, cos_sum)
        ok = cos_new >= ctx.cos_b
        unsure = np.flatnonzero(~ok)
        if unsure.size:                               # polygon-level check
            gsel = np.full(G, -1, np.int64)
            gsel[unsure] = unsure
            gid = np.full(F, -1, np.int64)
            gid[targets[unsure]] = unsure
            js = gsel[g_of_j] >= 0
            gid[J[js]] = g_of_j[js]
            pg = gid[self.fi]
            inp = np.flatnonzero(pg >= 0)
            d = np.einsum("ij,ij->i", ctx.n[inp], mm[pg[inp]])
            dmin = np.ones(G)
            np.minimum.at(dmin, pg[inp], d)
            cos_new[unsure] = dmin[unsure]
            ok[unsure] = dmin[unsure] >= ctx.cos_b
        chk = np.flatnonzero(ok)
        if self.check_overlap and chk.size:
            gsel = np.full(G, -1, np.int64)
            gsel[chk] = np.arange(chk.size)
            gid = np.full(F, -1, np.int64)
            gid[targets[chk]] = np.arange(chk.size)
            js = gsel[g_of_j] >= 0
            gid[J[js]] = gsel[g_of_j[js]]
            tg = gid[self.fi[ctx.tri_loc]]
            tsel = np.flatnonzero(tg >= 0)
            fidx, _ = find_projection_overlaps(
                ctx.pos, ctx.tris[tsel], tg[tsel], ctx.tri_loc[tsel], mm[chk],
                point_id=ctx.pid, seam=ctx.seam)
            ok[chk[fidx]] = False
        return ok, g_of_j, targets, cos_new

    def merge(self, ma, mb, cos_t):
        """Merge faces ``mb`` into ``ma``; ``cos_t`` (F,) new cone per target."""
        np.add.at(self.S, ma, self.S[mb])
        t = np.unique(ma)
        self.cos_r[t] = cos_t[t]


def _relabel_min(fi, Mn):
    """Label of each polygon = lowest polygon index of its face."""
    mins = np.full(int(fi.max()) + 1 if fi.size else 0, Mn, np.int64)
    np.minimum.at(mins, fi, np.arange(Mn))
    return mins[fi]
