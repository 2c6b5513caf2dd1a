"""Tests of the occluded form factor (core/occlusion.py).

Closed forms are coded here: Howell's B-3 (element below a corner of a
parallel rectangle) combined over the corners of the visible rectangle, and
the straight-line geometry of a half-plane blocker.
"""
import math

import numpy as np
import pytest

from shadow_maps.core import occlusion, visibility

import scenes
from shadow_maps.core.formfactor import polygon_form_factors
from closed_forms import howell_b3  # noqa: E402  (tests/core helper)
from sample_fraction import occluded_fraction  # tests/core helper

BACKENDS = visibility.available_backends()


# --------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------

def rect_factor(x0, x1, y0, y1, c):
    """Parallel rectangle [x0,x1] x [y0,y1] at height c over the origin
    (receiver facing it): B-3 superposed over the four corners."""
    def G(x, y):
        if x == 0 or y == 0:
            return 0.0
        return math.copysign(1, x) * math.copysign(1, y) * howell_b3(abs(x), abs(y), c)
    return G(x1, y1) - G(x0, y1) - G(x1, y0) + G(x0, y0)


# --------------------------------------------------------------------------
# the half-blocked square emitter
# --------------------------------------------------------------------------
# Emitter: the square [-1, 1]^2 at z = 1, facing down.  Blocker: the
# zero-thickness half plane z = 0.5, x <= 0 (a 10 x 10 quad).  A receiver at
# (xp, yp, 0) facing up sees the blocker edge projected onto the emitter at
# x = -xp, so its visible part is the rectangle [max(-1, -xp), 1] x [-1, 1]
# (hidden for xp <= -1, fully visible for xp >= 1).

EMITTER = np.array([[-1.0, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1]])
BLOCKER = scenes.quad_grid([-5.0, -5, 0.5], [0, 10, 0], [5, 0, 0], 2, 2)
SCENE = np.concatenate([BLOCKER, scenes.quad_grid(EMITTER[0], EMITTER[1] - EMITTER[0],
                                                  EMITTER[3] - EMITTER[0])])


def visible_factor(xp, yp):
    x0 = max(-1.0, -xp)
    if x0 >= 1.0:
        return 0.0
    return rect_factor(x0 - xp, 1 - xp, -1 - yp, 1 - yp, 1.0)


def kernel_ratio(xp, yp, n=64):
    """max / mean of cos cos / r^2 over the emitter for a receiver."""
    g = (np.arange(n) + 0.5) / n * 2 - 1
    X, Y = np.meshgrid(g, g)
    k = 1.0 / ((X - xp) ** 2 + (Y - yp) ** 2 + 1.0) ** 2
    corners = [(sx, sy) for sx in (-1, 1) for sy in (-1, 1)]
    kmax = max(k.max(), max(1 / ((sx - xp) ** 2 + (sy - yp) ** 2 + 1) ** 2
                            for sx, sy in corners))
    return kmax / k.mean()


def receivers(n=41, ys=(0.0, 0.37)):
    xs = np.linspace(-2.0, 2.0, n)
    P = np.array([[x, y, 0.0] for y in ys for x in xs])
    N = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    return P, N


@pytest.fixture(scope="module", params=BACKENDS)
def tracer(request):
    return visibility.build(SCENE, request.param)


def test_closed_forms_match_howell():
    # the table in DESIGN.md section 2, and the full square = 4 corners
    assert abs(howell_b3(1, 1, 1) - 0.138532) < 1e-6
    assert abs(rect_factor(-1, 1, -1, 1, 1.0) - 4 * howell_b3(1, 1, 1)) < 1e-15
    F = polygon_form_factors(np.zeros((1, 3)), [[0, 0, 1.0]], EMITTER[None])[0, 0]
    assert abs(F - rect_factor(-1, 1, -1, 1, 1.0)) < 1e-12


def test_half_blocked_emitter(tracer):
    P, N = receivers()
    F0 = polygon_form_factors(P, N, EMITTER[None])[:, 0]
    F, frac, rays = occlusion.occluded_polygon_factors(
        P, N, EMITTER, tracer, min_samples=16, max_samples=1024, tol=0.0,
        unoccluded=F0, return_details=True)
    ref = np.array([visible_factor(x, y) for x, y, _ in P])
    xs = P[:, 0]
    lit = xs >= 1.0            # the edge's shadow falls at or beyond the emitter
    dark = xs <= -1.0
    pen = ~lit & ~dark
    # unshadowed: exactly the analytic value, after the first 16 rays
    assert np.array_equal(F[lit], F0[lit])
    assert np.all(rays[lit] == 16)
    np.testing.assert_allclose(F[lit], ref[lit], rtol=1e-12)
    # fully hidden: exactly 0
    assert np.all(F[dark] == 0.0) and np.all(rays[dark] == 16)
    # directly under the blocker edge: exactly half of the emitter is seen
    mid = np.flatnonzero((xs == 0.0) & (P[:, 1] == 0.0))[0]
    assert abs(ref[mid] - F0[mid] / 2) < 1e-15
    # penumbra: a (0,m,2)-net puts one point in every 1/n strip across the
    # blocker edge, so the weighted fraction is off by at most about one
    # sample's weight: |f - f_ref| <= 3 (k_max / k_mean) / n
    f_ref = ref[pen] / F0[pen]
    n = rays[pen]
    bound = np.array([3 * kernel_ratio(x, y) for x, y, _ in P[pen]]) / n
    err = np.abs(frac[pen] - f_ref)
    assert np.all(err <= bound), (err / bound).max()
    assert np.all(np.abs(F[pen] - ref[pen]) <= bound * F0[pen])
    # all but a thin-sliver receiver or two were refined (a sliver that all
    # of the first 16 rays miss stops early: documented, and within bound)
    assert (n == 1024).mean() > 0.9


def test_penumbra_converges(tracer):
    P, N = receivers(n=33, ys=(0.0, 0.21, 0.55))
    pen = np.abs(P[:, 0]) < 0.999
    P, N = P[pen], N[pen]
    F0 = polygon_form_factors(P, N, EMITTER[None])[:, 0]
    ref = np.array([visible_factor(x, y) for x, y, _ in P])
    errs = []
    for m in (16, 64, 256, 1024):
        F = occlusion.occluded_polygon_factors(P, N, EMITTER, tracer, max_samples=m,
                                               tol=0.0, unoccluded=F0)
        errs.append(np.sqrt(np.mean(((F - ref) / F0) ** 2)))
    assert errs[0] > errs[1] > errs[2] > errs[3]
    assert errs[3] < 0.1 * errs[0]
    assert errs[3] < 2e-3


def test_default_tolerance_and_analytic_from_formfactor(tracer):
    P, N = receivers(n=21)
    F = occlusion.occluded_polygon_factors(P, N, EMITTER, tracer)   # tol 0.01
    ref = np.array([visible_factor(x, y) for x, y, _ in P])
    F0 = polygon_form_factors(P, N, EMITTER[None])[:, 0]
    assert np.all(np.abs(F - ref) <= 0.03 * F0 + 1e-15)


def test_bit_identical_and_batch_independent(tracer):
    P, N = receivers(n=61)
    a = occlusion.occluded_polygon_factors(P, N, EMITTER, tracer, max_samples=256)
    b = occlusion.occluded_polygon_factors(P, N, EMITTER, tracer, max_samples=256)
    assert a.tobytes() == b.tobytes()
    # per-receiver sample sets depend on the receiver only, not its batch
    perm = np.random.default_rng(0).permutation(len(P))
    c = occlusion.occluded_polygon_factors(P[perm], N[perm], EMITTER, tracer,
                                           max_samples=256)
    assert c.tobytes() == a[perm].tobytes()
    d = occlusion.occluded_polygon_factors(P[:7], N[:7], EMITTER, tracer,
                                           max_samples=256)
    assert d.tobytes() == a[:7].tobytes()


# --------------------------------------------------------------------------
# occluded_fraction with light-provided samples
# --------------------------------------------------------------------------

def test_occluded_fraction_point_samples(tracer):
    P, N = receivers(n=17)
    rng = np.random.default_rng(3)
    S = np.column_stack([rng.uniform(-1, 1, 64), rng.uniform(-1, 1, 64), np.ones(64)])
    # segment receiver -> sample crosses z = 0.5 at x = (xp + xs) / 2
    vis = (P[:, None, 0] + S[None, :, 0]) / 2 >= 0
    w = rng.uniform(0.5, 2.0, 64)
    f = occluded_fraction(P, N, S, tracer, weights=w, min_samples=64)
    D = S[None] - P[:, None]
    ok = D[..., 2] > 0
    ref = (vis * w).sum(1) / w.sum()
    assert ok.all()
    np.testing.assert_allclose(f, ref, rtol=1e-12, atol=1e-15)
    # default kernel cos / r^2 (no sample normals), emitter normal kernel
    r2 = np.einsum("nkj,nkj->nk", D, D)
    for sn, k in ((None, D[..., 2] / r2 ** 1.5), ([0, 0, -1.0], D[..., 2] ** 2 / r2 ** 2)):
        f = occluded_fraction(P, N, S, tracer, sample_normals=sn,
                                        min_samples=64)
        np.testing.assert_allclose(f, (vis * k).sum(1) / k.sum(1), rtol=1e-12)


def test_occluded_fraction_directional(tracer):
    P, N = receivers(n=17)
    rng = np.random.default_rng(4)
    dirs = rng.normal([0.3, 0.0, 1.0], 0.1, (32, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    f = occluded_fraction(P, N, dirs, tracer, directional=True,
                                    min_samples=32)
    # ray from (xp, yp, 0) along d meets z = 0.5 at x = xp + 0.5 dx / dz
    xh = P[:, None, 0] + 0.5 * dirs[None, :, 0] / dirs[None, :, 2]
    yh = P[:, None, 1] + 0.5 * dirs[None, :, 1] / dirs[None, :, 2]
    hidden = (xh <= 0) & (xh >= -5) & (np.abs(yh) <= 5)
    # the emitter quad (z = 1, |x|, |y| <= 1) blocks the sun too
    xe = P[:, None, 0] + dirs[None, :, 0] / dirs[None, :, 2]
    ye = P[:, None, 1] + dirs[None, :, 1] / dirs[None, :, 2]
    hidden |= (np.abs(xe) <= 1) & (np.abs(ye) <= 1)
    k = dirs[None, :, 2] * np.ones((len(P), 1))
    ref = (~hidden * k).sum(1) / k.sum(1)
    np.testing.assert_allclose(f, ref, rtol=1e-12)


def test_adaptive_stops_early_for_agreeing_receivers(tracer):
    P, N = receivers(n=9)
    rng = np.random.default_rng(5)
    S = np.column_stack([rng.uniform(-1, 1, 256), rng.uniform(-1, 1, 256), np.ones(256)])
    f, rays = occluded_fraction(P, N, S, tracer, min_samples=16,
                                          return_rays=True)
    xs = P[:, 0]
    assert np.all(rays[np.abs(xs) > 1.0 + 1e-9] == 16)
    assert np.all(f[xs > 1.0 + 1e-9] == 1.0) and np.all(f[xs < -1.0 - 1e-9] == 0.0)
    assert np.all(rays[np.abs(xs) < 0.9] > 16)


# --------------------------------------------------------------------------
# no light through zero-thickness walls
# --------------------------------------------------------------------------

def box_receivers(lo, hi, rng):
    box = scenes.closed_box(lo, hi, n=4)
    P, N, _ = scenes.sample_surface_points(box.triangles, 1500, seed=7)
    for k in range(3):                      # exactly on the wall planes
        P[np.isclose(P[:, k], lo[k], atol=1e-9), k] = lo[k]
        P[np.isclose(P[:, k], hi[k], atol=1e-9), k] = hi[k]
    size = np.linalg.norm(hi - lo)
    extra_P, extra_N = [], []
    for x in (lo[0], hi[0]):
        for y in (lo[1], hi[1]):
            for z in (lo[2], hi[2]):
                c = np.array([x, y, z])
                inward = np.where(c == lo, 1.0, -1.0)
                for ax in range(3):         # the corner, with each wall's normal
                    n = np.zeros(3)
                    n[ax] = inward[ax]
                    extra_P.append(c)
                    extra_N.append(n)
                    for dist in (1e-9, 1e-7, 1e-5, 1e-3):   # near the corner
                        p = c + inward * dist * size * rng.uniform(0.5, 1.5, 3)
                        p[ax] = c[ax]
                        extra_P.append(p)
                        extra_N.append(n)
    # points on the twelve junction edges, with either wall's normal
    for _ in range(300):
        p = lo + rng.random(3) * (hi - lo)
        a, b = rng.choice(3, 2, replace=False)
        p[a] = lo[a] if rng.random() < 0.5 else hi[a]
        p[b] = lo[b] if rng.random() < 0.5 else hi[b]
        for ax in (a, b):
            n = np.zeros(3)
            n[ax] = 1.0 if p[ax] == lo[ax] else -1.0
            extra_P.append(p)
            extra_N.append(n)
    return box, np.concatenate([P, extra_P]), np.concatenate([N, extra_N])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("two_sided", [False, True])
def test_closed_box_has_no_leaks(backend, two_sided):
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([2.0, 1.5, 1.0])
    rng = np.random.default_rng(1)
    box, P, N = box_receivers(lo, hi, rng)
    tr = visibility.build(box.triangles, backend)
    c = 0.5 * (lo + hi)
    seen = 0
    for ax in range(3):
        for side in (-1, 1):
            # a square emitter outside each wall, facing the box
            ctr = c.copy()
            ctr[ax] = (lo[ax] - 0.5) if side < 0 else (hi[ax] + 0.5)
            u = np.zeros(3)
            v = np.zeros(3)
            u[(ax + 1) % 3] = 1.5
            v[(ax + 2) % 3] = 1.5
            quad = np.array([ctr - u - v, ctr + u - v, ctr + u + v, ctr - u + v])
            nrm = np.cross(quad[1] - quad[0], quad[2] - quad[0])
            if np.dot(nrm, c - ctr) < 0:
                quad = quad[::-1]
            F0 = polygon_form_factors(P, N, quad[None], two_sided=two_sided)[:, 0]
            seen += (F0 > 0).sum()
            F = occlusion.occluded_polygon_factors(P, N, quad, tr, two_sided=two_sided,
                                                   unoccluded=F0)
            assert np.all(F == 0.0), f"{(F != 0).sum()} receivers lit"
    assert seen > 2 * len(P)
    # point samples and a sun outside
    S = c + rng.normal(size=(64, 3)) * 3.0
    S = S[np.any((S < lo - 0.05) | (S > hi + 0.05), axis=1)]
    assert not occluded_fraction(P, N, S, tr, min_samples=len(S)).any()
    sun = rng.normal(size=(16, 3))
    sun /= np.linalg.norm(sun, axis=1, keepdims=True)
    assert not occluded_fraction(P, N, sun, tr, directional=True,
                                           min_samples=16).any()


def test_sobol_prefixes_are_nets():
    # every prefix of 2^m points has one point per 1/2^m strip in each axis
    for m in range(1, 11):
        n = 2 ** m
        shift = np.array([[0x12345678, 0x9ABCDEF0]], np.uint32)
        pts = occlusion.sobol_2d(0, n, shift)[0]
        for ax in range(2):
            assert np.array_equal(np.sort((pts[:, ax] * n).astype(int)), np.arange(n))
        # and in every 2^a x 2^(m-a) box
        a = m // 2
        ix = (pts[:, 0] * 2 ** a).astype(int)
        iy = (pts[:, 1] * 2 ** (m - a)).astype(int)
        cells = ix * 2 ** (m - a) + iy
        assert np.array_equal(np.sort(cells), np.arange(n))


def test_polygon_samples_area_uniform():
    tri = np.array([[0.0, 0, 0], [2, 0, 0], [0, 1, 0]])
    pent = np.array([[0.0, 0, 0], [2, 0, 0], [2.5, 1, 0], [1, 2, 0], [-0.5, 1, 0]])
    for poly in (tri, pent, EMITTER):
        pts = occlusion.polygon_samples(poly, 0, 4096)
        # centroid of area-uniform samples -> polygon's area centroid
        P = poly - poly[0]
        A, C = 0.0, np.zeros(3)
        for i in range(1, len(P) - 1):
            a = 0.5 * np.linalg.norm(np.cross(P[i], P[i + 1]))
            A += a
            C += a * (P[i] + P[i + 1]) / 3
        np.testing.assert_allclose(pts.mean(0), poly[0] + C / A, atol=3e-3)


def test_polygon_with_nearly_repeated_vertices_is_sampled(tracer):
    """A patch clipped at a triangle's corner can keep two vertices a rounding
    error apart (seen on a torus): its fan has a triangle of area ~1e-17 of
    either sign.  It is still convex; it is sampled like the clean polygon."""
    clean = np.array([[0.05, 0.89, 0.78], [0.11, 0.82, 0.81], [0.12, 0.91, 0.94],
                      [0.04, 0.97, 0.88]])
    e = 1e-16
    noisy = np.array([clean[0], clean[0] + [e, -e, e], clean[1], clean[2],
                      clean[2] + [-e, e, 0], clean[3]])
    for poly in (noisy, noisy[::-1]):
        a = occlusion.polygon_samples(poly, 0, 1024)
        b = occlusion.polygon_samples(clean if poly is noisy else clean[::-1], 0, 1024)
        np.testing.assert_allclose(a.mean(0), b.mean(0), atol=2e-3)
    P = np.array([[0.0, 0.5, 0.3]])
    N = np.array([[0.0, 0.6, 0.8]])
    f = occlusion.occluded_polygon_factors(P, N, noisy[::-1], tracer, two_sided=True)
    g = occlusion.occluded_polygon_factors(P, N, clean[::-1], tracer, two_sided=True)
    assert f[0] > 0 and f[0] == pytest.approx(g[0], rel=1e-9)
    with pytest.raises(ValueError, match="convex"):
        occlusion.polygon_samples(clean[[0, 2, 1, 3]], 0, 16)


def test_factor_matrix_equals_one_polygon_at_a_time():
    """occluded_factor_matrix traces parallelograms together: same samples, same
    factors as occluded_polygon_factors per polygon (up to the last bits of the
    batched unoccluded kernel); other polygons go one by one, bit for bit."""
    from shadow_maps.core.occlusion import occluded_factor_matrix
    rng = np.random.default_rng(5)
    floor = scenes.box((-1, -1, -0.01), (1, 1, 0.0))
    blocker = scenes.box((-0.2, -0.2, 0.3), (0.2, 0.2, 0.35))
    tr = visibility.build(np.concatenate([floor, blocker]))
    P = np.c_[rng.uniform(-0.8, 0.8, (300, 2)), np.zeros(300)]
    N = np.tile([0.0, 0.0, 1.0], (300, 1))
    quads = [np.array([[x, y, 0.8], [x, y + 0.3, 0.8], [x + 0.3, y + 0.3, 0.8],
                       [x + 0.3, y, 0.8]]) for x, y in rng.uniform(-0.6, 0.3, (6, 2))]
    tri = np.array([[0.0, 0.0, 0.7], [0.0, 0.4, 0.7], [0.4, 0.0, 0.7]])
    polys = quads + [tri]
    M = occluded_factor_matrix(P, N, polys, tr, min_samples=4, max_samples=16)
    for j, q in enumerate(polys):
        one = occlusion.occluded_polygon_factors(P, N, q, tr, min_samples=4, max_samples=16)
        if j < len(quads):
            np.testing.assert_allclose(M[:, j], one, rtol=1e-9, atol=1e-15)
        else:
            assert np.array_equal(M[:, j], one)
    assert (M[:, :len(quads)] < 0.999 * M[:, :len(quads)].max()).any()   # shadows seen
