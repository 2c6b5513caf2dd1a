"""Inter-reflection on the maps through the bake path (core/indirect.py).

Every test bakes the direct light first (core/bake/, real emitters or a
stand-in irradiance), then runs :class:`indirect.Indirect` on the result, as the
add-on does.
"""

import numpy as np
import pytest

from shadow_maps.core import cover, executors, indirect, map_points, visibility
from shadow_maps.core import texels as texels_mod
from shadow_maps.core.formfactor import polygon_form_factors

from closed_forms import F_parallel, F_perpendicular  # noqa: E402  (tests/core helper)
import scenes  # noqa: E402  (sample_blends/, on the path from tests/conftest.py)
from inputs import furnace_bake, prepare, room_with_box, solve


def inward_sphere(nu=24, nv=12):
    return scenes.sphere((0, 0, 0), 1.0, nu, nv)[:, ::-1]


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["box", "sphere"])
def test_furnace_converges_to_emission_over_one_minus_albedo(shape):
    """Uniform emission E, albedo rho, closed: radiance E / (1 - rho) everywhere.

    Tolerance 0.5 % (the issue's); measured 0.05 % (box), 0.3 % (sphere away
    from its pole caps).
    """
    rho, E = 0.5, 1.0
    tris = scenes.closed_box(n=2).triangles if shape == "box" else inward_sphere()
    texel = 0.1 if shape == "box" else 0.05
    bi, res = prepare(tris, texel, rho, emission=np.full((len(tris), 3), E))
    ind, Ei = solve(bi, res, threshold=1e-4)
    tx = ind.texels
    inside = tx.area > 0
    total = E + tx.radiance0 + tx.albedo * Ei / np.pi
    # the UV sphere's pole caps (24 thin triangles meeting in one point, then
    # mesh vertices where four faces meet) are the worst: measured -0.6 %;
    # everywhere else within the 0.5 % (measured 0.3 %)
    pole = np.abs(tx.points[:, 2]) > 0.96
    np.testing.assert_allclose(total[inside & ~pole], E / (1 - rho), rtol=5e-3)
    np.testing.assert_allclose(total[inside & pole], E / (1 - rho), rtol=1e-2)


def test_hidden_fraction_and_border_cell_centroids():
    """``cover.hidden_fraction``: 1 inside a closed box, 0 on an open floor,
    between for a point that sees half of the unlit side of a plane; and the
    texels of cells cut by a face's border sit at the middle of their part on
    the face (a quarter texel inside an edge), not on the edge itself."""
    block = scenes.box((0.3, 0.3, 0.0), (0.7, 0.7, 0.4))
    floor = scenes.quad_grid(np.array([0.0, 0, 0]), np.array([1.0, 0, 0]),
                             np.array([0, 1.0, 0]), 1, 1)
    tris = np.concatenate([floor, block])
    tr = visibility.build(tris)
    lit = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    lit /= np.linalg.norm(lit, axis=1, keepdims=True)             # every face lit outside
    P = np.array([[0.5, 0.5, 0.2], [0.1, 0.1, 0.0], [0.5, 0.5, 0.0]])
    N = np.array([[0.0, 0, 1], [0, 0, 1], [0, 0, 1]])
    hf = cover.hidden_fraction(P, N, tr, lit, 1.0, rays=64)
    assert hf[0] == 1.0 and hf[1] == 0.0 and hf[2] == 1.0
    assert np.array_equal(cover.buried(P, N, tr, lit, 1.0), hf >= 1.0)
    # a 1 m square at 0.1 m texels: map vertices 0..10 on each axis, the outer ring
    # on its edges (cells half on the face), its corners a quarter on it
    sq = scenes.quad_grid(np.array([0.0, 0, 0]), np.array([1.0, 0, 0]),
                          np.array([0, 1.0, 0]), 1, 1)
    bi, res = prepare(sq, 0.1, 0.5, irradiance=lambda p, n, *a, **k: (
        np.full((len(p), 3), np.pi), np.zeros((len(p), 3))))
    tx = texels_mod.texels(bi, res)
    x, y = tx.points[:, 0], tx.points[:, 1]
    edge = lambda v: np.minimum(v, 1.0 - v)                      # noqa: E731
    d = np.minimum(edge(x), edge(y))
    assert d.min() == pytest.approx(0.025, abs=1e-9)             # a quarter texel inside
    raw = map_points.surface(bi, res.baked.samples(), inset=False).points
    moved = np.any(tx.points != raw, axis=1)
    assert moved.sum() == 40                       # the outer ring of 11 x 11 vertices
    assert np.all(d[~moved] > 0.05)                # whole cells keep their map vertex


def test_floor_under_a_wall_of_abutting_boxes_is_buried():
    """A wall of piers and a lintel (four abutting boxes) on a floor slab: the
    strict burial test (every ray meets an unlit side) misses most of the floor
    under it, because rays there meet the boxes' coincident faces from either
    side; on a face that mostly looks out, ``cover.COVERED`` of the rays do.
    Measured under the wall (away from its outline): 18 % buried by the strict
    test, 76 % by the rule (the rest see the coincident faces' lit side on more
    than a quarter of their 8 rays); none of the open floor."""
    slab = scenes.box((0, 0, -0.1), (1, 1, 0.0))
    wall = [scenes.box((0.3, 0.1, 0), (0.5, 0.3, 0.4)), scenes.box((0.3, 0.3, 0), (0.5, 0.5, 0.4)),
            scenes.box((0.3, 0.5, 0), (0.5, 0.9, 0.4)), scenes.box((0.3, 0.1, 0.4), (0.5, 0.9, 0.6))]
    tris = np.concatenate([slab] + wall)
    bi, res = prepare(tris, 0.02, 0.5, irradiance=lambda p, n, *a, **k: (
        np.full((len(p), 3), np.pi), np.zeros((len(p), 3))))
    tr = visibility.build(tris)
    tx = texels_mod.texels(bi, res, tr)
    x, y = tx.points[:, 0], tx.points[:, 1]
    top = (np.abs(tx.points[:, 2]) < 1e-9) & (tx.normals[:, 2] > 0.5)
    under = top & (np.abs(x - 0.4) < 0.07) & (np.abs(y - 0.5) < 0.37)
    open_floor = top & ((x < 0.25) | (x > 0.55))
    assert under.sum() > 100 and open_floor.sum() > 1000
    lit = cover.lit_normals(bi, res.side)
    strict = cover.buried(tx.points[under], tx.normals[under], tr, lit, cover.scene_scale(bi))
    print(f"under the wall: strict {strict.mean():.2f}, buried {tx.buried[under].mean():.2f}")
    assert strict.mean() < 0.4                 # the strict test alone misses most
    assert tx.buried[under].mean() > 0.7 and np.all(tx.area[under & tx.buried] == 0)
    assert not tx.buried[open_floor].any()


def test_furnace_with_a_wall_of_stacked_boxes():
    """A furnace (every baked texel starts at radiance c, albedo rho, a closed
    room) holding a thin wall of two stacked boxes standing on the floor, as
    modellers build walls: coincident faces between the boxes and under them.
    The sides are chosen by a point light in the room (a furnace lit on both
    sides of every face would leave the side rule a tie); then the radiance
    on the visible surface is c / (1 - rho), area-weighted, within 1 %, and
    the floor's texels under the wall are buried (measured -0.3 %)."""
    rho, c = 0.5, 0.5
    room = scenes.closed_box(n=2).triangles
    wall = [scenes.box((0.38, 0.1, 0.0), (0.42, 0.9, 0.3)),
            scenes.box((0.38, 0.1, 0.3), (0.42, 0.9, 0.6))]
    tris = np.concatenate([room] + wall)
    bi, res = furnace_bake(tris, 0.05, rho, c, (0.2, 0.5, 0.8))
    tr = visibility.build(tris)
    ind, Ei = solve(bi, res, tr, threshold=1e-4, max_elements=256)
    tx = ind.texels
    total = tx.radiance0[:, 0] + tx.albedo[:, 0] * Ei[:, 0] / np.pi
    hf = cover.hidden_fraction(tx.points, tx.normals, tr,
                                    cover.lit_normals(bi, res.side), 1.0, rays=16)
    seen = (tx.area > 0) & (hf < 0.5)
    mean = (total[seen] * tx.area[seen]).sum() / tx.area[seen].sum()
    print(f"furnace with a wall of stacked boxes: {mean / (c / (1 - rho)) - 1:+.4f}")
    assert mean == pytest.approx(c / (1 - rho), rel=0.01)
    under = ((np.abs(tx.points[:, 0] - 0.4) < 0.015) & (tx.points[:, 2] < 1e-6)
             & (np.abs(tx.points[:, 1] - 0.5) < 0.35) & (tx.normals[:, 2] > 0.5))
    assert under.sum() >= 10 and np.all(tx.area[under] == 0)


def test_furnace_of_a_room_built_of_abutting_slabs():
    """A closed 3 x 3 x 2.4 m room of 0.1 m slabs as modellers build one (walls
    standing on the floor, the ceiling on the walls: coincident faces at every
    junction), every baked texel starting at radiance c, albedo 0.75 (a light room:
    a loss per bounce comes out about three times over): the radiance on its inner
    surface is c / (1 - rho), area-weighted, within 1 %.  The elements and texels on a
    junction's line receive a quarter texel off it (`cover.receiving_points`):
    measured -0.34 % at 0.1 m texels (-3.4 % when they received on the line, where
    half their hemicube looks into the wall)."""
    rho, c, t = 0.75, 0.5, 0.1
    slabs = [((-1.5 - t, -1.5 - t, -t), (1.5 + t, 1.5 + t, 0.0)),
             ((-1.5 - t, -1.5 - t, 2.4), (1.5 + t, 1.5 + t, 2.4 + t)),
             ((-1.5 - t, -1.5 - t, 0.0), (-1.5, 1.5 + t, 2.4)),
             ((1.5, -1.5 - t, 0.0), (1.5 + t, 1.5 + t, 2.4)),
             ((-1.5, -1.5 - t, 0.0), (1.5, -1.5, 2.4)),
             ((-1.5, 1.5, 0.0), (1.5, 1.5 + t, 2.4))]
    tris = np.concatenate([scenes.box(lo, hi) for lo, hi in slabs])
    bi, res = furnace_bake(tris, 0.1, rho, c, (0.2, 0.3, 1.2))
    ind, Ei = solve(bi, res, visibility.build(tris), threshold=1e-4)
    tx = ind.texels
    P = tx.points
    inside = ((np.abs(P[:, 0]) <= 1.5 + 1e-6) & (np.abs(P[:, 1]) <= 1.5 + 1e-6)
              & (P[:, 2] >= -1e-6) & (P[:, 2] <= 2.4 + 1e-6)
              & (np.einsum("ij,ij->i", np.array([0.0, 0.0, 1.2]) - P, tx.normals) > 0))
    seen = inside & (tx.area > 0)
    total = c + tx.albedo[:, 0] * Ei[:, 0] / np.pi
    mean = (total[seen] * tx.area[seen]).sum() / tx.area[seen].sum()
    print(f"furnace of a room of slabs: {mean / (c / (1 - rho)) - 1:+.4f} "
          f"({ind.form_factors}, {len(ind.elements)} elements)")
    assert seen.sum() > 4000
    assert mean == pytest.approx(c / (1 - rho), rel=0.01)


@pytest.mark.parametrize("bounces", [1, 2, 4])
def test_furnace_after_n_bounces(bounces):
    """After n indirect bounces (n + 1 reflections in all): E (1 - rho^(n+2)) / (1 - rho)."""
    rho, E = 0.5, 1.0
    tris = scenes.closed_box(n=2).triangles
    bi, res = prepare(tris, 0.1, rho, emission=np.full((len(tris), 3), E))
    ind, Ei = solve(bi, res, threshold=1e-9, bounces=bounces)
    tx = ind.texels
    total = E + tx.radiance0 + tx.albedo * Ei / np.pi
    want = E * (1 - rho ** (bounces + 2)) / (1 - rho)
    np.testing.assert_allclose(total[tx.area > 0], want, rtol=5e-3)
    assert ind.solver.converged


@pytest.mark.slow
def test_closed_box_with_one_emitting_wall_absorbs_what_it_emits():
    """Energy: emitted = absorbed (+ unshot), step by step and in the maps.

    A unit box whose ceiling emits L (two-sided mesh emitter; its outer side
    sends light away, the inner side pi L A into the box), albedo 0.8 (slow
    convergence), with the occluding tracer.  Tolerance 0.5 %, measured 0.3 %.
    """
    tris = scenes.closed_box(n=2).triangles
    top = tris.mean(axis=1)[:, 2] > 0.999
    L = 2.0
    emission = np.zeros((len(tris), 3))
    emission[top] = L
    bi, res = prepare(tris, 0.05, 0.8, emission=emission)
    tr = visibility.build(tris)
    ind = indirect.Indirect(bi, res, tr, threshold=1e-4)
    sv = ind.solver
    init = sv.initial.copy()
    absorbed = np.zeros(3)
    escaped = np.zeros(3)
    for st in ind.steps():
        absorbed += st.absorbed
        escaped += st.escaped
        np.testing.assert_allclose(init, absorbed + escaped + sv.unshot_power(), rtol=1e-9)
    assert np.all(np.abs(escaped) < 5e-3 * init)           # closed: nothing escapes
    Ei = ind.texel_irradiance()
    tx = ind.texels
    direct_E = tx.radiance0 / tx.albedo * np.pi
    absorbed_maps = ((1 - tx.albedo) * (direct_E + Ei) * tx.area[:, None]).sum(0)
    np.testing.assert_allclose(absorbed_maps, np.pi * L * 1.0, rtol=5e-3)


def _unit_square(z, up):
    sq = np.array([[[0, 0, z], [1, 0, z], [1, 1, z]], [[0, 0, z], [1, 1, z], [0, 1, z]]], float)
    return sq if up else sq[:, ::-1]


def _lit_where(pred):
    def irradiance(points, normals, emitters, tracer=None, quality=1.0):
        E = np.where(pred(points)[:, None], np.pi, 0.0) * np.ones((1, 3))
        return E, np.zeros_like(E)
    return irradiance


# stand-in irradiance functions (module level: workers import them by name)
lit_below_half = _lit_where(lambda p: p[:, 2] < 0.5)
lit_floor = _lit_where(lambda p: p[:, 2] < 1e-6)
lit_strip = _lit_where(lambda p: (p[:, 2] < 1e-6) & (p[:, 0] < 0.37))


@pytest.mark.parametrize("texel", [0.1, 0.05])
def test_first_bounce_matches_closed_form_factors(texel):
    """One bounce from a uniformly lit unit square (radiance 1) to a parallel one
    at distance 1 and to a perpendicular one sharing an edge: mean irradiance
    pi F (Howell's closed forms).  Tolerance 0.5 %; measured 0.3 % / 0.14 % at
    10 cm, 0.07 % / 0.03 % at 5 cm (the shared edge needs the edge inset)."""
    tr_par = np.concatenate([_unit_square(0.0, True), _unit_square(1.0, False)])
    bi, res = prepare(tr_par, texel, 1.0, irradiance=lit_below_half)
    ind, Ei = solve(bi, res, visibility.build(tr_par), threshold=1e-9, bounces=1)
    tx = ind.texels
    top = (tx.points[:, 2] > 0.5) & (tx.area > 0)
    mean = (Ei[top, 0] * tx.area[top]).sum() / tx.area[top].sum()
    assert mean == pytest.approx(np.pi * F_parallel(1, 1, 1), rel=5e-3)

    wall = np.array([[[0, 0, 0], [0, 1, 0], [0, 1, 1]], [[0, 0, 0], [0, 1, 1], [0, 0, 1]]], float)
    tr_perp = np.concatenate([_unit_square(0.0, True), wall])
    bi, res = prepare(tr_perp, texel, 1.0, irradiance=lit_floor)
    ind, Ei = solve(bi, res, visibility.build(tr_perp), threshold=1e-9, bounces=1)
    tx = ind.texels
    up = (tx.points[:, 2] > 1e-6) & (tx.area > 0)
    mean = (Ei[up, 0] * tx.area[up]).sum() / tx.area[up].sum()
    assert mean == pytest.approx(np.pi * F_perpendicular(1, 1, 1), rel=5e-3)


def test_first_bounce_of_a_lit_strip_whose_edge_cuts_a_patch():
    """A floor lit (radiance 1) along a wall, the lit strip's edge across a
    patch: the wall's mean irradiance is ``pi a F`` (Howell C-14, the strip as
    the map's texels hold it, 0.375 m).  One radiance per patch spreads the lit
    part over the whole patch (-1.3 %; -0.78 % with the elements one texel in from
    the faces' borders, `element_grid.EDGE_NODES`); shooting such a patch's first
    bounce from its quadrants (`source_split`) gives -0.56 % (-0.05 %).  Tolerance
    0.8 %, and at most half the unsplit error."""
    wall = np.array([[[0, 0, 0], [0, 1, 0], [0, 1, 1]], [[0, 0, 0], [0, 1, 1], [0, 0, 1]]], float)
    tris = np.concatenate([_unit_square(0.0, True), wall])
    bi, res = prepare(tris, 0.05, 1.0, irradiance=lit_strip)
    want = np.pi * 0.375 * F_perpendicular(1.0, 0.375, 1.0)
    got = {}
    for split in (False, True):
        ind, Ei = solve(bi, res, visibility.build(tris), threshold=1e-9, bounces=1,
                        max_elements=64, split=split)
        tx = ind.texels
        up = (tx.points[:, 2] > 1e-6) & (tx.area > 0)
        got[split] = (Ei[up, 0] * tx.area[up]).sum() / tx.area[up].sum() / want - 1
    assert ind.split_stats["patches"] > 0
    assert abs(got[False]) > 0.005                # the edge does cut patches
    assert abs(got[True]) < min(0.008, abs(got[False]) / 2)


def test_hemicube_form_factors_pass_the_furnace_and_the_closed_forms():
    """form_factors='hemicube' (ray-cast hemicube at every element, all patches
    in one item buffer): the closed furnace box converges to E / (1 - rho)
    (every cell sees a patch; measured 1e-5); one bounce between unit squares,
    parallel and perpendicular, 5 cm texels, 32 cells across: within 1 % of
    Howell's closed forms (measured +0.10 % / +0.11 %; with 16 cells -0.76 % /
    +0.69 %, the hemicube's aliasing)."""
    rho, E = 0.5, 1.0
    tris = scenes.closed_box(n=2).triangles
    bi, res = prepare(tris, 0.1, rho, emission=np.full((len(tris), 3), E))
    ind, Ei = solve(bi, res, visibility.build(tris), threshold=1e-4,
                    form_factors="hemicube", hemicube_res=16)
    tx = ind.texels
    total = E + tx.radiance0 + tx.albedo * Ei / np.pi
    np.testing.assert_allclose(total[tx.area > 0], E / (1 - rho), rtol=5e-3)

    wall = np.array([[[0, 0, 0], [0, 1, 0], [0, 1, 1]], [[0, 0, 0], [0, 1, 1], [0, 0, 1]]], float)
    for other, lit, F in ((_unit_square(1.0, False), lit_below_half, F_parallel(1, 1, 1)),
                          (wall, lit_floor, F_perpendicular(1, 1, 1))):
        tris = np.concatenate([_unit_square(0.0, True), other])
        bi, res = prepare(tris, 0.05, 1.0, irradiance=lit)
        ind, Ei = solve(bi, res, visibility.build(tris), threshold=1e-9, bounces=1,
                        form_factors="hemicube", hemicube_res=32)
        tx = ind.texels
        rec = (tx.radiance0[:, 0] == 0) & (tx.area > 0)           # the unlit square
        mean = (Ei[rec, 0] * tx.area[rec]).sum() / tx.area[rec].sum()
        assert mean == pytest.approx(np.pi * F, rel=1e-2)
    with pytest.raises(ValueError, match="tracer"):
        indirect.Indirect(bi, res, None, form_factors="hemicube")


def lit_wall(points, normals, emitters, tracer=None, quality=1.0):
    """Stand-in irradiance: pi on surfaces facing -x (radiance = albedo)."""
    E = np.where((normals[:, 0] < -0.5)[:, None], np.pi, 0.0) * np.ones((1, 3))
    return E, np.zeros_like(E)


def test_skewed_wall_shoots_from_its_own_triangles():
    """A wall that is not planar (a quad twisted by 2 cm, split in two
    triangles, like the Cornell box's) lights the floor beside it: first
    bounce from a uniformly lit wall (radiance 1) against a fine sum over
    the wall's own triangles.  The patches shoot from their pieces on the
    triangles; their shadow rays aim at polygons moved in front of the whole
    patch of wall (not only of its texels' points: between them the twisted
    surface bulges past the polygon, and rays stopped on it).  Mean within
    1 %, the floor row at the junction within 5 %, no texel of it below 90 %
    (measured: -0.1 %, -0.03 %, 99.9 % with the junction row's points at the
    middle of their cells' floor half; -0.4 %, -3.0 %, 94.3 % with them on the
    junction line; the same with or without shadow rays.
    Shooting from the view-plane polygon moved in front of the wall gave
    -5.4 % and a black junction row: it lay behind the polygon)."""
    floor = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    a, b, c, d = [1, 0, 0], [1, 0, 1], [1.02, 1, 1], [1, 1, 0]
    wall = np.array([[a, b, c], [a, c, d]], float)              # front faces -x
    tris = np.concatenate([floor, wall])
    bi, res = prepare(tris, 0.05, 1.0, irradiance=lit_wall)
    ind, Ei = solve(bi, res, visibility.build(tris), threshold=1e-9, bounces=1)
    tx = ind.texels
    on = (tx.points[:, 2] < 1e-6) & (tx.area > 0)
    # reference: each wall triangle cut into 40 x 40 x 2 pieces, radiance 1
    n = 40
    pieces = []
    for A, B, C in wall:
        for i in range(n):
            for j in range(n - i):
                p = lambda u, v: A + u / n * (B - A) + v / n * (C - A)   # noqa: E731
                pieces.append([p(i, j), p(i + 1, j), p(i, j + 1)])
                if i + j < n - 1:
                    pieces.append([p(i + 1, j), p(i + 1, j + 1), p(i, j + 1)])
    ref = np.pi * polygon_form_factors(tx.points[on], tx.normals[on], np.array(pieces)).sum(1)
    got = Ei[on, 0]
    w = tx.area[on]
    # the junction row: its cells are half on the floor; their points are at the
    # middle of that half, a quarter texel from the wall (texels.cell_centroids)
    edge = tx.points[on, 0] > 1.0 - 0.4 * 0.05
    print(f"skewed wall -> floor: mean {(got * w).sum() / (ref * w).sum():.4f}, junction row "
          f"{(got[edge] * w[edge]).sum() / (ref[edge] * w[edge]).sum():.4f}, "
          f"min {np.min(got[edge] / ref[edge]):.3f}")
    assert (got * w).sum() / (ref * w).sum() == pytest.approx(1.0, abs=0.01)
    assert edge.sum() >= 10
    assert (got[edge] * w[edge]).sum() / (ref[edge] * w[edge]).sum() == pytest.approx(1.0, abs=0.05)
    assert np.all(got[edge] > 0.9 * ref[edge])


@pytest.mark.slow
def test_no_light_under_a_resting_box_and_deterministic_whatever_the_executor():
    bi, res = room_with_box()
    tr = visibility.build(bi.triangles)
    ind, Ei = solve(bi, res, tr)
    tx = ind.texels
    footprint = ((tx.points[:, 2] < 1e-6) & (np.abs(tx.points[:, 0] - 0.5) < 0.14)
                 & (np.abs(tx.points[:, 1] - 0.5) < 0.14))
    under = footprint & (tx.normals[:, 2] > 0.5)          # the floor under the box
    assert under.sum() > 20
    assert np.all(tx.area[under] == 0)                   # buried: neither shoots nor receives
    # nor does the box's bottom; only the floor's texels along the box's outline (one
    # texel in) show the light of the visible floor beside them (cover.hidden_donors)
    deep = np.maximum(np.abs(tx.points[:, 0] - 0.5), np.abs(tx.points[:, 1] - 0.5)) < 0.14 - 0.05
    assert np.all(Ei[footprint & deep] == 0)
    rim = np.flatnonzero(footprint & ~deep & (Ei.max(axis=1) > 0))
    idx, donor = cover.hidden_donors(tx)
    assert np.isin(rim, idx).all()
    np.testing.assert_array_equal(Ei[idx], Ei[donor])
    # the floor right next to the box gets bounce light (no leak, no black seam)
    near = ((tx.points[:, 2] < 1e-6) & (np.abs(tx.points[:, 0] - 0.5) < 0.25)
            & (np.abs(tx.points[:, 1] - 0.5) > 0.17) & (np.abs(tx.points[:, 1] - 0.5) < 0.22))
    assert near.sum() > 5 and np.all(Ei[near] > 0)
    pages = ind.pages()
    with executors.ProcessExecutor(2) as ex:            # fresh processes, another split
        pooled = solve(bi, res, tr, executor=ex)[0].pages()
    for a, c in zip(pages, pooled):
        assert a.tobytes() == c.tobytes()


@pytest.mark.slow
def test_shots_land_where_the_rays_land():
    """What the elements pass on of a patch's shot is the share of its light
    that rays from the patch see land on a receiving surface.

    Point-sampled element irradiance misses much of what a patch beside a
    junction sends into the corner (closed rooms lost ~0.5 % of every shot)
    or overshoots it.  Closed room: every ray of a floor patch lands on a
    receiver (reach 1, up to the rays that hit the lamp, which is not baked);
    scaled by ``Solver.transfer``, elements pass on exactly that share (unless
    clipped); the factor columns themselves (what the maps show) are kept."""
    bi, res = room_with_box(texel=0.05)
    tr = visibility.build(bi.triangles)
    ind = indirect.Indirect(bi, res, tr)
    sv = ind.solver
    ms = np.arange(sv.n_patches)
    reach = ind.patch_reach(ms)
    c = sv.polygons.mean(axis=1)
    up = np.cross(sv.polygons[:, 1] - sv.polygons[:, 0],
                  sv.polygons[:, 2] - sv.polygons[:, 0])[:, 2]
    by_box = np.all(np.abs(c[:, :2] - 0.5) < 0.2, axis=1)
    floor = (c[:, 2] < 1e-3) & (up > 0) & ~by_box
    assert floor.sum() > 20
    assert np.all(reach[floor] > 0.97)                # a little light hits the lamp
    # the box's bottom and the floor under it send nothing anywhere; floor
    # patches that reach under the box's edge lose what starts under it
    under = (c[:, 2] < 1e-3) & np.all(np.abs(c[:, :2] - 0.5) < 0.1, axis=1)
    assert under.sum() >= 4 and np.all(reach[under] == 0)
    assert reach.max() <= 1.0
    raw = np.array([ind.elements.area @ col for col in ind.factor_columns(list(ms))]) / sv.patch_area
    got = raw * sv.transfer             # what the elements pass on
    live = (raw > 0) & (reach > 0)
    ratio = np.where(live, reach / np.where(live, raw, 1.0), 1.0)
    free = live & (ratio < indirect.REACH_CLIP)
    assert free.sum() > 0.9 * live.sum()
    np.testing.assert_allclose(got[free], reach[free], rtol=1e-12)
    assert np.all(got[live] <= reach[live] * (1 + 1e-12))   # never more than lands
    # the raw columns are off by several per cent for patches beside a junction
    assert np.abs(ratio[live] - 1).max() > 0.05
    with executors.ProcessExecutor(2) as ex:
        pooled = indirect.Indirect(bi, res, tr, executor=ex)
        assert pooled.patch_reach(ms).tobytes() == reach.tobytes()
        pooled.close()


def test_live_preview_and_stop_early():
    """Between steps the interpolated maps are valid and brighten; a stopped solve
    keeps the light shot so far, which is less than the converged light."""
    bi, res = room_with_box(0.1)
    tr = visibility.build(bi.triangles)
    ind = indirect.Indirect(bi, res, tr, batch=4)
    prev = None
    for k, _ in enumerate(ind.steps()):
        E = ind.texel_irradiance(gather=False)
        assert np.all(np.isfinite(E)) and np.all(E >= 0)
        if prev is not None:
            assert E.sum() >= prev.sum()
        prev = E
        if k == 3:
            break
    partial = ind.texel_irradiance(gather=False)
    full = solve(bi, res, tr)[1]
    w = ind.texels.area
    assert 0 < (partial[:, 1] * w).sum() < (full[:, 1] * w).sum()
    assert 0 < ind.unshot_fraction < 1


def test_cost_grows_with_elements_not_with_texels_squared():
    """Elements and patches are bounded: four times the texels, about the same
    solve (factor columns = elements x patches)."""
    tris = scenes.closed_box(n=2).triangles
    sizes = []
    for texel in (0.05, 0.025):
        bi, res = prepare(tris, texel, 0.5, emission=np.full((len(tris), 3), 1.0))
        ind = indirect.Indirect(bi, res, None, max_elements=1024)
        sizes.append((len(ind.texels), len(ind.elements), ind.solver.n_patches))
    (n0, e0, m0), (n1, e1, m1) = sizes
    assert n1 > 3.5 * n0
    assert e1 <= 1.5 * 1024 and e1 * m1 < 2.0 * e0 * m0


def test_texels_inside_geometry_show_the_light_of_a_neighbour_that_looks_out():
    """A box sunk 3 cm into the floor slab of a lit room: the rows of its sides
    below the floor look out from inside the slab (their burial rays meet its unlit
    side), so their own light is none.  Each such texel with a neighbour that
    looks out shows that neighbour's direct and indirect light (``hidden_donors``),
    so the display's interpolation draws no dark seam where the box enters the
    floor; its reflected light is the neighbour's too (radiance0)."""
    room = scenes.closed_box(n=2).triangles
    slab = scenes.box((0.0, 0.0, -0.1), (1.0, 1.0, 0.0))          # the floor is a slab
    block = scenes.box((0.35, 0.35, -0.03), (0.65, 0.65, 0.3))
    lamp = np.array([[[0.05, 0.4, 0.98], [0.25, 0.6, 0.98], [0.25, 0.4, 0.98]],
                     [[0.05, 0.4, 0.98], [0.05, 0.6, 0.98], [0.25, 0.6, 0.98]]])
    tris = np.concatenate([room, slab, block, lamp])
    emission = np.zeros((len(tris), 3))
    emission[len(room) + len(slab) + len(block):] = 5.0
    receivers = np.arange(len(tris)) < len(room) + len(slab) + len(block)
    bi, res = prepare(tris, 0.02, 0.6, emission=emission, receivers=receivers)
    tr = visibility.build(tris)
    tx = texels_mod.texels(bi, res, tr)
    side = (np.abs(tx.points[:, 0] - 0.35) < 1e-6) & (np.abs(tx.normals[:, 2]) < 0.1)
    below = side & (tx.points[:, 2] < -0.005)
    above = side & (tx.points[:, 2] > 0.005) & (tx.points[:, 2] < 0.04)
    idx, donor = cover.hidden_donors(tx)
    seam = np.flatnonzero(below & (tx.points[:, 2] > -0.015))    # the row just under the floor
    assert len(seam) >= 10 and np.all(tx.hidden[seam] > cover.HIDDEN_POINT)
    assert np.isin(seam, idx).all()
    assert np.all(tx.hidden[donor] <= cover.HIDDEN_POINT)
    assert np.isin(donor[np.isin(idx, seam)], np.flatnonzero(above)).all()
    # those covered at short range show the visible part of their cell instead
    # (cover.visible_light); none of the seam's: they look out from inside the slab
    vis, E = tx.visible_light
    assert not np.isin(seam, vis).any()
    np.testing.assert_array_equal(tx.radiance0[vis], tx.albedo[vis] * E / np.pi)
    plain = ~np.isin(idx, vis)
    np.testing.assert_array_equal(tx.radiance0[idx[plain]], tx.radiance0[donor[plain]])
    shift = indirect.hidden_shift(tx)
    assert np.all(shift[np.setdiff1d(np.arange(len(tx)), idx)] == 0) and np.any(shift[seam] > 0)
    row = np.flatnonzero(side & (np.abs(tx.points[:, 2] - 0.01) < 1e-3))
    assert tx.radiance0[row, 0].mean() > 0
    np.testing.assert_allclose(tx.radiance0[seam, 0].mean(), tx.radiance0[row, 0].mean(), rtol=0.05)
    ind, Ei = solve(bi, res, tr)
    np.testing.assert_array_equal(Ei[idx], Ei[donor])


def test_close_at_any_point_of_the_set_up():
    """Esc while the indirect pass is being set up (found in a real window, issue 35):
    closing before, during and after the set-up leaves no error."""
    tris = scenes.closed_box(n=1).triangles
    emission = np.zeros((len(tris), 3))
    emission[tris.mean(axis=1)[:, 2] > 0.999] = 1.0
    bi, res = prepare(tris, 0.25, 0.5, emission=emission)
    tr = visibility.build(tris)
    for stop in range(4):
        ind = indirect.Indirect(bi, res, tr, lazy=True)
        steps = ind.setup_steps()
        for _ in range(stop):
            next(steps, None)
        ind.close()
        assert stop < 3 or hasattr(ind, "texels")
