"""The baked map vertices as receivers of the indirect pass (plain arrays).

Every map vertex a direct bake evaluated stands for the part of its face
inside its cell ``[i - 1/2, i + 1/2] x [j - 1/2, j + 1/2]`` (texel units),
measured by rasterizing the face at 4 x 4 points per cell (small faces up to
16 x 16), scaled so a face's texels add up to its area.  What the scene covers
of them (texels inside closed geometry, covered at short range) is measured by
`cover`, the light emitted into closed gaps by `gap_light`.  All of it is
vectorized over the faces.

Nothing here imports Blender.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import map_points

from . import packed_keys
from . import uv_raster
from . import views as views_mod
from .cover import (COVER_REACH, HIDDEN_POINT, NEAR_POINT, RECEIVERS, burial_rays, cell_offsets, flush,
                    covered, hidden_donors, lit_normals, open_faces, scene_scale, visible_area,
                    visible_light)
from .gap_light import gap_light

__all__ = ["Texels", "texels", "texels_steps", "cell_coverage", "cell_centroids", "within", "run_steps"]

_SUB = 4                # coverage samples per cell and axis (at least)
_SUB_FACE = 1 << 16     # small faces get up to 16 x 16 per cell, this many in all
_CHUNK = 1 << 20        # coverage points rasterized at once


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
        Inside closed geometry (:func:`.cover.buried`, or :data:`.cover.COVERED` on a face that
        looks out; all False without a tracer).
    tri : (N,) int64
    bary : (N,3) float64
        The sample the direct bake took.
    open_face : (F,) bool
        Faces that mostly look out (:func:`.cover.open_faces`; None without a tracer).
    hidden : (N,) float32
        :func:`.cover.hidden_fraction` of each live map vertex (0 elsewhere, and without a
        tracer).
    near : (N,) float32
        Fraction of the same rays that meet a surface within :data:`COVER_REACH`
        texels (covered at short range: behind a picture frame; 0 elsewhere).
    donors : tuple
        ``(idx, donor)`` of :func:`.cover.hidden_donors`: map vertices that look out from
        inside geometry and the neighbour whose light each shows (None without a
        tracer); the direct and the indirect light both use it.
    radiance0_shift : tuple
        ``(idx, radiance0[donor] - radiance0[idx])`` before the substitution: what
        those texels add to their direct light to show the donor's (or their visible
        part's, ``visible_light``).
    visible_light : tuple
        ``(rows (k,), E (k, 3))``: texels covered at short range whose cell has a
        visible part, and its mean direct irradiance [W/m^2]
        (:func:`.cover.visible_light`); they show that instead of a donor's light.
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
    visible_light: tuple = None
    gap_irradiance: np.ndarray = None
    gap_power: np.ndarray = None

    def __len__(self):
        return len(self.face)

    @property
    def keys(self):
        return packed_keys.texel_keys(self.face, self.i, self.j)


def cell_coverage(bi, ft, face, i, j):
    """(n,) fraction of each map vertex's cell covered by its face (0..1), the
    faces rasterized at ``k`` x ``k`` points per cell, many faces at once (in
    chunks of about :data:`_CHUNK` points)."""
    return run_steps(_coverage_steps(bi, ft, face, i, j))


#: Points per axis over a cell whose mean places a border texel (:func:`cell_centroids`).
CENTROID_SUB = 4


def cell_centroids(bi, ft, face, i, j, points, normals):
    """Points and normals (n,3) at the centroid of the part of each map vertex's
    cell that lies on its face (:data:`CENTROID_SUB` squared points), for cells the
    face's border cuts: a texel there stands for that part, and its own map vertex
    lies on the border -- on a junction line, where rays towards the adjoining face
    run in its plane.  Where the centroid falls off the face, the on-face point
    nearest it; ``points``, ``normals`` where no point is on the face."""
    n = len(face)
    off = cell_offsets(CENTROID_SUB)
    K = len(off)
    P, N = np.array(points, np.float64), np.array(normals, np.float64)
    step = max(1, RECEIVERS // K)
    for a in range(0, n, step):
        b = min(n, a + step)
        q = np.stack([i[a:b], j[a:b]], 1).astype(np.float64)[:, None] + off[None]
        owner = np.repeat(np.arange(b - a), K)
        tri, _ = map_points.locate(bi, ft, np.repeat(face[a:b], K), q.reshape(-1, 2))
        ok = tri >= 0
        cnt = np.bincount(owner[ok], minlength=b - a)
        mean = np.stack([np.bincount(owner[ok], q.reshape(-1, 2)[ok, d], minlength=b - a)
                         for d in (0, 1)], 1) / np.maximum(cnt, 1)[:, None]
        d2 = ((q - mean[:, None]) ** 2).sum(-1).reshape(-1)
        d2 = np.where(ok, d2, np.inf).reshape(b - a, K)
        near = q[np.arange(b - a), d2.argmin(axis=1)]
        t2, b2 = map_points.locate(bi, ft, face[a:b], mean)
        miss = t2 < 0
        if miss.any():
            t3, b3 = map_points.locate(bi, ft, face[a:b][miss], near[miss])
            t2[miss], b2[miss] = t3, b3
        good = (cnt > 0) & (t2 >= 0)
        if good.any():
            Pg, Ng = map_points.geometry(bi, t2[good], b2[good])
            P[a:b][good], N[a:b][good] = Pg, Ng
    return P, N


def run_steps(gen):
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
    want = packed_keys.texel_keys(face, i, j)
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
        keys = np.unique(packed_keys.texel_keys(fs[owner[t]], x, y))   # sub-samples, once each
        sf, sx, sy = packed_keys.key_parts(keys)
        ks = kf[np.searchsorted(fs, sf)]
        cell, cnt = np.unique(packed_keys.texel_keys(sf, sx // ks, sy // ks), return_counts=True)
        at = packed_keys.find_keys(cell, want)
        ok = at >= 0
        kc = kf[np.searchsorted(fs, packed_keys.key_parts(cell[at[ok]])[0])]
        out[ok] = cnt[at[ok]] / (kc * kc)
        yield c1 / len(faces)
    return out


def texels(bake_input, result, tracer=None, faces=None, quality=1.0):
    """The baked map vertices of a direct bake as :class:`Texels` (``tracer``:
    texels inside closed geometry get no area, see :func:`.cover.buried`).

    ``faces`` (`map_points.FaceTriangles`, optional) saves rebuilding the index.
    """
    return run_steps(texels_steps(bake_input, result, tracer, faces, quality=quality))


def texels_steps(bake_input, result, tracer=None, faces=None, gap=True, quality=1.0):
    """:func:`texels` as a generator of progress fractions (returns the Texels);
    ``gap``: add :func:`gap_light` to the reflected light (with a tracer);
    ``quality``: the direct bake's (shadow rays of `cover.visible_light`)."""
    bi = bake_input
    baked = result.baked
    if baked is None or not len(baked):
        raise ValueError("indirect light: nothing was baked")
    ft = faces if faces is not None else map_points.FaceTriangles.of_input(bi)
    s = map_points.surface(bi, baked.samples(), inset=False)
    side = np.asarray(result.side)
    sign = np.where(side[s.face] == 1, -1.0, 1.0)
    alb = np.clip(map_points.albedo(bi, s), 0.0, 1.0)
    direct = np.asarray(baked.radiance, np.float64)
    cov = yield from within(_coverage_steps(bi, ft, s.face, s.i, s.j), 0.0, 0.5)
    V = bi.triangles
    tri_area = 0.5 * np.linalg.norm(np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]), axis=1)
    F = bi.n_faces
    face_area = np.bincount(np.maximum(bi.tri_face, 0), tri_area * (bi.tri_face >= 0),
                            minlength=F)
    if getattr(bi, "tri_back", None) is not None:     # back faces: their fronts' area
        face_area = face_area + np.bincount(np.maximum(bi.tri_back, 0),
                                            tri_area * (bi.tri_back >= 0), minlength=F)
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
        lit, scale = lit_normals(bi, side), scene_scale(bi)
        hf, nf = np.zeros(len(live)), np.zeros(len(live))
        reach = COVER_REACH * np.asarray(bi.views.texel_size, np.float64)[tx.face]
        g = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
        plane = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        for a in range(0, len(live), RECEIVERS):
            b = live[a:a + RECEIVERS]
            hf[a:a + len(b)], nf[a:a + len(b)] = burial_rays(
                tx.points[b], tx.normals[b], tracer, lit, scale, reach=reach[b], plane=plane)
            yield 0.5 + 0.5 * (a + len(b)) / len(live)
        tx.hidden = np.zeros(len(tx), np.float32)
        tx.hidden[live] = hf
        tx.near = np.zeros(len(tx), np.float32)
        tx.near[live] = nf
        tx.open_face = open_faces(tx.face[live], hf, bi.n_faces)
        lost = covered(hf, tx.face[live], tx.open_face)
        lost |= flush(bi, lit, tx.tri[live], tx.points[live], tx.normals[live], scale)
        tx.buried[live[lost]] = True
        tx.area = np.where(tx.buried, 0.0, tx.area)
        tx.area = visible_area(bi, tx, tracer, ft, lit, scale, area)
        # a map vertex inside geometry saw no light of its own: its texel reflects
        # (and shoots) what a neighbour that looks out reflects
        idx, donor = tx.donors = hidden_donors(tx)
        shown = tx.radiance0[donor]
        # one covered at short range shows the visible part of its cell instead
        short = np.flatnonzero((tx.near[idx] > NEAR_POINT) & (tx.hidden[idx] <= HIDDEN_POINT)
                               & ~tx.buried[idx])
        rows, E = visible_light(bi, tx, idx[short], tracer, ft, lit, scale, plane, quality)
        at = short[rows]
        tx.visible_light = idx[at], E
        shown[at] = tx.albedo[idx[at]] * E / np.pi
        tx.radiance0_shift = idx, shown - tx.radiance0[idx]
        tx.radiance0[idx] = shown
        if gap:
            # light emitted into closed gaps reaches the room through their openings
            near, tx.gap_irradiance, tx.gap_power = gap_light(bi, tx, tracer, ft, lit, scale,
                                                              area)
            tx.radiance0 = tx.radiance0 + tx.albedo * (near + tx.gap_irradiance) / np.pi
    return tx


def within(gen, lo, hi):
    """Run a generator of fractions (0..1) as the part [lo, hi] of a longer one;
    returns its return value."""
    try:
        while True:
            yield lo + (hi - lo) * next(gen)
    except StopIteration as stop:
        return stop.value
