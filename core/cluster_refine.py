"""Refining a face labelling: split until the guarantees hold, merge while they hold.

The stages of :func:`.cluster.cluster_polygons` and
:func:`.cluster.merge_small_faces`, over the non-degenerate polygons of a
:class:`RefineContext`: :func:`enforce` splits faces until every face meets
the normal bound (and, asked, projects without overlap); :func:`merge_pass`
merges adjacent faces while the merged face still does. Labels are (Mn,)
int64: the lowest polygon index of each polygon's face.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh_csr import bincount3
from .vectors import unit_and_length
from .projection_overlap import find_projection_overlaps, plane_frames
from .weld import connected_components

__all__ = ["RefineContext", "enforce", "merge_pass"]

_PEEL_FRACTION = 0.10      # violating area fraction below which outliers are peeled
_PEEL_ROUNDS = 4           # afterwards no peeling (guarantees fast progress)
_MAX_ROUNDS = 200          # safety net: remaining bad faces become single polygons
_MERGE_ROUNDS = 24         # merge pass rounds at most
_MERGE_MIN_FRACTION = 5e-4 # stop merging when a round merges fewer faces


@dataclass
class RefineContext:
    """Per-call arrays shared by the refinement stages (non-degenerate polygons)."""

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

def enforce(ctx, lab, check_overlap):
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
        S = bincount3(fi, AV[act], G)
        m, L = unit_and_length(S)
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
    e1, e2 = plane_frames(mean)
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

def merge_pass(ctx, lab, allowed=None, check_overlap=False, spread=True):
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
    projectability is checked afterwards by :func:`enforce`.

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
        score = np.einsum("ij,ij->i", unit_and_length(st.S[ca])[0],
                          unit_and_length(st.S[cb])[0])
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
            sc = np.einsum("ij,ij->i", unit_and_length(st.S[J[fail]])[0],
                           unit_and_length(st.S[T[fail]])[0])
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
        self.S = bincount3(fi, ctx.AV, F)
        mu, _ = unit_and_length(self.S)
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
        mm, _ = unit_and_length(self.S[targets] + bincount3(g_of_j, self.S[J], G))
        # cone test: angle(member mean, merged mean) + member radius <= bound
        mem = np.concatenate([targets, J])
        gm = np.concatenate([np.arange(G), g_of_j])
        mu, _ = unit_and_length(self.S[mem])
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
