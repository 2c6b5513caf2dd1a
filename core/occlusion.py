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

Sampling is deterministic (:mod:`.sample_points`): Sobol points digitally
shifted per receiver, mapped onto the polygon by area.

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

from .emitter_samples import (concentric_disk, pieces_map, polygon_map, polygon_samples,
                            receiver_shifts, sobol_2d)
from .surface_factors import surface_factors
from .visibility import shadow_segments
from .formfactor import polygon_form_factors
from .polygon_arrays import distinct_vertices

__all__ = ["occluded_polygon_factors", "occluded_factor_matrix",
           "adaptive_fraction", "polygon_factors", "surface_factors", "sobol_2d",
           "polygon_samples", "receiver_shifts", "concentric_disk", "adaptive_visible",
           "sample_kernel"]

_RAYS_PER_BLOCK = 1 << 19


# -- the adaptive engine ---------------------------------------------------------
def adaptive_visible(points, normals, tracer, batch, n_max, min_samples, tol):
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
    return adaptive_visible(points, normals, tracer, batch, int(n_max), min_samples, tol)[0]


def sample_kernel(P, N, Y, en, two_sided):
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
        unoccluded = polygon_form_factors(P, Nn, poly[None],
                                          two_sided=two_sided)[:, 0]
    F = np.asarray(unoccluded, np.float64).reshape(-1)
    n_e, _, mapper = polygon_map(poly)
    shifts = receiver_shifts(P, Nn, salt)

    def batch(idx, lo, hi):
        Y = mapper(sobol_2d(lo, hi, shifts[idx]))              # (n, k, 3)
        en = np.broadcast_to(n_e, Y.shape)
        w = sample_kernel(P[idx], Nn[idx], Y, en, two_sided)
        return Y, en, w, False

    todo = np.flatnonzero(F > 0)
    frac = np.zeros(len(P))
    rays = np.zeros(len(P), np.int64)
    if todo.size:
        straddle = _straddles(P[todo], Nn[todo], np.broadcast_to(poly, (todo.size,) + poly.shape))
        f, r = adaptive_visible(P[todo], Nn[todo], tracer,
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
    mapper = pieces_map(pieces)
    if mapper is None:
        return np.zeros(len(P))
    shifts = receiver_shifts(P, Nn, salt)
    todo = np.flatnonzero(F > 0)
    if not todo.size:
        return F.copy()

    def batch(idx, lo, hi):
        k = todo[idx]
        Y, en = mapper(sobol_2d(lo, hi, shifts[k]))              # (n, s, 3) each
        return Y, en, sample_kernel(P[k], Nn[k], Y, en, False), False

    straddle = np.ones(todo.size, bool)       # pieces facing away weigh nothing
    frac, _ = adaptive_visible(P[todo], Nn[todo], tracer,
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
        return Y, e, sample_kernel(Pp[idx], Np[idx], Y, e, given), False

    straddle = _straddles(Pp, Np, Q[qj])
    frac, _ = adaptive_visible(Pp, Np, tracer, _positive_first(batch, int(max_samples), straddle),
                        int(max_samples), min_samples, tol)
    Fv = F[ri, qj]
    val = np.where(frac == 1.0, Fv, Fv * frac)
    cols = np.zeros_like(F)
    cols[ri, qj] = val
    out[:, quad] = cols
    return out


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
