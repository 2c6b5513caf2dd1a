"""Per-face views (htffac): reference/view point/up of cube.fac, projection."""
import math
import pathlib

import numpy as np
import pytest

from shadow_maps.core import cluster, fac, htf, views

import scenes

DATA = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data"


def cube_quads_ccw(n=1):
    """Axis cube, n x n quads per side, outward CCW (Blender's order)."""
    return scenes.cube_quads(n)


def sphere(seg=32, rings=16):
    th = np.pi * np.arange(1, rings) / rings
    ph = 2 * np.pi * np.arange(seg) / seg
    T, PH = np.meshgrid(th, ph, indexing="ij")
    pts = np.vstack([[0, 0, 1], np.stack([np.sin(T) * np.cos(PH), np.sin(T) * np.sin(PH),
                                          np.cos(T)], -1).reshape(-1, 3), [0, 0, -1]])
    v = lambda i, j: 1 + (i - 1) * seg + (j % seg)              # noqa: E731
    tris = [(0, v(1, j), v(1, j + 1)) for j in range(seg)]
    for i in range(1, rings - 1):
        for j in range(seg):
            tris += [(v(i, j), v(i + 1, j), v(i + 1, j + 1)),
                     (v(i, j), v(i + 1, j + 1), v(i, j + 1))]
    S = len(pts) - 1
    tris += [(S, v(rings - 1, j + 1), v(rings - 1, j)) for j in range(seg)]
    return pts, np.array(tris)


def cube_from_htf():
    s = htf.load(DATA / "cube.htf")
    r = cluster.cluster_polygons(s.points, s.poly_offsets, s.poly_indices, 10, 1e-6)
    return s, r


# ----------------------------------------------------------------------------
# cube.fac
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("winding", ["cw", "auto"])
def test_cube_fac_reproduced_from_cube_htf(winding):
    s, r = cube_from_htf()
    v = views.compute_views(s.points, s.poly_offsets, s.poly_indices, r.face,
                            texel_size=2 / 121, winding=winding)
    ref = fac.read(DATA / "cube.fac")
    np.testing.assert_array_equal(ref.index, np.arange(6))
    assert np.all(v.centre == ref.reference)
    assert np.all(v.view_point == ref.view_point)
    assert np.all(v.up == ref.up)
    assert np.all(v.focus == ref.focus)
    # -e 2/121 gives the example's 122 map vertices per side
    assert np.all(v.max_resolution == ref.resolution)
    # signs of zero: reported, not required (see docs/formats.md)
    same = np.signbit(v.up) == np.signbit(ref.up)
    print(f"up-vector zero signs matching cube.fac: {same.sum()}/18")


def test_blender_cube_ccw_gives_the_same_views():
    pts, off, idx = cube_quads_ccw(1)
    r = cluster.cluster_polygons(pts, off, idx, 10, 1e-6)
    v = views.compute_views(pts, off, idx, r.face, 0.1)          # default ccw
    vauto = views.compute_views(pts, off, idx, r.face, 0.1, winding="auto")
    np.testing.assert_array_equal(v.normal, vauto.normal)
    ref = fac.read(DATA / "cube.fac")
    for f in range(6):
        k = np.flatnonzero(np.all(ref.reference == v.centre[f], axis=1))
        assert k.size == 1
        assert np.all(v.view_point[f] == ref.view_point[k[0]])   # outside
        assert np.all(v.up[f] == ref.up[k[0]])


def test_up_rule_and_frame():
    pts, tris = sphere(32, 16)
    r = cluster.cluster_triangles(pts, tris, 30, 1e-6)
    v = views.compute_views(pts, np.arange(0, tris.size + 1, 3), tris.ravel(),
                            r.face, 0.05)
    n, u, w, up = v.normal, v.u_axis, v.v_axis, v.up
    I = np.einsum
    np.testing.assert_allclose(I("ij,ij->i", n, n), 1, atol=1e-12)
    np.testing.assert_allclose(I("ij,ij->i", u, u), 1, atol=1e-12)
    np.testing.assert_allclose(I("ij,ij->i", w, w), 1, atol=1e-12)
    np.testing.assert_allclose(I("ij,ij->i", u, w), 0, atol=1e-12)
    np.testing.assert_allclose(I("ij,ij->i", u, n), 0, atol=1e-12)
    np.testing.assert_allclose(np.cross(u, w), n, atol=1e-12)   # right-handed
    np.testing.assert_array_equal(up, w)
    # up is world Y projected: no component along u
    np.testing.assert_allclose(u[:, 1], 0, atol=1e-12)
    assert np.all(w[:, 1] >= -1e-12)
    # faces whose normal is exactly +-Y use up = +-Z (cube)
    pc, off, idx = cube_quads_ccw(1)
    rc = cluster.cluster_polygons(pc, off, idx, 10, 1e-6)
    vc = views.compute_views(pc, off, idx, rc.face, 0.1)
    for f in range(6):
        if abs(vc.normal[f, 1]) == 1:
            np.testing.assert_array_equal(vc.up[f], [0, 0, vc.normal[f, 1]])
    # Blender style Z up: the top face gets +Y (top view), the bottom -Y
    vz = views.compute_views(pc, off, idx, rc.face, 0.1, up=(0, 0, 1))
    top = np.flatnonzero(vz.normal[:, 2] == 1)[0]
    bottom = np.flatnonzero(vz.normal[:, 2] == -1)[0]
    np.testing.assert_array_equal(vz.up[top], [0, 1, 0])
    np.testing.assert_array_equal(vz.up[bottom], [0, -1, 0])
    side = np.flatnonzero(vz.normal[:, 0] == 1)[0]
    np.testing.assert_array_equal(vz.up[side], [0, 0, 1])
    vx = views.compute_views(pc, off, idx, rc.face, 0.1, up=(0, 0, 1),
                             up_fallback=(1, 0, 0))
    np.testing.assert_array_equal(vx.up[top], [1, 0, 0])


def test_view_distance_default_and_override():
    pts, off, idx = cube_quads_ccw(1)
    pts = pts * np.array([2.0, 1.0, 0.5])        # box 4 x 2 x 1
    r = cluster.cluster_polygons(pts, off, idx, 10, 1e-6)
    v = views.compute_views(pts, off, idx, r.face, 0.1)
    np.testing.assert_allclose(v.view_distance, v.extent.max(axis=1))
    np.testing.assert_allclose(np.linalg.norm(v.view_point - v.centre, axis=1),
                               v.extent.max(axis=1))
    v2 = views.compute_views(pts, off, idx, r.face, 0.1, view_distance=3.0)
    np.testing.assert_allclose(v2.view_point, v2.centre + 3.0 * v2.normal)


# ----------------------------------------------------------------------------
# projection and resolution
# ----------------------------------------------------------------------------
def test_map_vertices_project_to_integers_and_density_matches():
    pts, tris = sphere(32, 16)
    off = np.arange(0, tris.size + 1, 3)
    r = cluster.cluster_triangles(pts, tris, 20, 1e-6)
    tex = 0.013
    v = views.compute_views(pts, off, tris.ravel(), r.face, tex)
    for f in range(v.n_faces):
        mv = views.map_vertex_positions(v, f)
        rv, ru = mv.shape[:2]
        assert (ru, rv) == tuple(v.resolution[f])
        st = views.project(mv.reshape(-1, 3), np.full(ru * rv, f), v)
        jj, ii = np.meshgrid(np.arange(rv), np.arange(ru), indexing="ij")
        np.testing.assert_allclose(st[:, 0], ii.ravel(), atol=1e-9)
        np.testing.assert_allclose(st[:, 1], jj.ravel(), atol=1e-9)
        # neighbouring map vertices are texel_size apart in the world
        if ru > 1:
            d = np.linalg.norm(mv[:, 1:] - mv[:, :-1], axis=2)
            assert abs(d.mean() / tex - 1) < 0.05
        # the face's vertices fall inside the map
        corners = tris[r.face == f].ravel()
        s2 = views.project(pts[corners], np.full(corners.size, f), v)
        assert s2.min() >= -1e-9
        assert np.all(s2.max(axis=0) <= v.resolution[f] - 1 + 1e-9)
    # density on a planar face: world distances / texel units == texel size
    pc, offc, idxc = cube_quads_ccw(1)
    rc = cluster.cluster_polygons(pc, offc, idxc, 10, 1e-6)
    vc = views.compute_views(pc, offc, idxc, rc.face, tex)
    q = pc[idxc[:4]]
    st = views.project(q, np.zeros(4, int), vc)
    ratio = (np.linalg.norm(q[1:] - q[:-1], axis=1)
             / np.linalg.norm(st[1:] - st[:-1], axis=1))
    assert np.all(np.abs(ratio / tex - 1) < 0.05)
    np.testing.assert_array_equal(vc.resolution[0], [math.ceil(2 / tex) + 1] * 2)


def test_max_resolution_cap_and_face_texel_override():
    pts, off, idx = cube_quads_ccw(1)
    r = cluster.cluster_polygons(pts, off, idx, 10, 1e-6)
    v = views.compute_views(pts, off, idx, r.face, 0.001, max_resolution=256)
    assert np.all(v.resolution <= 256) and np.all(v.capped)
    assert np.all(v.resolution.max(axis=1) == 256)
    np.testing.assert_allclose(v.texel_size, 2 / 255)
    ft = np.full(6, 0.25)
    ft[2] = 0.5
    v2 = views.compute_views(pts, off, idx, r.face, 0.25, face_texel_size=ft)
    np.testing.assert_array_equal(v2.texel_size, [0.25, 0.25, 0.5, 0.25, 0.25, 0.25])
    np.testing.assert_array_equal(v2.resolution[2], [5, 5])
    np.testing.assert_array_equal(v2.resolution[0], [9, 9])
    assert not v2.capped.any()
    with pytest.raises(ValueError):
        views.compute_views(pts, off, idx, r.face, 0.0)
    ft[3] = np.nan                          # no placeholder: every face's size is given
    with pytest.raises(ValueError):
        views.compute_views(pts, off, idx, r.face, 0.25, face_texel_size=ft)
    with pytest.raises(ValueError):
        views.compute_views(pts, off, idx, r.face, 0.1, winding="left")


def test_degenerate_only_face_and_curved_depth():
    # a face made only of a zero-area triangle still gets a (tiny) view
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0.0], [1, 1, 0]])
    tris = np.array([[0, 1, 2], [0, 1, 3], [1, 4, 3]])
    v = views.compute_views(pts, np.arange(0, 10, 3), tris.ravel(), [1, 0, 0], 0.1)
    assert np.all(np.isfinite(v.centre)) and np.all(np.isfinite(v.view_point))
    assert np.all(v.resolution >= 2)
    # depth of a curved face brackets its vertices
    sp, st = sphere(32, 16)
    r = cluster.cluster_triangles(sp, st, 40, 1e-6)
    vs = views.compute_views(sp, np.arange(0, st.size + 1, 3), st.ravel(), r.face, 0.05)
    f = r.face[0]
    c = st[r.face == f].ravel()
    h = (sp[c] - vs.centre[f]) @ vs.normal[f]
    assert vs.depth[f, 0] <= h.min() + 1e-12 and h.max() <= vs.depth[f, 1] + 1e-12
    assert vs.depth[f, 1] - vs.depth[f, 0] > 0.01
