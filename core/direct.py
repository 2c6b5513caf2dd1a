"""Direct irradiance at receiver points from every kind of emitter.

`direct_irradiance` sums, per emitter and per side of each receiver, the
exact unoccluded factor of the emitter (closed forms of `lights`, the
polygon kernel of `formfactor`) times a visible fraction from deterministic
adaptive shadow rays (`occlusion.adaptive_fraction`).  Units and Blender
semantics are in `emitters`.

Cost.  Shadow-ray samples are generated lazily, stage by stage: a receiver
whose first ``n0`` rays all agree never builds the rest of its ``nmax``
samples, so a fully lit or fully hidden receiver costs ``n0`` samples and
rays per emitter, wherever it is.  Quasi-Monte Carlo integrals that need all
samples at once (the part of a spot cone that masks a light, a soft-falloff
disk straddling the receiver's horizon) are computed eagerly for those
receivers only.

Noise.  Unoccluded factors are analytic (exact) except those two integrals
(`MASK_SAMPLES` points).  A receiver whose first rays all reach the light
gets the exact factor (noise-free); penumbra receivers take all ``nmax``
rays.  Receivers next to a penumbra are traced again with four times the
first-stage rays (``ring``), so the rim of a soft shadow, where a blocker
hides only a sliver of the emitter, is not missed.

A receiver's value depends only on itself (its samples are shifted by a hash
of its position and normal, `occlusion.receiver_shifts`) and, through
``ring``, on the first-stage verdict of its neighbours; never on the batch.
"""
import math

import numpy as np

from . import light_vectors as _light_vectors
from . import environment as _env
from . import light_irradiance as _li
from . import packed_keys
from .emitters import Emitter
from .mesh_irradiance import mesh_irradiance
from .occlusion import polygon_factors
from .shadow_fraction import MASK_SAMPLES
from .vectors import unit

__all__ = ["direct_irradiance", "ray_counts", "near_any", "HALO", "MASK_SAMPLES"]

PI = math.pi
#: Receivers closer than this many ``spacing`` to a penumbra receiver get more rays.
HALO = 2.0


def ray_counts(quality):
    """(first-stage rays, penumbra rays, doubling tolerance) for a quality.

    Tolerance 0: a penumbra receiver always gets all ``nmax`` rays (stopping
    when two successive estimates agree stopped too early and left noise of
    a few per cent in wide penumbrae).
    """
    q = max(float(quality), 1e-3)
    n0 = int(2 ** max(2, round(math.log2(16 * q))))
    nmax = int(2 ** max(round(math.log2(256 * q)), math.log2(n0)))
    return n0, nmax, 0.0


def _polygon(em, P, N, tracer, counts, salt):
    """Form factor F of a POLYGON emitter (E = pi L F), and its visible fraction."""
    surfaces = None if em.surface is None else [em.surface]
    F0 = polygon_factors(P, N, [em.polygon], None, surfaces)[:, 0]
    if tracer is None or not em.cast_shadow or not np.any(F0 > 0):
        return F0, np.ones(len(P))
    F = polygon_factors(P, N, [em.polygon], tracer, surfaces, counts, salt,
                        unoccluded=F0[:, None])[:, 0]
    vis = np.where(F0 > 0, F / np.where(F0 > 0, F0, 1.0), 1.0)
    return F, vis


def _one_side(em, P, N, tracer, counts, salt, part=None):
    """RGB irradiance (n, 3) and visible fraction (n,) (1: unshadowed); ``part``: the
    world's 'sky' or 'sun' alone (`environment.environment_irradiance`)."""
    if em.kind == _env.KIND:                 # the world, at infinity
        return _env.environment_irradiance(em, P, N, tracer, counts, salt, part=part)
    if em.kind == "MESH":
        return mesh_irradiance(em, P, N, tracer, counts, salt)
    if em.kind in ("POINT", "SPOT"):
        if em.radius <= 0:
            G, vis = _li.point_zero_radius(em, P, N, tracer)
        elif em.soft_falloff:
            G, vis = _li.soft_disk(em, P, N, tracer, counts, salt)
        else:
            G, vis = _li.sphere(em, P, N, tracer, counts, salt)
        return G[:, None] * em.color, vis
    if em.kind == "SUN":
        G, vis = _li.sun(em, P, N, tracer, counts, salt)
        return G[:, None] * em.color, vis
    if em.kind == "AREA" and em.shape in ("SQUARE", "RECTANGLE"):
        return _one_side(Emitter.from_polygon(em.area_polygon(), em.color,
                                              cast_shadow=em.cast_shadow),
                         P, N, tracer, counts, salt)
    if em.kind == "AREA":
        F, vis = _li.round_area(em, P, N, tracer, counts, salt)
        return (PI * F)[:, None] * em.color, vis
    if em.kind == "POLYGON":
        F, vis = _polygon(em, P, N, tracer, counts, salt)
        return (PI * F)[:, None] * em.color, vis
    raise ValueError(em.kind)


_STEPS = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                   for dz in (-1, 0, 1)], np.int64)
_AROUND = packed_keys.pack(*(_STEPS.T + 1)) - packed_keys.pack(1, 1, 1)   # key steps
_HALF = packed_keys.LIMIT // 2


def near_any(points, seeds, radius):
    """(n,) bool: points within ``radius`` of a seed point (seeds themselves too).

    Bucketed by cubes of side ``radius``: each seed's 27 neighbouring cubes,
    then the exact distance.
    """
    P = points
    out = seeds.copy()
    S = np.flatnonzero(seeds)
    if not S.size or radius <= 0:
        return out
    k = np.clip(np.floor(P / radius), -_HALF + 1, _HALF - 2).astype(np.int64) + _HALF
    code = packed_keys.pack(k[:, 0], k[:, 1], k[:, 2])
    order = np.argsort(code, kind="stable")
    sc = code[order]
    want = (code[S][:, None] + _AROUND[None]).ravel()             # (S*27,)
    lo = np.searchsorted(sc, want, side="left")
    hi = np.searchsorted(sc, want, side="right")
    cnt = hi - lo
    if not cnt.sum():
        return out
    seed = np.repeat(np.repeat(S, 27), cnt)
    start = np.repeat(lo - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt)
    cand = order[start + np.arange(cnt.sum())]
    d = P[cand] - P[seed]
    close = np.einsum("ij,ij->i", d, d) <= radius * radius
    out[cand[close]] = True
    return out


def direct_irradiance(points, normals, emitters, tracer=None, quality=1.0, spacing=None,
                      ring=None, first_stage=False, directions=False):
    """Direct RGB irradiance on both sides of receiver points.

    Parameters
    ----------
    points, normals : (N, 3) float
        Receivers (texel centres on surfaces) and unit normals.
    emitters : iterable of emitters.Emitter
    tracer : visibility.Tracer, optional
        Scene triangles for shadow rays (None: no occlusion).  Receivers
        are moved off their own surface along the side's normal
        (``visibility.shadow_segments``), so they are not shadowed by the
        triangle they lie on.
    quality : float
        Scales the shadow-ray counts (16 first-stage rays, 256 in penumbrae
        at 1.0).
    spacing : float, optional
        Distance between neighbouring receivers (the texel size, m): receivers
        within `HALO` x ``spacing`` of a penumbra receiver are traced again with
        four times the first-stage rays.
    ring : callable, optional
        ``ring(seeds (N,) bool) -> (N,) bool``: the receivers to trace again
        around the penumbra receivers ``seeds`` (overrides ``spacing``; the bake
        passes its texel grid).
    first_stage : bool
        Also return the irradiance before the ring's second look.
    directions : bool
        Also return each side's summed light vectors (`light_vectors.light_vector`
        of every emitter with a direction, its final irradiance).

    Returns
    -------
    E_front, E_back : (N, 3) float
        Irradiance [W/m^2] on the side the normal points to and on the
        opposite side.  Outgoing diffuse radiance of the side is
        ``albedo * E / pi``.
    E1_front, E1_back : (N, 3) float, only with ``first_stage``
    D_front, D_back : (N, 4) float, only with ``directions``, last
        ``V`` (3) and ``Y_d = V . n`` (1) of the side, W/m^2
        (`directional`).
    """
    P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    N = unit(np.ascontiguousarray(normals, dtype=np.float64).reshape(-1, 3))
    out = [np.zeros((len(P), 3)), np.zeros((len(P), 3))]
    first = [np.zeros((len(P), 3)), np.zeros((len(P), 3))]
    if ring is None and spacing is not None:
        def ring(seeds):
            return near_any(P, seeds, HALO * float(spacing)) & ~seeds
    counts = ray_counts(quality)
    n0, nmax, tol = counts
    dirs = [np.zeros((len(P), 4)), np.zeros((len(P), 4))] if directions else None
    if len(P):
        for i, em in enumerate(emitters):
            world = em.kind == _env.KIND
            # the world's sun keeps its direction (directional maps)
            sun_dir = _env.sun_direction(em) if dirs is not None and world else None
            # the world's sky and sun apart, each with its own penumbrae and second look:
            # one visible fraction for both made every receiver that saw the sky through
            # a window a penumbra seed, so the sun's rim beside it was never looked at again
            parts = ("sky", "sun") if world and _env.has_sun(em) else (None,)
            for side, sgn in enumerate((1.0, -1.0)):
                salt = 2 * i + side + 1
                Ns = sgn * N
                got, got_first = 0.0, 0.0     # the emitter's whole light, then added
                for part in parts:            # (lamps + world = the two apart, exactly)
                    E, vis = _one_side(em, P, Ns, tracer, counts, salt, part)
                    got_first = got_first + E
                    if ring is not None and tracer is not None:
                        seeds = (vis > 0.0) & (vis < 1.0)
                        again = np.flatnonzero(ring(seeds) & ~seeds) if seeds.any() else []
                        if len(again):
                            E = E.copy()
                            more = (min(4 * n0, nmax), nmax, tol)
                            E[again] = _one_side(em, P[again], Ns[again], tracer, more, salt,
                                                 part)[0]
                    got = got + E
                    if dirs is None:
                        continue
                    if world:
                        if part == "sun" and sun_dir is not None:
                            l = np.broadcast_to(sun_dir, P.shape)
                            dirs[side] += _light_vectors.light_vector(E, l, Ns)
                    else:
                        l = _light_vectors.emitter_directions(em, P)
                        if l is not None:
                            dirs[side] += _light_vectors.light_vector(E, l, Ns)
                first[side] += got_first
                out[side] += got
    extra = tuple(dirs) if dirs is not None else ()
    if first_stage:
        return (out[0], out[1], first[0], first[1]) + extra
    return (out[0], out[1]) + extra
