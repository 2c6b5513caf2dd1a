"""Test helper: the kernel-weighted visible fraction of a set of emitter samples.

`occlusion`'s adaptive engine (``adaptive_visible``) and kernel (``sample_kernel``)
driven by samples given up front, shared or per receiver, with or without weights: the
tests check the engine on it (the product's lights bring lazy sample generators,
`shadow_fraction`).
"""
import numpy as np

from shadow_maps.core.occlusion import adaptive_visible, sample_kernel

__all__ = ["occluded_fraction"]


def occluded_fraction(points, normals, samples, tracer, sample_normals=None,
                      weights=None, directional=False, two_sided=False,
                      min_samples=None, max_samples=None, tol=0.01,
                      return_rays=False):
    """Kernel-weighted visible fraction of a set of emitter samples.

    For lights that bring their own deterministic samples (sphere, spot,
    disk, sun).  By default every sample is
    traced.  With ``min_samples`` the samples are used as growing prefixes
    (adaptive doubling, see `occlusion`'s module doc): only do that when every prefix
    of 2^k samples is spread over the emitter (a Sobol order, as
    `emitter_samples.sobol_2d`); the prefixes of a Hammersley set are not (its first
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
            w = sample_kernel(P[idx], Nn[idx], Ys, en, two_sided)
        return Ys, en, w, directional

    frac, rays = adaptive_visible(P, Nn, tracer, batch, n_max, min_samples, tol)
    return (frac, rays) if return_rays else frac
