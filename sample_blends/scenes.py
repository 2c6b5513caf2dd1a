"""Procedural scenes as plain numpy triangle arrays, for the samples, tests and benches.

Not part of the extension (``sample_blends/`` is left out of its zip and of the
farm's core): ``build_samples.py`` builds the sample .blend files from them,
tests and benches import this module with ``sample_blends/`` on ``sys.path``.

Every builder returns a :class:`ProceduralScene`: triangles (T, 3, 3) float64,
one group index per triangle (into ``names``) and the emitters as polygons
(K, 3) whose front is given by the right-hand rule of their vertex order.
Triangle winding: walls of rooms and boxes face the inside, solids face out.

Scenes
------
``cornell_box``
    The Cornell box with the geometry published by the Cornell Program of
    Computer Graphics (millimetres, y up, camera at (278, 273, -800)).  The
    ceiling is split around the light's rectangle so the light quad (group
    ``light``, facing down) fills a hole instead of overlapping the ceiling.
``furnished_room``
    A 6 x 5 x 2.8 m room (metres, z up) with a table, chairs, two shelves, a
    sofa, a lamp and balls, built from boxes, cylinders and spheres; at
    ``detail=1`` it has a little over 100,000 triangles.  A 1.2 x 0.6 m
    ceiling panel 1 cm below the ceiling is the light.
``stacked_room``
    A closed 4 x 3 x 2.5 m room (metres, z up) of things as modellers stack them:
    boxes on boxes (coincident faces), a table of a thin top on legs, books with
    1 cm gaps on a shelf board, a crate 2 mm above the floor, a panel 1 cm off a
    wall, a heap of 4 cm cubes and a sphere on a plinth (small and curved faces).
``closed_box``
    An axis-aligned box of zero-thickness walls (each face an n x n grid of
    quads, shared vertices bit-identical), facing inward by default.
"""

from typing import NamedTuple

import numpy as np

__all__ = ["ProceduralScene", "cornell_box", "furnished_room", "closed_box", "stacked_room",
           "cube_quads", "soup_polygons",
           "quad_grid", "box", "cylinder", "sphere", "triangle_normals",
           "sample_surface_points"]


class ProceduralScene(NamedTuple):
    """A procedural scene.

    Attributes
    ----------
    triangles : (T, 3, 3) float64
    groups : (T,) int64
        Index into ``names`` per triangle.
    names : tuple of str
    lights : dict of str -> (K, 3) float64
        Emitter polygons, front by the right-hand rule.
    """
    triangles: np.ndarray
    groups: np.ndarray
    names: tuple
    lights: dict


def triangle_normals(triangles):
    """Unit normals (T, 3) by the right-hand rule of the vertex order."""
    t = np.asarray(triangles, np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def quad_grid(origin, u, v, nu=1, nv=1):
    """Planar parallelogram ``origin + s u + t v`` split into nu x nv quads.

    Returns (2 nu nv, 3, 3) triangles facing ``u x v``.  Grid vertices are
    computed once, so neighbouring triangles share bit-identical vertices.
    """
    o, u, v = (np.asarray(a, np.float64) for a in (origin, u, v))
    s = np.arange(nu + 1) / nu
    t = np.arange(nv + 1) / nv
    P = o + s[:, None, None] * u + t[None, :, None] * v      # (nu+1, nv+1, 3)
    a, b = P[:-1, :-1], P[1:, :-1]
    c, d = P[1:, 1:], P[:-1, 1:]
    t1 = np.stack([a, b, c], axis=2).reshape(-1, 3, 3)
    t2 = np.stack([a, c, d], axis=2).reshape(-1, 3, 3)
    return np.concatenate([t1, t2])


def box(lo, hi, n=1, inward=False):
    """Axis-aligned box [lo, hi] as 12 n^2 triangles, facing out (or in)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    ex = hi - lo
    X, Y, Z = np.diag(ex)
    faces = [
        quad_grid(lo, Y, X, n, n),                      # bottom (-z)
        quad_grid(lo + Z, X, Y, n, n),                  # top (+z)
        quad_grid(lo, X, Z, n, n),                      # front (-y)
        quad_grid(lo + Y, Z, X, n, n),                  # back (+y)
        quad_grid(lo, Z, Y, n, n),                      # left (-x)
        quad_grid(lo + X, Y, Z, n, n),                  # right (+x)
    ]
    tri = np.concatenate(faces)
    # snap every vertex onto the exact box planes so shared edges coincide
    for k in range(3):
        c = tri[..., k]
        c[np.isclose(c, lo[k], rtol=0, atol=1e-12 * (1 + abs(ex[k])))] = lo[k]
        c[np.isclose(c, hi[k], rtol=0, atol=1e-12 * (1 + abs(ex[k])))] = hi[k]
    if inward:
        tri = tri[:, ::-1]
    return np.ascontiguousarray(tri)


def cylinder(base, radius, height, segments=32, caps=True):
    """Vertical (z) cylinder from ``base`` up by ``height``, facing out.

    Returns (segments * (2 + 2 caps), 3, 3) triangles.
    """
    b = np.asarray(base, np.float64)
    a = 2 * np.pi * np.arange(segments + 1) / segments
    a[-1] = 0.0
    ring = np.stack([radius * np.cos(a), radius * np.sin(a),
                     np.zeros_like(a)], axis=1)
    lo = b + ring
    hi = lo + [0.0, 0.0, height]
    p0, p1, q0, q1 = lo[:-1], lo[1:], hi[:-1], hi[1:]
    tris = [np.stack([p0, p1, q1], 1), np.stack([p0, q1, q0], 1)]
    if caps:
        cb = np.broadcast_to(b, p0.shape)
        ct = np.broadcast_to(b + [0.0, 0.0, height], p0.shape)
        tris += [np.stack([cb, p1, p0], 1), np.stack([ct, q0, q1], 1)]
    return np.concatenate(tris)


def sphere(center, radius, nu=32, nv=16):
    """UV sphere of nu x nv cells (poles as fans), facing out."""
    c = np.asarray(center, np.float64)
    th = np.pi * np.arange(nv + 1) / nv                # polar angle
    ph = 2 * np.pi * np.arange(nu + 1) / nu
    ph[-1] = 0.0
    st, ct = np.sin(th), np.cos(th)
    st[0] = st[-1] = 0.0
    P = c + radius * np.stack([st[:, None] * np.cos(ph)[None],
                               st[:, None] * np.sin(ph)[None],
                               np.broadcast_to(ct[:, None], (nv + 1, nu + 1))],
                              axis=2)                  # (nv+1, nu+1, 3)
    a, b = P[:-1, :-1], P[:-1, 1:]
    d, e = P[1:, :-1], P[1:, 1:]
    t1 = np.stack([a, d, e], axis=2)[:-1].reshape(-1, 3, 3)  # south row degenerate
    t2 = np.stack([a, e, b], axis=2)[1:].reshape(-1, 3, 3)   # north row degenerate
    return np.concatenate([t1, t2])


class _Builder:
    def __init__(self):
        self.parts, self.gids, self.names = [], [], []

    def add(self, name, tris):
        if name not in self.names:
            self.names.append(name)
        g = self.names.index(name)
        self.parts.append(np.asarray(tris, np.float64))
        self.gids.append(np.full(len(tris), g, np.int64))

    def done(self, lights):
        return ProceduralScene(np.ascontiguousarray(np.concatenate(self.parts)),
                               np.concatenate(self.gids), tuple(self.names),
                               {k: np.asarray(v, np.float64) for k, v in lights.items()})


def _quads(vertex_rows):
    """Quads (n, 4, 3) -> triangles (2n, 3, 3), fan (0,1,2), (2,3,0)."""
    q = np.asarray(vertex_rows, np.float64).reshape(-1, 4, 3)
    return np.concatenate([q[:, [0, 1, 2]], q[:, [2, 3, 0]]])


def cornell_box():
    """The Cornell box, published geometry (mm, y up).

    Groups: floor, ceiling, back_wall, left_wall (red), right_wall (green),
    short_block, tall_block, light.  ``lights['light']`` is the 130 x 105 mm
    light quad at y = 548.8 facing down.
    """
    B = _Builder()
    B.add("floor", _quads([[552.8, 0, 0], [0, 0, 0], [0, 0, 559.2], [549.6, 0, 559.2]]))
    # ceiling (556,548.8,0)-(556,548.8,559.2)-(0,548.8,559.2)-(0,548.8,0) with
    # the light's rectangle left open; 8 triangles around the hole
    C = np.array([[0, 548.8, 559.2], [556, 548.8, 559.2], [556, 548.8, 0],
                  [0, 548.8, 0]])
    H = np.array([[213, 548.8, 332], [343, 548.8, 332], [343, 548.8, 227],
                  [213, 548.8, 227]])
    ring = []
    for k in range(4):
        k1 = (k + 1) % 4
        ring += [[C[k], H[k], C[k1]], [C[k1], H[k], H[k1]]]   # facing down
    B.add("ceiling", np.array(ring))
    B.add("back_wall", _quads([[549.6, 0, 559.2], [0, 0, 559.2], [0, 548.8, 559.2],
                               [556, 548.8, 559.2]]))
    B.add("right_wall", _quads([[0, 0, 559.2], [0, 0, 0], [0, 548.8, 0],
                                [0, 548.8, 559.2]]))
    B.add("left_wall", _quads([[552.8, 0, 0], [549.6, 0, 559.2], [556, 548.8, 559.2],
                               [556, 548.8, 0]]))
    B.add("short_block", _quads([
        [130, 165, 65], [82, 165, 225], [240, 165, 272], [290, 165, 114],
        [290, 0, 114], [290, 165, 114], [240, 165, 272], [240, 0, 272],
        [130, 0, 65], [130, 165, 65], [290, 165, 114], [290, 0, 114],
        [82, 0, 225], [82, 165, 225], [130, 165, 65], [130, 0, 65],
        [240, 0, 272], [240, 165, 272], [82, 165, 225], [82, 0, 225]]))
    B.add("tall_block", _quads([
        [423, 330, 247], [265, 330, 296], [314, 330, 456], [472, 330, 406],
        [423, 0, 247], [423, 330, 247], [472, 330, 406], [472, 0, 406],
        [472, 0, 406], [472, 330, 406], [314, 330, 456], [314, 0, 456],
        [314, 0, 456], [314, 330, 456], [265, 330, 296], [265, 0, 296],
        [265, 0, 296], [265, 330, 296], [423, 330, 247], [423, 0, 247]]))
    light = np.array([[343, 548.8, 227], [343, 548.8, 332], [213, 548.8, 332],
                      [213, 548.8, 227]], np.float64)
    B.add("light", _quads(light))
    return B.done({"light": light})


def closed_box(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0), n=4, inward=True):
    """Closed box of zero-thickness walls, 12 n^2 triangles, group ``wall``."""
    B = _Builder()
    B.add("wall", box(lo, hi, n=n, inward=inward))
    return B.done({})


def stacked_room():
    """A closed room of stacked objects, thin gaps and small faces (metres, z up).

    Returns
    -------
    ProceduralScene
        Groups: room (the six walls, facing in), stack, table, shelf, books,
        crate, panel, cubes, ball.  No lights: the caller places its own.
    """
    B = _Builder()
    B.add("room", box((0.0, 0.0, 0.0), (4.0, 3.0, 2.5), n=2, inward=True))
    B.add("stack", np.concatenate([box((0.3, 0.3, 0.0), (1.1, 0.9, 0.5)),
                                   box((0.4, 0.35, 0.5), (1.0, 0.85, 0.9)),
                                   box((0.5, 0.45, 0.9), (0.9, 0.75, 1.2))]))
    legs = [box((x, y, 0.0), (x + 0.05, y + 0.05, 0.72))
            for x in (1.6, 2.75) for y in (1.2, 1.95)]
    B.add("table", np.concatenate([box((1.55, 1.15, 0.72), (2.85, 2.05, 0.75))] + legs))
    B.add("shelf", np.concatenate([box((3.0, 2.7, 0.0), (3.9, 2.98, 0.03)),
                                   box((3.0, 2.7, 1.0), (3.9, 2.98, 1.03)),
                                   box((3.0, 2.7, 0.03), (3.02, 2.98, 1.0)),
                                   box((3.88, 2.7, 0.03), (3.9, 2.98, 1.0))]))
    B.add("books", np.concatenate([box((3.05 + 0.07 * k, 2.72, 1.03),
                                       (3.11 + 0.07 * k, 2.95, 1.25 + 0.02 * (k % 3)))
                                   for k in range(11)]))
    B.add("crate", box((2.2, 0.2, 0.002), (2.8, 0.7, 0.4)))
    B.add("panel", box((0.01, 1.2, 0.8), (0.03, 2.2, 1.8)))
    cubes = [box((1.8 + 0.045 * i, 2.5 + 0.045 * j, 0.04 * k),
                 (1.84 + 0.045 * i, 2.54 + 0.045 * j, 0.04 * (k + 1)))
             for i in range(4) for j in range(3) for k in range(2) if (i + j + k) % 3]
    B.add("cubes", np.concatenate(cubes))
    B.add("ball", np.concatenate([box((3.2, 0.5, 0.0), (3.6, 0.9, 0.6)),
                                  sphere((3.4, 0.7, 0.8), 0.2, 24, 12)]))
    return B.done({})


def furnished_room(detail=1):
    """A furnished room (metres, z up), >= 100,000 triangles at ``detail=1``.

    Parameters
    ----------
    detail : int
        Tessellation multiplier (triangles grow roughly with detail^2).

    Returns
    -------
    ProceduralScene
        Groups: floor, ceiling, walls, table, chairs, shelves, books, sofa,
        lamp, balls, light.  ``lights['ceiling_panel']`` faces down.
    """
    d = int(detail)
    W, D, H = 6.0, 5.0, 2.8
    B = _Builder()
    n_wall = 64 * d
    B.add("floor", quad_grid([0, 0, 0], [W, 0, 0], [0, D, 0], n_wall, n_wall))
    B.add("ceiling", quad_grid([0, 0, H], [0, D, 0], [W, 0, 0], n_wall, n_wall))
    B.add("walls", np.concatenate([
        quad_grid([0, 0, 0], [0, 0, H], [W, 0, 0], n_wall // 2, n_wall),   # y=0
        quad_grid([0, D, 0], [W, 0, 0], [0, 0, H], n_wall, n_wall // 2),   # y=D
        quad_grid([0, 0, 0], [0, D, 0], [0, 0, H], n_wall, n_wall // 2),   # x=0
        quad_grid([W, 0, 0], [0, 0, H], [0, D, 0], n_wall // 2, n_wall)])) # x=W
    seg = 24 * d
    # table: top + 4 legs
    tx, ty, tw, td, th = 2.2, 1.8, 1.6, 0.9, 0.75
    parts = [box([tx, ty, th - 0.04], [tx + tw, ty + td, th], n=4 * d)]
    for lx, ly in [(tx + 0.08, ty + 0.08), (tx + tw - 0.08, ty + 0.08),
                   (tx + 0.08, ty + td - 0.08), (tx + tw - 0.08, ty + td - 0.08)]:
        parts.append(cylinder([lx, ly, 0.0], 0.035, th - 0.04, seg))
    B.add("table", np.concatenate(parts))
    # chairs: seat, back, 4 legs; two on each long side of the table
    parts = []
    for cx, cy, facing in [(tx + 0.3, ty - 0.55, 1), (tx + 1.0, ty - 0.55, 1),
                           (tx + 0.3, ty + td + 0.1, -1), (tx + 1.0, ty + td + 0.1, -1)]:
        parts.append(box([cx, cy, 0.43], [cx + 0.45, cy + 0.45, 0.47], n=2 * d))
        by = cy + (0.0 if facing > 0 else 0.41)
        parts.append(box([cx, by, 0.47], [cx + 0.45, by + 0.04, 0.95], n=2 * d))
        for lx, ly in [(cx + 0.04, cy + 0.04), (cx + 0.41, cy + 0.04),
                       (cx + 0.04, cy + 0.41), (cx + 0.41, cy + 0.41)]:
            parts.append(cylinder([lx, ly, 0.0], 0.02, 0.43, seg // 2))
    B.add("chairs", np.concatenate(parts))
    # two shelves against the back wall (y = D): sides, back, 5 boards
    parts, books = [], []
    for sx in (0.4, 4.3):
        sw, sd, sh = 1.2, 0.35, 2.0
        y0 = D - sd - 0.01
        parts.append(box([sx, y0, 0], [sx + 0.02, D - 0.01, sh], n=2 * d))
        parts.append(box([sx + sw - 0.02, y0, 0], [sx + sw, D - 0.01, sh], n=2 * d))
        parts.append(box([sx, D - 0.03, 0], [sx + sw, D - 0.01, sh], n=2 * d))
        for k in range(5):
            z = 0.05 + k * 0.45
            parts.append(box([sx + 0.02, y0, z], [sx + sw - 0.02, D - 0.03, z + 0.025],
                             n=2 * d))
            for b in range(8):                          # books on boards 0..3
                if k == 4:
                    break
                bx = sx + 0.05 + b * 0.13
                books.append(box([bx, y0 + 0.03, z + 0.025],
                                 [bx + 0.09, y0 + 0.28, z + 0.025 + 0.22 + 0.02 * (b % 3)]))
    B.add("shelves", np.concatenate(parts))
    B.add("books", np.concatenate(books))
    # sofa against the left wall (x = 0)
    parts = [box([0.05, 2.0, 0.0], [0.95, 4.0, 0.45], n=4 * d),
             box([0.05, 2.0, 0.45], [0.25, 4.0, 0.9], n=4 * d),
             box([0.25, 1.8, 0.0], [0.95, 2.0, 0.65], n=2 * d),
             box([0.25, 4.0, 0.0], [0.95, 4.2, 0.65], n=2 * d)]
    B.add("sofa", np.concatenate(parts))
    # floor lamp: base, pole, shade sphere
    B.add("lamp", np.concatenate([cylinder([5.4, 0.6, 0.0], 0.18, 0.03, seg * 2),
                                  cylinder([5.4, 0.6, 0.03], 0.015, 1.5, seg),
                                  sphere([5.4, 0.6, 1.7], 0.2, 64 * d, 32 * d)]))
    # balls: on the table, on shelf boards, on the floor
    parts = []
    for k in range(6):
        parts.append(sphere([tx + 0.2 + 0.24 * k, ty + 0.45, th + 0.08], 0.08,
                            48 * d, 24 * d))
    for k in range(8):
        sx = 0.4 if k < 4 else 4.3
        parts.append(sphere([sx + 0.25 + 0.22 * (k % 4), D - 0.2, 1.85 + 0.1], 0.1,
                            48 * d, 24 * d))
    for k in range(10):
        parts.append(sphere([1.2 + 0.4 * k, 0.6 + 0.35 * (k % 2), 0.15], 0.15,
                            64 * d, 32 * d))
    B.add("balls", np.concatenate(parts))
    panel = np.array([[2.4, 2.2, H - 0.01], [2.4, 2.8, H - 0.01],
                      [3.6, 2.8, H - 0.01], [3.6, 2.2, H - 0.01]])
    # right-hand rule of (x0,y0)->(x0,y1)->(x1,y1) gives -z: facing down
    B.add("light", _quads(panel))
    return B.done({"ceiling_panel": panel})


def sample_surface_points(triangles, n, seed=0, groups=None, keep=None):
    """Area-uniform random points on triangles (deterministic for a seed).

    Parameters
    ----------
    triangles : (T, 3, 3) float64
    n : int
    seed : int
    groups, keep : optional (T,) int64 and iterable of group ids to sample
        from (default all).

    Returns
    -------
    points : (n, 3) float64
    normals : (n, 3) float64
        Unit triangle normals (right-hand rule).
    tri : (n,) int64
        Index of the triangle each point lies on.
    """
    tris = np.asarray(triangles, np.float64)
    cand = np.arange(len(tris))
    if groups is not None and keep is not None:
        cand = cand[np.isin(groups, list(keep))]
    t = tris[cand]
    nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    area = 0.5 * np.linalg.norm(nrm, axis=1)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(t), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    b0, b1, b2 = 1 - s, s * (1 - r2), s * r2
    tt = t[pick]
    pts = b0[:, None] * tt[:, 0] + b1[:, None] * tt[:, 1] + b2[:, None] * tt[:, 2]
    nn = nrm[pick] / (2 * area[pick])[:, None]
    return pts, nn, cand[pick]


def soup_polygons(triangles):
    """A triangle soup as CSR polygons: points (3T, 3), offsets (T+1,), indices (3T,)."""
    tris = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    T = len(tris)
    return tris.reshape(-1, 3), np.arange(0, 3 * T + 1, 3), np.arange(3 * T)


def cube_quads(n=1):
    """Axis cube [-1, 1]^3, each side an n x n grid of quads, outward CCW (Blender's order).

    Vertices are shared inside a side, not between sides. Returns points (P, 3),
    offsets (M+1,), indices (4M,).
    """
    g = np.linspace(-1.0, 1.0, n + 1)
    jj, ii = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    cj, ci = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    corner = (cj * (n + 1) + ci).ravel()
    quad = np.stack([corner, corner + 1, corner + n + 2, corner + n + 1], axis=1)
    pts, polys = [], []
    for axis in range(3):
        for side in (-1.0, 1.0):
            a, b = (axis + 1) % 3, (axis + 2) % 3
            p = np.zeros(((n + 1) ** 2, 3))
            p[:, axis], p[:, a], p[:, b] = side, g[ii.ravel()], g[jj.ravel()]
            q = quad + len(pts) * (n + 1) ** 2
            polys.append(q if side > 0 else q[:, ::-1])
            pts.append(p)
    polys = np.concatenate(polys)
    return np.concatenate(pts), np.arange(0, polys.size + 1, 4), polys.ravel()
