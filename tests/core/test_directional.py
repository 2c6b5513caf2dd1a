"""Directional lighting maps (core/directional.py): light vectors of the direct pass."""
import hashlib
import math

import numpy as np

from shadow_maps.core import bake, direct, directional, executors, lighting_maps
from shadow_maps.core.color import LUMA
from shadow_maps.core.emitters import Emitter

import inputs


def evaluate(light, code, normals):
    """The display's formula without its bump shadowing term (n, 3):
    ``light * ((1 - f) + max(0, r . n))`` for shading normals ``normals`` (n, 3)."""
    code = np.asarray(code, np.float64).reshape(-1, 4)
    rn = np.maximum(np.einsum("ij,ij->i", code[:, :3], np.asarray(normals, np.float64)), 0.0)
    return np.asarray(light, np.float64) * ((1.0 - code[:, 3]) + rn)[:, None]


def _point(pos, power=100.0):
    M = np.eye(4)
    M[:3, 3] = pos
    return Emitter("POINT", color=np.full(3, power), matrix=M)


def _grid(n=5):
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    P = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], 1)
    return P, np.tile([0.0, 0.0, 1.0], (n * n, 1))


def test_one_point_light_points_at_the_light_and_is_exact_for_any_normal():
    P, N = _grid()
    light = (0.7, -0.3, 1.5)
    ef, eb, df, db = direct.direct_irradiance(P, N, [_point(light)], directions=True)
    l = np.asarray(light) - P
    l /= np.linalg.norm(l, axis=1, keepdims=True)
    V = df[:, :3]
    np.testing.assert_allclose(V / np.linalg.norm(V, axis=1, keepdims=True), l, atol=1e-12)
    np.testing.assert_allclose(df[:, 3], ef @ LUMA, rtol=1e-12)     # V . n0 = Y(E)
    np.testing.assert_allclose(np.einsum("ij,ij->i", V, N), df[:, 3], rtol=1e-12)
    assert not eb.any() and not db.any()                              # nothing below
    # the display's formula gives the irradiance of a tilted normal exactly
    tilt = np.array([0.4, 0.2, 1.0]) / np.linalg.norm([0.4, 0.2, 1.0])
    Nt = np.tile(tilt, (len(P), 1))
    et = direct.direct_irradiance(P, Nt, [_point(light)])[0]
    code = directional.encode(df, ef / math.pi)
    shown = evaluate(ef / math.pi, code, Nt)
    np.testing.assert_allclose(shown, et / math.pi, rtol=1e-10)


def test_two_lights_reproduce_the_irradiance_at_the_surface_normal():
    P, N = _grid()
    ems = [_point((0.7, -0.3, 1.5)), _point((-2.0, 0.5, 0.4), 300.0)]
    ef, _, df, _ = direct.direct_irradiance(P, N, ems, directions=True)
    np.testing.assert_allclose(df[:, 3], ef @ LUMA, rtol=1e-12)
    code = directional.encode(df, ef / math.pi)
    np.testing.assert_allclose(code[:, 3], 1.0, rtol=1e-12)        # all of it directional
    np.testing.assert_allclose(evaluate(ef / math.pi, code, N), ef / math.pi,
                               rtol=1e-10)
    # a light near the horizon keeps V . n0 = Y(E) (the floor of n0 . l)
    low = [_point((30.0, 0.0, 0.5))]
    e, _, d, _ = direct.direct_irradiance(P, N, low, directions=True)
    np.testing.assert_allclose(np.einsum("ij,ij->i", d[:, :3], N), e @ LUMA, rtol=1e-12)


def test_sun_and_non_directional_light():
    P, N = _grid(3)
    M = np.eye(4)
    c, s = math.cos(0.6), math.sin(0.6)
    M[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]       # local +Z tilted towards -y
    sun = Emitter("SUN", color=np.full(3, 2.0), matrix=M)
    ef, _, df, _ = direct.direct_irradiance(P, N, [sun], directions=True)
    V = df[:, :3] / np.linalg.norm(df[:, :3], axis=1, keepdims=True)
    np.testing.assert_allclose(V, np.tile(M[:3, 2], (len(P), 1)), atol=1e-12)
    # light without a direction (here: half of it) goes into 1 - f
    code = directional.encode(df, 2.0 * ef / math.pi)
    np.testing.assert_allclose(code[:, 3], 0.5, rtol=1e-12)
    assert not directional.encode(np.zeros((2, 4)), np.zeros((2, 3))).any()


def test_the_worlds_sun_keeps_its_direction_and_the_sky_does_not():
    """An equirectangular world: a dim sky and a 2 x 2-pixel sun.  With directions the
    irradiance is unchanged; the light vector points at the sun (its pixels' mean
    direction), holds the sun's share (V . n0 = Y(E_sun)), and the sky goes into 1 - f."""
    from shadow_maps.core import environment as env_mod, visibility
    H, W = 32, 64
    L = np.full((H, W, 3), 0.2, np.float32)
    L[9:11, 40:42] = 3000.0
    world = env_mod.Environment(radiance=L)
    P, N = _grid(3)
    tracer = visibility.build(np.array([[[5.0, 5.0, -1.0], [6.0, 5.0, -1.0], [5.0, 6.0, -1.0]]]))
    e0, _ = direct.direct_irradiance(P, N, [world], tracer)
    ef, _, df, _ = direct.direct_irradiance(P, N, [world], tracer, directions=True)
    np.testing.assert_array_equal(ef, e0)
    d = env_mod.sun_direction(world)
    assert d is not None and d[2] > 0.3                  # above the horizon: it lights
    V = df[:, :3] / np.linalg.norm(df[:, :3], axis=1, keepdims=True)
    c = N @ d
    want = d[None] - c[:, None] * N                      # V = Y (n0 + t / (n0 . l))
    want = N + want / c[:, None]
    np.testing.assert_allclose(V, want / np.linalg.norm(want, axis=1, keepdims=True),
                               atol=1e-12)
    e_sun = env_mod.environment_irradiance(world, P, N, tracer, split=True)[2]
    np.testing.assert_allclose(df[:, 3], e_sun @ LUMA, rtol=1e-12)
    f = directional.encode(df, ef / math.pi)[:, 3]
    assert np.all((f > 0.5) & (f < 1.0))                # the sun most, the sky the rest
    # a uniform world has no sun: nothing directional
    ef, _, df, _ = direct.direct_irradiance(P, N, [env_mod.Environment(color=(1, 1, 1))],
                                            tracer, directions=True)
    assert ef.any() and not df.any()


def _hash(res):
    h = hashlib.sha1()
    for p in res.pages:
        h.update(np.ascontiguousarray(p).tobytes())
    return h.hexdigest()


def test_directional_bake_keeps_the_maps_and_is_the_same_in_workers():
    """The Cornell box (lighting maps' white input): with directions on the maps are
    bit for bit those without, the input without them keeps its hash, and a process
    pool gives the serial bake's directions (task split too)."""
    sc = inputs.cornell_scene()
    full = inputs.selection_input(sc, range(sc[1].max() + 1))
    white = lighting_maps.white_input(full)
    on = lighting_maps.white_input(full)
    on.directional = True
    assert white.content_hash() != on.content_hash()
    assert "directional" not in str(white.to_plain())
    off = bake.bake(white, executors.SerialExecutor())
    res = bake.bake(on, executors.SerialExecutor())
    assert off.baked.direction is None
    assert _hash(res) == _hash(off)
    D = res.baked.direction
    assert D.shape == (len(res.baked), 4) and np.isfinite(D).all()
    # the Cornell box is lit by an emissive mesh only: no direction, f = 0
    assert not D.any()
    # a point light gives directions; a pool with small tasks gives the same numbers
    on.emitters = [_point((0.278, 0.5, 0.28), 1.0)]
    a = bake.bake(on, executors.SerialExecutor())
    ex = executors.ProcessExecutor(2)
    try:
        b = bake.bake(on, ex, texels_per_task=700)
    finally:
        ex.shutdown()
    assert np.array_equal(a.baked.direction, b.baked.direction)
    assert np.abs(a.baked.direction[:, 3]).max() > 0
    light = a.baked.radiance
    pages = directional.pages(on, a, light)
    assert len(pages) == len(a.pages) and pages[0].shape == a.pages[0].shape
    code = directional.encode(a.baked.direction, light)
    lit = light @ LUMA > 1e-6
    np.testing.assert_allclose(code[lit, 3], 1.0, rtol=1e-4)     # direct light only


def test_a_large_area_light_is_exact_for_normals_that_see_all_of_it():
    """A 1.6 x 1 m area light about 1 m from the receivers, off to one side: its direction
    is the polygon's vector irradiance, so the encoding gives the irradiance of any
    normal that keeps the whole light above its horizon exactly (the direction to the
    light's centre is up to 3.8 % off for these normals)."""
    M = np.eye(4)
    c, s = math.cos(0.6), math.sin(0.6)
    M[:3, :3] = [[c, 0, -s], [0, 1, 0], [s, 0, c]]       # faces down and towards +x
    M[:3, 3] = (-0.8, 0.1, 1.0)
    area = Emitter("AREA", color=np.full(3, 5.0), matrix=M, shape="RECTANGLE",
                   size=1.6, size_y=1.0)
    P, N = _grid(4)
    P = P * 0.3
    ef, _, df, _ = direct.direct_irradiance(P, N, [area], directions=True)
    assert (ef > 0).all()
    code = directional.encode(df, ef / math.pi)
    corners = area.area_polygon()
    for tilt in ([0.2, 0.0, 1.0], [-0.3, 0.2, 1.0], [0.0, -0.25, 1.0]):
        nt = np.asarray(tilt) / np.linalg.norm(tilt)
        assert ((corners[None] - P[:, None]) @ nt > 0).all()       # all of it in view
        Nt = np.tile(nt, (len(P), 1))
        et = direct.direct_irradiance(P, Nt, [area])[0]
        np.testing.assert_allclose(evaluate(ef / math.pi, code, Nt), et / math.pi,
                                   rtol=1e-9)
