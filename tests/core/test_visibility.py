"""Tests of the ray queries (core/bvh.py, core/visibility.py).

References are brute force: every ray against every triangle with an
independent Möller-Trumbore test written here.  Embree cases are skipped
when ``embreex`` is not installed.
"""
import pickle

import numpy as np
import pytest

from shadow_maps.core import visibility

import scenes
from shadow_maps.core.bvh import BVH

BACKENDS = visibility.available_backends()
needs_embree = pytest.mark.skipif("embree" not in BACKENDS,
                                  reason="embreex not installed")


# --------------------------------------------------------------------------
# references
# --------------------------------------------------------------------------

def mt_all(tris, o, d):
    """Möller-Trumbore, every ray x every triangle: t, u, v, inside (R, T).

    ``t`` is the plane crossing, ``inside`` the (inclusive) triangle test.
    """
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    p = np.cross(d[:, None, :], e2[None])                    # (R, T, 3)
    det = np.einsum("tj,rtj->rt", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o[:, None, :] - v0[None]
        u = np.einsum("rtj,rtj->rt", s, p) * inv
        q = np.cross(s, e1[None])
        v = np.einsum("rj,rtj->rt", d, q) * inv
        t = np.einsum("tj,rtj->rt", e2, q) * inv
    ok = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1)
    return t, u, v, ok


def edge_margin(u, v):
    """Signed barycentric distance to the nearest edge (R, T)."""
    return np.minimum(np.minimum(u, v), 1 - u - v)


def random_soup(rng, n, spread=10.0, size=0.6):
    c = rng.random((n, 1, 3)) * spread
    return c + rng.normal(size=(n, 3, 3)) * size


def random_rays(rng, n, spread=10.0, tris=None):
    """Random rays; with ``tris`` half of them aim at points of triangles."""
    o = rng.random((n, 3)) * (spread + 2) - 1
    d = rng.normal(size=(n, 3))
    if tris is not None:
        h = n // 2
        b = rng.dirichlet([1, 1, 1], size=h)
        y = np.einsum("rk,rkj->rj", b, tris[rng.integers(len(tris), size=h)])
        d[:h] = (y - o[:h]) * rng.uniform(0.2, 3.0, (h, 1))
    return o, d


# --------------------------------------------------------------------------
# closest hit and any hit against brute force
# --------------------------------------------------------------------------

@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("n_tri", [1, 7, 300])
def test_intersect_matches_brute_force(backend, n_tri):
    rng = np.random.default_rng(n_tri)
    tris = random_soup(rng, n_tri)
    o, d = random_rays(rng, 4000, tris=tris)
    Traw, U, V, ins = mt_all(tris, o, d)
    T = np.where(ins & (Traw >= 0), Traw, np.inf)
    order = np.argsort(T, axis=1)
    r = np.arange(len(o))
    best = order[:, 0]
    t_ref = T[r, best]
    hit = np.isfinite(t_ref)
    # robust rays only: a clear winner, not grazing an edge
    second = T[r, order[:, 1]] if n_tri > 1 else np.full(len(o), np.inf)
    ub, vb = U[r, best], V[r, best]
    tol_rel = 1e-9 if backend == "numpy" else 1e-4
    # robust rays: no triangle grazed near an edge (in front of the origin),
    # a clear winner, not starting on a surface
    graze = (np.abs(edge_margin(U, V)) < tol_rel) & (Traw > -tol_rel)
    with np.errstate(invalid="ignore"):
        clear = (second - t_ref > tol_rel * (1 + t_ref)) & (t_ref > tol_rel)
    robust = ~graze.any(axis=1) & (~hit | clear)
    tr = visibility.build(tris, backend)
    t, tri, u, v = tr.intersect(o, d)
    assert robust.mean() > 0.9
    k = robust
    assert np.array_equal(tri[k], np.where(hit, best, -1)[k])
    h = k & hit
    assert h.sum() > 1000
    np.testing.assert_allclose(t[h], t_ref[h], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(u[h], ub[h], atol=1e-8)
    np.testing.assert_allclose(v[h], vb[h], atol=1e-8)
    assert np.all(np.isinf(t[tri < 0]))
    # the hit point lies on the reported triangle
    P = o[h] + t[h, None] * d[h]
    Q = ((1 - u[h] - v[h])[:, None] * tris[tri[h], 0] + u[h, None] * tris[tri[h], 1]
         + v[h, None] * tris[tri[h], 2])
    np.testing.assert_allclose(P, Q, atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_occluded_matches_brute_force(backend):
    rng = np.random.default_rng(7)
    tris = random_soup(rng, 400)
    o, d = random_rays(rng, 6000, tris=tris)
    L = rng.uniform(0.5, 6.0, len(o))
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    ends = o + d * L[:, None]
    Traw, U, V, ins = mt_all(tris, o, d)
    T = np.where(ins, Traw, np.inf)
    eps = 1e-3
    inside = (T >= eps) & (T <= L[:, None] - eps)
    ref = inside.any(axis=1)
    # exclude hits within 1e-5 of a segment end, crossings near an edge
    near = (np.abs(T - eps) < 1e-5) | (np.abs(T - (L[:, None] - eps)) < 1e-5)
    near |= (Traw > 0) & (Traw < L[:, None]) & (np.abs(edge_margin(U, V)) < 1e-5)
    robust = ~near.any(axis=1)
    tr = visibility.build(tris, backend)
    occ = tr.occluded(o, ends, eps)
    assert robust.mean() > 0.95 and 0.1 < ref.mean() < 0.9
    assert np.array_equal(occ[robust], ref[robust])
    # asymmetric trim: (start, end)
    occ2 = tr.occluded(o, ends, (eps, 1.0))
    ref2 = ((T >= eps) & (T <= L[:, None] - 1.0)).any(axis=1)
    near2 = near | (np.abs(T - (L[:, None] - 1.0)) < 1e-5)
    rb2 = ~near2.any(axis=1)
    assert np.array_equal(occ2[rb2], ref2[rb2])


@pytest.mark.parametrize("backend", BACKENDS)
def test_intersect_tmax_and_empty(backend):
    rng = np.random.default_rng(3)
    tris = random_soup(rng, 200)
    o, d = random_rays(rng, 2000)
    tr = visibility.build(tris, backend)
    t, tri, _, _ = tr.intersect(o, d)
    t2, tri2, _, _ = tr.intersect(o, d, tmax=np.where(np.isfinite(t), 0.5 * t, 1.0))
    # a closer hit below half the first one cannot exist
    assert np.all(tri2 == -1)
    empty = visibility.build(np.zeros((0, 3, 3)), backend)
    t, tri, u, v = empty.intersect(o, d)
    assert np.all(tri == -1) and np.all(np.isinf(t))
    assert not empty.occluded(o, o + d).any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_bit_identical_runs_and_pickle(backend):
    rng = np.random.default_rng(11)
    tris = random_soup(rng, 3000)
    o, d = random_rays(rng, 20000)
    # include rays aimed exactly at shared vertices and edges of a grid
    grid = scenes.quad_grid([0, 0, 5], [10, 0, 0], [0, 10, 0], 8, 8)
    tris = np.concatenate([tris, grid])
    X = grid[rng.integers(len(grid), size=2000), rng.integers(3, size=2000)]
    o2 = X + [0.0, 0.0, 3.0]
    o = np.concatenate([o, o2])
    d = np.concatenate([d, X - o2])
    a = visibility.build(tris, backend)
    b = visibility.build(tris, backend)
    ra, rb = a.intersect(o, d), b.intersect(o, d)
    for x, y in zip(ra, rb):
        assert x.tobytes() == y.tobytes()
    oa = a.occluded(o, o + d)
    assert oa.tobytes() == b.occluded(o, o + d).tobytes()
    c = pickle.loads(pickle.dumps(a))
    for x, y in zip(ra, c.intersect(o, d)):
        assert x.tobytes() == y.tobytes()
    assert c.occluded(o, o + d).tobytes() == oa.tobytes()


@needs_embree
def test_backends_agree_on_room_shadow_rays():
    room = scenes.furnished_room()
    keep = [i for i, n in enumerate(room.names) if n != "light"]
    P, N, _ = scenes.sample_surface_points(room.triangles, 20000, seed=4,
                                           groups=room.groups, keep=keep)
    light = room.lights["ceiling_panel"]
    rng = np.random.default_rng(5)
    a, b = rng.random(len(P)), rng.random(len(P))
    Y = light[0] + a[:, None] * (light[1] - light[0]) + b[:, None] * (light[3] - light[0])
    tn = visibility.build(room.triangles, "numpy")
    te = visibility.build(room.triangles, "embree")
    O, E, eps = visibility.shadow_segments(P, N, Y, tn.scale,
                                           end_normals=np.array([[0, 0, -1.0]] * len(P)))
    on, oe = tn.occluded(O, E, eps), te.occluded(O, E, eps)
    assert 0.1 < on.mean() < 0.9
    # float32 vs float64: only grazing rays may differ
    assert (on != oe).mean() < 1e-3


# --------------------------------------------------------------------------
# watertightness and offsets
# --------------------------------------------------------------------------

@pytest.mark.parametrize("backend", BACKENDS)
def test_no_leak_through_shared_edges_and_vertices(backend):
    """Segments crossing a closed zero-thickness box exactly at grid
    vertices and edge points of its walls (and its corner edges) all hit."""
    lo, hi = np.array([-0.3, 0.1, 0.2]), np.array([1.7, 1.3, 2.9])
    box = scenes.closed_box(lo, hi, n=4).triangles
    rng = np.random.default_rng(5)
    R = 30000
    verts = np.unique(box.reshape(-1, 3), axis=0)
    X = verts[rng.integers(len(verts), size=R)]
    ti, e, w = rng.integers(len(box), size=R), rng.integers(3, size=R), rng.random(R)
    Xe = box[ti, e] * (1 - w[:, None]) + box[ti, (e + 1) % 3] * w[:, None]
    X = np.where((rng.random(R) < 0.5)[:, None], X, Xe)
    c = 0.5 * (lo + hi)
    inside = c + (X - c) * rng.uniform(0.01, 0.95, (R, 1))
    outside = inside + (X - inside) * rng.uniform(1.5, 4.0, (R, 1))
    ok = ((inside > lo) & (inside < hi)).all(1) & ~((outside > lo) & (outside < hi)).all(1)
    tr = visibility.build(box, backend)
    occ = tr.occluded(inside[ok], outside[ok], 0.0)
    assert ok.sum() > 0.9 * R
    assert occ.all(), f"{(~occ).sum()} leaks"


@pytest.mark.parametrize("backend", BACKENDS)
def test_shadow_segments_no_self_hit_and_no_junction_leak(backend):
    """Receivers on the inside faces of a closed box: rays to points inside
    the box never hit their own wall; rays to points outside always hit,
    also from points on the wall junctions and at the corners."""
    lo, hi = np.zeros(3), np.array([2.0, 1.5, 1.0])
    box = scenes.closed_box(lo, hi, n=3)
    tr = visibility.build(box.triangles, backend)
    nrm = scenes.triangle_normals(box.triangles)
    rng = np.random.default_rng(2)
    P, N, _ = scenes.sample_surface_points(box.triangles, 3000, seed=1)
    # snap onto the exact wall planes
    for k in range(3):
        P[np.isclose(P[:, k], lo[k], atol=1e-9), k] = lo[k]
        P[np.isclose(P[:, k], hi[k], atol=1e-9), k] = hi[k]
    # junction points: on two walls, normals of either wall; corners
    m = 600
    J = rng.random((m, 3)) * (hi - lo) + lo
    a = rng.integers(3, size=m)
    b = (a + 1 + rng.integers(2, size=m)) % 3
    J[np.arange(m), a] = np.where(rng.random(m) < 0.5, lo[a], hi[a])
    J[np.arange(m), b] = np.where(rng.random(m) < 0.5, lo[b], hi[b])
    JN = np.zeros((m, 3))
    JN[np.arange(m), a] = np.where(J[np.arange(m), a] == lo[a], 1.0, -1.0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    CN = np.zeros((8, 3))
    CN[:, 2] = np.where(corners[:, 2] == lo[2], 1.0, -1.0)
    P = np.concatenate([P, J, corners])
    N = np.concatenate([N, JN, CN])
    # near-corner points, 1e-9 .. 1e-3 of the box size from two walls
    q = 400
    K = corners[rng.integers(8, size=q)].copy()
    d = 10.0 ** rng.uniform(-9, -3, (q, 3)) * np.linalg.norm(hi - lo)
    K = np.where(K == lo, K + d, K - d)
    K[:, 2] = np.where(rng.random(q) < 0.5, lo[2], hi[2])
    KN = np.zeros((q, 3))
    KN[:, 2] = np.where(K[:, 2] == lo[2], 1.0, -1.0)
    P = np.concatenate([P, K])
    N = np.concatenate([N, KN])
    assert nrm.shape[0] == len(box.triangles)
    # targets outside, beyond each receiver's front side, and inside
    c = 0.5 * (lo + hi)
    far = c + rng.normal(size=(len(P), 3)) * 0.01 + N * 5.0 + rng.normal(size=(len(P), 3))
    O, E, eps = visibility.shadow_segments(P, N, far, tr.scale)
    assert tr.occluded(O, E, eps).all()
    inner = lo + (hi - lo) * rng.uniform(0.2, 0.8, (len(P), 3))
    O, E, eps = visibility.shadow_segments(P, N, inner, tr.scale)
    front = np.einsum("ij,ij->i", inner - P, N) > 0
    blocked = tr.occluded(O, E, eps)
    # receivers off the junctions never see their own wall
    free = np.ones(len(P), bool)
    free[3000:] = False
    assert not blocked[free & front].any()


def test_offset_points():
    p = np.array([[1.0, 2.0, 3.0]])
    n = np.array([[0.0, 0.0, 1.0]])
    q = visibility.offset_points(p, n, 10.0)
    assert np.allclose(q - p, [[0, 0, visibility.OFFSET_REL * 10.0]])


def test_bvh_structure():
    rng = np.random.default_rng(0)
    tris = random_soup(rng, 5000)
    b = BVH(tris)
    leaves = np.flatnonzero(b.is_leaf)
    # every triangle in exactly one leaf, leaves bound their triangles
    assert np.array_equal(np.sort(b.tri_id), np.arange(5000))
    assert b.leaf_count[leaves].sum() == 5000
    assert b.leaf_count[leaves].max() <= b.max_leaf
    for n in leaves[::50]:
        s, c = b.leaf_start[n], b.leaf_count[n]
        t = b.tris[s:s + c].reshape(-1, 3)
        assert np.all(t >= b.lo[n]) and np.all(t <= b.hi[n])
    inner = np.flatnonzero(~b.is_leaf)
    c = b.child[inner]
    assert np.all(b.lo[c] >= b.lo[inner]) and np.all(b.hi[c + 1] <= b.hi[inner])


def test_auto_backend_is_default():
    tr = visibility.build(np.zeros((0, 3, 3)))
    assert tr.backend == visibility.default_backend() == BACKENDS[0]


def test_build_picks_one_backend_class():
    tris = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float)
    for backend in BACKENDS:
        tr = visibility.build(tris, backend)
        assert isinstance(tr, visibility.Tracer) and tr.backend == backend
    assert type(visibility.build(tris, "numpy")) is visibility.NumpyTracer
    assert visibility.backend_package("embree") == "embreex"
    assert visibility.backend_package("numpy") is None
    with pytest.raises(ValueError):
        visibility.build(tris, "optix")


def _trace_in_child(tracer, o, d):
    t, tri, u, v = tracer.intersect(o, d)
    return t.tobytes(), tri.tobytes(), tracer.occluded(o, o + d).tobytes()


@pytest.mark.parametrize("backend", BACKENDS)
def test_bit_identical_in_another_process(backend):
    """A tracer pickled to a spawned process (Embree rebuilds its scene
    there) answers bit-identically."""
    import multiprocessing as mp
    import pathlib
    import runpy
    conftest = str(pathlib.Path(__file__).resolve().parents[1] / "conftest.py")
    rng = np.random.default_rng(12)
    tris = random_soup(rng, 2000)
    o, d = random_rays(rng, 5000, tris=tris)
    tr = visibility.build(tris, backend)
    here = _trace_in_child(tr, o, d)
    # the child runs tests/conftest.py first so ``shadow_maps`` imports there
    with mp.get_context("spawn").Pool(1, initializer=runpy.run_path,
                                      initargs=(conftest,)) as pool:
        there = pool.apply_async(_trace_in_child, (tr, o, d)).get(timeout=120)
    assert here == there


def test_procedural_scenes():
    room = scenes.furnished_room()
    assert len(room.triangles) >= 100_000
    assert room.triangles.shape[1:] == (3, 3) and room.triangles.dtype == np.float64
    assert len(room.groups) == len(room.triangles)
    for name in ("floor", "walls", "table", "chairs", "shelves", "balls", "light"):
        assert (room.groups == room.names.index(name)).any()
    # the ceiling panel faces down, inside the room
    panel = room.lights["ceiling_panel"]
    n = np.cross(panel[1] - panel[0], panel[2] - panel[0])
    assert n[2] < 0 and np.all(panel[:, 2] < 2.8)
    cb = scenes.cornell_box()
    light = cb.lights["light"]
    n = np.cross(light[1] - light[0], light[2] - light[0])
    assert n[1] < 0 and abs(np.linalg.norm(n) - 130 * 105) < 1e-9
    # walls, floor and ceiling face the inside of the box
    nrm = scenes.triangle_normals(cb.triangles)
    c = np.array([278.0, 274.4, 279.6])
    for g in ("floor", "ceiling", "back_wall", "left_wall", "right_wall"):
        m = cb.groups == cb.names.index(g)
        assert np.all(np.einsum("ij,ij->i", nrm[m], c - cb.triangles[m].mean(1)) > 0)
    # blocks face out
    for g in ("short_block", "tall_block"):
        m = cb.groups == cb.names.index(g)
        ctr = cb.triangles[m].reshape(-1, 3).mean(0)
        assert np.all(np.einsum("ij,ij->i", nrm[m], cb.triangles[m].mean(1) - ctr) > 0)
    box = scenes.closed_box(n=3)
    assert len(box.triangles) == 12 * 9
    # closed: every directed edge appears reversed in exactly one triangle
    t = box.triangles
    edges = {}
    for k in range(3):
        for a, b in zip(t[:, k], t[:, (k + 1) % 3]):
            edges[(tuple(a), tuple(b))] = edges.get((tuple(a), tuple(b)), 0) + 1
    assert all(edges.get((b, a)) == 1 for (a, b) in edges)
