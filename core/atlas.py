"""Atlas packing of the per-face maps and their projected UVs.

Each face has a map of ``res_u x res_v`` map vertices.  In the atlas image
every map vertex is exactly one texel *centre*, so Eevee's bilinear filtering
interpolates the four neighbouring map vertices (the report's display rule).
A face's map therefore occupies a ``w x h = res_u x res_v`` texel rectangle
whose border lies on texel boundaries:

* map vertex ``(i, j)`` of face ``f`` is texel ``(ox_f + i, oy_f + j)``;
* a surface point at plane coordinates ``(s, t)`` in texel units relative to
  the view origin (``s = (u - umin) / texel``) sits at pixel coordinates
  ``(ox_f + s + 0.5, oy_f + t + 0.5)``; its UV is that divided by the page's
  ``(width, height)``.  Row ``y`` grows with V (row 0 is the bottom row, as
  in Blender's ``Image.pixels``).

Margins.  Every map rectangle owns a ring of ``margin`` texels around it (to
be filled by dilation so that filtering and mip-mapping show no seams): the
rectangles *grown by their margin* are pairwise disjoint and lie inside the
page, so two maps are at least ``2 * margin`` texels apart and ``margin``
passes of dilation never mix two faces.

Page size.  Unless ``page_size`` fixes it, a page is the bounding box of its
(grown) rectangles rounded up to a multiple of 4 texels (block-compression
and GPU friendly, wasting at most 3 rows/columns -- a power of two could
waste up to 75 %), capped at ``max_size``.

Packers.  ``"shelf"`` (pure numpy/Python, first-fit decreasing height on
shelves, a few page widths tried; ``"auto"``, the default, why: docs/bake.md)
and ``"xatlas"`` (each grown rectangle is a 2-triangle UV chart packed by
``xatlas.Atlas.add_uv_mesh``; its integer offset is recovered from the
returned UVs and verified).  xatlas results that fail verification
(non-integer or overlapping placement) fall back to the shelf packer with a
warning, as does a missing xatlas.
"""

import math
import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["Atlas", "pack", "pixel_from_plane", "uv_from_plane",
           "plane_from_uv", "page_of", "texel_centres", "occupancy",
           "validate"]

_ALIGN = 4


@dataclass
class Atlas:
    """Placement of every face map in one or more atlas images (pages).

    Attributes
    ----------
    sizes : (F, 2) int64
        Map size ``(w, h)`` of each face in texels (= map vertices).
    page : (F,) int64
        Page (atlas image) holding each face.
    offset : (F, 2) int64
        Texel coordinates ``(x, y)`` of each map's ``(0, 0)`` texel.
    page_sizes : (P, 2) int64
        ``(width, height)`` of each page in texels.
    page_group : (P,) array
        Group (``groups`` value, its dtype) of each page; 0 when no groups
        were given.
    margin : int
        Texels of exclusive margin around every map.
    utilization : float
        Map texels / page texels, over all pages.
    packer : str
        ``"shelf"`` or ``"xatlas"``: which packer produced the layout;
        ``"mixed"`` when groups fell back differently.
    """

    sizes: np.ndarray
    page: np.ndarray
    offset: np.ndarray
    page_sizes: np.ndarray
    page_group: np.ndarray
    margin: int
    utilization: float
    packer: str

    @property
    def n_pages(self):
        """Number of pages ``P``."""
        return len(self.page_sizes)


def _align(x, a=_ALIGN):
    return -(-np.asarray(x, np.int64) // a) * a


def _as_bin(page_size):
    if page_size is None:
        return None
    ps = np.broadcast_to(np.asarray(page_size, np.int64), (2,))
    if (ps <= 0).any():
        raise ValueError(f"page_size must be positive, got {page_size!r}")
    return int(ps[0]), int(ps[1])


# ---------------------------------------------------------------- shelf ---
def _shelf_once(psz, order, bin_w, bin_h):
    """First-fit decreasing-height shelf packing of grown rects.

    Returns page (n,), pos (n,2) of the grown rects' lower-left texel.
    """
    n = len(psz)
    page = np.empty(n, np.int64)
    pos = np.empty((n, 2), np.int64)
    s_fill = np.empty(n, np.int64)      # used width per shelf
    s_y = np.empty(n, np.int64)
    s_page = np.empty(n, np.int64)
    ns = 0
    p_fill = []                          # used height per page
    wl = psz[:, 0].tolist()
    hl = psz[:, 1].tolist()
    for k in order.tolist():
        w = wl[k]
        h = hl[k]
        s = -1
        if ns:
            cand = np.flatnonzero(s_fill[:ns] <= bin_w - w)
            if len(cand):
                s = int(cand[0])
        if s < 0:                        # open a shelf: first page with room
            for p, used in enumerate(p_fill):
                if used + h <= bin_h:
                    break
            else:
                p = len(p_fill)
                p_fill.append(0)
            s = ns
            ns += 1
            s_fill[s] = 0
            s_y[s] = p_fill[p]
            s_page[s] = p
            p_fill[p] += h
        page[k] = s_page[s]
        pos[k, 0] = s_fill[s]
        pos[k, 1] = s_y[s]
        s_fill[s] += w
    return page, pos


def _content_sizes(page, pos, psz, n_pages):
    ext = pos + psz
    wh = np.zeros((n_pages, 2), np.int64)
    np.maximum.at(wh, page, ext)
    return wh


def _pack_shelf(psz, bin_wh, fixed):
    """Shelf packer for one group.  Returns page, pos, page_sizes."""
    order = np.lexsort((-psz[:, 0], -psz[:, 1]))
    if fixed:
        widths = [bin_wh[0]]
    else:
        area = float((psz[:, 0] * psz[:, 1]).sum())
        wmin = int(psz[:, 0].max())
        widths = sorted({int(min(max(_align(math.sqrt(area) * f), wmin),
                                 bin_wh[0]))
                         for f in (1.0, 1.06, 1.12, 1.2, 1.3)})

    def run(bw):
        page, pos = _shelf_once(psz, order, bw, bin_wh[1])
        npg = int(page.max()) + 1
        wh = _content_sizes(page, pos, psz, npg)
        if not fixed:
            wh = np.minimum(_align(wh), np.asarray(bin_wh))
        return (npg, int((wh[:, 0] * wh[:, 1]).sum())), page, pos, wh

    results = [run(bw) for bw in widths]
    if min(r[0][0] for r in results) > 1 and bin_wh[0] not in widths:
        results.append(run(bin_wh[0]))   # spilling anyway: use the full bin
    best = min(results, key=lambda r: r[0])
    _, page, pos, wh = best
    if fixed:
        wh = np.tile(np.asarray(bin_wh, np.int64), (len(wh), 1))
    return page, pos, wh


# --------------------------------------------------------------- xatlas ---
class _XatlasFailed(RuntimeError):
    pass


def _pack_xatlas(psz, bin_wh, fixed):
    """xatlas packer for one group (square bins only).

    Each grown rect becomes a quad chart of extent ``(w - 1, h - 1)`` so its
    vertices land on texel centres and its conservative footprint is exactly
    ``w x h`` texels; padding 0 (the margin is already in the rect).
    """
    import xatlas                      # lazy: a bundled wheel, loaded when charts are made

    if bin_wh[0] != bin_wh[1]:
        raise _XatlasFailed("xatlas packs square pages only")
    n = len(psz)
    ext = np.maximum(psz - 1, 0.5).astype(np.float64)
    step = float(ext.max()) + 2.0
    cols = int(math.ceil(math.sqrt(n)))
    g = np.arange(n)
    gx = (g % cols) * step
    gy = (g // cols) * step
    ex, ey = ext[:, 0], ext[:, 1]
    uv = np.stack([np.stack([gx, gy], 1), np.stack([gx + ex, gy], 1),
                   np.stack([gx + ex, gy + ey], 1), np.stack([gx, gy + ey], 1)],
                  1).reshape(-1, 2).astype(np.float32)
    b = 4 * g[:, None]
    idx = np.concatenate([b + [0, 1, 2], b + [0, 2, 3]], 1)
    idx = idx.reshape(-1, 3).astype(np.uint32)

    area = float((psz[:, 0] * psz[:, 1]).sum())
    one_page = (not fixed) and area / 0.75 < float(bin_wh[0]) ** 2
    for res in ((0, bin_wh[0]) if one_page else (bin_wh[0],)):
        a = xatlas.Atlas()
        a.add_uv_mesh(uv, idx)
        po = xatlas.PackOptions()
        po.padding = 0
        po.texels_per_unit = 1.0
        po.resolution = int(res)
        po.bilinear = False
        po.blockAlign = False
        po.rotate_charts = False
        po.rotate_charts_to_axis = False
        a.generate(xatlas.ChartOptions(), po)
        if res == 0 and max(a.width, a.height) > bin_wh[0]:
            continue                          # too big for one page: spill
        break
    vm, _, out = a.get_mesh(0)
    px = out.astype(np.float64) * [a.width, a.height]
    rect = vm.astype(np.int64) // 4
    lo = np.full((n, 2), np.inf)
    hi = np.full((n, 2), -np.inf)
    np.minimum.at(lo, rect, px)
    np.maximum.at(hi, rect, px)
    pos_f = lo - 0.5
    pos = np.rint(pos_f).astype(np.int64)
    want = np.ceil(ext)
    if not (np.isfinite(lo).all()
            and np.abs(pos_f - pos).max() < 1e-2
            and np.abs(hi - lo - want).max() < 1e-2):
        raise _XatlasFailed("xatlas placement is not integer-aligned "
                            "or charts were rescaled")
    page = np.zeros(n, np.int64)
    if a.atlas_count > 1:
        for c in range(a.get_mesh_chart_count(0)):
            ch = a.get_mesh_chart(0, c)
            page[np.asarray(ch.faces, np.int64) // 2] = ch.atlas_index
    if (page < 0).any():
        raise _XatlasFailed("xatlas left charts unplaced")
    npg = int(page.max()) + 1
    wh = _content_sizes(page, pos, psz, npg)
    if (pos < 0).any() or (wh > np.asarray(bin_wh)).any():
        raise _XatlasFailed("xatlas placed charts outside the page")
    if fixed:
        wh = np.tile(np.asarray(bin_wh, np.int64), (npg, 1))
    else:
        wh = np.minimum(_align(wh), np.asarray(bin_wh))
    if _overlaps(page, pos, psz, wh):
        raise _XatlasFailed("xatlas charts overlap")
    return page, pos, wh


# ------------------------------------------------------------ checking ---
def _occupancy(pos, psz, w, h):
    """(h, w) count of rects [pos, pos+psz) covering each texel."""
    d = np.zeros((h + 1, w + 1), np.int32)
    x0, y0 = pos[:, 0], pos[:, 1]
    x1, y1 = x0 + psz[:, 0], y0 + psz[:, 1]
    np.add.at(d, (y0, x0), 1)
    np.add.at(d, (y0, x1), -1)
    np.add.at(d, (y1, x0), -1)
    np.add.at(d, (y1, x1), 1)
    return d.cumsum(0, dtype=np.int32).cumsum(1, dtype=np.int32)[:h, :w]


def _overlaps(page, pos, psz, wh):
    for p in range(len(wh)):
        sel = page == p
        if sel.any() and _occupancy(pos[sel], psz[sel], *wh[p]).max() > 1:
            return True
    return False


def occupancy(atlas, p, with_margin=True):
    """How many maps cover each texel of page ``p``.

    Parameters
    ----------
    atlas : Atlas
    p : int
        Page index.
    with_margin : bool
        Count each map grown by ``atlas.margin`` (its exclusive ring).

    Returns
    -------
    (H, W) int32 array (row = y) of page ``p``'s size.  Values > 1 mean
    overlap.  Rects reaching outside the page are clipped.
    """
    sel = np.flatnonzero(atlas.page == p)
    m = atlas.margin if with_margin else 0
    w, h = (int(v) for v in atlas.page_sizes[p])
    lo = np.clip(atlas.offset[sel] - m, 0, [w, h])
    hi = np.clip(atlas.offset[sel] + atlas.sizes[sel] + m, 0, [w, h])
    return _occupancy(lo, hi - lo, w, h)


def validate(atlas):
    """Check an atlas layout; raise ``ValueError`` describing the first flaw.

    Checks: every map and its margin ring inside its page, no two grown maps
    overlapping (occupancy grid), page indices valid.
    """
    m = atlas.margin
    if len(atlas.page) == 0:
        return
    if atlas.page.min() < 0 or atlas.page.max() >= atlas.n_pages:
        raise ValueError("page index out of range")
    wh = atlas.page_sizes[atlas.page]
    lo = atlas.offset - m
    hi = atlas.offset + atlas.sizes + m
    bad = np.flatnonzero((lo < 0).any(1) | (hi > wh).any(1))
    if len(bad):
        raise ValueError(f"face {bad[0]}: map or margin outside its page")
    for p in range(atlas.n_pages):
        if occupancy(atlas, p).max() > 1:
            raise ValueError(f"page {p}: maps (with margins) overlap")


# ----------------------------------------------------------------- pack ---
def pack(sizes, margin=2, max_size=4096, page_size=None, groups=None,
         method="auto"):
    """Pack face maps into atlas pages.

    Parameters
    ----------
    sizes : (F, 2) int array
        Map size ``(w, h)`` of each face in texels (its map vertices).
    margin : int
        Exclusive texel margin around each map (see module doc).
    max_size : int
        Largest page width/height; maps spill to further pages beyond it.
    page_size : int or (2,) int, optional
        Fixed ``(width, height)`` of every page (then pages are not shrunk
        to their content).  Replaces ``max_size`` as the bin.
    groups : (F,) int array, optional
        Faces of different groups (e.g. objects) go on different pages;
        pages are ordered by sorted group value.
    method : {"auto", "shelf", "xatlas"}
        Packer; ``"auto"`` = ``"shelf"`` (see module doc).  ``"xatlas"``
        falls back to ``"shelf"`` with a warning when xatlas is missing,
        the bin is not square, or its result fails verification.

    Returns
    -------
    Atlas

    Raises
    ------
    ValueError
        A map plus its margins is larger than the page bin, or bad input.
    """
    sizes = np.asarray(sizes, dtype=np.int64).reshape(-1, 2)
    margin = int(margin)
    if margin < 0:
        raise ValueError("margin must be >= 0")
    if method not in ("auto", "shelf", "xatlas"):
        raise ValueError(f"unknown method {method!r}")
    if (sizes < 1).any():
        raise ValueError("map sizes must be >= 1 texel")
    F = len(sizes)
    fixed = page_size is not None
    bin_wh = _as_bin(page_size) or (int(max_size), int(max_size))
    psz = sizes + 2 * margin
    big = np.flatnonzero((psz[:, 0] > bin_wh[0]) | (psz[:, 1] > bin_wh[1]))
    if len(big):
        f = int(big[0])
        raise ValueError(
            f"face {f}: map {sizes[f, 0]}x{sizes[f, 1]} texels + 2x{margin} "
            f"margin exceeds the page size {bin_wh[0]}x{bin_wh[1]}")
    if groups is None:
        groups = np.zeros(F, np.int64)
    groups = np.asarray(groups).reshape(-1)
    if len(groups) != F:
        raise ValueError("groups must have one entry per face")

    page = np.zeros(F, np.int64)
    pos = np.zeros((F, 2), np.int64)
    page_sizes, page_group = [], []
    used = "shelf" if method in ("auto", "shelf") else "xatlas"
    packers = set()
    for gval in np.unique(groups):
        sel = np.flatnonzero(groups == gval)
        packer = "shelf"
        res = None
        if used == "xatlas":
            try:
                res = _pack_xatlas(psz[sel], bin_wh, fixed)
                packer = "xatlas"
            except ImportError:
                warnings.warn("xatlas is not installed; using the shelf packer")
            except _XatlasFailed as exc:
                warnings.warn(f"{exc}; using the shelf packer")
        if res is None:
            res = _pack_shelf(psz[sel], bin_wh, fixed)
        packers.add(packer)
        gp, gpos, gwh = res
        page[sel] = gp + len(page_sizes)
        pos[sel] = gpos
        page_sizes.extend(gwh.tolist())
        page_group.extend([gval] * len(gwh))
    page_sizes = np.asarray(page_sizes, np.int64).reshape(-1, 2)
    tex = float((page_sizes[:, 0] * page_sizes[:, 1]).sum())
    util = float((sizes[:, 0] * sizes[:, 1]).sum()) / tex if tex else 0.0
    return Atlas(sizes=sizes, page=page, offset=pos + margin,
                 page_sizes=page_sizes,
                 page_group=np.asarray(page_group, groups.dtype).reshape(-1),
                 margin=margin, utilization=util,
                 packer=packers.pop() if len(packers) == 1 else
                 ("mixed" if packers else used))


# ------------------------------------------------------------------ UVs ---
def page_of(face, atlas):
    """Page of each face: ``(N,)`` int64 for ``face`` ``(N,)``."""
    return atlas.page[np.asarray(face, np.int64)]


def pixel_from_plane(st, face, atlas):
    """Atlas pixel coordinates of plane points.

    Parameters
    ----------
    st : (N, 2) float
        Plane coordinates in texel units relative to each face's view origin
        (``(u - umin) / texel``); map vertex ``(i, j)`` is ``st = (i, j)``.
    face : (N,) int
        Face of each point.
    atlas : Atlas

    Returns
    -------
    (N, 2) float64: ``offset[face] + st + 0.5`` (texel centres at ``+0.5``).
    """
    face = np.asarray(face, np.int64).reshape(-1)
    st = np.asarray(st, np.float64).reshape(-1, 2)
    return atlas.offset[face] + st + 0.5


def uv_from_plane(st, face, atlas):
    """UVs of plane points on their face's page.

    Parameters
    ----------
    st : (N, 2) float
        Plane coordinates in texel units (see :func:`pixel_from_plane`).
    face : (N,) int
        Face of each point.
    atlas : Atlas

    Returns
    -------
    (N, 2) float64 UVs, ``(offset + st + 0.5) / (width, height)`` of the
    page :func:`page_of` gives; in ``[0, 1]`` for ``st`` within
    ``[0, w - 1] x [0, h - 1]`` (not clipped otherwise).
    """
    face = np.asarray(face, np.int64).reshape(-1)
    return pixel_from_plane(st, face, atlas) / atlas.page_sizes[atlas.page[face]]


def plane_from_uv(uv, face, atlas):
    """Inverse of :func:`uv_from_plane`: ``(N, 2)`` UVs -> plane texel coords."""
    face = np.asarray(face, np.int64).reshape(-1)
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    return uv * atlas.page_sizes[atlas.page[face]] - 0.5 - atlas.offset[face]


def texel_centres(atlas, f):
    """Map vertices of face ``f`` and the UVs of their texel centres.

    Returns
    -------
    ij : (h*w, 2) int64
        Map-vertex indices ``(i, j)``, row-major (``j`` slow, ``i`` fast).
    uv : (h*w, 2) float64
        UV of each texel centre on page ``atlas.page[f]``; texel
        ``(x, y) = offset[f] + ij``.
    """
    w, h = (int(v) for v in atlas.sizes[f])
    j, i = np.divmod(np.arange(w * h, dtype=np.int64), w)
    ij = np.stack([i, j], axis=1)
    uv = (atlas.offset[f] + ij + 0.5) / atlas.page_sizes[atlas.page[f]]
    return ij, uv
