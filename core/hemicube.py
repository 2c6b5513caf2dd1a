"""Cohen & Greenberg's hemicube (1985), the report's alternative to EQ.7.

A unit hemicube around a receiver: the top face at height 1 over
[-1, 1]^2, four side faces of 2 x 1 (so the cube's side is 2).  Each cell
carries the delta form factor of its patch; an item buffer (the id of the
nearest surface seen through each cell) turns them into form factors by
summing the cells per id.

Cell order, used by `cell_directions` and `cell_weights` alike: the top face
row-major (rows along the local y, columns along x), then the sides +x, +y,
-x, -y, each row-major with rows going up (local z from 0 to 1) and ``res``
columns across.  The local frame is (T, B, N) from
`vectors.tangent_frames` unless an ``up`` vector is given.
"""
import math

import numpy as np

from . import formfactor as _ff
from .vectors import frame_directions, tangent_frames

__all__ = ["delta_form_factors", "cell_weights", "cell_directions",
           "hemicube_form_factors", "receiver_rows"]


def _centres(res):
    return -1.0 + (np.arange(res) + 0.5) * (2.0 / res)


def delta_form_factors(res, exact=False):
    """Delta form factors of the top face and of one side face.

    Parameters
    ----------
    res : int
        Cells across the top face (even); a side face is ``res/2`` high.
    exact : bool
        ``False``: Cohen & Greenberg's point values at the cell centres,
        ``dA / (pi (x^2 + y^2 + 1)^2)`` on top and
        ``z dA / (pi (y^2 + z^2 + 1)^2)`` on a side; they sum to 1 only in
        the limit (error O(1/res^2)).  ``True``: each cell's exact factor
        from the analytic kernel; they sum to 1 to rounding at any ``res``.

    Returns
    -------
    top : ndarray, (res, res)
        ``top[iy, ix]``.
    side : ndarray, (res // 2, res)
        ``side[iz, iy]`` of the +x face (all four are the same).
    """
    res = int(res)
    if res < 2 or res % 2:
        raise ValueError("res must be an even integer >= 2")
    h = res // 2
    if exact:
        return _exact_cells(res)
    c = _centres(res)
    dA = (2.0 / res) ** 2
    y, x = np.meshgrid(c, c, indexing="ij")
    top = dA / (math.pi * (x * x + y * y + 1.0) ** 2)
    z = (np.arange(h) + 0.5) * (2.0 / res)
    zz, yy = np.meshgrid(z, c, indexing="ij")
    side = zz * dA / (math.pi * (yy * yy + zz * zz + 1.0) ** 2)
    return top, side


def _exact_cells(res):
    h = res // 2
    e = np.linspace(-1.0, 1.0, res + 1)
    ez = np.linspace(0.0, 1.0, h + 1)
    # top cells, facing down at z = 1 (front towards the origin)
    y0, x0 = np.meshgrid(e[:-1], e[:-1], indexing="ij")
    y1, x1 = np.meshgrid(e[1:], e[1:], indexing="ij")
    one = np.ones_like(x0)
    top = np.stack([np.stack([x0, y0, one], -1), np.stack([x0, y1, one], -1),
                    np.stack([x1, y1, one], -1), np.stack([x1, y0, one], -1)], axis=2)
    z0, ya = np.meshgrid(ez[:-1], e[:-1], indexing="ij")
    z1, yb = np.meshgrid(ez[1:], e[1:], indexing="ij")
    one = np.ones_like(z0)
    side = np.stack([np.stack([one, ya, z0], -1), np.stack([one, yb, z0], -1),
                     np.stack([one, yb, z1], -1), np.stack([one, ya, z1], -1)], axis=2)
    polys = np.concatenate([top.reshape(-1, 4, 3), side.reshape(-1, 4, 3)])
    F = _ff.polygon_form_factors(np.zeros((1, 3)), [[0.0, 0.0, 1.0]], polys, two_sided=True)[0]
    return F[:res * res].reshape(res, res), F[res * res:].reshape(h, res)


def cell_weights(res, exact=False):
    """Delta factors of all ``3 res^2`` cells, flat in the module's cell order."""
    top, side = delta_form_factors(res, exact)
    return np.concatenate([top.ravel()] + [side.ravel()] * 4)


def _local_points(res):
    """Cell centres on the unit hemicube, local frame, (3 res^2, 3)."""
    h = res // 2
    c = _centres(res)
    y, x = np.meshgrid(c, c, indexing="ij")
    top = np.stack([x, y, np.ones_like(x)], -1).reshape(-1, 3)
    z = (np.arange(h) + 0.5) * (2.0 / res)
    zz, yy = np.meshgrid(z, c, indexing="ij")
    px = np.stack([np.ones_like(zz), yy, zz], -1).reshape(-1, 3)       # +x face
    sides = []
    for k in range(4):                        # +x, +y, -x, -y: rotate about z
        ca, sa = round(math.cos(k * math.pi / 2)), round(math.sin(k * math.pi / 2))
        sides.append(np.c_[ca * px[:, 0] - sa * px[:, 1], sa * px[:, 0] + ca * px[:, 1], px[:, 2]])
    return np.concatenate([top] + sides)


def cell_directions(res, normal, up=None):
    """Unit world directions through every cell's centre, (3 res^2, 3).

    Parameters
    ----------
    res : int
        Even resolution of the top face.
    normal : array_like, (3,)
        Receiver normal (the hemicube's +z).
    up : array_like, (3,), optional
        A direction not parallel to ``normal`` that fixes the local y axis
        (its part orthogonal to the normal); default: `tangent_frames`.
    """
    res = int(res)
    if res < 2 or res % 2:
        raise ValueError("res must be an even integer >= 2")
    n = np.asarray(normal, dtype=np.float64).reshape(3)
    n = n / np.linalg.norm(n)
    if up is None:
        t, b = tangent_frames(n[None])
        t, b = t[0], b[0]
    else:
        b = np.asarray(up, dtype=np.float64).reshape(3)
        b = b - (b @ n) * n
        b /= np.linalg.norm(b)
        t = np.cross(b, n)
    loc = _local_points(res)
    loc /= np.linalg.norm(loc, axis=1, keepdims=True)
    return frame_directions(loc, t[None], b[None], n[None])[0]


def hemicube_form_factors(point, normal, cast_fn, res, n_items=None, offset=0.0,
                          exact=False, up=None):
    """Form factors from one receiver to every item, by an item buffer.

    Parameters
    ----------
    point, normal : array_like, (3,)
        Receiver and its normal.
    cast_fn : callable
        ``cast_fn(origins (R, 3), dirs (R, 3)) -> ids (R,)`` int, the item
        each ray hits first, -1 for a miss (the caller's ray caster: the
        visibility module's BVH, or anything else).
    res : int
        Even hemicube resolution; ``3 res^2`` rays.
    n_items : int, optional
        Length of the result (default: largest id + 1).
    offset : float
        Ray origins are moved by ``offset`` along the normal (self-hit bias).
    exact : bool
        Use exact cell factors (see `delta_form_factors`).
    up : array_like, (3,), optional
        See `cell_directions`.

    Returns
    -------
    ndarray of float64, (n_items,)
        Sum of the delta factors of the cells that see each item.
    """
    p = np.asarray(point, dtype=np.float64).reshape(3)
    n = np.asarray(normal, dtype=np.float64).reshape(3)
    n = n / np.linalg.norm(n)
    dirs = cell_directions(res, n, up)
    w = cell_weights(res, exact)
    origins = np.broadcast_to(p + offset * n, dirs.shape).copy()
    ids = np.asarray(cast_fn(origins, dirs)).astype(np.int64).reshape(-1)
    if ids.shape[0] != dirs.shape[0]:
        raise ValueError("cast_fn must return one id per ray")
    hit = ids >= 0
    size = int(n_items) if n_items is not None else (int(ids.max()) + 1 if hit.any() else 0)
    if hit.any() and ids[hit].max() >= size:
        raise ValueError("an id is >= n_items")
    return np.bincount(ids[hit], weights=w[hit], minlength=size).astype(np.float64)


def receiver_rows(points, normals, tracer, items, n_items, res=32, exact=True,
                  offset=1e-6, rays_per_batch=1 << 18, shares=False):
    """Hemicube form factors from many receivers to every item, by ray casting.

    Each receiver's hemicube (``3 res^2`` cells, its frame from
    :func:`.vectors.tangent_frames`) is cast through ``tracer`` in batches;
    the item each cell's ray hits first gets the cell's delta factor.

    Parameters
    ----------
    points, normals : (R, 3) float64
        Receivers and their unit normals.
    tracer : visibility.Tracer
        Closest hits (``tracer.intersect``).
    items : callable
        ``items(origins, dirs, t, tri) -> (r,) int64``: the item a ray hit
        (-1: none, e.g. the back of a surface or a triangle without an item).
    n_items : int
    res : int
        Even hemicube resolution.
    exact : bool
        Exact cell factors (see :func:`delta_form_factors`): a receiver's row
        sums to 1 when everything around it is an item.
    offset : float
        Ray origins are moved this far along the normal (scene units).
    shares : bool
        Also return where the rest of each hemicube went.

    Returns
    -------
    ndarray of float64, (R, n_items)
        With ``shares``: ``(rows, shares)``, ``shares`` (R, 3) the factor of the
        cells whose ray met nothing (*world*), a surface that is no item and not
        baked (``items.tri_face`` < 0) or left to others (``items.tri_other``: an
        emitter) (*other*), and a baked surface that is no item (its back, a map
        vertex without element: *lost*).
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    N = np.asarray(normals, np.float64).reshape(-1, 3)
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    R, M = len(P), int(n_items)
    out = np.zeros((R, M))
    where = np.zeros((R, 3))
    if not R or not M:
        return (out, where) if shares else out
    tri_face = getattr(items, "tri_face", None)
    loc = _local_points(int(res))
    loc /= np.linalg.norm(loc, axis=1, keepdims=True)         # (C, 3)
    w = cell_weights(int(res), exact)
    C = len(w)
    T, B = tangent_frames(N)
    step = max(1, int(rays_per_batch) // C)
    for r0 in range(0, R, step):
        r1 = min(R, r0 + step)
        D = frame_directions(loc, T[r0:r1], B[r0:r1], N[r0:r1]).reshape(-1, 3)
        O = np.repeat(P[r0:r1] + offset * N[r0:r1], C, axis=0)
        t, tri, _, _ = tracer.intersect(O, D)
        ids = np.full(len(D), -1, np.int64)
        hit = tri >= 0
        if hit.any():
            ids[hit] = np.asarray(items(O[hit], D[hit], t[hit], tri[hit]), np.int64)
        ok = ids >= 0
        row = np.repeat(np.arange(r1 - r0), C)
        ww = np.tile(w, r1 - r0)
        out[r0:r1] = np.bincount(row[ok] * M + ids[ok], weights=ww[ok],
                                 minlength=(r1 - r0) * M).reshape(r1 - r0, M)
        if shares:
            kind = np.where(hit, 2, 0)                   # 0 world, 1 other, 2 lost
            if tri_face is not None:
                kind[hit & (tri_face[np.maximum(tri, 0)] < 0)] = 1
            other = getattr(items, "tri_other", None)
            if other is not None:
                kind[hit & other[np.maximum(tri, 0)]] = 1
            rest = ~ok
            where[r0:r1] = np.bincount(row[rest] * 3 + kind[rest], weights=ww[rest],
                                       minlength=(r1 - r0) * 3).reshape(r1 - r0, 3)
    return (out, where) if shares else out
