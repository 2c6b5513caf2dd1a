"""Inter-reflection on top of a direct bake, on the maps themselves.

The report's future work (§6): run the energy distribution on the shadow maps
instead of on patches.  Three levels, all made of map vertices:

* **texels** -- every map vertex a direct bake evaluated (N of them); what
  the maps finally hold.  Each stands for the part of its face inside its
  cell ``[i - 1/2, i + 1/2] x [j - 1/2, j + 1/2]`` (texel units), measured
  by rasterizing the face at 4 x 4 (small faces up to 16 x 16) points per
  cell, scaled so a face's texels add up to its area.
* **elements** -- every ``stride``-th map vertex of a face (plus its last
  row and column): the receivers of the progressive-refinement solve
  (:class:`.radiosity.Solver`).  A texel belongs to its nearest element;
  an element's area, albedo and first-bounce radiance are the area-weighted
  sums/means of its texels', so the first bounce shoots exactly the power the
  direct bake reflected.
* **patches** -- blocks of ``patch`` x ``patch`` elements: the shooters, as
  the rectangle their texels' cells cover, cut to the face's convex hull and
  to the hull of the cells that have area (no light from behind a
  neighbouring wall or from under a box standing on the face).  A patch's
  factors are those of its pieces on the face's own triangles (exact for a
  skewed quad or a curved cluster, whose view plane cuts through the
  surface); its shadow rays aim at the view-plane polygon moved to the
  front of the surface, so they do not stop on it.

Texels inside closed geometry are *buried* (:func:`buried`) and get no area.
Shots carry occluded analytic factors (:mod:`.occlusion`); a patch's factor
column is computed once and reused when it shoots again.  After the solve,
each texel's indirect irradiance is interpolated bilinearly from the four
elements around it, plus a **near-field** correction for the patches within
``near`` element spacings: there the patch's uniform radiance is replaced by
its elements' (``pi sum_e S_e F(texel -> cell e)`` minus the interpolated
patch term).  Where the four elements differ by more than ``refine``
(relative, Rec. 709 luminance) -- shadow and contact edges -- or one is
missing, the texel **gathers** exactly: ``E = pi sum_m F(texel -> patch m)
L_m``, ``L_m`` the total radiance patch m shot, the same sum the solve
computes at elements.

Cost: the solve is elements x patches factors (each with a few shadow rays),
the texel stage near pairs x elements per patch plus gathered texels x
patches: both grow as N (element and patch counts are bounded by
``max_elements``), not N^2.  ``bench/bench_indirect.py`` measures it.

Everything is deterministic: factors sample by receiver position
(:mod:`.occlusion`), patches are chosen by power with index tie-breaks, and
factor batches are grouped the same way on every executor.

Nothing here imports Blender.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass

import numpy as np

from . import bake as bake_mod
from . import emitters
from . import radiosity
from . import uv_raster
from . import views as views_mod
from .formfactor import distinct_vertices

__all__ = ["Texels", "texels", "Indirect", "add_to_pages", "choose_stride"]

_SUB = 4          # coverage samples per cell and axis (at least)
_SUB_BUDGET = 1 << 16   # coverage samples per face (small faces get up to 16 x 16)


@dataclass
class Texels:
    """Every baked map vertex (plain arrays, N rows).

    Attributes
    ----------
    face, i, j : (N,) int64
    points, normals : (N,3) float64
        Surface point; unit normal of the baked side.
    albedo : (N,3) float64
    area : (N,) float64
        World area the map vertex stands for (m^2), 0 outside the face.
    radiance0 : (N,3) float64
        Reflected radiance of the direct bake (page value minus emission).
    buried : (N,) bool
        Inside closed geometry (:func:`buried`; all False without a tracer).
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

    def __len__(self):
        return len(self.face)


def _cell_coverage(bi, f, s):
    """(n,) fraction of each sample's cell covered by face ``f`` (0..1)."""
    ru, rv = (int(x) for x in bi.views.resolution[f])
    tris = np.flatnonzero(bi.tri_face == f)
    st = views_mod.project(bi.triangles[tris].reshape(-1, 3),
                           np.full(3 * len(tris), f), bi.views).reshape(-1, 3, 2)
    k = int(np.clip(np.sqrt(_SUB_BUDGET / (ru * rv)), _SUB, 16))   # finer for small faces
    sub = (st + 0.5) * k              # sub-cell centres at ((a + 0.5) / k - 0.5)
    cov = uv_raster.coverage(sub, ru * k, rv * k, ids=np.zeros(len(tris)),
                             halfwidth=0.0) > 0
    frac = cov.reshape(rv, k, ru, k).mean(axis=(1, 3))
    return frac[s.j, s.i]


#: Directions (cosine-spread over the hemisphere, local frame) of the burial test.
_BURIAL_RAYS = 8


def buried(points, normals, tracer, lit_normals, scale):
    """(n,) bool: texels inside closed geometry (under a box resting on a floor,
    the part of a wall inside another wall): every test ray hits a baked
    surface from its unlit side.

    ``lit_normals`` (T,3): per scene triangle, the normal of the side its face
    was baked on (zero for triangles that are not baked: they never bury).
    Winding does not matter.  Such texels neither receive nor reflect light;
    they get no area, so patches do not shoot from under the objects on them.
    """
    n = len(points)
    if tracer is None or n == 0:
        return np.zeros(n, bool)
    from .occlusion import sobol_2d
    uv = sobol_2d(1, 1 + _BURIAL_RAYS)                      # (k, 2), same for all
    r, phi = np.sqrt(0.05 + 0.9 * uv[:, 0]), 2 * np.pi * uv[:, 1]
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - r * r)], 1)
    N = normals
    a = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    a = np.cross(N, a)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(N, a)
    D = (local[None, :, :1] * a[:, None] + local[None, :, 1:2] * b[:, None]
         + local[None, :, 2:] * N[:, None]).reshape(-1, 3)
    O = np.repeat(points + 1e-6 * scale * N, len(local), axis=0)
    _, tri, _, _ = tracer.intersect(O, D)
    hit = tri >= 0
    back = np.zeros(len(tri), bool)
    back[hit] = np.einsum("ij,ij->i", lit_normals[tri[hit]], D[hit]) > 0
    return back.reshape(n, -1).all(axis=1)


def lit_normals(bake_input, result):
    """(T,3) per scene triangle: the normal of the side its face was baked on
    (zero for triangles that were not baked)."""
    bi = bake_input
    side = np.asarray(result.side)
    tf = bi.tri_face
    f = np.maximum(tf, 0)
    sign = np.where(side[f] == 1, -1.0, 1.0)
    return np.where((tf >= 0)[:, None] & (side[f] >= 0)[:, None],
                    np.asarray(bi.views.normal)[f] * sign[:, None], 0.0)


def texels(bake_input, result, tracer=None):
    """The baked map vertices of a direct bake as :class:`Texels` (``tracer``:
    texels inside closed geometry get no area, see :func:`buried`)."""
    bi, atlas = bake_input, bake_input.atlas
    parts = []
    tri_area = 0.5 * np.linalg.norm(np.cross(bi.triangles[:, 1] - bi.triangles[:, 0],
                                             bi.triangles[:, 2] - bi.triangles[:, 0]), axis=1)
    for f in np.flatnonzero(np.asarray(result.side) >= 0).tolist():
        s = bake_mod.sample_face(bi, f)
        if not len(s.texel):
            continue
        sign = -1.0 if result.side[f] == 1 else 1.0
        ox, oy = (int(x) for x in atlas.offset[f])
        page = result.pages[int(atlas.page[f])]
        direct = page[oy + s.j, ox + s.i, :3].astype(np.float64)
        cov = _cell_coverage(bi, f, s)
        total = cov.sum()
        area = cov * (tri_area[bi.tri_face == f].sum() / total) if total > 0 else cov
        parts.append((np.full(len(s.texel), f, np.int64), s.i, s.j, s.points,
                      s.normals * sign, bake_mod._albedo(bi, s), area,
                      np.maximum(direct - bi.tri_emission[s.tri], 0.0)))
    if not parts:
        raise ValueError("indirect light: nothing was baked")
    cols = [np.concatenate(c) for c in zip(*parts)]
    cols[5] = np.clip(cols[5], 0.0, 1.0)
    tx = Texels(*cols)
    tx.buried = np.zeros(len(tx), bool)
    if tracer is not None:
        scale = float(np.ptp(bi.triangles.reshape(-1, 3), axis=0).max())
        lost = buried(tx.points, tx.normals, tracer, lit_normals(bi, result), scale) \
            & (tx.area > 0)
        tx.buried = lost
        if lost.any():
            keep = tx.area.copy()
            keep[lost] = 0.0
            tx.area = keep
    return tx


def partly_buried(bake_input, result, tx, tracer):
    """Map vertices whose texel is partly inside closed geometry (next to the
    foot of a box standing on the face): ``(idx (k,), visible (k,), donor
    (k, 8))``.

    ``visible`` is the fraction of the texel's ``edge_samples`` x
    ``edge_samples`` points (those a direct bake averages where the light
    jumps, :func:`.bake.texel_mean`) that are not buried; ``donor`` the texels
    (-1: none) whose indirect light stands for the visible part: the map vertex
    itself, or where it is buried, its unburied 8-neighbours.  A Cycles bake
    averages such a texel's points, the buried ones black: the indirect light
    there is ``visible`` times that of the visible surface.
    """
    empty = (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 8), np.int64))
    bi = bake_input
    if tracer is None or bi.edge_samples <= 1 or not tx.buried.any():
        return empty
    N = len(tx)
    code = (tx.face << 42) | (tx.j << 21) | tx.i
    order = np.argsort(code, kind="stable")
    sc = code[order]
    nb = np.array([(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx])

    def lookup(i, j, f):
        want = (f << 42) | (j << 21) | i
        at = np.minimum(np.searchsorted(sc, want), N - 1)
        hit = (sc[at] == want) & (i >= 0) & (j >= 0)
        return np.where(hit, order[at], -1)

    ni = tx.i[:, None] + nb[None, :, 1]
    nj = tx.j[:, None] + nb[None, :, 0]
    nbr = lookup(ni, nj, np.repeat(tx.face[:, None], 8, axis=1))        # (N, 8)
    nb_buried = np.where(nbr >= 0, tx.buried[np.maximum(nbr, 0)], False)
    live = (tx.area > 0) | tx.buried
    cand = np.flatnonzero(live & (tx.buried | nb_buried.any(axis=1))
                          & ~(tx.buried & (nb_buried | (nbr < 0)).all(axis=1)))
    if not len(cand):
        return empty
    off = bake_mod.subsample_offsets(bi.edge_samples)
    K = len(off)
    vis = np.zeros(len(cand))
    cnt = np.zeros(len(cand))
    lit = lit_normals(bi, result)
    scale = float(np.ptp(bi.triangles.reshape(-1, 3), axis=0).max())
    for f in np.unique(tx.face[cand]).tolist():
        sel = np.flatnonzero(tx.face[cand] == f)
        c = cand[sel]
        q = (np.stack([tx.i[c], tx.j[c]], 1).astype(np.float64)[:, None] + off[None])
        tri, bary = bake_mod._locate(bi, None, f, q.reshape(-1, 2))
        owner = np.repeat(sel, K)
        ok = tri >= 0
        P = np.einsum("nk,nkd->nd", bary[ok], bi.triangles[tri[ok]])
        Nrm = np.repeat(tx.normals[c], K, axis=0)[ok]
        out = buried(P, Nrm, tracer, lit, scale)
        np.add.at(cnt, owner[ok], 1.0)
        np.add.at(vis, owner[ok], (~out).astype(np.float64))
    visible = np.where(cnt > 0, vis / np.maximum(cnt, 1.0), 1.0)
    donor = np.full((len(cand), 8), -1, np.int64)
    own = ~tx.buried[cand]
    donor[own, 0] = cand[own]
    nbc = nbr[cand[~own]]
    good = (nbc >= 0) & ~tx.buried[np.maximum(nbc, 0)] & (tx.area[np.maximum(nbc, 0)] > 0)
    donor[~own] = np.where(good, nbc, -1)
    return cand, visible, donor


def choose_stride(n_texels, max_elements):
    """Element stride (>= 1) giving about ``max_elements`` elements."""
    return max(1, int(np.ceil(np.sqrt(n_texels / max(1, int(max_elements))))))


def _grid(res, stride):
    """Element indices along one axis: 0, stride, ..., and res - 1."""
    return np.unique(np.concatenate([np.arange(0, res, stride), [res - 1]]))


def _nearest(grid, x):
    """Index into ``grid`` of the nearest entry to each ``x``."""
    mid = 0.5 * (grid[1:] + grid[:-1])
    return np.searchsorted(mid, x, side="left")


def _area2(p):
    """Area of a 2-D polygon (K,2) (shoelace, absolute)."""
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _convex_hull(points):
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


def _clip_convex(poly, hull):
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


def _newell(polys):
    """(M,3) Newell normals (twice the area) of (M,K,3) polygons."""
    return np.cross(polys, np.roll(polys, -1, axis=1)).sum(axis=1)


@dataclass
class HitItems:
    """What a ray hit, as a patch of the solve (for the hemicube).

    A hit on the baked side of a baked face belongs to the item (patch) of
    the element of the map vertex nearest the hit point in the face's map; a
    hit on the back of a surface, or on a triangle that was not baked, to
    nothing (-1).  Plain arrays (``vars(items)`` rebuilds it in a worker
    process); it has the fields :func:`.views.project` reads.

    Attributes
    ----------
    tri_face : (T,) int64
    lit : (T,3) float64
        :func:`lit_normals`.
    centre, u_axis, v_axis : (F,3) float64
    origin : (F,2) float64
    texel_size : (F,) float64
        The faces' views (see :func:`.views.project`).
    start, width, height : (F,) int64
        Where face f's map starts in ``element``, its ``res_u`` and ``res_v``.
    element : (sum res_u res_v,) int64
        Element of every map vertex of the baked faces (-1: none).
    item : (Ne,) int64
        The item of each element (its patch).
    """

    tri_face: np.ndarray
    lit: np.ndarray
    centre: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    origin: np.ndarray
    texel_size: np.ndarray
    start: np.ndarray
    width: np.ndarray
    height: np.ndarray
    element: np.ndarray
    item: np.ndarray

    def __call__(self, origins, dirs, t, tri):
        """Item (r,) of each ray's first hit (``tri`` >= 0 at distance ``t``)."""
        out = np.full(len(tri), -1, np.int64)
        f = self.tri_face[tri]
        front = (f >= 0) & (np.einsum("ij,ij->i", self.lit[tri], dirs) < 0)
        k = np.flatnonzero(front)
        if not len(k):
            return out
        fk = f[k]
        st = views_mod.project(origins[k] + t[k, None] * dirs[k], fk, self)  # view fields
        i = np.clip(np.rint(st[:, 0]), 0, self.width[fk] - 1).astype(np.int64)
        j = np.clip(np.rint(st[:, 1]), 0, self.height[fk] - 1).astype(np.int64)
        e = self.element[self.start[fk] + j * self.width[fk] + i]
        out[k] = np.where(e >= 0, self.item[np.maximum(e, 0)], -1)
        return out


def _hemicube_worker(ref, points, normals, items, n_items, res):
    from .hemicube import receiver_rows
    tracer = _tracer_for(ref)
    return receiver_rows(points, normals, tracer, HitItems(**items), n_items, res,
                         offset=_HC_OFFSET * tracer.scale)


#: Largest gain on what elements pass on of a shot (its measured reach over the
#: factors' sum; a shot is never passed on above what lands, however small the sum).
REACH_CLIP = 1.5
#: Hemicube ray origins leave the receiver's surface by this fraction of the scene size.
_HC_OFFSET = 1e-6


class Indirect:
    """Inter-reflection solve for a finished direct bake.

    Parameters
    ----------
    bake_input : bake.BakeInput
    result : bake.BakeResult
        The direct bake (its pages are not modified).
    tracer : visibility tracer, optional
        None: no occlusion (convex scenes, tests).
    threshold : float
        Stop when the unshot power is below this fraction of the first
        bounce's (the direct bake's reflected power).
    bounces : int, optional
        Indirect bounces at most (None: until ``threshold``).
    ambient : bool
        Add Cohen's ambient term for the light not yet shot (previews).
    max_elements, patch : int
        Element budget and patch size in elements.
    refine : float
        Texels whose four elements differ by more than this (relative
        luminance spread) gather from every patch (shadow and contact edges).
    near : float
        Patches closer than this many element spacings (plus their own
        radius) to a texel get the near-field correction.
    min_samples, max_samples : int
        Shadow rays per receiver and patch.
    batch : int
        Patches shot per step.
    executor : executors.Executor, optional
        Where factor batches run (a :class:`.executors.ProcessExecutor`
        spreads them over its workers); default: in this process.  The maps
        do not depend on it.
    form_factors : {'analytic', 'hemicube'}
        How shots find their receivers.  'analytic': occluded analytic
        factors (:mod:`.occlusion`, the default).  'hemicube': Cohen and
        Greenberg's hemicube at every element, cast by rays
        (:func:`.hemicube.receiver_rows`): one item buffer per element gives
        its factors to all patches at once.  The texel stage is the same for
        both (near field and exact gathers with analytic factors).  Needs a
        tracer.
    hemicube_res : int
        Hemicube resolution (even; ``3 res^2`` rays per receiver).
    reach_rays : int
        Analytic factors: rays per patch that measure the share of its light
        landing on a receiving surface (:func:`patch_reach`); what the
        elements pass on of a shot is scaled to that share
        (``radiosity.Solver.transfer``, gain at most ``REACH_CLIP``), what they
        show is not.  Elements sample irradiance at points, which beside a
        junction miss much of what a patch sends into the corner or overshoot
        it (a closed room lost 0.5 % of every shot, ~1.5 % of its bounce
        light in all); the texels' interpolation integrates a shot better
        than the elements' sum, so the maps keep the factors' own light.
        0: off.
    """

    def __init__(self, bake_input, result, tracer=None, threshold=0.01, bounces=None,
                 ambient=False, max_elements=4096, patch=2, near=2.0, refine=0.5,
                 min_samples=4, max_samples=16, batch=16, executor=None,
                 form_factors="analytic", hemicube_res=32, reach_rays=1024):
        if form_factors not in ("analytic", "hemicube"):
            raise ValueError(f"form_factors must be 'analytic' or 'hemicube', "
                             f"not {form_factors!r}")
        if form_factors == "hemicube" and tracer is None:
            raise ValueError("hemicube form factors need a tracer")
        self.form_factors = form_factors
        self.hemicube_res = int(hemicube_res)
        if self.hemicube_res < 2 or self.hemicube_res % 2:
            raise ValueError("hemicube_res must be an even integer >= 2")
        self._hc_columns = None
        self.reach_rays = int(reach_rays)
        self._reach_all = None                  # (M,) patch_reach of every patch, once
        self.input = bake_input
        self.result = result
        self.tracer = tracer
        self.near = float(near)
        self.refine = float(refine)
        self.near_pairs = 0
        self.min_samples, self.max_samples = int(min_samples), int(max_samples)
        tx = self.texels = texels(bake_input, result, tracer)
        self.stride = choose_stride(len(tx), max_elements)
        self._build_elements(int(patch))
        origin, u, v, h = radiosity.face_frames(bake_input.views)
        rc = radiosity.Receivers(
            points=tx.points[self.element_texel], normals=tx.normals[self.element_texel],
            albedo=self._mean(tx.albedo), area=self._sum(tx.area), face=tx.face[self.element_texel],
            ij=np.stack([tx.i, tx.j], 1)[self.element_texel], face_origin=origin,
            face_u=u, face_v=v, face_texel=h,
            radiance0=self._mean(tx.radiance0))
        self.elements = rc
        self.pool = FactorPool(bake_input.triangles, tracer, executor, min_samples,
                               max_samples)
        patch_of, poly, area, self.patch_contours = self._patches(rc)
        self.solver = radiosity.Solver(
            rc, tracer, threshold=threshold, bounces=bounces, ambient=ambient,
            patches=(patch_of, poly, area), batch=batch, min_samples=min_samples,
            max_samples=max_samples, columns=self._columns)
        self.refined = 0
        self.final_irradiance = None
        self.solver_polygons = self.solver.polygons

    # -- levels ---------------------------------------------------------------
    def _build_elements(self, q):
        tx, views = self.texels, self.input.views
        N = len(tx)
        el_key = np.empty(N, np.int64)          # (face, a, b) of the nearest grid node
        self._grids = {}
        for f in np.unique(tx.face).tolist():
            sel = np.flatnonzero(tx.face == f)
            ru, rv = (int(x) for x in views.resolution[f])
            gu, gv = _grid(ru, self.stride), _grid(rv, self.stride)
            self._grids[f] = (gu, gv)
            a, b = _nearest(gu, tx.i[sel]), _nearest(gv, tx.j[sel])
            el_key[sel] = (f << 42) + (a << 21) + b
        # element = the texel sitting on a grid node
        on_node = np.zeros(N, bool)
        for f, (gu, gv) in self._grids.items():
            sel = np.flatnonzero(tx.face == f)
            on_node[sel] = np.isin(tx.i[sel], gu) & np.isin(tx.j[sel], gv)
        node_key = np.where(on_node, el_key, -1)
        nodes = np.flatnonzero(on_node)
        nodes = nodes[np.argsort(node_key[nodes], kind="stable")]
        keys = node_key[nodes]
        # texels whose node has no texel: the nearest element of their face
        at = np.searchsorted(keys, el_key)
        ok = (at < len(keys)) & (keys[np.minimum(at, len(keys) - 1)] == el_key)
        of = np.where(ok, at, -1)
        for f in np.unique(tx.face[~ok]).tolist():
            lost = np.flatnonzero(~ok & (tx.face == f))
            cand = np.flatnonzero(tx.face[nodes] == f)
            if not len(cand):
                continue                           # the face has no element at all
            d = ((tx.i[lost, None] - tx.i[nodes[cand]][None]) ** 2
                 + (tx.j[lost, None] - tx.j[nodes[cand]][None]) ** 2)
            of[lost] = cand[np.argmin(d, axis=1)]
        keep = of >= 0
        # an element whose node has no area (buried under an object, off the face)
        # receives at its texel of largest area instead, nearest the node on ties:
        # a buried point would receive nothing for the area it stands for
        nodes = nodes.copy()
        dead = np.flatnonzero(tx.area[nodes] <= 0)
        if len(dead):
            mine = np.flatnonzero(keep & (tx.area > 0) & np.isin(of, dead))
            if len(mine):
                e = of[mine]
                d2 = (tx.i[mine] - tx.i[nodes[e]]) ** 2 + (tx.j[mine] - tx.j[nodes[e]]) ** 2
                order = np.lexsort((d2, -tx.area[mine], e))       # per element: best first
                first = np.r_[True, e[order][1:] != e[order][:-1]]
                nodes[e[order][first]] = mine[order][first]
        self.element_texel = nodes                  # (Ne,) texel index of each element
        self.element_of_texel = of                  # (N,) element of each texel, -1: none
        ab = np.stack([(keys >> 21) & ((1 << 21) - 1), keys & ((1 << 21) - 1)], 1)
        self.element_ab = ab                        # (Ne,2) grid indices of each element
        self._q = q
        self._texel_ok = keep

    def _sum(self, x):
        of, ok = self.element_of_texel, self._texel_ok
        Ne = len(self.element_texel)
        x = np.asarray(x, np.float64)
        if x.ndim == 1:
            return np.bincount(of[ok], x[ok], minlength=Ne)
        return np.stack([np.bincount(of[ok], x[ok, c], minlength=Ne)
                         for c in range(x.shape[1])], 1)

    def _mean(self, x):
        """Area-weighted mean over each element's texels (own value if no area)."""
        w = self.texels.area
        num = self._sum(np.asarray(x) * w[:, None])
        den = self._sum(w)
        own = np.asarray(x, np.float64)[self.element_texel]
        return np.where(den[:, None] > 0, num / np.where(den > 0, den, 1.0)[:, None], own)

    def _patches(self, rc, q=None):
        """(patch_of (Ne,), polygons (M,K,3), areas (M,), contours) for the
        solver: blocks of ``q`` x ``q`` elements (default ``patch``).

        ``polygons`` lie in the face's view plane, moved to the front of the
        surface: shadow rays aim at them.  ``contours[m]`` (p, K', 3) is the same
        patch on the face's own triangles (one piece per triangle it covers;
        one piece on a planar face): its factors are what the patch receives and
        shoots (:func:`factor_groups`).
        """
        tx, views = self.texels, self.input.views
        q = self._q if q is None else q
        f_el = tx.face[self.element_texel]
        key = (f_el << 42) + ((self.element_ab[:, 0] // q) << 21) + self.element_ab[:, 1] // q
        uniq, patch_of = np.unique(key, return_inverse=True)
        patch_of = patch_of.reshape(-1)
        M = len(uniq)
        # bounds of the texels of each patch (through their elements); texels with
        # area only, where the patch has some (buried texels under an object standing
        # on the face, or texels off the face, would shoot from where no surface is)
        ok = self._texel_ok
        p_all = patch_of[self.element_of_texel[ok]]
        lit_of = np.zeros(M, bool)
        lit_of[p_all[tx.area[ok] > 0]] = True
        ok = ok & ((tx.area > 0) | ~lit_of[patch_of[np.maximum(self.element_of_texel, 0)]])
        p_tx = patch_of[self.element_of_texel[ok]]
        big = np.iinfo(np.int64).max
        lo_i = np.full(M, big); hi_i = np.full(M, -big)
        lo_j = np.full(M, big); hi_j = np.full(M, -big)
        np.minimum.at(lo_i, p_tx, tx.i[ok]); np.maximum.at(hi_i, p_tx, tx.i[ok])
        np.minimum.at(lo_j, p_tx, tx.j[ok]); np.maximum.at(hi_j, p_tx, tx.j[ok])
        pf = uniq >> 42
        ext = np.asarray(views.extent, np.float64)[pf] / np.asarray(views.texel_size)[pf, None]
        s0 = np.clip(lo_i - 0.5, 0.0, ext[:, 0]); s1 = np.clip(hi_i + 0.5, 0.0, ext[:, 0])
        t0 = np.clip(lo_j - 0.5, 0.0, ext[:, 1]); t1 = np.clip(hi_j + 0.5, 0.0, ext[:, 1])
        # a patch of texels that all lie beyond the face's rectangle keeps its cells
        flat = (s1 - s0 < 1e-6) | (t1 - t0 < 1e-6)
        s0[flat], s1[flat] = lo_i[flat] - 0.5, hi_i[flat] + 0.5
        t0[flat], t1[flat] = lo_j[flat] - 0.5, hi_j[flat] + 0.5
        poly, area, flat2 = self._clipped(rc, pf, s0, s1, t0, t1, patch_of,
                                          self._cell_hulls(ok, p_tx, M))
        contours = self._on_surface(pf, flat2, poly)
        # A face that is not quite planar (a skewed quad, a clustered curve) bulges
        # off its view plane: move each patch to the front of its own surface, or
        # shadow rays towards it would stop on that surface.
        n = _newell(poly)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        p_tx = patch_of[self.element_of_texel[ok]]
        d = np.einsum("ij,ij->i", tx.points[ok] - poly[p_tx, 0], n[p_tx])
        lift = np.zeros(M)
        np.maximum.at(lift, p_tx, d)
        for m, c in enumerate(contours):      # the surface over the whole patch, not
            lift[m] = max(lift[m], float(((c.reshape(-1, 3) - poly[m, 0]) @ n[m]).max()))
        poly = poly + (lift[:, None] * n)[:, None, :]
        return patch_of, poly, area, contours

    def _face_triangles_2d(self, f):
        """Face ``f``'s triangles in texel units (T,3,2) and world space (T,3,3),
        or None when the face is planar (its view plane holds them)."""
        cache = self.__dict__.setdefault("_tri2d", {})
        if f not in cache:
            bi = self.input
            tris = bi.triangles[bi.tri_face == f]
            views, rc = bi.views, self.elements
            n = np.cross(rc.face_u[f], rc.face_v[f])
            n /= np.linalg.norm(n)
            dev = np.abs((tris.reshape(-1, 3) - rc.face_origin[f]) @ n).max() if len(tris) else 0.0
            if dev <= 1e-4 * rc.face_texel[f]:
                cache[f] = None
            else:
                st = views_mod.project(tris.reshape(-1, 3), np.full(3 * len(tris), f),
                                       views).reshape(-1, 3, 2)
                cache[f] = (st, tris)
        return cache[f]

    def _on_surface(self, pf, flat2, poly):
        """Per patch, its 2-D polygon (texel units) cut by each triangle of a
        non-planar face and mapped onto that triangle: (p, K, 3) pieces;
        planar faces: the view-plane polygon itself (1, K, 3)."""
        out = []
        for k, f in enumerate(pf.tolist()):
            tri = self._face_triangles_2d(f)
            if tri is None:
                out.append(poly[k][None].copy())
                continue
            st, xyz = tri
            c = flat2[k]
            lo, hi = c.min(axis=0), c.max(axis=0)
            near = np.flatnonzero((st.min(axis=1) <= hi).all(axis=1)
                                  & (st.max(axis=1) >= lo).all(axis=1))
            pieces = []
            for t in near.tolist():
                a, b, d = st[t]
                if (b - a)[0] * (d - a)[1] - (b - a)[1] * (d - a)[0] < 0:
                    b, d = d, b
                    A, B, D = xyz[t][0], xyz[t][2], xyz[t][1]
                else:
                    A, B, D = xyz[t]
                piece = _clip_convex(c, np.array([a, b, d]))
                if len(piece) < 3 or _area2(piece) <= 1e-12 * max(_area2(c), 1e-300):
                    continue
                M2 = np.array([b - a, d - a]).T                 # st = a + M2 @ (x, y)
                xy = np.linalg.solve(M2, (piece - a).T).T
                pieces.append(A + xy[:, :1] * (B - A) + xy[:, 1:] * (D - A))
            if not pieces:
                out.append(poly[k][None].copy())
                continue
            K = max(len(q) for q in pieces)
            arr = np.stack([np.concatenate([q, np.repeat(q[-1:], K - len(q), axis=0)])
                            for q in pieces])
            # same front as the view-plane polygon
            flip = np.einsum("ij,j->i", _newell(arr), _newell(poly[k][None])[0]) < 0
            arr[flip] = arr[flip][:, ::-1]
            out.append(arr)
        return out

    def _hull(self, f):
        """2-D convex hull (K,2), counter-clockwise, of face ``f`` in texel units."""
        cache = self.__dict__.setdefault("_hulls", {})
        if f not in cache:
            bi = self.input
            tris = np.flatnonzero(bi.tri_face == f)
            st = views_mod.project(bi.triangles[tris].reshape(-1, 3),
                                   np.full(3 * len(tris), f), bi.views)
            cache[f] = _convex_hull(st)
        return cache[f]

    def _cell_hulls(self, ok, p_tx, M):
        """Per patch, the convex hull (K,2) of the cells of its texels ``ok``
        (texel units; from the first and last texel of each row); None where
        they fill their bounding rectangle (most patches)."""
        tx = self.texels
        i, j = tx.i[ok], tx.j[ok]
        big = np.iinfo(np.int64).max
        lo_i, hi_i = np.full(M, big), np.full(M, -big)
        lo_j, hi_j = np.full(M, big), np.full(M, -big)
        np.minimum.at(lo_i, p_tx, i); np.maximum.at(hi_i, p_tx, i)
        np.minimum.at(lo_j, p_tx, j); np.maximum.at(hi_j, p_tx, j)
        n = np.bincount(p_tx, minlength=M)
        full = (n > 0) & (n == (hi_i - lo_i + 1) * (hi_j - lo_j + 1))
        key = p_tx * (1 << 22) + j
        rows, inv = np.unique(key, return_inverse=True)
        inv = inv.reshape(-1)
        lo = np.full(len(rows), np.iinfo(np.int64).max)
        hi = np.full(len(rows), np.iinfo(np.int64).min)
        np.minimum.at(lo, inv, i)
        np.maximum.at(hi, inv, i)
        pr, jr = rows >> 22, rows & ((1 << 22) - 1)
        pts = np.concatenate([np.stack([lo - 0.5, jr - 0.5], 1), np.stack([lo - 0.5, jr + 0.5], 1),
                              np.stack([hi + 0.5, jr - 0.5], 1), np.stack([hi + 0.5, jr + 0.5], 1)])
        owner = np.concatenate([pr] * 4)
        order = np.argsort(owner, kind="stable")
        cuts = np.searchsorted(owner[order], np.arange(M + 1))
        return [None if full[m] else _convex_hull(pts[order[cuts[m]:cuts[m + 1]]])
                for m in range(M)]

    def _clipped(self, rc, pf, s0, s1, t0, t1, patch_of, cells=None):
        """Patch rectangles cut to their face's convex hull: (M,K,3) polygons (short
        ones padded by repeating their last vertex; same front as
        :func:`.radiosity.patch_rectangles`) and their world areas (M,).

        A rectangle of map cells overhangs a face that is not a rectangle in its
        view frame (a triangle, a rotated top); light shot from the overhang would
        come from where no surface is.
        """
        rect, area = radiosity.patch_rectangles(rc, pf, s0, s1, t0, t1, patch_of)
        corners = np.stack([np.stack([s0, t0], 1), np.stack([s1, t0], 1),
                            np.stack([s1, t1], 1), np.stack([s0, t1], 1)], 1)   # (M,4,2)
        within = np.zeros(len(pf), bool)        # rectangle inside its face's hull: no cut
        for f in np.unique(pf).tolist():
            sel = np.flatnonzero(pf == f)
            H = self._hull(f)
            if len(H) < 3:
                continue
            a, e = H, np.roll(H, -1, axis=0) - H                         # (Kh,2)
            x = corners[sel][:, :, None, :] - a[None, None]              # (m,4,Kh,2)
            side = e[None, None, :, 0] * x[..., 1] - e[None, None, :, 1] * x[..., 0]
            within[sel] = (side >= 0).all(axis=(1, 2))
        polys2, areas2 = [], []
        for k, f in enumerate(pf.tolist()):
            r = corners[k]
            c = r if within[k] else _clip_convex(r, self._hull(f))
            if cells is not None and cells[k] is not None and len(cells[k]) >= 3:
                c = _clip_convex(c, cells[k])        # only where the patch's texels are
            a = _area2(c)
            if len(c) < 3 or a <= 1e-9 * (s1[k] - s0[k]) * (t1[k] - t0[k]):
                c, a = r, (s1[k] - s0[k]) * (t1[k] - t0[k])     # keep the rectangle
            polys2.append(c)
            areas2.append(a)
        K = max(len(c) for c in polys2) if polys2 else 4
        views = self.input.views
        h = np.asarray(views.texel_size)[pf]
        o, u, v = rc.face_origin[pf], rc.face_u[pf], rc.face_v[pf]
        out = np.empty((len(pf), K, 3))
        for k, c in enumerate(polys2):
            c = np.concatenate([c, np.repeat(c[-1:], K - len(c), axis=0)])
            out[k] = o[k] + h[k] * (c[:, :1] * u[k] + c[:, 1:] * v[k])
        # same orientation as the rectangles (their front faces the baked side)
        n_rect = np.cross(rect[:, 1] - rect[:, 0], rect[:, 2] - rect[:, 0])
        n_new = _newell(out)
        flip = np.einsum("ij,ij->i", n_rect, n_new) < 0
        out[flip] = out[flip][:, ::-1]
        scale = np.where(area > 0, np.asarray(areas2) / np.maximum(
            (s1 - s0) * (t1 - t0), 1e-300), 0.0)
        return out, area * scale, polys2

    # -- running ----------------------------------------------------------------
    @property
    def unshot_fraction(self):
        return self.solver.unshot_fraction

    def steps(self):
        """Generator of :class:`.radiosity.Step` (one per batch of shots)."""
        yield from self.solver.steps()

    def element_irradiance(self):
        """(Ne,3) indirect irradiance at the elements (with the ambient term if on)."""
        E = self.solver.irradiance.copy()
        if self.solver.ambient:
            E += self.solver.ambient_irradiance()
        return E

    def _corners(self):
        """(N,4) element index of each texel's four surrounding elements (-1:
        missing) and (N,4) bilinear weights."""
        if getattr(self, "_corner_cache", None) is not None:
            return self._corner_cache
        tx = self.texels
        N = len(tx)
        idx = np.full((N, 4), -1, np.int64)
        wts = np.zeros((N, 4))
        el_f = tx.face[self.element_texel]
        for f, (gu, gv) in self._grids.items():
            sel = np.flatnonzero(tx.face == f)
            grid = np.full((len(gv), len(gu)), -1, np.int64)
            mine = np.flatnonzero(el_f == f)
            ab = self.element_ab[mine]
            grid[ab[:, 1], ab[:, 0]] = mine
            a = np.clip(np.searchsorted(gu, tx.i[sel], side="right") - 1, 0, len(gu) - 2)
            b = np.clip(np.searchsorted(gv, tx.j[sel], side="right") - 1, 0, len(gv) - 2)
            s = (tx.i[sel] - gu[a]) / (gu[a + 1] - gu[a])
            t = (tx.j[sel] - gv[b]) / (gv[b + 1] - gv[b])
            idx[sel] = np.stack([grid[b, a], grid[b, a + 1], grid[b + 1, a],
                                 grid[b + 1, a + 1]], 1)
            wts[sel] = np.stack([(1 - s) * (1 - t), s * (1 - t), (1 - s) * t, s * t], 1)
        self._corner_cache = idx, wts
        return idx, wts

    def texel_irradiance(self, gather=True):
        """(N,3) indirect irradiance at every texel.

        Bilinear between the four surrounding elements, plus the near-field
        correction ``pi L_m (F(texel, m) - bilinear F(elements, m))`` for
        every patch m within ``near`` element spacings of the texel (the
        factor of a near patch is not bilinear across a cell: junctions);
        texels whose four elements differ by more than ``refine``, or that
        lack one, gather from every patch (shadow and contact edges).
        ``gather=False``: interpolation only (cheap, for live previews;
        texels without four elements take their own element's value).
        """
        if not gather:
            return self._interpolated()[0]
        if self.final_irradiance is None:
            for _ in self.texel_steps():
                pass
        return self.final_irradiance

    def _interpolated(self):
        Ee = self.element_irradiance()
        idx, wts = self._corners()
        complete = (idx >= 0).all(axis=1)
        safe = np.maximum(idx, 0)
        out = np.einsum("nk,nkc->nc", wts, Ee[safe])
        own = Ee[np.maximum(self.element_of_texel, 0)]
        out[~complete] = own[~complete]
        out[self.element_texel] = Ee
        return out, Ee, complete

    def texel_steps(self, chunk=32):
        """Generator of the texel stage (after the solve): yields the fraction
        done after each ``chunk`` patches; the result is
        :attr:`final_irradiance` (N,3)."""
        tx, sv = self.texels, self.solver
        out, Ee, complete = self._interpolated()
        idx, _ = self._corners()
        Yc = Ee[np.maximum(idx, 0)] @ radiosity.LUMA                 # (N,4)
        lo, hi = Yc.min(axis=1), Yc.max(axis=1)
        uneven = complete & (hi - lo > self.refine * 0.5 * (hi + lo))
        is_element = np.zeros(len(tx), bool)
        is_element[self.element_texel] = True
        lost = np.flatnonzero((~complete | uneven) & ~is_element)
        near = complete & ~uneven & ~is_element
        amb = sv.ambient_irradiance() if sv.ambient else np.zeros(3)
        out[lost] = amb
        L = sv.shot_radiance
        use = np.flatnonzero((L @ radiosity.LUMA) > 0)
        pairs = self._near_pairs(np.flatnonzero(near), use)
        # near field at element resolution: each element shoots what it shot
        # (first bounce + received - still unshot), from its own cell
        _, _, cell_area = self._cells()
        S = self._shot_per_element(self.elements.radiance0 + sv.B - sv.unshot.sum(axis=0),
                                   cell_area)
        order = np.argsort(sv.patch_of, kind="stable")
        cuts = np.searchsorted(sv.patch_of[order], np.arange(sv.n_patches + 1))
        self._patch_elements = {m: order[cuts[m]:cuts[m + 1]] for m in pairs}
        self.refined, self.near_pairs = len(lost), sum(len(t) for t in pairs.values())
        yield 0.0
        idx, wts = self._corners()
        for c0 in range(0, len(use), chunk):
            ms = use[c0:c0 + chunk].tolist()
            jobs = [(m, lost) for m in ms] if len(lost) else []      # traced together
            jobs += [(m, pairs[m]) for m in ms if m in pairs]
            factors = self.pool.factors(tx.points, tx.normals, sv.polygons, jobs,
                                        self.patch_contours)
            for (m, t), F in zip(jobs, factors):
                if t is lost:
                    out[t] += np.pi * F[:, None] * L[m]
                else:   # near field: the patch's elements replace the patch
                    Fc = np.einsum("nk,nk->n", wts[t], self._column(m)[idx[t]])
                    out[t] -= np.pi * Fc[:, None] * L[m]
            ejobs = [(e, pairs[m]) for m in ms if m in pairs
                     for e in self._patch_elements[m].tolist()]
            factors = self.pool.factors(tx.points, tx.normals, self._element_polys, ejobs,
                                        self._element_contours)
            for (e, t), F in zip(ejobs, factors):
                out[t] += np.pi * F[:, None] * S[e]
            yield min(1.0, (c0 + chunk) / len(use))
        self.final_irradiance = self._partly_buried(out)

    def _partly_buried(self, out):
        """Texels partly inside closed geometry get the visible fraction of the
        indirect light of their visible surface (:func:`partly_buried`)."""
        idx, visible, donor = partly_buried(self.input, self.result, self.texels,
                                            self.tracer)
        if not len(idx):
            return out
        have = donor >= 0
        n = have.sum(axis=1)
        E = np.einsum("kd,kdc->kc", have.astype(np.float64), out[np.maximum(donor, 0)])
        E = np.where(n[:, None] > 0, E / np.maximum(n, 1)[:, None], out[idx])
        out = out.copy()
        out[idx] = visible[:, None] * E
        return out

    def _cells(self):
        """Each element's own cell: (Ne,K,3) aiming polygons, surface contours
        and areas (Ne,)."""
        if getattr(self, "_element_polys", None) is None:
            _, self._element_polys, self._cell_area, self._element_contours = \
                self._patches(self.elements, q=1)
        return self._element_polys, self._element_contours, self._cell_area

    def _shot_per_element(self, S, cell_area):
        """Element radiances rescaled so that each patch's elements shoot exactly
        the patch's power (``sum S_e A_e = L_m A_m``, cell and patch rectangles)."""
        sv = self.solver
        S = np.maximum(S, 0.0)
        have = np.zeros((sv.n_patches, 3))
        for c in range(3):
            have[:, c] = np.bincount(sv.patch_of, S[:, c] * cell_area, minlength=sv.n_patches)
        want = sv.shot_radiance * sv.patch_area[:, None]
        scale = np.where(have > 0, want / np.where(have > 0, have, 1.0), 0.0)
        return S * scale[sv.patch_of]

    def _near_pairs(self, cand, use):
        """{patch: texels within ``near`` element spacings of it}."""
        tx, sv = self.texels, self.solver
        if not len(use) or not len(cand):
            return {}
        poly = sv.polygons[use]
        centre = poly.mean(axis=1)
        radius = np.linalg.norm(poly - centre[:, None], axis=2).max(axis=1)
        cell = self.stride * np.asarray(self.input.views.texel_size)[tx.face]
        pt, pm = [], []
        for c0 in range(0, len(cand), 2048):
            c = cand[c0:c0 + 2048]
            d = np.linalg.norm(tx.points[c, None, :] - centre[None], axis=2)
            t, k = np.nonzero(d < radius[None] + self.near * cell[c, None])
            pt.append(c[t]); pm.append(use[k])
        pt, pm = np.concatenate(pt), np.concatenate(pm)
        order = np.argsort(pm, kind="stable")
        pt, pm = pt[order], pm[order]
        starts = np.flatnonzero(np.r_[True, pm[1:] != pm[:-1]]) if len(pm) else np.zeros(0, int)
        ends = np.r_[starts[1:], len(pm)]
        return {int(pm[a]): pt[a:b] for a, b in zip(starts.tolist(), ends.tolist())}

    def _hit_items(self):
        """:class:`HitItems` naming hits by the patch they belong to."""
        if getattr(self, "_item_map", None) is None:
            tx, views = self.texels, self.input.views
            res = np.asarray(views.resolution, np.int64).reshape(-1, 2)
            baked = np.zeros(len(res), bool)
            baked[np.unique(tx.face)] = True
            size = np.where(baked, res[:, 0] * res[:, 1], 0)
            start = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
            element = np.full(int(size.sum()), -1, np.int64)
            ok = self.element_of_texel >= 0
            fo = tx.face[ok]
            element[start[fo] + tx.j[ok] * res[fo, 0] + tx.i[ok]] = self.element_of_texel[ok]
            for f in np.flatnonzero(baked).tolist():     # map vertices without a texel:
                ru, rv = res[f]                          # a neighbour's element
                g = element[start[f]:start[f] + ru * rv].reshape(rv, ru)
                for _ in range(3):
                    if (g >= 0).all():
                        break
                    pad = np.pad(g, 1, constant_values=-1)
                    near = np.max([pad[1 + dy:rv + 1 + dy, 1 + dx:ru + 1 + dx]
                                   for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0))], axis=0)
                    g[...] = np.where(g >= 0, g, near)
            self._item_map = (start, res, element)
        start, res, element = self._item_map
        item = self.solver.patch_of
        v = self.input.views
        return HitItems(self.input.tri_face, lit_normals(self.input, self.result),
                        np.asarray(v.centre, np.float64), np.asarray(v.u_axis, np.float64),
                        np.asarray(v.v_axis, np.float64), np.asarray(v.origin, np.float64),
                        np.asarray(v.texel_size, np.float64), start, res[:, 0].copy(),
                        res[:, 1].copy(), element, np.asarray(item, np.int64))

    def _hemicube_rows(self, points, normals):
        """(R, M) hemicube factors from receivers to every patch."""
        return self.pool.rows(points, normals, self._hit_items(), self.solver.n_patches,
                              self.hemicube_res)

    def _columns(self, ms):
        """Solver hook: factor columns (elements x patch) for patches ``ms``."""
        rc = self.elements
        if self.form_factors == "hemicube":
            if self._hc_columns is None:       # one item buffer per element, all patches
                self._hc_columns = self._hemicube_rows(rc.points, rc.normals)
            return [self._hc_columns[:, m].copy() for m in ms]
        every = np.arange(len(rc))
        cols = self.pool.factors(rc.points, rc.normals, self.solver_polygons,
                                 [(m, every) for m in ms], self.patch_contours)
        if self.reach_rays <= 0 or self.tracer is None:
            return cols
        # what the elements receive of a shot, against the share of its light
        # that really lands on a receiving surface (rays)
        ms = np.asarray(ms, np.int64)
        got = np.array([rc.area @ c for c in cols]) / self.solver.patch_area[ms]
        want = self._reach(ms)
        scale = np.where(got > 0, want / np.where(got > 0, got, 1.0), 1.0)
        self.solver.transfer[ms] = np.minimum(scale, REACH_CLIP)
        return cols

    def _reach(self, ms):
        """(k,) share of the light of patches ``ms`` that lands on a receiving
        surface (:func:`patch_reach`); every patch's at the first call, in one
        batch over the executor's workers (a step's few new patches alone
        would run in this process)."""
        if self._reach_all is None:
            every = np.arange(self.solver.n_patches)
            self._reach_all = self.pool.reach(self.solver_polygons, every,
                                              self._hit_items(), self.reach_rays)
        return self._reach_all[np.asarray(ms, np.int64)]

    def _column(self, m):
        col = self.solver._columns.get(m)
        if col is None:
            col = self._columns([m])[0]
        return col

    def close(self):
        """Release the worker-side files (also done when the object is collected)."""
        self.pool.close()

    def texel_radiance(self, gather=True):
        """(N,3) indirect outgoing radiance ``albedo E / pi`` at every texel."""
        return self.texels.albedo * self.texel_irradiance(gather) / np.pi

    def pages(self, gather=True):
        """The direct bake's pages with the indirect radiance added (copies)."""
        tx = self.texels
        return add_to_pages(self.input, self.result.pages, tx.face,
                            np.stack([tx.i, tx.j], 1), self.texel_radiance(gather))


def add_to_pages(bake_input, pages, faces, ij, radiance):
    """Add per-map-vertex radiance (N,3) to the pages (copies), margins dilated
    per face as the direct bake fills them."""
    views, atlas = bake_input.views, bake_input.atlas
    out = [p.copy() for p in pages]
    m = int(atlas.margin)
    faces = np.asarray(faces)
    order = np.argsort(faces, kind="stable")
    fs = faces[order]
    starts = np.flatnonzero(np.r_[True, fs[1:] != fs[:-1]])
    for a, b in zip(starts.tolist(), starts[1:].tolist() + [len(fs)]):
        sel = order[a:b]
        f = int(faces[sel[0]])
        ru, rv = (int(x) for x in views.resolution[f])
        win = np.zeros((rv + 2 * m, ru + 2 * m, 3))
        filled = np.zeros((rv + 2 * m, ru + 2 * m), bool)
        win[ij[sel, 1] + m, ij[sel, 0] + m] = radiance[sel]
        filled[ij[sel, 1] + m, ij[sel, 0] + m] = True
        win, filled = bake_mod._dilate(win, filled, m)
        ox, oy = (int(x) for x in atlas.offset[f])
        sub = out[int(atlas.page[f])][oy - m:oy + rv + m, ox - m:ox + ru + m]
        sub[..., :3] += np.where(filled[..., None], win, 0.0).astype(np.float32)
    return out


# -- factor batches, here or in worker processes ---------------------------------
_TRACERS = {}          # worker side: triangles hash -> tracer (two at most)


def _tracer_for(ref):
    path, key = ref
    tracer = _TRACERS.get(key)
    if tracer is None:
        from . import visibility
        with np.load(path, allow_pickle=False) as z:
            tracer = visibility.build(z["triangles"])
        while len(_TRACERS) >= 2:
            _TRACERS.pop(next(iter(_TRACERS)))
        _TRACERS[key] = tracer
    return tracer


#: Polygons that share a receiver set are traced together, this many at a time (a
#: solver step of 16 patches makes two groups, for two workers)
#: (fixed, so the grouping -- and the last bits of the result -- never depend on
#: where the groups run).
GROUP = 8
#: Doubling tolerance of the patches' shadow rays (``occlusion.occluded_factor_matrix``).
PATCH_TOL = 0.01


def factor_groups(tracer, points, normals, groups, min_samples, max_samples):
    """Occluded factors for ``groups`` = list of (receiver indices (n,), polygons
    list of (K,3), contours list of (p,K',3)): one (n, len(polygons)) array per
    group, ``F(points[idx] -> contour)`` (the sum over its pieces) times the
    visible fraction of the polygon through ``tracer`` (None: unoccluded).

    The patches are polygon emitters: this is `emitters.polygon_factors`, the
    path a rectangular area light's direct light takes too."""
    out = []
    for idx, polys, contours in groups:
        out.append(emitters.polygon_factors(points[idx], normals[idx], polys, tracer,
                                            surfaces=contours,
                                            counts=(min_samples, max_samples, PATCH_TOL)))
    return out


def patch_reach(tracer, items, polygons, ms, rays):
    """(k,) fraction of the light of patches ``ms`` whose first hit is a
    receiving surface (``items`` >= 0: the lit side of a baked face with an
    element).  ``rays`` cosine-distributed rays per patch from points spread
    over its polygon (``polygons[m]``, front = its Newell normal), a Sobol
    sequence shifted by the patch index (deterministic, whatever the batch)."""
    from .formfactor import tangent_frames
    from .occlusion import polygon_samples, sobol_2d
    ms = np.asarray(ms, np.int64)
    out = np.zeros(len(ms))
    step = max(1, (1 << 18) // max(1, rays))
    for a in range(0, len(ms), step):
        part = ms[a:a + step]
        n = _newell(np.asarray(polygons, np.float64)[part])
        n /= np.linalg.norm(n, axis=1, keepdims=True)                      # (k,3)
        sh = np.stack([(part * 0x9E3779B1) & 0xFFFFFFFF,
                       (part * 0x85EBCA77 + 0x165667B1) & 0xFFFFFFFF], 1).astype(np.uint32)
        d2 = emitters._concentric(sobol_2d(0, rays, sh[:, ::-1]))          # (k,R,2)
        z = np.sqrt(np.maximum(0.0, 1.0 - (d2 * d2).sum(-1)))
        t_, b_ = tangent_frames(n)
        D = (d2[..., :1] * t_[:, None] + d2[..., 1:] * b_[:, None]
             + z[..., None] * n[:, None]).reshape(-1, 3)
        O = np.concatenate([polygon_samples(distinct_vertices(polygons[m]), 0, rays,
                                            sh[c:c + 1])[0]
                            for c, m in enumerate(part.tolist())])
        O += np.repeat(_HC_OFFSET * tracer.scale * n, rays, axis=0)
        t, tri, _, _ = tracer.intersect(O, D)
        hit = np.flatnonzero(tri >= 0)
        ok = np.zeros(len(O), bool)
        if hit.size:
            ok[hit] = items(O[hit], D[hit], t[hit], tri[hit]) >= 0
        out[a:a + len(part)] = ok.reshape(len(part), rays).mean(axis=1)
    return out


def _reach_worker(ref, items, polygons, ms, rays):
    return patch_reach(_tracer_for(ref), HitItems(**items), polygons, ms, rays)


def _factor_worker(ref, points, normals, groups, min_samples, max_samples):
    return factor_groups(_tracer_for(ref), points, normals, groups, min_samples, max_samples)


class FactorPool:
    """Runs batches of occluded factors in this process or on an executor's workers.

    Results never depend on where they ran (factors sample by receiver; jobs are
    grouped the same way everywhere).
    """

    def __init__(self, triangles, tracer, executor=None, min_samples=4, max_samples=16):
        self.tracer = tracer
        self.min_samples, self.max_samples = int(min_samples), int(max_samples)
        self.executor = executor
        self._tmp = None
        self.ref = None
        if executor is not None and not executor.local and tracer is not None:
            import hashlib
            import os
            import tempfile
            tri = np.ascontiguousarray(triangles, np.float64)
            key = hashlib.sha1(tri.tobytes()).hexdigest()
            self._tmp = tempfile.mkdtemp(prefix="shadow_maps_indirect_")
            path = os.path.join(self._tmp, f"{key}.npz")
            np.savez(path, triangles=tri)
            self.ref = (path, key)

    @staticmethod
    def _group(polygons, contours, jobs):
        """Consecutive jobs with the same receiver array, GROUP polygons at most:
        [(idx, [polygon, ...], [contour, ...], [job position, ...]), ...]."""
        groups = []
        for k, (m, idx) in enumerate(jobs):
            g = groups[-1] if groups else None
            c = contours[m] if contours is not None else distinct_vertices(polygons[m])[None]
            if g is not None and g[0] is idx and len(g[1]) < GROUP:
                g[1].append(distinct_vertices(polygons[m]))
                g[2].append(c)
                g[3].append(k)
            else:
                groups.append((idx, [distinct_vertices(polygons[m])], [c], [k]))
        return groups

    def factors(self, points, normals, polygons, jobs, contours=None):
        """``jobs`` = list of (polygon index, receiver indices); returns the (k,)
        factors of each job, in order.  Jobs that share one receiver array (the
        same object) are traced together.  ``contours[m]`` (p,K,3): the surface
        whose unoccluded factor is used (default: the polygon itself)."""
        groups = self._group(polygons, contours, jobs)
        plain = [(np.asarray(idx), polys, cont) for idx, polys, cont, _ in groups]
        if self.ref is None or len(plain) < 2:
            results = factor_groups(self.tracer, points, normals, plain,
                                    self.min_samples, self.max_samples)
        else:
            results = self._pooled(points, normals, plain)
        out = [None] * len(jobs)
        for (_, _, _, where), F in zip(groups, results):
            for c, k in enumerate(where):
                out[k] = F[:, c]
        return out

    def _pooled(self, points, normals, plain):
        from . import executors
        n = max(1, min(len(plain), 2 * self.executor.max_workers))
        weight = np.cumsum([len(idx) * len(p) for idx, p, _ in plain])
        cuts = np.searchsorted(weight, weight[-1] * np.arange(1, n) / n)
        bounds = np.unique(np.concatenate([[0], cuts, [len(plain)]]))
        futures = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            chunk = plain[a:b]
            used = np.unique(np.concatenate([idx for idx, _, _ in chunk]))
            local = [(np.searchsorted(used, idx), polys, cont) for idx, polys, cont in chunk]
            futures.append(self.executor.submit(
                executors.portable(_factor_worker), self.ref, points[used], normals[used],
                local, self.min_samples, self.max_samples))
        out = []
        for fut in futures:
            out.extend(fut.result())
        return out

    def _spread(self, worker, count, job):
        """``worker(ref, *job(a, b))`` over slices [a, b) of ``count`` items (32 at
        least), on the executor's workers; the results concatenated in order."""
        from . import executors
        n = max(1, min(count // 32, 2 * self.executor.max_workers))
        cuts = np.linspace(0, count, n + 1).astype(int)
        futures = [self.executor.submit(executors.portable(worker), self.ref, *job(a, b))
                   for a, b in zip(cuts[:-1], cuts[1:])]
        return np.concatenate([f.result() for f in futures])

    def rows(self, points, normals, items, n_items, res):
        """(R, n_items) hemicube factors (:func:`.hemicube.receiver_rows`),
        receivers split over the executor's workers."""
        if self.ref is None or len(points) < 64:
            from .hemicube import receiver_rows
            return receiver_rows(points, normals, self.tracer, items, n_items, res,
                                 offset=_HC_OFFSET * self.tracer.scale)
        plain = vars(items)
        return self._spread(_hemicube_worker, len(points), lambda a, b: (
            points[a:b], normals[a:b], plain, n_items, res))

    def reach(self, polygons, ms, items, rays):
        """:func:`patch_reach` for patches ``ms``, split over the executor's workers."""
        if self.ref is None or len(ms) < 64:
            return patch_reach(self.tracer, items, polygons, ms, rays)
        plain = vars(items)
        return self._spread(_reach_worker, len(ms), lambda a, b: (
            plain, polygons, ms[a:b], rays))

    def close(self):
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __del__(self):
        self.close()
