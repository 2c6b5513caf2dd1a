"""What the scene covers of the baked texels: burial rays, hidden map vertices
and their donors, the visible part of cells a junction cuts.

A texel's value is that of the part of its cell the scene can see.  Short test
rays from a map vertex (:func:`hidden_fraction`) tell whether it lies inside
closed geometry (:func:`buried`: under a box resting on a floor), looks out from
inside it (:data:`HIDDEN_POINT`: a face's border under an abutting box) or is
covered at short range (:data:`NEAR_POINT`: the wall behind a picture frame);
such a map vertex shows the light of a neighbour that looks out
(:func:`hidden_donors`), in the direct and the indirect pass alike.

Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

from . import direct
from . import map_points
from . import packed_keys
from .vectors import frame_directions
from .visibility import CAST_REL, offset_points
from .emitter_samples import sobol_2d

__all__ = ["lit_normals", "scene_scale", "buried", "flush", "FLUSH_TOL", "hidden_fraction", "burial_rays",
           "visible_area", "hidden_donors", "visible_light", "partly_buried", "cell_offsets",
           "open_faces", "covered", "receiving_points", "NUDGE", "NUDGE_FROM", "BURIAL_RAYS",
           "HIDDEN_POINT", "NEAR_POINT", "COVER_REACH", "COVERED", "OPEN_FACE", "RECEIVERS"]

#: Receivers of the burial test traced at once.
RECEIVERS = 1 << 15
#: Directions (cosine-spread over the hemisphere, local frame) of the burial test.
BURIAL_RAYS = 8


def lit_normals(bake_input, side, both=False):
    """(T,3) per scene triangle: the normal of the side its face was baked on
    (zero for triangles that were not baked); ``side`` (F,) as ``BakeResult.side``.

    Triangles baked on both sides (`BakeInput.tri_back`) have no unlit side: zero
    too (they never bury, hide or cover), unless ``both``: then their front's
    normal (a hit from behind it is on their back face)."""
    bi = bake_input
    side = np.asarray(side)
    tf = bi.tri_face
    f = np.maximum(tf, 0)
    sign = np.where(side[f] == 1, -1.0, 1.0)
    ok = (tf >= 0) & (side[f] >= 0)
    tb = getattr(bi, "tri_back", None)
    if tb is not None and not both:
        ok &= tb < 0
    return np.where(ok[:, None], np.asarray(bi.views.normal)[f] * sign[:, None], 0.0)


def cell_offsets(k):
    """(k*k, 2) offsets (texels) of a k x k grid of points centred in a cell."""
    c = (np.arange(k) + 0.5) / k - 0.5
    return np.stack(np.meshgrid(c, c, indexing="xy"), axis=-1).reshape(-1, 2)


def buried(points, normals, tracer, lit, scale):
    """(n,) bool: texels inside closed geometry (under a box resting on a floor,
    the part of a wall inside another wall): every test ray hits a baked
    surface from its unlit side.

    ``lit`` (T,3): per scene triangle, the normal of the side its face was baked
    on (:func:`lit_normals`; zero for triangles that are not baked: they never
    bury).  Winding does not matter.  Such texels neither receive nor reflect
    light; they get no area, so patches do not shoot from under the objects on
    them.
    """
    return hidden_fraction(points, normals, tracer, lit, scale) >= 1.0


def hidden_fraction(points, normals, tracer, lit, scale, rays=BURIAL_RAYS):
    """(n,) fraction of ``rays`` test rays (cosine-spread) from each point that
    hit a baked surface from its unlit side (1: :func:`buried`; 0 without a
    tracer).  A point where most do is inside geometry that coincident faces
    keep :func:`buried` from recognising (a floor under a wall of abutting boxes)."""
    return burial_rays(points, normals, tracer, lit, scale, rays)[0]


def burial_rays(points, normals, tracer, lit, scale, rays=BURIAL_RAYS, reach=None,
                 plane=None):
    """``(hidden, near)``: (n,) :func:`hidden_fraction` and, with ``reach`` ((n,)
    distances) and ``plane`` ((T,3) unit normals of the scene's triangles), the
    fraction of the same rays that meet, closer than that, a surface within 60
    degrees of parallel to the point's (a cover in front of it; not the floor at
    a wall's foot) (zeros without)."""
    n = len(points)
    if tracer is None or n == 0:
        return np.zeros(n), np.zeros(n)
    step = max(1, RECEIVERS * BURIAL_RAYS // max(1, rays))
    if n > step:
        parts = [burial_rays(points[a:a + step], normals[a:a + step], tracer, lit, scale, rays,
                              None if reach is None else reach[a:a + step], plane)
                 for a in range(0, n, step)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    uv = sobol_2d(1, 1 + rays)                              # (k, 2), same for all
    # cosine-spread over an annulus (r^2 in [0.05, 0.95]: no ray grazes the surface or
    # runs along the normal), in a frame of its own: not `emitter_samples.cosine_hemisphere`
    # (its disk and frame give other directions, and other bits)
    r, phi = np.sqrt(0.05 + 0.9 * uv[:, 0]), 2 * np.pi * uv[:, 1]
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - r * r)], 1)
    N = normals
    a = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    a = np.cross(N, a)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(N, a)
    D = frame_directions(local, a, b, N).reshape(-1, 3)
    O = np.repeat(offset_points(points, N, scale, CAST_REL), len(local), axis=0)
    t, tri, _, _ = tracer.intersect(O, D)
    hit = tri >= 0
    back = np.zeros(len(tri), bool)
    back[hit] = np.einsum("ij,ij->i", lit[tri[hit]], D[hit]) > 0
    near = np.zeros(n)
    if reach is not None:
        par = np.zeros(len(tri), bool)
        par[hit] = np.abs(np.einsum("ij,ij->i", plane[tri[hit]],
                                    np.repeat(N, len(local), axis=0)[hit])) > 0.5
        close = par & (t < np.repeat(np.asarray(reach, np.float64), len(local)))
        near = close.reshape(n, -1).mean(axis=1)
    return back.reshape(n, -1).mean(axis=1), near


#: Two triangles lie in one plane when their offsets differ by less than this
#: fraction of the scene's size (:func:`flush`), their normals within about 0.1 degree.
FLUSH_TOL = 1e-5
FLUSH_NORMAL = 1 << 10


def flush(bi, lit, tri, points, normals, scale, chunk=1 << 20):
    """(n,) bool: points (on triangles ``tri``, facing ``normals``) that lie on a
    baked triangle facing the other way in the same plane: the bottom of a box
    resting on a single-sided floor, the touching faces of two abutting boxes.
    Nothing can see such a side (it is pressed against the other surface), yet
    rays cannot tell it: both surfaces lie at the same distance along any ray, and
    from a floor of zero thickness the box bottom's burial rays only meet the void
    below.  A plane test instead: triangles keyed by their plane (normal towards
    the baked side, offset; :data:`FLUSH_TOL`), each point tested against the
    triangles of its own plane's opposite (edges included)."""
    tri = np.asarray(tri, np.int64)
    out = np.zeros(len(tri), bool)
    T = bi.triangles
    ok = (bi.tri_face >= 0) & np.any(lit != 0, axis=1)
    tb = getattr(bi, "tri_back", None)
    two = None if tb is None else np.flatnonzero((tb >= 0) & ~ok)
    if not len(tri) or not (ok.any() or (two is not None and len(two))):
        return out
    g = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
    g *= np.where(np.einsum("ij,ij->i", g, lit) < 0, -1.0, 1.0)[:, None]
    tol = FLUSH_TOL * scale

    def key(n, p):
        q = np.rint(n * FLUSH_NORMAL).astype(np.int64)
        d = np.rint(np.einsum("ij,ij->i", n, p) / tol).astype(np.int64)
        return np.concatenate([q, d[:, None]], 1)
    bt = np.flatnonzero(ok)
    cg = g[bt]
    if two is not None and len(two):
        # a triangle baked on both sides is a surface facing either way, but never
        # buries its own face's other side (nor its own)
        bt = np.concatenate([bt, two, two])
        cg = np.concatenate([cg, g[two], -g[two]])
    tk = key(cg, T[bt, 0])
    pn = g[tri] * np.where(np.einsum("ij,ij->i", g[tri], normals) < 0, -1.0, 1.0)[:, None]
    pk = -key(pn, points)                           # the opposite plane's key
    rows, inv = np.unique(np.concatenate([tk, pk]), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    gt, gp = inv[:len(bt)], inv[len(bt):]
    order = np.argsort(gt, kind="stable")
    start = np.searchsorted(gt[order], np.arange(len(rows) + 1))
    cnt = start[gp + 1] - start[gp]                 # candidate triangles per point
    pts = np.flatnonzero(cnt > 0)
    if not len(pts):
        return out
    c = cnt[pts]
    bounds = np.concatenate([[0], np.cumsum(c)])
    for a0 in range(0, len(pts), max(1, chunk // max(1, int(c.max())))):
        sl = slice(a0, a0 + max(1, chunk // max(1, int(c.max()))))
        pp, cc = pts[sl], c[sl]
        owner = np.repeat(np.arange(len(pp)), cc)
        rank = np.arange(len(owner)) - np.repeat(bounds[sl.start:sl.start + len(pp)]
                                                 - bounds[sl.start], cc)
        ci = order[start[gp[pp]][owner] + rank]
        cand = bt[ci]
        p, ng = points[pp[owner]], cg[ci]
        pos = np.ones(len(owner), bool)
        if two is not None:
            pos &= bi.tri_face[cand] != bi.tri_face[tri[pp[owner]]]
        neg = pos.copy()
        for u, v in ((0, 1), (1, 2), (2, 0)):           # either winding
            e = T[cand, v] - T[cand, u]
            sgn = np.einsum("ij,ij->i", np.cross(e, p - T[cand, u]), ng)
            slack = tol * np.linalg.norm(e, axis=1)
            pos &= sgn >= -slack
            neg &= sgn <= slack
        inside = np.zeros(len(pp), bool)
        np.logical_or.at(inside, owner, pos | neg)
        out[pp] |= inside
    return out


def scene_scale(bi):
    return float(np.ptp(bi.triangles.reshape(-1, 3), axis=0).max())


#: Points per axis over a cell that measure its visible part (:func:`visible_area`).
VISIBLE_SUB = 4
#: On a face that mostly looks out (:func:`open_faces`), a texel whose burial rays
#: meet the unlit side of surfaces this often is buried too: coincident faces of
#: abutting boxes (a wall of piers and lintels standing on a floor) show some rays a
#: lit side where a single closed box would show none.
COVERED = 0.75
#: A face looks out when its texels' median :func:`hidden_fraction` is at most this.
OPEN_FACE = 0.25


def open_faces(face, hf, n_faces):
    """(F,) bool: faces whose texels' median hidden fraction ``hf`` is at most
    :data:`OPEN_FACE` (a face seen only from behind -- a one-sided shell baked on
    its other side -- is never buried by :data:`COVERED`)."""
    out = np.zeros(int(n_faces), bool)
    if not len(face):
        return out
    o = np.lexsort((hf, face))
    f, h = face[o], hf[o]
    starts = np.flatnonzero(np.r_[True, f[1:] != f[:-1]])
    ends = np.r_[starts[1:], len(f)]
    med = 0.5 * (h[starts + (ends - starts - 1) // 2] + h[starts + (ends - starts) // 2])
    out[f[starts]] = med <= OPEN_FACE
    return out


def covered(hf, face, open_face):
    """(n,) bool: points of faces ``face`` with hidden fractions ``hf`` that count as
    buried: all rays hidden, or :data:`COVERED` of them on an open face
    (``open_face`` (F,) bool, None: none)."""
    out = hf >= 1.0
    if open_face is not None:
        out |= (hf >= COVERED) & open_face[face]
    return out


def visible_area(bi, tx, tracer, ft, lit, scale, area):
    """(N,) texel areas where a junction cuts through cells: only the part of a
    cell outside closed geometry is surface (a floor cell half under a wall).

    Cells of live texels that are buried or beside a buried one are sampled at
    :data:`VISIBLE_SUB` x :data:`VISIBLE_SUB` points on their face; a live
    texel keeps the visible fraction of its cell's ``area``, and the visible part
    of a buried texel's cell goes to its live 8-neighbours in equal shares (the
    strip between a wall and the first texel centre outside it is surface too:
    without it the light falling there was lost at every bounce).
    """
    out = np.asarray(tx.area, np.float64).copy()
    if not tx.buried.any():
        return out
    keys = tx.keys
    live = ~tx.buried & (area > 0)
    any_buried, any_live, _ = _around(keys, tx.buried, live)
    had = area > 0
    cand = np.flatnonzero(had & ((~tx.buried & any_buried) | (tx.buried & any_live)))
    if not len(cand):
        return out
    off = cell_offsets(VISIBLE_SUB)
    vis = _visible_fraction(bi, ft, tx, cand, off, tracer, lit, scale,
                            np.where(tx.buried[cand], 0.0, 1.0))
    mine = ~tx.buried[cand]
    out[cand[mine]] = area[cand[mine]] * vis[mine]
    give = cand[~mine]
    share = area[give] * vis[~mine]
    nbr = _neighbours(keys, give)                           # (g, 8)
    takers = (nbr >= 0) & live[np.maximum(nbr, 0)]
    n = takers.sum(axis=1)
    has = (n > 0) & (share > 0)
    r, k = np.nonzero(takers[has])
    np.add.at(out, nbr[has][r, k], (share[has] / n[has])[r])
    return out


#: Texels whose 8 neighbours are looked up at once (``(n, 8)`` int64 arrays: a
#: few of them over millions of texels were the bake's peak memory).
_NEIGHBOUR_CHUNK = 1 << 18
_AROUND8 = np.array([(di, dj) for dj in (-1, 0, 1) for di in (-1, 0, 1) if di or dj],
                    np.int64)


def _neighbours(keys, rows):
    """(k, 8) index of the 8 grid neighbours of texels ``rows`` in ``keys``
    (sorted texel keys; -1: none)."""
    rows = np.asarray(rows, np.int64)
    out = np.empty((len(rows), 8), np.int64)
    for a in range(0, len(rows), _NEIGHBOUR_CHUNK):
        r = rows[a:a + _NEIGHBOUR_CHUNK]
        out[a:a + len(r)] = packed_keys.find_keys(keys, packed_keys.neighbour_keys(keys[r], _AROUND8))
    return out


def _around(keys, buried, live):
    """Per texel (N,) bool: some 8-neighbour is ``buried``, some is ``live``,
    every one is buried or missing (in chunks of texels)."""
    n = len(keys)
    any_buried, any_live, closed = (np.zeros(n, bool) for _ in range(3))
    for a in range(0, n, _NEIGHBOUR_CHUNK):
        nbr = _neighbours(keys, np.arange(a, min(n, a + _NEIGHBOUR_CHUNK)))
        have = nbr >= 0
        nb_buried = have & buried[np.maximum(nbr, 0)]
        sl = slice(a, a + len(nbr))
        any_buried[sl] = nb_buried.any(axis=1)
        any_live[sl] = (have & live[np.maximum(nbr, 0)]).any(axis=1)
        closed[sl] = (nb_buried | ~have).all(axis=1)
    return any_buried, any_live, closed


def _visible_fraction(bi, ft, tx, cand, off, tracer, lit, scale, default):
    """(k,) fraction of the points ``off`` (m, 2) (texel units) of the cells of
    texels ``cand`` that lie on their face and are not :func:`buried`;
    ``default`` (k,) where no point lies on the face."""
    K = len(off)
    step = max(1, RECEIVERS // K)
    vis = np.asarray(default, np.float64).copy()
    for a in range(0, len(cand), step):
        cs = cand[a:a + step]
        q = np.stack([tx.i[cs], tx.j[cs]], 1).astype(np.float64)[:, None] + off[None]
        owner = np.repeat(np.arange(len(cs)), K)
        tri, bary = map_points.locate(bi, ft, np.repeat(tx.face[cs], K), q.reshape(-1, 2))
        ok = tri >= 0
        P = np.einsum("nk,nkd->nd", bary[ok], bi.triangles[tri[ok]])
        hf = hidden_fraction(P, np.repeat(tx.normals[cs], K, axis=0)[ok], tracer, lit, scale)
        hidden = covered(hf, np.repeat(tx.face[cs], K)[ok], tx.open_face)
        cnt = np.bincount(owner[ok], minlength=len(cs)).astype(np.float64)
        seen = np.bincount(owner[ok], (~hidden).astype(np.float64), minlength=len(cs))
        vis[a:a + len(cs)] = np.where(cnt > 0, seen / np.maximum(cnt, 1.0), vis[a:a + len(cs)])
    return vis


#: A live map vertex whose :func:`hidden_fraction` is above this looks out from
#: inside geometry (the foot of a box sunk into a floor, a face's border under an
#: abutting box): its texel shows the light of a neighbour that looks out.
HIDDEN_POINT = 0.5


#: A live map vertex more than this of whose burial rays meet, within
#: :data:`COVER_REACH` texels, a surface about parallel to its own is covered at short
#: range (the wall behind a picture frame 1 cm off it, and the vertex just outside its
#: edge): its texel shows the light of a neighbour that is covered less.
NEAR_POINT = 0.25
COVER_REACH = 2.0


def _covers(tx):
    """(N,) bool: map vertices that look out from inside geometry or are covered at
    short range (:data:`HIDDEN_POINT`, :data:`NEAR_POINT`)."""
    out = tx.hidden > HIDDEN_POINT
    if tx.near is not None:
        out |= tx.near > NEAR_POINT
    return out


#: How far towards its neighbour that looks out best (a fraction of the way) a map
#: vertex that sees the unlit side of surfaces receives its indirect light
#: (:func:`receiving_points`) ...
NUDGE = 0.25
#: ... when at least this fraction of its burial rays meet the unlit side (a vertex on
#: a junction's line: half of them).
NUDGE_FROM = 0.25


def receiving_points(tx, rows):
    """(k,3) where texels ``rows`` receive indirect light: the map vertex, or, where
    at least :data:`NUDGE_FROM` of its burial rays meet the unlit side of surfaces
    (``tx.hidden``: a vertex on a junction's line, as a floor's row along the foot of
    a wall, casts half its rays into the wall and would receive half the light of
    the floor beside it), :data:`NUDGE` of the way towards its live 8-neighbour that
    sees the least of it, when that one sees less."""
    rows = np.asarray(rows, np.int64)
    P = tx.points[rows].copy()
    if tx.hidden is None:
        return P
    sel = np.flatnonzero(tx.hidden[rows] >= NUDGE_FROM)
    if not len(sel):
        return P
    r = rows[sel]
    nbr = _neighbours(tx.keys, r)                                   # (k, 8)
    n0 = np.maximum(nbr, 0)
    good = (nbr >= 0) & (tx.area[n0] > 0) & ~tx.buried[n0]
    hid = np.where(good, tx.hidden[n0].astype(np.float64), np.inf)
    col = np.argmin(hid, axis=1)                    # the first least hidden, in order
    k = np.arange(len(r))
    better = hid[k, col] < tx.hidden[r]
    to = n0[k, col][better]
    P[sel[better]] += NUDGE * (tx.points[to] - P[sel[better]])
    return P


def hidden_donors(tx):
    """``(idx (k,), donor (k,))``: map vertices that look out from inside geometry
    (:data:`HIDDEN_POINT`; buried ones too) or are covered at short range
    (:data:`NEAR_POINT`), and the 8-neighbour each takes its light from (live, not
    hidden, covered less than itself or not at all; the least hidden, then the least
    covered, then the largest area, then the first in row order; where that one
    has a donor too, its donor, and so on); vertices without such a neighbour are
    left out."""
    empty = np.zeros(0, np.int64), np.zeros(0, np.int64)
    if tx.hidden is None:
        return empty
    live = (tx.area > 0) & ~tx.buried
    cover = _covers(tx)
    idx = np.flatnonzero(cover)                              # buried ones too
    if not len(idx):
        return empty
    nbr = _neighbours(tx.keys, idx)                              # (k, 8)
    n0 = np.maximum(nbr, 0)
    good = (nbr >= 0) & live[n0] & (tx.hidden[n0] <= HIDDEN_POINT)
    if tx.near is not None:     # a neighbour covered at short range, but less so, will do
        good &= (tx.near[n0] <= NEAR_POINT) | (tx.near[n0] < tx.near[idx][:, None])
    hid = np.where(good, tx.hidden[n0].astype(np.float64), np.inf)
    best = good & (hid == hid.min(axis=1)[:, None])
    if tx.near is not None:
        nr = np.where(best, tx.near[n0].astype(np.float64), np.inf)
        best &= nr == nr.min(axis=1)[:, None]
    area = np.where(best, tx.area[n0], -np.inf)
    best &= area == area.max(axis=1)[:, None]
    col = np.argmax(best, axis=1)                  # the first such, in neighbour order
    rows = np.arange(len(idx))
    ok = best[rows, col]
    idx, donor = idx[ok], nbr[rows[ok], col[ok]]
    # a donor covered at short range (less) shows its own donor's light: follow the
    # chain (each step is covered strictly less, so it ends) so a texel shows what
    # its donor shows
    of = np.arange(len(tx))
    of[idx] = donor
    while True:
        nxt = of[donor]
        if np.array_equal(nxt, donor):
            return idx, donor
        donor = nxt


#: Points per axis over the cell of a texel covered at short range whose visible ones
#: give its direct light (:func:`visible_light`).
VISIBLE_LIGHT_SUB = 4


def visible_light(bi, tx, idx, tracer, ft, lit, scale, plane, quality=1.0):
    """The direct light of the part of their cells that can be seen, for map vertices
    ``idx`` covered at short range (behind a picture frame's edge): ``(rows (k,),
    E (k, 3))``, the rows of ``idx`` whose cell has visible points and the mean direct
    irradiance [W/m^2] on the baked side over them.

    The cell is sampled at :data:`VISIBLE_LIGHT_SUB` squared points on the face; a
    point counts where its own burial rays find it, as a map vertex shown as it is,
    neither inside geometry (:data:`HIDDEN_POINT`) nor covered (:data:`NEAR_POINT`).
    A donor's light is that of the wall a texel or two out; the visible part of the
    cell lies nearer the cover, in the edge of its contact shadow.  (The mean over
    every point outside the cover's footprint, down to its edge, is darker still:
    ring 1 around the test frame read -3.3 % against Cycles, +2.3 % with the donor's
    light, -0.5 % with this.)  ``plane`` (T, 3): unit normals of the scene's
    triangles.
    """
    idx = np.asarray(idx, np.int64)
    none = np.zeros(0, np.int64), np.zeros((0, 3))
    if tracer is None or not len(idx):
        return none
    off = cell_offsets(VISIBLE_LIGHT_SUB)
    K = len(off)
    q = (np.stack([tx.i[idx], tx.j[idx]], 1).astype(np.float64)[:, None] + off[None])
    owner = np.repeat(np.arange(len(idx)), K)
    tri, bary = map_points.locate(bi, ft, np.repeat(tx.face[idx], K), q.reshape(-1, 2))
    ok = tri >= 0
    owner, tri, bary = owner[ok], tri[ok], bary[ok]
    if not len(tri):
        return none
    P, Ng = map_points.geometry(bi, tri, bary)
    N = Ng * np.where(np.einsum("ij,ij->i", Ng, tx.normals[idx][owner]) < 0, -1.0, 1.0)[:, None]
    h = np.asarray(bi.views.texel_size, np.float64)[tx.face[idx]][owner]
    hf, nf = burial_rays(P, N, tracer, lit, scale, reach=COVER_REACH * h, plane=plane)
    seen = (hf <= HIDDEN_POINT) & (nf <= NEAR_POINT)
    if not seen.any():
        return none
    E = np.asarray(direct.direct_irradiance(P[seen], N[seen], bi.emitters, tracer,
                                            quality=quality)[0], np.float64)
    who = owner[seen]
    cnt = np.bincount(who, minlength=len(idx)).astype(np.float64)
    mean = np.stack([np.bincount(who, E[:, c], minlength=len(idx)) for c in range(3)], 1)
    got = cnt > 0
    return np.flatnonzero(got), mean[got] / cnt[got, None]


def partly_buried(bake_input, side, tx, tracer, faces=None):
    """Map vertices whose texel is partly inside closed geometry (next to the
    foot of a box standing on the face): ``(idx (k,), visible (k,), donor
    (k, 8))``.

    ``visible`` is the fraction of the texel's ``edge_samples`` x
    ``edge_samples`` points (those a direct bake averages where the light
    jumps, ``bake.texel_mean``) that are not buried; ``donor`` the texels
    (-1: none) whose indirect light stands for the visible part: the map vertex
    itself, or where it is buried, its unburied 8-neighbours.  A Cycles bake
    averages such a texel's points, the buried ones black: the indirect light
    there is ``visible`` times that of the visible surface.
    """
    empty = (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 8), np.int64))
    bi = bake_input
    if tracer is None or bi.edge_samples <= 1 or not tx.buried.any():
        return empty
    keys = tx.keys
    any_buried, _, closed = _around(keys, tx.buried, np.zeros(len(keys), bool))
    live = (tx.area > 0) | tx.buried
    cand = np.flatnonzero(live & (tx.buried | any_buried) & ~(tx.buried & closed))
    if not len(cand):
        return empty
    ft = faces if faces is not None else map_points.FaceTriangles.of_input(bi)
    visible = _visible_fraction(bi, ft, tx, cand, map_points.subsample_offsets(bi.edge_samples),
                                tracer, lit_normals(bi, side), scene_scale(bi), np.ones(len(cand)))
    donor = np.full((len(cand), 8), -1, np.int64)
    own = ~tx.buried[cand]
    donor[own, 0] = cand[own]
    nbc = _neighbours(keys, cand[~own])
    good = (nbc >= 0) & ~tx.buried[np.maximum(nbc, 0)] & (tx.area[np.maximum(nbc, 0)] > 0)
    donor[~own] = np.where(good, nbc, -1)
    return cand, visible, donor
