"""Inter-reflection on top of a direct bake, on the maps themselves (the report's §6).

Three levels, all made of map vertices: **texels** (every baked map vertex,
:mod:`.texels`: what the maps finally hold), **elements** (on each face a grid of map
vertices every ``stride`` texels, :func:`.element_grid.build_elements`: the receivers
of :class:`.radiosity.Solver`) and
**patches** (blocks of ``patch`` x ``patch`` elements: the shooters, :mod:`.patches`).
:class:`Indirect` builds them, solves with occluded analytic or hemicube factors
(:mod:`.factor_pool`; the rows computed before the first shot: :mod:`.factor_rows`),
and gives every texel's indirect irradiance ((N, 3) linear RGB,
W/m^2; :mod:`.texel_stage`) and the direct bake's pages with it added.  Deterministic,
whatever the executor.  What it computes, why, and its cost: ``docs/bake.md``,
"Inter-reflection".

Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

from . import bake as bake_mod
from . import packed_keys
from . import patches as patches_mod
from . import radiosity
from . import map_points
from . import cover
from . import lighting_maps
from . import factor_rows
from . import source_split
from . import texels as texels_mod
from . import texel_stage
from .element_grid import BURIAL_PROBE, build_elements
from .factor_pool import FactorPool, HitItems

__all__ = ["Indirect", "add_to_pages", "bake_pages", "hidden_shift", "choose_stride",
           "REACH_CLIP"]

#: Largest gain on what elements pass on of a shot (its measured reach over the
#: factors' sum; a shot is never passed on above what lands, however small the sum).
REACH_CLIP = 1.5
#: ``form_factors='auto'`` takes analytic factors up to this many element x patch
#: pairs, the hemicube beyond (docs/bake.md: where each is faster).
ANALYTIC_PAIRS = 10_000_000


def choose_stride(n_texels, max_elements):
    """Element stride (>= 1) giving about ``max_elements`` elements (before the nodes
    beside face borders, `element_grid.EDGE_NODES`, and faces' single nodes)."""
    return max(1, int(np.ceil(np.sqrt(n_texels / max(1, int(max_elements))))))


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
        Add the ambient term for the light not yet shot
        (:meth:`.radiosity.Solver.ambient_irradiance`; the add-on's default).
    quality : float
        The direct bake's shadow quality (`direct.ray_counts`), for the light of
        texels covered at short range (`cover.visible_light`).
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
    form_factors : {'auto', 'analytic', 'hemicube'}
        How shots find their receivers.  'analytic': occluded analytic
        factors (:mod:`.occlusion`), elements x patches of them.  'hemicube':
        Cohen and Greenberg's hemicube at every element, cast by rays
        (:func:`.hemicube.receiver_rows`): one item buffer per element gives
        its factors to all patches at once, so its cost does not grow with
        the number of patches.  'auto' (default): analytic up to
        :data:`ANALYTIC_PAIRS` element-patch pairs, the hemicube beyond.  The
        texel stage is the same for both (exact corrections with analytic
        factors).  The hemicube needs a tracer.
    hemicube_res : int
        Hemicube resolution (even; ``3 res^2`` rays per receiver).
    reach_rays : int
        Analytic factors: rays per patch that measure the share of its light
        landing on a receiving surface (:func:`.factor_pool.patch_reach`); what
        the elements pass on of a shot is scaled to that share
        (``radiosity.Solver.transfer``, gain at most ``REACH_CLIP``), what they
        show is not.  Elements sample irradiance at points, which beside a
        junction miss much of what a patch sends into the corner or overshoot
        it (a closed room lost 0.5 % of every shot, ~1.5 % of its bounce
        light in all); the texels' interpolation integrates a shot better
        than the elements' sum, so the maps keep the factors' own light.
        0: off.
    balance : bool
        Balance every element's row of factors to the share of its hemisphere
        that meets baked surfaces (:func:`.factor_rows.balance_rows`): light the factors drop
        at junctions and cracks is not lost.
    split : bool
        Shoot the first bounce of patches whose texels' light is not uniform
        (a sun patch's edge across them) again from their quadrants, to every
        element off their face (:func:`.source_split.split_correction`; run
        by :meth:`factor_steps`).
    lazy : bool
        Leave the set-up to :meth:`setup_steps` (a caller that shows progress);
        default: done by the constructor.
    """

    def __init__(self, bake_input, result, tracer=None, threshold=0.01, bounces=None,
                 ambient=False, max_elements=4096, patch=1, near=2.0, refine=0.5,
                 min_samples=4, max_samples=16, batch=16, executor=None,
                 form_factors="auto", hemicube_res=32, reach_rays=1024, split=True,
                 lazy=False, quality=1.0, balance=True):
        if form_factors not in ("auto", "analytic", "hemicube"):
            raise ValueError(f"form_factors must be 'auto', 'analytic' or 'hemicube', "
                             f"not {form_factors!r}")
        if form_factors == "hemicube" and tracer is None:
            raise ValueError("hemicube form factors need a tracer")
        self.form_factors = form_factors
        self.hemicube_res = int(hemicube_res)
        if self.hemicube_res < 2 or self.hemicube_res % 2:
            raise ValueError("hemicube_res must be an even integer >= 2")
        self._hc_columns = None
        self.reach_rays = int(reach_rays)
        self.split = bool(split)
        self.balance = bool(balance)
        #: (Ne, 3) elements' hemicube shares (world, other, lost) and (Ne,) the
        #: gains :func:`.factor_rows.balance_rows` gave their rows; None before the factors
        self.row_shares = None
        self.row_gain = None
        #: counts of :func:`.source_split.split_correction` (patches split, element x
        #: patch pairs given occluded factors); None before it ran
        self.split_stats = None
        #: patches given analytic factors among the hemicube's (`factor_rows.exact_steps`)
        self.exact_patches = 0
        self._reach_all = None                  # (M,) patch_reach of every patch, once
        self.input = bake_input
        self.result = result
        self.tracer = tracer
        self.near = float(near)
        self.refine = float(refine)
        self.near_pairs = 0
        self.min_samples, self.max_samples = int(min_samples), int(max_samples)
        self.faces = map_points.FaceTriangles.of_input(bake_input)
        self._options = dict(max_elements=max_elements, threshold=threshold, bounces=bounces,
                             ambient=ambient, batch=batch, executor=executor,
                             quality=float(quality))
        self._q = int(patch)
        self.refined = 0
        self.final_irradiance = None
        self.texel_corners = None       # texel_stage._weights: (N,4) elements, weights, (N,) sum
        self._item_map = None
        self._prepared = False
        self._lit = None
        if not lazy:
            for _ in self.setup_steps():
                pass

    def setup_steps(self):
        """Generator of the set-up (texels, elements, patches, solver): yields
        the fraction done; run by the constructor unless ``lazy``."""
        if hasattr(self, "solver"):
            return
        bi, o = self.input, self._options
        tx = yield from texels_mod.within(texels_mod.texels_steps(
            bi, self.result, self.tracer, faces=self.faces, quality=o["quality"]), 0.0, 0.7)
        self.texels = tx
        self.stride = choose_stride(len(tx), o["max_elements"])
        self._build_elements()
        yield 0.75
        self.frames = radiosity.face_frames(bi.views)
        origin, u, v, h = self.frames
        #: (F,) faces that lie in their view plane (a patch there lights none of them)
        self.planar = patches_mod.planar_faces(bi, self.faces, self.frames)
        rc = radiosity.Receivers(
            points=cover.receiving_points(tx, self.element_texel),
            normals=tx.normals[self.element_texel],
            albedo=self._mean(tx.albedo), area=self._sum(tx.area),
            face=tx.face[self.element_texel],
            ij=np.stack([tx.i, tx.j], 1)[self.element_texel], face_origin=origin,
            face_u=u, face_v=v, face_texel=h,
            radiance0=self._mean(tx.radiance0))
        self.elements = rc
        self.pool = FactorPool(bi.triangles, self.tracer, o["executor"], self.min_samples,
                               self.max_samples)
        patch_of, poly, area, self.patch_contours = self._patches(rc, self._q)
        yield 0.95
        if self.form_factors == "auto":
            pairs = len(rc) * len(poly)
            self.form_factors = ("analytic" if self.tracer is None or pairs <= ANALYTIC_PAIRS
                                 else "hemicube")
        self.solver = radiosity.Solver(
            rc, threshold=o["threshold"], bounces=o["bounces"], ambient=o["ambient"],
            patches=(patch_of, poly, area), batch=o["batch"], columns=self.factor_columns)
        self.solver_polygons = self.solver.polygons
        if tx.gap_irradiance is not None and o["bounces"] != 0:
            # light out of closed gaps (`gap_light.gap_light`): shown where it lands, through
            # the elements (its reflection is in radiance0 already, shot by the solve)
            E = self._mean(tx.gap_irradiance)
            self.solver.irradiance += E
            self.solver.B += rc.albedo * E / np.pi
        yield 1.0

    def factor_steps(self):
        """Generator of the factors computed before the first shot (the
        hemicube's rows at every element, or the patches' reach): yields the
        fraction done.  :meth:`steps` runs it when it was not."""
        yield from self.setup_steps()
        if self._prepared:
            return
        self._prepared = True
        rc, sv = self.elements, self.solver
        split = self.splits
        part = 0.8 if split else 1.0          # of the progress: factors, then the split
        if self.form_factors == "hemicube":
            items = self._hit_items()
            rows = np.zeros((len(rc), sv.n_patches), np.float32, order="F")
            shares = np.zeros((len(rc), 3))
            step = max(64, (len(rc) + 19) // 20)
            for a in range(0, len(rc), step):
                b = min(len(rc), a + step)
                rows[a:b], shares[a:b] = self.pool.rows(
                    rc.points[a:b], rc.normals[a:b], items, sv.n_patches,
                    self.hemicube_res, shares=True)
                yield 0.9 * part * b / len(rc)
            self._set_shares(shares)
            if self.balance:
                self.row_gain = factor_rows.balance_rows(
                    rows, shares, dead=factor_rows.dead_patches(sv, rc))
            self.exact_patches = yield from texels_mod.within(factor_rows.exact_steps(
                rows, sv, rc, self.pool, self.solver_polygons, self.patch_contours),
                0.9 * part, part)
            self._hc_columns = rows
            sv.set_matrix(rows)
            sv.set_landing(radiosity.weighted_columns(rc.area, rows) / sv.patch_area)
        elif self.tracer is not None:
            if self.balance and sv.matrix is not None:
                # every column now (the solve would shoot nearly every patch), rows
                # balanced to what a hemicube at each element sees of the surfaces
                self.row_shares, self.row_gain = yield from texels_mod.within(
                    factor_rows.analytic_steps(sv, rc, self.pool, self._hit_items()),
                    0.0, part)
                sv.set_landing(radiosity.weighted_columns(rc.area, sv.matrix)
                               / sv.patch_area)
            elif self.reach_rays > 0:
                sv.set_landing(self.patch_reach(np.arange(sv.n_patches)))
            yield part
        if split:
            # first bounce of patches across sun / shadow edges from their quadrants
            # (`source_split`): shown and reflected, not shot again
            E = yield from texels_mod.within(source_split.split_steps(self), part, 1.0)
            sv.irradiance += E
            sv.B += rc.albedo * E / np.pi
            yield 1.0

    def _set_shares(self, shares):
        """Keep the elements' hemicube shares (world, other, lost; (Ne, 3)) and give
        the solver each patch's (:func:`.factor_rows.patch_shares`)."""
        self.row_shares = shares
        factor_rows.patch_shares(self.solver, self.elements, shares)

    # -- levels ---------------------------------------------------------------
    def _build_elements(self):
        """Elements: the texels on each face's grid nodes (:func:`.element_grid.build_elements`)."""
        res = np.asarray(self.input.views.resolution, np.int64).reshape(-1, 2)
        el = build_elements(self.texels, res, self.stride, self._hidden_fraction)
        self.node_axes_u, self.node_axes_v = el.axes_u, el.axes_v
        self.element_texel = el.texel               # (Ne,) texel index of each element
        self.element_of_texel = el.of_texel         # (N,) element of each texel, -1: none
        self.element_ab = el.ab
        self.element_key = el.key                   # (Ne,) (face, a, b), ascending
        self.texel_ok = el.texel_ok

    def _hidden_fraction(self, idx):
        """(k,) :func:`.cover.hidden_fraction` at texels ``idx`` (0 without a tracer)."""
        tx = self.texels
        if self.tracer is None or not len(idx):
            return np.zeros(len(idx))
        if self._lit is None:
            self._lit = cover.lit_normals(self.input, self.result.side)
        return cover.hidden_fraction(tx.points[idx], tx.normals[idx], self.tracer,
                                     self._lit, cover.scene_scale(self.input),
                                     rays=BURIAL_PROBE)

    def _sum(self, x):
        of, ok = self.element_of_texel, self.texel_ok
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

    def _patches(self, rc, q):
        """(patch_of (Ne,), polygons (M,K,3), areas (M,), contours): blocks of
        ``q`` x ``q`` elements (:func:`.patches.patch_geometry`)."""
        return patches_mod.patch_geometry(
            self.input, self.faces, self.texels, self.texel_ok, self.element_texel,
            self.element_of_texel, self.element_ab, self.texels.face[self.element_texel],
            lambda *a: radiosity.patch_rectangles(rc, *a), q, self.frames, self.planar)

    @property
    def prepared(self):
        """True once the factors are computed (:meth:`factor_steps` ran) or taken
        from another bake's (:meth:`take_factors`)."""
        return self._prepared

    @property
    def splits(self):
        """True when the factors get the source split's correction
        (:func:`.source_split.split_correction`): ``split`` on and ``bounces`` not 0."""
        return self.split and self._options["bounces"] != 0

    @property
    def executor(self):
        """Where the factor batches run (the ``executor`` passed in; None: here)."""
        return self._options["executor"]

    def factor_share(self):
        """What another :class:`Indirect` of the same elements and patches can reuse
        of this one's factors (prepared), for its :meth:`take_factors`: a dict."""
        return dict(form_factors=self.form_factors, solver=self.solver.factor_share(),
                    row_shares=self.row_shares, row_gain=self.row_gain,
                    hc_columns=self._hc_columns, exact_patches=self.exact_patches,
                    reach_all=self._reach_all)

    def take_factors(self, share):
        """Use another bake's factors (its :meth:`factor_share`; same elements and
        patches) instead of computing them: the factor matrix or cached columns,
        landing, transfer and world shares, row gains. Marks this one prepared; the
        source split, which depends on this bake's light, is left to the caller."""
        self.form_factors = share["form_factors"]
        self.solver.take_factors(share["solver"])
        self.row_shares, self.row_gain = share["row_shares"], share["row_gain"]
        self._hc_columns, self.exact_patches = share["hc_columns"], share["exact_patches"]
        self._reach_all = share["reach_all"]
        self._prepared = True

    # -- running ----------------------------------------------------------------
    @property
    def unshot_fraction(self):
        return self.solver.unshot_fraction

    def steps(self):
        """Generator of :class:`.radiosity.Step` (one per batch of shots)."""
        for _ in self.factor_steps():
            pass
        yield from self.solver.steps()

    def element_irradiance(self):
        """(Ne,3) indirect irradiance at the elements (with the ambient term if on)."""
        E = self.solver.irradiance.copy()
        if self.solver.ambient:
            E += self.solver.ambient_irradiance()
        return E

    def texel_steps(self, chunk=64):
        """Generator of the texel stage (:func:`.texel_stage.texel_steps`): yields
        the fraction done; the result is :attr:`final_irradiance` (N,3)."""
        return texel_stage.texel_steps(self, chunk)

    def texel_irradiance(self, gather=True):
        """(N,3) indirect irradiance at every texel (:meth:`texel_steps`).

        ``gather=False``: interpolation between the elements only (cheap, for
        live previews).
        """
        if not gather:
            return texel_stage.interpolated(self)[0]
        if self.final_irradiance is None:
            for _ in self.texel_steps():
                pass
        return self.final_irradiance

    def first_element_of(self, ms):
        """An element of each patch ``ms``."""
        sv = self.solver
        first = np.full(sv.n_patches, len(sv.patch_of), np.int64)
        np.minimum.at(first, sv.patch_of, np.arange(len(sv.patch_of)))
        return first[np.asarray(ms, np.int64)]

    def _hit_items(self):
        """:class:`.factor_pool.HitItems` naming hits by the patch they belong to."""
        if self._item_map is None:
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
            # map vertices without a texel: a 4-neighbour's element (3 rounds)
            slot_face = np.repeat(np.arange(len(res)), size)
            local = np.arange(len(element)) - start[slot_face]
            si, sj = local % res[slot_face, 0], local // res[slot_face, 0]
            for _ in range(3):
                miss = np.flatnonzero(element < 0)
                if not len(miss):
                    break
                got = np.full(len(miss), -1, np.int64)
                f, i, j = slot_face[miss], si[miss], sj[miss]
                for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    ni, nj = i + di, j + dj
                    inside = (ni >= 0) & (nj >= 0) & (ni < res[f, 0]) & (nj < res[f, 1])
                    nb = np.where(inside, element[start[f]
                                                  + np.clip(nj, 0, res[f, 1] - 1) * res[f, 0]
                                                  + np.clip(ni, 0, res[f, 0] - 1)], -1)
                    got = np.maximum(got, nb)
                element[miss] = got
            self._item_map = (start, res, element)
        start, res, element = self._item_map
        item = self.solver.patch_of
        v = self.input.views
        bi = self.input
        return HitItems(bi.tri_face, cover.lit_normals(bi, self.result.side, both=True),
                        np.asarray(v.centre, np.float64), np.asarray(v.u_axis, np.float64),
                        np.asarray(v.v_axis, np.float64), np.asarray(v.origin, np.float64),
                        np.asarray(v.texel_size, np.float64), start, res[:, 0].copy(),
                        res[:, 1].copy(), element, np.asarray(item, np.int64),
                        getattr(bi, "tri_back", None), np.any(bi.tri_emission > 0, axis=1))

    def _hemicube_rows(self, points, normals):
        """(R, M) hemicube factors from receivers to every patch."""
        return self.pool.rows(points, normals, self._hit_items(), self.solver.n_patches,
                              self.hemicube_res)

    def factor_columns(self, ms):
        """Solver hook: factor columns (elements x patch) for patches ``ms``."""
        rc = self.elements
        if self.form_factors == "hemicube":
            if self._hc_columns is None:       # one item buffer per element, all patches
                # column-major: each patch's column is a contiguous view
                self._hc_columns = np.asfortranarray(self._hemicube_rows(rc.points, rc.normals),
                                                     np.float32)
                self.solver.set_matrix(self._hc_columns)
            return [self._hc_columns[:, m] for m in ms]
        every = np.arange(len(rc))
        cols = self.pool.factors(rc.points, rc.normals, self.solver_polygons,
                                 [(m, every) for m in ms], self.patch_contours)
        if self.reach_rays <= 0 or self.tracer is None or self.row_gain is not None:
            return cols             # balanced rows: what lands is what they receive
        # what the elements receive of a shot, against the share of its light
        # that really lands on a receiving surface (rays)
        ms = np.asarray(ms, np.int64)
        got = np.array([rc.area @ c for c in cols]) / self.solver.patch_area[ms]
        want = self.patch_reach(ms)
        scale = np.where(got > 0, want / np.where(got > 0, got, 1.0), 1.0)
        self.solver.transfer[ms] = np.minimum(scale, REACH_CLIP)
        return cols

    def patch_reach(self, ms):
        """(k,) share of the light of patches ``ms`` that lands on a receiving
        surface (:func:`.factor_pool.patch_reach`); every patch's at the first
        call, in one batch over the executor's workers (a step's few new patches
        alone would run in this process)."""
        if self._reach_all is None:
            every = np.arange(self.solver.n_patches)
            self._reach_all = self.pool.reach(self.solver_polygons, every,
                                              self._hit_items(), self.reach_rays)
        return self._reach_all[np.asarray(ms, np.int64)]

    def close(self):
        """Release the worker-side files (also done when the object is collected);
        nothing to release before the set-up made them (Esc during the set-up)."""
        pool = getattr(self, "pool", None)
        if pool is not None:
            pool.close()

    def texel_radiance(self, gather=True):
        """(N,3) indirect outgoing radiance ``albedo E / pi`` at every texel."""
        return self.texels.albedo * self.texel_irradiance(gather) / np.pi

    def pages(self, gather=True):
        """The direct bake's pages with the indirect radiance added (copies); a
        texel whose map vertex looks out from inside geometry shows the direct
        light of its neighbour that looks out too (`cover.hidden_donors`)."""
        tx = self.texels
        return add_to_pages(self.input, self.result.pages, tx.keys,
                            self.texel_radiance(gather) + hidden_shift(tx))


def hidden_shift(tx):
    """(N,3) what texels whose map vertex looks out from inside geometry add to
    their direct light to show their neighbour's (`cover.hidden_donors`; zero
    elsewhere)."""
    out = np.zeros((len(tx), 3))
    if tx.radiance0_shift is not None:
        idx, shift = tx.radiance0_shift
        out[idx] = shift
    return out


def add_to_pages(bake_input, pages, keys, radiance):
    """Add per-map-vertex radiance (N,3) at texel ``keys`` to the pages (copies),
    margins dilated per face as the direct bake fills them."""
    faces = np.unique(packed_keys.unpack(keys)[0])
    return bake_mod.fill_pages(bake_input, faces, keys, radiance, pages=pages, add=True)


def bake_pages(bake_input, result, ind=None, visible=None, lighting=False, final=True):
    """The pages a bake writes: the direct bake's ``result``, plus the indirect light
    of ``ind`` (an :class:`Indirect`) when it ran (``final=False``: the light shot so
    far, interpolated), or with direct light only the hidden texels' neighbours'
    light (``visible``: `texels.texels_steps`' texels).  ``lighting``: lighting maps,
    irradiance / pi (:func:`.lighting_maps.pages`; ``result`` is the white bake)."""
    if lighting:
        if ind is None:
            return (lighting_maps.pages(bake_input, result, visible) if visible is not None
                    else result.pages)
        if not hasattr(ind, "solver"):
            return result.pages
        gather = final and ind.final_irradiance is not None
        return lighting_maps.pages(bake_input, result, ind.texels, ind.texel_irradiance(gather))
    if ind is None and visible is not None:
        return add_to_pages(bake_input, result.pages, visible.keys, hidden_shift(visible))
    if ind is None or not hasattr(ind, "solver"):       # stopped before its first shot
        return result.pages
    if final and ind.final_irradiance is not None:
        return ind.pages()
    return ind.pages(gather=False)
