"""Progressive-refinement radiosity (Cohen et al. 1988) on map vertices.

Receivers (:class:`Receivers`, N rows) are map vertices; shooters are patches given by
the caller, ``(patch_of (N,), polygons (M,4,3), area (M,))`` in scene units, each
shooting its unshot power ``Phi = pi * sum(unshot_radiance * area)`` (W, per RGB
channel) as uniform radiance ``Phi / (pi * area)``; the factor columns (N,) per patch
come from the caller's ``columns`` hook.  A shot adds
``E = pi L F`` at each receiver and ``albedo E / pi`` to its radiance and unshot
radiance.  ``radiance0`` (the direct bake's reflected radiance) is the initial unshot;
``Solution.radiance`` is the indirect radiance to add to it.  Choices (batches, sweeps,
stop test, bounce cap, energy bookkeeping): ``docs/bake.md``, "The solver".
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .packed_keys import LIMIT

#: A generation holding less than this fraction of the initial power (in
#: every channel) is not opened; its light joins the generation before.
NEGLIGIBLE = 1e-7

__all__ = ["Receivers", "Step", "Solution", "Solver", "LUMA", "face_frames",
           "patch_rectangles", "weighted_columns", "NEGLIGIBLE"]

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
        if n and (self.ij.min() < 0 or self.ij.max() >= LIMIT):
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
    world: np.ndarray = None     # (2, 3) shot power into the world, onto other surfaces


@dataclass
class Solution:
    radiance: np.ndarray         # (N,3) indirect radiance to add to the direct
    unshot_fraction: float       # unshot luminance power / initial
    shots: int
    history: list = field(default_factory=list)   # list of Step
    converged: bool = False
    n_patches: int = 0


def weighted_columns(weights, matrix, block=1 << 21):
    """(M,) float64 ``weights @ matrix`` for weights (N,) and a float32 ``matrix``
    (N, M), a block of about ``block`` entries of columns at a time: numpy's
    product of mixed precisions first copies the whole matrix to float64 (twice the
    matrix's size, 1.1 GB at 11,665 elements; the largest bake's peak)."""
    weights = np.asarray(weights, np.float64)
    n, m = matrix.shape
    out = np.empty(m)
    step = max(1, block // max(n, 1))
    for a in range(0, m, step):
        out[a:a + step] = weights @ matrix[:, a:a + step]
    return out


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
    ``solution()``) are valid between steps; ``run()`` goes to the end.

    Parameters
    ----------
    receivers : Receivers (or its fields as a dict)
    patches : (patch_of (N,), polygons (M,4,3), area (M,))
        The shooters: patch of each receiver, its polygon (front towards the
        baked side) and area (m^2).
    threshold : float
        Stop when the unshot power that will land on a receiver (each patch's
        weighted by its ``landing`` share) is below this fraction of the initial
        power's, in every RGB channel.
    max_shots : int, optional
        Stop after this many patch shots.
    ambient : bool
        Add the ambient term for the light not yet shot to ``radiance``
        (:meth:`ambient_irradiance`).
    progress : callable, optional
        ``progress(shots, unshot_fraction)`` after each step.
    batch : int
        Patches shot together in one step (the brightest, ties: lower index).
    bounces : int, optional
        Bounce cap: unshot light is kept per generation (``radiance0`` is
        generation 0) and generation ``bounces - 1`` is the last one shot;
        what it reflects is added to the radiance but never shot
        (``Step.dropped``).  None: unlimited.
    cache_bytes : int
        Factor columns (receivers x patch, with visibility) are kept and
        reused when a patch shoots again, up to this many bytes.
    columns : callable
        ``columns(patch_ids) -> list of (N,) factors`` from every receiver to
        each patch (with occlusion); it may instead hand the whole (N, M)
        matrix over by :meth:`set_matrix` (the hemicube).
    free_factor : float
        Below ``threshold`` the solver goes on shooting while every shot
        reuses cached factor columns (matrix-vector work only), down to
        ``threshold * free_factor``; 1 stops at the threshold.
    """

    def __init__(self, receivers, *, patches, columns, threshold=0.01, max_shots=None,
                 ambient=False, progress=None, batch=16, bounces=None,
                 cache_bytes=768 << 20, free_factor=0.1):
        rc = receivers if isinstance(receivers, Receivers) else Receivers(**receivers)
        self.rc = rc
        self.columns = columns
        self.free_factor = float(free_factor)
        self.threshold = float(threshold)
        self.max_shots = None if max_shots is None else int(max_shots)
        self.ambient = bool(ambient)
        self.progress = progress
        self.batch = max(1, int(batch))
        patch_of, poly, area = patches
        self.patch_of = np.asarray(patch_of, np.int64).reshape(len(rc))
        self.polygons = np.asarray(poly, np.float64)
        self.patch_area = np.asarray(area, np.float64)
        self.n_patches = len(self.polygons)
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
        #: (M,) share of each patch's shot that lands on a receiver (1 until
        #: :meth:`set_landing`): the stop test and the ambient term count unshot light
        #: where it will land, so a scene's outer faces, whose light mostly leaves into
        #: the sky, do not end the solve while the light inside a room is unshot
        self.landing = np.ones(self.n_patches)
        #: (M,) share of each patch's light that leaves into the world (rays that
        #: meet nothing; 0 until the caller measures it): the ledger's ``world``
        self.escape = np.zeros(self.n_patches)
        #: (M,) share that meets surfaces that are not baked (a black occluder)
        self.absorb = np.zeros(self.n_patches)
        self._initial_landing = self.initial.copy()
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

    def unshot_power(self):
        """(3,) power not shot yet [W]: pi x unshot radiance x area, summed over the
        receivers (what is absorbed, escaped and unshot adds up to ``initial``)."""
        return np.pi * np.einsum("gnc,n->c", self.unshot[:self._top], self.rc.area)

    def set_landing(self, share):
        """Set :attr:`landing` ((M,) share of each patch's shot that lands on a
        receiver, clipped to [0, 1]: from the factor matrix's columns, or rays)."""
        share = np.clip(np.nan_to_num(np.asarray(share, np.float64).reshape(self.n_patches)),
                        0.0, 1.0)
        self.landing = share
        rc = self.rc
        P0 = np.stack([np.bincount(self.patch_of, rc.radiance0[:, c] * rc.area,
                                   minlength=self.n_patches) for c in range(3)], 1)
        self._initial_landing = np.pi * (P0 * share[:, None]).sum(axis=0)

    def _unshot_landing(self, power=None):
        """(3,) unshot power that will land (each patch's times its landing share;
        ``power``: :meth:`_patch_power` when the caller has it)."""
        power = self._patch_power() if power is None else power
        return np.einsum("tmc,m->c", power, self.landing)

    def _unshot_ratio(self, power=None):
        if self.initial_luma <= 0:
            return 0.0
        init = self._initial_landing
        ratio = np.where(init > 0, self._unshot_landing(power) / np.where(init > 0, init, 1.0),
                         0.0)
        return float(ratio.max())

    @property
    def unshot_fraction(self):
        """Unshot power that will land / the initial power's, the largest over the
        RGB channels (a luminance ratio would let a strongly coloured bounce lag)."""
        return self._unshot_ratio()

    def _landing(self):
        """(r (3,), rho (3,)): the share of the shots so far that landed on a receiver
        (received / shot) and the share of that reflected (reflected / received);
        before any shot 1 and the area-weighted mean albedo (a closed room)."""
        shot = sum((st.shot for st in self.history), np.zeros(3))
        received = sum((st.received for st in self.history), np.zeros(3))
        reflected = sum((st.reflected for st in self.history), np.zeros(3))
        r = np.where(shot > 0, np.clip(received / np.where(shot > 0, shot, 1.0), 0.0, 1.0), 1.0)
        rho = np.where(received > 0, reflected / np.where(received > 0, received, 1.0),
                       self._rho_mean)
        return r, np.clip(rho, 0.0, 1.0)

    def ledger(self):
        """Where the power shot so far went, luminance shares of it (dict of float).

        ``received``: landed on elements (what they show); ``world``: left into the
        world (each shot's power times its patch's :attr:`escape` share); ``other``:
        met surfaces that are not baked (:attr:`absorb`); ``lost``: the rest, light
        the transport dropped (the figure to drive down; negative where the
        elements received more than was shot); ``shot`` (W, luminance) the power.
        """
        shot = received = world = other = 0.0
        for st in self.history:
            shot += float(st.shot @ LUMA)
            received += float(st.received @ LUMA)
            if st.world is not None:
                world += float(st.world[0] @ LUMA)
                other += float(st.world[1] @ LUMA)
        if shot <= 0:
            return dict(shot=0.0, received=0.0, world=0.0, other=0.0, lost=0.0)
        return dict(shot=shot, received=received / shot, world=world / shot,
                    other=other / shot, lost=1.0 - (received + world + other) / shot)

    def ambient_irradiance(self):
        """(3,) irradiance [W/m^2] standing for the light not yet shot, spread evenly
        over the receivers' area (Cohen's ambient term, with the scene's openness).

        Unshot power ``U`` lands in the share ``r`` given by its patches' landing
        shares (:attr:`landing`; before :meth:`set_landing`, the share the shots so
        far saw land), is reflected in the share ``rho`` they saw reflected, lands
        again, ...: ``U r (1 + q + q^2 + ...)``, ``q = rho r``, summed over the
        bounces each generation has left under the bounce cap.  A closed room
        (``r`` = 1) gives Cohen's ``U / (A (1 - rho))``.  The light left inside a
        room lit through a window lands again there, that of its sunlit outer walls
        goes into the sky: one share from all shots understated the first.
        """
        A = self.rc.area.sum()
        if A <= 0:
            return np.zeros(3)
        r, rho = self._landing()
        if not np.all(self.landing == 1.0):
            U = np.einsum("tmc->c", self._patch_power())
            r = np.where(U > 0, self._unshot_landing() / np.where(U > 0, U, 1.0), r)
        q = np.minimum(rho * r, 1.0 - 1e-6)
        t = self._top
        w = self.unshot[:t] * self.rc.area[None, :, None]
        U = np.pi * w.sum(axis=1)                          # (t, 3) per generation
        if self.bounces is None:
            series = np.ones((t, 1)) / (1.0 - q)[None]
        else:
            left = np.maximum(self.bounces - np.arange(t), 0)[:, None]   # landings left
            series = (1.0 - q[None] ** left) / (1.0 - q)[None]
        return (U * r[None] * series).sum(axis=0) / A

    @property
    def radiance(self):
        """Indirect outgoing radiance so far (N,3), with the ambient term if on."""
        if not self.ambient:
            return self.B.copy()
        return self.B + self.rc.albedo * self.ambient_irradiance() / np.pi

    def solution(self):
        return Solution(radiance=self.radiance, unshot_fraction=self.unshot_fraction,
                        shots=self.shots, history=list(self.history),
                        converged=self.converged, n_patches=self.n_patches)

    # -- shooting -------------------------------------------------------------
    def set_matrix(self, matrix):
        """Give every patch's factor column at once ((N, M), e.g. the hemicube's):
        no column is computed or copied again."""
        self.matrix = np.asarray(matrix)
        self.have[:] = True
        self._columns = {}

    def factor_share(self):
        """What another solver on the same receivers and patches can reuse of this
        one's factors, for its :meth:`take_factors`: a dict of the matrix (or the
        cached columns and the cache left), which columns are known, the transfer,
        escape and absorb shares and the landing (arrays not copied)."""
        return dict(matrix=self.matrix, columns=self._columns, cache_left=self._cache_left,
                    have=self.have, transfer=self.transfer, escape=self.escape,
                    absorb=self.absorb, landing=self.landing)

    def take_factors(self, share):
        """Use another solver's factors (its :meth:`factor_share`; same receivers and
        patches): its matrix shared (only read: every column is known), else a copy
        of its cached columns; copies of the rest."""
        if share["matrix"] is not None:
            self.matrix, self._columns = share["matrix"], {}
        else:
            self.matrix, self._columns = None, dict(share["columns"])
            self._cache_left = share["cache_left"]
        self.have = share["have"].copy()
        self.transfer = share["transfer"].copy()
        self.escape, self.absorb = share["escape"].copy(), share["absorb"].copy()
        self.set_landing(share["landing"])

    def column(self, m):
        """(N,) factor column of patch ``m`` (None if not known yet)."""
        if self.have[m]:
            return self.matrix[:, m] if self.matrix is not None else self._columns[m]
        return None

    def factors_to(self, sel):
        """(N, k) factors from every receiver to patches ``sel`` (cached)."""
        need = [m for m in sel.tolist() if not self.have[m]]
        fresh = {}
        if need:
            cols = self.columns(need)
            if self.have[need].all():            # the hook gave the whole matrix
                cols = None
            else:
                cols = np.stack(cols, axis=1)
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
            full = np.zeros((L.shape[0], self.n_patches, 3), self.matrix.dtype)
            full[:, sel] = L                  # in the matrix's precision: no copy of it
            return np.pi * np.matmul(self.matrix[None], full).astype(np.float64)
        return np.pi * np.matmul(self.factors_to(sel)[None], L)

    def steps(self):
        rc = self.rc
        capped = self.bounces is not None
        while not self.converged:
            if self.max_shots is not None and self.shots >= self.max_shots:
                break
            power = self._patch_power()                         # (G,M,3)
            raw = power.sum(axis=0) @ LUMA
            luma = raw * self.landing                           # what will land
            unshot = self._unshot_ratio(power)
            free = unshot < self.threshold       # done; go on only while it costs nothing
            if free and unshot < self.threshold * self.free_factor:
                self.converged = True
                break
            cached = self.have
            if free:                              # only patches whose factors are cached
                luma = np.where(cached, luma, 0.0)
                if luma.sum() <= (self.threshold * self.free_factor
                                  * float(self._initial_landing @ LUMA)):
                    self.converged = True         # the rest lies with never-shot patches
                    break
            order = np.lexsort((np.arange(self.n_patches), -luma))
            order = order[raw[order] > 0]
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
            out = shot.sum(axis=0)
            world = np.stack([(out * self.escape[sel][:, None]).sum(axis=0),
                              (out * self.absorb[sel][:, None]).sum(axis=0)])
            self.shots += int(sel.size)
            st = Step(patches=sel, shot=shot_t, received=received,
                      absorbed=received - reflected, reflected=reflected,
                      escaped=shot_t - received, unshot=self.unshot_power(),
                      shots=self.shots, dropped=dropped, world=world)
            self.history.append(st)
            if self.progress is not None:
                self.progress(self.shots, self.unshot_fraction)
            yield st

    def run(self):
        for _ in self.steps():
            pass
        return self.solution()
