"""Per-face projection views (the report's ``htffac``, §4.2, §7.3).

Every face gets one viewing transformation: a reference point (the face
centre), a view point in front of it, a view-up vector, and a regular grid
of *map vertices* ``r_ij`` on the view plane that covers the whole face
(``res = ceil(extent / texel) + 1`` per axis, at least 2).  Surface points
are projected **orthographically along the view normal** onto that plane,
in texel units (``r_ij`` at exactly ``(i, j)``); for a curved face this is
well defined because every polygon faces the view (:mod:`.cluster`).  The
choices where the scan is ambiguous (view normal and ``winding``, reference
point, view distance, up vector, resolution, focus): ``docs/formats.md``
(.fac).

Nothing here imports Blender.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh_csr import area_vectors, as_points, check_csr, corner_topology, cross, fan_triangles
from .vectors import unit_and_length

__all__ = ["Views", "compute_views", "project", "plane_coordinates",
           "map_vertex_positions", "FOCUS"]

#: Focus written to ``.fac`` files (the report's example value).
FOCUS = 0.95
_PARALLEL = 1e-9           # |up x n| below this: normal parallel to up


@dataclass
class Views:
    """One projection per face (arrays indexed by face, F faces).

    Attributes
    ----------
    centre : (F,3) float64
        Reference point: centre of the face's projected bounding rectangle,
        on the view plane (world units).
    normal : (F,3) float64
        Unit view normal (area-weighted mean normal, signed by ``winding``).
    view_point : (F,3) float64
        ``centre + view_distance * normal``.
    up : (F,3) float64
        Unit view-up vector (the ``.fac`` up vector), perpendicular to
        ``normal``; equals ``v_axis``.
    u_axis, v_axis : (F,3) float64
        Orthonormal frame of the view plane, ``u = up x normal`` (to the
        right seen from the view point), ``v = up``; ``(u, v, normal)`` is
        right-handed.
    origin : (F,2) float64
        ``(umin, vmin)``: lower-left corner of the face's projected extent in
        plane coordinates relative to ``centre`` (= ``-extent / 2``).
    extent : (F,2) float64
        World size of the projected extent along u and v.
    texel_size : (F,) float64
        World units between neighbouring map vertices.
    resolution : (F,2) int64
        Number of map vertices ``(res_u, res_v)``; vertex ``r_ij`` sits at
        ``origin + (i, j) * texel_size``, ``i < res_u``, ``j < res_v``, and
        the grid covers the whole projected face.
    capped : (F,) bool
        True where ``texel_size`` was enlarged to honour ``max_resolution``.
    view_distance : (F,) float64
        Distance from ``centre`` to ``view_point``.
    depth : (F,2) float64
        Min and max signed distance of the face's vertices from the view
        plane along ``normal``; a bake casting rays along ``-normal`` from
        ``r_ij + depth[f,1] * normal`` (plus a margin) reaches the whole face.
    focus : (F,) float64
        Written to ``.fac`` (0.95).
    area : (F,) float64
        Face area (world units squared).
    """

    centre: np.ndarray
    normal: np.ndarray
    view_point: np.ndarray
    up: np.ndarray
    u_axis: np.ndarray
    v_axis: np.ndarray
    origin: np.ndarray
    extent: np.ndarray
    texel_size: np.ndarray
    resolution: np.ndarray
    capped: np.ndarray
    view_distance: np.ndarray
    depth: np.ndarray
    focus: np.ndarray
    area: np.ndarray

    @property
    def n_faces(self):
        """Number of faces F."""
        return int(self.centre.shape[0])

    @property
    def max_resolution(self):
        """(F,) int64: ``max(res_u, res_v)``, the ``.fac`` resolution."""
        return self.resolution.max(axis=1)


def _signed_volume_sign(pts, off, idx):
    """-1 when the polygons enclose negative signed volume, else +1."""
    tris, _ = fan_triangles(off, idx)
    if tris.shape[0] == 0:
        return 1.0
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    c = 0.5 * (lo + hi)
    V = pts[tris] - c
    vol = np.einsum("ij,ij->i", V[:, 0], cross(V[:, 1], V[:, 2])).sum() / 6.0
    scale = float(np.max(hi - lo)) ** 3
    if not np.isfinite(vol) or abs(vol) <= 1e-9 * scale:
        return 1.0
    return -1.0 if vol < 0 else 1.0


def compute_views(points, poly_offsets, poly_indices, face, texel_size,
                  max_resolution=4096, face_texel_size=None, up=(0, 1, 0),
                  view_distance=None, winding="ccw", up_fallback=None,
                  n_faces=None):
    """Compute one projection view per face (``htffac``).

    Parameters
    ----------
    points : (P,3) float
        Point positions (world units).
    poly_offsets : (M+1,) int
        CSR offsets of the polygons.
    poly_indices : (N,) int
        Point indices of the polygons' corners.
    face : (M,) int
        Face index per polygon, ``0 .. F-1`` (e.g. ``ClusterResult.face``).
    texel_size : float
        The report's ``-e``: world units between map vertices (> 0).
    max_resolution : int
        Largest number of map vertices along either axis (>= 2).
    face_texel_size : (F,) float, optional
        Per-face texel size, every entry finite and > 0 (None: ``texel_size``
        for every face; a face without an override of its own gets
        ``texel_size`` from the caller, no placeholder).
    up : (3,) float
        World up direction (the report: Y).
    view_distance : float or (F,) float, optional
        Distance of the view point from the reference point; default the
        face's larger extent.
    winding : {"ccw", "cw", "auto"}
        How the view normal's sign follows the polygon winding: ``"ccw"``
        right-hand normals (Blender), ``"cw"`` the opposite (the report's
        files), ``"auto"`` ``"cw"`` when the input's signed volume is negative.
    up_fallback : (3,) float, optional
        Up vector for faces whose normal is parallel to ``up`` (signed by
        ``normal . up``), made perpendicular to ``up``; default +Z, or +Y
        when ``up`` is mainly Z (Blender: a face seen from above gets up +Y,
        like the top view).
    n_faces : int, optional
        Number of faces F (default ``face.max() + 1``); faces without
        polygons get a unit map at the origin.

    Returns
    -------
    Views
    """
    pts = as_points(points)
    off, idx = check_csr(poly_offsets, poly_indices, pts.shape[0])
    M = off.size - 1
    face = np.asarray(face).astype(np.int64).ravel()
    if face.size != M:
        raise ValueError(f"face must have one entry per polygon ({M}), got {face.size}")
    if M and face.min() < 0:
        raise ValueError("face indices must be >= 0")
    F = int(n_faces) if n_faces is not None else (int(face.max()) + 1 if M else 0)
    if M and face.max() >= F:
        raise ValueError(f"face index {int(face.max())} >= n_faces {F}")
    t0 = float(texel_size)
    if not (np.isfinite(t0) and t0 > 0):
        raise ValueError(f"texel_size must be finite and > 0, got {texel_size!r}")
    max_res = int(max_resolution)
    if max_res < 2:
        raise ValueError("max_resolution must be >= 2")
    if winding not in ("ccw", "cw", "auto"):
        raise ValueError(f"winding must be 'ccw', 'cw' or 'auto', got {winding!r}")
    upv = np.asarray(up, np.float64).reshape(3)
    upn = np.linalg.norm(upv)
    if not (np.isfinite(upn) and upn > 0):
        raise ValueError("up must be a non-zero vector")
    upv = upv / upn
    if up_fallback is None:
        fb = np.zeros(3)
        dom = int(np.argmax(np.abs(upv)))
        fb[2 if dom != 2 else 1] = 1.0            # Z, or Y when up is Z
    else:
        fb = np.asarray(up_fallback, np.float64).reshape(3)
    fb = fb - np.dot(fb, upv) * upv
    if not np.linalg.norm(fb) > 1e-12:
        raise ValueError("up_fallback must not be parallel to up")
    fb = fb / np.linalg.norm(fb)

    # ---- normals ---------------------------------------------------------
    with np.errstate(invalid="ignore", over="ignore"):
        av, scale = area_vectors(pts, off, idx)
    parea = np.sqrt(np.einsum("ij,ij->i", av, av))
    with np.errstate(invalid="ignore"):
        nondeg = (parea * parea > 1e-12 * scale * scale) & np.isfinite(parea)
    av = np.where(nondeg[:, None], av, 0.0)
    parea = np.where(nondeg, parea, 0.0)
    S = np.stack([np.bincount(face, weights=av[:, k], minlength=F)
                  for k in range(3)], axis=1)
    normal, L = unit_and_length(S)
    sign = 1.0
    if winding == "cw":
        sign = -1.0
    elif winding == "auto":
        sign = _signed_volume_sign(pts, off, idx)
    if sign < 0:
        normal = -normal
    nofn = ~(L > 0)
    normal[nofn] = upv                         # faces without area: face up

    # ---- frame -------------------------------------------------------------
    R = np.broadcast_to(upv, normal.shape).copy()
    v = R - np.einsum("ij,ij->i", R, normal)[:, None] * normal
    vn = np.sqrt(np.einsum("ij,ij->i", v, v))
    par = ~(vn > _PARALLEL)
    if par.any():
        s = np.where(np.einsum("ij,j->i", normal[par], upv) < 0, -1.0, 1.0)
        R[par] = s[:, None] * fb
        vp = R[par] - np.einsum("ij,ij->i", R[par], normal[par])[:, None] * normal[par]
        v[par] = vp
        vn[par] = np.sqrt(np.einsum("ij,ij->i", vp, vp))
    v = v / vn[:, None]
    u = cross(v, normal)

    # ---- extent on the view plane -----------------------------------------
    poly, _, _ = corner_topology(off)
    cface = face[poly]                          # face per corner
    cuse = nondeg[poly]
    # faces made only of degenerate polygons use all their corners
    has_area = np.bincount(face, weights=nondeg, minlength=F) > 0
    cuse = (cuse | ~has_area[cface]) & np.isfinite(pts[idx]).all(axis=1)
    # area-weighted centroid (fan triangles; signed area along the normal)
    c0 = np.zeros((F, 3))
    if M and idx.size == 3 * M and np.all(np.diff(off) == 3):      # triangles
        tris, tpoly = idx.reshape(M, 3), np.arange(M)
        ta = parea
        tc = (pts[tris[:, 0]] + pts[tris[:, 1]] + pts[tris[:, 2]]) / 3.0
    else:
        tris, tpoly = fan_triangles(off, idx)
        V = pts[tris]
        unit_n = av[tpoly] / np.where(parea[tpoly] > 0, parea[tpoly], 1.0)[:, None]
        with np.errstate(invalid="ignore"):
            ta = 0.5 * np.einsum("ij,ij->i",
                                 cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]), unit_n)
        ta = np.where(nondeg[tpoly], ta, 0.0)
        tc = V.sum(axis=1) / 3.0
    if tris.shape[0]:
        tf = face[tpoly]
        tc = np.where((ta != 0)[:, None], tc, 0.0)    # no NaN from degenerates
        wsum = np.bincount(tf, weights=ta, minlength=F)
        c0 = np.stack([np.bincount(tf, weights=ta * tc[:, k], minlength=F)
                       for k in range(3)], axis=1)
        good = np.abs(wsum) > 0
        c0[good] /= wsum[good, None]
    else:
        good = np.zeros(F, bool)
    # faces without usable triangles: mean of their corners
    if (~good).any():
        cnt = np.bincount(cface[cuse], minlength=F)
        cm = np.stack([np.bincount(cface[cuse], weights=pts[idx[cuse]][:, k],
                                   minlength=F) for k in range(3)], axis=1)
        ok = cnt > 0
        cm[ok] /= cnt[ok, None]
        c0[~good] = cm[~good]
    q = pts[idx[cuse]] - c0[cface[cuse]]
    fc = cface[cuse]
    pu = np.einsum("ij,ij->i", q, u[fc])
    pv = np.einsum("ij,ij->i", q, v[fc])
    pn = np.einsum("ij,ij->i", q, normal[fc])
    umin = np.full(F, np.inf)
    umax = np.full(F, -np.inf)
    vmin = np.full(F, np.inf)
    vmax = np.full(F, -np.inf)
    nmin = np.full(F, np.inf)
    nmax = np.full(F, -np.inf)
    np.minimum.at(umin, fc, pu)
    np.maximum.at(umax, fc, pu)
    np.minimum.at(vmin, fc, pv)
    np.maximum.at(vmax, fc, pv)
    np.minimum.at(nmin, fc, pn)
    np.maximum.at(nmax, fc, pn)
    empty = ~np.isfinite(umin)
    for a in (umin, umax, vmin, vmax, nmin, nmax):
        a[empty] = 0.0
    mu_ = 0.5 * (umin + umax)
    mv_ = 0.5 * (vmin + vmax)
    centre = c0 + mu_[:, None] * u + mv_[:, None] * v
    extent = np.stack([umax - umin, vmax - vmin], axis=1)
    origin = -0.5 * extent
    depth = np.stack([nmin, nmax], axis=1)
    mid_n = np.einsum("ij,ij->i", centre - c0, normal)   # 0 up to rounding
    depth = depth - mid_n[:, None]

    # ---- texel size and resolution ----------------------------------------
    tex = np.full(F, t0)
    if face_texel_size is not None:
        ft = np.asarray(face_texel_size, np.float64).ravel()
        if ft.size != F:
            raise ValueError(f"face_texel_size must have {F} entries, got {ft.size}")
        if not np.all(np.isfinite(ft) & (ft > 0)):
            raise ValueError("face_texel_size entries must be finite and > 0")
        tex[:] = ft
    res = _resolution(extent, tex)
    capped = res.max(axis=1) > max_res
    if capped.any():
        big = extent[capped].max(axis=1)
        tc_ = big / (max_res - 1)
        for _ in range(8):                       # guard against rounding
            r = _resolution(extent[capped], tc_)
            over = r.max(axis=1) > max_res
            if not over.any():
                break
            tc_ = np.where(over, tc_ * (1 + 1e-9), tc_)
        tex[capped] = np.maximum(tc_, tex[capped])
        res[capped] = _resolution(extent[capped], tex[capped])

    # ---- view point --------------------------------------------------------
    if view_distance is None:
        dist = extent.max(axis=1)
        dist = np.where(dist > 0, dist, tex)
    else:
        dist = np.broadcast_to(np.asarray(view_distance, np.float64), (F,)).copy()
    view_point = centre + dist[:, None] * normal
    area = np.bincount(face, weights=parea, minlength=F)
    return Views(centre=centre, normal=normal, view_point=view_point,
                 up=v.copy(), u_axis=u, v_axis=v, origin=origin, extent=extent,
                 texel_size=tex, resolution=res, capped=capped,
                 view_distance=dist, depth=depth,
                 focus=np.full(F, FOCUS), area=area)


def _resolution(extent, tex):
    """Map vertices per axis: ``ceil(extent / texel) + 1``, at least 2."""
    cells = np.ceil(extent / np.asarray(tex)[..., None] - 1e-9)
    return (np.maximum(cells, 1) + 1).astype(np.int64)


def plane_coordinates(points, face, views):
    """Coordinates on the view plane in world units, relative to ``centre``.

    Parameters
    ----------
    points : (N,3) float
    face : (N,) int
        Face whose view projects each point.
    views : Views

    Returns
    -------
    (N,2) float64
        ``((p - centre) . u, (p - centre) . v)``.
    """
    p = as_points(points)
    f = np.asarray(face, np.int64).ravel()
    q = p - views.centre[f]
    return np.stack([np.einsum("ij,ij->i", q, views.u_axis[f]),
                     np.einsum("ij,ij->i", q, views.v_axis[f])], axis=1)


def project(points, face, views):
    """Project points onto their face's map, in texel units.

    Parameters
    ----------
    points : (N,3) float
        World positions.
    face : (N,) int
        Face of each point.
    views : Views

    Returns
    -------
    (N,2) float64
        ``(s, t)`` relative to the map origin: map vertex ``r_ij`` projects to
        exactly ``(i, j)``; points of the face lie in
        ``[0, res_u - 1] x [0, res_v - 1]``.
    """
    f = np.asarray(face, np.int64).ravel()
    st = plane_coordinates(points, f, views) - views.origin[f]
    return st / views.texel_size[f][:, None]


def map_vertex_positions(views, f):
    """World positions of the map vertices of face ``f`` (on its view plane).

    Parameters
    ----------
    views : Views
    f : int
        Face index.

    Returns
    -------
    (res_v, res_u, 3) float64
        ``out[j, i] = centre + (umin + i t) u + (vmin + j t) v``.
    """
    f = int(f)
    ru, rv = (int(x) for x in views.resolution[f])
    t = views.texel_size[f]
    su = views.origin[f, 0] + t * np.arange(ru)
    sv = views.origin[f, 1] + t * np.arange(rv)
    return (views.centre[f] + su[None, :, None] * views.u_axis[f]
            + sv[:, None, None] * views.v_axis[f])
