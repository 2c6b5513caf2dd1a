"""World light (core/environment.py) against closed forms.

Receivers on a floor, under a uniform world and under maps of one bright
patch on a dim sky; occluders are zero-thickness quads.
"""
import math

import numpy as np
import pytest

from shadow_maps.core import direct, emitters, environment as env_mod, visibility
from closed_forms import howell_b3  # noqa: E402  (tests/core helper)

PI = math.pi


def quad(a, b, c, d):
    return np.array([[a, b, c], [a, c, d]], np.float64)


def open_box(a=1.0, h=1.0):
    """Floor-less walls of a square [-a, a]^2 box of height h (open top), and a floor
    far below (only so that the tracer's scale is the box's)."""
    p = [np.array(v, float) for v in
         [(-a, -a, 0), (a, -a, 0), (a, a, 0), (-a, a, 0),
          (-a, -a, h), (a, -a, h), (a, a, h), (-a, a, h)]]
    tris = [quad(p[0], p[1], p[5], p[4]), quad(p[1], p[2], p[6], p[5]),
            quad(p[2], p[3], p[7], p[6]), quad(p[3], p[0], p[4], p[7])]
    return np.concatenate(tris)


def floor_points(n, a=0.9):
    g = np.linspace(-a, a, n)
    X, Y = np.meshgrid(g, g)
    P = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    return P, np.tile([0.0, 0.0, 1.0], (len(P), 1))


def patch_map(H=64, W=128, rows=(10, 12), cols=(60, 62), sun=1000.0, sky=0.5):
    """A dim uniform sky with one bright patch of pixels (rows x cols)."""
    R = np.full((H, W, 3), sky, np.float32)
    R[rows[0]:rows[1], cols[0]:cols[1]] = sun
    return R


def patch_irradiance_up(H, W, rows, cols, L):
    """Exact irradiance on an upward normal from a (theta, phi) rectangle of radiance L:
    L dphi (sin^2 t1 - sin^2 t0) / 2."""
    t0, t1 = PI * rows[0] / H, PI * rows[1] / H
    dphi = 2 * PI * (cols[1] - cols[0]) / W
    return L * dphi * (math.sin(t1) ** 2 - math.sin(t0) ** 2) / 2


def test_map_layout_is_blenders():
    """Row 0 the zenith, the centre column +X, a quarter to the left +Y (Blender's
    equirectangular layout, checked against Cycles in tests/blender/test_world.py)."""
    d = env_mod.pixel_directions(4, 8)
    assert d[0, 0, 2] > 0.9 * math.cos(PI / 8) and d[3, 0, 2] < -0.9 * math.cos(PI / 8)
    mid = env_mod.pixel_directions(2, 4)[:, :, :2].sum(axis=0)           # equator pairs
    np.testing.assert_allclose(mid / np.linalg.norm(mid, axis=1, keepdims=True),
                               [[-0.7071, 0.7071], [0.7071, 0.7071], [0.7071, -0.7071],
                                [-0.7071, -0.7071]], atol=1e-4)
    r, c = env_mod.direction_pixels(env_mod.pixel_directions(16, 32), 16, 32)
    assert (r == np.arange(16)[:, None]).all() and (c == np.arange(32)[None]).all()
    assert env_mod.pixel_solid_angles(16, 32).sum() * 32 == pytest.approx(4 * PI, rel=1e-12)


def test_uniform_world_unoccluded_is_pi_L_exactly():
    L = np.array([0.2, 0.5, 1.0])
    world = env_mod.Environment(color=L)
    P, N = floor_points(8)
    tracer = visibility.build(quad(*[np.array(v, float) for v in
                                     [(5, 5, -1), (6, 5, -1), (6, 6, -1), (5, 6, -1)]]))
    ef, eb = direct.direct_irradiance(P, N, [world], tracer)
    assert np.array_equal(ef, np.broadcast_to(PI * L, ef.shape))   # all rays escape: exact
    assert np.array_equal(eb, ef)                # the back sees the lower half, unoccluded


def test_uniform_map_cosine_sum_is_pi_L():
    """A constant map: E0 from the block moments within 0.15 % of pi L for any normal
    (exact for blocks above the horizon; those the horizon cuts lose their part below
    it: measured at most -0.13 % with 32 x 64 blocks)."""
    world = env_mod.Environment(radiance=np.ones((512, 1024, 3), np.float32))
    rng = np.random.default_rng(1)
    N = rng.normal(size=(200, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    E = env_mod.unoccluded_irradiance(world, N)
    np.testing.assert_allclose(E, PI, rtol=1.5e-3)
    assert np.all(E <= PI * (1 + 1e-12))
    assert np.abs(E / PI - 1).max() > 0        # not the uniform special case


def test_open_box_floor_centre_matches_howell():
    """Uniform world over an open-topped box: the floor centre sees the sky through
    the 2a x 2a opening at height h only: E = pi L 4 B3(a, a, h).  Shadow-ray noise
    (1024 shifted Sobol cosine rays at quality 1) measured 0.53 % RMS, 1.3 % at most
    over 512 points, mean -0.04 %: bounds 1 % RMS, 2 % each, 0.3 % on the mean."""
    a, h = 1.0, 1.0
    tracer = visibility.build(open_box(a, h))
    L = 2.0
    world = env_mod.Environment(color=(L, L, L))
    exact = PI * L * 4 * howell_b3(a, a, h)
    rng = np.random.default_rng(0)
    P = np.column_stack([1e-3 * rng.normal(size=(256, 2)), np.zeros(256)])
    N = np.tile([0.0, 0.0, 1.0], (256, 1))
    E, vis = env_mod.environment_irradiance(world, P, N, tracer, direct.ray_counts(1.0), salt=1)
    r = E[:, 0] / exact - 1
    assert np.sqrt(np.mean(r * r)) < 0.01 and np.abs(r).max() < 0.02
    assert abs(r.mean()) < 0.003
    assert np.all((vis > 0) & (vis < 1))


def test_single_patch_map_unoccluded_matches_closed_form():
    """The patch (the 'sun') and the dim sky on an upward plane: exact integrals of the
    map within 0.2 % (E0 sums each sun pixel at its centre's cosine)."""
    H, W, rows, cols = 64, 128, (10, 12), (60, 62)
    R = patch_map(H, W, rows, cols, sun=1000.0, sky=0.5)
    world = env_mod.Environment(radiance=R)
    parts = env_mod.parts_of(world)
    assert parts.sun is not None and len(parts.sun["omega"]) == 4      # exactly the patch
    exact = patch_irradiance_up(H, W, rows, cols, 1000.0) + PI * 0.5 \
        - patch_irradiance_up(H, W, rows, cols, 0.5)
    E = env_mod.unoccluded_irradiance(world, np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(E[0], exact, rtol=2e-3)


def test_wall_hiding_the_patch_leaves_the_sky():
    """A wall between the receivers and the patch hides the patch from every receiver
    (its rays all blocked: exactly nothing of it) and part of the sky: the sky's part is
    E_sky (1 - F_wall) within 1 %, F_wall the wall's view factor (B-4 superposed)."""
    from closed_forms import howell_b4
    H, W, rows, cols = 64, 128, (24, 26), (63, 65)     # near the horizon, around +X
    R = patch_map(H, W, rows, cols, sun=1000.0, sky=0.5)
    world = env_mod.Environment(radiance=R)
    # a wall x = 0.3, |y| <= 5, 0 <= z <= 5; receivers at the origin facing up
    p = [np.array(v, float) for v in [(0.3, -5, 0), (0.3, 5, 0), (0.3, 5, 5), (0.3, -5, 5)]]
    tracer = visibility.build(quad(*p))
    P = np.zeros((16, 3)) + np.column_stack([np.zeros(16), np.linspace(-1e-3, 1e-3, 16),
                                             np.zeros(16)])
    N = np.tile([0.0, 0.0, 1.0], (16, 1))
    E, _ = env_mod.environment_irradiance(world, P, N, tracer, direct.ray_counts(1.0), salt=3)
    F_wall = 2 * howell_b4(5.0, 5.0, 0.3)
    sky = PI * 0.5 - patch_irradiance_up(H, W, rows, cols, 0.5)
    sky_E0 = env_mod.sky_irradiance(env_mod.parts_of(world), N[:1])[0, 0]
    assert sky_E0 == pytest.approx(sky, rel=2e-3)
    np.testing.assert_allclose(E[:, 0], sky_E0 * (1 - F_wall), rtol=0.01)


def test_batches_do_not_change_values_and_worlds_add_to_lamps():
    """A receiver's value does not depend on its batch; lamps + world is exactly the sum
    of the two apart (the world's rays are salted by itself, not by its index)."""
    tracer = visibility.build(open_box())
    world = env_mod.Environment(radiance=patch_map(32, 64, (4, 6), (20, 22)))
    lamp = emitters.Emitter.point((0.2, 0.1, 0.6), 3.0, radius=0.1)
    P, N = floor_points(12)
    counts = direct.ray_counts(1.0)
    w_all = env_mod.environment_irradiance(world, P, N, tracer, counts, 5)[0]
    w_sub = env_mod.environment_irradiance(world, P[5::7], N[5::7], tracer, counts, 5)[0]
    assert np.array_equal(w_all[5::7], w_sub)
    both = direct.direct_irradiance(P, N, [lamp, world], tracer, spacing=0.15)
    lamp_only = direct.direct_irradiance(P, N, [lamp], tracer, spacing=0.15)
    world_only = direct.direct_irradiance(P, N, [world], tracer, spacing=0.15)
    for side in (0, 1):
        assert np.array_equal(both[side], lamp_only[side] + world_only[side])
    assert world_only[0].min() > 0


def test_world_share():
    tracer = visibility.build(open_box())
    world = env_mod.Environment(color=(1.0, 1.0, 1.0))
    lamp = emitters.Emitter.point((0.0, 0.0, 0.5), 1.0)
    P, N = floor_points(6)
    share = env_mod.world_share(P, N, [lamp, world], tracer, direct.direct_irradiance)
    yw = direct.direct_irradiance(P, N, [world], tracer)[0].sum()
    yl = direct.direct_irradiance(P, N, [lamp], tracer)[0].sum()
    assert share == pytest.approx(yw / (yw + yl), rel=1e-9)
    assert env_mod.world_share(P, N, [lamp], tracer, direct.direct_irradiance) == 0.0


def test_a_small_window_seen_from_afar_is_not_missed():
    """A closed 3 x 3 x 2.4 m room of 0.1 m slabs with a 1 x 1 m window; a uniform world.
    The wall beside the window sees it at grazing angles (about 2 % of its cosine-weighted
    hemisphere): with 64 first rays a third of its receivers missed the window and
    counted as dark (mean 23 % low); a receiver whose first rays all miss now takes 4 x
    as many first.  The first look alone and the penumbra ring's second look (4 x the
    first rays) are within 1.5 % of 4096 rays (190 receivers)."""
    import scenes
    t = 0.1
    slabs = [((-1.5 - t, -1.5 - t, -t), (1.5 + t, 1.5 + t, 0)),
             ((-1.5 - t, -1.5 - t, 2.4), (1.5 + t, 1.5 + t, 2.4 + t)),
             ((-1.5 - t, -1.5 - t, 0), (-1.5, 1.5 + t, 2.4)),
             ((-1.5, -1.5 - t, 0), (1.5, -1.5, 2.4)), ((-1.5, 1.5, 0), (1.5, 1.5 + t, 2.4)),
             ((1.5, -1.5 - t, 0), (1.6, -0.9, 2.4)), ((1.5, 0.1, 0), (1.6, 1.5 + t, 2.4)),
             ((1.5, -0.9, 0), (1.6, 0.1, 0.9)), ((1.5, -0.9, 1.9), (1.6, 0.1, 2.4))]
    tracer = visibility.build(np.concatenate([scenes.box(lo, hi) for lo, hi in slabs]))
    world = env_mod.Environment(color=(1.0, 1.0, 1.0))
    g = np.mgrid[-1.45:1.45:0.15, 0.05:2.35:0.15].reshape(2, -1).T
    P = np.column_stack([g[:, 0], np.full(len(g), 1.5), g[:, 1]])
    N = np.tile([0.0, -1.0, 0.0], (len(P), 1))
    ref = env_mod.environment_irradiance(world, P, N, tracer, (4096, 4096, 0.0))[0][:, 0].mean()
    first = env_mod.environment_irradiance(world, P, N, tracer, direct.ray_counts(1.0))[0]
    ring = env_mod.environment_irradiance(world, P, N, tracer, (64, 256, 0.0))[0]
    assert first[:, 0].mean() == pytest.approx(ref, rel=0.015)
    assert ring[:, 0].mean() == pytest.approx(ref, rel=0.015)
