"""Irradiance from MESH emitters (emissive triangles) at receivers, one side at a time.

`mesh_irradiance` sums the polygon kernel's factor of every triangle times its
radiance (two-sided as Cycles' emissive faces), then multiplies by one
luminance-weighted visible fraction per receiver: shadow-ray samples pick a
triangle in proportion to its unoccluded contribution and a uniform point on
it (Sobol points shifted per receiver, so a receiver's value never depends on
its batch).

Nothing here imports Blender.
"""
import math

import numpy as np

from .color import LUMA
from .formfactor import polygon_form_factors
from .emitter_samples import receiver_shifts, sobol_2d
from .shadow_fraction import BLOCK, sample_fraction

__all__ = ["mesh_irradiance"]

PI = math.pi
#: Receiver x triangle pairs per form-factor block.
_PAIRS = 1 << 21


def mesh_irradiance(em, P, N, tracer, counts, salt):
    """RGB irradiance (n, 3) from a MESH emitter (two-sided triangles)."""
    T, L = em.triangles, em.radiance
    K = len(T)
    out = np.zeros((len(P), 3))
    vis = np.ones(len(P))
    lum = np.maximum(L @ LUMA, 0.0)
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
        F = polygon_form_factors(p, n, T, two_sided=em.two_sided)    # (n, K)
        F = np.maximum(F, 0.0)
        # per-row reduction (not BLAS): each receiver's sum is independent of the batch
        E = PI * np.einsum("nk,kc->nc", F, L)
        if shadow:
            c = F * lum                                                  # contribution
            C = c.sum(axis=1)
            ok = np.flatnonzero(C > 0)
            for b in range(0, ok.size, BLOCK):
                idx = ok[b:b + BLOCK]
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
    uv = sobol_2d(0, nmax, receiver_shifts(p, n, salt))        # (n, S, 2)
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
    return (sample_fraction(p, n, Y, w, tracer, (n0, nmax, tol), en=en),
            np.count_nonzero(w > 0, axis=1))
