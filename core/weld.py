"""Welding points closer than epsilon, and connected components of a graph.

:func:`weld_vertices` gives every point the smallest index of its welded
group (single linkage: transitive); :func:`connected_components` labels the
nodes of an undirected edge list. Plain numpy, no per-point Python loop.
"""
from __future__ import annotations

import numpy as np

from .mesh_csr import as_points

__all__ = ["weld_vertices", "connected_components"]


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
    pts = as_points(points)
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
