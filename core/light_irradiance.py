"""Shadowed factors of Blender's light objects at receivers, one side at a time.

Each function takes an `emitters.Emitter` ``em``, receivers ``P`` (n, 3) with
the unit normals ``N`` (n, 3) of the side being lit, a ``tracer``
(`visibility.Tracer`, None: no shadows), ``counts`` (`direct.ray_counts`) and
``salt`` (decorrelates emitters and sides), and returns ``(factor (n,),
visible fraction (n,))``: the factor times the visible fraction, in the units
of `emitters` (POINT / SPOT, SUN: ``G`` with ``E = color G``; AREA: ``F`` with
``E = pi color F``).  Unoccluded factors are the closed forms of `lights` and
`area_lights`; square and rectangular AREA lights are POLYGON emitters
(`direct`).

Nothing here imports Blender.
"""
import math

import numpy as np

from .area_lights import area_light_factor
from .emitters import spot_mask_dirs
from .lights import point_light_factor, sun_light_factor
from .emitter_samples import concentric_disk, cone_directions, receiver_shifts, sobol_2d
from .shadow_fraction import BLOCK, MASK_SAMPLES, visible_fraction
from .vectors import tangent_frames, unit
from .visibility import shadow_segments

__all__ = ["point_zero_radius", "sphere", "soft_disk", "sun", "round_area"]

PI = math.pi


def _spot_trivial(em, P, spread):
    """Receivers whose whole emitter is inside (1) / outside (0) the spot cone.

    ``spread`` (n,) is the half-angle the emitting surface subtends around
    the direction light centre -> receiver.  Returns ``(ones, zeros)`` bool
    masks; both empty (all False) under non-uniform object scale, where the
    cone is not circular.
    """
    R = em.matrix[:3, :3]
    s = np.linalg.svd(R, compute_uv=False)
    n = len(P)
    if s.min() <= 0 or (s.max() - s.min()) > 1e-9 * s.max():
        return np.zeros(n, bool), np.zeros(n, bool)
    ax = em.direction
    cth = unit(P - em.position) @ ax
    th = np.arccos(np.clip(cth, -1.0, 1.0))
    c0 = math.cos(0.5 * em.spot_size)
    inner = math.acos(min(1.0, c0 + (1.0 - c0) * max(em.spot_blend, 0.0)))
    outer = 0.5 * em.spot_size
    eps = 1e-9
    return th + spread <= inner - eps, th - spread >= outer + eps


def point_zero_radius(em, P, N, tracer):
    """POINT / SPOT of radius 0: G in 1/m^2 (E = I G), one shadow ray to the centre."""
    c = em.position
    d = c - P
    d2 = np.einsum("ij,ij->i", d, d)
    safe = np.where(d2 > 0, d2, 1.0)
    G = np.maximum(np.einsum("ij,ij->i", N, d), 0.0) / (safe * np.sqrt(safe))
    G[d2 == 0] = 0.0
    if em.kind == "SPOT":
        G *= spot_mask_dirs(em, -d)
    vis = np.ones(len(P))
    if tracer is not None and em.cast_shadow:
        on = np.flatnonzero(G > 0)
        if on.size:
            O, E, eps = shadow_segments(P[on], N[on], np.broadcast_to(c, (on.size, 3)),
                                        tracer.scale)
            hidden = tracer.occluded(O, E, eps)
            G[on[hidden]] = 0.0
            vis[on[hidden]] = 0.0
    return G, vis


def sphere(em, P, N, tracer, counts, salt):
    """Sphere model (soft falloff off): G in 1/m^2 (E = I G)."""
    c, r = em.position, em.radius
    G = point_light_factor(P, N, c, r)
    spot = em.kind == "SPOT"
    shadow = tracer is not None and em.cast_shadow
    partial = np.zeros(len(P), bool)
    d = c - P
    dist = np.linalg.norm(d, axis=1)
    inside = dist <= r
    if spot:
        ones, zeros = _spot_trivial(em, P, np.arcsin(np.minimum(r / np.maximum(dist, 1e-300), 1.0)))
        G[zeros & ~inside] = 0.0
        partial = ~(ones | zeros | inside)
    vis = np.ones(len(P))
    axis = np.where(inside[:, None], N, d / np.where(inside, 1.0, dist)[:, None])
    sa = np.minimum(r / np.where(inside, 1.0, dist), 1.0)
    cmax = np.where(inside, 0.0, np.sqrt(1 - sa * sa))       # inside: hemisphere
    shifts = receiver_shifts(P, N, salt)

    def samples(k, lo, hi):
        w = cone_directions(axis[k], cmax[k], sobol_2d(lo, hi, shifts[k]))     # (n, S, 3)
        bb = np.einsum("nkj,nj->nk", w, d[k])
        disc = np.maximum(bb * bb - (dist[k] * dist[k] - r * r)[:, None], 0.0)
        s = np.where(inside[k, None], bb + np.sqrt(disc), bb - np.sqrt(disc))
        Y = P[k, None] + s[..., None] * w
        wt = np.maximum(np.einsum("nj,nkj->nk", N[k], w), 0.0)
        return Y, w, wt

    mask_at = np.flatnonzero(partial & (G > 0))
    for a in range(0, mask_at.size, BLOCK):          # the cone's share of the sphere
        k = mask_at[a:a + BLOCK]
        _, w, cos = samples(k, 0, MASK_SAMPLES)
        m = spot_mask_dirs(em, -w)
        sw = cos.sum(axis=1)
        G[k] *= np.divide((m * cos).sum(axis=1), sw, out=np.zeros_like(sw), where=sw > 0)
    if not shadow:
        return G, vis
    todo = np.flatnonzero(G > 0)
    if not todo.size:
        return G, vis

    def gen(idx, lo, hi):
        k = todo[idx]
        Y, w, wt = samples(k, lo, hi)
        if spot:
            m = spot_mask_dirs(em, -w)
            wt = np.where(partial[k, None], m * wt, wt)
        return Y, None, wt, False

    straddle = inside[todo] | partial[todo] | (np.einsum("ij,ij->i", N[todo], axis[todo])
                                               < sa[todo] + 1e-12)
    f = visible_fraction(P[todo], N[todo], tracer, gen, counts, straddle, masked=partial[todo])
    G[todo] *= f
    vis[todo] = f
    return G, vis


def soft_disk(em, P, N, tracer, counts, salt):
    """Soft-falloff model: a disk of radius r at the light, facing each receiver."""
    c, r = em.position, em.radius
    v = P - c
    d2 = np.einsum("ij,ij->i", v, v)
    d = np.sqrt(d2)
    u = np.divide(v, d[:, None], out=np.zeros_like(v), where=d[:, None] > 0)
    cos = -np.einsum("ij,ij->i", N, u)                 # receiver cosine to the centre
    sin = np.sqrt(np.maximum(1 - cos * cos, 0.0))
    low = d * cos - r * sin                            # lowest disk point above the plane
    high = d * cos + r * sin
    G = np.where(low >= 0, np.maximum(cos, 0.0) / np.where(d2 > 0, d2 + r * r, 1.0), 0.0)
    G[d2 == 0] = 0.0
    part = (high > 0) & (low < 0) & (d2 > 0)
    spot = em.kind == "SPOT"
    shadow = tracer is not None and em.cast_shadow
    partial = np.zeros(len(P), bool)
    if spot:
        ones, zeros = _spot_trivial(em, P, np.arctan2(r, d))
        G[zeros] = 0.0
        part &= ~zeros
        partial = ~(ones | zeros)
    vis = np.ones(len(P))
    shifts = receiver_shifts(P, N, salt)
    need = np.flatnonzero(part | ((G > 0) & (partial | shadow)))
    if not need.size:
        return G, vis
    t_all = np.zeros_like(P)
    b_all = np.zeros_like(P)
    t_all[need], b_all[need] = tangent_frames(u[need])

    def samples(k, lo, hi):
        xy = concentric_disk(sobol_2d(lo, hi, shifts[k]))           # (n, S, 2)
        Y = c + r * (xy[..., :1] * t_all[k, None] + xy[..., 1:] * b_all[k, None])
        D = Y - P[k, None]
        t2 = np.einsum("nkj,nkj->nk", D, D)
        t2s = np.where(t2 > 0, t2, 1.0)
        cr = np.maximum(np.einsum("nj,nkj->nk", N[k], D), 0.0)
        ce = np.maximum(-np.einsum("nj,nkj->nk", u[k], D), 0.0)
        return Y, D, cr * ce / (t2s * t2s)                             # cos cos' / t^2

    eager = np.flatnonzero(part | (partial & (G > 0)))
    for a in range(0, eager.size, BLOCK):         # straddling or spot-masked: QMC means
        k = eager[a:a + BLOCK]
        _, D, kern = samples(k, 0, MASK_SAMPLES)
        pk = part[k]
        G[k[pk]] = kern[pk].mean(axis=1)
        if spot:
            pm = partial[k]
            m = spot_mask_dirs(em, -D[pm])
            sk = kern[pm].sum(axis=1)
            G[k[pm]] *= np.divide((m * kern[pm]).sum(axis=1), sk, out=np.zeros_like(sk),
                                  where=sk > 0)
    if not shadow:
        return G, vis
    todo = np.flatnonzero(G > 0)
    if not todo.size:
        return G, vis

    def gen(idx, lo, hi):
        k = todo[idx]
        Y, D, kern = samples(k, lo, hi)
        if spot:
            m = spot_mask_dirs(em, -D)
            kern = np.where(partial[k, None], m * kern, kern)
        return Y, np.broadcast_to(u[k, None], Y.shape), kern, False

    f = visible_fraction(P[todo], N[todo], tracer, gen, counts, part[todo] | partial[todo],
                         masked=part[todo] | partial[todo])
    G[todo] *= f
    vis[todo] = f
    return G, vis


def sun(em, P, N, tracer, counts, salt):
    """SUN: G (dimensionless, E = E_sun G); shadow rays are directions into its disk."""
    to_sun = -em.direction
    G = sun_light_factor(N, to_sun, em.angle)
    vis = np.ones(len(P))
    if tracer is None or not em.cast_shadow:
        return G, vis
    on = np.flatnonzero(G > 0)
    if not on.size:
        return G, vis
    if em.angle <= 0:
        far = 2.0 * tracer.scale + np.linalg.norm(P[on] - tracer.center, axis=1)
        O, E, eps = shadow_segments(P[on], N[on], P[on] + far[:, None] * to_sun,
                                    tracer.scale)
        hidden = tracer.occluded(O, E, eps)
        G[on[hidden]] = 0.0
        vis[on[hidden]] = 0.0
        return G, vis
    half = 0.5 * min(em.angle, PI)
    cmax = math.cos(half)
    shifts = receiver_shifts(P[on], N[on], salt)
    axis = np.broadcast_to(to_sun, (1, 3))
    frames = tangent_frames(axis)

    def gen(idx, lo, hi):
        n = len(idx)
        w = cone_directions(np.broadcast_to(to_sun, (n, 3)), np.full(n, cmax),
                            sobol_2d(lo, hi, shifts[idx]),
                            (np.broadcast_to(frames[0], (n, 3)),
                             np.broadcast_to(frames[1], (n, 3))))
        cos = np.maximum(np.einsum("nj,nkj->nk", N[on[idx]], w), 0.0)
        return w, None, cos, True

    straddle = (N[on] @ to_sun) < math.sin(half) + 1e-12
    f = visible_fraction(P[on], N[on], tracer, gen, counts, straddle)
    G[on] *= f
    vis[on] = f
    return G, vis


def round_area(em, P, N, tracer, counts, salt):
    """Form factor F of a DISK or ELLIPSE AREA light (E = pi L F); square and
    rectangular ones are POLYGON emitters (`occlusion.polygon_factors`)."""
    F = area_light_factor(P, N, em.matrix, em.shape, em.size, em.size_y)
    vis = np.ones(len(P))
    if tracer is None or not em.cast_shadow or not np.any(F > 0):
        return F, vis
    R, c = em.matrix[:3, :3], em.matrix[:3, 3]
    sx = float(em.size)
    sy = float(em.size_y if em.shape in ("RECTANGLE", "ELLIPSE") else em.size)
    ex, ey = R[:, 0] * sx, R[:, 1] * sy
    ne = -unit(R[:, 2])                               # front: local -Z
    on = np.flatnonzero(F > 0)
    shifts = receiver_shifts(P[on], N[on], salt)

    def gen(idx, lo, hi):
        uv = sobol_2d(lo, hi, shifts[idx])
        xy = 0.5 * concentric_disk(uv) if em.shape in ("DISK", "ELLIPSE") else uv - 0.5
        Y = c + xy[..., :1] * ex + xy[..., 1:] * ey
        p, n = P[on[idx]], N[on[idx]]
        D = Y - p[:, None]
        r2 = np.einsum("nkj,nkj->nk", D, D)
        r2s = np.where(r2 > 0, r2, 1.0)
        w = (np.maximum(np.einsum("nj,nkj->nk", n, D), 0.0)
             * np.maximum(-(D @ ne), 0.0) / (r2s * r2s))
        return Y, np.broadcast_to(ne, Y.shape), w, False

    corners = c + np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]) @ np.stack([ex, ey])
    h = np.einsum("knj,nj->nk", corners[:, None, :] - P[on][None], N[on])
    f = visible_fraction(P[on], N[on], tracer, gen, counts, (h <= 0).any(axis=1))
    F[on] *= f
    vis[on] = f
    return F, vis
