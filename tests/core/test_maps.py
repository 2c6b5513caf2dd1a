"""ShadowMap (tests/core/shadow_map.py): the report's per-face map class."""
import numpy as np
import pytest

from shadow_maps.core import bake, executors, map_points, views

import inputs
import scenes
import shadow_map as maps
import standins


def tilted_map(seed=0, ru=7, rv=5, channels=3):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    vals = rng.uniform(0, 2, size=(rv, ru, channels))
    return maps.ShadowMap(rng.normal(size=3), q[0], q[1], [-0.31, -0.17], 0.07, vals,
                          q[2])


def test_get_at_map_vertices_returns_the_stored_values_exactly():
    m = tilted_map()
    P = m.vertex_positions()
    got = m.get(P.reshape(-1, 3))
    assert got.tobytes() == m.values.reshape(-1, 3).tobytes()
    # off the plane along the normal: same (orthographic projection)
    got2 = m.get(P.reshape(-1, 3) + 0.3 * m.normal)
    assert got2.tobytes() == m.values.reshape(-1, 3).tobytes()


def test_get_interpolates_bilinearly():
    m = tilted_map(1)
    ru, rv = m.resolution
    # a bilinear function a + b s + c t + d s t is reproduced exactly
    I, J = np.meshgrid(np.arange(ru), np.arange(rv))
    f = lambda s, t: np.stack([1 + 2 * s - t + 0.5 * s * t, 3 * s, -t], -1)
    m.values = f(I.astype(float), J.astype(float))
    rng = np.random.default_rng(2)
    st = rng.uniform([0, 0], [ru - 1, rv - 1], size=(500, 2))
    P = (m.centre + ((m.origin[0] + st[:, :1] * m.texel_size) * m.u_axis)
         + ((m.origin[1] + st[:, 1:] * m.texel_size) * m.v_axis))
    np.testing.assert_allclose(m.get(P), f(st[:, 0], st[:, 1]), atol=1e-12)
    # midpoint of a cell: mean of its four vertices; along an edge: linear
    m = tilted_map(3)
    V = m.vertex_positions()
    mid = V[1:, 1:] + V[:-1, :-1]
    np.testing.assert_allclose(
        m.get((0.5 * mid).reshape(-1, 3)).reshape(rv - 1, ru - 1, 3),
        0.25 * (m.values[1:, 1:] + m.values[:-1, :-1] + m.values[1:, :-1]
                + m.values[:-1, 1:]), atol=1e-12)
    a = 0.3 * V[2, 3] + 0.7 * V[2, 4]
    np.testing.assert_allclose(m.get(a[None])[0],
                               0.3 * m.values[2, 3] + 0.7 * m.values[2, 4], atol=1e-12)
    # outside the grid: clamped to the border
    far = V[0, 0] - 5 * m.texel_size * (m.u_axis + m.v_axis)
    assert np.array_equal(m.get(far[None])[0], m.values[0, 0])


def test_set_writes_the_nearest_map_vertex():
    m = tilted_map(4)
    V = m.vertex_positions()
    jitter = 0.4 * m.texel_size * (m.u_axis - m.v_axis)
    m.set([V[1, 2] + jitter, V[3, 4] - jitter, V[3, 4]], [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    assert m.values[1, 2].tolist() == [1, 2, 3]
    assert m.values[3, 4].tolist() == [7, 8, 9]          # last write wins
    assert m.nearest_vertex(V[2, 5][None]).tolist() == [[5, 2]]


def test_save_load_round_trip(tmp_path):
    m = tilted_map(5)
    m.save(tmp_path / "m.npz")
    b = maps.ShadowMap.load(tmp_path / "m.npz")
    for k in ("centre", "u_axis", "v_axis", "normal", "origin", "values"):
        assert np.array_equal(getattr(b, k), getattr(m, k))
    assert b.texel_size == m.texel_size
    P = np.random.default_rng(0).normal(size=(20, 3))
    assert np.array_equal(b.get(P), m.get(P))
    np.savez(tmp_path / "x.npz", format=np.array("other"))
    with pytest.raises(ValueError):
        maps.ShadowMap.load(tmp_path / "x.npz")


def test_from_atlas_reproduces_the_baked_map_vertices():
    sc = scenes.cornell_box()
    tris = sc.triangles / 1000.0
    bi = inputs.bake_input(tris, 0.03, 0.7, 0.0, emitters=[{"position": [0.278, 0.5, 0.28],
                                                            "intensity": [1.0, 1.0, 1.0]}],
                           epsilon=1e-6, up=(0, 1, 0))
    lay = bi                         # its views and atlas
    res = bake.bake(bi, executors.SerialExecutor(),
                    irradiance=standins.point_light_irradiance)
    for f in range(bi.n_faces):
        m = maps.ShadowMap.from_atlas(lay.views, lay.atlas, res.pages, f)
        assert m.resolution == tuple(lay.views.resolution[f])
        s = map_points.sample_rows(bi, map_points.FaceTriangles(bi.tri_face, bi.n_faces), [f])
        # map vertex (i, j) is the atlas texel offset + (i, j)
        grid = views.map_vertex_positions(lay.views, f)
        got = m.get(grid[s.j, s.i])
        ox, oy = lay.atlas.offset[f]
        want = res.pages[lay.atlas.page[f]][oy + s.j, ox + s.i, :3]
        assert np.array_equal(got, want.astype(np.float64))
