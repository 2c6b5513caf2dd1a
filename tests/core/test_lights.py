"""Tests of the light-source factors (core/lights.py, core/area_lights.py) and the
test samplers (tests/core/light_records.py).

References are independent: brute-force quadrature of the defining
integrals, polygon meshes through the form-factor kernel with provable
inclusion bounds, and Blender's spot formula written out here.
"""
import math

import numpy as np
import pytest

from shadow_maps.core import area_lights as A
from shadow_maps.core import formfactor as ff
from shadow_maps.core import lights as L
from shadow_maps.core import polygon_arrays as pa
from shadow_maps.core.vectors import tangent_frames

import light_records as R  # noqa: E402  (tests/core helper: records and samplers)

PI = math.pi


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def cone_brute(theta, alpha, order=200):
    """Projected solid angle of a cone by quadrature.

    Inner integral over the azimuth about the cone axis in closed form,
    outer Gauss-Legendre in the polar angle beta, split at the kinks
    beta = |pi/2 - theta| where the horizon starts / stops cutting.
    """
    def ring(beta):
        A = math.cos(theta) * np.cos(beta)
        B = math.sin(theta) * np.sin(beta)
        out = np.where(A >= B, 2 * PI * A, 0.0)
        mid = (A < B) & (A > -B)
        Bs = np.where(B > 0, B, 1.0)
        r = np.clip(-A / Bs, -1, 1)
        val = 2 * (A * np.arccos(r) + np.sqrt(np.maximum(B * B - A * A, 0)))
        return np.where(mid, val, out) * np.sin(beta)

    cuts = sorted({0.0, alpha} | {b for b in (abs(PI / 2 - theta),) if 0 < b < alpha})
    x, w = np.polynomial.legendre.leggauss(order)
    total = 0.0
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        total += 0.5 * (hi - lo) * np.sum(w * ring(lo + 0.5 * (hi - lo) * (x + 1)))
    return total


def uv_sphere(c, R, n_lat=40, n_lon=80):
    th = np.linspace(0, PI, n_lat + 1)
    ph = np.linspace(0, 2 * PI, n_lon + 1)
    V = lambda t, p: c + R * np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])
    return np.array([[V(th[i], ph[j]), V(th[i + 1], ph[j]), V(th[i + 1], ph[j + 1]), V(th[i], ph[j + 1])]
                     for i in range(n_lat) for j in range(n_lon)])


def ngon(c, u, v, n, scale=1.0):
    p = np.arange(n) * 2 * PI / n
    return c + scale * (np.cos(p)[:, None] * u + np.sin(p)[:, None] * v)


def disk_quad(P, N, c, ne, a, nr=64, nphi=256):
    """Brute-force F to a disk: Gauss-Legendre in radius x trapezoid in angle."""
    t, b = tangent_frames(ne[None])
    x, w = np.polynomial.legendre.leggauss(nr)
    r = 0.5 * a * (x + 1)
    wr = 0.5 * a * w * r
    ph = np.arange(nphi) * 2 * PI / nphi
    pts = c + r[:, None, None] * (np.cos(ph)[None, :, None] * t[0] + np.sin(ph)[None, :, None] * b[0])
    d = pts - P
    r2 = np.einsum("...i,...i", d, d)
    cr = np.clip(d @ N, 0, None) / np.sqrt(r2)
    ce = np.clip(-(d @ ne), 0, None) / np.sqrt(r2)
    return float(np.sum(wr[:, None] * cr * ce / (PI * r2)) * 2 * PI / nphi)


# --------------------------------------------------------------------------
# cones, spheres, points
# --------------------------------------------------------------------------

def test_cone_projected_solid_angle_vs_quadrature():
    for alpha in (0.05, 0.3, 0.8, 1.3):
        for theta in np.linspace(0, PI, 23):
            ref = cone_brute(theta, alpha)
            got = L.cone_projected_solid_angle(math.cos(theta), math.sin(alpha))
            assert abs(got - ref) < 1e-8, (theta, alpha, got, ref)
    # fully above: pi sin^2 a cos t; the hemisphere-sized cone on the normal: pi
    assert L.cone_projected_solid_angle(1.0, 1.0) == pytest.approx(PI, abs=1e-15)
    ct = np.cos(np.linspace(0, 1.2, 9))
    assert np.allclose(L.cone_projected_solid_angle(ct, math.sin(0.3)), PI * math.sin(0.3) ** 2 * ct,
                       atol=1e-15)


def test_cone_is_continuous_across_the_horizon_cases():
    a = 0.4
    for edge in (PI / 2 - a, PI / 2 + a):
        t = edge + np.array([-1e-9, 0.0, 1e-9])
        v = L.cone_projected_solid_angle(np.cos(t), math.sin(a))
        assert np.ptp(v) < 1e-8


def test_sphere_factor_vs_polygon_sphere_bounds():
    c, R = np.array([0.3, -0.2, 0.5]), 1.0
    Q = uv_sphere(c, R)
    polys, _ = pa.pad_polygons(Q)
    ne, area, cen, rad = pa.polygon_geometry(polys)
    ok = area > 1e-12
    r_in = np.min(np.einsum("ij,ij->i", ne[ok], polys[ok, 0] - c))
    rng = np.random.default_rng(0)
    n_band = 0
    for _ in range(60):
        d = rng.uniform(1.3, 6)
        w = unit(rng.normal(size=3))
        P = c + d * w
        N = unit(rng.normal(size=3))
        F_mesh = ff.polygon_form_factors([P], [N], Q).sum()      # one-sided: seen faces only
        lo = L.sphere_form_factor([P], [N], c, r_in)[0]
        hi = L.sphere_form_factor([P], [N], c, R)[0]
        # projected solid angles grow with the (convex) body, horizon or not
        assert lo - 1e-12 <= F_mesh <= hi + 1e-12
        ct = -N @ w
        if ct > R / d:                                           # fully above: F ~ r^2
            assert hi - lo <= (1 - (r_in / R) ** 2) * hi + 1e-15
        elif ct > -R / d:
            n_band += 1
    assert n_band >= 5


def test_sphere_fully_above_closed_form_and_point_limit():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(500, 3)) * 3
    N = unit(rng.normal(size=(500, 3)))
    c, r = np.array([0.0, 0.0, 4.0]), 0.5
    d = c - P
    dist = np.linalg.norm(d, axis=1)
    ct = np.einsum("ij,ij->i", N, d) / dist
    above = ct > r / dist
    F = L.sphere_form_factor(P, N, c, r)
    assert np.allclose(F[above], (r / dist[above]) ** 2 * ct[above], rtol=1e-13, atol=0)
    # point light: radius 0 is the cosine law; a sphere light is the same where above
    G0 = L.point_light_factor(P, N, c, 0.0)
    assert np.allclose(G0, np.maximum(ct, 0) / dist ** 2, rtol=1e-13, atol=0)
    Gr = L.point_light_factor(P, N, c, r)
    assert np.allclose(Gr[above], G0[above], rtol=1e-12, atol=0)
    # tiny radius -> point law everywhere (the straddling band shrinks)
    Gt = L.point_light_factor(P, N, c, 1e-6)
    assert np.allclose(Gt, G0, rtol=1e-5, atol=1e-12)
    # inside the sphere the receiver sees radiance from its whole hemisphere
    assert L.sphere_form_factor([[0, 0, 3.9]], [[1, 0, 0]], c, r)[0] == 1.0
    assert L.point_light_factor([c], [[0, 0, 1]], c, 0.0)[0] == 0.0


def test_spot_mask_values():
    pos, axis = np.zeros(3), np.array([0, 0, -1.0])
    size, blend = math.radians(60), 0.4
    c0 = math.cos(size / 2)
    smooth = lambda x: x * x * (3 - 2 * x)

    def at(cos_angle):
        s = math.sqrt(1 - cos_angle * cos_angle)
        return np.array([[s, 0, -cos_angle]]) * 2.0

    assert L.spot_mask(at(1.0), pos, axis, size, blend)[0] == 1.0          # centre
    assert L.spot_mask(at(c0), pos, axis, size, blend)[0] == pytest.approx(0, abs=1e-12)  # edge
    assert L.spot_mask(at(c0 - 0.01), pos, axis, size, blend)[0] == 0.0    # outside
    for x in (0.1, 0.25, 0.5, 0.9):
        c = c0 + x * (1 - c0) * blend
        assert L.spot_mask(at(c), pos, axis, size, blend)[0] == pytest.approx(smooth(x), abs=1e-9)
    c = c0 + 1.01 * (1 - c0) * blend                                         # past the blend
    assert L.spot_mask(at(c), pos, axis, size, blend)[0] == 1.0
    # blend 0: a hard edge
    assert L.spot_mask(at(c0 + 1e-6), pos, axis, size, 0.0)[0] == 1.0
    assert L.spot_mask(at(c0 - 1e-6), pos, axis, size, 0.0)[0] == 0.0
    # the spot factor is the point factor times the mask
    rng = np.random.default_rng(2)
    P = rng.normal(size=(200, 3)) - [0, 0, 3]
    N = unit(rng.normal(size=(200, 3)))
    G = L.spot_light_factor(P, N, pos, axis, size, blend, radius=0.2)
    assert np.allclose(G, L.point_light_factor(P, N, pos, 0.2) * L.spot_mask(P, pos, axis, size, blend))


# --------------------------------------------------------------------------
# sun
# --------------------------------------------------------------------------

def test_sun_factor_closed_form_and_far_disk():
    rng = np.random.default_rng(3)
    to_sun = unit([0.3, -0.4, 1.0])
    N = unit(rng.normal(size=(400, 3)))
    ct = N @ to_sun
    assert np.allclose(L.sun_light_factor(N, to_sun, 0.0), np.maximum(ct, 0), atol=0)
    ang = math.radians(8.0)
    d = ang / 2
    G = L.sun_light_factor(N, to_sun, ang)
    above = ct > math.sin(d)
    assert np.allclose(G[above], ct[above], rtol=1e-13, atol=0)
    assert np.all(G >= 0) and np.all(G <= 1 + 1e-12)
    # a far disk at distance D, radius D tan d, facing the receiver subtends
    # the same cone: G = F_disk / sin^2 d, exactly, for every normal
    D = 1e3
    c = D * to_sun
    Fd = A.disk_form_factor(np.zeros((400, 3)), N, c, -to_sun, D * math.tan(d))
    full = above | (ct < -math.sin(d))
    assert np.allclose(Fd[full] / math.sin(d) ** 2, G[full], rtol=1e-9, atol=1e-12)
    # horizon band: the disk falls back to a clipped polygon; bound by the
    # inscribed and circumscribed polygons' factors
    t, b = tangent_frames(-to_sun[None])
    n = 256
    R = D * math.tan(d)
    ins = ngon(c, t[0] * R, b[0] * R, n)
    cir = ngon(c, t[0] * R, b[0] * R, n, 1 / math.cos(PI / n))
    band = ~full
    assert band.sum() > 5
    Fi = ff.polygon_form_factors(np.zeros((band.sum(), 3)), N[band], ins[None])[:, 0]
    Fc = ff.polygon_form_factors(np.zeros((band.sum(), 3)), N[band], cir[None])[:, 0]
    g = G[band] * math.sin(d) ** 2
    assert np.all(Fi - 1e-12 <= g) and np.all(g <= Fc + 1e-12)


# --------------------------------------------------------------------------
# area lights
# --------------------------------------------------------------------------

def light_matrix(rng, scale=(1, 1, 1)):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    M = np.eye(4)
    M[:3, :3] = q * np.asarray(scale, float)
    M[:3, 3] = rng.normal(size=3)
    return M


def test_area_rect_is_the_kernel_and_emits_along_minus_z():
    rng = np.random.default_rng(4)
    for mirror in (1, -1):
        M = light_matrix(rng, (1.0, 2.0, mirror * 1.0))
        sx, sy = 0.8, 0.3
        corners = np.array([[-sx / 2, -sy / 2, 0, 1], [sx / 2, -sy / 2, 0, 1],
                            [sx / 2, sy / 2, 0, 1], [-sx / 2, sy / 2, 0, 1]]) @ M.T
        front = -M[:3, 2] / np.linalg.norm(M[:3, 2])
        poly = corners[:, :3]
        if np.cross(poly[1] - poly[0], poly[2] - poly[0]) @ front < 0:
            poly = poly[::-1]
        P = M[:3, 3] + rng.normal(size=(300, 3)) * 2
        N = unit(rng.normal(size=(300, 3)))
        F = A.area_light_factor(P, N, M, "RECTANGLE", sx, sy)
        ref = ff.polygon_form_factors(P, N, poly[None])[:, 0]
        assert np.allclose(F, ref, atol=1e-15)
        side = (P - M[:3, 3]) @ front
        assert np.all(F[side < -1e-9] == 0) and np.any(F[side > 0] > 0)
        # SQUARE ignores size_y
        Fs = A.area_light_factor(P, N, M, "SQUARE", sx, 5.0)
        assert np.allclose(Fs, A.area_light_factor(P, N, M, "RECTANGLE", sx, sx), atol=1e-15)


def test_area_disk_exact_b12_and_quadrature():
    # coaxial: B-12, r^2 / (h^2 + r^2)
    M = np.eye(4)
    a = 0.75
    h = np.array([0.1, 0.5, 1.0, 4.0])
    P = np.c_[np.zeros((4, 2)), -h]
    F = A.area_light_factor(P, np.tile([0, 0, 1.0], (4, 1)), M, "DISK", 2 * a)
    assert np.allclose(F, a * a / (h * h + a * a), rtol=1e-13, atol=0)
    # off axis, tilted receivers fully in front: brute-force quadrature
    rng = np.random.default_rng(5)
    c, ne = np.array([0.2, 0.1, 0.0]), unit([0.2, -0.1, 1.0])
    n_ok = 0
    for _ in range(60):
        Pp = c + np.r_[rng.uniform(-2, 2, 2), rng.uniform(0.3, 2)]
        Nn = unit(-ne + 0.4 * rng.normal(size=3))
        t, b = tangent_frames(ne[None])
        rim = c + a * (np.cos(np.linspace(0, 2 * PI, 400))[:, None] * t[0]
                       + np.sin(np.linspace(0, 2 * PI, 400))[:, None] * b[0])
        if ((rim - Pp) @ Nn).min() <= 1e-6 or (Pp - c) @ ne <= 0:
            continue
        got = A.disk_form_factor([Pp], [Nn], c, ne, a)[0]
        assert abs(got - disk_quad(Pp, Nn, c, ne, a)) < 1e-10
        n_ok += 1
    assert n_ok > 20


def test_area_disk_and_ellipse_polygon_error_bounds():
    # where the polygon stands in (straddling disks, ellipses) its error is
    # bounded by the inscribed / circumscribed polygons
    rng = np.random.default_rng(6)
    M = light_matrix(rng)
    M3, c = M[:3, :3], M[:3, 3]
    front = -M3[:, 2]
    for shape, sx, sy in (("DISK", 1.0, 1.0), ("ELLIPSE", 1.2, 0.4)):
        u, v = M3[:, 0] * sx / 2, M3[:, 1] * sy / 2
        n = A.DISK_SIDES
        ins = ngon(c, u, v, n)
        cir = ngon(c, u, v, n, 1 / math.cos(PI / n))
        if np.cross(ins[1] - ins[0], ins[2] - ins[0]) @ front < 0:
            ins, cir = ins[::-1], cir[::-1]
        P = c + rng.normal(size=(400, 3)) * 0.8
        N = unit(rng.normal(size=(400, 3)))
        P = P[(P - c) @ front > 0.05]
        N = N[: len(P)]
        F = A.area_light_factor(P, N, M, shape, sx, sy)
        Fi = ff.polygon_form_factors(P, N, ins[None])[:, 0]
        Fc = ff.polygon_form_factors(P, N, cir[None])[:, 0]
        # inclusion bounds hold for the visible (clipped) parts as well
        assert np.all(F >= Fi - 1e-12) and np.all(F <= Fc + 1e-12)
        assert np.max(Fc - Fi) < 2e-2


def test_disk_exact_agrees_with_fine_polygon_away_from_rim():
    rng = np.random.default_rng(7)
    c, ne, a = np.zeros(3), np.array([0, 0, 1.0]), 1.0
    t, b = tangent_frames(ne[None])
    P = np.c_[rng.uniform(-2, 2, (3000, 2)), rng.uniform(0.1, 3, 3000)]
    N = unit(rng.normal(size=(3000, 3)))
    low = -np.einsum("ij,ij->i", P - c, N) - a * np.sqrt(1 - (N @ ne) ** 2)
    P, N = P[low > 0], N[low > 0]
    Fe = A.disk_form_factor(P, N, c, ne, a)
    poly = ngon(c, t[0] * a, b[0] * a, 2048, math.sqrt(2 * PI / (2048 * math.sin(2 * PI / 2048))))
    Fp = ff.polygon_form_factors(P, N, poly[None])[:, 0]
    assert np.max(np.abs(Fe - Fp)) < 1e-6


# --------------------------------------------------------------------------
# samples
# --------------------------------------------------------------------------

def test_hammersley_is_stratified():
    for n in (1, 7, 64, 100):
        h = R.hammersley(n)
        assert h.shape == (n, 2) and h.min() > 0 and h.max() < 1
        # one point per column stratum, and the row strata of 2^b are hit once
        assert np.array_equal(np.floor(h[:, 0] * n), np.arange(n))
        b = max(1, math.ceil(math.log2(max(n, 2))))
        assert len(np.unique(np.floor(h[:, 1] * 2 ** b))) == n
    assert np.array_equal(R.hammersley(16), R.hammersley(16))          # deterministic


def test_area_samples_lie_on_the_light_and_integrate():
    rng = np.random.default_rng(8)
    M = light_matrix(rng, (1.5, 0.7, 1.0))
    Minv = np.linalg.inv(M)
    for shape, sx, sy in (("SQUARE", 1.0, 3.0), ("RECTANGLE", 1.0, 0.5), ("DISK", 0.8, 9.0),
                          ("ELLIPSE", 1.2, 0.6)):
        S = R.area_light_samples(M, shape, sx, sy, 256)
        assert S.shape == (256, 3)
        loc = np.c_[S, np.ones(256)] @ Minv.T
        assert np.allclose(loc[:, 2], 0, atol=1e-12)
        ey = sy if shape in ("RECTANGLE", "ELLIPSE") else sx
        x, y = loc[:, 0] / (sx / 2), loc[:, 1] / (ey / 2)
        if shape in ("SQUARE", "RECTANGLE"):
            assert np.all(np.abs(x) <= 1) and np.all(np.abs(y) <= 1)
        else:
            assert np.all(x * x + y * y <= 1 + 1e-12)
        # a sample estimate of the unoccluded factor converges to the kernel
        P = M[:3, 3] - 1.5 * M[:3, 2] / np.linalg.norm(M[:3, 2]) + [0.1, 0.2, 0.0]
        Nn = unit(M[:3, 3] - P)
        poly = A.area_light_polygon(M, shape, sx, sy, n_sides=512)
        ne, area, _, _ = pa.polygon_geometry(poly[None])
        d = S - P
        r2 = np.einsum("ij,ij->i", d, d)
        est = np.mean((d @ Nn) * np.abs(d @ ne[0]) / (PI * r2 * r2)) * area[0]
        ref = ff.polygon_form_factor(P, Nn, poly)
        assert abs(est - ref) < 2e-3 * ref


def test_polygon_and_sphere_samples():
    tri = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0.0]])
    quad = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0.0]])
    S = R.polygon_samples(quad, 50)
    assert S.shape == (50, 3) and np.all((S[:, 0] >= 0) & (S[:, 0] <= 2) & (S[:, 1] >= 0) & (S[:, 1] <= 1))
    assert np.allclose(S.mean(0), [1, 0.5, 0], atol=0.05)
    St = R.polygon_samples(tri, 40)
    assert np.all(St[:, 0] / 2 + St[:, 1] <= 1 + 1e-12)
    c, r = np.array([1.0, 2, 3]), 0.5
    Ss = R.sphere_samples(c, r, 300)
    assert np.allclose(np.linalg.norm(Ss - c, axis=1), r)
    assert np.allclose(Ss.mean(0), c, atol=5e-3)
    P = np.array([[1.0, 2, 6], [4, 2, 3], [1.0, 2.1, 3.1]])            # last one inside
    V = R.sphere_visible_samples(P, c, r, 64)
    assert V.shape == (3, 64, 3)
    assert np.allclose(np.linalg.norm(V[:2] - c, axis=2), r)
    # visible from P: (x - c).(P - c) >= r^2
    vis = np.einsum("nkj,nj->nk", V[:2] - c, P[:2] - c)
    assert np.all(vis >= r * r - 1e-9)
    assert np.allclose(V[2], c)


def test_sun_directions_and_dispatch():
    to_sun = unit([0.2, 0.5, 1.0])
    D = R.sun_directions(to_sun, math.radians(10), 128)
    assert D.shape == (128, 3) and np.allclose(np.linalg.norm(D, axis=1), 1)
    assert np.all(D @ to_sun >= math.cos(math.radians(5)) - 1e-12)
    assert np.allclose(unit(D.mean(0)), to_sun, atol=1e-3)
    assert np.allclose(R.sun_directions(to_sun, 0.0, 4), to_sun)
    rng = np.random.default_rng(9)
    P = rng.normal(size=(20, 3))
    N = unit(rng.normal(size=(20, 3)))
    lights = [R.PointLight([0, 0, 3], 0.2), R.SpotLight([0, 0, 3], [0, 0, -1], 1.0, 0.2, 0.1),
              R.SunLight(to_sun, 0.1), R.AreaLight(np.eye(4), "disk", 0.5)]
    refs = [L.point_light_factor(P, N, [0, 0, 3], 0.2),
            L.spot_light_factor(P, N, [0, 0, 3], [0, 0, -1], 1.0, 0.2, 0.1),
            L.sun_light_factor(N, to_sun, 0.1),
            A.area_light_factor(P, N, np.eye(4), "DISK", 0.5)]
    for lt, ref in zip(lights, refs):
        assert np.array_equal(R.light_factor(lt, P, N), ref)
    assert R.emitter_samples(lights[0], 8).shape == (8, 3)
    assert R.emitter_samples(lights[0], 8, points=P).shape == (20, 8, 3)
    assert R.emitter_samples(R.PointLight([1, 2, 3]), 4, points=P).shape == (20, 4, 3)
    assert R.emitter_samples(lights[2], 8).shape == (8, 3)
    assert R.emitter_samples(lights[3], 8).shape == (8, 3)
    with pytest.raises(TypeError):
        R.light_factor(object(), P, N)
