"""The baked map vertices as receivers of the indirect pass (plain arrays).

Every map vertex a direct bake evaluated stands for the part of its face
inside its cell ``[i - 1/2, i + 1/2] x [j - 1/2, j + 1/2]`` (texel units),
measured by rasterizing the face at 4 x 4 points per cell (small faces up to
16 x 16), scaled so a face's texels add up to its area.  Texels inside closed
geometry are *buried* (:func:`buried`) and get no area.  All of it is
vectorized over the faces.

Nothing here imports Blender.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import sampling
from . import uv_raster
from . import views as views_mod
from .vectors import frame_directions
from .visibility import CAST_REL, offset_points

__all__ = ["Texels", "texels", "texels_steps", "lit_normals", "buried", "hidden_fraction",
           "partly_buried",
           "cell_coverage"]

_SUB = 4                # coverage samples per cell and axis (at least)
_SUB_FACE = 1 << 16     # small faces get up to 16 x 16 per cell, this many in all
_CHUNK = 1 << 20        # coverage points rasterized at once
_RECEIVERS = 1 << 15    # receivers of the burial test traced at once
#: Directions (cosine-spread over the hemisphere, local frame) of the burial test.
BURIAL_RAYS = 8


@dataclass
class Texels:
    """Every baked map vertex (N rows, sorted by texel key).

    Attributes
    ----------
    face, i, j : (N,) int64
    points, normals : (N,3) float64
        Surface point; unit normal of the baked side.
    albedo : (N,3) float64
    area : (N,) float64
        World area the map vertex stands for (m^2), 0 outside the face or buried.
    radiance0 : (N,3) float64
        Reflected radiance of the direct bake (baked value minus emission).
    buried : (N,) bool
        Inside closed geometry (:func:`buried`, or :data:`COVERED` on a face that
        looks out; all False without a tracer).
    tri : (N,) int64
    bary : (N,3) float64
        The sample the direct bake took.
    open_face : (F,) bool
        Faces that mostly look out (:func:`_open_faces`; None without a tracer).
    hidden : (N,) float32
        :func:`hidden_fraction` of each live map vertex (0 elsewhere, and without a
        tracer).
    near : (N,) float32
        Fraction of the same rays that meet a surface within :data:`COVER_REACH`
        texels (covered at short range: behind a picture frame; 0 elsewhere).
    donors : tuple
        ``(idx, donor)`` of :func:`hidden_donors`: map vertices that look out from
        inside geometry and the neighbour whose light each shows (None without a
        tracer); the direct and the indirect light both use it.
    radiance0_shift : tuple
        ``(idx, radiance0[donor] - radiance0[idx])`` before the substitution: what
        those texels add to their direct light to show the donor's.
    gap_irradiance : (N,3) float64
        Irradiance of the light out of closed gaps (:func:`gap_light`); its
        reflection is in ``radiance0``, the indirect pass shows it (None without).
    gap_power : (3,) float64
        Its power (W per channel, as it lands).
    """
    face: np.ndarray
    i: np.ndarray
    j: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    area: np.ndarray
    radiance0: np.ndarray
    buried: np.ndarray = None
    tri: np.ndarray = None
    bary: np.ndarray = None
    open_face: np.ndarray = None
    hidden: np.ndarray = None
    near: np.ndarray = None
    donors: tuple = None
    radiance0_shift: tuple = None
    gap_irradiance: np.ndarray = None
    gap_power: np.ndarray = None

    def __len__(self):
        return len(self.face)

    @property
    def keys(self):
        return sampling.texel_keys(self.face, self.i, self.j)


def lit_normals(bake_input, side):
    """(T,3) per scene triangle: the normal of the side its face was baked on
    (zero for triangles that were not baked); ``side`` (F,) as ``BakeResult.side``."""
    bi = bake_input
    side = np.asarray(side)
    tf = bi.tri_face
    f = np.maximum(tf, 0)
    sign = np.where(side[f] == 1, -1.0, 1.0)
    return np.where((tf >= 0)[:, None] & (side[f] >= 0)[:, None],
                    np.asarray(bi.views.normal)[f] * sign[:, None], 0.0)


def cell_coverage(bi, ft, face, i, j):
    """(n,) fraction of each map vertex's cell covered by its face (0..1), the
    faces rasterized at ``k`` x ``k`` points per cell, many faces at once (in
    chunks of about :data:`_CHUNK` points)."""
    return _run(_coverage_steps(bi, ft, face, i, j))


#: Points per axis over a cell whose mean places a border texel (:func:`cell_centroids`).
CENTROID_SUB = 4


def _cell_offsets(k):
    """(k*k, 2) offsets (texels) of a k x k grid of points centred in a cell."""
    c = (np.arange(k) + 0.5) / k - 0.5
    return np.stack(np.meshgrid(c, c, indexing="xy"), axis=-1).reshape(-1, 2)


def cell_centroids(bi, ft, face, i, j, points, normals):
    """Points and normals (n,3) at the centroid of the part of each map vertex's
    cell that lies on its face (:data:`CENTROID_SUB` squared points), for cells the
    face's border cuts: a texel there stands for that part, and its own map vertex
    lies on the border -- on a junction line, where rays towards the adjoining face
    run in its plane.  Where the centroid falls off the face, the on-face point
    nearest it; ``points``, ``normals`` where no point is on the face."""
    n = len(face)
    off = _cell_offsets(CENTROID_SUB)
    K = len(off)
    P, N = np.array(points, np.float64), np.array(normals, np.float64)
    step = max(1, _RECEIVERS // K)
    for a in range(0, n, step):
        b = min(n, a + step)
        q = np.stack([i[a:b], j[a:b]], 1).astype(np.float64)[:, None] + off[None]
        owner = np.repeat(np.arange(b - a), K)
        tri, _ = sampling.locate(bi, ft, np.repeat(face[a:b], K), q.reshape(-1, 2))
        ok = tri >= 0
        cnt = np.bincount(owner[ok], minlength=b - a)
        mean = np.stack([np.bincount(owner[ok], q.reshape(-1, 2)[ok, d], minlength=b - a)
                         for d in (0, 1)], 1) / np.maximum(cnt, 1)[:, None]
        d2 = ((q - mean[:, None]) ** 2).sum(-1).reshape(-1)
        d2 = np.where(ok, d2, np.inf).reshape(b - a, K)
        near = q[np.arange(b - a), d2.argmin(axis=1)]
        t2, b2 = sampling.locate(bi, ft, face[a:b], mean)
        miss = t2 < 0
        if miss.any():
            t3, b3 = sampling.locate(bi, ft, face[a:b][miss], near[miss])
            t2[miss], b2[miss] = t3, b3
        good = (cnt > 0) & (t2 >= 0)
        if good.any():
            Pg, Ng = sampling.geometry(bi, t2[good], b2[good])
            P[a:b][good], N[a:b][good] = Pg, Ng
    return P, N


def _run(gen):
    """The return value of a generator of progress fractions."""
    try:
        while True:
            next(gen)
    except StopIteration as stop:
        return stop.value


def _coverage_steps(bi, ft, face, i, j):
    face = np.asarray(face, np.int64)
    out = np.zeros(len(face))
    if not len(face):
        return out
    faces = np.unique(face)
    res = np.asarray(bi.views.resolution, np.int64)[faces]
    k = np.clip(np.sqrt(_SUB_FACE / np.prod(res, axis=1)).astype(np.int64), _SUB, 16)
    cost = np.cumsum(np.prod(res, axis=1) * k * k)
    cuts = np.unique(np.concatenate([[0], np.searchsorted(cost, np.arange(1, cost[-1] // _CHUNK + 1)
                                                          * _CHUNK, side="right"), [len(faces)]]))
    want = sampling.texel_keys(face, i, j)
    for c0, c1 in zip(cuts[:-1], cuts[1:]):
        fs, kf, rs = faces[c0:c1], k[c0:c1], res[c0:c1]
        tri, owner = ft.gather(fs)
        if not len(tri):
            continue
        st = views_mod.project(bi.triangles[tri].reshape(-1, 3), np.repeat(fs[owner], 3),
                               bi.views).reshape(-1, 3, 2)
        kt = kf[owner].astype(np.float64)
        sub = (st + 0.5) * kt[:, None, None]   # sub-cell centres at ((a + 0.5) / k - 0.5)
        win = np.stack([np.zeros(len(tri), np.int64), np.zeros(len(tri), np.int64),
                        rs[owner, 0] * kf[owner], rs[owner, 1] * kf[owner]], 1)
        t, y, x = uv_raster.texel_hits(sub, int(win[:, 2].max()), int(win[:, 3].max()),
                                       halfwidth=0.0, window=win)
        keys = np.unique(sampling.texel_keys(fs[owner[t]], x, y))   # sub-samples, once each
        sf, sx, sy = sampling.key_parts(keys)
        ks = kf[np.searchsorted(fs, sf)]
        cell, cnt = np.unique(sampling.texel_keys(sf, sx // ks, sy // ks), return_counts=True)
        at = sampling.find_keys(cell, want)
        ok = at >= 0
        kc = kf[np.searchsorted(fs, sampling.key_parts(cell[at[ok]])[0])]
        out[ok] = cnt[at[ok]] / (kc * kc)
        yield c1 / len(faces)
    return out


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
    return _burial_rays(points, normals, tracer, lit, scale, rays)[0]


def _burial_rays(points, normals, tracer, lit, scale, rays=BURIAL_RAYS, reach=None,
                 plane=None):
    """``(hidden, near)``: (n,) :func:`hidden_fraction` and, with ``reach`` ((n,)
    distances) and ``plane`` ((T,3) unit normals of the scene's triangles), the
    fraction of the same rays that meet, closer than that, a surface within 60
    degrees of parallel to the point's (a cover in front of it; not the floor at
    a wall's foot) (zeros without)."""
    n = len(points)
    if tracer is None or n == 0:
        return np.zeros(n), np.zeros(n)
    step = max(1, _RECEIVERS * BURIAL_RAYS // max(1, rays))
    if n > step:
        parts = [_burial_rays(points[a:a + step], normals[a:a + step], tracer, lit, scale, rays,
                              None if reach is None else reach[a:a + step], plane)
                 for a in range(0, n, step)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    from .sample_points import sobol_2d
    uv = sobol_2d(1, 1 + rays)                              # (k, 2), same for all
    # cosine-spread over an annulus (r^2 in [0.05, 0.95]: no ray grazes the surface or
    # runs along the normal), in a frame of its own: not `sample_points.cosine_hemisphere`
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


def _scale(bi):
    return float(np.ptp(bi.triangles.reshape(-1, 3), axis=0).max())


def texels(bake_input, result, tracer=None, faces=None):
    """The baked map vertices of a direct bake as :class:`Texels` (``tracer``:
    texels inside closed geometry get no area, see :func:`buried`).

    ``faces`` (`sampling.FaceTriangles`, optional) saves rebuilding the index.
    """
    return _run(texels_steps(bake_input, result, tracer, faces))


def texels_steps(bake_input, result, tracer=None, faces=None, gap=True):
    """:func:`texels` as a generator of progress fractions (returns the Texels);
    ``gap``: add :func:`gap_light` to the reflected light (with a tracer)."""
    bi = bake_input
    baked = result.baked
    if baked is None or not len(baked):
        raise ValueError("indirect light: nothing was baked")
    ft = faces if faces is not None else sampling.FaceTriangles(bi.tri_face, bi.n_faces)
    s = sampling.surface(bi, baked.samples(), inset=False)
    side = np.asarray(result.side)
    sign = np.where(side[s.face] == 1, -1.0, 1.0)
    alb = np.clip(sampling.albedo(bi, s), 0.0, 1.0)
    direct = np.asarray(baked.radiance, np.float64)
    cov = yield from within(_coverage_steps(bi, ft, s.face, s.i, s.j), 0.0, 0.5)
    V = bi.triangles
    tri_area = 0.5 * np.linalg.norm(np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]), axis=1)
    F = bi.n_faces
    face_area = np.bincount(np.maximum(bi.tri_face, 0), tri_area * (bi.tri_face >= 0),
                            minlength=F)
    total = np.bincount(s.face, cov, minlength=F)
    area = cov * np.where(total > 0, face_area / np.where(total > 0, total, 1.0), 0.0)[s.face]
    points, normals = s.points, s.normals
    part = np.flatnonzero((cov > 0) & (cov < 1.0 - 1e-9))
    if len(part):                       # cells the face's border cuts: their part on it
        points, normals = points.copy(), normals.copy()
        points[part], normals[part] = cell_centroids(bi, ft, s.face[part], s.i[part], s.j[part],
                                                     points[part], normals[part])
    tx = Texels(face=s.face, i=s.i, j=s.j, points=points, normals=normals * sign[:, None],
                albedo=alb, area=area,
                radiance0=np.maximum(direct - bi.tri_emission[s.tri], 0.0),
                buried=np.zeros(len(s), bool), tri=s.tri, bary=s.bary)
    if tracer is not None:
        live = np.flatnonzero(tx.area > 0)
        lit, scale = lit_normals(bi, side), _scale(bi)
        hf, nf = np.zeros(len(live)), np.zeros(len(live))
        reach = COVER_REACH * np.asarray(bi.views.texel_size, np.float64)[tx.face]
        g = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
        plane = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        for a in range(0, len(live), _RECEIVERS):
            b = live[a:a + _RECEIVERS]
            hf[a:a + len(b)], nf[a:a + len(b)] = _burial_rays(
                tx.points[b], tx.normals[b], tracer, lit, scale, reach=reach[b], plane=plane)
            yield 0.5 + 0.5 * (a + len(b)) / len(live)
        tx.hidden = np.zeros(len(tx), np.float32)
        tx.hidden[live] = hf
        tx.near = np.zeros(len(tx), np.float32)
        tx.near[live] = nf
        tx.open_face = _open_faces(tx.face[live], hf, bi.n_faces)
        lost = _covered(hf, tx.face[live], tx.open_face)
        tx.buried[live[lost]] = True
        tx.area = np.where(tx.buried, 0.0, tx.area)
        tx.area = visible_area(bi, tx, tracer, ft, lit, scale, area)
        # a map vertex inside geometry saw no light of its own: its texel reflects
        # (and shoots) what a neighbour that looks out reflects
        idx, donor = tx.donors = hidden_donors(tx)
        tx.radiance0_shift = idx, tx.radiance0[donor] - tx.radiance0[idx]
        tx.radiance0[idx] = tx.radiance0[donor]
        if gap:
            # light emitted into closed gaps reaches the room through their openings
            near, tx.gap_irradiance, tx.gap_power = gap_light(bi, tx, tracer, ft, lit, scale,
                                                              area)
            tx.radiance0 = tx.radiance0 + tx.albedo * (near + tx.gap_irradiance) / np.pi
    return tx


#: Points per axis over a cell that measure its visible part (:func:`visible_area`).
VISIBLE_SUB = 4
#: On a face that mostly looks out (:func:`_open_faces`), a texel whose burial rays
#: meet the unlit side of surfaces this often is buried too: coincident faces of
#: abutting boxes (a wall of piers and lintels standing on a floor) show some rays a
#: lit side where a single closed box would show none.
COVERED = 0.75
#: A face looks out when its texels' median :func:`hidden_fraction` is at most this.
OPEN_FACE = 0.25


def _open_faces(face, hf, n_faces):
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


def _covered(hf, face, open_face):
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
    off = _cell_offsets(VISIBLE_SUB)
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
        out[a:a + len(r)] = sampling.find_keys(keys, sampling.neighbour_keys(keys[r], _AROUND8))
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
    step = max(1, _RECEIVERS // K)
    vis = np.asarray(default, np.float64).copy()
    for a in range(0, len(cand), step):
        cs = cand[a:a + step]
        q = np.stack([tx.i[cs], tx.j[cs]], 1).astype(np.float64)[:, None] + off[None]
        owner = np.repeat(np.arange(len(cs)), K)
        tri, bary = sampling.locate(bi, ft, np.repeat(tx.face[cs], K), q.reshape(-1, 2))
        ok = tri >= 0
        P = np.einsum("nk,nkd->nd", bary[ok], bi.triangles[tri[ok]])
        hf = hidden_fraction(P, np.repeat(tx.normals[cs], K, axis=0)[ok], tracer, lit, scale)
        hidden = _covered(hf, np.repeat(tx.face[cs], K)[ok], tx.open_face)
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


def within(gen, lo, hi):
    """Run a generator of fractions (0..1) as the part [lo, hi] of a longer one;
    returns its return value."""
    try:
        while True:
            yield lo + (hi - lo) * next(gen)
    except StopIteration as stop:
        return stop.value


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
    ft = faces if faces is not None else sampling.FaceTriangles(bi.tri_face, bi.n_faces)
    visible = _visible_fraction(bi, ft, tx, cand, sampling.subsample_offsets(bi.edge_samples),
                                tracer, lit_normals(bi, side), _scale(bi), np.ones(len(cand)))
    donor = np.full((len(cand), 8), -1, np.int64)
    own = ~tx.buried[cand]
    donor[own, 0] = cand[own]
    nbc = _neighbours(keys, cand[~own])
    good = (nbc >= 0) & ~tx.buried[np.maximum(nbc, 0)] & (tx.area[np.maximum(nbc, 0)] > 0)
    donor[~own] = np.where(good, nbc, -1)
    return cand, visible, donor


#: Samples (point and direction) per emitter cell side for :func:`gap_light` (at most,
#: at least :data:`GAP_MIN`; fewer where there are many cells: :data:`GAP_BUDGET` in all).
GAP_SAMPLES = 1024
GAP_MIN = 64
GAP_BUDGET = 1 << 21
#: Rays a sample reflects in the gap (each with its share of the power).
GAP_BOUNCE_RAYS = 8


def _cosine_dirs(uv, N):
    """(n, 3) cosine-distributed directions about unit normals ``N`` (n, 3) from
    ``uv`` (n, 2) in (0, 1)."""
    r, phi = np.sqrt(uv[:, 0]), 2 * np.pi * uv[:, 1]
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(1 - r * r, 0.0))], 1)
    a = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    a = np.cross(N, a)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(N, a)
    return local[:, :1] * a + local[:, 1:2] * b + local[:, 2:] * N


def _hit_points(O, D, t, tri, lit):
    """Of rays ``O + t D`` that hit triangles ``tri``: (mask of hits on the lit side of a
    baked triangle, hit points, the lit normals there)."""
    hit = tri >= 0
    lit_n = lit[np.maximum(tri, 0)]
    ok = hit & (np.einsum("ij,ij->i", lit_n, D) < 0) & (np.abs(lit_n).sum(axis=1) > 0)
    P = O + np.where(hit, t, 0.0)[:, None] * D
    return ok, P, lit_n


def gap_light(bi, tx, tracer, ft, lit, scale, area):
    """Light emitted into closed gaps that leaves them through their openings:
    ``(near (N,3), far (N,3), power (3,))``, the irradiance it gives the texels
    where it lands -- within one texel of where it left (``near``: the maps cannot
    show it, it is shot only) or farther (``far``: shown by the indirect pass
    through its elements) -- and the power of both.  Their reflection goes into
    ``radiance0`` (shot by the solve).

    A light panel mounted just below a ceiling emits from its back into the gap;
    the ceiling above it is covered (:data:`HIDDEN_POINT`), so its texels neither
    show nor shoot that light.  In a path tracer part of it leaves the gap: straight
    out at grazing angles, landing on the surface within millimetres of the
    opening (there, far under one texel, the map's points do not see it), and once
    reflected by the covered surface.  This follows that light: from every side of
    an emitter's cells whose burial rays mostly meet, within one texel, the lit
    side of a point that is covered itself (a *close-covered* side), up to :data:`GAP_SAMPLES` samples (a point on the
    cell, a cosine direction) carry ``pi L A / n`` each; a sample that lands,
    within one emitter texel, on the lit side of a surface point that is not
    covered gives that power there; one that lands on a covered point is
    reflected once (the point's albedo, :data:`GAP_BOUNCE_RAYS` cosine directions)
    and gives it where it lands on a point that is not covered (at any distance).  Light landing
    farther off is the direct pass's (its points see it).  The receiving texel is
    the hit's nearest map vertex (its donor where it looks out from inside
    geometry), ``E += Phi / A``; the light straight out of the gap lands within one
    texel, in a strip of about the gap's width that no map vertex samples, so it is
    not shown (interpolated, it would light a texel-wide halo).  Light that stays in the gap, or that escapes the scene, is lost, as
    in Cycles with a black world; light reflected more than once in the gap is
    left out (two-bounce walk).
    """
    N = len(tx)
    near, add = np.zeros((N, 3)), np.zeros((N, 3))
    power = np.zeros(3)
    Le = bi.tri_emission[tx.tri]
    em = np.flatnonzero((Le.max(axis=1) > 0) & (area > 0))
    if tracer is None or not len(em):
        return near, add, power
    h = np.asarray(bi.views.texel_size, np.float64)
    # close-covered sides: most burial rays of the cell's map vertex meet, within
    # one texel, the lit side of a point that is covered itself (a ceiling above
    # the panel; not the walls beside a room's emissive corner)
    cells, signs = [], []
    from .sample_points import sobol_2d
    uv8 = sobol_2d(1, 1 + BURIAL_RAYS)
    for sign in (1.0, -1.0):
        Nn = tx.normals[em] * sign
        D = _cosine_dirs(np.tile(uv8, (len(em), 1)), np.repeat(Nn, BURIAL_RAYS, axis=0))
        O = np.repeat(offset_points(tx.points[em], Nn, scale, CAST_REL), BURIAL_RAYS, axis=0)
        t, tri, _, _ = tracer.intersect(O, D)
        close = t < np.repeat(h[tx.face[em]], BURIAL_RAYS)
        maybe = close.reshape(len(em), -1).mean(axis=1) > 0.5
        close &= np.repeat(maybe, BURIAL_RAYS)
        ok, H, Hn = _hit_points(O, D, t, tri, lit)
        ok &= close
        cov = np.zeros(len(t), bool)
        if ok.any():
            cov[ok] = hidden_fraction(H[ok], Hn[ok], tracer, lit, scale) > HIDDEN_POINT
        side = cov.reshape(len(em), -1).mean(axis=1) > 0.5
        cells.append(em[side])
        signs.append(np.full(int(side.sum()), sign))
    cells, signs = np.concatenate(cells), np.concatenate(signs)
    if not len(cells):
        return near, add, power
    S = int(np.clip(GAP_BUDGET // len(cells), GAP_MIN, GAP_SAMPLES))
    S = 1 << int(np.log2(S))
    pos = sobol_2d(1, 1 + S) - 0.5                          # offsets in the cell
    rng = np.random.default_rng(15)
    dirs = sobol_2d(1, 1 + S, shift=np.array([[0x9E3779B9, 0x7F4A7C15]], np.uint32))[0]
    dirs = dirs[rng.permutation(S)]
    uv2 = sobol_2d(1, 1 + S * GAP_BOUNCE_RAYS)[rng.permutation(S * GAP_BOUNCE_RAYS)]
    uv2 = uv2.reshape(S, GAP_BOUNCE_RAYS, 2)
    keys = tx.keys
    donor_of = np.arange(N)
    if tx.donors is not None:
        donor_of[tx.donors[0]] = tx.donors[1]
    step = max(1, _RECEIVERS // (S * GAP_BOUNCE_RAYS))
    for a in range(0, len(cells), step):
        cs, sg = cells[a:a + step], signs[a:a + step]
        owner = np.repeat(np.arange(len(cs)), S)
        q = np.stack([tx.i[cs], tx.j[cs]], 1).astype(np.float64)[:, None] + pos[None]
        tri, bary = sampling.locate(bi, ft, np.repeat(tx.face[cs], S), q.reshape(-1, 2))
        on = tri >= 0
        n_on = np.bincount(owner[on], minlength=len(cs))
        owner, tri, bary = owner[on], tri[on], bary[on]
        P, Ng = sampling.geometry(bi, tri, bary)
        # the side: the cell's baked normal times its sign (geometry() follows the view)
        Ns = Ng * np.sign(np.einsum("ij,ij->i", Ng, tx.normals[cs][owner]))[:, None] \
            * sg[owner][:, None]
        phi = np.pi * bi.tri_emission[tri] * (area[cs] / np.maximum(n_on, 1))[owner][:, None]
        D = _cosine_dirs(np.tile(dirs, (len(cs), 1))[on], Ns)
        O = offset_points(P, Ns, scale, CAST_REL)
        t, ht, u, v = tracer.intersect(O, D)
        ok, H, Hn = _hit_points(O, D, t, ht, lit)
        covered = np.zeros(len(ht), bool)
        if ok.any():
            covered[ok] = hidden_fraction(H[ok], Hn[ok], tracer, lit, scale) > HIDDEN_POINT
        reach = h[tx.face[cs]][owner]
        first = ok & ~covered & (t < reach)                 # out of the gap, near it
        _deposit(bi, tx, keys, donor_of, near, power, H[first], ht[first], phi[first])
        bounce = np.flatnonzero(ok & covered)
        if len(bounce):                                      # reflected once in the gap
            M = GAP_BOUNCE_RAYS
            rho = np.clip(bi.tri_albedo[ht[bounce]], 0.0, 1.0)
            k = np.tile(np.arange(S), len(cs))[on][bounce]   # each sample's M directions
            D2 = _cosine_dirs(uv2[k].reshape(-1, 2), np.repeat(Hn[bounce], M, axis=0))
            O2 = np.repeat(offset_points(H[bounce], Hn[bounce], scale, CAST_REL), M, axis=0)
            t2, ht2, _, _ = tracer.intersect(O2, D2)
            ok2, H2, Hn2 = _hit_points(O2, D2, t2, ht2, lit)
            if ok2.any():
                cov2 = hidden_fraction(H2[ok2], Hn2[ok2], tracer, lit, scale) > HIDDEN_POINT
                out = np.flatnonzero(ok2)[~cov2]
                _deposit(bi, tx, keys, donor_of, add, power, H2[out], ht2[out],
                         np.repeat(rho * phi[bounce] / M, M, axis=0)[out])
    return near, add, power


def _deposit(bi, tx, keys, donor_of, add, power, P, tri, phi):
    """Give power ``phi`` (k, 3) arriving at points ``P`` on triangles ``tri`` to the
    nearest map vertex of their face (its donor where it has one) as irradiance
    ``phi / A`` (into ``add``); ``power`` sums what was given."""
    if not len(P):
        return
    f = bi.tri_face[tri]
    good = f >= 0
    st = views_mod.project(P[good], f[good], bi.views)
    ij = np.rint(st).astype(np.int64)
    at = np.full(len(P), -1, np.int64)
    inside = (ij >= 0).all(axis=1)
    k = np.flatnonzero(good)[inside]
    at[k] = sampling.find_keys(keys, sampling.texel_keys(f[good][inside], ij[inside, 0],
                                                         ij[inside, 1]))
    ok = at >= 0
    r = donor_of[at[ok]]
    keep = tx.area[r] > 0
    r, ph = r[keep], phi[ok][keep]
    np.add.at(add, r, ph / tx.area[r][:, None])
    power += ph.sum(axis=0)
