"""Tests of the analytic point-to-polygon form factor (core/formfactor.py, its edge
sums core/formfactor_edges.py, padded polygons core/polygon_arrays.py).

Every reference value is computed here from its own formula (Howell's
catalogue, brute-force Gauss-Legendre integration of the defining integral,
an independent per-polygon clip), not copied from a run of the kernel.
"""
import math

import numpy as np
import pytest

from shadow_maps.core import formfactor as ff
from shadow_maps.core import formfactor_edges as edges
from shadow_maps.core import polygon_arrays as pa
from closed_forms import howell_b3, howell_b4  # noqa: E402  (tests/core helper)

PI = math.pi


# --------------------------------------------------------------------------
# references
# --------------------------------------------------------------------------

def b4_polygon(a, b, c):
    """Receiver at the origin, normal +z; emitter in the plane y = c, facing -y."""
    return np.array([[0, c, 0], [b, c, 0], [b, c, a], [0, c, a]], float)


def b3_polygon(a, b, c):
    """Receiver at the origin, normal +z; a x b rectangle at z = c, facing -z."""
    return np.array([[0, 0, c], [0, b, c], [a, b, c], [a, 0, c]], float)


def gl_rect(P, N, corner, u, v, order=48, n_e=None):
    """Brute-force F over the parallelogram corner + s u + t v (s, t in [0,1]).

    Gauss-Legendre product rule of (1/pi) cos_r cos_e / r^2; cos_r is clamped
    at 0 (the receiver's hemisphere), the emitter's normal faces P.
    """
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (x + 1), 0.5 * w
    s, t = np.meshgrid(x, x, indexing="ij")
    W = np.outer(w, w)
    pts = corner + s[..., None] * u + t[..., None] * v
    cr = np.cross(u, v)
    dA = np.linalg.norm(cr)
    ne = cr / dA if n_e is None else n_e
    d = pts - P
    r2 = np.einsum("...i,...i", d, d)
    r = np.sqrt(r2)
    cos_r = np.clip(d @ N / r, 0, None)
    cos_e = np.abs(d @ ne) / r
    return float(np.sum(W * cos_r * cos_e / (PI * r2)) * dA)


def clip_reference(poly, P, N):
    """Sutherland-Hodgman of one polygon against {x : N.(x - P) >= 0}."""
    out = []
    K = len(poly)
    for i in range(K):
        a, b = poly[i], poly[(i + 1) % K]
        da, db = N @ (a - P), N @ (b - P)
        if da >= 0:
            out.append(a)
        if (da >= 0) != (db >= 0):
            t = da / (da - db)
            out.append(a + t * (b - a))
    return np.array(out)


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def box_faces(lo, hi):
    """Six faces of an axis box, each oriented so its front faces inside."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    faces = []
    for ax in range(3):
        o = [a for a in range(3) if a != ax]
        for val, inward in ((lo[ax], 1.0), (hi[ax], -1.0)):
            q = []
            for su, sv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = np.zeros(3)
                p[ax] = val
                p[o[0]] = (lo, hi)[su][o[0]]
                p[o[1]] = (lo, hi)[sv][o[1]]
                q.append(p)
            q = np.array(q)
            if np.cross(q[1] - q[0], q[2] - q[0])[ax] * inward < 0:
                q = q[::-1]
            faces.append(q)
    return np.array(faces)


# --------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------

def test_howell_b3_printed_values():
    for (a, b, c), ref in (((1, 1, 1), 0.138532), ((2, 1, 1), 0.167375),
                           ((1, 1, 2), 0.059864)):
        assert abs(howell_b3(a, b, c) - ref) < 5e-7
        F = ff.polygon_form_factor([0, 0, 0], [0, 0, 1], b3_polygon(a, b, c))
        assert abs(F - ref) < 5e-7


def test_howell_b3_many_ratios_and_poses():
    rng = np.random.default_rng(3)
    vals = (0.05, 0.3, 1.0, 2.5, 10.0)
    cases = [(a, b, c) for a in vals for b in vals for c in (0.1, 1.0, 7.0)]
    polys = np.array([b3_polygon(a, b, c) for a, b, c in cases])
    ref = np.array([howell_b3(a, b, c) for a, b, c in cases])
    F = ff.polygon_form_factors([[0, 0, 0]], [[0, 0, 1]], polys)[0]
    assert np.max(np.abs(F - ref)) < 1e-9
    # the same configurations moved by rigid motions (far from the origin too)
    for shift in (0.0, 30.0, 1e3):
        Rm = random_rotation(rng)
        t = rng.normal(size=3) * shift
        Fm = ff.polygon_form_factors([t], [Rm @ [0, 0, 1]], polys @ Rm.T + t)[0]
        assert np.max(np.abs(Fm - ref)) < 1e-9 * max(1.0, shift / 10)


def test_howell_b4_formula_vs_quadrature_and_kernel():
    cases = [(1, 1, 1), (2, 1, 1), (1, 2, 1), (1, 1, 0.2), (0.3, 2, 1.5), (5, 0.5, 2)]
    P, N = np.zeros(3), np.array([0.0, 0.0, 1.0])
    polys = np.array([b4_polygon(*c) for c in cases])
    F = ff.polygon_form_factors([P], [N], polys)[0]
    for (a, b, c), f in zip(cases, F):
        ref = howell_b4(a, b, c)
        quad = gl_rect(P, N, np.array([0, c, 0.0]), np.array([b, 0, 0.0]),
                       np.array([0, 0, a + 0.0]), order=64)
        assert abs(quad - ref) < 1e-9, (a, b, c)
        assert abs(f - ref) < 1e-9, (a, b, c)


def test_unit_hemicube_faces_exact():
    top_ref = 4 * howell_b3(1, 1, 1)
    side_ref = 2 * howell_b4(1, 1, 1)          # split at the side's middle
    assert abs(top_ref - 0.554126) < 1e-6
    assert abs(side_ref - 0.111468) < 1e-6
    assert abs(top_ref + 4 * side_ref - 1) < 1e-12
    top = np.array([[-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1]], float)
    sides = []
    for ang in range(4):
        c, s = math.cos(ang * PI / 2), math.sin(ang * PI / 2)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        sides.append(np.array([[1, -1, 0], [1, -1, 1], [1, 1, 1], [1, 1, 0]], float) @ Rz.T)
    F = ff.polygon_form_factors([[0, 0, 0]], [[0, 0, 1]], np.array([top] + sides))[0]
    assert abs(F[0] - top_ref) < 1e-9
    assert np.max(np.abs(F[1:] - side_ref)) < 1e-9
    assert abs(F.sum() - 1) < 1e-12


def test_coaxial_disk_b12_polygon_bounds():
    # inscribed regular n-gon: contains the disk of radius a cos(pi/n) and is
    # inside the disk of radius a, and F grows with the emitter (integrand > 0)
    b12 = lambda r, h: r * r / (h * h + r * r)
    for a, h, n in ((1.0, 1.0, 256), (0.5, 2.0, 128), (3.0, 0.5, 512)):
        phi = -np.arange(n) * 2 * PI / n          # clockwise from above: faces -z
        poly = np.c_[a * np.cos(phi), a * np.sin(phi), np.full(n, h)]
        F = ff.polygon_form_factor([0, 0, 0], [0, 0, 1], poly)
        lo, hi = b12(a * math.cos(PI / n), h), b12(a, h)
        assert lo - 1e-12 <= F <= hi + 1e-12
        # stated error bound of the polygon approximation
        assert abs(F - hi) <= hi - lo
        assert hi - lo < 2.5 * (PI / n) ** 2


def _uv_sphere(R, n_lat, n_lon):
    """Quads (and polar triangles as degenerate quads), outward fronts."""
    th = np.linspace(0, PI, n_lat + 1)
    ph = np.linspace(0, 2 * PI, n_lon + 1)
    V = lambda t, p: R * np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])
    quads = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b = V(th[i], ph[j]), V(th[i + 1], ph[j])
            c, d = V(th[i + 1], ph[j + 1]), V(th[i], ph[j + 1])
            quads.append([a, b, c, d])             # counter-clockwise from outside
    return np.array(quads)


def test_sphere_polygon_mesh_bounds():
    R = 1.0
    Q = _uv_sphere(R, 48, 96)
    polys, counts = pa.pad_polygons(Q)
    ne, area, cen, rad = pa.polygon_geometry(polys)
    ok = area > 1e-12
    assert np.all(np.einsum("ij,ij->i", ne[ok], cen[ok]) > 0)     # outward fronts
    r_in = np.min(np.einsum("ij,ij->i", ne[ok], polys[ok, 0]))    # inscribed radius
    for d, tilt in ((3.0, 0.0), (5.0, 0.6), (2.0, 0.3)):
        P = np.array([0, 0, -d])
        N = np.array([math.sin(tilt), 0, math.cos(tilt)])
        assert math.cos(tilt) > R / d               # fully above the horizon
        F = ff.polygon_form_factors([P], [N], Q).sum()
        exact = lambda r: (r / d) ** 2 * math.cos(tilt)
        assert exact(r_in) - 1e-12 <= F <= exact(R) + 1e-12
        assert abs(F - exact(R)) / exact(R) < 2e-3


def parallelogram(o, u, v):
    o, u, v = (np.asarray(a, float) for a in (o, u, v))
    return np.array([o, o + u, o + u + v, o + v])


def test_reciprocity_by_quadrature():
    # A_i F_ij = integral over i of the point factor to j; compare both ways
    x, w = np.polynomial.legendre.leggauss(20)
    x, w = 0.5 * (x + 1), 0.5 * w
    s, t = [a.ravel() for a in np.meshgrid(x, x, indexing="ij")]
    W = np.outer(w, w).ravel()

    def side_integral(pi, pj):
        o, u, v = pi[0], pi[1] - pi[0], pi[3] - pi[0]
        cr = np.cross(u, v)
        n = unit(cr)
        pts = o + s[:, None] * u + t[:, None] * v
        F = ff.polygon_form_factors(pts, np.tile(n, (len(pts), 1)), pj[None])[:, 0]
        return float(np.sum(W * F) * np.linalg.norm(cr))

    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)        # faces +z
    pairs = [
        (sq, (sq + [0.3, 0.2, 1.0])[::-1]),                                   # parallel, offset
        (sq, np.array([[0, 1.5, 0.2], [2, 1.5, 0.2], [2, 1.5, 1.4], [0, 1.5, 1.4]])),  # perpendicular
        (np.array([[0, 0, 0], [2, 0, 0], [2, 0.5, 0], [0, 0.5, 0]], float),
         parallelogram([0.2, -0.3, 1.0], [1.3, 0.2, 0.3], [-0.1, 1.4, 0.5])),   # tilted, skew
        (parallelogram([0, 0, 0], [1, 0.2, 0.1], [0.1, 0.8, -0.2]),
         parallelogram([1.5, 0.2, 0.3], [0.2, 1.1, 0.4], [0.3, -0.2, 1.2])),     # both tilted
    ]
    for pi, pj in pairs:
        # orient j to face i's centroid and i to face j's, one-sided
        ci, cj = pi.mean(0), pj.mean(0)
        if np.cross(pi[1] - pi[0], pi[2] - pi[0]) @ (cj - ci) < 0:
            pi = pi[::-1]
        if np.cross(pj[1] - pj[0], pj[2] - pj[0]) @ (ci - cj) < 0:
            pj = pj[::-1]
        # quadrature over a parallelogram needs p0, p1, p3 as its corners
        a, b = side_integral(pi, pj), side_integral(pj, pi)
        assert a > 1e-3
        assert abs(a - b) / a < 2e-6, (a, b)


def test_closed_box_sums_to_one():
    rng = np.random.default_rng(7)
    for lo, hi in (((0, 0, 0), (1, 1, 1)), ((-2, 0.5, 1), (3, 1.0, 4))):
        faces = box_faces(lo, hi)
        Rm = random_rotation(rng)
        t = rng.normal(size=3) * 5
        P = rng.uniform(np.add(lo, 1e-3), np.subtract(hi, 1e-3), (3000, 3))
        N = unit(rng.normal(size=(3000, 3)))
        for two in (False, True):
            F = ff.polygon_form_factors(P @ Rm.T + t, N @ Rm.T, faces @ Rm.T + t,
                                        two_sided=two)
            assert np.max(np.abs(F.sum(1) - 1)) < 1e-9
            assert F.min() >= 0


# --------------------------------------------------------------------------
# the clip
# --------------------------------------------------------------------------

def test_straddling_equals_brute_force_visible_part():
    # rectangle at z = 1 over x in [-1, 2], y in [-1, 1], facing down; the
    # receiver at the origin looks along +x: only x >= 0 is visible
    P, N = np.zeros(3), np.array([1.0, 0, 0])
    poly = np.array([[-1, -1, 1], [-1, 1, 1], [2, 1, 1], [2, -1, 1]], float)
    F = ff.polygon_form_factor(P, N, poly)
    quad = gl_rect(P, N, np.array([0, -1, 1.0]), np.array([2, 0, 0.0]),
                   np.array([0, 2, 0.0]), order=64)
    assert abs(F - quad) < 1e-9
    # and tilted 30 degrees about y: the clip line x = z tan(30) stays parallel
    c, s = math.cos(PI / 6), math.sin(PI / 6)
    N2 = np.array([c, 0, -s])
    x0 = math.tan(PI / 6)                 # N2 . (x, y, 1) >= 0  <=>  x >= tan 30
    quad2 = gl_rect(P, N2, np.array([x0, -1, 1.0]), np.array([2 - x0, 0, 0.0]),
                    np.array([0, 2, 0.0]), order=64)
    assert abs(ff.polygon_form_factor(P, N2, poly) - quad2) < 1e-9


def test_straddling_equals_manually_clipped_polygon():
    rng = np.random.default_rng(11)
    n_checked = 0
    for _ in range(300):
        K = int(rng.integers(3, 7))
        # random convex polygon: points on an ellipse, random pose
        ang = np.sort(rng.uniform(0, 2 * PI, K))
        loc = np.c_[rng.uniform(0.3, 2) * np.cos(ang), rng.uniform(0.3, 2) * np.sin(ang), np.zeros(K)]
        Rm = random_rotation(rng)
        poly = loc @ Rm.T + rng.normal(size=3)
        P = rng.normal(size=3) * 0.5
        N = unit(rng.normal(size=3))
        d = (poly - P) @ N
        if not (d.min() < -1e-3 and d.max() > 1e-3):
            continue
        clipped = clip_reference(poly, P, N)
        for two in (False, True):
            F = ff.polygon_form_factor(P, N, poly, two_sided=two)
            Fc = ff.polygon_form_factor(P, N, clipped, two_sided=two) if len(clipped) >= 3 else 0.0
            assert abs(F - Fc) < 1e-12
        n_checked += 1
    assert n_checked > 100


def test_nonconvex_l_shape_equals_two_rectangles():
    # L-shape at z = 1 facing down, and the same as two rectangles
    L2 = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    L = np.c_[L2, np.ones(6)][::-1]
    r1 = np.c_[np.array([[0, 0], [2, 0], [2, 1], [0, 1]], float), np.ones(4)][::-1]
    r2 = np.c_[np.array([[0, 1], [1, 1], [1, 2], [0, 2]], float), np.ones(4)][::-1]
    rng = np.random.default_rng(5)
    P = np.c_[rng.uniform(-1, 3, (200, 2)), rng.uniform(-0.5, 0.9, 200)]
    N = unit(np.c_[rng.normal(size=(200, 2)), rng.uniform(-0.2, 1, 200)])
    polys = np.zeros((3, 6, 3))
    polys[0] = L
    polys[1, :4], polys[2, :4] = r1, r2
    F = ff.polygon_form_factors(P, N, polys, counts=[6, 4, 4])
    assert np.max(np.abs(F[:, 0] - F[:, 1] - F[:, 2])) < 1e-12
    # many of these straddle the tangent plane: the check covers the clip
    d = np.einsum("nkj,nj->nk", L[None] - P[:, None], N)
    assert np.sum((d.min(1) < 0) & (d.max(1) > 0)) > 50


def test_nonconvex_cut_into_two_pieces():
    # a U whose arms the tangent plane cuts off separately: the clip gives two
    # pieces joined along the clip line; the result must be their sum
    U2 = np.array([[0, 0], [3, 0], [3, 2], [2, 2], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    U = np.c_[U2, np.ones(8)][::-1]
    pieces = [np.array([[0, 0], [1, 0], [1, 2], [0, 2]]), np.array([[1, 0], [2, 0], [2, 1], [1, 1]]),
              np.array([[2, 0], [3, 0], [3, 2], [2, 2]])]
    pieces = np.array([np.c_[p, np.ones(4)][::-1] for p in pieces], float)
    P = np.array([1.5, 1.5, 0.0])
    for N in (unit([0, 1, -0.3]), unit([0.2, 1, -0.5]), unit([0, -1, 0.2])):
        F = ff.polygon_form_factor(P, N, U)
        ref = ff.polygon_form_factors([P], [N], pieces)[0].sum()
        assert abs(F - ref) < 1e-12
    # for the first normal the plane really cuts the U in two (4 crossings)
    N = unit([0, 1, -0.3])
    d = (U - P) @ N
    assert np.sum(np.sign(d) != np.sign(np.roll(d, -1))) == 4
    assert ff.polygon_form_factor(P, N, U) > 1e-4


# --------------------------------------------------------------------------
# hard cases
# --------------------------------------------------------------------------

SQ = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)   # faces +z


def test_receiver_in_emitter_plane_is_zero():
    pts = np.array([[0, 0, 0], [3, 0, 0], [0.5, -0.2, 0], [-7, 4, 0]], float)
    for N in ([0, 0, 1], [1, 0, 0], unit([1, 1, 1]), unit([0.3, -1, -0.2])):
        for two in (False, True):
            F = ff.polygon_form_factors(pts, np.tile(N, (4, 1)), SQ[None], two_sided=two)
            assert np.all(F == 0)


def test_receiver_on_edge_or_vertex_is_finite_limit_in_plane():
    # P on an edge, at a vertex, on an edge's extension: all in the plane
    pts = np.array([[0, -1, 0], [1, 1, 0], [-1, 0.3, 0], [3, 1, 0], [-1, -1, 0]], float)
    for N in ([0, 0, 1], [0, 1, 0], unit([0.5, 0.1, 1])):
        F = ff.polygon_form_factors(pts, np.tile(N, (5, 1)), SQ[None], two_sided=True)
        assert np.all(np.isfinite(F)) and np.all(F == 0)
    # approaching the edge within the plane the factor is 0 all the way
    eps = 10.0 ** -np.arange(1, 12)
    P = np.c_[np.zeros_like(eps), -1 - eps, np.zeros_like(eps)]
    F = ff.polygon_form_factors(P, np.tile([0, 1.0, 1.0], (len(eps), 1)), SQ[None])
    assert np.all(F == 0)


def test_receiver_just_above_edge_and_vertex():
    # the off-plane limit is finite and exact: above an edge's midpoint of a
    # 2 x 2 square the factor is two B-3 rectangles of 1 x 2
    down = SQ[::-1]                                      # faces -z
    for c in (1e-2, 1e-5, 1e-7):
        F = ff.polygon_form_factor([1, 0, -c], [0, 0, 1], down)
        ref = 2 * howell_b3(1, 2, c)
        assert abs(F - ref) < 1e-9
        Fv = ff.polygon_form_factor([1, 1, -c], [0, 0, 1], down)
        assert abs(Fv - howell_b3(2, 2, c)) < 1e-9
    assert abs(2 * howell_b3(1, 2, 1e-7) - 0.5) < 1e-6


def test_emitter_touching_tangent_plane_is_continuous():
    # B-4: the emitter's bottom edge lies in the tangent plane; lifting it by
    # eps changes the factor continuously, and the value is B-4's
    P, N = np.zeros(3), np.array([0, 0, 1.0])
    base = b4_polygon(1, 1, 1)
    F0 = ff.polygon_form_factor(P, N, base)
    assert abs(F0 - howell_b4(1, 1, 1)) < 1e-12
    for eps in (1e-4, 1e-8, 1e-12):
        up = ff.polygon_form_factor(P, N, base + [0, 0, eps])
        down = ff.polygon_form_factor(P, N, base - [0, 0, eps])   # straddles
        assert abs(up - F0) < 10 * eps and abs(down - F0) < 10 * eps
    # a single vertex in the tangent plane
    tri = np.array([[0, 1, 0], [0.5, 1, 1], [-0.5, 1, 1]], float)
    if np.cross(tri[1] - tri[0], tri[2] - tri[0])[1] > 0:
        tri = tri[::-1]
    F0 = ff.polygon_form_factor(P, N, tri)
    for eps in (1e-6, 1e-10):
        assert abs(ff.polygon_form_factor(P, N, tri - [0, 0, eps]) - F0) < 10 * eps


def test_edge_on_emitter_is_zero():
    # the emitter plane contains P (seen edge-on), for several receiver normals
    poly = np.array([[2, 0, -1], [2, 0, 1], [4, 0, 1], [4, 0, -1]], float)   # plane y = 0
    for N in ([1, 0, 0], [0, 1, 0], unit([1, 1, 0]), unit([1, 0.2, 0.3])):
        for two in (False, True):
            assert ff.polygon_form_factor([0, 0, 0], N, poly, two_sided=two) == 0.0


def test_back_facing_one_and_two_sided():
    P, N = np.zeros(3), np.array([0, 0, 1.0])
    front = b3_polygon(1, 2, 1)
    back = front[::-1]
    f = ff.polygon_form_factor(P, N, front)
    assert f > 0.1
    assert ff.polygon_form_factor(P, N, back) == 0.0
    assert ff.polygon_form_factor(P, N, back, two_sided=True) == pytest.approx(f, abs=1e-15)
    assert ff.polygon_form_factor(P, N, front, two_sided=True) == pytest.approx(f, abs=1e-15)
    # emitter behind the receiver's tangent plane: 0 either way
    assert ff.polygon_form_factor(P, -N, front, two_sided=True) == 0.0


def test_degenerate_polygons_are_zero():
    P, N = np.array([0.2, 0.1, -1.0]), np.array([0, 0, 1.0])
    segs = np.array([
        [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0.5, 0, 0]],       # collinear
        [[1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1]],         # a point
        [[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0]],         # back and forth
    ], float)
    F = ff.polygon_form_factors([P], [N], segs, two_sided=True)
    assert np.all(F == 0)
    quad = b3_polygon(1, 1, 1)
    F = ff.polygon_form_factors([[0, 0, 0]], [[0, 0, 1]], quad[None], counts=[2])
    assert F[0, 0] == 0
    # a repeated vertex is a triangle; a quad with count 3 is its triangle
    tri = quad[:3]
    rep = np.array([quad[0], quad[1], quad[1], quad[2]])
    F = ff.polygon_form_factors([[0, 0, 0]], [[0, 0, 1]], np.array([rep, quad, tri[[0, 1, 2, 0]]]),
                                counts=[4, 3, 4])
    ref = ff.polygon_form_factor([0, 0, 0], [0, 0, 1], tri)
    assert np.max(np.abs(F - ref)) < 1e-15 and ref > 0


def test_mixed_counts_and_normal_handling():
    rng = np.random.default_rng(2)
    tris = rng.normal(size=(20, 3, 3)) + [0, 0, 3]
    quads = rng.normal(size=(20, 4, 3)) * 0.5 + [0, 0, 3]
    polys = np.zeros((40, 4, 3))
    polys[:20, :3], polys[20:] = tris, quads
    counts = np.r_[np.full(20, 3), np.full(20, 4)]
    perm = rng.permutation(40)
    P = rng.normal(size=(30, 3))
    N = unit(rng.normal(size=(30, 3)))
    F = ff.polygon_form_factors(P, N * rng.uniform(0.1, 5, (30, 1)), polys[perm],
                                counts=counts[perm], two_sided=True)
    Ft = ff.polygon_form_factors(P, N, tris, two_sided=True)
    Fq = ff.polygon_form_factors(P, N, quads, two_sided=True)
    assert np.max(np.abs(F - np.c_[Ft, Fq][:, perm])) < 1e-13
    # zero or non-finite normals and points give 0, not NaN
    Nbad = N.copy()
    Nbad[0] = 0
    Nbad[1] = np.nan
    Pbad = P.copy()
    Pbad[2] = np.inf
    F = ff.polygon_form_factors(Pbad, Nbad, quads, two_sided=True)
    assert np.all(F[:3] == 0) and np.all(np.isfinite(F))


def test_no_nan_in_random_batch_with_hard_cases():
    rng = np.random.default_rng(99)
    polys = rng.normal(size=(60, 4, 3))
    polys[:10, :, 2] = 0.0                                   # in the plane z = 0
    polys[10:15] = polys[10:15, :1]                          # points
    polys[15:20, :, 1] = 0.0
    polys[15:20, :, 0] = np.linspace(0, 1, 4)               # collinear
    polys[15:20, :, 2] = np.linspace(0, 1, 4) * 2 - 0.5
    polys[20:30] = polys[20:30].round(0)                     # coincident vertices
    P = rng.normal(size=(400, 3))
    P[:50, 2] = 0.0                                          # in the plane of 0..9
    P[50:54] = polys[0]                                      # on vertices of 0
    P[60:64] = 0.5 * (polys[1] + polys[1, [1, 2, 3, 0]])     # on edges of 1
    P[70:80] = polys[20:30, 0]                               # on vertices of rounded ones
    N = unit(rng.normal(size=(400, 3)))
    N[::7] = [0, 0, 1]
    for two in (False, True):
        F = ff.polygon_form_factors(P, N, polys, two_sided=two)
        assert np.all(np.isfinite(F))
        # the random quads are bent: each is two unoccluded triangles, <= 2
        assert F.min() >= 0 and F.max() <= 2 + 1e-12
        assert F[:, :10].max() <= 1 + 1e-12                # planar ones <= 1
        assert np.all(F[:50, :10] == 0)
        assert np.all(F[50:54, 0] == 0) and np.all(F[60:64, 1] == 0)
        assert np.all(F[:, 10:20] == 0)


def test_bent_polygons_are_their_fan_triangles():
    rng = np.random.default_rng(21)
    base = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    quads = base[None] + rng.normal(size=(30, 4, 3)) * [0.05, 0.05, 0.2]
    quads += rng.normal(size=(30, 1, 3))
    pents = np.concatenate([quads, quads[:, :1] + [[[-0.3, 0.5, 0.1]]]], axis=1)
    tri_q = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    P = rng.normal(size=(200, 3)) * 1.5
    N = unit(rng.normal(size=(200, 3)))
    for two in (False, True):
        Fq = ff.polygon_form_factors(P, N, quads, two_sided=two)
        Ft = ff.polygon_form_factors(P, N, tri_q, two_sided=two)
        assert np.max(np.abs(Fq - Ft[:, :30] - Ft[:, 30:])) < 1e-14
    # mixed with planar polygons and other counts in one call
    polys = np.zeros((60, 5, 3))
    polys[:30, :4], polys[30:] = quads, pents
    F = ff.polygon_form_factors(P, N, polys, counts=[4] * 30 + [5] * 30, two_sided=True)
    assert np.max(np.abs(F[:, :30] - ff.polygon_form_factors(P, N, quads, two_sided=True))) < 1e-14
    tri_p = [pents[:, [0, i, i + 1]] for i in (1, 2, 3)]
    ref = sum(ff.polygon_form_factors(P, N, t, two_sided=True) for t in tri_p)
    assert np.max(np.abs(F[:, 30:] - ref)) < 1e-14


def test_receivers_hugging_a_slightly_bent_quad_are_finite():
    # bent by less than NONPLANAR_TOL: one contour; receivers closer to its
    # mean plane than the bend take the Sutherland-Hodgman pairing
    rng = np.random.default_rng(23)
    q = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 2e-6], [0, 1, 0]], float)
    P = np.c_[rng.uniform(-0.5, 1.5, (2000, 2)), rng.uniform(-3e-7, 3e-7, 2000)]
    N = unit(rng.normal(size=(2000, 3)))
    for two in (False, True):
        F = ff.polygon_form_factors(P, N, q[None], two_sided=two)
        assert np.all(np.isfinite(F)) and F.min() >= 0 and F.max() <= 1 + 1e-12
        assert F.max() > 0.5


def test_clip_paths_agree_on_planar_polygons():
    # the azimuth form (planar polygons) and the Sutherland-Hodgman pairing
    # (used close to a slightly bent polygon's plane) give the same sums
    rng = np.random.default_rng(22)
    n, K = 3000, 5
    ang = np.sort(rng.uniform(0, 2 * PI, (n, K)), axis=1)
    loc = np.stack([np.cos(ang), 1.5 * np.sin(ang), np.zeros((n, K))], -1)
    R = np.array([random_rotation(rng) for _ in range(n)])
    V = np.einsum("nij,nkj->nki", R, loc) + rng.normal(size=(n, 1, 3)) * 0.7
    X, Y, Z = ([V[:, k, c] for k in range(K)] for c in range(3))
    ne = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    sig = np.where(np.einsum("ij,ij->i", ne, V[:, 0]) < 0, -1.0, 1.0)
    a = edges.clip_sum_planar(X, Y, Z, ne[:, 0] * sig, ne[:, 1] * sig, K)
    b = edges.clip_sum_general(X, Y, Z, K)
    straddle = (V[..., 2].min(1) < 0) & (V[..., 2].max(1) > 0)
    assert straddle.sum() > 1000
    assert np.max(np.abs(a - b)) < 1e-12


# --------------------------------------------------------------------------
# batching
# --------------------------------------------------------------------------

def test_chunking_does_not_change_results(monkeypatch):
    rng = np.random.default_rng(4)
    faces = box_faces((0, 0, 0), (1, 2, 1.5))
    polys = np.concatenate([faces, rng.normal(size=(50, 4, 3))])
    P = rng.uniform(0.05, 0.95, (90, 3))
    N = unit(rng.normal(size=(90, 3)))
    ref = ff.polygon_form_factors(P, N, polys, two_sided=True)
    for slab in (3, 64):
        monkeypatch.setattr(ff, "_SLAB", slab)
        F = ff.polygon_form_factors(P, N, polys, two_sided=True)
        assert np.max(np.abs(F - ref)) < 1e-14
    monkeypatch.setattr(ff, "_SLAB", 16)          # also many flushes of the clip path
    F = ff.polygon_form_factors(P, N, polys, two_sided=True)
    assert np.max(np.abs(F - ref)) < 1e-14
    assert np.max(np.abs(ref[:, :6].sum(1) - 1)) < 1e-9


def test_shared_normal_culling_matches_the_general_path(monkeypatch):
    # receivers of one flat face (one normal) let whole polygons be culled per
    # chunk; rows computed next to a receiver with another normal go through
    # the general path: both must agree
    rng = np.random.default_rng(12)
    polys = np.concatenate([rng.normal(size=(40, 4, 3)) * 0.3 + rng.normal(size=(40, 1, 3)) * 2,
                            box_faces((-3, -3, -3), (3, 3, 3))])
    P = np.c_[rng.uniform(-1, 1, (32, 2)), np.full(32, 0.1)]
    N = np.tile([0.0, 0.0, 1.0], (32, 1))
    monkeypatch.setattr(ff, "_SLAB", 8 * len(polys))              # 8 receivers a chunk
    for two in (False, True):
        F = ff.polygon_form_factors(P, N, polys, two_sided=two)
        Pm, Nm = P.copy(), N.copy()
        Pm[::8], Nm[::8] = [0.0, 0.0, -1.0], unit([1.0, 0.2, 0.3])  # one odd row a chunk
        G = ff.polygon_form_factors(Pm, Nm, polys, two_sided=two)
        rows = np.arange(32) % 8 != 0
        assert np.max(np.abs(F[rows] - G[rows])) < 1e-14
        assert np.mean(F[rows] == 0) > 0.3                          # culling had work
        assert np.max(np.abs(F[:, 40:].sum(1) - 1)) < 1e-9


def test_scalar_matches_batch_and_empty_inputs():
    poly = b3_polygon(1, 2, 0.5)
    assert ff.polygon_form_factor([0, 0, 0], [0, 0, 1], poly) == \
        ff.polygon_form_factors([[0, 0, 0]], [[0, 0, 1]], poly[None])[0, 0]
    assert ff.polygon_form_factors(np.zeros((0, 3)), np.zeros((0, 3)), poly[None]).shape == (0, 1)
    assert ff.polygon_form_factors([[0, 0, 0]], [[0, 0, 1]], np.zeros((0, 4, 3))).shape == (1, 0)


def test_a_receivers_factors_do_not_depend_on_its_batch():
    """Bit-identical rows whatever other receivers share the call (bake determinism)."""
    rng = np.random.default_rng(3)
    P = rng.uniform(-1, 1, (3000, 3)) + [10.0, -4.0, 0.0]
    P[:, 2] = 0.0
    N = np.tile([0.0, 0.0, 1.0], (3000, 1))
    N[::3] = rng.normal(size=(1000, 3))
    quads = np.array([[[-.5, -.5, 1], [-.5, .5, 1], [.5, .5, 1], [.5, -.5, 1]],
                      [[0, 0, 0.3], [1, 0, 0.3], [1, 1, 0.8], [0, 1, 0.8]]]) + [10.0, -4.0, 0.0]
    full = ff.polygon_form_factors(P, N, quads, two_sided=True)
    for sub in (slice(0, 123), slice(7, 3000, 11), np.arange(2999, 0, -13)):
        assert np.array_equal(ff.polygon_form_factors(P[sub], N[sub], quads, two_sided=True),
                              full[sub])
