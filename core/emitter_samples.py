"""Deterministic sample points on emitters: Sobol points, shifts, disk, cone and area maps.

Sampling is deterministic: a 2D Sobol sequence (its prefixes of 2^m points
are (0, m, 2)-nets, so every prefix is stratified), digitally shifted per
receiver by a hash of the receiver's position and normal bits (noise instead
of banding; independent of how receivers are batched), mapped onto the
polygon by area (affine for parallelograms and triangles, else an area-
weighted fan of triangles: convex polygons only).

Nothing here imports Blender.
"""

import numpy as np

from .vectors import frame_directions, tangent_frames
from .polygon_arrays import distinct_vertices

__all__ = ["sobol_2d", "concentric_disk", "cosine_hemisphere", "cone_directions",
           "receiver_shifts", "polygon_map", "pieces_map", "polygon_samples"]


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


def cosine_hemisphere(uv):
    """Cosine-distributed unit directions about +z, (..., 3), from points ``uv``
    (..., 2) of the unit square: the concentric disk lifted to the hemisphere
    (Malley's method).  `vectors.frame_directions` turns them to a normal's frame."""
    d = concentric_disk(uv)
    z = np.sqrt(np.maximum(0.0, 1.0 - (d * d).sum(-1)))
    return np.concatenate([d, z[..., None]], axis=-1)


def cone_directions(axis, cos_max, uv, frames=None):
    """Directions uniform in solid angle within cones, (n, S, 3).

    ``axis`` (n, 3) unit cone axes, ``cos_max`` (n,) the cosine of each cone's
    half-angle, ``uv`` (n, S, 2) points of the unit square (cosine from u,
    azimuth from v); ``frames`` (t, b), each (n, 3), the tangent frames of the
    axes (default `vectors.tangent_frames`).
    """
    t, b = frames if frames is not None else tangent_frames(axis)
    ct = 1.0 - uv[..., 0] * (1.0 - cos_max[:, None])
    st = np.sqrt(np.maximum(1.0 - ct * ct, 0.0))
    ph = 2 * np.pi * uv[..., 1]
    return frame_directions(np.stack([st * np.cos(ph), st * np.sin(ph), ct], axis=-1), t, b, axis)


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


def polygon_map(polygon):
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
    _, _, mapper = polygon_map(polygon)
    return mapper(sobol_2d(start, stop, shift))


def pieces_map(pieces):
    """Area-uniform map of the unit square onto a set of planar convex pieces
    (p, K, 3) (padding repeats vertices): ``mapper(uv (..., 2)) -> (points
    (..., 3), normals (..., 3))``, or None when the pieces have no area."""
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
