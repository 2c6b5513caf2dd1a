"""The bake (core/bake.py): sampling of map vertices, sides, dilation, tasks."""
import math

import numpy as np
import pytest

from shadow_maps.core import bake, cluster, direct, emitters, executors, layout, map_points, \
    views

import inputs
import scenes
import standins
from inputs import point_lights

SERIAL = executors.SerialExecutor()


# -- helpers --------------------------------------------------------------------
def make_input(tris, face=None, texel=0.05, margin=2, albedo=0.5, emission=0.0,
               emitters=(), angle=5.0, up=(0, 0, 1)):
    """`inputs.bake_input` in this file's argument order, with no emitters by default."""
    return inputs.bake_input(tris, texel, albedo, emission, list(emitters), face, margin,
                             angle, up=up)


def sample_face(bi, f):
    """Every map vertex of face ``f`` as the bake samples it (points, normals),
    with ``texel``, its flat index ``j * res_u + i``."""
    ft = map_points.FaceTriangles(bi.tri_face, bi.n_faces)
    s = map_points.surface(bi, map_points.sample_rows(bi, ft, [f]))
    s.texel = s.j * int(bi.views.resolution[f][0]) + s.i
    return s


def rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def height_field(n=6, amp=0.03, seed=1):
    """A gently curved n x n quad patch (one face)."""
    g = np.linspace(0, 1, n + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    Z = amp * np.sin(3 * X + 1) * np.cos(2 * Y)
    P = np.stack([X, Y, Z], -1)
    a, b, c, d = P[:-1, :-1], P[1:, :-1], P[1:, 1:], P[:-1, 1:]
    tris = np.concatenate([np.stack([a, b, c], 2).reshape(-1, 3, 3),
                           np.stack([a, c, d], 2).reshape(-1, 3, 3)])
    return tris @ rotation(seed).T


def point_on_triangle(P, V, tol):
    """Distance from P to triangle V's plane and barycentric check."""
    n = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    dist = np.abs(np.einsum("ij,ij->i", P - V[:, 0], n))
    return dist.max() < tol


# -- sampling -------------------------------------------------------------------
def test_points_on_face_triangles_and_project_to_integers():
    tris = height_field()
    bi = make_input(tris, face=np.zeros(len(tris), int), texel=0.04)
    s = sample_face(bi, 0)
    ru, rv = bi.views.resolution[0]
    assert s.inside.sum() > 0.8 * ru * rv * 0.5
    V = bi.triangles[s.tri]
    # the point is the barycentric combination, barycentrics are valid
    assert np.all(s.bary >= 0) and np.allclose(s.bary.sum(1), 1, atol=1e-15)
    assert np.allclose(np.einsum("nk,nkd->nd", s.bary, V), s.points, atol=1e-15)
    assert point_on_triangle(s.points, V, 1e-13)
    st = views.project(s.points[s.inside], np.zeros(s.inside.sum(), int), bi.views)
    ij = np.stack([s.i, s.j], 1)[s.inside]
    assert np.abs(st - ij).max() < 1e-9
    # every map vertex inside the projected face was found (brute force)
    pts2 = views.project(tris.reshape(-1, 3), np.zeros(3 * len(tris), int),
                         bi.views).reshape(-1, 3, 2)
    I, J = np.meshgrid(np.arange(ru), np.arange(rv))
    grid = np.stack([I.ravel(), J.ravel()], 1).astype(float)
    found = np.zeros(len(grid), bool)
    for a, b, c in pts2:
        bb, d = map_points.barycentric_2d(grid, a, b, c)
        found |= np.all(bb >= 1e-7, axis=1)
    lin = s.texel[s.inside]
    assert np.all(np.isin(np.flatnonzero(found), lin))
    # normals are unit and face the view normal
    assert np.allclose(np.linalg.norm(s.normals, axis=1), 1)
    assert np.all(s.normals @ bi.views.normal[0] > 0.9)


def test_planar_face_vertices_are_view_plane_grid_points():
    R = rotation(7)
    quad = scenes.quad_grid([0.1, 0.2, 0.3], [0.7, 0, 0], [0, 0.45, 0], 3, 2) @ R.T
    bi = make_input(quad, face=np.zeros(len(quad), int), texel=0.03)
    s = sample_face(bi, 0)
    grid = views.map_vertex_positions(bi.views, 0)
    ins = s.inside
    assert ins.sum() > 150
    assert np.abs(s.points[ins] - grid[s.j[ins], s.i[ins]]).max() < 1e-13


def test_outside_vertices_take_the_nearest_point_of_the_face():
    # a rotated triangle: many footprint vertices beside slanted edges
    tri = np.array([[[0, 0, 0], [1.0, 0.13, 0], [0.31, 0.77, 0]]]) @ rotation(3).T
    bi = make_input(tri, face=[0], texel=0.031)
    s = sample_face(bi, 0)
    ru, rv = bi.views.resolution[0]
    st_tri = views.project(tri[0], np.zeros(3, int), bi.views)
    out = ~s.inside
    assert out.sum() > 20
    ij = np.stack([s.i, s.j], 1).astype(float)
    # the footprint: every vertex within L-inf distance 1 of the triangle
    I, J = np.meshgrid(np.arange(ru), np.arange(rv))
    grid = np.stack([I.ravel(), J.ravel()], 1).astype(float)
    edges = np.concatenate([np.linspace(st_tri[k], st_tri[(k + 1) % 3], 4001)
                            for k in range(3)])
    bb, _ = map_points.barycentric_2d(grid, *st_tri)
    linf = np.where(np.all(bb >= 0, axis=1), 0.0, np.inf)
    for a in range(0, len(grid), 64):      # outside: attained on the boundary
        g = grid[a:a + 64]
        dd = np.abs(edges[None] - g[:, None]).max(2).min(1)
        linf[a:a + 64] = np.minimum(linf[a:a + 64], dd)
    want = np.flatnonzero(linf <= 1 + 1e-6)
    assert set(s.texel.tolist()) >= set(want.tolist())
    assert set(s.texel.tolist()) <= set(np.flatnonzero(linf <= 1 + 2e-3).tolist())
    # outside samples: on the triangle, at its nearest point (2-D distance),
    # moved map_points.EDGE_INSET texels inside (off the edge)
    st = views.project(s.points[out], np.zeros(out.sum(), int), bi.views)
    d = np.linalg.norm(st - ij[out], axis=1)
    for k, g in enumerate(ij[out]):
        best = np.linalg.norm(edges - g, axis=1).min()
        assert best - 1e-9 <= d[k] <= best + 1.01 * map_points.EDGE_INSET
        assert d[k] >= best - 2e-3            # edges sampled every ~1e-3
    assert point_on_triangle(s.points, bi.triangles[s.tri], 1e-13)
    # the extrapolated plane point would differ: the clamp moved them
    assert d.min() > 0


def test_outside_vertices_never_enter_a_neighbouring_wall():
    # floor z=0 and a wall x=0.5 (facing -x) meeting it: a floor map vertex
    # beyond the floor's edge must not be evaluated inside the wall
    floor = scenes.quad_grid([0, 0, 0], [0.5, 0, 0], [0, 0.5, 0])
    wall = scenes.quad_grid([0.5, 0, 0], [0, 0, 0.5], [0, 0.5, 0])
    tris = np.concatenate([floor, wall])
    bi = make_input(tris, face=[0, 0, 1, 1], texel=0.033)
    s = sample_face(bi, 0)
    assert np.all(s.points[:, 0] <= 0.5 + 1e-15)
    assert np.all(s.points[:, :2] >= -1e-15)
    assert (~s.inside).any()


# -- radiance -------------------------------------------------------------------
def test_plane_under_point_light_matches_closed_form():
    R = rotation(11)
    quad = scenes.quad_grid([0, 0, 0], [1.0, 0, 0], [0, 0.8, 0], 2, 2) @ R.T
    light = (R @ [0.3, 0.4, 0.9], np.array([2.0, 1.0, 0.5]))
    albedo = np.array([0.5, 0.6, 0.7])
    bi = make_input(quad, face=np.zeros(len(quad), int), texel=0.04, albedo=albedo,
                    emitters=[light])
    res = bake.bake(bi, SERIAL, irradiance=point_lights)
    assert res.side[0] == 0
    s = sample_face(bi, 0)
    d = light[0] - s.points
    r = np.linalg.norm(d, axis=1)
    cos = d @ (R @ [0, 0, 1]) / r
    want = albedo * light[1] * (cos / r ** 2)[:, None] / math.pi
    ox, oy = bi.atlas.offset[0]
    img = res.pages[bi.atlas.page[0]]
    got = img[oy + s.j, ox + s.i]
    ins = s.inside
    assert ins.sum() > 400
    np.testing.assert_allclose(got[ins, :3], want[ins].astype(np.float32), rtol=2e-7)
    assert np.all(got[:, 3] == 1)


def test_emission_counted_once_and_textured_albedo():
    quad = scenes.quad_grid([0, 0, 0], [1.0, 0, 0], [0, 1.0, 0])
    tex = np.zeros((2, 2, 3), np.float32)
    tex[:] = [0.25, 0.5, 1.0]
    bi = make_input(quad, face=[0, 0], texel=0.1, albedo=0.8, emission=[1.0, 2.0, 3.0],
                    emitters=[((0.5, 0.5, 1.0), (1.0, 1.0, 1.0))])
    bi.tri_texture = np.zeros(2, np.int64)
    bi.tri_uv = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    bi.textures = [tex]
    res = bake.bake(bi, SERIAL, irradiance=point_lights)
    s = sample_face(bi, 0)
    Ef, _ = point_lights(s.points, s.normals, bi.emitters)
    want = np.array([1.0, 2.0, 3.0]) + 0.8 * tex[0, 0] * Ef / math.pi
    ox, oy = bi.atlas.offset[0]
    got = res.pages[0][oy + s.j, ox + s.i, :3]
    np.testing.assert_allclose(got, want.astype(np.float32), rtol=1e-6)


# -- sides ----------------------------------------------------------------------
def test_box_with_outward_normals_lit_from_inside_bakes_its_inside():
    box = scenes.box([0, 0, 0], [1, 1, 1], n=2, inward=False)
    light = ((0.4, 0.5, 0.6), (1.0, 1.0, 1.0))
    bi = make_input(box, texel=0.05, emitters=[light])
    assert bi.n_faces == 6
    # view normals point outward
    assert np.all(np.einsum("ij,ij->i", bi.views.normal, bi.views.centre - 0.5) > 0)
    res = bake.bake(bi, SERIAL, irradiance=point_lights)
    assert res.side.tolist() == [1] * 6
    assert np.all(res.power[:, 0] == 0) and np.all(res.power[:, 1] > 0)
    assert res.two_sided == []
    for f in range(6):                      # baked texels carry the inside light
        s = sample_face(bi, f)
        _, Eb = point_lights(s.points, s.normals, bi.emitters)
        ox, oy = bi.atlas.offset[f]
        got = res.pages[bi.atlas.page[f]][oy + s.j, ox + s.i, :3]
        np.testing.assert_allclose(got, (0.5 * Eb / math.pi).astype(np.float32),
                                   rtol=1e-6)
    # same box facing inward: the front is baked
    bi2 = make_input(box[:, ::-1], texel=0.05, emitters=[light])
    assert bake.bake(bi2, SERIAL, irradiance=point_lights).side.tolist() == [0] * 6


def test_floor_lit_from_above_and_two_sided_report():
    floor = scenes.quad_grid([0, 0, 0], [1, 0, 0], [0, 1, 0])
    above = ((0.5, 0.5, 1.0), (1.0, 1.0, 1.0))
    bi = make_input(floor, texel=0.05, emitters=[above])
    res = bake.bake(bi, SERIAL, irradiance=point_lights)
    assert res.side.tolist() == [0] and res.two_sided == []
    below = ((0.5, 0.5, -1.0), (0.3, 0.3, 0.3))
    bi = make_input(floor, texel=0.05, emitters=[above, below])
    res = bake.bake(bi, SERIAL, irradiance=point_lights)
    assert res.side.tolist() == [0] and res.two_sided == [0]
    assert res.power[0, 1] == pytest.approx(0.3 * res.power[0, 0])
    flipped = make_input(floor[:, ::-1], texel=0.05, emitters=[above])
    assert bake.bake(flipped, SERIAL, irradiance=point_lights).side.tolist() == [1]


def test_boundary_leaks_do_not_flip_a_face_to_its_back():
    # Cornell box, shadowed point light under the ceiling: every face's lit
    # (or unlit) front is baked, although shadow rays from the back of the
    # blocks' corner edges reach the light (the boundary is left out)
    bi = cornell()
    bi.emitters = [{"position": [0.278, 0.5478, 0.2795], "intensity": [1, 1, 1]}]
    res = bake.bake(bi, SERIAL, irradiance=standins.shadowed_point_irradiance)
    assert res.side.tolist() == [0] * bi.n_faces
    assert res.two_sided == []


# -- dilation -------------------------------------------------------------------
def cornell(texel=0.02, margin=3, emission=None):
    sc = scenes.cornell_box()
    tris = sc.triangles / 1000.0
    T = len(tris)
    pts, off, idx = scenes.soup_polygons(tris)
    face = cluster.cluster_polygons(pts, off, idx, 5.0, 1e-6).face
    lay = layout.build_layout(pts, off, idx, face, texel, margin=margin, up=(0, 1, 0))
    emi = np.zeros((T, 3)) if emission is None else emission(face)
    return bake.BakeInput(tris, face, 0.0 if emission else 0.7, emi, lay.views,
                          lay.atlas, emitters=[((0.278, 0.5, 0.28), (1.0, 0.9, 0.8))])


def test_dilation_never_mixes_faces_and_fills_the_margin_ring():
    codes = lambda face: np.stack([face + 1.0, 2.0 * face + 1, face * 0 + 1], 1)
    bi = cornell(emission=codes)
    res = bake.bake(bi, SERIAL, irradiance=point_lights)
    m = bi.atlas.margin
    assert len(res.pages) == 1
    img = res.pages[0]
    owner = np.full(img.shape[:2], -1)
    for f in range(bi.n_faces):
        ru, rv = bi.views.resolution[f]
        ox, oy = bi.atlas.offset[f]
        win = img[oy - m:oy + rv + m, ox - m:ox + ru + m]
        a = win[..., 3] == 1
        # every filled texel of the face's window has the face's own code
        assert np.all(win[a, :3] == np.array([f + 1.0, 2 * f + 1, 1], np.float32))
        owner[oy - m:oy + rv + m, ox - m:ox + ru + m][a] = f
        # no empty texel within Chebyshev distance m of the face's samples
        s = sample_face(bi, f)
        near = np.zeros(win.shape[:2], bool)
        for dy in range(-m, m + 1):
            for dx in range(-m, m + 1):
                near[s.j + m + dy, s.i + m + dx] = True
        assert np.all(a[near])
    # nothing filled outside the grown rectangles
    assert np.all(img[owner < 0, 3] == 0)
    # faces sampled on their whole map (the walls) fill their grown rectangle
    full = [f for f in range(bi.n_faces)
            if len(sample_face(bi, f).texel) == np.prod(bi.views.resolution[f])]
    assert len(full) >= 3
    for f in full:
        ru, rv = bi.views.resolution[f]
        ox, oy = bi.atlas.offset[f]
        assert np.all(img[oy - m:oy + rv + m, ox - m:ox + ru + m, 3] == 1)


# -- tasks and determinism ------------------------------------------------------
def test_tasks_cover_every_map_vertex_once():
    """Blocks of about the task size: small faces share one, a large face is cut
    into row ranges; every row of every face in exactly one task."""
    bi = cornell()
    tasks = bake.make_tasks(bi, texels_per_task=300)
    res = bi.views.resolution
    rows = {f: [] for f in range(bi.n_faces)}
    for t in tasks:
        assert list(t.faces) == sorted(set(t.faces))                # ascending, distinct
        for f, r0, r1 in zip(t.faces, t.row0, t.row1):
            rows[f].append((r0, r1))
        split = [f for f, r0, r1 in zip(t.faces, t.row0, t.row1) if (r0, r1) != (0, res[f, 1])]
        assert not split or len(t.faces) == 1                       # a cut face is alone
    for f, rr in rows.items():
        rr.sort()
        assert rr[0][0] == 0 and rr[-1][1] == res[f, 1]
        assert all(a[1] == b[0] for a, b in zip(rr, rr[1:]))
    assert max(t.n_texels for t in tasks) < 300 + res[:, 0].max()
    assert any(len(t.faces) > 1 for t in bake.make_tasks(bi, texels_per_task=4000))


def test_determinism_across_task_sizes_and_order():
    bi = cornell()
    ref = bake.bake(bi, SERIAL, irradiance=point_lights, texels_per_task=10 ** 9)
    for n in (37, 500):
        other = bake.bake(bi, SERIAL, irradiance=point_lights, texels_per_task=n)
        assert other.n_tasks > ref.n_tasks
        for a, b in zip(ref.pages, other.pages):
            assert a.tobytes() == b.tobytes()
        # power (the side rule's) is summed in texel order: the same bits
        assert other.power.tobytes() == ref.power.tobytes()
        assert other.side.tolist() == ref.side.tolist()
    # reversed completion order gives the same images and power sums
    ctx = bake.Context(bi, point_lights)
    tasks = bake.make_tasks(bi, 200)
    results = [bake.run_task(t, ctx) for t in reversed(tasks)]
    a = bake.assemble(bi, results, 0.1, 0.0)
    b = bake.assemble(bi, results[::-1], 0.1, 0.0)
    assert a.pages[0].tobytes() == b.pages[0].tobytes()
    assert a.power.tobytes() == b.power.tobytes()


def test_steps_generator_progress_and_cancel():
    bi = cornell()
    run = bake.Bake(bi, SERIAL, irradiance=point_lights, texels_per_task=500)
    seen = list(run.steps())
    assert seen[0] == (0, run.total) and seen[-1] == (run.total, run.total)
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))
    assert len(seen) == len(run.tasks) + 1
    res = run.result()
    assert res.texels == sum(len(sample_face(bi, f).texel)
                             for f in range(bi.n_faces))
    assert res.seconds > 0 and res.task_seconds > 0
    # the task results are not kept beside the assembled result (82 bytes a texel)
    assert run.results_in == len(run.tasks) and run._results == []
    run2 = bake.Bake(bi, SERIAL, irradiance=point_lights, texels_per_task=500)
    for k, _ in enumerate(run2.steps()):
        if k == 3:
            break
    assert run2.cancelled
    with pytest.raises(RuntimeError):
        run2.result()
    # cancel() from outside (an operator's Esc) while the generator is
    # suspended: the next step ends the iteration, no further task runs
    run3 = bake.Bake(bi, SERIAL, irradiance=point_lights, texels_per_task=500)
    gen = run3.steps()
    next(gen), next(gen)
    run3.cancel()
    assert list(gen) == [] and run3.results_in == 1 and run3.cancelled


def test_bake_input_npz_round_trip(tmp_path):
    bi = cornell()
    path = tmp_path / "in.npz"
    bi.save(path)
    back = bake.BakeInput.load(path)
    assert back.content_hash() == bi.content_hash()
    assert type(back.views) is type(bi.views)
    assert back.emitters == [((0.278, 0.5, 0.28), (1.0, 0.9, 0.8))]
    with np.load(path, allow_pickle=False) as z:      # no pickles inside
        assert "__meta__" in z.files


def test_supersampling_averages_the_central_half_of_each_texel():
    """supersample=2: each map vertex is the mean of 4 points at (+-1/8, +-1/8) texel,
    the cell centres of a 2 x 2 grid over the central half of the texel."""
    R = rotation(5)
    quad = scenes.quad_grid([0, 0, 0], [1.0, 0, 0], [0, 0.8, 0], 2, 2) @ R.T
    light = (R @ [0.3, 0.4, 0.3], np.array([2.0, 1.0, 0.5]))
    albedo = np.array([0.5, 0.6, 0.7])
    bi = make_input(quad, face=np.zeros(len(quad), int), texel=0.04, albedo=albedo,
                    emitters=[light])
    bi.supersample = 2
    res = bake.bake(bi, SERIAL, irradiance=point_lights)
    s = sample_face(bi, 0)
    v = bi.views
    want = np.zeros((len(s.texel), 3))
    offsets = map_points.subsample_offsets(2)
    assert np.allclose(np.abs(offsets), 0.125) and len(offsets) == 4
    for dx, dy in offsets:   # the plane is flat: the offset point is on the face
        p = s.points + (dx * v.u_axis[0] + dy * v.v_axis[0]) * v.texel_size[0]
        d = light[0] - p
        r = np.linalg.norm(d, axis=1)
        cos = d @ (R @ [0, 0, 1]) / r
        want += albedo * light[1] * (cos / r ** 2)[:, None] / math.pi / len(offsets)
    ox, oy = bi.atlas.offset[0]
    got = res.pages[bi.atlas.page[0]][oy + s.j, ox + s.i]
    interior = s.interior
    assert interior.sum() > 300
    np.testing.assert_allclose(got[interior, :3], want[interior].astype(np.float32), rtol=1e-6)
    # and it differs from the point value where the light field curves
    point = bake.bake(make_input(quad, face=np.zeros(len(quad), int), texel=0.04,
                                 albedo=albedo, emitters=[light]), SERIAL, irradiance=point_lights)
    assert not np.array_equal(point.pages[0], res.pages[0])


def _floor_with_box(texel=0.02):
    floor = scenes.quad_grid([-0.5, -0.5, 0], [1.0, 0, 0], [0, 1.0, 0], 1, 1)
    block = scenes.box([-0.13, -0.11, 0.0], [0.13, 0.17, 0.25])
    tris = np.concatenate([floor, block])
    light = emitters.from_blender_light(
        "POINT", np.array([[1, 0, 0, 0.4], [0, 1, 0, -0.3], [0, 0, 1, 1.2], [0, 0, 0, 1.0]]),
        energy=200.0)
    bi = make_input(tris, texel=texel, albedo=0.8, up=(0, 1, 0))
    bi.emitters = [light]
    return bi


def test_texels_where_the_light_jumps_hold_their_texel_mean():
    """A box standing on a floor under a point light: the texels along the foot
    of the box and along the hard shadow edge hold the mean of their texel's
    central half (what a Cycles bake stores), the others their point value; and
    the maps still do not depend on how the bake is split into tasks."""
    bi = _floor_with_box()
    assert bi.edge_samples == 3
    res = bake.bake(bi, SERIAL, texels_per_task=10 ** 9)
    point_bi = _floor_with_box()
    point_bi.edge_samples = 1
    point = bake.bake(point_bi, SERIAL, texels_per_task=10 ** 9)
    f = int(bi.tri_face[0])                                  # the floor
    s = sample_face(bi, f)
    ox, oy = bi.atlas.offset[f]
    page = int(bi.atlas.page[f])
    got = res.pages[page][oy + s.j, ox + s.i, 0].astype(np.float64)
    pt = point.pages[page][oy + s.j, ox + s.i, 0].astype(np.float64)
    changed = np.flatnonzero(s.inside & (got != pt))
    # the foot of the box (perimeter 1.08 m) and the shadow's outline, a texel or two wide
    assert 60 < len(changed) < 0.1 * s.inside.sum()
    # reference: the mean over 8 x 8 points of the texel's central half
    tracer = bake.Context(bi).tracer
    v, h = bi.views, float(bi.views.texel_size[f])
    c = ((np.arange(8) + 0.5) / 8 - 0.5) * 0.5
    ref = np.zeros(len(changed))
    normal = np.asarray(v.normal[f])
    for dx in c:
        for dy in c:
            p = s.points[changed] + (dx * v.u_axis[f] + dy * v.v_axis[f]) * h
            under = np.all((p[:, :2] > [-0.13, -0.11]) & (p[:, :2] < [0.13, 0.17]), axis=1)
            E, _ = direct.direct_irradiance(p, np.tile(normal, (len(p), 1)), bi.emitters,
                                              tracer)
            ref += np.where(under, 0.0, 0.8 * E[:, 0] / math.pi) / 64
    err_mean = np.abs(got[changed] - ref)
    err_point = np.abs(pt[changed] - ref)
    scale = pt[s.inside].max()
    # a 3 x 3 mean against an 8 x 8 one across a jump (measured: 5 % of the
    # jump at most, RMS 0.12 of the point values' error)
    assert err_mean.max() < 0.1 * scale
    assert np.sqrt(np.mean(err_mean ** 2)) < 0.25 * np.sqrt(np.mean(err_point ** 2))
    # unchanged elsewhere, and the same maps whatever the task split
    other = bake.bake(bi, SERIAL, texels_per_task=97)
    assert other.n_tasks > res.n_tasks
    for a, b in zip(res.pages, other.pages):
        assert a.tobytes() == b.tobytes()
