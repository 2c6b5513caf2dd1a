"""Unoccluded form factors to surfaces of several pieces (patches of curved charts).

:func:`surface_factors`: exact for single polygons (``formfactor``), grouped
disks far from the receiver and exact pieces near it for surfaces of several
pieces.

Nothing here imports Blender.
"""

import numpy as np
from .formfactor import polygon_form_factors
from .polygon_arrays import polygon_geometry
from .vectors import tangent_frames

__all__ = ["surface_factors", "FAR_PIECE", "FAR_GROUP"]


def _compact(polys):
    """Padded (p, K, 3) polygons with every vertex equal to the one before it
    moved to the end: (polygons, (p,) vertex counts)."""
    dup = np.zeros(polys.shape[:2], bool)
    dup[:, 1:] = np.all(polys[:, 1:] == polys[:, :-1], axis=2)
    order = np.argsort(dup, axis=1, kind="stable")
    return np.take_along_axis(polys, order[..., None], axis=1), (~dup).sum(axis=1)


#: A piece of a multi-piece surface -- or a group of its pieces of similar
#: normal -- seen from farther than this many of its radii, wholly above the
#: receiver's horizon and from the front of every piece, counts as a disk of its
#: area: ``A cos cos' / (pi d^2 + A)`` (exact on the axis of a disk, about 1 %
#: off elsewhere at this distance), not through its edges.
FAR_PIECE = 4.0
#: The same for a group of pieces (elongated, so it needs more distance).
FAR_GROUP = 6.0
#: Pieces are grouped by normal in bins of about this size (sine of the angle).
_BIN = np.sin(np.radians(20.0))


def _disks(P, N, cen, vec, area, two_sided):
    """(n, p) factors of oriented disks (centre, area vector = area x normal, area)
    from receivers (normals N unit), their distances (n, p), heights above the
    receivers' horizons (n, p) and emitter-side cosines times area (n, p)."""
    D = cen[None] - P[:, None]                                 # receiver -> disk
    d2 = np.einsum("npj,npj->np", D, D)
    up = np.einsum("npj,nj->np", D, N)
    ce = -np.einsum("npj,pj->np", D, vec)
    cf = np.abs(ce) if two_sided else np.maximum(ce, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        F = np.maximum(up, 0.0) * cf / (d2 * (np.pi * d2 + area[None]))
    return np.where(d2 > 0, F, 0.0), np.sqrt(d2), up, ce


def surface_factors(points, normals, surfaces, two_sided=False):
    """(n, M) unoccluded factors to M surfaces given as (p, K, 3) pieces each
    (the sum over the pieces; padded pieces repeat their last vertex).

    Single-piece surfaces are exact (the polygon kernel).  The pieces of a
    surface of several pieces (a patch of a curved chart, cut by its triangles)
    are grouped by normal; a group far from a receiver counts as one disk
    (:data:`FAR_GROUP`), else each of its pieces does (a disk where it is far,
    :data:`FAR_PIECE`, exact near the receiver).  Against the exact sum over
    the pieces (a 57-degree arc of a cylinder cut in 32 quads, random receivers):
    mean error 0.6 %, largest 6 %, the total over the receivers 0.5 %.
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    N = np.asarray(normals, np.float64).reshape(-1, 3)
    F = np.zeros((len(P), len(surfaces)))
    if not surfaces or not len(P):
        return F
    K = max(c.shape[1] for c in surfaces)
    sizes = np.array([len(c) for c in surfaces])
    pieces = np.concatenate([c if c.shape[1] == K else
                             np.concatenate([c, np.repeat(c[:, -1:], K - c.shape[1], axis=1)],
                                            axis=1) for c in surfaces])
    pieces, counts = _compact(pieces)
    if np.all(sizes == 1):
        return polygon_form_factors(P, N, pieces, counts=counts, two_sided=two_sided)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    one = np.flatnonzero(sizes == 1)
    if len(one):
        F[:, one] = polygon_form_factors(P, N, pieces[starts[one]], counts=counts[starts[one]],
                                         two_sided=two_sided)
    Nu = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    sel = np.flatnonzero(np.repeat(sizes > 1, sizes))        # pieces of multi-piece surfaces
    owner = np.repeat(np.arange(len(surfaces)), sizes)[sel]
    pieces, counts = pieces[sel], counts[sel]
    ne, area, cen, rad = polygon_geometry(pieces)
    # groups: the pieces of a surface binned by normal in the surface's frame
    S = len(surfaces)
    V_s = np.stack([np.bincount(owner, area * ne[:, k], minlength=S) for k in range(3)], 1)
    m_s = V_s / np.maximum(np.linalg.norm(V_s, axis=1, keepdims=True), 1e-300)
    t_s, b_s = tangent_frames(m_s)
    qx = np.rint(np.einsum("pj,pj->p", ne, t_s[owner]) / _BIN).astype(np.int64) + 8
    qy = np.rint(np.einsum("pj,pj->p", ne, b_s[owner]) / _BIN).astype(np.int64) + 8
    flip = np.einsum("pj,pj->p", ne, m_s[owner]) < 0
    g, ginv = np.unique((owner * 2 + flip) * 400 + qx * 20 + qy, return_inverse=True)
    ginv = ginv.reshape(-1)
    G = len(g)
    g_area = np.bincount(ginv, area, minlength=G)
    g_cen = np.stack([np.bincount(ginv, area * cen[:, k], minlength=G) for k in range(3)], 1) \
        / np.maximum(g_area, 1e-300)[:, None]
    g_vec = np.stack([np.bincount(ginv, area * ne[:, k], minlength=G) for k in range(3)], 1)
    g_n = g_vec / np.maximum(np.linalg.norm(g_vec, axis=1, keepdims=True), 1e-300)
    g_rad = np.zeros(G)
    np.maximum.at(g_rad, ginv, np.linalg.norm(cen - g_cen[ginv], axis=1) + rad)
    g_cos = np.ones(G)                                       # cos of the group's widest tilt
    np.minimum.at(g_cos, ginv, np.einsum("pj,pj->p", ne, g_n[ginv]))
    g_sin = np.sqrt(np.maximum(0.0, 1.0 - np.clip(g_cos, -1.0, 1.0) ** 2))
    g_sin = np.where(g_cos > 0, g_sin, 2.0)                  # a group wider than 90 degrees
    g_owner = g // 800
    order = np.argsort(ginv, kind="stable")
    gcut = np.searchsorted(ginv[order], np.arange(G + 1))
    step = max(1, (1 << 20) // max(1, G))
    for a in range(0, len(P), step):
        rows = np.arange(a, min(len(P), a + step))
        Fd, d, up, ce = _disks(P[rows], Nu[rows], g_cen, g_vec, g_area, two_sided)
        # a disk stands for its group when far, above the horizon, and every piece
        # faces the receiver (or, two-sided, every piece faces it the same way)
        facing = np.abs(ce) if two_sided else ce
        ok = ((d > FAR_GROUP * g_rad[None]) & (up > g_rad[None])
              & (facing > g_sin[None] * d * np.linalg.norm(g_vec, axis=1)[None]))
        Fd = np.where(ok, Fd, 0.0)
        for k in np.flatnonzero(~ok.all(axis=0)).tolist():   # groups some receivers are near
            r = np.flatnonzero(~ok[:, k])
            mine = order[gcut[k]:gcut[k + 1]]
            Fd[r, k] = _pieces_near(P[rows[r]], N[rows[r]], Nu[rows[r]], pieces[mine],
                                    counts[mine], (ne[mine], area[mine], cen[mine], rad[mine]),
                                    two_sided).sum(axis=1)
        for k in range(G):                                     # groups -> surfaces
            F[rows, g_owner[k]] += Fd[:, k]
    return F


def _pieces_near(P, N, Nu, pieces, counts, geom, two_sided):
    """(n, p) factors of pieces: exact near the receiver, disks far from it."""
    ne, area, cen, rad = geom
    Ff, d, up, _ = _disks(P, Nu, cen, ne * area[:, None], area, two_sided)
    far = (d > FAR_PIECE * rad[None]) & (up > rad[None]) & (counts[None] >= 3)
    near = ~far
    r_any, c_any = np.flatnonzero(near.any(axis=1)), np.flatnonzero(near.any(axis=0))
    Ff = np.where(far, Ff, 0.0)
    if len(r_any) and len(c_any):
        ex = polygon_form_factors(P[r_any], N[r_any], pieces[c_any], counts=counts[c_any],
                                  two_sided=two_sided)
        blk = np.ix_(r_any, c_any)
        Ff[blk] = np.where(near[blk], ex, Ff[blk])
    return Ff
