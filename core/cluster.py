"""Clustering of polygons into faces (the report's ``htfclust``, §4.1.1, §7.2).

Adjacent polygons whose normals differ by less than an angle ``w`` are grouped
into one *face*; every face later gets one projection map (see :mod:`.views`).
Vertices need not share indices: points closer than ``epsilon`` are welded
first.

Beyond the report's neighbour rule, two guarantees hold for every face (a
region grown by comparing neighbours only would drift, a sphere would become
one face):

* **bounded normals** -- every polygon's unit normal lies within
  ``min(w, 89.9°)`` of the face's area-weighted mean normal (its view normal);
* **projectable** -- the face's triangles, projected orthographically along
  the view normal, are all front-facing and do not overlap each other
  (checked on scan lines).

The stages: points are welded (:mod:`.weld`), faces are the connected
components of "adjacent and angle < w", then refined (:mod:`.cluster_refine`:
split to the normal bound, merge back, split overlapping faces, checked by
:mod:`.projection_overlap`); zero-area polygons join a neighbour. The
algorithm in full: ``docs/formats.md`` (Clustering). No Blender here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .cluster_refine import RefineContext, enforce, merge_pass
from .mesh_csr import (adjacent_polygon_pairs, area_vectors, as_points, bincount3, check_csr,
                       corner_topology, cross, fan_triangles)
from .vectors import unit_and_length
from .weld import connected_components, weld_vertices

__all__ = ["ClusterResult", "cluster_polygons", "cluster_triangles", "merge_small_faces",
           "MAX_BOUND_DEG"]

#: The normal bound is capped here so every face stays strictly front-facing.
MAX_BOUND_DEG = 89.9
_WIDE = 1.25               # faces straying beyond 1.25 x bound are binned
_DEGENERATE_REL = 1e-12    # |area|^2-scale threshold for zero-area polygons


@dataclass
class ClusterResult:
    """Faces found by :func:`cluster_polygons`.

    Attributes
    ----------
    face : (M,) int64
        Face index of every polygon, ``0 .. n_faces-1``, faces numbered in the
        order of their lowest polygon index (deterministic).
    n_faces : int
        Number of faces F.
    degenerate : (K,) int64
        Indices of zero-area polygons (area below 1e-12 of their squared
        size, fewer than 3 corners, or non-finite points). Each one joins the
        face of its lowest-indexed non-degenerate edge neighbour (same
        material with ``keep_materials``), transitively through other
        degenerate polygons; one without such a neighbour gets a face of its
        own (connected degenerate polygons share it). They carry no normal
        and are ignored by the normal bound and the overlap test.
    normal : (F,3) float64
        Area-weighted mean unit normal of each face, right-hand rule of the
        polygon winding (for counter-clockwise polygons it points to the side
        they are seen counter-clockwise from). Zero for faces made only of
        degenerate polygons. :mod:`.views` chooses the view side.
    area : (F,) float64
        Face area (world units squared).
    max_angle_deg : (F,) float64
        Largest angle between a polygon normal of the face and ``normal``
        (degrees); never above ``min(angle_deg, MAX_BOUND_DEG)`` (+1e-6).
    point_id : (P,) int64
        Canonical welded id of every point (:func:`weld_vertices`).
    poly_normal : (M,3) float64
        Unit normal of each polygon (zero rows for degenerate ones).
    poly_area : (M,) float64
        Area of each polygon.
    stats : dict
        Counters: ``rounds``, ``bound_splits``, ``overlap_splits``,
        ``merges``, ``fallback_faces`` (faces broken into single polygons by
        the safety net; expected 0).
    """

    face: np.ndarray
    n_faces: int
    degenerate: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    max_angle_deg: np.ndarray
    point_id: np.ndarray
    poly_normal: np.ndarray
    poly_area: np.ndarray
    stats: dict = field(default_factory=dict)

def cluster_triangles(points, triangles, angle_deg, epsilon, materials=None,
                      keep_materials=False):
    """:func:`cluster_polygons` for a triangle array ``(T,3)``."""
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    off = np.arange(0, 3 * tri.shape[0] + 1, 3, dtype=np.int64)
    return cluster_polygons(points, off, tri.ravel(), angle_deg, epsilon,
                            materials=materials, keep_materials=keep_materials)

def cluster_polygons(points, poly_offsets, poly_indices, angle_deg, epsilon,
                     materials=None, keep_materials=False):
    """Group adjacent, similarly oriented polygons into faces (``htfclust``).

    Parameters
    ----------
    points : (P,3) float
        Point positions (world units). Loose points are allowed.
    poly_offsets : (M+1,) int
        CSR offsets of the polygons into ``poly_indices``.
    poly_indices : (N,) int
        Point indices of the polygons' corners, in winding order.
    angle_deg : float
        The report's ``-w``: adjacent polygons whose normals differ by less
        than this many degrees may share a face; every polygon of a face lies
        within ``min(angle_deg, 89.9)`` degrees of the face's mean normal.
    epsilon : float
        The report's ``-e`` for clustering: weld distance (world units).
    materials : (M,) int, optional
        Material index per polygon.
    keep_materials : bool
        If true, polygons of different materials never share a face (the
        report groups across materials to save maps).

    Returns
    -------
    ClusterResult

    Notes
    -----
    A polygon whose winding is flipped relative to its neighbours has a
    normal about 180 degrees off; it becomes a face of its own (or of its
    flipped neighbours). Faces of one connected mesh can therefore have view
    normals on both sides of the surface: fix the winding first.
    """
    pts = as_points(points)
    off, idx = check_csr(poly_offsets, poly_indices, pts.shape[0])
    M = off.size - 1
    w = float(angle_deg)
    if not np.isfinite(w) or w < 0:
        raise ValueError(f"angle_deg must be finite and >= 0, got {angle_deg!r}")
    mat = None
    if materials is not None:
        mat = np.asarray(materials).astype(np.int64).ravel()
        if mat.size != M:
            raise ValueError(f"materials must have one entry per polygon ({M}), "
                             f"got {mat.size}")
    ctx, prep = _prepare(pts, off, idx, w, w, epsilon,
                         mat if keep_materials else None)
    stats, degenerate, pa, pb = ctx.stats, prep["degenerate"], prep["pa"], prep["pb"]
    nd, Mn, sa, sb = prep["nd"], prep["Mn"], ctx.sa, ctx.sb
    av, pnormal, parea = prep["av"], prep["pnormal"], prep["parea"]
    pid = ctx.pid
    if Mn:
        lab = connected_components(Mn, sa, sb)
        lab, _ = enforce(ctx, lab, check_overlap=False)   # normal bound
        lab = merge_pass(ctx, lab)                        # undo over-splitting
        lab, changed = enforce(ctx, lab, check_overlap=True)  # projectable
        if changed.any():                                  # tidy overlap splits
            lab = merge_pass(ctx, lab, allowed=changed, check_overlap=True)
    else:
        lab = np.zeros(0, np.int64)

    # ---- degenerate polygons join a neighbour ---------------------------
    face_g = np.full(M, -1, np.int64)
    face_g[nd] = nd[lab]                      # label = lowest polygon index
    deg = np.flatnonzero(degenerate)
    if deg.size:
        dm = degenerate[pa] | degenerate[pb]
        qa, qb = pa[dm], pb[dm]
        for _ in range(256):
            ua = face_g[qa] < 0
            ub = face_g[qb] < 0
            src = np.concatenate([qb[ua & ~ub], qa[ub & ~ua]])
            dst = np.concatenate([qa[ua & ~ub], qb[ub & ~ua]])
            if dst.size == 0:
                break
            # the labelled neighbour with the lowest polygon index wins
            order = np.lexsort((src, dst))
            dst_s = dst[order]
            head = np.ones(dst_s.size, bool)
            head[1:] = dst_s[1:] != dst_s[:-1]
            face_g[dst_s[head]] = face_g[src[order][head]]
        rest = np.flatnonzero(face_g < 0)
        if rest.size:
            tmp = np.full(M, -1, np.int64)
            tmp[rest] = np.arange(rest.size)
            em = (face_g[qa] < 0) & (face_g[qb] < 0)
            cl = connected_components(rest.size, tmp[qa[em]], tmp[qb[em]])
            face_g[rest] = rest[cl]
    # ---- number faces by lowest polygon index ---------------------------
    uniq, inv = np.unique(face_g, return_inverse=True)
    F = uniq.size
    low = np.full(F, M, np.int64)
    np.minimum.at(low, inv, np.arange(M))       # a joined degenerate may be lower
    rank = np.empty(F, np.int64)
    rank[np.argsort(low)] = np.arange(F)
    face = rank[inv]
    S = bincount3(face, av, F)
    fn, _ = unit_and_length(S)
    farea = np.bincount(face, weights=parea, minlength=F)
    dots = np.einsum("ij,ij->i", pnormal, fn[face])
    crs = np.linalg.norm(cross(pnormal, fn[face]), axis=1)
    ang = np.degrees(np.arctan2(crs, dots))             # accurate near 0
    ang[degenerate] = 0.0
    maxang = np.zeros(F)
    np.maximum.at(maxang, face, ang)
    return ClusterResult(face=face.astype(np.int64), n_faces=int(F),
                         degenerate=deg.astype(np.int64), normal=fn, area=farea,
                         max_angle_deg=maxang, point_id=pid,
                         poly_normal=pnormal, poly_area=parea, stats=stats)


def _prepare(pts, off, idx, neighbour_deg, bound_deg, epsilon, mat=None):
    """The shared set-up of clustering and merging: welded points, polygon
    normals and areas, "angle < neighbour_deg" edges between non-degenerate
    polygons (of one material when ``mat`` is given) and the :class:`RefineContext`
    for a normal bound of ``bound_deg``."""
    M = off.size - 1
    cos_sim = np.cos(np.radians(neighbour_deg))     # neighbour rule: dot > cos w
    bound = min(bound_deg, MAX_BOUND_DEG)
    cos_b = np.cos(np.radians(bound)) - 1e-12        # face rule: dot >= cos b
    bin_size = np.radians(bound) / np.sqrt(2.0) * (1.0 - 1e-9)
    stats = dict(rounds=0, bound_splits=0, overlap_splits=0, merges=0,
                 fallback_faces=0)

    pid = weld_vertices(pts, epsilon)
    with np.errstate(invalid="ignore", over="ignore"):
        av, scale = area_vectors(pts, off, idx)
    pnormal, parea = unit_and_length(av)
    counts = np.diff(off)
    with np.errstate(invalid="ignore", over="ignore"):
        degenerate = ~((parea * parea > _DEGENERATE_REL * scale * scale)
                       & np.isfinite(parea) & (counts >= 3))
    pnormal[degenerate] = 0.0
    parea = np.where(degenerate, 0.0, parea)
    av = np.where(degenerate[:, None], 0.0, av)

    pairs = adjacent_polygon_pairs(pid, off, idx)
    if mat is not None and pairs.size:
        pairs = pairs[mat[pairs[:, 0]] == mat[pairs[:, 1]]]
    pa, pb = pairs[:, 0], pairs[:, 1]

    # ---- non-degenerate polygons, compact numbering ---------------------
    nd = np.flatnonzero(~degenerate)
    Mn = nd.size
    loc = np.full(M, -1, np.int64)
    loc[nd] = np.arange(Mn)
    n = pnormal[nd]
    A = parea[nd]
    AV = av[nd]
    both = (~degenerate[pa]) & (~degenerate[pb])
    sa, sb = loc[pa[both]], loc[pb[both]]
    sim = np.einsum("ij,ij->i", n[sa], n[sb]) > cos_sim
    sa, sb = sa[sim], sb[sim]

    # fan triangles for the overlap test (real positions, welded vertex ids)
    tris, tri_poly = fan_triangles(off, idx)
    keep_t = ~degenerate[tri_poly]
    ctx = RefineContext(n=n, A=A, AV=AV, sa=sa, sb=sb, cos_b=cos_b,
                   bin_size=bin_size,
                   cos_wide=np.cos(np.radians(min(_WIDE * bound, 180.0))),
                   tris=tris[keep_t], tri_loc=loc[tri_poly[keep_t]],
                   pos=pts, pid=pid, seam=2.0 * float(epsilon),
                   centroid=lambda: _poly_centroids(pts, off, idx, nd),
                   stats=stats)
    return ctx, dict(degenerate=degenerate, pa=pa, pb=pb, nd=nd, Mn=Mn, av=av,
                     pnormal=pnormal, parea=parea)


def merge_small_faces(points, poly_offsets, poly_indices, face, small, angle_deg,
                      epsilon, groups=None, rounds=3):
    """Let small faces join their neighbours (charts of small faces).

    Faces whose maps would cost many texels for their area (narrower than a
    couple of texels: a strip of a column, a facet of a turned baluster) join
    the adjacent face of most similar normal, many at once, while the merged
    face keeps every polygon within ``angle_deg`` of its mean normal and
    projects without overlap (the two guarantees of :func:`cluster_polygons`,
    with a looser bound).  Faces that are not small take part only as targets
    of a small neighbour; which faces are small is asked again after each
    round.

    Parameters
    ----------
    points : (P,3) float
    poly_offsets, poly_indices : CSR polygons (as :func:`cluster_polygons`)
    face : (M,) int
        Face index per polygon (0..F-1).
    small : callable
        ``small(face) -> (F,) bool`` for a face labelling (M,) numbered 0..F-1.
    angle_deg : float
        Normal bound of merged faces (capped at :data:`MAX_BOUND_DEG`).
    epsilon : float
        Weld distance.
    groups : (M,) int, optional
        Polygons of different groups (objects) never share a face.
    rounds : int
        Merge passes at most.

    Returns
    -------
    (M,) int64
        New face index per polygon, numbered by lowest polygon index.
    """
    pts = as_points(points)
    off, idx = check_csr(poly_offsets, poly_indices, pts.shape[0])
    face = _relabel_faces(np.asarray(face, np.int64).ravel())
    M = off.size - 1
    if M == 0:
        return face
    w = float(angle_deg)
    ctx = prep = None
    for _ in range(int(rounds)):
        want = np.asarray(small(face), bool).ravel()
        if not want.any():
            break
        if ctx is None:
            ctx, prep = _prepare(pts, off, idx, min(2.0 * w, 179.0), w, epsilon,
                                 None if groups is None else np.asarray(groups, np.int64))
            nd = prep["nd"]
            if not prep["Mn"]:
                break
        f_nd = face[nd]
        first = np.full(int(face.max()) + 1, prep["Mn"], np.int64)
        np.minimum.at(first, f_nd, np.arange(prep["Mn"]))
        lab = first[f_nd]                               # lowest polygon of the face
        merges = ctx.stats["merges"]
        lab = merge_pass(ctx, lab, allowed=want[f_nd], check_overlap=True, spread=False)
        if ctx.stats["merges"] == merges:
            break
        # every old face follows its non-degenerate polygons (degenerate ones with it)
        new_of_face = np.arange(int(face.max()) + 1, dtype=np.int64) + M
        new_of_face[f_nd] = nd[lab]
        face = _relabel_faces(new_of_face[face])
    return face


def _relabel_faces(labels):
    """Face numbers 0..F-1 in the order of each face's lowest polygon index."""
    labels = np.asarray(labels, np.int64)
    uniq, inv = np.unique(labels, return_inverse=True)
    low = np.full(uniq.size, labels.size, np.int64)
    np.minimum.at(low, inv.reshape(-1), np.arange(labels.size))
    rank = np.empty(uniq.size, np.int64)
    rank[np.argsort(low, kind="stable")] = np.arange(uniq.size)
    return rank[inv.reshape(-1)]

def _poly_centroids(pts, off, idx, nd):
    poly, _, _ = corner_topology(off)
    M = off.size - 1
    cnt = np.maximum(np.diff(off), 1)
    c = bincount3(poly, pts[idx], M) / cnt[:, None]
    return c[nd]
