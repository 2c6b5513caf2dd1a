"""An emitter's visible fraction at receivers, from its shadow-ray samples.

The direct pass's wrapper of `occlusion.adaptive_fraction`: a lazy sample
generator ``gen(idx, lo, hi) -> (Y, en, w, directional)`` (`visible_fraction`)
or precomputed samples (`sample_fraction`) give, per receiver, the
weight-weighted fraction of the samples a shadow ray reaches; samples of
positive weight are traced first.  ``counts`` is ``direct.ray_counts``'s
(first-stage rays, penumbra rays, tolerance).

Nothing here imports Blender.
"""
import numpy as np

from .occlusion import adaptive_fraction

__all__ = ["visible_fraction", "sample_fraction", "MASK_SAMPLES", "BLOCK"]

#: Quasi-Monte Carlo points for partial spot masks and straddling soft disks.
MASK_SAMPLES = 1024
#: Receivers per block of the eager integrals (bounds the (n, samples, 3) arrays).
BLOCK = 512


def visible_fraction(P, N, tracer, gen, counts, straddle, masked=None):
    """Visible fraction (n,) of receivers from a lazy sample generator ``gen(idx,
    lo, hi)`` (see `occlusion.adaptive_fraction`); receivers flagged in
    ``straddle`` may have samples of zero weight and see their positive ones
    first, found among the first ``nmax`` samples -- among the first
    `MASK_SAMPLES` for those flagged ``masked`` (a spot cone or the horizon cuts
    their emitter; their factor is a mean over that many)."""
    n0, nmax, tol = counts
    if masked is None or not np.any(masked):
        return adaptive_fraction(P, N, tracer, gen, nmax, n0, tol, straddle=straddle)
    out = np.zeros(len(P))
    for group, window in ((~masked, nmax), (masked, MASK_SAMPLES)):
        g = np.flatnonzero(group)
        if g.size:
            out[g] = adaptive_fraction(
                P[g], N[g], tracer, lambda idx, lo, hi, g=g: gen(g[idx], lo, hi), nmax, n0,
                tol, straddle=straddle[g], window=window)
    return out


def sample_fraction(p, n, Y, w, tracer, counts, en=None):
    """Visible fraction from precomputed samples ``Y`` (n,S,3), weights ``w``
    (n,S): samples with positive weight traced first."""
    en = None if en is None else np.broadcast_to(en, Y.shape)

    def gen(idx, lo, hi):
        return (Y[idx, lo:hi], None if en is None else en[idx, lo:hi], w[idx, lo:hi], False)
    return visible_fraction(p, n, tracer, gen, (counts[0], min(counts[1], Y.shape[1]), counts[2]),
                            (w <= 0).any(axis=1))
