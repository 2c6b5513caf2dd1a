"""Progressive-refinement radiosity on map vertices (core/radiosity.py), shooting
from blocks of map vertices (tests/core/radiosity_blocks.py)."""
import numpy as np
import pytest

from shadow_maps.core import radiosity as rad
from shadow_maps.core import visibility

import scenes
from shadow_maps.core.formfactor import polygon_form_factors
from closed_forms import F_parallel, F_perpendicular  # tests/core helpers
from radiosity_blocks import (BlockSolver, block_patches, box_receivers, patch_hemicube_rows,
                              patch_keys, polygon_columns, solve)


def test_closed_form_factors():
    fp, fa = F_parallel(1, 1, 1), F_perpendicular(1, 1, 1)
    assert fp == pytest.approx(0.19982, abs=1e-5)
    assert fa == pytest.approx(0.20004, abs=1e-5)
    assert fp + 4 * fa == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("rho", [0.3, 0.7])
def test_furnace_converged(rho):
    rc = box_receivers(12, albedo=rho)
    sol = solve(rc, threshold=1e-4, patch_texels=4)
    exact = rho / (1 - rho)                   # B0 = 1
    assert sol.converged and sol.unshot_fraction < 1e-4
    assert np.abs(sol.radiance / exact - 1).max() < 5e-3
    # patches tile the box exactly: each receiver's factors sum to 1
    F = polygon_form_factors(rc.points, rc.normals, BlockSolver(rc, patch_texels=4).polygons)
    assert np.abs(F.sum(1) - 1).max() < 1e-9


def test_furnace_ambient_preview():
    rho = 0.6
    rc = box_receivers(8, albedo=rho)
    s = BlockSolver(rc, threshold=0.3, patch_texels=4, ambient=True, free_factor=1.0)
    sol = s.run()
    assert sol.unshot_fraction > 0.05          # far from converged ...
    plain = s.B.mean() / (rho / (1 - rho))
    assert plain < 0.9
    # ... yet with the ambient term the preview's mean is the converged
    # furnace value (exact: the term redistributes the unshot power) and
    # every vertex is within 2 % (measured 1.7 %)
    assert sol.radiance.mean() / (rho / (1 - rho)) == pytest.approx(1.0, abs=1e-9)
    assert np.abs(sol.radiance / (rho / (1 - rho)) - 1).max() < 0.02


def _energy_check(rc, **kw):
    s = BlockSolver(rc, **kw)
    init = s.initial.copy()
    absorbed = np.zeros(3)
    escaped = np.zeros(3)
    for st in s.steps():
        absorbed += st.absorbed
        escaped += st.escaped
        np.testing.assert_allclose(st.shot, st.absorbed + st.reflected + st.escaped,
                                   rtol=1e-12)
        np.testing.assert_allclose(init, absorbed + escaped + s.unshot_power(),
                                   rtol=1e-9)
        np.testing.assert_allclose(st.unshot, s.unshot_power(), rtol=1e-12)
    return s, init, absorbed, escaped


def test_energy_closed_box():
    rc = box_receivers(8, albedo=np.array([0.2, 0.5, 0.8]))
    s, init, absorbed, escaped = _energy_check(rc, threshold=1e-3, patch_texels=4)
    assert s.converged
    # everything shot lands on a receiver (up to the vertex-sampling error)
    assert np.all(np.abs(escaped) < 2e-3 * init)
    # the rest is still unshot (threshold on luminance; blue, albedo 0.8, lags)
    assert np.all(absorbed > 0.98 * init)


def test_energy_open_box():
    rc = box_receivers(8, albedo=0.5, faces=[0, 1, 2, 3, 4])   # x_2 = 1 wall missing
    s, init, absorbed, escaped = _energy_check(rc, threshold=1e-3, patch_texels=4)
    assert s.converged
    # first shot from the floor (face 4, x_2 = 0): its escaped share is its
    # factor to the missing opposite square
    frac = escaped / init
    assert np.all(frac > 0.2) and np.all(frac < 0.5)
    first = s.history[0]
    assert np.all(first.escaped > 0)


def test_cube_one_emitter_vs_six_patches():
    rho, Le, n = 0.5, 1.0, 16
    fp, fa = F_parallel(1, 1, 1), F_perpendicular(1, 1, 1)
    Fm = np.full((6, 6), fa)
    for a in range(3):
        Fm[2 * a, 2 * a + 1] = Fm[2 * a + 1, 2 * a] = fp
        Fm[2 * a, 2 * a] = Fm[2 * a + 1, 2 * a + 1] = 0.0
    E = np.zeros(6); E[0] = Le                       # wall x=0 emits
    Bx = np.linalg.solve(np.eye(6) - rho * Fm, E)    # exact 6-patch radiosity
    ref = Bx - E                                     # reflected part

    rc = box_receivers(n, albedo=rho, radiance0=np.zeros(1))
    emitter = np.array([[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1.0]])
    Fe = polygon_form_factors(rc.points, rc.normals, emitter[None])[:, 0]
    rc.radiance0 = np.repeat((rho * Le * Fe)[:, None], 3, 1)   # direct bake
    sol = solve(rc, threshold=1e-4, patch_texels=4)
    total = rc.radiance0 + sol.radiance
    avg = np.array([total[rc.face == k, 0].mean() for k in range(6)])
    # The 6-patch solution assumes uniform radiosity per wall.  The four
    # walls next to the emitter agree within 1 % (measured 0.3 %).  The true
    # solution has those walls brightest near the emitter's edges, which the
    # emitter wall then sees at large factors, so the emitter wall is
    # brighter (measured +13 %; 0.1035 at n=24, converged in n) and the
    # opposite wall darker (measured -5.4 %) than the uniform model says.
    np.testing.assert_allclose(avg[2:], ref[2:], rtol=0.01)
    assert ref[0] < avg[0] < 1.15 * ref[0]
    assert 0.93 * ref[1] < avg[1] < ref[1]


def test_matches_dense_linear_solve():
    # patch_texels=1: patches are the vertex cells, so the converged answer
    # is the solution of (I - rho K) B = B0 with K[r, p] = F(r -> cell p)
    rho, n = 0.5, 8
    rc = box_receivers(n, albedo=rho, radiance0=np.zeros(1))
    emitter = np.array([[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1.0]])
    Fe = polygon_form_factors(rc.points, rc.normals, emitter[None])[:, 0]
    rc.radiance0 = np.repeat((rho * Fe)[:, None], 3, 1)
    s = BlockSolver(rc, patch_texels=1, threshold=1e-6)
    K = polygon_form_factors(rc.points, rc.normals, s.polygons)
    Bt = np.linalg.solve(np.eye(len(rc)) - rho * K, rc.radiance0[:, 0])
    sol = s.run()
    err = np.abs(sol.radiance[:, 0] - (Bt - rc.radiance0[:, 0])).max() / Bt.max()
    assert err < 1e-5                       # measured 3e-7


def test_closed_bright_room_converges_in_few_steps():
    """A closed box of albedo 0.9 with a bounce cap (the add-on's mode), one
    wall of albedo 0.05 cut into one-texel patches: many small patches that
    hold light but are always the dimmest (as on a curved object's clusters).

    Before sweeps the solve took one step per 16 shots, and the go-on-while-
    free phase (below the threshold, shooting cached patches only) never
    ended while the small patches, never shot, held light: it ran to
    ``max_shots`` (measured: 30,000 shots in 1,875 steps, not converged).
    Now it converges in about 60 steps (measured 56), and energy balances."""
    n = 16
    rc = box_receivers(n, albedo=0.9, radiance0=np.zeros(1))
    rc.albedo = np.full((len(rc), 3), 0.9)
    rc.albedo[rc.face == 5] = 0.05
    rc.radiance0 = np.where((rc.face == 0)[:, None], 1.0, 0.0) * np.ones(3)
    key = np.where(rc.face == 5, patch_keys(rc, 1), patch_keys(rc, 4))
    patches = block_patches(rc, key)
    s = rad.Solver(rc, patches=patches, columns=polygon_columns(rc, patches[1]),
                   threshold=0.01, bounces=64, max_shots=30_000)
    sol = s.run()
    assert sol.converged and sol.unshot_fraction < 0.01 and s.shots < 30_000
    assert len(sol.history) < 150, len(sol.history)
    # the invariant holds to rounding; closed box: next to nothing escapes
    # (the discretisation only: measured 1.7e-5 of the initial power)
    absorbed = sum(st.absorbed for st in sol.history)
    escaped = sum(st.escaped for st in sol.history)
    np.testing.assert_allclose(absorbed + escaped + s.unshot_power(), s.initial,
                               rtol=1e-9)
    assert np.all(np.abs(escaped) < 1e-4 * s.initial)


def test_determinism_and_early_stop():
    rng = np.random.default_rng(3)
    rc = box_receivers(8, albedo=0.5)
    rc.radiance0 = rng.random((len(rc), 3))
    a = solve(rc, threshold=1e-3, patch_texels=4)
    b = solve(rc, threshold=1e-3, patch_texels=4)
    assert a.radiance.tobytes() == b.radiance.tobytes()
    assert [h.patches.tolist() for h in a.history] == [h.patches.tolist() for h in b.history]

    s = BlockSolver(rc, threshold=1e-3, patch_texels=4, batch=4)
    prev = None
    for k, st in enumerate(s.steps()):
        r = s.radiance
        assert np.all(np.isfinite(r)) and np.all(r >= 0)
        if prev is not None:
            assert np.all(r >= prev)              # light only accumulates
        prev = r
        if k == 2:
            break
    part = s.solution()
    assert part.shots == 12 and not part.converged
    assert 0 < part.radiance.mean() < a.radiance.mean()
    # max_shots stops as well
    m = solve(rc, max_shots=10, patch_texels=4, batch=4)
    assert m.shots == 10


def test_with_tracer_matches_unoccluded_in_convex_box():
    rc = box_receivers(6, albedo=0.5)
    tr = visibility.build(scenes.closed_box(n=2).triangles)
    a = solve(rc, threshold=1e-2, patch_texels=3)
    b = solve(rc, tr, threshold=1e-2, patch_texels=3)
    assert a.shots == b.shots
    # nothing occludes, but a few shadow rays from receivers next to a
    # corner hit the adjacent wall (ray offsets): measured max 0.26 %
    np.testing.assert_allclose(b.radiance, a.radiance, rtol=5e-3)
    assert np.abs(b.radiance / a.radiance - 1).mean() < 1e-3


def test_blocker_casts_indirect_shadow():
    # floor lit only by the ceiling's reflection; a slab in between shadows it
    rc = box_receivers(8, albedo=0.5, faces=[4, 5])        # floor z=0, ceiling z=1
    rc.radiance0 = np.where((rc.face == 1)[:, None], 1.0, 0.0) * np.ones((1, 3))
    slab = scenes.box((0.3, 0.3, 0.45), (0.7, 0.7, 0.55))
    walls = scenes.closed_box(n=2).triangles
    tr = visibility.build(np.concatenate([walls, slab]))
    free = solve(rc, threshold=0.5, patch_texels=4)
    occ = solve(rc, tr, threshold=0.5, patch_texels=4)
    floor = rc.face == 0
    centre = floor & (np.abs(rc.points[:, 0] - 0.5) < 0.15) & (np.abs(rc.points[:, 1] - 0.5) < 0.15)
    assert np.all(occ.radiance[centre, 0] < 0.7 * free.radiance[centre, 0])
    assert np.all(occ.radiance[floor, 0] <= free.radiance[floor, 0] * (1 + 1e-9))


def test_hemicube_solver_matches_the_analytic_one():
    """hemicube=True: the same cube with one emitting wall as above, factors from
    a ray-cast hemicube at every receiver.  In a closed box every cell sees a
    patch, so each row sums to 1 to rounding (exact cell factors).  Against the
    analytic kernel a hemicube aliases: with 16 cells across (patches of 4 x 4
    receivers) the wall means agree within 1.5 % (measured 0.77 %; 1.9 % with
    32 cells, 0.05 % with 64, where the receiver-wise error is 3.5 %, 2.7 %,
    0.5 %)."""
    rho, n = 0.5, 16
    rc = box_receivers(n, albedo=rho, radiance0=np.zeros(1))
    emitter = np.array([[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1.0]])
    Fe = polygon_form_factors(rc.points, rc.normals, emitter[None])[:, 0]
    rc.radiance0 = np.repeat((rho * Fe)[:, None], 3, 1)
    ana = solve(rc, threshold=1e-4, patch_texels=4)
    s = BlockSolver(rc, threshold=1e-4, patch_texels=4, hemicube=True, hemicube_res=16)
    hc = s.run()
    rows = patch_hemicube_rows(rc.points, rc.normals, s.polygons, 16)
    assert np.abs(rows.sum(axis=1) - 1).max() < 1e-9
    own = s.patch_of
    assert rows[np.arange(len(rc)), own].max() == 0.0     # a flat patch never sees itself
    a = np.array([ana.radiance[rc.face == k, 0].mean() for k in range(6)])
    h = np.array([hc.radiance[rc.face == k, 0].mean() for k in range(6)])
    np.testing.assert_allclose(h, a, rtol=0.015)
    assert np.abs(hc.radiance[:, 0] / ana.radiance[:, 0] - 1).max() < 0.05


def test_max_patches():
    rc = box_receivers(8)
    s = BlockSolver(rc, patch_texels=1, max_patches=30)
    assert s.n_patches <= 30 and s.patch_texels > 1
    assert s.patch_area.sum() == pytest.approx(6.0)


def test_progress_callback_and_face_frames():
    from shadow_maps.core import views as views_mod
    calls = []
    rc = box_receivers(4)
    sol = solve(rc, threshold=0.05, patch_texels=2, batch=3,
                    progress=lambda n, u: calls.append((n, u)))
    assert len(calls) == len(sol.history) > 1
    assert [c[0] for c in calls] == [h.shots for h in sol.history]
    assert all(a[1] >= b[1] for a, b in zip(calls, calls[1:]))    # unshot falls
    # face_frames reproduces views.map_vertex_positions
    quad = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0.0]])
    v = views_mod.compute_views(quad, np.array([0, 4]), np.arange(4),
                                np.array([0]), 0.25)
    o, u, vv, h = rad.face_frames(v)
    grid = views_mod.map_vertex_positions(v, 0)              # [j, i]
    ru, rv = v.resolution[0]
    I, J = np.meshgrid(np.arange(ru), np.arange(rv))         # (rv, ru)
    mine = o[0] + h[0] * (I[..., None] * u[0] + J[..., None] * vv[0])
    assert grid.shape == mine.shape and np.abs(grid - mine).max() < 1e-12


def _room_beside_a_bright_open_face(k=12, rho=0.5, outside=100.0):
    """A solver over a closed 'room' of ``k`` receivers (each its own patch, uniform
    factors 1 / (k - 1) between them: rows sum to 1) and ``k`` 'outer' receivers whose
    shots all leave into the sky (zero columns) with ``outside`` times the room's first
    radiance, as the sunlit outer walls of a room lit through a window."""
    n = 2 * k
    F = np.zeros((n, n))
    F[:k, :k] = (1.0 - np.eye(k)) / (k - 1)
    radiance0 = np.where(np.arange(n) < k, 1.0, outside)[:, None] * np.ones(3)
    rc = rad.Receivers(points=np.zeros((n, 3)), normals=np.tile([0.0, 0.0, 1.0], (n, 1)),
                       albedo=rho, area=1.0, face=np.zeros(n, np.int64),
                       ij=np.zeros((n, 2), np.int64), face_origin=np.zeros((1, 3)),
                       face_u=[[1.0, 0, 0]], face_v=[[0, 1.0, 0]], face_texel=1.0,
                       radiance0=radiance0)
    return rc, F


@pytest.mark.parametrize("ambient", [False, True])
def test_light_trapped_in_a_room_is_shot_though_bright_outer_faces_dominate(ambient):
    """The stop test counts unshot light where it will land: the outer faces' power
    (100 times the room's, all of it leaving) must not end the solve while the room's
    light is unshot.  Exact room radiance: rho / (1 - rho) (a furnace); counting all
    power against all initial power stopped after about four bounces, 6 % low (and the
    ambient term, with the whole scene's landing share, made up little of it)."""
    rho, k = 0.5, 12
    rc, F = _room_beside_a_bright_open_face(k, rho)
    n = len(rc)
    s = rad.Solver(rc, patches=(np.arange(n), np.zeros((n, 4, 3)), np.ones(n)),
                   columns=None, threshold=0.01, ambient=ambient)
    s.set_matrix(F)
    s.set_landing(rc.area @ F / 1.0)
    assert s.landing[:k] == pytest.approx(1.0) and np.all(s.landing[k:] == 0.0)
    sol = s.run()
    room = sol.radiance[:k] / (rho / (1 - rho))
    # the stop: 1 % of the landing power, then on to 0.1 % while shots are cached:
    # what is left is below 0.1 % x (1 + rho + ...) = 0.2 % of the room's light
    # (the ambient term spreads what is left over the outer faces too: 0.05 % low)
    assert np.abs(room - 1.0).max() < (1e-3 if ambient else 3e-3)
    assert sol.unshot_fraction < 0.01 * s.free_factor + 1e-12


def test_weighted_columns_is_the_float64_product_without_a_float64_matrix():
    """``weighted_columns(w, M)`` of a float32 matrix equals ``w @ M`` in float64
    (to float64 rounding) while allocating far less than the float64 copy of M that
    numpy's mixed product makes (tracemalloc sees numpy's allocations)."""
    import tracemalloc
    rng = np.random.default_rng(3)
    M = rng.random((1500, 2000), dtype=np.float32)
    w = rng.random(1500)
    want = w @ M.astype(np.float64)
    tracemalloc.start()
    got = rad.weighted_columns(w, M, block=1 << 18)      # 2 MB float64 blocks
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert np.allclose(got, want, rtol=1e-12, atol=0)
    assert peak < M.nbytes / 2        # the mixed product: 2 x M.nbytes
    tracemalloc.start()
    _ = w @ M
    naive = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert naive > M.nbytes           # the cost this avoids is real
