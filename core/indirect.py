"""Inter-reflection on top of a direct bake, on the maps themselves (the report's §6).

Three levels, all made of map vertices: **texels** (every baked map vertex,
:mod:`.texels`: what the maps finally hold), **elements** (on each face a grid of map
vertices every ``stride`` texels: the receivers of :class:`.radiosity.Solver`) and
**patches** (blocks of ``patch`` x ``patch`` elements: the shooters, :mod:`.patches`).
:class:`Indirect` builds them, solves with occluded analytic or hemicube factors
(:mod:`.factor_pool`), and gives every texel's indirect irradiance ((N, 3) linear RGB,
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
from . import source_split
from . import texels as texels_mod
from . import texel_stage
from .element_grid import axis_nodes, nearest_node
from .factor_pool import FactorPool, HitItems

__all__ = ["Indirect", "add_to_pages", "hidden_shift", "choose_stride", "balance_rows",
           "REACH_CLIP", "BALANCE_GAIN"]

#: Largest gain on what elements pass on of a shot (its measured reach over the
#: factors' sum; a shot is never passed on above what lands, however small the sum).
REACH_CLIP = 1.5
#: ``form_factors='auto'`` takes analytic factors up to this many element x patch
#: pairs, the hemicube beyond (docs/bake.md: where each is faster).
ANALYTIC_PAIRS = 10_000_000
#: An element's node that sees more than this fraction of its test rays meet the
#: unlit side of surfaces is hidden: the element receives at another of its texels.
HIDDEN = 0.5
#: Test rays per node (and per candidate texel) of that check.
BURIAL_PROBE = 16
#: The hemicube's patches that carry the first :data:`EXACT_SHARE` of the first
#: bounce's power (at most :data:`EXACT_PATCHES` of them) get analytic factors
#: (`Indirect._exact_steps`).
EXACT_SHARE = 0.9
EXACT_PATCHES = 256
#: ... from receivers farther than this many patch radii (nearer ones, beside a
#: junction, keep the hemicube's: it resolves a near patch well, and point
#: factors there miss light that goes into the corner).
EXACT_NEAR = 4.0
#: Largest gain (and 1 / the largest loss) :func:`balance_rows` gives a row.
BALANCE_GAIN = 4.0
#: Hemicube resolution of the shares analytic rows are balanced to.
BALANCE_RES = 16
#: World share of a hemicube beyond which analytic rows keep their own sum
#: (plus what the hemicube sees lost), see :func:`balance_rows`.
BALANCE_OPEN = 0.02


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
        that meets baked surfaces (:func:`balance_rows`): light the factors drop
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
        #: gains :func:`balance_rows` gave their rows; None before the factors
        self.row_shares = None
        self.row_gain = None
        #: counts of :func:`.source_split.split_correction` (patches split, element x
        #: patch pairs given occluded factors); None before it ran
        self.split_stats = None
        #: patches given analytic factors among the hemicube's (`_exact_steps`)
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
        self.texel_corners = None       # texel_stage.corners: (N,4) elements, weights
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
        split = self.split and self._options["bounces"] != 0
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
                self.row_gain = balance_rows(rows, shares, dead=self._dead_patches())
            yield from texels_mod.within(self._exact_steps(rows), 0.9 * part, part)
            self._hc_columns = rows
            sv.set_matrix(rows)
            sv.set_landing((rc.area @ rows) / sv.patch_area)
        elif self.tracer is not None:
            if self.balance and sv.matrix is not None:
                # every column now (the solve would shoot nearly every patch), rows
                # balanced to what a hemicube at each element sees of the surfaces
                yield from texels_mod.within(self._analytic_steps(), 0.0, part)
                sv.set_landing((rc.area @ sv.matrix) / sv.patch_area)
            elif self.reach_rays > 0:
                sv.set_landing(self._reach(np.arange(sv.n_patches)))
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
        the solver each patch's world and other shares (its elements' area-weighted
        means: a patch's light leaves as its elements' hemispheres see), for the
        ledger."""
        rc, sv = self.elements, self.solver
        self.row_shares = shares
        A = np.bincount(sv.patch_of, rc.area, minlength=sv.n_patches)
        for k, name in enumerate(("escape", "absorb")):
            num = np.bincount(sv.patch_of, rc.area * shares[:, k], minlength=sv.n_patches)
            setattr(sv, name, np.where(A > 0, num / np.where(A > 0, A, 1.0), 0.0))

    def _dead_patches(self):
        """(M,) bool: patches whose elements hold no area (they never shoot)."""
        sv = self.solver
        return np.bincount(sv.patch_of, self.elements.area, minlength=sv.n_patches) <= 0

    def _analytic_steps(self, chunk=64):
        """Generator (yields the fraction done): every patch's analytic column into
        the solver's matrix, then the rows balanced (:func:`balance_rows`) to the
        shares a coarse hemicube (:data:`BALANCE_RES`) at each element sees."""
        rc, sv = self.elements, self.solver
        items = self._hit_items()
        shares = np.zeros((len(rc), 3))
        coarse = np.zeros((len(rc), sv.n_patches), np.float32)
        step = max(64, (len(rc) + 9) // 10)
        for a in range(0, len(rc), step):
            b = min(len(rc), a + step)
            coarse[a:b], shares[a:b] = self.pool.rows(rc.points[a:b], rc.normals[a:b], items,
                                                      sv.n_patches, BALANCE_RES, shares=True)
            yield 0.2 * b / len(rc)
        self._set_shares(shares)
        every = np.arange(sv.n_patches)
        for a in range(0, len(every), chunk):
            sv.factors_to(every[a:a + chunk])
            yield 0.2 + 0.8 * min(1.0, (a + chunk) / len(every))
        # a receiving point whose analytic factors see almost nothing of what its
        # hemicube sees (every shadow ray blocked at a contact) takes the hemicube's row
        want = 1.0 - shares[:, 0] - shares[:, 1]
        blind = np.flatnonzero((sv.matrix.sum(axis=1) < 0.5 * want) & (want > 0.05))
        if len(blind):
            sv.matrix[blind] = coarse[blind]
        del coarse
        self.row_gain = balance_rows(sv.matrix, shares, dead=self._dead_patches(), exact=True)
        sv.transfer[:] = 1.0        # balanced rows: what lands is what they receive

    def _exact_steps(self, rows, chunk=32):
        """Generator (yields the fraction done) giving the first bounce's brightest
        patches occluded analytic columns in the hemicube's ``rows`` (Ne, M), in place:
        those carrying the first :data:`EXACT_SHARE` of its power that lands on a
        receiver (:data:`EXACT_PATCHES` at most), from receivers beyond
        :data:`EXACT_NEAR` patch radii.  Each row keeps the hemicube's sum (the solid
        angle it sees, exact in a closed room): the rest of the row takes up the
        difference.  A 32-pixel hemicube aliases a small bright source seen from afar
        (a sun patch seen from a wall): a room lit through a window had its walls
        2-3 % off a gather of the same maps, either way (``docs/bake.md``)."""
        sv, rc = self.solver, self.elements
        power = np.bincount(sv.patch_of, (rc.radiance0 @ radiosity.LUMA) * rc.area,
                            minlength=sv.n_patches)
        power *= (rc.area @ rows) / sv.patch_area           # the share that lands
        if power.sum() <= 0 or EXACT_PATCHES <= 0:
            return
        order = np.lexsort((np.arange(sv.n_patches), -power))
        order = order[power[order] > 0]
        upto = np.searchsorted(np.cumsum(power[order]), EXACT_SHARE * power.sum()) + 1
        ms = np.sort(order[:min(upto, EXACT_PATCHES)])
        poly = self.solver_polygons[ms]
        centre = poly.mean(axis=1)
        radius = np.linalg.norm(poly - centre[:, None], axis=2).max(axis=1)
        jobs, cols = [], []
        for a in range(0, len(ms), chunk):
            part = [(int(m), np.flatnonzero(np.linalg.norm(rc.points - centre[a + k], axis=1)
                                            > EXACT_NEAR * radius[a + k]))
                    for k, m in enumerate(ms[a:a + chunk].tolist())]
            cols += self.pool.factors(rc.points, rc.normals, self.solver_polygons, part,
                                      self.patch_contours)
            jobs += part
            yield min(1.0, (a + chunk) / len(ms))
        total = rows.sum(axis=1, dtype=np.float64)
        old = np.zeros(len(rc))
        new = np.zeros(len(rc))
        for (m, far), c in zip(jobs, cols):
            old[far] += rows[far, m]
            new[far] += c
        rest = total - old
        scale = np.where(rest > 1e-6, (total - new) / np.where(rest > 1e-6, rest, 1.0), 1.0)
        rows *= np.clip(scale, 0.0, 2.0).astype(rows.dtype)[:, None]
        for (m, far), c in zip(jobs, cols):
            rows[far, m] = c
        self.exact_patches = len(ms)

    # -- levels ---------------------------------------------------------------
    def _build_elements(self):
        """Elements: the texels on each face's grid nodes (vectorized over faces)."""
        tx = self.texels
        res = np.asarray(self.input.views.resolution, np.int64).reshape(-1, 2)
        self.node_axes_u = axis_nodes(res[:, 0], self.stride)
        self.node_axes_v = axis_nodes(res[:, 1], self.stride)
        (ou, pu), (ov, pv) = self.node_axes_u, self.node_axes_v
        a = nearest_node(ou, pu, tx.face, tx.i)
        b = nearest_node(ov, pv, tx.face, tx.j)
        el_key = packed_keys.pack(tx.face, a, b)            # (face, a, b) of the nearest node
        on_node = (pu[ou[tx.face] + a] == tx.i) & (pv[ov[tx.face] + b] == tx.j)
        nodes = np.flatnonzero(on_node)
        nodes = nodes[np.argsort(el_key[nodes], kind="stable")]
        keys = el_key[nodes]
        at = packed_keys.find_keys(keys, el_key)
        of = at.copy()
        # texels whose node has no texel: the nearest element of their face
        lost = np.flatnonzero(at < 0)
        if len(lost):
            nf = tx.face[nodes]
            lo = np.searchsorted(nf, tx.face[lost], side="left")
            hi = np.searchsorted(nf, tx.face[lost], side="right")
            cnt = hi - lo
            has = cnt > 0
            lost, lo, cnt = lost[has], lo[has], cnt[has]
            if len(lost):
                owner = np.repeat(np.arange(len(lost)), cnt)
                cand = np.repeat(lo - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt) \
                    + np.arange(cnt.sum())
                d = ((tx.i[lost[owner]] - tx.i[nodes[cand]]) ** 2
                     + (tx.j[lost[owner]] - tx.j[nodes[cand]]) ** 2)
                best = np.lexsort((cand, d, owner))
                head = np.r_[True, owner[best][1:] != owner[best][:-1]]
                of[lost[owner[best][head]]] = cand[best][head]
        keep = of >= 0
        # an element whose node has no area (buried under an object, off the face)
        # or looks out from inside geometry (most rays meet the unlit side of
        # surfaces: a floor under a wall of abutting boxes) receives at its texel
        # that looks out best instead, of largest area, nearest the node on ties:
        # a hidden point would receive nothing for the visible area it stands for,
        # and everything looking at that area would see it black
        nodes = nodes.copy()
        hidden = self._hidden_fraction(nodes)
        dead = np.flatnonzero((tx.area[nodes] <= 0) | (hidden > HIDDEN))
        if len(dead):
            is_dead = np.zeros(len(nodes), bool)
            is_dead[dead] = True
            mine = np.flatnonzero(keep & (tx.area > 0) & is_dead[np.maximum(of, 0)])
            if len(mine):
                e = of[mine]
                d2 = (tx.i[mine] - tx.i[nodes[e]]) ** 2 + (tx.j[mine] - tx.j[nodes[e]]) ** 2
                h = np.round(self._hidden_fraction(mine) * BURIAL_PROBE)
                order = np.lexsort((d2, -tx.area[mine], h, e))    # per element: best first
                first = np.r_[True, e[order][1:] != e[order][:-1]]
                nodes[e[order][first]] = mine[order][first]
        self.element_texel = nodes                  # (Ne,) texel index of each element
        self.element_of_texel = of                  # (N,) element of each texel, -1: none
        self.element_ab = np.stack(packed_keys.unpack(keys)[1:], 1)
        self.element_key = keys                     # (Ne,) (face, a, b), ascending
        self.texel_ok = keep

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
        want = self._reach(ms)
        scale = np.where(got > 0, want / np.where(got > 0, got, 1.0), 1.0)
        self.solver.transfer[ms] = np.minimum(scale, REACH_CLIP)
        return cols

    def _reach(self, ms):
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


def balance_rows(matrix, shares, gain=None, dead=None, exact=False):
    """Scale each receiver's row of ``matrix`` (Ne, M), in place, so that it sums to
    the share of its hemisphere that meets baked surfaces: ``1 - world - other``
    of its hemicube ``shares`` (Ne, 3).  The hemicube's *lost* cells (the back of a
    surface, a map vertex without an element: a receiving point at a junction, a
    crack between abutting boxes) then stand for the light of the rest of the row,
    not for black; a closed furnace is exact at the elements.  The gain is clipped
    to [1 / ``gain``, ``gain``] (:data:`BALANCE_GAIN`); rows summing to 0 stay.
    ``dead`` (M,) bool: patches that hold no area (every texel of theirs buried):
    what a row gives them is lost too, their columns are emptied.  ``exact``: the
    rows are analytic factors.  Where the hemicube sees no world, its cells tell
    exactly how much of the hemisphere is surface; where the world shows, a coarse
    hemicube's share of it aliases (about 1 % of a unit square's factor at 16 cells)
    and the analytic row is exact but for what the hemicube sees lost: the target
    goes from the first to ``row + lost`` as the world's share grows to
    :data:`BALANCE_OPEN`.  Returns the (Ne,) gains applied."""
    gain = BALANCE_GAIN if gain is None else float(gain)
    if dead is not None and np.any(dead):
        matrix[:, np.flatnonzero(dead)] = 0
    total = np.asarray(matrix.sum(axis=1, dtype=np.float64)).reshape(-1)
    want = np.clip(1.0 - shares[:, 0] - shares[:, 1], 0.0, 1.0)
    if exact:
        w = np.clip(1.0 - (shares[:, 0] + shares[:, 1]) / BALANCE_OPEN, 0.0, 1.0)
        want = w * want + (1.0 - w) * (total + shares[:, 2])
    g = np.where(total > 1e-9, want / np.where(total > 1e-9, total, 1.0), 1.0)
    g = np.clip(g, 1.0 / gain, gain)
    matrix *= g.astype(matrix.dtype)[:, None]
    return g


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
