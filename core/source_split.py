"""First bounce from patches whose reflected light is not uniform (sun and shadow edges).

The solve shoots each patch with one radiance, the mean of its texels'.  Where a
sun patch's edge (or a shadow's) crosses a patch, that spreads the lit part's light
over the whole patch: the lit area grows by up to half a patch on every side, and a
surface beside it (a wall at the foot of a sunlit floor, an arcade facing it) sees
its light from the wrong place -- on a vertical face 0.5 m beside a sunlit floor,
0.5 m patches put its elements 5 % below an exact gather of the same maps, while the
factors themselves were exact to 0.2 % (``docs/bake.md``, "Inter-reflection").

:func:`split_correction` shoots such a patch's first bounce (``radiance0``) again
from its four quadrants (``parts`` x ``parts`` pieces), each with its texels' share of
the patch's power, to every element off its face, and returns the difference from
the uniform shot.  It is a redistribution: it moves light, summed over all
receivers it adds little (+0.07 % of the first bounce in the room above).

Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

from . import radiosity
from .patches import area2_many, clip_polygons
from .texels import run_steps

__all__ = ["split_correction", "split_steps", "SPREAD", "REACH"]

#: A patch is split where a piece's radiance differs from the patch's mean by
#: more than this (relative, Rec. 709 luminance).
SPREAD = 0.1
#: Receivers within this many patch diagonals of a split patch's centre get
#: occluded factors (farther off: unoccluded ones times the solve's visible fraction).
REACH = 4.0
_BIG = 1e12
#: Visible fractions (the solve's factor over the unoccluded one) between these are
#: a partly hidden patch: occluded factors for its quadrants.
VISIBLE = (0.05, 0.95)
#: A split patch is cut into this many parts along each axis (4: no better, docs/bake.md).
PARTS = 2


def split_correction(ind, spread=SPREAD, reach=REACH, parts=PARTS, chunk=32):
    """(Ne, 3) irradiance (W/m^2) to add to the elements' first bounce
    (:func:`split_steps` run to the end)."""
    return run_steps(split_steps(ind, spread, reach, parts, chunk))


def split_steps(ind, spread=SPREAD, reach=REACH, parts=PARTS, chunk=32):
    """Generator of :func:`split_correction`: yields the fraction done after each
    ``chunk`` of split patches, returns the (Ne, 3) irradiance (W/m^2) to add to the
    elements' first bounce.

    Parameters
    ----------
    ind : indirect.Indirect
        Set up (texels, elements, patches, solver and factor pool built).
    spread : float
        Relative luminance spread of a piece that splits a patch.
    reach : float
        Receivers within ``reach`` patch diagonals of the patch's centre get
        occluded factors (so do those that see the patch partly hidden).
    parts : int
        Pieces along each axis of a split patch (2: quadrants).
    chunk : int
        Patches whose receivers are found at once (memory: ``chunk`` x elements).

    Returns
    -------
    (Ne, 3) float64
        ``pi Lbar (sum_q c_q F_q - F)`` summed over the split patches, ``Lbar``
        the patch's mean radiance (W/m^2/sr), ``F`` the occluded analytic factor
        from an element to the patch's polygon, ``F_q`` to its piece q, ``c_q``
        the piece's power share over its area share (per channel); zero where
        nothing is split.
    """
    tx, rc, sv = ind.texels, ind.elements, ind.solver
    Ne, M = len(rc), sv.n_patches
    out = np.zeros((Ne, 3))
    ok = ind.texel_ok & (tx.area > 0)
    idx = np.flatnonzero(ok)
    if not len(idx) or not np.any(tx.radiance0[idx] > 0):
        return out
    p = sv.patch_of[ind.element_of_texel[idx]]
    i, j = tx.i[idx].astype(np.float64), tx.j[idx].astype(np.float64)
    big = np.inf
    lo_i, hi_i = np.full(M, big), np.full(M, -big)
    lo_j, hi_j = np.full(M, big), np.full(M, -big)
    np.minimum.at(lo_i, p, i); np.maximum.at(hi_i, p, i)
    np.minimum.at(lo_j, p, j); np.maximum.at(hi_j, p, j)
    seen = np.isfinite(lo_i)
    n = int(parts)
    nq = n * n
    # split lines: n equal parts of the texels' cells, the outer ones unbounded
    # (the polygon beyond the cells belongs to them)
    lo_i, hi_i = np.where(seen, lo_i, 0.0), np.where(seen, hi_i, 0.0)
    lo_j, hi_j = np.where(seen, lo_j, 0.0), np.where(seen, hi_j, 0.0)
    frac = np.arange(n + 1) / n
    cut_i = lo_i[:, None] - 0.5 + (hi_i - lo_i + 1)[:, None] * frac[None]    # (M,n+1)
    cut_j = lo_j[:, None] - 0.5 + (hi_j - lo_j + 1)[:, None] * frac[None]
    cut_i[:, 0] = cut_j[:, 0] = -_BIG
    cut_i[:, -1] = cut_j[:, -1] = _BIG
    # each texel's share of its cell in each part (a cell across a line: split)
    wa = np.clip(np.minimum(i[:, None] + 0.5, cut_i[p, 1:])
                 - np.maximum(i[:, None] - 0.5, cut_i[p, :-1]), 0.0, 1.0)    # (n_tex,n)
    wb = np.clip(np.minimum(j[:, None] + 0.5, cut_j[p, 1:])
                 - np.maximum(j[:, None] - 0.5, cut_j[p, :-1]), 0.0, 1.0)
    wq = (wb[:, :, None] * wa[:, None, :]).reshape(len(idx), nq)    # part kb * n + ka
    a = tx.area[idx]
    P = tx.radiance0[idx] * a[:, None]                           # (n,3) power / pi
    key = (p[:, None] * nq + np.arange(nq)[None]).ravel()
    Pq = np.stack([np.bincount(key, (wq * P[:, c:c + 1]).ravel(), minlength=nq * M)
                   for c in range(3)], 1).reshape(M, nq, 3)
    Aq = np.bincount(key, (wq * a[:, None]).ravel(), minlength=nq * M).reshape(M, nq)
    Pm, Am = Pq.sum(1), Aq.sum(1)
    luma = radiosity.LUMA
    lum_m = (Pm @ luma) / np.maximum(Am, 1e-300)
    lum_q = (Pq @ luma) / np.maximum(Aq, 1e-300)
    dev = np.where(Aq > 0, np.abs(lum_q / np.maximum(lum_m, 1e-300)[:, None] - 1.0), 0.0)
    full = np.array([len(c) == 1 for c in ind.patch_contours], bool)
    sel = np.flatnonzero((lum_m > 0) & (dev.max(1) > spread) & full
                         & seen & (hi_i > lo_i) & (hi_j > lo_j))
    if not len(sel):
        return out
    # the quadrants of each split patch's polygon, in its face's texel units
    poly = np.asarray(ind.solver_polygons, np.float64)[sel]       # (k,K,3)
    f = _patch_face(ind, sel)
    origin, u, v, h = ind.frames
    rel = poly - origin[f][:, None]
    s = np.einsum("kvd,kd->kv", rel, u[f]) / h[f][:, None]
    t = np.einsum("kvd,kd->kv", rel, v[f]) / h[f][:, None]
    st = np.stack([s, t], -1)                                    # (k,K,2)
    k, K = len(sel), poly.shape[1]
    ka, kb = np.tile(np.arange(n), n), np.repeat(np.arange(n), n)        # (nq,)
    s0, s1 = cut_i[sel][:, ka], cut_i[sel][:, ka + 1]                     # (k,nq)
    t0, t1 = cut_j[sel][:, kb], cut_j[sel][:, kb + 1]
    clip = np.stack([np.stack([s0, t0], -1), np.stack([s1, t0], -1),
                     np.stack([s1, t1], -1), np.stack([s0, t1], -1)], 2)   # (k,nq,4,2) ccw
    Q, cnt = clip_polygons(np.repeat(st, nq, axis=0), np.full(nq * k, K),
                           clip.reshape(nq * k, 4, 2))
    Qa = area2_many(Q, cnt).reshape(k, nq)
    Pa = Qa.sum(1)                                               # the polygon's area
    # power share over area share of each quadrant; a quadrant without polygon
    # area gives its power to the others
    share = Pq[sel] / np.maximum(Pm[sel], 1e-300)[:, None]       # (k,nq,3)
    has = (Qa > 1e-9 * Pa[:, None]) & (cnt.reshape(k, nq) >= 3)
    share = np.where(has[..., None], share, 0.0)
    share /= np.maximum(share.sum(1, keepdims=True), 1e-300)
    c = share * (Pa[:, None] / np.maximum(Qa, 1e-300))[..., None]  # (k,nq,3)
    # quadrants back to world space, padded with their last vertex
    W = Q.shape[1]
    last = np.maximum(cnt - 1, 0)
    pad = np.arange(W)[None] >= cnt[:, None]
    Q = np.where(pad[..., None], Q[np.arange(nq * k), last][:, None], Q)
    fo = np.repeat(f, nq)
    base = np.repeat(poly[:, 0], nq, axis=0)
    ds = Q[..., 0] - np.repeat(st[:, 0, 0], nq)[:, None]
    dt = Q[..., 1] - np.repeat(st[:, 0, 1], nq)[:, None]
    Qw = base[:, None] + h[fo][:, None, None] * (ds[..., None] * u[fo][:, None]
                                                 + dt[..., None] * v[fo][:, None])
    Wk = max(W, K)
    polys = np.empty(((nq + 1) * k, Wk, 3))
    polys[:nq * k, :W] = Qw
    polys[:nq * k, W:] = Qw[:, -1:]
    polys[nq * k:, :K] = poly
    polys[nq * k:, K:] = poly[:, -1:]
    # every element off the patch's face: occluded factors near the patch; farther
    # off the unoccluded difference times the visible fraction of the patch that
    # the solve's own factors give (F / unoccluded F), where it is about 0 or 1;
    # occluded factors where the patch is partly hidden (which part a receiver
    # sees matters there)
    centre = poly.mean(1)
    diag = np.linalg.norm(poly.max(1) - poly.min(1), axis=1)
    rf = rc.face
    Lbar = Pm[sel] / np.maximum(sv.patch_area[sel], 1e-300)[:, None]   # (k,3) radiance
    n_pool = [0]
    for a0 in range(0, k, chunk):
        b0 = min(k, a0 + chunk)
        rows = np.arange(a0, b0)
        nc = b0 - a0
        cq = c[a0:b0] * has[a0:b0, :, None]                            # (c,nq,3)
        parts_ = polys[(nq * rows[:, None] + np.arange(nq)).ravel()]
        Fq = ind.pool.unoccluded(rc.points, rc.normals, parts_).reshape(Ne, nc, nq)
        Fu = Fq.sum(2)                                                 # the whole patch
        Fs = np.asarray(sv.factors_to(sel[a0:b0]), np.float64)           # (Ne,c) the solve's
        vis = np.where(Fu > 0, np.clip(Fs / np.where(Fu > 0, Fu, 1.0), 0.0, 1.0), 0.0)
        dF = np.einsum("erq,rqc->erc", Fq, cq - 1.0) * vis[..., None]  # (Ne,c,3)
        other = rf[:, None] != f[None, a0:b0]
        d2 = ((rc.points[:, None] - centre[None, a0:b0]) ** 2).sum(-1)
        near = other & (d2 <= (reach * diag[None, a0:b0]) ** 2)
        near |= other & (vis > VISIBLE[0]) & (vis < VISIBLE[1])
        dF[~other] = 0.0
        jobs, recv = [], []
        for r in range(nc):
            e = np.flatnonzero(near[:, r])
            if not len(e):
                continue
            recv.append((r, e))
            jobs.extend([(nq * (a0 + r) + q, e) for q in range(nq) if has[a0 + r, q]])
            jobs.append((nq * k + a0 + r, e))
        F = ind.pool.factors(rc.points, rc.normals, polys, jobs) if jobs else []
        n_pool[0] += sum(len(e) for _, e in recv)
        at = 0
        for r, e in recv:
            acc = np.zeros((len(e), 3))
            for q in range(nq):
                if has[a0 + r, q]:
                    acc += F[at][:, None] * c[a0 + r, q][None]
                    at += 1
            dF[e, r] = acc - F[at][:, None]
            at += 1
        out += np.pi * np.einsum("erc,rc->ec", dF, Lbar[a0:b0])
        yield b0 / k
    ind.split_stats = dict(patches=int(k), pool_pairs=int(n_pool[0]))
    return out


def _patch_face(ind, ms):
    """(k,) face of patches ``ms`` (the face of one of their elements)."""
    sv = ind.solver
    first = np.full(sv.n_patches, len(sv.patch_of), np.int64)
    np.minimum.at(first, sv.patch_of, np.arange(len(sv.patch_of)))
    return ind.elements.face[first[np.asarray(ms, np.int64)]]
