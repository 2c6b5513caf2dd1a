"""Both sides of thin surfaces: a second map for the back of a face.

Cycles and Eevee light and show a single-sided surface from both sides.  A face
whose two sides both receive light and can both be seen gets a *back face*: a
face of its own (index ``F + b``) with the front's view (same plane, grid and
triangles: :attr:`.BakeInput.tri_back` names it per triangle), baked on side 1
(the view normal's opposite) while the front is baked on side 0.  Its map vertices
are the front's; their back-side radiance is what the direct pass evaluated
already (it lights both sides of every map vertex), so no light is traced again.

Which faces (:func:`two_sided_faces`): a face of a mesh component with boundary
edges (an open surface: a plane, a shell with a window; a closed solid's outside
shell has none, its inside can never be seen) whose component receives direct
light on both sides, each side's power over its faces' interior map vertices
(``BakeResult.power``) more than :data:`SHARE` of the other's.  A component lit
from one side only (the open Cornell box's walls: nothing outside) keeps one map.

Nothing here imports Blender.
"""
from __future__ import annotations

import dataclasses

import numpy as np


from . import packed_keys
from .bake.assembly import BakedTexels, fill_pages
from .weld import connected_components
from . import atlas as atlas_mod

__all__ = ["SHARE", "open_faces", "two_sided_faces", "back_views", "with_back_faces",
           "back_result", "split"]

#: A component is lit on both sides when its weaker side's direct power is more than
#: this share of the stronger's (a room shell lit through a window: a few per cent).
SHARE = 1e-3


def open_faces(bi):
    """(F,) bool: faces whose triangles belong to a mesh component (vertices shared
    by identical coordinates, within one ``face_group``) with a boundary edge (an
    edge of one triangle only).  Also (F,) the component of each face (-1: none)."""
    F = bi.n_faces
    tf = bi.tri_face
    sel = np.flatnonzero(tf >= 0)
    out = np.zeros(F, bool)
    comp_of_face = np.full(F, -1, np.int64)
    if not len(sel):
        return out, comp_of_face
    grp = (np.zeros(len(sel)) if bi.face_group is None
           else np.asarray(bi.face_group, np.float64)[tf[sel]])
    V = bi.triangles[sel].reshape(-1, 3)
    rows = np.concatenate([np.repeat(grp, 3)[:, None], V], axis=1)
    _, vid = np.unique(rows, axis=0, return_inverse=True)
    vid = vid.reshape(-1, 3)
    e = np.concatenate([vid[:, [0, 1]], vid[:, [1, 2]], vid[:, [2, 0]]])
    e.sort(axis=1)
    ue, inv, cnt = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    boundary_edge = cnt[inv] == 1                       # per (edge, triangle) row
    n = int(vid.max()) + 1
    comp = connected_components(n, ue[:, 0], ue[:, 1])
    tri_comp = comp[vid[:, 0]]
    open_comp = np.zeros(n, bool)
    open_comp[comp[e[boundary_edge, 0]]] = True
    # a face is open when any of its triangles is in an open component
    np.logical_or.at(out, tf[sel], open_comp[tri_comp])
    comp_of_face[tf[sel][::-1]] = tri_comp[::-1]        # the first triangle's component
    return out, comp_of_face


def two_sided_faces(bi, result, allowed=None, share=SHARE):
    """(B,) ascending faces that get a back face (module doc); ``allowed`` (F,)
    bool limits them (None: every baked face)."""
    cand, comp = open_faces(bi)
    cand &= np.asarray(result.side) >= 0
    if allowed is not None:
        cand &= np.asarray(allowed, bool)
    if not cand.any():
        return np.zeros(0, np.int64)
    pw = np.asarray(result.power, np.float64)
    c = comp[cand]
    _, ci = np.unique(c, return_inverse=True)
    ci = ci.reshape(-1)
    a = np.bincount(ci, pw[cand, 0])
    b = np.bincount(ci, pw[cand, 1])
    both = (np.minimum(a, b) > share * np.maximum(a, b)) & (np.minimum(a, b) > 0)
    faces = np.flatnonzero(cand)
    return faces[both[ci]]


def back_views(views, back_of):
    """The views with the back faces' rows appended: copies of their fronts'."""
    back_of = np.asarray(back_of, np.int64)
    out = {}
    for f in dataclasses.fields(views):
        a = getattr(views, f.name)
        out[f.name] = np.concatenate([a, np.asarray(a)[back_of]])
    return type(views)(**out)


def with_back_faces(bi, back_of, views, atlas):
    """A copy of ``bi`` with back faces ``F + b`` for the faces ``back_of`` (B,):
    ``views`` (:func:`back_views`) and ``atlas`` hold all F + B faces."""
    back_of = np.asarray(back_of, np.int64)
    F = bi.n_faces
    fb = np.full(F, -1, np.int64)
    fb[back_of] = F + np.arange(len(back_of))
    tf = bi.tri_face
    tri_back = np.where(tf >= 0, fb[np.maximum(tf, 0)], -1)
    group = (None if bi.face_group is None
             else np.concatenate([bi.face_group, np.asarray(bi.face_group)[back_of]]))
    return dataclasses.replace(bi, views=views, atlas=atlas, tri_back=tri_back,
                               face_group=group)


def back_result(bi2, result, back_of):
    """``result`` (a direct bake of the input without back faces) as a result of
    ``bi2`` (:func:`with_back_faces`): the faces ``back_of`` baked on their front
    (side 0), their back faces on side 1 with the back-side radiance the direct
    pass evaluated, pages filled in ``bi2``'s atlas."""
    back_of = np.asarray(back_of, np.int64)
    F = len(result.side)
    B = len(back_of)
    t = result.baked
    f, i, j = packed_keys.key_parts(t.keys)
    fb = np.full(F, -1, np.int64)
    fb[back_of] = F + np.arange(B)
    side = np.asarray(result.side)
    two = fb[f] >= 0
    was_back = two & (side[f] == 1)                    # these rows hold side 1 now
    rad0 = np.where(was_back[:, None], t.other, t.radiance)
    rad1 = np.where(was_back[:, None], t.radiance, t.other)
    dirs, other_dirs = t.direction, t.other_direction
    if dirs is not None:
        d0 = np.where(was_back[:, None], other_dirs, dirs)
        d1 = np.where(was_back[:, None], dirs, other_dirs)
    k = np.flatnonzero(two)
    keys = np.concatenate([t.keys, packed_keys.texel_keys(fb[f[k]], i[k], j[k])])

    def cat(a, b):
        return np.concatenate([a, b])
    front_rad = np.where(two[:, None], rad0, t.radiance)
    other = np.where(two[:, None], rad1, t.other)
    baked = BakedTexels(keys, cat(t.tri, t.tri[k]), cat(t.bary, t.bary[k]),
                   cat(t.inside, t.inside[k]), cat(t.interior, t.interior[k]),
                   cat(front_rad, rad1[k]).astype(np.float32),
                   None if dirs is None else cat(np.where(two[:, None], d0, dirs), d1[k]),
                   other=cat(other, rad0[k]).astype(np.float32),
                   other_direction=(None if dirs is None else
                                    cat(np.where(two[:, None], d1, other_dirs), d0[k])))
    side2 = np.concatenate([side, np.ones(B, np.int8)]).astype(np.int8)
    side2[back_of] = 0
    power = np.concatenate([result.power, np.asarray(result.power)[back_of]])
    faces = np.flatnonzero(side2 >= 0)
    pages = fill_pages(bi2, faces, keys, np.asarray(baked.radiance, np.float64))
    two_sided = sorted(set(result.two_sided) - set(back_of.tolist()))
    return dataclasses.replace(result, pages=pages, side=side2, power=power,
                               two_sided=two_sided, texels=len(keys), baked=baked)


def split(bi, result, allowed=None, margin=2, atlas_size=4096, groups=None,
          share=SHARE):
    """``(bi2, result2, back_of)``: the input and direct result with back faces for
    the faces that need them (:func:`two_sided_faces`), all maps packed anew
    (``margin``, ``atlas_size``, ``groups`` (F,): as the layout packed them); the
    same ``bi``, ``result`` and no faces when none does (nothing changes)."""
    back_of = two_sided_faces(bi, result, allowed, share)
    if not len(back_of):
        return bi, result, back_of
    views = back_views(bi.views, back_of)
    g = None if groups is None else np.concatenate([groups, np.asarray(groups)[back_of]])
    packed = atlas_mod.pack(views.resolution, margin=margin, max_size=atlas_size, groups=g)
    bi2 = with_back_faces(bi, back_of, views, packed)
    return bi2, back_result(bi2, result, back_of), back_of
