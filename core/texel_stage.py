"""The texel stage of the indirect pass: every texel's indirect irradiance after the solve.

Each texel starts from the bilinear interpolation of the elements around it
(:func:`interpolated`); :func:`texel_steps` then gathers exactly from the few
patches whose light the interpolation may get wrong (near patches, and where the
corner elements disagree), within a per-texel budget; texels partly inside closed
geometry take the light of their visible part.  Functions of a solved
:class:`.indirect.Indirect` (``ind``); its :meth:`~.indirect.Indirect.texel_steps`
runs them.  Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

from . import packed_keys
from . import radiosity
from . import cover
from . import executors
from . import texels as texels_mod
from .element_grid import bracket

__all__ = ["texel_steps", "interpolated", "CORRECT", "FLOOR", "NEAR_PATCHES",
           "EDGE_PATCHES"]

#: The texel stage corrects a texel for a patch whose light the interpolation may
#: get wrong by more than this fraction of the texel's indirect irradiance (of
#: ``FLOOR`` x the mean over the scene, in the dark).
CORRECT = 0.02
FLOOR = 0.05
#: Patches near a texel corrected at most (the largest possible errors first).
NEAR_PATCHES = 8
#: Patches corrected at most where a texel's elements disagree.
EDGE_PATCHES = 24


def _pair_union(pairs, n):
    """The distinct (texel, patch) pairs of ``pairs`` (a list of (texels, patches)
    arrays, emptied here so that each is freed once copied), as int32
    ``(patches, texels)`` sorted by patch, then texel; ``n`` the number of texels.
    About 17 bytes a pair at the peak: the pairs run to tens of millions."""
    total = sum(len(t) for t, _ in pairs)
    key = np.empty(total, np.int64)
    a = 0
    while pairs:
        t, m = pairs.pop(0)
        k = key[a:a + len(t)]
        k[:] = m
        k *= n
        k += t
        a += len(t)
        del t, m, k
    key.sort()
    keep = np.ones(total, bool)
    np.not_equal(key[1:], key[:-1], out=keep[1:])
    count = int(keep.sum())
    pm = np.empty(count, np.int32)
    pt = np.empty(count, np.int32)
    step, at = 1 << 22, 0
    for a in range(0, total, step):
        kk = key[a:a + step][keep[a:a + step]]
        np.floor_divide(kk, n, out=pm[at:at + len(kk)], casting="unsafe")
        np.remainder(kk, n, out=pt[at:at + len(kk)], casting="unsafe")
        at += len(kk)
    return pm, pt


def _corners(ind):
    """(N,4) int32 element index of each texel's four surrounding elements (-1:
    missing) and (N,4) bilinear weights (a one-node axis repeats its node)."""
    tx = ind.texels
    (ou, pu), (ov, pv) = ind.node_axes_u, ind.node_axes_v
    a0, a1, s = bracket(ou, pu, tx.face, tx.i)
    b0, b1, t = bracket(ov, pv, tx.face, tx.j)
    want = packed_keys.pack(tx.face[:, None], np.c_[a0, a1, a0, a1], np.c_[b0, b0, b1, b1])
    idx = packed_keys.find_keys(ind.element_key, want).astype(np.int32)
    wts = np.stack([(1 - s) * (1 - t), s * (1 - t), (1 - s) * t, s * t], 1)
    return idx, wts


def _weights(ind):
    """(N,4) corner elements (-1: missing) and weights renormalized over the
    corners that exist (all zero where none does), and (N,) the weight found;
    kept on ``ind`` (``texel_corners``: made once, 52 bytes a texel)."""
    if ind.texel_corners is not None:
        return ind.texel_corners
    idx, wts = _corners(ind)
    w = np.where(idx >= 0, wts, 0.0)
    del wts
    tot = w.sum(axis=1)
    w = np.where(tot[:, None] > 0, w / np.where(tot > 0, tot, 1.0)[:, None], 0.0)
    ind.texel_corners = idx, w, tot
    return idx, w, tot


def interpolated(ind):
    """(N,3) bilinear interpolation of the elements' irradiance (texels
    without a surrounding element take their own element's)."""
    Ee = ind.element_irradiance()
    idx, w, tot = _weights(ind)
    out = np.empty((len(idx), 3))
    step = 1 << 18                              # (step, 4, 3) corner values at once
    for a in range(0, len(idx), step):
        out[a:a + step] = np.einsum("nk,nkc->nc", w[a:a + step],
                                    Ee[np.maximum(idx[a:a + step], 0)])
    none = tot <= 0
    out[none] = Ee[np.maximum(ind.element_of_texel[none], 0)]
    return out, Ee, tot


def texel_steps(ind, chunk=64):
    """Generator of the texel stage (after the solve): yields the fraction
    done after each batch of patches; the result is :attr:`final_irradiance`
    (N,3).

    Every texel starts from the bilinear interpolation of its elements.  It
    is then corrected exactly, ``pi L_m (F(texel -> m) - F_interp(texel, m))``,
    for the few patches m whose light the interpolation may get wrong by more
    than :data:`CORRECT` of the texel's indirect light: patches close to it
    (junctions, objects standing on a face; at most :data:`NEAR_PATCHES`, the
    most important first) and, where its elements disagree (shadow and
    contact edges), the patches whose factors differ most between them (at
    most :data:`EDGE_PATCHES`).  The cost per texel is bounded, whatever the
    number of patches."""
    tx, sv = ind.texels, ind.solver
    out, Ee, tot = interpolated(ind)
    idx, w, _ = _weights(ind)
    L = sv.shot_radiance
    Lm = L @ radiosity.LUMA
    use = np.flatnonzero(Lm > 0)
    Yt = out @ radiosity.LUMA
    mean = float((Yt * tx.area).sum() / max(tx.area.sum(), 1e-300))
    yield 0.0
    C, cols = _column_matrix(ind, use)       # factor columns: patch use[k] is C[:, cols[k]]
    yield 0.02
    ref = CORRECT * np.maximum(Yt, FLOOR * max(mean, 0.0))
    # an element's own texel keeps what the solve gave it (its factors are the solve's)
    others = np.ones(len(tx), bool)
    others[ind.element_texel] = False
    ref = np.where(others, ref, np.inf)
    pt, pm = yield from texels_mod.within(_near_pairs(ind, np.flatnonzero(others), use, ref),
                                0.02, 0.2)
    et, em = yield from texels_mod.within(_edge_pairs(ind, idx, w, tot, C, cols, use, Lm, ref),
                                          0.2, 0.25)
    ind.refined = int(len(np.unique(et)))
    pairs = [(pt, pm), (et, em)]
    del pt, pm, et, em, Yt, ref, others
    pm, pt = _pair_union(pairs, len(tx))
    executors.trim_memory()        # the pair search's chunks, freed between live ones
    ind.near_pairs = int(len(pt))
    col = np.full(sv.n_patches, -1, np.int64)
    col[use] = cols
    starts = np.flatnonzero(np.r_[True, pm[1:] != pm[:-1]]) if len(pm) else np.zeros(0, int)
    ends = np.r_[starts[1:], len(pm)]
    ms = pm[starts]
    own = np.maximum(ind.element_of_texel, 0)
    # the elements' rows were balanced (`factor_rows.balance_rows`): an exact factor
    # stands in for their share of the lost light too, as their own factors do
    gain = None
    if getattr(ind, "row_gain", None) is not None:
        g = ind.row_gain
        gain = np.where(tot > 0, np.einsum("nk,nk->n", w, g[np.maximum(idx, 0)]), g[own])
    points = cover.receiving_points(tx, np.arange(len(tx)))
    yield 0.25
    for c0 in range(0, len(ms), chunk):
        sl = range(c0, min(len(ms), c0 + chunk))
        jobs = [(int(ms[k]), pt[starts[k]:ends[k]]) for k in sl]
        factors = ind.pool.factors(points, tx.normals, sv.polygons, jobs,
                                    ind.patch_contours)
        for (m, t), F in zip(jobs, factors):
            c = col[m]
            Fi = np.einsum("nk,nk->n", w[t], C[np.maximum(idx[t], 0), c])
            Fi = np.where(tot[t] > 0, Fi, C[own[t], c])
            if gain is not None:
                F = F * gain[t]
            out[t] += np.pi * (F - Fi)[:, None] * L[m]
        yield 0.25 + 0.75 * min(1.0, (c0 + chunk) / max(len(ms), 1))
    ind.final_irradiance = _hidden_points(ind, _partly_buried(ind, np.maximum(out, 0.0)))


def _column_matrix(ind, use):
    """``(C, cols)``: factor columns of patches ``use``, patch ``use[k]`` in column
    ``cols[k]`` of ``C``: the solver's float32 matrix itself when it holds every
    column (the hemicube's: no copy of it), else (Ne, k) float32 columns (the
    solver's cache, the missing ones computed now)."""
    sv = ind.solver
    if (sv.matrix is not None and sv.matrix.dtype == np.float32 and sv.have.all()):
        return sv.matrix, np.asarray(use, np.int64)
    need = [m for m in use.tolist() if not sv.have[m]]
    fresh = dict(zip(need, ind.factor_columns(need))) if need else {}
    out = np.empty((len(ind.elements), len(use)), np.float32)
    for k, m in enumerate(use.tolist()):
        col = sv.column(m)
        out[:, k] = col if col is not None else fresh[m]
    return out, np.arange(len(use))


def _edge_pairs(ind, idx, w, tot, C, cols, use, Lm, ref):
    """(texels, patches) to correct where a texel's elements disagree: per
    such texel the patches whose factors differ most between its corner
    elements, as long as that difference times their radiance exceeds
    ``ref`` (at most :data:`EDGE_PATCHES`).  Candidates are the patches
    that light one of its corner elements most (a patch whose light differs
    much between the corners lights one of them much)."""
    Ee = ind.element_irradiance()
    Ye = Ee @ radiosity.LUMA
    valid = (idx >= 0) & (w > 0)
    uneven = np.empty(len(idx), bool)
    step = 1 << 20                       # (step, 4) corner lumas at a time, not (N, 4, 3)
    for a in range(0, len(idx), step):
        v, Yc = valid[a:a + step], Ye[np.maximum(idx[a:a + step], 0)]
        hi = np.where(v, Yc, -np.inf).max(axis=1)
        lo = np.where(v, Yc, np.inf).min(axis=1)
        any_ = v.any(axis=1)
        hi, lo = np.where(any_, hi, 0.0), np.where(any_, lo, 0.0)
        uneven[a:a + step] = any_ & (hi - lo > ind.refine * 0.5 * (hi + lo))
    uneven |= (tot > 0) & (tot < 1.0 - 1e-9)          # a missing corner: judge it too
    cand = np.flatnonzero(uneven & np.isfinite(ref))
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if not len(cand) or not len(use):
        return empty
    yield 0.0
    L = (np.pi * Lm[use]).astype(np.float32)
    T = min(4 * EDGE_PATCHES, len(use))
    # each element's brightest patches (columns of C), in chunks of elements
    top_e = np.empty((len(C), T), np.int64)
    step = max(1, (1 << 22) // len(use))
    for a in range(0, len(C), step):
        contrib = C[a:a + step][:, cols] * L[None]
        top_e[a:a + step] = (np.argpartition(-contrib, T - 1, axis=1)[:, :T]
                             if T < len(use) else np.arange(len(use)))
    K = min(EDGE_PATCHES, 4 * T)
    pt, pm = [], []
    step = max(1, (1 << 22) // (16 * T))
    for a in range(0, len(cand), step):
        t = cand[a:a + step]
        e = np.maximum(idx[t], 0)                          # (n, 4)
        cm = top_e[e].reshape(len(t), -1)                  # (n, 4T) candidate columns
        F4 = C[e[:, :, None], cols[cm][:, None, :]]        # (n, 4, 4T)
        v = valid[t][:, :, None]
        spread = (np.where(v, F4, -np.inf).max(axis=1)
                  - np.where(v, F4, np.inf).min(axis=1))   # (n, 4T)
        score = spread * L[cm]
        kk = min(K, score.shape[1])
        top = np.argpartition(-score, kk - 1, axis=1)[:, :kk]
        sc = np.take_along_axis(score, top, axis=1)
        r, c = np.nonzero(sc > ref[t][:, None])
        pt.append(t[r].astype(np.int32))
        pm.append(use[cm[r, top[r, c]]].astype(np.int32))
        yield min(1.0, (a + step) / len(cand))
    if not pt:
        return empty
    pt, pm = np.concatenate(pt), np.concatenate(pm)
    n = np.int64(len(ind.texels))
    u = np.unique(pm.astype(np.int64) * n + pt)              # a patch may come twice
    return (u % n).astype(np.int32), (u // n).astype(np.int32)


def _partly_buried(ind, out):
    """Texels partly inside closed geometry get the indirect light of their
    visible surface (`cover.partly_buried`): the hidden part of the cell does
    not count (a render shows no dark line along the foot of a wall)."""
    idx, visible, donor = cover.partly_buried(ind.input, ind.result.side,
                                              ind.texels, ind.tracer,
                                              faces=ind.faces)
    if not len(idx):
        return out
    have = donor >= 0
    n = have.sum(axis=1)
    E = np.einsum("kd,kdc->kc", have.astype(np.float64), out[np.maximum(donor, 0)])
    E = np.where(n[:, None] > 0, E / np.maximum(n, 1)[:, None], out[idx])
    out = out.copy()
    out[idx] = np.where(visible[:, None] > 0, E, 0.0)
    return out


def _hidden_points(ind, out):
    """Texels whose map vertex looks out from inside geometry take the indirect
    light of a neighbour that looks out (`cover.hidden_donors`, found once with
    the texels: ``Texels.donors``)."""
    if ind.texels.donors is None:
        return out
    idx, donor = ind.texels.donors
    if not len(idx):
        return out
    out = out.copy()
    out[idx] = out[donor]
    return out


def _near_pairs(ind, cand, use, ref):
    """(texels, patches) within ``near`` element spacings of each other whose
    light could be off by more than ``ref`` (N,) at the texel: the bound
    ``pi L_m A_m / (pi d^2 + A_m)``, d the distance to the patch's bounding
    sphere (at most :data:`NEAR_PATCHES` per texel, the largest bounds first).
    A patch of a planar face gives the texels of its own face nothing.

    The patches near each element are found first (elements x patches), then
    each texel looks only at its element's."""
    tx, sv, rc = ind.texels, ind.solver, ind.elements
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if not len(use) or not len(cand) or ind.near <= 0:
        return empty
    poly = sv.polygons[use]
    centre = poly.mean(axis=1)
    radius = np.linalg.norm(poly - centre[:, None], axis=2).max(axis=1)
    pface = sv.rc.face[ind.first_element_of(use)]
    own_ok = ~ind.planar[pface]
    Lm = (sv.shot_radiance[use] @ radiosity.LUMA) * np.pi
    Am = sv.patch_area[use]
    h = np.asarray(ind.input.views.texel_size)
    cell_t = ind.stride * h[tx.face]
    gap0 = 0.5 * h[tx.face]                               # closest a texel gets: half a texel
    # per element: the patches that may matter to one of its texels
    e_of = np.maximum(ind.element_of_texel, 0)
    Ne = len(rc)
    r_e = np.zeros(Ne)
    np.maximum.at(r_e, e_of[cand], np.linalg.norm(tx.points[cand] - rc.points[e_of[cand]],
                                                   axis=1))
    ref_e = np.full(Ne, np.inf)
    np.minimum.at(ref_e, e_of[cand], ref[cand])
    cell_e = np.full(Ne, 0.0)
    np.maximum.at(cell_e, e_of[cand], cell_t[cand])
    gap_e = np.full(Ne, np.inf)
    np.minimum.at(gap_e, e_of[cand], gap0[cand])
    lists, owners = [], []
    step = max(1, (1 << 22) // len(use))
    for a in range(0, Ne, step):
        e = np.arange(a, min(Ne, a + step))
        D = np.sqrt(((rc.points[e][:, None, :] - centre[None]) ** 2).sum(axis=2))
        gap = np.maximum(D - radius[None] - r_e[e][:, None], gap_e[e][:, None])
        bound = Lm[None] * Am[None] / (np.pi * gap * gap + Am[None])
        ok = ((D < radius[None] + ind.near * cell_e[e][:, None] + r_e[e][:, None])
              & (bound > ref_e[e][:, None]))
        r, c = np.nonzero(ok)
        owners.append(e[r])
        lists.append(c)
        yield 0.2 * min(1.0, (a + step) / Ne)
    owner = np.concatenate(owners)
    col = np.concatenate(lists)
    starts = np.searchsorted(owner, np.arange(Ne + 1))
    # every texel against its element's list, in chunks of texels
    n = starts[e_of[cand] + 1] - starts[e_of[cand]]
    bounds = np.concatenate([[0], np.cumsum(n)])
    cuts = np.searchsorted(bounds, np.arange(0, bounds[-1] + 1, 1 << 20))
    cuts = np.unique(np.concatenate([cuts, [len(cand)]]))
    pts, pms = [], []
    for c0, c1 in zip(cuts[:-1], cuts[1:]):
        nn = n[c0:c1]
        t = np.repeat(np.arange(c0, c1), nn)
        if not len(t):
            continue
        k = col[np.repeat(starts[e_of[cand[c0:c1]]] - np.concatenate([[0], np.cumsum(nn)[:-1]]),
                          nn) + np.arange(nn.sum())]
        tt = cand[t]
        dv = tx.points[tt] - centre[k]
        d = np.sqrt(np.einsum("ij,ij->i", dv, dv))
        gap = np.maximum(d - radius[k], gap0[tt])
        bound = Lm[k] * Am[k] / (np.pi * gap * gap + Am[k])
        ok = ((d < radius[k] + ind.near * cell_t[tt]) & (bound > ref[tt])
              & (own_ok[k] | (tx.face[tt] != pface[k])))
        pt, pm, pb = tt[ok], use[k[ok]], bound[ok]          # grouped by texel
        # texels with more than NEAR_PATCHES candidates keep the largest bounds
        head = np.r_[0, np.flatnonzero(pt[1:] != pt[:-1]) + 1] if len(pt) else \
            np.zeros(0, np.int64)
        size = np.diff(np.r_[head, len(pt)])
        over = np.repeat(size > NEAR_PATCHES, size)
        keep = ~over
        if over.any():
            sel = np.flatnonzero(over)
            grp = np.repeat(np.arange(len(size)), size)[sel]
            top = np.zeros(len(size))
            np.maximum.at(top, grp, pb[sel])
            # within a texel's group: largest bound first (stable on ties)
            key = grp + (1.0 - 0.5 * pb[sel] / top[grp])
            sel = sel[np.argsort(key, kind="stable")]
            g = np.repeat(np.arange(len(size)), size)[sel]
            hs = np.r_[0, np.flatnonzero(g[1:] != g[:-1]) + 1]
            rank = np.arange(len(sel)) - np.repeat(hs, np.diff(np.r_[hs, len(sel)]))
            keep[sel[rank < NEAR_PATCHES]] = True
        pts.append(pt[keep].astype(np.int32))       # pairs run to tens of millions
        pms.append(pm[keep].astype(np.int32))
        yield 0.2 + 0.8 * c1 / len(cand)
    if not pts:
        return empty
    pt = np.concatenate(pts)
    del pts                                  # one list and its copy at a time
    return pt, np.concatenate(pms)
