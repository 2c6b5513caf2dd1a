"""From clustered polygons to maps in an atlas: views, packing and projected UVs.

One call joins the report's ``htffac`` (a view per face) with the atlas: every
face's map becomes a rectangle of texels, packed into pages, and every polygon
corner gets the UV of its projection, so that a texel centre is exactly a map
vertex r_ij. Pages are addressed like UDIM tiles: the ``k``-th page of a group (object, or
the whole scene) has its UVs shifted by ``(k % 10, k // 10)``.
"""

from dataclasses import dataclass

import numpy as np

from . import atlas as atlas_mod
from . import views as views_mod
from . import cluster
from .mesh_csr import polygon_area_vectors


@dataclass
class Layout:
    """Views, atlas and corner UVs of a set of polygons.

    Attributes
    ----------
    views : views.Views
        One projection per face (F faces).
    atlas : atlas.Atlas
        Placement of the F maps in pages.
    loop_uv : (L, 2) float64
        UV of every polygon corner, page offset included (UDIM convention).
    poly_page : (M,) int64
        Page of every polygon (global index into ``atlas.page_sizes``).
    face : (M,) int64
        Face of every polygon: the input's, or the charts small faces were
        merged into (``chart_angle``).
    """

    views: views_mod.Views
    atlas: atlas_mod.Atlas
    loop_uv: np.ndarray
    poly_page: np.ndarray
    face: np.ndarray = None

    @property
    def n_texels(self):
        """Map vertices over all faces (the texels a bake computes)."""
        return int(np.prod(self.views.resolution, axis=1).sum())


def udim_offset(page):
    """UV shift of each page in the UDIM convention: (p % 10, p // 10). (N, 2) float64."""
    page = np.asarray(page, np.int64)
    return np.stack([page % 10, page // 10], axis=-1).astype(np.float64)


#: A face narrower than this many texels (in its map) is small: it joins a
#: neighbour's chart when ``chart_angle`` is given.
SMALL_FACE_TEXELS = 2.0


def build_layout(points, poly_offsets, poly_indices, face, texel_size, *,
                 max_resolution=2048, margin=2, atlas_size=4096, face_texel_size=None,
                 face_group=None, up=(0.0, 0.0, 1.0), n_faces=None, chart_angle=None,
                 epsilon=1e-5, face_object=None):
    """Views, atlas and corner UVs for clustered polygons.

    Parameters
    ----------
    points : (P, 3) float
        World positions (metres).
    poly_offsets : (M+1,) int
        CSR offsets of the polygons into ``poly_indices``.
    poly_indices : (L,) int
    face : (M,) int
        Face index per polygon, 0..F-1.
    texel_size : float
        Metres between neighbouring map vertices.
    max_resolution : int
        Largest map side in texels; larger faces get coarser texels.
    margin : int
        Padding texels around every map.
    atlas_size : int
        Largest page side in texels.
    face_texel_size : (F,) float, optional
        Per-face texel size, every entry set (None: ``texel_size`` for all;
        `views.compute_views`).
    face_group : (F,) int, optional
        Faces of different groups (objects) never share a page.
    up : (3,) float
        World up (Blender: +Z) for the views' up vectors.
    n_faces : int, optional
    chart_angle : float, optional
        Faces narrower than :data:`SMALL_FACE_TEXELS` texels join their
        neighbours while every polygon of the merged face stays within this
        angle (degrees) of its view normal (`cluster.merge_small_faces`): a
        strip of a curved column costs two map columns however thin it is,
        a chart of several strips costs its width.  ``Layout.face`` holds the
        faces used.
    epsilon : float
        Weld distance of the chart merge.
    face_object : (F,) int, optional
        Faces of different objects never merge (default: ``face_group``);
        ``face_texel_size`` must be uniform within an object.

    Returns
    -------
    Layout
    """
    offsets = np.asarray(poly_offsets, np.int64)
    indices = np.asarray(poly_indices, np.int64)
    face = np.asarray(face, np.int64)
    if chart_angle:
        face, face_texel_size, face_group, n_faces = _charts(
            points, offsets, indices, face, texel_size, face_texel_size, face_group,
            face_group if face_object is None else face_object, max_resolution, up,
            float(chart_angle), float(epsilon))
    views = views_mod.compute_views(points, offsets, indices, face, texel_size,
                                    max_resolution=max_resolution,
                                    face_texel_size=face_texel_size, up=up,
                                    n_faces=n_faces)
    packed = atlas_mod.pack(views.resolution, margin=margin, max_size=atlas_size,
                            groups=face_group)
    loop_face = np.repeat(face, np.diff(offsets))
    st = views_mod.project(np.asarray(points, np.float64)[indices], loop_face, views)
    uv = atlas_mod.uv_from_plane(st, loop_face, packed)
    tile = page_tiles(packed)
    uv += udim_offset(tile[packed.page[loop_face]])
    return Layout(views=views, atlas=packed, loop_uv=uv, poly_page=packed.page[face],
                  face=face)


def _charts(points, offsets, indices, face, texel_size, face_texel_size, face_group,
            face_object, max_resolution, up, angle, epsilon):
    """Small faces merged into charts: (face, face_texel_size, face_group, n_faces)."""
    group = None if face_object is None else np.asarray(face_object, np.int64)[face]
    tex = None
    if face_texel_size is not None:
        tex = np.asarray(face_texel_size, np.float64)
        # faces of one group share the override: keyed by group (or one value)
        poly_tex = tex[face]

    def small(labels):
        m = int(labels.max()) + 1
        ft = None
        if tex is not None:
            ft = np.full(m, float(texel_size))       # labels no polygon has keep the scene's
            ft[labels] = poly_tex
        v = views_mod.compute_views(points, offsets, indices, labels, texel_size,
                                    max_resolution=max_resolution, face_texel_size=ft,
                                    up=up, n_faces=m)
        narrow = (v.extent / v.texel_size[:, None]).min(axis=1)
        return narrow < SMALL_FACE_TEXELS

    new = cluster.merge_small_faces(points, offsets, indices, face, small, angle, epsilon,
                                    groups=group)
    m = int(new.max()) + 1 if len(new) else 0
    first = np.full(m, -1, np.int64)
    first[new[::-1]] = np.arange(len(new))[::-1]        # a polygon of every new face
    out_tex = None if tex is None else poly_tex[first]
    out_group = None if face_group is None else np.asarray(face_group, np.int64)[face[first]]
    return new, out_tex, out_group, m


def page_tiles(packed):
    """Tile number of each page inside its group (0 = UDIM 1001). (P,) int64.

    Every group (object, or the whole scene) has its own image, whose tiles are
    that group's pages in order.
    """
    groups = np.asarray(packed.page_group)
    _, first, which = np.unique(groups, return_index=True, return_inverse=True)
    return np.arange(len(groups), dtype=np.int64) - first[which]


def with_back_faces(lay, points, poly_offsets, poly_indices, views, packed, back_of):
    """The layout of the same polygons with back faces (`two_sided.split`: ``views``
    and ``packed`` hold the F faces and then one back face per face ``back_of``):
    ``loop_uv`` anew in the new atlas, and ``loop_uv_back`` (L, 2), the UV each
    corner has in the map of the side its polygon's winding turns away from (the
    back face's chart where its face has one, else the same as ``loop_uv``).
    Where the winding normal points against the view normal, the front face's chart
    is that side's, and ``loop_uv`` gets the back face's: ``loop_uv`` always shows
    the side Blender's *Backfacing* calls front."""
    offsets = np.asarray(poly_offsets, np.int64)
    indices = np.asarray(poly_indices, np.int64)
    face = np.asarray(lay.face, np.int64)
    F = len(lay.views.resolution)
    back = np.full(F, -1, np.int64)
    back[np.asarray(back_of, np.int64)] = F + np.arange(len(back_of))
    pts = np.asarray(points, np.float64)
    loop_face = np.repeat(face, np.diff(offsets))
    st = views_mod.project(pts[indices], loop_face, views)
    tile = page_tiles(packed)

    def uv_of(faces):
        uv = atlas_mod.uv_from_plane(st, faces, packed)
        return uv + udim_offset(tile[packed.page[faces]])
    front_uv = uv_of(loop_face)
    has = back[loop_face] >= 0
    back_uv = front_uv.copy()
    if has.any():
        back_uv[has] = uv_of(np.where(has, back[loop_face], loop_face))[has]
    # polygons wound against their face's view normal: Blender's front is our back
    nrm = polygon_area_vectors(pts, offsets, indices)
    against = np.einsum("ij,ij->i", nrm, np.asarray(views.normal)[face]) < 0
    swap = np.repeat(against, np.diff(offsets)) & has
    loop_uv = np.where(swap[:, None], back_uv, front_uv)
    loop_back = np.where(swap[:, None], front_uv, back_uv)
    out = Layout(views=views, atlas=packed, loop_uv=loop_uv, poly_page=packed.page[face],
                 face=face)
    out.loop_uv_back = loop_back
    out.back_of = np.asarray(back_of, np.int64)
    return out
