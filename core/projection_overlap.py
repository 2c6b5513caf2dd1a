"""Do a face's triangles overlap when projected along its view normal?

:func:`find_projection_overlaps` cuts each face's projected triangles by scan
lines and reports faces (and a pair of their polygons) whose intervals
overlap: the *projectable* guarantee of clustering (:mod:`.cluster`).
"""
from __future__ import annotations

import numpy as np

from .mesh_csr import cross
from .vectors import unit_and_length

__all__ = ["find_projection_overlaps", "plane_frames"]

_ROWS_PER_TRIANGLE = 2.0   # scan lines per triangle in the overlap test


def plane_frames(normal):
    """Orthonormal (e1, e2) with (e1, e2, n) right-handed; (G,3) each."""
    n = normal
    ax = np.zeros_like(n)
    k = np.argmin(np.abs(n), axis=1)
    ax[np.arange(n.shape[0]), k] = 1.0
    e1, _ = unit_and_length(cross(ax, n))
    e2 = cross(n, e1)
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
    e1, e2 = plane_frames(normals)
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
