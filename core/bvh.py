"""A bounding volume hierarchy over triangles, built and traversed with numpy.

A binary SAH BVH built one tree level at a time (deterministic: stable
sorts, ties by index) and traversed breadth first over (ray, node) pairs for
a whole batch of rays, float32 conservative box tests, the exact float64
triangle test of :mod:`.ray_triangle`.  Triangles (T, 3, 3) float64, rays
(R, 3) float64, parameters in units of ``|d|``.  How: ``docs/visibility.md``.
"""

import numpy as np

from .ray_triangle import barycentrics, plucker_data, triangle_hits

__all__ = ["BVH"]

_TINY_DIR = 1e-300
_HUGE_INV = 1e300
_BOX_PAD = 2e-6    # float32 box padding, relative to the scene's extent


def _seg_cum(x, seg, nseg, op, reverse=False):
    """Approximate segmented running min/max of ``x`` (n, 3) along axis 0.

    Adds a per-segment offset so that one global accumulate restarts at every
    segment; the offset costs a few ulps of the scene size, which is harmless
    because the values only feed the SAH cost estimate.
    """
    if reverse:
        x = x[::-1]
        seg = (nseg - 1) - seg[::-1]
    big = 4.0 * (float(np.max(x) - np.min(x)) + 1.0)
    sh = (seg.astype(np.float64) * big)[:, None]
    if op == "min":
        out = np.minimum.accumulate(x - sh, axis=0) + sh
    else:
        out = np.maximum.accumulate(x + sh, axis=0) - sh
    return out[::-1] if reverse else out


def _area(lo, hi):
    e = np.maximum(hi - lo, 0.0)
    return 2.0 * (e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2]
                  + e[..., 2] * e[..., 0])


class BVH:
    """Binary SAH BVH over triangles with batched numpy traversal.

    Parameters
    ----------
    triangles : (T, 3, 3) float64
        Triangle vertices, scene units.
    max_leaf : int
        Most triangles in a leaf.
    chunk : int
        Rays traced per traversal batch (bounds the memory of the pair
        lists, roughly ``chunk * 2 kB`` at peak).
    """

    def __init__(self, triangles, max_leaf=8, chunk=1 << 14, c_trav=1.0):
        tris = np.ascontiguousarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
        self.n_triangles = len(tris)
        self.max_leaf = int(max_leaf)
        self.c_trav = float(c_trav)
        self.chunk = int(chunk)
        if len(tris) == 0:
            self.child = np.zeros(0, np.int64)
            return
        self._build(tris)

    # -- build -------------------------------------------------------------
    def _build(self, tris):
        T = len(tris)
        lo = tris.min(axis=1)
        hi = tris.max(axis=1)
        cen = 0.5 * (lo + hi)
        ext = float(np.max(hi.max(0) - lo.min(0)))
        mag = float(np.max(np.abs(np.concatenate([lo, hi]))))
        pad = 1e-9 * (ext + mag) + 1e-300

        node_lo, node_hi, node_child, node_start, node_count = [], [], [], [], []
        order = []          # triangle ids in leaf order
        n_leaf_tris = 0
        next_id = 1
        # active level: elements grouped by segment, one segment per node
        act = np.arange(T)
        seg = np.zeros(T, np.int64)
        seg_node = np.zeros(1, np.int64)
        while act.size:
            nseg = len(seg_node)
            starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
            counts = np.diff(np.r_[starts, act.size])
            blo = np.minimum.reduceat(lo[act], starts, axis=0)
            bhi = np.maximum.reduceat(hi[act], starts, axis=0)
            clo = np.minimum.reduceat(cen[act], starts, axis=0)
            chi = np.maximum.reduceat(cen[act], starts, axis=0)
            axis = np.argmax(chi - clo, axis=1)
            key = cen[act, axis[seg]]
            srt = np.lexsort((act, key, seg))
            act = act[srt]
            # segments are unchanged by the sort (seg is the primary key)
            L_lo = _seg_cum(lo[act], seg, nseg, "min")
            L_hi = _seg_cum(hi[act], seg, nseg, "max")
            R_lo = _seg_cum(lo[act], seg, nseg, "min", reverse=True)
            R_hi = _seg_cum(hi[act], seg, nseg, "max", reverse=True)
            pos = np.arange(act.size) - starts[seg]          # index in segment
            nl = pos + 1
            nr = counts[seg] - nl
            cost = np.full(act.size, np.inf)
            ok = nr > 0
            okn = np.flatnonzero(ok)
            cost[okn] = (_area(L_lo[okn], L_hi[okn]) * nl[okn]
                         + _area(R_lo[okn + 1], R_hi[okn + 1]) * nr[okn])
            best = np.minimum.reduceat(cost, starts)
            cand = np.flatnonzero(cost == best[seg])
            first_seg, first_at = np.unique(seg[cand], return_index=True)
            split_pos = np.full(nseg, -1, np.int64)
            split_pos[first_seg] = cand[first_at]
            parea = _area(blo, bhi)
            with np.errstate(divide="ignore", invalid="ignore"):
                split_cost = self.c_trav + np.where(parea > 0, best / parea, counts)
            make_leaf = (counts == 1) | ((counts <= self.max_leaf)
                                         & (counts <= split_cost))
            make_leaf |= split_pos < 0
            # record this level's nodes (ids seg_node, in increasing order)
            child = np.full(nseg, -1, np.int64)
            start = np.zeros(nseg, np.int64)
            cnt = np.zeros(nseg, np.int64)
            leaf_idx = np.flatnonzero(make_leaf)
            if leaf_idx.size:
                in_leaf = make_leaf[seg]
                order.append(act[in_leaf])
                c = counts[leaf_idx]
                start[leaf_idx] = n_leaf_tris + np.cumsum(c) - c
                cnt[leaf_idx] = c
                n_leaf_tris += int(c.sum())
            split_idx = np.flatnonzero(~make_leaf)
            child[split_idx] = next_id + 2 * np.arange(split_idx.size)
            next_id += 2 * split_idx.size
            node_lo.append(blo - pad)
            node_hi.append(bhi + pad)
            node_child.append(child)
            node_start.append(start)
            node_count.append(cnt)
            # next level: elements of split nodes, left part / right part
            keep = ~make_leaf[seg]
            sp = split_pos[seg]
            right = np.arange(act.size) > sp
            new_seg_of_split = np.full(nseg, -1, np.int64)
            new_seg_of_split[split_idx] = 2 * np.arange(split_idx.size)
            nseg_new = new_seg_of_split[seg] + right
            act = act[keep]
            seg = nseg_new[keep]
            seg_node = np.arange(2 * split_idx.size)
        self.lo = np.concatenate(node_lo)
        self.hi = np.concatenate(node_hi)
        self.child = np.concatenate(node_child)
        self.leaf_start = np.concatenate(node_start)
        self.leaf_count = np.concatenate(node_count)
        self.is_leaf = self.child < 0
        order = np.concatenate(order)
        self.tri_id = order                      # leaf-order -> input index
        self.tris = tris[order]
        self.data = plucker_data(self.tris)
        N = len(self.child)
        # child boxes of every inner node, float32, rounded outward and
        # padded by BOX_PAD * scene size (see _trace), one row per
        # (axis, lo/hi, child): rows 4 ax + (0, 1) lo, 4 ax + (2, 3) hi
        self.box_pad = _BOX_PAD * (ext + mag)
        blo = np.nextafter((self.lo - self.box_pad).astype(np.float32), np.float32(-np.inf))
        bhi = np.nextafter((self.hi + self.box_pad).astype(np.float32), np.float32(np.inf))
        cb = np.zeros((12, N), np.float32)
        inner = np.flatnonzero(~self.is_leaf)
        c = self.child[inner]
        for ax in range(3):
            cb[4 * ax + 0, inner] = blo[c, ax]
            cb[4 * ax + 1, inner] = blo[c + 1, ax]
            cb[4 * ax + 2, inner] = bhi[c, ax]
            cb[4 * ax + 3, inner] = bhi[c + 1, ax]
        self.cbox = cb
        self.root_lo = self.lo[0] - self.box_pad
        self.root_hi = self.hi[0] + self.box_pad

    @property
    def n_nodes(self):
        return len(self.child)

    # -- traversal ---------------------------------------------------------
    def _leaf_pairs(self, rays, leaves):
        cnt = self.leaf_count[leaves]
        tot = int(cnt.sum())
        rr = np.repeat(rays, cnt)
        base = np.repeat(self.leaf_start[leaves] - (np.cumsum(cnt) - cnt), cnt)
        return rr, base + np.arange(tot)

    def _trace(self, o, d, t0, t1, anyhit):
        R = len(o)
        m = np.cross(o, d)
        on = np.sqrt(np.einsum("ij,ij->i", o, o))
        dn = np.sqrt(np.einsum("ij,ij->i", d, d))
        # clip to the root box in float64: the float32 box tests then work
        # on origins inside the scene, where BOX_PAD covers their rounding
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = np.where(np.abs(d) < _TINY_DIR, _HUGE_INV, 1.0 / d)
            ta = (self.root_lo - o) * inv
            tb = (self.root_hi - o) * inv
        te = np.maximum(t0, np.minimum(ta, tb).max(axis=1))
        tx = np.minimum(t1, np.maximum(ta, tb).min(axis=1))
        live = te <= tx                         # False for NaN too
        te = np.where(live, te, 0.0)
        oc = o + te[:, None] * d
        rd = np.empty((8, R), np.float32)
        rd[0:3] = oc.T
        with np.errstate(divide="ignore", over="ignore"):
            i32 = np.where(np.abs(d) < 1e-30, np.float32(1e30), 1.0 / d)
        rd[3:6] = np.clip(i32, -1e30, 1e30).T
        rd[6] = 0.0
        loc_t1 = np.where(live, t1 - te, -1.0)
        rd[7] = np.nextafter(loc_t1.astype(np.float32), np.float32(np.inf))
        rd[7][~live] = -1.0
        done = np.zeros(R, bool)
        best_t = t1.copy()
        best = np.full(R, -1, np.int64)          # leaf-order triangle index
        alive = np.flatnonzero(live)
        if self.is_leaf[0]:
            fr_r = fr_n = np.zeros(0, np.int64)
            leaf_r, leaf_n = alive, np.zeros(alive.size, np.int64)
        else:
            fr_r, fr_n = alive, np.zeros(alive.size, np.int64)
            leaf_r = leaf_n = np.zeros(0, np.int64)
        child, is_leaf, cbox = self.child, self.is_leaf, self.cbox
        while True:
            if leaf_r.size:
                rr, ti = self._leaf_pairs(leaf_r, leaf_n)
                hit, t, _ = triangle_hits(np.take(self.data, ti, axis=0),
                                          np.take(o, rr, axis=0),
                                          np.take(d, rr, axis=0),
                                          np.take(m, rr, axis=0),
                                          t0[rr], best_t[rr], on[rr], dn[rr])
                if anyhit:
                    done[rr[hit]] = True
                else:
                    self._update_best(rr, ti, hit, t, best, best_t, te, rd)
            if anyhit and fr_r.size:
                k = ~done[fr_r]
                fr_r, fr_n = fr_r[k], fr_n[k]
            if not fr_r.size:
                break
            B = np.take(cbox, fr_n, axis=1)          # (12, P)
            ro = np.take(rd, fr_r, axis=1)           # (8, P)
            P = fr_r.size
            tn = np.broadcast_to(ro[6], (2, P))
            tf = np.broadcast_to(ro[7], (2, P))
            for ax in range(3):
                oa, ia = ro[ax], ro[3 + ax]
                a = (B[4 * ax:4 * ax + 2] - oa) * ia
                b = (B[4 * ax + 2:4 * ax + 4] - oa) * ia
                tn = np.maximum(tn, np.minimum(a, b))
                tf = np.minimum(tf, np.maximum(a, b))
            k, p = np.nonzero(tn <= tf)
            cn = child[fr_n[p]] + k
            cr = fr_r[p]
            lf = is_leaf[cn]
            leaf_r, leaf_n = cr[lf], cn[lf]
            nl = ~lf
            fr_r, fr_n = cr[nl], cn[nl]
        if anyhit:
            return done
        return best_t, best, m

    def _update_best(self, rr, ti, hit, t, best, best_t, te, rd):
        """Fold hits into the per-ray best (t, then lowest input index)."""
        h = np.flatnonzero(hit)
        if not h.size:
            return
        hr, ht, hl = rr[h], t[h], ti[h]
        hid = self.tri_id[hl]
        srt = np.lexsort((hid, ht, hr))
        hr, ht, hl, hid = hr[srt], ht[srt], hl[srt], hid[srt]
        f = np.r_[True, hr[1:] != hr[:-1]]
        hr, ht, hl, hid = hr[f], ht[f], hl[f], hid[f]
        cur = best[hr]
        curid = np.where(cur >= 0, self.tri_id[np.maximum(cur, 0)],
                         np.iinfo(np.int64).max)
        better = (ht < best_t[hr]) | ((ht == best_t[hr]) & (hid < curid))
        hr, ht, hl = hr[better], ht[better], hl[better]
        best_t[hr] = ht
        best[hr] = hl
        rd[7, hr] = np.nextafter((ht - te[hr]).astype(np.float32),
                                 np.float32(np.inf))

    def occluded(self, o, d, t0, t1):
        """Any hit with parameter in ``[t0, t1]`` (closed) per ray.

        Parameters
        ----------
        o, d : (R, 3) float64
        t0, t1 : (R,) float64

        Returns
        -------
        (R,) bool
        """
        R = len(o)
        out = np.zeros(R, bool)
        if self.n_triangles == 0:
            return out
        for a in range(0, R, self.chunk):
            b = min(R, a + self.chunk)
            out[a:b] = self._trace(o[a:b], d[a:b], t0[a:b], t1[a:b], True)
        return out

    def intersect(self, o, d, t0, t1):
        """Closest hit with parameter in ``[t0, t1]``.

        Returns
        -------
        t : (R,) float64, ``inf`` on a miss
        tri : (R,) int64, input triangle index, -1 on a miss
        u, v : (R,) float64, barycentrics of vertices 1 and 2 (0 on a miss)
        """
        R = len(o)
        t = np.full(R, np.inf)
        tri = np.full(R, -1, np.int64)
        u = np.zeros(R)
        v = np.zeros(R)
        if self.n_triangles == 0:
            return t, tri, u, v
        for a in range(0, R, self.chunk):
            b = min(R, a + self.chunk)
            bt, bi, m = self._trace(o[a:b], d[a:b], t0[a:b], t1[a:b], False)
            h = np.flatnonzero(bi >= 0)
            if h.size:
                _, _, s = triangle_hits(self.data[bi[h]], o[a:b][h], d[a:b][h],
                                        m[h], t0[a:b][h], bt[h])
                uu, vv = barycentrics(s)
                t[a + h] = bt[h]
                tri[a + h] = self.tri_id[bi[h]]
                u[a + h] = uu
                v[a + h] = vv
        return t, tri, u, v
