"""core.emitters: Blender units and direct irradiance against closed forms."""
import math

import numpy as np
import pytest

from shadow_maps.core import direct, occlusion
from shadow_maps.core import emitters as em
from shadow_maps.core import formfactor as ff
from shadow_maps.core import lights as li
from shadow_maps.core.vectors import tangent_frames
from shadow_maps.core import visibility as vis

PI = math.pi


def _plane_points(n=400, half=1.0, z=0.0, seed=0):
    rng = np.random.default_rng(seed)
    P = np.c_[rng.uniform(-half, half, (n, 2)), np.full(n, z)]
    N = np.tile([0.0, 0.0, 1.0], (n, 1))
    return P, N


def _quad(cx, cy, z, hx, hy=None):
    hy = hx if hy is None else hy
    v = np.array([[cx - hx, cy - hy, z], [cx + hx, cy - hy, z],
                  [cx + hx, cy + hy, z], [cx - hx, cy + hy, z]])
    return v[[[0, 1, 2], [0, 2, 3]]]


def _floor(half=2.0):
    return _quad(0, 0, 0.0, half)


def _disk_quadrature(P, N, c, normal, r, dirs_mask=None, n_r=400, n_p=800):
    """Brute-force integral of cos+ cos' / t^2 over a disk (midpoint rule)."""
    t, b = tangent_frames(np.asarray(normal, float)[None])
    rr = (np.arange(n_r) + 0.5) / n_r * r
    pp = (np.arange(n_p) + 0.5) / n_p * 2 * PI
    R, PH = np.meshgrid(rr, pp, indexing="ij")
    dA = (r / n_r) * (2 * PI / n_p) * R
    Y = c + (R * np.cos(PH))[..., None] * t[0] + (R * np.sin(PH))[..., None] * b[0]
    D = Y - P
    t2 = (D * D).sum(-1)
    k = np.maximum(D @ N, 0) * np.maximum(-(D @ normal), 0) / t2 ** 2
    if dirs_mask is not None:
        k = k * dirs_mask(-D)
    return float((k * dA).sum())


# --------------------------------------------------------------------------
# Blender units
# --------------------------------------------------------------------------

def test_blender_units_table():
    M = np.eye(4)
    M[:3, 3] = [0, 0, 2]
    p = em.from_blender_light("POINT", M, energy=100.0)
    np.testing.assert_allclose(p.color, 100 / (4 * PI))
    p = em.from_blender_light("POINT", M, energy=100.0, normalize=False)
    np.testing.assert_allclose(p.color, 100 / PI)
    p = em.from_blender_light("POINT", M, energy=100.0, radius=0.5, normalize=False)
    np.testing.assert_allclose(p.color, 100 * 0.25)
    s = em.from_blender_light("SPOT", M, color=(1, 0.5, 0), energy=8.0, exposure=1.0,
                              spot_size=1.0, spot_blend=0.3)
    np.testing.assert_allclose(s.color, np.array([1, 0.5, 0]) * 16 / (4 * PI))
    assert s.spot_size == 1.0 and s.spot_blend == 0.3
    sun = em.from_blender_light("SUN", M, energy=3.0, angle=0.4)
    np.testing.assert_allclose(sun.color, 3.0)
    sun = em.from_blender_light("SUN", M, energy=3.0, angle=0.4, normalize=False)
    np.testing.assert_allclose(sun.color, 3.0 * PI * math.sin(0.2) ** 2)
    Ms = np.diag([2.0, 0.5, 1.0, 1.0])
    a = em.from_blender_light("AREA", Ms, energy=10.0, shape="RECTANGLE", size=0.5,
                              size_y=0.4, temperature_color=(1, 0.5, 0.25))
    A = (2 * 0.5) * (0.5 * 0.4)
    np.testing.assert_allclose(a.world_area(), A)
    np.testing.assert_allclose(a.color, np.array([1, 0.5, 0.25]) * 10 / (PI * A))
    d = em.from_blender_light("AREA", np.eye(4), energy=10.0, shape="DISK", size=0.6)
    np.testing.assert_allclose(d.world_area(), PI / 4 * 0.36)
    e = em.from_blender_light("AREA", np.eye(4), energy=10.0, shape="ELLIPSE", size=0.6,
                              size_y=0.2, normalize=False)
    np.testing.assert_allclose(e.color, 10 / PI)
    assert em.from_blender_light("POINT", M, energy=0.0) is None
    assert em.from_blender_light("AREA", M, energy=1.0, size=0.0) is None
    assert em.from_blender_light("POINT", M, color=(0, 0, 0)) is None


def test_mesh_emitters_grouping():
    tris = np.concatenate([_quad(0, 0, 1, 0.1), _quad(1, 0, 1, 0.1), _quad(2, 0, 1, 0.1)])
    rad = np.array([[1, 1, 1], [1, 1, 1], [2, 0, 0], [2, 0, 0], [0, 0, 0], [0, 0, 0.0]])
    out = em.mesh_emitters(tris, rad)
    assert len(out) == 2 and sum(len(e.triangles) for e in out) == 4
    assert all(e.two_sided and e.kind == "MESH" for e in out)
    out = em.mesh_emitters(tris, rad, groups=[0, 0, 0, 0, 1, 1])
    assert len(out) == 1 and len(out[0].triangles) == 4
    degenerate = np.zeros((1, 3, 3))
    assert em.mesh_emitters(degenerate, np.ones((1, 3))) == []


# --------------------------------------------------------------------------
# closed forms (no occlusion)
# --------------------------------------------------------------------------

def test_point_inverse_square_and_sides():
    P, N = _plane_points()
    c = np.array([0.2, -0.1, 1.3])
    e = em.Emitter.point(c, [10.0, 5.0, 1.0])
    front, back = direct.direct_irradiance(P, N, [e])
    d = c - P
    d2 = (d * d).sum(1)
    exp = (d[:, 2] / d2 ** 1.5)[:, None] * [10, 5, 1]
    np.testing.assert_allclose(front, exp, rtol=1e-12)
    assert np.all(back == 0)
    # light below the plane: only the back side
    e2 = em.Emitter.point(c * [1, 1, -1], 10.0)
    front, back = direct.direct_irradiance(P, N, [e2])
    assert np.all(front == 0)
    np.testing.assert_allclose(back[:, 0], 10 * 1.3 / d2 ** 1.5, rtol=1e-12)
    # both at once add up
    f3, b3 = direct.direct_irradiance(P, N, [e, e2])
    np.testing.assert_allclose(f3[:, 0], exp[:, 0], rtol=1e-12)
    np.testing.assert_allclose(b3[:, 0], 10 * 1.3 / d2 ** 1.5, rtol=1e-12)


def test_sphere_light_exact():
    P, N = _plane_points()
    c, r = np.array([0.1, 0.0, 0.4]), 0.3
    e = em.Emitter.point(c, 2.0, radius=r, soft_falloff=False)
    front, _ = direct.direct_irradiance(P, N, [e])
    np.testing.assert_allclose(front[:, 0], 2.0 * li.sphere_form_factor(P, N, c, r) / r ** 2,
                               rtol=1e-12)
    # fully above the horizon the sphere equals the point law
    d = c - P
    d2 = (d * d).sum(1)
    up = d[:, 2] / np.sqrt(d2) > r / np.sqrt(d2) + 1e-9
    np.testing.assert_allclose(front[up, 0], 2.0 * d[up, 2] / d2[up] ** 1.5, rtol=1e-9)


def test_soft_falloff_disk():
    P, N = _plane_points(200)
    c, r = np.array([0.0, 0.1, 0.8]), 0.25
    e = em.Emitter.point(c, 3.0, radius=r)                  # soft falloff (default)
    front, _ = direct.direct_irradiance(P, N, [e])
    d = c - P
    d2 = (d * d).sum(1)
    np.testing.assert_allclose(front[:, 0], 3.0 * (d[:, 2] / np.sqrt(d2)) / (d2 + r * r),
                               rtol=1e-12)


def test_soft_falloff_disk_straddling_horizon():
    # light 0.1 above the plane, radius 0.3: far receivers see the disk cut by the horizon
    c, r = np.array([0.0, 0.0, 0.1]), 0.3
    P = np.array([[0.5, 0, 0], [1.0, 0.3, 0], [0.2, 0.1, 0], [2.0, 0, 0]])
    N = np.tile([0, 0, 1.0], (4, 1))
    e = em.Emitter.point(c, 1.0, radius=r)
    front, _ = direct.direct_irradiance(P, N, [e])
    for i in range(4):
        u = (P[i] - c) / np.linalg.norm(P[i] - c)
        ref = _disk_quadrature(P[i], N[i], c, u, r) / (PI * r * r)
        assert front[i, 0] == pytest.approx(ref, rel=3e-3, abs=1e-6)


def test_spot_mask_centre_edge_blend():
    c = np.array([0, 0, 1.0])
    size, blend = math.radians(60), 0.3
    e = em.Emitter.spot(c, [0, 0, -1], 1.0, size, blend)
    c0 = math.cos(size / 2)
    # directions at chosen cosines with the axis
    def d(cos):
        s = math.sqrt(1 - cos * cos)
        return np.array([[s, 0, -cos]])
    assert em.spot_mask_dirs(e, d(1.0))[0] == 1.0
    assert em.spot_mask_dirs(e, d(c0 - 1e-6))[0] == 0.0
    x = 0.5
    cos = c0 + x * (1 - c0) * blend
    assert em.spot_mask_dirs(e, d(cos))[0] == pytest.approx(x * x * (3 - 2 * x), abs=1e-9)
    # radius 0: point law times the centre mask, as core.lights
    P, N = _plane_points()
    front, _ = direct.direct_irradiance(P, N, [e])
    ref = li.spot_light_factor(P, N, c, [0, 0, -1], size, blend)
    np.testing.assert_allclose(front[:, 0], ref, rtol=1e-12, atol=1e-15)
    hard = em.Emitter.spot(c, [0, 0, -1], 1.0, size, 0.0)
    assert em.spot_mask_dirs(hard, d(c0 + 1e-6))[0] == 1.0


def test_spot_with_radius_partial_mask():
    c, r = np.array([0.0, 0.0, 1.0]), 0.2
    size, blend = math.radians(50), 0.3
    e = em.Emitter.spot(c, [0, 0, -1], 1.0, size, blend, radius=r)     # soft (disk)
    P = np.array([[0.0, 0, 0], [0.4, 0, 0], [0.45, 0.1, 0], [0.6, 0, 0], [1.5, 0, 0]])
    N = np.tile([0, 0, 1.0], (len(P), 1))
    front, _ = direct.direct_irradiance(P, N, [e])
    for i in range(len(P)):
        u = (P[i] - c) / np.linalg.norm(P[i] - c)
        ref = _disk_quadrature(P[i], N[i], c, u, r,
                               dirs_mask=lambda D: em.spot_mask_dirs(e, D)) / (PI * r * r)
        assert front[i, 0] == pytest.approx(ref, rel=5e-3, abs=1e-5)
    assert front[-1, 0] == 0.0           # far outside the cone
    # centre: the whole disk inside the full-intensity cone -> exact disk law
    assert front[0, 0] == pytest.approx(1.0 / (1.0 + r * r), rel=1e-12)


def test_sun():
    P, N = _plane_points(50)
    to_sun = np.array([0.3, 0.0, 1.0])
    s = em.Emitter.sun(to_sun, 4.0)
    front, back = direct.direct_irradiance(P, N, [s])
    np.testing.assert_allclose(front[:, 0], 4.0 * to_sun[2] / np.linalg.norm(to_sun))
    assert np.all(back == 0)
    # a wide sun straddling the horizon
    low = em.Emitter.sun([1.0, 0, 0.1], 2.0, angle=math.radians(40))
    front, back = direct.direct_irradiance(P, N, [low])
    g = li.sun_light_factor(N[:1], [1.0, 0, 0.1], math.radians(40))[0]
    np.testing.assert_allclose(front[:, 0], 2.0 * g)
    np.testing.assert_allclose(back[:, 0],
                               2.0 * li.sun_light_factor(-N[:1], [1.0, 0, 0.1],
                                                         math.radians(40))[0])
    assert back[0, 0] > 0                # part of the disk below the horizon lights the back


def test_area_lights_vs_form_factors():
    P, N = _plane_points(300)
    M = np.eye(4)
    M[:3, 3] = [0.1, 0.0, 0.9]
    sq = em.Emitter.area(M, 2.0, "SQUARE", 0.5)
    front, back = direct.direct_irradiance(P, N, [sq])
    poly = np.array([[-0.25, -0.25], [0.25, -0.25], [0.25, 0.25], [-0.25, 0.25]])
    poly = np.c_[poly + [0.1, 0.0], np.full(4, 0.9)][::-1]   # CCW seen from below
    F = ff.polygon_form_factors(P, N, poly[None])[:, 0]
    np.testing.assert_allclose(front[:, 0], PI * 2.0 * F, rtol=1e-9)
    assert np.all(back == 0)
    # coaxial disk: E = pi L r^2 / (h^2 + r^2)
    D = np.eye(4)
    D[:3, 3] = [0, 0, 0.7]
    disk = em.Emitter.area(D, 1.5, "DISK", 0.8)
    f, _ = direct.direct_irradiance(np.zeros((1, 3)), [[0, 0, 1.0]], [disk])
    assert f[0, 0] == pytest.approx(PI * 1.5 * 0.16 / (0.49 + 0.16), rel=1e-9)
    # one-sided: facing up, it lights nothing below
    U = np.diag([1.0, -1.0, -1.0, 1.0])
    U[:3, 3] = [0, 0, 0.7]
    up = em.Emitter.area(U, 1.5, "SQUARE", 0.8)
    f, b = direct.direct_irradiance(P, N, [up])
    assert np.all(f == 0) and np.all(b == 0)


def test_mesh_two_sided_and_colour():
    P, N = _plane_points(200)
    tris = _quad(0.0, 0.0, 0.8, 0.2, 0.3)          # normal +z: faces away from the plane
    rad = np.tile([3.0, 1.5, 0.3], (2, 1))
    [m] = em.mesh_emitters(tris, rad)
    front, back = direct.direct_irradiance(P, N, [m])
    F = ff.polygon_form_factors(P, N, tris, two_sided=True).sum(1)
    assert F.min() > 0
    np.testing.assert_allclose(front, PI * F[:, None] * [3.0, 1.5, 0.3], rtol=1e-12)
    assert np.all(back == 0)


# --------------------------------------------------------------------------
# occlusion
# --------------------------------------------------------------------------

def test_receiver_not_shadowed_by_own_surface():
    P, N = _plane_points(300, half=0.9)
    tr = vis.build(_floor())
    emitters = [em.Emitter.point([0.1, 0.2, 1.0], 1.0),
                em.Emitter.point([0.1, 0.2, 1.0], 1.0, radius=0.2),
                em.Emitter.point([0.1, 0.2, 1.0], 1.0, radius=0.2, soft_falloff=False),
                em.Emitter.spot([0, 0, 1.0], [0, 0, -1], 1.0, 1.2, 0.3, radius=0.1),
                em.Emitter.sun([0.2, 0.1, 1.0], 1.0, angle=0.3),
                em.Emitter.area(np.diag([1, 1, 1, 1.0]) + np.eye(4, k=3) * 0, 1.0, "DISK", 0.5)]
    emitters[-1].matrix[:3, 3] = [0, 0, 1.0]
    emitters += em.mesh_emitters(_quad(0, 0, 1.0, 0.3), np.ones((2, 3)))
    for e in emitters:
        f0, b0 = direct.direct_irradiance(P, N, [e])
        f1, b1 = direct.direct_irradiance(P, N, [e], tr)
        np.testing.assert_array_equal(f1, f0, err_msg=e.kind)
        np.testing.assert_array_equal(b1, b0, err_msg=e.kind)


def test_blocker_full_shadow():
    P = np.array([[0.0, 0.0, 0.0], [0.05, -0.02, 0.0]])
    N = np.tile([0, 0, 1.0], (2, 1))
    tr = vis.build(np.concatenate([_floor(), _quad(0, 0, 0.5, 0.6)]))
    M = np.eye(4)
    M[:3, 3] = [0, 0, 1.0]
    for e in [em.Emitter.point([0, 0, 1.0], 1.0),
              em.Emitter.point([0, 0, 1.0], 1.0, radius=0.1),
              em.Emitter.point([0, 0, 1.0], 1.0, radius=0.1, soft_falloff=False),
              em.Emitter.spot([0, 0, 1.0], [0, 0, -1], 1.0, 1.0, 0.2, radius=0.1),
              em.Emitter.sun([0, 0, 1.0], 1.0, angle=0.1),
              em.Emitter.area(M, 1.0, "RECTANGLE", 0.3, 0.2),
              *em.mesh_emitters(_quad(0, 0, 1.0, 0.2), np.ones((2, 3)))]:
        f, _ = direct.direct_irradiance(P, N, [e], tr)
        assert np.all(f == 0), e.kind
        g, _ = direct.direct_irradiance(P, N, [e])
        assert np.all(g > 0), e.kind


@pytest.mark.parametrize("kind", ["AREA", "MESH", "SPHERE", "DISK", "SUN"])
def test_half_blocked_penumbra(kind):
    """A blocker covering exactly half the emitter (by symmetry) halves E."""
    P = np.array([[0.0, 0.0, 0.0]])
    N = np.array([[0.0, 0.0, 1.0]])
    # half-plane blocker x < 0 just below the emitter (z = 0.9), big
    blocker = np.array([[[-5, -5, 0.9], [0, -5, 0.9], [0, 5, 0.9]],
                        [[-5, -5, 0.9], [0, 5, 0.9], [-5, 5, 0.9]]])
    tr = vis.build(np.concatenate([_floor(), blocker]))
    M = np.eye(4)
    M[:3, 3] = [0, 0, 1.0]
    e = {"AREA": em.Emitter.area(M, 1.0, "SQUARE", 0.4),
         "MESH": em.mesh_emitters(_quad(0, 0, 1.0, 0.2), np.ones((2, 3)))[0],
         "SPHERE": em.Emitter.point([0, 0, 1.5], 1.0, radius=0.3, soft_falloff=False),
         "DISK": em.Emitter.point([0, 0, 1.5], 1.0, radius=0.3),
         "SUN": em.Emitter.sun([0, 0, 1.0], 1.0, angle=0.5)}[kind]
    f, _ = direct.direct_irradiance(P, N, [e], tr)
    g, _ = direct.direct_irradiance(P, N, [e])
    assert f[0, 0] / g[0, 0] == pytest.approx(0.5, abs=0.03)
    f4, _ = direct.direct_irradiance(P, N, [e], tr, quality=4.0)
    assert f4[0, 0] / g[0, 0] == pytest.approx(0.5, abs=0.015)


def test_deterministic_and_batch_independent():
    P, N = _plane_points(300, half=1.0, seed=3)
    tr = vis.build(np.concatenate([_floor(), _quad(0.1, 0, 0.5, 0.2)]))
    M = np.eye(4)
    M[:3, 3] = [0, 0, 1.0]
    ems = [em.Emitter.area(M, 1.0, "DISK", 0.6),
           em.Emitter.point([0.2, 0, 1.0], 1.0, radius=0.2),
           em.Emitter.spot([0, 0, 1.0], [0, 0, -1], 1.0, 1.2, 0.4, radius=0.1),
           em.Emitter.sun([0.1, 0.2, 1.0], 1.0, angle=0.2),
           *em.mesh_emitters(_quad(0, 0, 1.0, 0.3), np.ones((2, 3)))]
    a = direct.direct_irradiance(P, N, ems, tr)
    b = direct.direct_irradiance(P, N, ems, tr)
    np.testing.assert_array_equal(a[0], b[0])
    sub = slice(17, 140)
    c = direct.direct_irradiance(P[sub], N[sub], ems, tr)
    # formfactor.polygon_form_factors shifts coordinates to the batch's mean
    # receiver, so mesh emitters agree across batches to rounding only
    np.testing.assert_allclose(a[0][sub], c[0], rtol=1e-12)
    # everything else is bit-identical whatever the batch
    a2 = direct.direct_irradiance(P, N, ems[:4], tr)
    c2 = direct.direct_irradiance(P[sub], N[sub], ems[:4], tr)
    np.testing.assert_array_equal(a2[0][sub], c2[0])
    np.testing.assert_array_equal(a2[1][sub], c2[1])
    # some receivers really are in a penumbra
    free = direct.direct_irradiance(P, N, ems)[0]
    frac = a[0][:, 0] / free[:, 0]
    assert np.any((frac > 0.05) & (frac < 0.95))


def test_area_lights_and_patches_take_one_path():
    """Emitter light and shot light go through one function.

    A square AREA light, the same square as a POLYGON emitter and the same
    square as a patch of the indirect pass (``indirect.FactorPool``, the
    factors its solve and texel stage shoot with) give the same light:
    identical where the light is fully seen (all three are the exact
    unoccluded factor there; the patch's 4 first-stage rays miss a
    blocker's sliver a little more often than the light's 16) and within the
    patches' coarser shadow-ray budget in the penumbra.
    """
    from shadow_maps.core import indirect
    P, N = _plane_points(400, half=1.0, seed=5)
    tris = np.concatenate([_floor(), _quad(0.1, 0, 0.5, 0.2)])
    tr = vis.build(tris)
    M = np.eye(4)
    M[:3, 3] = [0, 0, 1.0]
    L = 2.0
    area = em.Emitter.area(M, L, "SQUARE", 0.6)
    poly = em.Emitter.from_polygon(area.area_polygon(), L)
    a = direct.direct_irradiance(P, N, [area], tr)[0]
    b = direct.direct_irradiance(P, N, [poly], tr)[0]
    np.testing.assert_array_equal(a, b)
    F = occlusion.polygon_factors(P, N, [poly.polygon], tr, counts=direct.ray_counts(1.0), salt=1)
    np.testing.assert_array_equal(a[:, 0], PI * L * F[:, 0])
    free = PI * L * occlusion.polygon_factors(P, N, [poly.polygon])[:, 0]
    # as a patch: 16 rays at most per receiver (the indirect pass's default 4 / 16)
    pool = indirect.FactorPool(tris, tr, None, min_samples=4, max_samples=16)
    shot = PI * L * pool.factors(P, N, [poly.polygon], [(0, np.arange(len(P)))])[0]
    lit = a[:, 0] == free
    pen = (a[:, 0] > 0.02 * free) & (a[:, 0] < 0.98 * free)
    assert lit.sum() > 100 and pen.sum() > 20
    # 4 first-stage rays miss a blocker's sliver more often than 16 do
    same = shot[lit] == a[lit, 0]
    assert same.mean() > 0.97
    np.testing.assert_allclose(shot[lit], a[lit, 0], rtol=0.05)
    err = np.abs(shot[pen] - a[pen, 0]) / free[pen]
    assert err.mean() < 0.06 and abs((shot[pen] - a[pen, 0]).sum()) < 0.02 * free[pen].sum()


def test_emitter_mostly_below_horizon_not_lost():
    """Receivers that see only a sliver of the emitter above their horizon keep it.

    (A fraction judged from the first 16 samples alone gives 0 where they
    all lie below the horizon.)
    """
    wall = np.array([[[0.5, -2, 0], [0.5, 2, 0], [0.5, 2, 2]],
                     [[0.5, -2, 0], [0.5, 2, 2], [0.5, -2, 2]]])
    tr = vis.build(np.concatenate([_floor(), wall]))
    P = np.array([[0.5, 0.0, 0.5], [0.5, 0.3, 0.8], [0.5, -0.2, 0.3]])
    N = np.tile([-1.0, 0, 0], (3, 1))
    M = np.eye(4)
    M[:3, 3] = [0.74, 0.0, 1.0]
    ems = [em.Emitter.area(M, 1.0, "SQUARE", 0.5),       # x in [0.49, 0.99]: 2 % in front
           em.Emitter.sun([0.2, 0, 1.0], 1.0, angle=0.5),  # a sliver above the horizon
           *em.mesh_emitters(_quad(0.74, 0.0, 1.0, 0.25), np.ones((2, 3)))]
    for e in ems:
        f0, _ = direct.direct_irradiance(P, N, [e])
        f1, _ = direct.direct_irradiance(P, N, [e], tr)
        assert np.all(f0[:, 0] > 0), e.kind
        np.testing.assert_array_equal(f1, f0, err_msg=e.kind)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["AREA", "MESH", "DISK"])
def test_penumbra_halo_catches_the_edge_of_a_soft_shadow(kind):
    """Receivers next to a penumbra get more first-stage rays (``spacing``).

    A 1 cm grid under a wide soft shadow (blocker edge at 45 degrees to the
    emitter's sides).  Just outside the penumbra the blocker hides a little
    of the emitter, which all of the first 16 rays can miss: such a receiver
    gets the unshadowed value.  Counted against a converged reference
    (quality 16), the halo must at least halve them and lower the error over
    the grid.  (Measured: 124-202 -> 37-66 missed; the ones left lie more
    than two texels outside the penumbra the first rays found, where less
    than a few per cent of the emitter is hidden.)
    """
    g = (np.arange(60) - 30) * 0.01
    X, Y = np.meshgrid(g, g)
    P = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    N = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    blocker = np.array([[[-5, 5, 0.4], [5, -5, 0.4], [-5, -5, 0.4]]])   # x + y < 0
    tr = vis.build(np.concatenate([_floor(), blocker]))
    M = np.eye(4)
    M[:3, 3] = [0, 0, 1.0]
    e = {"AREA": em.Emitter.area(M, 1.0, "SQUARE", 0.4),
         "MESH": em.mesh_emitters(_quad(0, 0, 1.0, 0.2), np.ones((2, 3)))[0],
         "DISK": em.Emitter.point([0, 0, 1.0], 1.0, radius=0.2)}[kind]
    ref = direct.direct_irradiance(P, N, [e], tr, quality=16.0)[0][:, 0]
    free = direct.direct_irradiance(P, N, [e])[0][:, 0]
    plain = direct.direct_irradiance(P, N, [e], tr)[0][:, 0]
    halo = direct.direct_irradiance(P, N, [e], tr, spacing=0.01)[0][:, 0]
    lit = ref > 0

    def rel(x):
        return float(np.sqrt(np.mean((x[lit] - ref[lit]) ** 2) / np.mean(ref[lit] ** 2)))

    def missed(x):     # shadowed by more than 0.2 %, yet given the unshadowed value
        return int(np.count_nonzero((ref < 0.998 * free) & (x == free)))
    print(f"{kind}: missed {missed(plain)} -> {missed(halo)} receivers, relative RMSE "
          f"{100 * rel(plain):.3f} -> {100 * rel(halo):.3f} %")
    assert missed(plain) >= 10
    assert missed(halo) <= missed(plain) // 2
    assert rel(halo) < 0.8 * rel(plain)
    changed = halo != plain          # only receivers at the penumbra's rim
    assert 0 < changed.sum() < 0.25 * len(P)
