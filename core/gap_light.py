"""Light emitted into closed gaps that leaves them through their openings (the
back of a light panel mounted just below a ceiling): :func:`gap_light`.

Nothing here imports Blender.
"""
from __future__ import annotations

import numpy as np

from . import map_points

from . import packed_keys
from . import views as views_mod
from .cover import BURIAL_RAYS, HIDDEN_POINT, RECEIVERS, hidden_fraction
from .emitter_samples import sobol_2d
from .visibility import CAST_REL, offset_points

__all__ = ["gap_light", "GAP_SAMPLES", "GAP_MIN", "GAP_BUDGET", "GAP_BOUNCE_RAYS"]


#: Samples (point and direction) per emitter cell side for :func:`gap_light` (at most,
#: at least :data:`GAP_MIN`; fewer where there are many cells: :data:`GAP_BUDGET` in all).
GAP_SAMPLES = 1024
GAP_MIN = 64
GAP_BUDGET = 1 << 21
#: Rays a sample reflects in the gap (each with its share of the power).
GAP_BOUNCE_RAYS = 8


def _cosine_dirs(uv, N):
    """(n, 3) cosine-distributed directions about unit normals ``N`` (n, 3) from
    ``uv`` (n, 2) in (0, 1)."""
    r, phi = np.sqrt(uv[:, 0]), 2 * np.pi * uv[:, 1]
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(1 - r * r, 0.0))], 1)
    a = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    a = np.cross(N, a)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(N, a)
    return local[:, :1] * a + local[:, 1:2] * b + local[:, 2:] * N


def _hit_points(O, D, t, tri, lit):
    """Of rays ``O + t D`` that hit triangles ``tri``: (mask of hits on the lit side of a
    baked triangle, hit points, the lit normals there)."""
    hit = tri >= 0
    lit_n = lit[np.maximum(tri, 0)]
    ok = hit & (np.einsum("ij,ij->i", lit_n, D) < 0) & (np.abs(lit_n).sum(axis=1) > 0)
    P = O + np.where(hit, t, 0.0)[:, None] * D
    return ok, P, lit_n


def gap_light(bi, tx, tracer, ft, lit, scale, area):
    """Light emitted into closed gaps that leaves them through their openings:
    ``(near (N,3), far (N,3), power (3,))``, the irradiance it gives the texels
    where it lands -- within one texel of where it left (``near``: the maps cannot
    show it, it is shot only) or farther (``far``: shown by the indirect pass
    through its elements) -- and the power of both.  Their reflection goes into
    ``radiance0`` (shot by the solve).

    A light panel mounted just below a ceiling emits from its back into the gap;
    the ceiling above it is covered (:data:`HIDDEN_POINT`), so its texels neither
    show nor shoot that light.  In a path tracer part of it leaves the gap: straight
    out at grazing angles, landing on the surface within millimetres of the
    opening (there, far under one texel, the map's points do not see it), and once
    reflected by the covered surface.  This follows that light: from every side of
    an emitter's cells whose burial rays mostly meet, within one texel, the lit
    side of a point that is covered itself (a *close-covered* side), up to :data:`GAP_SAMPLES` samples (a point on the
    cell, a cosine direction) carry ``pi L A / n`` each; a sample that lands,
    within one emitter texel, on the lit side of a surface point that is not
    covered gives that power there; one that lands on a covered point is
    reflected once (the point's albedo, :data:`GAP_BOUNCE_RAYS` cosine directions)
    and gives it where it lands on a point that is not covered (at any distance).  Light landing
    farther off is the direct pass's (its points see it).  The receiving texel is
    the hit's nearest map vertex (its donor where it looks out from inside
    geometry), ``E += Phi / A``; the light straight out of the gap lands within one
    texel, in a strip of about the gap's width that no map vertex samples, so it is
    not shown (interpolated, it would light a texel-wide halo).  Light that stays in the gap, or that escapes the scene, is lost, as
    in Cycles with a black world; light reflected more than once in the gap is
    left out (two-bounce walk).
    """
    N = len(tx)
    near, add = np.zeros((N, 3)), np.zeros((N, 3))
    power = np.zeros(3)
    Le = bi.tri_emission[tx.tri]
    em = np.flatnonzero((Le.max(axis=1) > 0) & (area > 0))
    if tracer is None or not len(em):
        return near, add, power
    h = np.asarray(bi.views.texel_size, np.float64)
    # close-covered sides: most burial rays of the cell's map vertex meet, within
    # one texel, the lit side of a point that is covered itself (a ceiling above
    # the panel; not the walls beside a room's emissive corner)
    cells, signs = [], []
    uv8 = sobol_2d(1, 1 + BURIAL_RAYS)
    for sign in (1.0, -1.0):
        Nn = tx.normals[em] * sign
        D = _cosine_dirs(np.tile(uv8, (len(em), 1)), np.repeat(Nn, BURIAL_RAYS, axis=0))
        O = np.repeat(offset_points(tx.points[em], Nn, scale, CAST_REL), BURIAL_RAYS, axis=0)
        t, tri, _, _ = tracer.intersect(O, D)
        close = t < np.repeat(h[tx.face[em]], BURIAL_RAYS)
        maybe = close.reshape(len(em), -1).mean(axis=1) > 0.5
        close &= np.repeat(maybe, BURIAL_RAYS)
        ok, H, Hn = _hit_points(O, D, t, tri, lit)
        ok &= close
        cov = np.zeros(len(t), bool)
        if ok.any():
            cov[ok] = hidden_fraction(H[ok], Hn[ok], tracer, lit, scale) > HIDDEN_POINT
        side = cov.reshape(len(em), -1).mean(axis=1) > 0.5
        cells.append(em[side])
        signs.append(np.full(int(side.sum()), sign))
    cells, signs = np.concatenate(cells), np.concatenate(signs)
    if not len(cells):
        return near, add, power
    S = int(np.clip(GAP_BUDGET // len(cells), GAP_MIN, GAP_SAMPLES))
    S = 1 << int(np.log2(S))
    pos = sobol_2d(1, 1 + S) - 0.5                          # offsets in the cell
    rng = np.random.default_rng(15)
    dirs = sobol_2d(1, 1 + S, shift=np.array([[0x9E3779B9, 0x7F4A7C15]], np.uint32))[0]
    dirs = dirs[rng.permutation(S)]
    uv2 = sobol_2d(1, 1 + S * GAP_BOUNCE_RAYS)[rng.permutation(S * GAP_BOUNCE_RAYS)]
    uv2 = uv2.reshape(S, GAP_BOUNCE_RAYS, 2)
    keys = tx.keys
    donor_of = np.arange(N)
    if tx.donors is not None:
        donor_of[tx.donors[0]] = tx.donors[1]
    step = max(1, RECEIVERS // (S * GAP_BOUNCE_RAYS))
    for a in range(0, len(cells), step):
        cs, sg = cells[a:a + step], signs[a:a + step]
        owner = np.repeat(np.arange(len(cs)), S)
        q = np.stack([tx.i[cs], tx.j[cs]], 1).astype(np.float64)[:, None] + pos[None]
        tri, bary = map_points.locate(bi, ft, np.repeat(tx.face[cs], S), q.reshape(-1, 2))
        on = tri >= 0
        n_on = np.bincount(owner[on], minlength=len(cs))
        owner, tri, bary = owner[on], tri[on], bary[on]
        P, Ng = map_points.geometry(bi, tri, bary)
        # the side: the cell's baked normal times its sign (geometry() follows the view)
        Ns = Ng * np.sign(np.einsum("ij,ij->i", Ng, tx.normals[cs][owner]))[:, None] \
            * sg[owner][:, None]
        phi = np.pi * bi.tri_emission[tri] * (area[cs] / np.maximum(n_on, 1))[owner][:, None]
        D = _cosine_dirs(np.tile(dirs, (len(cs), 1))[on], Ns)
        O = offset_points(P, Ns, scale, CAST_REL)
        t, ht, u, v = tracer.intersect(O, D)
        ok, H, Hn = _hit_points(O, D, t, ht, lit)
        covered = np.zeros(len(ht), bool)
        if ok.any():
            covered[ok] = hidden_fraction(H[ok], Hn[ok], tracer, lit, scale) > HIDDEN_POINT
        reach = h[tx.face[cs]][owner]
        first = ok & ~covered & (t < reach)                 # out of the gap, near it
        _deposit(bi, tx, keys, donor_of, near, power, H[first], ht[first], phi[first])
        bounce = np.flatnonzero(ok & covered)
        if len(bounce):                                      # reflected once in the gap
            M = GAP_BOUNCE_RAYS
            rho = np.clip(bi.tri_albedo[ht[bounce]], 0.0, 1.0)
            k = np.tile(np.arange(S), len(cs))[on][bounce]   # each sample's M directions
            D2 = _cosine_dirs(uv2[k].reshape(-1, 2), np.repeat(Hn[bounce], M, axis=0))
            O2 = np.repeat(offset_points(H[bounce], Hn[bounce], scale, CAST_REL), M, axis=0)
            t2, ht2, _, _ = tracer.intersect(O2, D2)
            ok2, H2, Hn2 = _hit_points(O2, D2, t2, ht2, lit)
            if ok2.any():
                cov2 = hidden_fraction(H2[ok2], Hn2[ok2], tracer, lit, scale) > HIDDEN_POINT
                out = np.flatnonzero(ok2)[~cov2]
                _deposit(bi, tx, keys, donor_of, add, power, H2[out], ht2[out],
                         np.repeat(rho * phi[bounce] / M, M, axis=0)[out])
    return near, add, power


def _deposit(bi, tx, keys, donor_of, add, power, P, tri, phi):
    """Give power ``phi`` (k, 3) arriving at points ``P`` on triangles ``tri`` to the
    nearest map vertex of their face (its donor where it has one) as irradiance
    ``phi / A`` (into ``add``); ``power`` sums what was given."""
    if not len(P):
        return
    f = bi.tri_face[tri]
    good = f >= 0
    st = views_mod.project(P[good], f[good], bi.views)
    ij = np.rint(st).astype(np.int64)
    at = np.full(len(P), -1, np.int64)
    inside = (ij >= 0).all(axis=1)
    k = np.flatnonzero(good)[inside]
    at[k] = packed_keys.find_keys(keys, packed_keys.texel_keys(f[good][inside], ij[inside, 0],
                                                         ij[inside, 1]))
    ok = at >= 0
    r = donor_of[at[ok]]
    keep = tx.area[r] > 0
    r, ph = r[keep], phi[ok][keep]
    np.add.at(add, r, ph / tx.area[r][:, None])
    power += ph.sum(axis=0)
