"""Patches of the indirect pass: where a block of map vertices shoots from.

A patch is a block of elements of one face (:mod:`.indirect`).  It shoots as
the rectangle its texels' cells cover in the face's view plane, cut to the
face's convex hull (a rectangle of cells overhangs a face that is not a
rectangle in its view frame) and to the hull of the cells that have area (no
light from under a box standing on the face).  Its factors are those of its
pieces on the face's own triangles (exact for a skewed quad or a curved chart,
whose view plane cuts through the surface); its shadow rays aim at the
view-plane polygon moved to the front of the surface, so they do not stop on
it.  Helpers for 2-D convex polygons (texel units) come first.

Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

from . import packed_keys
from . import views as views_mod

#: A patch whose texels cover less of its polygon than this fraction is cut to
#: its face's triangles.
FULL_TOL = 0.01

__all__ = ["area2", "area2_many", "convex_hull", "clip_convex", "clip_polygons", "newell",
           "patch_geometry", "face_hulls", "planar_faces"]


# -- 2-D convex polygons --------------------------------------------------------
def area2(p):
    """Area of a 2-D polygon (K,2) (shoelace, absolute)."""
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def convex_hull(points):
    """Counter-clockwise convex hull (K,2) of 2-D points (monotone chain)."""
    P = np.unique(np.round(np.asarray(points, np.float64), 12), axis=0)
    if len(P) < 3:
        return P

    def half(pts):
        out = []
        for p in pts:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out
    lower, upper = half(P), half(P[::-1])
    return np.array(lower[:-1] + upper[:-1])


def clip_convex(poly, hull):
    """Sutherland-Hodgman: 2-D polygon (K,2) cut to a counter-clockwise convex hull."""
    out = [tuple(p) for p in poly]
    H = len(hull)
    for i in range(H):
        if not out:
            break
        a, b = hull[i], hull[(i + 1) % H]
        ex, ey = b[0] - a[0], b[1] - a[1]
        side = [ex * (p[1] - a[1]) - ey * (p[0] - a[0]) for p in out]
        new = []
        for j in range(len(out)):
            p, q = out[j], out[(j + 1) % len(out)]
            sp, sq = side[j], side[(j + 1) % len(out)]
            if sp >= 0:
                new.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                new.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        out = new
    return np.array(out, np.float64).reshape(-1, 2)


def clip_polygons(poly, count, clip):
    """Many convex polygons cut to many convex clip polygons at once.

    Parameters
    ----------
    poly : (n, K, 2) float
        Polygons, the first ``count[k]`` vertices of row k used.
    count : (n,) int
    clip : (n, C, 2) float
        Counter-clockwise convex clip polygons (all C vertices used).

    Returns
    -------
    (n, K + C, 2) float64, (n,) int64
        The cut polygons and their vertex counts (0: nothing left).
    """
    poly = np.asarray(poly, np.float64)
    clip = np.asarray(clip, np.float64)
    n, K = poly.shape[:2]
    C = clip.shape[1]
    W = K + C
    P = np.zeros((n, W, 2))
    P[:, :K] = poly
    cnt = np.asarray(count, np.int64).copy()
    rows = np.arange(n)
    for e in range(C):
        a, b = clip[:, e], clip[:, (e + 1) % C]
        ex, ey = (b - a)[:, 0], (b - a)[:, 1]
        side = ex[:, None] * (P[..., 1] - a[:, None, 1]) - ey[:, None] * (P[..., 0] - a[:, None, 0])
        new = np.zeros_like(P)
        ncnt = np.zeros(n, np.int64)
        for k in range(W):
            valid = k < cnt
            if not valid.any():
                break
            nxt = np.where(cnt > 0, (k + 1) % np.maximum(cnt, 1), 0)
            sp, sq = side[:, k], side[rows, nxt]
            keep = valid & (sp >= 0)
            new[rows[keep], ncnt[keep]] = P[keep, k]
            ncnt += keep
            cross = valid & ((sp >= 0) != (sq >= 0))
            if cross.any():
                t = sp[cross] / (sp[cross] - sq[cross])
                p, q = P[cross, k], P[rows[cross], nxt[cross]]
                new[rows[cross], ncnt[cross]] = p + t[:, None] * (q - p)
                ncnt += cross
        P, cnt = new, np.minimum(ncnt, W)
    return P, cnt


def area2_many(P, cnt):
    """(n,) areas of padded 2-D polygons."""
    W = P.shape[1]
    k = np.arange(W)
    nxt = np.where(cnt[:, None] > 0, (k[None] + 1) % np.maximum(cnt[:, None], 1), 0)
    valid = k[None] < cnt[:, None]
    Q = np.take_along_axis(P, nxt[..., None], axis=1)
    c = P[..., 0] * Q[..., 1] - P[..., 1] * Q[..., 0]
    return 0.5 * np.abs(np.where(valid, c, 0.0).sum(axis=1))


def newell(polys):
    """(M,3) Newell normals (twice the area) of (M,K,3) polygons."""
    return np.cross(polys, np.roll(polys, -1, axis=1)).sum(axis=1)


# -- faces ----------------------------------------------------------------------
def face_hulls(bi, ft, faces):
    """{face: counter-clockwise convex hull (K,2) in texel units} of ``faces``."""
    faces = np.asarray(faces, np.int64)
    tri, owner = ft.gather(faces)
    st = views_mod.project(bi.triangles[tri].reshape(-1, 3), np.repeat(faces[owner], 3),
                           bi.views).reshape(-1, 3, 2)
    order = np.argsort(owner, kind="stable")
    cuts = np.searchsorted(owner[order], np.arange(len(faces) + 1))
    return {int(f): convex_hull(st[order[cuts[k]:cuts[k + 1]]].reshape(-1, 2))
            for k, f in enumerate(faces.tolist())}


def planar_faces(bi, ft, frames):
    """(F,) bool: faces whose triangles lie in their view plane (1e-4 texel);
    ``frames`` = (origin, u, v, texel) per face (`radiosity.face_frames`)."""
    origin, u, v, h = frames
    faces = np.arange(bi.n_faces)
    return _planar(bi, ft, faces, origin, np.cross(u, v), h)


def _planar(bi, ft, faces, origin, normal, texel):
    """(len(faces),) bool: the face's triangles lie in its view plane (1e-4 texel)."""
    tri, owner = ft.gather(faces)
    dev = np.zeros(len(faces))
    if len(tri):
        d = np.abs(np.einsum("tkd,td->tk", bi.triangles[tri] - origin[owner, None],
                             normal[owner])).max(axis=1)
        np.maximum.at(dev, owner, d)
    return dev <= 1e-4 * texel


def _on_surface(bi, ft, pf, flat2, poly, cut):
    """Per patch, its 2-D polygon (texel units) cut by each triangle of its face
    and mapped onto that triangle, where ``cut`` (M,) says so: (p, K, 3) pieces;
    elsewhere the view-plane polygon itself (1, K, 3)."""
    out = [poly[k][None].copy() for k in range(len(pf))]
    curved = np.flatnonzero(cut) if len(pf) else np.zeros(0, np.int64)
    if not len(curved):
        return out
    tri, owner = ft.gather(pf[curved])                  # every patch x its face's triangles
    st = views_mod.project(bi.triangles[tri].reshape(-1, 3), np.repeat(pf[curved][owner], 3),
                           bi.views).reshape(-1, 3, 2)
    K = max(len(flat2[k]) for k in curved.tolist())
    C = np.zeros((len(curved), K, 2))
    n = np.zeros(len(curved), np.int64)
    for r, k in enumerate(curved.tolist()):
        c = flat2[k]
        C[r, :len(c)] = c
        n[r] = len(c)
    lo = np.array([flat2[k].min(axis=0) for k in curved.tolist()])
    hi = np.array([flat2[k].max(axis=0) for k in curved.tolist()])
    near = (st.min(axis=1) <= hi[owner]).all(axis=1) & (st.max(axis=1) >= lo[owner]).all(axis=1)
    tri, owner, st = tri[near], owner[near], st[near]
    a, b, d = st[:, 0], st[:, 1], st[:, 2]
    ccw = (b - a)[:, 0] * (d - a)[:, 1] - (b - a)[:, 1] * (d - a)[:, 0] >= 0
    V = bi.triangles[tri]
    A = V[:, 0]
    B = np.where(ccw[:, None], V[:, 1], V[:, 2])
    D = np.where(ccw[:, None], V[:, 2], V[:, 1])
    b2 = np.where(ccw[:, None], b, d)
    d2 = np.where(ccw[:, None], d, b)
    clip = np.stack([a, b2, d2], axis=1)
    piece, pc = clip_polygons(C[owner], n[owner], clip)
    area = area2_many(piece, pc)
    whole = area2_many(C, n)[owner]
    keep = (pc >= 3) & (area > 1e-12 * np.maximum(whole, 1e-300))
    piece, pc, owner = piece[keep], pc[keep], owner[keep]
    a, b2, d2, A, B, D = a[keep], b2[keep], d2[keep], A[keep], B[keep], D[keep]
    if not len(owner):
        return out
    # st = a + M (x, y): solve per piece
    M2 = np.stack([b2 - a, d2 - a], axis=2)             # (p, 2, 2) columns
    inv = np.linalg.inv(M2)
    xy = np.einsum("pij,pkj->pki", inv, piece - a[:, None, :])
    W = piece.shape[1]
    last = np.take_along_axis(xy, np.maximum(pc - 1, 0)[:, None, None].repeat(2, 2), axis=1)
    xy = np.where((np.arange(W)[None, :, None] < pc[:, None, None]), xy, last)
    P3 = (A[:, None] + xy[..., :1] * (B - A)[:, None] + xy[..., 1:] * (D - A)[:, None])
    order = np.argsort(owner, kind="stable")
    cuts = np.searchsorted(owner[order], np.arange(len(curved) + 1))
    ref = newell(poly[curved])
    for r, k in enumerate(curved.tolist()):
        sel = order[cuts[r]:cuts[r + 1]]
        if not len(sel):
            continue
        kmax = int(pc[sel].max())
        arr = P3[sel, :kmax].copy()
        flip = np.einsum("ij,j->i", newell(arr), ref[r]) < 0   # same front as the polygon
        arr[flip] = arr[flip][:, ::-1]
        out[k] = arr
    return out


def patch_geometry(bi, ft, tx, texel_ok, element_texel, element_of_texel, element_ab,
                   element_face, rect_of, q, frames, planar):
    """Patches of ``q`` x ``q`` elements: ``(patch_of (Ne,), polygons (M,K,3),
    areas (M,), contours)``.

    ``polygons`` lie in the face's view plane, moved to the front of the
    surface: shadow rays aim at them.  ``contours[m]`` (p, K', 3) is the same
    patch on the face's own triangles (one piece per triangle it covers; one
    piece on a planar face): its factors are what the patch receives and
    shoots.  ``frames`` = (origin, u, v, texel) per face (`radiosity.face_frames`),
    ``planar`` (F,) bool (:func:`planar_faces`);
    ``rect_of(face, s0, s1, t0, t1, patch_of)`` gives the view-plane rectangles
    (`radiosity.patch_rectangles`).
    """
    views = bi.views
    key = packed_keys.pack(element_face, element_ab[:, 0] // q, element_ab[:, 1] // q)
    uniq, patch_of = np.unique(key, return_inverse=True)
    patch_of = patch_of.reshape(-1)
    M = len(uniq)
    # bounds of the texels of each patch (through their elements); texels with
    # area only, where the patch has some (buried texels under an object standing
    # on the face, or texels off the face, would shoot from where no surface is)
    ok = texel_ok
    p_all = patch_of[element_of_texel[ok]]
    lit_of = np.zeros(M, bool)
    lit_of[p_all[tx.area[ok] > 0]] = True
    ok = ok & ((tx.area > 0) | ~lit_of[patch_of[np.maximum(element_of_texel, 0)]])
    p_tx = patch_of[element_of_texel[ok]]
    big = np.iinfo(np.int64).max
    lo_i = np.full(M, big); hi_i = np.full(M, -big)
    lo_j = np.full(M, big); hi_j = np.full(M, -big)
    np.minimum.at(lo_i, p_tx, tx.i[ok]); np.maximum.at(hi_i, p_tx, tx.i[ok])
    np.minimum.at(lo_j, p_tx, tx.j[ok]); np.maximum.at(hi_j, p_tx, tx.j[ok])
    pf = packed_keys.unpack(uniq)[0]
    ext = np.asarray(views.extent, np.float64)[pf] / np.asarray(views.texel_size)[pf, None]
    s0 = np.clip(lo_i - 0.5, 0.0, ext[:, 0]); s1 = np.clip(hi_i + 0.5, 0.0, ext[:, 0])
    t0 = np.clip(lo_j - 0.5, 0.0, ext[:, 1]); t1 = np.clip(hi_j + 0.5, 0.0, ext[:, 1])
    # a patch of texels that all lie beyond the face's rectangle keeps its cells
    flat = (s1 - s0 < 1e-6) | (t1 - t0 < 1e-6)
    s0[flat], s1[flat] = lo_i[flat] - 0.5, hi_i[flat] + 0.5
    t0[flat], t1[flat] = lo_j[flat] - 0.5, hi_j[flat] + 0.5
    cells = _cell_hulls(tx, ok, p_tx, M)
    rect, area = rect_of(pf, s0, s1, t0, t1, patch_of)
    corners = np.stack([np.stack([s0, t0], 1), np.stack([s1, t0], 1),
                        np.stack([s1, t1], 1), np.stack([s0, t1], 1)], 1)   # (M,4,2)
    # rectangle inside its face's hull: no cut.  A face that fills its view
    # rectangle (walls, floors, boxes) is its own hull.
    faces = np.unique(pf)
    proj = np.asarray(views.area, np.float64)[faces]
    e = np.asarray(views.extent, np.float64)[faces]
    origin, u, v, h = frames
    boxy = planar[faces] & (np.abs(proj - e[:, 0] * e[:, 1]) <= 1e-9 * np.maximum(proj, 1e-300))
    need = faces[~boxy]
    hulls = face_hulls(bi, ft, need) if len(need) else {}
    within = np.ones(M, bool)
    for f, H in hulls.items():
        if len(H) < 3:
            continue
        sel = np.flatnonzero(pf == f)
        a, eh = H, np.roll(H, -1, axis=0) - H
        x = corners[sel][:, :, None, :] - a[None, None]
        side = eh[None, None, :, 0] * x[..., 1] - eh[None, None, :, 1] * x[..., 0]
        within[sel] = (side >= 0).all(axis=(1, 2))
    polys2, areas2 = [], []
    for k, f in enumerate(pf.tolist()):
        r = corners[k]
        c = r if within[k] else clip_convex(r, hulls[f])
        if cells[k] is not None and len(cells[k]) >= 3:
            c = clip_convex(c, cells[k])        # only where the patch's texels are
        a = area2(c)
        if len(c) < 3 or a <= 1e-9 * (s1[k] - s0[k]) * (t1[k] - t0[k]):
            c, a = r, (s1[k] - s0[k]) * (t1[k] - t0[k])     # keep the rectangle
        polys2.append(c)
        areas2.append(a)
    K = max(len(c) for c in polys2) if polys2 else 4
    o, uu, vv = origin[pf], u[pf], v[pf]
    hh = h[pf]
    poly = np.empty((M, K, 3))
    for k, c in enumerate(polys2):
        c = np.concatenate([c, np.repeat(c[-1:], K - len(c), axis=0)])
        poly[k] = o[k] + hh[k] * (c[:, :1] * uu[k] + c[:, 1:] * vv[k])
    # same orientation as the rectangles (their front faces the baked side)
    n_rect = np.cross(rect[:, 1] - rect[:, 0], rect[:, 2] - rect[:, 0])
    flip = np.einsum("ij,ij->i", n_rect, newell(poly)) < 0
    poly[flip] = poly[flip][:, ::-1]
    # the surface a patch stands for: its texels' area (their cells' share of the
    # face), which a curved chart's view-plane rectangle understates and a face
    # with holes (a wall with windows) overstates; its power over that area is
    # its radiance
    true_area = np.bincount(p_tx, tx.area[ok], minlength=M)
    poly_area = area * np.where(area > 0, np.asarray(areas2) /
                                np.maximum((s1 - s0) * (t1 - t0), 1e-300), 0.0)
    area = np.where(true_area > 0, true_area, poly_area)
    # where the polygon (the rectangle cut to the face's hull and the cells) is
    # not all surface -- a wall's patch over a window -- the patch is its
    # rectangle cut by each of the face's triangles: the triangles are the face,
    # holes and all; elsewhere on a planar face the polygon itself, exact
    full = planar[pf] & (true_area >= (1.0 - FULL_TOL) * poly_area)
    cut = [corners[k] if cells[k] is None or len(cells[k]) < 3 else
           clip_convex(corners[k], cells[k]) for k in range(M)]
    cut = [c if len(c) >= 3 else corners[k] for k, c in enumerate(cut)]
    contours = _on_surface(bi, ft, pf, cut, poly, ~full)
    # a patch of texels without area (all beyond its face's edge) holds no
    # surface: it shoots nothing and must not hide the patches behind it
    for m in np.flatnonzero(~(true_area > 0)).tolist():
        contours[m] = np.repeat(poly[m][:1], poly.shape[1], axis=0)[None]
    # A face that is not quite planar (a skewed quad, a curved chart) bulges off
    # its view plane: move each patch to the front of its own surface, or shadow
    # rays towards it would stop on that surface.
    nn = newell(poly)
    nn /= np.linalg.norm(nn, axis=1, keepdims=True)
    d = np.einsum("ij,ij->i", tx.points[ok] - poly[p_tx, 0], nn[p_tx])
    lift = np.zeros(M)
    np.maximum.at(lift, p_tx, d)
    bulge = np.flatnonzero(~planar[pf])
    for m in bulge.tolist():            # the surface over the whole patch, not only its texels
        c = contours[m]
        lift[m] = max(lift[m], float(((c.reshape(-1, 3) - poly[m, 0]) @ nn[m]).max()))
    poly = poly + (lift[:, None] * nn)[:, None, :]
    return patch_of, poly, area, contours


def _cell_hulls(tx, ok, p_tx, M):
    """Per patch, the convex hull (K,2) of the cells of its texels ``ok``
    (texel units; from the first and last texel of each row); None where
    they fill their bounding rectangle (most patches)."""
    i, j = tx.i[ok], tx.j[ok]
    big = np.iinfo(np.int64).max
    lo_i, hi_i = np.full(M, big), np.full(M, -big)
    lo_j, hi_j = np.full(M, big), np.full(M, -big)
    np.minimum.at(lo_i, p_tx, i); np.maximum.at(hi_i, p_tx, i)
    np.minimum.at(lo_j, p_tx, j); np.maximum.at(hi_j, p_tx, j)
    n = np.bincount(p_tx, minlength=M)
    full = (n > 0) & (n == (hi_i - lo_i + 1) * (hi_j - lo_j + 1))
    out = [None] * M
    part = np.flatnonzero(~full & (n > 0))
    if not len(part):
        return out
    sel = np.flatnonzero(~full[p_tx])
    key = p_tx[sel] * (1 << 22) + j[sel]
    rows, inv = np.unique(key, return_inverse=True)
    inv = inv.reshape(-1)
    lo = np.full(len(rows), np.iinfo(np.int64).max)
    hi = np.full(len(rows), np.iinfo(np.int64).min)
    np.minimum.at(lo, inv, i[sel])
    np.maximum.at(hi, inv, i[sel])
    pr, jr = rows >> 22, rows & ((1 << 22) - 1)
    pts = np.concatenate([np.stack([lo - 0.5, jr - 0.5], 1), np.stack([lo - 0.5, jr + 0.5], 1),
                          np.stack([hi + 0.5, jr - 0.5], 1), np.stack([hi + 0.5, jr + 0.5], 1)])
    owner = np.concatenate([pr] * 4)
    order = np.argsort(owner, kind="stable")
    cuts = np.searchsorted(owner[order], np.arange(M + 1))
    for m in part.tolist():
        out[m] = convex_hull(pts[order[cuts[m]:cuts[m + 1]]])
    return out
