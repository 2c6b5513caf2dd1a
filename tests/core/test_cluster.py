"""Clustering (htfclust): welding, adjacency, the normal bound, projectability."""
import pathlib

import numpy as np
import pytest

from shadow_maps.core import cluster, htf, mesh_csr, weld

import scenes

DATA = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data"


# ----------------------------------------------------------------------------
# meshes
# ----------------------------------------------------------------------------
CUBE_P = np.array([[-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1],
                   [-1, -1, -1], [-1, 1, -1], [1, 1, -1], [1, -1, -1]], float)


def cube_htf():
    """cube.htf: (points, triangles, htf face per triangle), clockwise outside."""
    s = htf.load(DATA / "cube.htf")
    return s.points, s.poly_indices.reshape(-1, 3), s.poly_face


def cube_quads_ccw(n=1):
    """Axis cube, n x n quads per side, outward CCW (Blender's order)."""
    return scenes.cube_quads(n)


def quads_to_tris(off, idx):
    q = idx.reshape(-1, 4)
    return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def uv_sphere(seg=32, rings=16, r=1.0):
    """UV sphere like Blender's: triangle fans at the poles, quads split in
    two triangles (2k, 2k+1) elsewhere. Returns points, triangles, and the
    quad index of each triangle (-1 for pole triangles)."""
    pts = [(0, 0, r)]
    for i in range(1, rings):
        th = np.pi * i / rings
        for j in range(seg):
            ph = 2 * np.pi * j / seg
            pts.append((r * np.sin(th) * np.cos(ph), r * np.sin(th) * np.sin(ph),
                        r * np.cos(th)))
    pts.append((0, 0, -r))
    S = len(pts) - 1

    def v(i, j):
        return 1 + (i - 1) * seg + (j % seg)

    tris, quad, nq = [], [], 0
    for j in range(seg):
        tris.append((0, v(1, j), v(1, j + 1)))
        quad.append(-1)
    for i in range(1, rings - 1):
        for j in range(seg):
            a, b, c, d = v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)
            tris += [(a, b, c), (a, c, d)]
            quad += [nq, nq]
            nq += 1
    for j in range(seg):
        tris.append((S, v(rings - 1, j + 1), v(rings - 1, j)))
        quad.append(-1)
    quad = np.array(quad)
    return np.array(pts, float), np.array(tris), quad


def helix_strip(n=400, turns=2.5, r0=0.5, r1=1.0, pitch=0.3):
    t = np.linspace(0, turns * 2 * np.pi, n + 1)
    z = pitch * t / (2 * np.pi)
    inner = np.stack([r0 * np.cos(t), r0 * np.sin(t), z], 1)
    outer = np.stack([r1 * np.cos(t), r1 * np.sin(t), z], 1)
    a = np.arange(n)
    b, c, d = a + 1, n + 2 + a, n + 1 + a
    tris = np.concatenate([np.stack([a, d, c], 1), np.stack([a, c, b], 1)])
    return np.concatenate([inner, outer]), tris


def soup(points, tris):
    """Triangle soup: every corner its own point."""
    return points[tris.ravel()], np.arange(tris.size).reshape(-1, 3)


# ----------------------------------------------------------------------------
# independent checks
# ----------------------------------------------------------------------------
def _frame(n):
    a = np.eye(3)[np.argmin(np.abs(n))]
    e1 = np.cross(a, n)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def overlapping_pairs(points, tris, normal, tol=1e-9):
    """Exact separating-axis test: pairs of triangles whose projections along
    ``normal`` overlap in their interiors, plus back-facing triangles."""
    e1, e2 = _frame(normal)
    X = np.stack([points[tris] @ e1, points[tris] @ e2], axis=2)   # (T,3,2)
    d1, d2 = X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]
    back = np.flatnonzero(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] <= 0)
    i, j = np.triu_indices(len(tris), 1)
    A, B = X[i], X[j]
    size = np.abs(X).max() + 1.0
    sep = np.zeros(i.size, bool)
    for P in (A, B):
        for k in range(3):
            e = P[:, (k + 1) % 3] - P[:, k]
            ax = np.stack([-e[:, 1], e[:, 0]], 1)
            pa = np.einsum("pkd,pd->pk", A, ax)
            pb = np.einsum("pkd,pd->pk", B, ax)
            t = tol * size * np.linalg.norm(ax, axis=1)
            sep |= (pa.max(1) <= pb.min(1) + t) | (pb.max(1) <= pa.min(1) + t)
    return back, np.stack([i[~sep], j[~sep]], 1)


def assert_faces_valid(points, tris, res, w):
    """Bound (every normal within w of its face's mean) and projectability."""
    n = res.poly_normal
    fn = res.normal[res.face]
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n, fn), -1, 1)))
    nd = np.ones(len(tris), bool)
    nd[res.degenerate] = False
    assert ang[nd].max() <= min(w, cluster.MAX_BOUND_DEG) + 1e-6
    for f in range(res.n_faces):
        t = np.flatnonzero(res.face == f)
        t = t[nd[t]]
        if len(t) < 2:
            continue
        back, pairs = overlapping_pairs(points, tris[t], res.normal[f])
        assert back.size == 0, f"face {f}: back-facing triangles"
        assert pairs.size == 0, f"face {f}: {len(pairs)} overlapping pairs"


# ----------------------------------------------------------------------------
# welding
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("eps", [0.0, 1e-3, 0.05, 0.2])
def test_weld_matches_brute_force(eps):
    rng = np.random.default_rng(7)
    for _ in range(10):
        P = int(rng.integers(2, 250))
        pts = np.round(rng.random((P, 3)) * 2, int(rng.choice([1, 2, 6])))
        ids = weld.weld_vertices(pts, eps)
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        a, b = np.nonzero(d <= eps)
        ref = weld.connected_components(P, a, b)
        np.testing.assert_array_equal(ids, ref)


def test_weld_is_transitive_chain():
    pts = np.array([[0.0, 0, 0], [0.9, 0, 0], [1.8, 0, 0], [2.7, 0, 0], [9, 0, 0]])
    ids = weld.weld_vertices(pts, 1.0)
    np.testing.assert_array_equal(ids, [0, 0, 0, 0, 4])   # ends 2.7 apart


def test_weld_canonical_id_is_lowest_index_and_nonfinite_alone():
    pts = np.array([[1.0, 2, 3], [np.nan, 0, 0], [1.0, 2, 3], [-0.0, 0, 0], [0.0, 0, 0]])
    ids = weld.weld_vertices(pts, 0.0)
    np.testing.assert_array_equal(ids, [0, 1, 0, 3, 3])
    assert weld.weld_vertices(np.zeros((0, 3)), 1.0).shape == (0,)
    with pytest.raises(ValueError):
        weld.weld_vertices(pts, -1.0)


def test_weld_many_duplicates_fast():
    pts = np.repeat(np.random.default_rng(0).random((2000, 3)), 50, axis=0)
    ids = weld.weld_vertices(pts, 1e-9)
    assert np.unique(ids).size == 2000


# ----------------------------------------------------------------------------
# faces of simple solids
# ----------------------------------------------------------------------------
def test_cube_htf_gives_six_faces_matching_the_file():
    pts, tris, fid = cube_htf()
    r = cluster.cluster_triangles(pts, tris, 10.0, 1e-6)
    assert r.n_faces == 6
    np.testing.assert_array_equal(r.face, fid)        # lowest-index numbering
    assert r.degenerate.size == 0
    # cube.htf winds clockwise seen from outside: right-hand normals point in
    for f in range(6):
        c = pts[tris[r.face == f]].reshape(-1, 3).mean(0)
        assert np.dot(r.normal[f], c) < 0


def test_cube_blender_ccw_gives_six_faces():
    pts, off, idx = cube_quads_ccw(1)
    r = cluster.cluster_polygons(pts, off, idx, 10.0, 1e-6)
    assert r.n_faces == 6
    c = np.array([pts[idx[off[k]:off[k + 1]]].mean(0) for k in range(6)])
    assert np.all(np.einsum("ij,ij->i", r.normal[r.face], c) > 0)   # outward
    t = quads_to_tris(off, idx)
    assert cluster.cluster_triangles(pts, t, 10.0, 1e-6).n_faces == 6


@pytest.mark.parametrize("as_soup", [False, True])
def test_subdivided_cube_gives_six_faces(as_soup):
    pts, off, idx = cube_quads_ccw(10)
    tris = quads_to_tris(off, idx)
    if as_soup:
        pts, tris = soup(pts, tris)
    r = cluster.cluster_triangles(pts, tris, 5.0, 1e-6)
    assert r.n_faces == 6
    assert np.bincount(r.face).tolist() == [200] * 6
    rq = cluster.cluster_polygons(*cube_quads_ccw(10), 5.0, 1e-6)
    assert rq.n_faces == 6


def test_sphere_w1_each_planar_quad_is_one_face():
    pts, tris, quad = uv_sphere(32, 16)
    r = cluster.cluster_triangles(pts, tris, 1.0, 1e-6)
    q = quad >= 0
    # the two triangles of a quad share a face, different quads do not
    fq = np.full(quad.max() + 1, -1)
    fq[quad[q]] = r.face[q]
    np.testing.assert_array_equal(r.face[q], fq[quad[q]])
    assert np.unique(fq).size == fq.size
    assert r.n_faces == 32 * 14 + 2 * 32


@pytest.mark.parametrize("w", [1.0, 10.0, 30.0, 60.0])
def test_sphere_bound_and_projectable(w):
    pts, tris, _ = uv_sphere(32, 16)
    spts, stris = soup(pts, tris)                   # welding must rebuild it
    r = cluster.cluster_triangles(spts, stris, w, 1e-6)
    assert r.stats["fallback_faces"] == 0
    assert_faces_valid(spts, stris, r, w)
    assert r.max_angle_deg.max() <= w + 1e-6
    # no drift: a sphere never becomes one face; larger w, fewer faces
    assert r.n_faces >= 4
    if w > 1:
        assert r.n_faces < 512


def test_faces_are_connected_and_deterministic():
    pts, tris, _ = uv_sphere(32, 16)
    r1 = cluster.cluster_triangles(pts, tris, 30.0, 1e-6)
    r2 = cluster.cluster_triangles(pts, tris, 30.0, 1e-6)
    np.testing.assert_array_equal(r1.face, r2.face)
    first = np.array([np.flatnonzero(r1.face == f)[0] for f in range(r1.n_faces)])
    assert np.all(np.diff(first) > 0)               # numbered by lowest polygon
    pairs = mesh_csr.adjacent_polygon_pairs(r1.point_id, np.arange(0, tris.size + 1, 3),
                                           tris.ravel())
    same = r1.face[pairs[:, 0]] == r1.face[pairs[:, 1]]
    lab = weld.connected_components(len(tris), pairs[same, 0], pairs[same, 1])
    assert np.unique(lab).size == r1.n_faces        # every face is connected


def test_helix_is_split_until_projectable():
    pts, tris = helix_strip()
    r = cluster.cluster_triangles(pts, tris, 30.0, 1e-6)
    assert r.n_faces >= 3                           # 2.5 turns
    assert r.stats["overlap_splits"] >= 1
    assert_faces_valid(pts, tris, r, 30.0)


def test_duplicate_coplanar_triangle_gets_split():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    tris = np.array([[0, 1, 2], [1, 3, 2], [0, 1, 2]])
    r = cluster.cluster_triangles(pts, tris, 10.0, 1e-6)
    assert r.face[0] != r.face[2]
    assert_faces_valid(pts, tris, r, 10.0)


# ----------------------------------------------------------------------------
# adjacency rule
# ----------------------------------------------------------------------------
def test_squares_touching_at_a_corner_are_two_faces():
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                    [1, 1, 0], [2, 1, 0], [2, 2, 0], [1, 2, 0]], float)
    off = np.array([0, 4, 8])
    idx = np.arange(8)
    r = cluster.cluster_polygons(pts, off, idx, 10.0, 1e-6)
    assert r.n_faces == 2
    assert mesh_csr.adjacent_polygon_pairs(r.point_id, off, idx).shape == (0, 2)


@pytest.mark.parametrize("gap,expected", [(1e-7, 1), (1e-4, 2)])
def test_duplicated_shared_vertices_weld_within_epsilon(gap, expected):
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],
                    [1 + gap, 0, 0], [1, 1, 0], [0, 1 + gap, 0]], float)
    tris = np.array([[0, 1, 2], [3, 4, 5]])
    r = cluster.cluster_triangles(pts, tris, 10.0, 1e-6)
    assert r.n_faces == expected


def test_angle_rule_is_strict_and_nonmanifold_edges_connect():
    # three triangles on one edge: two coplanar, one at 90 degrees
    pts = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1]], float)
    tris = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    r = cluster.cluster_triangles(pts, tris, 10.0, 1e-6)
    assert r.face[0] == r.face[1] != r.face[2]
    assert cluster.cluster_triangles(pts, tris, 0.0, 1e-6).n_faces == 3
    bent = pts.copy()
    bent[3, 2] = np.tan(np.radians(20.0))           # second triangle tilted 20 deg
    assert cluster.cluster_triangles(bent, tris, 19.9, 1e-6).n_faces == 3
    assert cluster.cluster_triangles(bent, tris, 20.1, 1e-6).n_faces == 2


def test_keep_materials_splits_faces():
    pts, off, idx = cube_quads_ccw(4)
    mat = np.zeros(len(off) - 1, int)
    mat[::2] = 1
    assert cluster.cluster_polygons(pts, off, idx, 5.0, 1e-6, materials=mat).n_faces == 6
    r = cluster.cluster_polygons(pts, off, idx, 5.0, 1e-6, materials=mat,
                                 keep_materials=True)
    assert r.n_faces > 6
    f = r.face
    for k in range(r.n_faces):
        assert np.unique(mat[f == k]).size == 1


# ----------------------------------------------------------------------------
# bad meshes
# ----------------------------------------------------------------------------
def test_flipped_degenerate_and_loose_do_not_crash():
    pts, off, idx = cube_quads_ccw(3)
    tris = quads_to_tris(off, idx)
    tris[5] = tris[5][::-1]                          # one flipped triangle
    extra = len(pts)
    pts = np.vstack([pts, [[5, 5, 5], [6, 6, 6]],    # loose vertices
                     [[7, 7, 7], [8, 7, 7], [9, 7, 7]]])   # collinear
    tris = np.vstack([tris,
                      [tris[0, 0], tris[0, 1], tris[0, 1]],   # repeated vertex
                      [extra + 2, extra + 3, extra + 4],      # zero area, alone
                      [tris[1, 0], tris[1, 1], tris[1, 0]]])
    r = cluster.cluster_triangles(pts, tris, 10.0, 1e-6)
    T = len(tris)
    np.testing.assert_array_equal(r.degenerate, [T - 3, T - 2, T - 1])
    assert np.sum(r.face == r.face[5]) == 1         # the flipped one is alone
    # degenerate triangles joined a neighbour (the lonely one has its own face)
    assert r.face[T - 3] == r.face[0] and r.face[T - 1] == r.face[1]
    assert np.sum(r.face == r.face[T - 2]) == 1
    assert np.all(np.isfinite(r.normal))
    assert r.n_faces == 6 + 1 + 1
    # NaN points and an empty polygon
    pts2 = np.vstack([pts, [[np.nan, 0, 0]]])
    tris2 = np.vstack([tris, [[len(pts), 0, 1]]])
    r2 = cluster.cluster_triangles(pts2, tris2, 10.0, 1e-6)
    assert len(tris2) - 1 in r2.degenerate
    off3 = np.array([0, 3, 3, 6])
    r3 = cluster.cluster_polygons(CUBE_P, off3, np.array([0, 1, 2, 0, 2, 3]), 10, 1e-6)
    assert r3.degenerate.tolist() == [1] and r3.n_faces == 2


def test_empty_and_bad_input():
    r = cluster.cluster_polygons(np.zeros((0, 3)), [0], np.zeros(0, int), 10, 1e-6)
    assert r.n_faces == 0 and r.face.shape == (0,)
    with pytest.raises(ValueError):
        cluster.cluster_polygons(CUBE_P, [0, 3], [0, 1, 9], 10, 1e-6)
    with pytest.raises(ValueError):
        cluster.cluster_polygons(CUBE_P, [0, 4], [0, 1, 2], 10, 1e-6)
    with pytest.raises(ValueError):
        cluster.cluster_triangles(CUBE_P, [[0, 1, 2]], -1, 1e-6)


def test_noisy_surface_keeps_the_bound_at_scale():
    rng = np.random.default_rng(3)
    n = 120
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    z = 0.05 * np.sin(6 * x) * np.cos(5 * y) + 2e-4 * rng.standard_normal(x.shape)
    pts = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    a = (j * (n + 1) + i).ravel()
    tris = np.concatenate([np.stack([a, a + 1, a + n + 2], 1),
                           np.stack([a, a + n + 2, a + n + 1], 1)])
    for w in (5.0, 20.0):
        r = cluster.cluster_triangles(pts, tris, w, 1e-9)
        nd = np.einsum("ij,ij->i", r.poly_normal, r.normal[r.face])
        assert np.degrees(np.arccos(np.clip(nd.min(), -1, 1))) <= w + 1e-6
        assert r.n_faces < len(tris) / 4            # it does cluster
