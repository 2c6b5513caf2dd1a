"""Occluded form factors: analytic factor times a traced visible fraction.

For a receiver at P (unit normal N) and an emitter polygon A,

    F_occ = (1/pi) \\int_A V(P, y) cos(theta) cos(theta') / r^2 dA
          = F * f,      f = \\int V k dA / \\int k dA,   k = cos cos' / r^2,

where F is the exact unoccluded factor (``formfactor.polygon_form_factors``,
the polygon clipped at P's tangent plane) and f the *kernel-weighted* visible
fraction: a blocker in front of the bright (near, head-on) part of the
emitter removes more than one of the same area in front of a grazing part.
f is estimated from points y_j spread over A by area and weighted by
k_j = max(0, N.w) max(0, -n_e.w) / r^2 (``two_sided``: |n_e.w|), w the unit
direction P -> y_j; samples with k_j = 0 (below the tangent plane, behind the
emitter) are not traced.

Sampling is deterministic: a 2D Sobol sequence (its prefixes of 2^m points
are (0, m, 2)-nets, so every prefix is stratified), digitally shifted per
receiver by a hash of the receiver's position and normal bits (noise instead
of banding; independent of how receivers are batched), mapped onto the
polygon by area (affine for parallelograms and triangles, else an area-
weighted fan of triangles: convex polygons only).

Adaptive: every receiver starts with ``min_samples`` rays.  Receivers whose
traced rays all agree stop: all visible gives f = 1 and F_occ == F exactly
(noise-free), all hidden gives 0.  The others (penumbra) double their
sample count, reusing the rays already traced, until two successive
estimates differ by at most ``tol`` or ``max_samples`` is reached.  A small
blocker that all of the first ``min_samples`` rays miss is missed: raise
``min_samples`` for scenes with small gaps or blockers.  A receiver that
sees part of a polygon below its horizon (a wall patch seen from the floor
beside it, an area light straddling a tilted receiver's plane) takes the
polygon's samples with positive weight first, so its first rays are ones
that count.

Receivers for which no sample has a positive weight get f = 0 (nothing is
known about their visibility; F is then zero or tiny).
"""

import numpy as np

from .visibility import shadow_segments

__all__ = ["occluded_polygon_factors", "occluded_factor_matrix", "occluded_fraction",
           "adaptive_fraction", "polygon_factors", "surface_factors", "sobol_2d",
           "polygon_samples", "receiver_shifts", "concentric_disk"]

_RAYS_PER_BLOCK = 1 << 19


# -- deterministic sample points -----------------------------------------------
def _bitrev32(x):
    x = x.astype(np.uint32)
    x = ((x >> 1) & 0x55555555) | ((x & 0x55555555) << 1)
    x = ((x >> 2) & 0x33333333) | ((x & 0x33333333) << 2)
    x = ((x >> 4) & 0x0F0F0F0F) | ((x & 0x0F0F0F0F) << 4)
    x = ((x >> 8) & 0x00FF00FF) | ((x & 0x00FF00FF) << 8)
    return ((x >> 16) | (x << 16)).astype(np.uint32)


def _sobol_bits(start, stop):
    """First two Sobol dimensions of indices [start, stop) as uint32 (n, 2)."""
    i = np.arange(start, stop, dtype=np.uint64).astype(np.uint32)
    x = _bitrev32(i)
    y = np.zeros_like(i)
    v = np.uint32(1 << 31)
    for j in range(32):
        y ^= ((i >> np.uint32(j)) & np.uint32(1)) * v
        v = np.uint32(v ^ (v >> np.uint32(1)))
    return np.stack([x, y], axis=1)


#: The first indices of the sequence, built once (every stage of every light reads them).
_SOBOL_TABLE = _sobol_bits(0, 4096)
_SOBOL_TABLE.flags.writeable = False


def sobol_2d(start, stop, shift=None):
    """Points of the 2D Sobol sequence, optionally digitally shifted.

    Parameters
    ----------
    start, stop : int
        Index range of the sequence.
    shift : (N, 2) uint32, optional
        Per-set XOR shifts (one point set per row).

    Returns
    -------
    (stop-start, 2) or (N, stop-start, 2) float64 in (0, 1)
        Cell centres ``(bits + 0.5) / 2**32``.
    """
    b = _SOBOL_TABLE[start:stop] if stop <= len(_SOBOL_TABLE) else _sobol_bits(start, stop)
    if shift is not None:
        b = b[None] ^ np.asarray(shift, np.uint32)[:, None, :]
    return (b.astype(np.float64) + 0.5) * (1.0 / 4294967296.0)


def concentric_disk(uv):
    """Shirley-Chiu square-to-disk map (area preserving), (..., 2) -> (..., 2) on the
    unit disk."""
    a = 2 * uv[..., 0] - 1
    b = 2 * uv[..., 1] - 1
    big = np.abs(a) > np.abs(b)
    r = np.where(big, a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(big, (np.pi / 4) * (b / a), np.pi / 2 - (np.pi / 4) * (a / b))
    phi = np.where((a == 0) & (b == 0), 0.0, phi)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def receiver_shifts(points, normals, salt=0):
    """Per-receiver uint32 (N, 2) digital shifts from a hash of the bits.

    A receiver's sample sequence depends on its own position and normal (and
    ``salt``, to decorrelate emitters) only, never on its batch.
    """
    bits = np.ascontiguousarray(
        np.concatenate([points, normals], axis=1), np.float64).view(np.uint64)
    seed = (0x9E3779B97F4A7C15 ^ (int(salt) * 0x632BE59BD9B4E019)) & 0xFFFFFFFFFFFFFFFF
    h = np.full(len(bits), seed, np.uint64)
    with np.errstate(over="ignore"):
        for k in range(bits.shape[1]):
            h = h ^ bits[:, k]
            h = h + np.uint64(0x9E3779B97F4A7C15)
            h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            h = h ^ (h >> np.uint64(31))
    lo = (h & np.uint64(0xFFFFFFFF)).astype(np.uint32)
    hi = (h >> np.uint64(32)).astype(np.uint32)
    return np.stack([lo, hi], axis=1)


def _polygon_map(polygon):
    """Return (normal, area, mapper) for a planar convex polygon (K, 3).

    ``mapper(uv (..., 2)) -> (..., 3)`` maps the unit square onto the
    polygon with constant Jacobian (area-uniform).
    """
    P = np.asarray(polygon, np.float64).reshape(-1, 3)
    K = len(P)
    nv = np.zeros(3)
    for i in range(K):                     # Newell normal (twice the area)
        a, b = P[i], P[(i + 1) % K]
        nv += np.cross(a, b)
    area = 0.5 * np.linalg.norm(nv)
    if area == 0:
        raise ValueError("degenerate emitter polygon")
    normal = nv / (2 * area)
    size = np.max(np.ptp(P, axis=0))

    def tri_map(uv, a, b, c):
        u, v = uv[..., 0], uv[..., 1]
        fold = u + v > 1.0                 # reflect the upper half: area kept
        u = np.where(fold, 1.0 - u, u)
        v = np.where(fold, 1.0 - v, v)
        return a + u[..., None] * (b - a) + v[..., None] * (c - a)

    if K == 4 and np.linalg.norm(P[0] + P[2] - P[1] - P[3]) <= 1e-12 * size:
        def mapper(uv):
            return (P[0] + uv[..., 0:1] * (P[1] - P[0])
                    + uv[..., 1:2] * (P[3] - P[0]))
    elif K == 3:
        def mapper(uv):
            return tri_map(uv, P[0], P[1], P[2])
    else:
        A = np.array([0.5 * np.dot(np.cross(P[i] - P[0], P[i + 1] - P[0]), normal)
                      for i in range(1, K - 1)])
        # near-repeated vertices (a patch clipped at a triangle's corner) give
        # fan triangles of rounding-size area of either sign
        if np.any(A < -1e-9 * np.abs(A).sum()):
            raise ValueError("emitter polygon must be convex")
        A = np.maximum(A, 0.0)
        cdf = np.concatenate([[0.0], np.cumsum(A) / A.sum()])
        cdf[-1] = 1.0

        def mapper(uv):
            u = uv[..., 0]
            j = np.clip(np.searchsorted(cdf, u, side="right") - 1, 0, K - 3)
            w = (u - cdf[j]) / (cdf[j + 1] - cdf[j])
            uv2 = np.stack([np.clip(w, 0.0, 1.0), uv[..., 1]], axis=-1)
            out = np.empty(u.shape + (3,))
            for t in range(K - 2):
                m = j == t
                if m.any():
                    out[m] = tri_map(uv2[m], P[0], P[t + 1], P[t + 2])
            return out
    return normal, area, mapper


def polygon_samples(polygon, start, stop, shift=None):
    """Area-uniform low-discrepancy points on a convex polygon.

    Parameters
    ----------
    polygon : (K, 3) float64
    start, stop : int
        Index range of the Sobol sequence.
    shift : (N, 2) uint32, optional
        Per-receiver digital shifts.

    Returns
    -------
    (n, 3) or (N, n, 3) float64
    """
    _, _, mapper = _polygon_map(polygon)
    return mapper(sobol_2d(start, stop, shift))


# -- the adaptive engine ---------------------------------------------------------
def _adaptive(points, normals, tracer, batch, n_max, min_samples, tol):
    """Weighted visible fraction with adaptive doubling.

    ``batch(idx, lo, hi)`` returns ``(ends (n, k, 3), end_normals or None,
    weights (n, k), directional)`` for receivers ``idx`` and sample indices
    [lo, hi).  Returns ``(fraction (N,), rays traced (N,))``.
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    Nn = np.asarray(normals, np.float64).reshape(-1, 3)
    nrec = len(P)
    frac = np.zeros(nrec)
    nrays = np.zeros(nrec, np.int64)
    if nrec == 0 or n_max <= 0:
        return frac, nrays
    n0 = int(max(1, min(min_samples, n_max)))
    sw = np.zeros(nrec)
    sv = np.zeros(nrec)
    n_hidden = np.zeros(nrec, np.int64)
    n_vis = np.zeros(nrec, np.int64)
    active = np.arange(nrec)
    lo, hi = 0, n0
    prev = None
    while active.size:
        step = max(1, _RAYS_PER_BLOCK // (hi - lo))      # receivers per block
        for a in range(0, active.size, step):
            idx = active[a:a + step]
            ends, end_n, w, directional = batch(idx, lo, hi)
            k = hi - lo
            Pr = np.repeat(P[idx], k, axis=0)
            Nr = np.repeat(Nn[idx], k, axis=0)
            E = ends.reshape(-1, 3)
            wf = w.reshape(-1)
            pos = wf > 0
            go = slice(None) if pos.all() else np.flatnonzero(pos)
            vis = np.zeros(wf.size, bool)
            if pos.any():
                if directional:
                    far = 2.0 * tracer.scale + np.linalg.norm(
                        Pr[go] - tracer.center, axis=1)
                    Eg = Pr[go] + E[go] * far[:, None]
                    En = None
                else:
                    Eg = E[go]
                    En = None if end_n is None else end_n.reshape(-1, 3)[go]
                O, Eo, eps = shadow_segments(Pr[go], Nr[go], Eg, tracer.scale,
                                             end_normals=En)
                vis[go] = ~tracer.occluded(O, Eo, eps)
            vis = vis.reshape(-1, k)
            pos = pos.reshape(-1, k)
            sw[idx] += w.sum(axis=1)
            sv[idx] += np.where(vis, w, 0.0).sum(axis=1)
            n_vis[idx] += (vis & pos).sum(axis=1)
            n_hidden[idx] += (~vis & pos).sum(axis=1)
            nrays[idx] += pos.sum(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(sw[active] > 0, sv[active] / sw[active], 0.0)
        allvis = (n_hidden[active] == 0) & (n_vis[active] > 0)
        f = np.where(allvis, 1.0, f)
        f = np.where(n_vis[active] == 0, 0.0, f)
        frac[active] = f
        if hi >= n_max:
            break
        if prev is None:
            agree = (n_hidden[active] == 0) | (n_vis[active] == 0)
            stop = agree
        else:
            stop = np.abs(f - prev) <= tol
        keep = ~stop
        active, prev = active[keep], f[keep]
        lo, hi = hi, min(2 * hi, n_max)
    return frac, nrays


# -- public -------------------------------------------------------------------
def adaptive_fraction(points, normals, tracer, batch, n_max, min_samples, tol=0.0,
                      straddle=None, window=None):
    """Weighted visible fraction (N,) of receivers from lazily generated samples.

    ``batch(idx, lo, hi)`` returns ``(ends (n, k, 3), end_normals or None,
    weights (n, k), directional)`` for receivers ``idx`` and sample indices
    [lo, hi): the samples are built stage by stage, so a receiver whose first
    ``min_samples`` rays agree never builds the rest.  ``straddle`` (N,) bool:
    receivers that may have samples of zero weight (part of the emitter below
    their horizon); they trace their positive-weight samples first, found
    among the first ``window`` samples (default ``n_max``; see the module doc).
    """
    if straddle is not None and np.any(straddle):
        batch = _positive_first(batch, int(n_max), np.asarray(straddle, bool), window)
    return _adaptive(points, normals, tracer, batch, int(n_max), min_samples, tol)[0]


def occluded_fraction(points, normals, samples, tracer, sample_normals=None,
                      weights=None, directional=False, two_sided=False,
                      min_samples=None, max_samples=None, tol=0.01,
                      return_rays=False):
    """Kernel-weighted visible fraction of a set of emitter samples.

    For lights that bring their own deterministic samples (sphere, spot,
    disk, sun: ``lights.emitter_samples``).  By default every sample is
    traced.  With ``min_samples`` the samples are used as growing prefixes
    (adaptive doubling, see the module doc): only do that when every prefix
    of 2^k samples is spread over the emitter (a Sobol order, as
    :func:`sobol_2d`); the prefixes of a Hammersley set are not (its first
    coordinate is i / n), and stopping on them would be biased.

    Parameters
    ----------
    points, normals : (N, 3) float64
        Receivers and their unit normals (receivers see only the side the
        normal points to).
    samples : (S, 3) or (N, S, 3) float64
        Emitter sample positions shared by all receivers or per receiver;
        with ``directional=True``, unit directions *toward* the light (sun).
    tracer : visibility.Tracer
    sample_normals : (3,), (S, 3) or (N, S, 3) float64, optional
        Emitter normals at the samples (front side); enables the emitter
        cosine in the default weights and the emitter-side offset.
    weights : (S,) or (N, S) float64, optional
        Per-sample weights replacing the default kernel
        ``max(0, N.w) [max(0, -n_e.w)] / r^2`` (directional: ``max(0, N.w)``);
        samples with weight 0 are not traced.
    directional : bool
    two_sided : bool
        Emitter seen from both sides (``|n_e.w|``).
    min_samples : int, optional
        First adaptive stage (default: no adaptivity, all samples at once).
    max_samples : int, optional
        Cap (default: all S).
    tol : float
        Stop doubling when the fraction changes by at most this.
    return_rays : bool
        Also return the rays traced per receiver.

    Returns
    -------
    fraction : (N,) float64 in [0, 1]
    rays : (N,) int64, only with ``return_rays``
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    Nn = np.asarray(normals, np.float64).reshape(-1, 3)
    Y = np.asarray(samples, np.float64)
    per = Y.ndim == 3
    S = Y.shape[-2]
    n_max = S if max_samples is None else min(S, int(max_samples))
    if min_samples is None:
        min_samples = n_max
    SN = None if sample_normals is None else np.asarray(sample_normals, np.float64)
    W = None if weights is None else np.asarray(weights, np.float64)

    def batch(idx, lo, hi):
        Ys = Y[idx, lo:hi] if per else np.broadcast_to(Y[lo:hi], (len(idx), hi - lo, 3))
        en = None
        if SN is not None:
            if SN.ndim == 1:
                en = np.broadcast_to(SN, Ys.shape)
            elif SN.ndim == 2:
                en = np.broadcast_to(SN[lo:hi], Ys.shape)
            else:
                en = SN[idx, lo:hi]
        if W is not None:
            w = W[idx, lo:hi] if W.ndim == 2 else np.broadcast_to(W[lo:hi], (len(idx), hi - lo))
            if directional:
                cos = np.einsum("nj,nkj->nk", Nn[idx], Ys)
            else:
                cos = np.einsum("nj,nkj->nk", Nn[idx], Ys - P[idx][:, None])
            w = np.where(cos > 0, w, 0.0)     # never trace below the horizon
        elif directional:
            w = np.maximum(np.einsum("nj,nkj->nk", Nn[idx], Ys), 0.0)
        else:
            w = _per_sample_kernel(P[idx], Nn[idx], Ys, en, two_sided)
        return Ys, en, w, directional

    frac, rays = _adaptive(P, Nn, tracer, batch, n_max, min_samples, tol)
    return (frac, rays) if return_rays else frac


def _per_sample_kernel(P, N, Y, en, two_sided):
    D = Y - P[:, None, :]
    r2 = np.einsum("nkj,nkj->nk", D, D)
    good = r2 > 0
    r2s = np.where(good, r2, 1.0)
    cr = np.maximum(np.einsum("nj,nkj->nk", N, D), 0.0)
    if en is None:
        w = cr / (r2s * np.sqrt(r2s))                 # cos / r^2
    else:
        ce = -np.einsum("nkj,nkj->nk", en, D)
        ce = np.abs(ce) if two_sided else np.maximum(ce, 0.0)
        w = cr * ce / (r2s * r2s)                     # cos cos' / r^2
    return np.where(good, w, 0.0)


def _straddles(P, N, polygons):
    """(n,) bool: some vertex of ``polygons`` (n, K, 3) lies on or below the
    tangent plane of receiver P (n, 3) with normal N: part of its samples have
    no weight."""
    h = np.einsum("nkj,nj->nk", polygons - P[:, None, :], N)
    return (h <= 0).any(axis=1)


def _positive_first(gen, n_max, straddle, window=None):
    """Wrap ``gen(idx, lo, hi)`` (a sample batch) so that receivers flagged in
    ``straddle`` see their samples with positive weight first (stable, over the
    first ``window`` samples, default ``n_max``): a receiver is judged by its
    first rays, and rays towards the part of a polygon below its horizon, or
    outside a spot cone, count for nothing."""
    if not straddle.any():
        return gen
    window = int(max(n_max, window or 0))

    def batch(idx, lo, hi):
        Y, en, w, directional = gen(idx, lo, hi)
        s = np.flatnonzero(straddle[idx])
        if not s.size:
            return Y, en, w, directional
        Ya, ea, wa, _ = gen(idx[s], 0, window)
        order = np.argsort(wa <= 0, axis=1, kind="stable")[:, lo:hi]
        Y, w = np.array(Y), np.array(w)
        Y[s] = np.take_along_axis(Ya, order[..., None], axis=1)
        w[s] = np.take_along_axis(wa, order, axis=1)
        if en is not None:
            en = np.array(en)
            en[s] = np.take_along_axis(np.asarray(ea), order[..., None], axis=1)
        return Y, en, w, directional
    return batch


def occluded_polygon_factors(points, normals, polygon, tracer, two_sided=False,
                             min_samples=16, max_samples=256, tol=0.01,
                             unoccluded=None, return_details=False, salt=0):
    """Form factors from receivers to one emitter polygon, with occlusion.

    Parameters
    ----------
    points, normals : (N, 3) float64
        Receivers and unit normals.
    polygon : (K, 3) float64
        Planar convex emitter, front by the right-hand rule.
    tracer : visibility.Tracer
        Built over the scene (the emitter may be part of it).
    two_sided : bool
        Emitter emits from both faces.
    min_samples, max_samples : int
        Rays per receiver in the first stage (power of two recommended) and
        the cap for penumbra receivers.
    tol : float
        Penumbra receivers stop doubling when the visible fraction changes by
        at most ``tol``.
    unoccluded : (N,) float64, optional
        Precomputed unoccluded factors; default
        ``formfactor.polygon_form_factors(points, normals, polygon[None],
        two_sided=two_sided)[:, 0]``.
    return_details : bool
        Also return the visible fraction and the rays traced per receiver.
    salt : int
        Decorrelates the sample sequences of different emitters
        (:func:`receiver_shifts`).

    Receivers for which part of the polygon lies below their horizon trace
    the samples with positive weight first.

    Returns
    -------
    factors : (N,) float64
        ``unoccluded * fraction`` (== ``unoccluded`` where every ray was
        visible).  Irradiance is ``pi * L * factors`` for radiance L.
    fraction, rays : (N,) float64, (N,) int64, only with ``return_details``
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    Nn = np.asarray(normals, np.float64).reshape(-1, 3)
    poly = np.asarray(polygon, np.float64).reshape(-1, 3)
    if unoccluded is None:
        from .formfactor import polygon_form_factors
        unoccluded = polygon_form_factors(P, Nn, poly[None],
                                          two_sided=two_sided)[:, 0]
    F = np.asarray(unoccluded, np.float64).reshape(-1)
    n_e, _, mapper = _polygon_map(poly)
    shifts = receiver_shifts(P, Nn, salt)

    def batch(idx, lo, hi):
        Y = mapper(sobol_2d(lo, hi, shifts[idx]))              # (n, k, 3)
        en = np.broadcast_to(n_e, Y.shape)
        w = _per_sample_kernel(P[idx], Nn[idx], Y, en, two_sided)
        return Y, en, w, False

    todo = np.flatnonzero(F > 0)
    frac = np.zeros(len(P))
    rays = np.zeros(len(P), np.int64)
    if todo.size:
        straddle = _straddles(P[todo], Nn[todo], np.broadcast_to(poly, (todo.size,) + poly.shape))
        f, r = _adaptive(P[todo], Nn[todo], tracer,
                         _positive_first(lambda i, lo, hi: batch(todo[i], lo, hi),
                                         int(max_samples), straddle),
                         int(max_samples), min_samples, tol)
        frac[todo], rays[todo] = f, r
    out = np.where(frac == 1.0, F, F * frac)
    out = np.where(F > 0, out, F)
    return (out, frac, rays) if return_details else out


def _coplanar(pieces):
    """True when padded pieces (p, K, 3) share one plane (1e-6 of their size)."""
    pts = np.asarray(pieces, np.float64).reshape(-1, 3)
    c = pts.mean(axis=0)
    n = np.cross(pieces[:, 1] - pieces[:, 0], pieces[:, 2] - pieces[:, 0]).sum(axis=0)
    size = float(np.ptp(pts, axis=0).max())
    if not np.linalg.norm(n) > 0 or size <= 0:
        return True
    return float(np.abs((pts - c) @ (n / np.linalg.norm(n))).max()) <= 1e-6 * size


def _parallelogram(poly):
    """(P0, P1 - P0, P3 - P0) when ``poly`` (K,3) is a parallelogram (K == 4), else None."""
    P = np.asarray(poly, np.float64)
    if len(P) != 4:
        return None
    size = np.max(np.ptp(P, axis=0))
    if np.linalg.norm(P[0] + P[2] - P[1] - P[3]) > 1e-12 * size:
        return None
    return P[0], P[1] - P[0], P[3] - P[0]


def _pieces_map(pieces):
    """Area-uniform map of the unit square onto a set of planar convex pieces
    (p, K, 3) (padding repeats vertices): ``mapper(uv (..., 2)) -> (points
    (..., 3), normals (..., 3))``, or None when the pieces have no area."""
    from .formfactor import distinct_vertices
    tris, nrm = [], []
    for q in pieces:
        q = distinct_vertices(q)
        if len(q) < 3:
            continue
        n = np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0)
        if not np.linalg.norm(n) > 0:
            continue
        n = n / np.linalg.norm(n)
        for k in range(1, len(q) - 1):
            tris.append((q[0], q[k], q[k + 1]))
            nrm.append(n)
    if not tris:
        return None
    T = np.asarray(tris)
    N = np.asarray(nrm)
    area = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    if not area.sum() > 0:
        return None
    cdf = np.concatenate([[0.0], np.cumsum(area) / area.sum()])
    cdf[-1] = 1.0

    def mapper(uv):
        u, v = uv[..., 0], uv[..., 1]
        t = np.clip(np.searchsorted(cdf, u, side="right") - 1, 0, len(T) - 1)
        w = np.clip((u - cdf[t]) / np.maximum(cdf[t + 1] - cdf[t], 1e-300), 0.0, 1.0)
        fold = w + v > 1.0
        a, b = np.where(fold, 1.0 - w, w), np.where(fold, 1.0 - v, v)
        X = T[t, 0] + a[..., None] * (T[t, 1] - T[t, 0]) + b[..., None] * (T[t, 2] - T[t, 0])
        return X, N[t]
    return mapper


def occluded_surface_factors(points, normals, pieces, tracer, unoccluded, min_samples=16,
                             max_samples=256, tol=0.01, salt=0):
    """Factors ``unoccluded`` (N,) from receivers to a surface of several pieces
    (p, K, 3) -- a patch of a curved chart -- times the visible fraction of
    shadow rays aimed at points of the pieces themselves (area-uniform, each end
    moved off its piece towards the receiver; pieces seen from behind count for
    nothing).  A flat polygon moved in front of a bulging surface would be seen
    from behind, through the surface, by receivers beside it."""
    P = np.asarray(points, np.float64).reshape(-1, 3)
    Nn = np.asarray(normals, np.float64).reshape(-1, 3)
    F = np.asarray(unoccluded, np.float64).reshape(-1)
    mapper = _pieces_map(pieces)
    if mapper is None:
        return np.zeros(len(P))
    shifts = receiver_shifts(P, Nn, salt)
    todo = np.flatnonzero(F > 0)
    if not todo.size:
        return F.copy()

    def batch(idx, lo, hi):
        k = todo[idx]
        Y, en = mapper(sobol_2d(lo, hi, shifts[k]))              # (n, s, 3) each
        return Y, en, _per_sample_kernel(P[k], Nn[k], Y, en, False), False

    straddle = np.ones(todo.size, bool)       # pieces facing away weigh nothing
    frac, _ = _adaptive(P[todo], Nn[todo], tracer,
                        _positive_first(batch, int(max_samples), straddle),
                        int(max_samples), min_samples, tol)
    out = F.copy()
    out[todo] = np.where(frac == 1.0, F[todo], F[todo] * frac)
    return out


def occluded_factor_matrix(points, normals, polygons, tracer, min_samples=16,
                           max_samples=256, tol=0.01, unoccluded=None, salt=0,
                           surfaces=None):
    """Occluded factors from every receiver to every polygon, (N, M).

    Column ``j`` equals ``occluded_polygon_factors(points, normals, polygons[j],
    tracer, ...)`` (same samples: shifts by receiver, the same polygon map) but
    parallelogram polygons are traced together in one adaptive pass, which
    saves the per-call overhead when many small polygons each see a few
    receivers.  Other polygons (K != 4, not parallelograms) go one by one.

    Parameters
    ----------
    points, normals : (N, 3) float64
    polygons : list of (K, 3) float64
        Planar convex emitters, one-sided (front by the right-hand rule).
    tracer, min_samples, max_samples, tol
        As :func:`occluded_polygon_factors`.
    unoccluded : (N, M) float64, optional
        The factors to scale by the visible fraction (default: the polygons'
        own).  Given, the polygons are only where shadow rays aim, and samples
        are weighted from both sides of them: a receiver that the factor says
        sees the surface keeps it even if it lies behind the aiming polygon
        (``indirect`` aims at polygons moved in front of a bulging face).
    salt : int
        As :func:`occluded_polygon_factors`.
    surfaces : list of (p, K, 3) float, optional
        With ``unoccluded``: the surfaces the factors are of.  Those of several
        pieces that do not share one plane (a curved patch) aim their shadow
        rays at their own pieces (:func:`occluded_surface_factors`), not at the
        polygon.
    """
    from .formfactor import polygon_form_factors
    P = np.asarray(points, np.float64).reshape(-1, 3)
    Nn = np.asarray(normals, np.float64).reshape(-1, 3)
    polys = [np.asarray(q, np.float64).reshape(-1, 3) for q in polygons]
    out = np.zeros((len(P), len(polys)))
    if not len(P) or not polys:
        return out
    given = unoccluded is not None
    curved = set()
    if given and surfaces is not None:
        curved = {j for j, c in enumerate(surfaces) if len(c) > 1 and not _coplanar(c)}
        for j in sorted(curved):
            out[:, j] = occluded_surface_factors(
                P, Nn, surfaces[j], tracer, np.asarray(unoccluded)[:, j],
                min_samples=min_samples, max_samples=max_samples, tol=tol, salt=salt)
    para = [None if j in curved else _parallelogram(q) for j, q in enumerate(polys)]
    quad = [j for j, g in enumerate(para) if g is not None]
    other = [j for j, g in enumerate(para) if g is None and j not in curved]
    for j in other:
        out[:, j] = occluded_polygon_factors(
            P, Nn, polys[j], tracer, two_sided=given, min_samples=min_samples,
            max_samples=max_samples, tol=tol, salt=salt,
            unoccluded=None if not given else np.asarray(unoccluded)[:, j])
    if not quad:
        return out
    Q = np.stack([polys[j] for j in quad])
    F = (polygon_form_factors(P, Nn, Q) if not given
         else np.asarray(unoccluded, np.float64)[:, quad])       # (N, q)
    ri, qj = np.nonzero(F > 0)
    if not len(ri):
        return out
    o = np.stack([para[j][0] for j in quad])[qj]
    a = np.stack([para[j][1] for j in quad])[qj]
    b = np.stack([para[j][2] for j in quad])[qj]
    en = np.cross(a, b)
    en /= np.linalg.norm(en, axis=1, keepdims=True)
    shifts = receiver_shifts(P, Nn, salt)[ri]
    Pp, Np = P[ri], Nn[ri]

    def batch(idx, lo, hi):
        uv = sobol_2d(lo, hi, shifts[idx])                        # (n, k, 2)
        Y = (o[idx, None] + uv[..., :1] * a[idx, None] + uv[..., 1:] * b[idx, None])
        e = np.broadcast_to(en[idx, None], Y.shape)
        return Y, e, _per_sample_kernel(Pp[idx], Np[idx], Y, e, given), False

    straddle = _straddles(Pp, Np, Q[qj])
    frac, _ = _adaptive(Pp, Np, tracer, _positive_first(batch, int(max_samples), straddle),
                        int(max_samples), min_samples, tol)
    Fv = F[ri, qj]
    val = np.where(frac == 1.0, Fv, Fv * frac)
    cols = np.zeros_like(F)
    cols[ri, qj] = val
    out[:, quad] = cols
    return out


def _compact(polys):
    """Padded (p, K, 3) polygons with every vertex equal to the one before it
    moved to the end: (polygons, (p,) vertex counts)."""
    dup = np.zeros(polys.shape[:2], bool)
    dup[:, 1:] = np.all(polys[:, 1:] == polys[:, :-1], axis=2)
    order = np.argsort(dup, axis=1, kind="stable")
    return np.take_along_axis(polys, order[..., None], axis=1), (~dup).sum(axis=1)


#: A piece of a multi-piece surface -- or a group of its pieces of similar
#: normal -- seen from farther than this many of its radii, wholly above the
#: receiver's horizon and from the front of every piece, counts as a disk of its
#: area: ``A cos cos' / (pi d^2 + A)`` (exact on the axis of a disk, about 1 %
#: off elsewhere at this distance), not through its edges.
FAR_PIECE = 4.0
#: The same for a group of pieces (elongated, so it needs more distance).
FAR_GROUP = 6.0
#: Pieces are grouped by normal in bins of about this size (sine of the angle).
_BIN = np.sin(np.radians(20.0))


def _disks(P, N, cen, vec, area, two_sided):
    """(n, p) factors of oriented disks (centre, area vector = area x normal, area)
    from receivers (normals N unit), their distances (n, p), heights above the
    receivers' horizons (n, p) and emitter-side cosines times area (n, p)."""
    D = cen[None] - P[:, None]                                 # receiver -> disk
    d2 = np.einsum("npj,npj->np", D, D)
    up = np.einsum("npj,nj->np", D, N)
    ce = -np.einsum("npj,pj->np", D, vec)
    cf = np.abs(ce) if two_sided else np.maximum(ce, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        F = np.maximum(up, 0.0) * cf / (d2 * (np.pi * d2 + area[None]))
    return np.where(d2 > 0, F, 0.0), np.sqrt(d2), up, ce


def surface_factors(points, normals, surfaces, two_sided=False):
    """(n, M) unoccluded factors to M surfaces given as (p, K, 3) pieces each
    (the sum over the pieces; padded pieces repeat their last vertex).

    Single-piece surfaces are exact (the polygon kernel).  The pieces of a
    surface of several pieces (a patch of a curved chart, cut by its triangles)
    are grouped by normal; a group far from a receiver counts as one disk
    (:data:`FAR_GROUP`), else each of its pieces does (a disk where it is far,
    :data:`FAR_PIECE`, exact near the receiver).  Against the exact sum over
    the pieces (a 57-degree arc of a cylinder cut in 32 quads, random receivers):
    mean error 0.6 %, largest 6 %, the total over the receivers 0.5 %.
    """
    from .formfactor import polygon_form_factors, polygon_geometry, tangent_frames
    P = np.asarray(points, np.float64).reshape(-1, 3)
    N = np.asarray(normals, np.float64).reshape(-1, 3)
    F = np.zeros((len(P), len(surfaces)))
    if not surfaces or not len(P):
        return F
    K = max(c.shape[1] for c in surfaces)
    sizes = np.array([len(c) for c in surfaces])
    pieces = np.concatenate([c if c.shape[1] == K else
                             np.concatenate([c, np.repeat(c[:, -1:], K - c.shape[1], axis=1)],
                                            axis=1) for c in surfaces])
    pieces, counts = _compact(pieces)
    if np.all(sizes == 1):
        return polygon_form_factors(P, N, pieces, counts=counts, two_sided=two_sided)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    one = np.flatnonzero(sizes == 1)
    if len(one):
        F[:, one] = polygon_form_factors(P, N, pieces[starts[one]], counts=counts[starts[one]],
                                         two_sided=two_sided)
    Nu = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    sel = np.flatnonzero(np.repeat(sizes > 1, sizes))        # pieces of multi-piece surfaces
    owner = np.repeat(np.arange(len(surfaces)), sizes)[sel]
    pieces, counts = pieces[sel], counts[sel]
    ne, area, cen, rad = polygon_geometry(pieces)
    # groups: the pieces of a surface binned by normal in the surface's frame
    S = len(surfaces)
    V_s = np.stack([np.bincount(owner, area * ne[:, k], minlength=S) for k in range(3)], 1)
    m_s = V_s / np.maximum(np.linalg.norm(V_s, axis=1, keepdims=True), 1e-300)
    t_s, b_s = tangent_frames(m_s)
    qx = np.rint(np.einsum("pj,pj->p", ne, t_s[owner]) / _BIN).astype(np.int64) + 8
    qy = np.rint(np.einsum("pj,pj->p", ne, b_s[owner]) / _BIN).astype(np.int64) + 8
    flip = np.einsum("pj,pj->p", ne, m_s[owner]) < 0
    g, ginv = np.unique((owner * 2 + flip) * 400 + qx * 20 + qy, return_inverse=True)
    ginv = ginv.reshape(-1)
    G = len(g)
    g_area = np.bincount(ginv, area, minlength=G)
    g_cen = np.stack([np.bincount(ginv, area * cen[:, k], minlength=G) for k in range(3)], 1) \
        / np.maximum(g_area, 1e-300)[:, None]
    g_vec = np.stack([np.bincount(ginv, area * ne[:, k], minlength=G) for k in range(3)], 1)
    g_n = g_vec / np.maximum(np.linalg.norm(g_vec, axis=1, keepdims=True), 1e-300)
    g_rad = np.zeros(G)
    np.maximum.at(g_rad, ginv, np.linalg.norm(cen - g_cen[ginv], axis=1) + rad)
    g_cos = np.ones(G)                                       # cos of the group's widest tilt
    np.minimum.at(g_cos, ginv, np.einsum("pj,pj->p", ne, g_n[ginv]))
    g_sin = np.sqrt(np.maximum(0.0, 1.0 - np.clip(g_cos, -1.0, 1.0) ** 2))
    g_sin = np.where(g_cos > 0, g_sin, 2.0)                  # a group wider than 90 degrees
    g_owner = g // 800
    order = np.argsort(ginv, kind="stable")
    gcut = np.searchsorted(ginv[order], np.arange(G + 1))
    step = max(1, (1 << 20) // max(1, G))
    for a in range(0, len(P), step):
        rows = np.arange(a, min(len(P), a + step))
        Fd, d, up, ce = _disks(P[rows], Nu[rows], g_cen, g_vec, g_area, two_sided)
        # a disk stands for its group when far, above the horizon, and every piece
        # faces the receiver (or, two-sided, every piece faces it the same way)
        facing = np.abs(ce) if two_sided else ce
        ok = ((d > FAR_GROUP * g_rad[None]) & (up > g_rad[None])
              & (facing > g_sin[None] * d * np.linalg.norm(g_vec, axis=1)[None]))
        Fd = np.where(ok, Fd, 0.0)
        for k in np.flatnonzero(~ok.all(axis=0)).tolist():   # groups some receivers are near
            r = np.flatnonzero(~ok[:, k])
            mine = order[gcut[k]:gcut[k + 1]]
            Fd[r, k] = _pieces_near(P[rows[r]], N[rows[r]], Nu[rows[r]], pieces[mine],
                                    counts[mine], (ne[mine], area[mine], cen[mine], rad[mine]),
                                    two_sided).sum(axis=1)
        for k in range(G):                                     # groups -> surfaces
            F[rows, g_owner[k]] += Fd[:, k]
    return F


def _pieces_near(P, N, Nu, pieces, counts, geom, two_sided):
    """(n, p) factors of pieces: exact near the receiver, disks far from it."""
    from .formfactor import polygon_form_factors
    ne, area, cen, rad = geom
    Ff, d, up, _ = _disks(P, Nu, cen, ne * area[:, None], area, two_sided)
    far = (d > FAR_PIECE * rad[None]) & (up > rad[None]) & (counts[None] >= 3)
    near = ~far
    r_any, c_any = np.flatnonzero(near.any(axis=1)), np.flatnonzero(near.any(axis=0))
    Ff = np.where(far, Ff, 0.0)
    if len(r_any) and len(c_any):
        ex = polygon_form_factors(P[r_any], N[r_any], pieces[c_any], counts=counts[c_any],
                                  two_sided=two_sided)
        blk = np.ix_(r_any, c_any)
        Ff[blk] = np.where(near[blk], ex, Ff[blk])
    return Ff


def polygon_factors(points, normals, polygons, tracer=None, surfaces=None,
                    counts=(16, 256, 0.0), salt=0, two_sided=False, unoccluded=None):
    """Occluded form factors (n, M) from receivers to uniform polygons.

    The one path for polygon light of every bounce: rectangular AREA lights
    and POLYGON emitters in ``direct.direct_irradiance``, the patches of the
    indirect pass (``indirect.factor_groups``) and of ``radiosity.Solver``
    all come here.  Irradiance from polygon m of radiance L_m is
    ``pi L_m F[:, m]``.

    Parameters
    ----------
    points, normals : (n, 3) float
        Receivers and unit normals (the side they see).
    polygons : list of (K, 3) float
        Planar convex polygons, front by the right-hand rule; shadow rays
        aim at them.
    tracer : visibility.Tracer, optional
        None: unoccluded factors.
    surfaces : list of (p, K', 3) float, optional
        The surfaces whose unoccluded factor counts (default: the polygons).
        Shadow rays are weighted from both sides of the polygon: the factor
        decides which receivers see it (a patch's polygon, moved in front of
        a bulging face, is only where its rays aim).
    counts : (int, int, float)
        First-stage rays, rays at most, doubling tolerance
        (:func:`occluded_factor_matrix`).
    salt : int
        Decorrelates the sample sequences of different emitters.
    two_sided : bool
        The polygons emit from both faces.
    unoccluded : (n, M) float, optional
        The unoccluded factors, when the caller has them already (this
        function's own result with ``tracer=None``).

    Returns
    -------
    (n, M) float
        ``F_unoccluded * visible fraction``.
    """
    from .formfactor import distinct_vertices
    P = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    Nn = np.ascontiguousarray(normals, np.float64).reshape(-1, 3)
    polys = [distinct_vertices(q) for q in polygons]
    if unoccluded is not None:
        F = np.asarray(unoccluded, np.float64).reshape(len(P), len(polys))
    else:
        F = surface_factors(P, Nn, [q[None] for q in polys] if surfaces is None else surfaces,
                            two_sided=two_sided)
    if tracer is None or not len(P) or not polys:
        return F
    n0, nmax, tol = counts
    return occluded_factor_matrix(P, Nn, polys, tracer, min_samples=n0, max_samples=nmax,
                                  tol=tol, unoccluded=F, salt=salt, surfaces=surfaces)
