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

from . import emitters as _em
from . import environment as _env
from . import formfactor as _ff
from . import lights as _li
from . import occlusion as _oc
from . import visibility as _vis

__all__ = ["direct_irradiance", "ray_counts", "near_any", "HALO", "MASK_SAMPLES"]

PI = math.pi
#: Quasi-Monte Carlo points for partial spot masks and straddling soft disks.
MASK_SAMPLES = 1024
#: Receivers per block of the eager integrals (bounds the (n, samples, 3) arrays).
_BLOCK = 512
#: Receiver x triangle pairs per form-factor block for mesh emitters.
_PAIRS = 1 << 21
_LUMA = np.array([0.2126, 0.7152, 0.0722])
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


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _cone_dirs(axis, cos_max, uv, frames=None):
    """Directions uniform in solid angle in cones: axis (n,3), cos_max (n,), uv (n,S,2)."""
    t, b = frames if frames is not None else _ff.tangent_frames(axis)
    ct = 1.0 - uv[..., 0] * (1.0 - cos_max[:, None])
    st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
    ph = 2 * PI * uv[..., 1]
    return ((st * np.cos(ph))[..., None] * t[:, None] + (st * np.sin(ph))[..., None] * b[:, None]
            + ct[..., None] * axis[:, None])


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
    cth = _unit(P - em.position) @ ax
    th = np.arccos(np.clip(cth, -1.0, 1.0))
    c0 = math.cos(0.5 * em.spot_size)
    inner = math.acos(min(1.0, c0 + (1.0 - c0) * max(em.spot_blend, 0.0)))
    outer = 0.5 * em.spot_size
    eps = 1e-9
    return th + spread <= inner - eps, th - spread >= outer + eps


def _shadow(P, N, tracer, gen, counts, straddle, masked=None):
    """Visible fraction (n,) of receivers from a lazy sample generator ``gen(idx,
    lo, hi)`` (see `occlusion.adaptive_fraction`); receivers flagged in
    ``straddle`` may have samples of zero weight and see their positive ones
    first, found among the first ``nmax`` samples -- among the first
    `MASK_SAMPLES` for those flagged ``masked`` (a spot cone or the horizon cuts
    their emitter; their factor is a mean over that many)."""
    n0, nmax, tol = counts
    if masked is None or not np.any(masked):
        return _oc.adaptive_fraction(P, N, tracer, gen, nmax, n0, tol, straddle=straddle)
    out = np.zeros(len(P))
    for group, window in ((~masked, nmax), (masked, MASK_SAMPLES)):
        g = np.flatnonzero(group)
        if g.size:
            out[g] = _oc.adaptive_fraction(
                P[g], N[g], tracer, lambda idx, lo, hi, g=g: gen(g[idx], lo, hi), nmax, n0,
                tol, straddle=straddle[g], window=window)
    return out


def _fraction(p, n, Y, w, tracer, counts, en=None, two_sided=False):
    """Visible fraction from precomputed samples ``Y`` (n,S,3), weights ``w``
    (n,S): samples with positive weight traced first."""
    en = None if en is None else np.broadcast_to(en, Y.shape)

    def gen(idx, lo, hi):
        return (Y[idx, lo:hi], None if en is None else en[idx, lo:hi], w[idx, lo:hi], False)
    return _shadow(p, n, tracer, gen, (counts[0], min(counts[1], Y.shape[1]), counts[2]),
                   (w <= 0).any(axis=1))


# --------------------------------------------------------------------------
# per-kind irradiance (one side: normals N are the side's normals)
# --------------------------------------------------------------------------

def _point_zero_radius(em, P, N, tracer):
    c = em.position
    d = c - P
    d2 = np.einsum("ij,ij->i", d, d)
    safe = np.where(d2 > 0, d2, 1.0)
    G = np.maximum(np.einsum("ij,ij->i", N, d), 0.0) / (safe * np.sqrt(safe))
    G[d2 == 0] = 0.0
    if em.kind == "SPOT":
        G *= _em.spot_mask_dirs(em, -d)
    vis = np.ones(len(P))
    if tracer is not None and em.cast_shadow:
        on = np.flatnonzero(G > 0)
        if on.size:
            O, E, eps = _vis.shadow_segments(P[on], N[on], np.broadcast_to(c, (on.size, 3)),
                                             tracer.scale)
            hidden = tracer.occluded(O, E, eps)
            G[on[hidden]] = 0.0
            vis[on[hidden]] = 0.0
    return G, vis


def _sphere(em, P, N, tracer, counts, salt):
    """Sphere model (soft falloff off): G in 1/m^2 (E = I G)."""
    c, r = em.position, em.radius
    G = _li.point_light_factor(P, N, c, r)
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
    shifts = _oc.receiver_shifts(P, N, salt)

    def samples(k, lo, hi):
        w = _cone_dirs(axis[k], cmax[k], _oc.sobol_2d(lo, hi, shifts[k]))     # (n, S, 3)
        bb = np.einsum("nkj,nj->nk", w, d[k])
        disc = np.maximum(bb * bb - (dist[k] * dist[k] - r * r)[:, None], 0.0)
        s = np.where(inside[k, None], bb + np.sqrt(disc), bb - np.sqrt(disc))
        Y = P[k, None] + s[..., None] * w
        wt = np.maximum(np.einsum("nj,nkj->nk", N[k], w), 0.0)
        return Y, w, wt

    mask_at = np.flatnonzero(partial & (G > 0))
    for a in range(0, mask_at.size, _BLOCK):          # the cone's share of the sphere
        k = mask_at[a:a + _BLOCK]
        _, w, cos = samples(k, 0, MASK_SAMPLES)
        m = _em.spot_mask_dirs(em, -w)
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
            m = _em.spot_mask_dirs(em, -w)
            wt = np.where(partial[k, None], m * wt, wt)
        return Y, None, wt, False

    straddle = inside[todo] | partial[todo] | (np.einsum("ij,ij->i", N[todo], axis[todo])
                                               < sa[todo] + 1e-12)
    f = _shadow(P[todo], N[todo], tracer, gen, counts, straddle, masked=partial[todo])
    G[todo] *= f
    vis[todo] = f
    return G, vis


def _soft_disk(em, P, N, tracer, counts, salt):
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
    shifts = _oc.receiver_shifts(P, N, salt)
    need = np.flatnonzero(part | ((G > 0) & (partial | shadow)))
    if not need.size:
        return G, vis
    t_all = np.zeros_like(P)
    b_all = np.zeros_like(P)
    t_all[need], b_all[need] = _ff.tangent_frames(u[need])

    def samples(k, lo, hi):
        xy = _oc.concentric_disk(_oc.sobol_2d(lo, hi, shifts[k]))           # (n, S, 2)
        Y = c + r * (xy[..., :1] * t_all[k, None] + xy[..., 1:] * b_all[k, None])
        D = Y - P[k, None]
        t2 = np.einsum("nkj,nkj->nk", D, D)
        t2s = np.where(t2 > 0, t2, 1.0)
        cr = np.maximum(np.einsum("nj,nkj->nk", N[k], D), 0.0)
        ce = np.maximum(-np.einsum("nj,nkj->nk", u[k], D), 0.0)
        return Y, D, cr * ce / (t2s * t2s)                             # cos cos' / t^2

    eager = np.flatnonzero(part | (partial & (G > 0)))
    for a in range(0, eager.size, _BLOCK):         # straddling or spot-masked: QMC means
        k = eager[a:a + _BLOCK]
        _, D, kern = samples(k, 0, MASK_SAMPLES)
        pk = part[k]
        G[k[pk]] = kern[pk].mean(axis=1)
        if spot:
            pm = partial[k]
            m = _em.spot_mask_dirs(em, -D[pm])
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
            m = _em.spot_mask_dirs(em, -D)
            kern = np.where(partial[k, None], m * kern, kern)
        return Y, np.broadcast_to(u[k, None], Y.shape), kern, False

    f = _shadow(P[todo], N[todo], tracer, gen, counts, part[todo] | partial[todo],
                masked=part[todo] | partial[todo])
    G[todo] *= f
    vis[todo] = f
    return G, vis


def _sun(em, P, N, tracer, counts, salt):
    to_sun = -em.direction
    G = _li.sun_light_factor(N, to_sun, em.angle)
    vis = np.ones(len(P))
    if tracer is None or not em.cast_shadow:
        return G, vis
    on = np.flatnonzero(G > 0)
    if not on.size:
        return G, vis
    if em.angle <= 0:
        far = 2.0 * tracer.scale + np.linalg.norm(P[on] - tracer.center, axis=1)
        O, E, eps = _vis.shadow_segments(P[on], N[on], P[on] + far[:, None] * to_sun,
                                         tracer.scale)
        hidden = tracer.occluded(O, E, eps)
        G[on[hidden]] = 0.0
        vis[on[hidden]] = 0.0
        return G, vis
    half = 0.5 * min(em.angle, PI)
    cmax = math.cos(half)
    shifts = _oc.receiver_shifts(P[on], N[on], salt)
    axis = np.broadcast_to(to_sun, (1, 3))
    frames = _ff.tangent_frames(axis)

    def gen(idx, lo, hi):
        n = len(idx)
        w = _cone_dirs(np.broadcast_to(to_sun, (n, 3)), np.full(n, cmax),
                       _oc.sobol_2d(lo, hi, shifts[idx]),
                       (np.broadcast_to(frames[0], (n, 3)), np.broadcast_to(frames[1], (n, 3))))
        cos = np.maximum(np.einsum("nj,nkj->nk", N[on[idx]], w), 0.0)
        return w, None, cos, True

    straddle = (N[on] @ to_sun) < math.sin(half) + 1e-12
    f = _shadow(P[on], N[on], tracer, gen, counts, straddle)
    G[on] *= f
    vis[on] = f
    return G, vis


def _area(em, P, N, tracer, counts, salt):
    """Form factor F of a DISK or ELLIPSE AREA light (E = pi L F); square and
    rectangular ones are POLYGON emitters (`occlusion.polygon_factors`)."""
    F = _li.area_light_factor(P, N, em.matrix, em.shape, em.size, em.size_y)
    vis = np.ones(len(P))
    if tracer is None or not em.cast_shadow or not np.any(F > 0):
        return F, vis
    R, c = em.matrix[:3, :3], em.matrix[:3, 3]
    sx = float(em.size)
    sy = float(em.size_y if em.shape in ("RECTANGLE", "ELLIPSE") else em.size)
    ex, ey = R[:, 0] * sx, R[:, 1] * sy
    ne = -_unit(R[:, 2])                               # front: local -Z
    on = np.flatnonzero(F > 0)
    shifts = _oc.receiver_shifts(P[on], N[on], salt)

    def gen(idx, lo, hi):
        uv = _oc.sobol_2d(lo, hi, shifts[idx])
        xy = 0.5 * _oc.concentric_disk(uv) if em.shape in ("DISK", "ELLIPSE") else uv - 0.5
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
    f = _shadow(P[on], N[on], tracer, gen, counts, (h <= 0).any(axis=1))
    F[on] *= f
    vis[on] = f
    return F, vis


def _mesh(em, P, N, tracer, counts, salt):
    """RGB irradiance (n, 3) from a MESH emitter (two-sided triangles)."""
    T, L = em.triangles, em.radiance
    K = len(T)
    out = np.zeros((len(P), 3))
    vis = np.ones(len(P))
    lum = np.maximum(L @ _LUMA, 0.0)
    lum = np.where(lum > 0, lum, np.abs(L).sum(axis=1) / 3)
    shadow = tracer is not None and em.cast_shadow
    n0, nmax, tol = counts
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    cr = np.cross(e1, e2)
    area = 0.5 * np.linalg.norm(cr, axis=1)
    tn = cr / (2 * area)[:, None]
    block = max(1, min(len(P), _PAIRS // max(K, 1)))
    for a in range(0, len(P), block):
        sl = slice(a, min(len(P), a + block))
        p, n = P[sl], N[sl]
        F = _ff.polygon_form_factors(p, n, T, two_sided=em.two_sided)    # (n, K)
        F = np.maximum(F, 0.0)
        # per-row reduction (not BLAS): each receiver's sum is independent of the batch
        E = PI * np.einsum("nk,kc->nc", F, L)
        if shadow:
            c = F * lum                                                  # contribution
            C = c.sum(axis=1)
            ok = np.flatnonzero(C > 0)
            for b in range(0, ok.size, _BLOCK):
                idx = ok[b:b + _BLOCK]
                f = _mesh_fraction(p[idx], n[idx], c[idx], C[idx], T, e1, e2, tn, area,
                                   lum, tracer, em.two_sided, n0, nmax, tol, salt)
                E[idx] *= f[:, None]
                vis[a + idx] = f
        out[sl] = E
    return out, vis


def _mesh_fraction(p, n, c, C, T, e1, e2, tn, area, lum, tracer, two_sided, n0, nmax,
                   tol, salt):
    """Luminance-weighted visible fraction of a triangle group, (n,).

    Two passes with the same result as one: most receivers are decided by
    their first ``n0`` positive-weight samples (all visible or all hidden), so
    a first pass builds only a ``2 n0`` prefix of the sample sequence; the
    receivers it leaves undecided (penumbra, or fewer than ``n0`` positive
    samples in the prefix) are redone with all ``nmax`` samples.  The sample
    sequence is prefix-consistent and ordered stably, so a receiver decided in
    the first pass gets exactly the value the full pass would give.
    """
    first = min(nmax, 2 * n0)
    if first >= nmax:
        return _mesh_fraction_samples(p, n, c, C, T, e1, e2, tn, area, lum, tracer,
                                      two_sided, n0, nmax, tol, salt)[0]
    f, positive = _mesh_fraction_samples(p, n, c, C, T, e1, e2, tn, area, lum, tracer,
                                         two_sided, n0, first, tol, salt)
    redo = np.flatnonzero(~(((f == 0.0) | (f == 1.0)) & (positive >= n0)))
    if redo.size:
        f[redo] = _mesh_fraction_samples(p[redo], n[redo], c[redo], C[redo], T, e1, e2, tn,
                                         area, lum, tracer, two_sided, n0, nmax, tol,
                                         salt)[0]
    return f


def _mesh_fraction_samples(p, n, c, C, T, e1, e2, tn, area, lum, tracer, two_sided, n0,
                           nmax, tol, salt):
    """Visible fraction from the first ``nmax`` samples, and their positive-weight count.

    Sample j of a receiver picks triangle k with probability ``c_k / C`` (its
    unoccluded contribution) from the first Sobol coordinate, reused as the
    first barycentric coordinate, and a uniform point on it.
    """
    uv = _oc.sobol_2d(0, nmax, _oc.receiver_shifts(p, n, salt))        # (n, S, 2)
    nrec, K = c.shape
    u, t = uv[..., 0], uv[..., 1]
    if K == 1:
        k = np.zeros(u.shape, np.intp)
        s, pk = u, 1.0
    else:
        cdf = np.cumsum(c, axis=1) / C[:, None]                        # (n, K)
        cdf[:, -1] = 1.0
        if K <= 8:
            k = np.count_nonzero(u[..., None] >= cdf[:, None, :-1], axis=2)
        else:   # searchsorted row by row via offsets
            off = np.arange(nrec)[:, None] * 2.0
            k = np.searchsorted((cdf + off).ravel(), (u + off).ravel(), side="right")
            k = np.clip(k.reshape(nrec, -1) - np.arange(nrec)[:, None] * K, 0, K - 1)
        rows = np.arange(nrec)[:, None]
        hi = cdf[rows, k]
        lo = np.where(k > 0, cdf[rows, np.maximum(k - 1, 0)], 0.0)
        pk = hi - lo                                                   # P(triangle)
        s = np.clip((u - lo) / np.where(pk > 0, pk, 1.0), 0.0, 1.0)
        pk = c[rows, k] / C[:, None]
    fold = s + t > 1.0
    s, t = np.where(fold, 1.0 - s, s), np.where(fold, 1.0 - t, t)
    Y = np.take(T[:, 0], k, axis=0)                                     # (n, S, 3)
    Y += s[..., None] * np.take(e1, k, axis=0)
    Y += t[..., None] * np.take(e2, k, axis=0)
    Y -= p[:, None]                                                     # D = Y - p
    r2 = np.einsum("nkj,nkj->nk", Y, Y)
    r2[r2 <= 0] = 1.0
    en = np.take(tn, k, axis=0)
    crs = np.einsum("nj,nkj->nk", n, Y)
    ce = np.einsum("nkj,nkj->nk", en, Y)
    ce = np.abs(ce) if two_sided else np.minimum(ce, 0.0)
    w = np.maximum(crs, 0.0) * np.abs(ce) / (r2 * r2)
    w *= np.take(lum * area, k) if K > 1 else lum[0] * area[0]
    if K > 1:
        w /= np.where(pk > 0, pk, np.inf)
    Y += p[:, None]
    return (_fraction(p, n, Y, w, tracer, (n0, nmax, tol), en=en, two_sided=two_sided),
            np.count_nonzero(w > 0, axis=1))


def _polygon(em, P, N, tracer, counts, salt):
    """Form factor F of a POLYGON emitter (E = pi L F), and its visible fraction."""
    surfaces = None if em.surface is None else [em.surface]
    F0 = _oc.polygon_factors(P, N, [em.polygon], None, surfaces)[:, 0]
    if tracer is None or not em.cast_shadow or not np.any(F0 > 0):
        return F0, np.ones(len(P))
    F = _oc.polygon_factors(P, N, [em.polygon], tracer, surfaces, counts, salt,
                            unoccluded=F0[:, None])[:, 0]
    vis = np.where(F0 > 0, F / np.where(F0 > 0, F0, 1.0), 1.0)
    return F, vis


def _one_side(em, P, N, tracer, counts, salt):
    """RGB irradiance (n, 3) and visible fraction (n,) (1: unshadowed)."""
    if em.kind == _env.KIND:                 # the world, at infinity
        return _env.environment_irradiance(em, P, N, tracer, counts, salt)
    if em.kind == "MESH":
        return _mesh(em, P, N, tracer, counts, salt)
    if em.kind in ("POINT", "SPOT"):
        if em.radius <= 0:
            G, vis = _point_zero_radius(em, P, N, tracer)
        elif em.soft_falloff:
            G, vis = _soft_disk(em, P, N, tracer, counts, salt)
        else:
            G, vis = _sphere(em, P, N, tracer, counts, salt)
        return G[:, None] * em.color, vis
    if em.kind == "SUN":
        G, vis = _sun(em, P, N, tracer, counts, salt)
        return G[:, None] * em.color, vis
    if em.kind == "AREA" and em.shape in ("SQUARE", "RECTANGLE"):
        return _one_side(_em.Emitter.from_polygon(em.area_polygon(), em.color,
                                                  cast_shadow=em.cast_shadow),
                         P, N, tracer, counts, salt)
    if em.kind == "AREA":
        F, vis = _area(em, P, N, tracer, counts, salt)
        return (PI * F)[:, None] * em.color, vis
    if em.kind == "POLYGON":
        F, vis = _polygon(em, P, N, tracer, counts, salt)
        return (PI * F)[:, None] * em.color, vis
    raise ValueError(em.kind)


_AROUND = np.array([(dx << 42) + (dy << 21) + dz for dx in (-1, 0, 1)
                    for dy in (-1, 0, 1) for dz in (-1, 0, 1)], np.int64)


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
    k = np.clip(np.floor(P / radius), -(1 << 20) + 1, (1 << 20) - 2).astype(np.int64) + (1 << 20)
    code = (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]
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
                      ring=None, first_stage=False):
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

    Returns
    -------
    E_front, E_back : (N, 3) float
        Irradiance [W/m^2] on the side the normal points to and on the
        opposite side.  Outgoing diffuse radiance of the side is
        ``albedo * E / pi``.
    E1_front, E1_back : (N, 3) float, only with ``first_stage``
    """
    P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    N = _unit(np.ascontiguousarray(normals, dtype=np.float64).reshape(-1, 3))
    out = [np.zeros((len(P), 3)), np.zeros((len(P), 3))]
    first = [np.zeros((len(P), 3)), np.zeros((len(P), 3))]
    if ring is None and spacing is not None:
        def ring(seeds):
            return near_any(P, seeds, HALO * float(spacing)) & ~seeds
    counts = ray_counts(quality)
    n0, nmax, tol = counts
    if len(P):
        for i, em in enumerate(emitters):
            for side, sgn in enumerate((1.0, -1.0)):
                salt = 2 * i + side + 1
                Ns = sgn * N
                E, vis = _one_side(em, P, Ns, tracer, counts, salt)
                first[side] += E
                if ring is not None and tracer is not None:
                    seeds = (vis > 0.0) & (vis < 1.0)
                    again = np.flatnonzero(ring(seeds) & ~seeds) if seeds.any() else []
                    if len(again):
                        E = E.copy()
                        E[again] = _one_side(em, P[again], Ns[again], tracer,
                                             (min(4 * n0, nmax), nmax, tol), salt)[0]
                out[side] += E
    if first_stage:
        return out[0], out[1], first[0], first[1]
    return out[0], out[1]
