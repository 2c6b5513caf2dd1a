"""One laid-out block per instance: the maps of collection instances.

The objects of an instanced collection are laid out once, as a *block* (their
faces' views and their maps packed into one page of their own, for the first
instance's placement). Every instance gets a copy of that block at its own place in
the atlas: its faces are the block's faces moved by the instance's transform
relative to the first (a rotation, a uniform scale and a shift: the views' frames
and sizes follow exactly, the map sizes stay), and its maps the block's maps
shifted to its cell. Blocks sit in a grid on pages of one size, so the UVs of
every instance are the first instance's UVs plus a constant shift per instance
(:func:`uv_shifts`), which the display adds (an Attribute node of type *Instancer*
reading a custom property of the instancing object). docs/bake.md (Instances).
"""

import dataclasses

import numpy as np

from . import atlas as atlas_mod
from .layout import udim_offset


def similarity(matrix, tol=1e-6):
    """Uniform scale ``s`` of a 4x4 affine matrix whose linear part is ``s`` times a
    proper rotation, else None (shear, non-uniform scale, mirror)."""
    a = np.asarray(matrix, np.float64)[:3, :3]
    g = a.T @ a
    s2 = np.trace(g) / 3.0
    if not s2 > 0.0 or np.abs(g - s2 * np.eye(3)).max() > tol * s2 or np.linalg.det(a) <= 0:
        return None
    return float(np.sqrt(s2))


def moved_views(views, matrices):
    """The views of the block's faces for every instance, concatenated instance-major.

    views : views.Views of the block's Fb faces (the first instance's placement);
    matrices : (N, 4, 4) relative transforms (instance i = matrices[i] @ first), each a
    similarity (:func:`similarity`). Returns views.Views of N*Fb faces."""
    m = np.asarray(matrices, np.float64).reshape(-1, 4, 4)
    n = len(m)
    lin, shift = m[:, :3, :3], m[:, :3, 3]
    scale = np.sqrt(np.einsum("nij,nij->n", lin, lin) / 3.0)           # (N,)
    rot = lin / scale[:, None, None]

    def point(a):
        return (np.einsum("nij,fj->nfi", lin, a) + shift[:, None]).reshape(-1, 3)

    def vector(a):
        return np.einsum("nij,fj->nfi", rot, a).reshape(-1, 3)

    def scaled(a, power=1):
        a = np.asarray(a, np.float64)
        s = scale.reshape((n,) + (1,) * a.ndim) ** power
        return (s * a[None]).reshape((-1,) + a.shape[1:])

    def same(a):
        a = np.asarray(a)
        return np.broadcast_to(a[None], (n,) + a.shape).reshape((-1,) + a.shape[1:]).copy()
    out = {}
    for f in dataclasses.fields(views):
        a = getattr(views, f.name)
        if f.name in ("centre", "view_point"):
            out[f.name] = point(a)
        elif f.name in ("normal", "up", "u_axis", "v_axis"):
            out[f.name] = vector(a)
        elif f.name in ("origin", "extent", "texel_size", "view_distance", "depth"):
            out[f.name] = scaled(a)
        elif f.name == "area":
            out[f.name] = scaled(a, 2)
        else:                                   # resolution, capped, focus
            out[f.name] = same(a)
    return type(views)(**out)


def block_grid(n, block_wh, atlas_size):
    """Cells of ``n`` blocks of ``block_wh`` (w, h) texels on pages of one size.

    Returns (page (n,) int64 from 0, cell (n, 2) int64 texel offset of each block on
    its page, page_wh (2,) int64). The pages hold as many whole blocks as
    ``atlas_size`` allows (at least one); a single page is shrunk to its blocks."""
    bw, bh = (int(v) for v in block_wh)
    nx = max(1, int(atlas_size) // bw)
    ny = max(1, int(atlas_size) // bh)
    per = nx * ny
    if n <= per:                       # one page, about square
        cols = int(min(nx, max(1, np.ceil(np.sqrt(n * bh / bw)))))
        rows = int(np.ceil(n / cols))
        if rows > ny:
            cols, rows = nx, int(np.ceil(n / nx))
    else:
        cols, rows = nx, ny
    k = np.arange(n, dtype=np.int64)
    page, slot = np.divmod(k, cols * rows)
    cy, cx = np.divmod(slot, cols)
    cell = np.stack([cx * bw, cy * bh], axis=1)
    return page, cell, np.array([cols * bw, rows * bh], np.int64)


def append_blocks(views, atlas, block_views, block_atlas, matrices, atlas_size, group=0):
    """``views`` and ``atlas`` (F faces) with one copy of the block per instance
    appended: faces ``F + i * Fb + f`` (instance i, block face f), on new pages of
    group ``group`` after the atlas's own.

    block_atlas : the block's Atlas (one page); matrices : (N, 4, 4) as in
    :func:`moved_views`. Returns (views, atlas, info) with info dict ``page`` (N,)
    global page of each instance, ``cell`` (N, 2), ``page_wh`` (2,), ``first_face``."""
    if block_atlas.n_pages != 1:
        raise ValueError("the block needs one page")
    n = len(np.asarray(matrices).reshape(-1, 4, 4))
    fb = len(block_atlas.sizes)
    page, cell, page_wh = block_grid(n, block_atlas.page_sizes[0], atlas_size)
    p0 = atlas.n_pages
    moved = moved_views(block_views, matrices)
    new_views = type(views)(**{f.name: np.concatenate([getattr(views, f.name),
                                                       getattr(moved, f.name)])
                               for f in dataclasses.fields(views)})
    n_pages = int(page.max()) + 1 if n else 0
    sizes = np.concatenate([atlas.sizes, np.tile(block_atlas.sizes, (n, 1))])
    pages = np.concatenate([atlas.page, np.repeat(p0 + page, fb)])
    offset = np.concatenate([atlas.offset, (cell[:, None, :] + block_atlas.offset[None])
                             .reshape(-1, 2)])
    page_sizes = np.concatenate([np.asarray(atlas.page_sizes, np.int64).reshape(-1, 2),
                                 np.tile(page_wh, (n_pages, 1))])
    page_group = np.concatenate([np.asarray(atlas.page_group),
                                 np.full(n_pages, group, np.asarray(atlas.page_group).dtype
                                         if len(atlas.page_group) else np.int64)])
    tex = float((page_sizes[:, 0] * page_sizes[:, 1]).sum())
    util = float((sizes[:, 0] * sizes[:, 1]).sum()) / tex if tex else 0.0
    new_atlas = atlas_mod.Atlas(sizes=sizes, page=pages, offset=offset,
                                page_sizes=page_sizes, page_group=page_group,
                                margin=atlas.margin, utilization=util, packer=atlas.packer)
    info = dict(page=p0 + page, cell=cell, page_wh=page_wh, first_face=len(atlas.sizes))
    return new_views, new_atlas, info


def block_uv(block_uv_page, block_wh, info, tile):
    """The first instance's UVs of the block's corners and every instance's shift.

    block_uv_page : (L, 2) the block layout's corner UVs (its one page of
    ``block_wh`` texels, tile 0); info : from :func:`append_blocks`; tile : (P,) UDIM
    tile of every page of the atlas (`layout.page_tiles`). Returns (uv (L, 2): the
    first instance's, shifts (N, 2): what each instance adds to them)."""
    wh = np.asarray(info["page_wh"], np.float64)
    origin = (np.asarray(info["cell"], np.float64) / wh
              + udim_offset(np.asarray(tile)[np.asarray(info["page"])]))      # (N, 2)
    scale = np.asarray(block_wh, np.float64) / wh
    uv = origin[0] + np.asarray(block_uv_page, np.float64).reshape(-1, 2) * scale
    return uv, origin - origin[0]
