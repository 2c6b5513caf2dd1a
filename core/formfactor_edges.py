"""The edge sums of `formfactor`'s kernel, whole and clipped to the tangent plane.

Every function works in the receivers' local (T, B, N) frames: ``X, Y, Z`` are
lists of K arrays, the polygon's vertices relative to each receiver (one
entry per receiver x polygon pair), and returns, per pair, the sum over the
boundary of ``gamma * c_z / |c|`` (``c = a x b`` of an edge's end points,
``gamma`` the angle between them).  The factor is ``-1/(2 pi)`` times it.

* `edge_sum`: the unclipped polygon, into preallocated slab buffers;
* `clip_sum_planar`: the part above the tangent plane of a planar polygon
  (clip points on one line: the azimuth form);
* `clip_sum_general`: the same for any polygon (Sutherland-Hodgman pairing).

Nothing here imports Blender.
"""
import numpy as np

__all__ = ["edge_sum", "clip_sum_planar", "clip_sum_general"]

_TINY = 1e-300


def edge_sum(X, Y, Z, K, w):
    """Unclipped edge sum, sum_k gamma_k (c_k)_z / |c_k|, in local frames.

    ``X, Y, Z`` are lists of K (n, m) arrays: the vertices relative to the
    receiver in its (T, B, N) frame.  Result in ``w.acc``; ``w.zmin`` and
    ``w.zmax`` get the extreme heights above the tangent plane.
    """
    mul, sub, add = np.multiply, np.subtract, np.add
    cx, cy, cz, s, dt, g, t, acc = w.cx, w.cy, w.cz, w.s, w.dt, w.g, w.t, w.acc
    np.minimum(Z[0], Z[1], out=w.zmin)
    np.maximum(Z[0], Z[1], out=w.zmax)
    for k in range(K):
        j = k + 1 if k + 1 < K else 0
        ax, ay, az = X[k], Y[k], Z[k]
        bx, by, bz = X[j], Y[j], Z[j]
        if k > 1:
            np.minimum(w.zmin, az, out=w.zmin)
            np.maximum(w.zmax, az, out=w.zmax)
        # c = a x b
        mul(ay, bz, out=cx); mul(az, by, out=t); sub(cx, t, out=cx)
        mul(az, bx, out=cy); mul(ax, bz, out=t); sub(cy, t, out=cy)
        mul(ax, by, out=cz); mul(ay, bx, out=t); sub(cz, t, out=cz)
        # |c|
        mul(cx, cx, out=s); mul(cy, cy, out=t); add(s, t, out=s)
        mul(cz, cz, out=t); add(s, t, out=s); np.sqrt(s, out=s)
        # a . b
        mul(ax, bx, out=dt); mul(ay, by, out=t); add(dt, t, out=dt)
        mul(az, bz, out=t); add(dt, t, out=dt)
        # gamma * c_z / |c|   (|c| = 0 gives c_z = 0: no NaN, contribution 0)
        np.arctan2(s, dt, out=g)
        add(s, _TINY, out=s)
        mul(g, cz, out=g)
        if k:
            np.divide(g, s, out=g)
            add(acc, g, out=acc)
        else:
            np.divide(g, s, out=acc)
    return acc


def _clip_common(X, Y, Z):
    """Shared set-up of the clipped sums: above flags (bool, float), |R|^2."""
    ins = [np.greater_equal(z, 0.0) for z in Z]
    insf = [i.astype(np.float64) for i in ins]
    rr = [x * x + y * y + z * z for x, y, z in zip(X, Y, Z)]
    return ins, insf, rr


def _clipped_edge(k, j, X, Y, Z, ins, insf, rr, b):
    """Term of edge k -> j clipped to z >= 0; also its crossing point.

    Edge k runs from ``S = a + ts e`` to ``E = a + te e`` (``e = b - a``):
    ``ts = 0`` if a is above the plane, else the crossing parameter t;
    ``te = 1`` if b is above, else t; t = 0 where the edge does not cross (an
    edge wholly below collapses to a point).  S and E lie on the segment, so
    ``S x E = (te - ts) (a x b)``: the clipped edge keeps the full edge's
    cross-product direction, and ``S . E = |a|^2 + (ts + te) a.e +
    ts te |e|^2``.  Results: ``b.g`` (the term), ``b.qx, b.qy`` (the point
    a + t e, on the plane where the edge crosses).
    """
    mul, add, sub = np.multiply, np.add, np.subtract
    ax, ay, az = X[k], Y[k], Z[k]
    bx, by, bz = X[j], Y[j], Z[j]
    t, ts, te, u = b.t, b.ts, b.te, b.u
    cx, cy, cz, s, dt, ae, ee, se, g = b.cx, b.cy, b.cz, b.s, b.dt, b.ae, b.ee, b.se, b.g
    # t = az / (az - bz) where the edge crosses (fmax / fmin turn the 0/0 and
    # x/0 of the others into numbers, then they are zeroed)
    np.not_equal(ins[k], ins[j], out=b.cross)
    sub(az, bz, out=u)
    np.divide(az, u, out=t)
    np.fmax(t, 0.0, out=t); np.fmin(t, 1.0, out=t)
    mul(t, b.cross, out=t)
    sub(1.0, insf[k], out=ts); mul(ts, t, out=ts)
    sub(1.0, t, out=te); mul(te, insf[j], out=te); add(te, t, out=te)
    # c = a x b, |c|, a . b
    mul(ay, bz, out=cx); mul(az, by, out=u); sub(cx, u, out=cx)
    mul(az, bx, out=cy); mul(ax, bz, out=u); sub(cy, u, out=cy)
    mul(ax, by, out=cz); mul(ay, bx, out=u); sub(cz, u, out=cz)
    mul(cx, cx, out=s); mul(cy, cy, out=u); add(s, u, out=s)
    mul(cz, cz, out=u); add(s, u, out=s); np.sqrt(s, out=s)
    mul(ax, bx, out=dt); mul(ay, by, out=u); add(dt, u, out=dt)
    mul(az, bz, out=u); add(dt, u, out=dt)
    sub(dt, rr[k], out=ae)                                  # a . e
    add(rr[j], rr[k], out=ee); sub(ee, dt, out=ee); sub(ee, dt, out=ee)   # |e|^2
    add(ts, te, out=u); mul(u, ae, out=se); add(se, rr[k], out=se)
    mul(ts, te, out=u); mul(u, ee, out=u); add(se, u, out=se)
    # gamma(S, E) * c_z / |c| with |S x E| = (te - ts) |c|
    sub(te, ts, out=u); mul(u, s, out=u)
    np.arctan2(u, se, out=g)
    add(s, _TINY, out=s); mul(g, cz, out=g); np.divide(g, s, out=g)
    # the crossing point
    sub(bx, ax, out=b.qx); mul(b.qx, t, out=b.qx); add(b.qx, ax, out=b.qx)
    sub(by, ay, out=b.qy); mul(b.qy, t, out=b.qy); add(b.qy, ay, out=b.qy)


class _ClipBuf:
    """Scratch arrays of `_clipped_edge` for P pairs."""

    def __init__(self, n):
        for name in ("t", "ts", "te", "u", "v", "cx", "cy", "cz", "s", "dt", "ae", "ee",
                     "se", "g", "qx", "qy"):
            setattr(self, name, np.empty(n))
        self.cross = np.empty(n, dtype=bool)


@np.errstate(divide="ignore", invalid="ignore")
def clip_sum_planar(X, Y, Z, ex, ey, K):
    """Clipped edge sum for planar polygons (clip points on one line).

    Parameters
    ----------
    X, Y, Z : list of K ndarrays, (P,)
        Vertices in the receivers' local frames.
    ex, ey : ndarray, (P,)
        Local x, y of the emitter's normal (any scale), signed so that
        ``w = (ex, ey, 0)`` has ``w . X > 0`` on the clip line.  ``w`` is the
        normal's projection on the tangent plane, so ``w . X`` is the same
        for every point of the clip line (the receiver's distance to the
        emitter's plane); the azimuth ``phi = atan2((w x X)_z, w . X)`` has no
        branch cut there, and the clip segments exit -> entry add up to
        ``sum(phi(entries)) - sum(phi(exits))`` however they pair.

    Returns
    -------
    ndarray, (P,)
        Sum over the clipped boundary of gamma * c_z / |c|.
    """
    n = X[0].shape[0]
    ins, insf, rr = _clip_common(X, Y, Z)
    b = _ClipBuf(n)
    acc = np.zeros(n)
    mul, add, sub = np.multiply, np.add, np.subtract
    for k in range(K):
        j = k + 1 if k + 1 < K else 0
        _clipped_edge(k, j, X, Y, Z, ins, insf, rr, b)
        add(acc, b.g, out=acc)
        u, v, g = b.u, b.v, b.g
        mul(ex, b.qx, out=u); mul(ey, b.qy, out=v); add(u, v, out=u)      # w . q
        mul(ex, b.qy, out=v); mul(ey, b.qx, out=g); sub(v, g, out=v)      # (w x q)_z
        np.arctan2(v, u, out=g)
        sub(insf[j], insf[k], out=u)                   # +1 entry, -1 exit, 0 else
        mul(g, u, out=g)
        add(acc, g, out=acc)
    return acc


@np.errstate(divide="ignore", invalid="ignore")
def clip_sum_general(X, Y, Z, K):
    """Clipped edge sum for any polygon (planar or not).

    As in Sutherland-Hodgman, each entry point is joined to the last exit
    point before it (cyclically) by a segment in the tangent plane, whose
    term is the signed angle between the two points about the normal.  Two
    laps over the edges: the first finds each polygon's last exit point.

    Parameters
    ----------
    X, Y, Z : list of K ndarrays, (P,)

    Returns
    -------
    ndarray, (P,)
    """
    n = X[0].shape[0]
    ins, insf, rr = _clip_common(X, Y, Z)
    b = _ClipBuf(n)
    mul, add, sub = np.multiply, np.add, np.subtract
    # lap 1: the last exit point p of each polygon
    px, py = np.zeros(n), np.zeros(n)
    ex_f = [insf[k] * (1.0 - insf[k + 1 if k + 1 < K else 0]) for k in range(K)]
    en_f = [(1.0 - insf[k]) * insf[k + 1 if k + 1 < K else 0] for k in range(K)]
    for k in range(K):
        j = k + 1 if k + 1 < K else 0
        t = np.divide(Z[k], Z[k] - Z[j])
        np.fmax(t, 0.0, out=t); np.fmin(t, 1.0, out=t)
        px += ((X[j] - X[k]) * t + X[k] - px) * ex_f[k]
        py += ((Y[j] - Y[k]) * t + Y[k] - py) * ex_f[k]
    # lap 2: the clipped edges, and the clip segments exit -> entry
    acc = np.zeros(n)
    for k in range(K):
        j = k + 1 if k + 1 < K else 0
        _clipped_edge(k, j, X, Y, Z, ins, insf, rr, b)
        add(acc, b.g, out=acc)
        u, cz, dt, g, qx, qy = b.u, b.cz, b.dt, b.g, b.qx, b.qy
        mul(px, qy, out=cz); mul(py, qx, out=u); sub(cz, u, out=cz)
        mul(px, qx, out=dt); mul(py, qy, out=u); add(dt, u, out=dt)
        np.arctan2(cz, dt, out=g)
        mul(g, en_f[k], out=g)
        add(acc, g, out=acc)
        sub(qx, px, out=u); mul(u, ex_f[k], out=u); add(px, u, out=px)
        sub(qy, py, out=u); mul(u, ex_f[k], out=u); add(py, u, out=py)
    return acc
