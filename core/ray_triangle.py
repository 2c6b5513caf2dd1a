"""The exact ray/triangle test shared by both visibility backends.

A watertight Plücker edge test in float64 (a ray through an edge or vertex
shared by two triangles hits at least one; triangles grow by about 1e-13 of
the scene size).  Triangles are rows of :func:`plucker_data`, (T, 28)
float64; rays and triangles come in matched pairs, one row each.  Why it is
watertight: ``docs/visibility.md``.
"""

import numpy as np

__all__ = ["plucker_data", "triangle_hits", "barycentrics"]


def plucker_data(tris):
    """Per-triangle test data, (T, 28) float64.

    Columns: edge directions U_k = p_{k+1} - p_k (0:9), edge moments
    V_k = p_k x p_{k+1} (9:18), plane normal n = (p1-p0) x (p2-p0) (18:21),
    n . p0 (21), |U_k| (22:25), |V_k| (25:28).
    """
    p = tris
    q = p[:, [1, 2, 0]]
    U = q - p
    V = np.cross(p, q)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    w = np.einsum("ij,ij->i", n, p[:, 0])
    return np.ascontiguousarray(np.concatenate(
        [U.reshape(-1, 9), V.reshape(-1, 9), n, w[:, None],
         np.linalg.norm(U, axis=2), np.linalg.norm(V, axis=2)], axis=1))


_ROUND = 1e-13   # side-value slack, relative to the bound on its terms


def triangle_hits(data, o, d, m, t0, t1, on=None, dn=None):
    """Watertight ray/triangle test for matched (ray, triangle) pairs.

    Parameters
    ----------
    data : (P, 28) float64
        Rows of :func:`plucker_data` for each pair's triangle.
    o, d, m : (P, 3) float64
        Ray origin, direction and moment ``o x d``.
    t0, t1 : (P,) float64
        Accepted parameter interval (closed), in units of ``|d|``.
    on, dn : (P,) float64, optional
        ``|o|`` and ``|d|`` (computed when omitted).

    Returns
    -------
    hit : (P,) bool
    t : (P,) float64
        Ray parameter of the plane crossing (meaningful where ``hit``).
    s : (P, 3) float64
        Edge side values; barycentrics are ``s / s.sum()`` (see
        :func:`barycentrics`).

    Notes
    -----
    Side values of an edge shared by two triangles are exact negations of
    each other, so a ray through the edge hits one of them.  Around a shared
    vertex the side values are pure rounding noise; a slack of
    ``1e-13 * |d| (|V_k| + |o| |U_k|)`` (about 500 ulps of the bound on the
    terms) makes such values count as zero, which the inclusive test
    accepts, so rays through vertices hit too.  The slack widens each
    triangle by about 1e-13 of the scene size.
    """
    if on is None:
        on = np.sqrt(np.einsum("ij,ij->i", o, o))
    if dn is None:
        dn = np.sqrt(np.einsum("ij,ij->i", d, d))
    s = np.empty((len(data), 3))
    tol = np.empty((len(data), 3))
    for k in range(3):
        U = data[:, 3 * k:3 * k + 3]
        V = data[:, 9 + 3 * k:12 + 3 * k]
        # explicit left-to-right sum: exact negation for a shared edge
        s[:, k] = (d[:, 0] * V[:, 0] + d[:, 1] * V[:, 1] + d[:, 2] * V[:, 2]
                   + m[:, 0] * U[:, 0] + m[:, 1] * U[:, 1]
                   + m[:, 2] * U[:, 2])
        tol[:, k] = data[:, 25 + k] + on * data[:, 22 + k]
    tol *= (_ROUND * dn)[:, None]
    pos = (s >= -tol).all(axis=1)
    neg = (s <= tol).all(axis=1)
    n = data[:, 18:21]
    nd = n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1] + n[:, 2] * d[:, 2]
    no = n[:, 0] * o[:, 0] + n[:, 1] * o[:, 1] + n[:, 2] * o[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (data[:, 21] - no) / nd
    hit = (pos | neg) & (nd != 0) & (t >= t0) & (t <= t1)
    return hit, t, s


def barycentrics(s):
    """Barycentrics (u, v) of p1, p2 from side values s (P, 3)."""
    tot = s[:, 0] + s[:, 1] + s[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(tot != 0, s[:, 2] / tot, 0.0)
        v = np.where(tot != 0, s[:, 0] / tot, 0.0)
    return u, v
