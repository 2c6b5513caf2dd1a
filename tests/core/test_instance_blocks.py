"""Collection instances' blocks (core/instances.py): moved views, the grid, the UVs."""
import numpy as np

from shadow_maps.core import atlas as A
from shadow_maps.core import instances as I
from shadow_maps.core import layout as L
from shadow_maps.core import views as V


def _box():
    p = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.4
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return p, np.arange(0, 25, 4), np.array(quads).ravel(), np.arange(6)


def _matrix(angle, scale, shift):
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[:3, :3] = scale * np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    m[:3, 3] = shift
    return m


def test_moved_views_are_the_views_of_the_moved_faces_map_vertices():
    p, o, i, f = _box()
    lay = L.build_layout(p, o, i, f, 0.05, margin=2)
    ms = np.array([np.eye(4), _matrix(0.7, 1.3, (2, -1, 0.5)), _matrix(-2.0, 0.8, (0, 3, 0))])
    moved = I.moved_views(lay.views, ms)
    F = len(f)
    for n, m in enumerate(ms):
        for face in range(F):
            a = V.map_vertex_positions(lay.views, face)
            b = V.map_vertex_positions(moved, n * F + face)
            np.testing.assert_allclose(b, a @ m[:3, :3].T + m[:3, 3], atol=1e-12)
            np.testing.assert_allclose(np.cross(moved.u_axis[n * F + face],
                                                moved.v_axis[n * F + face]),
                                       moved.normal[n * F + face], atol=1e-12)
    assert I.similarity(ms[1]) == np.float64(1.3) or abs(I.similarity(ms[1]) - 1.3) < 1e-12
    shear = np.eye(4)
    shear[0, 1] = 0.2
    assert I.similarity(shear) is None and I.similarity(np.diag([-1.0, 1, 1, 1])) is None


def test_blocks_do_not_overlap_and_shifts_move_the_uvs_to_each_block():
    p, o, i, f = _box()
    lay = L.build_layout(p, o, i, f, 0.05, margin=2)
    ms = np.array([_matrix(0.1 * k, 1.0, (k, 0, 0)) for k in range(23)])
    views, atlas, info = I.append_blocks(lay.views, lay.atlas, lay.views, lay.atlas, ms,
                                         atlas_size=64)
    A.validate(atlas)                  # no two maps (with margins) overlap
    assert atlas.n_pages > 2 and len(set(map(tuple, atlas.page_sizes[1:]))) == 1
    tile = L.page_tiles(atlas)
    uv, shifts = I.block_uv(lay.loop_uv, lay.atlas.page_sizes[0], info, tile)
    F = len(f)
    loop_face = np.repeat(lay.face, np.diff(o))
    st = A.plane_from_uv(lay.loop_uv, loop_face, lay.atlas)
    for n in range(len(ms)):
        faces = info["first_face"] + n * F + loop_face
        want = A.uv_from_plane(st, faces, atlas) + L.udim_offset(tile[atlas.page[faces]])
        np.testing.assert_allclose(uv + shifts[n], want, atol=1e-12)
