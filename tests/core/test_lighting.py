"""Lighting maps (core/lighting_maps.py) and the cell-mean albedo of textures (map_points.albedo)."""
import math

import numpy as np

from shadow_maps.core import bake, executors, indirect, lighting_maps, map_points, \
    visibility

import scenes  # noqa: E402  (sample_blends/, on the path from tests/conftest.py)
import inputs
from inputs import point_lights


def _input(tris, texel, albedo=0.5, emission=None, light=((0.5, 0.5, 1.0), (3.0, 3.0, 3.0))):
    return inputs.bake_input(tris, texel, albedo, emission, emitters=[light])


def _checker(n, square):
    y, x = np.mgrid[0:n, 0:n]
    v = (((x // square) + (y // square)) % 2).astype(np.float32)
    return np.repeat(v[..., None], 3, axis=2)


def _textured_quad(texel=0.1, n=256, square=8):
    quad = scenes.quad_grid([0, 0, 0], [1.0, 0, 0], [0, 1.0, 0])
    bi = _input(quad, texel, albedo=1.0)
    bi.tri_texture = np.zeros(len(bi.triangles), np.int64)
    uv = bi.triangles[:, :, :2].copy()           # the unit square's own coordinates
    bi.tri_uv = uv
    bi.textures = [_checker(n, square)]
    return bi


def _samples(bi):
    ft = map_points.FaceTriangles(bi.tri_face, bi.n_faces)
    return map_points.surface(bi, map_points.sample_rows(bi, ft, np.arange(bi.n_faces)))


def test_albedo_of_a_texture_finer_than_the_texels_is_its_cell_mean():
    """A 256² checker of 8-pixel squares (3.1 mm) on a 1 m quad at 10 cm texels: each
    map vertex's albedo is the mean over its texel's cell (25.6 pixels wide) within
    0.02 of a brute-force mean over 128 x 128 points, where a point sample is 0 or 1."""
    bi = _textured_quad()
    s = _samples(bi)
    s = s.take(s.interior)
    got = map_points.albedo(bi, s)[:, 0]
    uv = np.einsum("nk,nkd->nd", s.bary, bi.tri_uv[s.tri])
    c = (np.arange(128) + 0.5) / 128 - 0.5
    grid = np.stack(np.meshgrid(c, c, indexing="xy"), -1).reshape(-1, 2) * 0.1   # metres = uv
    pts = (uv[:, None, :] + grid[None]).reshape(-1, 2)
    want = map_points.bilinear_repeat(bi.textures[0], pts).reshape(len(s), -1, 3)[..., 0]
    want = want.mean(axis=1)
    assert len(s) > 50
    assert np.abs(got - want).max() < 0.02
    assert 0.4 < got.min() and got.max() < 0.6
    point = map_points.bilinear_repeat(bi.textures[0], uv)[:, 0]
    assert np.abs(point - 0.5).mean() > 0.2         # what a point sample would give


def test_lighting_bake_stores_irradiance_over_pi_and_radiance_is_albedo_times_it():
    """Direct light: the white input's pages are E/pi at every map vertex (emission
    left out), and the radiance result is cell albedo x E/pi + emission."""
    bi = _textured_quad()
    bi.tri_emission[:] = [0.1, 0.2, 0.3]
    white = lighting_maps.white_input(bi)
    with executors.SerialExecutor() as ex:
        res = bake.bake(white, ex, irradiance=point_lights)
    s = _samples(bi)
    Ef, _ = point_lights(s.points, s.normals, bi.emitters)
    ox, oy = bi.atlas.offset[0]
    got = res.pages[0][oy + s.j, ox + s.i, :3]
    np.testing.assert_allclose(got, (Ef / math.pi).astype(np.float32), rtol=1e-6)
    rr = lighting_maps.radiance_result(bi, res)
    want = map_points.albedo(bi, rr.baked.samples()) * res.baked.radiance + [0.1, 0.2, 0.3]
    np.testing.assert_allclose(rr.baked.radiance, want.astype(np.float32), rtol=1e-6)
    assert rr.pages is res.pages and list(rr.side) == list(res.side)


def test_lighting_with_inter_reflection_times_albedo_is_the_radiance_bake():
    """A floor and a wall (albedo 0.6, 0.4, 0.2) lit by a point light, with
    inter-reflection: albedo x the lighting map equals the radiance bake at every map
    vertex (1e-4 relative: the same solve, fed with float32-rounded radiance)."""
    floor = scenes.quad_grid([0, 0, 0], [1.0, 0, 0], [0, 1.0, 0])
    wall = scenes.quad_grid([0, 0, 0], [0, 1.0, 0], [0, 0, 1.0])
    tris = np.concatenate([floor, wall])
    albedo = np.array([0.6, 0.4, 0.2])
    bi = _input(tris, 0.1, albedo=albedo, light=((0.6, 0.5, 0.5), (2.0, 2.0, 2.0)))
    tracer = visibility.build(bi.triangles)
    with executors.SerialExecutor() as ex:
        rad = bake.bake(bi, ex, irradiance=point_lights)
        white = bake.bake(lighting_maps.white_input(bi), ex, irradiance=point_lights)
    ind_r = indirect.Indirect(bi, rad, tracer, threshold=1e-3)
    ind_l = indirect.Indirect(bi, lighting_maps.radiance_result(bi, white), tracer, threshold=1e-3)
    for ind in (ind_r, ind_l):
        for _ in ind.steps():
            pass
    pr = ind_r.pages()
    pl = lighting_maps.pages(bi, white, ind_l.texels, ind_l.texel_irradiance())
    tx = ind_l.texels
    assert np.abs(ind_l.texel_irradiance()).max() > 0
    for f in range(bi.n_faces):
        sel = tx.face == f
        ox, oy = bi.atlas.offset[f]
        p = bi.atlas.page[f]
        r = pr[p][oy + tx.j[sel], ox + tx.i[sel], :3]
        lt = pl[p][oy + tx.j[sel], ox + tx.i[sel], :3]
        np.testing.assert_allclose(albedo * lt, r, rtol=1e-4, atol=1e-7)
