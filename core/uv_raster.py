"""Vectorized triangle rasterization in texel (pixel) space.

Used to find which atlas texels -- i.e. which map vertices -- a face's
projected triangles cover, and by the tests to check that charts never
overlap.

Conventions
-----------
Coordinates are in *pixel units* of one atlas page: texel ``(x, y)`` is the
unit square ``[x, x+1] x [y, y+1]`` and its centre is ``(x + 0.5, y + 0.5)``.
Images are indexed ``image[y, x]`` with row ``y`` growing with the V
coordinate (row 0 is ``v = 0``, the bottom row, as in Blender's
``Image.pixels``).

Coverage rule: a texel is selected when the axis-aligned square of half-size
``h`` centred at its centre meets the *closed* triangle (a tolerance of
``1e-9`` texel absorbs rounding).  ``h = 0`` is ordinary centre sampling
(boundary included), ``h = 0.5`` is conservative rasterization (any part of
the texel touched, boundary contact included), ``h = 1`` gives the bilinear
support (every texel whose value bilinear filtering may read for some point
of the triangle, plus those exactly one texel away).

The work is batched: triangles are grouped by bounding-box size class, each
batch tests all texels of its (padded) bounding boxes at once; no Python loop
runs over pixels.
"""

import numpy as np

__all__ = ["texel_hits", "rasterize", "coverage"]

_EPS = 1e-9          # tolerance of the closed inside test, in texels
_BUDGET = 1 << 22    # texel tests per batch (memory ~ 10 arrays of this size)


def _half(conservative, halfwidth):
    if halfwidth is not None:
        h = float(halfwidth)
        if h < 0:
            raise ValueError("halfwidth must be >= 0")
        return h
    return 0.5 if conservative else 0.0


def texel_hits(uv_tris, width, height, conservative=False, halfwidth=None, window=None):
    """Texels selected by each triangle, as sparse (triangle, y, x) triples.

    Parameters
    ----------
    uv_tris : (T, 3, 2) float array
        Triangle vertices in pixel units (``uv * (width, height)``).
    width, height : int
        Image size in texels; texels outside it are dropped.
    window : (T, 4) int array, optional
        Per triangle, the texels it may select: ``x0 <= x < x1``,
        ``y0 <= y < y1`` as ``(x0, y0, x1, y1)``, inside the image (the
        triangles of many faces' maps rasterized at once, each in its own grid).
    conservative : bool
        False: texel centres inside the closed triangle.  True: texels any
        part of which touches the triangle.
    halfwidth : float, optional
        Overrides ``conservative``: half-size of the square tested around
        each texel centre (0 = centre, 0.5 = conservative, 1 = bilinear
        support).

    Returns
    -------
    tri, y, x : (K,) int64 arrays
        One entry per (triangle, texel) pair selected.  Sorted by triangle,
        then row, then column.
    """
    h = _half(conservative, halfwidth)
    tris = np.asarray(uv_tris, dtype=np.float64).reshape(-1, 3, 2)
    width, height = int(width), int(height)
    empty = np.zeros(0, np.int64)
    if len(tris) == 0 or width <= 0 or height <= 0:
        return empty, empty.copy(), empty.copy()
    if window is None:
        window = np.array([[0, 0, width, height]], np.int64)
    window = np.asarray(window, np.int64).reshape(-1, 4)
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    # Orient counter-clockwise so that "inside" is E >= 0 for every edge.
    area2 = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
             - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    flip = area2 < 0
    b2 = np.where(flip[:, None], c, b)
    c2 = np.where(flip[:, None], b, c)
    p0 = a
    p1 = b2
    p2 = c2
    # Edge i runs from q_i to q_{i+1}; E_i(p) = A_i*px + B_i*py + C_i with
    # (A, B) the inward normal.
    q = np.stack([p0, p1, p2], axis=1)            # (T,3,2)
    qn = np.roll(q, -1, axis=1)
    A = -(qn[..., 1] - q[..., 1])                 # (T,3)
    B = qn[..., 0] - q[..., 0]
    C = -(A * q[..., 0] + B * q[..., 1])
    # E over the square is maximal at E(centre) + h (|A| + |B|); the
    # tolerance scales with the edge length so it is a distance in texels.
    L = np.hypot(A, B)
    C = C + h * (np.abs(A) + np.abs(B)) + _EPS * np.maximum(L, 1e-300)

    lo = tris.min(axis=1)                          # (T,2)
    hi = tris.max(axis=1)
    # texel centre x+0.5 is within [lo-h-eps, hi+h+eps]
    x0 = np.ceil(lo[:, 0] - h - _EPS - 0.5).astype(np.int64)
    x1 = np.floor(hi[:, 0] + h + _EPS - 0.5).astype(np.int64)
    y0 = np.ceil(lo[:, 1] - h - _EPS - 0.5).astype(np.int64)
    y1 = np.floor(hi[:, 1] + h + _EPS - 0.5).astype(np.int64)
    x0 = np.maximum(x0, np.maximum(window[:, 0], 0))
    y0 = np.maximum(y0, np.maximum(window[:, 1], 0))
    x1 = np.minimum(x1, np.minimum(window[:, 2], width) - 1)
    y1 = np.minimum(y1, np.minimum(window[:, 3], height) - 1)
    bw = x1 - x0 + 1
    bh = y1 - y0 + 1
    live = np.flatnonzero((bw > 0) & (bh > 0) & np.isfinite(tris).all(axis=(1, 2)))
    if len(live) == 0:
        return empty, empty.copy(), empty.copy()

    # Size classes: next power of two of each bbox side.
    cw = np.ceil(np.log2(bw[live])).astype(np.int64)
    ch = np.ceil(np.log2(bh[live])).astype(np.int64)
    key = cw * 64 + ch
    order = np.argsort(key, kind="stable")
    live = live[order]
    key = key[order]
    bounds = np.flatnonzero(np.diff(key)) + 1
    out_t, out_y, out_x = [], [], []
    for grp in np.split(live, bounds):
        gw = int(bw[grp].max())
        gh = int(bh[grp].max())
        per = gw * gh
        if per <= _BUDGET:
            n = max(1, _BUDGET // per)
            for s in range(0, len(grp), n):
                _batch(grp[s:s + n], 0, gh, gw, x0, y0, x1, y1, A, B, C,
                       out_t, out_y, out_x)
        else:  # huge triangles: one at a time, in row strips
            rows = max(1, _BUDGET // gw)
            for t in grp:
                t1 = np.array([t])
                ht = int(bh[t])
                for r in range(0, ht, rows):
                    _batch(t1, r, min(rows, ht - r), int(bw[t]), x0, y0, x1,
                           y1, A, B, C, out_t, out_y, out_x)
    if not out_t:
        return empty, empty.copy(), empty.copy()
    t = np.concatenate(out_t)
    y = np.concatenate(out_y)
    x = np.concatenate(out_x)
    o = np.lexsort((x, y, t))
    return t[o], y[o], x[o]


def _batch(idx, row0, gh, gw, x0, y0, x1, y1, A, B, C, out_t, out_y, out_x):
    """Test a (len(idx), gh, gw) block of texels (rows row0.. of each bbox)."""
    ys = y0[idx, None, None] + row0 + np.arange(gh)[None, :, None]   # (n,gh,1)
    xs = x0[idx, None, None] + np.arange(gw)[None, None, :]          # (n,1,gw)
    inside = (ys <= y1[idx, None, None]) & (xs <= x1[idx, None, None])
    cx = xs + 0.5
    cy = ys + 0.5
    for e in range(3):
        inside &= (A[idx, e, None, None] * cx + B[idx, e, None, None] * cy
                   + C[idx, e, None, None]) >= 0.0
    k, j, i = np.nonzero(inside)
    out_t.append(idx[k])
    out_y.append(ys[k, j, 0])
    out_x.append(xs[k, 0, i])


def rasterize(uv_tris, width, height, ids=None, conservative=False,
              halfwidth=None):
    """Id image of triangles drawn in texel space.

    Parameters
    ----------
    uv_tris : (T, 3, 2) float array
        Triangle vertices in pixel units.
    width, height : int
        Image size in texels.
    ids : (T,) int array, optional
        Value written for each triangle (default: the triangle index).
        Should be >= 0; -1 marks empty texels.
    conservative, halfwidth
        Coverage rule, see :func:`texel_hits`.

    Returns
    -------
    (height, width) int64 array
        The id of the covering triangle, -1 where none.  Where several
        triangles select a texel, the one latest in ``uv_tris`` wins.
    """
    t, y, x = texel_hits(uv_tris, width, height, conservative, halfwidth)
    img = np.full((int(height), int(width)), -1, dtype=np.int64)
    if len(t) == 0:
        return img
    ids = np.arange(len(uv_tris), dtype=np.int64) if ids is None \
        else np.asarray(ids, dtype=np.int64).reshape(-1)
    lin = y * int(width) + x
    o = np.lexsort((-t, lin))                 # per texel, latest triangle first
    lin, t = lin[o], t[o]
    first = np.ones(len(lin), bool)
    first[1:] = lin[1:] != lin[:-1]
    img.reshape(-1)[lin[first]] = ids[t[first]]
    return img


def coverage(uv_tris, width, height, ids=None, conservative=False,
             halfwidth=None):
    """How many triangles (or distinct ids) select each texel.

    Parameters
    ----------
    uv_tris : (T, 3, 2) float array
        Triangle vertices in pixel units.
    width, height : int
        Image size in texels.
    ids : (T,) int array, optional
        Group label of each triangle (e.g. its face).  When given, the count
        is the number of *distinct* ids selecting the texel, so triangles of
        one face sharing an edge count once and a value > 1 means texels
        claimed by two different faces (an overlap).
    conservative, halfwidth
        Coverage rule, see :func:`texel_hits`.

    Returns
    -------
    (height, width) int64 array of counts.
    """
    t, y, x = texel_hits(uv_tris, width, height, conservative, halfwidth)
    n = int(width) * int(height)
    lin = y * int(width) + x
    if ids is not None and len(t):
        _, lab = np.unique(np.asarray(ids).reshape(-1)[t], return_inverse=True)
        nlab = int(lab.max()) + 1
        lin = np.unique(lin * nlab + lab.reshape(-1)) // nlab
    cnt = np.bincount(lin, minlength=n) if len(lin) else np.zeros(n, np.int64)
    return cnt.astype(np.int64).reshape(int(height), int(width))
