"""Surface points of map vertices, for the rows of many faces at once.

Our views are orthographic along the view normal, so the report's ray from
the view point through map vertex ``r_ij`` hits the face where the face's own
triangles, projected into its map's texel grid (`views.project`), contain
``(i, j)``.  Centre sampling of the projected triangles
(`uv_raster.texel_hits`, every face in its own grid window) gives the
containing triangle (ties: the lowest triangle index); barycentrics give the
exact 3-D point, the triangle gives normal, albedo and emission.  No ray is
cast, so no other surface can be hit in front of the face.

Map vertices outside every triangle of the face but in its bilinear
footprint (``halfwidth=1``: bilinear filtering at some point of the face reads
them) are evaluated at the **nearest point of the face** in the projection
(closest point over the face's triangles, ties: lowest index), not at the
extrapolated plane point, which can lie inside a neighbouring wall.  A sample
on a triangle edge (the face's border) is moved `EDGE_INSET` texels into its
triangle (:func:`surface`).

A map vertex's sample depends only on its face's triangles, never on which
rows or faces are sampled with it.  Texels are named by packed keys
(`packed_keys.texel_keys`), sorted by face, row and column.

Nothing here imports Blender.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import uv_raster
from .packed_keys import find_keys, key_parts, neighbour_keys, texel_keys
from . import views as views_mod

__all__ = ["Samples", "FaceTriangles", "sample_rows", "surface", "locate", "albedo",
           "subsample_offsets", "geometry", "barycentric_2d", "bilinear_repeat", "EDGE_INSET",
           "CELL_POINTS"]

#: Samples on a triangle's edge are moved this far into it (in texels).
EDGE_INSET = 1e-3


@dataclass
class Samples:
    """Surface points of map vertices (one row per texel, sorted by key).

    Attributes
    ----------
    face, i, j : (n,) int64
        The map vertex ``r_ij`` of face ``face``.
    tri : (n,) int64
        Global index of the triangle the point lies on.
    bary : (n, 3) float64
        Barycentrics of the point in that triangle (>= 0, sum 1).
    inside : (n,) bool
        True: ``(i, j)`` lies in the projected face (the point projects to
        it); False: footprint vertex, evaluated at the face's nearest point.
    interior : (n,) bool
        Inside, and so are its four grid neighbours.
    points, normals : (n, 3) float64
        Surface point and unit normal (oriented to the view normal); only
        filled by :func:`surface`.
    """

    face: np.ndarray
    i: np.ndarray
    j: np.ndarray
    tri: np.ndarray
    bary: np.ndarray
    inside: np.ndarray
    interior: np.ndarray
    points: np.ndarray = None
    normals: np.ndarray = None

    def __len__(self):
        return len(self.face)

    @property
    def keys(self):
        return texel_keys(self.face, self.i, self.j)

    def take(self, sel):
        return Samples(*(None if getattr(self, f.name) is None
                         else getattr(self, f.name)[sel]
                         for f in dataclasses.fields(self)))

    @classmethod
    def empty(cls):
        e = np.zeros(0, np.int64)
        return cls(e, e, e, e, np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0, bool))


class FaceTriangles:
    """The triangles of every face, ascending (a CSR index over ``tri_face``;
    ``tri_back`` (`BakeInput.tri_back`): a back face has its front's triangles)."""

    def __init__(self, tri_face, n_faces, tri_back=None):
        tf = np.asarray(tri_face, np.int64)
        ids = np.arange(len(tf))
        if tri_back is not None:
            tb = np.asarray(tri_back, np.int64)
            ids = np.concatenate([ids, np.flatnonzero(tb >= 0)])
            tf = np.concatenate([tf, tb[tb >= 0]])
        order = np.argsort(tf, kind="stable")
        order = order[tf[order] >= 0]
        self.order = ids[order]
        self.offsets = np.searchsorted(tf[order], np.arange(int(n_faces) + 1))

    @classmethod
    def of_input(cls, bi):
        """The index of a :class:`.BakeInput`, back faces included."""
        return cls(bi.tri_face, bi.n_faces, getattr(bi, "tri_back", None))

    def of(self, f):
        """Global indices of face ``f``'s triangles."""
        return self.order[self.offsets[f]:self.offsets[f + 1]]

    def gather(self, faces):
        """Triangles of several faces: (tri (m,), owner (m,) position in ``faces``)."""
        faces = np.asarray(faces, np.int64)
        a, b = self.offsets[faces], self.offsets[faces + 1]
        n = b - a
        owner = np.repeat(np.arange(len(faces)), n)
        start = np.repeat(a - np.concatenate([[0], np.cumsum(n)[:-1]]), n)
        return self.order[start + np.arange(n.sum())], owner

    def counts(self):
        return np.diff(self.offsets)


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def barycentric_2d(p, a, b, c):
    """Barycentrics of p in 2-D triangles (nan where degenerate)."""
    d = _cross2(b - a, c - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = _cross2(p - a, c - a) / d
        l2 = _cross2(b - a, p - a) / d
    return np.stack([1.0 - l1 - l2, l1, l2], axis=-1), d


def _closest2(p, a, b, c):
    """Closest point of 2-D triangles to p: barycentrics (K,3), squared dist."""
    bary, d = barycentric_2d(p, a, b, c)
    inside = (d != 0) & np.all(bary >= 0, axis=-1)
    best = np.full(len(p), np.inf)
    out = np.zeros((len(p), 3))
    V = (a, b, c)
    for k0, k1 in ((0, 1), (1, 2), (2, 0)):
        P, Q = V[k0], V[k1]
        e = Q - P
        ee = np.einsum("ij,ij->i", e, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", p - P, e) / ee
        t = np.where(ee > 0, np.clip(t, 0.0, 1.0), 0.0)
        q = P + t[:, None] * e
        d2 = np.einsum("ij,ij->i", p - q, p - q)
        better = d2 < best
        best = np.where(better, d2, best)
        nb = np.zeros((len(p), 3))
        nb[:, k0] = 1.0 - t
        nb[:, k1] = t
        out = np.where(better[:, None], nb, out)
    out = np.where(inside[:, None], bary, out)
    best = np.where(inside, 0.0, best)
    return out, best


def _first(keys, *ties):
    """Index of the first entry per distinct key after sorting by (key, *ties)."""
    o = np.lexsort(tuple(reversed(ties)) + (keys,)) if ties else np.argsort(keys, kind="stable")
    ks = keys[o]
    head = np.ones(len(ks), bool)
    head[1:] = ks[1:] != ks[:-1]
    return o[head]


def subsample_offsets(k):
    """(k*k, 2) offsets in texels: a k × k grid over the central half of a texel."""
    if k <= 1:
        return np.zeros((1, 2))
    c = ((np.arange(k) + 0.5) / k - 0.5) * 0.5
    return np.stack(np.meshgrid(c, c, indexing="xy"), axis=-1).reshape(-1, 2)


def _projected(bi, ft, faces, row_lo, row_hi, offset):
    """The triangles of ``faces`` that reach rows [row_lo, row_hi) (texel
    units, with a margin of 2), projected into their map: (tri, owner, st)."""
    tri, owner = ft.gather(faces)
    if not len(tri):
        return tri, owner, np.zeros((0, 3, 2))
    f = np.asarray(faces, np.int64)[owner]
    st = views_mod.project(bi.triangles[tri].reshape(-1, 3), np.repeat(f, 3),
                           bi.views).reshape(-1, 3, 2) - np.asarray(offset, np.float64)
    lo, hi = st[:, :, 1].min(axis=1), st[:, :, 1].max(axis=1)
    keep = (hi >= row_lo[owner] - 2.0) & (lo <= row_hi[owner] + 2.0)
    return tri[keep], owner[keep], st[keep]


def sample_rows(bi, ft, faces, row0=None, row1=None, offset=(0.0, 0.0)):
    """Samples of the map vertices in rows ``row0[k] <= j < row1[k]`` of faces
    ``faces[k]`` (distinct faces; default every row), without points.

    ``offset`` (texels): sample the plane position ``(i, j) + offset`` for map
    vertex ``(i, j)`` instead of the vertex itself (supersampling).
    """
    faces = np.asarray(faces, np.int64).reshape(-1)
    res = np.asarray(bi.views.resolution, np.int64)[faces].reshape(-1, 2)
    row0 = np.zeros(len(faces), np.int64) if row0 is None else np.asarray(row0, np.int64)
    row1 = res[:, 1].copy() if row1 is None else np.asarray(row1, np.int64)
    tri, owner, st = _projected(bi, ft, faces, row0, row1, offset)
    if not len(tri):
        return Samples.empty()
    px = st + 0.5                                   # texel centres at +0.5
    ru, rv = res[owner, 0], res[owner, 1]
    fo = faces[owner]
    W, H = int(res[:, 0].max()), int(res[:, 1].max())
    # inside (centre sampling), one row more on each side for the interior flag
    win = np.stack([np.zeros_like(ru), np.maximum(row0[owner] - 1, 0), ru,
                    np.minimum(row1[owner] + 1, rv)], 1)
    t_in, y_in, x_in = uv_raster.texel_hits(px, W, H, halfwidth=0.0, window=win)
    p_in = np.stack([x_in, y_in], axis=1).astype(np.float64)
    b_in, d_in = barycentric_2d(p_in, st[t_in, 0], st[t_in, 1], st[t_in, 2])
    ok = d_in != 0
    t_in, b_in, x_in, y_in = t_in[ok], b_in[ok], x_in[ok], y_in[ok]
    k_in = texel_keys(fo[t_in], x_in, y_in)
    first = _first(k_in, tri[t_in])
    k_in, t_in, b_in = k_in[first], t_in[first], b_in[first]
    b_in = np.clip(b_in, 0.0, None)
    b_in /= b_in.sum(axis=1, keepdims=True)
    inner = find_keys(k_in, neighbour_keys(k_in, ((1, 0), (-1, 0), (0, 1), (0, -1))))
    interior_in = (inner >= 0).all(axis=1)
    _, _, j_in = key_parts(k_in)
    own = (j_in >= row0[owner[t_in]]) & (j_in < row1[owner[t_in]])
    k_in, t_in, b_in, interior_in = k_in[own], t_in[own], b_in[own], interior_in[own]
    # footprint: halfwidth 1, minus inside; candidates within 1.5 (any triangle
    # nearer than the L-inf-1 one is within sqrt(2) < 1.5)
    win = np.stack([np.zeros_like(ru), row0[owner], ru, row1[owner]], 1)
    t_s, y_s, x_s = uv_raster.texel_hits(px, W, H, halfwidth=1.0, window=win)
    k_out = np.setdiff1d(texel_keys(fo[t_s], x_s, y_s), k_in)
    if len(k_out):
        t_c, y_c, x_c = uv_raster.texel_hits(px, W, H, halfwidth=1.5, window=win)
        k_c = texel_keys(fo[t_c], x_c, y_c)
        keep = find_keys(k_out, k_c) >= 0
        t_c, x_c, y_c, k_c = t_c[keep], x_c[keep], y_c[keep], k_c[keep]
        pc = np.stack([x_c, y_c], axis=1).astype(np.float64)
        b_c, d2 = _closest2(pc, st[t_c, 0], st[t_c, 1], st[t_c, 2])
        first = _first(k_c, d2, tri[t_c])
        k_out, t_out, b_out = k_c[first], t_c[first], b_c[first]
    else:
        t_out, b_out = np.zeros(0, np.int64), np.zeros((0, 3))
    keys = np.concatenate([k_in, k_out])
    t = np.concatenate([t_in, t_out])
    bary = np.concatenate([b_in, b_out])
    inside = np.concatenate([np.ones(len(k_in), bool), np.zeros(len(k_out), bool)])
    interior = np.concatenate([interior_in, np.zeros(len(k_out), bool)])
    o = np.argsort(keys, kind="stable")
    f, i, j = key_parts(keys[o])
    return Samples(face=f, i=i, j=j, tri=tri[t[o]], bary=bary[o], inside=inside[o],
                   interior=interior[o])


def _inset(bi, s):
    """Barycentrics (n,3) with samples on a triangle edge moved `EDGE_INSET`
    texels towards the triangle's centroid.

    A map vertex on a face's border (and a footprint vertex, evaluated at the
    face's nearest point) lies on a triangle edge; at a wall junction that point
    also lies in the neighbouring wall's plane, where the wall's form factor is 0
    instead of its limit, and the junction would bake dark.
    """
    b = s.bary
    edge = b.min(axis=1) <= 1e-12
    if not edge.any():
        return b
    V = bi.triangles[s.tri[edge]]
    P = np.einsum("nk,nkd->nd", b[edge], V)
    d = np.linalg.norm(V.mean(axis=1) - P, axis=1)
    h = np.asarray(bi.views.texel_size)[bi.tri_face[s.tri[edge]]]
    lam = np.minimum(EDGE_INSET * h / np.maximum(d, 1e-300), 0.5)[:, None]
    out = b.copy()
    out[edge] = (1.0 - lam) * b[edge] + lam / 3.0
    return out


def geometry(bi, tri, bary):
    """Points and unit normals (oriented to the view normal) of samples."""
    V = bi.triangles[tri]
    P = np.einsum("nk,nkd->nd", bary, V)
    g = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    gl = np.linalg.norm(g, axis=1)
    vn = np.asarray(bi.views.normal)[bi.tri_face[tri]]
    g = np.where(gl[:, None] > 0, g / np.where(gl > 0, gl, 1.0)[:, None], vn)
    sign = np.where(np.einsum("ij,ij->i", g, vn) < 0, -1.0, 1.0)
    if bi.tri_normals is not None:
        n = np.einsum("nk,nkd->nd", bary, bi.tri_normals[tri])
        nl = np.linalg.norm(n, axis=1)
        n = np.where(nl[:, None] > 0, n / np.where(nl > 0, nl, 1.0)[:, None], g)
    else:
        n = g
    return P, n * sign[:, None]


def surface(bi, s, inset=True):
    """``s`` with points and normals (edge samples moved `EDGE_INSET` inside)."""
    if inset:
        s = dataclasses.replace(s, bary=_inset(bi, s))
    P, N = geometry(bi, s.tri, s.bary)
    return dataclasses.replace(s, points=P, normals=N)


def locate(bi, ft, face, q):
    """Triangle (global index, -1: off the face) and barycentrics (m, 3) of
    texel-grid points ``q`` (m, 2) on faces ``face`` (m,) (lowest triangle on ties)."""
    face = np.asarray(face, np.int64).reshape(-1)
    q = np.asarray(q, np.float64).reshape(-1, 2)
    m = len(q)
    tri_out = np.full(m, -1, np.int64)
    bary = np.zeros((m, 3))
    if not m:
        return tri_out, bary
    cell = np.floor(q + 0.5).astype(np.int64)                # texel whose square holds q
    faces, fpos = np.unique(face, return_inverse=True)
    res = np.asarray(bi.views.resolution, np.int64)[faces]
    lo_r = np.full(len(faces), np.iinfo(np.int64).max)
    hi_r = np.full(len(faces), -1)
    np.minimum.at(lo_r, fpos, cell[:, 1])
    np.maximum.at(hi_r, fpos, cell[:, 1] + 1)
    tri, owner, st = _projected(bi, ft, faces, lo_r, hi_r, (0.0, 0.0))
    if not len(tri):
        return tri_out, bary
    win = np.stack([np.full(len(tri), -1), lo_r[owner], res[owner, 0] + 1, hi_r[owner]], 1)
    t_h, y_h, x_h = uv_raster.texel_hits(st + 0.5, int(res[:, 0].max()) + 1,
                                          int(res[:, 1].max()) + 1, halfwidth=0.5,
                                          window=np.maximum(win, 0))
    k_h = texel_keys(faces[owner[t_h]], x_h, y_h)
    order = np.argsort(k_h, kind="stable")
    k_h, t_h = k_h[order], t_h[order]
    want = texel_keys(face, np.clip(cell[:, 0], 0, None), np.clip(cell[:, 1], 0, None))
    a = np.searchsorted(k_h, want, side="left")
    b = np.searchsorted(k_h, want, side="right")
    n = b - a
    qi = np.repeat(np.arange(m), n)
    cand = t_h[np.repeat(a - np.concatenate([[0], np.cumsum(n)[:-1]]), n) + np.arange(n.sum())]
    A, d, e = st[cand, 0], st[cand, 1] - st[cand, 0], st[cand, 2] - st[cand, 0]
    den = _cross2(d, e)
    good = np.abs(den) > 1e-12 * np.maximum(1.0, np.abs(d).sum(1) * np.abs(e).sum(1))
    safe = np.where(good, den, 1.0)
    x = q[qi] - A
    w1 = _cross2(x, e) / safe
    w2 = _cross2(d, x) / safe
    w0 = 1.0 - w1 - w2
    tol = -1e-9
    hit = good & (w0 >= tol) & (w1 >= tol) & (w2 >= tol)
    if not hit.any():
        return tri_out, bary
    h = np.flatnonzero(hit)
    best = _first(qi[h], tri[cand[h]])
    pick = h[best]
    b3 = np.maximum(np.stack([w0[pick], w1[pick], w2[pick]], 1), 0.0)
    tri_out[qi[pick]] = tri[cand[pick]]
    bary[qi[pick]] = b3 / b3.sum(axis=1, keepdims=True)
    return tri_out, bary


#: Texture points per side at most when a texel's cell is averaged over an albedo
#: texture (:func:`albedo`).
CELL_POINTS = 4
#: Texture points evaluated at once (memory bound of :func:`albedo`).
_CELL_CHUNK = 1 << 18


def albedo(bi, s):
    """(n, 3) albedo of samples: a textured triangle's albedo times the mean of its
    texture over the sample's texel cell.

    The cell is the texel's square ``[-0.5, 0.5]^2`` around the sample in its face's
    map (texel units), carried into the texture by the triangle's affine map from
    map to UV coordinates.  Its mean is taken over K x K points of the cell (K the
    cell's larger extent in texture pixels, at most :data:`CELL_POINTS`), each read
    bilinearly from the texture's box-filtered mip level whose pixels are the widest
    not wider than the points' spacing (:func:`_mips`; 100,000 cells of a 1024²
    texture in about 1 s, within 0.013 of a 128 x 128-point mean on checkers): a texture finer than the texels gives the
    cell's mean albedo, not an aliased point sample; one as coarse as the texels its
    point value, as before (docs/bake.md, Materials).
    """
    alb = bi.tri_albedo[s.tri]
    if bi.tri_texture is None or not len(s.tri):
        return alb
    tex = bi.tri_texture[s.tri]
    out = alb.copy()
    for k in np.unique(tex[tex >= 0]):
        sel = np.flatnonzero(tex == k)
        uv = np.einsum("nk,nkd->nd", s.bary[sel], bi.tri_uv[s.tri[sel]])
        mips = _mips(bi, int(k))
        h, w = mips[0].shape[:2]
        J = _uv_per_texel(bi, s.face[sel], s.tri[sel])            # (m, 2, 2)
        ext = np.maximum(np.abs(J[:, 0, :] * w).sum(axis=1), np.abs(J[:, 1, :] * h).sum(axis=1))
        ext = np.where(np.isfinite(ext), ext, 0.0)
        K = np.clip(np.ceil(ext), 1, CELL_POINTS).astype(np.int64)
        spacing = ext / K
        level = np.clip(np.floor(np.log2(np.maximum(spacing, 1.0))), 0,
                        len(mips) - 1).astype(np.int64)
        mean = np.empty((len(sel), 3))
        for kk, lv in {(int(a), int(b)) for a, b in zip(K, level)}:
            rows = np.flatnonzero((K == kk) & (level == lv))
            if kk == 1:
                mean[rows] = bilinear_repeat(mips[lv], uv[rows])
                continue
            c = (np.arange(kk) + 0.5) / kk - 0.5
            off = np.stack(np.meshgrid(c, c, indexing="xy"), -1).reshape(-1, 2)   # (k2, 2)
            step = max(1, _CELL_CHUNK // len(off))
            for a in range(0, len(rows), step):
                r = rows[a:a + step]
                pts = uv[r, None, :] + np.einsum("nij,kj->nki", J[r], off)   # (m, k2, 2)
                vals = bilinear_repeat(mips[lv], pts.reshape(-1, 2))
                mean[r] = vals.reshape(len(r), len(off), 3).mean(axis=1)
        out[sel] *= mean
    return out


def _mips(bi, k):
    """Box-filtered mip levels of texture ``k`` (level 0 the texture; each next one
    averages 2 x 2 pixels, wrapping on odd sizes), made once per input."""
    cache = bi.__dict__.setdefault("_texture_mips", {})
    if k not in cache:
        img = np.asarray(bi.textures[k])[..., :3]
        levels = [img]
        while min(img.shape[:2]) >= 2 and len(levels) < 16:
            h, w = img.shape[:2]
            y0, x0 = np.arange(0, h, 2), np.arange(0, w, 2)
            y1, x1 = (y0 + 1) % h, (x0 + 1) % w
            a = img.astype(np.float64)
            img = (0.25 * (a[y0][:, x0] + a[y0][:, x1] + a[y1][:, x0] + a[y1][:, x1])
                   ).astype(np.float32)
            levels.append(img)
        cache[k] = levels
    return cache[k]


def _uv_per_texel(bi, face, tri):
    """(m, 2, 2) Jacobian d(uv)/d(map s, t) of triangles ``tri`` in faces ``face``'s
    maps (texel units); zero for a triangle degenerate in the map."""
    st = views_mod.project(bi.triangles[tri].reshape(-1, 3), np.repeat(face, 3),
                           bi.views).reshape(-1, 3, 2)
    uv = bi.tri_uv[tri]
    S = np.stack([st[:, 1] - st[:, 0], st[:, 2] - st[:, 0]], axis=-1)    # columns (m,2,2)
    U = np.stack([uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]], axis=-1)
    det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
    ok = np.abs(det) > 1e-12
    inv = np.zeros_like(S)
    d = np.where(ok, det, 1.0)
    inv[:, 0, 0], inv[:, 1, 1] = S[:, 1, 1] / d, S[:, 0, 0] / d
    inv[:, 0, 1], inv[:, 1, 0] = -S[:, 0, 1] / d, -S[:, 1, 0] / d
    J = np.einsum("nij,njk->nik", U, inv)
    J[~ok] = 0.0
    return J


def bilinear_repeat(img, uv):
    h, w = img.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    x0 = x0.astype(np.int64) % w
    y0 = y0.astype(np.int64) % h
    x1 = (x0 + 1) % w
    y1 = (y0 + 1) % h
    im = img[..., :3]

    def at(yy, xx):
        return im[yy, xx].astype(np.float64)
    return ((at(y0, x0) * (1 - fx) + at(y0, x1) * fx) * (1 - fy)
            + (at(y1, x0) * (1 - fx) + at(y1, x1) * fx) * fy)
