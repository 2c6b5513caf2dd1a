"""Atlas packing, projected UVs and the texel-space rasterizer."""
import sys
import warnings

import numpy as np
import pytest

from shadow_maps.core import atlas as A
from shadow_maps.core import uv_raster as R

try:
    import xatlas  # noqa: F401
    HAVE_XATLAS = True
except ImportError:  # pragma: no cover
    HAVE_XATLAS = False

METHODS = ["shelf", pytest.param("xatlas", marks=pytest.mark.skipif(
    not HAVE_XATLAS, reason="xatlas not installed"))]


def log_uniform(n, rng, lo=2, hi=200):
    return np.floor(np.exp(rng.uniform(np.log(lo), np.log(hi + 1), (n, 2)))
                    ).astype(np.int64).clip(lo, hi)


def mixed_sizes(rng, n=300):
    """Log-uniform sizes plus 1x1, long thin and big maps."""
    special = np.array([[1, 1], [1, 1], [1, 150], [150, 1], [2, 400],
                        [400, 3], [900, 700], [333, 517], [1, 2], [2, 1]])
    s = np.concatenate([log_uniform(n, rng), special])
    return s[rng.permutation(len(s))]


def strict_pack(sizes, method, **kw):
    """Pack with warnings as errors, so a silent xatlas fallback fails."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        at = A.pack(sizes, method=method, **kw)
    assert at.packer == ("xatlas" if method == "xatlas" else "shelf")
    return at


def grown_occupancy_max(at):
    """Independent overlap check: paint every grown rect into a grid."""
    worst = 0
    m = at.margin
    for p in range(at.n_pages):
        w, h = at.page_sizes[p]
        grid = np.zeros((h, w), np.int32)
        for f in np.flatnonzero(at.page == p):
            (x, y), (sw, sh) = at.offset[f], at.sizes[f]
            assert x - m >= 0 and y - m >= 0
            assert x + sw + m <= w and y + sh + m <= h
            grid[y - m:y + sh + m, x - m:x + sw + m] += 1
        worst = max(worst, int(grid.max()))
    return worst


# ------------------------------------------------------------- packing ---
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed,margin", [(0, 2), (1, 0), (2, 3)])
def test_random_sets_no_overlap_in_bounds(method, seed, margin):
    rng = np.random.default_rng(seed)
    sizes = mixed_sizes(rng)
    at = strict_pack(sizes, method, margin=margin, max_size=2048)
    assert at.offset.dtype == np.int64 and at.page.dtype == np.int64
    assert at.page_sizes.dtype == np.int64
    assert np.array_equal(at.sizes, sizes)
    assert grown_occupancy_max(at) == 1           # margins included
    A.validate(at)
    assert (at.page_sizes <= 2048).all()
    assert (at.page_sizes % 4 == 0).all()         # 2048 is a multiple of 4


@pytest.mark.parametrize("method", METHODS)
def test_utilization_reported_and_sane(method):
    rng = np.random.default_rng(5)
    sizes = log_uniform(1000, rng)
    at = strict_pack(sizes, method, margin=2)
    cover = (sizes[:, 0] * sizes[:, 1]).sum()
    pages = (at.page_sizes[:, 0] * at.page_sizes[:, 1]).sum()
    assert at.utilization == pytest.approx(cover / pages)
    # measured: shelf 0.77, xatlas 0.68 (margin 2 alone costs ~17 %)
    assert at.utilization > (0.70 if method == "shelf" else 0.55)
    assert at.n_pages == 1


@pytest.mark.parametrize("method", METHODS)
def test_spills_to_pages(method):
    rng = np.random.default_rng(3)
    sizes = log_uniform(400, rng, 4, 60)
    area = (sizes + 4).prod(1).sum()
    at = strict_pack(sizes, method, margin=2, max_size=256)
    assert at.n_pages >= int(np.ceil(area / 256 ** 2))
    assert at.n_pages > 1
    assert (at.page_sizes <= 256).all()
    assert set(np.unique(at.page)) == set(range(at.n_pages))
    assert grown_occupancy_max(at) == 1


@pytest.mark.parametrize("method", METHODS)
def test_fixed_page_size(method):
    rng = np.random.default_rng(4)
    sizes = log_uniform(200, rng, 2, 40)
    at = strict_pack(sizes, method, margin=1, page_size=512)
    assert (at.page_sizes == 512).all()
    assert grown_occupancy_max(at) == 1


def test_fixed_rectangular_page_shelf():
    sizes = log_uniform(200, np.random.default_rng(9), 2, 30)
    at = A.pack(sizes, margin=1, page_size=(200, 90), method="shelf")
    assert (at.page_sizes == [200, 90]).all() and at.n_pages > 1
    assert grown_occupancy_max(at) == 1


@pytest.mark.parametrize("method", METHODS)
def test_groups_on_separate_pages(method):
    rng = np.random.default_rng(6)
    sizes = log_uniform(300, rng, 2, 80)
    groups = rng.integers(0, 4, len(sizes)) * 10
    at = strict_pack(sizes, method, margin=2, max_size=512, groups=groups)
    for p in range(at.n_pages):
        on = groups[at.page == p]
        assert len(on) and (on == at.page_group[p]).all()
    assert set(at.page_group.tolist()) == {0, 10, 20, 30}
    assert list(at.page_group) == sorted(at.page_group)
    assert grown_occupancy_max(at) == 1


@pytest.mark.parametrize("method", METHODS)
def test_too_large_rect_is_error(method):
    with pytest.raises(ValueError, match="face 1"):
        A.pack([[10, 10], [4095, 10]], margin=1, max_size=4096, method=method)
    A.pack([[10, 10], [4094, 10]], margin=1, max_size=4096, method=method)
    with pytest.raises(ValueError):
        A.pack([[0, 3]])


def test_small_inputs():
    at = A.pack(np.zeros((0, 2), np.int64))
    assert at.n_pages == 0 and at.page.shape == (0,)
    at = A.pack([[1, 1]], margin=2)
    assert at.n_pages == 1 and (at.page_sizes == 8).all()
    assert (at.offset == 2).all()


def test_xatlas_missing_falls_back(monkeypatch):
    monkeypatch.setitem(sys.modules, "xatlas", None)   # import -> ImportError
    with pytest.warns(UserWarning, match="xatlas"):
        at = A.pack(log_uniform(50, np.random.default_rng(0)), method="xatlas")
    assert at.packer == "shelf"
    assert grown_occupancy_max(at) == 1


def test_validate_catches_overlap():
    at = A.pack([[10, 10], [10, 10]], margin=2, page_size=64, method="shelf")
    at.offset[1] = at.offset[0] + [13, 0]      # rings overlap by one column
    with pytest.raises(ValueError, match="overlap"):
        A.validate(at)
    at.offset[1] = at.offset[0] + [14, 0]
    A.validate(at)
    at.offset[1] = [1, 2]                      # margin outside the page
    with pytest.raises(ValueError, match="outside"):
        A.validate(at)


def test_shelf_packs_10k():
    """10,000 maps all placed, valid; the packing time is bench/bench_atlas.py's."""
    sizes = log_uniform(10_000, np.random.default_rng(7))
    at = A.pack(sizes, margin=2, method="shelf")
    A.validate(at)
    assert len(at.sizes) == 10_000 and np.array_equal(at.sizes, sizes)


# ------------------------------------------------------------------ UVs ---
@pytest.mark.parametrize("method", METHODS)
def test_texel_centres_map_back_to_integer_map_vertices(method):
    sizes = mixed_sizes(np.random.default_rng(8), 60)
    at = strict_pack(sizes, method, margin=2, max_size=1024)
    for f in range(len(sizes)):
        ij, uv = A.texel_centres(at, f)
        w, h = sizes[f]
        assert ij.shape == (w * h, 2) and uv.shape == (w * h, 2)
        assert (uv > 0).all() and (uv < 1).all()
        st = A.plane_from_uv(uv, np.full(len(uv), f), at)
        assert np.abs(st - ij).max() < 1e-9
        assert (np.rint(st).astype(np.int64) == ij).all()
        px = uv * at.page_sizes[at.page[f]]
        assert np.abs(px - (at.offset[f] + ij + 0.5)).max() < 1e-9
    # the formula itself
    st = np.array([[0.0, 0.0], [2.25, 1.5]])
    face = np.array([3, 3])
    W, H = at.page_sizes[at.page[3]]
    expect = (at.offset[3] + st + 0.5) / [W, H]
    assert np.allclose(A.uv_from_plane(st, face, at), expect, rtol=0, atol=1e-15)
    assert (A.page_of(face, at) == at.page[3]).all()


def _faces_in_plane(rng, sizes):
    """Triangles (plane texel coords in [0, w-1] x [0, h-1]) of simple faces:
    a square, an L-shape or a triangle per face, chosen at random."""
    tris, owner = [], []
    for f, (w, h) in enumerate(sizes):
        W, H = w - 1.0, h - 1.0
        kind = rng.integers(3)
        if kind == 0:          # square (full rectangle)
            t = [[[0, 0], [W, 0], [W, H]], [[0, 0], [W, H], [0, H]]]
        elif kind == 1:        # L-shape: bottom bar + left bar
            a, b = W * 0.4, H * 0.4
            t = [[[0, 0], [W, 0], [W, b]], [[0, 0], [W, b], [0, b]],
                 [[0, b], [a, b], [a, H]], [[0, b], [a, H], [0, H]]]
        else:                  # triangle
            t = [[[0, 0], [W, 0], [0, H]]]
        tris += t
        owner += [f] * len(t)
    return np.asarray(tris, float), np.asarray(owner, np.int64)


@pytest.mark.parametrize("method", METHODS)
def test_rasterized_layout_no_cross_face_texels(method):
    rng = np.random.default_rng(10)
    sizes = np.concatenate([log_uniform(120, rng, 2, 60), [[1, 1], [1, 9], [9, 1]]])
    at = strict_pack(sizes, method, margin=1, max_size=512)
    tris, owner = _faces_in_plane(rng, sizes)
    px = A.pixel_from_plane(tris.reshape(-1, 2), np.repeat(owner, 3), at)
    px = px.reshape(-1, 3, 2)
    tpage = at.page[owner]
    for p in range(at.n_pages):
        sel = tpage == p
        W, H = at.page_sizes[p]
        for cons in (False, True):
            cov = R.coverage(px[sel], W, H, ids=owner[sel], conservative=cons)
            assert cov.max() == 1          # no texel claimed by two faces
            t, y, x = R.texel_hits(px[sel], W, H, conservative=cons)
            f = owner[sel][t]
            o, s = at.offset[f], at.sizes[f]
            assert ((x >= o[:, 0]) & (x < o[:, 0] + s[:, 0])
                    & (y >= o[:, 1]) & (y < o[:, 1] + s[:, 1])).all()
    # full-rectangle faces cover exactly their w*h texel centres
    for f in range(len(sizes)):
        sq = px[owner == f]
        W, H = at.page_sizes[at.page[f]]
        t, y, x = R.texel_hits(sq, W, H)
        if len(sq) == 2 and np.allclose(sq[0, 1] - sq[0, 0], [sizes[f, 0] - 1, 0]):
            assert len(np.unique(y * W + x)) == sizes[f].prod()


@pytest.mark.parametrize("method", METHODS)
def test_chart_borders_on_integer_pixels(method):
    sizes = mixed_sizes(np.random.default_rng(11), 40)
    at = strict_pack(sizes, method, margin=2, max_size=1024)
    f = np.arange(len(sizes))
    lo = A.pixel_from_plane(np.full((len(f), 2), -0.5), f, at)
    hi = A.pixel_from_plane(sizes - 0.5, f, at)
    assert (lo == np.rint(lo)).all() and (hi == np.rint(hi)).all()
    assert (lo == at.offset).all() and (hi == at.offset + sizes).all()


# ------------------------------------------------------------- raster ---
def _clip_touches(tri, xx, yy):
    """Independent reference: does texel [xx,xx+1]x[yy,yy+1] meet the closed
    triangle?  Sutherland-Hodgman clipping of the triangle by the square."""
    poly = [np.asarray(v, float) for v in tri]
    for axis, val, sgn in [(0, xx, 1), (0, xx + 1, -1), (1, yy, 1), (1, yy + 1, -1)]:
        out = []
        for i in range(len(poly)):
            p, q = poly[i], poly[(i + 1) % len(poly)]
            pin = sgn * (p[axis] - val) >= -1e-12
            qin = sgn * (q[axis] - val) >= -1e-12
            if qin != pin:
                t = (val - p[axis]) / (q[axis] - p[axis])
                out.append(p + t * (q - p))
            if qin:
                out.append(q)
        poly = out
        if not poly:
            return False
    return True


def _random_tris(rng, n, W, H):
    centre = rng.uniform([-3, -3], [W + 3, H + 3], (n, 1, 2))
    return centre + rng.normal(0, 1, (n, 3, 2)) * rng.uniform(0.05, 6, (n, 1, 1))


def test_raster_centre_and_conservative_match_reference():
    rng = np.random.default_rng(12)
    W, H = 24, 18
    tris = _random_tris(rng, 80, W, H)
    tris[0] = [[2.5, 2.5], [6.5, 2.5], [2.5, 5.5]]         # vertices on centres
    tris[1] = [[3.0, 3.0], [3.0, 9.0], [3.0, 3.0]]         # degenerate
    ys, xs = np.mgrid[0:H, 0:W]
    c = np.stack([xs + 0.5, ys + 0.5], -1).reshape(-1, 2)
    ct, cy, cx = R.texel_hits(tris, W, H)
    kt, ky, kx = R.texel_hits(tris, W, H, conservative=True)
    got_c = set(zip(ct.tolist(), cy.tolist(), cx.tolist()))
    got_k = set(zip(kt.tolist(), ky.tolist(), kx.tolist()))
    ref_c, ref_k = set(), set()
    for k, (a, b, d) in enumerate(tris):
        # barycentric point-in-closed-triangle
        m = np.array([b - a, d - a]).T
        if abs(np.linalg.det(m)) > 1e-12:
            l = np.linalg.solve(m, (c - a).T).T
            ok = (l[:, 0] >= -1e-9) & (l[:, 1] >= -1e-9) & (l.sum(1) <= 1 + 1e-9)
            for i in np.flatnonzero(ok):
                ref_c.add((k, int(i // W), int(i % W)))
        lo = np.floor(tris[k].min(0)).astype(int) - 1
        hi = np.ceil(tris[k].max(0)).astype(int) + 1
        for yy in range(max(lo[1], 0), min(hi[1], H)):
            for xx in range(max(lo[0], 0), min(hi[0], W)):
                if _clip_touches(tris[k], xx, yy):
                    ref_k.add((k, yy, xx))
    got_c_nondeg = {h for h in got_c if h[0] != 1}
    assert got_c_nondeg == ref_c
    assert got_k == ref_k
    assert {(0, 2, x) for x in range(2, 7)} <= got_c      # closed boundary
    assert got_c >= got_c_nondeg and got_k >= got_c       # conservative ⊇ centre


def test_rasterize_ids_and_coverage():
    quad = np.array([[[0, 0], [8, 0], [8, 8]], [[0, 0], [8, 8], [0, 8]]], float)
    tris = np.concatenate([quad, quad + [4, 0]])           # second quad overlaps
    img = R.rasterize(tris, 16, 8, ids=[5, 5, 7, 7])
    assert img.shape == (8, 16)
    assert (img[:, :4] == 5).all() and (img[:, 4:12] == 7).all()  # later wins
    assert (img[:, 12:] == -1).all()
    cov = R.coverage(tris, 16, 8, ids=[5, 5, 7, 7])
    assert (cov[:, 4:8] == 2).all() and (cov[:, :4] == 1).all()
    cov_t = R.coverage(tris, 16, 8)                        # per triangle
    # closed triangles: the 8 centres on each quad's diagonal count twice
    assert cov_t.sum() == 2 * 64 + 2 * 8


def test_raster_big_triangle_in_strips():
    tri = np.array([[[0, 0], [3000, 0], [0, 3000]]], float)
    t, y, x = R.texel_hits(tri, 3000, 3000)
    # centres (x+.5)+(y+.5) <= 3000  <=>  x + y <= 2999
    assert len(t) == 3000 * 3001 // 2
    assert (x + y <= 2999).all()
