"""Polygon meshes as CSR arrays: checks, corner topology, area vectors, triangles, edges.

A mesh is ``points`` (P, 3) float64 and polygons in CSR form: ``poly_offsets``
(M+1,) int64 and ``poly_indices`` (N,) int64, polygon ``m`` using
``poly_indices[poly_offsets[m]:poly_offsets[m + 1]]`` in winding order. Shared
by clustering (:mod:`.cluster`) and views (:mod:`.views`); plain numpy.
"""
from __future__ import annotations

import numpy as np

__all__ = ["as_points", "check_csr", "corner_topology", "cross", "bincount3",
           "polygon_area_vectors", "area_vectors", "fan_triangles", "polygon_edges",
           "adjacent_polygon_pairs"]


def as_points(points):
    """Points as a C-contiguous (P, 3) float64 array (empty input: (0, 3)); ValueError otherwise."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        if pts.size == 0:
            return np.zeros((0, 3), np.float64)
        raise ValueError(f"points must have shape (P,3), got {pts.shape}")
    return np.ascontiguousarray(pts)


def check_csr(poly_offsets, poly_indices, n_points):
    """Checked CSR polygons: (offsets (M+1,) int64, indices (N,) int64).

    Raises ValueError unless the offsets start at 0, never decrease and end at
    ``len(poly_indices)`` and every index is in ``[0, n_points)``.
    """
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


def corner_topology(off):
    """Corner topology of CSR polygons.

    Parameters
    ----------
    off : (M+1,) int64

    Returns
    -------
    poly : (N,) int64
        Polygon of each corner.
    nxt : (N,) int64
        Next corner of the same polygon (the last corner wraps to the first).
    first : (N,) int64
        First corner of each corner's polygon.
    """
    counts = np.diff(off)
    n = int(off[-1])
    poly = np.repeat(np.arange(counts.size, dtype=np.int64), counts)
    nxt = np.arange(1, n + 1, dtype=np.int64)
    has = counts > 0
    nxt[off[1:][has] - 1] = off[:-1][has]
    first = off[:-1][poly] if n else np.zeros(0, np.int64)
    return poly, nxt, first


def cross(a, b):
    """Cross product of (..., 3) arrays (broadcast), float64."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.float64)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def bincount3(idx, w, n):
    """Per-bin sums of 3-vectors: (n, 3) float64 from idx (K,) and w (K, 3)."""
    return np.stack([np.bincount(idx, weights=w[:, k], minlength=n)
                     for k in range(3)], axis=1)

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
    pts = as_points(points)
    off, idx = check_csr(poly_offsets, poly_indices, pts.shape[0])
    return area_vectors(pts, off, idx)[0]


def area_vectors(pts, off, idx):
    """:func:`polygon_area_vectors` of checked input, with a size scale.

    Returns
    -------
    av : (M, 3) float64
        Area vectors.
    scale : (M,) float64
        Sum of the squared corner distances from the first corner (squared
        world units): what "zero area" is measured against.
    """
    M = off.size - 1
    if idx.size == 3 * M and M and np.all(np.diff(off) == 3):   # triangles
        V = pts[idx.reshape(M, 3)]
        e1 = V[:, 1] - V[:, 0]
        e2 = V[:, 2] - V[:, 0]
        av = 0.5 * cross(e1, e2)
        scale = np.einsum("ij,ij->i", e1, e1) + np.einsum("ij,ij->i", e2, e2)
        return av, scale
    poly, nxt, first = corner_topology(off)
    if idx.size == 0:
        return np.zeros((M, 3)), np.zeros(M)
    q = pts[idx] - pts[idx[first]]        # relative to the first corner
    cr = cross(q, q[nxt])
    av = 0.5 * bincount3(poly, cr, M)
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
    poly, _, first = corner_topology(off)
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
    poly, nxt, _ = corner_topology(off)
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
