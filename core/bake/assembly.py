"""The bake's assembly: task results into atlas pages, the side of each face.

Each face bakes one side: the one with the larger received power
``sum(Y(E)) * texel_size**2`` (``Y`` Rec.709 luminance) over its interior map
vertices (else its inside ones, else its footprint; ties: the front, the view
normal's side).  ``BakeResult.two_sided`` lists the faces whose weaker side
still gets more than ``significant`` (10 %) of that.  Why boundary vertices
are left out: ``docs/bake.md`` (Sides).

Nothing here imports Blender.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import map_points

from .. import packed_keys

__all__ = ["BakedTexels", "BakeResult", "dilate", "window_pixels", "fill_pages", "assemble"]


@dataclass
class BakedTexels:
    """Every baked map vertex of a finished bake (N rows, sorted by key).

    Attributes
    ----------
    keys : (N,) int64
        `packed_keys.texel_keys` (face, i, j).
    tri : (N,) int64
    bary : (N, 3) float64
        The sample, as baked (edge inset applied).
    inside, interior : (N,) bool
    radiance : (N, 3) float32
        Outgoing radiance of the baked side (emission included).
    direction : (N, 4) float32, optional
        Directional bakes: the baked side's light vectors (`directional`).
    other : (N, 3) float32, optional
        Outgoing radiance of the other side (`two_sided` makes back faces of it).
    other_direction : (N, 4) float32, optional
        The other side's light vectors (directional bakes).
    """
    keys: np.ndarray
    tri: np.ndarray
    bary: np.ndarray
    inside: np.ndarray
    interior: np.ndarray
    radiance: np.ndarray
    direction: np.ndarray = None
    other: np.ndarray = None
    other_direction: np.ndarray = None

    def __len__(self):
        return len(self.keys)

    def samples(self):
        """As `map_points.Samples` (no points)."""
        f, i, j = packed_keys.key_parts(self.keys)
        return map_points.Samples(f, i, j, self.tri, self.bary, self.inside, self.interior)


@dataclass
class BakeResult:
    """A finished bake.

    Attributes
    ----------
    pages : list of (H, W, 4) float32
        One image per atlas page, row ``y`` grows with V; RGB = radiance of
        the baked side, alpha 1 on baked texels (map vertices and the
        dilated margin), 0 elsewhere.
    side : (F,) int8
        Baked side per face: 0 front (view normal), 1 back, -1 not baked.
    power : (F, 2) float64
        Received power per face and side, over the vertex class the side
        rule used (interior, else inside, else footprint; module doc),
        summed in texel order (the same whatever the task split).
    two_sided : list of int
        Faces whose weaker side gets > ``significant`` of the stronger's.
    texels : int
        Map vertices evaluated.
    seconds : float
        Wall time from the first step to the end of assembly.
    task_seconds, sample_seconds : float
        Sums over tasks of their wall time and of its sampling part.
    n_tasks : int
    baked : BakedTexels
        Every map vertex with its sample and radiance (the indirect pass
        starts from it).
    """
    pages: list
    side: np.ndarray
    power: np.ndarray
    two_sided: list
    texels: int
    seconds: float
    task_seconds: float
    sample_seconds: float
    n_tasks: int
    baked: BakedTexels = None


_AROUND8 = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dx or dy]


def dilate(img, filled, owner, passes):
    """``passes`` rounds of 8-neighbour mean dilation of a page ``img`` (H, W, C)
    where ``filled`` (H, W); a texel takes only neighbours of the same
    ``owner`` (H, W) int (-1: nobody's, never filled).  Returns (img, filled)."""
    H, W = filled.shape
    img = np.array(img, np.float64)
    filled = np.array(filled, bool)
    for _ in range(int(passes)):
        todo = (~filled) & (owner >= 0)
        if not todo.any():
            break
        acc = np.zeros_like(img)
        cnt = np.zeros((H, W))
        for dy, dx in _AROUND8:
            ys = slice(max(dy, 0), H + min(dy, 0))        # target rows
            yn = slice(max(-dy, 0), H + min(-dy, 0))      # their neighbours' rows
            xs = slice(max(dx, 0), W + min(dx, 0))
            xn = slice(max(-dx, 0), W + min(-dx, 0))
            ok = filled[yn, xn] & (owner[yn, xn] == owner[ys, xs])
            acc[ys, xs] += np.where(ok[..., None], img[yn, xn], 0.0)
            cnt[ys, xs] += ok
        new = todo & (cnt > 0)
        img = np.where(new[..., None], acc / np.maximum(cnt, 1)[..., None], img)
        filled = filled | new
    return img, filled


def window_pixels(atlas, views, faces):
    """Every page pixel of the windows (map plus margin ring) of ``faces``:
    (owner position in ``faces``, page, x, y) as (n,) int64 arrays."""
    faces = np.asarray(faces, np.int64)
    m = int(atlas.margin)
    res = np.asarray(views.resolution, np.int64)[faces]
    w, h = res[:, 0] + 2 * m, res[:, 1] + 2 * m
    n = w * h
    owner = np.repeat(np.arange(len(faces)), n)
    local = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    off = np.asarray(atlas.offset, np.int64)[faces]
    x = off[owner, 0] - m + local % w[owner]
    y = off[owner, 1] - m + local // w[owner]
    return owner, np.asarray(atlas.page, np.int64)[faces][owner], x, y


def fill_pages(bi, faces, keys, values, pages=None, add=False):
    """Write per-map-vertex ``values`` (N, 3) at ``keys`` into atlas pages, each
    face's window dilated as the bake fills it.

    ``pages`` given: values are written (``add``: added) into copies of them;
    else new float32 RGBA pages with alpha 1 where filled.  ``faces``: the
    faces whose windows are filled (every face of ``keys``).
    """
    views, atlas = bi.views, bi.atlas
    faces = np.asarray(faces, np.int64)
    new = pages is None
    out = ([np.zeros((int(h), int(w), 4), np.float32) for w, h in np.asarray(atlas.page_sizes)]
           if new else [p.copy() for p in pages])
    f, i, j = packed_keys.key_parts(keys)
    fpage = np.asarray(atlas.page, np.int64)
    off = np.asarray(atlas.offset, np.int64)
    owner, wpage, wx, wy = window_pixels(atlas, views, faces)
    tpage, tx, ty = fpage[f], off[f, 0] + i, off[f, 1] + j
    # each page's pixels and values by one sort, not a pass over all of them per page
    # (one page per object made this quadratic in objects: issue 32, finding 12)
    worder, torder = np.argsort(wpage, kind="stable"), np.argsort(tpage, kind="stable")
    wsorted, tsorted = wpage[worder], tpage[torder]
    for p in np.unique(wpage).tolist():
        H, W = out[p].shape[:2]
        sel = worder[np.searchsorted(wsorted, p):np.searchsorted(wsorted, p, side="right")]
        ys, xs = wy[sel], wx[sel]
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        own = np.full((y1 - y0, x1 - x0), -1, np.int64)
        own[ys - y0, xs - x0] = faces[owner[sel]]
        img = np.zeros((y1 - y0, x1 - x0, 3))
        filled = np.zeros((y1 - y0, x1 - x0), bool)
        t = torder[np.searchsorted(tsorted, p):np.searchsorted(tsorted, p, side="right")]
        img[ty[t] - y0, tx[t] - x0] = values[t]
        filled[ty[t] - y0, tx[t] - x0] = True
        img, filled = dilate(img, filled, own, atlas.margin)
        sub = out[p][y0:y1, x0:x1]
        if add:
            sub[..., :3] += np.where(filled[..., None], img, 0.0).astype(np.float32)
        else:
            sub[..., :3] = np.where(filled[..., None], img, sub[..., :3])
        if new:
            sub[..., 3] = np.where(filled, 1.0, sub[..., 3])
    return out


def assemble(bi, results, significant, t_start):
    """The :class:`BakeResult` of a bake's task results (any order): rows sorted
    by key, the side rule per face, the pages filled and dilated; ``seconds``
    counted from ``t_start`` (``time.perf_counter``)."""
    views = bi.views
    F = bi.n_faces
    fields = [np.concatenate([getattr(r, name) for r in results]) if results else None
              for name in ("keys", "tri", "bary", "inside", "interior", "radiance", "luma")]
    directional = bool(results) and all(getattr(r, "direction", None) is not None
                                        for r in results)
    dirs = (np.concatenate([r.direction for r in results]) if directional and len(fields[0])
            else None)
    if not results or not len(fields[0]):
        keys = np.zeros(0, np.int64)
        fields = [keys, keys, np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0, bool),
                  np.zeros((0, 2, 3), np.float32), np.zeros((0, 2))]
    order = np.argsort(fields[0], kind="stable")
    keys, tri, bary, inside, interior, rad, luma = (a[order] for a in fields)
    dirs = None if dirs is None else dirs[order]
    del fields                  # unsorted copies: 82 bytes a texel
    face = packed_keys.key_parts(keys)[0]
    cls = np.where(interior, 0, np.where(inside, 1, 2))
    slot = face * 3 + cls
    area = np.asarray(views.texel_size, np.float64)[face] ** 2
    power = np.stack([np.bincount(slot, luma[:, k] * area, minlength=3 * F)
                      for k in range(2)], axis=1).reshape(F, 3, 2)
    counts = np.bincount(slot, minlength=3 * F).reshape(F, 3)
    baked = counts.sum(axis=1) > 0
    first = np.argmax(counts > 0, axis=1)                  # first class with samples
    pw = power[np.arange(F), first]
    side = np.where(pw[:, 1] > pw[:, 0], 1, 0).astype(np.int8)
    side[~baked] = -1
    hi, lo = pw.max(axis=1), pw.min(axis=1)
    two_sided = np.flatnonzero(baked & (hi > 0) & (lo > significant * hi)).tolist()
    rows, own = np.arange(len(keys)), np.maximum(side[face], 0)
    mine = rad[rows, own]
    pages = fill_pages(bi, np.flatnonzero(baked), keys, mine)
    texels = BakedTexels(keys, tri, bary, inside, interior, mine.astype(np.float32),
                    None if dirs is None else dirs[rows, own],
                    other=rad[rows, 1 - own].astype(np.float32),
                    other_direction=None if dirs is None else dirs[rows, 1 - own])
    return BakeResult(pages=pages, side=side, power=pw, two_sided=two_sided,
                      texels=len(keys), seconds=time.perf_counter() - t_start,
                      task_seconds=float(sum(r.seconds for r in results)),
                      sample_seconds=float(sum(r.sample_seconds for r in results)),
                      n_tasks=len(results), baked=texels)
