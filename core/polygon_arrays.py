"""Polygons as padded (M, K, 3) float64 arrays: padding, distinct vertices, geometry.

A polygon of fewer than K vertices repeats its last vertex up to K (zero-length
edges add nothing to the edge sums of `formfactor`); its front is the side
from which the vertex order runs counter-clockwise (right-hand rule).

Nothing here imports Blender.
"""
import numpy as np

__all__ = ["pad_polygons", "distinct_vertices", "polygon_geometry"]


def pad_polygons(polygons, counts=None):
    """Return polygons as float64 (M, K, 3) padded with their last vertex.

    Parameters
    ----------
    polygons : array_like, (M, K, 3)
        Vertices, padded to ``K``; the padding values are ignored.
    counts : array_like of int, (M,), optional
        Valid vertex counts (default ``K``).

    Returns
    -------
    polys : ndarray, (M, K, 3)
        Copy where vertices ``counts[m]..K-1`` repeat vertex ``counts[m]-1``;
        repeated vertices give zero-length edges, which add nothing.
    counts : ndarray of int64, (M,)
        Counts clipped to ``[0, K]``.
    """
    polys = np.array(polygons, dtype=np.float64, copy=True)
    if polys.ndim != 3 or polys.shape[-1] != 3:
        raise ValueError("polygons must have shape (M, K, 3)")
    M, K, _ = polys.shape
    if counts is None:
        counts = np.full(M, K, dtype=np.int64)
    else:
        counts = np.clip(np.asarray(counts, dtype=np.int64).reshape(M), 0, K)
    short = counts < K
    if np.any(short):
        last = np.maximum(counts - 1, 0)
        kk = np.arange(K)
        src = np.where(kk[None, :] < counts[:, None], kk[None, :], last[:, None])
        polys = np.take_along_axis(polys, src[:, :, None], axis=1)
    return polys, counts


def distinct_vertices(poly):
    """A (K, 3) polygon without its repeated (padding) vertices."""
    P = np.asarray(poly, np.float64)
    keep = np.ones(len(P), bool)
    keep[1:] = np.any(P[1:] != P[:-1], axis=1)
    keep[0] = len(P) < 2 or np.any(P[0] != P[-1]) or keep[1:].sum() == 0
    return P[keep]


def polygon_geometry(polys):
    """Vector area, unit normal, vertex centroid and radius of padded polygons.

    Parameters
    ----------
    polys : ndarray, (M, K, 3)
        Padded vertices (see `pad_polygons`).

    Returns
    -------
    normal : ndarray, (M, 3)
        Unit Newell normal (right-hand rule of the vertex order; zero for
        degenerate polygons).
    area : ndarray, (M,)
        Area of the (planar) polygon, |vector area|.
    centroid : ndarray, (M, 3)
        Mean of the vertices.
    radius : ndarray, (M,)
        Largest vertex distance from ``centroid``.
    """
    c = polys.mean(axis=1)
    q = polys - c[:, None, :]
    vec = 0.5 * np.cross(q, np.roll(q, -1, axis=1)).sum(axis=1)
    area = np.sqrt(np.einsum("ij,ij->i", vec, vec))
    if polys.shape[1]:
        radius = np.sqrt(np.einsum("ijk,ijk->ij", q, q).max(axis=1))
    else:
        radius = np.zeros(len(polys))
    normal = np.zeros_like(vec)
    ok = area > 0
    normal[ok] = vec[ok] / area[ok, None]
    return normal, area, c, radius
