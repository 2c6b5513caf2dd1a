"""Inter-reflection by progressive-refinement radiosity on the maps.

The report (§6, future work) proposes to run the energy distribution on the
shadow maps themselves instead of on patches.  This module does that with
Cohen et al.'s progressive refinement (SIGGRAPH 1988), two-level:

* **receivers** are the map vertices (every one of them, N in all);
* **shooters** are *patches*: blocks of ``patch_texels x patch_texels`` map
  vertices of one face.  A patch's unshot power per channel is
  ``Phi = pi * sum(unshot_radiance * area)`` over its map vertices; it shoots
  as the rectangle its vertices' cells cover in the face plane (cell of
  vertex (i, j): ``[(i-1/2) h, (i+1/2) h] x [(j-1/2) h, (j+1/2) h]``, h the
  face's texel), with uniform radiance ``L = Phi / (pi * A_rect)`` (so the
  power that leaves it is exactly Phi).  Exact for planar faces.

A shot adds, at every receiver r, ``E_r = pi L F(r -> patch)`` (analytic
point-to-polygon factor, times the traced visible fraction when a tracer is
given), ``B_r += albedo_r E_r / pi`` and the same to r's unshot radiance; the
patch's unshot is set to 0.  Receivers coplanar with the patch get F = 0 by
the kernel itself.  ``radiance0`` (the direct bake's first-bounce reflected
radiance, without emission) is the initial unshot radiance; emission is never
shot again (the direct bake did it).  ``Solution.radiance`` is the indirect
radiance to *add* to the direct result (it excludes ``radiance0``).

Choices
-------
* Patch selection: the ``batch`` patches with the largest unshot luminance
  (Rec. 709 weights) shoot together in one step (one vectorised form-factor
  call of N x batch), ties broken by the lower patch index (deterministic).
  Patches shot together do not see each other's energy of this step; it goes
  to their unshot and is shot later, so the fixed point is unchanged.
  When the ``batch`` brightest patches all have their factor column cached,
  the step shoots every cached patch that holds light instead (a *sweep*,
  one matrix product, no new factors): in a closed, bright room the unshot
  light falls by only about (1 - albedo) / patches per shot, and the tens of
  thousands of shots it needs would otherwise be taken ``batch`` at a time
  (a 4 m room, albedo 0.7, 10 cm texels: 8,000 shots, 500 steps to 1 %).
* Cost per shot is O(N).  Shots to converge grow with the number of patches,
  so with a fixed ``patch_texels`` total cost grows as N * patches ~ N^2 /
  patch_texels^2.  ``max_patches`` bounds the patch count (patch_texels is
  enlarged, the same for all faces) so that the cost grows linearly in N;
  ``bench/bench_radiosity.py`` measures both.
* Energy bookkeeping per step, per channel: ``shot`` (power leaving the
  shooters), ``received = sum E_r area_r``, ``absorbed = sum (1-albedo) E
  area``, ``reflected = sum albedo E area`` (goes to unshot), ``escaped =
  shot - received``.  ``escaped`` is light that hits no receiver (an open
  scene) *plus* the discretisation error of sampling irradiance at map
  vertices (can be slightly negative).  Invariant, exact to rounding at every
  step: initial unshot = sum(absorbed) + sum(escaped) + unshot now.
* Stop: unshot power < ``threshold`` x the initial one in every RGB channel
  (and, while the next shots reuse cached factors, on to ``free_factor`` x
  that, unless what is left lies with patches that never shot), or
  ``max_shots`` patch shots, or no patch with positive power.
* ``ambient=True``: Cohen's ambient term for the energy not yet shot,
  ``albedo_r * R * sum(unshot A) / sum(A)``, ``R = 1 / (1 - mean albedo)``
  (area-weighted), added to ``radiance`` (for previews; it is not part of
  the energy bookkeeping).
* ``tracer=None`` skips visibility (convex enclosures such as a box, or a
  quick preview); with a tracer the factors come from
  :func:`occlusion.polygon_factors` (deterministic, keyed by receiver), the
  function that gives a rectangular area light's direct light: a patch's
  shot is a polygon emitter's light.
* ``two_sided`` is passed to the factor kernels: patches reflect from both
  sides (receivers behind a patch's plane receive too).
* A patch's rectangle is the bounding box of its vertices' cells.  Where a
  block is only partly inside the face (the map grid covers the face's
  bounding rectangle; vertices outside the face are not receivers) or a
  border vertex's cell overhangs the face edge by h/2, the rectangle covers
  more than the surface: the power is still exact (L uses the rectangle's
  area) but is emitted from slightly the wrong place.
* Escaped also counts light stopped by geometry that has no receivers (a
  blocker in the tracer but not in the maps).
* ``hemicube=True``: factors from Cohen & Greenberg's hemicube at every
  receiver (``hemicube_res``, exact cell factors), cast by rays against the
  patches themselves (:func:`patch_hemicube_rows`): the patches are the whole
  scene (a ``tracer`` is not used), they hide each other, and a patch seen
  from its back hides what is behind it and receives nothing (unless
  ``two_sided``).  All factors are computed at the first shot.
* Bounce cap (``bounces``): unshot light is kept per generation, so the
  number of reflections is known; the last generation is received but not
  shot again.  A new generation whose power would be below
  :data:`NEGLIGIBLE` of the initial power is merged into the one before
  (its light may take one bounce more than the cap; energy is unchanged):
  otherwise a cap of 64 bounces keeps 64 generations of which all but the
  first 20 or so hold nothing measurable, and every step pays for them.

Nothing here imports Blender.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .occlusion import polygon_factors

#: A generation holding less than this fraction of the initial power (in
#: every channel) is not opened; its light joins the generation before.
NEGLIGIBLE = 1e-7

__all__ = ["Receivers", "Step", "Solution", "Solver", "solve", "LUMA",
           "face_frames"]

#: Rec. 709 luminance weights used to rank patches and for the stop test.
from .color import LUMA  # noqa: E402  (one home for the weights)


@dataclass
class Receivers:
    """Map vertices standing for surface (plain arrays).

    Attributes
    ----------
    points, normals : (N,3) float64
        Surface points and unit normals of the baked side.
    albedo : (N,3) float64
        Linear RGB diffuse albedo in [0, 1] (1 converges only with
        ``max_shots`` or in an open scene).
    area : (N,) float64
        World area each map vertex stands for (m^2).
    face : (N,) int
        Face index.
    ij : (N,2) int
        Map-vertex indices in its face.
    face_origin : (F,3) float64
        World position of map vertex (0, 0) of each face.
    face_u, face_v : (F,3) float64
        Unit plane axes of each face (vertex (i,j) at origin + h (i u + j v)).
    face_texel : (F,) float64
        Texel size h of each face.
    radiance0 : (N,3) float64
        First-bounce outgoing radiance of the direct bake without emission
        (albedo E_direct / pi): the initial unshot radiance.
    """
    points: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    area: np.ndarray
    face: np.ndarray
    ij: np.ndarray
    face_origin: np.ndarray
    face_u: np.ndarray
    face_v: np.ndarray
    face_texel: np.ndarray
    radiance0: np.ndarray

    def __post_init__(self):
        f64 = lambda a, s: np.ascontiguousarray(np.asarray(a, np.float64).reshape(s))  # noqa: E731
        self.points = f64(self.points, (-1, 3))
        n = len(self.points)
        self.normals = f64(self.normals, (n, 3))
        self.albedo = f64(np.broadcast_to(self.albedo, (n, 3)), (n, 3))
        self.area = f64(np.broadcast_to(self.area, (n,)), (n,))
        self.face = np.asarray(self.face, np.int64).reshape(n)
        self.ij = np.asarray(self.ij, np.int64).reshape(n, 2)
        self.face_origin = f64(self.face_origin, (-1, 3))
        F = len(self.face_origin)
        self.face_u = f64(self.face_u, (F, 3))
        self.face_v = f64(self.face_v, (F, 3))
        self.face_texel = f64(np.broadcast_to(self.face_texel, (F,)), (F,))
        self.radiance0 = f64(np.broadcast_to(self.radiance0, (n, 3)), (n, 3))
        if n and (self.face.min() < 0 or self.face.max() >= F):
            raise ValueError("face indices out of range of the face arrays")
        if np.any(self.area < 0) or np.any(self.albedo < 0) or np.any(self.albedo > 1):
            raise ValueError("need area >= 0 and 0 <= albedo <= 1")
        if n and (self.ij.min() < 0 or self.ij.max() >= 1 << 21):
            raise ValueError("map-vertex indices must be in [0, 2**21)")

    def __len__(self):
        return len(self.points)


@dataclass
class Step:
    """One batch of shots (per-channel powers, RGB (3,) arrays, watts)."""
    patches: np.ndarray          # indices of the patches shot
    shot: np.ndarray             # power leaving the shooters
    received: np.ndarray         # sum E area over receivers
    absorbed: np.ndarray         # sum (1 - albedo) E area
    reflected: np.ndarray        # sum albedo E area (into unshot, or dropped)
    escaped: np.ndarray          # shot - received
    unshot: np.ndarray           # shootable unshot power left after the step
    shots: int                   # patch shots so far
    dropped: np.ndarray = None   # reflected light beyond the bounce cap (not shot)


@dataclass
class Solution:
    radiance: np.ndarray         # (N,3) indirect radiance to add to the direct
    unshot_fraction: float       # unshot luminance power / initial
    shots: int
    history: list = field(default_factory=list)   # list of Step
    converged: bool = False
    n_patches: int = 0
    patch_texels: int = 0


def face_frames(views):
    """``(face_origin, face_u, face_v, face_texel)`` for :class:`Receivers`
    from a :class:`views.Views`: map vertex (i, j) of face f lies at
    ``face_origin[f] + texel[f] * (i u + j v)`` on the face's view plane.

    For a curved (clustered, non-planar) face the patches shoot from that
    plane, not from the surface: an approximation.
    """
    u = np.asarray(views.u_axis, np.float64)
    v = np.asarray(views.v_axis, np.float64)
    o = (np.asarray(views.centre, np.float64)
         + views.origin[:, :1] * u + views.origin[:, 1:2] * v)
    return o, u, v, np.asarray(views.texel_size, np.float64)


def _patch_keys(rc, p):
    """One int64 per receiver, ordered by (face, i // p, j // p)."""
    return (rc.face << 42) + ((rc.ij[:, 0] // p) << 21) + rc.ij[:, 1] // p


def _count_patches(rc, p):
    return len(np.unique(_patch_keys(rc, p)))


def _patches(rc, p):
    """Patch index per receiver and the patch rectangles (M,4,3), areas (M,)."""
    uniq, inv = np.unique(_patch_keys(rc, p), return_inverse=True)
    inv = inv.reshape(-1)
    M = len(uniq)
    big = np.iinfo(np.int64).max
    imin = np.full(M, big); jmin = np.full(M, big)
    imax = np.full(M, -big); jmax = np.full(M, -big)
    np.minimum.at(imin, inv, rc.ij[:, 0]); np.maximum.at(imax, inv, rc.ij[:, 0])
    np.minimum.at(jmin, inv, rc.ij[:, 1]); np.maximum.at(jmax, inv, rc.ij[:, 1])
    poly, area = patch_rectangles(rc, uniq >> 42, imin - 0.5, imax + 0.5,
                                  jmin - 0.5, jmax + 0.5, inv)
    return inv, poly, area


def patch_rectangles(rc, face, s0, s1, t0, t1, patch_of):
    """Rectangles ``[s0, s1] x [t0, t1]`` (texel units of each patch's face
    plane, map vertex (i, j) at (i, j)) as (M,4,3) world polygons whose
    right-hand front faces the baked side (the normal of the patch's first
    receiver in ``patch_of``), and their world areas (M,)."""
    f = np.asarray(face, np.int64)
    M = len(f)
    h = rc.face_texel[f][:, None]
    o, u, v = rc.face_origin[f], rc.face_u[f], rc.face_v[f]
    s0, s1 = np.asarray(s0, np.float64)[:, None] * h, np.asarray(s1, np.float64)[:, None] * h
    t0, t1 = np.asarray(t0, np.float64)[:, None] * h, np.asarray(t1, np.float64)[:, None] * h
    poly = np.stack([o + s0 * u + t0 * v, o + s1 * u + t0 * v,
                     o + s1 * u + t1 * v, o + s0 * u + t1 * v], axis=1)
    first = np.full(M, len(patch_of), np.int64)
    np.minimum.at(first, patch_of, np.arange(len(patch_of)))
    nrm = rc.normals[np.minimum(first, len(rc) - 1)]
    flip = np.einsum("ij,ij->i", np.cross(u, v), nrm) < 0
    poly[flip] = poly[flip][:, ::-1]
    area = ((s1 - s0) * (t1 - t0))[:, 0] * np.linalg.norm(np.cross(u, v), axis=1)
    return poly, area


class Solver:
    """Progressive refinement on map vertices; see the module docstring.

    ``steps()`` is a generator: it yields a :class:`Step` after each batch of
    shots and can be abandoned at any point; ``radiance`` (and
    ``solution()``) are valid between steps.

    Extra parameters
    ----------------
    patches : (patch_of (N,), polygons (M,4,3), area (M,)), optional
        Shooters given by the caller instead of ``patch_texels`` blocks.
    bounces : int, optional
        Bounce cap: unshot light is kept per generation (``radiance0`` is
        generation 0) and generation ``bounces - 1`` is the last one shot;
        what it reflects is added to the radiance but never shot
        (``Step.dropped``).  None: unlimited.
    min_samples, max_samples : int
        Shadow rays per receiver and patch (:func:`occlusion.polygon_factors`).
    cache_bytes : int
        Factor columns (receivers x patch, with visibility) are kept and
        reused when a patch shoots again, up to this many bytes.
    columns : callable, optional
        ``columns(patch_ids) -> list of (N,) factors`` replaces the
        built-in computation (e.g. spread over worker processes).
    free_factor : float
        Below ``threshold`` the solver goes on shooting while every shot
        reuses cached factor columns (matrix-vector work only), down to
        ``threshold * free_factor``; 1 stops at the threshold.
    """

    def __init__(self, receivers, tracer=None, threshold=0.01, max_shots=None,
                 patch_texels=8, two_sided=False, hemicube=False,
                 ambient=False, progress=None, batch=16, max_patches=None,
                 min_samples=16, max_samples=64, patches=None, bounces=None,
                 cache_bytes=768 << 20, columns=None, free_factor=0.1, hemicube_res=64):
        rc = receivers if isinstance(receivers, Receivers) else Receivers(**receivers)
        self.rc = rc
        self.tracer = tracer
        self.columns = columns
        self.free_factor = float(free_factor)
        self.threshold = float(threshold)
        self.max_shots = None if max_shots is None else int(max_shots)
        self.two_sided = bool(two_sided)
        self.ambient = bool(ambient)
        self.progress = progress
        self.batch = max(1, int(batch))
        self.min_samples, self.max_samples = int(min_samples), int(max_samples)
        if patches is not None:
            patch_of, poly, area = patches
            self.patch_of = np.asarray(patch_of, np.int64).reshape(len(rc))
            self.polygons = np.asarray(poly, np.float64)
            self.patch_area = np.asarray(area, np.float64)
            self.patch_texels = 0
        else:
            p = max(1, int(patch_texels))
            if max_patches is not None and len(rc):
                # smallest block (>= patch_texels) giving at most max_patches
                p = max(p, int(np.sqrt(len(rc) / max(1, int(max_patches)))))
                while _count_patches(rc, p) > max_patches and p < 1 << 30:
                    p += 1
            self.patch_texels = p
            self.patch_of, self.polygons, self.patch_area = _patches(rc, p)
        self.n_patches = len(self.polygons)
        if hemicube and columns is None:
            self.columns = self._hemicube_columns
            self._hemicube = None
            self.hemicube_res = int(hemicube_res)
        self.bounces = None if bounces is None else max(0, int(bounces))
        G = 1 if self.bounces is None else max(1, self.bounces)
        self.B = np.zeros((len(rc), 3))
        self.irradiance = np.zeros((len(rc), 3))   # indirect E at the receivers
        self.unshot = np.zeros((G, len(rc), 3))
        self._top = 1                         # generations [0, _top) may hold light
        if self.bounces != 0:
            self.unshot[0] = rc.radiance0
        self.dropped = np.zeros(3)
        #: (M,3) radiance each patch has shot so far (all generations).
        self.shot_radiance = np.zeros((self.n_patches, 3))
        #: (M,) scale of what receivers pass on (reflect into unshot) of each
        #: patch's shot, against what they show (``irradiance``, ``B``); set by
        #: a ``columns`` hook that knows how much of a shot really lands
        #: (``indirect.Indirect``, measured by rays).  1: the factors' own.
        self.transfer = np.ones(self.n_patches)
        #: (N, M) factor columns of every patch shot so far (``have``), when they
        #: fit ``cache_bytes``; else a dict of the columns that fit
        self.matrix = None
        self.have = np.zeros(self.n_patches, bool)
        self._columns = {}
        self._cache_left = int(cache_bytes)
        if len(rc) * self.n_patches * 8 <= self._cache_left:
            self.matrix = np.zeros((len(rc), self.n_patches), order="F")
        self.shots = 0
        self.history = []
        self.initial = np.pi * (rc.radiance0 * rc.area[:, None]).sum(axis=0)
        self.initial_luma = float(self.initial @ LUMA)
        A = rc.area.sum()
        self._rho_mean = (rc.albedo * rc.area[:, None]).sum(0) / A if A > 0 else np.zeros(3)
        self.converged = self.initial_luma <= 0 or self.bounces == 0

    # -- state ----------------------------------------------------------------
    def _patch_power(self):
        """(T, M, 3) unshot power of each live generation and patch (T = the
        generations that can hold light yet)."""
        t = self._top
        w = self.unshot[:t] * self.rc.area[None, :, None]
        M = self.n_patches
        key = (np.arange(t)[:, None] * M + self.patch_of[None, :]).ravel()
        out = np.empty((t, M, 3))
        for c in range(3):
            out[..., c] = np.bincount(key, w[..., c].ravel(), minlength=t * M).reshape(t, M)
        return np.pi * out

    def _unshot_power(self):
        return np.pi * np.einsum("gnc,n->c", self.unshot[:self._top], self.rc.area)

    @property
    def unshot_fraction(self):
        """Unshot power / initial power, the largest over the RGB channels (a
        luminance ratio would let a strongly coloured bounce lag)."""
        if self.initial_luma <= 0:
            return 0.0
        init = self.initial
        ratio = np.where(init > 0, self._unshot_power() / np.where(init > 0, init, 1.0), 0.0)
        return float(ratio.max())

    def ambient_irradiance(self):
        """(3,) Cohen's ambient irradiance for the light not yet shot."""
        A = self.rc.area.sum()
        if A <= 0:
            return np.zeros(3)
        return np.pi * (self._unshot_power() / np.pi / A
                        / np.maximum(1.0 - self._rho_mean, 1e-6))

    @property
    def radiance(self):
        """Indirect outgoing radiance so far (N,3), with the ambient term if on."""
        if not self.ambient:
            return self.B.copy()
        return self.B + self.rc.albedo * self.ambient_irradiance() / np.pi

    def solution(self):
        return Solution(radiance=self.radiance, unshot_fraction=self.unshot_fraction,
                        shots=self.shots, history=list(self.history),
                        converged=self.converged, n_patches=self.n_patches,
                        patch_texels=self.patch_texels)

    # -- shooting -------------------------------------------------------------
    def _hemicube_columns(self, ms):
        if self._hemicube is None:
            self._hemicube = patch_hemicube_rows(self.rc.points, self.rc.normals,
                                                 self.polygons, self.hemicube_res,
                                                 self.two_sided)
            self.set_matrix(np.asfortranarray(self._hemicube))
        return [self._hemicube[:, m] for m in ms]

    def set_matrix(self, matrix):
        """Give every patch's factor column at once ((N, M), e.g. the hemicube's):
        no column is computed or copied again."""
        self.matrix = np.asarray(matrix)
        self.have[:] = True
        self._columns = {}

    def column(self, m):
        """(N,) factor column of patch ``m`` (None if not known yet)."""
        if self.have[m]:
            return self.matrix[:, m] if self.matrix is not None else self._columns[m]
        return None

    def _factors(self, sel):
        """(N, k) factors from every receiver to patches ``sel`` (cached)."""
        rc = self.rc
        need = [m for m in sel.tolist() if not self.have[m]]
        fresh = {}
        if need:
            if self.columns is not None:
                cols = self.columns(need)
                if self.have[need].all():        # the hook gave the whole matrix
                    cols = None
                else:
                    cols = np.stack(cols, axis=1)
            else:       # patches are polygon emitters: the direct light's path
                cols = polygon_factors(rc.points, rc.normals, list(self.polygons[need]),
                                       self.tracer, two_sided=self.two_sided,
                                       counts=(self.min_samples, self.max_samples, 0.01))
            if cols is not None:
                for m, col in zip(need, cols.T):
                    if self.matrix is not None:
                        self.matrix[:, m] = col
                        self.have[m] = True
                    elif self._cache_left >= col.nbytes:
                        self._columns[m] = np.ascontiguousarray(col)
                        self._cache_left -= col.nbytes
                        self.have[m] = True
                    else:
                        fresh[m] = col
        if self.matrix is not None:
            return self.matrix[:, sel]
        return np.stack([self._columns[m] if m in self._columns else fresh[m]
                         for m in sel.tolist()], axis=1)

    def _shoot(self, sel, L):
        """(T, N, 3) irradiance at the receivers from patches ``sel`` shooting
        radiance ``L`` (T, k, 3): one product with the whole matrix when the
        shooters are most of it (a sweep), else with their columns."""
        if self.matrix is not None and len(sel) > 0.25 * self.n_patches and self.have[sel].all():
            full = np.zeros((L.shape[0], self.n_patches, 3))
            full[:, sel] = L
            return np.pi * np.matmul(self.matrix[None], full)
        return np.pi * np.matmul(self._factors(sel)[None], L)

    def steps(self):
        rc = self.rc
        capped = self.bounces is not None
        while not self.converged:
            if self.max_shots is not None and self.shots >= self.max_shots:
                break
            power = self._patch_power()                         # (G,M,3)
            luma = power.sum(axis=0) @ LUMA
            unshot = self.unshot_fraction
            free = unshot < self.threshold       # done; go on only while it costs nothing
            if free and unshot < self.threshold * self.free_factor:
                self.converged = True
                break
            cached = self.have
            if free:                              # only patches whose factors are cached
                luma = np.where(cached, luma, 0.0)
                if luma.sum() <= self.threshold * self.free_factor * self.initial_luma:
                    self.converged = True         # the rest lies with never-shot patches
                    break
            order = np.lexsort((np.arange(self.n_patches), -luma))
            order = order[luma[order] > 0]
            sel = order[:self.batch]
            if sel.size and cached[sel].all():    # a sweep: every cached lit patch at once
                sel = order[cached[order]]
            if self.max_shots is not None:
                sel = sel[:self.max_shots - self.shots]
            if sel.size == 0:
                self.converged = True
                break
            t = self._top
            shot = power[:, sel]                                # (T,k,3)
            L = shot / (np.pi * self.patch_area[sel])[None, :, None]
            E = self._shoot(sel, L)                             # (T,N,3) shown
            s = self.transfer[sel]
            if np.any(s != 1.0):                                # passed on
                Es = self._shoot(sel, L * s[None, :, None])
            else:
                Es = E
            self.shot_radiance[sel] += L.sum(axis=0)
            # shooters give their unshot away before they receive again
            self.unshot[:t, np.isin(self.patch_of, sel)] = 0.0
            Ek = E.sum(axis=0)
            self.B += rc.albedo * Ek / np.pi
            self.irradiance += Ek
            E = Es
            Et = E.sum(axis=0)
            dB = rc.albedo * Et / np.pi
            dropped = np.zeros(3)
            if capped:
                nxt = rc.albedo[None] * E / np.pi                 # generation g -> g+1
                G = len(self.unshot)
                last = np.pi * (nxt[-1] * rc.area[:, None]).sum(0)
                if t < G and np.all(last <= NEGLIGIBLE * self.initial):
                    self.unshot[1:t] += nxt[:-1]          # merged into generation t - 1
                    self.unshot[t - 1] += nxt[-1]
                elif t < G:
                    self.unshot[1:t + 1] += nxt
                    self._top = t + 1
                else:
                    self.unshot[1:] += nxt[:-1]
                    dropped = np.pi * (nxt[-1] * rc.area[:, None]).sum(0)
            else:
                self.unshot[0] += dB
            self.dropped = self.dropped + dropped
            Ea = Et * rc.area[:, None]
            received = Ea.sum(0)
            reflected = (rc.albedo * Ea).sum(0)
            shot_t = shot.sum(axis=(0, 1))
            self.shots += int(sel.size)
            st = Step(patches=sel, shot=shot_t, received=received,
                      absorbed=received - reflected, reflected=reflected,
                      escaped=shot_t - received, unshot=self._unshot_power(),
                      shots=self.shots, dropped=dropped)
            self.history.append(st)
            if self.progress is not None:
                self.progress(self.shots, self.unshot_fraction)
            yield st

    def run(self):
        for _ in self.steps():
            pass
        return self.solution()


def patch_hemicube_rows(points, normals, polygons, res=64, two_sided=False):
    """(N, M) hemicube factors from receivers to (M,K,3) patch polygons, the
    patches being the only geometry (:func:`.hemicube.receiver_rows`)."""
    from . import visibility
    from .hemicube import receiver_rows
    poly = np.asarray(polygons, np.float64)
    M, K = poly.shape[:2]
    tris = np.concatenate([np.stack([poly[:, 0], poly[:, k], poly[:, k + 1]], 1)
                           for k in range(1, K - 1)])              # fans, (M*(K-2),3,3)
    owner = np.tile(np.arange(M), K - 2)
    area2 = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    keep = area2 > 1e-12 * max(float(area2.max()), 1e-300)
    tris, owner = tris[keep], owner[keep]
    normal = np.cross(poly, np.roll(poly, -1, axis=1)).sum(axis=1)     # Newell
    tracer = visibility.build(tris)

    def items(origins, dirs, t, tri):
        m = owner[tri]
        if two_sided:
            return m
        return np.where(np.einsum("ij,ij->i", normal[m], dirs) < 0, m, -1)

    return receiver_rows(points, normals, tracer, items, M, res,
                         offset=1e-6 * tracer.scale)


def solve(receivers, tracer=None, threshold=0.01, max_shots=None, patch_texels=8,
          two_sided=False, hemicube=False, ambient=False, progress=None, **kw):
    """Run :class:`Solver` to the end; returns a :class:`Solution`.

    ``progress(shots, unshot_fraction)`` is called after each step.  Extra
    keywords (``batch``, ``max_patches``, ``min_samples``, ``max_samples``)
    go to :class:`Solver`.
    """
    return Solver(receivers, tracer, threshold=threshold, max_shots=max_shots,
                  patch_texels=patch_texels, two_sided=two_sided,
                  hemicube=hemicube, ambient=ambient, progress=progress,
                  **kw).run()
